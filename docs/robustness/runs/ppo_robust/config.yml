# Reproduce: pdr-train --algo ppo --env PDR-Track-v1 --seed 0 -conf /work/main/logs/robust/ppo/PDR-Track-v1_1/config.yml
algo: ppo
env: PDR-Track-v1
seed: 0
n_timesteps: 3000000
n_envs: 16
env_kwargs:
  residual_scale: 50.0
  error_scale: 5.0e-05
  action_cost: 0.0
  action_rate_cost: 0.0
  cost_shape: log
  obs_previous_action: true
  trajectory: random
  control_freq: 200.0
  pushes:
    count: 3
    duration: 0.1
  randomize:
    actuator_lag:
    - 0.0
    - 0.02
    meas_delay:
    - 0.0
    - 0.01
    command_delay:
    - 0.0
    - 0.01
    meas_noise_position:
    - 0.0
    - 0.001
    meas_noise_velocity:
    - 0.0
    - 0.025
    actuator_noise:
    - 0.0
    - 10.0
    push_force:
    - 0.0
    - 15.0
    m_c: 0.3
    m_L: 0.3
    m_MP: 0.3
    viscous_friction: 0.3
PDR-Track-v1:
  learning_rate: lin_3e-4
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  clip_range_vf: null
  normalize_advantage: true
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  use_sde: false
  sde_sample_freq: -1
  rollout_buffer_class: null
  rollout_buffer_kwargs: null
  target_kl: null
  stats_window_size: 100
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)
  env_kwargs:
    residual_scale: 50.0
    error_scale: 5.0e-05
    action_cost: 0.0
    action_rate_cost: 0.0
    cost_shape: log
    obs_previous_action: true
    trajectory: random
    control_freq: 200.0
    pushes:
      count: 3
      duration: 0.1
    randomize:
      actuator_lag:
      - 0.0
      - 0.02
      meas_delay:
      - 0.0
      - 0.01
      command_delay:
      - 0.0
      - 0.01
      meas_noise_position:
      - 0.0
      - 0.001
      meas_noise_velocity:
      - 0.0
      - 0.025
      actuator_noise:
      - 0.0
      - 10.0
      push_force:
      - 0.0
      - 15.0
      m_c: 0.3
      m_L: 0.3
      m_MP: 0.3
      viscous_friction: 0.3
  n_envs: 16
  n_timesteps: 3000000.0
  policy: MlpPolicy
  normalize: '{''norm_obs'': True, ''norm_reward'': True}'
run:
  conf_file: /tmp/snap3/pdr_gym/configs/agents/ppo_robust.yaml
  trained_agent: null
  residual_init: zero
  command:
  - pdr-train
  - --algo
  - ppo
  - --env
  - PDR-Track-v1
  - -conf
  - /tmp/snap3/pdr_gym/configs/agents/ppo_robust.yaml
  - --seed
  - '0'
  - -f
  - /work/main/logs/robust
  - --eval-freq
  - '100000'
  - --eval-episodes
  - '20'
  - --verbose
  - '0'
  cli_args:
    algo: ppo
    env: PDR-Track-v1
    n_timesteps: null
    seed: 0
    env_kwargs: {}
    conf_file: /tmp/snap3/pdr_gym/configs/agents/ppo_robust.yaml
    eval_freq: 100000
    eval_episodes: 20
    save_freq: -1
    log_folder: /work/main/logs/robust
    tensorboard_log: ''
    n_envs: null
    progress: false
    device: auto
    num_threads: 1
    trained_agent: ''
    resume: ''
    verbose: 0
    residual_init: zero
  versions:
    python: 3.11.7
    pdr_gym: 0.1.0
    stable_baselines3: 2.9.2
    torch: 2.13.0+cpu
    gymnasium: 1.4.0
    numpy: 2.4.6
    platform: Linux-6.18.44-fc-v1782-x86_64-with-glibc2.36
  started: 2026-12-15T12:09:38+0000
  resumed:
  - command:
    - pdr-train
    - --resume
    - /work/main/logs/robust/ppo/PDR-Track-v1_1
    - -n
    - '5000000'
    - --verbose
    - '0'
    model: /work/main/logs/robust/ppo/PDR-Track-v1_1/PDR-Track-v1.zip
    started: 2026-12-15T12:16:54+0000
    versions:
      python: 3.11.7
      pdr_gym: 0.1.0
      stable_baselines3: 2.9.2
      torch: 2.13.0+cpu
      gymnasium: 1.4.0
      numpy: 2.4.6
      platform: Linux-6.18.44-fc-v1782-x86_64-with-glibc2.36
