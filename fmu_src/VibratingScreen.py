"""VibratingScreen: the pythonfmu slave (FMI 2.0 co-simulation) over the vibscreen library.

Glue only: it registers the variables of ``vibscreen.interface.INTERFACE`` (also what
build_fmu.py reads to write units, ranges and descriptions into modelDescription.xml),
keeps their values and the FMI lifecycle, calls the library's Stepper at every doStep
(``vibscreen.stepper``; a step itself is ``vibscreen.simulation.ScreenSimulation.step``,
plans are ``vibscreen.planner``), keeps the FMU state, and turns failures
into a logged message plus an FMI status.

pythonfmu 0.7 facts this file is written around (docs/fmu.md, "Errors, and what pythonfmu
0.7 lets an FMU report", and "Hosts"):
- an exception in any callback becomes fmi2Fatal, its text is lost and pythonfmu releases
  the instance; so no expected failure raises. A call that is refused logs its message
  with the status the call is to return (``Fmi2Status.error``; a discarded step
  ``Fmi2Status.discard``) and returns normally: the FMU's loader (fmu_src/native) returns
  the most severe status the slave logged during a call. pythonfmu's own binary (win64)
  would return fmi2OK there, with the message logged;
- ``do_step`` returning False gives fmi2Discard: a step that cannot be taken (an input
  outside its range, Newton failure, divergence); the state stays the last good one and
  the FMU does not ask to terminate (the loader answers fmi2Terminated). A wrong time or
  step size is the host's error, which no smaller step mends: fmi2Error, state kept;
- the FMU state's (de)serialisation are static methods (no instance to log with, and an
  exception would make pythonfmu release the instance with fmi2Fatal): bytes that are not
  a state come back as a ``fmu_state.RefusedBytes``, which the loader turns into fmi2Error;
- resources are found through ``self.resources``, never ``__file__``.

FMI's call sequence is checked before anything runs, as the Reference FMUs'
fmi2Functions.c does: one table (``_ALLOWED``) gives for every call the FMI states it is
legal in. A call outside them is refused with fmi2Error and a message naming the call, the
state and the states it is legal in.
"""
import math
import os

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from vibscreen import fmu_state, native
from vibscreen.interface import (INTERFACE, Layout, build_stepper, interface_with_starts,
                                 make_interface, read_class_sizes, read_parameter_starts)
from vibscreen.parameters import ParameterError
from vibscreen.stepper import STATE_KEPT, Stepper, StepArgumentsRefused, StepRejected

