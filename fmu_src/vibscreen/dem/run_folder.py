"""A LIGGGHTS run's folder, as the runner writes it and everything after it reads it.

    run_info.json       the run: its configuration, time step, output and restart intervals
    seg00, seg01, ...   segments: seg00 the fresh start, each later one a resume from the
                        newest restart file (segment.json: its start step), with its own
                        LIGGGHTS log, forces.txt and mass.txt (the screen meshes' forces and
                        the ore on the decks every nout steps), dumps (dump.<step>.txt) and
                        outlet logs (outlet_<name>.txt: every particle that crossed an
                        outlet plane), progress.csv (the wall-clock time of every thermo
                        line: the run's rate, recomputable)
    restart/            the two alternating restart files (a.restart, b.restart) and
                        final.restart
    DONE.json           written when the run has finished

What this module gives: the done file's name, the segments and their start steps, the
step a restart file was written at, the force and mass records joined over segments
(``read_run``), the dumps, the outlet records and the insertion counts the logs print.
"""
from __future__ import annotations

import calendar
import json
import math
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["DONE_FILE", "PROGRESS_FILE", "RunError", "RunData", "read_run", "read_dump", "dump_files",
           "segments", "segment_starts", "segment_records", "last_step_of_segment",
           "restart_step_from_logs", "read_progress",
           "OUTLETS", "OutletLog", "read_outlet", "outlet_records", "inserted_totals"]


DONE_FILE = "DONE.json"
# in each segment: "utc_epoch_s,step,particles" as each thermo line reached the runner
PROGRESS_FILE = "progress.csv"




class RunError(RuntimeError):
    pass


def segments(run_dir: Path) -> list[int]:
    return sorted(int(p.name[3:]) for p in run_dir.glob("seg[0-9][0-9]") if p.is_dir())


def last_step_of_segment(run_dir: Path, segment: int) -> int:
    """Last time step a segment's forces file reached (its outputs are written each nout)."""
    path = run_dir / f"seg{segment:02d}" / "forces.txt"
    last = -1
    if path.exists():
        with open(path) as fh:
            for line in fh:
                if line.startswith("#") or not line.strip():
                    continue
                last = int(line.split()[0])
    return last


def read_progress(segment_dir: Path) -> list[list[int]]:
    """A segment's progress record: [utc_epoch_s, step, particles] per thermo line ([]
    for a segment written before the runner kept it). A line cut short by the segment's
    interruption, the one without its newline, is left out (its last number may be cut
    too)."""
    path = Path(segment_dir) / PROGRESS_FILE
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().split("\n")[:-1]:
        fields = line.split(",")
        if line.startswith("#"):
            continue
        if len(fields) != 3 or not all(f.isdigit() for f in fields):
            raise RunError(f"{path}: {line!r} is not a progress line: expected "
                           "utc_epoch_s,step,particles (three whole numbers)")
        rows.append([int(f) for f in fields])
    return rows


def segment_records(run_dir: Path) -> list[dict]:
    """Each segment's span and wall time, so a run's rate can be recomputed from its
    records, and its progress record (``read_progress``: the rate over any part of it).
    A segment that was interrupted (every session boundary interrupts one) never wrote
    its own wall time; its time runs from its start to the last write of its forces file,
    and the record says it is estimated."""
    out = []
    for k in segments(run_dir):
        path = run_dir / f"seg{k:02d}" / "segment.json"
        if not path.is_file():
            continue            # a launch that failed before it wrote its record
        sg = json.loads(path.read_text())
        forces = run_dir / f"seg{k:02d}" / "forces.txt"
        if "wall_time_s" in sg:
            wall_s, estimated = float(sg["wall_time_s"]), False
        else:
            start = calendar.timegm(time.strptime(sg["started_utc"], "%Y-%m-%dT%H:%M:%SZ"))
            wall_s = max(forces.stat().st_mtime - start, 0.0) if forces.exists() else 0.0
            estimated = True
        out.append(dict(segment=k, start_step=int(sg["start_step"]),
                        end_step=last_step_of_segment(run_dir, k),
                        np_procs=sg["np_procs"] if "np_procs" in sg else _np_of(sg["command"]),
                        wall_time_s=wall_s,
                        wall_time_estimated=estimated,
                        progress=read_progress(path.parent)))
    return out


def _np_of(command: list[str]) -> int | None:
    """The ranks of a segment written before segment.json kept them, from its command as the
    runner builds it (launcher + [stdbuf -oL] + liggghts -in ...): one without a launcher,
    mpirun's -np or -n, None for another launcher."""
    launcher = command[:command.index("-in") - 1] if "-in" in command else command
    if len(launcher) >= 2 and Path(launcher[-2]).name == "stdbuf":
        launcher = launcher[:-2]
    if not launcher:
        return 1
    for flag in ("-np", "-n"):
        if flag in launcher:
            return int(launcher[launcher.index(flag) + 1])
    return None


