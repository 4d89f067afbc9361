"""Case 2 in a plant on the default family (DEFAULT_TABLE_NAME, "production_19mm": the set-up
with the 19 mm class at 50 / 100 / 150 % of its feed; the coarse family "production" gets
the tables' checks too): its tables, the interpolated force at each run's own holdup, the
empty decks, a trip and bad feeds, through the library's stepper and the FMU (issue 10's
checks)."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fmu_support import Instance, simulate  # noqa: E402
from vibscreen.dem_catalogue import DEFAULT_TABLE_NAME, families, load_family  # noqa: E402
from vibscreen.interface import build_stepper, parameter_defaults  # noqa: E402

TABLES = ROOT / "dem_tables"
FAMILY = load_family(DEFAULT_TABLE_NAME, 12.0, TABLES)
SHIPPED_FAMILIES = list(families(TABLES))     # every family of families.toml
PRODUCTION_FEED = 12.0 * 78.231 / 3.6
OUTPUTS = ["x", "y", "theta", "A.x", "A.y", "B.x", "B.y", "A.F_y", "B.F_y", "F_load_x",
           "F_load_y", "M_load_z", "stroke_A", "stroke_B", "stroke_angle_A"]


@pytest.mark.parametrize("name", SHIPPED_FAMILIES)
def test_each_table_carries_its_ore_and_the_holdup_grows_with_the_feed(name):
    rows = []
    family = load_family(name, 12.0, TABLES)
    for r in family.all_members:          # the runs at other speeds too
        meta = r.table.metadata
        w = meta["checks"]["weight"]
        assert meta["loop"]["steady"], r.table.source
        rows.append((r.feed_kg_s * 3.6, r.holdup_kg, w["relative_error"]))
        print(f"{Path(r.table.source).name}: feed {r.feed_kg_s * 3.6:.1f} t/h (simulated classes), "
              f"holdup {r.holdup_kg:.0f} kg, mean F_y against the ore's weight {w['relative_error']:+.2%}")
        # the mean vertical force is the ore's weight plus the feed's momentum (about 1 %)
        assert abs(w["relative_error"]) < 0.02
    rows = rows[:len(family.members)]
    assert all(b[0] > a[0] and b[1] > a[1] for a, b in zip(rows, rows[1:]))


@pytest.mark.parametrize("name", SHIPPED_FAMILIES)
def test_at_each_runs_own_holdup_the_force_is_its_tables(name):
    family = load_family(name, 12.0, TABLES)
    phases = np.linspace(0.0, 40.0, 2001)
    for r in family.members:
        assert np.array_equal(family.force(phases, r.holdup_kg), r.force(phases))
    assert not family.force(phases, 0.0).any()
    # a run at another speed, with its share 1 (the simulation sets it from the throw)
    for k, r in enumerate(family.speed_members):
        family.set_speed_shares([float(j == k) for j in range(len(family.speed_members))])
        assert np.array_equal(family.force(phases, r.holdup_kg), r.force(phases))


def _stepper(feed_kg_s, **params):
    values = {**parameter_defaults(), "ore_mode": 2, **params}
    return build_stepper(values, feed_kg_s, TABLES)[0]


def test_the_defaults_are_the_production_table_to_round_off():
    """The default feed is the production run's: the decks sit at its holdup and the force
    is its table's (the weights are 1 and ~1e-16)."""
    st = _stepper(PRODUCTION_FEED)
    ref = FAMILY.reference
    assert st.holdup.mass_kg == pytest.approx(ref.holdup_kg, rel=1e-14)
    phases = np.linspace(0.0, 40.0, 2001)
    got = FAMILY.force(phases, st.holdup.mass_kg)
    assert np.allclose(got, ref.force(phases), rtol=0, atol=1e-12 * np.abs(ref.force(phases)).max())


