"""pdr_gym.seeding: the generator of a trajectory seed is numpy's ``default_rng(seed)``, state for state."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from pdr_gym.envs.core import TRAINING_SEED_LIMIT, _seeded_trajectory
from pdr_gym.params import RobotParams
from pdr_gym.seeding import pcg64_state, random_batch, seeded_generator
from pdr_gym.trajectory import random_trajectory

#: Small seeds, the trajectory sets' ranges, word boundaries (SeedSequence splits an int into 32-bit words; more than
#: its pool of four words takes the other mixing loop), and random 62-bit seeds.
SEEDS = [*range(600), 2**31 - 1, 2**32 - 1, 2**32, 2**32 + 5, 2**40 + 3, 2**63 - 1, 2**64 - 1, 2**64, 2**96 + 11,
         2**127, 2**128 + 1, 2**200 + 3, *(int(s) for s in np.random.default_rng(0).integers(0, 2**62, 600)),
         *(int(s) for s in np.random.default_rng(1).integers(0, TRAINING_SEED_LIMIT, 300))]


def test_the_state_is_default_rngs_for_every_kind_of_seed():
    for seed in SEEDS:
        ref = np.random.default_rng(seed).bit_generator.state
        assert pcg64_state(seed) == (ref["state"]["state"], ref["state"]["inc"]), seed
        assert seeded_generator(seed).bit_generator.state == ref, seed


def test_the_draws_are_default_rngs():
    for seed in (0, 7, 2**33 + 1, 2**150):
        g, ref = seeded_generator(seed), np.random.default_rng(seed)
        np.testing.assert_array_equal(g.random(50), ref.random(50))
        assert g.integers(0, 2**31, 10).tolist() == ref.integers(0, 2**31, 10).tolist()
        np.testing.assert_array_equal(g.standard_normal(7), ref.standard_normal(7))  # after a 32-bit draw's buffer


def test_a_seeds_trajectory_is_the_one_default_rng_draws():
    p = RobotParams()
    for seed in (3, 1_000_003, TRAINING_SEED_LIMIT - 1):
        a = _seeded_trajectory(seed, 5, p, 0.8)
        b = random_trajectory(np.random.default_rng(seed), 5, p, 0.8)
        np.testing.assert_array_equal(a.via_points, b.via_points)
        np.testing.assert_array_equal(a.knot_times, b.knot_times)


def test_each_thread_has_its_own_generator():
    mine = seeded_generator(1)
    theirs: list[np.random.Generator] = []
    t = threading.Thread(target=lambda: theirs.append(seeded_generator(2)))
    t.start()
    t.join()
    assert theirs[0] is not mine
    assert mine.bit_generator.state == np.random.default_rng(1).bit_generator.state  # untouched by the other thread


def test_a_negative_seed_is_refused_by_name():
    with pytest.raises(ValueError, match="seed must be >= 0, got -1"):
        pcg64_state(-1)


def test_the_batch_draws_are_default_rngs():
    """random_batch: every row is default_rng(seed).random(n), for seeds of one and two 32-bit words."""
    seeds = np.array([s for s in SEEDS if s < 2**63], dtype=np.int64)
    u = random_batch(seeds, 17)
    assert u.shape == (len(seeds), 17)
    for seed, row in zip(seeds.tolist(), u):
        np.testing.assert_array_equal(row, np.random.default_rng(seed).random(17), err_msg=str(seed))
    assert random_batch(seeds[:3], 0).shape == (3, 0)
    assert random_batch(np.zeros(0, dtype=np.int64), 4).shape == (0, 4)


def test_the_batch_refuses_bad_seeds_and_counts_by_name():
    with pytest.raises(ValueError, match="seeds must be >= 0, got -3"):
        random_batch(np.array([1, -3]), 2)
    with pytest.raises(ValueError, match="one-dimensional"):
        random_batch(np.zeros((2, 2), dtype=np.int64), 2)
    with pytest.raises(ValueError, match="n must be an integer >= 0, got -1"):
        random_batch(np.array([1]), -1)
