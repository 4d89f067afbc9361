"""A screen's own FMU (build_fmu.py --screen): its parameters start at the screen file's
values in modelDescription.xml and in the slave (a run with no start values set is that
screen's), with its own tables and their Case 1 ore, or empty without tables; bad
combinations are refused before anything is built."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))
sys.path.insert(0, str(ROOT))

import build_fmu  # noqa: E402
from vibscreen.dem_catalogue import load_table  # noqa: E402

SCREENS = ROOT / "examples" / "screens"
EXAMPLE = SCREENS / "example_2400x6100.toml"


def _starts(fmu: Path) -> dict:
    from fmpy import read_model_description
    return {v.name: v.start for v in read_model_description(str(fmu)).modelVariables
            if v.causality in ("parameter", "input")}


def _descriptions(fmu: Path) -> dict:
    from fmpy import read_model_description
    return {v.name: v.description for v in read_model_description(str(fmu)).modelVariables}


def _simulate(fmu: Path, stop_s: float, outputs, samples_per_period: int, f_hz: float):
    from fmu_support import simulate_logged
    return simulate_logged(fmu, stop_time=stop_s, output=outputs,
                           output_interval=1.0 / f_hz / samples_per_period, debug_logging=True)


def test_the_example_screens_fmu_runs_that_screen_empty(tmp_path):
    fmu = build_fmu.build(tmp_path, EXAMPLE)
    starts = _starts(fmu)
    assert float(starts["M_em"]) == 11500.0 and float(starts["f"]) == 16.0
    assert int(starts["ore_mode"]) == 0          # no tables: empty
    assert float(starts["feed_rate"]) == pytest.approx(500.0 / 3.6, rel=1e-15)
    assert "start: example_2400x6100.toml" in _descriptions(fmu)["M_em"]
    assert "Table 3" not in _descriptions(fmu)["K_ay"]
    # its per-class flows are its own feed's classes
    names = set(_descriptions(fmu))
    assert {f"undersize_{d}mm_rate" for d in (90, 50, 30, 20)} <= names
    assert "oversize_76mm_rate" not in names
    # nothing set: the slave starts from the file's values. The file asks for a 9 mm stroke
    # at the cm (the force derived from the linear steady state); the FMU's Newmark steps
    # (h_max 0.5 ms, omega h = 0.050) change the amplitude by O((omega h)^2 / 12) = 2e-4,
    # and 256 samples a period read the peak within (pi / 256)^2 / 2 = 8e-5.
    f = 16.0
    r, messages = _simulate(fmu, 1.0, ["x", "y"], 256, f)
    last = r["time"] >= r["time"][-1] - 1.0 / f - 1e-9
    x, y = np.asarray(r["x"])[last], np.asarray(r["y"])[last]
    angles = np.linspace(0.0, np.pi, 3601)
    stroke = max(np.ptp(np.cos(a) * x + np.sin(a) * y) for a in angles)
    print(f"example screen, its own FMU: stroke at the cm {stroke * 1e3:.5f} mm (file: 9 mm)")
    assert stroke == pytest.approx(9e-3, rel=5e-4)
    assert not [m for m in messages if m[0] >= 1], messages     # no warning or worse


def test_a_screen_fmu_with_tables_starts_on_them(tmp_path):
    """The reference screen's file with one table of its own (the production run, copied):
    ore_mode 2 on it, its scale and Case 1 ore; the table matches the screen, so the FMU
    warns of nothing, and its first seconds are those of the shipped FMU on that table."""
    tables = tmp_path / "tables"
    tables.mkdir()
    shutil.copytree(ROOT / "dem_tables" / "production", tables / "production")
    fmu = build_fmu.build(tmp_path / "dist", SCREENS / "reference.toml", tables)
    starts = _starts(fmu)
    table = load_table(tables / "production")
    ore = table.case1_ore()
    assert int(starts["ore_mode"]) == 2 and starts["dem_table"] == "production"
    assert float(starts["dem_scale"]) == float(table.metadata["dem_scale"])
    assert [float(starts[k]) for k in ("M_ore", "I_ore", "a_ore", "h_ore")] == [
        ore.M_ore, ore.I_ore, ore.a_ore, ore.h_ore]
    r, messages = _simulate(fmu, 0.5, ["y", "ore_holdup"], 32, 15.75)
    assert not [m for m in messages if m[0] >= 1], messages
    import fmpy
    from fmu_support import built_fmu
    shipped = fmpy.simulate_fmu(str(built_fmu()), stop_time=0.5, output=["y", "ore_holdup"],
                                output_interval=1.0 / 15.75 / 32,
                                start_values={"dem_table": "production"})
    # the same code on the same table; the feed differs in its last bits only (938.772 t/h
    # written in the file, 12 x 78.231 t/h in the code)
    for name in ("y", "ore_holdup"):
        assert np.allclose(r[name], shipped[name], rtol=1e-12, atol=1e-15), name


@pytest.mark.parametrize("args, message", [
    (["--tables", "dem_tables"], "--tables needs --screen"),
    (["--screen", str(SCREENS / "reference.toml"), "--tables", "dem_tables"],
     "expected one table or family, or --default-table"),
    (["--screen", str(SCREENS / "reference.toml"), "--tables", "dem_tables",
      "--default-table", "nosuch"], "--default-table 'nosuch' is not in"),
])
def test_bad_screen_builds_are_refused_before_building(tmp_path, args, message):
    run = subprocess.run([sys.executable, str(ROOT / "build_fmu.py"), "--dest", str(tmp_path),
                          *args], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert run.returncode != 0 and message in run.stderr, run.stderr
    assert not list(tmp_path.iterdir())
