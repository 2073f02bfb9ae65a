"""``pdr-tune``: hyperparameter search with Optuna (rl-baselines3-zoo flags), on one machine or many.

Each trial trains a residual agent with hyperparameters drawn from a search
space (``configs/tune/<algo>.yaml``) on top of a base hyperparameter file
(``-conf``, default ``configs/agents/<algo>.yaml``), and returns the **validation
tracking RMSE** (m; mean over the joints and over ``--eval-episodes`` fixed
validation random trajectories, :func:`pdr_gym.agents.evaluation.run_episodes`): lower is
better. ``--n-evaluations`` intermediate RMSEs are reported to Optuna during
training, so the pruner (``--pruner median|halving|none``) stops poor trials early.

The study lives in a database (``--storage``): by default the SQLite file
``<log-folder>/<algo>_<study>.db``; any SQLAlchemy URL works, e.g.
``postgresql://user:password@host/db``, and then ``pdr-tune`` started on several
machines with the same ``--storage`` and ``--study-name`` works on one study
(Optuna hands out the trial numbers; ``--n-trials`` counts the trials of each
process, ``--max-total-trials`` the trials of the whole study, as in the zoo).

* A study resumes where it stopped (``load_if_exists``). The settings that make
  trials comparable (algorithm, ``-n``, base file, search space, env kwargs,
  evaluation) are stored with the study, and a worker started with different
  ones is refused.
* Ctrl-C stops the study cleanly: the running trial is marked FAIL (a second
  Ctrl-C aborts at once); exit status 130. A worker that is killed stops sending
  heartbeats (``--heartbeat`` s): its trial is marked FAIL by the next worker
  that starts a trial (or any ``pdr-tune`` run, also ``--n-trials 0``) once the
  heartbeat is ``2 x --heartbeat`` s old.
* A storage that is not a database URL, whose driver is missing or whose server
  cannot be reached is reported at once (``connect_timeout`` 5 s): ``pdr-tune:
  error: storage ...``, exit status 2.

Outputs in ``<log-folder>/<algo>_<study>/`` (every worker writes its own copy
of the whole study's results):

* ``best_hyperparams.yml``: the best completed trial as a zoo hyperparameter
  file (``pdr-train --algo <algo> -conf best_hyperparams.yml``), rewritten after
  every trial;
* ``trials.csv``: every trial (state, RMSE, parameters), after every trial;
* ``optimization_history.png``, ``param_importances.png``: at the end
  (importances need two completed trials whose parameters differ).

``--n-trials 0`` runs nothing: it only writes these files (on any machine).

Examples::

    pdr-tune --algo ppo -n 200000 --n-trials 30                      # logs/ppo_pdr_ppo.db
    pdr-tune --algo sac -n 100000 --n-trials 20 --env-kwargs n_via_points:3
    pdr-tune --algo ppo -n 200000 --n-trials 10 \\
        --storage postgresql://optuna:secret@db.lab:5432/optuna --study-name ppo_v1   # on each machine
    pdr-train --algo ppo -conf logs/ppo_pdr_ppo/best_hyperparams.yml -n 2000000       # train the best

Exit status: 0 done, 130 interrupted, 2 bad arguments, configuration or storage.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import logging
import os
import re
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import torch as th
import yaml
from optuna.trial import FrozenTrial, TrialState
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from pdr_gym.agents.common import (
    ALGOS,
    StoreEnvKwargs,
    OFF_POLICY,
    ZOO_KEYS,
    algo_param_names,
    load_hyperparams,
    make_vec_env,
    python_expr,
    resolve_hyperparams,
    to_yaml_safe,
)
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.agents.residual import zero_init_residual
from pdr_gym.config import check_keys, load_yaml, configs_dir
from pdr_gym.envs import ENV_ID
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import validation_seeds
from pdr_gym.errors import ConfigError, PDRError
from pdr_gym.pretrained import ResidualPolicy

__all__ = ["main", "build_parser", "open_storage", "load_search_space", "build_section", "StorageError",
           "FAILED_EPISODE_RMSE", "CONNECT_TIMEOUT"]

#: A validation episode that ends early (joint limit, singularity, divergence) counts at least this RMSE (m):
#: ten times the fuzzy baseline's, so a policy cannot look good by failing before its errors add up.
FAILED_EPISODE_RMSE = 0.01
#: Seconds to wait for a database server before giving up (PostgreSQL, MySQL).
CONNECT_TIMEOUT = 5
#: Exceptions of one trial that fail that trial only (bad combination of values, diverged training);
#: anything else (a bug) stops the study.
TRIAL_ERRORS = (ValueError, AssertionError, RuntimeError, ArithmeticError)
#: What the exported file and the plots are called, in ``<log-folder>/<algo>_<study>/``.
BEST_FILE = "best_hyperparams.yml"

_SPEC_KEYS = {"float": ("type", "low", "high", "log", "step", "schedule"),
              "int": ("type", "low", "high", "log", "step"),
              "categorical": ("type", "choices")}
_ACTIVATIONS = {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU"}
_SETTINGS_ATTR = "pdr_tune"  # study user attribute: what every worker of the study must agree on


class StorageError(PDRError):
    """The ``--storage`` URL is not usable: malformed, unknown dialect, missing driver, unreachable server."""


# --------------------------------------------------------------------------- storage
def _pick_postgres_driver(url: Any) -> Any:
    """``postgresql://`` without a driver: the one that is installed (SQLAlchemy 2.1 defaults to psycopg 3)."""
    import importlib.util

    if url.drivername != "postgresql":
        return url
    for module, driver in (("psycopg", "postgresql+psycopg"), ("psycopg2", "postgresql+psycopg2")):
        if importlib.util.find_spec(module) is not None:
            return url.set(drivername=driver)
    return url


