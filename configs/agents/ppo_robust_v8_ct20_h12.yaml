# Residual PPO for the robustness leaderboard, eighth design: ppo_robust_v7_ct20.yaml with 12 observations of memory (issue #15).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v8_ct20_h12.yaml
# Why: on validation the v7 residuals on computed torque fixed mass mismatch and actuator noise and gained pushes,
# but lost part of computed torque's lag and delay margin (a fixed gain cannot have both: rejecting a 30 N push
# within 5 mm needs about 4x computed torque's stiffness, which halves its delay margin). An agent could have
# both only by telling from its memory which perturbation it is under; 4 observations (20 ms at 200 Hz) are
# shorter than most of the delays it must recognise (4-40 ms). 12 observations: 60 ms.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    residual_scale: 20.0      # N per action unit
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 0.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 12           # agent steps (60 ms)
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
