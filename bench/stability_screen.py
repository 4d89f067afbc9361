"""Where the methods fail on the screen itself, and what the component does then.

1. Conditionally stable schemes (central difference, linear acceleration) on the undamped
   reference screen and on a stiffened one (supports 100x stiffer, as a stiff added
   contact would make them): the step at which a 2 s run first grows beyond 1000x its start,
   found by bisection, against the theoretical 2 / omega_max and 2 sqrt(3) / omega_max.
2. The nonlinear model with large steps during a start-up (unbalanced mass run up from 0 to
   15.75 Hz in 4 s, with 20x the nominal unbalance so that the screen rocks hard, and with
   1000x so that it would tip over): for each step, whether the run finished and its error
   against a fine run, or the error the component reported.

    python bench/stability_screen.py     -> docs/stability_screen.csv and a printed table
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vibscreen import (TABLE4_ORE, DivergenceError, Integrator, Load, Scheme, ScreenModel, SimulationError,
                       loaded_screen, reference_empty_screen)
from vibscreen.excitation import SpeedProfile, UnbalancedMassExciter

DOCS = Path(__file__).resolve().parents[1] / "docs"
BASE = loaded_screen(reference_empty_screen(), TABLE4_ORE).replace(C_ax=0.0, C_bx=0.0, C_ay=0.0, C_by=0.0)


def grows(model, scheme, h, t_end=2.0):
    integ = Integrator(model, scheme, h)
    state = integ.initial_state(0.0, [1e-3, 1e-3, 1e-4], [0.0, 0.0, 0.0], Load())
    try:
        _, (t, Z) = integ.advance(state, max(t_end, 400 * h), Load(), record=True)
    except DivergenceError:
        return True
    return np.max(np.abs(Z[:, 0:3])) > 1.0        # 1000x the initial 1 mm


def measured_threshold(model, scheme, h_lo, h_hi):
    for _ in range(40):
        mid = math.sqrt(h_lo * h_hi)
        if grows(model, scheme, mid):
            h_hi = mid
        else:
            h_lo = mid
    return math.sqrt(h_lo * h_hi)


def conditional_stability():
    rows = []
    for label, stiff in (("reference screen", 1.0), ("supports 100x stiffer", 100.0)):
        p = BASE.replace(K_ax=stiff * BASE.K_ax, K_bx=stiff * BASE.K_bx, K_ay=stiff * BASE.K_ay,
                         K_by=stiff * BASE.K_by)
        model = ScreenModel(p)
        w_max = 2 * math.pi * model.natural_frequencies_hz()[-1]
        for scheme, limit in ((Scheme.central_difference(), 2.0),
                              (Scheme.linear_acceleration(), 2.0 * math.sqrt(3.0))):
            h_theory = limit / w_max
            h_found = measured_threshold(model, scheme, 0.5 * h_theory, 2.0 * h_theory)
            rows.append((label, scheme.name, w_max, h_theory, h_found, h_found / h_theory - 1))
    print(f"{'screen':24s} {'scheme':22s} {'omega_max':>10s} {'h theory s':>11s} {'h measured':>11s} {'diff':>8s}")
    for r in rows:
        print(f"{r[0]:24s} {r[1]:22s} {r[2]:10.3f} {r[3]:11.5g} {r[4]:11.5g} {r[5]*100:7.2f}%")
    return rows


def large_step_startup(unbalance_scale):
    p = loaded_screen(reference_empty_screen(), TABLE4_ORE)
    model = ScreenModel(p)
    ex = UnbalancedMassExciter(unbalance_scale * p.unbalance_kg_m, SpeedProfile.ramp(0.0, 4.0, p.omega))
    load = Load(ex.force)
    H = 0.02            # communication step: 20 ms

    def run(scheme, h):
        integ = Integrator(model, scheme, h, nonlinear=True)
        state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
        out = []
        for _ in range(int(round(5.0 / H))):
            state = integ.advance(state, H, load)
            out.append(state.q.copy())
        return np.array(out)

    try:
        fine = run(Scheme.average_acceleration(), 1e-4)
    except SimulationError as e:
        fine = None
        print(f"\nunbalance x{unbalance_scale:g}: the fine run (h = 1e-4 s) is rejected too: {e}")
    rows = []
    for scheme in (Scheme.average_acceleration(), Scheme.hht(0.8), Scheme.generalized_alpha(0.8)):
        for h in (1e-3, 5e-3, 1e-2, 2e-2):
            try:
                q = run(scheme, h)
                err = np.max(np.abs(q - fine), axis=0) / np.max(np.abs(fine), axis=0)
                rows.append((unbalance_scale, scheme.name, h, "finished", f"{err.max():.2e}"))
            except SimulationError as e:
                rows.append((unbalance_scale, scheme.name, h, "reported", str(e).split(";")[0]))
        if fine is None:
            break
    theta = "rejected" if fine is None else f"theta up to {np.max(np.abs(fine[:, 2])):.3e} rad"
    print(f"\nnonlinear start-up with {unbalance_scale:g}x unbalance ({theta}), 20 ms communication steps:")
    for r in rows:
        print(f"  {r[1]:32s} h = {r[2]:<6g} {r[3]:9s} {r[4]}")
    return rows


def main():
    rows = conditional_stability()
    rows2 = large_step_startup(20.0) + large_step_startup(1000.0)
    DOCS.mkdir(exist_ok=True)
    path = DOCS / "stability_screen.csv"
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w") as fh:
        fh.write("# bench/stability_screen.py\nscreen,scheme,omega_max_rad_s,h_theory_s,h_measured_s,rel_diff\n")
        for r in rows:
            fh.write(f"{r[0]},{r[1]},{r[2]:.6g},{r[3]:.6g},{r[4]:.6g},{r[5]:.4g}\n")
        fh.write("unbalance_scale,scheme,h_s,outcome,max_rel_error_or_message\n")
        for r in rows2:
            fh.write(f"{r[0]:g},{r[1].replace(',', ';')},{r[2]:g},{r[3]},{r[4].replace(',', ';')}\n")
    tmp.replace(path)


if __name__ == "__main__":
    main()
