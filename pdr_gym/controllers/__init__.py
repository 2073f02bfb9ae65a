"""Joint-space tracking controllers, kept apart from the model and the environment."""

from pdr_gym.controllers.base import Controller
from pdr_gym.controllers.classical import ComputedTorqueController, PDController

__all__ = ["Controller", "PDController", "ComputedTorqueController"]
