"""A Stable-Baselines3 ``VecEnv`` over the batched core, so SB3 trains on N robots in one kernel call.

SB3 resets a finished sub-environment in the same step (its terminal
observation goes to ``infos[i]["terminal_observation"]`` and
``infos[i]["TimeLimit.truncated"]`` says whether it was a time-out); this
adapter does exactly that on :class:`~pdr_gym.envs.core.TrackingCore`, without
a Python loop over the robots except for the few that finish.

    >>> from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv
    >>> venv = PDRTrackSB3VecEnv(num_envs=8, trajectory="random")
    >>> from stable_baselines3 import PPO
    >>> model = PPO("MlpPolicy", venv)  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from pdr_gym.envs.buffers import aligned_copy
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import OBS_CLIP, TrackingCore
from pdr_gym.params import RobotParams

__all__ = ["PDRTrackSB3VecEnv"]


class PDRTrackSB3VecEnv(VecEnv):
    """``num_envs`` robots of ``PDR-Track-v0`` as an SB3 ``VecEnv`` (same-step autoreset).

    Args:
        num_envs: number of robots.
        seed: base seed; robot ``i`` gets ``seed + i`` (as SB3's ``make_vec_env``), so it reproduces a
            single ``PDR-Track-v0`` reset with seed ``seed + i`` step for step, with every option.
        **kwargs: the options of ``PDR-Track-v0``.
    """

    def __init__(self, num_envs: int = 1, seed: int | None = None, **kwargs: Any) -> None:
        seed = int(seed) if isinstance(seed, np.integer) else seed
        self.config = EnvConfig.from_kwargs(**kwargs)
        self.core = TrackingCore(num_envs, self.config)
        obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.core.obs.shape[1],), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        super().__init__(self.core.n, obs_space, act_space)
        # one frame per step (get_images); SB3 annotates metadata by inference as dict[str, list[str]]
        self.metadata["render_fps"] = self.config.render_fps  # type: ignore[assignment]
        self._seed = seed
        self._rngs = [seeding.np_random(None if seed is None else seed + i)[0] for i in range(self.num_envs)]
        self._actions: NDArray[np.floating] = np.zeros((self.num_envs, 3))
        self._all = np.arange(self.num_envs)
        self._stepping = np.ones(self.num_envs, dtype=bool)
        self.render_mode = None

    def reset(self):  # type: ignore[override]
        if self._seed is not None:
            self._rngs = [seeding.np_random(self._seed + i)[0] for i in range(self.num_envs)]
            self.core.rewind_trajectory_seeds()
            self._seed = None  # as SB3: the seed applies to the next reset only
        self.core.reset_envs(self._all, self._rngs, None)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return aligned_copy(self.core.obs)

    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions)
        if a.ndim == 1 and a.size == 3 * self.num_envs:
            a = a.reshape(self.num_envs, 3)
        self._actions = self.core.coerce_actions(a)  # the kernel checks they are finite, and clips

    def step_wait(self) -> VecEnvStepReturn:
        reward, term, trunc = self.core.step(self._actions, self._stepping, self._rngs)
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        done_idx = np.flatnonzero(dones)
        if len(done_idx):
            for i in done_idx:
                infos[i]["terminal_observation"] = self.core.obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos[i]["termination_reason"] = self.core.termination_reason(i) if term[i] else ""
            self.core.reset_envs(done_idx, self._rngs, None)
        return aligned_copy(self.core.obs), reward.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def seed(self, seed: int | None = None) -> Sequence[None | int]:  # type: ignore[override]
        seed = int(seed) if isinstance(seed, np.integer) else seed
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    # ------------------------------------------------------------------ attribute plumbing
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._indices(indices)]
        value = getattr(self.config, attr_name, None) if hasattr(self.config, attr_name) else getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any) -> list[Any]:
        raise AttributeError(f"PDRTrackSB3VecEnv has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        from pdr_gym.envs.rendering import RobotRenderer, render_robot

        with RobotRenderer(cast(RobotParams, self.config.params)) as renderer:
            frame = render_robot(renderer, self.core, 0)
        return [frame] + [None] * (self.num_envs - 1)
