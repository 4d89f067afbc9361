"""VibratingScreen: the pythonfmu slave (FMI 2.0 co-simulation) over the vibscreen library.

Glue only: it registers the variables of ``vibscreen.interface.INTERFACE`` (also what
build_fmu.py reads to write units, ranges and descriptions into modelDescription.xml),
keeps their values and the FMI lifecycle, calls the library's Stepper at every doStep
(``vibscreen.planner``: where planning happens; a step itself is
``vibscreen.simulation.ScreenSimulation.step``), keeps the FMU state, and turns failures
into a logged message plus an FMI status.

pythonfmu 0.7 facts this file is written around (see shared/design/fmi-tooling-notes.md):
- an exception in any callback becomes fmi2Fatal and its text is lost, so every failure
  is first logged with ``self.log(message, Fmi2Status.error)``;
- the return value of exit_initialization_mode is ignored: an invalid parameter can only
  stop initialisation by raising, after logging (the importer sees fmi2Fatal);
- ``do_step`` returning False gives fmi2Discard: used for a step that cannot be taken
  (non-finite input, Newton failure, divergence, wrong time or step size, a call in the
  wrong FMI state); the state stays the last good one;
- the FMU state's (de)serialisation are static methods (no instance to log with): a
  malformed state raises, and pythonfmu logs the exception's text with fmi2Fatal;
- resources are found through ``self.resources``, never ``__file__``.

FMI's call sequence is checked before anything runs, as the Reference FMUs'
fmi2Functions.c does: one table (``_ALLOWED``) gives for every call the FMI states it is
legal in. A call outside them is refused with a message naming the call, the state and
the states it is legal in: doStep with fmi2Discard, any other call by raising
(fmi2Fatal: pythonfmu 0.7 has no fmi2Error).
"""
import math
import os

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from vibscreen import fmu_state
from vibscreen.interface import FLOW_OUTPUTS, INPUTS, INTERFACE, OUTPUTS, build_stepper
from vibscreen.parameters import ParameterError
from vibscreen.planner import StepRejected

_OUTPUTS = list(OUTPUTS)
_FLOW_OUTPUTS = FLOW_OUTPUTS
# The FMI 2.0 co-simulation states an instance can be in (pythonfmu's fmi2Reset makes a
# new instance: instantiated). A discarded step leaves the FMU at its last good step, i.e.
# stepComplete, so that a master may retry with a smaller step or other inputs.
_INSTANTIATED, _INITIALIZATION_MODE, _STEP_COMPLETE, _TERMINATED = 1, 2, 4, 8
_STATE_NAMES = {_INSTANTIATED: "instantiated", _INITIALIZATION_MODE: "initializationMode",
                _STEP_COMPLETE: "stepComplete", _TERMINATED: "terminated"}
_STATE_OF_NAME = {v: k for k, v in _STATE_NAMES.items()}
_ANY = _INSTANTIATED | _INITIALIZATION_MODE | _STEP_COMPLETE | _TERMINATED
# The legal calls of each state (FMI 2.0 section 4.2.4, as the Reference FMUs' masks):
# every call that reaches the slave, and the states it may be made in.
_ALLOWED = {
    "fmi2SetupExperiment": _INSTANTIATED,
    "fmi2EnterInitializationMode": _INSTANTIATED,
    "fmi2ExitInitializationMode": _INITIALIZATION_MODE,
    "fmi2DoStep": _STEP_COMPLETE,
    "fmi2Terminate": _STEP_COMPLETE,
    "fmi2Set* (parameter)": _INSTANTIATED | _INITIALIZATION_MODE,   # fixed parameters
    "fmi2Set* (input)": _INSTANTIATED | _INITIALIZATION_MODE | _STEP_COMPLETE,
    "fmi2Get*": _ANY,            # also instantiated: pythonfmu's builder reads start values
    "fmi2GetFMUstate": _ANY,
    "fmi2SetFMUstate": _ANY,
}


