"""What a copy's alignment costs: memcpy by the source's and destination's relative offset, and the vector env's step
with the observation copy it returns aligned or not; one process.

    python benchmarks/bench_copy.py                         # sizes 32 KiB - 1 MiB; the vector env at N = 4096
    python benchmarks/bench_copy.py --n 1024 4096 --json docs/figures/copy_alignment.json

Part 1: ``np.copyto`` of a contiguous byte array into a destination whose address differs from the source's by
``offset`` bytes modulo 4096 (the source 4096-byte aligned), microseconds a copy, the best of ``--repeats`` rounds
(the offsets alternating within a round). numpy copies a contiguous array with the C library's ``memcpy``; on the
project's AMD EPYC (Zen 3, glibc 2.36) copies of 32 KiB-512 KiB run about 10x slower when the two addresses differ
by 8 or 16 modulo 32. numpy's arrays are 16-byte aligned, so ``ndarray.copy()`` of a large array is fast or slow by
where the heap puts the copy.

Part 2: the vector env (``gym.make_vec("PDR-Track-v0", num_envs=N, vectorization_mode="vector_entry_point")``)
stepped with fixed random actions, its returned observation made in turn by :func:`pdr_gym.envs.buffers.aligned_copy`
(what the env does: source and copy 64-byte aligned) and by a copy into a destination 16 bytes off the source's
alignment (what ``ndarray.copy()`` gets when the heap falls that way); agent steps per second, the best of
``--repeats`` loops of ``--steps`` steps each, the two alternating, and their ratio.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym.envs import buffers, pdr_track_vector

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:  # the other benchmarks (run from anywhere, or loaded by file)
    sys.path.insert(0, str(HERE))
from bench_single import _best  # noqa: E402  (each loop's best over the rounds, the loops alternating in a round)

#: The relative offsets (bytes, destination - source modulo 4096) part 1 times.
OFFSETS = (0, 8, 16, 32, 64)


def _address(a: np.ndarray) -> int:
    return int(a.__array_interface__["data"][0])


def _at_offset(raw: np.ndarray, offset: int, nbytes: int) -> np.ndarray:
    """``nbytes`` of ``raw`` starting ``offset`` bytes past a 4096-byte boundary."""
    start = (offset - _address(raw)) % 4096
    return raw[start:start + nbytes]


def memcpy_table(sizes: list[int], repeats: int, copies: int = 200) -> list[dict[str, Any]]:
    """Part 1: microseconds a ``np.copyto`` of ``size`` bytes at each of :data:`OFFSETS`, and the slowest over the
    aligned one."""
    rows = []
    for size in sizes:
        src = _at_offset(np.empty(size + 8192, np.uint8), 0, size)
        src[:] = 7
        raw = np.empty(size + 8192, np.uint8)
        dst = {off: _at_offset(raw, off, size) for off in OFFSETS}

        def loop(d: np.ndarray) -> Callable[[], float]:
            def run() -> float:
                t0 = time.perf_counter()
                for _ in range(copies):
                    np.copyto(d, src)
                return (time.perf_counter() - t0) / copies * 1e6
            return run

        best = _best({str(off): loop(d) for off, d in dst.items()}, repeats)
        us = {int(k): v for k, v in best.items()}
        rows.append({"bytes": size, "us": us, "worst_over_aligned": max(us.values()) / us[0]})
    return rows


def _misaligned_copy(a: np.ndarray) -> np.ndarray:
    """A copy of ``a`` whose data starts 16 bytes off ``a``'s alignment modulo 64 (the slow side of part 1)."""
    raw = np.empty(a.nbytes + 4096 + 64, np.uint8)
    out = _at_offset(raw, (_address(a) + 16) % 4096, a.nbytes).view(a.dtype).reshape(a.shape)
    np.copyto(out, a)
    return out


def env_rates(n: int, steps: int, repeats: int) -> dict[str, Any]:
    """Part 2: agent steps per second of the vector env at ``n`` with its aligned observation copy and with a
    misaligned one (the module's ``aligned_copy`` swapped in turn), and their ratio."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 is not the newest version
        env = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point")
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    copies = {"aligned": buffers.aligned_copy, "misaligned": _misaligned_copy}

    def loop(copy: Callable[[np.ndarray], np.ndarray]) -> Callable[[], float]:
        def run() -> float:
            pdr_track_vector.aligned_copy = copy  # type: ignore[attr-defined]
            try:
                t0 = time.perf_counter()
                for a in acts:
                    env.step(a)
                return (time.perf_counter() - t0) / (steps * n)
            finally:
                pdr_track_vector.aligned_copy = buffers.aligned_copy  # type: ignore[attr-defined]
        return run

    for copy in copies.values():  # warm: the kernel and both copies
        loop(copy)()
    best = _best({k: loop(c) for k, c in copies.items()}, repeats)
    env.close()
    rate = {k: 1.0 / v for k, v in best.items()}
    return {"n": n, "steps_per_s": rate, "obs_bytes": n * env.single_observation_space.shape[0] * 4,
            "aligned_over_misaligned": rate["aligned"] / rate["misaligned"]}


def format_tables(memcpy: list[dict[str, Any]], envs: list[dict[str, Any]]) -> str:
    lines = ["| bytes | " + " | ".join(f"+{o}" for o in OFFSETS) + " | slowest / +0 |",
             "|---|" + "---|" * (len(OFFSETS) + 1)]
    for r in memcpy:
        lines.append(f"| {r['bytes']:,} | " + " | ".join(f"{r['us'][o]:.1f}" for o in OFFSETS)
                     + f" | {r['worst_over_aligned']:.1f} |")
    if envs:
        lines += ["", "| N | observation (bytes) | aligned copy (steps/s) | misaligned copy (steps/s) | ratio |",
                  "|---|---|---|---|---|"]
        for e in envs:
            lines.append(f"| {e['n']} | {e['obs_bytes']:,} | {e['steps_per_s']['aligned']:,.0f} | "
                         f"{e['steps_per_s']['misaligned']:,.0f} | {e['aligned_over_misaligned']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[32768, 131072, 360448, 1048576],
                    help="bytes of part 1's copies (default 32 KiB, 128 KiB, 352 KiB: N = 4096's observation, 1 MiB)")
    ap.add_argument("--n", type=int, nargs="*", default=[4096], help="batch sizes of part 2 (none: skip it)")
    ap.add_argument("--steps", type=int, default=20, help="agent steps a loop of part 2 (default 20)")
    ap.add_argument("--repeats", type=int, default=7, help="rounds; each loop's best is kept (default 7)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if any(s < 1 for s in args.sizes) or any(n < 1 for n in args.n) or args.steps < 1 or args.repeats < 1:
        ap.error(f"--sizes, --n, --steps and --repeats must be >= 1, got {args.sizes}, {args.n}, {args.steps}, "
                 f"{args.repeats}")
    head = f"{platform.processor() or platform.machine()}, {' '.join(platform.libc_ver())}"
    print(head)
    memcpy = memcpy_table(args.sizes, args.repeats)
    envs = [env_rates(n, args.steps, args.repeats) for n in args.n]
    print(format_tables(memcpy, envs))
    if args.json:
        command = "python benchmarks/bench_copy.py " + " ".join(argv if argv is not None else sys.argv[1:])
        args.json.write_text(json.dumps({"machine": head, "command": command.strip(), "memcpy": memcpy,
                                         "vector_env": envs}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
