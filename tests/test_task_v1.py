"""PDR-Track-v1's task options (issue #14): the tracking cost's shape, the action-rate cost, the previous action
in the observation; the kernel equals the numpy reference path; v0 stays what it was; the versions' defaults."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym.controllers import make_controller
from pdr_gym.envs import ENV_ID, ENV_ID_V1, ENV_VERSIONS, resolve_env_kwargs
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import OBS_DIM, TrackingCore, obs_names
from pdr_gym.errors import ConfigError




TASKS = {
    "log": {"cost_shape": "log", "error_scale": 2e-4},
    "huber": {"cost_shape": "huber", "error_scale": 2e-4},
    "rate": {"action_rate_cost": 0.3, "action_cost": 0.0},
    "prev_action": {"obs_previous_action": True},
    "v1": dict(ENV_VERSIONS[ENV_ID_V1]),
    "all": {"cost_shape": "log", "error_scale": 1e-4, "action_rate_cost": 0.2, "obs_previous_action": True,
            "residual_scale": 25.0, "actuator_lag": 0.003},
}


def _run(baseline, steps: int = 80, n: int = 3, **kw):
    core = TrackingCore(n, EnvConfig(baseline=baseline, trajectory="random", n_via_points=2, **kw))
    rngs = [np.random.default_rng(100 + i) for i in range(n)]
    core.reset_envs(np.arange(n), rngs, None)
    acts = np.random.default_rng(7).uniform(-1.2, 1.2, (steps, n, 3))
    rewards, obs = [], []
    for k in range(steps):
        r, _, _ = core.step(acts[k], np.ones(n, bool), rngs)
        rewards.append(r.copy())
        obs.append(core.obs.copy())
    return core, np.array(rewards), np.array(obs), acts


@pytest.mark.parametrize("name", list(TASKS))
def test_kernel_equals_the_numpy_reference_path(name, user_controller):
    kw = TASKS[name]
    kernel, rk, ok, _ = _run("fuzzy", **kw)
    generic, rg, og, _ = _run(user_controller(make_controller("fuzzy")), **kw)
    assert kernel.compiled and not generic.compiled
    np.testing.assert_allclose(rg, rk, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(og, ok, rtol=1e-6, atol=1e-6)
    assert ok.shape[-1] == len(obs_names(EnvConfig(**kw)))


@pytest.mark.parametrize("shape", ["quadratic", "log", "huber"])
def test_reward_is_the_documented_formula(shape):
    es, ac, rc = 3e-4, 0.02, 0.5
    env = gym.make(ENV_ID, trajectory="random", cost_shape=shape, error_scale=es, action_cost=ac, action_rate_cost=rc)
    env.reset(seed=3)
    n_sub = env.unwrapped.config.n_sub
    prev = np.zeros(3)
    acts = np.random.default_rng(1).uniform(-1.5, 1.5, (40, 3)).astype(np.float32)
    for a in acts:
        _, r, term, trunc, info = env.step(a)
        ac_ = np.clip(a.astype(np.float64), -1, 1)
        m = np.mean(info["sq_error_sum"]) / n_sub / es**2
        f = {"quadratic": m, "log": np.log1p(m), "huber": np.sqrt(1 + m) - 1}[shape]
        expected = -min(f, 10.0) - ac * np.mean(ac_**2) - rc * np.mean((ac_ - prev) ** 2)
        assert r == pytest.approx(expected, rel=1e-9, abs=1e-12)
        prev = ac_
        assert not (term or trunc)


def test_previous_action_observation_is_the_last_clipped_action_and_zero_after_reset():
    env = gym.make(ENV_ID, obs_previous_action=True)
    assert env.observation_space.shape == (OBS_DIM + 3,)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs[OBS_DIM:], 0.0)
    a = np.array([0.5, -2.0, 0.25], np.float32)
    obs, *_ = env.step(a)
    np.testing.assert_array_equal(obs[OBS_DIM:], np.clip(a, -1, 1))
    obs, _ = env.reset(seed=1)
    np.testing.assert_array_equal(obs[OBS_DIM:], 0.0)  # a reset forgets the last episode's action
    # the rate cost after a reset is charged against zero, not against the last episode's action
    env2 = gym.make(ENV_ID, action_rate_cost=1.0, action_cost=0.0, error_scale=1.0)
    env2.reset(seed=0)
    env2.step(np.ones(3, np.float32))
    env2.reset(seed=0)
    _, r, *_ = env2.step(np.ones(3, np.float32))
    assert r == pytest.approx(-1.0, abs=1e-3)


def test_v0_is_unchanged_by_the_new_options():
    """PDR-Track-v0's defaults switch every new option off: same spaces, the v0 reward."""
    assert ENV_VERSIONS[ENV_ID] == {}
    a = gym.make(ENV_ID)
    b = gym.make(ENV_ID, action_rate_cost=0.0, cost_shape="quadratic", obs_previous_action=False)
    assert a.observation_space.shape == (OBS_DIM,)
    for env in (a, b):
        env.reset(seed=5)
    acts = np.random.default_rng(2).uniform(-1, 1, (30, 3)).astype(np.float32)
    for x in acts:
        oa, ra, *_ = a.step(x)
        ob, rb, *_ = b.step(x)
        np.testing.assert_array_equal(oa, ob)
        assert ra == rb


