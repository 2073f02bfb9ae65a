"""Closed-form kinematics of the prismatic Delta robot (paper section 3), batched, SI units.

All functions accept arrays of shape ``(..., 3)`` (platform position ``P`` in m or
carriage coordinates ``d`` in m) and broadcast over the leading dimensions. The
assembly branch is always the one with the platform hanging **below** the
carriages (``P_z < z_i``), the branch of Table 1.

Notation: ``S_i = (c_i, l + d_i)`` is the centre of leg ``i``'s link sphere,
``c_i = (R - r)(cos beta_i, sin beta_i)`` (eq 4), and the leg vector is
``u_i = P - S_i`` with ``|u_i| = L`` (eq 1). ``J_p`` has rows ``u_i^T`` and
``J_d = diag(P_z - z_i)``, so that ``J_p P_dot = J_d d_dot`` (eqs 20-21, with the
printed eq 21's ``x_i`` in the ``P_y`` and ``P_z`` columns corrected to ``y_i``
and ``z_i``) and ``J = J_p^{-1} J_d`` (eqs 22-23).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pdr_gym.errors import UnreachablePoseError
from pdr_gym.params import RobotParams

__all__ = [
    "BETA",
    "column_xy",
    "inverse_kinematics",
    "forward_kinematics",
    "forward_kinematics_unchecked",
    "jacobian",
    "leg_vectors",
    "inv3",
    "is_reachable",
    "min_leg_elevation",
]

#: Angles of the three carriage columns, ``beta_i = (i - 1) 2 pi / 3`` (rad).
BETA = np.arange(3) * 2.0 * np.pi / 3.0
_COS = np.cos(BETA)
_SIN = np.sin(BETA)

Array = NDArray[np.float64]


_COS_SIN = np.stack([_COS, _SIN], axis=-1)  # (3, 2): the unit directions of the columns


def column_xy(params: RobotParams) -> Array:
    """Horizontal positions ``c_i`` of the link-sphere centres, shape (3, 2), m (eq 4)."""
    return params.rho * _COS_SIN


def _as_points(x: ArrayLike, name: str) -> Array:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got shape {a.shape}")
    return a


def _horizontal_sq(P: Array, params: RobotParams) -> Array:
    """``|P_xy - c_i|^2`` for each leg, shape (..., 3), m^2."""
    c = column_xy(params)
    dx = P[..., None, 0] - c[:, 0]
    dy = P[..., None, 1] - c[:, 1]
    return dx * dx + dy * dy


def _first_bad(values: Array, bad: NDArray[np.bool_], name: str) -> str:
    """Describe the first offending entry of a batch: ``bad`` has the leading shape of ``values``."""
    idx = tuple(int(i) for i in np.argwhere(bad)[0]) if bad.ndim else ()
    where = f" at batch index {idx}" if idx else ""
    n_bad = int(np.count_nonzero(bad))
    return f"{name}={np.array2string(values[idx], precision=5)} m{where} ({n_bad} of {bad.size} bad)"


def inverse_kinematics(P: ArrayLike, params: RobotParams | None = None) -> Array:
    """Carriage coordinates ``d`` (m) that place the platform centre at ``P`` (m), eqs (15)-(18).

    ``d_i = P_z - l + sqrt(L^2 - |P_xy - c_i|^2)``: the root of eq (15) with the
    platform below carriage ``i``.

    Args:
        P: platform centre positions, shape ``(..., 3)``, m.
        params: robot parameters (default: the paper's robot).

    Returns:
        ``d``, shape ``(..., 3)``, m.

    Raises:
        UnreachablePoseError: if any leg cannot reach ``P`` (``|P_xy - c_i| >= L``)
            or ``P`` is not finite. Use :func:`is_reachable` for a mask instead.
    """
    params = params or RobotParams()
    P = _as_points(P, "P")
    s = params.L**2 - _horizontal_sq(P, params)
    bad = ~(s > 0.0)  # also catches NaN
    if np.any(bad):
        raise UnreachablePoseError(
            "inverse_kinematics: platform position out of reach: "
            + _first_bad(P, np.any(bad, axis=-1), "P")
            + f"; every leg needs |P_xy - c_i| < L = {params.L:.6g} m, "
            + f"the legs' columns are at radius R - r = {params.rho:.6g} m"
        )
    return P[..., 2:3] - params.l + np.sqrt(s)


def is_reachable(P: ArrayLike, params: RobotParams | None = None, min_elevation: float = 0.0) -> NDArray[np.bool_]:
    """Mask of platform positions that every leg reaches with elevation above ``min_elevation``.

    The elevation of leg ``i`` is ``(z_i - P_z) / L``, the sine of the link's angle
    below the horizontal; 0 is a horizontal (singular) link. Shape ``(...)``.
    Joint travel limits are not checked here.
    """
    params = params or RobotParams()
    P = _as_points(P, "P")
    s = params.L**2 - _horizontal_sq(P, params)
    with np.errstate(invalid="ignore"):
        elev = np.sqrt(np.maximum(s, 0.0)) / params.L
    return np.all((s > 0.0) & (elev > min_elevation), axis=-1)


def forward_kinematics(d: ArrayLike, params: RobotParams | None = None) -> Array:
    """Platform centre ``P`` (m) for carriage coordinates ``d`` (m), eqs (8)-(14).

    Subtracting the sphere equations pairwise (eqs 8-9) gives two planes whose
    intersection is the line ``P = P0 + t n`` with ``n = (S_2 - S_1) x (S_3 - S_1)``;
    ``n`` never vanishes because the three columns are not collinear, so unlike the
    paper's elimination (which divides by ``x2 - x1`` and ``y3 - y1``) nothing here
    divides by a quantity that a valid pose can make zero. Substituting the line
    into sphere 1 gives the quadratic of eq (14) in ``t``; the lower root is the
    branch with the platform below the carriages.

    Args:
        d: carriage coordinates, shape ``(..., 3)``, m.
        params: robot parameters (default: the paper's robot).

    Returns:
        ``P``, shape ``(..., 3)``, m.

    Raises:
        UnreachablePoseError: if the three spheres do not meet (the carriages are
            too far apart in height for the links to close) or ``d`` is not finite.
    """
    params = params or RobotParams()
    d = _as_points(d, "d")
    P, disc = forward_kinematics_unchecked(d, params)
    bad = ~(disc > 0.0)
    if np.any(bad):
        raise UnreachablePoseError(
            "forward_kinematics: the links cannot close for carriage positions "
            + _first_bad(d, bad, "d")
            + f" (the three spheres of radius L = {params.L:.6g} m about the carriages do not meet)"
        )
    return P


def _cross(a: Array, b: Array) -> Array:
    """``np.cross(a, b)`` of 3-vectors (..., 3): the same products and differences, so the same bits.

    ``cp_0 = a_1 b_2 - a_2 b_1`` and cyclic, as numpy computes them, without ``np.cross``'s axis
    handling (most of its time for a few vectors: the numpy model steps one robot at a time).
    """
    shape = a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape)
    out = np.empty(shape, dtype=np.result_type(a, b))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _vectors(x: ArrayLike, y: ArrayLike, z: Array) -> Array:
    """3-vectors (..., 3) of components ``x``, ``y`` (scalars) and ``z`` (...,)."""
    out = np.empty(z.shape + (3,), dtype=np.result_type(x, y, z))
    out[..., 0] = x
    out[..., 1] = y
    out[..., 2] = z
    return out


def forward_kinematics_unchecked(d: Array, params: RobotParams) -> tuple[Array, Array]:
    """:func:`forward_kinematics` without its checks, for callers that test the result themselves.

    Args:
        d: carriage coordinates, shape ``(..., 3)``, m (not checked: finite values are the caller's to ensure).
        params: robot parameters.

    Returns:
        ``(P, discriminant)``: the platform position ``P``, shape ``(..., 3)``, m, NaN where the links cannot
        close; and the discriminant of the closing quadratic, shape ``(...)``, m^6 (positive where they close,
        the same test :func:`forward_kinematics` raises on).
    """
    c = column_xy(params)
    z = d + params.l  # (..., 3)
    # S_j - S_1 for j = 2, 3
    a2 = _vectors(c[1, 0] - c[0, 0], c[1, 1] - c[0, 1], z[..., 1] - z[..., 0])
    a3 = _vectors(c[2, 0] - c[0, 0], c[2, 1] - c[0, 1], z[..., 2] - z[..., 0])
    w = np.sum(c * c, axis=-1)  # |c_i|^2, (3,)
    W = w + z * z  # |S_i|^2, (..., 3)
    b2 = 0.5 * (W[..., 1] - W[..., 0])
    b3 = 0.5 * (W[..., 2] - W[..., 0])
    n = _cross(a2, a3)
    nn = np.sum(n * n, axis=-1)
    P0 = (b2[..., None] * _cross(a3, n) + b3[..., None] * _cross(n, a2)) / nn[..., None]
    S1 = _vectors(c[0, 0], c[0, 1], z[..., 0])
    e = P0 - S1
    # nn t^2 + 2 (n.e) t + |e|^2 - L^2 = 0
    ne = np.sum(n * e, axis=-1)
    disc = ne * ne - nn * (np.sum(e * e, axis=-1) - params.L**2)
    sgn = np.sign(n[..., 2])  # n_z != 0 always; the lower root has t*n_z smallest
    with np.errstate(invalid="ignore"):
        t = (-ne - sgn * np.sqrt(disc)) / nn
    return P0 + t[..., None] * n, disc


def leg_vectors(P: Array, d: Array, params: RobotParams) -> Array:
    """Leg vectors ``u_i = P - S_i``, shape (..., 3 legs, 3 components), m."""
    c = column_xy(params)
    u = np.empty(np.broadcast_shapes(P.shape, d.shape)[:-1] + (3, 3))
    u[..., 0] = P[..., None, 0] - c[:, 0]
    u[..., 1] = P[..., None, 1] - c[:, 1]
    u[..., 2] = P[..., None, 2] - (params.l + d)
    return u


def inv3(A: Array) -> tuple[Array, Array]:
    """Closed-form inverse of 3x3 matrices ``A`` (..., 3, 3) by cross products; returns ``(inv, det)``."""
    r0, r1, r2 = A[..., 0, :], A[..., 1, :], A[..., 2, :]
    c0 = _cross(r1, r2)
    c1 = _cross(r2, r0)
    c2 = _cross(r0, r1)
    det = np.sum(r0 * c0, axis=-1)
    inv = np.stack([c0, c1, c2], axis=-1) / det[..., None, None]
    return inv, det


def jacobians_from_pose(P: Array, d: Array, params: RobotParams) -> tuple[Array, Array]:
    """``(J_p^{-1}, J = J_p^{-1} J_d)`` at a known pose ``(P, d)``; (..., 3, 3) each, 1/m and dimensionless."""
    u = leg_vectors(P, d, params)
    Jp_inv, _ = inv3(u)
    return Jp_inv, Jp_inv * u[..., None, :, 2]  # right-multiply by diag(u_iz)


def jacobian(d: ArrayLike, params: RobotParams | None = None) -> Array:
    """Velocity Jacobian ``J`` with ``P_dot = J @ d_dot`` (eqs 20-23), shape (..., 3, 3).

    ``J = J_p^{-1} J_d`` where ``J_p`` has rows ``(P - S_i)^T`` and
    ``J_d = diag(P_z - z_i)``. Dimensionless (m/s per m/s).

    Raises:
        UnreachablePoseError: if ``d`` has no assembly (see :func:`forward_kinematics`).
    """
    params = params or RobotParams()
    d = _as_points(d, "d")
    P = forward_kinematics(d, params)
    return jacobians_from_pose(P, d, params)[1]


def min_leg_elevation(P: Array, d: Array, params: RobotParams) -> Array:
    """Smallest ``(z_i - P_z) / L`` over the legs, shape (...): 1 for vertical links, 0 at the singularity."""
    return np.min(params.l + d - P[..., None, 2], axis=-1) / params.L
