"""The compiled plant of the servo loop: forward kinematics, dynamics, integrators, on blocks of robots.

Part of :mod:`pdr_gym.servo` (which re-exports every name defined here). The equations of
:mod:`pdr_gym.kinematics` and :mod:`pdr_gym.dynamics` written once more as branch-free loops over
the lanes of a block's scratch array ``W`` (rows :data:`pdr_gym.servo_layout.W_LAYOUT`, one
column per robot), compiled with numba: the one compiled forward kinematics (:func:`platform_s`,
also used by :func:`pdr_gym.trajectory._admissible_compiled`), the plant's acceleration
(:func:`_accel_blk`), the controller model's inverse dynamics (:func:`_invdyn_blk`), the leg
elevation (:func:`_elevation_blk`) and the integrators (:func:`_rk4_blk`, :func:`_euler_blk`, :func:`_const_accel_blk`).

Every compiled function of the servo modules is made by :func:`cached_njit` (here ``_jit`` and
``_inline``): numba's on-disk cache (``cache=True``), keyed also on the servo modules' sources,
so that an edit of any of them recompiles every kernel (see :class:`_ServoCache`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

from pdr_gym import _compile_notice  # noqa: F401  (says so on stderr when the kernels compile: a cold cache)
from pdr_gym import kernel_cache
from pdr_gym.servo_layout import (
    _B, _FC, _G, _L, _LOFF, _MC, _MP, _RHO, _VEPS, BLOCK, W_BOK, W_EL, W_FR, W_IA, W_IV, W_KA, W_KS, W_LEG, W_MP, W_ND,
    W_NV, W_OK, W_P, W_QC, W_SD, W_SV, W_Y, W_B, W_F,
)

# --------------------------------------------------------------------- compiled code
#: The digest of the files whose contents the kernels' compiled code depends on (:data:`pdr_gym.kernel_cache.SOURCES`:
#: the servo modules and the units), part of every cache entry's key.
_SOURCES_DIGEST = kernel_cache.sources_digest()


class _ServoCache(FunctionCache):
    """numba's on-disk cache of one function (what ``cache=True`` installs), keyed also on the servo sources.

    numba makes a function's cache stale when the function's own file changes, not when a global or a
    function it takes from another file does (a documented limitation of ``cache=True``). The kernels read
    the layout constants of :mod:`pdr_gym.servo_layout` and call each other across the servo modules, so
    each entry's key also holds the digest of all of them: an edit of any servo module recompiles every
    kernel, as when they were one file, and a cache entry never outlives the constants it was compiled with
    (:data:`pdr_gym.kernel_cache.SOURCES`).

    The compiled code shipped in the package (:mod:`pdr_gym.kernel_cache`, built with the wheel for portable CPU
    targets) comes first where this host can run it, then numba's cache of what was compiled here: a fresh installation
    starts without compiling, and every process of an installation runs the same code.
    """

    def _index_key(self, sig: Any, codegen: Any) -> tuple[Any, ...]:
        return (*super()._index_key(sig, codegen), _SOURCES_DIGEST)

    def _load_overload(self, sig: Any, target_context: Any) -> Any:
        data = kernel_cache.load(self, sig, target_context) if self._enabled else None
        return super()._load_overload(sig, target_context) if data is None else data

    def _save_overload(self, sig: Any, data: Any) -> None:
        super()._save_overload(sig, data)
        kernel_cache.save(self, sig, data)


def cached_njit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(cache=True, **options)``, with the cache keyed also on the servo modules (:class:`_ServoCache`)."""
    def decorate(func: Callable[..., Any]) -> Any:
        disp = nb.njit(cache=False, **options)(func)
        if isinstance(disp, Dispatcher):  # not with NUMBA_DISABLE_JIT (then the Python function itself)
            # what cache=True does (Dispatcher.enable_caching), with our key; numba's annotations omit the attribute
            disp._cache = _ServoCache(disp.py_func)  # type: ignore[attr-defined]
            kernel_cache.register(disp)
        return disp
    return decorate


