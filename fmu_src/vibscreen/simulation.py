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
import os
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from . import orbit
from .excitation import ConstantSpeedExciter, HeldSpeedExciter, SpeedProfile, UnbalancedMassExciter
from .integrators import DivergenceError, Integrator, Load, Scheme, SimulationError, State, substep_count as _substeps
from .loading import TABLE4_ORE, OreProperties, loaded_screen
from .model import ScreenModel
from .parameters import ParameterError, ScreenParameters, reference_empty_screen
from .steady_state import periodic_steady_state

__all__ = ["OreMode", "ExciterMode", "SimulationConfig", "ScreenSimulation", "Inputs", "Plan",
           "OUTPUT_NAMES"]

# The order in which ``ScreenSimulation.outputs()`` and ``Plan.rows`` report the outputs;
# the FMU declares its outputs in this order.
OUTPUT_NAMES = ("x", "y", "theta", "v_x", "v_y", "v_theta", "a_x", "a_y", "a_theta",
                "A.x", "A.y", "B.x", "B.y", "A.F_x", "A.F_y", "B.F_x", "B.F_y",
                "F_ore_x", "F_ore_y", "M_ore_z", "stroke_A", "stroke_B", "stroke_angle_A")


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


class _SingleThreadedBlas:
    """Run OpenBLAS on the calling thread only, for the duration of a ``with`` block.

    The plan's matrix products are small (at most a few hundred by a few hundred); with
    OpenBLAS's worker threads they ran 20 times slower inside an FMU (the threads spin and
    compete with the importer's and pythonfmu's threads on a 2-core machine: 5.7 ms instead
    of 0.25 ms for 2048 substeps). The previous thread count is restored on exit, so the
    host's own numpy work is unaffected outside the block. Where numpy's OpenBLAS cannot be
    found (another BLAS, another platform) this does nothing.
    """

    _get = _set = None
    _looked = False

    @classmethod
    def _find(cls):
        cls._looked = True
        try:
            import ctypes
            with open("/proc/self/maps") as maps:
                paths = {line.split()[-1] for line in maps
                         if "openblas" in line and line.rstrip().endswith(".so")}
            for path in sorted(paths):
                lib = ctypes.CDLL(path)
                for prefix in ("scipy_openblas", "openblas"):
                    for suffix in ("64_", ""):
                        get = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                        set_ = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                        if get is not None and set_ is not None:
                            get.restype = ctypes.c_int
                            set_.argtypes = [ctypes.c_int]
                            cls._get, cls._set = get, set_
                            return
        except OSError:
            pass

    def __enter__(self):
        if not self._looked:
            self._find()
        self._previous = self._get() if self._get is not None else None
        if self._previous is not None and self._previous != 1:
            self._set(1)
        return self

    def __exit__(self, *exc):
        if self._previous is not None and self._previous != 1:
            self._set(self._previous)
        return False


# FMU parameter name -> ScreenParameters field, for the parameters of the EMPTY screen.
SCREEN_FIELD_OF = {"F": "F", "f": "f", "alpha": "alpha", "beta": "beta",
                   "M_em": "M", "I_em": "I", "h_em": "h", "a_em": "a", "b_em": "b", "p_em": "p",
                   "K_ax": "K_ax", "K_bx": "K_bx", "K_ay": "K_ay", "K_by": "K_by",
                   "C_ax": "C_ax", "C_bx": "C_bx", "C_ay": "C_ay", "C_by": "C_by"}


