"""Crusher: a cone crusher fed by the screen's oversize (FMI 2.0 CS).

The chamber is one well-mixed holdup, d(m)/dt = feed - m / chamber_time, and the power is
the idle power plus Bond's specific energy times the throughput,
E = 10 W_i (1 / sqrt(P80) - 1 / sqrt(F80)) with the sizes in micrometres. F80 defaults to
the DEM feed's oversize (76 and 45 mm spheres, 11.16 : 34.99 by mass: 80 % passing at
about 70 mm); P80 to a 25 mm product.
"""
import math

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Status

from plant_interface import PlantSlave, var

INTERFACE = [
    var("work_index", "Real", "parameter", 14.0 * 3600.0, "Bond work index of the ore "
        "(14 kWh/t)", "J/kg", "kWh/t", min=0.0),
    var("f80", "Real", "parameter", 0.070, "80 % passing size of the crusher's feed", "m",
        "mm", min=0.0),
    var("p80", "Real", "parameter", 0.025, "80 % passing size of the product", "m", "mm",
        min=0.0),
    var("power_idle", "Real", "parameter", 45.0e3, "power running empty", "W", "kW", min=0.0),
    var("chamber_time", "Real", "parameter", 8.0, "mean time of the ore in the chamber", "s",
        min=0.0),
    var("chamber_mass_start", "Real", "parameter", 0.0, "ore in the chamber at the start "
        "time", "kg", min=0.0),
    var("feed_rate", "Real", "input", 0.0, "ore fed to the crusher (the screen's "
        "oversize_rate)", "kg/s", "t/h", min=0.0),
    var("product_rate", "Real", "output", None, "crushed ore leaving the chamber", "kg/s",
        "t/h", min=0.0),
    var("power", "Real", "output", None, "power drawn", "W", "kW", min=0.0),
    var("chamber_mass", "Real", "output", None, "ore in the chamber", "kg", min=0.0),
]


class Crusher(PlantSlave):
    INTERFACE = INTERFACE
    author = "vibscreen project (plant example)"
    description = "Cone crusher: chamber holdup and Bond's power"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=60.0, step_size=1e-3)

    def parameter_problems(self):
        if not (self.p80 > 0.0 and self.f80 > self.p80 and self.chamber_time > 0.0):
            return [f"need 0 < p80 ({self.p80!r} m) < f80 ({self.f80!r} m) and "
                    f"chamber_time ({self.chamber_time!r} s) > 0"]
        return []

    def initialise(self):
        um = 1e6
        self._energy = 10.0 * self.work_index * (1.0 / math.sqrt(self.p80 * um)
                                                 - 1.0 / math.sqrt(self.f80 * um))
        self.chamber_mass = float(self.chamber_mass_start)
        self._outputs()

    def _outputs(self):
        self.product_rate = self.chamber_mass / self.chamber_time
        self.power = self.power_idle + self._energy * self.product_rate

    def step(self, current_time, step_size):
        feed = self.feed_rate
        if not (math.isfinite(feed) and feed >= 0.0):
            self.log(f"fmi2DoStep at t = {current_time!r} s: feed_rate = {feed!r} kg/s is "
                     "invalid: expected a finite rate >= 0", Fmi2Status.discard)
            return False
        steady = feed * self.chamber_time       # exact for a feed held over the step
        self.chamber_mass = steady + (self.chamber_mass - steady) * math.exp(
            -step_size / self.chamber_time)
        self._outputs()
        return True
