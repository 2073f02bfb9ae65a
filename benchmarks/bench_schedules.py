"""How the parallel servo kernel's blocks are scheduled, with one core busy (issue #17): an experiment, not a row of run.py.

    python benchmarks/bench_schedules.py                      # omp schedules
    python benchmarks/bench_schedules.py --tbb-lib DIR        # and TBB (DIR holds libtbb.so.12, e.g. the tbb wheel's
                                                              # tbb-*.data/data/lib unpacked; numba loads it from there)

The vector env at N = 4096 (``PDR-Track-v0``, random trajectories), each condition in a fresh process, the conditions
alternating ``--repeats`` times, each keeping its best rate (agent steps/s), with ``--busy`` processes spinning
``while True: pass`` beside it (0: the machine otherwise idle). Ratios are against "one thread" of the same run.

* ``one thread``: ``NUMBA_NUM_THREADS=1`` (the chooser's one-thread kernel runs; the reference);
* ``auto``: the default (:class:`pdr_gym.servo.ChosenKernel`, which picks one thread or all at run time);
* ``parallel, static``: the parallel kernel always (``PDR_GYM_KERNEL=parallel``): numba's prange over the blocks of 64
  robots, each thread a fixed share of them (OpenMP's static schedule);
* ``parallel, dynamic``: an experimental kernel defined here: one prange iteration per thread, each taking the next
  block from a shared atomic counter until none is left, so that a thread that gets less of its core takes fewer
  blocks; its results equal the default kernel's (checked here, bit for bit); with ``OMP_WAIT_POLICY=PASSIVE`` too;
* ``TBB, chunks of c blocks``: numba's TBB threading layer (work stealing) with ``numba.set_parallel_chunksize(c)``.

It reaches into :mod:`pdr_gym.servo`'s private stages on purpose: it is a variant of the kernel, measured before
deciding whether to build it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

_SNIPPET = r"""
import json, os, sys, time
import numpy as np, gymnasium as gym, numba, pdr_gym
from pdr_gym import servo
mode, chunk = sys.argv[1], int(sys.argv[2])
if chunk:
    numba.set_parallel_chunksize(chunk)
if mode == "dynamic":
    from numba import types
    from numba.core import cgutils
    from numba.extending import intrinsic
    from pdr_gym.servo import _servo_block, _take_actions, _index_stepping, _layout, NW, BLOCK

    @intrinsic
    def fetch_add(typingctx, arr, idx, val):
        def codegen(context, builder, signature, args):
            ary = context.make_array(signature.args[0])(context, builder, args[0])
            ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]], wraparound=False)
            return builder.atomic_rmw("add", ptr, args[2], "seq_cst")
        return types.int64(arr, idx, val), codegen

    @numba.njit(nogil=True, parallel=True, error_model="numpy")
    def dynamic(X, Z, R, C, obs, act, stepping, noise, work, info, counter):
        bad = _take_actions(X, C, act, stepping)
        if bad >= 0:
            return bad
        m = _index_stepping(Z, stepping)
        vo, ko = _layout(R)
        nblocks = (m + BLOCK - 1) // BLOCK
        counter[0] = 0
        for w in numba.prange(numba.get_num_threads()):
            scratch = np.empty(NW * BLOCK)
            while True:
                b = fetch_add(counter, 0, np.int64(1))
                if b >= nblocks:
                    break
                _servo_block(b, m, scratch, X, Z, R, C, obs, noise, vo, ko, info)
        return -1

    counter = np.zeros(8, np.int64)
    default_parallel = servo._servo_parallel
    servo._servo_parallel = lambda X, Z, R, C, obs, act, stepping, noise, work, info: dynamic(
        X, Z, R, C, obs, act, stepping, noise, work, info, counter)
    # the same results as the default kernel, bit for bit (the blocks are independent)
    outs = []
    for fn in (default_parallel, servo._servo_parallel):
        servo._servo_parallel = fn
        v = gym.make_vec("PDR-Track-v0", num_envs=300, trajectory="random")
        v.reset(seed=1)
        a = np.random.default_rng(1).uniform(-1, 1, (300, 3))
        outs.append(np.concatenate([v.step(a)[0] for _ in range(15)]))
    assert np.array_equal(outs[0], outs[1]), "the dynamic schedule changed the results"
