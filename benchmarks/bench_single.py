"""Where a single env's step goes, and which CPU target's kernel runs a few robots fastest; one process.

    python benchmarks/bench_single.py                      # PDR-Track-v0 and v1, 5000 steps a loop
    python benchmarks/bench_single.py --json docs/figures/single_env.json

Part 1, the step's parts: each loop below is timed in turn (the best of ``--repeats`` rounds, the loops alternating
within a round, so that a noisy machine slows all alike), ``--steps`` steps with fixed random float32 actions:

* ``gym.make`` step: the env as users get it (Gymnasium's wrappers), and ``Pendulum-v1``'s the same way (the ratio
  of the speed goal of issue #17);
* the unwrapped env's step;
* ``core.advance_all``: the compiled call with the core's float64 action buffer (what the step runs);
* the kernel's compiled entry alone (``servo.compiled_entry``) and the same kernel called through numba's dispatcher
  (the difference: numba's dispatch by argument types, which the step skips);
* the step's info dict (``PDRTrackEnv._info``).

Part 2, the kernel of a few robots: ``servo._servo_small`` (the kernel of :func:`pdr_gym.servo.small_batch`'s
batches, whose shipped code is the x86-64-v3 build's) against ``servo._servo_serial`` (the other serial batches',
x86-64-v4-512 with 512-bit vectors on an AVX-512 host) on the same robots, alternating, microseconds a robot step.
With the shipped kernels switched off or stale both are numba's build for this machine: the same code, a ratio
near 1, except where one robot steps (N = 1), which ``_servo_small`` runs in its one-robot block
(``servo_kernels._servo_one_robot``, the lane count a compile-time constant; the same results, about 1.1x faster
here). Which code each runs is the header's ``kernels`` line.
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
from pdr_gym import kernel_cache, servo
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore


def _best(loops: dict[str, Callable[[], float]], repeats: int) -> dict[str, float]:
    """Each loop's best time over ``repeats`` rounds, the loops alternating within a round."""
    best = dict.fromkeys(loops, float("inf"))
    for _ in range(repeats):
        for name, loop in loops.items():
            best[name] = min(best[name], loop())
    return best


def step_parts(env_id: str, steps: int, repeats: int) -> dict[str, Any]:
    """Microseconds an agent step of each part of ``env_id``'s single-env step, and Pendulum-v1's step."""
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (steps, 3)).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 is not the newest version
        env = gym.make(env_id)
    raw: Any = env.unwrapped
    pend = gym.make("Pendulum-v1")
    pend_acts = rng.uniform(-2, 2, (steps, 1)).astype(np.float32)
    env.reset(seed=0)
    env.step(acts[0])  # loads (or compiles) the kernel
    pend.reset(seed=0)
    core = raw.core
    buf = np.zeros((1, 3))
    stepping = np.ones(1, dtype=bool)
    entry = servo.compiled_entry(core.kernel, core.X, core.Z, core.R, core.C, core.obs, buf, stepping,
                                 core._no_noise, core._work, servo.NO_INFO)

    def run(step: Callable[[Any], Any], actions: np.ndarray, reset: Callable[[], Any]) -> float:
        reset()
        t0 = time.perf_counter()
        for a in actions:
            step(a)
            if raw._needs_reset:
                reset()
        return (time.perf_counter() - t0) / len(actions) * 1e6

    def wrapped() -> float:
        return run(env.step, acts, lambda: env.reset(seed=0))

    def unwrapped() -> float:
        return run(raw.step, acts, lambda: raw.reset(seed=0))

    def call(kernel: Any) -> Callable[[], float]:
        def loop() -> float:
            raw.reset(seed=0)
            t0 = time.perf_counter()
            for a in acts:
                buf[0] = a
                kernel(core.X, core.Z, core.R, core.C, core.obs, buf, stepping, core._no_noise, core._work, servo.NO_INFO)
                if core.Z[0, servo.Z_TERM] or core.Z[0, servo.Z_TRUNC]:
                    raw.reset(seed=0)
            return (time.perf_counter() - t0) / steps * 1e6
        return loop

    def advance_all() -> float:
        raw.reset(seed=0)
        t0 = time.perf_counter()
        for a in acts:
            core.action_buffer[0] = a
            core.advance_all()
            if core.Z[0, servo.Z_TERM] or core.Z[0, servo.Z_TRUNC]:
                raw.reset(seed=0)
        return (time.perf_counter() - t0) / steps * 1e6

    def info() -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            raw._info("")
        return (time.perf_counter() - t0) / steps * 1e6

    def pendulum() -> float:
        t0 = time.perf_counter()
        for a in pend_acts:
            _, _, term, trunc, _ = pend.step(a)
            if term or trunc:
                pend.reset()
        return (time.perf_counter() - t0) / steps * 1e6

    best = _best({"gym.make step": wrapped, "unwrapped step": unwrapped, "core.advance_all": advance_all,
                  "kernel, compiled entry": call(entry), "kernel, numba dispatch": call(core.kernel),
                  "info dict": info, "Pendulum-v1 gym.make step": pendulum}, repeats)
    env.close()
    pend.close()
    return {"env_id": env_id, "us": best, "ratio": best["Pendulum-v1 gym.make step"] / best["gym.make step"],
            "kernel": getattr(core.kernel, "__name__", repr(core.kernel))}


