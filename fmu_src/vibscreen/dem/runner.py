"""Start, watch and resume a LIGGGHTS run of one configuration.

A run folder holds segments: seg00 is the fresh start, seg01.. continue from the newest
restart file after an interruption. Each segment's outputs (forces, masses, outlets,
dumps) stay in its own folder, so nothing of an earlier segment is overwritten; the
post-processing joins them by time step. A run whose ``DONE.json`` exists is finished and
is never overwritten.
"""
from __future__ import annotations

import dataclasses
import json
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

from ..files import write_json_atomically
from .checkpoint import read_checkpoint, unpack_restart
from .config import DemConfig, load_config
from .input_deck import render_run, render_step_conversion
from .run_folder import (DONE_FILE, PROGRESS_FILE, RunError, last_step_of_segment,
                         restart_step_from_logs, segment_records, segments)

__all__ = ["loop_timing", "liggghts_executable", "liggghts_version", "run", "progress_line",
           "launch_command"]

_THERMO = re.compile(r"^\s*(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s+([-+0-9.eE]+)\s*$")



def liggghts_executable() -> str:
    exe = shutil.which("liggghts")
    if exe is None:
        raise RunError("the 'liggghts' executable is not on PATH; install it with "
                       "'apt-get install -y --no-install-recommends liggghts'")
    return exe


def liggghts_version() -> str:
    """Version string of the installed package (the binary prints it only when running)."""
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "liggghts"],
                             capture_output=True, text=True, check=True).stdout.strip()
        return f"LIGGGHTS (Debian package liggghts {out})"
    except (OSError, subprocess.CalledProcessError):
        return "LIGGGHTS (version unknown: dpkg-query failed)"




def progress_line(step: int, total_steps: int, dt_s: float, recent_steps: int,
                  recent_wall_s: float, n_atoms: int) -> str:
    """One progress line. The rate and the ETA use the recent steps only: the cost per
    step grows with the particle count while the decks fill, so an average since the start
    would promise too early an end."""
    sim_t = step * dt_s
    rate = recent_steps / recent_wall_s if recent_wall_s > 0 else float("nan")
    eta_s = (total_steps - step) / rate if rate > 0 else float("nan")
    return (f"t_sim {sim_t:8.3f} s of {total_steps * dt_s:.3f} s | {n_atoms:6d} particles | "
            f"{rate:7.1f} steps/s = {rate * dt_s * 3600:6.2f} s_sim per hour | "
            f"ETA at this rate {eta_s / 60:6.1f} min")


def launch_command(np_procs: int = 1, launcher: list[str] | None = None) -> list[str]:
    """The MPI launcher and its arguments that go before 'liggghts ...': none for one
    process, ``mpirun --allow-run-as-root -np N`` for N here, or the user's own (a hostfile,
    ``srun`` under SLURM) as given."""
    if launcher:
        if np_procs != 1:
            raise RunError("give either np_procs or a launcher (whose arguments say how many "
                           "processes), not both")
        if shutil.which(launcher[0]) is None:
            raise RunError(f"launcher {launcher[0]!r} is not on PATH")
        return list(launcher)
    if np_procs == 1:
        return []
    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise RunError("np_procs > 1 needs mpirun on PATH")
    return [mpirun, "--allow-run-as-root", "-np", str(np_procs)]


