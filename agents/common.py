"""Shared pieces of the agent scripts: hyperparameter files, environments, the files of a run.

The conventions are rl-baselines3-zoo's, so a zoo user feels at home:

* a hyperparameter file is YAML whose top-level keys are environment ids; under
  each, the algorithm's constructor arguments (``learning_rate``, ``batch_size``,
  ...) plus the zoo's own keys (:data:`ZOO_KEYS`: ``n_timesteps``, ``policy``,
  ``n_envs``, ``normalize``, ``env_kwargs``, ``noise_type``, ``noise_std``);
  ``policy_kwargs`` (and a dict-valued ``normalize``) may be a Python
  expression string such as ``"dict(net_arch=[64, 64])"``;
* ``learning_rate`` / ``clip_range`` may be ``"lin_<value>"`` for a schedule
  decaying linearly to 0;
* a run lives in ``<log-folder>/<algo>/<env>_<k>`` (``k`` = 1, 2, ...).

Every mistake in a hyperparameter file or an ``--env-kwargs`` value raises
:class:`pdr_gym.errors.ConfigError` naming the key, the value and the file.
"""

from __future__ import annotations

import argparse

import inspect
import os
import platform
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import yaml
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

import pdr_gym  # noqa: F401  (registers PDR-Track-v0)
from pdr_gym.config import check_keys, load_yaml, to_yaml_safe  # noqa: F401  (to_yaml_safe: re-exported, its old home)
from pdr_gym.envs import ENV_VERSIONS, resolve_env_kwargs
from pdr_gym.envs.core import validation_seeds
from pdr_gym.errors import ConfigError
from pdr_gym.pretrained import companion_paths

__all__ = [
    "ALGOS",
    "OFF_POLICY",
    "ZOO_KEYS",
    "parse_env_kwargs",
    "python_expr",
    "algo_param_names",
    "load_hyperparams",
    "resolve_hyperparams",
    "make_vec_env",
    "make_eval_env",
    "companion_paths",
    "new_run_dir",
    "package_versions",
    "to_yaml_safe",
]

ALGOS: dict[str, type[BaseAlgorithm]] = {"ppo": PPO, "sac": SAC, "td3": TD3}
OFF_POLICY = frozenset({"sac", "td3"})

#: Keys of a hyperparameter file that are not constructor arguments of the algorithm.
ZOO_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "noise_type", "noise_std")

#: Constructor arguments set by the command line, never by the file.
_CLI_ONLY = ("self", "policy", "env", "tensorboard_log", "verbose", "seed", "device", "_init_setup_model", "action_noise")


# --------------------------------------------------------------------------- values
def _yaml_value(text: str) -> Any:
    """A command-line value: YAML (``5.0``, ``'random'``, ``[1, 2]``, ``{m_MP: 0.3}``), ``None`` -> None."""
    if text.strip() == "None":  # the zoo's Python spelling
        return None
    value = yaml.safe_load(text)
    if isinstance(value, Mapping):
        return {k: (None if v == "None" else v) for k, v in value.items()}
    return value


def parse_env_kwargs(items: list[str]) -> dict[str, Any]:
    """``--env-kwargs`` values: zoo ``key:value`` pairs, or one YAML/JSON mapping string.

    >>> parse_env_kwargs(["trajectory:'random'", "baseline:None", "residual_scale:5"])
    {'trajectory': 'random', 'baseline': None, 'residual_scale': 5}
    >>> parse_env_kwargs(['{"n_via_points": 1}'])
    {'n_via_points': 1}

    Raises ``ValueError`` with the offending item (argparse turns it into a usage error).
    """
    out: dict[str, Any] = {}
    for item in items:
        try:
            if item.lstrip().startswith("{"):
                value = _yaml_value(item)
                if not isinstance(value, Mapping):
                    raise ValueError(f"{item!r} is not a mapping")
                out.update(value)
                continue
            key, sep, text = item.partition(":")
            key = key.strip()
            if not sep or not key:
                raise ValueError(f"expected key:value (e.g. residual_scale:5.0) or a YAML mapping, got {item!r}")
            out[key] = _yaml_value(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"cannot parse {item!r} as YAML: {exc}") from None
    return out


class StoreEnvKwargs(argparse.Action):
    """argparse action: ``--env-kwargs key:value ...`` or ``--env-kwargs '{key: value}'`` -> dict (values are YAML)."""

    def __call__(self, parser, namespace, values, option_string=None):  # type: ignore[no-untyped-def]
        try:
            setattr(namespace, self.dest, parse_env_kwargs(list(values)))
        except ValueError as exc:
            parser.error(f"argument {option_string}: {exc}")


