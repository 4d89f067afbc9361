"""vibscreen.planner: plans (what the FMU hands out) against step-by-step stepping, and the
Stepper the FMU calls, without an FMU."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from vibscreen.dem_catalogue import load_replay as load_dem_table
from vibscreen.integrators import Scheme, SimulationError
from vibscreen.planner import commit, compute_plan
from vibscreen.stepper import Stepper, StepRejected
from vibscreen.simulation import (OUTPUT_NAMES, ExciterMode, Inputs, OreMode, ScreenSimulation,
                                  SimulationConfig)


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
    plan = compute_plan(sim, H, n, inputs)
    assert plan.n == n
    err = _rel(np.array(plan.rows), ref)
    # the time grid (t0 + j H against a running sum) and the blocked recurrence differ
    # from single steps by round-off; 1e-11 of each output's range is far above it
    assert err.max() < 1e-11, dict(zip(OUTPUT_NAMES, err))
    # the strokes were really computed (not zeros on both sides)
    assert ref[-1, OUTPUT_NAMES.index("stroke_A")] > 1e-3
    # committing part of the plan gives the state of that many steps, and stepping on
    # from there agrees with stepping on from the step-by-step state
    commit(sim, plan, 400)
    ref_sim2, _ = _stepwise(cfg, H, 400, inputs)
    for got, want in ((sim.state.q, ref_sim2.state.q), (sim.state.v, ref_sim2.state.v),
                      (sim.state.a, ref_sim2.state.a)):
        assert np.abs(got - want).max() <= 1e-11 * np.abs(want).max()
    more = compute_plan(sim, H, 300, inputs)
    assert _rel(np.array(more.rows), ref[400:]).max() < 1e-11


def test_plan_does_not_change_the_simulation():
    sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT))
    sim.step(1e-3, Inputs(exciter_speed=99.0))       # a non-empty stroke window
    before = sim.snapshot()
    compute_plan(sim, 1e-3, 50, Inputs(exciter_speed=99.0))
    after = sim.snapshot()
    assert len(before["window"]["phase"]) > 0
    assert before == after                   # plain data: compared exactly, window included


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
    plan = compute_plan(planner, 0.15, 100)
    assert plan.n == k                                   # the good steps only
    commit(planner, plan, plan.n)
    assert np.allclose(planner.state.as_vector(), sim.state.as_vector(), rtol=1e-12, atol=0)
    with pytest.raises(SimulationError, match="diverged"):
        compute_plan(planner, 0.15, 1)


def test_plan_with_a_dem_table(tmp_path):
    from test_fmu import _write_test_table
    folder = _write_test_table(tmp_path / "t")
    cfg = SimulationConfig(ore_mode=OreMode.DEM_TABLE, dem_table=load_dem_table(str(folder), 12.0))
    _, ref = _stepwise(cfg, 1e-3, 300)
    plan = compute_plan(ScreenSimulation(cfg), 1e-3, 300)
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

    def replay_samples(self):
        *columns, offset, inv_h = self._t.replay_samples()
        return (*columns, offset - self._t.sample_interval_s / 3.0, inv_h)

    def mean_force(self):
        return self._t.mean_force()


def test_dem_replay_on_arrays_equals_force_at(tmp_path):
    from test_fmu import _write_test_table
    from vibscreen.dem_catalogue import load_table
    from vibscreen.dem_replay import DemTableReplay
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


def test_single_steps_in_plain_floats_equal_the_plans():
    """The one-step path (plain floats, inputs changing every step) against a plan of the
    same steps where they repeat: one recurrence, two round-offs."""
    cfg = SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT, nonlinear=True,
                           start_steady=False)
    a, b = ScreenSimulation(cfg), ScreenSimulation(cfg)
    for k in range(300):                          # a run-up fed per step
        a.step(1e-3, Inputs(exciter_speed=0.3 * k, F_y_ext=-10.0 * k))
        b.step(1e-3, (-0.0, -10.0 * k, 0.0, 0.3 * k))
    assert a.snapshot() == b.snapshot()           # Inputs or a plain sequence: the same
    rows = []
    for _ in range(200):
        a.step(1e-3)
        rows.append(a.output_row())
    plan = compute_plan(b, 1e-3, 200)
    assert _rel(np.array(plan.rows), np.array(rows)).max() < 1e-11


def test_stepper_plans_grow_and_any_change_takes_a_step_alone():
    cfg = SimulationConfig()
    stepper, sim = Stepper(ScreenSimulation(cfg)), ScreenSimulation(cfg)
    t, H = 0.0, 1e-3
    lengths, got, want = [], [], []
    for k in range(1200):
        inputs = [0.0, -500.0 if 600 <= k < 603 else 0.0, 0.0, 0.0]
        got.append(stepper.step(t, H, inputs))
        sim.step(H, inputs)
        want.append(sim.output_row())
        t += H
        lengths.append(0 if stepper._plan is None else stepper._plan.n)
    # plans (blocked recurrence, vectorised window) against single steps, as above
    assert _rel(np.array(got), np.array(want)).max() < 1e-11
    # 1, 2, 4, ... 512 while nothing changes; a change takes its steps alone
    assert max(lengths) == 512 and lengths[600] == 0 and lengths[603] == 0
    snap = stepper.snapshot()
    again = Stepper(ScreenSimulation(cfg))
    again.restore(snap)
    rows = [stepper.step(t + j * H, H, [0.0] * 4) for j in range(50)]
    assert rows == [again.step(t + j * H, H, [0.0] * 4) for j in range(50)]
    for bad, words in (((t, 0.0), "step size"), ((t + 1.0, H), "must start where"),):
        with pytest.raises(StepRejected, match=words):
            stepper.step(*bad, [0.0] * 4)
    with pytest.raises(StepRejected, match="F_x_ext"):
        stepper.step(stepper.t, H, [math.nan, 0.0, 0.0, 0.0])
