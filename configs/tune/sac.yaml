# SAC search space of pdr-tune (format: see ppo.yaml). Base values: configs/agents/sac.yaml.
# learning_starts should stay well below the per-trial budget (pdr-tune -n).
sac:
  learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99]}
  tau: {type: categorical, choices: [0.005, 0.01, 0.02]}
  learning_starts: {type: categorical, choices: [1000, 5000, 10000]}
  policy_kwargs.net_arch: {type: categorical, choices: ["32-32", "64-64", "128-128"]}
  env_kwargs.residual_scale: {type: float, low: 2.0, high: 20.0, log: true}
