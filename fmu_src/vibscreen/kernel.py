# cython: boundscheck=False, wraparound=False, initializedcheck=False
"""The per-step arithmetic, written once: the screen's internal force and its tangents, the
exciter's load, the linear and the Newton substeps, the readout of a state and the stroke
window.

This file is both the compiled one-step path and its fallback. It is Python in Cython's
pure-Python mode: built (setup.py for the library, build_fmu.py for the FMU) it is a C
extension; where it was not built, or a host's Python cannot load the build, the same
file runs as Python. Both run the same expressions in the same order (compiled with
-ffp-contract=off, the same libm), so they give the same rows bitwise; what differs is
speed (``vibscreen.native`` says which runs and why). Cython is needed to build it, never
to run it (``_cython_shim`` stands in for the ``cython`` module).

The numbers the arithmetic reads travel in typed records built in one place each:
``ModelConstants`` (the screen model's, by ``model.ScreenModel``), ``SchemeConstants``
(the integration scheme's and the Newton tolerance, by ``integrators.Integrator``) and
``LinearStep`` (the linear recurrence of one substep size, by the Integrator).

Where a new model term goes (README, "Layout"): its numbers are fields of
ModelConstants (declared here, given in model.py), its force and tangents are
``ModelConstants.internal_force`` here, and its linearisation is model.py's K or C.
"""
from __future__ import annotations   # Python leaves the annotations (Cython's types) unread

try:
    import cython
except ImportError:       # a host without Cython runs this file as plain Python
    from . import _cython_shim as cython

if cython.compiled:
    from cython.cimports.libc.math import atan2, cos, floor, sin
else:
    from math import atan2, cos, floor, sin

import math
import types
from array import array

# what runs: this file compiled (True) or as Python (False); vibscreen.native reports it
COMPILED = cython.compiled

__all__ = ["ModelConstants", "SchemeConstants", "LinearStep", "StrokeWindowCore",
           "linear_substeps", "newton_substeps", "readout", "readout_rows",
           "support_points", "first_off_supports", "first_off_supports_rows",
           "equilibrium_acceleration"]

TWO_PI = cython.declare(cython.double, 2.0 * math.pi)
PI = cython.declare(cython.double, math.pi)


def _declared_fields(cls) -> tuple:
    """The names of a record's public fields: getset descriptors when compiled, the class
    attributes ``cython.declare`` left (None) when not."""
    kinds = (types.GetSetDescriptorType, types.MemberDescriptorType)
    return tuple(n for n, v in vars(cls).items()
                 if not n.startswith("_") and (v is None or isinstance(v, kinds)))


def _fill(record, values: dict, fields: tuple):
    """Set every declared field of ``record`` from ``values``: each one given, none unknown."""
    missing = [n for n in fields if n not in values]
    unknown = [n for n in values if n not in fields]
    if missing or unknown:
        raise TypeError(f"{type(record).__name__}: fields {missing} are missing and "
                        f"{unknown} are unknown; expected exactly {list(fields)}")
    for name in fields:
        setattr(record, name, float(values[name]))


