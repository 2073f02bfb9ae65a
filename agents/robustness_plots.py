"""The figures of ``pdr-robustness``: per category, RMSE, max error and success rate against each swept parameter."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pdr_gym.agents.robustness_grid import TITLES

__all__ = ["plot_category"]


def plot_category(report: Mapping[str, Any], category: str, path: Path) -> Path:
    """RMSE, max error (with the success threshold) and success rate vs each swept parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = report["controllers"]
    names = list(results)
    sweeps = list(results[names[0]]["categories"][category])
    groups = [g for g in next(iter(results.values()))["scores"] if g != "all"] or ["all"]
    styles = {"random": "-", "paper": "--"}
    thr_mm = report["success_threshold"] * 1e3
    width = max(7.0, 3.6 * len(sweeps) + 1)
    fig, axes = plt.subplots(3, len(sweeps), figsize=(width, 8.5), squeeze=False, sharex="col")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, sw in enumerate(sweeps):
        xscale = report["xscale"][category][sw]
        for k, name in enumerate(names):
            data = results[name]["categories"][category][sw]
            x = np.array([p["value"] for p in data["points"]]) * xscale
            for g in groups:
                m = [p["metrics"][g] for p in data["points"]]
                style = dict(color=colors[k % len(colors)], ls=styles.get(g, "-"), marker="o", ms=3, lw=1.2,
                             label=f"{name} ({g})")
                axes[0, col].plot(x, [v["rmse"] * 1e3 for v in m], **style)
                axes[1, col].plot(x, [v["max_error"] * 1e3 for v in m], **style)
                axes[2, col].plot(x, [v["success_rate"] for v in m], **style)
        axes[1, col].axhline(thr_mm, color="k", lw=0.8, ls=":", label=f"threshold {thr_mm:g} mm")
        axes[0, col].set_title(sw, fontsize=10)
        axes[2, col].set_xlabel(results[names[0]]["categories"][category][sw]["xlabel"], fontsize=9)
        axes[2, col].set_ylim(-0.05, 1.05)
        for row in range(2):
            axes[row, col].set_yscale("log")
        for row in range(3):
            axes[row, col].grid(alpha=0.3)
    axes[0, 0].set_ylabel("RMSE (mm)")
    axes[1, 0].set_ylabel("max |error| (mm), worst trajectory")
    axes[2, 0].set_ylabel("success rate")
    handles, labels = axes[1, 0].get_legend_handles_labels()
    ncol = max(1, min(len(labels), int(width / 2.4)))
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(f"robustness: {TITLES[category]}")
    fig.tight_layout(rect=(0, 0.02 + 0.03 * math.ceil(len(labels) / ncol), 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
