"""Responses: linear against nonlinear, against the independent references, orbits."""
import math

import numpy as np
import pytest

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen import orbit
from vibscreen.excitation import SpeedProfile, UnbalancedMassExciter
from vibscreen.steady_state import periodic_steady_state

EMPTY = reference_empty_screen()
LOADED = loaded_screen(EMPTY, TABLE4_ORE)


def run(params, nonlinear, load, t_end, h=2.5e-4, q0=None, v0=None):
    model = ScreenModel(params)
    integ = Integrator(model, Scheme.average_acceleration(), h, nonlinear=nonlinear)
    state = integ.initial_state(0.0, np.zeros(3) if q0 is None else q0,
                                np.zeros(3) if v0 is None else v0, load)
    _, (t, Z) = integ.advance(state, t_end, load, record=True)
    return model, t, Z


def test_model_difference_shrinks_as_force_squared():
    diffs = []
    scales = np.array([1.0, 0.5, 0.25, 0.125])
    for s in scales:
        p = LOADED.replace(F=s * LOADED.F)
        load = Load(lambda t, p=p: p.F * np.sin(p.omega * t))
        _, _, Z_lin = run(p, False, load, 0.5)
        _, _, Z_nl = run(p, True, load, 0.5)
        diffs.append(np.max(np.abs(Z_nl[:, 0:3] - Z_lin[:, 0:3])))
    order = np.polyfit(np.log(scales), np.log(diffs), 1)[0]
    print("|nonlinear - linear| " + ", ".join(f"{d:.3e}" for d in diffs) + f" m; fitted exponent {order:.3f}")
    assert abs(order - 2.0) < 0.05


def _periodic_outputs(model, t, Z, nonlinear, period, n_last=1):
    sel = orbit.last_whole_periods(t, period, n_last)
    mo = model.support_motion(Z[sel, 0:3], Z[sel, 3:6], nonlinear)
    sA, angA = orbit.stroke(mo["A"][0])
    sB, _ = orbit.stroke(mo["B"][0])
    return sA, sB, angA, orbit.theta_amplitude(Z[sel, 2])


def test_nominal_stroke_linear_and_nonlinear_agree():
    model = ScreenModel(LOADED)
    ss = periodic_steady_state(model, LOADED.F, LOADED.omega)
    load = Load(lambda t: LOADED.F * np.sin(LOADED.omega * t))
    T = 1 / LOADED.f
    out = {}
    for nl in (False, True):
        # 3 s lets the small transient of the nonlinear model's own mean offset decay
        m, t, Z = run(LOADED, nl, load, 3.0, q0=ss.q(0.0), v0=ss.v(0.0))
        out[nl] = _periodic_outputs(m, t, Z, nl, T)
    for k, name in enumerate(("stroke A", "stroke B")):
        rel = abs(out[True][k] / out[False][k] - 1)
        print(f"{name}: linear {out[False][k]*1e3:.5f} mm, nonlinear {out[True][k]*1e3:.5f} mm, rel {rel:.2e}")
        assert rel < 1e-3
    # the discrete steady state is the closed form one to O((omega h)^2 / 12) ~ 2e-4
    mo = model.support_motion(ss.q(np.linspace(0, T, 2001)), ss.v(np.linspace(0, T, 2001)), False)
    assert out[False][0] == pytest.approx(orbit.stroke(mo["A"][0])[0], rel=5e-4)


def startup_run(nonlinear, t_end=5.0, ramp_s=4.0, h=2.5e-4, unbalance_scale=1.0):
    m_e = LOADED.unbalance_kg_m * unbalance_scale
    ex = UnbalancedMassExciter(m_e, SpeedProfile.ramp(0.0, ramp_s, LOADED.omega))
    return run(LOADED, nonlinear, Load(ex.force), t_end, h=h), ex


