"""Servo-loop perturbations (robustness): delays, actuator lag, filter, noise and pushes."""

import numpy as np
import pytest

from pdr_gym import ConfigError, RobotParams
from pdr_gym.controllers import FuzzyController, PDController
from pdr_gym.dynamics import rk4_step, saturate
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore
from pdr_gym.trajectory import paper_trajectory


def run(steps=300, **kw):
    core = TrackingCore(1, EnvConfig(**kw))
    core.reset_envs([0], [np.random.default_rng(0)], None)
    d = [core.d[0].copy()]
    sq = np.zeros(3)
    for _ in range(steps):
        core.step(np.zeros((1, 3)), np.ones(1, bool), [np.random.default_rng(len(d))])
        d.append(core.d[0].copy())
        sq += core.sq_err[0]
    return np.array(d), np.sqrt(sq / (10 * steps)), core


def reference_loop(ctrl, meas_delay, cmd_delay, tau, steps=300, dt=1e-3, start=None):
    """An independent numpy servo loop with measurement delay, command delay and first-order lag.

    ``start``: what the command delay line and the lag hold at t = 0 (N; default 0 N)."""
    start = np.zeros(3) if start is None else np.asarray(start, dtype=float)
    p = RobotParams()
    tr = paper_trajectory(p)
    d, v = tr.via_points[0].copy(), np.zeros(3)
    meas = [(d.copy(), v.copy())] * (meas_delay + 1)
    cmds = [start.copy()] * (cmd_delay + 1)
    q_act = start.copy()
    c = 1.0 - np.exp(-dt / tau) if tau > 0 else 1.0
    out = [d.copy()]
    for k in range(10 * steps):
        r, rv, ra = tr.evaluate(k * dt)
        meas.append((d.copy(), v.copy()))
        md, mv = meas[-1 - meas_delay]
        cmds.append(ctrl(md, mv, r, rv, ra))
        cmd = cmds[-1 - cmd_delay]
        q_act = q_act + c * (cmd - q_act) if tau > 0 else cmd
        d, v = rk4_step(d, v, saturate(q_act, p), dt, p)
        if (k + 1) % 10 == 0:
            out.append(d.copy())
    return np.array(out)


@pytest.mark.parametrize("meas_delay, cmd_delay, tau", [(0, 0, 0.0), (7, 0, 0.0), (0, 5, 0.0), (3, 2, 0.004)])
def test_delays_and_lag_match_an_independent_loop(meas_delay, cmd_delay, tau):
    for ctrl in (FuzzyController(), PDController()):
        d, _, _ = run(steps=80, baseline=ctrl, meas_delay=meas_delay * 1e-3, command_delay=cmd_delay * 1e-3,
                      actuator_lag=tau)
        ref = reference_loop(ctrl, meas_delay, cmd_delay, tau, steps=80)
        np.testing.assert_allclose(d, ref, atol=1e-9, rtol=0)


@pytest.mark.parametrize("meas_delay, cmd_delay, tau", [(0, 5, 0.0), (3, 2, 0.004), (0, 0, 0.02)])
def test_holding_start_matches_an_independent_loop(meas_delay, cmd_delay, tau):
    """servo_start="holding": the delay line and the lag start at the force holding the robot at rest. The paper
    trajectory starts at a symmetric pose, where each carriage carries a third of the robot's weight."""
    p = RobotParams()
    third = np.full(3, p.total_mass * p.g / 3)
    for ctrl in (FuzzyController(), PDController()):
        d, _, _ = run(steps=80, baseline=ctrl, meas_delay=meas_delay * 1e-3, command_delay=cmd_delay * 1e-3,
                      actuator_lag=tau, servo_start="holding")
        ref = reference_loop(ctrl, meas_delay, cmd_delay, tau, steps=80, start=third)
        np.testing.assert_allclose(d, ref, atol=1e-9, rtol=0)


def _first_plant_steps(k, **kw):
    """Carriage positions over the first k plant steps (1 kHz agent steps), m."""
    core = TrackingCore(1, EnvConfig(sim_freq=1000.0, control_freq=1000.0, **kw))
    core.reset_envs([0], [np.random.default_rng(0)], None)
    d = [core.d[0].copy()]
    for _ in range(k):
        core.step(np.zeros((1, 3)), np.ones(1, bool))
        d.append(core.d[0].copy())
    return np.array(d)


