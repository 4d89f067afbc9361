"""VibratingScreen.fmu under fmpy: validity, results against the library and the reference
traces, FMU state, errors, instances, reset, variable steps (issue 4)."""
from __future__ import annotations

import math
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmu_src"))

from fmu_support import Instance, built_fmu, simulate  # noqa: E402
from vibscreen.interface import FLOW_OUTPUTS, config_from_parameters, load_dem_table  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES, Inputs, ScreenSimulation  # noqa: E402

import VibratingScreen as slave  # noqa: E402  (the INTERFACE table: defaults of the FMU)

DEFAULTS = {s["name"]: s["start"] for s in slave.INTERFACE if s["causality"] == "parameter"}
DEFAULTS_FEED_KG_S = next(s["start"] for s in slave.INTERFACE if s["name"] == "feed_rate")
REPO_TABLES = Path(__file__).resolve().parents[1] / "dem_tables"
STATE_COLS = ["x", "y", "theta", "v_x", "v_y", "v_theta", "A.x", "A.y", "B.x", "B.y"]


@pytest.fixture(scope="module")
def fmu():
    return built_fmu()


def library_run(params: dict, n_steps: int, H: float, inputs_per_step=None, tables_dir=None,
                start_time=0.0):
    """The library, stepped one communication step at a time: rows of OUTPUT_NAMES (the
    repository's DEM tables stand in for the FMU's resources unless told otherwise)."""
    tables_dir = REPO_TABLES if tables_dir is None else tables_dir
    values = {**DEFAULTS, **params, "start_time": start_time}
    cfg = config_from_parameters(values, tables_dir)
    sim = ScreenSimulation(cfg)
    rows = [sim.output_row()]
    for k in range(n_steps):
        sim.step(H, inputs_per_step(k, sim.t) if inputs_per_step else None)
        rows.append(sim.output_row())
    return np.array(rows)


def columns(result, names=OUTPUT_NAMES):
    return np.column_stack([result[n] for n in names])


def rel_err(a, b):
    """Largest difference per column relative to that column's largest magnitude."""
    scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
    return (np.abs(a - b) / scale).max(axis=0)


# ---------------------------------------------------------------------------- validity
def test_model_description_is_valid_and_complete(fmu):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(fmu)) == []
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    assert cs.get("canHandleVariableCommunicationStepSize") == "true"
    de = root.find("DefaultExperiment")
    assert (float(de.get("startTime")), float(de.get("stopTime")), float(de.get("stepSize"))) \
        == (0.0, 10.0, 1e-3)
    units = {u.get("name"): u for u in root.find("UnitDefinitions")}
    displays = {d.get("name") for u in units.values() for d in u.findall("DisplayUnit")}
    assert {"mm", "deg", "kN", "Hz"} <= displays
    assert float(units["m"].find("DisplayUnit").get("factor")) == 1000.0
    svs = {sv.get("name"): sv for sv in root.find("ModelVariables")}
    assert set(svs) == {s["name"] for s in slave.INTERFACE}
    for name, sv in svs.items():
        assert sv.get("description"), name
        if sv[0].tag in ("Integer", "Boolean", "String"):
            assert sv.get("variability") == "fixed", name
    # names exactly as the issue writes them
    for name in ("F", "f", "alpha", "beta", "M_em", "I_em", "h_em", "a_em", "b_em", "p_em", "c",
                 "d", "K_ax", "K_bx", "K_ay", "K_by", "C_ax", "C_bx", "C_ay", "C_by", "M_ore",
                 "I_ore", "a_ore", "h_ore", "nonlinear", "ore_mode", "dem_table", "dem_scale",
                 "exciter", "m_e", "h_max", "newmark_gamma", "newmark_beta", "start_steady",
                 "F_x_ext", "F_y_ext", "M_ext", "exciter_speed") + OUTPUT_NAMES:
        assert name in svs, name
    assert svs["alpha"][0].get("unit") == "rad" and svs["alpha"][0].get("displayUnit") == "deg"
    assert svs["stroke_A"][0].get("displayUnit") == "mm" and svs["stroke_A"][0].get("min") == "0.0"
    assert svs["ore_mode"][0].get("min") == "0" and svs["ore_mode"][0].get("max") == "3"
    index = {sv.get("name"): i + 1 for i, sv in enumerate(root.find("ModelVariables"))}
    structure = root.find("ModelStructure")
    outs = {int(u.get("index")) for u in structure.find("Outputs")}
    initial = {int(u.get("index")) for u in structure.find("InitialUnknowns")}
    assert outs == initial == {index[n] for n in OUTPUT_NAMES + FLOW_OUTPUTS}
    assert svs["feed_rate"][0].get("displayUnit") == "t/h"


