"""A discarded step retried under libcosim (libcosimpy): run the screen (Case 1) 5 steps of
1 ms, set F_x_ext to NaN with an override manipulator, take a step (libcosim reports it
failed), set the input back to 0, take 3 more steps; a twin execution takes 8 steps with
nothing overridden. Prints JSON: the failed step's result, the retries', both executions'
times and states.

    python tests/libcosim_retry.py FMU
"""
import json
import math
import sys
import xml.etree.ElementTree as ET
import zipfile


def main():
    fmu = sys.argv[1]
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    vr = {sv.get("name"): int(sv.get("valueReference")) for sv in root.find("ModelVariables")}
    state_vrs = [vr[n] for n in ("x", "y", "theta", "v_x", "v_y", "v_theta", "stroke_A")]

    def execution(name):
        ex = CosimExecution.from_step_size(1_000_000)
        index = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name=name))
        if index < 0 or not ex.integer_initial_value(index, vr["ore_mode"], 1):
            raise SystemExit("libcosim: could not add and set up the screen")
        manipulator = CosimManipulator.create_override()
        observer = CosimObserver.create_last_value()
        if not (ex.add_manipulator(manipulator) and ex.add_observer(observer)):
            raise SystemExit("libcosim: add_manipulator or add_observer failed")
        return ex, index, manipulator, observer

    ex, index, manipulator, observer = execution("screen")
    if not all(ex.step(1) for _ in range(5)):
        raise SystemExit("libcosim: the first 5 steps failed")
    manipulator.slave_real_values(index, [vr["F_x_ext"]], [math.nan])
    bad_step = ex.step(1)
    manipulator.slave_real_values(index, [vr["F_x_ext"]], [0.0])
    retried = [ex.step(1) for _ in range(3)]
    twin, twin_index, _, twin_observer = execution("twin")
    if not all(twin.step(1) for _ in range(8)):
        raise SystemExit("libcosim: the twin's steps failed")
    print(json.dumps(dict(
        bad_step=bool(bad_step), retried=[bool(r) for r in retried],
        time_ns=ex.status().current_time, twin_time_ns=twin.status().current_time,
        state=list(observer.last_real_values(index, state_vrs)),
        twin_state=list(twin_observer.last_real_values(twin_index, state_vrs)))))


if __name__ == "__main__":
    main()
