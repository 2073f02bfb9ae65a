"""A student that estimates what its teacher was told: rapid motor adaptation (RMA) for residual agents.

A *teacher* is a residual policy trained with the privileged observation block ``obs_perturbation`` (this
episode's lag, delays, push force, ..., which no servo can observe; :data:`pdr_gym.envs.core.PERTURBATION_NAMES`).
A *student* runs the teacher unchanged, with that block replaced by an estimate: a small network (the adaptation
module, :class:`PerturbationEstimator`) reads the student's own observation, which is the teacher's without the
block and with a longer history (``obs_history``), and regresses the block. This is phase 2 of RMA (Kumar, Fu,
Pathak, Malik, "RMA: Rapid Motor Adaptation for Legged Robots", RSS 2021), with the privileged values themselves as
the extrinsics (no learned encoder). The estimator is trained by :mod:`pdr_gym.agents.adapt` (``pdr-adapt``) on
the student's own rollouts (DAgger-style), never on test trajectories.

A student lives beside its teacher: the folder of the teacher's ``model.zip`` (with its ``vecnormalize.pkl``
and ``config.yml``) holds ``student.json`` (:data:`STUDENT_FILE`: the student's env options, the estimator's
input statistics and layout) and ``estimator.pt`` (:data:`ESTIMATOR_FILE`: its weights).
:func:`pdr_gym.pretrained.load_model` returns a :class:`StudentPolicy` for such a folder, so ``pdr-robustness
--model <folder>/model.zip`` and :func:`pdr_gym.pretrained.load` evaluate the deployable student, not the oracle.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from numpy.typing import NDArray

from pdr_gym.config import to_yaml_safe
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import obs_names
from pdr_gym.errors import ConfigError
from pdr_gym.pretrained import ESTIMATOR_FILE, STUDENT_FILE, ResidualPolicy

__all__ = ["PerturbationEstimator", "StudentPolicy", "student_env_kwargs", "teacher_layout", "STUDENT_FILE",
           "ESTIMATOR_FILE", "load_student", "save_student"]

def student_env_kwargs(teacher_kwargs: Mapping[str, Any], history: int) -> dict[str, Any]:
    """The student's env options: the teacher's without the privileged block, with ``history`` observations of
    memory (at least the teacher's, so that every entry the teacher reads is in the student's observation)."""
    kw = dict(teacher_kwargs)
    if not kw.get("obs_perturbation"):
        raise ConfigError("the teacher was not trained with obs_perturbation: there is nothing for a student to estimate")
    if history < int(kw.get("obs_history", 0)):
        raise ConfigError(f"the student's history ({history}) must be at least the teacher's obs_history "
                          f"({kw.get('obs_history', 0)})")
    kw["obs_perturbation"] = False
    kw["obs_history"] = int(history)
    return kw


def teacher_layout(teacher_kwargs: Mapping[str, Any], student_kwargs: Mapping[str, Any]) -> tuple[NDArray[np.int64], NDArray[np.int64], tuple[str, ...]]:
    """Where the teacher's observation comes from: ``(from_student, block_cols, block_names)``.

    ``from_student[j]`` is the student column of teacher entry ``j`` (-1 for an entry of the privileged block);
    ``block_cols`` are the teacher columns of the block, in order, named ``block_names``.
    """
    t_names = obs_names(EnvConfig.from_kwargs(**teacher_kwargs))
    s_index = {name: i for i, name in enumerate(obs_names(EnvConfig.from_kwargs(**student_kwargs)))}
    src = np.full(len(t_names), -1, dtype=np.int64)
    block = []
    for j, name in enumerate(t_names):
        if name.startswith("p_"):
            block.append(j)
        elif name in s_index:
            src[j] = s_index[name]
        else:
            raise ConfigError(f"the teacher's observation entry {name!r} is not in the student's observation")
    cols = np.asarray(block, dtype=np.int64)
    return src, cols, tuple(t_names[j] for j in cols)


class PerturbationEstimator(th.nn.Module):
    """The adaptation module: the student's observation (standardised by fixed statistics) -> the privileged block.

    An MLP with ELU activations; the inputs' mean and standard deviation are buffers (saved with the weights).
    """

    mean: th.Tensor
    std: th.Tensor

    def __init__(self, n_in: int, n_out: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.n_in, self.n_out = int(n_in), int(n_out)
        layers: list[th.nn.Module] = []
        last = n_in
        for h in hidden:
            layers += [th.nn.Linear(last, h), th.nn.ELU()]
            last = h
        layers.append(th.nn.Linear(last, n_out))
        self.net = th.nn.Sequential(*layers)
        self.register_buffer("mean", th.zeros(n_in))
        self.register_buffer("std", th.ones(n_in))
        self.hidden = tuple(int(h) for h in hidden)

    def set_input_statistics(self, x: NDArray[np.floating]) -> None:
        """Standardise inputs by the mean and std of the sample ``x`` (M, n_in) from now on."""
        self.mean.copy_(th.as_tensor(np.mean(x, axis=0), dtype=th.float32))
        self.std.copy_(th.as_tensor(np.std(x, axis=0) + 1e-6, dtype=th.float32))

    def forward(self, x: th.Tensor) -> th.Tensor:
        out: th.Tensor = self.net((x - self.mean) / self.std)
        return out

    @th.no_grad()
    def estimate(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:
        """The block's estimate for a batch of student observations (M, n_in) -> (M, n_out)."""
        return self(th.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()


class StudentPolicy(ResidualPolicy):
    """The teacher with its privileged block estimated from the student's observation (batched or single).

    Attributes:
        teacher: the policy trained with ``obs_perturbation`` (a :class:`pdr_gym.pretrained.ResidualPolicy`).
        estimator: the adaptation module.
        env_kwargs: the student's env options (:func:`student_env_kwargs`): what to run it in.
        block_names: the estimated entries (``p_*``).
    """

    def __init__(self, teacher: ResidualPolicy, estimator: PerturbationEstimator, env_kwargs: dict[str, Any]) -> None:
        super().__init__(teacher.model, env_kwargs, teacher.obs_rms, teacher.clip_obs, teacher.epsilon)
        self.teacher = teacher
        self.estimator = estimator.eval()
        self.env_kwargs = env_kwargs
        self._src, self._cols, self.block_names = teacher_layout(teacher.env_kwargs, env_kwargs)
        self._from = np.flatnonzero(self._src >= 0)

    def teacher_obs(self, obs: NDArray[np.floating], block: NDArray[np.floating]) -> NDArray[np.float32]:
        """The teacher's observation from the student's (M, n_student) and a block (M, len(block_names))."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        out = np.empty((obs.shape[0], self._src.shape[0]), dtype=np.float32)
        out[:, self._from] = obs[:, self._src[self._from]]
        out[:, self._cols] = block
        return out

    def __call__(self, obs: NDArray[np.floating]) -> NDArray[np.float32]:  # type: ignore[override]
        single = np.ndim(obs) == 1
        o = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        act = self.teacher(self.teacher_obs(o, self.estimator.estimate(o)))
        return act[0] if single else act


def save_student(folder: str | Path, estimator: PerturbationEstimator, env_kwargs: Mapping[str, Any],
                 info: Mapping[str, Any] | None = None) -> None:
    """Write ``student.json`` and ``estimator.pt`` into the teacher's ``folder``."""
    folder = Path(folder)
    th.save(estimator.state_dict(), folder / ESTIMATOR_FILE)
    desc = {"env_kwargs": to_yaml_safe(dict(env_kwargs)), "n_in": estimator.n_in,
            "n_out": estimator.n_out, "hidden": list(estimator.hidden), **dict(info or {})}
    (folder / STUDENT_FILE).write_text(json.dumps(desc, indent=1) + "\n")


def load_student(folder: str | Path, teacher: ResidualPolicy) -> StudentPolicy:
    """The student described in ``folder`` (``student.json``, ``estimator.pt``) around ``teacher``."""
    folder = Path(folder)
    try:
        desc = json.loads((folder / STUDENT_FILE).read_text())
        est = PerturbationEstimator(int(desc["n_in"]), int(desc["n_out"]), tuple(desc["hidden"]))
        est.load_state_dict(th.load(folder / ESTIMATOR_FILE, map_location="cpu", weights_only=True))
    except Exception as exc:  # a missing, truncated or foreign file: say which folder, not torch's traceback
        raise ConfigError(f"student in {str(folder)!r} could not be loaded: {exc}") from None
    return StudentPolicy(teacher, est, dict(desc["env_kwargs"]))