# ---------------------------------------------------------------------------- results
@pytest.mark.parametrize("case,params,ref", [
    ("empty", dict(ore_mode=0, start_steady=False), "empty_linear"),
    ("case1", dict(ore_mode=1, start_steady=False), "case1_linear"),
])
def test_linear_runs_match_library_and_reference(fmu, reference, case, params, ref):
    res = simulate(params, stop_time=1.0, step=1e-3)
    fmu_rows = columns(res)
    lib = library_run(params, 1000, 1e-3)
    # Same computation done in blocks ahead (the FMU's plans) and step by step: only
    # round-off separates them; 1e-10 of each output's range leaves 6 digits of margin
    # over the 1e-13..1e-14 seen.
    assert rel_err(fmu_rows, lib).max() < 1e-10
    data, header = reference(ref)
    assert np.allclose(res["time"], data["t"], atol=1e-12)
    err = rel_err(columns(res, STATE_COLS), np.column_stack([data[c] for c in STATE_COLS]))
    # Newmark's average acceleration at h = 0.5 ms against solve_ivp at rtol 1e-12: the
    # forced response at 15.75 Hz is off by about (omega h)^2 / 12 = 2.0e-4 of its
    # amplitude (the frequency warp of the trapezoidal rule; it does not accumulate, the
    # forcing sets the phase), the 1.8-3.1 Hz start-up transient by 20 times less.
    # Measured 2.7e-4; the bound is 3 (omega h)^2 / 12. test_second_order_convergence
    # shows that the difference is Newmark's own error.
    assert err.max() < 6e-4, dict(zip(STATE_COLS, err))


def test_second_order_convergence_to_reference(reference):
    """Halving h_max cuts the FMU's error against the reference by about 4."""
    data, _ = reference("case1_linear")
    ref = np.column_stack([data[c] for c in STATE_COLS])[:301]
    errs = []
    for h in (1e-3, 5e-4, 2.5e-4):
        res = simulate(dict(ore_mode=1, start_steady=False, h_max=h), stop_time=0.3)
        errs.append(np.abs(columns(res, STATE_COLS) - ref).max())
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(3.5 < r < 4.5 for r in ratios), (errs, ratios)


def test_nonlinear_start_up_with_speed_input(reference):
    """Case 1, nonlinear, unbalanced mass run up by the exciter_speed input (a table)."""
    data, header = reference("case1_nonlinear_startup")
    H = 1e-3
    t_end = float(data["t"][-1])
    n = int(round(t_end / H))
    omega = 2 * math.pi * 15.75
    ramp_s = 4.0

    def speed(t):
        return omega * np.minimum(np.asarray(t) / ramp_s, 1.0)

    # The FMU holds an input over each step (zero-order hold at the step's start). The
    # input table gives at each step start the speed of the step's midpoint, so the held
    # speed advances the phase exactly for a linear ramp; what remains is the O(H^2) error
    # of holding the force amplitude m_e Omega^2 over a step.
    t_grid = np.arange(n + 1) * H
    zeros = np.zeros_like(t_grid)
    inp = np.array(list(zip(t_grid, speed(t_grid + H / 2), zeros, zeros, zeros)),
                   dtype=[("time", float), ("exciter_speed", float), ("F_x_ext", float),
                          ("F_y_ext", float), ("M_ext", float)])
    params = dict(ore_mode=1, nonlinear=True, exciter=1, start_steady=False)
    res = simulate(params, stop_time=t_end, step=H, input=inp)
    lib = library_run(params, n, H,
                      inputs_per_step=lambda k, t: Inputs(exciter_speed=float(speed(k * H + H / 2))))
    # Inputs change every step, so the FMU plans one step at a time: same as the library
    # to round-off (Newton converged to 1e-10 of the forces in both).
    assert rel_err(columns(res), lib).max() < 1e-9
    err = rel_err(columns(res, STATE_COLS), np.column_stack([data[c] for c in STATE_COLS]))
    # Newmark at h = 0.5 ms: (omega h)^2 / 12 = 2e-4 of the forced response at full speed,
    # as in the linear runs (the step restarts its acceleration where the held speed
    # jumps, so the hold costs no order). Measured 2.2e-4 (velocities), 1.3e-4
    # (displacements); bound 5e-4, 2.5 (omega h)^2 / 12.
    print("run-up with the speed as input, error against the reference: "
          + ", ".join(f"{c} {e:.2e}" for c, e in zip(STATE_COLS, err)))
    assert err.max() < 5e-4, dict(zip(STATE_COLS, err))
    # the stroke reported at the end is that of the run-up's final whole period
    assert res["stroke_A"][-1] > 5e-3 and res["stroke_A"][0] == 0.0


