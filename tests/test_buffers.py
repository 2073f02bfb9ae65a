"""The vector envs' observation buffer and the copies they return: 64-byte aligned, the same values, independent."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym.envs import buffers
from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv


def _address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


@pytest.mark.parametrize("shape, dtype", [((4096, 22), np.float32), ((3, 5, 7), np.float64), ((1, 22), np.float32),
                                          ((1,), np.int8)])
def test_aligned_empty_and_zeros(shape: tuple[int, ...], dtype: type) -> None:
    for a in (buffers.aligned_empty(shape, dtype), buffers.aligned_zeros(shape, dtype)):
        assert a.shape == shape and a.dtype == dtype and a.flags.c_contiguous and a.flags.writeable
        assert _address(a) % buffers.ALIGN == 0
    assert not buffers.aligned_zeros(shape, dtype).any()


def test_aligned_copy_is_an_aligned_independent_copy() -> None:
    rng = np.random.default_rng(0)
    raw = np.empty(4096 * 22 * 4 + 64, np.uint8)  # a source 16 bytes off a cache line, as numpy's arrays can be
    start = (16 - _address(raw)) % 64
    src = raw[start:start + 4096 * 22 * 4].view(np.float32).reshape(4096, 22)
    src[:] = rng.standard_normal(src.shape)
    out = buffers.aligned_copy(src)
    assert _address(out) % buffers.ALIGN == 0 and out.shape == src.shape and out.dtype == src.dtype
    assert np.array_equal(out, src)
    src[0, 0] += 1.0  # a copy: a later write to the source does not reach it
    assert out[0, 0] != src[0, 0]
    small = rng.standard_normal((4, 3))  # below the threshold: ndarray.copy
    assert small.nbytes < buffers.ALIGNED_COPY_MIN_BYTES
    copied = buffers.aligned_copy(small)
    assert np.array_equal(copied, small) and not np.shares_memory(copied, small)


def test_the_vector_env_returns_aligned_copies_of_its_observation() -> None:
    """At N = 1024 (90 KiB of observation) the env's buffer and every observation it returns are 64-byte aligned;
    the observation equals the buffer and the next step does not change it; a pickled env keeps an aligned buffer
    that its kernel writes (its steps equal the original's)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        env = gym.make_vec("PDR-Track-v0", num_envs=1024, vectorization_mode="vector_entry_point")
    core = env.unwrapped.core  # type: ignore[attr-defined]
    assert _address(core.obs) % buffers.ALIGN == 0
    obs, _ = env.reset(seed=1)
    assert _address(obs) % buffers.ALIGN == 0 and np.array_equal(obs, core.obs)
    rng = np.random.default_rng(2)
    a = rng.uniform(-1, 1, (3, 1024, 3)).astype(np.float32)
    first = env.step(a[0])[0]
    kept = first.copy()
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert _address(clone.core.obs) % buffers.ALIGN == 0
    second = env.step(a[1])[0]
    assert _address(second) % buffers.ALIGN == 0 and np.array_equal(first, kept) and not np.array_equal(first, second)
    assert np.array_equal(clone.step(a[1])[0], second) and np.array_equal(clone.core.obs, core.obs)
    # numpy's own copies are 16-byte aligned, a quarter of them 64 by chance: more steps, so luck cannot pass this
    assert all(_address(env.step(a[2])[0]) % buffers.ALIGN == 0 for _ in range(8))


def test_the_sb3_adapter_returns_aligned_copies() -> None:
    venv = PDRTrackSB3VecEnv(512)
    obs = venv.reset()
    assert _address(obs) % buffers.ALIGN == 0 and np.array_equal(obs, venv.core.obs)
    for _ in range(8):  # several steps: a quarter of numpy's own copies are 64-byte aligned by chance
        obs2, _, _, _ = venv.step(np.zeros((512, 3), np.float32))
        assert _address(obs2) % buffers.ALIGN == 0 and np.array_equal(obs2, venv.core.obs)
        assert not np.shares_memory(obs2, venv.core.obs)
    assert not np.shares_memory(obs, venv.core.obs)
