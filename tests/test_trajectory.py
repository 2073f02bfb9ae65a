"""Quintic trajectories: eq (48) boundary conditions, the paper's via points, random via points."""

import numpy as np
import pytest

from pdr_gym import ConfigError, RobotParams, forward_kinematics, inverse_kinematics
from pdr_gym.kinematics import forward_kinematics_unchecked, min_leg_elevation
from pdr_gym.paper_data import table1_task_points
from pdr_gym.trajectory import (
    ViaPointTrajectory,
    paper_trajectory,
    quintic_coefficients,
    random_trajectory,
    random_via_points,
    seeded_random_chains,
)


def test_closed_form_segment_equals_eq48_solution():
    q0, qf, T = np.array([0.1, -0.2, 0.0]), np.array([-0.3, 0.05, -0.1]), 1.7
    c = quintic_coefficients(q0, qf, 0.0, T)  # (6, 3)
    tr = ViaPointTrajectory(np.stack([q0, qf]), T)
    t = np.linspace(0, T, 57)
    pw = np.stack([t**5, t**4, t**3, t**2, t, np.ones_like(t)], -1)
    dpw = np.stack([5 * t**4, 4 * t**3, 3 * t**2, 2 * t, np.ones_like(t), 0 * t], -1)
    ddpw = np.stack([20 * t**3, 12 * t**2, 6 * t, 2 + 0 * t, 0 * t, 0 * t], -1)
    q, v, a = tr.evaluate(t)
    np.testing.assert_allclose(q, pw @ c, atol=1e-12)
    np.testing.assert_allclose(v, dpw @ c, atol=1e-11)
    np.testing.assert_allclose(a, ddpw @ c, atol=1e-10)


def test_paper_trajectory_passes_through_table1_at_rest():
    tr = paper_trajectory()
    assert tr.duration == pytest.approx(10.0)
    q, v, a = tr.evaluate(tr.knot_times)
    np.testing.assert_allclose(forward_kinematics(q), table1_task_points(), atol=1e-12)
    np.testing.assert_allclose(v, 0, atol=1e-12)
    np.testing.assert_allclose(a, 0, atol=1e-9)


def test_velocity_and_acceleration_are_derivatives():
    tr = paper_trajectory(segment_time=[0.5, 1, 1, 1, 2, 1, 1, 1, 1, 0.8])
    t = np.linspace(0.01, tr.duration - 0.01, 777)
    h = 1e-6
    q1, v1, _ = tr.evaluate(t - h)
    q2, v2, _ = tr.evaluate(t + h)
    _, v, a = tr.evaluate(t)
    np.testing.assert_allclose((q2 - q1) / (2 * h), v, atol=1e-6)
    np.testing.assert_allclose((v2 - v1) / (2 * h), a, atol=1e-4)


def test_holds_outside_the_time_range():
    tr = paper_trajectory()
    q, v, a = tr.evaluate(np.array([-1.0, 11.0]))
    np.testing.assert_allclose(q[0], tr.via_points[0])
    np.testing.assert_allclose(q[1], tr.via_points[-1])
    assert np.all(v == 0) and np.all(a == 0)


def test_random_trajectories_are_seeded_and_admissible():
    p = RobotParams()
    a = random_trajectory(np.random.default_rng(7), 6)
    b = random_trajectory(np.random.default_rng(7), 6)
    c = random_trajectory(np.random.default_rng(8), 6)
    np.testing.assert_array_equal(a.via_points, b.via_points)
    assert not np.allclose(a.via_points, c.via_points)
    np.testing.assert_array_equal(a.via_points[0], 0.0)  # starts at home
    for s in range(30):
        tr = random_trajectory(np.random.default_rng(s), 5)
        q, _, _ = tr.evaluate(np.linspace(0, tr.duration, 400))
        P, disc = forward_kinematics_unchecked(q, p)
        assert np.all(disc > 0)
        assert np.all(min_leg_elevation(P, q, p) > 0.2)
        assert np.all((q >= p.d_min) & (q <= p.d_max))


def test_bad_segment_time_and_via_points():
    with pytest.raises(ConfigError, match="segment_time"):
        paper_trajectory(segment_time=0.0)
    with pytest.raises(ConfigError, match="segment_time"):
        paper_trajectory(segment_time=[1.0, 2.0])
    with pytest.raises(ConfigError, match="via_points"):
        ViaPointTrajectory(np.zeros((1, 3)), 1.0)


