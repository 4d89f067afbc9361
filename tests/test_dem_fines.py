"""A table completed by a fines record (vibscreen.dem_fines): the carried fines' force on the
table's deck motion against closed forms, the completed table's holdup, feed, classes and
products, its place in a family, the catalogue's "<table> + <record>" members, and the
records refused."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from vibscreen.dem_catalogue import load_family, load_replay, load_table
from vibscreen.dem_fines import carried_force_dem, complete_table, read_fines_record
from vibscreen.dem_replay import DemTableFamily, DemTableReplay
from vibscreen.dem_table import TableError
from vibscreen.products import ProductSplit

TABLES = Path(__file__).resolve().parents[1] / "dem_tables"
BASE = "production_19mm"


@pytest.fixture(scope="module")
def base():
    return load_table(BASE)


def _record(table, holdups=((1.2, 10.0), (4.0, 30.0)), split=((0.0, 0.8, 0.2), (0.0, 0.1, 0.9))):
    """A record of Table 1's 12 and 10 mm classes at the table's feed: per class the ore on
    (upper, lower) and the shares (over upper, over lower, through lower)."""
    feed = table.metadata["run"]["config_values"]["feed"]
    shares = dict(zip(feed["diameters_mm"], feed["mass_percent"]))
    q = feed["mass_flow_t_per_h"] / 3.6 / sum(shares.values())
    classes = []
    for d, (up, low), parts in zip((12.0, 10.0), holdups, split):
        f = q * shares[d]
        classes.append(dict(
            diameter_mm=d, feed_kg_s=f,
            left_over_upper_kg_s=parts[0] * f, left_over_lower_kg_s=parts[1] * f,
            passed_lower_kg_s=parts[2] * f,
            decks=dict(upper=dict(holdup_kg=up, centre_dem_m=[1.0, 1.9], inertia_kg_m2=0.0),
                       lower=dict(holdup_kg=low, centre_dem_m=[2.5, 0.78],
                                  inertia_kg_m2=0.0))))
    return dict(format="vibscreen-fines-record", rule="a test's", classes=classes)


def _motion(meta):
    h = meta["deck_motion"]["harmonics"][0]
    assert len(meta["deck_motion"]["harmonics"]) == 1
    return h, 2.0 * math.pi * meta["excitation"]["frequency_hz"]


def test_carried_force_is_the_rigid_body_force_on_the_decks_motion(base):
    """At the moment reference the force is m (-g sin theta - a_x, -g cos theta - a_y);
    each sample the interval mean, so the 1X parts carry sinc(Omega h / 2)."""
    meta = base.metadata
    h, om = _motion(meta)
    ref = meta["frames"]["moment_reference"]
    xc, yc = ref["x_dem_m"], ref["y_dem_m"]
    t = 100.0 + (np.arange(64) + 0.5) / 64 / meta["excitation"]["frequency_hz"]
    dt = 1.0 / 64 / meta["excitation"]["frequency_hz"]
    m = 7.0
    f = carried_force_dem(meta, t, m, xc, yc, dt)
    sinc = math.sin(0.5 * om * dt) / (0.5 * om * dt)
    ph = lambda key: om * t + math.radians(h[key])  # noqa: E731
    # theta ~ 7e-5 rad: sin theta = theta and cos theta = 1 to 1e-9
    want_x = m * (-9.81 * h["theta_amplitude_rad"] * np.cos(ph("theta_phase_deg"))
                  + om * om * h["x_amplitude_m"] * np.cos(ph("x_phase_deg"))) * sinc
    want_y = m * (-9.81 + om * om * h["y_amplitude_m"] * np.cos(ph("y_phase_deg")) * sinc)
    scale = m * 9.81
    np.testing.assert_allclose(f[:, 0], want_x, atol=1e-7 * scale)
    np.testing.assert_allclose(f[:, 1], want_y, atol=1e-7 * scale)
    np.testing.assert_allclose(f[:, 2], 0.0, atol=1e-9 * scale)
    # away from it: the Euler term, and the moment of the force about the reference
    dx, dy = -2.5, 0.4
    g = carried_force_dem(meta, t, m, xc + dx, yc + dy, dt)
    alpha = -om * om * h["theta_amplitude_rad"] * np.cos(ph("theta_phase_deg")) * sinc
    np.testing.assert_allclose(g[:, 0] - f[:, 0], m * alpha * dy, atol=1e-7 * scale)
    np.testing.assert_allclose(g[:, 1] - f[:, 1], -m * alpha * dx, atol=1e-7 * scale)
    np.testing.assert_allclose(g[:, 2], dx * g[:, 1] - dy * g[:, 0], rtol=1e-12)
    # spread about its centre (inertia I): the same force, the moment less alpha I
    inertia = 12.5
    spread = carried_force_dem(meta, t, m, xc + dx, yc + dy, dt, inertia)
    np.testing.assert_array_equal(spread[:, :2], g[:, :2])
    np.testing.assert_allclose(spread[:, 2] - g[:, 2], -alpha * inertia, atol=1e-9 * scale)


def test_a_completed_table_carries_the_fines_weight_holdup_feed_and_products(base):
    rec = _record(base)
    done = complete_table(base, rec)
    fines_kg = 1.2 + 10.0 + 4.0 + 30.0
    # the samples sit at their intervals' centres, as forces.csv stamps them
    first = float((TABLES / BASE / "forces.csv").read_text().splitlines()[1].split(",")[0])
    assert base.sample_times()[0] == pytest.approx(first, rel=1e-12)
    assert base.sample_times()[0] == pytest.approx(0.5 * base.sample_interval_s, rel=1e-12)
    # sample by sample, the added force is the carried one at the run's time of the sample
    meta = base.metadata
    t_run = meta["loop"]["start_in_run_s"] + base.sample_times()[:5]
    want = sum(carried_force_dem(meta, t_run, mass, x, y, base.sample_interval_s)
               for mass, (x, y) in ((1.2 + 4.0, (1.0, 1.9)), (10.0 + 30.0, (2.5, 0.78))))
    scale_ = meta["dem_scale"]
    added = done.samples()[:5] - base.samples()[:5]
    np.testing.assert_allclose(added[:, 1], scale_ * want[:, 1], rtol=1e-9)
    np.testing.assert_allclose(added[:, 0], -scale_ * want[:, 0], rtol=1e-9, atol=1e-9)
    scale = base.metadata["dem_scale"]
    # whole periods: the carried force's mean is the fines' weight (cos theta = 1 to 1e-9)
    d_mean = np.subtract(done.mean_force(), base.mean_force())
    assert d_mean[1] == pytest.approx(-scale * fines_kg * 9.81, rel=1e-8)
    assert abs(d_mean[0]) < 1e-6 * scale * fines_kg * 9.81
    # the moment of the weight about the cm, M = -scale M_z,dem with M_z,dem = (x - x_c) F_y,dem:
    # fines toward the feed end (model x > 0) turn the screen clockwise (M < 0)
    xc = base.metadata["frames"]["moment_reference"]["x_dem_m"]
    mz_dem = sum((x - xc) * (-9.81 * mass) for mass, x in ((1.2 + 4.0, 1.0), (10.0 + 30.0, 2.5)))
    assert d_mean[2] == pytest.approx(-scale * mz_dem, rel=1e-7) and d_mean[2] < 0.0
    meta, old = done.metadata, base.metadata
    assert meta["loop"]["mean_ore_mass_kg"] == pytest.approx(
        old["loop"]["mean_ore_mass_kg"] + fines_kg, rel=1e-12)
    fines_feed = sum(c["feed_kg_s"] for c in rec["classes"])
    assert meta["run"]["feed_kg_s"] == pytest.approx(old["run"]["feed_kg_s"] + fines_feed,
                                                     rel=1e-12)
    assert base.metadata["run"]["size_classes_mm"] == [76.0, 45.0, 21.0, 19.0]  # not touched
    r = load_replay(BASE, 12.0)
    done_replay = DemTableReplay(done, 12.0)
    assert r.simulated_share < 1.0 and done_replay.simulated_share == pytest.approx(1.0)
    split = ProductSplit.from_table(done, 12.0)
    assert split.unsimulated == pytest.approx(0.0, abs=1e-12)
    by_d = {c[0]: c[1:] for c in split.classes}
    feed = old["run"]["config_values"]["feed"]
    w10 = dict(zip(feed["diameters_mm"], feed["mass_percent"]))[10.0] / 100.0
    assert by_d[10.0] == pytest.approx((0.0, 0.1 * w10, 0.9 * w10), rel=1e-12)
    assert sum(split.shares) == pytest.approx(1.0, rel=1e-12)
    # the coarse classes keep their split as the table has it (their shares of the feed)
    old_split = ProductSplit.from_table(base, 12.0)
    assert by_d[19.0] == pytest.approx({c[0]: c[1:] for c in old_split.classes}[19.0], rel=1e-12)


def test_completed_members_make_a_family_of_the_whole_feed(base):
    members = []
    for name, extra in (("production_19mm_feed50", 20.0), (BASE, 40.0),
                        ("production_19mm_feed150", 60.0)):
        t = load_table(name)
        members.append(DemTableReplay(complete_table(
            t, _record(t, holdups=((0.0, 0.25 * extra), (0.0, 0.75 * extra)))), 12.0))
    fam = DemTableFamily(members, source="test")
    assert fam.simulated_share == pytest.approx(1.0)
    assert fam.holdups_kg[0] < fam.holdups_kg[1] < fam.holdups_kg[2]


def test_a_families_member_names_its_table_and_record(tmp_path, base):
    """families.toml: "<table> + <record>" loads the table completed by the record."""
    folder = tmp_path / "tables"
    folder.mkdir()
    for name in ("production_19mm_feed50", BASE, "production_19mm_feed150"):
        shutil.copytree(TABLES / name, folder / name,
                        ignore=shutil.ignore_patterns("inputs", "*.png", "records"))
    (folder / "fines").mkdir()
    for name in ("production_19mm_feed50", "production_19mm_feed150"):
        (folder / "fines" / f"{name}.json").write_text(json.dumps(
            _record(load_table(name), holdups=((0.0, 5.0), (0.0, 15.0)))))
    (folder / "families.toml").write_text(
        '[whole]\ntables = ["production_19mm_feed50 + fines/production_19mm_feed50.json", '
        '"production_19mm", "production_19mm_feed150 + fines/production_19mm_feed150.json"]\n')
    with pytest.raises(TableError, match="simulated different shares"):
        load_family("whole", 12.0, folder)
    (folder / "fines" / f"{BASE}.json").write_text(json.dumps(
        _record(base, holdups=((0.0, 10.0), (0.0, 30.0)))))
    (folder / "families.toml").write_text(
        '[whole]\ntables = ["production_19mm_feed50 + fines/production_19mm_feed50.json", '
        '"production_19mm + fines/production_19mm.json", '
        '"production_19mm_feed150 + fines/production_19mm_feed150.json"]\n')
    fam = load_family("whole", 12.0, folder)
    assert fam.simulated_share == pytest.approx(1.0)
    assert fam.holdups_kg[1] == pytest.approx(
        12.0 * (base.metadata["loop"]["mean_ore_mass_kg"] + 40.0), rel=1e-12)
    # the FMU's setup says, at info, that each member's fines are the rule's
    from vibscreen.interface import build_stepper, parameter_defaults
    stepper, _ = build_stepper({**parameter_defaults(), "dem_table": "whole"}, 60.0, folder)
    said = [n for n in stepper.notes if "given by the fines' rule" in n]
    assert len(said) == 3 and all("12, 10 mm classes" in n for n in said)


@pytest.mark.parametrize("edit, match", [
    (lambda r: r.update(format="x"), "format is not"),
    (lambda r: r["classes"][0].pop("feed_kg_s"), "feed_kg_s = None"),
    (lambda r: r["classes"][1]["decks"]["lower"].update(holdup_kg=-1.0), "holdup_kg = -1.0"),
    (lambda r: r["classes"][1]["decks"]["upper"].update(centre_dem_m=[1.0]), "centre_dem_m"),
    (lambda r: r["classes"][0]["decks"]["upper"].pop("inertia_kg_m2"), "inertia_kg_m2 = None"),
    (lambda r: r["classes"][0].update(passed_lower_kg_s=5.0), "outflows sum to"),
])
def test_bad_records_are_refused_naming_what_is_wrong(tmp_path, base, edit, match):
    rec = _record(base)
    edit(rec)
    path = tmp_path / "rec.json"
    path.write_text(json.dumps(rec))
    with pytest.raises(TableError, match=match):
        read_fines_record(path)


def test_a_record_that_does_not_fit_its_table_is_refused(base):
    rec = _record(base)
    rec["classes"][0]["diameter_mm"] = 19.0
    with pytest.raises(TableError, match=r"\[19.0\] mm are simulated"):
        complete_table(base, rec)
    rec = _record(load_table("production_19mm_feed50"))      # half the feed
    with pytest.raises(TableError, match="feed gives it"):
        complete_table(base, rec)


def test_a_completed_table_says_its_fines_are_the_rules_and_where_it_extrapolates(base):
    """The FMU's log (at info, from the setup) names a completed member's fine classes and
    the shares held and passing where the rule's law is extrapolated
    (vibscreen.dem.fines_rule)."""
    from vibscreen.dem_fines import fines_rule_note
    assert fines_rule_note(base) is None
    rec = _record(base)
    for c in rec["classes"]:
        for deck in ("upper", "lower"):
            c["decks"][deck].update(outside_calibration_share=0.0,
                                    outside_calibration_passage_share=0.0)
    rec["classes"][1]["decks"]["lower"].update(outside_calibration_share=0.41,
                                               outside_calibration_passage_share=0.004)
    done = complete_table(base, rec)
    assert done.metadata["completed_by_fines"]["outside_calibration"] == {
        "10 mm lower": (0.41, 0.004)}
    note = fines_rule_note(done)
    assert "12, 10 mm classes (45.2 kg on the slice's decks)" in note
    assert note.endswith("10 mm lower deck 41 % held, <1 % of its passage")
    plain = complete_table(base, _record(base))      # a record from before the shares
    assert "extrapolated" not in fines_rule_note(plain)


def test_a_speed_run_completed_by_fines_keeps_the_regime_law_fitted_on_it(tmp_path):
    """The whole feed's family keeps the 19 mm family's run at 13.125 Hz, completed by the
    rule's record, and the law fitted against that run (its speed_tables name the run
    alone); a law fitted against another run is still refused."""
    folder = tmp_path / "tables"
    folder.mkdir()
    names = ("production_19mm_feed50", BASE, "production_19mm_feed150", "production_19mm_13hz")
    for name in names:
        shutil.copytree(TABLES / name, folder / name,
                        ignore=shutil.ignore_patterns("inputs", "*.png", "records"))
    (folder / "fines").mkdir()
    for name, extra in zip(names, (20.0, 40.0, 60.0, 45.0)):
        (folder / "fines" / f"{name}.json").write_text(json.dumps(
            _record(load_table(name), holdups=((0.0, 0.25 * extra), (0.0, 0.75 * extra)))))
    law = json.loads((TABLES / "transients/coastdown_19mm_record/regime_law.json").read_text())
    assert law["speed_tables"] == ["production_19mm_13hz"]
    (folder / "law.json").write_text(json.dumps(law))
    members = ", ".join(f'"{n} + fines/{n}.json"' for n in names[:3])
    spec = (f'[whole]\ntables = [{members}]\n'
            'speed_tables = ["production_19mm_13hz + fines/production_19mm_13hz.json"]\n'
            'regime_law = "law.json"\n')
    (folder / "families.toml").write_text(spec)
    fam = load_family("whole", 12.0, folder)
    assert fam.regime_law is not None and fam.simulated_share == pytest.approx(1.0)
    assert fam.speed_members[0].table.frequency_hz == pytest.approx(13.125)
    assert fam.speed_members[0].holdup_kg == pytest.approx(
        12.0 * (load_table("production_19mm_13hz").metadata["loop"]["mean_ore_mass_kg"] + 45.0),
        rel=1e-12)
    (folder / "law.json").write_text(json.dumps({**law, "speed_tables": ["production_19mm"]}))
    with pytest.raises(TableError, match="fitted against the runs at other speeds"):
        load_family("whole", 12.0, folder)
