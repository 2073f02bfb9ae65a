"""The fused servo loop: plant, reference and built-in baseline in one compiled kernel.

The readable numpy model (:mod:`pdr_gym.kinematics`, :mod:`pdr_gym.dynamics`,
:mod:`pdr_gym.controllers`) is the reference. Stepping it costs a few hundred
numpy calls per plant step, which dominates at any batch size the environment
uses, so the environment's hot path runs this module instead: the same
equations written once more as scalar code compiled with numba
(``cache=True``), one robot per loop iteration, with no allocation per step.
Tests compare it against the numpy model to 1e-9.

One call of :func:`servo_steps` advances every robot of a batch by ``n_sub``
plant steps of ``dt`` s. At each plant step ``k`` it evaluates the quintic
reference at ``t_k``, the baseline controller on the measured state, adds the
agent's residual force (held over the agent step), saturates, and integrates
the rigid body with friction by RK4 (force held over the plant step). It also
accumulates the squared tracking error and squared applied force (for RMSE and
effort at the plant rate) and checks the state: a robot that leaves its travel
limits, approaches a singular pose or loses assembly stops integrating (its
state is frozen at the last valid step, never NaN) and gets a status code.

Packed parameters
-----------------
Robot parameters travel as float64 rows of length :data:`N_PARAMS` built by
:func:`pack_params` (one row per robot, so that plants can be randomised).
Controllers are identified by :data:`CTRL_NONE`, :data:`CTRL_FUZZY`,
:data:`CTRL_PD`, :data:`CTRL_CT` with a float64 gain vector (see
:func:`pack_controller`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numpy.typing import NDArray

from pdr_gym.params import RobotParams
from pdr_gym.units import CM

_M_TO_CM = 1.0 / CM  # the fuzzy controller's universe is in cm (pdr_gym.units)

__all__ = [
    "N_PARAMS",
    "pack_params",
    "pack_controller",
    "servo_steps",
    "CTRL_NONE",
    "CTRL_FUZZY",
    "CTRL_PD",
    "CTRL_CT",
    "STATUS_OK",
    "STATUS_JOINT_LIMIT",
    "STATUS_SINGULAR",
    "STATUS_DIVERGED",
    "STATUS_NAMES",
]

# --------------------------------------------------------------------- packing
_RHO, _L, _LOFF, _MC, _MP, _G, _B, _FC, _VEPS, _FMAX, _DMIN, _DMAX = range(12)
N_PARAMS = 12
_T_ERR, _T_ACT, _T_MAXC, _T_PEN, _T_CLIP, _T_POS, _T_VEL, _T_ACC, _T_FORCE, _T_METHOD, _T_NINT = range(11)


def pack_task(error_scale: float, action_cost: float, max_step_cost: float, termination_penalty: float, obs_clip: float,
              pos_scale: float, vel_scale: float, acc_scale: float, force_scale: float,
              integrator: str = "rk4", integrator_substeps: int = 1) -> NDArray[np.float64]:
    """The task's constants for the kernel: reward and observation scales (SI), the integrator."""
    return np.array([error_scale, action_cost, max_step_cost, termination_penalty, obs_clip, pos_scale, vel_scale, acc_scale,
                     force_scale, float(METHODS[integrator]), float(integrator_substeps)])


#: Column of the force limit, travel limits in a packed parameter row.
IDX_FMAX, IDX_DMIN, IDX_DMAX = _FMAX, _DMIN, _DMAX

CTRL_NONE, CTRL_FUZZY, CTRL_PD, CTRL_CT = 0, 1, 2, 3
STATUS_OK, STATUS_JOINT_LIMIT, STATUS_SINGULAR, STATUS_DIVERGED = 0, 1, 2, 3
STATUS_NAMES = {
    STATUS_OK: "",
    STATUS_JOINT_LIMIT: "joint_limit",
    STATUS_SINGULAR: "near_singular",
    STATUS_DIVERGED: "diverged",
}

_COS = np.cos(np.arange(3) * 2.0 * np.pi / 3.0)
_SIN = np.sin(np.arange(3) * 2.0 * np.pi / 3.0)
_C0, _C1, _C2 = float(_COS[0]), float(_COS[1]), float(_COS[2])
_S0, _S1, _S2 = float(_SIN[0]), float(_SIN[1]), float(_SIN[2])


def pack_params(params: RobotParams) -> NDArray[np.float64]:
    """Pack :class:`RobotParams` into a float64 row of length :data:`N_PARAMS`."""
    p = np.empty(N_PARAMS)
    p[_RHO] = params.rho
    p[_L] = params.L
    p[_LOFF] = params.l
    p[_MC] = params.carriage_mass
    p[_MP] = params.platform_mass
    p[_G] = params.g
    p[_B] = params.viscous_friction
    p[_FC] = params.coulomb_friction
    p[_VEPS] = params.coulomb_velocity_eps
    p[_FMAX] = params.force_limit
    p[_DMIN] = params.d_min
    p[_DMAX] = params.d_max
    return p


