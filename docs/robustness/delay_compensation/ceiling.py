"""What compensating a measurement delay could reach (issue #15 diagnostic): computed torque whose feedback compares the
delayed measurement with the reference delayed as much, told the delay (an oracle), on the paper trajectory.

    python docs/robustness/delay_compensation/ceiling.py OUT.json [--delays-ms 8 16 24] [--gains 900,60 3600,120]

A measurement delay ``d`` fails computed torque from 8 ms on at any bandwidth (6.5-6.7 mm, ``../bandwidth/``): its
feedback compares ``x(t - d)`` with ``r(t)``, an error of about ``v_ref d`` that it fights while tracking perfectly.
Here the feedback error is ``r(t - h) - x(t - d)`` with ``h = d`` (and ``h = 0``, the plain law, for comparison); the
feedforward stays ``r''(t)``. The law is a user ``Controller`` (a ring of the reference it was called with, one entry
per plant step), so it runs on the env's numpy servo loop: slow (seconds per episode), exact.
"""
from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path

import numpy as np

import pdr_gym  # noqa: F401
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.controllers import ComputedTorqueController


class DelayedReferenceCT(ComputedTorqueController):
    """Computed torque on the reference ``h_steps`` plant steps ago (position and velocity; the acceleration now)."""

    name = "ct_delayed_reference"

    def __init__(self, h_steps: int, **kw: float) -> None:
        super().__init__(**kw)
        self.h_steps = int(h_steps)
        self._ring: collections.deque = collections.deque()

    def reset(self) -> None:
        self._ring.clear()

    def compute(self, d, d_dot, d_ref, d_ref_dot, d_ref_ddot, bandwidth=None):  # noqa: D102
        self._ring.append((np.array(d_ref), np.array(d_ref_dot)))
        if len(self._ring) > self.h_steps + 1:
            self._ring.popleft()
        r0, rv0 = self._ring[0]  # until h steps have passed: the first reference (the robot starts at rest there)
        return super().compute(d, d_dot, r0, rv0, d_ref_ddot, bandwidth)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--delays-ms", type=float, nargs="+", default=[8.0, 16.0, 24.0])
    ap.add_argument("--gains", nargs="+", default=["900,60", "3600,120"], help="kp,kd pairs (1/s^2, 1/s)")
    args = ap.parse_args()
    rows = []
    for g in args.gains:
        kp, kd = (float(x) for x in g.split(","))
        for dm in args.delays_ms:
            for h in (0.0, dm):
                t0 = time.perf_counter()
                law = DelayedReferenceCT(round(h), kp=kp, kd=kd)  # sim_freq 1 kHz: one step per ms
                b = run_episodes({"baseline": law, "trajectory": "paper", "meas_delay": dm / 1e3, "control_freq": 200.0},
                                 None, None, record=False)
                row = {"kp": kp, "kd": kd, "meas_delay_ms": dm, "reference_delay_ms": h,
                       "max_error_mm": float(np.max(b.max_error) * 1e3), "rmse_mm": float(np.max(b.rmse) * 1e3),
                       "terminated": bool(b.termination[0])}
                rows.append(row)
                print(f"kp {kp:g} kd {kd:g}: measurement delay {dm:g} ms, reference delayed {h:g} ms: max "
                      f"{row['max_error_mm']:.2f} mm, RMSE {row['rmse_mm']:.3f} mm ({time.perf_counter() - t0:.0f} s)",
                      flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"command": "python docs/robustness/delay_compensation/ceiling.py", "rows": rows},
                                   indent=1) + "\n")


if __name__ == "__main__":
    main()