def test_startup_matches_independent_nonlinear_reference(reference):
    cols, header = reference("case1_nonlinear_startup")
    (model, t, Z), ex = startup_run(True, h=2.5e-4)
    idx = np.searchsorted(t, cols["t"][1:] - 1e-12)
    for k, name in enumerate(("x", "y", "theta")):
        ref = cols[name][1:]
        err = np.max(np.abs(Z[idx, k] - ref)) / np.max(np.abs(ref))
        print(f"start-up {name}: max error {err:.2e} of its peak")
        # Newmark at h = 2.5e-4 s, omega h = 0.025: the forced response's error is about
        # (omega h)^2 / 12 = 5e-5 (measured 3e-5); bound 1e-4
        assert err < 1e-4
    # and the phase was integrated exactly: compare at the end
    assert ex.phase(5.0) == pytest.approx(cols["exciter_phase"][-1], rel=1e-10)


def startup_model_difference(unbalance_scale, window_s=0.1):
    """Per window of a start-up: (start, theta amplitude, relative difference at A)."""
    (m_lin, t, Z_lin), _ = startup_run(False, unbalance_scale=unbalance_scale)
    (m_nl, _, Z_nl), _ = startup_run(True, unbalance_scale=unbalance_scale)
    rows = []
    for t0 in np.arange(0.0, t[-1] - window_s + 1e-9, window_s):
        sel = (t > t0) & (t <= t0 + window_s)
        uA_lin = m_lin.support_motion(Z_lin[sel, 0:3], Z_lin[sel, 3:6], False)["A"][0]
        uA_nl = m_nl.support_motion(Z_nl[sel, 0:3], Z_nl[sel, 3:6], True)["A"][0]
        diff = np.max(np.abs(uA_nl - uA_lin)) / np.max(np.abs(uA_lin))
        rows.append((t0, 0.5 * np.ptp(Z_nl[sel, 2]), diff))
    return np.array(rows)


def test_startup_reports_where_linear_model_stops_being_enough():
    """Start-ups with a growing unbalance: where do the models first differ by 1 %?"""
    nominal = startup_model_difference(1.0)
    print(f"nominal start-up: largest theta amplitude {nominal[:, 1].max():.3e} rad, "
          f"largest model difference at A {nominal[:, 2].max() * 100:.2f} %")
    assert nominal[:, 1].max() > 1e-4          # the run-up does rock the screen
    assert nominal[:, 2].max() < 0.01          # paper: the linear model is enough at nominal
    first = None
    for scale in (1.5, 2.0, 2.5, 3.0, 4.0, 6.0):
        rows = startup_model_difference(scale)
        over = np.flatnonzero(rows[:, 2] > 0.01)
        if over.size:
            t0, theta_amp, diff = rows[over[0]]
            first = (scale, t0, theta_amp, diff)
            break
    assert first is not None
    print(f"the models first differ by more than 1 % ({first[3]*100:.2f} %) at a theta amplitude of "
          f"{first[2]:.3e} rad (unbalance x{first[0]:g}, window starting t = {first[1]:.1f} s)")
    assert 1e-4 < first[2] < 5e-3


def test_stroke_of_an_ellipse():
    t = np.linspace(0, 1, 97, endpoint=False)
    ang = math.radians(40.0)
    a, b = 5e-3, 0.4e-3
    u = a * np.cos(2 * math.pi * t + 0.3)
    w = b * np.sin(2 * math.pi * t + 0.3)
    xy = np.column_stack((u * math.cos(ang) - w * math.sin(ang), u * math.sin(ang) + w * math.cos(ang)))
    s, direction = orbit.stroke(xy)
    # 97 samples a period: parabolic refinement leaves ~ (2 pi / 97)^4 / 48 of the stroke
    assert s == pytest.approx(2 * a, rel=1e-6)
    assert math.degrees(direction) == pytest.approx(40.0, abs=1e-6)


@pytest.mark.parametrize("n", [64, 127, 254])
def test_stroke_of_an_ellipse_cut_anywhere(n):
    """A one-period window cuts the orbit at any phase: an extreme at the window's edge is
    refined too (from the inner samples), so the error stays O(h^3) wherever the cut falls
    (before the fix, edges cost (pi / n)^2 / 2: 1.2e-4 at n = 127)."""
    ang = math.radians(40.0)
    a, b = 5e-3, 1.5e-3
    worst = 0.0
    for offset in np.linspace(0.0, 1.0, 400, endpoint=False):
        t = (np.arange(n) + offset) / n
        u, w = a * np.cos(2 * math.pi * t), b * np.sin(2 * math.pi * t)
        xy = np.column_stack((u * math.cos(ang) - w * math.sin(ang),
                              u * math.sin(ang) + w * math.cos(ang)))
        worst = max(worst, abs(orbit.stroke(xy)[0] / (2 * a) - 1.0))
    bound = 2.0 * (2.0 * math.pi / n) ** 3 / 6.0 * 0.25   # a parabola's O(h^3) remainder
    print(f"n = {n}: worst stroke error over 400 cuts {worst:.2e} (bound {bound:.2e})")
    assert worst < bound


