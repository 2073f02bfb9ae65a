"""Which of two builds of a kernel runs a call: the one-thread or the parallel one, whichever is faster now.

Pure Python, apart from the compiled kernels it is given (:class:`pdr_gym.servo.ChosenKernel` gives it the servo
loop's), so that a change here does not touch the compiled code's cache key (:data:`pdr_gym.kernel_cache.SOURCES`).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any, Callable

import numba

__all__ = ["KernelChooser", "KERNEL_POLICIES", "SPIN_COUNT", "launch_threads"]

#: A kernel's signature: the servo loop's ten arrays in, -1 or the first bad robot's index out.
Kernel = Callable[..., Any]


#: libgomp's spin count (``GOMP_SPINCOUNT``) for numba's OpenMP threads, unless the user sets it or
#: ``OMP_WAIT_POLICY``: how long a thread that has finished its share of a parallel step waits actively
#: (spinning) before it sleeps. libgomp's default, 300,000 spins (milliseconds), keeps the thread busy past the
#: end of the step: beside another busy process, it takes the core the calling thread's own work (and the
#: other thread's remaining share) needs. Measured at N = 4096 with one busy core (a /tmp script, paired
#: parallel and one-thread envs in one process; step time parallel / one thread): 1.13-1.28 with the
#: default, 1.08-1.09 with 10,000, 1.00-1.04 with ``OMP_WAIT_POLICY=PASSIVE``; idle at N = 128 (the
#: smallest parallel batch) 0.64-0.81, 0.66-0.72, and 0.77-0.94 (a sleeping thread is slow to wake).
#: And idle between steps (N = 128, 40 steps with 5 ms pauses), numba's other thread took 219 ms of CPU with the
#: default, 22 ms with 10,000, 7.5 ms passive (tests/test_kernel_choice.py).
SPIN_COUNT = 10_000

_launched = False


def launch_threads() -> None:
    """Start numba's threads (as a first parallel call would) with libgomp's spin count :data:`SPIN_COUNT`.

    libgomp reads its settings from the environment once, as it loads; numba loads it when its threads start.
    This sets ``GOMP_SPINCOUNT`` for that moment only (the environment is restored, so an OpenMP library loaded
    later, such as PyTorch's own libgomp, sees what the user set) and does nothing when the user has set
    ``GOMP_SPINCOUNT`` or ``OMP_WAIT_POLICY``, when numba's threads already run, or with a threading layer other
    than OpenMP (which ignores the variable).

    It has no effect either where a libgomp was loaded before: with PyTorch imported first (as in every SB3
    training), numba's OpenMP calls run in PyTorch's libgomp, whose settings were read at ``import torch``
    (measured: numba's other thread took 217 ms of CPU in the idle test of ``tests/test_kernel_choice.py``
    with this function against 218 ms with libgomp's default). There, ``GOMP_SPINCOUNT=10000`` in the
    environment before Python starts gives both libraries the short spin.
    """
    global _launched
    if _launched:
        return
    _launched = True
    ours = not any(key in os.environ for key in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY"))
    if ours:
        os.environ["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    try:
        numba.get_num_threads()  # starts the threading layer if it is not running
    finally:
        if ours:
            del os.environ["GOMP_SPINCOUNT"]


class KernelChooser:
    """Runs each call on one of two builds of a kernel: ``kernels[0]`` on one thread ("serial"), ``kernels[1]`` on
    every thread ("parallel"), which must give identical results; the faster here and now.

    A parallel step ends at a barrier that waits for every thread: when another process keeps a core busy, one
    descheduled thread makes the step many times slower than the one-thread build on the calling thread alone.
    So the chooser times its own calls (``time.perf_counter``) and runs the faster of the two, measuring the
    other again now and then:

    * the first decision after ``first`` timed calls of the parallel kernel and a probe of the serial one;
    * a probe is ``probe`` calls of the other kernel, cut short after one call when that call already
      took more than ``abort`` times the current kernel's mean (a stalled parallel call: the probe's cost is
      what the choice is meant to avoid);
    * the next probe ``shortest`` seconds later, the interval doubling up to ``longest`` seconds while the
      other stays slower, back to ``shortest`` after a switch. The interval is in seconds, not calls, so
      that the probes' share of the time does not depend on the batch size (a call takes 0.1-10 ms);
    * a probe at once when the current kernel slows down: its calls' moving average (over about 10 calls)
      above ``slowdown`` times its mean at the last decision (another process has just taken a core).

    Each kernel's estimate is the mean of its latest ``window`` timings (the probe's own, for the other: a
    parallel kernel's cost under contention is its occasional stalls, which a median would hide), and it
    switches when the other's is at least ``margin`` faster, the parallel kernel's estimate raised by ``bias``
    first. Its threads keep spinning after the call: beside a busy process, that slows the caller's own work
    between the calls (0.72 against 1.04 ms a step at N = 4096 with libgomp's default spin count) and the
    one-thread probe calls that follow a parallel call, which no parallel call's timing carries. Without the
    bias, the chooser stayed on the parallel build in 2 of 4 side-by-side runs with one busy core (0.76 and
    0.82 of the one-thread env's rate); idle, the parallel build is 1.5-1.8x faster, far beyond the bias. With
    the defaults it moves from parallel to serial when serial calls take under 1.09x the parallel ones
    (0.95 x 1.15), back when they take over 1.21x (1.15 / 0.95), and keeps what it runs in between.
    A switch is a trial: the new kernel's next ``trial`` calls must average less than the old one's estimate
    (a call over ``abort`` times it ends the trial at once), or it switches back (``reverts`` counts these)
    and waits a doubled interval before the next probe. A few calls of a parallel kernel under contention can
    all be lucky: without the trial, such a probe ran the parallel kernel, stalls and all, until the next
    probe (1 s or more). A kernel's first call (its compilation, or loading it) is not timed. ``policy`` = ``"serial"`` or ``"parallel"`` fixes
    the choice (``PDR_GYM_KERNEL`` sets the default policy, ``"auto"``).
    """

    def __init__(self, kernels: tuple[Kernel, Kernel], policy: str | None = None, first: int = 8,
                 shortest: float = 1.0, longest: float = 60.0, probe: int = 4, window: int = 32,
                 margin: float = 0.05, abort: float = 2.0, slowdown: float = 1.5, trial: int = 16,
                 bias: float = 0.15) -> None:
        policy = policy or os.environ.get("PDR_GYM_KERNEL", "auto")
        if policy not in KERNEL_POLICIES:
            raise ValueError(f"kernel policy (PDR_GYM_KERNEL) must be one of {KERNEL_POLICIES}, got {policy!r}")
        if isinstance(first, bool) or not isinstance(first, int) or first < 1:
            raise ValueError(f"{type(self).__name__} first must be an integer >= 1 (timed calls before the first "
                             f"decision), got {first!r}")
        if isinstance(trial, bool) or not isinstance(trial, int) or trial < 1:
            raise ValueError(f"{type(self).__name__} trial must be an integer >= 1 (calls that confirm a switch), "
                             f"got {trial!r}")
        launch_threads()
        self.policy = policy
        self.kernels = kernels
        self.current = 0 if policy == "serial" else 1
        self.first, self.probe, self.window, self.margin, self.abort = first, probe, window, margin, abort
        self.shortest, self.longest, self.slowdown, self.trial, self.bias = shortest, longest, slowdown, trial, bias
        self.ref = math.inf  # the current kernel's mean call time at the last decision (s)
        self.ema = 0.0  # its moving average since
        self.interval = shortest  # s from a decision to the next probe
        self.countdown = first  # timed calls before the first probe
        self.next_probe = math.inf  # perf_counter time of the next probe, once the first decision is made
        self.probing = 0
        self.trying = 0  # calls of the trial after a switch still to run
        self.before = math.inf  # the previous kernel's estimate (s per call), which the trial must beat
        self.times: tuple[list[float], list[float]] = ([], [])  # the latest timings (s per call) of each kernel
        self.called = [False, False]
        self.switches = 0
        self.reverts = 0
        self.probes = 0

    def __call__(self, *args: Any) -> int:
        if self.policy != "auto":
            return int(self.kernels[self.current](*args))
        k = 1 - self.current if self.probing else self.current
        t0 = time.perf_counter()
        bad = self.kernels[k](*args)
        t1 = time.perf_counter()
        dt = t1 - t0
        if not self.called[k]:  # compiled (or loaded from the cache) just now
            self.called[k] = True
            return int(bad)
        times = self.times[k]
        times.append(dt)
        del times[:-self.window]
        if self.probing:
            self.probing -= 1
            if self.probing and dt > self.abort * _mean(self.times[self.current]):
                self.probing = 0  # one call says enough: the other is far slower now
            if not self.probing:
                self._decide(t1)
        elif self.trying:
            self.trying -= 1
            if not self.trying or dt > self.abort * self.before:  # a call that stalled ends the trial, as a probe
                self.trying = 0
                self._confirm(t1)
        elif self.countdown > 0:
            self.countdown -= 1
            if self.countdown == 0:
                self._start_probe()
        else:
            self.ema += 0.1 * (dt - self.ema)
            if t1 >= self.next_probe or self.ema > self.slowdown * self.ref:
                self._start_probe()
        return int(bad)

    def _start_probe(self) -> None:
        self.probing = self.probe
        self.probes += 1
        self.times[1 - self.current].clear()  # the other's estimate: this probe's timings only

    def _cost(self, k: int) -> float:
        """Kernel k's estimate (s per call), the parallel one's raised by ``bias``; inf with no timings."""
        return _mean(self.times[k]) * (1.0 + self.bias if k == 1 else 1.0)

    def _decide(self, now: float) -> None:
        cur, other = self._cost(self.current), self._cost(1 - self.current)
        if cur < math.inf and other < (1.0 - self.margin) * cur:
            self.before = cur
            self.current = 1 - self.current
            self.switches += 1
            self.trying = self.trial
            self.times[self.current].clear()  # the trial's timings alone judge it (the probe's were picked as fast)
            return
        if self.next_probe != math.inf:
            self.interval = min(2 * self.interval, self.longest)
        self._settle(now)

    def _confirm(self, now: float) -> None:
        """The end of a switch's trial: keep the new kernel if its trial calls beat the old one's estimate."""
        if self._cost(self.current) < self.before:
            self.interval = self.shortest
        else:
            self.current = 1 - self.current
            self.reverts += 1
            self.interval = min(2 * self.interval, self.longest) if self.next_probe != math.inf else self.shortest
        self._settle(now)

    def _settle(self, now: float) -> None:
        self.next_probe = now + self.interval
        self.ref = self.ema = _mean(self.times[self.current])

    def __repr__(self) -> str:
        names = ("serial", "parallel")
        return (f"{type(self).__name__}(policy={self.policy!r}, running {names[self.current]}, "
                f"switches={self.switches}, reverts={self.reverts})")


def _mean(times: list[float]) -> float:
    """The mean of a kernel's timings (s per call); inf with none (so nothing compares below it)."""
    return sum(times) / len(times) if times else math.inf


#: Choices of :class:`KernelChooser`'s policy (and of the ``PDR_GYM_KERNEL`` environment variable).
KERNEL_POLICIES = ("auto", "serial", "parallel")
