# ct_stiff's zero policy (docs/robustness/ct_stiff/) with computed torque's default gains and the measurement's timestamp
# (reference_delay: measured); made by copying ct_stiff/{model.zip,vecnormalize.pkl} and editing this file's baseline_kwargs
PDR-Track-v1:
  batch_size: 512
  clip_range: 0.2
  clip_range_vf: null
  ent_coef: 0.0
  env_kwargs:
    action_cost: 0.0
    baseline: computed_torque
    control_freq: 200.0
    cost_shape: huber
    error_scale: 0.0005
    obs_error_integral: true
    obs_history: 4
    obs_measured: true
    obs_previous_action: true
    obs_reference_preview: 4
    pushes:
      count: 3
      duration: 0.1
    randomize:
      actuator_lag:
      - 0.0
      - 0.05
      actuator_noise:
      - 0.0
      - 20.0
      command_delay:
      - 0.0
      - 0.04
      m_L: 0.5
      m_MP: 0.5
      m_c: 0.5
      meas_delay:
      - 0.0
      - 0.04
      meas_noise_position:
      - 0.0
      - 0.002
      meas_noise_velocity:
      - 0.0
      - 0.05
      push_force:
      - 0.0
      - 30.0
      viscous_friction: 0.5
    randomize_mode: one
    residual_scale: 20.0
    trajectory: random
    baseline_kwargs:
      kp: 900.0
      kd: 60.0
      reference_delay: measured
  gae_lambda: 0.95
  gamma: 0.99
  learning_rate: lin_3e-4
  max_grad_norm: 0.5
  n_envs: 16
  n_epochs: 10
  n_steps: 256
  n_timesteps: 8000000.0
  normalize: '{''norm_obs'': True, ''norm_reward'': True}'
  normalize_advantage: true
  policy: MlpPolicy
  policy_kwargs: dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)
  rollout_buffer_class: null
  rollout_buffer_kwargs: null
  sde_sample_freq: -1
  stats_window_size: 100
  target_kl: null
  use_sde: false
  vf_coef: 0.5
algo: ppo
env: PDR-Track-v1
env_kwargs:
  action_cost: 0.0
  baseline: computed_torque
  baseline_kwargs:
    kp: 900.0
    kd: 60.0
    reference_delay: measured
  control_freq: 200.0
  cost_shape: huber
  error_scale: 0.0005
  obs_error_integral: true
  obs_history: 4
  obs_measured: true
  obs_previous_action: true
  obs_reference_preview: 4
  pushes:
    count: 3
    duration: 0.1
  randomize:
    actuator_lag:
    - 0.0
    - 0.05
    actuator_noise:
    - 0.0
    - 20.0
    command_delay:
    - 0.0
    - 0.04
    m_L: 0.5
    m_MP: 0.5
    m_c: 0.5
    meas_delay:
    - 0.0
    - 0.04
    meas_noise_position:
    - 0.0
    - 0.002
    meas_noise_velocity:
    - 0.0
    - 0.05
    push_force:
    - 0.0
    - 30.0
    viscous_friction: 0.5
  randomize_mode: one
  residual_scale: 20.0
  trajectory: random
n_envs: 16
n_timesteps: 8000000
run:
  cli_args:
    algo: ppo
    conf_file: pdr_gym/configs/agents/ppo_robust_v7_ct20.yaml
    device: auto
    env: PDR-Track-v1
    env_kwargs: {}
    eval_episodes: 20
    eval_freq: 500000
    log_folder: /work/main/logs/robust_v7_ct20
    n_envs: null
    n_timesteps: null
    num_threads: 1
    progress: false
    residual_init: zero
    resume: ''
    save_freq: -1
    seed: 0
    tensorboard_log: ''
    trained_agent: ''
    verbose: 1
  command:
  - pdr-train
  - --algo
  - ppo
  - --env
  - PDR-Track-v1
  - -conf
  - pdr_gym/configs/agents/ppo_robust_v7_ct20.yaml
  - --seed
  - '0'
  - --eval-freq
  - '500000'
  - -f
  - /work/main/logs/robust_v7_ct20
  conf_file: pdr_gym/configs/agents/ppo_robust_v7_ct20.yaml
  residual_init: zero
  started: 2026-12-15T20:18:21+0000
  trained_agent: null
  versions:
    gymnasium: 1.4.0
    numpy: 2.4.6
    pdr_gym: 0.1.0
    platform: Linux-6.18.44-fc-v1782-x86_64-with-glibc2.36
    python: 3.11.7
    stable_baselines3: 2.9.2
    torch: 2.13.0+cpu
seed: 0
