"""Issue 14: the FMU under the hosts its users run it in: masters that keep their own clock,
state as data, large steps, absurd starts, messages that name the variable, declared
ranges, the FMI call sequence, and a fuzz walk over every parameter and input.

Most tests drive the library's Stepper or the slave class in-process (fast; the FMU
boundary is not what they test); each item has one test through the built FMU too.
"""
from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "fmu_src"))

from fmu_support import Instance  # noqa: E402
from vibscreen.interface import build_stepper, parameter_defaults  # noqa: E402
from vibscreen.stepper import StepRejected  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES  # noqa: E402

REPO_TABLES = ROOT / "dem_tables"
DAY = 86400.0
ZEROS = [0.0, 0.0, 0.0, 0.0]


def stepper(t0=0.0, **params):
    values = {**parameter_defaults(), "ore_mode": 0, **params, "start_time": t0}
    return build_stepper(values, 0.0, REPO_TABLES)[0]


# ---------------------------------------------------------------------- 2: masters' clocks
def running_sum(t0, H, n):
    t = t0
    for _ in range(n):
        yield t, H
        t += H


def start_plus_k_steps(t0, H, n):
    for k in range(n):
        yield t0 + k * H, H


def nanoseconds(t0, H, n):
    """libcosim's clock: integer nanoseconds, converted at every call."""
    ns0, dns = round(t0 * 1e9), round(H * 1e9)
    for k in range(n):
        yield (ns0 + k * dns) * 1e-9, dns * 1e-9


@pytest.mark.parametrize("master,t0,H,n", [
    (running_sum, 0.0, 1e-3, 300_000),          # was refused at step 257 023
    (running_sum, 1000.0, 1e-3, 20_000),        # was refused after 2 047 steps
    (running_sum, 3 * DAY, 1e-3, 50_000),
    (start_plus_k_steps, 3 * DAY, 1e-3, 20_000),
    (nanoseconds, 3 * DAY, 1e-3, 20_000),
    (running_sum, 0.0, 0.1, 1_000_000),         # 28 hours in one run
    (running_sum, 30 * DAY, 0.05, 200_000),
], ids=["sum-0", "sum-1000s", "sum-3d", "t0+kH-3d", "ns-3d", "sum-0-1e6steps",
        "sum-30d-0.05s"])
def test_masters_clocks_are_followed_for_days(master, t0, H, n):
    """FMI's communication point is the master's time: a master that adds up its own time
    drifts from t0 + k H by ulps every step, and every step must still be taken; the FMU
    then reports the master's time (Stepper.t) and its simulation follows it to round-off."""
    st = stepper(t0, h_max=min(H, 5e-4) if H < 0.01 else H)
    end = None
    for t, h in master(t0, H, n):
        try:
            st.step(t, h, ZEROS, 0.0)
        except StepRejected as e:
            pytest.fail(f"{master.__name__} from {t0} s: step at t = {t!r} s refused: {e}")
        end = t + h
    assert st.t == end
    # A change of input ends the plan being handed out: the simulation's clock (the plan's
    # grid until then) is relabelled with the master's, which must be within the drift
    # the plan's steps were allowed.
    st.step(end, H, [1.0, 0.0, 0.0, 0.0], 0.0)
    assert st.t == end + H
    # The simulation keeps the time since the start, on the master's clock where that is
    # as fine as its own, else on its own: they differ by no more than the master's own
    # rounding (its clock's distance from t0 + (n + 1) H) and a few ulps.
    since_start = st.t - t0
    master_rounding = abs(st.t - (t0 + (n + 1) * H))
    assert abs(st.sim.t - since_start) <= master_rounding + 8 * math.ulp(st.t)
    assert np.all(np.isfinite(st.row))
    exact = t0 + n * H
    print(f"{master.__name__} from t0 = {t0:g} s, H = {H:g} s: {n} steps to {end:.9f} s "
          f"(the master's clock {end - exact:+.2e} s from t0 + n H)")


def test_fmu_follows_a_master_that_adds_up_its_time():
    """Through the FMU: a master that keeps t += 1 ms from t0 = 1000 s (fmu_support's
    Instance does exactly that) had its step 2 048 discarded."""
    a = Instance("clock", {"ore_mode": 1}, start_time=1000.0)
    statuses = [a.step(1e-3) for _ in range(5000)]
    refused = [k for k, s in enumerate(statuses) if s != 0]
    assert not refused, (refused[:3], [m for s, m in a.messages if s >= 2][:2])
    assert np.all(np.isfinite(a.get(list(OUTPUT_NAMES))))
    a.free()


