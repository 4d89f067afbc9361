"""One running screen: parameters -> model -> integrator, plus exciter, ore and outputs.

This is what the FMU wraps, one instance per FMU instance, and what scripts use for a
library run. ``step(H, inputs)`` advances one communication step; on any failure it
raises and keeps the last good state. ``snapshot()`` / ``restore()`` save and restore the
complete internal state (Newmark history, exciter phase, stroke window).
"""
from __future__ import annotations

import copy
import enum
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import orbit
from .excitation import ConstantSpeedExciter, HeldSpeedExciter, SpeedProfile, UnbalancedMassExciter
from .integrators import Integrator, Load, Scheme, SimulationError, State
from .loading import TABLE4_ORE, OreProperties, loaded_screen
from .model import ScreenModel
from .parameters import ParameterError, ScreenParameters, reference_empty_screen
from .steady_state import periodic_steady_state

__all__ = ["OreMode", "ExciterMode", "SimulationConfig", "ScreenSimulation", "Inputs"]


class OreMode(enum.IntEnum):
    EMPTY = 0          # empty screen
    WITH_SCREEN = 1    # Case 1: ore moves with the screen (added mass)
    DEM_TABLE = 2      # Case 2: ore force replayed from a DEM table
    INPUTS = 3         # ore force from the inputs only


class ExciterMode(enum.IntEnum):
    CONSTANT_SPEED = 0     # F sin(2 pi f t)
    UNBALANCED_INPUT = 1   # m_e Omega^2 sin(phi), Omega from the input exciter_speed
    UNBALANCED_PROFILE = 2  # m_e Omega^2 sin(phi), Omega from a SpeedProfile (library only)


@dataclass
class Inputs:
    """Held over a communication step. Forces in N and N m (model frame), speed in rad/s."""

    F_x_ext: float = 0.0
    F_y_ext: float = 0.0
    M_ext: float = 0.0
    exciter_speed: float = 0.0

    def check(self):
        for name in ("F_x_ext", "F_y_ext", "M_ext", "exciter_speed"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"input {name} = {value!r} is invalid: expected a finite number")


@dataclass
class SimulationConfig:
    """Everything that defines a run. ``screen`` is always the EMPTY screen."""

    screen: ScreenParameters = field(default_factory=reference_empty_screen)
    ore_mode: OreMode = OreMode.WITH_SCREEN
    ore: OreProperties = TABLE4_ORE
    dem_table: Optional[object] = None      # a loaded table with force(t) (model frame)
    nonlinear: bool = False
    exciter: ExciterMode = ExciterMode.CONSTANT_SPEED
    m_e: Optional[float] = None             # kg m; default F / (2 pi f)^2
    speed_profile: Optional[SpeedProfile] = None
    h_max: float = 5e-4                      # s
    scheme: Scheme = field(default_factory=Scheme.average_acceleration)
    start_steady: bool = True
    t0: float = 0.0

    def body(self) -> ScreenParameters:
        """The rigid body the model integrates: loaded in Case 1, else the empty screen."""
        if self.ore_mode == OreMode.WITH_SCREEN:
            return loaded_screen(self.screen, self.ore)
        return self.screen


class StrokeWindow:
    """Support-point samples over the last excitation period (2 pi of exciter phase)."""

    def __init__(self):
        self.phase = np.empty(0)
        self.points = np.empty((0, 4))   # A.x, A.y, B.x, B.y

    def add(self, phase: np.ndarray, points: np.ndarray):
        self.phase = np.concatenate((self.phase, phase))
        self.points = np.concatenate((self.points, points))
        keep = self.phase >= self.phase[-1] - 2.0 * math.pi * (1 + 1e-3)
        if not keep[0] or keep.size > 4096:
            first = max(int(np.argmax(keep)) - 1, 0, keep.size - 4096)
            self.phase = self.phase[first:]
            self.points = self.points[first:]
        self._cache = None

    def full(self) -> bool:
        return self.phase.size >= 8 and self.phase[-1] - self.phase[0] >= 2.0 * math.pi

    def strokes(self):
        """(stroke_A, stroke_B in m, direction at A in rad) or zeros before one period."""
        if getattr(self, "_cache", None) is not None:
            return self._cache
        if not self.full():
            result = (0.0, 0.0, 0.0)
        else:
            sel = self.phase >= self.phase[-1] - 2.0 * math.pi
            pts = self.points[sel]
            sA, angA = orbit.stroke(pts[:, 0:2])
            sB, _ = orbit.stroke(pts[:, 2:4])
            result = (sA, sB, angA)
        self._cache = result
        return result


