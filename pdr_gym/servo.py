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
_jit = nb.njit(cache=True, fastmath=False, nogil=True)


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
    P0x = (b2 * q1x + b3 * q2x) / nn
    P0y = (b2 * q1y + b3 * q2y) / nn
    P0z = (b2 * q1z + b3 * q2z) / nn
    ex, ey, ez = P0x - c0x, P0y - c0y, P0z - z0
    ne = nx * ex + ny * ey + nz * ez
    disc = ne * ne - nn * (ex * ex + ey * ey + ez * ez - Lk * Lk)
    if not disc > 0.0:
        return False, 0.0, 0.0, 0.0, (0.0,) * 9, 0.0, 0.0, 0.0
    sg = 1.0 if nz > 0.0 else -1.0
    t = (-ne - sg * math.sqrt(disc)) / nn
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
    """Returns ok, (J columns 9), (Jp^{-1} w)(3), Pdot(3), P(3), elevation."""
    ok, Px, Py, Pz, k, uz0, uz1, uz2 = _pose(p, d0, d1, d2)
    if not ok:
        return False, (0.0,) * 9, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.0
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
    elev = -max(uz0, max(uz1, uz2)) / p[_L]
    return True, J, jw, (Pdx, Pdy, Pdz), (Px, Py, Pz), elev


@_jit
def _friction(p, v):
    f = -p[_B] * v
    if p[_FC] > 0.0:
        f -= p[_FC] * math.tanh(v / p[_VEPS])
    return f


@_jit
def _accel(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz):
    """Plant acceleration with friction (Q already saturated). Returns ok, a0, a1, a2."""
    ok, J, jw, _pd, _P, _e = _dyn_terms(p, d0, d1, d2, v0, v1, v2)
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
    ok, J, jw, _pd, _P, _e = _dyn_terms(p, d0, d1, d2, v0, v1, v2)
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
def _reference(via, knots, nseg, t, j):
    """Quintic rest-to-rest reference of joint j at time t: (pos, vel, acc)."""
    if t <= knots[0]:
        return via[0, j], 0.0, 0.0
    if t >= knots[nseg]:
        return via[nseg, j], 0.0, 0.0
    k = 0
    while k < nseg - 1 and t >= knots[k + 1]:
        k += 1
    T = knots[k + 1] - knots[k]
    s = (t - knots[k]) / T
    q0 = via[k, j]
    dq = via[k + 1, j] - q0
    s2 = s * s
    s3 = s2 * s
    return (
        q0 + dq * (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2),
        dq * (30.0 * s2 - 60.0 * s3 + 30.0 * s3 * s) / T,
        dq * (60.0 * s - 180.0 * s2 + 120.0 * s3) / (T * T),
    )


@_jit
def _clip(x, lim):
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


