"""Post-processing on synthetic data: Case 1 ore by hand, steady window, spectrum, geometry."""
import math
from pathlib import Path

import numpy as np
import pytest

from vibscreen.dem import geometry as g
from vibscreen.dem.config import load_config
from vibscreen.dem.postprocess import case1_from_dumps, ore_on_decks_mask
from vibscreen.dem.run_folder import RunData
from vibscreen.dem.spectra import spectrum_multiples, weight_check
from vibscreen.dem.steady import NotSteadyError, find_steady_window

CONFIGS = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"


@pytest.fixture(scope="module")
def production():
    return load_config(CONFIGS / "production.toml")


def _write_dump(path, step, rows):
    """A LIGGGHTS 'dump custom' file with the columns the run writes."""
    lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(rows)),
             "ITEM: BOX BOUNDS ff ff ff", "0 9", "0 3", "0 0.305",
             "ITEM: ATOMS id type x y z vx vy vz radius mass"]
    for k, (x, y, r, m) in enumerate(rows, start=1):
        lines.append(f"{k} 1 {x!r} {y!r} 0.15 0 0 0 {r!r} {m!r}")
    path.write_text("\n".join(lines) + "\n")


def test_case1_from_dumps_matches_equations_by_hand(tmp_path, production):
    cfg = production
    # three particles on the upper deck near its feed end, one in the chute (not ore)
    rows = [(1.0, 1.80, 0.02, 2.0), (2.0, 1.75, 0.01, 1.0), (3.0, 1.65, 0.03, 3.0),
            (0.3, 2.50, 0.02, 5.0)]
    seg = tmp_path / "seg00"
    seg.mkdir()
    step = 1000
    _write_dump(seg / f"dump.{step:010d}.txt", step, rows)
    t = step * cfg.dt_s
    got = case1_from_dumps(tmp_path, cfg, t - 1e-9, t + 1e-9)
    # by hand, eqs (1a)-(1f) for the first three, times 12, solid spheres (2/5 m r^2)
    M = 2.0 + 1.0 + 3.0                                         # 6 kg
    x_cm = (2.0 * 1.0 + 1.0 * 2.0 + 3.0 * 3.0) / M             # 13/6 m
    y_cm = (2.0 * 1.80 + 1.0 * 1.75 + 3.0 * 1.65) / M          # 10.3/6 m
    I_own = 0.4 * (2.0 * 0.02 ** 2 + 1.0 * 0.01 ** 2 + 3.0 * 0.03 ** 2)
    I_par = (2.0 * ((1.0 - x_cm) ** 2 + (1.80 - y_cm) ** 2)
             + 1.0 * ((2.0 - x_cm) ** 2 + (1.75 - y_cm) ** 2)
             + 3.0 * ((3.0 - x_cm) ** 2 + (1.65 - y_cm) ** 2))
    beta = math.radians(5.0)
    a_em, b_em, c, h_em, h_low = 2.054, 3.896, 1.065, 0.298, 0.932   # parameter card
    a_ore = a_em + b_em + c - x_cm / math.cos(beta)
    y_low = 0.960 - x_cm * math.tan(beta)        # lower deck under the ore's cm
    h_ore = (y_cm - y_low) / math.cos(beta) - (h_low - h_em)
    assert got["n_dumps"] == 1 and got["particles_mean"] == 3
    assert got["M_ore_kg"] == pytest.approx(12.0 * M, rel=1e-12)
    assert got["I_ore_kg_m2"] == pytest.approx(12.0 * (I_own + I_par), rel=1e-12)
    assert got["a_ore_m"] == pytest.approx(a_ore, abs=1e-12)
    assert got["h_ore_m"] == pytest.approx(h_ore, abs=1e-12)


