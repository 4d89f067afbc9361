"""Work-precision chart, scene (a): linear model, Case 1, against the closed-form steady state.

Every method is used as the FMU uses its integrator: advanced one communication step
(H = 1 ms) at a time from the periodic steady state, over 2 s. Errors are on what users
read at support A over the last excitation period: stroke, direction, theta amplitude and
the peak-to-peak vertical support force. CPU time is the median of REPEATS runs.

    python bench/work_precision.py     -> docs/work_precision_case1.png and .csv
"""
from __future__ import annotations

import math
import statistics
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen import orbit
from vibscreen.steady_state import periodic_steady_state

DOCS = Path(__file__).resolve().parents[1] / "docs"
P = loaded_screen(reference_empty_screen(), TABLE4_ORE)
MODEL = ScreenModel(P)
SS = periodic_steady_state(MODEL, P.F, P.omega)
T = 1.0 / P.f
H = 1e-3
T_END = 2.0
REPEATS = 3
LOAD = Load(lambda t: P.F * np.sin(P.omega * t))


def user_quantities(q, v):
    """stroke A (m), direction A (rad), theta amplitude (rad), p-p vertical force at A (N)."""
    s, ang = orbit.stroke(MODEL.support_motion(q, v, False)["A"][0])
    F = MODEL.support_forces_on_foundation(q, v, False)["A"][:, 1]
    return np.array([s, ang, orbit.theta_amplitude(q[:, 2]), orbit.peak_to_peak(F)])


def exact():
    t = np.linspace(0.0, T, 4001)
    return user_quantities(SS.q(t), SS.v(t))


EXACT = exact()
N_STEPS = int(round(T_END / H))
SAMPLES_PER_STEP = 8          # samples in the last period for the scipy runs (dense output)


def errors(q, v):
    got = user_quantities(q, v)
    rel = np.abs(got - EXACT) / np.abs(EXACT)
    rel[1] = abs(got[1] - EXACT[1])          # direction: absolute, rad
    return rel


def run_newmark(scheme, h_max):
    integ = Integrator(MODEL, scheme, h_max)
    state = integ.initial_state(0.0, SS.q(0.0), SS.v(0.0), LOAD)
    keep = []
    start = time.process_time()
    for k in range(N_STEPS):
        if T_END - state.t < T + 2 * H:
            state, (t, Z) = integ.advance(state, H, LOAD, record=True)
            keep.append(Z)
        else:
            state = integ.advance(state, H, LOAD)
    cpu = time.process_time() - start
    Z = np.vstack(keep)
    n_last = int(math.ceil(T / (H / math.ceil(H / h_max - 1e-9)))) + 1
    Z = Z[-n_last:]
    return cpu, errors(Z[:, 0:3], Z[:, 3:6])


def run_scipy(method, rtol):
    Minv = 1.0 / np.array(MODEL.mass_diagonal)
    K, C, e = MODEL.K, MODEL.C, MODEL.force_direction

    def rhs(t, z):
        return np.concatenate((z[3:], Minv * (P.F * math.sin(P.omega * t) * e - C @ z[3:] - K @ z[:3])))

    z = np.concatenate((SS.q(0.0), SS.v(0.0)))
    keep = []
    start = time.process_time()
    for k in range(N_STEPS):
        t0 = k * H
        last = T_END - t0 < T + 2 * H
        sol = solve_ivp(rhs, (t0, t0 + H), z, method=method, rtol=rtol, atol=rtol * 1e-6,
                        t_eval=np.linspace(t0, t0 + H, SAMPLES_PER_STEP + 1)[1:] if last else None)
        z = sol.y[:, -1]
        if last:
            keep.append(sol.y.T)
    cpu = time.process_time() - start
    Y = np.vstack(keep)[-(int(T / H * SAMPLES_PER_STEP) + 1):]
    return cpu, errors(Y[:, 0:3], Y[:, 3:6])


def median_run(fn, *args):
    results = [fn(*args) for _ in range(REPEATS)]
    return statistics.median(r[0] for r in results), results[0][1]


def main():
    rows = []
    for scheme in (Scheme.average_acceleration(), Scheme.linear_acceleration(), Scheme.hht(0.8),
                   Scheme.generalized_alpha(0.8)):
        for h_max in (1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5):
            cpu, err = median_run(run_newmark, scheme, h_max)
            rows.append((scheme.name, f"h_max={h_max:g}", cpu, *err))
    for method in ("RK45", "DOP853", "LSODA", "Radau"):
        for rtol in (1e-3, 1e-5, 1e-7, 1e-9):
            cpu, err = median_run(run_scipy, method, rtol)
            rows.append((f"scipy {method}", f"rtol={rtol:g}", cpu, *err))
    DOCS.mkdir(exist_ok=True)
    tmp = DOCS / "work_precision_case1.csv.tmp"
    with tmp.open("w") as fh:
        fh.write(f"# scene (a): linear, Case 1, {T_END:g} s from the steady state, advanced per "
                 f"communication step H = {H:g} s; errors at support A over the last period; "
                 f"CPU median of {REPEATS}\n")
        fh.write("method,setting,cpu_s,stroke_rel_err,direction_abs_err_rad,theta_amp_rel_err,"
                 "force_y_pp_rel_err\n")
        for r in rows:
            fh.write(f"{r[0].replace(',', ';')},{r[1]},{r[2]:.6g},{r[3]:.6g},{r[4]:.6g},{r[5]:.6g},{r[6]:.6g}\n")
    tmp.replace(DOCS / "work_precision_case1.csv")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for name in dict.fromkeys(r[0] for r in rows):
        pts = [(r[2], max(r[3], 1e-12)) for r in rows if r[0] == name]
        ax.loglog(*zip(*pts), "o-" if name.startswith("scipy") else "s-", label=name, ms=4)
    ax.axhline(1e-4, color="gray", ls=":", lw=1)
    ax.set_xlabel("CPU time for 2 s simulated, per 1 ms communication steps (s)")
    ax.set_ylabel("relative stroke error at support A")
    ax.set_title("Work-precision, linear model, Case 1 (closed-form reference)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(DOCS / "work_precision_case1.png", dpi=120)

    print(f"{'method':34s} {'setting':16s} {'CPU s':>8s} {'stroke':>9s} {'dir rad':>9s} {'theta':>9s} {'F_y pp':>9s}")
    for r in rows:
        print(f"{r[0]:34s} {r[1]:16s} {r[2]:8.4f} {r[3]:9.2e} {r[4]:9.2e} {r[5]:9.2e} {r[6]:9.2e}")
    best = {}
    for r in rows:
        if r[3] <= 1e-4:
            best[r[0]] = min(best.get(r[0], math.inf), r[2])
    ours = best.get(Scheme.average_acceleration().name, math.inf)
    scipy_best = min((v, k) for k, v in best.items() if k.startswith("scipy"))
    print(f"at a stroke error <= 1e-4: average acceleration {ours:.4f} s, best scipy "
          f"({scipy_best[1]}) {scipy_best[0]:.4f} s, ratio {scipy_best[0] / ours:.1f}")


if __name__ == "__main__":
    main()
