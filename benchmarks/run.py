"""pdr-gym speed benchmarks: one entry point, one table, ratios against references measured in the same run.

    python benchmarks/run.py            # full (about a minute)
    python benchmarks/run.py --quick    # smaller loops
    python benchmarks/run.py --json out.json --plot ns_per_step.png
    python benchmarks/run.py --all                  # and the busy-core and cold-start rows (#17)
    python benchmarks/run.py --quick --no-core --contention --cold-start   # only those

Rows:

* ``single``: ``gym.make("PDR-Track-v0")`` and ``gym.make("PDR-Track-v1")`` (fuzzy baseline, RK4; 10 plant steps
  per agent step in v0, 2 in v1) stepped with random actions, ``env.step`` only, against
  ``gym.make("Pendulum-v1")`` timed the same way in the same run.
* ``vector N``: ``gym.make_vec("PDR-Track-v0", num_envs=N)`` agent steps per second (and one row of
  ``PDR-Track-v1`` at N = 4096: 2 plant steps per agent step, not v0's 10),
  ns per env step, and peak memory of a fresh process at that N. "Steady state"
  adds the autoreset of each robot (a new random trajectory, timed) amortised
  over its episode (500 agent steps), as in training.
* ``fuzzy``: the exact batched evaluator against scikit-fuzzy (``bench_fuzzy.py``).
* ``dynamics``: one RK4 plant step per robot, the compiled block (one robot, and a
  full block of ``servo.BLOCK`` robots) against the numpy reference.
* ``envpool`` (on unless ``--no-envpool``): the vector env against EnvPool's C++
  ``Pendulum-v1`` at the same N (``--envpool-n``, default 4096), ``num_threads`` = the
  threads numba gives the vector env, the two alternating in the same run; "skipped"
  with the reason when envpool does not import (``pip install -e '.[bench]'``).
* ``contention`` (``--contention``): the vector env at N = 4096 (``--contention-n``),
  default settings, while ``--busy`` processes (default 1) spin ``while True: pass``,
  against the same under the same load with ``NUMBA_NUM_THREADS=1``, each a fresh
  process; the ratio "busy default / busy 1 thread" (the goal of #17: never below 1.0),
  and the same pair without the extra load (unless ``--no-contention-idle``). Then the same
  pair side by side in one process under the same load (``--contention-rounds`` rounds of
  ``--loop-time`` s each, the order alternating): the fresh processes run minutes apart on a
  machine whose speed drifts, the side-by-side pair shares the drift.
* ``cold start`` (``--cold-start``): a fresh process's ``import pdr_gym``, ``gym.make``
  (and ``gym.make_vec(num_envs=1024, vectorization_mode="vector_entry_point")``,
  ``--cold-start-n``), ``reset`` and first step, with an empty numba cache
  (``NUMBA_CACHE_DIR`` a new temporary directory) and warm (the same directory again):
  seconds per phase, the numba functions compiled, the slowest imports (goal: <= 3 s cold).
  The kernels the package ships compiled (``pdr_gym.kernel_cache``: an installed wheel, or a
  checkout after ``python -m pdr_gym.envs.precompile``) serve the empty-cache start; a third row
  has them switched off, which is what the start costs where the CPU runs none of their targets.

``--all`` turns on every optional part; ``--no-core`` leaves out the rows above the
optional ones (single, vector, dynamics, fuzzy). The rows of the optional parts are in
``benchmarks/bench_system.py``.

Timings are the best of a few repeats (``time.perf_counter``). Report the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

try:
    import pdr_gym  # noqa: F401
except ImportError:  # a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import gymnasium as gym

import pdr_gym  # noqa: F401,E402
from pdr_gym.envs.core import clear_trajectory_cache  # noqa: E402

HERE = Path(__file__).resolve().parent


def _best(fn: Any, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


SINGLE_ENVS = ("PDR-Track-v0", "PDR-Track-v1")


def bench_single(steps: int, repeats: int = 5, env_ids: tuple[str, ...] = SINGLE_ENVS) -> list[dict[str, Any]]:
    """Steps per second of each of ``env_ids`` and of Pendulum-v1, random actions, env.step only.

    The loops alternate ``repeats`` times and each keeps its best, so that a noisy machine slows all
    alike. One row per env id, each with its ratio to Pendulum-v1 of the same run. An agent step of v0
    is 10 plant steps (100 Hz), of v1 2 (500 Hz): both are rows, neither stands for the other.
    """
    import warnings

    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # gym.make's note that v0 is not the newest
        envs = {k: gym.make(k) for k in env_ids}
    envs["Pendulum-v1"] = gym.make("Pendulum-v1")
    acts = {k: rng.uniform(-1, 1, (steps, 3)).astype(np.float32) for k in env_ids}
    acts["Pendulum-v1"] = rng.uniform(-2, 2, (steps, 1)).astype(np.float32)
    for k, env in envs.items():
        env.reset(seed=0)
        env.step(acts[k][0])  # warm-up / JIT

    def loop(env: Any, actions: np.ndarray) -> float:
        t0 = time.perf_counter()
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        return time.perf_counter() - t0

    best = {k: float("inf") for k in envs}
    for _ in range(repeats):
        for k, env in envs.items():
            best[k] = min(best[k], loop(env, acts[k]))
    for env in envs.values():
        env.close()
    pend = steps / best["Pendulum-v1"]
    rows = []
    for k in env_ids:
        rate = steps / best[k]
        rows.append({"name": f"single env {k}", "env_id": k, "steps_per_s": rate, "ns_per_env_step": 1e9 / rate,
                     "reference": "Pendulum-v1", "reference_steps_per_s": pend, "ratio": rate / pend})
    return rows


_MEM_SNIPPET = """
import resource, sys, numpy as np, gymnasium as gym, pdr_gym
n = int(sys.argv[1])
v = gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random")
v.reset(seed=0)
a = np.zeros((n, 3))
for _ in range(3):
    v.step(a)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
