"""A vector env's resets make their random trajectories for all reset robots at once
(:func:`pdr_gym.trajectory.seeded_random_chains`): the same state, to the bit, as making them robot by robot
(:func:`pdr_gym.envs.core._seeded_trajectory`, the path before the batch), with every per-robot draw in its order."""

from __future__ import annotations

import numpy as np
import pytest

from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore
from pdr_gym.envs.splits import validation_seeds

RANGES = {"actuator_lag": [0.0, 0.01], "command_delay": [0.001, 0.005], "push_force": [2.0, 8.0], "m_MP": 0.3,
          "m_c": 0.2}

CONFIGS = {
    "default": {},
    "three via points": {"n_via_points": 3},
    "fourteen via points": {"n_via_points": 14},  # beyond the state's default capacity of 11
    "randomised plant and servo, pushes": {"randomize": RANGES, "pushes": {"count": 2, "duration": 0.1}},
    "one perturbation an episode": {"randomize": RANGES, "randomize_mode": "one", "pushes": {"count": 1}},
    "holding start, randomised masses": {"servo_start": "holding", "randomize": {"m_MP": 0.3}},
    "trajectory seeds": {"trajectory_seeds": [*validation_seeds(5), 2**64 + 1]},
    "segment time": {"segment_time": 0.7},
}


def _reset_state(config: EnvConfig, n: int, batch: bool, rounds: int, options=None):
    core = TrackingCore(n, config)
    if not batch:
        core._seeded_knots = None  # the robot-by-robot path
    rngs = [np.random.default_rng(100 + i) for i in range(n)]
    out = []
    for r in range(rounds):  # every robot, then a few
        idx = np.arange(n) if r == 0 else np.array([1, n - 1, 3])
        core.reset_envs(idx, rngs, options)
        out.append([core.X.copy(), core.Z.copy(), core.R.copy(), core.obs.copy(), core.push_sched.copy(),
                    [id(p) == id(config.params) for p in core.plant_params], [p for p in core.plant_params]])
    after = [rng.random() for rng in rngs]  # each robot's generator left where the same draws leave it
    return out, after


@pytest.mark.parametrize("name", list(CONFIGS))
def test_a_batch_of_resets_is_the_resets_robot_by_robot(name):
    config = EnvConfig(trajectory="random", **CONFIGS[name])
    batch, batch_after = _reset_state(config, 37, True, 3)
    single, single_after = _reset_state(config, 37, False, 3)
    for b, s in zip(batch, single):
        for a, c in zip(b[:5], s[:5]):
            np.testing.assert_array_equal(a, c)
        assert b[5] == s[5] and b[6] == s[6]
    assert batch_after == single_after
    distinct = 6 if "trajectory_seeds" in CONFIGS[name] else 37  # each robot its own trajectory, but for six seeds
    assert len({tuple(row) for row in batch[0][2].tolist()}) == distinct


def test_a_reset_option_seed_is_the_same_in_a_batch():
    config = EnvConfig(trajectory="random")
    for seed in (7, 2**63 - 1, 2**70):
        b, _ = _reset_state(config, 5, True, 1, {"trajectory_seed": seed})
        s, _ = _reset_state(config, 5, False, 1, {"trajectory_seed": seed})
        for x, y in zip(b[0][:5], s[0][:5]):
            np.testing.assert_array_equal(x, y)
