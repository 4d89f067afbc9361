"""DEM runs of transients (no LIGGGHTS here; tests/test_dem_liggghts.py runs one): the
motion history's file and checks, the run commands a history and a feed stop render to,
the coast-down law against a numerical integration of its equation, and the coast-down's
history against the harmonic motion it starts from and the model's steady motion."""
from __future__ import annotations

import dataclasses
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen.dem.coastdown import CoastDownLaw, _harmonic_accelerations, coastdown_history  # noqa: E402
from vibscreen.dem.config import ConfigError, load_config  # noqa: E402
from vibscreen.dem.input_deck import render_input, run_commands  # noqa: E402
from vibscreen.dem.motion_history import (HISTORY_COLUMNS, HistoryError, MotionHistory,  # noqa: E402
                                          read_history, write_history)

CONFIGS = ROOT / "dem_tables" / "configs"


def _history(cfg, t0_s, t1_s, every=10):
    t = np.arange(round(t0_s / cfg.dt_s / every), round(t1_s / cfg.dt_s / every) + 1) \
        * every * cfg.dt_s
    acc = _harmonic_accelerations(cfg, t)
    return MotionHistory("<test>", "", tuple(t), *(tuple(acc[:, j]) for j in range(4)),
                         tuple(np.full(t.size, cfg.frequency_hz)))


def _smoke(**changes):
    return dataclasses.replace(load_config(CONFIGS / "smoke.toml"), **changes)


def test_harmonic_runs_render_as_before_and_a_feed_stop_splits_the_run():
    cfg = _smoke()
    text, feeding, files = run_commands(cfg, 0)
    assert feeding and not files
    assert text.splitlines()[0] == f"run             {cfg.total_steps} upto"
    assert text.splitlines()[-1] == "unfix           ins"
    stopped = dataclasses.replace(cfg, feed_stop_s=1.0)
    stop = round(1.0 / cfg.dt_s)
    lines = run_commands(stopped, 0)[0].splitlines()
    assert lines == [f"run             {stop} upto", "unfix           ins",
                     f"run             {cfg.total_steps} upto"]     # setup again after unfix
    # resumed after the stop: no insertion at all, nothing to remove
    after = render_input(stopped, "seg01", "restart/a.restart", 10.0, stop + 2000)
    assert "insert/stream" not in after and "unfix" not in after
    assert f"run             {cfg.total_steps} upto" in after


def _simulate_commands(text: str, files: dict, start: int) -> list:
    """Follow the commands as LIGGGHTS does: [(from step, to step, interval read)]: which
    line of the history's files each run reads (None before the history)."""
    lines = text.splitlines()
    on_values = [float(v) for v in files[next(f for f in files if f.endswith("/on.txt"))].split()]
    step, line_no, out, i, loops, on = start, None, [], 0, {}, None
    labels = {ln.split()[1]: j for j, ln in enumerate(lines) if ln.startswith("label")}
    skip_jump = False
    while i < len(lines):
        ln = lines[i].split()
        if ln[0] == "variable" and ln[2] == "file":
            line_no = 0 if line_no is None else line_no
            if ln[1] == "h_on":
                on = on_values[0]
        elif ln[0] == "variable" and ln[2] == "loop":
            loops[ln[1]] = int(ln[3])
        elif ln[0] == "run":
            end = int(ln[1]) if "upto" in ln else step + int(ln[1])
            assert end > step
            out.append((step, end, line_no if on == 1.0 else None))
            step = end
        elif ln[0] == "next":
            for v in ln[1:]:
                if v in loops:
                    loops[v] -= 1
                    skip_jump |= loops[v] == 0
            if "h_t0" in ln:
                line_no += 1
            if "h_on" in ln:
                on = on_values[1]
        elif ln[0] == "jump":
            if not skip_jump:
                i = labels[ln[2]]
            skip_jump = False
        i += 1
    return out


