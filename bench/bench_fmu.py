"""FMU overhead: fmpy and libcosim on VibratingScreen.fmu against a null pythonfmu FMU, and cold start.

    taskset -c 1 python bench/bench_fmu.py [--runs 5] [--fmu dist/VibratingScreen.fmu]
                                           [--compare-fmu OTHER.fmu]

The null FMU declares exactly the same variables (names, types, causality, variability)
with pythonfmu's stock getters and a do_step that only returns True: what any pythonfmu
FMU of this interface costs under fmpy. A second null FMU, "null-fast", uses the same
value table and get_real as VibratingScreen (all outputs in one slice), so that ratio
isolates the cost of the physics and the planning. Each case is simulate_fmu over 10 s
at 1 ms communication steps (10 000 doSteps, all outputs recorded), repeated in
interleaved rounds; medians are printed. Pin it to one core (taskset -c 1) for steadier
numbers. Cold start is a fresh Python process running simulate_fmu on the .fmu file for
1 ms (one step): both FMUs are timed the same way.

Two input cases:
- constant: the FMU's defaults, no inputs: the FMU plans ahead;
- changing: Case 1, exciter 1, with F_y_ext and exciter_speed given to fmpy as a table
  (`input=`, interpolated linearly, so both change at every step, as in a plant where
  another FMU drives them); the null FMU is fed the same table. Every step is taken alone.

libcosim (libcosimpy) steps the same FMUs over 10 s at 1 ms, reading all outputs after
every step; in the changing case an override manipulator sets the two inputs before
every step. Its figure is the FMU's per-step cost against the null FMUs' in the same run:
against null-fast too, since reading every output after every step costs the stock null
FMU more than the screen, whose get_real answers them in one slice.
With --compare-fmu (an FMU built from other code, e.g. before a change) that FMU runs
interleaved beside the others, for a before/after ratio measured in the same run.

Aims (issues 4 and 12): constant inputs linear <= 1.3 x null per doStep, nonlinear <= 2.5 x;
changing inputs linear <= 1.5 x, nonlinear <= 2.0 x; cold start <= null + 0.3 s.
"""
from __future__ import annotations

import argparse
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


# The changing-input case: Case 1, unbalanced mass on the speed input (issue 12).
CHANGING_PARAMETERS = {"ore_mode": 1, "exciter": 1, "start_steady": False}


def changing_inputs(stop_s: float = STOP_S, step_s: float = STEP_S):
    """(time, F_y_ext N, exciter_speed rad/s) at every communication point: a slow run
    from 90 to 100 % of the nominal speed and a 3 Hz external force, so that both
    inputs differ at every step."""
    import numpy as np
    t = np.arange(int(round(stop_s / step_s)) + 1) * step_s
    omega = 2.0 * np.pi * 15.75
    return t, -2000.0 * np.sin(2.0 * np.pi * 3.0 * t), omega * (0.9 + 0.1 * t / stop_s)


def time_run(fmu: Path, start_values: dict, changing: bool = False) -> float:
    from fmpy import simulate_fmu
    inputs = None
    if changing:
        import numpy as np
        t, f_y, speed = changing_inputs()
        inputs = np.array(list(zip(t, f_y, speed)), dtype=[("time", float), ("F_y_ext", float),
                                                           ("exciter_speed", float)])
    t0 = time.perf_counter()
    simulate_fmu(str(fmu), stop_time=STOP_S, output_interval=STEP_S, start_values=start_values,
                 input=inputs)
    return time.perf_counter() - t0


def time_runs(fmu: Path, start_values: dict, runs: int, changing: bool = False) -> list:
    """Warm-up plus ``runs`` timed runs in a fresh process (one FMU type per process:
    several different pythonfmu binaries in one process crash at exit)."""
    code = ("import json, sys; sys.path.insert(0, %r); import bench_fmu as b; "
            "b.time_run(%r, %r, %r); print(json.dumps([b.time_run(%r, %r, %r) for _ in range(%d)]))"
            % (str(Path(__file__).parent), str(fmu), start_values, changing, str(fmu),
               start_values, changing, runs))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"timing {fmu} failed:\n{out.stderr[-3000:]}")
    import json
    return json.loads(out.stdout.strip().splitlines()[-1])


def libcosim_step_loop(fmu: str, start_values: dict, changing: bool) -> float:
    """Wall time of libcosim stepping the FMU over 10 s at 1 ms, all outputs read after
    every step; with ``changing`` the two inputs are set before every step."""
    import xml.etree.ElementTree as ET
    import zipfile
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    vr = {sv.get("name"): int(sv.get("valueReference")) for sv in root.find("ModelVariables")}
    outputs = [int(sv.get("valueReference")) for sv in root.find("ModelVariables")
               if sv.get("causality") == "output" and sv[0].tag == "Real"]
    ex = CosimExecution.from_step_size(int(round(STEP_S * 1e9)))
    index = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="s"))
    assert index >= 0
    for name, value in start_values.items():
        setter = ex.boolean_initial_value if isinstance(value, bool) else ex.integer_initial_value
        assert setter(index, vr[name], value)
    override = CosimManipulator.create_override()
    assert ex.add_manipulator(override)
    observer = CosimObserver.create_last_value()
    assert ex.add_observer(observer)
    _, f_y, speed = changing_inputs()
    f_y, speed = f_y.tolist(), speed.tolist()
    inputs = [vr["F_y_ext"], vr["exciter_speed"]]
    assert ex.step(1)
    t0 = time.perf_counter()
    for k in range(1, int(round(STOP_S / STEP_S))):
        if changing:
            override.slave_real_values(index, inputs, [f_y[k], speed[k]])
        assert ex.step(1)
        observer.last_real_values(index, outputs)
    return time.perf_counter() - t0