_FM = {"contract", "nsz", "arcp"}  # FMA contraction, reciprocals; no assumptions about NaN/inf
#: The compiled stages and entry points: arrays in, no array made. Compiled without numba's runtime (NRT), so without
#: reference counting: with it, a view of a robot's row (``x = X[i]``, in the lane loops of :func:`_gather` and
#: :func:`_finish`) and a call passing an array incremented and decremented the array's reference count, an atomic
#: ``lock`` instruction on a counter the threads of a parallel step share (one array's); the code of one block's
#: step held 14 increments and 39 decrements, each stage's up to 6 and 26. The same arithmetic: the envs return the
#: same results to the bit as with it (``benchmarks/bench_ab.py --identical`` against the commit before), and
#: ``tests/test_servo.py`` checks that the compiled code holds no reference counting (``_nrt`` is numba's own, if
#: underscored, option: were it ignored, that test fails). A function that makes an array takes :data:`_jit_nrt`.
_jit = cached_njit(fastmath=_FM, nogil=True, error_model="numpy", _nrt=False)
#: :data:`_jit` with numba's runtime, for the compiled functions that make arrays (the single-robot test helpers).
_jit_nrt = cached_njit(fastmath=_FM, nogil=True, error_model="numpy")
_inline = cached_njit(fastmath=_FM, nogil=True, error_model="numpy", inline="always")

# cos, sin of the joints' angles beta_i = (i - 1) 2 pi / 3 (pdr_gym.params)
_COS = np.cos(np.arange(3) * 2.0 * np.pi / 3.0)
_SIN = np.sin(np.arange(3) * 2.0 * np.pi / 3.0)
_C0, _C1, _C2 = float(_COS[0]), float(_COS[1]), float(_COS[2])
_S0, _S1, _S2 = float(_SIN[0]), float(_SIN[1]), float(_SIN[2])


@_inline
def platform_s(rho, Lk, loff, d0, d1, d2):
    """Forward kinematics of one robot (eqs 8-14): ``ok``, the platform centre ``P`` and the link-sphere centres.

    The line of the two radical planes, ``P = P0 + t n`` with ``n = (S_2 - S_1) x
    (S_3 - S_1)``, meets the first sphere at the lower root (platform below the
    carriages); ``ok`` is False when the legs cannot close. Returns ``ok, Px, Py, Pz``
    and the centres ``S_i = (c_ix, c_iy, z_i)``. Branch-free, inlined. The one compiled
    forward kinematics: the kernel's pose (:func:`_legs_s`: the acceleration, the pose check) and the random
    trajectories' acceptance test (:func:`pdr_gym.trajectory._admissible_compiled`) use it.
    """
    c0x, c0y = rho * _C0, rho * _S0
    c1x, c1y = rho * _C1, rho * _S1
    c2x, c2y = rho * _C2, rho * _S2
    z0 = loff + d0
    z1 = loff + d1
    z2 = loff + d2
    a2x, a2y, a2z = c1x - c0x, c1y - c0y, z1 - z0
    a3x, a3y, a3z = c2x - c0x, c2y - c0y, z2 - z0
    b2 = 0.5 * (z1 * z1 - z0 * z0)
    b3 = 0.5 * (z2 * z2 - z0 * z0)
    nx = a2y * a3z - a2z * a3y
    ny = a2z * a3x - a2x * a3z
    nz = a2x * a3y - a2y * a3x
    nn = nx * nx + ny * ny + nz * nz
    inv_nn = 1.0 / nn
    P0x = (b2 * (a3y * nz - a3z * ny) + b3 * (ny * a2z - nz * a2y)) * inv_nn
    P0y = (b2 * (a3z * nx - a3x * nz) + b3 * (nz * a2x - nx * a2z)) * inv_nn
    P0z = (b2 * (a3x * ny - a3y * nx) + b3 * (nx * a2y - ny * a2x)) * inv_nn
    ex, ey, ez = P0x - c0x, P0y - c0y, P0z - z0
    ne = nx * ex + ny * ey + nz * ez
    disc = ne * ne - nn * (ex * ex + ey * ey + ez * ez - Lk * Lk)
    ok = disc > 0.0
    disc = disc if ok else 0.0
    sg = 1.0 if nz > 0.0 else -1.0
    t = (-ne - sg * math.sqrt(disc)) * inv_nn
    return ok, P0x + t * nx, P0y + t * ny, P0z + t * nz, c0x, c0y, c1x, c1y, c2x, c2y, z0, z1, z2