def open_storage(url: str, heartbeat: int | None = 60) -> optuna.storages.RDBStorage:
    """An Optuna RDB storage for ``url``, connected and checked, or :class:`StorageError` at once.

    ``heartbeat`` (s): running trials send a heartbeat; one silent for ``2 x heartbeat`` s is
    marked FAIL (its worker died). ``None`` disables it.
    """
    from sqlalchemy import exc as sa_exc
    from sqlalchemy.engine import make_url

    try:
        parsed = make_url(url)
    except (sa_exc.ArgumentError, ValueError) as exc:
        raise StorageError(f"storage {url!r} is not a database URL ({exc}); expected e.g. sqlite:///study.db "
                           f"or postgresql://user:password@host:5432/dbname") from None
    shown = parsed.render_as_string(hide_password=True)
    parsed = _pick_postgres_driver(parsed)
    backend = parsed.get_backend_name()
    connect_args: dict[str, Any] = {}
    if backend == "sqlite":
        connect_args["timeout"] = 60  # wait for another worker's write lock instead of "database is locked"
        db = parsed.database
        if db and db != ":memory:" and not Path(db).parent.is_dir():
            raise StorageError(f"storage {shown}: folder {str(Path(db).parent)!r} of the SQLite file does not exist")
    elif backend in ("postgresql", "mysql", "mariadb") and "connect_timeout" not in parsed.query:
        connect_args["connect_timeout"] = CONNECT_TIMEOUT
    kwargs: dict[str, Any] = {"engine_kwargs": {"connect_args": connect_args}}
    if heartbeat:
        kwargs.update(heartbeat_interval=int(heartbeat), grace_period=2 * int(heartbeat))
    try:
        for attempt in range(5):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # heartbeat_interval
                    return optuna.storages.RDBStorage(parsed.render_as_string(hide_password=False), **kwargs)
            except sa_exc.DBAPIError as exc:
                # workers that start together on an empty database race to create Optuna's tables and
                # to insert its schema version: the loser finds them there on the next try
                if attempt == 4 or not (isinstance(exc, sa_exc.IntegrityError) or "already exists" in str(exc)):
                    raise
                time.sleep(0.5 + attempt)
        raise AssertionError("not reached")
    except sa_exc.NoSuchModuleError:
        raise StorageError(f"storage {shown}: unknown database dialect or driver {parsed.drivername!r} "
                           f"(sqlite, postgresql, mysql, ... are SQLAlchemy's)") from None
    except ImportError as exc:
        missing = getattr(exc.__cause__, "name", None) or exc
        hint = " (pip install 'psycopg[binary]')" if backend == "postgresql" else ""
        raise StorageError(f"storage {shown}: the database driver is not installed: {missing}{hint}") from None
    except sa_exc.OperationalError as exc:
        detail = str(exc.orig).strip().splitlines()[0] if exc.orig is not None else str(exc)
        raise StorageError(f"storage {shown}: cannot connect to the database: {detail}") from None
    except sa_exc.DBAPIError as exc:
        detail = str(exc.orig).strip().splitlines()[0] if exc.orig is not None else str(exc)
        raise StorageError(f"storage {shown}: the database refused Optuna's tables: {type(exc).__name__}: {detail}") from None
    except (sa_exc.SQLAlchemyError, RuntimeError, ValueError) as exc:  # e.g. another Optuna's schema version
        raise StorageError(f"storage {shown}: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None


def default_storage(log_folder: str | os.PathLike[str], algo: str, study_name: str) -> str:
    path = Path(log_folder).resolve() / f"{algo}_{study_name}.db"
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


def shown_url(url: str) -> str:
    """``url`` with the password masked (for messages and files)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - only for display
        return re.sub(r"://([^:/@]*):[^@]*@", r"://\1:***@", url)


# --------------------------------------------------------------------------- search space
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


# --------------------------------------------------------------------------- one trial
def validation_rmse(model: Any, env_kwargs: Mapping[str, Any], n_episodes: int) -> tuple[float, int]:
    """(mean validation RMSE in m, number of episodes that ended early) of ``model``'s deterministic policy.

    The observation statistics are those of the model's VecNormalize (if any), as
    :func:`pdr_gym.pretrained.load_model` would apply them to the saved model.
    """
    vn = model.get_vec_normalize_env()
    if vn is not None:
        policy = ResidualPolicy(model, dict(env_kwargs), copy.deepcopy(vn.obs_rms) if vn.norm_obs else None,
                                clip_obs=float(vn.clip_obs), epsilon=float(vn.epsilon))
    else:
        policy = ResidualPolicy(model, dict(env_kwargs))
    kw = {k: v for k, v in env_kwargs.items() if k not in ("trajectory", "trajectory_seeds")}
    batch = run_episodes(kw, policy, validation_seeds(n_episodes), "trial", record=False)
    per_episode = batch.rmse.mean(axis=1)
    failed = np.array([bool(r) for r in batch.termination])
    per_episode = np.where(failed, np.maximum(per_episode, FAILED_EPISODE_RMSE), per_episode)
    value = float(per_episode.mean())
    if not np.isfinite(value):
        raise FloatingPointError(f"validation RMSE is {value}")
    return value, int(failed.sum())


class _TrialEvalCallback(BaseCallback):
    """Evaluates at the given timesteps, reports to Optuna, stops training if the trial should be pruned.

    Raises ``KeyboardInterrupt`` as soon as ``stop`` is set (Ctrl-C seen by the main thread),
    so that Optuna marks the trial FAIL, also in a worker thread (``--n-jobs`` > 1).
    """

    def __init__(self, trial: optuna.Trial, evaluate: Callable[[], float], at: list[int], stop: threading.Event) -> None:
        super().__init__()
        self.trial, self.evaluate, self.at, self.stop = trial, evaluate, at, stop
        self.done = 0
        self.pruned_at: int | None = None

    def _on_step(self) -> bool:
        if self.stop.is_set():
            raise KeyboardInterrupt
        while self.done < len(self.at) and self.num_timesteps >= self.at[self.done]:
            self.done += 1
            value = self.evaluate()
            self.trial.report(value, self.done)
            if self.trial.should_prune():
                self.pruned_at = self.done
                return False
        return True


def run_trial(trial: optuna.Trial, section: Mapping[str, Any], settings: Mapping[str, Any], seed: int,
              device: str, verbose: int, stop: threading.Event) -> float:
    """Train with ``section`` (zoo format), report intermediate RMSEs, return the final validation RMSE (m)."""
    algo, env_id = settings["algo"], settings["env"]
    n_timesteps, n_evaluations, n_episodes = settings["n_timesteps"], settings["n_evaluations"], settings["eval_episodes"]
    where = f"trial {trial.number}"
    algo_kwargs, norm_kwargs = resolve_hyperparams(section, algo, where)
    env_kwargs = dict(section["env_kwargs"])
    set_random_seed(seed)
    venv = VecMonitor(make_vec_env(env_id, int(section.get("n_envs", 1)), seed, env_kwargs))
    if norm_kwargs is not None:
        venv = VecNormalize(venv, **norm_kwargs)
    try:
        try:
            model = ALGOS[algo](env=venv, seed=seed, verbose=max(verbose - 1, 0), device=device, **algo_kwargs)
        except (TypeError, KeyError) as exc:
            raise ConfigError(f"{where}: {algo} rejected the hyperparameters: {type(exc).__name__}: {exc}") from exc
        zero_init_residual(model)
        history: list[float] = []
        steps: list[int] = []

        def evaluate() -> float:
            if stop.is_set():
                raise KeyboardInterrupt
            value, failed = validation_rmse(model, env_kwargs, n_episodes)
            history.append(value)
            steps.append(int(model.num_timesteps))
            trial.set_user_attr("rmse_history", history)
            trial.set_user_attr("timesteps_history", steps)
            if failed:
                trial.set_user_attr("failed_episodes", failed)
            return value

        at = [max(1, round(k * n_timesteps / n_evaluations)) for k in range(1, n_evaluations)]
        callback = _TrialEvalCallback(trial, evaluate, at, stop)
        t0 = time.perf_counter()
        model.learn(n_timesteps, callback=callback)
        trial.set_user_attr("train_time_s", round(time.perf_counter() - t0, 2))
        if callback.pruned_at is not None:
            raise optuna.TrialPruned(f"validation RMSE {history[-1] * 1e3:.4f} mm at evaluation "
                                     f"{callback.pruned_at}/{n_evaluations} ({model.num_timesteps} timesteps)")
        value = evaluate()
        trial.report(value, n_evaluations)
        return value
    finally:
        venv.close()


# --------------------------------------------------------------------------- results
def report_dir(log_folder: str | os.PathLike[str], algo: str, study_name: str) -> Path:
    return Path(log_folder) / f"{algo}_{study_name}"


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)  # several workers may share the folder: readers never see half a file


def export_best(study: optuna.Study, out: Path, storage_shown: str) -> Path | None:
    """Write ``best_hyperparams.yml`` (zoo format) and ``trials.csv``; the YAML's path, or None if nothing completed."""
    settings = study.user_attrs.get(_SETTINGS_ATTR)
    out.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False)
    names = sorted({p for t in trials for p in t.params})
    lines = [["number", "state", "rmse_mm", *names, "worker", "datetime_start", "duration_s"]]
    for t in trials:
        duration = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete and t.datetime_start else ""
        lines.append([t.number, t.state.name, "" if t.value is None else f"{t.value * 1e3:.6f}",
                      *(t.params.get(n, "") for n in names), t.user_attrs.get("worker", ""),
                      t.datetime_start.isoformat(timespec="seconds") if t.datetime_start else "", duration])
    import io

    buf = io.StringIO()
    csv.writer(buf).writerows(lines)
    _atomic_write(out / "trials.csv", buf.getvalue())
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if not complete or settings is None:
        return None
    best = study.best_trial
    section = build_section(settings["base"], best.params, settings["space"], settings["algo"],
                            settings["n_timesteps"], settings["cli_env_kwargs"], f"study {study.study_name!r}")
    sampled = ", ".join(f"{k}={v}" for k, v in best.params.items())
    header = (
        f"# pdr-tune: best of {len(complete)} completed trials ({len(trials)} in all) of study "
        f"{study.study_name!r} ({storage_shown}):\n"
        f"# trial {best.number}, validation RMSE {best.value * 1e3:.4f} mm (mean over joints and "
        f"{settings['eval_episodes']} validation trajectories) after {settings['n_timesteps']} timesteps, seed {settings['seed']}.\n"
        f"# sampled: {sampled}\n"
        f"# base: {settings['conf_file']}; search space: {settings['space_file']}\n"
        f"# Train with it: pdr-train --algo {settings['algo']} -conf {out / BEST_FILE} [-n <more timesteps>]\n"
    )
    path = out / BEST_FILE
    _atomic_write(path, header + yaml.safe_dump({settings["env"]: section}, sort_keys=False))
    return path


