"""``pdr-results``: trained agents against the baselines on the test trajectories, over training seeds.

The evaluation protocol (three disjoint trajectory sets, :mod:`pdr_gym.envs.core`):
agents train on random trajectories, ``pdr-train`` selects each run's
``best_model.zip`` on the **validation** trajectories, and this command reports
on the **test** trajectories only (:func:`~pdr_gym.envs.core.test_seeds`), which
nothing else looks at, and on the paper trajectory.

For every finished run below the given folders (``pdr-train`` runs
``<folder>/<algo>/PDR-Track-v0_<k>/``: finished = the final model
``PDR-Track-v0.zip`` exists; runs still training are listed and skipped) it
evaluates ``best_model.zip`` (the final model, with a note, if a run has none)
with :func:`pdr_gym.agents.evaluation.run_episodes` on the paper trajectory and on
``--n-trajectories`` test trajectories, and groups the runs by algorithm and by
residual (on a baseline) or from scratch. Per group, over the training seeds:

* the test RMSE: per run the mean over the test trajectories and the joints;
  the interquartile mean (IQM) and the mean across runs, each with a 95 %
  bootstrap confidence interval (:mod:`pdr_gym.agents.stats`; runs resampled
  with replacement, ``--bootstrap-reps`` replicates). A run's scores on the
  test trajectories are one trained policy's, correlated: a replicate resamples
  whole runs (rliable's stratified bootstrap with the runs' scores as one task,
  not stratified per trajectory, which would treat them as independent and give
  too narrow intervals);
* the same on the paper trajectory, and the per-joint means;
* the probability of improvement over the fuzzy baseline, ``P(agent RMSE <
  fuzzy RMSE)`` over the (run, test trajectory) pairs (rliable's definition with
  the trajectories as tasks; the fuzzy baseline is deterministic, one "run"),
  with its bootstrap CI;
* terminations;
* time-to-target: per run, the environment steps and training wall-clock
  seconds (evaluations excluded) until its validation RMSE (``evaluations.npz``)
  first reaches 0.5x and 0.25x the fuzzy baseline's validation RMSE on the same
  validation trajectories, at an evaluation without a termination; median and
  IQM over the seeds that reached it, and how many did (runs whose evaluations
  predate the RMSE record have none).

The baselines (fuzzy, pd, computed_torque) run on the same trajectories.
Outputs in ``-o``: ``results.json`` (everything, in m and s), ``results.md``
(the README tables, mm), ``learning_curves.png``, ``performance_profile.png``.
``--readme FILE`` rewrites the block between ``<!-- results:begin -->`` and
``<!-- results:end -->`` in FILE with the tables; ``--from results.json``
regenerates the tables from a results file without evaluating anything::

    pdr-results logs/protocol/residual logs/protocol/scratch -o docs/results --readme README.md
    pdr-results --from docs/results/results.json --readme README.md
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pdr_gym.agents import stats
from pdr_gym.agents.callbacks import load_evaluations
from pdr_gym.agents.cli import add_output, add_readme, run_cli
from pdr_gym.agents.evaluation import load_agent, run_episodes
from pdr_gym.agents.train import EVAL_SEED
from pdr_gym.envs import ENV_ID
from pdr_gym.envs.core import test_seeds, validation_seeds
from pdr_gym.errors import PDRError

__all__ = ["main", "find_runs", "time_to_target", "render_markdown", "update_readme",
           "README_BEGIN", "README_END", "TARGETS", "BASELINES"]

#: Markers of the generated block in a README.
README_BEGIN = "<!-- results:begin -->"
README_END = "<!-- results:end -->"
#: Time-to-target thresholds, fractions of the fuzzy baseline's validation RMSE.
TARGETS = (0.5, 0.25)
#: Baseline controllers reported beside the agents.
BASELINES = ("fuzzy", "pd", "computed_torque")
#: env_kwargs that do not change what a baseline alone does (the residual's own settings).
_AGENT_ONLY_KEYS = ("baseline", "baseline_kwargs", "residual_scale")


# --------------------------------------------------------------------------- runs
def find_runs(folders: list[str]) -> tuple[list[Path], list[dict[str, str]]]:
    """Finished ``pdr-train`` run folders below ``folders``, and the skipped ones with the reason.

    A run folder has a ``config.yml`` with an ``algo``; it is finished when its final
    model ``<env>.zip`` exists.
    """
    runs: list[Path] = []
    skipped: list[dict[str, str]] = []
    seen: set[Path] = set()
    for f in folders:
        root = Path(f)
        if not root.is_dir():
            raise PDRError(f"log folder {str(root)!r} does not exist")
        for c in sorted(root.rglob("config.yml")):
            run = c.parent
            if run.resolve() in seen:
                continue
            try:
                conf = yaml.safe_load(c.read_text()) or {}
            except (OSError, yaml.YAMLError):
                continue
            if not isinstance(conf, dict) or "algo" not in conf:
                continue  # not a pdr-train run (e.g. a tuning folder's file)
            seen.add(run.resolve())
            if (run / f"{conf.get('env') or ENV_ID}.zip").is_file():
                runs.append(run)
            else:
                skipped.append({"run": str(run), "reason": "not finished (no final model): still training?"})
    return runs, skipped


def _group(conf: dict[str, Any]) -> tuple[str, str, str | None]:
    """(group name, "residual" or "scratch", baseline) of a run."""
    kw = conf.get("env_kwargs") or {}
    env = conf.get("env") or ENV_ID
    task = "" if env == ENV_ID else f" ({env})"  # the v0 groups keep their names
    if "baseline" in kw and kw["baseline"] is None:
        return f"{conf['algo'].upper()} from scratch{task}", "scratch", None
    base = str(kw.get("baseline", "fuzzy"))
    return f"{conf['algo'].upper()} residual on {base}{task}", "residual", base


def _reference_kwargs(kw: dict[str, Any]) -> dict[str, Any]:
    """A run's task without the agent's own settings: what a baseline alone is evaluated on."""
    return {k: v for k, v in kw.items() if k not in _AGENT_ONLY_KEYS and k not in ("trajectory", "trajectory_seeds")}


def _key(kw: dict[str, Any]) -> str:
    return json.dumps(kw, sort_keys=True, default=str)


class _Baselines:
    """Baseline controllers alone, evaluated once per (task, controller, trajectories)."""

    def __init__(self) -> None:
        self._cache: dict[tuple[str, str, tuple[int, ...] | None, int], Any] = {}

    def batch(self, ref_kw: dict[str, Any], name: str, seeds: list[int] | None, seed: int = 1234) -> Any:
        k = (_key(ref_kw), name, None if seeds is None else tuple(seeds), seed)
        if k not in self._cache:
            kw = {**ref_kw, "baseline": name}
            if seeds is None:
                kw["trajectory"] = "paper"
            self._cache[k] = run_episodes(kw, None, seeds, name, record=False, seed=seed)
        return self._cache[k]


def time_to_target(timesteps: np.ndarray, rmse: np.ndarray, target: float, walltime: np.ndarray | None = None,
                   terminated: np.ndarray | None = None) -> dict[str, Any] | None:
    """The first evaluation with validation RMSE ``<= target`` (and no termination): its steps and seconds.

    ``rmse`` is the mean validation RMSE per evaluation (E,). ``None`` if never reached.
    """
    ok = np.asarray(rmse, dtype=float) <= target
    if terminated is not None:
        ok &= np.asarray(terminated) == 0
    hit = np.flatnonzero(ok)
    if hit.size == 0:
        return None
    i = int(hit[0])
    return {"steps": int(timesteps[i]),
            "seconds": float(walltime[i]) if walltime is not None and len(walltime) > i else None,
            "rmse": float(rmse[i])}


def _progress_seconds(run: Path) -> float | None:
    """Training time from progress.csv (includes evaluations): for runs without a walltime record."""
    f = run / "progress.csv"
    if not f.is_file():
        return None
    with f.open() as fh:
        vals = [float(r["time/time_elapsed"]) for r in csv.DictReader(fh) if r.get("time/time_elapsed")]
    return vals[-1] if vals else None


def _evaluate_run(run: Path, model_name: str, seeds: list[int], base: _Baselines,
                  note: Callable[[str], Any]) -> dict[str, Any]:
    conf = yaml.safe_load((run / "config.yml").read_text()) or {}
    env_id = conf.get("env") or ENV_ID
    group, kind, baseline = _group(conf)
    model = run / model_name
    fallback = False
    if not model.is_file():
        model = run / f"{env_id}.zip"
        fallback = True
        note(f"note: {run} has no {model_name}; evaluating its final model {model.name}")
    policy, kw = load_agent(model)
    paper = run_episodes({**kw, "trajectory": "paper"}, policy, None, group, record=False)
    test = run_episodes(kw, policy, seeds, group, record=False)
    ref_kw = _reference_kwargs(kw)
    n_timesteps = conf.get("n_timesteps")
    entry: dict[str, Any] = {
        "run": str(run), "group": group, "algo": conf.get("algo"), "kind": kind, "baseline": baseline,
        "seed": conf.get("seed"), "model": model.name, "model_fallback": fallback,
        "env_kwargs": kw, "n_timesteps": int(n_timesteps) if n_timesteps is not None else None,
        "test_rmse": float(test.rmse.mean()), "test_rmse_joint": test.rmse.mean(axis=0).tolist(),
        "test_rmse_per_trajectory": test.rmse.mean(axis=1).tolist(),
        "test_terminated": sum(1 for r in test.termination if r),
        "paper_rmse": float(paper.rmse[0].mean()), "paper_rmse_joint": paper.rmse[0].tolist(),
        "paper_terminated": int(bool(paper.termination[0])),
    }
    ev = load_evaluations(run)
    curve: dict[str, Any] = {}
    val: dict[str, Any] = {"has_rmse": False}
    ttt: dict[str, Any] | None = None
    train_s = _progress_seconds(run)
    if ev is not None and len(ev.get("timesteps", [])):
        t = np.asarray(ev["timesteps"], dtype=float)
        curve["timesteps"] = t
        curve["returns"] = np.asarray(ev["results"], dtype=float).mean(axis=1)
        n_eval = int(ev["rmse"].shape[1]) if "rmse" in ev else int(np.asarray(ev["results"]).shape[1])
        vseeds = validation_seeds(n_eval)
        fz = base.batch(ref_kw, "fuzzy", vseeds, EVAL_SEED)
        val.update({"n_trajectories": n_eval, "seeds": [vseeds[0], vseeds[-1]],
                    "fuzzy_rmse": float(fz.rmse.mean(axis=1).mean()), "fuzzy_return": float(fz.returns.mean())})
        entry["timesteps_trained"] = int(t[-1])
        if "rmse" in ev:
            r = np.asarray(ev["rmse"], dtype=float).mean(axis=1)
            wall = np.asarray(ev["walltime"], dtype=float) if "walltime" in ev else None
            term = np.asarray(ev["terminated"]) if "terminated" in ev else None
            curve["rmse"] = r
            ok = r if term is None else r[term == 0]
            val.update({"has_rmse": True, "best_rmse": float(ok.min()) if ok.size else None, "final_rmse": float(r[-1])})
            ttt = {f"{frac:g}": time_to_target(t, r, frac * val["fuzzy_rmse"], wall, term) for frac in TARGETS}
            if wall is not None:
                train_s = float(wall[-1])
        val["fuzzy_key"] = _key(ref_kw)
    else:
        entry["timesteps_trained"] = None
    if entry["n_timesteps"] is not None and entry["timesteps_trained"] is not None \
            and entry["timesteps_trained"] < entry["n_timesteps"]:
        note(f"note: {run} trained {entry['timesteps_trained']} of {entry['n_timesteps']} timesteps (interrupted?)")
    entry["train_seconds"] = train_s
    entry["validation"] = val
    entry["time_to_target"] = ttt
    entry["_curve"] = curve
    entry["_ref_kw"] = ref_kw
    entry["_test_scores"] = test.rmse.mean(axis=1)
    return entry


# --------------------------------------------------------------------------- aggregation
def _median_iqm(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "iqm": None}
    return {"median": float(np.median(values)), "iqm": float(stats.iqm(values))}


def _group_summary(runs: list[dict[str, Any]], fuzzy_test: np.ndarray, fuzzy_paper: float,
                   reps: int, seed: int) -> dict[str, Any]:
    X = np.stack([r["_test_scores"] for r in runs])  # (runs, trajectories)
    per_run = X.mean(axis=1)
    paper = np.array([r["paper_rmse"] for r in runs])
    boot: dict[str, Any] = {"reps": reps, "seed": seed, "stratified": False}
    t_iqm, t_mean = stats.interval_estimate(per_run, "iqm", **boot), stats.interval_estimate(per_run, "mean", **boot)
    p_iqm, p_mean = stats.interval_estimate(paper, "iqm", **boot), stats.interval_estimate(paper, "mean", **boot)
    poi = stats.probability_of_improvement_ci(X, fuzzy_test[None, :], lower_is_better=True, **boot)
    ttt: dict[str, Any] = {}
    with_hist = [r for r in runs if r["time_to_target"] is not None]
    for frac in TARGETS:
        k = f"{frac:g}"
        hits = [r["time_to_target"][k] for r in with_hist]
        reached = [h for h in hits if h is not None]
        ttt[k] = {
            "fraction": frac, "seeds": len(with_hist), "reached": len(reached),
            "steps": _median_iqm([h["steps"] for h in reached]),
            "seconds": _median_iqm([h["seconds"] for h in reached if h["seconds"] is not None]),
            "per_run": [None if h is None else {"steps": h["steps"], "seconds": h["seconds"]} for h in hits],
        }
    secs = [r["train_seconds"] for r in runs if r["train_seconds"] is not None]
    first = runs[0]
    return {
        "algo": first["algo"], "kind": first["kind"], "baseline": first["baseline"],
        "seeds": len(runs), "seed_values": [r["seed"] for r in runs],
        "iqm": t_iqm.point, "ci": t_iqm.ci(), "mean": t_mean.point, "mean_ci": t_mean.ci(),
        "test_rmse_joint": np.mean([r["test_rmse_joint"] for r in runs], axis=0).tolist(),
        "vs_fuzzy": t_iqm.point / float(fuzzy_test.mean()) - 1.0,
        "paper_iqm": p_iqm.point, "paper_ci": p_iqm.ci(), "paper_mean": p_mean.point, "paper_mean_ci": p_mean.ci(),
        "paper_rmse_joint": np.mean([r["paper_rmse_joint"] for r in runs], axis=0).tolist(),
        "paper_vs_fuzzy": p_iqm.point / fuzzy_paper - 1.0,
        "prob_improvement": {"p": poi.point, "ci": poi.ci(), "over": "fuzzy"},
        "test_terminated": int(sum(r["test_terminated"] for r in runs)), "test_episodes": int(X.size),
        "paper_terminated": int(sum(r["paper_terminated"] for r in runs)),
        "time_to_target": ttt,
        "budget": {
            "n_timesteps": _median_or_none([r["n_timesteps"] for r in runs]),
            "timesteps_trained": _median_or_none([r["timesteps_trained"] for r in runs]),
            "train_seconds": float(np.median(secs)) if secs else None,
        },
        "model_fallbacks": int(sum(r["model_fallback"] for r in runs)),
        "runs": [r["run"] for r in runs],
        "per_run": [{"run": r["run"], "seed": r["seed"], "model": r["model"], "test_rmse": r["test_rmse"],
                     "paper_rmse": r["paper_rmse"], "test_terminated": r["test_terminated"],
                     "time_to_target": r["time_to_target"]} for r in runs],
    }


def _median_or_none(values: list[Any]) -> int | None:
    v = [x for x in values if x is not None]
    return int(np.median(v)) if v else None


def _curve_matrix(curves: list[dict[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Curves of several runs on a common timestep grid (the union of theirs, up to the shortest)."""
    cs = [c for c in curves if key in c and len(c["timesteps"])]
    if not cs:
        return None
    end = min(c["timesteps"][-1] for c in cs)
    grid = np.unique(np.concatenate([c["timesteps"][c["timesteps"] <= end] for c in cs]))
    return grid, np.stack([np.interp(grid, c["timesteps"], c[key]) for c in cs])


