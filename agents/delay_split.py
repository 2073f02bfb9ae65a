"""What no controller can score in the delay category: a command delay and a measurement delay of the same length
look the same to it (issue #15).

    python -m pdr_gym.agents.delay_split --split validation --n-trajectories 10 -o bound.json

The servo loop under a command delay ``D`` (the plant acts on ``u(t - D)``, the controller measures ``x(t)``) and
under a measurement delay ``D`` (the plant acts on ``u(t)``, the controller measures ``x(t - D)``) hands every
controller the same measurements when the servo starts at rest (``servo_start="holding"``): in both the measured
signal is the plant's response to the commands ``D`` earlier, so the commands, and the measurements, are the same
sample for sample (tested in ``tests/test_delay_split.py``). What differs is the true position: with ``y`` that
common measurement, the command-delayed plant is at ``x(t) = y(t)`` and the measurement-delayed one at
``x(t - D) = y(t)``. For every ``t`` in ``[D, T]`` the two tracking errors are ``r(t) - y(t)`` and
``r(t - D) - y(t)``, so the larger is at least ``|r(t) - r(t - D)| / 2`` whatever the controller does. Where
``max_t |r_j(t) - r_j(t - D)| >= 2 x success_threshold`` (the grid's 5 mm: 10 mm), at most one of the two grid
points passes; :func:`category_bound` counts what is left.

With ``servo_start="unloaded"`` (v0, v1, and the leaderboard's env) the two differ in the first ``D``: under a command
delay the robot falls until the first command arrives, under a measurement delay it holds. A controller that tells
the two apart there and remembers it is not bound by this count (none of the laws or agents so far does).
"""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.splits import test_seeds, validation_seeds
from pdr_gym.errors import ConfigError
from pdr_gym.trajectory import ViaPointTrajectory, paper_trajectory, random_trajectory

__all__ = ["reference_shift", "category_bound", "trajectories", "suite_ceiling", "main"]


def reference_shift(trajectory: ViaPointTrajectory, delay_steps: Sequence[int], dt: float) -> NDArray[np.float64]:
    """``max_j max_{t in [D, T]} |r_j(t) - r_j(t - D)|`` (m) for each delay ``D = k dt`` of ``delay_steps`` (plant
    steps; ``dt`` in s), on the plant-step grid ``t = 0, dt, ..., T``: twice the least error (over the two delay
    grid points) any controller can reach at that delay."""
    n = int(round(trajectory.duration / dt))
    r, _, _ = trajectory.evaluate(np.arange(n + 1) * dt)
    out = np.zeros(len(delay_steps))
    for i, k in enumerate(delay_steps):
        k = int(k)
        if k < 0:
            raise ConfigError(f"delay_steps must be >= 0 plant steps, got {k}")
        if 0 < k <= n:
            out[i] = np.max(np.abs(r[k:] - r[:-k]))
        elif k > n:
            out[i] = np.max(np.abs(r - r[0]))
    return out


def category_bound(trajectories: Sequence[ViaPointTrajectory], measurement: Sequence[float], command: Sequence[float],
                   threshold: float, dt: float = 1e-3) -> dict:
    """The highest delay-category score (the fraction of successful pairs over the measurement- and the
    command-delay sweeps, delays in s, rounded to plant steps of ``dt`` s as the servo rounds them) that a
    controller not told which of the two delays it faces can reach under ``servo_start="holding"``: a delay in both
    sweeps counts 2 per trajectory where :func:`reference_shift` is below ``2 threshold`` (m) and 1 where it is not;
    a delay in one sweep only counts 1."""
    if isinstance(threshold, bool) or not isinstance(threshold, (int, float)) or not threshold > 0:
        raise ConfigError(f"threshold must be a number > 0 m, got {threshold!r}")
    meas = [int(round(d / dt)) for d in measurement]
    cmd = [int(round(d / dt)) for d in command]
    steps = sorted(set(meas) | set(cmd))
    shifts = np.array([reference_shift(t, steps, dt) for t in trajectories])  # (n_traj, n_delays), m
    both = shifts < 2.0 * threshold
    # per (trajectory, delay): how many of its grid points (0, 1 or 2 sweeps hold it) can pass at most
    in_both = np.array([k in meas and k in cmd for k in steps])
    mult = np.array([meas.count(k) + cmd.count(k) for k in steps])  # grid points at this delay
    possible = np.where(in_both & ~both, mult - 1, mult)
    total = len(meas) + len(cmd)
    return {"delays_s": [k * dt for k in steps], "threshold_m": float(threshold),
            "reference_shift_mm": np.round(shifts * 1e3, 3).tolist(), "both_can_pass": (both | ~in_both).tolist(),
            "bound": float(possible.sum() / (total * len(trajectories))),
            "bound_per_trajectory": (possible.sum(axis=1) / total).tolist()}