# ------------------------------------------------------------------------------ records
@cython.cclass
class ModelConstants:
    """The screen model's numbers as the arithmetic reads them (SI): the mass matrix, the
    exciter's direction, the linear K and C, the support sums that make the nonlinear
    forces a trigonometric polynomial in theta (model._SupportMoments) and each support's
    lever arm and spring-dampers. Built by ``model.ScreenModel`` (``constants``)."""

    m0 = cython.declare(cython.double, visibility="public")
    m1 = cython.declare(cython.double, visibility="public")
    m2 = cython.declare(cython.double, visibility="public")
    # the mass matrix's couplings of x and y with theta: a bed carried off the cm
    # (loading.BedMass); the x-y coupling is always 0
    m02 = cython.declare(cython.double, visibility="public")
    m12 = cython.declare(cython.double, visibility="public")
    # the exciter: its angle from x (alpha + beta) and its moment arm about the cm; d: the
    # linear model's generalised direction (cos, sin of the angle, the arm)
    force_angle = cython.declare(cython.double, visibility="public")
    moment_arm = cython.declare(cython.double, visibility="public")
    d0 = cython.declare(cython.double, visibility="public")
    d1 = cython.declare(cython.double, visibility="public")
    d2 = cython.declare(cython.double, visibility="public")
    # the consistent linearisation, row by row
    k00 = cython.declare(cython.double, visibility="public")
    k01 = cython.declare(cython.double, visibility="public")
    k02 = cython.declare(cython.double, visibility="public")
    k10 = cython.declare(cython.double, visibility="public")
    k11 = cython.declare(cython.double, visibility="public")
    k12 = cython.declare(cython.double, visibility="public")
    k20 = cython.declare(cython.double, visibility="public")
    k21 = cython.declare(cython.double, visibility="public")
    k22 = cython.declare(cython.double, visibility="public")
    c00 = cython.declare(cython.double, visibility="public")
    c01 = cython.declare(cython.double, visibility="public")
    c02 = cython.declare(cython.double, visibility="public")
    c10 = cython.declare(cython.double, visibility="public")
    c11 = cython.declare(cython.double, visibility="public")
    c12 = cython.declare(cython.double, visibility="public")
    c20 = cython.declare(cython.double, visibility="public")
    c21 = cython.declare(cython.double, visibility="public")
    c22 = cython.declare(cython.double, visibility="public")
    # sums over the supports (model._SupportMoments says what each is)
    Kx = cython.declare(cython.double, visibility="public")
    Ky = cython.declare(cython.double, visibility="public")
    Cx = cython.declare(cython.double, visibility="public")
    Cy = cython.declare(cython.double, visibility="public")
    A1 = cython.declare(cython.double, visibility="public")
    A2 = cython.declare(cython.double, visibility="public")
    D1 = cython.declare(cython.double, visibility="public")
    D2 = cython.declare(cython.double, visibility="public")
    B1 = cython.declare(cython.double, visibility="public")
    B2 = cython.declare(cython.double, visibility="public")
    E1 = cython.declare(cython.double, visibility="public")
    E2 = cython.declare(cython.double, visibility="public")
    G1 = cython.declare(cython.double, visibility="public")
    G2 = cython.declare(cython.double, visibility="public")
    H1 = cython.declare(cython.double, visibility="public")
    H2 = cython.declare(cython.double, visibility="public")
    H3 = cython.declare(cython.double, visibility="public")
    H4 = cython.declare(cython.double, visibility="public")
    P1 = cython.declare(cython.double, visibility="public")
    P2 = cython.declare(cython.double, visibility="public")
    P3 = cython.declare(cython.double, visibility="public")
    # support A (discharge end) and B (feed end): lever arm, stiffness, damping per axis
    ra_x = cython.declare(cython.double, visibility="public")
    ra_y = cython.declare(cython.double, visibility="public")
    ka_x = cython.declare(cython.double, visibility="public")
    ka_y = cython.declare(cython.double, visibility="public")
    ca_x = cython.declare(cython.double, visibility="public")
    ca_y = cython.declare(cython.double, visibility="public")
    rb_x = cython.declare(cython.double, visibility="public")
    rb_y = cython.declare(cython.double, visibility="public")
    kb_x = cython.declare(cython.double, visibility="public")
    kb_y = cython.declare(cython.double, visibility="public")
    cb_x = cython.declare(cython.double, visibility="public")
    cb_y = cython.declare(cython.double, visibility="public")

    # the results of the last internal_force call (f, then K_t and C_t row by row)
    _f0: cython.double
    _f1: cython.double
    _f2: cython.double
    _t00: cython.double
    _t02: cython.double
    _t12: cython.double
    _t20: cython.double
    _t21: cython.double
    _t22: cython.double
    _s02: cython.double
    _s12: cython.double
    _s22: cython.double

    def __init__(self, **values):
        _fill(self, values, MODEL_FIELDS)
        self._f0 = self._f1 = self._f2 = 0.0
        self._t00 = self._t02 = self._t12 = self._t20 = self._t21 = self._t22 = 0.0
        self._s02 = self._s12 = self._s22 = 0.0

    @cython.ccall
    def internal_force(self, x: cython.double, y: cython.double, th: cython.double,
                       vx: cython.double, vy: cython.double, w: cython.double,
                       tangents: cython.bint):
        """f_int(q, v) = -(the support forces, their moment) of the nonlinear model (exact
        rotation of the lever arms) and, with ``tangents``, K_t = d f_int / d q and
        C_t = d f_int / d v; read them with ``force`` and ``tangent_matrices``. A
        non-finite theta gives NaN forces (the callers turn that into a divergence)."""
        c: cython.double
        s: cython.double
        if not (th - th == 0.0):
            self._f0 = self._f1 = self._f2 = th - th
            return
        c = cos(th)
        s = sin(th)
        cc: cython.double = c * c
        ss: cython.double = s * s
        cs: cython.double = c * s
        d2: cython.double = cc - ss
        # sums over the supports of stiffness or damping times the rotated lever arms
        kx_sx: cython.double = c * self.A1 - s * self.A2
        kx_sy: cython.double = s * self.A1 + c * self.A2
        ky_sx: cython.double = c * self.D1 - s * self.D2
        ky_sy: cython.double = s * self.D1 + c * self.D2
        cx_sx: cython.double = c * self.B1 - s * self.B2
        cx_sy: cython.double = s * self.B1 + c * self.B2
        cy_sx: cython.double = c * self.E1 - s * self.E2
        cy_sy: cython.double = s * self.E1 + c * self.E2
        c_rot: cython.double = cc * self.P1 + ss * self.P2 + 2.0 * cs * self.P3
        Fx: cython.double = -self.Kx * x - kx_sx + self.A1 - self.Cx * vx + w * cx_sy
        Fy: cython.double = -self.Ky * y - ky_sy + self.D2 - self.Cy * vy - w * cy_sx
        Mz: cython.double = (-y * ky_sx + x * kx_sy + cs * self.G1 + d2 * self.G2
                             + c * self.H1 - s * self.H2 - s * self.H3 - c * self.H4
                             - vy * cy_sx + vx * cx_sy - w * c_rot)
        self._f0 = -Fx
        self._f1 = -Fy
        self._f2 = -Mz
        if not tangents:
            return
        dFx_dth: cython.double = kx_sy + w * cx_sx
        dFy_dth: cython.double = -ky_sx + w * cy_sy
        dMz_dth: cython.double = (y * ky_sy + x * kx_sx + d2 * self.G1 - 4.0 * cs * self.G2
                                  - s * self.H1 - c * self.H2 - c * self.H3 + s * self.H4
                                  + vy * cy_sy + vx * cx_sx
                                  - w * (2.0 * cs * (self.P2 - self.P1) + 2.0 * d2 * self.P3))
        # K_t = ((Kx, 0, t02), (0, Ky, t12), (t20, t21, t22)),
        # C_t = ((Cx, 0, s02), (0, Cy, s12), (s02, -s12... see tangent_matrices))
        self._t02 = -dFx_dth
        self._t12 = -dFy_dth
        self._t20 = -kx_sy
        self._t21 = ky_sx
        self._t22 = -dMz_dth
        self._s02 = -cx_sy
        self._s12 = cy_sx
        self._s22 = c_rot

    @cython.ccall
    def force(self) -> tuple:
        """f_int of the last ``internal_force`` call."""
        return (self._f0, self._f1, self._f2)

    @cython.ccall
    def tangent_matrices(self) -> tuple:
        """(K_t, C_t) of the last ``internal_force`` call with tangents, 3x3 nested tuples."""
        return (((self.Kx, 0.0, self._t02), (0.0, self.Ky, self._t12),
                 (self._t20, self._t21, self._t22)),
                ((self.Cx, 0.0, self._s02), (0.0, self.Cy, self._s12),
                 (self._s02, self._s12, self._s22)))

    @cython.ccall
    def exciter_load(self, theta: cython.double, F_t: cython.double) -> tuple:
        """The exciter's generalised force when the body has turned by theta (nonlinear
        model), and its derivative in theta for the x and y rows (the moment row does not
        turn): (e_x, e_y, e_m, de_x, de_y)."""
        ang: cython.double = self.force_angle + theta
        ca: cython.double = cos(ang)
        sa: cython.double = sin(ang)
        return (F_t * ca, F_t * sa, F_t * self.moment_arm, -F_t * sa, F_t * ca)


MODEL_FIELDS = _declared_fields(ModelConstants)


@cython.cclass
class SchemeConstants:
    """The generalised-alpha scheme (Newmark: alpha_m = alpha_f = 0) and the Newton
    iteration's tolerance (N, and N m for the moment row) and iteration limit. Built by
    ``integrators.Integrator``."""

    alpha_m = cython.declare(cython.double, visibility="public")
    alpha_f = cython.declare(cython.double, visibility="public")
    gamma = cython.declare(cython.double, visibility="public")
    beta = cython.declare(cython.double, visibility="public")
    newton_tol = cython.declare(cython.double, visibility="public")
    newton_max_iter = cython.declare(cython.double, visibility="public")

    def __init__(self, **values):
        _fill(self, values, SCHEME_FIELDS)


SCHEME_FIELDS = _declared_fields(SchemeConstants)


