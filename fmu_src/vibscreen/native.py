"""Which one-step path runs: ``vibscreen/kernel.py`` compiled, or the same file as Python.

``setup.py`` compiles the kernel with the library (``pip install -e .``) and ``build_fmu.py``
into the FMU, for the building Python. Where the compiled module is missing (no compiler
at install time, another Python than the FMU was built with) or does not load, the same
source runs as Python: the same rows, slower. ``VIBSCREEN_NATIVE=0`` in the environment
(read at import) selects the Python run even where the compiled module exists. Every
module of the library takes the kernel from here (``from .native import kernel``), so
the choice is made once.
"""
from __future__ import annotations

import importlib
import importlib.machinery
import importlib.util
import os
import sys

__all__ = ["kernel", "compiled", "why_not_compiled", "step_path"]

_NAME = f"{__package__}.kernel"
_FOLDER = os.path.dirname(os.path.abspath(__file__))


def _source_kernel():
    """kernel.py itself, as Python, under the kernel's name (even beside its compiled
    module, which an import would take first)."""
    spec = importlib.util.spec_from_file_location(_NAME, os.path.join(_FOLDER, "kernel.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[_NAME] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[_NAME]
        raise
    return module


def _builds() -> str:
    built = sorted(n for n in os.listdir(_FOLDER) if n.startswith("kernel.") and n != "kernel.py")
    return ", ".join(built) if built else "no compiled kernel"


why_not_compiled = ""
if os.environ.get("VIBSCREEN_NATIVE", "1") == "0":
    kernel = _source_kernel()
    why_not_compiled = "VIBSCREEN_NATIVE=0 in the environment"
else:
    try:
        kernel = importlib.import_module(_NAME)
    except ImportError as exc:        # a build that does not load here
        kernel = _source_kernel()
        why_not_compiled = f"the compiled kernel does not load ({exc})"
    if not kernel.COMPILED and not why_not_compiled:
        why_not_compiled = (f"no compiled kernel for this Python ({sys.implementation.cache_tag}: "
                            f"kernel{importlib.machinery.EXTENSION_SUFFIXES[0]}); the folder "
                            f"holds {_builds()}")
compiled = bool(kernel.COMPILED)


def step_path() -> str:
    """Which one-step path runs, and for the Python one why: for the FMU's log."""
    if compiled:
        return f"compiled ({kernel.__name__}, {os.path.basename(kernel.__file__)})"
    return f"Python (vibscreen/kernel.py as Python; not compiled: {why_not_compiled})"
