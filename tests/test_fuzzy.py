"""Tests of the paper's Mamdani fuzzy baseline (section 5).

The fast analytic evaluator (:mod:`pdr_gym.controllers.fuzzy`) is checked against
the scikit-fuzzy reference (:mod:`pdr_gym.controllers.fuzzy_skfuzzy`) and against
an independent numerical integration of the aggregate set.

Runtime: scikit-fuzzy costs ~2.6 ms per error in array mode on its default 0.01 cm
grid (its centroid is a Python loop over the ~9400 grid segments) but ~0.35 ms on
a 0.1 cm grid. Every breakpoint lies on both grids, so both references are exact
up to rounding (checked by ``test_reference_grid_independent``). The 10,000 random
errors per joint use the 0.1 cm grid; the edges, the breakpoints and 1,000 random
errors per joint use the 0.01 cm grid.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pdr_gym.config import load_yaml, configs_dir
from pdr_gym.controllers.fuzzy import (
    DEFAULT_INPUT_PARAMS,
    DEFAULT_INPUT_SETS,
    DEFAULT_OUTPUT_PARAMS,
    DEFAULT_OUTPUT_SETS,
    DEFAULT_UNIVERSE_CM,
    FuzzyController,
    mamdani_output,
)
from pdr_gym.controllers.fuzzy_skfuzzy import SkfuzzyFuzzyController, skfuzzy_output, skfuzzy_outputs
from pdr_gym.errors import ConfigError

TOL = 1e-6  # required agreement with scikit-fuzzy, output units
TIGHT = 1e-9  # what the exact evaluator actually achieves (rounding only)
FAST = FuzzyController()
YAML_PATH = configs_dir() / "controllers" / "fuzzy.yaml"


def _on_joint(e: np.ndarray, joint: int) -> np.ndarray:
    """Errors ``e`` (1-D, cm) placed on ``joint`` of an (N, 3) batch, other joints random."""
    rng = np.random.default_rng(joint)
    batch = rng.uniform(-5.0, 5.0, (e.size, 3))
    batch[:, joint] = e
    return batch


def _fast_joint(e: np.ndarray, joint: int, ctrl: FuzzyController = FAST) -> np.ndarray:
    return ctrl.evaluate(_on_joint(np.asarray(e, dtype=float), joint))[:, joint]


def _edges() -> np.ndarray:
    bps = np.unique(np.concatenate([DEFAULT_INPUT_PARAMS.ravel(), [0.2, -0.2, 0.3, -0.3]]))
    offs = np.array([0.0, 1e-9, -1e-9, 1e-6, -1e-6, 1e-3, -1e-3])
    near = (bps[:, None] + offs[None, :]).ravel()
    named = [0.0, 0.1, 0.15, 0.25, 0.5, 0.99, 1.5, 1.99, 2.5, 46.99, 47.0, 47.5, 60.0, 1e6]
    named = named + [-v for v in named]
    return np.unique(np.concatenate([near, named]))


EDGES = _edges()


@pytest.fixture(scope="module")
def ref_fine() -> SkfuzzyFuzzyController:
    return SkfuzzyFuzzyController()  # step 0.01 cm


@pytest.fixture(scope="module")
def ref_coarse() -> SkfuzzyFuzzyController:
    return SkfuzzyFuzzyController(step=0.1)


# --------------------------------------------------------------------------- agreement with scikit-fuzzy


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_matches_skfuzzy_edges_scalar(joint: int) -> None:
    """Edges, breakpoints (and +-1e-9, 1e-6, 1e-3 about them), beyond the universe; scalar compute()."""
    ref = np.array([skfuzzy_output(float(v), joint) for v in EDGES])
    fast = _fast_joint(EDGES, joint)
    diff = np.abs(fast - ref)
    assert diff.max() <= TOL, (EDGES[diff.argmax()], fast[diff.argmax()], ref[diff.argmax()])
    assert diff.max() <= TIGHT
    assert np.all(np.abs(ref[np.abs(EDGES) > 1e-3]) > 1.0)  # the reference is not trivially zero


@pytest.mark.parametrize("joint", [0, 1, 2])
@pytest.mark.parametrize("reference, seed, n_wide, n_narrow", [
    ("ref_fine", 100, 500, 500),  # 1,000 random errors per joint on the 0.01 cm grid
    ("ref_coarse", 200, 2800, 1200),  # 4,000 per joint on the 0.1 cm grid
], ids=["fine_grid", "4k"])
def test_matches_skfuzzy_random(joint: int, reference: str, seed: int, n_wide: int, n_narrow: int,
                                request: pytest.FixtureRequest) -> None:
    """Random errors per joint: ``n_wide`` uniform in [-50, 50] cm, ``n_narrow`` in [-3, 3] cm."""
    ref_ctrl: SkfuzzyFuzzyController = request.getfixturevalue(reference)
    rng = np.random.default_rng(seed + joint)
    e = np.concatenate([rng.uniform(-50.0, 50.0, n_wide), rng.uniform(-3.0, 3.0, n_narrow)])
    ref = ref_ctrl.outputs(e, joint)
    diff = np.abs(_fast_joint(e, joint) - ref)
    assert diff.max() <= TOL and diff.max() <= TIGHT, diff.max()


def test_reference_grid_independent(ref_fine: SkfuzzyFuzzyController, ref_coarse: SkfuzzyFuzzyController) -> None:
    rng = np.random.default_rng(7)
    e = np.concatenate([rng.uniform(-50.0, 50.0, 100), rng.uniform(-3.0, 3.0, 200)])
    for joint in range(3):
        assert np.max(np.abs(ref_fine.outputs(e, joint) - ref_coarse.outputs(e, joint))) <= TIGHT


def test_reference_grid_has_breakpoints_exactly(ref_fine: SkfuzzyFuzzyController) -> None:
    for j in range(3):
        grid = ref_fine.grids[j]
        assert np.all(np.isin(DEFAULT_INPUT_PARAMS[j].ravel(), grid))
        assert np.all(np.isin(DEFAULT_OUTPUT_PARAMS[j].ravel(), grid))
        assert np.all(np.diff(grid) > 0.009)
        assert grid[0] == -47.0 and grid[-1] == 47.0
    assert np.isin(-0.3, ref_fine.grids[2]) and not np.isin(-0.3, ref_fine.grids[0])


def test_skfuzzy_array_and_scalar_modes_agree() -> None:
    e = np.array([-60.0, -1.5, -0.1, 0.0, 0.05, 0.3, 1.2, 47.0])
    for joint in range(3):
        arr = skfuzzy_outputs(e, joint)
        scal = np.array([skfuzzy_output(float(v), joint) for v in e])
        assert np.max(np.abs(arr - scal)) <= 1e-12


def test_joint3_differs_from_joint1() -> None:
    e = np.array([0.1, 0.1, 0.1])
    out = FAST.evaluate(e)
    assert out[0] == pytest.approx(out[1], abs=1e-12)
    assert abs(out[2] - out[0]) > 0.5  # IZ is wider for joint 3
    assert out[2] == pytest.approx(skfuzzy_output(0.1, 2), abs=TOL)


def test_comparison_detects_misprinted_nli() -> None:
    """The paper's printed NLI [-47 -47 -2 1] changes the output: the comparison has teeth."""
    misprint = FuzzyController(input_sets={"NLI": [-47.0, -47.0, -2.0, 1.0]})
    e = np.array([0.5, 0.5, 0.5])
    assert np.all(np.abs(misprint.evaluate(e) - np.array([skfuzzy_output(0.5, j) for j in range(3)])) > 1.0)


