"""For the loader's tests only: a slave whose doStep raises, as a bug would where nothing
catches it.

pythonfmu turns the exception into fmi2Fatal and releases the instance's Python objects,
keeping the pointers; the loader must then refuse every later call and free only its own
part. The plant examples (``PlantSlave``) and the screen catch what their models raise, so
this one overrides PlantSlave's doStep to stand in for the bug.
"""
from pythonfmu.default_experiment import DefaultExperiment

from plant_interface import PlantSlave, var

INTERFACE = [
    var("level", "Real", "output", None, "an output for reads to ask for (always 0)", "1"),
]


class RaisingSlave(PlantSlave):
    INTERFACE = INTERFACE
    author = "vibscreen project (tests)"
    description = "Raises in its doStep"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    def initialise(self):
        self.level = 0.0

    def do_step(self, current_time, step_size):
        raise RuntimeError(f"a bug in the slave at t = {current_time!r} s")
