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
constant within a bin). ``RateLaw`` is

    k(L, B) = k_ref (L / L_ref)^(-alpha) exp(-beta (B - B_ref)),

a deeper bed slowing the passage (alpha > 0) or not (alpha = 0), and B kg per metre of
spheres too big for the deck's slots blinding them (beta > 0). The blinding term is a
Poisson coverage: spheres pegged at random over the slots leave a share exp(-beta B) of
them open. It is the whole feed's lower deck: its 11 mm slots hold the 12 mm class wedged
in them (dem_tables/README.md, "The whole feed"), and the 10 mm class's rate there falls
with the 12 mm load, not with the coarse bed's (an rms log residual of 0.72 in L alone,
0.16 in L and B, over the bins of two windows at 170 and 178 s). ``fit_rate_law`` fits
the law on a run's profiles (vibscreen.dem.deck_profile).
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
    """k(L, B) = k_ref (L / L_ref)^(-alpha) exp(-beta (B - B_ref)): the passage rate of a
    class (1/s) in a bed of L kg per metre of the coarser classes, with B kg per metre of
    blinding spheres (module docstring); beta = 0 without blinding."""
    k_ref_per_s: float
    load_ref_kg_per_m: float
    alpha: float
    blinding_per_kg_m: float = 0.0       # beta, per kg/m of blinding spheres
    blinding_ref_kg_per_m: float = 0.0   # B_ref

    def rate_per_s(self, load_kg_per_m, blinding_kg_per_m=None) -> np.ndarray:
        load = np.asarray(load_kg_per_m, dtype=float)
        if np.any(~np.isfinite(load) | (load < 0.0)):
            raise ValueError(f"bed load {load!r} kg/m is invalid: expected finite loads >= 0")
        if self.alpha == 0.0:
            k = np.full(load.shape, self.k_ref_per_s)
        else:
            # a bin without a coarse bed takes the rate of the thinnest bed the law knows
            thin = np.maximum(load, 1e-6 * self.load_ref_kg_per_m)
            k = self.k_ref_per_s * (thin / self.load_ref_kg_per_m) ** (-self.alpha)
        if self.blinding_per_kg_m == 0.0:
            return k
        if blinding_kg_per_m is None:
            raise ValueError(f"the law's rate falls with blinding spheres (beta "
                             f"{self.blinding_per_kg_m:g} per kg/m): their load is needed")
        b = np.asarray(blinding_kg_per_m, dtype=float)
        if b.shape != load.shape or np.any(~np.isfinite(b) | (b < 0.0)):
            raise ValueError(f"blinding load {b!r} kg/m is invalid: expected finite loads >= 0, "
                             f"one per bed load ({load.shape})")
        return k * np.exp(-self.blinding_per_kg_m * (b - self.blinding_ref_kg_per_m))


# a term is fitted only over bins whose loads span this much: the whole feed's upper deck
# holds its fines over four bins whose bed loads lie within 33-36 kg/m, and a power of the
# bed fitted there (alpha -3.8) would multiply the rate by 0.07 on a bed half as deep
MIN_LOAD_SPAN_RATIO = 1.5          # max / min of the bed loads
MIN_BLINDING_SPAN = 0.5            # (max - min) / max of the blinding loads


