"""Case 2 in a plant: the ore force at any holdup between DEM runs at several feeds, and
the holdup driven by the feed with the holdup-outflow law the runs measured (synthetic
tables here; the shipped family is checked in test_dem_family.py)."""
import math

import numpy as np
import pytest

from vibscreen.dem_catalogue import load_table
from vibscreen.dem_replay import DemTableFamily, DemTableReplay
from vibscreen.dem_table import TableError, write_table
from vibscreen.products import FamilyHoldup, ProductSplit

F_HZ = 15.75
SPP = 16


def _table(tmp_path, name, mass_slice_kg, feed_slice_kg_s, amplitude, angle=0.3, periods=3,
           frequency_hz=F_HZ, counts_21=(5, 40, 5)):
    """A run whose slice carried mass_slice_kg at feed_slice_kg_s: its force is the weight
    plus a 1X and a 2X component of the given amplitude (DEM frame)."""
    n = SPP * periods
    h = 1.0 / frequency_hz / SPP
    t = [(k + 0.5) * h for k in range(n)]
    ph = [2 * math.pi * (k + 0.5) / SPP for k in range(n)]
    fy = [-9.81 * mass_slice_kg + amplitude * (math.sin(p) + 0.3 * math.cos(2 * p)) for p in ph]
    fx = [0.2 * amplitude * math.cos(p) for p in ph]
    mz = [3.0 * amplitude * math.sin(p + 0.4) for p in ph]
    meta = dict(dem_scale=12.0, loop=dict(n_periods=periods, mean_ore_mass_kg=mass_slice_kg),
                excitation=dict(frequency_hz=frequency_hz, exciter_angle_at_t0_rad=angle),
                run=dict(feed_kg_s=feed_slice_kg_s, size_classes_mm=[76.0, 45.0, 21.0],
                         config_values=dict(feed=dict(diameters_mm=[76.0, 45.0, 21.0, 19.0],
                                                      mass_percent=[10.0, 40.0, 10.0, 40.0]))),
                # the products come from the window's counts (the ledger)
                partition=dict(mass_balance=dict(classes=[
                    dict(diameter_mm=76.0, left_over_upper=10, left_over_lower=0, passed_lower=0),
                    dict(diameter_mm=45.0, left_over_upper=90, left_over_lower=10, passed_lower=0),
                    dict(diameter_mm=21.0, left_over_upper=counts_21[0],
                         left_over_lower=counts_21[1], passed_lower=counts_21[2])])))
    return load_table(write_table(tmp_path / name, t, fx, fy, [m for m in mz],
                                  [mass_slice_kg] * n, meta))


@pytest.fixture
def family_tables(tmp_path):
    # holdup grows faster than the feed (deeper beds move slower), as the probes measured
    return [_table(tmp_path, "half", 200.0, 5.0, 300.0, angle=0.1),
            _table(tmp_path, "full", 450.0, 10.0, 600.0, angle=0.5),
            _table(tmp_path, "more", 800.0, 15.0, 850.0, angle=1.2)]


def test_force_is_each_tables_own_at_its_holdup_and_zero_at_an_empty_deck(family_tables):
    replays = [DemTableReplay(t, 12.0) for t in family_tables]
    fam = DemTableFamily(replays)
    phases = np.linspace(0.0, 7.0, 101)
    for r in replays:
        assert r.holdup_kg == 12.0 * r.table.metadata["loop"]["mean_ore_mass_kg"]
        assert np.array_equal(fam.force(phases, r.holdup_kg), r.force(phases))
        assert fam.force_at_phase(1.234, r.holdup_kg) == r.force_at_phase(1.234)
    assert not fam.force(phases, 0.0).any()
    # between two tables: linear in the holdup at the same exciter phase
    a, b = replays[0], replays[1]
    m = 0.25 * a.holdup_kg + 0.75 * b.holdup_kg
    assert np.allclose(fam.force(phases, m), 0.25 * a.force(phases) + 0.75 * b.force(phases),
                       rtol=1e-13, atol=1e-9)
    # below the lightest: that table scaled down to zero; above the heaviest: scaled up
    assert np.allclose(fam.force(phases, 0.4 * a.holdup_kg), 0.4 * a.force(phases), rtol=1e-13)
    top = replays[-1]
    assert not fam.beyond_largest(top.holdup_kg) and fam.beyond_largest(1.01 * top.holdup_kg)
    # a holdup a few ppm above the heaviest run's (a feed 0.002 % above its own) is at it
    assert not fam.beyond_largest(1.00002 * top.holdup_kg)
    assert np.allclose(fam.force(phases, 1.2 * top.holdup_kg), 1.2 * top.force(phases), rtol=1e-13)
    assert np.allclose(fam.mean_force(m), 0.25 * a.mean_force() + 0.75 * b.mean_force(), rtol=1e-13)
    # one weighting: a step's scalar holdup and a plan's holdup per substep give the same bits
    for m in np.linspace(0.0, 1.3 * top.holdup_kg, 41).tolist() + [r.holdup_kg for r in replays]:
        assert np.array_equal(fam.force(phases, m), fam.force(phases, np.full(phases.size, m)))