# ---------------------------------------------------------------------- 4: memory per step
_MEMORY_SCRIPT = r'''
import json, resource, sys
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
unzipdir = sys.argv[1]
md = read_model_description(unzipdir)
vr = {v.name: v.valueReference for v in md.modelVariables}
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="memory")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.setInteger([vr["ore_mode"]], [0])
fmu.enterInitializationMode()
fmu.exitInitializationMode()

def peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

def step(t, H):
    try:
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=H)
        return 0
    except FMICallException as e:
        return e.status

out = {}
out["warm-up"] = (step(0.0, 1e-3), peak_mb())
out["10 s"] = (step(1e-3, 10.0), peak_mb())
out["100 s"] = (step(10.001, 100.0), peak_mb())
# Steps of 1e2 and 1e4 s that diverge in their first chunk of substeps (an input of 1e30
# N): whatever a step allocates before its substeps run is measured without running
# 2e7 substeps. The state stays at 110.001 s.
fmu.setReal([vr["F_x_ext"]], [1e30])
out["100 s, diverging"] = (step(110.001, 100.0), peak_mb())
out["1e4 s, diverging"] = (step(110.001, 1e4), peak_mb())
print(json.dumps(out))
'''


def test_memory_per_step_is_bounded_whatever_the_step_size():
    """doStep(0, 1e4 s) peaked at 4.7 GB: the substep grid of a step was held as two lists
    of m floats (2e7 substeps at h_max = 0.5 ms). The peak RSS of one process (through the
    FMU) after steps of 10 s and 100 s, then after steps of 1e2 and 1e4 s that stop in
    their first chunk, must not grow with H."""
    from fmu_support import unzipped_fmu
    unzipdir, _ = unzipped_fmu()
    run = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, unzipdir], capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    status = {k: v[0] for k, v in out.items()}
    peak = {k: v[1] for k, v in out.items()}
    assert status == {"warm-up": 0, "10 s": 0, "100 s": 0, "100 s, diverging": 2,
                      "1e4 s, diverging": 2}, status
    grow_real = peak["100 s"] - peak["10 s"]
    grow_short = peak["1e4 s, diverging"] - peak["100 s"]
    print(f"peak RSS: {peak['warm-up']:.1f} MB after one 1 ms step; +{peak['10 s'] - peak['warm-up']:.1f}"
          f" MB for 10 s, +{grow_real:.1f} MB more for 100 s, +{grow_short:.1f} MB more for "
          f"1e4 s (diverging in its first chunk)")
    # A 100 s step's grid as lists was 13 MB (2 x 2e5 floats), a 1e4 s step's 1.3 GB; what
    # a step holds now is one chunk of 4096 substeps (~1 MB of rows) and the stroke window
    # of one period. 4 MB leaves room for the allocator's slack.
    assert grow_real < 4.0 and grow_short < 4.0


# ---------------------------------------------------------------------- in-process slave
def slave(params=None, start_time=0.0, initialise=True):
    """The FMU's slave class driven in-process (the resources are the repository: its
    dem_tables/); its log is ``messages(s)``."""
    import VibratingScreen
    s = VibratingScreen.VibratingScreen(instance_name="in-process", resources=str(ROOT))
    vr = {spec["name"]: i for i, spec in enumerate(VibratingScreen.INTERFACE)}
    s.vr = vr
    s.setup_experiment(start_time)
    s.enter_initialization_mode()
    for name, value in (params or {}).items():
        set_value(s, name, value)
    if initialise:
        s.exit_initialization_mode()
    return s


def set_value(s, name, value):
    import VibratingScreen
    spec = VibratingScreen.INTERFACE[s.vr[name]]
    setter = {"Real": s.set_real, "Integer": s.set_integer, "Boolean": s.set_boolean,
              "String": s.set_string}[spec["type"]]
    setter([s.vr[name]], [value])


def messages(s):
    return [m.msg for m in s.log_queue]


def refusal(s, call):
    """The error message the slave logged while ``call(s)`` ran, or None: a refused call
    logs with status error and returns (the FMU's loader then returns fmi2Error)."""
    from pythonfmu.enums import Fmi2Status
    n0 = len(s.log_queue)
    call(s)
    errors = [m.msg for m in s.log_queue[n0:] if m.status == Fmi2Status.error]
    return errors[-1] if errors else None


def outputs(s):
    return np.array([s._values[vr] for vr in s._out_vrs])


# ---------------------------------------------------------------------- 3: state as data
class _Evil:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (Path(self.marker), "the state ran code"))


