"""Case 2 in a plant: the ore load follows the feeder. Three scenes through the FMU.

    python examples/feed_scenes.py [--quick] [--fmu PATH] [--png docs/feed_scenes.png]

Runs VibratingScreen.fmu with fmpy (simulate_fmu, 1 ms steps) at its defaults (Case 2,
dem_table "production_19mm": the 19 mm set-up's feed family, dem_tables/families.toml)
with the input feed_rate following a feeder:

- ramp: the decks empty (the feed held at initialisation is 0, start_steady: the empty
  screen's steady state), the feed ramps from 0 to the production run's 938.8 t/h over
  10 s from t = 2 s and is held: the decks fill, the stroke moves from the empty screen's
  toward the loaded one's;
- trip: the decks at the production steady state, the feeder trips at t = 5 s: the ore
  drains with the runs' measured residence times and the stroke returns to the empty
  screen's;
- step: the decks at the steady state of half the production feed, stepped to 150 % at
  t = 5 s and back to 50 % half-way.

The empty screen (ore_mode 0) and the loaded screen at the production feed are run
alongside as references. Prints each scene's holdup and stroke at its key times against
them and writes the holdup, ore weight, stroke and support force against time
(docs/feed_scenes.png). --quick shortens every scene (the test uses it).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

PRODUCTION_FEED_KG_S = 12.0 * 78.231 / 3.6       # Table 1's feed of the slice, x 12
RECORD = ["feed_rate", "ore_holdup", "unsimulated_holdup", "stroke_A", "stroke_angle_A",
          "F_load_y", "A.F_y", "oversize_rate", "middlings_rate"]


def _feed_input(points):
    """fmpy's input table for feed_rate from (t, value) points (a repeated t is a jump)."""
    arr = np.array(points, dtype=[("time", float), ("feed_rate", float)])
    return arr


def scenes(stop_s: float) -> dict:
    f = PRODUCTION_FEED_KG_S
    half = stop_s / 2.0
    return {
        "ramp": _feed_input([(0.0, 0.0), (2.0, 0.0), (12.0, f), (stop_s, f)]),
        "trip": _feed_input([(0.0, f), (5.0, f), (5.0, 0.0), (stop_s, 0.0)]),
        "step": _feed_input([(0.0, 0.5 * f), (5.0, 0.5 * f), (5.0, 1.5 * f), (half, 1.5 * f),
                             (half, 0.5 * f), (stop_s, 0.5 * f)]),
    }


def run_scenes(fmu_path, stop_s: float, reference_s: float = 3.0) -> dict:
    from fmpy import read_model_description, simulate_fmu
    from fmpy import extract
    unzipdir = extract(str(fmu_path))
    md = read_model_description(unzipdir)
    out = {}
    for name, feed in scenes(stop_s).items():
        out[name] = simulate_fmu(unzipdir, model_description=md, stop_time=stop_s,
                                 output_interval=1e-3, input=feed, output=RECORD)
    # references: the empty screen, and the loaded screen at the production feed
    out["empty"] = simulate_fmu(unzipdir, model_description=md, stop_time=reference_s,
                                output_interval=1e-3, start_values={"ore_mode": 0},
                                output=RECORD)
    out["loaded"] = simulate_fmu(unzipdir, model_description=md, stop_time=reference_s,
                                 output_interval=1e-3, output=RECORD)
    return out


def at(res, t: float, name: str, span_s: float = 0.0635) -> float:
    """The mean of an output over the last period (span) before time t."""
    sel = (res["time"] <= t + 1e-9) & (res["time"] > t - span_s)
    return float(np.mean(res[name][sel]))


def summary(res: dict, stop_s: float) -> dict:
    empty = at(res["empty"], res["empty"]["time"][-1], "stroke_A")
    loaded = at(res["loaded"], res["loaded"]["time"][-1], "stroke_A")
    rows = {}
    for name, key_times in (("ramp", (2.0, 12.0, stop_s)), ("trip", (5.0, stop_s)),
                            ("step", (5.0, stop_s / 2.0, stop_s))):
        r = res[name]
        rows[name] = [(t, at(r, t, "ore_holdup"), at(r, t, "stroke_A"), at(r, t, "F_load_y"))
                      for t in key_times]
    return dict(empty_stroke_m=empty, loaded_stroke_m=loaded, rows=rows)


