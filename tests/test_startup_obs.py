"""``obs_startup``: the velocity errors of the episode's first k agent steps, held in the observation (issue #15)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import VEL_SCALE, obs_names, startup_names
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

K = 4
KW = dict(control_freq=200.0, command_delay=0.025)


def test_names_sit_after_the_bandwidth_block_and_before_the_perturbations():
    cfg = EnvConfig(baseline="computed_torque", action_mode="bandwidth", obs_bandwidth=True, obs_startup=2,
                    obs_perturbation=["command_delay"])
    names = obs_names(cfg)
    assert names[-10:] == ("bandwidth1", "bandwidth2", "bandwidth3", *startup_names(2), "p_command_delay")
    assert startup_names(2) == ("startup1_v_err1", "startup1_v_err2", "startup1_v_err3",
                                "startup2_v_err1", "startup2_v_err2", "startup2_v_err3")
    assert len(obs_names(EnvConfig(obs_startup=12))) == len(obs_names(EnvConfig())) + 36


def test_the_block_is_the_fall_before_the_first_command_then_held():
    """Under a command delay of 25 ms (the "unloaded" start) the first four agent steps (5-20 ms) see the carriages fall
    freely: true velocity -(g/k)(1 - exp(-k t)), k = 3 c / m (tests/test_perturbations.py checks the fall itself).
    Each entry is written at its step and then held; the rest of the observation is the env's without the option."""
    envs = [gym.make("PDR-Track-v1", **KW, obs_startup=K), gym.make("PDR-Track-v1", **KW)]
    obs = [e.reset(seed=3)[0] for e in envs]
    np.testing.assert_array_equal(obs[0][:-3 * K], obs[1])
    np.testing.assert_array_equal(obs[0][-3 * K:], 0.0)  # nothing observed yet
    p = RobotParams()
    k = 3 * p.viscous_friction / p.total_mass
    seen = []
    for step in range(1, 3 * K):
        obs = [e.step(np.zeros(3, np.float32))[0] for e in envs]
        np.testing.assert_array_equal(obs[0][:-3 * K], obs[1])
        block = obs[0][-3 * K:].reshape(K, 3)
        v_err = obs[1][3:6] * VEL_SCALE - obs[1][9:12] * VEL_SCALE
        if step <= K:
            seen.append(v_err)
            t = step / 200.0
            fall = -(p.g / k) * (1.0 - np.exp(-k * t))
            np.testing.assert_allclose(block[step - 1] + obs[1][9:12], fall, rtol=2e-3)
        np.testing.assert_allclose(block[:len(seen)], np.array(seen) / VEL_SCALE, rtol=0, atol=2e-7)
        np.testing.assert_array_equal(block[len(seen):], 0.0)


def test_vector_env_equals_single_envs_and_restarts_the_block_each_episode():
    kw = dict(KW, obs_startup=K, obs_measured=True, meas_noise_velocity=0.01, trajectory="random")
    n = 3
    vec = gym.make_vec("PDR-Track-v1", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make("PDR-Track-v1", **kw) for _ in range(n)]
    ov, _ = vec.reset(seed=11)
    os_ = [e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(ov, np.stack(os_))
    rng = np.random.default_rng(0)
    for _ in range(2 * K):
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        ov = vec.step(a)[0]
        os_ = [e.step(a[i])[0] for i, e in enumerate(singles)]
        np.testing.assert_array_equal(ov, np.stack(os_))
    assert np.all(ov[:, -3 * K:] != 0.0)
    o, _ = singles[0].reset(seed=5)
    np.testing.assert_array_equal(o[-3 * K:], 0.0)


@pytest.mark.parametrize("bad", [True, -1, 101, 2.5, "12"])
def test_bad_values_are_named(bad):
    with pytest.raises(ConfigError, match=r"obs_startup must be an integer number of agent steps in \[0, 100\]"):
        EnvConfig(obs_startup=bad)
