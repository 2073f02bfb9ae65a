"""``pdr-ablate``: an ablation study of the task and the agent, chosen on validation, reported on test.

An ablation file (``configs/ablation/<name>.yaml``) names a base training setup (algorithm,
env id, budget, seeds) and its **arms**: each arm changes some environment options
(``env_kwargs``, e.g. the reward's ``error_scale``) or hyperparameters (``hyperparams``,
written to a zoo file for the arm). For every (arm, seed) pair the tool runs ``pdr-train``
as its own process (``--workers`` at a time) into ``<log-folder>/<arm>/s<seed>``; a pair
whose run has its final model is not run again, so the same command resumes an
interrupted study, and ``--gather`` only tabulates.

Per run, the model is the one chosen on the **validation** trajectories during training
(``best_model.zip``), and its validation score is the RMSE that chose it. Per arm, over the
seeds: the validation RMSE's IQM (the selection criterion: the arm with the lowest is
*chosen*), then the **test** RMSE's (50 test trajectories, :func:`~pdr_gym.envs.core.test_seeds`)
and the paper trajectory's, each with a 95 % stratified-bootstrap CI
(:mod:`pdr_gym.agents.stats`), the terminations, and the effect on test against the
reference arm (the ratio of the IQMs and ``P(arm < reference)`` over the seeds). The
table goes to ``ablation.md`` / ``ablation.json`` beside a figure (``ablation.png``), and
with ``--readme`` between ``<!-- ablation:begin -->`` and ``<!-- ablation:end -->``.

Examples::

    pdr-ablate configs/ablation/v1.yaml -f logs/ablation --workers 2 -o docs/ablation --readme README.md
    pdr-ablate configs/ablation/v1.yaml -f logs/ablation --gather -o docs/ablation
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pdr_gym.agents import stats
from pdr_gym.agents.callbacks import load_evaluations
from pdr_gym.agents.cli import add_output, add_progress, add_readme, run_cli
from pdr_gym.agents.cli import ALGO_CHOICES
from pdr_gym.agents.evaluation import load_agent, run_episodes
from pdr_gym.agents.results import update_readme as _update_block
from pdr_gym.config import check_keys, load_yaml
from pdr_gym.envs import ENV_VERSIONS
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import test_seeds
from pdr_gym.errors import ConfigError, PDRError

__all__ = ["main", "load_study", "gather", "render_markdown", "README_BEGIN", "README_END"]

README_BEGIN = "<!-- ablation:begin -->"
README_END = "<!-- ablation:end -->"
_STUDY_KEYS = ("description", "algo", "env", "n_timesteps", "seeds", "eval_freq", "eval_episodes", "conf_file",
               "reference", "arms")
_ARM_KEYS = ("factor", "change", "env_kwargs", "hyperparams", "n_timesteps")


def load_study(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ablation file, checked: unknown keys, algorithm, env id, arms' options (as the env would refuse them)."""
    data = load_yaml(path)
    where = f"ablation file {str(path)!r}"
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(data).__name__}")
    check_keys(data.keys(), _STUDY_KEYS, where)
    study = {"algo": "ppo", "env": "PDR-Track-v0", "seeds": [0, 1, 2], "eval_freq": 50_000, "eval_episodes": 20,
             "conf_file": None, "description": "", **data}
    if study["algo"] not in ALGO_CHOICES:
        raise ConfigError(f"{where}: algo must be one of {list(ALGO_CHOICES)}, got {study['algo']!r}")
    if study["env"] not in ENV_VERSIONS:
        raise ConfigError(f"{where}: env must be one of {sorted(ENV_VERSIONS)}, got {study['env']!r}")
    seeds = study["seeds"]
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise ConfigError(f"{where}: seeds must be a non-empty list of integers >= 0, got {seeds!r}")
    arms = study.get("arms")
    if not isinstance(arms, dict) or not arms:
        raise ConfigError(f"{where}: arms must be a non-empty mapping of arm name to its changes")
    for name, arm in arms.items():
        arm = arm or {}
        if not isinstance(arm, dict):
            raise ConfigError(f"{where}: arm {name!r} must be a mapping, got {arm!r}")
        check_keys(arm.keys(), _ARM_KEYS, f"{where}: arm {name!r}")
        kw = arm.get("env_kwargs") or {}
        try:
            EnvConfig.from_kwargs(**{**ENV_VERSIONS[study["env"]], **kw})
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{where}: arm {name!r}: env_kwargs: {exc}") from None
        arms[name] = {"factor": "", "change": "", "env_kwargs": kw, "hyperparams": arm.get("hyperparams") or {},
                      **{k: v for k, v in arm.items() if k not in ("env_kwargs", "hyperparams")}}
    if study.get("reference") not in arms:
        raise ConfigError(f"{where}: reference must name one of the arms {list(arms)}, got {study.get('reference')!r}")
    n = study.get("n_timesteps")
    if not isinstance(n, int) or n < 1:
        raise ConfigError(f"{where}: n_timesteps must be an integer >= 1, got {n!r}")
    return study


