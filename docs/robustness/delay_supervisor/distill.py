"""Distil the delay supervisor (``supervisor.py``) into a PPO policy by imitation (DAgger), on training trajectories.

The student is an SB3 PPO policy of the v17 agents' shape (MlpPolicy, pi and vf [128, 128], gSDE) in the v18 env
(``configs/agents/ppo_robust_v18_startup.yaml``: v17's with ``obs_startup: 12``, the first 60 ms held in view), so that ``pdr_gym.pretrained.load_model`` and
``pdr-robustness --model`` take it as they take a ``pdr-train`` run. Its actor's mean action is fitted by least
squares to the supervisor's action (-1: computed torque's default gains, 0: the stiff ones; the soft target is
``SOFT_TARGET``, beyond the clip, so that the clipped action is -1) on the observations of robots in v17's training
conditions: its randomisation (one perturbation per episode), random *training* trajectories (the env's own
draw; no validation or test trajectory is seen). Iteration 0 acts with the supervisor, every later one with the
student (the supervisor labels what the student visits; its rule reads only the observations); all data are kept.
The observation's normalisation (``vecnormalize.pkl``) is the data's mean and variance.

    python docs/robustness/delay_supervisor/distill.py docs/robustness/delay_supervisor/student [SEED, default 0]
    python docs/robustness/delay_supervisor/distill.py docs/robustness/delay_supervisor/student_timestamped 0 --timestamped
    pdr-robustness --split validation --n-trajectories 10 --controllers \\
        --model docs/robustness/delay_supervisor/student/model.zip -o docs/robustness/delay_supervisor/student_validation

``--timestamped``: the v19 env (``configs/agents/ppo_robust_v19_timestamped.yaml``: v18's with the measurement's
timestamp, ``reference_delay: measured`` and ``obs_measurement_age``) and the supervisor's age rule (soft from
``supervisor.AGE_SOFT`` on).

(The value head is left as initialised: the student is not trained by PPO here.)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th
import yaml

import pdr_gym  # noqa: F401  (registers the envs)
from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs import resolve_env_kwargs
from pdr_gym.envs.core import TrackingCore, obs_names

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from supervisor import AGE_SOFT, Supervisor  # noqa: E402

CONFIG = HERE.parents[2] / "configs/agents/ppo_robust_v18_startup.yaml"
#: --timestamped: the v19 env (v18's with the measurement's timestamp) and the supervisor's age rule
CONFIG_TIMESTAMPED = HERE.parents[2] / "configs/agents/ppo_robust_v19_timestamped.yaml"

SOFT_TARGET = -1.25
N_ENVS = 128
STEPS = 1500  # agent steps per iteration and robot
SHORT = 40  # agent steps of a short episode
LONG = 0.4  # the fraction of episodes run to their end
EARLY = 24  # every sample of an episode's first EARLY steps is kept (the decision); later ones every STRIDE-th
STRIDE = 25
ITERATIONS = 6
EPOCHS = 30
SEED = 0


def env_kwargs(config: Path = CONFIG) -> dict:
    conf = yaml.safe_load(config.read_text())["PDR-Track-v1"]
    return dict(conf["env_kwargs"])


def collect(core: TrackingCore, teacher: Supervisor, act, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``STEPS`` agent steps of every robot acting with ``act(obs, label)``; the teacher's labels of the kept
    observations. A robot's episode ends at its end or, for a fraction ``1 - LONG`` of episodes, after ``SHORT``
    steps (the decision is made in the first 12), and a new one starts at once."""
    n = core.n
    rngs = [np.random.default_rng(rng.integers(2**63)) for _ in range(n)]
    core.reset_envs(np.arange(n), rngs, None)
    horizon = np.where(rng.random(n) < LONG, 10**9, SHORT)
    k = np.zeros(n, dtype=np.int64)  # agent steps into each robot's episode
    xs, ys = [], []
    stepping = np.ones(n, dtype=bool)
    for _ in range(STEPS):
        obs = core.obs.copy()
        label = teacher(obs)[:, 0]
        keep = (k < EARLY) | (k % STRIDE == 0)
        xs.append(obs[keep])
        ys.append(np.where(label[keep] < 0, SOFT_TARGET, 0.0))
        a = np.asarray(act(obs, label), dtype=np.float64)
        core.step(np.repeat(a[:, None], 3, axis=1), stepping, rngs)
        k += 1
        done = (core.state.term != 0) | (core.state.trunc != 0) | (k >= horizon)
        if done.any():
            idx = np.flatnonzero(done)
            core.reset_envs(idx, rngs, None)
            k[idx] = 0
            horizon[idx] = np.where(rng.random(len(idx)) < LONG, 10**9, SHORT)
    return np.concatenate(xs).astype(np.float32), np.concatenate(ys).astype(np.float32)


