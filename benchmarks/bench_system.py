"""Speed II (#17) rows of ``benchmarks/run.py``: the EnvPool anchor, a busy core, the cold start.

* :func:`bench_envpool`: EnvPool's C++ ``Pendulum-v1`` (``envpool.make_gymnasium``, synchronous,
  ``batch_size = num_envs = N``, ``num_threads`` = the threads numba gives the vector env) against
  ``gym.make_vec("PDR-Track-v0", num_envs=N)`` at the same N, the two loops alternating in the same
  run; the ratio is our agent steps/s over EnvPool's. Without envpool (``pip install -e '.[bench]'``)
  the rows say ``skipped`` and why.
* :func:`bench_contention`: the vector env (N = 4096, default settings) while other processes keep
  cores busy (``python -c "while True: pass"``, started and stopped here), against the same env
  restricted to one thread (``NUMBA_NUM_THREADS=1``) under the same load, each in a fresh process,
  the conditions alternating. The ratio "busy core, default / busy core, 1 thread" is the issue's
  goal (never below 1.0). Optionally the same two without the extra load, as context.
* :func:`bench_cold_start`: wall time of a fresh process doing ``import pdr_gym``, ``gym.make`` (or
  ``gym.make_vec(..., vectorization_mode="vector_entry_point")``), ``reset`` and the first step, with
  an empty numba cache (``NUMBA_CACHE_DIR`` a new temporary directory) and then warm (the same
  directory again), split into phases, with the numba functions compiled (numba's
  ``numba:compile`` events, inclusive and exclusive seconds) and the slowest imports
  (``python -X importtime``).

Every function returns rows as dicts (JSON-ready, like the other benchmark rows); the formatting
lives in ``run.py``. Nothing here asserts a goal.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

try:
    import pdr_gym  # noqa: F401
except ImportError:  # a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from pdr_gym import kernel_cache  # noqa: E402

__all__ = ["ENVPOOL_HINT", "envpool_module", "bench_envpool", "thread_settings", "bench_contention",
           "bench_cold_start", "import_profile"]

ENVPOOL_HINT = "pip install -e '.[bench]'"
ENV_ID = "PDR-Track-v0"


# --------------------------------------------------------------------- EnvPool anchor
def envpool_module() -> tuple[Any, str]:
    """``(envpool, "")`` when it imports, else ``(None, "skipped (pip install -e '.[bench]'): <why>")``."""
    try:
        import envpool
    except Exception as exc:  # not installed (ImportError), or a wheel that does not load here
        why = f"{type(exc).__name__}: {exc}"
        if sys.version_info < (3, 11):
            why += f" (envpool >= 1.0 has wheels for CPython >= 3.11 only; this is {sys.version.split()[0]})"
        return None, f"skipped ({ENVPOOL_HINT}): {why}"
    return envpool, ""


def bench_envpool(ns: list[int], min_env_steps: int, repeats: int = 3, num_threads: int | None = None,
                  max_s: float = 2.0) -> list[dict[str, Any]]:
    """Agent steps/s of the vector env and of EnvPool's C++ Pendulum-v1 at each N, alternating ``repeats`` times.

    ``num_threads`` defaults to ``numba.get_num_threads()``: the threads the vector env's parallel kernel
    (N > ``servo.SERIAL_MAX``) runs on. Actions are random and fixed; each loop (``max(5, min_env_steps //
    N)`` steps, cut short after ``max_s`` seconds: on a loaded machine a parallel step can be many times
    slower) keeps its best rate.
    """
    import gymnasium as gym
    import numba

    envpool, skip = envpool_module()
    if envpool is None:
        return [{"name": f"EnvPool anchor N={n}", "n": n, "skipped": skip} for n in ns]
    threads = int(num_threads or numba.get_num_threads())
    rng = np.random.default_rng(0)
    rows = []
    for n in ns:
        ours = gym.make_vec(ENV_ID, num_envs=n, trajectory="random")
        ours.reset(seed=0)
        pool = envpool.make_gymnasium("Pendulum-v1", num_envs=n, batch_size=n, num_threads=threads, seed=0)
        pool.reset()
        a_ours = rng.uniform(-1, 1, (n, 3))
        a_pool = rng.uniform(-2, 2, (n, 1)).astype(np.float32)
        ours.step(a_ours)
        pool.step(a_pool)  # warm-up
        k = max(5, min_env_steps // n)

        def loop(env: Any, a: np.ndarray) -> float:
            t0 = time.perf_counter()
            for i in range(k):  # noqa: B023
                env.step(a)
                if time.perf_counter() - t0 > max_s:
                    break
            return n * (i + 1) / (time.perf_counter() - t0)  # noqa: B023

        rate = ref = 0.0
        for _ in range(repeats):
            rate = max(rate, loop(ours, a_ours))
            ref = max(ref, loop(pool, a_pool))
        ours.close()
        pool.close()
        rows.append({"name": f"EnvPool anchor N={n}", "n": n, "steps_per_s": rate, "ns_per_env_step": 1e9 / rate,
                     "reference": f"EnvPool {envpool.__version__} Pendulum-v1 (C++, num_threads={threads})",
                     "reference_steps_per_s": ref, "ratio": rate / ref, "num_threads": threads,
                     "envpool_version": str(envpool.__version__)})
    return rows


# --------------------------------------------------------------------- a busy core
def thread_settings() -> dict[str, Any]:
    """How the vector env gets its threads in this process: numba's defaults (pdr_gym sets none)."""
    import numba

    from pdr_gym import servo

    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = os.cpu_count() or 1
    return {"os_cpu_count": os.cpu_count(), "cpus_in_affinity": affinity,
            "NUMBA_NUM_THREADS_env": os.environ.get("NUMBA_NUM_THREADS"),
            "numba_config_num_threads": int(numba.config.NUMBA_NUM_THREADS),
            "numba_get_num_threads": int(numba.get_num_threads()),
            "NUMBA_THREADING_LAYER": str(numba.config.THREADING_LAYER),
            "serial_max": int(servo.SERIAL_MAX), "block": int(servo.BLOCK),
            "kernels": kernel_cache.shipped_state()}  # "shipped <target>", or why not (stale sources, none, off)


