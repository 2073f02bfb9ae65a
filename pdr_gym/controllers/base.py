"""The controller interface shared by the environment, the evaluation scripts and users.

A controller is a joint-space tracking law: it takes the measured carriage state
and the reference, both batched with shape ``(..., 3)`` in SI units, and returns
the carriage actuator force command in newtons, shape ``(..., 3)``. It is called
at the plant rate (1 kHz by default) inside the environment's servo loop;
saturation and friction are the plant's business, not the controller's.

Write your own by subclassing :class:`Controller` and implementing
:meth:`Controller.compute`; pass an instance as ``baseline=`` to ``PDR-Track-v0``
or to ``pdr-eval``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

__all__ = ["Controller"]

Array = NDArray[np.float64]


class Controller(ABC):
    """Base class of joint-space tracking controllers (force out, N).

    Subclasses implement :meth:`compute`. Controllers with internal state (an
    integrator, a filter) reset it in :meth:`reset`; the environment calls
    ``reset()`` at every episode start.
    """

    #: Short name used in tables, plots and the ``baseline=`` option.
    name: str = "controller"

    def reset(self) -> None:
        """Clear internal state at the start of an episode (no-op for static laws)."""

    @abstractmethod
    def compute(
        self,
        d: Array,
        d_dot: Array,
        d_ref: Array,
        d_ref_dot: Array,
        d_ref_ddot: Array,
    ) -> Array:
        """Carriage force command (N), shape ``(..., 3)``.

        Args:
            d: measured carriage positions, m.
            d_dot: measured carriage velocities, m/s.
            d_ref: reference positions, m.
            d_ref_dot: reference velocities, m/s.
            d_ref_ddot: reference accelerations, m/s^2.
        """

    def __call__(
        self,
        d: Array,
        d_dot: Array,
        d_ref: Array,
        d_ref_dot: Array,
        d_ref_ddot: Array,
    ) -> Array:
        return self.compute(d, d_dot, d_ref, d_ref_dot, d_ref_ddot)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
