"""Check :mod:`pdr_gym.dynamics` against an independent SymPy Lagrangian derivation.

Reference model (built in ``tests/sympy_model.py`` with
:class:`sympy.physics.mechanics.LagrangesMethod`, no project formulas):

* generalised coordinates ``q = (z_1, z_2, z_3, P_x, P_y, P_z)``, ``z_i = l + d_i``
  (``d_i`` the carriage coordinates, m); ``z`` up, gravity ``g`` along ``-z``;
* holonomic constraints ``h_i = (P_x - x_i)^2 + (P_y - y_i)^2 + (P_z - z_i)^2 - L^2 = 0``,
  ``x_i = (R - r) cos beta_i``, ``y_i = (R - r) sin beta_i``, ``beta_i = (i-1) 2 pi / 3``;
* each link's mass ``m_L`` split half to its carriage and half to the platform (six
  links, two per carriage), link rotational inertia neglected: carriage effective mass
  ``m = m_c + m_L``, platform ``M = m_MP + 3 m_L``;
* ``K = 1/2 M |P_dot|^2 + 1/2 m sum z_dot_i^2``, ``V = M g P_z + m g sum z_i``;
* Lagrange's equations of the first kind
  ``d/dt(dL/dq_dot_j) - dL/dq_j = Q_j + sum_i lambda_i dh_i/dq_j`` with
  ``Q = (Q_1, Q_2, Q_3, F_x, F_y, F_z)`` (actuator forces on the carriages and an
  optional external platform force).

With ``A = dh/dq`` and the twice-differentiated constraint ``A q_ddot + A_dot q_dot = 0``
(both from SymPy), each numeric state is solved with :func:`numpy.linalg.solve` as the
KKT system ``[[Mq, -A^T], [A, 0]] [q_ddot; lambda] = [Q - (gravity); -A_dot q_dot]``
(forward) or with unknowns ``(P_ddot, lambda, Q_123)`` for given ``z_ddot`` (inverse).

States: ``d`` = project ``inverse_kinematics`` of random platform points (``x, y`` in a
disc of radius 0.13 m, ``z`` in [-0.66, -0.37] m), ``P`` = the point itself, checked
against the reference's own ``h``; ``d_dot ~ N(0, 0.3)`` m/s, ``P_dot`` from the
reference's ``A q_dot = 0``.

Multiplier convention: the reference's ``lambda`` (above; SymPy's native ``lam`` is
``-lambda``) is the same as the project's ``lagrange_multipliers`` ("eq 38 with our
sign": ``M (P_ddot + g e_z) = 2 J_p^T lambda``, ``Q_i = m (d_ddot_i + g) + 2 lambda_i
(P_z - z_i)``), so they are compared for equality.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

try:  # the package may not be installed in the venv: fall back to the checkout
    import pdr_gym  # noqa: F401
except ImportError:  # pragma: no cover
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pdr_gym.dynamics import (
    forward_dynamics,
    gravity_force,
    inverse_dynamics,
    lagrange_multipliers,
    mass_matrix,
)
from pdr_gym.kinematics import inverse_kinematics
from pdr_gym.params import RobotParams
from sympy_model import get_model, param_values

N_STATES = 50
RTOL = 1e-6
ATOL_REL = 1e-9

PARAM_SETS = {
    "default": RobotParams(),
    "custom": RobotParams(R=0.2, r=0.05, L=0.35, l=-0.05, m_c=1.3, m_L=0.05, m_MP=0.7, g=9.0),
}


@pytest.fixture(scope="module")
def model():
    return get_model()


def assert_close(actual, desired, what=""):
    """Row-wise ``assert_allclose(rtol=1e-6, atol=1e-9 * |row|)``."""
    actual = np.atleast_2d(np.asarray(actual, float))
    desired = np.atleast_2d(np.asarray(desired, float))
    assert actual.shape == desired.shape, (what, actual.shape, desired.shape)
    for k, (a, b) in enumerate(zip(actual, desired)):
        scale = max(np.linalg.norm(b), 1e-300)
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL_REL * scale, err_msg=f"{what}, state {k}")


def sample_states(model, params, n=N_STATES, seed=0):
    """Consistent states: (d, d_dot, q, q_dot) with q, q_dot of the reference."""
    rng = np.random.default_rng(seed)
    rad = 0.13 * np.sqrt(rng.uniform(size=n))
    ang = rng.uniform(0.0, 2.0 * np.pi, size=n)
    P = np.stack([rad * np.cos(ang), rad * np.sin(ang), rng.uniform(-0.66, -0.37, size=n)], -1)
    d = inverse_kinematics(P, params)
    d_dot = rng.normal(0.0, 0.3, size=(n, 3))
    pv = param_values(params)
    q = np.concatenate([params.l + d, P], axis=-1)
    q_dot = np.empty_like(q)
    for k in range(n):
        res = model.constraint(q[k], pv)
        assert np.all(np.abs(res) < 1e-12), f"state {k} violates the constraints: {res}"
        q_dot[k, :3] = d_dot[k]
        q_dot[k, 3:] = model.platform_velocity(q[k], d_dot[k], pv)
        assert np.allclose(model.A(q[k], pv) @ q_dot[k], 0.0, atol=1e-12)
    return d, d_dot, q, q_dot, rng


@pytest.fixture(scope="module", params=list(PARAM_SETS))
def case(request, model):
    params = PARAM_SETS[request.param]
    d, d_dot, q, q_dot, rng = sample_states(model, params, seed=list(PARAM_SETS).index(request.param) + 10)
    return params, d, d_dot, q, q_dot, rng


# ---------------------------------------------------------------------- reference sanity
@pytest.mark.parametrize("name", list(PARAM_SETS))
def test_reference_holding_force_at_home(model, name):
    """At rest at d = 0 each carriage holds (m_c + m_L + (m_MP + 3 m_L)/3) g."""
    p = PARAM_SETS[name]
    pv = param_values(p)
    rho = p.R - p.r
    q = np.array([p.l, p.l, p.l, 0.0, 0.0, p.l - np.sqrt(p.L**2 - rho**2)])
    assert np.all(np.abs(model.constraint(q, pv)) < 1e-14)
    Q, P_ddot, lam = model.solve_inverse(q, np.zeros(6), np.zeros(3), np.zeros(3), pv)
    expected = (p.m_c + p.m_L + (p.m_MP + 3.0 * p.m_L) / 3.0) * p.g
    np.testing.assert_allclose(Q, expected * np.ones(3), rtol=1e-12)
    np.testing.assert_allclose(P_ddot, 0.0, atol=1e-12)
    # forward at that force: at rest
    a, _ = model.solve_forward(q, np.zeros(6), Q, np.zeros(3), pv)
    np.testing.assert_allclose(a, 0.0, atol=1e-10)


def test_reference_static_vertical_balance(model, case):
    """At rest anywhere, the actuators carry the total weight minus F_z (links are internal)."""
    params, d, d_dot, q, q_dot, rng = case
    pv = param_values(params)
    total = (3 * (params.m_c + params.m_L) + params.m_MP + 3 * params.m_L) * params.g
    for k in range(10):
        F = rng.normal(0.0, 20.0, size=3)
        Q, P_ddot, _ = model.solve_inverse(q[k], np.zeros(6), np.zeros(3), F, pv)
        np.testing.assert_allclose(P_ddot, 0.0, atol=1e-9)
        np.testing.assert_allclose(Q.sum(), total - F[2], rtol=1e-12)


# ---------------------------------------------------------------------- forward dynamics
@pytest.mark.parametrize("with_platform_force", [False, True])
def test_forward_dynamics_matches_reference(model, case, with_platform_force):
    params, d, d_dot, q, q_dot, rng = case
    pv = param_values(params)
    Q = rng.normal(0.0, 20.0, size=d.shape)
    F = rng.normal(0.0, 20.0, size=d.shape) if with_platform_force else np.zeros_like(d)
    ref = np.array([model.solve_forward(q[k], q_dot[k], Q[k], F[k], pv)[0] for k in range(len(d))])
    got = forward_dynamics(d, d_dot, Q, params, platform_force=F if with_platform_force else None)
    assert_close(got, ref[:, :3], "forward_dynamics d_ddot vs reference z_ddot")


# ---------------------------------------------------------------------- inverse dynamics, multipliers
@pytest.mark.parametrize("ours, solution, what", [
    (inverse_dynamics, 0, "inverse_dynamics Q vs reference"),
    # same convention (see module docstring): equal, not opposite
    (lagrange_multipliers, 2, "lagrange_multipliers vs reference lambda"),
], ids=["Q", "lambda"])
def test_inverse_solution_matches_reference(model, case, ours, solution, what):
    """The project's Q or lambda for a given d_ddot equals the reference's inverse solution (Q, P_ddot, lambda)."""
    params, d, d_dot, q, q_dot, rng = case
    pv = param_values(params)
    d_ddot = rng.normal(0.0, 5.0, size=d.shape)
    ref = np.array(
        [model.solve_inverse(q[k], q_dot[k], d_ddot[k], np.zeros(3), pv)[solution] for k in range(len(d))]
    )
    got = ours(d, d_dot, d_ddot, params)
    assert_close(got, ref, what)


def test_inverse_dynamics_round_trip_through_reference_forward(model, case):
    """Q -> reference forward z_ddot -> project inverse gives Q back."""
    params, d, d_dot, q, q_dot, rng = case
    pv = param_values(params)
    Q = rng.normal(0.0, 20.0, size=d.shape)
    a = np.array([model.solve_forward(q[k], q_dot[k], Q[k], np.zeros(3), pv)[0][:3] for k in range(len(d))])
    assert_close(inverse_dynamics(d, d_dot, a, params), Q, "inverse_dynamics(reference forward(Q))")


# ---------------------------------------------------------------------- derived terms
def test_gravity_force_and_mass_matrix_match_reference(model, case):
    params, d, d_dot, q, q_dot, rng = case
    pv = param_values(params)
    zero = np.zeros(3)
    n = 10
    grav = np.array([model.solve_inverse(q[k], np.zeros(6), zero, zero, pv)[0] for k in range(n)])
    assert_close(gravity_force(d[:n], params), grav, "gravity_force")
    Mred = np.empty((n, 3, 3))
    for k in range(n):
        for j in range(3):
            Mred[k, :, j] = model.solve_inverse(q[k], np.zeros(6), np.eye(3)[j], zero, pv)[0] - grav[k]
    assert_close(mass_matrix(d[:n], params).reshape(n, 9), Mred.reshape(n, 9), "mass_matrix")


# ---------------------------------------------------------------------- the check can fail
def test_comparison_detects_small_model_change(model):
    """A 1e-5 relative change of g (or moving all link mass to the platform) is caught."""
    params = PARAM_SETS["custom"]
    d, d_dot, q, q_dot, rng = sample_states(model, params, n=5, seed=1)
    d_ddot = rng.normal(0.0, 5.0, size=d.shape)
    got = inverse_dynamics(d, d_dot, d_ddot, params)
    rho, L, m, M, g = param_values(params)
    for pv in [(rho, L, m, M, g * (1 + 1e-5)), (rho, L, params.m_c, params.m_MP + 6 * params.m_L, g)]:
        ref = np.array([model.solve_inverse(q[k], q_dot[k], d_ddot[k], np.zeros(3), pv)[0] for k in range(5)])
        with pytest.raises(AssertionError):
            assert_close(got, ref)
