"""Where the screen's feed goes and how much ore it carries: the ore holdup driven by the
feed with the law the DEM runs measured, and the split of its outflow into products.

A plant model needs the screen's load (the ore whose force the supports carry) and its
products (the oversize a crusher receives, the fines a conveyor carries). The DEM runs
behind a Case 2 family give both, within what they simulated:

- the holdup: each run kept its steady holdup M_i on the decks at its feed Q_i (the size
  classes it simulated); the outflow is the piecewise-linear law Q(m) through (0, 0) and
  every (M_i, Q_i), and dm/dt = s feed - Q(m) with s the simulated share of the feed
  (``FamilyHoldup``, exact for a held feed);
- the shares come from the runs' partition counts over their steady windows (particles of
  each size class leaving over the upper deck's end, over the lower deck's end, or through
  the lower deck: the ledger ``partition.mass_balance`` of dem.postprocess)
  weighted by the feed's mass shares, mixed between runs as the force is; size classes the
  runs dropped from their feed are *not* split: they are their own stream,
  ``unsimulated``, because the runs say nothing about where they go. Their ore on the
  decks (``unsimulated_kg``) leaves at the simulated ore's rate Q(m) / m: the feed's
  composition is fixed, so it is (1 - s) / s times the simulated holdup at every time from
  either start the FMU uses (empty decks, or the steady state of a feed).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ProductSplit", "FamilyHoldup", "PRODUCT_NAMES"]

# The screen's product streams, in the order ProductSplit.shares and FamilyHoldup.rates give.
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
            # the window's counts (the ledger), not the whole run's: a run started from
            # another feed's bed spends its first residence times draining or filling
            classes = meta["partition"]["mass_balance"]["classes"]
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


class FamilyHoldup:
    """The ore on the decks as a state driven by the feed, with the holdup-outflow law the
    DEM runs of a family measured (``dem_replay.DemTableFamily``): run i held M_i on the
    decks at the feed Q_i (its simulated classes), so the outflow is the piecewise-linear
    Q(m) through (0, 0) and every (M_i, Q_i), and

        dm/dt = s feed - Q(m)          (s: the share of the feed the runs simulated)

    On each piece the outflow is linear in m, so the holdup relaxes exponentially (time
    constant dM/dQ there) toward the feed's steady holdup, or runs to the next piece;
    ``advance`` is exact for a feed held over the step, piece by piece. An empty deck
    empties with the lightest run's residence time M_1 / Q_1. Above the heaviest run the
    last piece is extended. ``splits`` (ProductSplit per run of the family's
    ``all_members``, or None when the runs lack partition data) give the products, mixed
    as the force is (at another drive speed, the speed runs' splits take their share).
    """

    def __init__(self, family, splits=None, mass_kg: float = 0.0):
        if family.fixed_reason is not None:
            raise ValueError(family.fixed_reason)
        self.family = family
        self.simulated_share = family.simulated_share
        self._m_kg = (0.0,) + tuple(family.holdups_kg)
        self._q_kg_s = (0.0,) + tuple(family.feeds_kg_s)
        # slope of each piece (1/s); the last one extends beyond the heaviest run
        self._b_per_s = tuple((self._q_kg_s[k + 1] - self._q_kg_s[k])
                              / (self._m_kg[k + 1] - self._m_kg[k])
                              for k in range(len(self._m_kg) - 1))
        if splits is not None and len(splits) != len(family.all_members):
            raise ValueError(f"{len(splits)} splits for {len(family.all_members)} runs")
        self.splits = None if splits is None else tuple(splits)
        self.mass_kg = _mass("holdup mass_kg", mass_kg)
        # the share of the law's outflow the decks convey now (vibscreen.bed_regime: 1
        # at the runs' throw, 0 where the bed rides the decks), set by the stepper
        self.transport = 1.0
        self._fixed_point = None        # (m, H, feed, transport) whose step keeps m

    # ---- the measured law
    def _piece_below(self, m: float) -> int:
        """The piece [M_k, M_k+1] holding m (the lower one at a node); the last is open."""
        k = 0
        while k + 1 < len(self._b_per_s) and self._m_kg[k + 1] < m:
            k += 1
        return k

    def outflow_kg_s(self, m: float) -> float:
        k = self._piece_below(m)
        return self._q_kg_s[k] + self._b_per_s[k] * (m - self._m_kg[k])

    def steady_mass_kg(self, feed_simulated_kg_s: float) -> float:
        """The holdup at which the outflow equals this feed (of the simulated classes)."""
        f = feed_simulated_kg_s
        k = 0
        while k + 1 < len(self._b_per_s) and self._q_kg_s[k + 1] < f:
            k += 1
        return self._m_kg[k] + (f - self._q_kg_s[k]) / self._b_per_s[k]

    def residence_time_s(self, m: float) -> float:
        return m / self.outflow_kg_s(m) if m > 0.0 else 1.0 / self._b_per_s[0]

    @property
    def largest_holdup_kg(self) -> float:
        return self._m_kg[-1]

    def beyond_largest(self) -> bool:
        return self.family.beyond_largest(self.mass_kg)

    @property
    def unsimulated_kg(self) -> float:
        """The unsimulated classes' ore on the decks: (1 - s) / s of the simulated."""
        return (1.0 - self.simulated_share) / self.simulated_share * self.mass_kg

    def start_steady(self, feed_kg_s: float) -> None:
        """Decks at the steady state of this feed (all classes, as the input feed_rate)."""
        self.mass_kg = self.steady_mass_kg(self.simulated_share * _feed(feed_kg_s))

    # ---- stepping
    def advance(self, H: float, feed_kg_s: float) -> None:
        """Hold the feed (all classes, kg/s) over H seconds."""
        self.mass_kg = self._advanced(self.mass_kg, H, self.simulated_share * _feed(feed_kg_s))

    def masses_after(self, H: float, feed_kg_s: float, n: int, start_kg=None):
        """The holdup now (or ``start_kg``) and after each of n steps of H with the feed
        held, as n calls of ``advance`` give them; None when the holdup does not move
        (it sits at the feed's steady holdup, or the decks are empty and unfed)."""
        m = self.mass_kg if start_kg is None else float(start_kg)
        # a fixed point: every later step keeps it. The last one found is kept: a screen
        # running at its feed's steady holdup asks at every step (a NaN feed never
        # matches, and is refused below).
        key = (m, H, feed_kg_s, self.transport)
        if key == self._fixed_point:
            return None
        f_sim = self.simulated_share * _feed(feed_kg_s)
        out = [m, self._advanced(m, H, f_sim)]
        if out[1] == m:
            self._fixed_point = key
            return None
        for _ in range(n - 1):
            out.append(self._advanced(out[-1], H, f_sim))
        return out

    def _advanced(self, m: float, H: float, f: float) -> float:
        """The holdup after H seconds at the simulated feed f with the outflow tau Q(m)
        (tau = ``transport``): dm/dt = tau (f / tau - Q(m)), the law's own over tau H at
        the feed f / tau; with nothing conveyed the feed only fills the decks."""
        tau = self.transport
        if tau == 1.0:
            return self._advanced_law(m, H, f)
        if tau == 0.0:
            return m + f * H
        return self._advanced_law(m, tau * H, f / tau)

    def _advanced_law(self, m: float, H: float, f: float) -> float:
        """The holdup after H seconds at the simulated feed f, exact: piece by piece toward
        the feed's steady holdup m*, which the last piece visited contains."""
        target = self.steady_mass_kg(f)
        if m == target:
            return m
        step = 1 if target > m else -1
        k = self._piece_containing(m, step)
        left = H
        while True:
            b = self._b_per_s[k]
            lo, hi = self._m_kg[k], (self._m_kg[k + 1] if k + 1 < len(self._b_per_s) else math.inf)
            if lo <= target <= hi:
                local = target
            else:
                # where this piece's linear outflow would equal f (beyond its edge)
                local = lo + (f - self._q_kg_s[k]) / b
            edge = hi if step > 0 else lo
            if lo <= target <= hi or not (min(m, local) < edge < max(m, local)):
                return local + (m - local) * math.exp(-b * left)
            t_edge = math.log((m - local) / (edge - local)) / b
            if not t_edge < left:
                return local + (m - local) * math.exp(-b * left)
            m, left, k = edge, left - t_edge, k + step

    def _piece_containing(self, m: float, step: int) -> int:
        # falling, or inside a piece: the piece below (``_piece_below``); rising from a node:
        # the piece above it
        k = self._piece_below(m)
        if step > 0 and k + 1 < len(self._b_per_s) and m == self._m_kg[k + 1]:
            k += 1
        return k

    # ---- products
    def _split_weights(self):
        """[(split, weight)] with the force's weights, normalised (the lightest run's split
        at an empty deck)."""
        w = self.family.weights(self.mass_kg)
        total = sum(w)
        if total <= 0.0:
            return [(self.splits[0], 1.0)]
        return [(sp, wk / total) for sp, wk in zip(self.splits, w) if wk]

    def shares(self) -> tuple[float, float, float]:
        """(oversize, middlings, undersize) shares of the simulated outflow."""
        out = [0.0, 0.0, 0.0]
        if self.splits is None:
            return tuple(out)
        for sp, w in self._split_weights():
            for k in range(3):
                out[k] += w * sp.shares[k] / self.simulated_share
        return tuple(out)

    def rates(self) -> list[float]:
        """Mass flow of each product now (kg/s), in PRODUCT_NAMES order (0 for the three
        split products when the runs lack partition data)."""
        q = self.transport * self.outflow_kg_s(self.mass_kg)
        over, mid, under = self.shares()
        return [q * over, q * mid, q * under,
                (1.0 - self.simulated_share) / self.simulated_share * q]

    def class_rates(self) -> dict:
        """{diameter_mm: (oversize, middlings, undersize) kg/s} of each simulated class now;
        they sum to ``rates()``' first three."""
        if self.splits is None:
            return {}
        q = self.transport * self.outflow_kg_s(self.mass_kg) / self.simulated_share
        out: dict = {}
        for sp, w in self._split_weights():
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
