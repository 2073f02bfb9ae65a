"""Closed-loop rollouts of a controller on the plant, without the Gymnasium layer.

:func:`rollout` runs the numpy reference servo loop, the generic path of
:class:`~pdr_gym.envs.core.TrackingCore` (``generic=True``: the numpy model and the
controller's ``compute``, never the compiled kernel), one plant step per agent step,
and records every plant step: at each one the controller sees the measured state and
the reference, its force command is held over the step, and the plant (rigid body,
friction, saturation) is integrated with RK4. The environment's compiled kernel is
tested against it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pdr_gym.controllers.base import Controller
from pdr_gym.dynamics import INTEGRATORS
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams
from pdr_gym.trajectory import ViaPointTrajectory

__all__ = ["RolloutResult", "rollout"]

Array = NDArray[np.float64]


@dataclass
class RolloutResult:
    """Time histories of a rollout, SI units; arrays are (T + 1, 3) (time first)."""

    t: Array  #: time (T+1,), s
    d: Array  #: carriage positions, m
    d_dot: Array  #: carriage velocities, m/s
    d_ref: Array  #: reference positions, m
    force: Array  #: applied (saturated) force held over each step, N; last row repeats
    P: Array | None = None  #: platform positions, m (filled on request)
    termination: str = ""  #: why the loop stopped early ("" if it ran to the end; then the state repeats, frozen)

    @property
    def error(self) -> Array:
        """Tracking error ``d_ref - d``, m."""
        return self.d_ref - self.d


def rollout(
    controller: Controller,
    trajectory: ViaPointTrajectory,
    params: RobotParams | None = None,
    sim_freq: float = 1000.0,
    duration: float | None = None,
    integrator: str = "rk4",
    substeps: int = 1,
) -> RolloutResult:
    """Run ``controller`` on the plant along ``trajectory`` from rest at its first via point.

    Args:
        controller: the tracking law (force command, N).
        trajectory: joint-space reference.
        params: plant parameters (default: the paper's robot).
        sim_freq: plant and controller rate (Hz).
        duration: simulated time (s), default the trajectory's duration.
        integrator: ``"rk4"``, ``"euler"`` (semi-implicit) or ``"const_accel"`` (:data:`pdr_gym.dynamics.INTEGRATORS`).
        substeps: integrator steps per plant (controller) step.

    Returns:
        A :class:`RolloutResult` sampled at every plant step. The loop checks the state as the
        environment does (travel limits, assembly; ``min_elevation = 0``): a robot that fails
        stops there, frozen, and ``termination`` says why.
    """
    from pdr_gym.envs.config import EnvConfig
    from pdr_gym.envs.core import TrackingCore

    params = params or RobotParams()
    if not sim_freq > 0:
        raise ConfigError(f"sim_freq must be > 0 Hz, got {sim_freq}")
    if integrator not in INTEGRATORS:
        raise ConfigError(f"integrator must be one of {tuple(INTEGRATORS)}, got {integrator!r}")
    T = int(round((trajectory.duration if duration is None else duration) * sim_freq))
    cfg = EnvConfig(params=params, baseline=controller, sim_freq=sim_freq, control_freq=sim_freq, integrator=integrator,
                    integrator_substeps=substeps, min_elevation=0.0)
    core = TrackingCore(1, cfg, generic=True)
    controller.reset()
    core.reset_envs([0], [np.random.default_rng(0)], None, trajectory=trajectory)
    t = np.empty(T + 1)
    d = np.empty((T + 1, 3))
    v = np.empty((T + 1, 3))
    ref = np.empty((T + 1, 3))
    F = np.empty((T + 1, 3))
    t[0], d[0], v[0], ref[0] = core.t[0], core.d[0], core.v[0], core.reference()[0][0]
    zero, one = np.zeros((1, 3)), np.ones(1, dtype=bool)
    reason = ""
    for k in range(T):
        core.advance(zero, one)
        F[k] = core.applied[0]
        t[k + 1], d[k + 1], v[k + 1], ref[k + 1] = core.t[0], core.d[0], core.v[0], core.reference()[0][0]
        reason = core.termination_reason(0)
        if reason:  # frozen from here on
            t[k + 2:], d[k + 2:], v[k + 2:], ref[k + 2:], F[k + 1:] = t[k + 1], d[k + 1], v[k + 1], ref[k + 1], F[k]
            break
    else:
        F[T] = F[T - 1] if T > 0 else 0.0
    return RolloutResult(t=t, d=d, d_dot=v, d_ref=ref, force=F, termination=reason)