_RATE_SNIPPET = """
import json, sys, time
import numpy as np, gymnasium as gym, numba, pdr_gym
n, k, repeats = (int(x) for x in sys.argv[1:4])
max_s = float(sys.argv[4])
v = gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random")
v.reset(seed=0)
a = np.random.default_rng(0).uniform(-1, 1, (n, 3))
v.step(a)
best = 0.0
calls, seconds = 1, 0.0
for _ in range(repeats):  # k steps, or fewer when they take longer than max_s (an oversubscribed machine)
    t0 = time.perf_counter()
    for i in range(k):
        v.step(a)
        if time.perf_counter() - t0 > max_s:
            break
    dt = time.perf_counter() - t0
    calls, seconds = calls + i + 1, seconds + dt
    best = max(best, n * (i + 1) / dt)
try:
    layer = numba.threading_layer()
except ValueError:  # no parallel kernel ran (N <= servo.SERIAL_MAX)
    layer = "none (no parallel kernel ran: a serial or the shared kernel)"
kernel = v.core.kernel  # the shared kernel, a ChosenKernel (how often it probed the other kernel, switched, what it runs)
chooser = {"probes": getattr(kernel, "probes", None), "switches": getattr(kernel, "switches", None),
           "reverts": getattr(kernel, "reverts", None), "kernel": type(kernel).__name__,
           "running": ("serial", "parallel")[kernel.current] if hasattr(kernel, "current") else type(kernel).__name__}
print(json.dumps({"steps_per_s": best, "numba_threads": numba.get_num_threads(), "threading_layer": layer,
                  "calls": calls, "seconds": seconds, **chooser}))
"""

BUSY_LOOP = "while True: pass"


