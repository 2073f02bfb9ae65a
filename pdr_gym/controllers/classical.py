"""Classical joint-space baselines: PD with gravity compensation, and computed torque.

Both use a *model* of the robot (``model_params``, nominal by default), which
need not equal the plant's parameters: that is how model mismatch is studied.
Inputs and outputs follow :class:`~pdr_gym.controllers.base.Controller` (SI, N).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pdr_gym.config import check_keys, load_yaml
from pdr_gym.controllers.base import Controller, KernelForm
from pdr_gym.dynamics import friction_force, gravity_force, inverse_dynamics
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = ["PDController", "ComputedTorqueController"]

Array = NDArray[np.float64]


def _gain(value: ArrayLike, name: str) -> Array:
    what = f"{name} must be a finite number >= 0 (a scalar or one per joint), got {value!r}"
    try:
        raw = np.asarray(value)
        if raw.dtype.kind not in "iuf":  # strings, booleans, None, mixed lists
            raise TypeError
        g = np.broadcast_to(raw.astype(np.float64), (3,)).copy()
    except (TypeError, ValueError):
        raise ConfigError(what) from None
    if not np.all(np.isfinite(g) & (g >= 0.0)):
        raise ConfigError(what)
    return g


def _scaled(kp: Array, kd: Array, bandwidth: ArrayLike | None) -> tuple[Array, Array]:
    """Gains ``kp s^2``, ``kd s`` of a feedback bandwidth scaled by ``s`` (``kp``, ``kd`` as they are for None)."""
    if bandwidth is None:
        return kp, kd
    g = np.asarray(bandwidth, dtype=np.float64)
    return kp * g * g, kd * g


#: The longest ``reference_delay`` a PD or computed-torque law takes (s).
MAX_REFERENCE_DELAY = 1.0


#: ``reference_delay="measured"``: the measurement's own age (its timestamp), the servo's measurement delay.
MEASURED = "measured"


def _delay(value: Any, name: str) -> float | str:
    if isinstance(value, str) and value == MEASURED:
        return MEASURED
    if (isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating))
            or not np.isfinite(value) or not 0.0 <= float(value) <= MAX_REFERENCE_DELAY):
        raise ConfigError(f"{name} must be a number of seconds in [0, {MAX_REFERENCE_DELAY:g}] (how long ago the reference "
                          f"the feedback compares the measurement with is; 0: now) or {MEASURED!r} (the measurement's "
                          f"age, from its timestamp), got {value!r}")
    return float(value)


def _packed_delay(value: float | str) -> float:
    """The kernel's ``reference_delay``: seconds, or -1 for ``"measured"``."""
    return -1.0 if value == MEASURED else float(value)


def _flag(value: Any, name: str) -> bool:
    if isinstance(value, (bool, np.bool_)) or (isinstance(value, (int, np.integer)) and value in (0, 1)):
        return bool(value)
    raise ConfigError(f"{name} must be true or false, got {value!r}")


class _YamlMixin:
    _keys: tuple[str, ...] = ()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], model_params: RobotParams | None = None):  # type: ignore[no-untyped-def]
        check_keys(data.keys(), cls._keys, cls.__name__)
        return cls(model_params=model_params, **dict(data))  # type: ignore[call-arg]

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str], model_params: RobotParams | None = None):  # type: ignore[no-untyped-def]
        return cls.from_dict(load_yaml(path), model_params)


class PDController(_YamlMixin, Controller):
    """PD control with model gravity compensation.

    ``Q = Kp (d_ref - d) + Kd (d_ref_dot - d_dot) + G(d)``, with ``G`` the static
    holding force of the model (:func:`~pdr_gym.dynamics.gravity_force`), N.

    Args:
        kp: proportional gain (N/m), scalar or per joint.
        kd: derivative gain (N s/m), scalar or per joint.
        gravity_compensation: add ``G(d)``.
        reference_delay: s, in [0, 1]. The env's servo loop feeds the feedback the reference this long ago,
            ``d_ref(t - h)`` and its rate (a measurement delayed by ``h`` compared with the reference as delayed;
            before the episode the reference rests at its start); 0, the default: the reference now;
            ``"measured"``: ``h`` is the measurement's age (its timestamp: the servo's measurement delay of
            this episode). Applied by the env (compiled kernel and generic loop alike), not by
            :meth:`compute`, which takes the reference it is given.
        model_params: the controller's model of the robot (default: nominal).
    """

    name = "pd"
    _keys = ("kp", "kd", "gravity_compensation", "reference_delay")

    def __init__(
        self,
        kp: ArrayLike = 2500.0,
        kd: ArrayLike = 50.0,
        gravity_compensation: bool = True,
        model_params: RobotParams | None = None,
        reference_delay: float | str = 0.0,
    ) -> None:
        self.kp = _gain(kp, "PDController.kp")
        self.kd = _gain(kd, "PDController.kd")
        self.gravity_compensation = _flag(gravity_compensation, "PDController.gravity_compensation")
        self.reference_delay = _delay(reference_delay, "PDController.reference_delay")
        self.model_params = model_params or RobotParams()

    def compute(self, d: Array, d_dot: Array, d_ref: Array, d_ref_dot: Array, d_ref_ddot: Array,
                bandwidth: ArrayLike | None = None) -> Array:
        """``bandwidth``: a scale ``s`` of each joint's feedback bandwidth (gains ``kp s^2``, ``kd s``), shaped
        like ``d``; None: ``s = 1`` (the env's ``action_mode="bandwidth"``)."""
        kp, kd = _scaled(self.kp, self.kd, bandwidth)
        Q = kp * (d_ref - d) + kd * (d_ref_dot - d_dot)
        if self.gravity_compensation:
            Q = Q + gravity_force(d, self.model_params)
        return Q

    def kernel_form(self) -> KernelForm | None:
        """The kernel's PD law (``CTRL_PD``): gains ``kp, kd, gravity_compensation``, the model's parameters."""
        if type(self) is not PDController:  # a subclass may change compute()
            return None
        from pdr_gym import servo

        gains = servo.PD_GAINS.pack(kp=self.kp, kd=self.kd, compensation=float(self.gravity_compensation),
                                    reference_delay=_packed_delay(self.reference_delay))
        return KernelForm(servo.CTRL_PD, gains, (), self.model_params)

    def __repr__(self) -> str:
        extra = f", reference_delay={self.reference_delay!r}" if self.reference_delay else ""
        return f"PDController(kp={self.kp.tolist()}, kd={self.kd.tolist()}{extra})"


