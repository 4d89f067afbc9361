"""The screen as one block of a plant (issue 6): a motor FMU driving it through a start-up
and a coast-down, and a feeder -> screen -> crusher circuit run by fmpy and by libcosim.
Each test runs a shortened version of an example and checks its numbers against closed
forms or against the library run on its own."""
from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "examples"))
sys.path.insert(0, str(ROOT / "examples" / "plant"))
sys.path.insert(0, str(ROOT / "fmu_src"))

from fmu_support import built_fmu  # noqa: E402
from vibscreen.dem_catalogue import DEFAULT_TABLE_NAME  # noqa: E402
from vibscreen.interface import config_from_parameters  # noqa: E402
from vibscreen.simulation import Inputs, ScreenSimulation  # noqa: E402

import ExciterMotor  # noqa: E402
import VibratingScreen as slave  # noqa: E402

SCREEN_DEFAULTS = {s["name"]: s["start"] for s in slave.INTERFACE if s["causality"] == "parameter"}
MOTOR = {s["name"]: s["start"] for s in ExciterMotor.INTERFACE if s["causality"] == "parameter"}
TABLE = DEFAULT_TABLE_NAME    # the circuit's screen runs Case 2 on the default family


@pytest.fixture(scope="module")
def plant_dir(tmp_path_factory):
    from build_plant import build_plant
    d = tmp_path_factory.mktemp("plant_fmus")
    build_plant(d, with_screen=False)          # each one validated by fmpy, or the build fails
    shutil.copy(built_fmu(), d / "VibratingScreen.fmu")
    return d


# ---------------------------------------------------------------- start-up and shut-down

def _motor_torques():
    """Kloss' curve and the bearing load, written again from the motor's description."""
    ws, sr, tr, k = MOTOR["speed_sync"], MOTOR["slip_rated"], MOTOR["torque_rated"], MOTOR["breakdown_ratio"]
    sb = sr * (k + math.sqrt(k * k - 1.0))
    wr = (1.0 - sr) * ws
    tc = MOTOR["coulomb_share"] * tr

    def motor(w):
        s = 1.0 - w / ws
        return 2.0 * k * tr / (s / sb + sb / s)

    def load(w):
        return tc + (tr - tc) * (w / wr) ** 2
    return motor, load, wr, tc, tr


@pytest.fixture(scope="module")
def startup(plant_dir):
    import startup_shutdown
    t_off, stop = 8.0, 21.0      # settled at speed by 8 s (tau 0.34 s); at rest by 21 s
    res = startup_shutdown.run(t_off, stop, fmu_dir=plant_dir)
    return t_off, res, startup_shutdown.summarise(res, t_off)


def test_motor_runs_up_and_coasts_down_as_its_closed_forms(startup):
    t_off, res, summary = startup
    motor, load, wr, tc, tr = _motor_torques()
    J = MOTOR["inertia"]
    # the load equals the rated torque at the rated speed: the motor settles at its rated point
    assert summary["rated_hz"] == pytest.approx(wr / (2 * math.pi), abs=1e-4)
    t_up = quad(lambda w: J / (motor(w) - load(w)), 0.0, 0.99 * wr, limit=200)[0]
    a, b = tc, (tr - tc) / wr ** 2
    w0 = res["motor.speed"][np.searchsorted(res["time"], t_off - 1e-9)]
    t_down = J / math.sqrt(a * b) * (math.atan(w0 * math.sqrt(b / a))
                                     - math.atan(0.01 * wr * math.sqrt(b / a)))
    print(f"run-up to 99 %: {summary['run_up_s']:.3f} s (closed form {t_up:.4f} s); coast-down "
          f"to 1 %: {summary['coast_down_s']:.3f} s (closed form {t_down:.4f} s)")
    # sampled at 1 ms, the first sample past the threshold: within one step (+ RK4's 1e-9)
    assert summary["run_up_s"] == pytest.approx(t_up, abs=1.5e-3)
    assert summary["coast_down_s"] == pytest.approx(t_down, abs=1.5e-3)


