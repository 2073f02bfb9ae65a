"""The controller interface shared by the environment, the evaluation scripts and users.

A controller is a joint-space tracking law: it takes the measured carriage state
and the reference, both batched with shape ``(..., 3)`` in SI units, and returns
the carriage actuator force command in newtons, shape ``(..., 3)``. It is called
at the plant rate (1 kHz by default) inside the environment's servo loop;
saturation and friction are the plant's business, not the controller's.

Write your own by subclassing :class:`Controller` and implementing
:meth:`Controller.compute`; pass an instance as ``baseline=`` to ``PDR-Track-v0``
or to ``pdr-eval``. It runs in the environment's generic servo loop (numpy, with
every servo-loop perturbation); the built-in controllers also describe their
compiled form (:meth:`Controller.kernel_form`), which the environment's compiled
kernel (:mod:`pdr_gym.servo`) runs instead.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from pdr_gym.params import RobotParams

__all__ = ["Controller", "KernelForm"]

Array = NDArray[np.float64]


class KernelForm(NamedTuple):
    """A controller's compiled form: what :func:`pdr_gym.servo.pack_constants` packs for the kernel.

    Attributes:
        law: the kernel's control law, a ``pdr_gym.servo.CTRL_*`` id.
        gains: the law's gains (at most :data:`pdr_gym.servo.N_GAINS`; layouts
            :data:`~pdr_gym.servo.FUZZY_GAINS`, :data:`~pdr_gym.servo.PD_GAINS`).
        tables: the law's tables in the kernel's format (fuzzy: the rule table (3, 5, 9) of
            :func:`~pdr_gym.servo.fuzzy_table`, then for the sampled centroid the samples
            (3, M, 6) of :func:`~pdr_gym.servo.fuzzy_sample_table`); empty for the others.
        model_params: the controller's model of the robot (PD, computed torque), or None.
    """

    law: int
    gains: Array
    tables: tuple[Array, ...] = ()
    model_params: RobotParams | None = None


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

    def kernel_form(self) -> KernelForm | None:
        """The compiled kernel's form of this controller, or None: it runs as Python (the generic servo loop).

        The built-in controllers return theirs for their exact class only: a subclass may change
        :meth:`compute`, which the kernel would not see.
        """
        return None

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
