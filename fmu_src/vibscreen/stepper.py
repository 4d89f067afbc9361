"""The stepper an FMU's doStep calls: one ScreenSimulation stepped on the importer's times.

``Stepper.step(t, H, inputs, feed_kg_s)`` checks the step (time, size, every input
against its accepted range), hands out a plan's rows while the step size and the inputs
repeat (plans grow 2, 4, ... ``MAX_PLAN_STEPS`` steps, at most ``MAX_PLAN_SUBSTEPS``
substeps: memory bounded whatever H; ``vibscreen.planner``) and takes a step alone
(``ScreenSimulation.step``) as soon as anything changes. In ore_mode 2 it steps the ore
holdup the feed drives. Its state is plain data (``snapshot``): the simulation's, the
current plan by its recipe and the holdup.
"""
from __future__ import annotations

import math

from .fmi_variables import problem, variable
from .integrators import SimulationError, substep_count
from .planner import Plan, commit, compute_plan
from .simulation import INPUT_NAMES, OreMode, ScreenSimulation

__all__ = ["Stepper", "StepRejected"]


# how every refused step's message ends: the FMU goes on from where it was
STATE_KEPT = "the state is kept at the last good step"


class StepRejected(ValueError):
    """A doStep that cannot be taken; the message says why, the state is the last good one."""


class StepArgumentsRefused(StepRejected):
    """A doStep whose arguments no step can take: a step size that is not finite and > 0 or
    does not advance the time, or a start that is not where the last step ended. The
    host's error, not the model's: a smaller step cannot mend it (the FMU returns
    fmi2Error, as the Reference FMUs do, where a rejected step is fmi2Discard)."""


