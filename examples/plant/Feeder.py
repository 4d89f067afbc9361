"""Feeder: the apron feeder ahead of the screen, interlocked on the screen's stroke (FMI 2.0 CS).

The feeder ramps to its nominal rate and stays there while the screen's stroke is within
its band [stroke_min, stroke_max]. A stroke outside the band (a broken or weakened spring,
a stalled exciter, an overload) trips the feeder: it stops within stop_time and stays
stopped (a latched trip, as plant interlocks are). During the first bypass_time after the
start the stroke is not checked: the screen's stroke output is 0 until it has run one
excitation period, and a start-up passes through strokes far from the band.
"""
import math

from pythonfmu.default_experiment import DefaultExperiment

from plant_interface import PlantSlave, var

INTERFACE = [
    var("rate_nominal", "Real", "parameter", 12.0 * 78.231 / 3.6,
        "nominal feed (the paper's 78.231 t/h per 1/12 slice, 939 t/h)", "kg/s", "t/h", min=0.0),
    var("ramp_time", "Real", "parameter", 5.0, "time from stopped to the nominal rate", "s",
        min=0.0),
    var("stop_time", "Real", "parameter", 1.0, "time from the nominal rate to stopped", "s",
        min=0.0),
    var("running_at_start", "Boolean", "parameter", True,
        "true: feeding at the nominal rate at the start time; false: starts stopped and ramps up"),
    var("stroke_min", "Real", "parameter", 0.0085,
        "interlock: smallest stroke at which the screen may be fed", "m", "mm", min=0.0),
    var("stroke_max", "Real", "parameter", 0.0125,
        "interlock: largest stroke at which the screen may be fed", "m", "mm", min=0.0),
    var("bypass_time", "Real", "parameter", 1.0,
        "interlock: not checked for this long after the start time", "s", min=0.0),
    var("screen_stroke", "Real", "input", 0.0, "the screen's stroke (its stroke_A output)",
        "m", "mm"),
    var("feed_rate", "Real", "output", None, "ore fed to the screen", "kg/s", "t/h", min=0.0),
    var("tripped", "Boolean", "output", None, "the interlock has stopped the feeder"),
]


class Feeder(PlantSlave):
    INTERFACE = INTERFACE
    author = "vibscreen project (plant example)"
    description = "Apron feeder with a ramp and a stroke interlock"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=60.0, step_size=1e-3)

    def parameter_problems(self):
        if not self.stroke_min < self.stroke_max:
            return [f"stroke_min = {self.stroke_min!r} m must be below stroke_max = "
                    f"{self.stroke_max!r} m"]
        return []

    def initialise(self):
        self.feed_rate = self.rate_nominal if self.running_at_start else 0.0
        self.tripped = False

    def step(self, current_time, step_size):
        t_end = current_time + step_size
        if not self.tripped and t_end - self.start_time > self.bypass_time:
            s = self.screen_stroke
            if not (math.isfinite(s) and self.stroke_min <= s <= self.stroke_max):
                self.tripped = True
        if self.tripped:
            rate, duration = -self.rate_nominal, self.stop_time
        else:
            rate, duration = self.rate_nominal, self.ramp_time
        change = rate * step_size / duration if duration > 0.0 else math.copysign(math.inf, rate)
        self.feed_rate = min(self.rate_nominal, max(0.0, self.feed_rate + change))
        return True
