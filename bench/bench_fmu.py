"""FMU overhead: fmpy on VibratingScreen.fmu against a null pythonfmu FMU, and cold start.

    python bench/bench_fmu.py [--runs 5] [--fmu dist/VibratingScreen.fmu]

The null FMU declares exactly the same variables (names, types, causality, variability)
with pythonfmu's stock getters and a do_step that only returns True: what any pythonfmu
FMU of this interface costs under fmpy. A second null FMU, "null-fast", uses the same
value table and get_real as VibratingScreen (all outputs in one slice), so that ratio
isolates the cost of the physics and the planning. Each case is simulate_fmu over 10 s at 1 ms communication
steps (10 000 doSteps, all outputs recorded), repeated in interleaved rounds; medians are
printed. Pin it to one core (taskset -c 1) for steadier numbers. Cold start
is a fresh Python process running simulate_fmu on the .fmu file for 1 ms (one step),
minus nothing: both FMUs are timed the same way.

Aims (issue 4): linear <= 1.3 x null per doStep, nonlinear <= 2.5 x, cold start <= null
+ 0.3 s.
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "fmu_src"))

STOP_S, STEP_S = 10.0, 1e-3


def null_slave_source(class_name: str, fast: bool) -> str:
    """Python source of a null slave with VibratingScreen's variables (no vibscreen import)."""
    import VibratingScreen as V
    rows = [(s["name"], s["type"], s["causality"], s.get("start", 0.0)) for s in V.INTERFACE]
    lines = [
        "from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String",
        "from pythonfmu.default_experiment import DefaultExperiment",
        f"ROWS = {rows!r}",
        "",
        f"class {class_name}(Fmi2Slave):",
        "    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)",
        "",
        "    def __init__(self, **kwargs):",
        "        super().__init__(**kwargs)",
        "        self._values = []",
        "        real = []",
        "        for vr, (name, type_, causality, start) in enumerate(ROWS):",
        "            self._values.append(start if causality != 'output' else 0.0)",
        "            cls = dict(Real=Real, Integer=Integer, Boolean=Boolean, String=String)[type_]",
        "            var = 'fixed' if causality == 'parameter' else 'continuous'",
        "            self.register_variable(cls(name, causality=getattr(Fmi2Causality, causality),",
        "                                       variability=getattr(Fmi2Variability, var),",
        "                                       description=name,",
        "                                       getter=(lambda vr=vr: self._values[vr]),",
        "                                       setter=(lambda x, vr=vr: self._values.__setitem__(vr, x))),",
        "                                   nested=False)",
        "            if type_ == 'Real':",
        "                real.append(vr)",
        "        self._real_vrs = frozenset(real)",
        "        outs = [vr for vr, row in enumerate(ROWS) if row[2] == 'output']",
        "        self._out0, self._out1 = outs[0], outs[-1] + 1",
        "        self._out_vrs = list(range(self._out0, self._out1))",
        "",
        "    def do_step(self, current_time, step_size):",
        "        return True",
    ]
    if fast:
        lines += [
            "",
            "    def get_real(self, vrs):",
            "        if vrs == self._out_vrs:",
            "            return self._values[self._out0:self._out1]",
            "        v = self._values",
            "        out = [v[i] for i in vrs]",
            "        if not self._real_vrs.issuperset(vrs):",
            "            raise TypeError('not Real')",
            "        return out",
        ]
    return "\n".join(lines) + "\n"


def build_null(dest: Path, fast: bool) -> Path:
    from pythonfmu.builder import FmuBuilder
    name = "NullScreenFast" if fast else "NullScreen"
    src = dest / f"{name}.py"
    src.write_text(null_slave_source(name, fast))
    return FmuBuilder.build_FMU(src, dest=dest)


def time_run(fmu: Path, start_values: dict) -> float:
    from fmpy import simulate_fmu
    t0 = time.perf_counter()
    simulate_fmu(str(fmu), stop_time=STOP_S, output_interval=STEP_S, start_values=start_values)
    return time.perf_counter() - t0


def time_runs(fmu: Path, start_values: dict, runs: int) -> list:
    """Warm-up plus ``runs`` timed runs in a fresh process (one FMU type per process:
    several different pythonfmu binaries in one process crash at exit)."""
    code = ("import json, sys; sys.path.insert(0, %r); import bench_fmu as b; "
            "b.time_run(%r, %r); print(json.dumps([b.time_run(%r, %r) for _ in range(%d)]))"
            % (str(Path(__file__).parent), str(fmu), start_values, str(fmu), start_values, runs))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"timing {fmu} failed:\n{out.stderr[-3000:]}")
    import json
    return json.loads(out.stdout.strip().splitlines()[-1])


