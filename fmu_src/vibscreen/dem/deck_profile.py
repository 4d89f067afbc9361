"""Where each size class lies along the decks, how fast it moves and where it passes:
the profiles a screening-rate law is measured on (vibscreen.dem.screening_rate).

From a run's particle dumps over a window, per deck and per size class, in bins of x_dem
(the DEM frame: horizontal from the feed end), slice values:

- ``mass_kg_per_m``: the class's mass on the deck per metre of x (time mean over the dumps);
- ``at_deck_kg_per_m``: the part of it at the deck's surface, centres less than
  ``AT_DECK_DIAMETERS`` of its own diameter above the top surface (a sphere resting on the
  plate sits half a diameter above it, one in a slot lower): the layer that can reach a
  slot, where the rest must first sift down through the bed;
- ``speed_m_s``: its mass-weighted mean speed along the deck (down the slope), relative to
  the deck (the run's frame moves with it);
- ``over_end_kg_s``: its mass leaving over each deck's end per second (the outlets' logs);
- ``passed_kg_s_per_m``: its mass passing through the deck per second and metre of x.
  Through the upper deck: particle by particle between consecutive dumps (on the upper
  deck in one, below its plate in the next; the x is the first dump's). Through the lower
  deck: the under outlet's records, at the x where they cross the under plane, which lies
  under the lower deck (a sphere falls 0.1-0.8 m from the slot to it, drifting by its speed
  along the flow times the fall's 0.1-0.4 s: a few centimetres, well inside a bin).

A particle is on a deck when its centre lies above the deck plate's underside and, for
the upper deck, within the configuration's band above it; for the lower deck, below the
upper deck's underside and within ``LOWER_BAND_M`` of the lower deck (spheres falling
through the gap between the decks from higher up are in flight, not on it).

The bed's speed swings with the exciter's phase (on the 1 1 2 slice's full-feed bed from
0.04 to 0.64 m/s on the upper deck over one period), so a mean over dumps is a period's
mean only when their phases are spread evenly: the dumps come every 0.25 s = 3.9375
periods, whose phases repeat every 16 dumps (4 s), and a window is cut to a whole number
of such cycles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from .config import DemConfig
from .ledger import class_index
from .postprocess import ore_on_decks_mask, ore_per_class_kg
from .run_folder import dump_files, outlet_records, read_dump

__all__ = ["DeckProfiles", "snapshot_profile", "summary", "deck_masks", "phase_cycles", "nan_ratio",
           "DECKS", "LOWER_BAND_M", "AT_DECK_DIAMETERS"]

DECKS = ("upper", "lower")
# the lower deck's bed, measured from its top surface: the 19 mm beds stand 0.05-0.08 m
# (95th percentile of the centres), the drop from the upper deck is 0.85 m
LOWER_BAND_M = 0.40
# "at the deck": a resting sphere's centre (half a diameter) plus half a diameter for the
# deck's vibration (0.3-0.4 mm amplitude normal to it) and the bed's jostling
AT_DECK_DIAMETERS = 1.0


def deck_masks(x_m, y_m, cfg: DemConfig) -> dict:
    """{deck: particles on it} by their centres (x_dem, y_dem), ``below_upper``: under the
    upper deck's plate, and ``height_m``: {deck: each centre's height above that deck's
    top surface, along its normal}."""
    x, y = np.asarray(x_m), np.asarray(y_m)
    tb, cb = math.tan(cfg.slope_rad), math.cos(cfg.slope_rad)
    on_x = (x >= 0.0) & (x <= cfg.upper.discharge_x_m)
    above_upper = (y - (cfg.upper.y_feed_m - x * tb)) * cb       # along the deck's normal
    above_lower = (y - (cfg.lower.y_feed_m - x * tb)) * cb
    below_upper = above_upper < -cfg.deck_thickness_m
    return dict(
        upper=on_x & ~below_upper & (above_upper < cfg.band_above_upper_m),
        lower=on_x & below_upper & (above_lower > -cfg.deck_thickness_m)
        & (above_lower < LOWER_BAND_M),
        below_upper=below_upper,
        height_m=dict(upper=above_upper, lower=above_lower))


@dataclass(frozen=True)
class DeckProfiles:
    """Per deck, arrays (size class, bin) of the slice: see the module's docstring."""
    edges_m: np.ndarray                  # bin edges along x_dem
    classes_mm: tuple                    # the size classes, in the configuration's order
    mass_kg_per_m: dict
    at_deck_kg_per_m: dict
    speed_m_s: dict                      # nan where a bin holds none of the class
    passed_kg_s_per_m: dict
    height_m: dict                       # {deck: per class, its mass-weighted mean height
                                         #  above the deck's top (nan: none on it)}
    over_end_kg_s: dict                  # {deck: per class, leaving over the deck's end}
    window_s: tuple                      # (first dump's time, last dump's time)
    n_dumps: int
    # each dump's (time, ore per class in postprocess.ore_on_decks_mask's region: the
    # steadiness criterion's mass, not the decks' masks above); None when not read from dumps
    class_mass_on_decks_kg: tuple | None = None

    @property
    def centres_m(self) -> np.ndarray:
        return 0.5 * (self.edges_m[1:] + self.edges_m[:-1])

    def holdup_kg(self, deck: str) -> np.ndarray:
        """Each class's mass on the deck (slice)."""
        return self.mass_kg_per_m[deck] @ np.diff(self.edges_m)

    def passed_kg_s(self, deck: str) -> np.ndarray:
        """Each class's mass passing through the deck per second (slice)."""
        return self.passed_kg_s_per_m[deck] @ np.diff(self.edges_m)

    def load_kg_per_m(self, deck: str) -> np.ndarray:
        """All classes' mass on the deck per metre, per bin: the bed a class lies in."""
        return self.mass_kg_per_m[deck].sum(axis=0)

    @classmethod
    def from_run(cls, run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float,
                 bin_m: float = 0.5) -> "DeckProfiles":
        """The profiles of the dumps in [t0_s, t1_s] (at least two) and the passage over
        the same span."""
        edges = _edges(cfg, bin_m)
        run_dir = Path(run_dir)
        paths = dump_files(run_dir)
        steps = phase_cycles([s for s in sorted(paths) if t0_s <= s * cfg.dt_s <= t1_s],
                             cfg, f"{run_dir} between {t0_s} and {t1_s} s")
        classes_m = tuple(c.diameter_m for c in cfg.size_classes)
        nc, n_bins = len(classes_m), len(edges) - 1
        mass = {d: np.zeros((nc, n_bins)) for d in DECKS}
        at_deck = {d: np.zeros((nc, n_bins)) for d in DECKS}
        momentum = {d: np.zeros((nc, n_bins)) for d in DECKS}
        lifted = {d: np.zeros((nc, n_bins)) for d in DECKS}
        passed_upper = np.zeros((nc, n_bins))
        previous = None
        on_decks = []
        for step in steps:
            d = read_dump(paths[step])
            k, masks, sums = _dump_sums(d, cfg, edges, classes_m, paths[step])
            on_decks.append((step * cfg.dt_s, ore_per_class_kg(
                d, ore_on_decks_mask(d["x"], d["y"], cfg), k, nc)))
            for deck in DECKS:
                mass[deck] += sums[deck][0]
                at_deck[deck] += sums[deck][1]
                momentum[deck] += sums[deck][2]
                lifted[deck] += sums[deck][3]
            ids = d["id"].astype(np.int64)
            if previous is not None:
                p_ids, p_on, p_x, p_k, p_m = previous
                below = _lookup(ids, masks["below_upper"], p_ids)
                went = p_on & below
                for c in range(nc):
                    s = went & (p_k == c)
                    passed_upper[c] += np.histogram(p_x[s], edges, weights=p_m[s])[0]
            previous = (ids, masks["upper"], d["x"], k, d["mass"])
        ta, tb_s = steps[0] * cfg.dt_s, steps[-1] * cfg.dt_s
        span = tb_s - ta
        width = np.diff(edges)
        n = len(steps)
        mass_per_m = {deck: mass[deck] / n / width for deck in DECKS}
        speed = {deck: nan_ratio(momentum[deck], mass[deck]) for deck in DECKS}
        records = outlet_records(run_dir, cfg.dt_s)
        if any(r.times_s is None for r in records.values()):
            raise ValueError(f"{run_dir}: an outlet's log has no time column to cut at the "
                             "window")
        over_end = {}
        for deck in DECKS:                  # each deck's outlet has the deck's name
            r = records[deck]
            k_out = class_index(r.diameters_m[(r.times_s >= ta) & (r.times_s <= tb_s)],
                                 classes_m)
            over_end[deck] = np.array([np.sum(k_out == c) * cfg.particle_mass_kg(classes_m[c])
                                       for c in range(nc)]) / span
        under = records["under"]
        in_window = (under.times_s >= ta) & (under.times_s <= tb_s)
        kc = class_index(under.diameters_m[in_window], classes_m)
        x_under = under.x_m[in_window]
        # the under outlet reaches past the decks' end (the layout's x_outlet_m, 0.04 m on
        # the reference screen), where spheres from the last slots cross it: the last bin's
        reach_m = edges[-1] + (edges[1] - edges[0])
        outside = (x_under < edges[0]) | (x_under > reach_m)
        if outside.any():
            raise ValueError(f"{run_dir}: {int(outside.sum())} particles crossed the under "
                             f"outlet at x outside {edges[0]:g}..{reach_m:g} m (the decks' bins "
                             f"and one bin past their end; first {float(x_under[outside][0])!r} m)")
        x_under = np.minimum(x_under, edges[-1])
        passed_lower = np.zeros((nc, n_bins))
        for c in range(nc):
            passed_lower[c] = np.histogram(x_under[kc == c], edges)[0] * cfg.particle_mass_kg(
                classes_m[c])
        return cls(edges_m=edges, classes_mm=tuple(round(1e3 * c, 3) for c in classes_m),
                   mass_kg_per_m=mass_per_m,
                   at_deck_kg_per_m={deck: at_deck[deck] / n / width for deck in DECKS},
                   speed_m_s=speed,
                   height_m={deck: nan_ratio(lifted[deck].sum(axis=1), mass[deck].sum(axis=1))
                             for deck in DECKS},
                   passed_kg_s_per_m=dict(upper=passed_upper / span / width,
                                          lower=passed_lower / span / width),
                   over_end_kg_s=over_end, window_s=(ta, tb_s), n_dumps=n,
                   class_mass_on_decks_kg=tuple(on_decks))


