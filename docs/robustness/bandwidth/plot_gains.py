"""What a bandwidth-action agent does under each perturbation (issue #15 diagnostic, ``action_mode="bandwidth"``).

    python docs/robustness/bandwidth/plot_gains.py MODEL.zip OUT_DIR [--seconds 3] [--zero | --scale S]

Runs the model (pdr-train's final or best model; its VecNormalize statistics beside it) on the paper trajectory,
observing the servo's measurement as on the leaderboard, once per perturbation below, and writes
``OUT_DIR/gains.png`` (per perturbation: the bandwidth scale s = ratio ** a of each joint and the max |error| over
the joints, against time) and ``OUT_DIR/gains.json`` (per perturbation: the mean s over the first 0.1 s, over the
first second and over the episode, and the episode's max |error| in mm). ``--zero`` zeroes the policy's output layer
first: a = 0, s = 1 always, the baseline alone with the model's env options (the reference row); ``--scale S`` acts
the constant a = log(S) / log(bandwidth_ratio) instead of the policy (a fixed bandwidth, in [1 / ratio, ratio]).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import pdr_gym  # noqa: E402,F401
from pdr_gym.pretrained import load_model  # noqa: E402

#: One grid point of each leaderboard category (SI: s, N).
PERTURBATIONS = {
    "nominal": {},
    "command delay 20 ms": {"command_delay": 0.020},
    "command delay 28 ms": {"command_delay": 0.028},
    "measurement delay 8 ms": {"meas_delay": 0.008},
    "actuator lag 40 ms": {"actuator_lag": 0.040},
    "pushes 24 N": {"pushes": {"count": 3, "duration": 0.1, "force": 24.0}},
}


def run(policy, kw: dict, seconds: float) -> dict[str, np.ndarray]:
    env = gym.make("PDR-Track-v1", **kw)
    obs, _ = env.reset(seed=1234)
    core = env.unwrapped.core
    t, s, e = [], [], []
    while True:
        obs, _, term, trunc, _ = env.step(policy(obs))
        t.append(float(core.t[0]))
        s.append(core.state.gain[0].copy())
        e.append(float(core.max_err[0].max()))
        if term or trunc or t[-1] >= seconds:
            break
    return {"t": np.array(t), "s": np.array(s), "e": np.array(e), "terminated": bool(term)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("out")
    ap.add_argument("--seconds", type=float, default=1e9, help="stop each episode after this much simulated time (s)")
    ap.add_argument("--zero", action="store_true", help="zero the policy's output layer: the baseline alone (s = 1)")
    ap.add_argument("--scale", type=float, default=None, help="act a fixed bandwidth scale S instead of the policy")
    args = ap.parse_args()
    policy = load_model(args.model)
    act = policy
    if args.scale is not None:
        ratio = float(policy.env_kwargs.get("bandwidth_ratio", 3.0))
        a = np.log(args.scale) / np.log(ratio)
        if not -1.0 <= a <= 1.0:
            raise SystemExit(f"--scale {args.scale} is outside [1 / {ratio}, {ratio}] (the model's bandwidth_ratio)")
        act = lambda obs: np.full(3, a, dtype=np.float32)  # noqa: E731
    if args.zero:
        import torch

        with torch.no_grad():
            policy.model.policy.action_net.weight.zero_()
            policy.model.policy.action_net.bias.zero_()
    base = {k: v for k, v in policy.env_kwargs.items() if k not in ("randomize", "randomize_mode", "pushes")}
    if base.get("action_mode") != "bandwidth":
        raise SystemExit(f"{args.model}: not an action_mode='bandwidth' agent (env_kwargs {policy.env_kwargs})")
    base.update(trajectory="paper", obs_measured=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(len(PERTURBATIONS), 2, figsize=(11, 2.0 * len(PERTURBATIONS)), sharex=True)
    summary = {}
    for row, (name, kw) in enumerate(PERTURBATIONS.items()):
        r = run(act, {**base, **kw}, args.seconds)
        t, s, e = r["t"], r["s"], r["e"]
        summary[name] = {"mean_s_first_0.1s": float(s[t <= 0.1].mean()), "mean_s_first_1s": float(s[t <= 1.0].mean()),
                         "mean_s": float(s.mean()), "max_error_mm": 1e3 * float(e.max()),
                         "terminated": r["terminated"]}
        keep = t <= 2.0
        for j in range(3):
            axes[row, 0].plot(t[keep], s[keep, j], lw=0.8, label=f"joint {j + 1}")
        axes[row, 0].axhline(1.0, color="k", lw=0.5)
        axes[row, 0].set_ylabel("s")
        axes[row, 0].set_title(name, fontsize=9, loc="left")
        axes[row, 1].plot(t[keep], 1e3 * e[keep], lw=0.8, color="C3")
        axes[row, 1].axhline(5.0, color="k", lw=0.5, ls="--")
        axes[row, 1].set_ylabel("max |e| (mm)")
    axes[0, 0].legend(fontsize=7, ncol=3)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    what = ("the baseline alone (output layer zeroed)" if args.zero else f"a fixed scale {args.scale}"
            if args.scale is not None else "bandwidth scale and error")
    fig.suptitle(f"{args.model}: {what}, paper trajectory, first 2 s", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "gains.png", dpi=110)
    (out / "gains.json").write_text(json.dumps({"model": args.model, "zero": args.zero, "scale": args.scale,
                                                "perturbations": summary},
                                               indent=1) + "\n")
    for name, v in summary.items():
        print(f"{name:24s} s: first 0.1 s {v['mean_s_first_0.1s']:.2f}, first 1 s {v['mean_s_first_1s']:.2f}, "
              f"episode {v['mean_s']:.2f}; max error {v['max_error_mm']:.2f} mm")


if __name__ == "__main__":
    main()
