"""Joint-space tracking controllers, kept apart from the model and the environment.

Every controller implements :class:`Controller` (state and reference in, carriage
force in N out, batched). ``make_controller(name)`` builds the built-in ones.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pdr_gym.controllers.base import Controller
from pdr_gym.controllers.classical import ComputedTorqueController, PDController
from pdr_gym.controllers.fuzzy import FuzzyController
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = [
    "Controller",
    "FuzzyController",
    "PDController",
    "ComputedTorqueController",
    "CONTROLLERS",
    "make_controller",
]

#: Built-in controllers by name.
CONTROLLERS: dict[str, type[Controller]] = {
    "fuzzy": FuzzyController,
    "pd": PDController,
    "computed_torque": ComputedTorqueController,
}


def make_controller(
    name: str, kwargs: Mapping[str, Any] | None = None, model_params: RobotParams | None = None
) -> Controller:
    """Build a built-in controller by name; ``kwargs`` as in its YAML file under ``configs/controllers/``.

    ``model_params`` is the controller's model of the robot (PD, computed torque).
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    cls = CONTROLLERS[name]
    if cls is FuzzyController:
        return FuzzyController.from_dict(dict(kwargs or {}))
    return cls.from_dict(dict(kwargs or {}), model_params)  # type: ignore[attr-defined]
