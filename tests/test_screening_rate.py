"""The fines' rate law (vibscreen.dem.screening_rate) against closed forms."""
import math

import numpy as np
import pytest

from vibscreen.dem.screening_rate import RateLaw, class_flow, fit_rate_law


def test_class_flow_is_the_closed_form_of_a_fed_strip():
    """A source S over [0, a], then none, at constant k and v: G = S/lam (1 - e^(-lam x))
    on the strip, then G(a) e^(-lam (x - a)); the mass is the integral of G / v."""
    S, a, k, v, length = 2.0, 0.6, 0.5, 0.3, 8.4
    lam = k / v
    edges = np.linspace(0.0, length, 15)           # 0.6 m bins: the strip is the first
    src = np.where(edges[:-1] < a, S, 0.0)
    f = class_flow(edges, src, k, v)
    g_a = S / lam * (1.0 - math.exp(-lam * a))
    assert f.over_end_kg_s == pytest.approx(g_a * math.exp(-lam * (length - a)), rel=1e-12)
    # mass on the strip: int_0^a G/v dx; beyond: G(a)/(lam v) (1 - e^(-lam (L - a)))
    held_strip = S / (lam * v) * (a - (1.0 - math.exp(-lam * a)) / lam)
    held_rest = g_a / (lam * v) * (1.0 - math.exp(-lam * (length - a)))
    dx = np.diff(edges)
    assert f.mass_kg_per_m[0] * dx[0] == pytest.approx(held_strip, rel=1e-12)
    assert f.holdup_kg(edges) == pytest.approx(held_strip + held_rest, rel=1e-12)
    # what comes in goes out, through the deck or over its end
    assert f.passed_kg_s(edges) + f.over_end_kg_s == pytest.approx(S * a, rel=1e-12)
    # and the passage is k times the mass, bin by bin
    np.testing.assert_allclose(f.passed_kg_s_per_m, k * f.mass_kg_per_m, rtol=1e-10)


def test_class_flow_without_passage_carries_everything_to_the_end():
    edges = np.linspace(0.0, 2.0, 5)
    f = class_flow(edges, [1.0, 0.0, 0.0, 0.0], 0.0, [0.2, 0.4, 0.4, 0.5], inflow_kg_s=0.3)
    assert f.over_end_kg_s == pytest.approx(0.8, rel=1e-12)
    assert f.passed_kg_s(edges) == pytest.approx(0.0, abs=1e-15)
    # first bin: inflow 0.3 plus a source rising to 0.5 over it, at 0.2 m/s
    assert f.mass_kg_per_m[0] == pytest.approx((0.3 + 0.25) / 0.2, rel=1e-12)
    assert f.mass_kg_per_m[3] == pytest.approx(0.8 / 0.5, rel=1e-12)


@pytest.mark.parametrize("bad, match", [
    (dict(speed_m_s=[0.3, 0.0]), "speed 0.0 in the bin 0.5..1 m"),
    (dict(rate_per_s=[-0.1, 0.2]), "rate -0.1 in the bin 0..0.5 m"),
    (dict(source_kg_s_per_m=[math.nan, 0.0]), "source nan"),
    (dict(inflow_kg_s=-1.0), "inflow -1.0 kg/s"),
])
def test_class_flow_refuses_bad_input(bad, match):
    args = dict(edges_m=[0.0, 0.5, 1.0], source_kg_s_per_m=[1.0, 0.0], rate_per_s=[0.1, 0.2],
                speed_m_s=[0.3, 0.3])
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        class_flow(**args)


def test_rate_law_fit_recovers_a_power_law():
    L = np.array([8.0, 12.0, 20.0, 28.0, 35.0, 3.0])
    k_true = 0.5 * (L / 20.0) ** -1.2
    m = np.array([3.0, 5.0, 6.0, 4.0, 2.0, 0.01])   # the last bin holds too little
    law, rec = fit_rate_law(L, m, k_true * m, min_mass_kg_per_m=0.1)
    assert rec["bins"] == [0, 1, 2, 3, 4]
    assert law.alpha == pytest.approx(1.2, rel=1e-10)
    np.testing.assert_allclose(law.rate_per_s(L[:5]), k_true[:5], rtol=1e-10)
    # a bed thinner than any it was fitted over takes the thinnest one's rate
    assert law.thinnest_load_kg_per_m == 8.0
    assert law.rate_per_s([3.0, 0.0]) == pytest.approx([k_true[0], k_true[0]], rel=1e-10)
    assert rec["rms_log_residual"] == pytest.approx(0.0, abs=1e-10)
    flat, _ = fit_rate_law(L, m, k_true * m, 0.1, depth_dependent=False)
    assert flat.alpha == 0.0
    assert flat.k_ref_per_s == pytest.approx((k_true * m)[:5].sum() / m[:5].sum(), rel=1e-12)
    # one bin: no span, so no power of the bed; its own rate
    one, rec = fit_rate_law(L, m, k_true * m, min_mass_kg_per_m=5.5)
    assert one.alpha == 0.0 and one.k_ref_per_s == pytest.approx(k_true[2], rel=1e-12)
    assert "alpha" in rec["terms_fixed"]
    with pytest.raises(ValueError, match="no bin holds at least 7.0 kg/m"):
        fit_rate_law(L, m, k_true * m, min_mass_kg_per_m=7.0)
    with pytest.raises(ValueError, match="bed load"):
        RateLaw(0.5, 20.0, 1.0).rate_per_s([-1.0])