# The variables of this FMU's instances (a screen's own FMU may have other size classes'
# flows): what its deserialisation, a static method without an instance, checks against.
# Each FMU loads this module under a name of its own (build_fmu.py), so it is this FMU's.
_INTERFACE = INTERFACE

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
    # fmi2GetStatus and fmi2Get{Real,Integer,Boolean,String}Status: the loader reads the
    # FMU's time (time_vr) before it answers any of them
    "a status inquiry (fmi2Get*Status)": _STEP_COMPLETE | _TERMINATED,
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
        self._stop_time = None      # fmi2SetupExperiment's, if the host gave one
        self._stop_limit = math.inf
        # a screen's own FMU starts from its screen's values and has its tables' size
        # classes (build_fmu.py --screen; the build has checked them); pythonfmu's builder
        # instantiates without them
        global _INTERFACE
        self._class_sizes = read_class_sizes(self.resources)
        interface = interface_with_starts(read_parameter_starts(self.resources),
                                          interface=make_interface(self._class_sizes))
        self._interface = _INTERFACE = interface
        layout = Layout(interface)
        n = len(interface)
        self._values = [None] * n            # current value of every variable, by vr
        self._kind = [None] * n              # "parameter" / "input" / "output"
        self._vr = {}
        real_vrs = []
        for vr, spec in enumerate(interface):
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
        self._in0, self._in1 = layout.inputs.start, layout.inputs.stop   # the dynamics' inputs
        self._feed_vr = layout.feed
        self._out0, self._out1 = layout.outputs.start, layout.outputs.stop
        self._flow0, self._flow1 = layout.flows.start, layout.flows.stop
        self._every0, self._every1 = layout.every_output.start, layout.every_output.stop
        self._out_vrs = list(range(self._every0, self._every1))
        # The loader reads the FMU's time here for fmi2GetRealStatus(fmi2LastSuccessfulTime)
        # (build_fmu.py: variables.txt's time_vr); it refuses this valueReference from hosts.
        self._time_vr = n
        self._stepper = None
        self._built_from = None
        self._initial_key = None    # what _initial_stepper's stepper was built from
        self.log("step path: " + native.step_path(), Fmi2Status.ok)

    # ------------------------------------------------------------------ call sequence
    def _illegal(self, call, detail=""):
        """Log why ``call`` is not legal in the current FMI state (the call returns
        fmi2Error); False, for doStep."""
        legal = [name for bit, name in _STATE_NAMES.items() if _ALLOWED[call] & bit]
        self._fail(f"{call} is not allowed: the FMU is {_STATE_NAMES[self._state]}{detail}; "
                   f"{call} is legal in {', '.join(legal)}")
        return False

    def _legal(self, call):
        """Whether ``call`` is legal now; if not, refused (logged, fmi2Error)."""
        return bool(self._state & _ALLOWED[call]) or self._illegal(call)

    # ------------------------------------------------------------------ values
    def _set(self, vr, value):
        kind = self._kind[vr]
        if kind == "parameter":
            if not self._state & _ALLOWED["fmi2Set* (parameter)"]:
                self._illegal("fmi2Set* (parameter)",
                              f" and parameter {self._interface[vr]['name']} is fixed (fmi2Reset "
                              "makes an instance whose parameters can be set)")
                return
            self._values[vr] = value
        elif kind == "input":
            if self._legal("fmi2Set* (input)"):
                self._values[vr] = value
        else:
            self._fail(f"output {self._interface[vr]['name']} cannot be set")

    def _not_real(self, call, vrs):
        """Log the valueReferences among ``vrs`` that are not Real; whether there were any.
        (The loader checks every call's valueReferences first; this holds in-process.)"""
        bad = [i for i in vrs if i not in self._real_vrs]
        if bad:
            self._fail(f"{call}: valueReference(s) {bad} are not Real variables of this FMU")
        return bool(bad)

    def get_real(self, vrs):
        if self._state == _INITIALIZATION_MODE:
            self._outputs_for_initialization(vrs)
        # Hot path: importers read all outputs after every step, usually in declaration
        # order; that request is one list comparison and one slice.
        if vrs == self._out_vrs:
            return self._values[self._every0:self._every1]
        if not self._real_vrs.issuperset(vrs):
            if vrs == [self._time_vr]:
                if not self._legal("a status inquiry (fmi2Get*Status)"):
                    return [math.nan]
                return [self._last_successful_time()]
            if self._not_real("fmi2GetReal", vrs):
                return [0.0] * len(vrs)
        v = self._values
        return [v[i] for i in vrs]

    def _outputs_for_initialization(self, vrs):
        """Outputs read in initializationMode are what exitInitializationMode will give
        (modelDescription: every output an InitialUnknown, calculated from the parameters
        and the feed held). A screen the values set so far cannot build leaves the outputs
        at 0 and the read gets fmi2Error, naming why (exitInitializationMode refuses them
        the same way)."""
        if not any(self._every0 <= vr < self._every1 for vr in vrs):
            return
        try:
            self._initial_stepper()
        except Exception as e:   # noqa: BLE001 - refused whatever the cause, as at exit
            self._values[self._every0:self._every1] = [0.0] * (self._every1 - self._every0)
            self._fail(f"outputs in initializationMode: the screen cannot be built from the "
                       f"values set: {type(e).__name__}: {e}")
            return
        self._write_outputs()

    def _last_successful_time(self):
        """The end of the last step taken (a discarded step leaves the FMU there), the state's
        time after fmi2SetFMUstate, the start time before the first step."""
        return self._start_time if self._stepper is None else self._stepper.t

    def set_real(self, vrs, values):
        if self._state == _TERMINATED:     # the one state where no Real may be set
            for vr in vrs:
                self._set(vr, None)        # refused, naming the kind of variable
            return
        if not self._real_vrs.issuperset(vrs) and self._not_real("fmi2SetReal", vrs):
            return
        kind, v = self._kind, self._values
        for vr, value in zip(vrs, values):
            if kind[vr] == "input":          # hot path: inputs set before every step
                v[vr] = float(value)
            else:
                self._set(vr, float(value))

    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(self, start_time=0.0, stop_time=None, tolerance=None):
        if not self._legal("fmi2SetupExperiment"):
            return
        start_time = float(start_time)
        if not math.isfinite(start_time):
            # Every step's communication point must be finite; so must the first.
            self._fail(f"fmi2SetupExperiment: startTime = {start_time!r} s is invalid: "
                       "expected a finite time")
            return
        if stop_time is not None and not (float(stop_time) >= start_time):   # NaN too
            self._fail(f"fmi2SetupExperiment: stopTime = {stop_time!r} s is invalid: expected "
                       f"a time at or after startTime = {start_time!r} s")
            return
        self._start_time = start_time
        self._stop_time = None if stop_time is None else float(stop_time)
        # the last step end accepted, less the step's own share (do_step adds it): one
        # comparison a step
        self._stop_limit = math.inf if stop_time is None else (
            self._stop_time + self.STOP_TIME_REL * abs(self._stop_time)
            + Stepper.TIME_ULPS * math.ulp(self._stop_time))

    # a step may end past stopTime by this share of it (fmpy's last communication point is
    # math.isclose to stopTime, relative 1e-9) and the time tolerance of a step's start
    STOP_TIME_REL = 1e-9

    def _refuse_past_stop_time(self, current_time, step_size):
        """The step [t, t + H] ends past the stopTime the host set (FMI 2.0 2.1.6: computing
        past it is fmi2Error): refused (logged)."""
        stop = self._stop_time
        end = current_time + step_size
        tol = self._stop_limit - stop + Stepper.H_REL_TOL * abs(step_size)
        self._fail(f"fmi2DoStep at t = {current_time!r} s with step {step_size!r} s ends at "
                   f"{end!r} s, past stopTime = {stop!r} s (fmi2SetupExperiment; within "
                   f"{tol:.3g} s); " + STATE_KEPT)
        return False

    def enter_initialization_mode(self, *args, **kwargs):
        if self._legal("fmi2EnterInitializationMode"):
            self._state = _INITIALIZATION_MODE

    def exit_initialization_mode(self):
        if not self._legal("fmi2ExitInitializationMode"):
            return
        try:
            self._initial_stepper()
        except ParameterError as e:
            # fmi2Error: the instance stays in initializationMode (fmi2Reset, or free it)
            self._fail(f"initialisation failed: {e}")
            return
        except Exception as e:   # noqa: BLE001 - anything else is a bug; still say what
            self._fail(f"initialisation failed: {type(e).__name__}: {e}")
            return
        self._state = _STEP_COMPLETE
        self._write_outputs()

    # the parameters come first and are the same in every FMU of this slave, whatever its
    # size classes
    @staticmethod
    def _parameter_values(values, start_time):
        vals = {spec["name"]: values[vr] for vr, spec in enumerate(INTERFACE)
                if spec["causality"] == "parameter"}
        vals["start_time"] = start_time
        return vals

    def _initial_stepper(self):
        """The stepper of the values set so far (the parameters, the start time, the feed
        held): the one a read in initializationMode built while none of them has changed,
        else built now (raising as build_stepper does; then there is none)."""
        key = (self._parameter_values(self._values, self._start_time),
               float(self._values[self._feed_vr]))
        if self._stepper is None or key != self._initial_key:
            self._stepper = None
            self._stepper = self._build_from(*key)
            self._initial_key, self._built_from = key, key[0]
        return self._stepper

    def _build_from(self, values, feed_kg_s):
        tables = os.path.join(self.resources, "dem_tables") if self.resources else None
        stepper, warnings = build_stepper(values, feed_kg_s, tables, self._class_sizes)
        for text in warnings:
            self.log(text, Fmi2Status.warning)
        self._log_notes(stepper)
        return stepper

    def _log_notes(self, stepper):
        for text in stepper.notes:
            self.log(text, Fmi2Status.ok)
        stepper.notes.clear()

    def _write_outputs(self):
        v, stepper = self._values, self._stepper
        v[self._out0:self._out1] = stepper.row
        v[self._flow0:self._flow1] = stepper.flows

    def _fail(self, message):
        self.log(message, Fmi2Status.error)

    def do_step(self, current_time, step_size):
        if self._state != _STEP_COMPLETE:
            return self._illegal("fmi2DoStep", f" (doStep at t = {current_time!r} s)"
                                 + ("; it is not initialised" if self._state <= _INITIALIZATION_MODE
                                    else ""))
        if current_time + step_size > self._stop_limit + Stepper.H_REL_TOL * step_size:
            return self._refuse_past_stop_time(current_time, step_size)
        stepper = self._stepper
        v = self._values
        try:
            v[self._out0:self._out1] = stepper.step(current_time, step_size,
                                                    v[self._in0:self._in1], v[self._feed_vr])
        except StepArgumentsRefused as e:
            self._fail(str(e))
            return False
        except StepRejected as e:
            self.log(str(e), Fmi2Status.discard)
            return False
        v[self._flow0:self._flow1] = stepper.flows
        if stepper.warnings:
            for text in stepper.warnings:
                self.log(text, Fmi2Status.warning)
            stepper.warnings.clear()
        if stepper.notes:
            self._log_notes(stepper)
        return True

    def terminate(self):
        if self._legal("fmi2Terminate"):
            self._state = _TERMINATED

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        """Everything, as plain data in the layout of ``vibscreen.fmu_state``: the variable
        values, the FMI state and the stepper's complete state (simulation, plan by its
        recipe, holdup)."""
        return dict(format=fmu_state.FORMAT, version=fmu_state.VERSION,
                    variables=[spec["name"] for spec in self._interface],
                    fmi_state=_STATE_NAMES[self._state], start_time=self._start_time,
                    values=list(self._values),
                    stepper=None if self._stepper is None else self._stepper.snapshot())

    def _set_fmu_state(self, state):
        """Make ``state`` (of this instance, of another, or deserialised) the current one.
        Nothing changes unless all of it can be set: whatever goes wrong (a field the check
        refuses, parameters that build no screen, a state the restore finds diverged), the
        instance is put back as it was and the call returns fmi2Error with the reason."""
        backup = None
        try:
            state = fmu_state.check(state, self._interface)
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
        except Exception as e:   # noqa: BLE001 - refused whatever the cause, nothing changed
            if backup is not None:
                self._stepper.restore(backup)
            self._fail(f"fmi2SetFMUstate refused, the FMU is as it was: {type(e).__name__}: {e}")
            return
        self._state = _STATE_OF_NAME[state["fmi_state"]]
        self._start_time = start_time
        self._values = values
        self._stepper = stepper
        self._initial_key = None        # the next _initial_stepper builds afresh
        if snap is not None:
            self._built_from = built_from

    @staticmethod
    def _fmu_state_to_bytes(state):
        return fmu_state.to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data):
        try:
            return fmu_state.from_bytes(data, _INTERFACE)
        except Exception as e:   # noqa: BLE001 - whatever the cause, refused, not raised
            # Not raised: pythonfmu would release the instance (fmi2Fatal). A static method
            # has no instance to log with; the loader logs the reason (fmi2Error).
            reason = str(e) if isinstance(e, fmu_state.StateRejected) else \
                f"{type(e).__name__}: {e}"
            return fmu_state.RefusedBytes(f"fmi2DeSerializeFMUstate refused the bytes: {reason}")
