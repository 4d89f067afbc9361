"""Where the screen's feed goes: the split of a DEM run, applied to a feed rate, with holdup.

A plant model needs the screen's products (the oversize a crusher receives, the fines a
conveyor carries). The dynamics cannot give them; the DEM run behind a Case 2 table can,
within what it simulated:

- the shares come from the run's partition counts (particles of each size class leaving
  over the upper deck's end, over the lower deck's end, or through the lower deck) weighted
  by the feed's mass shares; size classes the run dropped from its feed (below its smallest
  simulated size) are *not* split: they are reported as their own stream, ``unsimulated``,
  because the run says nothing about where they go;
- the ore on the decks is one well-mixed holdup with the run's mean residence time
  (mean ore mass on the decks in the steady window / the simulated feed rate), so a change
  of feed reaches the products after about that time, not at once. All products share that
  one time constant: the run gives the total holdup, not one per product.

The split is the run's, measured at the run's feed rate; the ore *force* of Case 2 stays
the table's whatever the feed rate is. Far from the table's feed both are extrapolations
(``ProductSplit.feed_kg_s`` tells the caller what the run used).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ProductSplit", "ScreenHoldup", "FamilyHoldup", "PRODUCT_NAMES"]

# The screen's product streams, in the order ProductSplit.shares and ScreenHoldup.rates give.
PRODUCT_NAMES = ("oversize", "middlings", "undersize", "unsimulated")


@dataclass(frozen=True)
class ProductSplit:
    """Mass shares of the feed per product (summing to 1) and the decks' residence time."""
    oversize: float          # left over the upper deck's end
    middlings: float         # through the upper deck, left over the lower deck's end
    undersize: float         # through both decks
    unsimulated: float       # feed classes the DEM run did not simulate
    residence_time_s: float
    feed_kg_s: float         # the run's feed of the simulated classes, full machine
    smallest_simulated_mm: float
    # per simulated size class: (diameter mm, oversize, middlings, undersize), each a share
    # of the whole feed; summed over the classes they are the three products' shares
    classes: tuple = ()

    @property
    def shares(self) -> tuple[float, float, float, float]:
        return (self.oversize, self.middlings, self.undersize, self.unsimulated)

    @classmethod
    def from_table(cls, table, scale: float) -> "ProductSplit":
        """The split recorded in a DEM table's metadata (scale: slice to machine, for feed_kg_s)."""
        meta = table.metadata
        source = getattr(table, "source", "<table>")
        try:
            feed = meta["run"]["config_values"]["feed"]
            classes = meta["partition"]["classes"]
            ore_mass_kg = float(meta["loop"]["mean_ore_mass_kg"])
            feed_kg_s = float(meta["run"]["feed_kg_s"])
        except KeyError as e:
            raise ValueError(f"{source}: metadata lacks {e.args[0]!r}, needed for the "
                             "product split") from None
        percent = dict(zip((float(d) for d in feed["diameters_mm"]),
                           (float(p) for p in feed["mass_percent"])))
        total_percent = sum(percent.values())
        shares = [0.0, 0.0, 0.0]
        simulated = 0.0
        per_class = []
        for c in classes:
            d = float(c["diameter_mm"])
            counts = (c["left_over_upper"], c["left_over_lower"], c["passed_lower"])
            n = sum(counts)
            if d not in percent:
                raise ValueError(f"{source}: partition class {d} mm is not in the feed "
                                 f"{sorted(percent)}")
            if n == 0:
                raise ValueError(f"{source}: no particle of the {d} mm class left the screen; "
                                 "its split is unknown")
            w = percent[d] / total_percent
            simulated += w
            per_class.append((d,) + tuple(w * counts[k] / n for k in range(3)))
            for k in range(3):
                shares[k] += w * counts[k] / n
        if not (ore_mass_kg > 0.0 and feed_kg_s > 0.0):
            raise ValueError(f"{source}: mean ore mass {ore_mass_kg!r} kg and feed "
                             f"{feed_kg_s!r} kg/s must be positive for a residence time")
        return cls(*shares, unsimulated=1.0 - simulated,
                   residence_time_s=ore_mass_kg / feed_kg_s, feed_kg_s=scale * feed_kg_s,
                   smallest_simulated_mm=min(float(c["diameter_mm"]) for c in classes),
                   classes=tuple(per_class))


