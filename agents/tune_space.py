"""The search space of ``pdr-tune``: the file format, sampling, and the zoo section of one trial.

A search-space file (``configs/tune/<algo>.yaml``) maps, per algorithm, a parameter
to a spec: ``{type: float, low, high, log, step, schedule: linear}``, ``{type: int,
low, high, log, step}`` or ``{type: categorical, choices: [...]}``. A parameter is a
constructor argument of the algorithm, a zoo key (``n_envs``, ``normalize``, ...),
``policy_kwargs.<name>`` (``net_arch`` written ``"64-64"``, activations by name) or
``env_kwargs.<option>`` of ``PDR-Track-v0``. :func:`build_section` puts the values of
one trial into the base hyperparameter section: what the trial trains with and what
``best_hyperparams.yml`` holds.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Mapping
from typing import Any

import numpy as np
import optuna
import torch as th

from pdr_gym.agents.common import OFF_POLICY, ZOO_KEYS, algo_param_names, python_expr, to_yaml_safe
from pdr_gym.config import check_keys, load_yaml
from pdr_gym.envs.config import EnvConfig
from pdr_gym.errors import ConfigError

__all__ = ["load_search_space", "sample", "build_section"]

_SPEC_KEYS = {"float": ("type", "low", "high", "log", "step", "schedule"),
              "int": ("type", "low", "high", "log", "step"),
              "categorical": ("type", "choices")}
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}


def load_search_space(path: str | os.PathLike[str], algo: str) -> dict[str, dict[str, Any]]:
    """The ``algo`` section of a search-space file (format: ``configs/tune/ppo.yaml``), checked."""
    data = load_yaml(path)
    where = f"search space {str(path)!r}"
    if algo not in data:
        raise ConfigError(f"{where} has no section {algo!r} (its top-level keys are: {', '.join(map(str, data)) or 'none'})")
    space = data[algo] or {}
    if not isinstance(space, Mapping) or not space:
        raise ConfigError(f"{where} [{algo}]: must be a non-empty mapping of parameter -> spec")
    allowed_plain = (*(k for k in algo_param_names(algo) if k != "policy_kwargs"),
                     *(k for k in ZOO_KEYS if k not in ("n_timesteps", "env_kwargs", "policy")))
    out: dict[str, dict[str, Any]] = {}
    for name, spec in space.items():
        name = str(name)
        here = f"{where} [{algo}] {name}"
        if name.startswith("env_kwargs."):
            check_keys([name[len("env_kwargs."):]], EnvConfig.field_names(), here)
        elif name.startswith("policy_kwargs."):
            if not name[len("policy_kwargs."):].isidentifier():
                raise ConfigError(f"{here}: policy_kwargs.<name> needs a keyword argument name")
        else:
            check_keys([name], allowed_plain, f"{where} [{algo}] (or use policy_kwargs.<name> / env_kwargs.<name>)")
        if not isinstance(spec, Mapping) or spec.get("type") not in _SPEC_KEYS:
            raise ConfigError(f"{here}: expected a mapping with type float, int or categorical, got {spec!r}")
        kind = spec["type"]
        check_keys(spec.keys(), _SPEC_KEYS[kind], here)
        spec = dict(spec)
        if kind == "categorical":
            choices = spec.get("choices")
            if not isinstance(choices, list) or not choices:
                raise ConfigError(f"{here}: categorical needs a non-empty list of choices, got {choices!r}")
            bad = [c for c in choices if c is not None and not isinstance(c, (bool, int, float, str))]
            if bad:
                raise ConfigError(f"{here}: choices must be numbers, strings, booleans or null, got {bad!r} "
                                  f"(write a net_arch as \"64-64\")")
        else:
            for key in ("low", "high"):
                if not isinstance(spec.get(key), (int, float)) or isinstance(spec.get(key), bool):
                    raise ConfigError(f"{here}: {kind} needs numbers low and high, got {key}={spec.get(key)!r}")
            if kind == "int" and not all(float(spec[k]).is_integer() for k in ("low", "high")):
                raise ConfigError(f"{here}: int needs integer low and high, got {spec['low']!r}, {spec['high']!r}")
            if not spec["low"] <= spec["high"] or (spec.get("log") and spec["low"] <= 0):
                raise ConfigError(f"{here}: need low <= high (and low > 0 with log: true), got {spec['low']!r}, {spec['high']!r}")
            if spec.get("log") and spec.get("step") is not None:
                raise ConfigError(f"{here}: log: true and step cannot be combined")
            if spec.get("schedule") not in (None, "linear"):
                raise ConfigError(f"{here}: schedule must be linear, got {spec['schedule']!r}")
        out[name] = spec
    return out


def sample(trial: optuna.Trial, space: Mapping[str, Mapping[str, Any]], fixed_env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """Draw every parameter of ``space`` (env kwargs fixed on the command line excepted)."""
    params: dict[str, Any] = {}
    for name, spec in space.items():
        if name.startswith("env_kwargs.") and name[len("env_kwargs."):] in fixed_env_kwargs:
            continue
        kind = spec["type"]
        if kind == "categorical":
            params[name] = trial.suggest_categorical(name, spec["choices"])
        elif kind == "float":
            params[name] = trial.suggest_float(name, float(spec["low"]), float(spec["high"]),
                                               log=bool(spec.get("log", False)), step=spec.get("step"))
        else:
            params[name] = trial.suggest_int(name, int(spec["low"]), int(spec["high"]),
                                             log=bool(spec.get("log", False)), step=int(spec.get("step") or 1))
    return params


def _policy_value(key: str, value: Any) -> Any:
    """A sampled policy kwarg as SB3 takes it: ``net_arch`` "64-64" -> [64, 64], activations by name."""
    if key == "net_arch" and isinstance(value, str):
        try:
            return [int(x) for x in value.replace("x", "-").split("-") if x.strip()]
        except ValueError:
            raise ConfigError(f"policy_kwargs.net_arch: {value!r} is not layer sizes like \"64-64\"") from None
    if key == "activation_fn" and isinstance(value, str):
        name = _ACTIVATIONS.get(value.lower(), value)
        if not isinstance(getattr(th.nn, name, None), type):
            raise ConfigError(f"policy_kwargs.activation_fn: unknown activation {value!r} (one of {sorted(_ACTIVATIONS)})")
        return getattr(th.nn, name)
    return value


def _expr(value: Any) -> str:
    """A policy_kwargs value back as the zoo's expression text (``dict(net_arch=[64, 64], activation_fn=nn.Tanh)``)."""
    if isinstance(value, type):
        if issubclass(value, th.nn.Module) and getattr(th.nn, value.__name__, None) is value:
            return f"nn.{value.__name__}"
        if getattr(th.optim, value.__name__, None) is value:
            return f"th.optim.{value.__name__}"
        raise ConfigError(f"policy_kwargs: cannot write {value!r} to a hyperparameter file")
    if isinstance(value, Mapping):
        if all(isinstance(k, str) and k.isidentifier() for k in value):
            return "dict(" + ", ".join(f"{k}={_expr(v)}" for k, v in value.items()) + ")"
        return "{" + ", ".join(f"{k!r}: {_expr(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_expr(v) for v in value) + "]"
    if isinstance(value, np.generic):
        value = value.item()
    return repr(value)


