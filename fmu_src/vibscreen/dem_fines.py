"""A DEM table of a coarser set-up completed by the fine classes its run left out: the
fines as a rule gives them (issue 27: the whole feed's family at the feeds its own runs
have not covered yet).

A fines record (JSON, ``format`` "vibscreen-fines-record") states, for the table it
completes, each fine class's feed into the slice and where it is at that feed: its ore on
each deck (kg, slice) with the centre of that ore (x_dem, y_dem), and its outflows over
the upper deck's end, over the lower deck's end and through the lower deck (kg/s), and that
ore's inertia about its centre (kg m^2). It is
written by the rule measured on the full-feed run (vibscreen.dem.fines_rule), which
records how.

``complete_table`` returns the table with the fines added:

- the force: the fines ride the decks at their centres, so on the table's own prescribed
  deck motion each deck's fines m push on the screen with what the run's deck frame
  applies to a sphere at rest on it (vibscreen.dem.input_deck.deck_frame_commands):
      F_dem = m (g_x + alpha (y - y_c), g_y - alpha (x - x_c)),
      M_dem = (x - x_c) F_y,dem - (y - y_c) F_x,dem - alpha I,
  g_x = -g sin(theta) - a_x, g_y = -g cos(theta) - a_y, about the moment reference (x_c, y_c),
  each sample the mean over its interval (three-point Gauss rule), converted to the model
  frame as the table's own columns. A rigid body's force depends on its mass distribution
  only through its centre; its moment also through its inertia about that centre, I (the
  Euler term -alpha I), which the record gives per deck;
- the holdup, the feed and the size classes: the table's plus the fines';
- the partition: the table's classes, and the fines' outflows (mass rates, which give the
  shares per class as counts do).
"""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np

from .dem_table import DemForceTable, TableError

__all__ = ["FINES_FORMAT", "read_fines_record", "complete_table", "carried_force_dem",
           "class_feed_kg_s"]

FINES_FORMAT = "vibscreen-fines-record"
DECKS = ("upper", "lower")
OUTFLOWS = ("left_over_upper_kg_s", "left_over_lower_kg_s", "passed_lower_kg_s")


def read_fines_record(path: str | Path) -> dict:
    """The record, checked: every number it needs, finite, with masses and flows >= 0."""
    path = Path(path)
    try:
        rec = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise TableError(f"{path}: fines record does not exist") from None
    except (ValueError, RecursionError) as exc:
        raise TableError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(rec, dict) or rec.get("format") != FINES_FORMAT:
        raise TableError(f"{path}: format is not {FINES_FORMAT!r}")
    classes = rec.get("classes")
    if not (isinstance(classes, list) and classes):
        raise TableError(f"{path}: 'classes' must list the fine classes")
    for c in classes:
        where = f"{path}: class {c.get('diameter_mm')!r}"
        _number(c, "diameter_mm", where, positive=True)
        _number(c, "feed_kg_s", where)
        for k in OUTFLOWS:
            _number(c, k, where)
        for deck in DECKS:
            d = c.get("decks", {}).get(deck)
            if not isinstance(d, dict):
                raise TableError(f"{where}: no decks.{deck} (its ore and centre there)")
            _number(d, "holdup_kg", f"{where} decks.{deck}")
            _number(d, "inertia_kg_m2", f"{where} decks.{deck}")
            centre = d.get("centre_dem_m")
            if not (isinstance(centre, list) and len(centre) == 2
                    and all(isinstance(v, (int, float)) and math.isfinite(v) for v in centre)):
                raise TableError(f"{where} decks.{deck}: centre_dem_m = {centre!r}; expected "
                                 "[x_dem, y_dem] in metres")
        out = sum(c[k] for k in OUTFLOWS)
        if not math.isclose(out, c["feed_kg_s"], rel_tol=1e-6, abs_tol=1e-12):
            raise TableError(f"{where}: its outflows sum to {out!r} kg/s, its feed is "
                             f"{c['feed_kg_s']!r} kg/s; a steady record conserves the class")
    rec["source"] = str(path)
    return rec


