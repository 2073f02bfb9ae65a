"""The agent's view of the servo (``obs_measured``), the extra observation blocks (error integral, reference
preview), the slow-mean action cost and ``randomize_mode="one"`` (issues #14, #15): each against a hand
computation from the true state, the kernel against the numpy path, a vector env against single envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.controllers import make_controller
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import ACC_SCALE, ERR_INT_TIME, OBS_DIM, POS_SCALE, VEL_SCALE, TrackingCore, obs_names
from pdr_gym.errors import ConfigError

BASE = dict(trajectory="random", n_via_points=2, control_freq=250.0, residual_scale=30.0)


def _core(n: int = 3, baseline="fuzzy", seed: int = 100, **kw) -> tuple[TrackingCore, list[np.random.Generator]]:
    core = TrackingCore(n, EnvConfig(baseline=baseline, **{**BASE, **kw}))
    rngs = [np.random.default_rng(seed + i) for i in range(n)]
    core.reset_envs(np.arange(n), rngs, None)
    return core, rngs


def _roll(core: TrackingCore, rngs, steps: int, seed: int = 7):
    n = core.n
    acts = np.random.default_rng(seed).uniform(-1, 1, (steps, n, 3)) * 0.3
    obs, rew, d, v = [core.obs.copy()], [], [core.d.copy()], [core.v.copy()]
    for a in acts:
        r, _, _ = core.step(a, np.ones(n, bool), rngs)
        obs.append(core.obs.copy())
        rew.append(r.copy())
        d.append(core.d.copy())
        v.append(core.v.copy())
    return np.array(obs), np.array(rew), np.array(d), np.array(v), acts


def test_measured_observation_without_perturbations_is_the_true_state():
    a = _roll(*_core(), 60)
    b = _roll(*_core(obs_measured=True), 60)
    np.testing.assert_array_equal(b[0], a[0])
    np.testing.assert_array_equal(b[1], a[1])


def test_measured_observation_under_delay_is_the_state_one_delay_earlier():
    # 4 ms of measurement delay at 250 Hz (4 plant steps an agent step): the agent sees the state of the step before
    core, rngs = _core(obs_measured=True, meas_delay=0.004)
    obs, _, d, v, _ = _roll(core, rngs, 40)
    np.testing.assert_allclose(obs[1:, :, 0:3], (d[:-1] / POS_SCALE).astype(np.float32), rtol=0, atol=1e-7)
    np.testing.assert_allclose(obs[1:, :, 3:6], (v[:-1] / VEL_SCALE).astype(np.float32), rtol=0, atol=1e-7)
    assert np.abs(d[1:] - d[:-1]).max() > 1e-4  # the robots moved: the test can tell the two apart
    # the default observes the true state, delay or not
    core, rngs = _core(meas_delay=0.004)
    obs, _, d, _, _ = _roll(core, rngs, 40)
    np.testing.assert_allclose(obs[:, :, 0:3], (d / POS_SCALE).astype(np.float32), rtol=0, atol=1e-7)


def test_measured_observation_error_and_baseline_are_on_the_measurement():
    core, rngs = _core(obs_measured=True, meas_delay=0.008, obs_previous_action=True)
    _roll(core, rngs, 30)
    o = core.obs.astype(np.float64)
    y, yv = o[:, 0:3] * POS_SCALE, o[:, 3:6] * VEL_SCALE
    r, rv, ra = core.reference()
    np.testing.assert_allclose(o[:, 15:18] * core.cfg.error_scale, r - y, atol=1e-5 * core.cfg.error_scale * 20)
    fz = make_controller("fuzzy")
    np.testing.assert_allclose(o[:, 18:21] * 50.0, fz(y, yv, r, rv, ra), rtol=1e-5, atol=1e-3)
    assert np.abs(o[:, 18:21] * 50.0 - core.base_force).max() > 1e-3  # not the baseline on the true state


@pytest.mark.parametrize("kw", [
    dict(meas_filter_cutoff=40.0, meas_noise_position=2e-4, meas_noise_velocity=5e-3),
    dict(meas_delay=0.003, meas_noise_position=2e-4, actuator_lag=0.004),
    dict(randomize={"meas_delay": [0.0, 0.01], "meas_noise_position": [0.0, 3e-4], "meas_noise_velocity": [0.0, 0.01]}),
])
def test_measured_observation_kernel_equals_numpy_path(kw, user_controller):
    runs = [_roll(*_core(baseline=b, obs_measured=True, obs_error_integral=True, obs_reference_preview=2, obs_history=2,
                         **kw), 50)
            for b in ("fuzzy", user_controller(make_controller("fuzzy")))]
    np.testing.assert_allclose(runs[1][0], runs[0][0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(runs[1][1], runs[0][1], rtol=1e-7, atol=1e-9)


def test_measured_observation_noise_has_the_measurement_std():
    sigma = 3e-4
    core, rngs = _core(n=64, obs_measured=True, meas_noise_position=sigma)
    obs, _, d, _, _ = _roll(core, rngs, 30)
    dev = obs[1:, :, 0:3].astype(np.float64) * POS_SCALE - d[1:]
    assert abs(dev.std() / sigma - 1.0) < 0.05 and abs(dev.mean()) < 0.05 * sigma


def test_measured_observation_leaves_the_servo_loops_noise_as_it_was():
    """The agent's sample draws from a generator of its own: under noise, a zero-action rollout (the baseline alone)
    is the same plant trajectory with and without obs_measured, so controllers compare under equal noise."""
    kw = dict(meas_noise_position=3e-4, meas_noise_velocity=0.01, actuator_noise=2.0)
    runs = []
    for measured in (False, True):
        core, rngs = _core(obs_measured=measured, **kw)
        for _ in range(40):
            core.step(np.zeros((core.n, 3)), np.ones(core.n, bool), rngs)
        runs.append((core.d.copy(), core.v.copy(), core.obs.copy()))
    np.testing.assert_array_equal(runs[1][0], runs[0][0])
    np.testing.assert_array_equal(runs[1][1], runs[0][1])
    assert not np.array_equal(runs[1][2], runs[0][2])  # the observations differ: one is measured


def test_vector_env_equals_single_envs_with_the_new_options(vector_equals_singles):
    kw = dict(BASE, obs_measured=True, obs_error_integral=True, obs_reference_preview=3, obs_history=2, action_mean_cost=0.2,
              randomize_mode="one", pushes={"count": 2, "duration": 0.1},
              randomize={"meas_delay": [0.0, 0.01], "meas_noise_position": [0.0, 2e-4], "actuator_lag": [0.0, 0.01],
                         "push_force": [0.0, 10.0], "m_MP": 0.3})
    assert gym.make("PDR-Track-v1", **kw).observation_space.shape == (OBS_DIM + 3 + 9 + 18,)
    assert vector_equals_singles("PDR-Track-v1", kw, 4, 5, 520) >= 4  # past an episode end (500 steps)


def test_error_integral_is_the_sum_of_observed_errors():
    core, rngs = _core(obs_error_integral=True)
    obs, _, _, _, _ = _roll(core, rngs, 40)
    es = core.cfg.error_scale
    e = obs[1:, :, 15:18].astype(np.float64) * es  # the observed error after each step
    integral = np.cumsum(e, axis=0) / core.cfg.control_freq
    np.testing.assert_allclose(obs[1:, :, OBS_DIM:OBS_DIM + 3] * es * ERR_INT_TIME, integral, rtol=1e-4, atol=1e-9)
    np.testing.assert_array_equal(obs[0, :, OBS_DIM:OBS_DIM + 3], 0.0)
    assert obs_names(core.cfg)[OBS_DIM:] == ("error_int1", "error_int2", "error_int3")


def test_reference_preview_is_the_acceleration_k_steps_ahead():
    k = 3
    core, rngs = _core(obs_reference_preview=k, obs_previous_action=True)
    obs, _, _, _, _ = _roll(core, rngs, 40)
    c = OBS_DIM + 3
    for j in range(1, k + 1):
        ahead = obs[:-j, :, c + 3 * (j - 1):c + 3 * j]
        np.testing.assert_allclose(ahead, obs[j:, :, 12:15], rtol=1e-6, atol=1e-6)
    assert np.abs(obs[:, :, 12:15]).max() * ACC_SCALE > 0.1  # the reference accelerates: not all zeros


def test_slow_mean_action_cost_is_the_documented_formula():
    c, tau = 0.3, 0.02
    _, r0, _, _, acts = _roll(*_core(), 30)
    _, r1, _, _, _ = _roll(*_core(action_mean_cost=c, action_mean_tau=tau), 30)
    beta = 1.0 - np.exp(-1.0 / (250.0 * tau))
    m = np.zeros_like(acts[0])
    for k, a in enumerate(acts):
        np.testing.assert_allclose(r0[k] - r1[k], c * np.mean((a - m) ** 2, axis=1), rtol=1e-9, atol=1e-12)
        m = m + beta * (a - m)


def test_randomize_one_varies_one_entry_an_episode():
    rand = {"actuator_lag": [0.01, 0.02], "meas_delay": [0.004, 0.01], "actuator_noise": [1.0, 2.0], "m_MP": 0.4}
    n = 400
    core = TrackingCore(n, EnvConfig(**BASE, randomize=rand, randomize_mode="one"))
    core.reset_envs(np.arange(n), [np.random.default_rng(i) for i in range(n)], None)
    s = core.state
    mp = np.array([p.m_MP for p in core.plant_params]) != EnvConfig().params.m_MP  # type: ignore[union-attr]
    varied = np.stack([s.lag > 0, s.meas_delay > 0, s.sigma_act > 0, mp], axis=1)
    assert varied.sum(axis=1).max() == 1  # never two at once
    counts = np.bincount(np.where(varied.any(axis=1), varied.argmax(axis=1), 4), minlength=5)
    assert counts.min() > 50  # each entry and the nominal episode about a fifth of the time
    # "all" varies every entry in every episode
    core = TrackingCore(8, EnvConfig(**BASE, randomize=rand))
    core.reset_envs(np.arange(8), [np.random.default_rng(i) for i in range(8)], None)
    assert (core.state.lag > 0).all() and (core.state.sigma_act > 0).all()


@pytest.mark.parametrize("delay", [0, 2])
def test_residual_damping_adds_the_velocity_term_of_the_observation_the_agent_saw(delay):
    """residual = scale clip(a) + K (v_ref - v) from the velocity blocks of the observation before the step,
    then delayed like the action (action_delay agent steps)."""
    k = 120.0
    core, rngs = _core(residual_damping=k, obs_measured=True, meas_delay=0.004, action_delay=delay)
    acts = np.random.default_rng(3).uniform(-1.5, 1.5, (30, core.n, 3))
    sent = []
    for a in acts:
        o = core.obs.astype(np.float64)
        sent.append(np.clip(a, -1, 1) * core.residual_scale + k * VEL_SCALE * (o[:, 9:12] - o[:, 3:6]))
        core.step(a, np.ones(core.n, bool), rngs)
        expect = sent[-1 - delay] if len(sent) > delay else np.zeros_like(sent[-1])
        np.testing.assert_allclose(core.state.residual, expect, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(core.state.action, np.clip(a, -1, 1))  # the agent's own action, as observed
    assert np.abs(np.array(sent) - np.clip(acts, -1, 1) * core.residual_scale).max() > 1.0  # the term mattered


def test_residual_damping_kernel_equals_numpy_path_and_vector_equals_singles(user_controller, vector_equals_singles):
    kw = dict(residual_damping=150.0, obs_measured=True, actuator_lag=0.01, obs_previous_action=True)
    runs = [_roll(*_core(baseline=b, **kw), 50) for b in ("fuzzy", user_controller(make_controller("fuzzy")))]
    np.testing.assert_allclose(runs[1][0], runs[0][0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(runs[1][1], runs[0][1], rtol=1e-7, atol=1e-9)
    assert vector_equals_singles("PDR-Track-v1", dict(BASE, **kw, randomize={"actuator_lag": [0.0, 0.02]}), 3, 5, 510) >= 3


def test_residual_damping_holds_the_fuzzy_loop_under_actuator_lag():
    """What the option is for (README, robust agents): 20 ms of actuator lag drives the fuzzy law into a limit
    cycle (max error > 10 mm on the paper trajectory); K = 150 N s/m at 200 Hz, with zero policy output, holds it."""
    worst = {}
    for k in (0.0, 150.0):
        env = gym.make("PDR-Track-v1", control_freq=200.0, residual_scale=50.0, actuator_lag=0.02, residual_damping=k)
        env.reset(seed=0)
        done, mx = False, 0.0
        while not done:
            _, _, te, tr, info = env.step(np.zeros(3, np.float32))
            mx, done = max(mx, float(np.max(info["max_error"]))), te or tr
        worst[k] = mx
    assert worst[0.0] > 0.010 and worst[150.0] < 0.005, worst


@pytest.mark.parametrize("kw, match", [
    (dict(obs_measured=True, obs_noise_position=1e-4), "obs_noise_position / obs_noise_velocity .* must be 0"),
    (dict(obs_measured=1), "obs_measured must be true or false"),
    (dict(obs_reference_preview=-1), r"obs_reference_preview must be an integer .* \[0, 50\], got -1"),
    (dict(obs_reference_preview=2.5), "obs_reference_preview"),
    (dict(action_mean_tau=0.0), "action_mean_tau must be a finite number > 0 s, got 0.0"),
    (dict(obs_history=21), r"obs_history must be an integer number of agent steps in \[0, 20\], got 21"),
    (dict(action_mean_cost=-1.0), "action_mean_cost must be a finite number >= 0"),
    (dict(randomize_mode="some"), r"randomize_mode must be one of \('all', 'one'\), got 'some'"),
    (dict(residual_damping=-5.0), "residual_damping must be a finite number >= 0"),
    (dict(residual_damping=float("nan")), "residual_damping"),
])
def test_bad_options_are_named(kw, match):
    with pytest.raises(ConfigError, match=match):
        EnvConfig(**kw)


def test_history_holds_the_observations_before_and_the_actions_taken_on_them():
    k = 3
    core, rngs = _core(obs_history=k, obs_measured=True, meas_delay=0.004)
    obs, _, _, _, acts = _roll(core, rngs, 20)
    c = OBS_DIM
    assert obs.shape[-1] == OBS_DIM + 9 * k
    assert obs_names(core.cfg)[c:c + 9] == tuple(f"hist1_{x}" for x in ("error1", "error2", "error3", "d_dot1", "d_dot2",
                                                                         "d_dot3", "action1", "action2", "action3"))
    for t in range(1, len(obs)):
        for j in range(1, k + 1):
            block = obs[t, :, c + 9 * (j - 1):c + 9 * j]
            if t - j < 0:
                np.testing.assert_array_equal(block, 0.0)  # before the episode
                continue
            np.testing.assert_array_equal(block[:, :3], obs[t - j, :, 15:18])
            np.testing.assert_array_equal(block[:, 3:6], obs[t - j, :, 3:6])
            np.testing.assert_allclose(block[:, 6:], acts[t - j], rtol=1e-6)  # the action taken on obs[t - j]
    # a reset clears it
    core.reset_envs(np.arange(core.n), rngs, None)
    np.testing.assert_array_equal(core.obs[:, c:], 0.0)


def test_copies_and_pickles_of_an_env_with_the_new_options_step_identically():
    import copy
    import pickle

    kw = dict(obs_measured=True, obs_history=2, obs_error_integral=True, obs_reference_preview=2, meas_noise_position=1e-4,
              meas_delay=0.004, action_mean_cost=0.1, randomize_mode="one", randomize={"actuator_lag": [0.0, 0.01]})
    env = gym.make("PDR-Track-v1", **kw)
    env.reset(seed=3)
    for _ in range(10):
        env.step(np.full(3, 0.1, np.float32))
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env.unwrapped))]
    for _ in range(20):
        a = np.full(3, 0.2, np.float32)
        o, r, *_ = env.step(a)
        for t in twins:
            ot, rt, *_ = t.step(a)
            np.testing.assert_array_equal(ot, o)
            assert rt == r


def test_perturbation_block_reads_this_episodes_perturbations():
    """``obs_perturbation``: the configured (or drawn) lag, delays, filter, noise, push force and plant mismatch, scaled
    as documented, constant over the episode; with ``randomize_mode="one"`` only the drawn entry is non-zero."""
    from pdr_gym.envs.core import PERTURBATION_NAMES
    from pdr_gym.params import RobotParams
    nominal = RobotParams()
    core, rngs = _core(obs_perturbation=True, actuator_lag=0.02, meas_delay=0.012, command_delay=0.004,
                       meas_filter_cutoff=50.0, meas_noise_velocity=0.03, pushes={"count": 2, "duration": 0.1, "force": 25.0},
                       params=nominal.replace(m_MP=1.3 * nominal.m_MP, coulomb_friction=2.0), model_params=nominal)
    names = obs_names(core.cfg)
    assert names[-len(PERTURBATION_NAMES):] == PERTURBATION_NAMES
    got = dict(zip(PERTURBATION_NAMES, core.obs[0, -len(PERTURBATION_NAMES):].astype(np.float64)))
    want = dict(p_actuator_lag=2.0, p_meas_delay=1.2, p_command_delay=0.4, p_meas_filter=1 / (2 * np.pi * 50) / 0.01,
                p_meas_noise_position=0.0, p_meas_noise_velocity=3.0, p_actuator_noise=0.0, p_push_force=2.5,
                p_m_c=0.0, p_m_L=0.0, p_m_MP=0.3, p_viscous_friction=0.0, p_coulomb_friction=2.0)
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-5, abs=1e-6), k
    obs, *_ = _roll(core, rngs, 20)
    np.testing.assert_array_equal(obs[:, :, -len(PERTURBATION_NAMES):],
                                  np.broadcast_to(obs[:1, :, -len(PERTURBATION_NAMES):], obs[:, :, -13:].shape))
    # randomised, one factor at a time: the drawn factor's entry, and nothing else
    core, _ = _core(n=40, obs_perturbation=True, randomize_mode="one", pushes={"count": 2, "duration": 0.1},
                    randomize={"meas_delay": [0.005, 0.01], "push_force": [5.0, 10.0], "m_MP": 0.3})
    block = core.obs[:, -len(PERTURBATION_NAMES):].astype(np.float64)
    delay, push, mass = block[:, 1], block[:, 7], block[:, 10]
    assert ((delay > 0).astype(int) + (push > 0) + (mass != 0) <= 1).all()
    assert (delay > 0).any() and (push > 0).any() and (mass != 0).any() and (np.abs(block).sum(1) == 0).any()
    assert (delay[delay > 0] >= 0.5 - 1e-6).all() and (delay <= 1.0 + 1e-6).all()
    assert ((push[push > 0] >= 0.5 - 1e-6) & (push[push > 0] <= 1.0 + 1e-6)).all()
    np.testing.assert_allclose(mass + 1.0, [p.m_MP / nominal.m_MP for p in core.plant_params], rtol=1e-6)


def test_vector_env_equals_single_envs_with_the_perturbation_block(vector_equals_singles):
    kw = dict(BASE, obs_measured=True, obs_perturbation=True, randomize_mode="one", pushes={"count": 2, "duration": 0.1},
              randomize={"meas_delay": [0.0, 0.01], "actuator_lag": [0.0, 0.01], "push_force": [0.0, 10.0], "m_MP": 0.3})
    assert gym.make("PDR-Track-v1", **kw).observation_space.shape == (OBS_DIM + 13,)
    assert vector_equals_singles("PDR-Track-v1", kw, 4, 5, 520) >= 4


def test_perturbation_block_with_named_entries_and_bad_names():
    from pdr_gym.envs.core import PERTURBATION_NAMES
    full, _ = _core(obs_perturbation=True, actuator_lag=0.02, command_delay=0.004, pushes={"count": 1, "force": 7.0})
    part, _ = _core(obs_perturbation=["command_delay", "actuator_lag", "push_force"], actuator_lag=0.02,
                    command_delay=0.004, pushes={"count": 1, "force": 7.0})
    assert obs_names(part.cfg)[-3:] == ("p_actuator_lag", "p_command_delay", "p_push_force")  # in the table's order
    cols = [PERTURBATION_NAMES.index(k) for k in obs_names(part.cfg)[-3:]]
    np.testing.assert_array_equal(part.obs[:, -3:], full.obs[:, -len(PERTURBATION_NAMES):][:, cols])
    np.testing.assert_allclose(part.obs[0, -3:], [2.0, 0.4, 0.7], rtol=1e-6)
    with pytest.raises(ConfigError, match="obs_perturbation"):
        EnvConfig(obs_perturbation=["lag"])
    with pytest.raises(ConfigError, match="obs_perturbation"):
        EnvConfig(obs_perturbation=[])
    with pytest.raises(ConfigError, match="obs_perturbation"):
        EnvConfig(obs_perturbation="yes")
