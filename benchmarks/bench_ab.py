"""The vector env of this checkout against the same env at another commit, alternating in one run.

    python benchmarks/bench_ab.py --base HEAD~1                 # N = 4096, one thread and the default threads
    python benchmarks/bench_ab.py --base 7141e6a --n 1 64 4096 --rounds 3 --json ab.json
    python benchmarks/bench_ab.py --base HEAD --trajectory random  # autoresets draw trajectories (run.py's env)
    python benchmarks/bench_ab.py --base HEAD~1 --single --host-cpu --rounds 4   # the single env's gym.make step
    python benchmarks/bench_ab.py --base HEAD~1 --integrator const_accel        # the fast path's vector env
    python benchmarks/bench_ab.py --base HEAD~1 --identical --n 1 96 4096       # and whether results are the same
    python benchmarks/bench_ab.py --base HEAD~1 --paired --rounds 12 --integrator const_accel  # both in one process

On a shared machine the speed of the same code varies by 2-5x from hour to hour, so a change's effect is
measured here against its base in the same run: ``git worktree add`` puts the base commit in a temporary
folder, then each round measures both checkouts (in turn, each a fresh process with ``PYTHONPATH`` set to its
checkout, so that it imports its own ``pdr_gym``) at every N and thread setting, the order swapped each round.
A measurement is ``gym.make_vec("PDR-Track-v0", num_envs=N, trajectory=..., integrator=...)`` (``--trajectory``: the
paper's, the default, or random ones as in ``benchmarks/run.py``, where every autoreset draws a new trajectory;
``--integrator``: the default RK4 or the fast path ``const_accel``) stepped with fixed random actions: the best of
5 loops of 0.6 s, agent steps per second (autoresets included). Both compile their kernels for the same CPU target,
the shipped kernels' best that this host runs (:func:`target`: ``x86-64-v4`` with 512-bit vectors on an AVX-512
machine, ``x86-64-v3`` on an AVX2 one; ``--host-cpu`` for this machine's own), with the shipped kernels switched off
(the base's may be stale). Reported: each side's best over the rounds and
the ratio this / base; the exit status is 1 when this checkout is slower than ``--fail-below`` times the base.

``--single`` measures the single env instead (``gym.make("PDR-Track-v0")``, Gymnasium's wrappers, random actions,
resets at the episodes' ends; ``--n`` and ``--threads`` do not apply): each fresh process times its loop of
``--single-steps`` agent steps and ``gym.make("Pendulum-v1")``'s, alternating, the best of 7 loops each, so each
side's row also carries its ratio to Pendulum-v1 measured beside it (the speed issue's single-env goal).

``--paired`` measures the two vector envs in one process instead, which this machine's drift cannot come between:
the base's package is copied under another name (``pdr_gym_base``, every ``pdr_gym`` in its sources rewritten; its
env ids are not registered, so ``gym.make`` stays this checkout's), both envs are made from their classes and stepped
in turn, a ``--slot`` of seconds each, ``--rounds`` times (the order swapped each round), at each N and thread
setting (fresh envs for each setting, so that neither kernel chooser carries a decision made under another); reported: each round's ratio this / base, their median and range, and their interquartile mean with a 95 %
bootstrap interval (``pdr_gym.agents.stats``), the ratio's verdict against 1 (faster, slower, or within the
interval). The fresh-process rows' best-of picks each side's luckiest loop; the paired ratio compares loops of the
same minute.

``--identical`` also asks whether the two checkouts' envs return the same results to the bit, the question an env's
version turns on (a change that alters what an env returns for the same seed and actions gets a new version): at each
N, a fresh process of each side steps :data:`IDENTICAL_CONFIGS` (the env as benchmarked; with every servo-loop
perturbation, Coulomb friction and randomised masses; with the computed-torque baseline) ``--identical-steps`` agent
steps with fixed random actions from ``reset(seed=0)`` and hashes every observation, reward, flag and info array
(SHA-256). Both sides compile for the same CPU target, so the hashes are comparable; the exit status is 1 when any
differs.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent.parent

_RATE = """
import sys, time, numpy as np, gymnasium as gym, pdr_gym
n = int(sys.argv[1])
assert pdr_gym.__file__.startswith(sys.argv[2]), (pdr_gym.__file__, sys.argv[2])  # this checkout's package
kw = {} if sys.argv[4] == "rk4" else {"integrator": sys.argv[4]}  # the default's: bases older than the option
env = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", trajectory=sys.argv[3], **kw)
env.reset(seed=0)
a = np.random.default_rng(0).uniform(-1, 1, (n, 3)).astype(np.float32)
for _ in range(20):
    env.step(a)
