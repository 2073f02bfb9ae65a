# The delay supervisor distilled by imitation: python docs/robustness/delay_supervisor/distill.py docs/robustness/delay_supervisor/seeds_timestamped/student_timestamped_seed4 4 --timestamped
algo: ppo
env: PDR-Track-v1
seed: 4
env_kwargs:
  trajectory: random
  baseline: computed_torque
  baseline_kwargs:
    kp: 3600.0
    kd: 120.0
    reference_delay: measured
  action_mode: bandwidth
  bandwidth_ratio: 2.0
  bandwidth_tau: 0.05
  bandwidth_start: -1.0
  control_freq: 200.0
  cost_shape: huber
  error_scale: 0.0005
  action_cost: 0.3
  obs_measured: true
  obs_previous_action: true
  obs_error_integral: true
  obs_reference_preview: 4
  obs_history: 4
  obs_bandwidth: true
  obs_startup: 12
  obs_measurement_age: true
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
