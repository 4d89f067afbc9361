"""The Newmark family, HHT-alpha and generalised-alpha, as one stepper.

All schemes are the generalised-alpha method of Chung and Hulbert (1993):

    q1 = q0 + h v0 + h^2 ((1/2 - beta) a0 + beta a1)
    v1 = v0 + h ((1 - gamma) a0 + gamma a1)
    M a_{1-am} + f_int(q, v)_{1-af} = f(t0 + (1 - af) h)

with x_{1-a} = (1 - a) x1 + a x0. Newmark is am = af = 0; HHT-alpha is am = 0. The
unknown is a1, so central difference (beta = 0) needs no special case.

The state is small and explicit: ``State(t, q, v, a)``. ``advance(state, H, load)`` takes
ceil(H / h_max) equal substeps.

- Linear model: for each step size the step is a fixed recurrence z1 = A z0 + B f with
  z = (q, v, a); A and B are built once per step size. Many substeps are run as blocks
  of ``BLOCK`` steps with two matrix products (a scan), so the Python cost per step is
  small.
- Nonlinear model: Newton on the residual with the analytic tangent, in plain floats.
  A step converges when the residual's largest component is at most ``newton_tol_N``
  (N for the force rows and, the same number, N m for the moment row);
  otherwise ``NewtonConvergenceError`` names the time, the residual and the iterations.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from .model import ScreenModel
from .native import native as _native

__all__ = ["Scheme", "State", "Load", "Integrator", "SimulationError",
           "NewtonConvergenceError", "DivergenceError"]

G_STANDARD = 9.81  # m/s^2, as the paper (Table 1)


class SimulationError(RuntimeError):
    """A step could not produce a valid state; the previous state is still valid."""


class NewtonConvergenceError(SimulationError):
    def __init__(self, t: float, residual_N: float, iterations: int, tol_N: float):
        self.t, self.residual_N, self.iterations = t, residual_N, iterations
        super().__init__(
            f"Newton iterations did not converge in the step ending at t = {t:.9g} s: "
            f"residual {residual_N:.3e} N (tolerance {tol_N:.3e} N) after {iterations} iterations; "
            f"reduce h_max or check the load")


class DivergenceError(SimulationError):
    def __init__(self, t: float, what: str):
        self.t = t
        super().__init__(f"the state diverged at t = {t:.9g} s ({what}); the step was rejected")


@dataclass(frozen=True)
class Scheme:
    """Parameters of one member of the generalised-alpha family."""

    name: str
    gamma: float
    beta: float
    alpha_m: float = 0.0
    alpha_f: float = 0.0

    def __post_init__(self):
        for key in ("gamma", "beta", "alpha_m", "alpha_f"):
            val = getattr(self, key)
            if not math.isfinite(val):
                raise ValueError(f"{self.name}: {key} = {val!r} is invalid: expected a finite number")
        # Bounds that contain every scheme offered (generalised-alpha at rho_inf = 0 has
        # gamma = 3/2, beta = 1, alpha_m = -1); stability is the caller's choice.
        if self.gamma < 0.0 or self.gamma > 1.5:
            raise ValueError(f"{self.name}: gamma = {self.gamma!r} is invalid: expected 0 <= gamma <= 3/2")
        if self.beta < 0.0 or self.beta > 1.0:
            raise ValueError(f"{self.name}: beta = {self.beta!r} is invalid: expected 0 <= beta <= 1")
        if not (-1.0 <= self.alpha_m <= 0.5) or not (0.0 <= self.alpha_f <= 0.5):
            raise ValueError(f"{self.name}: alpha_m = {self.alpha_m!r}, alpha_f = {self.alpha_f!r} are "
                             "invalid: expected -1 <= alpha_m <= 1/2 and 0 <= alpha_f <= 1/2")

    @classmethod
    def newmark(cls, gamma: float = 0.5, beta: float = 0.25) -> "Scheme":
        return cls(f"Newmark(gamma={gamma:g}, beta={beta:g})", gamma, beta)

    @classmethod
    def average_acceleration(cls) -> "Scheme":
        """Trapezoidal rule: second order, unconditionally stable, no numerical damping."""
        return cls("average acceleration", 0.5, 0.25)

    @classmethod
    def linear_acceleration(cls) -> "Scheme":
        """Second order, stable for omega h <= 2 sqrt(3)."""
        return cls("linear acceleration", 0.5, 1.0 / 6.0)

    @classmethod
    def central_difference(cls) -> "Scheme":
        """Explicit for a diagonal mass matrix and no damping; stable for omega h <= 2."""
        return cls("central difference", 0.5, 0.0)

    @classmethod
    def hht(cls, rho_inf: float) -> "Scheme":
        """HHT-alpha with spectral radius rho_inf at infinite omega h (1/2 <= rho_inf <= 1)."""
        if not (0.5 <= rho_inf <= 1.0):
            raise ValueError(f"HHT-alpha: rho_inf = {rho_inf!r} is invalid: expected 1/2 <= rho_inf <= 1")
        af = (1.0 - rho_inf) / (1.0 + rho_inf)
        return cls(f"HHT-alpha(rho_inf={rho_inf:g})", 0.5 + af, 0.25 * (1.0 + af) ** 2, 0.0, af)

    @classmethod
    def generalized_alpha(cls, rho_inf: float) -> "Scheme":
        """Chung-Hulbert generalised-alpha with spectral radius rho_inf (0 <= rho_inf <= 1)."""
        if not (0.0 <= rho_inf <= 1.0):
            raise ValueError(f"generalised-alpha: rho_inf = {rho_inf!r} is invalid: expected 0 <= rho_inf <= 1")
        am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
        af = rho_inf / (rho_inf + 1.0)
        return cls(f"generalised-alpha(rho_inf={rho_inf:g})", 0.5 - am + af,
                   0.25 * (1.0 - am + af) ** 2, am, af)


@dataclass(frozen=True)
class State:
    """Time (s), displacement q, velocity v and acceleration a (each (3,) in SI)."""

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray

    def as_vector(self) -> np.ndarray:
        return np.concatenate((self.q, self.v, self.a))

    @classmethod
    def from_vector(cls, t: float, z) -> "State":
        z = np.array(z, dtype=float)
        return cls(float(t), z[0:3], z[3:6], z[6:9])


class Load:
    """The time-dependent load: exciter force amplitude F(t) and any other force.

    ``exciter_force(t)`` gives F(t) in N for an array of times; it acts along the
    exciter direction (which turns with the body in the nonlinear model).
    ``extra_force(t)`` gives (N, 3) generalised forces (N, N, N m) in the model frame:
    the ore's force in Case 2 and any external input. Either may be None.
    """

    def __init__(self, exciter_force: Optional[Callable] = None,
                 extra_force: Optional[Callable] = None):
        self.exciter_force = exciter_force
        self.extra_force = extra_force

    def exciter(self, t: np.ndarray) -> np.ndarray:
        if self.exciter_force is None:
            return np.zeros_like(t)
        return np.asarray(self.exciter_force(t), dtype=float)

    def extra(self, t: np.ndarray) -> np.ndarray:
        if self.extra_force is None:
            return np.zeros((t.size, 3))
        return np.asarray(self.extra_force(t), dtype=float).reshape(t.size, 3)


# Grids of steps with more substeps than this are computed when sliced (_SubstepOffsets).
LAZY_GRID_SUBSTEPS = 4096


class _SubstepOffsets:
    """The offsets (k + 1 - shift) h, k = 0 .. m - 1, of a step's substeps, computed when
    indexed or sliced: the same floats as the list ``substep_grid`` builds for short steps
    (the same two operations on the same integers), without holding m of them."""

    __slots__ = ("m", "h", "shift")

    def __init__(self, m: int, h: float, shift: float):
        self.m, self.h, self.shift = m, h, shift

    def __len__(self):
        return self.m

    def __getitem__(self, i):
        if isinstance(i, slice):
            start, stop, stride = i.indices(self.m)
            k = np.arange(start + 1, stop + 1, stride, dtype=float)
            return ((k - self.shift) * self.h).tolist()
        if i < 0:
            i += self.m
        if not 0 <= i < self.m:
            raise IndexError(f"substep {i} of {self.m}")
        return (float(i + 1) - self.shift) * self.h


def substep_count(H: float, h_max: float) -> int:
    """ceil(H / h_max), forgiving the last bits of round-off in H / h_max."""
    ratio = H / h_max
    n = math.ceil(ratio)
    if n > 1 and n - ratio > 1.0 - 1e-9:
        n -= 1
    return max(n, 1)


class Integrator:
    """Steps the screen model with one scheme; no state of its own besides caches."""

    BLOCK = 32

    def __init__(self, model: ScreenModel, scheme: Scheme, h_max: float, *,
                 nonlinear: bool = False, newton_tol_N: Optional[float] = None,
                 newton_max_iter: int = 25, max_displacement_m: float = 1.0,
                 max_rotation_rad: float = 0.5):
        if not (math.isfinite(h_max) and h_max > 0):
            raise ValueError(f"h_max = {h_max!r} is invalid: expected a step > 0 s")
        if newton_max_iter < 1:
            raise ValueError(f"newton_max_iter = {newton_max_iter!r} is invalid: expected >= 1")
        self.model = model
        self.scheme = scheme
        self.h_max = float(h_max)
        self.nonlinear = bool(nonlinear)
        p = model.params
        # A relative tolerance of 1e-10 on the largest forces in play: the exciter and
        # the weight of the body. Round-off in the residual is around 1e-9 N.
        self.newton_tol_N = (1e-10 * (p.F + p.M * G_STANDARD) if newton_tol_N is None
                             else float(newton_tol_N))
        if not (math.isfinite(self.newton_tol_N) and self.newton_tol_N > 0):
            raise ValueError(f"newton_tol_N = {newton_tol_N!r} is invalid: expected > 0 N")
        self.newton_max_iter = int(newton_max_iter)
        self._newton_constants = None       # what the compiled Newton loop reads, once
        # A screen whose cm moves a metre or turns by 0.5 rad (29 deg) has left its
        # supports: its strokes are ~1e-2 m and its rotation ~1e-4 rad. Beyond these the
        # equations still have solutions, but they describe no machine.
        for name, value in (("max_displacement_m", max_displacement_m), ("max_rotation_rad", max_rotation_rad)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} = {value!r} is invalid: expected a positive bound")
        self.max_displacement_m = float(max_displacement_m)
        self.max_rotation_rad = float(max_rotation_rad)
        self._linear_cache: dict[float, tuple] = {}
        self._offsets: dict[float, tuple] = {}
        self._grids: dict[float, tuple] = {}
        self._scalar_cache: dict[float, tuple] = {}
        self._K = tuple(tuple(r) for r in model.K.tolist())
        self._C = tuple(tuple(r) for r in model.C.tolist())
        self._force_direction = tuple(model.force_direction.tolist())
        self.newton_iterations = 0   # total iterations, for benchmarks

    # ------------------------------------------------------------------ set-up
    def initial_state(self, t0: float, q0, v0, load: Load) -> State:
        """State at t0 with the acceleration that satisfies equilibrium there."""
        q0 = np.array(q0, dtype=float).reshape(3)
        v0 = np.array(v0, dtype=float).reshape(3)
        t = np.array([float(t0)])
        F_t = float(load.exciter(t)[0])
        extra = load.extra(t)[0].tolist()
        a0 = self.equilibrium_acceleration(q0.tolist(), v0.tolist(), F_t, extra)
        return State(float(t0), q0, v0, np.array(a0))

    def equilibrium_acceleration(self, q, v, F_t: float, extra) -> tuple:
        """a with M a = F_t e + extra - f_int(q, v): plain floats in and out (N, N m, SI).

        Newmark's a_n is this acceleration; after a jump of the held inputs a step starts
        from it again (ScreenSimulation.step)."""
        model = self.model
        if self.nonlinear:
            f0, f1, f2 = model.internal_force_only(q, v)
            e0, e1, e2 = model.exciter_load(q[2], F_t)
        else:
            (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = self._K
            (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = self._C
            q0, q1, q2 = q
            v0, v1, v2 = v
            f0 = k00 * q0 + k01 * q1 + k02 * q2 + c00 * v0 + c01 * v1 + c02 * v2
            f1 = k10 * q0 + k11 * q1 + k12 * q2 + c10 * v0 + c11 * v1 + c12 * v2
            f2 = k20 * q0 + k21 * q1 + k22 * q2 + c20 * v0 + c21 * v1 + c22 * v2
            d0, d1, d2 = self._force_direction
            e0, e1, e2 = F_t * d0, F_t * d1, F_t * d2
        m0, m1, m2 = model.mass_diagonal
        return ((e0 + extra[0] - f0) / m0, (e1 + extra[1] - f1) / m1, (e2 + extra[2] - f2) / m2)

    def substep_grid(self, H: float):
        """(m, h, load offsets, end offsets) of a step of H: m = ceil(H / h_max) substeps of
        h; loads act at t0 + (k + 1 - alpha_f) h, substep k ends at t0 + (k + 1) h (lists
        of floats, cached per step size)."""
        cached = self._grids.get(H)
        if cached is None:
            m = substep_count(H, self.h_max)
            h = H / m
            if m > LAZY_GRID_SUBSTEPS:
                # A step of very many substeps is taken in chunks: its grid is computed
                # chunk by chunk when sliced, not held as m floats (1.8 GB for H = 1e4 s).
                cached = (m, h, _SubstepOffsets(m, h, self.scheme.alpha_f),
                          _SubstepOffsets(m, h, 0.0))
            else:
                k = np.arange(1, m + 1, dtype=float)
                cached = (m, h, ((k - self.scheme.alpha_f) * h).tolist(), (k * h).tolist())
            if len(self._grids) > 16:
                self._grids.clear()
            self._grids[H] = cached
        return cached

    def run_substeps(self, z, h: float, F_t, extra, t_load, record: bool = True) -> list:
        """Substeps of h from z (q, v, a: 9 floats) under exciter forces F_t (N) and other
        forces extra ((F_x, F_y, M) per substep), in plain floats: the rows (9-tuples) of
        every substep end, or of the last one only. Cheaper than ``advance`` for the few
        substeps of one communication step; the same recurrence to round-off."""
        if self.nonlinear:
            return self._newton_substeps(z, h, F_t, extra, t_load, record)
        return self._linear_substeps(z, h, F_t, extra, record)

    def check_state(self, t: float, z) -> None:
        """Raise DivergenceError if z (q, v, a) is not finite or the screen is off its
        supports: the criterion of every stepping path."""
        x, y, th = z[0], z[1], z[2]
        d, r = self.max_displacement_m, self.max_rotation_rad
        # chained comparisons, not abs and max: this runs at every step
        if -d <= x <= d and -d <= y <= d and -r <= th <= r and math.isfinite(sum(z)):
            return
        if not math.isfinite(sum(z)):     # one sum catches NaN and inf
            raise DivergenceError(t, "non-finite state")
        if max(abs(x), abs(y)) > self.max_displacement_m or abs(th) > self.max_rotation_rad:
            raise DivergenceError(
                t, f"x = {x:.4g} m, y = {y:.4g} m, theta = {th:.4g} rad: beyond "
                f"{self.max_displacement_m:g} m or {self.max_rotation_rad:g} rad, the screen has left its supports")

    def step_times(self, t0: float, H: float) -> tuple[float, np.ndarray]:
        """Substep size h and the times t0 + (k + 1 - alpha_f) h at which loads act."""
        cached = self._offsets.get(H)
        if cached is None:
            n = substep_count(H, self.h_max)
            h = H / n
            cached = (h, (np.arange(1, n + 1, dtype=float) - self.scheme.alpha_f) * h)
            if len(self._offsets) > 16:
                self._offsets.clear()
            self._offsets[H] = cached
        return cached[0], t0 + cached[1]

    # ------------------------------------------------------------------ stepping
    def advance(self, state: State, H: float, load: Load, *, record: bool = False):
        """Advance by H with ceil(H / h_max) equal substeps.

        Returns the new State; with ``record`` also (times (n,), states (n, 9)) of every
        substep end. Raises SimulationError (the given state stays valid) on failure.
        """
        if not (math.isfinite(H) and H > 0):
            raise ValueError(f"step H = {H!r} is invalid: expected a finite step > 0 s")
        h, t_load = self.step_times(state.t, H)
        F_t = load.exciter(t_load)
        extra = load.extra(t_load)
        if not math.isfinite(F_t.sum() + extra.sum()):      # one reduction catches NaN and inf
            raise SimulationError(f"the load is not finite in the step from t = {state.t:.9g} s")
        if self.nonlinear:
            Z = self._run_nonlinear(state, h, F_t, extra, t_load, record)
        else:
            forces = F_t[:, None] * self.model.force_direction + extra
            Z = self._run_linear(state.as_vector(), h, forces, record)
        z_end = Z[-1]
        self.check_state(state.t + H, z_end.tolist())
        z_end = z_end.copy()
        new_state = State(state.t + H, z_end[0:3], z_end[3:6], z_end[6:9])
        if record:
            times = state.t + h * np.arange(1, Z.shape[0] + 1)
            return new_state, (times, Z)
        return new_state

    # ------------------------------------------------------------------ linear
    def linear_recurrence(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """A (9x9) and B (9x3) with z1 = A z0 + B f(t0 + (1 - alpha_f) h)."""
        return self._linear_operators(h)[:2]

    def _linear_operators(self, h: float):
        ops = self._linear_cache.get(h)
        if ops is None:
            ops = self._build_linear_operators(h)
            if len(self._linear_cache) > 16:
                self._linear_cache.clear()
            self._linear_cache[h] = ops
        return ops

    def _build_linear_operators(self, h: float):
        A, B = recurrence_matrices(self.scheme, self.model.M, self.model.C, self.model.K, h)
        m = self.BLOCK
        powers = [np.eye(9)]
        for _ in range(m):
            powers.append(A @ powers[-1])
        P = np.stack(powers[1:])                        # (m, 9, 9): A^1 .. A^m
        PB = np.stack(powers[:m]) @ B                   # (m, 9, 3): A^k B
        i, j = np.indices((m, m))
        T = np.where((i >= j)[:, :, None, None], PB[np.maximum(i - j, 0)], 0.0)   # (m, m, 9, 3)
        T = T.transpose(0, 2, 1, 3)                     # T[i, :, j, :] = A^(i-j) B
        return A, B, P, T.reshape(9 * m, 3 * m)

    def _run_linear(self, z0: np.ndarray, h: float, forces: np.ndarray, record: bool):
        # An unstable scheme overflows here; advance() turns that into a DivergenceError.
        with np.errstate(over="ignore", invalid="ignore"):
            return self._run_linear_blocks(z0, h, forces, record)

    def _run_linear_blocks(self, z0: np.ndarray, h: float, forces: np.ndarray, record: bool):
        A, B, P, T = self._linear_operators(h)
        n = forces.shape[0]
        m = self.BLOCK
        if n <= m:      # one block: two products, whatever n
            f = forces.ravel()
            if not record:
                return (P[n - 1] @ z0 + T[9 * (n - 1):9 * n, :3 * n] @ f)[None, :]
            return (P[:n] @ z0 + (T[:9 * n, :3 * n] @ f).reshape(n, 9))
        nb = -(-n // m)
        U = np.zeros((nb * m, 3))
        U[:n] = forces
        U = U.reshape(nb, 3 * m)
        Am = P[-1]
        if not record:
            # Only block ends are needed: the last 9 rows of T, then the partial last block.
            ends = U[:-1] @ T[-9:].T
            z = self._chain(h, z0, ends)
            last = n - (nb - 1) * m - 1
            return (P[last] @ z + T[9 * last:9 * last + 9] @ U[-1])[None, :]
        Y = (U @ T.T).reshape(nb, m, 9)          # forced part of each block
        starts = np.empty((nb, 9))
        z = z0
        for k in range(nb):
            starts[k] = z
            z = Am @ z + Y[k, -1]
        Z = Y + np.einsum("mij,bj->bmi", P, starts)
        return Z.reshape(nb * m, 9)[:n]

    def _scalar_linear(self, h: float):
        """The linear substep in plain floats: a1 = Aa z0 + S^-1 f with Aa, S^-1 the
        acceleration rows of recurrence_matrices, then Newmark's q1, v1 from a0 and a1
        (the same recurrence as A z0 + B f, by its rows)."""
        ops = self._scalar_cache.get(h)
        if ops is None:
            A, B = self._linear_operators(h)[:2]
            s = self.scheme
            ops = (tuple(A[6:9].ravel().tolist()), tuple(B[6:9].ravel().tolist()),
                   tuple((B[6:9] @ self.model.force_direction).tolist()),
                   (h, h * h * (0.5 - s.beta), h * h * s.beta, h * (1.0 - s.gamma), h * s.gamma))
            if len(self._scalar_cache) > 16:
                self._scalar_cache.clear()
            self._scalar_cache[h] = ops
        return ops

    def _linear_substeps(self, z, h: float, F_t, extra, record: bool) -> list:
        if _native is not None:            # the loop below in C: bitwise the same rows
            ops = self._scalar_linear(h)
            return _native.linear_substeps(z, ops[0], ops[1], ops[2], ops[3], F_t, extra, record)
        return self._py_linear_substeps(z, h, F_t, extra, record)

    def _py_linear_substeps(self, z, h: float, F_t, extra, record: bool) -> list:
        (r00, r01, r02, r03, r04, r05, r06, r07, r08,
         r10, r11, r12, r13, r14, r15, r16, r17, r18,
         r20, r21, r22, r23, r24, r25, r26, r27, r28) = (ops := self._scalar_linear(h))[0]
        s00, s01, s02, s10, s11, s12, s20, s21, s22 = ops[1]
        d0, d1, d2 = ops[2]
        h, hh_b, hhb, h_g, hg = ops[3]
        q0, q1, q2, v0, v1, v2, a0, a1, a2 = z
        rows = []
        for F, (e0, e1, e2) in zip(F_t, extra):
            n0 = (r00 * q0 + r01 * q1 + r02 * q2 + r03 * v0 + r04 * v1 + r05 * v2 + r06 * a0
                  + r07 * a1 + r08 * a2 + s00 * e0 + s01 * e1 + s02 * e2 + d0 * F)
            n1 = (r10 * q0 + r11 * q1 + r12 * q2 + r13 * v0 + r14 * v1 + r15 * v2 + r16 * a0
                  + r17 * a1 + r18 * a2 + s10 * e0 + s11 * e1 + s12 * e2 + d1 * F)
            n2 = (r20 * q0 + r21 * q1 + r22 * q2 + r23 * v0 + r24 * v1 + r25 * v2 + r26 * a0
                  + r27 * a1 + r28 * a2 + s20 * e0 + s21 * e1 + s22 * e2 + d2 * F)
            q0 = q0 + h * v0 + hh_b * a0 + hhb * n0
            q1 = q1 + h * v1 + hh_b * a1 + hhb * n1
            q2 = q2 + h * v2 + hh_b * a2 + hhb * n2
            v0 = v0 + h_g * a0 + hg * n0
            v1 = v1 + h_g * a1 + hg * n1
            v2 = v2 + h_g * a2 + hg * n2
            a0, a1, a2 = n0, n1, n2
            if record:
                rows.append((q0, q1, q2, v0, v1, v2, a0, a1, a2))
        if not record:
            rows.append((q0, q1, q2, v0, v1, v2, a0, a1, a2))
        return rows

    GROUP = 64

    def _chain(self, h: float, z: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """z after len(ends) blocks: z <- A^m z + ends[k], in groups of GROUP blocks."""
        key = ("chain", h)
        R = self._linear_cache.get(key)
        if R is None:
            Am = self._linear_operators(h)[2][-1]
            powers = [np.eye(9)]
            for _ in range(self.GROUP):
                powers.append(Am @ powers[-1])
            R = np.stack(powers)                       # R[j] = (A^m)^j, j = 0 .. GROUP
            self._linear_cache[key] = R
        L = self.GROUP
        nb = ends.shape[0]
        ng, r = divmod(nb, L)
        if ng:
            # S[g] = sum_j R[L-1-j] ends[g L + j]
            S = np.einsum("jab,gjb->ga", R[L - 1::-1], ends[:ng * L].reshape(ng, L, 9))
            RL = R[L]
            for g in range(ng):
                z = RL @ z + S[g]
        if r:
            z = R[r] @ z + np.einsum("jab,jb->a", R[r - 1::-1], ends[ng * L:])
        return z

    # ------------------------------------------------------------------ nonlinear
    def _run_nonlinear(self, state: State, h: float, F_t: np.ndarray, extra: np.ndarray,
                       t_load: np.ndarray, record: bool):
        z = state.q.tolist() + state.v.tolist() + state.a.tolist()
        return np.array(self._newton_substeps(z, h, F_t.tolist(), extra.tolist(),
                                              t_load, record))

    def _newton_substeps(self, z, h: float, Ftl, exl, t_load, record: bool) -> list:
        if _native is None:
            return self._py_newton_substeps(z, h, Ftl, exl, t_load, record)
        constants = self._newton_constants
        if constants is None:
            s, model = self.scheme, self.model
            constants = self._newton_constants = (
                s.alpha_m, s.alpha_f, s.gamma, s.beta, *model.mass_diagonal,
                self.newton_tol_N, float(self.newton_max_iter), model._force_angle,
                model._exciter_moment_arm, *model._moments)
        # the loop below in C: bitwise the same rows and iterations
        rows, iterations, status, k, res = _native.newton_substeps(z, h, Ftl, exl, record,
                                                                   constants)
        if status == 1:
            raise DivergenceError(t_load[k], "non-finite residual in Newton iterations")
        if status == 2:
            t_start = t_load[0] - (1.0 - self.scheme.alpha_f) * h
            raise NewtonConvergenceError(t_start + (k + 1) * h, res, self.newton_max_iter,
                                         self.newton_tol_N)
        self.newton_iterations += iterations
        return rows

    def _py_newton_substeps(self, z, h: float, Ftl, exl, t_load, record: bool) -> list:
        s = self.scheme
        am, af, g, b = s.alpha_m, s.alpha_f, s.gamma, s.beta
        model = self.model
        m0, m1, m2 = model.mass_diagonal
        internal_force = model.internal_force
        exciter = model.exciter_load_and_tangent
        tol = self.newton_tol_N
        max_iter = self.newton_max_iter
        hb, hg = h * h * b, h * g
        cm, cf = 1.0 - am, 1.0 - af
        hh_b = h * h * (0.5 - b)
        h_g = h * (1.0 - g)
        q = tuple(z[0:3])
        v = tuple(z[3:6])
        a = tuple(z[6:9])
        t_start = t_load[0] - (1.0 - af) * h
        f0 = model.internal_force_only(q, v)
        n = len(Ftl)
        rows = []          # plain tuples: cheaper than writing numpy rows step by step
        iterations = 0
        force_only = model.internal_force_only
        for k in range(n):
            Fk = Ftl[k]
            ex0, ex1, ex2 = exl[k]
            qp0 = q[0] + h * v[0] + hh_b * a[0]
            qp1 = q[1] + h * v[1] + hh_b * a[1]
            qp2 = q[2] + h * v[2] + hh_b * a[2]
            vp0 = v[0] + h_g * a[0]
            vp1 = v[1] + h_g * a[1]
            vp2 = v[2] + h_g * a[2]
            # Residual terms that do not change during the iterations.
            c0 = am * m0 * a[0] + af * f0[0] - ex0
            c1 = am * m1 * a[1] + af * f0[1] - ex1
            c2 = am * m2 * a[2] + af * f0[2] - ex2
            a10, a11, a12 = a
            tangent = True
            for it in range(1, max_iter + 1):
                q1 = (qp0 + hb * a10, qp1 + hb * a11, qp2 + hb * a12)
                v1 = (vp0 + hg * a10, vp1 + hg * a11, vp2 + hg * a12)
                # The tangent is needed only if this iterate turns out not converged; the
                # first iterate never is, later ones usually are.
                if tangent:
                    f1, Kt, Ct = internal_force(q1, v1)
                else:
                    f1 = force_only(q1, v1)
                th_m = cf * q1[2] + af * q[2]
                e0, e1, e2, dex, dey = exciter(th_m, Fk)
                r0 = cm * m0 * a10 + cf * f1[0] - e0 + c0
                r1 = cm * m1 * a11 + cf * f1[1] - e1 + c1
                r2 = cm * m2 * a12 + cf * f1[2] - e2 + c2
                # |r| <= tol as chained comparisons (no abs and max calls: the hot loop)
                if -tol <= r0 <= tol and -tol <= r1 <= tol and -tol <= r2 <= tol:
                    break
                res = max(abs(r0), abs(r1), abs(r2))
                if not math.isfinite(res):
                    raise DivergenceError(t_load[k], "non-finite residual in Newton iterations")
                if not tangent:
                    f1, Kt, Ct = internal_force(q1, v1)
                (k00, k01, k02), (k10, k11, k12), (k20, k21, k22) = Kt
                (d00, d01, d02), (d10, d11, d12), (d20, d21, d22) = Ct
                J = ((cm * m0 + cf * (hb * k00 + hg * d00), cf * (hb * k01 + hg * d01),
                      cf * (hb * (k02 - dex) + hg * d02)),
                     (cf * (hb * k10 + hg * d10), cm * m1 + cf * (hb * k11 + hg * d11),
                      cf * (hb * (k12 - dey) + hg * d12)),
                     (cf * (hb * k20 + hg * d20), cf * (hb * k21 + hg * d21),
                      cm * m2 + cf * (hb * k22 + hg * d22)))
                d0, d1, d2 = _solve3(J, -r0, -r1, -r2)
                a10 += d0
                a11 += d1
                a12 += d2
                tangent = False
            else:
                raise NewtonConvergenceError(t_start + (k + 1) * h, res, max_iter, tol)
            iterations += it
            a1 = (a10, a11, a12)
            q, v, a, f0 = q1, v1, a1, f1
            if record:
                rows.append(q + v + a1)
        self.newton_iterations += iterations
        if not record:
            rows.append(tuple(q) + tuple(v) + tuple(a))
        return rows


def recurrence_matrices(scheme: Scheme, M, C, K, h: float):
    """A and B of one step, z1 = A z0 + B f(t0 + (1 - alpha_f) h), z = (q, v, a).

    Any number of degrees of freedom: with M = 1, C = 0, K = omega^2 this is the
    amplification matrix of one oscillator, as the stability map uses it.
    """
    M, C, K = (np.atleast_2d(np.asarray(X, dtype=float)) for X in (M, C, K))
    n = M.shape[0]
    am, af, g, b = scheme.alpha_m, scheme.alpha_f, scheme.gamma, scheme.beta
    S = (1 - am) * M + (1 - af) * g * h * C + (1 - af) * b * h * h * K
    S_inv = np.linalg.inv(S)
    I = np.eye(n)
    # S a1 = f - am M a0 - C (v0 + (1-af) h (1-g) a0) - K (q0 + (1-af)(h v0 + h^2 (1/2-b) a0))
    Aa = -S_inv @ np.hstack((K, C + (1 - af) * h * K,
                             am * M + (1 - af) * h * (1 - g) * C + (1 - af) * h * h * (0.5 - b) * K))
    Aq = np.hstack((I, h * I, h * h * (0.5 - b) * I)) + h * h * b * Aa
    Av = np.hstack((np.zeros((n, n)), I, h * (1 - g) * I)) + h * g * Aa
    A = np.vstack((Aq, Av, Aa))
    B = np.vstack((h * h * b * S_inv, h * g * S_inv, S_inv))
    return A, B


def spectral_radius(scheme: Scheme, omega_h: float, zeta: float = 0.0) -> float:
    """Largest |eigenvalue| of the amplification matrix of one oscillator at omega h."""
    A, _ = recurrence_matrices(scheme, 1.0, 2.0 * zeta * omega_h, omega_h ** 2, 1.0)
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def _solve3(J, b0, b1, b2):
    """Solve a 3x3 system by Cramer's rule (the tangent is well conditioned here)."""
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = J
    c00 = j11 * j22 - j12 * j21
    c01 = j12 * j20 - j10 * j22
    c02 = j10 * j21 - j11 * j20
    det = j00 * c00 + j01 * c01 + j02 * c02
    x0 = (b0 * c00 + j01 * (b2 * j12 - b1 * j22) + j02 * (b1 * j21 - b2 * j11)) / det
    x1 = (j00 * (b1 * j22 - b2 * j12) + b0 * c01 + j02 * (b2 * j10 - b1 * j20)) / det
    x2 = (j00 * (b2 * j11 - b1 * j21) + j01 * (b1 * j20 - b2 * j10) + b0 * c02) / det
    return x0, x1, x2
