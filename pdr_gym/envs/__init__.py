"""Gymnasium environments of pdr-gym; importing :mod:`pdr_gym` registers ``PDR-Track-v0``."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "PDR-Track-v0"


def register_envs() -> None:
    """Register ``PDR-Track-v0`` (single and native vector entry points); idempotent."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="pdr_gym.envs.pdr_track:PDRTrackEnv",
        vector_entry_point="pdr_gym.envs.pdr_track_vector:PDRTrackVectorEnv",
        disable_env_checker=False,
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


__all__ = ["ENV_ID", "register_envs", "PDRTrackEnv", "PDRTrackVectorEnv", "TrackingCore", "STATUS_NAMES", "render_robot"]
