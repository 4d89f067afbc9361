"""What users read off a run: support orbits, stroke and its direction, theta, spectra.

Stroke is the peak-to-peak motion of a support point along the major axis of its orbit
over whole excitation periods: for an elliptical orbit, twice the semi-major axis. The
major axis is the principal direction of the samples; the extremes of the projection are
refined with a parabola through the three samples around each (the three nearest inside
the window at an edge), so the sampling step costs O(h^3) instead of O(h^2) in the stroke.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["peak_to_peak", "stroke", "strokes", "principal_angle", "refined_extreme", "parabola_vertex",
           "edge_extreme", "edge_extremes", "theta_amplitude", "last_whole_periods",
           "amplitude_spectrum", "harmonic_amplitude"]


def refined_extreme(y, k: int, sign: float, before: float | None = None) -> float:
    """The maximum (sign +1) or minimum (-1) found at sample k of y, refined by a parabola.

    Centred on k where both neighbours exist (``before``: the sample preceding y[0], from
    outside the window, when the caller has it). At an edge without its outer neighbour
    the parabola through the three nearest samples on the inner side is searched up to one
    sample beyond the edge: a one-period window cuts the orbit somewhere, and an extreme
    just past the cut would otherwise cost O(h^2) instead of O(h^3). ``y`` is any indexable
    sequence (the stroke window passes a column view, reading only the samples it needs).
    """
    n = len(y)
    # The outside sample helps only where the edge sample is an extreme of the three (in a
    # transient the orbit still grows or shrinks past the window's edge).
    if 0 < k < n - 1 or (k == 0 and before is not None and n > 1
                         and sign * (y[0] - before) >= 0.0):
        return parabola_vertex(float(y[k - 1] if k > 0 else before), float(y[k]),
                               float(y[k + 1]))
    if n < 3:
        return float(y[k])
    step = 1 if k == 0 else -1
    return edge_extreme(float(y[k]), float(y[k + step]), float(y[k + 2 * step]), sign)


def parabola_vertex(ym: float, y0: float, yp: float) -> float:
    """The extreme of the parabola through three equally spaced samples (y0 if they lie on
    a line), plain floats."""
    curv = ym - 2.0 * y0 + yp
    return y0 - 0.125 * (yp - ym) ** 2 / curv if curv != 0.0 else y0


def edge_extreme(y0: float, y1: float, y2: float, sign: float) -> float:
    """Extreme (sign +1: max, -1: min) over -1 <= s <= 1 of the parabola through samples at
    s = 0, -1, -2 (the true extreme lies within a sample of the edge sample, on either
    side). Continuous in the samples (no accept/reject switch). Plain floats; the same
    rule on arrays is ``edge_extremes``."""
    z0, z1, z2 = sign * y0, sign * y1, sign * y2
    c = z0 - 2.0 * z1 + z2
    b = 0.5 * (3.0 * z0 - 4.0 * z1 + z2)
    best = max(z0, z0 + b + 0.5 * c)
    if c < 0.0 and abs(b) < -c:
        best = max(best, z0 - 0.5 * b * b / c)
    return sign * best


def edge_extremes(y0, y1, y2, sign):
    """``edge_extreme`` elementwise on arrays (the vectorised stroke window)."""
    z0, z1, z2 = sign * y0, sign * y1, sign * y2
    c = z0 - 2.0 * z1 + z2
    b = 0.5 * (3.0 * z0 - 4.0 * z1 + z2)
    best = np.maximum(z0, z0 + b + 0.5 * c)
    inside = (c < 0.0) & (np.abs(b) < -c)
    vertex = z0 - 0.5 * b * b / np.where(inside, c, -1.0)
    return sign * np.where(inside, np.maximum(best, vertex), best)


def peak_to_peak(y) -> float:
    """max - min of a sampled signal, each extreme refined by a parabola."""
    y = np.asarray(y, dtype=float)
    if y.size < 3:
        raise ValueError(f"peak_to_peak needs at least 3 samples, got {y.size}")
    return refined_extreme(y, int(np.argmax(y)), 1.0) - refined_extreme(y, int(np.argmin(y)), -1.0)


def stroke(xy) -> tuple[float, float]:
    """(stroke in m, direction of the major axis from horizontal in rad, in [0, pi)).

    ``xy`` is (N, 2): a support point's x and y over whole excitation periods.
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] < 3:
        raise ValueError(f"stroke needs (N >= 3, 2) samples, got shape {xy.shape}")
    return strokes(xy)[0]


def strokes(points, before=None) -> list[tuple[float, float]]:
    """``stroke`` of several points at once: ``points`` is (N, 2 k), x and y of each point.

    One pass over the samples for all points (the FMU reads out two supports every step).
    ``before`` (2 k,) is the sample just before the window, if the caller keeps it: it only
    refines an extreme found at the window's first sample.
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
        angle = principal_angle(scatter[2 * i][2 * i], scatter[2 * i][2 * i + 1],
                                scatter[2 * i + 1][2 * i + 1])
        axes[2 * i, i], axes[2 * i + 1, i] = math.cos(angle), math.sin(angle)
        angles.append(angle % math.pi)
    proj = d @ axes
    lead = [None] * (cols // 2)
    if before is not None:
        lead = ((np.asarray(before, dtype=float) - pts.sum(axis=0) * (1.0 / n)) @ axes).tolist()
    k_max, k_min = proj.argmax(axis=0).tolist(), proj.argmin(axis=0).tolist()
    return [(refined_extreme(proj[:, i], k_max[i], 1.0, lead[i])
             - refined_extreme(proj[:, i], k_min[i], -1.0, lead[i]), angles[i])
            for i in range(cols // 2)]


def principal_angle(sxx: float, sxy: float, syy: float) -> float:
    """Direction (rad, from x) of the major axis of a 2x2 scatter matrix, in closed form."""
    return 0.5 * math.atan2(2.0 * sxy, sxx - syy)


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
