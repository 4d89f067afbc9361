"""The rule for the fine classes at the feeds the whole feed's own runs do not cover yet
(issue 27, item 2): measured on the full-feed run, applied to the coarser set-up's beds.

Measured, per deck and fine class, on the full run's steady window
(vibscreen.dem.deck_profile): the passage rate as a power law of the coarse classes' load
per metre and, where fine classes of near size peg the deck's slots, an exponential in
their load (vibscreen.dem.screening_rate.RateLaw; ``blinding_classes``), the class's speed along the deck as a
share of the coarse bed's (mass-weighted over the bins holding it), and its mean height
above the deck. Applied to a bed of the coarser set-up at another feed (a checkpoint's
snapshot, vibscreen.dem.snapshot): the class is fed over the feed inlet's x span onto the
upper deck, passes it by the law in that bed's coarse load, moving at its share of the
coarse bed's speed; what passes lands on the lower deck below where it passed, and the same
again there. The coarse bed's speed at that feed is the full run's profile times the
ratio of the two runs' residence times (ore on the decks over feed) on the upper deck: the
snapshot is one instant of a bed whose speed swings with the phase (deck_profile), so it
gives the load, not the speed. On the lower deck, past where the coarse classes land, the
speed follows by continuity from the load and the table's flow over the deck's end
(``lower_deck_speed``): both the table's own, where a factor would carry the full run's
profile's shape to another bed.

``python -m vibscreen.dem.fines_rule`` writes a fines record (vibscreen.dem_fines) per
coarse table, and a check: the rule applied to the full run's own bed, and to the coarser
set-up's bed at the full run's feed, against what the full run measured.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import DemConfig
from .deck_profile import DECKS, DeckProfiles, nan_ratio
from .screening_rate import RateLaw, class_flow, fit_rate_law

__all__ = ["DeckRule", "calibrate", "coarse_bed", "apply_rule", "blinding_classes",
           "MIN_MASS_KG_PER_M"]

# bins holding less of a class than this (slice) carry too few spheres for a rate: 0.2 kg
# per metre is 70 spheres of 10 mm in a 0.5 m bin
MIN_MASS_KG_PER_M = 0.2
# near size: spheres from one to this many slot widths peg the slots they reach (the 12 mm
# class in the lower deck's 11 mm slots, 1.09 of them)
NEAR_SIZE_RATIO = 1.5


def blinding_classes(cfg: DemConfig, deck: str, fine_mm, of_mm: float) -> tuple:
    """The fine classes whose load blinds the deck's slots for the class of_mm: those of
    near size (one to NEAR_SIZE_RATIO slot widths) and coarser than of_mm (the rule makes
    the classes coarsest first, so their profiles are known when a finer one is made). The
    coarse classes' own pegging (the 21 mm class in the upper deck's 20 mm slots) is part of the
    coarse bed, which each table's run carries at its own feed; on the full run's upper deck
    its load varies too little to fit a term (4.0-4.8 kg/m over the fines' bins,
    probes/production_full_progress_t182.json)."""
    w_mm = 1e3 * getattr(cfg, deck).pattern.slot_width_m
    return tuple(d for d in fine_mm if d > of_mm and w_mm <= d < NEAR_SIZE_RATIO * w_mm)


@dataclass(frozen=True)
class DeckRule:
    """One fine class on one deck."""
    law: RateLaw
    speed_ratio: float       # the class's speed over the coarse bed's
    height_m: float          # its mean height above the deck's top
    fit: dict                # the law's fit (fit_rate_law's record), or why there is none
    blinding_mm: tuple = ()  # the classes whose load per metre is the law's blinding load


def coarse_bed(mass_kg_per_m: dict, classes_mm: tuple, fine_mm, speed_m_s: dict | None = None):
    """{deck: the coarse classes' load per metre}, and {deck: their mass-weighted speed}
    (None without speeds)."""
    coarse = [k for k, d in enumerate(classes_mm) if d not in fine_mm]
    load = {deck: mass_kg_per_m[deck][coarse].sum(axis=0) for deck in DECKS}
    if speed_m_s is None:
        return load, None
    speed = {}
    for deck in DECKS:
        m = mass_kg_per_m[deck][coarse]
        speed[deck] = nan_ratio((m * np.nan_to_num(speed_m_s[deck][coarse])).sum(axis=0),
                             m.sum(axis=0))
    return load, speed


def calibrate(p: DeckProfiles, fine_mm, cfg: DemConfig,
              min_mass_kg_per_m: float = MIN_MASS_KG_PER_M, depth_dependent: bool = True) -> dict:
    """{(deck, diameter mm): DeckRule} from a full-feed run's profiles."""
    load, speed = coarse_bed(p.mass_kg_per_m, p.classes_mm, fine_mm, p.speed_m_s)
    rules = {}
    for deck in DECKS:
        for d in fine_mm:
            c = p.classes_mm.index(d)
            m, P, v = (a[deck][c] for a in (p.mass_kg_per_m, p.passed_kg_s_per_m, p.speed_m_s))
            held = (m >= min_mass_kg_per_m) & np.isfinite(v) & np.isfinite(speed[deck])
            if not held.any():
                raise ValueError(f"no bin of the {deck} deck holds {min_mass_kg_per_m} kg/m of "
                                 f"the {d:g} mm class: its speed cannot be measured")
            ratio = float((m[held] * v[held]).sum() / (m[held] * speed[deck][held]).sum())
            blind = blinding_classes(cfg, deck, fine_mm, d)
            if P.sum() <= 0.0:
                law = RateLaw(0.0, float(np.mean(load[deck][held])), 0.0)
                fit = dict(note=f"none of the class passed the {deck} deck in the window")
            else:
                try:
                    law, fit = fit_rate_law(load[deck], m, P, min_mass_kg_per_m,
                                            depth_dependent,
                                            _blinding_load(p.mass_kg_per_m[deck], p.classes_mm,
                                                           blind))
                except ValueError as e:
                    raise ValueError(f"the {d:g} mm class on the {deck} deck: {e}") from None
            rules[(deck, d)] = DeckRule(law=law, speed_ratio=ratio,
                                        height_m=float(p.height_m[deck][c]), fit=fit,
                                        blinding_mm=blind)
    return rules


def _blinding_load(mass_kg_per_m, classes_mm, blinding_mm):
    """The blinding classes' load per metre (None without blinding classes)."""
    if not blinding_mm:
        return None
    return sum(np.asarray(mass_kg_per_m[classes_mm.index(b)], dtype=float) for b in blinding_mm)


def _outside_share(fit: dict, flow, load_kg_per_m, blinding_kg_per_m) -> tuple[float, float]:
    """The shares of a class's mass on a deck, and of its passage through it, in bins whose
    bed or blinding load lies outside the range its law was fitted over: there the rate is
    extrapolated. Both count: where an extrapolated rate is high, little is held but much
    passes. (0, 0) for a law without a fit (a class that does not pass the deck has no rate
    to extrapolate)."""
    m = np.asarray(flow.mass_kg_per_m, dtype=float)
    if "load_range_kg_per_m" not in fit or m.sum() <= 0.0:
        return 0.0, 0.0

    def beyond(values, lo_hi):
        # the fit's own extremes, recomputed, differ from it by round-off
        lo, hi = lo_hi
        tol = 1e-9 * max(abs(hi), 1e-12)
        v = np.asarray(values, dtype=float)
        return (v < lo - tol) | (v > hi + tol)

    out = beyond(load_kg_per_m, fit["load_range_kg_per_m"])
    if fit.get("blinding_range_kg_per_m") is not None and blinding_kg_per_m is not None:
        out |= beyond(blinding_kg_per_m, fit["blinding_range_kg_per_m"])
    passed = np.asarray(flow.passed_kg_s_per_m, dtype=float)
    return (float(m[out].sum() / m.sum()),
            float(passed[out].sum() / passed.sum()) if passed.sum() > 0.0 else 0.0)


def _filled(speed: np.ndarray, where: str) -> np.ndarray:
    """A speed profile with its empty bins (no coarse bed there) taken from the nearest bin
    that has one."""
    ok = np.isfinite(speed) & (speed > 0.0)
    if not ok.any():
        raise ValueError(f"the coarse bed has no speed anywhere on the {where} deck")
    idx = np.flatnonzero(ok)
    nearest = idx[np.abs(np.arange(speed.size)[:, None] - idx[None, :]).argmin(axis=1)]
    return speed[nearest]


def apply_rule(rules: dict, cfg: DemConfig, edges_m: np.ndarray, feed_kg_s: dict,
               coarse_load: dict, coarse_speed: dict) -> dict:
    """{diameter mm: record class (vibscreen.dem_fines) with its profiles}: each fine class
    fed at feed_kg_s[d] (slice) into the bed whose coarse load and speed per bin are given."""
    edges = np.asarray(edges_m, dtype=float)
    dx = np.diff(edges)
    x0, x1 = cfg.feed_x_m
    # the feed inlet's share of each bin, per metre
    overlap = np.clip(np.minimum(edges[1:], x1) - np.maximum(edges[:-1], x0), 0.0, None)
    inlet = overlap / (x1 - x0) / dx
    centres = 0.5 * (edges[1:] + edges[:-1])
    tb, cb = math.tan(cfg.slope_rad), math.cos(cfg.slope_rad)
    speed = {deck: _filled(np.asarray(coarse_speed[deck], dtype=float), deck) for deck in DECKS}
    out = {}
    done = {deck: {} for deck in DECKS}        # {deck: {diameter: mass per metre}} so far
    # the coarsest first: a class's blinding load is the profiles of near-size classes
    # coarser than it, made before it
    for d in sorted(feed_kg_s, reverse=True):
        q = feed_kg_s[d]
        flows, outside = {}, {}
        source = q * inlet
        for deck in DECKS:
            r = rules[(deck, d)]
            missing = [b for b in r.blinding_mm if b not in done[deck]]
            if missing and r.law.blinding_per_kg_m != 0.0:
                raise ValueError(f"the {d:g} mm class's rate on the {deck} deck falls with the "
                                 f"load of the {missing} mm class(es), which are not fed")
            v = r.speed_ratio * speed[deck]
            blinding = (sum(done[deck][b] for b in r.blinding_mm)
                        if r.blinding_mm and not missing else None)
            k = r.law.rate_per_s(coarse_load[deck], blinding)
            flows[deck] = class_flow(edges, source, k, v)
            done[deck][d] = flows[deck].mass_kg_per_m
            outside[deck] = _outside_share(r.fit, flows[deck], coarse_load[deck], blinding)
            source = flows[deck].passed_kg_s_per_m      # falls onto the lower deck below
        decks = {}
        for deck in DECKS:
            f = flows[deck]
            in_bin = f.mass_kg_per_m * dx
            held = f.holdup_kg(edges)
            x = float(in_bin @ centres / held) if held > 0.0 else float(centres[0])
            spec = getattr(cfg, deck)
            y = spec.y_feed_m - x * tb + rules[(deck, d)].height_m / cb
            # about the centre, along the deck: the bins' spread and each bin's own (dx^2 / 12,
            # uniform within it); the bed's depth (centimetres) adds below 1e-4 of it
            inertia = float(in_bin @ ((centres - x) ** 2 + dx ** 2 / 12.0)) / cb ** 2
            decks[deck] = dict(holdup_kg=held, centre_dem_m=[x, y], inertia_kg_m2=inertia,
                               outside_calibration_share=outside[deck][0],
                               outside_calibration_passage_share=outside[deck][1],
                               mass_kg_per_m=f.mass_kg_per_m.tolist(),
                               passed_kg_s_per_m=f.passed_kg_s_per_m.tolist())
        out[d] = dict(diameter_mm=float(d), feed_kg_s=float(q),
                      left_over_upper_kg_s=flows["upper"].over_end_kg_s,
                      left_over_lower_kg_s=flows["lower"].over_end_kg_s,
                      passed_lower_kg_s=flows["lower"].passed_kg_s(edges), decks=decks)
    return {d: out[d] for d in feed_kg_s}


def measured(p: DeckProfiles, fine_mm) -> dict:
    """{diameter mm: what the run's window measured of the class}: its ore on each deck and
    its three outflows (slice)."""
    out = {}
    for d in fine_mm:
        c = p.classes_mm.index(d)
        out[d] = dict(upper_kg=float(p.holdup_kg("upper")[c]),
                      lower_kg=float(p.holdup_kg("lower")[c]),
                      left_over_upper_kg_s=float(p.over_end_kg_s["upper"][c]),
                      left_over_lower_kg_s=float(p.over_end_kg_s["lower"][c]),
                      passed_lower_kg_s=float(p.passed_kg_s("lower")[c]))
    return out


def compared(predicted: dict, measured_: dict) -> dict:
    """Per class, each quantity predicted against measured (relative difference where the
    measured value is not zero)."""
    out = {}
    for d, m in measured_.items():
        pr = predicted[d]
        got = dict(upper_kg=pr["decks"]["upper"]["holdup_kg"],
                   lower_kg=pr["decks"]["lower"]["holdup_kg"],
                   left_over_upper_kg_s=pr["left_over_upper_kg_s"],
                   left_over_lower_kg_s=pr["left_over_lower_kg_s"],
                   passed_lower_kg_s=pr["passed_lower_kg_s"])
        out[f"{d:g}"] = {k: dict(predicted=got[k], measured=m[k],
                                 relative=(got[k] / m[k] - 1.0) if m[k] else None)
                         for k in m}
    return out


def landed_by_m(p: DeckProfiles, fine_mm, share: float = 0.95) -> float:
    """Where the coarse classes' passage through the upper deck has reached ``share`` of
    its total (the upper edge of that bin): past it, next to nothing lands on the lower
    deck, and there the coarse classes' flux along it is their flow over its end."""
    coarse = [k for k, d in enumerate(p.classes_mm) if d not in fine_mm]
    per_bin = p.passed_kg_s_per_m["upper"][coarse].sum(axis=0) * np.diff(p.edges_m)
    if per_bin.sum() <= 0.0:
        return float(p.edges_m[0])
    k = int(np.searchsorted(np.cumsum(per_bin) / per_bin.sum(), share))
    return float(p.edges_m[min(k + 1, per_bin.size)])


def lower_deck_speed(edges_m, load_kg_per_m, middlings_kg_s: float, from_x_m: float,
                     measured_speed_m_s) -> np.ndarray:
    """The coarse bed's speed along the lower deck of a bed known by one snapshot: by
    continuity, its flow over the deck's end over its load, past from_x_m (where nothing
    lands any more); before it, the measured profile scaled to meet that speed at
    from_x_m's bin."""
    edges = np.asarray(edges_m, dtype=float)
    load = np.asarray(load_kg_per_m, dtype=float)
    centres = 0.5 * (edges[1:] + edges[:-1])
    past = (centres >= from_x_m) & (load > 0.0)
    if not past.any():
        raise ValueError(f"the lower deck holds no coarse bed past {from_x_m} m")
    if not middlings_kg_s > 0.0:
        raise ValueError(f"flow over the lower deck's end {middlings_kg_s!r} kg/s: expected > 0")
    v = np.full(load.shape, np.nan)
    v[past] = middlings_kg_s / load[past]
    j = int(np.flatnonzero(past)[0])
    measured = _filled(np.asarray(measured_speed_m_s, dtype=float), "lower")
    before = centres < from_x_m
    v[before] = measured[before] * v[j] / measured[j]
    return v


def middlings_kg_s(meta: dict) -> float:
    """A table's flow over the lower deck's end in its window (its ledger, slice)."""
    span = float(meta["loop"]["end_in_run_s"]) - float(meta["loop"]["start_in_run_s"])
    density = float(meta["run"]["config_values"]["materials"]["density_kg_m3"])
    return sum(c["left_over_lower"] * density * math.pi / 6.0 * (c["diameter_mm"] / 1e3) ** 3
               for c in meta["partition"]["mass_balance"]["classes"]) / span


def residence_time_s(meta: dict) -> float:
    """A table's ore on the decks over its feed (its simulated classes)."""
    return float(meta["loop"]["mean_ore_mass_kg"]) / float(meta["run"]["feed_kg_s"])


def _per_bin(values) -> list:
    """A profile for a record: 4 digits, None where a bin has none (no coarse bed there)."""
    return [float(f"{v:.4g}") if math.isfinite(v) else None for v in np.asarray(values, float)]


def _bed(spec: str, tables_folder=None):
    """'TABLE=CHECKPOINT' -> (table name, its table, the checkpoint's coarse bed profile)."""
    import tempfile
    from pathlib import Path

    from ..dem_catalogue import load_table
    from .checkpoint import read_checkpoint
    from .deck_profile import snapshot_profile
    from .snapshot import checkpoint_config, snapshot_checkpoint
    if "=" not in spec:
        raise ValueError(f"bed {spec!r}: expected TABLE=CHECKPOINT")
    name, ck = spec.split("=", 1)
    table = load_table(name, tables_folder)
    cfg = checkpoint_config(read_checkpoint(ck))
    with tempfile.TemporaryDirectory() as tmp:
        dump = snapshot_checkpoint(ck, Path(tmp) / "bed.txt")
        snap = snapshot_profile(dump, cfg)
    return name, table, snap


def main(argv=None) -> int:
    import argparse
    import json
    from pathlib import Path

    from ..dem_fines import FINES_FORMAT, class_feed_kg_s, describe_outside, outside_calibration
    from ..files import write_text_atomically
    from .config import load_config
    ap = argparse.ArgumentParser(prog="python -m vibscreen.dem.fines_rule",
                                 description="the fines' rule: measured on a full-feed run, "
                                 "applied to coarser tables' beds (fines records)")
    ap.add_argument("run_dir")
    ap.add_argument("--config", required=True, help="the full-feed run's configuration")
    ap.add_argument("--window", nargs=2, type=float, required=True, metavar=("T0", "T1"),
                    help="the run's steady window (s)")
    ap.add_argument("--reference", required=True, metavar="TABLE=CHECKPOINT",
                    help="the coarser set-up's table at the full run's feed and its bed")
    ap.add_argument("--bed", action="append", default=[], metavar="TABLE=CHECKPOINT",
                    help="a coarser table to complete, and the checkpoint of its bed")
    ap.add_argument("--out", required=True, help="folder of the records")
    ap.add_argument("--flat", action="store_true", help="a rate without depth dependence")
    a = ap.parse_args(argv)
    cfg = load_config(a.config)
    p = DeckProfiles.from_run(Path(a.run_dir), cfg, *a.window)
    ref_name, ref_table, ref_snap = _bed(a.reference)
    sim = {float(d) for d in ref_table.metadata["run"]["size_classes_mm"]}
    fine = tuple(d for d in p.classes_mm if d not in sim)
    rules = calibrate(p, fine, cfg, depth_dependent=not a.flat)
    load, speed = coarse_bed(p.mass_kg_per_m, p.classes_mm, fine, p.speed_m_s)
    feed = {round(c.diameter_m * 1e3, 3): cfg.mass_flow_full_kg_s * c.mass_fraction
            for c in cfg.size_classes if round(c.diameter_m * 1e3, 3) in fine}
    ref_load, _ = coarse_bed(ref_snap["mass_kg_per_m"], ref_snap["classes_mm"], fine)
    got = measured(p, fine)
    checks = dict(
        own_bed=compared(apply_rule(rules, cfg, p.edges_m, feed, load, speed), got),
        reference_bed=compared(apply_rule(rules, cfg, p.edges_m, feed, ref_load, speed), got))
    from_x = landed_by_m(p, fine)
    rule = dict(
        measured_on=dict(run=str(Path(a.run_dir).resolve()), config=cfg.name,
                         window_s=list(p.window_s), dumps=p.n_dumps,
                         bin_m=float(p.edges_m[1] - p.edges_m[0]),
                         min_mass_kg_per_m=MIN_MASS_KG_PER_M),
        laws={f"{deck} {d:g}": dict(k_ref_per_s=r.law.k_ref_per_s,
                                    load_ref_kg_per_m=r.law.load_ref_kg_per_m,
                                    alpha=r.law.alpha,
                                    blinding_per_kg_m=r.law.blinding_per_kg_m,
                                    blinding_ref_kg_per_m=r.law.blinding_ref_kg_per_m,
                                    blinding_mm=list(r.blinding_mm), speed_ratio=r.speed_ratio,
                                    height_m=r.height_m, fit=r.fit)
              for (deck, d), r in rules.items()},
        checks=checks, reference_table=ref_name,
        speed=("upper deck: the full run's coarse-bed speed times the residence-time ratio of "
               "the reference table to the completed one; lower deck: by continuity, the "
               "completed table's flow over its end over the snapshot's coarse load, past "
               "where 95 % of the coarse passage through the upper deck has landed "
               f"({from_x:g} m), the full run's profile scaled to it before"))
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomically(out / "rule.json", json.dumps(rule, indent=1) + "\n")
    for spec in a.bed:
        name, table, snap = _bed(spec)
        factor = residence_time_s(ref_table.metadata) / residence_time_s(table.metadata)
        bed_load, _ = coarse_bed(snap["mass_kg_per_m"], snap["classes_mm"], fine)
        bed_speed = dict(upper=factor * speed["upper"], lower=lower_deck_speed(
            p.edges_m, bed_load["lower"], middlings_kg_s(table.metadata), from_x, speed["lower"]))
        classes = apply_rule(rules, cfg, p.edges_m,
                             {d: class_feed_kg_s(table.metadata, d) for d in fine}, bed_load,
                             bed_speed)
        record = dict(format=FINES_FORMAT, table=name,
                      rule=dict(file="rule.json", speed_factor_upper=factor,
                                lower_speed_by_continuity_from_m=from_x,
                                coarse_speed_m_s={k: _per_bin(bed_speed[k]) for k in DECKS},
                                coarse_load_kg_per_m={k: _per_bin(bed_load[k]) for k in DECKS},
                                bed=dict(checkpoint=spec.split("=", 1)[1],
                                         time_s=snap["time_s"])),
                      classes=list(classes.values()))
        write_text_atomically(out / f"{name}.json", json.dumps(record, indent=1) + "\n")
        held = sum(c["decks"][k]["holdup_kg"] for c in classes.values() for k in DECKS)
        print(f"{name}: fines {held:.1f} kg on the slice's decks (upper deck's speed x "
              f"{factor:.3f}, lower deck's by continuity past {from_x:g} m) -> "
              f"{out / (name + '.json')}")
        said = describe_outside(outside_calibration(record))
        if said:
            print(f"  held or passing where the rule's law is extrapolated beyond the loads it "
                  f"was fitted over: {said}")
    for which, cmp in checks.items():
        for d, row in cmp.items():
            print(f"check {which} {d} mm: " + ", ".join(
                f"{k} {v['predicted']:.3g}/{v['measured']:.3g}" for k, v in row.items()))
    return 0


if __name__ == "__main__":
    import sys
    sys.exit(main())