def small_kernels(ns: list[int], steps: int, repeats: int) -> list[dict[str, Any]]:
    """Microseconds a robot step of ``_servo_small`` and ``_servo_serial`` on the same N robots, alternating."""
    rows = []
    for n in ns:
        core = TrackingCore(n, EnvConfig(trajectory="random"))
        seeds = [np.random.default_rng(i) for i in range(n)]
        core.reset_envs(np.arange(n), seeds, None)
        act = np.random.default_rng(n).uniform(-1, 1, (n, 3))
        stepping = np.ones(n, dtype=bool)
        calls = max(20, steps // n)

        def loop(kernel: Any) -> Callable[[], float]:
            def run() -> float:
                core.reset_envs(np.arange(n), [np.random.default_rng(i) for i in range(n)], None)
                t0 = time.perf_counter()
                for _ in range(calls):
                    kernel(core.X, core.Z, core.R, core.C, core.obs, act, stepping, core._no_noise, core._work, servo.NO_INFO)
                return (time.perf_counter() - t0) / calls / n * 1e6
            return run

        for k in (servo._servo_small, servo._servo_serial):
            k(core.X, core.Z, core.R, core.C, core.obs, act, stepping, core._no_noise, core._work, servo.NO_INFO)  # load
        best = _best({"_servo_small": loop(servo._servo_small), "_servo_serial": loop(servo._servo_serial)}, repeats)
        rows.append({"n": n, "us_per_robot_step": best, "serial_over_small": best["_servo_serial"] / best["_servo_small"],
                     "kernel_for": "_servo_small" if servo.small_batch(n) else "_servo_serial"})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--env-ids", nargs="+", default=["PDR-Track-v0", "PDR-Track-v1"])
    ap.add_argument("--steps", type=int, default=5000, help="agent steps a timed loop (default 5000)")
    ap.add_argument("--repeats", type=int, default=7, help="rounds; each loop's best is kept (default 7)")
    ap.add_argument("--n", type=int, nargs="+", default=[1, 4, 6, 8, 12, 16, 24],
                    help="batch sizes of part 2 (default 1 4 6 8 12 16 24)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    head = f"{platform.processor() or platform.machine()}, kernels: {kernel_cache.shipped_state()}"
    print(head)
    parts = [step_parts(e, args.steps, args.repeats) for e in args.env_ids]
    names = list(parts[0]["us"])
    print("| part (us an agent step) | " + " | ".join(p["env_id"] for p in parts) + " |")
    print("|---|" + "---|" * len(parts))
    for name in names:
        print(f"| {name} | " + " | ".join(f"{p['us'][name]:.2f}" for p in parts) + " |")
    print("| ratio to Pendulum-v1 | " + " | ".join(f"{p['ratio']:.2f}" for p in parts) + " |")
    small = small_kernels(args.n, args.steps, args.repeats)
    print()
    print("| N | _servo_small (us a robot step) | _servo_serial | serial / small | kernel_for(N) |")
    print("|---|---|---|---|---|")
    for r in small:
        us = r["us_per_robot_step"]
        print(f"| {r['n']} | {us['_servo_small']:.2f} | {us['_servo_serial']:.2f} | {r['serial_over_small']:.2f} | "
              f"{r['kernel_for']} |")
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": head, "command": "python benchmarks/bench_single.py "
                                               + " ".join(argv if argv is not None else sys.argv[1:]),
                                               "step_parts": parts, "small_kernels": small}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
