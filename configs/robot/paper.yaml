# The paper's robot (RobotParams()), SI units. See pdr_gym/params.py for how the
# geometry was fitted to Table 1; masses and drive are pdr-gym's documented choices.
R: 0.1763525753          # m, base radius (R - r = 0.1363525753 m fitted)
r: 0.04                  # m, platform radius (drawing only; only R - r enters the model)
L: 0.2915938629          # m, link length (fitted)
l: -0.0979832785         # m, carriage link-sphere height at d = 0 (fitted)
m_c: 0.5                 # kg, each carriage
m_L: 0.1                 # kg, each of the six links
m_MP: 0.3                # kg, moving platform
g: 9.81                  # m/s^2, along -z
viscous_friction: 20.0   # N s/m, each carriage
coulomb_friction: 0.0    # N
coulomb_velocity_eps: 0.001  # m/s, smoothing of the Coulomb term
force_limit: 100.0       # N, actuator saturation
d_min: -0.60             # m, carriage travel
d_max: 0.05              # m
