"""``pdr-ablate``: the ablation file is checked, runs are trained once (a second call resumes/skips), the arms are
summarised on validation (choice) and test (report) with CIs, and the README block is rewritten."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from pdr_gym.agents import ablation
from pdr_gym.errors import ConfigError

STUDY = {
    "description": "tiny",
    "algo": "ppo",
    "env": "PDR-Track-v0",
    "n_timesteps": 1024,
    "seeds": [0, 1],
    "eval_freq": 512,
    "eval_episodes": 2,
    "reference": "base",
    "arms": {
        "base": {"factor": "baseline", "change": "as is", "env_kwargs": {"n_via_points": 1}},
        "big": {"factor": "residual scale", "change": "30 N", "env_kwargs": {"n_via_points": 1, "residual_scale": 30.0},
                "hyperparams": {"n_steps": 32, "batch_size": 64}},
    },
}


def _write(tmp_path: Path, study: dict) -> Path:
    f = tmp_path / "study.yaml"
    f.write_text(yaml.safe_dump(study, sort_keys=False))
    return f


@pytest.mark.slow
def test_ablation_runs_gathers_and_resumes(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    f = _write(tmp_path, STUDY)
    readme = tmp_path / "README.md"
    readme.write_text("top\n<!-- ablation:begin -->\nSTALE-ABLATION-BLOCK\n<!-- ablation:end -->\nbottom\n")
    rc = ablation.main([str(f), "-f", "runs", "--workers", "2", "--n-trajectories", "3", "--bootstrap-reps", "200",
                        "-o", "out", "--readme", str(readme)])
    assert rc == 0
    summary = json.loads((tmp_path / "out" / "ablation.json").read_text())
    assert summary["missing"] == [] and summary["reference"] == "base"
    for arm in ("base", "big"):
        row = summary["arms"][arm]
        assert row["n_seeds"] == 2
        for key in ("validation", "test", "paper"):
            lo, hi = row[key]["ci"]
            assert 0 < lo <= row[key]["iqm"] <= hi
        assert all(len(r["test_rmse_per_trajectory"]) == 3 for r in row["runs"])
    # the choice is the lowest validation IQM, whatever the test says
    vals = {a: r["validation"]["iqm"] for a, r in summary["arms"].items()}
    assert summary["chosen"] == min(vals, key=vals.get)
    assert summary["arms"]["base"]["test_vs_reference"]["ratio"] == pytest.approx(1.0)
    # the arm's hyperparameters reached pdr-train (its zoo file), its env options the run's record
    conf = yaml.safe_load(next((tmp_path / "runs" / "big" / "s0").glob("ppo/*/config.yml")).read_text())
    assert conf["PDR-Track-v0"]["n_steps"] == 32 and conf["env_kwargs"]["residual_scale"] == 30.0
    text = readme.read_text()
    assert text.startswith("top\n") and text.endswith("bottom\n") and "STALE-ABLATION-BLOCK" not in text and "| big |" in text
    assert (tmp_path / "out" / "ablation.png").stat().st_size > 1000
    # a second call trains nothing (every run has its final model) and gives the same table
    before = sorted(p.stat().st_mtime for p in (tmp_path / "runs").rglob("PDR-Track-v0.zip"))
    assert ablation.main([str(f), "-f", "runs", "--n-trajectories", "3", "--bootstrap-reps", "200", "-o", "out2"]) == 0
    after = sorted(p.stat().st_mtime for p in (tmp_path / "runs").rglob("PDR-Track-v0.zip"))
    assert before == after
    assert (tmp_path / "out2" / "ablation.md").read_text() == (tmp_path / "out" / "ablation.md").read_text()


@pytest.mark.parametrize("change, match", [
    ({"algo": "dqn"}, r"algo must be one of \['ppo', 'sac', 'td3'\], got 'dqn'"),
    ({"env": "CartPole-v1"}, r"env must be one of \['PDR-Track-v0', 'PDR-Track-v1'\], got 'CartPole-v1'"),
    ({"seeds": []}, "seeds must be a non-empty list"),
    ({"reference": "nope"}, "reference must name one of the arms"),
    ({"n_timesteps": 0}, "n_timesteps must be an integer >= 1, got 0"),
    ({"budget": 3}, "budget"),
    ({"arms": {"base": {"env_kwargs": {"error_scale": -1}}}}, r"arm 'base': env_kwargs: error_scale must be"),
    ({"arms": {"base": {"knob": 1}}}, "knob"),
])
def test_bad_ablation_files_are_named(tmp_path, change, match):
    study = {**STUDY, **change}
    if "arms" in change:
        study["reference"] = "base"
    with pytest.raises(ConfigError, match=match):
        ablation.load_study(_write(tmp_path, study))


def test_shipped_ablation_file_is_valid():
    from pdr_gym.config import config_file

    study = ablation.load_study(config_file("ablation", "v1.yaml"))
    assert study["reference"] in study["arms"] and len(study["seeds"]) >= 3


def test_gather_without_runs_is_an_error(tmp_path, capsys):
    f = _write(tmp_path, STUDY)
    assert ablation.main([str(f), "-f", str(tmp_path / "none"), "--gather", "-o", str(tmp_path / "o")]) == 2
    assert "no finished run" in capsys.readouterr().err
