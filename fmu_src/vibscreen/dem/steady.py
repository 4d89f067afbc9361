"""The steady window of a run: the earliest window of whole periods, running to the end of
the data, over which the ore on the decks has levelled (the criterion in
``find_steady_window``)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .run_folder import RunData

__all__ = ["NotSteadyError", "SteadyWindow", "find_steady_window"]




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


def find_steady_window(data: RunData, steps_per_period: int, feed_kg_s: float,
                       band: float = 0.03, max_accumulation: float = 0.05,
                       min_periods: int = 32, require_steady: bool = True,
                       not_before_s: float | None = None,
                       periods_multiple: int = 1) -> SteadyWindow:
    """Earliest whole-period window, running to the last whole period, over which the ore
    on the decks is steady: every per-period mean within +-band of the window's mean, and
    the fitted rate of change of the mass below max_accumulation times the feed rate
    (outflow balances inflow; a band alone would pass a short window of a filling deck).
    Periods start at whole multiples of the period in DEM time. ``not_before_s``: the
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
        rate = np.polyfit(np.arange(tail.size) * period_s, tail, 1)[0]
        rates.append(rate)
        if mean > 0 and np.max(np.abs(tail - mean)) <= band * mean and abs(rate) <= max_rate:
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
                        per_period_mass_kg=[round(float(v), 4) for v in pm])