def test_screens_in_the_system_equal_the_library_driven_by_the_same_speeds(startup):
    """The co-simulation wiring: each screen's trace is the library's, stepped with the
    motor speed the master passed (the motor's output after the previous step)."""
    _, res, _ = startup
    speeds = np.concatenate(([MOTOR["speed_start"]], res["motor.speed"][:-1]))
    for model in ("linear", "nonlinear"):
        values = dict(SCREEN_DEFAULTS, exciter=1, ore_mode=1, start_steady=False,
                      nonlinear=(model == "nonlinear"), start_time=0.0)
        sim = ScreenSimulation(config_from_parameters(values))
        theta = np.empty(len(speeds))
        fay = np.empty(len(speeds))
        for k, w in enumerate(speeds):
            sim.step(1e-3, Inputs(exciter_speed=float(w)))
            out = sim.outputs()
            theta[k], fay[k] = out["theta"], out["A.F_y"]
        err = max(np.abs(theta - res[f"{model}.theta"]).max() / np.abs(theta).max(),
                  np.abs(fay - res[f"{model}.A.F_y"]).max() / np.abs(fay).max())
        print(f"{model}: system vs library, largest difference {err:.1e} of the peak")
        # same arithmetic except the FMU's plan/one-step paths: round-off only
        assert err < 1e-9


def test_resonance_passage_and_linear_error(startup):
    _, res, summary = startup
    down = summary["phases"]["coast-down"]
    at_speed = summary["phases"]["at speed (last 1 s on)"]
    for q in ("theta", "A.y", "A.F_y"):
        print(f"{q}: coast-down peak {down[q]['nonlinear']:.4g} at {down[q]['at_hz']:.2f} Hz, "
              f"at speed {at_speed[q]['nonlinear']:.4g}; linear error at speed "
              f"{at_speed[q]['error']:+.2%}, in the coast-down {down[q]['error']:+.2%}")
        # the coast-down dwells in the support modes (1.81-3.07 Hz loaded): the peak is there
        assert 1.5 < down[q]["at_hz"] < 3.5
        assert down[q]["nonlinear"] > 2.0 * at_speed[q]["nonlinear"]
        # at nominal theta (2e-4 rad) the linear model is within 1 % (its error grows as theta)
        assert abs(at_speed[q]["error"]) < 0.01


# ---------------------------------------------------------------- the crushing circuit

def test_the_circuits_system_file_runs_the_fmus_default_table():
    import crushing_circuit
    from master import read_osp
    screen = read_osp(crushing_circuit.OSP)["simulators"]["screen"]
    assert screen["initial_values"]["dem_table"] == DEFAULT_TABLE_NAME


@pytest.fixture(scope="module")
def circuit(plant_dir):
    import crushing_circuit
    return crushing_circuit.run(12.0, 10, TABLE, plant_dir, echo=print)


def _holdup():
    """The screen's ore holdup law for the table the circuit runs (vibscreen.interface)."""
    from vibscreen.interface import build_stepper, parameter_defaults
    stepper, _ = build_stepper({**parameter_defaults(), "dem_table": TABLE, "ore_mode": 2}, 0.0)
    return stepper.holdup


def test_circuit_fmpy_and_libcosim_agree(circuit):
    worst = max(circuit["diff"], key=circuit["diff"].get)
    print(f"table {TABLE!r}: fmpy vs libcosim, largest difference {circuit['diff'][worst]:.1e} "
          f"of the signal's peak ({worst})")
    # the same Jacobi scheme on the same FMUs: round-off only
    assert circuit["diff"][worst] < 1e-9


