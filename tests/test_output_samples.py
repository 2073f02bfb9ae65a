"""The fuzzy baseline's sampled centroid (``output_samples``, MATLAB's Mamdani default of 101 samples).

Checked three ways: against scikit-fuzzy's functional Mamdani API on the same
101-sample discretisation (:class:`SkfuzzyFuzzyController` with
``output_samples``), against a brute-force evaluation of MATLAB's formula written
out here, and the compiled kernel against the numpy evaluator (per error and in
closed loop). The exact centroid stays the default, unchanged.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import skfuzzy as fuzz

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym import servo as S
from pdr_gym.config import configs_dir, load_yaml
from pdr_gym.controllers import FuzzyController, make_controller
from pdr_gym.controllers.fuzzy import DEFAULT_INPUT_PARAMS, DEFAULT_OUTPUT_PARAMS
from pdr_gym.controllers.fuzzy_skfuzzy import SkfuzzyFuzzyController
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams
from pdr_gym.rollout import rollout
from pdr_gym.trajectory import paper_trajectory

TIGHT = 1e-9  # output units; what is achieved is ~1e-13 (rounding)
M101 = FuzzyController(output_samples=101)
EXACT = FuzzyController()

#: Paper trajectory (default plant, 1 kHz RK4, 1 s segments), per-joint RMSE and max |error|, m.
EXACT_PAPER_RMSE = np.array([1.0302e-3, 1.0483e-3, 1.3400e-3])
SAMPLED101_PAPER_RMSE = np.array([1.0984e-3, 1.1102e-3, 1.5327e-3])
SAMPLED101_PAPER_MAX = np.array([1.932e-3, 1.984e-3, 2.867e-3])

CUSTOM = dict(
    input_sets={
        "NLI": [-40.0, -30.0, -5.0, -3.0],
        "NSI": [[-5.0, -2.5, 0.0], [-4.0, -1.0, 0.0], [-3.0, -1.5, -0.5]],
        "IZ": [-0.7, 0.0, 0.4],
        "PSI": [0.0, 0.5, 3.0],
        "PLI": [2.0, 6.0, 47.0, 47.0],
    },
    # wide triangles (many samples each), one touching its neighbour with vertical edges
    output_sets={"NLO": [-47.0, -40.0, -30.0], "NSO": [-30.0, -20.0, -20.0], "OZ": [-20.0, -20.0, 5.0],
                 "PSO": [10.0, 20.0, 21.0]},
    output_gain=3.0,
)


def _errors(seed: int, n: int = 1500) -> np.ndarray:
    rng = np.random.default_rng(seed)
    bp = np.unique(DEFAULT_INPUT_PARAMS.ravel())
    near = np.concatenate([bp, bp + 1e-9, bp - 1e-9, bp + 1e-3, bp - 1e-3])
    return np.concatenate([rng.uniform(-50.0, 50.0, n // 2), rng.uniform(-3.0, 3.0, n // 2), near,
                           [0.0, 0.1, 0.25, 2.0, 47.0, 60.0, -60.0]])


def _on_joint(ctrl: FuzzyController, e: np.ndarray, joint: int) -> np.ndarray:
    batch = np.random.default_rng(joint).uniform(-5.0, 5.0, (e.size, 3))
    batch[:, joint] = e
    return ctrl.evaluate(batch)[:, joint]


def _matlab_brute_force(e: float, joint: int, n: int, ip=DEFAULT_INPUT_PARAMS, op=DEFAULT_OUTPUT_PARAMS,
                        lo: float = -47.0, hi: float = 47.0) -> float:
    """MATLAB's Mamdani centroid written out: every sample, every rule, discrete weighted mean."""
    x = min(max(e, lo), hi)
    step = (hi - lo) / (n - 1)
    num = den = 0.0
    for i in range(n):
        y = lo + step * i
        mu = 0.0
        for k in range(5):
            a, b, c, d = ip[joint, k]
            h = min(1.0 if x >= b else (x - a) / (b - a) if x > a else 0.0,
                    1.0 if x <= c else (d - x) / (d - c) if x < d else 0.0)
            oa, ob, oc = op[joint, k]
            t = 1.0 if y == ob else (y - oa) / (ob - oa) if oa < y < ob else (oc - y) / (oc - ob) if ob < y < oc else 0.0
            mu = max(mu, min(h, t))
        num += y * mu
        den += mu
    return num / den if den > 0.0 else 0.0


