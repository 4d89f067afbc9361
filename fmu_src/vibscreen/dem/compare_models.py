"""The screen through a transient DEM run's drive, with each model of the ore: what the
supports see, window by window.

    python -m vibscreen.dem.compare_models RECORD_DIR [--csv OUT] [--png CHART]

RECORD_DIR is the run's transient record (vibscreen.dem.transient, with its family: its
force samples and configuration; the run folder is not needed). The
FMU's stepper (vibscreen.interface.build_stepper: what doStep runs) is driven with the
run's exciter speed (exciter 1, speed held per 1 ms step) and feed (the run's until its
feed stop, none after), from ``settle_s`` before the history with the decks at the
family's steady state (or, where the history starts at rest, at rest with the run's own
ore on the decks and no feed), for:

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
import dataclasses
import io
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..files import write_text_atomically

__all__ = ["drive", "compare", "by_throw", "main"]

MODELS = ("dem", "case2", "bed", "law")
QUANTITIES = ("A.F_y", "B.F_y", "A.y")


def drive(record: Path, settle_s: float = 10.0, H: float = 1e-3):
    """(times, {model: rows of OUTPUT_NAMES}) of each model driven through the run."""
    from ..dem_catalogue import load_family
    from ..interface import build_stepper, parameter_defaults
    from ..simulation import OUTPUT_NAMES
    from .config import load_config
    from .transient import exciter_phase, motion_at, read_forces
    meta = json.loads((record / "metadata.json").read_text())
    cfg = load_config(record / meta["config_path"])
    family = load_family(meta["family"], float(meta["dem_scale"]))
    table = family.reference.table
    ore = table.case1_ore()
    forces = read_forces(record)
    s = cfg.dem_scale
    t_dem = forces[:, 0]
    f_dem = forces[:, 1:4]
    t0 = float(cfg.motion_history.start_s) - settle_s
    t_end = float(t_dem[-1])
    n = int((t_end - t0) / H)
    times = t0 + H * np.arange(1, n + 1)
    speed = 2 * math.pi * motion_at(cfg, times - 0.5 * H)["speed_hz"]
    feed_on = cfg.mass_flow_kg_s * s / family.simulated_share
    # The models start as the run did: at the family's steady state where it started at
    # speed (a coast-down), at rest with the run's own bed where its history starts at
    # rest (a run-up from a coast-down's end): no feed, the DEM's ore on the decks.
    from_rest = cfg.motion_history.exciter_speed_hz[0] == 0.0
    start_ore = None
    if from_rest:
        speed[times - 0.5 * H < cfg.motion_history.start_s] = 0.0
        feed_on = 0.0
        start_ore = float(forces[0, 4])
        ore = dataclasses.replace(ore, M_ore=start_ore, I_ore=ore.I_ore * start_ore / ore.M_ore)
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
        if start_ore is not None and stepper.holdup is not None:
            stepper._set_holdup(start_ore, True)
        if model == "law" and stepper.sim._law is None:
            print(f"compare_models: family {meta['family']!r} has no regime law "
                  "(families.toml): no 'law' model", file=sys.stderr)
            continue
        rows = np.empty((n, len(OUTPUT_NAMES)))
        t = 0.0
        for k in range(n):
            tk = times[k] - H
            if model == "dem":
                if tk >= t_dem[0]:
                    f = f_dem[np.searchsorted(t_dem, tk + 0.5 * H).clip(0, len(t_dem) - 1)]
                elif from_rest:
                    f = f_dem[0]                    # the bed at rest: its weight
                else:
                    f = family.force(exciter_phase(cfg, np.array([tk + 0.5 * H])),
                                     float(family.reference_holdup_kg))[0]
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


def by_throw(law_fit: dict, rows: list[dict], edges) -> list[dict]:
    """Per window of throw number [edges[i], edges[i+1]): the windows' medians of the
    first harmonic's error of each model against the DEM (regime_fit's ``windows``), and of
    each model's A.F_y peak-to-peak (``compare``'s rows, matched by window start)."""
    pp = {round(r["t_start_s"], 9): r for r in rows}
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = [w for w in law_fit["windows"] if lo <= w["throw"] < hi and "err_law" in w]
        if not sel:
            continue
        row = dict(throw_lo=lo, throw_hi=hi, windows=len(sel),
                   exciter_hz=(min(w["exciter_hz"] for w in sel), max(w["exciter_hz"] for w in sel)),
                   dem_1X_kN=float(np.median([w["dem_1X_N"] for w in sel])) / 1e3)
        for m in ("case2", "bed", "law"):
            row[f"err_{m}"] = float(np.median([w[f"err_{m}"] for w in sel]))
        matched = [pp[k] for k in (round(w["t_start_s"], 9) for w in sel) if k in pp]
        for m in MODELS:
            vals = [r[f"{m}_A.F_y_pp"] for r in matched if f"{m}_A.F_y_pp" in r]
            row[f"{m}_AFy_pp_kN"] = float(np.median(vals)) / 1e3 if vals else None
        out.append(row)
    return out


def by_throw_markdown(table: list[dict]) -> str:
    head = ("| throw | exciter (Hz) | windows | DEM F_y 1X (kN) | 1X error: Case 2 as it was "
            "| bed as mass | the law | A.F_y pp (kN): DEM-driven | Case 2 as it was | bed "
            "| law |")
    lines = [head, "|" + "---|" * 11]
    for r in table:
        f = lambda v: "" if v is None else f"{v:.1f}"  # noqa: E731
        lines.append(f"| {r['throw_lo']:.1f}-{r['throw_hi']:.1f} | {r['exciter_hz'][0]:.1f}-"
                     f"{r['exciter_hz'][1]:.1f} | {r['windows']} | {r['dem_1X_kN']:.1f} | "
                     f"{r['err_case2']:.0%} | {r['err_bed']:.0%} | {r['err_law']:.0%} | "
                     f"{f(r['dem_AFy_pp_kN'])} | {f(r['case2_AFy_pp_kN'])} | "
                     f"{f(r['bed_AFy_pp_kN'])} | {f(r['law_AFy_pp_kN'])} |")
    return "\n".join(lines)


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
    p.add_argument("--csv", type=Path, default=None)
    p.add_argument("--png", type=Path, default=None)
    p.add_argument("--by-throw", type=float, nargs="+", default=None, metavar="EDGE",
                   help="also print the comparison per window of throw number between these "
                        "edges (with the windows' errors of --fit)")
    p.add_argument("--fit", type=Path, default=None, metavar="FIT.json",
                   help="vibscreen.dem.regime_fit's output for the record (default "
                        "RECORD_DIR/regime_law.json)")
    a = p.parse_args(argv)
    try:
        times, runs = drive(a.record)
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
    if a.by_throw:
        law_fit = json.loads((a.fit or a.record / "regime_law.json").read_text())
        print(by_throw_markdown(by_throw(law_fit, rows, a.by_throw)))
    for r in rows:
        print(f"{r['t_start_s']:7.2f} s {r['exciter_hz']:5.2f} Hz  A.F_y pp (kN): " + "  ".join(
            f"{m} {r[f'{m}_A.F_y_pp'] / 1e3:7.1f}" for m in MODELS if f"{m}_A.F_y_pp" in r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
