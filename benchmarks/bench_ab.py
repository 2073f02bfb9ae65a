"""The vector env of this checkout against the same env at another commit, alternating in one run.

    python benchmarks/bench_ab.py --base HEAD~1                 # N = 4096, one thread and the default threads
    python benchmarks/bench_ab.py --base 7141e6a --n 1 64 4096 --rounds 3 --json ab.json
    python benchmarks/bench_ab.py --base HEAD --trajectory random  # autoresets draw trajectories (run.py's env)
    python benchmarks/bench_ab.py --base HEAD~1 --single --host-cpu --rounds 4   # the single env's gym.make step
    python benchmarks/bench_ab.py --base HEAD~1 --integrator const_accel        # the fast path's vector env

On a shared machine the speed of the same code varies by 2-5x from hour to hour, so a change's effect is
measured here against its base in the same run: ``git worktree add`` puts the base commit in a temporary
folder, then each round measures both checkouts (in turn, each a fresh process with ``PYTHONPATH`` set to its
checkout, so that it imports its own ``pdr_gym``) at every N and thread setting, the order swapped each round.
A measurement is ``gym.make_vec("PDR-Track-v0", num_envs=N, trajectory=..., integrator=...)`` (``--trajectory``: the
paper's, the default, or random ones as in ``benchmarks/run.py``, where every autoreset draws a new trajectory;
``--integrator``: the default RK4 or the fast path ``const_accel``) stepped with fixed random actions: the best of
5 loops of 0.6 s, agent steps per second (autoresets included). Both compile their kernels for the same CPU target
(``NUMBA_CPU_NAME=x86-64-v4``, 512-bit vectors, as the shipped kernels; ``--host-cpu`` for this machine's own),
with the shipped kernels switched off (the base's may be stale). Reported: each side's best over the rounds and
the ratio this / base; the exit status is 1 when this checkout is slower than ``--fail-below`` times the base.

``--single`` measures the single env instead (``gym.make("PDR-Track-v0")``, Gymnasium's wrappers, random actions,
resets at the episodes' ends; ``--n`` and ``--threads`` do not apply): each fresh process times its loop of
``--single-steps`` agent steps and ``gym.make("Pendulum-v1")``'s, alternating, the best of 7 loops each, so each
side's row also carries its ratio to Pendulum-v1 measured beside it (the speed issue's single-env goal).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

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


def _environment(tree: Path, threads: int | None, host_cpu: bool) -> dict[str, str]:
    """The environment of a measuring process of ``tree``: its package first on the path, the shipped kernels off,
    the CPU target (x86-64-v4 with 256-bit preference, or this host's), the thread count."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS")}
    env.update(PYTHONPATH=str(tree), PDR_GYM_SHIPPED_KERNELS="0", PYTHONWARNINGS="ignore")
    if not host_cpu:
        env.update(NUMBA_CPU_NAME="x86-64-v4", NUMBA_CPU_FEATURES="-prefer-256-bit")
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
    ap.add_argument("--host-cpu", action="store_true", help="compile for this machine's CPU, not x86-64-v4")
    ap.add_argument("--trajectory", choices=("paper", "random"), default="paper",
                    help="the env's trajectories (default paper; random: every autoreset draws one, as in run.py)")
    ap.add_argument("--integrator", choices=("rk4", "const_accel", "euler"), default="rk4",
                    help="the env's plant integrator (default rk4, the default's; const_accel: the fast path)")
    ap.add_argument("--fail-below", type=float, default=0.0, help="exit 1 when a ratio this / base is below it")
    ap.add_argument("--single", action="store_true",
                    help="the single env's gym.make step (and Pendulum-v1's beside it) instead of the vector env")
    ap.add_argument("--single-steps", type=int, default=2000, help="agent steps of a --single loop (default 2000)")
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    if any(n < 1 for n in args.n):
        ap.error(f"--n must be >= 1, got {args.n}")
    if args.single_steps < 1:
        ap.error(f"--single-steps must be >= 1, got {args.single_steps}")
    threads = [None if t == "default" else int(t) for t in args.threads]
    rev = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=HERE, capture_output=True, text=True)
    if rev.returncode != 0:
        ap.error(f"--base {args.base!r} is not a revision of {HERE}: {rev.stderr.strip()}")
    with tempfile.TemporaryDirectory(prefix="pdr_ab_") as tmp:
        base = Path(tmp) / "base"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(base), rev.stdout.strip()], cwd=HERE, check=True)
        try:
            trees = {"this": HERE, "base": base}
            best: dict[tuple[str, int, str], float] = {}
            pendulum: dict[str, float] = {}
            for r in range(args.rounds):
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
    print(f"this checkout against {args.base} ({rev.stdout.strip()}), best of {args.rounds} alternating rounds, "
          f"agent steps/s of PDR-Track-v0 "
          f"({'single env' if args.single else f'trajectory={args.trajectory}, integrator={args.integrator}'})")
    if args.single:
        a, b = best[("this", 1, "single env")], best[("base", 1, "single env")]
        rows.append({"n": 1, "threads": "single env", "this": a, "base": b, "ratio": a / b,
                     "this_over_pendulum": a / pendulum["this"], "base_over_pendulum": b / pendulum["base"]})
        print("| env | this | base | this / base | this / Pendulum-v1 | base / Pendulum-v1 |\n|---|---|---|---|---|---|")
        print(f"| single env | {a:,.0f} | {b:,.0f} | {a / b:.2f} | {a / pendulum['this']:.2f} | "
              f"{b / pendulum['base']:.2f} |")
    else:
        print("| N | threads | this | base | this / base |\n|---|---|---|---|---|")
    for n in ([] if args.single else args.n):
        for t in threads:
            tn = "default" if t is None else str(t)
            a, b = best[("this", n, tn)], best[("base", n, tn)]
            rows.append({"n": n, "threads": tn, "this": a, "base": b, "ratio": a / b})
            print(f"| {n} | {tn} | {a:,.0f} | {b:,.0f} | {a / b:.2f} |")
    if args.json:
        command = " ".join(["python benchmarks/bench_ab.py", *(argv if argv is not None else sys.argv[1:])])
        args.json.write_text(json.dumps({"base": args.base, "base_commit": rev.stdout.strip(), "command": command,
                                         "integrator": args.integrator, "rows": rows}, indent=1))
    return 1 if any(row["ratio"] < args.fail_below for row in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