# --------------------------------------------------------------------- one robot
@_jit
def _servo_one(
    i, d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
    residual, push, dt, n_sub, min_elev, status, sq_err, max_err, sq_force, base_force, applied,
):
    p = plant[i]
    mp = model[i]
    d0, d1, d2 = d[i, 0], d[i, 1], d[i, 2]
    v0, v1, v2 = v[i, 0], v[i, 1], v[i, 2]
    ti = t[i]
    Fx, Fy, Fz = push[i, 0], push[i, 1], push[i, 2]
    fmax = p[_FMAX]
    e0s = e1s = e2s = 0.0
    m0 = m1 = m2 = 0.0
    f0s = f1s = f2s = 0.0
    Q0 = Q1 = Q2 = 0.0
    st = STATUS_OK
    vi = via[i]
    kn = knots[i]
    ns = nseg[i]
    for _k in range(n_sub):
        r0, rv0, ra0 = _reference(vi, kn, ns, ti, 0)
        r1, rv1, ra1 = _reference(vi, kn, ns, ti, 1)
        r2, rv2, ra2 = _reference(vi, kn, ns, ti, 2)
        er0, er1, er2 = r0 - d0, r1 - d1, r2 - d2
        e0s += er0 * er0
        e1s += er1 * er1
        e2s += er2 * er2
        m0 = max(m0, abs(er0))
        m1 = max(m1, abs(er1))
        m2 = max(m2, abs(er2))
        ok, B0, B1, B2 = _baseline(ctrl, gains, fz_in, fz_out, mp, d0, d1, d2, v0, v1, v2, r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2)
        if not ok:
            st = STATUS_DIVERGED
            break
        Q0 = _clip(B0 + residual[i, 0], fmax)
        Q1 = _clip(B1 + residual[i, 1], fmax)
        Q2 = _clip(B2 + residual[i, 2], fmax)
        f0s += Q0 * Q0
        f1s += Q1 * Q1
        f2s += Q2 * Q2
        # RK4, force held over the plant step
        ok1, k1a0, k1a1, k1a2 = _accel(p, d0, d1, d2, v0, v1, v2, Q0, Q1, Q2, Fx, Fy, Fz)
        h = 0.5 * dt
        ok2, k2a0, k2a1, k2a2 = _accel(p, d0 + h * v0, d1 + h * v1, d2 + h * v2,
                                       v0 + h * k1a0, v1 + h * k1a1, v2 + h * k1a2, Q0, Q1, Q2, Fx, Fy, Fz)
        w0, w1, w2 = v0 + h * k1a0, v1 + h * k1a1, v2 + h * k1a2
        ok3, k3a0, k3a1, k3a2 = _accel(p, d0 + h * w0, d1 + h * w1, d2 + h * w2,
                                       v0 + h * k2a0, v1 + h * k2a1, v2 + h * k2a2, Q0, Q1, Q2, Fx, Fy, Fz)
        x0, x1, x2 = v0 + h * k2a0, v1 + h * k2a1, v2 + h * k2a2
        ok4, k4a0, k4a1, k4a2 = _accel(p, d0 + dt * x0, d1 + dt * x1, d2 + dt * x2,
                                       v0 + dt * k3a0, v1 + dt * k3a1, v2 + dt * k3a2, Q0, Q1, Q2, Fx, Fy, Fz)
        y0, y1, y2 = v0 + dt * k3a0, v1 + dt * k3a1, v2 + dt * k3a2
        if not (ok1 and ok2 and ok3 and ok4):
            st = STATUS_DIVERGED
            break
        c = dt / 6.0
        nd0 = d0 + c * (v0 + 2.0 * w0 + 2.0 * x0 + y0)
        nd1 = d1 + c * (v1 + 2.0 * w1 + 2.0 * x1 + y1)
        nd2 = d2 + c * (v2 + 2.0 * w2 + 2.0 * x2 + y2)
        nv0 = v0 + c * (k1a0 + 2.0 * k2a0 + 2.0 * k3a0 + k4a0)
        nv1 = v1 + c * (k1a1 + 2.0 * k2a1 + 2.0 * k3a1 + k4a1)
        nv2 = v2 + c * (k1a2 + 2.0 * k2a2 + 2.0 * k3a2 + k4a2)
        if not (math.isfinite(nd0 + nd1 + nd2 + nv0 + nv1 + nv2)):
            st = STATUS_DIVERGED
            break
        okp, _J, _jw, _pd, _P, elev = _dyn_terms(p, nd0, nd1, nd2, 0.0, 0.0, 0.0)
        if not okp:
            st = STATUS_DIVERGED
            break
        d0, d1, d2, v0, v1, v2 = nd0, nd1, nd2, nv0, nv1, nv2
        ti += dt
        lo, hi = p[_DMIN], p[_DMAX]
        if d0 < lo or d1 < lo or d2 < lo or d0 > hi or d1 > hi or d2 > hi:
            st = STATUS_JOINT_LIMIT
            break
        if elev < min_elev:
            st = STATUS_SINGULAR
            break
    d[i, 0], d[i, 1], d[i, 2] = d0, d1, d2
    v[i, 0], v[i, 1], v[i, 2] = v0, v1, v2
    t[i] = ti
    status[i] = st
    sq_err[i, 0], sq_err[i, 1], sq_err[i, 2] = e0s, e1s, e2s
    max_err[i, 0], max_err[i, 1], max_err[i, 2] = m0, m1, m2
    sq_force[i, 0], sq_force[i, 1], sq_force[i, 2] = f0s, f1s, f2s
    applied[i, 0], applied[i, 1], applied[i, 2] = Q0, Q1, Q2
    # the baseline's command at the new state and time (for the observation)
    r0, rv0, ra0 = _reference(vi, kn, ns, ti, 0)
    r1, rv1, ra1 = _reference(vi, kn, ns, ti, 1)
    r2, rv2, ra2 = _reference(vi, kn, ns, ti, 2)
    ok, B0, B1, B2 = _baseline(ctrl, gains, fz_in, fz_out, mp, d0, d1, d2, v0, v1, v2, r0, r1, r2, rv0, rv1, rv2, ra0, ra1, ra2)
    base_force[i, 0], base_force[i, 1], base_force[i, 2] = B0, B1, B2


