# A reduced pdr-robustness grid for tests and smoke runs (same keys as default.yaml): each sweep has
# its nominal point and one strong perturbation; random trajectories have 2 via points (3 s).
success_threshold: 0.005
n_trajectories: 2
seed: 1234
env: {n_via_points: 2}

model_mismatch:
  parameters: [m_c, m_L, m_MP, viscous_friction]
  scale: [1.0, 1.5]
  coulomb_friction: [0.0, 5.0]

measurement_noise:
  position: [0.0, 0.002]
  velocity: [0.0, 0.05]
  filter_cutoff: 50.0

actuator_noise:
  force: [0.0, 20.0]

actuator_lag:
  time_constant: [0.0, 0.05]

delay:
  measurement: [0.0, 0.04]
  command: [0.0, 0.04]

pushes:
  force: [0.0, 30.0]
  count: 3
  duration: 0.1
