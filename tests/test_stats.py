"""pdr_gym.agents.stats against rliable (same random numbers: equal CIs) and hand-checkable cases."""

import types

import numpy as np
import pytest
from scipy.stats import trim_mean

from pdr_gym.agents import stats


@pytest.fixture(scope="module")
def rliable():
    """rliable's ``library`` and ``metrics`` (in the dev extra: the reference these statistics must match)."""
    from rliable import library, metrics

    return types.SimpleNamespace(library=library, metrics=metrics)


def _data(shape, seed=0):
    return np.random.default_rng(seed).lognormal(mean=-7.0, sigma=0.5, size=shape)  # RMSE-like, m


# --------------------------------------------------------------------------- point estimates
def test_iqm_by_hand():
    assert stats.iqm(np.arange(1, 9)) == 4.5  # middle 50 % of 1..8: 3, 4, 5, 6
    assert stats.iqm([1.0, 2.0, 3.0]) == 2.0  # fewer than 4: nothing trimmed
    assert stats.iqm([1.0, 2.0, 3.0, 100.0]) == 2.5  # 4 values: the middle two
    assert stats.iqm([[1, 2], [3, 4], [5, 6], [7, 8]]) == 4.5  # all entries
    np.testing.assert_allclose(stats.iqm(np.array([[1, 10], [2, 20], [3, 30], [4, 40]]), axis=0), [2.5, 25.0])
    x = _data(37)
    assert stats.iqm(x) == trim_mean(x, 0.25)


def test_point_estimates_equal_rliable(rliable):
    x = _data((7, 13))
    assert abs(stats.aggregate_iqm(x) - rliable.metrics.aggregate_iqm(x)) < 1e-12
    assert abs(stats.aggregate_mean(x) - rliable.metrics.aggregate_mean(x)) < 1e-12
    y = _data((3, 13), seed=1)
    # rliable: higher is better -> on -RMSE; ours: lower RMSE is better
    for a, b in ((x, y), (y, x), (x, x), (x[:, :1], y[:, :1])):
        assert abs(stats.probability_of_improvement(a, b) - rliable.metrics.probability_of_improvement(-a, -b)) < 1e-12
        assert abs(stats.probability_of_improvement(a, b, lower_is_better=False)
                   - rliable.metrics.probability_of_improvement(a, b)) < 1e-12


def test_probability_of_improvement_by_hand():
    x = np.array([[1.0, 2.0, 5.0]])  # one run of X on 3 tasks; lower is better
    y = np.array([[2.0, 2.0, 4.0]])
    assert stats.probability_of_improvement(x, y) == pytest.approx((1 + 0.5 + 0) / 3)
    assert stats.probability_of_improvement(y, x) == pytest.approx((0 + 0.5 + 1) / 3)
    # 4 runs against a deterministic baseline on one task: 3 of 4 runs better
    assert stats.probability_of_improvement([1.0, 1.5, 1.9, 3.0], [2.0]) == 0.75
    assert stats.probability_of_improvement(x, x) == 0.5
    with pytest.raises(ValueError, match="same tasks"):
        stats.probability_of_improvement(x, y[:, :2])


def test_score_distribution_by_hand():
    s = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert stats.score_distribution(s, [0.5, 1.0, 2.5, 4.0, 9.0]) == [0.0, 0.25, 0.5, 1.0, 1.0]  # <= tau
    assert stats.score_distribution(s, [0.5, 1.0, 2.5], lower_is_better=False) == [1.0, 0.75, 0.5]  # > tau


# --------------------------------------------------------------------------- intervals: rliable's random numbers
@pytest.mark.parametrize("name", ["iqm", "mean"])
def test_stratified_bootstrap_equals_rliable(rliable, name):
    x = _data((5, 9))
    f = {"iqm": rliable.metrics.aggregate_iqm, "mean": rliable.metrics.aggregate_mean}[name]
    np.random.seed(123)  # rliable draws with np.random.choice
    point, ci = rliable.library.get_interval_estimates({"a": x}, lambda s: np.array([f(s)]), reps=400)
    iv = stats.interval_estimate(x, name, reps=400, seed=np.random.RandomState(123))
    assert abs(iv.point - point["a"][0]) < 1e-12
    np.testing.assert_allclose(iv.ci(), ci["a"].ravel(), rtol=0, atol=1e-12)
    assert iv.low <= iv.point <= iv.high


def test_run_bootstrap_is_rliables_on_per_run_scores(rliable):
    """Whole runs resampled (stratified=False) = rliable on the (runs, 1) matrix of per-run means."""
    x = _data((6, 20))
    per_run = x.mean(axis=1)
    np.random.seed(7)
    point, ci = rliable.library.get_interval_estimates(
        {"a": per_run[:, None]}, lambda s: np.array([rliable.metrics.aggregate_iqm(s)]), reps=300)
    iv = stats.interval_estimate(per_run, "iqm", reps=300, seed=np.random.RandomState(7), stratified=False)
    assert abs(iv.point - point["a"][0]) < 1e-12
    np.testing.assert_allclose(iv.ci(), ci["a"].ravel(), rtol=0, atol=1e-12)
    # on one task, stratified or not is the same resampling
    same = stats.interval_estimate(per_run[:, None], "iqm", reps=300, seed=np.random.RandomState(7), stratified=True)
    assert same.ci() == iv.ci()