def snapshot_profile(dump_path: Path, cfg: DemConfig, bin_m: float = 0.5) -> dict:
    """The mass per metre of each class on each deck, and its layer at the deck, in one dump
    (a checkpoint's bed: vibscreen.dem.snapshot): {edges_m, classes_mm, time_s,
    mass_kg_per_m, at_deck_kg_per_m}. No speed: one instant is one phase of the bed's
    swing (module docstring)."""
    edges = _edges(cfg, bin_m)
    d = read_dump(dump_path)
    classes_m = tuple(c.diameter_m for c in cfg.size_classes)
    _, _, sums = _dump_sums(d, cfg, edges, classes_m, dump_path)
    width = np.diff(edges)
    with open(dump_path) as fh:
        fh.readline()
        step = int(fh.readline())
    return dict(edges_m=edges, classes_mm=tuple(round(1e3 * c, 3) for c in classes_m),
                time_s=step * cfg.dt_s,
                mass_kg_per_m={deck: sums[deck][0] / width for deck in DECKS},
                at_deck_kg_per_m={deck: sums[deck][1] / width for deck in DECKS})


def _edges(cfg: DemConfig, bin_m: float) -> np.ndarray:
    """Bins of bin_m along x_dem from the feed end to the decks' discharge end; the last one
    ends there, shorter where the decks are not a whole number of bins long (so that its
    mass per metre is the deck's, not spread over a bin past the end)."""
    if not bin_m > 0.0:
        raise ValueError(f"bin_m = {bin_m!r}: expected a bin length > 0 m")
    end = cfg.upper.discharge_x_m
    n_bins = max(1, int(math.ceil(end / bin_m - 1e-9)))
    edges = np.linspace(0.0, n_bins * bin_m, n_bins + 1)
    edges[-1] = end
    return edges


