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
0.15 in L and B, over the bins of two windows at 170 and 178 s). ``fit_rate_law`` fits
the law on a run's profiles (vibscreen.dem.deck_profile).
"""
from __future__ import annotations

import dataclasses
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
    blinding spheres (module docstring); beta = 0 without blinding. A bed thinner than
    ``thinnest_load_kg_per_m`` (the thinnest the law was fitted over) takes that bed's rate:
    a power law carried to an empty bed would give a rate of 0 or without bound."""
    k_ref_per_s: float
    load_ref_kg_per_m: float
    alpha: float
    blinding_per_kg_m: float = 0.0       # beta, per kg/m of blinding spheres
    blinding_ref_kg_per_m: float = 0.0   # B_ref
    thinnest_load_kg_per_m: float = 0.0  # 0: 1e-6 L_ref

    def rate_per_s(self, load_kg_per_m, blinding_kg_per_m=None) -> np.ndarray:
        load = np.asarray(load_kg_per_m, dtype=float)
        if np.any(~np.isfinite(load) | (load < 0.0)):
            raise ValueError(f"bed load {load!r} kg/m is invalid: expected finite loads >= 0")
        if self.alpha == 0.0:
            k = np.full(load.shape, self.k_ref_per_s)
        else:
            thin = np.maximum(load, self.thinnest_load_kg_per_m or 1e-6 * self.load_ref_kg_per_m)
            k = self.k_ref_per_s * (thin / self.load_ref_kg_per_m) ** (-self.alpha)
        if self.blinding_per_kg_m == 0.0:
            return k
        if blinding_kg_per_m is None:
            raise ValueError(f"the law's rate falls with blinding spheres (beta "
                             f"{self.blinding_per_kg_m:g} per kg/m): their load is needed")
        b = _loads(blinding_kg_per_m, "blinding load", load.shape)
        return k * np.exp(-self.blinding_per_kg_m * (b - self.blinding_ref_kg_per_m))


def _loads(values, what: str, shape) -> np.ndarray:
    b = np.asarray(values, dtype=float)
    if b.shape != shape or np.any(~np.isfinite(b) | (b < 0.0)):
        raise ValueError(f"{what} {b!r} kg/m is invalid: expected finite loads >= 0, one per "
                         f"bed load ({shape})")
    return b


# A term is fitted only over bins whose loads span this much, between the 10th and 90th
# percentiles of the bins' passage (one bin of little passage must not set a term): the
# whole feed's upper deck holds its fines over four bins whose bed loads lie within 33-36
# kg/m, and a power of the bed fitted there (alpha -3.8) would pass them 14 times more
# slowly on a bed half as deep.
MIN_LOAD_SPAN_RATIO = 1.5          # 90th / 10th percentile of the bed loads
MIN_BLINDING_SPAN = 0.5            # (90th - 10th) / 90th percentile of the blinding loads
# bed and blinding loads that move together beyond this (weighted correlation of log L and
# B) cannot be told apart by a fit: it would trade a large alpha against a large beta
MAX_TERM_CORRELATION = 0.95


def _weighted_percentile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    order = np.argsort(x)
    cum = np.cumsum(w[order]) - 0.5 * w[order]
    return float(np.interp(q * w.sum(), cum, x[order]))


