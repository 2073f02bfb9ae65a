# Residual PPO for the robustness leaderboard, thirteenth design (issue #15): v11's recipe
# (ppo_robust_v11_ctstiff20_ac10.yaml) with a variable-impedance action instead of a residual force:
# action_mode "bandwidth", each joint's feedback bandwidth of the computed-torque baseline (kp 3600, kd 120) scaled
# by s = 3 ** a (gains kp s^2, kd s), action cost 0.3 (v11: a 20 N residual force, cost 1.0).
# Usage: pdr-train --algo ppo --env PDR-Track-v1 -conf configs/agents/ppo_robust_v13_bandwidth.yaml
# Why: the delay category is a trade of push stiffness against delay margin that no fixed gain wins (validation,
# zero policies: kp 3600 / kd 120 pushes 0.855, delay 0.268, unstable from a 12 ms command delay; kp 900 / kd 60,
# s = 0.5, delay 0.436, pushes 0.291), and a force residual that should soften the stiff loop under a delay has to
# cancel about M (2700 e + 60 e') exactly; v10 told the delay (obs_perturbation) did no better (0.255). Here
# softening is one number per joint: the policy has to recognise a delay (the start's free fall, the loop's
# oscillation) and hold s low, which its previous actions in the observation let it remember.
PDR-Track-v1:
  env_kwargs:
    trajectory: random
    baseline: computed_torque
    baseline_kwargs: {kp: 3600.0, kd: 120.0}
    action_mode: bandwidth    # the action scales each joint's feedback bandwidth: kp s^2, kd s, s = 3 ** a
    bandwidth_ratio: 3.0      # s in [1/3, 3]: kp from 400 to 32400 1/s^2, kd from 40 to 360 1/s
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005       # m (0.5 mm)
    action_cost: 0.3          # x mean(a^2): a = 0 is the baseline's own gains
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