def fit_rate_law(load_kg_per_m, mass_kg_per_m, passed_kg_s_per_m, min_mass_kg_per_m: float,
                 depth_dependent: bool = True,
                 blinding_kg_per_m=None) -> tuple[RateLaw, dict]:
    """The law through the bins holding at least ``min_mass_kg_per_m`` of the class and a
    coarse bed: log k = log k_ref - alpha log(L / L_ref) - beta (B - B_ref), least squares
    weighted by the bins' passage, L_ref and B_ref their passage-weighted means (so k_ref is
    the rate there). With ``depth_dependent`` False, or bed loads spanning less than
    MIN_LOAD_SPAN_RATIO, alpha = 0; without a blinding load, or one spanning less than
    MIN_BLINDING_SPAN, beta = 0 (the record says which and why); with neither term,
    k_ref = total passage / total mass of those bins. Returns the law and the fit's record
    (bins used, their rates and loads, the loads' ranges the law was fitted over, the rms
    of the log residual)."""
    L, m, P = (np.asarray(a, dtype=float) for a in (load_kg_per_m, mass_kg_per_m,
                                                     passed_kg_s_per_m))
    B = B_given = None if blinding_kg_per_m is None else np.asarray(blinding_kg_per_m, dtype=float)
    use = (m >= min_mass_kg_per_m) & (L > 0.0) & (P > 0.0)
    n_terms = 1 + int(depth_dependent) + int(B is not None)
    if use.sum() < n_terms:
        raise ValueError(f"{int(use.sum())} bins hold at least {min_mass_kg_per_m} kg/m of the "
                         f"class with passage through the deck: too few to fit its rate "
                         f"({n_terms} terms)")
    k = P[use] / m[use]
    w = P[use] / P[use].sum()
    L_ref = float(np.exp(w @ np.log(L[use])))
    load_range = [float(L[use].min()), float(L[use].max())]
    blinding_range = None if B is None else [float(B[use].min()), float(B[use].max())]
    fixed = {}
    if depth_dependent and load_range[1] < MIN_LOAD_SPAN_RATIO * load_range[0]:
        depth_dependent = False
        fixed["alpha"] = (f"bed loads {load_range[0]:.3g}-{load_range[1]:.3g} kg/m span less "
                          f"than {MIN_LOAD_SPAN_RATIO:g} times: alpha = 0")
    if B is not None and blinding_range[1] - blinding_range[0] < MIN_BLINDING_SPAN * blinding_range[1]:
        fixed["beta"] = (f"blinding loads {blinding_range[0]:.3g}-{blinding_range[1]:.3g} kg/m "
                         f"span less than {MIN_BLINDING_SPAN:g} of their largest: beta = 0")
        B = None
    n_terms = 1 + int(depth_dependent) + int(B is not None)
    B_ref = 0.0 if B is None else float(w @ B[use])
    if n_terms == 1:
        law = RateLaw(k_ref_per_s=float(P[use].sum() / m[use].sum()), load_ref_kg_per_m=L_ref,
                      alpha=0.0)
    else:
        cols, names = [np.ones(int(use.sum()))], []
        if depth_dependent:
            cols.append(np.log(L[use] / L_ref))
            names.append("bed loads")
        if B is not None:
            cols.append(B[use] - B_ref)
            names.append("blinding loads")
        X = np.column_stack(cols) * np.sqrt(w)[:, None]
        coef, _, rank, _ = np.linalg.lstsq(X, np.log(k) * np.sqrt(w), rcond=1e-10)
        if rank < n_terms:
            raise ValueError(f"the bins' {' and '.join(names)} do not vary independently: "
                             "the law's terms cannot be fitted")
        coef = list(coef)
        log_k_ref = coef.pop(0)
        alpha = -float(coef.pop(0)) if depth_dependent else 0.0
        beta = -float(coef.pop(0)) if B is not None else 0.0
        law = RateLaw(k_ref_per_s=float(math.exp(log_k_ref)), load_ref_kg_per_m=L_ref,
                      alpha=alpha, blinding_per_kg_m=beta, blinding_ref_kg_per_m=B_ref)
    resid = np.log(k) - np.log(law.rate_per_s(L[use], None if B is None else B[use]))
    return law, dict(bins=np.flatnonzero(use).tolist(), rates_per_s=k.tolist(),
                     loads_kg_per_m=L[use].tolist(), load_range_kg_per_m=load_range,
                     blinding_kg_per_m=None if B_given is None else B_given[use].tolist(),
                     blinding_range_kg_per_m=blinding_range,
                     terms_fixed=fixed, rms_log_residual=float(math.sqrt(w @ resid ** 2)))