def _reference_via_points(rng, n_points, params, ws, start=None):
    """random_via_points written with the numpy acceptance test (the readable reference): one candidate at a time."""
    from pdr_gym.trajectory import _admissible_reference, _home

    prev_d = _home(params)[1] if start is None else inverse_kinematics(np.asarray(start, float), params)
    out = []
    for _ in range(n_points):
        while True:
            rr = ws.radius * np.sqrt(rng.uniform())
            th = rng.uniform(0.0, 2.0 * np.pi)
            P = np.array([rr * np.cos(th), rr * np.sin(th), rng.uniform(ws.z_min, ws.z_max)])
            d = _admissible_reference(P, prev_d, params, ws)
            if d is not None:
                break
        out.append(P)
        prev_d = d
    return np.array(out)


def test_compiled_acceptance_equals_the_numpy_reference():
    """Candidates inside and well outside the workspace: same verdict, same joint coordinates."""
    from pdr_gym.kinematics import column_xy
    from pdr_gym.trajectory import RandomWorkspace, _admissible_compiled, _admissible_reference

    p = RobotParams()
    ws = RandomWorkspace()
    rng = np.random.default_rng(5)
    starts = inverse_kinematics(random_via_points(rng, 20, p), p)
    c = column_xy(p)
    d = np.empty(3)
    verdicts = []
    for k in range(4000):
        P = rng.uniform([-0.3, -0.3, -0.8], [0.3, 0.3, -0.2]) if k % 2 else rng.uniform([-0.14, -0.14, -0.67], [0.14, 0.14, -0.36])
        prev = starts[k % len(starts)]
        ref = _admissible_reference(P, prev, p, ws)
        ok = _admissible_compiled(*P, prev, c, p.L, p.l, p.d_min + ws.joint_margin, p.d_max - ws.joint_margin,
                                  ws.min_elevation, 0.8 * ws.min_elevation, d)
        assert ok == (ref is not None), (P, prev)
        if ok:
            np.testing.assert_array_equal(d, ref)
        verdicts.append(ok)
    assert 0.2 < np.mean(verdicts) < 0.8  # both branches exercised


def test_random_via_points_reproduce_the_reference_draws():
    """The compiled generator draws the same via points as the numpy reference: held-out seeds included."""
    from pdr_gym.envs.core import heldout_seeds
    from pdr_gym.trajectory import RandomWorkspace

    p = RobotParams()
    ws = RandomWorkspace()
    for seed in [*range(100), *heldout_seeds(50)]:
        fast_rng, ref_rng = np.random.default_rng(seed), np.random.default_rng(seed)
        fast = random_via_points(fast_rng, 5, p)
        ref = _reference_via_points(ref_rng, 5, p, ws)
        np.testing.assert_array_equal(fast, ref)
        assert fast_rng.random() == ref_rng.random()  # the generator left where the reference's draws leave it


@pytest.mark.parametrize("bits", [np.random.PCG64, np.random.MT19937, np.random.Philox])
def test_via_points_drawn_in_batches_are_the_draws_one_at_a_time(bits):
    """Candidates are drawn a batch at a time: where most are rejected (a tight elevation limit: several batches a
    point), from a given start, and with other bit generators, the same points as drawing them one by one, and the
    generator left where those draws leave it."""
    from pdr_gym.trajectory import RandomWorkspace

    p = RobotParams()
    tight = RandomWorkspace(radius=0.2, z_min=-0.7, z_max=-0.3, min_elevation=0.45, joint_margin=0.05)
    for seed in range(40):
        start = [0.01, -0.02, -0.5] if seed % 3 == 0 else None
        fast_rng, ref_rng = np.random.Generator(bits(seed)), np.random.Generator(bits(seed))
        fast = random_via_points(fast_rng, 4, p, tight, start=start)
        ref = _reference_via_points(ref_rng, 4, p, tight, start=start)
        np.testing.assert_array_equal(fast, ref)
        assert fast_rng.random() == ref_rng.random()


