# Residual PPO for the robustness leaderboard, nineteenth design (issue #15): v18 with a timestamped measurement.
# Base: ppo_robust_v18_startup.yaml.
# Usage: python docs/robustness/delay_supervisor/distill.py <folder> [seed] --config configs/agents/ppo_robust_v19_timestamped.yaml
#    (DAgger from docs/robustness/delay_supervisor/supervisor.py --timestamped), or pdr-train --algo ppo --env PDR-Track-v1 -conf this file
# Why: a measurement delay d makes computed torque compare x(t - d) with r(t), an error of about v_ref d that no gain
# removes; told d, the feedback compares it with r(t - d) and the default gains hold 0-28 ms on every validation
# trajectory (docs/robustness/delay_compensation/). A real servo bus stamps its samples, so the measurement's age is
# known: the baseline's reference_delay "measured" uses it and obs_measurement_age shows it to the policy (neither
# reveals a command delay, an actuator lag or anything else; obs_perturbation stays the oracle).
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 3600.0, kd: 120.0, reference_delay: measured}  # the feedback's reference as old as the measurement
    action_mode: bandwidth    # the action scales each joint's feedback bandwidth: kp s^2, kd s, s = 2 ** a
    bandwidth_ratio: 2.0      # s in [1/2, 2]: kp from 900 to 14400 1/s^2, kd from 60 to 240 1/s
    bandwidth_tau: 0.05      # s: ln s follows the action's through a first-order low-pass
    bandwidth_start: -1.0     # each episode starts at s = 1/2 (kp 900, kd 60)
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 0.3          # x mean(a^2): a = 0 is the baseline's own gains
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 4
    obs_bandwidth: true       # observe ln s / ln ratio per joint (the low-pass's state)
    obs_startup: 12           # hold the velocity errors of the first 12 agent steps (60 ms) in the observation
    obs_measurement_age: true  # the measurement's age from its timestamp (10 ms units)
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
  use_sde: true              # gSDE (Raffin et al. 2021): exploration noise a function of the state, its matrix
  sde_sample_freq: -1         # resampled once per rollout (256 agent steps): noise held in time, not averaged away
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0, ortho_init=False)"
