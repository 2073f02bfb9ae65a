"""The results of a ``pdr-tune`` study, from the study alone (any worker, any machine).

In ``<log-folder>/<algo>_<study>/``: ``best_hyperparams.yml`` (the best completed
trial as a zoo hyperparameter file, :func:`export_best`), ``trials.csv`` (every
trial), ``optimization_history.png`` and ``param_importances.png``
(:func:`export_plots`). Files are replaced whole, so several workers may share the folder.
"""

from __future__ import annotations

import csv
import json
import os
import threading
import warnings
from pathlib import Path

import optuna
import yaml
from optuna.trial import TrialState

from pdr_gym.agents.tune_space import build_section

__all__ = ["report_dir", "export_best", "export_plots", "BEST_FILE", "SETTINGS_ATTR"]

#: What the exported file is called, in ``<log-folder>/<algo>_<study>/``.
BEST_FILE = "best_hyperparams.yml"
#: Study user attribute: what every worker of the study must agree on (and what the export is built from).
SETTINGS_ATTR = "pdr_tune"


def report_dir(log_folder: str | os.PathLike[str], algo: str, study_name: str) -> Path:
    return Path(log_folder) / f"{algo}_{study_name}"


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)  # several workers may share the folder: readers never see half a file


def export_best(study: optuna.Study, out: Path, storage_shown: str) -> Path | None:
    """Write ``best_hyperparams.yml`` (zoo format) and ``trials.csv``; the YAML's path, or None if nothing completed."""
    settings = study.user_attrs.get(SETTINGS_ATTR)
    out.mkdir(parents=True, exist_ok=True)
    trials = study.get_trials(deepcopy=False)
    names = sorted({p for t in trials for p in t.params})
    lines = [["number", "state", "rmse_mm", *names, "worker", "datetime_start", "duration_s"]]
    for t in trials:
        duration = (t.datetime_complete - t.datetime_start).total_seconds() if t.datetime_complete and t.datetime_start else ""
        lines.append([t.number, t.state.name, "" if t.value is None else f"{t.value * 1e3:.6f}",
                      *(t.params.get(n, "") for n in names), t.user_attrs.get("worker", ""),
                      t.datetime_start.isoformat(timespec="seconds") if t.datetime_start else "", duration])
    import io

    buf = io.StringIO()
    csv.writer(buf).writerows(lines)
    _atomic_write(out / "trials.csv", buf.getvalue())
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if not complete or settings is None:
        return None
    best = study.best_trial
    section = build_section(settings["base"], best.params, settings["space"], settings["algo"],
                            settings["n_timesteps"], settings["cli_env_kwargs"], f"study {study.study_name!r}")
    sampled = ", ".join(f"{k}={v}" for k, v in best.params.items())
    header = (
        f"# pdr-tune: best of {len(complete)} completed trials ({len(trials)} in all) of study "
        f"{study.study_name!r} ({storage_shown}):\n"
        f"# trial {best.number}, validation RMSE {best.value * 1e3:.4f} mm (mean over joints and "
        f"{settings['eval_episodes']} validation trajectories) after {settings['n_timesteps']} timesteps, seed {settings['seed']}.\n"
        f"# sampled: {sampled}\n"
        f"# base: {settings['conf_file']}; search space: {settings['space_file']}\n"
        f"# Train with it: pdr-train --algo {settings['algo']} -conf {out / BEST_FILE} [-n <more timesteps>]\n"
    )
    path = out / BEST_FILE
    _atomic_write(path, header + yaml.safe_dump({settings["env"]: section}, sort_keys=False))
    return path


def export_plots(study: optuna.Study, out: Path) -> list[str]:
    """``optimization_history.png`` and ``param_importances.png``; returns notes on what was skipped."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    notes = []
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # optuna's ExperimentalWarning for the matplotlib backend
        for name, plot, need in (("optimization_history.png", ovm.plot_optimization_history, 1),
                                 ("param_importances.png", ovm.plot_param_importances, 2)):
            varying = {n for n in {p for t in complete for p in t.params}
                       if len({json.dumps(t.params.get(n), default=str) for t in complete}) > 1}
            if len(complete) < need or (need == 2 and not varying):
                notes.append(f"{name} skipped: needs {need} completed trial(s)"
                             + (" whose parameters differ" if need == 2 else "") + f", the study has {len(complete)}")
                continue
            try:
                ax = plot(study)
                fig = ax.figure if hasattr(ax, "figure") else plt.gcf()
                fig.tight_layout()
                fig.savefig(out / name, dpi=110)
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:
                notes.append(f"{name} skipped: {exc}")
            finally:
                plt.close("all")
    return notes
