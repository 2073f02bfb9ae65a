"""Exceptions raised by pdr-gym.

Every error names the parameter, the value it got and what is allowed, so that a
bad config or an unreachable pose is reported where it enters, not as a NaN or a
traceback from deep inside numpy.
"""

from __future__ import annotations

__all__ = ["PDRError", "ConfigError", "UnreachablePoseError", "SimulationError"]


class PDRError(Exception):
    """Base class of all pdr-gym errors."""


class ConfigError(PDRError, ValueError):
    """A parameter, config key or keyword argument is invalid."""


class UnreachablePoseError(PDRError, ValueError):
    """A platform position or joint configuration has no assembly of the robot."""


class SimulationError(PDRError, RuntimeError):
    """The plant state became non-finite or left the region where the model is valid."""