best = 0.0
for _ in range(5):
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < 0.6:
        env.step(a)
        k += 1
    best = max(best, k * n / (time.perf_counter() - t0))
print(best)
"""


_SINGLE = """
import sys, time, numpy as np, gymnasium as gym, pdr_gym
steps = int(sys.argv[1])
assert pdr_gym.__file__.startswith(sys.argv[2]), (pdr_gym.__file__, sys.argv[2])  # this checkout's package
env, pend = gym.make("PDR-Track-v0"), gym.make("Pendulum-v1")
rng = np.random.default_rng(0)
acts = {env: rng.uniform(-1, 1, (steps, 3)).astype(np.float32), pend: rng.uniform(-2, 2, (steps, 1)).astype(np.float32)}
def loop(e):
    e.reset(seed=0)
    t0 = time.perf_counter()
    for a in acts[e]:
        _, _, term, trunc, _ = e.step(a)
        if term or trunc:
            e.reset()
    return steps / (time.perf_counter() - t0)
loop(env), loop(pend)
best = {env: 0.0, pend: 0.0}
for _ in range(7):
    for e in (env, pend):
        best[e] = max(best[e], loop(e))
print(best[env], best[pend])
"""


#: The env configurations ``--identical`` compares (keyword arguments over the benchmarked env's): as benchmarked; the
#: servo loop's perturbations (noise, filter, delays, lag), Coulomb friction and randomised masses (the kernel's
#: perturbation stages and the Python path around it); the computed-torque baseline (the inverse dynamics).
IDENTICAL_CONFIGS: dict[str, dict[str, Any]] = {
    "as benchmarked": {},
    "perturbed": {"meas_noise_position": 2e-5, "meas_noise_velocity": 2e-4, "meas_filter_cutoff": 200.0,
                  "meas_delay": 0.002, "command_delay": 0.001, "actuator_noise": 0.5, "actuator_lag": 0.005,
                  "params": {"coulomb_friction": 1.5}, "randomize": {"m_MP": 0.2}},
    "computed torque": {"baseline": "computed_torque"},
}

_DIGEST = """
import hashlib, json, sys, numpy as np, gymnasium as gym, pdr_gym
n, steps = int(sys.argv[1]), int(sys.argv[3])
assert pdr_gym.__file__.startswith(sys.argv[2]), (pdr_gym.__file__, sys.argv[2])  # this checkout's package
kw = json.loads(sys.argv[4])
env = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
h = hashlib.sha256()
def add(*arrays):
    for x in arrays:
        h.update(np.ascontiguousarray(x).tobytes())
obs, info = env.reset(seed=0)
add(obs)
a = np.random.default_rng(0).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
for k in range(steps):
    obs, rew, term, trunc, info = env.step(a[k])
    add(obs, rew, term, trunc, *(np.asarray(info[key], dtype=str if key == "termination_reason" else None)
                                 for key in sorted(info) if not key.startswith("_")))
print(h.hexdigest())
"""


_PAIRED = """
import json, sys, time, unittest.mock, numpy as np, numba, gymnasium as gym
import pdr_gym
from pdr_gym.envs.pdr_track_vector import PDRTrackVectorEnv as This
with unittest.mock.patch.object(gym, "register", lambda *a, **k: None):  # the base's ids are not registered
    import pdr_gym_base
    from pdr_gym_base.envs.pdr_track_vector import PDRTrackVectorEnv as Base
n, rounds, slot = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
kw, threads = json.loads(sys.argv[4]), json.loads(sys.argv[5])
assert pdr_gym.__file__.startswith(sys.argv[6]), (pdr_gym.__file__, sys.argv[6])  # this checkout's package
assert pdr_gym_base.__file__.startswith(sys.argv[7]), (pdr_gym_base.__file__, sys.argv[7])  # the base's copy
a = np.random.default_rng(0).uniform(-1, 1, (n, 3)).astype(np.float32)
default = numba.get_num_threads()
out = {}
for t in threads:
    numba.set_num_threads(default if t is None else t)
    # fresh envs for each thread setting: a kernel chooser's decisions under the last setting do not carry over
    envs = {"this": This(num_envs=n, **kw), "base": Base(num_envs=n, **kw)}
    for e in envs.values():
        e.reset(seed=0)
        for _ in range(20):
            e.step(a)
    rates = {"this": [], "base": []}
    for r in range(rounds):
        for side in (("base", "this") if r % 2 == 0 else ("this", "base")):
            e, k, t0 = envs[side], 0, time.perf_counter()
            while True:
                e.step(a)
                k += 1
                elapsed = time.perf_counter() - t0
                if elapsed >= slot:
                    break
            rates[side].append(k * n / elapsed)
    out["default" if t is None else str(t)] = rates