@_inline
def _legs_s(rho, Lk, loff, d0, d1, d2):
    """Forward kinematics of one robot (:func:`platform_s`): ``ok`` and the leg vectors ``u_i = P - S_i`` (m)."""
    ok, Px, Py, Pz, c0x, c0y, c1x, c1y, c2x, c2y, z0, z1, z2 = platform_s(rho, Lk, loff, d0, d1, d2)
    return ok, Px - c0x, Py - c0y, Pz - z0, Px - c1x, Py - c1y, Pz - z1, Px - c2x, Py - c2y, Pz - z2


@_inline
def _pose_of_legs(u0x, u0y, u0z, u1x, u1y, u1z, u2x, u2y, u2z):
    """``Jp^{-1}`` (9, column-wise) and the legs' z-components of the leg vectors ``u_i`` (rows of ``Jp``).

    The columns of ``Jp^{-1}`` are the cross products ``u_1 x u_2``, ``u_2 x u_0``, ``u_0 x u_1`` over ``det Jp``.
    """
    k0x = u1y * u2z - u1z * u2y
    k0y = u1z * u2x - u1x * u2z
    k0z = u1x * u2y - u1y * u2x
    k1x = u2y * u0z - u2z * u0y
    k1y = u2z * u0x - u2x * u0z
    k1z = u2x * u0y - u2y * u0x
    k2x = u0y * u1z - u0z * u1y
    k2y = u0z * u1x - u0x * u1z
    k2z = u0x * u1y - u0y * u1x
    inv = 1.0 / (u0x * k0x + u0y * k0y + u0z * k0z)
    return (k0x * inv, k0y * inv, k0z * inv, k1x * inv, k1y * inv, k1z * inv, k2x * inv, k2y * inv, k2z * inv,
            u0z, u1z, u2z)


@_inline
def _pose_s(rho, Lk, loff, d0, d1, d2):
    """Forward kinematics of one robot (:func:`platform_s`): ``ok``, ``Jp^{-1}`` (9, column-wise), leg z-components
    (:func:`_legs_s`, :func:`_pose_of_legs`). Branch-free, inlined into the lane loops.
    """
    ok, u0x, u0y, u0z, u1x, u1y, u1z, u2x, u2y, u2z = _legs_s(rho, Lk, loff, d0, d1, d2)
    k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z = _pose_of_legs(u0x, u0y, u0z, u1x, u1y, u1z, u2x, u2y, u2z)
    return ok, k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z


@_inline
def _jacobian_of_pose(k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z, v0, v1, v2):
    """The Jacobian ``J = Jp^{-1} diag(uz)`` (9, column-wise: P_dot = J d_dot, eq 21 corrected) and ``Jp^{-1} w`` of
    a pose (:func:`_pose_of_legs`) at the joint velocities ``v``.

    ``w_i = |P_dot - d_dot_i e_z|^2`` are the velocity terms of the differentiated
    constraints, so ``P_ddot = J d_ddot - Jp^{-1} w``.
    """
    J0, J1, J2 = k0x * u0z, k0y * u0z, k0z * u0z
    J3, J4, J5 = k1x * u1z, k1y * u1z, k1z * u1z
    J6, J7, J8 = k2x * u2z, k2y * u2z, k2z * u2z
    Pdx = J0 * v0 + J3 * v1 + J6 * v2
    Pdy = J1 * v0 + J4 * v1 + J7 * v2
    Pdz = J2 * v0 + J5 * v1 + J8 * v2
    s = Pdx * Pdx + Pdy * Pdy + Pdz * Pdz
    w0 = s - 2.0 * Pdz * v0 + v0 * v0
    w1 = s - 2.0 * Pdz * v1 + v1 * v1
    w2 = s - 2.0 * Pdz * v2 + v2 * v2
    return (J0, J1, J2, J3, J4, J5, J6, J7, J8, k0x * w0 + k1x * w1 + k2x * w2, k0y * w0 + k1y * w1 + k2y * w2,
            k0z * w0 + k1z * w1 + k2z * w2)