# --------------------------------------------------------------------------- running
def _run_dir(root: Path, arm: str, seed: int) -> Path:
    return root / arm / f"s{seed}"


def _finished(out: Path, env_id: str) -> Path | None:
    """The run folder under ``out`` that holds a final model, or None."""
    for model in sorted(out.glob(f"*/{env_id}_*/{env_id}.zip")):
        return model.parent
    return None


def _arm_conf(study: dict[str, Any], arm: dict[str, Any], out: Path) -> str | None:
    """A zoo file for an arm with hyperparameter changes (the base file's section, updated), or the base file."""
    if not arm["hyperparams"]:
        return study["conf_file"]
    from pdr_gym.config import config_file

    base = study["conf_file"] or str(config_file("agents", f"{study['algo']}.yaml"))
    data = load_yaml(base)
    section = dict(data.get(study["env"]) or {})
    section.update(arm["hyperparams"])
    path = out / "hyperparams.yml"
    path.write_text(yaml.safe_dump({study["env"]: section}, sort_keys=False))
    return str(path)


def _command(study: dict[str, Any], name: str, seed: int, out: Path) -> list[str]:
    arm = study["arms"][name]
    cmd = [sys.executable, "-m", "pdr_gym.agents.train", "--algo", study["algo"], "--env", study["env"],
           "-n", str(int(arm.get("n_timesteps") or study["n_timesteps"])), "--seed", str(seed),
           "-f", str(out), "--eval-freq", str(study["eval_freq"]), "--eval-episodes", str(study["eval_episodes"]),
           "--verbose", "0"]
    conf = _arm_conf(study, arm, out)
    if conf:
        cmd += ["-conf", conf]
    if arm["env_kwargs"]:
        cmd += ["--env-kwargs", json.dumps(arm["env_kwargs"])]
    return cmd


def run_missing(study: dict[str, Any], root: Path, workers: int, progress: bool) -> list[str]:
    """Train every (arm, seed) without a final model; returns the failures (one line each)."""
    jobs = [(a, s) for a in study["arms"] for s in study["seeds"]
            if _finished(_run_dir(root, a, s), study["env"]) is None]
    if not jobs:
        return []
    failures: list[str] = []
    procs: set[subprocess.Popen[bytes]] = set()
    lock = threading.Lock()
    stop = threading.Event()
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(jobs), desc="ablation runs", unit="run")

    def one(job: tuple[str, int]) -> None:
        name, seed = job
        if stop.is_set():
            return
        out = _run_dir(root, name, seed)
        out.mkdir(parents=True, exist_ok=True)
        for old in out.glob(f"*/{study['env']}_*"):  # an unfinished attempt: start it again
            if not (old / f"{study['env']}.zip").is_file():
                import shutil

                shutil.rmtree(old)
        with open(out / "train.log", "wb") as log:
            p = subprocess.Popen(_command(study, name, seed, out), stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
            with lock:
                procs.add(p)
            rc = p.wait()
            with lock:
                procs.discard(p)
        if rc != 0:
            failures.append(f"{name} seed {seed}: pdr-train exit {rc} (see {out / 'train.log'})")
        if bar is not None:
            bar.update(1)

    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(one, jobs))
    except KeyboardInterrupt:
        stop.set()
        with lock:
            for p in procs:
                p.send_signal(signal.SIGINT)  # each saves its model (pdr-train's Ctrl-C)
        raise
    finally:
        if bar is not None:
            bar.close()
    return failures


# --------------------------------------------------------------------------- gathering
def _evaluate(run: Path, n_test: int, env_id: str) -> dict[str, Any]:
    model = run / "best_model.zip"
    if not model.is_file():
        model = run / f"{env_id}.zip"
    policy, kw = load_agent(model)
    test = run_episodes(kw, policy, test_seeds(n_test), "test", record=False)
    paper = run_episodes({**kw, "trajectory": "paper"}, policy, None, "paper", record=False)
    ev = load_evaluations(run) or {}
    val = None
    if "rmse" in ev:
        r = np.asarray(ev["rmse"], dtype=float)
        r = r.reshape(len(r), -1).mean(axis=1)
        term = np.asarray(ev.get("terminated", np.zeros(len(r))))
        ok = r[term == 0]
        val = float(ok.min()) if ok.size else None
    return {"run": str(run), "model": model.name, "validation_rmse": val,
            "test_rmse": float(test.rmse.mean()), "test_rmse_per_trajectory": test.rmse.mean(axis=1).tolist(),
            "test_terminated": sum(1 for t in test.termination if t),
            "paper_rmse": float(paper.rmse[0].mean()), "paper_terminated": int(bool(paper.termination[0])),
            "timesteps": int(ev["timesteps"][-1]) if "timesteps" in ev else None,
            "train_seconds": float(ev["walltime"][-1]) if "walltime" in ev else None}