def test_a_crafted_state_is_refused_and_runs_nothing(tmp_path):
    """fmi2DeSerializeFMUstate unpickled its bytes: a crafted pickle ran its code and
    returned fmi2OK. The bytes are JSON now, read as data and checked. Their refusal was
    fmi2Fatal (pythonfmu released the instance); it is fmi2Error now, and the instance goes
    on: it steps, and deserialises and sets a state of its own."""
    import pickle
    from fmpy.fmi1 import FMICallException
    marker = tmp_path / "ran"
    a = Instance("crafted", {"ore_mode": 0})
    assert a.step(1e-3) == 0
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    with pytest.raises(FMICallException) as info:
        a.fmu.deSerializeFMUstate(pickle.dumps(_Evil(str(marker))))
    assert not marker.exists()
    assert info.value.status == 3            # fmi2Error
    assert any("fmi2DeSerializeFMUstate refused" in m and "not a vibscreen-fmu-state" in m
               for _, m in a.messages), a.messages
    assert a.step(1e-3) == 0
    after_two = a.get(list(OUTPUT_NAMES))
    a.fmu.setFMUstate(a.fmu.deSerializeFMUstate(blob))         # back to the first step
    a.t = 1e-3
    assert a.step(1e-3) == 0
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), after_two)
    a.free()


def test_serialised_state_is_versioned_json_data():
    import VibratingScreen
    s = slave({"ore_mode": 2, "nonlinear": True})
    for k in range(300):
        assert s.do_step(k * 1e-3, 1e-3)
    state = s._get_fmu_state()
    blob = VibratingScreen.VibratingScreen._fmu_state_to_bytes(state)
    assert blob == VibratingScreen.VibratingScreen._fmu_state_to_bytes(state)   # size, then bytes
    data = json.loads(blob)
    assert (data["format"], data["version"], data["fmi_state"]) == \
        ("vibscreen-fmu-state", 1, "stepComplete")
    assert data["variables"] == [spec["name"] for spec in VibratingScreen.INTERFACE]
    assert data == json.loads(json.dumps(state))          # nothing but data in it
    again = VibratingScreen.VibratingScreen._fmu_state_from_bytes(blob)
    assert again == data
    print(f"serialised state after 300 steps (ore_mode 2, nonlinear): {len(blob)} bytes")


def _mutations():
    """(what, change to the decoded state, words the refusal must contain)."""
    def setter(path, value):
        def change(d):
            node = d
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        return change

    def drop(key):
        return lambda d: d.pop(key)
    import VibratingScreen
    index = {spec["name"]: i for i, spec in enumerate(VibratingScreen.INTERFACE)}
    return [
        ("format", setter(["format"], "pickle"), ["format", "vibscreen-fmu-state"]),
        ("version", setter(["version"], 2), ["version", "2"]),
        ("variables", setter(["variables", 0], "G"), ["variables", "another build"]),
        ("missing field", drop("stepper"), ["missing stepper"]),
        ("fmi_state", setter(["fmi_state"], "running"), ["fmi_state", "'running'"]),
        ("start_time", setter(["start_time"], math.nan), ["start_time", "finite"]),
        ("value type", setter(["values", 0], "1e6"), ["values[0] (F)", "a number"]),
        ("Integer type", setter(["values", index["ore_mode"]], 2.5), ["ore_mode", "integer"]),
        ("Boolean type", setter(["values", index["nonlinear"]], 1), ["nonlinear", "true or false"]),
        ("state length", setter(["stepper", "sim", "z"], [0.0] * 8),
         ["stepper.sim.z", "9 finite"]),
        ("state finite", setter(["stepper", "sim", "z", 0], math.inf),
         ["stepper.sim.z[0]", "finite"]),
        ("window index", setter(["stepper", "sim", "window", "lo"], 10 ** 6),
         ["stepper.sim.window.lo", "integer in"]),
        ("window order", setter(["stepper", "sim", "window", "phase", 0], 1e9),
         ["window.phase", "increasing"]),
        ("plan length", setter(["stepper", "plan"], [1e-3, 10 ** 9, ZEROS]),
         ["stepper.plan[1] (n)", "[1, 1024]"]),
        ("unknown field", setter(["stepper", "sim", "code"], "__import__('os')"),
         ["stepper.sim", "unknown code"]),
        ("holdup", setter(["stepper", "holdup_kg"], -1.0), ["holdup_kg", "[0.0, inf]"]),
        # a JSON integer beyond a double's range: float() raised OverflowError, which
        # escaped the check and made pythonfmu release the instance
        ("huge integer", setter(["values", 0], 10 ** 400),
         ["values[0] (F)", "401 digits", "a double's range"]),
    ]


