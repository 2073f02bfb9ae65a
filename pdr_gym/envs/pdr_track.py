"""``PDR-Track-v0`` / ``PDR-Track-v1``: track quintic references with the prismatic Delta robot, on top of a baseline."""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from pdr_gym.envs.config import EnvConfig
from pdr_gym.envs.core import INFO_KEYS, OBS_CLIP, TrackingCore
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = ["PDRTrackEnv", "check_action"]

# the info entries' keys, one name each: the step's info dict is one literal of them (a dict display of seven indexed
# rows costs about 0.5 us less than a comprehension over the keys); an eighth entry fails here, at import
_K0, _K1, _K2, _K3, _K4, _K5, _K6 = INFO_KEYS


def check_action(action: Any, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """Validate an action: the right shape and finite. Returns it as float64, clipped to [-1, 1]."""
    if type(action) is np.ndarray and action.shape == shape and action.dtype.kind == "f":
        a = action.astype(np.float64)
        if np.isfinite(a).all():
            return np.minimum(np.maximum(a, -1.0, out=a), 1.0, out=a)
        raise ValueError(f"action must be finite (no NaN or inf), got {a.tolist()}")
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be a float array of shape {shape}, got {action!r}") from None
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite (no NaN or inf), got {a.tolist()}")
    return np.clip(a, -1.0, 1.0)


class PDRTrackEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """Residual reference tracking with the 3-PSS prismatic Delta robot.

    ## Description

    The plant is the paper's robot (Pacheco-Escamilla et al. 2022): three vertical
    carriages drive a platform through parallelogram links. Its Lagrange model
    (rigid body, carriage friction, actuator saturation) is integrated with RK4 at
    ``sim_freq`` (1 kHz). A baseline controller, by default the paper's Mamdani
    fuzzy controller, runs at the plant rate inside each agent step, as a servo
    loop would; the agent acts at ``control_freq`` (100 Hz) by adding a
    **residual** force to the baseline's command before saturation. The task is
    to track quintic point-to-point references through via points: Table 1's
    eleven points (``trajectory="paper"``, 10 s) or seeded random ones
    (``trajectory="random"``).

    ## Action Space

    ``Box(-1, 1, (3,), float32)``: the residual force on each carriage, in units of
    ``residual_scale`` newtons (default 10 N with a baseline, the force limit
    with ``baseline=None``). Held constant over the agent step. Zero action
    reproduces the baseline exactly.

    ## Observation Space

    ``Box(-20, 20, (22,), float32)`` (25 with ``obs_previous_action``, more with the blocks below), each block scaled to order 1
    (clipped to +-20):

    | index | observation                         | scale (divided by) |
    |-------|-------------------------------------|--------------------|
    | 0-2   | carriage positions d (m)            | 0.3 m              |
    | 3-5   | carriage velocities (m/s)           | 1 m/s              |
    | 6-8   | reference positions (m)             | 0.3 m              |
    | 9-11  | reference velocities (m/s)          | 1 m/s              |
    | 12-14 | reference accelerations (m/s^2)     | 3 m/s^2            |
    | 15-17 | tracking error d_ref - d (m)        | ``error_scale`` (5 mm) |
    | 18-20 | baseline force command now (N)      | 50 N               |
    | 21    | phase t / duration                  | 1                  |
    | 22-24 | previous action (``obs_previous_action``; 0 after a reset) | 1 |
    | next 3 | error integral (``obs_error_integral``; m s)            | ``error_scale`` x 1 s |
    | next 3k | reference accelerations 1..k agent steps ahead (``obs_reference_preview=k``) | 3 m/s^2 |
    | next 9k | history (``obs_history=k``): per observation before this one, most recent first, its error and velocity blocks as observed and the action taken on it (0 before the episode) | as observed |
    | next 3 | each joint's bandwidth state ``ln s / ln bandwidth_ratio`` (``obs_bandwidth``; ``action_mode="bandwidth"``; ``bandwidth_start`` after a reset) | 1 (action units) |
    | next 3k | start-up response (``obs_startup=k``): each joint's velocity error ``d_dot - d_ref_dot`` as observed after each of the episode's first k agent steps (0 until that step), then held for the episode | 1 m/s |
    | next 1 | the measurement's age (``obs_measurement_age``): how old the servo's measurement is, from its timestamp (the episode's measurement delay; what a timestamped sensor bus reports, not an oracle) | 10 ms |
    | next 13 (or as many as named) | this episode's perturbations (``obs_perturbation``; privileged, an oracle no servo offers): actuator lag, measurement and command delay, the measurement filter's time constant, measurement and actuator noise stds, the push force, the plant's m_c, m_L, m_MP and viscous friction against the controller's model, its added Coulomb friction (:data:`pdr_gym.envs.core.PERTURBATION_NAMES`) | 10 ms, 10 ms, 10 ms, 10 ms, 1 mm, 0.01 m/s, 10 N, 10 N, ratio - 1 (x4), N |

    The optional blocks follow in this order, each only when its option is on.
    Positions and velocities are the true state by default, with ``obs_noise_position`` /
    ``obs_noise_velocity`` Gaussian noise (m, m/s) when set (a sensor of the agent's own).
    With ``obs_measured=True`` they are what the servo measures at the step's end, as the
    baseline in the loop sees it: the sample its delay line hands out next (``meas_delay``),
    or, without delay, the low-pass-filtered state plus ``meas_noise_*`` noise (a draw of its
    own); the error block is ``d_ref`` minus that, the baseline-force block the baseline on it.
    Without servo perturbations both are the true state.

    ## Rewards

    Per agent step, with ``e`` the tracking error at every plant step of the agent
    step, ``a`` the action and ``a'`` the action of the step before::

        r = -min(f(mean(e^2) / error_scale^2), max_step_cost) - action_cost * mean(a^2)
            - action_rate_cost * mean((a - a')^2) - action_mean_cost * mean((a - a_bar)^2)

    with ``f(m) = m`` (``cost_shape="quadratic"``), ``log(1 + m)`` (``"log"``) or
    ``sqrt(1 + m) - 1`` (``"huber"``). v0: quadratic, ``error_scale = 5 mm``,
    ``action_cost = 0.01``, ``action_rate_cost = 0``, ``max_step_cost = 10``; the fuzzy
    baseline earns about -0.05 per step on the paper trajectory. v1: see the Version History. A terminating step
    is charged ``termination_penalty`` = 500, the discounted cost of
    ``max_step_cost`` forever at gamma = 0.98 (``max_step_cost / (1 - gamma)``), so
    failing never pays for an agent that discounts at gamma >= 0.98.

    ## Starting State

    At rest at the trajectory's first via point (the home pose for random
    trajectories).

    ## Episode End

    * **Termination**: a carriage leaves its travel ``[d_min, d_max]``, the
      smallest leg elevation falls below ``min_elevation`` (0.1, near the
      singularity where a link is horizontal) or the plant loses assembly or
      diverges. The state is frozen at its last valid value (never NaN) and
      ``info["termination_reason"]`` says which.
    * **Truncation**: at the end of the trajectory (1000 steps for the paper's).

    ## Info

    ``tracking_error`` (m, at the step's end), ``baseline_force``,
    ``applied_force`` (saturated, last plant step) and ``residual_force`` (N),
    ``sq_error_sum`` (m^2, summed over the plant steps, for RMSE at the plant
    rate), ``sq_force_sum`` (N^2), ``time`` (s), ``termination_reason`` ("" if
    none).

    ## Arguments

    Keyword arguments of ``gym.make("PDR-Track-v0", ...)`` (and of ``gym.make_vec``),
    validated by :class:`~pdr_gym.envs.config.EnvConfig`; the defaults (v0's) are also in
    ``configs/env/default.yaml``; ``PDR-Track-v1`` changes some (Version History,
    :data:`pdr_gym.envs.ENV_VERSIONS`). SI units.

    | Parameter               | Type                               | Default       | Description |
    |-------------------------|------------------------------------|---------------|-------------|
    | ``params``              | RobotParams, dict or YAML path     | paper robot   | the plant |
    | ``model_params``        | RobotParams, dict or YAML path     | ``params``    | the baseline's model of the robot (PD, computed torque): model mismatch |
    | ``baseline``            | str, Controller or None            | ``"fuzzy"``   | ``"fuzzy"``, ``"pd"``, ``"computed_torque"``, a ``Controller``, or None (plain RL on forces) |
    | ``baseline_kwargs``     | dict or None                       | None          | the baseline's options, as in ``configs/controllers/<name>.yaml`` (e.g. ``{"output_samples": 101}``) |
    | ``trajectory``          | str                                | ``"paper"``   | ``"paper"`` (Table 1, 10 s) or ``"random"`` (seeded random via points) |
    | ``n_via_points``        | int                                | 5             | random via points after the home pose |
    | ``trajectory_seeds``    | sequence of int or None            | None          | fixed trajectory seeds cycled at each reset (``validation_seeds(n)``, ``test_seeds(n)``) |
    | ``segment_time``        | float (s)                          | 1.0           | duration of each quintic segment |
    | ``sim_freq``            | float (Hz)                         | 1000.0        | plant and baseline rate |
    | ``control_freq``        | float (Hz)                         | 100.0         | agent rate; ``sim_freq / control_freq`` an integer |
    | ``integrator``          | str                                | ``"rk4"``     | ``"rk4"``, ``"euler"`` (semi-implicit) or ``"const_accel"`` (one force evaluation per plant step, the paper RMSEs within 0.1 % of RK4 at 10 kHz; about 1.4x the steps/s) |
    | ``integrator_substeps`` | int                                | 1             | integrator steps per plant step |
    | ``residual_scale``      | float (N) or None                  | None          | N per action unit; None: 10 N with a baseline, the force limit without |
    | ``error_scale``         | float (m)                          | 0.005         | tracking error that costs 1 per step |
    | ``action_cost``         | float                              | 0.01          | weight of ``mean(a^2)`` |
    | ``max_step_cost``       | float                              | 10.0          | cap of the per-step tracking cost |
    | ``termination_penalty`` | float                              | 500.0         | charged once on termination |
    | ``randomize``           | dict or None                       | None          | per episode and robot: plant parameters as fractions (``{"m_MP": 0.3}``: uniform +-30 %); servo-loop perturbations as ranges ``[low, high]`` (SI): ``actuator_lag``, ``meas_delay``, ``command_delay`` (s), ``meas_noise_position`` (m), ``meas_noise_velocity`` (m/s), ``actuator_noise`` (N), ``push_force`` (N, with ``pushes``), ``meas_filter_cutoff`` (Hz; 0 is off, a low cutoff a heavy lag: draw from e.g. [25, 100]) |
    | ``obs_noise_position``  | float (m)                          | 0.0           | std of the agent's position measurement noise |
    | ``obs_noise_velocity``  | float (m/s)                        | 0.0           | std of the agent's velocity measurement noise |
    | ``action_delay``        | int (agent steps)                  | 0             | steps between an action and its effect |
    | ``min_elevation``       | float                              | 0.1           | singularity threshold on the smallest leg elevation |
    | ``meas_noise_position`` | float (m)                          | 0.0           | servo loop: position measurement noise std, per plant step |
    | ``meas_noise_velocity`` | float (m/s)                        | 0.0           | servo loop: velocity measurement noise std, per plant step |
    | ``meas_filter_cutoff``  | float (Hz)                         | 0.0 (off)     | servo loop: first-order low-pass on the measurement |
    | ``meas_delay``          | float (s)                          | 0.0           | servo loop: measurement delay (rounded to plant steps) |
    | ``command_delay``       | float (s)                          | 0.0           | servo loop: actuator command delay (rounded to plant steps) |
    | ``actuator_noise``      | float (N)                          | 0.0           | additive actuator force noise std, per plant step |
    | ``actuator_lag``        | float (s)                          | 0.0           | first-order actuator time constant |
    | ``pushes``              | dict or None                       | None          | ``{"count": 3, "force": 5.0, "duration": 0.1}``: seeded random platform pushes (N, s) |
    | ``cost_shape``          | str                                | ``"quadratic"`` | the tracking cost ``f``: ``"quadratic"``, ``"log"`` or ``"huber"`` |
    | ``action_rate_cost``    | float                              | 0.0           | weight of ``mean((a - a')^2)`` |
    | ``obs_previous_action`` | bool                               | False         | append the previous action to the observation |
    | ``obs_measured``        | bool                               | False         | the agent observes the servo's measurement (delay, filter, noise of ``meas_*``) instead of the true state; the error and baseline-force blocks follow it |
    | ``obs_error_integral``  | bool                               | False         | append the observed error's integral since the reset (m s, rectangle rule at the agent's rate), divided by ``error_scale`` x 1 s |
    | ``obs_reference_preview`` | int (agent steps)                | 0             | append the reference accelerations 1..k agent steps ahead (m/s^2, divided by 3 m/s^2) |
    | ``obs_history``         | int (agent steps)                  | 0             | append the k observations before this one (error and velocity blocks) and the actions taken on them |
    | ``obs_bandwidth``       | bool                               | False         | ``action_mode="bandwidth"``: append each joint's bandwidth state ``ln s / ln bandwidth_ratio`` (in [-1, 1], what ``bandwidth_tau``'s low-pass holds before this step's action) |
    | ``obs_startup``         | int (agent steps)                  | 0             | append the velocity errors observed after each of the episode's first k agent steps, held for the rest of the episode (a command delay shows there as a free fall under the ``"unloaded"`` start), in [0, 100] |
    | ``obs_measurement_age`` | bool                               | False         | append the measurement's age from its timestamp (the measurement delay; a real servo bus stamps its samples, so unlike ``obs_perturbation`` no oracle); pairs with a PD / computed-torque baseline's ``reference_delay: "measured"`` |
    | ``obs_perturbation``    | bool or list of str                | False         | append this episode's perturbations, all or the named ones (:data:`pdr_gym.envs.config.PERTURBATIONS`; privileged: for teacher policies and measuring what identifying them is worth; a real servo cannot observe them) |
    | ``action_mean_cost``    | float                              | 0.0           | weight of ``mean((a - a_bar)^2)``, ``a_bar`` the exponential mean of the actions before (0 after a reset) |
    | ``action_mean_tau``     | float (s)                          | 0.1           | time constant of ``a_bar`` |
    | ``residual_damping``    | float (N s/m)                      | 0.0           | a fixed linear term of the policy: ``K (v_ref - v)`` from the observation's velocity blocks (what the agent saw) is added to the residual force of the step, held like it (before ``action_delay``, beyond ``residual_scale``; the actuator limit still saturates) |
    | ``servo_start``         | str                                | ``"unloaded"`` | what the command delay line and the actuator lag hold at t = 0: ``"unloaded"`` 0 N (the robot falls under gravity, about ``g t^2 / 2``, until the first command arrives after ``command_delay``, whatever the controller; the force rises from 0 with ``actuator_lag``), ``"holding"`` the force that holds the plant at rest at its first pose, as if the servo had held it before the episode |
    | ``action_mode``         | str                                | ``"force"``   | what the action sets: ``"force"`` the residual force (``residual_scale`` N per unit); ``"bandwidth"`` each joint's feedback bandwidth of a PD or computed-torque baseline, ``s = bandwidth_ratio ** a`` (gains ``kp s^2``, ``kd s``: the error dynamics' frequency times ``s``, damping ratio kept; ``a = 0`` is the baseline), in the servo loop at ``sim_freq``, no residual force |
    | ``bandwidth_ratio``     | float                              | 3.0           | ``action_mode="bandwidth"``: the scale at ``a = +1`` (``1 / ratio`` at ``a = -1``), in (1, 100] |
    | ``bandwidth_tau``       | float                              | 0.0           | ``action_mode="bandwidth"``: s, the time constant of a first-order low-pass of ``ln s`` at the agent's rate, ``ln s <- ln s + beta (a ln ratio - ln s)``, ``beta = 1 - exp(-1 / (control_freq tau))``; 0: ``s`` follows the action at once |
    | ``bandwidth_start``     | float                              | 0.0           | ``action_mode="bandwidth"``: ``s = ratio ** bandwidth_start`` at each reset (an action in [-1, 1]; 0: the baseline's gains) |
    | ``randomize_mode``      | str                                | ``"all"``     | ``"all"``: every ``randomize`` entry drawn each episode; ``"one"``: one entry, or none, chosen uniformly per episode and robot (the others at their configured values; no push unless ``push_force`` is the one) |
    | ``render_mode``         | str or None                        | None          | ``"rgb_array"`` or ``"human"`` |

    Numbers may be Python or numpy scalars. A wrong name, type or value raises
    :class:`~pdr_gym.errors.ConfigError` naming the parameter, its value and what is allowed.

    ``reset(options=...)`` accepts ``trajectory_seed`` (an integer: that random
    trajectory, with ``trajectory="random"`` only; training resets draw seeds
    below :data:`~pdr_gym.envs.core.TRAINING_SEED_LIMIT`, the validation and test
    sets are :func:`~pdr_gym.envs.core.validation_seeds` and
    :func:`~pdr_gym.envs.core.test_seeds`) or ``via_points`` (task-space points (K, 3), m, any K >= 2, each
    reachable with every carriage inside its travel ``[d_min, d_max]``).

    ``metadata["render_fps"]`` is ``control_freq``: one frame is drawn per agent
    step, so recorded videos play in real time. ``copy.deepcopy`` and pickling
    give an env that continues exactly as the original would.

    ## Version History

    * v0 (pdr-gym 0.1): initial release. Later fixes that leave every output of
      ``gym.make("PDR-Track-v0")`` unchanged for the same seed and actions kept the
      version: clear errors for bad input (numpy scalars accepted, via-point paths of
      any length, paths outside the carriage travel refused at reset), copies that
      step like the original, ``render_fps`` equal to ``control_freq``, and the
      vector env's noise drawn per robot from its own seed (so robot ``i`` of
      ``make_vec(..., num_envs=N).reset(seed=s)`` equals this env reset with
      ``seed=s+i`` under every option; before, the vector env's noise options drew
      from one shared stream). Options added since, all off by default so that v0's
      outputs stay the same: ``cost_shape``, ``action_rate_cost``,
      ``obs_previous_action``, servo-loop ranges in ``randomize``, ``residual_damping``,
      ``integrator="const_accel"`` (the fast path of issue #17), ``obs_perturbation``,
      ``servo_start`` (v0 and v1 are ``"unloaded"``) and ``action_mode`` (v0 and v1 are
      ``"force"``) with ``bandwidth_ratio``, ``bandwidth_tau``, ``bandwidth_start`` and ``obs_bandwidth``.
    * v1 (pdr-gym 0.2): the task chosen on validation by the ablation study of issue #14
      (``configs/ablation/v1.yaml``, README; :data:`pdr_gym.envs.ENV_VERSIONS`):
      ``residual_scale = 30`` N (v0: 10 N, which clips the inverse-dynamics feedforward the
      residual has to learn, up to about 13 N), ``action_cost = 0`` (v0: 0.01),
      ``cost_shape = "log"`` with ``error_scale = 0.05 mm``, i.e. the tracking cost
      ``log(1 + mean(e^2) / (0.05 mm)^2)`` (v0: ``mean(e^2) / (5 mm)^2``; it keeps paying for
      every halving of the error, where the quadratic cost has flattened out, and never
      saturates ``max_step_cost`` at the baseline's errors), and ``control_freq = 500`` Hz
      (v0: 100 Hz; 2500 agent steps for a 5 s trajectory). Spaces, dynamics,
      trajectories and episode ends are v0's.
    """

    #: ``render_fps`` is that of the default ``control_freq``; each instance has its own (one frame per agent step)
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = EnvConfig.from_kwargs(**kwargs)
        self.core = TrackingCore(1, self.config)
        # one frame per agent step (RecordVideo, the human window): real time at control_freq frames per second
        self.metadata = {**type(self).metadata, "render_fps": self.config.render_fps}
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, (self.core.obs.shape[1],), np.float32)
        self._stepping = np.ones(1, dtype=bool)
        # the common task steps through the core's advance_all (the action in the core's float64 buffer)
        self._kernel_only = self.core.kernel_only
        self._renderer: Any = None
        self._window: Any = None
        self._trail: list[NDArray[np.float64]] = []
        self._needs_reset = True
        self._rngs: list[np.random.Generator] = []
        self._bind_views()

    def _bind_views(self) -> None:
        # the core's named views (robot 0 of a batch of one), read at every step
        st = self.core.state
        self._term, self._trunc, self._status, self._reward, self._time = st.term, st.trunc, st.status, st.reward, st.t
        self._obs0 = self.core.obs[0]
        self._info_rows = self.core.info_rows(0)
        self._action0 = self.core.action_buffer[0]

    _VIEWS = ("_term", "_trunc", "_status", "_reward", "_time", "_obs0", "_info_rows", "_action0")

    def __getstate__(self) -> dict[str, Any]:
        # views into the core's arrays are rebuilt after a copy (a copied view would no longer see the core);
        # the drawing helpers (matplotlib, a window) are made again on demand
        state = {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}
        state["_renderer"] = state["_window"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):  # type: ignore[override]
        if isinstance(seed, np.integer):  # as the vector env: np.int64(3) is the seed 3 (Gymnasium wants an int)
            seed = int(seed)
        super().reset(seed=seed)
        if seed is not None:
            self.core.rewind_trajectory_seeds()
        self._rngs = [self.np_random]
        self.core.reset_envs([0], self._rngs, options)
        self._needs_reset = False
        self._trail = []
        if self.render_mode == "human":
            self.render()
        return self.core.obs[0].copy(), self._info(reason="")

    def step(self, action: Any):  # type: ignore[override]
        if self._needs_reset:
            raise RuntimeError("PDRTrackEnv: call reset() before step() (and after an episode ends)")
        # a float array of shape (3,) goes to the kernel as it is (the kernel checks it is finite and clips it);
        # anything else gets check_action's messages
        fine = type(action) is np.ndarray and action.shape == (3,)
        if self._kernel_only:  # the action in the core's float64 buffer (a float32 action converts exactly)
            self._action0[:] = action if fine and action.dtype.kind == "f" else check_action(action, (3,))
            self.core.advance_all()
        else:  # the Python paths around the kernel compute in the action's own dtype (float32 or float64)
            self.core.advance(action[None] if fine else check_action(action, (3,))[None], self._stepping, self._rngs)
        terminated, truncated = self._term.item(0) == 1, self._trunc.item(0) == 1
        reason = self.core.termination_reason(0) if terminated else ""
        if terminated or truncated:
            self._needs_reset = True
        if self.render_mode == "human":
            self.render()
        return self._obs0.copy(), self._reward.item(0), terminated, truncated, self._info(reason)

    def _info(self, reason: str) -> dict[str, Any]:
        # one copy of the robot's info entries (contiguous in the core's state, core.info_rows); the entries are views
        # into it (indexed: iterating an array ends with an IndexError, which costs more than the views)
        r = self._info_rows.copy()
        return {_K0: r[0], _K1: r[1], _K2: r[2], _K3: r[3], _K4: r[4], _K5: r[5], _K6: r[6],
                "status": self._status.item(0), "time": self._time.item(0), "termination_reason": reason}

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn('PDRTrackEnv.render() called without render_mode; use gym.make(..., render_mode="rgb_array")')
            return None
        from pdr_gym.envs.rendering import HumanWindow, RobotRenderer, render_robot

        if self._renderer is None:
            self._renderer = RobotRenderer(cast(RobotParams, self.config.params))
        frame = render_robot(self._renderer, self.core, 0, self._trail)
        if self.render_mode == "human":
            if self._window is None:
                self._window = HumanWindow(title="PDR-Track-v0", fps=self.metadata["render_fps"])
            self._window.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._window is not None:
            self._window.close()
            self._window = None
