"""Gymnasium environments of pdr-gym; importing :mod:`pdr_gym` registers ``PDR-Track-v0`` and ``PDR-Track-v1``.

The versions are one environment class with different defaults (:data:`ENV_VERSIONS`), as
Gymnasium versions an env whose returns change: ``PDR-Track-v0`` stays what it was
(reproducible for the same seed and actions); ``PDR-Track-v1`` is the task of the
ablation study (README, "Residual agents: what the reward and the task need").
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

#: The original task (paper reward scales, 10 N residual).
ENV_ID = "PDR-Track-v0"
#: The task the ablation study chose on validation (see :data:`ENV_VERSIONS`).
ENV_ID_V1 = "PDR-Track-v1"

#: Each registered id and the defaults it sets over :class:`~pdr_gym.envs.config.EnvConfig`'s (SI units).
ENV_VERSIONS: dict[str, dict[str, Any]] = {
    ENV_ID: {},
    ENV_ID_V1: {  # the arm v1a_log_500hz of configs/ablation/v1.yaml, the lowest validation IQM of the study
        "residual_scale": 30.0,       # N per action unit: the inverse-dynamics feedforward needs up to ~13 N (v0: 10)
        "action_cost": 0.0,           # v0: 0.01 mean(a^2); with 30 N it changed nothing measurable (arm v1a_ac)
        "cost_shape": "log",          # log(1 + mean(e^2) / error_scale^2): pays for every halving of the error
        "error_scale": 5e-5,          # m (0.05 mm; v0: 5 mm, quadratic)
        "control_freq": 500.0,        # Hz (v0: 100): the agent acts every 2 plant steps
    },
}


def resolve_env_kwargs(env_id: str, kwargs: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """``kwargs`` over the defaults of version ``env_id`` (:data:`ENV_VERSIONS`): what ``gym.make(env_id, **kwargs)`` builds.

    Raises:
        KeyError: ``env_id`` is not a PDR-Track version.
    """
    if env_id not in ENV_VERSIONS:
        raise KeyError(f"{env_id!r} is not a PDR-Track version; known: {sorted(ENV_VERSIONS)}")
    return {**ENV_VERSIONS[env_id], **dict(kwargs or {})}


def register_envs() -> None:
    """Register every version (single and native vector entry points); idempotent."""
    for env_id, defaults in ENV_VERSIONS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="pdr_gym.envs.pdr_track:PDRTrackEnv",
            vector_entry_point="pdr_gym.envs.pdr_track_vector:PDRTrackVectorEnv",
            disable_env_checker=False,
            kwargs=dict(defaults),
        )


register_envs()


def __getattr__(name: str):  # lazy: keep `import pdr_gym` light
    if name == "PDRTrackEnv":
        from pdr_gym.envs.pdr_track import PDRTrackEnv

        return PDRTrackEnv
    if name == "PDRTrackVectorEnv":
        from pdr_gym.envs.pdr_track_vector import PDRTrackVectorEnv

        return PDRTrackVectorEnv
    if name in ("TrackingCore", "STATUS_NAMES"):
        from pdr_gym.envs import core

        return getattr(core, name)
    if name == "render_robot":
        from pdr_gym.envs.rendering import render_robot

        return render_robot
    raise AttributeError(name)


__all__ = ["ENV_ID", "ENV_ID_V1", "ENV_VERSIONS", "resolve_env_kwargs", "register_envs", "PDRTrackEnv",
           "PDRTrackVectorEnv", "TrackingCore", "STATUS_NAMES", "render_robot"]
