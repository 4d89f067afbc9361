"""Wall time per simulated second of the two plant examples, under the fmpy master and libcosim.

    taskset -c 1 python bench/bench_plant.py [--runs 3] [--stop-circuit 10] [--stop-startup 12]
                                             [--fmu-dir DIR] [--compare-dir DIR]

- circuit: examples/crushing_circuit.py's system (feeder -> screen, Case 2 -> crusher, from
  examples/plant/OspSystemStructure.xml), recording its signals every 2 steps as the example
  does; the screen's inputs are the feeder's rate (every step during the ramp), which does
  not touch the dynamics, so its plans run on.
- startup: examples/startup_shutdown.py's system (motor -> linear and nonlinear screens,
  exciter 1, Case 1), the motor switched off halfway; the screens' exciter_speed changes at
  every step, so each screen takes every step alone.

Each case runs in a fresh process (pythonfmu binds a process to the first FMU's modules:
two builds of VibratingScreen cannot share one), the timed part is the stepping loop only
(FMUs loaded and initialised before). With --compare-dir (a folder of FMUs built from
other code, e.g. before a change) both folders run interleaved, round by round, and the
ratio of the medians is printed. Inherits the CPU affinity it is started with (pin it).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "examples" / "plant"
STEP_S = 1e-3
CASES = ("circuit/fmpy", "circuit/libcosim", "startup/fmpy", "startup/libcosim")


# a fixed table, not the FMU's default: builds of other code (--compare-dir) may default to
# another one, and the circuit's cost does not depend on which table it replays
CIRCUIT_TABLE = "production"


def circuit_fmpy(fmu_dir: Path, stop_s: float) -> float:
    sys.path[:0] = [str(PLANT), str(ROOT / "examples")]
    import crushing_circuit
    from master import system_from_osp
    osp = crushing_circuit.write_osp(fmu_dir, {"screen": {"dem_table": CIRCUIT_TABLE}})
    system, step_s = system_from_osp(osp, fmu_dir)
    try:
        t0 = time.perf_counter()
        system.run(stop_s, step_s, crushing_circuit.RECORD, every=2)
        return time.perf_counter() - t0
    finally:
        system.close()


def circuit_libcosim(fmu_dir: Path, stop_s: float) -> float:
    sys.path[:0] = [str(PLANT), str(ROOT / "examples")]
    import crushing_circuit
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    osp = crushing_circuit.write_osp(fmu_dir, {"screen": {"dem_table": CIRCUIT_TABLE}})
    ex = CosimExecution.from_osp_config_file(str(osp))
    observer = CosimObserver.create_last_value()
    assert ex.add_observer(observer)
    probes = _probes(ex, crushing_circuit.RECORD)
    return _step_libcosim(ex, observer, probes, stop_s, every=2)


def _startup_screens():
    return dict(exciter=1, ore_mode=1, start_steady=False)


def startup_fmpy(fmu_dir: Path, stop_s: float) -> float:
    sys.path[:0] = [str(PLANT), str(ROOT / "examples")]
    import startup_shutdown
    from master import Fmu, System
    screen = _startup_screens()
    system = System(
        fmus={"motor": Fmu(fmu_dir / "ExciterMotor.fmu", "motor"),
              "linear": Fmu(fmu_dir / "VibratingScreen.fmu", "linear", dict(screen, nonlinear=False)),
              "nonlinear": Fmu(fmu_dir / "VibratingScreen.fmu", "nonlinear", dict(screen, nonlinear=True))},
        connections=[("motor.speed", "linear.exciter_speed"),
                     ("motor.speed", "nonlinear.exciter_speed")])
    t_off = 0.5 * stop_s

    def switch(t, sys_):
        if t >= t_off - 1e-12:
            sys_.fmus["motor"].set("switched_on", False)

    record = ["motor.speed", "motor.power"] + [f"{m}.{q}" for m in ("linear", "nonlinear")
                                               for q, *_ in startup_shutdown.QUANTITIES]
    try:
        t0 = time.perf_counter()
        system.run(stop_s, STEP_S, record, before_step=switch)
        return time.perf_counter() - t0
    finally:
        system.close()


def startup_libcosim(fmu_dir: Path, stop_s: float) -> float:
    sys.path[:0] = [str(PLANT), str(ROOT / "examples")]
    import startup_shutdown
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    ex = CosimExecution.from_step_size(int(round(STEP_S * 1e9)))
    index = {name: ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu_dir / fmu), instance_name=name))
             for name, fmu in (("motor", "ExciterMotor.fmu"), ("linear", "VibratingScreen.fmu"),
                               ("nonlinear", "VibratingScreen.fmu"))}
    assert min(index.values()) >= 0
    refs = _references(ex)
    for name in ("linear", "nonlinear"):
        for var, value in dict(_startup_screens(), nonlinear=name == "nonlinear").items():
            setter = ex.boolean_initial_value if isinstance(value, bool) else ex.integer_initial_value
            assert setter(index[name], refs[(name, var)], value)
        # returns libcosim's C status, 0 on success
        assert ex.connect_real_variables(index["motor"], refs[("motor", "speed")],
                                         index[name], refs[(name, "exciter_speed")]) == 0
    switch = CosimManipulator.create_override()
    assert ex.add_manipulator(switch)
    observer = CosimObserver.create_last_value()
    assert ex.add_observer(observer)
    record = ["motor.speed", "motor.power"] + [f"{m}.{q}" for m in ("linear", "nonlinear")
                                               for q, *_ in startup_shutdown.QUANTITIES]
    probes = _probes(ex, record)
    half = int(round(0.5 * stop_s / STEP_S)) * STEP_S
    elapsed = _step_libcosim(ex, observer, probes, half, every=1)
    assert switch.slave_boolean_values(index["motor"], [refs[("motor", "switched_on")]], [False])
    return elapsed + _step_libcosim(ex, observer, probes, stop_s - half, every=1)


def _references(ex) -> dict:
    refs = {}
    for info in ex.slave_infos():
        for v in ex.slave_variables(info.index):
            refs[(info.name.decode(), v.name.decode())] = v.reference
    return refs


def _probes(ex, names):
    index = {info.name.decode(): info.index for info in ex.slave_infos()}
    refs = _references(ex)
    probes = {}
    for name in names:
        sim, var = name.split(".", 1)
        probes.setdefault(index[sim], []).append(refs[(sim, var)])
    return probes


def _step_libcosim(ex, observer, probes, duration_s, every):
    n = int(round(duration_s / STEP_S))
    t0 = time.perf_counter()
    for _ in range(every, n + 1, every):
        assert ex.step(every)
        for slave, refs in probes.items():
            observer.last_real_values(slave, refs)
    return time.perf_counter() - t0


RUNNERS = {"circuit/fmpy": circuit_fmpy, "circuit/libcosim": circuit_libcosim,
           "startup/fmpy": startup_fmpy, "startup/libcosim": startup_libcosim}


def child(case: str, fmu_dir: Path, stop_s: float):
    import os
    if case.endswith("libcosim"):
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        log_output_level(CosimLogLevel.ERROR)
    elapsed = RUNNERS[case](fmu_dir, stop_s)
    print(json.dumps(elapsed), flush=True)
    # pythonfmu 0.7 frees its interpreter state twice at exit (docs/fmu.md): skip that
    os._exit(0)


def time_case(case: str, fmu_dir: Path, stop_s: float) -> float:
    out = subprocess.run([sys.executable, __file__, "--child", case, str(fmu_dir), repr(stop_s)],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{case} on {fmu_dir} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--stop-circuit", type=float, default=10.0, help="simulated s")
    ap.add_argument("--stop-startup", type=float, default=12.0, help="simulated s")
    ap.add_argument("--fmu-dir", type=Path, default=None, help="default: build into a temp dir")
    ap.add_argument("--compare-dir", type=Path, default=None,
                    help="FMUs of other code (ExciterMotor, Feeder, Crusher, VibratingScreen)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--child", nargs=3, metavar=("CASE", "FMU_DIR", "STOP_S"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        case, fmu_dir, stop_s = args.child
        return child(case, Path(fmu_dir), float(stop_s))
    with tempfile.TemporaryDirectory(prefix="bench_plant_") as tmp:
        fmu_dir = args.fmu_dir
        if fmu_dir is None:
            sys.path[:0] = [str(PLANT), str(ROOT)]
            from build_plant import build_plant
            fmu_dir = Path(tmp)
            build_plant(fmu_dir)
        dirs = {"this": Path(fmu_dir)}
        if args.compare_dir is not None:
            dirs["compare"] = args.compare_dir
        cases = args.cases.split(",")
        stops = {c: args.stop_circuit if c.startswith("circuit") else args.stop_startup for c in cases}
        samples = {(c, d): [] for c in cases for d in dirs}
        for _ in range(args.runs):                       # interleaved rounds
            for c in cases:
                for d, path in dirs.items():
                    samples[(c, d)].append(time_case(c, path, stops[c]) / stops[c])
        print(f"wall time per simulated second, 1 ms steps, median of {args.runs} interleaved runs "
              "(min-max)")
        for c in cases:
            line = f"{c:18s}"
            for d in dirs:
                v = samples[(c, d)]
                line += f"  {d}: {statistics.median(v):.3f} s ({min(v):.3f}-{max(v):.3f})"
            if "compare" in dirs:
                ratio = statistics.median(samples[(c, "this")]) / statistics.median(samples[(c, "compare")])
                line += f"  this / compare = {ratio:.2f}"
            print(line, flush=True)


if __name__ == "__main__":
    main()
