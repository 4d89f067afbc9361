"""Spectral radius against omega h for every integrator offered (amplification matrix of
one undamped oscillator), with the theoretical limits of the conditionally stable ones.

    python bench/stability_map.py      -> docs/stability_map.png, docs/stability_map.csv
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vibscreen.integrators import Scheme, spectral_radius

DOCS = Path(__file__).resolve().parents[1] / "docs"
SCHEMES = [Scheme.average_acceleration(), Scheme.linear_acceleration(), Scheme.central_difference(),
           Scheme.newmark(0.6, 0.3025), Scheme.hht(0.8), Scheme.hht(0.5),
           Scheme.generalized_alpha(0.8), Scheme.generalized_alpha(0.5), Scheme.generalized_alpha(0.0)]


def main():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    omega_h = np.logspace(-2, 3, 400)
    rho = np.array([[spectral_radius(s, w) for w in omega_h] for s in SCHEMES])
    DOCS.mkdir(exist_ok=True)
    header = "omega_h," + ",".join(s.name.replace(",", ";") for s in SCHEMES)
    tmp = DOCS / "stability_map.csv.tmp"
    np.savetxt(tmp, np.column_stack((omega_h, rho.T)), delimiter=",", header=header, comments="")
    tmp.replace(DOCS / "stability_map.csv")
    fig, ax = plt.subplots(figsize=(8, 5))
    for s, r in zip(SCHEMES, rho):
        ax.semilogx(omega_h, np.minimum(r, 2.0), label=s.name)
    for lim, txt, x_text, y_text in ((2.0, "central difference: 2", 0.35, 1.85),
                                     (2 * math.sqrt(3), "linear acceleration: 2$\\sqrt{3}$", 4.5, 1.6)):
        ax.axvline(lim, color="gray", ls=":", lw=1)
        ax.text(x_text, y_text, txt, fontsize=8, color="gray")
    ax.set_xlabel("$\\omega h$")
    ax.set_ylabel("spectral radius (clipped at 2)")
    ax.set_ylim(0, 2.0)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Spectral radius of the amplification matrix, undamped oscillator")
    fig.tight_layout()
    fig.savefig(DOCS / "stability_map.png", dpi=120)
    for s, r in zip(SCHEMES, rho):
        unstable = omega_h[r > 1 + 1e-9]
        print(f"{s.name:40s} rho(omega h = 1000) = {r[-1]:.4f}; "
              + (f"unstable from omega h = {unstable[0]:.3f}" if unstable.size else "stable on the whole range"))


if __name__ == "__main__":
    main()