def test_custom_sets_match_skfuzzy() -> None:
    """User-supplied, per-joint sets (including a vertical edge at the universe end) match too."""
    kw = dict(
        input_sets={
            "NLI": [-40.0, -30.0, -5.0, -3.0],
            "NSI": [[-5.0, -2.5, 0.0], [-4.0, -1.0, 0.0], [-3.0, -1.5, -0.5]],
            "IZ": [-0.7, 0.0, 0.4],
            "PSI": [0.0, 0.5, 3.0],
            "PLI": [2.0, 6.0, 47.0, 47.0],
        },
        output_sets={"NLO": [-47.0, -40.0, -30.0], "PSO": [10.0, 20.0, 21.0]},
        output_gain=3.0,
    )
    fast = FuzzyController(**kw)
    ref = SkfuzzyFuzzyController(**kw, step=0.1)
    rng = np.random.default_rng(3)
    e = np.concatenate([rng.uniform(-50.0, 50.0, 150), rng.uniform(-6.0, 6.0, 150), [-47.0, -40.0, -30.0, 47.0]])
    for joint in range(3):
        diff = np.abs(_fast_joint(e, joint, fast) - ref.outputs(e, joint))
        assert diff.max() <= TIGHT, (joint, diff.max())


# --------------------------------------------------------------------------- closed form


def _ramp_up(y: np.ndarray, a: float, b: float) -> np.ndarray:
    return (y >= a).astype(float) if a == b else np.clip((y - a) / (b - a), 0.0, 1.0)


