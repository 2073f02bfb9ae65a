"""A 'policy' that outputs 0: the v5 env (fuzzy + residual_damping 150 N s/m at 200 Hz) with no learning (#15 diagnostic).

python docs/robustness/fuzzy_damped/make_zero_policy.py logs/robust_v5_damped/ppo/PDR-Track-v1_1/best_model.zip /tmp/zero/best_model.zip
(then best_model.zip -> model.zip, best_model_vecnormalize.pkl -> vecnormalize.pkl here); the policy network is
the v5 run's at 1M steps, its output layer zeroed: the env options (residual_damping 150 N s/m, 200 Hz, obs_measured)
are what matter, the observation statistics do not (the output is 0 whatever the input)
"""
import shutil, sys
from pathlib import Path
import torch
from stable_baselines3 import PPO
src, dst = Path(sys.argv[1]), Path(sys.argv[2])
model = PPO.load(src, device="cpu")
with torch.no_grad():
    model.policy.action_net.weight.zero_()
    model.policy.action_net.bias.zero_()
model.save(dst)
shutil.copy(src.parent / "best_model_vecnormalize.pkl", dst.parent / "best_model_vecnormalize.pkl")
for f in ("args.yml", "config.yml"):
    if (src.parent / f).exists():
        shutil.copy(src.parent / f, dst.parent / f)
print("wrote", dst)
