"""The workers of ``pdr-sweep``: claim a job, train it in a ``pdr-train`` process, evaluate it, store the result.

Each job trains in its own ``python -m pdr_gym.agents.train`` process (so through the
same :class:`~pdr_gym.agents.experiment.Experiment` as ``pdr-train`` and ``pdr-tune``),
not in this process, because the sweep needs what only a process gives:

* signals: a training stops cleanly on SIGINT/SIGTERM (it saves its model, replay
  buffer and statistics: the job is resumed later), and Python delivers signals to
  the main thread only, while the workers here are threads; each training runs in
  its own session, so a terminal's Ctrl-C reaches it only through pdr-sweep, which
  sends exactly one SIGTERM (not SIGINT: a process started with SIGINT ignored, as a
  shell's background job is, passes that on, and its trainings would never stop);
* survival and identity: the training of a worker that died (SIGKILL) goes on in its
  own process; another worker on the same machine finds it (``/proc/<pid>/cmdline``)
  and stops it with SIGTERM before it continues the run with ``pdr-train --resume``;
* isolation: PyTorch threads, global seeding and the numba kernels are per process,
  so parallel jobs neither share nor disturb them, and a crash fails one job only;
  each job's output goes to ``<output-dir>/seed_<s>.log``.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import yaml
from optuna.trial import FrozenTrial, TrialState

from pdr_gym.agents.evaluation import load_agent, run_episodes
from pdr_gym.agents.sweep_queue import _BASELINE_ATTR, _RESULT_KEYS, JobQueue, _host, _job_seed, _StudyLock
from pdr_gym.envs.core import test_seeds
from pdr_gym.errors import PDRError

__all__ = ["TRAIN_MODULE"]

#: What every job runs: ``python -m pdr_gym.agents.train`` (``pdr-train``).
TRAIN_MODULE = "pdr_gym.agents.train"


# --------------------------------------------------------------------------- processes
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
    if TRAIN_MODULE.encode() not in argv:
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
        self.queue = JobQueue(study, lock)
        self.storage = self.queue.storage
        self.args, self.rest, self.train_ns, self.out = args, rest, train_ns, out
        self.base = Path(args.log_folder) / args.algo
        self.stop = threading.Event()
        self.procs: dict[int, subprocess.Popen] = {}
        self.proc_lock = threading.Lock()  # a job is either never started or gets its SIGTERM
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
        return [sys.executable, "-m", TRAIN_MODULE, "--algo", a.algo, "--env", a.env, "--seed", str(seed),
                "-f", a.log_folder, *self.rest]

    def resume_command(self, run_dir: Path) -> list[str]:
        cmd = [sys.executable, "-m", TRAIN_MODULE, "--resume", str(run_dir), "--algo", self.args.algo]
        if self.train_ns.verbose is not None:
            cmd += ["--verbose", str(self.train_ns.verbose)]
        if self.train_ns.progress:
            cmd.append("-P")
        return cmd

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
            self.queue.set(tid, status="failed", error=f"{type(exc).__name__}: {exc}"[:500])
            self.queue.finish(tid, number, seed, TrialState.FAIL, None, retry=False)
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
            self.queue.finish(tid, number, seed, TrialState.FAIL, None, retry=True)
            return
        self.queue.set(tid, **mine)
        before = _run_folders(self.base, self.args.env)
        t0 = time.perf_counter()
        with self.proc_lock:
            if self.stop.is_set():
                self.queue.set(tid, **{**{k: None for k in mine}, **prev})
                self.queue.finish(tid, number, seed, TrialState.FAIL, None, retry=True)
                return
            fh = log.open("a" if resume_dir is not None else "w")
            try:  # own session: a Ctrl-C at the terminal reaches pdr-sweep only, which then sends exactly one SIGTERM
                proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=self.env, start_new_session=True)
            except BaseException:
                fh.close()
                raise
            self.procs[number] = proc
        run_dir = resume_dir
        with fh:
            self.queue.set(tid, train_pid=proc.pid)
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
                        self.queue.set(tid, run_dir=str(run_dir))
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
        self.queue.set(tid, **attrs)
        if attrs["status"] == "done":
            self.queue.finish(tid, number, seed, TrialState.COMPLETE, float(np.mean(attrs["random_rmse"])), retry=False)
        else:
            self.queue.finish(tid, number, seed, TrialState.FAIL, None, retry=attrs["status"] == "interrupted")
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
            trial, pending = self.queue.claim()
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
                try:  # SIGTERM, not SIGINT: a training started where SIGINT is ignored (a background job) ignores it too
                    proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