def _ramp_down(y: np.ndarray, c: float, d: float) -> np.ndarray:
    return (y <= d).astype(float) if c == d else np.clip((d - y) / (d - c), 0.0, 1.0)


def _numeric_centroid(e: float, joint: int, n: int = 2_000_001) -> float:
    """Centroid of the aggregate by brute-force quadrature (independent of scikit-fuzzy and of the closed form)."""
    x = np.array([min(max(e, -47.0), 47.0)])
    y = np.linspace(-47.0, 47.0, n)
    agg = np.zeros_like(y)
    for k in range(5):
        a, b, c, d = DEFAULT_INPUT_PARAMS[joint, k]
        mu = float(np.minimum(_ramp_up(x, a, b), _ramp_down(x, c, d))[0])
        oa, ob, oc = DEFAULT_OUTPUT_PARAMS[joint, k]
        tri = np.minimum(_ramp_up(y, oa, ob), _ramp_down(y, ob, oc))
        agg = np.maximum(agg, np.minimum(mu, tri))
    return float(np.trapezoid(agg * y, y) / np.trapezoid(agg, y))


@pytest.mark.parametrize("e", [0.0, 0.07, -0.13, 0.5, 1.5, -1.25, 1.9, 5.0, -47.0])
def test_closed_form_vs_quadrature(e: float) -> None:
    for joint in range(3):
        assert _fast_joint(np.array([e]), joint)[0] == pytest.approx(_numeric_centroid(e, joint), abs=1e-4)


def test_known_values_right_angled_triangles() -> None:
    # Only PLI fires for e >= 2: the centroid of PLO [46 47 47] is (46 + 47 + 47)/3.
    for v in (2.0, 10.0, 47.0, 60.0):
        np.testing.assert_allclose(FAST.evaluate(np.full(3, v)), 140.0 / 3.0, atol=1e-12)
        np.testing.assert_allclose(FAST.evaluate(np.full(3, -v)), -140.0 / 3.0, atol=1e-12)
    # Only PSI fires on [0.3, 1]: centroid of a symmetric clipped PSO is 23.5.
    np.testing.assert_allclose(FAST.evaluate(np.array([0.5, 0.7, 1.0])), 23.5, atol=1e-12)
    # e = 1.5: PSI = PLI = 0.5; hand computation (area, moment) of the two clipped sets.
    a_ps, m_ps = 0.75, 0.75 * 23.5
    a_pl, m_pl = 0.375, 0.5 * (47.0 * 0.75 - 0.875 / 3.0)
    np.testing.assert_allclose(FAST.evaluate(np.full(3, 1.5)), (m_ps + m_pl) / (a_ps + a_pl), atol=1e-12)
    np.testing.assert_allclose(FAST.evaluate(np.zeros(3)), 0.0, atol=0.0)


# --------------------------------------------------------------------------- properties


def test_odd_symmetry() -> None:
    rng = np.random.default_rng(11)
    e = np.concatenate([rng.uniform(-60.0, 60.0, (5000, 3)), rng.uniform(-3.0, 3.0, (5000, 3)), EDGES[:, None].repeat(3, 1)])
    np.testing.assert_allclose(FAST.evaluate(-e), -FAST.evaluate(e), rtol=0, atol=1e-12)


def test_monotonic_nondecreasing() -> None:
    e = np.concatenate([np.linspace(-60.0, 60.0, 120_001), np.linspace(-3.0, 3.0, 60_001)])
    e.sort()
    out = FAST.evaluate(e[:, None].repeat(3, 1))
    assert np.all(np.diff(out, axis=0) >= -1e-12)
    assert np.all(out[-1] > out[0] + 90.0)


def test_clipping_beyond_universe() -> None:
    at_edge = FAST.evaluate(np.array([47.0, -47.0, 47.0]))
    for v in (47.0 + 1e-9, 60.0, 1e6, math.inf):
        np.testing.assert_array_equal(FAST.evaluate(np.array([v, -v, v])), at_edge)
    for joint in range(3):
        assert skfuzzy_output(60.0, joint) == pytest.approx(at_edge[0], abs=TOL)
        assert skfuzzy_output(-1e6, joint) == pytest.approx(at_edge[1], abs=TOL)


def test_nan_propagates() -> None:
    out = FAST.evaluate(np.array([np.nan, 0.5, -0.5]))
    assert np.isnan(out[0]) and out[1] == pytest.approx(23.5) and out[2] == pytest.approx(-23.5)


# --------------------------------------------------------------------------- shapes and units


