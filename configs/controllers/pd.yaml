# PD control with model gravity compensation (pdr_gym.controllers.PDController).
# Q = kp (d_ref - d) + kd (d_ref_dot - d_dot) + G(d)
kp: 2500.0            # N/m, scalar or [k1, k2, k3]
kd: 50.0              # N s/m
gravity_compensation: true
reference_delay: 0.0      # s: the feedback compares the measurement with the reference this long ago; "measured": the measurement's age (timestamp)
