"""The compiled side of the servo loop's shared kernel: blocks taken from one counter, no barrier.

Part of :mod:`pdr_gym.servo` (whose :class:`pdr_gym.servo.SharedKernel` runs it). A parallel step that ends at a
barrier waits for its slowest thread, and beside another busy process that is a thread the scheduler has taken off
its core for a time slice (milliseconds). Here the calling thread and ``k`` worker threads take a step's blocks of
robots from one atomic counter, and once the counter is empty every one of them computes again any block still being
computed by another (the other's copy is dropped), so no one thread holds the step: the step ends when the blocks are
done by whichever threads are on a core, the caller among them.

The protocol (``ctl``, ``state``: int64 arrays the caller and the workers share):

* the caller takes the actions and indexes the stepping robots (as every kernel does), sets each block's state to
  ``FREE`` of the new epoch (a step's number), writes the step's arrays (addresses and shapes) into ``ctl``'s
  mailbox, and publishes the epoch (a release store);
* a thread takes block ``b`` from the counter and claims it (compare-and-swap ``FREE -> CLAIMED``), computes it in
  its own scratch (the batch's arrays are read, not written, until then: :func:`pdr_gym.servo_kernels._block_plant_steps`),
  and writes it back (:func:`pdr_gym.servo_kernels._finish`) if it is the first to move it from ``CLAIMED`` to
  ``COMMITTING``; then ``DONE`` and the count of done blocks;
* when the counter is exhausted a thread sweeps: it computes every block still ``CLAIMED`` (or ``FREE``), and waits
  only for blocks being written back. The caller returns when every block is done.

States carry the epoch (``epoch * 4 + phase``), so a worker that wakes late, in a later step, can neither claim nor
commit anything of the old one. The same block code as the other kernels, hence the same results to the bit
(``tests/test_servo_shared.py``). A block computed twice, or late, must write nothing of the batch before its
write-back: unperturbed it writes nothing (the segment search's hint, ``Z_SEG``, is kept in the block's scratch and
written back by :func:`pdr_gym.servo_kernels._finish`); a perturbed task's plant steps move its delay lines
(``Z_HEAD``, the ring buffers in X), which a block computed twice would move twice, so
:class:`pdr_gym.servo.SharedKernel` runs perturbed tasks on the chooser's kernels instead.

The atomics are LLVM's (``atomicrmw``, ``cmpxchg``, acquire loads, release stores) through numba intrinsics; a
waiting thread spins with the CPU's ``pause`` (x86; nothing elsewhere), then sleeps in ``usleep`` for growing
intervals, and a worker returns after ``idle_us`` of sleep without a step.
"""

from __future__ import annotations

import platform
from typing import Any

import llvmlite.ir as ir
import numba as nb
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from pdr_gym.servo_kernels import _block_plant_steps, _finish
from pdr_gym.servo_layout import BLOCK
from pdr_gym.servo_plant import _jit, _jit_nrt

# ctl's slots. The step: its epoch, the block counter, blocks, robots, blocks done, the via points' and knots'
# offsets in R (pdr_gym.servo._layout); the workers: stop flag, how many run; counts: blocks written by the caller,
# by the workers, blocks computed again; the mailbox: each array's address and shape; then two slots a worker
# (the epoch it is serving, 0 while it waits; 1 while its thread runs)
(EPOCH, NEXT, NBLOCKS, NROBOTS, NDONE, VO, KO, STOP, LIVE, BY_CALLER, BY_WORKERS, REDONE,
 X_PTR, X_ROWS, X_COLS, Z_PTR, Z_ROWS, Z_COLS, R_PTR, R_ROWS, R_COLS, C_PTR, C_LEN,
 OBS_PTR, OBS_ROWS, OBS_COLS, NOISE_PTR, NOISE_ROWS, NOISE_SUB, NOISE_COLS, INFO_PTR, INFO_ROWS, INFO_COLS,
 WORKING) = range(34)
#: ``ctl``'s slots before the workers' (two a worker: the epoch it serves, whether it runs): its length is this + 2 k.
CTL_FIXED = WORKING
FREE, CLAIMED, COMMITTING, DONE = range(4)  # a block's phase: its state is epoch * 4 + one of these

_X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


def _ptr(context: Any, builder: Any, sig: Any, args: Any) -> Any:
    ary = context.make_array(sig.args[0])(context, builder, args[0])
    return cgutils.get_item_pointer(context, builder, sig.args[0], ary, [args[1]], wraparound=False)


