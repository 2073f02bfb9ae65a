"""The scores of ``pdr-robustness``: metrics per grid point, a score per category, the overall score.

A (grid point, trajectory) pair succeeds if its episode is not terminated and its
max |tracking error| stays under the threshold; a category scores the fraction of
successful pairs over all its sweeps and trajectories; the overall score is the mean
of the six category scores. Per trajectory suite ("paper", "random") and over both ("all").

**Graded scores** (issue #15) show progress between grid points: per sweep, the area under
log RMSE (and under log max |error|) against the perturbation magnitude normalised to
[0, 1] (trapezoids over the grid), reported as the geometric-mean RMSE over the swept range,
``exp(int_0^1 log rmse(t) dt)`` in m; a category's is the geometric mean over its sweeps, the
overall one over the six categories. A terminated episode counts as :data:`FAILED_ERROR`
(0.1 m, beyond any tracked error) in both. Lower is better.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdr_gym.agents.robustness_grid import CATEGORIES, Sweep

__all__ = ["point_metrics", "score_entry", "graded_area", "FAILED_ERROR"]

#: The error a terminated episode counts as in the graded scores (m).
FAILED_ERROR = 0.1


def point_metrics(records: Sequence[Mapping[str, Any]], threshold: float) -> dict[str, Any]:
    """Metrics of a grid point over the trajectories of the given records (SI)."""
    rmse = np.concatenate([np.asarray(r["rmse"], float) for r in records])
    mx = np.concatenate([np.asarray(r["max_error"], float) for r in records])
    term = [t for r in records for t in r["termination"]]
    worst = mx.max(axis=1)
    failed = np.array([bool(t) for t in term])
    ok = (worst < threshold) & ~failed
    return {
        "rmse_graded": float(np.where(failed, FAILED_ERROR, np.minimum(rmse.mean(axis=1), FAILED_ERROR)).mean()),
        "max_error_graded": float(np.where(failed, FAILED_ERROR, np.minimum(worst, FAILED_ERROR)).mean()),
        "rmse": float(rmse.mean()),
        "rmse_per_joint": rmse.mean(axis=0).tolist(),
        "max_error": float(worst.max()),
        "max_error_mean": float(worst.mean()),
        "n": int(len(ok)),
        "n_success": int(ok.sum()),
        "success_rate": float(ok.mean()),
        "terminated": dict(Counter(t for t in term if t)),
    }


def graded_area(values: Sequence[float], magnitudes: Sequence[float]) -> float:
    """``exp`` of the area under ``log(values)`` against ``magnitudes`` normalised to [0, 1] (trapezoids)."""
    x = np.asarray(magnitudes, dtype=float)
    y = np.log(np.maximum(np.asarray(values, dtype=float), 1e-12))
    if len(x) < 2 or x.max() == x.min():
        return float(np.exp(y.mean()))
    order = np.argsort(x)
    t = (x[order] - x.min()) / (x.max() - x.min())
    yo = y[order]
    return float(np.exp(np.sum(0.5 * (yo[1:] + yo[:-1]) * np.diff(t))))


def score_entry(records: Mapping[tuple[str, str], Mapping[str, Any]], sweeps: Sequence[Sweep],
                suites: Sequence[str], threshold: float) -> dict[str, Any]:
    """Per-grid-point metrics, category scores and the overall score of one controller.

    ``records`` maps ``(suite, point id)`` to a cache record; point ids are
    ``"nominal"`` and ``"<category>/<sweep>/<index>"``.
    """
    groups = {"all": list(suites), **{s: [s] for s in suites}} if len(suites) > 1 else {suites[0]: list(suites)}
    out: dict[str, Any] = {"nominal": {g: point_metrics([records[(s, "nominal")] for s in ss], threshold)
                                       for g, ss in groups.items()},
                           "categories": {}, "scores": {g: {} for g in groups}, "graded": {g: {} for g in groups}}
    for cat in CATEGORIES:
        tally = {g: [0, 0] for g in groups}
        areas: dict[str, dict[str, list[float]]] = {g: {"rmse": [], "max_error": []} for g in groups}
        cat_out: dict[str, Any] = {}
        for sw in (s for s in sweeps if s.category == cat):
            points = []
            for j, (value, ov, nominal) in enumerate(zip(sw.values, sw.overrides, sw.nominal)):
                pid = f"{cat}/{sw.name}/{j}"
                metrics = {g: point_metrics([records[(s, pid)] for s in ss], threshold) for g, ss in groups.items()}
                for g, m in metrics.items():
                    tally[g][0] += m["n_success"]
                    tally[g][1] += m["n"]
                points.append({"value": value, "nominal": nominal, "overrides": ov, "metrics": metrics})
            cat_out[sw.name] = {"xlabel": sw.xlabel, "points": points}
            for g in groups:
                for key in ("rmse", "max_error"):
                    areas[g][key].append(graded_area([p["metrics"][g][f"{key}_graded"] for p in points], sw.values))
        out["categories"][cat] = cat_out
        for g, (ok, n) in tally.items():
            out["scores"][g][cat] = ok / n
            out["graded"][g][cat] = {k: float(np.exp(np.mean(np.log(v)))) for k, v in areas[g].items()}
    for g in groups:
        out["scores"][g]["overall"] = float(np.mean([out["scores"][g][c] for c in CATEGORIES]))
        out["graded"][g]["overall"] = {k: float(np.exp(np.mean([np.log(out["graded"][g][c][k]) for c in CATEGORIES])))
                                       for k in ("rmse", "max_error")}
    return out
