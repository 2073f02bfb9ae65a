"""The three trajectory sets (training, validation, test) and which set each tool uses.

Choosing (best model, tuning) looks at validation trajectories only; reporting
(pdr-eval, pdr-results, pdr-robustness, pdr-sweep) at test trajectories only.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest

import pdr_gym.agents.evaluation as evaluation
import pdr_gym.envs.core as core
from pdr_gym.config import config_file
from pdr_gym.envs.core import (
    TEST_SEED_BASE,
    TRAINING_SEED_LIMIT,
    VALIDATION_SEED_BASE,
    heldout_seeds,
    test_seeds,
    trajectory_set,
    validation_seeds,
)
from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv
from pdr_gym.errors import ConfigError


def test_the_sets_are_disjoint_and_named():
    val, test = set(validation_seeds(1000)), set(test_seeds(1000))
    assert len(val) == len(test) == 1000 and not val & test
    assert all(trajectory_set(s) == "validation" for s in val)
    assert all(trajectory_set(s) == "test" for s in test)
    assert trajectory_set(0) == trajectory_set(TRAINING_SEED_LIMIT - 1) == "training"
    assert min(val | test) >= TRAINING_SEED_LIMIT
    assert heldout_seeds(5) == test_seeds(5) == list(range(TEST_SEED_BASE, TEST_SEED_BASE + 5))
    assert validation_seeds(3) == [VALIDATION_SEED_BASE + k for k in range(3)]
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ConfigError, match="validation_seeds"):
            validation_seeds(bad)


def test_training_resets_never_draw_a_validation_or_test_trajectory(monkeypatch):
    """Every training reset's trajectory seed is a training seed, and no via-point path equals a held-out one."""
    drawn: list[int] = []
    real = core.training_seed

    def recording(rng):
        s = real(rng)
        drawn.append(s)
        return s

    monkeypatch.setattr(core, "training_seed", recording)
    venv = PDRTrackSB3VecEnv(num_envs=64, seed=0, trajectory="random")
    paths = []
    for _ in range(8):  # 8 x 64 training resets
        venv.reset()
        paths += list(venv.core.via.copy())  # (k_max, 3) each, padded with the last point
    assert len(drawn) == 8 * 64 and all(trajectory_set(s) == "training" for s in drawn)
    held = PDRTrackSB3VecEnv(num_envs=100, seed=0, trajectory="random",
                             trajectory_seeds=[*validation_seeds(50), *test_seeds(50)])
    held.reset()
    held_paths = held.core.via
    train = np.stack(paths)
    # the closest training path is far from every validation/test path (no coincidence, not even near)
    dist = np.abs(train[:, None] - held_paths[None]).max(axis=(2, 3))
    assert dist.min() > 1e-3


def _record_seeds(monkeypatch, module) -> list[list[int] | None]:
    calls: list[list[int] | None] = []
    real = evaluation.run_episodes

    def recording(env_kwargs, policy=None, trajectory_seeds=None, *args, **kwargs):
        calls.append(None if trajectory_seeds is None else list(trajectory_seeds))
        return real(env_kwargs, policy, trajectory_seeds, *args, **kwargs)

    monkeypatch.setattr(module, "run_episodes", recording)
    return calls


def _sets(calls: list[list[int] | None]) -> set[str]:
    return {trajectory_set(s) for c in calls if c for s in c}


@pytest.mark.parametrize("module, argv", [
    ("evaluate", ["--controllers", "fuzzy", "--trajectory", "random", "--n-trajectories", "3", "--no-plots",
                  "--no-progress"]),
    ("robustness", ["--controllers", "fuzzy", "--conf", str(config_file("robustness", "quick.yaml")),
                    "--trajectory", "random", "--n-trajectories", "2", "--no-plots", "--no-progress"]),
], ids=["pdr-eval", "pdr-robustness"])
def test_reporting_tools_report_on_the_test_set(monkeypatch, tmp_path, module, argv):
    tool = importlib.import_module(f"pdr_gym.agents.{module}")
    calls = _record_seeds(monkeypatch, tool)
    assert tool.main([*argv, "-o", str(tmp_path)]) == 0
    assert _sets(calls) == {"test"}


def test_pdr_tune_chooses_on_the_validation_set(monkeypatch):
    import pdr_gym.agents.tune as tune
    from stable_baselines3 import PPO

    calls = _record_seeds(monkeypatch, tune)
    model = PPO("MlpPolicy", PDRTrackSB3VecEnv(2, trajectory="random", n_via_points=1), n_steps=16, batch_size=16)
    value, failed = tune.validation_rmse(model, {"trajectory": "random", "n_via_points": 1}, 3)
    assert value > 0 and failed == 0
    assert calls == [validation_seeds(3)]


def test_pdr_train_selects_on_the_validation_set(monkeypatch, tmp_path):
    import pdr_gym.agents.callbacks as cb
    from pdr_gym.agents.train import main

    calls = _record_seeds(monkeypatch, cb)
    conf = tmp_path / "ppo.yml"
    conf.write_text("PDR-Track-v0:\n  n_timesteps: 128\n  n_envs: 2\n  n_steps: 32\n  batch_size: 32\n"
                    "  policy_kwargs: 'dict(net_arch=[8])'\n")
    assert main(["--algo", "ppo", "-conf", str(conf), "-f", str(tmp_path / "logs"), "--verbose", "0",
                 "--eval-freq", "64", "--eval-episodes", "2", "--env-kwargs", "trajectory:random", "n_via_points:1"]) == 0
    assert len(calls) >= 2 and all(c == validation_seeds(2) for c in calls)
    assert Path(tmp_path / "logs" / "ppo" / "PDR-Track-v0_1" / "best_model.zip").is_file()
