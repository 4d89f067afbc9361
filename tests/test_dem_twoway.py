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
from vibscreen.dem.twoway import harmonics_from_rows, relax, response_of  # noqa: E402
from vibscreen.dem_catalogue import load_table  # noqa: E402

PLAN = tomllib.loads((ROOT / "dem_tables" / "twoway" / "plan.toml").read_text())
TABLE = load_table(PLAN["converged_table"])
TWOWAY = TABLE.metadata["twoway"]
TOL = PLAN["tolerance"]


FIELDS = ("x_amplitude_m", "x_phase_rad", "y_amplitude_m", "y_phase_rad",
          "theta_amplitude_rad", "theta_phase_rad")


def _same_motion(a, b, rel=1e-9):
    assert len(a) == len(b)
    for ha, hb in zip(a, b, strict=True):
        assert ha.order == hb.order
        for name in FIELDS:
            scale = 1e-6 if name.endswith("_m") else 1e-9 if name.endswith("amplitude_rad") else 1.0
            assert getattr(ha, name) == pytest.approx(getattr(hb, name), rel=rel, abs=rel * scale), name


def test_the_iteration_converged_and_its_history_is_the_committed_one():
    history = json.loads((ROOT / "dem_tables" / "twoway" / "history.json").read_text())
    meta_rows = TWOWAY["history"]
    assert len(meta_rows) == len(history)
    for m, h in zip(meta_rows, history, strict=True):
        assert {k: v for k, v in m.items() if k != "table"} == {k: v for k, v in h.items() if k != "table"}
        assert m["table"] == Path(h["table"]).name or h["table"] == f"../{PLAN['converged_table']}"
    assert TWOWAY["converged_after_iterations"] == history[-1]["iteration"] >= 1
    assert TWOWAY["tolerance"] == TOL
    # each motion is the relaxed step from the one before toward the model's answer, and
    # each change is recomputed from the stored responses
    omega = float(PLAN.get("relaxation", 1.0))
    for prev, row in zip(history, history[1:]):
        want = relax(harmonics_from_rows(prev["driven_with"]),
                     harmonics_from_rows(prev["model"]["harmonics"]), omega)
        _same_motion(harmonics_from_rows(row["driven_with"]), want)
        a, b = prev["model"]["response"], row["model"]["response"]
        ch = row["change_from_previous"]
        assert ch["stroke_A_rel"] == pytest.approx(abs(b["stroke_A_m"] / a["stroke_A_m"] - 1), rel=1e-12)
        assert ch["direction_A_deg"] == pytest.approx(abs(b["direction_A_deg"] - a["direction_A_deg"]), rel=1e-12)
        assert ch["theta_rel"] == pytest.approx(abs(b["theta_amplitude_rad"] / a["theta_amplitude_rad"] - 1), rel=1e-12)
    ch = history[-1]["change_from_previous"]
    print(f"converged after {history[-1]['iteration']} iterations: stroke A "
          f"{ch['stroke_A_rel']:.2e}, direction {ch['direction_A_deg']:.3f} deg, theta "
          f"{ch['theta_rel']:.2e}")
    assert ch["stroke_A_rel"] < TOL["stroke_rel"]
    assert ch["direction_A_deg"] < TOL["direction_deg"]
    assert ch["theta_rel"] < TOL["theta_rel"]
    # earlier iterations had not converged (else the driver would have stopped there)
    for row in history[1:-1]:
        c = row["change_from_previous"]
        assert not (c["stroke_A_rel"] < TOL["stroke_rel"] and c["direction_A_deg"] < TOL["direction_deg"]
                    and c["theta_rel"] < TOL["theta_rel"])
    # the table was driven with the motion its last row records (the metadata rounds the
    # phases to degrees as written in its configuration)
    _same_motion(harmonics_from_rows(TABLE.metadata["deck_motion"]["harmonics"]),
                 harmonics_from_rows(history[-1]["driven_with"]), rel=1e-8)


def test_the_fmu_on_it_moves_as_its_decks_were_driven():
    """The FMU at its defaults but for the table, settled 30 s, read over 126 periods
    (medians of the per-step stroke outputs, the mean per-period theta amplitude): the
    motion the last DEM run was driven with, within the plan's stopping tolerance. The
    iteration's model carried no unsimulated classes (they were not in the runs), so the
    FMU runs without them here (carry_unsimulated false); with them, 48 % of this coarse
    family's feed, its stroke is 11 % smaller (docs/fmu.md, "Carried ore")."""
    f = TABLE.frequency_hz
    n_read = 126
    settle_s = 30.0
    step = 1.0 / (64 * f)
    stop = (math.ceil(settle_s * f) + n_read) / f
    res = simulate({"dem_table": PLAN["converged_table"], "carry_unsimulated": False},
                   stop_time=stop, step=step,
                   output=["stroke_A", "stroke_angle_A", "theta"])
    last = res[-n_read * 64:]
    stroke = float(np.median(last["stroke_A"]))
    direction = math.degrees(float(np.median(last["stroke_angle_A"])))
    theta = float(np.mean([orbit.theta_amplitude(p) for p in last["theta"].reshape(n_read, 64)]))
    driven = response_of(harmonics_from_rows(TABLE.metadata["deck_motion"]["harmonics"]), f,
                         TABLE.screen()[0])
    print(f"FMU on {PLAN['converged_table']}: stroke A {stroke * 1e3:.4f} mm at {direction:.3f} deg, "
          f"theta {theta:.4e} rad; driven with {driven['stroke_A_m'] * 1e3:.4f} mm at "
          f"{driven['direction_A_deg']:.3f} deg, theta {driven['theta_amplitude_rad']:.4e} rad")
    assert stroke == pytest.approx(driven["stroke_A_m"], rel=TOL["stroke_rel"])
    assert direction == pytest.approx(driven["direction_A_deg"], abs=TOL["direction_deg"])
    assert theta == pytest.approx(driven["theta_amplitude_rad"], rel=TOL["theta_rel"])