def test_a_history_runs_interval_by_interval_with_its_numbers():
    cfg = _smoke()
    hist = _history(cfg, 1.0, cfg.total_steps * cfg.dt_s)
    samples = hist.steps(cfg.dt_s)
    every = samples[1] - samples[0]
    # the feed stops in the middle of an interval, which it splits
    stop = samples[1000] + 5
    c = dataclasses.replace(cfg, motion_history=hist, feed_stop_s=stop * cfg.dt_s)
    text, feeding, files = run_commands(c, 0, "seg00")
    assert feeding and len(text.splitlines()) < 60        # loops, not a run per interval
    runs = _simulate_commands(text, files, 0)
    assert runs[0] == (0, samples[0], None)                # the harmonic motion first
    assert runs[-1][1] == cfg.total_steps
    for a, b, line in runs[1:]:
        k = (a - samples[0]) // every                      # the interval the run lies in
        assert line == k and b <= samples[0] + (k + 1) * every
    assert any(b == stop for _, b, _ in runs) and text.count("unfix           ins") == 1
    assert text.index("unfix") < text.index(f"run             {samples[1001]} upto")
    # the files: interval k's value at its start and its slope to the next sample
    acy = files["seg00/motion/acy.txt"].split()
    rate = files["seg00/motion/acy_rate.txt"].split()
    t0 = files["seg00/motion/t0.txt"].split()
    k = 37
    assert float(t0[k]) == hist.t_s[k] and float(acy[k]) == hist.a_y_m_s2[k]
    assert float(acy[k]) + float(rate[k]) * (hist.t_s[k + 1] - hist.t_s[k]) == pytest.approx(
        hist.a_y_m_s2[k + 1], rel=1e-12, abs=1e-12)
    assert len(acy) == len(samples)      # one more than read (the last one repeated)
    # a resume inside the history starts with the interval that holds its step
    start = samples[100] + 3
    text2, _, files2 = run_commands(c, start, "seg01")
    runs2 = _simulate_commands(text2, files2, start)
    assert runs2[0] == (start, samples[101], 0)
    assert float(files2["seg01/motion/t0.txt"].split()[0]) == hist.t_s[100]
    assert runs2[-1][1] == cfg.total_steps
    # LIGGGHTS' setup on the segment's first run and after the feed stops only
    runs_text = [ln for ln in text.splitlines() if ln.startswith("run")]
    assert [("pre no" not in r) for r in runs_text].count(True) == 2


def test_history_file_round_trip_and_errors(tmp_path):
    cols = {c: [0.0, 1.0, 2.0] for c in HISTORY_COLUMNS}
    cols["t_s"] = [0.0, 0.5, 1.0]
    p = write_history(tmp_path / "h.csv", cols, ["made by a test"])
    h = read_history(p)
    assert h.t_s == (0.0, 0.5, 1.0) and h.a_y_m_s2 == (0.0, 1.0, 2.0) and len(h.sha256) == 64
    assert p.stat().st_mode & 0o777 == 0o644
    text = p.read_text()
    for bad, message in ((text.replace("t_s,", "time,"), "header"),
                         (text.replace("\n1.0,", "\nnan,"), "expected a finite number"),
                         (text.replace("\n1.0,", "\n0.25,"), "expected increasing times")):
        (tmp_path / "bad.csv").write_text(bad)
        with pytest.raises(HistoryError, match=message):
            read_history(tmp_path / "bad.csv")
    with pytest.raises(HistoryError, match="not on the run's step grid"):
        h.steps(0.3)


def test_a_configuration_refuses_a_history_that_cannot_drive_it(tmp_path):
    cfg = load_config(CONFIGS / "smoke.toml")
    dt = cfg.dt_s

    def config_with(times, frame=None):
        cols = {c: [0.0] * len(times) for c in HISTORY_COLUMNS}
        cols["t_s"] = times
        write_history(tmp_path / "m.csv", cols, [])
        extra = f'\nframe = "{frame}"' if frame else ""
        (tmp_path / "c.toml").write_text(
            f'base = "{(CONFIGS / "smoke.toml").as_posix()}"\n[motion]{extra}\n'
            '[motion.history]\nfile = "m.csv"\n')
        return tmp_path / "c.toml"
    good = [k * 10 * dt for k in range(0, int(3.0 / dt / 10) + 2)]
    assert load_config(config_with(good)).motion_history.end_s >= 3.0
    with pytest.raises(ConfigError, match="expected a history that covers it"):
        load_config(config_with(good[:-20]))
    with pytest.raises(ConfigError, match="not on the run's step grid"):
        load_config(config_with([t + 0.3 * dt for t in good]))
    with pytest.raises(ConfigError, match="needs frame = 'deck'"):
        load_config(config_with(good, "moving_mesh"))


