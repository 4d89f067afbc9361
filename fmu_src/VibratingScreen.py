"""VibratingScreen: the pythonfmu slave (FMI 2.0 co-simulation) over the vibscreen library.

Glue only: it declares the variables (the table INTERFACE below is also what build_fmu.py
reads to write units, ranges and descriptions into modelDescription.xml), converts FMI
calls into ScreenSimulation calls, keeps the FMU state, and turns failures into a logged
message plus an FMI status. The physics is in vibscreen.

Speed: a linear (and, less effectively, a nonlinear) run is a deterministic function of
the state, the step size and the held inputs, so ``do_step`` asks the library for a plan
of several steps ahead (ScreenSimulation.plan, vectorised) and then only hands out its
rows. The plan is dropped, and the state committed at the current step, as soon as the
step size or an input differs from what the plan assumed. Plans grow 1, 2, 4, ... steps
while the assumption holds, so an importer that changes inputs every step pays at most
one one-step plan per step.

pythonfmu 0.7 facts this file is written around (see shared/design/fmi-tooling-notes.md):
- an exception in any callback becomes fmi2Fatal and its text is lost, so every failure
  is first logged with ``self.log(message, Fmi2Status.error)``;
- the return value of exit_initialization_mode is ignored: an invalid parameter can only
  stop initialisation by raising, after logging (the importer sees fmi2Fatal);
- ``do_step`` returning False gives fmi2Discard: used for a step that cannot be taken
  (non-finite input, Newton failure, divergence, wrong time or step size); the state
  stays the last good one;
- resources are found through ``self.resources``, never ``__file__``.
"""
import math
import os
import pickle

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from vibscreen.parameters import DeckGeometry, ParameterError, ScreenParameters, field_info
from vibscreen.integrators import substep_count
from vibscreen.loading import TABLE4_ORE
from vibscreen.parameters import reference_empty_screen
from vibscreen.products import PRODUCT_NAMES, ProductSplit, ScreenHoldup
from vibscreen.simulation import (OUTPUT_NAMES, SCREEN_FIELD_OF, Inputs, ScreenSimulation,
                                  config_from_parameters, load_dem_table)

_REF = reference_empty_screen()
_TWO_PI = 2.0 * math.pi


def _screen(name, description_prefix, display=None):
    """A parameter of the empty screen: unit, range and description from the library."""
    lib = SCREEN_FIELD_OF[name]
    meta = field_info(ScreenParameters, lib)
    return dict(name=name, type="Real", causality="parameter", start=getattr(_REF, lib),
                unit=meta["unit"], display=display, min=meta["low"], max=meta["high"],
                description=f"{description_prefix}{meta['description']} (parameter card, Table 3)")


def _deck(name):
    meta = field_info(DeckGeometry, name)
    start = {"c": 1.065, "d": 1.220}[name]
    return dict(name=name, type="Real", causality="parameter", start=start, unit=meta["unit"],
                min=meta["low"], max=meta["high"], display=None,
                description=f"{meta['description']} (parameter card, Table 3; geometry only, "
                            "the dynamics do not depend on it)")


def _param(name, type_, start, description, unit=None, min=None, max=None, display=None):
    return dict(name=name, type=type_, causality="parameter", start=start, unit=unit,
                display=display, min=min, max=max, description=description)