class Stepper:
    """What an FMU's doStep calls: one ScreenSimulation stepped on the importer's times.

    ``step(t, H, inputs, feed_kg_s)`` returns the outputs after the step (OUTPUT_NAMES
    order); ``flows`` the product flows (when a holdup is given). Steps whose H and
    inputs repeat are handed out from plans; anything else is taken alone.
    """

    MAX_PLAN_STEPS = 1024      # steps planned ahead at most (memory: 1024 x 23 floats)
    MAX_PLAN_SUBSTEPS = 8192   # substeps in a plan at most
    # Step sizes within this relative difference count as equal: importers that compute
    # steps as differences of times jitter by a few ulps of t. A difference of 1e-8 H in
    # time changes the state by about 1e-8 H |v|, some 1e-12 m here.
    H_REL_TOL = 1e-8
    # FMI's communication point is the importer's time, and the FMU follows it. Importers
    # form it as a running sum (t += H), as t0 + k H or from integer nanoseconds; each is the
    # last step's end t_prev + H up to the rounding of an addition or a product, at most
    # 2.5 ulp(t) (t0 + k H), where ulp(t) is the spacing of doubles at t. A step may
    # therefore start TIME_ULPS ulp(|t|) + H_REL_TOL H from where the last one ended: the
    # tolerance grows with |t| as the doubles thin out, so runs of days (ulp(3 days) =
    # 2.9e-11 s) keep their steps, and stays a small fraction of any step H that |t| can
    # still resolve.
    TIME_ULPS = 4.0
    SNAPSHOT_VERSION = 3

    def __init__(self, sim: ScreenSimulation, holdup=None, class_sizes_mm=(), input_specs=None,
                 start_time=None):
        self.sim = sim
        # The importer's clock is the simulation's plus this offset (start_time: the
        # importer's time now, default the simulation's own). The simulation keeps its own
        # clock from 0, fine where the importer's, at a large start time, is coarse.
        self._offset = 0.0 if start_time is None else float(start_time) - sim.t
        # The inputs' accepted ranges (INPUT_NAMES, then feed_rate; fmi_variables' format):
        # a value outside is refused naming it, before anything changes.
        self.input_specs = list(input_specs) if input_specs is not None else [
            variable(n, "Real", "input", 0.0, "", min=-math.inf, max=math.inf)
            for n in INPUT_NAMES] + [variable("feed_rate", "Real", "input", 0.0, "", "kg/s",
                                              min=0.0, max=math.inf)]
        if [v["name"] for v in self.input_specs] != list(INPUT_NAMES) + ["feed_rate"]:
            raise ValueError(f"input_specs name {[v['name'] for v in self.input_specs]}; "
                             f"expected {list(INPUT_NAMES) + ['feed_rate']}")
        self._bounds = [(v["min"], v["max"]) for v in self.input_specs]
        self._feed_lo, self._feed_hi = self._bounds[-1]
        # ore_mode 2: the ore on the decks (products.FamilyHoldup), driven by the feed; the
        # tables' force is applied at its mass (sim.ore_holdup_kg follows it step by step)
        self.holdup = holdup
        self.class_sizes_mm = tuple(class_sizes_mm)   # the per-class flows' order
        self.warnings: list[str] = []   # for the FMU to log (and clear)
        self.notes: list[str] = []      # the same, at info
        self._warned_beyond = False
        # what was last said of the ore's regime and of the drive's speed against the
        # tables' (ore_mode 2): said again whenever it changes
        self._said_regime = 3
        self._said_off_speed = False
        self._said_off_holdup = False
        self._checked = None            # (speed, regime) the last check saw
        if holdup is not None:
            sim.ore_holdup_kg = holdup.mass_kg
            self._check_beyond(sim.t + self._offset)
        self._t = sim.t + self._offset  # the importer's time at the end of the last step
        self._last = None               # (H, inputs, feed) of the last step taken
        self._next_n = 1                # length of the next plan if the assumption holds
        self._drop_plan()
        self.row = sim.output_row()
        self._flows_key = None
        self._update_flows()

    @property
    def t(self) -> float:
        return self._t

    def _drop_plan(self):
        self._plan = None               # the plan being handed out
        self._k = 0                     # steps of it already taken
        self._rows = None

    def _use_plan(self, plan: Plan, k: int, feed_key: float):
        """Hand out ``plan`` from its step k on (k steps already taken); ``feed_key``: the
        feed it was planned for (``_feed_key``)."""
        self._plan = plan
        self._k = k
        self._rows = iter(plan.rows[k:])
        self._plan_inputs = list(plan.inputs)
        self._plan_feed_kg_s = feed_key
        self._plan_holdups = plan.holdups_kg
        self._H = plan.H
        self._H_tol = self.H_REL_TOL * plan.H
        ulp_importer = math.ulp(max(abs(self._t), abs(self._t + plan.n * plan.H)))
        self._t_tol = self.H_REL_TOL * plan.H + self.TIME_ULPS * ulp_importer
        # While the plan is handed out the simulation's clock is the plan's grid
        # t_start + j H and the importer's clock the sum of its own steps; per step they
        # can part by the step-size jitter, the start tolerance and the rounding of the
        # grid, each in the simulation's own doubles. Both are put together again at the
        # next step taken alone (_slow_step).
        ulp = math.ulp(max(abs(plan.t_start), abs(float(plan.t[-1]))))
        self._drift_per_step = 2.0 * self._H_tol + (self.TIME_ULPS + 1.0) * ulp

    def _feed_key(self, feed_kg_s: float) -> float:
        # the feed moves the dynamics only through the holdup
        return feed_kg_s if self.holdup is not None else 0.0

    def _flow_row(self) -> list:
        """The product flows, the two holdups and the per-class flows (FLOW_OUTPUTS order)."""
        holdup = self.holdup
        feed_end, discharge_end, regime = self.sim.regime[:3]
        if self.sim.config.ore_mode != OreMode.DEM_TABLE:
            regime = 0
        if holdup is None:
            # no holdup law (other ore modes, or tables without holdup data): the ore whose
            # force is applied is the simulation's, held
            return ([0.0] * 4 + [self.sim.ore_holdup_kg, 0.0, feed_end, discharge_end,
                                 float(regime)] + [0.0] * (3 * len(self.class_sizes_mm)))
        holdup.transport = self.sim.transport
        by_class = holdup.class_rates()
        row = holdup.rates() + [holdup.mass_kg, holdup.unsimulated_kg, feed_end,
                                discharge_end, float(regime)]
        for k in range(3):
            row += [by_class.get(d, (0.0, 0.0, 0.0))[k] for d in self.class_sizes_mm]
        return row

    def _check_beyond(self, t: float) -> None:
        holdup = self.holdup
        if not self._warned_beyond and holdup.beyond_largest():
            self._warned_beyond = True
            self.warnings.append(
                f"ore holdup {holdup.mass_kg:.0f} kg at t = {t:.6g} s exceeds the heaviest DEM "
                f"run's {holdup.largest_holdup_kg:.0f} kg by "
                f"{holdup.mass_kg / holdup.largest_holdup_kg - 1.0:.1%} (a feed above the "
                "measured range): the "
                "ore force is that run's scaled by the holdup ratio, and the holdup follows the "
                "heaviest runs' holdup-outflow slope; said once")

    # the drive's speed may differ from the tables' by this share before the FMU says the
    # tables are replayed at another speed than their runs'
    OFF_SPEED_REL = 0.02
    # a one-table family's holdup may differ from its run's by this share before the FMU
    # says its force is scaled beyond the run
    OFF_HOLDUP_REL = 0.10

    def _check_outside_data(self, t: float) -> None:
        """Say when the ore's regime changes (bed_regime) and when the drive leaves or
        returns to the speed the tables were run at: outside those the force is not one a
        DEM run measured."""
        sim = self.sim
        dem = sim._dem
        if dem is None:
            return
        speed = sim._speed_now(sim.t, sim._held[3])
        key = (speed, sim._regime)
        if key == self._checked and len(dem.members) > 1:
            return          # nothing this says has changed since the last step
        self._checked = key
        feed_end, discharge_end, regime, coupling, pulsation, transport = sim.regime
        if regime != self._said_regime:
            from .bed_regime import REGIME_NAMES
            self._said_regime = regime
            if regime == 3:
                self.notes.append(f"t = {t:.6g} s: the ore is back in the DEM runs' regime "
                                  f"(throw numbers {feed_end:.2f} / {discharge_end:.2f}): the "
                                  "tables' force as it is")
            else:
                self.warnings.append(
                    f"t = {t:.6g} s: ore regime {regime} ({REGIME_NAMES[regime]}): throw "
                    f"numbers {feed_end:.2f} (feed end) / {discharge_end:.2f} (discharge end) "
                    f"against the runs' {sim._law.dem_from:.2f}; {coupling:.1%} of the ore "
                    f"acts through the DEM tables ({pulsation:.1%} of their oscillating force), "
                    "the rest rides the decks as mass, "
                    f"{transport:.1%} of the outflow is conveyed (outside what the DEM runs "
                    "measured: the regime law of the family, docs/fmu.md)")
        if len(dem.members) == 1 and self.holdup is not None and dem.fixed_reason is None:
            # one table: between its run's holdup and empty decks its force is that run's
            # scaled with the holdup, which no run measured
            own = dem.members[0].holdup_kg
            ratio = self.holdup.mass_kg / own if own > 0 else 1.0
            off = abs(ratio - 1.0) > self.OFF_HOLDUP_REL
            if off != self._said_off_holdup:
                self._said_off_holdup = off
                if off:
                    self.warnings.append(
                        f"t = {t:.6g} s: the ore holdup is {ratio:.0%} of the one DEM run of "
                        f"dem_table's ({self.holdup.mass_kg:.0f} against {own:.0f} kg): its "
                        "force is that run's scaled with the holdup, which no run measured "
                        "(a family of tables at several feeds follows the holdup; said again "
                        f"when it returns within {self.OFF_HOLDUP_REL:.0%})")
                else:
                    self.notes.append(f"t = {t:.6g} s: the ore holdup is back within "
                                      f"{self.OFF_HOLDUP_REL:.0%} of the DEM run's")
        f_table = dem.reference.table.frequency_hz
        # with runs at other speeds that the simulation places by the throw, the data cover
        # the speeds from the slowest run's to the family's
        placed = sim._speed_throws is not None
        f_low = dem.speed_members[0].table.frequency_hz if placed else f_table
        speed_hz = speed / (2.0 * math.pi)
        off = speed_hz > 0.0 and (speed_hz > f_table * (1.0 + self.OFF_SPEED_REL)
                                  or speed_hz < f_low * (1.0 - self.OFF_SPEED_REL))
        if off != self._said_off_speed:
            self._said_off_speed = off
            covered = (f"{f_table:g} Hz" if not placed else
                       f"{', '.join(f'{r.table.frequency_hz:g}' for r in dem.speed_members)} "
                       f"and {f_table:g} Hz (between them the force is interpolated by the "
                       "throw number)")
            if off:
                self.warnings.append(
                    f"t = {t:.6g} s: the exciter runs at {speed_hz:.4g} Hz; the DEM tables were "
                    f"run at {covered}: their force is replayed by exciter phase at a speed "
                    "no run measured (said again when it returns within "
                    f"{self.OFF_SPEED_REL:.0%})")
            else:
                self.notes.append(f"t = {t:.6g} s: the exciter is back within "
                                  f"{self.OFF_SPEED_REL:.0%} of the tables' speeds, {covered}")

    def _set_holdup(self, mass_kg: float, sync_sim: bool) -> None:
        """The holdup after a step just taken; ``sync_sim``: the simulation is at the
        step's end (not at a plan's origin, whose commit sets its holdup) and applies it
        from now on."""
        holdup = self.holdup
        if mass_kg != holdup.mass_kg:
            holdup.mass_kg = mass_kg
            self._update_flows()
            self._check_beyond(self._t)
        if sync_sim:
            self.sim.ore_holdup_kg = mass_kg

    def _update_flows(self) -> None:
        """The flow outputs again where what they are made of has changed: the holdup, or
        the regime (its throw numbers, and the share of the outflow conveyed), which moves
        with the speed while the holdup may sit still."""
        sim = self.sim
        key = (None if self.holdup is None else self.holdup.mass_kg, sim._throws, sim._regime,
               sim._transport)
        if key != self._flows_key:
            self._flows_key = key
            self.flows = self._flow_row()

    def step(self, t: float, H: float, inputs, feed_kg_s: float = 0.0) -> list:
        """Take the step [t, t + H] with ``inputs`` (the 4 of INPUT_NAMES, a list) held.
        Returns the outputs; raises StepRejected (state kept) when it cannot be taken."""
        rows = self._rows
        if (rows is not None and inputs == self._plan_inputs
                and abs(H - self._H) <= self._H_tol and abs(t - self._t) <= self._t_tol):
            if not (self._feed_lo <= feed_kg_s <= self._feed_hi):   # in any mode
                self._reject_input(t, 4, feed_kg_s)
            if self._feed_key(feed_kg_s) == self._plan_feed_kg_s:
                row = next(rows, None)
                if row is not None:
                    self._k += 1
                    self._t = t + H
                    if self._plan_holdups is not None:      # the trajectory it planned
                        self._set_holdup(self._plan_holdups[self._k], False)
                    self.row = row
                    return row
        return self._slow_step(t, H, inputs, feed_kg_s)

    def _reject_input(self, t, k, value):
        raise StepRejected(f"doStep at t = {t!r} s rejected: {problem(self.input_specs[k], value)}; "
                           + STATE_KEPT)

    def _check_inputs(self, t, inputs, feed_kg_s) -> tuple:
        """The held inputs as a tuple of floats, each within its accepted range (in every
        mode: a value is refused whether or not the mode reads it)."""
        for k, ((lo, hi), value) in enumerate(zip(self._bounds, (*inputs, feed_kg_s))):
            if not lo <= value <= hi:          # NaN fails too
                self._reject_input(t, k, value)
        return tuple(float(v) for v in inputs)

    def _slow_step(self, t: float, H: float, inputs, feed_kg_s: float) -> list:
        H_importer = H
        if not (math.isfinite(H) and H > 0.0):
            raise StepArgumentsRefused(f"doStep rejected: communication step size {H!r} s is "
                                       "invalid: expected a finite step > 0 s; " + STATE_KEPT)
        tol = self.H_REL_TOL * H + self.TIME_ULPS * math.ulp(abs(self._t))
        if not (math.isfinite(t) and abs(t - self._t) <= tol):
            raise StepArgumentsRefused(f"doStep rejected: currentCommunicationPoint = {t!r} s, "
                                       f"but the FMU is at t = {self._t!r} s (a step must start "
                                       f"where the last one ended, within {tol:.3g} s); "
                                       + STATE_KEPT)
        if not t + H > t:
            raise StepArgumentsRefused(f"doStep at t = {t!r} s rejected: communication step "
                                       f"size {H!r} s is invalid: expected a step that advances "
                                       f"the time (doubles at t are {math.ulp(t):.3g} s "
                                       "apart); " + STATE_KEPT)
        held = self._check_inputs(t, inputs, feed_kg_s)
        sim = self.sim
        old = self._plan
        last = self._last
        if last is not None and abs(H - last[0]) <= self.H_REL_TOL * last[0]:
            # Treat a step differing by round-off as the same step: same substep size,
            # same cached recurrence in the integrator.
            H = last[0]
        feed_key = self._feed_key(feed_kg_s)
        consumed = old is None or self._k == old.n
        same = (last is not None and consumed and H == last[0] and last[1] == held
                and last[2] == feed_key)
        k_taken = self._k
        drift = 0.0
        if old is not None and k_taken > 0:
            drift = k_taken * self._drift_per_step
        if old is not None:
            self._drop_plan()
        try:
            if old is not None and k_taken > 0:
                commit(sim, old, k_taken)
            # Relabel the state with the importer's time since the start where they differ
            # by round-off of the simulation's own clock: what the steps since the last
            # relabelling were allowed to drift (the plan's steps) and this step's start
            # tolerance. Where they differ by more, the importer's clock is the coarser
            # (a large start time: its doubles are far apart) and the simulation keeps its own.
            ulp_sim = math.ulp(abs(sim.t))
            snap = (drift + 2.0 * (self.H_REL_TOL * H_importer + self.TIME_ULPS * ulp_sim)
                    + self.TIME_ULPS * ulp_sim)
            since_start = t - self._offset
            if abs(since_start - sim.t) <= snap:
                sim.snap_time(since_start, snap)
            n = 1
            if same:
                # Long communication steps have many substeps each: bound the plan's memory
                # (9 floats per substep, plus the stroke window) by its substeps, not its
                # steps.
                n = max(1, min(2 * self._next_n, self.MAX_PLAN_STEPS,
                               self.MAX_PLAN_SUBSTEPS // substep_count(H, sim.integrator.h_max)))
            if n == 1:
                # One step (inputs changing every step, e.g. a run-up): the simulation's
                # own step, in plain floats, is cheaper than a plan of one.
                sim.step(H, held)
            else:
                holdups = None
                if self.holdup is not None:
                    # the share of the outflow the decks convey at the speed they move now
                    self.holdup.transport = sim.transport
                    holdups = self.holdup.masses_after(H, feed_kg_s, n)
                if holdups is not None:
                    # a plan runs on one model: it ends before the step after which the
                    # carried ore's mass rebuilds it (ScreenSimulation.CARRIED_MASS_REL_STEP),
                    # which is taken alone, its outputs read on the new model
                    n = max(1, min(n, sim.steps_on_this_model(holdups[1:n + 1])))
                    holdups = holdups[:n + 1]
                if n == 1:
                    sim.step(H, held)
                else:
                    plan = compute_plan(sim, H, n, held, holdups)
            after = None
            if self.holdup is not None:
                # a step taken alone set the regime of its own speed
                self.holdup.transport = sim.transport
                after = self.holdup.masses_after(H, feed_kg_s, 1) if n == 1 else holdups
        except (SimulationError, ValueError) as e:
            self._next_n = 1
            self._last = None
            # Name the inputs that act on the step: a force of 1e30 N diverges the state,
            # and the message should say which input did it.
            acting = [f"{n} = {v!r}" for n, v in zip(INPUT_NAMES, held) if v != 0.0]
            under = f" under the inputs {', '.join(acting)}" if acting else ""
            raise StepRejected(f"doStep from t = {t!r} s with step {H!r} s failed{under}: {e}; "
                               + STATE_KEPT) from None
        self._last = (H, held, feed_key)
        self._t = t + H_importer
        self._check_outside_data(t)
        if after is not None:
            self._set_holdup(after[1], n == 1)
        self._update_flows()
        if n == 1:
            self._next_n = 1
            row = sim.output_row()          # with the holdup after the step
        else:
            self._next_n = plan.n
            self._use_plan(plan, 1, feed_key)
            row = plan.rows[0]
        self.row = row
        return row

    # ------------------------------------------------------------------ state
    def snapshot(self) -> dict:
        """Everything as plain data (floats, ints, lists; versioned).

        While a plan is being handed out the simulation's state is the plan's origin; the
        plan itself is stored by its recipe (H, n, inputs) and the number of steps taken,
        and rebuilt from the origin on restore, so the rows are bitwise the same.
        """
        plan = self._plan
        holdup = self.holdup
        return dict(
            version=self.SNAPSHOT_VERSION, sim=self.sim.snapshot(), t=self._t,
            plan=None if plan is None else [plan.H, plan.n, list(plan.inputs)],
            k=self._k, next_n=self._next_n,
            last=None if self._last is None else [self._last[0], list(self._last[1]),
                                                  self._last[2]],
            holdup_kg=None if holdup is None else holdup.mass_kg,
            warned_beyond=self._warned_beyond,
            said=[self._said_regime, self._said_off_speed, self._said_off_holdup],
            row=list(self.row), flows=list(self.flows))

    def restore(self, snap: dict):
        if snap.get("version") != self.SNAPSHOT_VERSION:
            raise ValueError(f"stepper snapshot version {snap.get('version')!r} is invalid: "
                             f"expected {self.SNAPSHOT_VERSION}")
        self.sim.restore(snap["sim"])
        self._t = float(snap["t"])
        self._next_n = int(snap["next_n"])
        last = snap["last"]
        self._last = None if last is None else (float(last[0]), tuple(last[1]), float(last[2]))
        holdup = self.holdup
        if holdup is not None and snap["holdup_kg"] is not None:
            holdup.mass_kg = float(snap["holdup_kg"])
        if holdup is not None:
            # the conveyed share of the state's regime (the simulation's, just restored),
            # with which the plan's holdups below were computed
            holdup.transport = self.sim.transport
        self._warned_beyond = bool(snap["warned_beyond"])
        self._said_regime = int(snap["said"][0])
        self._said_off_speed, self._said_off_holdup = bool(snap["said"][1]), bool(snap["said"][2])
        self._checked = None
        self.row, self.flows = list(snap["row"]), list(snap["flows"])
        self._flows_key = None      # the next step's flows are computed, not compared
        self._drop_plan()
        if snap["plan"] is not None:
            H, n, inputs = snap["plan"]
            # the plan's feed is the last step's, and its holdup trajectory starts at the
            # simulation's (the plan's origin): computed again as it was
            feed = self._last[2]
            holdups = (None if holdup is None else
                       holdup.masses_after(H, feed, n, start_kg=self.sim.ore_holdup_kg))
            self._use_plan(compute_plan(self.sim, H, n, inputs, holdups), int(snap["k"]), feed)
