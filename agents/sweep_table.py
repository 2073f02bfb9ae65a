"""The table of a ``pdr-sweep``, built from its study alone (``--gather`` prints it on any machine).

Per seed: the job's done trial (else its latest attempt), its per-joint test RMSEs on
the paper trajectory and the test random trajectories, terminations, training time,
or why it is not done (failed, interrupted, running, lost, not started); then the
mean +- std over the done seeds and the baseline controller alone on the same task.
``sweep.md`` and ``sweep.json`` are replaced whole (several workers may write them).
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from pdr_gym.agents.sweep_queue import _BASELINE_ATTR, _RESULT_KEYS, _SEEDS_ATTR, SETTINGS_ATTR, _host, _job_seed
from pdr_gym.envs.core import test_seeds

__all__ = ["gather"]


def gather(study: optuna.Study) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, Any] | None]:
    """The sweep's settings, one record per seed (its done trial, else its latest attempt), the baseline."""
    settings = study.user_attrs[SETTINGS_ATTR]
    seeds = list(study.user_attrs.get(_SEEDS_ATTR) or [])
    trials = study.get_trials(deepcopy=False)
    records = []
    for s in seeds:
        mine = sorted((t for t in trials if _job_seed(t) == s), key=lambda t: t.number)
        done = [t for t in mine if t.state == TrialState.COMPLETE]
        if not mine:
            records.append({"seed": s, "status": "not started"})
            continue
        t = done[0] if done else mine[-1]
        r = {k: v for k, v in t.user_attrs.items() if v is not None}
        r["seed"] = s
        last = r.get("status")
        if done:
            status = "done"
        elif t.state == TrialState.RUNNING:
            status = "running"
        elif last == "running":  # its worker died; it is (or will be) run again
            status = "lost"
        elif t.state == TrialState.WAITING and last not in ("interrupted", "failed"):
            status = "not started"
        else:
            status = last or "failed"
        r["status"] = status
        r["trials"] = [x.number for x in mine]
        if len(done) > 1:  # never expected: reported, not hidden
            r["completed_trials"] = [x.number for x in done]
        if status not in ("done",):
            for k in _RESULT_KEYS:
                r.pop(k, None)
        records.append(r)
    return settings, records, study.user_attrs.get(_BASELINE_ATTR)


def _mm(v: Any) -> str:
    return " / ".join(f"{x * 1e3:.3f}" for x in v)


def _pm(m: np.ndarray, s: np.ndarray) -> str:
    return " / ".join(f"{a * 1e3:.3f} +- {b * 1e3:.3f}" for a, b in zip(m, s))


