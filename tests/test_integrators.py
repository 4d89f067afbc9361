"""The stepper: order, energy, stability limits, numerical damping, Newton errors."""
import math

import numpy as np
import pytest

from vibscreen import (TABLE4_ORE, DivergenceError, Integrator, Load, NewtonConvergenceError, Scheme,
                       ScreenModel, loaded_screen, reference_empty_screen)
from vibscreen.integrators import substep_count
from vibscreen.steady_state import periodic_steady_state

EMPTY = reference_empty_screen()
LOADED = loaded_screen(EMPTY, TABLE4_ORE)
UNDAMPED = LOADED.replace(C_ax=0.0, C_bx=0.0, C_ay=0.0, C_by=0.0)


def exciter_load(p):
    return Load(lambda t: p.F * np.sin(p.omega * t))


def _fmt(values):
    return "[" + ", ".join(f"{v:.3e}" for v in values) + "]"


def fitted_order(hs, errors):
    return np.polyfit(np.log(hs), np.log(errors), 1)[0]


def steady_state_error(scheme, h, t_end=0.5):
    """Max error of q against the closed-form steady state over [0, t_end]."""
    model = ScreenModel(LOADED)
    ss = periodic_steady_state(model, LOADED.F, LOADED.omega)
    integ = Integrator(model, scheme, h)
    load = exciter_load(LOADED)
    state = integ.initial_state(0.0, ss.q(0.0), ss.v(0.0), load)
    _, (t, Z) = integ.advance(state, t_end, load, record=True)
    return np.max(np.abs(Z[:, 0:3] - ss.q(t)) / np.abs(ss.Q))


def test_substep_count():
    assert substep_count(1e-3, 1e-3) == 1
    assert substep_count(3 * 0.1, 0.1) == 3       # 0.30000000000000004 / 0.1
    assert substep_count(1.0000001e-3, 1e-3) == 2
    assert substep_count(2.5e-4, 1e-3) == 1


def test_average_acceleration_order_2_against_closed_form():
    T = 1 / LOADED.f
    hs = T / np.array([32, 64, 128, 256])
    errs = [steady_state_error(Scheme.average_acceleration(), h) for h in hs]
    order = fitted_order(hs, errs)
    print(f"average acceleration: errors {_fmt(errs)}, fitted order {order:.3f}")
    assert abs(order - 2.0) < 0.1


def test_damped_newmark_drops_to_order_1():
    gamma = 0.6
    scheme = Scheme.newmark(gamma, 0.25 * (gamma + 0.5) ** 2)
    T = 1 / LOADED.f
    hs = T / np.array([64, 128, 256, 512])
    errs = [steady_state_error(scheme, h) for h in hs]
    order = fitted_order(hs, errs)
    print(f"Newmark gamma=0.6: fitted order {order:.3f}")
    assert abs(order - 1.0) < 0.1


@pytest.mark.parametrize("scheme", [Scheme.hht(0.8), Scheme.generalized_alpha(0.8)],
                         ids=lambda s: s.name)
def test_alpha_methods_are_second_order(scheme):
    T = 1 / LOADED.f
    hs = T / np.array([32, 64, 128, 256])
    errs = [steady_state_error(scheme, h) for h in hs]
    assert abs(fitted_order(hs, errs) - 2.0) < 0.1


def test_order_2_against_independent_reference(reference):
    cols, header = reference("case1_linear")
    model = ScreenModel(LOADED)
    load = exciter_load(LOADED)
    errs = []
    hs = np.array([1e-3, 5e-4, 2.5e-4, 1.25e-4])
    for h in hs:
        integ = Integrator(model, Scheme.average_acceleration(), h)
        state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
        state = integ.advance(state, 1.0, load)
        ref = np.array([cols["x"][-1], cols["y"][-1], cols["theta"][-1]])
        scale = np.abs(np.column_stack((cols["x"], cols["y"], cols["theta"]))).max(axis=0)
        errs.append(np.max(np.abs(state.q - ref) / scale))
    order = fitted_order(hs, errs)
    print(f"against solve_ivp (rtol 1e-12): errors {_fmt(errs)}, order {order:.3f}")
    assert abs(order - 2.0) < 0.1
    assert errs[-1] < 1e-4


def test_average_acceleration_keeps_energy_over_100000_steps():
    model = ScreenModel(UNDAMPED)
    integ = Integrator(model, Scheme.average_acceleration(), 1e-3)
    state = integ.initial_state(0.0, [1e-3, -2e-3, 1e-4], [0.0, 0.0, 0.0], Load())
    _, (t, Z) = integ.advance(state, 100.0, Load(), record=True)
    assert Z.shape[0] == 100_000
    q, v = Z[:, 0:3], Z[:, 3:6]
    energy = 0.5 * np.einsum("ni,ij,nj->n", v, model.M, v) + 0.5 * np.einsum("ni,ij,nj->n", q, model.K, q)
    drift = np.max(np.abs(energy - energy[0])) / energy[0]
    print(f"relative energy drift over 1e5 steps: {drift:.2e}")
    # round-off of 1e5 steps with ~1e-16 per step, a few thousand times the unit round-off
    assert drift < 1e-11


