"""The decks' profiles per size class (vibscreen.dem.deck_profile) on a synthetic run folder
whose every number is known: mass per metre, the layer at the deck, the speed along the
deck, passage through each deck, and the phase cycles a window is cut to."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from vibscreen.dem.config import load_config
from vibscreen.dem.deck_profile import DeckProfiles, front_m, main, phase_cycles, summary

CONFIGS = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"
START = 3_000_000          # the first dump's step
EVERY = 5040               # the run's dump interval: 0.25 s = 3.9375 periods at T/1280


@pytest.fixture(scope="module")
def full():
    cfg = load_config(CONFIGS / "production_full.toml")
    assert round(cfg.dump_interval_s / cfg.dt_s) == EVERY
    return cfg


def _y(cfg, deck, x, height):
    """y_dem of a centre ``height`` above a deck's top surface (along its normal) at x."""
    spec = getattr(cfg, deck)
    return spec.y_feed_m - x * math.tan(cfg.slope_rad) + height / math.cos(cfg.slope_rad)


def _vx(cfg, along):
    """x velocity of a particle moving ``along`` m/s down the deck (vy = 0)."""
    return along / math.cos(cfg.slope_rad)


def _particles(cfg, j):
    """(id, x, y, vx, diameter) of dump j."""
    rows = [(1, 1.2, _y(cfg, "upper", 1.2, 0.005), _vx(cfg, 0.3), 0.010),   # resting
            # high in the bed, its speed swinging with the phase between 0.1 and 0.5 m/s
            (2, 2.2, _y(cfg, "upper", 2.2, 0.05), _vx(cfg, 0.1 if j % 2 else 0.5), 0.019),
            (4, 5.1, _y(cfg, "lower", 5.1, 0.006), 0.0, 0.012),
            (5, 0.3, 2.5, 0.0, 0.045)]                                     # falling from the chute
    if j < 8:
        rows.append((3, 0.7, _y(cfg, "upper", 0.7, 0.005), 0.0, 0.010))
    elif j == 8:
        rows.append((3, 0.7, _y(cfg, "upper", 0.7, -0.2), 0.0, 0.010))    # through the deck
    if j == 16:
        rows = [(1, 7.7, _y(cfg, "upper", 7.7, 0.005), 0.0, 0.010)]       # past the cycle
    return rows


def _write_run(tmp_path, cfg, n_dumps=17, every=EVERY):
    run = tmp_path / "run"
    seg = run / "seg00"
    seg.mkdir(parents=True)
    (seg / "segment.json").write_text(json.dumps(dict(start_step=0)))
    for j in range(n_dumps):
        step = START + j * every
        rows = _particles(cfg, j)
        lines = ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(rows)),
                 "ITEM: BOX BOUNDS ff ff pp", "0 9", "0 3", "0 0.305",
                 "ITEM: ATOMS id type x y z vx vy vz radius mass"]
        lines += [f"{i} 1 {x!r} {y!r} 0.15 {vx!r} 0 0 {d / 2!r} {cfg.particle_mass_kg(d)!r}"
                  for i, x, y, vx, d in rows]
        (seg / f"dump.{step:010d}.txt").write_text("\n".join(lines) + "\n")
    t_under = (START + 9.5 * EVERY) * cfg.dt_s
    header = "# ID time  diameter x y z u v w  (ex ey ez, color)\n"
    (seg / "out_under.txt.0").write_text(
        header + f"3   {t_under:.4g}  0.01 0.9 0.097 0.1 0 -3 0\n"
        # before the window: not counted
        + f"9   {START * cfg.dt_s - 5:.4g}  0.01 0.9 0.097 0.1 0 -3 0\n")
    (seg / "out_upper.txt.0").write_text(
        header + f"11   {t_under:.4g}  0.045 8.244 1.2 0.1 0.5 0 0\n")
    (seg / "out_lower.txt.0").write_text(header)
    return run


