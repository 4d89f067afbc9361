"""examples/weakened_support.py and examples/one_hour.py, shortened, with their numbers
asserted (plant-wide use: a weakened support, a simulated hour).

Both examples run the session's FMU (fmu_support.built_fmu) at its defaults, whatever ore
case that is; the checks that only hold for Case 1 (a closed form exists, the mean
position is zero) are skipped with a reason in other cases.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fmu_support import built_fmu, load_script  # noqa: E402

H_COMM = 1e-3      # the examples' communication step: the samples fmpy returns


def load_example(name: str):
    return load_script(f"examples/{name}.py", f"example_{name}")


def parabola_peak_error(delta: float) -> float:
    """Worst relative error of a sinusoid's peak refined by a parabola through three
    samples delta rad apart (orbit._refined_extreme), over all sample offsets."""
    u = np.linspace(-delta / 2, delta / 2, 4001)
    ym, y0, yp = np.cos(u - delta), np.cos(u), np.cos(u + delta)
    return float(np.max(1.0 - (y0 - 0.125 * (yp - ym) ** 2 / (ym - 2.0 * y0 + yp))))


# ----------------------------------------------------------------- weakened support
@pytest.fixture(scope="module")
def support(tmp_path_factory):
    ws = load_example("weakened_support")
    png = tmp_path_factory.mktemp("weakened_support") / "weakened_support.png"
    # Case 1 explicitly: its closed form and settled periodic orbit are the strong checks
    # below (the FMU's default, Case 2, replays a DEM force that repeats every 235 periods)
    out = ws.main(["--quick", "--fmu", str(built_fmu()), "--png", str(png), "--set", "ore_mode=1"])
    out["png"] = png
    out["lin"] = [out["rows"][(s, False)] for s in out["shares"]]
    out["weakest"] = min(out["shares"])
    return out


@pytest.fixture(scope="module")
def numerics():
    """Step sizes and the two sampling errors the tolerances below are built from."""
    from fmpy import read_model_description
    md = read_model_description(str(built_fmu()))
    start = {v.name: v.start for v in md.modelVariables}
    from vibscreen.integrators import substep_count
    omega = 2.0 * math.pi * float(start["f"])
    h = H_COMM / substep_count(H_COMM, float(start["h_max"]))         # the FMU's substep
    return dict(omega=omega, h=h,
                # the FMU's stroke window: parabola-refined extremes at every substep
                refine_sub=parabola_peak_error(omega * h),
                # orbit.stroke / theta_amplitude on the 1 ms samples fmpy returns
                refine_comm=parabola_peak_error(omega * H_COMM),
                # an extreme at a one-period window's edge is not refined (orbit.py
                # _refined_extreme; the FMU's stroke output dips there): up to half a
                # sample's 1 - cos, relative to the stroke (two extremes)
                edge_sub=0.5 * (1.0 - math.cos(0.5 * omega * h)),
                edge_comm=0.5 * (1.0 - math.cos(0.5 * omega * H_COMM)))


def transient_bound(r: dict, stop: float, mismatch: float, since: float = 0.0) -> float:
    """What is left at `stop` of a start-up mismatch decaying with the slowest support
    mode (time constant r['tau'] from the library model), doubled for the modal mix."""
    return 2.0 * mismatch * math.exp(-(stop - since) / r["tau"])


def test_weakened_support_runs_and_draws(support, numerics):
    case = support["case"]
    print(f"ore_mode {case} ran (the FMU's default); shares {support['shares']}, "
          f"{support['stop']:g} s each; PNG {support['png'].stat().st_size} bytes")
    assert support["png"].stat().st_size > 20_000
    assert len(support["rows"]) == len(support["shares"]) + 1          # plus the nonlinear run
    for (share, nl), r in support["rows"].items():
        for key in ("stroke_A", "stroke_B", "theta_amp", "F_Ay_pp"):
            assert math.isfinite(r[key]) and r[key] > 0, (share, nl, key, r[key])
        # The FMU's stroke_A at its last step and orbit.stroke of the last period's 1 ms
        # samples describe the same period, in any ore case. Either may hold an extreme at
        # the window's edge, unrefined: at most edge_sub + edge_comm apart.
        bound = numerics["edge_sub"] + numerics["edge_comm"]
        print(f"  {share:.0%} {'nonlinear' if nl else 'linear'}: stroke A {r['stroke_A'] * 1e3:.4f} mm, "
              f"last period's samples / FMU - 1 = {r['samples_1p']:.1e} (bound {bound:.1e})")
        assert abs(r["samples_1p"]) <= bound


def require_case1(support):
    if support["case"] != 1:
        pytest.skip(f"the FMU's default is ore_mode {support['case']}: the closed form and "
                    "the settled periodic orbit are Case 1's (the DEM force is not periodic "
                    "in one excitation period)")


def test_weakened_support_is_settled(support, numerics):
    require_case1(support)
    stop = support["stop"]
    for share, r in zip(support["shares"], support["lin"]):
        # The run starts on the exact steady state, which differs from Newmark's own by
        # the Newmark error (vs closed - vs Newmark, about 4.2e-4); that difference
        # decays with the slowest mode. The stroke over the last second against the
        # second 5 s earlier can only differ by what is left of it at stop - 6 s, plus
        # the refinement error of the two medians.
        mismatch = abs(r["closed_newmark"]["stroke_A"] / r["closed"]["stroke_A"] - 1.0)
        settle = transient_bound(r, stop, mismatch, since=6.0) + 2 * numerics["refine_sub"]
        # orbit.stroke over the last second's 1 ms samples (15 periods: the extremes are
        # interior) against the FMU's median: both refined by parabolas.
        samples = numerics["refine_comm"] + numerics["refine_sub"] + transient_bound(r, stop, mismatch)
        print(f"{share:.0%}: tau {r['tau']:.2f} s; settle change {r['settle_change']:.1e} (bound "
              f"{settle:.1e}); 1 s of samples / FMU - 1 = {r['samples_1s']:.1e} (bound {samples:.1e})")
        assert abs(r["settle_change"]) <= settle
        assert abs(r["samples_1s"]) <= samples


def test_weakened_support_against_closed_form(support, numerics):
    require_case1(support)
    stop = support["stop"]
    for share, r in zip(support["shares"], support["lin"]):
        cn, cc = r["closed_newmark"], r["closed"]
        mismatch = abs(cn["stroke_A"] / cc["stroke_A"] - 1.0)
        left = transient_bound(r, stop, mismatch)
        dev = {k: r[k] / cn[k] - 1.0 for k in ("stroke_A", "stroke_B", "theta_amp")}
        ddir = max(abs(r[k] - cn[k]) for k in ("dir_A", "dir_B"))
        newmark = {k: r[k] / cc[k] - 1.0 for k in ("stroke_A", "stroke_B", "theta_amp")}
        print(f"{share:.0%}: FMU / closed form at Newmark's warped frequency - 1: stroke A "
              f"{dev['stroke_A']:.1e}, B {dev['stroke_B']:.1e}, theta {dev['theta_amp']:.1e}; "
              f"directions {ddir:.1e} rad; FMU / exact steady state - 1: stroke A "
              f"{newmark['stroke_A']:.2e}, B {newmark['stroke_B']:.2e}, theta {newmark['theta_amp']:.2e}")
        # Average acceleration is the trapezoidal rule: its periodic solution is the exact
        # steady state at (2/h) tan(omega h / 2), so the FMU must meet that closed form
        # up to its stroke window's refinement (0.5 ms substeps) and what is left of the
        # start-up transient; theta is read from the 1 ms samples.
        assert abs(dev["stroke_A"]) <= numerics["refine_sub"] + left
        assert abs(dev["stroke_B"]) <= numerics["refine_sub"] + left
        assert abs(dev["theta_amp"]) <= numerics["refine_comm"] + left
        # Directions: empirical (measured 9e-7 rad; the major axis of a window that spans
        # a period to within one sample); the sweep moves them by 6e-3 rad.
        assert ddir <= 1e-5
        # Against the exact (continuous) steady state: Newmark's own error at h_max =
        # 0.5 ms, (omega h)^2 / 6 = 4.1e-4 above the support modes, within the 1e-3 the
        # FMU's defaults promise (README); its sign: the warped frequency is higher.
        for k in ("stroke_A", "stroke_B", "theta_amp"):
            assert -1e-3 < newmark[k] < 0.0


def test_stroke_at_A_falls_as_K_ay_falls(support):
    require_case1(support)
    strokes = [r["stroke_A"] for r in support["lin"]]
    closed = [r["closed"]["stroke_A"] for r in support["lin"]]
    drops = -np.diff(strokes) / strokes[0]
    print("stroke A (mm): " + ", ".join(f"{s:.0%} {v * 1e3:.4f}" for s, v in zip(support["shares"], strokes))
          + f"; relative drops {', '.join(f'{d:.2e}' for d in drops)}")
    # Each drop (2.6e-3 for 30 % of K_ay) is > 1000 times the FMU's agreement with the
    # closed form (test above, < 1e-6): the order is not an artefact.
    assert np.all(drops > 1e-4)
    assert np.all(np.diff(closed) < 0)


def test_weakened_support_nonlinear_close_to_linear(support, numerics):
    require_case1(support)
    w = support["weakest"]
    lin, nl = support["rows"][(w, False)], support["rows"][(w, True)]
    theta = lin["theta_amp"]
    # The nonlinear terms are second order in theta (theta^2 = 3.7e-8 at 1.9e-4 rad); the
    # nonlinear run starts on the linear steady state, 2.2e-4 off after 3 s (README,
    # bench/fidelity.py at 3 s), which decays with the slowest mode; theta is read from
    # the 1 ms samples.
    bound = (10 * theta ** 2 + transient_bound(lin, support["stop"], 2.2e-4, since=3.0)
             + 2 * numerics["refine_comm"])
    dev = {k: nl[k] / lin[k] - 1.0 for k in ("stroke_A", "stroke_B", "theta_amp")}
    ddir = max(abs(nl[k] - lin[k]) for k in ("dir_A", "dir_B"))
    print(f"{w:.0%}: nonlinear / linear - 1: stroke A {dev['stroke_A']:.1e}, B {dev['stroke_B']:.1e}, "
          f"theta {dev['theta_amp']:.1e} (bound {bound:.1e}); directions {ddir:.1e} rad")
    for k, v in dev.items():
        assert abs(v) <= bound, k
    # The rotation moves the support points by r (1 - cos theta) ~ 2 m * theta^2 / 2 against
    # a semi-axis of 4.6 mm: directions within 10 times that ratio.
    assert ddir <= 10 * (2.0 * theta ** 2 / 2) / 4.6e-3


# ----------------------------------------------------------------- one hour, shortened
@pytest.fixture(scope="module")
def hour():
    oh = load_example("one_hour")
    return oh.main(["--duration", "120", "--window", "60", "--fmu", str(built_fmu()), "--quiet",
                    "--set", "ore_mode=1"])


def test_one_hour_shortened_stroke_does_not_drift(hour):
    m = hour["minutes"]
    print(f"{hour['n_steps']} steps in {hour['wall_s']:.1f} s; mean x {m['x'][0]:.2e} -> {m['x'][1]:.2e} m, "
          f"y {m['y'][0]:.2e} -> {m['y'][1]:.2e} m, theta {m['theta'][0]:.2e} -> {m['theta'][1]:.2e} rad; "
          f"stroke A {m['stroke_A'][0] * 1e3:.7f} -> {m['stroke_A'][1] * 1e3:.7f} mm, "
          f"B {m['stroke_B'][0] * 1e3:.7f} -> {m['stroke_B'][1] * 1e3:.7f} mm")
    assert hour["n_steps"] == 120_000
    # The FMU's stroke in the first and the last minute (medians of the per-step outputs,
    # robust to the window-edge dips). Case 1: a time-invariant run from its steady state
    # repeats itself every period; the first minute's median sits near t = 30 s, where
    # the start-up transient (4e-4 at t = 0, time constant 2.8 s) is below 1e-8; 1e-6 is
    # 7 times the stroke window's refinement error (1.4e-7). Case 2: the default's
    # production-feed table repeats every 235 periods (14.9 s), a minute holds 4.0 of
    # those, and the per-step stroke varies by +-2 % with the bed's fluctuations in the
    # table, so two minutes' medians differ by what the table's slow variation leaves:
    # measured over the full hour 7.5e-5 (A) and 1.1e-4 (B) (on the coarse table, 597
    # periods: 2.2e-4 and 4.0e-4); bound 1e-3.
    bound = 1e-6 if hour["case"] != 2 else 1e-3
    for name in ("stroke_A", "stroke_B"):
        first, last, _ = m[name]
        assert abs(last / first - 1.0) < bound, name


def test_one_hour_shortened_mean_position_does_not_drift(hour):
    m = hour["minutes"]
    if hour["case"] != 1 or hour["nonlinear"]:
        pytest.skip(f"ore_mode {hour['case']}, nonlinear {hour['nonlinear']}: the zero mean "
                    "position below is Case 1's linear model's")
    share = 4.2e-4 * 2.8 / 60.0
    print(f"last minute's mean x {m['x'][1]:.1e} m, y {m['y'][1]:.1e} m, theta {m['theta'][1]:.1e} rad; "
          f"drift from the first minute x {m['x'][2]:.1e} m, y {m['y'][2]:.1e} m, theta "
          f"{m['theta'][2]:.1e} rad (bounds {share * 3.7e-3:.1e} m, {share * 1.9e-4:.1e} rad)")
    # Case 1, linear: no static load, so the mean over whole periods (63 per block) of the
    # settled response is zero up to the round-off of 4000-term sums of a 4 mm signal
    # (4000 * 1.1e-16 * 4e-3 m = 2e-15 m).
    for name in ("x", "y"):
        assert abs(m[name][1]) < 1e-13, name
    assert abs(m["theta"][1]) < 1e-15
    # The first minute holds the start-up transient (the exact steady state the FMU
    # starts on is 4.2e-4 off Newmark's): its mean over the minute is at most that part
    # of the 3.7 mm (x) and 1.9e-4 rad (theta) amplitudes, times tau / 60 s (share).
    assert abs(m["x"][2]) < share * 3.7e-3
    assert abs(m["y"][2]) < share * 3.7e-3
    assert abs(m["theta"][2]) < share * 1.9e-4


def test_one_hour_shortened_has_no_memory_growth(hour):
    m = hour["minutes"]
    (r0, r1, dr), (b0, b1, db) = m["rss"], m["blocks"]
    print(f"resident set {r0 / 2**20:.2f} -> {r1 / 2**20:.2f} MB ({dr / 2**20:+.2f} MB), allocated "
          f"blocks {b0:.0f} -> {b1:.0f} ({db:+.0f}) from 60 s to 120 s (60 000 steps); peak "
          f"{hour['peak_rss'] / 2**20:.1f} MB")
    # Measured after a full collection at 60 s and at 120 s. A Python object kept per step
    # would add 60 000 blocks (and about 2 MB for a float and its list slot); the count
    # moved by +50..+160 in repeated runs (caches filling), the resident set by -0.5..+0.5
    # MB (allocator arenas).
    assert db < 5000
    assert dr < 2 * 2**20
