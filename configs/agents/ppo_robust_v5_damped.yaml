# Residual PPO for the robustness leaderboard, fifth design: v3_narrow on top of a fixed damping term (issue #15).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v5_damped.yaml
# A diagnostic showed what the v3 agents did not learn: a linear residual K (v_ref - v) at the agent's 200 Hz, with
# K = 150 N s/m and no learning at all, keeps the fuzzy loop out of its limit cycle under actuator lag (paper
# trajectory, max error 2.8 / 2.8 / 3.2 / 6.8 mm at 5 / 10 / 20 / 30 ms, against 17 / 27 / 62 / 85 mm without it;
# tests/test_obs_options.py holds the 20 ms case). The v3 agents, which see the velocities, scored 0.18 under lag.
# So the policy gets that term as a fixed linear part (env option residual_damping: K (v_ref - v) from the observed
# velocities, added to the residual force) and learns the rest. Everything else as in ppo_robust_v3_narrow.yaml;
# 8M steps (the v3 runs' validation best came at 1.5-2.5M).
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 50.0      # the fuzzy law commands up to 46.7 N: the residual can override it
    control_freq: 200.0
    cost_shape: log
    error_scale: 0.00005
    action_cost: 0.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 4
    residual_damping: 150.0   # N s/m
    pushes: {count: 3, duration: 0.1}
    randomize_mode: one
    randomize:
      actuator_lag: [0.0, 0.025]
      meas_delay: [0.0, 0.02]
      command_delay: [0.0, 0.02]
      meas_noise_position: [0.0, 0.002]
      meas_noise_velocity: [0.0, 0.05]
      actuator_noise: [0.0, 20.0]
      push_force: [0.0, 30.0]
      m_MP: 0.5
      viscous_friction: 0.5
  n_envs: 16
  n_timesteps: !!float 8e6
  policy: MlpPolicy
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
