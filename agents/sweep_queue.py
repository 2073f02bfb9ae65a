"""The job queue of ``pdr-sweep``: its (configuration, seed) jobs as trials of an Optuna study.

One enqueued trial per seed (its one parameter ``seed`` fixed); every worker on every
machine claims the next WAITING one with Optuna's conditional WAITING -> RUNNING update.
Enqueueing, claiming and retrying happen under one lock per study (:class:`_StudyLock`:
a PostgreSQL advisory lock, or a file lock next to the SQLite file), so no job runs
twice. A running job sends heartbeats; one silent for ``2 x --heartbeat`` s is FAIL
and enqueued again (Optuna's :class:`~optuna.storages.RetryHeartbeatStaleTrialCallback`)
with its user attributes, which say where its last attempt ran. The study's user
attributes hold the settings every worker must agree on (:data:`SETTINGS_ATTR`), the
seeds and the baseline's results; the trials' user attributes hold each job's result.
"""

from __future__ import annotations

import hashlib
import json
import socket
import sys
import threading
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from pdr_gym.agents.storage import StorageError, open_storage, shown_url
from pdr_gym.errors import ConfigError

__all__ = ["SETTINGS_ATTR", "JobQueue"]

#: Study user attribute: what every worker of the sweep must agree on.
SETTINGS_ATTR = "pdr_sweep"
_SEEDS_ATTR = "seeds"  # study user attribute: the jobs' seeds, in the order they were added
_BASELINE_ATTR = "baseline"  # study user attribute: the baseline controller alone on the same task
#: What a job's trial carries from one attempt to the next (the retry's copy keeps them).
_RESULT_KEYS = ("model", "note", "paper_rmse", "random_rmse", "random_rmse_std_over_trajectories",
                "paper_terminated", "random_terminated")
#: heartbeat too: a worker with a shorter grace period would take the others' running jobs for dead ones
_COMPARED = ("algo", "env", "model_name", "n_trajectories", "heartbeat", "pdr_train", "conf_file_sha256")


def _host() -> str:
    return socket.gethostname()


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


def _open_study(heartbeat: int, study_name: str, url: str, create: bool) -> tuple[optuna.Study, _StudyLock]:
    storage = open_storage(url, heartbeat)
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


class JobQueue:
    """The jobs of a sweep's study: claimed, annotated and finished (a retry enqueued under the study lock)."""

    def __init__(self, study: optuna.Study, lock: _StudyLock) -> None:
        self.study, self.lock = study, lock
        self.storage = study._storage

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

    def set(self, tid: int, **attrs: Any) -> None:
        for k, v in attrs.items():
            try:
                self.storage.set_trial_user_attr(tid, k, v)
            except optuna.exceptions.UpdateFinishedTrialError:
                return  # declared lost meanwhile (heartbeat too late): its retry owns the job now

    def finish(self, tid: int, number: int, seed: int, state: TrialState, value: float | None, retry: bool) -> None:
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
