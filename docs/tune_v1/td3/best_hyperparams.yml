# pdr-tune: best of 12 completed trials (31 in all) of study 'v1_td3' (sqlite:////work/main/logs/tune_v1/td3_v1_td3.db):
# trial 24, validation RMSE 0.3647 mm (mean over joints and 10 validation trajectories) after 30000 timesteps, seed 0.
# sampled: learning_rate=0.0011944941077815677, batch_size=256, gamma=0.98, tau=0.005, learning_starts=1000, noise_std=0.16643783662578246, policy_kwargs.net_arch=64-64
# base: /tmp/snap4/pdr_gym/configs/agents/td3.yaml; search space: /tmp/snap4/pdr_gym/configs/tune/td3.yaml
# Train with it: pdr-train --algo td3 -conf /work/main/logs/tune_v1/td3_v1_td3/best_hyperparams.yml [-n <more timesteps>]
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 30
  n_envs: 4
  n_timesteps: 30000
  policy: MlpPolicy
  normalize: false
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  learning_rate: 0.0011944941077815677
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal
  noise_std: 0.16643783662578246
  policy_kwargs: dict(net_arch=[64, 64])
