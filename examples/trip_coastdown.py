"""A loaded start, run and trip in Case 2: the ore's regimes as the FMU's defaults give them.

    python examples/trip_coastdown.py [--trip 15] [--stop 30] [--png docs/trip_coastdown.png]

The plant example's motor (examples/plant/ExciterMotor.py) starts the screen direct on
line at t = 0 with its decks loaded (the production feed's steady holdup, held at rest);
the feed runs until the motor and the feeder trip together at --trip; the shafts coast
to rest. Two screens side by side, both Case 2 on the default family:

- ``regimes``: the FMU's defaults: the ore as the decks' throw says (docs/fmu.md,
  "Regimes": riding the decks as mass at a standstill and low speeds, the DEM tables at
  the runs' speed, the measured law between);
- ``tables``: ``ore_regimes`` false: the tables' force whatever the speed (the FMU before);
- ``bed``: Case 1 with the whole ore of the production feed (the simulated classes' steady
  holdup and the unsimulated classes carried with them) as mass moving with the screen, at
  the DEM bed's position and radius of gyration: what the screen does if the ore never
  leaves the decks (it does not drain: Case 1's ore is fixed).

Prints, per phase (at rest, run-up, at speed, coast-down), the largest peak-to-peak over
any 0.5 s of the support force at A and of A.y (the dynamic part, whatever static load
the ore adds), the ore's regime and throw, and the ore on the decks at the end; writes
the chart.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples" / "plant"))

FEED_KG_S = 12.0 * 78.231 / 3.6


def bed_as_mass() -> dict:
    """Case 1's ore parameters for the whole ore on the decks at the production feed."""
    sys.path.insert(0, str(ROOT / "fmu_src"))
    from vibscreen.dem_catalogue import load_family
    family = load_family("production_19mm", 12.0)
    ore = family.reference.table.case1_ore()
    total = float(family.reference_holdup_kg) / family.simulated_share
    return dict(ore_mode=1, M_ore=total, I_ore=ore.I_ore * total / ore.M_ore,
                a_ore=ore.a_ore, h_ore=ore.h_ore)


SCREENS = {"regimes": {}, "tables": {"ore_regimes": False}, "bed": bed_as_mass()}
RECORD = ("A.F_y", "A.y", "F_load_y", "ore_regime", "throw_number_feed", "ore_holdup",
          "oversize_rate")


def run(trip_s=15.0, stop_s=30.0, step_s=1e-3, fmu_dir=ROOT / "dist", rest_s=1.0):
    from build_plant import build_plant
    from master import Fmu, System
    fmus = build_plant(Path(fmu_dir))
    common = dict(exciter=1, start_steady=True)
    system = System(
        fmus={"motor": Fmu(fmus["ExciterMotor"], "motor", dict(switched_on=False)),
              **{name: Fmu(fmus["VibratingScreen"], name, {**common, **extra})
                 for name, extra in SCREENS.items()}},
        connections=[("motor.speed", f"{name}.exciter_speed") for name in SCREENS])

    def events(t, sys_):
        # the motor starts after rest_s at rest; motor and feeder trip together
        sys_.fmus["motor"].set("switched_on", rest_s - 1e-12 <= t < trip_s - 1e-12)
        feed = FEED_KG_S if t < trip_s - 1e-12 else 0.0
        for name in SCREENS:
            sys_.fmus[name].set("feed_rate", feed)

    record = ["motor.speed"] + [f"{s}.{q}" for s in SCREENS for q in RECORD]
    try:
        res = system.run(stop_s, step_s, record, before_step=events)
    finally:
        system.close()
    return res


def largest_swing(t, x, sel, span_s=0.5):
    """The largest peak-to-peak of x over any span_s of the selected times: the dynamic
    part of a support force or motion, whatever static load the ore adds under it."""
    ts, xs = t[sel], x[sel]
    if ts.size == 0:
        return 0.0
    edges = np.arange(ts[0], ts[-1] + span_s, span_s / 2.0)
    out = 0.0
    for a in edges:
        w = (ts >= a) & (ts < a + span_s)
        if w.any():
            out = max(out, float(np.ptp(xs[w])))
    return out


def summarise(res, trip_s, rest_s=1.0, echo=print):
    t = res["time"]
    f_hz = res["motor.speed"] / (2.0 * math.pi)
    up = t[np.argmax(f_hz >= 0.99 * f_hz[t < trip_s].max())]
    phases = {"at rest": t < rest_s, "run-up": (t >= rest_s) & (t <= up),
              "at speed": (t > up) & (t <= trip_s), "coast-down": t > trip_s}
    out = {}
    echo(f"{'phase':12s} {'screen':8s} {'A.F_y pp kN':>11s} {'A.y pp mm':>10s} "
         f"{'regimes seen':>14s} {'throw max':>9s}   (largest peak-to-peak over 0.5 s)")
    for label, sel in phases.items():
        for name in SCREENS:
            fa = largest_swing(t, res[f"{name}.A.F_y"], sel)
            ya = largest_swing(t, res[f"{name}.A.y"], sel)
            regimes = sorted({int(r) for r in res[f"{name}.ore_regime"][sel]})
            throw = float(res[f"{name}.throw_number_feed"][sel].max())
            out[(label, name)] = dict(A_F_y_pp_N=fa, A_y_pp_m=ya, regimes=regimes,
                                      throw_max=throw)
            echo(f"{label:12s} {name:8s} {fa / 1e3:11.2f} {ya * 1e3:10.3f} "
                 f"{str(regimes):>14s} {throw:9.2f}")
    for name in ("regimes", "tables"):
        echo(f"{name}: ore on the decks at the end {res[f'{name}.ore_holdup'][-1]:.0f} kg "
             f"(at the trip {np.interp(trip_s, t, res[f'{name}.ore_holdup']):.0f} kg)")
    return out


def plot(res, trip_s, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = res["time"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, res["motor.speed"] / (2 * math.pi), "k-", label="exciter speed (Hz)")
    ax[0].plot(t, res["regimes.throw_number_feed"], "g-", label="throw number, feed end")
    ax[0].plot(t, res["regimes.ore_regime"], "m-", label="ore_regime (0 rest ... 3 DEM)")
    ax[0].legend(fontsize=8)
    for name, style in (("regimes", "g-"), ("tables", "r:"), ("bed", "b--")):
        ax[1].plot(t, res[f"{name}.A.F_y"] / 1e3, style, lw=0.6, label=name)
        ax[2].plot(t, res[f"{name}.F_load_y"] / 1e3, style, lw=0.6, label=name)
        if name != "bed":                        # Case 1's ore is fixed, not a holdup
            ax[3].plot(t, res[f"{name}.ore_holdup"] / 1e3, style, label=name)
    ax[1].set_ylabel("A.F_y (kN)")
    ax[2].set_ylabel("F_load_y (kN)")
    ax[3].set_ylabel("ore on the decks (t)")
    ax[3].set_xlabel("time (s)")
    for a in ax[1:]:
        a.axvline(trip_s, color="0.6", lw=0.8, ls=":")
        a.legend(fontsize=8)
    fig.suptitle("A loaded start, run and trip in Case 2: with the ore's regimes and without",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trip", type=float, default=15.0)
    p.add_argument("--stop", type=float, default=30.0)
    p.add_argument("--png", type=Path, default=ROOT / "docs" / "trip_coastdown.png")
    a = p.parse_args(argv)
    res = run(a.trip, a.stop)
    summarise(res, a.trip)
    plot(res, a.trip, a.png)
    print(f"chart: {a.png}")


if __name__ == "__main__":
    main()
