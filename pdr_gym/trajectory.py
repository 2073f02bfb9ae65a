"""Quintic point-to-point reference trajectories (paper section 4, eqs 43-48), SI units.

A trajectory is a chain of quintic segments in **joint space** through via points
(the paper plans the prismatic joints, Table 1 giving the via points in both
spaces). Each segment starts and ends at rest (zero velocity and acceleration),
the paper's "point-to-point" motion; the six coefficients solve eq (48).

The paper gives no segment timing. pdr-gym's default is
:data:`DEFAULT_SEGMENT_TIME` = 1.0 s per segment (10 s for Table 1's ten
segments). With it the paper trajectory's fastest segment (points 5 -> 6, a
33 cm carriage travel) peaks at about 0.6 m/s and 2 m/s^2, which the default
drive (+-100 N, 20 N s/m friction) follows comfortably. Pass
``segment_time=`` (a scalar or one value per segment) to change it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import functools
import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pdr_gym import _compile_notice  # noqa: F401  (says so on stderr when the kernels compile: a cold cache)
from pdr_gym.errors import ConfigError
from pdr_gym.kinematics import (column_xy, forward_kinematics, forward_kinematics_unchecked, inverse_kinematics,
                                is_reachable, min_leg_elevation)
from pdr_gym.paper_data import table1_task_points
from pdr_gym.params import RobotParams
from pdr_gym.seeding import BATCH_SEED_MAX, random_batch, seeded_generator
from pdr_gym.servo import cached_njit, platform_s

__all__ = [
    "DEFAULT_SEGMENT_TIME",
    "quintic_coefficients",
    "quintic_segment",
    "quintic_reference",
    "ViaPointTrajectory",
    "paper_trajectory",
    "random_via_points",
    "random_trajectory",
    "seeded_random_chains",
    "RandomWorkspace",
]

Array = NDArray[np.float64]

#: Default duration of one point-to-point segment (s); the paper gives none.
DEFAULT_SEGMENT_TIME = 1.0


def quintic_coefficients(
    q0: ArrayLike,
    qf: ArrayLike,
    t0: float,
    tf: float,
    v0: ArrayLike = 0.0,
    vf: ArrayLike = 0.0,
    a0: ArrayLike = 0.0,
    af: ArrayLike = 0.0,
) -> Array:
    """Coefficients ``(a5, a4, a3, a2, a1, a0)`` of eq (43) solving eq (48).

    Boundary values may be arrays (one trajectory per element); the result has
    shape ``(6,) + broadcast shape``. Units follow the inputs (m, m/s, m/s^2, s).
    """
    if not tf > t0:
        raise ConfigError(f"quintic segment needs tf > t0, got t0={t0}, tf={tf}")
    rows = []
    for t in (t0, tf):
        rows.append([t**5, t**4, t**3, t**2, t, 1.0])
        rows.append([5 * t**4, 4 * t**3, 3 * t**2, 2 * t, 1.0, 0.0])
        rows.append([20 * t**3, 12 * t**2, 6 * t, 2.0, 0.0, 0.0])
    A = np.array([rows[0], rows[1], rows[2], rows[3], rows[4], rows[5]])
    b = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (q0, v0, a0, qf, vf, af)))
    B = np.stack(b, axis=0).reshape(6, -1)
    return np.linalg.solve(A, B).reshape((6,) + b[0].shape)


def quintic_segment(t: ArrayLike, t0: ArrayLike, T: ArrayLike, q0: Array, q1: Array) -> tuple[Array, Array, Array]:
    """The rest-to-rest quintic from ``q0`` at ``t0`` to ``q1`` at ``t0 + T`` (eq 48 with zero boundary rates).

    ``q = q0 + (q1 - q0) (10 s^3 - 15 s^4 + 6 s^5)`` with ``s = (t - t0) / T`` clipped to [0, 1]
    (at rest before and after the segment); identical to solving eq (48) (checked in tests).
    ``t``, ``t0``, ``T`` broadcast to a shape ``S`` (s), ``q0``, ``q1`` to ``S + (3,)`` (m). Returns
    position (m), velocity (m/s) and acceleration (m/s^2), each ``S + (3,)``. The numpy form of
    the reference; the compiled kernel's is :func:`pdr_gym.servo._reference_blk`.
    """
    T = np.asarray(T, dtype=np.float64)
    s = np.clip((np.asarray(t, dtype=np.float64) - np.asarray(t0, dtype=np.float64)) / T, 0.0, 1.0)
    dq = q1 - q0
    s2 = s * s
    s3 = s2 * s
    pos = (10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2)[..., None]
    vel = ((30.0 * s2 - 60.0 * s3 + 30.0 * s3 * s) / T)[..., None]
    acc = ((60.0 * s - 180.0 * s2 + 120.0 * s3) / (T * T))[..., None]
    return q0 + dq * pos, dq * vel, dq * acc


def quintic_reference(t: Array, knots: Array, via_points: Array, n_segments: NDArray[np.integer],
                      rows: NDArray[np.integer] | None = None) -> tuple[Array, Array, Array]:
    """The quintic reference of a batch of trajectories, one time each: position, velocity, acceleration (B, 3).

    Trajectory ``b`` is row ``rows[b]`` (default ``b``) of ``knots`` (N, K) (s) and ``via_points``
    (N, K, 3) (m), with ``n_segments[b]`` segments; rows are padded after their last point with
    that point (the layout of :class:`pdr_gym.envs.core.TrackingCore`). ``t`` (B,) s.
    """
    if rows is None:
        rows = np.arange(len(t))
    kn = knots[rows]
    seg = np.minimum(np.count_nonzero(kn[:, 1:] <= t[:, None], axis=1), n_segments - 1)
    b = np.arange(len(t))
    t0 = kn[b, seg]
    return quintic_segment(t, t0, kn[b, seg + 1] - t0, via_points[rows, seg], via_points[rows, seg + 1])


@functools.lru_cache(maxsize=256)
def _uniform_timing(n_segments: int, segment_time: float) -> tuple[Array, Array]:
    """Segment times and knot times (read-only, shared) of ``n_segments`` segments of ``segment_time`` s each; the
    knots are np.cumsum's sums, in its order (as :class:`ViaPointTrajectory` computes them)."""
    st = np.full(n_segments, segment_time)
    knots = np.concatenate([[0.0], np.cumsum(st)])
    st.flags.writeable = False
    knots.flags.writeable = False
    return st, knots


