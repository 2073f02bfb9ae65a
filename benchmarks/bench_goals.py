"""The speed goals of #17 over many rounds: each goal's per-round values, their interquartile mean with a bootstrap
confidence interval, and a verdict; one process.

    python benchmarks/bench_goals.py                      # 20 rounds of 0.5 s slots, N = 4096, the busy-core pairs
    python benchmarks/bench_goals.py --rounds 30 --pause 10 --json docs/figures/goals.json \\
        --plot docs/figures/goals.png --readme README.md

Why: on a shared machine one run's ratio is one draw from a wide distribution (the speed table's rows moved by
1.5-2x within minutes on the project's 2-core machine, and EnvPool's rate by 2.6x between two tables), so a goal
"met in one run" can fail in the next with the same code. Here every subject is measured once a round, in short
slots next to each other (the order rotating from round to round, so that no subject always follows the same one),
and a goal is judged on the distribution of its per-round values:

* the subjects: ``gym.make("Pendulum-v1")`` and ``gym.make("PDR-Track-v0")`` (single envs, random actions, reset
  at the episode's end), ``gym.make_vec("PDR-Track-v0", num_envs=N, trajectory="random")`` with the default RK4
  and with ``integrator="const_accel"`` (the fast path #17 allows as an option), and EnvPool's C++ Pendulum-v1
  at the same N on the threads numba gives the vector env (skipped, with the reason, where envpool does not
  import: ``pip install -e '.[bench]'``), as the speed table's anchor row (``benchmarks/run.py``);
* a slot steps one subject for ``--slot`` seconds (at least one step) and gives its rate, env steps per second
  (agent steps for the vector envs: N per call); the ratios of a round are of that round's rates;
* the busy-core goal: :func:`bench_system.bench_contention_paired` (the default env against the same env on one
  thread, side by side in one process, ``--busy`` processes spinning), whose per-round ratios are its values;
  beside it (unless ``--no-null``) its control, a second one-thread env in the same rounds over the first: two
  identical envs, so its values are what this measurement gives at parity (a row of the table, summarised alike,
  whose verdict column says "control");
* each goal's summary: the interquartile mean (IQM) of its values with a 95 % percentile-bootstrap interval
  (:func:`pdr_gym.agents.stats.interval_estimate`, 2000 replicates, seed 0), the median, the range and the rounds
  at or above the goal. The verdict is **met** when the interval's lower end is at or above the goal, **not met**
  when its upper end is below it, **undecided** otherwise.

The rounds follow each other within minutes (``--pause`` seconds between them spread them out): the distribution
is the machine's over that time, not over days. The cold-start goal (a fresh process, <= 3 s) is the speed table's
(``benchmarks/run.py --cold-start``): it is met by 1 s or more, and a fresh process a round would dominate the run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym.agents.stats import interval_estimate

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_system  # noqa: E402  (EnvPool's module and the busy-core pairs)

README_MARKERS = ("<!-- goals:begin -->", "<!-- goals:end -->")
#: The subjects of a round, in the order of the first round (:func:`make_subjects` makes them): the single envs
#: Pendulum-v1 and PDR-Track-v0, the vector env at N with RK4 and with const_accel, EnvPool's Pendulum-v1 at N.
SUBJECTS = ("pendulum", "v0", "rk4", "const_accel", "envpool")


class Goal(NamedTuple):
    """One goal of #17: its name, the per-round value it is judged on, the bar and the unit of the value."""

    key: str
    name: str
    value: Callable[[dict[str, float]], float] | None  # a round's rates -> the goal's value (None: not from the rounds)
    bar: float
    unit: str
    needs: tuple[str, ...]  # the subjects whose rates it reads