def test_spectrum_in_orders_of_running_speed():
    f = 15.75
    dt = 1 / (f * 64)
    t = np.arange(64 * 10) * dt
    x = 2.0 + 3.0 * np.sin(2 * math.pi * f * t) + 0.5 * np.cos(2 * math.pi * 2 * f * t)
    orders, amp = orbit.amplitude_spectrum(x, dt, f)
    assert amp[0] == pytest.approx(2.0)
    assert amp[np.argmin(abs(orders - 1))] == pytest.approx(3.0)
    assert amp[np.argmin(abs(orders - 2))] == pytest.approx(0.5)


def test_speed_profile_phase_is_exact():
    prof = SpeedProfile([0.0, 1.0, 3.0], [0.0, 10.0, 10.0])
    assert float(prof.phase(0.5)) == pytest.approx(0.5 * 10.0 * 0.5 ** 2)
    assert float(prof.phase(2.0)) == pytest.approx(5.0 + 10.0)
    assert float(prof.phase(4.0)) == pytest.approx(5.0 + 20.0 + 10.0)
    with pytest.raises(ValueError, match="must increase"):
        SpeedProfile([0.0, 0.0], [1.0, 2.0])


def test_held_speed_input_keeps_second_order(reference):
    """Speed fed per communication step (as an FMU importer does): still order 2 in h.

    Each step holds its midpoint speed, so the phase is exact for the ramp; the force
    jumps at communication points, and the step restarts Newmark's acceleration there.
    """
    from vibscreen.simulation import ExciterMode, Inputs, OreMode, ScreenSimulation, SimulationConfig
    cols, _ = reference("case1_nonlinear_startup")
    n_steps, H = 3000, 1e-3
    ref = cols["theta"][1:n_steps + 1]
    ramp = SpeedProfile.ramp(0.0, 4.0, LOADED.omega)
    errors = []
    for h_max in (1e-3, 5e-4):
        sim = ScreenSimulation(SimulationConfig(
            ore_mode=OreMode.WITH_SCREEN, nonlinear=True, exciter=ExciterMode.UNBALANCED_INPUT,
            h_max=h_max, start_steady=False))
        theta = np.empty(n_steps)
        for k in range(n_steps):
            sim.step(H, Inputs(exciter_speed=float(ramp.speed((k + 0.5) * H))))
            theta[k] = sim.state.q[2]
        errors.append(np.max(np.abs(theta - ref)) / np.max(np.abs(ref)))
    order = math.log2(errors[0] / errors[1])
    print("held speed per 1 ms step: theta errors " + ", ".join(f"{e:.3e}" for e in errors) + f"; order {order:.2f}")
    assert abs(order - 2.0) < 0.15
    assert errors[1] < 2e-4


def test_small_h_max_still_reports_strokes():
    """A period of 15.75 Hz at h_max = 1e-5 s is 6350 substeps: the window must hold them."""
    from vibscreen.parameters import ParameterError
    from vibscreen.simulation import ScreenSimulation, SimulationConfig
    sim = ScreenSimulation(SimulationConfig(h_max=1e-5))
    for _ in range(70):
        sim.step(1e-3)
    stroke_A = sim.outputs()["stroke_A"]
    model = ScreenModel(LOADED)
    ss = periodic_steady_state(model, LOADED.F, LOADED.omega)
    t = np.linspace(0, 1 / LOADED.f, 2001)
    exact = orbit.stroke(model.support_motion(ss.q(t), ss.v(t), False)["A"][0])[0]
    assert stroke_A == pytest.approx(exact, rel=1e-5)    # Newmark at h = 1e-5: ~1e-7
    with pytest.raises(ParameterError, match="h_max"):
        ScreenSimulation(SimulationConfig(h_max=5e-7))
