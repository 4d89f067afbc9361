"""Shared by the plant-example slaves: register an INTERFACE table with pythonfmu.

Each slave declares its variables once, as a table in the screen FMU's format
(``vibscreen.fmi_variables``: name, type, causality, start, unit, display, min, max,
description), so that build_fmu.build_slave writes the same complete modelDescription for
them as for the screen, and their parameters are checked by the same rule with the same
messages. Values live as attributes of the slave under the variable's name.
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String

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


def check_parameters(slave, interface):
    """Raise ValueError naming every parameter outside its declared range."""
    problems = _format.check_parameters(interface, lambda name: getattr(slave, name))
    if problems:
        raise ValueError("; ".join(problems))