def _interval(x: list[float], reps: int, seed: int) -> dict[str, Any]:
    iv = stats.interval_estimate(np.asarray(x, dtype=float), "iqm", reps=reps, seed=seed)
    return {"iqm": iv.point, "ci": iv.ci()}


def gather(study: dict[str, Any], root: Path, n_test: int = 50, reps: int = 2000, seed: int = 0,
           progress: bool = False) -> dict[str, Any]:
    """Evaluate every finished run and summarise the arms (see the module docstring). RMSEs in m."""
    pairs = [(a, s) for a in study["arms"] for s in study["seeds"]]
    it = pairs
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(pairs, desc="evaluating runs", unit="run")
    runs: dict[str, list[dict[str, Any]]] = {a: [] for a in study["arms"]}
    missing = []
    for a, s in it:
        run = _finished(_run_dir(root, a, s), study["env"])
        if run is None:
            missing.append(f"{a} seed {s}")
            continue
        runs[a].append({"seed": s, **_evaluate(run, n_test, study["env"])})
    arms: dict[str, Any] = {}
    ref = study["reference"]
    for a, rs in runs.items():
        spec = study["arms"][a]
        row: dict[str, Any] = {"factor": spec["factor"], "change": spec["change"], "env_kwargs": spec["env_kwargs"],
                               "hyperparams": spec["hyperparams"], "n_seeds": len(rs), "runs": rs}
        vals = [r["validation_rmse"] for r in rs if r["validation_rmse"] is not None]
        if vals:
            row["validation"] = _interval(vals, reps, seed)
        if rs:
            row["test"] = _interval([r["test_rmse"] for r in rs], reps, seed)
            row["paper"] = _interval([r["paper_rmse"] for r in rs], reps, seed)
            row["terminated"] = sum(r["test_terminated"] + r["paper_terminated"] for r in rs)
        arms[a] = row
    ref_test = [r["test_rmse"] for r in runs[ref]]
    for a, row in arms.items():
        if "test" in row and ref_test:
            x = [r["test_rmse"] for r in runs[a]]
            row["test_vs_reference"] = {"ratio": row["test"]["iqm"] / arms[ref]["test"]["iqm"],
                                        "p_better": stats.probability_of_improvement(x, ref_test)}
    scored = [a for a, row in arms.items() if "validation" in row]
    chosen = min(scored, key=lambda a: arms[a]["validation"]["iqm"]) if scored else None
    return {"description": study.get("description", ""), "algo": study["algo"], "env": study["env"],
            "n_timesteps": study["n_timesteps"], "seeds": study["seeds"], "reference": ref, "chosen": chosen,
            "n_test_trajectories": n_test, "bootstrap_reps": reps, "missing": missing, "arms": arms}


def _mm(iv: dict[str, Any] | None) -> str:
    if not iv:
        return "n/a"
    lo, hi = iv["ci"]
    return f"{iv['iqm'] * 1e3:.3f} [{lo * 1e3:.3f}, {hi * 1e3:.3f}]"