def _dump_sums(d: dict, cfg: DemConfig, edges: np.ndarray, classes_m: tuple, where) -> tuple:
    """(class index, deck masks, {deck: (mass, mass at the deck, mass x speed along the
    deck, mass x height above the deck)}) of one dump, per class and bin."""
    x, y = d["x"], d["y"]
    k = class_index(2.0 * d["radius"], classes_m)
    if (k < 0).any():
        raise ValueError(f"{where}: particles of diameter "
                         f"{sorted(set((2e3 * d['radius'][k < 0]).round(3)))} mm "
                         f"belong to no configured class {[1e3 * c for c in classes_m]}")
    masks = deck_masks(x, y, cfg)
    tb, cb = math.tan(cfg.slope_rad), math.cos(cfg.slope_rad)
    # down the slope: x_dem forward, y_dem down
    along = (d["vx"] - d["vy"] * tb) * cb
    sums = {}
    for deck in DECKS:
        on = masks[deck]
        low = masks["height_m"][deck] < AT_DECK_DIAMETERS * 2.0 * d["radius"]
        out = np.zeros((4, len(classes_m), len(edges) - 1))
        for c in range(len(classes_m)):
            s = on & (k == c)
            out[0, c] = np.histogram(x[s], edges, weights=d["mass"][s])[0]
            out[1, c] = np.histogram(x[s & low], edges, weights=d["mass"][s & low])[0]
            out[2, c] = np.histogram(x[s], edges, weights=(d["mass"] * along)[s])[0]
            out[3, c] = np.histogram(x[s], edges,
                                     weights=(d["mass"] * masks["height_m"][deck])[s])[0]
        sums[deck] = out
    return k, masks, sums


