"""The fused servo loop: plant, reference and built-in baseline in one compiled kernel.

The readable numpy model (:mod:`pdr_gym.kinematics`, :mod:`pdr_gym.dynamics`,
:mod:`pdr_gym.controllers`) is the reference. Stepping it costs a few hundred
numpy calls per plant step, which dominates at any batch size the environment
uses, so the environment's hot path runs this module instead: the same
equations written once more as loops over blocks of robots, compiled with
numba (``cache=True``), with no allocation per plant step. Tests compare it against
the numpy model to 1e-9.

One call of :func:`servo_steps` validates and takes the agents' actions, then
advances every stepping robot by ``n_sub`` plant steps of ``dt`` s. At each
plant step it evaluates the quintic reference at ``t_k``, the baseline
controller on the measured state, adds the agent's residual force (held over
the agent step), saturates, and integrates the rigid body with friction by RK4
(force held over the plant step). It accumulates the squared tracking error
and squared applied force (RMSE and effort at the plant rate) and checks the
state: a robot that leaves its travel limits, approaches a singular pose or
loses assembly stops integrating (its state is frozen at the last valid step,
never NaN) and gets a status code. Then it writes reward, episode flags and
observation.

Where things live
-----------------
This module is the public one: it holds the entry points (:func:`servo_steps`,
:func:`kernel_for`, the single-robot :func:`accel_row`, :func:`inverse_dynamics_row`,
:func:`fuzzy_errors`) and re-exports every name of the three modules it is split into,
so that ``servo.X_ACT``, ``servo.Layout``, ``servo.pack_task`` or ``servo._rk4_blk`` work
as before:

* :mod:`pdr_gym.servo_layout`: the layout tables (:class:`Layout`, :func:`x_layout`,
  :data:`Z_LAYOUT`, :func:`r_layout`, :data:`C_LAYOUT`, :data:`W_LAYOUT`, :data:`PARAMS`,
  :data:`TASK`, the gains' tables), the column constants (``X_*``, ``Z_*``, ``C_*``, ``W_*``),
  the codes (``CTRL_*``, ``STATUS_*`` and :data:`STATUS_NAMES`, :data:`METHODS`,
  :data:`COST_SHAPES`), the packing (:func:`pack_params`, :func:`pack_controller`,
  :func:`pack_task`, :func:`pack_constants`, :func:`fuzzy_table`) and :class:`LayoutFields`,
  the typed declarations of the named views; no compiled code.
* :mod:`pdr_gym.servo_plant`: the compiled plant (the one compiled forward kinematics
  :func:`platform_s`, the dynamics, the integrators) and the decorators of all compiled
  code (``_jit``, without numba's reference counting; ``_jit_nrt``, with it, for the functions that make arrays;
  ``_inline``; :func:`cached_njit`: numba's cache, keyed also on the servo modules' sources, so that an edit of
  any of them recompiles every kernel).
* :mod:`pdr_gym.servo_kernels`: the compiled stages of a block (baselines, reference,
  servo-loop perturbations) and one block's agent step (:func:`_servo_block`).

Structure of arrays
-------------------
The stepping robots are processed in blocks of :data:`BLOCK` lanes. A block
lives in a scratch array ``W`` (one row per quantity, one column per robot),
and each stage of a plant step (reference, baseline, saturation, the four RK4
stages, the pose check, the masked state update) is a branch-free loop over
the lanes, which LLVM vectorises (AVX2/AVX-512: 4-8 robots per instruction).
A robot that stops keeps its lane but no longer updates. The servo-loop
perturbations (noise, filter, delays, lag) are per-lane loops that run only
when configured. Batches of up to :data:`SERIAL_MAX` robots run in a serial
build (a parallel launch costs ~1.5 us): :func:`_servo_small` for a few robots
(:func:`small_batch`; its shipped code is the AVX2 build's), else :func:`_servo_serial`;
larger ones run their blocks in parallel (``prange``).

Packed arrays
-------------
The batch lives in four arrays so that a call converts few arguments (this
matters at N = 1): ``X`` (per-robot float64 state, :func:`x_layout`), ``Z``
(per-robot int64 counters, :data:`Z_LAYOUT`), ``R`` (per-robot constants: plant and
controller-model parameters, via points and knot times, :func:`r_layout`)
and ``C`` (constants shared by the batch: controller, task, integrator,
:data:`C_LAYOUT`, :func:`pack_constants`). Each layout, and the block's scratch rows
(:data:`W_LAYOUT`), is one table of ``(name, shape)`` (:class:`Layout`); the
compile-time column constants (``X_*``, ``Z_*``, ``C_*``, ``W_*``) are looked up in
it by name, and :class:`pdr_gym.envs.core.TrackingCore` reads and writes the
batch only through the named views it makes of the same tables.

The baseline's compiled form comes from the controller itself
(:meth:`pdr_gym.controllers.Controller.kernel_form`): a law id (``CTRL_*``), its
gains, tables and model parameters; this module imports no controller class.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
from numba.core.dispatcher import Dispatcher
import numpy as np
from numpy.typing import NDArray

from pdr_gym import _compile_notice  # noqa: F401  (says so on stderr when the kernels compile: a cold cache)
from pdr_gym.kernel_choice import KERNEL_POLICIES, KernelChooser

# every name of the modules servo is split into (see the module docstring), public and private alike
from pdr_gym.servo_layout import (  # noqa: F401  (the layout tables, column constants, codes and packing)
    _M_TO_CM, Layout, PARAMS, N_PARAMS, _RHO, _L, _LOFF, _MC, _MP, _G, _B, _FC, _VEPS, _FMAX, _DMIN, _DMAX,
    IDX_FMAX, IDX_DMIN, IDX_DMAX, CTRL_NONE, CTRL_FUZZY, CTRL_PD, CTRL_CT, STATUS_OK, STATUS_JOINT_LIMIT,
    STATUS_SINGULAR, STATUS_DIVERGED, STATUS_NAMES, METHOD_RK4, METHOD_EULER, METHOD_CONST_ACCEL, METHODS, MEAS_W, CMD_W, x_layout, X_D,
    X_V, X_T, X_ERR, X_BASE, X_APPL, X_RES, X_SQE, X_MAXE, X_SQF, X_PUSH, X_ACT, X_REW, X_DUR, X_PREV, X_GAIN, X_SIGP,
    X_SIGV, X_SIGA, X_LAG, X_FALPHA, X_QACT, X_FILT, NX, Z_LAYOUT, NZ, Z_STATUS, Z_STEPS, Z_MAXSTEPS, Z_NSEG,
    Z_TERM, Z_TRUNC, Z_MDELAY, Z_ADELAY, Z_HEAD, Z_SEG, Z_IDX, r_layout, R_VIA, _R_KNOTS_0, _R_KNOTS_PER_POINT,
    _R_WIDTH_0, _R_WIDTH_PER_POINT, _FZW, _FZSW, FUZZY_GAINS, PD_GAINS, N_GAINS, TASK, COST_SHAPES, C_LAYOUT, NC,
    C_CTRL, C_DT, C_NSUB, C_MINEL, C_RSCALE, C_OWNRES, C_HM, C_HC, C_PERTURB, C_LOGBW, C_BWBETA, C_ERR, C_ACTC, C_MAXC, C_PEN, C_CLIP,
    C_POS, C_VEL, C_ACC, C_FORCE, C_METHOD, C_NINT, C_RATEC, C_SHAPE, C_PREVOBS, C_GAINS, C_FZ, C_TASK, C_FZGAIN, C_FZLO,
    C_FZHI, C_FZSAMPLED, C_FZM, C_FZRB, C_KP, C_KD, C_COMP, C_RDELAY, C_FZS, BLOCK, SERIAL_MAX, INFO_W, pack_params, pack_controller,
    fuzzy_table, fuzzy_ramps_bound, fuzzy_sample_table, pack_task, pack_constants, W_LAYOUT, W_D, W_V, W_T, W_U, W_F, W_E, W_M, W_SF,
    W_Q, W_ALIVE, W_ST, W_R, W_RV, W_RA, W_SG0, W_SG1, W_SGT, W_SGQ, W_SGD, W_SGB, W_RH, W_RHV, W_Y, W_YV, W_B, W_BOK, W_QC, W_SD, W_SV, W_KA, W_KS, W_ND, W_NV, W_OK,
    W_EL, W_FR, W_LEG, W_MF, W_MU, W_IV, W_IA, W_G, W_P, W_MP, NW, LayoutFields,
)
from pdr_gym.servo_plant import (  # noqa: F401  (the compiled plant and the decorators of compiled code)
    cached_njit, _FM, _jit, _jit_nrt, _inline, _COS, _SIN, _C0, _C1, _C2, _S0, _S1, _S2, platform_s, _legs_s, _pose_of_legs, _pose_s, _jacobian_of_pose, _accel_lane,
    _jacobian_s, _accel_blk, _invdyn_blk, _elevation_blk, _accel_at_state, _rk4_blk, _euler_blk, _const_accel_blk,
)
from pdr_gym.servo_kernels import (  # noqa: F401  (the compiled stages of a block)
    _fz_cut, _fuzzy_sampled_blk, _fuzzy_blk, _fuzzy_joint, _no_force, _baseline_blk, _VECTOR_LANES, _segment, _quintic_basis, _inside_segment, _reference_lane, _segment_reference, _segment_rows, _reference_blk, _delayed_reference_blk, _measure_blk, _actuate_blk,
    _gather, _reads_model, _measure_exact, _plant_step, _integrate_blk, _finish, _block_plant_steps, _block_agent_step, _servo_block, _servo_one_robot,
)

__all__ = [
    "Layout",
    "PARAMS",
    "x_layout",
    "Z_LAYOUT",
    "C_LAYOUT",
    "W_LAYOUT",
    "N_PARAMS",
    "pack_params",
    "pack_controller",
    "pack_constants",
    "r_layout",
    "servo_steps",
    "NO_INFO",
    "INFO_W",
    "kernel_for",
    "compiled_entry",
    "small_batch",
    "ChosenKernel",
    "KERNEL_POLICIES",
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


# --------------------------------------------------------------------- entry points
@_jit
def _take_actions(X, C, act, stepping):
    """Validate (finite) and take the normalised actions; returns the first bad robot or -1."""
    n = X.shape[0]
    for i in range(n):
        if stepping[i] and not (math.isfinite(act[i, 0]) and math.isfinite(act[i, 1]) and math.isfinite(act[i, 2])):
            return i
    own = C[C_OWNRES] != 0.0
    sc = C[C_RSCALE]
    lbw = C[C_LOGBW]  # action_mode "bandwidth": the action is the log of each joint's bandwidth scale (/ ln ratio)
    beta = C[C_BWBETA]  # bandwidth_tau: the log scale's low-pass coefficient (1: none)
    for i in range(n):
        if stepping[i]:
            for k in range(3):
                a = min(max(float(act[i, k]), -1.0), 1.0)
                X[i, X_PREV + k] = X[i, X_ACT + k]
                X[i, X_ACT + k] = a
                if own:
                    X[i, X_RES + k] = sc * a
                if lbw != 0.0:
                    if beta == 1.0:
                        X[i, X_GAIN + k] = math.exp(lbw * a)
                    else:
                        ls = math.log(X[i, X_GAIN + k])
                        X[i, X_GAIN + k] = math.exp(ls + beta * (lbw * a - ls))
    return -1


@_jit
def _layout(R):
    """Offsets of the via points and the knot times in ``R`` (:func:`r_layout` of the k_max its width holds)."""
    k_max = (R.shape[1] - _R_WIDTH_0) // _R_WIDTH_PER_POINT
    return R_VIA, _R_KNOTS_0 + _R_KNOTS_PER_POINT * k_max


@_jit
def _index_stepping(Z, stepping):
    """Write the stepping robots' indices into Z[:, Z_IDX]; return how many."""
    m = 0
    for i in range(stepping.shape[0]):
        if stepping[i]:
            Z[m, Z_IDX] = i
            m += 1
    return m


