# PPO search space of pdr-tune (agents/tune.py). Every key not listed here keeps
# its value from the base hyperparameter file (pdr-tune -conf, default
# configs/agents/ppo.yaml), so a trial is that file with these values drawn.
#
# Keys: an algorithm argument (learning_rate, n_steps, ...) or a zoo key
# (n_envs, normalize, noise_std); policy_kwargs.<name> (net_arch as "64-64",
# activation_fn as tanh / relu / elu / leaky_relu, log_std_init, ...);
# env_kwargs.<name> (any PDR-Track-v0 option; one fixed with --env-kwargs is
# not sampled). Specs: {type: float|int, low, high, log: true|false, step},
# {type: categorical, choices: [...]}; a float with schedule: linear is written
# as the zoo's lin_<value> (linear decay to 0, as the base file does).
# Ranges: small, around the hand-tuned base config (residual RL: the policy
# refines a good controller, it does not explore from scratch).
ppo:
  learning_rate: {type: float, low: 3.0e-5, high: 1.0e-3, log: true, schedule: linear}
  n_steps: {type: categorical, choices: [64, 128, 256, 512]}     # x n_envs (16) transitions per update
  batch_size: {type: categorical, choices: [128, 256, 512, 1024]} # clipped to n_steps * n_envs
  n_epochs: {type: categorical, choices: [5, 10, 20]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99]}
  gae_lambda: {type: categorical, choices: [0.9, 0.95, 0.98]}
  clip_range: {type: categorical, choices: [0.1, 0.2, 0.3]}
  ent_coef: {type: float, low: 1.0e-8, high: 1.0e-3, log: true}
  policy_kwargs.net_arch: {type: categorical, choices: ["32-32", "64-64", "128-128"]}
  policy_kwargs.log_std_init: {type: float, low: -2.0, high: 0.0}  # exploration std e^-2..1 (x residual_scale N)
  env_kwargs.residual_scale: {type: float, low: 2.0, high: 20.0, log: true}  # N per action unit
