"""The fuzzy baseline on the paper trajectory against the plant's viscous friction.

The paper's Mamdani controller sees the position error only: it has no damping
term, so the closed loop's damping is the plant's viscous carriage friction
``b`` (``RobotParams.viscous_friction``, 20 N s/m by default, a modelling choice:
the paper gives no friction). This script runs the baseline alone (zero residual)
on the paper trajectory for each ``b`` (the plant's only change) and reports the
per-joint RMSE and max |error| over every plant step and how the episode ended.

Run ``python benchmarks/friction_sweep.py`` (about 2 s); it prints a markdown
table and writes ``docs/figures/friction_sweep.json`` and
``docs/figures/friction_sweep.png`` (RMSE per joint against ``b``, log scale).
``--output-samples 101`` sweeps the MATLAB-style sampled centroid instead of the
exact one.

:func:`sweep` is the core (used by ``tests/test_friction_sweep.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

try:
    import pdr_gym  # noqa: F401
except ImportError:  # running from a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.params import RobotParams

__all__ = ["sweep", "markdown_table", "plot", "main", "DEFAULT_FRICTIONS"]

#: Viscous friction coefficients swept by default, N s/m.
DEFAULT_FRICTIONS: tuple[float, ...] = (0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0)
FIG_DIR = Path(__file__).resolve().parent.parent / "docs" / "figures"


def sweep(frictions: Sequence[float] = DEFAULT_FRICTIONS, output_samples: int | None = None,
          segment_time: float = 1.0) -> list[dict[str, Any]]:
    """Fuzzy baseline on the paper trajectory for each viscous friction ``b`` (N s/m).

    Returns one row per ``b``: ``viscous_friction``, ``rmse`` and ``max_error``
    per joint (m, over the plant steps run), ``steps`` (agent steps run, of
    ``max_steps``), ``termination`` ("" or the reason: ``diverged``,
    ``joint_limit``, ``near_singular``) and ``duration`` (s simulated).
    """
    base = RobotParams()
    kw: dict[str, Any] = {"baseline": "fuzzy", "segment_time": segment_time}
    if output_samples is not None:
        kw["baseline_kwargs"] = {"output_samples": int(output_samples)}
    rows = []
    full = None
    for b in frictions:
        batch = run_episodes({**kw, "params": base.replace(viscous_friction=float(b))}, record=False,
                             name=f"b={b:g}")
        steps = int(batch.steps[0])
        if not batch.termination[0]:
            full = steps
        rows.append({
            "viscous_friction": float(b),
            "rmse": batch.rmse[0].tolist(),
            "max_error": batch.max_error[0].tolist(),
            "steps": steps,
            "termination": batch.termination[0],
            "duration": float(steps * (batch.t[1] - batch.t[0])),
        })
    for r in rows:
        r["max_steps"] = full
    return rows


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a markdown table, mm."""
    lines = ["| b (N s/m) | RMSE d1 (mm) | RMSE d2 (mm) | RMSE d3 (mm) | max d1 (mm) | max d2 (mm) | max d3 (mm) | episode |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        rm = " | ".join(f"{1e3 * v:.3g}" if 1e3 * v >= 100 else f"{1e3 * v:.3f}" for v in r["rmse"])
        mx = " | ".join(f"{1e3 * v:.3g}" if 1e3 * v >= 100 else f"{1e3 * v:.3f}" for v in r["max_error"])
        end = "full 10 s" if not r["termination"] else f"{r['termination']} at {r['duration']:.2f} s"
        lines.append(f"| {r['viscous_friction']:g} | {rm} | {mx} | {end} |")
    return "\n".join(lines)


def plot(rows: Sequence[dict[str, Any]], path: str | Path, title: str = "") -> None:
    """RMSE (solid) and max |error| (dashed) per joint against b, log scale; terminated runs marked x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = np.array([r["viscous_friction"] for r in rows])
    rmse = 1e3 * np.array([r["rmse"] for r in rows])
    mx = 1e3 * np.array([r["max_error"] for r in rows])
    term = np.array([bool(r["termination"]) for r in rows])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    colors = ("C0", "C1", "C2")
    for j in range(3):
        ax.plot(b, rmse[:, j], "o-", color=colors[j], label=f"RMSE d{j + 1}")
        ax.plot(b, mx[:, j], "--", color=colors[j], alpha=0.6, label=f"max |e| d{j + 1}")
    if term.any():
        why = ", ".join(sorted({r["termination"].replace("_", " ") for r in rows if r["termination"]}))
        ax.plot(b[term], rmse[term].max(axis=1), "kx", ms=10, mew=2, label=f"episode terminated ({why})")
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_yscale("log")
    ax.set_xticks(b)
    ax.set_xticklabels([f"{v:g}" for v in b])
    ax.set_xlabel("plant viscous friction b (N s/m)")
    ax.set_ylabel("tracking error (mm)")
    ax.set_title(title or "Fuzzy baseline, paper trajectory: error vs viscous friction")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--b", type=float, nargs="+", default=list(DEFAULT_FRICTIONS),
                    help="viscous friction coefficients, N s/m")
    ap.add_argument("--output-samples", type=int, default=None,
                    help="sampled centroid with this many output samples (MATLAB: 101); default exact")
    ap.add_argument("--json", default=str(FIG_DIR / "friction_sweep.json"), help="output JSON ('' to skip)")
    ap.add_argument("--plot", default=str(FIG_DIR / "friction_sweep.png"), help="output PNG ('' to skip)")
    args = ap.parse_args(argv)
    rows = sweep(args.b, args.output_samples)
    print(markdown_table(rows))
    if args.json:
        cmd = " ".join(["python benchmarks/friction_sweep.py", *(sys.argv[1:] if argv is None else argv)])
        meta = {"command": cmd,
                "baseline": "fuzzy", "trajectory": "paper", "output_samples": args.output_samples,
                "units": {"viscous_friction": "N s/m", "rmse": "m", "max_error": "m", "duration": "s"},
                "rows": rows}
        Path(args.json).write_text(json.dumps(meta, indent=2) + "\n")
        print(f"wrote {args.json}")
    if args.plot:
        plot(rows, args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