def test_nonlinear_constant_speed_matches_library():
    params = dict(ore_mode=1, nonlinear=True, start_steady=True)
    res = simulate(params, stop_time=0.5)
    lib = library_run(params, 500, 1e-3)
    assert rel_err(columns(res), lib).max() < 1e-9


def _write_test_table(folder: Path, harmonics: bool = True):
    """A synthetic DEM table: the weight of 100 kg on the slice (1.2 t on the machine) plus,
    with ``harmonics``, a 1st and 2nd harmonic of the excitation."""
    from vibscreen.dem_table import write_table
    f_hz, spp, periods = 15.75, 64, 4
    n = spp * periods
    h = 1.0 / f_hz / spp
    t = [(k + 0.5) * h for k in range(n)]
    ph = [2 * math.pi * f_hz * tk for tk in t]
    mass = 100.0                                         # kg on the slice
    a = 1.0 if harmonics else 0.0
    fx = [a * 30.0 * math.sin(p) for p in ph]
    fy = [-mass * 9.81 + a * (300.0 * math.sin(p + 0.3) + 80.0 * math.sin(2 * p)) for p in ph]
    mz = [a * 40.0 * math.cos(p) for p in ph]
    meta = dict(dem_scale=12.0, loop=dict(n_periods=periods),
                excitation=dict(frequency_hz=f_hz, exciter_angle_at_t0_rad=0.7))
    return write_table(folder, t, fx, fy, mz, [mass] * n, meta)




def _case2_tables():
    from vibscreen.dem_catalogue import available_tables
    return ["synthetic"] + available_tables(REPO_TABLES)


@pytest.mark.parametrize("table", _case2_tables())
def test_case2_dem_table(tmp_path, table):
    """ore_mode 2 on every table in dem_tables/ (shipped in the FMU by name) and on a
    synthetic one given by path: the FMU equals the library, and the force it applies is
    the table's replay by exciter phase at the FMU's dem_scale."""
    if table == "synthetic":
        name, tables_dir = str(_write_test_table(tmp_path / "synthetic")), None
    else:
        name, tables_dir = table, str(REPO_TABLES)
    params = dict(ore_mode=2, dem_table=name, dem_scale=10.0, start_steady=True)
    family = load_dem_table(name, 10.0, tables_dir)
    replay = family.reference
    # a machine of 10 slices fed as the table's run per slice: its holdup is the table's at
    # this scale (to round-off), so its force is that table's (a table without holdup
    # data applies its force whatever the feed)
    feed = 0.0 if family.fixed_reason else replay.feed_kg_s / family.simulated_share
    res = simulate({**params, "feed_rate": feed}, stop_time=0.5)
    lib = library_run(params, 500, 1e-3, tables_dir=tables_dir)
    assert rel_err(columns(res), lib).max() < 1e-10
    got = np.column_stack([res[k] for k in ("F_load_x", "F_load_y", "M_load_z")])
    # the classes the runs did not simulate add their weight at the cm of the reference
    # run's bed (Case 1 ore: a_ore along AB from A, h_ore above AB; the empty cm at a_em,
    # h_em): -g m_unsimulated in y, and its moment about the cm
    carried = 9.81 * np.asarray(res["unsimulated_holdup"])
    r_x = 0.0
    if carried.any():
        ore = replay.table.case1_ore()
        beta = math.radians(5.0)
        r_x = (ore.a_ore - 2.054) * math.cos(beta) - (ore.h_ore - 0.298) * math.sin(beta)
    weight = np.column_stack([0 * carried, -carried, -carried * r_x])
    want = replay.force(2 * math.pi * 15.75 * res["time"]) + weight
    assert np.allclose(got, want, rtol=1e-12, atol=1e-9 * np.abs(want).max())
    # the table's own replay by time agrees (its exciter angle at t = 0 applied; a table
    # run at another speed, production_19mm_13hz, is replayed by the exciter's phase: its
    # time runs at 15.75 Hz / its own)
    rate = 15.75 / replay.table.frequency_hz
    by_time = np.array([replay.table.force_at(rate * t) for t in res["time"]]) * (10.0 / 12.0)
    assert np.allclose(got - weight, by_time, rtol=1e-9, atol=1e-9 * np.abs(want).max())