@_inline
def _jacobian_s(rho, Lk, loff, d0, d1, d2, v0, v1, v2):
    """``ok``, the Jacobian ``J`` (9, column-wise) and ``Jp^{-1} w`` at the joint positions ``d`` and velocities ``v``
    (:func:`_pose_s`, :func:`_jacobian_of_pose`)."""
    ok, k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z = _pose_s(rho, Lk, loff, d0, d1, d2)
    J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2 = _jacobian_of_pose(k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z,
                                                                        u0z, u1z, u2z, v0, v1, v2)
    return ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2


@_inline
def _accel_lane(W, j, ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2, v0, v1, v2):
    """Lane j's acceleration into W_KA from its Jacobian and ``Jp^{-1} w`` (:func:`_jacobian_of_pose`): the
    right-hand side and the 3x3 solve of :func:`_accel_blk`; ANDs ``ok`` into W_OK."""
    P = W_P
    dst = W_KA
    m, M, g, b = W[(P + _MC) * BLOCK + j], W[(P + _MP) * BLOCK + j], W[(P + _G) * BLOCK + j], W[(P + _B) * BLOCK + j]
    xx, xy, xz = -jw0, -jw1, g - jw2
    Fx, Fy, Fz = W[(W_F) * BLOCK + j], W[(W_F + 1) * BLOCK + j], W[(W_F + 2) * BLOCK + j]
    r0 = W[(W_QC) * BLOCK + j] - b * v0 + W[(W_FR) * BLOCK + j] - m * g - M * (J0 * xx + J1 * xy + J2 * xz) + (J0 * Fx + J1 * Fy + J2 * Fz)
    r1 = W[(W_QC + 1) * BLOCK + j] - b * v1 + W[(W_FR + 1) * BLOCK + j] - m * g - M * (J3 * xx + J4 * xy + J5 * xz) + (J3 * Fx + J4 * Fy + J5 * Fz)
    r2 = W[(W_QC + 2) * BLOCK + j] - b * v2 + W[(W_FR + 2) * BLOCK + j] - m * g - M * (J6 * xx + J7 * xy + J8 * xz) + (J6 * Fx + J7 * Fy + J8 * Fz)
    A00 = m + M * (J0 * J0 + J1 * J1 + J2 * J2)
    A11 = m + M * (J3 * J3 + J4 * J4 + J5 * J5)
    A22 = m + M * (J6 * J6 + J7 * J7 + J8 * J8)
    A01 = M * (J0 * J3 + J1 * J4 + J2 * J5)
    A02 = M * (J0 * J6 + J1 * J7 + J2 * J8)
    A12 = M * (J3 * J6 + J4 * J7 + J5 * J8)
    c00 = A11 * A22 - A12 * A12
    c01 = A02 * A12 - A01 * A22
    c02 = A01 * A12 - A02 * A11
    c11 = A00 * A22 - A02 * A02
    c12 = A01 * A02 - A00 * A12
    c22 = A00 * A11 - A01 * A01
    inv = 1.0 / (A00 * c00 + A01 * c01 + A02 * c02)
    W[(dst) * BLOCK + j] = (c00 * r0 + c01 * r1 + c02 * r2) * inv
    W[(dst + 1) * BLOCK + j] = (c01 * r0 + c11 * r1 + c12 * r2) * inv
    W[(dst + 2) * BLOCK + j] = (c02 * r0 + c12 * r1 + c22 * r2) * inv
    W[(W_OK) * BLOCK + j] *= 1.0 if ok else 0.0  # W_OK is 1 or 0: an AND (not a select over its own row)


