# Residual PPO for the robustness leaderboard, second design (issue #15), rl-baselines3-zoo format.
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v2.yaml
# What changed against ppo_robust.yaml (the first try, shipped as ppo_residual_robust):
#  - the agent observes what the servo measures (obs_measured): under measurement delay and noise it sees the
#    delayed, noisy samples the fuzzy law in the loop sees, not the true state. The first try saw the true state,
#    which a real servo does not offer (and which made its measurement-noise and delay scores an oracle's);
#  - one perturbation an episode (randomize_mode: one), each over the leaderboard grid's whole range
#    (configs/robustness/default.yaml), plus nominal episodes: 11 entries + nominal, 1/12 each. The first try drew
#    all of them at once over the grids' lower halves, so most episodes were harder than any grid point;
#  - history and anticipation: the previous action, the error integral and 4 reference accelerations ahead
#    (20 ms at 200 Hz: a command delay or an actuator lag can be led);
#  - gamma 0.99 (0.5 s at 200 Hz: the 16 Hz limit cycle's damping pays off over several periods).
# Selection on the validation trajectories under the same randomisation.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 50.0      # the fuzzy law commands up to 46.7 N: the residual can override it
    control_freq: 200.0
    cost_shape: log
    error_scale: 0.00005
    action_cost: 0.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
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
  n_timesteps: !!float 1e7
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
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
