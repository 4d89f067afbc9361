"""A screen described once (vibscreen.screen_file): the reference screen's file gives the
FMU's default parameters and the production DEM configuration; a made-up screen's file
gives parameters whose derived values do what they say (the stroke the datasheet asks
for, the damping ratio, the inertia estimate) and a DEM configuration the pipeline takes."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen import screen_file  # noqa: E402
from vibscreen.dem.config import load_config  # noqa: E402
from vibscreen.interface import parameter_defaults  # noqa: E402

REFERENCE = ROOT / "examples" / "screens" / "reference.toml"
EXAMPLE = ROOT / "examples" / "screens" / "example_2400x6100.toml"


def _run(screen: Path, out: Path):
    run = subprocess.run([sys.executable, "-m", "vibscreen.screen_file", str(screen), str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    return json.loads((out / "fmu_parameters.json").read_text()), run.stdout


def test_the_reference_screen_file_gives_the_fmus_defaults(tmp_path):
    data, _ = _run(REFERENCE, tmp_path)
    defaults = parameter_defaults()
    for name, value in data["parameters"].items():
        assert value == pytest.approx(defaults[name], rel=1e-14, abs=0.0), name
    assert set(data["parameters"]) <= set(defaults)


def test_the_reference_screen_file_gives_the_production_dem_configuration(tmp_path):
    _run(REFERENCE, tmp_path)
    made = load_config(tmp_path / "dem_config.toml")
    shipped = load_config(ROOT / "dem_tables" / "configs" / "production.toml")
    for f in fields(made):
        if f.name in ("source_path", "raw", "screen"):
            continue
        a, b = getattr(made, f.name), getattr(shipped, f.name)
        if isinstance(a, float):
            assert a == pytest.approx(b, rel=1e-12), f.name
        else:
            assert a == b, f.name
    # the screen it is for: the reference, which the shipped configuration leaves implicit
    from vibscreen.dem.postprocess import screen_record
    reference = screen_record(shipped)
    assert shipped.screen is None and made.screen["name"] == "production"
    for key, value in made.screen.items():
        if key != "name":
            assert value == pytest.approx(reference[key], rel=1e-14), key


def test_a_datasheets_screen_gets_the_stroke_damping_and_inertia_it_asks_for(tmp_path):
    """The made-up screen: its force from the 9 mm stroke at the cm, its dampers from a
    damping ratio of 0.05, its inertia from its size; the FMU's library on those
    parameters gives the stroke within Newmark's error at 0.5 ms."""
    from vibscreen.interface import build_stepper
    data, out = _run(EXAMPLE, tmp_path)
    p = data["parameters"]
    assert p["f"] == 16.0 and p["K_ay"] == 4 * 450000.0 and p["K_bx"] == 4 * 150000.0
    assert p["I_em"] == pytest.approx(11500.0 * (6.1 ** 2 + 1.8 ** 2) / 12.0, rel=1e-14)
    # C = 2 zeta sqrt(K m), the body's share at A: half of it (the cm midway)
    assert p["C_ay"] == pytest.approx(2 * 0.05 * math.sqrt(1.8e6 * 5750.0), rel=1e-14)
    for words in ("estimated, a uniform box", "from damping_ratio 0.05",
                  "steady stroke at cm is 9 mm at 16 Hz", "dem_scale 7.86885"):
        assert words in out, out
    values = {**parameter_defaults(), **p, "ore_mode": 0}
    stepper, _ = build_stepper(values, 0.0)
    rows = [stepper.step(k * 1e-3, 1e-3, [0.0, 0.0, 0.0, 0.0], 0.0) for k in range(200)]
    xy = np.array([r[0:2] for r in rows[-63:]])
    from vibscreen.orbit import stroke
    # Newmark at 0.5 ms: (omega h)^2 / 12 of the response, 2e-4 at 16 Hz; sampled per 1 ms
    assert stroke(xy)[0] == pytest.approx(9e-3, rel=2e-3)
    cfg = load_config(tmp_path / "dem_config.toml")
    assert cfg.n_modules == 20 and cfg.width_m == 0.305
    assert cfg.mass_flow_full_kg_s * 3.6 == pytest.approx(500.0 * 0.305 / 2.4, rel=1e-12)
    assert cfg.dem_scale == pytest.approx(2.4 / 0.305, rel=1e-14)
    assert cfg.lower.y_feed_m < cfg.upper.y_feed_m < cfg.chute_y_m


@pytest.mark.parametrize("change,words", [
    (lambda t: t.replace("[supports.B]", "[supports.C]"), "section [supports.B] is missing"),
    (lambda t: t.replace('stroke_mm = 9.0', 'stroke_mm = 9.0\nforce_n = 1e5'),
     "gives ['force_n', 'stroke_mm'] of force_n, unbalance_kg_m and stroke_mm"),
    (lambda t: t.replace("mass_kg = 11500.0", 'mass_kg = "heavy"'),
     "[body] mass_kg = 'heavy' is invalid: expected a finite number"),
    (lambda t: t.replace("module_length_m = 0.305", "module_length_m = 0.3"),
     "is not a whole number of modules of 0.3 m"),
    (lambda t: t.replace("[decks.lower]\n", "[decks.lower]\nslope_deg = 12.0\n"),
     "[decks.lower] slope_deg = 12.0: a deck cannot have its own slope_deg; both decks take "
     "[geometry] slope_deg"),
    (lambda t: t.replace("damping_ratio = 0.05", "damping_ration = 0.05"),
     "[supports.A] damping_ration is not a key of this section: expected one of springs,"),
])
def test_a_screen_file_that_describes_no_screen_is_refused_naming_the_key(tmp_path, change,
                                                                         words):
    bad = tmp_path / "bad.toml"
    bad.write_text(change(EXAMPLE.read_text()))
    run = subprocess.run([sys.executable, "-m", "vibscreen.screen_file", str(bad),
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and words in run.stderr, run.stderr
    assert not (tmp_path / "out" / "fmu_parameters.json").exists()