def fit_rate_law(load_kg_per_m, mass_kg_per_m, passed_kg_s_per_m, min_mass_kg_per_m: float,
                 depth_dependent: bool = True,
                 blinding_kg_per_m=None) -> tuple[RateLaw, dict]:
    """The law through the bins holding at least ``min_mass_kg_per_m`` of the class and a
    coarse bed: log k = log k_ref - alpha log(L / L_ref) - beta (B - B_ref), least squares
    weighted by the bins' passage, L_ref and B_ref their passage-weighted means (so k_ref is
    the rate there). alpha = 0 with ``depth_dependent`` False or bed loads spanning less
    than MIN_LOAD_SPAN_RATIO; beta = 0 without a blinding load, with one spanning less than
    MIN_BLINDING_SPAN, or where its fit comes out negative (blinding cannot speed the
    passage); the record's ``terms_fixed`` says which and why. With neither term, k_ref =
    total passage / total mass of those bins. Returns the law and the fit's record (bins
    used, their rates and loads, the loads' ranges the law was fitted over, the weighted
    correlation of log L and B where both are fitted, the terms' standard errors, the rms of
    the log residual)."""
    L, m, P = (np.asarray(a, dtype=float) for a in (load_kg_per_m, mass_kg_per_m,
                                                     passed_kg_s_per_m))
    B_given = (None if blinding_kg_per_m is None
               else _loads(blinding_kg_per_m, "blinding load", L.shape))
    use = (m >= min_mass_kg_per_m) & (L > 0.0) & (P > 0.0)
    if not use.any():
        raise ValueError(f"no bin holds at least {min_mass_kg_per_m} kg/m of the class with "
                         "passage through the deck: its rate cannot be fitted")
    k = P[use] / m[use]
    w = P[use] / P[use].sum()
    Lu = L[use]
    L_ref = float(np.exp(w @ np.log(Lu)))
    load_range = [float(Lu.min()), float(Lu.max())]
    fixed = {}
    lo, hi = (_weighted_percentile(Lu, w, q) for q in (0.1, 0.9))
    if depth_dependent and hi < MIN_LOAD_SPAN_RATIO * lo:
        depth_dependent = False
        fixed["alpha"] = (f"bed loads {lo:.3g}-{hi:.3g} kg/m (10-90 % of the passage) span "
                          f"less than {MIN_LOAD_SPAN_RATIO:g} times: alpha = 0")
    Bu, blinding_range = None, None
    if B_given is not None:
        b = B_given[use]
        blinding_range = [float(b.min()), float(b.max())]
        blo, bhi = (_weighted_percentile(b, w, q) for q in (0.1, 0.9))
        if bhi <= 0.0:
            fixed["beta"] = "no blinding load in the bins the class passes: beta = 0"
        elif bhi - blo < MIN_BLINDING_SPAN * bhi:
            fixed["beta"] = (f"blinding loads {blo:.3g}-{bhi:.3g} kg/m (10-90 % of the passage) "
                             f"span less than {MIN_BLINDING_SPAN:g} of the larger: beta = 0")
        else:
            Bu = b
    r = None
    if depth_dependent and Bu is not None:
        x, y = np.log(Lu) - np.log(L_ref), Bu - w @ Bu
        r = float((w @ (x * y)) / math.sqrt((w @ x ** 2) * (w @ y ** 2)))
        if abs(r) > MAX_TERM_CORRELATION:
            raise ValueError(f"the bins' bed loads ({load_range[0]:.3g}-{load_range[1]:.3g} kg/m) "
                             f"and blinding loads ({blinding_range[0]:.3g}-"
                             f"{blinding_range[1]:.3g} kg/m) do not vary independently "
                             f"(weighted correlation {r:+.3f}, beyond +-{MAX_TERM_CORRELATION:g}): "
                             "the law's terms cannot be told apart")
    law, se = _solve(Lu, Bu, k, w, L_ref, depth_dependent)
    if law.blinding_per_kg_m < 0.0:
        fixed["beta"] = (f"beta fitted {law.blinding_per_kg_m:.3g} per kg/m, below 0: blinding "
                         "cannot speed the passage; beta = 0")
        Bu = None
        law, se = _solve(Lu, Bu, k, w, L_ref, depth_dependent)
    if not (depth_dependent or Bu is not None):
        law = RateLaw(k_ref_per_s=float(P[use].sum() / m[use].sum()), load_ref_kg_per_m=L_ref,
                      alpha=0.0)
    law = dataclasses.replace(law, thinnest_load_kg_per_m=load_range[0])
    resid = np.log(k) - np.log(law.rate_per_s(Lu, Bu))
    return law, dict(bins=np.flatnonzero(use).tolist(), rates_per_s=k.tolist(),
                     loads_kg_per_m=Lu.tolist(), load_range_kg_per_m=load_range,
                     blinding_kg_per_m=None if B_given is None else B_given[use].tolist(),
                     blinding_range_kg_per_m=blinding_range, terms_fixed=fixed,
                     terms_correlation=r,
                     standard_errors=se, rms_log_residual=float(math.sqrt(w @ resid ** 2)))


def _solve(L, B, k, w, L_ref, depth_dependent) -> tuple[RateLaw, dict]:
    """Weighted least squares of log k on the terms in use; their standard errors (None
    where the bins leave no degree of freedom)."""
    cols, names = [np.ones(L.size)], ["log_k_ref"]
    if depth_dependent:
        cols.append(np.log(L / L_ref))
        names.append("alpha")
    B_ref = 0.0 if B is None else float(w @ B)
    if B is not None:
        cols.append(B - B_ref)
        names.append("beta")
    if L.size < len(cols):
        raise ValueError(f"{L.size} bins hold the class with passage through the deck: too few "
                         f"to fit its rate's {len(cols)} terms ({', '.join(names)})")
    X = np.column_stack(cols)
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(X * sw[:, None], np.log(k) * sw, rcond=None)
    resid = np.log(k) - X @ coef
    dof = L.size - len(cols)
    se = {n: None for n in names}
    if dof > 0:
        cov = (w @ resid ** 2) / dof * np.linalg.inv((X * w[:, None]).T @ X)
        se = {n: float(math.sqrt(cov[j, j])) for j, n in enumerate(names)}
    alpha = -float(coef[names.index("alpha")]) if depth_dependent else 0.0
    beta = -float(coef[names.index("beta")]) if B is not None else 0.0
    return RateLaw(k_ref_per_s=float(math.exp(coef[0])), load_ref_kg_per_m=L_ref, alpha=alpha,
                   blinding_per_kg_m=beta, blinding_ref_kg_per_m=B_ref), se
