"""pdr-results: trained runs evaluated over seeds against the baselines (tiny trainings)."""

import json

import pytest
import yaml

from pdr_gym.agents.results import baseline_return, main as results_main
from pdr_gym.agents.train import main as train_main


def test_results_table_over_seeds(tmp_path, capsys):
    conf = tmp_path / "ppo.yml"
    conf.write_text(yaml.safe_dump({"PDR-Track-v0": {
        "n_timesteps": 256, "policy": "MlpPolicy", "n_envs": 2, "n_steps": 32, "batch_size": 32, "n_epochs": 1,
        "policy_kwargs": "dict(net_arch=[8, 8])", "env_kwargs": {"trajectory": "random", "n_via_points": 1}}}))
    log = tmp_path / "logs"
    for seed in (0, 1):
        assert train_main(["--algo", "ppo", "-conf", str(conf), "-f", str(log), "--seed", str(seed),
                           "--eval-freq", "128", "--eval-episodes", "1", "--verbose", "0"]) == 0
    out = tmp_path / "out"
    assert results_main([str(log), "--n-trajectories", "2", "-o", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    agent = res["agents"]["PPO residual on fuzzy"]
    assert agent["seeds"] == 2 and agent["random_failures"] == 0
    # a few hundred steps from a zero residual: still within 10 % of the fuzzy baseline
    assert agent["paper_reduction_vs_fuzzy"] == pytest.approx(0.0, abs=0.1)
    assert (out / "learning_curves.png").stat().st_size > 10_000
    assert "| PPO residual on fuzzy | 2 |" in (out / "results.md").read_text()


def test_baseline_return_is_the_zero_residual_episode_return():
    assert baseline_return(2) == baseline_return(2)  # fixed held-out trajectories: deterministic
    assert baseline_return(10) == pytest.approx(-22.395, abs=0.01)  # measured on pdr-train's 10 evaluation trajectories


def test_missing_folder_is_a_clear_error(tmp_path, capsys):
    assert results_main([str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