@dataclass(frozen=True)
class ViaPointTrajectory:
    """A rest-to-rest quintic chain through joint-space via points.

    Attributes:
        via_points: joint-space via points ``d`` (K, 3), m.
        segment_times: duration of each of the K-1 segments (K-1,), s.
    """

    via_points: Array
    segment_times: Array

    if TYPE_CHECKING:  # the constructor takes array-likes (a scalar segment time); __post_init__ stores float64 arrays
        def __init__(self, via_points: ArrayLike, segment_times: ArrayLike) -> None: ...

    def __post_init__(self) -> None:
        vp = np.asarray(self.via_points, dtype=np.float64)
        if vp.ndim != 2 or vp.shape[1] != 3 or vp.shape[0] < 2:
            raise ConfigError(f"via_points must have shape (K >= 2, 3), got {vp.shape}")
        if not np.all(np.isfinite(vp)):
            raise ConfigError("via_points must be finite")
        st = np.asarray(self.segment_times, dtype=np.float64)
        if st.ndim > 1 or (st.ndim == 1 and st.shape[0] != vp.shape[0] - 1):
            raise ConfigError(
                f"segment_time must be a scalar or one value per segment ({vp.shape[0] - 1}), got shape {st.shape}"
            )
        st = np.broadcast_to(st, (vp.shape[0] - 1,)).copy()
        if not np.all(np.isfinite(st) & (st > 0.0)):
            raise ConfigError(f"segment_time must be finite and > 0 s, got {st}")
        vp = vp.copy()
        vp.flags.writeable = False  # shared by envs and kernels: never mutated in place
        st.flags.writeable = False
        object.__setattr__(self, "via_points", vp)
        object.__setattr__(self, "segment_times", st)
        # rest-to-rest quintic on normalised time s in [0, 1]: q = q0 + dq (10 s^3 - 15 s^4 + 6 s^5);
        # identical to solving eq (48) with zero boundary rates (checked in tests).
        knots = np.concatenate([[0.0], np.cumsum(st)])
        knots.flags.writeable = False
        object.__setattr__(self, "_t_knots", knots)

    @classmethod
    def _trusted(cls, via_points: Array, segment_time: float, owned: bool = False) -> ViaPointTrajectory:
        """A trajectory from via points (K, 3) and one segment time built here, so already valid (no checks).

        ``owned``: ``via_points`` is a float64 array made for this trajectory (kept, not copied).
        """
        self = object.__new__(cls)
        vp = via_points if owned else np.array(via_points, dtype=np.float64)
        vp.flags.writeable = False
        st, knots = _uniform_timing(vp.shape[0] - 1, segment_time)
        object.__setattr__(self, "via_points", vp)
        object.__setattr__(self, "segment_times", st)
        object.__setattr__(self, "_t_knots", knots)
        return self

    @property
    def duration(self) -> float:
        """Total duration (s)."""
        return float(self._t_knots[-1])  # type: ignore[attr-defined]

    @property
    def knot_times(self) -> Array:
        """Times at which the via points are reached (K,), s."""
        return self._t_knots  # type: ignore[attr-defined]

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        """Reference position (m), velocity (m/s) and acceleration (m/s^2) at times ``t`` (s).

        ``t`` of any shape gives arrays of shape ``t.shape + (3,)``. Before 0 and
        after :attr:`duration` the reference holds the first/last via point at rest.
        """
        t = np.asarray(t, dtype=np.float64)
        knots = self._t_knots  # type: ignore[attr-defined]
        k = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, len(self.segment_times) - 1)
        return quintic_segment(t, knots[k], self.segment_times[k], self.via_points[k], self.via_points[k + 1])


