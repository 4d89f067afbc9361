"""The screen through a transient DEM run's drive, with each model of the ore: what the
supports see, window by window.

    python -m vibscreen.dem.compare_models RECORD_DIR RUN_DIR [--csv OUT] [--png CHART]

RECORD_DIR is the run's transient record (vibscreen.dem.transient, with its family). The
FMU's stepper (vibscreen.interface.build_stepper: what doStep runs) is driven with the
run's exciter speed (exciter 1, speed held per 1 ms step) and feed (the run's until its
feed stop, none after), from ``settle_s`` before the history with the decks at the
family's steady state, for:

- ``dem``: the empty screen loaded with the DEM's own force history (ore_mode 3, the
  run's force samples as F_ext, M_ext: one-way, the force the decks' imposed motion gave);
- ``case2``: Case 2 as the FMU had it: the family's tables whatever the throw;
- ``bed``: the bed as mass (Case 1, the start table's Case 1 ore);
- ``law``: Case 2 with the family's regime law (families.toml).

All without the unsimulated classes (the run had none). Per window of the record: the
peak-to-peak of A.F_y and B.F_y (the dynamic support forces), of A.y, and the stroke at A
at the window's end, for each model.
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..files import write_text_atomically

__all__ = ["drive", "compare", "main"]

MODELS = ("dem", "case2", "bed", "law")
QUANTITIES = ("A.F_y", "B.F_y", "A.y")


def drive(record: Path, run_dir: Path, settle_s: float = 10.0, H: float = 1e-3):
    """(times, {model: rows of OUTPUT_NAMES}) of each model driven through the run."""
    from ..dem_catalogue import load_family
    from ..interface import build_stepper, parameter_defaults
    from ..simulation import OUTPUT_NAMES
    from .config import load_config
    from .run_folder import read_run
    from .transient import exciter_phase, motion_at
    meta = json.loads((record / "metadata.json").read_text())
    info = json.loads((run_dir / "run_info.json").read_text())
    cfg = load_config(info["config_path"])
    family = load_family(meta["family"], float(meta["dem_scale"]))
    table = family.reference.table
    ore = table.case1_ore()
    data = read_run(run_dir)
    s = cfg.dem_scale
    t_dem = data.t_center_s
    f_dem = np.column_stack([-s * data.fx_dem_n, s * data.fy_dem_n, -s * data.mz_dem_nm])
    t0 = float(cfg.motion_history.start_s) - settle_s
    t_end = float(t_dem[-1])
    n = int((t_end - t0) / H)
    times = t0 + H * np.arange(1, n + 1)
    speed = 2 * math.pi * motion_at(cfg, times - 0.5 * H)["speed_hz"]
    feed_on = cfg.mass_flow_kg_s * s / family.simulated_share
    values = {**parameter_defaults(), "exciter": 1, "start_steady": True,
              "carry_unsimulated": False, "h_max": 5e-4}
    runs = {}
    for model in MODELS:
        v = dict(values)
        if model == "dem":
            v["ore_mode"] = 3
        elif model == "bed":
            v.update(ore_mode=1, M_ore=ore.M_ore, I_ore=ore.I_ore, a_ore=ore.a_ore,
                     h_ore=ore.h_ore)
        if model == "case2":
            v["ore_regimes"] = False
        stepper, _ = build_stepper(v, feed_on)
        if model == "law" and stepper.sim._law is None:
            print(f"compare_models: family {meta['family']!r} has no regime law "
                  "(families.toml): no 'law' model", file=sys.stderr)
            continue
        rows = np.empty((n, len(OUTPUT_NAMES)))
        t = 0.0
        for k in range(n):
            tk = times[k] - H
            if model == "dem":
                f = (f_dem[np.searchsorted(t_dem, tk + 0.5 * H).clip(0, len(t_dem) - 1)]
                     if tk >= t_dem[0] else family.force(
                         exciter_phase(cfg, np.array([tk + 0.5 * H])), float(family.reference_holdup_kg))[0])
                inputs = [float(f[0]), float(f[1]), float(f[2]), float(speed[k])]
            else:
                inputs = [0.0, 0.0, 0.0, float(speed[k])]
            feed = feed_on if (cfg.feed_stop_s is None or times[k] <= cfg.feed_stop_s) else 0.0
            rows[k] = stepper.step(t, H, inputs, feed)
            t += H
        runs[model] = rows
    return times, runs


def compare(record: Path, times, runs) -> list[dict]:
    from ..simulation import OUTPUT_NAMES as OUTPUTS
    with open(record / "windows.csv", newline="") as fh:
        windows = list(csv.DictReader(fh))
    idx = {q: OUTPUTS.index(q) for q in QUANTITIES + ("stroke_A",)}
    out = []
    for w in windows:
        a, b = float(w["t_start_s"]), float(w["t_end_s"])
        sel = (times > a) & (times <= b)
        if sel.sum() < 10:
            continue
        row = dict(t_start_s=a, t_end_s=b, exciter_hz=float(w["exciter_hz"]))
        for model, rows in runs.items():
            for q in QUANTITIES:
                row[f"{model}_{q}_pp"] = float(np.ptp(rows[sel, idx[q]]))
            row[f"{model}_stroke_A"] = float(rows[np.flatnonzero(sel)[-1], idx["stroke_A"]])
        out.append(row)
    return out


def plot(rows, path: Path, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([0.5 * (r["t_start_s"] + r["t_end_s"]) for r in rows])
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    styles = dict(dem="k-", case2="r:", bed="b--", law="g-")
    for k, (q, scale, unit) in enumerate((("A.F_y", 1e-3, "kN"), ("B.F_y", 1e-3, "kN"),
                                          ("A.y", 1e3, "mm"))):
        for m in MODELS:
            if f"{m}_{q}_pp" in rows[0]:
                ax[k].plot(t, [r[f"{m}_{q}_pp"] * scale for r in rows], styles[m], label=m)
        ax[k].set_ylabel(f"{q} peak-to-peak ({unit})")
        ax[k].legend(fontsize=8)
    ax[2].set_xlabel("DEM time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.compare_models",
                                description=__doc__.splitlines()[0])
    p.add_argument("record", type=Path)
    p.add_argument("run_dir", type=Path)
    p.add_argument("--csv", type=Path, default=None)
    p.add_argument("--png", type=Path, default=None)
    a = p.parse_args(argv)
    try:
        times, runs = drive(a.record, a.run_dir)
    except (OSError, ValueError, KeyError) as e:
        print(f"compare_models: {e}", file=sys.stderr)
        return 2
    rows = compare(a.record, times, runs)
    if a.csv:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
        write_text_atomically(a.csv, buf.getvalue())
    if a.png:
        plot(rows, a.png, "the screen through the DEM coast-down: support forces per window")
    for r in rows:
        print(f"{r['t_start_s']:7.2f} s {r['exciter_hz']:5.2f} Hz  A.F_y pp (kN): " + "  ".join(
            f"{m} {r[f'{m}_A.F_y_pp'] / 1e3:7.1f}" for m in MODELS if f"{m}_A.F_y_pp" in r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
