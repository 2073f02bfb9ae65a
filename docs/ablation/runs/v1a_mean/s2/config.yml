# Reproduce: pdr-train --algo ppo --env PDR-Track-v0 --seed 2 -conf /work/main/logs/ablation/v1a_mean/s2/ppo/PDR-Track-v0_1/config.yml
algo: ppo
env: PDR-Track-v0
seed: 2
n_timesteps: 1000000
n_envs: 16
env_kwargs:
  trajectory: random
  residual_scale: 30
  action_cost: 0.0
  error_scale: 0.001
  action_mean_cost: 0.1
  action_mean_tau: 0.1
PDR-Track-v0:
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
    trajectory: random
    residual_scale: 30
    action_cost: 0.0
    error_scale: 0.001
    action_mean_cost: 0.1
    action_mean_tau: 0.1
  n_envs: 16
  n_timesteps: 1000000
  policy: MlpPolicy
  normalize: '{''norm_obs'': True, ''norm_reward'': True}'
run:
  conf_file: /tmp/snap4/pdr_gym/configs/agents/ppo.yaml
  trained_agent: null
  residual_init: zero
  command:
  - pdr-train
  - --algo
  - ppo
  - --env
  - PDR-Track-v0
  - -n
  - '1000000'
  - --seed
  - '2'
  - -f
  - /work/main/logs/ablation/v1a_mean/s2
  - --eval-freq
  - '50000'
  - --eval-episodes
  - '20'
  - --verbose
  - '0'
  - --env-kwargs
  - '{"residual_scale": 30, "action_cost": 0.0, "error_scale": 0.001, "action_mean_cost":
    0.1, "action_mean_tau": 0.1}'
  cli_args:
    algo: ppo
    env: PDR-Track-v0
    n_timesteps: 1000000
    seed: 2
    env_kwargs:
      residual_scale: 30
      action_cost: 0.0
      error_scale: 0.001
      action_mean_cost: 0.1
      action_mean_tau: 0.1
    conf_file: null
    eval_freq: 50000
    eval_episodes: 20
    save_freq: -1
    log_folder: /work/main/logs/ablation/v1a_mean/s2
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
  started: 2026-12-15T14:32:28+0000
