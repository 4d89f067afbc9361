"""Configuration checks and the rendered LIGGGHTS input (no LIGGGHTS needed)."""
import math
import re
from pathlib import Path

import pytest

from vibscreen.dem.config import ConfigError, load_config
from vibscreen.dem.input_deck import deck_frame_commands, moving_mesh_commands, render_input

CONFIGS = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"


def _edited(tmp_path, old, new, name="c.toml", base="production.toml"):
    text = (CONFIGS / base).read_text()
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def test_production_config_values():
    cfg = load_config(CONFIGS / "production.toml")
    assert cfg.dt_s == pytest.approx(1 / 15.75 / 640, rel=1e-15)
    assert cfg.total_steps % cfg.force_output_every_steps == 0
    assert cfg.steps_per_period // cfg.force_output_every_steps == 64
    # Table 1's feed is the slice's; the kept classes 76/45/21 mm are 52.01 % of it
    assert cfg.mass_flow_full_kg_s == pytest.approx(78.231 / 3.6, rel=1e-12)
    assert cfg.kept_mass_fraction == pytest.approx(0.5201, abs=1e-9)
    assert [c.diameter_m for c in cfg.size_classes] == [0.076, 0.045, 0.021]
    assert cfg.upper.discharge_x_m == pytest.approx(8.235 * math.cos(math.radians(5)))