def test_rate_law_fit_separates_the_bed_from_the_blinding_spheres():
    """k = k_ref (L/L_ref)^-alpha exp(-beta (B - B_ref)): both terms come back from bins
    whose bed and blinding loads vary independently; a law that falls with blinding
    needs the blinding load, and loads that vary together cannot be separated."""
    L = np.array([8.0, 12.0, 20.0, 28.0, 35.0, 16.0])
    B = np.array([4.0, 5.5, 3.0, 1.0, 0.2, 0.0])
    law_true = RateLaw(0.3, 20.0, -0.4, 0.55, 2.0)
    m = np.array([3.0, 5.0, 6.0, 4.0, 2.0, 1.0])
    P = law_true.rate_per_s(L, B) * m
    law, rec = fit_rate_law(L, m, P, 0.1, blinding_kg_per_m=B)
    assert law.alpha == pytest.approx(-0.4, rel=1e-9)
    assert law.blinding_per_kg_m == pytest.approx(0.55, rel=1e-9)
    assert rec["standard_errors"]["beta"] == pytest.approx(0.0, abs=1e-9)    # exact data
    np.testing.assert_allclose(law.rate_per_s(L, B), law_true.rate_per_s(L, B), rtol=1e-9)
    assert rec["rms_log_residual"] == pytest.approx(0.0, abs=1e-9)
    assert rec["blinding_kg_per_m"] == B.tolist()
    assert -0.95 < rec["terms_correlation"] < 0.0        # thicker beds, fewer blinders here
    # the blinding load alone, alpha = 0
    only_b = RateLaw(0.3, 20.0, 0.0, 0.55, 2.0)
    flat, _ = fit_rate_law(L, m, only_b.rate_per_s(L, B) * m, 0.1, depth_dependent=False,
                           blinding_kg_per_m=B)
    assert flat.alpha == 0.0 and flat.blinding_per_kg_m == pytest.approx(0.55, rel=1e-9)
    with pytest.raises(ValueError, match="blinding spheres"):
        law.rate_per_s(L)
    with pytest.raises(ValueError, match="blinding load"):
        law.rate_per_s(L, -B - 1.0)
    with pytest.raises(ValueError, match="do not vary independently"):
        fit_rate_law(L, m, P, 0.1, blinding_kg_per_m=6.0 * np.log(L / 8.0))
    # nor do they nearly so (a correlation of 1 - 1e-9 would trade alpha -280 for beta 93)
    noise = 1e-4 * np.array([1.0, -1.0, 0.5, -0.5, 1.0, 0.0])
    with pytest.raises(ValueError, match="weighted correlation"):
        fit_rate_law(L, m, P, 0.1, blinding_kg_per_m=6.0 * np.log(L / 8.0) + noise)
    # blinding cannot speed the passage: a negative fit leaves beta at 0
    P_up = RateLaw(0.3, 20.0, -0.4, -0.55, 2.0).rate_per_s(L, B) * m
    up, rec_up = fit_rate_law(L, m, P_up, 0.1, blinding_kg_per_m=B)
    assert up.blinding_per_kg_m == 0.0 and "below 0" in rec_up["terms_fixed"]["beta"]
    # no blinding load where the class passes: beta = 0, said
    none, rec_none = fit_rate_law(L, m, P, 0.1, blinding_kg_per_m=np.zeros_like(L))
    assert none.blinding_per_kg_m == 0.0 and "no blinding load" in rec_none["terms_fixed"]["beta"]
    # one bin of little passage does not make a span: bed loads of 33-36 kg/m and one at 60
    L_one = np.array([33.0, 34.0, 35.0, 36.0, 60.0])
    m_one = np.array([5.0, 5.0, 5.0, 5.0, 0.5])
    P_one = 0.3 * m_one * np.array([1.0, 1.02, 0.98, 1.0, 0.5])
    one, rec_one = fit_rate_law(L_one, m_one, P_one, 0.1)
    assert one.alpha == 0.0 and "alpha" in rec_one["terms_fixed"]
    # loads that barely vary leave their term out, and the record says so
    narrow, rec = fit_rate_law(33.0 + 0.5 * (L > 20.0), m, P, 0.1, blinding_kg_per_m=4.0 + 0.1 * B)
    assert narrow.alpha == 0.0 and narrow.blinding_per_kg_m == 0.0
    assert set(rec["terms_fixed"]) == {"alpha", "beta"}
    assert rec["load_range_kg_per_m"] == [33.0, 33.5]