@contextlib.contextmanager
def busy_cores(count: int) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``count`` processes spinning ``while True: pass`` for the duration of the block (killed after it)."""
    procs = [subprocess.Popen([sys.executable, "-c", BUSY_LOOP]) for _ in range(count)]
    try:
        if procs:
            time.sleep(0.3)  # let them start spinning
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def _rate_in_subprocess(n: int, k: int, repeats: int, threads: int | None, max_s: float) -> dict[str, Any]:
    env = dict(os.environ)
    env.pop("NUMBA_NUM_THREADS", None)
    if threads is not None:
        env["NUMBA_NUM_THREADS"] = str(threads)
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", _RATE_SNIPPET, str(n), str(k), str(repeats), str(max_s)],
                         capture_output=True, text=True, env=env, check=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


_PAIRED_SNIPPET = """
import itertools, json, os, sys, time
import numpy as np, gymnasium as gym, numba, pdr_gym
n, rounds = int(sys.argv[1]), int(sys.argv[2])
slot = float(sys.argv[3])
policies = sys.argv[4].split(",")  # default (the default kernel), serial (the same env on one thread), [serial: the null]
envs = []
for policy in policies:
    if policy == "default":
        os.environ.pop("PDR_GYM_KERNEL", None)
    else:
        os.environ["PDR_GYM_KERNEL"] = policy
    v = gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random")
    v.reset(seed=0)
    envs.append(v)
os.environ.pop("PDR_GYM_KERNEL", None)
a = np.random.default_rng(0).uniform(-1, 1, (n, 3))
for v in envs:
    v.step(a)
print("ready", flush=True)
sys.stdin.readline()  # the parent has started the busy processes
m = len(envs)
orders = list(itertools.permutations(range(m)))  # two envs: ABBA; three: every order in turn (drift cancels)
steps, seconds = [0] * m, [0.0] * m
ratios, null_ratios = [], []
for r in range(rounds):  # slots of `slot` s, each env in turn
    rate = [0.0] * m
    for k in orders[r % len(orders)]:
        t0 = time.perf_counter()
        i = 0
        while True:
            envs[k].step(a)
            i += 1
            if time.perf_counter() - t0 > slot:
                break
        dt = time.perf_counter() - t0
        steps[k] += n * i
        seconds[k] += dt
        rate[k] = n * i / dt
    ratios.append(rate[0] / rate[1])
    if m == 3:
        null_ratios.append(rate[2] / rate[1])
kernel = envs[0].core.kernel
try:
    layer = numba.threading_layer()
except ValueError:  # no parallel kernel ran (the shared kernel's threads are its own)
    layer = "none (no parallel kernel ran)"
print(json.dumps({"rates": [steps[k] / seconds[k] for k in range(m)], "ratios": ratios, "null_ratios": null_ratios,
                  "numba_threads": numba.get_num_threads(), "threading_layer": layer, "kernel": type(kernel).__name__,
                  "running": ("serial", "parallel")[kernel.current] if hasattr(kernel, "current") else None,
                  "probes": getattr(kernel, "probes", None), "switches": getattr(kernel, "switches", None),
                  "reverts": getattr(kernel, "reverts", None),
                  "blocks": kernel.counts() if hasattr(kernel, "counts") else None, "seconds": seconds[0]}))
