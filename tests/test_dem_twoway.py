"""The two-way table (dem_table "production_twoway", issue 11): the iteration that made it
converged by its plan's tolerances, and the FMU on it moves as the last DEM run's decks
were driven, within those tolerances. The production-table checks (weight, upward bound,
spectrum, steadiness) run on it in test_dem_production.py like on every table."""
import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from fmu_support import simulate  # noqa: E402
from vibscreen import orbit  # noqa: E402
from vibscreen.dem.twoway import harmonics_from_rows, response_of  # noqa: E402
from vibscreen.dem_table import load_table  # noqa: E402

PLAN = tomllib.loads((ROOT / "dem_tables" / "twoway" / "plan.toml").read_text())
TABLE = load_table(PLAN["converged_table"])
TWOWAY = TABLE.metadata["twoway"]
TOL = PLAN["tolerance"]


def test_the_iteration_converged_and_its_history_is_the_committed_one():
    history = json.loads((ROOT / "dem_tables" / "twoway" / "history.json").read_text())
    assert [r["iteration"] for r in TWOWAY["history"]] == [r["iteration"] for r in history]
    assert TWOWAY["converged_after_iterations"] == history[-1]["iteration"] >= 1
    assert TWOWAY["tolerance"] == TOL
    ch = history[-1]["change_from_previous"]
    print(f"converged after {history[-1]['iteration']} iterations: stroke A "
          f"{ch['stroke_A_rel']:.2e}, direction {ch['direction_A_deg']:.3f} deg, theta "
          f"{ch['theta_rel']:.2e}")
    assert ch["stroke_A_rel"] < TOL["stroke_rel"]
    assert ch["direction_A_deg"] < TOL["direction_deg"]
    assert ch["theta_rel"] < TOL["theta_rel"]
    # the table was driven with the motion its last row records
    driven = harmonics_from_rows(TABLE.metadata["deck_motion"]["harmonics"])
    want = harmonics_from_rows(history[-1]["driven_with"])
    for a, b in zip(driven, want):
        assert a.x_amplitude_m == pytest.approx(b.x_amplitude_m, rel=1e-8)
        assert a.theta_phase_rad == pytest.approx(b.theta_phase_rad, abs=1e-8)


def test_the_fmu_on_it_moves_as_its_decks_were_driven():
    """The FMU at its defaults but for the table, settled 30 s, read over 126 periods
    (medians of the per-step stroke outputs, the mean per-period theta amplitude): the
    motion the last DEM run was driven with, within the plan's stopping tolerance."""
    f = TABLE.frequency_hz
    n_read = 126
    settle_s = 30.0
    step = 1.0 / (64 * f)
    stop = (math.ceil(settle_s * f) + n_read) / f
    res = simulate({"dem_table": PLAN["converged_table"]}, stop_time=stop, step=step,
                   output=["stroke_A", "stroke_angle_A", "theta"])
    last = res[-n_read * 64:]
    stroke = float(np.median(last["stroke_A"]))
    direction = math.degrees(float(np.median(last["stroke_angle_A"])))
    theta = float(np.mean([orbit.theta_amplitude(p) for p in last["theta"].reshape(n_read, 64)]))
    driven = response_of(harmonics_from_rows(TABLE.metadata["deck_motion"]["harmonics"]), f)
    print(f"FMU on {PLAN['converged_table']}: stroke A {stroke * 1e3:.4f} mm at {direction:.3f} deg, "
          f"theta {theta:.4e} rad; driven with {driven['stroke_A_m'] * 1e3:.4f} mm at "
          f"{driven['direction_A_deg']:.3f} deg, theta {driven['theta_amplitude_rad']:.4e} rad")
    assert stroke == pytest.approx(driven["stroke_A_m"], rel=TOL["stroke_rel"])
    assert direction == pytest.approx(driven["direction_A_deg"], abs=TOL["direction_deg"])
    assert theta == pytest.approx(driven["theta_amplitude_rad"], rel=TOL["theta_rel"])