def python_expr(value: Any, key: str, where: str) -> Any:
    """Evaluate a zoo-style expression string (``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``).

    Only ``dict``, ``list``, ``tuple``, ``nn`` (``torch.nn``) and ``th`` are in scope.
    Non-strings are returned as they are.
    """
    if not isinstance(value, str):
        return value
    scope = {"__builtins__": {}, "dict": dict, "list": list, "tuple": tuple, "nn": th.nn, "th": th,
             "True": True, "False": False, "None": None}
    try:
        return eval(value, scope)  # noqa: S307 - a local, user-written config file, as in the zoo
    except Exception as exc:  # noqa: BLE001 - any mistake in the expression is a config error
        raise ConfigError(f"{where}: {key}={value!r} is not a valid expression ({type(exc).__name__}: {exc})") from None


def _linear(initial: float):
    """Zoo's ``lin_<x>``: ``x * progress_remaining``."""
    from stable_baselines3.common.utils import LinearSchedule

    return LinearSchedule(start=float(initial), end=0.0, end_fraction=1.0)


def _schedule(value: Any, key: str, where: str) -> Any:
    if isinstance(value, str):
        m = re.fullmatch(r"lin_([-+0-9.eE]+)", value.strip())
        if not m:
            raise ConfigError(f"{where}: {key} must be a number or 'lin_<number>', got {value!r}")
        try:
            return _linear(float(m.group(1)))
        except ValueError:
            raise ConfigError(f"{where}: {key} must be a number or 'lin_<number>', got {value!r}") from None
    return value


# --------------------------------------------------------------------------- hyperparameters
def algo_param_names(algo: str) -> tuple[str, ...]:
    """Constructor arguments of ``algo`` that a hyperparameter file may set."""
    sig = inspect.signature(ALGOS[algo].__init__)
    return tuple(p for p in sig.parameters if p not in _CLI_ONLY)


def algo_defaults(algo: str) -> dict[str, Any]:
    """SB3's default of each settable constructor argument (recorded in ``config.yml``)."""
    sig = inspect.signature(ALGOS[algo].__init__)
    return {p.name: p.default for p in sig.parameters.values()
            if p.name not in _CLI_ONLY and p.default is not inspect.Parameter.empty}


def load_hyperparams(conf_file: str | os.PathLike[str], env_id: str, algo: str) -> dict[str, Any]:
    """The ``env_id`` section of a zoo hyperparameter file, keys checked against ``algo``."""
    data = load_yaml(conf_file)
    if env_id not in data:
        raise ConfigError(
            f"hyperparameter file {str(conf_file)!r} has no section for env {env_id!r} "
            f"(its top-level keys are: {', '.join(map(str, data)) or 'none'})"
        )
    hp = data[env_id] or {}
    if not isinstance(hp, Mapping):
        raise ConfigError(f"hyperparameter file {str(conf_file)!r}: section {env_id!r} must be a mapping, got {hp!r}")
    check_keys(hp.keys(), (*ZOO_KEYS, *algo_param_names(algo)), f"{algo} hyperparameters in {str(conf_file)!r} [{env_id}]")
    return dict(hp)


