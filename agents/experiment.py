"""One training run, from hyperparameters to a saved model (after rl-baselines3-zoo's ``exp_manager.py``).

:class:`Experiment` is what ``pdr-train`` runs (and so every job of ``pdr-sweep``, which
runs ``pdr-train`` processes) and what every trial of ``pdr-tune`` trains with. Its steps,
in the order a run takes them:

1. :meth:`~Experiment.read_hyperparams` / :meth:`~Experiment.configure`: the zoo
   hyperparameter section (a file's, or a tuning trial's), the command line's
   ``n_envs``, ``n_timesteps`` and ``env_kwargs`` on top, checked, then resolved into
   SB3 constructor arguments and VecNormalize options;
2. :meth:`~Experiment.continue_from`: a saved model to continue, with its VecNormalize
   statistics and replay buffer if found beside it; refused if another algorithm saved it;
3. :meth:`~Experiment.make_env`: threads, seeding, the training VecEnv
   (:func:`pdr_gym.agents.common.make_vec_env`; SB3's evaluation env for other env ids);
   before any run folder exists, so that bad env options leave nothing behind;
4. :meth:`~Experiment.setup`: VecMonitor (``monitor.csv`` in the run folder, appended to
   when resuming), VecNormalize, the model (new, with the residual output at zero, or
   loaded), the logger (stdout, ``progress.csv``, TensorBoard);
5. :meth:`~Experiment.callbacks`: checkpoints, evaluation on the validation trajectories
   (:class:`pdr_gym.agents.callbacks.ValidationCallback`);
6. :meth:`~Experiment.learn`: Ctrl-C, SIGTERM and SIGHUP stop training cleanly (for SAC
   and TD3 never between a step's count and the store of its transitions:
   :mod:`pdr_gym.agents.stop_signals`);
7. :meth:`~Experiment.save`: the model, its VecNormalize statistics and replay buffer,
   written with the stop signals ignored; :meth:`~Experiment.close`.
"""

from __future__ import annotations

import csv
import shutil
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch as th
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, ConvertCallback, EvalCallback
from stable_baselines3.common.logger import CSVOutputFormat, HumanOutputFormat, Logger, make_output_format
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from pdr_gym.agents.callbacks import ValidationCallback
from pdr_gym.agents.common import (
    ALGOS,
    OFF_POLICY,
    algo_defaults,
    companion_paths,
    load_hyperparams,
    make_eval_env,
    make_vec_env,
    resolve_hyperparams,
)
from pdr_gym.agents.residual import zero_init_residual
from pdr_gym.agents.stop_signals import STOP_SIGNALS, StepWindow, held_signals, no_interrupt, stop_signals_interrupt
from pdr_gym.config import config_file
from pdr_gym.envs import ENV_ID, ENV_VERSIONS, resolve_env_kwargs
from pdr_gym.envs.core import validation_seeds
from pdr_gym.errors import ConfigError
from pdr_gym.pretrained import saved_algorithm

__all__ = ["Experiment", "EVAL_SEED", "STOP_SIGNALS", "latest_model", "save_run"]

#: Seed of the evaluation robots' own randomness (fixed: the same validation conditions for every training seed).
EVAL_SEED = 0

#: What SB3 raises when the hyperparameters do not fit the algorithm or the saved model (a configuration error).
_REJECTED = (TypeError, ValueError, KeyError, AssertionError, RuntimeError, AttributeError)


# --------------------------------------------------------------------------- saving
def save_run(model: Any, run_dir: Path, env_id: str, off_policy: bool) -> list[Path]:
    """Write ``<env>.zip``, ``vecnormalize.pkl`` (if normalising) and ``replay_buffer.pkl`` (off-policy)."""
    model_path = run_dir / f"{env_id}.zip"
    vecnorm_path, buffer_path = companion_paths(model_path)
    with no_interrupt():
        model.save(str(model_path))
        written = [model_path]
        if model.get_vec_normalize_env() is not None:
            model.get_vec_normalize_env().save(str(vecnorm_path))
            written.append(vecnorm_path)
        if off_policy and getattr(model, "replay_buffer", None) is not None:
            model.save_replay_buffer(str(buffer_path))
            written.append(buffer_path)
    return written


def latest_model(run_dir: Path, env_id: str) -> Path:
    """The newest model of a run: the final/interrupted ``<env>.zip`` or the latest checkpoint, by modification time."""
    candidates = [p for p in (run_dir / f"{env_id}.zip", *run_dir.glob("rl_model_*_steps.zip")) if p.is_file()]
    if not candidates:
        raise ConfigError(f"--resume: run {str(run_dir)!r} has no saved model ({env_id}.zip or rl_model_<N>_steps.zip)")
    return max(candidates, key=lambda p: p.stat().st_mtime)