def test_case1_from_dumps_places_the_ore_on_the_runs_own_screen(tmp_path):
    """A configuration with a [screen] (another screen's supports, cm and lower deck): the
    ore is placed relative to that screen, not the reference's (whose numbers would give
    a_ore 4.840 m where the other screen's own supports give 4.190 m), and the table records it."""
    from vibscreen.dem.postprocess import screen_record
    other = dict(name="other", M_em=20000.0, I_em=5e5, a_em=2.3, b_em=3.0, h_em=0.35,
                 p_em=1.0, alpha=2.3, beta=math.radians(5.0), F=1e6, f=15.75, K_ax=2e6,
                 K_bx=2e6, K_ay=5e6, K_by=5e6, C_ax=1e4, C_bx=1e4, C_ay=5e4, C_by=5e4,
                 c=1.065, d=1.22, h_m_sup=0.03, h_m_inf=0.9, y_m_inf=1.0, y_m_sup=1.88,
                 y_ch=2.575)
    lines = [f'base = "{(CONFIGS / "production.toml").as_posix()}"', "[screen]"]
    lines += [f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"'
              for k, v in other.items()]
    (tmp_path / "other.toml").write_text("\n".join(lines) + "\n")
    cfg = load_config(tmp_path / "other.toml")
    rows = [(1.0, 1.80, 0.02, 2.0), (2.0, 1.75, 0.01, 1.0), (3.0, 1.65, 0.03, 3.0)]
    run = tmp_path / "run"
    (run / "seg00").mkdir(parents=True)
    step = 1000
    _write_dump(run / "seg00" / f"dump.{step:010d}.txt", step, rows)
    t = step * cfg.dt_s
    got = case1_from_dumps(run, cfg, t - 1e-9, t + 1e-9)
    M = 6.0
    x_cm = 13.0 / M
    y_cm = 10.3 / M
    beta = other["beta"]
    a_ore = other["a_em"] + other["b_em"] + other["c"] - x_cm / math.cos(beta)
    y_low = other["y_m_inf"] - x_cm * math.tan(beta)
    h_ore = (y_cm - y_low) / math.cos(beta) - (other["h_m_inf"] - other["h_em"])
    assert got["a_ore_m"] == pytest.approx(a_ore, abs=1e-12)
    assert got["h_ore_m"] == pytest.approx(h_ore, abs=1e-12)
    assert abs(got["a_ore_m"] - (2.054 + 3.896 + 1.065 - x_cm / math.cos(beta))) > 0.1
    record = screen_record(cfg)
    assert record["name"] == "other" and record["a_em"] == 2.3
    assert screen_record(load_config(CONFIGS / "production.toml"))["name"] == "reference"


def test_ore_region_excludes_chute_and_leavers(production):
    cfg = production
    x = np.array([1.0, 0.3, 8.5, 4.0, 4.0])
    y = np.array([1.80, 2.50, 1.0, 0.96 - 4.0 * math.tan(cfg.slope_rad) + 0.02, 0.2])
    assert ore_on_decks_mask(x, y, cfg).tolist() == [True, False, False, True, False]


def _run_data(mass, nout=10, spp_steps=640, fy=None):
    n = mass.size
    step = (np.arange(n) + 1) * nout
    fy = -9.81 * mass if fy is None else fy
    z = np.zeros(n)
    return RunData(step=step, t_center_s=step * 1e-4, fx_dem_n=z, fy_dem_n=fy, mz_dem_nm=z,
                   fy_by_mesh_n={}, ore_mass_kg=mass, n_particles=z, dt_s=1e-4, nout=nout,
                   info={})


def test_steady_window_starts_after_the_ramp_on_whole_periods():
    per = 64                            # samples per period (640 steps / 10)
    ramp = np.linspace(0.0, 100.0, 40 * per)
    rng = np.random.default_rng(1)
    level = 100.0 + rng.normal(0.0, 0.5, 30 * per)   # +-0.5 % noise per sample
    # feed 50 kg/s: the ramp fills at 100 kg / 2.54 s = 39 kg/s, the level holds
    win = find_steady_window(_run_data(np.concatenate([ramp, level])), 640, 50.0, band=0.03,
                             min_periods=16)
    assert win.steady
    assert abs(win.accumulation_kg_s) <= 0.05 * 50.0
    # 3 % below 100 kg is reached at period 38.8 of the ramp: the window starts there
    assert 38 <= win.first_sample // per <= 40
    assert win.first_sample % per == 0 and win.n_samples == win.n_periods * per
    assert win.first_sample + win.n_samples == 70 * per


