"""An experimental servo kernel for ``benchmarks/bench_schedules.py`` (issue #17, the busy-core goal): the calling
thread and one helper thread share a step's blocks, and a block the helper holds when the caller has run out of
work is computed again by the caller (speculatively), so that a descheduled helper never holds the step.

Why: with one core kept busy by another process, the parallel kernel's step ends at a barrier that waits for a
thread the scheduler has taken off its core (for a time slice, milliseconds), so the chooser
(:class:`pdr_gym.servo.ChosenKernel`) runs the one-thread build, which is at best as fast as one thread. Beating it
needs the second core's share without waiting for it. Here:

* the caller (``main``) validates the actions, indexes the stepping robots, resets the step's block states and
  publishes the step (an epoch number); the helper (a Python thread, woken once a step or spinning between steps)
  takes blocks too, from the same atomic counter;
* a block is computed in the taker's own scratch (the state is read, not written, until the block's write-back),
  then committed by whoever first moves its state from "claimed" to "committing" (a compare-and-swap) and writes it
  back; the other's copy is dropped. Block states carry the epoch, so a helper that wakes up late in a later step
  can commit nothing of it;
* when the counter is exhausted, the caller computes every block still claimed by the helper itself, and waits only
  for a block the helper is writing back (a few per cent of a block's time).

The same block code as the shipped kernels, so the same results to the bit (``bench_schedules.py`` checks it against
the default kernel, with the helper taking part), for the tasks it serves: in a perturbed task a block's plant steps
move the delay lines before its write-back (``Z_HEAD``, incremented), so a block computed twice would move a delay
line twice; :class:`SharedKernel` refuses perturbed tasks. A helper that wakes late also reads rows that Python is
rewriting (a reset); what it computes is dropped. It reaches into :mod:`pdr_gym.servo`'s private stages on purpose.
The shipped kernel grew from it (:class:`pdr_gym.servo.SharedKernel`, :mod:`pdr_gym.servo_shared`): there every
thread, not only the caller, computes again a block another holds, the segment hint is written back with the rest,
and the workers take each step's arrays from a mailbox; this one stays as the design it was measured against
(README's schedule table and the paragraph after it).
"""

from __future__ import annotations

import threading
from typing import Any

import numba as nb
import numpy as np

from pdr_gym.servo import BLOCK, NW, _index_stepping, _layout, _take_actions
from pdr_gym.servo_layout import C_PERTURB
from pdr_gym.servo_shared import (
    BY_CALLER, BY_WORKERS, CLAIMED, CTL_FIXED, DONE, EPOCH, FREE, KO, NBLOCKS, NDONE, NEXT, NROBOTS, REDONE, STOP, VO,
    _run_block, cas, cpu_pause, load_acq, store_rel,
)
from pdr_gym.servo_shared import take_from_counter as _take_blocks  # the counter; this kernel has no sweep

# ctl's slots, a block's states (epoch * 4 + FREE, CLAIMED, COMMITTING or DONE), the atomics, the block's computation
# and write-back and the taking of blocks from the counter are the shipped shared kernel's (pdr_gym.servo_shared, which
# grew from this kernel: there every thread also sweeps, computing again what another holds); the blocks the caller
# wrote back (MINE) and the helper (HELPED) are its counts of the caller's and the workers'; one slot of this kernel's
# own after them: the epoch a returned helper served last (-1 while it runs)
MINE, HELPED, RETURNED = BY_CALLER, BY_WORKERS, CTL_FIXED


_jit = nb.njit(nogil=True, error_model="numpy", fastmath={"contract", "nsz", "arcp"}, _nrt=False)


@_jit
def shared_main(X, Z, R, C, obs, act, stepping, noise, work, info, ctl, state, e):
    """The caller's side of step e: the kernel's preamble, its share of the blocks, the helper's leftovers."""
    bad = _take_actions(X, C, act, stepping)
    m = 0 if bad >= 0 else _index_stepping(Z, stepping)
    nbk = (m + BLOCK - 1) // BLOCK
    for b in range(nbk):
        store_rel(state, b, e * 4 + FREE)
    store_rel(ctl, NEXT, 0)
    store_rel(ctl, NDONE, 0)
    ctl[NBLOCKS] = nbk
    ctl[NROBOTS] = m
    ctl[VO], ctl[KO] = _layout(R)
    store_rel(ctl, EPOCH, e)  # publishes the step
    if bad >= 0:
        return bad
    ctl[MINE] += _take_blocks(e, work, X, Z, R, C, obs, noise, info, ctl, state)
    for b in range(nbk):
        s = load_acq(state, b)
        if s == e * 4 + DONE:
            continue
        if s == e * 4 + FREE and cas(state, b, e * 4 + FREE, e * 4 + CLAIMED):
            s = e * 4 + CLAIMED  # counted by a late helper, not claimed: the caller's own
        else:
            s = load_acq(state, b)
            ctl[REDONE] += 1 if s == e * 4 + CLAIMED else 0
        if s == e * 4 + CLAIMED and _run_block(b, e, work, X, Z, R, C, obs, noise, info, ctl, state):
            ctl[MINE] += 1
            continue
        while load_acq(state, b) != e * 4 + DONE:  # the helper is writing it back
            cpu_pause()
    return -1


