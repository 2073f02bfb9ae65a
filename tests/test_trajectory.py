"""Quintic trajectories: eq (48) boundary conditions, the paper's via points, random via points."""

import numpy as np
import pytest

from pdr_gym import ConfigError, RobotParams, forward_kinematics
from pdr_gym.kinematics import _fk_core, min_leg_elevation
from pdr_gym.paper_data import table1_task_points
from pdr_gym.trajectory import (
    ViaPointTrajectory,
    paper_trajectory,
    quintic_coefficients,
    random_trajectory,
)


def test_closed_form_segment_equals_eq48_solution():
    q0, qf, T = np.array([0.1, -0.2, 0.0]), np.array([-0.3, 0.05, -0.1]), 1.7
    c = quintic_coefficients(q0, qf, 0.0, T)  # (6, 3)
    tr = ViaPointTrajectory(np.stack([q0, qf]), T)
    t = np.linspace(0, T, 57)
    pw = np.stack([t**5, t**4, t**3, t**2, t, np.ones_like(t)], -1)
    dpw = np.stack([5 * t**4, 4 * t**3, 3 * t**2, 2 * t, np.ones_like(t), 0 * t], -1)
    ddpw = np.stack([20 * t**3, 12 * t**2, 6 * t, 2 + 0 * t, 0 * t, 0 * t], -1)
    q, v, a = tr.evaluate(t)
    np.testing.assert_allclose(q, pw @ c, atol=1e-12)
    np.testing.assert_allclose(v, dpw @ c, atol=1e-11)
    np.testing.assert_allclose(a, ddpw @ c, atol=1e-10)


def test_paper_trajectory_passes_through_table1_at_rest():
    tr = paper_trajectory()
    assert tr.duration == pytest.approx(10.0)
    q, v, a = tr.evaluate(tr.knot_times)
    np.testing.assert_allclose(forward_kinematics(q), table1_task_points(), atol=1e-12)
    np.testing.assert_allclose(v, 0, atol=1e-12)
    np.testing.assert_allclose(a, 0, atol=1e-9)


def test_velocity_and_acceleration_are_derivatives():
    tr = paper_trajectory(segment_time=[0.5, 1, 1, 1, 2, 1, 1, 1, 1, 0.8])
    t = np.linspace(0.01, tr.duration - 0.01, 777)
    h = 1e-6
    q1, v1, _ = tr.evaluate(t - h)
    q2, v2, _ = tr.evaluate(t + h)
    _, v, a = tr.evaluate(t)
    np.testing.assert_allclose((q2 - q1) / (2 * h), v, atol=1e-6)
    np.testing.assert_allclose((v2 - v1) / (2 * h), a, atol=1e-4)


def test_holds_outside_the_time_range():
    tr = paper_trajectory()
    q, v, a = tr.evaluate(np.array([-1.0, 11.0]))
    np.testing.assert_allclose(q[0], tr.via_points[0])
    np.testing.assert_allclose(q[1], tr.via_points[-1])
    assert np.all(v == 0) and np.all(a == 0)


def test_random_trajectories_are_seeded_and_admissible():
    p = RobotParams()
    a = random_trajectory(np.random.default_rng(7), 6)
    b = random_trajectory(np.random.default_rng(7), 6)
    c = random_trajectory(np.random.default_rng(8), 6)
    np.testing.assert_array_equal(a.via_points, b.via_points)
    assert not np.allclose(a.via_points, c.via_points)
    np.testing.assert_array_equal(a.via_points[0], 0.0)  # starts at home
    for s in range(30):
        tr = random_trajectory(np.random.default_rng(s), 5)
        q, _, _ = tr.evaluate(np.linspace(0, tr.duration, 400))
        P, disc = _fk_core(q, p)
        assert np.all(disc > 0)
        assert np.all(min_leg_elevation(P, q, p) > 0.2)
        assert np.all((q >= p.d_min) & (q <= p.d_max))


def test_bad_segment_time_and_via_points():
    with pytest.raises(ConfigError, match="segment_time"):
        paper_trajectory(segment_time=0.0)
    with pytest.raises(ConfigError, match="segment_time"):
        paper_trajectory(segment_time=[1.0, 2.0])
    with pytest.raises(ConfigError, match="via_points"):
        ViaPointTrajectory(np.zeros((1, 3)), 1.0)