def test_a_family_whose_holdup_does_not_grow_with_the_feed_is_refused(tmp_path):
    bad = [_table(tmp_path, "x", 300.0, 5.0, 1.0), _table(tmp_path, "y", 250.0, 10.0, 1.0)]
    with pytest.raises(TableError, match="the steady holdup must grow with the feed"):
        DemTableFamily([DemTableReplay(t, 12.0) for t in bad])


def _holdup(family_tables):
    reps = [DemTableReplay(t, 12.0) for t in family_tables]
    fam = DemTableFamily(reps)
    return FamilyHoldup(fam, [ProductSplit.from_table(r.table, 12.0) for r in fam.members]), reps


def test_steady_holdup_of_each_runs_feed_is_its_measured_holdup(family_tables):
    h, reps = _holdup(family_tables)
    assert h.simulated_share == pytest.approx(0.6)
    for r in reps:
        h.start_steady(r.feed_kg_s / h.simulated_share)
        assert h.mass_kg == pytest.approx(r.holdup_kg, rel=1e-14)
        assert h.outflow_kg_s(h.mass_kg) == pytest.approx(r.feed_kg_s, rel=1e-14)
        # at steady state a held feed keeps the holdup where it is
        m = h.mass_kg
        h.advance(0.001, r.feed_kg_s / h.simulated_share)
        assert h.mass_kg == pytest.approx(m, rel=1e-14)
    h.start_steady(0.0)
    assert h.mass_kg == 0.0 and h.unsimulated_kg == 0.0 and h.rates() == [0.0, 0.0, 0.0, 0.0]
    assert h.masses_after(1e-3, 0.0, 10) is None         # empty and unfed: a fixed point


def test_holdup_is_exact_for_a_held_feed_whatever_the_step(family_tables):
    h, reps = _holdup(family_tables)
    feed = 1.3 * reps[-1].feed_kg_s / h.simulated_share   # crosses every piece, past the last
    for steps in (1, 7, 3000):
        h.mass_kg = 10.0
        for _ in range(steps):
            h.advance(3000.0 / steps, feed)
        if steps == 1:
            once = h.mass_kg
        assert h.mass_kg == pytest.approx(once, rel=1e-12)
    assert h.beyond_largest()
    assert h.mass_kg == pytest.approx(h.steady_mass_kg(h.simulated_share * feed), rel=1e-9)


def test_a_trip_empties_the_decks_with_the_measured_residence_times(family_tables):
    """Feed stopped at the heaviest run's steady state: the holdup falls along the measured
    law, and on the last piece (below the lightest run) as exp(-t / tau_1)."""
    h, reps = _holdup(family_tables)
    h.start_steady(reps[-1].feed_kg_s / h.simulated_share)
    tau1 = reps[0].holdup_kg / reps[0].feed_kg_s
    t, dt = 0.0, 0.01
    while h.mass_kg > reps[0].holdup_kg:
        m0 = h.mass_kg
        h.advance(dt, 0.0)
        t += dt
        # the outflow law itself: dm/dt = -Q(m), to the step's second order
        assert (h.mass_kg - m0) / dt == pytest.approx(-h.outflow_kg_s(0.5 * (m0 + h.mass_kg)), rel=1e-3)
    m1 = h.mass_kg
    h.advance(3 * tau1, 0.0)
    assert h.mass_kg == pytest.approx(m1 * math.exp(-3.0), rel=1e-12)


