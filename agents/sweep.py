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
  one SIGINT (each saves its model, as pdr-train does on Ctrl-C; the trainings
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
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from concurrent.futures import Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import torch as th
import yaml
from optuna.trial import FrozenTrial, TrialState

from pdr_gym.agents.evaluation import load_agent, run_episodes
from pdr_gym.agents.train import build_parser as train_parser
from pdr_gym.agents.tune import StorageError, open_storage, shown_url
from pdr_gym.envs import ENV_ID
from pdr_gym.envs.core import test_seeds
from pdr_gym.errors import ConfigError, PDRError

__all__ = ["main", "build_parser", "gather", "SETTINGS_ATTR"]

#: Study user attribute: what every worker of the sweep must agree on.
SETTINGS_ATTR = "pdr_sweep"
_SEEDS_ATTR = "seeds"  # study user attribute: the jobs' seeds, in the order they were added
_BASELINE_ATTR = "baseline"  # study user attribute: the baseline controller alone on the same task
#: pdr-train options that may differ between machines (they do not change what is trained).
_LOCAL_TRAIN_OPTIONS = ("log_folder", "tensorboard_log", "progress", "device", "verbose", "seed", "conf_file")
#: What a job's trial carries from one attempt to the next (the retry's copy keeps them).
_RESULT_KEYS = ("model", "note", "paper_rmse", "random_rmse", "random_rmse_std_over_trajectories",
                "paper_terminated", "random_terminated")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-sweep", allow_abbrev=False,  # never take an abbreviation of a pdr-train option for ours
        description="Train one configuration over several seeds (pdr-train processes; on one machine or, with a "
                    "shared --storage, on many), then the mean +- std of the test-set tracking RMSE over the seeds. "
                    "Options not listed here go to pdr-train.",
        epilog="Example: pdr-sweep --algo ppo --seeds 0 1 2 --workers 2 -n 1000000 -f logs/sweep_ppo",
    )
    p.add_argument("--algo", default=None, choices=("ppo", "sac", "td3"),
                   help="RL algorithm (passed to pdr-train; required unless --gather)")
    p.add_argument("--env", default=ENV_ID, help="environment id (default: %(default)s)")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="training seeds (default: 0 1 2)")
    p.add_argument("--workers", type=int, default=None,
                   help="jobs this process runs at a time (default: the number of seeds, at most the number of CPU cores)")
    p.add_argument("-f", "--log-folder", default="logs", help="pdr-train's log folder (default: %(default)s)")
    p.add_argument("--n-trajectories", type=int, default=50, help="test random trajectories (default: %(default)s)")
    p.add_argument("--model-name", default="best_model.zip",
                   help="model of each run to evaluate (default: %(default)s; the final model if a run has none)")
    p.add_argument("-o", "--output-dir", default=None, help="where sweep.md, sweep.json, the logs and the default "
                   "study go (default: <log-folder>/sweep_<algo>)")
    p.add_argument("--storage", default=None,
                   help="SQLAlchemy URL of the study holding the jobs (default: sqlite:///<output-dir>/sweep.db); "
                        "postgresql://user:password@host:5432/dbname for workers on several machines")
    p.add_argument("--study-name", default=None, help="study name (default: sweep_<algo>)")
    p.add_argument("--heartbeat", type=int, default=60,
                   help="seconds between heartbeats of a running job; a job silent for twice this is run again "
                        "(its worker died) (default: %(default)s)")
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


#: heartbeat too: a worker with a shorter grace period would take the others' running jobs for dead ones
_COMPARED = ("algo", "env", "model_name", "n_trajectories", "heartbeat", "pdr_train", "conf_file_sha256")


