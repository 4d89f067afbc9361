"""The partition ledger of a run: which particles left by which outlet, per size class,
over the whole run (``partition_curves``) or particle by particle over a window, checked
against what the logs say was fed (``mass_balance``)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .config import DemConfig
from .run_folder import (OUTLETS, _cut_at, _inserted_between, _inserted_by,
                         _printed_time_resolution_s, dump_files, inserted_totals,
                         outlet_records, read_dump)

__all__ = ["partition_curves", "mass_balance", "class_index", "CLASS_RTOL"]




# A particle belongs to a size class within this relative difference of diameters: the
# logs print 4 significant digits, and the classes differ by far more than that.
CLASS_RTOL = 1e-3


def _count_class(diameters_m: np.ndarray, diameter_m: float) -> int:
    """How many of these particles belong to the size class of ``diameter_m``."""
    return int(np.sum(np.isclose(diameters_m, diameter_m, rtol=CLASS_RTOL)))


def class_index(diameters_m: np.ndarray, classes_m) -> np.ndarray:
    """Each particle's size class (index into classes_m); -1 for none of them."""
    out = np.full(np.shape(diameters_m), -1, dtype=int)
    for k, d in enumerate(classes_m):
        out[np.isclose(diameters_m, d, rtol=CLASS_RTOL)] = k
    return out


def partition_curves(run_dir: Path, cfg: DemConfig, cut_at_s: float | None = None) -> dict:
    """Per size class: particles that left over the upper deck's end, over the lower deck's
    end and through the lower deck, over the whole run; and the partition numbers
    (share of the class's feed that reports over each deck's end)."""
    outlets = {name: _cut_at(run_dir, name, d, t, cut_at_s)
               for name, (_, d, t, _) in outlet_records(run_dir, cfg.dt_s).items()}
    classes = []
    for c in cfg.size_classes:
        counts = {}
        for name, a in outlets.items():
            counts[name] = _count_class(a, c.diameter_m)
        total = sum(counts.values())
        reached_lower = counts["lower"] + counts["under"]
        classes.append(dict(
            diameter_mm=round(c.diameter_m * 1e3, 3), left_over_upper=counts["upper"],
            left_over_lower=counts["lower"], passed_lower=counts["under"],
            upper_deck_partition=(counts["upper"] / total) if total else None,
            lower_deck_partition=(counts["lower"] / reached_lower) if reached_lower else None))
    basis = ("all particles that left the screen during the run" if cut_at_s is None else
             f"all particles that left the screen by {cut_at_s} s")
    return dict(basis=basis, classes=classes,
                note=("LIGGGHTS requires soft_particles for the paper's 5e5 Pa walls; with them "
                      "some spheres wider than a slot squeeze through it, so a partition above "
                      "zero for sizes above the slot width is what the model computes, not a "
                      "counting error"))


def _largest_id(ids: np.ndarray, totals, step: int, path) -> int:
    """The largest particle ID inserted by a dump's step: the dump's own largest (the
    newest particles are still falling from the feed), or for an empty box the log's
    running count (IDs run from 1)."""
    if ids.size:
        return int(ids.max())
    known = _inserted_by(totals, step)
    if known is None:
        raise ValueError(f"mass balance: {path} holds no particle and the LIGGGHTS log has no "
                         f"running count at step {step}: the particles fed cannot be told")
    return known


