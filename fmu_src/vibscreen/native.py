"""The compiled one-step path (``vibscreen/_native.c``), where it was built.

``setup.py`` builds it with the library (``pip install -e .``) and ``build_fmu.py`` into the
FMU. Where it is missing (no compiler at install time, another Python than the FMU was built
with), the library's Python code takes the same steps: ``stroke_window.PyStrokeWindow``,
``Integrator._py_linear_substeps`` and ``Integrator._py_newton_substeps`` are the readable
statement of the rules the C code follows, and the tests hold the two together. ``VIBSCREEN_NATIVE=0`` in the environment (read at
import) selects the Python code even where the module exists.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import os
import sys

__all__ = ["native", "why_not_native", "step_path"]

why_not_native = ""
if os.environ.get("VIBSCREEN_NATIVE", "1") == "0":
    native = None
    why_not_native = "VIBSCREEN_NATIVE=0 in the environment"
else:
    try:
        # by its full name: ``from . import _native`` in a package still being imported
        # reports a missing module as "most likely due to a circular import"
        native = importlib.import_module(f"{__package__}._native")
    except ImportError as exc:        # not built here: the Python code takes the steps
        native = None
        folder = os.path.dirname(os.path.abspath(__file__))
        built = sorted(n for n in os.listdir(folder) if n.startswith("_native."))
        why_not_native = (f"{exc}; this Python ({sys.implementation.cache_tag}) loads "
                          f"_native{importlib.machinery.EXTENSION_SUFFIXES[0]}, the folder "
                          f"holds {', '.join(built) if built else 'no compiled _native'}")

def step_path() -> str:
    """Which one-step path runs, and for the Python one why: for the FMU's log."""
    if native is not None:
        return f"compiled ({native.__name__}, {os.path.basename(native.__file__)})"
    return f"Python (the library's own code; the compiled path is not used: {why_not_native})"
