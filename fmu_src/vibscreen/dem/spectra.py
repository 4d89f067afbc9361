"""The force history's checks and spectrum: amplitudes at multiples of the running speed,
the mean vertical force against the ore's weight, and the PNG of both."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["spectrum_multiples", "weight_check", "plot_history"]




def spectrum_multiples(signal: np.ndarray, samples_per_period: int,
                       orders=(0.5, 1, 1.5, 2, 3, 4)) -> dict:
    """Single-sided amplitude at multiples of the running speed (window of whole periods,
    so every integer order sits on a bin; half orders need an even number of periods)."""
    n = signal.size
    n_periods = n // samples_per_period
    spec = np.fft.rfft(signal - signal.mean()) / n
    amp = 2.0 * np.abs(spec)
    out = {}
    for order in orders:
        k = order * n_periods
        if abs(k - round(k)) > 1e-9:
            continue
        k = int(round(k))
        if k < amp.size:
            out[f"{order:g}X"] = float(amp[k])
    k_max = int(np.argmax(amp[1:]) + 1)
    out["largest_order"] = k_max / n_periods
    out["largest_amplitude"] = float(amp[k_max])
    out["mean"] = float(signal.mean())
    return out


def weight_check(fy_dem_n: np.ndarray, ore_mass_kg: np.ndarray, g: float) -> dict:
    mean_fy = float(fy_dem_n.mean())
    weight = float(ore_mass_kg.mean() * g)
    return dict(mean_Fy_dem_N=mean_fy, ore_weight_N=weight,
                relative_error=(mean_fy + weight) / weight if weight > 0 else None,
                max_Fy_dem_N=float(fy_dem_n.max()),
                max_Fy_over_weight=float(fy_dem_n.max()) / weight if weight > 0 else None)


def plot_history(path: Path, t, fy, fx, m, spp: int, title: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 1, figsize=(9, 7))
    ax[0].plot(t, fy / 1e3, lw=0.6, label="F_y (model frame)")
    ax[0].plot(t, fx / 1e3, lw=0.6, label="F_x (model frame)")
    ax[0].set_xlabel("time in the window (s)")
    ax[0].set_ylabel("force, full machine (kN)")
    ax[0].legend(loc="upper right")
    ax[0].set_title(title)
    n = fy.size
    n_periods = n // spp
    amp = 2.0 * np.abs(np.fft.rfft(fy - fy.mean())) / n
    order = np.arange(amp.size) / n_periods
    keep = order <= 8.0
    ax[1].semilogy(order[keep][1:], amp[keep][1:] / 1e3, lw=0.8)
    ax[1].set_xlabel("frequency / running speed (15.75 Hz = 1X)")
    ax[1].set_ylabel("|F_y| amplitude (kN)")
    ax[1].grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fd, tmp = tempfile.mkstemp(dir=str(path.parent), prefix=".tmp_", suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110)
        os.chmod(tmp, 0o644)  # mkstemp makes it private; the figure is for everyone
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)
