"""Shared by the plant-example slaves: their variables' table and their FMI lifecycle.

Each slave declares its variables once, as a table in the screen FMU's format
(``vibscreen.fmi_variables``: name, type, causality, start, unit, display, min, max,
description), so that build_fmu.build_slave writes the same complete modelDescription for
them as for the screen, and their parameters are checked by the same rule with the same
messages. Values live as attributes of the slave under the variable's name.

``PlantSlave`` is their FMI lifecycle: a slave gives its table, its rules across
parameters and its step. A call that cannot go on is logged and refused with a status,
never raised: an exception in a pythonfmu callback is fmi2Fatal, after which pythonfmu has
released the instance and a host can only free it (docs/fmu.md, "Errors").
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

try:        # inside a plant FMU: build_plant.py ships the format's module beside this file
    import fmi_variables as _format
except ImportError:                  # in the repository
    from vibscreen import fmi_variables as _format

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


def var(name, type_, causality, start, description, unit=None, display=None, min=None, max=None):
    return _format.variable(name, type_, causality, start, description, unit, display, min, max)


def register(slave, interface):
    for spec in interface:
        causality = spec["causality"]
        if causality == "parameter":
            variability = Fmi2Variability.fixed
        elif spec["type"] == "Real":
            variability = Fmi2Variability.continuous
        else:
            variability = Fmi2Variability.discrete     # FMI 2.0: no continuous Booleans
        start = spec.get("start")
        setattr(slave, spec["name"], start if start is not None else 0.0)
        slave.register_variable(_TYPES[spec["type"]](
            spec["name"], causality=getattr(Fmi2Causality, causality),
            variability=variability, description=spec["description"]))


# FMI 2.0's co-simulation states (section 4.2.4) and the calls legal in each, as the
# screen's slave keeps them (fmu_src/VibratingScreen.py, _ALLOWED). pythonfmu's fmi2Reset
# makes a new Python object: instantiated again.
_STATES = ("instantiated", "initializationMode", "stepComplete", "terminated")
_LEGAL = {
    "fmi2SetupExperiment": {"instantiated"},
    "fmi2EnterInitializationMode": {"instantiated"},
    "fmi2ExitInitializationMode": {"initializationMode"},
    "fmi2DoStep": {"stepComplete"},
    "fmi2Terminate": {"stepComplete"},
    "fmi2Set* (parameter)": {"instantiated", "initializationMode"},   # fixed parameters
    "fmi2Set* (input)": {"instantiated", "initializationMode", "stepComplete"},
    "fmi2Set* (output)": set(),
}


class PlantSlave(Fmi2Slave):
    """A plant example's slave: ``INTERFACE`` its variables; ``parameter_problems()`` the
    rules across parameters that their ranges cannot say (asked once every parameter is in
    its range); ``initialise()`` and ``step(current_time, step_size)`` its model (``step``
    returns False, after logging why with ``Fmi2Status.discard``, for a step it cannot
    take). ``self.start_time`` is fmi2SetupExperiment's.

    A call outside the states FMI allows it in, a parameter outside its range or its rules
    (fmi2ExitInitializationMode, naming every problem of the first of the two checks that
    finds any), and an exception of the model are logged and return fmi2Error. After
    fmi2Error FMI 2.0 (section 2.1.3) leaves the host fmi2Reset or fmi2FreeInstance."""
    INTERFACE: list = []

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register(self, self.INTERFACE)
        self._state = "instantiated"
        self.start_time = 0.0

    def parameter_problems(self) -> list:
        return []

    def _legal(self, call, detail=""):
        if self._state in _LEGAL[call]:
            return True
        self.log(f"{call}{detail} is not allowed: the FMU is {self._state}; it is legal in "
                 f"{', '.join(s for s in _STATES if s in _LEGAL[call]) or 'no state'}",
                 Fmi2Status.error)
        return False

    def _call_model(self, call, method, *args):
        """(True, the model's method's value), or (False, None) after an exception, logged
        as fmi2Error (a bug; raised, pythonfmu would return fmi2Fatal and release the
        instance)."""
        try:
            return True, method(*args)
        except Exception as e:    # noqa: BLE001 - say what went wrong, keep the instance
            self.log(f"{call}: {type(e).__name__}: {e}", Fmi2Status.error)
            return False, None

    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        if self._legal("fmi2SetupExperiment"):
            self.start_time = float(start_time)

    def enter_initialization_mode(self):
        if self._legal("fmi2EnterInitializationMode"):
            self._state = "initializationMode"

    def exit_initialization_mode(self):
        if not self._legal("fmi2ExitInitializationMode"):
            return
        problems = _format.check_parameters(self.INTERFACE, lambda name: getattr(self, name))
        if not problems:       # the rules across parameters assume each one in its range
            problems = self.parameter_problems()
        if problems:
            self.log("fmi2ExitInitializationMode: " + "; ".join(problems), Fmi2Status.error)
            return
        if self._call_model("fmi2ExitInitializationMode", self.initialise)[0]:
            self._state = "stepComplete"

    def do_step(self, current_time, step_size):
        if not self._legal("fmi2DoStep", f" at t = {current_time!r} s"):
            return False
        done, taken = self._call_model(f"fmi2DoStep at t = {current_time!r} s", self.step,
                                       current_time, step_size)
        return done and bool(taken)

    def terminate(self):
        if self._legal("fmi2Terminate"):
            self._state = "terminated"

    def _set_some(self, setter, vrs, values):
        """All of a call's values, or none of them: each variable's causality must allow a
        set in the present state (every one refused is logged)."""
        refused = [vr for vr in vrs if not self._legal(
            f"fmi2Set* ({self.INTERFACE[vr]['causality']})", f" of {self.INTERFACE[vr]['name']}")]
        if not refused:
            setter(vrs, values)

    def set_real(self, vrs, values):
        self._set_some(super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._set_some(super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._set_some(super().set_boolean, vrs, values)

    def set_string(self, vrs, values):
        self._set_some(super().set_string, vrs, values)