def export_plots(study: optuna.Study, out: Path) -> list[str]:
    """``optimization_history.png`` and ``param_importances.png``; returns notes on what was skipped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    notes = []
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna's ExperimentalWarning for the matplotlib backend
        for name, plot, need in (("optimization_history.png", ovm.plot_optimization_history, 1),
                                 ("param_importances.png", ovm.plot_param_importances, 2)):
            varying = {n for n in {p for t in complete for p in t.params}
                       if len({json.dumps(t.params.get(n), default=str) for t in complete}) > 1}
            if len(complete) < need or (need == 2 and not varying):
                notes.append(f"{name} skipped: needs {need} completed trial(s)"
                             + (" whose parameters differ" if need == 2 else "") + f", the study has {len(complete)}")
                continue
            try:
                ax = plot(study)
                fig = ax.figure if hasattr(ax, "figure") else plt.gcf()
                fig.tight_layout()
                fig.savefig(out / name, dpi=110)
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:
                notes.append(f"{name} skipped: {exc}")
            finally:
                plt.close("all")
    return notes


# --------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-tune",
        description="Hyperparameter search (Optuna) for residual RL on PDR-Track-v0: minimises the validation tracking RMSE.",
        epilog="Example: pdr-tune --algo ppo -n 200000 --n-trials 30 "
               "(several machines: the same --storage postgresql://... and --study-name on each)",
    )
    p.add_argument("--algo", required=True, choices=sorted(ALGOS), help="RL algorithm")
    p.add_argument("--env", default=ENV_ID, help="environment id (default: %(default)s, the only one with this objective)")
    p.add_argument("--env-kwargs", nargs="+", action=StoreEnvKwargs, default={}, metavar="KEY:VALUE",
                   help="environment keyword arguments over the base file's env_kwargs (as pdr-train); "
                        "an option fixed here is not sampled")
    p.add_argument("-n", "--n-timesteps", type=int, default=-1,
                   help="timesteps per trial (default: the base file's n_timesteps)")
    p.add_argument("--n-trials", type=int, default=20,
                   help="trials run by this process (default: %(default)s; 0: only write the results files)")
    p.add_argument("--max-total-trials", type=int, default=None,
                   help="stop when the whole study (all workers) has this many complete, pruned or running trials")
    p.add_argument("--timeout", type=float, default=None, help="stop starting trials after this many seconds")
    p.add_argument("--n-jobs", type=int, default=1, help="trials run in parallel threads of this process (default: %(default)s)")
    p.add_argument("--sampler", choices=("tpe", "random"), default="tpe", help="(default: %(default)s)")
    p.add_argument("--pruner", choices=("median", "halving", "none"), default="median", help="(default: %(default)s)")
    p.add_argument("--n-startup-trials", type=int, default=5,
                   help="random trials before TPE models the results, and completed trials before the median "
                        "pruner prunes (default: %(default)s)")
    p.add_argument("--n-evaluations", type=int, default=5,
                   help="validation evaluations per trial, the last at the end of training; the earlier ones are "
                        "reported for pruning (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=10,
                   help="validation random trajectories per evaluation (default: %(default)s)")
    p.add_argument("--storage", default=None,
                   help="SQLAlchemy database URL of the study (default: sqlite:///<log-folder>/<algo>_<study-name>.db); "
                        "e.g. postgresql://user:password@host:5432/dbname for workers on several machines")
    p.add_argument("--study-name", default=None, help="study name (default: pdr_<algo>)")
    p.add_argument("--heartbeat", type=int, default=60,
                   help="seconds between heartbeats of a running trial; a trial silent for twice this is marked "
                        "FAIL (its worker died); 0 disables (default: %(default)s)")
    p.add_argument("-conf", "--conf-file", default=None,
                   help="base hyperparameter file, zoo format (default: configs/agents/<algo>.yaml)")
    p.add_argument("--search-space", default=None, help="search space file (default: configs/tune/<algo>.yaml)")
    p.add_argument("--n-envs", type=int, default=None, help="training robots per trial (overrides the base file's n_envs)")
    p.add_argument("-f", "--log-folder", default="logs", help="folder of the default SQLite study and of the results (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="training seed of every trial (default: %(default)s)")
    p.add_argument("--sampler-seed", type=int, default=None,
                   help="seed of the sampler (default: random, so that parallel workers draw different trials)")
    p.add_argument("--device", default="auto", help="PyTorch device: auto, cpu, cuda (default: %(default)s)")
    p.add_argument("--num-threads", type=int, default=1, help="PyTorch CPU threads, -1 = PyTorch's default (default: %(default)s)")
    p.add_argument("--verbose", type=int, default=1, choices=(0, 1, 2),
                   help="0 warnings only, 1 one line per trial (Optuna), 2 also SB3's training output (default: %(default)s)")
    return p


def _check_args(args: argparse.Namespace) -> None:
    if args.env != ENV_ID:
        raise ConfigError(f"--env: the objective is the validation tracking RMSE of {ENV_ID}; got {args.env!r}")
    for flag, value, low in (("--n-trials", args.n_trials, 0), ("--n-jobs", args.n_jobs, 1),
                             ("--n-evaluations", args.n_evaluations, 1), ("--eval-episodes", args.eval_episodes, 1),
                             ("--n-startup-trials", args.n_startup_trials, 0), ("--heartbeat", args.heartbeat, 0),
                             ("--max-total-trials", args.max_total_trials, 1), ("--n-envs", args.n_envs, 1)):
        if value is not None and value < low:
            raise ConfigError(f"{flag} must be >= {low}, got {value}")


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """What every worker of a study must agree on (stored with the study), checked for mistakes now."""
    conf_file = Path(args.conf_file) if args.conf_file else configs_dir() / "agents" / f"{args.algo}.yaml"
    space_file = Path(args.search_space) if args.search_space else configs_dir() / "tune" / f"{args.algo}.yaml"
    for flag, f in (("-conf/--conf-file", conf_file), ("--search-space", space_file)):
        if not f.is_file():
            raise ConfigError(f"{flag}: file {str(f)!r} does not exist")
    base = load_hyperparams(conf_file, args.env, args.algo)
    if args.n_envs is not None:
        base["n_envs"] = args.n_envs
    base.setdefault("policy", "MlpPolicy")
    n_timesteps = args.n_timesteps if args.n_timesteps > 0 else int(base.get("n_timesteps", 0))
    if n_timesteps <= 0:
        raise ConfigError(f"{conf_file} [{args.env}]: no n_timesteps > 0 (set it in the file or with -n)")
    space = load_search_space(space_file, args.algo)
    check_keys(args.env_kwargs, EnvConfig.field_names(), "--env-kwargs")
    settings = to_yaml_safe({
        "algo": args.algo, "env": args.env, "n_timesteps": n_timesteps, "n_evaluations": args.n_evaluations,
        "eval_episodes": args.eval_episodes, "seed": args.seed, "cli_env_kwargs": args.env_kwargs,
        "base": base, "space": space, "conf_file": str(conf_file), "space_file": str(space_file),
    })
    # a dry run of the first choices / lower bounds: mistakes in the files show now, not as failed trials
    probe = {n: (s["choices"][0] if s["type"] == "categorical" else s["low"]) for n, s in space.items()}
    section = build_section(base, probe, space, args.algo, n_timesteps, args.env_kwargs, f"{space_file} with {conf_file}")
    resolve_hyperparams(section, args.algo, f"{space_file} with {conf_file}")
    EnvConfig.from_kwargs(**{k: v for k, v in section["env_kwargs"].items() if k != "trajectory_seeds"})
    for warning in _budget_warnings(base, space, args.algo, n_timesteps):
        print(f"pdr-tune: warning: {warning}", file=sys.stderr)
    return settings


def _largest(name: str, base: Mapping[str, Any], space: Mapping[str, Mapping[str, Any]], default: int) -> int:
    spec = space.get(name)
    if spec is None:
        return int(base.get(name, default))
    values = spec["choices"] if spec["type"] == "categorical" else [spec["high"]]
    return int(max(v for v in values if isinstance(v, (int, float))))


def _budget_warnings(base: Mapping[str, Any], space: Mapping[str, Mapping[str, Any]], algo: str, n_timesteps: int) -> list[str]:
    """Trials that cannot learn within -n: off-policy learning_starts, PPO rollouts as long as the budget."""
    out = []
    if algo in OFF_POLICY:
        starts = _largest("learning_starts", base, space, 100)
        if starts >= n_timesteps:
            out.append(f"learning_starts up to {starts} >= {n_timesteps} timesteps per trial (-n): such trials never "
                       f"update the policy and all score the baseline's RMSE")
    else:
        rollout = _largest("n_steps", base, space, 2048) * _largest("n_envs", base, space, 1)
        if 2 * rollout > n_timesteps:
            out.append(f"PPO rollouts of up to {rollout} transitions (n_steps x n_envs) and {n_timesteps} timesteps per "
                       f"trial (-n): fewer than 2 updates, and the linear learning-rate schedule is at 0 after the first")
    return out


_COMPARED = ("algo", "env", "n_timesteps", "n_evaluations", "eval_episodes", "seed", "cli_env_kwargs", "base", "space")


def _check_same_settings(study: optuna.Study, settings: Mapping[str, Any]) -> None:
    stored = study.user_attrs.get(_SETTINGS_ATTR)
    if stored is None:
        study.set_user_attr(_SETTINGS_ATTR, json.loads(json.dumps(settings)))
        return
    mine = json.loads(json.dumps(settings))
    differ = [k for k in _COMPARED if json.dumps(stored.get(k), sort_keys=True) != json.dumps(mine.get(k), sort_keys=True)]
    if differ:
        detail = "; ".join(f"{k}: study has {json.dumps(stored.get(k))[:200]}, got {json.dumps(mine.get(k))[:200]}" for k in differ)
        raise ConfigError(f"study {study.study_name!r} was started with other settings, its trials would not be "
                          f"comparable ({detail}); use another --study-name or the same settings")


def _fail_stale(study: optuna.Study) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ExperimentalWarning
        optuna.storages.fail_stale_trials(study)


class _NoInterruptTraceback(logging.Filter):
    """Optuna logs a trial failed by Ctrl-C with the traceback of the KeyboardInterrupt: keep the line, drop that."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and record.exc_info[0] is not None and issubclass(record.exc_info[0], KeyboardInterrupt):
            record.exc_info, record.exc_text = None, None
        return True


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (argparse errors exit with status 2 as usual)."""
    args = build_parser().parse_args(argv)
    optimize_logger = logging.getLogger("optuna.study._optimize")
    if not any(isinstance(f, _NoInterruptTraceback) for f in optimize_logger.filters):
        optimize_logger.addFilter(_NoInterruptTraceback())
    try:
        return tune(args)
    except PDRError as exc:
        print(f"pdr-tune: error: {exc}", file=sys.stderr)
        return 2


def tune(args: argparse.Namespace) -> int:
    _check_args(args)
    algo = args.algo
    study_name = args.study_name or f"pdr_{algo}"
    optuna.logging.set_verbosity(optuna.logging.INFO if args.verbose >= 1 else optuna.logging.WARNING)
    log = print if args.verbose >= 1 else (lambda *a, **k: None)
    settings = _settings(args) if args.n_trials > 0 else None

    url = args.storage or default_storage(args.log_folder, algo, study_name)
    storage = open_storage(url, args.heartbeat or None)
    shown = shown_url(url)
    if args.sampler == "tpe":
        with warnings.catch_warnings():  # constant_liar: running trials of other workers count as bad, so that
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # workers spread out
            sampler: optuna.samplers.BaseSampler = optuna.samplers.TPESampler(
                n_startup_trials=args.n_startup_trials, seed=args.sampler_seed, constant_liar=True)
    else:
        sampler = optuna.samplers.RandomSampler(seed=args.sampler_seed)
    if args.pruner == "median":
        pruner: optuna.pruners.BasePruner = optuna.pruners.MedianPruner(
            n_startup_trials=args.n_startup_trials, n_warmup_steps=args.n_evaluations // 3)
    elif args.pruner == "halving":
        pruner = optuna.pruners.SuccessiveHalvingPruner(min_resource=1, reduction_factor=4, min_early_stopping_rate=0)
    else:
        pruner = optuna.pruners.NopPruner()
    if settings is None:  # --n-trials 0: results of an existing study only
        try:
            study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler, pruner=pruner)
        except KeyError:
            raise ConfigError(f"storage {shown} has no study {study_name!r}") from None
    else:
        try:
            study = optuna.create_study(storage=storage, study_name=study_name, sampler=sampler, pruner=pruner,
                                        direction="minimize", load_if_exists=True)
        except ValueError as exc:  # e.g. an existing study of the same name that maximises
            raise ConfigError(f"study {study_name!r} in {shown}: {exc}") from None
        _check_same_settings(study, settings)
    _fail_stale(study)  # trials of workers that died (heartbeat older than the grace period)
    out = report_dir(args.log_folder, algo, study_name)
    worker = f"{socket.gethostname()}:{os.getpid()}"

    interrupted = False
    if settings is not None:
        stop = threading.Event()
        lock = threading.Lock()
        if args.num_threads > 0:
            th.set_num_threads(args.num_threads)
        space, base = settings["space"], settings["base"]

        def objective(trial: optuna.Trial) -> float:
            if stop.is_set():
                raise KeyboardInterrupt
            trial.set_user_attr("worker", worker)
            params = sample(trial, space, settings["cli_env_kwargs"])
            section = build_section(base, params, space, algo, settings["n_timesteps"], settings["cli_env_kwargs"],
                                    f"trial {trial.number}")
            return run_trial(trial, section, settings, args.seed, args.device, args.verbose, stop)

        def after_trial(study: optuna.Study, trial: FrozenTrial) -> None:
            with lock:
                export_best(study, out, shown)
            if stop.is_set():
                study.stop()

        callbacks: list[Callable[[optuna.Study, FrozenTrial], None]] = [after_trial]
        counted = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)
        n_trials: int | None = args.n_trials
        if args.max_total_trials is not None:
            callbacks.append(optuna.study.MaxTrialsCallback(args.max_total_trials, states=counted))
            left = args.max_total_trials - len(study.get_trials(deepcopy=False, states=counted))
            n_trials = min(n_trials, max(left, 0))

        def on_sigint(signum: int, frame: Any) -> None:
            if stop.is_set():  # second Ctrl-C: now
                raise KeyboardInterrupt
            stop.set()
            print("\npdr-tune: interrupted: stopping; the running trial is marked FAIL (Ctrl-C again to abort now)",
                  file=sys.stderr)

        in_main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, on_sigint) if in_main else None
        log(f"pdr-tune: study {study_name!r} in {shown}: {len(study.trials)} trials so far; "
            f"running {n_trials} ({algo}, {settings['n_timesteps']} timesteps each, worker {worker})")
        try:
            if n_trials:
                study.optimize(objective, n_trials=n_trials, timeout=args.timeout, n_jobs=args.n_jobs,
                               catch=TRIAL_ERRORS, callbacks=callbacks, gc_after_trial=True)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if in_main:
                signal.signal(signal.SIGINT, previous)
        interrupted = interrupted or stop.is_set()  # Ctrl-C between two trials: no trial failed, still stopped

    with _ignore_sigint():
        _fail_stale(study)
        best = export_best(study, out, shown)
        notes = export_plots(study, out)
    states = [t.state for t in study.get_trials(deepcopy=False)]
    summary = ", ".join(f"{sum(s == st for s in states)} {st.name.lower()}" for st in TrialState if any(s == st for s in states))
    log(f"pdr-tune: study {study_name!r}: {len(states)} trials ({summary or 'none'})")
    for note in notes:
        log(f"pdr-tune: {note}")
    if best is not None:
        trial = study.best_trial
        log(f"pdr-tune: best: trial {trial.number}, validation RMSE {trial.value * 1e3:.4f} mm: {trial.params}")
        log(f"pdr-tune: wrote {best} (pdr-train --algo {algo} -conf {best}), trials.csv and plots in {out}")
    else:
        log(f"pdr-tune: no completed trial yet: wrote {out / 'trials.csv'}")
    if interrupted:
        print("pdr-tune: interrupted; run the same command again to continue the study", file=sys.stderr)
        return 130
    return 0


class _ignore_sigint:
    """Ignore Ctrl-C while the results are written (main thread only)."""

    def __enter__(self) -> None:
        self.previous = None
        if threading.current_thread() is threading.main_thread():
            self.previous = signal.signal(signal.SIGINT, signal.SIG_IGN)

    def __exit__(self, *exc: Any) -> None:
        if self.previous is not None:
            signal.signal(signal.SIGINT, self.previous)


if __name__ == "__main__":
    sys.exit(main())