def build_section(base: Mapping[str, Any], params: Mapping[str, Any], space: Mapping[str, Mapping[str, Any]],
                  algo: str, n_timesteps: int, cli_env_kwargs: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The zoo hyperparameter section of one trial: ``base`` with the drawn ``params`` put in.

    ``cli_env_kwargs`` (``--env-kwargs``) go over the base file's ``env_kwargs``, as in
    ``pdr-train``. PPO's ``batch_size`` is clipped to ``n_steps * n_envs``, the
    off-policy one to ``buffer_size``. The same function makes the exported file, so
    it holds exactly what the trial trained with.
    """
    section = copy.deepcopy(dict(base))
    section["n_timesteps"] = int(n_timesteps)
    env_kwargs = {**dict(section.get("env_kwargs") or {}), **dict(cli_env_kwargs)}
    policy_kwargs = python_expr(section.get("policy_kwargs"), "policy_kwargs", where)
    policy_kwargs = dict(policy_kwargs or {})
    touched_policy = False
    for name, value in params.items():
        spec = space.get(name, {})
        if name.startswith("env_kwargs."):
            env_kwargs[name[len("env_kwargs."):]] = value
        elif name.startswith("policy_kwargs."):
            key = name[len("policy_kwargs."):]
            policy_kwargs[key] = _policy_value(key, value)
            touched_policy = True
        elif spec.get("schedule") == "linear":
            section[name] = f"lin_{float(value)!r}"
        else:
            section[name] = value
    if touched_policy or "policy_kwargs" in section:
        section["policy_kwargs"] = _expr(policy_kwargs)
    section["env_kwargs"] = env_kwargs
    n_envs = int(section.get("n_envs", 1))
    if algo == "ppo" and "batch_size" in section:
        section["batch_size"] = min(int(section["batch_size"]), int(section.get("n_steps", 2048)) * n_envs)
    if algo in OFF_POLICY and "batch_size" in section and "buffer_size" in section:
        section["batch_size"] = min(int(section["batch_size"]), int(section["buffer_size"]))
    return to_yaml_safe(section)