def test_profiles_of_a_known_run(tmp_path, full):
    run = _write_run(tmp_path, full)
    t0, t1 = START * full.dt_s, (START + 16 * EVERY) * full.dt_s
    p = DeckProfiles.from_run(run, full, t0, t1)
    assert p.n_dumps == 16                      # the 17th dump begins the next phase cycle
    assert p.window_s == pytest.approx((t0, (START + 15 * EVERY) * full.dt_s))
    k = {d: p.classes_mm.index(d) for d in p.classes_mm}
    m10, m19, m12 = (full.particle_mass_kg(d) for d in (0.010, 0.019, 0.012))
    bin_m = 0.5
    up, lo = p.mass_kg_per_m["upper"], p.mass_kg_per_m["lower"]
    assert up[k[10.0], 2] == pytest.approx(m10 / bin_m, rel=1e-12)            # particle 1
    assert up[k[10.0], 1] == pytest.approx(8 / 16 * m10 / bin_m, rel=1e-12)   # particle 3
    assert up[k[19.0], 4] == pytest.approx(m19 / bin_m, rel=1e-12)
    assert lo[k[12.0], 10] == pytest.approx(m12 / bin_m, rel=1e-12)
    # the chute's sphere and the one below the upper deck are on neither deck
    assert up.sum() * bin_m == pytest.approx(m10 + 0.5 * m10 + m19, rel=1e-12)
    assert lo.sum() * bin_m == pytest.approx(m12, rel=1e-12)
    at = p.at_deck_kg_per_m["upper"]
    assert at[k[10.0], 2] == pytest.approx(up[k[10.0], 2], rel=1e-12)         # resting
    assert at[k[19.0], 4] == 0.0                                              # high in the bed
    assert p.speed_m_s["upper"][k[10.0], 2] == pytest.approx(0.3, rel=1e-12)
    assert p.speed_m_s["upper"][k[19.0], 4] == pytest.approx(0.3, rel=1e-12)  # phase mean
    assert math.isnan(p.speed_m_s["upper"][k[45.0], 0])
    # particle 1 at 5 mm all window, particle 3 at 5 mm half of it: the mean is 5 mm
    assert p.height_m["upper"][k[10.0]] == pytest.approx(0.005, rel=1e-9)
    assert p.height_m["upper"][k[19.0]] == pytest.approx(0.05, rel=1e-9)
    assert math.isnan(p.height_m["lower"][k[10.0]])
    span = 15 * EVERY * full.dt_s
    passed_up = p.passed_kg_s_per_m["upper"]
    assert passed_up[k[10.0], 1] == pytest.approx(m10 / span / bin_m, rel=1e-12)
    assert passed_up.sum() == pytest.approx(m10 / span / bin_m, rel=1e-12)
    passed_lo = p.passed_kg_s_per_m["lower"]
    assert passed_lo[k[10.0], 1] == pytest.approx(m10 / span / bin_m, rel=1e-12)
    assert passed_lo.sum() == pytest.approx(m10 / span / bin_m, rel=1e-12)
    assert p.holdup_kg("upper")[k[10.0]] == pytest.approx(1.5 * m10, rel=1e-12)
    assert p.passed_kg_s("lower")[k[10.0]] == pytest.approx(m10 / span, rel=1e-12)
    assert p.load_kg_per_m("upper")[2] == pytest.approx(m10 / bin_m, rel=1e-12)
    assert p.over_end_kg_s["upper"][k[45.0]] == pytest.approx(
        full.particle_mass_kg(0.045) / span, rel=1e-12)
    assert p.over_end_kg_s["upper"].sum() == p.over_end_kg_s["upper"][k[45.0]]
    assert p.over_end_kg_s["lower"].sum() == 0.0
    row = summary(p)["decks"]["upper"]["10"]
    assert row["holdup_kg"] == pytest.approx(1.5 * m10, rel=1e-12)
    assert row["speed_m_s"] == pytest.approx(0.3 * 16 / 24, rel=1e-12)   # particle 3 rests
    assert row["passed_kg_s"] == pytest.approx(m10 / span, rel=1e-12)
    assert summary(p)["decks"]["lower"]["45"]["speed_m_s"] is None


