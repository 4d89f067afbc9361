"""FMI 2.0's status rules as hosts rely on them, through the built FMU (issue 24): a discarded
step can be retried, a refused call returns fmi2Error with its message and leaves the
instance usable, every input accepts exactly its declared range, a state is set whole or
not at all, the start time does not change the motion, and the host's folder cannot
replace a shipped table. Each test drives the FMU through fmpy's FMU2Slave (fmu_support's
Instance), libcosim, or a subprocess, and asserts the status and the words of the message."""
from __future__ import annotations

import ctypes
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from fmu_support import ROOT, Instance, built_fmu, simulate, unzipped_fmu

sys.path.insert(0, str(ROOT / "fmu_src"))
from vibscreen import dem_catalogue, dem_table, fmu_state  # noqa: E402
from vibscreen.interface import FEED_RATE_MAX_KG_S, INPUTS, INTERFACE  # noqa: E402
from vibscreen.products import FamilyHoldup  # noqa: E402
from vibscreen.simulation import OUTPUT_NAMES  # noqa: E402

OK, WARNING, DISCARD, ERROR, FATAL = range(5)
STATE = ["x", "y", "theta", "v_x", "v_y", "v_theta", "A.x", "A.y", "B.x", "B.y"]
SPEC = {v["name"]: v for v in INTERFACE}


def _terminated(inst) -> bool:
    from fmpy.fmi2 import fmi2Terminated
    return bool(inst.fmu.getBooleanStatus(fmi2Terminated))


def _messages(inst, status, since=0):
    return [m for s, m in inst.messages[since:] if s == status]


# ---------------------------------------------------------------------- retry after a Discard
def test_a_discarded_step_can_be_retried_and_only_an_unchanged_retry_asks_to_terminate():
    """pythonfmu set fmi2Terminated on every Discard and kept it after a retry that
    succeeded, so fmpy's loop stopped. Now: a Discard leaves fmi2Terminated false; a retry
    with a corrected input goes on, bitwise as a twin that never saw the bad input; only the
    same step retried unchanged (it must fail again: the FMU is deterministic) asks to
    terminate, and the next good step clears it."""
    a, twin = Instance("retry", {"ore_mode": 1}), Instance("twin", {"ore_mode": 1})
    for _ in range(20):
        assert a.step(1e-3) == 0 and twin.step(1e-3) == 0
    a.set({"F_y_ext": math.nan})
    assert a.step(1e-3) == DISCARD
    assert "input F_y_ext = nan is invalid" in _messages(a, DISCARD)[-1]
    assert not _terminated(a)
    a.set({"F_y_ext": math.nan})                     # the same value again: unchanged
    assert a.step(1e-3) == DISCARD and _terminated(a)
    a.set({"F_y_ext": 0.0})
    assert a.step(1e-3) == 0 and not _terminated(a)
    assert twin.step(1e-3) == 0
    for _ in range(30):
        assert a.step(1e-3) == 0 and twin.step(1e-3) == 0
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), twin.get(list(OUTPUT_NAMES)))
    a.free()
    twin.free()


def test_a_master_that_halves_its_step_after_a_discard_goes_on():
    """A small master: after a Discard it halves its step and tries again from the same
    point. An exciter 7500 times the reference one defeats the nonlinear model's Newton
    iterations on a 0.1 s step; the master halves until a step is taken, and what it gets is
    bitwise what an instance that took that step first gets: the discarded attempts left
    no trace, and the FMU never asked to terminate."""
    params = dict(nonlinear=True, F=1e10, h_max=0.1, ore_mode=0, start_steady=False)
    a = Instance("halving", params)
    H, statuses = 0.1, []
    while True:
        status = a.step(H)
        statuses.append(status)
        assert not _terminated(a), statuses
        if status == OK:
            break
        assert status == DISCARD and H > 1e-9, (statuses, a.messages[-1:])
        H /= 2
    assert statuses[0] == DISCARD and len(statuses) >= 2
    assert any("Newton iterations did not converge" in m for m in _messages(a, DISCARD))
    fresh = Instance("fresh", params)
    assert fresh.step(H) == OK
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), fresh.get(list(OUTPUT_NAMES)))
    print(f"halving master: {len(statuses) - 1} discarded attempts, then a step of {H:g} s")
    a.free()
    fresh.free()


def test_fmpy_simulate_stops_at_a_persistent_discard_instead_of_looping():
    """fmpy's simulate_fmu retries a discarded step while the FMU does not ask to
    terminate; an input that stays NaN fails the retry unchanged, the FMU then asks to
    terminate and the run ends at the last good step (it would otherwise loop forever)."""
    inputs = np.array([(0.0, 0.0), (0.05, 0.0), (0.05, math.nan), (1.0, math.nan)],
                      dtype=[("time", float), ("F_y_ext", float)])
    res = simulate({"ore_mode": 1}, stop_time=1.0, input=inputs)
    assert res["time"][-1] == pytest.approx(0.05, abs=1e-9)
    assert np.all(np.isfinite(res["x"]))


def test_calls_in_the_wrong_state_return_error_with_their_message_and_keep_the_instance():
    """FMI 2.0 says fmi2Error for a call out of sequence; it was fmi2Discard (doStep) or
    fmi2Fatal (an exception, after which pythonfmu released the instance). The instance
    stays usable: after the refused calls it steps on."""
    from fmpy.fmi1 import FMICallException
    a = Instance("sequence", {"ore_mode": 0})
    for call, words in ((lambda: a.fmu.exitInitializationMode(),
                         "fmi2ExitInitializationMode is not allowed: the FMU is stepComplete"),
                        (lambda: a.fmu.setupExperiment(startTime=0.0),
                         "fmi2SetupExperiment is not allowed"),
                        (lambda: a.set({"K_ax": 3e6}), "parameter K_ax is fixed")):
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == ERROR
        assert words in _messages(a, ERROR)[-1]
    assert a.step(1e-3) == OK
    a.fmu.terminate()
    assert a.step(1e-3) == ERROR
    assert "fmi2DoStep is not allowed: the FMU is terminated" in _messages(a, ERROR)[-1]
    a.fmu.freeInstance()


