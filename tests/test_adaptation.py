"""Students of privileged teachers (RMA phase 2, pdr_gym.adaptation, pdr-adapt): the teacher's observation rebuilt
from the student's equals the teacher env's own, the estimator's round trip through its files, load_model giving the
student, and pdr-adapt end to end on a tiny teacher (an estimator that learns: held-out error below the spread)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import pdr_gym  # noqa: F401
from pdr_gym.adaptation import PerturbationEstimator, StudentPolicy, load_student, save_student, student_env_kwargs, teacher_layout
from pdr_gym.errors import ConfigError
from pdr_gym.pretrained import ResidualPolicy, load_model

TEACHER = dict(trajectory="random", n_via_points=2, control_freq=250.0, residual_scale=30.0, baseline="computed_torque",
               obs_measured=True, obs_previous_action=True, obs_history=2,
               obs_perturbation=["actuator_lag", "meas_delay", "push_force"], randomize_mode="one",
               pushes={"count": 2, "duration": 0.1},
               randomize={"actuator_lag": [0.0, 0.03], "meas_delay": [0.0, 0.02], "push_force": [0.0, 20.0]})


class _Echo:
    """A stand-in SB3 model: the action is a fixed linear map of the observation (tests the plumbing)."""

    def __init__(self, n: int) -> None:
        self.w = np.random.default_rng(0).normal(0, 0.05, (n, 3)).astype(np.float32)

    def predict(self, obs, deterministic=True):
        return np.clip(np.atleast_2d(obs) @ self.w, -1, 1), None


def test_student_options_and_bad_teachers():
    kw = student_env_kwargs(TEACHER, 6)
    assert kw["obs_perturbation"] is False and kw["obs_history"] == 6
    assert {k: v for k, v in kw.items() if k not in ("obs_perturbation", "obs_history")} == \
        {k: v for k, v in TEACHER.items() if k not in ("obs_perturbation", "obs_history")}
    with pytest.raises(ConfigError, match="obs_perturbation"):
        student_env_kwargs({**TEACHER, "obs_perturbation": False}, 6)
    with pytest.raises(ConfigError, match="history"):
        student_env_kwargs(TEACHER, 1)


def test_teacher_observation_rebuilt_from_the_students_is_the_teacher_envs_own():
    """Same seeds and actions: the student's observation (longer history, no block) plus the true block gives,
    entry by entry, what the teacher's env returns, through episode ends."""
    s_kw = student_env_kwargs(TEACHER, 5)
    n = 3
    tv = gym.make_vec("PDR-Track-v1", num_envs=n, vectorization_mode="vector_entry_point", **TEACHER)
    sv = gym.make_vec("PDR-Track-v1", num_envs=n, vectorization_mode="vector_entry_point",
                      **{**s_kw, "obs_perturbation": TEACHER["obs_perturbation"]})  # the student's + the true block
    src, cols, names = teacher_layout(TEACHER, s_kw)
    assert names == ("p_actuator_lag", "p_meas_delay", "p_push_force") and (src[cols] == -1).all()
    teacher = ResidualPolicy(_Echo(tv.single_observation_space.shape[0]), dict(TEACHER))
    student = StudentPolicy(teacher, PerturbationEstimator(sv.single_observation_space.shape[0] - 3, 3), s_kw)
    ot, _ = tv.reset(seed=3)
    os_, _ = sv.reset(seed=3)
    acts = np.random.default_rng(1).uniform(-1, 1, (560, n, 3)).astype(np.float32)
    n_s = os_.shape[1] - 3
    for a in acts:
        np.testing.assert_array_equal(student.teacher_obs(os_[:, :n_s], os_[:, n_s:]), ot)
        ot, *_ = tv.step(a)
        os_, *_ = sv.step(a)
    assert np.abs(ot[:, cols]).sum() > 0  # some robot drew a perturbation: the block is not trivially zero


