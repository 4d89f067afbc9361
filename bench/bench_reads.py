"""What an observer that reads every variable after every step costs under libcosim.

    python bench/bench_reads.py [--steps 20000] [--rounds 5] [--fmu dist/VibratingScreen.fmu]

libcosim (libcosimpy) runs the screen FMU (Case 1, constant inputs, 1 ms steps) twice per
round, each in a process of its own pinned to one core (taskset, where present): with no
observer, and with libcosim's last-value observer, which reads every variable of the FMU
(all 86: parameters, inputs and outputs of every type) after every step. Prints the median
microseconds per step of each and their difference, the cost of reading every variable
(the aim: at most 10 us; the FMU's loader answers parameters and inputs itself and asks
pythonfmu for the outputs alone).
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_RUN = r'''
import json, sys, time, xml.etree.ElementTree as ET, zipfile
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
log_output_level(CosimLogLevel.ERROR)
fmu, steps, observe = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
vr = {sv.get("name"): int(sv.get("valueReference")) for sv in root.find("ModelVariables")}
ex = CosimExecution.from_step_size(1_000_000)
i = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu, instance_name="screen"))
ex.integer_initial_value(i, vr["ore_mode"], 1)
if observe:
    observer = CosimObserver.create_last_value()
    ex.add_observer(observer)
ex.step(200)                                    # warm-up
t0 = time.perf_counter()
ok = ex.step(steps)
print(json.dumps({"ok": bool(ok), "us": (time.perf_counter() - t0) / steps * 1e6}))
'''


def run(fmu: Path, steps: int, observe: bool) -> float:
    cmd = [sys.executable, "-c", _RUN, str(fmu), str(steps), "1" if observe else "0"]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", "0"] + cmd
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"bench_reads: a libcosim run failed:\n{out.stderr[-2000:]}")
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if not result["ok"]:
        raise SystemExit("bench_reads: libcosim's steps failed")
    return result["us"]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--fmu", type=Path, default=None,
                        help="the FMU (default: built now into a temporary folder)")
    a = parser.parse_args(argv)
    fmu = a.fmu
    if fmu is None:
        import tempfile
        sys.path.insert(0, str(ROOT))
        import build_fmu
        fmu = build_fmu.build(Path(tempfile.mkdtemp(prefix="bench_reads_")))
    plain, observed = [], []
    for _ in range(a.rounds):
        plain.append(run(fmu, a.steps, False))
        observed.append(run(fmu, a.steps, True))
    diffs = sorted(o - p for o, p in zip(observed, plain))
    print(f"libcosim, {a.steps} steps x {a.rounds} rounds, one core (median; range):")
    print("| run | us per step |")
    print("|---|---|")
    print(f"| no observer | {statistics.median(plain):.1f} ({min(plain):.1f}-{max(plain):.1f}) |")
    print(f"| every variable read after every step | {statistics.median(observed):.1f} "
          f"({min(observed):.1f}-{max(observed):.1f}) |")
    print(f"| the reads' cost (difference, same round) | {statistics.median(diffs):.1f} "
          f"({diffs[0]:.1f}-{diffs[-1]:.1f}) |")


if __name__ == "__main__":
    main()