def test_case2_static_offset_of_the_ore_weight(tmp_path):
    """The ore's weight alone moves the screen to K^-1 f (about M_ore g / (K_ay + K_by)
    down, plus the tilt of the unequal lever arms), model.md's Case 2 statement."""
    from vibscreen import ScreenModel, reference_empty_screen
    name = str(_write_test_table(tmp_path / "weight", harmonics=False))
    res = simulate(dict(ore_mode=2, dem_table=name, start_steady=True), stop_time=0.5)
    f = np.array([0.0, -12 * 100.0 * 9.81, 0.0])
    assert np.allclose(res["F_load_y"], f[1], rtol=1e-12)
    q_static = np.linalg.solve(ScreenModel(reference_empty_screen()).K, f)
    assert q_static[1] == pytest.approx(f[1] / (2 * 4992000.0), rel=0.15)
    # start_steady starts on the exact steady orbit about q_static; fit offset + first
    # harmonic. Newmark's discrete steady orbit differs from the exact one by (omega h)^2
    # / 12 = 2e-4 of the 3.7 mm amplitude: a transient of about 8e-7 m (and 8e-8 rad) in
    # the support modes that a 0.5 s fit does not remove. The bounds are those sizes.
    omega = 2 * math.pi * 15.75
    t = res["time"]
    basis = np.column_stack((np.ones_like(t), np.sin(omega * t), np.cos(omega * t)))
    for i, (name, tol) in enumerate((("x", 8e-7), ("y", 8e-7), ("theta", 8e-8))):
        offset = np.linalg.lstsq(basis, res[name], rcond=None)[0][0]
        assert offset == pytest.approx(q_static[i], abs=tol), (name, offset, q_static[i])


# ---------------------------------------------------------------------------- state
@pytest.mark.parametrize("params", [dict(), dict(nonlinear=True, exciter=1, start_steady=False)])
def test_get_set_and_serialize_state_reproduce_exactly(params):
    names = list(OUTPUT_NAMES)
    a = Instance("a", params)
    if params.get("exciter") == 1:
        a.set({"exciter_speed": 90.0})
    for _ in range(137):
        assert a.step(1e-3) == 0
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    t_saved = a.t
    first = []
    for k in range(300):
        if k == 150:
            a.set({"F_y_ext": -2000.0})
        assert a.step(1e-3) == 0
        first.append(a.get(names))
    a.fmu.setFMUstate(state)
    a.t = t_saved
    again = []
    for k in range(300):
        if k == 150:
            a.set({"F_y_ext": -2000.0})
        assert a.step(1e-3) == 0
        again.append(a.get(names))
    assert np.array_equal(np.array(first), np.array(again))
    # a second instance, initialised with other parameters, restored from the serialised
    # bytes continues identically: the state carries the parameters too
    b = Instance("b", {**params, "K_ax": 3e6, "ore_mode": 0})
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = t_saved
    third = []
    for k in range(300):
        if k == 150:
            b.set({"F_y_ext": -2000.0})
        assert b.step(1e-3) == 0
        third.append(b.get(names))
    assert np.array_equal(np.array(first), np.array(third))
    a.fmu.freeFMUstate(state)
    a.free()
    b.free()