def test_the_coast_down_law_is_its_equation_integrated():
    from scipy.integrate import solve_ivp
    law = CoastDownLaw()
    w0 = 2.0 * math.pi * 15.75
    tc = law.coulomb_share * law.torque_rated_n_m

    def rhs(t, w):
        return [-(tc + (law.torque_rated_n_m - tc) * (w[0] / law.speed_rated_rad_s) ** 2)
                / law.inertia_kg_m2]
    stop = law.stop_time_s(w0)
    sol = solve_ivp(rhs, (0.0, stop), [w0], rtol=1e-12, atol=1e-12, dense_output=True)
    for t in np.linspace(0.0, stop, 13):
        assert law.speed(t, w0) == pytest.approx(sol.sol(t)[0], abs=1e-8 * w0)
    assert abs(sol.y[0, -1]) < 1e-7 * w0              # at rest exactly at the stop time
    assert law.speed(stop + 1.0, w0) == 0.0 and law.speed(-1.0, w0) == w0
    # the plant example's motor coasts to 1 % of its speed in 11.85 s (README): the same law
    t1 = next(t for t in np.arange(0.0, stop, 1e-3) if law.speed(t, w0) < 0.01 * w0)
    assert t1 == pytest.approx(11.85, abs=0.01)


def test_the_coast_down_history_joins_the_run_and_follows_the_model():
    from vibscreen.dem_catalogue import load_table
    from vibscreen.loading import loaded_screen
    from vibscreen.model import ScreenModel
    from vibscreen.steady_state import periodic_steady_state
    cfg = load_config(CONFIGS / "production_19mm.toml")
    table = load_table("production_19mm")
    cols, stop = coastdown_history(cfg, table, trip_s=151.0, after_s=0.5)
    t = cols["t_s"]
    harm = _harmonic_accelerations(cfg, t[:1])
    # the first sample is the run's own harmonic motion: no jump where the history begins
    assert cols["a_y_m_s2"][0] == pytest.approx(harm[0, 2], rel=1e-12)
    assert cols["theta_rad"][0] == pytest.approx(harm[0, 0], rel=1e-12)
    # at the trip the model's steady motion of the screen carrying the table's bed (Case
    # 1): its a_y at the trip, against the closed-form steady state (Newmark at h 0.5 ms:
    # (omega h)^2 / 12 = 8e-5 of the amplitude, plus the settling of 0.5 s from its exact
    # start: none, it starts on the steady state)
    empty, _ = table.screen()
    body = loaded_screen(empty, table.case1_ore())
    ss = periodic_steady_state(ScreenModel(body), body.F, body.omega)
    k = int(np.argmin(abs(t - 151.0)))
    amp = abs(ss.Q[1]) * body.omega ** 2
    assert cols["a_y_m_s2"][k] == pytest.approx(ss.a(t[k])[1], abs=2e-4 * amp)
    assert cols["exciter_speed_hz"][k] == pytest.approx(15.75, rel=1e-12)
    assert cols["exciter_speed_hz"][-1] == 0.0 and t[-1] >= 151.0 + stop + 0.5 - 1e-9
    assert stop == pytest.approx(12.035, abs=1e-3)


