# pdr-tune: best of 22 completed trials (32 in all) of study 'v1_sac' (sqlite:////work/main/logs/tune_v1/sac_v1_sac.db):
# trial 20, validation RMSE 0.0595 mm (mean over joints and 10 validation trajectories) after 30000 timesteps, seed 0.
# sampled: learning_rate=0.0025027076661739045, batch_size=512, gamma=0.95, tau=0.02, learning_starts=5000, policy_kwargs.net_arch=64-64
# base: /tmp/snap4/pdr_gym/configs/agents/sac.yaml; search space: /tmp/snap4/pdr_gym/configs/tune/sac.yaml
# Train with it: pdr-train --algo sac -conf logs/tune_v1/sac_v1_sac/best_hyperparams.yml [-n <more timesteps>]
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 30
  n_envs: 4
  n_timesteps: 30000
  policy: MlpPolicy
  normalize: false
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 512
  learning_rate: 0.0025027076661739045
  gamma: 0.95
  tau: 0.02
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs: dict(net_arch=[64, 64])
