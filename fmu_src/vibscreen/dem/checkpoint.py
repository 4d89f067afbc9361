"""Checkpoints: a run's state at one time step, kept in the repository so that a later run
(another feed, another deck motion, more size classes, or the same run in a later
session) starts from it instead of from empty decks.

``python -m vibscreen.dem.checkpoint RUN_DIR OUT_DIR`` copies the run's newest complete
restart file (the final one of a finished run, else the newer of the alternating pair),
gzipped, with ``checkpoint.json``: the configuration it belongs to (its text), the step
and time, the feed mass inserted by then, the particles and the ore on the decks, the
SHA-256 of the restart file, and how the run got there: every segment's span, wall time
and progress record, those of the run folders it continues included (``earlier_folders``).
"""
from __future__ import annotations

import gzip
import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

from .config import load_config
from .run_folder import DONE_FILE, read_run, restart_step_from_logs, segment_records

__all__ = ["CheckpointError", "write_checkpoint", "read_checkpoint", "unpack_restart",
           "earlier_folders", "CHECKPOINT_VERSION"]

CHECKPOINT_VERSION = 1
RESTART_NAME = "restart.liggghts.gz"


class CheckpointError(RuntimeError):
    pass


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _newest_restart(run_dir: Path) -> tuple[Path, int]:
    final = run_dir / "restart" / "final.restart"
    done = run_dir / DONE_FILE
    if done.exists() and final.exists() and final.stat().st_size > 0:
        return final, int(json.loads(done.read_text())["total_steps"])
    pair = [p for p in (run_dir / "restart").glob("[ab].restart") if p.stat().st_size > 0]
    if not pair:
        raise CheckpointError(f"{run_dir} has no complete restart file")
    newest = max(pair, key=lambda p: p.stat().st_mtime_ns)
    return newest, restart_step_from_logs(run_dir, newest.name)


def write_checkpoint(run_dir: str | Path, out_dir: str | Path) -> dict:
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    if out_dir.exists():
        raise CheckpointError(f"{out_dir} exists; a checkpoint is never overwritten")
    info = json.loads((run_dir / "run_info.json").read_text())
    cfg = load_config(info["config_path"])
    restart, step = _newest_restart(run_dir)
    time_s = step * cfg.dt_s
    origin = info.get("origin")
    inserted = (cfg.mass_flow_kg_s * time_s if origin is None else
                origin["feed_inserted_kg"] + cfg.mass_flow_kg_s * (time_s - origin["time_s"]))
    data = read_run(run_dir)
    k = min(range(len(data.step)), key=lambda i: abs(int(data.step[i]) - step))
    segments = [json.loads(p.read_text()) for p in sorted(run_dir.glob("seg[0-9][0-9]/segment.json"))]
    spans = segment_records(run_dir)
    earlier = earlier_folders(origin, cfg.name)
    meta = dict(
        format="vibscreen-dem-checkpoint", format_version=CHECKPOINT_VERSION,
        config=cfg.name, config_file=os.path.basename(cfg.source_path),
        config_text=Path(cfg.source_path).read_text(),
        step=step, time_s=time_s, dt_s=cfg.dt_s, feed_kg_s=cfg.mass_flow_kg_s,
        feed_inserted_kg=inserted, particles=int(data.n_particles[k]),
        ore_on_decks_kg=float(data.ore_mass_kg[k]),
        restart_file=RESTART_NAME, restart_sha256=_sha256(restart),
        restart_bytes=restart.stat().st_size, origin=origin,
        run=dict(segments=len(segments),
                 wall_time_s=sum(r["wall_time_s"] for r in spans),
                 wall_time_estimated=any(r["wall_time_estimated"] for r in spans),
                 segment_spans=spans,
                 earlier_folders=earlier,
                 liggghts_version=segments[0]["liggghts_version"] if segments else None,
                 commands=[sg["command"] for sg in segments]),
    )
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=str(out_dir.parent), prefix=".tmp_ckpt_"))
    try:
        with open(restart, "rb") as src, gzip.open(tmp / RESTART_NAME, "wb", compresslevel=9) as dst:
            shutil.copyfileobj(src, dst)
        (tmp / "checkpoint.json").write_text(json.dumps(meta, indent=1))
        os.chmod(tmp, 0o755)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return meta