def test_no_steady_window_is_an_error_unless_allowed():
    mass = np.linspace(0.0, 100.0, 50 * 64)
    with pytest.raises(NotSteadyError, match="is not steady over any window.*--allow-unsteady"):
        find_steady_window(_run_data(mass), 640, 50.0, band=0.03, min_periods=16)
    win = find_steady_window(_run_data(mass), 640, 50.0, band=0.03, min_periods=16,
                             require_steady=False)
    assert not win.steady and win.n_periods == 16
    assert win.steadiness["steady_by_today"] is False


def test_a_window_of_a_multiple_of_periods_drops_the_periods_before_it():
    # a level bed over 45 whole periods: the earliest window is all 45; asked for a multiple
    # of 2 (a bed bouncing at half the drive frequency), it drops the first period
    per = 64
    mass = 100.0 + np.random.default_rng(2).normal(0.0, 0.5, 45 * per)
    one = find_steady_window(_run_data(mass), 640, 50.0, min_periods=16)
    two = find_steady_window(_run_data(mass), 640, 50.0, min_periods=16, periods_multiple=2)
    assert (one.n_periods, one.first_sample) == (45, 0)
    assert (two.n_periods, two.first_sample) == (44, per)
    assert two.steady and two.first_sample + two.n_samples == mass.size
    # the unsteady fallback keeps the multiple too
    ramp = np.linspace(0.0, 100.0, 45 * per)
    assert find_steady_window(_run_data(ramp), 640, 50.0, min_periods=17, require_steady=False,
                              periods_multiple=2).n_periods == 18
    with pytest.raises(ValueError, match=r"periods_multiple = 0; expected a whole number >= 1"):
        find_steady_window(_run_data(mass), 640, 50.0, periods_multiple=0)


def test_a_slowly_filling_deck_is_not_steady_even_within_the_band():
    # 300 kg rising at 6.5 kg/s (what the production run did at 27 s): over 1 s the mass
    # stays within +-3 %, but the deck is still filling at 58 % of a 11.3 kg/s feed
    t = np.arange(64 * 40) * (1 / 15.75 / 64)
    mass = 300.0 + 6.5 * (t - t[-1])
    with pytest.raises(NotSteadyError, match="accumulation below 0.452 kg/s, 80% of the limit "
                                             "0.565 kg/s"):
        find_steady_window(_run_data(mass), 640, 11.3, band=0.03, min_periods=16)


def test_a_window_keeps_a_margin_to_its_limit():
    """Filling at 90 % of the limit (5 % of the feed) is steady only narrowly: refused; at
    70 % the window passes, and its steadiness says the margin and the halves' rates."""
    t = np.arange(64 * 40) * 1e-3                   # _run_data's clock: dt 1e-4 s, 10 a sample
    for share, ok in ((0.9, False), (0.7, True)):
        mass = 300.0 + share * 0.05 * 11.3 * (t - t[-1])
        if not ok:
            with pytest.raises(NotSteadyError):
                find_steady_window(_run_data(mass), 640, 11.3, band=0.03, min_periods=16)
            continue
        win = find_steady_window(_run_data(mass), 640, 11.3, band=0.03, min_periods=16)
        st = win.steadiness
        assert st["whole_margin"] == pytest.approx(0.7, rel=1e-3) and st["steady_by_today"]
        assert st["first_half_kg_s"] == pytest.approx(st["second_half_kg_s"], rel=1e-3)


