"""``pdr-sweep``: train one configuration over several seeds in parallel, then tabulate test-set results.

Runs ``pdr-train`` once per ``--seeds`` value, ``--workers`` at a time, each as its
own process (``python -m pdr_gym.agents.train``; its output goes to ``<output-dir>/seed_<s>.log``).
Every option ``pdr-sweep`` does not know itself is passed through to ``pdr-train``
unchanged (``-conf``, ``-n``, ``--env-kwargs``, ``--eval-freq``, ``--n-envs``, ...),
and checked by ``pdr-train``'s own parser before anything starts. The runs land in
``<log-folder>/<algo>/PDR-Track-v0_<k>`` as usual (so ``pdr-results <log-folder>``
works on them too).

Then each run's ``--model-name`` (default ``best_model.zip``, the best on pdr-train's
held-out evaluations; the final model if the run made no evaluation) is evaluated with
:func:`pdr_gym.agents.evaluation.run_episodes` on the paper trajectory and on
``--n-trajectories`` test random trajectories, and ``sweep.md`` / ``sweep.json``
in ``--output-dir`` give per-seed RMSEs and their mean +- std over the seeds, beside
the baseline controller alone on the same task.

A seed whose training or evaluation fails is listed as FAILED with its exit status
and log file, left out of the mean, and makes the exit status 1. Ctrl-C (or
SIGTERM, SIGHUP) stops every running training with one SIGINT (each saves its
model, as pdr-train does on Ctrl-C; the trainings run in their own sessions, so
that a terminal's Ctrl-C reaches them only through pdr-sweep), starts no new one,
and writes the table of the finished seeds; exit status 130.

Examples::

    pdr-sweep --algo ppo --seeds 0 1 2 --workers 2 -n 1000000 -f logs/sweep_ppo
    pdr-sweep --algo sac --seeds 0 1 2 3 -conf logs/sac_pdr_sac/best_hyperparams.yml -f logs/sweep_sac \\
        --env-kwargs residual_scale:5.0 --n-trajectories 50

Exit status: 0 every seed done, 1 some seed failed, 130 interrupted, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pdr_gym.agents.evaluation import load_agent, run_episodes
from pdr_gym.agents.train import build_parser as train_parser
from pdr_gym.envs import ENV_ID
from pdr_gym.envs.core import test_seeds
from pdr_gym.errors import PDRError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="pdr-sweep", allow_abbrev=False,  # never take an abbreviation of a pdr-train option for ours
        description="Train one configuration over several seeds in parallel (pdr-train processes), then the "
                    "mean +- std of the test-set tracking RMSE over the seeds. Options not listed here go to pdr-train.",
        epilog="Example: pdr-sweep --algo ppo --seeds 0 1 2 --workers 2 -n 1000000 -f logs/sweep_ppo",
    )
    p.add_argument("--algo", required=True, choices=("ppo", "sac", "td3"), help="RL algorithm (passed to pdr-train)")
    p.add_argument("--env", default=ENV_ID, help="environment id (default: %(default)s)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default: 0 1 2)")
    p.add_argument("--workers", type=int, default=None,
                   help="trainings at a time (default: the number of seeds, at most the number of CPU cores)")
    p.add_argument("-f", "--log-folder", default="logs", help="pdr-train's log folder (default: %(default)s)")
    p.add_argument("--n-trajectories", type=int, default=50, help="test random trajectories (default: %(default)s)")
    p.add_argument("--model-name", default="best_model.zip",
                   help="model of each run to evaluate (default: %(default)s; the final model if a run has none)")
    p.add_argument("-o", "--output-dir", default=None, help="where sweep.md, sweep.json and the logs go "
                   "(default: <log-folder>/sweep_<algo>)")
    return p


def _check_train_args(args: argparse.Namespace, rest: list[str]) -> argparse.ArgumentParser:
    """Parse the pass-through options with pdr-train's parser now (argparse exits 2 on a mistake)."""
    tp = train_parser()
    tp.prog = "pdr-sweep (options passed to pdr-train)"
    tp.set_defaults(seed=None)
    ns = tp.parse_args(["--algo", args.algo, "--env", args.env, "-f", args.log_folder, *rest])
    if ns.seed is not None:
        tp.error("give the seeds with --seeds, not --seed")
    return tp


