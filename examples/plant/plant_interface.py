"""Shared by the plant-example slaves: register an INTERFACE table with pythonfmu.

Each slave declares its variables once, as a table of dicts in the screen FMU's format
(name, type, causality, start, unit, display, min, max, description), so that
build_fmu.build_slave writes the same complete modelDescription for them as for the
screen. Values live as attributes of the slave under the variable's name.
"""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Variability, Integer, Real, String

_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}


def var(name, type_, causality, start, description, unit=None, display=None, min=None, max=None):
    return dict(name=name, type=type_, causality=causality, start=start, unit=unit,
                display=display, min=min, max=max, description=description)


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
    """Raise ValueError naming the first parameter outside its declared range."""
    for spec in interface:
        if spec["causality"] != "parameter" or spec["type"] != "Real":
            continue
        value = float(getattr(slave, spec["name"]))
        lo, hi = spec.get("min"), spec.get("max")
        if not (value == value and (lo is None or value >= lo) and (hi is None or value <= hi)):
            raise ValueError(f"parameter {spec['name']} = {value!r} {spec.get('unit') or ''}"
                             f" is outside [{lo}, {hi}]")
