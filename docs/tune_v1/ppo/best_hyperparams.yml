# pdr-tune: best of 19 completed trials (30 in all) of study 'v1_ppo' (sqlite:////work/main/logs/tune_v1/ppo_v1_ppo.db):
# trial 15, validation RMSE 0.0093 mm (mean over joints and 10 validation trajectories) after 300000 timesteps, seed 0.
# sampled: learning_rate=0.00011957556096390804, n_steps=64, batch_size=128, n_epochs=20, gamma=0.95, gae_lambda=0.9, clip_range=0.3, ent_coef=1.0671185615902472e-05, policy_kwargs.net_arch=128-128, policy_kwargs.log_std_init=-0.956661698056648
# base: /tmp/snap4/pdr_gym/configs/agents/ppo.yaml; search space: /tmp/snap4/pdr_gym/configs/tune/ppo.yaml
# Train with it: pdr-train --algo ppo -conf /work/main/logs/tune_v1/ppo_v1_ppo/best_hyperparams.yml [-n <more timesteps>]
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 30
  n_envs: 16
  n_timesteps: 300000
  policy: MlpPolicy
  normalize: '{''norm_obs'': True, ''norm_reward'': True}'
  n_steps: 64
  batch_size: 128
  n_epochs: 20
  gamma: 0.95
  gae_lambda: 0.9
  learning_rate: lin_0.00011957556096390804
  clip_range: 0.3
  ent_coef: 1.0671185615902472e-05
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: dict(net_arch=[128, 128], log_std_init=-0.956661698056648)