@cython.cclass
class LinearStep:
    """One linear substep of size h as a recurrence in plain numbers: the new acceleration
    a1 = R z0 + S f + D F (R: the acceleration rows of the 9 x 9 recurrence, S: those of
    S^-1, D = S^-1 e), then Newmark's q1, v1 from a0 and a1. Built by
    ``integrators.Integrator`` from ``recurrence_matrices``."""

    _r: object          # 27 numbers, R row by row
    _s: object          # 9, S row by row
    _d: object          # 3
    h: cython.double
    hh_b: cython.double     # h^2 (1/2 - beta)
    hhb: cython.double      # h^2 beta
    h_g: cython.double      # h (1 - gamma)
    hg: cython.double       # h gamma

    def __init__(self, R, S, D, h, beta, gamma):
        self._r = array("d", R)
        self._s = array("d", S)
        self._d = array("d", D)
        if (len(self._r), len(self._s), len(self._d)) != (27, 9, 3):
            raise ValueError(f"LinearStep takes 27, 9 and 3 numbers; got {len(self._r)}, "
                             f"{len(self._s)} and {len(self._d)}")
        self.h = h
        self.hh_b = h * h * (0.5 - beta)
        self.hhb = h * h * beta
        self.h_g = h * (1.0 - gamma)
        self.hg = h * gamma


# ------------------------------------------------------------------------------ substeps
@cython.ccall
def linear_substeps(z, step: LinearStep, F_t: list, extra: list, record: cython.bint) -> list:
    """Linear substeps from z (q, v, a: 9 numbers) under the exciter forces F_t (N) and
    the other forces extra ((F_x, F_y, M) per substep): the rows (9-tuples) of every
    substep end, or of the last one only."""
    r: cython.double[:] = step._r
    s: cython.double[:] = step._s
    d: cython.double[:] = step._d
    h: cython.double = step.h
    hh_b: cython.double = step.hh_b
    hhb: cython.double = step.hhb
    h_g: cython.double = step.h_g
    hg: cython.double = step.hg
    q0: cython.double = z[0]
    q1: cython.double = z[1]
    q2: cython.double = z[2]
    v0: cython.double = z[3]
    v1: cython.double = z[4]
    v2: cython.double = z[5]
    a0: cython.double = z[6]
    a1: cython.double = z[7]
    a2: cython.double = z[8]
    n0: cython.double
    n1: cython.double
    n2: cython.double
    F: cython.double
    e0: cython.double
    e1: cython.double
    e2: cython.double
    rows = []
    n: cython.Py_ssize_t = min(len(F_t), len(extra))
    k: cython.Py_ssize_t
    for k in range(n):
        F = F_t[k]
        e0, e1, e2 = extra[k]
        n0 = (r[0] * q0 + r[1] * q1 + r[2] * q2 + r[3] * v0 + r[4] * v1 + r[5] * v2
              + r[6] * a0 + r[7] * a1 + r[8] * a2 + s[0] * e0 + s[1] * e1 + s[2] * e2
              + d[0] * F)
        n1 = (r[9] * q0 + r[10] * q1 + r[11] * q2 + r[12] * v0 + r[13] * v1 + r[14] * v2
              + r[15] * a0 + r[16] * a1 + r[17] * a2 + s[3] * e0 + s[4] * e1 + s[5] * e2
              + d[1] * F)
        n2 = (r[18] * q0 + r[19] * q1 + r[20] * q2 + r[21] * v0 + r[22] * v1 + r[23] * v2
              + r[24] * a0 + r[25] * a1 + r[26] * a2 + s[6] * e0 + s[7] * e1 + s[8] * e2
              + d[2] * F)
        q0 = q0 + h * v0 + hh_b * a0 + hhb * n0
        q1 = q1 + h * v1 + hh_b * a1 + hhb * n1
        q2 = q2 + h * v2 + hh_b * a2 + hhb * n2
        v0 = v0 + h_g * a0 + hg * n0
        v1 = v1 + h_g * a1 + hg * n1
        v2 = v2 + h_g * a2 + hg * n2
        a0 = n0
        a1 = n1
        a2 = n2
        if record:
            rows.append((q0, q1, q2, v0, v1, v2, a0, a1, a2))
    if not record:
        rows.append((q0, q1, q2, v0, v1, v2, a0, a1, a2))
    return rows