"""


def peak_memory(n: int) -> float:
    """Peak resident memory (bytes) of a fresh process holding and stepping a vector env of n robots."""
    out = subprocess.run([sys.executable, "-c", _MEM_SNIPPET, str(n)], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def bench_vector(ns: list[int], min_env_steps: int, memory: bool, env_id: str = "PDR-Track-v0",
                 **env_kwargs: Any) -> list[dict[str, Any]]:
    """Agent steps/s of ``env_id``'s native vector env at each N (v0's default rows carry the peak memory too);
    ``env_kwargs`` are options of the env (a row of their own, named by them)."""
    rows = []
    memory = memory and env_id == "PDR-Track-v0" and not env_kwargs
    base_mem = peak_memory(1) if memory else float("nan")
    for n in ns:
        v = gym.make_vec(env_id, num_envs=n, trajectory="random", **env_kwargs)
        v.reset(seed=0)
        a = np.random.default_rng(0).uniform(-1, 1, (n, 3))
        v.step(a)
        k = max(5, min_env_steps // n)

        def loop() -> None:
            for _ in range(k):
                v.step(a)

        t = _best(loop)
        rate = n * k / t
        # an episode's autoreset (new random trajectory), amortised over the episode's agent steps
        core = v.unwrapped.core if hasattr(v, "unwrapped") else v.core
        m = min(n, 256)
        rngs = [np.random.default_rng(i) for i in range(n)]
        def reset() -> None:
            clear_trajectory_cache()  # every reset draws a new trajectory, as in training
            core.reset_envs(np.arange(m), rngs, None)  # noqa: B023

        t_reset = _best(reset) / m
        ep = float(core.max_steps[0])
        steady = 1.0 / (1.0 / rate + t_reset / ep)
        name = f"vector N={n}" if env_id == "PDR-Track-v0" else f"vector {env_id} N={n}"
        if env_kwargs:
            name += ", " + ", ".join(f"{k_}={v_}" for k_, v_ in env_kwargs.items())
        rows.append({"name": name, "env_id": env_id, "env_kwargs": dict(env_kwargs), "n": n, "steps_per_s": rate, "ns_per_env_step": 1e9 / rate,
                     "reset_us": t_reset * 1e6, "episode_steps": ep, "steady_steps_per_s": steady,
                     "peak_memory_bytes": peak_memory(n) if memory else float("nan"),
                     "baseline_memory_bytes": base_mem})
        v.close()
    return rows


def bench_dynamics(steps: int) -> list[dict[str, Any]]:
    """One RK4 plant step per robot: numpy reference (rk4_step) vs the compiled block, N = 1 and a full block."""
    import numba

    from pdr_gym import RobotParams, servo
    from pdr_gym.dynamics import rk4_step

    p = RobotParams()
    d, v, q = np.full(3, -0.1), np.array([0.1, -0.2, 0.05]), np.full(3, 8.0)

    def ref() -> None:
        x, y = d, v
        for _ in range(steps // 10):
            x, y = rk4_step(x, y, q, 1e-3, p)

    t_ref = _best(ref) / (steps // 10)

    @numba.njit
    def drive(W: np.ndarray, n: int, k: int) -> None:
        for _ in range(k):
            servo._rk4_blk(W, n, 1e-3, False, False)

    rows = []
    for n in (1, servo.BLOCK):
        W = np.zeros(servo.NW * servo.BLOCK)
        for c, val in enumerate(servo.pack_params(p)):
            W[(servo.W_P + c) * servo.BLOCK:(servo.W_P + c) * servo.BLOCK + n] = val
        for k in range(3):
            W[(servo.W_ND + k) * servo.BLOCK:(servo.W_ND + k) * servo.BLOCK + n] = d[k]
            W[(servo.W_NV + k) * servo.BLOCK:(servo.W_NV + k) * servo.BLOCK + n] = v[k]
            W[(servo.W_QC + k) * servo.BLOCK:(servo.W_QC + k) * servo.BLOCK + n] = q[k]
        k = max(10, steps * 10 // n)
        drive(W, n, 1)
        t_fast = _best(lambda: drive(W, n, k)) / (k * n)  # noqa: B023
        rows.append({"name": f"dynamics (1 RK4 step, N={n})", "ns_per_env_step": t_fast * 1e9,
                     "reference": "numpy rk4_step", "reference_ns": t_ref * 1e9, "ratio": t_ref / t_fast})
    return rows


def bench_fuzzy(quick: bool) -> list[dict[str, Any]]:
    sys.path.insert(0, str(HERE))
    import bench_fuzzy

    return bench_fuzzy.run(quick=True if quick else False)


def machine() -> str:
    try:
        load = " (load average %.2f %.2f %.2f)" % os.getloadavg()
    except OSError:  # not available
        load = ""
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}{load}")


def format_table(single: list[dict[str, Any]] | None, vec: list[dict[str, Any]], dyn: list[dict[str, Any]],
                 fz: list[dict[str, Any]], pool: list[dict[str, Any]] | None = None,
                 busy: list[dict[str, Any]] | None = None) -> str:
    lines = ["| benchmark | steps/s | ns per env step | steady state with resets | reference | ratio | peak memory |",
             "|---|---|---|---|---|---|---|"]
    for row in single or []:
        lines.append(f"| {row['name']} | {row['steps_per_s']:,.0f} | {row['ns_per_env_step']:,.0f} | | "
                     f"Pendulum-v1 {row['reference_steps_per_s']:,.0f}/s | {row['ratio']:.2f} | |")
    for r in vec:
        mem = r["peak_memory_bytes"]
        ms = "" if not np.isfinite(mem) else f"{mem / 2**20:,.0f} MiB"
        steady = f"{r['steady_steps_per_s']:,.0f}/s (reset {r['reset_us']:,.0f} us per {r['episode_steps']:.0f} steps)"
        ref = f"{r['reference']} {r['reference_steps_per_s']:,.0f}/s" if "reference" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        lines.append(f"| {r['name']} | {r['steps_per_s']:,.0f} | {r['ns_per_env_step']:,.0f} | {steady} | {ref} | {ratio} | "
                     f"{ms} |")
    for r in dyn:
        lines.append(f"| {r['name']} | | {r['ns_per_env_step']:,.0f} | | numpy {r['reference_ns']:,.0f} ns | "
                     f"{r['ratio']:,.0f} | |")
    for r in fz:
        lines.append(f"| fuzzy evaluator N={r['n_batch']}x3 | | {r['fast_ns_per_error']:,.1f} per error | | "
                     f"scikit-fuzzy {r['skfuzzy_us_per_error']:,.0f} us | {r['ratio']:,.0f} | |")
    for r in (pool or []) + (busy or []):
        if "skipped" in r:
            lines.append(f"| {r['name']} | {r['skipped']} | | | | | |")
            continue
        ref = f"{r['reference']} {r['reference_steps_per_s']:,.0f}/s" if "reference" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        threads = f" ({r['numba_threads']} numba threads, {r['threading_layer']})" if "numba_threads" in r else ""
        lines.append(f"| {r['name']}{threads} | {r['steps_per_s']:,.0f} | {r['ns_per_env_step']:,.0f} | | {ref} | "
                     f"{ratio} | |")
    return "\n".join(lines)


def format_cold_start(rows: list[dict[str, Any]], threads: dict[str, Any] | None = None) -> str:
    """The cold-start table, where the compile time went, the slowest imports; the thread settings."""
    lines: list[str] = []
    if threads is not None:
        lines.append("threads: " + ", ".join(f"{k}={v}" for k, v in threads.items()))
    if not rows:
        return "\n".join(lines)
    lines += ["", "| cold start | numba cache | shipped kernels | wall s (goal 3) | import | make | reset | first step | "
              "compilations | compile s |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ph = r["phases_s"]
        lines.append(f"| {r['what']} | {r['cache']} | {r.get('shipped', 'none')} | {r['wall_s']:.2f} | "
                     f"{ph['import']:.2f} | {ph['make']:.2f} | "
                     f"{ph['reset']:.2f} | {ph['first step']:.2f} | {r['n_compiled']} ({r['n_functions']} functions) | "
                     f"{r['compile_s']:.2f} |")
    for r in rows:
        if not r["cache"].startswith("empty") or not r["n_compiled"]:
            continue
        by = ", ".join(f"{k} {v:.2f} s" for k, v in r["compile_s_by_phase"].items())
        lines.append(f"\ncompiled in the {r['mode']} cold start ({r['cache']} cache), by phase: {by}; outermost: "
                     + ", ".join(f"{c['function'].removeprefix('pdr_gym.')} {c['inclusive_s']:.2f} s"
                                 for c in r["outermost"]))
        lines.append("  slowest (exclusive): " + ", ".join(
            f"{c['function'].removeprefix('pdr_gym.')} {c['exclusive_s']:.2f} s" for c in r["slowest_exclusive"]))
    prof = next((r["import_profile"] for r in rows if "import_profile" in r), None)
    if prof is not None:
        lines.append(f"\nimports of the start (python -X importtime, warm cache): {prof['total_s']:.2f} s; "
                     "top level: " + ", ".join(f"{e['module']} {e['cumulative_s']:.2f}" for e in prof["top_level"]))
        lines.append("  slowest self: " + ", ".join(f"{e['module']} {e['self_s']:.3f}" for e in prof["slowest_self"])
                     + f"; pdr_gym's own modules {prof['pdr_gym_self_s']:.2f} s")
    return "\n".join(lines)


#: The README block ``--readme`` rewrites.
README_MARKERS = ("<!-- speed:begin -->", "<!-- speed:end -->")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-memory", action="store_true", help="skip the per-N peak memory subprocesses")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None, help="PNG of ns per env step against N")
    ap.add_argument("--no-core", action="store_true",
                    help="leave out the single, vector, dynamics and fuzzy rows (only the optional parts asked for)")
    ap.add_argument("--all", action="store_true", help="every optional part: --contention --cold-start (and envpool)")
    ap.add_argument("--no-envpool", action="store_true", help="leave out the EnvPool Pendulum-v1 anchor rows")
    ap.add_argument("--envpool-n", type=int, nargs="+", default=[4096], metavar="N",
                    help="N of the EnvPool anchor rows (default 4096)")
    ap.add_argument("--contention", action="store_true",
                    help="the vector env with busy cores: default threads vs NUMBA_NUM_THREADS=1 (subprocesses)")
    ap.add_argument("--contention-n", type=int, default=4096, help="N of the contention rows (default 4096)")
    ap.add_argument("--busy", type=int, default=1, help="busy-loop processes of the contention rows (default 1)")
    ap.add_argument("--contention-rounds", type=int, default=16,
                    help="rounds of the side-by-side contention row, a quarter of --loop-time each (default 16)")
    ap.add_argument("--no-contention-idle", action="store_true",
                    help="leave out the contention rows' pair without the extra load")
    ap.add_argument("--loop-time", type=float, default=None, metavar="S",
                    help="seconds at most per timed loop of the envpool and contention rows (default 0.5 with "
                         "--quick, else 2; a loaded machine can make a parallel step many times slower)")
    ap.add_argument("--cold-start", action="store_true",
                    help="fresh-process start with an empty and a warm numba cache (a cold one compiles: ~10-30 s)")
    ap.add_argument("--cold-start-n", type=int, default=1024, help="N of the vector cold start (default 1024)")
    ap.add_argument("--readme", default=None, metavar="FILE",
                    help=f"rewrite the block between {README_MARKERS[0]} and {README_MARKERS[1]} in FILE with the tables")
    args = ap.parse_args(argv)
    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    import bench_system

    steps = 200_000 if args.quick else 2_000_000
    ns = [1, 16, 256, 1024, 4096, 16384, 65536]
    single: list[dict[str, Any]] | None = None
    vec, dyn, fz = [], [], []
    if not args.no_core:
        single = bench_single(2000 if args.quick else 10000)
        vec = bench_vector(ns, steps, not args.no_memory)
        vec += bench_vector([4096], steps, False, "PDR-Track-v1")  # 2 plant steps per agent step (500 Hz)
        # the fast path of #17: one force evaluation per plant step (the paper RMSEs within 0.1 % of RK4 at 10 kHz,
        # tests/test_servo.py::test_one_evaluation_integrators_against_rk4_at_10_khz)
        vec += bench_vector([4096], steps, False, integrator="const_accel")
        dyn = bench_dynamics(2000 if args.quick else 10000)
        fz = bench_fuzzy(args.quick)
    loop_s = args.loop_time or (0.5 if args.quick else 2.0)
    pool = [] if args.no_envpool else bench_system.bench_envpool(args.envpool_n, steps, repeats=3 if args.quick else 5,
                                                                 max_s=loop_s)
    anchor = next((r for r in pool if "reference_steps_per_s" in r), None)
    for r in vec:  # the fast path against the EnvPool anchor's Pendulum-v1, same run
        if r["env_kwargs"] and anchor is not None:
            r.update({"reference": anchor["reference"], "reference_steps_per_s": anchor["reference_steps_per_s"],
                      "ratio": r["steps_per_s"] / anchor["reference_steps_per_s"]})
    busy: list[dict[str, Any]] = []
    threads = None
    if args.contention or args.all:
        threads = bench_system.thread_settings()
        busy = bench_system.bench_contention(args.contention_n, steps, repeats=1 if args.quick else 3, busy=args.busy,
                                             idle=not args.no_contention_idle,
                                             max_s=loop_s)
        busy.append(bench_system.bench_contention_paired(args.contention_n, busy=args.busy, slot=loop_s / 4,
                                                         rounds=args.contention_rounds))
    cold: list[dict[str, Any]] = []
    if args.cold_start or args.all:
        cold = bench_system.bench_cold_start(args.cold_start_n, warm_repeats=1 if args.quick else 3)
    command = "python benchmarks/run.py " + " ".join(argv if argv is not None else sys.argv[1:])
    tables = [f"`{command.strip()}` on {machine()}; every ratio is measured in the same run:", "",
              format_table(single, vec, dyn, fz, pool, busy)]
    if threads is not None or cold:
        tables += ["", format_cold_start(cold, threads)]
    print(f"machine: {machine()}")
    print("\n".join(tables[2:]))
    if args.readme:
        from pdr_gym.agents.results import update_readme

        update_readme(args.readme, "\n".join(tables), *README_MARKERS)
    if args.json:
        out: dict[str, Any] = {"machine": machine()}
        if not args.no_core:
            out.update({"single": single, "vector": vec, "dynamics": dyn, "fuzzy": fz})
        if not args.no_envpool:
            out["envpool"] = pool
        if threads is not None:
            out.update({"threads": threads, "contention": busy})
        if cold:
            out["cold_start"] = cold
        Path(args.json).write_text(json.dumps(out, indent=2))
    vec_v0 = [r for r in vec if r["env_id"] == "PDR-Track-v0" and not r["env_kwargs"]]
    if args.plot and vec_v0:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        ax.loglog([r["n"] for r in vec_v0], [r["ns_per_env_step"] for r in vec_v0], "o-", label="stepping")
        ax.loglog([r["n"] for r in vec_v0], [1e9 / r["steady_steps_per_s"] for r in vec_v0], "s--",
                  label="steady state (with autoresets)")
        ax.axhline(1e9 / 1e6, color="gray", ls="--", label="1M agent steps/s")
        ax.set_xlabel("number of robots N")
        ax.set_ylabel("ns per agent step per robot")
        ax.set_title("PDR-Track-v0 native vector env (fuzzy baseline, 10 RK4 plant steps per agent step)")
        ax.title.set_fontsize(8)
        ax.grid(alpha=0.3, which="both")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
