"""The shipped residual model loads in one line and beats the fuzzy baseline on the paper trajectory."""

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym import ConfigError
from pdr_gym.pretrained import available, load, load_model


def test_shipped_model_beats_the_fuzzy_baseline_on_the_paper_trajectory(fuzzy_paper_rmse):
    assert "ppo_residual" in available()
    policy = load()
    batch = run_episodes(policy.env_kwargs, policy, None, "ppo_residual", record=False)
    assert not batch.termination[0]
    assert np.all(batch.rmse[0] < fuzzy_paper_rmse)
    assert batch.rmse[0].mean() < 0.6 * fuzzy_paper_rmse.mean()  # measured: -69 %


def test_default_model_is_v1_and_tracks_the_paper_trajectory_under_a_tenth_of_a_millimetre():
    """Issue #14's bar for the shipped agent on the paper trajectory: <= 0.1 mm RMSE, no termination (measured 0.01 mm)."""
    from pdr_gym.pretrained import DEFAULT_MODEL

    assert DEFAULT_MODEL == "ppo_residual_v1" and DEFAULT_MODEL in available()
    policy = load()
    assert policy.env_kwargs["control_freq"] == 500.0 and policy.env_kwargs["cost_shape"] == "log"
    batch = run_episodes({**policy.env_kwargs, "trajectory": "paper"}, policy, None, "v1", record=False)
    assert not batch.termination[0]
    assert np.all(batch.rmse[0] < 1e-4)


def test_shipped_model_drives_the_gymnasium_env():
    policy = load()
    env = gym.make("PDR-Track-v0", **policy.env_kwargs)
    obs, _ = env.reset(seed=0)
    a = policy(obs)
    assert a.shape == (3,) and np.all(np.abs(a) <= 1)
    obs, r, term, trunc, info = env.step(a)
    assert np.all(np.isfinite(obs)) and not term


def test_bad_model_files_give_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="no pretrained model"):
        load("nope")
    with pytest.raises(ConfigError, match="not found"):
        load_model(tmp_path / "missing.zip")
    f = tmp_path / "junk.zip"
    f.write_bytes(b"not a zip")
    with pytest.raises(ConfigError, match="could not be loaded"):
        load_model(f, algo="ppo")
    with pytest.raises(ConfigError, match="algorithm"):
        load_model(f)


def test_model_for_another_observation_space_is_refused(tmp_path):
    from stable_baselines3 import PPO

    PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64).save(tmp_path / "pendulum.zip")
    with pytest.raises(ConfigError, match="observation shape"):
        load_model(tmp_path / "pendulum.zip", algo="ppo")


@pytest.mark.parametrize("name", available())
def test_every_shipped_model_loads_and_drives_the_env_of_its_version(name):
    """Each shipped model: a config naming its env version, spaces that fit that task, finite actions in [-1, 1]."""
    import yaml

    from pdr_gym.envs import ENV_VERSIONS
    from pdr_gym.pretrained import PRETRAINED_DIR

    conf = yaml.safe_load((PRETRAINED_DIR / name / "config.yml").read_text())
    assert conf["env"] in ENV_VERSIONS
    policy = load(name)
    kw = {k: v for k, v in policy.env_kwargs.items() if k not in ("randomize", "pushes")}
    env = gym.make(conf["env"], **kw)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        a = policy(obs)
        assert a.shape == (3,) and np.all(np.abs(a) <= 1) and np.all(np.isfinite(a))
        obs, r, term, trunc, _ = env.step(a)
        assert np.all(np.isfinite(obs)) and not term


@pytest.mark.parametrize("perturbation", [{"actuator_lag": 0.005}, {"actuator_lag": 0.02}, {"meas_filter_cutoff": 50.0},
                                          {"pushes": {"count": 3, "duration": 0.1, "force": 24.0}},
                                          {"meas_delay": 0.016}])
def test_robust_model_survives_the_loop_lags_that_break_the_fuzzy_law(perturbation):
    """ppo_residual_robust on the paper trajectory, observing the servo's measurement: max |error| < 5 mm (the
    leaderboard's success) under 5 or 20 ms of actuator lag, a 50 Hz measurement filter (3 ms of lag) or three
    24 N pushes, or a 16 ms measurement delay (its servo reads the measurement's timestamp); the first three drive the
    fuzzy law alone into its limit cycle (max error 9.7-62 mm), the pushes and the measurement delay throw computed
    torque with its default gains out of the 5 mm (13.4 mm under the delay)."""
    policy = load("ppo_residual_robust")
    assert policy.env_kwargs["baseline"] == "computed_torque"
    assert policy.env_kwargs["baseline_kwargs"] == {"kp": 3600.0, "kd": 120.0, "reference_delay": "measured"}
    kw = {k: v for k, v in policy.env_kwargs.items() if k not in ("randomize", "randomize_mode", "pushes")}
    kw = {**kw, "trajectory": "paper", "obs_measured": True, **perturbation}
    agent = run_episodes(kw, policy, None, "robust", record=False)
    assert not agent.termination[0] and agent.max_error[0].max() < 5e-3
    own = ("baseline_kwargs", "residual_scale", "action_mode", "bandwidth_ratio", "bandwidth_tau", "bandwidth_start",
           "obs_bandwidth", "obs_startup", "obs_measurement_age")
    rival = {k: v for k, v in kw.items() if k not in own}
    rival["baseline"] = "computed_torque" if ("pushes" in perturbation or "meas_delay" in perturbation) else "fuzzy"
    alone = run_episodes(rival, None, None, rival["baseline"], record=False)
    assert alone.max_error[0].max() > 5e-3


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_the_policy_acts_exactly_as_sb3s_predict(algo):
    """ResidualPolicy computes SB3's deterministic ``predict`` without its per-call eval-mode walk: the same actions
    to the bit, one observation and a batch, also right after a training step left the policy, or only one of its
    parts (TD3 switches its actor and critic), in training mode."""
    from stable_baselines3.common.logger import Logger

    from pdr_gym.agents.common import ALGOS
    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv
    from pdr_gym.pretrained import ResidualPolicy

    env = PDRTrackSB3VecEnv(num_envs=2, seed=0, trajectory="random", n_via_points=1)
    kw = {"n_steps": 16, "batch_size": 16} if algo == "ppo" else {"learning_starts": 8, "batch_size": 8}
    model = ALGOS[algo]("MlpPolicy", env, policy_kwargs={"net_arch": [8, 8]}, seed=0, device="cpu", **kw)
    model.set_logger(Logger(folder=None, output_formats=[]))  # SB3's default would make a folder in /tmp
    model.learn(40)
    policy = ResidualPolicy(model, {})
    obs = np.random.default_rng(1).normal(size=(5, env.observation_space.shape[0])).astype(np.float32)
    # the parts SB3 switches (its target networks stay in eval mode: set_training_mode never touches them)
    managed = [m for name, m in model.policy.named_children() if not name.endswith("_target")]
    for left_training in (model.policy, *managed):
        left_training.train(True)  # what a training step leaves behind
        batch, one = policy(obs), policy(obs[0])
        assert not model.policy.training and not any(m.training for part in managed for m in part.modules())
        assert batch.shape == (5, 3) and one.shape == (3,)
        np.testing.assert_array_equal(batch, model.predict(obs, deterministic=True)[0])
        np.testing.assert_array_equal(one, model.predict(obs[0], deterministic=True)[0])
    env.close()
