"""PDR-Track-v0: Gymnasium/SB3 API, zero residual == baseline, vector env equivalence, errors, soak."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pdr_gym  # noqa: F401  (registers the env)
from pdr_gym import ConfigError
from pdr_gym.controllers import FuzzyController
from pdr_gym.envs.core import heldout_seeds
from pdr_gym.envs.pdr_track_vector import PDRTrackVectorEnv
from pdr_gym.rollout import rollout
from pdr_gym.trajectory import paper_trajectory


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"trajectory": "random", "n_via_points": 2},
        {"baseline": None},
        {"baseline": "pd", "randomize": {"m_MP": 0.3, "viscous_friction": 0.2}},
        {"baseline": "computed_torque", "obs_noise_position": 1e-4, "action_delay": 2},
        {"control_freq": 50.0, "sim_freq": 2000.0, "segment_time": 0.7},
    ],
)
def test_gymnasium_and_sb3_checkers_pass(kwargs):
    check_env(gym.make("PDR-Track-v0", **kwargs).unwrapped, skip_render_check=True)
    sb3_check_env(gym.make("PDR-Track-v0", **kwargs))


def run_episode(env, actions=None, seed=0):
    obs, _ = env.reset(seed=seed)
    traj, sq, n, k = [obs], np.zeros(3), 0, 0
    while True:
        a = np.zeros(3, np.float32) if actions is None else actions(k)
        k += 1
        obs, r, term, trunc, info = env.step(a)
        traj.append(obs)
        sq += info["sq_error_sum"]
        n += env.unwrapped.config.n_sub
        if term or trunc:
            return np.array(traj), np.sqrt(sq / n), info, term


def test_zero_residual_reproduces_the_baseline_closed_loop(fuzzy_paper_rmse):
    """The env with zero action is the reference rollout of the fuzzy controller, step for step."""
    env = gym.make("PDR-Track-v0")
    _, rmse, _, term = run_episode(env)
    assert not term
    np.testing.assert_allclose(rmse, fuzzy_paper_rmse, rtol=5e-3)
    # and the plant trajectory equals the numpy reference for the first 2 s
    tr = paper_trajectory()
    ref = rollout(FuzzyController(), tr, duration=2.0)
    env.reset(seed=0)
    core = env.unwrapped.core
    for k in range(200):
        env.step(np.zeros(3, np.float32))
        np.testing.assert_allclose(core.d[0], ref.d[10 * (k + 1)], atol=1e-9, rtol=0)


def test_residual_changes_the_applied_force_by_its_scale():
    env = gym.make("PDR-Track-v0", residual_scale=4.0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5, -0.25, 0.0], np.float32))
    np.testing.assert_allclose(info["residual_force"], [2.0, -1.0, 0.0])


def test_user_controller_generic_path_matches_compiled_path():
    class MyFuzzy(FuzzyController):  # not the built-in type: runs the Python servo loop
        pass

    a = gym.make("PDR-Track-v0", trajectory="random", n_via_points=1)
    b = gym.make("PDR-Track-v0", trajectory="random", n_via_points=1, baseline=MyFuzzy())
    assert a.unwrapped.core.compiled and not b.unwrapped.core.compiled
    rng = np.random.default_rng(0)
    acts = rng.uniform(-1, 1, (100, 3)).astype(np.float32)
    ta, ra, _, _ = run_episode(a, lambda n: acts[n], seed=3)
    tb, rb, _, _ = run_episode(b, lambda n: acts[n], seed=3)
    np.testing.assert_allclose(ta, tb, atol=1e-6)  # float32 observations
    # the same equations in a different order of operations (numpy vs the vectorised kernel):
    # rounding, amplified over 1,000 closed-loop plant steps, stays ~1e-10 m
    np.testing.assert_allclose(a.unwrapped.core.d, b.unwrapped.core.d, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ra, rb, rtol=1e-7)


def test_make_vec_equals_n_single_envs():
    n, seed = 5, 11
    kw = dict(trajectory="random", n_via_points=1, randomize={"m_MP": 0.2})
    venv = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    assert isinstance(venv.unwrapped, PDRTrackVectorEnv)
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    envs = [gym.make("PDR-Track-v0", **kw) for _ in range(n)]
    assert venv.single_observation_space == envs[0].observation_space
    assert venv.single_action_space == envs[0].action_space
    ov, _ = venv.reset(seed=seed)
    os_ = np.array([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)])
    np.testing.assert_allclose(ov, os_, atol=1e-9)
    rng = np.random.default_rng(0)
    done = np.zeros(n, bool)
    n_resets = 0
    for _ in range(230):  # 100-step episodes: crosses two autoresets
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        ov, rv, tv, trv, _ = venv.step(a)
        for i, e in enumerate(envs):
            if done[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                n_resets += 1
            else:
                o, r, te, tr, _ = e.step(a[i])
            done[i] = te or tr
            np.testing.assert_allclose(ov[i], o, atol=1e-9)
            assert rv[i] == pytest.approx(r, abs=1e-9)
            assert (tv[i], trv[i]) == (te, tr)
    assert n_resets >= n


def test_make_vec_info_equals_n_single_envs_info():
    """Each robot's entries of the vector env's info are the single env's info, the termination reasons included
    (no baseline and random actions: robots hit their joint limits), each key with Gymnasium's all-True mask."""
    n, seed = 4, 3
    kw = dict(trajectory="random", baseline=None)
    venv = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    envs = [gym.make("PDR-Track-v0", **kw) for _ in range(n)]
    _, iv = venv.reset(seed=seed)
    infos = [e.reset(seed=seed + i)[1] for i, e in enumerate(envs)]
    rng = np.random.default_rng(0)
    done = np.zeros(n, bool)
    reasons: set[str] = set()
    for step in range(201):
        if step:
            a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
            _, _, tv, trv, iv = venv.step(a)
            infos = []
            for i, e in enumerate(envs):
                if done[i]:
                    infos.append(e.reset()[1])
                    done[i] = False
                else:
                    _, _, te, tr, info = e.step(a[i])
                    done[i] = te or tr
                    infos.append(info)
        assert list(iv) == [*infos[0], *("_" + k for k in infos[0])]
        for k in infos[0]:
            assert iv["_" + k].dtype == bool and iv["_" + k].all()
            for i in range(n):
                np.testing.assert_array_equal(iv[k][i], infos[i][k], err_msg=f"step {step}, robot {i}, {k}")
        reasons |= set(iv["termination_reason"])
    assert {"joint_limit", ""} <= reasons


