"""A weakened spring: how stroke, direction and rotation change when a support softens.

The loaded reference screen (Case 1, Table 4) with the vertical spring at A (discharge
end) at 100 %, 80 %, 60 % and 40 % of its stiffness: the linear periodic steady state in
closed form, checked against a nonlinear run at the weakest spring. Prints a table and
writes docs/weakened_support.png (orbits of A and B).

    python examples/weakened_support.py
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen import orbit
from vibscreen.steady_state import periodic_steady_state

DOCS = Path(__file__).resolve().parents[1] / "docs"


def steady_orbits(params, n=721):
    model = ScreenModel(params)
    ss = periodic_steady_state(model, params.F, params.omega)
    t = np.linspace(0.0, 1.0 / params.f, n)
    q, v = ss.q(t), ss.v(t)
    return model, q, model.support_motion(q, v, False), model.support_forces_on_foundation(q, v, False)


def main():
    base = loaded_screen(reference_empty_screen(), TABLE4_ORE)
    rows = []
    orbits = {}
    for share in (1.0, 0.8, 0.6, 0.4):
        p = base.replace(K_ay=share * base.K_ay)
        model, q, motion, forces = steady_orbits(p)
        sA, angA = orbit.stroke(motion["A"][0])
        sB, angB = orbit.stroke(motion["B"][0])
        rows.append((share, sA * 1e3, math.degrees(angA), sB * 1e3, math.degrees(angB),
                     orbit.theta_amplitude(q[:, 2]), orbit.peak_to_peak(forces["A"][:, 1]) / 1e3,
                     model.natural_frequencies_hz()))
        orbits[share] = motion
    print(f"{'K_ay share':>10s} {'stroke A mm':>12s} {'dir A deg':>10s} {'stroke B mm':>12s} {'dir B deg':>10s} "
          f"{'theta amp rad':>14s} {'F_A,y pp kN':>12s}  natural frequencies Hz")
    for r in rows:
        print(f"{r[0]:10.0%} {r[1]:12.4f} {r[2]:10.2f} {r[3]:12.4f} {r[4]:10.2f} {r[5]:14.3e} {r[6]:12.2f}  "
              + ", ".join(f"{f:.3f}" for f in r[7]))

    # The linear model is enough here: check the weakest spring with the nonlinear model.
    weak = base.replace(K_ay=0.4 * base.K_ay)
    model = ScreenModel(weak)
    ss = periodic_steady_state(model, weak.F, weak.omega)
    integ = Integrator(model, Scheme.average_acceleration(), 2.5e-4, nonlinear=True)
    load = Load(lambda t: weak.F * np.sin(weak.omega * t))
    state = integ.initial_state(0.0, ss.q(0.0), ss.v(0.0), load)
    state = integ.advance(state, 3.0, load)
    _, (t, Z) = integ.advance(state, 1.0 / weak.f, load, record=True)
    sA_nl = orbit.stroke(model.support_motion(Z[:, 0:3], Z[:, 3:6], True)["A"][0])[0]
    print(f"K_ay at 40 %: nonlinear stroke at A {sA_nl * 1e3:.4f} mm against linear {rows[-1][1]:.4f} mm "
          f"({(sA_nl * 1e3 / rows[-1][1] - 1) * 100:+.3f} %)")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    for ax, name in zip(axes, ("A", "B")):
        for share, motion in orbits.items():
            u = motion[name][0] * 1e3
            ax.plot(u[:, 0], u[:, 1], label=f"K_ay at {share:.0%}")
        ax.set_aspect("equal")
        ax.set_title(f"support {name}")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Steady orbits with a weakened vertical spring at A (Case 1, 15.75 Hz)")
    fig.tight_layout()
    DOCS.mkdir(exist_ok=True)
    fig.savefig(DOCS / "weakened_support.png", dpi=120)


if __name__ == "__main__":
    main()
