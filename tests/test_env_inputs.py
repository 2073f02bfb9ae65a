"""PDR-Track-v0's inputs and copies: pickling/deepcopy, per-robot random streams, numpy scalars, reset options,
baseline kwargs, the compile notice and the video frame rate."""

import copy
import os
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401  (registers the env)
from pdr_gym import ConfigError
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import POS_SCALE
from pdr_gym.envs.pdr_track_vector import PDRTrackVectorEnv
from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv
from pdr_gym.kinematics import forward_kinematics, inverse_kinematics
from pdr_gym.trajectory import ViaPointTrajectory

SHORT = {"trajectory": "random", "n_via_points": 1}  # 1 s, 100-step episodes
NOISY = {"obs_noise_position": 1e-3, "obs_noise_velocity": 1e-2, "meas_noise_position": 1e-4,
         "meas_noise_velocity": 1e-3, "actuator_noise": 2.0, "pushes": {"count": 2, "force": 8.0, "duration": 0.1}}


def assert_same(a, b):
    """Equal, exactly: arrays, numbers, strings, dicts and lists of them."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    else:
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------------------------- item 3: copies
class _Single:
    """Drives a single env (gym.make or its unwrapped env) like a vector of one, resetting when an episode ends."""

    def __init__(self, env):
        self.env, self.done = env, False

    def reset(self, seed):
        self.done = False
        return self.env.reset(seed=seed)

    def step(self, a):
        if self.done:
            self.done = False
            return self.env.reset()
        out = self.env.step(a[0])
        self.done = out[2] or out[3]
        return out


class _Vec:
    def __init__(self, env):
        self.env = env

    def reset(self, seed):
        return self.env.reset(seed=seed)

    def step(self, a):
        return self.env.step(a)


class _SB3:
    def __init__(self, env):
        self.env = env

    def reset(self, seed):
        self.env.seed(seed)
        return self.env.reset()

    def step(self, a):
        return self.env.step(a)


def make_kind(kind, kw):
    if kind == "make":
        return _Single(gym.make("PDR-Track-v0", **kw)), 1
    if kind == "unwrapped":
        return _Single(gym.make("PDR-Track-v0", **kw).unwrapped), 1
    if kind == "vector":
        return _Vec(gym.make_vec("PDR-Track-v0", num_envs=3, **kw)), 3
    return _SB3(PDRTrackSB3VecEnv(num_envs=3, **kw)), 3


def _copy(obj, how):
    return copy.deepcopy(obj) if how == "deepcopy" else pickle.loads(pickle.dumps(obj))


@pytest.mark.parametrize("kind", ["make", "unwrapped", "vector", "sb3"])
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
@pytest.mark.parametrize("kw", [{}, NOISY, {"action_delay": 2, "randomize": {"m_MP": 0.3}}],
                         ids=["plain", "noise+pushes", "delay+randomize"])
def test_a_copy_steps_exactly_as_the_original(kind, how, kw):
    orig, n = make_kind(kind, {**SHORT, **kw})
    rng = np.random.default_rng(0)
    orig.reset(seed=1)
    for _ in range(7):
        orig.step(rng.uniform(-1, 1, (n, 3)).astype(np.float32))
    dup = _copy(orig, how)
    times = []
    for k in range(130):  # crosses the end of the 100-step episode into the next
        if k == 60:  # and a seeded reset of both
            assert_same(orig.reset(seed=1), dup.reset(seed=1))
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        out_o, out_d = orig.step(a), dup.step(a)
        assert_same(out_o, out_d)
        times.append(dup.env.unwrapped.core.t.copy() if kind != "sb3" else dup.env.core.t.copy())
    assert np.ptp(np.array(times)) > 0.5  # the copy moves (its time advanced by more than half a second)


def test_a_copy_is_independent_of_the_original():
    env = gym.make("PDR-Track-v0")
    env.reset(seed=0)
    dup = copy.deepcopy(env)
    for _ in range(5):
        dup.step(np.ones(3, np.float32))
    assert env.unwrapped.core.t[0] == 0.0 and dup.unwrapped.core.t[0] == pytest.approx(0.05)
    assert not np.shares_memory(env.unwrapped.core.X, dup.unwrapped.core.X)
    o1, *_ = env.step(np.zeros(3, np.float32))
    o2, *_ = copy.deepcopy(env).step(np.zeros(3, np.float32))
    assert not np.array_equal(o1, o2)  # the copy took the original's state after its step, not before


# ---------------------------------------------------------------------------------------------- item 6: seeds
OPTIONS = {
    "obs_noise_position": {"obs_noise_position": 2e-3},
    "obs_noise_velocity": {"obs_noise_velocity": 2e-2},
    "meas_noise_position": {"meas_noise_position": 2e-4},
    "meas_noise_velocity": {"meas_noise_velocity": 2e-3},
    "actuator_noise": {"actuator_noise": 3.0},
    "pushes": {"pushes": {"count": 3, "force": 10.0, "duration": 0.1}},
    "randomize": {"randomize": {"m_MP": 0.3, "viscous_friction": 0.2}},
    "action_delay": {"action_delay": 2},
    "all": {**NOISY, "randomize": {"m_c": 0.2}, "action_delay": 1},
}


@pytest.mark.parametrize("option", list(OPTIONS))
def test_vector_robot_i_is_the_single_env_seeded_s_plus_i(option):
    n, seed = 4, 11
    kw = {**SHORT, **OPTIONS[option]}
    venv = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", **kw)
    envs = [gym.make("PDR-Track-v0", **kw) for _ in range(n)]
    ov, _ = venv.reset(seed=seed)
    np.testing.assert_allclose(ov, np.array([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]), atol=1e-9)
    rng = np.random.default_rng(0)
    done = np.zeros(n, bool)
    resets = 0
    for _ in range(215):  # 100-step episodes: two autoresets per robot
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        ov, rv, tv, trv, iv = venv.step(a)
        for i, e in enumerate(envs):
            if done[i]:
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, info = e.step(a[i])
                np.testing.assert_allclose(iv["tracking_error"][i], info["tracking_error"], rtol=0, atol=1e-12)
            done[i] = te or tr
            np.testing.assert_allclose(ov[i], o, rtol=0, atol=1e-9)
            assert rv[i] == pytest.approx(r, abs=1e-9)
            assert (tv[i], trv[i]) == (te, tr)
    assert resets >= 2 * n


@pytest.mark.parametrize("option", ["obs_noise_position", "meas_noise_velocity", "actuator_noise", "pushes", "all"])
def test_sb3_robot_i_is_the_single_env_seeded_s_plus_i(option):
    n, seed = 3, 5
    kw = {**SHORT, **OPTIONS[option]}
    venv = PDRTrackSB3VecEnv(num_envs=n, seed=seed, **kw)
    envs = [gym.make("PDR-Track-v0", **kw) for _ in range(n)]
    ov = venv.reset()
    np.testing.assert_allclose(ov, np.array([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]), atol=1e-9)
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(210):
        a = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
        ov, rv, dv, infos = venv.step(a)
        for i, e in enumerate(envs):
            o, r, te, tr, _ = e.step(a[i])
            assert rv[i] == pytest.approx(r, abs=1e-6)  # float32 rewards
            assert dv[i] == (te or tr)
            if te or tr:  # same-step autoreset: the terminal observation in the info, the next episode's first
                ends += 1
                np.testing.assert_allclose(infos[i]["terminal_observation"], o, rtol=0, atol=1e-9)
                o, _ = e.reset()
            np.testing.assert_allclose(ov[i], o, rtol=0, atol=1e-9)
    assert ends >= 2 * n


# ---------------------------------------------------------------------------------------------- item 7: numpy scalars
NUMPY_OPTIONS = [
    {"trajectory": "random", "n_via_points": np.int64(3)},
    {"trajectory": "random", "trajectory_seeds": [np.int64(3), np.uint32(4)]},
    {"segment_time": np.float32(0.75)},
    {"sim_freq": np.float32(1000)},
    {"sim_freq": np.int64(2000), "control_freq": np.int32(100)},
    {"control_freq": np.float64(50.0)},
    {"integrator_substeps": np.int64(2)},
    {"residual_scale": np.float32(5)},
    {"residual_scale": np.int16(5)},
    {"error_scale": np.float32(0.004)},
    {"action_cost": np.float32(0.02)},
    {"max_step_cost": np.int64(5)},
    {"termination_penalty": np.float64(100.0)},
    {"obs_noise_position": np.float32(1e-3)},
    {"obs_noise_velocity": np.float32(1e-2)},
    {"action_delay": np.int64(2)},
    {"min_elevation": np.float32(0.2)},
    {"meas_noise_position": np.float32(1e-4)},
    {"meas_noise_velocity": np.float32(1e-3)},
    {"meas_filter_cutoff": np.float32(50)},
    {"meas_delay": np.float32(0.002)},
    {"command_delay": np.float64(0.003)},
    {"actuator_noise": np.float32(1.0)},
    {"actuator_lag": np.float32(0.004)},
    {"pushes": {"count": np.int64(2)}},
    {"pushes": {"count": np.int8(2), "force": np.float32(3.0), "duration": np.float16(0.125)}},
    {"randomize": {"m_MP": np.float32(0.25), "viscous_friction": np.float64(0.1)}},
    {"params": {"m_c": np.float32(0.5), "force_limit": np.int64(80)}},
    {"baseline": "pd", "baseline_kwargs": {"kp": np.float32(2000.0), "kd": np.int64(40)}},
]


def _python(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, dict):
        return {k: _python(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_python(x) for x in v]
    return v


@pytest.mark.parametrize("kw", NUMPY_OPTIONS, ids=lambda kw: "-".join(kw))
def test_numpy_scalars_are_accepted_as_the_numbers_they_hold(kw):
    cfg = EnvConfig.from_kwargs(**kw)
    assert cfg == EnvConfig.from_kwargs(**_python(kw))
    for name in EnvConfig.field_names():  # stored as Python numbers (baseline_kwargs go to the controller as given)
        v = getattr(cfg, name)
        if name == "baseline_kwargs":
            continue
        values = v.values() if isinstance(v, dict) else v if isinstance(v, tuple) else [v]
        assert not any(isinstance(x, np.generic) for x in values), name
    a = gym.make("PDR-Track-v0", **kw)
    b = gym.make("PDR-Track-v0", **_python(kw))
    assert_same(a.reset(seed=3), b.reset(seed=3))
    for _ in range(3):
        assert_same(a.step(np.full(3, 0.3, np.float32)), b.step(np.full(3, 0.3, np.float32)))


@pytest.mark.parametrize("kw, word", [
    ({"n_via_points": np.bool_(True)}, "n_via_points"),
    ({"sim_freq": np.bool_(True)}, "sim_freq"),
    ({"min_elevation": False}, "min_elevation"),
    ({"randomize": {"m_MP": True}}, "randomize"),
    ({"residual_scale": np.float32("nan")}, "residual_scale"),
    ({"pushes": {"count": np.float64(2.5)}}, "count"),
    ({"params": {"m_c": np.bool_(True)}}, "m_c"),
])
def test_numpy_scalars_are_still_checked(kw, word):
    with pytest.raises(ConfigError, match=word):
        EnvConfig.from_kwargs(**kw)


# ---------------------------------------------------------------------------------------------- item 8: reset options
HOME = [0.0, 0.0, -0.3557]


def long_path(k=13):
    """k reachable points inside the carriage travel: a loop around the home pose, back home."""
    ang = np.linspace(0.0, 2.0 * np.pi, k - 1)
    P = np.stack([0.04 * np.cos(ang), 0.04 * np.sin(ang), -0.40 + 0.02 * np.sin(2 * ang)], axis=1)
    return np.vstack([HOME, P[:-1], HOME])


@pytest.mark.parametrize("k", [13, 30])
@pytest.mark.parametrize("make", ["single", "vector"])
def test_a_path_of_any_length_is_tracked(k, make):
    P = long_path(k)
    env = gym.make("PDR-Track-v0", segment_time=0.4) if make == "single" else \
        PDRTrackVectorEnv(num_envs=2, segment_time=0.4)
    obs, _ = env.reset(seed=0, options={"via_points": P})
    core = env.unwrapped.core
    assert core.k_max >= k and np.all(core.nseg == k - 1)
    ref = ViaPointTrajectory(inverse_kinematics(P, env.unwrapped.config.params), 0.4)
    n_steps = int(round(ref.duration * 100))
    for s in range(1, n_steps + 1):
        a = np.zeros(3, np.float32) if make == "single" else np.zeros((2, 3), np.float32)
        obs, r, term, trunc, info = env.step(a)
        o = obs if make == "single" else obs[1]
        # the kernel's reference (observation 6-8) is the K-point trajectory at the step's end
        np.testing.assert_allclose(o[6:9] * POS_SCALE, ref.evaluate(s / 100)[0], rtol=0, atol=1e-6)
        assert not np.any(term) and np.all(np.abs(info["tracking_error"]) < 0.01)
    assert np.all(trunc)


def test_after_a_long_path_the_vector_env_tracks_short_trajectories_again():
    env = PDRTrackVectorEnv(num_envs=2, **SHORT)
    env.reset(seed=0, options={"via_points": long_path(13)})  # draws nothing from the robots' generators
    trunc = np.zeros(2, bool)
    while not trunc.all():
        _, _, term, trunc, _ = env.step(np.zeros((2, 3)))
        assert not term.any()
    assert env.core.k_max == 13
    ref = PDRTrackVectorEnv(num_envs=2, **SHORT)
    assert_same(env.step(np.zeros((2, 3)))[0], ref.reset(seed=0)[0])  # the autoreset: ref's first trajectory
    assert np.all(env.core.nseg == 1) and np.all(env.core.via[:, 2:] == env.core.via[:, 1:2])
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, (2, 3))
        assert_same(env.step(a)[:4], ref.step(a)[:4])


def test_a_path_outside_the_carriage_travel_is_refused_at_reset():
    env = gym.make("PDR-Track-v0")
    with pytest.raises(ConfigError) as exc:
        env.reset(options={"via_points": [HOME, [0.0, 0.0, 0.5]]})
    msg = str(exc.value)
    for part in ("via_points'][1]", "[0.0, 0.0, 0.5]", "d1 = 0.8557 m", "carriage 1", "[-0.6, 0.05]", "travel"):
        assert part in msg, (part, msg)
    low = forward_kinematics(np.array([-0.5, -0.62, -0.5]), env.unwrapped.config.params)  # carriage 2 below d_min
    with pytest.raises(ConfigError, match=r"via_points'\]\[2\] = .* needs d2 = -0.62 m.*\[-0.6, 0.05\]"):
        env.reset(options={"via_points": [HOME, [0.0, 0.0, -0.4], low]})


@pytest.mark.parametrize("bad", [
    "abc",
    [["a", "b", "c"], ["d", "e", "f"]],
    [[0.0, 0.0, -0.35], [0.0, 0.0]],
    [[0.0, 0.0, -0.35], [0.0, 0.0, [1.0]]],
    [HOME, {"x": 1}],
    [[True, False, True], [False, False, False]],
    [HOME],
    [HOME, [0.0, np.nan, -0.4]],
    np.zeros((3, 2)),
])
def test_malformed_via_points_raise_a_config_error(bad):
    env = gym.make("PDR-Track-v0")
    with pytest.raises(ConfigError, match="via_points"):
        env.reset(options={"via_points": bad})


def test_a_refused_reset_changes_nothing():
    kw = {**SHORT, "randomize": {"m_MP": 0.3}, "obs_noise_position": 1e-3}
    a, b = gym.make("PDR-Track-v0", **kw), gym.make("PDR-Track-v0", **kw)
    a.reset(seed=0)
    b.reset(seed=0)
    with pytest.raises(ConfigError):
        a.reset(options={"via_points": [HOME, [0.0, 0.0, 0.5]]})
    with pytest.raises(ConfigError):
        a.reset(options={"trajectory_seed": -1})
    assert_same(a.reset(), b.reset())


@pytest.mark.parametrize("seed", [3, -1, "x", 1_000_000])
@pytest.mark.parametrize("make", ["single", "vector"])
def test_trajectory_seed_on_the_paper_trajectory_is_refused(seed, make):
    env = gym.make("PDR-Track-v0") if make == "single" else gym.make_vec("PDR-Track-v0", num_envs=2)
    with pytest.raises(ConfigError, match=r"trajectory_seed.*trajectory='paper'.*trajectory='random'"):
        env.reset(seed=0, options={"trajectory_seed": seed})
    env.reset(seed=0, options={"trajectory_seed": None})  # None: not given


def test_trajectory_seed_and_via_points_together_are_refused():
    env = gym.make("PDR-Track-v0", trajectory="random")
    with pytest.raises(ConfigError, match="not both"):
        env.reset(options={"trajectory_seed": 3, "via_points": long_path(5)})
    with pytest.raises(ConfigError, match="non-negative integer"):
        env.reset(options={"trajectory_seed": "x"})


@pytest.mark.parametrize("baseline", ["pd", "computed_torque"])
@pytest.mark.parametrize("kwargs, key", [
    ({"kp": "x"}, "kp"),
    ({"kd": "fast"}, "kd"),
    ({"kp": [1.0, 2.0]}, "kp"),
    ({"kd": None}, "kd"),
    ({"kp": -1.0}, "kp"),
])
def test_bad_baseline_kwargs_name_the_key(baseline, kwargs, key):
    with pytest.raises(ConfigError, match=rf"baseline_kwargs.*\.{key} must be a finite number >= 0") as exc:
        gym.make("PDR-Track-v0", baseline=baseline, baseline_kwargs=kwargs)
    assert repr(next(iter(kwargs.values()))) in str(exc.value)


@pytest.mark.parametrize("baseline, key", [("pd", "gravity_compensation"), ("computed_torque", "friction_compensation")])
def test_bad_baseline_flags_name_the_key(baseline, key):
    with pytest.raises(ConfigError, match=rf"{key} must be true or false, got 'no'"):
        gym.make("PDR-Track-v0", baseline=baseline, baseline_kwargs={key: "no"})
    gym.make("PDR-Track-v0", baseline=baseline, baseline_kwargs={key: False})


# ---------------------------------------------------------------------------------------------- item 13: compile notice
def test_a_cold_numba_cache_is_announced_once_and_a_warm_one_is_silent(tmp_path):
    from pdr_gym._compile_notice import MESSAGE

    code = ("import numpy as np, pdr_gym.servo as s\n"
            "s._layout(np.zeros((1, 32)))\n"
            "s._index_stepping(np.zeros((2, s.NZ), dtype=np.int64), np.ones(2, dtype=np.bool_))\n")
    # numba's cache empty and the shipped kernels (pdr_gym.kernel_cache; a checkout may have them built in place) off
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PDR_GYM_SHIPPED_KERNELS": "0"}
    env.pop("NUMBA_DISABLE_JIT", None)
    root = Path(__file__).resolve().parent.parent
    def run() -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True, text=True,
                              timeout=300)

    cold = run()
    assert cold.returncode == 0, cold.stderr
    assert cold.stderr.count(MESSAGE) == 1, cold.stderr  # two functions compiled, one line
    warm = run()
    assert warm.returncode == 0, warm.stderr
    assert MESSAGE not in warm.stderr and "pdr_gym" not in warm.stderr, warm.stderr


# ---------------------------------------------------------------------------------------------- item 14: video rate
@pytest.mark.parametrize("control_freq", [100.0, 50.0, 12.5])
def test_render_fps_is_the_agent_rate(control_freq, tmp_path):
    kw = {"control_freq": control_freq}
    expected = int(control_freq) if float(control_freq).is_integer() else control_freq
    env = gym.make("PDR-Track-v0", render_mode="rgb_array", **kw)
    assert env.metadata["render_fps"] == expected
    assert gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), disable_logger=True).frames_per_sec == expected
    assert gym.make_vec("PDR-Track-v0", num_envs=2, **kw).metadata["render_fps"] == expected
    assert PDRTrackSB3VecEnv(num_envs=2, **kw).metadata["render_fps"] == expected
    assert gym.make("PDR-Track-v0").metadata["render_fps"] == 100  # another env's rate is its own


def test_recorded_video_plays_in_real_time(tmp_path):
    moviepy = pytest.importorskip("moviepy")
    env = gym.wrappers.RecordVideo(
        gym.make("PDR-Track-v0", render_mode="rgb_array", trajectory="random", n_via_points=1, control_freq=50.0),
        str(tmp_path / "videos"), episode_trigger=lambda e: True, disable_logger=True)
    env.reset(seed=0)
    done, t = False, 0.0
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(3, np.float32))
        done, t = term or trunc, info["time"]
    env.close()
    (video,) = (tmp_path / "videos").glob("*.mp4")
    with moviepy.VideoFileClip(str(video)) as clip:
        assert clip.fps == pytest.approx(50.0)
        assert clip.duration == pytest.approx(t, abs=2.5 / 50)  # one frame per step, plus the reset frame


@pytest.mark.parametrize("make", ["single", "vector", "sb3"])
def test_numpy_integer_seeds_are_the_seeds_they_hold(make):
    if make == "sb3":
        a, b = PDRTrackSB3VecEnv(num_envs=2, seed=np.int64(3), **SHORT), PDRTrackSB3VecEnv(num_envs=2, seed=3, **SHORT)
        assert_same(a.reset(), b.reset())
        return
    mk = (lambda: gym.make("PDR-Track-v0", **SHORT)) if make == "single" else \
        (lambda: gym.make_vec("PDR-Track-v0", num_envs=np.int64(2), **SHORT))
    assert_same(mk().reset(seed=np.int64(3)), mk().reset(seed=3))


# ---------------------------------------------------------------------------------------------- the generic path
def test_observation_noise_on_the_generic_path_is_the_compiled_paths():
    from pdr_gym.controllers import FuzzyController

    class MyFuzzy(FuzzyController):  # not the built-in type: the Python servo loop
        pass

    kw = {**SHORT, "obs_noise_position": 1e-3, "obs_noise_velocity": 1e-2}
    a, b = gym.make("PDR-Track-v0", **kw), gym.make("PDR-Track-v0", baseline=MyFuzzy(), **kw)
    assert not b.unwrapped.core.compiled
    np.testing.assert_allclose(a.reset(seed=2)[0], b.reset(seed=2)[0], atol=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(50):
        act = rng.uniform(-1, 1, 3).astype(np.float32)
        np.testing.assert_allclose(a.step(act)[0], b.step(act)[0], atol=1e-6)


# ---------------------------------------------------------------------------------------------- the single env's step
def _bits(x):
    """What a step returned, to the bit: arrays by dtype, shape and bytes (signed zeros, NaN payloads), other values
    by type and repr; dicts and tuples entry by entry."""
    if isinstance(x, dict):
        return {k: _bits(v) for k, v in x.items()}
    if isinstance(x, tuple):
        return tuple(_bits(v) for v in x)
    if isinstance(x, np.ndarray):
        return ("array", x.dtype.str, x.shape, x.tobytes())
    return (type(x).__name__, repr(x))


@pytest.mark.parametrize("env_id", ["PDR-Track-v0", "PDR-Track-v1"])
def test_the_single_envs_own_step_returns_what_the_cores_general_step_returns(env_id):
    """The common task's step puts the action in the env's float64 buffer and calls the kernel's compiled entry
    directly (TrackingCore.advance_all); it returns, to the bit, what the general path (core.advance with the action
    as given) returns, for every kind of action the env takes, through terminations and resets."""
    fast = gym.make(env_id, trajectory="random", n_via_points=1, residual_scale=60.0).unwrapped
    slow = gym.make(env_id, trajectory="random", n_via_points=1, residual_scale=60.0).unwrapped
    assert fast._kernel_only and fast.core.kernel_only
    slow._kernel_only = False  # the general path
    rng = np.random.default_rng(5)
    kinds = [
        lambda: rng.uniform(-1, 1, 3).astype(np.float32),
        lambda: rng.uniform(-1.5, 1.5, 3),                        # float64, clipped
        lambda: rng.uniform(-1, 1, 6).astype(np.float32)[::2],    # not contiguous
        lambda: rng.uniform(-1, 1, 3).astype(np.float16),
        lambda: [float(v) for v in rng.uniform(-1, 1, 3)],        # a list
        lambda: rng.integers(-1, 2, 3),                           # integers
        lambda: np.array([-0.0, 0.0, -0.0], np.float32),          # signed zeros
    ]
    assert _bits(fast.reset(seed=4)) == _bits(slow.reset(seed=4))
    ends = 0
    for k in range(1200):  # v0: 100 steps an episode, v1: 500
        a = kinds[k % len(kinds)]()
        out = fast.step(a)
        assert _bits(out) == _bits(slow.step(a)), k
        if out[2] or out[3]:
            ends += 1
            assert _bits(fast.reset()) == _bits(slow.reset())
    assert ends >= 2  # terminations (60 N of residual on random actions) or the episodes' ends, and their resets
    X = fast.core.X.copy()
    for bad in (np.array([0.0, np.nan, 0.0], np.float32), np.array([np.inf, 0.0, 0.0])):
        with pytest.raises(ValueError, match=r"action must be finite") as fast_error:
            fast.step(bad)
        with pytest.raises(ValueError, match=r"action must be finite") as slow_error:
            slow.step(bad)
        assert str(fast_error.value) == str(slow_error.value)
        np.testing.assert_array_equal(fast.core.X, X)  # a refused action changes nothing
