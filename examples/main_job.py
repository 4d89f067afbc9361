"""The main job: build VibratingScreen.fmu and run the reference screen in it with fmpy.

    python examples/main_job.py [--stop 3.0] [--png docs/orbits.png]

Builds dist/VibratingScreen.fmu (build_fmu.py, validated), simulates the reference screen
of the parameter card with the FMU's defaults -- the shipped production DEM table
(ore_mode 2) when the build contains one, else Case 1 (Table 4 ore moving with the screen,
ore_mode 1) -- and prints, over the last whole excitation period, the stroke and its
direction at supports A and B and the amplitude of theta. Writes the orbits of A and B.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stop", type=float, default=3.0, help="simulated time, s (default 3)")
    ap.add_argument("--step", type=float, default=1e-3, help="communication step, s")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "orbits.png")
    ap.add_argument("--dem-table", default=None,
                    help="run Case 2 (ore_mode 2) on this shipped table or table folder "
                         "instead of the FMU's default case")
    args = ap.parse_args(argv)

    import build_fmu
    from fmpy import read_model_description, simulate_fmu
    from vibscreen import orbit

    fmu = build_fmu.build(ROOT / "dist")
    md = read_model_description(str(fmu))
    start = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    overrides = {}
    if args.dem_table is not None:
        overrides = {"ore_mode": 2, "dem_table": args.dem_table}
        start.update(overrides)
    case = {0: "empty screen", 1: "Case 1 (Table 4 ore moving with the screen)",
            2: f"Case 2 (DEM table {start['dem_table']!r})",
            3: "ore force from the inputs"}[int(start["ore_mode"])]
    f_hz = float(start["f"])
    print(f"FMU {fmu} (validated); reference screen, {case}, "
          f"{'nonlinear' if start['nonlinear'] in (True, 'true') else 'linear'} model, "
          f"{args.stop:g} s at {args.step * 1e3:g} ms steps")
    res = simulate_fmu(str(fmu), stop_time=args.stop, output_interval=args.step,
                       start_values=overrides)
    t = res["time"]
    period = 1.0 / f_hz
    last = orbit.last_whole_periods(t, period, 1)
    theta_amp = orbit.theta_amplitude(res["theta"][last])
    print(f"over the last excitation period ({period * 1e3:.2f} ms, ending at t = {t[-1]:g} s):")
    for name in ("A", "B"):
        xy = np.column_stack((res[f"{name}.x"][last], res[f"{name}.y"][last]))
        stroke_m, angle_rad = orbit.stroke(xy)
        fmu_stroke = res[f"stroke_{name}"][-1]
        print(f"  support {name}: stroke {stroke_m * 1e3:.3f} mm (the FMU's stroke_{name}, from "
              f"its internal steps: {fmu_stroke * 1e3:.3f} mm), direction "
              f"{math.degrees(angle_rad):.2f} deg from horizontal")
    print(f"  FMU's stroke_angle_A: {math.degrees(res['stroke_angle_A'][-1]):.2f} deg")
    print(f"  theta amplitude: {theta_amp:.4e} rad ({math.degrees(theta_amp) * 60:.3f} arcmin)")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    for name, colour in (("A", "tab:blue"), ("B", "tab:red")):
        ax.plot(res[f"{name}.x"][last] * 1e3, res[f"{name}.y"][last] * 1e3, color=colour,
                label=f"support {name} (stroke {res[f'stroke_{name}'][-1] * 1e3:.2f} mm)")
    ax.set_xlabel("x (mm), positive from A (discharge) toward B (feed)")
    ax.set_ylabel("y (mm), up")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right")
    ax.set_title(f"Orbits of the support points over one period, {case}", fontsize=9)
    args.png.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(args.png, dpi=120)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
