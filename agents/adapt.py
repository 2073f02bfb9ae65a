"""``pdr-adapt``: train the student of a teacher trained with the privileged block (RMA phase 2).

A teacher is a residual policy trained with ``obs_perturbation`` (it is told this episode's lag, delays, push
force, ...; :mod:`pdr_gym.adaptation`). Its student runs the teacher with that block estimated from the student's
own observation (the teacher's without the block, with ``--history`` observations of memory). This tool fits the
estimator by regression on the student's rollouts in the teacher's training conditions (its randomisation, random
training trajectories), DAgger-style: the first iteration acts with the true block, every later one with the
estimate, and the data of all iterations are kept. It never sees validation or test trajectories; choose between
students with ``pdr-robustness --split validation``.

Usage::

    pdr-adapt --teacher logs/robust_v10/run/best_model.zip -o students/v10 --history 20
    pdr-robustness --split validation --model students/v10/model.zip -o val/v10

The output folder holds a copy of the teacher (``model.zip``, ``vecnormalize.pkl``, ``config.yml``) and the
student (``student.json``, ``estimator.pt``): :func:`pdr_gym.pretrained.load_model` on its ``model.zip`` gives the
student, the policy a servo can run.
"""

from __future__ import annotations

import argparse
import shutil
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pdr_gym.agents.cli import ReturningParser, add_no_progress, add_output, add_seed, run_cli
from pdr_gym.errors import ConfigError, PDRError

__all__ = ["main", "build_parser", "collect", "fit", "train_student"]

PROG = "pdr-adapt"


def build_parser() -> argparse.ArgumentParser:
    p = ReturningParser(prog=PROG, description=__doc__.split("\n\n")[0] if __doc__ else None,
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--teacher", required=True, help="the teacher's model .zip (trained with obs_perturbation)")
    add_output(p, None, "folder for the student (a copy of the teacher and the estimator)", "required")
    p.add_argument("--history", type=int, default=20, help="the student's obs_history (agent steps of memory)")
    p.add_argument("--n-envs", type=int, default=64, help="robots per rollout")
    p.add_argument("--iterations", type=int, default=8, help="DAgger iterations (the first acts with the true block)")
    p.add_argument("--steps", type=int, default=1000, help="agent steps per iteration and robot")
    p.add_argument("--stride", type=int, default=4, help="keep every stride-th step's sample")
    p.add_argument("--epochs", type=int, default=3, help="passes over all data so far after each iteration")
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256], help="the estimator's hidden layers")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    add_seed(p, "seed of the rollouts and the estimator's initialisation")
    add_no_progress(p)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (a PDRError: ``pdr-adapt: error: ...``, 2)."""
    return run_cli(_main, argv, PROG)


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.output_dir is None:
        raise PDRError("-o/--output-dir is required")
    for name in ("history", "n_envs", "iterations", "steps", "stride", "epochs"):
        if getattr(args, name) < 1:
            raise PDRError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    report = train_student(args.teacher, args.output_dir, history=args.history, n_envs=args.n_envs,
                           iterations=args.iterations, steps=args.steps, stride=args.stride, epochs=args.epochs,
                           hidden=tuple(args.hidden), lr=args.lr, seed=args.seed, progress=not args.no_progress)
    print(f"{PROG}: student written to {args.output_dir} in {report['seconds']:.0f} s; held-out estimation error "
          "(mean |estimate - value| in the block's units, and R^2):")
    for name, mae, r2 in zip(report["block_names"], report["mae"], report["r2"]):
        print(f"  {name:24s} {mae:8.3f}  R^2 {r2:6.3f}")
    return 0


def collect(env: Any, act: Any, steps: int, stride: int, n_student: int, seed: int,
            bar: Any = None) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Roll ``env`` (a vector env whose observation is the student's plus the true block) for ``steps`` steps with
    ``act(obs) -> actions``; returns the student parts and the true blocks of every ``stride``-th observation."""
    obs, _ = env.reset(seed=seed)
    xs, ys = [], []
    for k in range(steps):
        if k % stride == 0:
            xs.append(obs[:, :n_student].copy())
            ys.append(obs[:, n_student:].copy())
        obs, _, _, _, _ = env.step(act(obs))
        if bar is not None:
            bar.update(1)
    return np.concatenate(xs), np.concatenate(ys)


