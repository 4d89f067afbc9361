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
from .native import kernel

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
        # the scheme's numbers as the kernel's substeps read them, built here only
        self.scheme_constants = kernel.SchemeConstants(
            alpha_m=scheme.alpha_m, alpha_f=scheme.alpha_f, gamma=scheme.gamma, beta=scheme.beta,
            newton_tol=self.newton_tol_N, newton_max_iter=self.newton_max_iter)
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
        self._scalar_cache: dict[float, object] = {}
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
        return kernel.equilibrium_acceleration(self.model.constants, q, v, F_t, extra,
                                               self.nonlinear)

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
        supports: the criterion of every stepping path (kernel.first_off_supports)."""
        if kernel.first_off_supports([z], self.max_displacement_m, self.max_rotation_rad) < 0:
            return
        x, y, th = z[0], z[1], z[2]
        if not math.isfinite(sum(z)):
            raise DivergenceError(t, "non-finite state")
        raise DivergenceError(
            t, f"x = {x:.4g} m, y = {y:.4g} m, theta = {th:.4g} rad: beyond "
            f"{self.max_displacement_m:g} m or {self.max_rotation_rad:g} rad, the screen has "
            "left its supports")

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

    def linear_step(self, h: float):
        """The linear substep of size h as the kernel runs it (kernel.LinearStep): the
        acceleration rows of recurrence_matrices, then Newmark's q1, v1 from a0 and a1
        (the same recurrence as A z0 + B f, by its rows). Cached per step size."""
        step = self._scalar_cache.get(h)
        if step is None:
            A, B = self._linear_operators(h)[:2]
            s = self.scheme
            step = kernel.LinearStep(A[6:9].ravel().tolist(), B[6:9].ravel().tolist(),
                                     (B[6:9] @ self.model.force_direction).tolist(), h,
                                     s.beta, s.gamma)
            if len(self._scalar_cache) > 16:
                self._scalar_cache.clear()
            self._scalar_cache[h] = step
        return step

    def _linear_substeps(self, z, h: float, F_t, extra, record: bool) -> list:
        return kernel.linear_substeps(z, self.linear_step(h), F_t, extra, record)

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
        rows, iterations, status, k, res = kernel.newton_substeps(
            self.model.constants, self.scheme_constants, z, h, Ftl, exl, record)
        if status == 1:
            raise DivergenceError(t_load[k], "non-finite residual in Newton iterations")
        if status == 2:
            t_start = t_load[0] - (1.0 - self.scheme.alpha_f) * h
            raise NewtonConvergenceError(t_start + (k + 1) * h, res, self.newton_max_iter,
                                         self.newton_tol_N)
        self.newton_iterations += iterations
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