def render_markdown(summary: dict[str, Any]) -> str:
    """The ablation table (markdown), in the file's arm order."""
    ref, chosen = summary["reference"], summary["chosen"]
    lines = [
        f"{summary['algo'].upper()} on {summary['env']}, {summary['n_timesteps']:,} steps per run, seeds "
        f"{summary['seeds']}; RMSE in mm (mean over the joints), IQM over the seeds [95 % bootstrap CI]. "
        f"Each run's model is its best on the validation trajectories; the arm *chosen* has the lowest "
        f"validation IQM; test ({summary['n_test_trajectories']} trajectories) and paper only report. "
        f"Effect: test IQM against the reference arm **{ref}**, and P(arm < {ref}) over the seeds.",
        "",
        "| arm | factor | change | validation | test | paper | test vs ref | P(better) | term. |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for a, row in summary["arms"].items():
        vs = row.get("test_vs_reference")
        ratio, pb = ("", "") if vs is None else (f"{vs['ratio']:.2f}x", f"{vs['p_better']:.2f}")
        name = f"**{a}** (chosen)" if a == chosen else (f"{a} (ref)" if a == ref else a)
        lines.append(f"| {name} | {row['factor']} | {row['change']} | {_mm(row.get('validation'))} | "
                     f"{_mm(row.get('test'))} | {_mm(row.get('paper'))} | "
                     f"{ratio} | {pb} | "
                     f"{row.get('terminated', 'n/a')} |")
    if summary["missing"]:
        lines += ["", f"Not yet run: {', '.join(summary['missing'])}."]
    return "\n".join(lines) + "\n"


def plot(summary: dict[str, Any], path: Path) -> Path:
    """Validation and test IQM per arm with their CIs (log scale)."""
    import matplotlib.pyplot as plt

    names = [a for a, row in summary["arms"].items() if "test" in row]
    fig, ax = plt.subplots(figsize=(8, 0.42 * len(names) + 1.5))
    y = np.arange(len(names))
    for k, (key, color) in enumerate((("validation", "tab:blue"), ("test", "tab:orange"))):
        pts = [summary["arms"][a].get(key) for a in names]
        ok = [i for i, p in enumerate(pts) if p]
        m = np.array([pts[i]["iqm"] for i in ok]) * 1e3
        lo = np.array([pts[i]["ci"][0] for i in ok]) * 1e3
        hi = np.array([pts[i]["ci"][1] for i in ok]) * 1e3
        ax.errorbar(m, y[ok] + (k - 0.5) * 0.3, xerr=[m - lo, hi - m], fmt="o", color=color, capsize=3, label=key)
    ax.set_yticks(y, [f"{a} *" if a == summary["chosen"] else a for a in names])
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("tracking RMSE (mm), IQM over seeds, 95 % CI")
    ax.set_title(f"ablation: {summary['algo'].upper()}, {summary['n_timesteps']:,} steps (* chosen on validation)")
    ax.grid(alpha=0.3, which="both", axis="x")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def update_readme(path: str | Path, markdown: str) -> bool:
    """Rewrite the block between :data:`README_BEGIN` and :data:`README_END` in ``path``; True if it changed."""
    return _update_block(path, markdown, README_BEGIN, README_END)


# --------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pdr-ablate", description=__doc__.split("\n\n")[0],
                                epilog="Examples:\n  pdr-ablate configs/ablation/v1.yaml -f logs/ablation --workers 2 "
                                       "-o docs/ablation --readme README.md",
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", help="ablation file (YAML; see configs/ablation/v1.yaml)")
    p.add_argument("-f", "--log-folder", default="logs/ablation", help="root of the runs (default: %(default)s)")
    p.add_argument("--workers", type=int, default=1, help="trainings at a time (default: %(default)s)")
    p.add_argument("--gather", action="store_true", help="run nothing: evaluate the finished runs and tabulate")
    p.add_argument("--n-trajectories", type=int, default=50, help="test trajectories (default: %(default)s)")
    p.add_argument("--bootstrap-reps", type=int, default=2000, help="bootstrap replicates (default: %(default)s)")
    add_readme(p, "ablation")
    add_output(p, "results/ablation", "where ablation.json, ablation.md and ablation.png go")
    add_progress(p)
    return p


def main(argv: list[str] | None = None) -> int:
    return run_cli(_main, argv, "pdr-ablate")


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    for flag, v in (("--workers", args.workers), ("--n-trajectories", args.n_trajectories),
                    ("--bootstrap-reps", args.bootstrap_reps)):
        if v < 1:
            raise ConfigError(f"{flag} must be >= 1, got {v}")
    study = load_study(args.study)
    root = Path(args.log_folder)
    failures: list[str] = []
    if not args.gather:
        try:
            failures = run_missing(study, root, args.workers, args.progress)
        except KeyboardInterrupt:
            print("pdr-ablate: interrupted; the runs saved their models. Run the same command again to go on.",
                  file=sys.stderr)
            return 130
    summary = gather(study, root, args.n_trajectories, args.bootstrap_reps, progress=args.progress)
    if not any("test" in row for row in summary["arms"].values()):
        raise PDRError(f"no finished run under {str(root)!r} for this study")
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    md = render_markdown(summary)
    (out / "ablation.json").write_text(json.dumps(summary, indent=1, default=float))
    (out / "ablation.md").write_text(md)
    plot(summary, out / "ablation.png")
    if args.readme:
        update_readme(args.readme, md + f"\n![ablation]({os.path.relpath(out / 'ablation.png', Path(args.readme).parent)})\n")
    print(md)
    for f in failures:
        print(f"pdr-ablate: failed: {f}", file=sys.stderr)
    return 1 if failures else 0



if __name__ == "__main__":
    raise SystemExit(main())
