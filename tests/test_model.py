"""The model itself: parameters, Case 1 loading, K/C/M, nonlinear tangents, Table 2."""
import math

import numpy as np
import pytest

from vibscreen import (TABLE4_ORE, ParameterError, ScreenModel, loaded_screen, reference_loaded_screen,
                       ore_from_particles, reference_deck_geometry, reference_empty_screen)
from vibscreen.loading import OreProperties
from vibscreen.steady_state import periodic_steady_state

EMPTY = reference_empty_screen()
LOADED = loaded_screen(EMPTY, TABLE4_ORE)


@pytest.mark.parametrize("name,value", [
    ("M", 0.0), ("M", -1.0), ("I", float("nan")), ("K_ax", 0.0), ("K_by", -5.0),
    ("C_ay", -1.0), ("alpha", -1e-9), ("alpha", math.pi + 1e-9), ("beta", -1.6),
    ("f", 0.0), ("F", -1.0), ("a", float("inf")),
])
def test_invalid_parameter_is_named(name, value):
    with pytest.raises(ParameterError) as err:
        reference_empty_screen(**{name: value})
    assert err.value.name == name
    assert f"parameter {name} = " in str(err.value) and "expected" in str(err.value)


def test_supports_must_be_apart():
    with pytest.raises(ParameterError, match="a \\+ b"):
        reference_empty_screen(a=-2.0, b=1.0)


@pytest.mark.parametrize("alpha", [0.0, 0.3, math.pi / 2, math.radians(135.0), math.pi])
@pytest.mark.parametrize("beta", [-math.pi / 2, 0.0, math.pi / 2])
def test_angles_at_the_ends_of_their_ranges_give_the_geometrys_moment_arm(alpha, beta):
    """alpha in [0, pi] and beta in [-pi/2, pi/2], ends included (issue 14: they were
    declared but refused). The loaded screen's exciter moment arm is the geometry's: the
    line of action through (a, h + p) of the empty screen (AB frame, from A), direction
    (cos alpha, sin alpha), about the loaded cm (a', h')."""
    empty = reference_empty_screen(alpha=alpha, beta=beta)
    loaded = loaded_screen(empty, TABLE4_ORE)
    arm = -loaded.p * math.cos(alpha)                    # ScreenModel's moment arm
    geometric = ((empty.a - loaded.a) * math.sin(alpha)
                 - (empty.h + empty.p - loaded.h) * math.cos(alpha))
    # p' carries (a' - a) tan(alpha), 1.6e16 x 0.12 m at alpha = pi/2: times cos(alpha) it
    # comes back to 0.12 m to a few ulps of p' cos(alpha)
    assert arm == pytest.approx(geometric, rel=1e-12, abs=1e-15)
    model = ScreenModel(loaded)
    assert np.all(np.isfinite(model.K)) and np.all(np.isfinite(model.force_direction))


def test_table4_reproduced_from_table3_and_ore():
    # Table 4 as printed (I restored to 646 402: the printed 64640 lost a digit).
    table4 = dict(M=27992.0, I=646402.0, h=0.2368, a=2.1754, b=3.7746, p=1.2418)
    for key, expected in table4.items():
        assert getattr(LOADED, key) == pytest.approx(expected, rel=5e-4), key
    assert reference_loaded_screen() == LOADED


def test_ore_from_particles_by_hand():
    # Two particles, hand computation of (1a)-(1f) for the reference screen and deck.
    deck = reference_deck_geometry()
    m = np.array([2.0, 1.0])
    r = np.array([0.01, 0.02])
    x = np.array([1.0, 4.0])
    y = np.array([1.0, 0.7])
    ore = ore_from_particles(m, r, x, y, EMPTY, deck, scale=12.0)
    M = 3.0
    xc, yc = (2 * 1.0 + 4.0) / 3, (2 * 1.0 + 0.7) / 3
    own = 0.4 * (2 * 0.01 ** 2 + 1 * 0.02 ** 2)
    I = own + 2 * ((1 - xc) ** 2 + (1 - yc) ** 2) + ((4 - xc) ** 2 + (0.7 - yc) ** 2)
    cb, tb = math.cos(EMPTY.beta), math.tan(EMPTY.beta)
    a_ore = 2.054 + 3.896 + 1.065 - xc / cb
    h_ore = (yc - (0.960 - xc * tb)) / cb - (0.932 - 0.298)
    assert ore.M_ore == pytest.approx(12 * M, rel=1e-14)
    assert ore.I_ore == pytest.approx(12 * I, rel=1e-14)
    assert ore.a_ore == pytest.approx(a_ore, rel=1e-14)
    assert ore.h_ore == pytest.approx(h_ore, rel=1e-14)
    paper = ore_from_particles(m, r, x, y, EMPTY, deck, particle_inertia="paper")
    assert paper.I_ore - I == pytest.approx(0.6 * (2 * 0.01 ** 2 + 0.02 ** 2), rel=1e-12)