numba.set_num_threads(default)
print(json.dumps(out))
"""


def base_package_copy(base: Path, dest: Path) -> Path:
    """``base``'s ``pdr_gym`` copied to ``dest/pdr_gym_base`` with every ``pdr_gym`` in its Python sources rewritten, so
    that one process imports both checkouts (:data:`_PAIRED`); returns ``dest`` (the folder to put on the path)."""
    pkg = dest / "pdr_gym_base"
    shutil.copytree(base / "pdr_gym", pkg, ignore=shutil.ignore_patterns("__pycache__", "_kernel_cache"))
    name = re.compile(r"\bpdr_gym\b")
    for f in pkg.rglob("*.py"):
        f.write_text(name.sub("pdr_gym_base", f.read_text()))
    return dest


def paired_rates(base_path: Path, n: int, threads: list[int | None], rounds: int, slot: float, host_cpu: bool,
                 kwargs: dict[str, Any]) -> dict[str, dict[str, list[float]]]:
    """Both checkouts' vector envs at N = n in one process (:data:`_PAIRED`): per thread setting, each side's agent
    steps/s in each of ``rounds`` alternating slots of ``slot`` seconds."""
    env = _environment(HERE, None, host_cpu)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(base_path)])
    out = subprocess.run([sys.executable, "-c", _PAIRED, str(n), str(rounds), str(slot), json.dumps(kwargs),
                          json.dumps(threads), str(HERE / "pdr_gym"), str(base_path / "pdr_gym_base")],
                         cwd=HERE, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"bench_ab --paired: the paired process failed (exit {out.returncode}):\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def paired_summary(this: list[float], base: list[float], reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """The per-round ratios this / base: median, range, IQM with its 95 % bootstrap interval, and the verdict (faster
    when the interval lies above 1, slower when below, else within)."""
    from pdr_gym.agents.stats import interval_estimate

    r = np.asarray(this, dtype=float) / np.asarray(base, dtype=float)
    est = interval_estimate(r, "iqm", reps=reps, seed=seed)
    lo, hi = float(est.low), float(est.high)
    verdict = "faster" if lo > 1.0 else ("slower" if hi < 1.0 else "within")
    return {"ratios": [float(v) for v in r], "median": float(np.median(r)), "min": float(r.min()), "max": float(r.max()),
            "iqm": float(est.point), "ci95": [lo, hi], "verdict": verdict, "this_median": float(np.median(this)),
            "base_median": float(np.median(base))}


def digest(tree: Path, n: int, host_cpu: bool, steps: int, kwargs: dict[str, Any]) -> str:
    """SHA-256 of everything ``tree``'s vector env at N = n returns over ``steps`` agent steps (a fresh process)."""
    out = subprocess.run([sys.executable, "-c", _DIGEST, str(n), str(tree / "pdr_gym"), str(steps), json.dumps(kwargs)],
                         cwd=tree, env=_environment(tree, None, host_cpu), capture_output=True, text=True, check=True)
    return out.stdout.strip().splitlines()[-1]


def target() -> tuple[str, str] | None:
    """``(NUMBA_CPU_NAME, NUMBA_CPU_FEATURES)`` of the best shipped kernel target this host runs
    (:func:`pdr_gym.kernel_cache.host_targets`), or None where it runs none (then numba's own, this host's CPU).

    Not always x86-64-v4: its code stops a CPU without AVX-512 with an illegal instruction."""
    from pdr_gym import kernel_cache

    best = next(iter(kernel_cache.host_targets()), None)
    return None if best is None else (best.cpu, best.features)


