"""ScreenSimulation.plan (what the FMU hands out) against step-by-step stepping."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from vibscreen.integrators import Scheme, SimulationError
from vibscreen.simulation import (OUTPUT_NAMES, ExciterMode, Inputs, OreMode, ScreenSimulation,
                                  SimulationConfig, load_dem_table)


def _stepwise(cfg, H, n, inputs=None):
    sim = ScreenSimulation(cfg)
    rows = []
    for _ in range(n):
        sim.step(H, inputs)
        rows.append(sim.output_row())
    return sim, np.array(rows)


def _rel(a, b):
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return (np.abs(a - b) / scale).max(axis=0)


CASES = {
    "linear steady": (SimulationConfig(), 1e-3, None),
    "linear from rest": (SimulationConfig(start_steady=False), 1e-3, None),
    "nonlinear": (SimulationConfig(nonlinear=True), 1e-3, None),
    "coarse step, 5 substeps": (SimulationConfig(ore_mode=OreMode.EMPTY), 2.3e-3, None),
    "unbalanced mass at held speed": (
        SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT, start_steady=False), 1e-3,
        Inputs(exciter_speed=80.0, F_y_ext=-500.0)),
    "inputs only": (SimulationConfig(ore_mode=OreMode.INPUTS), 1e-3,
                    Inputs(F_x_ext=100.0, F_y_ext=-3e4, M_ext=50.0)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_plan_equals_steps(case):
    cfg, H, inputs = CASES[case]
    n = 700                      # more than 11 periods: the stroke window fills and slides
    ref_sim, ref = _stepwise(cfg, H, n, inputs)
    sim = ScreenSimulation(cfg)
    plan = sim.plan(H, n, inputs)
    assert plan.n == n
    err = _rel(np.array(plan.rows), ref)
    # the time grid (t0 + j H against a running sum) and the blocked recurrence differ
    # from single steps by round-off; 1e-11 of each output's range is far above it
    assert err.max() < 1e-11, dict(zip(OUTPUT_NAMES, err))
    # the strokes were really computed (not zeros on both sides)
    assert ref[-1, OUTPUT_NAMES.index("stroke_A")] > 1e-3
    # committing part of the plan gives the state of that many steps, and stepping on
    # from there agrees with stepping on from the step-by-step state
    sim.commit(plan, 400)
    ref_sim2, _ = _stepwise(cfg, H, 400, inputs)
    for got, want in ((sim.state.q, ref_sim2.state.q), (sim.state.v, ref_sim2.state.v),
                      (sim.state.a, ref_sim2.state.a)):
        assert np.abs(got - want).max() <= 1e-11 * np.abs(want).max()
    more = sim.plan(H, 300, inputs)
    assert _rel(np.array(more.rows), ref[400:]).max() < 1e-11


def test_plan_does_not_change_the_simulation():
    sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT))
    sim.step(1e-3, Inputs(exciter_speed=99.0))       # a non-empty stroke window
    before = sim.snapshot()
    sim.plan(1e-3, 50, Inputs(exciter_speed=99.0))
    after = sim.snapshot()
    assert np.array_equal(before[0].as_vector(), after[0].as_vector())
    assert before[2] == after[2] and before[1] == after[1]
    assert before[3].size > 0
    assert np.array_equal(before[3], after[3]) and np.array_equal(before[4], after[4])


def test_plan_stops_before_a_diverging_step():
    # Central difference beyond its stability limit (omega h = 2.9 > 2) blows up.
    cfg = SimulationConfig(scheme=Scheme.newmark(0.5, 0.0), h_max=0.15, start_steady=False)
    sim = ScreenSimulation(cfg)
    k = 0
    with pytest.raises(SimulationError):
        while k < 1000:
            sim.step(0.15)
            k += 1
    planner = ScreenSimulation(cfg)
    plan = planner.plan(0.15, 100)
    assert plan.n == k                                   # the good steps only
    planner.commit(plan, plan.n)
    assert np.allclose(planner.state.as_vector(), sim.state.as_vector(), rtol=1e-12, atol=0)
    with pytest.raises(SimulationError, match="diverged"):
        planner.plan(0.15, 1)


def test_plan_with_a_dem_table(tmp_path):
    from test_fmu import _write_test_table
    folder = _write_test_table(tmp_path / "t")
    cfg = SimulationConfig(ore_mode=OreMode.DEM_TABLE, dem_table=load_dem_table(str(folder), 12.0))
    _, ref = _stepwise(cfg, 1e-3, 300)
    plan = ScreenSimulation(cfg).plan(1e-3, 300)
    assert _rel(np.array(plan.rows), ref).max() < 1e-11
    # the replay by phase at the table's own speed is the table's time replay
    table = cfg.dem_table
    t = np.linspace(0.0, 0.3, 17)
    by_phase = table.force(2 * math.pi * 15.75 * t)
    by_time = np.array([table.table.force_at(x) for x in t])
    assert np.allclose(by_phase, by_time, rtol=1e-12, atol=1e-9)


def test_dem_scale_rescales_the_table(tmp_path):
    from test_fmu import _write_test_table
    folder = _write_test_table(tmp_path / "t")
    a, b = load_dem_table(str(folder), 12.0), load_dem_table(str(folder), 6.0)
    ph = np.linspace(0.0, 10.0, 7)
    assert np.allclose(b.force(ph), 0.5 * a.force(ph), rtol=1e-15)
    assert np.allclose(b.mean_force(), 0.5 * a.mean_force(), rtol=1e-15)


class _ShiftedTable:
    """A table whose samples sit a third of an interval off the format's convention."""

    def __init__(self, table):
        self._t = table
        self.metadata = table.metadata
        self.frequency_hz = table.frequency_hz
        self.exciter_angle_at_t0_rad = table.exciter_angle_at_t0_rad
        self.sample_interval_s = table.sample_interval_s
        self.period_total_s = table.period_total_s

    def force_at(self, t):
        return self._t.force_at(t + self._t.sample_interval_s / 3.0)

    def mean_force(self):
        return self._t.mean_force()


def test_dem_replay_on_arrays_equals_force_at(tmp_path):
    from test_fmu import _write_test_table
    from vibscreen.dem_table import load_table
    from vibscreen.simulation import DemTableReplay
    folder = _write_test_table(tmp_path / "t")
    rng = np.random.default_rng(1)
    phase = rng.uniform(-50.0, 500.0, 4000)
    for table, vectorised in ((load_table(folder), True), (_ShiftedTable(load_table(folder)), False)):
        replay = DemTableReplay(table, 12.0)
        assert replay._vectorised is vectorised
        want = np.array([table.force_at(p / replay.omega_table) for p in phase])
        got = replay.force(phase)
        # node times are recomputed as offset + k h: round-off of the interpolation weight
        assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()
