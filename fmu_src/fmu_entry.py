"""The module pythonfmu's binary imports first: resources/<name>_fmu_<digest>.py of an FMU
that build_fmu.py built (resources/slavemodule.txt names it). Template; build_fmu.py writes
the two marked lines.

pythonfmu 0.7.0, for every instance, puts the instance's resources folder first on sys.path,
imports the module named in slavemodule.txt (once per process: later instances get the
module of the first import) and executes that instance's copy of the module's file again
with the imported module's globals and fresh locals, taking the slave class from those
locals (the class that derives from a class named Fmi2Slave at the deepest level) by its
name from the module. For a plain slave module everything stays in sys.modules under plain
names, bound to the first instance's folder: a later instance runs the first one's code even
if it comes from another (newer) FMU, a module first imported later is looked for in a
folder that the importer may have deleted (fmpy deletes it when simulate_fmu returns), the
host's own ``vibscreen`` or ``pythonfmu``, if it imported them first, is used instead of the
FMU's, and one folder per instance piles up on sys.path.

This module is named after a digest of all the Python sources in the resources and this
template (build_fmu.py), so each build has its own, and loads the FMU's code as its
submodules, from its own folder: ``<this module>.vibscreen.*``, ``<this module>.pythonfmu``,
``<this module>.<slave>``. Absolute imports of those names in them (``from
vibscreen.simulation import ...`` in the slave, ``from pythonfmu import Real`` in a helper
module, also inside functions) are mapped to them by the ``__import__`` in their builtins. Every module
of the library is imported now, while the folder exists, so nothing is looked for on disk
later; data (DEM tables) is read through the instance's own ``resources``. Instances of the
same build from other folders share this code, each reading its own resources. When
pythonfmu executes the file again for an instance, it only takes that instance's folder off
sys.path again and names the class.
"""
import builtins
import importlib
import importlib.machinery
import importlib.util
import os
import pkgutil
import sys

_CONFIG = {}  # build_fmu.py writes this line

if "_SLAVE_CLASS" not in globals():
    # The import (first execution in this process).
    _HERE = os.path.dirname(os.path.abspath(__file__))
    __path__ = [_HERE]     # the resources' Python modules are loaded as submodules of this one
    _ISOLATED = {top: f"{__name__}.{top}" for top in _CONFIG["isolate"]}
    _builtin_import = builtins.__import__

    def _import(name, globals=None, locals=None, fromlist=(), level=0):
        """``__import__`` for the slave: the FMU's own copies of the resources' modules."""
        if level == 0:
            top, dot, rest = name.partition(".")
            if top in _ISOLATED:
                module = _builtin_import(_ISOLATED[top] + dot + rest, globals, locals,
                                         fromlist, 0)
                # ``import vibscreen.x`` binds the name vibscreen: the FMU's package itself.
                return module if fromlist else sys.modules[_ISOLATED[top]]
        return _builtin_import(name, globals, locals, fromlist, level)

    _MODULE_BUILTINS = dict(builtins.__dict__)
    _MODULE_BUILTINS["__import__"] = _import

    class _Loader(importlib.machinery.SourceFileLoader):
        """Executes a module of the FMU with the mapping ``__import__`` in its builtins."""

        def exec_module(self, module):
            module.__builtins__ = _MODULE_BUILTINS
            super().exec_module(module)

    class _Finder:
        """Finds this module's submodules (the resources' modules) for _Loader."""

        @staticmethod
        def find_spec(fullname, path=None, target=None):
            if not fullname.startswith(__name__ + "."):
                return None
            spec = importlib.machinery.PathFinder.find_spec(fullname, path)
            if spec is None or not isinstance(spec.loader, importlib.machinery.SourceFileLoader):
                return spec
            return importlib.util.spec_from_file_location(
                fullname, spec.origin, loader=_Loader(fullname, spec.origin),
                submodule_search_locations=spec.submodule_search_locations)

    def _load():
        sys.meta_path.insert(0, _Finder)
        for top in _CONFIG["isolate"]:
            module = importlib.import_module(_ISOLATED[top])
            if top in _CONFIG["walk"]:
                for info in pkgutil.walk_packages(module.__path__, module.__name__ + "."):
                    importlib.import_module(info.name)
        slave = importlib.import_module(f"{__name__}.{_CONFIG['slave']}")
        return getattr(slave, _CONFIG["cls"])

    def _forget_resources_folder():
        """Take the folder pythonfmu's binary has just put first on sys.path off again."""
        folder = sys.path[0] if sys.path else None
        try:
            with open(os.path.join(folder, "slavemodule.txt"), encoding="utf-8") as f:
                ours = f.readline().strip() == __name__
        except (OSError, TypeError, ValueError):
            ours = False
        if ours:
            del sys.path[0]

    # pythonfmu 0.7.0's findClass releases one reference to this module's globals that it
    # does not own (PyModule_GetDict's borrowed dict, Py_DECREF'd) each time it executes
    # this file for an instance: after a few instances the dict would be freed under the
    # module. One reference kept here per execution gives it back.
    _REFS_TAKEN_BY_PYTHONFMU = []
    _SLAVE_CLASS = _load()
else:
    # pythonfmu's binary executing the file again for an instance (module globals, fresh
    # locals), right after putting the instance's resources folder first on sys.path.
    _REFS_TAKEN_BY_PYTHONFMU.append(globals())
    _forget_resources_folder()

SlaveClass = _SLAVE_CLASS   # the name pythonfmu's binary looks up; build_fmu.py writes it
