"""The regime law of a family (vibscreen.bed_regime) from a transient DEM run's record.

    python -m vibscreen.dem.regime_fit RECORD_DIR OUT.json [--bin 0.25] [--judge LAW.json]

RECORD_DIR is what ``python -m vibscreen.dem.transient RUN RECORD_DIR --family NAME``
wrote. Per window with a first harmonic, at the throw number the FMU reads at the
window's exciter speed (bed_regime.steady_throw_numbers on the screen as the family's
runs moved it: empty, carrying its unsimulated classes at the reference holdup):

- p and w from the complex first harmonic of F_y: the DEM's = p x the family's + (1 - w) x
  the bed's as mass (two real equations, two unknowns), all three at the DEM's own ore
  on the decks and exciter phase;
- tau = the DEM's drain rate over the family's outflow law at that holdup, where the feed
  had stopped.

A family with steady runs at other speeds (families.toml speed_tables) gives the force at
their throws itself (dem_replay.DemTableFamily: placed between them by the throw): p and
w are then fitted against that force (below the slowest run, its own), and from the
slowest run's throw on w = p = 1. There tau is the speed runs' own: the feed each ran at
over the family's outflow law at the holdup it held (exact at each run), and between two
runs the free-flight theory's transport speed (vibscreen.dem.transport, on the decks'
steady motion at each speed) scaled to meet both (``transport_between``).

The windows are binned by throw (``--bin`` wide) and each bin's medians are the law's
nodes; at and below lift-off (throw 1) w and p are 0 (the bed cannot leave the decks: a
window's fit there is noise), tau stays measured; w and tau are made non-decreasing with the throw (a bed that rides more at a higher
throw is noise); the law runs from 0 at rest (throw 0) to 1 at the family's own throw
(its runs' speed). The JSON
records every window's numbers beside the law, and how the models compare: the relative
error of the first harmonic of Case 2 as the FMU had it (the tables whatever the throw),
of the bed as mass, and of the law.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..files import write_json_atomically

__all__ = ["fit", "main", "LIFT_OFF_THROW"]

# the throw number at which a bed on a deck in harmonic motion first leaves it
LIFT_OFF_THROW = 1.0


def _rows(record: Path) -> list[dict]:
    with open(record / "windows.csv", newline="") as fh:
        return [{k: (float(v) if v != "" else None) for k, v in r.items()}
                for r in csv.DictReader(fh)]


def _complex(r, name):
    a, ph = r[f"{name}_Fy_1X_N"], r[f"{name}_Fy_1X_deg"]
    return None if a is None else a * np.exp(1j * math.radians(ph))


def fmu_throw(family, screen, speed_rad_s: float, deck_c: float, deck_d: float):
    """(feed, discharge) throw numbers the FMU reads at this speed (its exciter 1 with the
    unbalance of F at the screen's f)."""
    from ..bed_regime import deck_end_positions, steady_throw_numbers
    from ..interface import carried_ore
    from ..model import ScreenModel
    # the screen the FMU reads the throw off (vibscreen.simulation): the empty screen
    # carrying the unsimulated classes of the family's reference holdup
    carried = carried_ore(family, screen)
    share = family.simulated_share
    model = ScreenModel(screen, None if carried is None else carried.shape.with_mass(
        (1.0 - share) / share * float(family.reference_holdup_kg)))
    force = screen.unbalance_kg_m * speed_rad_s ** 2
    return steady_throw_numbers(model, force, speed_rad_s,
                                deck_end_positions(screen, deck_c, deck_d))


def fit(record: Path, bin_width: float = 0.25, judged=None) -> dict:
    """The law the record's windows give, and per window how each model's first harmonic
    compares with the DEM's: the law's is that of ``judged`` (a RegimeLaw: another run's,
    to test it on this one) where given, else of the fitted law."""
    from ..dem_catalogue import load_family
    from ..products import FamilyHoldup
    from ..bed_regime import speed_shares
    meta = json.loads((record / "metadata.json").read_text())
    # the family without its law: the law is what this fits (and may be the one to replace)
    family = load_family(meta["family"], float(meta["dem_scale"]), with_law=False)
    screen, deck = family.reference.table.screen()
    holdup = FamilyHoldup(family)
    stop = meta.get("feed_stop_s")
    # the family's own throw: the FMU's at the runs' speed
    run_throws = fmu_throw(family, screen, screen.omega, deck.c, deck.d)
    dem_from = 0.5 * (run_throws[0] + run_throws[1])
    speeds = family.speed_members
    speed_throws = [float(np.mean(fmu_throw(family, screen, 2 * math.pi * r.table.frequency_hz,
                                            deck.c, deck.d))) for r in speeds]
    speed_1x = [_table_first_harmonic(r) for r in speeds]
    windows = []
    for r in _rows(record):
        dem, fam, bed = (_complex(r, n) for n in ("dem", "table", "bed"))
        throws = fmu_throw(family, screen, 2 * math.pi * r["exciter_hz"], deck.c, deck.d)
        throw = 0.5 * (throws[0] + throws[1])
        case2 = fam
        if speeds and fam is not None:
            # the force the family gives at this throw: its runs' at other speeds take
            # their share (at the window's ore, scaled through zero as the family does)
            lam = speed_shares(throw, speed_throws, dem_from)
            fam = (1.0 - sum(lam)) * fam + sum(
                x * r["ore_kg"] / m.holdup_kg * z for x, m, z in zip(lam, speeds, speed_1x))
        row = dict(t_start_s=r["t_start_s"], t_end_s=r["t_end_s"], exciter_hz=r["exciter_hz"],
                   throw=throw, throw_feed=throws[0], throw_discharge=throws[1],
                   ore_kg=r["ore_kg"], dem_Fy_mean_N=r["dem_Fy_mean_N"])
        if dem is not None:
            A = np.array([[fam.real, bed.real], [fam.imag, bed.imag]])
            p, rides = np.linalg.solve(A, [dem.real, dem.imag])
            row.update(pulsation=float(p), coupling=float(1.0 - rides), dem_1X=dem,
                       table_1X=fam, case2_1X=case2, bed_1X=bed)
        if stop is not None and r["t_start_s"] >= stop and r["ore_kg"] > 0:
            law = holdup.outflow_kg_s(r["ore_kg"])
            row["transport"] = float(-r["ore_rate_kg_s"] / law) if law > 0 else None
        windows.append(row)
    fitted = [w for w in windows if "pulsation" in w and w["t_start_s"] >= (stop or 0.0)]
    # from the slowest speed run's throw on, the runs are the data
    data_from = speed_throws[0] if speeds else dem_from
    inner = [w for w in fitted if 0.0 < w["throw"] < data_from]
    lowest = min(w["throw"] for w in inner)
    edges = np.arange(lowest, dem_from + bin_width, bin_width)
    nodes = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = [w for w in inner if lo <= w["throw"] < hi]
        if not sel:
            continue
        taus = [w["transport"] for w in sel if w.get("transport") is not None]
        nodes.append((float(np.median([w["throw"] for w in sel])),
                      float(np.clip(np.median([w["coupling"] for w in sel]), 0.0, 1.0)),
                      float(np.clip(np.median([w["pulsation"] for w in sel]), 0.0, 3.0)),
                      float(np.clip(np.median(taus), 0.0, 1.0)) if taus else None))
    # Below lift-off (throw 1: the decks never pull away faster than g cos(beta)) the bed
    # cannot leave them: it rides as mass whatever a window's fit says, its w and p there
    # are the fit's noise (the windows keep them); tau stays measured (a riding bed slides).
    # A node at lift-off itself, so that the law rides all the way up to it.
    if not any(n[0] == LIFT_OFF_THROW for n in nodes):
        nodes.append((LIFT_OFF_THROW, 0.0, 0.0, None))
        nodes.sort(key=lambda n: n[0])
    nodes = [(t, 0.0, 0.0, tau) if t <= LIFT_OFF_THROW else (t, w, p, tau)
             for t, w, p, tau in nodes]
    # at rest nothing moves the ore (the first node, throw 0); at the runs' throw the
    # tables hold (the last); with speed runs, the runs' own from the slowest one's throw
    top, speed_runs = ([(dem_from, 1.0)], []) if not speeds else transport_between(
        family, screen, deck, speed_throws, dem_from)
    throws = [0.0] + [n[0] for n in nodes] + [t for t, _ in top]
    coupling = np.maximum.accumulate([0.0] + [n[1] for n in nodes] + [1.0] * len(top))
    pulsation = [0.0] + [n[2] for n in nodes] + [1.0] * len(top)
    # below the slowest run no more than it conveys (a transient's drain is no steady flow)
    tau_nodes = [0.0] + [None if n[3] is None else min(n[3], top[0][1]) for n in nodes] + [
        v for _, v in top]
    known = [(t, v) for t, v in zip(throws, tau_nodes) if v is not None]
    transport = np.maximum.accumulate(np.interp(throws, *zip(*known)))
    transport[-len(top):] = [v for _, v in top]
    from ..bed_regime import RegimeLaw
    law = RegimeLaw(tuple(throws), tuple(float(v) for v in coupling), tuple(pulsation),
                    tuple(float(v) for v in transport), str(record),
                    tuple(Path(r.table.source).name for r in speeds))
    # how each model's first harmonic compares with the DEM's, per window
    judged = law if judged is None else judged
    for w in windows:
        if "dem_1X" not in w:
            continue
        c, p, _ = judged.at(w["throw"])
        new = p * w["table_1X"] + (1.0 - c) * w["bed_1X"]
        d = abs(w["dem_1X"])
        w.update(err_case2=float(abs(w["case2_1X"] - w["dem_1X"]) / d),
                 err_bed=float(abs(w["bed_1X"] - w["dem_1X"]) / d),
                 err_law=float(abs(new - w["dem_1X"]) / d),
                 dem_1X_N=float(d), dem_1X_deg=float(math.degrees(np.angle(w["dem_1X"]))))
        for k in ("dem_1X", "table_1X", "case2_1X", "bed_1X"):
            del w[k]
    return dict(format="vibscreen-regime-law", format_version=1, family=meta["family"],
                record=str(record), bin_width=bin_width,
                **law.to_dict(), riding_below=law.riding_below, dem_from=law.dem_from,
                speed_runs=speed_runs,
                errors_of_law=judged.source, windows=windows)


def _table_first_harmonic(replay) -> complex:
    """The first harmonic of a table's F_y against the exciter phase (full machine), as a
    record's windows take it: 2 mean((F_y - mean) e^{-i phase}) over one turn."""
    phase = np.linspace(0.0, 2.0 * math.pi, 4096, endpoint=False)
    fy = replay.force(phase)[:, 1]
    return complex(2.0 * np.mean((fy - fy.mean()) * np.exp(-1j * phase)))


# speeds between two runs at which the theory places the transport (besides the runs')
THEORY_POINTS = 3


def transport_between(family, screen, deck, speed_throws, dem_from) -> tuple[list, list]:
    """[(throw, tau)] from the slowest speed run's throw to the family's, and per run what
    the theory and the run say of its transport (a dict each): at each run the
    share of the family's outflow law it conveyed (its feed over the law at its holdup;
    1 at the family's own), between two runs the free-flight theory's transport speed v
    (vibscreen.dem.transport: the decks' steady 1X motion at that speed, the screen
    carrying the reference bed) times a factor linear in the throw that makes tau meet
    both runs: tau = v / v_run x (tau_run at each end)."""
    from ..loading import loaded_screen
    from ..model import ScreenModel
    from ..products import FamilyHoldup
    from .motion import steady_harmonic
    from .transport import DeckMotion, transport_speed
    table = family.reference.table
    body = ScreenModel(loaded_screen(screen, table.case1_ore()))
    slope = float(screen.beta)
    mu = float(table.metadata["run"]["config_values"]["materials"]["friction_pw"])
    law = FamilyHoldup(family)

    def speed_of(f_hz):
        om = 2.0 * math.pi * f_hz
        h = steady_harmonic(body, screen.unbalance_kg_m * om * om, om)
        return transport_speed(DeckMotion(f_hz, (h,), slope), mu, "stick")
    runs = [(t, r.table.frequency_hz, min(1.0, r.feed_kg_s / law.outflow_kg_s(r.holdup_kg)))
            for t, r in zip(speed_throws, family.speed_members)]
    runs.append((dem_from, float(table.frequency_hz), 1.0))
    # the theory at each run's speed, once (a second or so each)
    v_run = {f: speed_of(f) for _, f, _ in runs}
    v_family = v_run[float(table.frequency_hz)]
    said = [dict(table=Path(r.table.source).name, frequency_hz=float(r.table.frequency_hz),
                 throw=t, holdup_kg=r.holdup_kg, feed_kg_s=r.feed_kg_s, transport=tau,
                 family_steady_holdup_kg=law.steady_mass_kg(r.feed_kg_s),
                 theory_speed_m_s=v_run[f], theory_family_speed_m_s=v_family,
                 theory_transport=v_run[f] / v_family)
            for (t, f, tau), r in zip(runs, family.speed_members)]
    out = []
    for (t_a, f_a, tau_a), (t_b, f_b, tau_b) in zip(runs, runs[1:]):
        v_a, v_b = v_run[f_a], v_run[f_b]
        out.append((t_a, tau_a))
        for k in range(1, THEORY_POINTS + 1):
            f = f_a + (f_b - f_a) * k / (THEORY_POINTS + 1)
            t = float(np.mean(fmu_throw(family, screen, 2.0 * math.pi * f, deck.c, deck.d)))
            u = (t - t_a) / (t_b - t_a)
            v = speed_of(f)
            out.append((t, min(1.0, (1.0 - u) * tau_a * v / v_a + u * tau_b * v / v_b)))
    out.append((dem_from, 1.0))
    return out, said


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m vibscreen.dem.regime_fit",
                                description=__doc__.splitlines()[0])
    p.add_argument("record", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--bin", type=float, default=0.25)
    p.add_argument("--judge", type=Path, default=None, metavar="LAW.json",
                   help="the windows' law errors of this law (another run's) instead of "
                        "the fitted one")
    a = p.parse_args(argv)
    try:
        from ..bed_regime import RegimeLaw
        out = fit(a.record, a.bin, None if a.judge is None else RegimeLaw.from_file(a.judge))
    except (OSError, ValueError, KeyError) as e:
        print(f"regime_fit: {e}", file=sys.stderr)
        return 2
    out["record"] = str(Path(out["record"]).resolve().relative_to(a.out.resolve().parent)) \
        if a.out.resolve().parent in Path(out["record"]).resolve().parents else out["record"]
    write_json_atomically(a.out, out, indent=1)
    print(f"{a.out}: law of {len(out['throw_numbers'])} nodes from throw "
          f"{out['riding_below']:.3f} to {out['dem_from']:.3f}")
    for w in out["windows"]:
        if "err_law" in w:
            print(f"  {w['t_start_s']:7.2f} s {w['exciter_hz']:5.2f} Hz throw {w['throw']:.2f}: "
                  f"w {w['coupling']:+.2f} p {w['pulsation']:+.2f} tau "
                  f"{w.get('transport') if w.get('transport') is None else round(w['transport'], 2)}"
                  f" | 1X error case 2 {w['err_case2']:.1%}, bed {w['err_bed']:.1%}, law "
                  f"{w['err_law']:.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
