"""A variable-speed drive on the default Case 2: the exciter slowed from 15.75 to 13.125 Hz
at the production feed, through the FMU with fmpy.

    python examples/speed_change.py [--quick] [--fmu PATH] [--png docs/speed_change.png]

VibratingScreen.fmu at its defaults (Case 2 on the default family, the ore's regimes on)
with ``exciter`` 1: the unbalance m_e = F / (2 pi f)^2 turns at the input exciter_speed,
its force falling with the speed squared. The drive holds 15.75 Hz for 20 s, ramps to
13.125 Hz over 5 s (a VFD's ramp) and holds it; the feed stays at the production run's
938.8 t/h. At 13.125 Hz the decks' throw falls from 4.0 to about 2.8 (the mean of the
feed and discharge ends): the default family's steady run at that speed
(dem_tables/production_19mm_13hz) gives the ore's force there, and between the two
speeds the force is placed between the runs by the throw (docs/fmu.md, "Runs at other
speeds"), so the log says nothing: the drive stays within the speeds the runs cover. The
holdup grows toward that run's 5 499 kg at the transport it measured (94 % of the full
speed's at the same holdup). The FMU starts at
rest (exciter 1 takes its speed as an input), so the drive holds 15.75 Hz for 20 s, the
start's transient through the support modes decaying in about 10 s, before the ramp.

Prints per phase the strokes, the dynamic support force at A, the throw, the ore's regime,
the ore on the decks and the products, and the FMU's warnings with their times; writes the
chart. --quick shortens the hold (the test uses it).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FEED_KG_S = 12.0 * 78.231 / 3.6           # the production feed, t/h -> kg/s
F_FULL_HZ, F_SLOW_HZ = 15.75, 13.125
RECORD = ["stroke_A", "stroke_B", "stroke_angle_A", "A.F_y", "throw_number_feed",
          "throw_number_discharge", "ore_regime", "ore_holdup", "oversize_rate",
          "middlings_rate", "F_load_y"]


# the FMU starts at rest under exciter 1 (its speed is an input): the start's transient
# through the support modes has decayed by about 10 s
HOLD_S, RAMP_S = 20.0, 5.0


def speed_input(stop_s: float, hold_s=HOLD_S, ramp_s=RAMP_S, slow_hz=F_SLOW_HZ):
    w = lambda f: 2.0 * math.pi * f  # noqa: E731
    pts = [(0.0, w(F_FULL_HZ)), (hold_s, w(F_FULL_HZ)), (hold_s + ramp_s, w(slow_hz)),
           (stop_s, w(slow_hz))]
    return np.array(pts, dtype=[("time", float), ("exciter_speed", float)])


def run(fmu_path: Path, stop_s: float, slow_hz: float = F_SLOW_HZ) -> tuple[dict, list]:
    from fmpy import simulate_fmu
    said = []

    def logger(component, instance, status, category, message):
        if status >= 1:                              # fmi2Warning and worse
            said.append(message.decode(errors="replace"))
    res = simulate_fmu(str(fmu_path), stop_time=stop_s, output_interval=1e-3,
                       start_values={"exciter": 1, "feed_rate": FEED_KG_S},
                       input=speed_input(stop_s, slow_hz=slow_hz), output=RECORD,
                       debug_logging=True,
                       logger=logger)
    return {n: res[n] for n in ("time", *RECORD)}, said


def summarise(res: dict, stop_s: float, echo=print) -> dict:
    t = res["time"]
    phases = {"15.75 Hz": (HOLD_S - 2.0, HOLD_S), "13.125 Hz, settled": (stop_s - 2.0, stop_s)}
    out = {}
    echo(f"{'phase':20s} {'stroke A/B mm':>14s} {'angle':>6s} {'A.F_y pp kN':>11s} "
         f"{'throw f/d':>10s} {'regime':>6s} {'ore kg':>7s} {'over/mid t/h':>13s}")
    for label, (a, b) in phases.items():
        sel = (t > a) & (t <= b)
        row = dict(stroke_A_mm=1e3 * float(res["stroke_A"][sel][-1]),
                   stroke_B_mm=1e3 * float(res["stroke_B"][sel][-1]),
                   stroke_angle_A_deg=float(res["stroke_angle_A"][sel][-1]),
                   A_F_y_pp_kN=float(np.ptp(res["A.F_y"][sel])) / 1e3,
                   throw_feed=float(res["throw_number_feed"][sel][-1]),
                   throw_discharge=float(res["throw_number_discharge"][sel][-1]),
                   regime=int(res["ore_regime"][sel][-1]),
                   ore_kg=float(res["ore_holdup"][sel][-1]),
                   oversize_t_h=3.6 * float(res["oversize_rate"][sel][-1]),
                   middlings_t_h=3.6 * float(res["middlings_rate"][sel][-1]))
        out[label] = row
        echo(f"{label:20s} {row['stroke_A_mm']:6.2f}/{row['stroke_B_mm']:6.2f} "
             f"{row['stroke_angle_A_deg']:6.1f} {row['A_F_y_pp_kN']:11.1f} "
             f"{row['throw_feed']:4.2f}/{row['throw_discharge']:4.2f} {row['regime']:6d} "
             f"{row['ore_kg']:7.0f} {row['oversize_t_h']:6.1f}/{row['middlings_t_h']:5.1f}")
    return out


def plot(res: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = res["time"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, res["throw_number_feed"], "g-", label="throw number, feed end")
    ax[0].plot(t, res["throw_number_discharge"], "b-", label="throw number, discharge end")
    ax[0].plot(t, res["ore_regime"], "m-", label="ore_regime (3 DEM tables, 2 between)")
    ax[0].legend(fontsize=8)
    ax[1].plot(t, 1e3 * res["stroke_A"], "k-", label="stroke A")
    ax[1].plot(t, 1e3 * res["stroke_B"], "r-", label="stroke B")
    ax[1].set_ylabel("stroke (mm)")
    ax[1].legend(fontsize=8)
    ax[2].plot(t, res["A.F_y"] / 1e3, "k-", lw=0.5)
    ax[2].set_ylabel("A.F_y (kN)")
    ax[3].plot(t, res["ore_holdup"] / 1e3, "k-", label="ore on the decks (t)")
    ax[3].plot(t, 3.6e-3 * res["oversize_rate"], "g-", label="oversize (kt/h)")
    ax[3].plot(t, 3.6e-3 * res["middlings_rate"], "b-", label="middlings (kt/h)")
    ax[3].legend(fontsize=8)
    ax[3].set_xlabel("time (s)")
    fig.suptitle(f"A variable-speed drive: {F_FULL_HZ} -> {F_SLOW_HZ} Hz at the production "
                 "feed (default Case 2, exciter 1)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="hold 13.125 Hz for 15 s, not 55")
    p.add_argument("--fmu", type=Path, default=ROOT / "dist" / "VibratingScreen.fmu")
    p.add_argument("--png", type=Path, default=ROOT / "docs" / "speed_change.png")
    a = p.parse_args(argv)
    if not a.fmu.exists():
        print(f"{a.fmu} does not exist: build it first (python3 build_fmu.py)", file=sys.stderr)
        return 2
    stop_s = 40.0 if a.quick else 80.0
    res, said = run(a.fmu, stop_s)
    summarise(res, stop_s)
    print("the FMU's warnings:")
    for m in said:
        print(f"  {m}")
    plot(res, a.png)
    print(f"chart: {a.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