@pytest.mark.parametrize("what,change,words", _mutations(), ids=[m[0] for m in _mutations()])
def test_a_malformed_state_is_refused_naming_its_field(what, change, words):
    import VibratingScreen
    from vibscreen.fmu_state import RefusedBytes
    s = slave({"ore_mode": 2})
    for k in range(50):
        assert s.do_step(k * 1e-3, 1e-3)
    data = json.loads(VibratingScreen.VibratingScreen._fmu_state_to_bytes(s._get_fmu_state()))
    change(data)
    blob = json.dumps(data).encode()
    refused = VibratingScreen.VibratingScreen._fmu_state_from_bytes(blob)
    assert isinstance(refused, RefusedBytes)     # not raised: pythonfmu would drop the instance
    text = refused.fmi2_refusal
    assert text.startswith("fmi2DeSerializeFMUstate refused the bytes: ")
    assert all(w in text for w in words), text
    # the same object handed to fmi2SetFMUstate is refused before anything changes
    before = outputs(s)
    text = refusal(s, lambda s: s._set_fmu_state(data))
    assert text.startswith("fmi2SetFMUstate refused, the FMU is as it was: StateRejected")
    assert all(w in text for w in words), text
    assert np.array_equal(outputs(s), before) and s.do_step(50e-3, 1e-3)


@pytest.mark.parametrize("blob", [b"", b"\xff\xfe", b"{", b"[1, 2]", b"null", b"1e999999",
                                  b"[" * 100000 + b"]" * 100000, b"\x80\x04K\x01."])
def test_bytes_that_are_not_json_are_refused(blob):
    import VibratingScreen
    from vibscreen.fmu_state import RefusedBytes
    refused = VibratingScreen.VibratingScreen._fmu_state_from_bytes(blob)
    assert isinstance(refused, RefusedBytes)
    assert refused.fmi2_refusal.startswith("fmi2DeSerializeFMUstate refused the bytes: ")
    # handed on to fmi2SetFMUstate (no loader in front: pythonfmu's win64 binary), refused
    s = slave({"ore_mode": 0})
    text = refusal(s, lambda s: s._set_fmu_state(refused))
    assert text.startswith("fmi2SetFMUstate refused, the FMU is as it was: StateRejected: "
                           "fmi2DeSerializeFMUstate refused the bytes: ")
    # ... and serialised, its bytes are refused again with its reason
    again = VibratingScreen.VibratingScreen._fmu_state_from_bytes(
        VibratingScreen.VibratingScreen._fmu_state_to_bytes(refused))
    assert isinstance(again, RefusedBytes)
    assert "these bytes serialise a refused state: fmi2DeSerializeFMUstate refused the " \
        "bytes: " in again.fmi2_refusal


# ---------------------------------------------------------------------- 8: call sequence
def test_do_step_after_terminate_is_refused_through_the_fmu():
    """doStep after fmi2Terminate returned fmi2OK and stepped on."""
    a = Instance("terminated", {"ore_mode": 0})
    assert a.step(1e-3) == 0
    a.fmu.terminate()
    assert a.step(1e-3) == 3                                    # fmi2Error
    assert any("fmi2DoStep is not allowed: the FMU is terminated" in m and "stepComplete" in m
               for s, m in a.messages if s == 3), a.messages
    a.fmu.freeInstance()


def _in_state(name):
    """A slave in the FMI state ``name``."""
    import VibratingScreen
    s = VibratingScreen.VibratingScreen(instance_name="seq", resources=str(ROOT))
    s.vr = {spec["name"]: i for i, spec in enumerate(VibratingScreen.INTERFACE)}
    if name != "instantiated":
        s.setup_experiment(0.0)
        s.enter_initialization_mode()
        set_value(s, "ore_mode", 0)
    if name in ("stepComplete", "terminated"):
        s.exit_initialization_mode()
        assert s.do_step(0.0, 1e-3)
    if name == "terminated":
        s.terminate()
    return s


_CALLS = {
    "fmi2SetupExperiment": lambda s: s.setup_experiment(0.0),
    "fmi2EnterInitializationMode": lambda s: s.enter_initialization_mode(),
    "fmi2ExitInitializationMode": lambda s: s.exit_initialization_mode(),
    "fmi2DoStep": lambda s: s.do_step(1e-3, 1e-3),
    "fmi2Terminate": lambda s: s.terminate(),
    "fmi2Set* (parameter)": lambda s: set_value(s, "K_ax", 2.1e6),
    "fmi2Set* (input)": lambda s: set_value(s, "F_y_ext", -100.0),
    "fmi2Get*": lambda s: s.get_real([s.vr["x"]]),
    # the loader reads the FMU's time through this valueReference before any status inquiry
    "a status inquiry (fmi2Get*Status)": lambda s: s.get_real([s._time_vr]),
    "fmi2GetFMUstate": lambda s: s._get_fmu_state(),
    "fmi2SetFMUstate": lambda s: s._set_fmu_state(s._get_fmu_state()),
}


@pytest.mark.parametrize("state", ["instantiated", "initializationMode", "stepComplete",
                                   "terminated"])
