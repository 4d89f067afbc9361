"""The screen FMU's state as data: what fmi2SerializeFMUstate writes and
fmi2DeSerializeFMUstate reads, and the check every state passes before it is set.

Format ``vibscreen-fmu-state``, version 1: one JSON object (UTF-8)

    format       "vibscreen-fmu-state"
    version      1
    variables    the FMU's variable names in value-reference order (a state belongs to the
                 variable table it was taken with)
    fmi_state    "instantiated", "initializationMode", "stepComplete" or "terminated"
    start_time   the start time of fmi2SetupExperiment (s)
    values       one value per variable, of its type: Real a number, Integer an integer,
                 Boolean true/false, String a string
    stepper      null before initialisation, else the Stepper's snapshot
                 (vibscreen.planner.Stepper.snapshot: the simulation's state, its stroke
                 window, the plan by its recipe, the holdup; each level has a version)

Numbers are written with Python's repr, which reads back to the same double; NaN and
infinities (an input may hold one) as the tokens NaN, Infinity, -Infinity. The bytes are
read with ``json.loads`` alone, which builds dicts, lists, strings and numbers and runs
nothing; the result is then checked field by field against the layout above, so that a
state is refused with a message naming the field before anything in the FMU changes.
Plain Python: no pythonfmu here; the sizes and versions are the library's own.
"""
from __future__ import annotations

import json
import math

from .interface import Layout
from .simulation import ScreenSimulation
from .stepper import Stepper
from .stroke_window import SNAPSHOT_VERSION as _WINDOW_VERSION, WINDOW_CAP

__all__ = ["FORMAT", "VERSION", "FMI_STATES", "StateRejected", "RefusedBytes", "to_bytes", "from_bytes", "check"]

FORMAT = "vibscreen-fmu-state"
VERSION = 1
FMI_STATES = ("instantiated", "initializationMode", "stepComplete", "terminated")
# The largest state the layout allows, so that bytes beyond it are refused before they are
# parsed (parsing JSON takes many times the text's size in memory). It is the stroke
# window's: at most WINDOW_CAP + 1 samples of a phase and a point of 4 numbers, each
# number at most 24 characters (repr of a double) and its separator, a point's two
# brackets and comma; 1 MiB more holds everything else (the variable names and values,
# dem_table's string with every character escaped up to 170 000 of them, the plan, the
# sums).
_NUMBER_BYTES = 24 + 1
MAX_BYTES = (WINDOW_CAP + 1) * (_NUMBER_BYTES + 4 * _NUMBER_BYTES + 3) + 2 ** 20
_N_STATE = 9                     # z = (q, v, a)


class StateRejected(ValueError):
    """The bytes or the object are not a state of this FMU; the message says which field."""


class RefusedBytes:
    """What the slave's deserialiser gives for bytes that are not a state of this FMU.

    pythonfmu 0.7 releases an instance whose static ``_fmu_state_from_bytes`` raised and
    returns fmi2Fatal, so the refusal is returned as this object: the FMU's loader reads
    ``fmi2_refusal``, frees the object and returns fmi2Error with it. Without the loader
    (pythonfmu's own win64 binary) the host holds it as a state: fmi2SetFMUstate refuses it
    with the same reason, and it serialises to bytes that are refused with it again
    (``REFUSED_FORMAT``).
    """
    __slots__ = ("fmi2_refusal",)

    def __init__(self, reason: str):
        self.fmi2_refusal = reason

    def __repr__(self):
        return f"RefusedBytes({self.fmi2_refusal!r})"


REFUSED_FORMAT = "vibscreen-fmu-state-refused"


def to_bytes(state: dict) -> bytes:
    """The state as the bytes of its JSON text (deterministic: pythonfmu asks twice, for the
    size and for the bytes)."""
    if isinstance(state, RefusedBytes):
        state = {"format": REFUSED_FORMAT, "reason": state.fmi2_refusal}
    return json.dumps(state, separators=(",", ":"), allow_nan=True).encode("utf-8")


