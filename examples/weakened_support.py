"""A weakened support, through the FMU: stroke, direction and rotation as K_ay softens.

    python examples/weakened_support.py [--quick] [--stop 30] [--shares 100,90,...,40]
                                        [--fmu PATH] [--png docs/weakened_support.png]

Runs VibratingScreen.fmu with fmpy (simulate_fmu, 1 ms communication steps) at its
default ore case (whatever the FMU's ore_mode start value says; printed) with the
vertical spring at A (K_ay, discharge end) at 100 % down to 40 % of nominal, and once
more at 40 % with the nonlinear model. Each run starts on the periodic steady state
(start_steady) and lasts long enough for the start-up transient to decay (the slowest
support mode loses a factor e in about 2.8 s; 30 s by default). Prints a table of stroke
and direction at A and B, theta amplitude and the vertical force at A, with its checks:

- settled: the FMU's stroke_A over the last second against the second ending 5 s
  earlier, and against vibscreen.orbit.stroke of the last period's A.x, A.y samples;
- closed form (Case 1, linear): vibscreen.steady_state.periodic_steady_state of the
  library model, at the excitation frequency and at Newmark's warped frequency
  (2/h) tan(omega h / 2), the exact steady state of the average-acceleration recurrence
  (trapezoidal rule) that the FMU steps.

Writes the strokes, directions and theta against the stiffness share and the orbits of A
and B at 100 % and 40 % (docs/weakened_support.png). Builds dist/VibratingScreen.fmu
unless --fmu names one. --quick runs 3 shares for 20 s (the test uses it).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

CASES = {0: "empty screen", 1: "Case 1 (Table 4 ore moving with the screen)",
         2: "Case 2 (DEM table force)", 3: "ore force from the inputs only"}
RECORD = ["theta", "A.x", "A.y", "B.x", "B.y", "A.F_y", "stroke_A", "stroke_B", "stroke_angle_A"]
FULL = dict(shares=(1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4), stop=30.0)
QUICK = dict(shares=(1.0, 0.7, 0.4), stop=20.0)
SETTLE_LAG_S = 5.0      # the stroke over the last second against the second this much earlier


_TYPED = {"Real": float, "Integer": int, "String": str,
          "Boolean": lambda s: str(s).lower() in ("true", "1")}


def fmu_parameters(md, overrides=()) -> tuple[dict, dict]:
    """(all parameter values, the overridden ones) from the FMU's start values and
    NAME=VALUE overrides, typed as the model description declares them."""
    kind = {v.name: v.type for v in md.modelVariables if v.causality == "parameter"}
    values = {v.name: _TYPED[v.type](v.start) for v in md.modelVariables
              if v.causality == "parameter"}
    changed = {}
    for item in overrides:
        name, _, text = item.partition("=")
        if name not in kind:
            raise SystemExit(f"--set {item!r}: {name!r} is not a parameter of the FMU")
        changed[name] = _TYPED[kind[name]](text)
    values.update(changed)
    return values, changed


def library_model(values: dict):
    """The library's ScreenModel of the body the FMU integrates for these parameters."""
    from vibscreen import ScreenModel
    from vibscreen.interface import config_from_parameters
    # Case 2 integrates the empty screen (ore_mode 0's body): its table is not needed here
    body_values = {**values, "ore_mode": 0} if values["ore_mode"] == 2 else values
    return ScreenModel(config_from_parameters(body_values).body())


def slowest_decay_s(model) -> float:
    """Time constant of the least damped mode of the linear model, s."""
    Minv = np.linalg.inv(model.M)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-Minv @ model.K, -Minv @ model.C]])
    return -1.0 / float(np.linalg.eigvals(A).real.max())


def closed_form(model, omega: float):
    """Stroke and direction at A and B and theta amplitude of the linear steady state
    under F sin(omega t): the ellipse it traces, sampled at 4096 phases."""
    from vibscreen import orbit
    from vibscreen.steady_state import periodic_steady_state
    ss = periodic_steady_state(model, model.params.F, omega)
    t = np.linspace(0.0, 2.0 * math.pi, 4096, endpoint=False) / omega
    q, v = ss.q(t), ss.v(t)
    motion = model.support_motion(q, v, False)
    (sA, dA), (sB, dB) = orbit.stroke(motion["A"][0]), orbit.stroke(motion["B"][0])
    return dict(stroke_A=sA, dir_A=dA, stroke_B=sB, dir_B=dB,
                theta_amp=orbit.theta_amplitude(q[:, 2]))


