"""From a finished LIGGGHTS run to a force table, Case 1 ore data and partition curves.

The jobs it puts together live beside it: the run folder's records (run_folder), the
steady window (steady), the partition ledger (ledger), the spectrum, checks and plot
(spectra); here the Case 1 ore from the dumps and the table itself (``make_table``).

Inputs are the run folder's segments (forces.txt, mass.txt, dumps, outlet logs) and
run_info.json. Outputs (``make_table``): a table folder in the format of
vibscreen.dem_table, with metadata (checks, Case 1 ore, partition curves) and a PNG of the
force history and its spectrum in multiples of the running speed.
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..dem_table import TableError, write_table
from ..loading import ore_from_particles
from ..parameters import (deck_geometry_from, paper_names_of_screen, reference_deck_geometry,
                          reference_empty_screen, screen_from_paper_names)
from .config import DemConfig, load_config
from .ledger import class_index, mass_balance, partition_curves
from .run_folder import DONE_FILE, dump_files, read_dump, read_run, segment_records
from .spectra import plot_history, spectrum_multiples, weight_check
from .steady import NotSteadyError, find_steady_window

__all__ = ["ore_on_decks_mask", "in_slots_mask", "case1_from_dumps", "make_table"]




def ore_on_decks_mask(x_m, y_m, cfg: DemConfig) -> np.ndarray:
    """Particles counted as ore on the decks: the same region as the run's mass sampling
    (between the lower deck's underside and a band above the upper deck, x within the deck)."""
    x = np.asarray(x_m)
    y = np.asarray(y_m)
    tb = math.tan(cfg.slope_rad)
    below = cfg.deck_thickness_m / math.cos(cfg.slope_rad) + 0.005
    return ((x >= 0.0) & (x <= cfg.upper.discharge_x_m)
            & (y > cfg.lower.y_feed_m - tb * x - below)
            & (y < cfg.upper.y_feed_m - tb * x + cfg.band_above_upper_m))


def ore_per_class_kg(dump: dict, on_decks: np.ndarray, class_of: np.ndarray,
                     n_classes: int) -> np.ndarray:
    """The mass of a dump's particles on the decks (``ore_on_decks_mask``) per size class
    (``class_of``: each particle's class index): what the steadiness criterion fits."""
    return np.array([dump["mass"][on_decks & (class_of == k)].sum() for k in range(n_classes)])


def in_slots_mask(x_m, y_m, radius_m, cfg: DemConfig) -> np.ndarray:
    """Particles sitting in a slot: centre lower than half a radius above a deck's top
    surface (a sphere resting on the flat deck sits a radius above it; a 21 mm sphere
    wedged between the edges of a 20 mm slot 3.2 mm above it), down through the plate.
    Wedged (pegged) spheres move with the deck, so they load it like part of its mass."""
    x = np.asarray(x_m)
    y = np.asarray(y_m)
    r = np.asarray(radius_m)
    tb, cb = math.tan(cfg.slope_rad), math.cos(cfg.slope_rad)
    on_x = (x >= 0.0) & (x <= cfg.upper.discharge_x_m)
    out = np.zeros(x.shape, dtype=bool)
    for deck in (cfg.upper, cfg.lower):
        depth = (y - (deck.y_feed_m - x * tb)) * cb      # along the deck's normal
        out |= on_x & (depth < 0.5 * r) & (depth > -cfg.deck_thickness_m)
    return out


def peak_deck_acceleration_m_s2(cfg: DemConfig) -> float:
    """Largest vertical acceleration amplitude of any deck point (translation + rotation)."""
    om2 = (2.0 * math.pi * cfg.frequency_hz) ** 2
    lever = max(abs(cfg.cm_x_m), abs(cfg.upper.discharge_x_m - cfg.cm_x_m))
    # harmonics add at worst in phase
    return sum(om2 * h.order ** 2 * (h.y_amplitude_m + h.theta_amplitude_rad * lever)
               for h in cfg.motion_harmonics)


# What a table keeps of its run beside its data, compressed: every segment's outlet logs
# (the ledger's source) and LIGGGHTS' own log, so that the ledger and the run's story can
# be read again from the repository (the run folder itself is not kept).
RECORDS_FOLDER = "records"
_RECORD_GLOBS = ("out_*.txt", "out_*.txt.[0-9]*", "log.liggghts", "mass.txt")


def _record_files(run_dir: Path) -> list[Path]:
    out = []
    for seg in sorted(Path(run_dir).glob("seg[0-9][0-9]")):
        for pattern in _RECORD_GLOBS:
            out += sorted(seg.glob(pattern))
    return out


def record_digests(run_dir: Path) -> dict:
    """SHA-256 of each record file as the run wrote it, by its path in the run folder."""
    import hashlib
    return {str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in _record_files(run_dir)}


def mesh_digests(run_dir: Path) -> dict:
    """SHA-256 of each STL mesh the run read (meshes/), by file name."""
    import hashlib
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted((Path(run_dir) / "meshes").glob("*.stl"))}