def test_every_call_is_legal_exactly_in_the_states_of_the_table(state):
    """The slave's one table of legal calls per FMI state (the Reference FMUs' pattern) is
    what it does: a legal call runs, any other is refused naming the call and the state
    (logged with status error, fmi2Error through the FMU's loader, the instance untouched)."""
    import VibratingScreen
    bit = VibratingScreen._STATE_OF_NAME[state]
    assert set(_CALLS) == set(VibratingScreen._ALLOWED)
    for call, run in _CALLS.items():
        s = _in_state(state)
        legal = bool(VibratingScreen._ALLOWED[call] & bit)
        refused = refusal(s, run) is not None
        assert refused != legal, (call, state)
        if refused:
            assert any(call in m and f"the FMU is {state}" in m for m in messages(s)), \
                (call, messages(s))


def test_fmu_state_with_a_nan_feed_held_sets_into_an_instance_with_other_parameters():
    """A state taken while a NaN feed was held: setting it into an instance with other
    parameters rebuilt the screen with the held feed and failed (fmi2Fatal)."""
    names = list(OUTPUT_NAMES) + ["ore_holdup"]
    a = Instance("nan-feed", {"ore_mode": 2})
    a.set({"feed_rate": 150.0})
    for _ in range(100):
        assert a.step(1e-3) == 0
    a.set({"feed_rate": math.nan})
    assert a.step(1e-3) == 2                                   # the bad feed is discarded
    blob = a.fmu.serializeFMUstate(a.fmu.getFMUstate())
    b = Instance("other", {"ore_mode": 0, "K_ax": 3e6})
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    b.t = a.t
    assert np.array_equal(a.get(names), b.get(names))
    for inst in (a, b):
        inst.set({"feed_rate": 150.0})
    for _ in range(50):
        assert a.step(1e-3) == 0 and b.step(1e-3) == 0
    assert np.array_equal(a.get(names), b.get(names))
    a.free()
    b.free()


# ---------------------------------------------------------------------- 5: the start
def _init_error(params, start_time=0.0):
    """The message that refuses initialisation (in-process), or None if it is accepted."""
    s = slave(params, start_time=start_time, initialise=False)
    text = refusal(s, lambda s: s.exit_initialization_mode())
    if text is not None:
        return text
    assert np.all(np.isfinite(outputs(s))), params
    return None


def _write_table(folder, force_n=None, metadata=None):
    """A small synthetic DEM table (4 periods of a 100 kg weight on the slice), or with
    every force ``force_n``; ``metadata`` replaces metadata.json's content afterwards."""
    from vibscreen.dem_table import write_table
    f_hz, spp, periods = 15.75, 32, 4
    n = spp * periods
    h = 1.0 / f_hz / spp
    t = [(k + 0.5) * h for k in range(n)]
    fy = [-100 * 9.81 if force_n is None else force_n] * n
    meta = dict(dem_scale=12.0, loop=dict(n_periods=periods),
                excitation=dict(frequency_hz=f_hz, exciter_angle_at_t0_rad=0.0))
    path = write_table(folder, t, [0.0] * n, fy, [0.0] * n, [100.0] * n, meta)
    if metadata is not None:
        (path / "metadata.json").write_text(json.dumps(metadata))
    return path


def test_an_absurd_start_is_refused_naming_what_sets_it(tmp_path):
    """F = 1e300 (or C_ay, K_ax 1e300, a table of 1e299 forces) initialised with fmi2OK and
    x = 2.7e289 m, then every step was discarded. 1e300 is outside the declared ranges now;
    within them, the start state gets the checks of every step's end (on the supports,
    finite outputs), and the message names the parameter that sets it and its limit."""
    text = _init_error({"F": 1e13})
    # the default Case 2 screen carries the unsimulated classes' mass (docs/fmu.md)
    assert "parameter F = 10000000000000.0 is invalid: expected at most 3.26e+08 N" in text, text
    assert "or start_steady = false" in text
    assert _init_error({"F": 1e13, "start_steady": False}) is None       # at rest: on them
    assert _init_error({"F": 3.0e8}) is None
    # a machine 1e8 slices wide fed as the production run per slice: the feed is beyond
    # feed_rate's declared range (ten times the heaviest run's), so no holdup can come of it
    text = _init_error({"dem_scale": 1e8, "feed_rate": 1e8 / 12.0 * 12.0 * 78.231 / 3.6})
    assert "input feed_rate = 2173083333.333333 is invalid: expected a finite number in " \
           "[0, 3911.55] kg/s (the feed held at initialisation" in text, text
    huge = _write_table(tmp_path / "huge", force_n=1e299)
    text = _init_error({"ore_mode": 2, "dem_table": str(huge)})
    assert "parameter dem_scale = 12.0 is invalid" in text and str(huge) in text, text
    for name in ("F", "C_ay", "K_ax"):
        text = _init_error({name: 1e300})
        assert f"parameter {name} = 1e+300 is invalid: expected a finite number in [" in text