def paper_trajectory(
    params: RobotParams | None = None, segment_time: ArrayLike = DEFAULT_SEGMENT_TIME
) -> ViaPointTrajectory:
    """Table 1's eleven via points, mapped to joint space by :func:`inverse_kinematics`."""
    params = params or RobotParams()
    d = inverse_kinematics(table1_task_points(), params)
    return ViaPointTrajectory(d, segment_time)


@dataclass(frozen=True)
class RandomWorkspace:
    """Region from which random via points are drawn (m).

    A point is accepted if it lies in the cylinder (``radius``, ``z_min`` to
    ``z_max``), every leg reaches it with elevation ``(z_i - P_z)/L >=
    min_elevation`` (Table 1's lowest is 0.35), its carriage coordinates are
    inside the travel limits with ``joint_margin`` to spare, and the joint-space
    straight line from the previous via point stays non-singular (the quintic
    follows that line).
    """

    radius: float = 0.14
    z_min: float = -0.67
    z_max: float = -0.36
    min_elevation: float = 0.3
    joint_margin: float = 0.03


_SEGMENT_SAMPLES = 17  # points on the joint-space line checked for singularity


def _segment_ok(d0: Array, d1: Array, params: RobotParams, ws: RandomWorkspace) -> bool:
    """Reference (numpy) check that the joint-space line d0 -> d1 stays assembled and non-singular."""
    s = np.linspace(0.0, 1.0, _SEGMENT_SAMPLES)[:, None]
    d = d0 + s * (d1 - d0)
    P, disc = forward_kinematics_unchecked(d, params)
    if not np.all(disc > 0.0):
        return False
    return bool(np.all(min_leg_elevation(P, d, params) >= 0.8 * ws.min_elevation))


def _admissible_reference(P: Array, prev_d: Array, params: RobotParams, ws: RandomWorkspace) -> Array | None:
    """Reference (numpy) acceptance test of a candidate via point: its joint coordinates, or None."""
    if not is_reachable(P, params, ws.min_elevation):
        return None
    d = inverse_kinematics(P, params)
    if np.any(d < params.d_min + ws.joint_margin) or np.any(d > params.d_max - ws.joint_margin):
        return None
    if not _segment_ok(prev_d, d, params, ws):
        return None
    return d


