"""Validation robustness scores of one design over its training seeds: IQM and 95 % bootstrap CI (issue #15).

    python docs/robustness/seeds/aggregate.py OUT.md [--model-file best_model] DIR [DIR ...]

Each DIR holds a pdr-robustness leaderboard.json of the validation split
(`pdr-robustness --split validation --n-trajectories 10 --model <run>/... -o DIR`). Every agent row of every
file is one training run (baselines are left out; with --model-file only the rows of that model file, e.g. each
run's best_model); rows are grouped by design, the row's name up to "_seed".
Per design and category: the runs' success rates, their interquartile mean and its percentile-bootstrap 95 %
confidence interval over runs (pdr_gym.agents.stats, rliable's scheme), and the same for the nominal RMSE.
"""
from __future__ import annotations

import argparse
import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np

from pdr_gym.agents import stats

CATS = ("model_mismatch", "measurement_noise", "actuator_noise", "actuator_lag", "delay", "pushes", "overall")
BASELINES = ("fuzzy", "pd", "computed_torque")


def main(out: str, dirs: list[str], model_file: str | None = None) -> None:
    runs: dict[str, dict[str, dict[str, float]]] = defaultdict(dict)
    for d in dirs:
        board = json.loads((Path(d) / "leaderboard.json").read_text())
        for name, c in board["controllers"].items():
            if name in BASELINES or (model_file is not None and name.split("/")[-1] != model_file):
                continue
            design = re.sub(r"_seed\d+", "", name.split("/")[0])
            row = dict(c["scores"]["validation"])
            row["nominal_rmse_mm"] = 1e3 * c["nominal"]["validation"]["rmse"]
            runs[design][name] = row
    lines = ["# Validation robustness over training seeds", "",
             f"`python docs/robustness/seeds/aggregate.py {out} "
             f"{'--model-file ' + model_file + ' ' if model_file else ''}{' '.join(dirs)}`", "",
             "Success rates on the validation sweep (10 validation trajectories + the paper trajectory), one training run "
             "a row; per design the interquartile mean over runs and its 95 % percentile-bootstrap interval (2000 "
             "replicates, runs resampled). Nominal RMSE in mm.", "",
             "| design | runs | " + " | ".join(CATS) + " | nominal RMSE (mm) |",
             "|---|---|" + "---|" * (len(CATS) + 1)]
    for design, rows in sorted(runs.items()):
        cells = []
        for key in (*CATS, "nominal_rmse_mm"):
            x = np.array([r[key] for r in rows.values()])[:, None]
            iv = stats.interval_estimate(x, "iqm", seed=0, stratified=False)
            lo, hi = iv.ci()
            fmt = "{:.3f}"
            cells.append(f"{fmt.format(iv.point)} [{fmt.format(lo)}, {fmt.format(hi)}]")
        lines.append(f"| {design} | {len(rows)} | " + " | ".join(cells) + " |")
    lines += ["", "Runs:", "", "| run | " + " | ".join(CATS) + " | nominal RMSE (mm) |", "|---|" + "---|" * (len(CATS) + 1)]
    for design, rows in sorted(runs.items()):
        for name, r in sorted(rows.items()):
            lines.append(f"| {name} | " + " | ".join(f"{r[k]:.3f}" for k in (*CATS, "nominal_rmse_mm")) + " |")
    Path(out).write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out")
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--model-file", default=None, help="only the rows of this model file (e.g. best_model)")
    a = ap.parse_args()
    main(a.out, a.dirs, a.model_file)