def test_estimator_round_trip_and_load_model_gives_the_student(tmp_path: Path):
    from stable_baselines3 import PPO

    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

    env = PDRTrackSB3VecEnv(num_envs=1, seed=0, **TEACHER)
    PPO("MlpPolicy", env, n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]}, device="cpu").save(tmp_path / "model.zip")
    (tmp_path / "config.yml").write_text(yaml.safe_dump({"algo": "ppo", "env": "PDR-Track-v1",
                                                         "env_kwargs": json.loads(json.dumps(TEACHER))}))
    teacher = load_model(tmp_path / "model.zip")
    assert type(teacher) is ResidualPolicy  # no student.json: the oracle itself
    s_kw = student_env_kwargs(teacher.env_kwargs, 4)
    n_in = gym.make("PDR-Track-v1", **s_kw).observation_space.shape[0]
    est = PerturbationEstimator(n_in, 3, (16,))
    x = np.random.default_rng(0).normal(size=(50, n_in)).astype(np.float32)
    est.set_input_statistics(x * 3 + 1)
    save_student(tmp_path, est, s_kw)
    student = load_model(tmp_path / "model.zip")
    assert isinstance(student, StudentPolicy) and student.env_kwargs["obs_history"] == 4
    assert student.env_kwargs["obs_perturbation"] is False and student.block_names == ("p_actuator_lag", "p_meas_delay", "p_push_force")
    np.testing.assert_array_equal(student.estimator.estimate(x), est.estimate(x))
    again = load_student(tmp_path, teacher)
    np.testing.assert_array_equal(again.estimator.estimate(x), est.estimate(x))
    senv = gym.make("PDR-Track-v1", **student.env_kwargs)
    o, _ = senv.reset(seed=0)
    a = student(o)
    assert a.shape == (3,) and np.all(np.abs(a) <= 1)
    (tmp_path / "estimator.pt").write_bytes(b"junk")
    with pytest.raises(ConfigError, match="student"):
        load_model(tmp_path / "model.zip")


def test_pdr_adapt_learns_an_estimate_better_than_the_mean(tmp_path: Path):
    """End to end on a zero-residual teacher: the estimator's held-out error in the lag is well below the error of
    always guessing the mean (a lag shows in the loop's response from the first steps; a push force only once a push
    has come, so its estimate is not asked to be good)."""
    from stable_baselines3 import PPO

    from pdr_gym.agents import adapt
    from pdr_gym.agents.residual import zero_init_residual
    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

    run = tmp_path / "run"
    run.mkdir()
    kw = {**TEACHER, "obs_perturbation": ["actuator_lag", "push_force"],
          "randomize": {"actuator_lag": [0.0, 0.05], "push_force": [0.0, 30.0]}}
    model = PPO("MlpPolicy", PDRTrackSB3VecEnv(num_envs=1, seed=0, **kw), n_steps=16, batch_size=16,
                policy_kwargs={"net_arch": [8]}, device="cpu")
    zero_init_residual(model)
    model.save(run / "best_model.zip")
    (run / "config.yml").write_text(yaml.safe_dump({"algo": "ppo", "env": "PDR-Track-v1", "env_kwargs": json.loads(json.dumps(kw))}))
    out = tmp_path / "student"
    assert adapt.main(["--teacher", str(run / "best_model.zip"), "-o", str(out), "--history", "8", "--n-envs", "32",
                       "--iterations", "3", "--steps", "300", "--stride", "2", "--epochs", "8", "--no-progress"]) == 0
    desc = json.loads((out / "student.json").read_text())
    rep = desc["training"]
    assert rep["block_names"] == ["p_actuator_lag", "p_push_force"]
    assert rep["r2"][0] > 0.3, rep  # measured 0.51 (push force 0.07)
    assert isinstance(load_model(out / "model.zip"), StudentPolicy)
    assert adapt.main(["--teacher", str(out / "model.zip"), "-o", str(tmp_path / "x")]) == 2  # a student is no teacher