def run(config_path: str | Path, run_dir: str | Path, *, np_procs: int = 1,
        launcher: list[str] | None = None, allow_resume: bool = True, extend: bool = False,
        checkpoint: str | Path | None = None, processors=None, echo=print) -> Path:
    """Run (or resume) the configuration in run_dir; return run_dir once finished.

    ``extend`` continues a finished run from its final restart file when the configuration
    now asks for a longer simulated time (nothing of the finished part is rewritten: the
    extension is a new segment). ``checkpoint`` (or the configuration's [start]
    checkpoint) starts a new run folder from a checkpoint's state instead of empty decks
    (vibscreen.dem.checkpoint): another feed or motion from a steady bed, or the same run
    continued in a later session. ``processors`` (Px, Py, Pz) sets the MPI grid of this
    segment (a matter of speed, not of the result's physics; the configuration's own, if
    any, otherwise).
    """
    cfg: DemConfig = load_config(config_path)
    if processors is not None:
        cfg = dataclasses.replace(cfg, processors=tuple(int(v) for v in processors))
    run_dir = Path(run_dir)
    prefix = launch_command(np_procs, launcher)
    extending = False
    if (run_dir / DONE_FILE).exists():
        done = json.loads((run_dir / DONE_FILE).read_text())
        if not extend:
            raise RunError(f"{run_dir} holds a finished run ({DONE_FILE}); refusing to "
                           "overwrite it. Choose another run folder or remove that one "
                           "deliberately.")
        if cfg.total_steps <= done["total_steps"]:
            raise RunError(f"cannot extend {run_dir}: it ran {done['total_steps']} steps and "
                           f"the configuration asks for {cfg.total_steps}")
        extending = True
    exe = liggghts_executable()
    done_segments = segments(run_dir) if run_dir.exists() else []
    restart_file = None
    start_step = 0
    origin = None
    if extending:
        os.replace(run_dir / DONE_FILE, run_dir / f"DONE.{done['total_steps']}.json")
    checkpoint = checkpoint if checkpoint is not None else cfg.start_checkpoint
    if done_segments:
        if not allow_resume:
            raise RunError(f"{run_dir} has segments {done_segments}; pass allow_resume to continue")
        candidates = [p for p in (run_dir / "restart").glob("[ab].restart")
                      if p.stat().st_size > 0]
        info = json.loads((run_dir / "run_info.json").read_text())
        origin = info.get("origin")
        if not candidates and origin is None:
            raise RunError(f"{run_dir} has segments {done_segments} but no restart file to resume "
                           "from; remove the folder to start over")
        if candidates:
            newest = max(candidates, key=lambda p: p.stat().st_mtime_ns)
            restart_file = f"restart/{newest.name}"
            start_step = restart_step_from_logs(run_dir, newest.name)
        origin_step = None if origin is None else origin.get("run_step", origin["step"])
        if origin is not None and start_step < origin_step:
            # interrupted before its first restart file: start from the checkpoint again
            # (at a finer step: its restart as converted to the run's step count)
            restart_file, start_step = "restart/start.restart", origin_step
        segment = done_segments[-1] + 1
    elif checkpoint is not None:
        meta = read_checkpoint(checkpoint)
        k = meta["dt_s"] / cfg.dt_s
        if round(k) < 1 or abs(k - round(k)) > 1e-9 * k:
            raise RunError(f"checkpoint {checkpoint} has dt {meta['dt_s']} s; the configuration "
                           f"{cfg.name} has {cfg.dt_s} s: expected the same step or the "
                           "checkpoint's a whole multiple of it (the step count is the DEM "
                           "clock: step n of the checkpoint becomes step k n of the run)")
        run_step = int(meta["step"]) * int(round(k))
        if run_step >= cfg.total_steps:
            raise RunError(f"checkpoint {checkpoint} is at step {meta['step']}; the "
                           f"configuration ends at step {cfg.total_steps}: nothing to run")
        (run_dir / "restart").mkdir(parents=True, exist_ok=True)
        unpack_restart(meta, run_dir / "restart" / "start.restart")
        if run_step != int(meta["step"]):
            _convert_restart(cfg, run_dir, exe, run_step, echo)
        restart_file, start_step = "restart/start.restart", run_step
        origin = dict(checkpoint=meta["folder"], config=meta["config"], step=meta["step"],
                      time_s=meta["time_s"], feed_inserted_kg=meta["feed_inserted_kg"],
                      restart_sha256=meta["restart_sha256"], dt_s=meta["dt_s"],
                      run_step=run_step)
        segment = 0
    else:
        segment = 0
    start_time_s = start_step * cfg.dt_s
    in_path, digest = render_run(cfg, run_dir, segment, restart_file, start_time_s, origin)
    cmd = [exe, "-in", in_path.name, "-log", f"seg{segment:02d}/log.liggghts"]
    stdbuf = shutil.which("stdbuf")
    if stdbuf is not None:
        # LIGGGHTS' stdout into a pipe is block-buffered; line buffering keeps progress live
        cmd = [stdbuf, "-oL"] + cmd
    cmd = prefix + cmd
    log_path = run_dir / f"seg{segment:02d}" / "liggghts.log"
    meta = dict(segment=segment, command=cmd, input=in_path.name, input_sha256=digest,
                processors=list(cfg.processors) if cfg.processors else None,
                restart_file=restart_file, start_step=start_step,
                # a launcher's own arguments or environment say how many ranks it starts
                np_procs=None if launcher else np_procs,
                slurm_ntasks=os.environ.get("SLURM_NTASKS") if launcher else None,
                liggghts_version=liggghts_version(), started_utc=_utc_now())
    write_json_atomically(run_dir / f"seg{segment:02d}" / "segment.json", meta)
    echo(f"segment {segment}: {' '.join(cmd)} (from step {start_step})")
    wall0 = time.time()
    # '-screen none' crashes LIGGGHTS 3.8's STL reader, so the screen output is captured.
    # Both files line-buffered, as LIGGGHTS flushes its own log at every thermo line
    # (thermo_modify flush yes): what a window read while the run goes on needs (the
    # insertions, the ledger's count of the feed) is on disk, and a segment stopped by a
    # signal loses at most one thermo interval. The progress record keeps the wall clock of
    # every thermo line, so that a rate quoted for any stretch of the run can be recomputed
    # from the run folder and its checkpoints.
    with open(log_path, "w", buffering=1) as log, \
            open(log_path.parent / PROGRESS_FILE, "w", buffering=1) as progress:
        progress.write("# utc_epoch_s,step,particles: the runner's clock as each LIGGGHTS "
                       "thermo line reached it\n")
        proc = subprocess.Popen(cmd, cwd=run_dir, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1)
        assert proc.stdout is not None
        recent: list[tuple[int, float]] = []
        for line in proc.stdout:
            log.write(line)
            m = _THERMO.match(line)
            if m:
                # the rate by the wall clock: LIGGGHTS' CPU column restarts with every run
                # command, and a motion history runs one per sample interval
                step, n_atoms = int(m.group(1)), int(m.group(2))
                now = time.monotonic()
                progress.write(f"{time.time():.0f},{step},{n_atoms}\n")
                if not recent or step >= recent[-1][0] + cfg.thermo_every_steps:
                    recent = (recent + [(step, now)])[-6:]
                    if len(recent) > 1 and step > recent[0][0]:
                        echo(progress_line(step, cfg.total_steps, cfg.dt_s,
                                           step - recent[0][0], now - recent[0][1], n_atoms))
        rc = proc.wait()
    wall_s = time.time() - wall0
    meta.update(return_code=rc, wall_time_s=wall_s, finished_utc=_utc_now())
    write_json_atomically(run_dir / f"seg{segment:02d}" / "segment.json", meta)
    if rc != 0:
        tail = log_path.read_text().splitlines()[-15:]
        raise RunError(f"LIGGGHTS exited with code {rc}; last lines of {log_path}:\n"
                       + "\n".join(tail))
    last = last_step_of_segment(run_dir, segment)
    if last < cfg.total_steps:
        raise RunError(f"segment {segment} ended at step {last}, before the configured "
                       f"{cfg.total_steps}; see {log_path}")
    # interrupted segments (session boundaries) count from their start to their last output
    total_wall = sum(r["wall_time_s"] for r in segment_records(run_dir))
    write_json_atomically(run_dir / DONE_FILE, dict(config=cfg.name, total_steps=cfg.total_steps,
                                          segments=segments(run_dir), wall_time_s=total_wall,
                                          np_procs=np_procs, launcher=prefix,
                                          finished_utc=_utc_now()))
    echo(f"finished: {cfg.total_steps} steps, wall time {total_wall / 60:.1f} min")
    return run_dir