def libcosim_time(fmu: Path, start_values: dict, changing: bool) -> float:
    """libcosim_step_loop in a fresh process. It inherits this process's CPU affinity (run
    the benchmark pinned: libcosim's threads' speed otherwise depends on where they land,
    5-30x)."""
    code = ("import json, os, sys; sys.path.insert(0, %r); import bench_fmu as b; "
            "print(json.dumps(b.libcosim_step_loop(%r, %r, %r)), flush=True); os._exit(0)"
            % (str(Path(__file__).parent), str(fmu), start_values, changing))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"libcosim timing of {fmu} failed:\n{out.stderr[-3000:]}")
    return float(out.stdout.strip().splitlines()[-1])


def cold_start(fmu: Path) -> float:
    code = ("import time; t0 = time.perf_counter(); from fmpy import simulate_fmu; "
            f"simulate_fmu({str(fmu)!r}, stop_time=1e-3, output_interval=1e-3); "
            "print(time.perf_counter() - t0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def _report(title, cases, samples, n_steps, base_label, other_base=None):
    """Per-step medians and ranges; each screen's ratio to ``base_label`` (and, where
    given, to ``other_base``, the null FMU with VibratingScreen's getters)."""
    medians = {label: statistics.median(samples[label]) for label, *_ in cases}
    print(title)
    for label, *_ in cases:
        times = samples[label]
        print(f"  {label:44s} median {medians[label] / n_steps * 1e6:7.2f} us per step "
              f"(min {min(times) / n_steps * 1e6:.2f}, max {max(times) / n_steps * 1e6:.2f})")
    for base in (base_label, other_base):
        if base is None:
            continue
        for label, *_ in cases:
            if not label.startswith("null"):
                print(f"  ratio {label:38s} / {base.split(' ')[0].rstrip(',')} = "
                      f"{medians[label] / medians[base]:.2f} (medians), "
                      f"{min(samples[label]) / min(samples[base]):.2f} (fastest runs)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--fmu", type=Path, default=None, help="default: build into a temp dir")
    ap.add_argument("--compare-fmu", type=Path, default=None,
                    help="an FMU of other code, timed beside this one (before/after)")
    ap.add_argument("--no-libcosim", action="store_true")
    ap.add_argument("--no-cold-start", action="store_true")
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
        screens = [("VibratingScreen", fmu)]
        if args.compare_fmu is not None:
            screens.append(("compare", args.compare_fmu))
        const = [("null (stock pythonfmu getters)", null, {}, False),
                 ("null-fast (VibratingScreen's get_real)", null_fast, {}, False)]
        changing = [("null, inputs changing", null, {}, True)]
        for name, path in screens:
            const += [(f"{name} linear", path, {"nonlinear": False}, False),
                      (f"{name} nonlinear", path, {"nonlinear": True}, False)]
            changing += [(f"{name} linear, inputs changing", path,
                          dict(CHANGING_PARAMETERS, nonlinear=False), True),
                         (f"{name} nonlinear, inputs changing", path,
                          dict(CHANGING_PARAMETERS, nonlinear=True), True)]
        n_steps = int(round(STOP_S / STEP_S))
        # Rounds interleave the cases (one fresh process per case and round: a warm-up run,
        # then the timed one), so that a change of load on the machine hits all alike.
        samples = {label: [] for label, *_ in const + changing}
        for _ in range(args.runs):
            for label, path, sv, ch in const + changing:
                samples[label] += time_runs(path, sv, 1, ch)
        print(f"fmpy simulate_fmu, 10 s at 1 ms, all outputs recorded, {args.runs} interleaved runs")
        _report("constant inputs (plans ahead):", const, samples, n_steps, const[0][0],
                const[1][0])
        _report("inputs changing every step (F_y_ext, exciter_speed):", changing, samples,
                n_steps, changing[0][0])
        if not args.no_cold_start:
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
            args.no_libcosim = True
        if not args.no_libcosim:
            # null-fast too: libcosim's observer reads every output after every step, which
            # the stock getters answer one variable at a time in Python
            lc_const = [("null", null, {}, False), ("null-fast", null_fast, {}, False)] + [
                (f"{name} linear", path, {"nonlinear": False}, False) for name, path in screens]
            lc_changing = [("null, inputs changing", null, {}, True),
                           ("null-fast, inputs changing", null_fast, {}, True)]
            for name, path in screens:
                lc_changing += [(f"{name} linear, inputs changing", path,
                                 dict(CHANGING_PARAMETERS, nonlinear=False), True),
                                (f"{name} nonlinear, inputs changing", path,
                                 dict(CHANGING_PARAMETERS, nonlinear=True), True)]
            lc = {label: [] for label, *_ in lc_const + lc_changing}
            for _ in range(max(3, args.runs // 2)):
                for label, path, sv, ch in lc_const + lc_changing:
                    lc[label].append(libcosim_time(path, sv, ch))
            print(f"libcosim, 10 s at 1 ms, all outputs read every step, "
                  f"{max(3, args.runs // 2)} interleaved runs")
            _report("constant inputs:", lc_const, lc, n_steps, "null", "null-fast")
            _report("inputs changing every step:", lc_changing, lc, n_steps, lc_changing[0][0],
                    lc_changing[1][0])
        print("aims: constant linear <= 1.3, nonlinear <= 2.5; changing linear <= 1.5, "
              "nonlinear <= 2.0 times null per step")


if __name__ == "__main__":
    main()