def _iqm_band(Y: np.ndarray, reps: int, seed: int) -> stats.Interval:
    """IQM over the runs (rows) at each timestep (column), with bootstrap bands (whole runs resampled)."""
    return stats.interval_estimate(Y, lambda s: stats.iqm(s, axis=-2), reps=reps, seed=seed, stratified=False)


# --------------------------------------------------------------------------- markdown
def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.3f}"


def _mm_ci(v: float, ci: list[float]) -> str:
    return f"{_mm(v)} [{_mm(ci[0])}, {_mm(ci[1])}]"


def _pct(v: float) -> str:
    return f"{100 * v:+.1f} %"


def _steps(n: float) -> str:
    if n >= 1e6:
        return f"{n / 1e6:.2f}M"
    if n >= 1e3:
        return f"{n / 1e3:.0f}k" if n >= 1e4 else f"{n / 1e3:.1f}k"
    return f"{n:.0f}"


def _duration(s: float | None) -> str:
    if s is None:
        return "? min"
    return f"{s:.0f} s" if s < 60 else f"{s / 60:.1f} min"


def _ttt_cell(t: dict[str, Any]) -> str:
    if t["seeds"] == 0:
        return "n/a"
    if t["reached"] == 0:
        return f"not reached (0/{t['seeds']})"
    return f"{_steps(t['steps']['median'])}, {_duration(t['seconds']['median'])} ({t['reached']}/{t['seeds']})"


