"""``action_mode="bandwidth"`` (issue #15): the action scales each joint's feedback bandwidth of the PD or
computed-torque baseline, ``s = bandwidth_ratio ** a``, gains ``kp s^2`` and ``kd s``.

Checked against things that do not share its code path: the baseline with those gains written into its own
``baseline_kwargs`` (a constant action), the force mode with a zero action (a = 0 is the baseline, bit for bit), the
numpy reference loop (``generic=True``) under servo perturbations, and single envs against the vector env.
``bandwidth_tau`` (a first-order low-pass of ``ln s``) and ``bandwidth_start`` (``s`` at each reset) are checked
against the filter's closed-form step response and, at a constant ``s``, against the baseline with scaled gains.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.controllers import ComputedTorqueController, FuzzyController, PDController
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore, obs_names
from pdr_gym.errors import ConfigError

STIFF = {"kp": 3600.0, "kd": 120.0}
KW = dict(trajectory="random", n_via_points=2, control_freq=200.0)
LOOP = dict(actuator_lag=0.004, command_delay=0.003, meas_delay=0.002, meas_noise_position=1e-4,
            actuator_noise=1.0, pushes={"count": 2, "force": 8.0, "duration": 0.1})


def _rollout(env_id: str, steps: int, action, **kw):
    env = gym.make(env_id, **kw)
    env.reset(seed=11)
    d, rew = [], []
    for k in range(steps):
        a = action(k) if callable(action) else action
        _, r, term, trunc, _ = env.step(np.asarray(a, dtype=np.float64))
        core = env.unwrapped.core
        d.append(core.d[0].copy())
        rew.append(r)
        assert not term
    return np.array(d), np.array(rew)


@pytest.mark.parametrize("baseline,gains", [("computed_torque", STIFF), ("pd", {"kp": 2500.0, "kd": 50.0})])
@pytest.mark.parametrize("a", [-1.0, -0.4, 0.6])
def test_a_constant_action_is_the_baseline_with_scaled_gains(baseline, gains, a):
    ratio = 3.0
    s = ratio ** a
    scaled = {"kp": gains["kp"] * s * s, "kd": gains["kd"] * s}
    d_bw, r_bw = _rollout("PDR-Track-v1", 150, np.full(3, a), baseline=baseline, baseline_kwargs=gains,
                          action_mode="bandwidth", bandwidth_ratio=ratio, action_cost=0.0, **KW)
    d_ref, r_ref = _rollout("PDR-Track-v1", 150, np.zeros(3), baseline=baseline, baseline_kwargs=scaled,
                            action_cost=0.0, **KW)
    np.testing.assert_allclose(d_bw, d_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r_bw, r_ref, rtol=1e-9, atol=1e-12)
    # and the scale matters: the unscaled baseline tracks differently
    d_one, _ = _rollout("PDR-Track-v1", 150, np.zeros(3), baseline=baseline, baseline_kwargs=gains, **KW)
    assert np.max(np.abs(d_one - d_bw)) > 1e-7


def test_a_zero_action_is_the_baseline_bit_for_bit():
    kw = dict(KW, baseline="computed_torque", baseline_kwargs=STIFF, **LOOP)
    d_bw, r_bw = _rollout("PDR-Track-v1", 120, np.zeros(3), action_mode="bandwidth", **kw)
    d_f, r_f = _rollout("PDR-Track-v1", 120, np.zeros(3), **kw)
    np.testing.assert_array_equal(d_bw, d_f)
    np.testing.assert_array_equal(r_bw, r_f)


def test_the_gain_is_per_joint_and_follows_the_action():
    env = gym.make("PDR-Track-v1", baseline="computed_torque", baseline_kwargs=STIFF, action_mode="bandwidth",
                   bandwidth_ratio=4.0, **KW)
    env.reset(seed=0)
    core = env.unwrapped.core
    np.testing.assert_array_equal(core.state.gain[0], 1.0)  # before the first action: the baseline's gains
    env.step(np.array([-1.0, 0.0, 0.5]))
    np.testing.assert_allclose(core.state.gain[0], [0.25, 1.0, 2.0], rtol=1e-15)
    env.step(np.array([2.0, -3.0, 0.0]))  # clipped to [-1, 1] like every action
    np.testing.assert_allclose(core.state.gain[0], [4.0, 0.25, 1.0], rtol=1e-15)
    np.testing.assert_array_equal(core.state.residual[0], 0.0)  # no residual force in this mode
    env.reset(seed=1)
    np.testing.assert_array_equal(core.state.gain[0], 1.0)


@pytest.mark.parametrize("generic", [False, True])
def test_the_low_pass_follows_its_step_response_from_bandwidth_start(generic):
    """``ln s_k = a ln r + (ln s_0 - a ln r)(1 - beta)^k``, ``beta = 1 - exp(-1 / (f tau))``, ``s_0 = r ** start``."""
    ratio, tau, start, f = 2.0, 0.05, -1.0, 200.0
    cfg = EnvConfig(baseline="computed_torque", baseline_kwargs=STIFF, action_mode="bandwidth", bandwidth_ratio=ratio,
                    bandwidth_tau=tau, bandwidth_start=start, **KW)
    beta = 1.0 - np.exp(-1.0 / (f * tau))
    assert cfg.bandwidth_beta == pytest.approx(beta, rel=1e-15)
    core = TrackingCore(2, cfg, generic=generic)
    np.testing.assert_allclose(core.gain, 0.5, rtol=1e-15)  # at construction
    rngs = [np.random.default_rng(i) for i in range(2)]
    core.reset_envs(np.arange(2), rngs, None)
    np.testing.assert_allclose(core.gain, 0.5, rtol=1e-15)
    a = np.array([[1.0, 0.0, -0.5], [0.3, -1.0, 1.0]])
    lr = np.log(ratio)
    for k in range(1, 41):
        core.step(a, np.ones(2, bool), rngs)
        expect = np.exp(a * lr + (start * lr - a * lr) * (1.0 - beta) ** k)
        np.testing.assert_allclose(core.gain, expect, rtol=1e-12)
    assert core.gain[0, 0] > 1.9  # 40 steps = 4 tau: close to the target
    core.reset_envs(np.array([1]), rngs, None)
    np.testing.assert_allclose(core.gain[1], 0.5, rtol=1e-15)
    assert core.gain[0, 0] > 1.9  # the other robot keeps its state


@pytest.mark.parametrize("tau", [0.0, 0.08])
def test_bandwidth_start_held_is_the_baseline_with_scaled_gains(tau):
    """An action equal to ``bandwidth_start`` keeps ``s = r ** start`` from the reset on, with or without the filter."""
    a, ratio = -0.7, 2.5
    s = ratio ** a
    scaled = {"kp": STIFF["kp"] * s * s, "kd": STIFF["kd"] * s}
    d_bw, r_bw = _rollout("PDR-Track-v1", 150, np.full(3, a), baseline="computed_torque", baseline_kwargs=STIFF,
                          action_mode="bandwidth", bandwidth_ratio=ratio, bandwidth_tau=tau, bandwidth_start=a,
                          action_cost=0.0, **KW)
    d_ref, r_ref = _rollout("PDR-Track-v1", 150, np.zeros(3), baseline="computed_torque", baseline_kwargs=scaled,
                            action_cost=0.0, **KW)
    np.testing.assert_allclose(d_bw, d_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r_bw, r_ref, rtol=1e-9, atol=1e-12)


def test_the_low_pass_changes_the_loop_and_tau_zero_is_the_unfiltered_mode():
    kw = dict(KW, baseline="computed_torque", baseline_kwargs=STIFF, action_mode="bandwidth", bandwidth_ratio=2.0)
    act = lambda k: np.full(3, 1.0 if (k // 3) % 2 else -1.0)  # noqa: E731  a switching policy
    d0, r0 = _rollout("PDR-Track-v1", 120, act, **kw)
    d00, r00 = _rollout("PDR-Track-v1", 120, act, bandwidth_tau=0.0, bandwidth_start=0.0, **kw)
    np.testing.assert_array_equal(d0, d00)  # the defaults are the unfiltered mode
    np.testing.assert_array_equal(r0, r00)
    d1, _ = _rollout("PDR-Track-v1", 120, act, bandwidth_tau=0.1, **kw)
    assert np.max(np.abs(d1 - d0)) > 1e-7


@pytest.mark.parametrize("law,tau", [("computed_torque", 0.0), ("pd", 0.0), ("computed_torque", 0.03)])
def test_the_kernel_equals_the_numpy_reference_loop_under_servo_perturbations(law, tau):
    n, steps = 3, 80
    hist = {}
    for generic in (False, True):
        core = TrackingCore(n, EnvConfig(baseline=law, action_mode="bandwidth", bandwidth_ratio=3.0, bandwidth_tau=tau,
                                         bandwidth_start=-0.5 if tau else 0.0, **KW, **LOOP),
                            generic=generic)
        assert core.compiled != generic
        rngs = [np.random.default_rng(30 + i) for i in range(n)]
        core.reset_envs(np.arange(n), rngs, None)
        acts = np.random.default_rng(5).uniform(-1, 1, (steps, n, 3))
        rows = []
        for a in acts:
            r, _, _ = core.step(a, np.ones(n, bool), rngs)
            rows.append(np.concatenate([core.d, core.v, core.applied, core.base_force, core.gain, r[:, None]], axis=1))
        hist[generic] = np.array(rows)
    k, g = hist[False], hist[True]
    np.testing.assert_allclose(g[..., :3], k[..., :3], rtol=0, atol=1e-9)  # m
    np.testing.assert_allclose(g[..., 3:6], k[..., 3:6], rtol=0, atol=1e-7)  # m/s
    np.testing.assert_allclose(g[..., 6:12], k[..., 6:12], rtol=1e-7, atol=1e-6)  # N
    np.testing.assert_allclose(g[..., 12:15], k[..., 12:15], rtol=1e-14)
    np.testing.assert_allclose(g[..., 15], k[..., 15], rtol=1e-7, atol=1e-9)


def test_randomised_vector_env_equals_single_envs(vector_equals_singles):
    # 100 Hz, one via point: 200-step episodes, so that each robot goes through a second draw
    kw = dict(KW, control_freq=100.0, n_via_points=1, baseline="computed_torque", baseline_kwargs=STIFF,
              action_mode="bandwidth", randomize={"command_delay": [0.0, 0.02], "actuator_lag": [0.0, 0.02], "m_MP": 0.3},
              randomize_mode="one", pushes={"count": 2, "duration": 0.1})
    assert vector_equals_singles("PDR-Track-v1", kw, 4, 23, 230) >= 2
    # and with the low-pass: each reset restarts the filter at bandwidth_start
    kw = dict(kw, bandwidth_tau=0.05, bandwidth_start=-1.0)
    assert vector_equals_singles("PDR-Track-v1", kw, 4, 29, 230) >= 2


@pytest.mark.parametrize("vector", [False, True])
def test_obs_bandwidth_observes_the_filters_state(vector):
    """``obs_bandwidth``: the last three entries are ``ln s / ln ratio``, the filter's closed-form step response from
    ``bandwidth_start`` (independent of the kernel's state), and the rest of the observation is unchanged."""
    ratio, tau, start, f = 2.0, 0.05, -1.0, 200.0
    kw = dict(KW, baseline="computed_torque", baseline_kwargs=STIFF, action_mode="bandwidth", bandwidth_ratio=ratio,
              bandwidth_tau=tau, bandwidth_start=start, obs_measured=True, **LOOP)
    n = 2 if vector else 1
    envs = [gym.make_vec("PDR-Track-v1", num_envs=n, **kw, **extra) if vector else gym.make("PDR-Track-v1", **kw, **extra)
            for extra in ({"obs_bandwidth": True}, {})]
    assert obs_names(EnvConfig(**kw, obs_bandwidth=True))[-3:] == ("bandwidth1", "bandwidth2", "bandwidth3")
    obs = [e.reset(seed=4)[0] for e in envs]
    assert obs[0].shape[-1] == obs[1].shape[-1] + 3
    np.testing.assert_array_equal(obs[0][..., -3:], start)
    np.testing.assert_array_equal(obs[0][..., :-3], obs[1])
    beta = 1.0 - np.exp(-1.0 / (f * tau))
    a = np.array([1.0, 0.2, -0.6])
    for k in range(1, 31):
        act = np.tile(a, (n, 1)) if vector else a
        obs = [e.step(act)[0] for e in envs]
        expect = a + (start - a) * (1.0 - beta) ** k
        np.testing.assert_allclose(obs[0][..., -3:], np.broadcast_to(expect, obs[0][..., -3:].shape), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(obs[0][..., :-3], obs[1])


@pytest.mark.parametrize("kw,match", [
    ({"action_mode": "gains"}, "action_mode must be one of"),
    ({"action_mode": "bandwidth", "baseline": "fuzzy"}, "scales the feedback gains"),
    ({"action_mode": "bandwidth", "baseline": None}, "scales the feedback gains"),
    ({"action_mode": "bandwidth", "baseline": FuzzyController()}, "scales the feedback gains"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_ratio": 1.0}, "bandwidth_ratio must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_ratio": float("nan")}, "bandwidth_ratio must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_ratio": True}, "bandwidth_ratio must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "residual_damping": 5.0}, "residual_damping applies"),
    ({"action_mode": "bandwidth", "baseline": "pd", "action_delay": 2}, "action_delay applies"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_tau": -0.1}, "bandwidth_tau must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_tau": float("inf")}, "bandwidth_tau must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_tau": "0.1"}, "bandwidth_tau must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_start": 1.5}, "bandwidth_start must be"),
    ({"action_mode": "bandwidth", "baseline": "pd", "bandwidth_start": float("nan")}, "bandwidth_start must be"),
    ({"baseline": "pd", "bandwidth_tau": 0.05}, "apply to action_mode='bandwidth'"),
    ({"baseline": "pd", "bandwidth_start": -1.0}, "apply to action_mode='bandwidth'"),
    ({"baseline": "pd", "obs_bandwidth": True}, "obs_bandwidth observes"),
    ({"action_mode": "bandwidth", "baseline": "pd", "obs_bandwidth": "yes"}, "obs_bandwidth must be true or false"),
])
def test_bad_options_are_named(kw, match):
    with pytest.raises(ConfigError, match=match):
        EnvConfig(**kw)


def test_controller_instances_are_accepted_and_their_gains_scaled():
    for c in (PDController(kp=1000.0, kd=40.0), ComputedTorqueController(kp=900.0, kd=60.0)):
        cfg = EnvConfig(baseline=c, action_mode="bandwidth")
        assert cfg.effective_residual_scale == 0.0
        d = np.array([[0.30, 0.31, 0.32]])
        z = np.zeros((1, 3))
        ref = d + 0.001
        s = np.array([[0.5, 1.0, 2.0]])
        q0 = c.compute(d, z, d, z, z)  # the feedforward alone (zero error)
        fb = c.compute(d, z, ref, z, z, bandwidth=s) - q0
        fb1 = c.compute(d, z, ref, z, z) - q0
        if isinstance(c, PDController):  # kp s^2 e per joint
            np.testing.assert_allclose(fb, fb1 * s * s, rtol=1e-9)
        else:  # computed torque: M(d) (kp s^2 e); the joints couple through M, so compare with the gains written in
            scaled = ComputedTorqueController(kp=900.0 * s[0] ** 2, kd=60.0 * s[0])
            np.testing.assert_allclose(c.compute(d, z, ref, z, z, bandwidth=s), scaled.compute(d, z, ref, z, z),
                                       rtol=1e-12)
