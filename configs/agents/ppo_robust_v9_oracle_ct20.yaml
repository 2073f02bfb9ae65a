# Residual PPO for the robustness leaderboard, ninth design (issue #15): v7 (ppo_robust_v7_ct20.yaml) plus the privileged
# perturbation block (obs_perturbation): an ORACLE that knows this episode's lag, delays, noise, push force and mass
# mismatch. Not deployable on a servo; it measures what identifying the perturbation is worth (the ceiling of an
# adaptive residual on computed torque, the teacher of an RMA-style student).
# Otherwise v7's notes:
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v9_oracle_ct20.yaml
# Why: on the leaderboard the fuzzy law's loop (a proportional law near 16 Hz, damped by friction only) breaks
# under 5 ms of lag and 4 ms of delay, and a residual on top of it (v2-v6) must first cancel that stiffness;
# computed torque (kp 900 1/s^2, kd 60 1/s, critically damped near 5 Hz) holds 15-20 ms of lag and delay but loses
# pushes, actuator noise and mass mismatch (no integral action, low stiffness). A residual on computed torque starts
# from the loop that survives delay and learns what it lacks. 20 N per action unit; the grid's whole lag and delay
# ranges; otherwise as ppo_robust_v6_damped_huber_wide.yaml (no damping term: computed torque has its own kd).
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
    obs_history: 4
    obs_perturbation: true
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
