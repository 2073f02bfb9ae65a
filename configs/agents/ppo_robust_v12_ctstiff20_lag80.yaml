# Residual PPO for the robustness leaderboard, twelfth design (issue #15): v11 (ppo_robust_v11_ctstiff20_ac10.yaml) with
# the actuator lag drawn from [0, 80 ms] (v11: [0, 50 ms]).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v12_ctstiff20_lag80.yaml
# Why: v11 passes the lag sweep to 35 ms and fails at 45-50 ms (validation max error 18-31 mm: its residual's feedback
# destabilises the lagged loop), where its baseline alone (computed torque, kp 3600, kd 120) passes every lag point. The
# sweep's last points were the edge of v11's training range, drawn in 3 % of its episodes (one perturbation of seven,
# the top fifth of the range); here they are inside it.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 3600.0, kd: 120.0}
    residual_scale: 20.0      # N per action unit
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 1.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 4
    pushes: {count: 3, duration: 0.1}
    randomize_mode: one
    randomize:
      actuator_lag: [0.0, 0.08]   # s (v11: 0.05)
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
