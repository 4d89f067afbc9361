"""The stroke window: the support points over the last excitation period, and their strokes.

``stroke_A``, ``stroke_B`` and ``stroke_angle_A`` are read off the orbit of each support
point over the last whole excitation period (2 pi of exciter phase), sampled at every
internal substep (``orbit.strokes``: major axis of the scatter, extremes refined by a
parabola). Two implementations of one rule, tested against each other:

- ``StrokeWindow``: the window of a running screen, updated once per step. The scatter
  comes from running sums (samples enter and leave, O(1) each); only the extremes need a
  pass over the window (one small matrix product and one argmax), so a step costs a few
  microseconds whatever the window holds. Its state is plain data (``snapshot``).
  ``NativeStrokeWindow`` is the same class in C (``vibscreen/_native.c``: the same rules in
  the same order of operations, the same snapshot), which ``StrokeWindow`` names where the
  compiled module was built (``vibscreen.native``); in CPython the pass over the window
  and the running sums cost about half of a step taken alone.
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
from .native import native as _native, why_not_native

__all__ = ["StrokeWindow", "PyStrokeWindow", "NativeStrokeWindow", "window_strokes",
           "WINDOW_CAP", "WINDOW_KEEP_RAD", "WINDOW_MIN_SAMPLES"]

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


class PyStrokeWindow:
    """Samples (phase, A.x, A.y, B.x, B.y) over the last period, and the strokes they give.

    The samples live at indices [first, end) of two lists (phases; points as 4-tuples,
    cheap to append and to read back when they leave the sums) and of one buffer (the
    points as an array, for the pass over the window); [lo, end) spans the last whole
    period. Sums over [lo, end) of the points about ``centre`` (x, y, xx, xy, yy per
    support) give the scatter at once.
    """

    def __init__(self):
        self._clear()

    def _clear(self):
        self._phase: list = []
        self._pts: list = []
        self._buf = np.empty((256, 4))
        self._flat = self._buf.reshape(-1)      # a view, for writing rows as one flat list
        self._first = self._lo = self._end = 0
        self._centre = (0.0, 0.0, 0.0, 0.0)
        self._sums = [0.0] * 10
        self._since_resum = 0
        self._strokes = (0.0, 0.0, 0.0)
        self._axes4 = np.zeros((4, 4))
        self._axes = self._axes4.reshape(16)      # a view: items set in place every step

    # ---------------------------------------------------------------- reading
    @property
    def phase(self) -> np.ndarray:
        """Phases of the kept samples (rad), oldest first."""
        return np.array(self._phase[self._first:self._end], dtype=float)

    @property
    def points(self) -> np.ndarray:
        """The kept samples (N, 4): A.x, A.y, B.x, B.y in m."""
        return self._buf[self._first:self._end].copy()

    def full(self) -> bool:
        n = self._end - self._first
        return (n >= WINDOW_MIN_SAMPLES
                and self._phase[self._end - 1] - self._phase[self._first] >= TWO_PI)

    def strokes(self) -> tuple:
        """(stroke_A, stroke_B in m, direction at A in rad) or zeros before one period."""
        return self._strokes

    # ---------------------------------------------------------------- adding
    def add(self, phases, points):
        """Append samples (phases (k,) rad; points (k, 4) m, rows of A.x, A.y, B.x, B.y:
        lists of 4-tuples, or arrays) and update the strokes."""
        k = len(phases)
        if len(points) != k:
            raise ValueError(f"{k} phases but {len(points)} points: expected one point per phase")
        if k == 0:
            return
        if isinstance(points, np.ndarray):
            points = [tuple(p) for p in points.tolist()]
        if isinstance(phases, np.ndarray):
            phases = phases.tolist()
        end = self._end
        if end + k > self._buf.shape[0]:
            self._make_room(k)
            end = self._end
        if k == 2:                    # a step of two substeps, the common case
            self._flat[4 * end:4 * end + 8] = (*points[0], *points[1])
        else:
            self._flat[4 * end:4 * (end + k)] = [c for p in points for c in p]
        self._phase += phases
        self._pts += points
        self._end = end + k
        if end == 0:                               # first samples: centre the sums on them
            self._resum()
            self._trim(())
        else:
            self._trim(points)
        self._since_resum += k
        if self._since_resum >= _RESUM_EVERY:
            self._resum()
        self._strokes = self._compute() if self.full() else (0.0, 0.0, 0.0)

    def _make_room(self, k: int):
        """Move the window to the start of the lists and the buffer, growing the buffer if
        half of it would not hold the window: amortised O(1) per sample."""
        f, e = self._first, self._end
        n = e - f
        size = self._buf.shape[0]
        if 2 * (n + k) > size:
            size = max(2 * size, 2 * (n + k))
        buf = np.empty((size, 4))
        buf[:n] = self._buf[f:e]
        self._buf, self._flat = buf, buf.reshape(-1)
        del self._phase[:f], self._pts[:f]
        self._lo -= f
        self._first, self._end = 0, n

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
        if first < end - WINDOW_CAP:
            first = end - WINDOW_CAP
        self._first = first
        period_from = last - TWO_PI
        old_lo = self._lo
        lo = old_lo if old_lo > first else first   # the cap may cut into the period
        while ph[lo] < period_from:                # stops at the last sample at the latest
            lo += 1
        self._lo = lo
        cx0, cy0, cx1, cy1 = self._centre
        sx0, sy0, sxx0, sxy0, syy0, sx1, sy1, sxx1, sxy1, syy1 = self._sums
        # The same terms added for the samples that entered and taken out for those that
        # left, written twice: one loop weighted by a sign costs 2 % more per step.
        for x0, y0, x1, y1 in entered:
            x0 -= cx0
            y0 -= cy0
            x1 -= cx1
            y1 -= cy1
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
        for x0, y0, x1, y1 in self._pts[old_lo:lo]:
            x0 -= cx0
            y0 -= cy0
            x1 -= cx1
            y1 -= cy1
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
        pts = self._buf[self._lo:self._end]
        centre = pts.mean(axis=0)
        c = pts - centre
        self._centre = tuple(centre.tolist())
        x0, y0, x1, y1 = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
        self._sums = [float(v) for v in (
            x0.sum(), y0.sum(), x0 @ x0, x0 @ y0, y0 @ y0,
            x1.sum(), y1.sum(), x1 @ x1, x1 @ y1, y1 @ y1)]
        self._since_resum = 0

    def _compute(self):
        lo, end = self._lo, self._end
        n = end - lo
        if n < 3:
            return (0.0, 0.0, 0.0)
        s = self._sums
        inv = 1.0 / n
        angle_a = orbit.principal_angle(s[2] - s[0] * s[0] * inv, s[3] - s[0] * s[1] * inv,
                                        s[4] - s[1] * s[1] * inv)
        angle_b = orbit.principal_angle(s[7] - s[5] * s[5] * inv, s[8] - s[5] * s[6] * inv,
                                        s[9] - s[6] * s[6] * inv)
        ua, va, ub, vb = math.cos(angle_a), math.sin(angle_a), math.cos(angle_b), math.sin(angle_b)
        # Columns: projection on A's axis, on B's, and their negatives, so that one argmax
        # finds all four extremes. Projections are about the origin: a constant shift of
        # each column, which moves both extremes and their parabolas alike.
        ax = self._axes
        ax[0], ax[4], ax[9], ax[13] = ua, va, ub, vb
        ax[2], ax[6], ax[11], ax[15] = -ua, -va, -ub, -vb
        proj = self._buf[lo:end] @ self._axes4
        k0, k1, k2, k3 = proj.argmax(0).tolist()
        # The three samples around each extreme (flat indices of rows c - 1, c, c + 1 of
        # its column), read in one call; at an edge of the period, the three nearest
        # inside it, which orbit's edge rule uses.
        last = n - 1
        c0 = k0 if 0 < k0 < last else (1 if k0 == 0 else last - 1)
        c1 = k1 if 0 < k1 < last else (1 if k1 == 0 else last - 1)
        c2 = k2 if 0 < k2 < last else (1 if k2 == 0 else last - 1)
        c3 = k3 if 0 < k3 < last else (1 if k3 == 0 else last - 1)
        b0, b1, b2, b3 = 4 * c0, 4 * c1 + 1, 4 * c2 + 2, 4 * c3 + 3
        v = proj.take((b0 - 4, b0, b0 + 4, b1 - 4, b1, b1 + 4, b2 - 4, b2, b2 + 4,
                       b3 - 4, b3, b3 + 4)).tolist()
        vertex = orbit.parabola_vertex
        if c0 == k0 and c1 == k1 and c2 == k2 and c3 == k3:
            # every extreme has both neighbours (the common case)
            return (vertex(v[0], v[1], v[2]) + vertex(v[6], v[7], v[8]),
                    vertex(v[3], v[4], v[5]) + vertex(v[9], v[10], v[11]), angle_a % math.pi)
        # An extreme at an edge of the period (common in transients): orbit's edge rules,
        # with the sample before the period where the window keeps it. Every column is a
        # maximum (the minima's columns are negated), so the strokes are sums.
        before = None
        if lo > self._first:
            x0, y0, x1, y1 = self._pts[lo - 1]
            ba, bb = x0 * ua + y0 * va, x1 * ub + y1 * vb
            before = (ba, bb, -ba, -bb)
        ext = []
        for j, (k, c) in enumerate(((k0, c0), (k1, c1), (k2, c2), (k3, c3))):
            y = v[3 * j:3 * j + 3]
            if k == c:
                ext.append(vertex(y[0], y[1], y[2]))
            else:
                ext.append(orbit.refined_extreme(y, k - c + 1, 1.0,
                                                 before[j] if k == 0 and before else None))
        return (ext[0] + ext[2], ext[1] + ext[3], angle_a % math.pi)

    # ---------------------------------------------------------------- state
    def set_samples(self, phases, points):
        """Replace the window by these samples (a plan's window after a step)."""
        self._clear()
        self.add(np.asarray(phases, dtype=float), np.asarray(points, dtype=float))

    def snapshot(self) -> dict:
        """The window as plain data (lists and floats), for ``restore``: bitwise the same
        strokes afterwards, running sums included."""
        f, e = self._first, self._end
        return dict(version=_SNAPSHOT_VERSION, phase=self._phase[f:e],
                    points=self._buf[f:e].tolist(), lo=self._lo - f,
                    centre=list(self._centre), sums=list(self._sums),
                    since_resum=self._since_resum, strokes=list(self._strokes))

    def restore(self, snap: dict):
        _check_version(snap)
        n = len(snap["phase"])
        self._clear()
        self._buf = np.empty((max(256, 2 * n), 4))
        self._flat = self._buf.reshape(-1)
        self._buf[:n] = np.asarray(snap["points"], dtype=float).reshape(n, 4)
        self._pts = [tuple(p) for p in self._buf[:n].tolist()]
        self._phase = [float(p) for p in snap["phase"]]
        self._first, self._lo, self._end = 0, int(snap["lo"]), n
        self._centre = tuple(float(c) for c in snap["centre"])
        self._sums = [float(v) for v in snap["sums"]]
        self._since_resum = int(snap["since_resum"])
        self._strokes = tuple(float(v) for v in snap["strokes"])


def _check_version(snap: dict):
    if snap.get("version") != _SNAPSHOT_VERSION:
        raise ValueError(f"stroke window snapshot version {snap.get('version')!r} is "
                         f"invalid: expected {_SNAPSHOT_VERSION}")


class NativeStrokeWindow:
    """PyStrokeWindow's rules in C (``_native.StrokeWindowCore``); the same interface and
    snapshot. ``add``, ``strokes`` and ``full`` are the core's own methods (no Python frame
    per call)."""

    def __init__(self):
        if _native is None:
            raise RuntimeError("NativeStrokeWindow needs vibscreen._native, which is not "
                               f"available: {why_not_native}")
        self._core = core = _native.StrokeWindowCore(WINDOW_CAP, WINDOW_KEEP_RAD,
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
        phase, flat, lo, centre, sums, since_resum, strokes = self._core.export()
        return dict(version=_SNAPSHOT_VERSION, phase=phase,
                    points=[flat[i:i + 4] for i in range(0, len(flat), 4)], lo=lo,
                    centre=centre, sums=sums, since_resum=since_resum, strokes=strokes)

    def restore(self, snap: dict):
        _check_version(snap)
        n = len(snap["phase"])
        flat = np.asarray(snap["points"], dtype=float).reshape(n * 4).tolist()
        self._core.load([float(p) for p in snap["phase"]], flat, int(snap["lo"]),
                        [float(c) for c in snap["centre"]], [float(v) for v in snap["sums"]],
                        int(snap["since_resum"]), [float(v) for v in snap["strokes"]])


StrokeWindow = NativeStrokeWindow if _native is not None else PyStrokeWindow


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
