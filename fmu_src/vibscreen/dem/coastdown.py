"""A coast-down for the DEM: the loaded screen's motion when its motor trips, as a deck
motion history (vibscreen.dem.motion_history) and the configuration that runs it.

    python -m vibscreen.dem.coastdown BASE.toml TABLE OUT.toml [--trip-s T] [--after-s 3]

The motor trips at trip_s (run time) and the feeder with it; the exciter shafts coast down
under their bearings' and seals' torque, T_L = T_c + (T_r - T_c) (Omega / Omega_r)^2
(the drive of examples/plant/ExciterMotor.py, the same numbers), which stops them in
finite time:

    J dOmega/dt = -(T_c + (T_r - T_c) (Omega / Omega_r)^2)
    Omega(t) = sqrt(a / b) tan(atan(Omega_0 sqrt(b / a)) - sqrt(a b) t),  a = T_c / J,
    b = (T_r - T_c) / (J Omega_r^2)

The screen's motion through it is the library's (linear model, exciter 2: the unbalance
F / Omega_0^2 at that speed), with the bed of TABLE (the steady run the DEM starts from)
as mass moving with the screen (Case 1, the table's Case 1 ore): at the coast-down's low
speeds the bed cannot leave the decks. The bed's mass is held at its steady value: the
drive is one way, and the DEM measures what happens to the bed. The exciter's angle is 0
at the DEM's t = 0, as in the tables' harmonic motion, and the history starts
``blend_s`` before the trip with the harmonic motion the run had, crossfading (a cosine
ramp) to the model's steady motion, so that the decks do not jump where the model's
steady motion differs from the configuration's harmonics (Table 2's, about 1 %).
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

__all__ = ["CoastDownLaw", "coastdown_history", "main"]


@dataclass(frozen=True)
class CoastDownLaw:
    """The exciter drive switched off: inertia J about the shafts, the load torque
    T_c + (T_r - T_c) (Omega / Omega_r)^2 (examples/plant/ExciterMotor.py's defaults)."""

    inertia_kg_m2: float = 25.0
    torque_rated_n_m: float = 44.0e3 / (2.0 * math.pi * 15.75)
    coulomb_share: float = 0.3
    speed_rated_rad_s: float = 2.0 * math.pi * 15.75

    def _ab(self):
        tc = self.coulomb_share * self.torque_rated_n_m
        a = tc / self.inertia_kg_m2
        b = (self.torque_rated_n_m - tc) / (self.inertia_kg_m2 * self.speed_rated_rad_s ** 2)
        return a, b

    def stop_time_s(self, speed0_rad_s: float) -> float:
        a, b = self._ab()
        return math.atan(speed0_rad_s * math.sqrt(b / a)) / math.sqrt(a * b)

    def speed(self, t_since_trip_s: float, speed0_rad_s: float) -> float:
        a, b = self._ab()
        if t_since_trip_s <= 0.0:
            return speed0_rad_s
        arg = math.atan(speed0_rad_s * math.sqrt(b / a)) - math.sqrt(a * b) * t_since_trip_s
        return math.sqrt(a / b) * math.tan(arg) if arg > 0.0 else 0.0


def _harmonic_accelerations(cfg: DemConfig, t: np.ndarray) -> np.ndarray:
    """theta, a_x, a_y, alpha (DEM frame) of the configuration's harmonic motion at t."""
    om = 2.0 * math.pi * cfg.frequency_hz
    out = np.zeros((t.size, 4))
    for h in cfg.motion_harmonics:
        w = h.order * om
        out[:, 0] += h.theta_amplitude_rad * np.cos(w * t + h.theta_phase_rad)
        out[:, 1] += -w * w * h.x_amplitude_m * np.cos(w * t + h.x_phase_rad)
        out[:, 2] += -w * w * h.y_amplitude_m * np.cos(w * t + h.y_phase_rad)
        out[:, 3] += -w * w * h.theta_amplitude_rad * np.cos(w * t + h.theta_phase_rad)
    return out


def coastdown_history(cfg: DemConfig, table, trip_s: float, after_s: float = 3.0,
                      blend_s: float = 0.5, every_steps: int = 10,
                      law: CoastDownLaw = CoastDownLaw(), h_max: float = 5e-4):
    """(columns of the history by name, the speed profile's stop time after the trip).
    Samples every ``every_steps`` DEM steps from trip_s - blend_s to the exciter's stop
    plus after_s."""
    from ..excitation import SpeedProfile
    from ..simulation import ExciterMode, OreMode, ScreenSimulation, SimulationConfig
    from ..steady_state import periodic_steady_state
    screen, _ = table.screen()
    if abs(screen.f - cfg.frequency_hz) > 1e-9 * cfg.frequency_hz:
        raise ConfigError(f"the table's screen runs at {screen.f!r} Hz, the configuration's "
                          f"motion at {cfg.frequency_hz!r} Hz: expected one speed")
    dt = cfg.dt_s
    omega0 = screen.omega
    stop_s = law.stop_time_s(omega0)
    k0 = int(round((trip_s - blend_s) / dt / every_steps))
    k1 = int(math.ceil((trip_s + stop_s + after_s) / dt / every_steps))
    t = np.arange(k0, k1 + 1) * every_steps * dt
    # the speed, piecewise linear on the samples (exact at each, the phase integrated
    # between them: a 1 ms sample against the 12 s coast-down)
    knots = np.concatenate(([0.0], t[t > trip_s]))
    speeds = np.array([law.speed(tk - trip_s, omega0) for tk in knots])
    profile = SpeedProfile(np.concatenate(([0.0, trip_s], knots[1:])),
                           np.concatenate(([omega0, omega0], speeds[1:])))
    sim = ScreenSimulation(SimulationConfig(
        screen=screen, ore_mode=OreMode.WITH_SCREEN, ore=table.case1_ore(),
        exciter=ExciterMode.UNBALANCED_PROFILE, speed_profile=profile,
        unbalance_kg_m=screen.F / omega0 ** 2, h_max=h_max, start_steady=False, t0=float(t[0])))
    ss = periodic_steady_state(sim.model, sim.body.F, omega0)
    start = sim.integrator.initial_state(float(t[0]), ss.q(t[0]), ss.v(t[0]), sim.load)
    sim.set_state(float(t[0]), start.as_vector().tolist(), (0.0, 0.0, 0.0, 0.0))
    rows = np.empty((t.size, 9))
    rows[0] = sim.state.as_vector()
    H = every_steps * dt
    for k in range(1, t.size):
        sim.step(H)
        rows[k] = sim.state.as_vector()
    # model -> DEM frame: x and theta mirrored
    model = np.column_stack([-rows[:, 2], -rows[:, 6], rows[:, 7], -rows[:, 8]])
    w = np.clip((t - t[0]) / blend_s, 0.0, 1.0)
    w = 0.5 - 0.5 * np.cos(math.pi * w)
    mixed = (1.0 - w)[:, None] * _harmonic_accelerations(cfg, t) + w[:, None] * model
    speed_hz = profile.speed(t) / (2.0 * math.pi)
    columns = dict(t_s=t, theta_rad=mixed[:, 0], a_x_m_s2=mixed[:, 1], a_y_m_s2=mixed[:, 2],
                   alpha_rad_s2=mixed[:, 3], exciter_speed_hz=speed_hz)
    return columns, stop_s


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.coastdown",
                                description=__doc__.splitlines()[0])
    p.add_argument("base", help="the configuration of the steady run (its [start] checkpoint "
                                "is where the coast-down run starts)")
    p.add_argument("table", help="the table of that steady run (its screen and Case 1 ore)")
    p.add_argument("out", type=Path, help="the coast-down's configuration to write (its "
                                          "history beside it, <name>_motion.csv)")
    p.add_argument("--checkpoint", required=True,
                   help="the checkpoint folder the coast-down starts from")
    p.add_argument("--trip-s", type=float, default=None,
                   help="run time of the trip (default: 1 s after the checkpoint)")
    p.add_argument("--after-s", type=float, default=3.0,
                   help="simulated time after the exciter stops (default 3 s)")
    a = p.parse_args(argv)
    try:
        cfg, table, ck = load_inputs(a.base, a.table, a.out, a.checkpoint)
    except ValueError as e:
        print(f"coastdown: {e}", file=sys.stderr)
        return 2
    trip_s = float(ck["time_s"]) + 1.0 if a.trip_s is None else a.trip_s
    if not trip_s - 0.5 >= float(ck["time_s"]):
        print(f"coastdown: --trip-s {trip_s!r} s: expected at least 0.5 s after the "
              f"checkpoint's {ck['time_s']!r} s (the blend into the model's motion)",
              file=sys.stderr)
        return 2
    columns, stop_s = coastdown_history(cfg, table, trip_s, a.after_s)
    law = CoastDownLaw()
    comments = [
        f"written by python -m vibscreen.dem.coastdown {' '.join(sys.argv[1:] if argv is None else argv)}",
        f"the motor trips at {trip_s!r} s (and the feeder); the exciter stops {stop_s:.4f} s "
        f"later ({law})",
        f"screen and bed: {a.table} (Case 1 ore held as mass), linear model, h_max 5e-4 s",
        "DEM frame; blended from the configuration's harmonic motion over 0.5 s before the trip",
    ]
    try:
        end_s = write_history_run(a.out, cfg, a.base, a.checkpoint, trip_s, columns, comments,
                                  f"A coast-down of {cfg.name}",
                                  "the feeder trips with the motor", "coastdown")
    except ValueError as e:
        print(f"coastdown: {e}", file=sys.stderr)
        return 2
    print(f"{a.out}: trip at {trip_s:g} s, exciter stopped at {trip_s + stop_s:.3f} s, run to "
          f"{end_s:.3f} s; {a.out.stem}_motion.csv: {columns['t_s'].size} samples")
    return 0


if __name__ == "__main__":
    sys.exit(main())