def test_ore_properties_reject_nonphysical():
    with pytest.raises(ParameterError, match="M_ore"):
        OreProperties(M_ore=-1.0, I_ore=1.0, a_ore=1.0, h_ore=0.0)


@pytest.mark.parametrize("params", [EMPTY, LOADED], ids=["empty", "loaded"])
def test_K_C_symmetric_positive_definite(params):
    model = ScreenModel(params)
    for mat in (model.K, model.C):
        assert np.allclose(mat, mat.T, rtol=0, atol=1e-12 * np.abs(mat).max())
        assert np.linalg.eigvalsh(mat).min() > 0
    freqs = model.natural_frequencies_hz()
    print(f"natural frequencies ({'empty' if params is EMPTY else 'loaded'}): "
          + ", ".join(f"{f_:.4f} Hz" for f_ in freqs))
    # The support modes the issue names: about 1.8-3.3 Hz.
    assert 1.5 < freqs[0] and freqs[-1] < 3.5


def test_printed_variant_is_not_symmetric():
    K_printed, _ = ScreenModel(LOADED).printed_linear_matrices()
    assert abs(K_printed[1, 2] - K_printed[2, 1]) > 1e6   # the y-theta coupling dropped
    # model.md: the y-theta coupling is about 9.4e6 N/rad for the empty screen
    assert ScreenModel(EMPTY).K[1, 2] == pytest.approx(9.4e6, rel=0.02)