@nb.njit(cache=True, nogil=True)
def _servo_serial(d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
                  residual, push, dt, n_sub, min_elev, active, status, sq_err, max_err, sq_force, base_force, applied):
    for i in range(d.shape[0]):
        if active[i]:
            _servo_one(i, d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
                       residual, push, dt, n_sub, min_elev, status, sq_err, max_err, sq_force, base_force, applied)


@nb.njit(cache=True, nogil=True, parallel=True)
def _servo_parallel(d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
                    residual, push, dt, n_sub, min_elev, active, status, sq_err, max_err, sq_force, base_force, applied):
    for i in nb.prange(d.shape[0]):
        if active[i]:
            _servo_one(i, d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
                       residual, push, dt, n_sub, min_elev, status, sq_err, max_err, sq_force, base_force, applied)


#: Batch size from which :func:`servo_steps` uses the multi-threaded kernel.
PARALLEL_THRESHOLD = 256


def servo_steps(
    d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
    residual, push, dt, n_sub, min_elev, active, status, sq_err, max_err, sq_force, base_force, applied,
) -> None:
    """Advance a batch of ``N`` robots by ``n_sub`` plant steps in place.

    Args (all float64 C-contiguous unless stated; N robots):
        d, v: carriage state (N, 3), m and m/s; updated in place.
        t: time of each robot (N,), s; updated in place.
        plant: packed plant parameters (N, N_PARAMS).
        model: packed controller-model parameters (N, N_PARAMS) (PD, computed torque).
        ctrl, gains, fz_in, fz_out: the built-in baseline (see :func:`pack_controller`).
        via: joint via points (N, K, 3), m; knots: their times (N, K), s;
            nseg: number of segments per robot (N,), int64.
        residual: agent residual force (N, 3), N, held over the call.
        push: external platform force (N, 3), N, held over the call.
        dt: plant step, s; n_sub: plant steps per call.
        min_elev: singularity threshold on the smallest leg elevation (dimensionless).
        active: which robots to step (N,), bool.
        status: out (N,) int64: STATUS_* of each stepped robot.
        sq_err: out (N, 3): sum over the plant steps of the squared tracking error, m^2.
        max_err: out (N, 3): largest |tracking error| over the plant steps, m.
        sq_force: out (N, 3): sum of the squared applied force, N^2.
        base_force: out (N, 3): the baseline's command at the final state, N.
        applied: out (N, 3): the applied (saturated) force of the last plant step, N.
    """
    fn = _servo_parallel if d.shape[0] >= PARALLEL_THRESHOLD else _servo_serial
    fn(d, v, t, plant, model, ctrl, gains, fz_in, fz_out, via, knots, nseg,
       residual, push, dt, n_sub, min_elev, active, status, sq_err, max_err, sq_force, base_force, applied)
