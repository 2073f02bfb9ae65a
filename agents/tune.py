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

Modules: this one holds the command line, the settings of a study and the objective
(:func:`run_trial` trains through :class:`pdr_gym.agents.experiment.Experiment`, as
``pdr-train`` does; :func:`validation_rmse` scores it); :mod:`~pdr_gym.agents.tune_space`
the search space, :mod:`~pdr_gym.agents.storage` the study's database,
:mod:`~pdr_gym.agents.tune_report` the exported files.
"""

from __future__ import annotations


import argparse
import copy
import json
import logging
import os
import signal
import socket
import sys
import threading
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import torch as th
from optuna.trial import FrozenTrial, TrialState
from stable_baselines3.common.callbacks import BaseCallback

from pdr_gym.agents.cli import (
    add_algo,
    add_conf_file,
    add_device,
    add_env,
    add_env_kwargs,
    add_eval_episodes,
    add_log_folder,
    add_n_envs,
    add_n_timesteps,
    add_num_threads,
    add_seed,
    add_storage,
    add_verbose,
    run_cli,
)
from pdr_gym.agents.common import OFF_POLICY, load_hyperparams, resolve_hyperparams, to_yaml_safe
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.agents.experiment import Experiment
from pdr_gym.agents.storage import CONNECT_TIMEOUT, StorageError, open_storage, shown_url
from pdr_gym.agents.tune_report import BEST_FILE, SETTINGS_ATTR, export_best, export_plots, report_dir
from pdr_gym.agents.tune_space import build_section, load_search_space, sample
from pdr_gym.config import check_keys, configs_dir
from pdr_gym.envs import ENV_VERSIONS
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import validation_seeds
from pdr_gym.errors import ConfigError
from pdr_gym.pretrained import ResidualPolicy

__all__ = ["main", "build_parser", "open_storage", "load_search_space", "build_section", "StorageError",
           "FAILED_EPISODE_RMSE", "CONNECT_TIMEOUT", "BEST_FILE", "sample", "shown_url", "export_best",
           "export_plots", "report_dir", "validation_rmse", "run_trial"]

#: A validation episode that ends early (joint limit, singularity, divergence) counts at least this RMSE (m):
#: ten times the fuzzy baseline's, so a policy cannot look good by failing before its errors add up.
FAILED_EPISODE_RMSE = 0.01
#: Exceptions of one trial that fail that trial only (bad combination of values, diverged training);
#: anything else (a bug) stops the study.
TRIAL_ERRORS = (ValueError, AssertionError, RuntimeError, ArithmeticError)
_SETTINGS_ATTR = SETTINGS_ATTR  # study user attribute: what every worker of the study must agree on


def default_storage(log_folder: str | os.PathLike[str], algo: str, study_name: str) -> str:
    """The default study: the SQLite file ``<log-folder>/<algo>_<study>.db``."""
    path = Path(log_folder).resolve() / f"{algo}_{study_name}.db"
    path.parent.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{path}"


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
    """Train with ``section`` (zoo format), report intermediate RMSEs, return the final validation RMSE (m).

    The training is :class:`~pdr_gym.agents.experiment.Experiment`'s, as ``pdr-train``'s: the
    same hyperparameter resolution, environments, normalisation and zero residual output;
    no run folder, and a ``KeyboardInterrupt`` goes to Optuna (the trial is FAIL).
    """
    n_timesteps, n_evaluations, n_episodes = settings["n_timesteps"], settings["n_evaluations"], settings["eval_episodes"]
    exp = Experiment(settings["algo"], settings["env"], seed=seed, device=device, verbose=max(verbose - 1, 0))
    exp.configure(section, f"trial {trial.number}")
    env_kwargs = exp.env_kwargs
    exp.make_env()
    try:
        model = exp.setup()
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
        exp.learn(n_timesteps, callback, interruptible=False)
        trial.set_user_attr("train_time_s", round(exp.train_seconds, 2))
        if callback.pruned_at is not None:
            raise optuna.TrialPruned(f"validation RMSE {history[-1] * 1e3:.4f} mm at evaluation "
                                     f"{callback.pruned_at}/{n_evaluations} ({model.num_timesteps} timesteps)")
        value = evaluate()
        trial.report(value, n_evaluations)
        return value
    finally:
        exp.close()


# --------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-tune",
        description="Hyperparameter search (Optuna) for residual RL on PDR-Track-v0: minimises the validation tracking RMSE.",
        epilog="Example: pdr-tune --algo ppo -n 200000 --n-trials 30 "
               "(several machines: the same --storage postgresql://... and --study-name on each)",
    )
    add_algo(p, required=True)
    add_env(p, "the only one with this objective")
    add_env_kwargs(p, "over the base file's env_kwargs (as pdr-train); an option fixed here is not sampled")
    add_n_timesteps(p, "timesteps per trial (default: the base file's n_timesteps)", default=-1)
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
    add_eval_episodes(p, 10, "validation random trajectories per evaluation")
    add_storage(p, default_text="sqlite:///<log-folder>/<algo>_<study-name>.db", study_default="pdr_<algo>",
                unit="trial", when_silent="is marked FAIL (its worker died); 0 disables")
    add_conf_file(p, "base hyperparameter file, zoo format", "configs/agents/<algo>.yaml")
    p.add_argument("--search-space", default=None, help="search space file (default: configs/tune/<algo>.yaml)")
    add_n_envs(p, "training robots per trial")
    add_log_folder(p, "folder of the default SQLite study and of the results")
    add_seed(p, "training seed of every trial")
    p.add_argument("--sampler-seed", type=int, default=None,
                   help="seed of the sampler (default: random, so that parallel workers draw different trials)")
    add_device(p)
    add_num_threads(p)
    add_verbose(p, "0 warnings only, 1 one line per trial (Optuna), 2 also SB3's training output")
    return p


def _check_args(args: argparse.Namespace) -> None:
    if args.env not in ENV_VERSIONS:
        raise ConfigError(f"--env: the objective is the validation tracking RMSE of a PDR-Track version "
                          f"{sorted(ENV_VERSIONS)}; got {args.env!r}")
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
    return run_cli(_main, argv, "pdr-tune")


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    optimize_logger = logging.getLogger("optuna.study._optimize")
    if not any(isinstance(f, _NoInterruptTraceback) for f in optimize_logger.filters):
        optimize_logger.addFilter(_NoInterruptTraceback())
    return tune(args)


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
