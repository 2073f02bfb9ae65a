# The default grid (configs/robustness/default.yaml) with the servo loop starting HELD (env option
# servo_start: holding): the command delay line and the actuator lag start at the force holding the robot at rest
# at its first pose, as if the servo had held that pose before t = 0. In the default grid they start at 0 N, so
# under a command delay D the robot falls for D seconds whatever the controller (2.3 mm at 24 ms, 3.1 mm at 28 ms,
# 5 mm at 37 ms: tests/test_perturbations.py), which then dominates the delay category's max errors.
# Use: pdr-robustness --conf configs/robustness/holding_start.yaml ... (scores comparable with each other, not
# with the default grid's).
# pdr-robustness sweeps (agents/robustness.py), after the dfki-ric-underactuated-lab double pendulum
# robustness benchmark. SI units (m, m/s, N, s, Hz). Every controller runs every grid point on the
# paper trajectory (Table 1) and on the first n_trajectories held-out random trajectories.
# A (grid point, trajectory) pair succeeds if the episode is not terminated (joint limit, singular
# pose, divergence) and the max |tracking error| over all joints and plant steps stays under
# success_threshold. A category's score is its fraction of successful pairs; overall = mean of the six.
success_threshold: 0.005     # m (5 mm); --threshold overrides
n_trajectories: 20           # held-out random trajectories (pdr_gym.envs.core.heldout_seeds); --n-trajectories overrides
seed: 1234                   # noise / push generators: trajectory i draws from numpy default_rng(seed + i); --seed overrides
env: {servo_start: holding}  # PDR-Track-v0 options shared by every controller (not the swept ones, not baseline/trajectory)

# 1. model mismatch: the PLANT's parameter changes, the controller's model (PD, computed torque) stays nominal.
model_mismatch:
  parameters: [m_c, m_L, m_MP, viscous_friction]     # each scaled alone (plant value = scale x nominal)
  scale: [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5]
  coulomb_friction: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]   # N, ADDED to the nominal 0 N

# 2. noise on the controller's measurement, each sweep run without and with a first-order low-pass filter
measurement_noise:
  position: [0.0, 0.0002, 0.0004, 0.0006, 0.0008, 0.001, 0.0012, 0.0014, 0.0016, 0.0018, 0.002]   # m, std
  velocity: [0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04, 0.045, 0.05]                 # m/s, std
  filter_cutoff: 50.0        # Hz

# 3. additive actuator force noise (std per plant step)
actuator_noise:
  force: [0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0]   # N

# 4. first-order actuator lag
actuator_lag:
  time_constant: [0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04, 0.045, 0.05]   # s

# 5. pure delays (rounded to plant steps of 1 ms)
delay:
  measurement: [0.0, 0.004, 0.008, 0.012, 0.016, 0.02, 0.024, 0.028, 0.032, 0.036, 0.04]   # s
  command: [0.0, 0.004, 0.008, 0.012, 0.016, 0.02, 0.024, 0.028, 0.032, 0.036, 0.04]       # s

# 6. random pushes on the platform: `count` per episode at seeded random times and directions
pushes:
  force: [0.0, 3.0, 6.0, 9.0, 12.0, 15.0, 18.0, 21.0, 24.0, 27.0, 30.0]   # N
  count: 3
  duration: 0.1              # s each