def test_spectrum_amplitudes_at_multiples_of_running_speed():
    spp, n_periods = 64, 10
    k = np.arange(spp * n_periods)
    phase = 2 * np.pi * k / spp
    sig = -2000.0 + 300.0 * np.sin(phase) + 50.0 * np.cos(2 * phase + 0.3) + 7.0 * np.sin(1.5 * phase)
    s = spectrum_multiples(sig, spp)
    assert s["mean"] == pytest.approx(-2000.0, abs=1e-9)
    assert s["1X"] == pytest.approx(300.0, rel=1e-9)
    assert s["2X"] == pytest.approx(50.0, rel=1e-9)
    assert s["1.5X"] == pytest.approx(7.0, rel=1e-9)
    assert s["3X"] == pytest.approx(0.0, abs=1e-9)
    assert s["largest_order"] == 1.0


def test_weight_check_numbers():
    mass = np.full(100, 10.0)
    wc = weight_check(-9.81 * mass * 1.02, mass, 9.81)
    assert wc["relative_error"] == pytest.approx(-0.02, abs=1e-12)
    assert wc["max_Fy_over_weight"] == pytest.approx(-1.02, abs=1e-12)


def test_slot_patterns_match_the_paper(production):
    up, low = production.upper.pattern, production.lower.pattern
    # integer slots per 305 mm module: as close to 30 % and 36 % as counts allow
    assert up.open_area_fraction == pytest.approx(0.30, abs=0.012)
    assert low.open_area_fraction == pytest.approx(0.36, abs=0.012)
    assert (up.slot_length_m, up.slot_width_m) == (0.060, 0.020)
    assert (low.slot_length_m, low.slot_width_m) == (0.047, 0.011)
    # slots are long in the flow direction and leave bars between them
    for p in (up, low):
        assert p.module_length_m / p.rows_along_flow > p.slot_length_m
        assert p.module_width_m / p.columns_across > p.slot_width_m


def test_deck_mesh_is_conforming_and_at_the_card_heights(production):
    deck = g.DeckSpec("upper", 1.875, production.slope_rad, 0.065, 2, production.upper.pattern)
    tris = g.deck_triangles(deck)
    edges = {}
    for t in tris:
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            key = tuple(sorted((tuple(round(v, 9) for v in a), tuple(round(v, 9) for v in b))))
            edges[key] = edges.get(key, 0) + 1
    # every edge is shared by at most two triangles (no T-junction double contacts)
    assert max(edges.values()) <= 2
    # top-surface vertices lie on y = 1.875 - x tan(beta)
    tb = math.tan(production.slope_rad)
    top = [v for t in tris for v in t
           if abs(v[1] - (1.875 - v[0] * tb)) < 1e-9]
    assert len(top) > 0
    # the upper deck passes 0.020 m below the empty screen's cm (h_m,sup of the card)
    y_at_cm = g.deck_top_height_m(1.875, production.slope_rad, 4.942)
    assert (1.463 - y_at_cm) * math.cos(production.slope_rad) == pytest.approx(0.020, abs=5e-4)
    # open area of the generated top surface
    area = 0.0
    for t in tris:
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = t
        u = np.array([bx - ax, by - ay, bz - az])
        v = np.array([cx - ax, cy - ay, cz - az])
        nrm = np.cross(u, v)
        if abs(nrm[1]) > 0.99 * np.linalg.norm(nrm):      # top surface, not slot walls
            area += 0.5 * np.linalg.norm(nrm)
    full = 2 * 0.305 * 0.305
    assert 1.0 - area / full == pytest.approx(production.upper.pattern.open_area_fraction,
                                              abs=1e-9)


