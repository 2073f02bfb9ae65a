# Reproduce: pdr-train --algo ppo --env PDR-Track-v1 --seed 0 -conf /work/main/logs/robust_v17/ppo_robust_v17_bandwidth_observed_g995/ppo/PDR-Track-v1_1/config.yml
algo: ppo
env: PDR-Track-v1
seed: 0
n_timesteps: 8000000
n_envs: 16
env_kwargs:
  residual_scale: 30.0
  action_cost: 0.3
  cost_shape: huber
  error_scale: 0.0005
  control_freq: 200.0
  trajectory: random
  baseline: computed_torque
  baseline_kwargs:
    kp: 3600.0
    kd: 120.0
  action_mode: bandwidth
  bandwidth_ratio: 2.0
  bandwidth_tau: 0.05
  bandwidth_start: -1.0
  obs_measured: true
  obs_previous_action: true
  obs_error_integral: true
  obs_reference_preview: 4
  obs_history: 4
  obs_bandwidth: true
  pushes:
    count: 3
    duration: 0.1
  randomize_mode: one
  randomize:
    actuator_lag:
    - 0.0
    - 0.05
    meas_delay:
    - 0.0
    - 0.04
    command_delay:
    - 0.0
    - 0.04
    meas_noise_position:
    - 0.0
    - 0.002
    meas_noise_velocity:
    - 0.0
    - 0.05
    actuator_noise:
    - 0.0
    - 20.0
    push_force:
    - 0.0
    - 30.0
    m_c: 0.5
    m_L: 0.5
    m_MP: 0.5
    viscous_friction: 0.5
PDR-Track-v1:
  learning_rate: lin_3e-4
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: null
  normalize_advantage: true
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: true
  sde_sample_freq: -1
  rollout_buffer_class: null
  rollout_buffer_kwargs: null
  target_kl: null
  stats_window_size: 100
  policy_kwargs: dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-2.0,
    ortho_init=False)
  env_kwargs:
    residual_scale: 30.0
    action_cost: 0.3
    cost_shape: huber
    error_scale: 0.0005
    control_freq: 200.0
    trajectory: random
    baseline: computed_torque
    baseline_kwargs:
      kp: 3600.0
      kd: 120.0
    action_mode: bandwidth
    bandwidth_ratio: 2.0
    bandwidth_tau: 0.05
    bandwidth_start: -1.0
    obs_measured: true
    obs_previous_action: true
    obs_error_integral: true
    obs_reference_preview: 4
    obs_history: 4
    obs_bandwidth: true
    pushes:
      count: 3
      duration: 0.1
    randomize_mode: one
    randomize:
      actuator_lag:
      - 0.0
      - 0.05
      meas_delay:
      - 0.0
      - 0.04
      command_delay:
      - 0.0
      - 0.04
      meas_noise_position:
      - 0.0
      - 0.002
      meas_noise_velocity:
      - 0.0
      - 0.05
      actuator_noise:
      - 0.0
      - 20.0
      push_force:
      - 0.0
      - 30.0
      m_c: 0.5
      m_L: 0.5
      m_MP: 0.5
      viscous_friction: 0.5
  n_envs: 16
  n_timesteps: 8000000.0
  policy: MlpPolicy
  normalize: '{''norm_obs'': True, ''norm_reward'': True}'
run:
  conf_file: pdr_gym/configs/agents/ppo_robust_v17_bandwidth_observed_g995.yaml
  trained_agent: null
  residual_init: zero
  command:
  - pdr-train
  - --algo
  - ppo
  - --env
  - PDR-Track-v1
  - -conf
  - pdr_gym/configs/agents/ppo_robust_v17_bandwidth_observed_g995.yaml
  - --seed
  - '0'
  - --eval-freq
  - '500000'
  - -f
  - /work/main/logs/robust_v17/ppo_robust_v17_bandwidth_observed_g995
  cli_args:
    algo: ppo
    env: PDR-Track-v1
    n_timesteps: null
    seed: 0
    env_kwargs: {}
    conf_file: pdr_gym/configs/agents/ppo_robust_v17_bandwidth_observed_g995.yaml
    eval_freq: 500000
    eval_episodes: 20
    save_freq: -1
    log_folder: /work/main/logs/robust_v17/ppo_robust_v17_bandwidth_observed_g995
    tensorboard_log: ''
    n_envs: null
    progress: false
    device: auto
    num_threads: 1
    trained_agent: ''
    resume: ''
    verbose: 1
    residual_init: zero
  versions:
    python: 3.11.7
    pdr_gym: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    numpy: 2.4.6
    platform: Linux-6.18.44-fc-v2771-x86_64-with-glibc2.36
  started: 2026-12-16T11:07:57+0000
