"""The stroke window: the support points over the last excitation period, and their strokes.

``stroke_A``, ``stroke_B`` and ``stroke_angle_A`` are read off the orbit of each support
point over the last whole excitation period (2 pi of exciter phase), sampled at every
internal substep (``orbit.strokes``: major axis of the scatter, extremes refined by a
parabola). Two implementations of one rule, tested against each other:

- ``StrokeWindow``: the window of a running screen, updated once per step. The scatter
  comes from running sums (samples enter and leave, O(1) each). The extremes of the
  projections on the major axes are found by a pass over the window (one matrix product
  and one argmax) only when the last pass cannot vouch for them: it keeps, for each
  extreme, a bound on every other sample, and while the tracked sample still beats that
  bound (moved by how far the axis has turned since) and the new samples, it is still the
  extreme, so a step costs a few dozen float operations. Its state is plain data
  (``snapshot``).
- ``window_strokes``: the strokes after each of many steps at once, from the window before
  them and all their samples (what a plan computes), with prefix sums and sliding views.

Window rules (both): samples are kept a little longer than one period (so that the
period's first sample is never dropped, and the sample before it is at hand for the
parabola at that edge), at most ``WINDOW_CAP`` of them; a stroke needs
``WINDOW_MIN_SAMPLES`` samples spanning a whole period, else it is 0.
"""
from __future__ import annotations

import math

import numpy as np

from . import orbit

__all__ = ["StrokeWindow", "window_strokes", "WINDOW_CAP", "WINDOW_KEEP_RAD",
           "WINDOW_MIN_SAMPLES"]

# The window holds at most this many substep samples (memory bound); one excitation
# period must fit, which ScreenSimulation checks against h_max and f.
WINDOW_CAP = 65536
TWO_PI = 2.0 * math.pi
WINDOW_KEEP_RAD = TWO_PI * (1 + 1e-3)
WINDOW_MIN_SAMPLES = 8
# Running sums are recomputed from the samples (and re-centred on their mean) after this
# many samples have entered: their round-off then cannot build up over a long run.
_RESUM_EVERY = 8192
_SNAPSHOT_VERSION = 1
# Following the extremes without a pass (StrokeWindow._follow) looks at every new sample:
# worth it for the few samples of a step, not for a step that refills most of the window.
_FOLLOW_MAX_NEW = 16
# The bounds of _follow are compared with this margin, relative to the size of the
# coordinates: far above the round-off of a projection (the pass's matrix product and
# the plain-float projections differ by a few ulps), far below any real gap between
# samples, so a sample is vouched for only where every pass would pick it too.
_MARGIN_REL = 1e-12
# What vouches for an extreme between passes is the best of the other samples along two
# directions this far either side of the axis (StrokeWindow._follow): valid while the
# axis stays between them, and looser than the best along the axis itself by about
# DELTA^2 / 2 of the stroke.
_DELTA = 0.04
_COS_D, _SIN_D, _SIN_2D = math.cos(_DELTA), math.sin(_DELTA), math.sin(2.0 * _DELTA)
# Flat items of StrokeWindow._directions set per pass (row r, column c: 4 r + c): rows
# 0-3 A's axis, B's, their negatives; then two rows per extreme (A max, B max, A min,
# B min): the directions at angle - DELTA and angle + DELTA (negated for the minima).
# A's directions act on columns 0, 1 (A.x, A.y), B's on 2, 3.
_DIRECTION_ITEMS = np.array([0, 1, 6, 7, 8, 9, 14, 15,
                             16, 17, 20, 21, 26, 27, 30, 31,
                             32, 33, 36, 37, 42, 43, 46, 47])