def _grows(scheme, omega_h, steps=400):
    model = ScreenModel(UNDAMPED)
    w_max = 2 * math.pi * model.natural_frequencies_hz()[-1]
    integ = Integrator(model, scheme, omega_h / w_max)
    state = integ.initial_state(0.0, [1e-3, 1e-3, 1e-4], [0.0, 0.0, 0.0], Load())
    try:
        _, (t, Z) = integ.advance(state, steps * omega_h / w_max, Load(), record=True)
    except DivergenceError:      # the stepper refuses states beyond 1 km: unbounded growth
        return math.inf
    return np.max(np.abs(Z[:, 0:3]), axis=0).max() / 1e-3


@pytest.mark.parametrize("scheme,limit", [
    (Scheme.central_difference(), 2.0),
    (Scheme.linear_acceleration(), 2.0 * math.sqrt(3.0)),
])
def test_conditional_stability_threshold_on_the_screen(scheme, limit):
    below, above = _grows(scheme, 0.98 * limit), _grows(scheme, 1.02 * limit)
    print(f"{scheme.name}: growth {below:.3g} at 0.98 limit, {above:.3g} at 1.02 limit")
    # bounded: an undamped, stable scheme keeps the amplitude (measured growth 1.14, the
    # modes beating); unbounded: past the limit the state leaves the supports (1 km -> inf)
    assert below < 2.0
    assert above > 1e6


def _modal_amplification(scheme, omega_h):
    """3x3 amplification matrix of the stiffest undamped mode, (q, v, a) of that mode."""
    import scipy.linalg
    model = ScreenModel(UNDAMPED)
    w2, phi = scipy.linalg.eigh(model.K, model.M)
    integ = Integrator(model, scheme, 1.0)
    A, _ = integ.linear_recurrence(omega_h / math.sqrt(w2[-1]))
    T = scipy.linalg.block_diag(phi, phi, phi)
    A_modal = np.linalg.solve(T, A @ T)
    idx = [2, 5, 8]
    return A_modal[np.ix_(idx, idx)]


@pytest.mark.parametrize("rho", [0.0, 0.3, 0.5, 0.8, 1.0])
def test_generalized_alpha_reaches_rho_inf(rho):
    """At omega h -> infinity all three roots of generalised-alpha meet at -rho_inf.

    A triple root is split by round-off as eps^(1/3) ~ 5e-6 whatever the matrix's accuracy,
    so the roots are checked through the characteristic polynomial's coefficients, which
    are well conditioned: (lambda + rho)^3 = lambda^3 + 3 rho lambda^2 + 3 rho^2 lambda + rho^3.
    """
    B = _modal_amplification(Scheme.generalized_alpha(rho), 1e9)
    trace = np.trace(B)
    minors = sum(np.linalg.det(B[np.ix_(p, p)]) for p in ([0, 1], [0, 2], [1, 2]))
    det = np.linalg.det(B)
    assert trace == pytest.approx(-3 * rho, abs=1e-6)
    assert minors == pytest.approx(3 * rho ** 2, abs=1e-6)
    assert det == pytest.approx(-rho ** 3, abs=1e-6)
    assert np.max(np.abs(np.linalg.eigvals(B))) == pytest.approx(rho, abs=2e-5)


@pytest.mark.parametrize("rho", [0.6, 0.7, 0.9, 1.0])
def test_hht_reaches_rho_inf(rho):
    # HHT's double principal root meets -rho_inf (rho_inf = 1/2 is generalised-alpha(1/2),
    # a triple root, checked above).
    B = _modal_amplification(Scheme.hht(rho), 1e9)
    assert np.max(np.abs(np.linalg.eigvals(B))) == pytest.approx(rho, abs=1e-6)


def test_average_acceleration_has_no_numerical_damping():
    for omega_h in (0.1, 10.0, 1e6):
        B = _modal_amplification(Scheme.average_acceleration(), omega_h)
        assert np.max(np.abs(np.linalg.eigvals(B))) == pytest.approx(1.0, abs=1e-9)


def test_invalid_schemes_are_named():
    with pytest.raises(ValueError, match="rho_inf = 0.2"):
        Scheme.hht(0.2)
    with pytest.raises(ValueError, match="beta = 1.7"):
        Scheme.newmark(0.5, 1.7)
    with pytest.raises(ValueError, match="h_max = 0"):
        Integrator(ScreenModel(LOADED), Scheme.average_acceleration(), 0.0)