def test_batched_shapes() -> None:
    rng = np.random.default_rng(5)
    e = rng.uniform(-4.0, 4.0, (4, 6, 3))
    out = FAST.evaluate(e)
    assert out.shape == (4, 6, 3) and out.dtype == np.float64
    flat = FAST.evaluate(e.reshape(-1, 3))
    assert flat.shape == (24, 3)
    np.testing.assert_array_equal(out.reshape(-1, 3), flat)
    for i in (0, 7, 23):
        single = FAST.evaluate(e.reshape(-1, 3)[i])
        assert single.shape == (3,)
        np.testing.assert_allclose(single, flat[i], rtol=0, atol=1e-13)
    assert FAST.evaluate(list(e[0, 0])).shape == (3,)
    assert FAST.evaluate(np.zeros((0, 3))).shape == (0, 3)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        FAST.evaluate(np.zeros((5, 2)))
    with pytest.raises(ValueError):
        mamdani_output(1.0)


def test_compute_in_newtons_with_gain() -> None:
    d = np.array([[0.10, -0.20, 0.0], [0.0, 0.0, 0.0]])
    d_ref = d + np.array([0.01, -0.005, 0.015])  # errors 1 cm, -0.5 cm, 1.5 cm
    z = np.zeros_like(d)
    q1 = FuzzyController().compute(d, z, d_ref, z, z)
    expected = FAST.evaluate(np.array([1.0, -0.5, 1.5]))
    assert q1.shape == (2, 3)
    np.testing.assert_allclose(q1, np.broadcast_to(expected, (2, 3)), atol=1e-9)
    np.testing.assert_allclose(q1[0, :2], [23.5, -23.5], atol=1e-9)
    q2 = FuzzyController(output_gain=2.5)(d, z, d_ref, z, z)
    np.testing.assert_allclose(q2, 2.5 * q1, rtol=1e-15)
    # Broadcasting of a single reference against a batch, and the reference controller in N.
    q3 = FuzzyController(output_gain=2.5).compute(d, z, d_ref[0], z, z)
    assert q3.shape == (2, 3)
    ref = SkfuzzyFuzzyController(output_gain=2.5, step=0.1)
    np.testing.assert_allclose(ref.compute(d, z, d_ref, z, z), q2, atol=2.5 * TOL)
    assert FuzzyController.name == "fuzzy"


# --------------------------------------------------------------------------- no rule fires


GAPPY = {"NSI": [-2.0, -1.0, -0.5], "IZ": [-0.2, 0.0, 0.2], "PSI": [0.5, 1.0, 2.0]}


def test_no_rule_fires_returns_zero_and_finite() -> None:
    ctrl = FuzzyController(input_sets=GAPPY)
    e = np.array([[0.35, -0.35, 0.45], [0.3, 0.75, -0.75], [-0.21, 0.21, 0.49]])
    with np.errstate(all="raise"):
        out = ctrl.evaluate(e)
    assert np.all(np.isfinite(out))
    np.testing.assert_array_equal(out[0], 0.0)
    np.testing.assert_array_equal(out[2], 0.0)
    assert out[1, 0] == 0.0 and out[1, 1] == pytest.approx(23.5) and out[1, 2] == pytest.approx(-23.5)
    ref = SkfuzzyFuzzyController(input_sets=GAPPY, step=0.1)
    for joint in range(3):
        assert ref.output(0.35, joint) == 0.0
        np.testing.assert_allclose(ref.outputs(e[:, joint], joint), out[:, joint], atol=TIGHT)


def test_default_sets_always_fire() -> None:
    e = np.linspace(-47.0, 47.0, 94_001)
    h = np.clip(
        np.minimum(1 + (e[:, None, None] - FAST.in_coef[0]) * FAST.in_coef[1],
                   1 + (FAST.in_coef[2] - e[:, None, None]) * FAST.in_coef[3]), 0, 1)
    assert np.all(h.max(axis=-1) > 0.0)


# --------------------------------------------------------------------------- configuration


def test_yaml_equals_constructor_defaults() -> None:
    raw = load_yaml(YAML_PATH)
    assert raw["input_sets"] == DEFAULT_INPUT_SETS
    assert raw["output_sets"] == DEFAULT_OUTPUT_SETS
    assert tuple(raw["universe"]) == DEFAULT_UNIVERSE_CM
    assert raw["output_gain"] == 1.0
    from_file = FuzzyController.from_yaml(YAML_PATH)
    default = FuzzyController()
    np.testing.assert_array_equal(from_file.input_params, default.input_params)
    np.testing.assert_array_equal(from_file.output_params, default.output_params)
    np.testing.assert_array_equal(from_file.universe, default.universe)
    assert from_file.output_gain == default.output_gain