@pytest.mark.parametrize("t0", [math.nan, math.inf, -math.inf])
def test_a_non_finite_start_time_is_refused(t0):
    """setupExperiment with a NaN or infinite start time initialised with NaN outputs."""
    import VibratingScreen
    s = VibratingScreen.VibratingScreen(instance_name="t0", resources=str(ROOT))
    text = refusal(s, lambda s: s.setup_experiment(t0))
    assert f"startTime = {t0!r} s is invalid: expected a finite time" in text
    assert s._start_time == 0.0


def test_a_start_time_no_step_can_leave_is_refused():
    text = _init_error({}, start_time=1e300)
    assert "startTime = 1e+300 s is invalid: expected a time at which a step of h_max" in text
    assert _init_error({"ore_mode": 0}, start_time=30 * DAY) is None


def test_an_absurd_start_through_the_fmu():
    from fmpy.fmi1 import FMICallException
    a = Instance("absurd", initialise=False)
    with pytest.raises(FMICallException):
        a.initialise({"F": 1e300})
    assert any("parameter F = 1e+300 is invalid" in m for s, m in a.messages if s == 3)
    b = Instance("nan-start", initialise=False)
    with pytest.raises(FMICallException):
        b.fmu.setupExperiment(startTime=math.nan)
    assert any("startTime = nan s is invalid" in m for s, m in b.messages if s == 3)


# ---------------------------------------------------------------------- 6: messages
@pytest.mark.parametrize("params,words", [
    ({"h_em": 1e300}, ["parameter h_em = 1e+300", "[-1e+07, 1e+07] m"]),
    ({"f": 1e300}, ["parameter f = 1e+300", "[0.001, 1e+08] Hz"]),
    ({"a_em": 1e300}, ["parameter a_em = 1e+300"]),
    ({"b_em": 1e300}, ["parameter b_em = 1e+300"]),
    ({"a_ore": 1e300, "ore_mode": 1}, ["parameter a_ore = 1e+300"]),
    ({"h_ore": 1e300, "ore_mode": 1}, ["parameter h_ore = 1e+300"]),
    ({"K_ay": 1e300}, ["parameter K_ay = 1e+300", "[1, 1e+13] N/m"]),
    ({"F": 0.0, "exciter": 1}, ["parameter m_e = 0.0", "F = 0.0 N", "F / (2 pi f)^2"]),
    ({"b_em": -3.896}, ["a_em + b_em = -1.842", "a_em = 2.054 m", "b_em = -3.896 m",
                        "at least 1e-06 m"]),
])
def test_messages_name_the_variable_its_value_and_what_is_expected(params, words):
    """These gave OverflowError (h_em, f, a_em, b_em, a_ore, h_ore = 1e300), LinAlgError
    (K_ay), 'm_e = 0.0' (F = 0) and 'a + b' (b_em = -3.896)."""
    text = _init_error(params)
    assert text is not None and all(w in text for w in words), text


def test_f_zero_excitation_is_a_screen_at_rest():
    """F = 0 with the constant-speed exciter is no excitation (declared min 0), not an
    unbalance error."""
    assert _init_error({"F": 0.0, "ore_mode": 0}) is None


@pytest.mark.parametrize("metadata,words", [
    ([1, 2, 3], ["metadata.json", "is a JSON list", "expected an object"]),
    ({"format": "vibscreen-dem-force-table", "format_version": 1, "units": [], "excitation": {},
      "dem_scale": 12, "loop": {}}, ["metadata.json", "'units' is a JSON list"]),
    ({"format": "vibscreen-dem-force-table", "format_version": 1, "units": {},
      "excitation": "15.75 Hz", "dem_scale": 12, "loop": {}}, ["'excitation' is a JSON str"]),
])
def test_a_malformed_table_is_named_by_its_file(tmp_path, metadata, words):
    """A table folder whose metadata.json is a list gave AttributeError."""
    folder = _write_table(tmp_path / "bad", metadata=metadata)
    text = _init_error({"ore_mode": 2, "dem_table": str(folder)})
    assert f"parameter dem_table = {str(folder)!r} is invalid" in text, text
    assert all(w in text for w in words), text


# ---------------------------------------------------------------------- 7: declared ranges
def _real_parameters():
    import VibratingScreen
    return [s for s in VibratingScreen.INTERFACE
            if s["causality"] == "parameter" and s["type"] == "Real"]


def _where_it_acts(name):
    """Start values under which the parameter is used (Case 1 ore, exciter 1's unbalance,
    the DEM table's scale)."""
    if name in ("M_ore", "I_ore", "a_ore", "h_ore"):
        return {"ore_mode": 1}
    if name == "m_e":
        return {"exciter": 1}
    return {}