def _suite_trajectories(suites: dict[str, list[int] | None], cfg: EnvConfig) -> list[ViaPointTrajectory]:
    """The trajectories of ``pdr-robustness``'s ``suites`` (``None``: the paper trajectory; else random-trajectory
    seeds), with ``cfg``'s via points and segment time."""
    trajs: list[ViaPointTrajectory] = []
    for seeds in suites.values():
        if seeds is None:
            trajs.append(paper_trajectory(cfg.params))  # type: ignore[arg-type]
        else:
            trajs += [random_trajectory(np.random.default_rng(s), cfg.n_via_points, cfg.params,  # type: ignore[arg-type]
                                        cfg.segment_time) for s in seeds]
    return trajs


def trajectories(split: str, n: int, config: EnvConfig | None = None) -> tuple[list[str], list[ViaPointTrajectory]]:
    """The paper trajectory and the first ``n`` random trajectories of ``split`` ("validation" or "test"), with the
    env's defaults (or ``config``'s) for their via points and segment time, as ``pdr-robustness`` runs them."""
    if split not in ("validation", "test"):
        raise ConfigError(f"split must be 'validation' or 'test', got {split!r}")
    seeds = validation_seeds(n) if split == "validation" else test_seeds(n)
    return ["paper"] + [str(s) for s in seeds], _suite_trajectories({"paper": None, split: seeds}, config or EnvConfig())


def suite_ceiling(conf: dict, suites: dict[str, list[int] | None], threshold: float) -> float:
    """:func:`category_bound` over the trajectories of ``pdr-robustness``'s ``suites`` (``None``: the paper
    trajectory; else random-trajectory seeds) for the grid ``conf`` (a loaded robustness config) at ``threshold`` (m)."""
    trajs = _suite_trajectories(suites, EnvConfig.from_kwargs(**conf["env"]))
    return float(category_bound(trajs, conf["delay"]["measurement"], conf["delay"]["command"], threshold)["bound"])


def main(argv: Sequence[str] | None = None) -> int:
    from pdr_gym.agents.robustness_grid import DEFAULT_CONF, load_config

    p = argparse.ArgumentParser(prog="python -m pdr_gym.agents.delay_split", description=__doc__.split("\n\n")[0])
    p.add_argument("--conf", default=str(DEFAULT_CONF), help="robustness grid (default: configs/robustness/default.yaml)")
    p.add_argument("--split", default="validation", choices=["validation", "test"])
    p.add_argument("--n-trajectories", type=int, default=None, help="random trajectories (default: the grid's)")
    p.add_argument("-o", "--output", default=None, help="write the bound as JSON here")
    args = p.parse_args(argv)
    grid = load_config(args.conf)
    n = grid["n_trajectories"] if args.n_trajectories is None else args.n_trajectories
    names, trajs = trajectories(args.split, n)
    out = category_bound(trajs, grid["delay"]["measurement"], grid["delay"]["command"], grid["success_threshold"])
    out.update(split=args.split, trajectories=names)
    print(f"delay category, {args.split} ({len(names)} trajectories, the paper's first): at most {out['bound']:.3f} "
          f"for a controller not told the split (servo_start='holding')")
    for name, row, ok in zip(names, out["reference_shift_mm"], out["both_can_pass"]):
        last = max((d for d, b in zip(out["delays_s"], ok) if b), default=0.0)
        print(f"  {name:>8}: both sweeps can pass up to {last * 1e3:.0f} ms; max |r(t) - r(t - D)| at 40 ms {row[-1]:.1f} mm")
    if args.output:
        Path(args.output).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