def _callback_list(callback: Any) -> list[BaseCallback]:
    """``learn``'s ``callback`` argument (None, a callback, a list of them) as a list."""
    if callback is None:
        return []
    if isinstance(callback, list):
        return list(callback)
    return [callback if isinstance(callback, BaseCallback) else ConvertCallback(callback)]


# --------------------------------------------------------------------------- wrappers and logging
class _WholeCheckpoints(CheckpointCallback):
    """SB3's checkpoints, written with the stop signals held: a signal mid-write truncated the zip and crashed the run."""

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq:
            return True
        with held_signals():
            return super()._on_step()


class _WholeEvaluations(EvalCallback):
    """SB3's EvalCallback (envs other than PDR-Track): an evaluation and its files, with the stop signals held."""

    def _on_step(self) -> bool:
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return super()._on_step()
        with held_signals():
            return super()._on_step()


class _SaveBestVecNormalize(BaseCallback):
    """Called by EvalCallback on a new best model (envs other than PDR-Track-v0): keep its normalisation."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path

    def _on_step(self) -> bool:
        vec_normalize = self.model.get_vec_normalize_env()
        if vec_normalize is not None:
            vec_normalize.save(str(self.path))
        return True


def _normalize(venv: VecEnv, norm_kwargs: dict[str, Any] | None, stats: Path | None, eval_env: bool) -> VecEnv:
    """VecNormalize ``venv`` if the hyperparameters say so (from ``stats`` when resuming)."""
    if norm_kwargs is None:
        return venv
    if stats is not None:
        venv = VecNormalize.load(str(stats), venv)
    else:
        venv = VecNormalize(venv, **norm_kwargs)
    if eval_env:  # frozen statistics (synced from training by EvalCallback), true rewards
        venv.training = False
        venv.norm_reward = False
    else:
        venv.training = True
    return venv


class _AppendingCSV(CSVOutputFormat):
    """SB3's CSV logger, continuing an existing ``progress.csv`` (a resumed run) instead of overwriting it."""

    def __init__(self, filename: str) -> None:
        old = Path(filename).read_text() if Path(filename).is_file() else ""
        super().__init__(filename)
        if old.strip():
            self.file.write(old if old.endswith("\n") else old + "\n")
            self.file.flush()
            self.keys = next(csv.reader([old.splitlines()[0]]))


def _make_logger(run_dir: Path | None, tensorboard_log: str, algo: str, verbose: int, append: bool) -> Logger:
    """stdout (verbose >= 1), ``progress.csv`` in the run folder, TensorBoard in ``-tb/<algo>/<run>``.

    Without a run folder (a tuning trial): stdout only (verbose >= 1), no file and no folder anywhere.
    """
    if run_dir is None:
        return Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose >= 1 else [])
    formats = [_AppendingCSV(str(run_dir / "progress.csv")) if append else make_output_format("csv", str(run_dir))]
    if verbose >= 1:
        formats.insert(0, make_output_format("stdout", str(run_dir)))
    if tensorboard_log:
        tb_dir = Path(tensorboard_log) / algo / run_dir.name
        formats.append(make_output_format("tensorboard", str(tb_dir)))
    return Logger(folder=str(run_dir), output_formats=formats)


def _monitor(venv: VecEnv, run_dir: Path | None, env_id: str, append: bool) -> VecMonitor:
    """VecMonitor writing ``monitor.csv`` in the run folder (appended to when resuming); no file without one."""
    mon = VecMonitor(venv)
    if run_dir is not None:
        mon.results_writer = ResultsWriter(str(run_dir), header={"t_start": mon.t_start, "env_id": env_id},
                                           override_existing=not (append and (run_dir / "monitor.csv").is_file()))
    return mon


