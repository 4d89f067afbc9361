"""The fine classes' passage through the decks as a rate law measured on the full-feed run,
for the feeds no full-feed run has covered yet (issue 27, item 2).

The law, per deck and fine size class c (the first-order kinetics of screening): where the
bed of the coarser classes lies L kg per metre of deck, the class passes through the deck
at the rate

    P_c(x) = k_c(L(x)) m_c(x)        (kg/s per metre; m_c its mass per metre there)

while it moves along the deck at its speed v_c(x), so that its flux along the deck,
G_c = m_c v_c, obeys

    dG_c/dx = S_c(x) - k_c G_c / v_c

with S_c what lands on the deck per metre (the feed on the upper deck, what passed the
upper deck on the lower one). ``class_flow`` solves this exactly bin by bin (k, v and S
constant within a bin). ``RateLaw`` is k(L) = k_ref (L / L_ref)^(-alpha), a deeper bed
slowing the passage (alpha > 0) or not (alpha = 0), fitted on a run's profiles
(vibscreen.dem.deck_profile) by ``fit_rate_law``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ClassFlow", "class_flow", "RateLaw", "fit_rate_law"]


@dataclass(frozen=True)
class ClassFlow:
    """One class on one deck, per bin: its mass per metre, its passage per second and metre,
    and its flux along the deck leaving the deck's end (kg/s)."""
    mass_kg_per_m: np.ndarray
    passed_kg_s_per_m: np.ndarray
    over_end_kg_s: float

    def holdup_kg(self, edges_m) -> float:
        return float(self.mass_kg_per_m @ np.diff(edges_m))

    def passed_kg_s(self, edges_m) -> float:
        return float(self.passed_kg_s_per_m @ np.diff(edges_m))


def class_flow(edges_m, source_kg_s_per_m, rate_per_s, speed_m_s,
               inflow_kg_s: float = 0.0) -> ClassFlow:
    """The steady flow of one class along one deck: within each bin the source S, the rate
    k and the speed v are constant, and with lambda = k / v

        G(x0 + s) = G0 e^(-lambda s) + S / lambda (1 - e^(-lambda s)),

    the mass in the bin is the integral of G / v, the passage S dx - (G1 - G0)."""
    edges = np.asarray(edges_m, dtype=float)
    dx = np.diff(edges)
    n = dx.size
    S, k, v = (np.broadcast_to(np.asarray(a, dtype=float), (n,)) for a in
               (source_kg_s_per_m, rate_per_s, speed_m_s))
    for name, a, ok in (("source", S, S >= 0.0), ("rate", k, k >= 0.0), ("speed", v, v > 0.0)):
        bad = ~(ok & np.isfinite(a))
        if bad.any():
            j = int(np.argmax(bad))
            want = "speed > 0 m/s" if name == "speed" else name + " >= 0"
            raise ValueError(f"{name} {float(a[j])!r} in the bin {edges[j]:g}..{edges[j + 1]:g} "
                             f"m is invalid: expected a finite {want}")
    if not (math.isfinite(inflow_kg_s) and inflow_kg_s >= 0.0):
        raise ValueError(f"inflow {inflow_kg_s!r} kg/s is invalid: expected a finite flow >= 0")
    mass = np.zeros(n)
    passed = np.zeros(n)
    g = float(inflow_kg_s)
    for j in range(n):
        lam = k[j] / v[j]
        x = lam * dx[j]
        if x < 1e-9:
            # no passage to speak of: G grows linearly by the source
            g1 = g + S[j] * dx[j]
            held = (g * dx[j] + 0.5 * S[j] * dx[j] ** 2) / v[j]
        else:
            decay = math.exp(-x)
            g_inf = S[j] / lam                     # the flux the bin tends to
            g1 = g_inf + (g - g_inf) * decay
            held = (g_inf * dx[j] + (g - g_inf) * (1.0 - decay) / lam) / v[j]
        mass[j] = held / dx[j]
        # the law itself (equal to the bin's balance S dx - (G1 - G0), without its
        # round-off where nothing passes)
        passed[j] = k[j] * mass[j]
        g = g1
    return ClassFlow(mass_kg_per_m=mass, passed_kg_s_per_m=passed, over_end_kg_s=g)


@dataclass(frozen=True)
class RateLaw:
    """k(L) = k_ref (L / L_ref)^(-alpha): the passage rate of a class (1/s) in a bed of L kg
    per metre of the coarser classes."""
    k_ref_per_s: float
    load_ref_kg_per_m: float
    alpha: float

    def rate_per_s(self, load_kg_per_m) -> np.ndarray:
        load = np.asarray(load_kg_per_m, dtype=float)
        if np.any(~np.isfinite(load) | (load < 0.0)):
            raise ValueError(f"bed load {load!r} kg/m is invalid: expected finite loads >= 0")
        if self.alpha == 0.0:
            return np.full(load.shape, self.k_ref_per_s)
        # a bin without a coarse bed takes the rate of the thinnest bed the law knows
        thin = np.maximum(load, 1e-6 * self.load_ref_kg_per_m)
        return self.k_ref_per_s * (thin / self.load_ref_kg_per_m) ** (-self.alpha)


def fit_rate_law(load_kg_per_m, mass_kg_per_m, passed_kg_s_per_m, min_mass_kg_per_m: float,
                 depth_dependent: bool = True) -> tuple[RateLaw, dict]:
    """The law through the bins holding at least ``min_mass_kg_per_m`` of the class and a
    coarse bed: log k = log k_ref - alpha log(L / L_ref), least squares weighted by the
    bins' passage, L_ref their passage-weighted mean load (so k_ref is the rate there).
    With ``depth_dependent`` False, alpha = 0 and k_ref = total passage / total mass of
    those bins. Returns the law and the fit's record (bins used, their rates, the rms of
    the log residual)."""
    L, m, P = (np.asarray(a, dtype=float) for a in (load_kg_per_m, mass_kg_per_m,
                                                     passed_kg_s_per_m))
    use = (m >= min_mass_kg_per_m) & (L > 0.0) & (P > 0.0)
    if use.sum() < (2 if depth_dependent else 1):
        raise ValueError(f"{int(use.sum())} bins hold at least {min_mass_kg_per_m} kg/m of the "
                         "class with passage through the deck: too few to fit its rate")
    k = P[use] / m[use]
    w = P[use] / P[use].sum()
    L_ref = float(np.exp(w @ np.log(L[use])))
    if depth_dependent:
        X = np.log(L[use] / L_ref)
        Y = np.log(k)
        xm, ym = w @ X, w @ Y
        var = w @ (X - xm) ** 2
        if var <= 0.0:
            raise ValueError("the bins' bed loads are all alike: the depth dependence cannot "
                             "be fitted")
        alpha = -float(w @ ((X - xm) * (Y - ym)) / var)
        k_ref = float(math.exp(ym + alpha * xm))
    else:
        alpha = 0.0
        k_ref = float(P[use].sum() / m[use].sum())
    law = RateLaw(k_ref_per_s=k_ref, load_ref_kg_per_m=L_ref, alpha=alpha)
    resid = np.log(k) - np.log(law.rate_per_s(L[use]))
    return law, dict(bins=np.flatnonzero(use).tolist(), rates_per_s=k.tolist(),
                     loads_kg_per_m=L[use].tolist(),
                     rms_log_residual=float(math.sqrt(w @ resid ** 2)))