# numba.njit(cache=True), the cache keyed also on the servo modules (platform_s is compiled into this function)
@cached_njit(nogil=True, error_model="numpy")
def _admissible_compiled(px, py, pz, prev_d, c, L, loff, d_lo, d_hi, min_elev, seg_elev, d_out):
    """The acceptance test of :func:`_admissible_reference` as scalar code.

    The inverse kinematics in the same formulas and order as the numpy reference; the segment's
    forward kinematics is the servo kernel's (:func:`pdr_gym.servo.platform_s`). Writes the
    candidate's joint coordinates into ``d_out``; returns whether it is accepted.
    """
    for i in range(3):
        dx = px - c[i, 0]
        dy = py - c[i, 1]
        s = L * L - (dx * dx + dy * dy)
        if not (s > 0.0 and math.sqrt(s) / L > min_elev):
            return False
        d_out[i] = pz - loff + math.sqrt(s)
        if d_out[i] < d_lo or d_out[i] > d_hi:
            return False
    rho = c[0, 0]  # c_i = rho (cos beta_i, sin beta_i) with beta_0 = 0 (kinematics.column_xy)
    for k in range(_SEGMENT_SAMPLES):
        f = k / (_SEGMENT_SAMPLES - 1)
        ok, _px, _py, Pz, _c0x, _c0y, _c1x, _c1y, _c2x, _c2y, z0, z1, z2 = platform_s(
            rho, L, loff, prev_d[0] + f * (d_out[0] - prev_d[0]), prev_d[1] + f * (d_out[1] - prev_d[1]),
            prev_d[2] + f * (d_out[2] - prev_d[2]))
        if not ok:
            return False
        if min(z0 - Pz, min(z1 - Pz, z2 - Pz)) / L < seg_elev:  # the smallest leg elevation
            return False
    return True


@functools.lru_cache(maxsize=64)
def _home(params: RobotParams) -> tuple[Array, Array]:
    """The home pose (d = 0): platform position (m) and joint coordinates (m)."""
    P = forward_kinematics(np.zeros(3), params)
    return P, inverse_kinematics(P, params)


def random_via_points(
    rng: np.random.Generator,
    n_points: int,
    params: RobotParams | None = None,
    workspace: RandomWorkspace | None = None,
    start: ArrayLike | None = None,
) -> Array:
    """``n_points`` random task-space via points (n_points, 3), m, after ``start`` (excluded).

    ``start`` (default the home pose, ``d = 0``) is the platform position the chain
    begins from; each point is drawn uniformly from the :class:`RandomWorkspace`
    cylinder and accepted as described there. Deterministic given ``rng`` (three
    draws per candidate). The acceptance test is compiled
    (:func:`_admissible_compiled`; tests hold it to the numpy reference
    :func:`_admissible_reference`).
    """
    params = params or RobotParams()
    ws = workspace or RandomWorkspace()
    if start is None:
        prev_P, prev_d = _home(params)
    else:
        prev_P = np.asarray(start, float)
        prev_d = inverse_kinematics(prev_P, params)
    return _draw_via_points(rng, n_points, params, ws, prev_d)[0]


_MAX_ATTEMPTS = 10_000  # candidates per via point before the workspace is declared empty


@cached_njit(nogil=True, error_model="numpy")
def _accept_compiled(u, cos_th, sin_th, radius, z_min, z_span, k, attempts, prev_d, c, L, loff, d_lo, d_hi, min_elev,
                     seg_elev, out, joints, d):
    """Walk the candidates in order from via point ``k`` on (``attempts`` rejected for it so far): candidate ``j`` is
    ``(r cos th, r sin th, z_min + z_span u[j, 2])`` with ``r = radius sqrt(u[j, 0])`` and ``cos_th[j]``,
    ``sin_th[j]`` of ``th = 2 pi u[j, 1]`` (numpy's cos and sin, as :func:`_draw_via_points` has always used).
    Each accepted one (:func:`_admissible_compiled`) goes into ``out[k]`` with its joint coordinates ``joints[k]``.

    Returns ``(k, attempts, used)``: via points done, rejections of the current one, candidates read. Stops when
    every via point is drawn, the candidates run out, or ``attempts`` reaches the limit.
    """
    n_points = out.shape[0]
    used = 0
    while used < u.shape[0] and k < n_points:
        prev = prev_d if k == 0 else joints[k - 1]
        rr = radius * math.sqrt(u[used, 0])
        px, py, pz = rr * cos_th[used], rr * sin_th[used], z_min + z_span * u[used, 2]
        if _admissible_compiled(px, py, pz, prev, c, L, loff, d_lo, d_hi, min_elev, seg_elev, d):
            out[k, 0] = px
            out[k, 1] = py
            out[k, 2] = pz
            joints[k, :] = d
            k += 1
            attempts = 0
        else:
            attempts += 1
        used += 1
        if attempts >= _MAX_ATTEMPTS:
            break
    return k, attempts, used


