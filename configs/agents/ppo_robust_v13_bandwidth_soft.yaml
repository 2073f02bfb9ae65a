# Residual PPO for the robustness leaderboard, thirteenth design from the soft side (issue #15):
# ppo_robust_v13_bandwidth.yaml with computed torque's default gains as the baseline (kp 900, kd 60; v13: 3600, 120).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v13_bandwidth_soft.yaml
# Why: v13 starts stiff and has to learn to soften under a delay; this one starts where the delay category is
# passed (validation 0.436) and has to learn to stiffen where pushes and lag need it (s = 2 is kp 3600, kd 120:
# pushes 0.855, lag 1.0), which a push shows at once (the error jumps).
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 900.0, kd: 60.0}   # computed torque's default gains (v13: 3600, 120)
    action_mode: bandwidth    # the action scales each joint's feedback bandwidth: kp s^2, kd s, s = 3 ** a
    bandwidth_ratio: 3.0      # s in [1/3, 3]: kp from 100 to 8100 1/s^2, kd from 20 to 180 1/s (s = 2: ct_stiff)
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 0.3          # x mean(a^2): a = 0 is the baseline's own gains
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 4
    pushes: {count: 3, duration: 0.1}
    randomize_mode: one
    randomize:
      actuator_lag: [0.0, 0.05]
      meas_delay: [0.0, 0.04]
      command_delay: [0.0, 0.04]
      meas_noise_position: [0.0, 0.002]
      meas_noise_velocity: [0.0, 0.05]
      actuator_noise: [0.0, 20.0]
      push_force: [0.0, 30.0]
      m_c: 0.5
      m_L: 0.5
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
