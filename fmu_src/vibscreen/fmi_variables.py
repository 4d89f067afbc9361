"""The format of an FMU's variable table, and the range check every FMU of the project uses.

A table is a list of dicts, one per variable in value-reference order: name, type ("Real",
"Integer", "Boolean", "String"), causality ("parameter", "input", "output"), start, unit,
display (display unit), min, max (declared in modelDescription.xml, inclusive),
min_open / max_open (the bound itself is not allowed, e.g. a step > 0), choices (an
Integer's allowed values and their meaning) and description. build_fmu.py writes the
modelDescription from such a table; the slaves check their parameters against it.

Standard library only, no package imports: the plant examples' FMUs carry this file on
its own (as ``fmi_variables``), the screen FMU as part of vibscreen.
"""
from __future__ import annotations

import math

__all__ = ["variable", "range_text", "problem", "check_parameters"]


def variable(name, type_, causality, start, description, unit=None, display=None, min=None,
             max=None, min_open=False, max_open=False, choices=None) -> dict:
    return dict(name=name, type=type_, causality=causality, start=start, unit=unit,
                display=display, min=min, max=max, min_open=min_open, max_open=max_open,
                choices=choices, description=description)


def _bound_text(x, default):
    return default if x is None or x in (math.inf, -math.inf) else f"{x:g}"


def range_text(spec) -> str:
    """The allowed values of a variable, e.g. "(0, 0.1] s" or "0 (empty) or 1 (Case 1)"."""
    if spec.get("choices"):
        items = [f"{k} ({v})" for k, v in spec["choices"].items()]
        return ", ".join(items[:-1]) + " or " + items[-1] if len(items) > 1 else items[0]
    lo, hi = spec.get("min"), spec.get("max")
    left = "(" if spec.get("min_open") or lo is None or lo == -math.inf else "["
    right = ")" if spec.get("max_open") or hi is None or hi == math.inf else "]"
    unit = spec.get("unit") or ""
    return f"{left}{_bound_text(lo, '-inf')}, {_bound_text(hi, 'inf')}{right} {unit}".rstrip()


def problem(spec, value) -> str | None:
    """None if ``value`` is allowed for the variable, else the message naming it, the value
    and what is allowed."""
    kind = spec["type"]
    if kind == "Real":
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if ok:
            lo, hi = spec.get("min"), spec.get("max")
            ok = ((lo is None or (value > lo if spec.get("min_open") else value >= lo))
                  and (hi is None or (value < hi if spec.get("max_open") else value <= hi)))
        expected = f"a finite number in {range_text(spec)}"
    elif kind == "Integer":
        choices = spec.get("choices")
        ok = isinstance(value, int) and not isinstance(value, bool)
        if ok and choices:
            ok = value in choices
        elif ok:
            ok = ((spec.get("min") is None or value >= spec["min"])
                  and (spec.get("max") is None or value <= spec["max"]))
        expected = range_text(spec)
    elif kind == "Boolean":
        ok = isinstance(value, bool)
        expected = "true or false"
    elif kind == "String":
        ok = isinstance(value, str)
        expected = "a string"
        if value is None:
            value = _NULL
    else:
        return None
    if ok:
        return None
    return f"{spec['causality']} {spec['name']} = {value!r} is invalid: expected {expected}"


class _Null:
    """How a NULL string (None from the FMI layer) reads in a message."""

    def __repr__(self):
        return "NULL"


_NULL = _Null()


def check_parameters(interface, value_of) -> list:
    """Every problem of the parameters (``value_of(name)`` gives a value), not only the
    first: a user fixing a parameter set sees all that is wrong at once."""
    found = []
    for spec in interface:
        if spec["causality"] == "parameter":
            text = problem(spec, value_of(spec["name"]))
            if text is not None:
                found.append(text)
    return found