@pytest.fixture(scope="module")
def ref101() -> SkfuzzyFuzzyController:
    return SkfuzzyFuzzyController(output_samples=101, step=0.1)


# --------------------------------------------------------------------------- numpy against scikit-fuzzy


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_sampled_matches_skfuzzy_same_discretisation(joint: int, ref101: SkfuzzyFuzzyController) -> None:
    e = _errors(300 + joint)
    ref = ref101.outputs(e, joint)
    diff = np.abs(_on_joint(M101, e, joint) - ref)
    assert diff.max() <= TIGHT, (e[diff.argmax()], diff.max())
    assert np.all(np.abs(ref[np.abs(e) > 0.05]) > 1.0)  # not trivially zero
    # and the scalar path of the reference
    for v in (-60.0, -1.5, -0.1, 0.05, 0.25, 1.2, 47.0):
        assert ref101.output(v, joint) == pytest.approx(_on_joint(M101, np.array([v]), joint)[0], abs=TIGHT)


@pytest.mark.parametrize("n", [2, 7, 50, 1001])
def test_other_sample_counts_and_custom_sets_match_skfuzzy(n: int) -> None:
    fast = FuzzyController(**CUSTOM, output_samples=n)
    ref = SkfuzzyFuzzyController(**CUSTOM, step=0.1, output_samples=n)
    e = _errors(400 + n, 300)
    for joint in range(3):
        diff = np.abs(_on_joint(fast, e, joint) - ref.outputs(e, joint))
        assert diff.max() <= TIGHT, (n, joint, diff.max())


def test_sampled_matches_brute_force_matlab_formula() -> None:
    e = np.concatenate([np.random.default_rng(5).uniform(-3.0, 3.0, 40), [-47.0, -2.0, -0.15, 0.0, 0.2, 1.5, 2.0, 50.0]])
    for joint in range(3):
        fast = _on_joint(M101, e, joint)
        slow = np.array([_matlab_brute_force(v, joint, 101) for v in e])
        np.testing.assert_allclose(fast, slow, rtol=0, atol=TIGHT)
    c = FuzzyController(**CUSTOM, output_samples=33)
    from pdr_gym.controllers.fuzzy import validate_fuzzy_params

    _, ip, op, _ = validate_fuzzy_params(CUSTOM["input_sets"], CUSTOM["output_sets"])
    for joint in range(3):
        slow = np.array([_matlab_brute_force(v, joint, 33, ip, op) for v in e])
        np.testing.assert_allclose(_on_joint(c, e, joint), slow, rtol=0, atol=TIGHT)


def test_known_values_and_difference_from_exact() -> None:
    # Only PLI fires for e >= 2: samples 46.06 (membership 0.06) and 47 (1).
    plo = (46.06 * 0.06 + 47.0) / 1.06
    for v in (2.0, 10.0, 47.0, 60.0):
        np.testing.assert_allclose(M101.evaluate(np.full(3, v)), plo, atol=1e-12)
        np.testing.assert_allclose(M101.evaluate(np.full(3, -v)), -plo, atol=1e-12)
    assert abs(plo - 140.0 / 3.0) > 0.25  # the exact centroid of PLO is 46.667
    # Only PSI fires on [0.3, 1]: the three NSO samples are symmetric about 23.5.
    np.testing.assert_allclose(M101.evaluate(np.array([0.5, 0.7, 1.0])), 23.5, atol=1e-12)
    np.testing.assert_allclose(M101.evaluate(np.zeros(3)), 0.0, atol=1e-15)
    # e = 0.1 cm: IZ = 0.5 (one sample, at 0), PSI = 0.1 (samples 22.56, 23.5, 24.44 at 0.06, 0.1, 0.06).
    h = 0.1
    expected = (23.5 * h + 22.56 * 0.06 + 24.44 * 0.06) / (0.5 + h + 2 * 0.06)
    assert M101.evaluate(np.array([0.1, 0.1, 0.2]))[0] == pytest.approx(expected, abs=1e-12)
    assert abs(expected - EXACT.evaluate(np.array([0.1, 0.1, 0.1]))[0]) > 0.1


def test_padding_matters_for_skfuzzy_centroid() -> None:
    """Unpadded, scikit-fuzzy's centroid (the piecewise-linear interpolant) is not MATLAB's where PLO fires."""
    x = np.linspace(-47.0, 47.0, 101)
    agg = np.fmin(1.0, fuzz.trimf(x, [46.0, 47.0, 47.0]))
    unpadded = fuzz.defuzz(x, agg, "centroid")
    assert abs(unpadded - M101.evaluate(np.full(3, 5.0))[0]) > 0.1


