"""``pdr-eval``: evaluate baselines and trained agents on the paper trajectory and test-set random ones.

The project's main job. By default it runs the paper's fuzzy controller on
Table 1's trajectory, prints per-joint RMSE, max error and control effort,
and writes ``metrics.json`` and the figures of the paper's Figs 10-13::

    pdr-eval                                          # fuzzy on the paper trajectory
    pdr-eval --controllers fuzzy pd computed_torque   # the three baselines side by side
    pdr-eval --trajectory random --n-trajectories 50  # test random trajectories
    pdr-eval --model logs/sac/PDR-Track-v0_1/best_model.zip   # a trained residual agent beside the baselines
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from pdr_gym.agents.cli import add_algo, add_device, add_env_kwargs, add_no_progress, add_output, run_cli
from pdr_gym.agents.evaluation import EpisodeBatch, load_agent, run_episodes, summarize
from pdr_gym.controllers import CONTROLLER_NAMES
from pdr_gym.envs.core import test_seeds
from pdr_gym.errors import PDRError

__all__ = ["main", "build_parser", "parse_env_kwargs"]

PROG = "pdr-eval"

#: The baselines ``--controllers`` accepts: the controller registry's names.
CONTROLLER_CHOICES = CONTROLLER_NAMES


def parse_env_kwargs(items: list[str] | None) -> dict[str, Any]:
    """rl-zoo style ``key:value`` pairs (values read as YAML), or one YAML/JSON mapping (see pdr_gym.agents.common)."""
    from pdr_gym.agents.common import parse_env_kwargs as _parse

    try:
        return _parse(list(items or []))
    except ValueError as exc:
        raise PDRError(f"--env-kwargs: {exc}") from None


def _table(rows: list[tuple[str, dict[str, Any]]], title: str) -> str:
    lines = [f"### {title}", "",
             "| controller | RMSE d1 (mm) | RMSE d2 (mm) | RMSE d3 (mm) | max d1 (mm) | max d2 (mm) | max d3 (mm) | effort (N^2 s) | episodes | failed |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in rows:
        rm = s["rmse"]
        if s["episodes"] > 1:
            rm_s = [f"{m * 1e3:.3f} +- {sd * 1e3:.3f}" for m, sd in zip(rm, s["rmse_std"])]
        else:
            rm_s = [f"{m * 1e3:.3f}" for m in rm]
        mx = [f"{m * 1e3:.3f}" for m in s["max_error"]]
        lines.append(f"| {name} | " + " | ".join(rm_s) + " | " + " | ".join(mx)
                     + f" | {sum(s['effort']):.0f} | {s['episodes']} | {s['terminated']} |")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controllers", nargs="+", default=None, choices=CONTROLLER_CHOICES,
                   help="baseline controllers to evaluate (default: fuzzy; with --model: all three)")
    p.add_argument("--model", nargs="+", default=[], help="trained agent(s) (.zip), evaluated beside the baselines")
    add_algo(p, of="of --model, if its config.yml is missing")
    p.add_argument("--trajectory", default="paper", choices=["paper", "random", "both"])
    p.add_argument("--n-trajectories", type=int, default=50, help="number of test random trajectories")
    add_env_kwargs(p, "of every controller and agent (--controllers and --trajectory choose baseline and trajectory)")
    add_output(p, "results/eval", "where metrics.json and the figures go")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    add_no_progress(p, "no progress bars")
    add_device(p, "cpu")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (a PDRError: ``pdr-eval: error: ...``, 2; argparse's usage errors exit 2)."""
    return run_cli(_main, argv, PROG)


def _main(argv: list[str] | None) -> int:
    return _run(build_parser().parse_args(argv))


#: Options of an agent's training env that describe how it was trained, not the task it is evaluated on.
TRAINING_ONLY = ("randomize", "pushes", "randomize_mode")


def _run(args: argparse.Namespace) -> int:
    if args.n_trajectories < 1:
        raise PDRError(f"--n-trajectories must be >= 1, got {args.n_trajectories}")
    env_kwargs = dict(args.env_kwargs)  # parsed by the shared --env-kwargs action
    for forbidden in ("baseline", "trajectory"):
        if forbidden in env_kwargs:
            raise PDRError(f"--env-kwargs {forbidden}: use --controllers / --trajectory instead")
    controllers = args.controllers or (list(CONTROLLER_CHOICES) if args.model else ["fuzzy"])
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    progress = not args.no_progress
    agents = []
    for m in args.model:
        policy, agent_kwargs = load_agent(m, args.algo, args.device)
        # the training conditions (per-episode randomisation, pushes) are not the task: evaluated without them
        # unless given here, as the baselines are
        dropped = {k: agent_kwargs.pop(k) for k in TRAINING_ONLY if agent_kwargs.get(k) is not None}
        if dropped:
            print(f"pdr-eval: note: {m}: evaluated without its training conditions {sorted(dropped)} "
                  "(give them with --env-kwargs to evaluate under them)", file=sys.stderr)
        kw = {**agent_kwargs, **env_kwargs}
        kw.pop("trajectory", None)
        kw.pop("trajectory_seeds", None)
        agents.append((Path(m).parent.name + "/" + Path(m).stem, policy, kw))
    suites = ["paper", "random"] if args.trajectory == "both" else [args.trajectory]
    metrics: dict[str, Any] = {"env_kwargs": env_kwargs, "suites": {}}
    t0 = time.perf_counter()
    for suite in suites:
        seeds = None if suite == "paper" else test_seeds(args.n_trajectories)
        batches: list[EpisodeBatch] = []
        for name in controllers:
            batches.append(run_episodes({**env_kwargs, "baseline": name}, None, seeds, name, progress=progress))
        for name, policy, kw in agents:
            batches.append(run_episodes(kw, policy, seeds, name, progress=progress))
        rows = [(b.name, summarize(b)) for b in batches]
        metrics["suites"][suite] = {
            "trajectory_seeds": seeds,
            "results": {name: s for name, s in rows},
        }
        title = "paper trajectory (Table 1)" if suite == "paper" else f"{len(seeds)} test random trajectories"
        print(_table(rows, title))
        print()
        if not args.no_plots:
            _figures(batches, out, suite)
    metrics["wall_time_s"] = time.perf_counter() - t0
    with (out / "metrics.json").open("w") as fh:
        json.dump(metrics, fh, indent=2)
    print(f"wrote {out / 'metrics.json'}" + ("" if args.no_plots else f" and figures in {out}/"))
    return 0


def _figures(batches: list[EpisodeBatch], out: Path, suite: str) -> None:
    from pdr_gym.agents.plots import plot_joint_tracking, plot_path_3d, plot_rmse_bars, plot_robot, plot_tracking_errors

    if suite == "paper":
        plot_robot(batches[0], out / "robot.png")
        plot_joint_tracking(batches, out / "paper_joint_tracking.png")
        plot_tracking_errors(batches, out / "paper_tracking_errors.png")
        plot_path_3d(batches, out / "paper_path_3d.png")
    else:
        plot_joint_tracking(batches, out / "random_joint_tracking_ep0.png")
        plot_tracking_errors(batches, out / "random_tracking_errors_ep0.png")
        rows = [(b.name, b.rmse.mean(axis=0), b.rmse.std(axis=0)) for b in batches]
        plot_rmse_bars(rows, out / "random_rmse.png", f"RMSE over {batches[0].n} test random trajectories")


if __name__ == "__main__":
    raise SystemExit(main())
