"""The default family's measured regime law (dem_tables/transients/coastdown_19mm_record,
issue 23 item 3) and what the FMU's stepper does with it: the law is what its fit gives
from the committed record; below lift-off the ore rides as mass and the tables do not act;
a loaded coast-down through every regime puts no jump into the motion; the comparison of
the models with the DEM, per window of throw, is the committed record's."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen.dem import regime_fit  # noqa: E402
from vibscreen.dem.coastdown import CoastDownLaw  # noqa: E402
from vibscreen.dem_catalogue import load_family  # noqa: E402
from vibscreen.interface import FLOW_OUTPUTS, build_stepper, parameter_defaults  # noqa: E402
from vibscreen.model import ScreenModel  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES  # noqa: E402

NAMES = list(OUTPUT_NAMES) + list(FLOW_OUTPUTS)
COL = {n: i for i, n in enumerate(NAMES)}
FEED = 12.0 * 78.231 / 3.6
RECORD = ROOT / "dem_tables" / "transients" / "coastdown_19mm_record"
OMEGA = 2 * math.pi * 15.75


@pytest.fixture(scope="module")
def family():
    return load_family("production_19mm", 12.0)


def test_the_shipped_law_is_the_fit_of_the_committed_record(family):
    law = family.regime_law
    assert law is not None, "families.toml: production_19mm has no regime_law"
    fitted = regime_fit.fit(RECORD)
    shipped = json.loads((RECORD / "regime_law.json").read_text())
    for key in ("throw_numbers", "coupling", "pulsation", "transport"):
        assert fitted[key] == pytest.approx(shipped[key], rel=1e-12, abs=1e-12)
    # the run at 13.125 Hz (dem_tables/README.md, "The reduced-speed run"): its bed 5 498 kg
    # where the full speed's law holds 5 058 kg, so 0.940 of that law's outflow conveyed;
    # the free-flight theory says 0.861
    (run,) = fitted["speed_runs"]
    assert (run["table"], run["frequency_hz"]) == ("production_19mm_13hz", 13.125)
    assert round(run["holdup_kg"]) == 5499 and round(run["family_steady_holdup_kg"]) == 5058
    assert (round(run["transport"], 3), round(run["theory_transport"], 3)) == (0.940, 0.861)
    k = fitted["throw_numbers"].index(run["throw"])
    assert fitted["transport"][k] == run["transport"]
    assert fitted["coupling"][k:] == fitted["pulsation"][k:] == [1.0] * (len(fitted["coupling"]) - k)
    assert list(law.throws) == pytest.approx(shipped["throw_numbers"], rel=1e-15)
    # the tables from the runs' own throw: the FMU's at 15.75 Hz
    screen, deck = family.reference.table.screen()
    run_throw = np.mean(regime_fit.fmu_throw(family, screen, OMEGA, deck.c, deck.d))
    assert law.dem_from == pytest.approx(run_throw, rel=1e-12)
    # up to lift-off the bed rides: no DEM force, no pulsation
    for throw in (0.2, 0.6, 1.0):
        w, p, _ = law.at(throw)
        assert (w, p) == (0.0, 0.0)


def test_below_lift_off_the_tables_do_not_act_and_the_ore_rides_as_mass(family):
    """At 6 Hz (throw about 0.6) the model carries the whole ore on the decks (Case 1's
    equations: the mass matrix of the body with the bed at its position and inertia) and
    the ore's load at every step is its weight there, nothing of the tables."""
    speed = 2 * math.pi * 6.0
    st, _ = build_stepper({**parameter_defaults(), "exciter": 1, "start_steady": True}, FEED)
    sim = st.sim
    t = 0.0
    for k in range(1500):
        row = dict(zip(NAMES, st.step(t, 1e-3, [0.0, 0.0, 0.0, speed], FEED) + st.flows))
        t += 1e-3
        if k == 0:
            continue
        assert row["ore_regime"] == 1 and 0.3 < row["throw_number_feed"] < 1.0
        total = row["ore_holdup"] + row["unsimulated_holdup"]
        weight = sim._carried_unit_weight * total
        got = [row["F_load_x"], row["F_load_y"], row["M_load_z"]]
        assert got == pytest.approx(weight.tolist(), rel=1e-12, abs=1e-9 * abs(weight[1]))
        bed = sim._carried.shape.with_mass(sim._carried_kg)
        assert np.array_equal(sim.model.M, ScreenModel(sim.body, bed).M)
        assert abs(sim._carried_kg - total) <= sim.CARRIED_MASS_REL_STEP * (sim.body.M + total)