def test_sampled_nan_shapes_and_gain() -> None:
    out = M101.evaluate(np.array([np.nan, 0.5, -0.5]))
    assert np.isnan(out[0]) and out[1] == pytest.approx(23.5) and out[2] == pytest.approx(-23.5)
    e = np.random.default_rng(0).uniform(-4.0, 4.0, (4, 6, 3))
    assert M101.evaluate(e).shape == (4, 6, 3)
    np.testing.assert_array_equal(M101.evaluate(e).reshape(-1, 3), M101.evaluate(e.reshape(-1, 3)))
    d = np.zeros((2, 3))
    g = FuzzyController(output_gain=2.5, output_samples=101)
    np.testing.assert_allclose(g.compute(d, d, d + 0.001, d, d), 2.5 * M101.evaluate(np.full((2, 3), 0.1)), rtol=1e-15)
    odd = np.random.default_rng(1).uniform(-60.0, 60.0, (2000, 3))
    np.testing.assert_allclose(M101.evaluate(-odd), -M101.evaluate(odd), rtol=0, atol=1e-12)


def test_sampled_no_sample_fires_gives_zero() -> None:
    # 7 samples: none inside NSO/PSO [22.5, 24.5], so PSI alone gives no output
    c = FuzzyController(output_samples=7)
    np.testing.assert_array_equal(c.evaluate(np.array([0.5, -0.5, 0.7])), 0.0)
    ref = SkfuzzyFuzzyController(output_samples=7, step=0.1)
    assert ref.output(0.5, 0) == 0.0


# --------------------------------------------------------------------------- configuration