def resolve_hyperparams(hp: Mapping[str, Any], algo: str, where: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split a hyperparameter section into (constructor kwargs ready for SB3, normalize kwargs or None).

    ``policy_kwargs`` are evaluated, schedules built, ``train_freq`` lists made tuples,
    ``noise_type``/``noise_std`` turned into an action-noise object. The zoo keys
    ``n_timesteps``, ``n_envs``, ``env_kwargs`` are not in the result.
    """
    kw = {k: v for k, v in hp.items() if k not in ("n_timesteps", "n_envs", "env_kwargs", "normalize", "noise_type", "noise_std")}
    kw.setdefault("policy", "MlpPolicy")
    if "policy_kwargs" in kw:
        pk = python_expr(kw["policy_kwargs"], "policy_kwargs", where)
        if pk is not None and not isinstance(pk, Mapping):
            raise ConfigError(f"{where}: policy_kwargs must be a dict, got {pk!r}")
        kw["policy_kwargs"] = dict(pk) if pk is not None else None
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in kw:
            kw[key] = _schedule(kw[key], key, where)
    if isinstance(kw.get("train_freq"), list):
        kw["train_freq"] = tuple(kw["train_freq"])

    noise_type = hp.get("noise_type")
    if noise_type is not None:
        if algo not in OFF_POLICY:
            raise ConfigError(f"{where}: noise_type is for off-policy algorithms (sac, td3), not {algo}")
        std = hp.get("noise_std", 0.1)
        if noise_type == "normal":
            kw["action_noise"] = NormalActionNoise(np.zeros(3), float(std) * np.ones(3))
        elif noise_type == "ornstein-uhlenbeck":
            kw["action_noise"] = OrnsteinUhlenbeckActionNoise(np.zeros(3), float(std) * np.ones(3))
        else:
            raise ConfigError(f"{where}: noise_type must be 'normal' or 'ornstein-uhlenbeck', got {noise_type!r}")
    elif "noise_std" in hp:
        raise ConfigError(f"{where}: noise_std given without noise_type")

    normalize = python_expr(hp.get("normalize", False), "normalize", where)
    if isinstance(normalize, bool):
        norm_kwargs: dict[str, Any] | None = {} if normalize else None
    elif isinstance(normalize, Mapping):
        norm_kwargs = dict(normalize)
        allowed = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs_keys")
        check_keys(norm_kwargs, allowed, f"{where}: normalize")
    else:
        raise ConfigError(f"{where}: normalize must be true/false or a dict of VecNormalize arguments, got {normalize!r}")
    if norm_kwargs is not None and "gamma" in kw:
        norm_kwargs.setdefault("gamma", kw["gamma"])  # as the zoo: returns normalised with the agent's gamma
    return kw, norm_kwargs


# --------------------------------------------------------------------------- environments
def make_vec_env(env_id: str, n_envs: int, seed: int | None, env_kwargs: Mapping[str, Any]) -> VecEnv:
    """The training VecEnv (not yet monitored/normalised).

    ``PDR-Track-v0`` uses :class:`~pdr_gym.envs.sb3.PDRTrackSB3VecEnv` (all robots
    in one compiled call); any other Gymnasium id a ``DummyVecEnv`` of ``gym.make``.
    Bad keyword arguments raise the environment's :class:`ConfigError`.
    """
    if env_id in ENV_VERSIONS:
        from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

        return PDRTrackSB3VecEnv(num_envs=n_envs, seed=seed, **resolve_env_kwargs(env_id, env_kwargs))

    def factory(i: int):
        def _make():
            env = gym.make(env_id, **env_kwargs)
            env.reset(seed=None if seed is None else seed + i)
            return env
        return _make

    venv = DummyVecEnv([factory(i) for i in range(n_envs)])
    venv.seed(seed)
    return venv


def make_eval_env(env_id: str, seed: int | None, env_kwargs: Mapping[str, Any], n_eval_episodes: int) -> VecEnv:
    """An evaluation VecEnv (not yet monitored/normalised) on the validation random trajectories.

    (``pdr-train`` evaluates ``PDR-Track-v0`` with
    :class:`pdr_gym.agents.callbacks.ValidationCallback` instead.)
    For ``PDR-Track-v0``: ``n_eval_episodes`` robots in one batched VecEnv with
    ``trajectory="random", trajectory_seeds=validation_seeds(n_eval_episodes)``, other
    keyword arguments as in training. The seeds are dealt out cyclically at each
    reset, and ``evaluate_policy`` counts the first episode of each robot after its
    reset, so every evaluation runs each of those held-out trajectories exactly
    once (in a rotated order at most): evaluations are comparable with each other,
    and cost one batched episode instead of ``n_eval_episodes`` sequential ones.
    (With a seed list longer than the episodes per evaluation, successive
    evaluations would see different windows of it.) Any other env id: one ``gym.make``.
    The validation set is for choosing (best model, early stopping, tuning); the
    test set (:func:`pdr_gym.envs.core.test_seeds`) only for reporting.
    """
    if env_id in ENV_VERSIONS:
        kwargs = dict(env_kwargs, trajectory="random", trajectory_seeds=validation_seeds(n_eval_episodes))
        return make_vec_env(env_id, n_eval_episodes, seed, kwargs)
    return make_vec_env(env_id, 1, seed, env_kwargs)


# --------------------------------------------------------------------------- files of a run
def new_run_dir(log_folder: str | os.PathLike[str], algo: str, env_id: str) -> Path:
    """Create and return ``<log_folder>/<algo>/<env_id>_<k>``, ``k`` one more than the largest present."""
    base = Path(log_folder) / algo
    base.mkdir(parents=True, exist_ok=True)
    pattern = re.compile(re.escape(env_id) + r"_(\d+)")
    ids = [int(m.group(1)) for d in base.iterdir() if (m := pattern.fullmatch(d.name))]
    k = max(ids, default=0) + 1
    while True:  # another run may take the same k between listing and creating
        run = base / f"{env_id}_{k}"
        try:
            run.mkdir()
            return run
        except FileExistsError:
            k += 1


def package_versions() -> dict[str, str]:
    import gymnasium
    import stable_baselines3

    return {
        "python": platform.python_version(),
        "pdr_gym": getattr(pdr_gym, "__version__", "?"),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": str(th.__version__),
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
    }
