# Residual PPO for the robustness leaderboard, sixth design: ppo_robust_v5_damped_wide.yaml with the pseudo-Huber cost (issue #15).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v6_damped_huber_wide.yaml
# On validation the v5 agents, learning on top of the fixed damping term K (v_ref - v), improved the nominal
# error (1.04 -> 0.07 mm) and pushes (0.71 -> 0.92) over the term alone but lost lag (0.51 -> 0.36). The log cost
# explains the trade: log(1 + mean(e^2) / (0.05 mm)^2), capped at max_step_cost 10, charges 8.2 a step for a 3 mm
# error (a success) and 10 for anything above 7.5 mm (a failure), while taking a nominal step from 0.1 to 0.07 mm
# saves 0.5: the agent buys nominal accuracy with the perturbed episodes. The pseudo-Huber cost
# sqrt(1 + mean(e^2) / (0.5 mm)^2) - 1 charges 0.02 / 0.01 for those nominal steps, 5.1 for 3 mm and the cap from
# 5.5 mm on (the leaderboard's 5 mm threshold): what is worth learning is staying under the threshold.
# Everything else as in ppo_robust_v5_damped_wide.yaml (lag drawn in 0-50 ms, as ppo_robust_v5_damped_wide.yaml).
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
    residual_damping: 150.0   # N s/m
    pushes: {count: 3, duration: 0.1}
    randomize_mode: one
    randomize:
      actuator_lag: [0.0, 0.05]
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