def plot(res: dict, path: Path, stop_s: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(4, 3, figsize=(13, 9), sharex="col")
    empty = at(res["empty"], res["empty"]["time"][-1], "stroke_A")
    loaded = at(res["loaded"], res["loaded"]["time"][-1], "stroke_A")
    for col, name in enumerate(("ramp", "trip", "step")):
        r = res[name]
        t = r["time"]
        ax = axes[0, col]
        ax.plot(t, r["feed_rate"] * 3.6, lw=1)
        ax.set_title(f"{name}: feed (t/h)")
        axes[1, col].plot(t, r["ore_holdup"] / 1e3, lw=1, label="simulated classes (force)")
        axes[1, col].plot(t, r["unsimulated_holdup"] / 1e3, lw=1, ls="--", label="unsimulated")
        axes[1, col].set_ylabel("ore on the decks (t)")
        # the first period has no full stroke window yet (the output starts at 0)
        ok = t > 0.1
        axes[2, col].plot(t[ok], r["stroke_A"][ok] * 1e3, lw=0.3, color="C0", alpha=0.4,
                          label="each step")
        n_block = 1000                                   # 1 s of 1 ms steps
        n_full = (ok.sum() // n_block) * n_block
        tb = t[ok][:n_full].reshape(-1, n_block).mean(axis=1)
        sb = np.median(r["stroke_A"][ok][:n_full].reshape(-1, n_block), axis=1)
        axes[2, col].plot(tb, sb * 1e3, lw=1.5, color="C0", label="median of each second")
        axes[2, col].axhline(empty * 1e3, color="gray", ls=":", lw=1, label="empty screen")
        axes[2, col].axhline(loaded * 1e3, color="k", ls="--", lw=0.8, label="loaded (production)")
        axes[2, col].set_ylabel("stroke at A (mm)")
        axes[3, col].plot(t, r["F_load_y"] / 1e3, lw=0.3)
        axes[3, col].set_ylabel("ore force F_y (kN)")
        axes[3, col].set_xlabel("time (s)")
    axes[1, 0].legend(fontsize=7)
    axes[2, 0].legend(fontsize=7)
    fig.suptitle("Case 2 in a plant: the ore load follows the feeder (VibratingScreen.fmu, fmpy)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="shortened scenes (the test's)")
    p.add_argument("--stop", type=float, default=None, help="length of each scene (s)")
    p.add_argument("--fmu", default=None, help="an FMU to run instead of building one")
    p.add_argument("--png", default=str(ROOT / "docs" / "feed_scenes.png"))
    a = p.parse_args(argv)
    stop = a.stop or (40.0 if a.quick else 200.0)
    if a.fmu is None:
        from build_fmu import build
        fmu = build()
    else:
        fmu = Path(a.fmu)
    res = run_scenes(fmu, stop)
    s = summary(res, stop)
    print(f"stroke at A: empty screen {s['empty_stroke_m'] * 1e3:.3f} mm, loaded at the "
          f"production feed {s['loaded_stroke_m'] * 1e3:.3f} mm")
    for name, rows in s["rows"].items():
        for t, m, stroke, fy in rows:
            print(f"{name:5s} t = {t:7.2f} s: ore on the decks {m:8.1f} kg, stroke A "
                  f"{stroke * 1e3:.3f} mm ({stroke / s['empty_stroke_m'] - 1:+.2%} vs empty, "
                  f"{stroke / s['loaded_stroke_m'] - 1:+.2%} vs loaded), mean F_y {fy / 1e3:.2f} kN")
    if a.png:
        plot(res, Path(a.png), stop)
        print(f"wrote {a.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
