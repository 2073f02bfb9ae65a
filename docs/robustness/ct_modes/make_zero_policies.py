"""Zero 'policies' on computed torque with other gains (#15 diagnostic: what a perfect switch between fixed laws is worth).

    python docs/robustness/ct_modes/make_zero_policies.py logs/robust_v7_ct20/ppo/PDR-Track-v1_1 /tmp/ct_modes

writes <out>/<mode>/model.zip for each mode below: the v7 run's network with its output layer zeroed (the output is 0
whatever the input, so the observation statistics do not matter) and the v7 env options with the baseline's gains
replaced. Then `pdr-robustness --split validation --n-trajectories 10 --model <out>/*/model.zip`.
"""
import shutil
import sys
from pathlib import Path

import torch
import yaml
from stable_baselines3 import PPO

#: computed torque's error dynamics e'' + kd e' + kp e = 0 (1/s^2, 1/s): default (900, 60), critically damped
MODES = {
    "ct_stiff": {"kp": 3600.0, "kd": 120.0},      # twice the bandwidth (push rejection)
    "ct_stiffer": {"kp": 8100.0, "kd": 180.0},    # three times
    "ct_soft": {"kp": 225.0, "kd": 30.0},         # half (delay margin)
    "feedforward": {"kp": 0.0, "kd": 0.0},        # the model's inverse dynamics of the reference alone
}
src, out = Path(sys.argv[1]), Path(sys.argv[2])
for mode, gains in MODES.items():
    dst = out / mode
    dst.mkdir(parents=True, exist_ok=True)
    model = PPO.load(src / "PDR-Track-v1.zip", device="cpu")
    with torch.no_grad():
        model.policy.action_net.weight.zero_()
        model.policy.action_net.bias.zero_()
    model.save(dst / "model.zip")
    shutil.copy(src / "vecnormalize.pkl", dst / "vecnormalize.pkl")
    conf = yaml.safe_load((src / "config.yml").read_text())
    conf["env_kwargs"]["baseline_kwargs"] = gains
    (dst / "config.yml").write_text(yaml.safe_dump(conf))
    print("wrote", dst / "model.zip", gains)