def test_an_invalid_parameter_is_fmi2error_and_the_instance_can_be_reset():
    """An initialisation failure was fmi2Fatal (pythonfmu's exception path); now fmi2Error
    with the message, and fmi2Reset gives an instance that initialises with good values."""
    from fmpy.fmi1 import FMICallException
    a = Instance("reset", initialise=False)
    with pytest.raises(FMICallException) as info:
        a.initialise({"K_ay": -1.0})
    assert info.value.status == ERROR
    assert "parameter K_ay = -1.0 is invalid: expected a finite number in [1, 1e+13] N/m" in \
        _messages(a, ERROR)[-1]
    a.fmu.reset()
    a.initialise({"ore_mode": 1})
    assert a.step(1e-3) == OK
    a.free()


def test_libcosim_retries_a_discarded_step_after_the_input_is_corrected():
    """Under libcosim (DNV's C++ importer): an input set to NaN by an override manipulator
    fails the step (libcosim's step returns false), the input set back, the same step
    succeeds and the run equals one that never saw the NaN, bitwise."""
    script = ROOT / "tests" / "libcosim_retry.py"
    run = subprocess.run([sys.executable, str(script), str(built_fmu())], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["bad_step"] is False and out["retried"] == [True] * 3
    assert out["time_ns"] == out["twin_time_ns"] == 8_000_000
    assert out["state"] == out["twin_state"]


# ---------------------------------------------------------------------- inputs: declared ranges
def test_every_input_declares_the_range_it_accepts():
    root = ET.fromstring(zipfile.ZipFile(built_fmu()).read("modelDescription.xml"))
    declared = {sv.get("name"): sv[0] for sv in root.find("ModelVariables")}
    for name in INPUTS:
        lo, hi = SPEC[name]["min"], SPEC[name]["max"]
        assert math.isfinite(lo) and math.isfinite(hi), name
        assert (float(declared[name].get("min")), float(declared[name].get("max"))) == (lo, hi)
    # ten times the default family's heaviest run (150 % of the production feed)
    heaviest = max(m.feed_kg_s / m.simulated_share for m in
                   dem_catalogue.load_family(dem_catalogue.DEFAULT_TABLE_NAME, 12.0).members)
    assert FEED_RATE_MAX_KG_S == pytest.approx(10.0 * heaviest, rel=1e-6)


@pytest.mark.parametrize("name", INPUTS)
def test_a_value_beyond_an_inputs_range_is_discarded_naming_it(name):
    lo, hi = SPEC[name]["min"], SPEC[name]["max"]
    a = Instance(f"range-{name}", {"ore_mode": 2, "exciter": 0})
    assert a.step(1e-3) == OK
    before = a.get(list(OUTPUT_NAMES))
    for beyond in (math.nextafter(hi, math.inf), math.nextafter(lo, -math.inf), math.nan):
        a.set({name: beyond})
        assert a.step(1e-3) == DISCARD, (name, beyond)
        text = _messages(a, DISCARD)[-1]
        assert f"input {name} = {beyond!r} is invalid: expected a finite number in [" in text
        assert np.array_equal(a.get(list(OUTPUT_NAMES)), before)
    a.set({name: SPEC[name]["start"]})
    assert a.step(1e-3) == OK
    a.free()


def test_no_single_step_in_range_poisons_the_run():
    """feed_rate = 1e30 for one step was taken (the holdup became 7.8e26 kg) and every later
    step was discarded. 1e30 is beyond the range now; and a step at the ends of every
    input's range, even 100 s long at the largest feed, leaves an FMU that steps on with
    good inputs (a step that diverges is discarded and the state kept)."""
    a = Instance("poison", {"ore_mode": 2})
    a.set({"feed_rate": 1e30})
    assert a.step(1e-3) == DISCARD
    assert "input feed_rate = 1e+30 is invalid" in _messages(a, DISCARD)[-1]
    a.set({"feed_rate": SPEC["feed_rate"]["start"]})
    assert a.step(1e-3) == OK
    for name in INPUTS:
        for extreme in (SPEC[name]["min"], SPEC[name]["max"]):
            a.set({name: extreme})
            status = a.step(100.0 if name == "feed_rate" else 1e-3)
            assert status in (OK, DISCARD), (name, extreme, status)
            a.set({name: SPEC[name]["start"]})
            for _ in range(3):
                assert a.step(1e-3) == OK, (name, extreme, a.messages[-1])
    holdup = a.get(["ore_holdup"])[0]
    # the holdup relaxes toward the steady holdup of the feed held, never past it: the
    # largest feed's bounds every holdup the inputs in range can reach (the rest of the
    # sequence adds at most a few kg in its millisecond steps)
    law = FamilyHoldup(dem_catalogue.load_family(dem_catalogue.DEFAULT_TABLE_NAME, 12.0))
    bound_kg = law.steady_mass_kg(law.simulated_share * FEED_RATE_MAX_KG_S)
    assert math.isfinite(holdup) and holdup <= bound_kg
    print(f"after every input at both ends of its range: holdup {holdup:.0f} kg "
          f"(bound {bound_kg:.0f} kg)")
    a.free()


# ---------------------------------------------------------------------- status inquiries
def test_the_last_successful_time_is_the_fmus_own():
    """pythonfmu's fmi2LastSuccessfulTime was computed from doStep's arguments: NaN before a
    step, left at the last step's end by fmi2SetFMUstate, and the asked-for communication
    point of a step refused for not starting at the FMU's time (fmi2Discard then, fmi2Error
    since 25 December 2026). The loader now reads the FMU's own time."""
    from fmpy.fmi2 import fmi2LastSuccessfulTime
    a = Instance("lst", {"ore_mode": 0}, start_time=2.5)

    def last():
        return a.fmu.getRealStatus(fmi2LastSuccessfulTime)

    assert last() == 2.5                                    # initialised, no step yet
    state = a.fmu.getFMUstate()
    for _ in range(4):
        assert a.step(1e-3) == OK
    assert last() == pytest.approx(2.504, abs=1e-12)
    a.t = 3.0                                               # not where the FMU is
    assert a.step(1e-3) == ERROR
    assert last() == pytest.approx(2.504, abs=1e-12)
    a.fmu.setFMUstate(state)
    assert last() == 2.5
    a.t = 2.5
    assert a.step(1e-3) == OK and last() == pytest.approx(2.501, abs=1e-12)
    a.free()


def test_a_status_the_fmu_cannot_give_is_discard_and_a_null_value_is_error():
    """FMI 2.0 (2.1.3): fmi2Discard is returned if the slave cannot give the status asked
    for; fmi2GetStatus was fmi2Error (pythonfmu), fmi2GetBooleanStatus of another kind
    fmi2Error (the loader)."""
    from fmpy.fmi2 import (fmi2DoStepStatus, fmi2LastSuccessfulTime, fmi2PendingStatus,
                           fmi2Status, fmi2Terminated)
    a = Instance("inquiry", {"ore_mode": 0})
    assert a.step(1e-3) == OK
    lib = a.fmu.dll
    value = {"fmi2GetStatus": fmi2Status(), "fmi2GetRealStatus": ctypes.c_double(),
             "fmi2GetIntegerStatus": ctypes.c_int(), "fmi2GetBooleanStatus": ctypes.c_int(),
             "fmi2GetStringStatus": ctypes.c_char_p()}
    answered = {"fmi2GetRealStatus": fmi2LastSuccessfulTime,
                "fmi2GetBooleanStatus": fmi2Terminated}
    for call, v in value.items():
        f = getattr(lib, call)
        f.restype = ctypes.c_int
        for kind in (fmi2DoStepStatus, fmi2PendingStatus, fmi2LastSuccessfulTime,
                     fmi2Terminated):
            n0 = len(a.messages)
            status = f(a.fmu.component, kind, ctypes.byref(v))
            if kind == answered.get(call):
                assert status == OK, (call, kind)
            else:
                assert status == DISCARD, (call, kind, status)
                assert f"{call}: status kind {kind} (" in _messages(a, DISCARD, n0)[-1]
        n0 = len(a.messages)
        assert f(a.fmu.component, answered.get(call, fmi2DoStepStatus), None) == ERROR
        assert f"{call}: the value pointer is NULL" in _messages(a, ERROR, n0)[-1]
        for kind in (-1, 4, 42):                            # not a status kind: illegal
            n0 = len(a.messages)
            assert f(a.fmu.component, kind, ctypes.byref(v)) == ERROR
            assert f"{call}: status kind {kind} is not an fmi2StatusKind" in \
                _messages(a, ERROR, n0)[-1]
    assert a.step(1e-3) == OK                               # the instance goes on
    a.free()


def test_status_inquiries_are_refused_before_initialisation():
    """FMI 2.0's state machine (section 4.2.4; the Reference FMUs' MASK_fmi2GetStatus) has
    status inquiries in stepComplete and terminated only. Before initialisation the FMU
    has no step to report on: every inquiry, of any kind, is fmi2Error naming the state,
    and the instance initialises and steps as one never asked."""
    from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Status, fmi2Terminated
    a = Instance("early", {"ore_mode": 0}, initialise=False)
    lib = a.fmu.dll
    value = {"fmi2GetStatus": fmi2Status(), "fmi2GetRealStatus": ctypes.c_double(),
             "fmi2GetIntegerStatus": ctypes.c_int(), "fmi2GetBooleanStatus": ctypes.c_int(),
             "fmi2GetStringStatus": ctypes.c_char_p()}

    def refused_in(state):
        for call, v in value.items():
            f = getattr(lib, call)
            f.restype = ctypes.c_int
            for kind in (fmi2LastSuccessfulTime, fmi2Terminated, 42):
                n0 = len(a.messages)
                assert f(a.fmu.component, kind, ctypes.byref(v)) == ERROR, (state, call, kind)
                said = _messages(a, ERROR, n0)
                assert len(said) == 1 and f"the FMU is {state}" in said[0], (call, said)
                assert "legal in stepComplete, terminated" in said[0]

    refused_in("instantiated")
    a.fmu.setupExperiment(startTime=0.5)
    a.fmu.enterInitializationMode()
    refused_in("initializationMode")
    a.fmu.exitInitializationMode()
    a.t = 0.5
    assert a.fmu.getRealStatus(fmi2LastSuccessfulTime) == 0.5
    assert not _terminated(a)
    assert a.step(1e-3) == OK
    assert a.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.501, abs=1e-12)
    a.fmu.terminate()
    assert a.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(0.501, abs=1e-12)
    a.fmu.freeInstance()


