"""The compiled servo loop agrees with the readable numpy model to 1e-9."""

import numpy as np
import pytest

from pdr_gym import RobotParams, inverse_dynamics
from pdr_gym import kernel_cache, kernel_choice
from pdr_gym import servo as S
from pdr_gym.controllers import ComputedTorqueController, FuzzyController, PDController
from pdr_gym.dynamics import plant_acceleration
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore
from pdr_gym.rollout import rollout
from pdr_gym.trajectory import paper_trajectory

P = RobotParams(coulomb_friction=1.5, coulomb_velocity_eps=0.05)  # exercise every friction term


def test_accel_and_inverse_dynamics_match_numpy_model(random_states):
    pk = S.pack_params(P)
    d, v, a = random_states(200, seed=11)
    rng = np.random.default_rng(0)
    Q = rng.normal(0, 20, d.shape)
    F = rng.normal(0, 3, d.shape)
    ref_a = plant_acceleration(d, v, Q, P, platform_force=F)
    ref_q = inverse_dynamics(d, v, a, P)
    for i in range(len(d)):
        ok, acc = S.accel_row(pk, d[i], v[i], np.clip(Q[i], -100, 100), F[i])
        assert ok
        np.testing.assert_allclose(acc, ref_a[i], rtol=1e-9, atol=1e-9)
        ok, q = S.inverse_dynamics_row(pk, d[i], v[i], a[i])
        assert ok
        np.testing.assert_allclose(q, ref_q[i], rtol=1e-9, atol=1e-9)


