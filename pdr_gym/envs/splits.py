"""The three disjoint sets of random-trajectory seeds: training, validation (every choice), test (reporting only).

``trajectory="random"`` draws its via points from ``numpy.random.default_rng(seed)``; the seed numbers
say which set a trajectory belongs to, so that a choice made on validation can never see a test
trajectory (tested, ``tests/test_splits.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pdr_gym.errors import ConfigError

__all__ = ["TRAINING_SEED_LIMIT", "TEST_SEED_BASE", "VALIDATION_SEED_BASE", "SET_SIZE_LIMIT", "HELDOUT_SEED_BASE",
           "training_seed", "validation_seeds", "test_seeds", "heldout_seeds", "trajectory_set"]

# the three trajectory sets (seeds of ``random_trajectory``), disjoint by construction:
#: training resets draw their trajectory seed uniformly from ``[0, TRAINING_SEED_LIMIT)``;
TRAINING_SEED_LIMIT = 1_000_000
#: the test set, ``test_seeds(n)``: ``TEST_SEED_BASE + k`` (the former "held-out" set, kept so
#: that published numbers stay comparable); only for reporting;
TEST_SEED_BASE = 1_000_000
#: the validation set, ``validation_seeds(n)``: ``VALIDATION_SEED_BASE + k``; for every choice
#: (best-model selection, early stopping, tuning);
VALIDATION_SEED_BASE = 2_000_000
#: at most this many seeds in each of the validation and test sets (so they never overlap).
SET_SIZE_LIMIT = 1_000_000
#: Old name of :data:`TEST_SEED_BASE`.
HELDOUT_SEED_BASE = TEST_SEED_BASE


def _set_size(n: Any, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= SET_SIZE_LIMIT:
        raise ConfigError(f"{name}: n must be an integer in [0, {SET_SIZE_LIMIT}], got {n!r}")
    return int(n)


def training_seed(rng: np.random.Generator) -> int:
    """The trajectory seed of a training reset: uniform on ``[0, TRAINING_SEED_LIMIT)``, never a validation or test seed."""
    return int(rng.integers(0, TRAINING_SEED_LIMIT))


def validation_seeds(n: int = 50) -> list[int]:
    """The first ``n`` trajectory seeds of the validation set: for model selection, early stopping and tuning."""
    return list(range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + _set_size(n, "validation_seeds")))


def test_seeds(n: int = 50) -> list[int]:
    """The first ``n`` trajectory seeds of the test set: for reported results only."""
    return list(range(TEST_SEED_BASE, TEST_SEED_BASE + _set_size(n, "test_seeds")))


test_seeds.__test__ = False  # type: ignore[attr-defined]  # not a pytest test when imported into a test module

#: Old name of :func:`test_seeds` (the held-out set is the test set).
heldout_seeds = test_seeds


def trajectory_set(seed: int) -> str:
    """Which set a trajectory seed belongs to: ``"training"``, ``"test"``, ``"validation"`` or ``"none"``."""
    if 0 <= seed < TRAINING_SEED_LIMIT:
        return "training"
    if TEST_SEED_BASE <= seed < TEST_SEED_BASE + SET_SIZE_LIMIT:
        return "test"
    if VALIDATION_SEED_BASE <= seed < VALIDATION_SEED_BASE + SET_SIZE_LIMIT:
        return "validation"
    return "none"
