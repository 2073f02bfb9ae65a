"""How the parallel servo kernel's blocks are scheduled, with one core busy (issue #17): an experiment, not a row of run.py.

    python benchmarks/bench_schedules.py                      # omp schedules
    python benchmarks/bench_schedules.py --tbb-lib DIR        # and TBB (DIR holds libtbb.so.12, e.g. the tbb wheel's
                                                              # tbb-*.data/data/lib unpacked; numba loads it from there)

The vector env at N = 4096 (``PDR-Track-v0``, random trajectories), each condition in a fresh process, the conditions
alternating ``--repeats`` times, each keeping its best rate (agent steps/s), with ``--busy`` processes spinning
``while True: pass`` beside it (0: the machine otherwise idle). Ratios are against "one thread" of the same run.

* ``one thread``: ``NUMBA_NUM_THREADS=1`` (the chooser's one-thread kernel runs; the reference);
* ``shared (the default)``: :class:`pdr_gym.servo.SharedKernel`, the calling thread and a worker a core more taking
  blocks from one counter, each computing again what another still holds once it is empty (no barrier);
* ``auto``: ``PDR_GYM_KERNEL=auto`` (:class:`pdr_gym.servo.ChosenKernel`, which picks one thread or all at run time;
  the default before the shared kernel);
* ``parallel, static``: the parallel kernel always (``PDR_GYM_KERNEL=parallel``): numba's prange over the blocks of 64
  robots, each thread a fixed share of them (OpenMP's static schedule);
* ``parallel, static, workqueue layer`` and ``auto, workqueue layer``: the same on numba's own threading layer (its
  threads sleep on a condition between parallel regions: no spin);
* ``parallel, dynamic``: an experimental kernel defined here: one prange iteration per thread, each taking the next
  block from a shared atomic counter until none is left, so that a thread that gets less of its core takes fewer
  blocks; its results equal the default kernel's (checked here, bit for bit); with ``OMP_WAIT_POLICY=PASSIVE`` too;
* ``TBB, chunks of c blocks``: numba's TBB threading layer (work stealing) with ``numba.set_parallel_chunksize(c)``;
* ``helper thread, sleeping`` / ``spinning``: no barrier at all (``helper_kernel.py``): the calling thread and one
  helper thread take blocks from an atomic counter, and the caller computes again any block the helper still holds
  when the counter is empty, so a descheduled helper cannot hold the step; the helper sleeps after each step (woken
  by the next) or spins between steps. Checked bit for bit against the default kernel with the helper taking part;
  the row also gives the helper's share of the blocks and the blocks computed again a step.

Each condition's best of a few fresh processes favours the conditions whose speed varies most (a lucky loop of a
helper thread that got its share counts, its unlucky ones do not). ``--paired ROUNDS`` measures side by side in one
process instead: one thread (``PDR_GYM_KERNEL=serial``), the shared kernel, auto, parallel static and the two helper
threads, each a
0.5 s slot a round (the order rotating), with ``--busy`` processes spinning, and reports each condition's per-round
ratio to one thread: the median and the interquartile mean with a 95 % bootstrap interval
(:func:`pdr_gym.agents.stats.interval_estimate`).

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
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))  # helper_kernel.py, the helper-thread conditions' kernel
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
shared = None
if mode.startswith("helper"):
    sys.path.insert(0, sys.argv[3])
    import helper_kernel

    spin = mode == "helper-spin"
    default_parallel = servo._servo_parallel

    def fixed_info(v):  # a spinning helper keeps its arrays: the step's info block is one array every step
        block = v.core.new_info_block()
        v.core.new_info_block = lambda: block

    # the same results as the default kernel, bit for bit, with the helper taking part
    outs, helped = [], 0
    for use in (False, True):
        kern = helper_kernel.SharedKernel(spin=spin) if use else None
        servo._servo_parallel = kern if use else default_parallel
        v = gym.make_vec("PDR-Track-v0", num_envs=1024, trajectory="random")
        if spin:
            fixed_info(v)
        v.reset(seed=1)
        rng = np.random.default_rng(1)
        got = []
        for _ in range(40):
            o, r, te, tr, info = v.step(rng.uniform(-1, 1, (1024, 3)))
            got += [o.copy(), r, np.concatenate([info[key] for key in ("tracking_error", "applied_force", "sq_error_sum")], axis=1)]
        outs.append(np.concatenate([g.ravel() for g in got]))
        if use:
            helped = kern.helped
            kern.close()
    assert np.array_equal(outs[0], outs[1]), "the shared kernel changed the results"
    assert helped > 0, "the helper took no block in the check"
    shared = helper_kernel.SharedKernel(spin=spin)
    servo._servo_parallel = shared
n, k = 4096, 60
v = gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random")
if shared is not None and shared.spin:
    fixed_info(v)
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
extra = {}
if shared is not None:
    mine = int(shared.ctl[helper_kernel.MINE])
    extra = {"helper_share": shared.helped / max(1, shared.helped + mine),
             "redone_per_step": float(shared.ctl[helper_kernel.REDONE]) / max(1, shared.epoch)}
try:
    layer = numba.threading_layer()
except ValueError:  # no parallel kernel ran: the shared kernel's threads are its own
    layer = "none"
kern = v.core.kernel
if hasattr(kern, "counts") and kern.workers:  # the shared kernel: its workers' share, blocks computed again a step
    c = kern.counts()
    extra = {"helper_share": c["workers"] / max(1, c["workers"] + c["caller"]),
             "redone_per_step": c["redone"] / max(1, kern.epoch)}
print(json.dumps({"steps_per_s": best, "layer": layer, "threads": numba.get_num_threads(), **extra}))
"""