# Every variable of the FMU, in value-reference order. unit / display refer to the
# UnitDefinitions that build_fmu.py writes; min / max only where physics bounds a value.
INTERFACE = (
    [_screen("F", ""),
     _screen("f", ""),
     _screen("alpha", "", display="deg"),
     _screen("beta", "", display="deg"),
     _screen("M_em", "empty screen: "),
     _screen("I_em", "empty screen: "),
     _screen("h_em", "empty screen: "),
     _screen("a_em", "empty screen: "),
     _screen("b_em", "empty screen: "),
     _screen("p_em", "empty screen: "),
     _deck("c"), _deck("d")]
    + [_screen(n, "", display=("kN/mm" if n.startswith("K") else None))
       for n in ("K_ax", "K_bx", "K_ay", "K_by", "C_ax", "C_bx", "C_ay", "C_by")]
    + [_param("M_ore", "Real", TABLE4_ORE.M_ore, "Case 1: mass of the ore on the decks, full "
              "machine (Table 4)", "kg", min=0.0),
       _param("I_ore", "Real", TABLE4_ORE.I_ore, "Case 1: moment of inertia of the ore about "
              "its own cm, full machine (Table 4)", "kg.m2", min=0.0),
       _param("a_ore", "Real", TABLE4_ORE.a_ore, "Case 1: distance along AB from support A to "
              "the foot of the ore's cm (Table 4)", "m"),
       _param("h_ore", "Real", TABLE4_ORE.h_ore, "Case 1: height of the ore's cm above the "
              "line AB (Table 4)", "m"),
       _param("nonlinear", "Boolean", False, "true: exact rotation of the support points and "
              "of the exciter force (nonlinear model); false: the consistent linearisation"),
       _param("ore_mode", "Integer", 2, "ore: 0 empty screen, 1 ore moving with the screen "
              "(Case 1, added to the body), 2 force replayed from the DEM table dem_table "
              "(Case 2, empty-screen body), 3 ore force from the inputs F_x_ext, F_y_ext, "
              "M_ext only", min=0, max=3),
       _param("dem_table", "String", "production", "ore_mode 2: name of a DEM force table "
              "shipped in the FMU's resources (dem_tables/<name>) or a path to one"),
       _param("dem_scale", "Real", 12.0, "ore_mode 2: factor from the DEM slice's forces to "
              "the machine's (the slice is 1/12 of the width)", "1", min=0.0),
       _param("exciter", "Integer", 0, "exciter: 0 constant speed, F sin(2 pi f t); "
              "1 unbalanced mass m_e driven by the input exciter_speed, force "
              "m_e exciter_speed^2 sin(phase)", min=0, max=1),
       _param("m_e", "Real", 0.0, "exciter 1: unbalance m_u e; 0 means derive it as "
              "F / (2 pi f)^2 (135.0 kg m for the reference screen)", "kg.m", min=0.0),
       _param("h_max", "Real", 5e-4, "largest internal Newmark step; each doStep takes "
              "ceil(step / h_max) equal substeps", "s", min=0.0, max=0.1, display="ms"),
       _param("newmark_gamma", "Real", 0.5, "Newmark gamma (1/2: no numerical damping; "
              "above 1/2 the scheme damps and is first order)", "1", min=0.5, max=1.0),
       _param("newmark_beta", "Real", 0.25, "Newmark beta (1/4 average acceleration, 1/6 "
              "linear acceleration, 0 central difference)", "1", min=0.0, max=0.5),
       _param("start_steady", "Boolean", True, "true: start from the periodic steady state "
              "of the linear model at constant speed (exciter 0; with a DEM table plus its "
              "static offset); with exciter 1 the screen starts at rest, at the static "
              "offset of the DEM table's mean force in ore_mode 2. false: start at rest at "
              "static equilibrium")]
    + [dict(name=n, type="Real", causality="input", start=0.0, unit=u, display=dsp, min=lo,
            max=None, description=d) for n, u, dsp, lo, d in (
        ("F_x_ext", "N", "kN", None, "external horizontal force at the cm, added to the ore "
                                     "force (held over a step)"),
        ("F_y_ext", "N", "kN", None, "external vertical force at the cm, added to the ore "
                                     "force (held over a step)"),
        ("M_ext", "N.m", "kN.m", None, "external moment about the cm, counter-clockwise, "
                                       "added to the ore moment (held over a step)"),
        ("exciter_speed", "rad/s", "Hz", 0.0, "exciter 1: exciter shaft speed (held over a "
                                              "step); ignored with exciter 0"),
        ("feed_rate", "kg/s", "t/h", 0.0, "ore_mode 2: feed reaching the screen, full machine "
                                          "(held over a step); split into the product rates "
                                          "by the DEM run's partition through a holdup with "
                                          "its residence time; it does not change the ore "
                                          "force, which stays the table's"))]
    + [dict(name=n, type="Real", causality="output", unit=u, display=dsp, min=lo, max=hi,
            description=d) for n, u, dsp, lo, hi, d in (
        ("x", "m", "mm", None, None, "horizontal displacement of the cm from static "
                                     "equilibrium (positive from A toward B)"),
        ("y", "m", "mm", None, None, "vertical displacement of the cm from static equilibrium"),
        ("theta", "rad", "deg", None, None, "rotation of the screen, counter-clockwise"),
        ("v_x", "m/s", "mm/s", None, None, "horizontal velocity of the cm"),
        ("v_y", "m/s", "mm/s", None, None, "vertical velocity of the cm"),
        ("v_theta", "rad/s", "deg/s", None, None, "angular velocity of the screen"),
        ("a_x", "m/s2", None, None, None, "horizontal acceleration of the cm"),
        ("a_y", "m/s2", None, None, None, "vertical acceleration of the cm"),
        ("a_theta", "rad/s2", None, None, None, "angular acceleration of the screen"),
        ("A.x", "m", "mm", None, None, "horizontal displacement of support point A "
                                       "(discharge end)"),
        ("A.y", "m", "mm", None, None, "vertical displacement of support point A"),
        ("B.x", "m", "mm", None, None, "horizontal displacement of support point B (feed end)"),
        ("B.y", "m", "mm", None, None, "vertical displacement of support point B"),
        ("A.F_x", "N", "kN", None, None, "dynamic horizontal force of support A on the "
                                         "foundation (preload excluded)"),
        ("A.F_y", "N", "kN", None, None, "dynamic vertical force of support A on the "
                                         "foundation (preload excluded)"),
        ("B.F_x", "N", "kN", None, None, "dynamic horizontal force of support B on the "
                                         "foundation (preload excluded)"),
        ("B.F_y", "N", "kN", None, None, "dynamic vertical force of support B on the "
                                         "foundation (preload excluded)"),
        ("F_ore_x", "N", "kN", None, None, "horizontal force applied now at the cm besides the "
                                           "exciter: DEM table (ore_mode 2) plus F_x_ext"),
        ("F_ore_y", "N", "kN", None, None, "vertical force applied now at the cm besides the "
                                           "exciter: DEM table (ore_mode 2) plus F_y_ext"),
        ("M_ore_z", "N.m", "kN.m", None, None, "moment applied now about the cm besides the "
                                               "exciter's: DEM table (ore_mode 2) plus M_ext"),
        ("stroke_A", "m", "mm", 0.0, None, "stroke at support A: peak-to-peak along the major "
                                           "axis of its orbit over the last whole excitation "
                                           "period; 0 until one period has passed"),
        ("stroke_B", "m", "mm", 0.0, None, "stroke at support B, as stroke_A"),
        ("stroke_angle_A", "rad", "deg", 0.0, math.pi, "direction of the stroke at A from "
                                                       "horizontal, in [0, pi); 0 until one "
                                                       "period has passed"))]
    + [dict(name=f"{product}_rate", type="Real", causality="output", unit="kg/s", display="t/h",
            min=0.0, max=None, description=f"ore_mode 2: {what} (0 in other ore modes)")
       for product, what in zip(PRODUCT_NAMES, (
           "oversize: ore leaving over the upper deck's end",
           "middlings: ore through the upper deck, leaving over the lower deck's end",
           "undersize: ore through both decks",
           "feed size classes the DEM run did not simulate (below its smallest size): their "
           "split is unknown, so they are passed on as one stream"))]
    + [dict(name="ore_holdup", type="Real", causality="output", unit="kg", display=None, min=0.0,
            max=None, description="ore_mode 2: ore on the decks of the feed_rate holdup "
                                  "(0 in other ore modes)")]
)