@_jit
def _accel_blk(W, n, coulomb, posed):
    """Plant acceleration (m/s^2) of every lane at the stage state (W_SD, W_SV) for the command W_QC into W_KA.

    ANDs the lanes' validity into W_OK. All rows are compile-time constants, so
    LLVM proves the lanes independent and vectorises the loop.

    The reduced joint-space form of the Lagrange equations (multipliers
    eliminated; :func:`pdr_gym.dynamics.forward_dynamics`):
    ``(m I + M J^T J) a = Q + f - m g - M J^T (g e_z - Jp^{-1} w) + J^T F`` with
    ``J = Jp^{-1} diag(uz)`` (eq 21 corrected) and ``w_i = |P_dot - d_dot_i e_z|^2``.
    The forward kinematics (eqs 8-14) intersect the line of the two radical planes
    with the first sphere; a lane whose legs cannot close gets ``W_OK = 0``.

    ``posed``: the stage state is the state the last pose check passed (:func:`_elevation_blk`), whose leg vectors
    W_LEG hold its forward kinematics, so the lanes take them instead of intersecting the spheres again (about half
    an acceleration's cost: its square root and one of its three divisions; 8.7 against 18.1 ns a robot,
    ``benchmarks/bench_stages.py``). The same values to the bit: the leg vectors are
    the same expressions of the same state (:func:`_legs_s`), compiled alike in both loops. The lanes it serves passed
    that check, so their legs close (``ok``).
    """
    P = W_P
    sd, sv = W_SD, W_SV
    if coulomb:
        for j in range(n):
            fc, veps = W[(P + _FC) * BLOCK + j], W[(P + _VEPS) * BLOCK + j]
            W[(W_FR) * BLOCK + j] = -fc * math.tanh(W[(sv) * BLOCK + j] / veps)
            W[(W_FR + 1) * BLOCK + j] = -fc * math.tanh(W[(sv + 1) * BLOCK + j] / veps)
            W[(W_FR + 2) * BLOCK + j] = -fc * math.tanh(W[(sv + 2) * BLOCK + j] / veps)
    if posed:  # two loops, not a branch in one: LLVM would compute both sides of a branch and select
        for j in range(n):
            v0, v1, v2 = W[(sv) * BLOCK + j], W[(sv + 1) * BLOCK + j], W[(sv + 2) * BLOCK + j]
            k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z = _pose_of_legs(
                W[(W_LEG) * BLOCK + j], W[(W_LEG + 1) * BLOCK + j], W[(W_LEG + 2) * BLOCK + j],
                W[(W_LEG + 3) * BLOCK + j], W[(W_LEG + 4) * BLOCK + j], W[(W_LEG + 5) * BLOCK + j],
                W[(W_LEG + 6) * BLOCK + j], W[(W_LEG + 7) * BLOCK + j], W[(W_LEG + 8) * BLOCK + j])
            J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2 = _jacobian_of_pose(
                k0x, k0y, k0z, k1x, k1y, k1z, k2x, k2y, k2z, u0z, u1z, u2z, v0, v1, v2)
            _accel_lane(W, j, True, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2, v0, v1, v2)
        return
    for j in range(n):
        rho, Lk, loff = W[(P + _RHO) * BLOCK + j], W[(P + _L) * BLOCK + j], W[(P + _LOFF) * BLOCK + j]
        d0, d1, d2 = W[(sd) * BLOCK + j], W[(sd + 1) * BLOCK + j], W[(sd + 2) * BLOCK + j]
        v0, v1, v2 = W[(sv) * BLOCK + j], W[(sv + 1) * BLOCK + j], W[(sv + 2) * BLOCK + j]
        ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2 = _jacobian_s(rho, Lk, loff, d0, d1, d2, v0, v1, v2)
        _accel_lane(W, j, ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2, v0, v1, v2)


