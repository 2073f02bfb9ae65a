"""``pdr-results``: the results table of trained agents against the baselines, over training seeds.

Evaluates every run under the given log folders (``pdr-train`` runs:
``<folder>/<algo>/PDR-Track-v0_<k>/`` with ``config.yml`` and ``best_model.zip``)
on the paper trajectory and on the fixed held-out random trajectories, groups the
runs by algorithm and by whether they learn a residual on a baseline or from
scratch, and reports mean +- std over the training seeds. Writes
``results.md``, ``results.json`` and ``learning_curves.png``::

    pdr-results logs/results logs/results_scratch -o docs/results
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pdr_gym.agents.evaluation import load_agent, run_episodes
from pdr_gym.envs.core import heldout_seeds
from pdr_gym.errors import PDRError

__all__ = ["main", "find_runs"]


def find_runs(folders: list[str], model_name: str) -> list[Path]:
    """Run folders (with ``config.yml`` and the model file) below ``folders``."""
    runs = []
    for f in folders:
        root = Path(f)
        if not root.is_dir():
            raise PDRError(f"log folder {str(root)!r} does not exist")
        runs += sorted(p.parent for p in root.glob(f"*/*/{model_name}") if (p.parent / "config.yml").is_file())
    if not runs:
        raise PDRError(f"no runs with {model_name} and config.yml under {folders}")
    return runs


def _group(conf: dict[str, Any]) -> str:
    kw = conf.get("env_kwargs") or {}
    kind = "from scratch" if "baseline" in kw and kw["baseline"] is None else f"residual on {kw.get('baseline', 'fuzzy')}"
    return f"{conf['algo'].upper()} {kind}"


def _eval_episodes(run: Path) -> int:
    """Episodes per evaluation during training (args.yml of a pdr-train run; 10 by default)."""
    f = run / "args.yml"
    if f.is_file():
        return int((yaml.safe_load(f.read_text()) or {}).get("eval_episodes", 10))
    return 10


def _train_time(run: Path) -> float:
    f = run / "progress.csv"
    if not f.is_file():
        return float("nan")
    import csv

    with f.open() as fh:
        rows = list(csv.DictReader(fh))
    vals = [float(r["time/time_elapsed"]) for r in rows if r.get("time/time_elapsed")]
    return vals[-1] if vals else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pdr-results", description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", help="pdr-train log folders")
    ap.add_argument("--model-name", default="best_model.zip", help="which model of each run (default: best on held-out evaluation)")
    ap.add_argument("--n-trajectories", type=int, default=50)
    ap.add_argument("-o", "--output-dir", default="results/agents")
    args = ap.parse_args(argv)
    try:
        return _run(args)
    except PDRError as exc:
        print(f"pdr-results: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    seeds = heldout_seeds(args.n_trajectories)
    runs = find_runs(args.folders, args.model_name)
    rows: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    curves: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    per_run = []
    for run in runs:
        conf = yaml.safe_load((run / "config.yml").read_text())
        g = _group(conf)
        policy, kw = load_agent(run / args.model_name)
        paper = run_episodes(kw, policy, None, g, record=False)
        rand = run_episodes(kw, policy, seeds, g, record=False)
        rows[g]["paper"].append(paper.rmse[0])
        rows[g]["random"].append(rand.rmse.mean(axis=0))
        rows[g]["paper_fail"].append(int(bool(paper.termination[0])))
        rows[g]["random_fail"].append(sum(1 for r in rand.termination if r))
        rows[g]["time"].append(_train_time(run))
        ev = run / "evaluations.npz"
        if ev.is_file():
            z = np.load(ev)
            curves[g].append((z["timesteps"], z["results"].mean(axis=1)))
        per_run.append({"run": str(run), "group": g, "seed": conf.get("seed"), "paper_rmse": paper.rmse[0].tolist(),
                        "random_rmse": rand.rmse.mean(axis=0).tolist(), "train_time_s": _train_time(run)})
    base = {}
    for name in ("fuzzy", "pd", "computed_torque"):
        b_paper = run_episodes({"baseline": name}, None, None, name, record=False)
        b_rand = run_episodes({"baseline": name}, None, seeds, name, record=False)
        base[name] = {"paper": b_paper.rmse[0], "random": b_rand.rmse.mean(axis=0)}
    fz_p, fz_r = float(base["fuzzy"]["paper"].mean()), float(base["fuzzy"]["random"].mean())

    lines = [
        f"RMSE in mm (per joint, and the mean over the joints), mean +- std over training seeds; "
        f"{args.n_trajectories} held-out random trajectories (seeds {seeds[0]}..{seeds[-1]}); model: {args.model_name}.",
        "",
        "| controller | seeds | paper: d1 / d2 / d3 | paper mean | vs fuzzy | random: d1 / d2 / d3 | random mean | vs fuzzy | train time / seed |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, b in base.items():
        lines.append(f"| {name} | - | {' / '.join(f'{x * 1e3:.3f}' for x in b['paper'])} | {b['paper'].mean() * 1e3:.3f} | "
                     f"{100 * (b['paper'].mean() / fz_p - 1):+.0f} % | {' / '.join(f'{x * 1e3:.3f}' for x in b['random'])} | "
                     f"{b['random'].mean() * 1e3:.3f} | {100 * (b['random'].mean() / fz_r - 1):+.0f} % | - |")
    summary: dict[str, Any] = {"baselines": {k: {kk: vv.tolist() for kk, vv in v.items()} for k, v in base.items()}, "agents": {}}
    for g in sorted(rows):
        r = rows[g]
        P, R = np.array(r["paper"]), np.array(r["random"])
        pm, rm = P.mean(axis=1), R.mean(axis=1)
        lines.append(
            f"| {g} | {len(P)} | {' / '.join(f'{m * 1e3:.3f}+-{s * 1e3:.3f}' for m, s in zip(P.mean(0), P.std(0)))} | "
            f"{pm.mean() * 1e3:.3f} +- {pm.std() * 1e3:.3f} | {100 * (pm.mean() / fz_p - 1):+.0f} % | "
            f"{' / '.join(f'{m * 1e3:.3f}+-{s * 1e3:.3f}' for m, s in zip(R.mean(0), R.std(0)))} | "
            f"{rm.mean() * 1e3:.3f} +- {rm.std() * 1e3:.3f} | {100 * (rm.mean() / fz_r - 1):+.0f} % | "
            f"{np.nanmean(r['time']) / 60:.1f} min |")
        summary["agents"][g] = {"seeds": len(P), "paper_rmse_mean": float(pm.mean()), "paper_rmse_std": float(pm.std()),
                                "random_rmse_mean": float(rm.mean()), "random_rmse_std": float(rm.std()),
                                "paper_reduction_vs_fuzzy": float(1 - pm.mean() / fz_p),
                                "random_reduction_vs_fuzzy": float(1 - rm.mean() / fz_r),
                                "paper_failures": int(sum(r["paper_fail"])), "random_failures": int(sum(r["random_fail"]))}
    summary["runs"] = per_run
    summary["wall_time_s"] = time.perf_counter() - t0
    table = "\n".join(lines)
    print(table)
    (out / "results.md").write_text(table + "\n")
    (out / "results.json").write_text(json.dumps(summary, indent=2))
    _plot_curves(curves, out / "learning_curves.png", baseline_return(_eval_episodes(runs[0])))
    print(f"wrote {out}/results.md, results.json, learning_curves.png")
    return 0


def baseline_return(n_episodes: int) -> float:
    """Mean episode return of the fuzzy baseline alone on pdr-train's evaluation trajectories."""
    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

    venv = PDRTrackSB3VecEnv(num_envs=1, seed=0, trajectory="random", trajectory_seeds=heldout_seeds(n_episodes))
    venv.reset()
    returns, total = [], 0.0
    while len(returns) < n_episodes:
        _, r, done, _ = venv.step(np.zeros((1, 3), np.float32))
        total += float(r[0])
        if done[0]:
            returns.append(total)
            total = 0.0
    return float(np.mean(returns))


def _plot_curves(curves: dict[str, list[tuple[np.ndarray, np.ndarray]]], path: Path,
                 baseline_return: float | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for g, cs in sorted(curves.items()):
        n = min(len(t) for t, _ in cs)
        t = cs[0][0][:n]
        y = np.array([c[1][:n] for c in cs])
        ax.plot(t, y.mean(0), label=f"{g} ({len(cs)} seeds, mean; band: min-max)")
        ax.fill_between(t, y.min(0), y.max(0), alpha=0.2)
    if baseline_return is not None:
        ax.axhline(baseline_return, color="k", ls="--", lw=1, label="fuzzy baseline alone")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("mean evaluation return (held-out trajectories)")
    ax.set_yscale("symlog", linthresh=10)
    ax.set_title("Learning curves: residual on the fuzzy baseline vs from scratch")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