# --------------------------------------------------------------------------- the study
class _StudyLock:
    """One lock per study for every worker on every machine (and every thread of this process).

    PostgreSQL: a transaction-level advisory lock (released by the server if the worker dies);
    SQLite: ``flock`` on ``<db>.lock`` (one machine; released by the kernel if the worker dies).
    """

    def __init__(self, storage: optuna.storages.RDBStorage, study_name: str, shown: str) -> None:
        self._local = threading.Lock()
        self._engine = storage.engine
        self._backend = self._engine.dialect.name
        self._conn: Any = None
        self._fh: Any = None
        if self._backend == "sqlite":
            db = self._engine.url.database
            if not db or db == ":memory:":
                raise StorageError(f"storage {shown}: an in-memory SQLite database cannot be shared by workers")
            self._path = Path(db).with_name(Path(db).name + ".lock")
        elif self._backend == "postgresql":
            digest = hashlib.sha256(f"pdr-sweep {study_name}".encode()).digest()
            self._key = int.from_bytes(digest[:8], "big", signed=True)
        else:
            raise StorageError(f"storage {shown}: pdr-sweep needs a sqlite:// or postgresql:// storage, "
                               f"got {self._backend}")

    def __enter__(self) -> _StudyLock:
        self._local.acquire()
        try:
            if self._backend == "sqlite":
                self._fh = self._path.open("a")
                try:
                    import fcntl
                except ImportError:  # not POSIX: one process only
                    pass
                else:
                    fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX)
            else:
                from sqlalchemy import text

                self._conn = self._engine.connect()
                self._conn.execute(text("SELECT pg_advisory_xact_lock(:k)"), {"k": self._key})
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        self._release()

    def _release(self) -> None:
        try:
            if self._fh is not None:
                self._fh.close()  # drops the flock
            if self._conn is not None:
                self._conn.close()  # rolls back: ends the transaction and its advisory lock
        finally:
            self._fh = self._conn = None
            self._local.release()


def _quiet(fn: Any, *a: Any, **k: Any) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return fn(*a, **k)


def _open_study(args: argparse.Namespace, study_name: str, url: str, create: bool) -> tuple[optuna.Study, _StudyLock]:
    storage = open_storage(url, args.heartbeat)
    # a job whose heartbeat stopped is enqueued again, with its user attributes (where its run is)
    storage.heartbeat_stale_trial_callback = _quiet(optuna.storages.RetryHeartbeatStaleTrialCallback)
    lock = _StudyLock(storage, study_name, shown_url(url))
    sampler = optuna.samplers.RandomSampler()  # never samples: every job's one parameter is fixed
    if create:
        with lock:
            try:
                study = optuna.create_study(storage=storage, study_name=study_name, sampler=sampler,
                                            direction="minimize", load_if_exists=True)
            except ValueError as exc:  # e.g. an existing study of the same name that maximises
                raise ConfigError(f"study {study_name!r} in {shown_url(url)}: {exc}") from None
    else:
        try:
            study = optuna.load_study(study_name=study_name, storage=storage, sampler=sampler)
        except KeyError:
            raise ConfigError(f"storage {shown_url(url)} has no study {study_name!r}") from None
        if SETTINGS_ATTR not in study.user_attrs:
            raise ConfigError(f"study {study_name!r} in {shown_url(url)} is not a pdr-sweep study")
    return study, lock


def _study_names(url: str, heartbeat: int) -> list[str]:
    return sorted(optuna.study.get_all_study_names(open_storage(url, heartbeat)))


def _job_seed(trial: FrozenTrial) -> int | None:
    seed = trial.user_attrs.get("seed", (trial.system_attrs.get("fixed_params") or {}).get("seed"))
    return None if seed is None else int(seed)