@pytest.mark.parametrize("params", [EMPTY, LOADED], ids=["empty", "loaded"])
def test_nonlinear_jacobians_at_rest_are_K_and_C(params):
    model = ScreenModel(params)
    f, K_t, C_t = model.internal_force((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    # sums of terms ~1e7 N m cancel at rest: round-off ~1e-9 N m remains
    assert np.max(np.abs(f)) < 1e-6
    np.testing.assert_allclose(K_t, model.K, rtol=1e-8, atol=1e-8 * np.abs(model.K).max())
    np.testing.assert_allclose(C_t, model.C, rtol=1e-8, atol=1e-8 * np.abs(model.C).max())


def test_analytic_tangent_matches_finite_differences_away_from_rest():
    model = ScreenModel(LOADED)
    q = np.array([3e-3, -2e-3, 0.05])
    v = np.array([0.2, -0.1, 0.8])
    _, K_t, C_t = model.internal_force(q, v)
    for j in range(3):
        for which, mat in (("q", K_t), ("v", C_t)):
            eps = 1e-6
            dp, dm = np.zeros(3), np.zeros(3)
            dp[j], dm[j] = eps, -eps
            if which == "q":
                fp = model.internal_force(q + dp, v)[0]
                fm = model.internal_force(q + dm, v)[0]
            else:
                fp = model.internal_force(q, v + dp)[0]
                fm = model.internal_force(q, v + dm)[0]
            fd = (np.array(fp) - np.array(fm)) / (2 * eps)
            # central differences: truncation ~ eps^2 * |f'''|, round-off ~ 1e-16 |f| / eps
            np.testing.assert_allclose(np.array(mat)[:, j], fd, rtol=1e-6,
                                       atol=1e-6 * np.abs(mat).max())


def test_table2_motion_of_the_loaded_screen():
    """X0, Y0 of Table 2 are the peak-to-peak motion of the cm (parameter card)."""
    model = ScreenModel(LOADED)
    ss = periodic_steady_state(model, LOADED.F, LOADED.omega)
    x_pp_mm, y_pp_mm = 2e3 * abs(ss.Q[0]), 2e3 * abs(ss.Q[1])
    print(f"cm peak-to-peak x {x_pp_mm:.4f} mm (Table 2: 7.5732), y {y_pp_mm:.4f} mm (6.5003)")
    assert x_pp_mm == pytest.approx(7.5732, rel=0.02)
    assert y_pp_mm == pytest.approx(6.5003, rel=0.02)
    # Direction of motion from Table 2: amplitudes with phases 92.0178 and 90 degrees
    # (x_dem mirrored): the cm moves along the line at 180 - atan(Y0 / X0) from +x.
    t = np.linspace(0, 1 / LOADED.f, 4001)
    q = ss.q(t)
    from vibscreen.orbit import stroke
    _, angle = stroke(q[:, :2])
    table2_angle = 180.0 - math.degrees(math.atan2(6.5003, 7.5732))
    assert math.degrees(angle) == pytest.approx(table2_angle, abs=0.5)


def test_nonlinear_forces_equal_a_direct_sum_over_the_supports():
    """The model sums the supports through precomputed moments; sum them one by one here."""
    model = ScreenModel(LOADED.replace(K_ay=0.6 * LOADED.K_ay, C_bx=3e4))
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(size=3) * (5e-3, 5e-3, 0.3)
        v = rng.normal(size=3) * (0.5, 0.5, 2.0)
        c, s = math.cos(q[2]), math.sin(q[2])
        total = np.zeros(3)
        for sp in model.supports:
            lever = np.array([c * sp.r_x - s * sp.r_y, s * sp.r_x + c * sp.r_y])
            u = q[:2] + lever - (sp.r_x, sp.r_y)
            w = v[:2] + v[2] * np.array([-lever[1], lever[0]])
            f = -np.array([sp.K_x, sp.K_y]) * u - np.array([sp.C_x, sp.C_y]) * w
            total += (f[0], f[1], lever[0] * f[1] - lever[1] * f[0])
        scale = np.abs(total).max()
        np.testing.assert_allclose(model.internal_force(q, v)[0], -total, rtol=0, atol=1e-12 * scale + 1e-6)


def test_a_bed_carried_off_the_cm_moves_as_case_1s_loaded_body():
    """Table 4's ore kept apart (loading.BedMass, the empty screen's coordinates) and the
    same ore merged into the body by equations (2a)-(2g) are one rigid body described
    from two points: the same natural frequencies, and the same support motion under the
    exciter, steady (closed form) and from rest (Newmark is invariant under a constant
    change of coordinates, so to round-off)."""
    from vibscreen.loading import BedMass
    from vibscreen.integrators import Integrator, Load, Scheme
    bed = BedMass.of_ore(EMPTY, TABLE4_ORE)
    apart = ScreenModel(EMPTY, bed)
    merged = ScreenModel(loaded_screen(EMPTY, TABLE4_ORE))
    assert np.allclose(apart.natural_frequencies_hz(), merged.natural_frequencies_hz(),
                       rtol=1e-12, atol=0.0)
    # the bed's cm is where (2b)-(2d) put the ore: from the empty cm, a_ore - a along AB
    loaded = loaded_screen(EMPTY, TABLE4_ORE)
    shift = np.array([bed.r_x_m, bed.r_y_m]) * TABLE4_ORE.M_ore / loaded.M
    cb, sb = math.cos(EMPTY.beta), math.sin(EMPTY.beta)
    assert shift @ (cb, sb) == pytest.approx(loaded.a - EMPTY.a, abs=1e-14)
    assert shift @ (-sb, cb) == pytest.approx(loaded.h - EMPTY.h, abs=1e-14)
    strokes = []
    for model in (apart, merged):
        ss = periodic_steady_state(model, EMPTY.F, EMPTY.omega)
        t = np.linspace(0.0, 1.0 / EMPTY.f, 257)
        q = np.array([ss.q(tk) for tk in t])
        strokes.append(np.ptp(model.support_motion(q, 0 * q, False)["A"][0], axis=0))
    assert np.allclose(strokes[0], strokes[1], rtol=1e-11, atol=0.0)
    motions = []
    for model in (apart, merged):
        integ = Integrator(model, Scheme.average_acceleration(), 5e-4)
        load = Load(lambda t: EMPTY.F * np.sin(EMPTY.omega * np.asarray(t)))
        state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
        state, (times, Z) = integ.advance(state, 0.5, load, record=True)
        motions.append(model.support_motion(Z[:, 0:3], Z[:, 3:6], False)["B"][0])
    scale = np.abs(motions[1]).max()
    assert np.abs(motions[0] - motions[1]).max() < 1e-10 * scale
