"""Run an FMU with libcosimpy (DNV's libcosim, a C++ importer on FMI Library) and print JSON.

    python tests/libcosim_run.py FMU STOP_S STEP_S START_VALUES_JSON OUTPUT_NAMES_JSON

Prints {"time": [...], "<name>": [...], ...} sampled after every step. Run in its own
process (the tests pin it to one core with taskset): libcosim unpacks its own copy of the
FMU binary, and its threads' speed depends on the core they land on.
"""
import json
import sys
import xml.etree.ElementTree as ET
import zipfile


def main():
    fmu, stop_s, step_s, start_json, names_json = sys.argv[1:6]
    stop_s, step_s = float(stop_s), float(step_s)
    start_values, names = json.loads(start_json), json.loads(names_json)
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    vr, kind = {}, {}
    for sv in root.find("ModelVariables"):
        vr[sv.get("name")] = int(sv.get("valueReference"))
        kind[sv.get("name")] = sv[0].tag
    step_ns = int(round(step_s * 1e9))
    n = int(round(stop_s / step_s))
    ex = CosimExecution.from_step_size(step_ns)
    index = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="screen"))
    if index < 0:
        raise SystemExit("libcosim: add_local_slave failed")
    setters = {"Real": ex.real_initial_value, "Integer": ex.integer_initial_value,
               "Boolean": ex.boolean_initial_value, "String": ex.string_initial_value}
    for name, value in start_values.items():
        cast = {"Real": float, "Integer": int, "Boolean": bool, "String": str}[kind[name]]
        if not setters[kind[name]](index, vr[name], cast(value)):
            raise SystemExit(f"libcosim: setting the initial value of {name} failed")
    observer = CosimObserver.create_last_value()
    if not ex.add_observer(observer):
        raise SystemExit("libcosim: add_observer failed")
    refs = [vr[name] for name in names]
    out = {"time": []}
    out.update({name: [] for name in names})
    for k in range(n):
        if not ex.step(1):
            raise SystemExit(f"libcosim: step {k + 1} failed")
        values = observer.last_real_values(index, refs)
        out["time"].append((k + 1) * step_ns * 1e-9)
        for name, v in zip(names, values):
            out[name].append(v)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
