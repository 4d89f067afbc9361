"""vibscreen.stroke_window.StrokeWindow (running sums, one argmax a step) against orbit.strokes
on the same samples, through a start-up transient (extremes at the window's edges) and a
snapshot/restore."""
from __future__ import annotations

import numpy as np

from vibscreen import orbit
from vibscreen.simulation import ExciterMode, Inputs, ScreenSimulation, SimulationConfig
from vibscreen.stroke_window import TWO_PI


def _orbit_strokes(window):
    """The rule StrokeWindow implements, written with orbit.strokes on its samples."""
    phase, points = window.phase, window.points
    if not window.full():
        return (0.0, 0.0, 0.0)
    lo = int(np.argmax(phase >= phase[-1] - TWO_PI))
    (s_a, ang_a), (s_b, _) = orbit.strokes(points[lo:], points[lo - 1] if lo > 0 else None)
    return (s_a, s_b, ang_a)


def test_window_equals_orbit_strokes_through_a_transient_and_a_restore():
    sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT,
                                            start_steady=False))
    worst = 0.0
    for k in range(1500):                       # a run-up from rest: orbits still growing
        sim.step(1e-3, Inputs(exciter_speed=min(99.0, 0.2 * k)))
        got, want = sim.stroke_window.strokes(), _orbit_strokes(sim.stroke_window)
        if want[0] > 0.0:
            worst = max(worst, abs(got[0] - want[0]) / want[0], abs(got[1] - want[1]) / want[1],
                        abs(got[2] - want[2]))
    print(f"StrokeWindow vs orbit.strokes over 1500 run-up steps: worst {worst:.1e}")
    # running sums against a fresh scatter, and the projection about the origin against
    # one about the window's mean: round-off of sums of ~130-1000 samples
    assert worst < 1e-11
    snap = sim.snapshot()
    again = ScreenSimulation(sim.config)
    again.restore(snap)
    for _ in range(300):
        sim.step(1e-3, Inputs(exciter_speed=99.0))
        again.step(1e-3, Inputs(exciter_speed=99.0))
    assert sim.snapshot() == again.snapshot()      # bitwise, running sums included
