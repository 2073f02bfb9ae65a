"""Train a residual RL agent on ``PDR-Track-v0`` with Stable-Baselines3 (rl-baselines3-zoo flags).

The agent adds a residual force to the fuzzy baseline; its output layer starts
at zero (see :mod:`pdr_gym.agents.residual`), so training starts from the baseline.
One run, read top to bottom in :func:`train`, each step a method of
:class:`pdr_gym.agents.experiment.Experiment` (which every ``pdr-tune`` trial trains with too):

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
import sys
import time
from pathlib import Path
from typing import Any

import yaml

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
    add_progress,
    add_seed,
    add_verbose,
    require_algo,
    run_cli,
)
from pdr_gym.agents.common import new_run_dir, package_versions, to_yaml_safe
from pdr_gym.agents.experiment import EVAL_SEED, STOP_SIGNALS, Experiment, latest_model
from pdr_gym.errors import ConfigError

__all__ = ["main", "build_parser", "EVAL_SEED", "STOP_SIGNALS", "latest_model"]


# --------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-train",
        description="Train a residual RL agent (PPO, SAC, TD3) on top of the fuzzy baseline of PDR-Track-v0.",
        epilog="Example: pdr-train --algo ppo -n 200000 --env-kwargs residual_scale:5.0",
    )
    add_algo(p, unless="--resume")
    add_env(p)
    add_n_timesteps(p, "timesteps to train, >= 1 (default: the hyperparameter file's n_timesteps); with -i or "
                       "--resume, timesteps more (default for --resume: what the run has left)")
    add_seed(p, "random seed of agent and environments")
    add_env_kwargs(p, "override the file's env_kwargs")
    add_conf_file(p, "hyperparameter YAML file, zoo format", "the shipped configs/agents/<algo>.yaml")
    p.add_argument("--eval-freq", type=int, default=25_000,
                   help="evaluate every N timesteps on the validation trajectories (also at the start and the end "
                        "of the run), -1 disables (default: %(default)s)")
    add_eval_episodes(p, 20, "validation trajectories per evaluation, one episode each")
    p.add_argument("--save-freq", type=int, default=-1, help="checkpoint every N timesteps, -1 disables (default: %(default)s)")
    add_log_folder(p, "root folder of the runs")
    p.add_argument("-tb", "--tensorboard-log", default="", help="TensorBoard log folder (default: none)")
    add_n_envs(p, "number of training robots")
    add_progress(p)
    add_device(p)
    add_num_threads(p, "with these small networks more threads do not help, and on a busy 2-core machine they "
                       "slowed SAC and PPO down 3-20x")
    p.add_argument("-i", "--trained-agent", default="",
                   help="continue training this .zip in a new run folder, counting on from its timesteps (its "
                        "VecNormalize stats and replay buffer are loaded if found next to it)")
    p.add_argument("--resume", default="", metavar="RUN_DIR",
                   help="resume an interrupted run in its own folder: its latest model, VecNormalize stats, replay "
                        "buffer and settings; logs are appended (the command pdr-train prints when stopped)")
    add_verbose(p, "0 quiet, 1 progress, 2 debug", default=None, default_text="1; with --resume, the run's own")
    p.add_argument("--residual-init", choices=("zero", "none"), default="zero",
                   help="zero: the new policy outputs exactly the baseline (zero residual); none: SB3's initialisation")
    return p


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (argparse errors exit with status 2 as usual)."""
    return run_cli(_main, argv, None)  # "error: ..." (pdr-sweep reads its jobs' logs for it)


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.resume:
        require_algo(parser, args, "--resume RUN_DIR")
    return train(args, argv if argv is not None else sys.argv[1:])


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


