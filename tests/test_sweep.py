"""Tests of ``pdr-sweep`` (pdr_gym.agents.sweep): (configuration, seed) jobs in an Optuna study.

Every job is a tiny PPO (2 robots, 8-unit layers, a few hundred timesteps) on
100-step episodes (``n_via_points: 1``), evaluated on the paper trajectory and 2
test trajectories; the time goes to starting the pdr-train processes.

* one machine (the default SQLite study in the output folder): seeds train in
  parallel, a failed seed is reported and tried again by the next pdr-sweep,
  done seeds are kept, a worker with other settings is refused;
* Ctrl-C stops the trainings (they save), the table reports them, the
  interrupted job goes back to the queue;
* two worker processes on a throw-away PostgreSQL server (the ``postgres_url``
  fixture of conftest.py, skipped without the PostgreSQL binaries): every job
  runs exactly once, and the table gathered from the database equals a one-machine
  sweep of the same jobs, number for number (training is deterministic per seed);
* a worker killed (SIGKILL) mid-training: its job goes stale, the other worker
  stops the orphaned training, resumes its run folder and completes the job,
  which ends COMPLETE exactly once.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

import pdr_gym.agents.sweep as sweep
from pdr_gym.agents.common import ALGOS
from pdr_gym.agents.sweep import main as sweep_main

ENV = "PDR-Track-v0"
BASE = {"n_timesteps": 256, "policy": "MlpPolicy", "n_envs": 2, "normalize": True, "n_steps": 32, "batch_size": 32,
        "n_epochs": 2, "gamma": 0.97, "learning_rate": "lin_3e-4",
        "policy_kwargs": "dict(net_arch=[8, 8], log_std_init=-1.0)", "env_kwargs": {"trajectory": "random"}}
CHILD_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "PYTHONUNBUFFERED": "1"}
HOST = socket.gethostname()


@pytest.fixture
def conf(tmp_path):
    path = tmp_path / "base.yml"
    path.write_text(yaml.safe_dump({ENV: BASE}))
    return path


def train_args(conf: Path, n: int = 256, eval_freq: int = 128) -> list[str]:
    """The pass-through pdr-train options of every test sweep, and the evaluation size."""
    return ["--n-trajectories", "2", "-conf", str(conf), "-n", str(n), "--env-kwargs", "n_via_points:1",
            "--eval-freq", str(eval_freq), "--eval-episodes", "1", "--verbose", "0"]


_STARTED: list[subprocess.Popen] = []
_TRAININGS: list[int] = []  # pdr-train processes a killed worker may have left behind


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
    while _TRAININGS:
        pid = _TRAININGS.pop()
        try:
            if b"pdr_gym.agents.train" in Path(f"/proc/{pid}/cmdline").read_bytes():
                os.kill(pid, signal.SIGKILL)
        except OSError:  # gone
            pass


def start_sweep(args: list[str], cwd: Path, ignore_sigint: bool = False) -> subprocess.Popen:
    """``ignore_sigint``: start it as a shell's background job is started (``cmd &``, ``nohup``): SIGINT ignored."""
    pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
    p = subprocess.Popen([sys.executable, "-m", "pdr_gym.agents.sweep", *args], cwd=cwd, env=CHILD_ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=pre)
    _STARTED.append(p)
    return p


def finish(procs: list[subprocess.Popen], timeout: float = 240) -> list[tuple[int, str]]:
    out = []
    for p in procs:
        text, _ = p.communicate(timeout=timeout)
        out.append((p.returncode, text))
    return out


def run_folders(log: Path) -> list[Path]:
    return sorted((log / "ppo").glob(f"{ENV}_*"))


def numbers(data: dict) -> dict:
    """What a sweep table says about the agents, without where and when they ran."""
    keep = ("seed", "status", "paper_rmse", "random_rmse", "random_rmse_std_over_trajectories", "paper_terminated",
            "random_terminated", "note")
    return {"summary": data["summary"], "baseline": data["baseline"], "seeds": data["seeds"],
            "runs": [{k: r.get(k) for k in keep} | {"model": Path(r["model"]).name} for r in data["runs"]]}


def wait_for(what, procs: list[subprocess.Popen], timeout: float = 120):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        for p in procs:
            assert p.poll() is None, p.communicate()[0]
        found = what()
        if found:
            return found
        time.sleep(0.2)
    raise AssertionError("timed out")


