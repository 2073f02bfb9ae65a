"""Closed-loop rollouts of a controller on the plant, without the Gymnasium layer.

:func:`rollout` is the reference servo loop: at every plant step (``1/sim_freq``
s) the controller sees the measured state and the reference, its force command
is held over the step, and the plant (rigid body, friction, saturation) is
integrated with RK4. Batched: pass a trajectory per robot or share one.
The environment runs the same loop; tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pdr_gym.controllers.base import Controller
from pdr_gym.dynamics import rk4_step, saturate, semi_implicit_euler_step
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams
from pdr_gym.trajectory import ViaPointTrajectory

__all__ = ["RolloutResult", "rollout", "tracking_metrics"]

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

    @property
    def error(self) -> Array:
        """Tracking error ``d_ref - d``, m."""
        return self.d_ref - self.d


def tracking_metrics(error: Array, force: Array, dt: float) -> dict[str, list[float] | float]:
    """Per-joint RMSE and max |error| (m), and control effort (N^2 s) of one rollout.

    ``error`` and ``force`` are (T, 3); effort is ``sum_t |Q_t|^2 dt`` per joint.
    """
    rmse = np.sqrt(np.mean(error**2, axis=0))
    return {
        "rmse": rmse.tolist(),
        "rmse_mean": float(np.mean(rmse)),
        "max_error": np.max(np.abs(error), axis=0).tolist(),
        "effort": (np.sum(force**2, axis=0) * dt).tolist(),
    }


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
        integrator: ``"rk4"`` or ``"euler"`` (semi-implicit).
        substeps: integrator steps per plant (controller) step.

    Returns:
        A :class:`RolloutResult` sampled at every plant step.
    """
    params = params or RobotParams()
    if not sim_freq > 0:
        raise ConfigError(f"sim_freq must be > 0 Hz, got {sim_freq}")
    dt = 1.0 / sim_freq
    T = int(round((trajectory.duration if duration is None else duration) * sim_freq))
    t = np.arange(T + 1) * dt
    ref, ref_v, ref_a = trajectory.evaluate(t)
    d = np.empty((T + 1, 3))
    v = np.empty((T + 1, 3))
    F = np.empty((T + 1, 3))
    d[0] = ref[0]
    v[0] = 0.0
    step_fn = {"rk4": rk4_step, "euler": semi_implicit_euler_step}.get(integrator)
    if step_fn is None:
        raise ConfigError(f"integrator must be 'rk4' or 'euler', got {integrator!r}")
    h = dt / substeps
    controller.reset()
    for k in range(T):
        Q = saturate(controller(d[k], v[k], ref[k], ref_v[k], ref_a[k]), params)
        F[k] = Q
        x, y = d[k], v[k]
        for _ in range(substeps):
            x, y = step_fn(x, y, Q, h, params)
        d[k + 1], v[k + 1] = x, y
    F[T] = F[T - 1] if T > 0 else 0.0
    return RolloutResult(t=t, d=d, d_dot=v, d_ref=ref, force=F)