def _write_run_files(exp: Experiment, args: argparse.Namespace, argv: list[str], resume_run: Path | None,
                     run_conf: dict[str, Any]) -> Path:
    """The run folder (new, or the resumed run's own) with ``config.yml`` (and ``args.yml`` for a new run)."""
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    if resume_run is None:
        run_dir = new_run_dir(args.log_folder, exp.algo, exp.env_id)
        config = {  # top-level algo/env/seed/env_kwargs for readers (pdr_gym.agents.evaluation), then a hyperparameter file
            "algo": exp.algo, "env": exp.env_id, "seed": args.seed, "n_timesteps": exp.n_timesteps,
            "n_envs": exp.n_envs, "env_kwargs": to_yaml_safe(exp.env_kwargs),
            exp.env_id: to_yaml_safe(exp.resolved_section()),  # the resolved section: usable with -conf
            "run": to_yaml_safe({
                "conf_file": str(exp.conf_file), "trained_agent": args.trained_agent or None,
                "residual_init": args.residual_init if exp.trained_agent is None else "resumed",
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
            {"command": ["pdr-train", *argv], "model": str(exp.trained_agent), "started": started,
             "versions": package_versions()}))
    with (run_dir / "config.yml").open("w") as fh:
        fh.write(f"# Reproduce: pdr-train --algo {exp.algo} --env {exp.env_id} --seed {args.seed} "
                 f"-conf {run_dir / 'config.yml'}\n")
        yaml.safe_dump(config, fh, sort_keys=False)
    return run_dir


def train(args: argparse.Namespace, argv: list[str]) -> int:
    """One pdr-train run (a thin use of :class:`~pdr_gym.agents.experiment.Experiment`); the exit status."""
    resume_run: Path | None = None
    run_conf: dict[str, Any] = {}
    if args.resume:
        args, resume_run, run_conf = _resumed_args(args)
    elif args.verbose is None:
        args.verbose = 1
    log = print if args.verbose >= 1 else (lambda *a, **k: None)
    for flag, value in (("--eval-episodes", args.eval_episodes), ("--n-envs", args.n_envs),
                        ("-n/--n-timesteps", args.n_timesteps)):
        if value is not None and value < 1:
            raise ConfigError(f"{flag} must be >= 1, got {value}")
    exp = Experiment(args.algo, args.env, seed=args.seed, device=args.device, verbose=args.verbose,
                     num_threads=args.num_threads)

    # 1. hyperparameters: file section, then the command line on top (-n is "more" when resuming)
    exp.read_hyperparams(args.conf_file, n_envs=args.n_envs, n_timesteps=None if resume_run else args.n_timesteps,
                         env_kwargs=args.env_kwargs)
    # 2. the model to continue from (-i: a new run; --resume: the run's own latest model)
    if resume_run is not None:
        exp.continue_from(latest_model(resume_run, exp.env_id), same_run=True)
    elif args.trained_agent:
        exp.continue_from(args.trained_agent)
    # 3. threads, seeding, environments (before the run folder: bad env kwargs leave no empty run behind)
    exp.make_env(args.eval_freq, args.eval_episodes)
    # 4. the run folder and what it ran with
    run_dir = _write_run_files(exp, args, argv, resume_run, run_conf)
    log(f"Run folder: {run_dir}")
    # 5. monitor, normalisation, the model (new with a zero residual output, or continued), the logger
    model = exp.setup(run_dir, append=resume_run is not None, new_run=resume_run is None,
                      residual_init=args.residual_init, tensorboard_log=args.tensorboard_log)

    if resume_run is not None:  # how far the run still has to go
        more = args.n_timesteps if args.n_timesteps is not None else exp.n_timesteps - model.num_timesteps
        if more <= 0:
            log(f"Run {run_dir} is complete ({model.num_timesteps} of {exp.n_timesteps} timesteps); -n N trains N more")
            exp.close()
            return 0
        learn_steps = more
    else:
        learn_steps = exp.n_timesteps

    # 6. callbacks: checkpoints, evaluation on the validation trajectories (never the test set)
    callbacks = exp.callbacks(args.eval_freq, args.eval_episodes, args.save_freq)
    # 7. learn; Ctrl-C, SIGTERM or SIGHUP end training, and the model is saved all the same
    try:
        interrupted = exp.learn(learn_steps, callbacks, progress=args.progress)
        written = exp.save()
    finally:
        exp.close()
    files = ", ".join(str(p) for p in written)
    if interrupted:
        print(f"\nInterrupted at {model.num_timesteps} timesteps: saved {files}. "
              f"Continue with: pdr-train --resume {run_dir.resolve()}", file=sys.stderr)
        return 130
    elapsed, steps_done = exp.train_seconds, exp.steps_done
    log(f"Trained {steps_done} timesteps in {elapsed:.1f} s ({60 * steps_done / max(elapsed, 1e-9):.0f} timesteps/min), "
        f"now at {model.num_timesteps}; saved {files}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