# --------------------------------------------------------------------------- one machine
def test_sweep_trains_seeds_in_parallel_reports_a_failed_seed_and_retries_it(tmp_path, conf, monkeypatch, capsys):
    command = sweep._Jobs.command

    def broken_seed_1(self, seed):  # seed 1 gets an unknown env option: pdr-train exits 2
        return command(self, seed) + (["--env-kwargs", "not_an_option:1"] if seed == 1 else [])

    monkeypatch.setattr(sweep._Jobs, "command", broken_seed_1)
    log, out = tmp_path / "logs", tmp_path / "sweep"
    args = ["--algo", "ppo", "--seeds", "0", "1", "--workers", "2", "-f", str(log), "-o", str(out), *train_args(conf)]
    assert sweep_main(args) == 1
    data = json.loads((out / "sweep.json").read_text())
    runs = {r["seed"]: r for r in data["runs"]}
    assert runs[1]["status"] == "failed" and runs[1]["returncode"] == 2 and "not_an_option" in runs[1]["error"]
    r = runs[0]
    assert r["status"] == "done" and r["model"].endswith("best_model.zip"), r
    assert yaml.safe_load((Path(r["run_dir"]) / "config.yml").read_text())["seed"] == 0
    assert len(r["paper_rmse"]) == 3 and len(r["random_rmse"]) == 3 and 0 < min(r["random_rmse"]) < 0.01
    summary = data["summary"]
    assert summary["seeds_done"] == [0] and summary["seeds_not_done"] == {"1": "failed"}
    assert summary["random_rmse_mean"] == pytest.approx(sum(r["random_rmse"]) / 3)
    table = (out / "sweep.md").read_text()
    assert "FAILED (exit 2)" in table and "mean +- std (1 of 2 seeds)" in table and "fuzzy alone" in table
    assert len(run_folders(log)) == 1  # the failed seed left no run folder behind
    study = optuna.load_study(study_name="sweep_ppo", storage=f"sqlite:///{out / 'sweep.db'}")
    assert sorted((t.user_attrs["seed"], t.state) for t in study.trials) == [(0, TrialState.COMPLETE), (1, TrialState.FAIL)]
    assert study.trials[0].value == pytest.approx(summary["random_rmse_mean"])  # a job's value: its test RMSE

    # a worker with other settings would mix incomparable runs into the sweep: refused, nothing runs
    capsys.readouterr()
    assert sweep_main([*args, "-n", "512"]) == 2
    assert "other settings (pdr-train n_timesteps: study has 256, got 512)" in capsys.readouterr().err
    assert sweep_main(["--gather", "--storage", f"sqlite:///{out / 'sweep.db'}", "--study-name", "nope"]) == 2

    # the same command again: the failed seed runs again, the done one is kept
    monkeypatch.undo()
    assert sweep_main(args) == 0
    data = json.loads((out / "sweep.json").read_text())
    assert data["summary"]["seeds_done"] == [0, 1] and data["runs"][0] == r
    assert len(run_folders(log)) == 2
    assert sweep_main(["--gather", "-o", str(out)]) == 0  # the table again, from the study alone
    assert numbers(json.loads((out / "sweep.json").read_text())) == numbers(data)


@pytest.mark.parametrize("background", [False, True], ids=["ctrl-c", "sigterm-to-a-background-job"])
def test_sweep_ctrl_c_stops_the_trainings_and_reports_them(tmp_path, conf, background):
    """Ctrl-C at a terminal; or SIGTERM to a sweep started as a background job (SIGINT ignored, which its
    trainings inherit: they must be stopped by a signal they do not ignore, or they run on, orphaned)."""
    log, out = tmp_path / "logs", tmp_path / "sweep"
    p = start_sweep(["--algo", "ppo", "--seeds", "0", "1", "--workers", "1", "-f", str(log), "-o", str(out),
                     *train_args(conf, n=10_000_000, eval_freq=64)], tmp_path, ignore_sigint=background)
    evaluations = log / "ppo" / f"{ENV}_1" / "evaluations.npz"
    wait_for(evaluations.is_file, [p], timeout=90)  # seed 0 is inside learn()
    p.send_signal(signal.SIGTERM if background else signal.SIGINT)
    ((rc, text),) = finish([p], timeout=60)
    assert rc == 130, text
    runs = {r["seed"]: r for r in json.loads((out / "sweep.json").read_text())["runs"]}
    assert runs[0]["status"] == "interrupted" and runs[0]["returncode"] == 130
    assert (Path(runs[0]["run_dir"]) / f"{ENV}.zip").is_file()  # pdr-train saved its model on the SIGTERM
    assert runs[1]["status"] == "not started" and not (log / "ppo" / f"{ENV}_2").exists()
    table = (out / "sweep.md").read_text()
    assert "INTERRUPTED (exit 130)" in table and "NOT STARTED" in table
    # not done: the interrupted job is back in the queue (the same command resumes its run), seed 1 waits
    study = optuna.load_study(study_name="sweep_ppo", storage=f"sqlite:///{out / 'sweep.db'}")
    assert [(t.user_attrs["seed"], t.state) for t in study.trials] == [
        (0, TrialState.FAIL), (1, TrialState.WAITING), (0, TrialState.WAITING)]
    assert study.trials[2].user_attrs["run_dir"] == runs[0]["run_dir"]


