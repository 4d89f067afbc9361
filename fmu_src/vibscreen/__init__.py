"""vibscreen: dynamics of a linear-motion vibrating screen (3 DOF) and its ore load."""
from .parameters import (DeckGeometry, ParameterError, ScreenParameters,
                         reference_deck_geometry, reference_empty_screen)
from .loading import TABLE4_ORE, OreProperties, loaded_screen, ore_from_particles, reference_loaded_screen
from .model import ScreenModel
from .integrators import (DivergenceError, Integrator, Load, NewtonConvergenceError, Scheme,
                          SimulationError, State)
from .steady_state import periodic_steady_state

__version__ = "0.1.0"
