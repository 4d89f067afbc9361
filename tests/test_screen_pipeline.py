"""From a datasheet to an FMU and its own tables, end to end (issue 25): the example
screen's file gives the DEM configuration, LIGGGHTS runs a short piece of it (2.5 s from
empty decks: a pipeline test, not a steady state), the post-processing makes a table that
records the screen, and build_fmu.py --screen --tables makes that screen's FMU, which
runs Case 2 on its own table with its own size classes' outputs and warns that the table
is not steady. Skipped without LIGGGHTS (CI installs it)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
sys.path.insert(0, str(ROOT))

pytestmark = pytest.mark.skipif(shutil.which("liggghts") is None,
                                reason="LIGGGHTS is not on PATH (apt-get install -y "
                                       "--no-install-recommends liggghts); CI installs it")

EXAMPLE = ROOT / "examples" / "screens" / "example_2400x6100.toml"


def test_a_screen_file_becomes_tables_and_its_own_fmu(tmp_path):
    import fmpy
    import build_fmu
    from vibscreen.dem.postprocess import make_table
    from vibscreen.dem.runner import run
    from vibscreen.dem_catalogue import load_table
    out = tmp_path / "screen"
    out.mkdir()
    done = subprocess.run([sys.executable, "-m", "vibscreen.screen_file", str(EXAMPLE), str(out)],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 0, done.stderr
    short = tmp_path / "short.toml"
    short.write_text(f'base = "{(out / "dem_config.toml").as_posix()}"\n[run]\n'
                     'name = "example_short"\nsimulated_time_s = 2.5\n')
    run_dir = tmp_path / "run"
    run(short, run_dir, echo=lambda s: None)
    tables = tmp_path / "tables"
    tables.mkdir()
    meta = make_table(run_dir, tables / "example_short", require_steady=False)
    assert meta["screen"]["name"] == "example_2400x6100" and meta["screen"]["M_em"] == 11500.0
    table = load_table(tables / "example_short")
    screen, deck = table.screen()
    assert screen.M == 11500.0 and screen.f == 16.0
    fmu = build_fmu.build(tmp_path / "dist", EXAMPLE, tables)
    from fmu_support import simulate_logged
    res, messages = simulate_logged(fmu, stop_time=0.5, output_interval=1e-3,
                                    debug_logging=True, output=["y", "ore_holdup", "F_load_y",
                                                                "oversize_90mm_rate"])
    assert np.all(np.isfinite(res["y"])) and float(res["ore_holdup"][0]) > 0.0
    assert float(np.mean(res["F_load_y"])) < 0.0               # the ore pushes down
    text = "\n".join(m for _, m in messages)
    assert "is marked unsteady" in text, text
    # its own screen: nothing said of a frequency, slope or deck length that differs
    assert "differs from" not in text, text
