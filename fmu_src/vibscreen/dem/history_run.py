"""A history-driven DEM run's configuration, written with its history: what
vibscreen.dem.coastdown and vibscreen.dem.runup produce."""
from __future__ import annotations

import math
import os
from pathlib import Path

from ..files import write_text_atomically
from .config import ConfigError, load_config
from .motion_history import write_history

__all__ = ["load_inputs", "write_history_run"]


def write_history_run(out: Path, cfg, base_path, checkpoint_path, feed_stop_s: float,
                      columns: dict, comments: list[str], title: str, feed_note: str,
                      writer: str) -> float:
    """Write a history-driven run's configuration ``out`` (on ``base_path``, from
    ``checkpoint_path``, the feed stopping at ``feed_stop_s``; ``writer`` the module that
    made it) and its history beside it
    (<name>_motion.csv); return its simulated time (the history's end, down to a whole
    force-output interval). Both or neither: a configuration that does not load is removed
    with its history (ValueError)."""
    out = Path(out)
    name = out.stem
    motion = out.with_name(f"{name}_motion.csv")
    nout = cfg.force_output_every_steps
    end_steps = int(math.floor(float(columns["t_s"][-1]) / cfg.dt_s / nout)) * nout
    rel = lambda p: os.path.relpath(Path(p).resolve(), out.resolve().parent)  # noqa: E731
    text = "\n".join([
        f"# {title}: written by python -m vibscreen.dem.{writer} (its",
        "# docstring says how the motion is made); the history holds the deck frame's motion.",
        f'base = "{rel(base_path)}"', "",
        "[run]", f'name = "{name}"', f"simulated_time_s = {end_steps * cfg.dt_s!r}", "",
        "[start]", f'checkpoint = "{rel(checkpoint_path)}"', "",
        "[feed]", f"stop_s = {feed_stop_s!r}              # {feed_note}", "",
        "[motion.history]", f'file = "{motion.name}"', "",
    ])
    write_history(motion, columns, comments)
    write_text_atomically(out, text)
    try:
        load_config(out)
    except ConfigError as e:
        os.unlink(out)
        os.unlink(motion)
        raise ValueError(f"the written configuration does not load: {e}") from None
    return end_steps * cfg.dt_s


def load_inputs(base, table_path, out: Path, checkpoint) -> tuple:
    """(configuration, table, checkpoint metadata) of a history run's command line; a
    ValueError names what is wrong (the output must not exist, its folder must)."""
    from ..dem_catalogue import load_table
    from .checkpoint import read_checkpoint
    try:
        cfg = load_config(base)
        table = load_table(table_path)
        ck = read_checkpoint(checkpoint)
    except (ValueError, OSError) as e:
        raise ValueError(str(e)) from None
    out = Path(out)
    if out.exists():
        raise ValueError(f"{out} exists; refusing to overwrite it")
    if not out.parent.is_dir():
        raise ValueError(f"{out.parent} is not a folder: expected the folder the "
                         "configuration goes into")
    return cfg, table, ck