@pytest.mark.parametrize("old,new,message", [
    ("slope_deg = 5.0", "slope_deg = -5.0", r"\[geometry\] slope_deg = -5.0; expected a positive"),
    ("steps_per_period = 640", "steps_per_period = 640.5",
     r"\[run\] steps_per_period = 640.5; expected an integer"),
    ("poisson = 0.3", "poisson = 0.7", r"poisson = 0.7; expected 0 < nu < 0.5"),
    ('frame = "deck"', 'frame = "lab"', r"frame = 'lab'; expected 'deck' or 'moving_mesh'"),
    ("feed_x_m = [0.05, 0.60]", "feed_x_m = [0.05, 9.0]", r"feed_x_m = \[0.05, 9.0\]"),
    ("mass_percent = [11.16, 34.99, 5.86, 25.63, 4.37, 17.99]",
     "mass_percent = [11.16, 34.99, 5.86, 25.63, 4.37, 7.99]", r"mass_percent sums to 90"),
    ("min_diameter_mm = 21.0", "min_diameter_mm = 80.0", r"drops every size class"),
    ("y_feed_m = 0.960", "y_feed_m = 1.960", r"expected lower < upper < chute"),
])
def test_bad_values_are_named(tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_config(_edited(tmp_path, old, new))


def test_missing_key_and_file_are_named(tmp_path):
    with pytest.raises(ConfigError, match=r"\[materials\] is missing 'youngs_wall_pa'"):
        load_config(_edited(tmp_path, "youngs_wall_pa = 5.0e5", ""))
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")


def _floats_after(text, key):
    return [float(v) for v in re.findall(key + r" ([-+0-9.eE]+)", text)]


def test_rendered_motion_is_half_the_peak_to_peak_of_table2():
    cfg = load_config(CONFIGS / "production.toml")
    mm = moving_mesh_commands(cfg)
    amps = _floats_after(mm, "amplitude")
    phases = _floats_after(mm, "phase")
    # per mesh: x, y (viblin, m) and theta (vibrot, rad), LIGGGHTS' C cos(omega t + phase)
    assert amps[:3] == pytest.approx([7.5732e-3 / 2, 6.5003e-3 / 2, 1.488e-4 / 2], rel=1e-8)
    assert phases[:3] == pytest.approx([math.radians(92.0178), math.radians(90.0),
                                        math.radians(89.1034)], rel=1e-10)
    # the deck frame applies the second derivative of the same motion
    df = deck_frame_commands(cfg)
    om2 = (2 * math.pi * 15.75) ** 2
    acx = float(re.search(r"variable acx equal ([-0-9.e+]+)\*cos", df).group(1))
    acy = float(re.search(r"variable acy equal ([-0-9.e+]+)\*cos", df).group(1))
    assert acx == pytest.approx(-om2 * 7.5732e-3 / 2, rel=1e-9)
    assert acy == pytest.approx(-om2 * 6.5003e-3 / 2, rel=1e-9)
    assert "fix frame all addforce v_bfx v_bfy 0.0" in df


def test_rendered_input_resume_repeats_what_liggghts_forgets():
    cfg = load_config(CONFIGS / "production.toml")
    fresh = render_input(cfg, "seg00", None, 100.0)
    resume = render_input(cfg, "seg01", "restart/a.restart", 100.0)
    assert "create_box" in fresh and "read_restart" not in fresh
    # after read_restart LIGGGHTS needs newton off again, and atom_modify map array before it
    head = resume.split("read_restart")[0]
    assert "atom_modify     map array" in head
    assert resume.split("read_restart")[1].splitlines()[1].split() == ["newton", "off"]
    assert "soft_particles  yes" in fresh   # E_wall = 5e5 Pa is refused without it
    assert f"run             {cfg.total_steps} upto" in resume


def test_resumed_feed_limit_covers_the_whole_run(tmp_path):
    """LIGGGHTS counts the inserted mass across restarts: a resumed segment's limit must be
    the whole run's feed, or the stream stops early (it did once, at 43.9 of 72 s)."""
    from vibscreen.dem.input_deck import render_run
    cfg = load_config(CONFIGS / "production.toml")
    for segment, restart, start in ((0, None, 0.0), (1, "restart/a.restart", 29.0)):
        path, _ = render_run(cfg, tmp_path / "run", segment, restart, start)
        text = path.read_text()
        mass = float(re.search(r"insert/stream .* mass ([-+0-9.eE]+) massrate", text).group(1))
        assert mass >= cfg.mass_flow_kg_s * cfg.simulated_time_s


TABLE2_FOURIER = """form = "fourier"
[[motion.harmonic]]
order = 1
x_amplitude_mm = 3.7866
x_phase_deg = 92.0178
y_amplitude_mm = 3.25015
y_phase_deg = 90.0
theta_amplitude_rad = 0.744e-4
theta_phase_deg = 89.1034
"""


def _rendered(cfg):
    text = render_input(cfg, "seg00", None, cfg.mass_flow_kg_s * (cfg.simulated_time_s + 1.0))
    return text.split("\n", 1)[1]   # without the line naming the configuration's path


def test_production_input_renders_as_it_was_run():
    """The shipped table's input, byte for byte (its first line names the config's path),
    but for the one output option added since it ran: LIGGGHTS flushing its log at every
    thermo line (25 December 2026), which changes no particle's path."""
    cfg = load_config(CONFIGS / "production.toml")
    shipped = (CONFIGS.parent / "production" / "inputs" / "in.liggghts").read_text()
    rendered = _rendered(cfg)
    flushed = "thermo_modify   lost ignore norm no flush yes\n"
    assert rendered.count(flushed) == 1
    assert rendered.replace(flushed, "thermo_modify   lost ignore norm no\n") == \
        shipped.split("\n", 1)[1]


def test_fourier_motion_with_table2_values_renders_the_table2_input(tmp_path):
    table2 = load_config(CONFIGS / "production.toml")
    text = (CONFIGS / "production.toml").read_text()
    head, motion = text.split("[motion]")
    end = motion.index("\n[")                        # the section after [motion]
    kept = [ln for ln in motion[:end].splitlines()
            if not re.match(r"(x|y|theta)_peak_to_peak|phase_(x|y|theta)_deg", ln)]
    path = tmp_path / "fourier.toml"
    path.write_text(head + "[motion]" + "\n".join(kept) + "\n" + TABLE2_FOURIER + motion[end:])
    fourier = load_config(path)
    assert len(fourier.motion_harmonics) == 1
    assert _rendered(fourier) == _rendered(table2)


def _formula(text, name):
    return re.search(rf"variable {name} equal (.+)", text).group(1)


def _evaluate(formula, t):
    return eval(formula.replace("v_tsim", repr(t)), {"cos": math.cos})   # noqa: S307


def test_fourier_series_renders_each_harmonic(tmp_path):
    harmonics = TABLE2_FOURIER + """[[motion.harmonic]]
order = 2
x_amplitude_mm = 0.4
x_phase_deg = -30.0
y_amplitude_mm = 0.9
y_phase_deg = 200.0
theta_amplitude_rad = 2e-5
theta_phase_deg = 10.0
[[motion.harmonic]]
order = 4
x_amplitude_mm = 0.01
x_phase_deg = 0.0
y_amplitude_mm = 0.02
y_phase_deg = 45.0
theta_amplitude_rad = 0.0
theta_phase_deg = 0.0
"""
    text = (CONFIGS / "production.toml").read_text()
    end = text.index("\n[", text.index("[motion]"))
    text = text[:end] + "\n" + harmonics + text[end:]
    text = re.sub(r"\n(x|y|theta)_peak_to_peak\S* = \S+|\nphase_(x|y|theta)_deg = \S+", "", text)
    path = tmp_path / "f.toml"
    path.write_text(text)
    cfg = load_config(path)
    df = deck_frame_commands(cfg)
    om = 2 * math.pi * cfg.frequency_hz
    for t in (0.0, 0.0123, 0.04):
        want_ax = sum(-(h.order * om) ** 2 * h.x_amplitude_m * math.cos(h.order * om * t + h.x_phase_rad)
                      for h in cfg.motion_harmonics)
        want_alpha = sum(-(h.order * om) ** 2 * h.theta_amplitude_rad
                         * math.cos(h.order * om * t + h.theta_phase_rad) for h in cfg.motion_harmonics)
        assert _evaluate(_formula(df, "acx"), t) == pytest.approx(want_ax, rel=1e-9, abs=1e-9)
        assert _evaluate(_formula(df, "alph"), t) == pytest.approx(want_alpha, rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="1X motion only"):
        moving_mesh_commands(cfg)
    with pytest.raises(ConfigError, match="orders \\[1, 4, 2\\]"):
        load_config(_reorder(tmp_path, text))


def _reorder(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text.replace("order = 2", "order = 9").replace("order = 4", "order = 2")
                    .replace("order = 9", "order = 4"))
    return path


def test_probe_options_render_what_they_say(tmp_path):
    """Rolling friction 0, the upper deck alone, periodic sides and limitForce."""
    path = _edited(tmp_path, "rolling_friction = 0.01", "rolling_friction = 0.0", base="smoke.toml")
    path.write_text(path.read_text().replace("[scale]", "[contact]\nlimit_force = true\n[scale]"))
    cfg = load_config(path)
    text = render_input(cfg, "seg00", None, 1.0)
    assert cfg.rolling_friction == 0.0
    assert "pair_style gran model hertz tangential history rolling_friction cdt limitForce on" in text
    assert re.search(r"fix screen all wall/gran .* meshes upper lower walls limitForce on\n", text)
    path = _edited(tmp_path, "n_modules = 2 ", 'decks = ["upper"]\n'
                   'side_boundaries = "periodic"\nn_modules = 2 ', "single.toml", base="smoke.toml")
    single = load_config(path)
    text = render_input(single, "seg00", None, 1.0)
    assert "boundary        f f p" in text
    assert "meshes/lower.stl" not in text and "n_meshes 2 meshes upper walls" in text
    assert "v_nolower v_nolower v_nolower" in text
    from vibscreen.dem.input_deck import write_meshes
    counts = write_meshes(single, tmp_path / "meshes")
    assert "lower" not in counts
    both = write_meshes(load_config(CONFIGS / "smoke.toml"), tmp_path / "m2")
    assert counts["walls"] < both["walls"]   # the back wall only
    for old, new, message in (
            ("rolling_friction = 0.01", "rolling_friction = -0.01", "rolling_friction = -0.01"),
            ("n_modules = 2 ", 'decks = ["lower"]\nn_modules = 2 ', r"decks = \['lower'\]"),
            ("n_modules = 2 ", 'side_boundaries = "open"\nn_modules = 2 ', "side_boundaries = 'open'")):
        with pytest.raises(ConfigError, match=message):
            load_config(_edited(tmp_path, old, new, "bad.toml", base="smoke.toml"))


def test_launcher_is_taken_as_given():
    from vibscreen.dem.run_folder import RunError
    from vibscreen.dem.runner import launch_command
    assert launch_command(1) == []
    assert launch_command(2)[-2:] == ["-np", "2"]
    assert launch_command(1, ["sh", "-c"]) == ["sh", "-c"]
    with pytest.raises(RunError, match="either np_procs or a launcher"):
        launch_command(2, ["sh"])
    with pytest.raises(RunError, match="'no-such-launcher' is not on PATH"):
        launch_command(1, ["no-such-launcher", "-n", "64"])


def test_a_configuration_can_be_another_with_some_values_changed(tmp_path):
    """A feed-family member is the production set-up with its feed, name, end and start
    changed; everything else comes from the base file."""
    import shutil
    base = tmp_path / "production.toml"
    shutil.copy(CONFIGS / "production.toml", base)
    ck = tmp_path / "ck"
    ck.mkdir()
    (ck / "checkpoint.json").write_text("{}")
    (tmp_path / "half.toml").write_text(
        'base = "production.toml"\n[run]\nname = "half"\nsimulated_time_s = 160.0\n'
        '[feed]\nmass_flow_t_per_h = 39.1155\n[start]\ncheckpoint = "ck"\n')
    half, prod = load_config(tmp_path / "half.toml"), load_config(base)
    assert half.name == "half" and half.simulated_time_s == 160.0
    assert half.mass_flow_kg_s == pytest.approx(0.5 * prod.mass_flow_kg_s, rel=1e-12)
    assert half.start_checkpoint == str(ck.resolve())
    assert half.steps_per_period == prod.steps_per_period and half.upper == prod.upper
    assert half.raw["materials"] == prod.raw["materials"] and "base" not in half.raw
    (tmp_path / "loop.toml").write_text('base = "loop.toml"\n')
    with pytest.raises(ConfigError, match="form a loop"):
        load_config(tmp_path / "loop.toml")


def test_neighbour_bin_size_is_rendered_only_when_given(tmp_path):
    """The bin size is optional (LIGGGHTS' default, half the neighbour cutoff, otherwise):
    the shipped inputs stay as they were run, a given size goes to neigh_modify."""
    default = render_input(load_config(CONFIGS / "smoke.toml"), "seg00", None, 1.0)
    assert "neigh_modify    delay 0\n" in default and "binsize" not in default
    path = _edited(tmp_path, "neighbor_skin_m = 0.006",
                   "neighbor_skin_m = 0.006\nneighbor_bin_size_m = 0.02", base="smoke.toml")
    cfg = load_config(path)
    assert cfg.neighbor_bin_size_m == 0.02
    assert "neigh_modify    delay 0 binsize 0.02\n" in render_input(cfg, "seg00", None, 1.0)
    bad = _edited(tmp_path, "neighbor_skin_m = 0.006",
                  "neighbor_skin_m = 0.006\nneighbor_bin_size_m = 0.0", "bad.toml", base="smoke.toml")
    with pytest.raises(ConfigError, match=r"\[run\] neighbor_bin_size_m = 0.0; expected a positive"):
        load_config(bad)
    mm = _edited(tmp_path, "neighbor_skin_m = 0.006",
                 "neighbor_skin_m = 0.006\nneighbor_bin_size_m = 20.0", "mm.toml", base="smoke.toml")
    with pytest.raises(ConfigError, match=r"neighbor_bin_size_m = 20.0; expected a bin size in metres"):
        load_config(mm)


LOOP_BLOCK = """\
Loop time of 3987.8 on 2 procs for 211680 steps with 21998 atoms, finish time Tue Dec 15 06:18:46 2026


Pair  time (%) = 281.236 (7.05241)
Neigh time (%) = 339.077 (8.50286)
Comm  time (%) = 256.526 (6.43279)
Outpt time (%) = 2.16103 (0.054191)
Other time (%) = 3108.8 (77.9578)

Nlocal:    10999 ave 11239 max 10759 min
Total # of neighbors = 80795
Neighbor list builds = 27415
Dangerous builds = 0
"""


def test_loop_timing_reads_the_last_timing_block():
    """The 129-150 s segment's block of the 19 mm run (dem_tables/README, Cost)."""
    from vibscreen.dem.run_folder import RunError
    from vibscreen.dem.runner import loop_timing
    t = loop_timing("Loop time of 1.0 on 1 procs for 10 steps with 5 atoms\n" + LOOP_BLOCK)
    assert (t["wall_s"], t["procs"], t["steps"], t["builds"], t["dangerous"]) == (
        3987.8, 2, 211680, 27415, 0)
    assert t["parts_s"] == dict(pair=281.236, neigh=339.077, comm=256.526, outpt=2.16103,
                                other=3108.8)
    assert sum(t["parts_s"].values()) == pytest.approx(t["wall_s"], rel=1e-5)
    with pytest.raises(RunError, match="no 'Loop time' line"):
        loop_timing("Setting up run ...\n")
    with pytest.raises(RunError, match="timing block is incomplete"):
        loop_timing(LOOP_BLOCK.split("Other")[0])


def test_an_unknown_key_is_refused_not_ignored(tmp_path):
    """A misspelt option would otherwise leave the default in force without a word."""
    path = _edited(tmp_path, "neighbor_skin_m = 0.006",
                   "neighbor_skin_m = 0.006\nneighbour_bin_size_m = 0.02", base="smoke.toml")
    with pytest.raises(ConfigError, match=r"unknown keys \[run\] neighbour_bin_size_m"):
        load_config(path)
    path = _edited(tmp_path, "[scale]", "[scale]\nspeed = 2", "top.toml", base="smoke.toml")
    with pytest.raises(ConfigError, match=r"unknown keys \[scale\] speed"):
        load_config(path)


# SHA-256 of upper.stl + lower.stl as the shipped tables were run (the code before the
# deck_top key): the default triangulation must render them byte for byte
_DECK_STL_SHA256 = {
    "production.toml": "0cda3232ba643a17869375a10a2427cef99020df4bba28be9ff5cfa66c7db7cf",
    "smoke.toml": "025b1222c1d3c96e62b8b5a2479d996cf34e408fe398672dbadefd2afc290a0a",
}


def _deck_triangles_and_hash(cfg, tmp_path):
    import hashlib
    from vibscreen.dem.input_deck import write_meshes
    counts = write_meshes(cfg, tmp_path)
    h = hashlib.sha256()
    for name in ("upper", "lower"):
        h.update((tmp_path / f"{name}.stl").read_bytes())
    return counts, h.hexdigest()


def _t_junctions(tris):
    """Vertices lying strictly inside another triangle's edge (edges not shared whole)."""
    import numpy as np
    pts = np.unique(np.round(np.array([p for t in tris for p in t]), 9), axis=0)
    found = 0
    for t in tris:
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            a, b = np.round(np.array(a), 9), np.round(np.array(b), 9)
            d = b - a
            s = (pts - a) @ d / (d @ d)
            off = np.linalg.norm(pts - a - np.outer(s, d), axis=1)
            found += int(np.sum((s > 1e-6) & (s < 1 - 1e-6) & (off < 1e-8)))
    return found


def test_deck_top_triangulations_keep_the_slots_and_the_default_renders_as_run(tmp_path):
    """geometry.deck_top (issue 27, the mesh-contact probe): the default is the grid the
    tables were run with, byte for byte; 'joined_modules' drops the lines at the module
    joints and stays conforming; 'merged_bars' makes each bar row one strip, with
    T-junctions. All three have the same top surface area and the same slot walls."""
    from vibscreen.dem import geometry as g
    for name, digest in _DECK_STL_SHA256.items():
        cfg = load_config(CONFIGS / name)
        assert cfg.deck_top == "grid"
        assert _deck_triangles_and_hash(cfg, tmp_path / name)[1] == digest
    prod = load_config(CONFIGS / "production.toml")
    counts = {top: (len(g.deck_triangles(prod.upper, top)), len(g.deck_triangles(prod.lower, top)))
              for top in g.DECK_TOPS}
    assert counts == {"grid": (10206, 26568), "joined_modules": (9530, 25164),
                      "merged_bars": (6966, 18144)}

    def top_area_and_walls(tris):
        area, walls = 0.0, []
        for t in tris:
            n = g._normal(t)
            (ax, ay, az), (bx, by, bz), (cx, cy, cz) = t
            u, v = (bx - ax, by - ay, bz - az), (cx - ax, cy - ay, cz - az)
            a = 0.5 * math.sqrt((u[1] * v[2] - u[2] * v[1]) ** 2 + (u[2] * v[0] - u[0] * v[2]) ** 2
                                + (u[0] * v[1] - u[1] * v[0]) ** 2)
            if n[1] > 0.9:
                area += a
            else:
                walls.append(tuple(sorted(tuple(round(c, 9) for c in p) for p in t)))
        return area, sorted(walls)

    smoke = load_config(CONFIGS / "smoke.toml")
    ref_area, ref_walls = top_area_and_walls(g.deck_triangles(smoke.lower))
    for top in g.DECK_TOPS:
        tris = g.deck_triangles(smoke.lower, top)
        area, walls = top_area_and_walls(tris)
        assert area == pytest.approx(ref_area, rel=1e-12) and walls == ref_walls
        assert (_t_junctions(tris) > 0) == (top == "merged_bars")
    path = _edited(tmp_path, "n_modules = 2 ", 'deck_top = "merged_bars"\nn_modules = 2 ',
                   "merged.toml", base="smoke.toml")
    assert _deck_triangles_and_hash(load_config(path), tmp_path / "m")[0]["lower"] == \
        len(g.deck_triangles(smoke.lower, "merged_bars"))
    with pytest.raises(ConfigError, match="deck_top = 'strips'"):
        load_config(_edited(tmp_path, "n_modules = 2 ", 'deck_top = "strips"\nn_modules = 2 ',
                            "bad.toml", base="smoke.toml"))


def test_the_feed_inlet_speed_is_a_key(tmp_path):
    (tmp_path / "c.toml").write_text(
        f'base = "{(CONFIGS / "smoke.toml").as_posix()}"\n[feed]\ninlet_speed_m_s = 2.5\n')
    cfg = load_config(tmp_path / "c.toml")
    assert cfg.feed_inlet_speed_m_s == 2.5
    assert "vel constant 0.0 -2.5 0.0" in render_input(cfg, "seg00", None, 100.0)
    assert load_config(CONFIGS / "smoke.toml").feed_inlet_speed_m_s == 1.0
    (tmp_path / "c.toml").write_text(
        f'base = "{(CONFIGS / "smoke.toml").as_posix()}"\n[feed]\ninlet_speed_m_s = 0.0\n')
    with pytest.raises(ConfigError, match="inlet_speed_m_s = 0.0; expected a positive number"):
        load_config(tmp_path / "c.toml")


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_configuration_loads_and_renders(path):
    """Each configuration in dem_tables/configs (the cluster's too, which no test here runs)
    loads, names a checkpoint that the repository holds where it starts from one, and
    renders a segment's input."""
    cfg = load_config(path)
    assert cfg.name == path.stem
    if cfg.start_checkpoint is not None:
        assert (Path(cfg.start_checkpoint) / "checkpoint.json").is_file()
    text = render_input(cfg, "seg00", None, cfg.mass_flow_kg_s * cfg.simulated_time_s)
    assert "run" in text and "fix" in text
