"""Tests of ``pdr-tune`` (pdr_gym.agents.tune); ``pdr-sweep``'s are in test_sweep.py.

Every trial is a tiny PPO (2 robots, 8-unit layers, 256 timesteps) on 100-step
episodes (``n_via_points: 1``) evaluated on 1 validation trajectory, so a trial
takes about half a second; the time goes to starting worker processes.

* two worker processes on one SQLite study, and on one PostgreSQL database (a
  throw-away server, the ``postgres_url`` fixture of conftest.py, skipped if
  the PostgreSQL binaries are not installed) run the requested trials with distinct numbers, and the
  exported best hyperparameters train with ``pdr-train``;
* a bad or unreachable storage is an error (exit 2) within seconds;
* Ctrl-C (in-process, and a real SIGINT) and a killed worker leave FAIL trials,
  never RUNNING ones, and the study resumes.

``--n-trials`` counts the trials of each process (Optuna's and the zoo's meaning):
two workers with ``--n-trials 2`` run 4 trials. ``--max-total-trials`` caps the study.
"""

from __future__ import annotations

import collections
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

import pdr_gym.agents.tune as tune
from pdr_gym.agents.common import ALGOS
from pdr_gym.agents.train import main as train_main

ENV = "PDR-Track-v0"
BASE = {"n_timesteps": 256, "policy": "MlpPolicy", "n_envs": 2, "normalize": True, "n_steps": 32, "batch_size": 32,
        "n_epochs": 2, "gamma": 0.97, "learning_rate": "lin_3e-4",
        "policy_kwargs": "dict(net_arch=[8, 8], log_std_init=-1.0)", "env_kwargs": {"trajectory": "random"}}
SPACE = {"ppo": {
    "learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3, "log": True, "schedule": "linear"},
    "n_steps": {"type": "categorical", "choices": [16, 32]},
    "policy_kwargs.net_arch": {"type": "categorical", "choices": ["8-8", "16"]},
    "env_kwargs.residual_scale": {"type": "float", "low": 2.0, "high": 20.0, "log": True},
}}
CHILD_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}


@pytest.fixture
def files(tmp_path):
    conf, space = tmp_path / "base.yml", tmp_path / "space.yml"
    conf.write_text(yaml.safe_dump({ENV: BASE}))
    space.write_text(yaml.safe_dump(SPACE))
    return conf, space


def tune_args(files, log: Path, storage: str | None, study: str, *extra: str) -> list[str]:
    conf, space = files
    args = ["--algo", "ppo", "-conf", str(conf), "--search-space", str(space), "--env-kwargs", "n_via_points:1",
            "--n-evaluations", "2", "--eval-episodes", "1", "-f", str(log), "--study-name", study, "--verbose", "1"]
    if storage is not None:
        args += ["--storage", storage]
    return [*args, *extra]


_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_worker_left_behind():
    """A failing test must not leave a worker training in the background."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.terminate()  # pdr-sweep stops its pdr-train processes on SIGTERM
            try:
                p.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()


def start_worker(args: list[str], cwd: Path) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "pdr_gym.agents.tune", *args], cwd=cwd, env=CHILD_ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    _STARTED.append(p)
    return p


def finish(procs: list[subprocess.Popen], timeout: float = 180) -> list[tuple[int, str]]:
    out = []
    for p in procs:
        text, _ = p.communicate(timeout=timeout)
        out.append((p.returncode, text))
    return out


def check_shared_study(url: str, study_name: str, procs: list[subprocess.Popen], per_worker: int) -> optuna.Study:
    """Every trial ran once, in one of the workers, each worker ran its --n-trials; all complete."""
    study = optuna.load_study(study_name=study_name, storage=url)
    trials = study.get_trials()
    assert sorted(t.number for t in trials) == list(range(per_worker * len(procs)))
    assert len({t._trial_id for t in trials}) == len(trials)
    assert [t.state for t in trials] == [TrialState.COMPLETE] * len(trials), [t.state for t in trials]
    workers = collections.Counter(t.user_attrs["worker"] for t in trials)
    assert workers == {f"{socket.gethostname()}:{p.pid}": per_worker for p in procs}
    for t in trials:  # intermediate validation RMSEs were reported; the value is the last (end of training)
        assert sorted(t.intermediate_values) == [1, 2] and t.value == t.intermediate_values[2]
        assert 1e-5 < t.value < 0.01  # metres: a sub-millimetre tracking error
    return study


def check_best_yaml(study: optuna.Study, path: Path, tmp_path: Path) -> None:
    """The export is a zoo file with the best trial's values, and pdr-train trains from it."""
    text = path.read_text()
    best = study.best_trial
    assert f"trial {best.number}," in text
    section = yaml.safe_load(text)[ENV]
    p = best.params
    assert section["env_kwargs"] == {"trajectory": "random", "n_via_points": 1,
                                     "residual_scale": pytest.approx(p["env_kwargs.residual_scale"])}
    assert section["learning_rate"] == f"lin_{p['learning_rate']!r}"
    assert section["n_steps"] == p["n_steps"] and section["n_envs"] == 2 and section["n_timesteps"] == 256
    arch = [int(x) for x in p["policy_kwargs.net_arch"].split("-")]
    assert section["policy_kwargs"] == f"dict(net_arch={arch}, log_std_init=-1.0)"
    log = tmp_path / "train"
    assert train_main(["--algo", "ppo", "-conf", str(path), "-f", str(log), "--verbose", "0", "--eval-freq", "-1"]) == 0
    (run,) = (log / "ppo").iterdir()
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["env_kwargs"]["residual_scale"] == pytest.approx(p["env_kwargs.residual_scale"])
    model = ALGOS["ppo"].load(run / f"{ENV}.zip", device="cpu")
    assert model.n_steps == p["n_steps"] and model.policy.net_arch == arch


