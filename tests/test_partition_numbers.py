"""The decks' partition numbers and efficiencies (bench/partition_curves.py, the paper's
eq. 11 and the undersize recovery) on a ledger whose numbers are known."""
import pytest

from fmu_support import load_script


def _module():
    return load_script("bench/partition_curves.py")


def _meta(classes):
    return dict(run=dict(config_values=dict(
        geometry=dict(upper=dict(slot_width_mm=20.0), lower=dict(slot_width_mm=11.0)),
        feed=dict(diameters_mm=[45.0, 19.0, 10.0], mass_percent=[50.0, 30.0, 20.0]))),
        partition=dict(mass_balance=dict(classes=[
            dict(diameter_mm=d, left_over_upper=u, left_over_lower=lo, passed_lower=p)
            for d, u, lo, p in classes])))


def test_partition_numbers_per_deck_and_overall():
    nums = _module().deck_numbers(_meta([(45.0, 100, 0, 0), (19.0, 10, 90, 0),
                                         (10.0, 0, 25, 75)]))
    rows = {r["d_mm"]: r for r in nums["rows"]}
    assert rows[19.0]["upper"] == pytest.approx(0.1)
    assert rows[19.0]["lower"] == pytest.approx(1.0)
    assert rows[10.0]["lower"] == pytest.approx(0.25)
    assert rows[10.0]["overall"] == pytest.approx(0.25)
    assert rows[45.0]["lower"] is None            # none reached the lower deck
    eff = nums["efficiency"]
    # upper deck, cut 20 mm: the 19 and 10 mm classes (0.3 + 0.2 of the feed) are its
    # undersize, 0.3 x 0.9 + 0.2 x 1 of it passed
    assert eff["upper"]["undersize_recovery"] == pytest.approx((0.27 + 0.2) / 0.5)
    assert eff["upper"]["oversize_retention"] == pytest.approx(1.0)
    # lower deck, cut 11 mm: fed 0.27 of 19 mm (all kept) and 0.2 of 10 mm (0.75 passed)
    assert eff["lower"]["undersize_recovery"] == pytest.approx(0.75)
    assert eff["lower"]["oversize_retention"] == pytest.approx(1.0)
    # the screen overall at 11 mm: of the 10 mm feed 75 % reaches the undersize; of the
    # coarser 0.8 of the feed, all stays in the overflows
    assert eff["overall"]["undersize_recovery"] == pytest.approx(0.75)
    assert eff["overall"]["oversize_retention"] == pytest.approx(1.0)
    assert nums["cut_mm"] == dict(upper=20.0, lower=11.0, overall=11.0)