def _number(d: dict, key: str, where: str, positive: bool = False) -> float:
    v = d.get(key)
    if not (isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 if positive else v >= 0)):
        raise TableError(f"{where}: {key} = {v!r}; expected a finite number "
                         f"{'> 0' if positive else '>= 0'}")
    return float(v)


def class_feed_kg_s(meta: dict, diameter_mm: float) -> float:
    """A size class's feed into a table's slice (kg/s): the run's whole feed (all of Table 1's
    classes, the simulated ones and those it left out) in the classes' mass shares."""
    feed = meta["run"]["config_values"]["feed"]
    shares = dict(zip((float(d) for d in feed["diameters_mm"]),
                      (float(p) for p in feed["mass_percent"])))
    return float(feed["mass_flow_t_per_h"]) / 3.6 * shares[float(diameter_mm)] / sum(
        shares.values())


def carried_force_dem(meta: dict, t_run_s: np.ndarray, mass_kg: float, x_m: float,
                      y_m: float, interval_s: float, inertia_kg_m2: float = 0.0,
                      g: float = 9.81) -> np.ndarray:
    """(n, 3) force of a mass riding the decks with its centre at (x_m, y_m) and its
    inertia about that centre inertia_kg_m2 on the table's deck motion, DEM frame, slice:
    the mean over each interval of length interval_s centred at t_run_s (the run's
    clock)."""
    motion = meta["deck_motion"]
    omega = 2.0 * math.pi * float(meta["excitation"]["frequency_hz"])
    ref = meta["frames"]["moment_reference"]
    xc, yc = float(ref["x_dem_m"]), float(ref["y_dem_m"])
    t = np.asarray(t_run_s, dtype=float)
    out = np.zeros((t.size, 3))
    # three-point Gauss-Legendre over each interval: exact for the interval mean of a
    # harmonic to (k Omega h)^6 / 2e4, below 1e-9 at 64 samples a period
    nodes = (-math.sqrt(0.6), 0.0, math.sqrt(0.6))
    weights = (5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0)
    for node, w in zip(nodes, weights):
        tt = t + 0.5 * interval_s * node
        theta = np.zeros_like(tt)
        acx = np.zeros_like(tt)
        acy = np.zeros_like(tt)
        alpha = np.zeros_like(tt)
        for h in motion["harmonics"]:
            k = float(h["order"]) * omega
            ct = np.cos(k * tt + math.radians(h["theta_phase_deg"]))
            theta += h["theta_amplitude_rad"] * ct
            alpha -= k * k * h["theta_amplitude_rad"] * ct
            acx -= k * k * h["x_amplitude_m"] * np.cos(k * tt + math.radians(h["x_phase_deg"]))
            acy -= k * k * h["y_amplitude_m"] * np.cos(k * tt + math.radians(h["y_phase_deg"]))
        gx = -g * np.sin(theta) - acx
        gy = -g * np.cos(theta) - acy
        fx = mass_kg * (gx + alpha * (y_m - yc))
        fy = mass_kg * (gy - alpha * (x_m - xc))
        out[:, 0] += w * fx
        out[:, 1] += w * fy
        out[:, 2] += w * ((x_m - xc) * fy - (y_m - yc) * fx - alpha * inertia_kg_m2)
    return out


def outside_calibration(record: dict) -> dict:
    """{"<d> mm <deck>": (share held, share passing)} of each class where the rule's law was
    extrapolated beyond the loads it was fitted over (vibscreen.dem.fines_rule), for the
    classes and decks where either share is above 0."""
    out = {}
    for c in record["classes"]:
        for deck in DECKS:
            d = c["decks"][deck]
            shares = (float(d.get("outside_calibration_share", 0.0)),
                      float(d.get("outside_calibration_passage_share", 0.0)))
            if max(shares) > 0.0:
                out[f"{c['diameter_mm']:g} mm {deck}"] = shares
    return out


def describe_outside(shares: dict) -> str:
    """outside_calibration's shares as the log says them ('' for none)."""
    def pct(v):
        return "0 %" if v == 0.0 else "<1 %" if v < 0.01 else f"{100 * v:.0f} %"
    return ", ".join(f"{k} deck {pct(held)} held, {pct(passing)} of its passage"
                     for k, (held, passing) in shares.items())


