"""Dynamics: inverse/forward consistency, energy conservation, static holding force, plant terms."""

import numpy as np
import pytest

from pdr_gym import RobotParams, UnreachablePoseError, forward_dynamics, inverse_dynamics
from pdr_gym.dynamics import (
    energy,
    friction_force,
    gravity_force,
    mass_matrix,
    plant_acceleration,
    rk4_step,
    saturate,
)


def test_forward_and_inverse_dynamics_are_inverses(random_states):
    d, v, a = random_states(500)
    Q = inverse_dynamics(d, v, a)
    a2 = forward_dynamics(d, v, Q)
    np.testing.assert_allclose(a2, a, rtol=1e-9, atol=1e-9 * np.abs(a).max())
    Q2 = inverse_dynamics(d, v, a2)
    np.testing.assert_allclose(Q2, Q, rtol=1e-9, atol=1e-9 * np.abs(Q).max())


def test_static_holding_force_at_home_matches_hand_calculation():
    p = RobotParams()
    expected = (p.m_c + p.m_L + (p.m_MP + 3 * p.m_L) / 3) * p.g
    np.testing.assert_allclose(gravity_force(np.zeros(3), p), expected, rtol=1e-12)
    np.testing.assert_allclose(inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3), p), expected, rtol=1e-12)
    # and with it the robot stays put
    np.testing.assert_allclose(forward_dynamics(np.zeros(3), np.zeros(3), np.full(3, expected), p), 0, atol=1e-12)


def test_mass_matrix_is_symmetric_positive_definite(random_states):
    d, _, _ = random_states(200, seed=3)
    A = mass_matrix(d)
    np.testing.assert_allclose(A, np.swapaxes(A, -1, -2), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(A) > 0)


def test_kinetic_energy_equals_quadratic_form(random_states):
    d, v, _ = random_states(100, seed=4)
    K, _ = energy(d, v)
    np.testing.assert_allclose(K, 0.5 * np.einsum("ni,nij,nj->n", v, mass_matrix(d), v), rtol=1e-12)


def test_energy_conserved_with_holding_forces_and_no_friction():
    """E - W (work of the constant home holding forces) stays constant over 2 s at 1 kHz (RK4)."""
    p = RobotParams(viscous_friction=0.0, coulomb_friction=0.0, force_limit=np.inf)
    Q = gravity_force(np.zeros(3), p)
    d = np.zeros(3)
    v = np.array([0.05, -0.03, 0.02])  # a small push so that something moves
    K0, V0 = energy(d, v, p)
    E0 = K0 + V0
    drift = []
    d0 = d.copy()
    for _ in range(2000):
        d, v = rk4_step(d, v, Q, 1e-3, p)
        K, V = energy(d, v, p)
        drift.append(K + V - Q @ (d - d0) - E0)
    assert np.ptp(d) > 1e-3  # it did move
    scale = abs(E0)
    assert np.max(np.abs(drift)) / scale < 1e-9, np.max(np.abs(drift)) / scale


def test_friction_dissipates_energy():
    p = RobotParams(viscous_friction=5.0, coulomb_friction=1.0)
    Q = gravity_force(np.zeros(3), p)
    d, v = np.zeros(3), np.array([0.2, -0.1, 0.05])
    E = []
    for _ in range(500):
        d, v = rk4_step(d, v, Q, 1e-3, p)
        K, V = energy(d, v, p)
        E.append(K + V - Q @ d)
    assert np.all(np.diff(E) < 1e-12)


def test_friction_and_saturation_terms():
    p = RobotParams(viscous_friction=10.0, coulomb_friction=2.0, force_limit=50.0)
    np.testing.assert_allclose(friction_force([1.0, -1.0, 0.0], p), [-12.0, 12.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(saturate([80.0, -80.0, 10.0], p), [50.0, -50.0, 10.0])
    # the plant applies both: a huge command is saturated
    a_big = plant_acceleration(np.zeros(3), np.zeros(3), [1e6, 1e6, 1e6], p)
    a_lim = plant_acceleration(np.zeros(3), np.zeros(3), [50.0, 50.0, 50.0], p)
    np.testing.assert_allclose(a_big, a_lim)


def test_platform_force_is_virtual_work(random_states):
    """An external platform force F acts on the joints as J^T F."""
    from pdr_gym import jacobian

    d, v, _ = random_states(20, seed=5)
    F = np.array([3.0, -2.0, 5.0])
    a1 = forward_dynamics(d, v, np.zeros(3), platform_force=F)
    a2 = forward_dynamics(d, v, np.einsum("nji,j->ni", jacobian(d), F))
    np.testing.assert_allclose(a1, a2, rtol=1e-12, atol=1e-12)


def test_rk4_converges_at_fourth_order():
    p = RobotParams()
    d0, v0 = np.zeros(3), np.array([0.3, -0.2, 0.1])
    Q = np.array([5.0, 12.0, 8.0])

    def run(h):
        d, v = d0, v0
        for _ in range(int(round(0.2 / h))):
            d, v = rk4_step(d, v, Q, h, p)
        return d

    ref = run(1e-4)
    e1 = np.abs(run(4e-3) - ref).max()
    e2 = np.abs(run(2e-3) - ref).max()
    assert 12 < e1 / e2 < 20  # ~16 for fourth order


def test_unassemblable_state_raises():
    with pytest.raises(UnreachablePoseError):
        forward_dynamics([0.0, 0.0, -2.0], np.zeros(3), np.zeros(3))
