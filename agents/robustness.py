"""``pdr-robustness``: robustness benchmark of tracking controllers on ``PDR-Track-v0``.

Modelled on the robustness benchmark of the dfki-ric-underactuated-lab double
pendulum: every controller -- the baselines by name, trained residual agents by
``--model`` -- runs the same sweeps, one perturbation at a time, on the paper
trajectory (Table 1) and on test random trajectories
(:func:`pdr_gym.envs.core.test_seeds`, 20 by default so that the full suite
stays fast; ``--n-trajectories`` changes it). The six categories and their grids
are in ``configs/robustness/default.yaml``:

1. ``model_mismatch``: ``m_c``, ``m_L``, ``m_MP``, ``viscous_friction`` of the
   PLANT scaled (0.5x..1.5x), Coulomb friction ADDED (0..5 N, nominal 0 N); the
   controller's model (PD, computed torque) stays the nominal ``RobotParams()``;
2. ``measurement_noise``: position / velocity noise on the controller's
   measurement, each without and with a first-order low-pass filter;
3. ``actuator_noise``: additive force noise per plant step;
4. ``actuator_lag``: first-order actuator response;
5. ``delay``: measurement delay and command delay;
6. ``pushes``: seeded random pushes on the platform (3 per episode, 0.1 s each).

Metrics and score
-----------------
Per grid point: RMSE (m, mean over joints and trajectories, over every plant
step), max |error| (m, worst over joints, steps and trajectories) and success. A
(grid point, trajectory) pair succeeds if the episode is not terminated (joint
limit, singular pose, divergence) AND its max |tracking error| stays under the
threshold (default 5 mm, ``--threshold``). A category's score is its fraction of
successful pairs over all its sweeps and the chosen trajectories (the paper
trajectory counts as one more trajectory); the overall score is the mean of the
six category scores.

Outputs (``-o``, default ``results/robustness``): ``leaderboard.md``,
``leaderboard.json`` (everything, per grid point), one PNG per category, and
``cache.jsonl``: every computed (controller, trajectory suite, grid point) is
appended there as soon as it is done, keyed by everything it depends on
(controller, env options, trajectory seeds, noise seed, the point's
perturbation), so an interrupted run (Ctrl-C) resumes without recomputing, and
changing the grid only computes the new points. ``--fresh`` starts over (do so
after changing pdr_gym's code: the key cannot see that).

Noise and pushes are seeded: trajectory ``i`` of a suite draws from
``numpy.random.default_rng(seed + i)``; the default seed 1234 is the one
``pdr-eval`` (:func:`pdr_gym.agents.evaluation.run_episodes`) uses, so every grid point
reproduces ``pdr-eval`` run with the same env options. (Seeds closer than the
number of trajectories share streams between trajectories.)

Usage::

    pdr-robustness                                     # the three baselines, default grid (about a minute)
    pdr-robustness --model logs/sac/PDR-Track-v0_1/best_model.zip   # an agent beside the baselines
    pdr-robustness --controllers --model a.zip b.zip   # only agents
    pdr-robustness --conf configs/robustness/quick.yaml --trajectory paper -o /tmp/rb

Modules (after the double-pendulum benchmark's analysis package): this one runs the
benchmark (controllers, the grid points, the cache, the command line);
:mod:`~pdr_gym.agents.robustness_grid` the config and the sweeps,
:mod:`~pdr_gym.agents.robustness_scores` the metrics and scores,
:mod:`~pdr_gym.agents.robustness_leaderboard` the tables,
:mod:`~pdr_gym.agents.robustness_plots` the figures.
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pdr_gym
from pdr_gym.agents.cli import ReturningParser, add_algo, add_no_progress, add_output, add_readme, add_seed, run_cli
from pdr_gym.agents.evaluation import Policy, load_agent, run_episodes
from pdr_gym.agents.robustness_grid import (  # noqa: F401  (rb.TITLES, rb.load_config, ...: one namespace for users)
    CATEGORIES,
    DEFAULT_CONF,
    PERTURBATION_KEYS,
    SUITE_KEYS,
    TITLES,
    Sweep,
    _real,
    build_sweeps,
    load_config,
)
from pdr_gym.agents.delay_split import suite_ceiling
from pdr_gym.agents.robustness_leaderboard import ceiling_note, graded_table, suite_description, write_markdown
from pdr_gym.agents.robustness_plots import plot_category
from pdr_gym.agents.robustness_scores import point_metrics, score_entry  # noqa: F401  (rb.point_metrics)
from pdr_gym.config import configs_dir
from pdr_gym.envs.config import BASELINES, EnvConfig
from pdr_gym.envs.core import test_seeds, validation_seeds
from pdr_gym.errors import ConfigError, PDRError
from pdr_gym.pretrained import ESTIMATOR_FILE, STUDENT_FILE

__all__ = ["main", "build_parser", "load_config", "build_sweeps", "run_point", "ResultCache", "Sweep", "CATEGORIES"]

PROG = "pdr-robustness"
CACHE_NAME = "cache.jsonl"
CACHE_VERSION = 1


# --------------------------------------------------------------------------- controllers
@dataclass
class Entry:
    """A controller under test: its env options (baseline included), residual policy and cache identity."""

    name: str
    env: dict[str, Any]
    policy: Policy | None
    ident: str


def _file_digest(*paths: Path) -> str:
    h = hashlib.sha256()
    for p in paths:
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def baseline_entries(names: Sequence[str], env: Mapping[str, Any]) -> list[Entry]:
    entries = []
    for n in names:
        if n not in BASELINES:
            close = difflib.get_close_matches(n, BASELINES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise PDRError(f"unknown controller {n!r}{hint}; choose from {', '.join(BASELINES)} (trained agents: --model)")
        entries.append(Entry(n, {**env, "baseline": n}, None, f"baseline:{n}"))
    return entries


def model_entry(path: str, env: Mapping[str, Any], algo: str | None, observes: str = "measured") -> Entry:
    """A trained agent: its training env options without the suite and perturbation keys.

    ``observes="measured"`` (the default) has the agent observe what the servo measures (``obs_measured``): a
    perturbation of the measurement (noise, delay) reaches the agent as it reaches the baseline in the loop;
    ``"true"``: the agent's training setting (the true state unless it trained with ``obs_measured``).
    """
    if not Path(path).is_file():
        raise ConfigError(f"--model {path!r}: file not found")
    policy, agent_env = load_agent(path, algo)
    dropped = {k: agent_env.pop(k) for k in list(agent_env) if k in SUITE_KEYS or k in PERTURBATION_KEYS}
    dropped = {k: v for k, v in dropped.items() if v is not None and v != EnvConfig.__dataclass_fields__[k].default}
    if observes == "measured":
        agent_env["obs_measured"] = True
    p = Path(path)
    if dropped:
        print(f"{PROG}: note: {p}: evaluating at the benchmark's nominal conditions, not the training "
              f"env options {dropped}", file=sys.stderr)
    return Entry(f"{p.parent.name}/{p.stem}", {**agent_env, **env}, policy,
                 f"model:{p.resolve()}:{_file_digest(p, p.parent / 'vecnormalize.pkl', p.parent / STUDENT_FILE, p.parent / ESTIMATOR_FILE)}")


# --------------------------------------------------------------------------- one grid point
def run_point(env_kwargs: Mapping[str, Any], policy: Policy | None, trajectory_seeds: Sequence[int] | None,
              seed: int) -> dict[str, Any]:
    """One episode per trajectory, all in one batched core (:func:`pdr_gym.agents.evaluation.run_episodes`);
    trajectory ``i`` draws its noise and pushes from ``default_rng(seed + i)``. Per-trajectory metrics (SI)."""
    b = run_episodes(env_kwargs, policy, trajectory_seeds, record=False, seed=seed)
    return {"rmse": b.rmse.tolist(), "max_error": b.max_error.tolist(), "steps": b.steps.tolist(),
            "termination": list(b.termination)}


def _display_path(path: str) -> str:
    """``path`` relative to the repository (or the working directory) when it lies inside it."""
    p = Path(path).resolve()
    for root in (configs_dir().parent, Path.cwd()):
        try:
            return str(p.relative_to(root.resolve()))
        except ValueError:
            continue
    return str(path)


# --------------------------------------------------------------------------- the cache
class ResultCache:
    """Append-only JSON-lines file: one record per computed (controller, suite, grid point).

    Unreadable lines (a write cut short by an interrupt) are dropped on load and
    the file is rewritten without them.
    """

    FIELDS = ("key", "rmse", "max_error", "steps", "termination")

    def __init__(self, path: Path, fresh: bool = False) -> None:
        self.path = path
        self.records: dict[str, dict[str, Any]] = {}
        if fresh and path.exists():
            path.unlink()
        if not path.exists():
            return
        text = path.read_text()
        bad = 0
        for line in text.splitlines():
            try:
                rec = json.loads(line)
                if not isinstance(rec, dict) or any(f not in rec for f in self.FIELDS):
                    raise ValueError
            except ValueError:
                bad += 1
                continue
            self.records[rec["key"]] = rec
        if bad or (text and not text.endswith("\n")):
            path.write_text("".join(json.dumps(r) + "\n" for r in self.records.values()))

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def __getitem__(self, key: str) -> dict[str, Any]:
        return self.records[key]

    def put(self, record: dict[str, Any]) -> None:
        self.records[record["key"]] = record
        with self.path.open("a") as fh:
            fh.write(json.dumps(record) + "\n")

    def keep(self, keys: set[str]) -> int:
        """Drop every record but those of ``keys`` (and rewrite the file); returns how many were dropped."""
        stale = [k for k in self.records if k not in keys]
        for k in stale:
            del self.records[k]
        if stale:
            self.path.write_text("".join(json.dumps(r) + "\n" for r in self.records.values()))
        return len(stale)


def point_key(entry: Entry, suite: str, seeds: Sequence[int] | None, seed: int, overrides: Mapping[str, Any]) -> str:
    """Hash of everything a grid point's result depends on (that the benchmark can see)."""
    blob = json.dumps({"cache": CACHE_VERSION, "pdr_gym": pdr_gym.__version__, "controller": entry.ident,
                       "env": entry.env, "suite": suite, "trajectory_seeds": seeds, "seed": seed,
                       "overrides": overrides}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


# --------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    p = ReturningParser(prog=PROG, description=__doc__.split("\n")[0].replace("``", ""),
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        epilog="Metrics, scores and caching: see the module docstring of agents/robustness.py.")
    p.add_argument("--controllers", nargs="*", default=None, metavar="NAME",
                   help=f"baselines to test (default: all of {', '.join(BASELINES)}; none: only --model)")
    p.add_argument("--model", nargs="*", default=[], metavar="ZIP", help="trained agent(s) (.zip) to test too")
    add_algo(p, of="of --model, if its config.yml is missing")
    p.add_argument("--conf", default=str(DEFAULT_CONF), help="sweep definitions (default: configs/robustness/default.yaml)")
    p.add_argument("--n-trajectories", type=int, default=None, help="test random trajectories (default: the config's, 20)")
    p.add_argument("--trajectory", default="both", choices=["paper", "random", "both"], help="trajectory suite(s)")
    p.add_argument("--split", default="test", choices=["test", "validation"],
                   help="trajectories: the held-out test set, for reporting (default), or the validation set, for "
                        "choosing between agents (random trajectories only: the paper trajectory is reported, "
                        "never chosen on)")
    p.add_argument("--threshold", type=float, default=None, help="success threshold on max |error| (m; default: the config's, 0.005)")
    add_seed(p, "noise / push seed", default=None, default_text="the config's, 1234 as pdr-eval")
    add_output(p, "results/robustness", "leaderboard, figures and cache")
    p.add_argument("--agent-observes", default="measured", choices=["measured", "true"],
                   help="what a trained agent observes: the servo's measurement, as the baseline in the loop does "
                        "(default), or the true state (its training setting, if it trained without obs_measured)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    add_no_progress(p)
    p.add_argument("--fresh", action="store_true", help="ignore and overwrite the cache of the output dir")
    p.add_argument("--prune", action="store_true",
                   help="after the run, drop the cache's records of other controllers and settings (a committed cache "
                        "keeps what its leaderboard shows)")
    add_readme(p, "robustness")  # the leaderboard and the graded scores
    return p


def main(argv: list[str] | None = None) -> int:
    return run_cli(_main, argv, PROG)


def _main(argv: list[str] | None) -> int:
    try:
        args = build_parser().parse_args(argv)  # a usage error: run_cli prints it, exit status 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        return _run(args)
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; finished grid points are cached in "
              f"{Path(args.output_dir) / CACHE_NAME}: run again to resume", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    conf = load_config(args.conf)
    sweeps = build_sweeps(conf, args.conf)
    threshold = conf["success_threshold"] if args.threshold is None else args.threshold
    _real(threshold, "--threshold", 0.0, 1.0, lo_open=True)
    n_traj = conf["n_trajectories"] if args.n_trajectories is None else args.n_trajectories
    if n_traj < 1:
        raise PDRError(f"--n-trajectories must be >= 1, got {n_traj}")
    seed = conf["seed"] if args.seed is None else args.seed
    if seed < 0:
        raise PDRError(f"--seed must be >= 0, got {seed}")
    names = list(BASELINES) if args.controllers is None else args.controllers
    entries = baseline_entries(names, conf["env"])
    entries += [model_entry(m, conf["env"], args.algo, args.agent_observes) for m in args.model]
    if not entries:
        raise PDRError("nothing to test: name --controllers and/or --model")
    seen = Counter(e.name for e in entries)
    if any(v > 1 for v in seen.values()):
        raise PDRError(f"controller names must be unique, got {[n for n, v in seen.items() if v > 1]}")
    suites: dict[str, list[int] | None] = {}
    if args.split == "validation":
        suites["validation"] = validation_seeds(n_traj)
    else:
        if args.trajectory in ("paper", "both"):
            suites["paper"] = None
        if args.trajectory in ("random", "both"):
            suites["random"] = test_seeds(n_traj)

    # every grid point of every controller, validated before anything runs
    points = [("nominal", None, {})] + [(f"{sw.category}/{sw.name}/{j}", sw, ov)
                                        for sw in sweeps for j, ov in enumerate(sw.overrides)]
    for e in entries:
        for _, _, ov in points:
            EnvConfig.from_kwargs(**{**e.env, **ov})

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = ResultCache(out / CACHE_NAME, fresh=args.fresh)
    from tqdm.auto import tqdm

    computed = cached = 0
    compute_time = 0.0
    used: set[str] = set()
    records: dict[str, dict[tuple[str, str], dict[str, Any]]] = {e.name: {} for e in entries}
    with tqdm(total=len(entries) * len(suites) * len(points), unit="point", desc=PROG,
              disable=args.no_progress, file=sys.stderr) as bar:
        for e in entries:
            for suite, seeds in suites.items():
                for pid, sw, ov in points:
                    key = point_key(e, suite, seeds, seed, ov)
                    used.add(key)
                    if key in cache:
                        cached += 1
                    else:
                        bar.set_postfix_str(f"{e.name} {suite} {pid}", refresh=False)
                        t0 = time.perf_counter()
                        res = run_point({**e.env, **ov}, e.policy, seeds, seed)
                        cache.put({"key": key, "controller": e.name, "suite": suite, "point": pid, "overrides": ov,
                                   "seed": seed, "seconds": time.perf_counter() - t0, **res})
                        computed += 1
                    records[e.name][(suite, pid)] = cache[key]
                    compute_time += float(cache[key].get("seconds", 0.0))
                    bar.update(1)
    wall = time.perf_counter() - t_start
    if args.prune:
        dropped = cache.keep(used)
        print(f"{PROG}: --prune: dropped {dropped} cached grid points of other controllers or settings", file=sys.stderr)

    report: dict[str, Any] = {
        "benchmark": PROG,
        "config": _display_path(args.conf),
        "config_data": conf,
        "success_threshold": threshold,
        "seed": seed,
        "suites": suites,
        "xscale": {c: {sw.name: sw.xscale for sw in sweeps if sw.category == c} for c in CATEGORIES},
        "run": {"wall_time_s": wall, "computed": computed, "cached": cached, "compute_time_s": compute_time},
        "controllers": {e.name: {"env": e.env, **score_entry(records[e.name], sweeps, list(suites), threshold)}
                        for e in entries},
        # what no controller not told whether a delay is in its commands or its measurements can score (a servo at rest)
        "delay_ceiling": suite_ceiling(conf, suites, threshold),
    }
    table = write_markdown(out / "leaderboard.md", report)
    if args.readme:
        from pdr_gym.agents.results import update_readme

        group = next(iter(next(iter(report["controllers"].values()))["scores"]))
        block = "\n".join([
            f"Generated by `pdr-robustness` ({_display_path(args.conf)}, seed {seed}). Success rate per category:", "",
            table, "", ceiling_note(report["delay_ceiling"]), "", "Graded scores (geometric-mean RMSE / max |error| over each category's swept range, mm; "
            "lower is better; a termination counts as 100 mm):", "", graded_table(report["controllers"], group)])
        update_readme(args.readme, block, "<!-- robustness:begin -->", "<!-- robustness:end -->")
    with (out / "leaderboard.json").open("w") as fh:
        json.dump(report, fh, indent=1, default=str)
    if not args.no_plots:
        for cat in CATEGORIES:
            plot_category(report, cat, out / f"{cat}.png")
    print(f"robustness on {suite_description(suites)}; success: no termination and max |error| < {threshold * 1e3:g} mm")
    print(table)
    print(f"run time {wall:.1f} s ({computed} grid points computed, {cached} cached); "
          f"wrote {out / 'leaderboard.md'}, {out / 'leaderboard.json'}" + ("" if args.no_plots else " and figures"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
