# Residual PPO for the robustness leaderboard, eleventh design (issue #15): v10 (ppo_robust_v10_ctstiff20.yaml) with an
# action cost of 3.0 x mean(a^2) (v10: 0).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v11_ctstiff20_ac30.yaml
# Why: v10's residual costs its own baseline (computed torque, kp 3600, kd 120) lag (1.0 -> 0.655) and delay margin
# (0.268 -> 0.245) and adds 0.28 mm of nominal error (baseline: 0.002 mm): it acts everywhere, also where the baseline
# alone succeeds; the start of a delayed or lagged episode leaves no room for an extra millimetre. A cost on the
# residual's size asks it to act only where it pays (pushes: 24 N against 1 unit = 20 N at a cost of 3.0).
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 3600.0, kd: 120.0}
    residual_scale: 20.0      # N per action unit
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 3.0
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
