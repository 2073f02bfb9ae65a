# Residual PPO for the robustness leaderboard, fourth design: the v3_narrow agent with a cost that grows with the
# error up to the success threshold (issue #15).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v4_huber.yaml
# What the v3 runs showed: the validation RMSE (randomised episodes) is best after 1.5-2.5M steps and then grows,
# while the training return keeps rising. v1's log cost, log(1 + mean(e^2) / (0.05 mm)^2), pays almost as much
# for halving a 0.1 mm error as for halving a 10 mm one (log 4 per halving whatever the error), so the agent spends
# its capacity on the nominal episodes and lets the perturbed ones ride the fuzzy law's limit cycle. Here the
# pseudo-Huber cost sqrt(1 + mean(e^2) / (0.5 mm)^2) - 1 grows linearly with the error from 0.5 mm on, until the
# step cost cap (max_step_cost 10) at about 5.5 mm, the leaderboard's success threshold: a limit cycle of 10 mm
# costs 500x a nominal step of 0.1 mm (log cost: 6.6x). Everything else as in ppo_robust_v3_narrow.yaml; 8M steps.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    residual_scale: 50.0      # the fuzzy law commands up to 46.7 N: the residual can override it
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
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
