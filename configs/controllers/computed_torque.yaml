# Computed-torque control (pdr_gym.controllers.ComputedTorqueController).
# Q = ID(d, d_dot, d_ref_ddot + kp e + kd e_dot) - F_friction_model(d_dot)
kp: 900.0             # 1/s^2  (natural frequency 30 rad/s)
kd: 60.0              # 1/s    (damping ratio 1)
friction_compensation: true
reference_delay: 0.0      # s: the feedback compares the measurement with the reference this long ago; "measured": the measurement's age (timestamp)