def _convert_restart(cfg: DemConfig, run_dir: Path, exe: str, step: int, echo) -> None:
    """restart/start.restart (a checkpoint's, at a coarser step) rewritten at ``step`` of
    cfg's time step by one serial LIGGGHTS run of no steps (input_deck.
    render_step_conversion), in place."""
    path = render_step_conversion(cfg, run_dir, "restart/start.restart", step,
                                  "restart/converted.restart")
    log_path = path.parent / "liggghts.log"
    with open(log_path, "w") as log:
        rc = subprocess.run([exe, "-in", str(path.relative_to(run_dir)), "-log",
                             str((path.parent / "log.liggghts").relative_to(run_dir))],
                            cwd=run_dir, stdout=log, stderr=subprocess.STDOUT).returncode
    converted = run_dir / "restart" / "converted.restart"
    if rc != 0 or not converted.exists():
        tail = log_path.read_text(errors="replace").splitlines()[-15:]
        raise RunError(f"the restart's conversion to step {step} failed (LIGGGHTS exit code "
                       f"{rc}); last lines of {log_path}:\n" + "\n".join(tail))
    os.replace(converted, run_dir / "restart" / "start.restart")
    echo(f"checkpoint restart rewritten at step {step} (dt {cfg.dt_s:.6g} s): {path.parent}")


_LOOP = re.compile(r"Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps")
_PART = re.compile(r"^(Pair|Neigh|Comm|Outpt|Other)\s+time \(%\) = ([\d.eE+-]+)", re.M)
_BUILDS = re.compile(r"Neighbor list builds = (\d+)")
_DANGEROUS = re.compile(r"Dangerous builds = (\d+)")


def loop_timing(log_text: str) -> dict:
    """The last run's timing block of a LIGGGHTS log: wall time, steps, its parts (s),
    neighbour builds and dangerous builds."""
    loops = list(_LOOP.finditer(log_text))
    if not loops:
        raise RunError("the log holds no 'Loop time' line: the run did not finish a run command")
    last = loops[-1]
    tail = log_text[last.start():]
    parts = {m.group(1).lower(): float(m.group(2)) for m in _PART.finditer(tail)}
    builds, dangerous = _BUILDS.search(tail), _DANGEROUS.search(tail)
    if len(parts) != 5 or builds is None or dangerous is None:
        raise RunError("the log's timing block is incomplete")
    return dict(wall_s=float(last.group(1)), procs=int(last.group(2)), steps=int(last.group(3)),
                parts_s=parts, builds=int(builds.group(1)), dangerous=int(dangerous.group(1)))


def _utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
