"""What compensating a measurement delay could reach (issue #15 diagnostic): computed torque whose feedback compares the
delayed measurement with the reference delayed as much, told the delay (an oracle), on the paper trajectory and on
validation trajectories.

    python docs/robustness/delay_compensation/ceiling.py docs/robustness/delay_compensation/ceiling.json

A measurement delay ``d`` fails computed torque from 8 ms on at any bandwidth (``../bandwidth/``): its feedback
compares ``x(t - d)`` with ``r(t)``, an error of about ``v_ref d`` that it fights while tracking. Here the law's
``reference_delay = h`` (``baseline_kwargs``; the compiled servo loop) makes the feedback error
``r(t - h) - x(t - d)``, the feedforward ``r''(t)`` unchanged, with ``h = d`` (and ``h = 0``, the plain law, for
comparison), over the robustness grid's measurement delays (``configs/robustness/default.yaml``), on the paper
trajectory and the first ``--n-trajectories`` validation trajectories (``pdr_gym.envs.splits.validation_seeds``;
never the test set). A pair passes as in the leaderboard: not terminated and max |error| under 5 mm.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import yaml

import pdr_gym
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.envs.splits import validation_seeds

GRID = Path(pdr_gym.__file__).resolve().parents[1] / "configs/robustness/default.yaml"
THRESHOLD = 0.005  # m: the grid's success threshold


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--gains", nargs="+", default=["900,60", "3600,120"], help="kp,kd pairs (1/s^2, 1/s)")
    ap.add_argument("--n-trajectories", type=int, default=10, help="validation trajectories (besides the paper's)")
    args = ap.parse_args()
    delays = yaml.safe_load(GRID.read_text())["delay"]["measurement"]
    seeds = validation_seeds(args.n_trajectories)
    rows = []
    for g in args.gains:
        kp, kd = (float(x) for x in g.split(","))
        for d in delays:
            for h in sorted({0.0, d}):
                t0 = time.perf_counter()
                kw = {"baseline": "computed_torque", "baseline_kwargs": {"kp": kp, "kd": kd, "reference_delay": h},
                      "meas_delay": d, "control_freq": 200.0}
                paper = run_episodes({**kw, "trajectory": "paper"}, None, None, record=False)
                rand = run_episodes(kw, None, seeds, record=False)
                mx = np.concatenate([paper.max_error.max(axis=1), rand.max_error.max(axis=1)])
                ok = (mx < THRESHOLD) & ~np.array([bool(x) for x in paper.termination + rand.termination])
                row = {"kp": kp, "kd": kd, "meas_delay_ms": round(d * 1e3, 6), "reference_delay_ms": round(h * 1e3, 6),
                       "paper_max_error_mm": float(mx[0] * 1e3), "paper_rmse_mm": float(paper.rmse.max() * 1e3),
                       "paper_passed": bool(ok[0]), "validation_passed": int(ok[1:].sum()),
                       "validation_max_error_mm": [float(x * 1e3) for x in mx[1:]]}
                rows.append(row)
                print(f"kp {kp:g} kd {kd:g}: measurement delay {d * 1e3:g} ms, reference delayed {h * 1e3:g} ms: paper "
                      f"max {row['paper_max_error_mm']:.2f} mm, validation {row['validation_passed']}/{len(seeds)} "
                      f"passed ({time.perf_counter() - t0:.0f} s)", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python docs/robustness/delay_compensation/ceiling.py",
                                    "validation_seeds": seeds, "threshold_m": THRESHOLD, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