# --------------------------------------------------------------------------- several workers, one study
def test_two_sqlite_workers_share_one_study(tmp_path, files):
    url, log = f"sqlite:///{tmp_path / 'tmp.db'}", tmp_path / "logs"
    procs = [start_worker(tune_args(files, log, url, "s", "--n-trials", "2"), tmp_path) for _ in range(2)]
    for rc, text in finish(procs):
        assert rc == 0, text
    study = check_shared_study(url, "s", procs, per_worker=2)
    out = log / "ppo_s"
    check_best_yaml(study, out / "best_hyperparams.yml", tmp_path)
    assert (out / "optimization_history.png").stat().st_size > 1000
    assert (out / "param_importances.png").stat().st_size > 1000
    rows = (out / "trials.csv").read_text().splitlines()
    assert len(rows) == 5 and rows[0].startswith("number,state,rmse_mm")


def test_two_workers_share_a_postgresql_study(tmp_path, files, postgres_url):
    log = tmp_path / "logs"
    procs = [start_worker(tune_args(files, log, postgres_url, "pg", "--n-trials", "1"), tmp_path) for _ in range(2)]
    outputs = finish(procs)
    for rc, text in outputs:
        assert rc == 0, text
        assert "s3cret" not in text and "pdr:***@127.0.0.1" in text  # the password is never printed
    study = check_shared_study(postgres_url, "pg", procs, per_worker=1)
    best = log / "ppo_pg" / "best_hyperparams.yml"
    assert "s3cret" not in best.read_text()
    check_best_yaml(study, best, tmp_path)


# --------------------------------------------------------------------------- storage errors
@pytest.mark.parametrize("url, words", [
    ("notadb://x", ["storage notadb://x", "unknown database dialect"]),
    ("not a url", ["storage 'not a url'", "not a database URL"]),
    ("postgresql://u:p@127.0.0.1:1/db", ["storage postgresql://u:***@127.0.0.1:1/db"]),
    ("postgresql://u:p@127.0.0.1:{silent}/db", ["storage postgresql://u:***@127.0.0.1:{silent}/db"]),  # never answers
    ("sqlite:////nonexistent/folder/x.db", ["storage sqlite:////nonexistent/folder/x.db", "does not exist"]),
])
def test_bad_storage_is_a_quick_clear_error(tmp_path, files, capsys, url, words):
    with socket.socket() as silent:  # a "server" that accepts connections and never says a word: no hang either
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        port = str(silent.getsockname()[1])
        url, words = url.replace("{silent}", port), [w.replace("{silent}", port) for w in words]
        t0 = time.perf_counter()
        assert tune.main(tune_args(files, tmp_path / "logs", url, "s", "--n-trials", "1")) == 2
        assert time.perf_counter() - t0 < 15  # connect_timeout: 5 s
    err = capsys.readouterr().err
    assert err.startswith("pdr-tune: error: storage ") and all(w in err for w in words), err
    assert ":p@" not in err
    if url.startswith("postgresql"):  # unreachable (driver installed) or driver missing: both named
        assert "cannot connect to the database" in err or "driver is not installed" in err
        if port in url and "driver" not in err:
            assert "timeout" in err


# --------------------------------------------------------------------------- interruptions, pruning, budget
def study_of(tmp_path: Path, name: str) -> optuna.Study:
    return optuna.load_study(study_name=name, storage=f"sqlite:///{tmp_path / 'logs' / f'ppo_{name}.db'}")


def test_ctrl_c_fails_the_running_trial_and_the_study_resumes(tmp_path, files, monkeypatch):
    args = tune_args(files, tmp_path / "logs", None, "intr", "--n-trials", "3")  # default storage: logs/ppo_intr.db

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tune, "validation_rmse", interrupted)  # Ctrl-C at the first evaluation of trial 0
    assert tune.main(args) == 130
    assert [t.state for t in study_of(tmp_path, "intr").trials] == [TrialState.FAIL]
    assert not (tmp_path / "logs" / "ppo_intr" / "best_hyperparams.yml").exists()  # nothing completed yet
    monkeypatch.undo()
    assert tune.main([*args[:-2], "--n-trials", "1"]) == 0
    study = study_of(tmp_path, "intr")
    assert [(t.number, t.state) for t in study.trials] == [(0, TrialState.FAIL), (1, TrialState.COMPLETE)]
    assert "trial 1," in (tmp_path / "logs" / "ppo_intr" / "best_hyperparams.yml").read_text()
    # a worker with other settings would mix incomparable trials into the study: refused
    assert tune.main([*args[:-2], "--n-trials", "1", "-n", "128"]) == 2


