"""One running screen: parameters -> model -> integrator, with its exciter, ore and outputs.

This is where a communication step is taken (``ScreenSimulation.step``) and where the
outputs come from (``output_row``, in the order of OUTPUT_NAMES). A step holds its inputs,
takes ceil(H / h_max) Newmark substeps in plain floats (a step has a handful of them,
where numpy's per-call cost would dominate), feeds every substep's support points to the
stroke window, and on any failure raises and keeps the last good state. ``snapshot`` /
``restore`` save and restore everything that evolves, as plain data.

Stepping many steps ahead at once (vectorised) is ``vibscreen.planner``; the stroke window
is ``vibscreen.stroke_window``; the DEM force replay ``vibscreen.dem_replay``.
"""
from __future__ import annotations

import contextlib
import enum
import math
from dataclasses import dataclass, field
from typing import NamedTuple, Optional

import numpy as np

from .excitation import ConstantSpeedExciter, HeldSpeedExciter, SpeedProfile, UnbalancedMassExciter
from .bed_regime import (RegimeLaw, SteadyThrow, deck_end_positions, speed_shares,
                         throws_increase)
from .integrators import G_STANDARD, Integrator, Load, Scheme, State
from .loading import TABLE4_ORE, CarriedOre, OreProperties, loaded_screen
from .model import ScreenModel
from .native import kernel
from .parameters import ParameterError, ScreenParameters, reference_empty_screen
from .steady_state import periodic_steady_state
from .stroke_window import WINDOW_CAP, StrokeWindow

__all__ = ["OreMode", "ExciterMode", "SimulationConfig", "ScreenSimulation", "Inputs",
           "OUTPUT_NAMES", "INPUT_NAMES"]

# The order of ``ScreenSimulation.output_row()`` and of a plan's rows; the FMU declares its
# outputs in this order. F_load_* is everything applied at the cm besides the exciter and
# the supports: the DEM table's ore force (ore_mode 2) plus the external inputs.
OUTPUT_NAMES = ("x", "y", "theta", "v_x", "v_y", "v_theta", "a_x", "a_y", "a_theta",
                "A.x", "A.y", "B.x", "B.y", "A.F_x", "A.F_y", "B.F_x", "B.F_y",
                "F_load_x", "F_load_y", "M_load_z", "stroke_A", "stroke_B", "stroke_angle_A")
INPUT_NAMES = ("F_x_ext", "F_y_ext", "M_ext", "exciter_speed")
# A step's substeps are taken in chunks of at most this many, so that one step's memory
# (its substep rows) is bounded whatever the step size.
_CHUNK_SUBSTEPS = 4096


class OreMode(enum.IntEnum):
    EMPTY = 0          # empty screen
    WITH_SCREEN = 1    # Case 1: ore moves with the screen (added mass)
    DEM_TABLE = 2      # Case 2: ore force replayed from a DEM table
    INPUTS = 3         # ore force from the inputs only


class ExciterMode(enum.IntEnum):
    CONSTANT_SPEED = 0     # F sin(2 pi f t)
    UNBALANCED_INPUT = 1   # m_e Omega^2 sin(phi), Omega from the input exciter_speed
    UNBALANCED_PROFILE = 2  # m_e Omega^2 sin(phi), Omega from a SpeedProfile (library only)


class Inputs(NamedTuple):
    """Held over a communication step. Forces in N and N m (model frame, at the cm), speed
    in rad/s. A tuple: ``ScreenSimulation.step`` also takes any 4 numbers in this order."""

    F_x_ext: float = 0.0
    F_y_ext: float = 0.0
    M_ext: float = 0.0
    exciter_speed: float = 0.0

    def check(self):
        check_inputs(self)


def check_inputs(values) -> tuple:
    """The 4 inputs as a tuple of floats; ValueError naming the first that is not finite."""
    f_x, f_y, m, w = values
    total = f_x + f_y + m + w
    if total - total != 0.0:               # NaN or inf somewhere (or an overflowing sum)
        for name, value in zip(INPUT_NAMES, values):
            if not math.isfinite(value):
                raise ValueError(f"input {name} = {value!r} is invalid: expected a finite number")
    return (float(f_x), float(f_y), float(m), float(w))