def _environment(tree: Path, threads: int | None, host_cpu: bool) -> dict[str, str]:
    """The environment of a measuring process of ``tree``: its package first on the path, the shipped kernels off,
    the CPU target (:func:`target`, or this host's), the thread count."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS")}
    env.update(PYTHONPATH=str(tree), PDR_GYM_SHIPPED_KERNELS="0", PYTHONWARNINGS="ignore")
    cpu = None if host_cpu else target()
    if cpu is not None:
        env.update(NUMBA_CPU_NAME=cpu[0], NUMBA_CPU_FEATURES=cpu[1])
    if threads is not None:
        env.update(NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads))
    return env


def rate(tree: Path, n: int, threads: int | None, host_cpu: bool, trajectory: str = "paper",
         integrator: str = "rk4") -> float:
    """Agent steps per second of the vector env of ``tree`` at N = n (a fresh process)."""
    out = subprocess.run([sys.executable, "-c", _RATE, str(n), str(tree / "pdr_gym"), trajectory, integrator], cwd=tree,
                         env=_environment(tree, threads, host_cpu), capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def single_rate(tree: Path, host_cpu: bool, steps: int) -> tuple[float, float]:
    """Agent steps per second of ``tree``'s single env and of Pendulum-v1 beside it (a fresh process, one thread)."""
    out = subprocess.run([sys.executable, "-c", _SINGLE, str(steps), str(tree / "pdr_gym")], cwd=tree,
                         env=_environment(tree, 1, host_cpu), capture_output=True, text=True, check=True)
    env_rate, pendulum = out.stdout.strip().splitlines()[-1].split()
    return float(env_rate), float(pendulum)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="the commit to compare with (any git revision)")
    ap.add_argument("--n", type=int, nargs="+", default=[4096], help="batch sizes (default 4096)")
    ap.add_argument("--threads", nargs="+", default=["1", "default"],
                    help="numba thread settings: a count or 'default' (default: 1 and default)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of alternating measurements (default 2)")
    ap.add_argument("--host-cpu", action="store_true", help="compile for this machine's CPU, not the best shipped target it runs")
    ap.add_argument("--trajectory", choices=("paper", "random"), default="paper",
                    help="the env's trajectories (default paper; random: every autoreset draws one, as in run.py)")
    ap.add_argument("--integrator", choices=("rk4", "const_accel", "euler"), default="rk4",
                    help="the env's plant integrator (default rk4, the default's; const_accel: the fast path)")
    ap.add_argument("--fail-below", type=float, default=0.0, help="exit 1 when a ratio this / base is below it")
    ap.add_argument("--single", action="store_true",
                    help="the single env's gym.make step (and Pendulum-v1's beside it) instead of the vector env")
    ap.add_argument("--single-steps", type=int, default=2000, help="agent steps of a --single loop (default 2000)")
    ap.add_argument("--paired", action="store_true",
                    help="both vector envs in one process, alternating slots (per-round ratios with an interval)")
    ap.add_argument("--slot", type=float, default=0.5, help="seconds of a --paired slot (default 0.5)")
    ap.add_argument("--identical", action="store_true",
                    help="also compare what the two envs return, to the bit, at each N (exit 1 when they differ)")
    ap.add_argument("--identical-steps", type=int, default=300, help="agent steps of an --identical run (default 300)")
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    if any(n < 1 for n in args.n):
        ap.error(f"--n must be >= 1, got {args.n}")
    if args.single_steps < 1:
        ap.error(f"--single-steps must be >= 1, got {args.single_steps}")
    if args.slot <= 0:
        ap.error(f"--slot must be > 0 seconds, got {args.slot}")
    if args.paired and args.single:
        ap.error("--paired measures the vector env; it does not combine with --single")
    if args.identical_steps < 1:
        ap.error(f"--identical-steps must be >= 1, got {args.identical_steps}")
    threads = [None if t == "default" else int(t) for t in args.threads]
    rev = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=HERE, capture_output=True, text=True)
    if rev.returncode != 0:
        ap.error(f"--base {args.base!r} is not a revision of {HERE}: {rev.stderr.strip()}")
    with tempfile.TemporaryDirectory(prefix="pdr_ab_") as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(base), rev.stdout.strip()], cwd=HERE, check=True)
        try:
            trees = {"this": HERE, "base": base}
            same: dict[tuple[int, str], bool] = {}
            if args.identical:
                common = {"trajectory": args.trajectory, "integrator": args.integrator}
                for n in args.n:
                    for name, extra in IDENTICAL_CONFIGS.items():
                        kw = {**common, **extra}
                        same[(n, name)] = (digest(HERE, n, args.host_cpu, args.identical_steps, kw)
                                           == digest(base, n, args.host_cpu, args.identical_steps, kw))
            best: dict[tuple[str, int, str], float] = {}
            pendulum: dict[str, float] = {}
            paired: dict[tuple[int, str], dict[str, Any]] = {}
            if args.paired:
                copy = base_package_copy(base, Path(tmp) / "paired")
                kw = {"trajectory": args.trajectory, "integrator": args.integrator}
                for n in args.n:
                    for tn, rates in paired_rates(copy, n, threads, args.rounds, args.slot, args.host_cpu, kw).items():
                        paired[(n, tn)] = paired_summary(rates["this"], rates["base"])
            for r in range(0 if args.paired else args.rounds):
                order = ("this", "base") if r % 2 else ("base", "this")
                if args.single:
                    for side in order:
                        a, p = single_rate(trees[side], args.host_cpu, args.single_steps)
                        if a > best.get((side, 1, "single env"), 0.0):
                            best[(side, 1, "single env")], pendulum[side] = a, p
                    continue
                for n in args.n:
                    for t in threads:
                        for side in order:
                            key = (side, n, "default" if t is None else str(t))
                            best[key] = max(best.get(key, 0.0), rate(trees[side], n, t, args.host_cpu, args.trajectory,
                                                                     args.integrator))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=HERE, check=False)
    rows: list[dict[str, Any]] = []
    cpu = None if args.host_cpu else target()
    compiled_for = "this host's CPU" if cpu is None else f"{cpu[0]} {cpu[1]}".strip()
    how = (f"both in one process, {args.rounds} alternating slots of {args.slot} s" if args.paired
           else f"best of {args.rounds} alternating rounds")
    print(f"this checkout against {args.base} ({rev.stdout.strip()}), kernels compiled for {compiled_for}, {how}, "
          f"agent steps/s of PDR-Track-v0 "
          f"({'single env' if args.single else f'trajectory={args.trajectory}, integrator={args.integrator}'})")
    if args.paired:
        print("| N | threads | this (median) | base (median) | this / base: IQM [95 % CI] | median | range | verdict |\n"
              "|---|---|---|---|---|---|---|---|")
        for (n, tn), p in paired.items():
            rows.append({"n": n, "threads": tn, "this": p["this_median"], "base": p["base_median"], "ratio": p["iqm"],
                         "paired": p})
            print(f"| {n} | {tn} | {p['this_median']:,.0f} | {p['base_median']:,.0f} | {p['iqm']:.3f} "
                  f"[{p['ci95'][0]:.3f}, {p['ci95'][1]:.3f}] | {p['median']:.3f} | {p['min']:.2f}-{p['max']:.2f} | "
                  f"{p['verdict']} |")
    elif args.single:
        a, b = best[("this", 1, "single env")], best[("base", 1, "single env")]
        rows.append({"n": 1, "threads": "single env", "this": a, "base": b, "ratio": a / b,
                     "this_over_pendulum": a / pendulum["this"], "base_over_pendulum": b / pendulum["base"]})
        print("| env | this | base | this / base | this / Pendulum-v1 | base / Pendulum-v1 |\n|---|---|---|---|---|---|")
        print(f"| single env | {a:,.0f} | {b:,.0f} | {a / b:.2f} | {a / pendulum['this']:.2f} | "
              f"{b / pendulum['base']:.2f} |")
    else:
        print("| N | threads | this | base | this / base |\n|---|---|---|---|---|")
        for n in args.n:
            for t in threads:
                tn = "default" if t is None else str(t)
                a, b = best[("this", n, tn)], best[("base", n, tn)]
                rows.append({"n": n, "threads": tn, "this": a, "base": b, "ratio": a / b})
                print(f"| {n} | {tn} | {a:,.0f} | {b:,.0f} | {a / b:.2f} |")
    identical = [{"n": n, "config": name, "identical": v} for (n, name), v in same.items()]
    if identical:
        print(f"\nresults identical to the bit ({args.identical_steps} agent steps from reset(seed=0), fixed random "
              f"actions; observations, rewards, flags, infos):")
        print("| N | " + " | ".join(IDENTICAL_CONFIGS) + " |\n|---|" + "---|" * len(IDENTICAL_CONFIGS))
        for n in args.n:
            print(f"| {n} | " + " | ".join("yes" if same[(n, c)] else "**no**" for c in IDENTICAL_CONFIGS) + " |")
    if args.json:
        command = " ".join(["python benchmarks/bench_ab.py", *(argv if argv is not None else sys.argv[1:])])
        args.json.write_text(json.dumps({"base": args.base, "base_commit": rev.stdout.strip(), "command": command,
                                         "integrator": args.integrator, "compiled_for": compiled_for,
                                         "mode": "paired" if args.paired else "fresh processes", "rows": rows,
                                         "identical": identical},
                                        indent=1))
    slower = any(row["ratio"] < args.fail_below for row in rows)
    return 1 if slower or not all(same.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
