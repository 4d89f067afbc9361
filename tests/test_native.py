"""vibscreen._native (the compiled one-step path) against the Python code it follows:
the stroke window (PyStrokeWindow) and the linear Newmark substeps, on the same samples and
states; bitwise where the operations are the same, to round-off where numpy's matrix
product and pairwise sums take the Python side's."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from vibscreen import integrators, native, stroke_window
from vibscreen.simulation import ExciterMode, Inputs, ScreenSimulation, SimulationConfig
from vibscreen.stroke_window import NativeStrokeWindow, PyStrokeWindow

pytestmark = pytest.mark.skipif(native.native is None, reason=native.why_not_native)


def test_the_compiled_module_is_built_from_the_current_source():
    # pip install -e . builds it (setup.py); a module older than its source would test
    # yesterday's code: reinstall
    so = Path(native.native.__file__)
    source = Path(stroke_window.__file__).with_name("_native.c")
    assert so.stat().st_mtime >= source.stat().st_mtime, \
        f"{so.name} is older than {source.name}: run pip install -e . again"
    assert stroke_window.StrokeWindow is NativeStrokeWindow


def _samples(n_steps=12000, seed=3):
    """Support points of an orbit that grows, turns and shrinks (a run-up and a
    coast-down), 1 to 3 substeps a step at an uneven phase rate, as a screen's step gives
    them: extremes at the window's edges on many steps."""
    rng = np.random.default_rng(seed)
    phase, steps = 0.0, []
    for j in range(n_steps):
        k = int(rng.integers(1, 4))
        rows_ph, rows_pt = [], []
        for _ in range(k):
            phase += 0.05 + 0.02 * math.sin(1e-3 * j)
            r = 1e-3 + 5e-3 * math.sin(math.pi * j / n_steps)
            turn = 0.3 * math.sin(2e-4 * j)
            c, s = math.cos(phase), math.sin(phase)
            ax, ay = r * c * math.cos(turn) - 0.2 * r * s * math.sin(turn), \
                r * c * math.sin(turn) + 0.2 * r * s * math.cos(turn)
            rows_ph.append(phase)
            rows_pt.append((ax + 1e-4, ay - 2e-4, 0.9 * ax - 0.1 * ay, 1.1 * ay + 0.05 * ax))
        steps.append((rows_ph, rows_pt))
    return steps


def test_native_window_equals_the_python_window_through_growth_resums_and_restores():
    py, c = PyStrokeWindow(), NativeStrokeWindow()
    worst = 0.0
    for j, (ph, pts) in enumerate(_samples()):
        py.add(ph, pts)
        c.add(ph, pts)
        a, b = py.strokes(), c.strokes()
        assert py.full() == c.full()
        if a[0] > 0.0:
            worst = max(worst, abs(a[0] - b[0]) / a[0], abs(a[1] - b[1]) / a[1],
                        abs(a[2] - b[2]))
        else:
            assert b == (0.0, 0.0, 0.0)
        if j == 7000:          # each restored from the other's snapshot mid-run
            sp, sc = py.snapshot(), c.snapshot()
            assert sp["phase"] == sc["phase"] and sp["points"] == sc["points"]
            assert sp["lo"] == sc["lo"] and sp["since_resum"] == sc["since_resum"]
            py, c = PyStrokeWindow(), NativeStrokeWindow()
            py.restore(sc)
            c.restore(sp)
    print(f"native vs Python stroke window over 12 000 steps (~24 000 samples, two "
          f"resums): worst {worst:.1e}")
    # the running sums start and restart from each side's resum (numpy's pairwise sums
    # against a loop), and the projections go through numpy's matrix product against
    # plain products: round-off of sums of ~130 samples
    assert worst < 1e-12
    assert np.array_equal(py.phase, c.phase) and np.array_equal(py.points, c.points)


def test_native_window_snapshot_restores_bitwise():
    w = NativeStrokeWindow()
    steps = _samples(3000)
    for ph, pts in steps[:2000]:
        w.add(ph, pts)
    again = NativeStrokeWindow()
    again.restore(w.snapshot())
    for ph, pts in steps[2000:]:
        w.add(ph, pts)
        again.add(ph, pts)
        assert w.strokes() == again.strokes()
    assert w.snapshot() == again.snapshot()