# --------------------------------------------------------------------------- training
class _Seeds:
    """The pdr-train processes of a sweep; Ctrl-C forwards one SIGINT to each running one."""

    def __init__(self, args: argparse.Namespace, rest: list[str], out: Path) -> None:
        self.args, self.rest, self.out = args, rest, out
        self.stop = threading.Event()
        self.procs: dict[int, subprocess.Popen] = {}
        self.lock = threading.Lock()
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("MPLBACKEND", "Agg")
        self.env = env

    def command(self, seed: int) -> list[str]:
        a = self.args
        return [sys.executable, "-m", "pdr_gym.agents.train", "--algo", a.algo, "--env", a.env, "--seed", str(seed),
                "-f", a.log_folder, *self.rest]

    def run(self, seed: int) -> dict[str, Any]:
        log = self.out / f"seed_{seed}.log"
        result: dict[str, Any] = {"seed": seed, "log": str(log), "command": ["pdr-train", *self.command(seed)[3:]]}
        t0 = time.perf_counter()
        with self.lock:  # with interrupt(): a seed is either never started or gets its SIGINT
            if self.stop.is_set():
                return {**result, "status": "not started"}
            fh = log.open("w")
            try:  # own session: a Ctrl-C at the terminal reaches pdr-sweep only, which then sends exactly one SIGINT
                proc = subprocess.Popen(self.command(seed), stdout=fh, stderr=subprocess.STDOUT, env=self.env,
                                        start_new_session=True)
            except BaseException:
                fh.close()
                raise
            self.procs[seed] = proc
        with fh:
            print(f"pdr-sweep: seed {seed}: started (pid {proc.pid}), log {log}", flush=True)
            rc = proc.wait()
            with self.lock:
                self.procs.pop(seed, None)
        result.update(returncode=rc, wall_time_s=round(time.perf_counter() - t0, 1))
        text = log.read_text(errors="replace")
        m = re.search(r"^Run folder: (.+)$", text, flags=re.M)
        if m:
            result["run_dir"] = m.group(1).strip()
        if rc == 0:
            result["status"] = "done"
        elif rc == 130:
            result["status"] = "interrupted"
        else:
            errors = [line for line in text.splitlines() if line.startswith("error:") or "Error" in line]
            result["status"] = "failed"
            result["error"] = (errors[-1] if errors else (text.strip().splitlines() or ["(no output)"])[-1])[:500]
        print(f"pdr-sweep: seed {seed}: {result['status']} (exit {rc}) after {result['wall_time_s']} s", flush=True)
        return result

    def interrupt(self) -> None:
        with self.lock:
            self.stop.set()
            procs = list(self.procs.values())
        for proc in procs:
            if proc.poll() is None:
                try:
                    proc.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass


def _find_run_dirs(results: list[dict[str, Any]], log_folder: Path, algo: str, env_id: str, before: set[Path]) -> None:
    """Run folders of seeds whose log did not name one (pdr-train --verbose 0): new folders with that seed."""
    claimed = {Path(r["run_dir"]).resolve() for r in results if r.get("run_dir")}
    base = log_folder / algo
    new = sorted(p for p in base.glob(f"{env_id}_*") if p.resolve() not in before and p.resolve() not in claimed) if base.is_dir() else []
    for r in results:
        if r.get("run_dir") or r.get("status") == "not started":
            continue
        for p in new:
            conf = p / "config.yml"
            if conf.is_file() and (yaml.safe_load(conf.read_text()) or {}).get("seed") == r["seed"]:
                r["run_dir"] = str(p)
                new.remove(p)
                break


# --------------------------------------------------------------------------- evaluation and table
def _evaluate(r: dict[str, Any], model_name: str, env_id: str, seeds: list[int]) -> dict[str, Any] | None:
    """Evaluate one finished run in place; returns its env kwargs (for the baseline row)."""
    run = Path(r["run_dir"])
    model = run / model_name
    if not model.is_file():
        final = run / f"{env_id}.zip"
        r["note"] = f"no {model_name} (no evaluation during training): final model"
        model = final
    r["model"] = str(model)
    policy, kw = load_agent(model)
    paper = run_episodes(kw, policy, None, f"seed {r['seed']}", record=False)
    rand = run_episodes(kw, policy, seeds, f"seed {r['seed']}", record=False)
    r["paper_rmse"] = paper.rmse[0].tolist()
    r["random_rmse"] = rand.rmse.mean(axis=0).tolist()
    r["random_rmse_std_over_trajectories"] = rand.rmse.mean(axis=1).std().item()
    r["paper_terminated"] = paper.termination[0] or None
    r["random_terminated"] = sum(1 for t in rand.termination if t)
    return kw


def _mm(v: Any) -> str:
    return " / ".join(f"{x * 1e3:.3f}" for x in v)