n, k = 4096, 60
v = gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random")
v.reset(seed=0)
a = np.random.default_rng(0).uniform(-1, 1, (n, 3))
v.step(a); v.step(a)
best = 0.0
for _ in range(3):
    t0 = time.perf_counter()
    for i in range(k):
        v.step(a)
        if time.perf_counter() - t0 > 2.0:
            break
    best = max(best, n * (i + 1) / (time.perf_counter() - t0))
print(json.dumps({"steps_per_s": best, "layer": numba.threading_layer(), "threads": numba.get_num_threads()}))
"""

#: label -> (environment, snippet mode, chunk size)
CONDITIONS: dict[str, tuple[dict[str, str], str, int]] = {
    "one thread": ({"NUMBA_NUM_THREADS": "1", "NUMBA_THREADING_LAYER": "omp"}, "default", 0),
    "auto": ({"NUMBA_THREADING_LAYER": "omp"}, "default", 0),
    "parallel, static": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "parallel"}, "default", 0),
    "parallel, dynamic": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "parallel"}, "dynamic", 0),
    "parallel, dynamic, passive wait": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "parallel",
                                         "OMP_WAIT_POLICY": "PASSIVE"}, "dynamic", 0),
}
TBB_CONDITIONS: dict[str, tuple[dict[str, str], str, int]] = {
    f"TBB, chunks of {c} block(s)": ({"NUMBA_THREADING_LAYER": "tbb", "PDR_GYM_KERNEL": "parallel"}, "default", c)
    for c in (1, 2)
}


def measure(env_extra: dict[str, str], mode: str, chunk: int, busy: int, tbb_lib: str | None) -> dict[str, float]:
    env = dict(os.environ)
    for key in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "PDR_GYM_KERNEL", "OMP_WAIT_POLICY"):
        env.pop(key, None)
    env.update(env_extra)
    if tbb_lib:
        env["LD_LIBRARY_PATH"] = tbb_lib + os.pathsep + env.get("LD_LIBRARY_PATH", "")
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
    try:
        if spinners:
            time.sleep(0.3)
        out = subprocess.run([sys.executable, "-W", "ignore", "-c", _SNIPPET, mode, str(chunk)], env=env,
                             capture_output=True, text=True, check=True)
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--busy", type=int, default=1, help="busy-loop processes beside each measurement (default 1)")
    ap.add_argument("--repeats", type=int, default=3, help="rounds of all conditions, best of each kept (default 3)")
    ap.add_argument("--tbb-lib", default=None, help="a folder with libtbb.so.12: add the TBB rows")
    ap.add_argument("-o", "--output", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    conds = dict(CONDITIONS, **(TBB_CONDITIONS if args.tbb_lib else {}))
    best: dict[str, dict[str, float]] = {}
    for _ in range(args.repeats):
        for label, (extra, mode, chunk) in conds.items():
            r = measure(extra, mode, chunk, args.busy, args.tbb_lib)
            if label not in best or r["steps_per_s"] > best[label]["steps_per_s"]:
                best[label] = r
    ref = best["one thread"]["steps_per_s"]
    print(f"N = 4096, {args.busy} busy core(s), best of {args.repeats} alternating rounds")
    print(f"{'schedule':34s} {'agent steps/s':>14s} {'vs one thread':>14s}  layer, threads")
    rows = []
    for label, r in best.items():
        rows.append({"schedule": label, "busy": args.busy, **r, "ratio_vs_one_thread": r["steps_per_s"] / ref})
        print(f"{label:34s} {r['steps_per_s']:14,.0f} {r['steps_per_s'] / ref:14.2f}  {r['layer']}, {r['threads']}")
    if args.output:
        with open(args.output, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
