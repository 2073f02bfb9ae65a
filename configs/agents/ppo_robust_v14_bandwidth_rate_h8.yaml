# Residual PPO for the robustness leaderboard, fourteenth design with 40 ms of memory (issue #15):
# ppo_robust_v14_bandwidth_rate.yaml with obs_history 8 (v14: 4).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v14_bandwidth_rate_h8.yaml
# Why: what tells a command delay from an actuator lag at the start is the fall's shape over the delay's length
# (free fall, then the command's sudden effect, against a force rising at once): up to 40 ms on the grid.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 3600.0, kd: 120.0}
    action_mode: bandwidth    # the action scales each joint's feedback bandwidth: kp s^2, kd s, s = 2 ** a
    bandwidth_ratio: 2.0      # s in [1/2, 2]: kp from 900 to 14400 1/s^2, kd from 60 to 240 1/s
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 0.3          # x mean(a^2): a = 0 is the baseline's own gains
    action_rate_cost: 1.0     # x mean((a - a')^2) (v13: 0)
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 8            # 40 ms of memory (v14: 4, 20 ms): a command delay's free fall lasts up to 40 ms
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