def _coast_down(values, trip_s=2.0, stop_s=16.0, H=1e-3):
    st, _ = build_stepper(values, FEED)
    law = CoastDownLaw()
    rows, t = [], 0.0
    for _ in range(int(stop_s / H)):
        speed = law.speed(t - trip_s, OMEGA)
        feed = FEED if t < trip_s else 0.0
        rows.append(st.step(t, H, [0.0, 0.0, 0.0, speed], feed) + st.flows)
        t += H
    return np.array(rows)


def test_a_loaded_coast_down_through_the_regimes_puts_no_jump_into_the_motion():
    """Through a trip of the loaded screen (the DEM run's drive law) the regime passes
    3 -> 2 -> 1 -> 0. Where it changes, and wherever the carried mass is rebuilt, the step's
    change of position, velocity and support force is no larger than the steps around it
    give, the support force's by at most the load's own change there."""
    rows = _coast_down({**parameter_defaults(), "exciter": 1, "start_steady": True})
    regime = rows[:, COL["ore_regime"]]
    changes = np.flatnonzero(np.diff(regime)) + 1
    assert [int(regime[0])] + [int(regime[k]) for k in changes] == [3, 2, 1, 0]
    # every step where the ore's model changed: the regime, and the carried mass's rebuilds
    # (the load's step change besides the holdup's smooth drain)
    d = np.abs(np.diff(rows, axis=0))
    worst = {}
    for k in changes:
        around = np.r_[k - 21:k - 1, k + 1:k + 21] - 1
        for q in ("y", "v_y", "theta", "v_theta"):
            worst[q] = max(worst.get(q, 0.0), d[k - 1, COL[q]] / d[around, COL[q]].max())
        for q, load in (("A.F_y", "F_load_y"), ("B.F_y", "F_load_y")):
            bound = d[around, COL[q]].max() + d[k - 1, COL[load]]
            worst[q] = max(worst.get(q, 0.0), d[k - 1, COL[q]] / bound)
    print({q: round(v, 3) for q, v in worst.items()})
    assert max(worst.values()) <= 1.0


EDGES = [0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4.1]
# dem_tables/README.md, "What the coast-down measured": per window of throw, the 1X errors
# (Case 2 as it was, the bed as mass, the law; %) and A.F_y peak-to-peak (kN: DEM-driven,
# Case 2 as it was, the bed, the law)
README_TABLE = {
    (0.0, 0.5): ((532, 1, 1), (48.7, 115.8, 90.2, 90.3)),
    (0.5, 1.0): ((245, 4, 4), (45.3, 55.6, 40.3, 42.1)),
    (1.0, 1.5): ((113, 17, 8), (36.8, 42.1, 33.3, 34.3)),
    (1.5, 2.0): ((62, 55, 0), (41.7, 42.2, 33.5, 35.6)),
    (2.0, 2.5): ((23, 110, 1), (44.2, 41.6, 34.3, 39.2)),
    (2.5, 3.0): ((23, 155, 1), (47.8, 42.7, 35.3, 42.6)),
    (3.0, 3.5): ((23, 197, 8), (48.8, 44.3, 36.3, 44.1)),
    (3.5, 4.1): ((4, 230, 4), (48.4, 45.6, 37.7, 45.6)),
}


def _assert_committed(rows, csv_path):
    """The comparison's rows are the committed CSV's, to round-off."""
    import csv
    with open(csv_path, newline="") as fh:
        committed = list(csv.DictReader(fh))
    assert len(committed) == len(rows)
    for mine, theirs in zip(rows, committed):
        for k, v in mine.items():
            assert v == pytest.approx(float(theirs[k]), rel=1e-9, abs=1e-9), k


def _assert_table(table, expected):
    """compare_models.by_throw's rows are the README's table: the 1X errors (%) and the
    A.F_y swings (kN) as printed."""
    got = {(r["throw_lo"], r["throw_hi"]): r for r in table}
    assert set(got) == set(expected)
    for key, (errors, swings) in expected.items():
        r = got[key]
        assert [round(100 * r[f"err_{m}"]) for m in ("case2", "bed", "law")] == list(errors)
        assert [round(r[f"{m}_AFy_pp_kN"], 1) for m in ("dem", "case2", "bed", "law")] == \
            list(swings)
    return got


@pytest.fixture(scope="module")
def comparison():
    """The FMU's stepper driven through the committed DEM run with each model of the ore
    (vibscreen.dem.compare_models, from the record alone)."""
    from vibscreen.dem import compare_models
    times, runs = compare_models.drive(RECORD)
    return compare_models.compare(RECORD, times, runs)


def test_the_models_through_the_coast_down_are_the_committed_comparison(comparison):
    _assert_committed(comparison, ROOT / "docs" / "coastdown_models.csv")