def from_bytes(data, interface) -> dict:
    """The state the bytes hold, checked against ``interface`` (the FMU's variable table);
    StateRejected otherwise."""
    if not isinstance(data, (bytes, bytearray)):
        raise StateRejected(f"the serialised state is a {type(data).__name__}: expected bytes")
    if len(data) > MAX_BYTES:
        raise StateRejected(f"the serialised state has {len(data)} bytes: expected at most "
                            f"{MAX_BYTES}, the largest {FORMAT} state of this FMU's layout "
                            "(its stroke window full); refused before it is read")
    try:
        state = json.loads(bytes(data).decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise StateRejected(f"the serialised state is not a {FORMAT} state: expected UTF-8 "
                            f"JSON text ({type(e).__name__}: {str(e)[:200]})") from None
    return check(state, interface)


# ------------------------------------------------------------------------------ checking
def _fail(path, value, expected):
    text = repr(value)
    if len(text) > 120:
        text = text[:117] + "..."
    raise StateRejected(f"state field {path} = {text} is invalid: expected {expected}")


def _dict(path, value, keys):
    if not isinstance(value, dict):
        _fail(path, value, f"an object with the fields {', '.join(keys)}")
    missing = [k for k in keys if k not in value]
    extra = [k for k in value if k not in keys]
    if missing or extra:
        _fail(path, sorted(value), f"the fields {', '.join(keys)}"
              + (f" (missing {', '.join(missing)})" if missing else "")
              + (f" (unknown {', '.join(map(str, extra))})" if extra else ""))
    return value


def _number(path, value, finite=True, low=None, high=None) -> float:
    """``value`` as a float, if it is a number within the bounds; else StateRejected. JSON
    integers beyond a double's range (10**400, say) are refused: no state holds them."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if ok and isinstance(value, int):
        try:
            value = float(value)
        except OverflowError:
            _fail(path, f"an integer of {len(str(abs(value)))} digits",
                  "a number within a double's range")
    if ok and finite:
        ok = math.isfinite(value)
    if ok and low is not None:
        ok = value >= low
    if ok and high is not None:
        ok = value <= high
    if not ok:
        what = "a finite number" if finite else "a number"
        if low is not None or high is not None:
            what += f" in [{low if low is not None else '-inf'}, " \
                    f"{high if high is not None else 'inf'}]"
        _fail(path, value, what)
    return value


def _integer(path, value, low, high):
    if not (isinstance(value, int) and not isinstance(value, bool) and low <= value <= high):
        _fail(path, value, f"an integer in [{low}, {high}]")


def _numbers(path, value, n=None, finite=True, max_n=None):
    if not isinstance(value, list) or (n is not None and len(value) != n) \
            or (max_n is not None and len(value) > max_n):
        count = f"{n}" if n is not None else f"at most {max_n}"
        _fail(path, value, f"a list of {count} {'finite ' if finite else ''}numbers")
    for i, x in enumerate(value):
        _number(f"{path}[{i}]", x, finite)


def _version(path, snap, version):
    if snap.get("version") != version:
        _fail(f"{path}.version", snap.get("version"), f"{version}")


def check(state, interface) -> dict:
    """``state`` if it has the layout of a state of the FMU whose variables ``interface``
    lists (see the module's docstring), else StateRejected naming the first bad field.
    Checks the layout, the types and the ranges that keep the FMU's invariants (finite
    times and states, indices within their lists); the parameters are checked again by
    the slave when it builds a screen from them."""
    if isinstance(state, RefusedBytes):
        raise StateRejected(state.fmi2_refusal)
    if isinstance(state, dict) and state.get("format") == REFUSED_FORMAT:
        raise StateRejected(f"these bytes serialise a refused state: {state.get('reason')!s:.2000}")
    if not isinstance(state, dict):
        _fail("(top)", state, f"an object of format {FORMAT!r}")
    if state.get("format") != FORMAT:
        _fail("format", state.get("format"), repr(FORMAT))
    if state.get("version") != VERSION:
        _fail("version", state.get("version"), f"{VERSION} (this FMU reads version {VERSION} "
                                               f"of {FORMAT})")
    _dict("(top)", state, ("format", "version", "variables", "fmi_state", "start_time",
                           "values", "stepper"))
    names = [spec["name"] for spec in interface]
    if state["variables"] != names:
        got = state["variables"]
        if not isinstance(got, list):
            _fail("variables", got, "the list of this FMU's variable names")
        diff = [f"{i}: {a!r} for {b!r}" for i, (a, b) in enumerate(zip(got, names)) if a != b]
        _fail("variables", f"{len(got)} names" + (f", differing at {diff[:3]}" if diff else ""),
              f"this FMU's {len(names)} variable names in value-reference order (a state of "
              "another build or model)")
    if state["fmi_state"] not in FMI_STATES:
        _fail("fmi_state", state["fmi_state"], f"one of {', '.join(FMI_STATES)}")
    _number("start_time", state["start_time"])
    values = state["values"]
    if not isinstance(values, list) or len(values) != len(interface):
        _fail("values", values, f"a list of {len(interface)} values, one per variable")
    for i, (spec, value) in enumerate(zip(interface, values)):
        path = f"values[{i}] ({spec['name']})"
        kind = spec["type"]
        if kind == "Real":
            values[i] = _number(path, value, finite=False)
        elif kind == "Integer":
            _integer(path, value, -2 ** 31, 2 ** 31 - 1)
        elif kind == "Boolean":
            if not isinstance(value, bool):
                _fail(path, value, "true or false")
        elif not isinstance(value, str):
            _fail(path, value, "a string")
    stepper = state["stepper"]
    if state["fmi_state"] in ("instantiated", "initializationMode"):
        if stepper is not None:
            _fail("stepper", "an object", f"null in fmi_state {state['fmi_state']}")
    else:
        _check_stepper("stepper", stepper, Layout(interface))
    return state


def _check_stepper(path, snap, layout):
    _dict(path, snap, ("version", "sim", "t", "plan", "k", "next_n", "last", "holdup_kg",
                       "warned_beyond", "said", "row", "flows"))
    _version(path, snap, Stepper.SNAPSHOT_VERSION)
    _check_simulation(f"{path}.sim", snap["sim"], layout)
    _number(f"{path}.t", snap["t"])
    plan = snap["plan"]
    n = 0
    if plan is not None:
        if not (isinstance(plan, list) and len(plan) == 3):
            _fail(f"{path}.plan", plan, "null or [H, n, inputs]")
        _number(f"{path}.plan[0] (H)", plan[0], low=5e-324)
        _integer(f"{path}.plan[1] (n)", plan[1], 1, Stepper.MAX_PLAN_STEPS)
        _numbers(f"{path}.plan[2] (inputs)", plan[2], layout.n_inputs)
        n = plan[1]
    _integer(f"{path}.k", snap["k"], 0, n)
    _integer(f"{path}.next_n", snap["next_n"], 1, Stepper.MAX_PLAN_STEPS)
    last = snap["last"]
    if last is not None:
        if not (isinstance(last, list) and len(last) == 3):
            _fail(f"{path}.last", last, "null or [H, inputs, feed]")
        _number(f"{path}.last[0] (H)", last[0], low=5e-324)
        _numbers(f"{path}.last[1] (inputs)", last[1], layout.n_inputs)
        _number(f"{path}.last[2] (feed)", last[2], low=0.0)
    if snap["holdup_kg"] is not None:
        _number(f"{path}.holdup_kg", snap["holdup_kg"], low=0.0)
    if not isinstance(snap["warned_beyond"], bool):
        _fail(f"{path}.warned_beyond", snap["warned_beyond"], "true or false")
    said = snap["said"]
    if not (isinstance(said, list) and len(said) == 3 and isinstance(said[1], bool)
            and isinstance(said[2], bool)):
        _fail(f"{path}.said", said, "[ore regime said last, off speed said last, off holdup "
              "said last]")
    _integer(f"{path}.said[0]", said[0], 0, 3)
    _numbers(f"{path}.row", snap["row"], layout.n_outputs)
    _numbers(f"{path}.flows", snap["flows"], layout.n_flows)


def _check_simulation(path, snap, layout):
    _dict(path, snap, ("version", "t", "z", "inputs", "exciter", "ore_holdup_kg",
                       "carried_kg", "regime_speed", "window"))
    _version(path, snap, ScreenSimulation.SNAPSHOT_VERSION)
    _number(f"{path}.ore_holdup_kg", snap["ore_holdup_kg"], low=0.0)
    if snap["carried_kg"] is not None:
        _number(f"{path}.carried_kg", snap["carried_kg"], low=0.0)
    if snap["regime_speed"] is not None:
        _number(f"{path}.regime_speed", snap["regime_speed"], low=0.0)
    _number(f"{path}.t", snap["t"])
    _numbers(f"{path}.z", snap["z"], _N_STATE)
    _numbers(f"{path}.inputs", snap["inputs"], layout.n_inputs)
    _numbers(f"{path}.exciter", snap["exciter"], max_n=4)
    _check_window(f"{path}.window", snap["window"])


def _check_window(path, snap):
    _dict(path, snap, ("version", "phase", "points", "lo", "centre", "sums", "since_resum",
                       "strokes"))
    _version(path, snap, _WINDOW_VERSION)
    phase, points = snap["phase"], snap["points"]
    _numbers(f"{path}.phase", phase, max_n=WINDOW_CAP + 1)
    if any(b < a for a, b in zip(phase, phase[1:])):
        _fail(f"{path}.phase", "decreasing phases", "phases in increasing order")
    if not (isinstance(points, list) and len(points) == len(phase)):
        _fail(f"{path}.points", points, f"a list of {len(phase)} samples, one per phase")
    for i, p in enumerate(points):
        _numbers(f"{path}.points[{i}]", p, 4)
    _integer(f"{path}.lo", snap["lo"], 0, max(0, len(phase) - 1))
    _numbers(f"{path}.centre", snap["centre"], 4)
    _numbers(f"{path}.sums", snap["sums"], 10)
    _integer(f"{path}.since_resum", snap["since_resum"], 0, 2 ** 31)
    _numbers(f"{path}.strokes", snap["strokes"], 3)
