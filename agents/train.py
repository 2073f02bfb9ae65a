"""Train a residual RL agent on ``PDR-Track-v0`` with Stable-Baselines3 (rl-baselines3-zoo flags).

The agent adds a residual force to the fuzzy baseline; its output layer starts
at zero (see :mod:`pdr_gym.agents.residual`), so training starts from the baseline.
One run, read top to bottom in :func:`main`:

1. hyperparameters: ``configs/agents/<algo>.yaml`` (or ``-conf``), section ``--env``,
   overridden by the command line (``-n``, ``--n-envs``, ``--env-kwargs``);
2. environments: ``--n-envs`` robots in one :class:`~pdr_gym.envs.sb3.PDRTrackSB3VecEnv`
   (VecMonitor, VecNormalize if ``normalize``); evaluation on the fixed
   **validation** trajectories (:func:`pdr_gym.envs.core.validation_seeds`, never
   the test set) by :class:`pdr_gym.agents.callbacks.ValidationCallback`, with the
   training run's current observation normalisation;
3. the run folder ``<log-folder>/<algo>/<env>_<k>`` with ``config.yml`` (everything
   needed to reproduce the run) and ``args.yml``;
4. the model: new (then zero residual output), continued from a model with ``-i``
   (a new run folder, as in the zoo), or resumed in its own run folder with
   ``--resume <run>`` (same folder, step count, VecNormalize statistics, replay
   buffer, learning-rate schedule and logs, which are appended to);
5. ``learn`` with checkpoints and evaluations (at the start, every ``--eval-freq``
   steps and at the end, so ``best_model.zip`` always exists); Ctrl-C, SIGTERM or
   SIGHUP stop it cleanly and print the ``--resume`` command that continues it;
6. the final model ``<env>.zip``, ``vecnormalize.pkl``, ``replay_buffer.pkl``.

Files of a run::

    config.yml  args.yml  progress.csv  monitor.csv        # what ran, learning curves
    rl_model_<N>_steps.zip  rl_model_vecnormalize_<N>_steps.pkl  rl_model_replay_buffer_<N>_steps.pkl
    best_model.zip  best_model_vecnormalize.pkl  evaluations.npz   # best on validation; its history
    <env>.zip  vecnormalize.pkl  replay_buffer.pkl          # final (or at Ctrl-C)

Examples::

    python -m pdr_gym.agents.train --algo ppo                        # defaults of configs/agents/ppo.yaml
    python -m pdr_gym.agents.train --algo sac -n 100000 --seed 1 -tb runs/tb -P
    python -m pdr_gym.agents.train --algo td3 --env-kwargs residual_scale:5.0 n_via_points:3
    python -m pdr_gym.agents.train --algo ppo --env-kwargs '{trajectory: paper, baseline: pd}'
    python -m pdr_gym.agents.train --algo ppo -i logs/ppo/PDR-Track-v0_1/PDR-Track-v0.zip -n 50000   # continue, new run
    python -m pdr_gym.agents.train --resume logs/ppo/PDR-Track-v0_1             # finish an interrupted run
    python -m pdr_gym.agents.train --algo ppo -conf logs/ppo/PDR-Track-v0_1/config.yml --seed 0       # reproduce

Exit status: 0 done, 130 interrupted (everything saved), 2 bad arguments or configuration.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch as th
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback
from stable_baselines3.common.logger import CSVOutputFormat, Logger, make_output_format
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from pdr_gym.agents.callbacks import ValidationCallback
from pdr_gym.agents.common import (
    ALGOS,
    OFF_POLICY,
    StoreEnvKwargs,
    algo_defaults,
    companion_paths,
    load_hyperparams,
    make_eval_env,
    make_vec_env,
    new_run_dir,
    package_versions,
    resolve_hyperparams,
    to_yaml_safe,
)
from pdr_gym.agents.residual import zero_init_residual
from pdr_gym.config import config_file
from pdr_gym.envs import ENV_ID
from pdr_gym.envs.core import validation_seeds
from pdr_gym.errors import ConfigError, PDRError
from pdr_gym.pretrained import saved_algorithm

__all__ = ["main", "build_parser", "EVAL_SEED", "STOP_SIGNALS", "latest_model"]

#: Seed of the evaluation robots' own randomness (fixed: the same validation conditions for every training seed).
EVAL_SEED = 0

#: Signals that stop training cleanly (model saved, resume command printed), besides SIGINT (Ctrl-C).
STOP_SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


# --------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-train",
        description="Train a residual RL agent (PPO, SAC, TD3) on top of the fuzzy baseline of PDR-Track-v0.",
        epilog="Example: pdr-train --algo ppo -n 200000 --env-kwargs residual_scale:5.0",
    )
    p.add_argument("--algo", default=None, choices=sorted(ALGOS), help="RL algorithm (required unless --resume)")
    p.add_argument("--env", default=ENV_ID, help="environment id (default: %(default)s)")
    p.add_argument("-n", "--n-timesteps", type=int, default=None,
                   help="timesteps to train, >= 1 (default: the hyperparameter file's n_timesteps); with -i or "
                        "--resume, timesteps more (default for --resume: what the run has left)")
    p.add_argument("--seed", type=int, default=0, help="random seed of agent and environments (default: %(default)s)")
    p.add_argument("--env-kwargs", nargs="+", action=StoreEnvKwargs, default={}, metavar="KEY:VALUE",
                   help="environment keyword arguments, key:value pairs (values are YAML; None = null) "
                        "or one YAML/JSON mapping; override the file's env_kwargs")
    p.add_argument("-conf", "--conf-file", default=None,
                   help="hyperparameter YAML file, zoo format (default: the shipped configs/agents/<algo>.yaml)")
    p.add_argument("--eval-freq", type=int, default=25_000,
                   help="evaluate every N timesteps on the validation trajectories (also at the start and the end "
                        "of the run), -1 disables (default: %(default)s)")
    p.add_argument("--eval-episodes", type=int, default=20,
                   help="validation trajectories per evaluation, one episode each (default: %(default)s)")
    p.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N timesteps, -1 disables (default: %(default)s)")
    p.add_argument("-f", "--log-folder", default="logs", help="root folder of the runs (default: %(default)s)")
    p.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard log folder (default: none)")
    p.add_argument("--n-envs", type=int, default=None, help="number of training robots (overrides the file's n_envs)")
    p.add_argument("-P", "--progress", action="store_true", help="show a progress bar (tqdm + rich)")
    p.add_argument("--device", default="auto", help="PyTorch device: auto, cpu, cuda (default: %(default)s)")
    p.add_argument("--num-threads", type=int, default=1,
                   help="PyTorch CPU threads, -1 = PyTorch's default (default: %(default)s: with these small networks "
                        "more threads do not help, and on a busy 2-core machine they slowed SAC and PPO down 3-20x)")
    p.add_argument("-i", "--trained-agent", default="",
                   help="continue training this .zip in a new run folder, counting on from its timesteps (its "
                        "VecNormalize stats and replay buffer are loaded if found next to it)")
    p.add_argument("--resume", default="", metavar="RUN_DIR",
                   help="resume an interrupted run in its own folder: its latest model, VecNormalize stats, replay "
                        "buffer and settings; logs are appended (the command pdr-train prints when stopped)")
    p.add_argument("--verbose", type=int, default=None, choices=(0, 1, 2),
                   help="0 quiet, 1 progress, 2 debug (default: 1; with --resume, the run's own)")
    p.add_argument("--residual-init", choices=("zero", "none"), default="zero",
                   help="zero: the new policy outputs exactly the baseline (zero residual); none: SB3's initialisation")
    return p


# --------------------------------------------------------------------------- callbacks and saving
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


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")


@contextlib.contextmanager
def _stop_signals_interrupt() -> Iterator[None]:
    """While training, SIGTERM and SIGHUP stop it as Ctrl-C does (the model is saved, not lost)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _raise_interrupt) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def _no_interrupt() -> Iterator[None]:
    """Ignore Ctrl-C, SIGTERM and SIGHUP while files are written (a second signal would truncate them)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, *STOP_SIGNALS)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def save_run(model: Any, run_dir: Path, env_id: str, off_policy: bool) -> list[Path]:
    """Write ``<env>.zip``, ``vecnormalize.pkl`` (if normalising) and ``replay_buffer.pkl`` (off-policy)."""
    model_path = run_dir / f"{env_id}.zip"
    vecnorm_path, buffer_path = companion_paths(model_path)
    with _no_interrupt():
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


def _make_logger(run_dir: Path, tensorboard_log: str, algo: str, verbose: int, append: bool) -> Logger:
    """stdout (verbose >= 1), ``progress.csv`` in the run folder, TensorBoard in ``-tb/<algo>/<run>``."""
    formats = [_AppendingCSV(str(run_dir / "progress.csv")) if append else make_output_format("csv", str(run_dir))]
    if verbose >= 1:
        formats.insert(0, make_output_format("stdout", str(run_dir)))
    if tensorboard_log:
        tb_dir = Path(tensorboard_log) / algo / run_dir.name
        formats.append(make_output_format("tensorboard", str(tb_dir)))
    return Logger(folder=str(run_dir), output_formats=formats)


def _monitor(venv: VecEnv, run_dir: Path, env_id: str, append: bool) -> VecMonitor:
    """VecMonitor writing ``monitor.csv`` in the run folder (appended to when resuming)."""
    mon = VecMonitor(venv)
    mon.results_writer = ResultsWriter(str(run_dir), header={"t_start": mon.t_start, "env_id": env_id},
                                       override_existing=not (append and (run_dir / "monitor.csv").is_file()))
    return mon


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (argparse errors exit with status 2 as usual)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.resume and not args.algo:
        parser.error("the following arguments are required: --algo (or --resume RUN_DIR)")
    try:
        return train(args, argv if argv is not None else sys.argv[1:])
    except PDRError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _resumed_args(args: argparse.Namespace) -> tuple[argparse.Namespace, Path, dict[str, Any]]:
    """The settings of the run in ``--resume`` (its config.yml), with this command's -n, -P, --verbose on top."""
    run_dir = Path(args.resume)
    conf_path = run_dir / "config.yml"
    if not conf_path.is_file():
        raise ConfigError(f"--resume: {str(run_dir)!r} is not a pdr-train run folder (no config.yml)")
    conf = yaml.safe_load(conf_path.read_text()) or {}
    saved = dict((conf.get("run") or {}).get("cli_args") or {})
    if not saved or "algo" not in conf:
        raise ConfigError(f"--resume: {str(conf_path)!r} has no run.cli_args (not written by pdr-train)")
    if args.algo and args.algo != conf["algo"]:
        raise ConfigError(f"--resume: the run {str(run_dir)!r} trains {conf['algo']}, not {args.algo}")
    new = argparse.Namespace(**{**vars(build_parser().parse_args(["--algo", conf["algo"]])), **saved})
    new.algo, new.env = conf["algo"], conf["env"]
    new.conf_file = str(conf_path)
    new.env_kwargs = {}  # the section's env_kwargs already hold them
    new.n_timesteps = args.n_timesteps
    new.progress = args.progress or bool(saved.get("progress"))
    new.verbose = args.verbose if args.verbose is not None else saved.get("verbose", 1)
    new.resume = str(run_dir)
    new.trained_agent = ""
    return new, run_dir, conf


