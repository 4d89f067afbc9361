"""From a finished LIGGGHTS run to a force table, Case 1 ore data and partition curves.

Inputs are the run folder's segments (forces.txt, mass.txt, dumps, outlet logs) and
run_info.json. Outputs (``make_table``): a table folder in the format of
vibscreen.dem_table, with metadata (checks, Case 1 ore, partition curves) and a PNG of the
force history and its spectrum in multiples of the running speed.
"""
from __future__ import annotations

import json
import math
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..dem_table import write_table
from ..loading import ore_from_particles
from ..parameters import reference_deck_geometry, reference_empty_screen
from .config import DemConfig, load_config

__all__ = ["RunData", "read_run", "SteadyWindow", "find_steady_window", "NotSteadyError",
           "ore_on_decks_mask", "case1_from_dumps", "partition_curves", "mass_balance",
           "spectrum_multiples", "weight_check", "make_table"]


class NotSteadyError(RuntimeError):
    """The ore mass on the decks never levels within the band for long enough."""


@dataclass
class RunData:
    step: np.ndarray          # output step of each force sample (end of its interval)
    t_center_s: np.ndarray    # centre of each averaging interval, DEM time
    fx_dem_n: np.ndarray      # slice, sum of the screen meshes (decks + walls)
    fy_dem_n: np.ndarray
    mz_dem_nm: np.ndarray     # about the empty screen's cm
    fy_by_mesh_n: dict
    ore_mass_kg: np.ndarray   # on the decks, at the same steps
    n_particles: np.ndarray
    dt_s: float
    nout: int
    info: dict


def _read_segment_table(path: Path) -> np.ndarray:
    rows = []
    with open(path) as fh:
        for line in fh:
            if line.startswith("#") or not line.strip():
                continue
            rows.append([float(v) for v in line.split()])
    return np.array(rows) if rows else np.zeros((0, 0))


def _join(run_dir: Path, name: str) -> np.ndarray:
    """Rows of seg*/name joined by step: a later segment replaces steps it repeats."""
    by_step: dict[int, list[float]] = {}
    for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
        path = seg / name
        if not path.exists():
            continue
        arr = _read_segment_table(path)
        for row in arr:
            by_step[int(row[0])] = list(row)
    if not by_step:
        raise FileNotFoundError(f"no {name} in the segments of {run_dir}")
    steps = sorted(by_step)
    return np.array([by_step[s] for s in steps])


def read_run(run_dir: str | Path, cut_at_s: float | None = None) -> RunData:
    """The run's force and mass samples, joined over segments; with ``cut_at_s`` only the
    samples whose interval ends by then (for a run whose later part is not usable)."""
    run_dir = Path(run_dir)
    info = json.loads((run_dir / "run_info.json").read_text())
    dt, nout = float(info["dt_s"]), int(info["force_output_every_steps"])
    f = _join(run_dir, "forces.txt")
    m = _join(run_dir, "mass.txt")
    f = f[f[:, 0] > 0]
    if cut_at_s is not None:
        f = f[f[:, 0] * dt <= cut_at_s + 1e-12]
    m = m[np.isin(m[:, 0], f[:, 0])]
    if not np.array_equal(m[:, 0], f[:, 0]):
        raise ValueError(f"{run_dir}: forces and masses were not written at the same steps")
    step = f[:, 0].astype(int)
    if np.any(np.diff(step) != nout):
        gap = int(np.flatnonzero(np.diff(step) != nout)[0])
        raise ValueError(f"{run_dir}: force samples jump from step {step[gap]} to "
                         f"{step[gap + 1]}; expected every {nout}")
    # ave/time averages the forces of steps N-nout+1 .. N, each evaluated at the end of its
    # step, so the sample belongs to the centre (N - (nout-1)/2) dt.
    t_center = (step - 0.5 * (nout - 1)) * dt
    # columns: step, upper fx fy mz, lower fx fy mz, walls fx fy mz, ref x y
    fx = f[:, 1] + f[:, 4] + f[:, 7]
    fy = f[:, 2] + f[:, 5] + f[:, 8]
    mz = f[:, 3] + f[:, 6] + f[:, 9]
    return RunData(step=step, t_center_s=t_center, fx_dem_n=fx, fy_dem_n=fy, mz_dem_nm=mz,
                   fy_by_mesh_n={"upper": f[:, 2], "lower": f[:, 5], "walls": f[:, 8]},
                   ore_mass_kg=m[:, 1], n_particles=m[:, 2], dt_s=dt, nout=nout, info=info)