def _write_segment(seg, start_step, dumps, outlets, insertions):
    """A run segment as the runner leaves it: segment.json, dumps (step -> [(id, d)]),
    per-rank outlet logs (name -> [(id, printed time, d)]) and the log's insertion lines
    (step, n, running total)."""
    import json
    seg.mkdir(parents=True)
    (seg / "segment.json").write_text(json.dumps(dict(start_step=start_step)))
    for step, rows in dumps.items():
        lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(rows)),
                 "ITEM: BOX BOUNDS ff ff ff", "0 9", "0 3", "0 0.305",
                 "ITEM: ATOMS id type x y z vx vy vz radius mass"]
        lines += [f"{i} 1 4.0 0.5 0.15 0 0 0 {d / 2!r} 1.0" for i, d in rows]
        (seg / f"dump.{step:010d}.txt").write_text("\n".join(lines) + "\n")
    for name in ("upper", "lower", "under"):
        rows = outlets.get(name, [])
        (seg / f"out_{name}.txt.0").write_text(
            "# ID time  diameter x y z u v w  (ex ey ez, color)\n"
            + "".join(f"{i}   {t}  {d} 8.244 0.3 0.1 0.5 -0.2 0\n" for i, t, d in rows))
        (seg / f"out_{name}.txt.1").write_text("# ID time  diameter x y z u v w  (ex ey ez, color)\n")
    (seg / "log.liggghts").write_text("".join(
        f"INFO: Particle insertion ins: inserted {n} particle templates (mass 1.0e+00) at step "
        f"{s}\n - a total of {total} particle templates (mass 9.0e+00) inserted so far.\n"
        for s, n, total in insertions))


def _ledger_run(tmp_path, production, drop_from_end=()):
    """Two segments, resumed at step 1 512 000 (150.0 s; the logs print times to 0.1 s):
    particle 2 left just after the restart and is logged by both segments, particle 3 left
    0.6 s after it in the first segment only (the resumed one kept it on the deck)."""
    run = tmp_path / "run"
    a, restart, b = 1_500_000, 1_512_000, 1_530_000
    end = [(i, d) for i, d in [(3, 0.021), (4, 0.021), (5, 0.021), (6, 0.021), (8, 0.045),
                               (9, 0.076)] if i not in drop_from_end]
    _write_segment(run / "seg00", 0,
                   {a: [(1, 0.045), (2, 0.045), (3, 0.021), (4, 0.021), (5, 0.021), (6, 0.021)]},
                   {"upper": [(1, "149.5", 0.045), (2, "150", 0.045)],
                    "lower": [(3, "150.6", 0.021)]},
                   [(1_499_000, 2, 6), (1_505_000, 2, 8)])
    _write_segment(run / "seg01", restart, {b: end},
                   {"upper": [(2, "150", 0.045)], "under": [(7, "151", 0.021)]},
                   [(1_520_000, 1, 9)])
    t = lambda step: step * production.dt_s   # noqa: E731
    return run, t(a), t(b)


def test_ledger_counts_each_particle_once_across_a_resume(tmp_path, production):
    from vibscreen.dem.ledger import mass_balance
    from vibscreen.dem.run_folder import outlet_records
    run, ta, tb = _ledger_run(tmp_path, production)
    rec = outlet_records(run, production.dt_s)
    assert rec["upper"][0].tolist() == [1, 2] and rec["lower"][0].tolist() == []
    assert rec["under"][0].tolist() == [7]
    led = mass_balance(run, production, ta, tb)
    assert (led["particles_fed"], led["particles_inserted_by_log"]) == (3, 3)
    assert (led["particles_lost"], led["particles_counted_twice"]) == (0, 0)
    by_d = {c["diameter_mm"]: c for c in led["classes"]}
    assert [by_d[45.0][k] for k in ("in_box_start", "in_box_end", "left_over_upper",
                                    "fed_counted")] == [2, 1, 2, 1]
    assert [by_d[21.0][k] for k in ("in_box_start", "in_box_end", "left_over_lower",
                                    "passed_lower", "fed_counted")] == [4, 4, 0, 1, 1]
    assert by_d[76.0]["fed_counted"] == 1 and by_d[76.0]["in_box_end"] == 1


def test_ledger_finds_a_particle_that_left_by_no_outlet(tmp_path, production):
    from vibscreen.dem.ledger import mass_balance
    run, ta, tb = _ledger_run(tmp_path, production, drop_from_end=(5,))
    led = mass_balance(run, production, ta, tb)
    assert led["particles_lost"] == 1
    c21 = next(c for c in led["classes"] if c["diameter_mm"] == 21.0)
    out = c21["left_over_upper"] + c21["left_over_lower"] + c21["passed_lower"]
    assert c21["in_box_start"] + c21["fed_counted"] - c21["in_box_end"] - out == 1


