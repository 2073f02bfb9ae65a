"""pdr-results: tiny real pdr-train runs (validation callback) evaluated on the test trajectories over seeds."""

import json
import shutil

import numpy as np
import pytest
import yaml

from pdr_gym.agents.callbacks import load_evaluations
from pdr_gym.agents.results import README_BEGIN, README_END, _ttt_cell, main as results_main, time_to_target, update_readme
from pdr_gym.agents.train import main as train_main
from pdr_gym.envs.core import test_seeds, validation_seeds
from pdr_gym.errors import PDRError

GROUP = "PPO residual on fuzzy"
README = f"# Project\n\nIntro text.\n\n{README_BEGIN}\nold table\n{README_END}\n\n## After\nkept\n"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two seeds of a tiny PPO (512 steps, 100-step episodes, validation every 128 steps on 3 trajectories)."""
    tmp = tmp_path_factory.mktemp("results")
    conf = tmp / "ppo.yml"
    conf.write_text(yaml.safe_dump({"PDR-Track-v0": {
        "n_timesteps": 512, "policy": "MlpPolicy", "n_envs": 2, "n_steps": 64, "batch_size": 64, "n_epochs": 1,
        "policy_kwargs": "dict(net_arch=[8, 8])", "env_kwargs": {"trajectory": "random", "n_via_points": 1}}}))
    log = tmp / "logs"
    for seed in (0, 1):
        assert train_main(["--algo", "ppo", "-conf", str(conf), "-f", str(log), "--seed", str(seed),
                           "--eval-freq", "128", "--eval-episodes", "3", "--verbose", "0"]) == 0
    return tmp, log


@pytest.fixture(scope="module")
def results(runs):
    tmp, log = runs
    out = tmp / "out"
    readme = tmp / "README.md"
    readme.write_text(README)
    assert results_main([str(log), "--n-trajectories", "4", "--bootstrap-reps", "200", "-o", str(out),
                         "--readme", str(readme)]) == 0
    return out, readme, json.loads((out / "results.json").read_text())


def _inside(lo_hi, v):
    return lo_hi[0] - 1e-15 <= v <= lo_hi[1] + 1e-15


def test_results_json_over_seeds(results):
    _, _, res = results
    seeds = test_seeds(4)
    p = res["protocol"]
    assert p["n_test"] == 4 and p["test_seeds"] == [seeds[0], seeds[-1]]
    assert p["validation"] == {"n_trajectories": [3], "seeds": [[validation_seeds(3)[0], validation_seeds(3)[-1]]]}
    assert p["model"] == "best_model.zip" and p["bootstrap"]["reps"] == 200
    assert res["command"][0] == "pdr-results" and "--n-trajectories" in res["command"]
    assert set(res["baselines"]) == {"fuzzy", "pd", "computed_torque"}
    fz = res["baselines"]["fuzzy"]
    assert len(fz["test_rmse_per_trajectory"]) == 4 and fz["test_rmse"] == pytest.approx(np.mean(fz["test_rmse_per_trajectory"]))
    assert fz["env_kwargs"] == {"n_via_points": 1}  # the baselines run on the runs' task

    assert list(res["agents"]) == [GROUP]
    a = res["agents"][GROUP]
    assert a["seeds"] == 2 and a["seed_values"] == [0, 1] and a["kind"] == "residual" and a["baseline"] == "fuzzy"
    for point, ci in (("iqm", "ci"), ("mean", "mean_ci"), ("paper_iqm", "paper_ci"), ("paper_mean", "paper_mean_ci")):
        assert a[ci][0] <= a[ci][1] and _inside(a[ci], a[point]), point
        assert 1e-5 < a[point] < 1e-2  # m
    assert len(a["test_rmse_joint"]) == 3 and len(a["paper_rmse_joint"]) == 3
    poi = a["prob_improvement"]
    assert 0.0 <= poi["ci"][0] <= poi["p"] <= poi["ci"][1] <= 1.0
    assert a["test_terminated"] == 0 and a["test_episodes"] == 8 and a["paper_terminated"] == 0
    # 512 steps from a zero residual: still within 5 % of the fuzzy baseline
    assert a["vs_fuzzy"] == pytest.approx(0.0, abs=0.05)
    assert a["fuzzy_test_rmse"] == pytest.approx(fz["test_rmse"], rel=1e-12)
    assert a["budget"]["n_timesteps"] == 512 and a["budget"]["timesteps_trained"] == 512
    assert a["budget"]["train_seconds"] > 0
    for frac in ("0.5", "0.25"):
        t = a["time_to_target"][frac]
        assert t["fraction"] == float(frac) and t["seeds"] == 2 and 0 <= t["reached"] <= 2
        assert len(t["per_run"]) == 2 and sum(x is not None for x in t["per_run"]) == t["reached"]
        assert set(t["steps"]) == {"median", "iqm"} and set(t["seconds"]) == {"median", "iqm"}
        assert (t["steps"]["median"] is None) == (t["reached"] == 0)

    assert len(res["runs"]) == 2 and res["skipped"] == []
    per_run = np.array([r["test_rmse"] for r in res["runs"]])
    assert a["mean"] == pytest.approx(per_run.mean(), rel=1e-12)
    assert a["iqm"] == pytest.approx(per_run.mean(), rel=1e-12)  # 2 seeds: nothing trimmed
    for r in res["runs"]:
        assert r["model"] == "best_model.zip" and not r["model_fallback"]
        assert r["test_rmse"] == pytest.approx(np.mean(r["test_rmse_per_trajectory"]), rel=1e-12)
        v = r["validation"]
        assert v["has_rmse"] and v["n_trajectories"] == 3
        # the zero residual at step 0 is the fuzzy baseline: the time-to-target reference is right
        ev = load_evaluations(r["run"])
        assert v["fuzzy_rmse"] == pytest.approx(float(ev["rmse"][0].mean()), rel=1e-9)
        assert v["best_rmse"] == pytest.approx(float(ev["rmse"].mean(axis=1).min()))
    prof = res["performance_profile"]
    assert len(prof["agents"][GROUP]["fraction"]) == len(prof["tau"]) and prof["agents"][GROUP]["fraction"][-1] == 1.0
    assert set(prof["baselines"]) == set(res["baselines"])


def test_markdown_figures_and_readme(results):
    out, readme, _ = results
    md = (out / "results.md").read_text()
    assert "| agent | seeds | test RMSE IQM [95% CI] | test mean [95% CI] | vs fuzzy | P(better than fuzzy) |" in md
    assert f"| {GROUP} | 2 |" in md and "| fuzzy (baseline) | - |" in md
    for png in ("learning_curves.png", "performance_profile.png"):
        assert (out / png).stat().st_size > 10_000
    text = readme.read_text()
    assert text.startswith("# Project\n\nIntro text.\n\n" + README_BEGIN + "\n")
    assert text.endswith(README_END + "\n\n## After\nkept\n")
    assert "old table" not in text
    block = text.split(README_BEGIN)[1].split(README_END)[0]
    assert block == "\n" + md


def test_readme_regenerated_from_json(results, tmp_path, capsys):
    out, _, _ = results
    readme = tmp_path / "README.md"
    readme.write_text(README)
    assert results_main(["--from", str(out / "results.json"), "--update-readme", str(readme)]) == 0
    assert "updated" in capsys.readouterr().out
    block = readme.read_text().split(README_BEGIN)[1].split(README_END)[0]
    assert block == "\n" + (out / "results.md").read_text()
    assert results_main(["--from", str(out / "results.json"), "--readme", str(readme)]) == 0  # idempotent
    assert "unchanged" in capsys.readouterr().out
    assert results_main(["--from", str(out / "results.json"), "-o", str(tmp_path / "md")]) == 0
    assert (tmp_path / "md" / "results.md").read_text() == (out / "results.md").read_text()


def test_old_runs_fallback_and_unfinished_runs(runs, tmp_path):
    """A run without best_model.zip and with SB3-only evaluations; a run still training (no final model)."""
    _, log = runs
    src = sorted((log / "ppo").iterdir())
    old = tmp_path / "logs" / "ppo" / "PDR-Track-v0_1"
    shutil.copytree(src[0], old)
    (old / "best_model.zip").unlink()
    ev = load_evaluations(old)
    np.savez(old / "evaluations.npz", **{k: ev[k] for k in ("timesteps", "results", "ep_lengths")})
    training = tmp_path / "logs" / "ppo" / "PDR-Track-v0_2"
    shutil.copytree(src[1], training)
    (training / "PDR-Track-v0.zip").unlink()
    out = tmp_path / "out"
    assert results_main([str(tmp_path / "logs"), "--n-trajectories", "2", "--bootstrap-reps", "50", "-o", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    a = res["agents"][GROUP]
    assert a["seeds"] == 1 and a["model_fallbacks"] == 1 and a["ci"][0] == a["iqm"] == a["ci"][1]
    (r,) = res["runs"]
    assert r["model"] == "PDR-Track-v0.zip" and r["model_fallback"] and r["time_to_target"] is None
    assert not r["validation"]["has_rmse"]
    assert a["time_to_target"]["0.5"]["seeds"] == 0 and a["time_to_target"]["0.5"]["reached"] == 0
    assert [s["run"] for s in res["skipped"]] == [str(training)] and "not finished" in res["skipped"][0]["reason"]
    assert "| n/a | n/a |" in (out / "results.md").read_text()
    assert (out / "learning_curves.png").is_file()  # the return curve only


def test_time_to_target():
    t = np.array([0, 100, 200, 300])
    rmse = np.array([1.0, 0.6, 0.4, 0.2])
    wall = np.array([0.0, 5.0, 10.0, 15.0])
    assert time_to_target(t, rmse, 0.5, wall) == {"steps": 200, "seconds": 10.0, "rmse": 0.4}
    assert time_to_target(t, rmse, 0.6, wall)["steps"] == 100  # <= target
    assert time_to_target(t, rmse, 0.1, wall) is None
    assert time_to_target(t, rmse, 0.5, None)["seconds"] is None
    # an evaluation with a terminated episode does not count
    assert time_to_target(t, rmse, 0.5, wall, terminated=np.array([0, 0, 1, 0]))["steps"] == 300
    cell = {"seeds": 3, "reached": 2, "steps": {"median": 1_250_000.0}, "seconds": {"median": 600.0}}
    assert _ttt_cell(cell) == "1.25M, 10.0 min (2/3)"
    assert _ttt_cell({"seeds": 3, "reached": 0}) == "not reached (0/3)"
    assert _ttt_cell({"seeds": 0, "reached": 0}) == "n/a"


def test_readme_markers_are_required(tmp_path, results, capsys):
    out, _, _ = results
    f = tmp_path / "README.md"
    f.write_text("no markers\n")
    with pytest.raises(PDRError, match="must contain"):
        update_readme(f, "| table |\n")
    f.write_text(f"{README_END}\n{README_BEGIN}\n")
    with pytest.raises(PDRError, match="must contain"):
        update_readme(f, "| table |\n")
    assert results_main(["--from", str(out / "results.json"), "--readme", str(f)]) == 2
    assert "must contain" in capsys.readouterr().err
    assert f.read_text() == f"{README_END}\n{README_BEGIN}\n"


def test_bad_arguments(tmp_path, capsys):
    assert results_main([str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert results_main([str(tmp_path / "empty"), "-o", str(tmp_path / "o")]) == 2
    assert "no finished" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        results_main([])
    with pytest.raises(SystemExit):
        results_main([str(tmp_path), "--from", "x.json"])
