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

__all__ = ["ProductSplit", "ScreenHoldup", "PRODUCT_NAMES"]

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
            for k in range(3):
                shares[k] += w * counts[k] / n
        if not (ore_mass_kg > 0.0 and feed_kg_s > 0.0):
            raise ValueError(f"{source}: mean ore mass {ore_mass_kg!r} kg and feed "
                             f"{feed_kg_s!r} kg/s must be positive for a residence time")
        return cls(*shares, unsimulated=1.0 - simulated,
                   residence_time_s=ore_mass_kg / feed_kg_s, feed_kg_s=scale * feed_kg_s,
                   smallest_simulated_mm=min(float(c["diameter_mm"]) for c in classes))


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
