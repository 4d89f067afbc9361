"""The stroke window: the support points over the last excitation period, and their strokes.

``stroke_A``, ``stroke_B`` and ``stroke_angle_A`` are read off the orbit of each support
point over the last whole excitation period (2 pi of exciter phase), sampled at every
internal substep (``orbit.strokes``: major axis of the scatter, extremes refined by a
parabola). Two forms of one rule, tested against each other and against orbit.strokes:

- ``StrokeWindow``: the window of a running screen, updated once per step: the kernel's
  ``StrokeWindowCore`` (vibscreen/kernel.py), whose scatter comes from running sums
  (samples enter and leave, O(1) each) so that only the extremes need a pass over the
  period. Its state is plain data (``snapshot``).
- ``window_strokes``: the strokes after each of many steps at once, from the window before
  them and all their samples (what a plan computes), with prefix sums and sliding views.
  It agrees with StrokeWindow to round-off (1e-15 of the stroke), not bitwise: its sums
  are taken in another order.

Window rules (both): samples are kept a little longer than one period (so that the
period's first sample is never dropped, and the sample before it is at hand for the
parabola at that edge), at most ``WINDOW_CAP`` of them; a stroke needs
``WINDOW_MIN_SAMPLES`` samples spanning a whole period, else it is 0.
"""
from __future__ import annotations

import math

import numpy as np

from . import orbit
from .native import kernel

__all__ = ["StrokeWindow", "window_strokes", "WINDOW_CAP", "WINDOW_KEEP_RAD",
           "WINDOW_MIN_SAMPLES", "SNAPSHOT_VERSION"]

# The window holds at most this many substep samples (memory bound); one excitation
# period must fit, which ScreenSimulation checks against h_max and f.
WINDOW_CAP = 65536
TWO_PI = 2.0 * math.pi
WINDOW_KEEP_RAD = TWO_PI * (1 + 1e-3)
WINDOW_MIN_SAMPLES = 8
# Running sums are recomputed from the samples (and re-centred on their mean) after this
# many samples have entered: their round-off then cannot build up over a long run.
_RESUM_EVERY = 8192
SNAPSHOT_VERSION = 1


def _check_version(snap: dict):
    if snap.get("version") != SNAPSHOT_VERSION:
        raise ValueError(f"stroke window snapshot version {snap.get('version')!r} is "
                         f"invalid: expected {SNAPSHOT_VERSION}")


class StrokeWindow:
    """The stroke window of a running screen: kernel.StrokeWindowCore with the window's
    rules, its samples as arrays and its state as plain data. ``add``, ``strokes`` and
    ``full`` are the core's own methods (no Python frame per call where it is compiled)."""

    def __init__(self):
        self._core = core = kernel.StrokeWindowCore(WINDOW_CAP, WINDOW_KEEP_RAD,
                                                    WINDOW_MIN_SAMPLES, _RESUM_EVERY)
        self.add = core.add
        self.strokes = core.strokes
        self.full = core.full

    @property
    def phase(self) -> np.ndarray:
        """Phases of the kept samples (rad), oldest first."""
        return np.array(self._core.export()[0], dtype=float)

    @property
    def points(self) -> np.ndarray:
        """The kept samples (N, 4): A.x, A.y, B.x, B.y in m."""
        return np.array(self._core.export()[1], dtype=float).reshape(-1, 4)

    def set_samples(self, phases, points):
        """Replace the window by these samples (a plan's window after a step)."""
        self._core.clear()
        self._core.add(np.asarray(phases, dtype=float).tolist(),
                       np.asarray(points, dtype=float).tolist())

    def snapshot(self) -> dict:
        """The window as plain data (lists and floats), for ``restore``: bitwise the same
        strokes afterwards, running sums included."""
        phase, flat, lo, centre, sums, since_resum, strokes = self._core.export()
        return dict(version=SNAPSHOT_VERSION, phase=phase,
                    points=[flat[i:i + 4] for i in range(0, len(flat), 4)], lo=lo,
                    centre=centre, sums=sums, since_resum=since_resum, strokes=strokes)

    def restore(self, snap: dict):
        _check_version(snap)
        n = len(snap["phase"])
        flat = np.asarray(snap["points"], dtype=float).reshape(n * 4).tolist()
        self._core.load([float(p) for p in snap["phase"]], flat, int(snap["lo"]),
                        [float(c) for c in snap["centre"]], [float(v) for v in snap["sums"]],
                        int(snap["since_resum"]), [float(v) for v in snap["strokes"]])