@pytest.mark.parametrize("delay_ms", [10, 24])
def test_a_command_delay_line_that_starts_unloaded_drops_the_robot_whatever_the_controller(delay_ms):
    """Until the first command arrives (``command_delay``) the actuators give 0 N ("unloaded", v0/v1): the robot
    falls under gravity, slowed by the carriages' viscous friction, whatever any controller does. The drop is the
    analytic x(t) = (g/k)(t - (1 - exp(-k t))/k), k = 3 c / m_total (the three carriages' friction c on the whole
    mass, a pure translation at the symmetric start). It is a floor on every controller's max tracking error (2.3 mm
    at 24 ms, 3.1 mm at 28 ms, 5 mm at 37 ms: the robustness grid's 5 mm threshold), gone with servo_start="holding"."""
    p = RobotParams()
    D = delay_ms * 1e-3
    runs = {name: _first_plant_steps(delay_ms, baseline=name, command_delay=D)
            for name in ("computed_torque", "pd", "fuzzy", None)}
    for name, d in runs.items():
        np.testing.assert_array_equal(d, runs[None], err_msg=str(name))  # no controller acts before t = D
    k = 3 * p.viscous_friction / p.total_mass
    t = np.arange(delay_ms + 1) * 1e-3
    drop = p.g / k * (t - (1 - np.exp(-k * t)) / k)
    fall = runs[None][0] - runs[None]  # downward displacement of each carriage, m
    np.testing.assert_allclose(fall, np.repeat(drop[:, None], 3, axis=1), rtol=2e-3, atol=1e-9)
    held = _first_plant_steps(delay_ms, baseline="computed_torque", command_delay=D, servo_start="holding")
    assert np.abs(held - held[0]).max() < 1e-9  # held at rest until the first command arrives


def test_perturbations_degrade_tracking_and_vanish_at_zero():
    _, nominal, _ = run()
    _, zero, _ = run(meas_delay=0.0, actuator_lag=0.0, meas_noise_position=0.0)
    np.testing.assert_array_equal(nominal, zero)
    for kw in ({"meas_delay": 0.02}, {"actuator_lag": 0.03}, {"meas_noise_position": 3e-3},
               {"actuator_noise": 40.0}, {"pushes": {"count": 3, "force": 20.0, "duration": 0.2}}):
        _, rmse, _ = run(**kw)
        assert rmse.mean() > 1.05 * nominal.mean(), kw


def test_filter_with_a_very_high_cutoff_is_transparent():
    d0, _, _ = run()
    d1, _, _ = run(meas_filter_cutoff=1e9)
    np.testing.assert_allclose(d0, d1, atol=1e-12)


def test_noise_is_seeded():
    a, _, _ = run(meas_noise_position=2e-4, actuator_noise=1.0)
    b, _, _ = run(meas_noise_position=2e-4, actuator_noise=1.0)
    np.testing.assert_array_equal(a, b)


def test_pushes_are_scheduled_with_the_stated_force():
    _, _, core = run(steps=5, pushes={"count": 4, "force": 7.5, "duration": 0.1})
    sched = core.push_sched[0]
    np.testing.assert_allclose(np.linalg.norm(sched[:, 2:], axis=1), 7.5)
    np.testing.assert_allclose(sched[:, 1] - sched[:, 0], 0.1)
    assert np.all(np.diff(sched[:, 0]) >= 0) and sched[-1, 1] <= 10.0


@pytest.mark.parametrize("kw, word", [
    ({"meas_delay": -0.01}, "meas_delay"),
    ({"meas_delay": 5.0}, "meas_delay"),
    ({"actuator_lag": -1.0}, "actuator_lag"),
    ({"pushes": {"count": 2, "strength": 3.0}}, "strength"),
    ({"pushes": {"count": -1}}, "count"),
    ({"servo_start": "preloaded"}, "servo_start"),
])
def test_bad_perturbation_options(kw, word):
    with pytest.raises(ConfigError, match=word):
        EnvConfig(**kw)


def test_custom_controller_with_loop_perturbations_runs_the_generic_loop():
    """Refused before issue #16 ("need a built-in baseline"); now the generic path models every servo-loop
    perturbation (equal to the kernel: tests/test_structure.py)."""
    class Mine(FuzzyController):
        pass

    core = TrackingCore(1, EnvConfig(baseline=Mine(), meas_delay=0.01))
    assert not core.compiled
