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
  (non-finite input, Newton failure, divergence, wrong time or step size); the state
  stays the last good one;
- resources are found through ``self.resources``, never ``__file__``.
"""
import os
import pickle

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from vibscreen.interface import FLOW_OUTPUTS, INPUTS, INTERFACE, OUTPUTS, build_stepper
from vibscreen.parameters import ParameterError
from vibscreen.planner import StepRejected

_OUTPUTS = list(OUTPUTS)
_FLOW_OUTPUTS = FLOW_OUTPUTS
# Instance phases, for rejecting calls in the wrong FMI state.
_SETUP, _RUNNING = "instantiated/initialisation", "stepping"
_STATE_VERSION = 1


class VibratingScreen(Fmi2Slave):
    author = "vibscreen project"
    description = ("Linear-motion vibrating screen (3 DOF rigid body on four spring-dampers, "
                   "exciter force, ore load) with a Newmark integrator; see docs/fmu.md")
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._phase = _SETUP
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

    # ------------------------------------------------------------------ values
    def _set(self, vr, value):
        kind = self._kind[vr]
        if kind == "parameter":
            if self._phase != _SETUP:
                self._fail(f"parameter {INTERFACE[vr]['name']} cannot be set after "
                           f"initialisation (it is fixed); call fmi2Reset first")
                raise RuntimeError("fixed parameter set after initialisation")
            self._values[vr] = value
        elif kind == "input":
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
        self._start_time = float(start_time)

    def enter_initialization_mode(self, *args, **kwargs):
        if self._phase != _SETUP:
            self._fail("enterInitializationMode called after initialisation; call fmi2Reset")
            raise RuntimeError("wrong FMI state")

    def exit_initialization_mode(self):
        if self._phase != _SETUP:
            self._fail("exitInitializationMode called twice; call fmi2Reset")
            raise RuntimeError("wrong FMI state")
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
        self._phase = _RUNNING
        self._write_outputs()

    def _parameter_values(self):
        vals = {spec["name"]: self._values[vr] for vr, spec in enumerate(INTERFACE)
                if spec["causality"] == "parameter"}
        vals["start_time"] = self._start_time
        return vals

    def _build(self):
        tables = os.path.join(self.resources, "dem_tables") if self.resources else None
        values = self._parameter_values()
        stepper, warnings = build_stepper(values, float(self._values[self._feed_vr]), tables)
        for text in warnings:
            self.log(text, Fmi2Status.warning)
        self._built_from = values
        return stepper

    def _write_outputs(self):
        v, stepper = self._values, self._stepper
        v[self._out0:self._out1] = stepper.row
        v[self._out1:self._flow1] = stepper.flows

    def _fail(self, message):
        self.log(message, Fmi2Status.error)

    def do_step(self, current_time, step_size):
        stepper = self._stepper
        if stepper is None or self._phase != _RUNNING:
            self._fail(f"doStep at t = {current_time!r} s rejected: the FMU is "
                       f"{self._phase}, not initialised and running")
            return False
        v = self._values
        try:
            v[self._out0:self._out1] = stepper.step(current_time, step_size,
                                                    v[self._in0:self._in1], v[self._feed_vr])
        except StepRejected as e:
            self._fail(str(e))
            return False
        v[self._out1:self._flow1] = stepper.flows
        return True

    def terminate(self):
        pass

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        """Everything, as plain data: the variable values, the phase, and the stepper's
        complete state (simulation, plan by its recipe, holdup)."""
        return dict(version=_STATE_VERSION, phase=self._phase, start_time=self._start_time,
                    values=list(self._values),
                    stepper=None if self._stepper is None else self._stepper.snapshot())

    def _set_fmu_state(self, state):
        self._phase = state["phase"]
        self._start_time = state["start_time"]
        self._values = list(state["values"])
        if state["stepper"] is None:
            self._stepper = None
            return
        if self._stepper is None or self._parameter_values() != self._built_from:
            # A state of another instance (deserialised) or with other parameters: rebuild
            # the screen from the parameters the state carries, then put its dynamic
            # state back.
            self._stepper = self._build()
        self._stepper.restore(state["stepper"])

    @staticmethod
    def _fmu_state_to_bytes(state):
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return pickle.loads(data)
