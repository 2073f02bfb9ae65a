# Reproduce: pdr-train --algo td3 --env PDR-Track-v0 --seed 2 -conf /work/main/logs/protocol/residual/td3/PDR-Track-v0_3/config.yml
algo: td3
env: PDR-Track-v0
seed: 2
n_timesteps: 300000
n_envs: 4
env_kwargs:
  trajectory: random
PDR-Track-v0:
  learning_rate: 0.001
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  train_freq: 1
  gradient_steps: 1
  replay_buffer_class: null
  replay_buffer_kwargs: null
  optimize_memory_usage: false
  n_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  stats_window_size: 100
  policy_kwargs: dict(net_arch=[64, 64])
  env_kwargs:
    trajectory: random
  n_envs: 4
  n_timesteps: 300000.0
  policy: MlpPolicy
  normalize: false
  noise_type: normal
  noise_std: 0.1
run:
  conf_file: /tmp/snap/pdr_gym/configs/agents/td3.yaml
  trained_agent: null
  residual_init: zero
  command:
  - pdr-train
  - --algo
  - td3
  - --seed
  - '2'
  - --eval-freq
  - '10000'
  - --verbose
  - '0'
  - -f
  - /work/main/logs/protocol/residual
  cli_args:
    algo: td3
    env: PDR-Track-v0
    n_timesteps: null
    seed: 2
    env_kwargs: {}
    conf_file: null
    eval_freq: 10000
    eval_episodes: 20
    save_freq: -1
    log_folder: /work/main/logs/protocol/residual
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
  started: 2026-12-15T09:09:04+0000