def test_a_state_given_for_reuse_is_overwritten_or_left_whole():
    """FMI lets a host pass a state to be overwritten (non-NULL *FMUstate). pythonfmu made
    a new one and dropped the given one (the loader now frees it); bytes that are refused
    leave the given state as it was, still a state of the FMU."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2FMUstate
    a, twin = Instance("reuse", {"ore_mode": 1}), Instance("twin", {"ore_mode": 1})
    lib = a.fmu.dll
    for f in (lib.fmi2GetFMUstate, lib.fmi2DeSerializeFMUstate):
        f.restype = ctypes.c_int
    state = fmi2FMUstate()
    assert lib.fmi2GetFMUstate(a.fmu.component, ctypes.byref(state)) == OK   # at 0 s
    for _ in range(10):
        assert a.step(1e-3) == OK and twin.step(1e-3) == OK
    first = state.value
    assert lib.fmi2GetFMUstate(a.fmu.component, ctypes.byref(state)) == OK   # reused: 10 ms
    blob = b"not a state"
    given = state.value
    assert lib.fmi2DeSerializeFMUstate(a.fmu.component, blob, len(blob),
                                       ctypes.byref(state)) == ERROR
    assert state.value == given                             # the host's state, untouched
    for _ in range(5):
        assert a.step(1e-3) == OK
    a.fmu.setFMUstate(state)                                # back to 10 ms
    a.t = 10e-3
    for _ in range(5):
        assert a.step(1e-3) == OK and twin.step(1e-3) == OK
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), twin.get(list(OUTPUT_NAMES)))
    assert first is not None
    a.fmu.freeFMUstate(state)
    a.free()
    twin.free()


def test_a_freed_state_is_null_and_a_bad_state_argument_is_error():
    """FMI 2.0 (2.1.8): fmi2FreeFMUstate returns a null pointer and ignores one; pythonfmu
    left the pointer set, so a host that got a state again into the same variable had it
    freed twice. A NULL state or size was a Python SystemError (fmi2Fatal, the instance
    released) or a crash, and fmi2SerializeFMUstate copied as many bytes as the host said.
    Each is now fmi2Error naming the argument, and the instance goes on."""
    from fmpy.fmi2 import fmi2FMUstate
    a, twin = Instance("free", {"ore_mode": 1}), Instance("twin", {"ore_mode": 1})
    lib, c = a.fmu.dll, a.fmu.component
    for name in ("fmi2GetFMUstate", "fmi2FreeFMUstate", "fmi2SetFMUstate",
                 "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate"):
        getattr(lib, name).restype = ctypes.c_int
    state = fmi2FMUstate()
    for _ in range(3):                          # get, free, get into the same variable
        assert lib.fmi2GetFMUstate(c, ctypes.byref(state)) == OK and state.value
        assert lib.fmi2FreeFMUstate(c, ctypes.byref(state)) == OK
        assert state.value is None
    assert lib.fmi2FreeFMUstate(c, ctypes.byref(state)) == OK        # NULL: ignored
    assert lib.fmi2FreeFMUstate(c, None) == OK
    assert lib.fmi2GetFMUstate(c, ctypes.byref(state)) == OK
    size = ctypes.c_size_t()
    refusals = [
        (lambda: lib.fmi2SetFMUstate(c, None), "fmi2SetFMUstate: the state is NULL"),
        (lambda: lib.fmi2SerializedFMUstateSize(c, None, ctypes.byref(size)),
         "fmi2SerializedFMUstateSize: the state is NULL"),
        (lambda: lib.fmi2SerializedFMUstateSize(c, state, None),
         "fmi2SerializedFMUstateSize: the size pointer is NULL"),
        (lambda: lib.fmi2SerializeFMUstate(c, state, None, 10),
         "fmi2SerializeFMUstate: the byte array is NULL")]
    assert lib.fmi2SerializedFMUstateSize(c, state, ctypes.byref(size)) == OK
    n = size.value
    for wrong in (n - 1, n + 1):
        buf = ctypes.create_string_buffer(n + 1)
        refusals.append((lambda wrong=wrong, buf=buf: lib.fmi2SerializeFMUstate(c, state, buf,
                                                                                 wrong),
                         f"fmi2SerializeFMUstate: the byte array has {wrong} bytes; this "
                         f"state has {n}"))
    for call, words in refusals:
        n0 = len(a.messages)
        assert call() == ERROR, words
        assert words in _messages(a, ERROR, n0)[-1]
    buf = ctypes.create_string_buffer(n)
    assert lib.fmi2SerializeFMUstate(c, state, buf, n) == OK
    assert json.loads(buf.raw)["fmi_state"] == "stepComplete"
    for _ in range(5):
        assert a.step(1e-3) == OK and twin.step(1e-3) == OK
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), twin.get(list(OUTPUT_NAMES)))
    lib.fmi2FreeFMUstate(c, ctypes.byref(state))
    a.free()
    twin.free()


def test_a_step_past_the_stop_time_is_error():
    """FMI 2.0 (2.1.6): with stopTime defined, computing past it is fmi2Error. The FMU took
    any step; now the step that would end past stopTime (beyond fmpy's math.isclose, 1e-9
    of it) is refused naming both times, the state stays at the last good step, and fmpy's
    simulate_fmu, which ends exactly at stopTime, runs as before."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import fmi2LastSuccessfulTime
    a = Instance("stop", initialise=False)
    n0 = len(a.messages)
    with pytest.raises(FMICallException):
        a.fmu.setupExperiment(startTime=1.0, stopTime=0.5)
    assert "stopTime = 0.5 s is invalid" in _messages(a, ERROR, n0)[-1]
    a.fmu.setupExperiment(startTime=0.0, stopTime=5e-3)
    a.fmu.enterInitializationMode()
    a.fmu.exitInitializationMode()
    for _ in range(5):
        assert a.step(1e-3) == OK
    n0 = len(a.messages)
    assert a.step(1e-3) == ERROR
    assert "past stopTime = 0.005 s" in _messages(a, ERROR, n0)[-1]
    assert a.fmu.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(5e-3, abs=1e-15)
    a.free()
    result = simulate({"ore_mode": 0}, stop_time=0.0125, step=1e-3)
    assert result["time"][-1] == pytest.approx(0.0125, abs=1e-12)


