"""Robust aggregate statistics over training seeds (after rliable, Agarwal et al. 2021), numpy only.

Scores are matrices ``(runs, tasks)``: one row per training run (seed), one
column per task. In ``pdr-results`` the tasks are the test trajectories and a
score is a run's RMSE on one trajectory (m, lower is better); a vector of
per-run scores is the one-task matrix ``(runs, 1)``.

* :func:`iqm`: the interquartile mean, ``scipy.stats.trim_mean(x, 0.25)`` over
  all entries (rliable's ``aggregate_iqm``): the mean of the middle 50 %. With
  fewer than 4 values nothing is trimmed (it is the mean); with 4 it is the mean
  of the middle two.
* :func:`interval_estimate`: a point estimate and its percentile bootstrap
  confidence interval (95 % by default), by rliable's ``StratifiedBootstrap``:
  every replicate resamples the runs with replacement, for each task on its own
  (``stratified=True``), and the percentiles are ``np.percentile``'s (linear),
  as ``arch``'s ``conf_int(method="percentile")`` computes them. With
  ``stratified=False`` a replicate resamples whole rows: the runs' scores on all
  tasks travel together. That is the right scheme when one run is scored on every
  task (the same trained policy on every trajectory: its scores are correlated,
  and resampling them task by task would treat them as independent, and give too
  narrow intervals); on a one-task matrix the two are the same thing, down to the
  random numbers.
* :func:`probability_of_improvement`: ``P(X < Y)`` (lower is better, the
  default) or ``P(X > Y)`` per task, ties counted one half, averaged over the
  tasks (rliable's ``probability_of_improvement``, a normalised Mann-Whitney U),
  with :func:`probability_of_improvement_ci` (rliable's
  ``StratifiedIndependentBootstrap``: X's and Y's runs resampled independently).
  A deterministic baseline is one run, ``y`` of shape ``(1, tasks)``.
* :func:`performance_profile`: the fraction of all scores (runs x tasks) at or
  below each threshold ``tau`` (above it, if higher is better; rliable's score
  distribution), with bootstrap bands.

Randomness: ``seed`` is an int (``numpy.random.default_rng(seed)``), a
``numpy.random.Generator``, or a legacy ``numpy.random.RandomState``. rliable
draws its indices with ``np.random.choice``, the global legacy generator: after
``np.random.seed(s)``, rliable's intervals equal these with
``seed=np.random.RandomState(s)`` exactly (same replicates, same order).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import trim_mean

__all__ = [
    "DEFAULT_REPS", "Interval", "iqm", "aggregate_iqm", "aggregate_mean", "interval_estimate",
    "probability_of_improvement", "probability_of_improvement_ci", "score_distribution", "performance_profile",
]

#: Bootstrap replicates by default (rliable's default for performance profiles).
DEFAULT_REPS = 2000

SeedLike = int | np.random.Generator | np.random.RandomState | None
#: A statistic maps a stack of score matrices (..., runs, tasks) to (...,) or (..., k).
Statistic = Callable[[NDArray[np.float64]], NDArray[np.float64]]

_CHUNK_ELEMENTS = 4_000_000  # resampled scores held at once


@dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap confidence interval (arrays for vector statistics)."""

    point: Any
    low: Any
    high: Any
    confidence: float = 0.95
    reps: int = DEFAULT_REPS

    def ci(self) -> list[Any]:
        """``[low, high]``, JSON-ready."""
        return [_jsonable(self.low), _jsonable(self.high)]

    def to_dict(self) -> dict[str, Any]:
        return {"point": _jsonable(self.point), "ci": self.ci(), "confidence": self.confidence, "reps": self.reps}


