"""Batched evaluation of controllers and trained agents on ``PDR-Track-v0`` trajectories.

:func:`run_episodes` runs one episode per trajectory, all robots stepped together
by the environment's compiled core, and returns the time histories and the
metrics users report: per-joint RMSE and max |error| over every plant step (m),
and control effort ``sum_t Q_t^2 dt`` (N^2 s).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import TrackingCore
from pdr_gym.pretrained import ResidualPolicy, load_model

__all__ = ["EpisodeBatch", "Policy", "run_episodes", "summarize", "load_agent"]

Array = NDArray[np.float64]
#: A policy maps a batch of observations (N, 22) to actions (N, 3) in [-1, 1].
Policy = Callable[[NDArray[np.float32]], NDArray[np.floating]]


@dataclass
class EpisodeBatch:
    """Results of one episode per trajectory (N episodes); SI units."""

    name: str
    t: Array  #: agent-rate sample times (T + 1,), s
    d: Array  #: carriage positions (N, T + 1, 3), m
    d_ref: Array  #: reference positions (N, T + 1, 3), m
    force: Array  #: applied force, last plant step of each agent step (N, T, 3), N
    rmse: Array  #: per-joint RMSE over all plant steps (N, 3), m
    max_error: Array  #: per-joint max |error| over all plant steps (N, 3), m
    effort: Array  #: per-joint sum Q^2 dt (N, 3), N^2 s
    steps: NDArray[np.int64]  #: agent steps run per episode (N,)
    termination: list[str] = field(default_factory=list)  #: "" or the reason, per episode
    returns: Array = field(default_factory=lambda: np.zeros(0))  #: undiscounted episode return (N,)

    @property
    def n(self) -> int:
        return self.rmse.shape[0]


def run_episodes(
    env_kwargs: Mapping[str, Any],
    policy: Policy | None = None,
    trajectory_seeds: Sequence[int] | None = None,
    name: str = "",
    record: bool = True,
    progress: bool = False,
    seed: int = 1234,
) -> EpisodeBatch:
    """Run one episode per trajectory and collect histories and metrics.

    Args:
        env_kwargs: options of ``PDR-Track-v0`` (the baseline among them).
        policy: residual policy; ``None`` is the zero residual (the baseline alone).
        trajectory_seeds: seeds of random trajectories (one episode each); ``None``
            runs the env's configured trajectory once (the paper's by default).
        name: label for tables and plots.
        record: keep time histories (else only metrics).
        progress: show a progress bar over agent steps.
        seed: episode ``i`` draws its randomness (noise, pushes, randomised
            parameters) from ``default_rng(seed + i)``.
    """
    kw = dict(env_kwargs)
    if trajectory_seeds is not None:
        kw["trajectory"] = "random"
        seeds = list(trajectory_seeds)
        n = len(seeds)
    else:
        seeds = []
        n = 1
    cfg = EnvConfig.from_kwargs(**kw)
    core = TrackingCore(n, cfg)
    rngs = [np.random.default_rng(seed + i) for i in range(n)]
    for i in range(n):
        core.reset_envs([i], rngs, {"trajectory_seed": seeds[i]} if seeds else None)
    T = int(core.max_steps.max())
    d_hist = np.full((n, T + 1, 3), np.nan) if record else np.zeros((0, 0, 3))
    r_hist = np.full((n, T + 1, 3), np.nan) if record else np.zeros((0, 0, 3))
    f_hist = np.full((n, T, 3), np.nan) if record else np.zeros((0, 0, 3))
    if record:
        d_hist[:, 0] = core.d
        r_hist[:, 0] = core.reference()[0]
    sq = np.zeros((n, 3))
    mx = np.zeros((n, 3))
    eff = np.zeros((n, 3))
    done = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    returns = np.zeros(n)
    reasons = [""] * n
    zeros = np.zeros((n, 3))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=T, desc=f"eval {name}".strip(), unit="step", leave=False)
    k = 0
    while not np.all(done):
        action = zeros if policy is None else np.asarray(policy(core.obs.copy()), dtype=np.float64).reshape(n, 3)
        if not np.all(np.isfinite(action)):
            raise ValueError(f"policy {name!r} returned non-finite actions")
        stepping = ~done
        reward, term, trunc = core.step(np.clip(action, -1.0, 1.0), stepping, rngs)
        returns[stepping] += reward[stepping]
        sq[stepping] += core.sq_err[stepping]
        mx[stepping] = np.maximum(mx[stepping], core.max_err[stepping])
        eff[stepping] += core.sq_force[stepping] * cfg.dt
        steps[stepping] += 1
        if record:
            d_hist[stepping, k + 1] = core.d[stepping]
            r_hist[stepping, k + 1] = core.reference()[0][stepping]
            f_hist[stepping, k] = core.applied[stepping]
        for i in np.flatnonzero(term):
            reasons[i] = core.termination_reason(i)
        done |= term | trunc
        k += 1
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    rmse = np.sqrt(sq / np.maximum(steps * cfg.n_sub, 1)[:, None])
    t = np.arange(T + 1) / cfg.control_freq
    return EpisodeBatch(name, t, d_hist, r_hist, f_hist, rmse, mx, eff, steps, reasons, returns)


def summarize(batch: EpisodeBatch) -> dict[str, Any]:
    """Mean and std over the episodes of each metric, JSON-ready (m, N^2 s)."""
    out: dict[str, Any] = {"episodes": batch.n}
    for key in ("rmse", "max_error", "effort"):
        v = getattr(batch, key)
        out[key] = v.mean(axis=0).tolist()
        out[key + "_std"] = v.std(axis=0).tolist()
        out[key + "_mean"] = float(v.mean())
    per_ep = batch.rmse.mean(axis=1)
    out["rmse_mean_std"] = float(per_ep.std())
    out["terminated"] = int(sum(1 for r in batch.termination if r))
    return out


def load_agent(path: str | os.PathLike[str], algo: str | None = None, device: str = "cpu") -> tuple[ResidualPolicy, dict[str, Any]]:
    """Load a trained model ``.zip`` and the env kwargs it was trained with (see :func:`pdr_gym.pretrained.load_model`)."""
    policy = load_model(path, algo, device)
    return policy, dict(policy.env_kwargs)