def test_log_all_is_every_category():
    """The modelDescription declares "logAll" (Log all messages.); the loader had matched
    it like any other name, so a host that asked for logAll lost the warnings (category
    logStatusWarning). A category the host did not ask for stays out."""
    said = {}
    for categories in (["logAll"], ["logStatusWarning"], ["logStatusError"]):
        a = Instance("categories", initialise=False)
        a.fmu.setDebugLogging(True, categories)
        n0 = len(a.messages)
        a.initialise({"f": 13.0})                 # off the DEM runs' speed: a warning
        said[categories[0]] = [m for m in _messages(a, WARNING, n0) if "f = 13.0 Hz" in m]
        a.free()
    assert len(said["logAll"]) == len(said["logStatusWarning"]) == 1
    assert said["logStatusError"] == []


def test_instantiate_refuses_another_guid_type_or_no_name():
    """pythonfmu took any GUID and fmuType and aborted the host on a NULL name; the loader
    refuses them as the Reference FMUs do: NULL, with a message."""
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CoSimulation,
                           fmi2ModelExchange)
    from fmpy.simulation import calloc, free
    unzipdir, md = unzipped_fmu()
    probe = Instance("probe", initialise=False)
    lib = probe.fmu.dll
    said = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, name, status, category, message: said.append(message.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)   # pythonfmu's memory
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    resources = Path(unzipdir, "resources").as_uri().encode()
    guid = md.guid.encode()
    for name, kind, g, words in (
            (b"x", fmi2CoSimulation, b"{another}", "fmuGUID {another} is not this FMU's"),
            (b"x", fmi2ModelExchange, guid, "is not fmi2CoSimulation"),
            (None, fmi2CoSimulation, guid, "the instance name is NULL"),
            (b"", fmi2CoSimulation, guid, "the instance name is empty"),
            (b"x", fmi2CoSimulation, None, "the fmuGUID is NULL")):
        n0 = len(said)
        assert lib.fmi2Instantiate(name, kind, g, resources, ctypes.byref(callbacks), 0, 0) \
            is None, words
        assert any(words in m for m in said[n0:]), (words, said[n0:])
    c = lib.fmi2Instantiate(b"x", fmi2CoSimulation, guid, resources, ctypes.byref(callbacks),
                            0, 0)
    assert c
    lib.fmi2FreeInstance(c)
    probe.fmu.freeInstance()                 # never initialised: nothing to terminate