def test_paper_values_and_errata() -> None:
    ip = FAST.input_params
    np.testing.assert_array_equal(ip[:, 0], [[-47, -47, -2, -1]] * 3)  # NLI corrected
    np.testing.assert_array_equal(ip[:, 4], [[1, 2, 47, 47]] * 3)
    np.testing.assert_array_equal(ip[:, 1], [[-2, -1, -1, 0]] * 3)  # NSI (triangle as trapezoid)
    np.testing.assert_array_equal(ip[:, 2], [[-0.2, 0, 0, 0.2], [-0.2, 0, 0, 0.2], [-0.3, 0, 0, 0.3]])
    np.testing.assert_array_equal(FAST.output_params[0], [[-47, -47, -46], [-24.5, -23.5, -22.5], [-0.5, 0, 0.5], [22.5, 23.5, 24.5], [46, 47, 47]])


def test_partial_override_keeps_other_defaults() -> None:
    c = FuzzyController(input_sets={"IZ": [-0.5, 0.0, 0.5]}, output_gain=4.0)
    np.testing.assert_array_equal(c.input_params[:, 2], [[-0.5, 0, 0, 0.5]] * 3)
    np.testing.assert_array_equal(c.input_params[:, [0, 1, 3, 4]], FAST.input_params[:, [0, 1, 3, 4]])
    assert c.output_gain == 4.0


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"output_gain": -1.0}, r"output_gain.*> 0.*got -1\.0"),
        ({"output_gain": 0.0}, r"output_gain.*> 0"),
        ({"output_gain": float("nan")}, r"output_gain.*nan"),
        ({"output_gain": "big"}, r"output_gain.*'big'"),
        ({"output_gain": True}, r"output_gain.*True"),
        ({"universe": [1.0, 1.0]}, r"universe.*lo < hi.*got \[1\.0, 1\.0\]"),
        ({"universe": [0.0, 1.0, 2.0]}, r"universe"),
        ({"input_sets": {"IZ": [0.2, 0.0, -0.2]}}, r"input_sets\['IZ'\].*joint 1.*nondecreasing.*got \[0\.2, 0\.0, -0\.2\]"),
        ({"input_sets": {"IZ": [0.0, 0.0, 0.0]}}, r"input_sets\['IZ'\].*first < last"),
        ({"input_sets": {"PLI": [1.0, 2.0, 50.0, 50.0]}}, r"input_sets\['PLI'\].*universe"),
        ({"input_sets": {"PLI": [1.0, 2.0, 47.0]}}, r"input_sets\['PLI'\].*trapezoid"),
        ({"input_sets": {"IZ": [[0.0, 1.0, 2.0]] * 2}}, r"input_sets\['IZ'\].*three of them"),
        ({"input_sets": {"IZ": ["a", 0.0, 1.0]}}, r"input_sets\['IZ'\]"),
        ({"input_sets": {"IZ": [float("nan"), 0.0, 1.0]}}, r"input_sets\['IZ'\].*finite"),
        ({"input_sets": {"ZZ": [0.0, 1.0, 2.0]}}, r"unknown key.*'ZZ'.*allowed keys are: IZ"),
        ({"input_sets": [1, 2, 3]}, r"input_sets must be a mapping"),
        ({"output_sets": {"OZ": [-23.0, 0.0, 23.0]}}, r"output_sets.*overlap.*OZ \[-23\.0, 0\.0, 23\.0\]"),
        ({"output_sets": {"PSO": [-30.0, -29.0, -28.0]}}, r"output_sets.*ordered"),
        ({"output_sets": {"PLO": [46.0, 47.0, 48.0]}}, r"output_sets\['PLO'\].*universe"),
        ({"output_sets": {"OZ": [0.5, 0.0, -0.5]}}, r"output_sets\['OZ'\].*a <= b <= c"),
    ],
)
def test_bad_config_raises(kwargs: dict, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        FuzzyController(**kwargs)


def test_bad_config_keys_and_joint() -> None:
    with pytest.raises(ConfigError, match=r"unknown key.*'gain'.*allowed keys are: input_sets, output_gain"):
        FuzzyController.from_dict({"gain": 2.0})
    with pytest.raises(ConfigError, match=r"does not exist"):
        FuzzyController.from_yaml(YAML_PATH.with_name("no_such_file.yaml"))
    with pytest.raises(ConfigError, match=r"joint.*0, 1 or 2.*got 3"):
        skfuzzy_output(0.0, 3)
    with pytest.raises(ConfigError, match=r"step"):
        SkfuzzyFuzzyController(step=0.03)
