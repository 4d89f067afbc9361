"""Planning: stepping ahead while the step size and the inputs hold.

A run is a deterministic function of the state, the step size and the held inputs, so
steps that repeat (same H, same inputs) can be computed many at once:
``compute_plan(sim, H, n, inputs)`` is what n calls of ``sim.step(H, inputs)`` would give,
vectorised (the linear recurrence in blocks, the stroke window's twin over all steps,
the kernel's readout of every step end); nothing in ``sim`` changes. ``commit(sim, plan,
k)`` makes the state that after its first k steps. The policy that decides when to plan
is ``vibscreen.stepper.Stepper``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .blas import single_threaded_blas
from .integrators import SimulationError, substep_count
from .native import kernel
from .simulation import ScreenSimulation, check_inputs
from .stroke_window import window_strokes

__all__ = ["Plan", "compute_plan", "commit"]


@dataclass
class Plan:
    """Communication steps computed ahead by ``compute_plan``.

    ``t[j]``, ``Z[j]`` (q, v, a) and ``rows[j]`` (the outputs in OUTPUT_NAMES order, plain
    floats) are the state after step j + 1. The stroke window after step j + 1 is
    ``win_*[firsts[j]:ends[j] + 1]``. ``t_start`` and ``exciter_start`` are the origin.
    """

    H: float
    n: int
    inputs: tuple
    t_start: float
    exciter_start: tuple
    t: np.ndarray
    Z: np.ndarray
    rows: list
    win_phase: np.ndarray
    win_points: np.ndarray
    ends: np.ndarray
    firsts: np.ndarray
    # ore holdup (ore_mode 2) at the start of each step and after the last: step j applies
    # the tables' force at holdups_kg[j], the outputs after it report holdups_kg[j + 1];
    # None when the holdup is the simulation's own, held
    holdups_kg: list | None = None


def compute_plan(sim: ScreenSimulation, H: float, n: int, inputs=None,
                 holdups_kg=None) -> Plan:
    """The next n communication steps of H seconds with the inputs held, in one go.

    The result is what n calls of ``sim.step(H, inputs)`` would give (to round-off: the
    time grid is t + j H instead of a running sum, and the linear recurrence runs in
    blocks), but the work is vectorised over all steps. Nothing in ``sim`` changes.
    Raises like ``step`` if the first step fails; a failure later in the plan shortens
    it (``plan.n``) to the steps before it. ``holdups_kg`` (n + 1 values): the ore holdup
    at the start of each step and after the last, when the feed moves it (``Stepper``).
    """
    if not (math.isfinite(H) and H > 0):
        raise ValueError(f"step H = {H!r} is invalid: expected a finite step > 0 s")
    if n < 1:
        raise ValueError(f"plan length n = {n!r} is invalid: expected >= 1 steps")
    held = sim.inputs if inputs is None else check_inputs(inputs)
    changed = tuple(held) != tuple(sim.inputs)
    if holdups_kg is not None and len(holdups_kg) != n + 1:
        raise ValueError(f"holdups_kg has {len(holdups_kg)} values; expected n + 1 = {n + 1}")
    with single_threaded_blas(), sim.trial(held):
        return _plan(sim, H, n, tuple(held), changed, holdups_kg)


def _plan(sim: ScreenSimulation, H: float, n: int, held: tuple, changed: bool,
          holdups=None) -> Plan:
    integ, model, ex = sim.integrator, sim.model, sim.exciter
    t_start = sim.t
    exciter_start = ex.state()
    steps = np.arange(1, n + 1, dtype=float)
    t_comm = t_start + steps * H                         # end of each step
    t_comm[0] = t_start + H                              # as step() computes it
    m = substep_count(H, integ.h_max)
    h = H / m
    sub = np.arange(1, m + 1, dtype=float)
    t_begin = np.concatenate(([t_start], t_comm[:-1]))
    t_load = (t_begin[:, None] + (sub - integ.scheme.alpha_f) * h).ravel()
    t_sub = (t_begin[:, None] + sub * h).ravel()           # end of each substep
    # The speed is held over the whole plan, so the phase is linear in t from the
    # current phase: one begin_step for all n steps.
    ex.begin_step(t_start, held[3], 0.0)
    z0 = sim.start_of_step(changed)
    F_t = sim.load.exciter(t_load)
    if holdups is None:
        extra = sim.load.extra(t_load)
    else:
        extra = sim.applied_forces(t_load, np.repeat(np.asarray(holdups[:n], dtype=float), m))
    if not (np.all(np.isfinite(F_t)) and np.all(np.isfinite(extra))):
        raise SimulationError(f"the load is not finite in the steps from t = {t_start:.9g} s")
    if sim.nonlinear:
        try:
            Z = np.array(integ.run_substeps(list(z0), h, F_t.tolist(), extra.tolist(), t_load))
        except SimulationError:
            if n == 1:
                raise
            # Plan fewer steps (half, recursively, down to one): the caller reaches the
            # failing step one step at a time and gets the error with the state before
            # it intact.
            return _plan(sim, H, max(1, n // 2), held, changed, _cut(holdups, max(1, n // 2)))
    else:
        forces = F_t[:, None] * model.force_direction + extra
        Z = integ._run_linear(np.array(z0), h, forces, True)
    Zc = Z[m - 1::m]                                     # state at each step end
    # the criterion of every stepping path: non-finite, or off the supports
    first_bad = kernel.first_off_supports_rows(Zc, integ.max_displacement_m,
                                               integ.max_rotation_rad)
    if first_bad >= 0:
        if first_bad == 0:
            integ.check_state(float(t_comm[0]), Zc[0].tolist())     # raises its message
        return _plan(sim, H, first_bad, held, changed, _cut(holdups, first_bad))
    nonlinear = sim.nonlinear
    motion_sub = model.support_motion(Z[:, 0:3], Z[:, 3:6], nonlinear)
    pts_sub = np.hstack((motion_sub["A"][0], motion_sub["B"][0]))
    phase_sub = np.asarray(ex.phase(t_sub), dtype=float)
    window = sim.stroke_window
    old_phase, old_points = window.phase, window.points
    win_phase = np.concatenate((old_phase, phase_sub))
    win_points = np.concatenate((old_points, pts_sub))
    ends = old_phase.size + m * np.arange(1, n + 1) - 1
    strokes, firsts = window_strokes(win_phase, win_points, ends)
    applied = sim.applied_forces(t_comm, None if holdups is None else
                                 np.asarray(holdups[1:n + 1], dtype=float))
    # the outputs as a step taken alone reads them (ScreenSimulation.output_row)
    rows = kernel.readout_rows(model.constants, Zc, applied, strokes, nonlinear)
    return Plan(H=H, n=n, inputs=held, t_start=t_start, exciter_start=exciter_start,
                t=t_comm, Z=Zc, rows=rows, win_phase=win_phase,
                win_points=win_points, ends=ends, firsts=firsts,
                holdups_kg=None if holdups is None else list(holdups[:n + 1]))


def _cut(holdups, n):
    return None if holdups is None else holdups[:n + 1]


def commit(sim: ScreenSimulation, plan: Plan, k: int):
    """Make the state of ``sim`` that after the first k (1 <= k <= plan.n) steps of ``plan``."""
    if not 1 <= k <= plan.n:
        raise ValueError(f"commit k = {k!r} is invalid: expected 1 <= k <= {plan.n}")
    j = k - 1
    sim.set_state(float(plan.t[j]), plan.Z[j].tolist(), plan.inputs)
    ex = sim.exciter
    ex.set_state(plan.exciter_start)
    ex.begin_step(plan.t_start, plan.inputs[3], 0.0)
    ex.end_step(float(plan.t[j]))
    e, f = int(plan.ends[j]), int(plan.firsts[j])
    sim.stroke_window.set_samples(plan.win_phase[f:e + 1], plan.win_points[f:e + 1])
    if plan.holdups_kg is not None:
        # last: a holdup that changes the carried mass takes the acceleration again at
        # the state's time, with the exciter there
        sim.ore_holdup_kg = plan.holdups_kg[k]