def test_circuit_holdup_and_crusher_follow_their_odes(circuit):
    """Feed ramp -> screen holdup -> oversize -> crusher chamber, against solve_ivp."""
    import Crusher
    import Feeder
    feeder = {s["name"]: s["start"] for s in Feeder.INTERFACE if s["causality"] == "parameter"}
    crusher = {s["name"]: s["start"] for s in Crusher.INTERFACE if s["causality"] == "parameter"}
    law = _holdup()
    share = law.simulated_share
    over = law.shares()[0]
    tc = crusher["chamber_time"]
    rate, ramp = feeder["rate_nominal"], feeder["ramp_time"]

    def rhs(t, z):
        feed = rate * min(t / ramp, 1.0)
        m, c = z
        q = law.outflow_kg_s(max(m, 0.0))
        return [share * feed - q, over * q - c / tc]
    res = circuit["fmpy"]
    t = res["time"]
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, 0.0], t_eval=t, rtol=1e-11, atol=1e-9,
                    max_step=0.5)
    holdup_err = np.abs(res["screen.ore_holdup"] - sol.y[0]).max() / sol.y[0].max()
    energy = 10 * crusher["work_index"] * (1 / math.sqrt(crusher["p80"] * 1e6)
                                          - 1 / math.sqrt(crusher["f80"] * 1e6))
    power = crusher["power_idle"] + energy * sol.y[1] / tc
    power_err = np.abs(res["crusher.power"] - power).max() / (power.max() - crusher["power_idle"])
    print(f"holdup vs ODE {holdup_err:.1e}, crusher power vs ODE {power_err:.1e} (one 1 ms "
          f"step of delay per connection); oversize share of the outflow {over:.4f}, "
          f"residence time at an empty deck {law.residence_time_s(0.0):.2f} s")
    # each connection delays its signal by one 1 ms step (Jacobi); the feed ramp's slope
    # makes that a relative error of about H / t ~ 1e-3 early in the ramp, less later
    assert holdup_err < 2e-3
    assert power_err < 3e-3
    # mass balance of the split: the simulated products add up to the holdup's outflow
    total = sum(res[f"screen.{p}_rate"] for p in ("oversize", "middlings", "undersize"))
    outflow = np.array([law.outflow_kg_s(m) for m in res["screen.ore_holdup"]])
    np.testing.assert_allclose(total, outflow, rtol=1e-12)


def test_feeder_trips_when_the_stroke_leaves_its_band(plant_dir):
    """A band the screen's stroke is not in: the feeder trips when the bypass ends, stops in
    stop_time, and the holdup drains along the runs' holdup-outflow law."""
    import crushing_circuit
    from master import system_from_osp
    import Feeder
    feeder = {s["name"]: s["start"] for s in Feeder.INTERFACE if s["causality"] == "parameter"}
    osp = crushing_circuit.write_osp(plant_dir, {"screen": {"dem_table": TABLE}})
    nominal = feeder["rate_nominal"]
    system, step = system_from_osp(osp, plant_dir, {
        "feeder": {"running_at_start": True, "stroke_min": 0.001, "stroke_max": 0.002},
        "screen": {"feed_rate": nominal}})
    try:
        res = system.run(6.0, step, ["feeder.feed_rate", "feeder.tripped", "screen.ore_holdup"])
    finally:
        system.close()
    law = _holdup()
    share = law.simulated_share
    t = res["time"]
    trip = t[np.argmax(res["feeder.tripped"] > 0.5)]
    stop = t[np.argmax(res["feeder.feed_rate"] <= 0.0)]
    # held at nominal until the bypass ends (1 s), then down linearly over stop_time (1 s)
    m0 = law.steady_mass_kg(share * nominal)
    def rhs(tt, m):
        feed = nominal * min(1.0, max(0.0, 1.0 - (tt - 1.0) / feeder["stop_time"]))
        return [share * feed - law.outflow_kg_s(max(m[0], 0.0))]
    ref = solve_ivp(rhs, (0.0, t[-1]), [m0], rtol=1e-11, atol=1e-9, max_step=0.1).y[0, -1]
    got = res["screen.ore_holdup"][-1]
    print(f"tripped at {trip:.3f} s, feed stopped at {stop:.3f} s; holdup {m0:.0f} -> {got:.1f} kg "
          f"(ODE {ref:.1f} kg)")
    assert trip == pytest.approx(feeder["bypass_time"] + step, abs=1.5e-3)
    assert stop == pytest.approx(trip + feeder["stop_time"], abs=2.5e-3)
    assert got == pytest.approx(ref, rel=1e-4)


