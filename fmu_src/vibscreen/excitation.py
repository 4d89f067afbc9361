"""Exciter force F(t) along the exciter's direction.

- ``ConstantSpeedExciter``: F sin(Omega t + phase), the machine at its running speed.
- ``UnbalancedMassExciter``: F = m_u e Omega(t)^2 sin(phi(t)), phi' = Omega(t), for start-up
  and shut-down; the speed is a piecewise-linear profile, so the phase is integrated
  exactly (a quadratic on each piece), not by a quadrature of the integrator's step.
- ``HeldSpeedExciter``: the same unbalanced mass driven by a speed that an importer sets
  per communication step (held, or linear if it gives a derivative); it keeps the phase
  as state.

Every exciter has the same interface, so that a simulation steps them alike:

- ``state()`` / ``set_state(state)``: what evolves, as a tuple of floats (empty when
  nothing does);
- ``begin_step(t0, speed_rad_s, rate)`` before a communication step with the speed input
  held over it (exciters that run on their own speed ignore it) and ``end_step(t1)``
  after it;
- ``phase(t)``, ``force(t)`` on arrays of times (s), giving rad and N; ``phase_at(t)``,
  ``force_at(t)`` the same for one time, in plain floats (a single step's few substeps,
  where numpy's per-call cost would dominate).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ConstantSpeedExciter", "SpeedProfile", "UnbalancedMassExciter", "HeldSpeedExciter"]


def _check_finite(name, value, allowed="a finite number"):
    if not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is invalid: expected {allowed}")


def _check_unbalance(unbalance_kg_m):
    if not (math.isfinite(unbalance_kg_m) and unbalance_kg_m > 0):
        raise ValueError(f"unbalance_kg_m = {unbalance_kg_m!r} is invalid: expected an "
                         "unbalance m_u e > 0 kg m")


class _OwnSpeed:
    """An exciter whose speed does not come from an input: nothing to hold or step."""

    def state(self):
        return ()

    def set_state(self, state):
        if tuple(state) != ():
            raise ValueError(f"exciter state {state!r} is invalid: expected () for "
                             f"{type(self).__name__}")

    def begin_step(self, t0: float, speed_rad_s: float, rate: float = 0.0):
        """The speed input is not this exciter's: it runs at its own speed."""

    def end_step(self, t1: float):
        pass

    def phase_at(self, t: float) -> float:
        return float(self.phase(t))

    def force_at(self, t: float) -> float:
        return float(self.force(t))


class ConstantSpeedExciter(_OwnSpeed):
    """F(t) = F sin(Omega t + phase); F in N, Omega in rad/s, phase in rad."""

    def __init__(self, F: float, omega: float, phase: float = 0.0):
        _check_finite("F", F)
        _check_finite("omega", omega)
        _check_finite("phase", phase)
        if F < 0:
            raise ValueError(f"F = {F!r} is invalid: expected a force amplitude >= 0 N")
        if omega <= 0:
            raise ValueError(f"omega = {omega!r} is invalid: expected a speed > 0 rad/s")
        self.F, self.omega, self.phase0 = float(F), float(omega), float(phase)

    def phase(self, t):
        return self.omega * np.asarray(t, dtype=float) + self.phase0

    def speed(self, t):
        return np.full_like(np.asarray(t, dtype=float), self.omega)

    def force(self, t):
        return self.F * np.sin(self.phase(t))

    def phase_at(self, t: float) -> float:
        return self.omega * t + self.phase0

    def force_at(self, t: float) -> float:
        return self.F * math.sin(self.omega * t + self.phase0)


