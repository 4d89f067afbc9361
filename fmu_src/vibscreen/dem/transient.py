"""A transient DEM run, window by window: what the ore did to the screen while the decks'
motion changed (a coast-down, a run-up), and what the models of the FMU make of the same
motion.

    python -m vibscreen.dem.transient RUN OUT_DIR [--png CHART]

The run's deck motion is its configuration's: the harmonic motion, then its history
(vibscreen.dem.motion_history), whose exciter speed gives the exciter's phase (angle 0
at the DEM's t = 0, as in the tables). Windows: whole exciter revolutions of at least
``window_s`` (0.25 s); where a revolution takes longer than ``max_window_s`` (1 s, the
exciter below 1 Hz) windows of ``window_s`` without a first harmonic. Per window, full
machine, model frame (vibscreen.dem_table's conversion):

- the throw number at the upper deck's feed and discharge ends: the amplitude of the
  deck-normal acceleration over the window (half its range) over g cos(beta), from the
  motion the decks were given;
- the DEM's mean force and its first harmonic at the exciter's phase (amplitude of
  F_y's component along e^{i phase}), its F_y range, the ore on the decks and its rate of
  change;
- the same of two models at the DEM's own ore on the decks: the bed as mass moving with
  the decks (Case 1: the ore at the cm and radius of gyration of the start table's bed,
  -m (a of its cm + g)), and Case 2 as the FMU had it (the start family's force by
  exciter phase at that holdup, whatever the decks do); and the ore the FMU's holdup law
  would have on the decks (the feed held until the run's feed stop, none after).

``OUT_DIR`` gets ``windows.csv`` (one row per window, the columns below),
``forces.csv.gz`` (the DEM's force samples, model frame, full machine: what
vibscreen.dem.compare_models drives the screen with, so that the record alone repeats the
comparison) and ``metadata.json`` (the run, the settings, the models' inputs).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..files import write_bytes_atomically, write_text_atomically
from .config import DemConfig, load_config
from .run_folder import read_run

__all__ = ["exciter_phase", "deck_end_throw", "windows", "main", "COLUMNS", "FORCE_COLUMNS",
           "read_forces"]

G = 9.81
COLUMNS = ("t_start_s", "t_end_s", "exciter_hz", "revolutions", "throw_feed", "throw_discharge",
           "ore_kg", "ore_rate_kg_s", "dem_Fx_mean_N", "dem_Fy_mean_N", "dem_M_mean_Nm",
           "dem_Fy_1X_N", "dem_Fy_1X_deg", "dem_Fy_min_N", "dem_Fy_max_N", "bed_Fy_mean_N",
           "bed_Fy_1X_N", "bed_Fy_1X_deg", "bed_Fy_min_N", "bed_Fy_max_N", "table_Fy_mean_N",
           "table_Fy_1X_N", "table_Fy_1X_deg", "fmu_ore_kg")
FORCE_COLUMNS = ("t_s", "Fx_N", "Fy_N", "Mz_Nm", "ore_kg")
FORCES_FILE = "forces.csv.gz"


def motion_at(cfg: DemConfig, t: np.ndarray) -> dict:
    """theta, a_x, a_y, alpha (DEM frame) and the exciter speed (Hz) the decks had at t:
    the harmonic motion before the history, the history (linear between samples) after."""
    from .coastdown import _harmonic_accelerations
    out = _harmonic_accelerations(cfg, t)
    speed = np.full(t.size, cfg.frequency_hz)
    hist = cfg.motion_history
    if hist is not None:
        ht = np.asarray(hist.t_s)
        on = t >= ht[0]
        for j, col in enumerate((hist.theta_rad, hist.a_x_m_s2, hist.a_y_m_s2,
                                 hist.alpha_rad_s2)):
            out[on, j] = np.interp(t[on], ht, np.asarray(col))
        speed[on] = np.interp(t[on], ht, np.asarray(hist.exciter_speed_hz))
    return dict(theta=out[:, 0], a_x=out[:, 1], a_y=out[:, 2], alpha=out[:, 3],
                speed_hz=speed)


def exciter_phase(cfg: DemConfig, t: np.ndarray) -> np.ndarray:
    """The exciter's angle at t (increasing t): 2 pi f t before the history, then the
    integral of its speed (trapezoids on its samples, exact for the piecewise-linear speed)."""
    t = np.asarray(t, dtype=float)
    om = 2.0 * math.pi * cfg.frequency_hz
    hist = cfg.motion_history
    if hist is None:
        return om * t
    ht = np.asarray(hist.t_s)
    hw = 2.0 * math.pi * np.asarray(hist.exciter_speed_hz)
    knots = om * ht[0] + np.concatenate(([0.0], np.cumsum(0.5 * (hw[1:] + hw[:-1])
                                                           * np.diff(ht))))
    out = om * t
    on = t >= ht[0]
    k = np.clip(np.searchsorted(ht, t[on], side="right") - 1, 0, ht.size - 2)
    dt = t[on] - ht[k]
    slope = (hw[k + 1] - hw[k]) / (ht[k + 1] - ht[k])
    out[on] = knots[k] + hw[k] * dt + 0.5 * slope * dt * dt
    return out


def deck_end_throw(cfg: DemConfig, motion: dict) -> tuple[np.ndarray, np.ndarray]:
    """The deck-normal acceleration over g cos(beta) at the upper deck's feed and
    discharge ends (rigid decks, small rotation: a_P = a_C + alpha k x (P - C))."""
    b = cfg.slope_rad
    n = (math.sin(b), math.cos(b))          # the deck's normal, DEM frame (deck falls in +x)
    xd = cfg.upper.discharge_x_m
    out = []
    for px, py in ((0.0, cfg.upper.y_feed_m), (xd, cfg.upper.y_feed_m - xd * math.tan(b))):
        ax = motion["a_x"] - motion["alpha"] * (py - cfg.cm_y_m)
        ay = motion["a_y"] + motion["alpha"] * (px - cfg.cm_x_m)
        out.append((n[0] * ax + n[1] * ay) / (G * math.cos(b)))
    return out[0], out[1]


def _window_edges(cfg, t, phase, window_s, max_window_s):
    edges = [(t[0], None)]
    i = 0
    while True:
        t_a = edges[-1][0]
        if t_a + window_s > t[-1]:
            break
        ph_a = np.interp(t_a, t, phase)
        rev = max(1, math.ceil((np.interp(t_a + window_s, t, phase) - ph_a) / (2 * math.pi)))
        target = ph_a + 2 * math.pi * rev
        if target > phase[-1]:
            t_b, rev = t_a + window_s, None
        else:
            t_b = float(np.interp(target, phase, t))
            if t_b - t_a > max_window_s:
                t_b, rev = t_a + window_s, None
        if t_b > t[-1]:
            break
        edges[-1] = (t_a, rev)
        edges.append((t_b, None))
        i += 1
    return edges[:-1], edges[-1][0]


def windows(run_dir: Path, cfg: DemConfig, family_name=None, window_s: float = 0.25,
            max_window_s: float = 1.0) -> list[dict]:
    """The windows of a run (COLUMNS). ``family_name``: the table family the run's start
    belongs to (its reference table's bed for the bed-as-mass model, its force and holdup
    law for Case 2 as the FMU had it)."""
    from ..loading import BedMass
    s = cfg.dem_scale
    t, fx, fy, mz, ore = model_frame_forces(run_dir, cfg).T
    motion = motion_at(cfg, t)
    phase = exciter_phase(cfg, t)
    throw_feed, throw_dis = deck_end_throw(cfg, motion)
    bed_fy = table_fy = fmu_ore = None
    if family_name is not None:
        from ..dem_catalogue import load_family
        from ..products import FamilyHoldup
        family = load_family(family_name, s)
        table = family.reference.table
        screen, _ = table.screen()
        bed = BedMass.of_ore(screen, table.case1_ore())
        # the bed's cm from the empty cm in the DEM frame: x mirrored
        a_y_bed = motion["a_y"] + motion["alpha"] * (-bed.r_x_m)
        bed_fy = -ore * (a_y_bed + G)
        table_fy = family.force(phase, ore)[:, 1]
        holdup = FamilyHoldup(family, mass_kg=float(ore[0]))
        feed = holdup.outflow_kg_s(float(ore[0])) / holdup.simulated_share
        fmu_ore = np.empty(t.size)
        fmu_ore[0] = holdup.mass_kg
        for k in range(1, t.size):
            on = cfg.feed_stop_s is None or t[k] <= cfg.feed_stop_s
            holdup.advance(t[k] - t[k - 1], feed if on else 0.0)
            fmu_ore[k] = holdup.mass_kg
    rows = []
    edges, _ = _window_edges(cfg, t, phase, window_s, max_window_s)
    bounds = [e[0] for e in edges] + [None]
    for k, (t_a, rev) in enumerate(edges):
        t_b = bounds[k + 1] if bounds[k + 1] is not None else t_a + window_s
        sel = (t >= t_a) & (t < t_b)
        if sel.sum() < 4:
            continue
        row = dict(t_start_s=t_a, t_end_s=t_b, exciter_hz=float(motion["speed_hz"][sel].mean()),
                   revolutions=rev, throw_feed=0.5 * float(np.ptp(throw_feed[sel])),
                   throw_discharge=0.5 * float(np.ptp(throw_dis[sel])),
                   ore_kg=float(ore[sel].mean()),
                   ore_rate_kg_s=float(np.polyfit(t[sel], ore[sel], 1)[0]),
                   dem_Fx_mean_N=float(fx[sel].mean()), dem_Fy_mean_N=float(fy[sel].mean()),
                   dem_M_mean_Nm=float(mz[sel].mean()),
                   dem_Fy_min_N=float(fy[sel].min()), dem_Fy_max_N=float(fy[sel].max()))
        e = np.exp(-1j * phase[sel])

        def first(name, x):
            # the component along e^{i phase}: amplitude and phase (deg) of 2 mean(x e^-i ph)
            if not rev:
                return {f"{name}_Fy_1X_N": None, f"{name}_Fy_1X_deg": None}
            z = 2.0 * np.mean((x[sel] - x[sel].mean()) * e)
            return {f"{name}_Fy_1X_N": float(abs(z)),
                    f"{name}_Fy_1X_deg": float(math.degrees(np.angle(z)))}
        row.update(first("dem", fy))
        if bed_fy is not None:
            row.update(bed_Fy_mean_N=float(bed_fy[sel].mean()),
                       bed_Fy_min_N=float(bed_fy[sel].min()), bed_Fy_max_N=float(bed_fy[sel].max()),
                       table_Fy_mean_N=float(table_fy[sel].mean()),
                       fmu_ore_kg=float(fmu_ore[sel].mean()), **first("bed", bed_fy),
                       **first("table", table_fy))
        rows.append({c: row.get(c) for c in COLUMNS})
    return rows


def model_frame_forces(run_dir: Path, cfg: DemConfig) -> np.ndarray:
    """The run's force samples as FORCE_COLUMNS' columns: model frame, full machine."""
    data = read_run(run_dir)
    s = cfg.dem_scale
    return np.column_stack([data.t_center_s, -s * data.fx_dem_n, s * data.fy_dem_n,
                            -s * data.mz_dem_nm, s * data.ore_mass_kg])


def read_forces(record: Path) -> np.ndarray:
    """A record's force samples (FORCE_COLUMNS)."""
    import gzip
    with gzip.open(Path(record) / FORCES_FILE, "rt", encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        if tuple(header) != FORCE_COLUMNS:
            raise ValueError(f"{Path(record) / FORCES_FILE}: columns {header}; expected "
                             f"{list(FORCE_COLUMNS)}")
        return np.loadtxt(fh, delimiter=",", ndmin=2)


def write_record(out_dir: Path, rows: list[dict], meta: dict, forces=None) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    if forces is not None:
        import gzip
        # 9 significant digits: far below the DEM's noise, a third of repr's bytes
        text = ",".join(FORCE_COLUMNS) + "\n" + "".join(
            ",".join(f"{v:.9g}" for v in row) + "\n" for row in forces)
        write_bytes_atomically(out_dir / FORCES_FILE,
                               gzip.compress(text.encode("ascii"), compresslevel=9, mtime=0))
    lines = [",".join(COLUMNS)]
    for r in rows:
        lines.append(",".join("" if r[c] is None else repr(float(r[c])) for c in COLUMNS))
    write_text_atomically(out_dir / "windows.csv", "\n".join(lines) + "\n")
    write_text_atomically(out_dir / "metadata.json", json.dumps(meta, indent=1) + "\n")


def plot(rows: list[dict], path: Path, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = np.array([0.5 * (r["t_start_s"] + r["t_end_s"]) for r in rows])
    get = lambda c: np.array([np.nan if r[c] is None else r[c] for r in rows])  # noqa: E731
    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax[0].plot(t, get("exciter_hz"), label="exciter speed (Hz)")
    ax[0].plot(t, get("throw_feed"), label="throw number, feed end")
    ax[0].plot(t, get("throw_discharge"), label="throw number, discharge end")
    ax[0].axhline(1.0, color="0.6", lw=0.8, ls=":")
    ax[0].set_yscale("log")
    ax[0].legend(fontsize=8)
    for name, style in (("dem", "k-"), ("bed", "b--"), ("table", "r:")):
        ax[1].plot(t, get(f"{name}_Fy_mean_N") / 1e3, style, label=f"{name}: mean F_y")
        ax[2].plot(t, get(f"{name}_Fy_1X_N") / 1e3, style, label=f"{name}: F_y 1X")
    ax[1].plot(t, -G * get("ore_kg") / 1e3, "g-.", lw=0.8, label="weight of the ore on the decks")
    ax[1].plot(t, -G * get("fmu_ore_kg") / 1e3, "m-.", lw=0.8,
               label="weight of the ore the FMU's holdup law keeps")
    ax[1].set_ylabel("kN")
    ax[2].set_ylabel("kN")
    ax[2].set_xlabel("DEM time (s)")
    for a in ax[1:]:
        a.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.transient",
                                description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("out_dir", type=Path)
    p.add_argument("--config", default=None, help="the run's configuration (default: the "
                                                  "path its run_info.json records)")
    p.add_argument("--family", default=None, help="the table family the run's start belongs "
                                                  "to (the models' bed, force and holdup law)")
    p.add_argument("--window-s", type=float, default=0.25)
    p.add_argument("--png", type=Path, default=None)
    a = p.parse_args(argv)
    try:
        info = json.loads((a.run_dir / "run_info.json").read_text())
        cfg = load_config(a.config or info["config_path"])
        rows = windows(a.run_dir, cfg, a.family, a.window_s)
    except (OSError, ValueError, KeyError) as e:
        print(f"transient: {e}", file=sys.stderr)
        return 2
    meta = dict(format="vibscreen-dem-transient-record", format_version=1, run=str(a.run_dir),
                config=cfg.name, config_path=os.path.relpath(cfg.source_path, a.out_dir.resolve()),
                family=a.family,
                dem_scale=cfg.dem_scale, window_s=a.window_s,
                motion_history=None if cfg.motion_history is None else dict(
                    path=os.path.relpath(cfg.motion_history.path, a.out_dir.resolve()),
                    sha256=cfg.motion_history.sha256),
                feed_stop_s=cfg.feed_stop_s, columns=list(COLUMNS),
                frames="model frame, full machine (dem_scale); throw numbers from the "
                       "decks' imposed motion")
    write_record(a.out_dir, rows, meta, model_frame_forces(a.run_dir, cfg))
    if a.png:
        plot(rows, a.png, f"{cfg.name}: DEM, the bed as mass, the start table replayed")
    print(f"{a.out_dir}: {len(rows)} windows from {rows[0]['t_start_s']:.3f} to "
          f"{rows[-1]['t_end_s']:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
