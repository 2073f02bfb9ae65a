"""How much of SB3 PPO training time the environment takes (target: under 10 %).

    python benchmarks/bench_training.py [--timesteps 200000] [--n-envs 16]

Trains PPO with ``configs/agents/ppo.yaml``'s network on the batched
``PDRTrackSB3VecEnv`` and times every ``step_wait`` (the whole environment step:
kernel, observation, rewards, autoresets, info dicts) against the wall time of
``model.learn``. One torch thread, as ``pdr-train`` uses by default.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

try:
    import pdr_gym  # noqa: F401
except ImportError:  # a source checkout without installing
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv


class TimedVecEnv(PDRTrackSB3VecEnv):
    """The SB3 adapter, with the time spent in step_wait accumulated."""

    env_seconds = 0.0

    def step_wait(self):  # type: ignore[override]
        t0 = time.perf_counter()
        out = super().step_wait()
        self.env_seconds += time.perf_counter() - t0
        return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--timesteps", type=int, default=200_000)
    ap.add_argument("--n-envs", type=int, default=16)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    venv = TimedVecEnv(num_envs=args.n_envs, seed=0, trajectory="random")
    model = PPO("MlpPolicy", VecMonitor(venv), n_steps=256, batch_size=512, n_epochs=10, gamma=0.98,
                policy_kwargs=dict(net_arch=dict(pi=[64, 64], vf=[64, 64])), verbose=0, seed=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(args.timesteps)
    wall = time.perf_counter() - t0
    frac = venv.env_seconds / wall
    print(f"PPO {args.timesteps} timesteps, {args.n_envs} envs: wall {wall:.1f} s, environment {venv.env_seconds:.1f} s "
          f"= {100 * frac:.1f} % of training time ({args.timesteps / wall:,.0f} timesteps/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
