"""A hand-written delay supervisor on the bandwidth action (#15, validation only; no learning).

What it asks: if a law could tell a command delay from the start-up fall of the ``"unloaded"`` start (the servo's
first commands arrive ``D`` late, so the platform falls freely for ``D``), and then ran computed torque's default
gains (s = 1/2 of the stiff base) instead of the stiff ones, what would it score on the validation grid?

The env is the v17 agents' (``configs/agents/ppo_robust_v17_bandwidth_observed.yaml``: computed torque at
kp 3600, kd 120, the action scaling the bandwidth by ``2 ** a``, the low-pass of 50 ms, starting at s = 1/2), the
perturbations of training dropped as ``pdr-robustness --model`` drops them. The rule, per robot, from the
observation alone (measured velocity ``d_dot`` minus the reference's ``d_ref_dot``, mean over the three joints,
m/s), over the first ``WINDOW`` agent steps (5 ms each):

* a fall: the velocity error's change in the first two steps both below ``-FALL`` (m/s per step; free fall is
  about -0.045), the second at least ``FREE`` times the first (free fall keeps its rate; an actuator lag's
  fall slows from the start);
* then the delayed commands arriving: a rise of the velocity error's step-to-step change by more than ``JERK``
  between two consecutive steps before ``WINDOW`` steps.

Both seen: soft (a = -1, s = 1/2: computed torque's default gains) for the rest of the episode; otherwise
stiff (a = 0). Run (823 s here for the three controllers, cached in the output folder)::

    python docs/robustness/delay_supervisor/supervisor.py docs/robustness/delay_supervisor/validation

It calls ``pdr-robustness --split validation --n-trajectories 10 --controllers computed_torque`` with the
supervisor as its one model (``--model supervisor``, patched in here) and the stiff zero policy beside it
(``--model stiff``: a = 0 always) so that what the switch adds shows.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import pdr_gym.agents.robustness as rb
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import obs_names

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "configs/agents/ppo_robust_v17_bandwidth_observed.yaml"
WINDOW = 12  # agent steps (60 ms) in which the fall and the commands' arrival are looked for
FALL = 0.025  # m/s per agent step
FREE = 0.8  # the second step's fall over the first's
JERK = 0.02  # m/s per agent step, per agent step


def agent_env() -> dict[str, Any]:
    env = dict(yaml.safe_load(CONFIG.read_text())["PDR-Track-v1"]["env_kwargs"])
    for key in list(env):
        if key in rb.SUITE_KEYS or key in rb.PERTURBATION_KEYS:
            env.pop(key)
    env["obs_measured"] = True
    return env


class Supervisor:
    """The rule above as a batched policy ``obs (N, dim) -> action (N, 3)``; its state per robot restarts with
    each episode (the observation's ``phase`` going back)."""

    def __init__(self, names: tuple[str, ...], switch: bool = True) -> None:
        self.iv = [names.index(f"d_dot{j}") for j in (1, 2, 3)]
        self.ir = [names.index(f"d_ref_dot{j}") for j in (1, 2, 3)]
        self.ip = names.index("phase")
        self.switch = switch
        self.n = -1

    def _restart(self, n: int) -> None:
        self.n, self.k = n, np.zeros(n, dtype=np.int64)
        self.ev = np.zeros((n, WINDOW + 1))  # the velocity error at each of the first steps
        self.soft = np.zeros(n, dtype=bool)
        self.phase = np.full(n, np.inf)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        n = obs.shape[0]
        if n != self.n:
            self._restart(n)
        ph = obs[:, self.ip].astype(np.float64)
        new = ph < self.phase
        self.k[new], self.soft[new], self.ev[new] = 0, False, 0.0
        self.phase = ph
        ev = (obs[:, self.iv].astype(np.float64) - obs[:, self.ir].astype(np.float64)).mean(axis=1)
        look = self.k <= WINDOW
        self.ev[look, self.k[look]] = ev[look]
        for i in np.flatnonzero(look & (self.k >= 3) & ~self.soft):
            dv = np.diff(self.ev[i, : self.k[i] + 1])
            fall = dv[0] < -FALL and dv[1] < -FALL and dv[1] <= FREE * dv[0]
            if fall and np.max(np.diff(dv)) > JERK:
                self.soft[i] = True
        self.k += 1
        a = np.where(self.soft, -1.0, 0.0) if self.switch else np.zeros(n)
        return np.repeat(a[:, None], 3, axis=1)


def main(out: str) -> int:
    env = agent_env()
    names = obs_names(EnvConfig.from_kwargs(**env))

    def entry(path: str, _env: Any, _algo: Any, _observes: str = "measured") -> rb.Entry:
        params = f"w{WINDOW}-f{FALL}-r{FREE}-j{JERK}"
        if path == "supervisor":
            return rb.Entry("delay_supervisor/fall_switch", {**env, **_env}, Supervisor(names), f"supervisor:{params}")
        if path == "stiff":
            return rb.Entry("delay_supervisor/stiff", {**env, **_env}, Supervisor(names, switch=False), "supervisor:stiff")
        raise SystemExit(f"unknown model {path!r}")

    rb.model_entry = entry
    return rb.main(["--split", "validation", "--n-trajectories", "10", "--controllers", "computed_torque",
                    "--model", "supervisor", "stiff", "-o", out, "--no-plots"])


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "docs/robustness/delay_supervisor/validation"))
