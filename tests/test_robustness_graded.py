"""Graded robustness scores (issue #15): the area under log error against the normalised magnitude."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdr_gym.agents.robustness_scores import FAILED_ERROR, graded_area, point_metrics


def test_graded_area_is_the_geometric_mean_of_the_curve():
    assert graded_area([2e-3] * 5, [0, 1, 2, 3, 4]) == pytest.approx(2e-3)
    # log-linear from 1 mm to 100 mm: exp(mean of the logs) = 10 mm, whatever the magnitudes' units
    assert graded_area([1e-3, 1e-1], [0.0, 0.05]) == pytest.approx(1e-2)
    # trapezoids on an uneven grid, in any order
    x = [0.0, 0.1, 0.5, 1.0]
    y = [1e-3, 2e-3, 4e-3, 8e-3]
    t = np.array(x)
    ly = np.log(y)
    want = math.exp(np.sum(0.5 * (ly[1:] + ly[:-1]) * np.diff(t)))
    assert graded_area(y[::-1], x[::-1]) == pytest.approx(want)


def test_graded_score_moves_where_the_success_rate_does_not():
    """Halving the error at a grid point that fails either way changes the graded score, not the binary one."""
    x = [0, 1, 2, 3]
    before = [1e-3, 8e-3, 20e-3, 40e-3]
    after = [1e-3, 8e-3, 10e-3, 40e-3]
    thr = 5e-3
    assert sum(v < thr for v in before) == sum(v < thr for v in after)
    assert graded_area(after, x) < graded_area(before, x)


def _record(rmse, mx, term):
    return {"rmse": np.array(rmse), "max_error": np.array(mx), "termination": term}


def test_a_terminated_episode_counts_as_the_failed_error():
    r = point_metrics([_record([[1e-3] * 3, [2e-3] * 3], [[3e-3] * 3, [4e-3] * 3], ["", "joint_limit"])], 5e-3)
    assert r["rmse_graded"] == pytest.approx((1e-3 + FAILED_ERROR) / 2)
    assert r["max_error_graded"] == pytest.approx((3e-3 + FAILED_ERROR) / 2)
    assert r["success_rate"] == 0.5


def test_leaderboard_has_graded_scores_and_rewrites_the_readme_block(tmp_path):
    from pdr_gym.agents import robustness
    from pdr_gym.config import config_file

    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- robustness:begin -->\nstale block text\n<!-- robustness:end -->\nend\n")
    rc = robustness.main(["--conf", str(config_file("robustness", "quick.yaml")), "--controllers", "fuzzy", "pd",
                          "-o", str(tmp_path / "out"), "--no-plots", "--no-progress", "--readme", str(readme)])
    assert rc == 0
    import json

    rep = json.loads((tmp_path / "out" / "leaderboard.json").read_text())
    for name in ("fuzzy", "pd"):
        g = rep["controllers"][name]["graded"]["all"]
        assert set(g) == {"model_mismatch", "measurement_noise", "actuator_noise", "actuator_lag", "delay", "pushes",
                          "overall"}
        # geometric means: between the best and the worst category, and above the nominal RMSE
        vals = [g[c]["rmse"] for c in g if c != "overall"]
        assert min(vals) <= g["overall"]["rmse"] <= max(vals)
        assert g["overall"]["rmse"] >= rep["controllers"][name]["nominal"]["all"]["rmse"]
    text = readme.read_text()
    assert text.startswith("top\n") and text.endswith("end\n") and "stale block text" not in text
    assert "Graded scores" in text and "| fuzzy |" in text and "| pd |" in text
    assert "### Graded scores" in (tmp_path / "out" / "leaderboard.md").read_text()