GOALS = (
    Goal("single", "single env PDR-Track-v0 / Pendulum-v1", lambda r: r["v0"] / r["pendulum"], 1.5, "x",
         ("v0", "pendulum")),
    Goal("rate_rk4", "vector N, RK4 (the default): agent steps/s", lambda r: r["rk4"], 2e6, "steps/s", ("rk4",)),
    Goal("rate_const", "vector N, const_accel (the fast path): agent steps/s", lambda r: r["const_accel"], 2e6,
         "steps/s", ("const_accel",)),
    Goal("envpool_rk4", "vector N, RK4 / EnvPool Pendulum-v1", lambda r: r["rk4"] / r["envpool"], 3.0, "x",
         ("rk4", "envpool")),
    Goal("envpool_const", "vector N, const_accel / EnvPool Pendulum-v1", lambda r: r["const_accel"] / r["envpool"],
         3.0, "x", ("const_accel", "envpool")),
)
#: The busy-core goal's key (its values come from the side-by-side pairs, not from the rounds' rates).
BUSY = Goal("busy", "busy core: default threads / one thread, side by side", None, 1.0, "x", ())
#: The busy-core goal's control: a second one-thread env over the first, in the same rounds (parity, measured).
BUSY_NULL = Goal("busy_null", "busy core, the control: one thread / one thread, side by side", None, 1.0, "x", ())


# --------------------------------------------------------------------- the subjects and a slot
def make_subjects(n: int) -> tuple[dict[str, tuple[Any, np.ndarray, int, bool]], dict[str, str]]:
    """``{key: (env, action, robots a step, single)}`` for every subject that can run here, and ``{key: why}`` of
    those that cannot (EnvPool not installed)."""
    import numba

    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # v0 is not the newest version
        subjects: dict[str, tuple[Any, np.ndarray, int, bool]] = {
            "pendulum": (gym.make("Pendulum-v1"), rng.uniform(-2, 2, 1).astype(np.float32), 1, True),
            "v0": (gym.make("PDR-Track-v0"), rng.uniform(-1, 1, 3).astype(np.float32), 1, True),
            "rk4": (gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random"), rng.uniform(-1, 1, (n, 3)), n,
                    False),
            "const_accel": (gym.make_vec("PDR-Track-v0", num_envs=n, trajectory="random", integrator="const_accel"),
                            rng.uniform(-1, 1, (n, 3)), n, False),
        }
    skipped: dict[str, str] = {}
    envpool, why = bench_system.envpool_module()
    if envpool is None:
        skipped["envpool"] = why
    else:
        pool = envpool.make_gymnasium("Pendulum-v1", num_envs=n, batch_size=n, num_threads=numba.get_num_threads(),
                                      seed=0)
        subjects["envpool"] = (pool, rng.uniform(-2, 2, (n, 1)).astype(np.float32), n, False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.filterwarnings("ignore", "EnvPool seeds are fixed")  # its seed is make_gymnasium's
        warnings.filterwarnings("ignore", ".*precision lowered")  # EnvPool's spaces, made on its first reset
        for env, a, _, _ in subjects.values():
            env.reset(seed=0)
            env.step(a)  # warm-up (the kernels load, the chooser makes its first decision over the first slots)
    return subjects, skipped


def slot(env: Any, action: np.ndarray, robots: int, single: bool, seconds: float) -> float:
    """Steps of ``env`` for ``seconds`` (at least one): env steps per second (``robots`` a step)."""
    t0 = time.perf_counter()
    steps = 0
    while True:
        out = env.step(action)
        steps += 1
        if single and (out[2] or out[3]):
            env.reset()
        if time.perf_counter() - t0 >= seconds:
            break
    return robots * steps / (time.perf_counter() - t0)


def measure(n: int, rounds: int, seconds: float, pause: float = 0.0,
            progress: bool = True) -> tuple[list[dict[str, float]], dict[str, str], dict[str, Any]]:
    """``rounds`` rounds of one slot per subject (the order rotating): the rates of each round, the skipped subjects
    and the settings the vector envs ran with."""
    import numba

    subjects, skipped = make_subjects(n)
    keys = [k for k in SUBJECTS if k in subjects]
    out = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=rounds, desc="rounds", unit="round")
    try:
        for r in range(rounds):
            if r and pause > 0:
                time.sleep(pause)
            order = keys[r % len(keys):] + keys[:r % len(keys)]
            rates = {k: slot(*subjects[k], seconds) for k in order}
            out.append({k: rates[k] for k in keys})
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        for env, _, _, _ in subjects.values():
            env.close()
    layer: str
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel ran (batches of at most servo.SERIAL_MAX robots)
        layer = "none"
    settings = {"numba_threads": numba.get_num_threads(), "threading_layer": layer}
    return out, skipped, settings


