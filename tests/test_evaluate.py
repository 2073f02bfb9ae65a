"""pdr-eval: the main job end to end (metrics, figures, errors)."""

import json

import numpy as np
import pytest

from pdr_gym.agents.evaluate import main, parse_env_kwargs
from pdr_gym import PDRError


def test_default_run_reproduces_the_pinned_baseline_and_writes_figures(tmp_path, capsys, fuzzy_paper_rmse):
    assert main(["-o", str(tmp_path), "--no-progress"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    fuzzy = m["suites"]["paper"]["results"]["fuzzy"]
    np.testing.assert_allclose(fuzzy["rmse"], fuzzy_paper_rmse, rtol=5e-3)
    for f in ("paper_joint_tracking.png", "paper_tracking_errors.png", "paper_path_3d.png"):
        assert (tmp_path / f).stat().st_size > 10_000
    out = capsys.readouterr().out
    assert "| fuzzy | 1.030 | 1.048 | 1.340 |" in out


def test_random_suite_with_all_baselines(tmp_path):
    assert main(["-o", str(tmp_path), "--no-progress", "--trajectory", "random", "--n-trajectories", "4",
                 "--controllers", "fuzzy", "computed_torque", "--env-kwargs", "n_via_points:2"]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    res = m["suites"]["random"]["results"]
    assert res["fuzzy"]["episodes"] == 4 and res["fuzzy"]["terminated"] == 0
    assert res["computed_torque"]["rmse_mean"] < 0.1 * res["fuzzy"]["rmse_mean"]
    assert m["suites"]["random"]["trajectory_seeds"][0] == 1_000_000
    assert (tmp_path / "random_rmse.png").is_file()


def test_env_kwargs_parsing():
    assert parse_env_kwargs(["segment_time:0.5", "randomize:{m_MP: 0.1}", "baseline:None"]) == {
        "segment_time": 0.5, "randomize": {"m_MP": 0.1}, "baseline": None}
    assert parse_env_kwargs(['{"segment_time": 2}']) == {"segment_time": 2}
    with pytest.raises(PDRError, match="key:value"):
        parse_env_kwargs(["segment_time=0.5"])


@pytest.mark.parametrize("argv, word", [
    (["--env-kwargs", "segmnt_time:0.5"], "segmnt_time"),
    (["--model", "/nonexistent/model.zip"], "not found"),
    (["--n-trajectories", "0", "--trajectory", "random"], "n-trajectories"),
    (["--env-kwargs", "baseline:pd"], "--controllers"),
])
def test_bad_input_is_a_clear_error_not_a_traceback(argv, word, tmp_path, capsys):
    assert main(argv + ["-o", str(tmp_path), "--no-progress", "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "error" in err and word in err
