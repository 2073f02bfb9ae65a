"""``np.random.default_rng(seed)``'s generator state, computed without its cost (a trajectory seed per reset).

Every training reset of a random-trajectory env draws its trajectory from
``np.random.default_rng(seed)`` with a fresh seed (:func:`pdr_gym.envs.core.TrackingCore.reset_envs`).
Making that generator costs about 18 us, mostly ``SeedSequence``'s hashing in Python-level
code: a tenth of a robot's reset. :func:`seeded_generator` computes the same PCG64 state
(``SeedSequence``'s mixing, compiled, then PCG64's seeding: numpy's ``bit_generator.pyx``
and ``pcg64.c``) and sets it on a generator this thread reuses. The state, and so every
draw, is numpy's own: tests compare it with ``default_rng(seed)``'s for many seeds, small
and large.

:func:`random_batch` goes further for a batch of seeds (the resets of a vector env): the first draws of
``np.random.default_rng(seed).random(n)`` for every seed in one compiled call (the seeding above, then PCG64's
steps and numpy's doubles, ``pcg64.h`` and ``distributions.c``), tested equal to numpy's for many seeds.
"""

from __future__ import annotations

import threading

import numpy as np
from numpy.typing import NDArray

from pdr_gym.servo import cached_njit

__all__ = ["pcg64_state", "random_batch", "seeded_generator"]

_M32 = np.uint64(0xFFFFFFFF)
_INIT_A, _MULT_A = np.uint64(0x43B0D7E5), np.uint64(0x931E8875)
_INIT_B, _MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
_MIX_L, _MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_SHIFT = np.uint64(16)
_POOL = 4  # SeedSequence's DEFAULT_POOL_SIZE
_PCG_MULT = 0x2360ED051FC65DA44385DF649FCCF645  # PCG_DEFAULT_MULTIPLIER_128
_M128 = (1 << 128) - 1
_PCG_MULT_HI, _PCG_MULT_LO = np.uint64(_PCG_MULT >> 64), np.uint64(_PCG_MULT & ((1 << 64) - 1))
_U1, _U11, _U32, _U58, _U63 = np.uint64(1), np.uint64(11), np.uint64(32), np.uint64(58), np.uint64(63)
#: numpy's double from a 64-bit draw: its top 53 bits over 2**53 (``next_double``)
_TO_DOUBLE = 1.0 / 9007199254740992.0
#: The largest seed :func:`random_batch` takes (an int64); larger ones go through :func:`seeded_generator`.
BATCH_SEED_MAX = (1 << 63) - 1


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


@cached_njit(nogil=True, inline="always")
def _mul128(ah, al, bh, bl):
    """``(ah:al) * (bh:bl) mod 2**128`` of unsigned 64-bit halves (high, low): the product's halves."""
    a0, a1 = al & _M32, al >> _U32
    b0, b1 = bl & _M32, bl >> _U32
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> _U32) + (p01 & _M32) + (p10 & _M32)
    lo = (p00 & _M32) | (mid << _U32)
    hi = p11 + (p01 >> _U32) + (p10 >> _U32) + (mid >> _U32) + al * bh + ah * bl
    return hi, lo


@cached_njit(nogil=True, inline="always")
def _add128(ah, al, bh, bl):
    """``(ah:al) + (bh:bl) mod 2**128``: the sum's halves."""
    lo = al + bl
    return ah + bh + (_U1 if lo < al else np.uint64(0)), lo


@cached_njit(nogil=True)
def _random_batch(seeds, n):
    """(len(seeds), n) doubles: row m is ``np.random.default_rng(seeds[m]).random(n)`` (seeds: int64 >= 0)."""
    out = np.empty((seeds.shape[0], n))
    ent = np.zeros(2, dtype=np.uint64)
    for m in range(seeds.shape[0]):
        s = np.uint64(seeds[m])
        ent[0] = s & _M32
        ent[1] = s >> _U32
        w0, w1, w2, w3 = _seed_words(ent[:1] if ent[1] == 0 else ent)
        # pcg64_state: init_state = w0:w1, inc = (w2:w3) << 1 | 1; state = inc, then (state + init_state) MULT + inc
        ih, il = (w2 << _U1) | (w3 >> _U63), (w3 << _U1) | _U1
        sh, sl = _add128(ih, il, w0, w1)
        sh, sl = _mul128(sh, sl, _PCG_MULT_HI, _PCG_MULT_LO)
        sh, sl = _add128(sh, sl, ih, il)
        for k in range(n):  # pcg64_random_r: a step, then XSL-RR of the new state; next_double
            sh, sl = _mul128(sh, sl, _PCG_MULT_HI, _PCG_MULT_LO)
            sh, sl = _add128(sh, sl, ih, il)
            x, r = sh ^ sl, sh >> _U58
            v = (x >> r) | (x << ((np.uint64(64) - r) & _U63))  # a rotation right by r (mod 64)
            out[m, k] = np.float64(v >> _U11) * _TO_DOUBLE
    return out


def random_batch(seeds: NDArray[np.int64], n: int) -> NDArray[np.float64]:
    """``np.random.default_rng(seed).random(n)`` for every seed of ``seeds`` (int64, each in ``[0,``
    :data:`BATCH_SEED_MAX` ``]``): an array (len(seeds), n) of the same doubles, in one compiled call (about a
    twentieth of a microsecond a draw, against about 20 us a seed through ``default_rng``)."""
    seeds = np.ascontiguousarray(seeds, dtype=np.int64)
    if seeds.ndim != 1:
        raise ValueError(f"random_batch: seeds must be one-dimensional, got shape {seeds.shape}")
    if len(seeds) and seeds.min() < 0:
        raise ValueError(f"random_batch: seeds must be >= 0, got {int(seeds.min())}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise ValueError(f"random_batch: n must be an integer >= 0, got {n!r}")
    return _random_batch(seeds, int(n))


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