# --------------------------------------------------------------------------- the experiment
class Experiment:
    """One training run of ``algo`` on ``env_id`` (see the module docstring for its steps).

    Args:
        seed: seed of the agent and the training environments.
        device: PyTorch device of the model.
        verbose: 0 quiet, 1 progress (SB3's and this class's messages), 2 debug.
        num_threads: PyTorch CPU threads set by :meth:`make_env` (None or < 1: left as they are).
    """

    def __init__(self, algo: str, env_id: str = ENV_ID, *, seed: int = 0, device: str = "auto", verbose: int = 1,
                 num_threads: int | None = None) -> None:
        if algo not in ALGOS:
            raise ConfigError(f"algorithm {algo!r} is not one of {', '.join(sorted(ALGOS))}")
        self.algo, self.env_id = algo, env_id
        self.seed, self.device, self.verbose, self.num_threads = seed, device, verbose, num_threads
        self.off_policy = algo in OFF_POLICY
        self.log = print if verbose >= 1 else (lambda *a, **k: None)
        # 1. hyperparameters
        self.conf_file: Path | None = None
        self.where = ""
        self.hyperparams: dict[str, Any] = {}
        self.algo_kwargs: dict[str, Any] = {}
        self.norm_kwargs: dict[str, Any] | None = None
        self.n_timesteps = 0
        self.n_envs = 1
        self.env_kwargs: dict[str, Any] = {}
        # 2. the model to continue from
        self.trained_agent: Path | None = None
        self.same_run = False
        self.vecnorm_stats: Path | None = None
        self.replay_buffer: Path | None = None
        # 3.-7.
        self.env: VecEnv | None = None
        self.window: StepWindow | None = None
        self.eval_env: VecEnv | None = None
        self.run_dir: Path | None = None
        self.append = False
        self.model: Any = None
        self.train_seconds = 0.0
        self.steps_done = 0
        self._own_logger = False
        self._closed = False

    # ------------------------------------------------------------------ 1. hyperparameters
    def read_hyperparams(self, conf_file: str | Path | None, *, n_envs: int | None = None,
                         n_timesteps: int | None = None, env_kwargs: Mapping[str, Any] | None = None) -> Path:
        """The ``env_id`` section of ``conf_file`` (default: the shipped ``configs/agents/<algo>.yaml``),
        then :meth:`configure` with the overrides; returns the file."""
        conf = Path(conf_file) if conf_file else config_file("agents", f"{self.algo}.yaml")
        if not conf.is_file():
            raise ConfigError(f"-conf/--conf-file: hyperparameter file {str(conf)!r} does not exist")
        self.conf_file = conf
        self.configure(load_hyperparams(conf, self.env_id, self.algo), f"{conf} [{self.env_id}]",
                       n_envs=n_envs, n_timesteps=n_timesteps, env_kwargs=env_kwargs)
        return conf

    def configure(self, hyperparams: Mapping[str, Any], where: str, *, n_envs: int | None = None,
                  n_timesteps: int | None = None, env_kwargs: Mapping[str, Any] | None = None) -> None:
        """A zoo hyperparameter section (``where`` names it in errors), the overrides on top, checked and resolved.

        ``env_kwargs`` go over the section's ``env_kwargs``. Sets :attr:`hyperparams` (the
        section as trained, for ``config.yml``), :attr:`algo_kwargs`, :attr:`norm_kwargs`,
        :attr:`n_timesteps`, :attr:`n_envs`, :attr:`env_kwargs`.
        """
        hp = dict(hyperparams)
        if n_envs is not None:
            hp["n_envs"] = n_envs
        if n_timesteps is not None:
            hp["n_timesteps"] = n_timesteps
        total = int(hp.get("n_timesteps", 0))
        if total <= 0:
            raise ConfigError(f"{where}: no n_timesteps > 0 (set it in the file or with -n)")
        hp.setdefault("policy", "MlpPolicy")
        envs = int(hp.setdefault("n_envs", 1))
        if envs < 1:
            raise ConfigError(f"{where}: n_envs must be >= 1, got {envs}")
        file_env_kwargs = hp.get("env_kwargs") or {}
        if not isinstance(file_env_kwargs, dict):
            raise ConfigError(f"{where}: env_kwargs must be a mapping, got {file_env_kwargs!r}")
        self.env_kwargs = {**file_env_kwargs, **dict(env_kwargs or {})}
        if self.env_id in ENV_VERSIONS:  # the version's defaults made explicit: the run's record says what it trained on
            self.env_kwargs = resolve_env_kwargs(self.env_id, self.env_kwargs)
        hp["env_kwargs"] = self.env_kwargs
        self.algo_kwargs, self.norm_kwargs = resolve_hyperparams(hp, self.algo, where)
        self.hyperparams, self.where, self.n_timesteps, self.n_envs = hp, where, total, envs

    def resolved_section(self) -> dict[str, Any]:
        """SB3's defaults with the section on top: everything the run trains with, usable with ``-conf``."""
        return {**algo_defaults(self.algo), **self.hyperparams}

    # ------------------------------------------------------------------ 2. the model to continue from
    def continue_from(self, model_path: str | Path, same_run: bool = False) -> None:
        """Continue the saved model ``model_path``: in a new run (``-i``), or its own run goes on (``same_run``,
        ``--resume``: the saved model's own hyperparameters, step count and logs)."""
        path = Path(model_path)
        if not same_run and (path.suffix != ".zip" or not path.is_file()):
            raise ConfigError(f"-i/--trained-agent: {str(path)!r} is not a saved model (.zip file)")
        saved_by = saved_algorithm(path)
        if saved_by is not None and saved_by != self.algo:
            raise ConfigError(f"-i/--trained-agent: {str(path)!r} holds a {saved_by.upper()} model, not "
                              f"{self.algo.upper()}; use --algo {saved_by}")
        vecnorm, buffer = companion_paths(path)
        self.vecnorm_stats = vecnorm if vecnorm.is_file() else None
        self.replay_buffer = buffer if buffer.is_file() else None
        if self.norm_kwargs is not None and self.vecnorm_stats is None:
            print(f"warning: no VecNormalize statistics next to {path}; starting them afresh", file=sys.stderr)
        if self.off_policy and self.replay_buffer is None:
            print(f"warning: no replay buffer next to {path}; starting with an empty one", file=sys.stderr)
        self.trained_agent, self.same_run = path, same_run

    # ------------------------------------------------------------------ 3. environments
    def make_env(self, eval_freq: int = -1, eval_episodes: int = 1) -> VecEnv:
        """Threads, seeding, the training VecEnv (not yet monitored or normalised; bad env options raise here).

        For env ids other than ``PDR-Track-v0`` with ``eval_freq > 0``, also SB3's evaluation env.
        """
        if self.num_threads is not None and self.num_threads > 0:
            th.set_num_threads(self.num_threads)
        set_random_seed(self.seed)
        self.env = make_vec_env(self.env_id, self.n_envs, self.seed, self.env_kwargs)
        if eval_freq > 0 and self.env_id not in ENV_VERSIONS:  # other envs: SB3's EvalCallback on gym.make
            self.eval_env = make_eval_env(self.env_id, EVAL_SEED, self.env_kwargs, eval_episodes)
        return self.env

    # ------------------------------------------------------------------ 4. wrappers, model, logger
    def setup(self, run_dir: Path | None = None, *, append: bool = False, new_run: bool = False,
              residual_init: str = "zero", tensorboard_log: str = "") -> Any:
        """VecMonitor and VecNormalize on the environments, then the model, then (with a run folder) the logger.

        ``run_dir``: the run folder (``monitor.csv``, ``progress.csv``, TensorBoard); None
        for none (a tuning trial). ``append``: continue its logs (a resumed run).
        ``new_run``: the folder was made for this run, so it is removed again if the
        model cannot be made (nothing ran). ``residual_init``: ``"zero"`` starts a new
        policy exactly at the baseline. Returns the model.
        """
        assert self.env is not None, "make_env() first"
        self.run_dir, self.append = run_dir, append
        self.env = _normalize(_monitor(self.env, run_dir, self.env_id, append), self.norm_kwargs, self.vecnorm_stats,
                              eval_env=False)
        if self.off_policy:  # a stop signal waits for the step's transitions to be stored (stop_signals)
            self.env = self.window = StepWindow(self.env)
        if self.eval_env is not None:
            self.eval_env = _normalize(VecMonitor(self.eval_env), self.norm_kwargs, None, eval_env=True)
        self.model = self._create_model(residual_init, new_run)
        # always our logger: without one SB3 makes an empty folder /tmp/SB3-<date> for every learn() (a tuning trial)
        self.model.set_logger(_make_logger(run_dir, tensorboard_log, self.algo, self.verbose, append=append))
        self._own_logger = True
        return self.model

    def _create_model(self, residual_init: str, new_run: bool) -> Any:
        resume, cls = self.trained_agent, ALGOS[self.algo]
        common = dict(seed=self.seed, verbose=self.verbose, device=self.device)
        try:
            if resume is None:
                model = cls(env=self.env, **common, **self.algo_kwargs)
            elif self.same_run:  # the same run goes on: the saved model's own hyperparameters
                model = cls.load(str(resume), env=self.env, device=self.device, verbose=self.verbose)
            else:  # the file's hyperparameters on the saved model (None means "SB3's default": keep the model's)
                overrides = {k: v for k, v in self.algo_kwargs.items()
                             if k not in ("policy", "policy_kwargs") and v is not None}
                model = cls.load(str(resume), env=self.env, **common, **overrides)
        except _REJECTED as exc:
            self.close()
            if new_run and self.run_dir is not None:
                shutil.rmtree(self.run_dir, ignore_errors=True)  # nothing ran: leave no half-made run behind
            what = (f"-i/--trained-agent: cannot continue {self.algo} from {resume}" if resume
                    else f"{self.algo} rejected the hyperparameters of {self.where}")
            raise ConfigError(f"{what}: {type(exc).__name__}: {exc}") from exc
        if resume is None:
            if residual_init == "zero":
                zero_init_residual(model)
        else:
            self.log(f"Continuing {resume} from {model.num_timesteps} timesteps")
            if self.off_policy and self.replay_buffer is not None:
                model.load_replay_buffer(str(self.replay_buffer))
                self.log(f"Loaded replay buffer {self.replay_buffer} ({model.replay_buffer.size()} transitions)")
        return model

    # ------------------------------------------------------------------ 5. callbacks
    def callbacks(self, eval_freq: int, eval_episodes: int, save_freq: int = -1) -> list[BaseCallback]:
        """Checkpoints every ``save_freq`` timesteps (with VecNormalize statistics and replay buffer), and
        evaluations every ``eval_freq`` timesteps on ``eval_episodes`` validation trajectories (never the test
        set; also at the start and the end), keeping ``best_model.zip`` in the run folder."""
        assert self.run_dir is not None, "callbacks write into the run folder: setup(run_dir) first"
        out: list[BaseCallback] = []
        if save_freq > 0:
            out.append(_WholeCheckpoints(
                save_freq=max(save_freq // self.n_envs, 1), save_path=str(self.run_dir), name_prefix="rl_model",
                save_replay_buffer=True, save_vecnormalize=True, verbose=self.verbose,
            ))
        if eval_freq > 0 and self.env_id in ENV_VERSIONS:
            out.append(ValidationCallback(self.env_kwargs, validation_seeds(eval_episodes), eval_freq, self.run_dir,
                                          eval_seed=EVAL_SEED, resume=self.append, verbose=self.verbose))
        elif self.eval_env is not None:
            out.append(_WholeEvaluations(
                self.eval_env, n_eval_episodes=eval_episodes, eval_freq=max(eval_freq // self.n_envs, 1),
                log_path=str(self.run_dir), best_model_save_path=str(self.run_dir), deterministic=True,
                verbose=self.verbose,
                callback_on_new_best=_SaveBestVecNormalize(companion_paths(self.run_dir / "best_model.zip")[0]),
            ))
        return out

    # ------------------------------------------------------------------ 6. learn
    def learn(self, steps: int, callback: Any = None, *, progress: bool = False, interruptible: bool = True) -> bool:
        """Train ``steps`` timesteps more (a continued model counts on from its own step count).

        ``interruptible``: Ctrl-C, SIGTERM and SIGHUP end training (in the main thread), the
        model stays as it is for :meth:`save`, and the result is True (interrupted). Without
        it a ``KeyboardInterrupt`` propagates (a tuning trial: Optuna marks it FAIL).
        Sets :attr:`train_seconds` and :attr:`steps_done`.
        """
        model = self.model
        start = model.num_timesteps
        kwargs: dict[str, Any] = dict(callback=callback, progress_bar=progress,
                                      reset_num_timesteps=self.trained_agent is None)
        if self.run_dir is not None:  # TensorBoard's run name: the run folder's
            kwargs["tb_log_name"] = self.run_dir.name
        interrupted = False
        t0 = time.perf_counter()
        if interruptible:
            window = self.window
            if window is not None:
                kwargs["callback"] = CallbackList([*_callback_list(callback), window.callback()])
            try:
                with stop_signals_interrupt(window):
                    model.learn(steps, **kwargs)
                    if window is not None:
                        window.close_window()  # a signal held after the last step's store: still a stop
            except KeyboardInterrupt:
                interrupted = True
        else:
            model.learn(steps, **kwargs)
        self.train_seconds = time.perf_counter() - t0
        self.steps_done = model.num_timesteps - start
        return interrupted

    # ------------------------------------------------------------------ 7. save, close
    def save(self) -> list[Path]:
        """The final (or interrupted) model, its VecNormalize statistics and replay buffer, in the run folder."""
        assert self.run_dir is not None, "save() writes into the run folder"
        return save_run(self.model, self.run_dir, self.env_id, self.off_policy)

    def close(self) -> None:
        """Close the logger (if this experiment made it) and the environments; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._own_logger and self.model is not None:
                self.model.logger.close()
        finally:
            for env in (self.env, self.eval_env):
                if env is not None:
                    env.close()
