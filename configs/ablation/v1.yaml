# The ablation study of issue #14 (pdr-ablate configs/ablation/v1.yaml -f logs/ablation --workers 2).
# Residual PPO (configs/agents/ppo.yaml) on PDR-Track-v0 with explicit options, 1M steps per run (each run's
# model: its best on the validation trajectories, evaluated every 50k steps on 20 of them). One factor at a
# time: from v0 towards the candidate task "v1a", and from v1a away again. Which arm wins is read on the
# validation column only; PDR-Track-v1's defaults (pdr_gym.envs.ENV_VERSIONS) are the chosen arm's options.
description: residual PPO, reward / observation / rate / residual-scale ablation (issue 14)
algo: ppo
env: PDR-Track-v0
n_timesteps: 1000000
seeds: [0, 1, 2]
eval_freq: 50000
eval_episodes: 20
reference: v1a
arms:
  v0:
    factor: baseline
    change: "PDR-Track-v0 as it is (10 N, 0.01 mean(a^2), e / 5 mm)"
    env_kwargs: {residual_scale: null}
  scale30:
    factor: residual scale
    change: "v0 with 30 N per action unit"
    env_kwargs: {residual_scale: 30}
  ac0:
    factor: action cost
    change: "v0 without the action cost"
    env_kwargs: {action_cost: 0.0}
  es1:
    factor: error scale
    change: "v0 with error_scale 1 mm"
    env_kwargs: {error_scale: 0.001}
  v1a:
    factor: candidate
    change: "30 N, no action cost, error_scale 1 mm"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001}
  v1a_prev:
    factor: observation
    change: "v1a + the previous action in the observation"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, obs_previous_action: true}
  v1a_log:
    factor: cost shape
    change: "v1a with log(1 + e^2 / (0.05 mm)^2)"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.00005, cost_shape: log}
  v1a_huber:
    factor: cost shape
    change: "v1a with pseudo-Huber, 0.05 mm"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.00005, cost_shape: huber}
  v1a_es02:
    factor: error scale
    change: "v1a with error_scale 0.2 mm (quadratic)"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.0002}
  v1a_ac:
    factor: action cost
    change: "v1a with v0's 0.01 mean(a^2)"
    env_kwargs: {residual_scale: 30, action_cost: 0.01, error_scale: 0.001}
  v1a_rate:
    factor: action cost
    change: "v1a + 0.1 mean((a - a_prev)^2)"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, action_rate_cost: 0.1}
  v1a_200hz:
    factor: agent rate
    change: "v1a at 200 Hz (same steps: half the simulated time)"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, control_freq: 200}
  v1a_500hz:
    factor: agent rate
    change: "v1a at 500 Hz (same steps: a fifth of the simulated time)"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, control_freq: 500}
  v1a_s20:
    factor: residual scale
    change: "v1a with 20 N"
    env_kwargs: {residual_scale: 20, action_cost: 0.0, error_scale: 0.001}
  v1a_s50:
    factor: residual scale
    change: "v1a with 50 N"
    env_kwargs: {residual_scale: 50, action_cost: 0.0, error_scale: 0.001}
  # second round, from the first round's best (v1a_log) along the next best factor (the agent's rate)
  v1a_log_200hz:
    factor: agent rate (log cost)
    change: "v1a_log at 200 Hz"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.00005, cost_shape: log, control_freq: 200}
  v1a_log_500hz:
    factor: agent rate (log cost)
    change: "v1a_log at 500 Hz"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.00005, cost_shape: log, control_freq: 500}
  # third round: the factors round one left out (the observation's error integral and reference preview, the
  # action cost on the deviation from a slow mean), one at a time from v1a as in round one
  v1a_mean:
    factor: action cost
    change: "v1a + 0.1 mean((a - slow mean)^2), tau 0.1 s"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, action_mean_cost: 0.1, action_mean_tau: 0.1}
  v1a_int:
    factor: observation
    change: "v1a + the error integral in the observation"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, obs_error_integral: true}
  v1a_preview:
    factor: observation
    change: "v1a + the reference accelerations 1-3 steps ahead"
    env_kwargs: {residual_scale: 30, action_cost: 0.0, error_scale: 0.001, obs_reference_preview: 3}
