# PPO hyperparameters for residual RL on PDR-Track-v0 (rl-baselines3-zoo format).
# Usage: pdr-train --algo ppo [-conf this file]. Budget: one seed in well under 30 min
# on 2 CPU cores. The environment is cheap (16 robots batched), so the time goes to
# the network; measured with these settings (1 torch thread, default evaluation every
# 25k steps on 10 held-out trajectories): ~630k timesteps/min, 1M steps in 100 s.
PDR-Track-v0: &v0
  # the task: random quintic references through 5 via points (500 steps = 5 s);
  # residual_scale (N per action unit, 10 N by default) is a task hyperparameter too:
  # set it here or with --env-kwargs residual_scale:5.0
  env_kwargs:
    trajectory: random
  n_envs: 16                # 16 robots in one compiled call: cheap, decorrelated rollouts
  n_timesteps: !!float 2e6  # ~3.5 min on a quiet core; the validation RMSE is flat after ~1M steps
                            # (a 5M-step run: 0.196 mm at 1M, 0.199 mm at 2.8M), so 5M bought nothing
  policy: MlpPolicy
  # observations are already O(1), but the error block (e / 5 mm) and forces vary
  # with the trajectory: running normalisation helps; rewards (~ -0.05 per step)
  # are rescaled to unit return variance for the value function
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256              # x 16 envs = 4096 transitions per update (half an episode per robot, GAE bootstraps)
  batch_size: 512           # 8 minibatches per epoch
  n_epochs: 10
  gamma: 0.98               # horizon ~50 steps = 0.5 s: the error responds to the force within a few
                            # steps, the episode is 500 (not tuned; 0.99 doubles the credit horizon)
  gae_lambda: 0.95
  learning_rate: lin_3e-4   # linear decay to 0: stable fine-tuning around the baseline at the end
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  # small separate actor/critic nets; log_std_init -1 (std 0.37 = 3.7 N of exploration
  # noise) instead of 0 (std 1, +-10 N): exploration around the baseline that does
  # not swamp it (the baseline returns ~ -23 per episode, with std-1 noise ~ -72)
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
# PDR-Track-v1 (the ablation study's task): the same hyperparameters, a longer budget
PDR-Track-v1:
  <<: *v0
  n_timesteps: !!float 2e6   # the ablation arm reached 0.012 mm at 1M; ~4 min on a quiet core
