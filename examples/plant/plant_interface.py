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


class PlantSlave(Fmi2Slave):
    """A plant example's slave: ``INTERFACE`` its variables; ``parameter_problems()`` the
    rules across parameters that their ranges cannot say; ``initialise()`` and
    ``step(current_time, step_size)`` its model (``step`` returns False, after logging why
    with ``Fmi2Status.discard``, for a step it cannot take).

    A parameter outside its range or its rules makes fmi2ExitInitializationMode return
    fmi2Error with every problem named; the instance stays in initialization mode (the
    parameters may be set again, or the instance freed). fmi2DoStep before a successful
    initialisation is fmi2Error too."""
    INTERFACE: list = []

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        register(self, self.INTERFACE)
        self._initialised = False

    def parameter_problems(self) -> list:
        return []

    def exit_initialization_mode(self):
        problems = _format.check_parameters(self.INTERFACE, lambda name: getattr(self, name))
        if not problems:       # the rules across parameters assume each one in its range
            problems = self.parameter_problems()
        if problems:
            self.log("fmi2ExitInitializationMode: " + "; ".join(problems), Fmi2Status.error)
            return
        self.initialise()
        self._initialised = True

    def do_step(self, current_time, step_size):
        if not self._initialised:
            self.log(f"fmi2DoStep at t = {current_time!r} s: the instance is not initialised "
                     "(fmi2ExitInitializationMode did not succeed)", Fmi2Status.error)
            return False
        return self.step(current_time, step_size)
