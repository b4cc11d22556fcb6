"""The simulated user (mock side): brings what Mini asks for, caresses or hits it."""

from .logic import Scenario, SimUser, WorldCommand, load_scenario, senses_of
from .service import SimulatedUser

__all__ = ["Scenario", "SimUser", "SimulatedUser", "WorldCommand", "load_scenario", "senses_of"]
