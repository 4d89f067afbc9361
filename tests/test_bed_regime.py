"""The ore's regime in Case 2 (vibscreen.bed_regime, issue 23 items 1-2), on a law given
here (the measured one is tests/test_regime_law.py's): the steady throw numbers against
the deck ends' accelerations of a simulated steady motion; at the runs' throw the
tables act exactly as without a law; at a standstill the whole ore rides as mass with its
weight and nothing is conveyed; through a run-up the regime passes in order, and a state
set back mid-way restores it exactly."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from vibscreen.bed_regime import RegimeLaw, deck_end_positions, steady_throw_numbers  # noqa: E402
from vibscreen.interface import FLOW_OUTPUTS, build_stepper, parameter_defaults  # noqa: E402
from vibscreen.model import ScreenModel  # noqa: E402
from vibscreen.parameters import reference_empty_screen  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES  # noqa: E402

NAMES = list(OUTPUT_NAMES) + list(FLOW_OUTPUTS)
FEED = 12.0 * 78.231 / 3.6
LAW = RegimeLaw((1.0, 2.0, 3.0), (0.0, 0.3, 1.0), (0.0, 1.4, 1.0), (0.0, 0.5, 1.0))


def _stepper(monkeypatch, **params):
    """The FMU's stepper on the default family's runs at its own speed (not its run at
    13.125 Hz) with LAW as their regime law."""
    from vibscreen import dem_catalogue
    from vibscreen.dem_replay import DemTableFamily
    real = dem_catalogue.load_family

    def with_law(*a, **k):
        full = real(*a, **k)
        fam = DemTableFamily(list(full.members), full.source,
                             full.members.index(full.reference))
        fam.regime_law = LAW
        return fam
    monkeypatch.setattr(dem_catalogue, "load_family", with_law)
    values = {**parameter_defaults(), **params}
    return build_stepper(values, params.get("_feed", FEED))[0]


def test_steady_throw_numbers_are_the_deck_ends_accelerations():
    empty = reference_empty_screen()
    model = ScreenModel(empty)
    ends = deck_end_positions(empty, 1.065, 1.220)
    feed, dis = steady_throw_numbers(model, empty.F, empty.omega, ends)
    # the same from a simulated steady motion: the deck-normal acceleration of each end,
    # n . a_cm + alpha s (s along AB from the cm's foot), over a period late in the run
    from vibscreen.integrators import Integrator, Load, Scheme
    integ = Integrator(model, Scheme.average_acceleration(), 1e-4)
    load = Load(lambda t: empty.F * np.sin(empty.omega * np.asarray(t)))
    state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
    state = integ.advance(state, 20.0, load)            # the transient decays (0.6 s)
    _, (t, Z) = integ.advance(state, 1.0 / empty.f, load, record=True)
    b = empty.beta
    a_n = -math.sin(b) * Z[:, 6] + math.cos(b) * Z[:, 7]
    for s, got in zip(ends, (feed, dis)):
        amp = 0.5 * np.ptp(a_n + s * Z[:, 8])
        # Newmark at omega h = 0.0099: amplitude within (omega h)^2 / 12 = 8e-6, the
        # sampled peak within (pi / 636)^2 / 2 = 1.2e-5
        assert got == pytest.approx(amp / (9.81 * math.cos(b)), rel=5e-5)
    print(f"empty reference screen at 15.75 Hz: throw numbers {feed:.3f} (feed end), "
          f"{dis:.3f} (discharge end)")
    assert 2.0 < dis < feed < 6.0         # the feed end, further from the cm, rocks more
    assert steady_throw_numbers(model, 0.0, empty.omega, ends) == (0.0, 0.0)


def test_a_law_says_what_is_wrong():
    with pytest.raises(ValueError, match="increasing"):
        RegimeLaw((1.0, 1.0), (0.0, 1.0), (0.0, 1.0), (0.0, 1.0))
    with pytest.raises(ValueError, match="from 0 at the first node to 1 at the last"):
        RegimeLaw((1.0, 2.0), (0.1, 1.0), (0.0, 1.0), (0.0, 1.0))
    with pytest.raises(ValueError, match=r"pulsation .* expected values in \[0, 3\]"):
        RegimeLaw((1.0, 2.0, 3.0), (0.0, 0.5, 1.0), (0.0, 3.5, 1.0), (0.0, 0.5, 1.0))
    assert LAW.at(0.5) == (0.0, 0.0, 0.0) and LAW.at(5.0) == (1.0, 1.0, 1.0)
    assert LAW.at(2.5) == pytest.approx((0.65, 1.2, 0.75))


def test_at_the_runs_throw_the_tables_act_as_without_a_law(monkeypatch):
    plain, _ = build_stepper(parameter_defaults(), FEED)
    ruled = _stepper(monkeypatch)
    assert ruled.sim.regime[2] == 3 and ruled.sim.regime[3] == 1.0
    t = 0.0
    for _ in range(500):
        a = plain.step(t, 1e-3, [0.0] * 4, FEED) + plain.flows
        b = ruled.step(t, 1e-3, [0.0] * 4, FEED) + ruled.flows
        t += 1e-3
    a, b = np.array(a), np.array(b)
    keep = [i for i, n in enumerate(NAMES) if not n.startswith("throw_number")]
    assert np.array_equal(a[keep], b[keep])


def test_at_a_standstill_the_ore_rides_as_mass_and_nothing_is_conveyed(monkeypatch):
    st = _stepper(monkeypatch, exciter=1, start_steady=True)
    sim = st.sim
    m0 = st.holdup.mass_kg
    H = 1e-3
    t = 0.0
    for _ in range(2000):
        row = st.step(t, H, [0.0] * 4, FEED) + st.flows
        t += H
    r = dict(zip(NAMES, row))
    assert r["ore_regime"] == 0 and r["throw_number_feed"] == 0.0
    assert r["oversize_rate"] == 0.0 and r["middlings_rate"] == 0.0
    # the holdup grows with the simulated feed exactly
    share = st.holdup.simulated_share
    assert r["ore_holdup"] == pytest.approx(m0 + share * FEED * 2.0, rel=1e-12)
    # the whole ore on the decks, simulated and not, rides as mass: its weight, no force
    # of the tables
    total = r["ore_holdup"] + r["unsimulated_holdup"]
    assert r["F_load_y"] == pytest.approx(-9.81 * total, rel=1e-12)
    # (the simulation's own holdup is a plan's origin while its rows are handed out)
    carried = sim.carried_ore_kg
    assert carried == pytest.approx(sim.ore_holdup_kg / share, rel=1e-12)
    assert abs(sim._carried_kg - carried) <= sim.CARRIED_MASS_REL_STEP * (sim.body.M + carried)


def test_a_run_up_passes_the_regimes_in_order_and_a_state_restores_its_own(monkeypatch):
    st = _stepper(monkeypatch, exciter=1, start_steady=False)
    H = 1e-3
    omega = 2 * math.pi * 15.75
    t, regimes, rows, snap, first = 0.0, [], [], None, None
    for k in range(6000):
        speed = omega * min(1.0, k * H / 5.0)            # 0 -> 15.75 Hz in 5 s
        row = st.step(t, H, [0.0, 0.0, 0.0, speed], FEED) + st.flows
        t += H
        regimes.append(dict(zip(NAMES, row))["ore_regime"])
        if k == 3500:
            snap, t_snap = st.snapshot(), t
        if k > 3500:
            rows.append(row)
    assert regimes[0] == 0 and regimes[-1] == 3
    assert all(b >= a for a, b in zip(regimes, regimes[1:]))   # in order, never back
    assert {1, 2} <= set(regimes)
    st.restore(snap)
    again = []
    t = t_snap
    for k in range(3501, 6000):
        speed = omega * min(1.0, k * H / 5.0)
        again.append(st.step(t, H, [0.0, 0.0, 0.0, speed], FEED) + st.flows)
        t += H
    assert np.array_equal(np.array(rows), np.array(again))


def test_the_log_says_when_the_ore_leaves_the_runs_regime_and_speed(monkeypatch):
    st = _stepper(monkeypatch, exciter=1, start_steady=False)
    H = 1e-3
    omega = 2 * math.pi * 15.75
    said, t = [], 0.0
    for k in range(6000):
        st.step(t, H, [0.0, 0.0, 0.0, omega * min(1.0, k * H / 5.0)], FEED)
        t += H
        said += [("warning", m) for m in st.warnings] + [("info", m) for m in st.notes]
        st.warnings.clear()
        st.notes.clear()
    text = "\n".join(f"{lvl}: {m}" for lvl, m in said)
    print(text)
    assert sum("ore regime 0 (standstill)" in m for _, m in said) == 1
    assert sum("ore regime 1 (riding the decks)" in m for _, m in said) == 1
    assert sum("ore regime 2 (transition)" in m for _, m in said) == 1
    assert sum("back in the DEM runs' regime" in m for lvl, m in said if lvl == "info") == 1
    assert sum("the DEM tables were run at 15.75 Hz" in m for lvl, m in said
               if lvl == "warning") == 1
    assert sum("back within 2%" in m for _, m in said) == 1


def test_between_the_mean_load_is_the_weight_of_the_ore(monkeypatch):
    """In the transition the tables' oscillating force is scaled by p, their mean by w, and
    the rest of the ore rides as mass with its weight: over whole periods of the table's
    loop the mean F_load_y is the ore's weight (to the DEM's own weight error, w of it)."""
    omega = 2 * math.pi * 15.75 * 0.78
    st = _stepper(monkeypatch, exciter=1, start_steady=True)
    sim = st.sim
    table = sim._dem.reference.table
    H = 2 * math.pi / omega / 64
    t, fy = 0.0, []
    for _ in range(table.n_periods * 64):
        row = st.step(t, H, [0.0, 0.0, 0.0, omega], 0.0)      # no feed: the bed drains
        t += H
    # at this speed, settled: now hold the holdup (no feed, nothing conveyed below)
    feed_end, dis_end, regime, w, p, tau = sim.regime
    assert regime == 2 and 0.0 < w < 1.0 and p != w
    for _ in range(table.n_periods * 64):
        row = dict(zip(NAMES, st.step(t, H, [0.0, 0.0, 0.0, omega], 0.0) + st.flows))
        fy.append((row["F_load_y"], row["ore_holdup"] + row["unsimulated_holdup"]))
        t += H
    f, m = np.array(fy).T
    err = table.metadata["checks"]["weight"]["relative_error"]
    print(f"transition at {omega / 2 / math.pi:.2f} Hz: throw {feed_end:.2f} / {dis_end:.2f}, "
          f"w {w:.3f}, p {p:.3f}, tau {tau:.3f}; mean F_load_y {f.mean() / 1e3:.3f} kN "
          f"against the ore's weight {-9.81 * m.mean() / 1e3:.3f} kN")
    # the holdup drains over the loop (tau > 0): the table's loop mean is exact only for
    # a held holdup, so allow its change over the loop besides the DEM's weight error
    drift = (m.max() - m.min()) / m.mean()
    assert f.mean() == pytest.approx(-9.81 * m.mean(), rel=abs(err) + drift + 1e-3)


def test_one_table_far_from_its_own_holdup_is_said():
    """dem_table a single member at another feed: its force is scaled with the holdup, which
    no run measured: said (the issue's production_19mm_feed150 at the default feed)."""
    st, _ = build_stepper({**parameter_defaults(), "dem_table": "production_19mm_feed150"}, FEED)
    t = 0.0
    for _ in range(3):
        st.step(t, 1e-3, [0.0] * 4, FEED)
        t += 1e-3
    text = "\n".join(st.warnings)
    assert "of the one DEM run of dem_table's" in text, text
    st2, _ = build_stepper(parameter_defaults(), FEED)
    st2.step(0.0, 1e-3, [0.0] * 4, FEED)
    assert not any("one DEM run" in m for m in st2.warnings)


def test_a_support_that_tilts_the_decks_is_said():
    """K_ay at 2 % (the issue's weakened spring): the ore's weight tilts the decks by about
    3 deg of their 5 deg slope, which no DEM run had: said at initialisation."""
    _, warnings = build_stepper({**parameter_defaults(), "K_ay": 0.02 * 4992000.0}, FEED)
    said = [w for w in warnings if "tilts the decks" in w]
    assert said and "+2.91 deg" in said[0], warnings
    _, warnings = build_stepper(parameter_defaults(), FEED)
    assert not any("tilts the decks" in w for w in warnings)


def test_the_throw_from_the_models_poles_is_the_steady_solution():
    """SteadyThrow's sum over the six poles against the 3 x 3 complex solve of the steady
    motion, 0.05 to 20 Hz (the unbalance's force at each speed): round-off of the
    eigen-decomposition, measured 6e-14."""
    from vibscreen.bed_regime import SteadyThrow
    empty = reference_empty_screen()
    model = ScreenModel(empty)
    ends = deck_end_positions(empty, 1.065, 1.220)
    throw = SteadyThrow(model, ends)
    b = model.params.beta
    for f in np.linspace(0.05, 20.0, 400):
        om = 2 * math.pi * f
        force = empty.unbalance_kg_m * om * om
        Q = np.linalg.solve(model.K - om * om * model.M + 1j * om * model.C,
                            model.force_direction * force)
        normal = -math.sin(b) * Q[0] + math.cos(b) * Q[1]
        direct = [om * om / (9.81 * math.cos(b)) * abs(normal + Q[2] * s) for s in ends]
        assert throw(force, om) == pytest.approx(direct, rel=1e-12)


def _speed_family_stepper(monkeypatch, **params):
    """The FMU's stepper on the default family given a run at 13.125 Hz (made here from
    the reference table: its samples stretched to the slower period, its oscillating
    force 1.3 times, its bed 4 % heavier) and a law under which the DEM force acts whole
    from throw 2.5 on (the run's throw is about 2.8)."""
    from fmu_support import with_slower_run
    from vibscreen import dem_catalogue
    real = dem_catalogue.load_family
    law = RegimeLaw((0.0, 1.0, 2.0, 2.5), (0.0, 0.0, 0.6, 1.0), (0.0, 0.0, 0.8, 1.0),
                    (0.0, 0.4, 0.8, 1.0), "<test>", ("slow",))

    def with_speed(*a, **k):
        out = with_slower_run(real(*a, **k))
        out.regime_law = law
        return out
    monkeypatch.setattr(dem_catalogue, "load_family", with_speed)
    values = {**parameter_defaults(), "exciter": 1, **params}
    return build_stepper(values, FEED)[0]


def test_a_run_at_another_speed_is_the_force_at_that_speed_and_between(monkeypatch):
    """Held at the speed run's 13.125 Hz the tables' force is that run's (at the holdup
    on the decks, scaled through zero as a one-run family); at the family's 15.75 Hz the
    same bits as without the speed run; between, the two placed by the throw; the log
    names the speeds the runs cover."""
    plain = _stepper(monkeypatch, exciter=1)       # the family alone (LAW: 1 from throw 3)
    assert not plain.sim._dem.speed_members
    st = _speed_family_stepper(monkeypatch)
    sim, fam = st.sim, st.sim._dem
    slow = fam.speed_members[0]
    H, t, said = 1e-3, 0.0, []

    def hold(hz, n):
        nonlocal t
        for _ in range(n):
            row = st.step(t, H, [0.0, 0.0, 0.0, 2 * math.pi * hz], FEED)
            t += H
            said.extend(st.warnings)
            st.warnings.clear()
        return row
    hold(13.125, 300)
    assert fam.speed_shares == (1.0,) and sim.regime[2] == 3
    assert st.holdup.family is fam          # the products mix the runs as the force does
    m = sim.ore_holdup_kg
    phase = sim.exciter.phase_at(sim.t)
    want = np.array(slow.force_at_phase(phase)) * m / slow.holdup_kg + sim._carried_weight(m)
    assert np.allclose(sim.applied_force_now(), want, rtol=1e-13, atol=1e-6)
    assert not any("were run at" in w for w in said)
    # between the runs: the throw places the force
    hold(14.4, 50)
    (lam,) = fam.speed_shares
    assert 0.0 < lam < 1.0 and sim.regime[2] == 3
    theta = 0.5 * (sim.regime[0] + sim.regime[1])
    assert lam == pytest.approx((sim._family_throw - theta)
                                / (sim._family_throw - sim._speed_throws[0]), rel=1e-12)
    # below the slowest run the data end, and the log says which speeds they cover
    hold(12.0, 20)
    assert sum("run at 13.125 and 15.75 Hz" in w for w in said) == 1
    # at the family's speed: the family alone, the same rows as without the speed run
    st = _speed_family_stepper(monkeypatch)
    t = 0.0
    for _ in range(300):
        a = plain.step(t, H, [0.0, 0.0, 0.0, 2 * math.pi * 15.75], FEED) + plain.flows
        b = st.step(t, H, [0.0, 0.0, 0.0, 2 * math.pi * 15.75], FEED) + st.flows
        t += H
    assert st.sim._dem.speed_shares == (0.0,)
    keep = [i for i, n in enumerate(NAMES) if n not in ("ore_regime",)]
    assert np.array_equal(np.array(a)[keep], np.array(b)[keep])


def test_runs_at_other_speeds_that_the_throw_cannot_tell_apart_are_left_out_and_said():
    """No exciter force (F = 0): every speed throws nothing, so the run at 13.125 Hz cannot
    be placed by the throw; the family's own runs act and the start's warnings say why."""
    stepper, warnings = build_stepper({**parameter_defaults(), "F": 0.0}, FEED)
    assert stepper.sim._dem.speed_shares == (0.0,)
    assert any("DEM runs at other speeds (13.125 Hz) are not used" in w for w in warnings)