def summarise(res, f_hz: float) -> dict:
    """Numbers of one run, over its last second (whole periods) unless said otherwise."""
    from vibscreen import orbit
    t = res["time"]
    period = 1.0 / f_hz
    n_sec = max(1, int(f_hz))                              # whole periods in 1 s
    last_s = orbit.last_whole_periods(t, period, n_sec)
    before = (t > t[-1] - SETTLE_LAG_S - n_sec * period) & (t <= t[-1] - SETTLE_LAG_S)
    last_p = orbit.last_whole_periods(t, period, 1)
    xy = {p: np.column_stack((res[f"{p}.x"], res[f"{p}.y"])) for p in "AB"}
    # The FMU's stroke outputs are taken as the median of the last second's steps: in
    # the steps where an extreme of the orbit sits at the edge of the FMU's one-period
    # stroke window it is not parabola-refined and the output dips by up to 1.4e-4
    # (about 3 % of the steps); the median is the settled value in Case 1 and a
    # typical period's in Case 2. Over 15 periods of 1 ms samples the extremes are
    # interior, so orbit.stroke of the last second is free of that effect.
    out = dict(stroke_A=float(np.median(res["stroke_A"][last_s])),
               stroke_B=float(np.median(res["stroke_B"][last_s])),
               dir_A=float(np.median(res["stroke_angle_A"][last_s])),
               dir_B=orbit.stroke(xy["B"][last_s])[1],
               theta_amp=orbit.theta_amplitude(res["theta"][last_s]),
               F_Ay_pp=orbit.peak_to_peak(res["A.F_y"][last_s]),
               orbit_A=xy["A"][last_p], orbit_B=xy["B"][last_p],
               phase=2.0 * math.pi * f_hz * t[last_p])
    # settled: the stroke over the last second against the second SETTLE_LAG_S earlier
    out["settle_change"] = out["stroke_A"] / float(np.median(res["stroke_A"][before])) - 1.0
    # the FMU's stroke_A against orbit.stroke of the 1 ms samples: over the last second,
    # and over the last period only (the FMU's own window at its last step)
    out["samples_1s"] = orbit.stroke(xy["A"][last_s])[0] / out["stroke_A"] - 1.0
    out["samples_1p"] = orbit.stroke(xy["A"][last_p])[0] / float(res["stroke_A"][-1]) - 1.0
    return out


def run_case(fmu_dir, md, values: dict, changes: dict, stop: float, step: float) -> dict:
    """One FMU run with these parameter changes, summarised, with its library model's
    natural frequencies, slowest decay and (Case 1, linear) closed-form steady state."""
    from fmpy import simulate_fmu
    from vibscreen.integrators import substep_count
    res = simulate_fmu(fmu_dir, model_description=md, start_values=changes, stop_time=stop,
                       output_interval=step, output=RECORD)
    out = summarise(res, float(values["f"]))
    p = {**values, **changes}
    model = library_model(p)
    out["f_nat"] = model.natural_frequencies_hz()
    out["tau"] = slowest_decay_s(model)
    if p["ore_mode"] == 1 and not p["nonlinear"] and p["exciter"] == 0:
        omega = model.params.omega
        out["closed"] = closed_form(model, omega)
        if (p["newmark_gamma"], p["newmark_beta"]) == (0.5, 0.25):
            # Average acceleration is the trapezoidal rule on (q, v): its periodic
            # solution under F sin(omega t) is exactly the continuous steady state at
            # the warped frequency (2/h) tan(omega h / 2), sampled at the steps.
            h = step / substep_count(step, p["h_max"])
            out["closed_newmark"] = closed_form(model, 2.0 / h * math.tan(0.5 * omega * h))
    return out


def rel(a, b):
    return a / b - 1.0


def print_table(rows: dict, case: str):
    print(f"{'K_ay':>5s} {'model':>9s} {'stroke A':>9s} {'dir A':>7s} {'stroke B':>9s} {'dir B':>7s} "
          f"{'theta amp':>10s} {'F_A,y pp':>8s} {'f_1':>6s} {'settled':>8s} {'vs closed':>10s} "
          f"{'vs Newmark':>10s}")
    print(f"{'':5s} {'':9s} {'mm':>9s} {'deg':>7s} {'mm':>9s} {'deg':>7s} {'rad':>10s} {'kN':>8s} "
          f"{'Hz':>6s} {'':8s} {'stroke A':>10s} {'stroke A':>10s}")
    for (share, nl), r in rows.items():
        cells = [f"{rel(r['stroke_A'], r[k]['stroke_A']):10.2e}" if k in r else f"{'-':>10s}"
                 for k in ("closed", "closed_newmark")]
        print(f"{share:5.0%} {'nonlinear' if nl else 'linear':>9s} {r['stroke_A'] * 1e3:9.4f} "
              f"{math.degrees(r['dir_A']):7.2f} {r['stroke_B'] * 1e3:9.4f} "
              f"{math.degrees(r['dir_B']):7.2f} {r['theta_amp']:10.4e} {r['F_Ay_pp'] / 1e3:8.2f} "
              f"{r['f_nat'][0]:6.3f} {r['settle_change']:8.1e} {cells[0]} {cells[1]}")
    print(f"({case}. Strokes: the FMU's stroke_A, stroke_B, median of the last second's steps; "
          f"dir A: its stroke_angle_A; dir B, theta, F_A,y: the last second's 1 ms samples; "
          f"f_1: lowest natural frequency; settled: stroke A over the last second / over the "
          f"second {SETTLE_LAG_S:g} s earlier - 1; vs closed: FMU / closed-form steady state - 1; "
          f"vs Newmark: the same at Newmark's warped frequency)")