def test_seeding_is_deterministic():
    e = gym.make("PDR-Track-v0", trajectory="random", randomize={"m_c": 0.3})
    a, _, _, _ = run_episode(e, seed=5)
    b, _, _, _ = run_episode(e, seed=5)
    c, _, _, _ = run_episode(e, seed=6)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.allclose(a, c)


def test_heldout_trajectory_seeds_cycle_in_order():
    seeds = heldout_seeds(3)
    e = gym.make("PDR-Track-v0", trajectory="random", trajectory_seeds=seeds)
    f = gym.make("PDR-Track-v0", trajectory="random")
    firsts = []
    for k in range(4):
        e.reset()
        firsts.append(e.unwrapped.core.via[0, 1].copy())
    f.reset(options={"trajectory_seed": seeds[1]})
    np.testing.assert_array_equal(firsts[1], f.unwrapped.core.via[0, 1])
    np.testing.assert_array_equal(firsts[0], firsts[3])
    assert not np.allclose(firsts[0], firsts[1])


def test_via_points_option():
    e = gym.make("PDR-Track-v0")
    P = np.array([[0, 0, -0.3557], [0.05, 0.0, -0.45], [0.0, 0.0, -0.4]])
    e.reset(options={"via_points": P})
    assert e.unwrapped.core.nseg[0] == 2
    with pytest.raises(ConfigError, match="via_points"):
        e.reset(options={"via_points": [[0.9, 0, -0.4], [0, 0, -0.4]]})
    with pytest.raises(ConfigError, match="unknown"):
        e.reset(options={"trajectory_sed": 3})


