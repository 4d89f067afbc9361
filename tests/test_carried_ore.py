"""Case 2's unsimulated classes carried as mass (issue 27, item 4): with the default family
(its runs simulated 77.6 % of Table 1's feed, down to 19 mm) the 12 and 10 mm classes ride
with the screen as mass at the reference run's bed and load it with their weight, so that
the mean ore force is the weight of everything the FMU reports on the decks; the carried
mass follows the holdup in steps that keep the model within its stated tolerance, plans
stop where the model changes, and a state set back restores the model it was taken on."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen.interface import FLOW_OUTPUTS, build_stepper, parameter_defaults  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES, ScreenSimulation  # noqa: E402

NAMES = list(OUTPUT_NAMES) + list(FLOW_OUTPUTS)
FEED_KG_S = 12.0 * 78.231 / 3.6        # the production feed, 938.8 t/h
G = 9.81


def _run(stepper, n, H, feed):
    t, rows, models = stepper.t, [], []
    for _ in range(n):
        rows.append(stepper.step(t, H, [0.0, 0.0, 0.0, 0.0], feed) + stepper.flows)
        models.append((stepper.sim._carried_kg, stepper.sim.carried_ore_kg))
        t += H
    return np.array(rows), models


def test_the_mean_ore_force_is_the_weight_of_everything_on_the_decks():
    stepper, _ = build_stepper(parameter_defaults(), FEED_KG_S)
    family = stepper.sim._dem
    table = family.reference.table
    # over the table's whole loop, where its mean force is its run's mean
    H = 1.0 / 15.75 / 64
    rows, _ = _run(stepper, table.n_periods * 64, H, FEED_KG_S)
    fy = rows[:, NAMES.index("F_load_y")].mean()
    held = rows[-1, NAMES.index("ore_holdup")]
    carried = rows[-1, NAMES.index("unsimulated_holdup")]
    share = family.simulated_share
    assert carried == pytest.approx(held * (1.0 - share) / share, rel=1e-12)
    assert carried > 0.2 * held
    # the DEM's own mean force is its bed's weight to within its weight check; the
    # carried classes add theirs exactly
    dem_error = table.metadata["checks"]["weight"]["relative_error"]
    expected = -G * (held * (1.0 - dem_error) + carried)
    print(f"mean F_load_y {fy / 1e3:.3f} kN; weight of the ore on the decks "
          f"{-G * (held + carried) / 1e3:.3f} kN (simulated {held:.0f} kg, carried "
          f"{carried:.0f} kg); the DEM's own weight error {100 * dem_error:+.2f} %")
    assert fy == pytest.approx(expected, rel=2e-4)


def test_the_carried_mass_follows_the_holdup_in_steps_and_plans_stop_there():
    stepper, _ = build_stepper(parameter_defaults(), FEED_KG_S)
    sim = stepper.sim
    body = sim.body.M
    H = 1e-3
    rows, models = _run(stepper, 8000, H, 0.5 * FEED_KG_S)      # the feed halves: drains
    used = np.array([m[0] for m in models])
    exact = np.array([m[1] for m in models])
    assert exact[-1] < 0.9 * exact[0]
    # within the step of ScreenSimulation.CARRIED_MASS_REL_STEP at every step's start
    step = ScreenSimulation.CARRIED_MASS_REL_STEP
    assert np.all(np.abs(used[1:] - exact[:-1]) <= step * (body + exact[:-1]) * (1 + 1e-12))
    rebuilds = np.count_nonzero(np.diff(used))
    assert rebuilds <= (exact[0] - exact[-1]) / (step * body) + 2
    assert rebuilds >= 3
    # the same steps one at a time (no plans): the same rows to round-off
    alone, _ = build_stepper(parameter_defaults(), FEED_KG_S)
    alone.MAX_PLAN_STEPS = 1
    alone_rows, _ = _run(alone, 8000, H, 0.5 * FEED_KG_S)
    assert alone._plan is None and stepper._plan is not None
    scale = np.maximum(np.abs(alone_rows).max(axis=0), 1e-300)
    assert (np.abs(rows - alone_rows) / scale).max() < 1e-9


def test_a_state_set_back_restores_the_model_it_was_taken_on():
    stepper, _ = build_stepper(parameter_defaults(), FEED_KG_S)
    H = 1e-3
    _run(stepper, 300, H, 0.5 * FEED_KG_S)
    snap = stepper.snapshot()
    carried_then = stepper.sim._carried_kg
    first, _ = _run(stepper, 3000, H, 0.5 * FEED_KG_S)
    assert stepper.sim._carried_kg != carried_then          # the model changed since
    stepper.restore(snap)
    assert stepper.sim._carried_kg == carried_then
    again, _ = _run(stepper, 3000, H, 0.5 * FEED_KG_S)
    assert np.array_equal(first, again)


def test_a_family_that_simulated_the_whole_feed_carries_nothing(tmp_path):
    from vibscreen.interface import carried_ore
    from vibscreen.dem_catalogue import load_family
    from vibscreen.parameters import reference_empty_screen
    fam = load_family("production_19mm", 12.0)
    carried = carried_ore(fam, reference_empty_screen())
    assert carried is not None and carried.kg_per_holdup_kg == pytest.approx(
        (1.0 - fam.simulated_share) / fam.simulated_share, rel=1e-15)
    # where the bed's cm is: the reference run's Case 1 ore, from the empty cm
    ore = fam.reference.table.case1_ore()
    b = math.radians(5.0)
    assert carried.shape.r_x_m == pytest.approx(
        (ore.a_ore - 2.054) * math.cos(b) - (ore.h_ore - 0.298) * math.sin(b), rel=1e-12)
    fam.simulated_share = 1.0
    assert carried_ore(fam, reference_empty_screen(), law=None) is None
    # with its regime law it still carries the ore that rides the decks, and nothing else
    assert fam.regime_law is not None
    assert carried_ore(fam, reference_empty_screen()).kg_per_holdup_kg == 0.0