@cython.ccall
def newton_substeps(mc: ModelConstants, sc: SchemeConstants, z, h: cython.double,
                    F_t: list, extra: list, record: cython.bint) -> tuple:
    """Nonlinear substeps from z: Newton on each substep's residual with the analytic
    tangent. Returns (rows, iterations, status, k, residual): status 0 done; 1 a
    non-finite residual at substep k; 2 substep k did not converge (residual: its last).
    The caller raises; rows then hold the substeps before k."""
    am: cython.double = sc.alpha_m
    af: cython.double = sc.alpha_f
    g: cython.double = sc.gamma
    b: cython.double = sc.beta
    tol: cython.double = sc.newton_tol
    max_iter: cython.long = int(sc.newton_max_iter)
    m0: cython.double = mc.m0
    m1: cython.double = mc.m1
    m2: cython.double = mc.m2
    m02: cython.double = mc.m02
    m12: cython.double = mc.m12
    hb: cython.double = h * h * b
    hg: cython.double = h * g
    cm: cython.double = 1.0 - am
    cf: cython.double = 1.0 - af
    hh_b: cython.double = h * h * (0.5 - b)
    h_g: cython.double = h * (1.0 - g)
    q0: cython.double = z[0]
    q1: cython.double = z[1]
    q2: cython.double = z[2]
    v0: cython.double = z[3]
    v1: cython.double = z[4]
    v2: cython.double = z[5]
    a0: cython.double = z[6]
    a1: cython.double = z[7]
    a2: cython.double = z[8]
    mc.internal_force(q0, q1, q2, v0, v1, v2, False)
    f0: cython.double = mc._f0
    f1: cython.double = mc._f1
    f2: cython.double = mc._f2
    rows = []
    iterations: cython.long = 0
    res: cython.double = 0.0
    n: cython.Py_ssize_t = len(F_t)
    k: cython.Py_ssize_t
    it: cython.long
    Fk: cython.double
    e0: cython.double
    e1: cython.double
    e2: cython.double
    ang: cython.double
    ca: cython.double
    sa: cython.double
    ex0: cython.double
    ex1: cython.double
    ex2: cython.double
    for k in range(n):
        Fk = F_t[k]
        ex0, ex1, ex2 = extra[k]
        qp0: cython.double = q0 + h * v0 + hh_b * a0
        qp1: cython.double = q1 + h * v1 + hh_b * a1
        qp2: cython.double = q2 + h * v2 + hh_b * a2
        vp0: cython.double = v0 + h_g * a0
        vp1: cython.double = v1 + h_g * a1
        vp2: cython.double = v2 + h_g * a2
        # residual terms that do not change during the iterations
        c0: cython.double = am * (m0 * a0 + m02 * a2) + af * f0 - ex0
        c1: cython.double = am * (m1 * a1 + m12 * a2) + af * f1 - ex1
        c2: cython.double = am * (m02 * a0 + m12 * a1 + m2 * a2) + af * f2 - ex2
        b0: cython.double = a0
        b1: cython.double = a1
        b2: cython.double = a2
        # the tangent is needed only if this iterate turns out not converged: the first
        # iterate never is, later ones usually are
        tangent: cython.bint = True
        converged: cython.bint = False
        for it in range(1, max_iter + 1):
            x1: cython.double = qp0 + hb * b0
            y1: cython.double = qp1 + hb * b1
            t1: cython.double = qp2 + hb * b2
            vx1: cython.double = vp0 + hg * b0
            vy1: cython.double = vp1 + hg * b1
            w1: cython.double = vp2 + hg * b2
            mc.internal_force(x1, y1, t1, vx1, vy1, w1, tangent)
            ang = mc.force_angle + (cf * t1 + af * q2)
            ca = cos(ang)
            sa = sin(ang)
            e0 = Fk * ca
            e1 = Fk * sa
            e2 = Fk * mc.moment_arm
            r0: cython.double = cm * (m0 * b0 + m02 * b2) + cf * mc._f0 - e0 + c0
            r1: cython.double = cm * (m1 * b1 + m12 * b2) + cf * mc._f1 - e1 + c1
            r2: cython.double = cm * (m02 * b0 + m12 * b1 + m2 * b2) + cf * mc._f2 - e2 + c2
            if -tol <= r0 <= tol and -tol <= r1 <= tol and -tol <= r2 <= tol:
                converged = True
                break
            # max(|r0|, |r1|, |r2|) as Python's max: the first of equals
            res = abs(r0)
            if abs(r1) > res:
                res = abs(r1)
            if abs(r2) > res:
                res = abs(r2)
            if not (res - res == 0.0):
                return (rows, iterations, 1, k, res)
            if not tangent:
                mc.internal_force(x1, y1, t1, vx1, vy1, w1, True)
            dex: cython.double = -Fk * sa
            dey: cython.double = Fk * ca
            j00: cython.double = cm * m0 + cf * (hb * mc.Kx + hg * mc.Cx)
            j01: cython.double = cf * (hb * 0.0 + hg * 0.0)
            j02: cython.double = cm * m02 + cf * (hb * (mc._t02 - dex) + hg * mc._s02)
            j10: cython.double = cf * (hb * 0.0 + hg * 0.0)
            j11: cython.double = cm * m1 + cf * (hb * mc.Ky + hg * mc.Cy)
            j12: cython.double = cm * m12 + cf * (hb * (mc._t12 - dey) + hg * mc._s12)
            j20: cython.double = cm * m02 + cf * (hb * mc._t20 + hg * mc._s02)
            j21: cython.double = cm * m12 + cf * (hb * mc._t21 + hg * mc._s12)
            j22: cython.double = cm * m2 + cf * (hb * mc._t22 + hg * mc._s22)
            # Cramer's rule: the tangent is well conditioned here
            g00: cython.double = j11 * j22 - j12 * j21
            g01: cython.double = j12 * j20 - j10 * j22
            g02: cython.double = j10 * j21 - j11 * j20
            det: cython.double = j00 * g00 + j01 * g01 + j02 * g02
            u0: cython.double = -r0
            u1: cython.double = -r1
            u2: cython.double = -r2
            b0 += (u0 * g00 + j01 * (u2 * j12 - u1 * j22) + j02 * (u1 * j21 - u2 * j11)) / det
            b1 += (j00 * (u1 * j22 - u2 * j12) + u0 * g01 + j02 * (u2 * j10 - u1 * j20)) / det
            b2 += (j00 * (u2 * j11 - u1 * j21) + j01 * (u1 * j20 - u2 * j10) + u0 * g02) / det
            tangent = False
        if not converged:
            return (rows, iterations, 2, k, res)
        iterations += it
        q0 = x1
        q1 = y1
        q2 = t1
        v0 = vx1
        v1 = vy1
        v2 = w1
        a0 = b0
        a1 = b1
        a2 = b2
        f0 = mc._f0
        f1 = mc._f1
        f2 = mc._f2
        if record:
            rows.append((q0, q1, q2, v0, v1, v2, a0, a1, a2))
    if not record:
        rows.append((q0, q1, q2, v0, v1, v2, a0, a1, a2))
    return (rows, iterations, 0, -1, res)


@cython.ccall
def equilibrium_acceleration(mc: ModelConstants, q, v, F_t: cython.double, extra,
                             nonlinear: cython.bint) -> tuple:
    """a with M a = F_t e + extra - f_int(q, v) (the linear model: K q + C v)."""
    f0: cython.double
    f1: cython.double
    f2: cython.double
    e0: cython.double
    e1: cython.double
    e2: cython.double
    x: cython.double = q[0]
    y: cython.double = q[1]
    th: cython.double = q[2]
    vx: cython.double = v[0]
    vy: cython.double = v[1]
    w: cython.double = v[2]
    if nonlinear:
        mc.internal_force(x, y, th, vx, vy, w, False)
        f0, f1, f2 = mc._f0, mc._f1, mc._f2
        ang: cython.double = mc.force_angle + th
        e0, e1, e2 = F_t * cos(ang), F_t * sin(ang), F_t * mc.moment_arm
    else:
        f0 = mc.k00 * x + mc.k01 * y + mc.k02 * th + mc.c00 * vx + mc.c01 * vy + mc.c02 * w
        f1 = mc.k10 * x + mc.k11 * y + mc.k12 * th + mc.c10 * vx + mc.c11 * vy + mc.c12 * w
        f2 = mc.k20 * x + mc.k21 * y + mc.k22 * th + mc.c20 * vx + mc.c21 * vy + mc.c22 * w
        e0, e1, e2 = F_t * mc.d0, F_t * mc.d1, F_t * mc.d2
    # M = ((m0, 0, m02), (0, m1, m12), (m02, m12, m2)): theta first, by elimination
    r0: cython.double = e0 + extra[0] - f0
    r1: cython.double = e1 + extra[1] - f1
    r2: cython.double = e2 + extra[2] - f2
    a2: cython.double = ((r2 - mc.m02 * (r0 / mc.m0) - mc.m12 * (r1 / mc.m1))
                         / (mc.m2 - mc.m02 * (mc.m02 / mc.m0) - mc.m12 * (mc.m12 / mc.m1)))
    return ((r0 - mc.m02 * a2) / mc.m0, (r1 - mc.m12 * a2) / mc.m1, a2)