def test_declared_ranges_are_what_is_accepted():
    """f, alpha, M_em, I_em, K_*, M_ore, dem_scale and h_max declared min 0 and refused 0;
    alpha = pi and beta = +-pi/2 were declared and refused. Every bound is inclusive now,
    as FMI 2 declares them: the range check takes each bound and refuses the next double
    beyond it; initialisation at a bound (the other parameters at their start values) is
    accepted, or refused by a combination check, never by the variable's own range."""
    from vibscreen.fmi_variables import problem
    for spec in _real_parameters():
        name, lo, hi = spec["name"], spec["min"], spec["max"]
        assert not spec["min_open"] and not spec["max_open"], name
        assert lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi), name
        for bound, beyond in ((lo, math.nextafter(lo, -math.inf)),
                              (hi, math.nextafter(hi, math.inf))):
            assert problem(spec, bound) is None, (name, bound)
            assert f"parameter {name} = {beyond!r} is invalid" in problem(spec, beyond)
            text = _init_error({**_where_it_acts(name), name: bound})
            assert text is None or "expected a finite number in [" not in text, (name, text)


def test_model_description_declares_the_ranges():
    import zipfile
    from xml.etree import ElementTree as ET
    from fmu_support import built_fmu
    root = ET.fromstring(zipfile.ZipFile(built_fmu()).read("modelDescription.xml"))
    declared = {sv.get("name"): sv[0] for sv in root.find("ModelVariables")}
    for spec in _real_parameters():
        typed = declared[spec["name"]]
        assert (float(typed.get("min")), float(typed.get("max"))) == (spec["min"], spec["max"])
    assert declared["ore_mode"].get("start") == "2"


def test_docs_variable_table_is_the_interface():
    """docs/fmu.md's variable table is what build_fmu.py --interface-md prints (ranges,
    start values: it said ore_mode starts at 1 after the default became 2)."""
    sys.path.insert(0, str(ROOT))
    import build_fmu
    table = build_fmu.interface_markdown()
    docs = (ROOT / "docs" / "fmu.md").read_text()
    assert table in docs


# ---------------------------------------------------------------------- fuzz
_BASES = {
    # the default: Case 2 on the production table, linear, constant speed
    "default": {},
    # Case 1, nonlinear, the unbalanced-mass exciter on its speed input
    "case1-nonlinear-exciter1": {"ore_mode": 1, "nonlinear": True, "exciter": 1,
                                 "exciter_speed": 99.0},
}
_REAL_WALK = (math.nan, math.inf, -math.inf, 0.0, -1.0, 1e300)
_INPUT_WALK = (math.nan, math.inf, -math.inf, 1e30)


def _names(text, name):
    import re
    return re.search(rf"(?<![\w.]){re.escape(name)}(?![\w])", text) is not None


def _walk_values(spec, bad_table):
    kind = spec["type"]
    if kind == "Real":
        return _REAL_WALK
    if kind == "Integer":
        return (0, -1, 2 ** 31 - 1)
    if kind == "String":
        return ("", "no_such_table", str(bad_table))
    return ()                                   # a Boolean has no value to refuse


def _verdict(base, name, value, *, is_input):
    """("refused" or "taken", None) if the FMU refused the value naming the variable, or
    took it with finite outputs; else (.., what went wrong)."""
    params = {k: v for k, v in base.items() if k != "exciter_speed"}
    s = slave(params if is_input else {**params, name: value}, initialise=False)
    if "exciter_speed" in base:
        set_value(s, "exciter_speed", base["exciter_speed"])
    text = refusal(s, lambda s: s.exit_initialization_mode())
    if text is not None:
        return "refused", None if _names(text, name) else f"refused without naming it: {text[:300]}"
    if not np.all(np.isfinite(outputs(s))):
        return "taken", "initialised with non-finite outputs"
    if is_input:
        set_value(s, name, value)
    if s.do_step(0.0, 1e-3):
        return "taken", None if np.all(np.isfinite(outputs(s))) else "stepped to non-finite outputs"
    text = messages(s)[-1]
    return "refused", None if _names(text, name) else f"step discarded without naming it: {text[:300]}"


@pytest.mark.parametrize("base", sorted(_BASES))
def test_fuzz_every_parameter_and_input(base, tmp_path):
    """Every parameter through NaN, +-inf, 0, -1 and 1e300 (Integers through 0, -1 and
    2^31 - 1, the table name through empty, unknown and a malformed folder), every input
    through NaN, +-inf and 1e30, each alone on the base configuration, driven in-process
    through the slave: refused with the variable named, or taken with finite outputs
    (initialisation, then one 1 ms step, which may be discarded naming the variable)."""
    import time
    import VibratingScreen
    bad_table = _write_table(tmp_path / "bad", metadata=[1, 2])
    assert _verdict(_BASES[base], "F_x_ext", 0.0, is_input=True) == ("taken", None)
    started = time.perf_counter()
    failures, outcome = [], {"refused": 0, "taken": 0}
    for spec in VibratingScreen.INTERFACE:
        if spec["causality"] == "output":
            continue
        is_input = spec["causality"] == "input"
        for value in (_INPUT_WALK if is_input else _walk_values(spec, bad_table)):
            what, problem = _verdict(_BASES[base], spec["name"], value, is_input=is_input)
            outcome[what] += 1
            if problem is not None:
                failures.append(f"{spec['name']} = {value!r}: {problem}")
    assert not failures, "\n".join(failures)
    print(f"fuzz on {base}: {sum(outcome.values())} cases, {outcome['refused']} refused naming "
          f"the variable, {outcome['taken']} taken with finite outputs "
          f"({time.perf_counter() - started:.1f} s)")