def keep_records(run_dir: Path, dest: Path) -> None:
    """The record files, gzip-compressed, under dest/<segment>/ (their digests, of the
    uncompressed bytes, are in the metadata: ``record_digests``)."""
    import gzip
    for p in _record_files(run_dir):
        target = dest / p.relative_to(run_dir).parent / (p.name + ".gz")
        target.parent.mkdir(parents=True, exist_ok=True)
        with gzip.open(target, "wb", compresslevel=9) as fh:
            fh.write(p.read_bytes())


def screen_of(cfg: DemConfig):
    """(ScreenParameters of the empty screen, DeckGeometry) the run is for: its
    configuration's [screen], or the reference screen where it has none (the shipped
    configurations: the paper's screen)."""
    if cfg.screen is None:
        return reference_empty_screen(), reference_deck_geometry()
    return screen_from_paper_names(cfg.screen), deck_geometry_from(cfg.screen)


def screen_record(cfg: DemConfig) -> dict:
    """What a table records of the screen it was made for."""
    if cfg.screen is not None:
        return dict(cfg.screen, source="the configuration's [screen]")
    return dict(name="reference", source="the reference screen (the configuration has no "
                "[screen]: docs/parameter_card.md)", **paper_names_of_screen(*screen_of(cfg)))


class _WindowDump(NamedTuple):
    """What the table needs of one particle dump of its window, read once."""
    t_s: float
    case1: tuple | None          # (particles, M, I, a, h, wedged kg, wedged count); None: no ore
    class_mass_kg: np.ndarray     # ore on the decks per size class


def _read_window(run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float) -> list[_WindowDump]:
    empty, deck = screen_of(cfg)
    diameters = [c.diameter_m for c in cfg.size_classes]
    out = []
    for step, path in sorted(dump_files(run_dir).items()):
        t = step * cfg.dt_s
        if not t0_s <= t <= t1_s:
            continue
        d = read_dump(path)
        on = ore_on_decks_mask(d["x"], d["y"], cfg)
        by_class = ore_per_class_kg(d, on, class_index(2.0 * d["radius"], diameters),
                                    len(diameters))
        row = None
        if on.any():
            ore = ore_from_particles(d["mass"][on], d["radius"][on], d["x"][on], d["y"][on],
                                     empty, deck, scale=cfg.dem_scale,
                                     particle_inertia="solid_sphere")
            pegged = in_slots_mask(d["x"], d["y"], d["radius"], cfg)
            row = (int(on.sum()), ore.M_ore, ore.I_ore, ore.a_ore, ore.h_ore,
                   float(d["mass"][pegged].sum()), int(pegged.sum()))
        out.append(_WindowDump(t, row, by_class))
    return out


def case1_from_dumps(run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float,
                     window: list[_WindowDump] | None = None) -> dict:
    """Equations (1a)-(1f) (vibscreen.loading) on each dump in [t0, t1], full machine,
    then averaged over the dumps (the paper uses the steady-state averages), relative to
    the screen the run is for (``screen_of``)."""
    if window is None:
        window = _read_window(run_dir, cfg, t0_s, t1_s)
    rows = [(w.t_s,) + w.case1 for w in window if w.case1 is not None]
    if not rows:
        raise ValueError(f"no particle dumps with ore on the decks between {t0_s} and {t1_s} s")
    a = np.array(rows)
    return dict(
        n_dumps=len(rows), dump_times_s=[round(float(v), 6) for v in a[:, 0]],
        particles_mean=float(a[:, 1].mean()), particle_inertia="solid_sphere (2/5 m r^2)",
        scale=cfg.dem_scale,
        M_ore_kg=float(a[:, 2].mean()), I_ore_kg_m2=float(a[:, 3].mean()),
        a_ore_m=float(a[:, 4].mean()), h_ore_m=float(a[:, 5].mean()),
        M_ore_std_kg=float(a[:, 2].std()), I_ore_std_kg_m2=float(a[:, 3].std()),
        a_ore_std_m=float(a[:, 4].std()), h_ore_std_m=float(a[:, 5].std()),
        in_slots_mass_slice_kg_mean=float(a[:, 6].mean()),
        in_slots_mass_slice_kg_max=float(a[:, 6].max()),
        in_slots_count_mean=float(a[:, 7].mean()),
    )