def test_ledger_from_an_empty_box_takes_the_log_count(tmp_path, production):
    """A window that opens on empty decks (a run's first dump): the particles fed are the
    log's running count from there, IDs from 1; without a count it is an error that says so."""
    from vibscreen.dem.ledger import mass_balance
    run = tmp_path / "run"
    _write_segment(run / "seg00", 0, {0: [], 5040: [(2, 0.045), (3, 0.021)]},
                   {"under": [(1, "0.3", 0.021)]}, [(100, 2, 2), (2620, 1, 3)])
    led = mass_balance(run, production, 0.0, 5040 * production.dt_s)
    assert (led["particles_fed"], led["particles_inserted_by_log"], led["particles_lost"]) == (3, 3, 0)
    bare = tmp_path / "bare"
    _write_segment(bare / "seg00", 0, {0: [], 5040: [(1, 0.021)]}, {}, [])
    with pytest.raises(ValueError, match="holds no particle and the LIGGGHTS log has no running count"):
        mass_balance(bare, production, 0.0, 5040 * production.dt_s)


def test_postprocess_refuses_without_a_traceback(tmp_path):
    """A table folder that exists, a run that has not finished: postprocess says what is
    wrong and what to do, exits 2, and writes nothing."""
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    for run_dir, out, words in ((tmp_path, root / "dem_tables" / "smoke",
                                 "exists; a table is never overwritten"),
                                (tmp_path / "no_run", tmp_path / "new_table",
                                 "the run has not finished (run it to its end, or postprocess "
                                 "--allow-unfinished")):
        run = subprocess.run([sys.executable, "-m", "vibscreen.dem.postprocess", str(run_dir),
                              str(out)], capture_output=True, text=True, timeout=120)
        assert run.returncode == 2 and words in run.stderr, run.stderr
        assert "Traceback" not in run.stderr
    assert not (tmp_path / "new_table").exists()


def test_a_class_filling_under_a_steady_total_is_caught(tmp_path):
    """class_accumulation: per class, the fitted rate of change of its ore on the decks over
    the window's dumps against 5 % of its feed, within two standard errors. A 10 mm class
    gaining 200 spheres a dump (1.1 kg/s, 29 % of its feed) is not steady; the 45 mm class, constant, is."""
    from vibscreen.dem.postprocess import class_accumulation
    cfg = load_config(CONFIGS / "production_full.toml")
    run = tmp_path / "run"
    seg = run / "seg00"
    seg.mkdir(parents=True)
    every = 5040
    m10, m45 = cfg.particle_mass_kg(0.010), cfg.particle_mass_kg(0.045)
    y = cfg.lower.y_feed_m - 4.0 * math.tan(cfg.slope_rad) + 0.02   # on the lower deck at x 4 m
    for j in range(12):
        rows = [(4.0, y, 0.0225, m45)] * 40 + [(4.0, y, 0.005, m10)] * (100 + 200 * j)
        _write_dump(seg / f"dump.{3_000_000 + j * every:010d}.txt", 3_000_000 + j * every, rows)
    t0, t1 = 3_000_000 * cfg.dt_s, (3_000_000 + 11 * every) * cfg.dt_s
    by_d = {c["diameter_mm"]: c for c in class_accumulation(run, cfg, t0, t1, 0.05)}
    assert by_d[10.0]["accumulation_kg_s"] == pytest.approx(200 * m10 / (every * cfg.dt_s), rel=1e-9)
    assert by_d[10.0]["standard_error_kg_s"] == pytest.approx(0.0, abs=1e-12)
    limit = 0.05 * cfg.mass_flow_full_kg_s * 0.1799
    assert by_d[10.0]["max_accumulation_kg_s"] == pytest.approx(limit, rel=1e-3)
    assert not by_d[10.0]["steady"] and by_d[10.0]["share_of_limit"] > 1.0
    assert by_d[45.0]["steady"] and by_d[45.0]["accumulation_kg_s"] == pytest.approx(0.0, abs=1e-12)
    assert by_d[45.0]["mean_kg"] == pytest.approx(40 * m45, rel=1e-12)
    with pytest.raises(ValueError, match="at least 3"):
        class_accumulation(run, cfg, t0, t0 + 0.3, 0.05)