class ScreenHoldup:
    """The ore on the decks as one well-mixed holdup: dm/dt = feed - m / tau.

    ``advance`` is exact for a feed held over the step (the form the FMU's inputs have), so
    the result does not depend on the step size.
    """

    def __init__(self, split: ProductSplit, mass_kg: float = 0.0):
        if not (math.isfinite(mass_kg) and mass_kg >= 0.0):
            raise ValueError(f"holdup mass_kg = {mass_kg!r}; expected a finite mass >= 0 kg")
        self.split = split
        self.mass_kg = float(mass_kg)
        self._tau = split.residence_time_s
        self._decay_h = None      # (H, exp(-H / tau)) of the last step size

    def advance(self, H: float, feed_kg_s: float) -> None:
        if not (math.isfinite(feed_kg_s) and feed_kg_s >= 0.0):
            raise ValueError(f"feed rate {feed_kg_s!r} kg/s; expected a finite rate >= 0")
        if self._decay_h is None or self._decay_h[0] != H:
            self._decay_h = (H, math.exp(-H / self._tau))
        steady = feed_kg_s * self._tau
        self.mass_kg = steady + (self.mass_kg - steady) * self._decay_h[1]

    def rates(self) -> list[float]:
        """Mass flow of each product now (kg/s), in PRODUCT_NAMES order."""
        out = self.mass_kg / self._tau
        return [out * s for s in self.split.shares]