def class_accumulation(run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float,
                       max_accumulation: float,
                       window: list[_WindowDump] | None = None) -> list[dict]:
    """Per size class, whether the window is steady for it too: the least-squares rate of
    change of its ore on the decks over the window's dumps (the run's own region,
    ``ore_on_decks_mask``), against max_accumulation of the class's feed. The total
    mass's criterion cannot see one class filling while another drains, nor a small class
    filling at less than max_accumulation of the whole feed (the 12 mm class of the whole
    feed is 4.4 % of it). A class of few large spheres scatters in count by more than its
    limit in a steady flow (79 spheres of 76 mm on the decks move by +-9), so a class is
    steady when its rate lies within its limit plus two standard errors of the fit."""
    if window is None:
        window = _read_window(run_dir, cfg, t0_s, t1_s)
    return class_rates(cfg, [w.t_s for w in window], [w.class_mass_kg for w in window],
                       max_accumulation, f"{run_dir} between {t0_s} and {t1_s} s")


def class_rates(cfg: DemConfig, times_s, class_mass_kg, max_accumulation: float,
                where: str) -> list[dict]:
    """class_accumulation's verdict from the dumps' times and their ore on the decks per
    class (one row per dump, ``ore_on_decks_mask``), for a reader that has them already."""
    if len(times_s) < 3:
        raise ValueError(f"{where}: {len(times_s)} particle dumps; a class's rate of change "
                         "needs at least 3")
    classes = cfg.size_classes
    t = np.asarray(times_s, dtype=float)
    mass = np.asarray(class_mass_kg, dtype=float).T
    tc = t - t.mean()
    out = []
    for k, c in enumerate(classes):
        slope = float(tc @ (mass[k] - mass[k].mean()) / (tc @ tc))
        resid = mass[k] - mass[k].mean() - slope * tc
        se = float(math.sqrt((resid @ resid) / max(t.size - 2, 1) / (tc @ tc)))
        limit = max_accumulation * cfg.mass_flow_full_kg_s * c.mass_fraction
        out.append(dict(diameter_mm=round(c.diameter_m * 1e3, 3), mean_kg=float(mass[k].mean()),
                        accumulation_kg_s=slope, standard_error_kg_s=se,
                        max_accumulation_kg_s=limit, share_of_limit=abs(slope) / limit,
                        steady=bool(abs(slope) <= limit + 2.0 * se), dumps=int(t.size)))
    return out


def _table2_form(cfg: DemConfig) -> dict:
    """The 1X motion as Table 2 gives it (peak-to-peak and phase), for 1X-only motions."""
    hs = cfg.motion_harmonics
    if len(hs) != 1 or hs[0].order != 1:
        return {}
    h = hs[0]
    return dict(x_peak_to_peak_m=2 * h.x_amplitude_m, y_peak_to_peak_m=2 * h.y_amplitude_m,
                theta_peak_to_peak_rad=2 * h.theta_amplitude_rad,
                phase_x_deg=math.degrees(h.x_phase_rad), phase_y_deg=math.degrees(h.y_phase_rad),
                phase_theta_deg=math.degrees(h.theta_phase_rad))


def _wall_time(run_dir: Path) -> tuple[float, str]:
    recs = segment_records(run_dir)
    estimated = [r["segment"] for r in recs if r["wall_time_estimated"]]
    note = ("recorded by each segment" if not estimated else
            f"segments {estimated} were interrupted: their time runs from their start to the "
            "last write of their forces file")
    return sum(r["wall_time_s"] for r in recs), note