def test_an_instance_freed_at_once_or_after_a_reset_does_not_crash_the_host():
    """pythonfmu 0.7 passed the messages logged while its slave was built (the step path)
    on only at the next call, and from its destructor through a logger already gone:
    fmi2Instantiate or fmi2Reset followed by fmi2FreeInstance was a segmentation fault in
    the host. Each sequence runs in a process of its own, so that a crash fails this test
    alone."""
    unzipdir, md = unzipped_fmu()
    script = (
        "import sys\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        "fmu = FMU2Slave(guid=sys.argv[2], unzipDirectory=sys.argv[1],\n"
        "                modelIdentifier='VibratingScreen', instanceName='a')\n"
        "fmu.instantiate(loggingOn=False)\n"
        "if sys.argv[3] == 'reset':\n"
        "    fmu.reset()\n"
        "fmu.freeInstance()\n"
        "print('freed')\n")
    for sequence in ("instantiate", "reset"):
        run = subprocess.run([sys.executable, "-c", script, unzipdir, md.guid, sequence],
                             capture_output=True, text=True, timeout=300)
        assert run.returncode == 0 and run.stdout.strip() == "freed", \
            (sequence, run.returncode, run.stderr[-1500:])


def test_outputs_in_initialization_mode_are_the_initial_outputs():
    """Every output is an InitialUnknown (calculated at initialisation from the
    parameters and the feed); they read 0 until exitInitializationMode, which a host
    that propagates outputs at initialisation (libcosim's connections) passed on. Now a
    read in initializationMode gives what exitInitializationMode will, with the values set
    so far; one that cannot be built is fmi2Error, as at exit."""
    from fmpy.fmi1 import FMICallException
    names = ["y", "A.y", "B.y", "stroke_A", "ore_holdup"]
    reference = Instance("reference", {"ore_mode": 2, "K_ay": 1.2e6})
    expected = reference.get(names)
    a = Instance("early", initialise=False)
    a.fmu.setupExperiment(startTime=0.0)
    a.fmu.enterInitializationMode()
    a.set({"ore_mode": 2})
    default = a.get(names)
    assert default[0] < 0 and default[-1] > 0           # the ore's static sag, its holdup
    a.set({"K_ay": 1.2e6})                               # softer: another sag
    early = a.get(names)
    assert np.array_equal(early, expected) and early[0] < default[0]
    a.set({"K_ax": -1.0})                                # no screen
    n0 = len(a.messages)
    with pytest.raises(FMICallException):
        a.get(names)
    assert "K_ax = -1.0 is invalid" in _messages(a, ERROR, n0)[-1]
    a.set({"K_ax": SPEC["K_ax"]["start"]})
    a.fmu.exitInitializationMode()
    assert np.array_equal(a.get(names), expected)
    for _ in range(20):
        assert a.step(1e-3) == OK and reference.step(1e-3) == OK
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), reference.get(list(OUTPUT_NAMES)))
    a.free()
    reference.free()