def _prepare(study: optuna.Study, lock: _StudyLock, settings: dict[str, Any], seeds: list[int]) -> list[int]:
    """Check the settings, add this worker's seeds, enqueue every job that has no trial pending or done.

    Under the study lock, so that workers starting together enqueue each job once.
    Returns the study's seeds.
    """
    with lock:
        attrs = study.user_attrs
        stored = attrs.get(SETTINGS_ATTR)
        if stored is None:
            if study.get_trials(deepcopy=False):
                raise ConfigError(f"study {study.study_name!r} has trials but is not a pdr-sweep study; "
                                  f"use another --study-name")
            study.set_user_attr(SETTINGS_ATTR, settings)
        else:
            def flat(d: dict[str, Any]) -> dict[str, Any]:
                out = {k: d.get(k) for k in _COMPARED if k != "pdr_train"}
                out.update({f"pdr-train {k}": v for k, v in (d.get("pdr_train") or {}).items()})
                return out

            old, mine = flat(stored), flat(settings)
            differ = [k for k in {**old, **mine} if json.dumps(old.get(k), sort_keys=True) != json.dumps(mine.get(k), sort_keys=True)]
            if differ:
                detail = "; ".join(f"{k}: study has {json.dumps(old.get(k))[:200]}, got {json.dumps(mine.get(k))[:200]}"
                                   for k in differ)
                raise ConfigError(f"sweep {study.study_name!r} was started with other settings ({detail}); use the "
                                  f"same settings, or another --study-name (or -o for the default storage)")
        all_seeds = list(attrs.get(_SEEDS_ATTR) or [])
        added = [s for s in seeds if s not in all_seeds]
        if added or not all_seeds:
            all_seeds += added
            study.set_user_attr(_SEEDS_ATTR, all_seeds)
        _fail_stale(study)
        trials = study.get_trials(deepcopy=False)
        for s in all_seeds:
            mine = sorted((t for t in trials if _job_seed(t) == s), key=lambda t: t.number)
            if any(t.state in (TrialState.COMPLETE, TrialState.WAITING, TrialState.RUNNING) for t in mine):
                continue
            # never tried, or its last attempt failed: (again) a job; it knows where the last attempt ran
            last = dict(mine[-1].user_attrs) if mine else {}
            study.enqueue_trial({"seed": s}, user_attrs={**last, "seed": s})
    return all_seeds


def _fail_stale(study: optuna.Study) -> None:
    """Running jobs whose heartbeat is older than the grace period: FAIL, and enqueued again (retry callback)."""
    _quiet(optuna.storages.fail_stale_trials, study)


# --------------------------------------------------------------------------- processes
def _host() -> str:
    return socket.gethostname()


def _alive_training(pid: Any, seed: int, run_dir: Any) -> bool:
    """Whether ``pid`` is still a running pdr-train of ``seed`` (or resuming ``run_dir``) on this machine (Linux /proc)."""
    try:
        proc = Path("/proc") / str(int(pid))
        if not proc.is_dir():
            return False
        if proc.joinpath("stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X"):
            return False  # exited, not reaped by its new parent
        argv = proc.joinpath("cmdline").read_bytes().split(b"\0")
    except (OSError, ValueError, TypeError, IndexError):
        return False
    if b"pdr_gym.agents.train" not in argv:
        return False
    pairs = list(zip(argv, argv[1:]))
    if run_dir and (b"--resume", str(run_dir).encode()) in pairs:
        return True
    return b"--resume" not in argv and (b"--seed", str(seed).encode()) in pairs


def _stop_orphan(pid: Any, seed: int, run_dir: Any, timeout: float = 120.0) -> bool:
    """Stop the training a dead worker left behind (SIGTERM: it saves its model). True if there was one."""
    if not _alive_training(pid, seed, run_dir):
        return False
    print(f"pdr-sweep: seed {seed}: stopping the dead worker's training (pid {pid}) to resume it", flush=True)
    try:
        os.kill(int(pid), signal.SIGTERM)
    except ProcessLookupError:
        return True
    t0 = time.perf_counter()
    while _alive_training(pid, seed, run_dir):
        if time.perf_counter() - t0 > timeout:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except ProcessLookupError:
                pass
            time.sleep(0.5)
            break
        time.sleep(0.2)
    return True


def _has_saved_model(run_dir: Path, env_id: str) -> bool:
    return (run_dir / f"{env_id}.zip").is_file() or any(run_dir.glob("rl_model_*_steps.zip"))


def _run_folders(base: Path, env_id: str) -> set[Path]:
    return {p.resolve() for p in base.glob(f"{env_id}_*")} if base.is_dir() else set()


def _new_run_dir(log: Path, base: Path, env_id: str, seed: int, before: set[Path], taken: set[Path]) -> Path | None:
    """The run folder a fresh pdr-train of ``seed`` made: named in its log, else the new folder of that seed."""
    try:
        m = re.search(r"^Run folder: (.+)$", log.read_text(errors="replace"), flags=re.M)
    except OSError:
        m = None
    if m:
        return Path(m.group(1).strip()).resolve()
    pattern = re.compile(re.escape(env_id) + r"_(\d+)")
    found = []
    for p in _run_folders(base, env_id) - before - taken:
        conf = p / "config.yml"
        mm = pattern.fullmatch(p.name)
        try:
            if mm and conf.is_file() and (yaml.safe_load(conf.read_text()) or {}).get("seed") == seed:
                found.append((int(mm.group(1)), p))
        except (OSError, yaml.YAMLError):  # being written
            continue
    return min(found)[1] if found else None