def main(out: str, seed: int = SEED, timestamped: bool = False) -> int:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    th.manual_seed(seed)
    config = CONFIG_TIMESTAMPED if timestamped else CONFIG
    kw = env_kwargs(config)
    kw.pop("trajectory", None)
    names = obs_names(EnvConfig.from_kwargs(**resolve_env_kwargs("PDR-Track-v1", kw)))
    core = TrackingCore(N_ENVS, EnvConfig.from_kwargs(**resolve_env_kwargs("PDR-Track-v1", {**kw, "trajectory": "random"})))
    rng = np.random.default_rng(seed)
    single = DummyVecEnv([lambda: gym.make("PDR-Track-v1", trajectory="random", **kw)])
    model = PPO("MlpPolicy", single, seed=seed, use_sde=True, device="cpu",
                policy_kwargs=dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0, ortho_init=False))
    pol = model.policy
    teacher = Supervisor(names, age_soft=AGE_SOFT if timestamped else None)
    X = np.zeros((0, len(names)), np.float32)
    Y = np.zeros(0, np.float32)
    mean = var = None
    opt = th.optim.Adam(list(pol.mlp_extractor.policy_net.parameters()) + list(pol.action_net.parameters()), lr=1e-3)

    def actor_mean(z: th.Tensor) -> th.Tensor:  # the deterministic action of normalised observations
        return pol.action_net(pol.mlp_extractor.forward_actor(pol.extract_features(z, pol.pi_features_extractor)))

    def student(obs: np.ndarray) -> np.ndarray:
        z = np.clip((obs - mean) / np.sqrt(var + 1e-8), -10.0, 10.0).astype(np.float32)
        with th.no_grad():
            m = actor_mean(th.as_tensor(z))
        return np.clip(m.numpy(), -1.0, 1.0)

    for it in range(ITERATIONS):
        t0 = time.perf_counter()
        act = (lambda o, lab: lab) if it == 0 else (lambda o, lab: student(o)[:, 0])
        x, y = collect(core, teacher, act, rng)
        X, Y = np.concatenate([X, x]), np.concatenate([Y, y])
        if it == 0:
            mean, var = X.mean(axis=0).astype(np.float64), X.var(axis=0).astype(np.float64)
        z = th.as_tensor(np.clip((X - mean) / np.sqrt(var + 1e-8), -10.0, 10.0).astype(np.float32))
        yt = th.as_tensor(Y)[:, None].repeat(1, 3)
        w = th.where(yt[:, 0] < 0, float((Y >= 0).sum() / max((Y < 0).sum(), 1)), 1.0)  # soft samples weigh as much
        gen = th.Generator().manual_seed(seed + it)
        for _ in range(EPOCHS):
            perm = th.randperm(len(z), generator=gen)
            for s in range(0, len(z), 1024):
                b = perm[s:s + 1024]
                m = actor_mean(z[b])
                loss = (w[b, None] * (m - yt[b]) ** 2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
        pred = student(X)[:, 0]
        agree = float(np.mean((pred < -0.5) == (Y < 0)))
        print(f"iteration {it}: {len(x)} samples (all {len(X)}, soft {int((Y < 0).sum())}), loss {loss.item():.4f}, "
              f"student agrees with the teacher on {agree:.4f} of them, {time.perf_counter() - t0:.0f} s", flush=True)

    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    model.save(str(o / "model.zip"))
    vn = VecNormalize(single, norm_obs=True, norm_reward=False, clip_obs=10.0)
    vn.obs_rms.mean, vn.obs_rms.var = mean, var
    vn.save(str(o / "vecnormalize.pkl"))
    (o / "config.yml").write_text(
        f"# The delay supervisor distilled by imitation: python docs/robustness/delay_supervisor/distill.py {out} {seed}"
        + (" --timestamped" if timestamped else "") + "\n"
        + yaml.safe_dump({"algo": "ppo", "env": "PDR-Track-v1", "seed": seed,
                          "env_kwargs": {**env_kwargs(config), "trajectory": "random"}}, sort_keys=False))
    return 0


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--timestamped"]
    raise SystemExit(main(args[0] if args else str(HERE / "student"), int(args[1]) if len(args) > 1 else SEED,
                          timestamped="--timestamped" in sys.argv[1:]))
