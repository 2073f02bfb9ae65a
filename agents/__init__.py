"""Training and evaluation scripts for pdr-gym (Stable-Baselines3, rl-baselines3-zoo conventions).

* :mod:`pdr_gym.agents.train`: the ``pdr-train`` command line (``python -m pdr_gym.agents.train --algo ppo``).
* :mod:`pdr_gym.agents.residual`: zero initialisation of the residual policy's output layer.
* :mod:`pdr_gym.agents.common`: hyperparameter files, environment construction, file layout of a run.
"""
