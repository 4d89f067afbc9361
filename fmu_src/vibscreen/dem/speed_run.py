"""A steady DEM run at another drive speed (a variable-speed drive), from a steady run's
checkpoint: its configuration, written from the base run's.

    python -m vibscreen.dem.speed_run BASE.toml TABLE OUT.toml --frequency HZ \\
        --checkpoint CK --simulated-time S

The exciter is the base screen's unbalance (F / Omega_0^2) turning at the new speed, so
its force is F (f / f_0)^2; the decks move as the library's screen moves under it with
the base table's bed as mass (Case 1: the table's Case 1 ore), its steady 1X motion in
the tables' convention. The time step stays the checkpoint's (the run continues its
clock): the new speed must give a whole number of steps per period at that step.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from ..files import toml_string, write_text_atomically
from .config import ConfigError, load_config
from .motion import motion_toml, steady_harmonic

__all__ = ["speed_config_text", "main"]


def speed_config_text(base_path: Path, table, frequency_hz: float, checkpoint: Path,
                      simulated_time_s: float, out: Path, name: str) -> str:
    from ..loading import loaded_screen
    from ..model import ScreenModel
    cfg = load_config(base_path)
    spp = cfg.steps_per_period * cfg.frequency_hz / frequency_hz
    if abs(spp - round(spp)) > 1e-9 * spp:
        raise ConfigError(f"--frequency {frequency_hz!r} Hz gives {spp:.6f} steps per period at "
                          f"the base run's time step {cfg.dt_s!r} s: expected a speed with a "
                          f"whole number of them (f_0 x {cfg.steps_per_period} / n, e.g. "
                          f"{cfg.frequency_hz * cfg.steps_per_period / 768:g} Hz for n = 768)")
    # the base's force samples per period, so that a window of whole periods holds
    # whole output intervals (the steady window and the table need it)
    per_period = cfg.steps_per_period / cfg.force_output_every_steps
    nout = round(spp) / per_period
    if abs(nout - round(nout)) > 1e-9 * nout:
        raise ConfigError(f"--frequency {frequency_hz!r} Hz gives {round(spp)} steps per period, "
                          f"not a whole number of the base's {per_period:g} force samples per "
                          "period: expected a speed whose steps per period are a multiple of "
                          f"{per_period:g}")
    screen, _ = table.screen()
    body = loaded_screen(screen, table.case1_ore())
    omega = 2.0 * math.pi * frequency_hz
    force = screen.unbalance_kg_m * omega ** 2
    h = steady_harmonic(ScreenModel(body), force, omega)
    rel = lambda p: os.path.relpath(Path(p).resolve(), out.resolve().parent)  # noqa: E731
    source = (f"the library's steady motion at {frequency_hz:g} Hz of the screen carrying "
              f"{Path(table.source).name}'s bed as mass (Case 1), exciter force {force:.6g} N = "
              f"F (f / f_0)^2 (python -m vibscreen.dem.speed_run)")
    return "\n".join([
        f"# {name}: the base run at {frequency_hz:g} Hz, written by python -m "
        "vibscreen.dem.speed_run (its docstring says how the motion is made)",
        f"base = {toml_string(rel(base_path))}",
        "",
        "[run]",
        f"name = {toml_string(name)}",
        f"steps_per_period = {int(round(spp))}",
        f"simulated_time_s = {simulated_time_s!r}",
        f"force_output_every_steps = {int(round(nout))}    # the base's {per_period:g} samples "
        "a period",
        f"thermo_every_steps = {cfg.thermo_every_steps * int(round(spp)) // cfg.steps_per_period}",
        "",
        "[start]",
        f"checkpoint = {toml_string(rel(checkpoint))}",
        "",
        motion_toml([h], frequency_hz=frequency_hz, cm_x_m=cfg.cm_x_m, cm_y_m=cfg.cm_y_m,
                    source=source, frame=cfg.motion_frame).replace(
                        "[motion]\n", "[motion]\nreplaces_base = true    # the base's Table 2 form "
                        "does not mix with this one\n", 1),
        "",
    ])


def main(argv=None) -> int:
    from ..dem_catalogue import load_table
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.speed_run",
                                description=__doc__.splitlines()[0])
    p.add_argument("base", type=Path)
    p.add_argument("table")
    p.add_argument("out", type=Path)
    p.add_argument("--frequency", type=float, required=True)
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--simulated-time", type=float, required=True)
    a = p.parse_args(argv)
    if a.out.exists():
        print(f"speed_run: {a.out} exists; refusing to overwrite it", file=sys.stderr)
        return 2
    try:
        text = speed_config_text(a.base, load_table(a.table), a.frequency, a.checkpoint,
                                 a.simulated_time, a.out, a.out.stem)
        write_text_atomically(a.out, text)
        cfg = load_config(a.out)
    except (ValueError, OSError) as e:
        if a.out.exists():
            os.unlink(a.out)
        print(f"speed_run: {e}", file=sys.stderr)
        return 2
    h = cfg.motion_harmonics[0]
    print(f"{a.out}: {cfg.frequency_hz:g} Hz, dt {cfg.dt_s:.6g} s ({cfg.steps_per_period} steps "
          f"per period), cm motion peak-to-peak x {2e3 * h.x_amplitude_m:.3f} mm, y "
          f"{2e3 * h.y_amplitude_m:.3f} mm, theta {2 * h.theta_amplitude_rad:.3e} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