def test_the_transient_record_reads_phase_throw_and_windows_as_stated():
    """The exciter's phase along the coast-down's history is the integral of its speed
    (against the law integrated by quadrature); a translation normal to the decks of
    amplitude A at omega has the throw number A omega^2 / (g cos beta) at both ends; a
    rotation alone gives the ends throws of opposite sign about the cm in proportion to
    their lever arms; windows are whole revolutions of at least 0.25 s."""
    from scipy.integrate import quad
    from vibscreen.dem import transient
    from vibscreen.dem_catalogue import load_table
    cfg = load_config(CONFIGS / "production_19mm.toml")
    cols, stop = coastdown_history(cfg, load_table("production_19mm"), trip_s=151.0,
                                   after_s=0.5)
    hist = MotionHistory("<test>", "", *(tuple(cols[c]) for c in HISTORY_COLUMNS))
    c = dataclasses.replace(cfg, motion_history=hist, simulated_time_s=float(cols["t_s"][-1]))
    law = CoastDownLaw()
    w0 = 2 * math.pi * 15.75
    for t in (150.2, 151.0, 153.7, 160.0, 163.5):
        want = w0 * min(t, 151.0) + (quad(lambda u: law.speed(u - 151.0, w0), 151.0, t,
                                          limit=200)[0] if t > 151.0 else 0.0)
        got = transient.exciter_phase(c, np.array([t]))[0]
        # the speed is linear between samples 1 ms apart: the phase within 1e-6 rad
        assert got == pytest.approx(want, abs=2e-6), t
    # a pure translation normal to the deck, A = 1 mm at 15.75 Hz
    b = cfg.slope_rad
    t = np.linspace(0.0, 1.0 / 15.75, 257)
    a_n = -1e-3 * w0 ** 2 * np.cos(w0 * t)
    motion = dict(a_x=a_n * math.sin(b), a_y=a_n * math.cos(b), alpha=0 * t, theta=0 * t)
    feed, dis = transient.deck_end_throw(cfg, motion)
    for end in (feed, dis):
        assert 0.5 * np.ptp(end) == pytest.approx(1e-3 * w0 ** 2 / (9.81 * math.cos(b)),
                                                  rel=1e-12)
    # a rotation alone
    motion = dict(a_x=0 * t, a_y=0 * t, alpha=np.cos(w0 * t), theta=0 * t)
    feed, dis = transient.deck_end_throw(cfg, motion)
    assert np.sign(feed[0]) == -np.sign(dis[0])
    # windows: whole revolutions at speed
    phase = transient.exciter_phase(c, np.arange(150.0, 152.0, 1e-3))
    edges, _ = transient._window_edges(c, np.arange(150.0, 152.0, 1e-3), phase, 0.25, 1.0)
    for (ta, rev), (tb, _) in zip(edges, edges[1:]):
        assert rev is not None and tb - ta >= 0.25 - 1e-3
        d = np.interp(tb, np.arange(150.0, 152.0, 1e-3), phase) - np.interp(
            ta, np.arange(150.0, 152.0, 1e-3), phase)
        assert d == pytest.approx(2 * math.pi * rev, abs=1e-6)