def _table(settings: dict[str, Any], results: list[dict[str, Any]], baseline: dict[str, Any] | None,
           seeds: list[int]) -> tuple[str, dict[str, Any]]:
    ok = [r for r in results if r["status"] == "done"]
    lines = [
        f"{settings['algo'].upper()} over training seeds {' '.join(str(r['seed']) for r in results)}: RMSE in mm "
        f"(per joint d1 / d2 / d3, and the mean over the joints); paper trajectory and {len(seeds)} test random "
        f"trajectories (seeds {seeds[0]}..{seeds[-1]}, mean over them); model: {settings['model_name']}.",
        "",
        "| seed | run | paper: d1 / d2 / d3 | paper mean | random: d1 / d2 / d3 | random mean | ended early (paper, random) | train time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if r["status"] == "done":
            where = r["run_dir"] + (f" ({r['host']})" if r.get("host") and r["host"] != _host() else "")
            lines.append(f"| {r['seed']} | {where}{' (' + r['note'] + ')' if r.get('note') else ''} | "
                         f"{_mm(r['paper_rmse'])} | {np.mean(r['paper_rmse']) * 1e3:.3f} | {_mm(r['random_rmse'])} | "
                         f"{np.mean(r['random_rmse']) * 1e3:.3f} | {r.get('paper_terminated') or 0}, {r['random_terminated']} | "
                         f"{r['wall_time_s'] / 60:.1f} min |")
        else:
            why = r["status"].upper() + (f" (exit {r['returncode']})" if r.get("returncode") is not None else "")
            detail = f": {r['error']}" if r.get("error") else ""
            where = f"; log {r['log']}" + (f" on {r['host']}" if r.get("host") and r["host"] != _host() else "") if r.get("log") else ""
            lines.append(f"| {r['seed']} | {why}{detail}{where} | - | - | - | - | - | - |")
    summary: dict[str, Any] = {"seeds_done": [r["seed"] for r in ok],
                               "seeds_not_done": {str(r["seed"]): r["status"] for r in results if r["status"] != "done"}}
    if ok:
        P = np.array([r["paper_rmse"] for r in ok])
        R = np.array([r["random_rmse"] for r in ok])
        pm, rm = P.mean(axis=1), R.mean(axis=1)
        lines.append(f"| **mean +- std ({len(ok)} of {len(results)} seeds)** | | {_pm(P.mean(0), P.std(0))} | "
                     f"**{pm.mean() * 1e3:.3f} +- {pm.std() * 1e3:.3f}** | {_pm(R.mean(0), R.std(0))} | "
                     f"**{rm.mean() * 1e3:.3f} +- {rm.std() * 1e3:.3f}** | | "
                     f"{np.mean([r['wall_time_s'] for r in ok]) / 60:.1f} min |")
        summary.update(paper_rmse_mean=float(pm.mean()), paper_rmse_std=float(pm.std()),
                       random_rmse_mean=float(rm.mean()), random_rmse_std=float(rm.std()),
                       paper_rmse_per_joint_mean=P.mean(0).tolist(), paper_rmse_per_joint_std=P.std(0).tolist(),
                       random_rmse_per_joint_mean=R.mean(0).tolist(), random_rmse_per_joint_std=R.std(0).tolist())
        if baseline is not None:
            bp, br = float(np.mean(baseline["paper_rmse"])), float(np.mean(baseline["random_rmse"]))
            summary["paper_reduction_vs_baseline"] = 1 - float(pm.mean()) / bp
            summary["random_reduction_vs_baseline"] = 1 - float(rm.mean()) / br
    if baseline is not None:
        lines.append(f"| {baseline['name']} alone | - | {_mm(baseline['paper_rmse'])} | {np.mean(baseline['paper_rmse']) * 1e3:.3f} | "
                     f"{_mm(baseline['random_rmse'])} | {np.mean(baseline['random_rmse']) * 1e3:.3f} | | - |")
        if ok:
            lines += ["", f"Mean RMSE vs the {baseline['name']} baseline alone: paper "
                          f"{-100 * summary['paper_reduction_vs_baseline']:+.1f} %, random "
                          f"{-100 * summary['random_reduction_vs_baseline']:+.1f} %."]
    return "\n".join(lines), summary


def _write(path: Path, text: str) -> None:
    """Whole or not at all (several workers on one machine may write the same table)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _report(study: optuna.Study, out: Path, shown: str, interrupted: bool, t0: float) -> list[dict[str, Any]]:
    settings, records, baseline = gather(study)
    seeds = test_seeds(int(settings["n_trajectories"]))
    table, summary = _table(settings, records, baseline, seeds)
    data = {"algo": settings["algo"], "env": settings["env"], "seeds": [r["seed"] for r in records],
            "pdr_train_args": settings["pdr_train_args"], "model_name": settings["model_name"],
            "n_trajectories": settings["n_trajectories"], "test_seeds": [seeds[0], seeds[-1]],
            "storage": shown, "study_name": study.study_name, "summary": summary, "baseline": baseline,
            "runs": records, "interrupted": interrupted, "wall_time_s": round(time.perf_counter() - t0, 1)}
    print(table)
    out.mkdir(parents=True, exist_ok=True)
    _write(out / "sweep.md", table + "\n")
    _write(out / "sweep.json", json.dumps(data, indent=2))
    print(f"pdr-sweep: wrote {out / 'sweep.md'} and {out / 'sweep.json'}")
    return records
