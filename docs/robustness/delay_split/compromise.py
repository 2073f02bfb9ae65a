"""The constructive side of the delay ceiling (issue #15 diagnostic): computed torque told the total delay ``D`` but not
whether it is in the commands or in the measurements, tracking the compromise the ceiling points to.

    python docs/robustness/delay_split/compromise.py docs/robustness/delay_split/compromise.json [--delays-ms 8 16 24]

A command and a measurement delay of the same length look the same to a controller (``pdr_gym.agents.delay_split``):
the two true errors are ``r(t) - y(t)`` and ``r(t - D) - y(t)`` for the one measured ``y``. The law that halves the
larger makes ``y`` follow ``r(t - D/2)``: its feedback compares the measurement with the reference ``D/2`` earlier,
and its feedforward is the reference acceleration ``D/2`` ahead (a plant acting at once then runs ``D/2`` ahead of the
reference and is measured ``D/2`` behind it; a plant acting ``D`` late runs ``D/2`` behind it). Both grid points then
see about ``v_ref D / 2``. The law is a user ``Controller`` that counts the plant steps (1 ms) by its reference for the
time, so it runs on the env's numpy servo loop (slow: about a minute per paper episode), on the paper trajectory,
from the default grid's unloaded start; the plain law (shift 0) runs in the compiled loop for comparison.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import pdr_gym  # noqa: F401
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.controllers import ComputedTorqueController
from pdr_gym.trajectory import ViaPointTrajectory, paper_trajectory


class CompromiseCT(ComputedTorqueController):
    """Computed torque on the reference ``shift`` s earlier (position, velocity) with the feedforward acceleration
    ``advance`` s ahead. Its time: ``dt`` s more at each call whose reference differs from the call before (the env
    also calls it for the observation's baseline-force block, at the time of the next plant step)."""

    name = "ct_compromise"

    def __init__(self, trajectory: ViaPointTrajectory, shift: float, advance: float, dt: float = 1e-3,
                 **kw: float) -> None:
        super().__init__(**kw)
        self.trajectory, self.shift, self.advance, self.dt = trajectory, float(shift), float(advance), float(dt)
        self.reset()

    def reset(self) -> None:
        self._k = -1
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def compute(self, d, d_dot, d_ref, d_ref_dot, d_ref_ddot, bandwidth=None):  # noqa: D102
        now = (np.array(d_ref, dtype=float), np.array(d_ref_dot, dtype=float))
        if self._last is None or not (np.array_equal(now[0], self._last[0]) and np.array_equal(now[1], self._last[1])):
            self._k += 1
        self._last = now
        t = self._k * self.dt
        r, rv, _ = self.trajectory.evaluate(t - self.shift)  # before 0: the first point at rest
        _, _, ra = self.trajectory.evaluate(t + self.advance)
        return super().compute(d, d_dot, r.reshape(np.shape(d_ref)), rv.reshape(np.shape(d_ref)),
                               ra.reshape(np.shape(d_ref)), bandwidth)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--delays-ms", type=float, nargs="+", default=[8.0, 16.0, 24.0])
    args = ap.parse_args()
    traj = paper_trajectory()
    rows = []
    for dm in args.delays_ms:
        for where in ("command_delay", "meas_delay"):
            for law in ("plain", "compromise"):
                t0 = time.perf_counter()
                env = {"trajectory": "paper", where: dm / 1e3, "control_freq": 200.0}
                if law == "plain":
                    env["baseline"] = "computed_torque"
                else:
                    env["baseline"] = CompromiseCT(traj, dm / 2e3, dm / 2e3)
                b = run_episodes(env, None, None, record=False)
                row = {"delay": where, "delay_ms": dm, "law": law, "max_error_mm": float(np.max(b.max_error) * 1e3),
                       "rmse_mm": float(np.max(b.rmse) * 1e3), "terminated": bool(b.termination[0])}
                rows.append(row)
                print(f"{where} {dm:g} ms, {law}: max {row['max_error_mm']:.2f} mm, RMSE {row['rmse_mm']:.3f} mm "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python docs/robustness/delay_split/compromise.py", "rows": rows},
                                   indent=1) + "\n")


if __name__ == "__main__":
    main()