@pytest.mark.parametrize("kwargs, action, max_steps, reasons", [
    ({}, [-1.0, -1.0, -1.0], 1000, ("joint_limit",)),  # full force down: out of the carriage travel
    ({"min_elevation": 0.5}, [-1.0, 1.0, 1.0], 300, ("near_singular", "joint_limit")),  # a leg towards the singularity
], ids=["joint-limits", "singularity"])
def test_driving_the_robot_away_terminates_with_a_reason_and_no_nan(kwargs, action, max_steps, reasons):
    e = gym.make("PDR-Track-v0", baseline=None, **kwargs)
    e.reset(seed=0)
    for _ in range(max_steps):
        obs, r, term, trunc, info = e.step(np.array(action, np.float32))
        assert np.all(np.isfinite(obs))
        if term:
            break
    assert term and info["termination_reason"] in reasons
    assert r <= -500  # failing is charged the termination penalty
    with pytest.raises(RuntimeError, match="reset"):
        e.step(np.zeros(3, np.float32))


@pytest.mark.parametrize("bad", [np.array([np.nan, 0, 0]), np.array([np.inf, 0, 0]), np.zeros(4), "left"])
def test_bad_actions_raise_clear_errors(bad):
    e = gym.make("PDR-Track-v0", disable_env_checker=True)
    e.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        e.step(bad)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"baseline": "lqr"}, "baseline"),
        ({"trajectory": "circle"}, "trajectory"),
        ({"segment_time": -1.0}, "segment_time"),
        ({"control_freq": 300.0}, "sim_freq / control_freq"),
        ({"randomize": {"mass": 0.1}}, "mass"),
        ({"randomize": {"m_MP": 1.5}}, "randomize"),
        ({"residual_sclae": 3.0}, "residual_sclae"),
        ({"params": {"m_c": -1.0}}, "m_c"),
        ({"params": "/nonexistent/robot.yaml"}, "does not exist"),
        ({"action_delay": -1}, "action_delay"),
        ({"trajectory_seeds": [1, 2]}, "trajectory='random'"),
    ],
)
def test_bad_kwargs_raise_clear_errors(kwargs, word):
    with pytest.raises(ConfigError, match=word.replace("(", r"\(").replace(")", r"\)")):
        gym.make("PDR-Track-v0", **kwargs)


def test_vector_bad_actions():
    v = gym.make_vec("PDR-Track-v0", num_envs=3)
    v.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        v.step(np.full((3, 3), np.nan))


def test_random_action_soak_never_yields_nan():
    """10^5 agent steps with random actions, randomised plants and no baseline: no NaN, only clean ends."""
    v = PDRTrackVectorEnv(num_envs=200, trajectory="random", n_via_points=1, baseline=None,
                          randomize={"m_MP": 0.5, "m_c": 0.5, "viscous_friction": 0.5})
    obs, _ = v.reset(seed=0)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(500):
        obs, r, term, trunc, info = v.step(rng.uniform(-1, 1, (200, 3)))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(r))
        ends += int(term.sum())
        assert set(info["termination_reason"][term]) <= {"joint_limit", "near_singular", "diverged"}
    assert ends > 0  # random forces do drive robots out


def test_rgb_array_render():
    e = gym.make("PDR-Track-v0", render_mode="rgb_array")
    e.reset(seed=0)
    f0 = e.render()
    for _ in range(30):
        e.step(np.zeros(3, np.float32))
    f1 = e.render()
    assert f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    assert not np.array_equal(f0, f1)
    e.close()


def test_sb3_vecenv_adapter_same_step_autoreset():
    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

    v = PDRTrackSB3VecEnv(num_envs=3, seed=0, trajectory="random", n_via_points=1)
    obs = v.reset()
    assert obs.shape == (3, 22)
    for k in range(100):
        obs, r, done, infos = v.step(np.zeros((3, 3), np.float32))
    assert done.all() and all("terminal_observation" in i and i["TimeLimit.truncated"] for i in infos)
    assert np.all(obs[:, 21] == 0.0)  # already reset: phase 0