class StrokeWindow:
    """Samples (phase, A.x, A.y, B.x, B.y) over the last period, and the strokes they give.

    Samples live at indices [first, end) of two lists (phases, and points as 4-tuples:
    cheap to append and to read a few of); rows [first, filled) of a buffer hold the same
    points as an array for the pass over the window, filled when a pass needs them.
    Indices [lo, end) span the last whole period. Sums over [lo, end) of the points about
    ``centre`` (x, y, xx, xy, yy per support) give the scatter at once.

    The four extremes (A's max and B's max, then their mins, along each support's major
    axis) are the samples ``_track[0]``; the rest of ``_track`` vouches for them between
    passes (``_follow``). Strokes do not depend on whether a step made a pass: the pass
    only finds the samples, and both paths refine them with the same plain-float
    projections (``_refined``), so they are the same to the last bit.
    """

    def __init__(self):
        self.passes = 0           # passes over the window so far (for tests and benchmarks)
        self._clear()

    def _clear(self):
        self._phase: list = []
        self._pts: list = []
        self._buf = np.empty((256, 4))
        self._flat = self._buf.reshape(-1)      # a view, for writing rows as one flat list
        self._first = self._lo = self._end = self._filled = 0
        self._centre = (0.0, 0.0, 0.0, 0.0)
        self._sums = [0.0] * 10
        self._since_resum = 0
        self._strokes = (0.0, 0.0, 0.0)
        self._track = None
        # The pass's directions, rows: A's axis, B's, their negatives (one argmax finds
        # all four extremes), then for each extreme the two directions either side.
        self._directions = np.zeros((12, 4))

    # ---------------------------------------------------------------- reading
    @property
    def phase(self) -> np.ndarray:
        """Phases of the kept samples (rad), oldest first."""
        return np.array(self._phase[self._first:self._end], dtype=float)

    @property
    def points(self) -> np.ndarray:
        """The kept samples (N, 4): A.x, A.y, B.x, B.y in m."""
        return self._rows(self._first, self._end).copy()

    def full(self) -> bool:
        n = self._end - self._first
        return (n >= WINDOW_MIN_SAMPLES
                and self._phase[self._end - 1] - self._phase[self._first] >= TWO_PI)

    def strokes(self) -> tuple:
        """(stroke_A, stroke_B in m, direction at A in rad) or zeros before one period."""
        return self._strokes

    def _rows(self, start: int, end: int) -> np.ndarray:
        """Buffer rows [start, end), filled from the points list first where needed (one
        flat write for all samples since the last pass, instead of one every step)."""
        filled = self._filled
        if filled < end:
            self._flat[4 * filled:4 * end] = [c for p in self._pts[filled:end] for c in p]
            self._filled = end
        return self._buf[start:end]

    # ---------------------------------------------------------------- adding
    def add(self, phases, points):
        """Append samples (phases (k,) rad; points (k, 4) m, rows of A.x, A.y, B.x, B.y;
        lists or arrays) and update the strokes."""
        k = len(phases)
        if k == 0:
            return
        if isinstance(points, np.ndarray):
            points = [tuple(p) for p in points.tolist()]
        if isinstance(phases, np.ndarray):
            phases = phases.tolist()
        if self._end + k > self._buf.shape[0]:
            self._make_room(k)
        new_from = self._end
        self._phase += phases
        self._pts += points
        self._end = new_from + k
        if new_from == 0:                          # first samples: centre the sums on them
            self._resum()
            self._trim(())
        else:
            self._trim(points)
        self._since_resum += k
        if self._since_resum >= _RESUM_EVERY:
            self._resum()
        self._strokes = self._compute(new_from) if self.full() else (0.0, 0.0, 0.0)

    def _make_room(self, k: int):
        """Move the window to the start of the lists and the buffer, growing the buffer if
        half of it would not hold the window: amortised O(1) per sample."""
        f, e = self._first, self._end
        n = e - f
        size = self._buf.shape[0]
        if 2 * (n + k) > size:
            size = max(2 * size, 2 * (n + k))
        buf = np.empty((size, 4))
        filled = max(self._filled, f)
        buf[:filled - f] = self._buf[f:filled]
        self._buf, self._flat = buf, buf.reshape(-1)
        del self._phase[:f], self._pts[:f]
        self._lo -= f
        self._filled = filled - f
        self._first, self._end = 0, n
        if self._track is not None:
            self._track[0] = [K - f for K in self._track[0]]

    def _trim(self, entered):
        """Drop what the window no longer keeps, move lo to the last whole period, and
        update the running sums: add the samples ``entered``, take out those that left."""
        ph = self._phase
        end = self._end
        last = ph[end - 1]
        keep_from = last - WINDOW_KEEP_RAD
        first = self._first
        # keep the sample just before the first one within WINDOW_KEEP_RAD of the last
        while first + 1 < end and ph[first + 1] < keep_from:
            first += 1
        self._first = first = max(first, end - WINDOW_CAP)
        period_from = last - TWO_PI
        old_lo = self._lo
        lo = max(old_lo, first)                    # the cap may cut into the period
        while ph[lo] < period_from:                # stops at the last sample at the latest
            lo += 1
        self._lo = lo
        cx0, cy0, cx1, cy1 = self._centre
        sx0, sy0, sxx0, sxy0, syy0, sx1, sy1, sxx1, sxy1, syy1 = self._sums
        for p in entered:
            x0, y0, x1, y1 = p[0] - cx0, p[1] - cy0, p[2] - cx1, p[3] - cy1
            sx0 += x0
            sy0 += y0
            sxx0 += x0 * x0
            sxy0 += x0 * y0
            syy0 += y0 * y0
            sx1 += x1
            sy1 += y1
            sxx1 += x1 * x1
            sxy1 += x1 * y1
            syy1 += y1 * y1
        for p in self._pts[old_lo:lo]:
            x0, y0, x1, y1 = p[0] - cx0, p[1] - cy0, p[2] - cx1, p[3] - cy1
            sx0 -= x0
            sy0 -= y0
            sxx0 -= x0 * x0
            sxy0 -= x0 * y0
            syy0 -= y0 * y0
            sx1 -= x1
            sy1 -= y1
            sxx1 -= x1 * x1
            sxy1 -= x1 * y1
            syy1 -= y1 * y1
        self._sums = [sx0, sy0, sxx0, sxy0, syy0, sx1, sy1, sxx1, sxy1, syy1]

    def _resum(self):
        """Sums over [lo, end) recomputed about the samples' mean."""
        pts = self._rows(self._lo, self._end)
        centre = pts.mean(axis=0)
        c = pts - centre
        self._centre = tuple(centre.tolist())
        x0, y0, x1, y1 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
        self._sums = [float(v) for v in (
            x0.sum(), y0.sum(), x0 @ x0, x0 @ y0, y0 @ y0,
            x1.sum(), y1.sum(), x1 @ x1, x1 @ y1, y1 @ y1)]
        self._since_resum = 0
        self._track = None            # its bounds are about the old centre

    # ---------------------------------------------------------------- extremes
    def _compute(self, new_from: int):
        """The strokes of the window [lo, end), whose samples from new_from on are new."""
        lo, end = self._lo, self._end
        n = end - lo
        if n < 3:
            self._track = None
            return (0.0, 0.0, 0.0)
        s = self._sums
        inv = 1.0 / n
        angle_a = orbit.principal_angle(s[2] - s[0] * s[0] * inv, s[3] - s[0] * s[1] * inv,
                                        s[4] - s[1] * s[1] * inv)
        angle_b = orbit.principal_angle(s[7] - s[5] * s[5] * inv, s[8] - s[5] * s[6] * inv,
                                        s[9] - s[6] * s[6] * inv)
        axes = (math.cos(angle_a), math.sin(angle_a), math.cos(angle_b), math.sin(angle_b))
        ext = None
        if self._track is not None and end - new_from <= _FOLLOW_MAX_NEW:
            ext = self._follow(axes, new_from, lo, end)
        if ext is None:
            ext = self._pass(axes, lo, end)
        return (ext[0] - ext[2], ext[1] - ext[3], angle_a % math.pi)

    def _pass(self, axes, lo: int, end: int) -> list:
        """Find the four extremes by a pass over the window; keep what vouches for them
        (``_follow``); return their refined values (A max, B max, A min, B min)."""
        self.passes += 1
        lead = lo > self._first                    # the sample before the period is kept
        start = lo - 1 if lead else lo
        ua, va, ub, vb = axes
        c, s = _COS_D, _SIN_D
        # the directions either side of each axis: angle - DELTA, angle + DELTA
        am, bm = (ua * c + va * s, va * c - ua * s), (ub * c + vb * s, vb * c - ub * s)
        ap, bp = (ua * c - va * s, va * c + ua * s), (ub * c - vb * s, vb * c + ub * s)
        self._directions.flat[_DIRECTION_ITEMS] = (
            ua, va, ub, vb, -ua, -va, -ub, -vb,
            am[0], am[1], ap[0], ap[1], bm[0], bm[1], bp[0], bp[1],
            -am[0], -am[1], -ap[0], -ap[1], -bm[0], -bm[1], -bp[0], -bp[1])
        # Projections about the origin (a constant shift per row), one row per direction.
        proj = self._directions @ self._rows(start, end).T
        m = end - start
        ks = proj[:4, lead:].argmax(axis=1).tolist()
        # What vouches for each extreme: the best of the other samples either side of the
        # axis, once the extreme and its neighbours (followed with it) are masked out.
        masked = []
        for j in range(4):
            k = ks[j] + lead
            for col in range(max(k - 1, 0), min(k + 2, m)):
                masked += (m * (4 + 2 * j) + col, m * (5 + 2 * j) + col)
        proj.flat[masked] = -np.inf
        h = proj[4:].max(axis=1).tolist()
        cx0, cy0, cx1, cy1 = self._centre
        # about the centre (the projections _follow computes)
        h = [h[0] - (am[0] * cx0 + am[1] * cy0), h[1] - (ap[0] * cx0 + ap[1] * cy0),
             h[2] - (bm[0] * cx1 + bm[1] * cy1), h[3] - (bp[0] * cx1 + bp[1] * cy1),
             h[4] + (am[0] * cx0 + am[1] * cy0), h[5] + (ap[0] * cx0 + ap[1] * cy0),
             h[6] + (bm[0] * cx1 + bm[1] * cy1), h[7] + (bp[0] * cx1 + bp[1] * cy1)]
        ks = [k + lo for k in ks]
        self._track = [ks, h, axes,
                       _MARGIN_REL * (abs(cx0) + abs(cy0) + abs(h[0]) + abs(h[4])),
                       _MARGIN_REL * (abs(cx1) + abs(cy1) + abs(h[2]) + abs(h[6]))]
        return [self._refined(j, ks[j], axes, lo, end, lead) for j in range(4)]

    def _refined(self, j: int, K: int, axes, lo: int, end: int, lead: bool) -> float:
        """Extreme j (0, 1: max of A, B; 2, 3: min) at sample K, refined by orbit's rules
        on the projections about the centre of the few samples around it."""
        ix = 2 * (j & 1)
        u, v = axes[ix], axes[ix + 1]
        cx, cy = self._centre[ix], self._centre[ix + 1]
        pts = self._pts
        if lo < K < end - 1:
            pm, p0, pp = pts[K - 1], pts[K], pts[K + 1]
            return orbit.parabola_vertex((pm[ix] - cx) * u + (pm[ix + 1] - cy) * v,
                                         (p0[ix] - cx) * u + (p0[ix + 1] - cy) * v,
                                         (pp[ix] - cx) * u + (pp[ix + 1] - cy) * v)
        # An extreme at an edge of the period (common in transients): orbit's edge rules,
        # on the few samples around it.
        a, b = max(lo, K - 2), min(end, K + 3)
        y = [(p[ix] - cx) * u + (p[ix + 1] - cy) * v for p in pts[a:b]]
        before = None
        if lead and a == lo:
            p = pts[lo - 1]
            before = (p[ix] - cx) * u + (p[ix + 1] - cy) * v
        return orbit.refined_extreme(y, K - a, 1.0 if j < 2 else -1.0, before)

    def _follow(self, axes, new_from: int, lo: int, end: int):
        """The four extremes' refined values if the tracked samples are still the extremes,
        without a pass; None if that cannot be proven (then a pass decides).

        Samples do not move; only the axis turns, by delta since the last pass. The pass
        left, for each extreme, the best signed projection h-, h+ of every sample but the
        extreme and its two neighbours along two directions DELTA either side of its
        axis. While |delta| < DELTA, the direction now is a positive combination of those
        two, so no such sample projects beyond
            (sin(DELTA - delta) h- + sin(DELTA + delta) h+) / sin(2 DELTA)
        (about DELTA^2 / 2 of the stroke above the best of them). The tracked sample is
        still the extreme if it beats that bound, its neighbours and the new samples, each
        by a margin above round-off; the new samples then join h- and h+. It must lie
        inside the period, or at its first sample with the one before kept and lower:
        where orbit's rule is the centred parabola; other edges are left to a pass.
        """
        ks, h, ref, margin_a, margin_b = self._track
        pts, centre = self._pts, self._centre
        lead = lo > self._first
        out = [0.0, 0.0, 0.0, 0.0]
        c, s = _COS_D, _SIN_D
        for sup in (0, 1):
            ix, iy = 2 * sup, 2 * sup + 1
            u, v, cx, cy = axes[ix], axes[iy], centre[ix], centre[iy]
            u0, v0 = ref[ix], ref[iy]
            cos_d, sin_d = u * u0 + v * v0, v * u0 - u * v0
            if not (cos_d > 0.0 and -s < sin_d < s):
                return None
            w_minus = (s * cos_d - c * sin_d) / _SIN_2D
            w_plus = (s * cos_d + c * sin_d) / _SIN_2D
            # the new samples: now, and along the directions either side (axis -+ DELTA)
            hi = hi_m = hi_p = -math.inf
            low = low_m = low_p = math.inf
            um, vm, up, vp = u0 * c + v0 * s, v0 * c - u0 * s, u0 * c - v0 * s, v0 * c + u0 * s
            for p in pts[max(new_from, lo):end]:
                dx, dy = p[ix] - cx, p[iy] - cy
                y, y_m, y_p = dx * u + dy * v, dx * um + dy * vm, dx * up + dy * vp
                if y > hi:
                    hi = y
                if y < low:
                    low = y
                if y_m > hi_m:
                    hi_m = y_m
                if y_m < low_m:
                    low_m = y_m
                if y_p > hi_p:
                    hi_p = y_p
                if y_p < low_p:
                    low_p = y_p
            mg = margin_b if sup else margin_a
            for j, sign, new_best, new_m, new_p in ((sup, 1.0, hi, hi_m, hi_p),
                                                     (sup + 2, -1.0, -low, -low_m, -low_p)):
                K = ks[j]
                if not ((lo < K or (K == lo and lead)) and K + 1 < end):
                    return None
                pm, p0, pp = pts[K - 1], pts[K], pts[K + 1]
                ym = (pm[ix] - cx) * u + (pm[iy] - cy) * v
                y0 = (p0[ix] - cx) * u + (p0[iy] - cy) * v
                yp = (pp[ix] - cx) * u + (pp[iy] - cy) * v
                z0 = sign * y0 - mg
                i = 2 * j
                if not (z0 > sign * ym and z0 > sign * yp and z0 > new_best
                        and z0 > w_minus * h[i] + w_plus * h[i + 1] + mg):
                    return None
                if new_m > h[i]:
                    h[i] = new_m
                if new_p > h[i + 1]:
                    h[i + 1] = new_p
                out[j] = orbit.parabola_vertex(ym, y0, yp)
        return out

    # ---------------------------------------------------------------- state
    def set_samples(self, phases, points):
        """Replace the window by these samples (a plan's window after a step)."""
        self._clear()
        self.add(np.asarray(phases, dtype=float), np.asarray(points, dtype=float))

    def snapshot(self) -> dict:
        """The window as plain data (lists and floats), for ``restore``: bitwise the same
        strokes afterwards, running sums included (what vouches for the extremes between
        passes is not kept: strokes do not depend on it, so a restored window starts with
        a pass)."""
        f, e = self._first, self._end
        return dict(version=_SNAPSHOT_VERSION, phase=self._phase[f:e],
                    points=[list(p) for p in self._pts[f:e]], lo=self._lo - f,
                    centre=list(self._centre), sums=list(self._sums),
                    since_resum=self._since_resum, strokes=list(self._strokes))

    def restore(self, snap: dict):
        if snap.get("version") != _SNAPSHOT_VERSION:
            raise ValueError(f"stroke window snapshot version {snap.get('version')!r} is "
                             f"invalid: expected {_SNAPSHOT_VERSION}")
        n = len(snap["phase"])
        self._clear()
        self._buf = np.empty((max(256, 2 * n), 4))
        self._flat = self._buf.reshape(-1)
        self._pts = [tuple(float(c) for c in p) for p in snap["points"]]
        if any(len(p) != 4 for p in self._pts):
            raise ValueError("stroke window snapshot points are invalid: expected rows of 4")
        self._phase = [float(p) for p in snap["phase"]]
        self._first, self._lo, self._end = 0, int(snap["lo"]), n
        self._centre = tuple(float(c) for c in snap["centre"])
        self._sums = [float(v) for v in snap["sums"]]
        self._since_resum = int(snap["since_resum"])
        self._strokes = tuple(float(v) for v in snap["strokes"])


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
