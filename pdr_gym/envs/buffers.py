"""Aligned array buffers: the vector envs' observation buffer and the copies they return.

glibc's ``memcpy`` (what numpy's copy of a contiguous array calls) runs on this project's AMD EPYC (Zen 3, glibc
2.36) 10-21x slower when the source and destination addresses differ by 8 or 16 bytes modulo 32, for copies of
32 KiB to 512 KiB (``python benchmarks/bench_copy.py``: 352 KiB, the observation of 4096 robots, in 12 against
206 us). numpy's arrays are 16-byte aligned, so an ordinary ``obs.copy()`` of a large batch fell on the slow side or
not by the luck of the heap. The vector envs keep their observation buffer 64-byte aligned
(:func:`aligned_zeros`) and return 64-byte aligned copies of it (:func:`aligned_copy`): the same values, the same
dtype and shape, a copy the next step does not change.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import numpy as np
from numpy.typing import DTypeLike, NDArray

#: The alignment (bytes) of the buffers made here: a cache line.
ALIGN = 64
#: Arrays smaller than this (bytes; 372 robots' observation) are copied with ``ndarray.copy``: the aligned copy's
#: own cost (2-3 us more than a copy the heap happens to align) would show in a small batch's step, against the up to
#: 20 us a misaligned copy of 32 KiB costs.
ALIGNED_COPY_MIN_BYTES = 32768


def aligned_empty(shape: tuple[int, ...], dtype: DTypeLike) -> NDArray[Any]:
    """An uninitialised C-contiguous array of ``shape`` and ``dtype`` whose data starts on an :data:`ALIGN`-byte
    boundary (a view of a slightly larger byte buffer)."""
    dt = np.dtype(dtype)
    nbytes = math.prod(shape) * dt.itemsize
    raw = np.empty(nbytes + ALIGN, dtype=np.uint8)
    # the buffer's address (ctypes: 0.5 us, against 3 us for __array_interface__ or .ctypes.data); numpy's stubs do
    # not declare the buffer protocol its arrays have
    start = -ctypes.addressof(ctypes.c_char.from_buffer(raw)) % ALIGN  # type: ignore[arg-type]
    return np.ndarray(shape, dt, raw, start)


def aligned_zeros(shape: tuple[int, ...], dtype: DTypeLike) -> NDArray[Any]:
    """:func:`aligned_empty`, filled with zeros."""
    out = aligned_empty(shape, dtype)
    out.fill(0)
    return out


def aligned_copy(a: NDArray[Any]) -> NDArray[Any]:
    """A C-contiguous copy of ``a`` (its values, dtype and shape), :data:`ALIGN`-byte aligned when ``a`` holds at
    least :data:`ALIGNED_COPY_MIN_BYTES` bytes (otherwise ``a.copy()``). Fast where ``a`` is aligned too (the
    envs' buffer, :func:`aligned_zeros`): a source 16 bytes off a 32-byte boundary would take the slow side."""
    if a.nbytes < ALIGNED_COPY_MIN_BYTES:
        return a.copy()
    out = aligned_empty(a.shape, a.dtype)
    np.copyto(out, a)
    return out
