"""Start-up and shut-down through the support resonances, nonlinear model.

The unbalanced-mass exciter (m_u e = F / (2 pi f)^2 = 135 kg m) runs up from rest to
15.75 Hz in 4 s, runs 2 s, and coasts down to rest in 6 s. Between about 1.3 and 3.1 Hz it
passes the support modes, where the motion of the supports and the force on the
foundation peak although the exciter force is small there (it grows with speed squared).
Prints the peaks and writes docs/startup_shutdown.png.

    python examples/startup_shutdown.py [K_ay share, default 1.0]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from vibscreen import TABLE4_ORE, Integrator, Load, Scheme, ScreenModel, loaded_screen, reference_empty_screen
from vibscreen.excitation import SpeedProfile, UnbalancedMassExciter

DOCS = Path(__file__).resolve().parents[1] / "docs"


def main(argv):
    share = float(argv[0]) if argv else 1.0
    p = loaded_screen(reference_empty_screen(), TABLE4_ORE)
    p = p.replace(K_ay=share * p.K_ay)
    model = ScreenModel(p)
    profile = SpeedProfile([0.0, 4.0, 6.0, 12.0, 14.0], [0.0, p.omega, p.omega, 0.0, 0.0])
    exciter = UnbalancedMassExciter(p.F / p.omega ** 2, profile)
    load = Load(exciter.force)
    integ = Integrator(model, Scheme.average_acceleration(), 2.5e-4, nonlinear=True)
    state = integ.initial_state(0.0, np.zeros(3), np.zeros(3), load)
    _, (t, Z) = integ.advance(state, 14.0, load, record=True)
    motion = model.support_motion(Z[:, 0:3], Z[:, 3:6], True)
    forces = model.support_forces_on_foundation(Z[:, 0:3], Z[:, 3:6], True)
    speed_hz = profile.speed(t) / (2 * np.pi)

    nominal = (t > 5.0) & (t < 6.0)
    print(f"vertical spring at A: {share:.0%} of nominal; natural frequencies "
          + ", ".join(f"{f:.3f}" for f in model.natural_frequencies_hz()) + " Hz")
    print(f"{'':24s} {'|A.y| mm':>9s} {'|B.y| mm':>9s} {'|theta| rad':>12s} {'|F_A,y| kN':>11s} {'|F_B,y| kN':>11s}")
    for label, sel in (("at 15.75 Hz (5-6 s)", nominal), ("run-up (0-4 s)", t < 4.0),
                       ("coast-down (6-14 s)", t > 6.0)):
        print(f"{label:24s} {np.abs(motion['A'][0][sel, 1]).max() * 1e3:9.3f} "
              f"{np.abs(motion['B'][0][sel, 1]).max() * 1e3:9.3f} {np.abs(Z[sel, 2]).max():12.3e} "
              f"{np.abs(forces['A'][sel, 1]).max() / 1e3:11.1f} {np.abs(forces['B'][sel, 1]).max() / 1e3:11.1f}")
    k = np.argmax(np.abs(motion["A"][0][:, 1]) * (t > 6.0))
    print(f"largest vertical motion at A while coasting down: {abs(motion['A'][0][k, 1]) * 1e3:.2f} mm at "
          f"t = {t[k]:.2f} s, exciter at {speed_hz[k]:.2f} Hz")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    every = slice(None, None, 4)
    axes[0].plot(t[every], motion["A"][0][every, 1] * 1e3, lw=0.5, label="A.y")
    axes[0].plot(t[every], motion["B"][0][every, 1] * 1e3, lw=0.5, label="B.y", alpha=0.7)
    axes[0].set_ylabel("support y (mm)")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[1].plot(t[every], Z[every, 2] * 1e3, lw=0.5, color="C2")
    axes[1].set_ylabel("theta (mrad)")
    axes[2].plot(t[every], forces["A"][every, 1] / 1e3, lw=0.5, color="C3")
    axes[2].set_ylabel("F_A,y on foundation (kN)")
    axes[2].set_xlabel("t (s)")
    ax2 = axes[0].twinx()
    ax2.plot(t, speed_hz, color="k", lw=1)
    ax2.set_ylabel("exciter (Hz)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(f"Start-up and coast-down, nonlinear, K_ay at {share:.0%}")
    fig.tight_layout()
    DOCS.mkdir(exist_ok=True)
    fig.savefig(DOCS / "startup_shutdown.png", dpi=120)


if __name__ == "__main__":
    main(sys.argv[1:])