# ------------------------------------------------------------------------------ readout
@cython.ccall
def support_points(mc: ModelConstants, rows: list, nonlinear: cython.bint) -> list:
    """(A.x, A.y, B.x, B.y) of each state in ``rows`` (q first), as the stroke window
    samples them: the linear model moves the support points with G q, the nonlinear one
    rotates them exactly."""
    out = []
    x: cython.double
    y: cython.double
    th: cython.double
    c: cython.double
    s: cython.double
    ra_x: cython.double = mc.ra_x
    ra_y: cython.double = mc.ra_y
    rb_x: cython.double = mc.rb_x
    rb_y: cython.double = mc.rb_y
    for r in rows:
        x = r[0]
        y = r[1]
        th = r[2]
        if nonlinear:
            c = cos(th)
            s = sin(th)
            out.append((x + ((c * ra_x - s * ra_y) - ra_x), y + ((s * ra_x + c * ra_y) - ra_y),
                        x + ((c * rb_x - s * rb_y) - rb_x), y + ((s * rb_x + c * rb_y) - rb_y)))
        else:
            out.append((x - ra_y * th, y + ra_x * th, x - rb_y * th, y + rb_x * th))
    return out


@cython.cfunc
def _readout_row(mc: ModelConstants, x: cython.double, y: cython.double, th: cython.double,
                 vx: cython.double, vy: cython.double, w: cython.double, ax: cython.double,
                 ay: cython.double, aw: cython.double, f0: cython.double, f1: cython.double,
                 f2: cython.double, s0: cython.double, s1: cython.double, s2: cython.double,
                 nonlinear: cython.bint) -> list:
    """The outputs of one state (``readout``), its numbers given one by one: the one
    place of the readout's arithmetic, for a state as a sequence and for rows of arrays."""
    sax: cython.double
    say: cython.double
    sbx: cython.double
    sby: cython.double
    uax: cython.double
    uay: cython.double
    ubx: cython.double
    uby: cython.double
    c: cython.double
    s: cython.double
    if nonlinear:
        c = cos(th)
        s = sin(th)
        sax = c * mc.ra_x - s * mc.ra_y
        say = s * mc.ra_x + c * mc.ra_y
        sbx = c * mc.rb_x - s * mc.rb_y
        sby = s * mc.rb_x + c * mc.rb_y
        uax = x + (sax - mc.ra_x)
        uay = y + (say - mc.ra_y)
        ubx = x + (sbx - mc.rb_x)
        uby = y + (sby - mc.rb_y)
    else:
        sax, say, sbx, sby = mc.ra_x, mc.ra_y, mc.rb_x, mc.rb_y
        uax = x - mc.ra_y * th
        uay = y + mc.ra_x * th
        ubx = x - mc.rb_y * th
        uby = y + mc.rb_x * th
    return [x, y, th, vx, vy, w, ax, ay, aw, uax, uay, ubx, uby,
            uax * mc.ka_x + (vx - w * say) * mc.ca_x, uay * mc.ka_y + (vy + w * sax) * mc.ca_y,
            ubx * mc.kb_x + (vx - w * sby) * mc.cb_x, uby * mc.kb_y + (vy + w * sbx) * mc.cb_y,
            f0, f1, f2, s0, s1, s2]


@cython.ccall
def readout(mc: ModelConstants, z, applied, strokes, nonlinear: cython.bint) -> list:
    """The outputs of one state, in the order of simulation.OUTPUT_NAMES: z (q, v, a),
    the support motion (A.x, A.y, B.x, B.y), the dynamic support forces on the foundation
    (+K u + C w per axis: A.F_x, A.F_y, B.F_x, B.F_y), the force applied at the cm
    besides the exciter and the supports, the strokes."""
    return _readout_row(mc, z[0], z[1], z[2], z[3], z[4], z[5], z[6], z[7], z[8],
                        applied[0], applied[1], applied[2], strokes[0], strokes[1], strokes[2],
                        nonlinear)


@cython.ccall
def readout_rows(mc: ModelConstants, states: cython.double[:, :], applied: cython.double[:, :],
                 strokes: cython.double[:, :], nonlinear: cython.bint) -> list:
    """``readout`` of many states (a plan's step ends), one row each, from arrays (n, 9),
    (n, 3) and (n, 3) read in place. (Run as Python, the rows hold the arrays' numpy
    floats: the same values.)"""
    out = []
    j: cython.Py_ssize_t
    for j in range(states.shape[0]):
        out.append(_readout_row(mc, states[j, 0], states[j, 1], states[j, 2], states[j, 3],
                                states[j, 4], states[j, 5], states[j, 6], states[j, 7],
                                states[j, 8], applied[j, 0], applied[j, 1], applied[j, 2],
                                strokes[j, 0], strokes[j, 1], strokes[j, 2], nonlinear))
    return out


@cython.cfunc
@cython.exceptval(check=False)
def _off_supports(x: cython.double, y: cython.double, th: cython.double, total: cython.double,
                  d: cython.double, r: cython.double) -> cython.bint:
    """Whether a state with this q and this sum of all its numbers is not finite or has
    left the supports: the criterion of every stepping path, in one place."""
    return not (-d <= x <= d and -d <= y <= d and -r <= th <= r and total - total == 0.0)


@cython.ccall
def first_off_supports(states: list, max_displacement_m: cython.double,
                       max_rotation_rad: cython.double) -> cython.Py_ssize_t:
    """The index of the first state (q first, then v and a) that is not finite or has
    left the supports (|x| or |y| beyond max_displacement_m, |theta| beyond
    max_rotation_rad), or -1: the criterion of every stepping path."""
    total: cython.double
    j: cython.Py_ssize_t
    i: cython.Py_ssize_t
    for j in range(len(states)):
        z = states[j]
        total = 0.0
        for i in range(len(z)):
            total += z[i]
        if _off_supports(z[0], z[1], z[2], total, max_displacement_m, max_rotation_rad):
            return j
    return -1


@cython.ccall
def first_off_supports_rows(states: cython.double[:, :], max_displacement_m: cython.double,
                            max_rotation_rad: cython.double) -> cython.Py_ssize_t:
    """``first_off_supports`` of the rows of an array (n, 9), read in place."""
    total: cython.double
    j: cython.Py_ssize_t
    i: cython.Py_ssize_t
    for j in range(states.shape[0]):
        total = 0.0
        for i in range(states.shape[1]):
            total += states[j, i]
        if _off_supports(states[j, 0], states[j, 1], states[j, 2], total, max_displacement_m,
                         max_rotation_rad):
            return j
    return -1


