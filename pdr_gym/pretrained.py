"""Trained residual policies: load an SB3 model with its observation statistics as a batched policy.

``pdr_gym.pretrained.load()`` returns the residual PPO agent shipped with the
package (trained by ``pdr-train --algo ppo`` on random trajectories, on top of
the fuzzy baseline; see README "Results")::

    import gymnasium as gym, pdr_gym
    from pdr_gym.pretrained import load

    policy = load()
    env = gym.make("PDR-Track-v0", **policy.env_kwargs)
    obs, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(policy(obs))
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pdr_gym.errors import ConfigError

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["ResidualPolicy", "load", "load_model", "PRETRAINED_DIR", "DEFAULT_MODEL", "available", "companion_paths", "saved_algorithm",
           "STUDENT_FILE", "ESTIMATOR_FILE"]

#: A student's description and its estimator's weights, beside its teacher's ``model.zip`` (:mod:`pdr_gym.adaptation`).
STUDENT_FILE = "student.json"
ESTIMATOR_FILE = "estimator.pt"

#: Where the shipped models live (inside the installed package).
PRETRAINED_DIR = Path(__file__).resolve().parent / "assets" / "pretrained"


class ResidualPolicy:
    """A trained SB3 model as a deterministic policy ``obs -> action`` (batched or single).

    Applies the VecNormalize observation statistics the model was trained with.

    Attributes:
        model: the SB3 algorithm.
        env_kwargs: the ``PDR-Track-v0`` options it was trained with (trajectory excluded).
    """

    def __init__(self, model: Any, env_kwargs: dict[str, Any], obs_rms: Any | None = None,
                 clip_obs: float = 10.0, epsilon: float = 1e-8) -> None:
        self.model = model
        self.env_kwargs = env_kwargs
        self.obs_rms = obs_rms
        self.clip_obs = clip_obs
        self.epsilon = epsilon

    def __call__(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        obs = np.asarray(obs, dtype=np.float32)
        if self.obs_rms is not None:
            obs = np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                          -self.clip_obs, self.clip_obs).astype(np.float32)
        return np.asarray(self._predict(obs), dtype=np.float32)

    def _predict(self, obs: NDArray[np.float32]) -> NDArray[Any]:
        """``model.predict(obs, deterministic=True)``'s actions, computed as SB3 computes them, without its walk over
        every torch module to set eval mode at each call (``set_training_mode(False)``: 40 % of a small policy's
        call): eval mode is set here only when the policy or one of its parts (SB3's actor, critic) is not in it
        (after a training step). A model without an SB3 policy (anything with SB3's ``predict``) is asked as it is."""
        import torch as th
        from gymnasium import spaces

        found = getattr(self.model, "policy", None)
        if not isinstance(found, th.nn.Module) or not hasattr(found, "obs_to_tensor"):
            return self.model.predict(obs, deterministic=True)[0]
        policy: Any = found  # an SB3 BasePolicy
        if policy.training or any(m.training for m in policy.children()):  # SB3 switches the policy or its parts
            policy.set_training_mode(False)
        obs_tensor, vectorized = policy.obs_to_tensor(obs)
        with th.no_grad():
            actions = policy._predict(obs_tensor, deterministic=True)
        actions = actions.cpu().numpy().reshape((-1, *policy.action_space.shape))
        if isinstance(policy.action_space, spaces.Box):
            if policy.squash_output:
                actions = policy.unscale_action(actions)
            else:
                actions = np.clip(actions, policy.action_space.low, policy.action_space.high)
        return actions if vectorized else actions.squeeze(axis=0)


def companion_paths(model_path: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Where the VecNormalize statistics and the replay buffer of a saved model are (``pdr-train``'s names).

    * ``rl_model_<N>_steps.zip`` (a checkpoint) -> ``rl_model_vecnormalize_<N>_steps.pkl``,
      ``rl_model_replay_buffer_<N>_steps.pkl`` (SB3's CheckpointCallback names);
    * ``best_model.zip`` -> ``best_model_vecnormalize.pkl`` (no replay buffer);
    * any other ``<name>.zip`` (the final model) -> ``vecnormalize.pkl``, ``replay_buffer.pkl``.
    """
    import re

    p = Path(model_path)
    folder, stem = p.parent, p.name[:-4] if p.name.endswith(".zip") else p.name
    m = re.fullmatch(r"(.*)_(\d+)_steps", stem)
    if m:
        prefix, steps = m.groups()
        return folder / f"{prefix}_vecnormalize_{steps}_steps.pkl", folder / f"{prefix}_replay_buffer_{steps}_steps.pkl"
    if stem == "best_model":
        return folder / "best_model_vecnormalize.pkl", folder / "best_model_replay_buffer.pkl"
    return folder / "vecnormalize.pkl", folder / "replay_buffer.pkl"


def _stats_path(model_path: Path) -> Path:
    return companion_paths(model_path)[0]


#: Keys of an SB3 model file's ``data`` that only one of the supported algorithms saves.
_ALGO_MARKERS = (("td3", "policy_delay"), ("sac", "target_entropy"), ("ppo", "clip_range"))


def saved_algorithm(path: str | os.PathLike[str]) -> str | None:
    """The algorithm (``"ppo"``, ``"sac"``, ``"td3"``) that saved the SB3 ``.zip`` at ``path``, or ``None`` if unknown.

    Read from the file's own ``data`` record (no model is built), so a mismatch
    with ``--algo`` can be reported before anything is loaded.
    """
    import json
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data").decode("utf-8"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    for algo, key in _ALGO_MARKERS:
        if key in data:
            return algo
    return None


def load_model(path: str | os.PathLike[str], algo: str | None = None, device: str = "cpu") -> ResidualPolicy:
    """Load a model ``.zip`` written by ``pdr-train`` (``config.yml`` beside it names the algorithm).

    With ``student.json`` beside it (:mod:`pdr_gym.adaptation`), the model is a teacher trained with the privileged
    block ``obs_perturbation`` and the result is its student (a :class:`~pdr_gym.adaptation.StudentPolicy`, whose
    ``env_kwargs`` are the student's), the policy a servo can run.

    Raises:
        ConfigError: missing file, unknown algorithm, or a model made for other spaces.
    """
    import yaml
    from stable_baselines3 import PPO, SAC, TD3

    from pdr_gym.envs import ENV_ID, resolve_env_kwargs
    from pdr_gym.envs.config import EnvConfig
    from pdr_gym.envs.core import obs_names

    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"model file {str(p)!r} not found")
    conf: dict[str, Any] = {}
    for c in (p.parent / "config.yml", p.parent.parent / "config.yml"):
        if c.is_file():
            conf = yaml.safe_load(c.read_text()) or {}
            break
    algo = (algo or conf.get("algo") or saved_algorithm(p) or "").lower()
    algos: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
    if algo not in algos:
        raise ConfigError(f"cannot tell the algorithm of {str(p)!r}: give algo= one of {sorted(algos)}")
    try:
        model = algos[algo].load(str(p), device=device)
    except Exception as exc:  # not an SB3 file, or another algorithm's
        raise ConfigError(f"model {str(p)!r} could not be loaded as {algo.upper()}: {exc}") from None
    env_kwargs = {k: v for k, v in dict(conf.get("env_kwargs") or {}).items() if k not in ("trajectory", "trajectory_seeds")}
    env_kwargs = resolve_env_kwargs(conf.get("env") or ENV_ID, env_kwargs)
    obs_dim = len(obs_names(EnvConfig.from_kwargs(**env_kwargs)))
    if tuple(model.observation_space.shape or ()) != (obs_dim,) or tuple(model.action_space.shape or ()) != (3,):
        raise ConfigError(
            f"model {str(p)!r} was trained for observation shape {model.observation_space.shape} and action "
            f"shape {model.action_space.shape}; its task ({conf.get('env') or ENV_ID}) has ({obs_dim},) and (3,)"
        )
    obs_rms, clip_obs = None, 10.0
    stats = _stats_path(p)
    if stats.is_file():
        with stats.open("rb") as fh:
            vn = pickle.load(fh)
        obs_rms = vn.obs_rms if getattr(vn, "norm_obs", True) else None
        clip_obs = float(getattr(vn, "clip_obs", 10.0))
    policy = ResidualPolicy(model, env_kwargs, obs_rms, clip_obs)
    if (p.parent / STUDENT_FILE).is_file():  # a student beside its teacher (pdr_gym.adaptation): the deployable one
        from pdr_gym.adaptation import load_student

        return load_student(p.parent, policy)
    return policy


def available() -> list[str]:
    """Names of the shipped models."""
    if not PRETRAINED_DIR.is_dir():
        return []
    return sorted(d.name for d in PRETRAINED_DIR.iterdir() if (d / "model.zip").is_file())


#: The model :func:`load` gives without a name: residual PPO on PDR-Track-v1 (README, "Residual agents").
DEFAULT_MODEL = "ppo_residual_v1"


def load(name: str = DEFAULT_MODEL, device: str = "cpu") -> ResidualPolicy:
    """A shipped model by name (see :func:`available`; default :data:`DEFAULT_MODEL`)."""
    folder = PRETRAINED_DIR / name
    if not (folder / "model.zip").is_file():
        raise ConfigError(f"no pretrained model {name!r}; available: {available()}")
    return load_model(folder / "model.zip", device=device)