# --------------------------------------------------------------------- the verdicts
def summarise(values: list[float], bar: float, reps: int = 2000, seed: int = 0) -> dict[str, Any]:
    """A goal's values: IQM and its 95 % bootstrap interval, median, range, rounds at the bar, and the verdict."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or x.size == 0 or not np.all(np.isfinite(x)):
        raise ValueError(f"summarise: values must be a non-empty list of finite numbers, got {values!r}")
    est = interval_estimate(x, "iqm", reps=reps, seed=seed)
    lo, hi = float(est.low), float(est.high)
    verdict = "met" if lo >= bar else ("not met" if hi < bar else "undecided")
    return {"values": [float(v) for v in x], "iqm": float(est.point), "ci95": [lo, hi], "median": float(np.median(x)),
            "min": float(x.min()), "max": float(x.max()), "at_goal": int(np.count_nonzero(x >= bar)),
            "rounds": int(x.size), "goal": bar, "verdict": verdict}


def verdicts(rates: list[dict[str, float]], skipped: dict[str, str], busy_ratios: list[float] | None,
             busy_null: list[float] | None = None) -> dict[str, dict[str, Any]]:
    """Every goal's summary (:func:`summarise`), or ``{"skipped": why}`` where a subject it needs did not run; the
    busy-core goal's control (``busy_null``, :data:`BUSY_NULL`) summarised alike, marked ``control``."""
    out: dict[str, dict[str, Any]] = {}
    for g in GOALS:
        missing = [k for k in g.needs if k in skipped]
        if missing:
            out[g.key] = {"name": g.name, "goal": g.bar, "skipped": skipped[missing[0]]}
            continue
        value = g.value
        assert value is not None  # every goal of GOALS reads the rounds' rates
        out[g.key] = {"name": g.name, "unit": g.unit, **summarise([value(r) for r in rates], g.bar)}
    if busy_ratios is not None:
        out[BUSY.key] = {"name": BUSY.name, "unit": BUSY.unit, **summarise(busy_ratios, BUSY.bar)}
    if busy_null is not None:
        out[BUSY_NULL.key] = {"name": BUSY_NULL.name, "unit": BUSY_NULL.unit, "control": True,
                              **summarise(busy_null, BUSY_NULL.bar)}
    return out


def _fmt(v: float, unit: str) -> str:
    return f"{v / 1e6:.2f}M" if unit == "steps/s" else f"{v:.2f}"


def format_table(goals: dict[str, dict[str, Any]], n: int) -> str:
    """The markdown table of the verdicts (N substituted in the goals' names)."""
    lines = ["| goal | bar | rounds | IQM [95 % CI] | median | range | rounds at the bar | verdict |",
             "|---|---|---|---|---|---|---|---|"]
    for s in goals.values():
        name = s["name"].replace("vector N", f"vector N={n}")
        if "skipped" in s:
            lines.append(f"| {name} | {s['goal']:g} | | | | | | {s['skipped']} |")
            continue
        u = s["unit"]
        bar = f"{s['goal'] / 1e6:g}M" if u == "steps/s" else f"{s['goal']:g}"
        lines.append(f"| {name} | {bar} | {s['rounds']} | {_fmt(s['iqm'], u)} [{_fmt(s['ci95'][0], u)}, "
                     f"{_fmt(s['ci95'][1], u)}] | {_fmt(s['median'], u)} | {_fmt(s['min'], u)}-{_fmt(s['max'], u)} "
                     f"| {s['at_goal']} of {s['rounds']} | "
                     + ("control (parity)" if s.get("control") else f"**{s['verdict']}**") + " |")
    return "\n".join(lines)