class SpeedProfile:
    """Piecewise-linear exciter speed Omega(t) (rad/s), constant beyond its ends."""

    def __init__(self, times_s, speeds_rad_s):
        t = np.asarray(times_s, dtype=float)
        w = np.asarray(speeds_rad_s, dtype=float)
        if t.ndim != 1 or t.shape != w.shape or t.size < 1:
            raise ValueError(f"times and speeds must be 1-D of one length; got {t.shape}, {w.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
            raise ValueError("speed profile has non-finite times or speeds")
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0])
            raise ValueError(f"speed profile times must increase; t[{i}] = {t[i]} >= t[{i+1}] = {t[i+1]}")
        if np.any(w < 0):
            raise ValueError(f"speed profile has negative speed {w.min()} rad/s; expected >= 0")
        self.times, self.speeds = t, w
        # Phase at each knot, integrated exactly from t = times[0].
        self._knot_phase = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))))
        self._slope = np.append(np.diff(w) / np.diff(t), 0.0)   # beyond the end: constant

    @classmethod
    def ramp(cls, t_start_s, t_end_s, speed_end_rad_s, speed_start_rad_s=0.0):
        """Linear run-up (or run-down) from one speed to another."""
        return cls([t_start_s, t_end_s], [speed_start_rad_s, speed_end_rad_s])

    def speed(self, t):
        return np.interp(np.asarray(t, dtype=float), self.times, self.speeds)

    def phase(self, t):
        """Integral of Omega from times[0] to t (rad); before times[0] at the first speed."""
        t = np.asarray(t, dtype=float)
        ta = np.atleast_1d(t)
        k = np.clip(np.searchsorted(self.times, ta, side="right") - 1, 0, self.times.size - 1)
        dt = ta - self.times[k]
        slope = np.where(ta < self.times[0], 0.0, self._slope[k])
        ph = self._knot_phase[k] + self.speeds[k] * dt + 0.5 * slope * dt * dt
        return ph.reshape(t.shape)


class UnbalancedMassExciter(_OwnSpeed):
    """F(t) = m_u e Omega(t)^2 sin(phi0 + int Omega dt), driven by a ``SpeedProfile``."""

    def __init__(self, unbalance_kg_m: float, profile: SpeedProfile, phase: float = 0.0):
        _check_unbalance(unbalance_kg_m)
        self.unbalance_kg_m = float(unbalance_kg_m)
        self.profile = profile
        self.phase0 = float(phase)

    def phase(self, t):
        return self.phase0 + self.profile.phase(t)

    def speed(self, t):
        return self.profile.speed(t)

    def force(self, t):
        w = self.profile.speed(t)
        return self.unbalance_kg_m * w * w * np.sin(self.phase(t))


class HeldSpeedExciter:
    """Unbalanced mass whose speed comes from an input, one communication step at a time.

    State: the phase (rad) and the time (s) at which it holds, and the speed over the step
    under way. ``begin_step`` fixes the speed (and optional rate) for [t0, t0 + H];
    ``force`` is valid inside it; ``end_step`` moves the phase to its end.
    """

    def __init__(self, unbalance_kg_m: float, t0: float = 0.0, phase: float = 0.0,
                 speed: float = 0.0):
        _check_unbalance(unbalance_kg_m)
        self.unbalance_kg_m = float(unbalance_kg_m)
        self.t0 = float(t0)
        self.phase0 = float(phase)
        self.speed0 = float(speed)
        self.rate = 0.0

    def state(self):
        return (self.t0, self.phase0, self.speed0, self.rate)

    def set_state(self, state):
        self.t0, self.phase0, self.speed0, self.rate = (float(v) for v in state)

    def begin_step(self, t0: float, speed_rad_s: float, rate: float = 0.0):
        if not speed_rad_s >= 0.0 or speed_rad_s == math.inf:
            raise ValueError(f"exciter_speed = {speed_rad_s!r} is invalid: expected a finite "
                             "speed >= 0 rad/s")
        if rate:
            _check_finite("exciter_speed derivative", rate)
        self.t0, self.speed0, self.rate = float(t0), float(speed_rad_s), float(rate)

    def speed(self, t):
        return self.speed0 + self.rate * (np.asarray(t, dtype=float) - self.t0)

    def phase(self, t):
        dt = np.asarray(t, dtype=float) - self.t0
        return self.phase0 + self.speed0 * dt + 0.5 * self.rate * dt * dt

    def force(self, t):
        w = self.speed(t)
        return self.unbalance_kg_m * w * w * np.sin(self.phase(t))

    def phase_at(self, t: float) -> float:
        dt = t - self.t0
        return self.phase0 + self.speed0 * dt + 0.5 * self.rate * dt * dt

    def force_at(self, t: float) -> float:
        dt = t - self.t0
        w = self.speed0 + self.rate * dt
        return self.unbalance_kg_m * w * w * math.sin(
            self.phase0 + self.speed0 * dt + 0.5 * self.rate * dt * dt)

    def end_step(self, t1: float):
        self.phase0 = self.phase_at(t1)
        self.speed0 = self.speed0 + self.rate * (t1 - self.t0)
        self.t0 = float(t1)
        self.rate = 0.0