def test_class_flows_sum_to_the_products_and_to_the_feed_at_steady_state(family_tables):
    h, reps = _holdup(family_tables)
    feed = 0.5 * (reps[0].feed_kg_s + reps[1].feed_kg_s) / h.simulated_share
    h.start_steady(feed)
    rates = h.rates()
    per_class = h.class_rates()
    for k in range(3):
        assert sum(v[k] for v in per_class.values()) == pytest.approx(rates[k], rel=1e-13)
    assert sum(rates) == pytest.approx(feed, rel=1e-12)   # at steady state out = in
    assert sorted(per_class) == [21.0, 45.0, 76.0]
    assert rates[3] == pytest.approx(0.4 * feed, rel=1e-12)   # the 19 mm class, unsimulated


def test_a_feed_equal_to_a_runs_feed_reaches_its_holdup_without_hanging(family_tables):
    """The feed of a run exactly (or an ulp off it) puts the steady holdup on a node of the
    law: the step must end there, from below, from above and starting on the node (a
    review found the piece walk looping forever in that case)."""
    import signal
    h, reps = _holdup(family_tables)
    old = signal.signal(signal.SIGALRM, lambda *a: (_ for _ in ()).throw(TimeoutError("hang")))
    signal.alarm(10)
    try:
        for r in reps:
            for eps in (0.0, 1e-16, -1e-16):
                feed = r.feed_kg_s * (1.0 + eps) / h.simulated_share
                for start in (0.0, r.holdup_kg, 2.0 * reps[-1].holdup_kg):
                    for H in (0.01, 37.0, 5000.0):
                        h.mass_kg = start
                        h.advance(H, feed)
                        assert math.isfinite(h.mass_kg)
                h.mass_kg = 0.0
                h.advance(1e5, feed)
                assert h.mass_kg == pytest.approx(r.holdup_kg, rel=1e-12)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_unsimulated_ore_keeps_the_feeds_proportion(family_tables):
    h, reps = _holdup(family_tables)
    c = (1.0 - h.simulated_share) / h.simulated_share
    h.start_steady(reps[1].feed_kg_s / h.simulated_share)
    h.advance(60.0, 0.0)                       # a trip
    assert h.unsimulated_kg == pytest.approx(c * h.mass_kg, rel=1e-15)
    assert h.rates()[3] == pytest.approx(c * h.outflow_kg_s(h.mass_kg), rel=1e-15)


@pytest.fixture
def speed_table(tmp_path):
    """A run of the same set-up at 13.125 Hz, its bed heavier (it moves slower), its force
    and its 21 mm class's split its own (more of it stays on the upper deck)."""
    return _table(tmp_path, "slow", 500.0, 10.0, 900.0, angle=0.8, frequency_hz=13.125,
                  counts_21=(12, 35, 3))


def test_a_run_at_another_speed_takes_its_share_of_the_force(family_tables, speed_table):
    """With its share 0 the family is the family (the same bits); with 1 the speed run's
    force exactly at its holdup; between, linear in the share at the same exciter phase."""
    replays = [DemTableReplay(t, 12.0) for t in family_tables]
    alone = DemTableFamily(replays)
    slow = DemTableReplay(speed_table, 12.0)
    fam = DemTableFamily(replays, speed_members=[slow])
    assert fam.all_members == fam.members + (slow,) and fam.speed_shares == (0.0,)
    phases = np.linspace(0.0, 9.0, 137)
    holdups = np.linspace(0.0, 1.3 * replays[-1].holdup_kg, 23).tolist() + [slow.holdup_kg]
    for m in holdups:
        assert np.array_equal(fam.force(phases, m), alone.force(phases, m))
        assert np.array_equal(fam.mean_force(m), alone.mean_force(m))
        assert fam.weights(m) == alone.weights(m) + [0.0]
    fam.set_speed_shares((1.0,))
    assert np.array_equal(fam.force(phases, slow.holdup_kg), slow.force(phases))
    assert fam.force_at_phase(1.234, slow.holdup_kg) == slow.force_at_phase(1.234)
    assert np.allclose(fam.mean_force(slow.holdup_kg), slow.mean_force(), rtol=1e-14)
    # a speed run alone follows the holdup through zero, as a one-table family does
    assert np.allclose(fam.force(phases, 0.5 * slow.holdup_kg), 0.5 * slow.force(phases),
                       rtol=1e-13, atol=1e-9)
    fam.set_speed_shares((0.3,))
    for m in holdups:
        want = 0.7 * alone.force(phases, m) + 0.3 * (m / slow.holdup_kg) * slow.force(phases)
        assert np.allclose(fam.force(phases, m), want, rtol=1e-13, atol=1e-9)
        # the step's kernel loop, the plan's arrays and the scalar path: one weighting
        assert np.array_equal(fam.force(phases, m), fam.force(phases, np.full(phases.size, m)))
        got = np.array(fam.forces_at_phases(phases.tolist(), m, (0.0, 0.0, 0.0)))
        assert np.allclose(got, want, rtol=1e-13, atol=1e-9)
    # the products mix as the force does: the speed run's split at its share 1
    splits = [ProductSplit.from_table(r.table, 12.0) for r in fam.all_members]
    h = FamilyHoldup(fam, splits, mass_kg=slow.holdup_kg)
    fam.set_speed_shares((1.0,))
    assert h.shares() == pytest.approx([x / h.simulated_share for x in splits[-1].shares[:3]],
                                       rel=1e-14)
    fam.set_speed_shares((0.0,))
    assert h.shares() != pytest.approx([x / h.simulated_share for x in splits[-1].shares[:3]])