def window_strokes(phase: np.ndarray, points: np.ndarray, ends: np.ndarray):
    """StrokeWindow's strokes after each of several additions, vectorised.

    ``phase`` (P,) and ``points`` (P, 4) are the window before the additions followed by
    the new samples; ``ends[j]`` is the index of the last sample after addition j. Returns
    (strokes (n, 3): stroke_A, stroke_B in m and direction at A in rad, zero while the
    window spans less than one period; firsts (n,): first sample StrokeWindow would keep).
    Same rules as StrokeWindow and orbit.strokes, evaluated at once; the covariance comes
    from prefix sums and the major axis from the closed form of a 2x2 eigenproblem, which
    agree with orbit.strokes to round-off.
    """
    n = ends.size
    last = phase[ends]
    thr = np.searchsorted(phase, last - WINDOW_KEEP_RAD, side="left")
    firsts = np.maximum(np.maximum(thr - 1, 0), ends + 1 - WINDOW_CAP)
    full = (ends - firsts + 1 >= WINDOW_MIN_SAMPLES) & (last - phase[firsts] >= TWO_PI)
    out = np.zeros((n, 3))
    lo_all = np.maximum(np.searchsorted(phase, last - TWO_PI, side="left"), firsts)
    full &= (ends - lo_all + 1 >= 3)           # a stroke needs three samples in the period
    idx_full = np.flatnonzero(full)
    if idx_full.size == 0:
        return out, firsts
    e = ends[idx_full]
    lo = lo_all[idx_full]
    length = e - lo + 1
    cnt = length.astype(float)
    # Prefix sums of x, y, xx, xy, yy for both points, centred on the window's overall
    # mean first so that the differences do not cancel.
    centre = points.mean(axis=0)
    c = points - centre
    prods = np.column_stack((c, c[:, 0] * c[:, 0], c[:, 0] * c[:, 1], c[:, 1] * c[:, 1],
                             c[:, 2] * c[:, 2], c[:, 2] * c[:, 3], c[:, 3] * c[:, 3]))
    pref = np.vstack((np.zeros((1, prods.shape[1])), np.cumsum(prods, axis=0)))
    sums = pref[e + 1] - pref[lo]
    mean = sums[:, 0:4] / cnt[:, None]
    L = int(length.max())
    # Windows as rows of a sliding view ending at each window's last sample; a row's
    # first L - length entries lie before its window and are overwritten with the
    # window's first projection (a repeated sample changes neither extreme; indices
    # found there are moved to the window's first sample, an edge, as orbit.stroke has it).
    pad = max(0, L - 1 - int(e.min()))
    start = e - L + 1 + pad
    skip = L - length
    any_skip = bool(skip.any())
    lead = lo > firsts[idx_full]      # StrokeWindow keeps the sample before the window
    block = max(1, 32768 // L)       # rows per block: keep the (rows, L) arrays in cache
    for col, (ix, iy, kxx) in enumerate(((0, 1, 4), (2, 3, 7))):
        mx, my = mean[:, ix], mean[:, iy]
        sxx = sums[:, kxx] - cnt * mx * mx
        sxy = sums[:, kxx + 1] - cnt * mx * my
        syy = sums[:, kxx + 2] - cnt * my * my
        angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)     # orbit.principal_angle, on arrays
        ux, uy = np.cos(angle), np.sin(angle)
        # The projection is taken about the whole record's centre instead of each
        # window's mean: extremes and their parabolas shift together, max - min does not.
        xs = np.ascontiguousarray(c[:, ix])
        ys = np.ascontiguousarray(c[:, iy])
        if pad:
            xs = np.concatenate((np.zeros(pad), xs))
            ys = np.concatenate((np.zeros(pad), ys))
        swx = np.lib.stride_tricks.sliding_window_view(xs, L)
        swy = np.lib.stride_tricks.sliding_window_view(ys, L)
        kmax = np.empty(e.size, dtype=np.intp)
        kmin = np.empty(e.size, dtype=np.intp)
        # Windows usually start a fixed number of samples apart (the substeps per step):
        # then a block of them is a strided view of the sliding view, with no copy.
        stride = int(start[1] - start[0]) if e.size > 1 else 1
        regular = stride > 0 and bool(np.all(np.diff(start) == stride))
        for b0 in range(0, e.size, block):
            b1 = min(b0 + block, e.size)
            if regular:
                s0 = int(start[b0])
                rows_x = swx[s0:s0 + stride * (b1 - b0):stride]
                rows_y = swy[s0:s0 + stride * (b1 - b0):stride]
            else:
                rows_x, rows_y = swx[start[b0:b1]], swy[start[b0:b1]]
            proj = rows_x * ux[b0:b1, None]
            proj += rows_y * uy[b0:b1, None]
            sk = skip[b0:b1]
            if any_skip and sk.any():
                rows = np.arange(b1 - b0)
                first = proj[rows, sk]
                proj = np.where(np.arange(L) < sk[:, None], first[:, None], proj)
            kmax[b0:b1] = np.argmax(proj, axis=1)
            kmin[b0:b1] = np.argmin(proj, axis=1)
        out[idx_full, col] = (_refined_extremes(xs, ys, ux, uy, start, kmax, skip, L, lead, 1.0)
                              - _refined_extremes(xs, ys, ux, uy, start, kmin, skip, L, lead, -1.0))
        if col == 0:
            out[idx_full, 2] = angle % math.pi
    return out, firsts


def _refined_extremes(xs, ys, ux, uy, start, k, skip, L, lead, sign):
    """orbit.refined_extreme of each window, found at column k, on arrays.

    Window j is samples start[j] .. start[j] + L - 1 of (xs, ys) projected on (ux, uy)[j],
    its first skip[j] columns outside the window; an extreme found there is the window's
    first sample. The same rule as orbit.refined_extreme: centred where both neighbours
    exist (before the first sample only where ``lead``: StrokeWindow keeps that sample, and
    only if the first sample is an extreme of the three), else the three nearest samples
    inside the window.
    """
    k = np.maximum(k, skip)
    i0 = start + k
    y0 = xs[i0] * ux + ys[i0] * uy       # the same arithmetic as the block projections
    y_before = xs[i0 - 1] * ux + ys[i0 - 1] * uy
    centred = ((k > skip) | (lead & (sign * (y0 - y_before) >= 0.0))) & (k < L - 1)
    step = np.where(k == skip, 1, -1)          # an uncentred extreme: inward from its edge
    im = np.where(centred, i0 - 1, i0 + step)
    ip = np.where(centred, i0 + 1, i0 + 2 * step)
    ym = xs[im] * ux + ys[im] * uy
    yp = xs[ip] * ux + ys[ip] * uy
    curv = ym - 2.0 * y0 + yp
    ok = centred & (curv != 0.0)
    safe = np.where(ok, curv, 1.0)
    edge = orbit.edge_extremes(y0, ym, yp, sign)
    return np.where(ok, y0 - 0.125 * (yp - ym) ** 2 / safe, np.where(centred, y0, edge))