def config_from_parameters(values: dict, dem_table_loader=None) -> SimulationConfig:
    """A SimulationConfig from the FMU's parameter values (names as the FMU declares them).

    Raises ParameterError naming the FMU variable, its value and what is allowed.
    ``dem_table_loader(name, scale)`` returns the loaded table for ore_mode 2 (the FMU
    passes one that looks in its resources).
    """
    field_of = {v: k for k, v in SCREEN_FIELD_OF.items()}
    try:
        screen = ScreenParameters(**{lib: values[fmu] for fmu, lib in SCREEN_FIELD_OF.items()})
    except ParameterError as e:
        raise ParameterError(field_of.get(e.name, e.name), e.value, e.allowed) from None

    def integer(name, allowed_values, meaning):
        v = values[name]
        if isinstance(v, bool) or int(v) != v or int(v) not in allowed_values:
            raise ParameterError(name, v, meaning)
        return int(v)

    def real(name, ok, meaning):
        v = values[name]
        if not (isinstance(v, (int, float)) and math.isfinite(v) and ok(v)):
            raise ParameterError(name, v, meaning)
        return float(v)

    ore_mode = OreMode(integer("ore_mode", (0, 1, 2, 3),
                               "0 (empty), 1 (ore with the screen), 2 (DEM table) or 3 (inputs only)"))
    exciter = ExciterMode(integer("exciter", (0, 1),
                                  "0 (constant speed f) or 1 (unbalanced mass, speed input)"))
    for name in ("c", "d"):
        real(name, lambda v: v >= 0.0, "a distance >= 0 m")
    for name in ("a_ore", "h_ore"):
        real(name, lambda v: True, "a finite distance in m")
    try:
        ore = OreProperties(M_ore=values["M_ore"], I_ore=values["I_ore"],
                            a_ore=values["a_ore"], h_ore=values["h_ore"])
    except ParameterError as e:
        raise ParameterError(e.name, e.value, e.allowed) from None
    m_e = real("m_e", lambda v: v >= 0.0,
               "an unbalance >= 0 kg m (0: derive F / (2 pi f)^2)")
    h_max = real("h_max", lambda v: 0.0 < v <= 0.1,
                 "an internal step in (0, 0.1] s")
    gamma = real("newmark_gamma", lambda v: 0.5 <= v <= 1.0,
                 "a Newmark gamma in [0.5, 1] (below 1/2 the scheme amplifies)")
    beta = real("newmark_beta", lambda v: 0.0 <= v <= 0.5, "a Newmark beta in [0, 0.5]")
    scale = real("dem_scale", lambda v: v > 0.0,
                 "a scale factor > 0 from the DEM slice to the machine")
    table = None
    if ore_mode == OreMode.DEM_TABLE:
        if dem_table_loader is None:
            raise ParameterError("dem_table", values["dem_table"],
                                 "a DEM table, but no table loader is available")
        table = dem_table_loader(values["dem_table"], scale)
    return SimulationConfig(
        screen=screen, ore_mode=ore_mode, ore=ore, dem_table=table,
        nonlinear=bool(values["nonlinear"]), exciter=exciter,
        m_e=None if m_e == 0.0 else m_e, h_max=h_max,
        scheme=Scheme.newmark(gamma, beta), start_steady=bool(values["start_steady"]),
        t0=float(values.get("start_time", 0.0)))


def dem_table_names(tables_dir) -> list:
    """Names of the DEM tables under ``tables_dir`` (folders with data and metadata)."""
    if tables_dir is None or not os.path.isdir(tables_dir):
        return []
    from .dem_table import available_tables
    return available_tables(tables_dir)


def load_dem_table(name_or_path: str, scale: float, tables_dir=None):
    """The DEM force table for ore_mode 2, as ScreenSimulation uses it.

    ``name_or_path`` is a table name under ``tables_dir`` (the FMU's resources/dem_tables)
    or a path to a table folder. ``scale`` is the FMU's dem_scale: the table's forces are
    stored for the machine at the table's own dem_scale and are rescaled by the ratio.
    Raises ParameterError naming the available tables when the table is not found, and
    quoting the reader's message when it is malformed.
    """
    from .dem_table import TableError, load_table
    names = dem_table_names(tables_dir)
    path = name_or_path
    if not os.path.isdir(path):
        if tables_dir is not None and name_or_path in names:
            path = os.path.join(tables_dir, name_or_path)
        else:
            listing = ", ".join(names) if names else "none are shipped in this build"
            raise ParameterError("dem_table", name_or_path,
                                 f"the name of a shipped table ({listing}) or a path to a "
                                 "table folder")
    try:
        table = load_table(path)
    except (TableError, OSError) as e:
        raise ParameterError("dem_table", name_or_path, f"a valid DEM force table ({e})") from None
    return DemTableReplay(table, scale)