# --------------------------------------------------------------------------- several workers, one database
def test_two_postgresql_workers_run_each_job_once_and_the_gathered_table_equals_one_machine(tmp_path, conf, postgres_url):
    seeds = ["0", "1"]
    log = tmp_path / "pg_logs"
    procs = [start_sweep(["--algo", "ppo", "--seeds", *seeds, "--workers", "1", "-f", str(log), "-o", str(tmp_path / f"w{i}"),
                          "--storage", postgres_url, "--study-name", "pg", *train_args(conf)], tmp_path) for i in range(2)]
    for rc, text in finish(procs):
        assert rc == 0, text
        assert "s3cret" not in text and "pdr:***@127.0.0.1" in text  # the password is never printed
    trials = optuna.load_study(study_name="pg", storage=postgres_url).get_trials()
    # no job ran twice: one trial per seed, completed at its first attempt, one run folder per seed
    assert sorted(t.user_attrs["seed"] for t in trials) == [0, 1]
    assert all(t.state == TrialState.COMPLETE and t.user_attrs["attempt"] == 1 for t in trials)
    assert {t.user_attrs["worker"] for t in trials} == {f"{HOST}:{p.pid}" for p in procs}  # both claimed jobs
    folders = run_folders(log)
    assert sorted(yaml.safe_load((f / "config.yml").read_text())["seed"] for f in folders) == [0, 1]
    assert {t.user_attrs["run_dir"] for t in trials} == {str(f.resolve()) for f in folders}

    # the table from the database alone, anywhere, equals a one-machine sweep of the same jobs
    gathered = tmp_path / "gathered"
    assert sweep_main(["--storage", postgres_url, "--study-name", "pg", "--gather", "-o", str(gathered)]) == 0
    text = (gathered / "sweep.json").read_text()
    assert "s3cret" not in text
    pg = json.loads(text)
    assert pg["summary"]["seeds_done"] == [0, 1] and pg["study_name"] == "pg"
    one = tmp_path / "one"
    assert sweep_main(["--algo", "ppo", "--seeds", *seeds, "--workers", "2", "-f", str(tmp_path / "one_logs"),
                       "-o", str(one), *train_args(conf)]) == 0
    local = json.loads((one / "sweep.json").read_text())
    assert numbers(pg) == numbers(local)
    assert len({json.dumps(r["random_rmse"]) for r in local["runs"]}) == 2  # the seeds gave different agents
    for i in range(2):  # every worker wrote the whole table too
        assert numbers(json.loads((tmp_path / f"w{i}" / "sweep.json").read_text())) == numbers(pg)


def test_a_killed_workers_job_is_run_again_and_completes_once(tmp_path, conf, postgres_url):
    """Two workers, one job: the worker that claims it is killed (SIGKILL) while training; the other takes over."""
    log, n = tmp_path / "logs", 3000
    procs = [start_sweep(["--algo", "ppo", "--seeds", "0", "--workers", "1", "-f", str(log), "-o", str(tmp_path / f"w{i}"),
                          "--storage", postgres_url, "--study-name", "kill", "--heartbeat", "1",
                          *train_args(conf, n=n, eval_freq=1000)], tmp_path) for i in range(2)]

    def training():
        try:
            running = optuna.load_study(study_name="kill", storage=postgres_url).get_trials(states=(TrialState.RUNNING,))
        except KeyError:  # not created yet
            return None
        for t in running:
            run = t.user_attrs.get("run_dir")
            if run and (Path(run) / "evaluations.npz").is_file():  # inside learn()
                return t
        return None

    first = wait_for(training, procs)
    (killed,) = [p for p in procs if f"{HOST}:{p.pid}" == first.user_attrs["worker"]]
    (survivor,) = [p for p in procs if p is not killed]
    orphan = first.user_attrs["train_pid"]
    _TRAININGS.append(orphan)
    killed.kill()  # its pdr-train, in its own session, trains on: the survivor must stop it before resuming
    killed.communicate()
    ((rc, text),) = finish([survivor])
    assert rc == 0, text

    trials = optuna.load_study(study_name="kill", storage=postgres_url).get_trials()
    assert [(t.number, t.state) for t in trials] == [(first.number, TrialState.FAIL), (1, TrialState.COMPLETE)]
    retry = trials[1]
    assert retry.system_attrs["failed_trial"] == first.number and retry.user_attrs["seed"] == 0
    assert retry.user_attrs["worker"] == f"{HOST}:{survivor.pid}" and retry.user_attrs["attempt"] == 2
    assert not sweep._alive_training(orphan, 0, first.user_attrs["run_dir"])
    # the retry continued the dead worker's run in its folder (--resume), to the full budget
    assert retry.user_attrs["resumed"] and retry.user_attrs["run_dir"] == first.user_attrs["run_dir"]
    assert retry.user_attrs["command"][:3] == ["pdr-train", "--resume", first.user_attrs["run_dir"]]
    assert [f.resolve() for f in run_folders(log)] == [Path(first.user_attrs["run_dir"])]
    config = yaml.safe_load((Path(first.user_attrs["run_dir"]) / "config.yml").read_text())
    assert len(config["run"]["resumed"]) == 1 and config["seed"] == 0
    model = ALGOS["ppo"].load(Path(first.user_attrs["run_dir"]) / f"{ENV}.zip", device="cpu")
    assert model.num_timesteps >= n
    assert sweep_main(["--storage", postgres_url, "--study-name", "kill", "--gather", "-o", str(tmp_path / "g")]) == 0
    data = json.loads((tmp_path / "g" / "sweep.json").read_text())
    assert data["summary"]["seeds_done"] == [0] and data["runs"][0]["trials"] == [0, 1]
