"""Ship the validation-best run of a pdr-train sweep as a pretrained model (``pdr_gym/assets/pretrained/<name>/``).

The run is chosen by its best validation RMSE (``evaluations.npz``, evaluations without a
termination) and nothing else: the test trajectories play no part in the choice.

    python benchmarks/ship_pretrained.py logs/protocol/residual/ppo --name ppo_residual
    python benchmarks/ship_pretrained.py logs/v1/ppo --name ppo_residual_v1

``--model PATH`` ships that model file instead (a choice made elsewhere on validation data, e.g. the
robust agent's on ``pdr-robustness --split validation``); its VecNormalize statistics and its run's
``config.yml`` go with it.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from pdr_gym.agents.callbacks import load_evaluations
from pdr_gym.pretrained import ESTIMATOR_FILE, PRETRAINED_DIR, STUDENT_FILE, companion_paths


def best_validation_rmse(run: Path) -> float:
    ev = load_evaluations(run)
    if ev is None or "rmse" not in ev:
        return float("inf")
    ok = np.asarray(ev["terminated"]) == 0
    return float(np.asarray(ev["rmse"])[ok].mean(axis=1).min()) if ok.any() else float("inf")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folder", nargs="?", default=None, help="folder of pdr-train runs of one configuration (<log>/<algo>; searched recursively)")
    ap.add_argument("--name", default="ppo_residual", help="name of the shipped model")
    ap.add_argument("--model", default=None, help="ship this model .zip of the folder's runs (chosen on validation)")
    args = ap.parse_args()
    if args.model is not None:
        ship(Path(args.model), args.name)
        return
    if args.folder is None:
        ap.error("give the folder of runs, or --model")
    runs = sorted(p for p in Path(args.folder).rglob("*") if p.is_dir() and (p / "best_model.zip").is_file()
                  and any(p.glob("PDR-Track-v*.zip")))  # finished runs of any version
    scores = {run: best_validation_rmse(run) for run in runs}
    for run, s in scores.items():
        print(f"{run}: best validation RMSE {s * 1e3:.4f} mm")
    best = min(scores, key=scores.get)
    ship(best / "best_model.zip", args.name)
    print(f"(validation RMSE {scores[best] * 1e3:.4f} mm)")


def ship(model: Path, name: str) -> None:
    """Copy ``model``, its VecNormalize statistics and its run's ``config.yml`` to the pretrained folder ``name``
    (and, for a student made by ``pdr-adapt``, ``student.json`` and ``estimator.pt``)."""
    if not model.is_file() or not (model.parent / "config.yml").is_file():
        raise SystemExit(f"ship_pretrained: {model} is not a model of a pdr-train run (with config.yml beside it)")
    out = PRETRAINED_DIR / name
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(model, out / "model.zip")
    stats = companion_paths(model)[0]
    if stats.is_file():
        shutil.copy(stats, out / "vecnormalize.pkl")
    shutil.copy(model.parent / "config.yml", out / "config.yml")
    for f in (STUDENT_FILE, ESTIMATOR_FILE):
        if (model.parent / f).is_file():
            shutil.copy(model.parent / f, out / f)
        elif (out / f).is_file():
            (out / f).unlink()  # what was shipped before under this name was a student, this one is not
    print(f"shipped {model} as {out}")


if __name__ == "__main__":
    main()
