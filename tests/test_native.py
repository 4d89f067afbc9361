"""The compiled kernel against the same file run as Python (vibscreen/kernel.py): the
linear and Newton substeps, the readout, the divergence check and the stroke window, on
the same states and samples, bitwise; and whole runs through both paths in subprocesses.
The kernel is the one source of this arithmetic, so these tests hold the two runs of it
together (the FMU and library tests run on both paths too: test_python_path)."""
from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vibscreen import native
from vibscreen.simulation import ExciterMode, ScreenSimulation, SimulationConfig

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not native.compiled, reason=native.why_not_compiled)
K = native.kernel


def _python_kernel():
    """kernel.py run as Python, beside the compiled module."""
    spec = importlib.util.spec_from_file_location("vibscreen._kernel_as_python",
                                                  Path(K.__file__).with_name("kernel.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.COMPILED is False
    return module


PY = _python_kernel() if native.compiled else None


def _records(sim, kernel):
    """The simulation's model and scheme records, as ``kernel``'s own classes."""
    model = sim.model.constants
    mc = kernel.ModelConstants(**{f: getattr(model, f) for f in K.MODEL_FIELDS})
    scheme = sim.integrator.scheme_constants
    sc = kernel.SchemeConstants(**{f: getattr(scheme, f) for f in K.SCHEME_FIELDS})
    return mc, sc


def test_the_compiled_kernel_is_built_from_the_current_source():
    # pip install -e . builds it (setup.py); a module older than its source would test
    # yesterday's code: reinstall
    so = Path(K.__file__)
    source = so.with_name("kernel.py")
    assert so.suffix == ".so" and K.COMPILED is True
    assert so.stat().st_mtime >= source.stat().st_mtime, \
        f"{so.name} is older than {source.name}: run pip install -e . again"


def test_records_hold_every_field_and_refuse_unknown_ones():
    fields = {f: 1.0 for f in K.MODEL_FIELDS}
    assert len(K.MODEL_FIELDS) == 61 and PY.MODEL_FIELDS == K.MODEL_FIELDS
    for kernel in (K, PY):
        kernel.ModelConstants(**fields)
        with pytest.raises(TypeError, match=r"fields \['m0'\] are missing"):
            kernel.ModelConstants(**{f: 1.0 for f in K.MODEL_FIELDS if f != "m0"})
        with pytest.raises(TypeError, match=r"\['damping'\] are unknown"):
            kernel.ModelConstants(**fields, damping=1.0)


@pytest.mark.parametrize("record", [True, False])
def test_linear_substeps_are_bitwise_the_same_in_both_runs(record):
    sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT))
    integ = sim.integrator
    rng = np.random.default_rng(1)
    z = tuple((rng.standard_normal(9) * [1e-3, 1e-3, 1e-4, 0.1, 0.1, 0.01, 10, 10, 1]).tolist())
    h = 2.5e-4
    F_t = (1e5 * rng.standard_normal(7)).tolist()
    extra = [tuple(v) for v in (1e3 * rng.standard_normal((7, 3))).tolist()]
    step = integ.linear_step(h)
    A, B = integ.linear_recurrence(h)
    s = integ.scheme
    py_step = PY.LinearStep(A[6:9].ravel().tolist(), B[6:9].ravel().tolist(),
                            (B[6:9] @ integ.model.force_direction).tolist(), h, s.beta, s.gamma)
    got = K.linear_substeps(z, step, F_t, extra, record)
    assert got == PY.linear_substeps(z, py_step, F_t, extra, record)
    assert K.linear_substeps(z, step, [], [], record) == PY.linear_substeps(z, py_step, [], [],
                                                                            record)
    # and the recurrence they run is the 9 x 9 one, to round-off
    want = z
    for F, e in zip(F_t, extra):
        want = A @ np.array(want) + B @ (F * integ.model.force_direction + np.array(e))
    assert np.allclose(got[-1], want, rtol=1e-12, atol=1e-15)


def _nonlinear(**kw):
    return ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT,
                                             nonlinear=True, **kw))


@pytest.mark.parametrize("record", [True, False])
def test_newton_substeps_are_bitwise_the_same_in_both_runs(record):
    sim = _nonlinear()
    rng = np.random.default_rng(2)
    # a state well off equilibrium (theta 0.05 rad): several iterations a substep
    z = tuple((rng.standard_normal(9) * [1e-2, 1e-2, 5e-2, 0.3, 0.3, 0.1, 30, 30, 3]).tolist())
    F_t = (2e5 * rng.standard_normal(6)).tolist()
    extra = [tuple(v) for v in (1e4 * rng.standard_normal((6, 3))).tolist()]
    out = [kernel.newton_substeps(*_records(sim, kernel), z, 5e-4, F_t, extra, record)
           for kernel in (K, PY)]
    assert out[0] == out[1]
    assert out[0][1] > 6 and out[0][2] == 0


