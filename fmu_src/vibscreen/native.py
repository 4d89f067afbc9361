"""The compiled one-step path (``vibscreen/_native.c``), where it was built.

``setup.py`` builds it with the library (``pip install -e .``) and ``build_fmu.py`` into the
FMU. Where it is missing (no compiler at install time, another Python than the FMU was built
with), the library's Python code takes the same steps: ``stroke_window.PyStrokeWindow``,
``Integrator._py_linear_substeps`` and ``Integrator._py_newton_substeps`` are the readable
statement of the rules the C code follows, and the tests hold the two together. ``VIBSCREEN_NATIVE=0`` in the environment (read at
import) selects the Python code even where the module exists.
"""
from __future__ import annotations

import os

__all__ = ["native", "why_not_native"]

why_not_native = ""
if os.environ.get("VIBSCREEN_NATIVE", "1") == "0":
    native = None
    why_not_native = "VIBSCREEN_NATIVE=0 in the environment"
else:
    try:
        from . import _native as native
    except ImportError as exc:        # not built here: the Python code takes the steps
        native = None
        why_not_native = f"vibscreen._native was not built or does not load: {exc}"
