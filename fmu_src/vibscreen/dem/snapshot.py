"""A checkpoint's bed as a particle dump: where every sphere of a committed state lies.

    python -m vibscreen.dem.snapshot CHECKPOINT OUT_DUMP [--config CONFIG]

The checkpoint's restart is read by one serial LIGGGHTS run of no steps, with every fix
its configuration defines (vibscreen.dem.input_deck.render_snapshot), which writes the
particles in the run's own dump columns. The checkpoint's configuration is the file
``checkpoint.json`` names, in the configurations folder beside the checkpoints, or
``--config``; its tables must be the recorded text's but for the keys that end a run or set
its output and speed (a run extended past the checkpoint still holds its bed). The dump
is written whole or not at all.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

from .checkpoint import CheckpointError, read_checkpoint, unpack_restart
from .config import RUN_CONTROL_KEYS, DemConfig, changed_keys, load_config
from .input_deck import render_snapshot
from .runner import liggghts_executable

__all__ = ["checkpoint_config", "snapshot_checkpoint"]


def checkpoint_config(meta: dict, config_path: str | Path | None = None) -> DemConfig:
    """The configuration a checkpoint was written by: the file's tables must be those its
    recorded text has, but for the run-control keys (RUN_CONTROL_KEYS) of [run]."""
    path = (Path(config_path) if config_path is not None else
            Path(meta["folder"]).parent.parent / "configs" / meta["config_file"])
    if not path.exists():
        raise CheckpointError(f"{meta['folder']}: its configuration {path} does not exist "
                              "(give it with --config)")
    try:
        recorded = tomllib.loads(meta["config_text"])
        current = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise CheckpointError(f"{path} or the text {meta['folder']}/checkpoint.json recorded "
                              f"is not valid TOML: {exc}") from None
    changed = [k for k in changed_keys(recorded, current)
               if not (k.startswith("run.") and k[4:] in RUN_CONTROL_KEYS)]
    if changed:
        raise CheckpointError(f"{path} is not the text {meta['folder']}/checkpoint.json "
                              f"recorded: {', '.join(changed)} changed since the checkpoint "
                              "was written (only the run-control keys of [run] may: "
                              f"{', '.join(sorted(RUN_CONTROL_KEYS))})")
    return load_config(path)


def snapshot_checkpoint(checkpoint: str | Path, out_dump: str | Path,
                        config_path: str | Path | None = None, exe: str | None = None) -> Path:
    """Write the checkpoint's particles to out_dump (a 'dump custom' file); returns it."""
    meta = read_checkpoint(checkpoint)
    cfg = checkpoint_config(meta, config_path)
    out_dump = Path(out_dump)
    exe = exe or liggghts_executable()
    work = Path(tempfile.mkdtemp(prefix=".snapshot_", dir=str(out_dump.parent.resolve())))
    try:
        (work / "restart").mkdir()
        unpack_restart(meta, work / "restart" / "start.restart")
        path = render_snapshot(cfg, work, "restart/start.restart", int(meta["step"]),
                               "convert/snapshot.txt")
        with open(path.parent / "liggghts.log", "w") as log:
            rc = subprocess.run([exe, "-in", str(path.relative_to(work)), "-log",
                                 str((path.parent / "log.liggghts").relative_to(work))],
                                cwd=work, stdout=log, stderr=subprocess.STDOUT).returncode
        dump = work / "convert" / "snapshot.txt"
        if rc != 0 or not dump.exists():
            tail = (path.parent / "liggghts.log").read_text(errors="replace").splitlines()[-15:]
            raise CheckpointError(f"LIGGGHTS could not write {checkpoint}'s particles (exit "
                                  f"code {rc}); last lines of its log:\n" + "\n".join(tail))
        os.replace(dump, out_dump)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out_dump


def main(argv=None) -> int:
    import argparse
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.snapshot",
                                description="write a checkpoint's particles as a dump")
    p.add_argument("checkpoint", help="e.g. dem_tables/checkpoints/production_19mm_t150")
    p.add_argument("out_dump")
    p.add_argument("--config", help="the checkpoint's configuration, if not beside it")
    a = p.parse_args(argv)
    try:
        out = snapshot_checkpoint(a.checkpoint, a.out_dump, a.config)
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