def _jsonable(v: Any) -> Any:
    a = np.asarray(v, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


# --------------------------------------------------------------------------- point estimates
def iqm(x: ArrayLike, axis: int | None = None) -> Any:
    """Interquartile mean: ``scipy.stats.trim_mean(x, 0.25, axis)`` (all entries if ``axis`` is None)."""
    out = trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def _scores(scores: ArrayLike, name: str = "scores") -> NDArray[np.float64]:
    a = np.asarray(scores, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must be a non-empty (runs, tasks) matrix or a vector of runs, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def aggregate_iqm(samples: NDArray[np.float64]) -> NDArray[np.float64]:
    """IQM over the runs and tasks (last two axes) of a stack of score matrices (rliable's ``aggregate_iqm``)."""
    flat = samples.reshape(*samples.shape[:-2], -1)
    return np.asarray(trim_mean(flat, 0.25, axis=-1))


def aggregate_mean(samples: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean over the runs and tasks (last two axes) (rliable's ``aggregate_mean``: the mean of the task means)."""
    return samples.mean(axis=(-2, -1))


_STATISTICS: dict[str, Statistic] = {"iqm": aggregate_iqm, "mean": aggregate_mean}


def _statistic(statistic: str | Statistic) -> Statistic:
    if callable(statistic):
        return statistic
    try:
        return _STATISTICS[statistic]
    except KeyError:
        raise ValueError(f"statistic must be one of {sorted(_STATISTICS)} or a callable, got {statistic!r}") from None


# --------------------------------------------------------------------------- bootstrap
def _rng(seed: SeedLike) -> np.random.Generator | np.random.RandomState:
    if isinstance(seed, (np.random.Generator, np.random.RandomState)):
        return seed
    return np.random.default_rng(seed)


def _integers(rng: np.random.Generator | np.random.RandomState, n: int, size: tuple[int, ...]) -> NDArray[np.int64]:
    # RandomState.randint is what np.random.choice(n, size, replace=True) draws (rliable's indices)
    if isinstance(rng, np.random.RandomState):
        return rng.randint(0, n, size=size)
    return rng.integers(0, n, size=size)


def _percentiles(values: NDArray[np.float64], confidence: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    alpha = (1.0 - confidence) / 2
    lo, hi = np.percentile(values, [100 * alpha, 100 * (1 - alpha)], axis=0)
    return lo, hi


def _check_reps(reps: int) -> int:
    if int(reps) < 1:
        raise ValueError(f"reps must be >= 1, got {reps}")
    return int(reps)


def _resampled(scores: NDArray[np.float64], rng: Any, count: int, stratified: bool) -> NDArray[np.float64]:
    """``count`` bootstrap replicates of ``scores`` (runs, tasks): (count, runs, tasks)."""
    n, m = scores.shape
    if stratified:
        idx = _integers(rng, n, (count, n, m))
        return scores[idx, np.arange(m)]
    return scores[_integers(rng, n, (count, n))]


def interval_estimate(
    scores: ArrayLike,
    statistic: str | Statistic = "iqm",
    reps: int = DEFAULT_REPS,
    seed: SeedLike = 0,
    confidence: float = 0.95,
    stratified: bool = True,
) -> Interval:
    """Point estimate and percentile bootstrap CI of ``statistic`` over runs.

    Args:
        scores: (runs, tasks) matrix, or a vector of per-run scores (one task).
        statistic: ``"iqm"``, ``"mean"`` (over all entries), or a callable mapping a
            stack (..., runs, tasks) to (...,) or (..., k).
        reps: bootstrap replicates.
        seed: int, ``Generator`` or ``RandomState`` (see the module docstring).
        confidence: coverage of the interval.
        stratified: resample the runs of each task on its own (rliable's
            ``StratifiedBootstrap``); False: resample whole runs (rows).
    """
    x = _scores(scores)
    f = _statistic(statistic)
    reps = _check_reps(reps)
    rng = _rng(seed)
    point = np.asarray(f(x), dtype=float)
    chunk = max(1, _CHUNK_ELEMENTS // x.size)
    vals = []
    for start in range(0, reps, chunk):
        c = min(chunk, reps - start)
        vals.append(np.asarray(f(_resampled(x, rng, c, stratified)), dtype=float).reshape(c, *point.shape))
    lo, hi = _percentiles(np.concatenate(vals), confidence)
    return Interval(_jsonable(point), _jsonable(lo), _jsonable(hi), confidence, reps)


# --------------------------------------------------------------------------- probability of improvement
def _poi(x: NDArray[np.float64], y: NDArray[np.float64], lower_is_better: bool) -> NDArray[np.float64]:
    """P(X better than Y) per stack: x (..., nx, m), y (..., ny, m) -> (...,)."""
    d = x[..., :, None, :] - y[..., None, :, :]
    win = (d < 0) if lower_is_better else (d > 0)
    return (win + 0.5 * (d == 0)).mean(axis=(-3, -2, -1))


def probability_of_improvement(x: ArrayLike, y: ArrayLike, lower_is_better: bool = True) -> float:
    """``P(X < Y)`` (``P(X > Y)`` if higher is better) per task, ties one half, averaged over the tasks.

    ``x`` (runs_x, tasks), ``y`` (runs_y, tasks); vectors are one task. rliable's
    ``probability_of_improvement`` (which assumes higher is better) on ``-x, -y``.
    """
    xs, ys = _scores(x, "x"), _scores(y, "y")
    if xs.shape[1] != ys.shape[1]:
        raise ValueError(f"x and y must have the same tasks, got shapes {xs.shape} and {ys.shape}")
    return float(_poi(xs, ys, lower_is_better))


def probability_of_improvement_ci(
    x: ArrayLike,
    y: ArrayLike,
    lower_is_better: bool = True,
    reps: int = DEFAULT_REPS,
    seed: SeedLike = 0,
    confidence: float = 0.95,
    stratified: bool = True,
) -> Interval:
    """:func:`probability_of_improvement` with its bootstrap CI (X's and Y's runs resampled independently).

    ``stratified=True`` draws, per replicate, X's run indices per task and then Y's
    (rliable's ``StratifiedIndependentBootstrap``, same random numbers in the same
    order); ``stratified=False`` resamples whole runs of X, then of Y. A single
    deterministic ``y`` run stays what it is.
    """
    xs, ys = _scores(x, "x"), _scores(y, "y")
    if xs.shape[1] != ys.shape[1]:
        raise ValueError(f"x and y must have the same tasks, got shapes {xs.shape} and {ys.shape}")
    reps = _check_reps(reps)
    rng = _rng(seed)
    (nx, m), ny = xs.shape, ys.shape[0]
    cols = np.arange(m)
    chunk = max(1, _CHUNK_ELEMENTS // (nx * ny * m))
    vals = []
    for start in range(0, reps, chunk):
        c = min(chunk, reps - start)
        if stratified:
            ix, iy = np.empty((c, nx, m), np.int64), np.empty((c, ny, m), np.int64)
            for k in range(c):  # interleaved, as rliable draws them
                ix[k] = _integers(rng, nx, (nx, m))
                iy[k] = _integers(rng, ny, (ny, m))
            bx, by = xs[ix, cols], ys[iy, cols]
        else:
            ix, iy = np.empty((c, nx), np.int64), np.empty((c, ny), np.int64)
            for k in range(c):
                ix[k] = _integers(rng, nx, (nx,))
                iy[k] = _integers(rng, ny, (ny,))
            bx, by = xs[ix], ys[iy]
        vals.append(_poi(bx, by, lower_is_better))
    lo, hi = _percentiles(np.concatenate(vals), confidence)
    return Interval(float(_poi(xs, ys, lower_is_better)), float(lo), float(hi), confidence, reps)


# --------------------------------------------------------------------------- performance profiles
def _profile_statistic(taus: NDArray[np.float64], lower_is_better: bool) -> Statistic:
    def f(samples: NDArray[np.float64]) -> NDArray[np.float64]:
        flat = samples.reshape(*samples.shape[:-2], -1)
        srt = np.sort(flat, axis=-1)
        n = srt.shape[-1]
        lead = srt.reshape(-1, n)
        counts = np.stack([np.searchsorted(row, taus, side="right") for row in lead])  # entries <= tau
        counts = counts.reshape(*srt.shape[:-1], len(taus))
        frac = counts / n
        return frac if lower_is_better else 1.0 - frac  # higher is better: entries > tau
    return f


def score_distribution(scores: ArrayLike, taus: Sequence[float] | NDArray[np.float64],
                       lower_is_better: bool = True) -> list[float]:
    """The point estimate of :func:`performance_profile` (no bootstrap): fraction of scores ``<= tau`` per ``tau``."""
    t = np.asarray(taus, dtype=float).reshape(-1)
    return _jsonable(_profile_statistic(t, lower_is_better)(_scores(scores)))


def performance_profile(
    scores: ArrayLike,
    taus: Sequence[float] | NDArray[np.float64],
    lower_is_better: bool = True,
    reps: int = DEFAULT_REPS,
    seed: SeedLike = 0,
    confidence: float = 0.95,
    stratified: bool = True,
) -> Interval:
    """Fraction of all scores (runs x tasks) ``<= tau`` (``> tau`` if higher is better), per ``tau``, with bootstrap bands.

    rliable's ``create_performance_profile`` (score distributions) on ``-scores``
    and ``-taus`` is the same curve for lower-is-better scores (up to scores
    exactly equal to a ``tau``: rliable counts ``> tau`` strictly).
    """
    t = np.asarray(taus, dtype=float).reshape(-1)
    if t.size == 0:
        raise ValueError("taus must not be empty")
    return interval_estimate(scores, _profile_statistic(t, lower_is_better), reps, seed, confidence, stratified)