class ScreenSimulation:
    """A running screen. Construct from a ``SimulationConfig``; then ``step`` repeatedly."""

    def __init__(self, config: SimulationConfig):
        self.config = config
        if config.ore_mode == OreMode.DEM_TABLE and config.dem_table is None:
            raise ParameterError("dem_table", None, "a DEM force table for ore_mode 2")
        self.body = config.body()
        self.model = ScreenModel(self.body)
        self.integrator = Integrator(self.model, config.scheme, config.h_max,
                                     nonlinear=config.nonlinear)
        p = self.body
        m_e = p.unbalance_kg_m if config.m_e is None else config.m_e
        if not (math.isfinite(m_e) and m_e > 0):
            raise ParameterError("m_e", m_e, "an unbalance > 0 kg m")
        if config.exciter == ExciterMode.CONSTANT_SPEED:
            self.exciter = ConstantSpeedExciter(p.F, p.omega)
        elif config.exciter == ExciterMode.UNBALANCED_INPUT:
            self.exciter = HeldSpeedExciter(m_e, t0=config.t0)
        elif config.exciter == ExciterMode.UNBALANCED_PROFILE:
            if config.speed_profile is None:
                raise ParameterError("speed_profile", None, "a SpeedProfile for exciter mode 2")
            self.exciter = UnbalancedMassExciter(m_e, config.speed_profile)
        else:
            raise ParameterError("exciter", config.exciter, "0 (constant speed) or 1 (unbalanced mass)")
        self.inputs = Inputs()
        self._load = Load(self.exciter.force, self._extra_force)
        self.stroke_window = StrokeWindow()
        self.state = self._initial_state()

    # ---------------------------------------------------------------- loads
    def _ore_force(self, t: np.ndarray) -> np.ndarray:
        if self.config.ore_mode == OreMode.DEM_TABLE:
            return self.config.dem_table.force(self.exciter.phase(t))
        return np.zeros((np.size(t), 3))

    def _extra_force(self, t: np.ndarray) -> np.ndarray:
        f = self._ore_force(t)
        i = self.inputs
        if i.F_x_ext or i.F_y_ext or i.M_ext:
            f = f + np.array([i.F_x_ext, i.F_y_ext, i.M_ext])
        return f

    def _initial_state(self) -> State:
        cfg = self.config
        t0 = cfg.t0
        q0 = np.zeros(3)
        v0 = np.zeros(3)
        if cfg.start_steady and cfg.exciter == ExciterMode.CONSTANT_SPEED:
            static = None
            if cfg.ore_mode == OreMode.DEM_TABLE:
                static = cfg.dem_table.mean_force()
            ss = periodic_steady_state(self.model, self.body.F, self.body.omega, 0.0, static)
            q0, v0 = ss.q(t0), ss.v(t0)
        elif cfg.start_steady and cfg.ore_mode == OreMode.DEM_TABLE:
            q0 = np.linalg.solve(self.model.K, cfg.dem_table.mean_force())
        return self.integrator.initial_state(t0, q0, v0, self._load)

    # ---------------------------------------------------------------- stepping
    @property
    def t(self) -> float:
        return self.state.t

    def step(self, H: float, inputs: Optional[Inputs] = None, exciter_rate: float = 0.0):
        """Advance one communication step of H seconds with inputs held over it."""
        if inputs is not None:
            inputs.check()
        saved_inputs = self.inputs
        saved_exciter = self.exciter.state() if isinstance(self.exciter, HeldSpeedExciter) else None
        try:
            if inputs is not None:
                self.inputs = inputs
            if saved_exciter is not None:
                self.exciter.begin_step(self.state.t, self.inputs.exciter_speed, exciter_rate)
            new_state, (times, Z) = self.integrator.advance(self.state, H, self._load, record=True)
            if saved_exciter is not None:
                self.exciter.end_step(new_state.t)
        except Exception:
            self.inputs = saved_inputs
            if saved_exciter is not None:
                self.exciter.set_state(saved_exciter)
            raise
        motion = self.model.support_motion(Z[:, 0:3], Z[:, 3:6], self.config.nonlinear)
        pts = np.hstack((motion["A"][0], motion["B"][0]))
        self.stroke_window.add(self.exciter.phase(times), pts)
        self.state = new_state

    def run(self, t_end: float, H: float, inputs: Optional[Inputs] = None):
        """Step to t_end with communication step H; returns times and (q, v, a) rows."""
        n = int(round((t_end - self.t) / H))
        times = np.empty(n)
        rows = np.empty((n, 9))
        for k in range(n):
            self.step(H, inputs)
            times[k] = self.t
            rows[k] = self.state.as_vector()
        return times, rows

    # ---------------------------------------------------------------- outputs
    def outputs(self) -> dict:
        """Current values of everything the FMU reports (SI units)."""
        s = self.state
        motion = self.model.support_motion(s.q, s.v, self.config.nonlinear)
        forces = self.model.support_forces_on_foundation(s.q, s.v, self.config.nonlinear)
        ore = self.ore_force_now()
        sA, sB, angA = self.stroke_window.strokes()
        out = {"x": s.q[0], "y": s.q[1], "theta": s.q[2],
               "v_x": s.v[0], "v_y": s.v[1], "v_theta": s.v[2],
               "a_x": s.a[0], "a_y": s.a[1], "a_theta": s.a[2],
               "F_ore_x": ore[0], "F_ore_y": ore[1], "M_ore_z": ore[2],
               "stroke_A": sA, "stroke_B": sB, "stroke_angle_A": angA}
        for name in ("A", "B"):
            u = motion[name][0]
            out[f"{name}.x"], out[f"{name}.y"] = u[0], u[1]
            out[f"{name}.F_x"], out[f"{name}.F_y"] = forces[name][0], forces[name][1]
        return {k: float(v) for k, v in out.items()}

    def ore_force_now(self) -> np.ndarray:
        """Ore force applied at the current time (model frame, N, N, N m)."""
        return self._ore_force(np.array([self.state.t]))[0]

    # ---------------------------------------------------------------- FMU state
    def snapshot(self):
        """A deep copy of everything that evolves; ``restore`` puts it back."""
        ex = self.exciter.state() if isinstance(self.exciter, HeldSpeedExciter) else None
        return copy.deepcopy((self.state, self.inputs, ex,
                              self.stroke_window.phase, self.stroke_window.points))

    def restore(self, snap):
        state, inputs, ex, phase, points = copy.deepcopy(snap)
        self.state, self.inputs = state, inputs
        if ex is not None:
            self.exciter.set_state(ex)
        self.stroke_window.phase, self.stroke_window.points = phase, points
        self.stroke_window._cache = None