@pytest.mark.parametrize("y_shape, y_seed, np_seed", [((3, 8), 2, 11), ((1, 8), 3, 12)],
                         ids=["several-runs", "deterministic-baseline"])  # a deterministic baseline: one run
def test_probability_of_improvement_ci_equals_rliable(rliable, y_shape, y_seed, np_seed):
    x, y = _data((5, 8)), _data(y_shape, seed=y_seed)
    np.random.seed(np_seed)
    point, ci = rliable.library.get_interval_estimates(
        {"a": [-x, -y]}, lambda a, b: np.array([rliable.metrics.probability_of_improvement(a, b)]), reps=300)
    iv = stats.probability_of_improvement_ci(x, y, reps=300, seed=np.random.RandomState(np_seed))
    assert abs(iv.point - point["a"][0]) < 1e-12
    np.testing.assert_allclose(iv.ci(), ci["a"].ravel(), rtol=0, atol=1e-12)


def test_performance_profile_equals_rliable(rliable):
    x = _data((4, 15))
    taus = np.quantile(x, np.linspace(0.05, 0.95, 11)) * 1.0001  # no score exactly at a tau
    np.random.seed(5)
    prof, cis = rliable.library.create_performance_profile({"a": -x}, -taus, reps=300)
    iv = stats.performance_profile(x, taus, reps=300, seed=np.random.RandomState(5))
    np.testing.assert_allclose(iv.point, prof["a"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(iv.low, cis["a"][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(iv.high, cis["a"][1], rtol=0, atol=1e-12)


def test_default_generator_cis_close_to_rliable(rliable):
    """With numpy's default Generator (not rliable's random numbers) the CIs agree to bootstrap noise."""
    x = _data((10, 30))
    np.random.seed(0)
    _, ci = rliable.library.get_interval_estimates(
        {"a": x}, lambda s: np.array([rliable.metrics.aggregate_iqm(s)]), reps=2000)
    iv = stats.interval_estimate(x, "iqm", reps=2000, seed=0)
    width = ci["a"][1, 0] - ci["a"][0, 0]
    assert abs(iv.low - ci["a"][0, 0]) < 0.1 * width
    assert abs(iv.high - ci["a"][1, 0]) < 0.1 * width


# --------------------------------------------------------------------------- behaviour
def test_seeded_and_reproducible():
    x = _data((5, 10))
    a = stats.interval_estimate(x, "iqm", reps=500, seed=3)
    assert a == stats.interval_estimate(x, "iqm", reps=500, seed=3)
    assert a.ci() != stats.interval_estimate(x, "iqm", reps=500, seed=4).ci()
    assert a.reps == 500 and a.confidence == 0.95
    assert a.to_dict()["ci"] == a.ci()


def test_chunked_replicates_are_the_same_replicates(monkeypatch):
    x = _data((6, 50))
    whole = stats.interval_estimate(x, "mean", reps=700, seed=9)
    monkeypatch.setattr(stats, "_CHUNK_ELEMENTS", 6 * 50 * 64)  # 64 replicates at a time
    assert stats.interval_estimate(x, "mean", reps=700, seed=9) == whole


def test_single_run_and_constant_scores():
    iv = stats.interval_estimate([0.004], "iqm", reps=100)
    assert iv.point == iv.low == iv.high == 0.004
    iv = stats.interval_estimate(np.full((4, 3), 2.0), "mean", reps=100)
    assert iv.ci() == [2.0, 2.0]


def test_vector_statistic_and_bands():
    """A per-column statistic (IQM over runs at each evaluation): bands bracket the point everywhere."""
    Y = _data((5, 12))
    iv = stats.interval_estimate(Y, lambda s: stats.iqm(s, axis=-2), reps=300, seed=1, stratified=False)
    p, lo, hi = map(np.asarray, (iv.point, iv.low, iv.high))
    assert p.shape == lo.shape == hi.shape == (12,)
    assert np.all(lo <= hi)
    np.testing.assert_allclose(p, trim_mean(Y, 0.25, axis=0))
    prof = stats.performance_profile(Y, np.geomspace(Y.min(), Y.max(), 20), reps=300, stratified=False)
    assert np.all(np.diff(prof.point) >= 0) and prof.point[-1] == 1.0
    assert np.all(np.asarray(prof.low) <= np.asarray(prof.point) + 1e-12)
    assert np.all(np.asarray(prof.point) <= np.asarray(prof.high) + 1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="non-empty"):
        stats.interval_estimate(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="finite"):
        stats.interval_estimate([1.0, np.nan])
    with pytest.raises(ValueError, match="statistic"):
        stats.interval_estimate([1.0, 2.0], "median")
    with pytest.raises(ValueError, match="reps"):
        stats.interval_estimate([1.0, 2.0], reps=0)
    with pytest.raises(ValueError, match="confidence"):
        stats.interval_estimate([1.0, 2.0], confidence=1.5)