def fit(estimator: Any, x: NDArray[np.float32], y: NDArray[np.float32], epochs: int, lr: float,
        rng: np.random.Generator, optimizer: Any = None, batch: int = 512) -> Any:
    """``epochs`` passes of mean-squared-error regression of ``y`` on ``x``; returns the optimiser (to go on)."""
    import torch as th

    opt = optimizer or th.optim.Adam(estimator.parameters(), lr=lr)
    xt, yt = th.as_tensor(x), th.as_tensor(y)
    estimator.train()
    for _ in range(epochs):
        perm = th.as_tensor(rng.permutation(len(xt)))
        for b in range(0, len(perm), batch):
            j = perm[b:b + batch]
            loss = ((estimator(xt[j]) - yt[j]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    estimator.eval()
    return opt


def train_student(teacher_path: str | Path, out: str | Path, *, history: int = 20, n_envs: int = 64,
                  iterations: int = 8, steps: int = 1000, stride: int = 4, epochs: int = 3,
                  hidden: tuple[int, ...] = (256, 256), lr: float = 1e-3, seed: int = 0,
                  progress: bool = True) -> dict[str, Any]:
    """Fit the student of the teacher at ``teacher_path`` and write it (with a copy of the teacher) into ``out``."""
    import gymnasium as gym
    import torch as th

    from pdr_gym.adaptation import PerturbationEstimator, StudentPolicy, save_student, student_env_kwargs
    from pdr_gym.envs import ENV_ID
    from pdr_gym.pretrained import STUDENT_FILE, companion_paths, load_model

    t0 = time.perf_counter()
    teacher_path = Path(teacher_path)
    if (teacher_path.parent / STUDENT_FILE).is_file():
        raise ConfigError(f"{str(teacher_path)!r} is already a student's folder: give the teacher's own model")
    teacher = load_model(teacher_path)
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    s_kw = student_env_kwargs(teacher.env_kwargs, history)
    data_kw = {**s_kw, "obs_perturbation": teacher.env_kwargs["obs_perturbation"], "trajectory": "random"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # gym.make_vec's note that v0 is not the newest
        env = gym.make_vec(ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **data_kw)
    n_student = len(_names(s_kw))  # the data env's observation: the student's, then the true block
    n_block = int(env.single_observation_space.shape[0]) - n_student
    estimator = PerturbationEstimator(n_student, n_block, hidden)
    student = StudentPolicy(teacher, estimator, s_kw)

    def act_true(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        return teacher(student.teacher_obs(obs[:, :n_student], obs[:, n_student:]))

    def act_student(obs: NDArray[np.float32]) -> NDArray[np.float32]:
        return student(obs[:, :n_student])

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=(iterations + 1) * steps, desc=f"{PROG} rollouts", unit="step")
    xs: list[NDArray[np.float32]] = []
    ys: list[NDArray[np.float32]] = []
    opt = None
    for it in range(iterations):
        x, y = collect(env, act_true if it == 0 else act_student, steps, stride, n_student, seed + 1000 * it, bar)
        if it == 0:
            estimator.set_input_statistics(x)
        xs.append(x)
        ys.append(y)
        opt = fit(estimator, np.concatenate(xs), np.concatenate(ys), epochs, lr, rng, opt)
    # held out: fresh robots and trajectories (the training generator, another seed), the student acting
    xv, yv = collect(env, act_student, steps, stride, n_student, seed + 10**6, bar)
    if bar is not None:
        bar.close()
    env.close()
    pred = estimator.estimate(xv)
    mae = np.abs(pred - yv).mean(axis=0)
    var = yv.var(axis=0)
    r2 = np.where(var > 0, 1.0 - ((pred - yv) ** 2).mean(axis=0) / np.where(var > 0, var, 1.0), np.nan)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(teacher_path, out / "model.zip")
    stats = companion_paths(teacher_path)[0]
    if stats.is_file():
        shutil.copyfile(stats, out / "vecnormalize.pkl")
    for c in (teacher_path.parent / "config.yml", teacher_path.parent.parent / "config.yml"):
        if c.is_file():
            shutil.copyfile(c, out / "config.yml")
            break
    report = {"teacher": str(teacher_path), "block_names": list(student.block_names), "mae": mae.tolist(),
              "r2": [float(v) for v in r2], "samples": int(sum(len(x) for x in xs)), "history": history,
              "n_envs": n_envs, "iterations": iterations, "steps": steps, "stride": stride, "epochs": epochs,
              "lr": lr, "seed": seed, "seconds": time.perf_counter() - t0}
    save_student(out, estimator, s_kw, {"training": report})
    return report


def _names(kw: dict[str, Any]) -> tuple[str, ...]:
    from pdr_gym.envs.config import EnvConfig
    from pdr_gym.envs.core import obs_names

    return obs_names(EnvConfig.from_kwargs(**kw))


if __name__ == "__main__":
    raise SystemExit(main())