# ---------------------------------------------------------------------- the FMU state
def test_a_refused_state_leaves_the_instance_exactly_as_it_was():
    """A state whose z[0] is 1e300 passed the check; its restore raised a DivergenceError
    that the slave did not catch, the backup was not put back and every later step was
    refused. Now fmi2SetFMUstate returns fmi2Error naming why, and the instance goes on
    bitwise as a twin."""
    from fmpy.fmi1 import FMICallException
    a, twin = Instance("refused", {"ore_mode": 1}), Instance("twin", {"ore_mode": 1})
    for _ in range(31):
        assert a.step(1e-3) == OK and twin.step(1e-3) == OK
    data = json.loads(a.fmu.serializeFMUstate(a.fmu.getFMUstate()))
    data["stepper"]["sim"]["z"][0] = 1e300
    bad = a.fmu.deSerializeFMUstate(json.dumps(data).encode())
    with pytest.raises(FMICallException) as info:
        a.fmu.setFMUstate(bad)
    assert info.value.status == ERROR
    text = _messages(a, ERROR)[-1]
    assert "fmi2SetFMUstate refused, the FMU is as it was: DivergenceError" in text
    assert "the screen has left its supports" in text
    for _ in range(50):
        assert a.step(1e-3) == OK and twin.step(1e-3) == OK
    assert np.array_equal(a.get(list(OUTPUT_NAMES)), twin.get(list(OUTPUT_NAMES)))
    a.free()
    twin.free()


def test_a_state_larger_than_the_layout_allows_is_refused_before_it_is_read():
    from fmpy.fmi1 import FMICallException
    a = Instance("large", {"ore_mode": 0})
    assert a.step(1e-3) == OK
    blob = b"[" * (fmu_state.MAX_BYTES + 1)
    with pytest.raises(FMICallException) as info:
        a.fmu.deSerializeFMUstate(blob)
    assert info.value.status == ERROR
    assert (f"the serialised state has {fmu_state.MAX_BYTES + 1} bytes: expected at most "
            f"{fmu_state.MAX_BYTES}") in _messages(a, ERROR)[-1]
    assert a.step(1e-3) == OK                    # the instance is untouched
    a.free()


def test_the_largest_state_the_layout_allows_fits_the_bound():
    """A stroke window full (one period of 60 000 substeps, about the most h_max allows) serialises below MAX_BYTES and
    reads back: the bound refuses nothing this FMU can write."""
    import VibratingScreen
    s = VibratingScreen.VibratingScreen(instance_name="full", resources=str(ROOT))
    vr = {spec["name"]: i for i, spec in enumerate(INTERFACE)}
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.set_integer([vr["ore_mode"]], [0])
    s.set_real([vr["h_max"]], [1.0 / (15.75 * 60000)])
    s.exit_initialization_mode()
    assert s.do_step(0.0, 1.05 / 15.75)
    state = s._get_fmu_state()
    assert len(state["stepper"]["sim"]["window"]["phase"]) > 57000
    blob = VibratingScreen.VibratingScreen._fmu_state_to_bytes(state)
    assert len(blob) < fmu_state.MAX_BYTES
    assert VibratingScreen.VibratingScreen._fmu_state_from_bytes(blob)["stepper"] is not None
    print(f"full stroke window: {len(blob) / 1e6:.2f} MB serialised, bound "
          f"{fmu_state.MAX_BYTES / 1e6:.2f} MB")


# ---------------------------------------------------------------------- the start time
@pytest.mark.parametrize("t0", [1e9, 1e12])
def test_a_large_start_time_gives_the_motion_of_a_start_at_zero(t0):
    """A master at a plant's epoch clock (t0 = 1e9 s) got a motion 5e-3 of A.y's range off
    the start at 0 (Case 1, 2 s; at 1e12 s stroke_A 0.3 % off): the simulation's clock ran
    on doubles 1.2e-7 s apart. It runs on the time since the start now."""
    names = STATE + ["A.F_y", "stroke_A", "stroke_B"]
    runs = {}
    for start in (0.0, t0):
        a = Instance(f"t0-{start:g}", {"ore_mode": 1}, start_time=start)
        rows = []
        for _ in range(2000):
            assert a.step(1e-3) == OK, a.messages[-1:]
            rows.append(a.get(names))
        runs[start] = np.array(rows)
        a.free()
    scale = np.abs(runs[0.0]).max(axis=0)
    err = (np.abs(runs[t0] - runs[0.0]) / scale).max()
    print(f"t0 = {t0:g} s against t0 = 0 over 2 s: {err:.2e} of range")
    assert err <= 1e-9


# ---------------------------------------------------------------------- the host's folder
def _scaled_copy(dest: Path, factor: float) -> Path:
    """production_19mm with every force multiplied by ``factor`` (a table the loader takes)."""
    src = dem_catalogue.find_table(dem_catalogue.DEFAULT_TABLE_NAME)
    shutil.copytree(src, dest)
    lines = (dest / "forces.csv").read_text().splitlines()
    header = lines[0].split(",")
    data = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    for k, col in enumerate(header):
        if col.strip() in ("Fx_model_N", "Fy_model_N", "M_model_Nm", "Fx_dem_N", "Fy_dem_N",
                           "Mz_dem_Nm"):
            data[:, k] *= factor
    text = "\n".join([lines[0]] + [",".join(repr(float(x)) for x in row) for row in data])
    (dest / "forces.csv").write_text(text + "\n")
    return dest


