"""Cost per internal step of the library's steppers, and the ratio to solve_ivp (DOP853).

Scene: the reference screen with Table 4's load (Case 1) at 15.75 Hz, started from the
closed-form periodic steady state, run for 2 s; the error is the relative error of the
stroke at support A over the last period against the closed-form stroke. For each
method the cheapest setting that reaches a stroke error of at most 1e-4 is timed (median
of several runs; this machine is shared, so read the ratios, not the times).

    python bench/bench_core.py
"""
from __future__ import annotations

import math
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen import orbit
from vibscreen.steady_state import periodic_steady_state

P = loaded_screen(reference_empty_screen(), TABLE4_ORE)
MODEL = ScreenModel(P)
SS = periodic_steady_state(MODEL, P.F, P.omega)
T = 1.0 / P.f
T_END = 2.0
TARGET = 1e-4
REPEATS = 5


def exact_stroke():
    t = np.linspace(0.0, T, 4001)
    return orbit.stroke(MODEL.support_motion(SS.q(t), SS.v(t), False)["A"][0])[0]


STROKE = exact_stroke()
LOAD = Load(lambda t: P.F * np.sin(P.omega * t))


def newmark(h, nonlinear, reference=None):
    integ = Integrator(MODEL, Scheme.average_acceleration(), h, nonlinear=nonlinear)
    state = integ.initial_state(0.0, SS.q(0.0), SS.v(0.0), LOAD)
    start = time.process_time()
    # run to the last period without keeping the states, then record that period
    state = integ.advance(state, T_END - T, LOAD)
    _, (t, Z) = integ.advance(state, T, LOAD, record=True)
    cpu = time.process_time() - start
    s = orbit.stroke(MODEL.support_motion(Z[:, 0:3], Z[:, 3:6], nonlinear)["A"][0])[0]
    steps = int(round(T_END / integ.step_times(0.0, T)[0]))
    return cpu, abs(s / (reference or STROKE) - 1), steps




def dop853_run(rtol, nonlinear=False):
    """(CPU s, stroke at A over the last period in m, steps) of one solve_ivp call."""
    Minv = np.linalg.inv(MODEL.M)
    K, C, e = MODEL.K, MODEL.C, MODEL.force_direction

    if nonlinear:
        def rhs(t, z):
            f_int = MODEL.internal_force(z[:3], z[3:])[0]
            f_ext = MODEL.exciter_load(z[2], P.F * math.sin(P.omega * t))
            return np.concatenate((z[3:], Minv @ (np.array(f_ext) - np.array(f_int))))
    else:
        def rhs(t, z):
            q, v = z[:3], z[3:]
            return np.concatenate((v, Minv @ (P.F * math.sin(P.omega * t) * e - C @ v - K @ q)))

    t_eval = np.linspace(T_END - T, T_END, 257)
    z0 = np.concatenate((SS.q(0.0), SS.v(0.0)))
    start = time.process_time()
    sol = solve_ivp(rhs, (0.0, T_END), z0, method="DOP853", rtol=rtol, atol=rtol * 1e-3, t_eval=t_eval)
    cpu = time.process_time() - start
    q, v = sol.y[:3].T, sol.y[3:].T
    s = orbit.stroke(MODEL.support_motion(q, v, nonlinear)["A"][0])[0]
    return cpu, s, sol.nfev // 12      # DOP853 takes 12 evaluations per step


def dop853(rtol, nonlinear=False, reference=None):
    cpu, s, steps = dop853_run(rtol, nonlinear)
    return cpu, abs(s / (reference or STROKE) - 1), steps


def cheapest(run, settings):
    """First setting (coarse to fine) meeting the target, timed as a median."""
    for setting in settings:
        _, err, _ = run(setting)
        if err <= TARGET:
            times = []
            for _ in range(REPEATS):
                cpu, err, steps = run(setting)
                times.append(cpu)
            return setting, err, statistics.median(times), steps
    raise RuntimeError(f"no setting of {settings} reached a stroke error of {TARGET}")


def main():
    periods = [64, 96, 128, 181, 256, 362, 512]
    rows = []
    # The nonlinear model's stroke differs from the linear closed form by ~2e-4 (the
    # exciter turns with the body); its reference is DOP853 at rtol 1e-12 on its equations.
    nl_stroke = dop853_run(1e-12, nonlinear=True)[1]
    rtols = [10.0 ** -k for k in range(3, 13)]
    for name, fn, base_fn in (
            ("linear", lambda n: newmark(T / n, False), lambda r: dop853(r)),
            ("nonlinear", lambda n: newmark(T / n, True, nl_stroke), lambda r: dop853(r, True, nl_stroke))):
        n, err, cpu, steps = cheapest(fn, periods)
        rtol, err_b, cpu_b, steps_b = cheapest(base_fn, rtols)
        rows.append((f"Newmark avg. acc., {name}", f"h = T/{n}", err, cpu, steps, cpu_b))
        rows.append((f"scipy DOP853, {name}", f"rtol = {rtol:g}", err_b, cpu_b, steps_b, cpu_b))
    print(f"stroke at A (closed form): {STROKE * 1e3:.6f} mm; target relative error {TARGET:g}; "
          f"{T_END:g} s simulated; median of {REPEATS} runs (CPU time)")
    print(f"{'method':32s} {'setting':14s} {'stroke err':>11s} {'CPU s':>9s} {'steps':>7s} "
          f"{'us/step':>9s} {'DOP853 / this':>14s}")
    for name, setting, err, cpu, steps, base in rows:
        print(f"{name:32s} {setting:14s} {err:11.2e} {cpu:9.4f} {steps:7d} {cpu / steps * 1e6:9.3f} "
              f"{base / cpu:14.1f}")


if __name__ == "__main__":
    main()