class VibratingScreen(Fmi2Slave):
    author = "vibscreen project"
    description = ("Linear-motion vibrating screen (3 DOF rigid body on four spring-dampers, "
                   "exciter force, ore load) with a Newmark integrator; see docs/fmu.md")
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._state = _INSTANTIATED
        self._start_time = 0.0
        n = len(INTERFACE)
        self._values = [None] * n            # current value of every variable, by vr
        self._kind = [None] * n              # "parameter" / "input" / "output"
        self._vr = {}
        real_vrs = []
        for vr, spec in enumerate(INTERFACE):
            name, type_, causality = spec["name"], spec["type"], spec["causality"]
            self._vr[name] = vr
            self._kind[vr] = causality
            cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}[type_]
            kw = dict(causality=getattr(Fmi2Causality, causality), description=spec["description"],
                      getter=(lambda vr=vr: self._values[vr]),
                      setter=(lambda value, vr=vr: self._set(vr, value)))
            # Parameters are fixed (set before initialisation only); inputs and outputs
            # are continuous Reals.
            kw["variability"] = (Fmi2Variability.fixed if causality == "parameter"
                                 else Fmi2Variability.continuous)
            self.register_variable(cls(name, **kw), nested=False)
            self._values[vr] = spec["start"] if causality != "output" else 0.0
            if type_ == "Real":
                real_vrs.append(vr)
        self._real_vrs = frozenset(real_vrs)
        self._in0 = self._vr[INPUTS[0]]
        self._in1 = self._in0 + len(INPUTS) - 1          # the dynamics' inputs
        self._feed_vr = self._in1                        # then feed_rate
        self._out0 = self._vr[_OUTPUTS[0]]
        self._out1 = self._out0 + len(_OUTPUTS) - len(_FLOW_OUTPUTS)   # the dynamics' outputs
        self._flow1 = self._out0 + len(_OUTPUTS)                       # then the product flows
        self._out_vrs = list(range(self._out0, self._flow1))
        self._stepper = None
        self._built_from = None

    # ------------------------------------------------------------------ call sequence
    def _illegal(self, call, detail=""):
        """Log why ``call`` is not legal in the current FMI state; False (for doStep)."""
        legal = [name for bit, name in _STATE_NAMES.items() if _ALLOWED[call] & bit]
        self._fail(f"{call} is not allowed: the FMU is {_STATE_NAMES[self._state]}{detail}; "
                   f"{call} is legal in {', '.join(legal)}")
        return False

    def _require(self, call):
        if not self._state & _ALLOWED[call]:
            self._illegal(call)
            raise RuntimeError(f"{call}: illegal call sequence")

    # ------------------------------------------------------------------ values
    def _set(self, vr, value):
        kind = self._kind[vr]
        if kind == "parameter":
            if not self._state & _ALLOWED["fmi2Set* (parameter)"]:
                self._illegal("fmi2Set* (parameter)",
                              f" and parameter {INTERFACE[vr]['name']} is fixed (fmi2Reset "
                              "makes an instance whose parameters can be set)")
                raise RuntimeError("fixed parameter set after initialisation")
            self._values[vr] = value
        elif kind == "input":
            self._require("fmi2Set* (input)")
            self._values[vr] = value
        else:
            self._fail(f"output {INTERFACE[vr]['name']} cannot be set")
            raise RuntimeError("output set")

    def get_real(self, vrs):
        # Hot path: importers read all outputs after every step, usually in declaration
        # order; that request is one list comparison and one slice.
        if vrs == self._out_vrs:
            return self._values[self._out0:self._flow1]
        v = self._values
        out = [v[i] for i in vrs]
        if not self._real_vrs.issuperset(vrs):
            bad = [i for i in vrs if i not in self._real_vrs]
            raise TypeError(f"variables with valueReference {bad} are not of type Real")
        return out

    def set_real(self, vrs, values):
        if self._state == _TERMINATED:     # the one state where no Real may be set
            for vr in vrs:
                self._set(vr, None)        # raises, naming the kind of variable
        kind, v = self._kind, self._values
        for vr, value in zip(vrs, values):
            if vr not in self._real_vrs:
                raise TypeError(f"variable with valueReference={vr} is not of type Real")
            if kind[vr] == "input":          # hot path: inputs set before every step
                v[vr] = float(value)
            else:
                self._set(vr, float(value))

    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        self._require("fmi2SetupExperiment")
        start_time = float(start_time)
        if not math.isfinite(start_time):
            # Every step's communication point must be finite; so must the first.
            self._fail(f"fmi2SetupExperiment: startTime = {start_time!r} s is invalid: "
                       "expected a finite time")
            raise ValueError("non-finite start time")
        self._start_time = start_time

    def enter_initialization_mode(self, *args, **kwargs):
        self._require("fmi2EnterInitializationMode")
        self._state = _INITIALIZATION_MODE

    def exit_initialization_mode(self):
        self._require("fmi2ExitInitializationMode")
        try:
            self._stepper = self._build()
        except ParameterError as e:
            self._fail(f"initialisation failed: {e}")
            # pythonfmu 0.7 ignores the return value here; raising is the only way to stop
            # initialisation. The importer sees fmi2Fatal, the message above says why.
            raise
        except Exception as e:   # noqa: BLE001 - anything else is a bug; still say what
            self._fail(f"initialisation failed: {type(e).__name__}: {e}")
            raise
        self._state = _STEP_COMPLETE
        self._write_outputs()

    @staticmethod
    def _parameter_values(values, start_time):
        vals = {spec["name"]: values[vr] for vr, spec in enumerate(INTERFACE)
                if spec["causality"] == "parameter"}
        vals["start_time"] = start_time
        return vals

    def _build(self):
        values = self._parameter_values(self._values, self._start_time)
        stepper = self._build_from(values, float(self._values[self._feed_vr]))
        self._built_from = values
        return stepper

    def _build_from(self, values, feed_kg_s):
        tables = os.path.join(self.resources, "dem_tables") if self.resources else None
        stepper, warnings = build_stepper(values, feed_kg_s, tables)
        for text in warnings:
            self.log(text, Fmi2Status.warning)
        return stepper

    def _write_outputs(self):
        v, stepper = self._values, self._stepper
        v[self._out0:self._out1] = stepper.row
        v[self._out1:self._flow1] = stepper.flows

    def _fail(self, message):
        self.log(message, Fmi2Status.error)

    def do_step(self, current_time, step_size):
        if self._state != _STEP_COMPLETE:
            return self._illegal("fmi2DoStep", f" (doStep at t = {current_time!r} s)"
                                 + ("; it is not initialised" if self._state <= _INITIALIZATION_MODE
                                    else ""))
        stepper = self._stepper
        v = self._values
        try:
            v[self._out0:self._out1] = stepper.step(current_time, step_size,
                                                    v[self._in0:self._in1], v[self._feed_vr])
        except StepRejected as e:
            self._fail(str(e))
            return False
        v[self._out1:self._flow1] = stepper.flows
        if stepper.warnings:
            for text in stepper.warnings:
                self.log(text, Fmi2Status.warning)
            stepper.warnings.clear()
        return True

    def terminate(self):
        self._require("fmi2Terminate")
        self._state = _TERMINATED

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        """Everything, as plain data in the layout of ``vibscreen.fmu_state``: the variable
        values, the FMI state and the stepper's complete state (simulation, plan by its
        recipe, holdup)."""
        return dict(format=fmu_state.FORMAT, version=fmu_state.VERSION,
                    variables=[spec["name"] for spec in INTERFACE],
                    fmi_state=_STATE_NAMES[self._state], start_time=self._start_time,
                    values=list(self._values),
                    stepper=None if self._stepper is None else self._stepper.snapshot())

    def _set_fmu_state(self, state):
        """Make ``state`` (of this instance, of another, or deserialised) the current one.
        Nothing changes unless all of it can be set."""
        backup = None
        try:
            state = fmu_state.check(state, INTERFACE)
            values = list(state["values"])
            start_time = float(state["start_time"])
            snap = state["stepper"]
            stepper, built_from = None, None
            if snap is not None:
                built_from = self._parameter_values(values, start_time)
                if self._stepper is not None and built_from == self._built_from:
                    stepper = self._stepper
                    backup = stepper.snapshot()     # put back if the restore fails
                else:
                    # A state of another instance (deserialised) or with other parameters:
                    # the screen of the parameters the state carries. The holdup's start
                    # (the feed held at initialisation) is the snapshot's, so the feed held
                    # now (NaN, say) does not enter.
                    stepper = self._build_from(built_from, 0.0)
                stepper.restore(snap)
        except (ValueError, TypeError, KeyError, IndexError) as e:
            if backup is not None:
                self._stepper.restore(backup)
            self._fail(f"fmi2SetFMUstate refused: {type(e).__name__}: {e}")
            raise
        self._state = _STATE_OF_NAME[state["fmi_state"]]
        self._start_time = start_time
        self._values = values
        self._stepper = stepper
        if snap is not None:
            self._built_from = built_from

    @staticmethod
    def _fmu_state_to_bytes(state):
        return fmu_state.to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        try:
            return fmu_state.from_bytes(data, INTERFACE)
        except fmu_state.StateRejected as e:
            # A static method: there is no instance to log with. pythonfmu logs the
            # exception's text (fmi2Fatal).
            raise fmu_state.StateRejected(f"fmi2DeSerializeFMUstate refused the bytes: {e}") \
                from None