def _draw_via_points(rng: np.random.Generator, n_points: int, params: RobotParams, ws: RandomWorkspace,
                     prev_d: Array, joints: Array | None = None) -> tuple[Array, Array]:
    """The via points (n_points, 3) of :func:`random_via_points` and their joint coordinates (m).

    Candidate ``j`` is the generator's draws ``3j, 3j + 1, 3j + 2``: ``uniform()``, ``uniform(0, 2 pi)``,
    ``uniform(z_min, z_max)`` (a radius ``radius sqrt(u)``: uniform on the disc). The candidates are drawn a batch
    at a time and tested in order, the first batch one per via point (nearly every candidate of the default
    workspace is accepted), each further one twice the one before; the generator is left where drawing exactly
    the candidates used leaves it (restored and drawn again only after a batch that was not all used).
    ``joints``: an (n_points, 3) array to write the joint coordinates into (else a new one).
    """
    if n_points < 1:
        raise ConfigError(f"n_points must be >= 1, got {n_points}")
    c = column_xy(params)
    d_lo, d_hi = params.d_min + ws.joint_margin, params.d_max - ws.joint_margin
    out = np.empty((n_points, 3))
    joints = np.empty((n_points, 3)) if joints is None else joints
    d = np.empty(3)
    two_pi = 2.0 * np.pi
    z_span = ws.z_max - ws.z_min
    bits = rng.bit_generator
    k, attempts, used, drawn = 0, 0, 0, 0
    snapshot = None  # the generator's state, and candidates drawn, before the first batch that may not all be used
    batch = n_points  # all of them used: n_points acceptances take n_points candidates at least
    while True:
        if snapshot is None and (batch > n_points - k or attempts + batch > _MAX_ATTEMPTS):
            snapshot = bits.state, drawn
        u = rng.random((batch, 3))
        drawn += batch
        th = two_pi * u[:, 1]
        k, attempts, n_used = _accept_compiled(u, np.cos(th), np.sin(th), ws.radius, ws.z_min, z_span, k, attempts,
                                               prev_d, c, params.L, params.l, d_lo, d_hi, ws.min_elevation,
                                               0.8 * ws.min_elevation, out, joints, d)
        used += n_used
        if k == n_points or attempts >= _MAX_ATTEMPTS:
            break
        batch = min(2 * batch, _MAX_ATTEMPTS)
    if used < drawn:  # as if the candidates had been drawn one by one
        assert snapshot is not None
        state, before = snapshot
        bits.state = state
        rng.random((used - before, 3))
    if k < n_points:
        raise ConfigError(
            f"random_via_points: no admissible via point found in {_MAX_ATTEMPTS} draws for workspace {ws}; "
            "the region does not intersect the robot's reachable, non-singular workspace"
        )
    return out, joints


def random_trajectory(
    rng: np.random.Generator,
    n_points: int = 5,
    params: RobotParams | None = None,
    segment_time: ArrayLike = DEFAULT_SEGMENT_TIME,
    workspace: RandomWorkspace | None = None,
) -> ViaPointTrajectory:
    """A random quintic chain from the home pose through ``n_points`` random via points."""
    params = params or RobotParams()
    via = np.zeros((n_points + 1, 3))  # from d = 0
    _draw_via_points(rng, n_points, params, workspace or RandomWorkspace(), _home(params)[1], joints=via[1:])
    if isinstance(segment_time, (float, int)) and not isinstance(segment_time, bool) and 0 < segment_time < math.inf:
        return ViaPointTrajectory._trusted(via, float(segment_time), owned=True)
    return ViaPointTrajectory(via, segment_time)


