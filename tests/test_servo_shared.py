"""The shared kernel (:class:`pdr_gym.servo.SharedKernel`, :mod:`pdr_gym.servo_shared`): the same results to the bit as
the serial build, with its workers taking part and with a block computed twice; its workers' lifetime; what it hands
to the chooser; its errors."""

import os
import threading
import time

import numpy as np
import pytest

from pdr_gym import servo as S
from pdr_gym import servo_shared as SS
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore


def _core(n, **kw):
    core = TrackingCore(n, EnvConfig(trajectory="random", n_via_points=2, **kw))
    core.reset_envs(np.arange(n), [np.random.default_rng(100 + i) for i in range(n)], None)
    return core


def _assert_same(a, b):
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.Z, b.Z)
    np.testing.assert_array_equal(a.obs, b.obs)


def _workers_alive():
    return [t for t in threading.enumerate() if t.name.startswith("pdr-gym worker")]


@pytest.mark.parametrize("kw", [{}, {"integrator": "const_accel"}, {"baseline": "pd"},
                                {"baseline": "computed_torque", "randomize": {"m_MP": 0.4}},
                                {"integrator": "euler", "obs_previous_action": True, "baseline": "pd",
                                 "baseline_kwargs": {"reference_delay": 0.004}}],
                         ids=["fuzzy-rk4", "const_accel", "pd", "computed_torque-randomized", "euler-pd-delayed-ref"])
def test_the_shared_kernel_is_the_serial_build_with_its_workers_taking_part(kw):
    """150 robots (5 blocks, some idle each step, their info rows written) stepped by the shared kernel with two
    workers and by the serial build: every state column (the segment hints included), observation and info entry
    equal to the bit, until the workers have written blocks back (they took part)."""
    n = 150
    shared, serial = _core(n, **kw), _core(n, **kw)
    kern = S.SharedKernel(n, workers=2)
    shared._kernel, serial._kernel = kern, S.ChosenKernel("serial")
    rng = np.random.default_rng(0)
    try:
        for k in range(400):
            a = rng.uniform(-1.5, 1.5, (n, 3))
            stepping = rng.uniform(size=n) > 0.2
            i1, i2 = shared.new_info_block(), serial.new_info_block()
            shared.step(a, stepping, info_out=i1)
            serial.step(a, stepping, info_out=i2)
            np.testing.assert_array_equal(i1[stepping], i2[stepping])
            if k >= 30 and kern.counts()["workers"] > 0:
                break
        _assert_same(shared, serial)
        assert kern.counts()["workers"] > 0, kern.counts()
    finally:
        kern.close()


