# SAC hyperparameters for residual RL on PDR-Track-v0 (rl-baselines3-zoo format).
# Usage: pdr-train --algo sac [-conf this file]. Budget: one seed in <= 30 min on
# 2 CPU cores: the gradient steps are the cost (~190 per second with [64, 64],
# batch 256, 1 torch thread), the environment is nearly free. Measured with these
# settings (default evaluation every 25k steps): ~46k timesteps/min.
PDR-Track-v0: &v0
  # random quintic references through 5 via points (500 steps); residual_scale
  # (N per action unit, default 10 N) can be set here or with --env-kwargs
  env_kwargs:
    trajectory: random
  n_envs: 4                 # 4 transitions per gradient step: more data diversity per update at
                            # the same wall-clock cost (env steps are ~free), 4x the steps/min of n_envs 1
  n_timesteps: !!float 3e5  # 75k gradient steps, ~6.5 min at ~46k timesteps/min; the off-policy agents'
                            # validation RMSE flattens within ~100k steps (TD3: 0.26 mm at 50k, 0.27 at 250k)
  policy: MlpPolicy
  normalize: false          # observations are already O(1); running statistics would also change the
                            # meaning of the transitions stored in the replay buffer as they drift
  buffer_size: 300000       # last ~6 min of data; replay_buffer.pkl stays ~60 MB
  learning_starts: 10000    # uniform random residuals (+-10 N) first: a broad initial buffer
  batch_size: 256
  learning_rate: !!float 3e-4
  gamma: 0.98               # horizon ~50 steps = 0.5 s, as for PPO (not tuned)
  tau: 0.01
  train_freq: 1             # one vectorised step (4 transitions) ...
  gradient_steps: 1         # ... per gradient step
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[64, 64])"   # [128, 128] measured 1.45x slower (32k steps/min): over budget
# PDR-Track-v1 (the ablation study's task): the same hyperparameters (not re-tuned for v1; see pdr-tune's v1 studies in README)
PDR-Track-v1:
  <<: *v0