def libcosim_time(fmu: Path) -> float:
    """Wall time of libcosim stepping the FMU over 10 s at 1 ms, pinned to core 0 (its
    threads' speed otherwise depends on where they land, 5-30x). No outputs observed."""
    code = ("import time; from libcosimpy.CosimExecution import CosimExecution; "
            "from libcosimpy.CosimLogging import CosimLogLevel, log_output_level; "
            "from libcosimpy.CosimSlave import CosimLocalSlave; "
            "log_output_level(CosimLogLevel.ERROR); "
            "ex = CosimExecution.from_step_size(1000000); "
            f"assert ex.add_local_slave(CosimLocalSlave(fmu_path={str(fmu)!r}, instance_name='s')) >= 0; "
            "assert ex.step(1); t0 = time.perf_counter(); "
            f"assert ex.simulate_until({int(STOP_S * 1e9)}); print(time.perf_counter() - t0)")
    taskset = ["taskset", "-c", "0"] if shutil.which("taskset") else []
    out = subprocess.run(taskset + [sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"libcosim timing of {fmu} failed:\n{out.stderr[-3000:]}")
    return float(out.stdout.strip().splitlines()[-1])


def cold_start(fmu: Path) -> float:
    code = ("import time; t0 = time.perf_counter(); from fmpy import simulate_fmu; "
            f"simulate_fmu({str(fmu)!r}, stop_time=1e-3, output_interval=1e-3); "
            "print(time.perf_counter() - t0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--fmu", type=Path, default=None, help="default: build into a temp dir")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_fmu_") as tmp:
        tmp = Path(tmp)
        if args.fmu is None:
            import build_fmu
            fmu = build_fmu.build(tmp / "dist")
        else:
            fmu = args.fmu
        null = build_null(tmp, fast=False)
        null_fast = build_null(tmp, fast=True)
        cases = [("null (stock pythonfmu getters)", null, {}),
                 ("null-fast (VibratingScreen's get_real)", null_fast, {}),
                 ("VibratingScreen linear", fmu, {"nonlinear": False}),
                 ("VibratingScreen nonlinear", fmu, {"nonlinear": True})]
        medians = {}
        n_steps = int(round(STOP_S / STEP_S))
        # Rounds interleave the cases (one fresh process per case and round: a warm-up run,
        # then the timed one), so that a change of load on the machine hits all alike.
        samples = {label: [] for label, _, _ in cases}
        for _ in range(args.runs):
            for label, path, sv in cases:
                samples[label] += time_runs(path, sv, 1)
        for label, path, sv in cases:
            times = samples[label]
            medians[label] = statistics.median(times)
            print(f"{label:42s} median {medians[label]:.3f} s over {args.runs} runs "
                  f"= {medians[label] / n_steps * 1e6:.2f} us per doStep "
                  f"(min {min(times):.3f}, max {max(times):.3f})")
        base = medians[cases[0][0]]
        base_fast = medians[cases[1][0]]
        mins = {label: min(v) for label, v in samples.items()}
        for label in (cases[2][0], cases[3][0]):
            print(f"ratio {label:32s} / null = {medians[label] / base:.2f}   "
                  f"/ null-fast = {medians[label] / base_fast:.2f}   (medians)")
        # On a shared machine the medians move with other jobs' load; the fastest of the
        # interleaved runs is the least disturbed estimate of each FMU's own cost.
        for label in (cases[2][0], cases[3][0]):
            print(f"ratio {label:32s} / null = {mins[label] / mins[cases[0][0]]:.2f}   "
                  f"/ null-fast = {mins[label] / mins[cases[1][0]]:.2f}   (fastest runs)")
        cold = {}
        for label, path in (("null", null), ("VibratingScreen", fmu)):
            runs = [cold_start(path) for _ in range(max(3, args.runs // 2))]
            cold[label] = statistics.median(runs)
            print(f"cold start {label:16s} median {cold[label]:.3f} s "
                  f"(min {min(runs):.3f}, max {max(runs):.3f})")
        print(f"cold start difference VibratingScreen - null = "
              f"{cold['VibratingScreen'] - cold['null']:+.3f} s (aim <= +0.3 s)")
        try:
            import libcosimpy  # noqa: F401
        except ImportError:
            print("libcosimpy not installed: no libcosim timing")
        else:
            lc = {label: statistics.median([libcosim_time(path) for _ in range(3)])
                  for label, path in (("null", null), ("VibratingScreen", fmu))}
            print(f"libcosim (pinned to core 0), 10 s at 1 ms, median of 3: null {lc['null']:.3f} s, "
                  f"VibratingScreen linear {lc['VibratingScreen']:.3f} s, ratio "
                  f"{lc['VibratingScreen'] / lc['null']:.2f}")
        print("aims: linear <= 1.3, nonlinear <= 2.5 times null per doStep")


if __name__ == "__main__":
    main()
