"""Figures of an evaluation, after the paper's Figs 10-13 (matplotlib, Agg, PNG)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pdr_gym.agents.evaluation import EpisodeBatch  # noqa: E402
from pdr_gym.kinematics import forward_kinematics  # noqa: E402
from pdr_gym.paper_data import table1_task_points  # noqa: E402
from pdr_gym.params import RobotParams  # noqa: E402
from pdr_gym.units import m_to_cm  # noqa: E402

__all__ = ["plot_joint_tracking", "plot_tracking_errors", "plot_path_3d", "plot_rmse_bars", "plot_robot"]

_COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink"]


def plot_joint_tracking(batches: Sequence[EpisodeBatch], path: Path, episode: int = 0) -> Path:
    """Desired vs obtained carriage position per joint (paper Figs 10-12), cm."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ref = batches[0]
    for j, ax in enumerate(axes):
        ax.plot(ref.t, m_to_cm(ref.d_ref[episode, :, j]), "k--", lw=1.6, label="desired")
        for c, b in zip(_COLORS, batches):
            ax.plot(b.t, m_to_cm(b.d[episode, :, j]), color=c, lw=1.0, label=f"obtained: {b.name}")
        ax.set_ylabel(f"$d_{j + 1}$ (cm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", fontsize=8)
    axes[0].set_title("Desired vs obtained prismatic joint trajectories (paper Figs 10-12)")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_tracking_errors(batches: Sequence[EpisodeBatch], path: Path, episode: int = 0) -> Path:
    """Tracking error per joint over time (paper Fig 13), mm."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, ax in enumerate(axes):
        for c, b in zip(_COLORS, batches):
            e = (b.d_ref[episode, :, j] - b.d[episode, :, j]) * 1e3
            ax.plot(b.t, e, color=c, lw=0.9, label=b.name)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel(f"$e_{j + 1}$ (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title("Tracking error of the prismatic joints (paper Fig 13)")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_path_3d(batches: Sequence[EpisodeBatch], path: Path, params: RobotParams | None = None,
                 episode: int = 0, via_points: np.ndarray | None = None) -> Path:
    """End-effector path in operational space with the via points (paper's last figure), cm."""
    params = params or RobotParams()
    fig = plt.figure(figsize=(7, 6.5))
    ax = fig.add_subplot(projection="3d")
    ref_P = m_to_cm(forward_kinematics(batches[0].d_ref[episode], params))
    ax.plot(*ref_P.T, "k--", lw=1.4, label="desired")
    for c, b in zip(_COLORS, batches):
        ok = np.all(np.isfinite(b.d[episode]), axis=1)
        P = m_to_cm(forward_kinematics(b.d[episode][ok], params))
        ax.plot(*P.T, color=c, lw=1.0, label=f"obtained: {b.name}")
    vp = m_to_cm(table1_task_points() if via_points is None else via_points)
    ax.scatter(*vp.T, color="crimson", s=25, depthshade=False, label="via points")
    for i, p in enumerate(vp[:-1] if via_points is None else vp):
        ax.text(p[0], p[1], p[2] + 1.0, str(i), fontsize=8)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_zlabel("z (cm)")
    ax.set_title("End-effector path in operational space (Table 1)")
    ax.legend(fontsize=8, loc="upper left")
    ax.view_init(elev=22, azim=-60)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rmse_bars(rows: Sequence[tuple[str, np.ndarray, np.ndarray]], path: Path, title: str) -> Path:
    """Per-joint RMSE (mm) with std error bars, one group per controller."""
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(rows)), 4))
    w = 0.25
    x = np.arange(len(rows))
    for j in range(3):
        means = [r[1][j] * 1e3 for r in rows]
        stds = [r[2][j] * 1e3 for r in rows]
        ax.bar(x + (j - 1) * w, means, w, yerr=stds, capsize=3, label=f"joint {j + 1}")
    ax.set_xticks(x, [r[0] for r in rows])
    ax.set_ylabel("RMSE (mm)")
    ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_robot(batch: EpisodeBatch, path: Path, params: RobotParams | None = None, episode: int = 0,
               time_s: float = 6.5) -> Path:
    """A frame of the environment's renderer at ``time_s`` with the reference path and the trail so far."""
    from pdr_gym.envs.rendering import RobotRenderer

    params = params or RobotParams()
    k = int(np.clip(np.searchsorted(batch.t, time_s), 0, len(batch.t) - 1))
    d = batch.d[episode, k]
    with RobotRenderer(params, width=520, height=520) as r:
        frame = r.render(
            d,
            reference_path=forward_kinematics(batch.d_ref[episode], params),
            target=forward_kinematics(batch.d_ref[episode, k], params),
            trail=forward_kinematics(batch.d[episode, max(0, k - 150): k + 1], params),
            text=f"{batch.name}, t = {batch.t[k]:.2f} s",
        )
    plt.imsave(path, frame)
    return path
