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

``--timestamped`` (v19, ``configs/agents/ppo_robust_v19_timestamped.yaml``): the same rule in v18's env with the
measurement's timestamp, the baseline's ``reference_delay: measured`` (its feedback compares the measurement with the
reference as old) and the observed age ``meas_age`` (``obs_measurement_age``), plus one clause: soft also when the
measurement is at least ``AGE_SOFT`` old (1308 s here for the two models; computed torque not rerun)::

    python docs/robustness/delay_supervisor/supervisor.py docs/robustness/delay_supervisor/validation_timestamped --timestamped
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import pdr_gym.agents.robustness as rb
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import MEASUREMENT_AGE_SCALE, obs_names

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "configs/agents/ppo_robust_v17_bandwidth_observed.yaml"
#: --timestamped: the v19 env (v18's with the measurement's timestamp: reference_delay "measured", obs_measurement_age)
CONFIG_TIMESTAMPED = ROOT / "configs/agents/ppo_robust_v19_timestamped.yaml"
#: --timestamped: soft from this measurement age on (s). Told its delay, computed torque at the stiff gains holds
#: 4-12 ms on the 10 validation trajectories but not the paper's at 12 ms, and is unstable from 16 ms; the default
#: gains hold 0-28 ms (docs/robustness/delay_compensation/ceiling.json): soft from between 8 and 12 ms.
AGE_SOFT = 0.010
WINDOW = 12  # agent steps (60 ms) in which the fall and the commands' arrival are looked for
FALL = 0.025  # m/s per agent step
FREE = 0.8  # the second step's fall over the first's
JERK = 0.02  # m/s per agent step, per agent step


def agent_env(config: Path = CONFIG) -> dict[str, Any]:
    env = dict(yaml.safe_load(config.read_text())["PDR-Track-v1"]["env_kwargs"])
    for key in list(env):
        if key in rb.SUITE_KEYS or key in rb.PERTURBATION_KEYS:
            env.pop(key)
    env["obs_measured"] = True
    return env


class Supervisor:
    """The rule above as a batched policy ``obs (N, dim) -> action (N, 3)``; its state per robot restarts with
    each episode (the observation's ``phase`` going back)."""

    def __init__(self, names: tuple[str, ...], switch: bool = True, age_soft: float | None = None) -> None:
        self.iv = [names.index(f"d_dot{j}") for j in (1, 2, 3)]
        self.ir = [names.index(f"d_ref_dot{j}") for j in (1, 2, 3)]
        self.ip = names.index("phase")
        self.switch = switch
        # --timestamped: also soft when the measurement is at least age_soft s old (observed meas_age, in 10 ms)
        self.age_soft = age_soft
        self.ia = names.index("meas_age") if age_soft is not None else -1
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
        soft = self.soft
        if self.age_soft is not None:
            soft = soft | (obs[:, self.ia].astype(np.float64) * MEASUREMENT_AGE_SCALE >= self.age_soft - 1e-9)
        a = np.where(soft, -1.0, 0.0) if self.switch else np.zeros(n)
        return np.repeat(a[:, None], 3, axis=1)


def main(out: str, timestamped: bool = False) -> int:
    env = agent_env(CONFIG_TIMESTAMPED if timestamped else CONFIG)
    names = obs_names(EnvConfig.from_kwargs(**env))

    def entry(path: str, _env: Any, _algo: Any, _observes: str = "measured") -> rb.Entry:
        params = f"w{WINDOW}-f{FALL}-r{FREE}-j{JERK}"
        if path == "supervisor" and timestamped:
            return rb.Entry("delay_supervisor/fall_switch_timestamped", {**env, **_env},
                            Supervisor(names, age_soft=AGE_SOFT), f"supervisor:{params}-age{AGE_SOFT}")
        if path == "supervisor":
            return rb.Entry("delay_supervisor/fall_switch", {**env, **_env}, Supervisor(names), f"supervisor:{params}")
        if path == "stiff":
            name = "delay_supervisor/stiff_timestamped" if timestamped else "delay_supervisor/stiff"
            return rb.Entry(name, {**env, **_env}, Supervisor(names, switch=False),
                            "supervisor:stiff-timestamped" if timestamped else "supervisor:stiff")
        raise SystemExit(f"unknown model {path!r}")

    rb.model_entry = entry
    # (--timestamped: computed torque's validation row is the plain run's, ../delay_supervisor/validation)
    return rb.main(["--split", "validation", "--n-trajectories", "10", "--controllers",
                    *([] if timestamped else ["computed_torque"]), "--model", "supervisor", "stiff", "-o", out,
                    "--no-plots"])


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--timestamped"]
    raise SystemExit(main(args[0] if args else "docs/robustness/delay_supervisor/validation",
                          timestamped="--timestamped" in sys.argv[1:]))