def test_newton_failures_are_the_same_in_both_runs():
    """A substep that does not converge, and a non-finite residual or theta: the same
    status, substep and residual from both runs."""
    sim = _nonlinear()
    z = (1e-3, 0.0, 1e-3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for F_t, z0, status in (([1e5, math.nan], z, 1),
                            ([1e5, 1e5], z[:2] + (math.inf,) + z[3:], 1)):
        out = [kernel.newton_substeps(*_records(sim, kernel), z0, 5e-4, F_t,
                                      [(0.0, 0.0, 0.0)] * 2, True) for kernel in (K, PY)]
        assert out[0][2:4] == out[1][2:4] and out[0][2] == status
        assert out[0][0] == out[1][0]
    sims = []
    for kernel in (K, PY):
        mc, sc = _records(sim, kernel)
        sc.newton_max_iter = 1.0                     # the first iterate never converges
        sims.append(kernel.newton_substeps(mc, sc, z, 5e-4, [1e5, 1e5],
                                           [(0.0, 0.0, 0.0)] * 2, True))
    assert sims[0] == sims[1] and sims[0][2:4] == (2, 0)


def test_the_readout_and_the_divergence_check_are_the_same_in_both_runs():
    rng = np.random.default_rng(4)
    for nonlinear in (False, True):
        sim = _nonlinear() if nonlinear else ScreenSimulation(SimulationConfig())
        mc = sim.model.constants
        mp = _records(sim, PY)[0]
        states = [tuple(r) for r in (rng.standard_normal((50, 9)) * [1e-3, 1e-3, 1e-3, 0.1,
                                                                      0.1, 0.01, 1, 1, 1]).tolist()]
        applied = [tuple(r) for r in rng.standard_normal((50, 3)).tolist()]
        strokes = [tuple(r) for r in rng.standard_normal((50, 3)).tolist()]
        arrays_in = [np.array(a) for a in (states, applied, strokes)]
        rows = K.readout_rows(mc, *arrays_in, nonlinear)
        assert rows == PY.readout_rows(mp, *arrays_in, nonlinear)
        # a plan's rows are the step's own readout of each state
        assert rows == [K.readout(mc, z, f, s, nonlinear)
                        for z, f, s in zip(states, applied, strokes)]
        assert K.support_points(mc, states, nonlinear) == PY.support_points(mp, states, nonlinear)
        # the array forms plans and analyses read agree with the kernel's readout
        q, v = np.array(states)[:, :3], np.array(states)[:, 3:6]
        motion = sim.model.support_motion(q, v, nonlinear)
        forces = sim.model.support_forces_on_foundation(q, v, nonlinear, motion)
        arrays = np.hstack((motion["A"][0], motion["B"][0], forces["A"], forces["B"]))
        assert np.allclose(np.array(rows)[:, 9:17], arrays, rtol=1e-13, atol=1e-18)
    bad = [(0.0,) * 9, (0.0, 1.5) + (0.0,) * 7, (0.0, 0.0, 0.6) + (0.0,) * 6,
           (0.0,) * 8 + (math.nan,)]
    for kernel in (K, PY):
        assert kernel.first_off_supports(bad[:1], 1.0, 0.5) == -1
        assert [kernel.first_off_supports([bad[0], b], 1.0, 0.5) for b in bad[1:]] == [1] * 3
        rows = np.array(bad)
        assert kernel.first_off_supports_rows(rows[:1], 1.0, 0.5) == -1
        assert [kernel.first_off_supports_rows(rows[[0, k]], 1.0, 0.5)
                for k in (1, 2, 3)] == [1] * 3
        # the rows of a strided view (a plan's step ends among its substeps)
        assert kernel.first_off_supports_rows(np.repeat(rows, 2, axis=0)[1::2], 1.0, 0.5) == 1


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


def _window(kernel):
    from vibscreen import stroke_window as sw
    return kernel.StrokeWindowCore(sw.WINDOW_CAP, sw.WINDOW_KEEP_RAD, sw.WINDOW_MIN_SAMPLES,
                                   sw._RESUM_EVERY)


def test_the_stroke_window_is_bitwise_the_same_in_both_runs_through_growth_resums_and_restores():
    """12 000 steps: growth of the buffers, the running sums recomputed every 8 192
    samples, a restore from export every 997 steps; strokes and state bitwise."""
    c, p = _window(K), _window(PY)
    n_full = 0
    for j, (ph, pts) in enumerate(_samples()):
        c.add(ph, pts)
        p.add(ph, pts)
        assert c.strokes() == p.strokes() and c.full() == p.full(), j
        n_full += c.full()
        if j % 997 == 0:
            state = c.export()
            assert state == p.export(), j
            c, p = _window(K), _window(PY)
            c.load(*state)
            p.load(*state)
    assert n_full > 11000


def test_the_stroke_window_is_orbit_strokes():
    """The window's strokes are orbit.strokes of the samples over the last period (the
    sample before it kept), to round-off."""
    from vibscreen import orbit
    from vibscreen.stroke_window import StrokeWindow
    w, worst = StrokeWindow(), 0.0
    for ph, pts in _samples(4000):
        w.add(ph, pts)
        if not w.full():
            continue
        phase, points = w.phase, w.points
        lo = int(np.searchsorted(phase, phase[-1] - 2 * math.pi, side="left"))
        want = orbit.strokes(points[lo:], points[lo - 1] if lo > 0 else None)
        got = w.strokes()
        worst = max(worst, abs(got[0] - want[0][0]) / want[0][0],
                    abs(got[1] - want[1][0]) / want[1][0])
        assert abs(got[2] - want[0][1]) < 1e-9
    assert worst < 1e-12, worst


def test_the_window_refuses_malformed_samples_naming_them():
    w = _window(K)
    with pytest.raises(ValueError, match="2 phases but 1 points"):
        w.add([0.0, 0.1], [(0.0, 0.0, 0.0, 0.0)])
    with pytest.raises((ValueError, TypeError)):
        w.add([0.0], [(0.0, 0.0, 0.0)])
    with pytest.raises(ValueError, match="lo = 5 is invalid"):
        w.load([0.0], [0.0] * 4, 5, [0.0] * 4, [0.0] * 10, 0, [0.0] * 3)


_RUN = r'''
import json, math, sys
sys.path.insert(0, sys.argv[1])
if sys.argv[3] == "no-cython":
    sys.modules["cython"] = None        # a host without Cython: import cython fails
from vibscreen import native
from vibscreen.simulation import ExciterMode, Inputs, ScreenSimulation, SimulationConfig
sim = ScreenSimulation(SimulationConfig(exciter=ExciterMode.UNBALANCED_INPUT,
                                        start_steady=False, nonlinear=sys.argv[2] == "1"))
rows = []
for k in range(1500):
    sim.step(1e-3, Inputs(exciter_speed=min(99.0, 0.2 * k), F_y_ext=100.0 * math.sin(0.1 * k)))
    rows.append([x.hex() for x in sim.output_row()])
print(json.dumps([native.compiled, rows]))
'''


@pytest.mark.parametrize("nonlinear", ["0", "1"])
def test_a_run_on_the_compiled_path_is_the_python_run_bitwise(nonlinear):
    """A run-up with inputs changing every step (each step taken alone), in three
    processes: compiled, as Python, and as Python where Cython is not installed (the
    kernel's annotations then mean nothing: _cython_shim). Every output of every step
    bitwise."""
    out = []
    for env, cython in (({}, "cython"), ({"VIBSCREEN_NATIVE": "0"}, "cython"),
                        ({"VIBSCREEN_NATIVE": "0"}, "no-cython")):
        run = subprocess.run([sys.executable, "-c", _RUN, str(ROOT / "fmu_src"), nonlinear,
                              cython], capture_output=True, text=True, timeout=300,
                             env={**os.environ, "VIBSCREEN_NATIVE": "1", **env})
        assert run.returncode == 0, run.stderr[-2000:]
        out.append(json.loads(run.stdout))
    assert [o[0] for o in out] == [True, False, False]
    assert out[0][1] == out[1][1] == out[2][1]


def test_the_case2_force_is_the_tables_interpolation_bitwise_in_both_runs():
    """The family's force in the kernel (kernel.FamilyForce) is the members' table force
    (DemForceTable.force_at, rescaled) weighted by the family's weights, bitwise, between
    and beyond the runs' holdups; compiled and as Python alike."""
    from vibscreen.dem_catalogue import DEFAULT_TABLE_NAME, load_family
    family = load_family(DEFAULT_TABLE_NAME, 12.0)
    py = PY.FamilyForce([PY.TableReplay(*m.table.replay_samples(), 1.0 / m.omega_table,
                                        m.factor) for m in family.members])
    rng = np.random.default_rng(5)
    phases = rng.uniform(-10.0, 1e4, 300).tolist()
    for holdup in (0.0, 1000.0, family.holdups_kg[1], 7000.0, 2 * family.holdups_kg[-1]):
        weights = family.weights(holdup)
        want, want_share = [], []
        for phase in phases:
            fx = fy = m = 0.0
            for member, w in zip(family.members, weights):
                if w:
                    a = member.force_at_phase(phase)
                    fx, fy, m = fx + w * a[0], fy + w * a[1], m + w * a[2]
            want.append((fx + 1.0, fy - 2.0, m + 3.0))
            # a regime's pulsation p scales the tables' sum, then the held forces are added
            want_share.append((0.7 * fx + 1.0, 0.7 * fy - 2.0, 0.7 * m + 3.0))
        for kernel in (family.kernel, py):
            assert kernel.forces(phases, weights, (1.0, -2.0, 3.0), 1.0) == want
            assert kernel.forces(phases, weights, (1.0, -2.0, 3.0), 0.7) == want_share
