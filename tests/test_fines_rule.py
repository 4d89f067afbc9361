"""The fines' rule (vibscreen.dem.fines_rule) on profiles made by known laws: calibration
finds the laws again, the rule applied to the same bed gives the same bed, a thinner bed
passes the fines sooner, and every class is conserved."""
from pathlib import Path

import numpy as np
import pytest

from vibscreen.dem.config import load_config
from vibscreen.dem.deck_profile import DeckProfiles
from vibscreen.dem.fines_rule import apply_rule, calibrate, coarse_bed, compared, measured
from vibscreen.dem.screening_rate import RateLaw

CONFIGS = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"
CLASSES = (76.0, 45.0, 21.0, 19.0, 12.0, 10.0)
FINE = (12.0, 10.0)
LAWS = {("upper", 12.0): (RateLaw(0.5, 30.0, 0.0), 0.9),
        ("upper", 10.0): (RateLaw(0.6, 30.0, 0.8), 0.85),
        ("lower", 12.0): (RateLaw(0.0, 20.0, 0.0), 0.5),
        ("lower", 10.0): (RateLaw(0.2, 20.0, 1.5, 0.5, 3.0), 0.95)}
# the lower deck's 11 mm slots: the 12 mm class is of near size there and blinds them
BLINDING = {("lower", 10.0): (12.0,)}
FEED = {12.0: 0.95, 10.0: 3.9}


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIGS / "production_full.toml")


def _bed(n):
    x = (np.arange(n) + 0.5) * 0.5
    # the loads vary over the bins holding fines (the fit needs a span: screening_rate)
    load = dict(upper=np.clip(38.0 - 20.0 * x, 3.0, None), lower=np.clip(4.0 + 6.0 * x, 0.0, 28.0))
    speed = dict(upper=0.30 + 0.01 * x, lower=0.28 + 0.005 * x)
    return load, speed


def _profiles(cfg, rules):
    """A run's profiles whose fines follow ``rules`` exactly in the bed of _bed."""
    from vibscreen.dem.deck_profile import _edges
    edges = _edges(cfg, 0.5)
    n = edges.size - 1
    load, speed = _bed(n)
    pred = apply_rule(rules, cfg, edges, FEED, load, speed)
    mass, spd, passed, over = {}, {}, {}, {}
    for deck in ("upper", "lower"):
        m = np.zeros((6, n))
        m[1], m[3] = 0.6 * load[deck], 0.4 * load[deck]
        v = np.full((6, n), np.nan)
        v[1] = v[3] = speed[deck]
        P = np.zeros((6, n))
        o = np.zeros(6)
        for d in FINE:
            c = CLASSES.index(d)
            m[c] = pred[d]["decks"][deck]["mass_kg_per_m"]
            v[c] = rules[(deck, d)].speed_ratio * speed[deck]
            P[c] = pred[d]["decks"][deck]["passed_kg_s_per_m"]
            o[c] = pred[d][f"left_over_{deck}_kg_s"]
        mass[deck], spd[deck], passed[deck], over[deck] = m, v, P, o
    heights = {deck: np.array([0.05, 0.04, 0.0, 0.03, 0.004, 0.02])
               for deck in ("upper", "lower")}
    return DeckProfiles(edges_m=edges, classes_mm=CLASSES, mass_kg_per_m=mass,
                        at_deck_kg_per_m=mass, speed_m_s=spd, passed_kg_s_per_m=passed,
                        height_m=heights, over_end_kg_s=over, window_s=(0.0, 1.0), n_dumps=16), pred


def _rules():
    from vibscreen.dem.fines_rule import DeckRule
    return {k: DeckRule(law=law, speed_ratio=r, height_m=0.01, fit={},
                        blinding_mm=BLINDING.get(k, ())) for k, (law, r) in LAWS.items()}


