"""Equations of motion of the screen, as stated in ``docs/model.md``.

q = (x, y, theta) of the centre of mass, from static equilibrium. Both models share the
geometry of the two supports (lever arms r_A, r_B and the spring and damper values).

- Linear (consistent linearisation): M q'' + C q' + K q = F(t) e + f_ore(t).
- Nonlinear: M q'' + f_int(q, q') = F(t) e(theta) + f_ore(t), with the exact rotation
  of the support points; its analytic tangents are exactly K and C at rest.
- ``printed_linear_matrices``: the paper's equations (5)-(7) as printed, for comparison.

The per-step arithmetic (the nonlinear internal force and its tangents, the exciter's
load, the readout of a state) is ``vibscreen.kernel``'s, on the numbers of this model's
``constants`` record, built here and nowhere else. The array forms below (support motion
and forces of many states at once) are what plans and analyses read.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .native import kernel
from .parameters import ScreenParameters

__all__ = ["Support", "ScreenModel"]


@dataclass(frozen=True)
class Support:
    """One support point: lever arm from the cm (m) and its spring-dampers (SI)."""

    name: str
    r_x: float
    r_y: float
    K_x: float
    K_y: float
    C_x: float
    C_y: float

    @property
    def G(self) -> np.ndarray:
        """Small-rotation map q -> displacement of the support point (2 x 3)."""
        return np.array([[1.0, 0.0, -self.r_y], [0.0, 1.0, self.r_x]])


_MOMENT_NAMES = tuple("Kx, Ky, Cx, Cy, A1, A2, D1, D2, B1, B2, E1, E2, G1, G2, H1, H2, H3, H4, P1, P2, P3".split(", "))


class _SupportMoments:
    """Sums over the supports that make the nonlinear forces a trigonometric polynomial.

    With the rotated lever arm (s_x, s_y) = (c r_x - s r_y, s r_x + c r_y), every sum over
    the supports in the forces, the moment and their tangents is a combination of cos and
    sin of theta with these constant coefficients, so a Newton iteration costs the same
    few dozen flops whatever the number of supports.
    """

    def __init__(self, supports):
        def total(fn):
            return float(sum(fn(sp) for sp in supports))
        self.Kx = total(lambda sp: sp.K_x)
        self.Ky = total(lambda sp: sp.K_y)
        self.Cx = total(lambda sp: sp.C_x)
        self.Cy = total(lambda sp: sp.C_y)
        self.A1 = total(lambda sp: sp.K_x * sp.r_x)
        self.A2 = total(lambda sp: sp.K_x * sp.r_y)
        self.D1 = total(lambda sp: sp.K_y * sp.r_x)
        self.D2 = total(lambda sp: sp.K_y * sp.r_y)
        self.B1 = total(lambda sp: sp.C_x * sp.r_x)
        self.B2 = total(lambda sp: sp.C_x * sp.r_y)
        self.E1 = total(lambda sp: sp.C_y * sp.r_x)
        self.E2 = total(lambda sp: sp.C_y * sp.r_y)
        # sum (K_x - K_y) s_x s_y = cs G1 + (c^2 - s^2) G2
        self.G1 = total(lambda sp: (sp.K_x - sp.K_y) * (sp.r_x ** 2 - sp.r_y ** 2))
        self.G2 = total(lambda sp: (sp.K_x - sp.K_y) * sp.r_x * sp.r_y)
        # sum K_y s_x r_y = c H1 - s H2;  sum K_x s_y r_x = s H3 + c H4
        self.H1 = total(lambda sp: sp.K_y * sp.r_x * sp.r_y)
        self.H2 = total(lambda sp: sp.K_y * sp.r_y ** 2)
        self.H3 = total(lambda sp: sp.K_x * sp.r_x ** 2)
        self.H4 = total(lambda sp: sp.K_x * sp.r_x * sp.r_y)
        # sum (C_y s_x^2 + C_x s_y^2) = c^2 P1 + s^2 P2 + 2 cs P3
        self.P1 = total(lambda sp: sp.C_y * sp.r_x ** 2 + sp.C_x * sp.r_y ** 2)
        self.P2 = total(lambda sp: sp.C_y * sp.r_y ** 2 + sp.C_x * sp.r_x ** 2)
        self.P3 = total(lambda sp: (sp.C_x - sp.C_y) * sp.r_x * sp.r_y)


class ScreenModel:
    """The 3-DOF screen: mass matrix, linear K and C, nonlinear forces and tangents.
    ``bed`` (loading.BedMass): ore carried as mass, added to the mass matrix about the
    cm of ``params``' body, whose coordinates q stay."""

    def __init__(self, params: ScreenParameters, bed=None):
        self.params = params
        self.bed = bed
        cb, sb = math.cos(params.beta), math.sin(params.beta)
        t = (cb, sb)             # along AB, from A to B
        n = (-sb, cb)            # normal to AB, up
        r_A = (-params.a * t[0] - params.h * n[0], -params.a * t[1] - params.h * n[1])
        r_B = (params.b * t[0] - params.h * n[0], params.b * t[1] - params.h * n[1])
        self.supports = (
            Support("A", r_A[0], r_A[1], params.K_ax, params.K_ay, params.C_ax, params.C_ay),
            Support("B", r_B[0], r_B[1], params.K_bx, params.K_by, params.C_bx, params.C_by),
        )
        self.M = np.diag((params.M, params.M, params.I))
        if bed is not None:
            self.M = self.M + bed.mass_matrix()
        self.K = sum(s.G.T @ np.diag((s.K_x, s.K_y)) @ s.G for s in self.supports)
        self.C = sum(s.G.T @ np.diag((s.C_x, s.C_y)) @ s.G for s in self.supports)
        self._force_angle = params.alpha + params.beta
        self._exciter_moment_arm = -params.p * math.cos(params.alpha)
        # Generalised force of a unit exciter force in the linear model.
        self.force_direction = np.array([math.cos(self._force_angle), math.sin(self._force_angle),
                                         self._exciter_moment_arm])
        mo = _SupportMoments(self.supports)
        sa, sb = self.supports
        # The one place the model's numbers enter the kernel's record (kernel.py,
        # ModelConstants, says what each is).
        self.constants = kernel.ModelConstants(
            m0=self.M[0, 0], m1=self.M[1, 1], m2=self.M[2, 2], m02=self.M[0, 2],
            m12=self.M[1, 2], force_angle=self._force_angle,
            moment_arm=self._exciter_moment_arm,
            **dict(zip(("d0", "d1", "d2"), self.force_direction.tolist())),
            **{f"k{i}{j}": self.K[i, j] for i in range(3) for j in range(3)},
            **{f"c{i}{j}": self.C[i, j] for i in range(3) for j in range(3)},
            **{k: getattr(mo, k) for k in _MOMENT_NAMES},
            ra_x=sa.r_x, ra_y=sa.r_y, ka_x=sa.K_x, ka_y=sa.K_y, ca_x=sa.C_x, ca_y=sa.C_y,
            rb_x=sb.r_x, rb_y=sb.r_y, kb_x=sb.K_x, kb_y=sb.K_y, cb_x=sb.C_x, cb_y=sb.C_y)

    # ----------------------------------------------------------------- linear model
    def natural_frequencies_hz(self) -> np.ndarray:
        """Undamped natural frequencies of the linear model, ascending, Hz."""
        import scipy.linalg
        w2 = scipy.linalg.eigh(self.K, self.M, eigvals_only=True)
        return np.sqrt(w2) / (2.0 * math.pi)

    def printed_linear_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """K and C of the paper's equations (5)-(7) exactly as printed (comparison only).

        The x and y rows lack the theta coupling, so K is not symmetric and is not the
        linearisation of the nonlinear model (docs/model.md explains why it is not used).
        """
        p = self.params
        sb, cb = math.sin(p.beta), math.cos(p.beta)
        K = np.array([
            [p.K_ax + p.K_bx, 0.0, 0.0],
            [0.0, p.K_ay + p.K_by, 0.0],
            [-(p.a * p.K_ax + p.b * p.K_bx) * sb, (p.a * p.K_ay - p.b * p.K_by) * cb,
             (p.a ** 2 * p.K_ay + p.b ** 2 * p.K_by) * cb]])
        C = np.array([
            [p.C_ax + p.C_bx, 0.0, 0.0],
            [0.0, p.C_ay + p.C_by, 0.0],
            [-(p.a * p.C_ax + p.b * p.C_bx) * sb, (p.a * p.C_ay - p.b * p.C_by) * cb,
             (p.a ** 2 * p.C_ax + p.b ** 2 * p.C_bx) * sb]])
        return K, C

    # -------------------------------------------------------------- nonlinear model
    def exciter_load(self, theta: float, F_t: float) -> tuple[float, float, float]:
        """Generalised exciter force when the body has turned by theta (nonlinear)."""
        return self.constants.exciter_load(theta, F_t)[:3]

    def internal_force(self, q, v):
        """f_int(q, v) = -(sum of support forces, their moment) and its tangents.

        Returns (f_int, K_t, C_t): f_int a 3-tuple (N, N, N m); K_t = d f_int / d q and
        C_t = d f_int / d v as 3x3 nested tuples.
        """
        mc = self.constants
        mc.internal_force(float(q[0]), float(q[1]), float(q[2]), float(v[0]), float(v[1]),
                          float(v[2]), True)
        return (mc.force(), *mc.tangent_matrices())

    # ---------------------------------------------------------------- support motion
    def support_motion(self, q, v, nonlinear: bool):
        """Displacement and velocity of each support point (arrays, last axis = x, y).

        ``q`` and ``v`` may be (3,) or (N, 3). Returns dict name -> (u, w), each (..., 2).
        The linear model moves the points with G q, the nonlinear one rotates exactly.
        """
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        out = {}
        th, vth = q[..., 2], v[..., 2]
        if nonlinear:
            c, s = np.cos(th), np.sin(th)
        # In place on copies of (x, y) and (v_x, v_y): cheaper than stacking new arrays,
        # which matters when a single state is read out at every communication step.
        for sp in self.supports:
            u = q[..., 0:2].copy()
            w = v[..., 0:2].copy()
            if nonlinear:
                sx = c * sp.r_x - s * sp.r_y
                sy = s * sp.r_x + c * sp.r_y
                u[..., 0] += sx - sp.r_x
                u[..., 1] += sy - sp.r_y
            else:
                sx, sy = sp.r_x, sp.r_y
                u[..., 0] -= sp.r_y * th
                u[..., 1] += sp.r_x * th
            w[..., 0] -= vth * sy
            w[..., 1] += vth * sx
            out[sp.name] = (u, w)
        return out

    def support_forces_on_foundation(self, q, v, nonlinear: bool, motion=None):
        """Dynamic force each support passes to the foundation (preload excluded), N.

        It is the reaction of the force on the body: +K u + C w per axis. ``motion`` may
        pass the result of ``support_motion`` for the same q, v, not to compute it twice.
        """
        if motion is None:
            motion = self.support_motion(q, v, nonlinear)
        out = {}
        for sp in self.supports:
            u, w = motion[sp.name]
            out[sp.name] = u * (sp.K_x, sp.K_y) + w * (sp.C_x, sp.C_y)
        return out
