"""Configuration checks and the rendered LIGGGHTS input (no LIGGGHTS needed)."""
import math
import re
from pathlib import Path

import pytest

from vibscreen.dem.config import ConfigError, load_config
from vibscreen.dem.input_deck import deck_frame_commands, moving_mesh_commands, render_input

CONFIGS = Path(__file__).resolve().parents[1] / "dem_tables" / "configs"


def _edited(tmp_path, old, new, name="c.toml"):
    text = (CONFIGS / "production.toml").read_text()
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