@_jit
def _servo_serial(X, Z, R, C, obs, act, stepping, noise, work, info):
    bad = _take_actions(X, C, act, stepping)
    if bad >= 0:
        return bad
    m = _index_stepping(Z, stepping)
    vo, ko = _layout(R)
    for b in range((m + BLOCK - 1) // BLOCK):
        _servo_block(b, m, work, X, Z, R, C, obs, noise, vo, ko, info)
    return -1


#: Lanes of a 512-bit vector of doubles: the AVX-512 build's lane loops run in steps of this many lanes.
WIDE = 8


def small_batch(n: int) -> bool:
    """Whether a batch of ``n`` robots runs :func:`_servo_small`: fewer than :data:`WIDE` robots (a single env), or at
    most :data:`SERIAL_MAX` whose last block leaves :data:`WIDE` / 2 or more lanes past a multiple of :data:`WIDE`.

    Measured on the project's AVX-512 machine, one process, both kernels alternating (``_servo_small`` from the
    x86-64-v3 build against ``_servo_serial`` from the x86-64-v4-512 one; ``python benchmarks/bench_single.py --n 1 2
    3 5 6 7 8 9 10 11 12 13 16 20 24 28 33 48 64`` measures it again): the AVX-512 build took 1.14-1.34x the
    time a robot at N = 1-3, 1.69-2.22x at 5-7, 1.65x at 12 and 13, 1.38x at 20, 1.18x at 28, but 0.90x at 8,
    0.94-1.04x at 9-11, 0.75-0.83x at 16, 24, 33, 48 and 64: its lanes past a multiple of 8 run scalar code, slower
    than the AVX2 build's 4-lane vectors."""
    return n < WIDE or (n <= SERIAL_MAX and n % WIDE >= WIDE // 2)


@_jit
def _servo_small(X, Z, R, C, obs, act, stepping, noise, work, info):
    """:func:`_servo_serial` for the batches of :func:`small_batch` (a single env), compiled as a function of its own.

    The same code and results; apart so that its shipped machine code can come from another CPU target than the
    other batches' (:data:`pdr_gym.kernel_cache.PREFERRED_TARGETS`): the AVX-512 build, which runs full blocks
    fastest, runs a block of a few lanes, or the lanes past its last multiple of 8, slower than the AVX2 one. Its
    compiled library carries its own build of what it calls, as every caller's does.

    One stepping robot (a single env's every step) runs :func:`_servo_one_robot`, the block with its lane count a
    compile-time constant: the same results as :func:`_servo_serial`'s block, to the bit, in less time.
    """
    bad = _take_actions(X, C, act, stepping)
    if bad >= 0:
        return bad
    m = _index_stepping(Z, stepping)
    vo, ko = _layout(R)
    if m == 1:
        _servo_one_robot(work, X, Z, R, C, obs, noise, vo, ko, info)
        return -1
    for b in range((m + BLOCK - 1) // BLOCK):
        _servo_block(b, m, work, X, Z, R, C, obs, noise, vo, ko, info)
    return -1


@cached_njit(nogil=True, parallel=True, error_model="numpy")
def _servo_parallel(X, Z, R, C, obs, act, stepping, noise, work, info):
    bad = _take_actions(X, C, act, stepping)
    if bad >= 0:
        return bad
    m = _index_stepping(Z, stepping)
    vo, ko = _layout(R)
    for b in nb.prange((m + BLOCK - 1) // BLOCK):
        # prange's index is unsigned: cast, so that the serial and the parallel entry share one _servo_block
        _servo_block(np.int64(b), m, np.empty(NW * BLOCK), X, Z, R, C, obs, noise, vo, ko, info)
    return -1


def _servo_one_thread(X, Z, R, C, obs, act, stepping, noise, work, info):
    """:func:`_servo_parallel` on the calling thread alone (``numba.set_num_threads(1)`` for the call).

    The one-thread choice of :class:`ChosenKernel`: at N = 4096 it runs about 8 % faster than the serial build
    :func:`_servo_serial` (955k against 883k agent steps/s with a busy core, 946k against 876k without; the
    same blocks, the same results), for 2.6 us of thread-count switching a call."""
    prev = nb.get_num_threads()
    nb.set_num_threads(1)
    try:
        return _servo_parallel(X, Z, R, C, obs, act, stepping, noise, work, info)
    finally:
        nb.set_num_threads(prev)


class ChosenKernel(KernelChooser):
    """The servo loop of a batch larger than :data:`SERIAL_MAX`: on every thread or on one, chosen at run time.

    A :class:`pdr_gym.kernel_choice.KernelChooser` (how it chooses, and its options) of the one-thread build
    (:func:`_servo_one_thread`, the parallel build on the calling thread, faster than the serial build) and the
    parallel one (:func:`_servo_parallel`); both give identical results (the blocks of robots are independent).
    """

    def __init__(self, policy: str | None = None, **options: Any) -> None:
        super().__init__((_servo_one_thread, _servo_parallel), policy, **options)


def kernel_for(n: int):
    """The compiled :func:`servo_steps` for a batch of n robots: serial up to :data:`SERIAL_MAX` (:func:`_servo_small`
    for a :func:`small_batch`, else :func:`_servo_serial`), else a :class:`ChosenKernel` (parallel or serial, whichever
    runs faster here and now)."""
    if small_batch(n):
        return _servo_small
    return _servo_serial if n <= SERIAL_MAX else ChosenKernel()


def compiled_entry(kernel, *args):
    """The compiled code ``kernel`` runs for arguments of these types, callable without numba's dispatch.

    A numba dispatcher chooses its compiled version by the types of the arguments (``typeof`` of each array,
    then the overload's match) at every call: about 1 us of a 10-array call, a few percent of a single env's step.
    For a caller whose arrays never change type (:meth:`pdr_gym.envs.core.TrackingCore.advance_all`), this
    returns that version's entry point (loaded or compiled now, as a first call would): the same code, for the
    unboxing of the arrays alone. It checks no type: the caller passes arrays of the types of ``args`` (dtype,
    dimensions, C order, writeable), or the call reads memory wrongly. Anything that is not a dispatcher (a
    :class:`ChosenKernel`, or the Python function under ``NUMBA_DISABLE_JIT``) comes back as it is.
    """
    if not isinstance(kernel, Dispatcher):
        return kernel
    return kernel.compile(tuple(nb.typeof(a) for a in args))


def servo_steps(X, Z, R, C, obs, act, stepping, noise, work=None, info=None) -> int:
    """Take the agents' actions and advance the stepping robots by one agent step, in place.

    Args:
        X: float64 (N, :func:`x_layout` width), columns ``X_*``: carriage positions
            ``d`` (m) and velocities (m/s), time (s), residual force (N; written
            from the action unless ``C[C_OWNRES] == 0``), external platform force
            (N), the action taken (clipped); written: tracking error at the final
            state (m), the baseline's force there (N), the last applied (saturated)
            force (N), sums over the plant steps of the squared tracking error
            (m^2), max |error| (m), sum of squared applied force (N^2), the reward;
            read: the trajectory duration (s, for the phase); then the servo-loop
            perturbation settings and states and the delay ring buffers.
        Z: int64 (N, NZ), columns ``Z_*`` (:data:`Z_LAYOUT`): status (written, ``STATUS_*``), agent
            steps taken (incremented), episode length, number of segments,
            terminated and truncated flags (written), delays (plant steps), ring
            head, current segment.
        R: float64 (N, :func:`r_layout` width): plant and controller-model
            parameters (:func:`pack_params`), via points (m) and knot times (s).
        C: float64 (NC,) (:data:`C_LAYOUT`), :func:`pack_constants`.
        obs: out (N, 22) float32 observation (layout in ``envs/core.py``).
        act: (N, 3) float32 or float64 normalised actions; robots not stepping are ignored.
        stepping: bool (N,), the robots to advance.
        noise: standard normal draws (N, n_sub, 9) for the measured position,
            velocity and the actuator force, scaled by ``X_SIG*``; shape (N, 0, 9)
            when the loop is noise-free.
        work: float64 scratch (NW * BLOCK,) for the serial build (allocated if None).
        info: out, float64 (N, :data:`INFO_W`) C-contiguous, or None: each stepping robot's row gets its info block
            as the step leaves it in X (the columns from ``X_ERR``: tracking error (m), baseline, applied and residual
            force (N), the step's sums of squared error (m^2), max |error| (m), sum of squared force (N^2)), so
            that a vector env returns them without copying X's columns; other rows are not touched.

    Returns:
        -1, or the index of the first stepping robot whose action is not finite
        (then nothing was changed).

    The servo loop at each plant step: the controller measures the state (plus
    noise, through the optional first-order low-pass filter
    ``y += alpha (y_meas - y)``, ``Z_MDELAY`` steps late), its command plus the
    residual reaches the actuator ``Z_ADELAY`` steps late, plus actuator noise,
    through the optional first-order lag ``tau`` (``X_LAG``), saturated.
    """
    if work is None:
        work = np.empty(NW * BLOCK)
    if info is None:
        info = NO_INFO
    elif info.shape != (X.shape[0], INFO_W) or info.dtype != np.float64 or not info.flags.c_contiguous:
        raise ValueError(f"info must be a C-contiguous float64 array of shape {(X.shape[0], INFO_W)} or None, got "
                         f"{info.dtype} {info.shape}")
    return kernel_for(X.shape[0])(X, Z, R, C, obs, act, stepping, noise, work, info)


#: The kernels' ``info`` when no info block is wanted: no rows, so the kernel writes none (writeable, as a step's own
#: info array is: a read-only one would be another argument type, compiled apart).
NO_INFO = np.empty((0, INFO_W))


# --------------------------------------------------------------------- single-robot entry points (tests, benchmarks)
@_jit_nrt
def _one_robot_w(p, d, v, Q, F):
    W = np.zeros(NW * BLOCK)
    for c in range(N_PARAMS):
        W[(W_P + c) * BLOCK] = p[c]
        W[(W_MP + c) * BLOCK] = p[c]
    for k in range(3):
        W[(W_SD + k) * BLOCK] = W[(W_ND + k) * BLOCK] = W[(W_Y + k) * BLOCK] = d[k]
        W[(W_SV + k) * BLOCK] = W[(W_NV + k) * BLOCK] = W[(W_IV + k) * BLOCK] = v[k]
        W[(W_QC + k) * BLOCK] = Q[k]
        W[(W_F + k) * BLOCK] = F[k]
    W[W_OK * BLOCK] = 1.0
    return W


def _column(W: NDArray[np.float64], row: int) -> NDArray[np.float64]:
    return np.array([W[(row + k) * BLOCK] for k in range(3)])


def accel_row(p, d, v, Q, F):
    """Plant acceleration (m/s^2) of one robot from a packed parameter row (tests)."""
    W = _one_robot_w(p, np.asarray(d, float), np.asarray(v, float), np.asarray(Q, float), np.asarray(F, float))
    _accel_blk(W, 1, p[_FC] > 0.0, False)
    return W[W_OK * BLOCK] != 0.0, _column(W, W_KA)


def inverse_dynamics_row(p, d, v, a):
    """Rigid-body joint forces (N) of one robot from a packed parameter row (tests)."""
    z = np.zeros(3)
    W = _one_robot_w(p, np.asarray(d, float), np.asarray(v, float), z, z)
    for k in range(3):
        W[(W_IA + k) * BLOCK] = a[k]
    _invdyn_blk(W, 1)
    return W[W_BOK * BLOCK] != 0.0, _column(W, W_B)


@_jit_nrt
def fuzzy_errors(C, e_cm):
    """The kernel's fuzzy output (output units) for errors e (M, 3) in cm (tests)."""
    m = e_cm.shape[0]
    out = np.empty_like(e_cm)
    W = np.zeros(NW * BLOCK)
    g0 = C[C_FZGAIN]
    for lo_ in range(0, m, BLOCK):
        n = min(BLOCK, m - lo_)
        for j in range(n):
            for k in range(3):
                W[(W_R + k) * BLOCK + j] = e_cm[lo_ + j, k] / _M_TO_CM
                W[(W_Y + k) * BLOCK + j] = 0.0
        _fuzzy_blk(W, n, C)
        for j in range(n):
            for k in range(3):
                out[lo_ + j, k] = W[(W_B + k) * BLOCK + j] / g0
    return out