def test_the_regime_fit_recovers_the_shares_a_record_was_made_with(tmp_path, monkeypatch):
    """A record made from known shares (the DEM's 1X = p x the table's + (1 - w) x the
    bed's, its drain tau x the law's outflow) gives them back at each window's throw (the
    default family's runs at its own speed: its run at 13.125 Hz would give the force
    there; tests/test_regime_law.py fits with it)."""
    from vibscreen import dem_catalogue
    from vibscreen.dem import regime_fit, transient
    from vibscreen.dem_replay import DemTableFamily
    from vibscreen.products import FamilyHoldup
    real = dem_catalogue.load_family

    def own_speed(*a, **k):
        full = real(*a, **k)
        return DemTableFamily(list(full.members), full.source,
                              full.members.index(full.reference))
    monkeypatch.setattr(dem_catalogue, "load_family", own_speed)
    fam = own_speed("production_19mm", 12.0)
    holdup = FamilyHoldup(fam)
    rows, truth = [], {}
    rng = np.random.default_rng(3)
    speeds = np.linspace(15.75, 4.0, 48)
    for k, f in enumerate(speeds):
        throw = np.mean(regime_fit.fmu_throw(fam, fam.reference.table.screen()[0],
                                             2 * math.pi * f, 1.065, 1.22))
        w = float(np.clip((throw - 1.0) / 2.5, 0.0, 1.0))
        p = float(np.clip(1.3 * (throw - 1.0) / 2.5, 0.0, 1.3)) if throw < 3.5 else 1.0
        tau = w
        table = 60e3 * np.exp(1j * math.radians(23.0 + rng.normal(0, 2)))
        bed = 100e3 * (f / 15.75) ** 2 * np.exp(1j * math.radians(92.0))
        dem = p * table + (1.0 - w) * bed
        ore = 5000.0 - 20.0 * k
        r = {c: None for c in transient.COLUMNS}
        r.update(t_start_s=151.0 + 0.3 * k, t_end_s=151.3 + 0.3 * k, exciter_hz=f,
                 revolutions=4.0, ore_kg=ore, ore_rate_kg_s=-tau * holdup.outflow_kg_s(ore),
                 dem_Fy_mean_N=-9.81 * ore)
        for name, z in (("dem", dem), ("table", table), ("bed", bed)):
            r[f"{name}_Fy_1X_N"] = abs(z)
            r[f"{name}_Fy_1X_deg"] = math.degrees(np.angle(z))
        rows.append(r)
        truth[round(throw, 9)] = (w, p, tau)
    transient.write_record(tmp_path, rows, dict(family="production_19mm", dem_scale=12.0,
                                                feed_stop_s=151.0))
    out = regime_fit.fit(tmp_path, bin_width=0.05)
    for win in out["windows"]:
        w, p, tau = truth[round(win["throw"], 9)]
        assert win["coupling"] == pytest.approx(w, abs=1e-9)
        assert win["pulsation"] == pytest.approx(p, abs=1e-9)
        assert win["transport"] == pytest.approx(tau, rel=1e-9, abs=1e-12)
    # riding (w below 5 %) up to w(throw) = 0.05: throw 1.125, to within the bins
    assert out["riding_below"] <= 1.125 + 0.05 and out["dem_from"] > 3.5
    # the law (bin medians of exact shares) reproduces the DEM's 1X where the shares are
    # smooth: within 3 % away from the kinks
    inner = [w for w in out["windows"] if 1.2 < w["throw"] < 3.3]
    assert max(w["err_law"] for w in inner) < 0.03
    # up to lift-off (throw 1) the law rides: w = p = 0 at its nodes, a node at 1 itself
    law = dict(zip(out["throw_numbers"], zip(out["coupling"], out["pulsation"])))
    assert law[regime_fit.LIFT_OFF_THROW] == (0.0, 0.0)
    assert all(v == (0.0, 0.0) for t, v in law.items() if t <= regime_fit.LIFT_OFF_THROW)


def test_a_steady_run_at_another_speed_keeps_the_clock_and_moves_as_the_library(tmp_path):
    """The speed run's configuration: the base's time step (768 steps a period at 13.125
    Hz = 640 at 15.75), its motion replacing the base's Table 2 form, the steady 1X of the
    screen carrying the table's bed under F (f / f_0)^2; a speed off the step grid refused."""
    from vibscreen.dem.motion import steady_harmonic
    from vibscreen.dem.speed_run import main, speed_config_text
    from vibscreen.dem_catalogue import load_table
    from vibscreen.loading import loaded_screen
    from vibscreen.model import ScreenModel
    base = CONFIGS / "production_19mm.toml"
    out = tmp_path / "fast.toml"
    ck = ROOT / "dem_tables" / "checkpoints" / "production_19mm_t150"
    assert main([str(base), "production_19mm", str(out), "--frequency", "13.125",
                 "--checkpoint", str(ck), "--simulated-time", "190"]) == 0
    cfg, cfg0 = load_config(out), load_config(base)
    assert cfg.dt_s == pytest.approx(cfg0.dt_s, rel=1e-15) and cfg.steps_per_period == 768
    # the base's 64 force samples a period (a steady window of whole periods needs them)
    assert cfg.force_output_every_steps == 12 and cfg0.force_output_every_steps == 10
    # the shipped configuration is the generator's (the run's own first part had 10, the
    # generator's error then: dem_tables/README.md, "The reduced-speed run")
    shipped = load_config(CONFIGS / "production_19mm_13hz.toml")
    assert (shipped.force_output_every_steps, shipped.motion_harmonics) == (
        cfg.force_output_every_steps, cfg.motion_harmonics)
    table = load_table("production_19mm")
    screen, _ = table.screen()
    om = 2 * math.pi * 13.125
    want = steady_harmonic(ScreenModel(loaded_screen(screen, table.case1_ore())),
                           screen.unbalance_kg_m * om ** 2, om)
    (h,) = cfg.motion_harmonics
    assert h.y_amplitude_m == pytest.approx(want.y_amplitude_m, rel=1e-8)
    assert h.theta_phase_rad == pytest.approx(want.theta_phase_rad, abs=1e-8)
    with pytest.raises(ConfigError, match="whole number"):
        speed_config_text(base, table, 13.0, ck, 190.0, tmp_path / "x.toml", "x")
    # 15.75 x 640 / 700 Hz: 700 steps a period, not a multiple of 64 samples
    with pytest.raises(ConfigError, match="not a whole number of the base's 64 force samples"):
        speed_config_text(base, table, 15.75 * 640 / 700, ck, 190.0, tmp_path / "y.toml", "y")


