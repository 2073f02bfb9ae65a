"""The native vector environment of ``PDR-Track-v0``: N robots in one batched computation."""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.utils import seeding
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from pdr_gym.envs.buffers import aligned_copy
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import OBS_CLIP, TrackingCore
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = ["PDRTrackVectorEnv"]


class PDRTrackVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`PDRTrackEnv` stepped by one compiled kernel call.

    Registered as the ``vector_entry_point`` of ``PDR-Track-v0``, so
    ``gym.make_vec("PDR-Track-v0", num_envs=N)`` returns it (with
    ``vectorization_mode=None`` or ``"vector_entry_point"``). Same spaces, reward
    and options as the single environment. Autoreset is Gymnasium's default
    **next-step** mode (``metadata["autoreset_mode"]``): the step after an
    episode ends resets that robot, ignores its action and returns its first
    observation with reward 0.

    Seeding: ``reset(seed=s)`` seeds robot ``i`` with ``s + i``, exactly as
    ``SyncVectorEnv`` seeds its sub-environments, so robot ``i`` reproduces a
    single ``PDRTrackEnv`` reset with seed ``s + i`` step for step, with every
    option: each robot draws all its randomness (trajectory, randomised
    parameters, pushes, observation and servo-loop noise) from its own generator,
    in the single env's order.

    ``info`` holds arrays of shape ``(num_envs, ...)`` for every key of the single
    environment's info (``termination_reason`` as an array of strings), each with
    its ``_key`` mask, as Gymnasium's vector envs do.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "render_fps": 100,  # the default control_freq; each instance has its own (one frame per step)
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(self, num_envs: int = 1, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        kwargs.pop("max_episode_steps", None)  # make_vec may pass the spec's; episodes end with the trajectory
        self.config = EnvConfig.from_kwargs(**kwargs)
        self.core = TrackingCore(num_envs, self.config)
        # one frame (robot 0) per step: videos play in real time at the agent's rate
        self.metadata = {**type(self).metadata, "render_fps": self.config.render_fps}
        self.num_envs = self.core.n
        self.render_mode = render_mode
        self.single_action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.single_observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.core.obs.shape[1],), np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator] = []
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        self._all = np.arange(self.num_envs)
        self._mask = np.ones(self.num_envs, dtype=bool)
        self._no_reasons = np.full(self.num_envs, "", dtype=object)  # copied for each step's termination_reason
        self._mask_keys: tuple[str, ...] | None = None  # "_" + each info key (Gymnasium's masks), made on first use
        self._renderer: Any = None  # a RobotRenderer, made on the first render()
        self._trail: list[NDArray[np.float64]] = []  # robot 0's recent platform positions (drawn)
        self._reset_called = False

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):  # type: ignore[override]
        super().reset(seed=None)
        if seed is None:
            seeds: list[int | None] = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ConfigError(f"reset(seed=list) needs {self.num_envs} seeds, got {len(seeds)}")
        # the same generator a single env gets from gymnasium.utils.seeding.np_random(seed)
        self._rngs = [seeding.np_random(s)[0] for s in seeds]
        if seed is not None:
            self.core.rewind_trajectory_seeds()
        self.core.reset_envs(self._all, self._rngs, options)
        self._prev_done[:] = False
        self._reset_called = True
        info = self._info(np.zeros(self.num_envs, dtype=bool))
        return aligned_copy(self.core.obs), info

    def step(self, actions: Any):  # type: ignore[override]
        if not self._reset_called:
            raise RuntimeError("PDRTrackVectorEnv: call reset() before step()")
        a = self.core.coerce_actions(actions)  # the kernel checks they are finite, and clips
        prev = self._prev_done
        # numpy's small-array calls, picked for their cost at small N (count_nonzero, nonzero: a fraction of any(),
        # flatnonzero); the same values
        resetting = np.count_nonzero(prev) > 0
        # the step's info block, written by the kernel as it steps (the entries of the robots that reset now: after)
        block = self.core.new_info_block()
        reward, term, trunc = self.core.step(a, ~prev, self._rngs, info_out=block)
        done_now = term | trunc
        idx_reset = None
        if resetting:
            idx_reset = prev.nonzero()[0]
            self.core.reset_envs(idx_reset, self._rngs, None)
            reward[idx_reset] = 0.0
        self._prev_done = done_now
        info = self._info(term, block, idx_reset)
        return aligned_copy(self.core.obs), reward.astype(np.float64, copy=False), term, trunc, info

    def _info(self, terminated: NDArray[np.bool_], block: NDArray[np.float64] | None = None,
              stale: NDArray[np.integer] | None = None) -> dict[str, Any]:
        info = self.core.info_arrays(block=block, stale=stale)
        reasons = self._no_reasons.copy()
        if np.count_nonzero(terminated):
            for i in terminated.nonzero()[0]:
                reasons[i] = self.core.termination_reason(int(i))
        info["termination_reason"] = reasons
        if self._mask_keys is None:
            self._mask_keys = tuple("_" + k for k in info)
        for key in self._mask_keys:
            info[key] = self._mask
        return info

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]  # one frame (robot 0), not a tuple per env
        """An RGB frame of robot 0."""
        if self.render_mode is None:
            gym.logger.warn("PDRTrackVectorEnv.render() called without render_mode")
            return None
        from pdr_gym.envs.rendering import RobotRenderer, render_robot

        if self._renderer is None:
            self._renderer = RobotRenderer(cast(RobotParams, self.config.params))
        return render_robot(self._renderer, self.core, 0, self._trail)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # a drawing helper (matplotlib), made again on demand, with a new trail
        state["_trail"] = []
        return state

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