def test_pruning_and_total_trial_budget(tmp_path, files, monkeypatch):
    calls = []

    def fake_rmse(model, env_kwargs, n):  # trial 0 (3 evaluations) scores 1, then everything scores 2
        calls.append(1)
        return (1.0 if len(calls) <= 3 else 2.0), 0

    monkeypatch.setattr(tune, "validation_rmse", fake_rmse)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where SB3 makes a folder for a model without a logger
    args = tune_args(files, tmp_path / "logs", None, "prune", "--n-evaluations", "3", "--pruner", "median",
                     "--n-startup-trials", "1", "--n-trials", "10", "--max-total-trials", "3")
    assert tune.main(args) == 0
    trials = study_of(tmp_path, "prune").trials
    assert [t.state for t in trials] == [TrialState.COMPLETE, TrialState.PRUNED, TrialState.PRUNED]
    assert trials[0].intermediate_values == {1: 1.0, 2: 1.0, 3: 1.0}
    assert trials[1].intermediate_values == {1: 2.0}  # pruned at its first evaluation
    assert tune.main(args) == 0 and len(study_of(tmp_path, "prune").trials) == 3  # the study's budget is spent
    assert list(scratch.glob("SB3-*")) == []  # the trials logged to stdout only: no SB3-<date> folder left behind


def _wait_running(url: str, study: str, n: int, procs: list[subprocess.Popen], timeout: float = 90) -> list:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        for p in procs:
            assert p.poll() is None, p.communicate()[0]
        try:
            running = optuna.load_study(study_name=study, storage=url).get_trials(states=(TrialState.RUNNING,))
        except KeyError:  # study not created yet
            running = []
        if len(running) >= n:
            return running
        time.sleep(0.3)
    raise AssertionError("the workers never started their trials")


def test_sigint_and_killed_worker_leave_failed_trials(tmp_path, files):
    """A real Ctrl-C (SIGINT) and a SIGKILL, each during a long trial of its own worker, on one study."""
    url, log = f"sqlite:///{tmp_path / 'k.db'}", tmp_path / "logs"
    # heartbeat 10 s: the Ctrl-C'd worker takes up to ~7 s to exit on a loaded 2-core machine and checks for
    # stale trials as it exits; the killed worker's last beat (at most 10 s before the kill) must then still be
    # within the grace period (2 x 10 s)
    args = tune_args(files, log, url, "k", "--n-trials", "1", "-n", "10000000", "--heartbeat", "10")
    ctrl_c, killed = procs = [start_worker(args, tmp_path) for _ in range(2)]
    _wait_running(url, "k", 2, procs)
    time.sleep(1.0)  # inside learn()
    t0 = time.perf_counter()
    ctrl_c.send_signal(signal.SIGINT)
    killed.kill()
    (rc, text), _ = finish(procs, timeout=60)
    assert rc == 130 and time.perf_counter() - t0 < 30, text
    assert "interrupted" in text
    by_worker = {t.user_attrs["worker"]: t for t in optuna.load_study(study_name="k", storage=url).trials}
    name = socket.gethostname()
    assert by_worker[f"{name}:{ctrl_c.pid}"].state == TrialState.FAIL
    assert by_worker[f"{name}:{killed.pid}"].state == TrialState.RUNNING  # nobody has noticed yet
    time.sleep(max(0.0, 20.5 - (time.perf_counter() - t0)))  # its heartbeat is now older than the grace period (2 x 10 s)
    assert tune.main(tune_args(files, log, url, "k", "--n-trials", "0", "--heartbeat", "10")) == 0  # results only
    states = [t.state for t in optuna.load_study(study_name="k", storage=url).trials]
    assert states == [TrialState.FAIL, TrialState.FAIL]


def test_search_space_mistakes_are_config_errors(tmp_path, files, capsys):
    conf, space = files
    bad = tmp_path / "bad.yml"
    for section, word in (({"learnin_rate": {"type": "float", "low": 1e-4, "high": 1e-3}}, "did you mean 'learning_rate'"),
                          ({"env_kwargs.residual_scal": {"type": "float", "low": 1, "high": 2}}, "residual_scale"),
                          ({"n_steps": {"type": "categorical", "choices": [[1, 2]]}}, "choices must be"),
                          ({"gamma": {"type": "float", "low": 0.99, "high": 0.9}}, "low <= high")):
        bad.write_text(yaml.safe_dump({"ppo": section}))
        assert tune.main(tune_args((conf, bad), tmp_path / "logs", None, "x", "--n-trials", "1")) == 2
        err = capsys.readouterr().err
        assert err.startswith("pdr-tune: error: ") and "search space" in err and word in err, err
    assert not (tmp_path / "logs" / "ppo_x.db").exists()  # checked before any storage is touched