def test_linear_block_scan_equals_single_steps():
    model = ScreenModel(LOADED)
    integ = Integrator(model, Scheme.generalized_alpha(0.7), 1e-4)
    load = exciter_load(LOADED)
    s0 = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
    s = s0
    for _ in range(100):
        s = integ.advance(s, 1e-4, load)
    s_block = integ.advance(s0, 100e-4, load)
    np.testing.assert_allclose(s_block.as_vector(), s.as_vector(), rtol=1e-10,
                               atol=1e-12 * np.abs(s.as_vector()).max())


def test_newton_failure_names_time_residual_and_iterations():
    model = ScreenModel(LOADED)
    integ = Integrator(model, Scheme.average_acceleration(), 1e-3, nonlinear=True,
                       newton_tol_N=1e-30, newton_max_iter=3)
    load = exciter_load(LOADED)
    state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
    with pytest.raises(NewtonConvergenceError) as err:
        integ.advance(state, 1e-3, load)
    assert err.value.iterations == 3
    assert "t = 0.001 s" in str(err.value) and "residual" in str(err.value)


def _threshold(scheme, lo=0.5, hi=10.0):
    """omega h where the undamped oscillator's spectral radius first exceeds 1 (bisection)."""
    from vibscreen.integrators import spectral_radius
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if spectral_radius(scheme, mid) > 1.0 + 1e-9:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("scheme,limit", [
    (Scheme.central_difference(), 2.0),
    (Scheme.linear_acceleration(), 2.0 * math.sqrt(3.0)),
])
def test_spectral_radius_threshold(scheme, limit):
    found = _threshold(scheme)
    print(f"{scheme.name}: spectral radius exceeds 1 at omega h = {found:.6f} (theory {limit:.6f})")
    assert found == pytest.approx(limit, rel=0.02)


def test_a_screen_thrown_off_its_supports_is_reported():
    """1000x the unbalance would throw the screen a metre: an error, not a trajectory."""
    from vibscreen.excitation import SpeedProfile, UnbalancedMassExciter
    model = ScreenModel(LOADED)
    ex = UnbalancedMassExciter(1000 * LOADED.unbalance_kg_m, SpeedProfile.ramp(0.0, 4.0, LOADED.omega))
    integ = Integrator(model, Scheme.average_acceleration(), 1e-3, nonlinear=True)
    state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), Load(ex.force))
    with pytest.raises(DivergenceError, match="left its supports") as err:
        for _ in range(1000):
            state = integ.advance(state, 0.01, Load(ex.force))
    assert 0.3 < err.value.t < 0.4
    assert abs(state.q[0]) < 1.0          # the last good state is what the caller holds


@pytest.mark.parametrize("n_steps", [31, 32, 33, 64 * 32 + 5, 3 * 64 * 32])
def test_linear_long_runs_equal_recorded_runs(n_steps):
    """The end-only path (grouped block chain) equals the recorded path's last state."""
    model = ScreenModel(LOADED)
    integ = Integrator(model, Scheme.average_acceleration(), 1e-4)
    load = exciter_load(LOADED)
    s0 = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
    end = integ.advance(s0, n_steps * 1e-4, load)
    _, (_, Z) = integ.advance(s0, n_steps * 1e-4, load, record=True)
    np.testing.assert_allclose(end.as_vector(), Z[-1], rtol=1e-9, atol=1e-12 * np.abs(Z[-1]).max())


@pytest.mark.parametrize("scheme", [Scheme.average_acceleration(), Scheme.hht(0.8),
                                    Scheme.generalized_alpha(0.8)], ids=lambda s: s.name)
def test_nonlinear_alpha_methods_are_second_order(scheme):
    """The nonlinear Newton path of each scheme, against a run at a 16x finer step."""
    from vibscreen.excitation import SpeedProfile, UnbalancedMassExciter
    model = ScreenModel(LOADED)
    ex = UnbalancedMassExciter(3 * LOADED.unbalance_kg_m, SpeedProfile.ramp(0.0, 2.0, LOADED.omega))
    load = Load(ex.force)

    def theta_at_end(h):
        integ = Integrator(model, scheme, h, nonlinear=True)
        s = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
        return integ.advance(s, 2.0, load).q

    fine = theta_at_end(1e-3 / 16)
    e1 = np.max(np.abs(theta_at_end(1e-3) - fine))
    e2 = np.max(np.abs(theta_at_end(5e-4) - fine))
    order = math.log2(e1 / e2)
    assert abs(order - 2.0) < 0.15
