"""Joint-space tracking controllers, kept apart from the model and the environment.

Every controller implements :class:`Controller` (state and reference in, carriage
force in N out, batched). :data:`CONTROLLERS` is the one registry of the built-in
controllers by name (the env's ``baseline=`` names, ``pdr-eval --controllers``,
``pdr-robustness``); ``make_controller(name)`` builds them. Each built-in also
describes its compiled form (:meth:`Controller.kernel_form`) for the servo kernel.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pdr_gym.controllers.base import Controller, KernelForm
from pdr_gym.controllers.classical import ComputedTorqueController, PDController
from pdr_gym.controllers.fuzzy import FuzzyController
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = [
    "Controller",
    "KernelForm",
    "FuzzyController",
    "PDController",
    "ComputedTorqueController",
    "CONTROLLERS",
    "CONTROLLER_NAMES",
    "make_controller",
]

#: Built-in controllers by name (each class's ``name``), in the order tables list them.
CONTROLLERS: dict[str, type[Controller]] = {cls.name: cls for cls in (FuzzyController, PDController, ComputedTorqueController)}
#: The names of :data:`CONTROLLERS`.
CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLERS)


def make_controller(
    name: str, kwargs: Mapping[str, Any] | None = None, model_params: RobotParams | None = None
) -> Controller:
    """Build a built-in controller by name; ``kwargs`` as in its YAML file under ``configs/controllers/``.

    ``model_params`` is the controller's model of the robot (PD, computed torque; the fuzzy law has none).
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    return CONTROLLERS[name].from_dict(dict(kwargs or {}), model_params)  # type: ignore[attr-defined]
