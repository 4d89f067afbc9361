"""What one library step costs, Case 1 against Case 2, with inputs changing every step.

    python bench/bench_step.py [--steps 20000] [--rounds 5] [--paths compiled python]

The FMU's Stepper (vibscreen.stepper) is driven as an FMU's doStep drives it, 1 ms steps
with F_y_ext changing every step (so each step is taken alone, no plan): Case 1 (ore
moving with the screen) and Case 2 (the default DEM family at the production feed), each
path (the compiled kernel and kernel.py as Python) in a process of its own, rounds
interleaved. Prints the median microseconds per step and the ratio Case 2 / Case 1 of
each path (the aim: at most 1.3 on the compiled path).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_ROUND = r'''
import json, math, sys, time
sys.path.insert(0, sys.argv[1])
from vibscreen import native
from vibscreen.interface import build_stepper, parameter_defaults
n = int(sys.argv[2])
out = {"compiled": native.compiled}
for case, ore_mode in (("case1", 1), ("case2", 2)):
    stepper, _ = build_stepper({**parameter_defaults(), "ore_mode": ore_mode})
    feed = 260.77                             # the production feed, kg/s
    t, H = 0.0, 1e-3
    for k in range(200):                      # warm-up
        stepper.step(t, H, [0.0, 100.0 * math.sin(0.1 * k), 0.0, 0.0], feed)
        t += H
    t0 = time.perf_counter()
    for k in range(n):
        stepper.step(t, H, [0.0, 100.0 * math.sin(0.1 * k), 0.0, 0.0], feed)
        t += H
    out[case] = (time.perf_counter() - t0) / n * 1e6
print(json.dumps(out))
'''


def one_round(path: str, steps: int) -> dict:
    env = {**os.environ, "VIBSCREEN_NATIVE": "1" if path == "compiled" else "0"}
    run = subprocess.run([sys.executable, "-c", _ROUND, str(ROOT / "fmu_src"), str(steps)],
                         capture_output=True, text=True, env=env, timeout=1800)
    if run.returncode != 0:
        raise SystemExit(f"bench_step: the {path} round failed:\n{run.stderr[-2000:]}")
    out = json.loads(run.stdout)
    if out["compiled"] != (path == "compiled"):
        raise SystemExit(f"bench_step: the {path} round ran the other path")
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--paths", nargs="+", default=["compiled", "python"],
                        choices=["compiled", "python"])
    a = parser.parse_args(argv)
    results = {p: [] for p in a.paths}
    for _ in range(a.rounds):
        for p in a.paths:
            results[p].append(one_round(p, a.steps))
    print(f"library step, inputs changing every step, {a.steps} steps x {a.rounds} rounds "
          "(median, range of the ratio):")
    print("| path | Case 1 (us/step) | Case 2 (us/step) | Case 2 / Case 1 |")
    print("|---|---|---|---|")
    for p, rounds in results.items():
        c1 = statistics.median(r["case1"] for r in rounds)
        c2 = statistics.median(r["case2"] for r in rounds)
        ratios = sorted(r["case2"] / r["case1"] for r in rounds)
        print(f"| {p} | {c1:.2f} | {c2:.2f} | {statistics.median(ratios):.3f} "
              f"[{ratios[0]:.3f}-{ratios[-1]:.3f}] |")


if __name__ == "__main__":
    main()