def plot(goals: dict[str, dict[str, Any]], n: int, path: str | Path) -> None:
    """One panel a goal: the per-round values, the IQM and its interval, the bar (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = [s for s in goals.values() if "skipped" not in s]
    fig, axes = plt.subplots(1, max(1, len(shown)), figsize=(2.6 * max(1, len(shown)), 3.4), squeeze=False)
    for ax, s in zip(axes[0], shown):
        scale = 1e6 if s["unit"] == "steps/s" else 1.0
        v = np.asarray(s["values"]) / scale
        jitter = np.random.default_rng(0).uniform(-0.12, 0.12, v.size)
        ax.scatter(jitter, v, s=12, alpha=0.6, color="tab:blue", label="rounds")
        lo, hi = (c / scale for c in s["ci95"])
        ax.errorbar([0.3], [s["iqm"] / scale], yerr=[[s["iqm"] / scale - lo], [hi - s["iqm"] / scale]], fmt="o",
                    color="black", capsize=4, label="IQM, 95 % CI")
        ax.axhline(s["goal"] / scale, color="tab:red", ls="--", lw=1, label="goal")
        ax.set_xlim(-0.5, 0.6)
        ax.set_xticks([])
        ax.set_title(s["name"].replace("vector N", f"N={n}").replace(": agent steps/s", ""), fontsize=7, wrap=True)
        ax.set_ylabel("M agent steps/s" if scale > 1 else "ratio")
        ax.text(0.02, 0.02, "control" if s.get("control") else s["verdict"], transform=ax.transAxes, fontsize=8,
                weight="bold")
    axes[0][0].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def machine() -> str:
    load = " (load average %.2f %.2f %.2f)" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores{load}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=4096, help="robots of the vector envs and EnvPool's (default 4096)")
    ap.add_argument("--rounds", type=int, default=20, help="rounds, one slot of each subject a round (default 20)")
    ap.add_argument("--slot", type=float, default=0.5, help="seconds a slot (default 0.5)")
    ap.add_argument("--pause", type=float, default=0.0, help="seconds between rounds (default 0)")
    ap.add_argument("--busy", type=int, default=1, help="busy processes of the busy-core pairs (default 1)")
    ap.add_argument("--busy-rounds", type=int, default=None, help="rounds of the busy-core pairs (default --rounds)")
    ap.add_argument("--no-busy", action="store_true", help="leave out the busy-core goal")
    ap.add_argument("--no-null", action="store_true",
                    help="leave out the busy-core goal's control (a second one-thread env in the same rounds)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=None, help="a figure of the per-round values (png)")
    ap.add_argument("--readme", default=None, metavar="FILE", help="rewrite the table between the goals markers")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.n < 1 or args.rounds < 1 or args.slot <= 0 or args.pause < 0 or args.busy < 1:
        ap.error(f"--n, --rounds and --busy must be >= 1, --slot > 0 and --pause >= 0; got --n {args.n}, --rounds "
                 f"{args.rounds}, --busy {args.busy}, --slot {args.slot}, --pause {args.pause}")
    busy_rounds = args.rounds if args.busy_rounds is None else args.busy_rounds
    from pdr_gym import servo

    if not args.no_busy and (args.n <= servo.SERIAL_MAX or busy_rounds < 1):
        ap.error(f"the busy-core goal needs --n above servo.SERIAL_MAX = {servo.SERIAL_MAX} (a batch whose kernel "
                 f"chooses its threads) and --busy-rounds >= 1, got --n {args.n}, --busy-rounds {busy_rounds}; "
                 f"or --no-busy")
    head = machine()
    print(head)
    rates, skipped, settings = measure(args.n, args.rounds, args.slot, args.pause, progress=not args.no_progress)
    busy = None
    if not args.no_busy:
        busy = bench_system.bench_contention_paired(args.n, busy=args.busy, rounds=busy_rounds, slot=args.slot,
                                                    null=not args.no_null)
    goals = verdicts(rates, skipped, busy["round_ratios"] if busy else None,
                     busy.get("null_round_ratios") if busy else None)
    table = format_table(goals, args.n)
    print(table)
    command = ("python benchmarks/bench_goals.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    if args.json:
        Path(args.json).write_text(json.dumps({"machine": head, "command": command, "n": args.n, "slot_s": args.slot,
                                               "pause_s": args.pause, **settings, "rates": rates,
                                               "skipped": skipped, "busy": busy, "goals": goals}, indent=2))
    if args.readme:
        from pdr_gym.agents.results import update_readme

        threads = f"{settings['numba_threads']} numba threads, {settings['threading_layer']}"
        update_readme(args.readme, f"`{command}` on {head}, {threads}:\n\n{table}", *README_MARKERS)
    if args.plot:
        plot(goals, args.n, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
