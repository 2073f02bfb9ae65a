"""The scores of ``pdr-robustness``: metrics per grid point, a score per category, the overall score.

A (grid point, trajectory) pair succeeds if its episode is not terminated and its
max |tracking error| stays under the threshold; a category scores the fraction of
successful pairs over all its sweeps and trajectories; the overall score is the mean
of the six category scores. Per trajectory suite ("paper", "random") and over both ("all").
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from pdr_gym.agents.robustness_grid import CATEGORIES, Sweep

__all__ = ["point_metrics", "score_entry"]


def point_metrics(records: Sequence[Mapping[str, Any]], threshold: float) -> dict[str, Any]:
    """Metrics of a grid point over the trajectories of the given records (SI)."""
    rmse = np.concatenate([np.asarray(r["rmse"], float) for r in records])
    mx = np.concatenate([np.asarray(r["max_error"], float) for r in records])
    term = [t for r in records for t in r["termination"]]
    worst = mx.max(axis=1)
    ok = (worst < threshold) & np.array([not t for t in term])
    return {
        "rmse": float(rmse.mean()),
        "rmse_per_joint": rmse.mean(axis=0).tolist(),
        "max_error": float(worst.max()),
        "max_error_mean": float(worst.mean()),
        "n": int(len(ok)),
        "n_success": int(ok.sum()),
        "success_rate": float(ok.mean()),
        "terminated": dict(Counter(t for t in term if t)),
    }


def score_entry(records: Mapping[tuple[str, str], Mapping[str, Any]], sweeps: Sequence[Sweep],
                suites: Sequence[str], threshold: float) -> dict[str, Any]:
    """Per-grid-point metrics, category scores and the overall score of one controller.

    ``records`` maps ``(suite, point id)`` to a cache record; point ids are
    ``"nominal"`` and ``"<category>/<sweep>/<index>"``.
    """
    groups = {"all": list(suites), **{s: [s] for s in suites}} if len(suites) > 1 else {suites[0]: list(suites)}
    out: dict[str, Any] = {"nominal": {g: point_metrics([records[(s, "nominal")] for s in ss], threshold)
                                       for g, ss in groups.items()},
                           "categories": {}, "scores": {g: {} for g in groups}}
    for cat in CATEGORIES:
        tally = {g: [0, 0] for g in groups}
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
        out["categories"][cat] = cat_out
        for g, (ok, n) in tally.items():
            out["scores"][g][cat] = ok / n
    for g in groups:
        out["scores"][g]["overall"] = float(np.mean([out["scores"][g][c] for c in CATEGORIES]))
    return out