def test_v1_sets_its_defaults_and_its_vector_env_equals_single_envs():
    env = gym.make(ENV_ID_V1, trajectory="random")
    cfg = env.unwrapped.config
    for k, v in ENV_VERSIONS[ENV_ID_V1].items():
        assert getattr(cfg, k) == v, k
    assert env.observation_space.shape == (len(obs_names(cfg)),)
    n = 3
    vec = gym.make_vec(ENV_ID_V1, num_envs=n, vectorization_mode="vector_entry_point", trajectory="random")
    assert vec.unwrapped.config == cfg
    singles = [gym.make(ENV_ID_V1, trajectory="random") for _ in range(n)]
    ov, _ = vec.reset(seed=10)
    os_ = np.stack([e.reset(seed=10 + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(ov, os_)
    acts = np.random.default_rng(3).uniform(-1, 1, (25, n, 3)).astype(np.float32)
    for a in acts:
        ov, rv, *_ = vec.step(a)
        outs = [e.step(a[i]) for i, e in enumerate(singles)]
        np.testing.assert_array_equal(ov, np.stack([o[0] for o in outs]))
        np.testing.assert_array_equal(rv, np.array([o[1] for o in outs]))
    # a keyword still overrides the version's default
    assert gym.make(ENV_ID_V1, residual_scale=7.0).unwrapped.config.residual_scale == 7.0


def test_resolve_env_kwargs():
    assert resolve_env_kwargs(ENV_ID, {"a": 1}) == {"a": 1}
    kw = resolve_env_kwargs(ENV_ID_V1, {"error_scale": 0.002})
    assert kw["error_scale"] == 0.002 and kw["residual_scale"] == ENV_VERSIONS[ENV_ID_V1]["residual_scale"]
    with pytest.raises(KeyError, match="PDR-Track-v7"):
        resolve_env_kwargs("PDR-Track-v7")


@pytest.mark.parametrize("kw, match", [
    ({"cost_shape": "cubic"}, r"cost_shape must be one of \('quadratic', 'log', 'huber'\), got 'cubic'"),
    ({"obs_previous_action": "yes"}, r"obs_previous_action must be true or false, got 'yes'"),
    ({"action_rate_cost": -1.0}, r"action_rate_cost must be a finite number >= 0, got -1.0"),
    ({"action_rate_cost": float("nan")}, r"action_rate_cost must be a finite number >= 0, got nan"),
])
def test_bad_task_options_are_named(kw, match):
    with pytest.raises(ConfigError, match=match):
        gym.make(ENV_ID, **kw)


def test_version_history_describes_every_version_and_its_changed_defaults():
    from pdr_gym.envs.pdr_track import PDRTrackEnv

    doc = PDRTrackEnv.__doc__ or ""
    history = doc[doc.index("## Version History"):]
    v1 = history[history.index("* v1"):]
    defaults = EnvConfig()
    for key, value in ENV_VERSIONS[ENV_ID_V1].items():
        if getattr(defaults, key) != value:  # a default v1 changes must be named in v1's entry
            assert f"``{key}" in v1 or key in v1, key
    assert "* v0" in history


def test_readme_versions_table_is_env_versions():
    """README's table of the versions' defaults says what ENV_VERSIONS sets (values in the table's units)."""
    from pathlib import Path

    readme = Path(__file__).resolve().parent.parent / "README.md"
    if not readme.is_file():
        pytest.skip("no README beside the tests (installed package)")
    text = readme.read_text()
    table = text[text.index("| option | `PDR-Track-v0` | `PDR-Track-v1` |"):]
    lines = table.splitlines()
    end = next(i for i, line in enumerate(lines) if not line.startswith("|"))
    rows = {line.split("|")[1].strip().strip("`"): line.split("|")[3].strip() for line in lines[2:end]}
    v0 = EnvConfig()
    assert set(rows) == {k for k, v in ENV_VERSIONS[ENV_ID_V1].items() if getattr(v0, k) != v}
    for k, cell in rows.items():
        v = ENV_VERSIONS[ENV_ID_V1][k]
        if isinstance(v, str):
            assert cell == v, k
        else:
            assert f"{v:g}" in cell.replace(" N", "").replace(" Hz", "") or f"({v:g} m)" in cell, (k, cell)