def test_the_readmes_comparison_per_window_of_throw_is_the_record(comparison):
    from vibscreen.dem import compare_models
    got = _assert_table(compare_models.by_throw(regime_fit.fit(RECORD), comparison, EDGES),
                        README_TABLE)
    # what the README concludes: the law (with the steady run at 13.125 Hz) within 8 % of
    # the DEM's 1X in every window of throw, the tables far off below a throw of 2, the bed
    # below lift-off
    for (lo, hi), r in got.items():
        assert r["err_law"] <= 0.085
        if hi <= 2.0:
            assert r["err_case2"] >= 0.6
        if hi <= 1.0:
            assert r["err_bed"] <= 0.05


RUNUP = ROOT / "dem_tables" / "transients" / "runup_19mm_record"
# dem_tables/README.md, "What the run-up measured" (the coast-down's law judged on it)
RUNUP_TABLE = {
    (0.0, 0.5): ((4539, 1, 1), (38.3, 47.1, 36.7, 36.7)),
    (0.5, 1.0): ((207, 4, 4), (96.4, 83.0, 88.6, 88.7)),
    (1.0, 1.5): ((113, 16, 10), (42.5, 47.1, 43.6, 43.5)),
    (1.5, 2.0): ((66, 44, 22), (45.3, 44.5, 50.4, 51.1)),
    (2.0, 2.5): ((32, 95, 22), (41.0, 42.2, 41.2, 46.3)),
    (2.5, 3.0): ((29, 159, 4), (45.5, 45.4, 47.7, 53.5)),
    (3.0, 3.5): ((31, 194, 14), (47.1, 45.3, 47.2, 50.7)),
    (3.5, 4.1): ((8, 222, 8), (45.8, 46.4, 42.2, 46.2)),
}


def test_the_run_up_is_the_committed_comparison_and_the_readmes(family):
    """The models through the DEM run-up from the coast-down's bed, started at rest with
    that bed, and the coast-down's law judged on its windows."""
    from vibscreen.dem import compare_models
    times, runs = compare_models.drive(RUNUP)
    rows = compare_models.compare(RUNUP, times, runs)
    _assert_committed(rows, ROOT / "docs" / "runup_models.csv")
    judged = regime_fit.fit(RUNUP, judged=family.regime_law)
    _assert_table(compare_models.by_throw(judged, rows, EDGES), RUNUP_TABLE)


def test_a_law_fitted_with_a_run_at_another_speed_leaves_the_force_to_the_runs(monkeypatch):
    """The coast-down's record fitted for a family given a steady run at 13.125 Hz
    (fmu_support.with_slower_run): from that run's throw on w = p = 1 (the force is the
    runs', placed by the throw), tau there the run's own (its feed over the family's
    outflow law at its holdup), between it and the family's throw the free-flight theory
    scaled to meet both; below, the fit against the slower run's stronger pulsation gives a
    smaller p than the shipped law's."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from fmu_support import with_slower_run
    from vibscreen import dem_catalogue
    from vibscreen.products import FamilyHoldup
    real = dem_catalogue.load_family
    monkeypatch.setattr(dem_catalogue, "load_family",
                        lambda *a, **k: with_slower_run(real(*a, **k), holdup=1.04))
    fitted = regime_fit.fit(RECORD)
    assert fitted["speed_tables"] == ["slow"]
    fam = with_slower_run(real("production_19mm", 12.0))
    slow = fam.speed_members[0]
    screen, deck = fam.reference.table.screen()
    slow_throw = float(np.mean(regime_fit.fmu_throw(fam, screen, 2 * math.pi * 13.125,
                                                     deck.c, deck.d)))
    throws = np.array(fitted["throw_numbers"])
    k = int(np.flatnonzero(throws == slow_throw)[0])
    assert fitted["coupling"][k:] == [1.0] * (throws.size - k)
    assert fitted["pulsation"][k:] == [1.0] * (throws.size - k)
    tau_run = slow.feed_kg_s / FamilyHoldup(fam).outflow_kg_s(slow.holdup_kg)
    assert fitted["transport"][k] == pytest.approx(tau_run, rel=1e-12)
    assert 0.9 < tau_run < 1.0            # its bed 4 % heavier at the same feed
    assert fitted["transport"][-1] == 1.0 and throws[-1] == pytest.approx(fitted["dem_from"])
    between = fitted["transport"][k + 1:-1]
    assert len(between) == regime_fit.THEORY_POINTS and all(0.0 < v <= 1.0 for v in between)
    shipped = json.loads((RECORD / "regime_law.json").read_text())
    # below the slower run's throw the nodes fit against its 1.3 times stronger pulsation
    for t, p in zip(throws[1:k], fitted["pulsation"][1:k]):
        p0 = float(np.interp(t, shipped["throw_numbers"], shipped["pulsation"]))
        assert p <= p0 + 1e-12
