# Residual PPO for the robustness leaderboard, third design, narrow lag and delay ranges (issue #15).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v3_narrow.yaml
# ppo_robust_v3.yaml with actuator lag drawn in 0-25 ms and each delay in 0-20 ms (half the grid's ranges): the
# hypothesis that the unsavable tail of the ranges drowns what the agent could learn on the savable part.
# The rest as in ppo_robust_v3.yaml:
# ppo_robust_v2.yaml's design (the agent observes the servo's measurement; one perturbation an episode over the
# grid's whole ranges; previous action, error integral, reference preview), 10M steps, scored on the validation
# sweep (pdr-robustness --split validation): 1.0 under model mismatch, actuator noise and pushes, 0.74 under
# measurement noise, but 0.091 under actuator lag and under delay (the fuzzy law's score: it failed from the first
# grid point). What changes here, for lag and delay:
#  - memory: the last 4 observations' error and velocity blocks and the actions taken on them (obs_history: 20 ms
#    at 200 Hz), so that the agent can tell a lagging or delayed servo from its response to its own actions;
#  - more of the episodes where that matters: the masses m_c and m_L are no longer drawn (v2 scored 1.0 under
#    mismatch; m_MP and viscous friction still are), so lag and the two delays are 3 of 10 entries + nominal;
#  - a wider network (128 x 128) and 16M steps.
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
    obs_history: 4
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
  n_timesteps: !!float 1.6e7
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
