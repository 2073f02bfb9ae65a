"""Servo-loop perturbations drawn per episode and per robot (``randomize`` ranges, issue #15): inside the kernel's
servo loop, within their ranges, a vector env equal to single envs with the same seeds, the generic path equal to the
kernel, and clear errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.controllers import make_controller
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore
from pdr_gym.errors import ConfigError

RANGES = {"actuator_lag": [0.0, 0.01], "meas_delay": [0.0, 0.006], "command_delay": [0.001, 0.005],
          "meas_noise_position": [0.0, 1e-4], "meas_noise_velocity": [0.0, 2e-3], "actuator_noise": [0.0, 1.0],
          "push_force": [2.0, 8.0], "m_MP": 0.3}
KW = dict(trajectory="random", n_via_points=2, randomize=RANGES, pushes={"count": 2, "duration": 0.1})




def test_draws_are_per_robot_per_episode_and_inside_their_ranges():
    n = 64
    core = TrackingCore(n, EnvConfig(**KW))
    rngs = [np.random.default_rng(i) for i in range(n)]
    core.reset_envs(np.arange(n), rngs, None)
    s = core.state
    fs = core.cfg.sim_freq
    for arr, (lo, hi), scale in ((s.lag, RANGES["actuator_lag"], 1), (s.sigma_pos, RANGES["meas_noise_position"], 1),
                                 (s.sigma_vel, RANGES["meas_noise_velocity"], 1), (s.sigma_act, RANGES["actuator_noise"], 1),
                                 (s.meas_delay, RANGES["meas_delay"], fs), (s.cmd_delay, RANGES["command_delay"], fs)):
        a = np.asarray(arr, dtype=float)
        assert (a >= lo * scale - 1e-12).all() and (a <= hi * scale + 1e-12).all()
        assert len(np.unique(a)) > 3  # they differ between robots
    force = np.linalg.norm(core.push_sched[:, :, 2:], axis=2)
    assert (force >= 2.0 - 1e-12).all() and (force <= 8.0 + 1e-12).all()
    # the delay rings fit the longest delay of the ranges
    assert core.state.hist_meas.shape[1] == 7 and core.state.hist_cmd.shape[1] == 6
    before = np.asarray(s.lag).copy()
    core.reset_envs(np.arange(n), rngs, None)
    assert not np.array_equal(before, np.asarray(s.lag))  # a new draw each episode


def test_randomised_vector_env_equals_single_envs(vector_equals_singles):
    # 220 steps: past one episode end (200 steps), so every robot goes through a new draw
    assert vector_equals_singles("PDR-Track-v0", KW, 4, 20, 220) >= 4


def test_holding_start_under_randomised_masses_vector_env_equals_single_envs(vector_equals_singles):
    """servo_start="holding" holds each robot with its own plant's weight (masses drawn per episode)."""
    kw = dict(KW, randomize={"command_delay": [0.002, 0.005], "actuator_lag": [0.0, 0.01], "m_MP": 0.5, "m_c": 0.5},
              servo_start="holding")
    assert vector_equals_singles("PDR-Track-v0", kw, 4, 21, 220) >= 4


def test_holding_start_holds_each_robot_with_its_own_weight():
    core = TrackingCore(8, EnvConfig(**dict(KW, randomize={"command_delay": [0.002, 0.005], "m_MP": 0.5},
                                            servo_start="holding")))
    core.reset_envs(np.arange(8), [np.random.default_rng(i) for i in range(8)], None)
    s = core.state
    weights = np.array([core.plant_params[i].total_mass * core.plant_params[i].g for i in range(8)])
    assert len(np.unique(weights)) == 8
    # the carriages' forces hold the whole weight (the rails are vertical), and the lag state is the same force
    np.testing.assert_allclose(s.hist_cmd.sum(axis=2), np.repeat(weights[:, None], s.hist_cmd.shape[1], 1), rtol=1e-9)
    np.testing.assert_array_equal(s.q_act, s.hist_cmd[:, 0])


def test_generic_path_equals_the_kernel_under_randomised_perturbations(user_controller):
    n = 3
    res = []
    for baseline in ("fuzzy", user_controller(make_controller("fuzzy"))):
        core = TrackingCore(n, EnvConfig(baseline=baseline, **KW))
        rngs = [np.random.default_rng(50 + i) for i in range(n)]
        core.reset_envs(np.arange(n), rngs, None)
        acts = np.random.default_rng(1).uniform(-1, 1, (60, n, 3))
        hist = []
        for a in acts:
            r, _, _ = core.step(a, np.ones(n, bool), rngs)
            hist.append(np.concatenate([core.d, core.v, r[:, None]], axis=1))
        res.append(np.array(hist))
    np.testing.assert_allclose(res[1], res[0], rtol=1e-7, atol=1e-9)


def test_a_randomised_lag_does_what_the_fixed_option_does():
    """A range [x, x] is the fixed option x."""
    a = gym.make("PDR-Track-v0", actuator_lag=0.004, command_delay=0.003)
    b = gym.make("PDR-Track-v0", randomize={"actuator_lag": [0.004, 0.004], "command_delay": [0.003, 0.003]})
    oa, _ = a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    np.testing.assert_array_equal(oa, ob)
    for _ in range(50):
        x = np.full(3, 0.3, np.float32)
        ra, rb = a.step(x), b.step(x)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1] == rb[1]


@pytest.mark.parametrize("rand, match", [
    ({"actuator_lag": 0.3}, r"randomize\['actuator_lag'\] must be a range \[low, high\] in s with 0 <= low <= high"),
    ({"meas_delay": [0.0, 2.0]}, r"randomize\['meas_delay'\] .* at most 1 s, got \[0.0, 2.0\]"),
    ({"actuator_noise": [2.0, 1.0]}, r"randomize\['actuator_noise'\] must be a range \[low, high\] in N"),
    ({"meas_noise_position": [0.0, float("nan")]}, r"randomize\['meas_noise_position'\]"),
    ({"push_force": [1.0, 2.0]}, r"randomize\['push_force'\] needs pushes"),
    ({"lag": [0, 1]}, "lag"),
])
def test_bad_ranges_are_named(rand, match):
    with pytest.raises(ConfigError, match=match):
        EnvConfig(randomize=rand)


def test_a_randomised_filter_cutoff_does_what_the_fixed_option_does():
    """meas_filter_cutoff drawn per episode: a range [x, x] is the fixed option x; draws differ between robots."""
    a = gym.make("PDR-Track-v0", meas_filter_cutoff=40.0)
    b = gym.make("PDR-Track-v0", randomize={"meas_filter_cutoff": [40.0, 40.0]})
    oa, _ = a.reset(seed=0)
    ob, _ = b.reset(seed=0)
    for _ in range(50):
        x = np.full(3, 0.3, np.float32)
        ra, rb = a.step(x), b.step(x)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1] == rb[1]
    core = TrackingCore(16, EnvConfig(randomize={"meas_filter_cutoff": [25.0, 100.0]}))
    core.reset_envs(np.arange(16), [np.random.default_rng(i) for i in range(16)], None)
    alpha = np.asarray(core.state.filter_alpha)
    lo, hi = 1 - np.exp(-2 * np.pi * 25.0 / 1000.0), 1 - np.exp(-2 * np.pi * 100.0 / 1000.0)
    assert (alpha >= lo - 1e-12).all() and (alpha <= hi + 1e-12).all() and len(np.unique(alpha)) == 16
