# TD3 hyperparameters for residual RL on PDR-Track-v0 (rl-baselines3-zoo format).
# Usage: pdr-train --algo td3 [-conf this file]. Budget: one seed in <= 30 min on
# 2 CPU cores; TD3 is ~1.6x cheaper per gradient step than SAC (delayed actor updates,
# no entropy term). Measured with these settings (default evaluation every 25k steps):
# ~77k timesteps/min.
PDR-Track-v0: &v0
  # random quintic references through 5 via points (500 steps); residual_scale
  # (N per action unit, default 10 N) can be set here or with --env-kwargs
  env_kwargs:
    trajectory: random
  n_envs: 4                   # 4 transitions per gradient step (env steps are ~free)
  n_timesteps: !!float 3e5    # 75k gradient steps, ~4 min at ~77k timesteps/min; the validation RMSE is flat
                              # after ~50k steps (a 1.5M-step run: 0.257 mm at 50k, 0.266 mm at 250k)
  policy: MlpPolicy
  normalize: false            # observations already O(1)
  buffer_size: 300000
  learning_starts: 10000      # uniform random residuals first
  batch_size: 256
  learning_rate: !!float 1e-3  # the zoo's TD3 default
  gamma: 0.98                 # horizon ~0.5 s, as for PPO and SAC (not tuned)
  tau: 0.005                  # SB3 defaults for TD3 from here to target_noise_clip
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  noise_type: normal          # Gaussian exploration, 0.1 = 1 N with the default residual_scale
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[64, 64])"
# PDR-Track-v1 (the ablation study's task): the same hyperparameters (not re-tuned for v1; see pdr-tune's v1 studies in README)
PDR-Track-v1:
  <<: *v0
