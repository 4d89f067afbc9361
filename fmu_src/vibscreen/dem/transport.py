"""Transport speed of a single particle on a vibrating inclined deck: the throw theory of
linear-motion screens, as an independent reference for the DEM's bed speed.

A point mass on a rigid deck inclined at beta (downhill = +s), the deck translating
periodically in the vertical plane. In the deck's frame the particle feels gravity and
minus the deck's acceleration; in contact it presses with N = -(g + a_deck) . n per unit
mass and leaves the deck when N < 0 (throw number above 1); it flies freely and lands.
On the deck, Coulomb friction mu_slide holds it or lets it slide.

Two landing laws bracket what a sphere does:
- "stick": the classic free-flight theory (plastic impact, the particle takes the deck's
  velocity on landing);
- "coulomb": a plastic normal impact whose tangential impulse is at most mu times the
  normal one (the rest of the tangential velocity is kept and slides off).
Neither lets the particle roll; a rolling sphere keeps more of its speed (rolling friction
0.01 is far below the slope's tan 5 deg), so a rolling bed can move faster than both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["DeckMotion", "transport_speed", "throw_number"]


@dataclass(frozen=True)
class DeckMotion:
    """The decks' translation in the DEM frame (x downhill toward the discharge, y up):
    u(t) = sum_k (ax_k cos(k w t + phx_k), ay_k cos(k w t + phy_k)), the configuration's
    harmonics (the rotation, a few per cent of the motion at the deck ends, is left out)."""
    frequency_hz: float
    harmonics: tuple   # of vibscreen.dem.config.MotionHarmonic
    slope_rad: float

    @classmethod
    def from_config(cls, cfg, scale: float = 1.0) -> "DeckMotion":
        return cls(cfg.frequency_hz, tuple(h.scaled(scale, scale, scale)
                                           for h in cfg.motion_harmonics), cfg.slope_rad)

    def acceleration(self, t: float) -> tuple[float, float]:
        w = 2.0 * math.pi * self.frequency_hz
        ax = ay = 0.0
        for h in self.harmonics:
            wk = h.order * w
            ax -= wk * wk * h.x_amplitude_m * math.cos(wk * t + h.x_phase_rad)
            ay -= wk * wk * h.y_amplitude_m * math.cos(wk * t + h.y_phase_rad)
        return ax, ay


def _deck_axes(slope_rad: float):
    # s: along the deck, downhill (+x_dem, -y); n: the deck's upward normal
    s = (math.cos(slope_rad), -math.sin(slope_rad))
    n = (math.sin(slope_rad), math.cos(slope_rad))
    return s, n


def throw_number(motion: DeckMotion, g: float = 9.81) -> float:
    """Largest normal deck acceleration over g cos(beta): above 1 the particle flies."""
    s, n = _deck_axes(motion.slope_rad)
    best = 0.0
    for k in range(720):
        t = k / (720 * motion.frequency_hz)
        a = motion.acceleration(t)
        best = max(best, a[0] * n[0] + a[1] * n[1])
    return best / (g * math.cos(motion.slope_rad))


def transport_speed(motion: DeckMotion, mu: float, landing: str = "coulomb",
                    g: float = 9.81, steps_per_period: int = 4000, periods: int = 60,
                    settle_periods: int = 30) -> float:
    """Mean speed along the deck (m/s, downhill positive) of the periodic regime."""
    if landing not in ("stick", "coulomb"):
        raise ValueError(f"landing = {landing!r}; expected 'stick' or 'coulomb'")
    if not mu >= 0:
        raise ValueError(f"mu = {mu!r}; expected a non-negative friction coefficient")
    s_ax, n_ax = _deck_axes(motion.slope_rad)
    T = 1.0 / motion.frequency_hz
    h = T / steps_per_period
    gs = 0.0 * s_ax[0] - g * s_ax[1]   # gravity along s and n
    gn = 0.0 * n_ax[0] - g * n_ax[1]
    # relative state in the deck frame: position n above the deck, velocities vs, vn
    n_pos, vs, vn = 0.0, 0.0, 0.0
    flying = False
    travelled = 0.0
    for k in range(periods * steps_per_period):
        t = k * h
        ax, ay = motion.acceleration(t + 0.5 * h)
        a_s = gs - (ax * s_ax[0] + ay * s_ax[1])
        a_n = gn - (ax * n_ax[0] + ay * n_ax[1])
        if not flying:
            if a_n > 0.0:            # the deck falls away faster than gravity: lift-off
                flying = True
            else:
                press = -a_n             # normal force per unit mass
                if vs == 0.0 and abs(a_s) <= mu * press:
                    a_s = 0.0
                else:
                    direction = math.copysign(1.0, vs if vs != 0.0 else a_s)
                    a_fric = -direction * mu * press
                    new_vs = vs + h * (a_s + a_fric)
                    if vs != 0.0 and new_vs * vs < 0.0:   # friction stops it inside the step
                        new_vs = 0.0
                    a_s = (new_vs - vs) / h
        if flying:
            vn += h * a_n
            n_pos += h * vn
            if n_pos <= 0.0 and vn < 0.0:                 # landing, plastic in the normal
                impulse = -vn
                n_pos, vn, flying = 0.0, 0.0, False
                if landing == "stick":
                    vs = 0.0
                else:
                    vs = math.copysign(max(abs(vs) - mu * impulse, 0.0), vs)
                if k >= settle_periods * steps_per_period:
                    travelled += h * vs
                continue
        vs += h * a_s
        if k >= settle_periods * steps_per_period:
            travelled += h * vs
    return travelled / ((periods - settle_periods) * T)
