"""``reference_delay`` of the PD and computed-torque baselines (issue #15): their feedback compares the (delayed)
measurement with the reference ``h`` seconds ago, ``d_ref(t - h)`` and its rate; the feedforward stays ``d_ref_ddot(t)``.

Checked against code that does not share the kernel's path: the baseline force the kernel reports against
:class:`~pdr_gym.controllers.ComputedTorqueController` on :meth:`ViaPointTrajectory.evaluate` at ``t - h``, the
compiled kernel against the numpy loop (``generic=True``) under servo perturbations and the bandwidth action, and the
physics: under a measurement delay ``d`` the law with ``h = d`` compares like with like, so its error is a small
fraction of the plain law's (which fights the measurement's lag ``v_ref d`` while tracking).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.controllers import ComputedTorqueController, PDController
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore, obs_names
from pdr_gym.errors import ConfigError

CT = {"kp": 900.0, "kd": 60.0}


def test_the_feedback_takes_the_reference_h_ago():
    h = 0.013
    env = gym.make("PDR-Track-v1", trajectory="random", n_via_points=2, baseline="computed_torque",
                   baseline_kwargs={**CT, "reference_delay": h})
    env.reset(seed=3)
    core = env.unwrapped.core
    traj = core.trajectory(0)
    law = ComputedTorqueController(**CT)
    rng = np.random.default_rng(0)
    checked_before_start = False
    for _ in range(60):
        env.step(rng.uniform(-0.3, 0.3, 3))
        s = core.state
        t = float(s.t[0])
        rh, rvh, _ = traj.evaluate(np.array([t - h]))
        _, _, ra = traj.evaluate(np.array([t]))
        want = law.compute(s.d[:1], s.v[:1], rh, rvh, ra)
        np.testing.assert_allclose(s.base_force[0], want[0], rtol=1e-12, atol=1e-9)
        checked_before_start |= t < h
        # and it is not the law on the reference now
        now = law.compute(s.d[:1], s.v[:1], *traj.evaluate(np.array([t])))
    assert checked_before_start
    assert np.max(np.abs(now - want)) > 1e-3


@pytest.mark.parametrize("baseline,gains", [("computed_torque", {"kp": 3600.0, "kd": 120.0}),
                                            ("pd", {"kp": 2500.0, "kd": 50.0})])
def test_the_kernel_equals_the_numpy_loop(baseline, gains):
    kw = dict(trajectory="random", n_via_points=2, control_freq=200.0, baseline=baseline,
              baseline_kwargs={**gains, "reference_delay": 0.009}, action_mode="bandwidth", bandwidth_tau=0.02,
              meas_delay=0.008, actuator_lag=0.003, meas_noise_position=1e-4, obs_measured=True,
              pushes={"count": 2, "force": 8.0, "duration": 0.1})
    cfg = EnvConfig.from_kwargs(**kw)
    a, b = TrackingCore(2, cfg), TrackingCore(2, cfg, generic=True)
    assert a.compiled and not b.compiled
    for core in (a, b):
        core.reset_envs([0, 1], [np.random.default_rng(5), np.random.default_rng(6)], None)
    rng = np.random.default_rng(1)
    for _ in range(80):
        act = rng.uniform(-1, 1, (2, 3))
        ra, rb = [np.random.default_rng(7), np.random.default_rng(8)], [np.random.default_rng(7), np.random.default_rng(8)]
        a.advance(act, np.ones(2, dtype=bool), ra)
        b.advance(act, np.ones(2, dtype=bool), rb)
        np.testing.assert_allclose(a.d, b.d, rtol=0, atol=1e-11)
        np.testing.assert_allclose(a.obs, b.obs, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(a.reward, b.reward, rtol=1e-9, atol=1e-12)


def test_zero_is_the_law_without_it_bit_for_bit():
    kw = dict(trajectory="random", n_via_points=2, baseline="computed_torque", meas_delay=0.006)
    b0 = run_episodes({**kw, "baseline_kwargs": CT}, None, [4, 5], record=True)
    b1 = run_episodes({**kw, "baseline_kwargs": {**CT, "reference_delay": 0.0}}, None, [4, 5], record=True)
    np.testing.assert_array_equal(b0.d, b1.d)


@pytest.mark.parametrize("delay", [0.008, 0.016])
def test_under_a_measurement_delay_the_delayed_reference_removes_the_lag_error(delay):
    """Told the delay, computed torque tracks the paper trajectory to a small fraction of the plain law's error.

    With an exact model and ``h = d`` the loop's error dynamics are ``e'' = -kp e(t - d) - kd e'(t - d)`` from rest,
    driven only by the inverse dynamics evaluated at the delayed state; the plain law settles ``v_ref d`` away."""
    kw = dict(trajectory="paper", baseline="computed_torque", control_freq=200.0, meas_delay=delay)
    plain = run_episodes({**kw, "baseline_kwargs": CT}, None, None, record=False)
    told = run_episodes({**kw, "baseline_kwargs": {**CT, "reference_delay": delay}}, None, None, record=False)
    assert not plain.termination[0] and not told.termination[0]
    assert np.max(told.max_error) < 0.15 * np.max(plain.max_error)
    assert np.max(plain.max_error) > 0.005  # the plain law fails the grid's 5 mm threshold from 8 ms
    assert np.max(told.max_error) < 0.002


def test_it_is_named_in_the_yaml_keys_and_the_repr():
    law = ComputedTorqueController.from_dict({"kp": 900.0, "reference_delay": 0.004})
    assert law.reference_delay == 0.004 and "reference_delay=0.004" in repr(law)
    assert "reference_delay" not in repr(PDController())


@pytest.mark.parametrize("bad", [-0.001, 1.5, float("nan"), True, "8 ms", None])
@pytest.mark.parametrize("cls", [ComputedTorqueController, PDController])
def test_bad_values_are_named(cls, bad):
    with pytest.raises(ConfigError, match=rf"{cls.__name__}\.reference_delay .*\[0, 1\].*got"):
        cls(reference_delay=bad)


def test_measured_is_each_robots_measurement_age():
    """``reference_delay="measured"``: the measurement's timestamp gives its age, the robot's own measurement delay
    (here drawn per robot and episode by ``randomize``), equal to the law told that delay."""
    kw = dict(trajectory="random", n_via_points=2, control_freq=200.0, baseline="computed_torque",
              randomize={"meas_delay": [0.0, 0.02]}, randomize_mode="all")
    cfg = EnvConfig.from_kwargs(**kw, baseline_kwargs={**CT, "reference_delay": "measured"})
    a, b = TrackingCore(3, cfg), TrackingCore(3, cfg, generic=True)
    for core in (a, b):
        core.reset_envs([0, 1, 2], [np.random.default_rng(k) for k in range(3)], None)
    delays = a.state.meas_delay.copy()
    assert len(set(delays.tolist())) == 3 and delays.min() > 0  # three different delays (plant steps)
    for _ in range(100):
        a.advance(np.zeros((3, 3)), np.ones(3, dtype=bool))
        b.advance(np.zeros((3, 3)), np.ones(3, dtype=bool))
    np.testing.assert_allclose(a.d, b.d, rtol=0, atol=1e-11)
    for i, md in enumerate(delays):  # each robot as the law told its delay, alone
        told = TrackingCore(1, EnvConfig.from_kwargs(
            trajectory="random", n_via_points=2, control_freq=200.0, baseline="computed_torque",
            meas_delay=md * cfg.dt, baseline_kwargs={**CT, "reference_delay": md * cfg.dt}))
        told.reset_envs([0], [np.random.default_rng(i)], None)
        assert told.state.meas_delay[0] == md
        for _ in range(100):
            told.advance(np.zeros((1, 3)), np.ones(1, dtype=bool))
        np.testing.assert_allclose(told.d[0], a.d[i], rtol=0, atol=1e-12)


def test_obs_measurement_age_is_the_measurement_delay_in_10_ms():
    kw = dict(trajectory="random", n_via_points=2, control_freq=200.0, baseline="computed_torque",
              baseline_kwargs={**CT, "reference_delay": "measured"}, randomize={"meas_delay": [0.0, 0.03]},
              randomize_mode="all", obs_measured=True)
    with_age = TrackingCore(4, EnvConfig.from_kwargs(**kw, obs_measurement_age=True))
    without = TrackingCore(4, EnvConfig.from_kwargs(**kw))
    names = obs_names(with_age.cfg)
    assert names[-1] == "meas_age" and len(names) == len(obs_names(without.cfg)) + 1
    for core in (with_age, without):
        core.reset_envs(list(range(4)), [np.random.default_rng(20 + k) for k in range(4)], None)
    for _ in range(3):
        np.testing.assert_allclose(with_age.obs[:, -1], with_age.state.meas_delay * 0.001 / 0.01, rtol=1e-6)
        np.testing.assert_array_equal(with_age.obs[:, :-1], without.obs)
        for core in (with_age, without):
            core.advance(np.zeros((4, 3)), np.ones(4, dtype=bool))
    assert len(set(with_age.obs[:, -1].tolist())) > 1


@pytest.mark.parametrize("bad", [1, "yes", None])
def test_obs_measurement_age_must_be_a_bool(bad):
    with pytest.raises(ConfigError, match=r"obs_measurement_age must be true or false, got"):
        EnvConfig.from_kwargs(obs_measurement_age=bad)
