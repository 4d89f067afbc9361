"""A simulated hour: VibratingScreen.fmu at its defaults for 3600 s at 1 ms steps.

    python examples/one_hour.py [--duration 3600] [--step 1e-3] [--window 60]
                                [--png docs/one_hour.png] [--fmu PATH] [--set NAME=VALUE]

Drives the FMU call by call through fmpy's FMU2Slave (doStep, then getReal of the cm's
x, y, theta and the strokes) and keeps no history: every block of whole excitation
periods (63 periods = 4 s at 15.75 Hz and 1 ms) is reduced to one summary row as it
ends. Prints, for the first and the last minute, the mean position of the cm and the
stroke at A and B, their drift, the wall time and the memory (peak resident set, and
its growth from the end of minute 1 to the end, where a leak would show). Builds
dist/VibratingScreen.fmu unless --fmu names one. --duration 120 is the test's version.
"""
from __future__ import annotations

import argparse
import gc
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

READ = ("x", "y", "theta", "stroke_A", "stroke_B")   # what is read after every step
SUMMARY = ("t", "x", "y", "theta", "stroke_A", "stroke_A_min", "stroke_A_max",
           "stroke_B", "stroke_B_min", "stroke_B_max")
PROBE = ("t", "rss", "blocks")      # memory probes: time, resident set, allocated blocks