def _pm(m: np.ndarray, s: np.ndarray) -> str:
    return " / ".join(f"{a * 1e3:.3f} +- {b * 1e3:.3f}" for a, b in zip(m, s))


def _table(args: argparse.Namespace, results: list[dict[str, Any]], baseline: dict[str, Any] | None,
           seeds: list[int]) -> tuple[str, dict[str, Any]]:
    ok = [r for r in results if r["status"] == "done"]
    lines = [
        f"{args.algo.upper()} over training seeds {' '.join(map(str, args.seeds))}: RMSE in mm (per joint d1 / d2 / d3, "
        f"and the mean over the joints); paper trajectory and {len(seeds)} test random trajectories "
        f"(seeds {seeds[0]}..{seeds[-1]}, mean over them); model: {args.model_name}.",
        "",
        "| seed | run | paper: d1 / d2 / d3 | paper mean | random: d1 / d2 / d3 | random mean | ended early (paper, random) | train time |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if r["status"] == "done":
            lines.append(f"| {r['seed']} | {r['run_dir']}{' (' + r['note'] + ')' if r.get('note') else ''} | "
                         f"{_mm(r['paper_rmse'])} | {np.mean(r['paper_rmse']) * 1e3:.3f} | {_mm(r['random_rmse'])} | "
                         f"{np.mean(r['random_rmse']) * 1e3:.3f} | {r['paper_terminated'] or 0}, {r['random_terminated']} | "
                         f"{r['wall_time_s'] / 60:.1f} min |")
        else:
            why = r["status"].upper() + (f" (exit {r['returncode']})" if "returncode" in r else "")
            detail = f": {r['error']}" if r.get("error") else ""
            lines.append(f"| {r['seed']} | {why}{detail}; log {r['log']} | - | - | - | - | - | - |")
    summary: dict[str, Any] = {"seeds_done": [r["seed"] for r in ok],
                               "seeds_not_done": {str(r["seed"]): r["status"] for r in results if r["status"] != "done"}}
    if ok:
        P = np.array([r["paper_rmse"] for r in ok])
        R = np.array([r["random_rmse"] for r in ok])
        pm, rm = P.mean(axis=1), R.mean(axis=1)
        lines.append(f"| **mean +- std ({len(ok)} of {len(results)} seeds)** | | {_pm(P.mean(0), P.std(0))} | "
                     f"**{pm.mean() * 1e3:.3f} +- {pm.std() * 1e3:.3f}** | {_pm(R.mean(0), R.std(0))} | "
                     f"**{rm.mean() * 1e3:.3f} +- {rm.std() * 1e3:.3f}** | | "
                     f"{np.mean([r['wall_time_s'] for r in ok]) / 60:.1f} min |")
        summary.update(paper_rmse_mean=float(pm.mean()), paper_rmse_std=float(pm.std()),
                       random_rmse_mean=float(rm.mean()), random_rmse_std=float(rm.std()),
                       paper_rmse_per_joint_mean=P.mean(0).tolist(), paper_rmse_per_joint_std=P.std(0).tolist(),
                       random_rmse_per_joint_mean=R.mean(0).tolist(), random_rmse_per_joint_std=R.std(0).tolist())
        if baseline is not None:
            bp, br = float(np.mean(baseline["paper_rmse"])), float(np.mean(baseline["random_rmse"]))
            summary["paper_reduction_vs_baseline"] = 1 - float(pm.mean()) / bp
            summary["random_reduction_vs_baseline"] = 1 - float(rm.mean()) / br
    if baseline is not None:
        lines.append(f"| {baseline['name']} alone | - | {_mm(baseline['paper_rmse'])} | {np.mean(baseline['paper_rmse']) * 1e3:.3f} | "
                     f"{_mm(baseline['random_rmse'])} | {np.mean(baseline['random_rmse']) * 1e3:.3f} | | - |")
        if ok:
            lines += ["", f"Mean RMSE vs the {baseline['name']} baseline alone: paper "
                          f"{-100 * summary['paper_reduction_vs_baseline']:+.1f} %, random "
                          f"{-100 * summary['random_reduction_vs_baseline']:+.1f} %."]
    return "\n".join(lines), summary


# --------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    args, rest = build_parser().parse_known_args(argv)
    _check_train_args(args, rest)
    if args.env != ENV_ID:
        print(f"pdr-sweep: error: --env: the evaluation is of {ENV_ID}, got {args.env!r}", file=sys.stderr)
        return 2
    for flag, value in (("--workers", args.workers), ("--n-trajectories", args.n_trajectories)):
        if value is not None and value < 1:
            print(f"pdr-sweep: error: {flag} must be >= 1, got {value}", file=sys.stderr)
            return 2
    if len(set(args.seeds)) != len(args.seeds):
        print(f"pdr-sweep: error: --seeds has repeated seeds: {args.seeds}", file=sys.stderr)
        return 2
    try:
        return _sweep(args, rest)
    except PDRError as exc:
        print(f"pdr-sweep: error: {exc}", file=sys.stderr)
        return 2


def _sweep(args: argparse.Namespace, rest: list[str]) -> int:
    t0 = time.perf_counter()
    log_folder = Path(args.log_folder)
    out = Path(args.output_dir) if args.output_dir else log_folder / f"sweep_{args.algo}"
    out.mkdir(parents=True, exist_ok=True)
    base = log_folder / args.algo
    before = {p.resolve() for p in base.glob(f"{args.env}_*")} if base.is_dir() else set()
    workers = args.workers or max(1, min(len(args.seeds), os.cpu_count() or 1))
    runner = _Seeds(args, rest, out)
    print(f"pdr-sweep: {args.algo} seeds {args.seeds}, {workers} at a time; pdr-train {' '.join(rest)}", flush=True)

    interrupted = False

    def _terminate(signum: int, frame: Any) -> None:  # SIGTERM, SIGHUP: as Ctrl-C (the trainings save their models)
        raise KeyboardInterrupt

    in_main = threading.current_thread() is threading.main_thread()
    previous = {sig: signal.signal(sig, _terminate) for sig in (signal.SIGTERM, signal.SIGHUP)} if in_main else {}
    try:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures: dict[Future, int] = {pool.submit(runner.run, s): s for s in args.seeds}
            while True:
                try:
                    running = [f for f in futures if not f.done()]
                    if not running:
                        break
                    wait(running, timeout=0.5, return_when=FIRST_COMPLETED)
                except KeyboardInterrupt:
                    if not interrupted:
                        print("\npdr-sweep: interrupted: stopping the running trainings (they save their models)",
                              file=sys.stderr, flush=True)
                    interrupted = True
                    runner.interrupt()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    results: dict[int, dict[str, Any]] = {}
    for f, s in futures.items():
        try:
            results[s] = f.result()
        except Exception as exc:  # noqa: BLE001 - could not even start (e.g. log folder not writable)
            results[s] = {"seed": s, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
                          "log": str(out / f"seed_{s}.log")}
    ordered = [results[s] for s in args.seeds]
    _find_run_dirs(ordered, log_folder, args.algo, args.env, before)

    seeds = test_seeds(args.n_trajectories)
    kw_task = None
    for r in ordered:
        if r["status"] != "done":
            continue
        if not r.get("run_dir"):
            r.update(status="failed", error="no run folder found for this seed")
            continue
        try:
            kw = _evaluate(r, args.model_name, args.env, seeds)
            kw_task = kw if kw_task is None else kw_task
        except (PDRError, ValueError, OSError) as exc:
            r.update(status="failed", error=f"evaluation: {exc}")
    baseline = None
    if kw_task is not None and kw_task.get("baseline", "fuzzy") is not None:
        name = kw_task.get("baseline", "fuzzy")
        name = name if isinstance(name, str) else type(name).__name__
        b_paper = run_episodes(kw_task, None, None, name, record=False)
        b_rand = run_episodes(kw_task, None, seeds, name, record=False)
        baseline = {"name": name, "paper_rmse": b_paper.rmse[0].tolist(), "random_rmse": b_rand.rmse.mean(axis=0).tolist()}

    table, summary = _table(args, ordered, baseline, seeds)
    data = {"algo": args.algo, "env": args.env, "seeds": args.seeds, "pdr_train_args": rest,
            "log_folder": str(log_folder), "model_name": args.model_name, "n_trajectories": args.n_trajectories,
            "test_seeds": [seeds[0], seeds[-1]], "summary": summary, "baseline": baseline, "runs": ordered,
            "interrupted": interrupted, "wall_time_s": round(time.perf_counter() - t0, 1)}
    print(table)
    (out / "sweep.md").write_text(table + "\n")
    (out / "sweep.json").write_text(json.dumps(data, indent=2))
    print(f"pdr-sweep: wrote {out / 'sweep.md'} and {out / 'sweep.json'}")
    if interrupted:
        return 130
    failed = [r["seed"] for r in ordered if r["status"] != "done"]
    if failed:
        print(f"pdr-sweep: seeds {failed} did not finish: see the table and their logs", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