# --------------------------------------------------------------------------- evaluation
def _evaluate(run: Path, model_name: str, env_id: str, seeds: list[int], label: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Evaluate one finished run: its result attributes and its env kwargs (for the baseline)."""
    r: dict[str, Any] = {"note": None}
    model = run / model_name
    if not model.is_file():
        r["note"] = f"no {model_name} (no evaluation during training): final model"
        model = run / f"{env_id}.zip"
    r["model"] = str(model)
    policy, kw = load_agent(model)
    paper = run_episodes(kw, policy, None, label, record=False)
    rand = run_episodes(kw, policy, seeds, label, record=False)
    r["paper_rmse"] = paper.rmse[0].tolist()
    r["random_rmse"] = rand.rmse.mean(axis=0).tolist()
    r["random_rmse_std_over_trajectories"] = rand.rmse.mean(axis=1).std().item()
    r["paper_terminated"] = paper.termination[0] or None
    r["random_terminated"] = sum(1 for t in rand.termination if t)
    return r, kw


def _baseline(kw: dict[str, Any], seeds: list[int]) -> dict[str, Any] | None:
    name = kw.get("baseline", "fuzzy")
    if name is None:
        return None
    name = name if isinstance(name, str) else type(name).__name__
    b_paper = run_episodes(kw, None, None, name, record=False)
    b_rand = run_episodes(kw, None, seeds, name, record=False)
    return {"name": name, "paper_rmse": b_paper.rmse[0].tolist(), "random_rmse": b_rand.rmse.mean(axis=0).tolist()}


# --------------------------------------------------------------------------- workers
class _Jobs:
    """The workers of this process: claim a job, train it (pdr-train process), evaluate it, store the result."""

    def __init__(self, study: optuna.Study, lock: _StudyLock, settings: dict[str, Any], args: argparse.Namespace,
                 rest: list[str], train_ns: argparse.Namespace, out: Path) -> None:
        self.study, self.lock, self.settings = study, lock, settings
        self.storage = study._storage
        self.args, self.rest, self.train_ns, self.out = args, rest, train_ns, out
        self.base = Path(args.log_folder) / args.algo
        self.stop = threading.Event()
        self.procs: dict[int, subprocess.Popen] = {}
        self.proc_lock = threading.Lock()  # a job is either never started or gets its SIGINT
        self.eval_lock = threading.Lock()  # one evaluation at a time in this process
        self.taken: set[Path] = set()  # run folders of this process's jobs
        self.worker = f"{_host()}:{os.getpid()}"
        self.test_seeds = test_seeds(args.n_trajectories)
        self.poll = float(min(args.heartbeat, 5))
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("MPLBACKEND", "Agg")
        self.env = env

    # ------------------------------------------------------------------ commands
    def command(self, seed: int) -> list[str]:
        a = self.args
        return [sys.executable, "-m", "pdr_gym.agents.train", "--algo", a.algo, "--env", a.env, "--seed", str(seed),
                "-f", a.log_folder, *self.rest]

    def resume_command(self, run_dir: Path) -> list[str]:
        cmd = [sys.executable, "-m", "pdr_gym.agents.train", "--resume", str(run_dir), "--algo", self.args.algo]
        if self.train_ns.verbose is not None:
            cmd += ["--verbose", str(self.train_ns.verbose)]
        if self.train_ns.progress:
            cmd.append("-P")
        return cmd

    # ------------------------------------------------------------------ the queue
    def claim(self) -> tuple[FrozenTrial | None, bool]:
        """The next waiting job, now RUNNING and ours; else (None, whether other jobs still run)."""
        with self.lock:
            _fail_stale(self.study)
            waiting = self.study.get_trials(deepcopy=False, states=(TrialState.WAITING,))
            for t in sorted(waiting, key=lambda t: t.number):
                if _job_seed(t) is None:
                    continue  # not a job of ours
                tid = t._trial_id
                try:
                    self.storage.record_heartbeat(tid)  # first: a claimed job always has a heartbeat that can go stale
                    if not self.storage.set_trial_state_values(tid, TrialState.RUNNING):
                        continue  # someone else's (WAITING -> RUNNING is conditional)
                except optuna.exceptions.UpdateFinishedTrialError:
                    continue
                return self.storage.get_trial(tid), True
            running = self.study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
            return None, bool(running)

    def _set(self, tid: int, **attrs: Any) -> None:
        for k, v in attrs.items():
            try:
                self.storage.set_trial_user_attr(tid, k, v)
            except optuna.exceptions.UpdateFinishedTrialError:
                return  # declared lost meanwhile (heartbeat too late): its retry owns the job now

    def _finish(self, tid: int, number: int, seed: int, state: TrialState, value: float | None, retry: bool) -> None:
        try:
            if retry:  # FAIL and enqueued again, together: no other worker sees the job without a pending trial
                with self.lock:
                    self.storage.set_trial_state_values(tid, state)
                    _quiet(optuna.storages.RetryHeartbeatStaleTrialCallback)(self.study, self.storage.get_trial(tid))
            else:
                self.storage.set_trial_state_values(tid, state, None if value is None else [value])
        except optuna.exceptions.UpdateFinishedTrialError:
            print(f"pdr-sweep: seed {seed}: trial {number} was declared lost meanwhile (late heartbeat); "
                  f"its retry counts instead", file=sys.stderr, flush=True)

    # ------------------------------------------------------------------ one job
    def run(self, trial: FrozenTrial) -> None:
        tid, number, seed = trial._trial_id, trial.number, _job_seed(trial)
        assert seed is not None
        prev = dict(trial.user_attrs)
        beat = threading.Event()

        def heartbeat() -> None:
            while not beat.wait(self.args.heartbeat):
                try:
                    self.storage.record_heartbeat(tid)
                except Exception as exc:  # noqa: BLE001 - a database hiccup: the next beat may work
                    print(f"pdr-sweep: seed {seed}: heartbeat failed: {type(exc).__name__}: {exc}", file=sys.stderr)

        beater = threading.Thread(target=heartbeat, daemon=True, name=f"heartbeat-{number}")
        beater.start()
        try:
            self._run(tid, number, seed, prev)
        except Exception as exc:  # noqa: BLE001 - the job fails, the worker goes on
            self._set(tid, status="failed", error=f"{type(exc).__name__}: {exc}"[:500])
            self._finish(tid, number, seed, TrialState.FAIL, None, retry=False)
            print(f"pdr-sweep: seed {seed}: failed: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        finally:
            beat.set()
            beater.join()

    def _run(self, tid: int, number: int, seed: int, prev: dict[str, Any]) -> None:
        if "seed" not in self.storage.get_trial(tid).params:
            self.storage.set_trial_param(tid, "seed", float(seed), optuna.distributions.IntDistribution(seed, seed))
        host = _host()
        attempt = int(prev.get("attempt") or 0) + 1
        # the last attempt ran here: stop its training if its worker died and left it running, then continue it
        resume_dir = None
        if prev.get("host") == host:
            _stop_orphan(prev.get("train_pid"), seed, prev.get("run_dir"))
            if prev.get("run_dir") and _has_saved_model(Path(prev["run_dir"]), self.args.env):
                resume_dir = Path(prev["run_dir"])
        cmd = self.resume_command(resume_dir) if resume_dir is not None else self.command(seed)
        log = (self.out / f"seed_{seed}.log").resolve()
        before_wall = float(prev.get("wall_time_s") or 0.0) if resume_dir is not None else 0.0
        mine = {"seed": seed, "status": "running", "worker": self.worker, "host": host, "attempt": attempt,
                "log": str(log), "command": ["pdr-train", *cmd[3:]], "resumed": resume_dir is not None,
                "returncode": None, "error": None, "wall_time_s": None, "train_pid": None,
                "run_dir": str(resume_dir) if resume_dir is not None else None, **{k: None for k in _RESULT_KEYS}}
        if self.stop.is_set():  # interrupted before it started: back in the queue as it was
            self._finish(tid, number, seed, TrialState.FAIL, None, retry=True)
            return
        self._set(tid, **mine)
        before = _run_folders(self.base, self.args.env)
        t0 = time.perf_counter()
        with self.proc_lock:
            if self.stop.is_set():
                self._set(tid, **{**{k: None for k in mine}, **prev})
                self._finish(tid, number, seed, TrialState.FAIL, None, retry=True)
                return
            fh = log.open("a" if resume_dir is not None else "w")
            try:  # own session: a Ctrl-C at the terminal reaches pdr-sweep only, which then sends exactly one SIGINT
                proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
            except BaseException:
                fh.close()
                raise
            self.procs[number] = proc
        run_dir = resume_dir
        with fh:
            self._set(tid, train_pid=proc.pid)
            how = f"resuming {resume_dir}" if resume_dir is not None else f"attempt {attempt}" if attempt > 1 else "started"
            print(f"pdr-sweep: seed {seed}: {how} (trial {number}, pid {proc.pid}), log {log}", flush=True)
            while True:
                try:
                    rc = proc.wait(timeout=0.5)
                    break
                except subprocess.TimeoutExpired:
                    pass
                if run_dir is None:
                    run_dir = self._discover(log, seed, before)
                    if run_dir is not None:
                        self._set(tid, run_dir=str(run_dir))
            with self.proc_lock:
                self.procs.pop(number, None)
        if run_dir is None:
            run_dir = self._discover(log, seed, before)
        wall = round(before_wall + time.perf_counter() - t0, 1)
        attrs: dict[str, Any] = {"returncode": rc, "wall_time_s": wall, "run_dir": None if run_dir is None else str(run_dir)}
        text = log.read_text(errors="replace")
        if rc == 0 and run_dir is None:
            attrs.update(status="failed", error="no run folder found for this seed")
        elif rc == 0:
            try:
                with self.eval_lock:
                    result, kw = _evaluate(run_dir, self.args.model_name, self.args.env, self.test_seeds, f"seed {seed}")
                    if _BASELINE_ATTR not in self.study.user_attrs:  # the same for every job: whoever gets here first
                        self.study.set_user_attr(_BASELINE_ATTR, _baseline(kw, self.test_seeds))
                attrs.update(result, status="done")
            except (PDRError, ValueError, OSError) as exc:
                attrs.update(status="failed", error=f"evaluation: {exc}"[:500])
        elif rc == 130:
            attrs["status"] = "interrupted"
        else:
            errors = [line for line in text.splitlines() if line.startswith("error:") or "Error" in line]
            attrs.update(status="failed",
                         error=(errors[-1] if errors else (text.strip().splitlines() or ["(no output)"])[-1])[:500])
        self._set(tid, **attrs)
        if attrs["status"] == "done":
            self._finish(tid, number, seed, TrialState.COMPLETE, float(np.mean(attrs["random_rmse"])), retry=False)
        else:
            self._finish(tid, number, seed, TrialState.FAIL, None, retry=attrs["status"] == "interrupted")
        print(f"pdr-sweep: seed {seed}: {attrs['status']} (exit {rc}) after {wall} s", flush=True)

    def _discover(self, log: Path, seed: int, before: set[Path]) -> Path | None:
        with self.proc_lock:
            found = _new_run_dir(log, self.base, self.args.env, seed, before, self.taken)
            if found is not None:
                self.taken.add(found)
            return found

    # ------------------------------------------------------------------ a worker
    def work(self) -> None:
        while not self.stop.is_set():
            trial, pending = self.claim()
            if trial is not None:
                self.run(trial)
            elif not pending:
                return  # nothing waiting, nothing running: the sweep is done
            else:  # other workers' jobs run: wait for them to finish, or to go stale and come back to the queue
                self.stop.wait(self.poll)

    def interrupt(self) -> None:
        with self.proc_lock:
            self.stop.set()
            procs = list(self.procs.values())
        for proc in procs:
            if proc.poll() is None:
                try:
                    proc.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass


# --------------------------------------------------------------------------- the table, from the study alone
def gather(study: optuna.Study) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any] | None]:
    """The sweep's settings, one record per seed (its done trial, else its latest attempt), the baseline."""
    settings = study.user_attrs[SETTINGS_ATTR]
    seeds = list(study.user_attrs.get(_SEEDS_ATTR) or [])
    trials = study.get_trials(deepcopy=False)
    records = []
    for s in seeds:
        mine = sorted((t for t in trials if _job_seed(t) == s), key=lambda t: t.number)
        done = [t for t in mine if t.state == TrialState.COMPLETE]
        if not mine:
            records.append({"seed": s, "status": "not started"})
            continue
        t = done[0] if done else mine[-1]
        r = {k: v for k, v in t.user_attrs.items() if v is not None}
        r["seed"] = s
        last = r.get("status")
        if done:
            status = "done"
        elif t.state == TrialState.RUNNING:
            status = "running"
        elif last == "running":  # its worker died; it is (or will be) run again
            status = "lost"
        elif t.state == TrialState.WAITING and last not in ("interrupted", "failed"):
            status = "not started"
        else:
            status = last or "failed"
        r["status"] = status
        r["trials"] = [x.number for x in mine]
        if len(done) > 1:  # never expected: reported, not hidden
            r["completed_trials"] = [x.number for x in done]
        if status not in ("done",):
            for k in _RESULT_KEYS:
                r.pop(k, None)
        records.append(r)
    return settings, records, study.user_attrs.get(_BASELINE_ATTR)


def _mm(v: Any) -> str:
    return " / ".join(f"{x * 1e3:.3f}" for x in v)


def _pm(m: np.ndarray, s: np.ndarray) -> str:
    return " / ".join(f"{a * 1e3:.3f} +- {b * 1e3:.3f}" for a, b in zip(m, s))


def _table(settings: dict[str, Any], results: list[dict[str, Any]], baseline: dict[str, Any] | None,
           seeds: list[int]) -> tuple[str, dict[str, Any]]:
    ok = [r for r in results if r["status"] == "done"]
    lines = [
        f"{settings['algo'].upper()} over training seeds {' '.join(str(r['seed']) for r in results)}: RMSE in mm "
        f"(per joint d1 / d2 / d3, and the mean over the joints); paper trajectory and {len(seeds)} test random "
        f"trajectories (seeds {seeds[0]}..{seeds[-1]}, mean over them); model: {settings['model_name']}.",
        "",
        "| seed | run | paper: d1 / d2 / d3 | paper mean | random: d1 / d2 / d3 | random mean | ended early (paper, random) | train time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if r["status"] == "done":
            where = r["run_dir"] + (f" ({r['host']})" if r.get("host") and r["host"] != _host() else "")
            lines.append(f"| {r['seed']} | {where}{' (' + r['note'] + ')' if r.get('note') else ''} | "
                         f"{_mm(r['paper_rmse'])} | {np.mean(r['paper_rmse']) * 1e3:.3f} | {_mm(r['random_rmse'])} | "
                         f"{np.mean(r['random_rmse']) * 1e3:.3f} | {r.get('paper_terminated') or 0}, {r['random_terminated']} | "
                         f"{r['wall_time_s'] / 60:.1f} min |")
        else:
            why = r["status"].upper() + (f" (exit {r['returncode']})" if r.get("returncode") is not None else "")
            detail = f": {r['error']}" if r.get("error") else ""
            where = f"; log {r['log']}" + (f" on {r['host']}" if r.get("host") and r["host"] != _host() else "") if r.get("log") else ""
            lines.append(f"| {r['seed']} | {why}{detail}{where} | - | - | - | - | - | - |")
    summary: dict[str, Any] = {"seeds_done": [r["seed"] for r in ok],
                               "seeds_not_done": {str(r["seed"]): r["status"] for r in results if r["status"] != "done"}}
    if ok:
        P = np.array([r["paper_rmse"] for r in ok])
        R = np.array([r["random_rmse"] for r in ok])
        pm, rm = P.mean(axis=1), R.mean(axis=1)
        lines.append(f"| **mean +- std ({len(ok)} of {len(results)} seeds)** | | {_pm(P.mean(0), P.std(0))} | "
                     f"**{pm.mean() * 1e3:.3f} +- {pm.std() * 1e3:.3f}** | {_pm(R.mean(0), R.std(0))} | "
                     f"**{rm.mean() * 1e3:.3f} +- {rm.std() * 1e3:.3f}** | | "
                     f"{np.mean([r['wall_time_s'] for r in ok]) / 60:.1f} min |")
        summary.update(paper_rmse_mean=float(pm.mean()), paper_rmse_std=float(pm.std()),
                       random_rmse_mean=float(rm.mean()), random_rmse_std=float(rm.std()),
                       paper_rmse_per_joint_mean=P.mean(0).tolist(), paper_rmse_per_joint_std=P.std(0).tolist(),
                       random_rmse_per_joint_mean=R.mean(0).tolist(), random_rmse_per_joint_std=R.std(0).tolist())
        if baseline is not None:
            bp, br = float(np.mean(baseline["paper_rmse"])), float(np.mean(baseline["random_rmse"]))
            summary["paper_reduction_vs_baseline"] = 1 - float(pm.mean()) / bp
            summary["random_reduction_vs_baseline"] = 1 - float(rm.mean()) / br
    if baseline is not None:
        lines.append(f"| {baseline['name']} alone | - | {_mm(baseline['paper_rmse'])} | {np.mean(baseline['paper_rmse']) * 1e3:.3f} | "
                     f"{_mm(baseline['random_rmse'])} | {np.mean(baseline['random_rmse']) * 1e3:.3f} | | - |")
        if ok:
            lines += ["", f"Mean RMSE vs the {baseline['name']} baseline alone: paper "
                          f"{-100 * summary['paper_reduction_vs_baseline']:+.1f} %, random "
                          f"{-100 * summary['random_reduction_vs_baseline']:+.1f} %."]
    return "\n".join(lines), summary


def _write(path: Path, text: str) -> None:
    """Whole or not at all (several workers on one machine may write the same table)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _report(study: optuna.Study, out: Path, shown: str, interrupted: bool, t0: float) -> list[dict[str, Any]]:
    settings, records, baseline = gather(study)
    seeds = test_seeds(int(settings["n_trajectories"]))
    table, summary = _table(settings, records, baseline, seeds)
    data = {"algo": settings["algo"], "env": settings["env"], "seeds": [r["seed"] for r in records],
            "pdr_train_args": settings["pdr_train_args"], "model_name": settings["model_name"],
            "n_trajectories": settings["n_trajectories"], "test_seeds": [seeds[0], seeds[-1]],
            "storage": shown, "study_name": study.study_name, "summary": summary, "baseline": baseline,
            "runs": records, "interrupted": interrupted, "wall_time_s": round(time.perf_counter() - t0, 1)}
    print(table)
    out.mkdir(parents=True, exist_ok=True)
    _write(out / "sweep.md", table + "\n")
    _write(out / "sweep.json", json.dumps(data, indent=2))
    print(f"pdr-sweep: wrote {out / 'sweep.md'} and {out / 'sweep.json'}")
    return records


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    if args.gather:
        if rest:
            parser.error(f"--gather runs nothing: pdr-train options are not used: {' '.join(rest)}")
        if args.seeds is not None or args.workers is not None:
            parser.error("--gather tabulates the study's jobs: no --seeds or --workers")
        if args.storage is None and args.output_dir is None and args.algo is None:
            parser.error("--gather needs --storage (or -o / --algo for the default storage <output-dir>/sweep.db)")
    elif args.algo is None:
        parser.error("the following arguments are required: --algo (unless --gather)")
    train_ns = None if args.gather else _check_train_args(args, rest)
    if args.env != ENV_ID:
        print(f"pdr-sweep: error: --env: the evaluation is of {ENV_ID}, got {args.env!r}", file=sys.stderr)
        return 2
    for flag, value in (("--workers", args.workers), ("--n-trajectories", args.n_trajectories),
                        ("--heartbeat", args.heartbeat)):
        if value is not None and value < 1:
            print(f"pdr-sweep: error: {flag} must be >= 1, got {value}", file=sys.stderr)
            return 2
    if args.seeds is not None and len(set(args.seeds)) != len(args.seeds):
        print(f"pdr-sweep: error: --seeds has repeated seeds: {args.seeds}", file=sys.stderr)
        return 2
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        return _sweep(args, rest, train_ns)
    except PDRError as exc:
        print(f"pdr-sweep: error: {exc}", file=sys.stderr)
        return 2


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
        study, lock = _open_study(args, study_name, url, create=False)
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
    study, lock = _open_study(args, study_name, url, create=True)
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