def test_the_hosts_folder_does_not_replace_a_shipped_table(tmp_path, monkeypatch):
    """A folder named production_19mm in the directory fmpy was started in, holding the
    table with its forces times 1.5, moved the mean F_load_y from -50 to -75 kN without a
    word; an empty one stopped initialisation. A name means a shipped table now; the same
    folder is used when given as a path, and its digest is logged."""
    _scaled_copy(tmp_path / "production_19mm", 1.5)
    monkeypatch.chdir(tmp_path)
    runs = {}
    for label, table in (("name", "production_19mm"), ("path", "./production_19mm")):
        a = Instance(f"folder-{label}", {"dem_table": table})
        rows = []
        for _ in range(200):
            assert a.step(1e-3) == OK
            # the table's force: F_load_y less the carried classes' weight (docs/fmu.md,
            # "Carried ore"), which the table's scaling does not touch
            f_y, carried = a.get(["F_load_y", "unsimulated_holdup"])
            rows.append(f_y + 9.81 * carried)
        runs[label] = (np.array(rows), list(a.messages))
        a.free()
    by_name, by_path = runs["name"][0], runs["path"][0]
    assert by_name.mean() == pytest.approx(-50.2e3, rel=0.05)
    assert np.allclose(by_path, 1.5 * by_name, rtol=1e-12, atol=0.0)
    digest = dem_table.folder_digest(tmp_path / "production_19mm")
    notes = [m for s, m in runs["path"][1] if s == OK and "outside the FMU's resources" in m]
    assert notes and digest in notes[0] and str(tmp_path / "production_19mm") in notes[0]
    assert not any("outside" in m for _, m in runs["name"][1])
    shutil.rmtree(tmp_path / "production_19mm")
    (tmp_path / "production_19mm").mkdir()           # empty: no longer in the way
    a = Instance("empty-folder", {})
    assert a.step(1e-3) == OK
    a.free()


def test_a_binary_forces_file_is_named(tmp_path):
    from fmpy.fmi1 import FMICallException
    folder = _scaled_copy(tmp_path / "binary", 1.0)
    (folder / "forces.csv").write_bytes(bytes(range(256)) * 4)
    a = Instance("binary", initialise=False)
    with pytest.raises(FMICallException) as info:
        a.initialise({"dem_table": str(folder)})
    assert info.value.status == ERROR
    text = _messages(a, ERROR)[-1]
    assert f"parameter dem_table = {str(folder)!r} is invalid" in text
    assert "forces.csv: not UTF-8 text" in text


# ---------------------------------------------------------------------- arguments, named
def _raw(inst, function, *argtypes):
    """An FMI function of the FMU's binary called with raw C arguments (fmpy's wrappers
    would convert or refuse them first); returns its status."""
    f = getattr(inst.fmu.dll, function)
    f.argtypes = [ctypes.c_void_p, *argtypes]
    f.restype = ctypes.c_int
    return lambda *args: f(inst.fmu.component, *args)


@pytest.mark.parametrize("value", [2, -1, 255])
def test_booleans_other_than_true_and_false_are_refused_naming_the_variable(value):
    from fmpy.fmi2 import fmi2Boolean, fmi2ValueReference
    a = Instance("bool", initialise=False)
    set_boolean = _raw(a, "fmi2SetBoolean", ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t,
                       ctypes.POINTER(fmi2Boolean))
    vr = a.vr["nonlinear"]
    status = set_boolean((fmi2ValueReference * 1)(vr), 1, (fmi2Boolean * 1)(value))
    assert status == ERROR
    assert (f"fmi2SetBoolean: nonlinear (valueReference {vr}) = {value} is invalid: expected "
            "fmi2True (1) or fmi2False (0)") in _messages(a, ERROR)[-1]
    a.initialise({"ore_mode": 0})                       # nothing was set: still false
    assert a.fmu.getBoolean([vr]) == [False]
    a.free()


@pytest.mark.parametrize("value,words", [
    (None, "fmi2SetString: dem_table (valueReference {vr}) = NULL is invalid: expected a string"),
    (b"produc\xfftion", "fmi2SetString: dem_table (valueReference {vr}) is invalid: not UTF-8 "
                        "text (byte 6 is 0xff)"),
])
def test_a_null_or_non_utf8_string_is_refused_naming_the_variable(value, words):
    from fmpy.fmi2 import fmi2String, fmi2ValueReference
    a = Instance("string", initialise=False)
    set_string = _raw(a, "fmi2SetString", ctypes.POINTER(fmi2ValueReference), ctypes.c_size_t,
                      ctypes.POINTER(fmi2String))
    vr = a.vr["dem_table"]
    assert set_string((fmi2ValueReference * 1)(vr), 1, (fmi2String * 1)(value)) == ERROR
    assert words.format(vr=vr) in _messages(a, ERROR)[-1]
    a.initialise({})
    assert a.step(1e-3) == OK
    a.free()


def test_unknown_or_mistyped_value_references_are_refused_naming_them():
    from fmpy.fmi1 import FMICallException
    a = Instance("vr", {"ore_mode": 0})
    n = len(INTERFACE)
    cases = [(lambda: a.fmu.setInteger([99999], [1]),
              f"fmi2SetInteger: valueReference 99999 is not a variable of this FMU (its "
              f"valueReferences are 0 to {n - 1})"),
             (lambda: a.fmu.getReal([a.vr["ore_mode"]]),
              f"fmi2GetReal: valueReference {a.vr['ore_mode']} is ore_mode, a Integer variable; "
              "fmi2GetReal takes Real variables"),
             (lambda: a.fmu.setReal([a.vr["nonlinear"]], [1.0]),
              f"fmi2SetReal: valueReference {a.vr['nonlinear']} is nonlinear, a Boolean"),
             # the valueReference past the last, where the loader reads the FMU's time
             (lambda: a.fmu.getReal([n]),
              f"fmi2GetReal: valueReference {n} is not a variable of this FMU")]
    for call, words in cases:
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == ERROR
        assert words in _messages(a, ERROR)[-1], a.messages[-1]
    assert a.step(1e-3) == OK
    a.free()


