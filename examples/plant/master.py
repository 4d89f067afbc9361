"""A fixed-step co-simulation master over fmpy, short enough to read in one sitting.

Each step: every connection copies its source output (as it stands after the last step)
to its destination input, then every FMU steps from t to t + H. That is the Jacobi
scheme libcosim's fixed-step algorithm uses, so a system run here and the same system
run by libcosim from its OspSystemStructure.xml agree to round-off.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class Fmu:
    """One FMU instance through fmpy: start values by name, get/set by name."""

    def __init__(self, path, instance_name: str, start_values: dict | None = None,
                 start_time: float = 0.0):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        self.name = instance_name
        self.md = read_model_description(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self._dir = extract(str(path))
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self._dir,
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=instance_name)
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=start_time)
        self.slave.enterInitializationMode()
        for name, value in (start_values or {}).items():
            self.set(name, value)
        self.slave.exitInitializationMode()

    def _var(self, name):
        try:
            return self.vars[name]
        except KeyError:
            raise KeyError(f"{self.name}: no variable {name!r}") from None

    def get(self, name):
        v = self._var(name)
        return getattr(self.slave, f"get{v.type}")([v.valueReference])[0]

    def set(self, name, value):
        v = self._var(name)
        cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[v.type]
        getattr(self.slave, f"set{v.type}")([v.valueReference], [cast(value)])

    def close(self):
        import shutil
        self.slave.terminate()
        self.slave.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)


@dataclass
class System:
    fmus: dict                                    # instance name -> Fmu
    connections: list                             # ("src.var", "dst.var")
    _links: list = field(default_factory=list)

    def __post_init__(self):
        for src, dst in self.connections:
            s_inst, s_var = src.split(".", 1)
            d_inst, d_var = dst.split(".", 1)
            self._links.append((self.fmus[s_inst], s_var, self.fmus[d_inst], d_var))

    def transfer(self):
        values = [(d, dv, s.get(sv)) for s, sv, d, dv in self._links]
        for d, dv, value in values:
            d.set(dv, value)

    def run(self, stop_s: float, step_s: float, record: list[str], start_s: float = 0.0,
            every: int = 1, before_step=None) -> dict:
        """Step to stop_s; return {"time": array, "inst.var": array} sampled every ``every``
        steps (after the step). ``before_step(t, system)`` may act on the FMUs (a switch)."""
        n = int(round((stop_s - start_s) / step_s))
        probes = [(name, *name.split(".", 1)) for name in record]
        out = {name: [] for name in ["time"] + record}
        for k in range(n):
            t = start_s + k * step_s
            self.transfer()
            if before_step is not None:
                before_step(t, self)
            for fmu in self.fmus.values():
                # fmpy raises FMICallException when a doStep does not return fmi2OK
                fmu.slave.doStep(currentCommunicationPoint=t, communicationStepSize=step_s)
            if (k + 1) % every == 0:
                out["time"].append(start_s + (k + 1) * step_s)
                for name, inst, var in probes:
                    out[name].append(self.fmus[inst].get(var))
        return {k: np.asarray(v, dtype=float) for k, v in out.items()}

    def close(self):
        for fmu in self.fmus.values():
            fmu.close()


_OSP_NS = {"osp": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
_OSP_TYPES = {"Real": float, "Integer": int, "String": str,
              "Boolean": lambda text: text.strip().lower() in ("true", "1")}


def read_osp(path) -> dict:
    """The parts of an OspSystemStructure.xml this master uses: base step, simulators (name,
    source, initial values) and connections -- so that fmpy and libcosim run one system."""
    import xml.etree.ElementTree as ET
    root = ET.parse(str(path)).getroot()
    step = float(root.find("osp:BaseStepSize", _OSP_NS).text)
    simulators = {}
    for sim in root.find("osp:Simulators", _OSP_NS):
        values = {}
        for iv in sim.findall("osp:InitialValues/osp:InitialValue", _OSP_NS):
            typed = iv[0]
            kind = typed.tag.split("}")[1]
            values[iv.get("variable")] = _OSP_TYPES[kind](typed.get("value"))
        simulators[sim.get("name")] = dict(source=sim.get("source"), initial_values=values)
    connections = []
    for vc in root.find("osp:Connections", _OSP_NS):
        src, dst = vc.findall("osp:Variable", _OSP_NS)
        connections.append((f"{src.get('simulator')}.{src.get('name')}",
                            f"{dst.get('simulator')}.{dst.get('name')}"))
    return dict(step_s=step, simulators=simulators, connections=connections)


def system_from_osp(path, fmu_dir, overrides: dict | None = None) -> tuple[System, float]:
    """(System, base step) for an OSP file whose sources are FMU file names in fmu_dir;
    ``overrides`` = {simulator: {variable: value}} on top of its initial values."""
    from pathlib import Path
    spec = read_osp(path)
    fmus = {}
    for name, sim in spec["simulators"].items():
        values = dict(sim["initial_values"], **(overrides or {}).get(name, {}))
        fmus[name] = Fmu(Path(fmu_dir) / sim["source"], name, values)
    return System(fmus, spec["connections"]), spec["step_s"]
