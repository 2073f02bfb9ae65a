# Residual PPO under randomised servo-loop perturbations, second try (issue #15), rl-baselines3-zoo format.
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v2.yaml
# The first try (ppo_robust.yaml: 200 Hz, 50 N, lag to 20 ms, delays to 10 ms, ...) scored worse than the
# fuzzy law on the leaderboard's success rates (its errors shrank under lag and delay, but stayed above the
# 5 mm threshold, and grew at nominal conditions). This one keeps v1's agent (500 Hz, 30 N, log cost) and
# trains on the ranges of the grid's first points only, where the fuzzy law starts to fail: actuator lag
# 0-10 ms, measurement and command delay 0-8 ms each, measurement noise 0-0.5 mm / 0-0.01 m/s, actuator
# noise 0-4 N, pushes 0-9 N, masses and viscous friction +-20 %; the previous action in the observation.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 30.0      # v1's
    control_freq: 500.0       # 2 ms per decision (v1's rate): damping the fuzzy loop's 16 Hz limit cycle needs a fast residual
    cost_shape: log           # the reward of the ablation's best arm, explicit (so this file does not follow v1's defaults)
    error_scale: 0.00005
    action_cost: 0.0
    obs_previous_action: true
    pushes: {count: 3, duration: 0.1}
    randomize:                # the first grid points of each category, where the fuzzy law already fails
      actuator_lag: [0.0, 0.01]
      meas_delay: [0.0, 0.008]
      command_delay: [0.0, 0.008]
      meas_noise_position: [0.0, 0.0005]
      meas_noise_velocity: [0.0, 0.01]
      actuator_noise: [0.0, 4.0]
      push_force: [0.0, 9.0]
      m_c: 0.2
      m_L: 0.2
      m_MP: 0.2
      viscous_friction: 0.2
  n_envs: 16
  n_timesteps: !!float 2e6
  policy: MlpPolicy
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