def pack_controller(controller: object | None) -> tuple[int, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
    """``(ctrl_id, gains, fuzzy_in, fuzzy_out, model_params_row)`` of a built-in controller.

    ``gains``: fuzzy ``[output_gain, u_min, u_max]``; PD ``[kp1..3, kd1..3, gravity_comp]``;
    computed torque ``[kp1..3, kd1..3, friction_comp]``. ``fuzzy_in`` (3, 5, 4) are the
    input sets as trapezoids (cm), ``fuzzy_out`` (3, 5, 3) the output triangles.
    Raises ``TypeError`` for a controller the kernel does not know.
    """
    from pdr_gym.controllers.classical import ComputedTorqueController, PDController
    from pdr_gym.controllers.fuzzy import FuzzyController

    fz_in = np.zeros((3, 5, 4))
    fz_out = np.zeros((3, 5, 3))
    if controller is None:
        return CTRL_NONE, np.zeros(7), fz_in, fz_out, None
    if type(controller) is FuzzyController:
        gains = np.array([controller.output_gain, controller.universe[0], controller.universe[1]])
        return CTRL_FUZZY, gains, controller.input_params.copy(), controller.output_params.copy(), None
    if type(controller) is PDController:
        gains = np.concatenate([controller.kp, controller.kd, [float(controller.gravity_compensation)]])
        return CTRL_PD, gains, fz_in, fz_out, pack_params(controller.model_params)
    if type(controller) is ComputedTorqueController:
        gains = np.concatenate([controller.kp, controller.kd, [float(controller.friction_compensation)]])
        return CTRL_CT, gains, fz_in, fz_out, pack_params(controller.model_params)
    raise TypeError(f"no compiled kernel for controller {controller!r}")


# --------------------------------------------------------------------- model (scalar)
_jit = nb.njit(cache=True, fastmath=False, nogil=True, error_model="numpy")


@_jit
def _pose(p, d0, d1, d2):
    """FK and Jacobian columns. Returns (ok, Px, Py, Pz, col matrix as 9 floats, uz0..2)."""
    rho = p[_RHO]
    Lk = p[_L]
    c0x, c0y = rho * _C0, rho * _S0
    c1x, c1y = rho * _C1, rho * _S1
    c2x, c2y = rho * _C2, rho * _S2
    z0 = p[_LOFF] + d0
    z1 = p[_LOFF] + d1
    z2 = p[_LOFF] + d2
    a2x, a2y, a2z = c1x - c0x, c1y - c0y, z1 - z0
    a3x, a3y, a3z = c2x - c0x, c2y - c0y, z2 - z0
    b2 = 0.5 * (z1 * z1 - z0 * z0)
    b3 = 0.5 * (z2 * z2 - z0 * z0)
    nx = a2y * a3z - a2z * a3y
    ny = a2z * a3x - a2x * a3z
    nz = a2x * a3y - a2y * a3x
    nn = nx * nx + ny * ny + nz * nz
    # a3 x n and n x a2
    q1x = a3y * nz - a3z * ny
    q1y = a3z * nx - a3x * nz
    q1z = a3x * ny - a3y * nx
    q2x = ny * a2z - nz * a2y
    q2y = nz * a2x - nx * a2z
    q2z = nx * a2y - ny * a2x
    inv_nn = 1.0 / nn
    P0x = (b2 * q1x + b3 * q2x) * inv_nn
    P0y = (b2 * q1y + b3 * q2y) * inv_nn
    P0z = (b2 * q1z + b3 * q2z) * inv_nn
    ex, ey, ez = P0x - c0x, P0y - c0y, P0z - z0
    ne = nx * ex + ny * ey + nz * ez
    disc = ne * ne - nn * (ex * ex + ey * ey + ez * ez - Lk * Lk)
    if not disc > 0.0:
        return False, 0.0, 0.0, 0.0, (0.0,) * 9, 0.0, 0.0, 0.0
    sg = 1.0 if nz > 0.0 else -1.0
    t = (-ne - sg * math.sqrt(disc)) * inv_nn
    Px, Py, Pz = P0x + t * nx, P0y + t * ny, P0z + t * nz
    u0x, u0y, u0z = Px - c0x, Py - c0y, Pz - z0
    u1x, u1y, u1z = Px - c1x, Py - c1y, Pz - z1
    u2x, u2y, u2z = Px - c2x, Py - c2y, Pz - z2
    # columns of Jp^{-1}: u1 x u2, u2 x u0, u0 x u1 (over det)
    k0x = u1y * u2z - u1z * u2y
    k0y = u1z * u2x - u1x * u2z
    k0z = u1x * u2y - u1y * u2x
    k1x = u2y * u0z - u2z * u0y
    k1y = u2z * u0x - u2x * u0z
    k1z = u2x * u0y - u2y * u0x
    k2x = u0y * u1z - u0z * u1y
    k2y = u0z * u1x - u0x * u1z
    k2z = u0x * u1y - u0y * u1x
    det = u0x * k0x + u0y * k0y + u0z * k0z
    inv = 1.0 / det
    cols = (k0x * inv, k0y * inv, k0z * inv, k1x * inv, k1y * inv, k1z * inv, k2x * inv, k2y * inv, k2z * inv)
    return True, Px, Py, Pz, cols, u0z, u1z, u2z


@_jit
def _dyn_terms(p, d0, d1, d2, v0, v1, v2):
    """Returns ok, (J columns 9), (Jp^{-1} w)(3), Pdot(3), P(3)."""
    ok, Px, Py, Pz, k, uz0, uz1, uz2 = _pose(p, d0, d1, d2)
    if not ok:
        return False, (0.0,) * 9, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3
    # J = Jp^{-1} diag(uz): column i = k_i * uz_i
    J = (k[0] * uz0, k[1] * uz0, k[2] * uz0, k[3] * uz1, k[4] * uz1, k[5] * uz1, k[6] * uz2, k[7] * uz2, k[8] * uz2)
    Pdx = J[0] * v0 + J[3] * v1 + J[6] * v2
    Pdy = J[1] * v0 + J[4] * v1 + J[7] * v2
    Pdz = J[2] * v0 + J[5] * v1 + J[8] * v2
    s = Pdx * Pdx + Pdy * Pdy + Pdz * Pdz
    w0 = s - 2.0 * Pdz * v0 + v0 * v0
    w1 = s - 2.0 * Pdz * v1 + v1 * v1
    w2 = s - 2.0 * Pdz * v2 + v2 * v2
    jw = (k[0] * w0 + k[3] * w1 + k[6] * w2, k[1] * w0 + k[4] * w1 + k[7] * w2, k[2] * w0 + k[5] * w1 + k[8] * w2)
    return True, J, jw, (Pdx, Pdy, Pdz), (Px, Py, Pz)


@_jit
def _friction(p, v):
    f = -p[_B] * v
    if p[_FC] > 0.0:
        f -= p[_FC] * math.tanh(v / p[_VEPS])
    return f


@_jit
def _accel(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz):
    """Plant acceleration with friction (Q already saturated). Returns ok, a0, a1, a2."""
    ok, J, jw, _pd, _P = _dyn_terms(p, d0, d1, d2, v0, v1, v2)
    if not ok:
        return False, 0.0, 0.0, 0.0
    m, M, g = p[_MC], p[_MP], p[_G]
    # x = g e_z - Jp^{-1} w ; rhs = Q + fric - m g - M J^T x + J^T F
    xx, xy, xz = -jw[0], -jw[1], g - jw[2]
    r0 = Q0 + _friction(p, v0) - m * g - M * (J[0] * xx + J[1] * xy + J[2] * xz) + (J[0] * Fx + J[1] * Fy + J[2] * Fz)
    r1 = Q1 + _friction(p, v1) - m * g - M * (J[3] * xx + J[4] * xy + J[5] * xz) + (J[3] * Fx + J[4] * Fy + J[5] * Fz)
    r2 = Q2 + _friction(p, v2) - m * g - M * (J[6] * xx + J[7] * xy + J[8] * xz) + (J[6] * Fx + J[7] * Fy + J[8] * Fz)
    # A = m I + M J^T J (symmetric)
    A00 = m + M * (J[0] * J[0] + J[1] * J[1] + J[2] * J[2])
    A11 = m + M * (J[3] * J[3] + J[4] * J[4] + J[5] * J[5])
    A22 = m + M * (J[6] * J[6] + J[7] * J[7] + J[8] * J[8])
    A01 = M * (J[0] * J[3] + J[1] * J[4] + J[2] * J[5])
    A02 = M * (J[0] * J[6] + J[1] * J[7] + J[2] * J[8])
    A12 = M * (J[3] * J[6] + J[4] * J[7] + J[5] * J[8])
    c00 = A11 * A22 - A12 * A12
    c01 = A02 * A12 - A01 * A22
    c02 = A01 * A12 - A02 * A11
    c11 = A00 * A22 - A02 * A02
    c12 = A01 * A02 - A00 * A12
    c22 = A00 * A11 - A01 * A01
    det = A00 * c00 + A01 * c01 + A02 * c02
    inv = 1.0 / det
    a0 = (c00 * r0 + c01 * r1 + c02 * r2) * inv
    a1 = (c01 * r0 + c11 * r1 + c12 * r2) * inv
    a2 = (c02 * r0 + c12 * r1 + c22 * r2) * inv
    return True, a0, a1, a2


@_jit
def _inverse_dynamics(p, d0, d1, d2, v0, v1, v2, a0, a1, a2):
    """Rigid-body Q for accelerations a; returns ok, Q0, Q1, Q2."""
    ok, J, jw, _pd, _P = _dyn_terms(p, d0, d1, d2, v0, v1, v2)
    if not ok:
        return False, 0.0, 0.0, 0.0
    m, M, g = p[_MC], p[_MP], p[_G]
    # P_ddot + g e_z = J a - Jp^{-1} w + g e_z
    yx = J[0] * a0 + J[3] * a1 + J[6] * a2 - jw[0]
    yy = J[1] * a0 + J[4] * a1 + J[7] * a2 - jw[1]
    yz = J[2] * a0 + J[5] * a1 + J[8] * a2 - jw[2] + g
    Q0 = m * (a0 + g) + M * (J[0] * yx + J[1] * yy + J[2] * yz)
    Q1 = m * (a1 + g) + M * (J[3] * yx + J[4] * yy + J[5] * yz)
    Q2 = m * (a2 + g) + M * (J[6] * yx + J[7] * yy + J[8] * yz)
    return True, Q0, Q1, Q2


# --------------------------------------------------------------------- integrators (scalar)
METHOD_RK4, METHOD_EULER = 0, 1
#: Integrators of the plant by name (the env's ``integrator=`` option).
METHODS = {"rk4": METHOD_RK4, "euler": METHOD_EULER}


@_jit
def _rk4(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz, dt):
    """Classical RK4 with the force held; returns ok and the new state."""
    ok1, k1a0, k1a1, k1a2 = _accel(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz)
    h = 0.5 * dt
    w0, w1, w2 = v0 + h * k1a0, v1 + h * k1a1, v2 + h * k1a2
    ok2, k2a0, k2a1, k2a2 = _accel(p, d0 + h * v0, d1 + h * v1, d2 + h * v2, w0, w1, w2, Q0, Q1, Q2, Fx, Fy, Fz)
    x0, x1, x2 = v0 + h * k2a0, v1 + h * k2a1, v2 + h * k2a2
    ok3, k3a0, k3a1, k3a2 = _accel(p, d0 + h * w0, d1 + h * w1, d2 + h * w2, x0, x1, x2, Q0, Q1, Q2, Fx, Fy, Fz)
    y0, y1, y2 = v0 + dt * k3a0, v1 + dt * k3a1, v2 + dt * k3a2
    ok4, k4a0, k4a1, k4a2 = _accel(p, d0 + dt * x0, d1 + dt * x1, d2 + dt * x2, y0, y1, y2, Q0, Q1, Q2, Fx, Fy, Fz)
    c = dt / 6.0
    return (
        ok1 and ok2 and ok3 and ok4,
        d0 + c * (v0 + 2.0 * w0 + 2.0 * x0 + y0),
        d1 + c * (v1 + 2.0 * w1 + 2.0 * x1 + y1),
        d2 + c * (v2 + 2.0 * w2 + 2.0 * x2 + y2),
        v0 + c * (k1a0 + 2.0 * k2a0 + 2.0 * k3a0 + k4a0),
        v1 + c * (k1a1 + 2.0 * k2a1 + 2.0 * k3a1 + k4a1),
        v2 + c * (k1a2 + 2.0 * k2a2 + 2.0 * k3a2 + k4a2),
    )


@_jit
def _euler(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz, dt):
    """Semi-implicit (symplectic) Euler: v += dt a(d, v); d += dt v."""
    ok, a0, a1, a2 = _accel(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz)
    nv0, nv1, nv2 = v0 + dt * a0, v1 + dt * a1, v2 + dt * a2
    return ok, d0 + dt * nv0, d1 + dt * nv1, d2 + dt * nv2, nv0, nv1, nv2


@_jit
def _integrate(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz, dt, method, n_int):
    """Advance one plant step ``dt`` in ``n_int`` integrator steps; returns ok, state, leg elevation."""
    h = dt / n_int
    for _ in range(n_int):
        if method == METHOD_EULER:
            ok, d0, d1, d2, v0, v1, v2 = _euler(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz, h)
        else:
            ok, d0, d1, d2, v0, v1, v2 = _rk4(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz, h)
        if not ok or not math.isfinite(d0 + d1 + d2 + v0 + v1 + v2):
            return False, d0, d1, d2, v0, v1, v2, 0.0
    okp, _Px, _Py, _Pz, _k, uz0, uz1, uz2 = _pose(p, d0, d1, d2)
    if not okp:
        return False, d0, d1, d2, v0, v1, v2, 0.0
    return True, d0, d1, d2, v0, v1, v2, -max(uz0, max(uz1, uz2)) / p[_L]


# --------------------------------------------------------------------- fuzzy (scalar)
@_jit
def _trap(x, a, b, c, d):
    if x < a or x > d:
        return 0.0
    if x < b:
        return (x - a) / (b - a)
    if x <= c:
        return 1.0
    return (d - x) / (d - c)


@_jit
def _fuzzy_joint(e_cm, fz_in, fz_out, j, u_min, u_max):
    """Mamdani output (output units) of joint j for error e (cm), exact centroid."""
    if e_cm < u_min:
        e_cm = u_min
    elif e_cm > u_max:
        e_cm = u_max
    num = 0.0
    den = 0.0
    for k in range(5):
        h = _trap(e_cm, fz_in[j, k, 0], fz_in[j, k, 1], fz_in[j, k, 2], fz_in[j, k, 3])
        if h > 0.0:
            a = fz_out[j, k, 0]
            b = fz_out[j, k, 1]
            c = fz_out[j, k, 2]
            lw = b - a
            rw = c - b
            a0 = 0.5 * (lw + rw)
            hh = h * (2.0 - h)
            num += a0 * (b * hh + (rw - lw) / 3.0 * h * (3.0 - 3.0 * h + h * h))
            den += a0 * hh
    if den > 0.0:
        return num / den
    return 0.0


@_jit
def _baseline(ctrl, gains, fz_in, fz_out, mp, d0, d1, d2, v0, v1, v2, r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2):
    """Baseline force (N) for the built-in controller ``ctrl``; returns (ok, Q0, Q1, Q2)."""
    if ctrl == CTRL_FUZZY:
        g0 = gains[0]
        return (
            True,
            g0 * _fuzzy_joint((r0 - d0) * _M_TO_CM, fz_in, fz_out, 0, gains[1], gains[2]),
            g0 * _fuzzy_joint((r1 - d1) * _M_TO_CM, fz_in, fz_out, 1, gains[1], gains[2]),
            g0 * _fuzzy_joint((r2 - d2) * _M_TO_CM, fz_in, fz_out, 2, gains[1], gains[2]),
        )
    if ctrl == CTRL_PD:
        Q0 = gains[0] * (r0 - d0) + gains[3] * (rv0 - v0)
        Q1 = gains[1] * (r1 - d1) + gains[4] * (rv1 - v1)
        Q2 = gains[2] * (r2 - d2) + gains[5] * (rv2 - v2)
        if gains[6] != 0.0:
            ok, G0, G1, G2 = _inverse_dynamics(mp, d0, d1, d2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            if not ok:
                return False, 0.0, 0.0, 0.0
            Q0 += G0
            Q1 += G1
            Q2 += G2
        return True, Q0, Q1, Q2
    if ctrl == CTRL_CT:
        a0 = ra0 + gains[0] * (r0 - d0) + gains[3] * (rv0 - v0)
        a1 = ra1 + gains[1] * (r1 - d1) + gains[4] * (rv1 - v1)
        a2 = ra2 + gains[2] * (r2 - d2) + gains[5] * (rv2 - v2)
        ok, Q0, Q1, Q2 = _inverse_dynamics(mp, d0, d1, d2, v0, v1, v2, a0, a1, a2)
        if not ok:
            return False, 0.0, 0.0, 0.0
        if gains[6] != 0.0:
            Q0 -= _friction(mp, v0)
            Q1 -= _friction(mp, v1)
            Q2 -= _friction(mp, v2)
        return True, Q0, Q1, Q2
    return True, 0.0, 0.0, 0.0


# --------------------------------------------------------------------- reference (scalar)
@_jit
def _clip(x, lim):
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


# --------------------------------------------------------------------- reference, 3 joints
@_jit
def _reference3(via, knots, nseg, t):
    """Quintic reference of all three joints at time t: 9 floats (pos, vel, acc per joint)."""
    if t <= knots[0]:
        return via[0, 0], via[0, 1], via[0, 2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    if t >= knots[nseg]:
        return via[nseg, 0], via[nseg, 1], via[nseg, 2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    k = 0
    while k < nseg - 1 and t >= knots[k + 1]:
        k += 1
    T = knots[k + 1] - knots[k]
    s = (t - knots[k]) / T
    s2 = s * s
    s3 = s2 * s
    bp = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2
    bv = (30.0 * s2 - 60.0 * s3 + 30.0 * s3 * s) / T
    ba = (60.0 * s - 180.0 * s2 + 120.0 * s3) / (T * T)
    q0, q1, q2 = via[k, 0], via[k, 1], via[k, 2]
    dq0, dq1, dq2 = via[k + 1, 0] - q0, via[k + 1, 1] - q1, via[k + 1, 2] - q2
    return q0 + dq0 * bp, q1 + dq1 * bp, q2 + dq2 * bp, dq0 * bv, dq1 * bv, dq2 * bv, dq0 * ba, dq1 * ba, dq2 * ba


# --------------------------------------------------------------------- packed batch state
#: Columns of the float64 batch state ``X`` (N, NX) and the int64 batch state ``Z`` (N, NZ).
X_D, X_V, X_T, X_RES, X_PUSH, X_ACT, X_SQE, X_MAXE, X_SQF, X_BASE, X_APPL, X_REW, X_DUR, X_ERR = (
    0, 3, 6, 7, 10, 13, 16, 19, 22, 25, 28, 31, 32, 33)
# servo-loop perturbations (robustness): noise std of the measured position (m), velocity (m/s)
# and of the actuator force (N); first-order actuator lag (s); measurement low-pass coefficient
# (0 = off); the lag's and the filter's states
X_SIGP, X_SIGV, X_SIGA, X_LAG, X_FALPHA, X_QACT, X_FILT = 36, 37, 38, 39, 40, 41, 44
NX = 50
Z_STATUS, Z_STEPS, Z_MAXSTEPS, Z_NSEG, Z_ACTIVE, Z_TERM, Z_TRUNC, Z_MDELAY, Z_ADELAY, Z_HEAD = range(10)
NZ = 10


# --------------------------------------------------------------------- one robot
@_jit
def _servo_one(i, X, Z, plant, model, ctrl, gains, fz_in, fz_out, via, knots, task, obs, dt, n_sub, min_elev,
               noise, hist_meas, hist_cmd):
    p = plant[i]
    mp = model[i]
    x = X[i]
    z = Z[i]
    d0, d1, d2 = x[X_D], x[X_D + 1], x[X_D + 2]
    v0, v1, v2 = x[X_V], x[X_V + 1], x[X_V + 2]
    ti = x[X_T]
    Fx, Fy, Fz = x[X_PUSH], x[X_PUSH + 1], x[X_PUSH + 2]
    u0, u1, u2 = x[X_RES], x[X_RES + 1], x[X_RES + 2]
    fmax = p[_FMAX]
    lo, hi = p[_DMIN], p[_DMAX]
    e0s = e1s = e2s = 0.0
    m0 = m1 = m2 = 0.0
    f0s = f1s = f2s = 0.0
    Q0 = Q1 = Q2 = 0.0
    st = STATUS_OK
    vi = via[i]
    kn = knots[i]
    ns = z[Z_NSEG]
    method = int(task[_T_METHOD])
    n_int = int(task[_T_NINT])
    # perturbations of the servo loop (all off by default)
    has_noise = noise.shape[1] > 0
    sp, sv, sa = x[X_SIGP], x[X_SIGV], x[X_SIGA]
    alpha = x[X_FALPHA]
    lag = x[X_LAG]
    lag_c = 1.0 - math.exp(-dt / lag) if lag > 0.0 else 1.0
    md, ad = z[Z_MDELAY], z[Z_ADELAY]
    hm, hc = hist_meas.shape[1], hist_cmd.shape[1]
    head = z[Z_HEAD]
    for _k in range(n_sub):
        r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2 = _reference3(vi, kn, ns, ti)
        er0, er1, er2 = r0 - d0, r1 - d1, r2 - d2
        e0s += er0 * er0
        e1s += er1 * er1
        e2s += er2 * er2
        m0 = max(m0, abs(er0))
        m1 = max(m1, abs(er1))
        m2 = max(m2, abs(er2))
        # what the controller measures: noise, low-pass filter, delay
        y0, y1, y2, w0, w1, w2 = d0, d1, d2, v0, v1, v2
        if has_noise:
            nz = noise[i, _k]
            y0 += sp * nz[0]
            y1 += sp * nz[1]
            y2 += sp * nz[2]
            w0 += sv * nz[3]
            w1 += sv * nz[4]
            w2 += sv * nz[5]
        if alpha > 0.0:
            f = x[X_FILT:X_FILT + 6]
            f[0] += alpha * (y0 - f[0])
            f[1] += alpha * (y1 - f[1])
            f[2] += alpha * (y2 - f[2])
            f[3] += alpha * (w0 - f[3])
            f[4] += alpha * (w1 - f[4])
            f[5] += alpha * (w2 - f[5])
            y0, y1, y2, w0, w1, w2 = f[0], f[1], f[2], f[3], f[4], f[5]
        head += 1
        if md > 0:
            hrow = hist_meas[i, head % hm]
            hrow[0], hrow[1], hrow[2], hrow[3], hrow[4], hrow[5] = y0, y1, y2, w0, w1, w2
            old = hist_meas[i, (head - md) % hm]
            y0, y1, y2, w0, w1, w2 = old[0], old[1], old[2], old[3], old[4], old[5]
        ok, B0, B1, B2 = _baseline(ctrl, gains, fz_in, fz_out, mp, y0, y1, y2, w0, w1, w2, r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2)
        if not ok:
            st = STATUS_DIVERGED
            break
        c0, c1, c2 = B0 + u0, B1 + u1, B2 + u2
        if ad > 0:  # the command reaches the actuator ad plant steps later
            crow = hist_cmd[i, head % hc]
            crow[0], crow[1], crow[2] = c0, c1, c2
            old = hist_cmd[i, (head - ad) % hc]
            c0, c1, c2 = old[0], old[1], old[2]
        if has_noise:
            c0 += sa * nz[6]
            c1 += sa * nz[7]
            c2 += sa * nz[8]
        if lag > 0.0:  # first-order actuator response, exact for a command held over the step
            qa = x[X_QACT:X_QACT + 3]
            qa[0] += lag_c * (c0 - qa[0])
            qa[1] += lag_c * (c1 - qa[1])
            qa[2] += lag_c * (c2 - qa[2])
            c0, c1, c2 = qa[0], qa[1], qa[2]
        Q0 = _clip(c0, fmax)
        Q1 = _clip(c1, fmax)
        Q2 = _clip(c2, fmax)
        f0s += Q0 * Q0
        f1s += Q1 * Q1
        f2s += Q2 * Q2
        ok, nd0, nd1, nd2, nv0, nv1, nv2, elev = _integrate(
            p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz, dt, method, n_int)
        if not ok:
            st = STATUS_DIVERGED
            break
        d0, d1, d2, v0, v1, v2 = nd0, nd1, nd2, nv0, nv1, nv2
        ti += dt
        if d0 < lo or d1 < lo or d2 < lo or d0 > hi or d1 > hi or d2 > hi:
            st = STATUS_JOINT_LIMIT
            break
        if elev < min_elev:
            st = STATUS_SINGULAR
            break
    x[X_D], x[X_D + 1], x[X_D + 2] = d0, d1, d2
    x[X_V], x[X_V + 1], x[X_V + 2] = v0, v1, v2
    x[X_T] = ti
    z[Z_STATUS] = st
    z[Z_HEAD] = head
    x[X_SQE], x[X_SQE + 1], x[X_SQE + 2] = e0s, e1s, e2s
    x[X_MAXE], x[X_MAXE + 1], x[X_MAXE + 2] = m0, m1, m2
    x[X_SQF], x[X_SQF + 1], x[X_SQF + 2] = f0s, f1s, f2s
    x[X_APPL], x[X_APPL + 1], x[X_APPL + 2] = Q0, Q1, Q2
    # the baseline's command at the new state and time (for the observation)
    r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2 = _reference3(vi, kn, ns, ti)
    ok, B0, B1, B2 = _baseline(ctrl, gains, fz_in, fz_out, mp, d0, d1, d2, v0, v1, v2, r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2)
    x[X_BASE], x[X_BASE + 1], x[X_BASE + 2] = B0, B1, B2
    x[X_ERR], x[X_ERR + 1], x[X_ERR + 2] = r0 - d0, r1 - d1, r2 - d2
    # ---- the agent's side of the step: reward, episode end, observation (see envs/core.py)
    es, act_cost, max_cost, clip = task[_T_ERR], task[_T_ACT], task[_T_MAXC], task[_T_CLIP]
    n = z[Z_STEPS] + 1
    z[Z_STEPS] = n
    cost = (e0s + e1s + e2s) / (3.0 * n_sub) / (es * es)
    if cost > max_cost:
        cost = max_cost
    a0, a1, a2 = x[X_ACT], x[X_ACT + 1], x[X_ACT + 2]
    rew = -cost - act_cost * (a0 * a0 + a1 * a1 + a2 * a2) / 3.0
    te = st != STATUS_OK
    if te:
        rew -= task[_T_PEN]
    x[X_REW] = rew
    z[Z_TERM] = 1 if te else 0
    z[Z_TRUNC] = 1 if (n >= z[Z_MAXSTEPS] and not te) else 0
    ps, vs, acs, fs = task[_T_POS], task[_T_VEL], task[_T_ACC], task[_T_FORCE]
    o = obs[i]
    o[0] = _clip(d0 / ps, clip)
    o[1] = _clip(d1 / ps, clip)
    o[2] = _clip(d2 / ps, clip)
    o[3] = _clip(v0 / vs, clip)
    o[4] = _clip(v1 / vs, clip)
    o[5] = _clip(v2 / vs, clip)
    o[6] = _clip(r0 / ps, clip)
    o[7] = _clip(r1 / ps, clip)
    o[8] = _clip(r2 / ps, clip)
    o[9] = _clip(rv0 / vs, clip)
    o[10] = _clip(rv1 / vs, clip)
    o[11] = _clip(rv2 / vs, clip)
    o[12] = _clip(ra0 / acs, clip)
    o[13] = _clip(ra1 / acs, clip)
    o[14] = _clip(ra2 / acs, clip)
    o[15] = _clip((r0 - d0) / es, clip)
    o[16] = _clip((r1 - d1) / es, clip)
    o[17] = _clip((r2 - d2) / es, clip)
    o[18] = _clip(B0 / fs, clip)
    o[19] = _clip(B1 / fs, clip)
    o[20] = _clip(B2 / fs, clip)
    ph = ti / x[X_DUR]
    o[21] = 0.0 if ph < 0.0 else (1.0 if ph > 1.0 else ph)


@nb.njit(cache=True, nogil=True, parallel=True, error_model="numpy")
def _servo_parallel(X, Z, plant, model, ctrl, gains, fz_in, fz_out, via, knots, task, obs, dt, n_sub, min_elev,
                    noise, hist_meas, hist_cmd):
    for i in nb.prange(X.shape[0]):
        if Z[i, Z_ACTIVE] != 0:
            _servo_one(i, X, Z, plant, model, ctrl, gains, fz_in, fz_out, via, knots, task, obs, dt, n_sub, min_elev,
                       noise, hist_meas, hist_cmd)


def servo_steps(X, Z, plant, model, ctrl, gains, fz_in, fz_out, via, knots, task, obs, dt, n_sub, min_elev,
                noise, hist_meas, hist_cmd) -> None:
    """Advance a batch of ``N`` robots by ``n_sub`` plant steps (and one agent step) in place.

    The batch lives in two packed arrays so that a call costs few argument
    conversions (this matters for small N):

    * ``X`` float64 (N, NX), columns ``X_*``: carriage positions ``d`` (m) and
      velocities (m/s), time (s), residual force (N, held over the call), external
      platform force (N), the agent's normalised action (for its cost); written:
      sums over the plant steps of the squared tracking error (m^2), max |error|
      (m), sum of squared applied force (N^2), the baseline's force at the final
      state (N), the last applied (saturated) force (N), the reward, the tracking
      error at the final state (m); read: the trajectory duration (s, for the phase).
    * ``Z`` int64 (N, NZ), columns ``Z_*``: status (written, ``STATUS_*``), agent
      steps taken (incremented), episode length, number of segments, active flag
      (read), terminated and truncated flags (written).

    Args:
        plant, model: packed plant and controller-model parameters (N, N_PARAMS).
        ctrl, gains, fz_in, fz_out: the built-in baseline (see :func:`pack_controller`).
        via: joint via points (N, K, 3), m; knots: their times (N, K), s.
        task: reward/observation scales and integrator (:func:`pack_task`).
        obs: out (N, 22) float32 observation (layout in ``envs/core.py``).
        dt: plant step, s; n_sub: plant steps per call.
        min_elev: singularity threshold on the smallest leg elevation.
        noise: standard normal draws (N, n_sub, 9) for the measured position,
            velocity and the actuator force, scaled by ``X_SIG*``; shape (N, 0, 9)
            when the loop is noise-free.
        hist_meas: (N, H, 6) ring buffer of measurements for a measurement delay of
            ``Z_MDELAY < H`` plant steps; hist_cmd: (N, H', 3) the same for commands.

    The servo loop at each plant step: the controller measures the state (plus
    noise, through the optional first-order low-pass filter
    ``y += alpha (y_meas - y)``, ``Z_MDELAY`` steps late), its command plus the
    residual reaches the actuator ``Z_ADELAY`` steps late, plus actuator noise,
    through the optional first-order lag ``tau`` (``X_LAG``), saturated.
    """
    # the prange build serves every batch size: it is faster than a serial build even on one thread
    _servo_parallel(X, Z, plant, model, ctrl, gains, fz_in, fz_out, via, knots, task, obs, dt, n_sub, min_elev,
       noise, hist_meas, hist_cmd)