def test_a_window_shorter_than_a_phase_cycle_is_refused(tmp_path, full):
    run = _write_run(tmp_path, full, n_dumps=10)
    with pytest.raises(ValueError, match="repeat every 16 dumps.*at least 16"):
        DeckProfiles.from_run(run, full, 0.0, 1e9)


def test_phase_cycles_cut_and_refuse_uneven_dumps(full):
    steps = [START + j * EVERY for j in range(40)]
    assert phase_cycles(steps, full, "here") == steps[:32]
    # 0.5 s = 7.875 periods: the phases repeat every 8 dumps
    assert len(phase_cycles(steps[::2], full, "here")) == 16
    with pytest.raises(ValueError, match="not evenly spaced"):
        phase_cycles(steps[:5] + steps[6:20], full, "here")
    with pytest.raises(ValueError, match="bin length"):
        DeckProfiles.from_run(Path("nowhere"), full, 0.0, 1.0, bin_m=0.0)


def test_a_beds_front_is_where_its_load_falls_to_half_its_densest_bins():
    edges = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 2.2])       # centres 0.25 ... 1.75, 2.1
    # densest bin 1 (6 kg/m); half is 3, crossed between centres 1.25 (4) and 1.75 (2)
    assert front_m([2.0, 6.0, 4.0, 2.0, 0.0], edges) == pytest.approx(1.5, abs=1e-12)
    assert front_m([2.0, 6.0, 3.0, 1.0, 0.0], edges) == pytest.approx(1.25, abs=1e-12)
    assert front_m([1.0, 2.0, 2.0, 1.8, 1.5], edges) == 2.2    # it reaches the decks' end
    assert front_m([0.0] * 5, edges) is None
    assert front_m([2.0, 6.0, 4.0, 2.0, 0.0], edges, share=0.9) == pytest.approx(
        0.25 + (6.0 - 5.4) / (6.0 - 4.0) * 0.5 + 0.5, abs=1e-12)


def test_a_series_summarises_successive_windows(tmp_path, full, capsys):
    run = _write_run(tmp_path, full, n_dumps=33)
    t0, dt = START * full.dt_s, 16 * EVERY * full.dt_s
    out = tmp_path / "series.json"
    main([str(run), str(CONFIGS / "production_full.toml"), repr(t0), repr(t0 + 2 * dt),
          "--series", repr(dt), "--out", str(out)])
    s = json.loads(out.read_text())
    assert s["series_s"] == dt and len(s["windows"]) == 2
    first, second = s["windows"]
    assert first["window_s"] == pytest.approx([t0, t0 + 15 * EVERY * full.dt_s])
    assert second["window_s"][0] == pytest.approx(t0 + dt)
    direct = summary(DeckProfiles.from_run(run, full, t0, t0 + dt))
    assert first["decks"] == json.loads(json.dumps(direct["decks"]))
    assert first["decks"]["lower"]["12"]["front_m"] == pytest.approx(5.25 + 0.25)
    assert [c["diameter_mm"] for c in first["class_steadiness"]] == list(
        DeckProfiles.from_run(run, full, t0, t0 + dt).classes_mm)
    # the class masses the window's read keeps give the pipeline's verdict, which reads
    # the dumps again (only the order of the sums differs)
    from vibscreen.dem.postprocess import class_accumulation
    reread = class_accumulation(run, full, *first["window_s"], 0.05)
    assert len(first["class_steadiness"]) == len(reread) == len(full.size_classes)
    for got, want in zip(first["class_steadiness"], reread):
        assert got["dumps"] == want["dumps"] == 16 and got["steady"] == want["steady"]
        for key in ("mean_kg", "accumulation_kg_s", "standard_error_kg_s"):
            assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-15), key
    with pytest.raises(SystemExit):
        main([str(run), str(CONFIGS / "production_full.toml"), repr(t0), repr(t0 + dt),
              "--series", repr(2 * dt)])
    assert "expected a window length in (0, t1 - t0" in capsys.readouterr().err