# ---------------------------------------------------------------------------- errors
@pytest.mark.parametrize("name,value,expect", [
    ("K_ax", -1.0, ["K_ax", "-1", "[1, 1e+13] N/m"]),
    ("alpha", 4.0, ["alpha", "4", "[0, 3.14159]"]),
    ("ore_mode", 7, ["ore_mode", "7", "0 (empty)"]),
    ("newmark_gamma", 0.3, ["newmark_gamma", "0.3", "[0.5, 1]"]),
    ("h_max", 0.0, ["h_max", "0", "[1e-10, 0.1]"]),
])
def test_invalid_parameter_fails_initialisation_with_message(name, value, expect):
    from fmpy.fmi1 import FMICallException
    inst = Instance("bad", initialise=False)
    with pytest.raises(FMICallException) as info:
        inst.initialise({name: value})
    # fmi2Error (3), the message logged with it; the instance stays usable (fmi2Reset)
    assert info.value.status == 3
    errors = [m for s, m in inst.messages if s == 3]
    assert errors and all(word in errors[0] for word in expect), inst.messages


def test_unknown_dem_table_lists_available():
    from fmpy.fmi1 import FMICallException
    inst = Instance("bad", initialise=False)
    with pytest.raises(FMICallException):
        inst.initialise({"ore_mode": 2, "dem_table": "no_such_table"})
    errors = [m for s, m in inst.messages if s == 3]
    assert "dem_table" in errors[0] and "no_such_table" in errors[0]
    assert "shipped table" in errors[0]


def test_non_finite_input_is_discarded_and_state_kept():
    names = list(OUTPUT_NAMES)
    a, b = Instance("a"), Instance("b")
    for _ in range(50):
        a.step(1e-3)
        b.step(1e-3)
    before = a.get(names)
    for bad in (math.nan, math.inf):
        a.set({"F_x_ext": bad})
        assert a.step(1e-3) == 2                         # fmi2Discard
        assert np.array_equal(a.get(names), before)      # the last good state
        assert any("F_x_ext" in m and "finite" in m for s, m in a.messages if s == 2)
    a.set({"F_x_ext": 0.0})
    for _ in range(20):
        assert a.step(1e-3) == 0
        b.step(1e-3)
    assert np.allclose(a.get(names), b.get(names), rtol=1e-12, atol=0)


def test_bad_step_sizes_and_times_are_the_hosts_error():
    """No smaller step mends a step size <= 0, NaN or too small to advance the time, or a
    step not starting where the last ended: fmi2Error (3), as the Reference FMUs give, not
    fmi2Discard (2), which invites a retry with a smaller step. The instance is unchanged
    and goes on."""
    a = Instance("a")
    assert a.step(1e-3) == 0
    before = a.get(["x", "v_x"])
    for H in (0.0, -1e-3, math.nan, math.inf, 1e-300):
        a.messages.clear()
        assert a.step(H) == 3, H
        assert any("step size" in m and "kept at the last good step" in m
                   for s, m in a.messages if s == 3), (H, a.messages)
        assert not any(s == 2 for s, m in a.messages)
    assert np.array_equal(a.get(["x", "v_x"]), before)
    from fmpy.fmi2 import fmi2Terminated
    assert not a.fmu.getBooleanStatus(fmi2Terminated)
    a.t += 0.5                                           # a step not starting where the last ended
    assert a.step(1e-3) == 3
    assert any("must start where the last one ended" in m for s, m in a.messages if s == 3)
    a.t -= 0.5
    assert a.step(1e-3) == 0


def test_calls_in_the_wrong_state_are_rejected():
    from fmpy.fmi1 import FMICallException
    a = Instance("a", initialise=False)
    assert a.step(1e-3) == 3                             # doStep before initialisation: fmi2Error
    assert any("not initialised" in m for s, m in a.messages if s == 3)
    b = Instance("b")
    with pytest.raises(FMICallException):
        b.set({"K_ax": 1e6})                              # a fixed parameter while stepping
    assert any("K_ax" in m and "fixed" in m for s, m in b.messages if s == 3)