# ------------------------------------------------------------------------------ strokes
@cython.cfunc
@cython.exceptval(check=False)
def _parabola_vertex(ym: cython.double, y0: cython.double, yp: cython.double) -> cython.double:
    """orbit.parabola_vertex: the extreme of the parabola through three equally spaced
    samples (y0 if they lie on a line)."""
    curv: cython.double = ym - 2.0 * y0 + yp
    dy: cython.double = yp - ym
    if curv != 0.0:
        return y0 - 0.125 * (dy * dy) / curv
    return y0


@cython.cfunc
@cython.exceptval(check=False)
def _edge_extreme(y0: cython.double, y1: cython.double, y2: cython.double,
                  sign: cython.double) -> cython.double:
    """orbit.edge_extreme: the extreme at a window's edge without its outer neighbour."""
    z0: cython.double = sign * y0
    z1: cython.double = sign * y1
    z2: cython.double = sign * y2
    c: cython.double = z0 - 2.0 * z1 + z2
    b: cython.double = 0.5 * (3.0 * z0 - 4.0 * z1 + z2)
    t: cython.double = z0 + b + 0.5 * c
    best: cython.double = t if t > z0 else z0       # Python's max keeps the first of equals
    v: cython.double
    if c < 0.0 and abs(b) < -c:
        v = z0 - 0.5 * b * b / c
        if v > best:
            best = v
    return sign * best


