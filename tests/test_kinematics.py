"""Kinematics: IK/FK consistency, Jacobian against finite differences, bad poses."""

import numpy as np
import pytest

from pdr_gym import RobotParams, UnreachablePoseError, forward_kinematics, inverse_kinematics, jacobian
from pdr_gym.kinematics import is_reachable, min_leg_elevation


def workspace_points(n, seed=0):
    rng = np.random.default_rng(seed)
    r = 0.14 * np.sqrt(rng.uniform(size=n))
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(-0.68, -0.30, n)
    P = np.stack([r * np.cos(th), r * np.sin(th), z], -1)
    return P[is_reachable(P, RobotParams(), 0.1)]


def test_fk_inverts_ik_on_thousands_of_points():
    P = workspace_points(5000)
    assert len(P) > 4000
    d = inverse_kinematics(P)
    np.testing.assert_allclose(forward_kinematics(d), P, rtol=0, atol=1e-9)


def test_home_pose_is_symmetric_and_below_the_carriages():
    p = RobotParams()
    P = forward_kinematics(np.zeros(3))
    np.testing.assert_allclose(P, [0, 0, -0.3557], atol=1e-4)
    assert np.all(min_leg_elevation(P, np.zeros(3), p) > 0)


def test_fk_batched_shapes_and_symmetric_layout():
    d = np.zeros((4, 5, 3))
    d[..., :] = np.linspace(-0.3, 0.0, 5)[None, :, None]  # equal carriages: x2 - x1 style divisions
    P = forward_kinematics(d)
    assert P.shape == (4, 5, 3)
    np.testing.assert_allclose(P[..., :2], 0, atol=1e-12)


def test_jacobian_matches_finite_differences():
    P = workspace_points(300, seed=1)
    d = inverse_kinematics(P)
    J = jacobian(d)
    h = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        fd = (forward_kinematics(d + e) - forward_kinematics(d - e)) / (2 * h)
        np.testing.assert_allclose(J[..., :, k], fd, rtol=1e-6, atol=1e-6 * np.abs(J).max())


def test_jacobian_rows_are_leg_vectors_not_printed_eq21():
    """J_p rows are (P - S_i)^T: J_p J = diag(P_z - z_i)."""
    p = RobotParams()
    d = inverse_kinematics(np.array([0.05, -0.03, -0.5]))
    P = forward_kinematics(d)
    beta = np.arange(3) * 2 * np.pi / 3
    S = np.stack([p.rho * np.cos(beta), p.rho * np.sin(beta), p.l + d], -1)
    Jp = P - S
    np.testing.assert_allclose(Jp @ jacobian(d), np.diag(P[2] - S[:, 2]), atol=1e-12)


def test_unreachable_pose_raises_naming_the_pose():
    with pytest.raises(UnreachablePoseError, match="P="):
        inverse_kinematics([0.5, 0.0, -0.4])
    with pytest.raises(UnreachablePoseError):
        inverse_kinematics([np.nan, 0.0, -0.4])
    with pytest.raises(UnreachablePoseError, match="cannot close"):
        forward_kinematics([0.0, 0.0, -2.0])
    with pytest.raises(ValueError, match="shape"):
        inverse_kinematics([0.0, 0.0])
    assert not is_reachable([0.5, 0.0, -0.4])
    assert is_reachable([0.0, 0.0, -0.4])


def test_the_models_cross_product_is_numpys_bit_for_bit():
    """kinematics._cross (the numpy model's, without np.cross's axis handling) returns np.cross's bits: the same
    products and differences, for equal and broadcast shapes, float32 mixed in, signed zeros, inf and NaN."""
    from pdr_gym.kinematics import _cross

    rng = np.random.default_rng(3)
    a = rng.normal(size=(400, 3)) * 10.0 ** rng.integers(-8, 8, (400, 1))
    b = rng.normal(size=(400, 3))
    a[:8] = [[0.0, -0.0, 1.0], [-0.0, -0.0, -0.0], [np.inf, 1.0, 2.0], [np.nan, 0.0, 1.0], [1e308, 1e308, 1.0],
             [1.0, 1.0, 1.0], [2.0, 3.0, 5.0], [-1.0, 0.0, 0.0]]
    b[5], b[6] = a[5], 2 * a[6]
    cases = [(a, b), (a.reshape(20, 20, 3), b[:20]), (a[:1], b), (a[0], b), (a.astype(np.float32), b),
             (a[:, None, :], b[None, :5, :])]
    for x, y in cases:
        want, got = np.cross(x, y), _cross(x, y)
        assert got.shape == want.shape and got.dtype == want.dtype
        assert np.array_equal(got, want, equal_nan=True) and np.array_equal(np.signbit(got), np.signbit(want))