def render_markdown(summary: dict[str, Any]) -> str:
    """The results tables (markdown, mm) from a ``results.json`` summary."""
    p = summary["protocol"]
    base = summary["baselines"]
    fz_test, fz_paper = base["fuzzy"]["test_rmse"], base["fuzzy"]["paper_rmse"]
    ts = p["test_seeds"]
    vals = p.get("validation") or {}
    vtxt = ", ".join(f"{n} (seeds {s[0]}..{s[1]})" for n, s in zip(vals.get("n_trajectories", []), vals.get("seeds", [])))
    b = p["bootstrap"]
    lines = [
        (f"Tracking RMSE in mm on {p['n_test']} test trajectories (seeds {ts[0]}..{ts[1]}: used for nothing but this "
        f"table) and on the paper trajectory, for each run's {p['model']} (selected on the validation trajectories"
        f"{': ' + vtxt if vtxt else ''}). Per run: the mean over the trajectories and the three joints; "
        f"IQM and mean across training seeds with {100 * b['confidence']:.0f} % bootstrap CIs "
        f"({b['reps']} replicates, seeds resampled). vs fuzzy: IQM against the fuzzy baseline alone. "
        f"P(better than fuzzy): fraction of (seed, test trajectory) pairs with a lower RMSE than the fuzzy baseline. "
        f"Time to 0.5x / 0.25x fuzzy: median over the seeds that reached it of the training steps and wall-clock "
        f"time (evaluations excluded) until the validation RMSE first fell to that fraction of the fuzzy baseline's "
        f"(reached/seeds). Generated by `pdr-results`."),
        "",
        ("| agent | seeds | test RMSE IQM [95% CI] | test mean [95% CI] | vs fuzzy | P(better than fuzzy) | paper IQM [CI] "
         "| time to 0.5x fuzzy (steps, min) | time to 0.25x | budget/seed |"),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in base.items():
        lines.append(f"| {name} (baseline) | - | {_mm(r['test_rmse'])} | {_mm(r['test_rmse'])} | "
                     f"{_pct(r['test_rmse'] / fz_test - 1)} | - | {_mm(r['paper_rmse'])} | - | - | - |")
    for g, a in summary["agents"].items():
        poi = a["prob_improvement"]
        bud = a["budget"]
        budget = "-" if bud["n_timesteps"] is None else f"{_steps(bud['n_timesteps'])} steps, {_duration(bud['train_seconds'])}"
        lines.append(
            f"| {g} | {a['seeds']} | {_mm_ci(a['iqm'], a['ci'])} | {_mm_ci(a['mean'], a['mean_ci'])} | "
            f"{_pct(a['vs_fuzzy'])} | {poi['p']:.2f} [{poi['ci'][0]:.2f}, {poi['ci'][1]:.2f}] | "
            f"{_mm_ci(a['paper_iqm'], a['paper_ci'])} | {_ttt_cell(a['time_to_target']['0.5'])} | "
            f"{_ttt_cell(a['time_to_target']['0.25'])} | {budget} |")
    lines += [
        "",
        "Per joint (mean over seeds, mm) and terminations (episodes that ended early, over all seeds):",
        "",
        "| controller | seeds | test d1 / d2 / d3 | paper d1 / d2 / d3 | paper vs fuzzy | terminated (test / paper) |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in base.items():
        lines.append(f"| {name} (baseline) | - | {' / '.join(_mm(x) for x in r['test_rmse_joint'])} | "
                     f"{' / '.join(_mm(x) for x in r['paper_rmse_joint'])} | {_pct(r['paper_rmse'] / fz_paper - 1)} | "
                     f"{r['test_terminated']}/{p['n_test']} / {r['paper_terminated']}/1 |")
    for g, a in summary["agents"].items():
        lines.append(f"| {g} | {a['seeds']} | {' / '.join(_mm(x) for x in a['test_rmse_joint'])} | "
                     f"{' / '.join(_mm(x) for x in a['paper_rmse_joint'])} | {_pct(a['paper_vs_fuzzy'])} | "
                     f"{a['test_terminated']}/{a['test_episodes']} / {a['paper_terminated']}/{a['seeds']} |")
    return "\n".join(lines) + "\n"


def _readme_block(path: str | Path, begin: str = README_BEGIN, end: str = README_END) -> tuple[str, int, int]:
    """The text of ``path`` and the span between its markers; :class:`PDRError` unless it has them once each, in order."""
    f = Path(path)
    if not f.is_file():
        raise PDRError(f"--readme: {str(f)!r} does not exist")
    text = f.read_text()
    if text.count(begin) != 1 or text.count(end) != 1 or text.index(end) < text.index(begin):
        raise PDRError(f"--readme: {str(f)!r} must contain {begin} and then {end}, once each")
    return text, text.index(begin) + len(begin), text.index(end)


def update_readme(path: str | Path, markdown: str, begin: str = README_BEGIN, end: str = README_END) -> bool:
    """Replace the text between the markers (default :data:`README_BEGIN`, :data:`README_END`) in ``path``;
    True if it changed.

    Everything outside the markers is kept as it is; the block becomes a newline,
    the markdown, and a newline.
    """
    text, i, j = _readme_block(path, begin, end)
    f = Path(path)
    new = text[:i] + "\n" + markdown.rstrip("\n") + "\n" + text[j:]
    if new == text:
        return False
    f.write_text(new)
    return True


# --------------------------------------------------------------------------- figures
def _plot_learning_curves(groups: dict[str, list[dict[str, Any]]], fuzzy_val: dict[int, dict[str, float]],
                          path: Path, reps: int, seed: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_r, ax_g) = plt.subplots(1, 2, figsize=(13, 4.8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (g, runs) in zip(colors * 4, sorted(groups.items())):
        curves = [r["_curve"] for r in runs]
        for ax, key, scale in ((ax_r, "rmse", 1e3), (ax_g, "returns", 1.0)):
            m = _curve_matrix(curves, key)
            if m is None:
                continue
            t, Y = m
            band = _iqm_band(Y * scale, reps, seed)
            ax.plot(t, band.point, color=c, label=f"{g} ({len(Y)} seeds)")
            ax.fill_between(t, band.low, band.high, color=c, alpha=0.2, lw=0)
    for n, fz in sorted(fuzzy_val.items()):
        lab = f"fuzzy baseline ({n} validation trajectories)"
        ax_r.axhline(1e3 * fz["rmse"], color="k", ls="--", lw=1, label=lab)
        ax_g.axhline(fz["return"], color="k", ls="--", lw=1, label=lab)
        for frac in TARGETS:
            ax_r.axhline(1e3 * frac * fz["rmse"], color="0.5", ls=":", lw=0.8)
    ax_r.set_yscale("log")
    ax_r.set_ylabel("validation RMSE (mm; IQM over seeds, 95 % CI)")
    ax_r.set_title("Validation RMSE (dotted: 0.5x and 0.25x fuzzy)")
    ax_g.set_yscale("symlog", linthresh=10)
    ax_g.set_ylabel("validation return (IQM over seeds, 95 % CI)")
    ax_g.set_title("Validation episode return")
    for ax in (ax_r, ax_g):
        ax.set_xlabel("timesteps")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_profiles(profile: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tau = 1e3 * np.asarray(profile["tau"])
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for c, (g, p) in zip(colors * 4, profile["agents"].items()):
        ax.plot(tau, p["fraction"], color=c, label=g, drawstyle="steps-post")
        ax.fill_between(tau, p["low"], p["high"], color=c, alpha=0.2, lw=0, step="post")
    for ls, (name, frac) in zip(("--", "-.", ":"), profile["baselines"].items()):
        ax.plot(tau, frac, color="k", ls=ls, lw=1, label=f"{name} (baseline)", drawstyle="steps-post")
    ax.set_xscale("log")
    ax.set_xlabel(r"RMSE threshold $\tau$ (mm)")
    ax.set_ylabel(r"fraction of test trajectories with RMSE $\leq \tau$")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title("Performance profiles on the test trajectories (all seeds; 95 % CI)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pdr-results", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Examples:\n  pdr-results logs/protocol/residual logs/protocol/scratch -o docs/results "
                                        "--readme README.md\n  pdr-results --from docs/results/results.json --readme README.md")
    ap.add_argument("folders", nargs="*", help="pdr-train log folders (searched recursively for run folders)")
    ap.add_argument("--model-name", default="best_model.zip",
                    help="model file of each run (default: %(default)s, the best on the validation trajectories; "
                         "the final model if a run has none)")
    ap.add_argument("--n-trajectories", type=int, default=50, help="test trajectories (default: %(default)s)")
    ap.add_argument("--bootstrap-reps", type=int, default=stats.DEFAULT_REPS,
                    help="bootstrap replicates of the confidence intervals (default: %(default)s)")
    ap.add_argument("--bootstrap-seed", type=int, default=0, help="seed of the bootstrap (default: %(default)s)")
    add_output(ap, None, "where results.json, results.md and the figures go",
               "results/agents; with --from, only results.md is rewritten, and only if given")
    add_readme(ap, "results")  # the tables
    ap.add_argument("--from", dest="from_json", default=None, metavar="RESULTS_JSON",
                    help="regenerate the tables from this results.json (no evaluation; no folders)")
    return ap


def main(argv: list[str] | None = None) -> int:
    return run_cli(_main, argv, "pdr-results")


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = build_parser()
    args = ap.parse_args(argv)
    if args.from_json is not None and args.folders:
        ap.error("give log folders or --from, not both")
    if args.from_json is None and not args.folders:
        ap.error("give log folders to evaluate, or --from RESULTS_JSON")
    if args.n_trajectories < 1:
        ap.error("--n-trajectories must be >= 1")
    if args.bootstrap_reps < 1:
        ap.error("--bootstrap-reps must be >= 1")
    if args.from_json is not None:
        return _regenerate(args)
    return _run(args, argv)


def _regenerate(args: argparse.Namespace) -> int:
    f = Path(args.from_json)
    try:
        summary = json.loads(f.read_text())
        md = render_markdown(summary)
    except FileNotFoundError:
        raise PDRError(f"--from: {str(f)!r} does not exist") from None
    except (json.JSONDecodeError, KeyError, TypeError, IndexError) as exc:
        raise PDRError(f"--from: {str(f)!r} is not a pdr-results results.json ({type(exc).__name__}: {exc})") from None
    if args.output_dir is not None:
        out = Path(args.output_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.md").write_text(md)
        print(f"wrote {out / 'results.md'}")
    if args.readme is not None:
        changed = update_readme(args.readme, md)
        print(f"{'updated' if changed else 'unchanged'}: {args.readme}")
    else:
        print(md, end="")
    return 0


def _run(args: argparse.Namespace, argv: list[str]) -> int:
    from tqdm.auto import tqdm

    t0 = time.perf_counter()
    if args.readme is not None:  # fail before the evaluations, not after
        _readme_block(args.readme)
    seeds = test_seeds(args.n_trajectories)
    runs, skipped = find_runs(args.folders)
    for s in skipped:
        print(f"skipped {s['run']}: {s['reason']}", file=sys.stderr)
    if not runs:
        raise PDRError(f"no finished pdr-train runs under {args.folders}")
    out = Path(args.output_dir or "results/agents")
    out.mkdir(parents=True, exist_ok=True)
    base = _Baselines()
    entries: list[dict[str, Any]] = []
    bar = tqdm(runs, desc="pdr-results: runs", unit="run")
    for run in bar:
        bar.set_postfix_str(f"{run.parent.name}/{run.name}")
        try:
            entries.append(_evaluate_run(run, args.model_name, seeds, base, bar.write))
        except (PDRError, OSError, ValueError, KeyError, TypeError, RuntimeError) as exc:
            bar.write(f"skipped {run}: evaluation failed: {type(exc).__name__}: {exc}")
            skipped.append({"run": str(run), "reason": f"evaluation failed: {type(exc).__name__}: {exc}"})
    bar.close()
    if not entries:
        raise PDRError("no run could be evaluated")

    # the baselines on the runs' task (the default task if they differ)
    ref_keys = {_key(e["_ref_kw"]) for e in entries}
    common_kw = entries[0]["_ref_kw"] if len(ref_keys) == 1 else {}
    if len(ref_keys) > 1:
        print("warning: the runs were trained on different tasks (env_kwargs); the baselines table uses the default "
              "task, each group is compared with the fuzzy baseline on its own", file=sys.stderr)
    baselines: dict[str, Any] = {}
    for name in BASELINES:
        bp, bt = base.batch(common_kw, name, None), base.batch(common_kw, name, seeds)
        baselines[name] = {
            "test_rmse": float(bt.rmse.mean()), "test_rmse_joint": bt.rmse.mean(axis=0).tolist(),
            "test_rmse_per_trajectory": bt.rmse.mean(axis=1).tolist(),
            "test_terminated": sum(1 for r in bt.termination if r),
            "paper_rmse": float(bp.rmse[0].mean()), "paper_rmse_joint": bp.rmse[0].tolist(),
            "paper_terminated": int(bool(bp.termination[0])), "env_kwargs": common_kw,
        }

    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for e in entries:
        groups[e["group"]].append(e)
    agents: dict[str, Any] = {}
    profile_scores: dict[str, np.ndarray] = {}
    for g in sorted(groups):
        rs = sorted(groups[g], key=lambda e: (e["seed"] is None, e["seed"], e["run"]))
        groups[g] = rs
        gkeys = {_key(e["_ref_kw"]) for e in rs}
        if len(gkeys) > 1:
            print(f"warning: the runs of {g} were trained on different tasks; comparing with the fuzzy baseline "
                  f"on the first run's", file=sys.stderr)
        ref_kw = rs[0]["_ref_kw"]
        fz_t, fz_p = base.batch(ref_kw, "fuzzy", seeds), base.batch(ref_kw, "fuzzy", None)
        a = _group_summary(rs, fz_t.rmse.mean(axis=1), float(fz_p.rmse[0].mean()), args.bootstrap_reps,
                           args.bootstrap_seed)
        a["fuzzy_test_rmse"] = float(fz_t.rmse.mean())
        a["mixed_env_kwargs"] = len(gkeys) > 1
        agents[g] = a
        profile_scores[g] = np.stack([e["_test_scores"] for e in rs])

    # performance profiles on the test trajectories
    allv = np.concatenate([v.ravel() for v in profile_scores.values()]
                          + [np.asarray(b["test_rmse_per_trajectory"]) for b in baselines.values()])
    allv = allv[allv > 0]
    tau = np.geomspace(allv.min() / 1.25, allv.max() * 1.25, 120) if allv.size else np.geomspace(1e-6, 1e-2, 120)
    profile: dict[str, Any] = {"tau": tau.tolist(), "agents": {}, "baselines": {}}
    for g, X in profile_scores.items():
        iv = stats.performance_profile(X, tau, reps=args.bootstrap_reps, seed=args.bootstrap_seed, stratified=False)
        profile["agents"][g] = {"fraction": iv.point, "low": iv.low, "high": iv.high}
    for name, b in baselines.items():
        profile["baselines"][name] = stats.score_distribution(np.asarray(b["test_rmse_per_trajectory"])[None, :], tau)

    # validation: the fuzzy baseline on each validation set the runs used
    # (on the runs' common task; with mixed tasks, the first run's of each validation set size)
    fuzzy_val: dict[int, dict[str, float]] = {}
    with_val = [e["validation"] for e in entries if "n_trajectories" in e["validation"]]
    for v in sorted(with_val, key=lambda v: v["fuzzy_key"] != _key(common_kw)):
        fuzzy_val.setdefault(v["n_trajectories"], {"rmse": v["fuzzy_rmse"], "return": v["fuzzy_return"]})
    vsets = sorted({(e["validation"]["n_trajectories"], tuple(e["validation"]["seeds"]))
                    for e in entries if "n_trajectories" in e["validation"]})

    runs_json = []
    for e in entries:
        r = {k: v for k, v in e.items() if not k.startswith("_")}
        r["validation"] = {k: v for k, v in r["validation"].items() if k != "fuzzy_key"}
        runs_json.append(r)
    summary: dict[str, Any] = {
        "protocol": {
            "n_test": len(seeds), "test_seeds": [seeds[0], seeds[-1]],
            "validation": {"n_trajectories": [n for n, _ in vsets], "seeds": [list(s) for _, s in vsets]},
            "model": args.model_name, "units": {"rmse": "m", "time": "s"},
            "rmse": "per run: RMSE over every plant step, mean over the trajectories and the 3 joints",
            "bootstrap": {"reps": args.bootstrap_reps, "seed": args.bootstrap_seed, "confidence": 0.95,
                          "resampling": "runs (seeds) with replacement, each run's scores on all trajectories together"},
            "time_to_target": {"fractions_of_fuzzy_validation_rmse": list(TARGETS),
                               "statistics": "median and IQM over the seeds that reached the target"},
        },
        "command": ["pdr-results", *argv],
        "baselines": baselines,
        "agents": agents,
        "performance_profile": profile,
        "runs": runs_json,
        "skipped": skipped,
    }
    md = render_markdown(summary)
    _plot_learning_curves(groups, fuzzy_val, out / "learning_curves.png", args.bootstrap_reps, args.bootstrap_seed)
    _plot_profiles(profile, out / "performance_profile.png")
    summary["wall_time_s"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    (out / "results.md").write_text(md)
    print(md, end="")
    print(f"wrote {out}/results.json, results.md, learning_curves.png, performance_profile.png")
    if args.readme is not None:
        changed = update_readme(args.readme, md)
        print(f"{'updated' if changed else 'unchanged'}: {args.readme}")
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


if __name__ == "__main__":
    raise SystemExit(main())