def test_default_yaml_equals_the_env_defaults():
    from pdr_gym.config import configs_dir
    from pdr_gym.envs.config import EnvConfig

    assert EnvConfig.from_yaml(configs_dir() / "env" / "default.yaml") == EnvConfig()
    # every option is in the file (it mirrors the defaults; nothing left to the dataclass alone)
    from pdr_gym.config import load_yaml

    assert set(load_yaml(configs_dir() / "env" / "default.yaml")) == set(EnvConfig.field_names())
    assert EnvConfig.from_yaml(configs_dir() / "env" / "default.yaml", segment_time=2.0).segment_time == 2.0


def test_record_video_wrapper_writes_a_video(tmp_path):
    env = gym.wrappers.RecordVideo(
        gym.make("PDR-Track-v0", render_mode="rgb_array", trajectory="random", n_via_points=1),
        str(tmp_path), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(np.zeros(3, np.float32))
        done = term or trunc
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 10_000


def test_every_option_is_in_the_docstring_arguments_table_and_in_readme():
    import re
    from pathlib import Path

    from pdr_gym.envs.config import EnvConfig
    from pdr_gym.envs.pdr_track import PDRTrackEnv

    doc = PDRTrackEnv.__doc__ or ""
    table = doc[doc.index("## Arguments"):]
    documented = set(re.findall(r"^\s*\| ``(\w+)``", table, flags=re.M))
    assert set(EnvConfig.field_names()) <= documented, set(EnvConfig.field_names()) - documented
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    missing = [n for n in EnvConfig.field_names() if f"`{n}`" not in readme]
    assert not missing, missing


@pytest.mark.parametrize("kw", [{}, {"integrator": "const_accel", "baseline": None},
                                {"obs_noise_position": 1e-4}, {"baseline": "pd", "action_delay": 1}],
                         ids=["kernel", "const_accel, no baseline", "observation noise", "action delay"])
def test_the_vector_infos_entries_are_the_states_after_the_step_and_stay_as_they_were(kw):
    """The vector env's info entries (written by the kernel into the step's own block where the step is the kernel
    call, copied from the state elsewhere; the robots that reset, from the state after their reset) are the state's
    columns as the step left them, and later steps do not change them: a parallel batch (above SERIAL_MAX), with
    episodes ending and robots resetting (no baseline: random actions drive robots into their joint limits), on the
    kernel's path and on the paths where Python writes around it. On the kernel's path the entries are views of the
    block the kernel was handed (so the copy of the state's columns is gone, not merely equal)."""
    from pdr_gym.envs.core import INFO_FIELDS

    n = 96
    venv = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", trajectory="random", **kw)
    venv.reset(seed=0)
    core = venv.unwrapped.core
    kernel, handed = core._kernel, []

    def spy(*args):  # the info array each kernel call gets (its last argument)
        handed.append(args[-1])
        return kernel(*args)

    core._kernel = spy
    rng = np.random.default_rng(1)
    kept: list[tuple[dict, dict]] = []
    resets = 0
    for step in range(60):
        _, _, term, trunc, info = venv.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
        resets += int(np.count_nonzero(term | trunc))
        block = core.X[:, core._info_cols]
        state = {key: block[:, 3 * k:3 * k + 3].copy() for k, (key, _) in enumerate(INFO_FIELDS)}
        for key in state:
            np.testing.assert_array_equal(info[key], state[key], err_msg=f"step {step}, {key}")
        if core.kernel_only:  # the kernel wrote this step's block, and the info's entries are views of it
            assert handed[-1].shape == (n, 21) and np.shares_memory(info["tracking_error"], handed[-1])
        else:  # Python writes around the kernel: the kernel writes none, the block is copied after the step
            assert handed[-1].shape[0] == 0
        if step % 10 == 0:
            kept.append((info, state))
    for info, state in kept:
        for key in state:
            np.testing.assert_array_equal(info[key], state[key])
    if kw.get("baseline", "fuzzy") is None:
        assert resets > 0