@cython.cclass
class StrokeWindowCore:
    """The support points' samples over the last excitation period (2 pi of exciter phase)
    and their strokes: stroke window's rules (``vibscreen.stroke_window``).

    Samples live at [first, end) of two growing buffers (phases; 4 numbers per sample:
    A.x, A.y, B.x, B.y); [lo, end) spans the last whole period. Running sums over [lo,
    end) of the points about ``centre`` (x, y, xx, xy, yy per support) give the scatter
    at once, so a sample costs O(1) to enter and to leave; only the extremes need a pass
    over the period. The sums are recomputed about the samples' mean every
    ``resum_every`` samples, so their round-off cannot build up.
    """

    _phase: object
    _pts: object
    _size: cython.Py_ssize_t
    _first: cython.Py_ssize_t
    _lo: cython.Py_ssize_t
    _end: cython.Py_ssize_t
    _cx0: cython.double
    _cy0: cython.double
    _cx1: cython.double
    _cy1: cython.double
    _sums: object
    _since_resum: cython.long
    _strokes: tuple
    _cap: cython.Py_ssize_t
    _keep_rad: cython.double
    _min_samples: cython.Py_ssize_t
    _resum_every: cython.long

    def __init__(self, cap: cython.Py_ssize_t, keep_rad: cython.double, min_samples: cython.Py_ssize_t,
                 resum_every: cython.long):
        if cap < 3 or min_samples < 3 or resum_every < 1 or not (keep_rad >= TWO_PI):
            raise ValueError(f"stroke window rules cap = {cap}, min_samples = {min_samples}, "
                             f"resum_every = {resum_every}, keep_rad = {keep_rad!r} are "
                             "invalid: expected cap and min_samples >= 3, resum_every >= 1, "
                             "keep_rad >= 2 pi")
        self._cap = cap
        self._keep_rad = keep_rad
        self._min_samples = min_samples
        self._resum_every = resum_every
        self._size = self._end = 0
        self._reserve(256)
        self.clear()

    def _reserve(self, size: cython.Py_ssize_t):
        phase = array("d", bytes(8 * size))
        pts = array("d", bytes(32 * size))
        if self._size:
            n: cython.Py_ssize_t = self._end
            phase[:n] = self._phase[:n]
            pts[:4 * n] = self._pts[:4 * n]
        self._phase, self._pts, self._size = phase, pts, size

    @cython.ccall
    def clear(self):
        """Drop every sample."""
        self._first = self._lo = self._end = 0
        self._cx0 = self._cy0 = self._cx1 = self._cy1 = 0.0
        self._sums = array("d", bytes(80))
        self._since_resum = 0
        self._strokes = (0.0, 0.0, 0.0)

    @cython.cfunc
    def _make_room(self, k: cython.Py_ssize_t):
        """Move the window to the start of the buffers, growing them if half would not hold
        the window and k more samples: amortised O(1) per sample."""
        f: cython.Py_ssize_t = self._first
        n: cython.Py_ssize_t = self._end - f
        if f > 0:
            self._phase[:n] = self._phase[f:f + n]
            self._pts[:4 * n] = self._pts[4 * f:4 * (f + n)]
            self._lo -= f
            self._first = 0
            self._end = n
        if 2 * (n + k) > self._size:
            self._reserve(max(2 * self._size, 2 * (n + k)))

    @cython.cfunc
    def _resum(self):
        """Sums over [lo, end) recomputed about the samples' mean."""
        p: cython.double[:] = self._pts
        lo: cython.Py_ssize_t = self._lo
        end: cython.Py_ssize_t = self._end
        i: cython.Py_ssize_t
        c0: cython.double = 0.0
        c1: cython.double = 0.0
        c2: cython.double = 0.0
        c3: cython.double = 0.0
        for i in range(lo, end):
            c0 += p[4 * i]
            c1 += p[4 * i + 1]
            c2 += p[4 * i + 2]
            c3 += p[4 * i + 3]
        nn: cython.double = end - lo
        c0 /= nn
        c1 /= nn
        c2 /= nn
        c3 /= nn
        s: cython.double[:] = self._sums
        for i in range(10):
            s[i] = 0.0
        x0: cython.double
        y0: cython.double
        x1: cython.double
        y1: cython.double
        for i in range(lo, end):
            x0 = p[4 * i] - c0
            y0 = p[4 * i + 1] - c1
            x1 = p[4 * i + 2] - c2
            y1 = p[4 * i + 3] - c3
            s[0] += x0
            s[1] += y0
            s[2] += x0 * x0
            s[3] += x0 * y0
            s[4] += y0 * y0
            s[5] += x1
            s[6] += y1
            s[7] += x1 * x1
            s[8] += x1 * y1
            s[9] += y1 * y1
        self._cx0, self._cy0, self._cx1, self._cy1 = c0, c1, c2, c3
        self._since_resum = 0

    @cython.cfunc
    def _trim(self, entered_from: cython.Py_ssize_t):
        """Drop what the window no longer keeps (the sample just before the first one
        within keep_rad of the last is kept), move lo to the last whole period, add the
        samples [entered_from, end) to the sums and take out those that left."""
        ph: cython.double[:] = self._phase
        p: cython.double[:] = self._pts
        end: cython.Py_ssize_t = self._end
        last: cython.double = ph[end - 1]
        keep_from: cython.double = last - self._keep_rad
        first: cython.Py_ssize_t = self._first
        while first + 1 < end and ph[first + 1] < keep_from:
            first += 1
        if first < end - self._cap:
            first = end - self._cap
        self._first = first
        period_from: cython.double = last - TWO_PI
        old_lo: cython.Py_ssize_t = self._lo
        lo: cython.Py_ssize_t = old_lo if old_lo > first else first   # the cap may cut the period
        while ph[lo] < period_from:                            # stops at the last sample
            lo += 1
        self._lo = lo
        cx0: cython.double = self._cx0
        cy0: cython.double = self._cy0
        cx1: cython.double = self._cx1
        cy1: cython.double = self._cy1
        s: cython.double[:] = self._sums
        sx0: cython.double = s[0]
        sy0: cython.double = s[1]
        sxx0: cython.double = s[2]
        sxy0: cython.double = s[3]
        syy0: cython.double = s[4]
        sx1: cython.double = s[5]
        sy1: cython.double = s[6]
        sxx1: cython.double = s[7]
        sxy1: cython.double = s[8]
        syy1: cython.double = s[9]
        x0: cython.double
        y0: cython.double
        x1: cython.double
        y1: cython.double
        i: cython.Py_ssize_t
        for i in range(entered_from, end):
            x0 = p[4 * i] - cx0
            y0 = p[4 * i + 1] - cy0
            x1 = p[4 * i + 2] - cx1
            y1 = p[4 * i + 3] - cy1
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
        for i in range(old_lo, lo):
            x0 = p[4 * i] - cx0
            y0 = p[4 * i + 1] - cy0
            x1 = p[4 * i + 2] - cx1
            y1 = p[4 * i + 3] - cy1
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
        s[0] = sx0
        s[1] = sy0
        s[2] = sxx0
        s[3] = sxy0
        s[4] = syy0
        s[5] = sx1
        s[6] = sy1
        s[7] = sxx1
        s[8] = sxy1
        s[9] = syy1

    @cython.ccall
    def full(self) -> cython.bint:
        """Whether the samples span a whole period (and are enough for a stroke)."""
        n: cython.Py_ssize_t = self._end - self._first
        if n < self._min_samples:
            return False
        ph: cython.double[:] = self._phase
        return ph[self._end - 1] - ph[self._first] >= TWO_PI

    @cython.cfunc
    def _compute(self) -> tuple:
        """(stroke_A, stroke_B, direction at A) from the sums and one pass for the extremes
        of each support's projection on its major axis, refined by parabolas."""
        lo: cython.Py_ssize_t = self._lo
        end: cython.Py_ssize_t = self._end
        n: cython.Py_ssize_t = end - lo
        if n < 3:
            return (0.0, 0.0, 0.0)
        s: cython.double[:] = self._sums
        inv: cython.double = 1.0 / n
        angle_a: cython.double = 0.5 * atan2(2.0 * (s[3] - s[0] * s[1] * inv),
                                             (s[2] - s[0] * s[0] * inv) - (s[4] - s[1] * s[1] * inv))
        angle_b: cython.double = 0.5 * atan2(2.0 * (s[8] - s[5] * s[6] * inv),
                                             (s[7] - s[5] * s[5] * inv) - (s[9] - s[6] * s[6] * inv))
        ua: cython.double = cos(angle_a)
        va: cython.double = sin(angle_a)
        ub: cython.double = cos(angle_b)
        vb: cython.double = sin(angle_b)
        p: cython.double[:] = self._pts
        # columns: the projection on A's axis, on B's, and their negatives (the maxima of
        # the negatives are the minima), about the origin: a constant shift of each
        # column, which moves both extremes and their parabolas alike
        b0: cython.Py_ssize_t = 4 * lo
        pa: cython.double = p[b0] * ua + p[b0 + 1] * va
        pb: cython.double = p[b0 + 2] * ub + p[b0 + 3] * vb
        best0: cython.double = pa
        best1: cython.double = pb
        best2: cython.double = -pa
        best3: cython.double = -pb
        k0: cython.Py_ssize_t = 0
        k1: cython.Py_ssize_t = 0
        k2: cython.Py_ssize_t = 0
        k3: cython.Py_ssize_t = 0
        i: cython.Py_ssize_t
        for i in range(1, n):
            b0 = 4 * (lo + i)
            pa = p[b0] * ua + p[b0 + 1] * va
            pb = p[b0 + 2] * ub + p[b0 + 3] * vb
            if pa > best0:          # the first occurrence of the largest
                best0 = pa
                k0 = i
            if pb > best1:
                best1 = pb
                k1 = i
            if -pa > best2:
                best2 = -pa
                k2 = i
            if -pb > best3:
                best3 = -pb
                k3 = i
        e0: cython.double = self._extreme(k0, 0, ua, va, ub, vb)
        e1: cython.double = self._extreme(k1, 1, ua, va, ub, vb)
        e2: cython.double = self._extreme(k2, 2, ua, va, ub, vb)
        e3: cython.double = self._extreme(k3, 3, ua, va, ub, vb)
        return (e0 + e2, e1 + e3, angle_a % PI)

    @cython.cfunc
    @cython.exceptval(check=False)
    def _column(self, i: cython.Py_ssize_t, j: cython.int, ua: cython.double, va: cython.double,
                ub: cython.double, vb: cython.double) -> cython.double:
        """Sample i's value in column j: its projection on A's axis (j = 0) or B's (1),
        negated for the minima's columns (2, 3)."""
        p: cython.double[:] = self._pts
        v: cython.double
        if j & 1:
            v = p[4 * i + 2] * ub + p[4 * i + 3] * vb
        else:
            v = p[4 * i] * ua + p[4 * i + 1] * va
        return -v if j & 2 else v

    @cython.cfunc
    def _extreme(self, k: cython.Py_ssize_t, j: cython.int, ua: cython.double, va: cython.double,
                 ub: cython.double, vb: cython.double) -> cython.double:
        """The maximum of column j found at sample k of the period, refined by a parabola:
        centred where both neighbours exist; at an edge of the period orbit's edge rules,
        with the sample before the period where the window keeps it."""
        lo: cython.Py_ssize_t = self._lo
        last: cython.Py_ssize_t = self._end - lo - 1
        c: cython.Py_ssize_t = k if 0 < k < last else (1 if k == 0 else last - 1)
        ym: cython.double = self._column(lo + c - 1, j, ua, va, ub, vb)
        y0: cython.double = self._column(lo + c, j, ua, va, ub, vb)
        yp: cython.double = self._column(lo + c + 1, j, ua, va, ub, vb)
        if k == c:
            return _parabola_vertex(ym, y0, yp)
        before: cython.double
        if k == 0:
            if lo > self._first:
                before = self._column(lo - 1, j, ua, va, ub, vb)
                if ym - before >= 0.0:
                    return _parabola_vertex(before, ym, y0)
            return _edge_extreme(ym, y0, yp, 1.0)
        return _edge_extreme(yp, y0, ym, 1.0)

    @cython.ccall
    def add(self, phases, points):
        """Append samples (phases in rad; points as 4-sequences A.x, A.y, B.x, B.y in m)
        and update the strokes."""
        k: cython.Py_ssize_t = len(phases)
        if len(points) != k:
            raise ValueError(f"{k} phases but {len(points)} points: expected one point per "
                             "phase")
        if k == 0:
            return
        if self._end + k > self._size:
            self._make_room(k)
        end: cython.Py_ssize_t = self._end
        ph: cython.double[:] = self._phase
        p: cython.double[:] = self._pts
        i: cython.Py_ssize_t
        a0: cython.double
        a1: cython.double
        a2: cython.double
        a3: cython.double
        for i in range(k):
            ph[end + i] = phases[i]
            a0, a1, a2, a3 = points[i]
            p[4 * (end + i)] = a0
            p[4 * (end + i) + 1] = a1
            p[4 * (end + i) + 2] = a2
            p[4 * (end + i) + 3] = a3
        self._end = end + k
        if end == 0:                    # first samples: centre the sums on them
            self._resum()
            self._trim(self._end)
        else:
            self._trim(end)
        self._since_resum += k
        if self._since_resum >= self._resum_every:
            self._resum()
        self._strokes = self._compute() if self.full() else (0.0, 0.0, 0.0)

    @cython.ccall
    def strokes(self) -> tuple:
        """(stroke_A, stroke_B in m, direction at A in rad), zeros before one period."""
        return self._strokes

    def export(self) -> tuple:
        """(phases, points as one flat list, lo - first, centre, sums, since_resum,
        strokes): the window as plain data."""
        f: cython.Py_ssize_t = self._first
        e: cython.Py_ssize_t = self._end
        return (self._phase[f:e].tolist(), self._pts[4 * f:4 * e].tolist(), self._lo - f,
                [self._cx0, self._cy0, self._cx1, self._cy1], self._sums.tolist(),
                self._since_resum, list(self._strokes))

    def load(self, phases, points_flat, lo, centre, sums, since_resum, strokes):
        """The inverse of ``export``."""
        n = len(phases)
        if len(points_flat) != 4 * n:
            raise ValueError(f"the window's points have {len(points_flat)} numbers: expected "
                             f"4 per phase, {4 * n}")
        if not (0 <= lo < max(n, 1)):
            raise ValueError(f"stroke window lo = {lo!r} is invalid: expected an index into "
                             f"its {n} samples")
        if (len(centre), len(sums), len(strokes)) != (4, 10, 3):
            raise ValueError("the window's centre, sums and strokes have "
                             f"{len(centre)}, {len(sums)}, {len(strokes)} numbers: expected "
                             "4, 10 and 3")
        size: cython.Py_ssize_t = max(256, 2 * n)
        self._size = 0
        self._end = 0
        self._reserve(size)
        self._phase[:n] = array("d", phases)
        self._pts[:4 * n] = array("d", points_flat)
        self._first = 0
        self._lo = lo
        self._end = n
        self._cx0, self._cy0, self._cx1, self._cy1 = (float(c) for c in centre)
        self._sums = array("d", sums)
        self._since_resum = since_resum
        self._strokes = tuple(float(s) for s in strokes)


