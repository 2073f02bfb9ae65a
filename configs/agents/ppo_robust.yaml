# Residual PPO trained under randomised servo-loop perturbations (issue #15), rl-baselines3-zoo format.
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust.yaml
# Per episode and per robot (seeded, drawn at reset, run inside the compiled servo loop), uniform: actuator
# lag 0-20 ms, measurement and command delay 0-10 ms each, measurement noise 0-1 mm / 0-0.025 m/s, actuator
# noise 0-10 N, three 0.1 s platform pushes of 0-15 N, masses and viscous friction +-30 % (the lower halves
# or so of the robustness grid's ranges, configs/robustness/default.yaml). All at once, so an episode is
# harder than a grid point. A first run over the grid's whole ranges (lag to 50 ms, delays to 40 ms, ...)
# made things worse than the fuzzy law alone after 1M steps (validation RMSE 65-80 mm against 48 mm): most
# of its episodes cannot be saved, and the agent learned nothing useful from them. The agent sees its previous action (history under delay) and has 50 N per unit
# (the fuzzy law commands up to 46.7 N: the residual can override it). Selection on the validation
# trajectories under the same randomisation.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 50.0
    control_freq: 200.0       # 5 ms per decision: damping the fuzzy loop's 16 Hz limit cycle needs a fast residual
    cost_shape: log           # the reward of the ablation's best arm, explicit (so this file does not follow v1's defaults)
    error_scale: 0.00005
    action_cost: 0.0
    obs_previous_action: true
    pushes: {count: 3, duration: 0.1}
    randomize:
      actuator_lag: [0.0, 0.02]
      meas_delay: [0.0, 0.01]
      command_delay: [0.0, 0.01]
      meas_noise_position: [0.0, 0.001]
      meas_noise_velocity: [0.0, 0.025]
      actuator_noise: [0.0, 10.0]
      push_force: [0.0, 15.0]
      m_c: 0.3
      m_L: 0.3
      m_MP: 0.3
      viscous_friction: 0.3
  n_envs: 16
  n_timesteps: !!float 3e6
  policy: MlpPolicy
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