@intrinsic
def fetch_add(typingctx: Any, arr: Any, idx: Any, val: Any) -> Any:
    """``arr[idx] += val`` atomically (sequentially consistent); the old value."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.atomic_rmw("add", _ptr(context, builder, sig, args), args[2], "seq_cst")
    return types.int64(arr, idx, val), codegen


@intrinsic
def cas(typingctx: Any, arr: Any, idx: Any, old: Any, new: Any) -> Any:
    """``arr[idx] = new`` if it is ``old``, atomically (sequentially consistent); whether it was."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        res = builder.cmpxchg(_ptr(context, builder, sig, args), args[2], args[3], "seq_cst", "seq_cst")
        return builder.extract_value(res, 1)
    return types.boolean(arr, idx, old, new), codegen


@intrinsic
def load_acq(typingctx: Any, arr: Any, idx: Any) -> Any:
    """``arr[idx]``, an acquire load."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.load_atomic(_ptr(context, builder, sig, args), "acquire", 8)
    return types.int64(arr, idx), codegen


@intrinsic
def store_rel(typingctx: Any, arr: Any, idx: Any, val: Any) -> Any:
    """``arr[idx] = val``, a release store."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        builder.store_atomic(args[2], _ptr(context, builder, sig, args), "release", 8)
        return context.get_dummy_value()
    return types.void(arr, idx, val), codegen


@intrinsic
def cpu_pause(typingctx: Any) -> Any:
    """The spin-wait hint (x86 ``pause``; nothing on other CPUs)."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        if _X86:
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), []),
                                                "llvm.x86.sse2.pause")
            builder.call(fn, [])
        return context.get_dummy_value()
    return types.void(), codegen


@intrinsic
def usleep(typingctx: Any, us: Any) -> Any:
    """The C library's ``usleep(us)``: this thread sleeps for at least ``us`` microseconds."""
    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(32), [ir.IntType(32)]),
                                            "usleep")
        builder.call(fn, [builder.trunc(args[0], ir.IntType(32))])
        return context.get_dummy_value()
    return types.void(us), codegen


def _pointer_to(dtype: Any) -> Any:
    @intrinsic
    def as_pointer(typingctx: Any, addr: Any) -> Any:
        sig = types.CPointer(dtype)(types.int64)

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            return builder.inttoptr(args[0], context.get_value_type(sig.return_type))
        return sig, codegen
    return as_pointer


_f64_ptr = _pointer_to(types.float64)
_f32_ptr = _pointer_to(types.float32)
_i64_ptr = _pointer_to(types.int64)


@_jit
def _address(a):
    """An array's data address (int64), for the mailbox."""
    return nb.int64(a.ctypes.data)


@_jit
def post_arrays(ctl, X, Z, R, C, obs, noise, info):
    """Write the step's arrays' addresses and shapes into ``ctl``'s mailbox (before the epoch is published)."""
    ctl[X_PTR], ctl[X_ROWS], ctl[X_COLS] = _address(X), X.shape[0], X.shape[1]
    ctl[Z_PTR], ctl[Z_ROWS], ctl[Z_COLS] = _address(Z), Z.shape[0], Z.shape[1]
    ctl[R_PTR], ctl[R_ROWS], ctl[R_COLS] = _address(R), R.shape[0], R.shape[1]
    ctl[C_PTR], ctl[C_LEN] = _address(C), C.shape[0]
    ctl[OBS_PTR], ctl[OBS_ROWS], ctl[OBS_COLS] = _address(obs), obs.shape[0], obs.shape[1]
    ctl[NOISE_PTR], ctl[NOISE_ROWS], ctl[NOISE_SUB], ctl[NOISE_COLS] = (_address(noise), noise.shape[0],
                                                                       noise.shape[1], noise.shape[2])
    ctl[INFO_PTR], ctl[INFO_ROWS], ctl[INFO_COLS] = _address(info), info.shape[0], info.shape[1]


@_jit
def _run_block(b, e, W, X, Z, R, C, obs, noise, info, ctl, state):
    """Compute block b of epoch e (claimed by this thread, or another's) in the scratch W, and write it back if no
    one has; 1 if this call wrote it, else 0."""
    m = ctl[NROBOTS]
    vo, ko = ctl[VO], ctl[KO]
    lo_ = b * BLOCK
    n = min(BLOCK, m - lo_)
    ctrl = _block_plant_steps(W, n, lo_, X, Z, R, C, noise, vo, ko)
    if cas(state, b, e * 4 + CLAIMED, e * 4 + COMMITTING):
        _finish(W, n, lo_, X, Z, R, C, obs, vo, ko, ctrl, info)
        store_rel(state, b, e * 4 + DONE)
        fetch_add(ctl, NDONE, 1)
        return 1
    return 0


