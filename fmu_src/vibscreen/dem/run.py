"""Command line: ``python -m vibscreen.dem.run CONFIG RUN_DIR [--np N]``.

Starts the run, or resumes it from its newest restart file if RUN_DIR holds an
interrupted one; refuses to touch a finished run. Progress (simulated time, particles,
rate, ETA) goes to stdout.
"""
from __future__ import annotations

import argparse
import shlex
import sys

from .checkpoint import CheckpointError
from .config import ConfigError
from .runner import RunError, run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vibscreen.dem.run",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("config", help="TOML configuration, e.g. dem_tables/configs/smoke.toml")
    parser.add_argument("run_dir", help="folder of the run (created; resumed if interrupted)")
    parser.add_argument("--np", type=int, default=1, dest="np_procs",
                        help="MPI processes (default 1: no mpirun)")
    parser.add_argument("--launcher", default=None,
                        help="MPI launcher and its arguments, quoted, instead of --np: e.g. "
                             "'mpirun --hostfile hosts -np 64' or 'srun' under SLURM")
    parser.add_argument("--from-checkpoint", default=None, dest="checkpoint",
                        help="start a new run folder from this checkpoint "
                             "(python -m vibscreen.dem.checkpoint) instead of empty decks")
    parser.add_argument("--processors", type=int, nargs=3, default=None, metavar=("PX", "PY", "PZ"),
                        help="MPI processor grid of this segment (LIGGGHTS 3.8 has no load "
                             "balancing; on the slice's periodic width 1 1 2 splits the bed evenly)")
    parser.add_argument("--extend", action="store_true",
                        help="continue a finished run whose configuration now asks for "
                             "a longer simulated time")
    args = parser.parse_args(argv)
    if args.np_procs < 1:
        parser.error(f"--np {args.np_procs}: expected a positive number of processes")
    try:
        run(args.config, args.run_dir, np_procs=args.np_procs,
            launcher=shlex.split(args.launcher) if args.launcher else None,
            extend=args.extend, checkpoint=args.checkpoint, processors=args.processors,
            echo=lambda s: print(s, flush=True))
    except (RunError, ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
