# PDR-Track-v0 options (pdr_gym.envs.config.EnvConfig); these are the defaults of gym.make("PDR-Track-v0").
# Load with EnvConfig.from_yaml("configs/env/default.yaml", **overrides). SI units.
params: null                 # RobotParams fields, a YAML path, or null for the paper's robot (configs/robot/paper.yaml)
model_params: null           # the baseline's model of the robot (PD, computed torque); null: the same as params
baseline: fuzzy              # fuzzy | pd | computed_torque | null (plain RL on forces)
baseline_kwargs: null        # the baseline's options, as in configs/controllers/<name>.yaml
trajectory: paper            # paper (Table 1) | random (seeded random via points)
n_via_points: 5              # random via points after the home pose
trajectory_seeds: null       # fixed trajectory seeds cycled at each reset (held-out evaluation set)
segment_time: 1.0            # s, duration of each quintic segment (the paper gives none)
sim_freq: 1000.0             # Hz, plant (RK4) and baseline rate
control_freq: 100.0          # Hz, agent rate; sim_freq / control_freq must be an integer
integrator: rk4              # rk4 | euler (semi-implicit): the plant integrator
integrator_substeps: 1       # integrator steps per plant (controller) step
residual_scale: null         # N per action unit; null: 10 N with a baseline, the force limit without
error_scale: 0.005           # m, tracking error that costs 1 per step
action_cost: 0.01            # weight of mean(action^2)
max_step_cost: 10.0          # cap of the per-step tracking cost
termination_penalty: 500.0   # charged once on termination: max_step_cost / (1 - 0.98), so failing never pays
randomize: null              # e.g. {m_MP: 0.3, viscous_friction: 0.2}: uniform +-fraction per episode
obs_noise_position: 0.0      # m, std of the agent's position measurement noise
obs_noise_velocity: 0.0      # m/s
action_delay: 0              # agent steps
min_elevation: 0.1           # singularity threshold on the smallest leg elevation (sine of the link angle)
# servo-loop perturbations (what the baseline controller measures and what the actuator does)
meas_noise_position: 0.0     # m, std of the controller's position measurement noise (per plant step)
meas_noise_velocity: 0.0     # m/s
meas_filter_cutoff: 0.0      # Hz, first-order low-pass filter on the measurement; 0 = off
meas_delay: 0.0              # s, measurement delay (rounded to plant steps)
command_delay: 0.0           # s, actuator command delay (rounded to plant steps)
actuator_noise: 0.0          # N, std of additive actuator force noise (per plant step)
actuator_lag: 0.0            # s, first-order actuator response time constant; 0 = ideal
pushes: null                 # e.g. {count: 3, force: 5.0, duration: 0.1}: random platform pushes (N, s) per episode
# reward and observation options (PDR-Track-v1 sets them; see pdr_gym.envs.ENV_VERSIONS)
action_rate_cost: 0.0        # weight of mean((action - previous action)^2)
cost_shape: quadratic        # quadratic | log | huber: the tracking cost f(m), m = mean(e^2) / error_scale^2
obs_previous_action: false   # append the previous action (3 entries) to the observation
obs_measured: false          # the agent observes the servo's measurement (delay, filter, noise) instead of the true state
obs_error_integral: false    # append the observed error's integral since the reset (m s / (error_scale x 1 s))
obs_reference_preview: 0     # append the reference accelerations 1..k agent steps ahead (m/s^2 / 3 m/s^2)
obs_history: 0               # append the k observations before (error and velocity blocks) with the actions taken on them
obs_perturbation: false      # append this episode's perturbations (privileged: an oracle for teachers; true, or a list of names)
action_mean_cost: 0.0        # weight of mean((action - a_bar)^2), a_bar the exponential mean of the actions before
action_mean_tau: 0.1         # s, time constant of a_bar
residual_damping: 0.0        # N s/m: K (v_ref - v) from the observed velocities added to the residual force (a fixed linear term)
servo_start: unloaded        # unloaded | holding: the command delay line and the actuator lag start at 0 N, or at the force holding the robot at rest
action_mode: force           # force | bandwidth: the action is the residual force, or scales each joint's feedback bandwidth (kp s^2, kd s)
bandwidth_ratio: 3.0         # action_mode bandwidth: s = bandwidth_ratio ** action, in [1 / ratio, ratio]
bandwidth_tau: 0.0           # s, action_mode bandwidth: low-pass of ln s at the agent's rate (0: none)
bandwidth_start: 0.0         # action_mode bandwidth: s = ratio ** bandwidth_start at each reset
obs_bandwidth: false         # action_mode bandwidth: append ln s / ln ratio per joint (the bandwidth state) to the observation
obs_startup: 0               # append the velocity errors of the episode's first k agent steps, held for the episode
obs_measurement_age: false   # append the measurement's age from its timestamp (the measurement delay), in 10 ms
randomize_mode: all          # all | one: every randomize entry each episode, or one of them (or none) chosen uniformly