def fines_rule_note(table: DemForceTable) -> str | None:
    """What a completed table's log says of its fines: that they are the rule's, and where
    its law is extrapolated. None for a table that is not completed."""
    done = table.metadata.get("completed_by_fines")
    if done is None:
        return None
    text = (f"the DEM table {table.source}: its "
            f"{', '.join(f'{d:g}' for d in done.get('fine_classes_mm', []))} mm classes "
            f"({done['fines_on_decks_kg']:.3g} kg on the slice's decks) are not simulated but "
            "given by the fines' rule measured on the whole feed's run")
    said = describe_outside(done.get("outside_calibration") or {})
    if said:
        text += ("; where the rule's law is extrapolated beyond the loads it was fitted "
                 "over: " + said)
    return text


def complete_table(base: DemForceTable, record: dict) -> DemForceTable:
    """The base table with the record's fine classes added (the module's docstring)."""
    meta = copy.deepcopy(base.metadata)
    src = record.get("source", "<fines record>")
    sim = [float(d) for d in meta["run"]["size_classes_mm"]]
    fine = [float(c["diameter_mm"]) for c in record["classes"]]
    clash = sorted(set(sim) & set(fine))
    if clash:
        raise TableError(f"{src}: classes {clash} mm are simulated by {base.source} already")
    feed = meta["run"]["config_values"]["feed"]
    shares = dict(zip((float(d) for d in feed["diameters_mm"]), feed["mass_percent"]))
    missing = [d for d in fine if d not in shares]
    if missing:
        raise TableError(f"{src}: classes {missing} mm are not in {base.source}'s feed "
                         f"{sorted(shares)}")
    # the record's feed of each class is the run's feed in Table 1's shares
    for c in record["classes"]:
        want = class_feed_kg_s(meta, float(c["diameter_mm"]))
        if not math.isclose(c["feed_kg_s"], want, rel_tol=1e-6):
            raise TableError(f"{src}: class {c['diameter_mm']} mm fed at {c['feed_kg_s']!r} "
                             f"kg/s; {base.source}'s feed gives it {want!r} kg/s")
    scale = float(meta["dem_scale"])
    t_s = base.sample_times()
    t_run = float(meta["loop"]["start_in_run_s"]) + t_s
    dem = np.zeros((t_s.size, 3))
    fines_kg = 0.0
    for c in record["classes"]:
        for deck in DECKS:
            d = c["decks"][deck]
            if d["holdup_kg"] > 0.0:
                x, y = d["centre_dem_m"]
                dem += carried_force_dem(meta, t_run, d["holdup_kg"], x, y,
                                         base.sample_interval_s, d["inertia_kg_m2"])
                fines_kg += d["holdup_kg"]
    samples = base.samples()
    fx = samples[:, 0] - scale * dem[:, 0]
    fy = samples[:, 1] + scale * dem[:, 1]
    m = samples[:, 2] - scale * dem[:, 2]
    meta["loop"]["mean_ore_mass_kg"] = float(meta["loop"]["mean_ore_mass_kg"]) + fines_kg
    meta["run"]["feed_kg_s"] = float(meta["run"]["feed_kg_s"]) + sum(
        c["feed_kg_s"] for c in record["classes"])
    meta["run"]["size_classes_mm"] = sim + fine
    feed["min_diameter_mm"] = min(sim + fine)
    classes = meta["partition"]["mass_balance"]["classes"]
    for c in record["classes"]:
        classes.append(dict(diameter_mm=float(c["diameter_mm"]),
                            left_over_upper=c["left_over_upper_kg_s"],
                            left_over_lower=c["left_over_lower_kg_s"],
                            passed_lower=c["passed_lower_kg_s"],
                            basis="the fines record's mass rates (kg/s), not counts"))
    meta["completed_by_fines"] = dict(
        record=src, base_table=str(base.source), rule=record.get("rule"),
        fine_classes_mm=fine, fines_on_decks_kg=fines_kg,
        outside_calibration=outside_calibration(record),
        force=("the fines ride the decks at their centres on the table's deck motion "
               "(vibscreen.dem_fines)"))
    meta["name"] = f"{meta.get('name', base.source)} + fines"
    return DemForceTable(t_s, fx, fy, m, meta, source=f"{base.source} + {src}")