@dataclass(frozen=True)
class SteadyWindow:
    first_sample: int     # index into RunData arrays
    n_samples: int
    n_periods: int
    start_s: float        # DEM time of the window's start (start of its first interval)
    band: float
    steady: bool          # False: the pipeline's fallback for runs too short to level
    mean_mass_kg: float
    accumulation_kg_s: float      # fitted rate of change of the ore mass in the window
    max_accumulation_kg_s: float  # the steadiness limit on it
    per_period_mass_kg: list


def find_steady_window(data: RunData, steps_per_period: int, feed_kg_s: float,
                       band: float = 0.03, max_accumulation: float = 0.05,
                       min_periods: int = 32, require_steady: bool = True,
                       not_before_s: float | None = None,
                       periods_multiple: int = 1) -> SteadyWindow:
    """Earliest whole-period window, running to the last whole period, over which the ore
    on the decks is steady: every per-period mean within +-band of the window's mean, and
    the fitted rate of change of the mass below max_accumulation times the feed rate
    (outflow balances inflow; a band alone would pass a short window of a filling deck).
    Periods start at whole multiples of the period in DEM time. ``not_before_s``: the
    window starts no earlier (a run continued from another state with a new feed or
    motion: the bed needs about a residence time to adapt, which a band can miss when the
    change is small). ``periods_multiple``: the window's number of periods is a multiple
    of it (2 for a bed that bounces at half the drive frequency: the looped table then
    joins in phase, and the half orders of its spectrum sit on a bin).
    """
    if not (isinstance(periods_multiple, int) and periods_multiple >= 1):
        raise ValueError(f"periods_multiple = {periods_multiple!r}; expected a whole number >= 1")
    per = steps_per_period // data.nout
    if per * data.nout != steps_per_period:
        raise ValueError(f"steps_per_period {steps_per_period} is not a multiple of the output "
                         f"interval {data.nout}")
    if not feed_kg_s > 0:
        raise ValueError(f"feed_kg_s = {feed_kg_s!r}; expected the positive feed rate")
    # sample k covers steps (step_k - nout, step_k]; a period starts where step_k - nout is
    # a multiple of steps_per_period
    starts = np.flatnonzero((data.step - data.nout) % steps_per_period == 0)
    if not_before_s is not None:
        starts = starts[(data.step[starts] - data.nout) * data.dt_s >= not_before_s - 1e-9]
    if starts.size == 0:
        raise NotSteadyError("no whole excitation period in the data")
    first = int(starts[0])
    n_periods_total = (len(data.step) - first) // per
    if n_periods_total < 1:
        raise NotSteadyError("no whole excitation period in the data")
    pm = data.ore_mass_kg[first:first + n_periods_total * per].reshape(n_periods_total, per)
    pm = pm.mean(axis=1)
    period_s = steps_per_period * data.dt_s
    max_rate = max_accumulation * feed_kg_s
    chosen = None
    rates = []
    for k in range(0, n_periods_total - min_periods + 1):
        if (n_periods_total - k) % periods_multiple:
            continue
        tail = pm[k:]
        mean = tail.mean()
        rate = np.polyfit(np.arange(tail.size) * period_s, tail, 1)[0]
        rates.append(rate)
        if mean > 0 and np.max(np.abs(tail - mean)) <= band * mean and abs(rate) <= max_rate:
            chosen = k
            break
    steady = chosen is not None
    if not steady:
        if require_steady:
            last = (f"{rates[-1]:.3f} kg/s over the last {min_periods} periods"
                    if rates else "no window long enough")
            raise NotSteadyError(
                f"the ore on the decks is not steady over any window of at least "
                f"{min_periods} periods (band +-{band:.0%}, accumulation below "
                f"{max_rate:.3f} kg/s = {max_accumulation:.0%} of the feed): {last}; "
                f"per-period means of the last periods: "
                f"{np.round(pm[-min_periods:], 2).tolist()} kg")
        # the last min_periods, lengthened to the multiple (as far as the data go)
        n_last = min(-(-min_periods // periods_multiple) * periods_multiple,
                     n_periods_total - n_periods_total % periods_multiple)
        if n_last < 1:
            raise NotSteadyError(f"fewer than periods_multiple = {periods_multiple} whole "
                                 f"excitation periods in the data")
        chosen = n_periods_total - n_last
    i0 = first + chosen * per
    n_per = n_periods_total - chosen
    start_step = int(data.step[i0]) - data.nout
    tail = pm[chosen:]
    rate = float(np.polyfit(np.arange(tail.size) * period_s, tail, 1)[0]) if tail.size > 1 else 0.0
    return SteadyWindow(first_sample=i0, n_samples=n_per * per, n_periods=n_per,
                        start_s=(start_step + 0.5) * data.dt_s, band=band, steady=steady,
                        mean_mass_kg=float(tail.mean()), accumulation_kg_s=rate,
                        max_accumulation_kg_s=max_rate,
                        per_period_mass_kg=[round(float(v), 4) for v in pm])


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


def read_dump(path: str | Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        lines = fh.readlines()
    for k, line in enumerate(lines):
        if line.startswith("ITEM: ATOMS"):
            names = line.split()[2:]
            body = lines[k + 1:]
            break
    else:
        raise ValueError(f"{path}: no 'ITEM: ATOMS' section")
    arr = np.loadtxt(body, ndmin=2) if body else np.zeros((0, len(names)))
    return {n: arr[:, i] for i, n in enumerate(names)}


def _dump_files(run_dir: Path) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
        for p in seg.glob("dump.*.txt"):
            out[int(p.name.split(".")[1])] = p
    return out


def case1_from_dumps(run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float) -> dict:
    """Equations (1a)-(1f) (vibscreen.loading) on each dump in [t0, t1], full machine,
    then averaged over the dumps (the paper uses the steady-state averages)."""
    empty = reference_empty_screen()
    deck = reference_deck_geometry()
    rows = []
    for step, path in sorted(_dump_files(run_dir).items()):
        t = step * cfg.dt_s
        if not t0_s <= t <= t1_s:
            continue
        d = read_dump(path)
        if d["x"].size == 0:
            continue
        on = ore_on_decks_mask(d["x"], d["y"], cfg)
        if not on.any():
            continue
        ore = ore_from_particles(d["mass"][on], d["radius"][on], d["x"][on], d["y"][on],
                                 empty, deck, scale=cfg.dem_scale,
                                 particle_inertia="solid_sphere")
        pegged = in_slots_mask(d["x"], d["y"], d["radius"], cfg)
        rows.append((t, int(on.sum()), ore.M_ore, ore.I_ore, ore.a_ore, ore.h_ore,
                     float(d["mass"][pegged].sum()), int(pegged.sum())))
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


def _read_outlet(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(atom IDs, diameters m, times s or None) of the particles logged by one fix
    massflow/mesh file.

    The header names the columns ('# ID diameter x ...', with 'time' after ID when the
    writeTime keyword is set), so the columns are found by name.
    """
    with open(path) as fh:
        header = fh.readline()
        names = header.lstrip("#").split("(")[0].split()
        for need in ("ID", "diameter"):
            if need not in names:
                raise ValueError(f"{path}: header {header.strip()!r} has no {need!r} column")
        ki, kd = names.index("ID"), names.index("diameter")
        kt = names.index("time") if "time" in names else None
        rows = [line.split() for line in fh if line.strip() and not line.startswith("#")]
    ids = np.array([int(r[ki]) for r in rows], dtype=np.int64)
    d = np.array([float(r[kd]) for r in rows])
    t = np.array([float(r[kt]) for r in rows]) if kt is not None else None
    return ids, d, t


def _count_class(diameters_m: np.ndarray, diameter_m: float) -> int:
    """How many of these particles belong to the size class of ``diameter_m``: the logs
    print 4 significant digits, and the classes differ by far more than that."""
    return int(np.sum(np.isclose(diameters_m, diameter_m, rtol=1e-3)))


def partition_curves(run_dir: Path, cfg: DemConfig, cut_at_s: float | None = None) -> dict:
    """Per size class: particles that left over the upper deck's end, over the lower deck's
    end and through the lower deck, over the whole run; and the partition numbers
    (share of the class's feed that reports over each deck's end)."""
    outlets = {name: _cut_at(run_dir, name, d, t, cut_at_s)
               for name, (_, d, t) in outlet_records(run_dir, cfg.dt_s).items()}
    classes = []
    for c in cfg.size_classes:
        counts = {}
        for name, a in outlets.items():
            counts[name] = _count_class(a, c.diameter_m)
        total = sum(counts.values())
        reached_lower = counts["lower"] + counts["under"]
        classes.append(dict(
            diameter_mm=round(c.diameter_m * 1e3, 3), left_over_upper=counts["upper"],
            left_over_lower=counts["lower"], passed_lower=counts["under"],
            upper_deck_partition=(counts["upper"] / total) if total else None,
            lower_deck_partition=(counts["lower"] / reached_lower) if reached_lower else None))
    basis = ("all particles that left the screen during the run" if cut_at_s is None else
             f"all particles that left the screen by {cut_at_s} s")
    return dict(basis=basis, classes=classes,
                note=("LIGGGHTS requires soft_particles for the paper's 5e5 Pa walls; with them "
                      "some spheres wider than a slot squeeze through it, so a partition above "
                      "zero for sizes above the slot width is what the model computes, not a "
                      "counting error"))


def _printed_time_resolution_s(t_s: float) -> float:
    """The step of the times fix massflow/mesh prints: 4 significant digits (129.1, 150)."""
    return 10.0 ** (math.floor(math.log10(max(abs(t_s), 1e-30))) - 3)


OUTLETS = ("upper", "lower", "under")


def _segment_starts(run_dir: Path) -> list[tuple[Path, int]]:
    """(folder, start step) of each segment of a run, in order (0 for a segment without
    segment.json: the first one of runs made before it was written)."""
    out = []
    for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
        meta = seg / "segment.json"
        out.append((seg, json.loads(meta.read_text())["start_step"] if meta.exists() else 0))
    return out


def outlet_records(run_dir: Path, dt_s: float) -> dict[str, tuple]:
    """Per outlet, (atom IDs, diameters m, crossing times s or None) of the particles that
    left through it over all segments, each particle once.

    A resumed segment simulates again what the previous one ran after its restart step, so
    a particle that left then is logged twice. The logs print times to 4 significant
    digits (0.1 s at 100-999 s), too coarse to cut at the restart step, so a record of
    segment k is dropped when the particle's ID is logged by a later segment (at any
    outlet), or when its printed time is clearly after the restart. Times are None only
    for a single segment whose logs have no time column.
    """
    seg_starts = _segment_starts(run_dir)
    segs = [seg for seg, _ in seg_starts]
    starts = [step * dt_s for _, step in seg_starts]
    per_seg = []
    for seg in segs:
        recs = {}
        for name in OUTLETS:
            # one process writes out_<name>.txt; under mpirun each rank writes
            # out_<name>.txt.<rank> with the particles it deleted
            paths = sorted(seg.glob(f"out_{name}.txt")) + sorted(seg.glob(f"out_{name}.txt.[0-9]*"))
            if not paths:
                raise FileNotFoundError(f"{seg}: no outlet log out_{name}.txt (or per-rank "
                                        f"out_{name}.txt.<rank>): the partition cannot be "
                                        "counted")
            parts = [_read_outlet(p) for p in paths]
            untimed = [str(p) for p, q in zip(paths, parts) if q[2] is None]
            recs[name] = (np.concatenate([q[0] for q in parts]),
                          np.concatenate([q[1] for q in parts]),
                          None if untimed else np.concatenate([q[2] for q in parts]), untimed)
        per_seg.append(recs)
    later_ids = np.zeros(0, dtype=np.int64)
    kept = [None] * len(segs)
    for k in range(len(segs) - 1, -1, -1):
        recs = per_seg[k]
        out = {}
        for name, (ids, d, t, untimed) in recs.items():
            keep = ~np.isin(ids, later_ids)
            if k + 1 < len(segs):
                if t is None:
                    raise ValueError(f"{', '.join(untimed)}: no time column, so the particles "
                                     "it shares with the resumed segment cannot be told apart")
                keep &= t <= starts[k + 1] + 0.5 * _printed_time_resolution_s(starts[k + 1])
            out[name] = (ids[keep], d[keep], None if t is None else t[keep])
        kept[k] = out
        later_ids = np.concatenate([later_ids] + [ids for ids, _, _, _ in recs.values()])
    if not segs:
        return {name: (np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)) for name in OUTLETS}
    joined = {}
    for name in OUTLETS:
        ts = [kp[name][2] for kp in kept]
        joined[name] = (np.concatenate([kp[name][0] for kp in kept]),
                        np.concatenate([kp[name][1] for kp in kept]),
                        None if any(t is None for t in ts) else np.concatenate(ts))
    return joined


def _cut_at(run_dir: Path, name: str, d: np.ndarray, t: np.ndarray | None,
            cut_at_s: float | None) -> np.ndarray:
    """The diameters of one outlet's records up to cut_at_s (all of them without a cut)."""
    if cut_at_s is None:
        return d
    if t is None:
        raise ValueError(f"{run_dir}: the outlet log out_{name}.txt has no time column to "
                         f"cut at {cut_at_s} s")
    return d[t <= cut_at_s]


_INSERTED = re.compile(r"inserted (\d+) particle templates .*? at step (\d+)\s*\n"
                       r"\s*- a total of (\d+) particle templates")


def inserted_totals(run_dir: Path) -> tuple[dict[int, int], dict[int, int]]:
    """The feed's running count of inserted particles from the segments' LIGGGHTS logs
    ('inserted n particle templates ... at step S' / 'a total of N particle templates ...
    inserted so far'): (count after each insertion step, count at each segment's start),
    a later segment replacing the steps it simulates again. The running count survives a
    restart; a segment's first line gives the count at its start (its total less its n).
    A segment stopped by a signal may lose its log's tail, which leaves a gap in the
    insertion steps before the next segment's start (``_inserted_between`` refuses it)."""
    after: dict[int, int] = {}
    at_start: dict[int, int] = {}
    for seg, start in _segment_starts(run_dir):
        after = {s: n for s, n in after.items() if s <= start}
        at_start = {s: n for s, n in at_start.items() if s < start}
        log = seg / "log.liggghts"
        if not log.exists():
            continue
        lines = [(int(m.group(2)), int(m.group(1)), int(m.group(3)))   # (step, n, total)
                 for m in _INSERTED.finditer(log.read_text())]
        if lines:
            at_start[start] = lines[0][2] - lines[0][1]
        for step, _, total in lines:
            after[step] = total
    return after, at_start


def _inserted_by(totals, step: int) -> int | None:
    """The running count of inserted particles at a step; None where it is not known (no
    line before it, or the step lies in a lost log tail: the last line before it is more
    than one and a half insertion intervals back)."""
    after, at_start = totals
    steps = sorted(after)
    gaps = np.diff(steps)
    interval = float(np.median(gaps)) if gaps.size else None
    lines = [s for s in steps if s <= step]
    starts = [s for s in at_start if s <= step]
    line = max(lines) if lines else None
    seg = max(starts) if starts else None
    if seg is not None and (line is None or seg >= line):
        return at_start[seg]
    if line is None or interval is None or step - line > 1.5 * interval:
        return None
    return after[line]


def _inserted_between(totals, step_a: int, step_b: int) -> int | None:
    """Particles inserted in (step_a, step_b] by the running counts, None if either end's
    count is not known."""
    ca, cb = _inserted_by(totals, step_a), _inserted_by(totals, step_b)
    return None if ca is None or cb is None else cb - ca


def _largest_id(ids: np.ndarray, totals, step: int, path) -> int:
    """The largest particle ID inserted by a dump's step: the dump's own largest (the
    newest particles are still falling from the feed), or for an empty box the log's
    running count (IDs run from 1)."""
    if ids.size:
        return int(ids.max())
    known = _inserted_by(totals, step)
    if known is None:
        raise ValueError(f"mass balance: {path} holds no particle and the LIGGGHTS log has no "
                         f"running count at step {step}: the particles fed cannot be told")
    return known


def mass_balance(run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float) -> dict:
    """The partition's ledger over [t0, t1] (between the dumps nearest inside it), particle
    by particle: every particle in the box at the start (dump a) or fed after it is in the
    box at the end (dump b) or has left by exactly one outlet.

    LIGGGHTS numbers the particles it inserts consecutively, so those fed between the
    dumps are the IDs above dump a's largest, up to dump b's largest (the newest particles
    are still falling from the feed); their count is checked against the insertions the
    LIGGGHTS log reports. A particle neither in dump b nor in an outlet log is lost
    (LIGGGHTS drops atoms that leave the box, ``thermo_modify lost ignore``); one in both is
    counted twice. Per size class the result is: the products of the window (left over the
    upper deck's end, over the lower deck's end, through the lower deck), the particles fed,
    and the feed against the configured one (in the whole fed count and per class against
    the configured class shares; insert/stream feeds in batches, so its rate differs from the
    configured one by its rounding, and a class's count scatters about its share by less
    than a binomial draw would)."""
    dumps = {step: path for step, path in _dump_files(run_dir).items()
             if t0_s - 1e-9 <= step * cfg.dt_s <= t1_s + 1e-9}
    if len(dumps) < 2:
        raise ValueError(f"mass balance: fewer than two particle dumps between {t0_s} and "
                         f"{t1_s} s in {run_dir}")
    step_a, step_b = min(dumps), max(dumps)
    ta, tb = step_a * cfg.dt_s, step_b * cfg.dt_s
    da, db = read_dump(dumps[step_a]), read_dump(dumps[step_b])
    ids_a, ids_b = da["id"].astype(np.int64), db["id"].astype(np.int64)
    records = outlet_records(run_dir, cfg.dt_s)
    rec_ids = np.concatenate([r[0] for r in records.values()])
    if np.unique(rec_ids).size != rec_ids.size:
        raise ValueError(f"mass balance: a particle of {run_dir} is logged by two outlets")
    totals = inserted_totals(run_dir)
    fed_ids = np.arange(_largest_id(ids_a, totals, step_a, dumps[step_a]) + 1,
                        _largest_id(ids_b, totals, step_b, dumps[step_b]) + 1, dtype=np.int64)
    expected_ids = np.concatenate([ids_a, fed_ids])
    # left in the window: present at a or fed since, and no longer in the box at b
    left = {name: np.isin(ids, expected_ids) & ~np.isin(ids, ids_b)
            for name, (ids, _, _) in records.items()}
    left_ids = np.concatenate([records[n][0][left[n]] for n in OUTLETS])
    lost_ids = expected_ids[~np.isin(expected_ids, ids_b) & ~np.isin(expected_ids, left_ids)]
    # a record from well before dump b of a particle that is in dump b: counted twice
    twice = 0
    for ids, _, t in records.values():
        if t is not None:
            early = t < tb - _printed_time_resolution_s(tb)
            twice += int(np.isin(ids[early], ids_b).sum())
    n_inserted_log = _inserted_between(totals, step_a, step_b)
    fed_in_b = np.isin(ids_b, fed_ids)
    fed_left = {name: left[name] & np.isin(records[name][0], fed_ids) for name in OUTLETS}
    span = tb - ta
    total_rate = cfg.particle_rate_per_s
    classes = []
    for c in cfg.size_classes:
        n_a = _count_class(2.0 * da["radius"], c.diameter_m)
        n_b = _count_class(2.0 * db["radius"], c.diameter_m)
        out = {name: _count_class(records[name][1][left[name]], c.diameter_m)
               for name in OUTLETS}
        fed = _count_class(2.0 * db["radius"][fed_in_b], c.diameter_m) + sum(
            _count_class(records[name][1][fed_left[name]], c.diameter_m) for name in OUTLETS)
        rate = cfg.class_particle_rate_per_s(c)
        share = rate / total_rate
        expected_of_fed = share * fed_ids.size
        classes.append(dict(
            diameter_mm=round(c.diameter_m * 1e3, 3), in_box_start=n_a, in_box_end=n_b,
            left_over_upper=out["upper"], left_over_lower=out["lower"],
            passed_lower=out["under"], fed_counted=fed, fed_configured=rate * span,
            relative_difference=fed / (rate * span) - 1.0,
            share_of_fed=fed / fed_ids.size if fed_ids.size else None,
            share_configured=share,
            binomial_sigmas_of_share=((fed - expected_of_fed)
                                      / math.sqrt(max(fed_ids.size * share * (1 - share), 1.0)))))
    classified = sum(cl["in_box_end"] for cl in classes)
    if classified != ids_b.size:
        raise ValueError(f"mass balance: {ids_b.size - classified} particles of dump "
                         f"{dumps[step_b]} belong to no configured size class "
                         f"{[c.diameter_m for c in cfg.size_classes]}")
    mass_counted = sum(cl["fed_counted"] * cfg.particle_mass_kg(cl["diameter_mm"] * 1e-3)
                       for cl in classes)
    mass_configured = cfg.mass_flow_kg_s * span
    return dict(
        from_s=ta, to_s=tb, classes=classes,
        particles_fed=int(fed_ids.size), particles_inserted_by_log=n_inserted_log,
        particles_configured=total_rate * span,
        particles_lost=int(lost_ids.size), particles_counted_twice=twice,
        feed_mass_counted_kg=mass_counted, feed_mass_configured_kg=mass_configured,
        feed_mass_relative_difference=mass_counted / mass_configured - 1.0,
        rule=("particle by particle (atom IDs): those in the box at the start or fed since "
              "(IDs above the start's largest) are in the box at the end or left by one "
              "outlet; fed = the new IDs, checked against the log's insertions; per class "
              "in_box_end - in_box_start + the three outlets = fed_counted; the feed against "
              "the configured rate and class shares"))


def spectrum_multiples(signal: np.ndarray, samples_per_period: int,
                       orders=(0.5, 1, 1.5, 2, 3, 4)) -> dict:
    """Single-sided amplitude at multiples of the running speed (window of whole periods,
    so every integer order sits on a bin; half orders need an even number of periods)."""
    n = signal.size
    n_periods = n // samples_per_period
    spec = np.fft.rfft(signal - signal.mean()) / n
    amp = 2.0 * np.abs(spec)
    out = {}
    for order in orders:
        k = order * n_periods
        if abs(k - round(k)) > 1e-9:
            continue
        k = int(round(k))
        if k < amp.size:
            out[f"{order:g}X"] = float(amp[k])
    k_max = int(np.argmax(amp[1:]) + 1)
    out["largest_order"] = k_max / n_periods
    out["largest_amplitude"] = float(amp[k_max])
    out["mean"] = float(signal.mean())
    return out


def weight_check(fy_dem_n: np.ndarray, ore_mass_kg: np.ndarray, g: float) -> dict:
    mean_fy = float(fy_dem_n.mean())
    weight = float(ore_mass_kg.mean() * g)
    return dict(mean_Fy_dem_N=mean_fy, ore_weight_N=weight,
                relative_error=(mean_fy + weight) / weight if weight > 0 else None,
                max_Fy_dem_N=float(fy_dem_n.max()),
                max_Fy_over_weight=float(fy_dem_n.max()) / weight if weight > 0 else None)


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


def _wall_time(run_dir: Path, segs: list[dict]) -> tuple[float, str]:
    """Sum of the segments' wall times. A segment that was interrupted never recorded its
    own; its time is taken from its start to the last write of its forces file."""
    total = 0.0
    estimated = []
    for sg in segs:
        if "wall_time_s" in sg:
            total += sg["wall_time_s"]
            continue
        start = time.mktime(time.strptime(sg["started_utc"], "%Y-%m-%dT%H:%M:%SZ")) - time.timezone
        last = (run_dir / f"seg{sg['segment']:02d}" / "forces.txt").stat().st_mtime
        total += max(last - start, 0.0)
        estimated.append(sg["segment"])
    note = ("recorded by each segment" if not estimated else
            f"segments {estimated} were interrupted: their time runs from their start to the "
            "last write of their forces file")
    return total, note


def _plot(path: Path, t, fy, fx, m, spp: int, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, figsize=(9, 7))
    ax[0].plot(t, fy / 1e3, lw=0.6, label="F_y (model frame)")
    ax[0].plot(t, fx / 1e3, lw=0.6, label="F_x (model frame)")
    ax[0].set_xlabel("time in the window (s)")
    ax[0].set_ylabel("force, full machine (kN)")
    ax[0].legend(loc="upper right")
    ax[0].set_title(title)
    n = fy.size
    n_periods = n // spp
    amp = 2.0 * np.abs(np.fft.rfft(fy - fy.mean())) / n
    order = np.arange(amp.size) / n_periods
    keep = order <= 8.0
    ax[1].semilogy(order[keep][1:], amp[keep][1:] / 1e3, lw=0.8)
    ax[1].set_xlabel("frequency / running speed (15.75 Hz = 1X)")
    ax[1].set_ylabel("|F_y| amplitude (kN)")
    ax[1].grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(dir=str(path.parent), prefix=".tmp_", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; the figure is for everyone
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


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
    from .runner import DONE_FILE
    run_dir = Path(run_dir)
    finished = (run_dir / DONE_FILE).exists()
    if not finished and not allow_unfinished:
        raise RuntimeError(f"{run_dir} has no {DONE_FILE}: the run has not finished")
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
    case1 = case1_from_dumps(run_dir, cfg, win.start_s, t_end)
    # Spheres wedged in slots move with the deck: when the deck accelerates downwards
    # faster than g they pull it up, by at most m_wedged (a_peak - g). That is the stated
    # bound on the upward force (the rest of the ore can only push or rub).
    a_peak = peak_deck_acceleration_m_s2(cfg)
    wc["wedged_pull_up_bound_N"] = case1["in_slots_mass_slice_kg_max"] * max(
        a_peak - cfg.gravity_m_s2, 0.0)
    wc["peak_deck_acceleration_m_s2"] = a_peak
    parts = partition_curves(run_dir, cfg, cut_at_s)
    parts["mass_balance"] = mass_balance(run_dir, cfg, win.start_s, t_end)
    done = json.loads((run_dir / DONE_FILE).read_text()) if finished else dict(np_procs=None)
    segs = [json.loads(p.read_text()) for p in sorted(run_dir.glob("seg[0-9][0-9]/segment.json"))]
    wall_s, wall_note = _wall_time(run_dir, segs)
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
        case1_ore=case1,
        partition=parts,
    )
    out_dir = Path(out_dir)

    def add_files(folder: Path) -> None:
        # the rendered inputs as run (their hashes are in the metadata), so the table can
        # be repeated even after the template has moved on
        (folder / "inputs").mkdir()
        for sg in segs:
            src = run_dir / sg["input"]
            (folder / "inputs" / src.name).write_text(src.read_text())
        _plot(folder / "force_history_spectrum.png", t_table, s * fy, -s * fx, mass, spp,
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
    meta = make_table(a.run_dir, a.out_dir, band=a.band, max_accumulation=a.max_accumulation,
                      min_periods=a.min_periods,
                      require_steady=not a.allow_unsteady,
                      allow_unfinished=a.allow_unfinished, cut_at_s=a.cut_at,
                      cut_reason=a.cut_reason, not_before_s=a.not_before,
                      periods_multiple=a.periods_multiple)
    print(json.dumps(dict(loop=meta["loop"] | {"per_period_ore_mass_kg": "..."},
                          checks=meta["checks"], case1_ore=meta["case1_ore"]), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