def earlier_folders(origin: dict | None, config_name: str) -> list[dict]:
    """The run folders this one continues, oldest first: a run of one configuration resumed
    in a new folder from its own checkpoint (a later session, another machine) keeps the
    segments of the folders before it, read from the checkpoint it started from, so that
    its whole history of spans, wall times and progress stays in its newest checkpoint.
    [] for a run from empty decks or from another configuration's checkpoint (another
    run's history)."""
    if origin is None or origin.get("config") != config_name:
        return []
    path = Path(origin["checkpoint"]) / "checkpoint.json"
    if not path.is_file():
        kept = _earlier_folders_kept_beside(origin)
        if kept is not None:
            return kept
        raise CheckpointError(f"the run continues checkpoint {origin['checkpoint']}, whose "
                              f"checkpoint.json is not there: its earlier segments would be "
                              "lost from the new checkpoint; restore it (it is in the "
                              "repository's history) and write the checkpoint again")
    before = json.loads(path.read_text())
    run = before["run"]
    return list(run.get("earlier_folders", [])) + [dict(
        checkpoint=Path(origin["checkpoint"]).name, step=before["step"],
        time_s=before["time_s"], wall_time_s=run["wall_time_s"],
        segment_spans=run["segment_spans"])]


def _earlier_folders_kept_beside(origin: dict) -> list[dict] | None:
    """The earlier folders as a checkpoint written before from the same folder keeps them,
    found beside the one the folder started from: a run continued in its own folder (a
    later session on the same machine) after its newer checkpoint replaced that one in the
    repository. None if there is none."""
    for path in sorted(Path(origin["checkpoint"]).parent.glob("*/checkpoint.json")):
        try:
            meta = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if meta.get("origin") == origin:
            return list(meta["run"].get("earlier_folders", []))
    return None


def read_checkpoint(folder: str | Path) -> dict:
    folder = Path(folder)
    path = folder / "checkpoint.json"
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{folder} is not a checkpoint: {path} does not exist") from None
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path} is not valid JSON: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != "vibscreen-dem-checkpoint":
        raise CheckpointError(f"{path}: format is not 'vibscreen-dem-checkpoint'")
    if meta.get("format_version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path}: format_version {meta.get('format_version')!r}; "
                              f"expected {CHECKPOINT_VERSION}")
    meta["folder"] = str(folder.resolve())
    return meta


def unpack_restart(meta: dict, dest: Path) -> None:
    """Write the checkpoint's restart file to dest, checking its SHA-256."""
    src = Path(meta["folder"]) / meta["restart_file"]
    tmp = dest.with_name(dest.name + ".part")
    with gzip.open(src, "rb") as fh, open(tmp, "wb") as out:
        shutil.copyfileobj(fh, out)
    digest = _sha256(tmp)
    if digest != meta["restart_sha256"]:
        tmp.unlink()
        raise CheckpointError(f"{src}: SHA-256 {digest} does not match the recorded "
                              f"{meta['restart_sha256']}")
    os.replace(tmp, dest)


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.checkpoint",
                                description="keep a run's newest restart as a checkpoint")
    p.add_argument("run_dir")
    p.add_argument("out_dir", help="e.g. dem_tables/checkpoints/production_t100")
    a = p.parse_args(argv)
    try:
        meta = write_checkpoint(a.run_dir, a.out_dir)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"checkpoint of {meta['config']} at step {meta['step']} ({meta['time_s']:.3f} s): "
          f"{meta['particles']} particles, {meta['ore_on_decks_kg']:.1f} kg on the decks, "
          f"restart {meta['restart_bytes'] / 1e6:.1f} MB -> {a.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