#: label -> (environment, snippet mode, chunk size)
CONDITIONS: dict[str, tuple[dict[str, str], str, int]] = {
    "one thread": ({"NUMBA_NUM_THREADS": "1", "NUMBA_THREADING_LAYER": "omp"}, "default", 0),
    "shared (the default)": ({"NUMBA_THREADING_LAYER": "omp"}, "default", 0),
    "auto": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "auto"}, "default", 0),
    "parallel, static": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "parallel"}, "default", 0),
    "parallel, static, workqueue layer": ({"NUMBA_THREADING_LAYER": "workqueue", "PDR_GYM_KERNEL": "parallel"},
                                          "default", 0),
    "auto, workqueue layer": ({"NUMBA_THREADING_LAYER": "workqueue", "PDR_GYM_KERNEL": "auto"}, "default", 0),
    "parallel, dynamic": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "parallel"}, "dynamic", 0),
    "parallel, dynamic, passive wait": ({"NUMBA_THREADING_LAYER": "omp", "PDR_GYM_KERNEL": "parallel",
                                         "OMP_WAIT_POLICY": "PASSIVE"}, "dynamic", 0),
    "helper thread, sleeping": ({"PDR_GYM_KERNEL": "parallel"}, "helper", 0),
    "helper thread, spinning": ({"PDR_GYM_KERNEL": "parallel"}, "helper-spin", 0),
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
        out = subprocess.run([sys.executable, "-W", "ignore", "-c", _SNIPPET, mode, str(chunk), HERE], env=env,
                             capture_output=True, text=True, check=True)
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def paired(rounds: int, busy: int, integrator: str, slot: float = 0.5) -> list[dict[str, Any]]:
    """The conditions side by side in this process (module docstring): one row each, per-round ratios to one thread."""
    import itertools
    import warnings

    import gymnasium as gym
    import numpy as np

    import pdr_gym  # noqa: F401  (registers the envs)
    from pdr_gym import servo
    from pdr_gym.agents.stats import interval_estimate

    sys.path.insert(0, HERE)
    import helper_kernel

    n = 4096
    kw = {"num_envs": n, "trajectory": "random", "integrator": integrator}
    envs: dict[str, Any] = {}
    shared: dict[str, Any] = {}
    default_parallel = servo._servo_parallel
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            for label, policy, spin in (("one thread", "serial", None), ("shared (the default)", "shared", None),
                                        ("auto", "auto", None),
                                        ("parallel, static", "parallel", None),
                                        ("helper thread, sleeping", "parallel", False),
                                        ("helper thread, spinning", "parallel", True)):
                os.environ["PDR_GYM_KERNEL"] = policy
                if spin is not None:
                    shared[label] = servo._servo_parallel = helper_kernel.SharedKernel(spin=spin)
                v = gym.make_vec("PDR-Track-v0", **kw)
                servo._servo_parallel = default_parallel
                if spin:  # a spinning helper keeps its arrays: the step's info block is one array every step
                    block = v.core.new_info_block()
                    v.core.new_info_block = lambda block=block: block
                envs[label] = v
        finally:
            os.environ.pop("PDR_GYM_KERNEL", None)
            servo._servo_parallel = default_parallel
        a = np.random.default_rng(0).uniform(-1, 1, (n, 3))
        for v in envs.values():
            v.reset(seed=0)
            for _ in range(3):
                v.step(a)
        labels = list(envs)
        orders = list(itertools.permutations(range(len(labels))))
        rates: dict[str, list[float]] = {k: [] for k in labels}
        step_s: dict[str, list[float]] = {k: [] for k in labels}  # every step's wall time (the stalls' profile)
        spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(busy)]
        try:
            if spinners:
                time.sleep(0.3)
            for r in range(rounds):
                for i in orders[r % len(orders)]:
                    v = envs[labels[i]]
                    t0 = time.perf_counter()
                    steps = 0
                    t1 = t0
                    while True:
                        v.step(a)
                        steps += 1
                        t2 = time.perf_counter()
                        step_s[labels[i]].append(t2 - t1)
                        t1 = t2
                        if t2 - t0 > slot:
                            break
                    rates[labels[i]].append(n * steps / (time.perf_counter() - t0))
        finally:
            for p in spinners:
                p.kill()
                p.wait()
    ref = np.asarray(rates["one thread"])
    rows = []
    for label in labels:
        ratio = np.asarray(rates[label]) / ref
        est = interval_estimate(ratio, "iqm", reps=2000, seed=0)
        row: dict[str, Any] = {"schedule": label, "busy": busy, "integrator": integrator, "rounds": rounds,
                               "median_steps_per_s": float(np.median(rates[label])), "round_ratios": ratio.tolist(),
                               "median_ratio": float(np.median(ratio)), "iqm_ratio": float(est.point),
                               "ci95": [float(est.low), float(est.high)],
                               "step_ms_p10_p50_p90": [float(q) for q in np.percentile(step_s[label], [10, 50, 90])
                                                       * 1e3]}
        kern = envs[label].core.kernel
        if hasattr(kern, "counts") and kern.workers:  # the shipped shared kernel
            c = kern.counts()
            row["helper_share"] = c["workers"] / max(1, c["workers"] + c["caller"])
            row["redone_per_step"] = c["redone"] / max(1, kern.epoch)
        if label in shared:
            k = shared[label]
            row["helper_share"] = k.helped / max(1, k.helped + int(k.ctl[helper_kernel.MINE]))
            row["redone_per_step"] = float(k.ctl[helper_kernel.REDONE]) / max(1, k.epoch)
            k.close()
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--busy", type=int, default=1, help="busy-loop processes beside each measurement (default 1)")
    ap.add_argument("--repeats", type=int, default=3, help="rounds of all conditions, best of each kept (default 3)")
    ap.add_argument("--tbb-lib", default=None, help="a folder with libtbb.so.12: add the TBB rows")
    ap.add_argument("--only", nargs="+", default=None, metavar="WORD",
                    help="only the conditions whose label holds one of these words ('one thread' always runs)")
    ap.add_argument("--paired", type=int, default=0, metavar="ROUNDS",
                    help="measure side by side in one process instead, this many rounds (module docstring)")
    ap.add_argument("--integrator", default="rk4", choices=("rk4", "const_accel"),
                    help="the env's integrator in --paired (default rk4, the default's)")
    ap.add_argument("-o", "--output", default=None, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    if args.paired:
        rows = paired(args.paired, args.busy, args.integrator)
        print(f"N = 4096, {args.integrator}, {args.busy} busy core(s), side by side in one process, {args.paired} "
              f"rounds of 0.5 s slots")
        print(f"{'schedule':26s} {'median agent steps/s':>21s} {'/ one thread: median':>21s}  IQM [95 % CI]  "
              f"step ms p10 / p50 / p90")
        for r in rows:
            shared = (f"; helper took {r['helper_share']:.0%} of the blocks, {r['redone_per_step']:.2f} computed again "
                      f"a step" if "helper_share" in r else "")
            print(f"{r['schedule']:26s} {r['median_steps_per_s']:21,.0f} {r['median_ratio']:21.3f}  "
                  f"{r['iqm_ratio']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]  "
                  + " / ".join(f"{q:.2f}" for q in r["step_ms_p10_p50_p90"]) + shared)
        if args.output:
            with open(args.output, "w") as f:
                json.dump(rows, f, indent=1)
        return 0
    conds = dict(CONDITIONS, **(TBB_CONDITIONS if args.tbb_lib else {}))
    if args.only:
        conds = {k: c for k, c in conds.items() if k == "one thread" or any(w in k for w in args.only)}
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
        shared = (f"; helper took {r['helper_share']:.0%} of the blocks, {r['redone_per_step']:.2f} computed again a "
                  f"step" if "helper_share" in r else "")
        print(f"{label:34s} {r['steps_per_s']:14,.0f} {r['steps_per_s'] / ref:14.2f}  {r['layer']}, {r['threads']}"
              f"{shared}")
    if args.output:
        with open(args.output, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