@dataclass
class SimulationConfig:
    """Everything that defines a run. ``screen`` is always the EMPTY screen."""

    screen: ScreenParameters = field(default_factory=reference_empty_screen)
    ore_mode: OreMode = OreMode.WITH_SCREEN
    ore: OreProperties = TABLE4_ORE
    # ore_mode 2: a dem_replay.DemTableFamily (tables at several feeds), or one
    # DemTableReplay (a family of one); the force applied is the family's at the holdup
    # ore_holdup_kg (default: that of the table the family is named after)
    dem_table: Optional[object] = None
    ore_holdup_kg: Optional[float] = None
    # ore_mode 2: the feed's classes the tables did not simulate, carried as mass in
    # proportion to the holdup (loading.CarriedOre: where the ore sits, kg per kg of
    # holdup), their weight applied; None: none
    carried_ore: Optional[CarriedOre] = None
    # ore_mode 2: how the ore acts at the decks' present throw (bed_regime.RegimeLaw; it
    # needs carried_ore's placing for the ore that rides), with the upper deck's ends
    # beyond the supports (c, d, m); None: the tables' force at every speed
    regime_law: Optional[RegimeLaw] = None
    deck_ends_m: tuple = (1.065, 1.220)
    nonlinear: bool = False
    exciter: ExciterMode = ExciterMode.CONSTANT_SPEED
    unbalance_kg_m: Optional[float] = None  # m_u e of exciters 1, 2; default F / (2 pi f)^2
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


def make_exciter(config: SimulationConfig, body: ScreenParameters):
    """The exciter of a configuration (each has the interface of vibscreen.excitation)."""
    if config.exciter == ExciterMode.CONSTANT_SPEED:
        return ConstantSpeedExciter(body.F, body.omega)    # F = 0: no excitation, allowed
    unbalance = body.unbalance_kg_m if config.unbalance_kg_m is None else config.unbalance_kg_m
    if not (math.isfinite(unbalance) and unbalance > 0):
        raise ParameterError("unbalance_kg_m", unbalance, "an unbalance > 0 kg m")
    if config.exciter == ExciterMode.UNBALANCED_INPUT:
        return HeldSpeedExciter(unbalance, t0=config.t0)
    if config.exciter == ExciterMode.UNBALANCED_PROFILE:
        if config.speed_profile is None:
            raise ParameterError("speed_profile", None, "a SpeedProfile for exciter mode 2")
        return UnbalancedMassExciter(unbalance, config.speed_profile)
    raise ParameterError("exciter", config.exciter, "0 (constant speed) or 1 (unbalanced mass)")