def phase_cycles(steps: list, cfg: DemConfig, where: str) -> list:
    """The first whole number of phase cycles of these evenly spaced dump steps: n dumps
    whose exciter phases (t f mod 1) are spread evenly over the period."""
    if len(steps) < 2:
        raise ValueError(f"{where}: {len(steps)} particle dump(s); the profiles need at "
                         "least one cycle of the exciter's phase")
    gaps = set(np.diff(steps).tolist())
    if len(gaps) != 1:
        raise ValueError(f"{where}: the dumps are not evenly spaced (steps apart: "
                         f"{sorted(gaps)}), so their phases cannot be balanced")
    periods = Fraction(gaps.pop(), cfg.steps_per_period)   # dump interval in periods
    cycle = periods.denominator
    n = len(steps) // cycle * cycle
    if n == 0:
        raise ValueError(f"{where}: {len(steps)} dumps, {float(periods):g} periods apart: "
                         f"their phases repeat every {cycle} dumps, so a mean over the period "
                         f"needs at least {cycle}")
    return steps[:n]


def nan_ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, nan where den is 0."""
    return np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), np.nan)


def _lookup(ids: np.ndarray, values: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """values at the particles ``wanted`` (False where a particle is gone)."""
    order = np.argsort(ids)
    sorted_ids = ids[order]
    pos = np.clip(np.searchsorted(sorted_ids, wanted), 0, max(len(ids) - 1, 0))
    out = np.zeros(wanted.shape, dtype=bool)
    if len(ids):
        found = sorted_ids[pos] == wanted
        out[found] = values[order][pos[found]]
    return out


FRONT_SHARE = 0.5       # a bed's front: where its load falls to half its densest bin's


def front_m(mass_kg_per_m, edges_m, share: float = FRONT_SHARE):
    """Where a class's bed ends along a deck while it spreads: the first x downstream of
    its densest bin at which its load per metre falls to ``share`` of that bin's,
    interpolated between bin centres; the decks' end where it does not fall so far (the
    bed reaches the end); None for a class not on the deck. Tracked over successive
    windows it gives the speed at which a filling bed advances."""
    m = np.asarray(mass_kg_per_m, float)
    edges = np.asarray(edges_m, float)
    if not np.any(m > 0.0):
        return None
    centres = 0.5 * (edges[1:] + edges[:-1])
    top = int(np.argmax(m))
    level = share * m[top]
    for i in range(top + 1, len(m)):
        if m[i] <= level:
            a, b = m[i - 1], m[i]
            return float(centres[i - 1] + (a - level) / (a - b) * (centres[i] - centres[i - 1]))
    return float(edges[-1])


def summary(p: DeckProfiles) -> dict:
    """Per deck and class: ore on it (kg), mass-weighted mean speed (m/s), mean height
    above the deck (m), passage through it and outflow over its end (kg/s), its bed's
    front (m, ``front_m``), and its mass and passage per metre bin by bin; slice."""
    out = {}
    for deck in DECKS:
        rows = {}
        for c, d in enumerate(p.classes_mm):
            m, v = p.mass_kg_per_m[deck][c], p.speed_m_s[deck][c]
            ok = np.isfinite(v) & (m > 0.0)
            held = float(p.holdup_kg(deck)[c])
            rows[f"{d:g}"] = dict(
                holdup_kg=held,
                speed_m_s=(float((m[ok] * v[ok]).sum() / m[ok].sum()) if ok.any() else None),
                height_m=(None if not math.isfinite(p.height_m[deck][c])
                          else float(p.height_m[deck][c])),
                passed_kg_s=float(p.passed_kg_s(deck)[c]),
                over_end_kg_s=float(p.over_end_kg_s[deck][c]),
                front_m=front_m(m, p.edges_m),
                mass_kg_per_m=[float(f"{v:.5g}") for v in m],
                passed_kg_s_per_m=[float(f"{v:.5g}") for v in p.passed_kg_s_per_m[deck][c]])
        out[deck] = rows
    return dict(window_s=list(p.window_s), dumps=p.n_dumps,
                bin_edges_m=[float(v) for v in p.edges_m], decks=out)


def main(argv=None) -> int:
    import argparse
    import json

    from ..files import write_text_atomically
    from .config import load_config
    from .postprocess import class_rates
    ap = argparse.ArgumentParser(prog="python -m vibscreen.dem.deck_profile",
                                 description="per deck and size class: holdup, speed, height, "
                                 "passage, outflow, and each class's rate of change, over a "
                                 "window of a run")
    ap.add_argument("run_dir")
    ap.add_argument("config")
    ap.add_argument("t0", type=float)
    ap.add_argument("t1", type=float)
    ap.add_argument("--series", type=float, metavar="SECONDS",
                    help="successive windows of this length from t0 to t1, each summarised "
                    "(how a filling bed moves), instead of one window")
    ap.add_argument("--out", help="write the summary here (JSON)")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    run = Path(a.run_dir)

    def window(t0, t1):
        p = DeckProfiles.from_run(run, cfg, t0, t1)
        s = summary(p)
        times, masses = zip(*p.class_mass_on_decks_kg)
        s.update(class_steadiness=class_rates(cfg, times, masses, 0.05,
                                              f"{run} between {t0} and {t1} s"))
        return s

    if a.series is None:
        s = window(a.t0, a.t1)
    else:
        if not a.series > 0.0 or a.series > a.t1 - a.t0:
            ap.error(f"--series {a.series!r} s: expected a window length in (0, t1 - t0 = "
                     f"{a.t1 - a.t0:g}] s")
        n = int((a.t1 - a.t0) / a.series + 1e-9)
        s = dict(series_s=a.series, windows=[window(a.t0 + k * a.series,
                                                     a.t0 + (k + 1) * a.series)
                                              for k in range(n)])
    s.update(config=cfg.name, run=str(run.resolve()))
    text = json.dumps(s, indent=1) + "\n"
    if a.out:
        write_text_atomically(a.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    import sys
    sys.exit(main())
