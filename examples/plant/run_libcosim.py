"""Run an OspSystemStructure.xml with libcosimpy (DNV's libcosim) and print JSON.

    python examples/plant/run_libcosim.py OSP_FILE STOP_S EVERY NAMES_JSON

NAMES are "simulator.variable" (Real); they are sampled every EVERY base steps, after the
step. Run in a process of its own: libcosim loads its own copies of the FMUs' binaries.
"""
import json
import sys


def main():
    osp, stop_s, every, names_json = sys.argv[1:5]
    stop_s, every, names = float(stop_s), int(every), json.loads(names_json)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_osp_config_file(osp)
    observer = CosimObserver.create_last_value()
    if not ex.add_observer(observer):
        raise SystemExit("libcosim: add_observer failed")
    index = {}
    refs = {}
    for info in ex.slave_infos():
        index[info.name.decode()] = info.index
    for info_name, slave in index.items():
        for v in ex.slave_variables(slave):
            refs[(info_name, v.name.decode())] = v.reference
    probes = []
    for name in names:
        sim, var = name.split(".", 1)
        if (sim, var) not in refs:
            raise SystemExit(f"libcosim: no variable {var!r} in simulator {sim!r}")
        probes.append((name, index[sim], refs[(sim, var)]))
    import xml.etree.ElementTree as ET
    ns = {"osp": "http://opensimulationplatform.com/MSMI/OSPSystemStructure"}
    step_s = float(ET.parse(osp).getroot().find("osp:BaseStepSize", ns).text)
    n = int(round(stop_s / step_s))
    out = {"time": []}
    out.update({name: [] for name in names})
    for k in range(every, n + 1, every):
        if not ex.step(every):
            raise SystemExit(f"libcosim: stepping to step {k} failed")
        out["time"].append(k * step_s)
        for name, slave, ref in probes:
            out[name].append(observer.last_real_values(slave, [ref])[0])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