def plot(rows: dict, png: Path, case: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    lin = {s: r for (s, nl), r in sorted(rows.items()) if not nl}
    nonlin = {s: r for (s, nl), r in rows.items() if nl}
    hi, lo = max(lin), min(lin)
    x = np.array(list(lin)) * 100
    fig, ax = plt.subplots(2, 3, figsize=(13, 8))
    # top: against the stiffness share, changes from the sound support (values in legends)
    panels = ((ax[0, 0], "stroke", lambda r, p: (r[f"stroke_{p}"] / lin[hi][f"stroke_{p}"] - 1) * 100,
               "stroke / stroke at 100 % - 1 (%)", lambda r, p: f"{r[f'stroke_{p}'] * 1e3:.3f} mm"),
              (ax[0, 1], "dir", lambda r, p: math.degrees(r[f"dir_{p}"] - lin[hi][f"dir_{p}"]),
               "stroke direction - direction at 100 % (deg)",
               lambda r, p: f"{math.degrees(r[f'dir_{p}']):.2f} deg"))
    for a, key, f, ylabel, fmt in panels:
        for p, marker in (("A", "o-"), ("B", "s-")):
            a.plot(x, [f(r, p) for r in lin.values()], marker,
                   label=f"support {p}: {fmt(lin[hi], p)} at 100 %")
            for s, r in nonlin.items():
                a.plot([s * 100], [f(r, p)], "kx", ms=8,
                       label="nonlinear model" if p == "A" else None)
        a.set_ylabel(ylabel)
    ax[0, 2].plot(x, [r["theta_amp"] * 1e3 for r in lin.values()], "o-", color="C2",
                  label="linear")
    for s, r in nonlin.items():
        ax[0, 2].plot([s * 100], [r["theta_amp"] * 1e3], "kx", ms=8, label="nonlinear model")
    ax[0, 2].set_ylabel("theta amplitude (mrad)")
    for a in ax[0]:
        a.set_xlabel("K_ay (vertical spring at A), % of nominal")
        a.invert_xaxis()
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    # bottom: the orbits at 100 % and at the weakest share, and their difference
    for a, p in zip(ax[1, :2], "AB"):
        for s, style in ((hi, "-"), (lo, "--")):
            u = np.vstack((lin[s][f"orbit_{p}"], lin[s][f"orbit_{p}"][:1])) * 1e3
            a.plot(u[:, 0], u[:, 1], style, label=f"K_ay {s:.0%}: {lin[s][f'stroke_{p}'] * 1e3:.3f} "
                                                 f"mm at {math.degrees(lin[s][f'dir_{p}']):.2f} deg")
        a.set_aspect("equal")
        a.set_title(f"orbit of support {p} over the last period", fontsize=9)
        a.set_xlabel("x (mm)")
        a.set_ylabel("y (mm)")
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="lower left")
    phase = np.degrees(lin[lo]["phase"] - lin[lo]["phase"][0])
    for p, colour in (("A", "C0"), ("B", "C1")):
        d = (lin[lo][f"orbit_{p}"] - lin[hi][f"orbit_{p}"]) * 1e6   # same times, same phase
        ax[1, 2].plot(phase, d[:, 0], ":", color=colour, label=f"{p}.x")
        ax[1, 2].plot(phase, d[:, 1], "-", color=colour, label=f"{p}.y")
    ax[1, 2].set_title(f"orbit at {lo:.0%} minus orbit at {hi:.0%}, same instants", fontsize=9)
    ax[1, 2].set_xlabel("exciter phase from the start of the last period (deg)")
    ax[1, 2].set_ylabel("difference (um)")
    ax[1, 2].grid(alpha=0.3)
    ax[1, 2].legend(fontsize=7, ncol=2)
    fig.suptitle(f"Weakened vertical spring at A, through VibratingScreen.fmu: {case}, "
                 "steady running at the nominal speed", fontsize=10)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    print(f"wrote {png}")


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help=f"shortened: shares {QUICK['shares']}, {QUICK['stop']:g} s each")
    ap.add_argument("--shares", type=lambda s: tuple(float(x) / 100 for x in s.split(",")),
                    default=None, help="K_ay shares in %% of nominal, comma-separated")
    ap.add_argument("--stop", type=float, default=None, help="simulated time per run, s")
    ap.add_argument("--step", type=float, default=1e-3, help="communication step, s")
    ap.add_argument("--fmu", type=Path, default=None,
                    help="an FMU already built (default: build dist/VibratingScreen.fmu)")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "weakened_support.png")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="change an FMU parameter for every run, e.g. --set ore_mode=1 "
                         "(default: the FMU's defaults)")
    args = ap.parse_args(argv)
    preset = QUICK if args.quick else FULL
    shares = args.shares or preset["shares"]
    stop = args.stop or preset["stop"]
    if stop < SETTLE_LAG_S + 2.0:
        ap.error(f"--stop {stop:g} s is too short: the settled check compares the last second "
                 f"with the second {SETTLE_LAG_S:g} s earlier (at least {SETTLE_LAG_S + 2:g} s)")

    from fmpy import extract, read_model_description
    if args.fmu is None:
        import build_fmu
        args.fmu = build_fmu.build(ROOT / "dist")
    md = read_model_description(str(args.fmu))
    fmu_dir = extract(str(args.fmu))
    values, base = fmu_parameters(md, args.set)
    case = CASES[values["ore_mode"]]
    K_ay = values["K_ay"]
    print(f"FMU {args.fmu}: ore_mode {values['ore_mode']} = {case} "
          f"({'set: ' + ', '.join(args.set) if base else 'its defaults'}), h_max "
          f"{values['h_max'] * 1e3:g} ms; {stop:g} s per run at {args.step * 1e3:g} ms steps, from "
          f"the periodic steady state (start_steady = {values['start_steady']})")
    rows = {}
    for share in shares:
        rows[(share, False)] = run_case(fmu_dir, md, values, {**base, "K_ay": share * K_ay},
                                        stop, args.step)
    weakest = min(shares)
    rows[(weakest, True)] = run_case(fmu_dir, md, values, {**base, "K_ay": weakest * K_ay,
                                                           "nonlinear": True}, stop, args.step)
    import shutil
    shutil.rmtree(fmu_dir, ignore_errors=True)

    print_table(rows, case)
    tau = max(r["tau"] for r in rows.values())
    worst = {k: max(abs(r[k]) for r in rows.values())
             for k in ("settle_change", "samples_1s", "samples_1p")}
    print(f"settled: the slowest support mode decays by e in {tau:.2f} s, a run lasts "
          f"{stop / tau:.1f} of those; stroke A moved by at most {worst['settle_change']:.1e} "
          f"in the last {SETTLE_LAG_S:g} s. orbit.stroke of the 1 ms A.x, A.y samples against "
          f"the FMU's stroke_A: at most {worst['samples_1s']:.1e} over the last second, "
          f"{worst['samples_1p']:.1e} over the last period (the FMU's window at its last step)")
    lin_w, nl_w = rows[(weakest, False)], rows[(weakest, True)]
    print(f"nonlinear / linear - 1 at {weakest:.0%}: stroke A {rel(nl_w['stroke_A'], lin_w['stroke_A']):+.1e}, "
          f"stroke B {rel(nl_w['stroke_B'], lin_w['stroke_B']):+.1e}, theta amplitude "
          f"{rel(nl_w['theta_amp'], lin_w['theta_amp']):+.1e}; directions "
          f"{math.degrees(nl_w['dir_A'] - lin_w['dir_A']):+.1e} deg (A), "
          f"{math.degrees(nl_w['dir_B'] - lin_w['dir_B']):+.1e} deg (B)")
    lin = [rows[(s, False)] for s in shares]
    for key, label in (("closed", "the closed-form steady state"),
                       ("closed_newmark", "the closed form at Newmark's warped frequency")):
        if all(key in r for r in lin):
            dev = {k: max(abs(rel(r[k], r[key][k])) for r in lin)
                   for k in ("stroke_A", "stroke_B", "theta_amp")}
            ddir = max(abs(r[k] - r[key][k]) for r in lin for k in ("dir_A", "dir_B"))
            print(f"FMU against {label}, largest over the shares: stroke A {dev['stroke_A']:.1e}, "
                  f"stroke B {dev['stroke_B']:.1e}, theta {dev['theta_amp']:.1e} (relative), "
                  f"directions {ddir:.1e} rad")
    if "closed" not in lin[0]:
        print(f"closed-form check: for Case 1 with the linear model only; {case} ran, skipped")
    plot(rows, args.png, case)
    return dict(rows=rows, case=values["ore_mode"], shares=shares, stop=stop)


if __name__ == "__main__":
    main()