def test_segment_records_give_a_runs_rate_also_for_interrupted_segments(tmp_path):
    """A finished segment's wall time is its own; an interrupted one (killed at a session's
    end) runs from its start to the last write of its forces file."""
    import calendar
    import json
    import os

    from vibscreen.dem.run_folder import segment_records

    run = tmp_path / "run"
    started = "2026-12-24T10:00:00Z"
    for k, extra in ((0, dict(wall_time_s=1800.0)), (1, {})):
        seg = run / f"seg{k:02d}"
        seg.mkdir(parents=True)
        (seg / "segment.json").write_text(json.dumps(dict(
            segment=k, start_step=1000 * k, started_utc=started,
            command=["mpirun", "-np", "2", "liggghts"], **extra)))
        (seg / "forces.txt").write_text("# step fx\n" + f"{1000 * k + 500} 0.0\n{1000 * k + 900} 0.0\n")
    t0 = calendar.timegm((2026, 12, 24, 10, 0, 0, 0, 0, 0))
    os.utime(run / "seg01" / "forces.txt", (t0 + 3600.0, t0 + 3600.0))
    # the runner's progress record; a line cut short by the interruption is left out
    (run / "seg01" / "progress.csv").write_text(
        f"# utc_epoch_s,step,particles\n{t0 + 60},1500,300\n{t0 + 120},1900,310\n{t0 + 130},19")
    recs = segment_records(run)
    assert [(r["start_step"], r["end_step"], r["np_procs"]) for r in recs] == [(0, 900, 2), (1000, 1900, 2)]
    assert recs[0]["wall_time_s"] == 1800.0 and not recs[0]["wall_time_estimated"]
    assert recs[1]["wall_time_s"] == pytest.approx(3600.0, abs=1e-3) and recs[1]["wall_time_estimated"]
    assert recs[0]["progress"] == [] and recs[1]["progress"] == [[t0 + 60, 1500, 300], [t0 + 120, 1900, 310]]


def test_a_progress_line_cut_short_is_left_out_and_a_bad_one_is_named(tmp_path):
    """The line an interruption cut short has no newline, and may have all three fields
    with its last number cut ("113121" written as "11"): it is left out. A whole line that
    is not three whole numbers is an error naming the file."""
    from vibscreen.dem.run_folder import RunError, read_progress
    (tmp_path / "progress.csv").write_text("# header\n100,2560,113121\n300,5120,11")
    assert read_progress(tmp_path) == [[100, 2560, 113121]]
    (tmp_path / "progress.csv").write_text("# header\n100,2560,113121\n300,5120\n")
    with pytest.raises(RunError, match="progress.csv: '300,5120' is not a progress line"):
        read_progress(tmp_path)
    assert read_progress(tmp_path / "none") == []