class ScreenSimulation:
    """A running screen. Construct from a ``SimulationConfig``; then ``step`` repeatedly."""

    SNAPSHOT_VERSION = 3

    def __init__(self, config: SimulationConfig):
        self.config = config
        if config.ore_mode == OreMode.DEM_TABLE and config.dem_table is None:
            raise ParameterError("dem_table", None, "a DEM force table for ore_mode 2")
        self.body = config.body()
        # the constant-speed exciter's speed (None: another exciter), read every step
        self._omega = (self.body.omega if config.exciter == ExciterMode.CONSTANT_SPEED
                       else None)
        if config.h_max * self.body.f * WINDOW_CAP < 1.05:
            raise ParameterError("h_max", config.h_max,
                                 f"a step >= {1.05 / (self.body.f * WINDOW_CAP):.3g} s: the stroke "
                                 f"window holds {WINDOW_CAP} substeps, one period at f = {self.body.f:g} Hz "
                                 "must fit")
        self.nonlinear = bool(config.nonlinear)
        self.exciter = make_exciter(config, self.body)
        self._z = None
        self._restart_acceleration = not (config.scheme.alpha_m or config.scheme.alpha_f)
        self._dem = None
        self._carried = None
        self._carried_kg = None       # the carried ore's mass in the model now (None: none)
        self._law = None
        # the regime (bed_regime): the DEM force's share, the conveyed share, the throw
        # numbers at the deck's ends, the regime and the speed they were read at
        self._coupling, self._pulsation, self._transport = 1.0, 1.0, 1.0
        self._throws, self._regime, self._regime_speed = (0.0, 0.0), 3, None
        # the throws of the family's runs at other speeds (None: none placed by the throw)
        self._speed_throws = None
        self.speed_runs_note = None     # why they are not used, where they are not
        self._ore_holdup_kg = 0.0
        holdup = 0.0
        if config.ore_mode == OreMode.DEM_TABLE:
            dem = config.dem_table
            self._dem = dem.family()
            holdup = float(self._dem.reference_holdup_kg
                           if config.ore_holdup_kg is None else config.ore_holdup_kg)
            carried = config.carried_ore
            if carried is not None and (carried.kg_per_holdup_kg > 0.0 or config.regime_law):
                self._carried = carried
                self._carried_unit_weight = np.asarray(carried.shape.with_mass(1.0).weight(
                    G_STANDARD))
                self._carried_unit_weight_floats = tuple(self._carried_unit_weight.tolist())
                self._held_and_carried_at = (None, None)
            if config.regime_law is not None:
                if self._carried is None:
                    raise ParameterError("regime_law", config.regime_law,
                                         "a law together with carried_ore (where the ore that "
                                         "rides the decks sits)")
                self._law = config.regime_law
                # the throw is read off one screen whatever is carried (the law was fitted
                # on it, vibscreen.dem.regime_fit): the empty screen carrying the family's
                # unsimulated classes at its reference holdup, not the ore that rides
                share = self._dem.simulated_share
                self._throw = SteadyThrow(ScreenModel(self.body, carried.shape.with_mass(
                    (1.0 - share) / share * float(self._dem.reference_holdup_kg))),
                    deck_end_positions(self.body, *config.deck_ends_m))
                if self._dem.speed_members:
                    # this simulation sets the shares of the family's runs at other speeds
                    # (the family is its own: the products read the same shares)
                    self._family_throw, *speed_throws = (self._mean_throw(
                        2.0 * math.pi * float(r.table.frequency_hz))
                        for r in (self._dem.reference,) + self._dem.speed_members)
                    if throws_increase(speed_throws, self._family_throw):
                        self._speed_throws = tuple(speed_throws)
                    else:
                        # no exciter force, or a screen whose throw falls with the speed
                        # there: the runs cannot be told apart by the throw
                        speeds = ", ".join(f"{r.table.frequency_hz:g}"
                                           for r in self._dem.speed_members)
                        self.speed_runs_note = (
                            f"the DEM runs at other speeds ({speeds} Hz) "
                            f"are not used: this screen's throw numbers at their speeds and "
                            f"the family's ({', '.join(f'{x:.3g}' for x in speed_throws)}, "
                            f"{self._family_throw:.3g}) do not "
                            "increase with the speed, so the force cannot be placed between "
                            "them by the throw; the family's runs at "
                            f"{self._dem.reference.table.frequency_hz:g} Hz act at every speed")
                self._set_regime(self._speed_now(config.t0, 0.0))
        self._set_model(None if self._carried is None else self._per_kg() * holdup)
        self.ore_holdup_kg = holdup   # ore whose force is applied (ore_mode 2), kg
        # Newmark's a_n is an equilibrium acceleration, taken again after a jump of the
        # held inputs (start_of_step) or of the carried mass (_set_model); generalised-
        # alpha's is not.
        self._held = (0.0, 0.0, 0.0, 0.0)
        self.load = Load(self.exciter.force, self.applied_forces)
        self.stroke_window = StrokeWindow()
        s = self._initial_state()
        self._t = s.t
        self._z = tuple(s.as_vector().tolist())

    def _initial_state(self) -> State:
        cfg = self.config
        t0 = cfg.t0
        q0 = np.zeros(3)
        v0 = np.zeros(3)
        static = None
        if self._dem is not None:
            static = self._coupling * self._dem.mean_force(self.ore_holdup_kg) \
                + self._carried_weight(self.ore_holdup_kg)
        if cfg.start_steady and cfg.exciter == ExciterMode.CONSTANT_SPEED:
            ss = periodic_steady_state(self.model, self.body.F, self.body.omega, 0.0, static)
            q0, v0 = ss.q(t0), ss.v(t0)
        elif cfg.start_steady and self._dem is not None:
            q0 = np.linalg.solve(self.model.K, static)
        return self.integrator.initial_state(t0, q0, v0, self.load)

    # ---------------------------------------------------------------- carried ore
    # The carried ore's mass enters the model (its mass matrix, the integrator's
    # recurrences) in steps: the model is rebuilt when the mass it carries and the mass
    # the holdup gives part by more than this share of the body's whole mass, so that its
    # natural frequencies are within half of it (5e-4) of those of the exact mass, and a
    # holdup that moves with the feed does not rebuild it at every step. Its weight, a
    # force, follows the holdup exactly.
    CARRIED_MASS_REL_STEP = 1e-3

    def _set_model(self, carried_kg, keep_state: bool = False):
        bed = None if carried_kg is None else self._carried.shape.with_mass(carried_kg)
        self.model = ScreenModel(self.body, bed)
        self.integrator = Integrator(self.model, self.config.scheme, self.config.h_max,
                                     nonlinear=self.config.nonlinear)
        self._carried_kg = carried_kg
        if not keep_state and self._z is not None and self._restart_acceleration:
            # the mass changed, the motion did not: Newmark's a_n is the equilibrium
            # acceleration of the new mass (as after a jump of the load, start_of_step)
            t, z = self._t, self._z
            self._z = z[0:6] + self.integrator.equilibrium_acceleration(
                z[0:3], z[3:6], self.exciter.force_at(t), self._applied_force_at(t, self._held))

    # ---------------------------------------------------------------- regime
    def _speed_now(self, t: float, held_speed: float) -> float:
        """The exciter's speed for a step from t (rad/s): its own, or the held input."""
        if self._omega is not None:
            return self._omega
        if self.config.exciter == ExciterMode.UNBALANCED_INPUT:
            return float(held_speed)
        return float(self.exciter.speed(t))

    def _set_regime(self, speed: float) -> bool:
        """The throw numbers, the DEM force's share and the conveyed share at this speed
        (bed_regime), and the shares of the family's runs at other speeds; the same speed,
        the same regime. Returns whether they were set anew."""
        if speed == self._regime_speed:
            return False
        exciter = self.config.exciter
        force = self.body.F if exciter == ExciterMode.CONSTANT_SPEED else (
            self.exciter.unbalance_kg_m * speed * speed)
        self._throws = self._throw(force, speed)
        throw = 0.5 * (self._throws[0] + self._throws[1])
        self._coupling, self._pulsation, self._transport = self._law.at(throw)
        self._regime = self._law.regime(speed, throw)
        if self._speed_throws is not None:
            self._dem.set_speed_shares(speed_shares(throw, self._speed_throws,
                                                    self._family_throw))
        self._regime_speed = speed
        return True

    def _mean_throw(self, speed: float) -> float:
        """The throw number (the two ends' mean) the exciter gives at this speed: its
        unbalance turning at it (exciter 0: F / Omega^2, as the runs' F (f / f_0)^2)."""
        unbalance = (self.body.F / (self.body.omega * self.body.omega)
                     if self.config.exciter == ExciterMode.CONSTANT_SPEED
                     else self.exciter.unbalance_kg_m)
        ends = self._throw(unbalance * speed * speed, speed)
        return 0.5 * (ends[0] + ends[1])

    def _per_kg(self) -> float:
        """The carried ore per kg of holdup: the unsimulated classes, and the share of the
        holdup that rides the decks instead of acting through the DEM force."""
        r = self._carried.kg_per_holdup_kg
        return r + (1.0 - self._coupling) if self._law is not None else r

    @property
    def transport(self) -> float:
        """The share of the holdup law's outflow conveyed at the present regime (1 without
        a regime law)."""
        return self._transport

    @property
    def regime(self) -> tuple:
        """(throw number at the feed end, at the discharge end, ore_regime, the coupling w,
        the pulsation p, the transport tau; bed_regime): ore_mode 2 with a regime law;
        else (0, 0, 3, 1, 1, 1)."""
        return (*self._throws, self._regime, self._coupling, self._pulsation, self._transport)

    def _needs_model(self, holdup_kg: float) -> bool:
        """Whether a step starting at this holdup needs the model rebuilt."""
        if self._carried is None:
            return False
        target = self._per_kg() * holdup_kg
        return abs(target - self._carried_kg) > self.CARRIED_MASS_REL_STEP * (
            self.body.M + target)

    def steps_on_this_model(self, holdups_kg) -> int:
        """How many of these holdups in a row (a plan's, step by step) keep the model."""
        for j, m in enumerate(holdups_kg):
            if self._needs_model(m):
                return j
        return len(holdups_kg)

    @property
    def ore_holdup_kg(self) -> float:
        return self._ore_holdup_kg

    @ore_holdup_kg.setter
    def ore_holdup_kg(self, value: float):
        self._ore_holdup_kg = float(value)
        if self._needs_model(self._ore_holdup_kg):
            self._set_model(self._per_kg() * self._ore_holdup_kg)

    @property
    def carried_ore_kg(self) -> float:
        """The carried ore's mass now (its weight is applied), kg; 0 without it."""
        return 0.0 if self._carried is None else self._per_kg() * self._ore_holdup_kg

    def _carried_weight(self, holdup_kg) -> np.ndarray:
        """The carried ore's weight at the cm for one holdup or an array of them."""
        if self._carried is None:
            return np.zeros(3) if np.ndim(holdup_kg) == 0 else np.zeros((np.size(holdup_kg), 3))
        w = self._carried_unit_weight
        m = self._per_kg() * np.asarray(holdup_kg, dtype=float)
        return m * w if np.ndim(holdup_kg) == 0 else m[:, None] * w

    # ---------------------------------------------------------------- state
    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> State:
        """The current state (t, q, v, a) as arrays (a copy)."""
        return State.from_vector(self._t, self._z)

    @property
    def inputs(self) -> Inputs:
        """The inputs held over the last step."""
        return Inputs(*self._held)

    def set_state(self, t: float, z, inputs) -> None:
        """Put the screen at time t in state z (q, v, a) with these inputs held last."""
        self._t = float(t)
        self._z = tuple(float(x) for x in z)
        self._held = check_inputs(inputs)

    def snap_time(self, t: float, tolerance_s: float):
        """Put the current state at time t, which may differ from it by round-off only.

        Importers compute communication points as start + k H or as sums, which drift
        from this object's own time grid by a few ulps; the state is kept and relabelled
        (the next step's begin_step relabels the exciter)."""
        if not abs(t - self._t) <= tolerance_s:
            raise ValueError(f"time {t!r} s is invalid: expected the current time "
                             f"{self._t!r} s within {tolerance_s:.3g} s")
        self._t = float(t)

    def snapshot(self) -> dict:
        """Everything that evolves, as plain data (floats, lists; versioned)."""
        return dict(version=self.SNAPSHOT_VERSION, t=self._t, z=list(self._z),
                    inputs=list(self._held), exciter=list(self.exciter.state()),
                    ore_holdup_kg=self.ore_holdup_kg, carried_kg=self._carried_kg,
                    regime_speed=self._regime_speed, window=self.stroke_window.snapshot())

    def restore(self, snap: dict):
        if snap.get("version") != self.SNAPSHOT_VERSION:
            raise ValueError(f"simulation snapshot version {snap.get('version')!r} is "
                             f"invalid: expected {self.SNAPSHOT_VERSION}")
        # a state off the supports is none this simulation could have reached: refused
        # before anything changes, not left for every later step to fail on
        self.integrator.check_state(float(snap["t"]), snap["z"])
        carried = snap["carried_kg"]
        if (carried is None) != (self._carried is None):
            raise ValueError(f"simulation snapshot carried_kg = {carried!r} is invalid: "
                             f"expected {'a mass' if self._carried else 'None'} (this "
                             f"simulation {'carries' if self._carried else 'carries no'} ore)")
        speed = snap["regime_speed"]
        if (speed is None) != (self._law is None):
            raise ValueError(f"simulation snapshot regime_speed = {speed!r} is invalid: "
                             f"expected {'a speed' if self._law else 'None'} (this simulation "
                             f"{'has' if self._law else 'has no'} regime law)")
        if speed is not None:
            self._regime_speed = None
            self._set_regime(float(speed))
        if carried is not None and float(carried) != self._carried_kg:
            self._set_model(float(carried), keep_state=True)    # the state's own model
        self.set_state(snap["t"], snap["z"], snap["inputs"])
        self._ore_holdup_kg = float(snap["ore_holdup_kg"])
        self.exciter.set_state(tuple(snap["exciter"]))
        self.stroke_window.restore(snap["window"])

    @contextlib.contextmanager
    def trial(self, inputs):
        """Hold ``inputs`` for a computation ahead (a plan) and put the held inputs and the
        exciter back afterwards, whatever happens."""
        saved_inputs, saved_exciter = self._held, self.exciter.state()
        self._held = check_inputs(inputs)
        try:
            yield
        finally:
            self._held = saved_inputs
            self.exciter.set_state(saved_exciter)

    # ---------------------------------------------------------------- loads
    def applied_forces(self, t: np.ndarray, holdup_kg=None) -> np.ndarray:
        """(N, 3) forces at the cm besides the exciter at times t (exciter phases valid):
        the DEM tables' at the ore holdup (ore_mode 2; ``holdup_kg`` one per t, default
        the current one) plus the held external inputs (N, N, N m)."""
        fx, fy, m, _ = self._held
        if self._dem is not None:
            holdup = self.ore_holdup_kg if holdup_kg is None else holdup_kg
            f = self._dem.force(self.exciter.phase(t), holdup)
            w, p = self._coupling, self._pulsation
            if w != 1.0 or p != 1.0:
                # the regime's shares: p of the oscillating force, w of its mean
                f = p * f + (w - p) * self._dem.mean_force(holdup)
            if self._carried is not None:
                f = f + self._carried_weight(holdup)
        else:
            f = np.zeros((np.size(t), 3))
        if fx or fy or m:
            f = f + np.array([fx, fy, m])
        return f

    def _applied_force_at(self, t: float, held) -> tuple:
        if self._dem is None:
            return (held[0], held[1], held[2])
        return self._dem.force_at_phase(self.exciter.phase_at(t), self._ore_holdup_kg,
                                        self._held_and_carried(held), self._pulsation)

    def _held_and_carried(self, held) -> tuple:
        """The held external forces plus the carried ore's weight and, with a regime, the
        share w - p of the tables' mean force that p leaves out (N, N, N m), plain floats.
        A step reads it two or three times: it is kept for the last inputs, holdup and
        regime (the regime's speed fixes its shares w, p and the speed runs')."""
        if self._carried is None:
            return (held[0], held[1], held[2])
        key = (held, self._ore_holdup_kg, self._regime_speed)
        if key == self._held_and_carried_at[0]:
            return self._held_and_carried_at[1]
        m_holdup = self._ore_holdup_kg
        m = self._per_kg() * m_holdup
        u0, u1, u2 = self._carried_unit_weight_floats
        w0, w1, w2 = m * u0, m * u1, m * u2
        d = self._coupling - self._pulsation
        if d != 0.0:
            f0, f1, f2 = self._dem.mean_force(m_holdup).tolist()
            w0, w1, w2 = w0 + d * f0, w1 + d * f1, w2 + d * f2
        out = (held[0] + w0, held[1] + w1, held[2] + w2)
        self._held_and_carried_at = (key, out)
        return out

    def applied_force_now(self) -> tuple:
        """Force applied at the cm now besides the exciter (model frame, N, N, N m): the DEM
        table's force (ore_mode 2) plus the external inputs, so in ore_mode 3 the inputs
        themselves; zero for the empty screen and Case 1 without inputs."""
        return self._applied_force_at(self._t, self._held)

    # ---------------------------------------------------------------- stepping
    def start_of_step(self, load_jumped: bool) -> tuple:
        """The state (q, v, a) a step starts from, once its held inputs are in place and
        the exciter's step has begun.

        Held inputs make the load jump at communication points. Newmark's a_n is the
        equilibrium acceleration at t_n, so after a jump it is taken again from the load
        just after t_n; stepping on with the old a_n would integrate the jump with the
        wrong end value and make the error first order in h (a run-up with the speed fed
        per step then converges as h, not h^2). Generalised-alpha's a_n is not an
        equilibrium acceleration, so it is left as it is.
        """
        z = self._z
        if not (load_jumped and self._restart_acceleration):
            return z
        t = self._t
        a = self.integrator.equilibrium_acceleration(
            z[0:3], z[3:6], self.exciter.force_at(t), self._applied_force_at(t, self._held))
        return z[0:6] + a

    def step(self, H: float, inputs=None, exciter_rate: float = 0.0):
        """Advance one communication step of H seconds with ``inputs`` (Inputs or 4 numbers,
        default: the last ones) held over it. Raises (SimulationError, ValueError) and
        keeps the last good state on failure."""
        if not (H > 0.0 and H < math.inf):
            raise ValueError(f"step H = {H!r} is invalid: expected a finite step > 0 s")
        held = self._held if inputs is None else check_inputs(inputs)
        grid = self.integrator.substep_grid(H)
        saved_inputs, saved_exciter = self._held, self.exciter.state()
        saved_window = self.stroke_window.snapshot() if grid[0] > _CHUNK_SUBSTEPS else None
        saved_regime = (self._coupling, self._pulsation, self._transport, self._throws, self._regime,
                        self._regime_speed, self.model, self.integrator, self._carried_kg,
                        self._z)
        saved_shares = () if self._dem is None else self._dem.speed_shares
        try:
            self._held = held
            if self._law is not None:
                # the regime of this step's speed, and (where it moved) the model that
                # carries its ore
                if self._set_regime(self._speed_now(self._t, held[3])):
                    self.ore_holdup_kg = self._ore_holdup_kg
            self._advance(H, grid, held != saved_inputs or exciter_rate != 0.0, exciter_rate)
        except Exception:
            self._held = saved_inputs
            self.exciter.set_state(saved_exciter)
            if saved_window is not None:
                self.stroke_window.restore(saved_window)
            (self._coupling, self._pulsation, self._transport, self._throws, self._regime,
             self._regime_speed,
             self.model, self.integrator, self._carried_kg, self._z) = saved_regime
            if saved_shares:
                self._dem.set_speed_shares(saved_shares)
            raise

    def _advance(self, H: float, grid, jumped: bool, exciter_rate: float):
        t0 = self._t
        ex, integ, held = self.exciter, self.integrator, self._held
        ex.begin_step(t0, held[3], exciter_rate)
        z = self.start_of_step(jumped)
        m, h, load_offsets, end_offsets = grid
        force_at, phase_at = ex.force_at, ex.phase_at
        constants, nonlinear = self.model.constants, self.nonlinear
        support_points = kernel.support_points
        for c0 in range(0, m, _CHUNK_SUBSTEPS):
            c1 = min(m, c0 + _CHUNK_SUBSTEPS)
            if c1 - c0 < m:
                loads, ends = load_offsets[c0:c1], end_offsets[c0:c1]
            else:
                loads, ends = load_offsets, end_offsets
            t_load = [t0 + o for o in loads]
            if self._dem is None:
                extra = [(held[0], held[1], held[2])] * (c1 - c0)
            else:
                extra = self._dem.forces_at_phases([phase_at(t) for t in t_load],
                                                   self._ore_holdup_kg,
                                                   self._held_and_carried(held), self._pulsation)
            rows = integ.run_substeps(z, h, list(map(force_at, t_load)), extra, t_load)
            z = rows[-1]
            integ.check_state(t0 + ends[-1], z)
            phases = [phase_at(t0 + o) for o in ends]
            if m <= _CHUNK_SUBSTEPS:
                # all good: only now does anything change
                ex.end_step(t0 + H)
                self._t, self._z = t0 + H, z
                self.stroke_window.add(phases, support_points(constants, rows, nonlinear))
                return
            self.stroke_window.add(phases, support_points(constants, rows, nonlinear))
        ex.end_step(t0 + H)
        self._t, self._z = t0 + H, z

    def run(self, t_end: float, H: float, inputs: Optional[Inputs] = None):
        """Step to t_end with communication step H; returns times and (q, v, a) rows."""
        n = int(round((t_end - self.t) / H))
        times = np.empty(n)
        rows = np.empty((n, 9))
        for k in range(n):
            self.step(H, inputs)
            times[k] = self._t
            rows[k] = self._z
        return times, rows

    # ---------------------------------------------------------------- outputs
    def output_row(self) -> list:
        """The current outputs as plain floats, in the order of OUTPUT_NAMES (SI units)."""
        return kernel.readout(self.model.constants, self._z,
                              self._applied_force_at(self._t, self._held),
                              self.stroke_window.strokes(), self.nonlinear)

    def outputs(self) -> dict:
        """``output_row`` by name."""
        return dict(zip(OUTPUT_NAMES, self.output_row()))