class FamilyHoldup:
    """The ore on the decks as a state driven by the feed, with the holdup-outflow law the
    DEM runs measured: each run at feed Q_i held M_i on the decks in its steady window, so
    the outflow is the piecewise-linear Q(m) through (0, 0) and every (M_i, Q_i), and

        dm/dt = feed_simulated - Q(m).

    On each piece the outflow is a + b m, so the holdup relaxes exponentially (time
    constant 1/b = dM/dQ there) toward the steady holdup of the feed, or runs to the next
    piece; ``advance`` is exact for a feed held over the step, piece by piece. An empty
    deck empties with the lightest run's residence time M_1 / Q_1. Above the heaviest run
    the last piece is extended (``beyond_largest``).

    The feed's size classes the runs did not simulate have no measured law: they go through
    a holdup of their own, ``unsimulated_kg``, with the residence time of the simulated ore
    at its present holdup (m / Q(m)), and are never added to ``mass_kg``, the ore whose
    force is applied.
    """

    def __init__(self, splits, holdups_kg, feeds_kg_s, mass_kg: float = 0.0,
                 unsimulated_kg: float = 0.0):
        if not (len(splits) == len(holdups_kg) == len(feeds_kg_s) >= 1):
            raise ValueError("FamilyHoldup needs one split, holdup and feed per run")
        self._m = [0.0] + [float(v) for v in holdups_kg]
        self._q = [0.0] + [float(v) for v in feeds_kg_s]
        for k in range(1, len(self._m)):
            if not (self._m[k] > self._m[k - 1] and self._q[k] > self._q[k - 1]):
                raise ValueError(f"holdups {holdups_kg} kg at feeds {feeds_kg_s} kg/s: the "
                                 "steady holdup must grow with the feed")
        self._b = [(self._q[k + 1] - self._q[k]) / (self._m[k + 1] - self._m[k])
                   for k in range(len(self._m) - 1)]
        self.splits = tuple(splits)
        unsim = {round(sp.unsimulated, 12) for sp in splits}
        sizes = {tuple(c[0] for c in sp.classes) for sp in splits}
        if len(unsim) != 1 or len(sizes) != 1:
            raise ValueError(f"the runs simulated different size classes: {sorted(sizes)} "
                             f"({sorted(unsim)} of the feed unsimulated)")
        self.simulated_share = 1.0 - splits[0].unsimulated
        self.mass_kg = _mass("holdup mass_kg", mass_kg)
        self.unsimulated_kg = _mass("unsimulated holdup", unsimulated_kg)

    # ---- the measured law
    def _piece(self, m: float, rising: bool) -> int:
        ms = self._m
        k = 0
        while k + 1 < len(self._b) and (ms[k + 1] < m or (ms[k + 1] == m and rising)):
            k += 1
        return k

    def outflow_kg_s(self, m: float) -> float:
        k = self._piece(m, False)
        return self._q[k] + self._b[k] * (m - self._m[k])

    def steady_mass_kg(self, feed_simulated_kg_s: float) -> float:
        """The holdup at which the outflow equals this feed (of the simulated classes)."""
        f = feed_simulated_kg_s
        k = 0
        while k + 1 < len(self._b) and self._q[k + 1] < f:
            k += 1
        return self._m[k] + (f - self._q[k]) / self._b[k]

    def residence_time_s(self, m: float) -> float:
        return m / self.outflow_kg_s(m) if m > 0.0 else 1.0 / self._b[0]

    @property
    def largest_holdup_kg(self) -> float:
        return self._m[-1]

    def beyond_largest(self) -> bool:
        return self.mass_kg > self._m[-1]

    def start_steady(self, feed_kg_s: float) -> None:
        """Decks at the steady state of this feed (all classes, as the input feed_rate)."""
        f = _feed(feed_kg_s)
        self.mass_kg = self.steady_mass_kg(self.simulated_share * f)
        self.unsimulated_kg = (1.0 - self.simulated_share) * f * self.residence_time_s(self.mass_kg)

    # ---- stepping
    def advance(self, H: float, feed_kg_s: float) -> None:
        """Hold the feed (all classes, kg/s) over H seconds."""
        f = _feed(feed_kg_s)
        tau = self.residence_time_s(self.mass_kg)
        f_sim = self.simulated_share * f
        self.mass_kg = self._advance_simulated(self.mass_kg, H, f_sim)
        fu = f - f_sim
        self.unsimulated_kg = fu * tau + (self.unsimulated_kg - fu * tau) * math.exp(-H / tau)

    def masses_after(self, H: float, feed_kg_s: float, n: int, start_kg=None) -> list:
        """The holdup now (or ``start_kg``) and after each of n steps of H with the feed
        held: what n calls of ``advance`` give, without changing the state."""
        f_sim = self.simulated_share * _feed(feed_kg_s)
        m = self.mass_kg if start_kg is None else float(start_kg)
        out = [m]
        for _ in range(n):
            m = self._advance_simulated(m, H, f_sim)
            out.append(m)
        return out

    def _advance_simulated(self, m: float, H: float, f: float) -> float:
        left = H
        while True:
            rising = f > self.outflow_kg_s(m)
            k = self._piece(m, rising)
            b, lo = self._b[k], self._m[k]
            hi = self._m[k + 1] if k + 1 < len(self._b) else math.inf
            target = lo + (f - self._q[k]) / b          # where this piece's outflow is f
            if lo <= target <= hi or target == m:
                return target + (m - target) * math.exp(-b * left)
            edge = hi if target > hi else lo
            t_edge = math.log((m - target) / (edge - target)) / b
            if t_edge >= left:
                return target + (m - target) * math.exp(-b * left)
            m, left = edge, left - t_edge

    # ---- products
    def _weighted_splits(self):
        """[(split, weight)] of the runs bracketing the holdup, as the force is weighted
        (the lightest run's split below it, the heaviest's above it)."""
        ms = self._m
        m = self.mass_kg
        if m <= ms[1]:
            return [(self.splits[0], 1.0)]
        if m >= ms[-1]:
            return [(self.splits[-1], 1.0)]
        j = 2
        while ms[j] < m:
            j += 1
        wj = (m - ms[j - 1]) / (ms[j] - ms[j - 1])
        return [(self.splits[j - 2], 1.0 - wj), (self.splits[j - 1], wj)]

    def shares(self) -> tuple[float, float, float]:
        """(oversize, middlings, undersize) shares of the simulated outflow."""
        out = [0.0, 0.0, 0.0]
        for sp, w in self._weighted_splits():
            for k in range(3):
                out[k] += w * sp.shares[k] / self.simulated_share
        return tuple(out)

    def rates(self) -> list[float]:
        """Mass flow of each product now (kg/s), in PRODUCT_NAMES order."""
        q = self.outflow_kg_s(self.mass_kg)
        over, mid, under = self.shares()
        return [q * over, q * mid, q * under,
                self.unsimulated_kg / self.residence_time_s(self.mass_kg)]

    def class_rates(self) -> dict:
        """{diameter_mm: (oversize, middlings, undersize) kg/s} of each simulated class now;
        they sum to ``rates()``' first three."""
        q = self.outflow_kg_s(self.mass_kg) / self.simulated_share
        out: dict = {}
        for sp, w in self._weighted_splits():
            for d, *parts in sp.classes:
                acc = out.setdefault(d, [0.0, 0.0, 0.0])
                for k in range(3):
                    acc[k] += q * w * parts[k]
        return {d: tuple(v) for d, v in out.items()}


def _mass(name: str, value: float) -> float:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"{name} = {value!r} kg is invalid: expected a finite mass >= 0 kg")
    return float(value)


def _feed(value: float) -> float:
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f"feed rate {value!r} kg/s is invalid: expected a finite rate >= 0")
    return float(value)
