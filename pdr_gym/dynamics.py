"""Rigid-body dynamics of the prismatic Delta robot (paper section 3, eqs 24-42), batched, SI units.

Model
-----
Generalised coordinates (eq 25) ``q = (z_1, z_2, z_3, P_x, P_y, P_z)`` with
``z_i = l + d_i``; three holonomic constraints (eq 31)
``h_i = |P - S_i|^2 - L^2 = 0``. The links' rotational inertia is neglected and
each link's mass is split half to its carriage and half to the platform, so the
effective masses are

* carriage: ``m = m_c + m_L`` (two half-links),
* platform: ``M = m_MP + 3 m_L`` (six half-links).

(The paper's eqs 27, 29 and 40-42 print other groupings; these are the
physically consistent ones.) With ``z`` up and gravity along ``-z``::

    K = 1/2 M |P_dot|^2 + 1/2 m |d_dot|^2                        (eq 27, corrected)
    V = M g P_z + m g sum_i (l + d_i)                              (eq 29, corrected)

Lagrange's equations of the first kind (eq 24) with ``L = K - V`` give

* platform (eqs 33, 35, 37):  ``M (P_ddot + g e_z) = 2 J_p^T lambda``
* carriage i (eqs 40-42):     ``Q_i = m (d_ddot_i + g) + 2 lambda_i (P_z - z_i)``

where ``J_p`` has rows ``u_i^T = (P - S_i)^T``, so (eq 38, with our sign)
``lambda = 1/2 M J_p^{-T} (P_ddot + g e_z)``. Eqs 41 and 42 as printed use
``lambda_1``; each carriage has its own multiplier ``lambda_i``. In vector form,
with ``J = J_p^{-1} J_d`` the velocity Jacobian of :mod:`pdr_gym.kinematics`,

    Q = m (d_ddot + g 1) + M J^T (P_ddot + g e_z),
    P_ddot = J d_ddot - J_p^{-1} w,   w_i = |P_dot - d_dot_i e_z|^2,

the second line being the twice-differentiated constraint. Eliminating the
multipliers gives the reduced equations of motion in the joint coordinates
used by :func:`forward_dynamics`::

    (m I + M J^T J) d_ddot = Q + J^T F_ext - m g 1 - M J^T (g e_z - J_p^{-1} w)

``F_ext`` is an optional external force on the platform (N).

Plant
-----
The plant adds two separate terms to the rigid body: actuator saturation
(:func:`saturate`, ``|Q_i| <= force_limit``) and carriage friction
(:func:`friction_force`, viscous plus smoothed Coulomb). :func:`rk4_step`
integrates the plant with the applied force held constant over the step
(zero-order hold); the environment uses it at 1 kHz by default.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pdr_gym.kinematics import forward_kinematics_unchecked, inv3, jacobians_from_pose
from pdr_gym.errors import UnreachablePoseError
from pdr_gym.params import RobotParams

__all__ = [
    "Pose",
    "pose",
    "inverse_dynamics",
    "forward_dynamics",
    "lagrange_multipliers",
    "mass_matrix",
    "gravity_force",
    "friction_force",
    "saturate",
    "plant_acceleration",
    "energy",
    "rk4_step",
    "semi_implicit_euler_step",
    "const_accel_step",
    "INTEGRATORS",
]

Array = NDArray[np.float64]


class Pose(NamedTuple):
    """Kinematic quantities at a state ``(d, d_dot)``; all SI."""

    P: Array  #: platform centre (..., 3), m
    P_dot: Array  #: platform velocity (..., 3), m/s
    J: Array  #: velocity Jacobian (..., 3, 3)
    Jp_inv: Array  #: inverse of J_p (..., 3, 3), 1/m
    w: Array  #: |u_dot_i|^2 (..., 3), m^2/s^2 (velocity-product term)


def _arr(x: ArrayLike) -> Array:
    return np.asarray(x, dtype=np.float64)


def pose(d: ArrayLike, d_dot: ArrayLike, params: RobotParams) -> Pose:
    """Platform position, velocity and the Jacobians at ``(d, d_dot)`` (m, m/s).

    Raises:
        UnreachablePoseError: if ``d`` has no assembly.
    """
    d, d_dot = _arr(d), _arr(d_dot)
    P, disc = forward_kinematics_unchecked(d, params)
    if not np.all(disc > 0.0):
        raise UnreachablePoseError(
            f"dynamics: carriage positions d have no assembly (links cannot close); "
            f"first bad d = {d[np.unravel_index(np.argmin(disc), disc.shape)] if disc.ndim else d} m"
        )
    Jp_inv, J = jacobians_from_pose(P, d, params)
    P_dot = np.einsum("...ij,...j->...i", J, d_dot)
    # w_i = |P_dot - d_dot_i e_z|^2, the squared rate of leg vector i
    w = np.sum(P_dot * P_dot, axis=-1)[..., None] - 2.0 * P_dot[..., 2:3] * d_dot + d_dot * d_dot
    return Pose(P, P_dot, J, Jp_inv, w)


def _matvec(A: Array, x: Array) -> Array:
    return np.einsum("...ij,...j->...i", A, x)


def _matTvec(A: Array, x: Array) -> Array:
    return np.einsum("...ji,...j->...i", A, x)


_EZ = np.array([0.0, 0.0, 1.0])


def inverse_dynamics(
    d: ArrayLike, d_dot: ArrayLike, d_ddot: ArrayLike, params: RobotParams | None = None
) -> Array:
    """Actuator forces ``Q`` (N) of the rigid-body model, eqs (38)-(42) corrected.

    ``Q = m (d_ddot + g) + M J^T (P_ddot + g e_z)`` with the Lagrange multipliers
    eliminated. Friction and saturation are not included (they belong to the plant).

    Args:
        d: carriage positions (..., 3), m.
        d_dot: carriage velocities (..., 3), m/s.
        d_ddot: carriage accelerations (..., 3), m/s^2.
        params: robot parameters (default: the paper's robot).

    Returns:
        ``Q`` (..., 3), N.
    """
    params = params or RobotParams()
    d_ddot = _arr(d_ddot)
    ps = pose(d, d_dot, params)
    P_ddot = _matvec(ps.J, d_ddot) - _matvec(ps.Jp_inv, ps.w)
    m, M, g = params.carriage_mass, params.platform_mass, params.g
    return m * (d_ddot + g) + M * _matTvec(ps.J, P_ddot + g * _EZ)


def lagrange_multipliers(
    d: ArrayLike, d_dot: ArrayLike, d_ddot: ArrayLike, params: RobotParams | None = None
) -> Array:
    """Lagrange multipliers ``lambda`` (N/m) of the constraints ``h_i``, eq (38) with our sign.

    ``lambda = 1/2 M J_p^{-T} (P_ddot + g e_z)``; the constraint force of leg ``i``
    on the platform is ``2 lambda_i u_i`` (N).
    """
    params = params or RobotParams()
    d_ddot = _arr(d_ddot)
    ps = pose(d, d_dot, params)
    P_ddot = _matvec(ps.J, d_ddot) - _matvec(ps.Jp_inv, ps.w)
    return 0.5 * params.platform_mass * _matTvec(ps.Jp_inv, P_ddot + params.g * _EZ)


def mass_matrix(d: ArrayLike, params: RobotParams | None = None) -> Array:
    """Joint-space mass matrix ``m I + M J^T J`` (..., 3, 3), kg."""
    params = params or RobotParams()
    d = _arr(d)
    ps = pose(d, np.zeros_like(d), params)
    JtJ = np.einsum("...ki,...kj->...ij", ps.J, ps.J)
    return params.carriage_mass * np.eye(3) + params.platform_mass * JtJ


def gravity_force(d: ArrayLike, params: RobotParams | None = None) -> Array:
    """Static holding forces ``m g 1 + M g J^T e_z`` (..., 3), N: ``inverse_dynamics`` at rest."""
    params = params or RobotParams()
    d = _arr(d)
    ps = pose(d, np.zeros_like(d), params)
    return params.carriage_mass * params.g + params.platform_mass * params.g * ps.J[..., 2, :]


def _forward_from_pose(ps: Pose, Q: Array, params: RobotParams, platform_force: Array | None) -> Array:
    m, M, g = params.carriage_mass, params.platform_mass, params.g
    J = ps.J
    A = m * np.eye(3) + M * np.einsum("...ki,...kj->...ij", J, J)
    rhs = Q - m * g - M * _matTvec(J, g * _EZ - _matvec(ps.Jp_inv, ps.w))
    if platform_force is not None:
        rhs = rhs + _matTvec(J, platform_force)
    A_inv, _ = inv3(A)
    return _matvec(A_inv, rhs)


def forward_dynamics(
    d: ArrayLike,
    d_dot: ArrayLike,
    Q: ArrayLike,
    params: RobotParams | None = None,
    platform_force: ArrayLike | None = None,
) -> Array:
    """Carriage accelerations ``d_ddot`` (m/s^2) under actuator forces ``Q`` (N).

    Solves the reduced equations of motion (module docstring)
    ``(m I + M J^T J) d_ddot = Q + J^T F_ext - m g 1 - M J^T (g e_z - J_p^{-1} w)``.
    ``Q`` is the total generalised force on the carriages (actuators plus friction);
    use :func:`plant_acceleration` for the plant with saturation and friction.

    Args:
        d: carriage positions (..., 3), m.
        d_dot: carriage velocities (..., 3), m/s.
        Q: generalised carriage forces (..., 3), N.
        params: robot parameters (default: the paper's robot).
        platform_force: optional external force on the platform (..., 3), N.

    Returns:
        ``d_ddot`` (..., 3), m/s^2.
    """
    params = params or RobotParams()
    ps = pose(d, d_dot, params)
    F = None if platform_force is None else _arr(platform_force)
    return _forward_from_pose(ps, _arr(Q), params, F)


def friction_force(d_dot: ArrayLike, params: RobotParams) -> Array:
    """Carriage friction ``-b d_dot - F_c tanh(d_dot / eps)`` (..., 3), N.

    Viscous ``b = params.viscous_friction`` (N s/m) and Coulomb
    ``F_c = params.coulomb_friction`` (N), smoothed over
    ``eps = params.coulomb_velocity_eps`` (m/s) so that the ODE stays Lipschitz.
    """
    v = _arr(d_dot)
    f = -params.viscous_friction * v
    if params.coulomb_friction > 0.0:
        f = f - params.coulomb_friction * np.tanh(v / params.coulomb_velocity_eps)
    return f


def saturate(Q: ArrayLike, params: RobotParams) -> Array:
    """Actuator saturation: ``clip(Q, -force_limit, force_limit)`` (N)."""
    return np.clip(_arr(Q), -params.force_limit, params.force_limit)


def plant_acceleration(
    d: ArrayLike,
    d_dot: ArrayLike,
    Q_cmd: ArrayLike,
    params: RobotParams,
    platform_force: ArrayLike | None = None,
) -> Array:
    """Plant acceleration (m/s^2): rigid body driven by ``saturate(Q_cmd) + friction``."""
    return forward_dynamics(d, d_dot, saturate(Q_cmd, params) + friction_force(d_dot, params), params, platform_force)


def energy(d: ArrayLike, d_dot: ArrayLike, params: RobotParams | None = None) -> tuple[Array, Array]:
    """Kinetic and potential energy ``(K, V)`` (J) of the model, eqs (27) and (29) corrected.

    ``V`` is zero when every mass is at height 0.
    """
    params = params or RobotParams()
    d, d_dot = _arr(d), _arr(d_dot)
    ps = pose(d, d_dot, params)
    m, M, g = params.carriage_mass, params.platform_mass, params.g
    K = 0.5 * M * np.sum(ps.P_dot**2, axis=-1) + 0.5 * m * np.sum(d_dot**2, axis=-1)
    V = M * g * ps.P[..., 2] + m * g * np.sum(params.l + d, axis=-1)
    return K, V


def rk4_step(
    d: ArrayLike,
    d_dot: ArrayLike,
    Q_cmd: ArrayLike,
    dt: float,
    params: RobotParams,
    platform_force: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """One classical Runge-Kutta 4 step of the plant, force held over the step (ZOH).

    Args:
        d, d_dot: state (..., 3), m and m/s.
        Q_cmd: commanded actuator force (..., 3), N (saturated inside).
        dt: step (s).
        params: robot parameters.
        platform_force: optional external platform force (..., 3), N.

    Returns:
        ``(d, d_dot)`` after ``dt``.
    """
    d, v = _arr(d), _arr(d_dot)
    Q = saturate(Q_cmd, params)

    def f(x: Array, xv: Array) -> Array:
        return forward_dynamics(x, xv, Q + friction_force(xv, params), params, platform_force)

    a1 = f(d, v)
    v2 = v + 0.5 * dt * a1
    a2 = f(d + 0.5 * dt * v, v2)
    v3 = v + 0.5 * dt * a2
    a3 = f(d + 0.5 * dt * v2, v3)
    v4 = v + dt * a3
    a4 = f(d + dt * v3, v4)
    d_new = d + dt / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
    v_new = v + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return d_new, v_new


def semi_implicit_euler_step(
    d: ArrayLike,
    d_dot: ArrayLike,
    Q_cmd: ArrayLike,
    dt: float,
    params: RobotParams,
    platform_force: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """One symplectic (semi-implicit) Euler step: ``v += dt a(d, v)``, then ``d += dt v``."""
    d, v = _arr(d), _arr(d_dot)
    a = plant_acceleration(d, v, Q_cmd, params, platform_force)
    v_new = v + dt * a
    return d + dt * v_new, v_new


def const_accel_step(
    d: ArrayLike,
    d_dot: ArrayLike,
    Q_cmd: ArrayLike,
    dt: float,
    params: RobotParams,
    platform_force: ArrayLike | None = None,
) -> tuple[Array, Array]:
    """One step with the acceleration at its start held: ``d += dt v + dt^2 / 2 a(d, v)``, ``v += dt a(d, v)``.

    One force evaluation per step, as :func:`semi_implicit_euler_step`, but exact while the acceleration is
    constant over the step, which the servo loop's held force makes nearly so (the configuration-dependent
    mass and gravity terms and the friction vary slowly against a 1 ms step): on the paper trajectory at 1 kHz
    it changes the fuzzy law's RMSE by 0.004 % and PD's by 0.05 % against RK4 at 10 kHz (semi-implicit
    Euler: 0.014 % and 0.14 %). Units as :func:`rk4_step`.
    """
    d, v = _arr(d), _arr(d_dot)
    a = plant_acceleration(d, v, Q_cmd, params, platform_force)
    return d + dt * v + (0.5 * dt * dt) * a, v + dt * a


#: The plant integrators by name (the env's ``integrator=`` option), each ``f(d, d_dot, Q, dt, params, F)``.
INTEGRATORS = {"rk4": rk4_step, "euler": semi_implicit_euler_step, "const_accel": const_accel_step}
