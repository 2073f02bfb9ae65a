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
* :mod:`pdr_gym.servo_shared`: the shared kernel's compiled protocol (atomics, the workers' loop), which
  :class:`SharedKernel` runs.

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
larger ones run their blocks on the calling thread and a worker thread a core more, which take blocks from
one counter with no barrier (:class:`SharedKernel`, :mod:`pdr_gym.servo_shared`), or by ``PDR_GYM_KERNEL`` on
one thread or all (``prange``, :class:`ChosenKernel`).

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

import atexit
import math
import os
import threading
import time
import weakref
from typing import Any

import numba as nb
from numba.core.dispatcher import Dispatcher
import numpy as np
from numpy.typing import NDArray

from pdr_gym import _compile_notice  # noqa: F401  (says so on stderr when the kernels compile: a cold cache)
from pdr_gym.kernel_choice import KERNEL_POLICIES, KernelChooser
from pdr_gym import servo_shared as _shared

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
    "SharedKernel",
    "KERNEL_POLICIES",
    "SERVO_POLICIES",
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
        if policy is None and os.environ.get("PDR_GYM_KERNEL") == "shared":  # the shared kernel's own chooser
            policy = "auto"
        super().__init__((_servo_one_thread, _servo_parallel), policy, **options)


@_jit
def _servo_shared(X, Z, R, C, obs, act, stepping, noise, work, info, ctl, state, e):
    """The caller's side of step ``e`` of :class:`SharedKernel`: the actions and the stepping robots' indices, the
    step published to the workers (:mod:`pdr_gym.servo_shared`), then its own share of the blocks and the sweep; returns
    when every block is done (-1), or the first robot whose action is not finite, before anything is published."""
    bad = _take_actions(X, C, act, stepping)
    if bad >= 0:
        return bad
    m = _index_stepping(Z, stepping)
    nbk = (m + BLOCK - 1) // BLOCK
    for b in range(nbk):
        _shared.store_rel(state, b, e * 4 + _shared.FREE)
    _shared.store_rel(ctl, _shared.NEXT, 0)
    _shared.store_rel(ctl, _shared.NDONE, 0)
    ctl[_shared.NBLOCKS] = nbk
    ctl[_shared.NROBOTS] = m
    vo, ko = _layout(R)
    ctl[_shared.VO] = vo
    ctl[_shared.KO] = ko
    _shared.post_arrays(ctl, X, Z, R, C, obs, noise, info)
    _shared.store_rel(ctl, _shared.EPOCH, e)  # publishes the step
    ctl[_shared.BY_CALLER] += _shared.take_blocks(e, work, X, Z, R, C, obs, noise, info, ctl, state)
    return -1


#: How a large batch's servo loop runs (``PDR_GYM_KERNEL``): ``"shared"`` (the default, :class:`SharedKernel`), or one of
#: :class:`ChosenKernel`'s policies (``"auto"``: the one-thread or the parallel build, whichever runs faster now;
#: ``"serial"``, ``"parallel"``).
SERVO_POLICIES = ("shared", *KERNEL_POLICIES)


def _default_workers() -> int:
    """Worker threads of a :class:`SharedKernel`: one less than the cores numba may use (``NUMBA_NUM_THREADS``) and
    this process may run on (its CPU affinity)."""
    cores = int(nb.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]  # (set as numba.config loads)
    if hasattr(os, "sched_getaffinity"):
        cores = min(cores, len(os.sched_getaffinity(0)))
    return max(0, cores - 1)


def _aligned_scratch() -> NDArray[np.float64]:
    """A block's scratch (:data:`NW` x :data:`BLOCK` float64), 64-byte aligned. Its rows are 256 bytes: numpy's 16-byte
    alignment can leave every vector of four lanes across two cache lines (measured: a block's agent step about 5 %
    slower with the scratch 16 bytes off a 32-byte boundary than aligned, ``const_accel``, one thread)."""
    buf = np.empty(NW * BLOCK + 8)
    k = ((-buf.ctypes.data) % 64) // 8
    return buf[k:k + NW * BLOCK]


