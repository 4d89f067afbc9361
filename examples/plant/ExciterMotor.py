"""ExciterMotor: the screen's drive, an induction motor on the exciter shafts (FMI 2.0 CS).

Direct on line: the torque follows Kloss' curve T = 2 T_b / (s / s_b + s_b / s) of the
slip s = 1 - speed / speed_sync, with the breakdown slip s_b set by the rated slip and
the breakdown-to-rated torque ratio. The load is the exciter bearings and seals:
T_L = T_c + (T_r - T_c) (speed / speed_rated)^2, sized so that the motor runs at its rated
point (rated torque, rated speed = the screen's 15.75 Hz) -- a screen's motor mostly turns
against its bearings. Switched off, only the load acts and the shafts coast down to rest.
Not modelled: the torque the screen's motion puts back on the unbalanced masses (the FMU
of the screen does not output it), so a resonance does not hold the run-up back.

speed is integrated with classical Runge-Kutta in substeps of at most 1 ms (the slip
dynamics have a time constant of J / (dT/dspeed) ~ 0.1 s, so the substep error is far
below the screen's).
"""
import math

from pythonfmu.default_experiment import DefaultExperiment

from plant_interface import PlantSlave, var

INTERFACE = [
    var("speed_sync", "Real", "parameter", 2.0 * math.pi * 1000.0 / 60.0,
        "synchronous speed (6 poles at 50 Hz)", "rad/s", "rpm", min=0.0),
    var("slip_rated", "Real", "parameter", 1.0 - 15.75 * 60.0 / 1000.0,
        "slip at rated torque (0.055: rated speed 945 rpm = the screen's 15.75 Hz)", "1",
        min=0.0, max=1.0),
    var("torque_rated", "Real", "parameter", 44.0e3 / (2.0 * math.pi * 15.75),
        "rated torque (2 x 22 kW at 945 rpm)", "N.m", "kN.m", min=0.0),
    var("breakdown_ratio", "Real", "parameter", 2.5,
        "breakdown torque / rated torque (> 1)", "1", min=1.0),
    var("inertia", "Real", "parameter", 25.0,
        "rotor, couplings and exciter masses about their shafts, referred to the motor",
        "kg.m2", min=0.0),
    var("coulomb_share", "Real", "parameter", 0.3,
        "share of the load torque that does not depend on speed", "1", min=0.0, max=1.0),
    var("speed_start", "Real", "parameter", 0.0, "speed at the start time", "rad/s", "rpm",
        min=0.0),
    var("switched_on", "Boolean", "input", True, "the contactor: true connects the motor"),
    var("speed", "Real", "output", None, "shaft speed, to the screen's exciter_speed",
        "rad/s", "rpm", min=0.0),
    var("torque", "Real", "output", None, "electromagnetic torque", "N.m", "kN.m"),
    var("power", "Real", "output", None, "mechanical power at the shaft", "W", "kW"),
]

_SUBSTEP_S = 1e-3


class ExciterMotor(PlantSlave):
    INTERFACE = INTERFACE
    author = "vibscreen project (plant example)"
    description = "Induction motor on the screen's exciter shafts (Kloss torque curve)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def parameter_problems(self):
        found = []
        if not self.breakdown_ratio > 1.0:
            found.append(f"breakdown_ratio = {self.breakdown_ratio!r}: expected > 1 (Kloss' "
                         "curve has its breakdown above the rated torque)")
        for name in ("slip_rated", "speed_sync", "inertia"):
            if not getattr(self, name) > 0.0:
                found.append(f"{name} = {getattr(self, name)!r}: expected > 0")
        if not self.slip_rated < 1.0:
            found.append(f"slip_rated = {self.slip_rated!r}: expected < 1")
        return found

    def initialise(self):
        k = self.breakdown_ratio
        self._slip_b = self.slip_rated * (k + math.sqrt(k * k - 1.0))
        self._torque_b = k * self.torque_rated
        self._speed_rated = (1.0 - self.slip_rated) * self.speed_sync
        self.speed = float(self.speed_start)
        self._outputs()

    def _motor_torque(self, speed):
        if not self.switched_on:
            return 0.0
        s = 1.0 - speed / self.speed_sync
        if s == 0.0:
            return 0.0
        return 2.0 * self._torque_b / (s / self._slip_b + self._slip_b / s)

    def _load_torque(self, speed):
        if speed <= 0.0:
            return 0.0
        tc = self.coulomb_share * self.torque_rated
        return tc + (self.torque_rated - tc) * (speed / self._speed_rated) ** 2

    def _rate(self, speed):
        return (self._motor_torque(speed) - self._load_torque(speed)) / self.inertia

    def _outputs(self):
        self.torque = self._motor_torque(self.speed)
        self.power = self.torque * self.speed

    def step(self, current_time, step_size):
        n = max(1, math.ceil(step_size / _SUBSTEP_S - 1e-9))
        h = step_size / n
        w = self.speed
        for _ in range(n):
            k1 = self._rate(w)
            k2 = self._rate(w + 0.5 * h * k1)
            k3 = self._rate(w + 0.5 * h * k2)
            k4 = self._rate(w + h * k3)
            w += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
            if w < 0.0 and not self.switched_on:
                w = 0.0          # friction holds the shafts at rest; it cannot reverse them
        self.speed = w
        self._outputs()
        return True
