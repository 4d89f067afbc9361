"""A run-up for the DEM: the loaded screen started direct on line from rest, as a deck
motion history (vibscreen.dem.motion_history) and the configuration that runs it.

    python -m vibscreen.dem.runup BASE.toml TABLE OUT.toml --checkpoint CK [--run-s 8]

The run starts from a checkpoint whose decks are at rest with a bed on them (the loaded
coast-down's end, dem_tables/checkpoints/coastdown_19mm_t166). The motor is switched on at
the checkpoint's time, the feeder stays off (the bed on the decks is what the run
measures); the exciter shafts run up under the motor's Kloss torque against their
bearings' load,

    J dOmega/dt = 2 T_b / (s / s_b + s_b / s) - (T_c + (T_r - T_c) (Omega / Omega_r)^2),
    s = 1 - Omega / Omega_sync,

the plant example's motor (examples/plant/ExciterMotor.py) with its numbers, integrated the
same way (classical Runge-Kutta in substeps of at most 1 ms). The screen's motion through
it is the library's (linear model, the unbalance F / Omega_r^2 turning at that speed) with
the bed of TABLE as mass moving with it (Case 1: before lift-off the bed rides the decks),
from rest. The exciter's angle goes on from the run's harmonic convention (angle 0 at the
DEM's t = 0: 2 pi f t up to the start, the integral of the speed after), so that the
record's first harmonics are read at the tables' phase.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import ConfigError, DemConfig, load_config
from .history_run import load_inputs, write_history_run

__all__ = ["DirectOnLineStart", "runup_history", "main"]


@dataclass(frozen=True)
class DirectOnLineStart:
    """An induction motor switched on direct on line: Kloss' torque curve against the
    exciter bearings' load (examples/plant/ExciterMotor.py's defaults)."""

    speed_sync_rad_s: float = 2.0 * math.pi * 1000.0 / 60.0
    slip_rated: float = 1.0 - 15.75 * 60.0 / 1000.0
    torque_rated_n_m: float = 44.0e3 / (2.0 * math.pi * 15.75)
    breakdown_ratio: float = 2.5
    inertia_kg_m2: float = 25.0
    coulomb_share: float = 0.3

    def __post_init__(self):
        if not self.breakdown_ratio > 1.0 or not 0.0 < self.slip_rated < 1.0:
            raise ValueError(f"breakdown_ratio = {self.breakdown_ratio!r} and slip_rated = "
                             f"{self.slip_rated!r}: expected a ratio > 1 and a slip in (0, 1)")

    def _rate(self, w: float) -> float:
        k = self.breakdown_ratio
        s_b = self.slip_rated * (k + math.sqrt(k * k - 1.0))
        s = 1.0 - w / self.speed_sync_rad_s
        motor = 0.0 if s == 0.0 else 2.0 * k * self.torque_rated_n_m / (s / s_b + s_b / s)
        load = 0.0
        if w > 0.0:
            tc = self.coulomb_share * self.torque_rated_n_m
            w_r = (1.0 - self.slip_rated) * self.speed_sync_rad_s
            load = tc + (self.torque_rated_n_m - tc) * (w / w_r) ** 2
        return (motor - load) / self.inertia_kg_m2

    def speeds(self, times_since_start_s) -> np.ndarray:
        """The speed (rad/s) at each of these increasing times since the switch-on (the
        first may be 0), from rest."""
        t = np.asarray(times_since_start_s, dtype=float)
        if t.ndim != 1 or t.size == 0 or t[0] < 0.0 or np.any(np.diff(t) < 0.0):
            raise ValueError("times since the start: expected increasing values >= 0")
        out = np.empty(t.size)
        w, now = 0.0, 0.0
        for i, target in enumerate(t):
            n = max(1, math.ceil((target - now) / 1e-3 - 1e-9)) if target > now else 0
            h = (target - now) / n if n else 0.0
            for _ in range(n):
                k1 = self._rate(w)
                k2 = self._rate(w + 0.5 * h * k1)
                k3 = self._rate(w + 0.5 * h * k2)
                k4 = self._rate(w + h * k3)
                w += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
            now = target
            out[i] = w
        return out


def runup_history(cfg: DemConfig, table, start_s: float, run_s: float,
                  every_steps: int = 10, motor: DirectOnLineStart = DirectOnLineStart(),
                  h_max: float = 5e-4) -> dict:
    """The history's columns by name: samples every ``every_steps`` DEM steps from start_s
    (the checkpoint's time, decks at rest) for run_s seconds."""
    from ..excitation import SpeedProfile
    from ..simulation import ExciterMode, OreMode, ScreenSimulation, SimulationConfig
    screen, _ = table.screen()
    if abs(screen.f - cfg.frequency_hz) > 1e-9 * cfg.frequency_hz:
        raise ConfigError(f"the table's screen runs at {screen.f!r} Hz, the configuration's "
                          f"motion at {cfg.frequency_hz!r} Hz: expected one speed")
    dt = cfg.dt_s
    k0 = int(round(start_s / dt / every_steps))
    k1 = int(math.ceil((start_s + run_s) / dt / every_steps))
    t = np.arange(k0, k1 + 1) * every_steps * dt
    speeds = motor.speeds(t - t[0])
    omega0 = screen.omega
    # the exciter's angle: the harmonic convention's 2 pi f t up to the start (a constant
    # speed from 0 to an instant before it), the integral of the run-up's speed after
    eps = 1e-9
    profile = SpeedProfile(np.concatenate(([0.0, t[0] - eps], t)),
                           np.concatenate(([omega0, omega0], speeds)))
    sim = ScreenSimulation(SimulationConfig(
        screen=screen, ore_mode=OreMode.WITH_SCREEN, ore=table.case1_ore(),
        exciter=ExciterMode.UNBALANCED_PROFILE, speed_profile=profile,
        unbalance_kg_m=screen.F / omega0 ** 2, h_max=h_max, start_steady=False,
        t0=float(t[0])))
    rows = np.empty((t.size, 9))
    rows[0] = sim.state.as_vector()
    H = every_steps * dt
    for k in range(1, t.size):
        sim.step(H)
        rows[k] = sim.state.as_vector()
    # model -> DEM frame: x and theta mirrored
    return dict(t_s=t, theta_rad=-rows[:, 2], a_x_m_s2=-rows[:, 6], a_y_m_s2=rows[:, 7],
                alpha_rad_s2=-rows[:, 8], exciter_speed_hz=speeds / (2.0 * math.pi))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.runup",
                                description=__doc__.splitlines()[0])
    p.add_argument("base", help="the configuration of the set-up the checkpoint belongs to")
    p.add_argument("table", help="the table whose bed the screen carries as mass (its "
                                 "screen and Case 1 ore)")
    p.add_argument("out", type=Path, help="the run-up's configuration to write (its history "
                                          "beside it, <name>_motion.csv)")
    p.add_argument("--checkpoint", required=True,
                   help="the checkpoint folder the run-up starts from (decks at rest)")
    p.add_argument("--run-s", type=float, default=8.0,
                   help="simulated time from the switch-on (default 8 s: the run-up and a few "
                        "seconds at speed)")
    a = p.parse_args(argv)
    try:
        cfg, table, ck = load_inputs(a.base, a.table, a.out, a.checkpoint)
    except ValueError as e:
        print(f"runup: {e}", file=sys.stderr)
        return 2
    if not a.run_s > 0.0:
        print(f"runup: --run-s {a.run_s!r}: expected a time > 0 s", file=sys.stderr)
        return 2
    start_s = float(ck["time_s"])
    columns = runup_history(cfg, table, start_s, a.run_s)
    comments = [
        f"written by python -m vibscreen.dem.runup {' '.join(sys.argv[1:] if argv is None else argv)}",
        f"the motor switched on at {start_s!r} s from rest ({DirectOnLineStart()}); the feeder off",
        f"screen and bed: {a.table} (Case 1 ore held as mass), linear model, h_max 5e-4 s",
        "DEM frame; from rest at the checkpoint's time",
    ]
    try:
        end_s = write_history_run(a.out, cfg, a.base, a.checkpoint, start_s, columns, comments,
                                  f"A run-up of {cfg.name} from rest",
                                  "the feeder stays off: the bed on the decks is measured",
                                  "runup")
    except ValueError as e:
        print(f"runup: {e}", file=sys.stderr)
        return 2
    up = columns["exciter_speed_hz"]
    i99 = int(np.argmax(up >= 0.99 * up.max()))
    print(f"{a.out}: switch-on at {start_s:g} s, 99 % of the top speed {up.max():.3f} Hz at "
          f"{columns['t_s'][i99] - start_s:.3f} s, run to {end_s:.3f} s; "
          f"{a.out.stem}_motion.csv: {columns['t_s'].size} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