class DemTableReplay:
    """What ScreenSimulation needs from a table: force(phase) (N, 3) and mean_force().

    The table is replayed by exciter phase, so that a run-up or another speed meets the
    ore's force at the same point of the exciter's turn: the table's own time is
    phase / Omega_table, with Omega_table = 2 pi f of the table's excitation (the table's
    force_at applies its exciter angle at t = 0). Forces are rescaled from the table's
    dem_scale to the FMU's.

    force_at is a scalar call; a plan needs thousands of values at once. The table's replay
    is periodic linear interpolation between samples stamped at interval centres (the
    format's convention, dem_table.py), so the samples are read back with force_at at
    those centres and the same interpolation is done on arrays. At construction the array
    replay is checked against force_at at 257 times spread over two periods of the table;
    if they differ by more than round-off the scalar loop is used instead.
    """

    def __init__(self, table, scale: float):
        self.table = table
        table_scale = float(table.metadata["dem_scale"])
        self.factor = float(scale) / table_scale
        self.omega_table = 2.0 * math.pi * float(table.frequency_hz)
        self._vectorised = self._build_arrays()

    def _build_arrays(self) -> bool:
        t = self.table
        h = float(t.sample_interval_s)
        n = int(round(float(t.period_total_s) / h))
        shift = float(t.exciter_angle_at_t0_rad) / self.omega_table
        self._offset = 0.5 * h + shift            # first sample: half an interval in
        self._inv_h = 1.0 / h
        self._n = n
        nodes = self._offset + h * np.arange(n)
        self._samples = np.array([t.force_at(x) for x in nodes.tolist()], dtype=float)
        probe = np.linspace(-0.3, 2.3, 257) * float(t.period_total_s) + 0.1234 * h
        want = np.array([t.force_at(x) for x in probe.tolist()], dtype=float)
        got = self._interp(probe)
        scale = max(float(np.abs(want).max()), 1e-300)
        return bool(np.abs(got - want).max() <= 1e-12 * scale)

    def _interp(self, t_table: np.ndarray) -> np.ndarray:
        u = (t_table - self._offset) * self._inv_h
        i = np.floor(u)
        w = (u - i)[:, None]
        i = i.astype(np.int64) % self._n
        j = i + 1
        j[j == self._n] = 0
        f = self._samples
        return f[i] + w * (f[j] - f[i])

    def force(self, phase) -> np.ndarray:
        ph = np.atleast_1d(np.asarray(phase, dtype=float))
        t_table = ph * (1.0 / self.omega_table)
        if self._vectorised:
            out = self._interp(t_table)
        else:
            force_at = self.table.force_at
            out = np.array([force_at(x) for x in t_table.tolist()],
                           dtype=float).reshape(-1, 3)
        if self.factor != 1.0:
            out *= self.factor
        return out

    def mean_force(self) -> np.ndarray:
        return self.factor * np.asarray(self.table.mean_force(), dtype=float)


# StrokeWindow keeps at most this many substep samples (memory bound); one excitation
# period must fit, which ScreenSimulation checks against h_max and f.
_WINDOW_CAP = 65536
# The rules StrokeWindow and its vectorised twin _window_strokes share: a window is kept
# a little longer than one period (so that the period's first sample is never dropped),
# and a stroke needs at least _WINDOW_MIN_SAMPLES samples spanning a whole period.
_TWO_PI = 2.0 * math.pi
_WINDOW_KEEP_RAD = _TWO_PI * (1 + 1e-3)
_WINDOW_MIN_SAMPLES = 8


