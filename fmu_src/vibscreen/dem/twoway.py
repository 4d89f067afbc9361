"""Two-way coupling at steady state: the DEM driven by the screen's own Case 2 motion,
iterated to a fixed point.

The paper's Case 2 is one-way: the DEM decks move with Table 2 (the Case 1 motion) and the
force they return drives the model, which then moves differently. A screen at steady
state needs no step-by-step exchange, only a fixed point between the motion the DEM is
driven with and the motion the model answers:

    m_0 = Table 2 (the production run) -> T_0 (its table)
    model in Case 2 on T_k, settled -> its motion M(T_k) (cm, DEM frame, 1X-4X)
    m_{k+1} = m_k + omega (M(T_k) - m_k)      (omega = 1: plain iteration)
    DEM from T_k's end state driven with m_{k+1} -> T_{k+1}

and stops when the model's stroke at A, its direction and its theta amplitude on T_k and
T_{k+1} differ by less than the plan's tolerances. Each DEM run continues from the
previous one's checkpoint for ``adapt_s`` (the bed adapting, about a residence time) plus
a window; the table's window starts after the adaptation.

``python -m vibscreen.dem.twoway PLAN.toml RUN_ROOT [--np N] [--max-iterations K]``

The plan (dem_tables/twoway/plan.toml) names the base configuration, the first table and
its checkpoint, the times, the relaxation and the tolerances. Everything an iteration
produces is written next to the plan and kept: its configuration, its table, the
checkpoint of its end, and a row of ``history.json`` (motion, model response, holdup,
force spectrum, cost). Run it again after an interruption and it continues.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from .. import orbit
from ..dem_catalogue import load_table
from ..dem_replay import DemTableReplay
from ..model import ScreenModel
from ..simulation import OreMode, ScreenSimulation, SimulationConfig
from ..files import toml_string, write_json_atomically
from .checkpoint import read_checkpoint, write_checkpoint
from .config import MotionHarmonic, load_config
from .motion import evaluate, fourier_motion, model_to_dem, motion_toml, orbit_residual

__all__ = ["settled_motion", "response_of", "relax", "harmonics_from_rows", "main"]

SAMPLES_PER_PERIOD = 64


def settled_motion(table, *, settle_s: float = 30.0, h_max: float = 2.5e-4,
                   scale: float | None = None) -> dict:
    """The empty screen driven by a table's force (Case 2, linear), settled for settle_s from
    its steady state, then sampled over one loop of the table (whole periods): the cm's
    motion in the DEM frame as a 1X-4X series, and how well the series holds the orbit."""
    screen, _ = table.screen()
    replay = DemTableReplay(table, float(table.metadata["dem_scale"]) if scale is None else scale)
    sim = ScreenSimulation(SimulationConfig(screen=screen, ore_mode=OreMode.DEM_TABLE,
                                            dem_table=replay, h_max=h_max, start_steady=True))
    period = 1.0 / screen.f
    H = period / SAMPLES_PER_PERIOD
    n_settle = int(math.ceil(settle_s / period)) * SAMPLES_PER_PERIOD
    n_window = table.n_periods * SAMPLES_PER_PERIOD
    t = np.empty(n_window + 1)
    q = np.empty((n_window + 1, 3))
    for k in range(n_settle + n_window + 1):
        if k >= n_settle:
            t[k - n_settle] = sim.t
            q[k - n_settle] = sim.state.q
        if k < n_settle + n_window:
            sim.step(H)
    q_dem = model_to_dem(q)
    harmonics = fourier_motion(t, q_dem, screen.f)
    return dict(harmonics=harmonics, residual=orbit_residual(harmonics, screen.f, t, q_dem).tolist(),
                mean_q_m=q[:-1].mean(axis=0).tolist(), frequency_hz=screen.f)


def response_of(harmonics, frequency_hz: float, screen) -> dict:
    """Stroke and direction at support A and the theta amplitude of a periodic cm motion
    (the series, DEM frame) of ``screen`` (ScreenParameters), read as the model reads its
    outputs (linear support motion)."""
    model = ScreenModel(screen)
    t = np.arange(4 * SAMPLES_PER_PERIOD + 1) / (SAMPLES_PER_PERIOD * frequency_hz)
    q = model_to_dem(evaluate(harmonics, frequency_hz, t))     # the mirror is its own inverse
    motion = model.support_motion(q, np.zeros_like(q), False)
    stroke_a, angle_a = orbit.stroke(motion["A"][0])
    stroke_b, _ = orbit.stroke(motion["B"][0])
    return dict(stroke_A_m=float(stroke_a), direction_A_deg=math.degrees(angle_a),
                stroke_B_m=float(stroke_b), theta_amplitude_rad=float(orbit.theta_amplitude(q[:, 2])))


def relax(old, new, omega: float) -> tuple[MotionHarmonic, ...]:
    """m + omega (new - m) on the complex amplitudes of each harmonic."""
    out = []
    for a, b in zip(old, new):
        if a.order != b.order:
            raise ValueError(f"harmonic orders {a.order} and {b.order} do not match")
        vals = []
        for name in ("x", "y", "theta"):
            unit = "rad" if name == "theta" else "m"
            za = getattr(a, f"{name}_amplitude_{unit}") * np.exp(1j * getattr(a, f"{name}_phase_rad"))
            zb = getattr(b, f"{name}_amplitude_{unit}") * np.exp(1j * getattr(b, f"{name}_phase_rad"))
            z = za + omega * (zb - za)
            vals += [float(abs(z)), float(np.angle(z))]
        out.append(MotionHarmonic(a.order, *vals))
    return tuple(out)


def harmonics_from_rows(rows) -> tuple[MotionHarmonic, ...]:
    return tuple(MotionHarmonic(int(r["order"]), r["x_amplitude_m"], math.radians(r["x_phase_deg"]),
                                r["y_amplitude_m"], math.radians(r["y_phase_deg"]),
                                r["theta_amplitude_rad"], math.radians(r["theta_phase_deg"]))
                 for r in rows)


def _pad(harmonics, orders=(1, 2, 3, 4)):
    have = {h.order: h for h in harmonics}
    return tuple(have.get(k, MotionHarmonic(k, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)) for k in orders)


def _changes(a: dict, b: dict) -> dict:
    return dict(stroke_A_rel=abs(b["stroke_A_m"] / a["stroke_A_m"] - 1.0),
                direction_A_deg=abs(b["direction_A_deg"] - a["direction_A_deg"]),
                theta_rel=abs(b["theta_amplitude_rad"] / a["theta_amplitude_rad"] - 1.0))


def _config_text(base_text: str, harmonics, *, name: str, end_s: float, checkpoint_rel: str,
                 cfg, source: str) -> str:
    """The base configuration with the run's name and end, a Fourier [motion] and a
    [start] checkpoint."""
    head, rest = base_text.split("[motion]", 1)
    tail = rest[rest.index("\n[", 1) + 1:] if "\n[" in rest[1:] else ""
    lines = []
    for line in head.splitlines():
        if line.startswith("name = "):
            line = f"name = {toml_string(name)}"
        elif line.startswith("simulated_time_s = "):
            line = f"simulated_time_s = {end_s!r}"
        lines.append(line)
    motion = motion_toml(harmonics, frequency_hz=cfg.frequency_hz, cm_x_m=cfg.cm_x_m,
                         cm_y_m=cfg.cm_y_m, source=source, frame=cfg.motion_frame)
    return ("# Generated by vibscreen.dem.twoway (do not edit: the plan and history make it)\n"
            + "\n".join(lines) + "\n" + motion + "\n" + tail.rstrip("\n")
            + f"\n\n[start]\ncheckpoint = {toml_string(checkpoint_rel)}\n")


def ship_converged(here: Path, history: list, dest: Path, plan: dict, history_path: Path) -> None:
    """Move the last iteration's table to ``dest`` (a table of dem_tables/, selectable by
    name and shipped in the FMU) with the iteration's history in its metadata, and point
    the history's last row there. The table is written beside dest and renamed, the
    history rewritten, and only then the iteration's copy removed: a failure at any point
    leaves no partial table, and running it again finishes the move."""
    import shutil
    last = history[-1]
    src = here / last["table"]
    run_name = src.name
    if dest.exists():
        shipped = json.loads((dest / "metadata.json").read_text()).get("twoway", {}).get("run")
        if shipped != run_name:
            raise FileExistsError(f"{dest} exists and holds run {shipped!r}, not {run_name!r}: "
                                  "remove it or name another converged_table in the plan")
    else:
        tmp = Path(tempfile.mkdtemp(dir=str(dest.parent), prefix=f".tmp_{dest.name}_"))
        try:
            shutil.copytree(src, tmp, dirs_exist_ok=True)
            meta_path = tmp / "metadata.json"
            meta = json.loads(meta_path.read_text())
            meta["name"] = dest.name
            meta["description"] = (
                f"Force of the ore on the screen, two-way at steady state: LIGGGHTS run "
                f"{run_name!r} with the decks moving as the screen answers on the previous "
                f"iteration's table (converged after {last['iteration']} iterations; the "
                f"iteration is in 'twoway')")
            meta["twoway"] = dict(
                converged_after_iterations=last["iteration"], run=run_name,
                tolerance=plan["tolerance"], relaxation=float(plan.get("relaxation", 1.0)),
                adapt_s=plan["adapt_s"], window_s=plan["window_s"], settle_s=plan["settle_s"],
                history=[{k: v for k, v in row.items() if k != "table"}
                         | {"table": Path(row["table"]).name} for row in history])
            write_json_atomically(meta_path, meta)
            os.replace(tmp, dest)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    last["table"] = os.path.relpath(dest, here)
    write_json_atomically(history_path, history)
    if src.exists():
        shutil.rmtree(src)


def main(argv=None) -> int:
    from .postprocess import make_table, screen_of
    from .run_folder import DONE_FILE
    from .runner import run
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.twoway",
                                description=__doc__.splitlines()[0])
    p.add_argument("plan", help="e.g. dem_tables/twoway/plan.toml")
    p.add_argument("run_root", help="folder for the DEM runs (one per iteration)")
    p.add_argument("--np", type=int, default=1, dest="np_procs")
    p.add_argument("--max-iterations", type=int, default=4)
    p.add_argument("--model-only", action="store_true",
                   help="only compute the model's response on the newest table and the next "
                        "motion (no DEM run)")
    a = p.parse_args(argv)
    plan_path = Path(a.plan).resolve()
    with open(plan_path, "rb") as fh:
        plan = tomllib.load(fh)
    here = plan_path.parent
    repo_tables = here.parent
    base_path = (here / plan["base_config"]).resolve()
    base_text = base_path.read_text()
    base_cfg = load_config(base_path)
    screen, _ = screen_of(base_cfg)
    tol = plan["tolerance"]
    history_path = here / "history.json"
    history = json.loads(history_path.read_text()) if history_path.exists() else []
    root = Path(a.run_root)
    root.mkdir(parents=True, exist_ok=True)
    if not history:
        table_dir = repo_tables / plan["first_table"]
        table = load_table(table_dir)
        motion = _pad(base_cfg.motion_harmonics)
        history.append(dict(iteration=0, table=os.path.relpath(table_dir, here),
                            checkpoint=plan["first_checkpoint"], driven_with=[h.as_dict() for h in motion],
                            driven_response=response_of(motion, base_cfg.frequency_hz, screen),
                            note="the production run: Table 2"))
    while True:
        last = history[-1]
        table = load_table(here / last["table"])
        if "model" not in last:
            settled = settled_motion(table, settle_s=plan["settle_s"])
            last["model"] = dict(harmonics=[h.as_dict() for h in settled["harmonics"]],
                                 residual=settled["residual"], mean_q_m=settled["mean_q_m"],
                                 response=response_of(settled["harmonics"], base_cfg.frequency_hz,
                                                     table.screen()[0]))
            meta = table.metadata
            last["table_numbers"] = dict(
                holdup_slice_kg=meta["loop"]["mean_ore_mass_kg"],
                spectrum_Fy_model_N=meta["checks"]["spectrum_Fy_model_N"],
                mean_force_model=meta["checks"]["mean_force_model"],
                wall_time_s=meta["run"]["wall_time_s"], window_s=[meta["loop"]["start_in_run_s"],
                                                                  meta["loop"]["end_in_run_s"]])
            if len(history) > 1:
                last["change_from_previous"] = _changes(history[-2]["model"]["response"],
                                                        last["model"]["response"])
            write_json_atomically(history_path, history)
        r = last["model"]["response"]
        print(f"iteration {last['iteration']}: model on its table: stroke A "
              f"{r['stroke_A_m'] * 1e3:.4f} mm at {r['direction_A_deg']:.3f} deg, theta "
              f"{r['theta_amplitude_rad']:.4e} rad", flush=True)
        ch = last.get("change_from_previous")
        if ch is not None and (ch["stroke_A_rel"] < tol["stroke_rel"]
                               and ch["direction_A_deg"] < tol["direction_deg"]
                               and ch["theta_rel"] < tol["theta_rel"]):
            print(f"converged after {last['iteration']} iterations: {ch}", flush=True)
            name = plan.get("converged_table")
            dest = repo_tables / name if name else None
            if dest is not None and (here / last["table"]).resolve() != dest.resolve():
                if a.model_only:
                    print(f"model only: {last['table']} not moved to {dest}", flush=True)
                else:
                    shipped = last["table"]
                    ship_converged(here, history, dest, plan, history_path)
                    print(f"shipped {shipped} as {dest}", flush=True)
            return 0
        if a.model_only or last["iteration"] >= a.max_iterations:
            print("stopping without convergence (model only or iteration limit)", flush=True)
            return 0 if a.model_only else 3
        k = last["iteration"] + 1
        driven = harmonics_from_rows(last["driven_with"])
        target = harmonics_from_rows(last["model"]["harmonics"])
        motion = relax(driven, target, float(plan.get("relaxation", 1.0)))
        name = f"twoway_k{k:02d}"
        ckpt = read_checkpoint(here / last["checkpoint"])
        start_s = float(ckpt["time_s"])
        end_s = start_s + plan["adapt_s"] + plan["window_s"]
        cfg_path = here / f"{name}.toml"
        if not cfg_path.exists():
            cfg_path.write_text(_config_text(
                base_text, motion, name=name, end_s=round(end_s, 6),
                checkpoint_rel=os.path.relpath(here / last["checkpoint"], here), cfg=base_cfg,
                source=f"two-way iteration {k}: the model's settled Case 2 motion on {last['table']}"
                       f" (relaxation {plan.get('relaxation', 1.0)})"))
        run_dir = root / name
        if not (run_dir / DONE_FILE).exists():
            run(cfg_path, run_dir, np_procs=a.np_procs, echo=lambda s: print(s, flush=True))
        table_dir = here / name
        if not table_dir.exists():
            make_table(run_dir, table_dir, not_before_s=start_s + plan["adapt_s"])
        ckpt_dir = here / f"{name}_end"
        if not ckpt_dir.exists():
            write_checkpoint(run_dir, ckpt_dir)
        history.append(dict(iteration=k, table=name, checkpoint=f"{name}_end",
                            driven_with=[h.as_dict() for h in motion],
                            driven_response=response_of(motion, base_cfg.frequency_hz, screen)))
        write_json_atomically(history_path, history)


if __name__ == "__main__":
    sys.exit(main())