@_jit
def _invdyn_blk(W, n):
    """Rigid-body joint forces Q (N) of the controller's model (W_MP) at (W_Y, W_IV) for accelerations W_IA.

    ``Q_i = m (a_i + g) + M J_i^T (J a - Jp^{-1} w + g e_z)`` (no friction).
    Writes W_B and W_BOK.
    """
    pr, sd, sv, sa, dst = W_MP, W_Y, W_IV, W_IA, W_B
    for j in range(n):
        rho, Lk, loff = W[(pr + _RHO) * BLOCK + j], W[(pr + _L) * BLOCK + j], W[(pr + _LOFF) * BLOCK + j]
        m, M, g = W[(pr + _MC) * BLOCK + j], W[(pr + _MP) * BLOCK + j], W[(pr + _G) * BLOCK + j]
        d0, d1, d2 = W[(sd) * BLOCK + j], W[(sd + 1) * BLOCK + j], W[(sd + 2) * BLOCK + j]
        v0, v1, v2 = W[(sv) * BLOCK + j], W[(sv + 1) * BLOCK + j], W[(sv + 2) * BLOCK + j]
        a0, a1, a2 = W[(sa) * BLOCK + j], W[(sa + 1) * BLOCK + j], W[(sa + 2) * BLOCK + j]
        ok, J0, J1, J2, J3, J4, J5, J6, J7, J8, jw0, jw1, jw2 = _jacobian_s(rho, Lk, loff, d0, d1, d2, v0, v1, v2)
        yx = J0 * a0 + J3 * a1 + J6 * a2 - jw0
        yy = J1 * a0 + J4 * a1 + J7 * a2 - jw1
        yz = J2 * a0 + J5 * a1 + J8 * a2 - jw2 + g
        W[(dst) * BLOCK + j] = m * (a0 + g) + M * (J0 * yx + J1 * yy + J2 * yz)
        W[(dst + 1) * BLOCK + j] = m * (a1 + g) + M * (J3 * yx + J4 * yy + J5 * yz)
        W[(dst + 2) * BLOCK + j] = m * (a2 + g) + M * (J6 * yx + J7 * yy + J8 * yz)
        W[(W_BOK) * BLOCK + j] = 1.0 if ok else 0.0


@_jit
def _elevation_blk(W, n):
    """Smallest leg elevation ``-max(uz_i) / L`` (sine of the link angle) at the new state W_ND into W_EL; ANDs W_OK.

    Keeps the pose's leg vectors in W_LEG, which the next plant step's first acceleration takes (``posed``,
    :func:`_accel_blk`). The elevation is the leg vectors' (:func:`_legs_s`); before they were kept it was
    :func:`elevation_s`'s, compiled apart, which differs from it in the last bit in some lanes: W_EL is only compared
    with the smallest elevation (the status), so a result changes only for a robot within 1e-16 of that bound.
    """
    P = W_P
    sd = W_ND
    for j in range(n):
        rho, Lk, loff = W[(P + _RHO) * BLOCK + j], W[(P + _L) * BLOCK + j], W[(P + _LOFF) * BLOCK + j]
        d0, d1, d2 = W[(sd) * BLOCK + j], W[(sd + 1) * BLOCK + j], W[(sd + 2) * BLOCK + j]
        ok, u0x, u0y, u0z, u1x, u1y, u1z, u2x, u2y, u2z = _legs_s(rho, Lk, loff, d0, d1, d2)
        W[(W_LEG) * BLOCK + j], W[(W_LEG + 1) * BLOCK + j], W[(W_LEG + 2) * BLOCK + j] = u0x, u0y, u0z
        W[(W_LEG + 3) * BLOCK + j], W[(W_LEG + 4) * BLOCK + j], W[(W_LEG + 5) * BLOCK + j] = u1x, u1y, u1z
        W[(W_LEG + 6) * BLOCK + j], W[(W_LEG + 7) * BLOCK + j], W[(W_LEG + 8) * BLOCK + j] = u2x, u2y, u2z
        W[(W_EL) * BLOCK + j] = -max(u0z, max(u1z, u2z)) / Lk
        W[(W_OK) * BLOCK + j] *= 1.0 if ok else 0.0  # W_OK is 1 or 0: an AND (not a select over its own row)


