"""The deck motion a DEM run is driven with, taken from the model's own settled motion.

The model's cm moves (x, y, theta) in the model frame; the DEM frame mirrors x
(x_dem = -x, theta_dem = -theta, y_dem = y). Time: the DEM's t = 0 is the model's exciter
angle 0 (the convention of the tables, dem_tables/README.md), so with the exciter
F sin(Omega t) the model's time is the DEM's time. The series is fitted over whole
periods: u(t) = sum_k A_k cos(k Omega t + phi_k), k = 1..4, the form LIGGGHTS' viblin and
the deck-frame forces use (vibscreen.dem.config.MotionHarmonic).
"""
from __future__ import annotations

import math

import numpy as np

from ..files import toml_string

from .config import MotionHarmonic

__all__ = ["fourier_motion", "evaluate", "orbit_residual", "motion_toml", "model_to_dem",
           "steady_harmonic"]


def model_to_dem(q: np.ndarray) -> np.ndarray:
    """(x, y, theta) of the model's cm -> (x_dem, y_dem, theta_dem): x and theta mirrored."""
    q = np.asarray(q, dtype=float)
    return np.column_stack([-q[:, 0], q[:, 1], -q[:, 2]])


def _whole_periods(t_s, q_dem, frequency_hz: float):
    """The samples of the last whole periods, each period counted once (a span that ends
    one period after a sample keeps the first and drops the last)."""
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(q_dem, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3 or q.shape[0] != t.size:
        raise ValueError(f"q_dem has shape {q.shape}; expected ({t.size}, 3)")
    dt = np.diff(t)
    if not np.allclose(dt, dt[0], rtol=1e-6):
        raise ValueError("the samples are not uniform in time")
    period = 1.0 / frequency_hz
    n = int(round(period / dt[0]))
    if abs(n * dt[0] - period) > 1e-6 * period:
        raise ValueError(f"the sample interval {dt[0]:.6g} s does not divide the period "
                         f"{period:.6g} s")
    n_periods = (t.size - 1) // n
    if n_periods < 1:
        raise ValueError("fewer samples than one period")
    return t[-n_periods * n - 1:-1], q[-n_periods * n - 1:-1]


def fourier_motion(t_s, q_dem, frequency_hz: float, orders=(1, 2, 3, 4)) -> tuple[MotionHarmonic, ...]:
    """Harmonics of a motion sampled uniformly over whole periods (the mean left out)."""
    t, q = _whole_periods(t_s, q_dem, frequency_hz)
    om = 2.0 * math.pi * frequency_hz
    out = []
    for k in orders:
        c = 2.0 * np.mean(q * np.exp(-1j * k * om * t)[:, None], axis=0)
        amp, ph = np.abs(c), np.angle(c)
        out.append(MotionHarmonic(int(k), float(amp[0]), float(ph[0]), float(amp[1]),
                                  float(ph[1]), float(amp[2]), float(ph[2])))
    return tuple(out)


def evaluate(harmonics, frequency_hz: float, t_s) -> np.ndarray:
    """(x_dem, y_dem, theta_dem) of the series at times t (the mean left out)."""
    t = np.asarray(t_s, dtype=float)
    om = 2.0 * math.pi * frequency_hz
    out = np.zeros((t.size, 3))
    for h in harmonics:
        w = h.order * om * t
        out[:, 0] += h.x_amplitude_m * np.cos(w + h.x_phase_rad)
        out[:, 1] += h.y_amplitude_m * np.cos(w + h.y_phase_rad)
        out[:, 2] += h.theta_amplitude_rad * np.cos(w + h.theta_phase_rad)
    return out


def orbit_residual(harmonics, frequency_hz: float, t_s, q_dem) -> np.ndarray:
    """Largest |run - series| of x, y, theta (about their means) over the samples, divided
    by each one's peak-to-peak: what the series leaves out, the orders above its last and
    everything not periodic in the excitation period (on a DEM force nearly all of it: the
    bed's slow drift and the support modes the force's scatter rings; dem_tables/README)."""
    t, q = _whole_periods(t_s, q_dem, frequency_hz)
    q = q - q.mean(axis=0)
    fit = evaluate(harmonics, frequency_hz, t)
    return np.max(np.abs(q - fit), axis=0) / np.ptp(q, axis=0)


def motion_toml(harmonics, *, frequency_hz: float, cm_x_m: float, cm_y_m: float,
                source: str, frame: str = "deck") -> str:
    """The [motion] section of a configuration for these harmonics."""
    lines = ["[motion]", f"source = {toml_string(source)}", 'form = "fourier"',
             f"frequency_hz = {frequency_hz!r}", f"cm_x_m = {cm_x_m!r}", f"cm_y_m = {cm_y_m!r}",
             f'frame = "{frame}"']
    for h in harmonics:
        lines += ["", "[[motion.harmonic]]", f"order = {h.order}",
                  f"x_amplitude_mm = {h.x_amplitude_m * 1e3:.9g}",
                  f"x_phase_deg = {math.degrees(h.x_phase_rad):.9g}",
                  f"y_amplitude_mm = {h.y_amplitude_m * 1e3:.9g}",
                  f"y_phase_deg = {math.degrees(h.y_phase_rad):.9g}",
                  f"theta_amplitude_rad = {h.theta_amplitude_rad:.9g}",
                  f"theta_phase_deg = {math.degrees(h.theta_phase_rad):.9g}"]
    return "\n".join(lines) + "\n"


def steady_harmonic(model, force_n: float, omega: float) -> MotionHarmonic:
    """The steady cm motion of ``model`` under F sin(omega t) (closed form) as the 1X term
    of a deck motion: DEM frame (x and theta mirrored), u = A cos(omega t + phase), the
    DEM's t = 0 at the exciter's angle 0."""
    from ..steady_state import periodic_steady_state
    Q = np.asarray(periodic_steady_state(model, force_n, omega).Q) * np.array([-1.0, 1.0, -1.0])
    # q(t) = Im(Q e^{i w t}) = |Q| cos(w t + arg Q - pi/2)
    ph = [float(np.angle(z)) - 0.5 * math.pi for z in Q]
    return MotionHarmonic(1, float(abs(Q[0])), ph[0], float(abs(Q[1])), ph[1],
                          float(abs(Q[2])), ph[2])
