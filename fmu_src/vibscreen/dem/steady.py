"""The steady window of a run: the earliest window of whole periods, running to the end of
the data, over which the ore on the decks has levelled (the criterion in
``find_steady_window``)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .run_folder import RunData

__all__ = ["NotSteadyError", "SteadyWindow", "find_steady_window", "steadiness", "STEADY_MARGIN",
           "main"]




class NotSteadyError(RuntimeError):
    """The ore mass on the decks never levels within the band for long enough."""


@dataclass(frozen=True)
class SteadyWindow:
    first_sample: int     # index into RunData arrays
    n_samples: int
    n_periods: int
    start_s: float        # DEM time of the window's start (start of its first interval)
    band: float
    steady: bool          # False: the pipeline's fallback for runs too short to level
    mean_mass_kg: float
    accumulation_kg_s: float      # fitted rate of change of the ore mass in the window
    max_accumulation_kg_s: float  # the steadiness limit on it
    per_period_mass_kg: list
    steadiness: dict | None = None    # ``steadiness`` of the window


# A steady window's fitted rate of change is at most this share of its limit (the shipped
# tables made before it: 0.39-0.98, dem_tables/README "Steadiness").
STEADY_MARGIN = 0.8


def steadiness(per_period_mass_kg, period_s: float, max_rate_kg_s: float,
               in_band: bool | None = None) -> dict:
    """How steady a window is, against its limit on the rate of change: the fitted rate
    over the window (``whole_margin``: its share of the limit) and over each half
    (``margin``: the largest of the three as a share of the limit). Given whether its
    per-period masses keep their band (``in_band``), also ``steady_by_today``: in the band
    and the fitted rate within STEADY_MARGIN of the limit."""
    pm = np.asarray(per_period_mass_kg, dtype=float)

    def rate(x):
        return float(np.polyfit(np.arange(x.size) * period_s, x, 1)[0]) if x.size > 1 else 0.0
    half = pm.size // 2
    whole, first, second = rate(pm), rate(pm[:half]), rate(pm[half:])
    out = dict(accumulation_kg_s=whole, first_half_kg_s=first, second_half_kg_s=second,
               limit_kg_s=float(max_rate_kg_s),
               margin=float(max(abs(whole), abs(first), abs(second)) / max_rate_kg_s),
               whole_margin=float(abs(whole) / max_rate_kg_s))
    if in_band is not None:
        out["steady_by_today"] = bool(in_band) and out["whole_margin"] <= STEADY_MARGIN
    return out


def find_steady_window(data: RunData, steps_per_period: int, feed_kg_s: float,
                       band: float = 0.03, max_accumulation: float = 0.05,
                       min_periods: int = 32, require_steady: bool = True,
                       not_before_s: float | None = None,
                       periods_multiple: int = 1) -> SteadyWindow:
    """Earliest whole-period window, running to the last whole period, over which the ore
    on the decks is steady: every per-period mean within +-band of the window's mean, and
    the fitted rate of change of the mass below max_accumulation times the feed rate
    (outflow balances inflow; a band alone would pass a short window of a filling deck).
    The fitted rate must keep a margin: at most STEADY_MARGIN of the limit (a window at 98
    % of it is steady only narrowly); ``steadiness`` also gives each half's rate, which the
    holdup's own fluctuation (+-3 %) makes too noisy to decide on. Periods start at whole
    multiples of the period in DEM time. ``not_before_s``: the
    window starts no earlier (a run continued from another state with a new feed or
    motion: the bed needs about a residence time to adapt, which a band can miss when the
    change is small). ``periods_multiple``: the window's number of periods is a multiple
    of it (2 for a bed that bounces at half the drive frequency: the looped table then
    joins in phase, and the half orders of its spectrum sit on a bin).
    """
    if not (isinstance(periods_multiple, int) and periods_multiple >= 1):
        raise ValueError(f"periods_multiple = {periods_multiple!r}; expected a whole number >= 1")
    per = steps_per_period // data.nout
    if per * data.nout != steps_per_period:
        raise ValueError(f"steps_per_period {steps_per_period} is not a multiple of the output "
                         f"interval {data.nout}")
    if not feed_kg_s > 0:
        raise ValueError(f"feed_kg_s = {feed_kg_s!r}; expected the positive feed rate")
    # sample k covers steps (step_k - nout, step_k]; a period starts where step_k - nout is
    # a multiple of steps_per_period
    starts = np.flatnonzero((data.step - data.nout) % steps_per_period == 0)
    if not_before_s is not None:
        starts = starts[(data.step[starts] - data.nout) * data.dt_s >= not_before_s - 1e-9]
    if starts.size == 0:
        raise NotSteadyError("no whole excitation period in the data")
    first = int(starts[0])
    n_periods_total = (len(data.step) - first) // per
    if n_periods_total < 1:
        raise NotSteadyError("no whole excitation period in the data")
    pm = data.ore_mass_kg[first:first + n_periods_total * per].reshape(n_periods_total, per)
    pm = pm.mean(axis=1)
    period_s = steps_per_period * data.dt_s
    max_rate = max_accumulation * feed_kg_s
    chosen = None
    rates = []
    for k in range(0, n_periods_total - min_periods + 1):
        if (n_periods_total - k) % periods_multiple:
            continue
        tail = pm[k:]
        mean = tail.mean()
        st = steadiness(tail, period_s, max_rate)
        rates.append(st["accumulation_kg_s"])
        if (mean > 0 and np.max(np.abs(tail - mean)) <= band * mean
                and st["whole_margin"] <= STEADY_MARGIN):
            chosen = k
            break
    steady = chosen is not None
    if not steady:
        if require_steady:
            last = (f"{rates[-1]:.3f} kg/s over the last {min_periods} periods"
                    if rates else "no window long enough")
            raise NotSteadyError(
                f"the ore on the decks is not steady over any window of at least "
                f"{min_periods} periods (band +-{band:.0%}, accumulation below "
                f"{STEADY_MARGIN * max_rate:.3f} kg/s, {STEADY_MARGIN:.0%} of the limit "
                f"{max_rate:.3f} kg/s = {max_accumulation:.0%} of the feed): {last}; "
                f"per-period means of the last periods: "
                f"{np.round(pm[-min_periods:], 2).tolist()} kg. Run it longer (--extend after "
                "raising simulated_time_s), or make a table of its last periods marked "
                "unsteady with postprocess --allow-unsteady (the FMU then warns)")
        # the last min_periods, lengthened to the multiple (as far as the data go)
        n_last = min(-(-min_periods // periods_multiple) * periods_multiple,
                     n_periods_total - n_periods_total % periods_multiple)
        if n_last < 1:
            raise NotSteadyError(f"fewer than periods_multiple = {periods_multiple} whole "
                                 f"excitation periods in the data")
        chosen = n_periods_total - n_last
    i0 = first + chosen * per
    n_per = n_periods_total - chosen
    start_step = int(data.step[i0]) - data.nout
    tail = pm[chosen:]
    rate = float(np.polyfit(np.arange(tail.size) * period_s, tail, 1)[0]) if tail.size > 1 else 0.0
    return SteadyWindow(first_sample=i0, n_samples=n_per * per, n_periods=n_per,
                        start_s=(start_step + 0.5) * data.dt_s, band=band, steady=steady,
                        mean_mass_kg=float(tail.mean()), accumulation_kg_s=rate,
                        max_accumulation_kg_s=max_rate,
                        per_period_mass_kg=[round(float(v), 4) for v in pm],
                        steadiness=steadiness(tail, period_s, max_rate, in_band=steady))


def main(argv=None) -> int:
    """``python -m vibscreen.dem.steady TABLE...``: each table's window's steadiness from
    its own samples (the ore on the decks per period), printed and recorded in its
    metadata as loop.steadiness (added; nothing else changes)."""
    import argparse
    import json
    from pathlib import Path
    from ..dem_table import DemForceTable
    from ..files import write_json_atomically
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.steady", description=main.__doc__)
    p.add_argument("tables", nargs="+", type=Path)
    p.add_argument("--write", action="store_true", help="record it in each metadata.json")
    a = p.parse_args(argv)
    for folder in a.tables:
        table = DemForceTable.from_folder(folder)
        import csv
        with open(folder / "forces.csv", newline="") as fh:
            mass = np.array([float(r["ore_mass_kg"]) for r in csv.DictReader(fh)])
        per = mass.size // table.n_periods
        pm = mass[:per * table.n_periods].reshape(table.n_periods, per).mean(axis=1)
        loop = table.metadata["loop"]
        # a table's loop.steady: its window kept the band (and the criterion of its day)
        st = steadiness(pm, 1.0 / table.frequency_hz, loop["max_accumulation_kg_s"],
                        in_band=bool(loop.get("steady")))
        print(f"{folder.name}: {table.n_periods} periods, rate {st['accumulation_kg_s']:+.3f} "
              f"kg/s ({st['whole_margin']:.2f} of the limit {st['limit_kg_s']:.3f}), halves "
              f"{st['first_half_kg_s']:+.3f} / {st['second_half_kg_s']:+.3f} kg/s; steady by "
              f"today's criterion ({STEADY_MARGIN:.0%} of the limit): {st['steady_by_today']}")
        if a.write:
            meta = json.loads((folder / "metadata.json").read_text())
            meta["loop"]["steadiness"] = st
            write_json_atomically(folder / "metadata.json", meta, indent=2)
    return 0


if __name__ == "__main__":
    import sys
    sys.exit(main())
