"""Training and evaluation scripts for pdr-gym (Stable-Baselines3, rl-baselines3-zoo conventions).

* :mod:`agents.train`: the ``pdr-train`` command line (``python -m agents.train --algo ppo``).
* :mod:`agents.residual`: zero initialisation of the residual policy's output layer.
* :mod:`agents.common`: hyperparameter files, environment construction, file layout of a run.
"""