@_inline
def _accel_at_state(W, n, coulomb, posed):
    """The first stage of an integrator step: the stage state (W_SD, W_SV) = the state (W_ND, W_NV), its
    acceleration into W_KA (:func:`_accel_blk`; ``posed``: the state is the one the last pose check passed)."""
    for k in range(3):
        for j in range(n):
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j]
    _accel_blk(W, n, coulomb, posed)


@_jit
def _rk4_blk(W, n, dt, coulomb, posed):
    """Classical RK4 of rows (W_ND, W_NV) in place, command W_QC held (m, m/s)."""
    h = 0.5 * dt
    c = dt / 6.0
    _accel_at_state(W, n, coulomb, posed)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            W[(W_KS + k) * BLOCK + j] = a
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] + h * W[(W_NV + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] + h * a
    _accel_blk(W, n, coulomb, False)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            W[(W_KS + 3 + k) * BLOCK + j] = W[(W_KS + k) * BLOCK + j] + a  # k1 + k2
            W[(W_KS + k) * BLOCK + j] += 2.0 * a  # k1 + 2 k2
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] + h * W[(W_SV + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] + h * a
    _accel_blk(W, n, coulomb, False)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            W[(W_KS + 3 + k) * BLOCK + j] += a  # k1 + k2 + k3
            W[(W_KS + k) * BLOCK + j] += 2.0 * a  # k1 + 2 k2 + 2 k3
            W[(W_SD + k) * BLOCK + j] = W[(W_ND + k) * BLOCK + j] + dt * W[(W_SV + k) * BLOCK + j]
            W[(W_SV + k) * BLOCK + j] = W[(W_NV + k) * BLOCK + j] + dt * a
    _accel_blk(W, n, coulomb, False)
    for k in range(3):
        for j in range(n):
            v = W[(W_NV + k) * BLOCK + j]
            # d + dt/6 (v + 2 w + 2 x + y) with w = v + h k1, x = v + h k2, y = v + dt k3
            W[(W_ND + k) * BLOCK + j] += c * (6.0 * v + dt * W[(W_KS + 3 + k) * BLOCK + j])
            W[(W_NV + k) * BLOCK + j] = v + c * (W[(W_KS + k) * BLOCK + j] + W[(W_KA + k) * BLOCK + j])


@_jit
def _euler_blk(W, n, dt, coulomb, posed):
    """Semi-implicit (symplectic) Euler of rows (W_ND, W_NV) in place: v += dt a(d, v); d += dt v."""
    _accel_at_state(W, n, coulomb, posed)
    for k in range(3):
        for j in range(n):
            v = W[(W_NV + k) * BLOCK + j] + dt * W[(W_KA + k) * BLOCK + j]
            W[(W_NV + k) * BLOCK + j] = v
            W[(W_ND + k) * BLOCK + j] += dt * v


@_jit
def _const_accel_blk(W, n, dt, coulomb, posed):
    """The step's first acceleration held (:func:`pdr_gym.dynamics.const_accel_step`) on rows (W_ND, W_NV) in place:
    d += dt v + dt^2 / 2 a(d, v); v += dt a(d, v)."""
    h2 = 0.5 * dt * dt
    _accel_at_state(W, n, coulomb, posed)
    for k in range(3):
        for j in range(n):
            a = W[(W_KA + k) * BLOCK + j]
            v = W[(W_NV + k) * BLOCK + j]
            W[(W_ND + k) * BLOCK + j] += dt * v + h2 * a
            W[(W_NV + k) * BLOCK + j] = v + dt * a