# ---------------------------------------------------------------------- which step path runs
_PATH_SCRIPT = r'''
import sys
sys.path.insert(0, sys.argv[2])
import fmu_support
from pathlib import Path
fmu_support._BUILT["path"] = Path(sys.argv[1])
from fmu_support import Instance
a = Instance("path", initialise=False)
a.initialise({"ore_mode": 0})
print([m for s, m in a.messages if m.startswith("step path: ")])
'''


@pytest.mark.parametrize("env,words", [
    ({"VIBSCREEN_NATIVE": "1"}, "step path: compiled ("),
    ({"VIBSCREEN_NATIVE": "0"}, "step path: Python (vibscreen/kernel.py as Python; not "
                                "compiled: VIBSCREEN_NATIVE=0 in the environment)"),
])
def test_the_step_path_is_said_once_at_instantiation(env, words):
    script = [sys.executable, "-c", _PATH_SCRIPT, str(built_fmu()), str(ROOT / "tests")]
    run = subprocess.run(script, capture_output=True, text=True, timeout=300,
                         env={**os.environ, **env})
    assert run.returncode == 0, run.stderr[-2000:]
    found = eval(run.stdout.strip().splitlines()[-1])      # a list of strings
    assert len(found) == 1 and words in found[0], found


def test_the_python_paths_reason_is_the_real_one(tmp_path):
    """Where the compiled kernel is missing (another Python than the FMU was built with),
    the reason read "most likely due to a circular import"; it says what this Python loads
    and what the folder holds."""
    package = tmp_path / "vibscreen"
    shutil.copytree(ROOT / "fmu_src" / "vibscreen", package,
                    ignore=shutil.ignore_patterns("kernel.*.so", "kernel.c", "__pycache__", "dem"))
    (package / "kernel.cpython-399-x86_64-linux-gnu.so").write_bytes(b"")
    run = subprocess.run([sys.executable, "-c", "from vibscreen import native; "
                          "print(native.step_path())"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(tmp_path), "VIBSCREEN_NATIVE": "1"})
    assert run.returncode == 0, run.stderr[-2000:]
    text = run.stdout.strip()
    assert text.startswith("Python (vibscreen/kernel.py as Python; not compiled: no compiled "
                           "kernel for this Python"), text
    assert "circular" not in text
    assert "the folder holds kernel.cpython-399-x86_64-linux-gnu.so" in text, text


# ---------------------------------------------------------------------- reads the loader holds
def test_reads_the_loader_holds_are_the_fmus_values():
    """After initialisation the loader answers reads of parameters and inputs itself and
    passes on only the outputs: every read equals the slave's values, an input set is read
    back, a state of other parameters or a reset makes it read them again."""
    names = [v.name for v in Instance("probe", initialise=False).md.modelVariables]
    a = Instance("held", {"ore_mode": 1})
    kinds = {"Real": a.fmu.getReal, "Integer": a.fmu.getInteger, "Boolean": a.fmu.getBoolean,
             "String": a.fmu.getString}

    def read_all(inst):
        out = {}
        for kind, get in (("Real", inst.fmu.getReal), ("Integer", inst.fmu.getInteger),
                          ("Boolean", inst.fmu.getBoolean), ("String", inst.fmu.getString)):
            vrs = [inst.vr[n] for n in names if inst.type[n] == kind]
            out.update(zip([n for n in names if inst.type[n] == kind], get(vrs)))
        return out
    assert set(kinds) == {a.type[n] for n in names}
    first = read_all(a)
    assert first["K_ax"] == 2.0654e6 and first["ore_mode"] == 1
    assert first["dem_table"] == dem_catalogue.DEFAULT_TABLE_NAME.encode()
    for k in range(5):
        a.set({"F_y_ext": 10.0 * k})
        assert a.step(1e-3) == OK
        now = read_all(a)
        assert now["F_y_ext"] == 10.0 * k and now["F_load_y"] == 10.0 * k
        assert now == read_all(a)                            # a second read: the same
    b = Instance("other", {"ore_mode": 0, "K_ax": 3e6})
    a.fmu.setFMUstate(b.fmu.getFMUstate())
    assert a.fmu.getReal([a.vr["K_ax"]]) == [3e6] and a.fmu.getInteger([a.vr["ore_mode"]]) == [0]
    a.fmu.reset()
    a.initialise({"ore_mode": 1, "K_ax": 2.5e6})
    assert a.fmu.getReal([a.vr["K_ax"]]) == [2.5e6]
    a.free()
    b.free()


@pytest.mark.parametrize("params,words", [
    ({"f": 12.0}, "parameter f = 12.0 Hz differs from the drive frequency of the DEM runs of "
                  "dem_table = 'production_19mm', 15.75 Hz"),
    ({"beta": 0.1}, "parameter beta = 0.1 rad (5.73 deg) differs from the slope of the decks"),
    ({"c": 2.0}, "the decks' length c + a_em + b_em + d = 9.17 m differs from that of the decks "
                 "the DEM runs of dem_table = 'production_19mm' had, 8.235 m"),
    ({"dem_table": "smoke"}, "the DEM table 'smoke' (dem_table = 'smoke') is marked unsteady"),
])
def test_a_table_run_for_another_screen_or_unsteady_is_said(params, words):
    """The default Case 2 on the reference tables ran another screen (another drive
    frequency, slope, deck length) or an unsteady table without a word: now a warning, and
    initialisation returns fmi2Warning."""
    a = Instance("mismatch", initialise=False)
    a.initialise(params)                          # fmi2Warning: fmpy does not raise
    assert any(words in m for m in _messages(a, WARNING)), a.messages
    assert a.step(1e-3) == OK
    a.free()
    clean = Instance("clean", initialise=False)
    clean.initialise({})
    assert not _messages(clean, WARNING), clean.messages
    clean.free()