def _started_from(info: dict) -> dict | None:
    """The state the run started from (run_info's origin: a checkpoint, which records its
    own origin), None for empty decks. The configuration's [start] names the checkpoint it
    was written for; a run continued from a later checkpoint of the same run (a session
    boundary) started elsewhere, and this says where."""
    origin = info.get("origin")
    if origin is None:
        return None
    ck = Path(origin["checkpoint"])
    repo = Path(__file__).resolve().parents[3]
    try:
        ck_name = str(ck.resolve().relative_to(repo))
    except ValueError:
        ck_name = str(ck)
    return dict(checkpoint=ck_name, config=origin.get("config"), step=origin.get("step"),
                time_s=origin.get("time_s"), restart_sha256=origin.get("restart_sha256"))


def make_table(run_dir: str | Path, out_dir: str | Path, *, band: float = 0.03,
               max_accumulation: float = 0.05, min_periods: int = 32,
               require_steady: bool = True, allow_unfinished: bool = False,
               cut_at_s: float | None = None, cut_reason: str | None = None,
               not_before_s: float | None = None, periods_multiple: int = 1) -> dict:
    """Post-process a run into a table folder; return its metadata.

    ``allow_unfinished`` takes a run that was stopped before its configured end (its data
    as far as they go); the metadata then says so (run.finished = false). ``cut_at_s``
    (with ``cut_reason``, both recorded) drops everything after that time.
    """
    if (cut_at_s is None) != (cut_reason is None):
        raise ValueError("cut_at_s and cut_reason go together: a cut must say why")
    run_dir = Path(run_dir)
    if Path(out_dir).exists():
        # before the work: a table is never overwritten
        raise TableError(f"{out_dir} exists; a table is never overwritten: remove it, or "
                         "give another folder")
    finished = (run_dir / DONE_FILE).exists()
    if not finished and not allow_unfinished:
        raise RuntimeError(f"{run_dir} has no {DONE_FILE}: the run has not finished (run it "
                           "to its end, or postprocess --allow-unfinished takes it as far as "
                           "it got)")
    info = json.loads((run_dir / "run_info.json").read_text())
    cfg = load_config(info["config_path"])
    data = read_run(run_dir, cut_at_s)
    win = find_steady_window(data, cfg.steps_per_period, cfg.mass_flow_kg_s, band=band,
                             max_accumulation=max_accumulation, min_periods=min_periods,
                             require_steady=require_steady, not_before_s=not_before_s,
                             periods_multiple=periods_multiple)
    sl = slice(win.first_sample, win.first_sample + win.n_samples)
    h = data.nout * data.dt_s
    t_table = (np.arange(win.n_samples) + 0.5) * h
    fx, fy, mz, mass = (data.fx_dem_n[sl], data.fy_dem_n[sl], data.mz_dem_nm[sl],
                        data.ore_mass_kg[sl])
    spp = cfg.steps_per_period // data.nout
    wc = weight_check(fy, mass, cfg.gravity_m_s2)
    s = cfg.dem_scale
    spec = spectrum_multiples(s * fy, spp)
    t_end = win.start_s + win.n_samples * h
    window_dumps = _read_window(run_dir, cfg, win.start_s, t_end)
    case1 = case1_from_dumps(run_dir, cfg, win.start_s, t_end, window_dumps)
    # Spheres wedged in slots move with the deck: when the deck accelerates downwards
    # faster than g they pull it up, by at most m_wedged (a_peak - g). That is the stated
    # bound on the upward force (the rest of the ore can only push or rub).
    a_peak = peak_deck_acceleration_m_s2(cfg)
    wc["wedged_pull_up_bound_N"] = case1["in_slots_mass_slice_kg_max"] * max(
        a_peak - cfg.gravity_m_s2, 0.0)
    wc["peak_deck_acceleration_m_s2"] = a_peak
    try:
        classes_steady = class_accumulation(run_dir, cfg, win.start_s, t_end, max_accumulation,
                                            window_dumps)
    except ValueError as e:
        if require_steady:
            raise
        classes_steady = str(e)          # a pipeline test's run: too short for the check
    filling = [] if isinstance(classes_steady, str) else [
        c for c in classes_steady if not c["steady"]]
    if filling and require_steady:
        raise NotSteadyError(f"the window {win.start_s:.2f}-{t_end:.2f} s is not steady "
                             "for every size class: " + "; ".join(
                                 f"{c['diameter_mm']:g} mm changes by {c['accumulation_kg_s']:+.3f} "
                                 f"kg/s (limit {c['max_accumulation_kg_s']:.3f}, standard error "
                                 f"{c['standard_error_kg_s']:.3f})" for c in filling))
    parts = partition_curves(run_dir, cfg, cut_at_s)
    parts["mass_balance"] = mass_balance(run_dir, cfg, win.start_s, t_end)
    done = json.loads((run_dir / DONE_FILE).read_text()) if finished else dict(np_procs=None)
    segs = [json.loads(p.read_text()) for p in sorted(run_dir.glob("seg[0-9][0-9]/segment.json"))]
    wall_s, wall_note = _wall_time(run_dir)
    omega = 2.0 * math.pi * cfg.frequency_hz
    meta = dict(
        name=Path(out_dir).name,
        description=(f"Force of the ore on the screen from LIGGGHTS run '{cfg.name}' "
                     f"({'steady window' if win.steady else 'NOT steady: pipeline test only'})"),
        dem_scale=s,
        frames=dict(
            model="x from support A (discharge) toward B (feed), y up, moments counter-clockwise",
            dem="x_dem from the feed end toward the discharge end, y up, z across the slice",
            conversion="Fx = -dem_scale Fx_dem, Fy = dem_scale Fy_dem, M = -dem_scale Mz_dem",
            moment_reference=dict(x_dem_m=cfg.cm_x_m, y_dem_m=cfg.cm_y_m,
                                  what="the empty screen's centre of mass"),
            force_is="sum of contact forces of the particles on all screen meshes (both decks, "
                     "side walls, back wall), i.e. the force of the ore on the screen"),
        excitation=dict(
            frequency_hz=cfg.frequency_hz,
            exciter_angle_at_t0_rad=(omega * win.start_s) % (2.0 * math.pi),
            convention=("the model's exciter force is F sin(Omega t + phi); at the table's t = 0 "
                        "the angle Omega t + phi equals exciter_angle_at_t0_rad, so an FMU whose "
                        "exciter is F sin(Omega t) reads the table at t - angle/Omega"),
            basis=("the DEM deck motion is the Case 1 model's steady response to F sin(Omega t) "
                   "with the same time origin: LIGGGHTS moves u_dem(t) = A cos(Omega t + phase), "
                   "and the consistent linear model of the loaded screen gives x_dem at 90.4 deg "
                   "and y at 92.3 deg in that convention (Table 2: 92.0 and 90.0)")),
        deck_motion=dict(
            source=cfg.motion_source, frame_method=cfg.motion_frame,
            formula=("u_dem(t) = sum over harmonics of amplitude cos(order 2 pi f t + phase), "
                     "DEM frame, about the cm"),
            harmonics=[h.as_dict() for h in cfg.motion_harmonics],
            **_table2_form(cfg),
            cm_x_dem_m=cfg.cm_x_m, cm_y_dem_m=cfg.cm_y_m),
        loop=dict(n_periods=win.n_periods, start_in_run_s=win.start_s, end_in_run_s=t_end,
                  steady=win.steady, band=band, not_before_s=not_before_s,
                  periods_multiple=periods_multiple,
                  criterion=(f"per-period mean ore mass on the decks within +-{band:.0%} of its "
                             f"window mean, and its fitted rate of change below "
                             f"{max_accumulation:.0%} of the feed rate"),
                  accumulation_kg_s=win.accumulation_kg_s,
                  max_accumulation_kg_s=win.max_accumulation_kg_s,
                  steadiness=win.steadiness,
                  class_steadiness=classes_steady,
                  mean_ore_mass_kg=win.mean_mass_kg,
                  per_period_ore_mass_kg=win.per_period_mass_kg),
        sampling=dict(interval_s=h, samples_per_period=spp,
                      what=f"mean over {data.nout} time steps, stamped at the interval centre"),
        run=dict(finished=finished, last_step=int(data.step[-1]),
                 cut_at_s=cut_at_s, cut_reason=cut_reason,
                 reached_time_s=float(data.step[-1] * data.dt_s),
                 config=cfg.name, config_file=os.path.relpath(cfg.source_path,
                                                              Path(__file__).resolve().parents[3]),
                 config_values=cfg.raw, liggghts_version=segs[0]["liggghts_version"] if segs else None,
                 input_sha256=[sg["input_sha256"] for sg in segs],
                 segments=len(segs), wall_time_s=wall_s, wall_time_note=wall_note,
                 np_procs=done.get("np_procs"), dt_s=cfg.dt_s,
                 steps_per_period=cfg.steps_per_period, total_steps=cfg.total_steps,
                 simulated_time_s=cfg.total_steps * cfg.dt_s,
                 particles_in_window_mean=float(data.n_particles[sl].mean()),
                 particles_max=int(data.n_particles.max()),
                 size_classes_mm=[c.diameter_m * 1e3 for c in cfg.size_classes],
                 started_from=_started_from(info),
                 feed_kg_s=cfg.mass_flow_kg_s, mesh_triangles=info["mesh_triangles"],
                 upper_open_area=info["upper_open_area"], lower_open_area=info["lower_open_area"]),
        checks=dict(weight=wc, spectrum_Fy_model_N=spec,
                    mean_force_model=dict(Fx_N=float(-s * fx.mean()), Fy_N=float(s * fy.mean()),
                                          M_Nm=float(-s * mz.mean())),
                    fy_by_mesh_mean_N={k: float(v[sl].mean()) for k, v in data.fy_by_mesh_n.items()}),
        screen=screen_record(cfg),
        case1_ore=case1,
        partition=parts,
    )
    out_dir = Path(out_dir)
    meta["run"]["mesh_sha256"] = mesh_digests(run_dir)
    meta["run"]["records"] = record_digests(run_dir)

    def add_files(folder: Path) -> None:
        # the rendered inputs as run (their hashes are in the metadata), so the table can
        # be repeated even after the template has moved on
        (folder / "inputs").mkdir()
        for sg in segs:
            src = run_dir / sg["input"]
            (folder / "inputs" / src.name).write_text(src.read_text())
        keep_records(run_dir, folder / RECORDS_FOLDER)
        plot_history(folder / "force_history_spectrum.png", t_table, s * fy, -s * fx, mass, spp,
              f"{meta['name']}: ore force on the screen, {win.n_periods} periods "
              f"({'steady' if win.steady else 'not steady'})")

    write_table(out_dir, t_table, fx, fy, mz, mass, meta, add_files=add_files)
    return meta


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.postprocess",
                                description="turn a finished run into a force table")
    p.add_argument("run_dir")
    p.add_argument("out_dir", help="table folder to create, e.g. dem_tables/production")
    p.add_argument("--band", type=float, default=0.03)
    p.add_argument("--max-accumulation", type=float, default=0.05,
                   help="steady: |d(ore mass)/dt| below this fraction of the feed rate")
    p.add_argument("--min-periods", type=int, default=32)
    p.add_argument("--allow-unsteady", action="store_true",
                   help="use the last periods even if the mass never levels (smoke runs)")
    p.add_argument("--allow-unfinished", action="store_true",
                   help="take a run stopped before its configured end, as far as it got")
    p.add_argument("--cut-at", type=float, default=None,
                   help="drop the data after this simulated time (s); needs --cut-reason")
    p.add_argument("--cut-reason", default=None)
    p.add_argument("--not-before", type=float, default=None,
                   help="the window starts no earlier than this simulated time (s): a run "
                        "from a checkpoint with a new feed or motion adapts first")
    p.add_argument("--periods-multiple", type=int, default=1,
                   help="the window's number of periods is a multiple of this (2 for a bed "
                        "bouncing at half the drive frequency)")
    a = p.parse_args(argv)
    try:
        meta = make_table(a.run_dir, a.out_dir, band=a.band,
                          max_accumulation=a.max_accumulation, min_periods=a.min_periods,
                          require_steady=not a.allow_unsteady,
                          allow_unfinished=a.allow_unfinished, cut_at_s=a.cut_at,
                          cut_reason=a.cut_reason, not_before_s=a.not_before,
                          periods_multiple=a.periods_multiple)
    except (TableError, NotSteadyError, RuntimeError, ValueError, OSError) as e:
        # what is wrong with the run or the arguments, said without a traceback
        print(f"postprocess: {e}", file=sys.stderr)
        return 2
    print(json.dumps(dict(loop=meta["loop"] | {"per_period_ore_mass_kg": "..."},
                          checks=meta["checks"], case1_ore=meta["case1_ore"]), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
