"""What the neighbour search costs a DEM run: the same short continuation of a checkpoint
with several neighbour skins and bin sizes, LIGGGHTS' timing breakdown of each.

    python bench/dem_neighbour.py [--config dem_tables/configs/production_19mm.toml]
        [--checkpoint dem_tables/checkpoints/production_19mm_t150] [--cases 6 9 6:20]
        [--steps 3000] [--repeats 2] [--np 2] [--processors PX PY PZ] [--keep DIR]

A case is ``SKIN`` or ``SKIN:BIN`` in mm (no bin: LIGGGHTS' default, half the neighbour
cutoff, i.e. of the largest pair's contact distance plus the skin). Both are a matter of
speed, not of the result: a neighbour list holds every pair and every deck triangle
closer than cutoff + skin, and with ``neigh_modify delay 0`` (every 1, check yes) the
lists are rebuilt on the first step on which any particle has moved half the skin, so
they are complete as long as no particle moves half a skin in one step (the fastest, the
feed at 3.7 m/s, moves 0.37 mm; a "dangerous build", which LAMMPS counts only for a
build due one step after the previous one, cannot happen here, so the column is a sanity
check, not the evidence): every case computes the same contacts; the bins only organise
the search. A small skin rebuilds often (the feed falls at up to 3.7 m/s, 0.37 mm a step
at T/640: a rebuild every 8 steps at 6 mm); a large one carries more pairs and triangles
in every list. Large bins (41 mm = (76 + 6) / 2 mm, set by the 76 mm class) make each of
the decks' 36 774 small triangles scan many particles at every build. The table gives,
per case, the median over the repeats of the wall time per step, its parts (pair,
neighbour builds, communication, other = the fixes: the mesh neighbour lists and
contact, the deck frame's forces, the outlets), the builds per 1 000 steps and the
dangerous builds, and the ratio of the time per step to the first case's, measured in
the same session, interleaved.
Run it on quiet cores: under --np 2 anything else on
either core stalls both ranks.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen.dem.checkpoint import read_checkpoint                  # noqa: E402
from vibscreen.dem.config import load_config                          # noqa: E402
from vibscreen.dem.runner import loop_timing, run                     # noqa: E402

def parse_case(text: str) -> tuple[float, float | None]:
    """'6' -> (0.006, None), '6:20' -> (0.006, 0.020): skin and bin size in metres."""
    parts = text.split(":")
    try:
        values = [float(v) for v in parts]
    except ValueError:
        values = []
    if len(values) not in (1, 2) or not all(v > 0 and math.isfinite(v) for v in values):
        raise ValueError(f"case {text!r}: expected SKIN or SKIN:BIN, positive numbers in mm")
    return values[0] * 1e-3, (values[1] * 1e-3 if len(values) == 2 else None)


def one_run(config: Path, checkpoint: Path, skin_m: float, bin_m: float | None, steps: int,
            np_procs: int, work: Path, tag: str, processors=None) -> dict:
    start_s = read_checkpoint(checkpoint)["time_s"]
    cfg = load_config(config)
    toml = work / f"{tag}.toml"
    toml.write_text(f"base = {json.dumps(str(config.resolve()))}\n\n[run]\nname = \"neighbour_{tag}\"\n"
                    f"simulated_time_s = {start_s + steps * cfg.dt_s:.12g}\n"
                    f"neighbor_skin_m = {skin_m:.9g}\n"
                    + (f"neighbor_bin_size_m = {bin_m:.9g}\n" if bin_m else ""))
    run_dir = work / tag
    run(toml, run_dir, np_procs=np_procs, checkpoint=checkpoint, processors=processors,
        echo=lambda s: None)
    logs = sorted(run_dir.glob("seg*/log.liggghts"))
    return loop_timing(logs[-1].read_text())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=ROOT / "dem_tables/configs/production_19mm.toml")
    p.add_argument("--checkpoint", type=Path,
                   default=ROOT / "dem_tables/checkpoints/production_19mm_t150")
    p.add_argument("--cases", nargs="+", default=["6", "9", "6:20"],
                   help="SKIN or SKIN:BIN in mm")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--np", type=int, default=2, dest="np_procs")
    p.add_argument("--processors", type=int, nargs=3, metavar=("PX", "PY", "PZ"),
                   help="the MPI grid (a full bed at --np 2: 1 1 2, dem_tables/README.md)")
    p.add_argument("--keep", type=Path, default=None, help="keep the run folders here")
    a = p.parse_args(argv)
    try:
        cases = {c: parse_case(c) for c in a.cases}
    except ValueError as exc:
        p.error(str(exc))
    if a.steps < 100 or a.repeats < 1:
        p.error(f"--steps {a.steps} / --repeats {a.repeats}: expected >= 100 steps, >= 1 repeat")
    if a.keep:
        a.keep.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="dem_neighbour_", dir=a.keep))
    results: dict[str, list[dict]] = {c: [] for c in cases}
    try:
        for r in range(a.repeats):              # interleaved: drift on the machine hits all
            for c, (skin_m, bin_m) in cases.items():
                t = one_run(a.config, a.checkpoint, skin_m, bin_m, a.steps, a.np_procs, work,
                            f"case{c.replace(':', '_')}_r{r}", a.processors)
                results[c].append(t)
                print(f"  case {c}, repeat {r}: {1e3 * t['wall_s'] / t['steps']:.2f} ms/step, "
                      f"{t['builds']} builds, {t['dangerous']} dangerous", flush=True)
    finally:
        if a.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f"\n{a.checkpoint.name} + {a.steps} steps of {a.config.name}, --np {a.np_procs}, "
          f"medians of {a.repeats} (ms/step: median, with the repeats' range)"
          + (f", processors {' '.join(map(str, a.processors))}" if a.processors else ""))
    print("| skin (mm) | bin (mm) | ms/step | range | pair | neigh | comm | other | builds /1000 steps | "
          "dangerous | ratio |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    base = None
    for c, (skin_m, bin_m) in cases.items():
        rs = results[c]
        each = [1e3 * t["wall_s"] / t["steps"] for t in rs]
        per = statistics.median(each)
        part = {k: statistics.median(t["parts_s"][k] / t["steps"] for t in rs) * 1e3
                for k in ("pair", "neigh", "comm", "other")}
        builds = statistics.median(1e3 * t["builds"] / t["steps"] for t in rs)
        dangerous = max(t["dangerous"] for t in rs)
        base = per if base is None else base
        bin_mm = f"{bin_m * 1e3:g}" if bin_m else "default"
        print(f"| {skin_m * 1e3:g} | {bin_mm} | {per:.2f} | {min(each):.2f}-{max(each):.2f} | "
              f"{part['pair']:.2f} | {part['neigh']:.2f} | "
              f"{part['comm']:.2f} | {part['other']:.2f} | {builds:.1f} | {dangerous} | "
              f"{per / base:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