def test_calibration_finds_the_laws_that_made_the_profiles(cfg):
    p, pred = _profiles(cfg, _rules())
    rules = calibrate(p, FINE, cfg, min_mass_kg_per_m=1e-6)
    blinding = np.array([0.0, 2.0, 4.0, 8.0])
    for key, (law, ratio) in LAWS.items():
        got = rules[key]
        assert got.speed_ratio == pytest.approx(ratio, rel=1e-12)
        assert got.blinding_mm == BLINDING.get(key, ())
        assert got.fit.get("terms_fixed", {}) == {}
        # within the loads it was fitted over (below them it keeps the thinnest's rate)
        loads = np.linspace(*got.fit.get("load_range_kg_per_m", (5.0, 35.0)), 4)
        np.testing.assert_allclose(got.law.rate_per_s(loads, blinding),
                                   law.rate_per_s(loads, blinding), rtol=1e-9)
    assert rules[("lower", 12.0)].fit["note"].startswith("none of the class passed")
    assert rules[("lower", 10.0)].height_m == 0.02
    # the same bed again: the same holdups and outflows
    load, speed = coarse_bed(p.mass_kg_per_m, p.classes_mm, FINE, p.speed_m_s)
    again = apply_rule(rules, cfg, p.edges_m, FEED, load, speed)
    for row in compared(again, measured(p, FINE)).values():
        for k, v in row.items():
            if v["measured"] > 1e-9:
                assert v["relative"] == pytest.approx(0.0, abs=1e-9), k
    # on its own bed the rule stays within the loads it was fitted over; on a bed three
    # times as deep the lower deck's 10 mm class is held where its law is extrapolated
    for c in again.values():
        for deck in ("upper", "lower"):
            assert c["decks"][deck]["outside_calibration_share"] == 0.0
    deep = apply_rule(rules, cfg, p.edges_m, FEED, {k: 3.0 * v for k, v in load.items()}, speed)
    assert deep[10.0]["decks"]["lower"]["outside_calibration_share"] > 0.5
    assert deep[12.0]["decks"]["lower"]["outside_calibration_share"] == 0.0   # passes nowhere
    # an extrapolated rate that is high holds little but passes much: both shares say it
    bare = {k: v.copy() for k, v in load.items()}
    bare["lower"][:4] = 0.0
    fast = apply_rule(rules, cfg, p.edges_m, FEED, bare, speed)[10.0]["decks"]["lower"]
    assert fast["outside_calibration_passage_share"] > fast["outside_calibration_share"]


def test_every_class_is_conserved_and_a_thinner_bed_passes_the_fines_sooner(cfg):
    rules = _rules()
    from vibscreen.dem.deck_profile import _edges
    edges = _edges(cfg, 0.5)
    load, speed = _bed(edges.size - 1)
    deep = apply_rule(rules, cfg, edges, FEED, load, speed)
    thin = apply_rule(rules, cfg, edges, FEED, {k: 0.5 * v for k, v in load.items()}, speed)
    for out in (deep, thin):
        for d, c in out.items():
            total = c["left_over_upper_kg_s"] + c["left_over_lower_kg_s"] + c["passed_lower_kg_s"]
            assert total == pytest.approx(FEED[d], rel=1e-12)
    # 12 mm cannot pass the lower deck: all of it is middlings
    assert deep[12.0]["left_over_lower_kg_s"] == pytest.approx(
        FEED[12.0] - deep[12.0]["left_over_upper_kg_s"], rel=1e-12)
    assert deep[12.0]["passed_lower_kg_s"] == 0.0
    # alpha > 0: the thinner bed passes the 10 mm class faster, so less of it is held
    assert thin[10.0]["decks"]["lower"]["holdup_kg"] < deep[10.0]["decks"]["lower"]["holdup_kg"]
    assert thin[10.0]["passed_lower_kg_s"] >= deep[10.0]["passed_lower_kg_s"]
    # the centre sits above the deck by the class's height, within the decks' x
    x, y = deep[10.0]["decks"]["lower"]["centre_dem_m"]
    assert 0.0 < x < cfg.lower.discharge_x_m
    import math
    top = cfg.lower.y_feed_m - x * math.tan(cfg.slope_rad)
    assert y == pytest.approx(top + 0.01 / math.cos(cfg.slope_rad), rel=1e-12)
    # its inertia about that centre, along the deck: the bins' spread and each bin's own
    low = deep[10.0]["decks"]["lower"]
    dx = np.diff(edges)                  # 0.5 m, the last bin ending at the decks' end
    assert dx[-1] < 0.5 and edges[-1] == cfg.upper.discharge_x_m
    m = np.array(low["mass_kg_per_m"]) * dx
    c = 0.5 * (edges[1:] + edges[:-1])
    want = (m @ ((c - x) ** 2 + dx ** 2 / 12.0)) / math.cos(cfg.slope_rad) ** 2
    assert low["inertia_kg_m2"] == pytest.approx(want, rel=1e-12)
    assert low["inertia_kg_m2"] > 0.1 * low["holdup_kg"]          # spread over metres