@pytest.mark.parametrize("start,inputs,name,status", [
    ({"F": 1e300}, {}, "F", "error"),
    ({"K_ay": math.nan}, {}, "K_ay", "error"),
    ({"ore_mode": 7}, {}, "ore_mode", "error"),
    ({"dem_table": "no_such_table"}, {}, "dem_table", "error"),
    ({}, {"F_x_ext": math.nan}, "F_x_ext", "discard"),
    ({}, {"feed_rate": -math.inf}, "feed_rate", "discard"),
    ({"exciter": 1, "ore_mode": 1}, {"exciter_speed": 1e30}, "exciter_speed", "discard"),
])
def test_fuzz_sample_through_the_fmu(start, inputs, name, status):
    """A sample of the walk through the built FMU: the status an importer gets and the
    message its logger receives."""
    from fmpy.fmi1 import FMICallException
    a = Instance("fuzz", initialise=False)
    if status == "error":
        with pytest.raises(FMICallException) as info:
            a.initialise(start)
        assert info.value.status == 3
    else:
        a.initialise(start)
        a.set(inputs)
        assert a.step(1e-3) == 2
    errors = [m for s, m in a.messages if s == {"error": 3, "discard": 2}[status]]
    assert errors and _names(errors[0], name), a.messages


@pytest.mark.parametrize("path,value,error", [
    (("sim", "exciter"), [1.0, 2.0], "ValueError"),
    # finite, so it passes the layout check; the restore finds it off the supports
    (("sim", "z", 0), 1e300, "DivergenceError"),
], ids=["exciter state length", "diverged state"])
def test_a_state_whose_restore_fails_leaves_the_fmu_as_it_was(path, value, error):
    """A state that passes the layout check but not the restore (an exciter state of the
    wrong length for this exciter; a displacement of 1e300 m, which the restore raised a
    DivergenceError on and which left every later step refused) changes nothing: the FMU
    goes on as a twin that never saw it, bitwise."""
    s, twin = slave({"ore_mode": 0}), slave({"ore_mode": 0})

    def step(k):
        for fmu in (s, twin):     # an input changing every step: each step taken alone
            set_value(fmu, "F_y_ext", 100.0 * (k % 3))
            assert fmu.do_step(k * 1e-3, 1e-3)
    for k in range(40):
        step(k)
        if k == 19:
            data = json.loads(json.dumps(s._get_fmu_state()))     # a state 20 steps back
    node = data["stepper"]
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    text = refusal(s, lambda s: s._set_fmu_state(data))
    assert text.startswith(f"fmi2SetFMUstate refused, the FMU is as it was: {error}"), text
    for k in range(40, 100):
        step(k)
    assert np.array_equal(outputs(s), outputs(twin))


def test_classes_without_their_own_outputs_are_said(tmp_path):
    """A table whose runs simulated a class the FMU has no per-class outputs for: said at
    initialisation, not left at 0 without a word."""
    import json
    import shutil as sh
    from vibscreen.interface import build_stepper, parameter_defaults
    src = Path(__file__).resolve().parents[1] / "dem_tables" / "production_19mm"
    dst = tmp_path / "other_classes"
    sh.copytree(src, dst)
    meta = json.loads((dst / "metadata.json").read_text())
    # the 19 mm class called 18 mm throughout: the feed, the run's classes, the partition
    def rename(d):
        return 18.0 if d == 19.0 else d
    run = meta["run"]
    run["size_classes_mm"] = [rename(d) for d in run["size_classes_mm"]]
    feed = run["config_values"]["feed"]
    feed["diameters_mm"] = [rename(d) for d in feed["diameters_mm"]]
    for group in (meta["partition"]["classes"], meta["partition"]["mass_balance"]["classes"]):
        for c in group:
            c["diameter_mm"] = rename(c["diameter_mm"])
    (dst / "metadata.json").write_text(json.dumps(meta))
    _, warnings = build_stepper({**parameter_defaults(), "dem_table": str(dst)})
    assert any("size classes 18 mm have no per-class outputs" in w for w in warnings), warnings
    _, warnings = build_stepper(parameter_defaults())
    assert not any("per-class outputs" in w for w in warnings)
