"""Training and evaluation scripts for pdr-gym (Stable-Baselines3, rl-baselines3-zoo conventions).

The command lines (console scripts in pyproject.toml; ``python -m pdr_gym.agents.<module>`` too):

* :mod:`pdr_gym.agents.train` (``pdr-train``), :mod:`pdr_gym.agents.tune` (``pdr-tune``),
  :mod:`pdr_gym.agents.sweep` (``pdr-sweep``), :mod:`pdr_gym.agents.evaluate` (``pdr-eval``),
  :mod:`pdr_gym.agents.results` (``pdr-results``), :mod:`pdr_gym.agents.robustness` (``pdr-robustness``),
  :mod:`pdr_gym.agents.adapt` (``pdr-adapt``: the student of a privileged teacher, :mod:`pdr_gym.adaptation`).

Their spine:

* :mod:`pdr_gym.agents.cli`: the shared options (``--algo``, ``--env``, ``--env-kwargs``, ``-o``, ...) and the
  one ``main`` wrapper (``<prog>: error: ...``, exit status 2);
* :mod:`pdr_gym.agents.experiment`: one training run (hyperparameters, environments, model, callbacks, learn,
  save), used by ``pdr-train`` (so by every ``pdr-sweep`` job) and by every ``pdr-tune`` trial;
* :mod:`pdr_gym.agents.common`: hyperparameter files, environment construction, file layout of a run;
* :mod:`pdr_gym.agents.callbacks`: evaluation on the validation trajectories during training;
* :mod:`pdr_gym.agents.evaluation`: episodes of baselines and agents (what every tool reports with);
* :mod:`pdr_gym.agents.residual`: zero initialisation of the residual policy's output layer;
* :mod:`pdr_gym.agents.storage`: the Optuna database of ``pdr-tune`` and ``pdr-sweep``.

By concern: ``tune_space`` / ``tune_report`` (search space, results of a study), ``sweep_queue`` /
``sweep_jobs`` / ``sweep_table`` (the jobs in the study, running them, the table), ``robustness_grid`` /
``robustness_scores`` / ``robustness_leaderboard`` / ``robustness_plots``; ``stats``, ``plots``.
"""