def test_plant_fmus_refuse_bad_parameters_with_error_naming_them_and_go_on_after_a_reset(plant_dir):
    """A parameter outside its range or its rules: fmi2ExitInitializationMode returns
    fmi2Error (not fmi2Fatal, after which pythonfmu has released the instance) with a
    message naming the value, and doStep is refused. After fmi2Reset (FMI 2.0 section
    2.1.3) the instance takes the right value, initialises and steps."""
    from fmpy.fmi1 import FMICallException    # fmpy raises it for fmi2 calls too
    for fmu, bad, good, named in (
            # breakdown_ratio is in its range (>= 1) and breaks the rule (> 1)
            ("ExciterMotor", {"breakdown_ratio": 1.0}, {"breakdown_ratio": 2.5},
             "breakdown_ratio = 1.0: expected > 1"),
            ("ExciterMotor", {"inertia": 0.0}, {"inertia": 25.0}, "inertia = 0.0: expected > 0"),
            ("ExciterMotor", {"slip_rated": 1.5}, {"slip_rated": 0.055}, "slip_rated"),
            ("Crusher", {"p80": 0.1}, {"p80": 0.025}, "p80 (0.1 m)"),
            ("Feeder", {"stroke_min": 0.02}, {"stroke_min": 0.0085}, "stroke_min = 0.02 m")):
        s = _PlantInstance(plant_dir / f"{fmu}.fmu", fmu)
        s.set(bad)
        with pytest.raises(FMICallException) as info:
            s.fmu.exitInitializationMode()
        assert info.value.status == 3, (fmu, bad)
        assert any(status == 3 and named in text for status, text in s.messages), s.messages
        with pytest.raises(FMICallException) as info:
            s.fmu.doStep(0.0, 1e-3)
        assert info.value.status == 3
        s.fmu.reset()
        s.fmu.setupExperiment(startTime=0.0)
        s.fmu.enterInitializationMode()
        s.set(good)
        s.fmu.exitInitializationMode()
        s.fmu.doStep(0.0, 1e-3)
        s.fmu.terminate()
        s.fmu.freeInstance()


def test_plant_fmus_refuse_calls_outside_fmis_states(plant_dir):
    """FMI 2.0 section 4.2.4, as the screen keeps it: a second fmi2ExitInitializationMode,
    a parameter set after initialisation, an output set, and doStep after fmi2Terminate are
    fmi2Error, each naming the call and the state; a refused set changes nothing."""
    from fmpy.fmi1 import FMICallException
    s = _PlantInstance(plant_dir / "Crusher.fmu", "Crusher")
    s.fmu.exitInitializationMode()
    s.set({"feed_rate": 10.0})                        # an input: legal when stepping
    s.fmu.doStep(0.0, 0.5)
    mass = s.fmu.getReal([s.vr["chamber_mass"]])[0]
    assert mass > 0.0
    for call, says in ((s.fmu.exitInitializationMode, "fmi2ExitInitializationMode is not allowed: "
                        "the FMU is stepComplete"),
                       (lambda: s.set({"p80": 0.02}), "fmi2Set* (parameter) of p80 is not allowed"),
                       (lambda: s.set({"power": 1.0}), "fmi2Set* (output) of power is not allowed")):
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == 3
        assert any(status == 3 and says in text for status, text in s.messages), s.messages
    assert s.fmu.getReal([s.vr["p80"], s.vr["chamber_mass"]]) == [0.025, mass]
    s.fmu.terminate()
    with pytest.raises(FMICallException) as info:
        s.fmu.doStep(0.5, 0.5)
    assert info.value.status == 3
    assert "the FMU is terminated" in s.messages[-1][1]
    s.fmu.freeInstance()