def test_fuzzy_kernel_matches_numpy_evaluator():
    c = FuzzyController()
    C, _ = S.pack_constants(c, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    rng = np.random.default_rng(1)
    # breakpoints of every set, and around them
    bp = np.unique(np.concatenate([c.input_params.ravel(), c.output_params.ravel()]))
    near = np.concatenate([bp, bp + 1e-9, bp - 1e-9, bp + 1e-6, bp - 1e-6])
    e = np.concatenate([rng.uniform(-60, 60, (2000, 3)), rng.uniform(-2.5, 2.5, (2000, 3)),
                        np.repeat(near[:, None], 3, axis=1),
                        np.array([[0, 0.2, 0.3], [-1, 1, 2], [-2, 47, -47], [1e6, -1e6, 0.1]])])
    np.testing.assert_allclose(S.fuzzy_errors(C, e), c.evaluate(e), rtol=0, atol=1e-9)


def test_fuzzy_kernel_with_gaps_gives_zero():
    """User sets that leave a gap: no rule fires there, the output is 0 (as the numpy evaluator)."""
    c = FuzzyController(input_sets={"NSI": [-2.0, -1.0, -0.5], "IZ": [-0.1, 0.0, 0.1]})
    C, _ = S.pack_constants(c, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    e = np.array([[-0.3, -0.2, 0.5], [0.0, 0.05, -0.7]])
    out = S.fuzzy_errors(C, e)
    np.testing.assert_allclose(out, c.evaluate(e), rtol=0, atol=1e-9)
    assert out[0, 0] == 0.0 and out[0, 1] == 0.0 and out[1, 2] != 0.0


def _fuzzy_forces(C, e_cm):
    """The kernel's fuzzy force (N) on a block for errors e_cm (lanes, 3) in cm: ``_fuzzy_blk`` on W_R = e, W_Y = 0."""
    lanes = len(e_cm)
    W = np.zeros(S.NW * S.BLOCK)
    for k in range(3):
        W[(S.W_R + k) * S.BLOCK:(S.W_R + k) * S.BLOCK + lanes] = e_cm[:, k] / 100.0
    S._fuzzy_blk(W, lanes, C)
    return W[S.W_B * S.BLOCK:(S.W_B + 3) * S.BLOCK].reshape(3, S.BLOCK)[:, :lanes].T.copy()


def test_the_fuzzy_law_without_the_range_test_is_the_same_to_the_bit():
    """Where the table's input sets are bound by their ramps (``fuzzy_ramps_bound``: the paper's), the kernel tests a
    membership for ``h > 0`` alone: the same forces, byte for byte, as with the range test, at every set's ends, just
    beside them, at the universe's ends and beyond, and for NaN and infinite errors. A set with a vertical edge inside
    the universe is not bound so (1 beyond its edge), and there dropping the test would change the force: the
    predicate is what keeps the two equal."""
    paper = FuzzyController()
    C, _ = S.pack_constants(paper, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    assert C[S.C_FZRB] == 1.0
    rng = np.random.default_rng(5)
    bp = np.unique(np.concatenate([paper.input_params.ravel(), [-47.0, 47.0]]))
    near = np.concatenate([bp, np.nextafter(bp, -np.inf), np.nextafter(bp, np.inf), bp + 1e-9, bp - 1e-9])
    e = np.concatenate([np.repeat(near[:, None], 3, axis=1), rng.uniform(-60, 60, (200, 3)),
                        rng.uniform(-2.5, 2.5, (200, 3)), [[np.nan, np.inf, -np.inf], [0.0, -0.0, 1e300]]])
    ranged = C.copy()
    ranged[S.C_FZRB] = 0.0
    for lo in range(0, len(e), S.BLOCK):
        chunk = e[lo:lo + S.BLOCK]
        fast, tested = _fuzzy_forces(C, chunk), _fuzzy_forces(ranged, chunk)
        assert fast.tobytes() == tested.tobytes(), chunk
    # an interior vertical edge: membership 1 beyond it, so the range test is needed there
    edged = FuzzyController(input_sets={"NSI": [-1.0, -1.0, 0.0]})
    Ce, _ = S.pack_constants(edged, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    assert Ce[S.C_FZRB] == 0.0 and not S.fuzzy_ramps_bound(Ce[S.C_FZ:S.C_FZRB], -47.0, 47.0)
    assert S.fuzzy_ramps_bound(C[S.C_FZ:S.C_FZRB], -47.0, 47.0)
    wrong = Ce.copy()
    wrong[S.C_FZRB] = 1.0
    x = np.array([[-3.0, -3.0, -3.0]])
    np.testing.assert_allclose(S.fuzzy_errors(Ce, x), edged.evaluate(x), rtol=0, atol=1e-9)  # tested: right
    assert not np.array_equal(_fuzzy_forces(wrong, x), _fuzzy_forces(Ce, x))


@pytest.mark.parametrize("integrator, substeps", [("rk4", 1), ("euler", 1), ("const_accel", 1), ("rk4", 3)])
@pytest.mark.parametrize("ctrl", [FuzzyController(), PDController(), ComputedTorqueController()], ids=lambda c: c.name)
def test_closed_loop_matches_reference_rollout(ctrl, integrator, substeps):
    """Same plant steps, same controller: the kernel reproduces rollout() to 1e-9 m."""
    tr = paper_trajectory(P, segment_time=0.5)  # fast moves, 1 s of it: two segments and the knot between them
    ref = rollout(ctrl, tr, P, duration=1.0, integrator=integrator, substeps=substeps)
    core = TrackingCore(1, EnvConfig(params=P, baseline=ctrl, segment_time=0.5, integrator=integrator,
                                     integrator_substeps=substeps))
    assert core.compiled
    core.reset_envs([0], [np.random.default_rng(0)], None)
    sq, mx = np.zeros(3), np.zeros(3)
    for k in range(100):
        core.step(np.zeros((1, 3)), np.ones(1, bool))
        sq += core.sq_err[0]
        mx = np.maximum(mx, core.max_err[0])
        np.testing.assert_allclose(core.d[0], ref.d[10 * (k + 1)], rtol=0, atol=1e-9)
        np.testing.assert_allclose(core.v[0], ref.d_dot[10 * (k + 1)], rtol=0, atol=1e-8)
    assert core.status[0] == S.STATUS_OK and core.steps[0] == 100
    np.testing.assert_allclose(sq, np.sum(ref.error[:-1] ** 2, axis=0), rtol=1e-7)
    np.testing.assert_allclose(mx, np.max(np.abs(ref.error[:-1]), axis=0), rtol=1e-7)
    np.testing.assert_allclose(core.obs[0, 15:18], (ref.d_ref[-1] - ref.d[-1]) / 0.005, rtol=1e-5, atol=1e-5)


def test_unknown_controller_has_no_kernel():
    class Mine(FuzzyController):
        pass

    with pytest.raises(TypeError):
        S.pack_controller(Mine())


def _core(n, **kw):
    core = TrackingCore(n, EnvConfig(trajectory="random", n_via_points=2, **kw))
    core.reset_envs(np.arange(n), [np.random.default_rng(100 + i) for i in range(n)], None)
    return core


def test_kernel_checks_actions_before_changing_anything():
    core = _core(3)
    X0, Z0 = core.X.copy(), core.Z.copy()
    a = np.zeros((3, 3))
    a[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"finite.*env 1"):
        core.step(a, np.ones(3, bool))
    np.testing.assert_array_equal(core.X, X0)
    np.testing.assert_array_equal(core.Z, Z0)
    # a robot that does not step may hold anything
    core.step(a, np.array([True, False, True]))
    assert core.steps.tolist() == [1, 0, 1]


def test_actions_are_clipped_and_dtype_does_not_matter():
    a = np.array([[5.0, -7.0, 0.25]])
    runs = []
    for act in (a, np.clip(a, -1, 1), a.astype(np.float32)):
        core = _core(1)
        for _ in range(20):
            core.step(act, np.ones(1, bool))
        runs.append(core.X.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_allclose(runs[0], runs[2], rtol=0, atol=1e-12)  # 0.25 is exact in float32


@pytest.mark.parametrize("policy", ["parallel", "serial", "auto"])
def test_blocks_and_parallel_build_equal_one_robot_at_a_time(policy):
    """150 robots (3 blocks, parallel or serial build, randomised plants, some idle) against 150 single cores."""
    n = 150
    kw = dict(randomize={"m_MP": 0.4, "viscous_friction": 0.4, "m_c": 0.3})
    big = _core(n, **kw)
    assert isinstance(S.kernel_for(n), (S.SharedKernel, S.ChosenKernel)) and S.kernel_for(1) is S._servo_small
    big._kernel = S.ChosenKernel(policy, first=2, probe=1)  # auto: switches back and forth on this machine's noise
    singles = []
    for i in range(n):
        c = TrackingCore(1, EnvConfig(trajectory="random", n_via_points=2, **kw))
        c.reset_envs([0], [np.random.default_rng(100 + i)], None)
        singles.append(c)
    rng = np.random.default_rng(0)
    for k in range(30):
        a = rng.uniform(-1.5, 1.5, (n, 3))
        stepping = rng.uniform(size=n) > 0.2
        big.step(a, stepping)
        for i in np.flatnonzero(stepping):
            singles[i].step(a[i:i + 1], np.ones(1, bool))
    for i in range(n):
        np.testing.assert_array_equal(big.X[i, :S.NX], singles[i].X[0, :S.NX])
        np.testing.assert_array_equal(big.obs[i], singles[i].obs[0])
        assert big.steps[i] == singles[i].steps[0]


def test_each_batch_size_gets_its_kernel():
    small = [n for n in range(1, S.SERIAL_MAX + 1) if S.kernel_for(n) is S._servo_small]
    assert small == [1, 2, 3, 4, 5, 6, 7, 12, 13, 14, 15, 20, 21, 22, 23, 28, 29, 30, 31, 36, 37, 38, 39, 44, 45, 46, 47,
                     52, 53, 54, 55, 60, 61, 62, 63]
    assert all(S.kernel_for(n) is S._servo_serial for n in range(1, S.SERIAL_MAX + 1) if n not in small)
    assert isinstance(S.kernel_for(S.SERIAL_MAX + 1), (S.SharedKernel, S.ChosenKernel))  # by PDR_GYM_KERNEL
    assert not S.small_batch(S.SERIAL_MAX + 4)


@pytest.mark.parametrize("n", [1, 5, 12])
def test_the_small_batches_kernel_is_the_serial_one(n):
    """_servo_small (compiled apart, its shipped code from the AVX2 target) = _servo_serial, to the bit, with idle robots."""
    kw = dict(randomize={"m_MP": 0.4, "viscous_friction": 0.4})
    small, serial = _core(n, **kw), _core(n, **kw)
    assert small.kernel is S._servo_small
    serial._kernel = S._servo_serial
    rng = np.random.default_rng(n)
    for k in range(60):
        a = rng.uniform(-1.5, 1.5, (n, 3)).astype(np.float32 if k % 2 else np.float64)
        stepping = rng.uniform(size=n) > 0.2
        small.step(a, stepping)
        serial.step(a, stepping)
    np.testing.assert_array_equal(small.X, serial.X)
    np.testing.assert_array_equal(small.Z, serial.Z)
    np.testing.assert_array_equal(small.obs, serial.obs)


#: Configurations of a single robot (each kernel path: laws, centroids, friction, perturbations, integrators,
#: action modes), and whether its robot must hit a joint limit under the test's late constant action.
_ONE_ROBOT_CASES = {
    "fuzzy": ({}, False),
    "fuzzy, sampled centroid": (dict(baseline_kwargs={"output_samples": 101}), False),
    "fuzzy, a residual that overpowers it": (dict(residual_scale=200.0), True),
    "pd, randomised plant with Coulomb friction": (dict(baseline="pd", params={"coulomb_friction": 1.5, "coulomb_velocity_eps": 0.05},
                                                        randomize={"coulomb_friction": 0.5, "m_MP": 0.4}), False),
    "computed torque, reference delay": (dict(baseline="computed_torque", baseline_kwargs={"reference_delay": 0.004}), False),
    "servo loop perturbed, pushes": (dict(meas_noise_position=2e-4, meas_noise_velocity=0.02, meas_filter_cutoff=50.0,
                                          meas_delay=0.003, command_delay=0.002, actuator_noise=1.0, actuator_lag=0.01,
                                          pushes={"count": 2, "force": 8.0, "duration": 0.1}), False),
    "euler, two substeps": (dict(integrator="euler", integrator_substeps=2), False),
    "const_accel": (dict(integrator="const_accel"), False),
    "bandwidth actions": (dict(baseline="pd", action_mode="bandwidth"), False),
    "no baseline, 500 Hz agent": (dict(baseline=None, control_freq=500.0), True),
}


@pytest.mark.parametrize("case", sorted(_ONE_ROBOT_CASES))
def test_the_one_robot_block_is_the_generic_block(case):
    """A single robot steps through _servo_one_robot (the block's lane count a compile-time constant) in
    _servo_small; _servo_serial runs the generic block: the same state, counters and observations, to the bit, at
    every step of 250 with resets: random actions, then a constant push (+1 on every joint) that drives the weakly
    held robots into a joint limit (terminations, the frozen state)."""
    kw, stops = _ONE_ROBOT_CASES[case]
    one, generic = _core(1, **kw), _core(1, **kw)
    assert one.kernel is S._servo_small
    generic._kernel = S._servo_serial
    rng = np.random.default_rng(7)
    terminations = 0
    for k in range(250):
        a = rng.uniform(-1.5, 1.5, (1, 3)) if k < 150 else np.ones((1, 3))
        one.step(a, np.ones(1, bool))
        generic.step(a, np.ones(1, bool))
        np.testing.assert_array_equal(one.X, generic.X)
        np.testing.assert_array_equal(one.Z, generic.Z)
        np.testing.assert_array_equal(one.obs, generic.obs)
        terminations += int(one.Z[0, S.Z_TERM])
        if one.Z[0, S.Z_TERM] or one.Z[0, S.Z_TRUNC]:
            for c in (one, generic):
                c.reset_envs([0], [np.random.default_rng(k)], None)
    assert (terminations > 0) == stops, terminations


def test_one_stepping_robot_of_a_batch_takes_the_one_robot_block():
    """A batch of 5 of which one robot steps (the others idle: a vector env's robots that wait for their autoreset)
    runs the one-robot block for whichever robot it is (its lane maps to that robot, Z_IDX), the idle ones untouched:
    _servo_small equals _servo_serial to the bit."""
    n = 5
    kw = dict(randomize={"m_MP": 0.4, "viscous_friction": 0.4})
    small, serial = _core(n, **kw), _core(n, **kw)
    assert small.kernel is S._servo_small
    serial._kernel = S._servo_serial
    rng = np.random.default_rng(3)
    for k in range(40):
        a = rng.uniform(-1.5, 1.5, (n, 3))
        stepping = np.zeros(n, bool)
        stepping[k % n] = True  # robot 0, 1, ... 4 in turn, one at a time
        X0 = small.X.copy()
        small.step(a, stepping)
        serial.step(a, stepping)
        np.testing.assert_array_equal(small.X, serial.X)
        np.testing.assert_array_equal(small.Z, serial.Z)
        np.testing.assert_array_equal(small.obs, serial.obs)
        idle = ~stepping
        np.testing.assert_array_equal(small.X[idle, :S.NX], X0[idle, :S.NX])
        assert not np.array_equal(small.X[k % n, S.X_D:S.X_D + 3], X0[k % n, S.X_D:S.X_D + 3])  # the one stepped


def test_a_kernels_compiled_entry_computes_what_the_kernel_computes():
    """servo.compiled_entry: the dispatcher's own compiled code for these argument types (numba's dispatch skipped);
    what is no dispatcher (a ChosenKernel, a Python function) comes back as it is."""
    a, b = _core(3), _core(3)
    act = np.random.default_rng(0).uniform(-1, 1, (3, 3))
    args = lambda c: (c.X, c.Z, c.R, c.C, c.obs, act, np.ones(3, bool), c._no_noise, c._work, S.NO_INFO)  # noqa: E731
    entry = S.compiled_entry(S._servo_small, *args(a))
    assert entry is not S._servo_small and callable(entry)
    assert S.compiled_entry(S._servo_small, *args(b)) is entry  # one compiled version for these types
    for _ in range(5):
        assert entry(*args(a)) == S._servo_small(*args(b)) == -1
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.obs, b.obs)
    chosen = S.ChosenKernel("serial")
    assert S.compiled_entry(chosen, *args(a)) is chosen
    assert S.compiled_entry(S._servo_small.py_func, *args(a)) is S._servo_small.py_func


def test_advance_all_is_advance_of_every_robot():
    """TrackingCore.advance_all (the single env's step) = advance with every robot stepping, to the bit; a non-finite
    action raises advance's error and changes nothing."""
    a, b = _core(4), _core(4)
    rng = np.random.default_rng(1)
    for _ in range(40):
        act = rng.uniform(-1.5, 1.5, (4, 3))
        a.action_buffer[:] = act
        a.advance_all()
        b.advance(act, np.ones(4, bool))
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.obs, b.obs)
    bad = np.zeros((4, 3))
    bad[2, 1] = np.nan
    X = a.X.copy()
    a.action_buffer[:] = bad
    with pytest.raises(ValueError, match=r"finite.*env 2") as fast:
        a.advance_all()
    with pytest.raises(ValueError, match=r"finite.*env 2") as slow:
        b.advance(bad, np.ones(4, bool))
    assert str(fast.value) == str(slow.value)
    np.testing.assert_array_equal(a.X, X)
    calls = []
    a._kernel = lambda *args: calls.append(len(args)) or -1  # a replaced kernel is the one advance_all calls
    a.action_buffer[:] = 0.0
    a.advance_all()
    assert calls == [10]


class _FakeClock:
    """A perf_counter the stand-in kernels advance by their cost: the chooser's timings, deterministic."""

    def __init__(self) -> None:
        self.now = 0.0

    def perf_counter(self) -> float:
        return self.now


def _stand_in_kernels(clock, cost, calls):
    def fake(name):
        def run(*args):
            calls.append((name, clock.now))
            clock.now += cost[name]
            return -1
        return run
    return fake("serial"), fake("parallel")


def test_chosen_kernel_runs_the_faster_and_measures_the_other_now_and_then(monkeypatch):
    """With stand-in kernels of known cost: it moves to the faster, and probes the slower ever more rarely."""
    clock = _FakeClock()
    monkeypatch.setattr(kernel_choice, "time", clock)
    cost = {"serial": 0.0002, "parallel": 0.002}  # the parallel kernel stalls, as with a busy core
    calls: list[tuple[str, float]] = []
    k = S.ChosenKernel("auto", first=4, shortest=0.01, longest=0.08, probe=3, window=4)
    k.kernels = _stand_in_kernels(clock, cost, calls)
    while clock.now < 1.0:
        assert k(*[None] * 9) == -1
    assert k.current == 0 and k.switches == 1  # serial, after one switch
    first_serial = next(i for i, (c, _) in enumerate(calls) if c == "serial")
    assert first_serial == 5  # the parallel kernel's untimed first call and 4 timed ones, then the probe
    later = [t for c, t in calls[first_serial:] if c == "parallel"]
    # probes 0.01, 0.02, 0.04, then every 0.08 s; each cut short after one stalled call
    assert k.probes - 1 == len(later)
    assert 10 <= len(later) <= 16
    gaps = np.diff(later)
    assert gaps.min() >= 0.01 and gaps.max() <= 0.08 + 0.003
    assert sum(cost["parallel"] for _ in later) < 0.03 * clock.now  # the probes' share of the time: under 3 %
    # a fixed policy never probes
    k = S.ChosenKernel("parallel")
    k.kernels = _stand_in_kernels(clock, cost, calls)
    calls.clear()
    for _ in range(20):
        k(*[None] * 9)
    assert {c for c, _ in calls} == {"parallel"}
    with pytest.raises(ValueError, match=r"PDR_GYM_KERNEL\) must be one of \('auto', 'serial', 'parallel'\), got 'fast'"):
        S.ChosenKernel("fast")
    with pytest.raises(ValueError, match=r"ChosenKernel first must be an integer >= 1 .*got 0"):
        S.ChosenKernel("auto", first=0)  # it would never decide, nor probe


def test_chosen_kernel_follows_a_core_that_becomes_busy_and_free_again(monkeypatch):
    """Parallel while it is faster; serial within a probe interval once a busy core stalls it; back after."""
    clock = _FakeClock()
    monkeypatch.setattr(kernel_choice, "time", clock)
    cost = {"serial": 0.002, "parallel": 0.0011}
    calls: list[tuple[str, float]] = []
    k = S.ChosenKernel("auto", first=4, shortest=0.05, longest=0.4, probe=3, window=8)
    k.kernels = _stand_in_kernels(clock, cost, calls)

    def run_until(t):
        while clock.now < t:
            k(*[None] * 9)

    run_until(2.0)
    assert k.current == 1 and k.switches == 0
    assert [c for c, _ in calls].count("serial") <= 3 * (k.probes + 1)  # probes of full length: the serial is not 2x slower
    cost["parallel"] = 0.006  # another process takes a core: the barrier stalls
    t_busy = clock.now
    run_until(t_busy + 0.05)  # a few slow calls raise the moving average: a probe at once, not at the interval's end
    assert k.current == 0 and k.switches == 1
    cost["parallel"] = 0.0011  # free again
    run_until(4.0)
    assert k.current == 1 and k.switches == 2


@pytest.mark.parametrize("slow, trial_calls", [(0.003, 6), (0.005, 1)])
def test_chosen_kernel_switches_back_after_a_trial_that_a_lucky_probe_won(monkeypatch, slow, trial_calls):
    """A parallel kernel that is fast for the few calls of a probe and slow when it runs (a busy core's stalls
    are sporadic): each switch to it is undone after its trial of ``trial`` calls (after one call that took over
    ``abort`` = 2 times the serial kernel's mean), the next probe waits a doubled interval, and the time spent
    on it stays a small share."""
    clock = _FakeClock()
    monkeypatch.setattr(kernel_choice, "time", clock)
    k = S.ChosenKernel("auto", first=4, shortest=0.05, longest=0.4, probe=3, window=8, trial=6)
    calls: list[tuple[str, float]] = []

    def serial(*args):
        calls.append(("serial", clock.now))
        clock.now += 0.002
        return -1

    def parallel(*args):
        calls.append(("parallel", clock.now))
        clock.now += 0.001 if k.probing else slow  # lucky while probed, slower than serial while it runs
        return -1

    k.kernels = (serial, parallel)
    k.current = 0  # running serial, as after a first decision under contention
    k.called = [True, True]
    k.countdown = 1
    while clock.now < 3.0:
        k(*[None] * 9)
    assert k.current == 0 and k.switches >= 3 and k.reverts == k.switches  # every switch undone
    names = [c for c, _ in calls]
    runs = [len(r) for r in "".join("p" if c == "parallel" else "s" for c in names).split("s") if r]
    assert max(runs) == min(runs) == 3 + trial_calls  # a probe of 3 calls, then the trial, never more in a row
    starts = [t for (c, t), (c0, _) in zip(calls[1:], calls) if c == "parallel" and c0 == "serial"]
    gaps = np.diff(starts)
    # from one probe's start to the next: the probe and the trial, then the interval, doubling from shortest after
    # each revert up to longest
    expected = 3 * 0.001 + trial_calls * slow + np.minimum(0.05 * 2.0 ** np.arange(len(gaps)), 0.4)
    np.testing.assert_allclose(gaps, expected, atol=0.004)
    par = sum(1 for c in names if c == "parallel")
    assert par * slow < 0.1 * clock.now  # the trials' share of the time: under 10 %


@pytest.mark.parametrize("bias, parallel_runs", [(0.15, False), (0.0, True)])
def test_chosen_kernel_wants_the_parallel_build_faster_by_its_bias(monkeypatch, bias, parallel_runs):
    """Parallel calls timed 5 % faster than serial ones (as with a busy core): with the default bias (0.15: what the
    spinning threads cost outside the timed call) it moves to serial; without a bias it keeps the parallel build."""
    clock = _FakeClock()
    monkeypatch.setattr(kernel_choice, "time", clock)
    cost = {"serial": 0.002, "parallel": 0.0019}
    calls: list[tuple[str, float]] = []
    k = S.ChosenKernel("auto", first=4, shortest=0.05, longest=0.4, probe=3, window=8, trial=6, bias=bias)
    k.kernels = _stand_in_kernels(clock, cost, calls)
    while clock.now < 1.0:
        k(*[None] * 9)
    assert k.current == (1 if parallel_runs else 0) and k.reverts == 0
    assert S.ChosenKernel().bias == 0.15


def test_chosen_kernel_keeps_a_switch_whose_trial_confirms_it(monkeypatch):
    """The busy core becomes free: the switch back to parallel passes its trial and stays."""
    clock = _FakeClock()
    monkeypatch.setattr(kernel_choice, "time", clock)
    cost = {"serial": 0.002, "parallel": 0.006}
    calls: list[tuple[str, float]] = []
    k = S.ChosenKernel("auto", first=4, shortest=0.05, longest=0.4, probe=3, window=8, trial=6)
    k.kernels = _stand_in_kernels(clock, cost, calls)
    while clock.now < 0.5:
        k(*[None] * 9)
    assert k.current == 0 and k.switches == 1 and k.reverts == 0  # the first decision's switch, confirmed
    cost["parallel"] = 0.001
    while clock.now < 1.5:
        k(*[None] * 9)
    assert k.current == 1 and k.switches == 2 and k.reverts == 0
    with pytest.raises(ValueError, match=r"ChosenKernel trial must be an integer >= 1 .*got 0"):
        S.ChosenKernel("auto", trial=0)


def _paper_rmse(baseline: str, integrator: str, substeps: int) -> float:
    """RMSE (m, all joints and plant steps) of a baseline alone on the paper trajectory, v0's 1 kHz plant."""
    core = TrackingCore(1, EnvConfig(baseline=baseline, integrator=integrator, integrator_substeps=substeps))
    core.reset_envs([0], [np.random.default_rng(0)], None)
    sq, n = 0.0, 0
    while True:
        core.step(np.zeros((1, 3)), np.ones(1, bool))
        sq += float(core.sq_err[0].sum())
        n += 3 * core.cfg.n_sub
        if core.term[0] or core.trunc[0]:
            break
    assert not core.term[0]
    return float(np.sqrt(sq / n))


@pytest.mark.parametrize("baseline", ["fuzzy", "pd"])
def test_one_evaluation_integrators_against_rk4_at_10_khz(baseline):
    """The fast path's accuracy bar (issue #17): the paper RMSE within 0.1 % of RK4 at 10 kHz for the fuzzy law
    and PD. ``const_accel`` meets it with one force evaluation per plant step; semi-implicit Euler, as cheap,
    misses it for PD (0.14 %); RK4 at 1 kHz, the default, agrees to 1e-6."""
    ref = _paper_rmse(baseline, "rk4", 10)
    rel = {m: _paper_rmse(baseline, m, 1) / ref - 1.0 for m in ("rk4", "const_accel", "euler")}
    assert abs(rel["rk4"]) < 1e-6
    assert abs(rel["const_accel"]) < 1e-3
    assert abs(rel["const_accel"]) < 0.5 * abs(rel["euler"])  # a second-order position update, not Euler's
    if baseline == "pd":
        assert abs(rel["euler"]) > 1e-3  # why const_accel exists: Euler misses the bar


def test_perturbation_stages_at_zero_are_transparent():
    """The measurement and actuation stages with every perturbation off reproduce the plain loop."""
    plain = _core(5)
    staged = _core(5)
    staged.C[S.C_PERTURB] = 1.0
    rng = np.random.default_rng(1)
    for _ in range(50):
        a = rng.uniform(-1, 1, (5, 3))
        plain.step(a, np.ones(5, bool))
        staged.step(a, np.ones(5, bool))
    np.testing.assert_array_equal(plain.X[:, :S.NX], staged.X[:, :S.NX])
    np.testing.assert_array_equal(plain.obs, staged.obs)


def test_strided_actions_are_taken_as_contiguous_ones():
    wide = np.random.default_rng(2).uniform(-1, 1, (4, 6))
    a, b = _core(4), _core(4)
    a.step(wide[:, ::2], np.ones(4, bool))  # a strided view
    b.step(np.ascontiguousarray(wide[:, ::2]), np.ones(4, bool))
    np.testing.assert_array_equal(a.X, b.X)


def test_the_stage_kernels_count_no_references():
    """The stages are compiled without numba's runtime (``_jit``): a view of a robot's row (``x = X[i]`` in
    :func:`_gather`'s lane loop) increments no reference count, an atomic instruction on a counter that the threads
    of a parallel step would share. Compiled afresh with its dispatcher's options, ``_gather`` calls neither
    ``NRT_incref`` nor ``NRT_decref`` and holds no ``lock`` instruction; with the runtime on, the same function holds
    them (so the check can fail). Every stage the block's step runs has the runtime off; the two functions that make
    arrays (the single-robot helpers) have it on."""
    import re

    import numba as nb

    f64_1d, f64_2d, i64_2d = nb.float64[::1], nb.float64[:, ::1], nb.int64[:, ::1]
    argtypes = (f64_1d, nb.int64, nb.int64, f64_2d, i64_2d, f64_2d, nb.int64, nb.int64, nb.boolean)
    counting = re.compile(r"NRT_(incref|decref)|^\s*lock\b", re.M)
    assert not counting.search(kernel_cache.fresh_asm(S._gather, argtypes))
    assert counting.search(kernel_cache.fresh_asm(S._gather, argtypes, _nrt=True))
    stages = (S._gather, S._finish, S._plant_step, S._integrate_blk, S._reference_blk, S._reference_lane,
              S._delayed_reference_blk, S._baseline_blk, S._fuzzy_blk, S._fuzzy_sampled_blk, S._measure_blk,
              S._measure_exact, S._actuate_blk, S._servo_block, S._servo_one_robot, S._servo_serial, S._servo_small,
              S._take_actions, S._index_stepping, S._accel_blk, S._invdyn_blk, S._elevation_blk, S._rk4_blk,
              S._euler_blk, S._const_accel_blk)
    assert [s.py_func.__name__ for s in stages if s.targetoptions.get("_nrt", True)] == []
    assert S._one_robot_w.targetoptions.get("_nrt", True) and S.fuzzy_errors.targetoptions.get("_nrt", True)


def _select_over_own_row(W, n, c):
    for j in range(n):
        x, y = W[S.BLOCK + j], W[j]
        W[j] = x if W[2 * S.BLOCK + j] > c else y


def test_the_plant_step_stores_no_masked_select():
    """No lane loop of a plant step stores a select of its destination's own value, which LLVM compiles for AVX2 to
    masked stores (``vmaskmovpd``; slower on AMD's cores than a blend and a plain store): compiled afresh for this
    AVX2 host, each stage's own code (its callees are separate functions) holds none, while a loop that writes
    ``W[j] = x if c else W[j]`` (its two values read first) does (so the check can fail). Skipped where AVX2's masked stores are not the code
    LLVM makes (no AVX2, or AVX-512 with its mask registers)."""
    import llvmlite.binding as ll
    import numba as nb

    features = dict(ll.get_host_cpu_features())
    if not features.get("avx2", False) or features.get("avx512f", False):
        pytest.skip("the masked-store check reads AVX2 code (this host: no AVX2, or AVX-512)")
    W = f64_1d = nb.float64[::1]
    f64_2d, i64_2d = nb.float64[:, ::1], nb.int64[:, ::1]
    own = kernel_cache.fresh_asm(nb.njit(_select_over_own_row), (W, nb.int64, nb.float64))
    assert "vmaskmovpd" in own.split(".Lfunc_end0")[0]
    stages = {
        S._reference_blk: (W, nb.int64, nb.int64, i64_2d, f64_2d, nb.int64, nb.int64),
        S._plant_step: (W, nb.int64, f64_1d, nb.int64, nb.boolean),
        S._fuzzy_blk: (W, nb.int64, f64_1d),
        S._integrate_blk: (W, nb.int64, f64_1d, nb.boolean, nb.boolean),
        S._accel_blk: (W, nb.int64, nb.boolean, nb.boolean),
        S._elevation_blk: (W, nb.int64),
        S._rk4_blk: (W, nb.int64, nb.float64, nb.boolean, nb.boolean),
        S._const_accel_blk: (W, nb.int64, nb.float64, nb.boolean, nb.boolean),
    }
    masked = {stage.py_func.__name__: kernel_cache.fresh_asm(stage, argtypes).split(".Lfunc_end0")[0].count("vmaskmovpd")
              for stage, argtypes in stages.items()}
    assert masked == dict.fromkeys(masked, 0), masked


@pytest.mark.parametrize("lanes, coulomb", [(S.BLOCK, False), (S.BLOCK, True), (5, False), (1, False)])
def test_the_acceleration_from_the_kept_pose_is_the_computed_one(lanes, coulomb):
    """Every plant step of an agent step but the first starts its integration from the state the last pose check
    passed, and takes that check's leg vectors (W_LEG) instead of intersecting the spheres again (``posed``): its
    acceleration and validity are the computed ones to the bit, for a block's vector loop, its remainder and a robot
    alone, with and without Coulomb friction. The robots mid-trajectory, their command random."""
    core = _core(lanes, params={"coulomb_friction": 1.5, "coulomb_velocity_eps": 0.05} if coulomb else None)
    rng = np.random.default_rng(lanes)
    for _ in range(20):
        core.step(rng.uniform(-1, 1, (lanes, 3)), np.ones(lanes, bool))
    W = np.zeros(S.NW * S.BLOCK)
    S._index_stepping(core.Z, np.ones(lanes, dtype=bool))
    vo, ko = S._layout(core.R)
    assert S._gather(W, lanes, 0, core.X, core.Z, core.R, vo, ko, True) == coulomb
    for k in range(3):
        for row, src in ((S.W_ND, S.W_D), (S.W_SD, S.W_D), (S.W_SV, S.W_V)):
            W[(row + k) * S.BLOCK:(row + k) * S.BLOCK + lanes] = W[(src + k) * S.BLOCK:(src + k) * S.BLOCK + lanes]
        W[(S.W_QC + k) * S.BLOCK:(S.W_QC + k) * S.BLOCK + lanes] = rng.uniform(-100, 100, lanes)
    W[S.W_OK * S.BLOCK:S.W_OK * S.BLOCK + lanes] = 1.0
    S._elevation_blk(W, lanes)  # the pose check of the state: its elevation, its leg vectors kept
    assert (W[S.W_OK * S.BLOCK:S.W_OK * S.BLOCK + lanes] == 1.0).all()
    computed, posed = W.copy(), W.copy()
    S._accel_blk(computed, lanes, coulomb, False)
    S._accel_blk(posed, lanes, coulomb, True)
    rows = np.r_[S.W_KA * S.BLOCK:(S.W_KA + 3) * S.BLOCK, S.W_OK * S.BLOCK:(S.W_OK + 1) * S.BLOCK,
                 S.W_FR * S.BLOCK:(S.W_FR + 3) * S.BLOCK]
    assert np.abs(computed[S.W_KA * S.BLOCK:S.W_KA * S.BLOCK + lanes]).max() > 0.0
    assert computed[rows].tobytes() == posed[rows].tobytes()
    legs = W[S.W_LEG * S.BLOCK:(S.W_LEG + 9) * S.BLOCK].reshape(9, S.BLOCK)[:, :lanes]
    assert np.isfinite(legs).all() and (legs[[2, 5, 8]] < 0.0).all()  # the platform below the carriages
    # the posed acceleration reads the kept legs (it is not the computed one under another name): other legs, another
    # acceleration; the computed one does not read them
    garbled = W.copy()
    garbled[S.W_LEG * S.BLOCK:(S.W_LEG + 9) * S.BLOCK] *= 1.01
    unposed = garbled.copy()
    S._accel_blk(garbled, lanes, coulomb, True)
    S._accel_blk(unposed, lanes, coulomb, False)
    ka = slice(S.W_KA * S.BLOCK, S.W_KA * S.BLOCK + lanes)
    assert not np.isclose(garbled[ka], posed[ka], rtol=1e-6, atol=0.0).all()
    assert unposed[rows].tobytes() == computed[rows].tobytes()


@pytest.mark.parametrize("baseline, kwargs", [("fuzzy", None), ("pd", None), ("pd", {"gravity_compensation": False}),
                                              ("computed_torque", None), (None, None)])
def test_the_gather_skips_the_model_rows_only_where_the_baseline_does_not_read_them(baseline, kwargs):
    """``_gather`` copies the controller model's parameters (rows W_MP) only where ``_reads_model`` says the law reads
    them: checked against the law itself, whose force on a block changes with those rows exactly where the predicate
    holds (so a law that reads them and a predicate that says otherwise cannot pass)."""
    lanes = 5
    core = TrackingCore(lanes, EnvConfig(trajectory="random", n_via_points=2, baseline=baseline, baseline_kwargs=kwargs))
    core.reset_envs(np.arange(lanes), [np.random.default_rng(100 + i) for i in range(lanes)], None)
    rng = np.random.default_rng(0)
    for _ in range(5):
        core.step(rng.uniform(-1, 1, (lanes, 3)), np.ones(lanes, bool))
    S._index_stepping(core.Z, np.ones(lanes, dtype=bool))
    vo, ko = S._layout(core.R)
    reads = bool(S._reads_model(core.C))
    assert reads == (baseline == "computed_torque" or (baseline == "pd" and kwargs is None))
    W = np.full(S.NW * S.BLOCK, 7.0)
    S._gather(W, lanes, 0, core.X, core.Z, core.R, vo, ko, reads)
    model = slice(S.W_MP * S.BLOCK, (S.W_MP + S.N_PARAMS) * S.BLOCK)
    rows = W[model].reshape(S.N_PARAMS, S.BLOCK)[:, :lanes]
    if reads:  # the model's parameters, robot by robot
        np.testing.assert_array_equal(rows.T, core.R[:lanes, S.N_PARAMS:2 * S.N_PARAMS])
    else:  # left as they were
        assert (rows == 7.0).all()
    S._reference_blk(W, lanes, 0, core.Z, core.R, vo, ko)
    S._measure_exact(W, lanes)
    ctrl = int(core.C[S.C_CTRL])
    true_rows = np.pad(core.R[:lanes, S.N_PARAMS:2 * S.N_PARAMS].T, ((0, 0), (0, S.BLOCK - lanes)), constant_values=1.0)
    forces = []
    for scale in (1.0, 1.25):  # the model's parameters as they are, then all a quarter larger
        Wm = W.copy()
        Wm[model] = (scale * true_rows).ravel()
        S._baseline_blk(Wm, lanes, core.C, ctrl)
        forces.append(Wm[S.W_B * S.BLOCK:(S.W_B + 3) * S.BLOCK].reshape(3, S.BLOCK)[:, :lanes].copy())
    assert np.isfinite(forces[0]).all()
    assert (not np.array_equal(forces[0], forces[1])) == reads


def test_servo_steps_writes_the_info_block_it_is_given_and_refuses_a_wrong_one():
    """servo_steps' ``info``: each stepping robot's row gets the state's info columns as the step leaves them, the
    other rows stay as they were; an array of another shape or dtype is refused with a message naming it."""
    core = _core(6)
    stepping = np.array([True, False, True, True, False, True])
    info = np.full((6, S.INFO_W), -7.0)
    act = np.random.default_rng(0).uniform(-1, 1, (6, 3))
    assert S.servo_steps(core.X, core.Z, core.R, core.C, core.obs, act, stepping, core._no_noise, info=info) == -1
    np.testing.assert_array_equal(info[stepping], core.X[stepping, S.X_ERR:S.X_ERR + S.INFO_W])
    assert (info[~stepping] == -7.0).all()
    assert S.INFO_W == S.X_PUSH - S.X_ERR == 21
    for bad in (np.zeros((5, S.INFO_W)), np.zeros((6, S.INFO_W), np.float32), np.zeros((S.INFO_W, 6)).T):
        with pytest.raises(ValueError, match="info must be a C-contiguous float64 array of shape"):
            S.servo_steps(core.X, core.Z, core.R, core.C, core.obs, act, stepping, core._no_noise, info=bad)


def test_info_arrays_take_a_step_block_for_every_robot_only():
    """TrackingCore.info_arrays with the step's info block: its rows as they are, the stale ones from the state;
    asked for some robots with a block of all, it refuses, naming idx."""
    core = _core(4)
    block = core.new_info_block()
    core.step(np.zeros((4, 3)), np.array([True, True, False, True]), info_out=block)
    info = core.info_arrays(block=block, stale=np.array([2]))
    np.testing.assert_array_equal(info["tracking_error"], core.X[:, S.X_ERR:S.X_ERR + 3])
    np.testing.assert_array_equal(info["sq_force_sum"], core.X[:, S.X_SQF:S.X_SQF + 3])
    with pytest.raises(ValueError, match="idx must be all of them"):
        core.info_arrays(np.array([0, 1]), block=block)