def test_a_block_claimed_by_a_stalled_thread_is_computed_again_and_written_once():
    """The sweep: a step whose first block another thread claimed and never finished (a worker taken off its core)
    ends with the caller's copy of that block written back, the same results as the serial build; a late copy of a
    finished step (the stalled thread waking up) writes nothing."""
    n = 100  # 4 blocks
    a_core, b_core = _core(n), _core(n)
    act = np.random.default_rng(1).uniform(-1, 1, (n, 3))
    b_core._kernel = S.ChosenKernel("serial")
    b_core.step(act, np.ones(n, bool))
    X, Z, R, C, obs = a_core.X, a_core.Z, a_core.R, a_core.C, a_core.obs
    stepping = np.ones(n, bool)
    S._take_actions(X, C, act, stepping)
    m = S._index_stepping(Z, stepping)
    nbk = -(-m // S.BLOCK)
    ctl = np.zeros(SS.CTL_FIXED + 2, np.int64)
    state = np.zeros(nbk, np.int64)
    e = 7
    state[:] = e * 4 + SS.FREE
    state[0] = e * 4 + SS.CLAIMED  # taken from the counter and claimed by a thread that stalls
    ctl[SS.NEXT], ctl[SS.NBLOCKS], ctl[SS.NROBOTS] = 1, nbk, m
    ctl[SS.VO], ctl[SS.KO] = S._layout(R)
    noise, info = a_core._no_noise, S.NO_INFO
    SS.post_arrays(ctl, X, Z, R, C, obs, noise, info)
    ctl[SS.EPOCH] = e
    W = np.empty(S.NW * S.BLOCK)
    written = SS.take_blocks(e, W, X, Z, R, C, obs, noise, info, ctl, state)
    assert written == nbk and ctl[SS.NDONE] == nbk and ctl[SS.REDONE] == 1
    assert (state == e * 4 + SS.DONE).all()
    np.testing.assert_array_equal(a_core.X, b_core.X)
    np.testing.assert_array_equal(a_core.obs, b_core.obs)
    np.testing.assert_array_equal(a_core.Z[:, :S.Z_IDX], b_core.Z[:, :S.Z_IDX])
    before = (X.copy(), Z.copy(), obs.copy())
    assert SS._run_block(0, e, W, X, Z, R, C, obs, noise, info, ctl, state) == 0  # the stalled thread's late copy
    for now, then in zip((X, Z, obs), before):
        np.testing.assert_array_equal(now, then)


def test_workers_end_when_idle_or_closed_and_start_again():
    n = 96
    core = _core(n)
    kern = S.SharedKernel(n, workers=1, idle_us=2_000)
    core._kernel = kern
    a = np.zeros((n, 3))
    core.step(a, np.ones(n, bool))
    assert kern.starts == 1
    deadline = time.monotonic() + 5.0
    while kern.ctl[SS.WORKING + 1] != 0 and time.monotonic() < deadline:  # its running flag: cleared as it ends
        time.sleep(0.01)
    assert kern.ctl[SS.WORKING + 1] == 0 and kern.ctl[SS.LIVE] == 0
    core.step(a, np.ones(n, bool))
    assert kern.starts == 2  # started again by the next step
    kern.close()
    assert kern.ctl[SS.LIVE] == 0 and not [t for t in _workers_alive() if t in kern._threads]


def test_what_the_workers_cannot_serve_runs_on_the_chooser():
    """A perturbed task (its plant steps move delay lines, which a block computed twice would move twice) and a
    kernel without workers run the chooser's kernels: the same results, no block of the shared protocol."""
    n = 96
    for kw, workers in (({"meas_delay": 0.002, "actuator_lag": 0.005}, 1), ({}, 0)):
        shared, serial = _core(n, **kw), _core(n, **kw)
        kern = S.SharedKernel(n, workers=workers)
        shared._kernel, serial._kernel = kern, S.ChosenKernel("serial")
        for _ in range(5):
            a = np.random.default_rng(2).uniform(-1, 1, (n, 3))
            shared.step(a, np.ones(n, bool))
            serial.step(a, np.ones(n, bool))
        _assert_same(shared, serial)
        assert kern.counts() == {"caller": 0, "workers": 0, "redone": 0} and kern.epoch == 0
        assert isinstance(kern._chosen, S.ChosenKernel) and kern.starts == 0


def test_new_arrays_are_served_after_the_workers_leave_the_old_ones():
    """``ensure_via_capacity`` gives the batch a new ``R``: the kernel waits for its workers to leave the old arrays
    and serves the new ones (the same results as the serial build)."""
    n = 96
    shared, serial = _core(n), _core(n)
    kern = S.SharedKernel(n, workers=1)
    shared._kernel, serial._kernel = kern, S.ChosenKernel("serial")
    a = np.random.default_rng(3).uniform(-1, 1, (n, 3))
    try:
        for core in (shared, serial):
            core.step(a, np.ones(n, bool))
            core.ensure_via_capacity(6)
            core.step(a, np.ones(n, bool))
        assert kern._held is not None and kern._held[2] is shared.R
        _assert_same(shared, serial)
    finally:
        kern.close()


def test_the_default_large_batch_kernel_and_its_errors(monkeypatch):
    monkeypatch.delenv("PDR_GYM_KERNEL", raising=False)
    assert isinstance(S.kernel_for(S.SERIAL_MAX + 1), S.SharedKernel)
    monkeypatch.setenv("PDR_GYM_KERNEL", "auto")
    assert isinstance(S.kernel_for(S.SERIAL_MAX + 1), S.ChosenKernel)
    monkeypatch.setenv("PDR_GYM_KERNEL", "shared")
    assert S.ChosenKernel().policy == "auto"  # the shared kernel's chooser, made under its policy
    monkeypatch.setenv("PDR_GYM_KERNEL", "fast")
    with pytest.raises(ValueError, match=r"PDR_GYM_KERNEL\) must be one of \('shared', 'auto', 'serial', 'parallel'\), "
                                         r"got 'fast'"):
        S.kernel_for(S.SERIAL_MAX + 1)
    with pytest.raises(ValueError, match=r"SharedKernel workers must be an integer >= 0, got -1"):
        S.SharedKernel(100, workers=-1)
    with pytest.raises(ValueError, match=r"SharedKernel n must be an integer >= 1, got 0"):
        S.SharedKernel(0)
    assert S._default_workers() == max(0, min(int(os.environ.get("NUMBA_NUM_THREADS", os.cpu_count() or 1)),
                                              len(os.sched_getaffinity(0))) - 1)


def test_idle_workers_take_little_cpu_between_steps():
    """Between steps a worker spins about 0.1 ms, then sleeps: 40 steps 5 ms apart cost the other threads a small part
    of the 200 ms a spinning worker would take."""
    n = 96
    core = _core(n)
    kern = S.SharedKernel(n, workers=1)
    core._kernel = kern
    a = np.zeros((n, 3))
    core.step(a, np.ones(n, bool))
    try:
        p0, t0 = time.process_time(), time.thread_time()
        for _ in range(40):
            core.step(a, np.ones(n, bool))
            time.sleep(0.005)
        other = (time.process_time() - p0) - (time.thread_time() - t0)
    finally:
        kern.close()
    assert kern.starts >= 1 and other < 0.06, other
