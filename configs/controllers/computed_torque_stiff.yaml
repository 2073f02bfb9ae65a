# Computed-torque control at twice the default bandwidth (issue #15; chosen on the robustness sweep's validation
# trajectories, docs/robustness/validation/ct_modes_stiff.md). Use: gym.make(..., baseline="computed_torque",
# baseline_kwargs={"kp": 3600.0, "kd": 120.0}). Robustness leaderboard (test): 0.856 overall against 0.678 for the
# default gains; 1.0 under mismatch, noise and 0-50 ms of actuator lag, pushes 0.857, but delay 0.279 (0.442).
# Q = ID(d, d_dot, d_ref_ddot + kp e + kd e_dot) - F_friction_model(d_dot)
kp: 3600.0            # 1/s^2  (natural frequency 60 rad/s)
kd: 120.0             # 1/s    (damping ratio 1)
friction_compensation: true
reference_delay: 0.0      # s: the feedback compares the measurement with the reference this long ago; "measured": the measurement's age (timestamp)
