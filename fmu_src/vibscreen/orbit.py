"""What users read off a run: support orbits, stroke and its direction, theta, spectra.

Stroke is the peak-to-peak motion of a support point along the major axis of its orbit
over whole excitation periods: for an elliptical orbit, twice the semi-major axis. The
major axis is the principal direction of the samples; the extremes of the projection are
refined with a parabola through the three samples around each, so the sampling step
costs O(h^3) instead of O(h^2) in the stroke.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["peak_to_peak", "stroke", "strokes", "theta_amplitude", "last_whole_periods",
           "amplitude_spectrum", "harmonic_amplitude"]


def _refined_extreme(y: np.ndarray, k: int) -> float:
    if 0 < k < y.size - 1:
        ym, y0, yp = y[k - 1], y[k], y[k + 1]
        curv = ym - 2.0 * y0 + yp
        if curv != 0.0:
            return y0 - 0.125 * (yp - ym) ** 2 / curv
    return float(y[k])


def peak_to_peak(y) -> float:
    """max - min of a sampled signal, each extreme refined by a parabola."""
    y = np.asarray(y, dtype=float)
    if y.size < 3:
        raise ValueError(f"peak_to_peak needs at least 3 samples, got {y.size}")
    return _refined_extreme(y, int(np.argmax(y))) - _refined_extreme(y, int(np.argmin(y)))


def stroke(xy) -> tuple[float, float]:
    """(stroke in m, direction of the major axis from horizontal in rad, in [0, pi)).

    ``xy`` is (N, 2): a support point's x and y over whole excitation periods.
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 3:
        raise ValueError(f"stroke needs (N >= 3, 2) samples, got shape {xy.shape}")
    return strokes(xy)[0]


def strokes(points) -> list[tuple[float, float]]:
    """``stroke`` of several points at once: ``points`` is (N, 2 k), x and y of each point.

    One pass over the samples for all points (the FMU reads out two supports every step).
    """
    pts = np.asarray(points, dtype=float)
    n, cols = pts.shape
    if n < 3 or cols % 2:
        raise ValueError(f"strokes needs (N >= 3, 2 k) samples, got shape {pts.shape}")
    d = pts - pts.sum(axis=0) * (1.0 / n)
    scatter = (d.T @ d).tolist()
    axes = np.zeros((cols, cols // 2))
    angles = []
    for i in range(cols // 2):
        sxx, sxy, syy = scatter[2 * i][2 * i], scatter[2 * i][2 * i + 1], scatter[2 * i + 1][2 * i + 1]
        # principal axis of the 2x2 scatter matrix in closed form
        angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
        axes[2 * i, i], axes[2 * i + 1, i] = math.cos(angle), math.sin(angle)
        angles.append(angle % math.pi)
    proj = d @ axes
    k_max, k_min = proj.argmax(axis=0).tolist(), proj.argmin(axis=0).tolist()
    return [(_refined_extreme(proj[:, i], k_max[i]) - _refined_extreme(proj[:, i], k_min[i]), angles[i])
            for i in range(cols // 2)]


def theta_amplitude(theta) -> float:
    """Half the peak-to-peak rotation, rad."""
    return 0.5 * peak_to_peak(theta)


def last_whole_periods(t, period_s: float, n_periods: int = 1):
    """Boolean mask of samples within the last n whole periods ending at t[-1]."""
    t = np.asarray(t, dtype=float)
    if t[-1] - t[0] < n_periods * period_s * (1 - 1e-9):
        raise ValueError(f"the record spans {t[-1] - t[0]:.6g} s, shorter than "
                         f"{n_periods} periods of {period_s:.6g} s")
    return t >= t[-1] - n_periods * period_s * (1 + 1e-12)


def amplitude_spectrum(signal, dt_s: float, running_speed_hz: float):
    """One-sided amplitude spectrum: (orders = f / running speed, amplitudes).

    The signal should span whole periods at uniform dt so that the running speed falls
    on a bin; the DC bin holds the mean, the others single amplitudes.
    """
    x = np.asarray(signal, dtype=float)
    n = x.size
    X = np.fft.rfft(x) / n
    amp = np.abs(X) * 2.0
    amp[0] /= 2.0
    if n % 2 == 0:
        amp[-1] /= 2.0
    freqs = np.fft.rfftfreq(n, dt_s)
    return freqs / running_speed_hz, amp


def harmonic_amplitude(t, signal, omega: float, order: int = 1) -> complex:
    """Complex amplitude c of the order-th harmonic by least squares: x ~ Im(c e^{i k w t})."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(signal, dtype=float)
    ph = order * omega * t
    A = np.column_stack((np.sin(ph), np.cos(ph), np.ones_like(t)))
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    return complex(coef[0], coef[1])
