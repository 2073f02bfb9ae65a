"""``pdr-sweep``: train one configuration over several seeds, on one machine or many, then tabulate test-set results.

The jobs of a sweep are its (configuration, seed) pairs. They live in an Optuna
study (``--storage``, ``--study-name``): one enqueued trial per seed, and every
worker (``--workers`` threads of every ``pdr-sweep`` started on the study, on any
machine) claims the next waiting job, runs ``pdr-train`` on it as its own process
(``python -m pdr_gym.agents.train``; output in ``<output-dir>/seed_<s>.log``),
evaluates the run and stores the result in the study. Every option ``pdr-sweep``
does not know itself is passed through to ``pdr-train`` unchanged (``-conf``,
``-n``, ``--env-kwargs``, ``--eval-freq``, ``--n-envs``, ...), and checked by
``pdr-train``'s own parser before anything starts. The runs land in
``<log-folder>/<algo>/PDR-Track-v0_<k>`` of the machine that ran them, as usual
(so ``pdr-results <log-folder>`` works on them too).

* Storage: by default the SQLite file ``<output-dir>/sweep.db`` (one machine,
  nothing to set up); for several machines a PostgreSQL URL, e.g.
  ``postgresql://user:password@host:5432/db``, the same ``--storage`` and
  ``--study-name`` on every machine. The settings (algorithm, the pdr-train
  options, the content of ``-conf``, ``--model-name``, ``--n-trajectories``,
  ``--heartbeat``) are stored with the study; a worker with other settings is refused (exit 2). A
  worker's ``--seeds`` not yet in the study are added to it.
* Evaluation: each run's ``--model-name`` (default ``best_model.zip``, the best
  on pdr-train's held-out evaluations; the final model if the run made no
  evaluation) is evaluated with :func:`pdr_gym.agents.evaluation.run_episodes` on
  the paper trajectory and on ``--n-trajectories`` test random trajectories; the
  per-joint RMSEs are trial user attributes, the trial's value is the mean test
  RMSE (m). ``sweep.md`` / ``sweep.json`` in ``--output-dir`` are built from the
  study alone (``--gather`` prints them on any machine, running nothing): per-seed
  RMSEs, their mean +- std over the seeds, the baseline controller alone on the
  same task.
* Claiming is race-free: enqueueing, claiming and retrying happen under one lock
  per study (a PostgreSQL advisory lock, or a file lock next to the SQLite file),
  and a job is claimed by Optuna's conditional WAITING -> RUNNING update, so no
  job runs twice.
* A worker that dies stops its job's heartbeat (``--heartbeat``, 60 s); once
  it is ``2 x --heartbeat`` s old, another worker marks the job FAIL, Optuna's
  :class:`~optuna.storages.RetryHeartbeatStaleTrialCallback` enqueues it again,
  and a worker runs it: on the same machine it first stops the dead worker's
  training if it still runs (SIGTERM: it saves its model) and continues that run
  with ``pdr-train --resume``; elsewhere (or without a saved model) it trains anew.
  A worker with nothing left to claim waits for the other workers' running jobs,
  so a sweep finishes while any worker lives.
* A job whose training or evaluation fails is FAILED in the table (exit status,
  log file, error), left out of the mean, and makes the exit status 1; the next
  ``pdr-sweep`` started on the study tries it again.
* Ctrl-C (or SIGTERM, SIGHUP) stops every running training of this process with
  one SIGTERM (each saves its model, as pdr-train does on Ctrl-C; SIGTERM because a
  sweep started as a background job, SIGINT ignored, passes that on to its trainings; the trainings
  run in their own sessions, so that a terminal's Ctrl-C reaches them only
  through pdr-sweep), claims no new job, and writes the table; exit status 130.
  An interrupted job is enqueued again (not counted as done): running the same
  command again resumes it, and the jobs not started yet.

Examples::

    pdr-sweep --algo ppo --seeds 0 1 2 --workers 2 -n 1000000 -f logs/sweep_ppo
    pdr-sweep --algo sac --seeds 0 1 2 3 -conf logs/sac_pdr_sac/best_hyperparams.yml -f logs/sweep_sac \\
        --env-kwargs residual_scale:5.0 --n-trajectories 50
    # several machines: the same command on each, then the table from any of them
    pdr-sweep --algo ppo --seeds 0 1 2 3 4 -n 1000000 -f logs/sweep \\
        --storage postgresql://optuna:secret@db.lab:5432/optuna --study-name ppo_sweep
    pdr-sweep --storage postgresql://optuna:secret@db.lab:5432/optuna --study-name ppo_sweep --gather -o docs/sweep

Exit status: 0 every job done, 1 some job failed (or, for ``--gather``, not done
yet), 130 interrupted, 2 bad arguments, settings or storage.

Modules: this one holds the command line and the settings; :mod:`~pdr_gym.agents.sweep_queue`
the jobs in the study (lock, enqueue, claim, retry), :mod:`~pdr_gym.agents.sweep_jobs` the
workers that run them (why as ``pdr-train`` processes: see there), :mod:`~pdr_gym.agents.sweep_table`
the table.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

import optuna
import torch as th

from pdr_gym.agents.cli import add_algo, add_env, add_log_folder, add_output, add_storage, require_algo, run_cli
from pdr_gym.agents.storage import shown_url
from pdr_gym.agents.sweep_jobs import _alive_training, _Jobs  # noqa: F401  (sweep._alive_training: the tests')
from pdr_gym.agents.sweep_queue import SETTINGS_ATTR, _open_study, _prepare, _study_names
from pdr_gym.agents.sweep_table import _report, gather
from pdr_gym.agents.train import build_parser as train_parser
from pdr_gym.envs import ENV_VERSIONS
from pdr_gym.errors import ConfigError

__all__ = ["main", "build_parser", "gather", "SETTINGS_ATTR"]

#: pdr-train options that may differ between machines (they do not change what is trained).
_LOCAL_TRAIN_OPTIONS = ("log_folder", "tensorboard_log", "progress", "device", "verbose", "seed", "conf_file")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-sweep", allow_abbrev=False,  # never take an abbreviation of a pdr-train option for ours
        description="Train one configuration over several seeds (pdr-train processes; on one machine or, with a "
                    "shared --storage, on many), then the mean +- std of the test-set tracking RMSE over the seeds. "
                    "Options not listed here go to pdr-train.",
        epilog="Example: pdr-sweep --algo ppo --seeds 0 1 2 --workers 2 -n 1000000 -f logs/sweep_ppo",
    )
    add_algo(p, of="of the runs, passed to pdr-train", unless="--gather")
    add_env(p)
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (default: 0 1 2)")
    p.add_argument("--workers", type=int, default=None,
                   help="jobs this process runs at a time (default: the number of seeds, at most the number of CPU cores)")
    add_log_folder(p, "pdr-train's log folder")
    p.add_argument("--n-trajectories", type=int, default=50, help="test random trajectories (default: %(default)s)")
    p.add_argument("--model-name", default="best_model.zip",
                   help="model of each run to evaluate (default: %(default)s; the final model if a run has none)")
    add_output(p, None, "where sweep.md, sweep.json, the logs and the default study go", "<log-folder>/sweep_<algo>")
    add_storage(p, default_text="sqlite:///<output-dir>/sweep.db", study_default="sweep_<algo>", unit="job",
                when_silent="is run again (its worker died)")
    p.add_argument("--gather", action="store_true",
                   help="run nothing: write the table of the study's jobs (give --storage and --study-name)")
    return p


def _check_train_args(args: argparse.Namespace, rest: list[str]) -> argparse.Namespace:
    """Parse the pass-through options with pdr-train's parser now (argparse exits 2 on a mistake)."""
    tp = train_parser()
    tp.prog = "pdr-sweep (options passed to pdr-train)"
    tp.set_defaults(seed=None)
    ns = tp.parse_args(["--algo", args.algo, "--env", args.env, "-f", args.log_folder, *rest])
    if ns.seed is not None:
        tp.error("give the seeds with --seeds, not --seed")
    if ns.resume:
        tp.error("--resume: pdr-sweep resumes its interrupted jobs itself (run the same pdr-sweep command again)")
    return ns


