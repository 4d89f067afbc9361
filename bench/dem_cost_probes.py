"""Issue 27, item 1: the cost probes of the DEM set-up, each a short run that changes one
thing, its answer a number with a noise estimate.

    python bench/dem_cost_probes.py fines RUN_ROOT          # (a) after the probe runs
    python bench/dem_cost_probes.py slots                   # (b) the decks' slots per width
    python bench/dem_cost_probes.py width RUN_ROOT          # (b) after the probe runs
    python bench/dem_cost_probes.py mesh RUN_ROOT [--periods 16] [--cases base seed2 ...]
    python bench/dem_cost_probes.py scaling RUN_DIR [--stage N ...] [--steps 640] [--np 1]

fines: reads the runs of ``dem_tables/probes/fines_dt.toml`` (``python -m
vibscreen.dem.probe``; RUN_ROOT/<variant>): per size class the particles through the
lower deck (its 11 mm slots), over its end and over the upper deck's end in the window
(3 s to the end), F_y and the lower deck's F_y (mean, 1X) over the window's whole
periods, and the contact overlaps of each end state: one period continued from the run's
final restart file at the run's own time step, LIGGGHTS' compute pair/gran/local and
wall/gran/local (overlap of every contact) dumped 16 times, each overlap divided by the
smaller radius of the contact. Results: dem_tables/probes/fines_dt_measured.json / .md.

mesh: short continuations of ``checkpoints/production_19mm_t150`` (the 19 mm set-up's
steady bed, 22 000 particles) with ``configs/production_19mm.toml``, one per case (a
case changes configuration keys: the insertion seed, the deck top's triangulation,
``geometry.deck_top``), run one after another at --np 1, the screen's mesh fixes renamed
so that LIGGGHTS reads the configuration's STL files (under the checkpoint's IDs it takes
the restart file's mesh): ms per step (LIGGGHTS' loop time; CPU time of the process), F_y mean and 1X over the whole continuation and its per-deck means, and the 1X on
pieces of 4 periods. Results: dem_tables/probes/mesh_results.json / .md.

scaling: the cost per step at the full distribution's particle count. The 19 mm bed of
the checkpoint is continued with ``configs/full_distribution.toml``'s input (all six
classes in the feed, T/1280; the deck frame's clock offset so that the motion's phase
runs on), and 12 and 10 mm spheres (Table 1's mass ratio 4.37 : 17.99) are inserted into a
slab above the lower deck in stages (falling at 1.5 m/s); after each stage --settle steps
let them land, then the run is timed over --blocks blocks of --steps steps (LIGGGHTS'
loop time and the process's CPU time per block, particles at its end). A built state, not
a steady one: it measures what a step costs at that count and size mix. Results:
dem_tables/probes/scaling_results.json / .md.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmu_src"))

from vibscreen.dem.checkpoint import read_checkpoint, unpack_restart   # noqa: E402
from vibscreen.dem.config import load_config                            # noqa: E402
from vibscreen.dem.input_deck import render_input, write_meshes        # noqa: E402
from vibscreen.dem.run_folder import dump_files, read_dump, read_outlet, read_run  # noqa: E402
from vibscreen.dem.spectra import spectrum_multiples                     # noqa: E402
from vibscreen.dem.runner import launch_command, liggghts_executable, loop_timing, run  # noqa: E402

PROBES = ROOT / "dem_tables" / "probes"
CONFIGS = ROOT / "dem_tables" / "configs"
CHECKPOINT = ROOT / "dem_tables" / "checkpoints" / "production_19mm_t150"

_LOOP = re.compile(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")


def _write(path: Path, text: str) -> None:
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _cpu_s(pid: int) -> float:
    """User + system CPU time of a running process (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _liggghts(run_dir: Path, infile: str, log: str, np_procs: int = 1) -> float:
    """LIGGGHTS on np_procs processes in run_dir; its wall time (s). On one process the
    CPU time it has used is read whenever its log closes a run (a 'Loop time' line) and at
    its end, into <log>.cpu.json: on a shared machine the wall time of a step carries
    whatever else ran, the CPU time much less."""
    cmd = launch_command(np_procs) + [liggghts_executable(), "-in", infile, "-log", log]
    t0 = time.time()
    marks, cpu = [], 0.0
    with open(run_dir / (log + ".screen"), "w") as out:
        proc = subprocess.Popen(cmd, cwd=run_dir, stdout=out, stderr=subprocess.STDOUT)
        seen = 0
        while proc.poll() is None:
            time.sleep(0.5)
            try:
                cpu = _cpu_s(proc.pid) if np_procs == 1 else float("nan")
                n = (run_dir / log).read_text(errors="replace").count("Loop time of")
            except (OSError, ValueError):
                continue
            if n > seen:
                marks += [cpu] * (n - seen)
                seen = n
        rc = proc.returncode
    _write(run_dir / (log + ".cpu.json"), json.dumps(dict(cpu_at_loop_ends_s=marks,
                                                           cpu_last_seen_s=cpu)))
    if rc != 0:
        tail = (run_dir / (log + ".screen")).read_text(errors="replace").splitlines()[-12:]
        raise RuntimeError(f"LIGGGHTS exited with {rc} in {run_dir}:\n" + "\n".join(tail))
    return time.time() - t0


def _loops(log_text: str) -> list[dict]:
    """Every timing block of a log: wall s, steps, atoms at its end."""
    return [dict(wall_s=float(m.group(1)), procs=int(m.group(2)), steps=int(m.group(3)),
                 atoms=int(m.group(4)), ms_per_step=1e3 * float(m.group(1)) / int(m.group(3)))
            for m in _LOOP.finditer(log_text)]


def _force_stats(run_dir: Path, spp: int, t0_s: float | None = None, piece: int = 4) -> dict:
    """F_y (all meshes) and per deck over whole periods from t0 (or the start) to the end."""
    data = read_run(run_dir)
    per = spp // data.nout
    keep = np.flatnonzero(data.t_center_s >= (t0_s if t0_s is not None else -1.0))
    n_per = keep.size // per
    sl = slice(int(keep[-n_per * per]), None)
    fy = data.fy_dem_n[sl]
    out = dict(window_s=[float(data.t_center_s[sl][0] - 0.5 * data.nout * data.dt_s),
                         float(data.t_center_s[-1] + 0.5 * data.nout * data.dt_s)],
               n_periods=int(n_per), ore_mass_kg=float(data.ore_mass_kg[sl].mean()),
               Fy_mean_N=float(fy.mean()),
               Fy_1X_N=spectrum_multiples(fy, per, (1,))["1X"],
               Fy_2X_N=spectrum_multiples(fy, per, (2,))["2X"])
    for mesh in ("upper", "lower"):
        f = data.fy_by_mesh_n[mesh][sl]
        out[f"Fy_{mesh}_mean_N"] = float(f.mean())
        out[f"Fy_{mesh}_1X_N"] = spectrum_multiples(f, per, (1,))["1X"]
    pieces = [spectrum_multiples(fy[k * piece * per:(k + 1) * piece * per], per, (1,))["1X"]
              for k in range(n_per // piece)]
    out[f"Fy_1X_on_{piece}_period_pieces_N"] = pieces
    out["Fy_weight_ratio"] = float(-fy.mean() / (data.ore_mass_kg[sl].mean() * 9.81))
    return out


# ---------------------------------------------------------------------------------- fines

def _outlets_by_class(run_dir: Path, classes_m, t0: float, t1: float) -> dict:
    out = {}
    for name in ("upper", "lower", "under"):
        ds, xs = [], []
        for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
            p = seg / f"out_{name}.txt"
            if not p.exists():
                continue
            # x: the crossing's (the under plane lies just below the lower deck)
            _, d, t, x = read_outlet(p)
            sel = (t >= t0) & (t <= t1)
            ds.append(d[sel])
            xs.append(x[sel])
        d = np.concatenate(ds) if ds else np.zeros(0)
        x = np.concatenate(xs) if xs else np.zeros(0)
        for c in classes_m:
            m = np.isclose(d, c, rtol=1e-3)
            key = f"{round(c * 1e3):d}mm"
            out.setdefault(key, {})[name] = int(m.sum())
            if name == "under":
                out[key]["under_mean_x_m"] = float(x[m].mean()) if m.any() else None
    for key, v in out.items():
        v["through_lower_per_s"] = v["under"] / (t1 - t0)
        left = v["under"] + v["lower"] + v["upper"]
        v["through_fraction"] = v["under"] / left if left else None
    return out


def _census(run_dir: Path, cfg) -> dict:
    """Particles of each class at the last dump: in the box, on the upper deck (its top
    surface to 0.4 m above it), on the lower deck (its top surface to 0.15 m above it)."""
    step, path = max(dump_files(run_dir).items())
    d = read_dump(path)
    tb, cb = math.tan(cfg.slope_rad), math.cos(cfg.slope_rad)
    out = dict(t_s=step * cfg.dt_s)
    for c in cfg.size_classes:
        m = np.isclose(2.0 * d["radius"], c.diameter_m, rtol=1e-3)
        h_up = (d["y"] - (cfg.upper.y_feed_m - d["x"] * tb)) * cb
        h_lo = (d["y"] - (cfg.lower.y_feed_m - d["x"] * tb)) * cb
        out[f"{round(c.diameter_m * 1e3):d}mm"] = dict(
            box=int(m.sum()), upper_deck=int(np.sum(m & (h_up > 0) & (h_up < 0.4))),
            lower_deck=int(np.sum(m & (h_lo > 0) & (h_lo < 0.15))))
    return out


def _overlap_input(cfg, run_dir: Path, spp: int, every: int) -> str:
    """The run's input continued from its final restart file for one period, with the
    overlap of every contact dumped every ``every`` steps."""
    text = render_input(cfg, "ovl", "../restart/final.restart", 10.0 * cfg.mass_flow_kg_s)
    text = text.replace("fix ins all insert/stream", "fix insovl all insert/stream")
    text = text.replace("unfix           ins\n", "unfix           insovl\n")
    text = text.replace("restart/a.restart restart/b.restart", "ovl/a.restart ovl/b.restart")
    text = text.replace("write_restart   restart/final.restart", "")
    extra = (f"compute pl all pair/gran/local id delta\n"
             f"compute wl all wall/gran/local id delta\n"
             f"dump dpl all local {every} ovl/pair.*.txt c_pl[1] c_pl[2] c_pl[3] c_pl[4]\n"
             f"dump dwl all local {every} ovl/wall.*.txt c_wl[1] c_wl[2] c_wl[3] c_wl[4]\n"
             f"dump drad all custom {every} ovl/rad.*.txt id radius\n")
    text, n = re.subn(r"run +\d+ upto\n", extra + f"run {spp}\n", text)
    if n != 1:
        raise RuntimeError("could not find the run command in the rendered input")
    return text


def _read_local(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ENTRIES"))
    rows = [l.split() for l in lines[k + 1:] if l.strip()]
    return np.array(rows, dtype=float).reshape(-1, 4) if rows else np.zeros((0, 4))


def _read_radii(path: Path) -> dict[int, float]:
    lines = path.read_text().splitlines()
    k = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
    return {int(a): float(b) for a, b in (l.split() for l in lines[k + 1:] if l.strip())}


def overlaps(run_dir: Path) -> dict:
    cfg = load_config(run_dir / "config.toml")
    spp = cfg.steps_per_period
    work = run_dir / "overlap"
    if not (work / "done").exists():
        if work.exists():
            shutil.rmtree(work)
        (work / "ovl").mkdir(parents=True)
        shutil.copytree(run_dir / "meshes", work / "meshes")
        (work / "restart").mkdir()
        _write(work / "in.overlap", _overlap_input(cfg, run_dir, spp, spp // 16).replace(
            "../restart/final.restart", str((run_dir / "restart" / "final.restart").resolve())))
        wall = _liggghts(work, "in.overlap", "log.overlap")
        (work / "done").write_text(f"{wall}\n")
    pair_rel, wall_rel, pair_cls, wall_cls = [], [], [], []
    for p in sorted((work / "ovl").glob("pair.*.txt")):
        step = p.name.split(".")[1]
        radii = _read_radii(work / "ovl" / f"rad.{step}.txt")
        a = _read_local(p)
        if a.size:
            r1 = np.array([radii.get(int(i), np.nan) for i in a[:, 0]])
            r2 = np.array([radii.get(int(i), np.nan) for i in a[:, 1]])
            ok = np.isfinite(r1) & np.isfinite(r2) & (a[:, 3] > 0)
            rmin = np.minimum(r1, r2)[ok]
            pair_rel.append(a[ok, 3] / rmin)
            pair_cls.append(np.round(2e3 * rmin))
        w = _read_local(work / "ovl" / f"wall.{step}.txt")
        if w.size:
            r = np.array([radii.get(int(i), np.nan) for i in w[:, 2]])
            ok = np.isfinite(r) & (w[:, 3] > 0)
            wall_rel.append(w[ok, 3] / r[ok])
            wall_cls.append(np.round(2e3 * r[ok]))
    out = {}
    for kind, rel, cls in (("pair", pair_rel, pair_cls), ("wall", wall_rel, wall_cls)):
        rel = np.concatenate(rel) if rel else np.zeros(0)
        cls = np.concatenate(cls) if cls else np.zeros(0)
        for d in sorted(set(cls.tolist())):
            m = cls == d
            v = rel[m]
            out[f"{kind}_{int(d)}mm"] = dict(contacts=int(m.sum()), mean=float(v.mean()),
                                             p99=float(np.percentile(v, 99)), max=float(v.max()))
    out["snapshots"] = len(pair_rel)
    out["overlap_wall_s"] = float((work / "done").read_text())
    return out


def fines(root: Path, t0: float) -> int:
    spec = json.loads((PROBES / "fines_dt_results.json").read_text())
    res = {}
    for name in spec:
        run_dir = root / name
        cfg = load_config(run_dir / "config.toml")
        classes = [c.diameter_m for c in cfg.size_classes]
        f = _force_stats(run_dir, cfg.steps_per_period, t0)
        t1 = f["window_s"][1]
        res[name] = dict(note=spec[name]["note"], steps_per_period=cfg.steps_per_period,
                         seed=cfg.seed, wall_time_s=spec[name]["wall_time_s"], forces=f,
                         outlets=_outlets_by_class(run_dir, classes, f["window_s"][0], t1),
                         census=_census(run_dir, cfg),
                         timing=loop_timing((run_dir / "seg00" / "log.liggghts").read_text()),
                         overlaps=overlaps(run_dir))
        print(name, json.dumps(res[name]["outlets"]), flush=True)
    _write(PROBES / "fines_dt_measured.json", json.dumps(res, indent=1))
    lines = ["Issue 27 (a): the 19 + 10 mm probe (`configs/probe_fines.toml`, 8 modules, 6 s "
             "from empty decks), measured over the window's whole periods (`python "
             "bench/dem_cost_probes.py fines RUN_ROOT`; every number in "
             "`fines_dt_measured.json`). Overlaps: one period continued from each end state, "
             "16 snapshots, overlap / smaller radius.", "",
             "| run | dt | window (s) | ore (kg) | 10 mm through the lower deck (1/s) | "
             "10 mm through / left | 10 mm mean x of passage (m) | 19 mm over the lower end | "
             "F_y mean (N) | F_y 1X (N) | lower F_y mean (N) | lower F_y 1X (N) | "
             "pair overlap 10 mm mean / p99 / max | wall overlap 10 mm mean / p99 / max | "
             "wall (min) |", "|" + "---|" * 15]
    for name, r in res.items():
        f, o, ov = r["forces"], r["outlets"], r["overlaps"]
        p10, w10 = ov.get("pair_10mm", {}), ov.get("wall_10mm", {})
        fmt = lambda d: (f"{d['mean']:.4f} / {d['p99']:.4f} / {d['max']:.4f}" if d else "")  # noqa: E731
        lines.append(
            f"| {name} | T/{r['steps_per_period']} | {f['window_s'][0]:.2f}-{f['window_s'][1]:.2f} "
            f"| {f['ore_mass_kg']:.1f} | {o['10mm']['through_lower_per_s']:.0f} "
            f"| {o['10mm']['through_fraction']:.4f} | {o['10mm']['under_mean_x_m']:.3f} "
            f"| {o['19mm']['lower']} | {f['Fy_mean_N']:.1f} | {f['Fy_1X_N']:.1f} "
            f"| {f['Fy_lower_mean_N']:.1f} | {f['Fy_lower_1X_N']:.1f} | {fmt(p10)} | {fmt(w10)} "
            f"| {r['wall_time_s'] / 60:.1f} |")
    _write(PROBES / "fines_dt_measured.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


# ---------------------------------------------------------------------------------- width

def slots() -> int:
    """(b) by construction: which slot pattern each deck gets at a slice width (the
    pipeline's rule: the integer arrangement closest to the nominal open area), and the
    widths whose periodic sides keep a deck's own column pitch."""
    from vibscreen.dem.geometry import slot_pattern
    cfg = load_config(CONFIGS / "production.toml")
    lines = ["Issue 27 (b): the decks' slot patterns at slice widths (`python "
             "bench/dem_cost_probes.py slots`: `vibscreen.dem.geometry.slot_pattern`, the "
             "pipeline's rule, on 0.305 m modules).", "",
             "| width (m) | fraction of 3.66 m | deck | rows x columns per module | column pitch (mm) "
             "| bar between slots (mm) | open area |", "|---|---|---|---|---|---|---|"]
    for w in (0.305, 0.1525, 0.1642, 0.1408):
        for deck in (cfg.upper, cfg.lower):
            q = deck.pattern
            p = slot_pattern(q.slot_length_m, q.slot_width_m, 0.30 if deck.name == "upper"
                             else 0.36, cfg.module_length_m, w)
            pitch = w / p.columns_across
            lines.append(f"| {w:g} | 1/{3.66 / w:.1f} | {deck.name} | {p.rows_along_flow} x "
                         f"{p.columns_across} | {1e3 * pitch:.2f} | "
                         f"{1e3 * (pitch - p.slot_width_m):.2f} | {p.open_area_fraction:.2%} |")
    up = cfg.upper.pattern.module_width_m / cfg.upper.pattern.columns_across
    lo = cfg.lower.pattern.module_width_m / cfg.lower.pattern.columns_across
    lines += ["", f"Column pitch at 1/12: upper {1e3 * up:.2f} mm (6 per 0.305 m), lower "
              f"{1e3 * lo:.2f} mm (13 per 0.305 m). A periodic slice keeps a deck's slots only "
              "if its width is a whole number of that deck's pitches; a width that is both is "
              "a multiple of 0.305 m (6 and 13 are coprime). 0.1408 m (6 lower pitches) is "
              "also narrower than twice the 76 mm sphere."]
    _write(PROBES / "width_geometry.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0



def width(root: Path, t0: float) -> int:
    """The width probe's runs per metre of width: holdup, F_y mean and 1X, the classes
    through the upper deck (those through its slots reach the outlets below it: under, or
    the lower outlet near the end) against those over its end."""
    spec = json.loads((PROBES / "width_results.json").read_text())
    res = {}
    for name in spec:
        run_dir = root / name
        cfg = load_config(run_dir / "config.toml")
        f = _force_stats(run_dir, cfg.steps_per_period, t0)
        o = _outlets_by_class(run_dir, [c.diameter_m for c in cfg.size_classes],
                              f["window_s"][0], f["window_s"][1])
        w = cfg.width_m
        per_m = dict(ore_kg_per_m=f["ore_mass_kg"] / w, Fy_mean_N_per_m=f["Fy_mean_N"] / w,
                     Fy_1X_N_per_m=f["Fy_1X_N"] / w, Fy_2X_N_per_m=f["Fy_2X_N"] / w,
                     Fy_1X_pieces_N_per_m=[v / w for v in f["Fy_1X_on_4_period_pieces_N"]])
        span = f["window_s"][1] - f["window_s"][0]
        classes = {}
        for key, v in o.items():
            through = v["under"] + v["lower"]
            left = through + v["upper"]
            classes[key] = dict(through=through, over=v["upper"],
                                through_fraction=through / left if left else None,
                                left_per_s_per_m=left / span / w)
        res[name] = dict(note=spec[name]["note"], width_m=w, seed=cfg.seed,
                         wall_time_s=spec[name]["wall_time_s"], forces=f, per_m=per_m,
                         classes=classes, census=_census(run_dir, cfg),
                         speed_along_deck_m_s=spec[name]["measured"]["speed_along_deck_m_s"])
    _write(PROBES / "width_measured.json", json.dumps(res, indent=1))
    lines = ["Issue 27 (b): the slice width on the upper deck alone (`configs/probe_width.toml`, "
             f"8 modules, 12 s from an empty deck), per metre of width over {t0:g} s to the end "
             "(`python bench/dem_cost_probes.py width RUN_ROOT`; every number in "
             "`width_measured.json`).", "",
             "| run | width (m) | ore (kg/m) | F_y mean (N/m) | F_y 1X (N/m) | F_y 2X (N/m) | "
             "bed speed (m/s) | 19 mm through | 21 mm through | 45 / 76 mm over (1/s/m) | "
             "wall (min) |", "|" + "---|" * 11]
    for name, r in res.items():
        pm, c = r["per_m"], r["classes"]
        lines.append(
            f"| {name} | {r['width_m']:g} | {pm['ore_kg_per_m']:.1f} | {pm['Fy_mean_N_per_m']:.0f} "
            f"| {pm['Fy_1X_N_per_m']:.0f} | {pm['Fy_2X_N_per_m']:.0f} "
            f"| {r['speed_along_deck_m_s']:.3f} | {c['19mm']['through_fraction']:.4f} "
            f"| {c['21mm']['through_fraction']:.4f} "
            f"| {c['45mm']['left_per_s_per_m']:.1f} / {c['76mm']['left_per_s_per_m']:.1f} "
            f"| {r['wall_time_s'] / 60:.1f} |")
    _write(PROBES / "width_measured.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


# ----------------------------------------------------------------------------------- mesh

MESH_CASES = {
    "base": {},
    "seed2": {"run": {"seed": 49979693}},     # 49979687 / 67867967 are template seeds
    "seed3": {"run": {"seed": 67867979}},
    "joined_modules": {"geometry": {"deck_top": "joined_modules"}},
    "merged_bars": {"geometry": {"deck_top": "merged_bars"}},
}


def _toml_tables(over: dict) -> str:
    out = []
    for table, kv in over.items():
        out.append(f"[{table}]")
        out += [f"{k} = {json.dumps(v)}" for k, v in kv.items()]
    return "\n".join(out) + "\n"


def renamed_meshes(text: str) -> str:
    """The screen's mesh fixes under new IDs (upper_m, lower_m, walls_m, and the wall
    contact screen_m). A fix mesh whose
    ID is in the restart file takes its triangles from there, not from its STL file
    (LIGGGHTS: "mesh file ... is required, but data will be taken from restart file"), so
    a continuation of a checkpoint keeps the checkpoint's mesh unless the IDs are new;
    with new IDs the particle-wall contact history starts empty on the first step."""
    out = text
    for m in ("upper", "lower", "walls"):
        out = re.sub(rf"fix {m} all mesh/surface/stress file meshes/{m}.stl",
                     f"fix {m}_m all mesh/surface/stress file meshes/{m}.stl", out)
        out = out.replace(f"f_{m}[", f"f_{m}_m[")
    out = out.replace("fix screen all wall/gran", "fix screen_m all wall/gran")
    out, n = re.subn(r"mesh n_meshes (\d) meshes ([a-z ]+?)( limitForce on)?\n",
                     lambda k: f"mesh n_meshes {k.group(1)} meshes "
                               + " ".join(w + "_m" for w in k.group(2).split())
                               + (k.group(3) or "") + "\n", out)
    if n != 1 or "fix upper_m" not in out:
        raise RuntimeError("could not rename the mesh fixes in the rendered input")
    return out


def _fresh_mesh_continuation(toml: Path, run_dir: Path, start: dict) -> None:
    """A continuation of the checkpoint that reads the configuration's meshes (renamed
    mesh fixes), run on one process; its folder reads like the runner's (seg00, run_info,
    DONE.json) for read_run."""
    from vibscreen.dem.input_deck import render_run
    cfg = load_config(toml)
    if run_dir.exists():
        shutil.rmtree(run_dir)
    (run_dir / "restart").mkdir(parents=True)
    unpack_restart(start, run_dir / "restart" / "start.restart")
    origin = dict(checkpoint=start["folder"], config=start["config"], step=start["step"],
                  time_s=start["time_s"], feed_inserted_kg=start["feed_inserted_kg"],
                  restart_sha256=start["restart_sha256"])
    path, _ = render_run(cfg, run_dir, 0, "restart/start.restart", start["time_s"], origin)
    _write(path, renamed_meshes(path.read_text()))
    wall = _liggghts(run_dir, path.name, "seg00/log.liggghts")
    _write(run_dir / "DONE.json", json.dumps(dict(config=cfg.name, total_steps=cfg.total_steps,
                                                  segments=[0], wall_time_s=wall, np_procs=1)))


def mesh(root: Path, cases: list[str], periods: int, out: str = "mesh_results") -> int:
    config = CONFIGS / "production_19mm.toml"
    start = read_checkpoint(CHECKPOINT)
    cfg = load_config(config)
    steps = periods * cfg.steps_per_period
    out_json = PROBES / f"{out}.json"
    res = json.loads(out_json.read_text()) if out_json.exists() else {}
    root.mkdir(parents=True, exist_ok=True)
    for case in cases:
        over = json.loads(json.dumps(MESH_CASES[case]))
        run_tbl = over.setdefault("run", {})
        run_tbl.update(name=f"mesh_{case}",
                       simulated_time_s=float(f"{start['time_s'] + steps * cfg.dt_s:.12g}"))
        toml = root / f"{case}.toml"
        toml.write_text(f"base = {json.dumps(str(config.resolve()))}\n\n" + _toml_tables(over))
        run_dir = root / case
        if not (run_dir / "DONE.json").exists():
            t0 = time.time()
            _fresh_mesh_continuation(toml, run_dir, start)
            print(f"{case}: {time.time() - t0:.0f} s", flush=True)
        timing = loop_timing(sorted(run_dir.glob("seg*/log.liggghts"))[-1].read_text())
        info = json.loads((run_dir / "run_info.json").read_text())
        cpu = json.loads((run_dir / "seg00" / "log.liggghts.cpu.json").read_text()) if (
            run_dir / "seg00" / "log.liggghts.cpu.json").exists() else None
        res[case] = dict(set=MESH_CASES[case], periods=periods, steps=timing["steps"],
                         ms_per_step=1e3 * timing["wall_s"] / timing["steps"],
                         # CPU of the whole process (its setup included) per step
                         cpu_ms_per_step=(1e3 * cpu["cpu_at_loop_ends_s"][0] / timing["steps"]
                                          if cpu and cpu["cpu_at_loop_ends_s"] else None),
                         parts_ms_per_step={k: 1e3 * v / timing["steps"]
                                            for k, v in timing["parts_s"].items()},
                         builds=timing["builds"], dangerous=timing["dangerous"],
                         triangles=info["mesh_triangles"],
                         # what LIGGGHTS read (the screen log), the check that the
                         # configuration's meshes, not the restart file's, were used
                         triangles_loaded={m.group(1): int(m.group(2)) for m in re.finditer(
                             r"Import and parallelization of mesh (\w+) containing (\d+)",
                             (run_dir / "seg00" / "log.liggghts.screen").read_text(
                                 errors="replace"))},
                         forces=_force_stats(run_dir, cfg.steps_per_period))
        _write(out_json, json.dumps(res, indent=1))
        print(case, f"{res[case]['ms_per_step']:.2f} ms/step", json.dumps(res[case]["forces"]),
              flush=True)
    base = res.get("base")
    lines = [f"Issue 27 (c): {periods}-period continuations of `checkpoints/production_19mm_t150` "
             "with `configs/production_19mm.toml` at --np 1, one case changed each (`python "
             f"bench/dem_cost_probes.py mesh RUN_ROOT`; every number in `{out}.json`).",
             "", "| case | deck triangles | ms/step | ratio to base | CPU ms/step (setup incl.) | other (ms/step) | "
             "neigh (ms/step) | F_y mean (N) | F_y 1X (N) | 1X on 4-period pieces (N) | "
             "upper / lower F_y mean (N) |", "|" + "---|" * 11]
    for case, r in res.items():
        f = r["forces"]
        tri = r["triangles"]["upper"] + r["triangles"].get("lower", 0)
        ratio = f"{r['ms_per_step'] / base['ms_per_step']:.3f}" if base else ""
        pieces = ", ".join(f"{v:.0f}" for v in f["Fy_1X_on_4_period_pieces_N"])
        cpu_ms = f"{r['cpu_ms_per_step']:.2f}" if r.get("cpu_ms_per_step") else ""
        lines.append(f"| {case} | {tri} | {r['ms_per_step']:.2f} | {ratio} | {cpu_ms} "
                     f"| {r['parts_ms_per_step']['other']:.2f} | {r['parts_ms_per_step']['neigh']:.2f} "
                     f"| {f['Fy_mean_N']:.1f} | {f['Fy_1X_N']:.1f} | {pieces} "
                     f"| {f['Fy_upper_mean_N']:.1f} / {f['Fy_lower_mean_N']:.1f} |")
    _write(PROBES / f"{out}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


# -------------------------------------------------------------------------------- scaling

def _lower_slab_region(cfg, name: str, height_m: float) -> str:
    """A slab over the lower deck's top surface (from 7 mm to height_m above it along
    the vertical), as the intersection of a block and two inclined half-spaces."""
    tb = math.tan(cfg.slope_rad)
    xd = cfg.lower.discharge_x_m
    y0 = cfg.lower.y_feed_m
    n = (math.sin(cfg.slope_rad), math.cos(cfg.slope_rad))     # the deck's upward normal
    lo = 0.007 * math.cos(cfg.slope_rad)                      # above the largest radius
    hi = height_m * math.cos(cfg.slope_rad)
    return "\n".join([
        f"region {name}_b block 0.02 {xd - 0.02:.6f} {y0 - xd * tb:.6f} {y0 + height_m + 0.01:.6f} "
        f"0.0 {cfg.width_m:.6f} units box",
        # plane through a point with normal n: the half-space on the normal's side
        f"region {name}_lo plane 0.0 {y0 + lo / math.cos(cfg.slope_rad):.6f} 0.0 "
        f"{n[0]:.9f} {n[1]:.9f} 0.0 units box",
        f"region {name}_hi plane 0.0 {y0 + hi / math.cos(cfg.slope_rad):.6f} 0.0 "
        f"{-n[0]:.9f} {-n[1]:.9f} 0.0 units box",
        f"region {name} intersect 3 {name}_b {name}_lo {name}_hi",
    ])


def scaling(run_dir: Path, stages: list[int], steps: int, blocks: int, height_m: float,
            np_procs: int = 1, settle: int = 3000) -> int:
    cfg = load_config(CONFIGS / "full_distribution.toml")
    meta = read_checkpoint(CHECKPOINT)
    if abs(2 * cfg.dt_s - meta["dt_s"]) > 1e-12 * cfg.dt_s:
        raise SystemExit("the full distribution's dt is expected to be half the checkpoint's")
    if not (run_dir / "done").exists():
        if run_dir.exists():
            shutil.rmtree(run_dir)
        (run_dir / "out").mkdir(parents=True)
        (run_dir / "restart").mkdir()
        write_meshes(cfg, run_dir / "meshes")
        unpack_restart(meta, run_dir / "start.restart")
        text = render_input(cfg, "out", "start.restart", 10.0 * cfg.mass_flow_kg_s)
        # the deck frame's motion is a function of step * dt: at half the checkpoint's dt
        # the clock is offset by half the checkpoint's time, so the motion runs on in phase
        # (LIGGGHTS 3.8 takes reset_timestep after a restart only right before a run)
        dt_s = f"{cfg.dt_s:.15g}"
        text, nsub = re.subn(rf"variable tsim equal step\*{re.escape(dt_s)}\n",
                             f"variable tsim equal step*{dt_s}+{meta['time_s'] / 2:.12g}\n", text)
        if nsub != 1:
            raise RuntimeError("could not find the deck frame's clock in the rendered input")
        text = text.replace("fix ins all insert/stream", "fix insfeed all insert/stream")
        text = text.replace("unfix           ins\n", "")
        text = text.replace("write_restart   restart/final.restart", "")
        text = re.sub(r"dump parts all custom \d+", f"dump parts all custom {10 ** 8}", text)
        fines = (f"fix ptsf12 all particletemplate/sphere 49979693 atom_type 1 density constant "
                 f"{cfg.density_kg_m3:.9g} radius constant 0.006\n"
                 f"fix ptsf10 all particletemplate/sphere 67867979 atom_type 1 density constant "
                 f"{cfg.density_kg_m3:.9g} radius constant 0.005\n"
                 "fix pddf all particledistribution/discrete/massbased 86028157 2 "
                 "ptsf12 0.195370 ptsf10 0.804630\n"
                 + _lower_slab_region(cfg, "slab", height_m) + "\n")
        body = [f"run {steps}"]                       # the checkpoint's bed at T/1280
        for k, n in enumerate(stages):
            seed = [15485867, 32452843, 141650939, 160481183][k]   # unused by the templates
            body.append(f"fix fill{k} all insert/rate/region seed {seed} "
                        f"distributiontemplate pddf nparticles {n} particlerate {n / cfg.dt_s:.6g} "
                        f"insert_every 1 overlapcheck yes all_in yes maxattempt 200 "
                        f"vel constant 0.0 -1.5 0.0 region slab ntry_mc 100000")
            body += [f"run {settle}"] + [f"run {steps}"] * blocks
            body.append(f"unfix fill{k}")
        text, nsub = re.subn(r"run +\d+ upto\n", fines + "\n".join(body) + "\n", text)
        if nsub != 1:
            raise RuntimeError("could not find the run command in the rendered input")
        _write(run_dir / "in.scaling", text)
        wall = _liggghts(run_dir, "in.scaling", "log.scaling", np_procs)
        (run_dir / "done").write_text(f"{wall}\n")
    loops = _loops((run_dir / "log.scaling").read_text())
    labels = ["checkpoint bed (setup included in its CPU)"] + [
        lab for k, n in enumerate(stages)
        for lab in [f"stage {k + 1} (+{n}): settling, {settle} steps"]
        + [f"stage {k + 1} (+{n}), block {b + 1}" for b in range(blocks)]]
    cpu = json.loads((run_dir / "log.scaling.cpu.json").read_text())["cpu_at_loop_ends_s"]
    for k, b in enumerate(loops):
        if k < len(cpu) and all(math.isfinite(c) for c in cpu[:k + 1]):
            b["cpu_ms_per_step"] = 1e3 * (cpu[k] - (cpu[k - 1] if k else 0.0)) / b["steps"]
    res = dict(config="full_distribution.toml", checkpoint=CHECKPOINT.name, dt_s=cfg.dt_s,
               np_procs=loops[0]["procs"],
               steps_per_block=steps, stages=stages, slab_height_m=height_m,
               settle_steps=settle, insertion_velocity_m_s=-1.5,
               wall_s=float((run_dir / "done").read_text()),
               blocks=[dict(label=l, **b) for l, b in zip(labels, loops)])
    stem = "scaling_results" if res["np_procs"] == 1 else f"scaling_np{res['np_procs']}_results"
    _write(PROBES / f"{stem}.json", json.dumps(res, indent=1))
    lines = [f"Issue 27 (d): cost per step at --np {res['np_procs']}, T/1280, the 19 mm checkpoint's bed with "
             "12 and 10 mm spheres inserted over the lower deck in stages (`python "
             "bench/dem_cost_probes.py scaling RUN_DIR`; `scaling_results.json`).", "",
             "| block | particles at its end | steps | ms/step | CPU ms/step | us per particle-step (CPU) |",
             "|---|---|---|---|---|---|"]
    for b in res["blocks"]:
        c = b.get("cpu_ms_per_step", float("nan"))
        lines.append(f"| {b['label']} | {b['atoms']} | {b['steps']} | {b['ms_per_step']:.2f} "
                     f"| {c:.2f} | {1e3 * c / b['atoms']:.3f} |")
    _write(PROBES / f"{stem}.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="what", required=True)
    a = sub.add_parser("fines")
    a.add_argument("root", type=Path)
    a.add_argument("--from-s", type=float, default=3.0)
    sub.add_parser("slots")
    b = sub.add_parser("width")
    b.add_argument("root", type=Path)
    b.add_argument("--from-s", type=float, default=7.0)
    c = sub.add_parser("mesh")
    c.add_argument("root", type=Path)
    c.add_argument("--cases", nargs="+", default=["base", "merged_bars", "seed2"],
                   choices=sorted(MESH_CASES))
    c.add_argument("--periods", type=int, default=16)
    c.add_argument("--out", default="mesh_results", help="results file stem in dem_tables/probes")
    d = sub.add_parser("scaling")
    d.add_argument("run_dir", type=Path)
    d.add_argument("--stage", type=int, nargs="+", default=[28000, 30000])
    d.add_argument("--steps", type=int, default=640)
    d.add_argument("--blocks", type=int, default=2)
    d.add_argument("--settle", type=int, default=3000,
                   help="steps after each insertion before the timed blocks (the fall)")
    d.add_argument("--slab-height", type=float, default=0.15)
    d.add_argument("--np", type=int, default=1, dest="np_procs",
                   help="processes (2 only on quiet cores: not measured yet)")
    args = p.parse_args(argv)
    if args.what == "fines":
        return fines(args.root, args.from_s)
    if args.what == "slots":
        return slots()
    if args.what == "width":
        return width(args.root, args.from_s)
    if args.what == "mesh":
        return mesh(args.root, args.cases, args.periods, args.out)
    return scaling(args.run_dir, args.stage, args.steps, args.blocks, args.slab_height,
                   args.np_procs, args.settle)


if __name__ == "__main__":
    sys.exit(main())