def restart_step_from_logs(run_dir: Path, name: str) -> int:
    """Step at which restart/<name> was last written, from the segments' LIGGGHTS logs.

    LAMMPS writes the alternating files at multiples of the restart interval; the newest
    one holds the largest such multiple that the run reached. The forces file of each
    segment gives the last step reached.
    """
    info = json.loads((run_dir / "run_info.json").read_text())
    every = info["restart_every_steps"]
    reached = max(last_step_of_segment(run_dir, k) for k in segments(run_dir))
    if reached < every:
        raise RunError(f"no restart file was completed in {run_dir} (reached step {reached}, "
                       f"restart every {every})")
    return (reached // every) * every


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


def dump_files(run_dir: Path) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
        for p in seg.glob("dump.*.txt"):
            out[int(p.name.split(".")[1])] = p
    return out


class OutletLog(NamedTuple):
    """The particles one fix massflow/mesh logged: atom IDs, diameters (m), crossing times
    (s; None when the log has no time column) and the x_dem of each crossing (m)."""
    ids: np.ndarray
    diameters_m: np.ndarray
    times_s: np.ndarray | None
    x_m: np.ndarray


def read_outlet(path: Path) -> OutletLog:
    """The particles logged by one fix massflow/mesh file.

    The header names the columns ('# ID diameter x ...', with 'time' after ID when the
    writeTime keyword is set), so the columns are found by name.
    """
    with open(path) as fh:
        header = fh.readline()
        names = header.lstrip("#").split("(")[0].split()
        for need in ("ID", "diameter", "x"):
            if need not in names:
                raise ValueError(f"{path}: header {header.strip()!r} has no {need!r} column")
        ki, kd, kx = names.index("ID"), names.index("diameter"), names.index("x")
        kt = names.index("time") if "time" in names else None
        rows = [line.split() for line in fh if line.strip() and not line.startswith("#")]
    ids = np.array([int(r[ki]) for r in rows], dtype=np.int64)
    d = np.array([float(r[kd]) for r in rows])
    x = np.array([float(r[kx]) for r in rows])
    t = np.array([float(r[kt]) for r in rows]) if kt is not None else None
    return OutletLog(ids, d, t, x)


def _printed_time_resolution_s(t_s: float) -> float:
    """The step of the times fix massflow/mesh prints: 4 significant digits (129.1, 150)."""
    return 10.0 ** (math.floor(math.log10(max(abs(t_s), 1e-30))) - 3)


OUTLETS = ("upper", "lower", "under")


def segment_starts(run_dir: Path) -> list[tuple[Path, int]]:
    """(folder, start step) of each segment of a run, in order (0 for a segment without
    segment.json: the first one of runs made before it was written)."""
    out = []
    for seg in sorted(run_dir.glob("seg[0-9][0-9]")):
        meta = seg / "segment.json"
        out.append((seg, json.loads(meta.read_text())["start_step"] if meta.exists() else 0))
    return out


def outlet_records(run_dir: Path, dt_s: float) -> dict[str, tuple]:
    """Per outlet, the ``OutletLog`` (atom IDs, diameters, crossing times or None, x) of the
    particles that left through it over all segments, each particle once.

    A resumed segment simulates again what the previous one ran after its restart step, so
    a particle that left then is logged twice. The logs print times to 4 significant
    digits (0.1 s at 100-999 s), too coarse to cut at the restart step, so a record of
    segment k is dropped when the particle's ID is logged by a later segment (at any
    outlet), or when its printed time is clearly after the restart. Times are None only
    for a single segment whose logs have no time column.
    """
    seg_starts = segment_starts(run_dir)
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
            parts = [read_outlet(p) for p in paths]
            untimed = [str(p) for p, q in zip(paths, parts) if q.times_s is None]
            recs[name] = (OutletLog(np.concatenate([q.ids for q in parts]),
                                    np.concatenate([q.diameters_m for q in parts]),
                                    None if untimed else np.concatenate([q.times_s for q in parts]),
                                    np.concatenate([q.x_m for q in parts])), untimed)
        per_seg.append(recs)
    later_ids = np.zeros(0, dtype=np.int64)
    kept = [None] * len(segs)
    for k in range(len(segs) - 1, -1, -1):
        recs = per_seg[k]
        out = {}
        for name, (log, untimed) in recs.items():
            ids, t = log.ids, log.times_s
            keep = ~np.isin(ids, later_ids)
            if k + 1 < len(segs):
                if t is None:
                    raise ValueError(f"{', '.join(untimed)}: no time column, so the particles "
                                     "it shares with the resumed segment cannot be told apart")
                keep &= t <= starts[k + 1] + 0.5 * _printed_time_resolution_s(starts[k + 1])
            out[name] = OutletLog(ids[keep], log.diameters_m[keep],
                                  None if t is None else t[keep], log.x_m[keep])
        kept[k] = out
        later_ids = np.concatenate([later_ids] + [log.ids for log, _ in recs.values()])
    if not segs:
        return {name: OutletLog(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0),
                                np.zeros(0)) for name in OUTLETS}
    joined = {}
    for name in OUTLETS:
        ts = [kp[name].times_s for kp in kept]
        joined[name] = OutletLog(np.concatenate([kp[name].ids for kp in kept]),
                                 np.concatenate([kp[name].diameters_m for kp in kept]),
                                 None if any(t is None for t in ts) else np.concatenate(ts),
                                 np.concatenate([kp[name].x_m for kp in kept]))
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
    for seg, start in segment_starts(run_dir):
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