def _settings(args: argparse.Namespace, rest: list[str], ns: argparse.Namespace) -> dict[str, Any]:
    """What every worker of the study must agree on (machine-local options and paths excluded)."""
    conf = None
    if ns.conf_file:
        path = Path(ns.conf_file)
        if not path.is_file():
            raise ConfigError(f"-conf/--conf-file: hyperparameter file {str(path)!r} does not exist")
        conf = hashlib.sha256(path.read_bytes()).hexdigest()
    train = {k: v for k, v in sorted(vars(ns).items()) if k not in _LOCAL_TRAIN_OPTIONS}
    return json.loads(json.dumps({
        "algo": args.algo, "env": args.env, "model_name": args.model_name, "n_trajectories": args.n_trajectories,
        "heartbeat": args.heartbeat, "pdr_train": train, "conf_file_sha256": conf, "pdr_train_args": rest,
    }, default=str))


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    return run_cli(_main, argv, "pdr-sweep")


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if args.gather:
        if rest:
            parser.error(f"--gather runs nothing: pdr-train options are not used: {' '.join(rest)}")
        if args.seeds is not None or args.workers is not None:
            parser.error("--gather tabulates the study's jobs: no --seeds or --workers")
        if args.storage is None and args.output_dir is None and args.algo is None:
            parser.error("--gather needs --storage (or -o / --algo for the default storage <output-dir>/sweep.db)")
    else:
        require_algo(parser, args, "--gather")
    train_ns = None if args.gather else _check_train_args(args, rest)
    if args.env not in ENV_VERSIONS:
        raise ConfigError(f"--env: the evaluation is of a PDR-Track version {sorted(ENV_VERSIONS)}, got {args.env!r}")
    for flag, value in (("--workers", args.workers), ("--n-trajectories", args.n_trajectories),
                        ("--heartbeat", args.heartbeat)):
        if value is not None and value < 1:
            raise ConfigError(f"{flag} must be >= 1, got {value}")
    if args.seeds is not None and len(set(args.seeds)) != len(args.seeds):
        raise ConfigError(f"--seeds has repeated seeds: {args.seeds}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return _sweep(args, rest, train_ns)


def _sweep(args: argparse.Namespace, rest: list[str], train_ns: argparse.Namespace | None) -> int:
    t0 = time.perf_counter()
    out = Path(args.output_dir) if args.output_dir else Path(args.log_folder) / f"sweep_{args.algo}"
    name_out = bool(args.storage and args.gather and not args.output_dir and not args.algo)  # after the study's algo
    if args.storage:
        url = args.storage
    else:
        if args.gather and not (out / "sweep.db").is_file():
            raise ConfigError(f"no sweep in {out} (no {out / 'sweep.db'}); give --storage and --study-name")
        out.mkdir(parents=True, exist_ok=True)
        url = f"sqlite:///{(out / 'sweep.db').resolve()}"
    study_name = args.study_name or (f"sweep_{args.algo}" if args.algo else None)
    if study_name is None:  # --gather -o DIR: the one study of DIR/sweep.db
        names = _study_names(url, args.heartbeat)
        if len(names) != 1:
            raise ConfigError(f"--gather: give --study-name (storage {shown_url(url)} has the studies "
                              f"{', '.join(map(repr, names)) or 'none'})")
        study_name = names[0]
    shown = shown_url(url)

    if args.gather:
        study, lock = _open_study(args.heartbeat, study_name, url, create=False)
        if args.algo and args.algo != study.user_attrs[SETTINGS_ATTR]["algo"]:
            raise ConfigError(f"study {study_name!r} is a {study.user_attrs[SETTINGS_ATTR]['algo']} sweep, not {args.algo}")
        if name_out:
            out = Path(args.log_folder) / f"sweep_{study.user_attrs[SETTINGS_ATTR]['algo']}"
        # no stale-trial check here: this --heartbeat need not be the workers' (a running job shows as running)
        records = _report(study, out, shown, False, t0)
        return 0 if all(r["status"] == "done" for r in records) else 1

    assert train_ns is not None
    seeds = args.seeds if args.seeds is not None else [0, 1, 2]
    settings = _settings(args, rest, train_ns)
    out.mkdir(parents=True, exist_ok=True)
    study, lock = _open_study(args.heartbeat, study_name, url, create=True)
    all_seeds = _prepare(study, lock, settings, seeds)
    if train_ns.num_threads > 0:  # evaluation here as in training: the same numbers on every machine
        th.set_num_threads(train_ns.num_threads)
    workers = args.workers or max(1, min(len(seeds), os.cpu_count() or 1))
    jobs = _Jobs(study, lock, settings, args, rest, train_ns, out)
    print(f"pdr-sweep: {args.algo} seeds {all_seeds} (study {study_name!r} in {shown}), {workers} at a time here "
          f"({jobs.worker}); pdr-train {' '.join(rest)}", flush=True)

    interrupted = False

    def _terminate(signum: int, frame: Any) -> None:  # SIGTERM, SIGHUP: as Ctrl-C (the trainings save their models)
        raise KeyboardInterrupt

    in_main = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, _terminate) for sig in (signal.SIGTERM, signal.SIGHUP)} if in_main else {}
    errors: list[str] = []
    try:
        with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="pdr-sweep-worker") as pool:
            futures: list[Future] = [pool.submit(jobs.work) for _ in range(workers)]
            while True:
                try:
                    running = [f for f in futures if not f.done()]
                    if not running:
                        break
                    wait(running, timeout=0.5)
                except KeyboardInterrupt:
                    if not interrupted:
                        print("\npdr-sweep: interrupted: stopping the running trainings (they save their models)",
                              file=sys.stderr, flush=True)
                    interrupted = True
                    jobs.interrupt()
        for f in futures:
            exc = f.exception()
            if exc is not None:  # e.g. the database went away
                errors.append(f"{type(exc).__name__}: {exc}")
                print(f"pdr-sweep: a worker stopped: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    records = _report(study, out, shown, interrupted, t0)
    if interrupted:
        print("pdr-sweep: interrupted; run the same command again to resume the unfinished jobs", file=sys.stderr)
        return 130
    failed = [r["seed"] for r in records if r["status"] != "done"]
    if failed or errors:
        print(f"pdr-sweep: seeds {failed} did not finish: see the table and their logs", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
