# Residual PPO for the robustness leaderboard: ppo_robust_v3_narrow.yaml at 500 Hz (issue #15).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v3_narrow_500hz.yaml
# The hypothesis: a residual held for 2 ms instead of 5 ms damps the fuzzy loop's 16 Hz limit cycle under lag and
# delay better (the nominal v1 agent runs at 500 Hz). obs_history 10 and preview 10 keep 20 ms of each at 500 Hz;
# gamma 0.996 keeps the 0.5 s horizon of 0.99 at 200 Hz; n_steps 512 (1 s of each robot per update).
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 50.0      # the fuzzy law commands up to 46.7 N: the residual can override it
    control_freq: 500.0
    cost_shape: log
    error_scale: 0.00005
    action_cost: 0.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 10
    obs_history: 10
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
  n_timesteps: !!float 6e6
  policy: MlpPolicy
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 512
  batch_size: 512
  n_epochs: 10
  gamma: 0.996
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"