class ComputedTorqueController(_YamlMixin, Controller):
    """Computed-torque control: the model's inverse dynamics with PD feedback.

    ``Q = ID(d, d_dot, d_ref_ddot + Kp e + Kd e_dot) - F_model(d_dot)`` with
    ``e = d_ref - d``: the rigid-body inverse dynamics
    (:func:`~pdr_gym.dynamics.inverse_dynamics`) plus, if
    ``friction_compensation``, the model's carriage friction. With an exact model
    the closed loop is ``e_ddot + Kd e_dot + Kp e = 0`` per joint (until the
    actuators saturate): the model-based reference for how small the tracking
    error can be.

    Args:
        kp: stiffness of the error dynamics (1/s^2), scalar or per joint.
        kd: damping of the error dynamics (1/s), scalar or per joint.
        friction_compensation: cancel the model's friction.
        reference_delay: s, in [0, 1]. The env's servo loop feeds the feedback the reference this long ago,
            ``e = d_ref(t - h) - d`` and its rate, the feedforward ``d_ref_ddot(t)`` unchanged: under a
            measurement delay ``h`` the feedback then compares like with like (before the episode the
            reference rests at its start); 0, the default: the reference now; ``"measured"``: ``h`` is the
            measurement's age (its timestamp: the servo's measurement delay of this episode, which a real
            servo bus reports). Applied by the env (compiled kernel and generic loop alike), not by
            :meth:`compute`, which takes the reference it is given.
        model_params: the controller's model of the robot (default: nominal).
    """

    name = "computed_torque"
    _keys = ("kp", "kd", "friction_compensation", "reference_delay")

    def __init__(
        self,
        kp: ArrayLike = 900.0,
        kd: ArrayLike = 60.0,
        friction_compensation: bool = True,
        model_params: RobotParams | None = None,
        reference_delay: float | str = 0.0,
    ) -> None:
        self.kp = _gain(kp, "ComputedTorqueController.kp")
        self.kd = _gain(kd, "ComputedTorqueController.kd")
        self.friction_compensation = _flag(friction_compensation, "ComputedTorqueController.friction_compensation")
        self.reference_delay = _delay(reference_delay, "ComputedTorqueController.reference_delay")
        self.model_params = model_params or RobotParams()

    def compute(self, d: Array, d_dot: Array, d_ref: Array, d_ref_dot: Array, d_ref_ddot: Array,
                bandwidth: ArrayLike | None = None) -> Array:
        """``bandwidth``: a scale ``s`` of each joint's feedback bandwidth (gains ``kp s^2``, ``kd s``: the error
        dynamics' natural frequency times ``s``, its damping ratio kept), shaped like ``d``; None: ``s = 1``
        (the env's ``action_mode="bandwidth"``)."""
        kp, kd = _scaled(self.kp, self.kd, bandwidth)
        a_cmd = d_ref_ddot + kp * (d_ref - d) + kd * (d_ref_dot - d_dot)
        Q = inverse_dynamics(d, d_dot, a_cmd, self.model_params)
        if self.friction_compensation:
            Q = Q - friction_force(d_dot, self.model_params)
        return Q

    def kernel_form(self) -> KernelForm | None:
        """The kernel's computed-torque law (``CTRL_CT``): gains ``kp, kd, friction_compensation``, the model's parameters."""
        if type(self) is not ComputedTorqueController:  # a subclass may change compute()
            return None
        from pdr_gym import servo

        gains = servo.PD_GAINS.pack(kp=self.kp, kd=self.kd, compensation=float(self.friction_compensation),
                                    reference_delay=_packed_delay(self.reference_delay))
        return KernelForm(servo.CTRL_CT, gains, (), self.model_params)

    def __repr__(self) -> str:
        extra = f", reference_delay={self.reference_delay!r}" if self.reference_delay else ""
        return f"ComputedTorqueController(kp={self.kp.tolist()}, kd={self.kd.tolist()}{extra})"