def test_no_feed_is_the_empty_screen():
    """Empty decks and no feed: no ore force, and the same run as ore_mode 0."""
    a = simulate({"ore_mode": 2, "feed_rate": 0.0}, stop_time=0.5, output=OUTPUTS)
    b = simulate({"ore_mode": 0, "feed_rate": 0.0}, stop_time=0.5, output=OUTPUTS)
    for name in OUTPUTS:
        scale = max(np.abs(b[name]).max(), 1e-300)
        assert np.abs(a[name] - b[name]).max() <= 1e-12 * scale, name
    assert not np.abs(a["F_load_y"]).any()


def test_a_trip_drains_the_decks_and_the_stroke_returns_to_the_empty_screens():
    """Trip at full feed: the holdup falls along the runs' law (the stepper's state against
    the law stepped alone) and, once the decks are nearly empty, the stroke is the empty
    screen's within 1 %. The library's stepper (plans) for speed; the FMU runs the same."""
    st = _stepper(PRODUCTION_FEED)
    law = st.holdup
    m0 = law.mass_kg
    H = 1e-3
    tau1 = law.residence_time_s(0.0)                     # the lightest run's residence time
    t_end = 4.0 * tau1
    n = int(round(t_end / H))
    t = 0.0
    checks = []
    for k in range(n):
        st.step(t, H, [0.0, 0.0, 0.0, 0.0], 0.0)
        t += H
        if k in (n // 8, n // 2, n - 1):
            checks.append((t, law.mass_kg))
    empty = _stepper(0.0)
    law.mass_kg = m0
    for t_check, m in checks:
        assert m == pytest.approx(law.masses_after(H, 0.0, int(round(t_check / H)))[-1], rel=1e-12)
    te = 0.0
    for _ in range(int(round(3.0 / H))):
        empty.step(te, H, [0.0, 0.0, 0.0, 0.0], 0.0)
        te += H
    stroke, stroke_empty = st.row[20], empty.row[20]
    print(f"trip from {m0:.0f} kg: holdup {checks[-1][1]:.1f} kg after {t_end:.0f} s "
          f"(4 residence times of the lightest run, {tau1:.1f} s); stroke A {stroke * 1e3:.3f} mm "
          f"against the empty screen's {stroke_empty * 1e3:.3f} mm ({stroke / stroke_empty - 1:+.2%})")
    assert abs(stroke / stroke_empty - 1.0) < 0.01


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_a_bad_feed_is_discarded_and_named(bad):
    inst = Instance("bad", {"ore_mode": 2})
    assert inst.step(1e-3) == 0
    before = inst.get(["ore_holdup", "x"])
    inst.set({"feed_rate": bad})
    assert inst.step(1e-3) == 2                          # fmi2Discard, state kept
    assert np.array_equal(inst.get(["ore_holdup", "x"]), before)
    assert any("feed_rate" in m for s, m in inst.messages if s == 2)
    inst.free()


def _load_feed_scenes():
    from fmu_support import load_script
    return load_script("examples/feed_scenes.py", "example_feed_scenes")


@pytest.fixture(scope="module")
def scenes():
    from fmu_support import built_fmu
    fs = _load_feed_scenes()
    stop = 40.0
    res = fs.run_scenes(built_fmu(), stop)
    return fs, res, fs.summary(res, stop), stop


def law_share() -> float:
    return _stepper(0.0).holdup.simulated_share


def _holdup_law_from(m0_kg, feed_points, t_s):
    """The runs' law stepped alone, at 1 ms, through the scene's feed (the reference for the
    FMU's ore_holdup output)."""
    law = _stepper(0.0).holdup
    law.mass_kg = m0_kg
    out, k = [], 0
    for tk in t_s:
        while k * 1e-3 < tk - 1e-9:
            feed = float(np.interp(k * 1e-3, feed_points["time"], feed_points["feed_rate"]))
            law.advance(1e-3, feed)
            k += 1
        out.append(law.mass_kg)
    return np.array(out)


def test_feed_ramp_fills_the_decks_and_the_load_follows(scenes):
    """From empty decks: the stroke is the empty screen's until the feed arrives; then the
    holdup only grows and the ore force carried is the weight of all the ore on the decks,
    the simulated holdup's and the unsimulated classes' carried with it (the tables' mean
    force is their ore's weight within 2 %, checked above)."""
    fs, res, s, stop = scenes
    r = res["ramp"]
    empty, loaded = s["empty_stroke_m"], s["loaded_stroke_m"]
    (t0, m0, st0, _), (t1, m1, _, _), (t2, m2, st2, _) = s["rows"]["ramp"]
    last = r["time"] > stop - 4.0                       # 63 periods
    weight = 9.81 * (r["ore_holdup"][last].mean() + r["unsimulated_holdup"][last].mean())
    carried = -r["F_load_y"][last].mean()
    print(f"ramp: empty {empty * 1e3:.3f} mm, loaded {loaded * 1e3:.3f} mm; holdup {m0:.0f} / "
          f"{m1:.0f} / {m2:.0f} kg at {t0:.0f} / {t1:.0f} / {t2:.0f} s; stroke {st0 * 1e3:.3f} -> "
          f"{st2 * 1e3:.3f} mm; over the last 4 s the ore force carries {carried / 1e3:.2f} kN "
          f"against the weight of the ore on the decks {weight / 1e3:.2f} kN")
    assert m0 == 0.0
    # no ore before the feed arrives: the empty screen's run, sample for sample
    assert st0 == pytest.approx(fs.at(res["empty"], t0, "stroke_A"), rel=1e-12)
    assert 0.0 < m1 < m2 < FAMILY.reference.holdup_kg
    assert np.all(np.diff(r["ore_holdup"]) >= 0.0)
    # weight within 2 % (the tables) plus 2 % for the holdup rising and the tables' own
    # fluctuation over 63 periods
    assert carried == pytest.approx(weight, rel=0.04)
    # part-filled decks: the stroke between the full decks' (8 % below the empty
    # screen's: the carried classes' mass) and the empty screen's, widened by the 2 % that
    # single periods of the DEM force scatter by
    assert 0.98 * loaded < st2 < 1.02 * empty


def test_feed_trip_drains_along_the_runs_law(scenes):
    fs, res, s, stop = scenes
    r = res["trip"]
    (t0, m0, _, _), (t1, m1, st1, _) = s["rows"]["trip"]
    assert m0 == pytest.approx(FAMILY.reference.holdup_kg, rel=1e-9)
    sel = np.searchsorted(r["time"], [5.0, 10.0, 20.0, stop - 1e-3])
    want = _holdup_law_from(FAMILY.reference.holdup_kg, fs.scenes(stop)["trip"], r["time"][sel])
    print(f"trip: holdup {r['ore_holdup'][sel].round(1).tolist()} kg against the law "
          f"{want.round(1).tolist()} kg; stroke after {stop - 5:.0f} s {st1 * 1e3:.3f} mm, "
          f"empty {s['empty_stroke_m'] * 1e3:.3f} mm")
    # the host and this loop may put the trip's jump one 1 ms step apart: at most one step
    # of the simulated feed (0.07 kg), which the draining law does not amplify
    one_step_kg = law_share() * PRODUCTION_FEED * 1e-3
    assert np.all(np.abs(r["ore_holdup"][sel] - want) <= 1.01 * one_step_kg + 1e-9 * want)
    # 35 s (1.4 residence times) after the trip a quarter of the ore is still on the decks;
    # the stroke's return to the empty screen's within 1 % once they are nearly empty is
    # test_a_trip_drains_the_decks_and_the_stroke_returns_to_the_empty_screens (4 of them)


def test_feed_step_between_half_and_one_and_a_half(scenes):
    fs, res, s, stop = scenes
    (t0, m0, _, _), (t1, m1, _, _), (t2, m2, _, _) = s["rows"]["step"]
    law = _stepper(0.0).holdup
    steady_half = law.steady_mass_kg(law.simulated_share * 0.5 * PRODUCTION_FEED)
    print(f"step: holdup {m0:.0f} kg at {t0:.0f} s (steady at 50 %: {steady_half:.0f} kg), "
          f"{m1:.0f} kg at {t1:.0f} s, {m2:.0f} kg at {t2:.0f} s")
    assert m0 == pytest.approx(steady_half, rel=1e-6)
    assert m1 > m0 and m2 < m1
    # 150 % of the production feed is the heaviest run's: the holdup approaches its steady
    # holdup from below, so the force stays an interpolation between runs (no extrapolation)
    steady_150 = law.steady_mass_kg(law.simulated_share * 1.5 * PRODUCTION_FEED)
    assert steady_150 == pytest.approx(FAMILY.members[-1].holdup_kg, rel=1e-9)
    assert res["step"]["ore_holdup"].max() < FAMILY.members[-1].holdup_kg


def test_the_19mm_tables_products_per_class_are_its_measured_outflows():
    """production_19mm (issue 13): at the steady state of its feed the FMU's product flow of
    each simulated class (the configured class rate split by the window's counts) is the
    class's outflow the DEM measured over the window (particles through each outlet, by
    the ledger). They differ by the class's change on the decks over the window (steady:
    below 5 % of what was fed, plus 4 sigma of a count's sqrt(n) fluctuation) and by the
    feed's batch rounding (measured below 1 %, allowed 2 %). The 19 mm class rides the lower
    deck (middlings); the classes below 19 mm are the unsimulated stream."""
    from vibscreen.products import FamilyHoldup, ProductSplit
    family = load_family("production_19mm", 12.0, TABLES)
    holdup = FamilyHoldup(family, [ProductSplit.from_table(r.table, 12.0)
                                   for r in family.all_members])
    # the run at 13.125 Hz too, at its own holdup with its share of the force 1 and the
    # share of the outflow law it conveyed (the regime law's tau there)
    for k, run in enumerate(family.speed_members):
        family.set_speed_shares([float(j == k) for j in range(len(family.speed_members))])
        holdup.mass_kg = run.holdup_kg
        holdup.transport = run.feed_kg_s / holdup.outflow_kg_s(run.holdup_kg)
        _assert_class_flows_are_the_ledgers(run.table.metadata, holdup.class_rates())
    family.set_speed_shares([0.0] * len(family.speed_members))
    holdup.transport = 1.0
    holdup.start_steady(PRODUCTION_FEED)
    per_class = holdup.class_rates()
    meta = family.reference.table.metadata
    _assert_class_flows_are_the_ledgers(meta, per_class)
    feed = meta["run"]["config_values"]["feed"]
    percent = dict(zip(feed["diameters_mm"], feed["mass_percent"]))
    over, mid, under, unsimulated = holdup.rates()
    total = sum(percent.values())
    simulated = sum(percent[d] for d in per_class) / total
    assert unsimulated == pytest.approx(PRODUCTION_FEED * (1.0 - simulated), rel=1e-12)
    assert over + mid + under + unsimulated == pytest.approx(PRODUCTION_FEED, rel=1e-12)
    o19, m19, u19 = per_class[19.0]
    assert m19 / (o19 + m19 + u19) > 0.99          # 8 084 of 8 093 over the lower deck
    assert per_class[45.0][0] == pytest.approx(sum(per_class[45.0]), rel=1e-12)


def _assert_class_flows_are_the_ledgers(meta, per_class):
    """Each simulated class's product flows are its outflows by the table's ledger."""
    rho = meta["run"]["config_values"]["materials"]["density_kg_m3"]
    scale = meta["dem_scale"]
    ledger = meta["partition"]["mass_balance"]
    span_s = ledger["to_s"] - ledger["from_s"]
    assert sorted(per_class) == [19.0, 21.0, 45.0, 76.0]
    for c in ledger["classes"]:
        d = c["diameter_mm"]
        m_kg = scale * rho * math.pi / 6.0 * (d * 1e-3) ** 3 / span_s   # per particle, per s
        measured = [m_kg * c[k] for k in ("left_over_upper", "left_over_lower", "passed_lower")]
        tol = m_kg * (0.07 * c["fed_counted"] + 4.0 * math.sqrt(c["in_box_start"]))
        assert sum(per_class[d]) == pytest.approx(sum(measured), abs=tol), (d, c)
        for fmu_flow, dem_flow in zip(per_class[d], measured):
            assert fmu_flow == pytest.approx(dem_flow, abs=tol), (d, c)
