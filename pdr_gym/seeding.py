"""``np.random.default_rng(seed)``'s generator state, computed without its cost (a trajectory seed per reset).

Every training reset of a random-trajectory env draws its trajectory from
``np.random.default_rng(seed)`` with a fresh seed (:func:`pdr_gym.envs.core.TrackingCore.reset_envs`).
Making that generator costs about 18 us, mostly ``SeedSequence``'s hashing in Python-level
code: a tenth of a robot's reset. :func:`seeded_generator` computes the same PCG64 state
(``SeedSequence``'s mixing, compiled, then PCG64's seeding: numpy's ``bit_generator.pyx``
and ``pcg64.c``) and sets it on a generator this thread reuses. The state, and so every
draw, is numpy's own: tests compare it with ``default_rng(seed)``'s for many seeds, small
and large.
"""

from __future__ import annotations

import threading

import numpy as np

from pdr_gym.servo import cached_njit

__all__ = ["pcg64_state", "seeded_generator"]

_M32 = np.uint64(0xFFFFFFFF)
_INIT_A, _MULT_A = np.uint64(0x43B0D7E5), np.uint64(0x931E8875)
_INIT_B, _MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
_MIX_L, _MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_SHIFT = np.uint64(16)
_POOL = 4  # SeedSequence's DEFAULT_POOL_SIZE
_PCG_MULT = 0x2360ED051FC65DA44385DF649FCCF645  # PCG_DEFAULT_MULTIPLIER_128
_M128 = (1 << 128) - 1


@cached_njit(nogil=True)
def _seed_words(entropy):
    """``SeedSequence(entropy).generate_state(4, np.uint64)`` for ``entropy`` as uint32 words (uint64 array),
    least significant first: the four words."""
    hash_a = _INIT_A
    pool = np.zeros(_POOL, dtype=np.uint64)
    for i in range(_POOL):  # hashmix of each entropy word (0 beyond them)
        v = entropy[i] if i < entropy.shape[0] else np.uint64(0)
        v ^= hash_a
        hash_a = (hash_a * _MULT_A) & _M32
        v = (v * hash_a) & _M32
        pool[i] = v ^ (v >> _SHIFT)
    for src in range(max(_POOL, entropy.shape[0])):  # the pool's words into each other, then the rest of the entropy
        for dst in range(_POOL):
            if src < _POOL and src == dst:
                continue
            v = pool[src] if src < _POOL else entropy[src]
            v ^= hash_a
            hash_a = (hash_a * _MULT_A) & _M32
            v = (v * hash_a) & _M32
            v ^= v >> _SHIFT
            r = (_MIX_L * pool[dst] - _MIX_R * v) & _M32
            pool[dst] = r ^ (r >> _SHIFT)
    hash_b = _INIT_B
    out = np.zeros(4, dtype=np.uint64)
    for k in range(8):  # generate_state: eight uint32 words, paired little-endian into uint64
        v = pool[k % _POOL] ^ hash_b
        hash_b = (hash_b * _MULT_B) & _M32
        v = (v * hash_b) & _M32
        v ^= v >> _SHIFT
        out[k // 2] |= v << np.uint64(32 * (k % 2))
    return out[0], out[1], out[2], out[3]


def pcg64_state(seed: int) -> tuple[int, int]:
    """The PCG64 ``(state, inc)`` of ``np.random.default_rng(seed)`` (``seed``: an int >= 0)."""
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    words = []
    while True:
        words.append(seed & 0xFFFFFFFF)
        seed >>= 32
        if not seed:
            break
    w0, w1, w2, w3 = _seed_words(np.array(words, dtype=np.uint64))
    init_state = (int(w0) << 64) | int(w1)
    inc = (((int(w2) << 64) | int(w3)) << 1 | 1) & _M128
    state = inc  # pcg_setseq_128_srandom_r: a step from 0, add the seed, a step
    state = ((state + init_state) * _PCG_MULT + inc) & _M128
    return state, inc


_LOCAL = threading.local()


def seeded_generator(seed: int) -> np.random.Generator:
    """A generator in the state of ``np.random.default_rng(seed)`` (every draw the same).

    The generator is this thread's, reused: the next call in the thread resets it. Draw from
    it before then (as one trajectory's draw does), or use ``default_rng``.
    """
    rng = getattr(_LOCAL, "rng", None)
    if rng is None:
        rng = _LOCAL.rng = np.random.Generator(np.random.PCG64(0))
    state, inc = pcg64_state(seed)
    rng.bit_generator.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": inc},
                               "has_uint32": 0, "uinteger": 0}
    return rng