@_jit
def helper_one(X, Z, R, C, obs, noise, work, info, ctl, state, e, max_spins):
    """The helper's side of step e (woken for it): waits up to ``max_spins`` pauses for the step to be published."""
    spins = 0
    while load_acq(ctl, EPOCH) < e:
        cpu_pause()
        spins += 1
        if spins > max_spins:
            return 0
    if load_acq(ctl, EPOCH) != e:
        return 0
    done = _take_blocks(e, work, X, Z, R, C, obs, noise, info, ctl, state)
    ctl[HELPED] += done
    return done


@_jit
def helper_loop(X, Z, R, C, obs, noise, work, info, ctl, state, e, max_spins):
    """The helper serving steps e + 1, e + 2, ... with these arrays, spinning between them; returns (noting the last
    epoch it served in ctl[RETURNED]) after ``max_spins`` pauses without a step, or when asked to stop."""
    done = 0
    while True:
        spins = 0
        while load_acq(ctl, EPOCH) <= e:
            if load_acq(ctl, STOP) != 0 or spins > max_spins:
                store_rel(ctl, RETURNED, e)
                return done
            cpu_pause()
            spins += 1
        e = load_acq(ctl, EPOCH)
        got = _take_blocks(e, work, X, Z, R, C, obs, noise, info, ctl, state)
        ctl[HELPED] += got
        done += got


class SharedKernel:
    """A servo kernel (the ten arrays of :func:`pdr_gym.servo.servo_steps`) whose blocks the calling thread shares
    with a helper thread. ``spin``: the helper spins between steps (up to ``max_spins`` pauses, then sleeps until
    the next step) instead of sleeping after each; it keeps the arrays of its first step, so the caller stops and
    restarts it when they change (a spinning helper needs the step's info block to be the same array every step).
    """

    def __init__(self, spin: bool = False, max_spins: int = 200_000, max_blocks: int = 1 << 16) -> None:
        self.spin, self.max_spins = spin, max_spins
        self.ctl = np.zeros(CTL_FIXED + 1, np.int64)
        self.ctl[RETURNED] = 0
        self.state = np.zeros(max_blocks, np.int64)
        self.helper_work = np.empty(NW * BLOCK)
        self.epoch = 0
        self.wakes = 0
        self._job: tuple[Any, ...] | None = None
        self._start = 0
        self._wake = threading.Event()
        self._compiled = False
        self._thread = threading.Thread(target=self._serve, daemon=True, name="pdr-gym helper")
        self._thread.start()

    def _compile(self, job: tuple[Any, ...]) -> None:
        """Compile the helper's functions for these arrays here, before the helper's first step (compiled on its
        thread, the first steps' blocks would all be the caller's)."""
        X, Z, R, C, obs, noise, info = job
        ctl = np.zeros(CTL_FIXED + 1, np.int64)
        ctl[EPOCH], ctl[STOP] = 2, 1  # both return at once: a later step is published, and the helper is stopped
        helper_one(X, Z, R, C, obs, noise, self.helper_work, info, ctl, self.state, 1, 0)
        helper_loop(X, Z, R, C, obs, noise, self.helper_work, info, ctl, self.state, 2, 0)
        self._compiled = True

    def _serve(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            job = self._job
            if job is None:
                return
            fn = helper_loop if self.spin else helper_one
            X, Z, R, C, obs, noise, info = job
            fn(X, Z, R, C, obs, noise, self.helper_work, info, self.ctl, self.state, self._start, self.max_spins)

    def __call__(self, X, Z, R, C, obs, act, stepping, noise, work, info):  # type: ignore[no-untyped-def]
        if C[C_PERTURB] != 0.0:
            raise ValueError("SharedKernel: a perturbed task's plant steps increment its delay lines' heads before the "
                             "write-back, which a block computed twice would do twice; only unperturbed tasks")
        self.epoch += 1
        job = (X, Z, R, C, obs, noise, info)
        if not self._compiled:
            self._compile(job)
        if not self.spin:
            self._job, self._start = job, self.epoch
            self._wake.set()
        else:
            if self._job is not None and any(a is not b for a, b in zip(job, self._job)) \
                    and self.ctl[RETURNED] == -1:
                self.ctl[STOP] = 1  # the arrays changed: stop the spinning helper, wait until it has returned
                while self.ctl[RETURNED] == -1:
                    pass
                self.ctl[STOP] = 0
            if self.ctl[RETURNED] != -1:  # the helper has returned (or never started): start it on these arrays
                self._job, self._start = job, self.epoch - 1
                self.ctl[RETURNED] = -1
                self.wakes += 1
                self._wake.set()
        return shared_main(X, Z, R, C, obs, act, stepping, noise, work, info, self.ctl, self.state, self.epoch)

    @property
    def helped(self) -> int:
        """Blocks the helper has written back."""
        return int(self.ctl[HELPED])

    def close(self) -> None:
        self.ctl[STOP] = 1
        self._job = None
        self._wake.set()
        self._thread.join(timeout=5.0)