"""


def bench_contention_paired(n: int, busy: int = 1, rounds: int = 10, slot: float = 0.5,
                            null: bool = False) -> dict[str, Any]:
    """The default env against the same env on one thread, side by side in one process, with ``busy`` busy cores.

    One fresh process (default threads) makes both (``PDR_GYM_KERNEL`` unset, the default kernel, and ``serial``: the
    one-thread build the chooser runs, which is also what ``NUMBA_NUM_THREADS=1`` runs) and steps them in turn, ``rounds``
    rounds of a ``slot``-second loop each, the order alternating. Each side's rate is its steps over its seconds;
    the ratio is theirs. Side by side, a drift of the machine's speed (a factor of 2 within minutes here) hits both
    alike, which the separate processes of :func:`bench_contention` cannot promise.

    ``null``: a third env, a second one on one thread (``serial``), stepped in the same rounds (the three in every
    order in turn): its rate over the first one-thread env's each round (``null_round_ratios``) is the ratio of two
    identical envs, what this measurement gives at parity (its spread and its bias: slots, order, placement).
    """
    from pdr_gym import servo

    if n <= servo.SERIAL_MAX:
        raise ValueError(f"bench_contention_paired: n must exceed servo.SERIAL_MAX = {servo.SERIAL_MAX} (a batch whose "
                         f"kernel chooses its threads), got {n}")
    env = dict(os.environ)
    env.pop("NUMBA_NUM_THREADS", None)
    env.pop("PDR_GYM_KERNEL", None)
    policies = "default,serial,serial" if null else "default,serial"
    proc = subprocess.Popen([sys.executable, "-W", "ignore", "-c", _PAIRED_SNIPPET, str(n), str(rounds), str(slot),
                             policies], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdin is not None and proc.stdout is not None
    try:
        line = proc.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"bench_contention_paired: the measuring process did not start: {line!r}")
        with busy_cores(busy):
            proc.stdin.write("go\n")
            proc.stdin.flush()
            out = proc.stdout.read()
    finally:
        proc.stdin.close()
        if proc.wait() != 0:
            raise RuntimeError(f"bench_contention_paired: the measuring process failed (exit {proc.returncode})")
    r = json.loads(out.strip().splitlines()[-1])
    auto, one = r["rates"][:2]
    row = {"name": f"contention N={n}, side by side: {busy} busy core(s), default threads", "n": n,
           "busy_processes": busy, "numba_threads": r["numba_threads"], "threading_layer": r["threading_layer"],
           "steps_per_s": auto, "ns_per_env_step": 1e9 / auto, "reference": "1 thread in the same process",
           "reference_steps_per_s": one, "ratio": auto / one, "goal": ">= 1.0", "rounds": rounds, "slot_s": slot,
           "round_ratios": r["ratios"],
           "kernel": r["kernel"],
           "chooser": {key: r[key] for key in ("running", "probes", "switches", "reverts", "blocks", "seconds")}}
    if null:
        row.update({"null_steps_per_s": r["rates"][2], "null_ratio": r["rates"][2] / one,
                    "null_round_ratios": r["null_ratios"]})
    return row


def bench_contention(n: int, min_env_steps: int, repeats: int = 2, busy: int = 1, idle: bool = True,
                     max_s: float = 2.0) -> list[dict[str, Any]]:
    """The vector env at N robots, default threads vs one thread, with ``busy`` cores kept busy.

    Each measurement is a fresh process (best of 3 loops of ``max(5, min_env_steps // n)`` steps, a loop
    cut short after ``max_s`` seconds: with a busy core a step can be many times slower); the
    conditions alternate ``repeats`` times and each keeps its best. The first row carries the ratio
    "busy, default / busy, 1 thread". ``idle`` adds the two without the extra busy processes.
    """
    k = max(5, min_env_steps // n)
    conds: list[tuple[str, int, int | None]] = [(f"{busy} busy core(s), default threads", busy, None),
                                                (f"{busy} busy core(s), 1 thread", busy, 1)]
    if idle:
        conds += [("no extra load, default threads", 0, None), ("no extra load, 1 thread", 0, 1)]
    best: dict[str, dict[str, Any]] = {}
    for _ in range(repeats):
        for label, nbusy, threads in conds:
            with busy_cores(nbusy):
                r = _rate_in_subprocess(n, k, 3, threads, max_s)
            if label not in best or r["steps_per_s"] > best[label]["steps_per_s"]:
                best[label] = r
    rows = []
    for label, nbusy, threads in conds:
        r = best[label]
        rows.append({"name": f"contention N={n}: {label}", "n": n, "busy_processes": nbusy,
                     "numba_num_threads_env": threads, "numba_threads": r["numba_threads"],
                     "threading_layer": r["threading_layer"], "steps_per_s": r["steps_per_s"],
                     "chooser": {key: r.get(key) for key in ("kernel", "running", "probes", "switches", "reverts",
                                                             "calls", "seconds")},
                     "ns_per_env_step": 1e9 / r["steps_per_s"]})
    ref = rows[1]["steps_per_s"]
    rows[0].update({"reference": f"1 thread, {busy} busy core(s)", "reference_steps_per_s": ref,
                    "ratio": rows[0]["steps_per_s"] / ref, "goal": ">= 1.0"})
    if idle:
        rows[2].update({"reference": "1 thread, no extra load", "reference_steps_per_s": rows[3]["steps_per_s"],
                        "ratio": rows[2]["steps_per_s"] / rows[3]["steps_per_s"]})
    return rows


# --------------------------------------------------------------------- cold start
_COLD_SNIPPET = r"""
import time
T0 = time.perf_counter()
import json, sys
from numba.core import event

mode, n = sys.argv[1], int(sys.argv[2])
phase = "import"
compiled, stack = [], []

class Compiles(event.Listener):
    # numba:compile events nest (a callee compiles inside its caller's typing): inclusive and exclusive seconds
    def on_start(self, ev):
        data = ev.data if isinstance(ev.data, dict) else {}
        f = getattr(data.get("dispatcher"), "py_func", None)
        name = f"{getattr(f, '__module__', '?')}.{getattr(f, '__qualname__', '?')}"
        stack.append([name, time.perf_counter(), 0.0, str(data.get("args", ""))[:200]])

    def on_end(self, ev):
        name, t0, inner, args = stack.pop()
        dt = time.perf_counter() - t0
        if stack:
            stack[-1][2] += dt
        compiled.append({"function": name, "args": args, "inclusive_s": dt, "exclusive_s": dt - inner, "phase": phase,
                         "nested": bool(stack)})

event.register("numba:compile", Compiles())
import numpy as np
import gymnasium as gym
import pdr_gym
marks = {"import": time.perf_counter() - T0}
t = time.perf_counter()
phase = "make"
if mode == "single":
    env = gym.make("PDR-Track-v0")
else:
    env = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point")
marks["make"] = time.perf_counter() - t
t = time.perf_counter()
phase = "reset"
env.reset(seed=0)
marks["reset"] = time.perf_counter() - t
t = time.perf_counter()
phase = "first step"
env.step(np.zeros(env.action_space.shape, dtype=np.float32))
marks["first step"] = time.perf_counter() - t
marks["total in process"] = time.perf_counter() - T0
from pdr_gym import kernel_cache
shipped = [t.name for t, _ in kernel_cache.shipped_targets()][:1]
print(json.dumps({"phases_s": marks, "compiled": compiled, "shipped": shipped[0] if shipped else "none"}))
"""


def _cold_run(mode: str, n: int, cache_dir: str, shipped: bool = True) -> dict[str, Any]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    if not shipped:
        env[kernel_cache.DISABLE_ENV] = "0"
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", _COLD_SNIPPET, mode, str(n)],
                         capture_output=True, text=True, env=env, check=True)
    wall = time.perf_counter() - t0
    res = dict(json.loads(out.stdout.strip().splitlines()[-1]))
    res["wall_s"] = wall
    return res


def import_profile(mode: str = "single", n: int = 1, cache_dir: str | None = None, top: int = 10) -> dict[str, Any]:
    """The cold-start snippet under ``python -X importtime``: every import of the start (``import pdr_gym`` is
    cheap: the env modules, numba and scipy load in ``gym.make``, from the entry point), the slowest top-level
    imports (cumulative s) and the slowest modules (self s). Run it on a warm ``cache_dir`` (it times imports,
    not compilation)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-X", "importtime", "-W", "ignore", "-c", _COLD_SNIPPET, mode, str(n)],
                         capture_output=True, text=True, env=env, check=True)
    entries = []
    for line in out.stderr.splitlines():
        if not line.startswith("import time:") or "cumulative" in line:
            continue
        parts = line.split(":", 1)[1].split("|")
        if len(parts) != 3:
            continue
        self_us, cum_us, name = parts
        depth = (len(name) - len(name.lstrip(" ")) - 1) // 2  # "| mod" at the top, two more spaces a level
        entries.append({"module": name.strip(), "self_s": int(self_us) / 1e6, "cumulative_s": int(cum_us) / 1e6,
                        "depth": depth})
    roots = [e for e in entries if e["depth"] == 0]
    pkg = [e for e in entries if e["module"].startswith("pdr_gym")]
    return {"total_s": sum(e["cumulative_s"] for e in roots),
            "top_level": sorted(roots, key=lambda e: -e["cumulative_s"])[:top],
            "slowest_self": sorted(entries, key=lambda e: -e["self_s"])[:top],
            "pdr_gym_self_s": sum(e["self_s"] for e in pkg)}


