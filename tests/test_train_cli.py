"""End-to-end tests of the training CLI (pdr_gym.agents.train) and of the residual zero initialisation.

Every run is a few hundred timesteps of a tiny network on 100-step episodes
(``n_via_points: 1``), so the whole file takes well under a minute on 2 CPU cores.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from stable_baselines3.common.vec_env import VecNormalize

from pdr_gym.agents.common import ALGOS, companion_paths, parse_env_kwargs
from pdr_gym.agents.residual import output_layer, zero_init_residual
from pdr_gym.agents.train import main
from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

ENV = "PDR-Track-v0"
SHORT_EPISODES = ["--env-kwargs", "trajectory:'random'", "n_via_points:1"]

TINY = {  # hyperparameter sections of tiny test configs (zoo format)
    "ppo": {"n_timesteps": 256, "policy": "MlpPolicy", "n_envs": 2, "normalize": True,
            "n_steps": 32, "batch_size": 32, "n_epochs": 2, "gamma": 0.97,
            "policy_kwargs": "dict(net_arch=[8, 8], log_std_init=-1.0)", "env_kwargs": {"trajectory": "paper"}},
    "sac": {"n_timesteps": 300, "policy": "MlpPolicy", "n_envs": 2, "learning_starts": 50, "batch_size": 32,
            "buffer_size": 2000, "gamma": 0.97, "policy_kwargs": "dict(net_arch=[8, 8])"},
    "td3": {"n_timesteps": 300, "policy": "MlpPolicy", "n_envs": 2, "learning_starts": 50, "batch_size": 32,
            "buffer_size": 2000, "gamma": 0.97, "noise_type": "normal", "noise_std": 0.1,
            "policy_kwargs": "dict(net_arch=[8, 8])"},
}


def write_conf(tmp_path: Path, algo: str, **changes) -> Path:
    section = {**TINY[algo], **changes}
    path = tmp_path / f"{algo}_tiny.yml"
    path.write_text(yaml.safe_dump({ENV: section}))
    return path


def run_dirs(log: Path, algo: str) -> list[Path]:
    return sorted((log / algo).glob(f"{ENV}_*"), key=lambda p: int(p.name.rsplit("_", 1)[1]))


# --------------------------------------------------------------------------- residual initialisation
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_zero_init_residual_outputs_exactly_the_baseline(algo):
    env = PDRTrackSB3VecEnv(num_envs=2, seed=0, trajectory="random", n_via_points=1)
    model = ALGOS[algo]("MlpPolicy", env, policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    obs = np.random.default_rng(1).normal(0.0, 3.0, (64, env.observation_space.shape[0])).astype(np.float32)
    assert np.any(model.predict(obs, deterministic=True)[0] != 0.0)  # SB3's own init is not the baseline
    zero_init_residual(model)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (64, 3)
    np.testing.assert_array_equal(action, 0.0)
    layer = output_layer(model)
    assert not layer.weight.any() and not layer.bias.any()
    if algo == "td3":  # the target actor starts at the baseline too
        for p, q in zip(model.actor.parameters(), model.actor_target.parameters()):
            assert np.array_equal(p.detach().numpy(), q.detach().numpy())
    if algo == "sac":  # exploration noise layer untouched
        assert model.actor.log_std.weight.abs().sum() > 0
    # the environment really is the baseline under that policy: zero residual force
    env.step(model.predict(env.reset(), deterministic=True)[0])
    np.testing.assert_array_equal(env.core.residual, 0.0)


# --------------------------------------------------------------------------- end to end
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_train_checkpoint_eval_config_and_resume(tmp_path, algo):
    log = tmp_path / "logs"
    conf = write_conf(tmp_path, algo)
    common = ["--algo", algo, "-conf", str(conf), "-f", str(log), "--verbose", "0", *SHORT_EPISODES]
    assert main([*common, "--seed", "3", "--eval-freq", "100", "--eval-episodes", "1", "--save-freq", "128"]) == 0

    (run,) = run_dirs(log, algo)
    assert run.name == f"{ENV}_1"
    assert (run / "rl_model_128_steps.zip").is_file()
    vecnorm, buffer = companion_paths(run / "rl_model_128_steps.zip")
    assert vecnorm.is_file() == (algo == "ppo")  # normalize: true only in the PPO config
    assert buffer.is_file() == (algo != "ppo")
    assert (run / "best_model.zip").is_file()
    evals = np.load(run / "evaluations.npz")
    assert len(evals["timesteps"]) >= 2 and evals["results"].shape[1] == 1
    assert np.all(evals["ep_lengths"] == 100)  # n_via_points: 1 -> 100-step held-out trajectories
    final = run / f"{ENV}.zip"
    assert final.is_file()
    assert (run / "vecnormalize.pkl").is_file() == (algo == "ppo")
    assert (run / "replay_buffer.pkl").is_file() == (algo != "ppo")
    assert (run / "args.yml").is_file() and (run / "monitor.csv").is_file() and (run / "progress.csv").is_file()

    config = yaml.safe_load((run / "config.yml").read_text())
    section, meta = config[ENV], config["run"]
    assert config["algo"] == algo and config["seed"] == 3 and config["env"] == ENV
    assert section["batch_size"] == 32 and section["gamma"] == 0.97 and section["n_envs"] == 2
    assert section["n_timesteps"] == TINY[algo]["n_timesteps"]  # from the file: no -n given
    assert "learning_rate" in section  # SB3 defaults recorded too: fully resolved
    assert section["env_kwargs"] == {"trajectory": "random", "n_via_points": 1}  # CLI over the file
    assert config["env_kwargs"] == section["env_kwargs"] and meta["residual_init"] == "zero"
    assert meta["versions"]["stable_baselines3"] and meta["versions"]["torch"]

    first = ALGOS[algo].load(final, device="cpu")
    assert first.num_timesteps >= TINY[algo]["n_timesteps"]

    # continue training from the final model: a new run folder, the step count goes on
    assert main([*common, "-i", str(final), "-n", "64", "--eval-freq", "-1"]) == 0
    run2 = run_dirs(log, algo)[-1]
    assert run2.name == f"{ENV}_2"
    second = ALGOS[algo].load(run2 / f"{ENV}.zip", device="cpu")
    assert second.num_timesteps >= first.num_timesteps + 64
    if algo == "ppo":  # normalisation statistics carried over and still updated
        before = VecNormalize.load(str(run / "vecnormalize.pkl"), PDRTrackSB3VecEnv(2, n_via_points=1))
        after = VecNormalize.load(str(run2 / "vecnormalize.pkl"), PDRTrackSB3VecEnv(2, n_via_points=1))
        assert after.obs_rms.count > before.obs_rms.count
        # config.yml is itself a hyperparameter file: the run can be reproduced from it
        assert main(["--algo", "ppo", "-conf", str(run / "config.yml"), "-f", str(log), "--verbose", "0",
                     "-n", "64", "--eval-freq", "-1"]) == 0
    else:  # the replay buffer came along: it holds both runs' transitions
        second.load_replay_buffer(run2 / "replay_buffer.pkl")
        first.load_replay_buffer(run / "replay_buffer.pkl")
        assert second.replay_buffer.size() == first.replay_buffer.size() + 64 // 2


def test_same_seed_same_agent(tmp_path):
    log = tmp_path / "logs"
    args = ["--algo", "ppo", "-conf", str(write_conf(tmp_path, "ppo")), "-f", str(log), "--verbose", "0",
            "--eval-freq", "-1", *SHORT_EPISODES]
    assert main([*args, "--seed", "5"]) == 0 and main([*args, "--seed", "5"]) == 0 and main([*args, "--seed", "6"]) == 0
    a, b, c = (ALGOS["ppo"].load(run / f"{ENV}.zip", device="cpu").policy.state_dict() for run in run_dirs(log, "ppo"))
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a)
    assert not all(np.array_equal(a[k].numpy(), c[k].numpy()) for k in a)


def test_resume_errors_are_named(tmp_path, capsys):
    log = tmp_path / "logs"
    args = ["-f", str(log), "--verbose", "0", "--eval-freq", "-1", *SHORT_EPISODES]
    assert main(["--algo", "ppo", "-i", str(tmp_path / "missing.zip"), *args]) == 2
    assert "--trained-agent" in capsys.readouterr().err
    assert main(["--algo", "td3", "-conf", str(write_conf(tmp_path, "td3", n_timesteps=100)), *args]) == 0
    saved = run_dirs(log, "td3")[0] / f"{ENV}.zip"
    assert main(["--algo", "ppo", "-conf", str(write_conf(tmp_path, "ppo")), "-i", str(saved), *args]) == 2
    err = capsys.readouterr().err
    assert "--trained-agent" in err and str(saved) in err
    assert not (log / "ppo").exists() or not list((log / "ppo").iterdir())  # no half-made run left


def test_keyboard_interrupt_saves_everything(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the middle of an update (here: PPO.train raising it) still writes model and stats."""
    ppo = ALGOS["ppo"]
    real_train = ppo.train
    calls = []

    def interrupted_train(self):
        calls.append(self.num_timesteps)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real_train(self)

    monkeypatch.setattr(ppo, "train", interrupted_train)
    log = tmp_path / "logs"
    rc = main(["--algo", "ppo", "-conf", str(write_conf(tmp_path, "ppo", n_timesteps=10_000)), "-f", str(log),
               "--verbose", "0", "--eval-freq", "-1", *SHORT_EPISODES])
    assert rc == 130
    (run,) = run_dirs(log, "ppo")
    model = ppo.load(run / f"{ENV}.zip", device="cpu")
    assert model.num_timesteps == calls[-1] == 128  # two rollouts of 32 steps x 2 envs
    assert (run / "vecnormalize.pkl").is_file()
    err = capsys.readouterr().err
    assert "Interrupted at 128 timesteps" in err and str(run / f"{ENV}.zip") in err