def test_an_empty_workspace_is_named_after_the_draws_it_took():
    from pdr_gym.trajectory import RandomWorkspace

    rng, ref = np.random.default_rng(3), np.random.default_rng(3)
    with pytest.raises(ConfigError, match="no admissible via point found in 10000 draws"):
        random_via_points(rng, 2, RobotParams(), RandomWorkspace(radius=0.01, z_min=-0.1, z_max=-0.09))
    ref.random((10_000, 3))
    assert rng.random() == ref.random()  # 10000 candidates drawn, no more


@pytest.mark.parametrize("k, segment_time", [(6, 0.7), (12, 0.37), (12, 1 / 3), (31, 0.1), (2, 1.0)])
def test_trusted_constructor_equals_the_validated_one(k, segment_time):
    rng = np.random.default_rng(3)
    d = np.cumsum(rng.uniform(-0.01, 0.01, (k, 3)), axis=0)
    a = ViaPointTrajectory(d, segment_time)
    b = ViaPointTrajectory._trusted(d, segment_time)
    for name in ("via_points", "segment_times", "knot_times"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))  # knots: np.cumsum's sums, bit for bit
        assert not getattr(b, name).flags.writeable
    t = np.linspace(-0.5, 4.0, 77)
    for x, y in zip(a.evaluate(t), b.evaluate(t)):
        np.testing.assert_array_equal(x, y)


def test_a_batch_of_seeds_draws_the_chains_default_rng_draws(monkeypatch):
    """seeded_random_chains: every seed's via points are random_trajectory(default_rng(seed))'s, to the bit: in the
    default workspace (nearly all first candidates accepted), in one where many are rejected (the batch's second pass
    and its robot-by-robot fallback both taken), for seeds beyond int64 and for a list of Python ints."""
    from pdr_gym.envs.splits import test_seeds, validation_seeds
    from pdr_gym.trajectory import RandomWorkspace

    p = RobotParams()
    seeds = np.array([*range(300), *validation_seeds(30), *test_seeds(30), 2**32 + 1, 2**63 - 1], dtype=np.int64)
    chains = seeded_random_chains(seeds, 5, p)
    assert chains.shape == (len(seeds), 6, 3)
    for seed, chain in zip(seeds.tolist(), chains):
        np.testing.assert_array_equal(chain, random_trajectory(np.random.default_rng(seed), 5, p).via_points,
                                      err_msg=str(seed))
    # a workspace beyond the reach of many candidates: the batch's second pass, and the robot-by-robot fallback
    wide = RandomWorkspace(radius=0.3, z_min=-0.7, z_max=-0.3, min_elevation=0.45, joint_margin=0.05)
    import pdr_gym.trajectory as trajectory

    passes, fallbacks = [], []
    accept, draw = trajectory._accept_batch, trajectory.random_trajectory

    def counting_accept(u, *args):
        passes.append(u.shape)
        return accept(u, *args)

    def counting_draw(rng, *args, **kwargs):
        fallbacks.append(1)
        return draw(rng, *args, **kwargs)

    monkeypatch.setattr(trajectory, "_accept_batch", counting_accept)
    monkeypatch.setattr(trajectory, "random_trajectory", counting_draw)
    wide_chains = seeded_random_chains(list(range(60)) + [2**64 + 3], 3, p, wide)
    monkeypatch.undo()
    assert [s[1] for s in passes] == [3, 24]  # a second pass, with eight times the candidates
    assert 1 < len(fallbacks) < 30  # the seed beyond int64, and some still short of their points
    for seed, chain in zip([*range(60), 2**64 + 3], wide_chains):
        np.testing.assert_array_equal(chain, random_trajectory(np.random.default_rng(seed), 3, p,
                                                               workspace=wide).via_points, err_msg=str(seed))


def test_a_batch_of_seeds_refuses_bad_input_by_name():
    from pdr_gym.trajectory import RandomWorkspace

    with pytest.raises(ConfigError, match="seeds must be non-negative integers, got -2"):
        seeded_random_chains([3, -2])
    with pytest.raises(ConfigError, match="n_points must be an integer >= 1, got 0"):
        seeded_random_chains([3], 0)
    with pytest.raises(ConfigError, match="no admissible via point found in 10000 draws"):  # random_trajectory's
        seeded_random_chains(np.array([3]), 2, RobotParams(), RandomWorkspace(radius=0.01, z_min=-0.1, z_max=-0.09))
    assert seeded_random_chains(np.zeros(0, dtype=np.int64)).shape == (0, 6, 3)
