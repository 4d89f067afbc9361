"""Start-up and shut-down of the screen driven by its motor, linear and nonlinear side by side.

    python examples/startup_shutdown.py [--t-off 12] [--stop 30] [--png docs/startup_shutdown.png]

A system of three FMUs under the fmpy master of examples/plant/master.py: ExciterMotor
(an induction motor on the exciter shafts, Kloss' torque curve, started direct on line at
t = 0 and switched off at --t-off) drives exciter_speed of two VibratingScreen instances,
one linear and one nonlinear (exciter 1: the unbalanced mass m_e = F / (2 pi f)^2 turns
at the motor's speed, its force grows with the speed squared). Both screens carry the
Table 4 ore moving with them (Case 1): Case 2's DEM force belongs to full decks at
15.75 Hz, not to a screen running up. On the way up and down the exciter passes the
support modes (about 1.8, 1.9 and 3.1 Hz loaded), where the supports move and load the
foundation far more than their force alone would suggest.

Prints the motor's run-up and coast-down times and, per phase, the peaks of theta, of the
vertical motion at A and of the dynamic support forces for both models, with the exciter
speed at which each peak occurs and the linear model's error; says where that error
passes 1 %. Writes the chart.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples" / "plant"))

QUANTITIES = (("theta", "|theta| (rad)", 1.0, ".3e"), ("A.y", "|A.y| (mm)", 1e3, ".3f"),
              ("A.F_y", "|F_A,y| (kN)", 1e-3, ".2f"), ("B.F_y", "|F_B,y| (kN)", 1e-3, ".2f"))


def run(t_off_s=12.0, stop_s=30.0, step_s=1e-3, fmu_dir=ROOT / "dist", echo=print):
    from build_plant import build_plant
    from master import Fmu, System
    fmus = build_plant(Path(fmu_dir))
    screen = dict(exciter=1, ore_mode=1, start_steady=False)
    system = System(
        fmus={"motor": Fmu(fmus["ExciterMotor"], "motor"),
              "linear": Fmu(fmus["VibratingScreen"], "linear", dict(screen, nonlinear=False)),
              "nonlinear": Fmu(fmus["VibratingScreen"], "nonlinear", dict(screen, nonlinear=True))},
        connections=[("motor.speed", "linear.exciter_speed"),
                     ("motor.speed", "nonlinear.exciter_speed")])

    def switch(t, sys_):
        if t >= t_off_s - 1e-12:
            sys_.fmus["motor"].set("switched_on", False)

    record = ["motor.speed", "motor.power"] + [f"{m}.{q}" for m in ("linear", "nonlinear")
                                               for q, *_ in QUANTITIES]
    try:
        res = system.run(stop_s, step_s, record, before_step=switch)
    finally:
        system.close()
    return res


def summarise(res, t_off_s, echo=print):
    t = res["time"]
    f_hz = res["motor.speed"] / (2.0 * math.pi)
    rated_hz = float(f_hz[t < t_off_s].max())
    up = t[np.argmax(f_hz >= 0.99 * rated_hz)]
    after = (t > t_off_s) & (f_hz <= 0.01 * rated_hz)
    down = float(t[np.argmax(after)] - t_off_s) if after.any() else math.nan
    nominal = (t > t_off_s - 1.0) & (t <= t_off_s)
    phases = {"run-up": (t <= up), "at speed (last 1 s on)": nominal, "coast-down": t > t_off_s}
    summary = dict(rated_hz=rated_hz, run_up_s=float(up), coast_down_s=down, phases={})
    echo(f"motor: {rated_hz:.3f} Hz at speed, 99 % of it after {up:.2f} s; coasts to 1 % of it "
         f"{down:.2f} s after switch-off at {t_off_s:g} s")
    echo(f"{'phase':24s} {'quantity':14s} {'linear':>10s} {'nonlinear':>10s} {'at Hz':>6s} "
         f"{'lin. error':>10s}")
    for label, sel in phases.items():
        row = {}
        for q, title, scale, fmt in QUANTITIES:
            lin = np.abs(res[f"linear.{q}"][sel])
            nl = np.abs(res[f"nonlinear.{q}"][sel])
            k = int(np.argmax(nl))
            err = (lin.max() - nl.max()) / nl.max()
            row[q] = dict(linear=float(lin.max()), nonlinear=float(nl.max()),
                          at_hz=float(f_hz[sel][k]), error=float(err))
            echo(f"{label:24s} {title:14s} {lin.max() * scale:10{fmt}} {nl.max() * scale:10{fmt}} "
                 f"{f_hz[sel][k]:6.2f} {err:+10.2%}")
        summary["phases"][label] = row
    # Where does the linear trace differ from the nonlinear one by more than 1 % of the
    # nonlinear envelope? Quarter-second windows: max |lin - nl| / max |nl| in each (this
    # counts phase errors too, which the peaks above do not).
    flagged = []
    width = 0.25
    edges = np.arange(t[0], t[-1], width)
    for q, title, *_ in QUANTITIES:
        nl_all = np.abs(res[f"nonlinear.{q}"]).max()
        for a in edges:
            sel = (t >= a) & (t < a + width)
            lin, nl = res[f"linear.{q}"][sel], res[f"nonlinear.{q}"][sel]
            envelope = np.abs(nl).max()
            err = np.abs(lin - nl).max() / envelope if envelope > 0 else 0.0
            if envelope > 0.05 * nl_all and err > 0.01:
                flagged.append((q, float(a), float(f_hz[sel].mean()), float(err)))
    summary["flagged"] = flagged
    if flagged:
        for q in dict.fromkeys(f[0] for f in flagged):
            rows = [f for f in flagged if f[0] == q]
            worst = max(rows, key=lambda f: abs(f[3]))
            echo(f"linear trace off by > 1 % of the envelope in {q}: {len(rows)} windows of "
                 f"{width} s, first at t = {rows[0][1]:.2f} s ({rows[0][2]:.2f} Hz), worst "
                 f"{worst[3]:.2%} at "
                 f"t = {worst[1]:.2f} s ({worst[2]:.2f} Hz)")
    else:
        echo("the linear trace stays within 1 % of the nonlinear envelope everywhere "
             "(quarter-second windows, where the envelope exceeds 5 % of its peak)")
    return summary


def plot(res, t_off_s, png):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    t = res["time"]
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    axes[0].plot(t, res["motor.speed"] / (2 * math.pi), color="k")
    axes[0].set_ylabel("exciter (Hz)")
    axes[0].axvline(t_off_s, color="grey", ls=":")
    for ax, (q, title, scale, _) in zip(axes[1:], QUANTITIES[:1] + QUANTITIES[2:]):
        ax.plot(t, res[f"linear.{q}"] * scale, lw=0.4, label="linear")
        ax.plot(t, res[f"nonlinear.{q}"] * scale, lw=0.4, alpha=0.7, label="nonlinear")
        ax.set_ylabel(title.strip("|").replace("|", ""))
        ax.legend(fontsize=8, loc="upper right")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Start-up (direct on line) and coast-down: motor FMU driving two screen FMUs")
    fig.tight_layout()
    Path(png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-off", type=float, default=12.0, help="motor switched off at, s")
    ap.add_argument("--stop", type=float, default=30.0, help="simulated time, s")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "startup_shutdown.png")
    args = ap.parse_args(argv)
    res = run(args.t_off, args.stop)
    summarise(res, args.t_off)
    plot(res, args.t_off, args.png)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
