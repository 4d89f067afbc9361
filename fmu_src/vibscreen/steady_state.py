"""Periodic steady state of the linear model at constant speed, in closed form.

With F(t) = F sin(Omega t + phase) along e, the response is q(t) = q_s + Im(Q e^{i(Omega t +
phase)}) with (K - Omega^2 M + i Omega C) Q = F e, and K q_s = f_s for a constant load f_s
(the mean of the ore's force in Case 2). Starting from it spares a run the 2-3 s decay of
the support modes.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import ScreenModel

__all__ = ["SteadyState", "periodic_steady_state"]


@dataclass(frozen=True)
class SteadyState:
    """q(t) = q_static + Im(Q exp(i (omega t + phase))); SI units."""

    Q: np.ndarray          # complex amplitudes of x, y, theta (m, m, rad)
    q_static: np.ndarray   # static offset (m, m, rad)
    omega: float           # rad/s
    phase: float           # rad

    def _rot(self, t):
        return np.exp(1j * (self.omega * np.asarray(t, dtype=float) + self.phase))

    def q(self, t):
        e = self._rot(t)
        return self.q_static + np.imag(np.multiply.outer(e, self.Q))

    def v(self, t):
        e = self._rot(t)
        return np.imag(np.multiply.outer(e, 1j * self.omega * self.Q))

    def a(self, t):
        e = self._rot(t)
        return np.imag(np.multiply.outer(e, -self.omega ** 2 * self.Q))


def periodic_steady_state(model: ScreenModel, F: float, omega: float, phase: float = 0.0,
                          static_force=None) -> SteadyState:
    """Steady response of the linear model to F sin(omega t + phase) plus a constant force."""
    H = model.K - omega ** 2 * model.M + 1j * omega * model.C
    Q = np.linalg.solve(H, F * model.force_direction.astype(complex))
    f_s = np.zeros(3) if static_force is None else np.asarray(static_force, dtype=float).reshape(3)
    q_s = np.linalg.solve(model.K, f_s)
    return SteadyState(Q=Q, q_static=q_s, omega=float(omega), phase=float(phase))