def test_the_run_up_starts_from_rest_and_follows_the_motor_and_the_model(tmp_path):
    """The run-up's drive is the plant example's motor (99 % of its speed 4.52 s after the
    switch-on, as tests/test_plant.py measures that FMU), its history starts at rest (the
    coast-down's end) and ends on the loaded screen's steady motion at 15.75 Hz."""
    from vibscreen.dem.runup import DirectOnLineStart, main, runup_history
    from vibscreen.dem.config import load_config
    from vibscreen.dem_catalogue import load_table
    from vibscreen.loading import loaded_screen
    from vibscreen.model import ScreenModel
    from vibscreen.steady_state import periodic_steady_state
    motor = DirectOnLineStart()
    t = np.arange(0.0, 8.0, 1e-3)
    w = motor.speeds(t)
    w_rated = 2 * math.pi * 15.75
    assert t[np.argmax(w >= 0.99 * w_rated)] == pytest.approx(4.52, abs=2e-3)
    assert w[-1] == pytest.approx(w_rated, rel=1e-6)
    cfg = load_config(ROOT / "dem_tables" / "configs" / "production_19mm.toml")
    table = load_table(ROOT / "dem_tables" / "production_19mm")
    start = 166.03571428571428
    cols = runup_history(cfg, table, start, 8.0)
    assert cols["t_s"][0] == pytest.approx(start, abs=1e-9)
    assert all(cols[k][0] == 0.0 for k in ("theta_rad", "a_x_m_s2", "a_y_m_s2", "alpha_rad_s2",
                                           "exciter_speed_hz"))
    # the last period: the steady motion of the screen carrying the bed, at 15.75 Hz
    screen, _ = table.screen()
    ss = periodic_steady_state(ScreenModel(loaded_screen(screen, table.case1_ore())), screen.F,
                               screen.omega)
    last = cols["t_s"] > cols["t_s"][-1] - 1.0 / 15.75
    amp = 0.5 * np.ptp(cols["a_y_m_s2"][last])
    assert amp == pytest.approx(0.5 * np.ptp(ss.a(cols["t_s"][last])[:, 1]), rel=0.01)
    # the command line writes a configuration that loads, and refuses a run of no time
    ck = ROOT / "dem_tables" / "checkpoints" / "coastdown_19mm_t166"
    args = [str(ROOT / "dem_tables" / "configs" / "production_19mm.toml"),
            str(ROOT / "dem_tables" / "production_19mm"), str(tmp_path / "runup.toml"),
            "--checkpoint", str(ck)]
    assert main(args + ["--run-s", "0"]) == 2 and not (tmp_path / "runup.toml").exists()
    assert main(args + ["--run-s", "2"]) == 0
    run_cfg = load_config(tmp_path / "runup.toml")
    assert run_cfg.feed_stop_s == pytest.approx(start) and run_cfg.motion_history is not None