def test_default_is_exact_and_unchanged() -> None:
    assert EXACT.output_samples is None and EXACT.sample_x is None
    e = np.random.default_rng(2).uniform(-50.0, 50.0, (1000, 3))
    np.testing.assert_array_equal(FuzzyController(output_samples=None).evaluate(e), EXACT.evaluate(e))
    C, _ = S.pack_constants(EXACT, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    assert C.shape == (S.NC,) and C[S.C_FZSAMPLED] == 0.0
    C101, _ = S.pack_constants(M101, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    assert C101[S.C_FZSAMPLED] == 1.0 and C101.shape == (S.NC + 3 * int(C101[S.C_FZM]) * 6,)
    np.testing.assert_array_equal(C101[: S.C_FZSAMPLED], C[: S.C_FZSAMPLED])
    np.testing.assert_array_equal(C101[S.C_FZ:S.NC], C[S.C_FZ:S.NC])


def test_yaml_and_kwargs() -> None:
    raw = load_yaml(configs_dir() / "controllers" / "fuzzy.yaml")
    assert "output_samples" in raw and raw["output_samples"] is None
    assert FuzzyController.from_yaml(configs_dir() / "controllers" / "fuzzy.yaml").output_samples is None
    c = make_controller("fuzzy", {"output_samples": 101})
    assert c.output_samples == 101 and "output_samples=101" in repr(c)
    assert FuzzyController.from_dict({**raw, "output_samples": 101}).output_samples == 101
    assert FuzzyController(output_samples=np.int64(101)).output_samples == 101


@pytest.mark.parametrize("bad", [0, 1, -101, 2.5, 101.0, True, "101", [101]])
def test_bad_output_samples(bad) -> None:
    with pytest.raises(ConfigError, match=r"output_samples must be None.*integer >= 2.*got"):
        FuzzyController(output_samples=bad)
    with pytest.raises(ConfigError, match=r"output_samples"):
        SkfuzzyFuzzyController(output_samples=bad)


# --------------------------------------------------------------------------- the compiled kernel


@pytest.mark.parametrize("ctrl", [M101, FuzzyController(output_samples=7), FuzzyController(**CUSTOM, output_samples=64),
                                  FuzzyController(input_sets={"NSI": [-2.0, -1.0, -0.5], "IZ": [-0.1, 0.0, 0.1]},
                                                  output_samples=101)],
                         ids=["101", "7", "custom64", "gaps101"])
def test_kernel_sampled_matches_numpy(ctrl: FuzzyController) -> None:
    C, _ = S.pack_constants(ctrl, np.zeros(S.TASK.width), 1e-3, 10, 0.1, 10.0)
    rng = np.random.default_rng(1)
    bp = np.unique(np.concatenate([ctrl.input_params.ravel(), ctrl.output_params.ravel()]))
    near = np.concatenate([bp, bp + 1e-9, bp - 1e-9, bp + 1e-6, bp - 1e-6])
    e = np.concatenate([rng.uniform(-60, 60, (2000, 3)), rng.uniform(-2.5, 2.5, (2000, 3)),
                        np.repeat(near[:, None], 3, axis=1), [[0, 0.2, 0.3], [-1, 1, 2], [1e6, -1e6, 0.1]]])
    np.testing.assert_allclose(S.fuzzy_errors(C, e), ctrl.evaluate(e), rtol=0, atol=TIGHT)


@pytest.mark.parametrize("integrator, substeps", [("rk4", 1), ("euler", 1)])
def test_closed_loop_sampled_matches_reference_rollout(integrator: str, substeps: int) -> None:
    """The kernel's sampled centroid reproduces rollout() with the numpy controller to 1e-9 m."""
    P = RobotParams(coulomb_friction=1.5, coulomb_velocity_eps=0.05)
    tr = paper_trajectory(P, segment_time=0.5)
    ref = rollout(M101, tr, P, duration=2.0, integrator=integrator, substeps=substeps)
    core = TrackingCore(1, EnvConfig(params=P, baseline=M101, segment_time=0.5, integrator=integrator,
                                     integrator_substeps=substeps))
    assert core.compiled
    core.reset_envs([0], [np.random.default_rng(0)], None)
    sq = np.zeros(3)
    for k in range(200):
        core.step(np.zeros((1, 3)), np.ones(1, bool))
        sq += core.sq_err[0]
        np.testing.assert_allclose(core.d[0], ref.d[10 * (k + 1)], rtol=0, atol=1e-9)
        np.testing.assert_allclose(core.v[0], ref.d_dot[10 * (k + 1)], rtol=0, atol=1e-8)
    assert core.status[0] == S.STATUS_OK
    np.testing.assert_allclose(sq, np.sum(ref.error[:-1] ** 2, axis=0), rtol=1e-7)
    # and the exact centroid gives a different trajectory (the option reaches the kernel)
    exact = rollout(EXACT, tr, P, duration=2.0, integrator=integrator, substeps=substeps)
    assert np.max(np.abs(exact.d - ref.d)) > 1e-5


def test_env_baseline_kwargs_reach_the_kernel() -> None:
    env = gym.make("PDR-Track-v0", baseline_kwargs={"output_samples": 101})
    core = TrackingCore(1, EnvConfig(baseline=M101))
    core.reset_envs([0], [np.random.default_rng(0)], None)
    env.reset(seed=0)
    for _ in range(50):
        _, _, _, _, info = env.step(np.zeros(3))
        core.step(np.zeros((1, 3)), np.ones(1, bool))
    np.testing.assert_array_equal(info["baseline_force"], core.X[0, S.X_BASE:S.X_BASE + 3])
    env.close()


def _paper_metrics(baseline_kwargs):
    core = TrackingCore(1, EnvConfig(baseline="fuzzy", baseline_kwargs=baseline_kwargs))
    assert core.compiled
    core.reset_envs([0], [np.random.default_rng(0)], None)
    sq, mx, n = np.zeros(3), np.zeros(3), 0
    while True:
        _, term, trunc = core.step(np.zeros((1, 3)), np.ones(1, bool))
        sq += core.sq_err[0]
        mx = np.maximum(mx, core.max_err[0])
        n += core.cfg.n_sub
        assert not term[0]
        if trunc[0]:
            return np.sqrt(sq / n), mx


def test_paper_rmse_with_both_centroids_is_pinned() -> None:
    """Exact: 1.030 / 1.048 / 1.340 mm; MATLAB's 101 samples: 1.098 / 1.110 / 1.533 mm (+6.6 / +5.9 / +14 %)."""
    exact, _ = _paper_metrics(None)
    sampled, mx = _paper_metrics({"output_samples": 101})
    np.testing.assert_allclose(exact, EXACT_PAPER_RMSE, rtol=5e-3)
    np.testing.assert_allclose(sampled, SAMPLED101_PAPER_RMSE, rtol=5e-3)
    np.testing.assert_allclose(mx, SAMPLED101_PAPER_MAX, rtol=5e-3)
    np.testing.assert_allclose(sampled / exact - 1.0, [0.066, 0.059, 0.144], atol=0.005)