def mass_balance(run_dir: Path, cfg: DemConfig, t0_s: float, t1_s: float) -> dict:
    """The partition's ledger over [t0, t1] (between the dumps nearest inside it), particle
    by particle: every particle in the box at the start (dump a) or fed after it is in the
    box at the end (dump b) or has left by exactly one outlet.

    LIGGGHTS numbers the particles it inserts consecutively, so those fed between the
    dumps are the IDs above dump a's largest, up to dump b's largest (the newest particles
    are still falling from the feed); their count is checked against the insertions the
    LIGGGHTS log reports. A particle neither in dump b nor in an outlet log is lost
    (LIGGGHTS drops atoms that leave the box, ``thermo_modify lost ignore``); one in both is
    counted twice. Per size class the result is: the products of the window (left over the
    upper deck's end, over the lower deck's end, through the lower deck), the particles fed,
    and the feed against the configured one (in the whole fed count and per class against
    the configured class shares; insert/stream feeds in batches, so its rate differs from the
    configured one by its rounding, and a class's count scatters about its share by less
    than a binomial draw would)."""
    dumps = {step: path for step, path in dump_files(run_dir).items()
             if t0_s - 1e-9 <= step * cfg.dt_s <= t1_s + 1e-9}
    if len(dumps) < 2:
        raise ValueError(f"mass balance: fewer than two particle dumps between {t0_s} and "
                         f"{t1_s} s in {run_dir}")
    step_a, step_b = min(dumps), max(dumps)
    ta, tb = step_a * cfg.dt_s, step_b * cfg.dt_s
    da, db = read_dump(dumps[step_a]), read_dump(dumps[step_b])
    ids_a, ids_b = da["id"].astype(np.int64), db["id"].astype(np.int64)
    records = outlet_records(run_dir, cfg.dt_s)
    rec_ids = np.concatenate([r.ids for r in records.values()])
    if np.unique(rec_ids).size != rec_ids.size:
        raise ValueError(f"mass balance: a particle of {run_dir} is logged by two outlets")
    totals = inserted_totals(run_dir)
    fed_ids = np.arange(_largest_id(ids_a, totals, step_a, dumps[step_a]) + 1,
                        _largest_id(ids_b, totals, step_b, dumps[step_b]) + 1, dtype=np.int64)
    expected_ids = np.concatenate([ids_a, fed_ids])
    # left in the window: present at a or fed since, and no longer in the box at b
    left = {name: np.isin(ids, expected_ids) & ~np.isin(ids, ids_b)
            for name, (ids, _, _, _) in records.items()}
    left_ids = np.concatenate([records[n].ids[left[n]] for n in OUTLETS])
    lost_ids = expected_ids[~np.isin(expected_ids, ids_b) & ~np.isin(expected_ids, left_ids)]
    # a record from well before dump b of a particle that is in dump b: counted twice
    twice = 0
    for ids, _, t, _ in records.values():
        if t is not None:
            early = t < tb - _printed_time_resolution_s(tb)
            twice += int(np.isin(ids[early], ids_b).sum())
    n_inserted_log = _inserted_between(totals, step_a, step_b)
    fed_in_b = np.isin(ids_b, fed_ids)
    fed_left = {name: left[name] & np.isin(records[name].ids, fed_ids) for name in OUTLETS}
    span = tb - ta
    total_rate = cfg.particle_rate_per_s
    classes = []
    for c in cfg.size_classes:
        n_a = _count_class(2.0 * da["radius"], c.diameter_m)
        n_b = _count_class(2.0 * db["radius"], c.diameter_m)
        out = {name: _count_class(records[name].diameters_m[left[name]], c.diameter_m)
               for name in OUTLETS}
        fed = _count_class(2.0 * db["radius"][fed_in_b], c.diameter_m) + sum(
            _count_class(records[name].diameters_m[fed_left[name]], c.diameter_m) for name in OUTLETS)
        rate = cfg.class_particle_rate_per_s(c)
        share = rate / total_rate
        expected_of_fed = share * fed_ids.size
        classes.append(dict(
            diameter_mm=round(c.diameter_m * 1e3, 3), in_box_start=n_a, in_box_end=n_b,
            left_over_upper=out["upper"], left_over_lower=out["lower"],
            passed_lower=out["under"], fed_counted=fed, fed_configured=rate * span,
            relative_difference=fed / (rate * span) - 1.0,
            share_of_fed=fed / fed_ids.size if fed_ids.size else None,
            share_configured=share,
            binomial_sigmas_of_share=((fed - expected_of_fed)
                                      / math.sqrt(max(fed_ids.size * share * (1 - share), 1.0)))))
    classified = sum(cl["in_box_end"] for cl in classes)
    if classified != ids_b.size:
        raise ValueError(f"mass balance: {ids_b.size - classified} particles of dump "
                         f"{dumps[step_b]} belong to no configured size class "
                         f"{[c.diameter_m for c in cfg.size_classes]}")
    mass_counted = sum(cl["fed_counted"] * cfg.particle_mass_kg(cl["diameter_mm"] * 1e-3)
                       for cl in classes)
    mass_configured = cfg.mass_flow_kg_s * span
    return dict(
        from_s=ta, to_s=tb, classes=classes,
        particles_fed=int(fed_ids.size), particles_inserted_by_log=n_inserted_log,
        particles_configured=total_rate * span,
        particles_lost=int(lost_ids.size), particles_counted_twice=twice,
        feed_mass_counted_kg=mass_counted, feed_mass_configured_kg=mass_configured,
        feed_mass_relative_difference=mass_counted / mass_configured - 1.0,
        rule=("particle by particle (atom IDs): those in the box at the start or fed since "
              "(IDs above the start's largest) are in the box at the end or left by one "
              "outlet; fed = the new IDs, checked against the log's insertions; per class "
              "in_box_end - in_box_start + the three outlets = fed_counted; the feed against "
              "the configured rate and class shares"))