@cached_njit(nogil=True, error_model="numpy")
def _accept_batch(u, cos_th, sin_th, radius, z_min, z_span, prev_d, c, L, loff, d_lo, d_hi, min_elev, seg_elev, via,
                  done):
    """:func:`_accept_compiled` on each seed's first candidates (``u[m]``, one a via point): its via points' joint
    coordinates into ``via[m, 1:]``; ``done[m]``: whether every candidate was accepted (else ``via[m]`` is partial)."""
    n_points = via.shape[1] - 1
    out = np.empty((n_points, 3))
    d = np.empty(3)
    for m in range(u.shape[0]):
        k, _attempts, _used = _accept_compiled(u[m], cos_th[m], sin_th[m], radius, z_min, z_span, 0, 0, prev_d, c, L,
                                               loff, d_lo, d_hi, min_elev, seg_elev, out, via[m, 1:], d)
        done[m] = k == n_points


def seeded_random_chains(seeds: ArrayLike, n_points: int = 5, params: RobotParams | None = None,
                         workspace: RandomWorkspace | None = None) -> Array:
    """The joint-space via points (len(seeds), n_points + 1, 3), m, of ``random_trajectory(np.random.default_rng(seed),
    n_points, params, workspace=workspace)`` for every seed (non-negative integers), the same to the bit.

    For a batch of resets (a vector env's). A trajectory's via points are the first candidates, in the order drawn,
    that pass :func:`_accept_compiled` (:func:`_draw_via_points` draws them in batches, and leaves the generator as if
    drawn one by one). Here every seed's first ``n_points`` candidates are drawn in one compiled call
    (:func:`pdr_gym.seeding.random_batch`: ``default_rng(seed).random((n_points, 3))``'s doubles), their angles'
    cosines and sines by numpy as :func:`_draw_via_points` takes them, and tested in one compiled call in the same
    order; a seed with a candidate rejected (a few in a hundred in the default workspace) is drawn again with
    ``8 n_points`` candidates, and one still short of its via points (or a seed beyond
    :data:`pdr_gym.seeding.BATCH_SEED_MAX`) by :func:`random_trajectory` itself, which also raises its error for a
    workspace with no admissible point. ``tests/test_trajectory.py`` holds the two equal.
    """
    params = params or RobotParams()
    ws = workspace or RandomWorkspace()
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 1:
        raise ConfigError(f"n_points must be an integer >= 1, got {n_points!r}")
    if isinstance(seeds, np.ndarray) and seeds.dtype == np.int64 and seeds.ndim == 1:
        batch, big = seeds, None
    else:
        seeds_list = [int(x) for x in np.atleast_1d(np.asarray(seeds, dtype=object))]
        big = [k for k, x in enumerate(seeds_list) if x > BATCH_SEED_MAX]
        batch = np.array([0 if x > BATCH_SEED_MAX else x for x in seeds_list], dtype=np.int64)
    if len(batch) and batch.min() < 0:
        raise ConfigError(f"seeds must be non-negative integers, got {int(batch.min())}")
    via = np.zeros((len(batch), n_points + 1, 3))  # from d = 0, as random_trajectory's
    rows = np.arange(len(batch))
    for candidates in (n_points, 8 * n_points):  # the first candidates, then more for the seeds that need them
        u = random_batch(batch[rows], 3 * candidates).reshape(len(rows), candidates, 3)
        th = (2.0 * np.pi) * u[:, :, 1]
        done = np.zeros(len(rows), dtype=np.bool_)
        part = via if len(rows) == len(batch) else np.zeros((len(rows), n_points + 1, 3))
        _accept_batch(u, np.cos(th), np.sin(th), ws.radius, ws.z_min, ws.z_max - ws.z_min, _home(params)[1],
                      column_xy(params), params.L, params.l, params.d_min + ws.joint_margin,
                      params.d_max - ws.joint_margin, ws.min_elevation, 0.8 * ws.min_elevation, part, done)
        if part is not via:
            via[rows[done]] = part[done]
        rows = rows[~done]
        if not len(rows):
            break
    for k in [*rows.tolist(), *(big or ())]:
        seed = int(batch[k]) if big is None or k not in big else seeds_list[k]
        via[k] = random_trajectory(seeded_generator(seed), n_points, params, workspace=ws).via_points
    return via