# ---------------------------------------------------------------------------- instances
def test_two_instances_are_independent_and_reset_works():
    names = list(OUTPUT_NAMES)
    soft = dict(K_ay=0.8 * 4992000.0, K_by=0.8 * 4992000.0)
    a, b = Instance("a"), Instance("b", soft)
    rows_a, rows_b = [], []
    for _ in range(200):
        a.step(1e-3)
        b.step(2e-3 if len(rows_b) % 2 else 1e-3)          # different step sizes too
        rows_a.append(a.get(names))
        rows_b.append(b.get(names))
    alone = simulate({}, stop_time=0.2)
    assert rel_err(np.array(rows_a), columns(alone)[1:]).max() < 1e-10
    assert np.abs(np.array(rows_a) - np.array(rows_b)).max() > 1e-4
    # reset and initialise again with other parameters: as a fresh instance
    a.fmu.reset()
    a.initialise(soft)
    rows_again = []
    for k in range(200):
        a.step(2e-3 if k % 2 else 1e-3)
        rows_again.append(a.get(names))
    assert rel_err(np.array(rows_again), np.array(rows_b)).max() < 1e-10


def test_variable_step_sizes_match_library():
    steps = [1e-3, 2.5e-3, 1e-4, 7e-4, 1e-3, 1e-3, 3e-3] * 20
    a = Instance("a", dict(nonlinear=True))
    rows = []
    for H in steps:
        assert a.step(H) == 0
        rows.append(a.get(list(OUTPUT_NAMES)))
    values = {**DEFAULTS, "nonlinear": True}
    sim = ScreenSimulation(config_from_parameters(values, REPO_TABLES))
    lib = []
    for H in steps:
        sim.step(H)
        lib.append(sim.output_row())
    assert rel_err(np.array(rows), np.array(lib)).max() < 1e-10


def test_fmu_plans_equal_step_by_step_library():
    """The FMU's plans ahead (up to 1024 steps) equal the library's single steps."""
    res = simulate({}, stop_time=3.0)
    lib = library_run({}, 3000, 1e-3)
    err = rel_err(columns(res), lib)
    assert err.max() < 1e-10, dict(zip(OUTPUT_NAMES, err))


def test_diverging_state_is_discarded_with_message():
    # Central difference (beta = 0) on supports 200 times stiffer: omega h = 2.8 > 2 at
    # h = 10 ms, beyond its stability limit; the state grows until the step that crosses
    # 1 km is rejected and the state before it stays.
    stiff = dict(newmark_beta=0.0, h_max=0.01, K_ay=1e9, K_by=1e9, start_steady=False)
    a = Instance("a", stiff)
    status, k = 0, 0
    while status == 0 and k < 2000:
        last_good = a.get(["x", "y", "theta"])
        status = a.step(0.01)
        k += 1
    assert status == 2, "the unstable scheme did not diverge"
    assert any("diverged" in m for s, m in a.messages if s == 2), a.messages
    assert np.array_equal(a.get(["x", "y", "theta"]), last_good)
    assert np.all(np.isfinite(last_good))


def test_start_time_other_than_zero():
    """The exciter's angle is 0 at the start time: a run started at t0 = 1.3 s is the run
    from 0 shifted by 1.3 s (the library's run from its own t = 0), to round-off."""
    params = dict(nonlinear=True, start_steady=True)
    res = simulate(params, start_time=1.3, stop_time=1.6)
    lib = library_run(params, 300, 1e-3)
    assert res["time"][0] == 1.3
    assert rel_err(columns(res), lib).max() < 1e-10
    shifted = simulate(params, stop_time=0.3)
    assert rel_err(columns(res), columns(shifted)).max() < 1e-10   # its clock's rounding


def test_newton_failure_is_discarded_with_message():
    # An exciter 7500 times the reference one at 0.1 s steps: the nonlinear model's Newton
    # iterations cannot converge in the first step.
    a = Instance("a", dict(nonlinear=True, F=1e10, h_max=0.1, ore_mode=0, start_steady=False))
    before = a.get(list(OUTPUT_NAMES))
    assert a.step(0.1) == 2
    assert any("Newton iterations did not converge" in m for s, m in a.messages if s == 2)
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), before)
    # a smaller step from the same (kept) state is accepted
    assert a.step(1e-4) == 0