def test_native_window_refuses_malformed_samples_naming_them():
    w = NativeStrokeWindow()
    with pytest.raises(ValueError, match="2 phases but 1 points"):
        w.add([0.0, 0.1], [(0.0, 0.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match="has 3 numbers: expected 4"):
        w.add([0.0], [(0.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match="version"):
        w.restore(dict(version=99))
    with pytest.raises(ValueError, match="2 phases but 1 points"):
        PyStrokeWindow().add([0.0, 0.1], [(0.0, 0.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match=r"keep_rad = 1\.0 are invalid"):
        native.native.StrokeWindowCore(65536, 1.0, 8, 8192)


def test_native_window_holds_its_samples_while_a_number_converts():
    """A sample list changed by a number's __float__ in the middle of add: the window reads
    the samples it was given (a tuple of them), not freed memory."""
    class Sly:                       # not a float: PyFloat_AsDouble calls __float__
        def __float__(self):
            pts.clear()
            return 0.5
    pts = [(0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (Sly(), 0.0, 0.0, 0.0)]
    w = NativeStrokeWindow()
    w.add([0.0, 0.1, 0.2], pts)
    assert w.points.tolist()[2] == [0.5, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="lo = 5 is invalid"):
        w.restore(dict(version=1, phase=[0.0], points=[[0.0] * 4], lo=5, centre=[0.0] * 4,
                       sums=[0.0] * 10, since_resum=0, strokes=[0.0] * 3))


@pytest.mark.parametrize("record", [True, False])
def test_native_linear_substeps_are_the_python_substeps_bitwise(record):
    sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT))
    integ = sim.integrator
    rng = np.random.default_rng(1)
    z = tuple((rng.standard_normal(9) * [1e-3, 1e-3, 1e-4, 0.1, 0.1, 0.01, 10, 10, 1]).tolist())
    h = 2.5e-4
    F_t = (1e5 * rng.standard_normal(7)).tolist()
    extra = [tuple(v) for v in (1e3 * rng.standard_normal((7, 3))).tolist()]
    assert integrators._native is not None
    got = integ._linear_substeps(z, h, F_t, extra, record)
    want = integ._py_linear_substeps(z, h, F_t, extra, record)
    assert got == want
    assert integ._linear_substeps(z, h, [], [], record) == integ._py_linear_substeps(
        z, h, [], [], record)


def test_a_run_with_the_compiled_path_is_the_python_run():
    """A run-up with inputs changing every step: states bitwise, strokes to round-off."""
    def run(use_native):
        saved = integrators._native
        integrators._native = native.native if use_native else None
        try:
            sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT,
                                                    start_steady=False))
            sim.stroke_window = NativeStrokeWindow() if use_native else PyStrokeWindow()
            rows = []
            for k in range(2000):
                sim.step(1e-3, Inputs(exciter_speed=min(99.0, 0.2 * k),
                                      F_y_ext=100.0 * math.sin(0.1 * k)))
                rows.append(sim.output_row())
            return np.array(rows)
        finally:
            integrators._native = saved
    a, b = run(False), run(True)
    strokes = slice(a.shape[1] - 3, None)
    assert np.array_equal(a[:, :strokes.start], b[:, :strokes.start])
    scale = np.abs(a[:, strokes]).max(axis=0)
    assert np.all(np.abs(a[:, strokes] - b[:, strokes]).max(axis=0) <= 1e-13 * scale)


def _nonlinear_integrator(**kw):
    sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT,
                                            nonlinear=True))
    integ = sim.integrator
    if kw:
        integ = integrators.Integrator(integ.model, integ.scheme, integ.h_max,
                                       nonlinear=True, **kw)
    return integ


@pytest.mark.parametrize("record", [True, False])
def test_native_newton_substeps_are_the_python_substeps_bitwise(record):
    integ = _nonlinear_integrator()
    rng = np.random.default_rng(2)
    # a state well off equilibrium (theta 0.05 rad): several iterations a substep
    z = tuple((rng.standard_normal(9) * [1e-2, 1e-2, 5e-2, 0.3, 0.3, 0.1, 30, 30, 3]).tolist())
    h = 5e-4
    F_t = (2e5 * rng.standard_normal(6)).tolist()
    extra = [tuple(v) for v in (1e4 * rng.standard_normal((6, 3))).tolist()]
    t_load = [1.0 + (k + 0.5) * h for k in range(6)]
    got = integ._newton_substeps(z, h, F_t, extra, t_load, record)
    n_native = integ.newton_iterations
    want = integ._py_newton_substeps(z, h, F_t, extra, t_load, record)
    assert got == want
    assert n_native > 6 and integ.newton_iterations == 2 * n_native


def test_native_newton_failures_are_the_python_failures():
    """A substep that does not converge, and a non-finite residual: the same exception,
    time and residual from both, and the iteration count left as it was."""
    integ = _nonlinear_integrator(newton_max_iter=1)   # the first iterate never converges
    z = (1e-3, 0.0, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    args = (z, 5e-4, [1e5, 1e5], [(0.0, 0.0, 0.0)] * 2, [2.0, 2.0005], True)
    messages = []
    for run in (integ._newton_substeps, integ._py_newton_substeps):
        with pytest.raises(integrators.NewtonConvergenceError) as err:
            run(*args)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and integ.newton_iterations == 0
    integ = _nonlinear_integrator()
    args = (z, 5e-4, [1e5, math.nan], [(0.0, 0.0, 0.0)] * 2, [2.0, 2.0005], True)
    messages = []
    for run in (integ._newton_substeps, integ._py_newton_substeps):
        with pytest.raises(integrators.DivergenceError) as err:
            run(*args)
        messages.append(str(err.value))
    assert messages[0] == messages[1] and "non-finite residual" in messages[0]