_OUTPUTS = [v["name"] for v in INTERFACE if v["causality"] == "output"]
_FLOW_OUTPUTS = tuple(f"{p}_rate" for p in PRODUCT_NAMES) + ("ore_holdup",)
assert tuple(_OUTPUTS) == OUTPUT_NAMES + _FLOW_OUTPUTS, \
    "the FMU's outputs must follow the library's order, then the product flows"
# The inputs of the dynamics; feed_rate only drives the product holdup.
_INPUTS = ("F_x_ext", "F_y_ext", "M_ext", "exciter_speed")
_MAX_PLAN = 1024           # steps planned ahead at most (memory: 1024 x 23 floats)
_MAX_PLAN_SUBSTEPS = 8192  # substeps in a plan at most
# Step sizes within this relative difference count as equal, and a step may start this
# far (relative to the step) from where the last one ended: importers that compute steps
# as differences of times (fmpy: start + k H) jitter by a few ulps of t. A difference of
# 1e-8 H in time changes the state by about 1e-8 H |v|, some 1e-12 m here.
_H_REL_TOL = 1e-8

# Instance phases, for rejecting calls in the wrong FMI state.
_SETUP, _RUNNING = "instantiated/initialisation", "stepping"


def _range_text(spec):
    lo, hi = spec.get("min"), spec.get("max")
    unit = spec.get("unit") or ""
    lo_t = "-inf" if lo is None or lo == -math.inf else f"{lo:g}"
    hi_t = "inf" if hi is None or hi == math.inf else f"{hi:g}"
    return f"[{lo_t}, {hi_t}] {unit}".rstrip()