def test_the_crusher_discards_a_step_fed_an_invalid_rate_and_says_why(plant_dir):
    from fmpy.fmi1 import FMICallException
    s = _PlantInstance(plant_dir / "Crusher.fmu", "Crusher")
    s.fmu.exitInitializationMode()
    s.set({"feed_rate": 10.0})
    s.fmu.doStep(0.0, 0.5)
    mass = s.fmu.getReal([s.vr["chamber_mass"]])[0]
    s.set({"feed_rate": -1.0})
    with pytest.raises(FMICallException) as info:
        s.fmu.doStep(0.5, 1e-3)
    assert info.value.status == 2
    assert any("feed_rate = -1.0 kg/s" in text for _, text in s.messages), s.messages
    assert s.fmu.getReal([s.vr["chamber_mass"]])[0] == mass      # the step left it whole
    s.set({"feed_rate": 10.0})
    s.fmu.doStep(0.5, 1e-3)
    s.fmu.freeInstance()


def test_an_exception_of_a_plant_model_is_an_error_that_says_what_not_fatal():
    """PlantSlave catches what its model raises (a bug): logged with its type, fmi2Error
    (the loader returns the most severe status logged), the instance kept. In-process:
    the slave class as pythonfmu's binary would drive it."""
    from plant_interface import PlantSlave, var

    class Broken(PlantSlave):
        INTERFACE = [var("speed", "Real", "parameter", 0.0, "a divisor", "1")]

        def initialise(self):
            self._inverse = 1.0 / self.speed

        def step(self, current_time, step_size):
            return True
    s = Broken(instance_name="broken")
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    (message,) = [m for m in s.log_queue if int(m.status) == 3]
    assert "fmi2ExitInitializationMode: ZeroDivisionError: float division by zero" in message.msg
    assert s.do_step(0.0, 1e-3) is False          # still in initializationMode: refused
    assert "fmi2DoStep at t = 0.0 s is not allowed: the FMU is initializationMode" in (
        s.log_queue[-1].msg)


class _PlantInstance:
    """A plant FMU instantiated and in initialization mode, with its log."""

    def __init__(self, fmu, name):
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
        from fmpy.fmi2 import fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
        from fmpy.simulation import calloc, free
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages = []

        def logger(component, instance, status, category, message):
            self.messages.append((int(status), message.decode("utf-8", "replace")))
        self._callbacks = fmi2CallbackFunctions()      # kept: the FMU calls them
        self._callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def set(self, values):
        self.fmu.setReal([self.vr[n] for n in values], [float(v) for v in values.values()])


def test_after_fatal_the_loader_refuses_every_call_and_frees_only_its_own_part(tmp_path):
    """A slave that raises (a bug: tests/slaves/RaisingSlave.py): pythonfmu logs the
    exception, returns fmi2Fatal and releases its Python objects, keeping the pointers, so
    a later call used them and fmi2FreeInstance released them a second time. The loader
    refuses every call after fmi2Fatal with fmi2Error, and fmi2FreeInstance frees its own
    part only."""
    from fmpy.fmi1 import FMICallException
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tests" / "slaves"))
    import build_fmu
    from build_plant import _stage_interface
    import RaisingSlave
    fmu = build_fmu.build_slave(ROOT / "tests" / "slaves" / "RaisingSlave.py",
                                RaisingSlave.INTERFACE, tmp_path, stage=_stage_interface)
    s = _PlantInstance(fmu, "fatal")
    s.fmu.exitInitializationMode()
    with pytest.raises(FMICallException) as info:
        s.fmu.doStep(0.0, 1e-3)
    assert info.value.status == 4
    for call in (lambda: s.fmu.doStep(0.0, 1e-3), lambda: s.fmu.getReal([s.vr["level"]]),
                 s.fmu.reset, s.fmu.getFMUstate):
        with pytest.raises(FMICallException) as info:
            call()
        assert info.value.status == 3
    s.fmu.freeInstance()                               # returns: nothing released twice