@_jit
def take_from_counter(e, W, X, Z, R, C, obs, noise, info, ctl, state):
    """Blocks of step e from the counter while it lasts (and the epoch is e), each claimed, computed and written back
    unless another thread has; the blocks this call wrote."""
    nbk = ctl[NBLOCKS]
    done = 0
    while load_acq(ctl, EPOCH) == e:
        b = fetch_add(ctl, NEXT, 1)
        if b >= nbk:
            break
        if cas(state, b, e * 4 + FREE, e * 4 + CLAIMED):
            done += _run_block(b, e, W, X, Z, R, C, obs, noise, info, ctl, state)
    return done


@_jit
def take_blocks(e, W, X, Z, R, C, obs, noise, info, ctl, state):
    """This thread's part of step e: blocks from the counter while it lasts (:func:`take_from_counter`), then the
    sweep (every block still claimed, computed again) until every block is done or the epoch has moved on; the blocks
    this call wrote."""
    nbk = ctl[NBLOCKS]
    done = take_from_counter(e, W, X, Z, R, C, obs, noise, info, ctl, state)
    while load_acq(ctl, EPOCH) == e and load_acq(ctl, NDONE) < nbk:
        computed = False
        for b in range(nbk):
            s = load_acq(state, b)
            if s == e * 4 + FREE and cas(state, b, s, e * 4 + CLAIMED):  # counted by a thread that did not claim it
                s = e * 4 + CLAIMED
            if s == e * 4 + CLAIMED:
                computed = True
                fetch_add(ctl, REDONE, 1)
                done += _run_block(b, e, W, X, Z, R, C, obs, noise, info, ctl, state)
        if not computed:  # only blocks being written back are left
            cpu_pause()
    return done


@_jit_nrt  # with numba's runtime: numba makes an array view of an address (carray) only there
def worker_loop(ctl, state, W, w, spins, idle_us):
    """Worker ``w``: serves the steps published in ``ctl`` (the arrays from its mailbox) with the scratch W.

    Between steps it spins ``spins`` pauses, then sleeps (8 us, doubling to 256 us); it returns after ``idle_us`` of
    sleep without a step, or when ``ctl[STOP]`` is set, clearing its running flag (``ctl[WORKING + 2 w + 1]``, set
    by the caller as it starts the thread). While it serves step e, ``ctl[WORKING + 2 w]`` is e (0 otherwise): the
    caller waits for 0 before the arrays a worker reads may change. Returns the blocks it wrote back."""
    fetch_add(ctl, LIVE, 1)
    e = load_acq(ctl, EPOCH)
    done = 0
    while True:
        k = 0
        nap = 8
        slept = 0
        while load_acq(ctl, EPOCH) == e:
            if load_acq(ctl, STOP) != 0 or slept > idle_us:
                fetch_add(ctl, LIVE, -1)
                store_rel(ctl, WORKING + 2 * w + 1, 0)
                return done
            if k < spins:
                cpu_pause()
                k += 1
            else:
                usleep(nap)
                slept += nap
                nap = min(2 * nap, 256)
        store_rel(ctl, WORKING + 2 * w, load_acq(ctl, EPOCH))
        e = load_acq(ctl, EPOCH)
        X = nb.carray(_f64_ptr(ctl[X_PTR]), (ctl[X_ROWS], ctl[X_COLS]))
        Z = nb.carray(_i64_ptr(ctl[Z_PTR]), (ctl[Z_ROWS], ctl[Z_COLS]))
        R = nb.carray(_f64_ptr(ctl[R_PTR]), (ctl[R_ROWS], ctl[R_COLS]))
        C = nb.carray(_f64_ptr(ctl[C_PTR]), (ctl[C_LEN],))
        obs = nb.carray(_f32_ptr(ctl[OBS_PTR]), (ctl[OBS_ROWS], ctl[OBS_COLS]))
        noise = nb.carray(_f64_ptr(ctl[NOISE_PTR]), (ctl[NOISE_ROWS], ctl[NOISE_SUB], ctl[NOISE_COLS]))
        info = nb.carray(_f64_ptr(ctl[INFO_PTR]), (ctl[INFO_ROWS], ctl[INFO_COLS]))
        got = take_blocks(e, W, X, Z, R, C, obs, noise, info, ctl, state)
        fetch_add(ctl, BY_WORKERS, got)
        done += got
        store_rel(ctl, WORKING + 2 * w, 0)