# --------------------------------------------------------------------------- errors
@pytest.mark.parametrize("argv, parts", [
    (["--algo", "dqn"], ["--algo", "'dqn'", "ppo"]),
    (["--algo", "ppo", "--env-kwargs", "residual_scale"], ["key:value"]),
], ids=["unknown-algo", "malformed-env-kwargs"])
def test_usage_errors_exit_2(capsys, argv, parts):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert all(part in err for part in parts), err


def _other_env_conf(tmp_path: Path) -> Path:
    conf = tmp_path / "other.yml"
    conf.write_text(yaml.safe_dump({"Pendulum-v1": {"n_timesteps": 10}}))
    return conf


@pytest.mark.parametrize("algo, make_conf, parts", [
    ("ppo", lambda tmp: write_conf(tmp, "ppo", n_stepz=64), ["'n_stepz'", "did you mean 'n_steps'", "{conf}"]),
    ("ppo", lambda tmp: write_conf(tmp, "ppo", policy_kwargs="dict(net_arch=[8, 8]"), ["policy_kwargs"]),
    ("sac", lambda tmp: tmp / "nope.yml", ["--conf-file", "{conf}"]),
    ("td3", _other_env_conf, [ENV, "Pendulum-v1"]),
], ids=["unknown-key", "bad-value", "missing-file", "no-env-section"])
def test_a_bad_hyperparameter_file_is_named(tmp_path, capsys, algo, make_conf, parts):
    conf = make_conf(tmp_path)
    assert main(["--algo", algo, "-conf", str(conf), "-f", str(tmp_path / "logs")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and all(p.replace("{conf}", str(conf)) in err for p in parts), err
    assert not (tmp_path / "logs").exists()  # nothing written for a rejected configuration


@pytest.mark.parametrize("kwarg, named", [("n_via_pointz:3", "n_via_pointz"), ("n_via_points:0", "n_via_points"),
                                          ("trajectory:'spiral'", "trajectory")])
def test_bad_env_kwargs_surface_the_env_config_error(tmp_path, capsys, kwarg, named):
    conf = write_conf(tmp_path, "ppo")
    assert main(["--algo", "ppo", "-conf", str(conf), "-f", str(tmp_path / "logs"), "--env-kwargs", kwarg]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and named in err and "Traceback" not in err
    assert not (tmp_path / "logs").exists()


def test_env_kwargs_syntax_zoo_pairs_and_mappings():
    assert parse_env_kwargs(["trajectory:'random'", "baseline:None", "residual_scale:5.0", "randomize:{m_MP: 0.3}"]) == {
        "trajectory": "random", "baseline": None, "residual_scale": 5.0, "randomize": {"m_MP": 0.3}}
    assert parse_env_kwargs(['{"n_via_points": 1, "baseline": null}']) == {"n_via_points": 1, "baseline": None}
    assert parse_env_kwargs(["{trajectory: random, baseline: None}"]) == {"trajectory": "random", "baseline": None}
    with pytest.raises(ValueError, match="key:value"):
        parse_env_kwargs(["residual_scale=5"])


# --------------------------------------------------------------------------- interrupt, resume, budgets
def _interrupt_at_second_update(monkeypatch, algo: str) -> list[int]:
    """Make ``algo``'s second gradient update raise KeyboardInterrupt (what Ctrl-C does), once."""
    cls = ALGOS[algo]
    real_train = cls.train
    calls: list[int] = []

    def interrupted_train(self, *args, **kwargs):
        calls.append(self.num_timesteps)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_train(self, *args, **kwargs)

    monkeypatch.setattr(cls, "train", interrupted_train)
    return calls


def _printed_command(err: str) -> list[str]:
    line = next(ln for ln in err.splitlines() if "Continue with: pdr-train " in ln)
    return line.split("Continue with: pdr-train ", 1)[1].split()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_printed_continue_command_resumes_the_same_run(tmp_path, monkeypatch, capsys, algo):
    """The command printed at an interrupt, run verbatim from another folder, finishes the same run."""
    log = tmp_path / "logs"
    budget = 512 if algo == "ppo" else 400
    conf = write_conf(tmp_path, algo, n_timesteps=budget)
    calls = _interrupt_at_second_update(monkeypatch, algo)
    rc = main(["--algo", algo, "-conf", str(conf), "-f", str(log), "--verbose", "0", "--eval-freq", "100",
               "--eval-episodes", "2", *SHORT_EPISODES])
    assert rc == 130 and len(calls) == 2
    (run,) = run_dirs(log, algo)
    stopped = ALGOS[algo].load(run / f"{ENV}.zip", device="cpu")
    assert 0 < stopped.num_timesteps < budget
    evals_before = np.load(run / "evaluations.npz")["timesteps"]
    progress_rows = len((run / "progress.csv").read_text().splitlines())
    monitor_rows = len((run / "monitor.csv").read_text().splitlines())
    if algo != "ppo":
        stopped.load_replay_buffer(run / "replay_buffer.pkl")
        stored = stopped.replay_buffer.size()
        assert stored > 0
    else:
        count_before = VecNormalize.load(str(run / "vecnormalize.pkl"), PDRTrackSB3VecEnv(2, n_via_points=1)).obs_rms.count
    cmd = _printed_command(capsys.readouterr().err)
    assert cmd == ["--resume", str(run)]

    monkeypatch.undo()
    monkeypatch.chdir(tmp_path / "..")  # run verbatim from another folder: nothing lands in ./logs
    assert main(cmd) == 0
    assert run_dirs(log, algo) == [run]  # the same run, no new folder
    assert not (Path.cwd() / "logs").exists()
    done = ALGOS[algo].load(run / f"{ENV}.zip", device="cpu")
    assert budget <= done.num_timesteps < budget + 200  # counted on to the run's own budget, not restarted
    evals = np.load(run / "evaluations.npz")
    assert np.array_equal(evals["timesteps"][: len(evals_before)], evals_before)  # appended
    assert evals["timesteps"][-1] == done.num_timesteps and np.all(np.diff(evals["timesteps"]) > 0)
    assert len((run / "progress.csv").read_text().splitlines()) > progress_rows
    monitor = (run / "monitor.csv").read_text().splitlines()
    assert len(monitor) > monitor_rows and sum(ln.startswith("#") for ln in monitor) == 1  # one header
    config = yaml.safe_load((run / "config.yml").read_text())
    assert config["run"]["resumed"][0]["command"][1:] == cmd
    if algo == "ppo":  # the statistics were loaded and went on updating
        after = VecNormalize.load(str(run / "vecnormalize.pkl"), PDRTrackSB3VecEnv(2, n_via_points=1))
        assert after.obs_rms.count == count_before + done.num_timesteps - stopped.num_timesteps + 2  # + the reset of 2 envs
    else:  # the replay buffer came along and grew
        done.load_replay_buffer(run / "replay_buffer.pkl")
        assert done.replay_buffer.size() == stored + (done.num_timesteps - stopped.num_timesteps) // 2
    # a complete run says so, and trains nothing more
    assert main(["--resume", str(run), "--verbose", "0"]) == 0
    assert ALGOS[algo].load(run / f"{ENV}.zip", device="cpu").num_timesteps == done.num_timesteps


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_continue_from_run_config_and_model(tmp_path, algo):
    """``-conf <run>/config.yml -i <model>`` (a new run from a saved one) works for every algorithm."""
    log = tmp_path / "logs"
    common = ["--algo", algo, "-f", str(log), "--verbose", "0", "--eval-freq", "-1", *SHORT_EPISODES]
    assert main([*common, "-conf", str(write_conf(tmp_path, algo))]) == 0
    (run,) = run_dirs(log, algo)
    first = ALGOS[algo].load(run / f"{ENV}.zip", device="cpu")
    assert main([*common, "-conf", str(run / "config.yml"), "-i", str(run / f"{ENV}.zip"), "-n", "64"]) == 0
    second = ALGOS[algo].load(run_dirs(log, algo)[-1] / f"{ENV}.zip", device="cpu")
    assert second.num_timesteps >= first.num_timesteps + 64


#: Real trainings stopped by a signal: checkpoint every ``save_freq`` steps, the first checkpoint within ``wait`` s.
STOPPED_RUNS = {"sac": {"save_freq": 100, "wait": 60}, "ppo": {"save_freq": 256, "wait": 90}}


@pytest.mark.parametrize("algo, sig", [("sac", signal.SIGINT), ("ppo", signal.SIGINT), ("ppo", signal.SIGTERM),
                                       ("ppo", signal.SIGHUP)],
                         ids=["sac-SIGINT", "ppo-SIGINT", "ppo-SIGTERM", "ppo-SIGHUP"])
def test_stop_signals_save_the_run_and_print_the_resume_command(tmp_path, algo, sig):
    """A real Ctrl-C (SIGINT) to ``python -m pdr_gym.agents.train``, SIGTERM (timeout, kill, schedulers, docker
    stop) and SIGHUP: exit 130, nothing lost (model, VecNormalize stats or replay buffer), the resume hint printed."""
    log = tmp_path / "logs"
    save_freq, wait = STOPPED_RUNS[algo]["save_freq"], STOPPED_RUNS[algo]["wait"]
    conf = write_conf(tmp_path, algo, n_timesteps=10_000_000)
    cmd = [sys.executable, "-m", "pdr_gym.agents.train", "--algo", algo, "-conf", str(conf), "-f", str(log),
           "--verbose", "0", "--eval-freq", "-1", "--save-freq", str(save_freq), *SHORT_EPISODES]
    # training is under way once a checkpoint is written (an off-policy one's replay buffer last)
    ready = f"{algo}/{ENV}_1/" + ("rl_model_*_steps.zip" if algo == "ppo" else "rl_model_replay_buffer_*_steps.pkl")
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        deadline = time.monotonic() + wait
        while not list(log.glob(ready)):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, f"no checkpoint within {wait} s"
            time.sleep(0.1)
        proc.send_signal(sig)  # at once: often while the checkpoint callback runs, between a step's count and store
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    run = log / algo / f"{ENV}_1"
    assert proc.returncode == 130, err
    assert "Interrupted at" in err and _printed_command(err) == ["--resume", str(run)]
    model = ALGOS[algo].load(run / f"{ENV}.zip", device="cpu")
    assert model.num_timesteps >= save_freq
    if algo == "ppo":
        assert (run / "vecnormalize.pkl").is_file()
    else:
        assert str(run / "replay_buffer.pkl") in err
        model.load_replay_buffer(run / "replay_buffer.pkl")
        assert model.replay_buffer.size() == min(model.num_timesteps // 2, 1000)  # 2 envs, buffer_size 2000


def _signal_once(monkeypatch, cls, name: str, sig: int, at: int, then=None) -> list[int]:
    """Patch ``cls.name`` to send ``sig`` to this process once the model counts ``at`` timesteps; returns the count
    at the signal, then ``then`` (appended right after the signal returned, i.e. if it did not stop training)."""
    real = getattr(cls, name)
    seen: list[int] = []

    def patched(self, *args, **kwargs):
        steps = (self.model if hasattr(self, "model") else self).num_timesteps
        if not seen and steps >= at:
            seen.append(steps)
            os.kill(os.getpid(), sig)  # Python runs the handler here, before the next line
            seen.append(then)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(cls, name, patched)
    return seen


@pytest.mark.parametrize("algo, sig", [("sac", signal.SIGINT), ("td3", signal.SIGTERM)], ids=["sac-SIGINT", "td3-SIGTERM"])
def test_a_signal_between_a_steps_count_and_its_store_waits_for_the_store(tmp_path, monkeypatch, capsys, algo, sig):
    """SB3 counts an off-policy step, runs the callbacks (here they get a real signal), then stores the step's
    transitions: the signal is held until they are stored, so the saved count and buffer agree."""
    from stable_baselines3.common.callbacks import CallbackList

    seen = _signal_once(monkeypatch, CallbackList, "_on_step", sig, at=120, then="callback went on")
    log = tmp_path / "logs"
    rc = main(["--algo", algo, "-conf", str(write_conf(tmp_path, algo, n_timesteps=10_000)), "-f", str(log),
               "--verbose", "0", "--eval-freq", "-1", "--save-freq", "1000", *SHORT_EPISODES])
    assert rc == 130 and seen == [120, "callback went on"]  # held: the callback finished its step
    (run,) = run_dirs(log, algo)
    model = ALGOS[algo].load(run / f"{ENV}.zip", device="cpu")
    model.load_replay_buffer(run / "replay_buffer.pkl")
    assert model.num_timesteps == 120  # stopped in the step it was sent in, once that step was stored
    assert model.replay_buffer.size() == 60  # 2 envs: every counted step's transitions
    assert "Interrupted at 120 timesteps" in capsys.readouterr().err


def test_a_signal_outside_a_step_stops_training_at_once(tmp_path, monkeypatch, capsys):
    """A signal during SAC's gradient update (outside the window) stops it there, not at the next step."""
    seen = _signal_once(monkeypatch, ALGOS["sac"], "train", signal.SIGTERM, at=100, then="update ran on")
    log = tmp_path / "logs"
    rc = main(["--algo", "sac", "-conf", str(write_conf(tmp_path, "sac", n_timesteps=10_000)), "-f", str(log),
               "--verbose", "0", "--eval-freq", "-1", *SHORT_EPISODES])
    assert rc == 130 and seen == [100]  # raised inside the update
    (run,) = run_dirs(log, "sac")
    model = ALGOS["sac"].load(run / f"{ENV}.zip", device="cpu")
    model.load_replay_buffer(run / "replay_buffer.pkl")
    assert model.num_timesteps == 100 and model.replay_buffer.size() == 50


@pytest.mark.parametrize("algo, file", [("ppo", "rl_model_128_steps.zip"), ("sac", "rl_model_100_steps.zip"),
                                        ("ppo", "best_model.zip")])
def test_a_signal_while_a_file_is_written_waits_for_the_whole_file(tmp_path, monkeypatch, capsys, algo, file):
    """A stop signal arriving while a checkpoint or the best model is written during training (SB3's own checkpoint
    callback raised inside torch's zip writer: a truncated file and a RuntimeError, the run lost): the files are
    written whole, then the run stops and saves as usual."""
    cls = ALGOS[algo]
    real_save = cls.save
    sent: list[str] = []

    def save_with_a_signal(self, path, *args, **kwargs):
        if not sent and Path(path).name == file:
            sent.append(file)
            os.kill(os.getpid(), signal.SIGTERM)
        return real_save(self, path, *args, **kwargs)

    monkeypatch.setattr(cls, "save", save_with_a_signal)
    log = tmp_path / "logs"
    rc = main(["--algo", algo, "-conf", str(write_conf(tmp_path, algo, n_timesteps=10_000)), "-f", str(log),
               "--verbose", "0", "--save-freq", "100" if algo == "sac" else "128",
               "--eval-freq", "200" if file.startswith("best") else "-1", "--eval-episodes", "1", *SHORT_EPISODES])
    assert rc == 130 and sent == [file]
    (run,) = run_dirs(log, algo)
    cls.load(run / file, device="cpu")  # whole
    if file.startswith("rl_model"):
        steps = file.split("_")[2]
        assert (run / f"rl_model_vecnormalize_{steps}_steps.pkl").is_file() or algo == "sac"
        if algo == "sac":
            model = cls.load(run / file, device="cpu")
            model.load_replay_buffer(run / f"rl_model_replay_buffer_{steps}_steps.pkl")
            assert model.replay_buffer.size() == int(steps) // 2 - 1  # SB3's checkpoints: one step before the store
    else:
        assert (run / "evaluations.npz").is_file()
    assert "Interrupted at" in capsys.readouterr().err


@pytest.mark.parametrize("n", ["0", "-5"])
def test_non_positive_budget_is_refused(tmp_path, capsys, n):
    log = tmp_path / "logs"
    assert main(["--algo", "ppo", "-conf", str(write_conf(tmp_path, "ppo")), "-f", str(log), "-n", n]) == 2
    err = capsys.readouterr().err
    assert "-n/--n-timesteps" in err and n in err
    assert not log.exists()


def test_wrong_algorithm_for_a_saved_model_is_named(tmp_path, capsys):
    log = tmp_path / "logs"
    args = ["-f", str(log), "--verbose", "0", "--eval-freq", "-1", *SHORT_EPISODES]
    assert main(["--algo", "ppo", "-conf", str(write_conf(tmp_path, "ppo")), *args]) == 0
    saved = run_dirs(log, "ppo")[0] / f"{ENV}.zip"
    assert main(["--algo", "sac", "-conf", str(write_conf(tmp_path, "sac")), "-i", str(saved), *args]) == 2
    err = capsys.readouterr().err
    assert "holds a PPO model, not SAC" in err and "--algo ppo" in err and "Traceback" not in err
    assert not (log / "sac").exists()


def test_resume_needs_a_run_folder(tmp_path, capsys):
    assert main(["--resume", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and "config.yml" in err
    with pytest.raises(SystemExit):
        main([])  # neither --algo nor --resume
    assert "--algo" in capsys.readouterr().err


def test_a_run_shorter_than_eval_freq_still_has_a_best_model(tmp_path):
    """Evaluations at the start and the end of every run: best_model.zip always exists."""
    log = tmp_path / "logs"
    assert main(["--algo", "ppo", "-conf", str(write_conf(tmp_path, "ppo")), "-f", str(log), "--verbose", "0",
                 "--eval-freq", "1000000", "--eval-episodes", "3", *SHORT_EPISODES]) == 0
    (run,) = run_dirs(log, "ppo")
    assert (run / "best_model.zip").is_file() and (run / "best_model_vecnormalize.pkl").is_file()
    ev = np.load(run / "evaluations.npz")
    final = ALGOS["ppo"].load(run / f"{ENV}.zip", device="cpu")
    assert list(ev["timesteps"]) == [0, final.num_timesteps]
    assert ev["rmse"].shape == (2, 3) and np.all(ev["rmse"] > 0) and np.all(np.diff(ev["walltime"]) > 0)


def test_validation_choice_is_fewest_terminations_then_rmse(tmp_path):
    """A resumed run's best: the fewest terminations first (under randomisation some draws defeat every policy),
    then the lowest RMSE; never a terminating evaluation over one that terminates less."""
    from pdr_gym.agents.callbacks import EVAL_FILE, ValidationCallback

    rmse = np.array([[3e-3, 3e-3], [1e-3, 1e-3], [2e-3, 2e-3], [0.5e-3, 0.5e-3]])
    np.savez(tmp_path / EVAL_FILE, timesteps=np.array([1, 2, 3, 4]), results=np.zeros((4, 2)),
             ep_lengths=np.ones((4, 2)), rmse=rmse, walltime=np.arange(4.0), terminated=np.array([1, 1, 1, 2]))
    cb = ValidationCallback({}, [0, 1], 10, tmp_path, resume=True)
    assert (cb.best_terminated, cb.best_rmse) == (1, pytest.approx(1e-3))
    np.savez(tmp_path / EVAL_FILE, timesteps=np.array([1, 2]), results=np.zeros((2, 2)), ep_lengths=np.ones((2, 2)),
             rmse=rmse[:2], walltime=np.arange(2.0), terminated=np.array([0, 1]))
    cb = ValidationCallback({}, [0, 1], 10, tmp_path, resume=True)
    assert (cb.best_terminated, cb.best_rmse) == (0, pytest.approx(3e-3))