def test_a_run_continued_in_a_new_folder_keeps_the_earlier_folders_segments(tmp_path):
    """A run of one configuration resumed from its own checkpoint in a new folder (a new
    machine): its checkpoints keep the segments of every folder before it, oldest first;
    a run from another configuration's checkpoint starts a history of its own; a folder
    that goes on after its own checkpoint replaced the one it started from takes the
    history from that checkpoint, and a continued checkpoint that is nowhere is named
    instead of dropping the history."""
    import json

    from vibscreen.dem.checkpoint import CheckpointError, earlier_folders

    def checkpoint(name, step, spans, before):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "checkpoint.json").write_text(json.dumps(dict(
            config="full", step=step, time_s=step * 1e-3,
            run=dict(wall_time_s=sum(r["wall_time_s"] for r in spans), segment_spans=spans,
                     earlier_folders=before))))
        return dict(checkpoint=str(folder), config="full", step=step)

    span = lambda k, a, b: dict(segment=k, start_step=a, end_step=b, wall_time_s=10.0 * (b - a))
    first = checkpoint("full_t1", 1000, [span(0, 0, 500), span(1, 480, 1000)], [])
    assert earlier_folders(first, "other") == []          # another run's history
    assert earlier_folders(None, "full") == []
    kept = earlier_folders(first, "full")
    second = checkpoint("full_t2", 2000, [span(0, 1000, 2000)], kept)
    chain = earlier_folders(second, "full")
    assert [(f["checkpoint"], f["step"], f["wall_time_s"]) for f in chain] == \
        [("full_t1", 1000, 10200.0), ("full_t2", 2000, 10000.0)]
    assert chain[0]["segment_spans"][1]["start_step"] == 480
    # the folder that started from full_t2 went on (the same machine, a later session)
    # after its own full_t3 replaced full_t2: full_t3 keeps the history
    checkpoint("full_t3", 3000, [span(0, 2000, 3000)], chain)
    meta = json.loads((tmp_path / "full_t3" / "checkpoint.json").read_text())
    (tmp_path / "full_t3" / "checkpoint.json").write_text(json.dumps({**meta, "origin": second}))
    (tmp_path / "full_t2" / "checkpoint.json").unlink()
    (tmp_path / "full_t2").rmdir()
    assert earlier_folders(second, "full") == chain
    with pytest.raises(CheckpointError, match="full_t9.*not there"):
        earlier_folders(dict(checkpoint=str(tmp_path / "full_t9"), config="full"), "full")


@pytest.mark.parametrize("command, ranks", [
    (["/usr/bin/mpirun", "--allow-run-as-root", "-np", "2", "/usr/bin/stdbuf", "-oL",
      "/usr/bin/liggghts", "-in", "in.run.00", "-log", "seg00/log.liggghts"], 2),
    (["/usr/bin/stdbuf", "-oL", "/usr/bin/liggghts", "-in", "in.run.00"], 1),
    (["/usr/bin/liggghts", "-in", "in.run.00"], 1),
    (["mpirun", "--hostfile", "hosts", "-n", "32", "liggghts", "-in", "in.run.00"], 32),
    (["srun", "/usr/bin/liggghts", "-in", "in.run.00"], None),
])
def test_a_segment_without_its_ranks_gets_them_from_its_command(command, ranks):
    """Segments written before segment.json kept np_procs: the launcher before the
    executable says, as the runner builds the command; an unknown launcher says nothing."""
    from vibscreen.dem.run_folder import _np_of
    assert _np_of(command) == ranks


def test_a_checkpoints_configuration_may_change_only_in_its_run_control(tmp_path):
    """The bed of a checkpoint whose run was extended past it (production_19mm_13hz_t190:
    its configuration now ends at 205 s and writes forces every 12 steps) is still read with
    that configuration; a change of what the bed is made of is refused, named."""
    from vibscreen.dem.checkpoint import CheckpointError
    from vibscreen.dem.snapshot import checkpoint_config
    folder = tmp_path / "checkpoints" / "ck"
    folder.mkdir(parents=True)
    (tmp_path / "configs").mkdir()
    recorded = f'base = "{CONFIGS / "production_19mm.toml"}"\n[run]\nname = "x"\n' \
               'simulated_time_s = 190.0\n'
    meta = dict(folder=str(folder), config_file="x.toml", config_text=recorded)
    path = tmp_path / "configs" / "x.toml"
    path.write_text(recorded.replace("190.0", "205.0") + "force_output_every_steps = 12\n"
                    "# the run's second part\n")
    assert checkpoint_config(meta).simulated_time_s == 205.0
    path.write_text(recorded + "seed = 7\n[materials]\nfriction_pp = 0.3\n")
    with pytest.raises(CheckpointError, match=r"materials\.friction_pp, run\.seed changed"):
        checkpoint_config(meta)
