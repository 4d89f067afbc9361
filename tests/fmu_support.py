"""Shared by the FMU tests: one build per test session, small fmpy helpers, and the loader
of the repository's scripts (examples/, bench/) as modules."""
from __future__ import annotations

import atexit
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
_BUILT: dict = {}


def load_script(relative: str, name: str | None = None):
    """A script of the repository (e.g. "examples/feed_scenes.py") imported as a module."""
    import importlib.util
    path = ROOT / relative
    spec = importlib.util.spec_from_file_location(name or f"script_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def built_fmu() -> Path:
    """Build VibratingScreen.fmu once per process (into a temporary folder) and return it."""
    if "path" not in _BUILT:
        sys.path.insert(0, str(ROOT))
        import build_fmu
        tmp = Path(tempfile.mkdtemp(prefix="vibscreen_test_fmu_"))
        atexit.register(shutil.rmtree, tmp, True)
        _BUILT["path"] = build_fmu.build(tmp / "dist")
        _BUILT["unzipped"] = {}
    return _BUILT["path"]


# fmpy's logger proxy (fmpy.logging.addLoggerProxy) keeps one logger per process: the last
# one given. simulate_fmu(logger=...) gives it that call's callback, which is freed when the
# call returns; any FMU that logs through fmpy's default callbacks afterwards (simulate_fmu
# without a logger) then calls freed memory, and the process may crash. simulate_logged
# points the proxy back at a callback that lives as long as the process.
_LASTING_LOGGER: dict = {}


def simulate_logged(fmu, **kwargs) -> tuple:
    """(result, [(status, message)]) of fmpy.simulate_fmu with a logger collecting the
    FMU's messages; afterwards fmpy's proxy logs through fmpy's own printer again."""
    import fmpy
    from ctypes import byref
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, printLogMessage
    from fmpy.logging import addLoggerProxy
    messages = []

    def logger(component, instance, status, category, message):
        messages.append((int(status), message.decode("utf-8", "replace")))
    try:
        result = fmpy.simulate_fmu(str(fmu), logger=logger, **kwargs)
    finally:
        if not _LASTING_LOGGER:
            _LASTING_LOGGER["callback"] = fmi2CallbackLoggerTYPE(printLogMessage)
            _LASTING_LOGGER["functions"] = fmi2CallbackFunctions()
        functions = _LASTING_LOGGER["functions"]
        functions.logger = _LASTING_LOGGER["callback"]    # the proxy replaces it each time
        addLoggerProxy(byref(functions))
    return result, messages


def unzipped_fmu() -> tuple[str, object]:
    """(unzip dir, model description) of the session's FMU, extracted once."""
    from fmpy import extract, read_model_description
    path = built_fmu()
    if "dir" not in _BUILT:
        d = extract(str(path))
        atexit.register(shutil.rmtree, d, True)
        _BUILT["dir"] = d
        _BUILT["md"] = read_model_description(str(path))
    return _BUILT["dir"], _BUILT["md"]


class Instance:
    """One FMU instance driven call by call through fmpy's FMU2Slave, with its log."""

    def __init__(self, name="screen", start_values=None, start_time=0.0, initialise=True):
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE,
                               fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions,
                               fmi2CallbackLoggerTYPE)
        from fmpy.simulation import calloc, free
        self.unzipdir, self.md = unzipped_fmu()
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def logger(component, instance, status, category, message):
            self.messages.append((int(status), message.decode("utf-8", "replace")))

        # Our own callbacks, without fmpy's logger proxy: the proxy keeps one logger per
        # process, so with two instances every message would reach the last one's logger.
        # (The FMU's messages have no printf arguments, so the proxy's formatting is not
        # needed.)
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.t = start_time
        if initialise:
            self.initialise(start_values or {}, start_time)

    def set(self, values: dict):
        for name, value in values.items():
            kind = self.type[name]
            vr = [self.vr[name]]
            if kind == "Real":
                self.fmu.setReal(vr, [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger(vr, [int(value)])
            elif kind == "Boolean":
                self.fmu.setBoolean(vr, [bool(value)])
            else:
                self.fmu.setString(vr, [str(value)])

    def initialise(self, start_values: dict, start_time: float = 0.0):
        self.fmu.setupExperiment(startTime=start_time)
        self.set(start_values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.t = start_time

    def get(self, names) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def step(self, H: float):
        """doStep; returns the fmi2Status (0 ok, 2 discard, ...) instead of raising."""
        from fmpy.fmi1 import FMICallException
        try:
            self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=H)
        except FMICallException as e:
            return e.status
        self.t += H
        return 0

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def simulate(start_values=None, stop_time=1.0, step=1e-3, input=None, output=None,
             start_time=0.0):
    """fmpy.simulate_fmu on the session's FMU, always with output_interval = step."""
    from fmpy import simulate_fmu
    unzipdir, md = unzipped_fmu()
    return simulate_fmu(unzipdir, model_description=md, start_values=start_values or {},
                        start_time=start_time, stop_time=stop_time, output_interval=step,
                        input=input, output=output)


def with_slower_run(family, frequency_hz: float = 13.125, oscillation: float = 1.3,
                    holdup: float = 1.04, name: str = "slow"):
    """``family`` (dem_replay.DemTableFamily) given a steady run at ``frequency_hz`` made
    from its reference table: the samples stretched to the slower period, the oscillating
    force ``oscillation`` times, the bed ``holdup`` times as heavy (no law: the caller's)."""
    import copy
    from vibscreen.dem_replay import DemTableFamily, DemTableReplay
    from vibscreen.dem_table import DemForceTable
    ref = family.reference.table
    s = ref.samples()
    mean = s.mean(axis=0)
    meta = copy.deepcopy(ref.metadata)
    meta["excitation"]["frequency_hz"] = frequency_hz
    meta["loop"]["mean_ore_mass_kg"] *= holdup
    h = ref.sample_interval_s * ref.frequency_hz / frequency_hz
    t = ref._t0 * ref.frequency_hz / frequency_hz + h * np.arange(len(s))
    osc = mean + oscillation * (s - mean)
    slow = DemTableReplay(DemForceTable(t, osc[:, 0], osc[:, 1], osc[:, 2], meta, name),
                          float(family.reference.scale))
    return DemTableFamily(list(family.members), family.source,
                          family.members.index(family.reference), speed_members=[slow])