# ------------------------------------------------------------------------------ Case 2
@cython.cclass
class TableReplay:
    """One DEM force table replayed by exciter phase (dem_replay.DemTableReplay): the
    table's time is phase / Omega_table, the force the linear interpolation between its
    uniform samples (periodic), rescaled by ``factor``. Built by dem_replay from the table's
    samples and their slopes to the next sample."""

    # per sample F_x, F_y, M and their slopes to the next sample, side by side; a typed
    # view, opened once here and not at every call
    _rows: cython.double[:]
    _n: cython.Py_ssize_t
    _offset: cython.double
    _inv_h: cython.double
    _inv_omega: cython.double
    _factor: cython.double

    def __init__(self, fx, fy, m, dfx, dfy, dm, offset, inv_h, inv_omega, factor):
        columns = (fx, fy, m, dfx, dfy, dm)
        n: cython.Py_ssize_t = len(fx)
        if n < 2 or {len(c) for c in columns} != {n}:
            raise ValueError(f"TableReplay needs at least 2 samples and as many of each "
                             f"column; got {[len(c) for c in columns]} values")
        rows = array("d", bytes(48 * n))
        r: cython.double[:] = rows
        i: cython.Py_ssize_t
        j: cython.Py_ssize_t
        for j in range(6):
            column = columns[j]
            for i in range(n):
                r[6 * i + j] = column[i]
        self._n = n
        self._rows = rows
        self._offset = offset
        self._inv_h = inv_h
        self._inv_omega = inv_omega
        self._factor = factor


@cython.cclass
class FamilyForce:
    """The force of a family of DEM tables at one ore holdup (dem_replay.DemTableFamily):
    the members' forces at the same exciter phase, weighted by the family's weights at that
    holdup (at most two are not zero), plus the external inputs held over the step."""

    _members: list

    def __init__(self, members):
        self._members = list(members)

    @cython.ccall
    def forces(self, phases: list, weights: list, held, share: cython.double) -> list:
        """(F_x, F_y, M) at each exciter phase: ``share`` times the weighted members'
        forces, plus held[0:3] (model frame, full machine)."""
        out = []
        h0: cython.double = held[0]
        h1: cython.double = held[1]
        h2: cython.double = held[2]
        n_members: cython.Py_ssize_t = len(self._members)
        j: cython.Py_ssize_t
        k: cython.Py_ssize_t
        i: cython.Py_ssize_t
        w: cython.double
        u: cython.double
        f: cython.double
        fx: cython.double
        fy: cython.double
        mz: cython.double
        phase: cython.double
        for k in range(len(phases)):
            phase = phases[k]
            fx = 0.0
            fy = 0.0
            mz = 0.0
            for j in range(n_members):
                w = weights[j]
                if w == 0.0:
                    continue
                t: TableReplay = self._members[j]
                u = (phase * t._inv_omega - t._offset) * t._inv_h
                i = cython.cast(cython.Py_ssize_t, floor(u))
                f = u - i
                i = 6 * (i % t._n)
                fx = fx + w * ((t._rows[i] + f * t._rows[i + 3]) * t._factor)
                fy = fy + w * ((t._rows[i + 1] + f * t._rows[i + 4]) * t._factor)
                mz = mz + w * ((t._rows[i + 2] + f * t._rows[i + 5]) * t._factor)
            if share != 1.0:
                fx = share * fx
                fy = share * fy
                mz = share * mz
            out.append((fx + h0, fy + h1, mz + h2))
        return out
