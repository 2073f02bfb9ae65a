"""Training callbacks of ``pdr-train``: evaluation on the validation trajectories.

:class:`ValidationCallback` replaces SB3's ``EvalCallback`` for ``PDR-Track-v0``.
Every ``eval_freq`` timesteps, at the start and at the end of every run, it runs
the deterministic policy once on each of the fixed **validation** trajectories
(:func:`pdr_gym.envs.core.validation_seeds`; never the test set, which only
reports), all robots in one batched core through
:func:`pdr_gym.agents.evaluation.run_episodes`, the very code that ``pdr-eval``,
``pdr-results`` and ``pdr-sweep`` report with. It records

* the mean validation RMSE (m, over every plant step, the joints and the
  trajectories), the episode returns and the terminations;
* the timesteps and the wall-clock seconds of training so far (evaluations
  excluded), for time-to-target;

keeps ``best_model.zip`` (and ``best_model_vecnormalize.pkl``) at the fewest
terminations, then the lowest validation RMSE (a terminating policy is never
preferred to one that terminates less; under randomised perturbations some draws
may defeat every policy), and writes ``evaluations.npz``
(SB3's keys ``timesteps``, ``results``, ``ep_lengths``, plus ``rmse``,
``walltime``, ``terminated``). A resumed run appends to its evaluations.
Because the last evaluation is taken when training ends, every run with
evaluation enabled has a ``best_model.zip``, however short.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.agents.stop_signals import held_signals
from pdr_gym.pretrained import ResidualPolicy, companion_paths

__all__ = ["ValidationCallback", "EVAL_FILE", "load_evaluations"]

#: The evaluation history of a run (inside the run folder).
EVAL_FILE = "evaluations.npz"

_KEYS = ("timesteps", "results", "ep_lengths", "rmse", "walltime", "terminated")


def load_evaluations(run_dir: str | Path) -> dict[str, np.ndarray] | None:
    """The evaluation history of a ``pdr-train`` run, or ``None`` if it has none.

    Keys: ``timesteps`` (E,), ``results`` (E, n) episode returns, ``ep_lengths`` (E, n),
    ``rmse`` (E, n) per-trajectory RMSE in m (mean over the joints), ``walltime`` (E,)
    training seconds so far, ``terminated`` (E,) terminations per evaluation.
    Files written before RMSE was recorded have only SB3's keys.
    """
    f = Path(run_dir) / EVAL_FILE
    if not f.is_file():
        return None
    with np.load(f) as z:
        return {k: z[k] for k in z.files}


class ValidationCallback(BaseCallback):
    """Evaluate on the validation trajectories, keep the best model, log the curve.

    Args:
        env_kwargs: the training task's ``PDR-Track-v0`` options (the trajectory is
            replaced by each validation seed).
        seeds: the validation trajectory seeds (one episode each).
        eval_freq: evaluate every this many timesteps (all robots together).
        run_dir: where ``best_model.zip`` and ``evaluations.npz`` go.
        eval_seed: seed of the evaluation robots' own randomness (noise, pushes).
        resume: append to the run's existing ``evaluations.npz``.
    """

    def __init__(self, env_kwargs: Mapping[str, Any], seeds: Sequence[int], eval_freq: int, run_dir: Path,
                 eval_seed: int = 0, resume: bool = False, verbose: int = 1) -> None:
        super().__init__(verbose)
        self.env_kwargs = dict(env_kwargs)
        self.seeds = list(seeds)
        self.eval_freq = int(eval_freq)
        self.run_dir = Path(run_dir)
        self.eval_seed = int(eval_seed)
        self.history: dict[str, list[Any]] = {k: [] for k in _KEYS}
        self.best_rmse = np.inf
        self.best_terminated = np.inf  # terminations of the best evaluation: first key of the choice
        self._last_eval = -1
        self._train_time = 0.0
        self._t_mark = 0.0
        if resume:
            old = load_evaluations(self.run_dir)
            if old is not None and "rmse" in old:
                for k in _KEYS:
                    self.history[k] = list(old[k])
                if len(old["terminated"]):
                    keys = sorted(zip(old["terminated"].tolist(), old["rmse"].mean(axis=1).tolist()))
                    self.best_terminated, self.best_rmse = float(keys[0][0]), float(keys[0][1])
                self._train_time = float(old["walltime"][-1]) if len(old["walltime"]) else 0.0

    # ------------------------------------------------------------------ SB3 hooks
    def _on_training_start(self) -> None:
        self._t_mark = time.perf_counter()
        self._next_eval = self.num_timesteps + self.eval_freq
        if not self.history["timesteps"] or self.history["timesteps"][-1] != self.num_timesteps:
            self.evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next_eval:
            self._next_eval += self.eval_freq * max(1, (self.num_timesteps - self._next_eval) // self.eval_freq + 1)
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if self._last_eval != self.num_timesteps:
            self.evaluate()

    # ------------------------------------------------------------------ evaluation
    def policy(self) -> ResidualPolicy:
        """The current deterministic policy with the current observation normalisation."""
        vn = self.model.get_vec_normalize_env()
        if vn is None or not vn.norm_obs:
            return ResidualPolicy(self.model, self.env_kwargs)
        return ResidualPolicy(self.model, self.env_kwargs, vn.obs_rms.copy(), vn.clip_obs, vn.epsilon)

    def evaluate(self) -> float:
        """Run the validation episodes now; returns the mean validation RMSE (m)."""
        now = time.perf_counter()
        self._train_time += now - self._t_mark
        batch = run_episodes(self.env_kwargs, self.policy(), self.seeds, "validation", record=False, seed=self.eval_seed)
        rmse = batch.rmse.mean(axis=1)
        n_term = sum(1 for r in batch.termination if r)
        h = self.history
        h["timesteps"].append(self.num_timesteps)
        h["results"].append(batch.returns)
        h["ep_lengths"].append(batch.steps)
        h["rmse"].append(rmse)
        h["walltime"].append(self._train_time)
        h["terminated"].append(n_term)
        self._last_eval = self.num_timesteps
        mean_rmse = float(rmse.mean())
        self.logger.record("eval/mean_reward", float(batch.returns.mean()))
        self.logger.record("eval/rmse_mm", 1e3 * mean_rmse)
        self.logger.record("eval/terminated", n_term)
        with held_signals():  # the files of an evaluation are written whole, and all of them, before a stop
            if (n_term, mean_rmse) < (self.best_terminated, self.best_rmse):
                self.best_terminated, self.best_rmse = n_term, mean_rmse
                self._save_best()
                if self.verbose >= 1:
                    print(f"Eval num_timesteps={self.num_timesteps}: validation RMSE {1e3 * mean_rmse:.4f} mm"
                          f"{f', {n_term} terminated' if n_term else ''}, new best")
            elif self.verbose >= 1:
                print(f"Eval num_timesteps={self.num_timesteps}: validation RMSE {1e3 * mean_rmse:.4f} mm"
                      f"{f', {n_term} terminated' if n_term else ''} (best {1e3 * self.best_rmse:.4f} mm)")
            self.logger.record("eval/best_rmse_mm", 1e3 * self.best_rmse)
            self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
            self.logger.dump(self.num_timesteps)  # as SB3's EvalCallback: every evaluation is a row of progress.csv
            if not (self.run_dir / "best_model.zip").is_file():  # e.g. every evaluation so far terminated
                self._save_best()
            np.savez(self.run_dir / EVAL_FILE, **{k: np.asarray(v) for k, v in h.items()})
        self._t_mark = time.perf_counter()
        return mean_rmse

    def _save_best(self) -> None:
        self.model.save(str(self.run_dir / "best_model.zip"))
        vn = self.model.get_vec_normalize_env()
        if vn is not None:
            vn.save(str(companion_paths(self.run_dir / "best_model.zip")[0]))