def train(args: argparse.Namespace, argv: list[str]) -> int:
    resume_run: Path | None = None
    run_conf: dict[str, Any] = {}
    if args.resume:
        args, resume_run, run_conf = _resumed_args(args)
    elif args.verbose is None:
        args.verbose = 1
    algo, env_id = args.algo, args.env
    off_policy = algo in OFF_POLICY
    log = print if args.verbose >= 1 else (lambda *a, **k: None)
    for flag, value in (("--eval-episodes", args.eval_episodes), ("--n-envs", args.n_envs),
                        ("-n/--n-timesteps", args.n_timesteps)):
        if value is not None and value < 1:
            raise ConfigError(f"{flag} must be >= 1, got {value}")

    # 1. hyperparameters: file section, then the command line on top
    conf_file = Path(args.conf_file) if args.conf_file else config_file("agents", f"{algo}.yaml")
    if not conf_file.is_file():
        raise ConfigError(f"-conf/--conf-file: hyperparameter file {str(conf_file)!r} does not exist")
    hp = load_hyperparams(conf_file, env_id, algo)
    where = f"{conf_file} [{env_id}]"
    if args.n_envs is not None:
        hp["n_envs"] = args.n_envs
    if args.n_timesteps is not None and resume_run is None:
        hp["n_timesteps"] = args.n_timesteps
    n_timesteps = int(hp.get("n_timesteps", 0))
    if n_timesteps <= 0:
        raise ConfigError(f"{where}: no n_timesteps > 0 (set it in the file or with -n)")
    hp.setdefault("policy", "MlpPolicy")
    n_envs = int(hp.setdefault("n_envs", 1))
    if n_envs < 1:
        raise ConfigError(f"{where}: n_envs must be >= 1, got {n_envs}")
    file_env_kwargs = hp.get("env_kwargs") or {}
    if not isinstance(file_env_kwargs, dict):
        raise ConfigError(f"{where}: env_kwargs must be a mapping, got {file_env_kwargs!r}")
    env_kwargs = {**file_env_kwargs, **args.env_kwargs}
    hp["env_kwargs"] = env_kwargs
    algo_kwargs, norm_kwargs = resolve_hyperparams(hp, algo, where)

    # 2. the model to continue from (-i: a new run; --resume: the run's own latest model)
    if resume_run is not None:
        resume: Path | None = latest_model(resume_run, env_id)
    else:
        resume = Path(args.trained_agent) if args.trained_agent else None
        if resume is not None and (resume.suffix != ".zip" or not resume.is_file()):
            raise ConfigError(f"-i/--trained-agent: {str(resume)!r} is not a saved model (.zip file)")
    if resume is not None:
        saved_by = saved_algorithm(resume)
        if saved_by is not None and saved_by != algo:
            raise ConfigError(f"-i/--trained-agent: {str(resume)!r} holds a {saved_by.upper()} model, not {algo.upper()}; "
                              f"use --algo {saved_by}")
    vecnorm_stats = replay_buffer = None
    if resume is not None:
        vecnorm_stats, replay_buffer = companion_paths(resume)
        vecnorm_stats = vecnorm_stats if vecnorm_stats.is_file() else None
        replay_buffer = replay_buffer if replay_buffer.is_file() else None
        if norm_kwargs is not None and vecnorm_stats is None:
            print(f"warning: no VecNormalize statistics next to {resume}; starting them afresh", file=sys.stderr)
        if off_policy and replay_buffer is None:
            print(f"warning: no replay buffer next to {resume}; starting with an empty one", file=sys.stderr)

    # 3. seeding and threads
    if args.num_threads > 0:
        th.set_num_threads(args.num_threads)
    set_random_seed(args.seed)

    # 4. environments (built before the run folder: bad env kwargs leave no empty run behind)
    venv = make_vec_env(env_id, n_envs, args.seed, env_kwargs)
    eval_venv = None
    if args.eval_freq > 0 and env_id != ENV_ID:  # other envs: SB3's EvalCallback on gym.make
        eval_venv = make_eval_env(env_id, EVAL_SEED, env_kwargs, args.eval_episodes)

    # 5. the run folder and what it ran with
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    if resume_run is None:
        run_dir = new_run_dir(args.log_folder, algo, env_id)
        config = {  # top-level algo/env/seed/env_kwargs for readers (pdr_gym.agents.evaluation), then a hyperparameter file
            "algo": algo, "env": env_id, "seed": args.seed, "n_timesteps": n_timesteps, "n_envs": n_envs,
            "env_kwargs": to_yaml_safe(env_kwargs),
            env_id: to_yaml_safe({**algo_defaults(algo), **hp}),  # the resolved section: usable with -conf
            "run": to_yaml_safe({
                "conf_file": str(conf_file), "trained_agent": args.trained_agent or None,
                "residual_init": args.residual_init if resume is None else "resumed",
                "command": ["pdr-train", *argv], "cli_args": vars(args),
                "versions": package_versions(), "started": started,
            }),
        }
        with (run_dir / "args.yml").open("w") as fh:
            yaml.safe_dump(to_yaml_safe(vars(args)), fh, sort_keys=True)
    else:
        run_dir = resume_run
        config = run_conf
        config["run"].setdefault("resumed", []).append(to_yaml_safe(
            {"command": ["pdr-train", *argv], "model": str(resume), "started": started, "versions": package_versions()}))
    with (run_dir / "config.yml").open("w") as fh:
        fh.write(f"# Reproduce: pdr-train --algo {algo} --env {env_id} --seed {args.seed} -conf {run_dir / 'config.yml'}\n")
        yaml.safe_dump(config, fh, sort_keys=False)
    log(f"Run folder: {run_dir}")

    appending = resume_run is not None
    venv = _monitor(venv, run_dir, env_id, appending)  # -> monitor.csv
    venv = _normalize(venv, norm_kwargs, vecnorm_stats, eval_env=False)
    if eval_venv is not None:
        eval_venv = _normalize(VecMonitor(eval_venv), norm_kwargs, None, eval_env=True)

    # 6. the model: new, with the residual output at zero, or continued from -i / --resume
    common = dict(seed=args.seed, verbose=args.verbose, device=args.device)
    try:
        if resume is None:
            model = ALGOS[algo](env=venv, **common, **algo_kwargs)
        elif resume_run is not None:  # the same run goes on: the saved model's own hyperparameters
            model = ALGOS[algo].load(str(resume), env=venv, device=args.device, verbose=args.verbose)
        else:  # the file's hyperparameters on the saved model (None means "SB3's default": keep the model's)
            overrides = {k: v for k, v in algo_kwargs.items() if k not in ("policy", "policy_kwargs") and v is not None}
            model = ALGOS[algo].load(str(resume), env=venv, **common, **overrides)
    except (TypeError, ValueError, KeyError, AssertionError, RuntimeError, AttributeError) as exc:
        for env in (venv, eval_venv):
            if env is not None:
                env.close()
        if resume_run is None:
            shutil.rmtree(run_dir, ignore_errors=True)  # nothing ran: leave no half-made run behind
        what = (f"-i/--trained-agent: cannot continue {algo} from {resume}" if resume
                else f"{algo} rejected the hyperparameters of {where}")
        raise ConfigError(f"{what}: {type(exc).__name__}: {exc}") from exc
    if resume is None:
        if args.residual_init == "zero":
            zero_init_residual(model)
    else:
        log(f"Continuing {resume} from {model.num_timesteps} timesteps")
        if off_policy and replay_buffer is not None:
            model.load_replay_buffer(str(replay_buffer))
            log(f"Loaded replay buffer {replay_buffer} ({model.replay_buffer.size()} transitions)")
    model.set_logger(_make_logger(run_dir, args.tensorboard_log, algo, args.verbose, append=appending))

    if resume_run is not None:  # how far the run still has to go
        more = args.n_timesteps if args.n_timesteps is not None else n_timesteps - model.num_timesteps
        if more <= 0:
            log(f"Run {run_dir} is complete ({model.num_timesteps} of {n_timesteps} timesteps); -n N trains N more")
            venv.close()
            return 0
        learn_steps = more
    else:
        learn_steps = n_timesteps

    # 7. callbacks: checkpoints, evaluation on the validation trajectories (never the test set)
    callbacks: list[BaseCallback] = []
    if args.save_freq > 0:
        callbacks.append(CheckpointCallback(
            save_freq=max(args.save_freq // n_envs, 1), save_path=str(run_dir), name_prefix="rl_model",
            save_replay_buffer=True, save_vecnormalize=True, verbose=args.verbose,
        ))
    if args.eval_freq > 0 and env_id == ENV_ID:
        callbacks.append(ValidationCallback(env_kwargs, validation_seeds(args.eval_episodes), args.eval_freq, run_dir,
                                            eval_seed=EVAL_SEED, resume=appending, verbose=args.verbose))
    elif eval_venv is not None:
        callbacks.append(EvalCallback(
            eval_venv, n_eval_episodes=args.eval_episodes, eval_freq=max(args.eval_freq // n_envs, 1),
            log_path=str(run_dir), best_model_save_path=str(run_dir), deterministic=True, verbose=args.verbose,
            callback_on_new_best=_SaveBestVecNormalize(companion_paths(run_dir / "best_model.zip")[0]),
        ))

    # 8. learn; Ctrl-C, SIGTERM or SIGHUP end training, and the model is saved all the same
    interrupted = False
    start_timesteps = model.num_timesteps
    t0 = time.perf_counter()
    try:
        try:
            with _stop_signals_interrupt():
                model.learn(learn_steps, callback=callbacks, progress_bar=args.progress,
                            reset_num_timesteps=resume is None, tb_log_name=run_dir.name)
        except KeyboardInterrupt:
            interrupted = True
        elapsed = time.perf_counter() - t0
        steps_done = model.num_timesteps - start_timesteps

        # 9. save
        written = save_run(model, run_dir, env_id, off_policy)
    finally:
        model.logger.close()
        venv.close()
        if eval_venv is not None:
            eval_venv.close()
    files = ", ".join(str(p) for p in written)
    if interrupted:
        print(f"\nInterrupted at {model.num_timesteps} timesteps: saved {files}. "
              f"Continue with: pdr-train --resume {run_dir.resolve()}", file=sys.stderr)
        return 130
    log(f"Trained {steps_done} timesteps in {elapsed:.1f} s ({60 * steps_done / max(elapsed, 1e-9):.0f} timesteps/min), "
        f"now at {model.num_timesteps}; saved {files}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