def _summarise_compiles(compiled: list[dict[str, Any]], top: int) -> dict[str, Any]:
    by_phase: dict[str, float] = {}
    for c in compiled:
        if not c["nested"]:
            by_phase[c["phase"]] = by_phase.get(c["phase"], 0.0) + c["inclusive_s"]
    return {"n_compiled": len(compiled), "n_functions": len({c["function"] for c in compiled}),
            "compile_s": sum(c["exclusive_s"] for c in compiled),
            "compile_s_by_phase": by_phase,
            "slowest_exclusive": sorted(compiled, key=lambda c: -c["exclusive_s"])[:top],
            "outermost": [c for c in compiled if not c["nested"]]}


def bench_cold_start(n_vector: int = 1024, warm_repeats: int = 1, top: int = 8,
                     modes: tuple[str, ...] = ("single", "vector")) -> list[dict[str, Any]]:
    """A fresh process: import, make, reset, first step; empty numba cache, then warm (same cache directory).

    One row per (mode, cache): ``wall_s`` (the whole subprocess, interpreter start included),
    ``phases_s``, ``shipped`` (the shipped kernels' target the process ran, :mod:`pdr_gym.kernel_cache`, or
    ``"none"``), and the numba compilations (:func:`_summarise_compiles`). Where the package ships compiled
    kernels (an installed wheel, or a checkout after ``python -m pdr_gym.envs.precompile``), a third row per mode
    has them switched off (``PDR_GYM_SHIPPED_KERNELS=0``): what the start costs without them. The warm time is
    the best of ``warm_repeats`` runs. The first mode's first row also carries the import profile
    (:func:`import_profile`, run on the warm cache).
    """
    rows = []
    ships = bool(kernel_cache.shipped_targets())
    for mode in modes:
        what = ("import pdr_gym; gym.make; reset; first step" if mode == "single" else
                f"import pdr_gym; gym.make_vec(num_envs={n_vector}, vector_entry_point); reset; first step")
        runs: list[tuple[str, dict[str, Any]]] = []
        cache = tempfile.mkdtemp(prefix="pdr-numba-cache-")
        try:
            runs.append(("empty", _cold_run(mode, n_vector, cache)))
            runs.append(("warm", min((_cold_run(mode, n_vector, cache) for _ in range(max(1, warm_repeats))),
                                     key=lambda r: r["wall_s"])))
            prof = import_profile(mode, n_vector, cache, top) if not rows else None
        finally:
            shutil.rmtree(cache, ignore_errors=True)
        if ships:
            cache = tempfile.mkdtemp(prefix="pdr-numba-cache-")
            try:
                runs.append(("empty, shipped kernels off", _cold_run(mode, n_vector, cache, shipped=False)))
            finally:
                shutil.rmtree(cache, ignore_errors=True)
        for label, res in runs:
            row: dict[str, Any] = {"name": f"cold start ({mode}), {label} numba cache", "mode": mode,
                                   "what": what, "cache": label, "n": 1 if mode == "single" else n_vector,
                                   "wall_s": res["wall_s"], "phases_s": res["phases_s"], "goal_s": 3.0,
                                   "shipped": res.get("shipped", "none")}
            row.update(_summarise_compiles(res["compiled"], top))
            if prof is not None and label == "empty":
                row["import_profile"] = prof
            rows.append(row)
    return rows