class VibratingScreen(Fmi2Slave):
    author = "vibscreen project"
    description = ("Linear-motion vibrating screen (3 DOF rigid body on four spring-dampers, "
                   "exciter force, ore load) with a Newmark integrator; see docs/fmu.md")
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=10.0, step_size=1e-3)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._phase = _SETUP
        self._start_time = 0.0
        n = len(INTERFACE)
        self._values = [None] * n            # current value of every variable, by vr
        self._kind = [None] * n              # "parameter" / "input" / "output"
        self._vr = {}
        real_vrs = []
        for vr, spec in enumerate(INTERFACE):
            name, type_, causality = spec["name"], spec["type"], spec["causality"]
            self._vr[name] = vr
            self._kind[vr] = causality
            cls = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String}[type_]
            kw = dict(causality=getattr(Fmi2Causality, causality), description=spec["description"],
                      getter=(lambda vr=vr: self._values[vr]),
                      setter=(lambda value, vr=vr: self._set(vr, value)))
            # Parameters are fixed (set before initialisation only); inputs and outputs
            # are continuous Reals.
            kw["variability"] = (Fmi2Variability.fixed if causality == "parameter"
                                 else Fmi2Variability.continuous)
            self.register_variable(cls(name, **kw), nested=False)
            if causality != "output":
                self._values[vr] = spec["start"]
            else:
                self._values[vr] = 0.0
            if type_ == "Real":
                real_vrs.append(vr)
        self._real_vrs = frozenset(real_vrs)
        self._in_vr = [self._vr[n] for n in _INPUTS]
        self._feed_vr = self._vr["feed_rate"]
        self._out0 = self._vr[_OUTPUTS[0]]
        self._out1 = self._out0 + len(OUTPUT_NAMES)     # the dynamics' outputs
        self._flow1 = self._out1 + len(_FLOW_OUTPUTS)   # then the product flows
        self._out_vrs = list(range(self._out0, self._flow1))
        self._sim = None
        self._holdup = None
        self._reset_plan()

    # ------------------------------------------------------------------ values
    def _reset_plan(self):
        self._plan = None        # the plan being handed out
        self._k = 0              # steps of it already taken
        self._next_n = 1         # length of the next plan if the assumption holds
        self._last = None        # (H, inputs) of the last step taken
        self._inputs_dirty = True
        self._fast = False       # the fast path of do_step may be taken
        self._t = self._start_time

    def _use_plan(self, plan, k):
        """Hand out ``plan`` from its step k on (k steps already taken)."""
        self._plan = plan
        self._k = k
        self._rows = iter(plan.rows[k:])
        self._H = plan.H
        self._H_tol = _H_REL_TOL * plan.H
        self._t_tol = _H_REL_TOL * plan.H + 4.0 * math.ulp(abs(float(plan.t[-1])))
        self._fast = not self._inputs_dirty

    def _set(self, vr, value):
        kind = self._kind[vr]
        if kind == "parameter":
            if self._phase != _SETUP:
                self._fail(f"parameter {INTERFACE[vr]['name']} cannot be set after "
                           f"initialisation (it is fixed); call fmi2Reset first")
                raise RuntimeError("fixed parameter set after initialisation")
            self._values[vr] = value
        elif vr == self._feed_vr:
            self._values[vr] = value          # drives the holdup only: plans stay valid
        elif kind == "input":
            if value != self._values[vr]:
                self._values[vr] = value
                self._inputs_dirty = True
                self._fast = False
        else:
            self.log(f"output {INTERFACE[vr]['name']} cannot be set", Fmi2Status.error)
            raise RuntimeError("output set")

    def get_real(self, vrs):
        # Hot path: importers read all outputs after every step, usually in declaration
        # order; that request is one list comparison and one slice.
        if vrs == self._out_vrs:
            return self._values[self._out0:self._flow1]
        v = self._values
        out = [v[i] for i in vrs]
        if not self._real_vrs.issuperset(vrs):
            bad = [i for i in vrs if i not in self._real_vrs]
            raise TypeError(f"variables with valueReference {bad} are not of type Real")
        return out

    def set_real(self, vrs, values):
        for vr, value in zip(vrs, values):
            if vr not in self._real_vrs:
                raise TypeError(f"variable with valueReference={vr} is not of type Real")
            self._set(vr, float(value))

    # ------------------------------------------------------------------ FMI calls
    def setup_experiment(self, start_time=0.0, *args, **kwargs):
        self._start_time = float(start_time)

    def enter_initialization_mode(self, *args, **kwargs):
        if self._phase != _SETUP:
            self._fail("enterInitializationMode called after initialisation; call fmi2Reset")
            raise RuntimeError("wrong FMI state")

    def exit_initialization_mode(self):
        if self._phase != _SETUP:
            self._fail("exitInitializationMode called twice; call fmi2Reset")
            raise RuntimeError("wrong FMI state")
        try:
            self._sim = self._build_simulation()
        except ParameterError as e:
            spec = INTERFACE[self._vr[e.name]] if e.name in self._vr else None
            where = f" (declared range {_range_text(spec)})" if spec and spec["type"] == "Real" else ""
            self._fail(f"initialisation failed: {e}{where}")
            # pythonfmu 0.7 ignores the return value here; raising is the only way to stop
            # initialisation. The importer sees fmi2Fatal, the message above says why.
            raise
        except Exception as e:   # noqa: BLE001 - anything else is a bug; still say what
            self._fail(f"initialisation failed: {type(e).__name__}: {e}")
            raise
        self._phase = _RUNNING
        self._reset_plan()
        self._t = self._sim.t
        self._values[self._out0:self._out1] = self._sim.output_row()
        self._write_flows()

    def _parameter_values(self):
        vals = {spec["name"]: self._values[vr] for vr, spec in enumerate(INTERFACE)
                if spec["causality"] == "parameter"}
        vals["start_time"] = self._start_time
        return vals

    def _build_simulation(self):
        tables = os.path.join(self.resources, "dem_tables") if self.resources else None
        values = self._parameter_values()
        cfg = config_from_parameters(
            values, dem_table_loader=lambda name, scale: load_dem_table(name, scale, tables))
        self._built_from = values
        self._holdup = None
        if cfg.dem_table is not None:
            try:
                split = ProductSplit.from_table(cfg.dem_table.table, float(values["dem_scale"]))
            except ValueError as e:
                # A table without partition data still gives Case 2's force; only the split
                # of the feed is unknown.
                self.log(f"no product flows: {e}; the *_rate outputs and ore_holdup stay 0",
                         Fmi2Status.warning)
                return ScreenSimulation(cfg)
            feed = float(self._values[self._feed_vr])
            if not (math.isfinite(feed) and feed >= 0.0):
                raise ParameterError("feed_rate", feed, "a finite feed rate >= 0 kg/s")
            # Starting in the periodic steady state means the decks carry the held feed's
            # steady holdup too; starting at rest means empty decks.
            start = feed * split.residence_time_s if values["start_steady"] else 0.0
            self._holdup = ScreenHoldup(split, start)
        return ScreenSimulation(cfg)

    def _write_flows(self):
        if self._holdup is not None:
            self._values[self._out1:self._flow1 - 1] = self._holdup.rates()
            self._values[self._flow1 - 1] = self._holdup.mass_kg
        else:
            self._values[self._out1:self._flow1] = [0.0] * len(_FLOW_OUTPUTS)

    def _advance_flows(self, H):
        """Advance the product holdup over a step just taken (feed_rate checked before)."""
        holdup = self._holdup
        if holdup is not None:
            feed = self._values[self._feed_vr]
            if feed == 0.0 and holdup.mass_kg == 0.0:
                return           # empty decks, no feed: nothing moves (the usual Case 2 run)
            holdup.advance(H, feed)
            self._write_flows()

    def _fail(self, message):
        self.log(message, Fmi2Status.error)

    def do_step(self, current_time, step_size):
        # Fast path: the next row of the plan, if nothing it assumed has changed.
        # (_fast is cleared when an input changes or the plan is dropped.)
        if (self._fast and abs(step_size - self._H) <= self._H_tol
                and abs(current_time - self._t) <= self._t_tol):
            if self._holdup is not None and not (0.0 <= self._values[self._feed_vr] < math.inf):
                return self._slow_step(current_time, step_size)     # which says why not
            row = next(self._rows, None)
            if row is not None:
                self._values[self._out0:self._out1] = row
                self._k += 1
                self._t = current_time + step_size
                if self._holdup is not None:
                    self._advance_flows(step_size)
                return True
        return self._slow_step(current_time, step_size)

    def _slow_step(self, current_time, H):
        H_importer = H
        if self._phase != _RUNNING:
            self._fail(f"doStep at t = {current_time!r} s rejected: the FMU is "
                       f"{self._phase}, not initialised and running")
            return False
        if not (math.isfinite(H) and H > 0.0):
            self._fail(f"doStep rejected: communication step size {H!r} s is invalid: "
                       "expected a finite step > 0 s")
            return False
        tol = _H_REL_TOL * H + 4.0 * math.ulp(abs(self._t))
        if not (math.isfinite(current_time) and abs(current_time - self._t) <= tol):
            self._fail(f"doStep rejected: currentCommunicationPoint = {current_time!r} s, "
                       f"but the FMU is at t = {self._t!r} s (a step must start where the "
                       "last one ended)")
            return False
        values = self._values
        inputs = Inputs(*(values[vr] for vr in self._in_vr))
        feed = values[self._feed_vr]
        if self._holdup is not None and not (0.0 <= feed < math.inf):
            self._fail(f"doStep at t = {current_time!r} s rejected: input feed_rate = "
                       f"{feed!r} kg/s is invalid: expected a finite rate >= 0; the state is "
                       "kept at the last good step")
            return False
        for name, value in zip(_INPUTS, (inputs.F_x_ext, inputs.F_y_ext, inputs.M_ext,
                                          inputs.exciter_speed)):
            if not math.isfinite(value):
                self._fail(f"doStep at t = {current_time!r} s rejected: input {name} = "
                           f"{value!r} is invalid: expected a finite number; the state is "
                           "kept at the last good step")
                return False
        sim = self._sim
        old = self._plan
        last = self._last          # (H, inputs) of the previous step, or None
        if last is not None and abs(H - last[0]) <= _H_REL_TOL * last[0]:
            # Treat a step differing by round-off as the same step: same substep size,
            # same cached recurrence in the integrator.
            H = last[0]
        consumed = old is None or self._k == old.n
        same = last is not None and consumed and H == last[0] and last[1] == inputs
        self._plan = None
        self._fast = False
        try:
            if old is not None and self._k > 0:
                sim.commit(old, self._k)
            # Relabel the state with the importer's time (they differ by round-off at most).
            sim.snap_time(current_time, 2.0 * tol + 4.0 * math.ulp(abs(sim.t)))
            n = min(2 * self._next_n, _MAX_PLAN) if same else 1
            # Long communication steps have many substeps each: bound the plan's memory
            # (9 floats per substep, plus the stroke window) by its substeps, not its steps.
            n = max(1, min(n, _MAX_PLAN_SUBSTEPS // substep_count(H, sim.integrator.h_max)))
            if n == 1:
                # One step (inputs changing every step, e.g. a run-up): the library's own
                # step is cheaper than a plan of one.
                sim.step(H, inputs)
                row = sim.output_row()
            else:
                plan = sim.plan(H, n, inputs)
        except Exception as e:   # noqa: BLE001 - SimulationError, ValueError: say it, keep state
            self._k = 0
            self._next_n = 1
            self._last = None
            self._fail(f"doStep from t = {current_time!r} s with step {H!r} s failed: {e}; "
                       "the state is kept at the last good step")
            return False
        self._last = (H, inputs)
        self._inputs_dirty = False
        if n == 1:
            self._next_n = 1
            self._k = 0
            values[self._out0:self._out1] = row
        else:
            self._next_n = plan.n
            self._use_plan(plan, 1)
            values[self._out0:self._out1] = plan.rows[0]
        self._advance_flows(H_importer)
        self._t = current_time + H_importer
        return True

    def terminate(self):
        pass

    # ------------------------------------------------------------------ FMU state
    def _get_fmu_state(self):
        """Everything: variable values, the library's complete state and the plan.

        While a plan is being handed out the library's state is the plan's origin; the
        plan itself is stored by its recipe (H, n, inputs) and the number of steps taken,
        and rebuilt from the origin on restore, so the rows are bitwise the same.
        """
        plan = self._plan
        return dict(
            phase=self._phase, start_time=self._start_time, values=list(self._values),
            sim=None if self._sim is None else self._sim.snapshot(),
            plan=None if plan is None else (plan.H, plan.n, plan.inputs),
            k=self._k, next_n=self._next_n, t=self._t, inputs_dirty=self._inputs_dirty,
            last=self._last, holdup_kg=None if self._holdup is None else self._holdup.mass_kg)

    def _set_fmu_state(self, state):
        self._phase = state["phase"]
        self._start_time = state["start_time"]
        self._values = list(state["values"])
        self._plan = None
        if state["sim"] is None:
            self._sim = None
        else:
            if self._sim is None or self._parameter_values() != self._built_from:
                # A state of another instance (deserialised) or with other parameters:
                # rebuild the screen from the parameters the state carries, then put its
                # dynamic state back.
                self._sim = self._build_simulation()
            self._sim.restore(state["sim"])
            if self._holdup is not None:
                self._holdup.mass_kg = state["holdup_kg"]
        self._k = state["k"]
        self._next_n = state["next_n"]
        self._t = state["t"]
        self._inputs_dirty = state["inputs_dirty"]
        self._last = state["last"]
        self._fast = False
        if self._sim is not None and state["plan"] is not None:
            H, n, inputs = state["plan"]
            self._use_plan(self._sim.plan(H, n, inputs), state["k"])

    @staticmethod
    def _fmu_state_to_bytes(state):
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data):
        return pickle.loads(data)