def test_default_ore_mode_follows_the_default_table():
    """Issue 4: the default ore_mode is 2 once the default table exists, 1 until then (this
    fails the day the table lands and the default has not been switched). Issue 13: the
    default is the 19 mm set-up's feed family, whose reference member is its production
    run."""
    from vibscreen.dem_catalogue import DEFAULT_TABLE_NAME, available_tables, load_family
    has_default = DEFAULT_TABLE_NAME in available_tables(REPO_TABLES)
    assert DEFAULTS["ore_mode"] == (2 if has_default else 1)
    assert DEFAULTS["dem_table"] == DEFAULT_TABLE_NAME == "production_19mm"
    family = load_family(DEFAULT_TABLE_NAME, 12.0, REPO_TABLES)
    assert [Path(r.table.source).name for r in family.members] == [
        "production_19mm_feed50", "production_19mm", "production_19mm_feed150"]
    assert Path(family.reference.table.source).name == DEFAULT_TABLE_NAME


# ---------------------------------------------------------------------------- products
def test_product_flows_follow_the_holdup_and_survive_state_and_bad_feed():
    """ore_mode 2: the feed drives the ore holdup by the runs' holdup-outflow law (the
    library's FamilyHoldup, exact for a held feed) and the holdup sets the ore force: at the
    production run's own feed the decks stay at its steady holdup and the force is its
    table's; another feed moves both. The FMU state carries the holdup; a bad feed is
    discarded."""
    from vibscreen.interface import build_stepper
    flows = list(FLOW_OUTPUTS)
    a = Instance("a", {"ore_mode": 2})
    b = Instance("b", {"ore_mode": 2})
    ref, _ = build_stepper({**DEFAULTS, "ore_mode": 2}, DEFAULTS_FEED_KG_S, REPO_TABLES)
    holdup = ref.holdup
    feed = 200.0
    a.set({"feed_rate": feed})
    m0 = holdup.mass_kg
    for _ in range(500):
        assert a.step(1e-3) == 0
        b.step(1e-3)
    holdup.mass_kg = m0
    want = holdup.masses_after(1e-3, feed, 500)[-1]
    got = dict(zip(flows, a.get(flows)))
    steady_b = dict(zip(flows, b.get(flows)))
    print(f"holdup after 0.5 s of {feed} kg/s from the production run's steady state: "
          f"{got['ore_holdup']:.6f} kg (the law, stepped alone: {want:.6f}); at the default "
          f"feed {steady_b['ore_holdup']:.6f} kg throughout")
    assert got["ore_holdup"] == want                       # the same exact steps
    assert steady_b["ore_holdup"] == m0                    # the fixed point stays put
    # the feed now moves the force: below the run's holdup it is the family's interpolation
    # at the holdup (between the 50 % run and the production run), as the library steps it
    lib, _ = build_stepper({**DEFAULTS, "ore_mode": 2}, DEFAULTS_FEED_KG_S, REPO_TABLES)
    for k in range(500):
        row = lib.step(k * 1e-3, 1e-3, [0.0, 0.0, 0.0, 0.0], feed)
    for name in ("F_load_x", "F_load_y", "M_load_z"):
        want_f = row[OUTPUT_NAMES.index(name)]
        assert a.get([name])[0] == pytest.approx(want_f, rel=1e-12), name
        assert a.get([name])[0] != b.get([name])[0]
    state = a.fmu.getFMUstate()
    t_saved = a.t
    first = [a.get(flows + list(OUTPUT_NAMES)) for _ in range(30) if a.step(1e-3) == 0]
    a.fmu.setFMUstate(state)
    a.t = t_saved
    again = [a.get(flows + list(OUTPUT_NAMES)) for _ in range(30) if a.step(1e-3) == 0]
    assert np.array_equal(np.array(first), np.array(again))
    before = a.get(flows)
    for bad in (-1.0, math.nan):
        a.set({"feed_rate": bad})
        assert a.step(1e-3) == 2                          # fmi2Discard
        assert np.array_equal(a.get(flows), before)
        assert any("feed_rate" in m for s, m in a.messages if s == 2)
    a.fmu.freeFMUstate(state)
    a.free()
    b.free()
    empty = Instance("c", {"ore_mode": 1})
    empty.set({"feed_rate": feed})
    empty.step(1e-3)
    assert not empty.get(flows).any()                     # no table, no split
    empty.free()