class StrokeWindow:
    """Support-point samples over the last excitation period (2 pi of exciter phase)."""

    def __init__(self):
        self.phase = np.empty(0)
        self.points = np.empty((0, 4))   # A.x, A.y, B.x, B.y

    def add(self, phase: np.ndarray, points: np.ndarray):
        self.phase = np.concatenate((self.phase, phase))
        self.points = np.concatenate((self.points, points))
        keep = self.phase >= self.phase[-1] - _WINDOW_KEEP_RAD
        if not keep[0] or keep.size > _WINDOW_CAP:
            first = max(int(np.argmax(keep)) - 1, 0, keep.size - _WINDOW_CAP)
            self.phase = self.phase[first:]
            self.points = self.points[first:]
        self._cache = None

    def full(self) -> bool:
        return (self.phase.size >= _WINDOW_MIN_SAMPLES
                and self.phase[-1] - self.phase[0] >= _TWO_PI)

    def strokes(self):
        """(stroke_A, stroke_B in m, direction at A in rad) or zeros before one period."""
        if getattr(self, "_cache", None) is not None:
            return self._cache
        if not self.full():
            result = (0.0, 0.0, 0.0)
        else:
            sel = self.phase >= self.phase[-1] - _TWO_PI
            lo = int(np.argmax(sel))
            (sA, angA), (sB, _) = orbit.strokes(self.points[lo:],
                                                self.points[lo - 1] if lo > 0 else None)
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
        if config.h_max * self.body.f * _WINDOW_CAP < 1.05:
            raise ParameterError("h_max", config.h_max,
                                 f"a step >= {1.05 / (self.body.f * _WINDOW_CAP):.3g} s: the stroke "
                                 f"window holds {_WINDOW_CAP} substeps, one period at f = {self.body.f:g} Hz "
                                 "must fit")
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
                # a copy: the caller may change its object and pass it again
                self.inputs = copy.copy(inputs)
            if saved_exciter is not None:
                self.exciter.begin_step(self.state.t, self.inputs.exciter_speed, exciter_rate)
            start = self._start_state(self.inputs != saved_inputs or exciter_rate != 0.0)
            new_state, (times, Z) = self.integrator.advance(start, H, self._load, record=True)
            phases = self.exciter.phase(times)      # before end_step drops the rate
            if saved_exciter is not None:
                self.exciter.end_step(new_state.t)
        except Exception:
            self.inputs = saved_inputs
            if saved_exciter is not None:
                self.exciter.set_state(saved_exciter)
            raise
        motion = self.model.support_motion(Z[:, 0:3], Z[:, 3:6], self.config.nonlinear)
        pts = np.hstack((motion["A"][0], motion["B"][0]))
        self.stroke_window.add(phases, pts)
        self.state = new_state
        # the support motion at the step's end, for outputs() not to compute it again
        self._motion_now = (new_state, {k: (u[-1], w[-1]) for k, (u, w) in motion.items()})

    def _start_state(self, load_jumped: bool) -> State:
        """The state to start a step from, once the held inputs for it are in place.

        Held inputs make the load jump at communication points. Newmark's a_n is the
        equilibrium acceleration at t_n, so after a jump it is taken again from the load
        just after t_n; stepping on with the old a_n would integrate the jump with the
        wrong end value and make the error first order in h (measured: a run-up with the
        speed fed per step converged as h, not h^2). Generalised-alpha's a_n is not an
        equilibrium acceleration, so it is left as it is.
        """
        scheme = self.config.scheme
        if not load_jumped or scheme.alpha_m or scheme.alpha_f:
            return self.state
        s = self.state
        return self.integrator.initial_state(s.t, s.q, s.v, self._load)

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
        cached = getattr(self, "_motion_now", None)
        if cached is not None and cached[0] is s:
            motion = cached[1]
        else:
            motion = self.model.support_motion(s.q, s.v, self.config.nonlinear)
        forces = self.model.support_forces_on_foundation(s.q, s.v, self.config.nonlinear, motion)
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
        """Force applied at the cm now besides the exciter (model frame, N, N, N m).

        It is the DEM table's force (ore_mode 2) plus the external inputs, so in ore_mode 3
        it is the inputs themselves; zero for the empty screen and Case 1 without inputs.
        """
        return self._extra_force(np.array([self.state.t]))[0]

    # ---------------------------------------------------------------- planning ahead
    def plan(self, H: float, n: int, inputs: Optional[Inputs] = None) -> "Plan":
        """The next n communication steps of H seconds with the inputs held, in one go.

        The result is what n calls of ``step(H, inputs)`` would give (to round-off: the
        time grid is t + j H instead of a running sum, and the linear recurrence runs in
        blocks), but the work is vectorised over all steps. Nothing here changes; apply
        the first k steps with ``commit(plan, k)``. Raises like ``step`` if the first step
        fails; a failure later in the plan shortens it (``plan.n``) to the steps before it.
        """
        if not (math.isfinite(H) and H > 0):
            raise ValueError(f"step H = {H!r} is invalid: expected a finite step > 0 s")
        if n < 1:
            raise ValueError(f"plan length n = {n!r} is invalid: expected >= 1 steps")
        inputs = self.inputs if inputs is None else inputs
        inputs.check()
        saved_inputs = self.inputs
        saved_exciter = self.exciter.state() if isinstance(self.exciter, HeldSpeedExciter) else None
        try:
            self.inputs = inputs
            with _SingleThreadedBlas():
                return self._plan(H, n, inputs, inputs != saved_inputs)
        finally:
            self.inputs = saved_inputs
            if saved_exciter is not None:
                self.exciter.set_state(saved_exciter)

    def _plan(self, H: float, n: int, inputs: Inputs, inputs_changed: bool = False) -> "Plan":
        cfg, integ = self.config, self.integrator
        s0 = self.state
        t_start = s0.t
        steps = np.arange(1, n + 1, dtype=float)
        t_comm = t_start + steps * H                         # end of each step
        t_comm[0] = t_start + H                              # as step() computes it
        m = _substeps(H, integ.h_max)
        h = H / m
        sub = np.arange(1, m + 1, dtype=float)
        t_begin = np.concatenate(([t_start], t_comm[:-1]))
        t_load = (t_begin[:, None] + (sub - integ.scheme.alpha_f) * h).ravel()
        t_sub = (t_begin[:, None] + sub * h).ravel()           # end of each substep
        if isinstance(self.exciter, HeldSpeedExciter):
            # The speed is held over the whole plan, so the phase is linear in t from the
            # current phase: one begin_step for all n steps.
            self.exciter.begin_step(t_start, inputs.exciter_speed, 0.0)
        s0 = self._start_state(inputs_changed)
        F_t = self._load.exciter(t_load)
        extra = self._load.extra(t_load)
        if not (np.all(np.isfinite(F_t)) and np.all(np.isfinite(extra))):
            raise SimulationError(f"the load is not finite in the steps from t = {t_start:.9g} s")
        if cfg.nonlinear:
            try:
                Z = integ._run_nonlinear(s0, h, F_t, extra, t_load, True)
            except SimulationError:
                if n == 1:
                    raise
                # Plan fewer steps (half, recursively, down to one): the caller reaches
                # the failing step one step at a time and gets the error with the state
                # before it intact.
                return self._plan(H, max(1, n // 2), inputs, inputs_changed)
        else:
            forces = F_t[:, None] * self.model.force_direction + extra
            Z = integ._run_linear(s0.as_vector(), h, forces, True)
        Zc = Z[m - 1::m]                                     # state at each step end
        # The integrator's own criterion (Integrator.advance): non-finite, or the screen
        # beyond max_displacement_m / max_rotation_rad, i.e. off its supports.
        with np.errstate(invalid="ignore"):
            bad = (~np.all(np.isfinite(Zc), axis=1)
                   | (np.max(np.abs(Zc[:, :2]), axis=1) > integ.max_displacement_m)
                   | (np.abs(Zc[:, 2]) > integ.max_rotation_rad))
        if bad.any():
            first_bad = int(np.argmax(bad))
            if first_bad == 0:
                # one ordinary step raises the integrator's own DivergenceError
                self.integrator.advance(s0, H, self._load)
                raise DivergenceError(t_comm[0], "non-finite or off the supports")
            return self._plan(H, first_bad, inputs, inputs_changed)
        nonlinear = cfg.nonlinear
        motion_sub = self.model.support_motion(Z[:, 0:3], Z[:, 3:6], nonlinear)
        pts_sub = np.hstack((motion_sub["A"][0], motion_sub["B"][0]))
        phase_sub = np.asarray(self.exciter.phase(t_sub), dtype=float)
        win_phase = np.concatenate((self.stroke_window.phase, phase_sub))
        win_points = np.concatenate((self.stroke_window.points, pts_sub))
        offset = self.stroke_window.phase.size
        ends = offset + m * np.arange(1, n + 1) - 1
        strokes, firsts = _window_strokes(win_phase, win_points, ends)
        q, v, a = Zc[:, 0:3], Zc[:, 3:6], Zc[:, 6:9]
        motion = self.model.support_motion(q, v, nonlinear)
        forces_fdn = self.model.support_forces_on_foundation(q, v, nonlinear)
        ore = self._extra_force(t_comm)
        cols = np.column_stack((
            q, v, a, motion["A"][0], motion["B"][0], forces_fdn["A"], forces_fdn["B"],
            ore, strokes))
        exciter_end = None
        if isinstance(self.exciter, HeldSpeedExciter):
            ex_phase = np.asarray(self.exciter.phase(t_comm), dtype=float)
            exciter_end = (t_comm, ex_phase, float(inputs.exciter_speed))
        return Plan(H=H, n=n, inputs=copy.copy(inputs), t=t_comm, Z=Zc, rows=cols.tolist(),
                    win_phase=win_phase, win_points=win_points, ends=ends, firsts=firsts,
                    exciter_end=exciter_end)

    def commit(self, plan: "Plan", k: int):
        """Make the state that after the first k (1 <= k <= plan.n) steps of ``plan``."""
        if not 1 <= k <= plan.n:
            raise ValueError(f"commit k = {k!r} is invalid: expected 1 <= k <= {plan.n}")
        j = k - 1
        self.state = State.from_vector(float(plan.t[j]), plan.Z[j])
        self.inputs = copy.copy(plan.inputs)
        if plan.exciter_end is not None:
            t_c, ph_c, speed = plan.exciter_end
            self.exciter.set_state((float(t_c[j]), float(ph_c[j]), speed, 0.0))
        e, f = int(plan.ends[j]), int(plan.firsts[j])
        self.stroke_window.phase = plan.win_phase[f:e + 1].copy()
        self.stroke_window.points = plan.win_points[f:e + 1].copy()
        self.stroke_window._cache = None

    def snap_time(self, t: float, tolerance_s: float):
        """Put the current state at time t, which may differ from it by round-off only.

        Importers compute communication points as start + k H or as sums, which drift
        from this object's own time grid by a few ulps; the state is kept and relabelled.
        """
        if not abs(t - self.state.t) <= tolerance_s:
            raise ValueError(f"time {t!r} s is invalid: expected the current time "
                             f"{self.state.t!r} s within {tolerance_s:.3g} s")
        self.state = State(float(t), self.state.q, self.state.v, self.state.a)
        if isinstance(self.exciter, HeldSpeedExciter):
            _, ph, w, rate = self.exciter.state()
            self.exciter.set_state((float(t), ph, w, rate))

    def output_row(self) -> list:
        """``outputs()`` as a list of floats in the order of OUTPUT_NAMES."""
        out = self.outputs()
        return [out[name] for name in OUTPUT_NAMES]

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




@dataclass
class Plan:
    """Communication steps computed ahead by ``ScreenSimulation.plan``.

    ``t[j]``, ``Z[j]`` (q, v, a) and ``rows[j]`` (the outputs in OUTPUT_NAMES order, plain
    floats) are the state after step j + 1. The stroke window after step j + 1 is
    ``win_*[firsts[j]:ends[j] + 1]``.
    """

    H: float
    n: int
    inputs: Inputs
    t: np.ndarray
    Z: np.ndarray
    rows: list
    win_phase: np.ndarray
    win_points: np.ndarray
    ends: np.ndarray
    firsts: np.ndarray
    exciter_end: Optional[tuple]


def _window_strokes(phase: np.ndarray, points: np.ndarray, ends: np.ndarray):
    """StrokeWindow's strokes after each of several additions, vectorised.

    ``phase`` (P,) and ``points`` (P, 4) are the window before the additions followed by
    the new samples; ``ends[j]`` is the index of the last sample after addition j. Returns
    (strokes (n, 3): stroke_A, stroke_B in m and direction at A in rad, zero while the
    window spans less than one period; firsts (n,): first sample StrokeWindow would keep).
    Same rules as StrokeWindow.add/full/strokes and orbit.stroke, evaluated at once; the
    covariance comes from prefix sums and the major axis from the closed form of a 2x2
    eigenproblem, which agree with orbit.stroke to round-off.
    """
    n = ends.size
    last = phase[ends]
    thr = np.searchsorted(phase, last - _WINDOW_KEEP_RAD, side="left")
    firsts = np.maximum(np.maximum(thr - 1, 0), ends + 1 - _WINDOW_CAP)
    full = (ends - firsts + 1 >= _WINDOW_MIN_SAMPLES) & (last - phase[firsts] >= _TWO_PI)
    out = np.zeros((n, 3))
    idx_full = np.flatnonzero(full)
    if idx_full.size == 0:
        return out, firsts
    e = ends[idx_full]
    lo = np.maximum(np.searchsorted(phase, last[idx_full] - _TWO_PI, side="left"),
                    firsts[idx_full])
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
        angle = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)     # major axis of the scatter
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
    """orbit.strokes' parabola-refined extreme of each window, found at column k.

    Window j is samples start[j] .. start[j] + L - 1 of (xs, ys) projected on (ux, uy)[j],
    its first skip[j] columns outside the window; an extreme found there is the window's
    first sample. The same rule as orbit._refined_extreme: centred where both neighbours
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
    edge = orbit._edge_extreme(y0, ym, yp, sign)
    return np.where(ok, y0 - 0.125 * (yp - ym) ** 2 / safe, np.where(centred, y0, edge))