def test_speed_runs_that_do_not_fit_the_family_are_refused(tmp_path, family_tables):
    replays = [DemTableReplay(t, 12.0) for t in family_tables]
    same = DemTableReplay(_table(tmp_path, "same", 500.0, 10.0, 9.0), 12.0)
    with pytest.raises(TableError, match="run at 15.75 Hz, a speed the family already has"):
        DemTableFamily(replays, speed_members=[same])
    fam = DemTableFamily(replays, speed_members=[
        DemTableReplay(_table(tmp_path, "slow", 500.0, 10.0, 9.0, frequency_hz=13.0), 12.0)])
    for bad in ((1.2,), (0.5, 0.5), (-0.1,), (math.nan,)):
        with pytest.raises(ValueError, match=r"speed shares .* expected 1 shares in \[0, 1\]"):
            fam.set_speed_shares(bad)


def test_the_share_of_each_speed_run_is_linear_in_the_throw():
    from vibscreen.bed_regime import speed_shares
    assert speed_shares(3.0, (), 4.0) == ()
    assert speed_shares(1.5, (2.8,), 4.0) == (1.0,)            # below the slowest run: it alone
    assert speed_shares(2.8, (2.8,), 4.0) == (1.0,)
    assert speed_shares(3.4, (2.8,), 4.0) == pytest.approx((0.5,), rel=1e-14)
    assert speed_shares(4.0 * (1 - 1e-12), (2.8,), 4.0) == (0.0,)   # the family's own, bitwise
    assert speed_shares(2.5, (2.0, 3.0), 4.0) == pytest.approx((0.5, 0.5), rel=1e-14)
    assert speed_shares(3.5, (2.0, 3.0), 4.0) == pytest.approx((0.0, 0.5), rel=1e-14)
    with pytest.raises(ValueError, match="not increasing with the speed"):
        speed_shares(3.0, (4.5,), 4.0)


def test_families_toml_names_the_speed_runs_and_their_law_must_know_them(tmp_path, family_tables,
                                                                        speed_table):
    import json
    from vibscreen.dem_catalogue import load_family
    law = dict(throw_numbers=[0.0, 1.0, 3.0], coupling=[0.0, 0.0, 1.0], pulsation=[0.0, 0.0, 1.0],
               transport=[0.0, 0.5, 1.0])
    (tmp_path / "law.json").write_text(json.dumps(law))
    (tmp_path / "families.toml").write_text(
        '[fam]\ntables = ["half", "full", "more"]\nspeed_tables = ["slow"]\n'
        'regime_law = "law.json"\n')
    with pytest.raises(TableError, match=r"fitted against the runs at other speeds \[\], the "
                                         r"family has \['slow'\]: fit it again"):
        load_family("fam", 12.0, tmp_path)
    (tmp_path / "law.json").write_text(json.dumps({**law, "speed_tables": ["slow"]}))
    fam = load_family("fam", 12.0, tmp_path)
    assert [r.table.frequency_hz for r in fam.speed_members] == [13.125]
    assert "at other speeds slow" in fam.source
    (tmp_path / "families.toml").write_text('[fam]\ntables = ["half", "full"]\nspeed_tables = "slow"\n')
    with pytest.raises(TableError, match="speed_tables = 'slow'; expected a list of table names"):
        load_family("fam", 12.0, tmp_path)