def rss_bytes() -> int:
    """Resident set of this process now (Linux /proc; 0 elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return 0


def peak_rss_bytes() -> int:
    """resource.getrusage(RUSAGE_SELF).ru_maxrss (kB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def block_length(f_hz: float, H: float, longest_s: float = 10.0):
    """(steps, periods) of the shortest whole number of periods that is a whole number of
    steps, up to longest_s; else the steps nearest the whole periods nearest 4 s (a
    block's mean then also holds up to one step's share of the oscillation)."""
    for periods in range(1, int(longest_s * f_hz) + 1):
        steps = periods / (f_hz * H)
        if abs(steps - round(steps)) <= 1e-9 * steps:
            return round(steps), periods
    periods = max(1, round(4.0 * f_hz))
    return max(1, round(periods / (f_hz * H))), periods


def set_parameters(fmu, md, overrides) -> dict:
    """Set NAME=VALUE overrides on an instantiated FMU; return all start values, typed."""
    setter = {"Real": (fmu.setReal, float), "Integer": (fmu.setInteger, int),
              "Boolean": (fmu.setBoolean, lambda s: str(s).lower() in ("true", "1")),
              "String": (fmu.setString, str)}
    var = {v.name: v for v in md.modelVariables if v.start is not None}
    values = {n: setter[v.type][1](v.start) for n, v in var.items()}
    for item in overrides:
        name, _, text = item.partition("=")
        if name not in var or var[name].causality != "parameter":
            raise SystemExit(f"--set {item!r}: {name!r} is not a parameter of the FMU")
        set_, conv = setter[var[name].type]
        values[name] = conv(text)
        set_([var[name].valueReference], [values[name]])
    return values


def run(fmu_path: Path, duration: float, H: float = 1e-3, window_s: float = 60.0,
        overrides=(), progress=True) -> dict:
    """The FMU at its defaults (or with NAME=VALUE overrides) for `duration` s: per-block
    summaries, memory probes at the end of every window (after a full garbage
    collection) and at the end, wall time."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu_path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipdir = extract(str(fmu_path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="one_hour")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    start = set_parameters(fmu, md, overrides)
    n_block, periods = block_length(start["f"], H)
    n_blocks = int(round(duration / H)) // n_block              # whole blocks only
    per_window = max(1, int(window_s / (n_block * H) + 1e-9))  # blocks in a window
    if n_blocks < 2 * per_window:
        raise SystemExit(f"--duration {duration:g} s is too short: it must hold two windows "
                         f"of {per_window} blocks of {n_block * H:g} s")
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()

    vrs = [vr[n] for n in READ]
    block = np.empty((n_block, len(READ)))       # the steps of the block under way
    # Everything kept is allocated before the run, so that the memory probes see the
    # FMU and fmpy only.
    summary = np.zeros((n_blocks, len(SUMMARY)))
    probes = np.zeros((n_blocks // per_window + 1, len(PROBE)))
    n_probes = 0
    clock_sum = 0.0      # a clock summed step by step, only to show how far it would drift
    gc_s = 0.0           # time spent in the probes' garbage collections
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    for k in range(n_blocks * n_block):
        # The communication point is k H, not a running sum of H (see clock_sum).
        fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
        clock_sum += H
        block[k % n_block] = fmu.getReal(vrs)
        if (k + 1) % n_block:
            continue
        j = k // n_block                          # a block ends: reduce it to one row
        sA, sB = block[:, 3], block[:, 4]
        summary[j] = ((k + 1) * H, *block[:, :3].mean(axis=0), np.median(sA), sA.min(),
                      sA.max(), np.median(sB), sB.min(), sB.max())
        if (j + 1) % per_window == 0 or j + 1 == n_blocks:
            t_gc = time.perf_counter()
            gc.collect()
            gc_s += time.perf_counter() - t_gc
            probes[n_probes] = ((k + 1) * H, rss_bytes(), sys.getallocatedblocks())
            n_probes += 1
            if progress:
                print(f"  t = {(k + 1) * H:7.0f} s, {time.perf_counter() - wall0:6.1f} s wall, "
                      f"resident set {probes[n_probes - 1, 1] / 2 ** 20:.2f} MB", flush=True)
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzipdir, ignore_errors=True)
    return dict(summary={c: summary[:, i] for i, c in enumerate(SUMMARY)},
                probes={c: probes[:n_probes, i] for i, c in enumerate(PROBE)},
                n_steps=n_blocks * n_block, H=H, block_steps=n_block, block_periods=periods,
                window_blocks=per_window, wall_s=wall, cpu_s=cpu, gc_s=gc_s,
                peak_rss=peak_rss_bytes(),
                clock_sum_error_s=clock_sum - n_blocks * n_block * H,
                case=start["ore_mode"], nonlinear=start["nonlinear"],
                overrides=list(overrides))


def minutes(result: dict) -> dict:
    """First and last window (a minute unless the run is shorter): means, strokes, drift,
    and the memory at the end of the first window and at the end."""
    s = result["summary"]
    w = result["window_blocks"]
    out = {}
    for name in ("x", "y", "theta"):
        a, b = s[name][:w].mean(), s[name][-w:].mean()     # whole blocks of whole periods
        out[name] = (a, b, b - a)
    for name in ("stroke_A", "stroke_B"):
        a, b = np.median(s[name][:w]), np.median(s[name][-w:])
        out[name] = (a, b, b - a)
        # the lowest single-step output of the last window (docs: stroke window edges)
        out[name + "_low"] = float(s[name + "_min"][-w:].min())
    p = result["probes"]
    out["rss"] = (p["rss"][0], p["rss"][-1], p["rss"][-1] - p["rss"][0])
    out["blocks"] = (p["blocks"][0], p["blocks"][-1], p["blocks"][-1] - p["blocks"][0])
    return out


def report(result: dict, m: dict):
    H, n = result["H"], result["n_steps"]
    window_s = result["window_blocks"] * result["block_steps"] * H
    case = {0: "empty screen", 1: "Case 1 (Table 4 ore moving with the screen)",
            2: "Case 2 (DEM table)", 3: "ore force from the inputs"}[result["case"]]
    changed = ", ".join(result["overrides"])
    print(f"{n * H:g} s simulated at {H * 1e3:g} ms steps ({n} doSteps), FMU "
          f"{'defaults' if not changed else 'with ' + changed}: {case}, "
          f"{'nonlinear' if result['nonlinear'] else 'linear'}; summaries every "
          f"{result['block_steps']} steps ({result['block_periods']} whole excitation periods)")
    print(f"{'':24s} {'first ' + format(window_s, 'g') + ' s':>14s} {'last ' + format(window_s, 'g') + ' s':>14s} "
          f"{'drift':>12s}")
    for name, label, scale, fmt in (("x", "mean x (nm)", 1e9, "14.3e"),
                                    ("y", "mean y (nm)", 1e9, "14.3e"),
                                    ("theta", "mean theta (nrad)", 1e9, "14.3e"),
                                    ("stroke_A", "stroke_A (mm)", 1e3, "14.7f"),
                                    ("stroke_B", "stroke_B (mm)", 1e3, "14.7f")):
        a, b, d = m[name]
        print(f"{label:24s} {a * scale:{fmt}} {b * scale:{fmt}} {d * scale:12.3e}")
    for name in ("stroke_A", "stroke_B"):
        a, b, _ = m[name]
        print(f"  {name} (median of the per-step outputs): last / first - 1 = {b / a - 1:.2e}; "
              f"lowest single step of the last window {m[name + '_low'] * 1e3:.6f} mm "
              f"({m[name + '_low'] / b - 1:+.1e})")
    us = result["wall_s"] / n * 1e6
    print(f"wall time {result['wall_s']:.1f} s ({us:.1f} us per step incl. getReal; CPU "
          f"{result['cpu_s']:.1f} s; {result['gc_s']:.1f} s of it in the memory probes' "
          f"garbage collections), {n * H / result['wall_s']:.0f}x real time")
    mb = 1.0 / 2 ** 20
    (r0, r1, dr), (b0, b1, db) = m["rss"], m["blocks"]
    print(f"memory: peak resident set (ru_maxrss) {result['peak_rss'] * mb:.1f} MB; after a full "
          f"garbage collection at {window_s:g} s and at the end: resident set {r0 * mb:.2f} -> "
          f"{r1 * mb:.2f} MB ({dr * mb:+.2f} MB), Python's allocated blocks {b0:.0f} -> {b1:.0f} "
          f"({db:+.0f})")
    print(f"a clock summed step by step would be {result['clock_sum_error_s']:+.2e} s off k H "
          f"at the end (the loop passes k H)")


def plot(result: dict, png: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    s = result["summary"]
    t_min = s["t"] / 60.0
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for name, colour in (("x", "C0"), ("y", "C1")):
        axes[0].semilogy(t_min, np.abs(s[name]) * 1e9, lw=0.8, color=colour, label=f"|mean {name}|")
    axes[0].set_ylabel("|mean| over a block (nm)")
    axes[0].legend(fontsize=8)
    end = np.median(s["stroke_A"][s["t"] > s["t"][-1] - 60.0])
    ppm = lambda v: (v / end - 1.0) * 1e6  # noqa: E731
    # the lowest single steps sit a hundred times further off than the blocks' medians
    # (the Case 2 table's own variation): each on its own scale
    axes[1].plot(t_min, ppm(s["stroke_A"]), lw=0.8, color="C0", label="median of the block's steps")
    axes[1].set_ylabel("median / last minute - 1 (ppm)", color="C0")
    low = axes[1].twinx()
    full = s["stroke_A_min"] > 0.0       # the first block's first period has no stroke yet
    low.plot(t_min[full], ppm(s["stroke_A_min"][full]) * 1e-4, lw=0.5, alpha=0.7, color="C1",
             label="lowest step of the block")
    low.set_ylabel("lowest step / last minute - 1 (%)", color="C1")
    axes[1].set_title("stroke_A", fontsize=9)
    p = result["probes"]
    axes[2].plot(p["t"] / 60.0, p["rss"] / 2 ** 20, "o-", ms=2, lw=0.8, color="C2")
    axes[2].set_ylabel("resident set after gc (MB)")
    axes[2].set_xlabel("simulated time (min)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"One FMU run of {s['t'][-1]:g} s at {result['H'] * 1e3:g} ms steps: "
                 f"mean position, stroke, memory (per {result['block_periods']} periods)",
                 fontsize=10)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0, help="simulated time, s")
    ap.add_argument("--step", type=float, default=1e-3, help="communication step, s")
    ap.add_argument("--window", type=float, default=60.0,
                    help="length of the first and last windows compared, s")
    ap.add_argument("--png", type=Path, default=None,
                    help="chart of mean y, stroke_A and memory per block (none by default)")
    ap.add_argument("--fmu", type=Path, default=None,
                    help="an FMU already built (default: build dist/VibratingScreen.fmu)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="change an FMU parameter, e.g. --set nonlinear=true (default: none)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    args = ap.parse_args(argv)
    if args.fmu is None:
        # built in a process of its own: the build (Cython, the compiler) would otherwise
        # set this process's peak resident set, which is meant to be the simulation's
        subprocess.run([sys.executable, str(ROOT / "build_fmu.py")], check=True)
        args.fmu = ROOT / "dist" / "VibratingScreen.fmu"
    result = run(args.fmu, args.duration, args.step, min(args.window, args.duration / 2),
                 args.set, progress=not args.quiet)
    m = minutes(result)
    report(result, m)
    if args.png is not None:
        plot(result, args.png)
    return dict(result, minutes=m)


if __name__ == "__main__":
    main()
