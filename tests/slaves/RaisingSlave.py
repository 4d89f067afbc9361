"""For the loader's tests only: a slave whose doStep raises, as a bug in a slave would.

pythonfmu turns the exception into fmi2Fatal and releases the instance's Python objects,
keeping the pointers; the loader must then refuse every later call and free only its own
part. The plant examples and the screen never raise, so this one stands in for the bug.
"""
from pythonfmu.default_experiment import DefaultExperiment

from plant_interface import PlantSlave, var

INTERFACE = [
    var("steps_taken", "Real", "output", None, "steps taken before the failing one", "1"),
]


class RaisingSlave(PlantSlave):
    INTERFACE = INTERFACE
    author = "vibscreen project (tests)"
    description = "Raises in its doStep"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def initialise(self):
        self.steps_taken = 0.0

    def step(self, current_time, step_size):
        raise RuntimeError(f"a bug in the slave at t = {current_time!r} s")
