# Residual PPO for the robustness leaderboard, tenth design (issue #15): a residual on STIFFER computed torque.
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v10_ctstiff20_oracle.yaml
# Why: on the validation sweep, computed torque with twice its bandwidth (kp 3600 1/s^2, kd 120 1/s, critically
# damped near 10 Hz; a zero policy, docs/robustness/ct_modes/) scores 0.854 overall: 1.0 under mismatch, both noises
# and the whole lag range, 0.855 under pushes, but 0.268 under delay (computed torque's default gains: 0.436), since a
# stiffer loop has a smaller delay margin. The residual has one job left: the delays. Otherwise as v7
# (ppo_robust_v7_ct20.yaml: 20 N per action unit, the grid's whole lag and delay ranges, 4 observations of memory).
# This one is a TEACHER: it is told this episode's lag and delays (obs_perturbation, privileged; its student, made by
# pdr-adapt, estimates them from 20 observations of memory).
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 3600.0, kd: 120.0}
    residual_scale: 20.0      # N per action unit
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 0.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 4
    obs_perturbation: [actuator_lag, meas_delay, command_delay]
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