# ---------------------------------------------------------------- loaded trip, variable speed

@pytest.fixture(scope="module")
def trip(plant_dir):
    import trip_coastdown
    res = trip_coastdown.run(6.0, 20.0, fmu_dir=plant_dir)
    return res, trip_coastdown.summarise(res, 6.0)


def test_a_loaded_trip_in_case_2_rides_the_support_modes_as_the_bed_does(trip):
    """examples/trip_coastdown.py shortened (trip at 6 s): with the ore's regimes the
    default Case 2 passes the support modes as Case 1 carrying the whole ore does (the
    DEM coast-down's finding, dem_tables/README.md); the tables replayed whatever the speed
    shake a screen at rest and put 1.5-1.9 times the swing on support A at the modes."""
    res, out = trip
    swing = {k: v["A_F_y_pp_N"] for k, v in out.items()}
    assert swing[("at rest", "regimes")] < 1e3 < 30e3 < swing[("at rest", "tables")]
    for phase in ("run-up", "coast-down"):            # 91.9 / 93.4 and 102.4 / 100.9 kN
        assert swing[(phase, "regimes")] == pytest.approx(swing[(phase, "bed")], rel=0.03)
        assert swing[(phase, "tables")] > 1.4 * swing[(phase, "regimes")]
    # at speed the tables act (the motor's slip keeps the throw a little under the runs')
    assert swing[("at speed", "regimes")] == pytest.approx(swing[("at speed", "tables")],
                                                           rel=0.03)
    # from the runs' force (the motor's slip keeps the throw between the two runs' speeds)
    # through the transition to the bed riding and at rest
    assert out[("coast-down", "regimes")]["regimes"] == [0, 1, 2, 3]
    # the bed stays on decks that stop (4581 kg) where the holdup law drained it (2792 kg)
    assert res["regimes.ore_holdup"][-1] > 1.5 * res["tables.ore_holdup"][-1]


def test_a_variable_speed_drive_stays_in_the_runs_and_below_them_says_so():
    """examples/speed_change.py --quick: at 13.125 Hz the default family's run at that
    speed acts (regime 3, nothing logged); slowed to 11 Hz, below the slowest run, the ore
    is in the regime law's transition and the log says so and names the speeds covered."""
    import speed_change
    res, said = speed_change.run(built_fmu(), 40.0)          # --quick
    out = speed_change.summarise(res, 40.0)
    full, slow = out["15.75 Hz"], out["13.125 Hz, settled"]
    assert (full["regime"], slow["regime"]) == (3, 3) and said == []
    assert (full["throw_feed"], full["throw_discharge"]) == pytest.approx((4.82, 3.17), abs=0.005)
    assert (slow["throw_feed"], slow["throw_discharge"]) == pytest.approx((3.41, 2.24), abs=0.005)
    # above the support modes the unbalance's stroke hardly moves with the speed; the
    # slower run's stronger 2X and 3X hardly move the support's swing
    assert slow["stroke_A_mm"] / full["stroke_A_mm"] == pytest.approx(9.90 / 9.87, rel=2e-3)
    assert slow["A_F_y_pp_kN"] / full["A_F_y_pp_kN"] == pytest.approx(40.9 / 43.3, rel=5e-3)
    res, said = speed_change.run(built_fmu(), 27.0, slow_hz=11.0)
    # the log reaches the host whole: a '%' of the message is not a printf conversion
    assert any("ore regime 2 (transition)" in m and "% of the ore acts" in m for m in said)
    assert any("the DEM tables were run at 13.125 and 15.75 Hz" in m for m in said)