_LIVE_SHARED: "weakref.WeakSet[SharedKernel]" = weakref.WeakSet()


@atexit.register
def _stop_shared_kernels() -> None:
    """Stop every shared kernel's workers before the interpreter frees the arrays they read."""
    for kern in list(_LIVE_SHARED):
        kern.close()


class SharedKernel:
    """The servo loop of a batch larger than :data:`SERIAL_MAX` on the calling thread and ``workers`` worker threads,
    with no barrier: a step ends when its blocks are done by whichever threads are on a core.

    Every thread takes blocks of robots from one counter, and when it is empty computes again any block another is
    still computing (:mod:`pdr_gym.servo_shared`: the protocol), so a thread that the scheduler has taken off its core,
    beside another busy process, holds no step: the caller finishes it alone if it must. The parallel build's step
    ends at a barrier that waits for every thread (:class:`ChosenKernel` therefore runs the one-thread build beside
    a busy core). The same block code as the other builds: the same results to the bit
    (``tests/test_servo_shared.py``).

    The workers are Python threads running compiled code without the GIL; between steps each spins ``spins``
    pauses, then sleeps in growing intervals, and it ends after ``idle_us`` microseconds without a step (the next
    step starts it again). A perturbed task (:data:`C_PERTURB`: its plant steps move delay lines, which a block
    computed twice would move twice), a kernel with no workers (one core) and arrays the workers cannot view
    (not C-contiguous, or other dtypes) run on a :class:`ChosenKernel` (policy ``"auto"``) instead.

    Args:
        n: the batch's robots (the rows of ``X``).
        workers: worker threads (default: :func:`_default_workers`, one less than the cores).
        spins: pauses a waiting worker spins before it sleeps (about 0.1 ms on a 2.45 GHz AMD EPYC).
        idle_us: microseconds of sleep without a step after which a worker ends.
    """

    def __init__(self, n: int, workers: int | None = None, spins: int = 4000, idle_us: int = 200_000) -> None:
        k = _default_workers() if workers is None else workers
        for name, value, low in (("n", n, 1), ("workers", k, 0), ("spins", spins, 0), ("idle_us", idle_us, 0)):
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"SharedKernel {name} must be an integer >= {low}, got {value!r}")
        self.n, self.workers, self.spins, self.idle_us = n, k, spins, idle_us
        self.ctl = np.zeros(_shared.CTL_FIXED + 2 * k, np.int64)
        self.state = np.zeros((n + BLOCK - 1) // BLOCK, np.int64)
        self._scratch = [_aligned_scratch() for _ in range(k + 1)]  # the workers', then the caller's
        self._threads: list[threading.Thread | None] = [None] * k
        self.epoch = 0
        self.starts = 0  # worker threads started
        self._held: tuple[Any, ...] | None = None  # the arrays the workers read, kept alive while they may
        self._pid = os.getpid()
        self._chosen: ChosenKernel | None = None
        self._compiled = False
        _LIVE_SHARED.add(self)

    @property
    def chosen(self) -> ChosenKernel:
        """The :class:`ChosenKernel` that runs what the workers cannot (made at first use)."""
        if self._chosen is None:
            self._chosen = ChosenKernel("auto")
        return self._chosen

    def _viewable(self, X, Z, R, C, obs, noise, info) -> bool:  # type: ignore[no-untyped-def]
        """Whether the workers can view these arrays from their addresses and shapes (as the caller's types)."""
        kinds = ((X, np.float64, 2), (Z, np.int64, 2), (R, np.float64, 2), (C, np.float64, 1), (obs, np.float32, 2),
                 (noise, np.float64, 3), (info, np.float64, 2))
        return X.shape[0] == self.n and all(a.dtype == dt and a.ndim == nd and a.flags.c_contiguous and a.flags.aligned
                                            for a, dt, nd in kinds)

    def _quiesce(self) -> None:
        """Wait until no worker is inside a step (so that the arrays they read may change or go)."""
        while any(self.ctl[_shared.WORKING + 2 * w] != 0 for w in range(self.workers)):
            time.sleep(0)

    def _start_workers(self) -> None:
        if not self._compiled:  # compiled (or loaded) here: on a worker's thread, the first steps would be the caller's
            ctl = np.zeros_like(self.ctl)
            ctl[_shared.STOP] = 1
            _shared.worker_loop(ctl, self.state, self._scratch[0], 0, 0, 0)
            self._compiled = True
        for w in range(self.workers):
            run = _shared.WORKING + 2 * w + 1
            if self.ctl[run] == 0:  # set here, cleared by the worker as it ends
                self.ctl[run] = 1
                self.starts += 1
                t = threading.Thread(target=_shared.worker_loop, name=f"pdr-gym worker {w}", daemon=True,
                                     args=(self.ctl, self.state, self._scratch[w], w, self.spins, self.idle_us))
                t.start()
                self._threads[w] = t

    def __call__(self, X, Z, R, C, obs, act, stepping, noise, work, info):  # type: ignore[no-untyped-def]
        if C[C_PERTURB] != 0.0 or self.workers == 0:
            return self.chosen(X, Z, R, C, obs, act, stepping, noise, work, info)
        if self._pid != os.getpid():  # a forked child: its parent's workers are not here
            self._pid = os.getpid()
            self.ctl[_shared.CTL_FIXED:] = 0
            self.ctl[_shared.STOP] = 0
        held = self._held
        if held is None or X is not held[0] or Z is not held[1] or R is not held[2] or C is not held[3] \
                or noise is not held[4]:
            if not self._viewable(X, Z, R, C, obs, noise, info):
                return self.chosen(X, Z, R, C, obs, act, stepping, noise, work, info)
            self._quiesce()
            self._held = (X, Z, R, C, noise)
        elif not (info.flags.c_contiguous and info.dtype == np.float64 and obs.flags.c_contiguous):
            return self.chosen(X, Z, R, C, obs, act, stepping, noise, work, info)
        self.ctl[_shared.STOP] = 0
        self._start_workers()
        self.epoch += 1
        return _servo_shared(X, Z, R, C, obs, act, stepping, noise, self._scratch[-1], info, self.ctl, self.state,
                             self.epoch)

    def counts(self) -> dict[str, int]:
        """Blocks written back by the caller and by the workers, and blocks computed again, since the kernel was made."""
        c = self.ctl
        return {"caller": int(c[_shared.BY_CALLER]), "workers": int(c[_shared.BY_WORKERS]),
                "redone": int(c[_shared.REDONE])}

    def close(self) -> None:
        """Stop the workers and wait (a second at most) for their threads to end; the next call starts them again."""
        if self._pid != os.getpid():
            return
        self.ctl[_shared.STOP] = 1
        self._quiesce()
        for t in self._threads:
            if t is not None and t is not threading.current_thread():
                t.join(timeout=1.0)

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 (interpreter shutdown)
            pass


def kernel_for(n: int):
    """The compiled :func:`servo_steps` for a batch of n robots: serial up to :data:`SERIAL_MAX` (:func:`_servo_small`
    for a :func:`small_batch`, else :func:`_servo_serial`), else, by ``PDR_GYM_KERNEL`` (:data:`SERVO_POLICIES`), a
    :class:`SharedKernel` (the default) or a :class:`ChosenKernel` of that policy."""
    if small_batch(n):
        return _servo_small
    if n <= SERIAL_MAX:
        return _servo_serial
    policy = os.environ.get("PDR_GYM_KERNEL", "shared")
    if policy not in SERVO_POLICIES:
        raise ValueError(f"kernel policy (PDR_GYM_KERNEL) must be one of {SERVO_POLICIES}, got {policy!r}")
    return SharedKernel(n) if policy == "shared" else ChosenKernel(policy)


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