def test_a_deck_without_the_class_cannot_be_calibrated(cfg):
    p, _ = _profiles(cfg, _rules())
    with pytest.raises(ValueError, match="holds 1000.0 kg/m"):
        calibrate(p, FINE, cfg, min_mass_kg_per_m=1000.0)


def test_the_lower_decks_speed_by_continuity_past_the_landing():
    from vibscreen.dem.fines_rule import lower_deck_speed
    edges = np.linspace(0.0, 4.0, 9)                 # 0.5 m bins
    load = np.array([2.0, 4.0, 8.0, 10.0, 20.0, 25.0, 20.0, 10.0])
    measured = np.array([0.2, 0.3, 0.3, 0.4, 0.4, 0.4, 0.4, 0.4])
    v = lower_deck_speed(edges, load, 5.0, 1.5, measured)
    np.testing.assert_allclose(v[3:], 5.0 / load[3:], rtol=1e-12)     # G / L past 1.5 m
    # before it, the measured shape, meeting the continuity speed at the 1.5-2 m bin
    np.testing.assert_allclose(v[:3], measured[:3] * (5.0 / 10.0) / 0.4, rtol=1e-12)
    with pytest.raises(ValueError, match="no coarse bed past 9"):
        lower_deck_speed(edges, load, 5.0, 9.0, measured)
    with pytest.raises(ValueError, match="expected > 0"):
        lower_deck_speed(edges, load, 0.0, 1.5, measured)


def test_where_the_coarse_classes_have_landed(cfg):
    from vibscreen.dem.fines_rule import landed_by_m
    p, _ = _profiles(cfg, _rules())
    c19 = CLASSES.index(19.0)
    p.passed_kg_s_per_m["upper"][c19, :] = 0.0
    p.passed_kg_s_per_m["upper"][c19, [0, 1, 2, 3]] = [1.0, 1.0, 1.0, 0.1]   # 0-2 m
    # 95 % of 3.1 (2.945) is reached in the third bin (1.0-1.5 m): past 1.5 m only the
    # last 0.1 lands
    assert landed_by_m(p, FINE) == pytest.approx(1.5)
    assert landed_by_m(p, FINE, share=0.5) == pytest.approx(1.0)


def test_middlings_from_a_tables_ledger():
    from vibscreen.dem.fines_rule import middlings_kg_s
    from vibscreen.dem_catalogue import load_table
    meta = load_table("production_19mm").metadata
    q = middlings_kg_s(meta)
    # every 19 and 21 mm sphere that passed the upper deck leaves over the lower's end:
    # close to those classes' feed (5.57 + 1.27 kg/s) over a steady window
    assert q == pytest.approx(5.57 + 1.27, rel=0.06)


def test_near_size_fines_blind_the_lower_deck_for_the_finer_class(cfg):
    """The lower deck's 11 mm slots: the 12 mm class (1.09 slot widths) blinds them for the
    10 mm class; nothing fine is of near size for the upper deck's 20 mm slots. More 12 mm
    on the lower deck passes less of the 10 mm class, and the feed's order does not matter."""
    from vibscreen.dem.deck_profile import _edges
    from vibscreen.dem.fines_rule import blinding_classes
    assert blinding_classes(cfg, "lower", FINE, 10.0) == (12.0,)
    assert blinding_classes(cfg, "lower", FINE, 12.0) == ()
    assert blinding_classes(cfg, "upper", FINE, 10.0) == ()
    rules = _rules()
    edges = _edges(cfg, 0.5)
    load, speed = _bed(edges.size - 1)
    base = apply_rule(rules, cfg, edges, FEED, load, speed)
    reordered = apply_rule(rules, cfg, edges, {10.0: FEED[10.0], 12.0: FEED[12.0]}, load, speed)
    assert list(reordered) == [10.0, 12.0]
    assert reordered[10.0]["passed_lower_kg_s"] == base[10.0]["passed_lower_kg_s"]
    more = apply_rule(rules, cfg, edges, {12.0: 3.0 * FEED[12.0], 10.0: FEED[10.0]}, load, speed)
    assert more[10.0]["passed_lower_kg_s"] < base[10.0]["passed_lower_kg_s"]
    assert more[10.0]["left_over_upper_kg_s"] == pytest.approx(base[10.0]["left_over_upper_kg_s"],
                                                               rel=1e-12)
    with pytest.raises(ValueError, match=r"falls with the load of the \[12.0\] mm"):
        apply_rule(rules, cfg, edges, {10.0: FEED[10.0]}, load, speed)
