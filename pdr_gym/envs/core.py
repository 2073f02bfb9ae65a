"""The batched tracking task behind both ``PDRTrackEnv`` and ``PDRTrackVectorEnv``.

One :class:`TrackingCore` holds ``N`` robots as arrays and advances all of them
with one call of the compiled servo loop (:func:`pdr_gym.servo.servo_steps`).
The single environment is a core with ``N = 1``, so the single and the vector
environment share every line of the task's logic.

A baseline without a compiled form (a user's
:class:`~pdr_gym.controllers.Controller`) runs on the generic path: the same
servo loop in Python with the numpy reference model, batched over the robots,
with the same servo-loop perturbations and random draws as the kernel.

The core is the only code that knows the kernel's array layouts: it reads and
writes the batch through :attr:`TrackingCore.state`, named views made from the
layout tables of :mod:`pdr_gym.servo`, and offers the environments what they
need as public methods (:meth:`TrackingCore.reference`,
:meth:`TrackingCore.trajectory`, :meth:`TrackingCore.termination_reason`,
:meth:`TrackingCore.info_rows`, :meth:`TrackingCore.info_arrays`).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any, SupportsIndex, cast

import numpy as np
from numpy.typing import NDArray

from pdr_gym.config import check_keys
from pdr_gym.controllers.base import Controller
from pdr_gym.controllers import make_controller
from pdr_gym.dynamics import INTEGRATORS, inverse_dynamics
from pdr_gym.envs.buffers import ALIGNED_COPY_MIN_BYTES, aligned_copy, aligned_zeros
from pdr_gym.envs.config import PERTURBATIONS, SERVO_RANDOMIZABLE, EnvConfig
from pdr_gym.envs.splits import (  # noqa: F401  (the trajectory sets, re-exported: core was their home)
    HELDOUT_SEED_BASE, SET_SIZE_LIMIT, TEST_SEED_BASE, TRAINING_SEED_LIMIT, VALIDATION_SEED_BASE, heldout_seeds,
    test_seeds, training_seed, trajectory_set, validation_seeds,
)
from pdr_gym.errors import ConfigError, UnreachablePoseError
from pdr_gym.kinematics import forward_kinematics_unchecked, inverse_kinematics, min_leg_elevation
from pdr_gym.params import RobotParams
from pdr_gym.seeding import BATCH_SEED_MAX, seeded_generator
from pdr_gym import servo
from pdr_gym.servo import STATUS_NAMES, STATUS_OK
from pdr_gym.trajectory import (paper_trajectory, quintic_reference, random_trajectory, seeded_random_chains,
                                 ViaPointTrajectory)

__all__ = [
    "TrackingCore", "CoreState", "STATE_FIELDS", "INFO_FIELDS", "INFO_KEYS", "STATUS_NAMES",
    "make_baseline", "OBS_DIM", "OBS_NAMES", "PREV_ACTION_NAMES", "PERTURBATION_NAMES", "obs_names",
    "TRAINING_SEED_LIMIT", "TEST_SEED_BASE", "VALIDATION_SEED_BASE", "SET_SIZE_LIMIT",
    "training_seed", "validation_seeds", "test_seeds", "heldout_seeds", "trajectory_set", "clear_trajectory_cache",
]

Array = NDArray[np.float64]

#: Observation scales (divide the SI quantity by these).
POS_SCALE = 0.3  # m
VEL_SCALE = 1.0  # m/s
ACC_SCALE = 3.0  # m/s^2
FORCE_SCALE = 50.0  # N

OBS_NAMES: tuple[str, ...] = (
    *(f"d{i}" for i in (1, 2, 3)),
    *(f"d_dot{i}" for i in (1, 2, 3)),
    *(f"d_ref{i}" for i in (1, 2, 3)),
    *(f"d_ref_dot{i}" for i in (1, 2, 3)),
    *(f"d_ref_ddot{i}" for i in (1, 2, 3)),
    *(f"error{i}" for i in (1, 2, 3)),
    *(f"base_force{i}" for i in (1, 2, 3)),
    "phase",
)
OBS_DIM = len(OBS_NAMES)
#: The optional observation block ``obs_previous_action=True`` appends (the action of the step before, in [-1, 1]).
PREV_ACTION_NAMES: tuple[str, ...] = tuple(f"prev_action{i}" for i in (1, 2, 3))


#: ``obs_error_integral``: the integral of the observed tracking error since the reset (m s), divided by
#: ``error_scale`` x ERR_INT_TIME.
ERR_INT_NAMES: tuple[str, ...] = tuple(f"error_int{i}" for i in (1, 2, 3))
ERR_INT_TIME = 1.0  # s


#: ``obs_bandwidth`` (``action_mode="bandwidth"``): each joint's bandwidth state, ``ln s / ln bandwidth_ratio`` (in
#: action units, [-1, 1]; what ``bandwidth_tau``'s low-pass holds), as the agent's action acts on it next.
BANDWIDTH_NAMES: tuple[str, ...] = tuple(f"bandwidth{i}" for i in (1, 2, 3))


def startup_names(k: int) -> tuple[str, ...]:
    """``obs_startup=k``: the velocity error ``d_dot - d_ref_dot`` of each joint as observed after each of the
    episode's first k agent steps (m/s, scaled by 1 m/s; 0 until that step), held for the rest of the episode."""
    return tuple(f"startup{j}_v_err{i}" for j in range(1, k + 1) for i in (1, 2, 3))


#: ``obs_measurement_age``: how old the servo's measurement is, from its timestamp (its measurement delay), in 10 ms.
MEASUREMENT_AGE_NAMES: tuple[str, ...] = ("meas_age",)
#: Its divisor (s).
MEASUREMENT_AGE_SCALE = 0.01


def preview_names(k: int) -> tuple[str, ...]:
    """``obs_reference_preview=k``: the reference accelerations k agent steps ahead (m/s^2, scaled by 3 m/s^2)."""
    return tuple(f"d_ref_ddot{i}_ahead{j}" for j in range(1, k + 1) for i in (1, 2, 3))


def history_names(k: int) -> tuple[str, ...]:
    """``obs_history=k``: for each of the k observations before this one, most recent first, its error and
    velocity blocks (as observed, scaled) and the action taken on it."""
    return tuple(f"hist{j}_{name}" for j in range(1, k + 1)
                 for name in (*OBS_NAMES[15:18], *OBS_NAMES[3:6], "action1", "action2", "action3"))


#: ``obs_perturbation=True`` (or a list of names from :data:`pdr_gym.envs.config.PERTURBATIONS`; privileged, an
#: oracle no servo offers: for teacher policies, asymmetric critics and measuring what identification is worth):
#: this episode's servo-loop perturbations and plant mismatch, constant over the episode. Lags and delays in units
#: of 10 ms (the measurement filter as its time constant ``1 / (2 pi f_c)``), noise stds in mm, 0.01 m/s and 10 N,
#: the push force in 10 N, masses and viscous friction as plant / controller model - 1, Coulomb friction as
#: plant - model in N.
PERTURBATION_NAMES: tuple[str, ...] = tuple(f"p_{k}" for k in PERTURBATIONS)
#: Divisors of the servo-loop entries of :data:`PERTURBATION_NAMES` (SI: s, s, s, s, m, m/s, N, N).
PERTURBATION_SCALES = (0.01, 0.01, 0.01, 0.01, 0.001, 0.01, 10.0, 10.0)


def obs_names(config: EnvConfig) -> tuple[str, ...]:
    """The observation's entries under ``config``: :data:`OBS_NAMES`, then the optional blocks in this order."""
    return (OBS_NAMES + (PREV_ACTION_NAMES if config.obs_previous_action else ())
            + (ERR_INT_NAMES if config.obs_error_integral else ()) + preview_names(config.obs_reference_preview)
            + history_names(config.obs_history) + (BANDWIDTH_NAMES if config.obs_bandwidth else ())
            + startup_names(config.obs_startup) + (MEASUREMENT_AGE_NAMES if config.obs_measurement_age else ())
            + tuple(f"p_{k}" for k in config.observed_perturbations))


#: Observations are clipped to +-OBS_CLIP (only reached far outside normal operation,
#: e.g. a tracking error beyond 10 cm), so the observation space is bounded.
OBS_CLIP = 20.0

_RESET_OPTIONS = ("trajectory_seed", "via_points")


@functools.lru_cache(maxsize=4096)
def _seeded_trajectory(seed: int, n_via_points: int, params: RobotParams, segment_time: float) -> ViaPointTrajectory:
    """The random trajectory of ``seed``: drawn from ``np.random.default_rng(seed)`` (its state, made faster:
    :func:`pdr_gym.seeding.seeded_generator`); cached: evaluation sets reuse their seeds. The robot-by-robot path of
    :meth:`TrackingCore.reset_envs`, which makes the trajectories of a reset's seeds in one batch instead
    (:func:`pdr_gym.trajectory.seeded_random_chains`, the same via points: ``tests/test_reset_batch.py``)."""
    return random_trajectory(seeded_generator(seed), n_via_points, params, segment_time)


def clear_trajectory_cache() -> None:
    """Forget the cached random trajectories of seeds (:func:`_seeded_trajectory`: the next one of a seed draws and
    checks its trajectory again). The envs' resets draw every trajectory anew (in one batch), cached or not."""
    _seeded_trajectory.cache_clear()


def make_baseline(
    baseline: str | Controller | None, kwargs: Mapping[str, Any] | None, model_params: RobotParams
) -> Controller | None:
    """The controller for ``baseline=`` (a name, an instance or ``None``)."""
    if baseline is None or isinstance(baseline, Controller):
        if kwargs:
            raise ConfigError("baseline_kwargs only applies to a named baseline, not to None or a Controller instance")
        return baseline
    try:
        return make_controller(baseline, kwargs, model_params)
    except ConfigError as exc:
        if not kwargs:
            raise
        raise ConfigError(f"baseline_kwargs of baseline={baseline!r}: {exc}") from None


class CoreState(servo.LayoutFields):
    """Named views of a batch's packed arrays ``X``, ``Z``, ``R``: one attribute per field of their layout tables.

    The fields are those of :func:`pdr_gym.servo.x_layout` (``d`` (N, 3) carriage positions, ``v``
    velocities, ``t`` (N,) time, ``err_now``, ``base_force``, ``applied``, ``residual``, ``sq_err``,
    ``max_err``, ``sq_force``, ``push``, ``action``, ``reward``, ``duration``, the servo-loop
    perturbations' settings and states ``sigma_pos``, ``sigma_vel``, ``sigma_act``, ``lag``,
    ``filter_alpha``, ``q_act``, ``filter_state`` and the delay rings ``hist_meas`` (N, H_m, 6),
    ``hist_cmd`` (N, H_c, 3)), of :data:`pdr_gym.servo.Z_LAYOUT` (``status``, ``steps``, ``max_steps``,
    ``nseg``, ``term``, ``trunc``, ``meas_delay``, ``cmd_delay``, ``ring_head``, ``segment``,
    ``order``) and of :func:`pdr_gym.servo.r_layout` (``plant``, ``model``, ``via`` (N, k_max, 3),
    ``knots``). Each is a view: reading it reads what the kernel wrote, writing it writes what
    the kernel reads. ``names`` lists them.
    """

    def __init__(self, X: Array, Z: NDArray[np.int64], R: Array, x_layout: servo.Layout, r_layout: servo.Layout) -> None:
        views = {**x_layout.views(X), **servo.Z_LAYOUT.views(Z), **r_layout.views(R)}
        self.names: tuple[str, ...] = tuple(views)
        self.__dict__.update(views)

    def __repr__(self) -> str:
        n = len(self.d)
        return f"CoreState({n} robots: {', '.join(self.names)})"


#: Names of the named state (:class:`CoreState`): every field of the layout tables.
STATE_FIELDS: tuple[str, ...] = (*servo.x_layout(1, 1).names, *servo.Z_LAYOUT.names, *servo.r_layout(1).names)
#: The per-step info entries and the state fields they are, in ``X``'s order (contiguous: one copy per step).
INFO_FIELDS: tuple[tuple[str, str], ...] = (
    ("tracking_error", "err_now"), ("baseline_force", "base_force"), ("applied_force", "applied"),
    ("residual_force", "residual"), ("sq_error_sum", "sq_err"), ("max_error", "max_err"), ("sq_force_sum", "sq_force"),
)
INFO_KEYS: tuple[str, ...] = tuple(k for k, _ in INFO_FIELDS)
#: The fields every reset robot starts from zero (contiguous in ``X``).
_RESET_ZERO = ("err_now", "base_force", "applied", "residual", "sq_err", "max_err", "sq_force", "push")


def _contiguous(layout: servo.Layout, names: Sequence[str]) -> slice:
    """The columns of ``names``, which must be consecutive fields of ``layout`` in this order."""
    span = layout.span(names[0], names[-1])
    inside = tuple(n for n in layout.names if span.start <= layout.offset[n] < span.stop)
    assert inside == tuple(names), (inside, names)
    return span


class TrackingCore(servo.LayoutFields):
    """``N`` robots tracking quintic references, stepped together.

    Args:
        num_envs: number of robots.
        config: the task's options.
        generic: run the baseline on the generic numpy path even when it has a compiled form
            (the reference the kernel is tested against; :func:`pdr_gym.rollout.rollout`).

    The batch's state is :attr:`state` (a :class:`CoreState` of named views); each of its fields is
    also an attribute of the core (``core.d`` is ``core.state.d``).
    """

    def __init__(self, num_envs: int, config: EnvConfig, *, generic: bool = False) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.n = int(num_envs)
        self.cfg = config
        p = cast(RobotParams, config.params)  # EnvConfig's __post_init__ made it one
        self.baseline = make_baseline(config.baseline, config.baseline_kwargs, config.controller_model)
        # PD / computed torque's reference_delay (s): their feedback takes the reference that long ago (the kernel's
        # _delayed_reference_blk; here _feedback_reference)
        # ("measured": each robot's measurement age, its measurement delay)
        self._ref_delay: float | str = getattr(self.baseline, "reference_delay", 0.0) or 0.0
        self.residual_scale = config.effective_residual_scale
        S = servo
        perturbed = config.loop_perturbed
        hm, hc = config.meas_ring, config.command_ring
        task = S.pack_task(config.error_scale, config.action_cost, config.max_step_cost, config.termination_penalty,
                           OBS_CLIP, POS_SCALE, VEL_SCALE, ACC_SCALE, FORCE_SCALE, config.integrator,
                           config.integrator_substeps, config.action_rate_cost, config.cost_shape,
                           config.obs_previous_action)
        # the kernel runs the baseline if it describes its compiled form (the built-in controllers, None);
        # a user's Controller runs on the generic Python path
        self.compiled = not generic and (self.baseline is None or self.baseline.kernel_form() is not None)
        self.C, model_row = S.pack_constants(self.baseline if self.compiled else None, task, config.dt, config.n_sub,
                                             config.min_elevation, self.residual_scale, hm, hc, perturbed,
                                             config.bandwidth_ratio if config.action_mode == "bandwidth" else 1.0,
                                             config.bandwidth_beta)
        if config.action_delay or config.residual_damping:
            self.C[S.C_OWNRES] = 0.0  # the residual (delayed, or with the damping term) is written here
        self.nominal_row = S.pack_params(p)
        n = self.n
        # the batch lives in packed arrays handed to the kernel: R (per-robot constants: plant and controller-model
        # parameters, via points, knot times), X (float state), Z (int counters); self.state names their fields
        self.k_max = max(11, config.n_via_points + 1)
        self.R = np.zeros((n, S.r_layout(self.k_max).width))
        self.X = np.zeros((n, S.x_layout(hm, hc).width))
        self.Z = np.zeros((n, S.NZ), dtype=np.int64)
        self._bind_views()
        s = self.state
        s.plant[:] = self.nominal_row
        s.model[:] = model_row if model_row is not None else self.nominal_row
        self.plant_params: list[RobotParams] = [p] * n
        s.duration[:] = 1.0
        # the baseline's feedback bandwidth scale (the kernel scales its gains by it): 1 unless action_mode "bandwidth"
        # starts elsewhere (bandwidth_start)
        s.gain[:] = config.bandwidth_initial
        s.max_steps[:] = 1
        s.nseg[:] = 1
        self.delay_buf = np.zeros((config.action_delay, n, 3))
        # servo-loop perturbations (see pdr_gym.servo.servo_steps)
        s.sigma_pos[:] = config.meas_noise_position
        s.sigma_vel[:] = config.meas_noise_velocity
        s.sigma_act[:] = config.actuator_noise
        s.lag[:] = config.actuator_lag
        s.filter_alpha[:] = self._filter_alpha(config.meas_filter_cutoff)
        s.meas_delay[:] = config.meas_delay_steps
        s.cmd_delay[:] = config.command_delay_steps
        self._no_noise = np.zeros((n, 0, 9))
        self._servo_ranges = config.servo_ranges
        pu = dict(config.pushes or {})
        self.n_pushes = int(pu.get("count", 3)) if config.pushes is not None else 0
        self.push_force = float(pu.get("force", 5.0))
        self.push_duration = float(pu.get("duration", 0.1))
        self.push_sched = np.zeros((n, max(self.n_pushes, 1), 5))  # start (s), end (s), Fx, Fy, Fz (N)
        self.obs = aligned_zeros((n, len(obs_names(config))), np.float32)  # 64-byte aligned: buffers.aligned_copy
        self._all = np.arange(n)
        self._stepping_all = np.ones(n, dtype=bool)
        # per-step decisions made once (the single env's step costs a few microseconds)
        self._kernel = servo.kernel_for(n)
        self._entry: Any = None  # advance_all's (kernel, its compiled entry: servo.compiled_entry), made at its first call
        self._actions = np.zeros((n, 3))  # advance_all's actions (action_buffer)
        self._work = np.empty(servo.NW * servo.BLOCK)  # the serial kernel's scratch
        self._loop_noise = config.loop_noise
        self._obs_noise = config.obs_noise_position > 0 or config.obs_noise_velocity > 0
        # the observation is written in Python after the kernel: noise of its own, the servo's measurement, extra blocks
        self._python_obs = config.python_obs
        # obs_measured with measurement noise: the agent's sample draws 6 normals per robot and step from a generator
        # of its own, spawned from the robot's at each reset (the servo loop's draws stay those of obs_measured=False)
        self._measured_draws = config.obs_measured and config.meas_noise_possible
        self._meas_rngs: list[np.random.Generator | None] = [None] * n
        # obs_history: the (error, velocity, action) rows of the observations before (most recent first), and the
        # latest observation's (error, velocity) blocks
        self._hist = np.zeros((n, config.obs_history, 9))
        self._last_ev = np.zeros((n, 6))
        # obs_startup: the velocity errors observed after each of the episode's first k agent steps (scaled)
        self._startup = np.zeros((n, config.obs_startup, 3))
        # obs_perturbation: this episode's perturbations (PERTURBATION_NAMES, scaled), written at each reset
        self._perturbation = np.zeros((n, len(config.observed_perturbations)))
        self._perturbation_cols = [PERTURBATIONS.index(k) for k in config.observed_perturbations]
        self._push_magnitude = np.full(n, self.push_force if self.n_pushes else 0.0)
        # action_mean_cost: the slow mean's update coefficient per agent step
        self._mean_beta = 1.0 - np.exp(-1.0 / (config.control_freq * config.action_mean_tau))
        self._delay = config.action_delay > 0
        self._bandwidth = config.action_mode == "bandwidth"
        self._damping = float(config.residual_damping)
        # per-robot noise draws of one agent step: the servo loop's (n_sub x 9), then the observation's (6)
        self._noise_width = (9 * config.n_sub if self._loop_noise else 0, 6 if self._obs_noise else 0)
        self._noise_buf = np.zeros((n, sum(self._noise_width)))
        # nothing to do in Python around the kernel: no action delay, pushes, noise, custom controller,
        # observation written in Python or slow-mean action cost
        self._kernel_only = (self.compiled and not self._delay and not self._loop_noise and not self._python_obs
                             and not self.n_pushes and not config.action_mean_cost and not self._damping)
        self._paper: ViaPointTrajectory | None = None
        # the knot times (s) every random trajectory shares (they depend on the segment times alone), or None where
        # the segment times are invalid (the first reset raises their error, robot by robot)
        self._seeded_knots: Array | None = None
        if config.trajectory == "random":
            try:
                self._seeded_knots = ViaPointTrajectory(np.zeros((config.n_via_points + 1, 3)),
                                                        config.segment_time).knot_times
            except ConfigError:
                pass
        self._seed_cursor = 0
        self._fallback_rng = np.random.default_rng(0)

    @property
    def kernel(self) -> Any:
        """The compiled servo loop this batch runs: the serial build, or a :class:`pdr_gym.servo.ChosenKernel`
        (whose ``probes``, ``switches``, ``reverts`` and ``current`` say what it chose)."""
        return self._kernel

    # ------------------------------------------------------------------ packed arrays, copies
    def _bind_views(self) -> None:
        """(Re)create :attr:`state`, the named views into the packed arrays ``R``, ``X``, ``Z``."""
        cfg = self.cfg
        xl = servo.x_layout(cfg.meas_ring, cfg.command_ring)
        self.state = CoreState(self.X, self.Z, self.R, xl, servo.r_layout(self.k_max))
        self._info_cols = _contiguous(xl, [f for _, f in INFO_FIELDS])
        self._reset_cols = _contiguous(xl, _RESET_ZERO)

    def __getstate__(self) -> dict[str, Any]:
        # the packed arrays travel, their views and the kernel handle are rebuilt (see __setstate__): a pickled
        # view would come back as an independent copy that the kernel no longer writes
        state = self.__dict__.copy()
        for name in ("state", "_kernel", "_entry", "_work"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self.obs.nbytes >= ALIGNED_COPY_MIN_BYTES:  # the pickled buffer comes back with numpy's alignment
            self.obs = aligned_copy(self.obs)
        self._bind_views()
        self._kernel = servo.kernel_for(self.n)
        self._entry = None
        self._work = np.empty(servo.NW * servo.BLOCK)

    def ensure_via_capacity(self, k: int) -> None:
        """Make room in ``R`` for trajectories of ``k`` via points (the kernel reads the width from ``R``)."""
        if k <= self.k_max:
            return
        old_k, old = self.k_max, self.state
        self.k_max = int(k)
        self.R = np.zeros((self.n, servo.r_layout(self.k_max).width))
        self._bind_views()
        s = self.state
        s.plant[:] = old.plant
        s.model[:] = old.model
        s.via[:, :old_k] = old.via
        s.via[:, old_k:] = old.via[:, -1:]  # every robot rests at its last point, as before
        s.knots[:, :old_k] = old.knots
        s.knots[:, old_k:] = old.knots[:, -1:]

    # ------------------------------------------------------------------ public queries
    def reference(self, idx: NDArray[np.integer] | Sequence[int] | None = None) -> tuple[Array, Array, Array]:
        """The quintic reference of robots ``idx`` (default all) at their current time.

        Returns position (m), velocity (m/s) and acceleration (m/s^2), each (len(idx), 3):
        :func:`pdr_gym.trajectory.quintic_reference` on the robots' via points and knot times.
        """
        idx = self._all if idx is None else np.asarray(idx, dtype=np.int64)
        s = self.state
        return quintic_reference(s.t[idx], s.knots, s.via, s.nseg[idx], rows=idx)

    def trajectory(self, i: int) -> ViaPointTrajectory:
        """Robot ``i``'s current trajectory (joint space)."""
        s = self.state
        k = int(s.nseg[i]) + 1
        return ViaPointTrajectory(s.via[i, :k], np.diff(s.knots[i, :k]))

    def termination_reason(self, i: SupportsIndex) -> str:
        """Why robot ``i`` stopped: ``"joint_limit"``, ``"near_singular"``, ``"diverged"``, or ``""`` (running)."""
        return STATUS_NAMES[int(self.state.status[i])]

    def info_rows(self, i: int) -> Array:
        """Robot ``i``'s info entries (:data:`INFO_FIELDS`) as a (7, 3) view of its packed state (copy it to keep it)."""
        return self.X[i, self._info_cols].reshape(len(INFO_FIELDS), 3)

    # ------------------------------------------------------------------ reset
    def _options_trajectory(self, options: Mapping[str, Any]) -> ViaPointTrajectory | None:
        """Check the reset options once for all robots (before anything changes); the ``via_points`` trajectory."""
        cfg = self.cfg
        seed = options.get("trajectory_seed")
        raw = options.get("via_points")
        if seed is not None:
            if cfg.trajectory != "random":
                raise ConfigError(
                    f"options['trajectory_seed'] = {seed!r}: a trajectory seed picks a random trajectory, but this env "
                    f"tracks trajectory={cfg.trajectory!r}; make the env with trajectory='random' to use trajectory "
                    "seeds (or pass options['via_points'] for a path of your own)"
                )
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ConfigError(f"options['trajectory_seed'] must be a non-negative integer, got {seed!r}")
            if raw is not None:
                raise ConfigError("reset options: give either 'trajectory_seed' or 'via_points', not both")
        if raw is None:
            return None
        what = "options['via_points'] must be task-space points (K, 3) in m with K >= 2"
        try:
            A = np.asarray(raw)
            if A.dtype.kind not in "iuf":
                raise TypeError
            P = A.astype(np.float64)
        except (TypeError, ValueError):
            text = repr(raw)
            raise ConfigError(f"{what}, got {text if len(text) <= 200 else text[:200] + '...'}") from None
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
            raise ConfigError(f"{what}, got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            k = int(np.flatnonzero(~np.all(np.isfinite(P), axis=1))[0])
            raise ConfigError(f"{what} and finite, but point {k} is {P[k].tolist()}")
        params = cast(RobotParams, cfg.params)  # planned on the configured robot, as every trajectory
        try:
            d = inverse_kinematics(P, params)
        except UnreachablePoseError as exc:
            raise ConfigError(f"options['via_points']: {exc}") from None
        out = (d < params.d_min) | (d > params.d_max)
        if np.any(out):
            k, j = (int(x) for x in np.argwhere(out)[0])
            raise ConfigError(
                f"options['via_points'][{k}] = {P[k].tolist()} m is reachable but outside the carriage travel: it "
                f"needs d{j + 1} = {d[k, j]:.4g} m, and carriage {j + 1} travels in [d_min, d_max] = "
                f"[{params.d_min:g}, {params.d_max:g}] m"
            )
        return ViaPointTrajectory(d, cfg.segment_time)

    def _trajectory(self, rng: np.random.Generator, params: RobotParams, options: Mapping[str, Any]) -> ViaPointTrajectory:
        cfg = self.cfg
        if cfg.trajectory == "paper":
            if self._paper is None:
                self._paper = paper_trajectory(params, cfg.segment_time)
            return self._paper
        return _seeded_trajectory(self._trajectory_seed(rng, options), cfg.n_via_points, params, cfg.segment_time)

    def _trajectory_seed(self, rng: np.random.Generator, options: Mapping[str, Any]) -> int:
        """The seed of a random trajectory's reset: ``options["trajectory_seed"]``, the next of ``trajectory_seeds``,
        or a training seed drawn from ``rng`` (:func:`pdr_gym.envs.splits.training_seed`)."""
        cfg = self.cfg
        seed = options.get("trajectory_seed")
        if seed is None and cfg.trajectory_seeds is not None:
            seed = cfg.trajectory_seeds[self._seed_cursor % len(cfg.trajectory_seeds)]
            self._seed_cursor += 1
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ConfigError(f"options['trajectory_seed'] must be a non-negative integer, got {seed!r}")
            return int(seed)
        return training_seed(rng)

    def _write_trajectory(self, idx: Sequence[int] | NDArray[np.integer], via: Array, knots: Array) -> None:
        """Robots ``idx``'s trajectories into the state: their via points ``via`` (len(idx), K, 3), m, and the knot
        times ``knots`` (K,), s, that they share; beyond K each holds its last via point."""
        s = self.state
        k = via.shape[1]
        s.via[idx, :k] = via
        s.knots[idx, :k] = knots
        if k < s.via.shape[1]:  # a shorter chain: it holds its last via point
            s.via[idx, k:] = via[:, -1:]
            s.knots[idx, k:] = knots[-1]
        s.nseg[idx] = k - 1
        s.duration[idx] = knots[-1]
        s.max_steps[idx] = int(round(float(knots[-1]) * self.cfg.control_freq))

    def _draw_choice(self, rng: np.random.Generator) -> str | None:
        """``randomize_mode="one"``: the entry of ``randomize`` this episode varies ("" for a nominal episode), else None."""
        keys = tuple(self.cfg.randomize or ())
        if self.cfg.randomize_mode != "one" or not keys:
            return None
        k = int(rng.integers(len(keys) + 1))
        return keys[k] if k < len(keys) else ""

    def _sample_params(self, rng: np.random.Generator, choice: str | None = None) -> RobotParams:
        cfg = self.cfg
        fractions = {k: f for k, f in (cfg.randomize or {}).items()
                     if k not in SERVO_RANDOMIZABLE and (choice is None or k == choice)}
        if not fractions:
            return cast(RobotParams, cfg.params)
        changes = {k: getattr(cfg.params, k) * (1.0 + rng.uniform(-f, f)) for k, f in fractions.items()}
        return cast(RobotParams, cfg.params).replace(**changes)

    def _filter_alpha(self, cutoff: float) -> float:
        """The measurement low-pass filter's coefficient per plant step for a cutoff in Hz (0: off)."""
        return float(1.0 - np.exp(-2.0 * np.pi * cutoff * self.cfg.dt)) if cutoff > 0 else 0.0

    def _draw_servo(self, i: int, rng: np.random.Generator, choice: str | None = None) -> None:
        """Robot ``i``'s servo-loop perturbations for this episode, uniform in their ``randomize`` ranges (SI).

        With ``choice`` (``randomize_mode="one"``) only that one is drawn; the others take their configured values.
        """
        s = self.state
        cfg = self.cfg
        fs = cfg.sim_freq
        if choice is not None:
            s.lag[i] = cfg.actuator_lag
            s.meas_delay[i] = cfg.meas_delay_steps
            s.cmd_delay[i] = cfg.command_delay_steps
            s.sigma_pos[i] = cfg.meas_noise_position
            s.sigma_vel[i] = cfg.meas_noise_velocity
            s.sigma_act[i] = cfg.actuator_noise
            s.filter_alpha[i] = self._filter_alpha(cfg.meas_filter_cutoff)
        for key, (lo, hi) in self._servo_ranges.items():
            if key == "push_force" or (choice is not None and key != choice):
                continue
            v = rng.uniform(lo, hi)
            if key == "actuator_lag":
                s.lag[i] = v
            elif key == "meas_delay":
                s.meas_delay[i] = int(round(v * fs))
            elif key == "command_delay":
                s.cmd_delay[i] = int(round(v * fs))
            elif key == "meas_noise_position":
                s.sigma_pos[i] = v
            elif key == "meas_noise_velocity":
                s.sigma_vel[i] = v
            elif key == "meas_filter_cutoff":
                s.filter_alpha[i] = self._filter_alpha(v)
            else:  # actuator_noise
                s.sigma_act[i] = v

    def reset_envs(self, idx: Sequence[int] | NDArray[np.integer], rngs: Sequence[np.random.Generator],
                   options: Mapping[str, Any] | None, trajectory: ViaPointTrajectory | None = None) -> None:
        """Reset robots ``idx`` (each with its own generator) and write their observations.

        ``options`` are the env's reset options; ``trajectory`` (a joint-space trajectory, for
        :func:`pdr_gym.rollout.rollout`) replaces the configured trajectories of every reset robot.
        """
        options = dict(options or {})
        check_keys(options.keys(), _RESET_OPTIONS, "reset options")
        cfg = self.cfg
        given = self._options_trajectory(options)
        if trajectory is not None:
            if given is not None or "trajectory_seed" in options:
                raise ConfigError("reset_envs: give either a trajectory or the reset options 'trajectory_seed' / 'via_points'")
            given = trajectory
        if given is not None:
            self.ensure_via_capacity(given.via_points.shape[0])
        s = self.state
        holding = np.zeros((len(idx), 3)) if cfg.servo_start == "holding" else None
        # a random trajectory of a seed (every training reset): the seeds drawn in the loop, the trajectories made
        # after it for all of them at once (trajectory.seeded_random_chains: the same via points, about a tenth of
        # the time a robot); other trajectories (the paper's, one given) robot by robot
        knots = self._seeded_knots if given is None and cfg.trajectory == "random" else None
        seeds: list[int] | None = [] if knots is not None else None
        firsts = np.empty((len(idx), 3))  # each robot's first via point (its start), m
        # whether a reset draws an entry of randomize_mode "one", the plant's parameters (else neither draws)
        keys = tuple(cfg.randomize or ())
        draws_choice = cfg.randomize_mode == "one" and bool(keys)
        draws_params = any(k not in SERVO_RANDOMIZABLE for k in keys)
        nominal_params = cast(RobotParams, cfg.params)
        reset_params: list[RobotParams] = []
        for j, i in enumerate(idx):
            rng = rngs[i]
            choice = self._draw_choice(rng) if draws_choice else None
            params = self._sample_params(rng, choice) if draws_params else nominal_params
            reset_params.append(params)
            if seeds is not None and knots is not None:
                seeds.append(self._trajectory_seed(rng, options))
                duration = float(knots[-1])
            else:
                # planned on the configured robot, before randomisation (only geometry and travel matter)
                traj = given if given is not None else self._trajectory(rng, cast(RobotParams, cfg.params), options)
                self._write_trajectory([i], traj.via_points[None], traj.knot_times)
                firsts[j] = traj.via_points[0]
                duration = traj.duration
            if self.n_pushes:
                starts = np.sort(rng.uniform(0.0, max(duration - self.push_duration, 0.0), self.n_pushes))
                direction = rng.standard_normal((self.n_pushes, 3))
                direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                self.push_sched[i, :, 0] = starts
                self.push_sched[i, :, 1] = starts + self.push_duration
                force = self.push_force
                if "push_force" in self._servo_ranges:  # drawn after the directions: other draws keep their order
                    force = (rng.uniform(*self._servo_ranges["push_force"]) if choice in (None, "push_force")
                             else 0.0)  # "one": an episode that varies something else has no push
                self.push_sched[i, :, 2:] = force * direction
                self._push_magnitude[i] = force
            if self._servo_ranges:
                self._draw_servo(i, rng, choice)
            if self._measured_draws:
                self._meas_rngs[i] = rng.spawn(1)[0]  # consumes nothing of rng's stream
        if seeds and knots is not None:
            # planned on the configured robot, before randomisation (only geometry and travel matter)
            batch = np.array(seeds, dtype=np.int64) if max(seeds) <= BATCH_SEED_MAX else seeds
            via = seeded_random_chains(batch, cfg.n_via_points, cast(RobotParams, cfg.params))
            self._write_trajectory(idx, via, knots)
            firsts[:] = via[:, 0]
        if all(params is nominal_params for params in reset_params):
            s.plant[idx] = self.nominal_row
        else:
            for i, params in zip(idx, reset_params):
                s.plant[i] = self.nominal_row if params is nominal_params else servo.pack_params(params)
        for i, params in zip(idx, reset_params):
            self.plant_params[i] = params
        s.d[idx] = firsts
        if holding is not None:  # the plant's own gravity load at rest (this robot's masses), N
            for j, params in enumerate(reset_params):
                holding[j] = inverse_dynamics(firsts[j][None, :], np.zeros((1, 3)), np.zeros((1, 3)), params)[0]
        # what every reset robot starts from, for all of them at once
        idx = np.asarray(idx, dtype=np.int64)
        s.v[idx] = 0.0
        s.t[idx] = 0.0
        self.X[idx, self._reset_cols] = 0.0  # _RESET_ZERO: error, forces, sums, residual, push
        s.q_act[idx] = 0.0
        s.action[idx] = 0.0  # the residual starts at zero: the first step's "previous action"
        s.prev_action[idx] = 0.0
        s.gain[idx] = self.cfg.bandwidth_initial  # action_mode "bandwidth": bandwidth_start's scale (1: the baseline's)
        s.err_int[idx] = 0.0
        s.act_mean[idx] = 0.0
        self._hist[idx] = 0.0
        self._startup[idx] = 0.0
        if self._perturbation_cols:
            self._perturbation[idx] = self._perturbation_rows(idx)[:, self._perturbation_cols]
        d0 = s.d[idx]
        s.filter_state[idx, :3] = d0  # the filter and the measurement ring start at the true state, at rest
        s.filter_state[idx, 3:] = 0.0
        s.hist_meas[idx, :, :3] = d0[:, None, :]
        s.hist_meas[idx, :, 3:] = 0.0
        s.hist_cmd[idx] = 0.0
        if holding is not None:  # servo_start="holding": the delay line and the lag hold the force holding the robot
            s.hist_cmd[idx] = holding[:, None, :]
            s.q_act[idx] = holding
        s.status[idx] = STATUS_OK
        s.steps[idx] = 0
        s.ring_head[idx] = 0
        s.segment[idx] = 0
        if self.delay_buf.shape[0]:
            self.delay_buf[:, idx] = 0.0
        ref = self.reference(idx)  # at the start of each trajectory: for the baseline and the observation
        s.base_force[idx] = self._baseline_now(idx, ref)
        self._write_obs(idx, rngs, ref=ref)

    # ------------------------------------------------------------------ step
    def _baseline_now(self, idx: NDArray[np.integer], ref: tuple[Array, Array, Array] | None = None) -> Array:
        """The baseline's force on the true state of robots ``idx`` now (N); ``ref``: their reference now, if known."""
        if self.baseline is None:
            return np.zeros((len(idx), 3))
        r, rv, ra = self.reference(idx) if ref is None else ref
        s = self.state
        return self._baseline_force(idx, s.d[idx], s.v[idx], r, rv, ra)

    def _feedback_reference(self, idx: NDArray[np.integer], r: Array, rv: Array) -> tuple[Array, Array]:
        """The reference position (m) and velocity (m/s) the baseline's feedback compares robots ``idx`` with: the
        reference now (``r``, ``rv``), or with a PD / computed-torque ``reference_delay`` h the reference at ``t - h``
        (at rest at its start before the episode; the kernel's ``_delayed_reference_blk``)."""
        if not self._ref_delay:
            return r, rv
        s = self.state
        h = s.meas_delay[idx] * self.cfg.dt if self._ref_delay == "measured" else float(self._ref_delay)
        rh, rvh, _ = quintic_reference(s.t[idx] - h, s.knots, s.via, s.nseg[idx], rows=idx)
        return rh, rvh

    def _baseline_force(self, idx: NDArray[np.integer], d: Array, v: Array, r: Array, rv: Array, ra: Array) -> Array:
        """The baseline's force (N) on state ``d, v`` of robots ``idx`` (with action_mode "bandwidth": at their gains;
        with a ``reference_delay``, against the reference that long ago)."""
        ctrl = self.baseline
        if ctrl is None:
            return np.zeros((len(idx), 3))
        r, rv = self._feedback_reference(idx, r, rv)
        if self._bandwidth:
            return ctrl.compute(d, v, r, rv, ra, bandwidth=self.state.gain[idx])  # type: ignore[call-arg]
        return np.asarray(ctrl(d, v, r, rv, ra), dtype=np.float64).reshape(len(idx), 3)

    def coerce_actions(self, action: Any) -> NDArray[np.floating]:
        """``action`` as a C-contiguous float32/float64 array (N, 3), or a ``ValueError`` naming what is wrong."""
        if (type(action) is np.ndarray and action.dtype.char in "fd" and action.shape == (self.n, 3)
                and action.flags.c_contiguous):
            return action
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"actions must be a float array of shape ({self.n}, 3), got {action!r}") from None
        if a.shape != (self.n, 3):
            raise ValueError(f"actions must have shape ({self.n}, 3), got shape {a.shape}")
        return np.ascontiguousarray(a)

    def _check_finite(self, a: NDArray[np.floating], stepping: NDArray[np.bool_]) -> None:
        bad = np.flatnonzero(stepping & ~np.all(np.isfinite(a), axis=1))
        if len(bad):
            self._raise_non_finite(a, int(bad[0]))

    def _raise_non_finite(self, a: NDArray[np.floating], i: int) -> None:
        where = "" if self.n == 1 else f"env {i}: "
        raise ValueError(f"action must be finite (no NaN or inf), {where}got {np.asarray(a[i]).tolist()}")

    def advance(
        self,
        action: Any,
        stepping: NDArray[np.bool_],
        rngs: Sequence[np.random.Generator] | None = None,
        noise_rng: np.random.Generator | None = None,
        info_out: NDArray[np.float64] | None = None,
    ) -> None:
        """Advance robots where ``stepping`` by one agent step and write their observations.

        ``action`` is the agents' normalised action (N, 3); it must be finite
        (``ValueError`` otherwise, before anything changes) and is clipped to
        [-1, 1]. Noise (the servo loop's, then the observation's), if configured,
        is drawn from ``rngs[i]`` for each stepping robot ``i``, exactly as a
        single env draws it from its own generator (or, without ``rngs``, from
        ``noise_rng`` for the batch). Reward and episode flags land in
        ``reward``, ``term``, ``trunc`` (valid where ``stepping``).

        ``info_out`` (:meth:`new_info_block`), if given, gets each stepping robot's info entries
        (:data:`INFO_FIELDS`, as :meth:`info_arrays` reads them) in its row: written by the kernel as it writes
        them into the state, so that no copy of the state's columns is made (copied after the step where no kernel
        runs alone: Python writes some of them after the kernel elsewhere, then they are copied at the end); the
        other rows are not touched.
        """
        a = self.coerce_actions(action)
        if self._kernel_only:  # the common task: the step is the kernel call (it checks and clips the actions)
            bad = self._kernel(self.X, self.Z, self.R, self.C, self.obs, a, stepping, self._no_noise, self._work,
                               servo.NO_INFO if info_out is None else info_out)
            if bad >= 0:
                self._raise_non_finite(a, bad)
            return
        s = self.state
        if self._delay or self._damping:  # the residual force is written here (C_OWNRES = 0), not by the kernel
            self._check_finite(a, stepping)
            res = np.clip(a, -1.0, 1.0) * self.residual_scale
            if self._damping:
                res = res + self._damping_force()  # float64 (a float32 action would round the term)
            if self._delay:
                applied_res = self.delay_buf[0].copy()
                self.delay_buf[:-1] = self.delay_buf[1:]
                self.delay_buf[-1] = np.where(stepping[:, None], res, self.delay_buf[-1])
                res = applied_res
            s.residual[stepping] = res[stepping]
        if self.n_pushes:
            ps = self.push_sched
            on = (s.t[:, None] >= ps[:, :, 0]) & (s.t[:, None] < ps[:, :, 1])
            s.push[:] = np.einsum("np,npk->nk", on.astype(np.float64), ps[:, :, 2:])
        noise, obs_nz = self._no_noise, None
        if self._loop_noise or self._obs_noise:
            if not np.isfinite(a).all():  # before any draw: a refused action changes nothing
                self._check_finite(a, stepping)
            noise, obs_nz = self._draw_noise(np.flatnonzero(stepping), rngs, noise_rng)
        if self.compiled:
            bad = self._kernel(self.X, self.Z, self.R, self.C, self.obs, a, stepping, noise, self._work, servo.NO_INFO)
            if bad >= 0:
                self._raise_non_finite(a, bad)
        else:
            self._check_finite(a, stepping)
            idx = np.flatnonzero(stepping)
            ac = np.clip(a[idx], -1.0, 1.0)
            s.prev_action[idx] = s.action[idx]
            s.action[idx] = ac
            if not self._delay and not self._damping:
                s.residual[idx] = ac * self.residual_scale
            if self._bandwidth:
                target = self.C[servo.C_LOGBW] * ac
                beta = self.C[servo.C_BWBETA]
                if beta == 1.0:
                    s.gain[idx] = np.exp(target)
                else:  # bandwidth_tau: ln s follows the action's through a first-order low-pass
                    ls = np.log(s.gain[idx])
                    s.gain[idx] = np.exp(ls + beta * (target - ls))
            self._step_generic(idx, noise)
            s.steps[idx] += 1
            self._reward_generic(idx, ac)
            if not self._python_obs:
                self._write_obs(idx)
        if self.cfg.action_mean_cost:
            self._slow_mean_cost(np.flatnonzero(stepping))
        if self._python_obs:
            self._write_obs(np.flatnonzero(stepping), nz=obs_nz, stepped=True)
        if info_out is not None:  # the entries as the step left them (the observation's error, written in Python)
            idx = np.flatnonzero(stepping)
            info_out[idx] = self.X[idx, self._info_cols]

    @property
    def kernel_only(self) -> bool:
        """Whether an agent step is the kernel call alone (the common task: no action delay, pushes, noise,
        custom controller, observation written in Python, slow-mean cost or residual damping); then
        :meth:`advance_all` may step the batch."""
        return self._kernel_only

    @property
    def action_buffer(self) -> NDArray[np.float64]:
        """The agents' normalised actions (n, 3) float64 that :meth:`advance_all` takes: write them in place."""
        return self._actions

    def advance_all(self) -> None:
        """:meth:`advance` of every robot with the actions in :attr:`action_buffer`, for a :attr:`kernel_only` core.

        The kernel's compiled entry is called directly (:func:`pdr_gym.servo.compiled_entry`: numba's dispatch by
        argument types skipped, about 1 us of a single env's step; the arrays are the core's own, so their types
        are known); the same code and the same results as :meth:`advance` with every robot stepping. A non-finite
        action raises the same ``ValueError``, before anything changes.
        """
        a = self._actions
        if self._entry is None or self._entry[0] is not self._kernel:  # first call, or the kernel was replaced
            self._entry = (self._kernel, servo.compiled_entry(self._kernel, self.X, self.Z, self.R, self.C, self.obs,
                                                              a, self._stepping_all, self._no_noise, self._work,
                                                              servo.NO_INFO))
        bad = self._entry[1](self.X, self.Z, self.R, self.C, self.obs, a, self._stepping_all, self._no_noise,
                             self._work, servo.NO_INFO)
        if bad >= 0:
            self._raise_non_finite(a, bad)

    def _damping_force(self) -> Array:
        """``residual_damping``: ``K (v_ref - v)`` in newtons, shape (n, 3), from the velocity blocks (m/s) of the
        observation the agent saw (K in N s/m)."""
        o = self.obs.astype(np.float64)
        return self._damping * VEL_SCALE * (o[:, 9:12] - o[:, 3:6])

    def _slow_mean_cost(self, idx: NDArray[np.integer]) -> None:
        """``action_mean_cost``: charge the action's deviation from the slow mean of the actions before it.

        The mean is exponential with time constant ``action_mean_tau`` (s) at the agent's rate, 0 after a reset.
        """
        cfg = self.cfg
        s = self.state
        a, m = s.action[idx], s.act_mean[idx]
        s.reward[idx] -= cfg.action_mean_cost * np.mean((a - m) ** 2, axis=1)
        s.act_mean[idx] = m + self._mean_beta * (a - m)

    def step(
        self,
        action: Any,
        stepping: NDArray[np.bool_],
        rngs: Sequence[np.random.Generator] | None = None,
        noise_rng: np.random.Generator | None = None,
        info_out: NDArray[np.float64] | None = None,
    ) -> tuple[Array, NDArray[np.bool_], NDArray[np.bool_]]:
        """:meth:`advance`, returning ``(reward, terminated, truncated)``, each (N,), False/0 where not stepping."""
        self.advance(action, stepping, rngs, noise_rng, info_out)
        s = self.state
        term = s.term.astype(bool)
        trunc = s.trunc.astype(bool)
        if np.count_nonzero(stepping) == self.n:  # all stepping (count_nonzero: a fraction of all()'s cost at small N)
            return s.reward.copy(), term, trunc
        return np.where(stepping, s.reward, 0.0), term & stepping, trunc & stepping

    def rewind_trajectory_seeds(self) -> None:
        """Start ``trajectory_seeds`` from its first seed again (on a seeded reset)."""
        self._seed_cursor = 0

    def _draw_noise(self, idx: NDArray[np.integer], rngs: Sequence[np.random.Generator] | None,
                    noise_rng: np.random.Generator | None) -> tuple[Array, Array | None]:
        """Standard normal draws of one agent step for the stepping robots ``idx``.

        Returns the servo loop's (N, n_sub, 9) (measured position, velocity, actuator force; rows of robots not
        stepping are unused) and the observation's (len(idx), 6), or None without observation noise. Each robot
        draws from its own ``rngs[i]`` in one call (the loop's draws, then the observation's: the same numbers as
        two calls), so robot ``i`` of a batch draws exactly what a single env with that generator draws.
        """
        n_loop, n_obs = self._noise_width
        buf = self._noise_buf
        if rngs is not None and noise_rng is None:
            for i in idx:
                rngs[i].standard_normal(out=buf[i])
        else:
            g = noise_rng if noise_rng is not None else self._fallback_rng
            buf[idx] = g.standard_normal((len(idx), n_loop + n_obs))
        loop = self._no_noise
        if n_loop:
            loop = np.ascontiguousarray(buf[:, :n_loop]) if n_obs else buf
            loop = loop.reshape(self.n, self.cfg.n_sub, 9)
        return loop, (buf[idx, n_loop:] if n_obs else None)

    def _step_generic(self, idx: NDArray[np.integer], noise: Array) -> None:
        """The servo loop in numpy with the numpy model, for user controllers (and the reference, ``generic=True``).

        The kernel's loop stage for stage (:func:`pdr_gym.servo.servo_steps`): at each plant step the
        reference, the error sums, the measurement (:meth:`_measure_generic`), the baseline on it plus
        the residual, the command's way to the actuator (:meth:`_actuate_generic`), saturation, the
        integrator and the checks; a robot that stops is frozen with its status. ``noise`` (N, n_sub, 9)
        are the servo loop's standard normal draws (shape (N, 0, 9) without noise).
        """
        cfg = self.cfg
        s = self.state
        step_fn = INTEGRATORS[cfg.integrator]
        h = cfg.dt / cfg.integrator_substeps
        perturbed = cfg.loop_perturbed
        s.sq_err[idx] = 0.0
        s.max_err[idx] = 0.0
        s.sq_force[idx] = 0.0
        s.status[idx] = STATUS_OK
        alive = idx.copy()
        for kk in range(cfg.n_sub):
            if len(alive) == 0:
                break
            r, rv, ra = self.reference(alive)
            d, v = s.d[alive], s.v[alive]
            s.sq_err[alive] += (r - d) ** 2
            s.max_err[alive] = np.maximum(s.max_err[alive], np.abs(r - d))
            y, yv = self._measure_generic(alive, d, v, noise, kk) if perturbed else (d, v)
            base = self._baseline_force(alive, y, yv, r, rv, ra)
            fmax = s.plant[alive, servo.IDX_FMAX][:, None]
            Q = base + s.residual[alive]
            if perturbed:
                Q = self._actuate_generic(alive, Q, noise, kk)
            Q = np.clip(Q, -fmax, fmax)
            s.sq_force[alive] += Q * Q
            s.applied[alive] = Q
            nd = np.empty_like(d)
            nv = np.empty_like(v)
            ok_num = np.zeros(len(alive), dtype=bool)
            elev_ok = np.zeros(len(alive), dtype=bool)
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                for g_params in {id(self.plant_params[i]): self.plant_params[i] for i in alive}.values():
                    sel = np.array([self.plant_params[i] is g_params for i in alive])
                    try:
                        x, yy = d[sel], v[sel]
                        for _ in range(cfg.integrator_substeps):
                            x, yy = step_fn(x, yy, Q[sel], h, g_params, s.push[alive][sel])
                        nd[sel], nv[sel] = x, yy
                    except UnreachablePoseError:
                        nd[sel], nv[sel] = np.nan, np.nan
                    P, disc = forward_kinematics_unchecked(nd[sel], g_params)
                    ok_num[sel] = np.all(np.isfinite(nd[sel]) & np.isfinite(nv[sel]), axis=1) & (disc > 0)
                    elev_ok[sel] = min_leg_elevation(P, nd[sel], g_params) >= cfg.min_elevation
            lo = s.plant[alive, servo.IDX_DMIN][:, None]
            hi = s.plant[alive, servo.IDX_DMAX][:, None]
            in_lim = np.all((nd >= lo) & (nd <= hi), axis=1)
            st = np.where(~ok_num, servo.STATUS_DIVERGED, np.where(~in_lim, servo.STATUS_JOINT_LIMIT,
                          np.where(~elev_ok, servo.STATUS_SINGULAR, STATUS_OK)))
            upd = ok_num
            s.d[alive[upd]] = nd[upd]
            s.v[alive[upd]] = nv[upd]
            s.t[alive[upd]] += cfg.dt
            s.status[alive] = st
            alive = alive[st == STATUS_OK]
        s.base_force[idx] = self._baseline_now(idx)

    def _measure_generic(self, alive: NDArray[np.integer], d: Array, v: Array, noise: Array, kk: int) -> tuple[Array, Array]:
        """What the controller measures at plant step ``kk`` (the kernel's ``_measure_blk``): noise, low-pass, delay."""
        s = self.state
        y = np.concatenate([d, v], axis=1)  # positions, then velocities (the rings' slots)
        if noise.shape[1]:
            nz = noise[alive, kk]
            y[:, :3] += s.sigma_pos[alive, None] * nz[:, :3]
            y[:, 3:] += s.sigma_vel[alive, None] * nz[:, 3:6]
        alpha = s.filter_alpha[alive]
        on = alpha > 0.0
        if on.any():
            a = alive[on]
            f = s.filter_state[a] + alpha[on, None] * (y[on] - s.filter_state[a])
            s.filter_state[a] = f
            y[on] = f
        head = s.ring_head[alive] + 1
        s.ring_head[alive] = head
        md = s.meas_delay[alive]
        on = md > 0
        if on.any():
            a, hd, ring = alive[on], head[on], s.hist_meas
            hm = ring.shape[1]
            ring[a, hd % hm] = y[on]
            y[on] = ring[a, (hd - md[on]) % hm]
        return y[:, :3], y[:, 3:]

    def _actuate_generic(self, alive: NDArray[np.integer], Q: Array, noise: Array, kk: int) -> Array:
        """The command on its way to the actuator (the kernel's ``_actuate_blk``, before saturation): delay, noise, lag."""
        s = self.state
        ad = s.cmd_delay[alive]
        on = ad > 0
        if on.any():
            a, hd, ring = alive[on], s.ring_head[alive[on]], s.hist_cmd
            hc = ring.shape[1]
            ring[a, hd % hc] = Q[on]
            Q[on] = ring[a, (hd - ad[on]) % hc]
        if noise.shape[1]:
            Q = Q + s.sigma_act[alive, None] * noise[alive, kk, 6:9]
        lag = s.lag[alive]
        on = lag > 0.0
        if on.any():
            a = alive[on]
            c = 1.0 - np.exp(-self.cfg.dt / lag[on])
            qa = s.q_act[a] + c[:, None] * (Q[on] - s.q_act[a])
            s.q_act[a] = qa
            Q[on] = qa
        return Q

    def _reward_generic(self, idx: NDArray[np.integer], action: Array) -> None:
        """Reward and episode flags of robots ``idx`` after a generic step (the kernel's ``_finish``)."""
        cfg = self.cfg
        s = self.state
        m = np.mean(s.sq_err[idx], axis=1) / cfg.n_sub / cfg.error_scale**2
        if cfg.cost_shape == "log":
            m = np.log1p(m)
        elif cfg.cost_shape == "huber":
            m = np.sqrt(1.0 + m) - 1.0
        cost = np.minimum(m, cfg.max_step_cost)
        rew = -cost - cfg.action_cost * np.mean(action**2, axis=1)
        if cfg.action_rate_cost:
            rew = rew - cfg.action_rate_cost * np.mean((action - s.prev_action[idx]) ** 2, axis=1)
        te = s.status[idx] != STATUS_OK
        s.reward[idx] = np.where(te, rew - cfg.termination_penalty, rew)
        s.term[idx] = te
        s.trunc[idx] = (s.steps[idx] >= s.max_steps[idx]) & ~te

    # ------------------------------------------------------------------ observation
    def _write_obs(self, idx: NDArray[np.integer], rngs: Sequence[np.random.Generator] | None = None,
                   noise_rng: np.random.Generator | None = None, nz: Array | None = None, stepped: bool = False,
                   ref: tuple[Array, Array, Array] | None = None) -> None:
        """Observations of robots ``idx`` (the numpy form of the kernel's, and the blocks only Python writes).

        ``nz`` (len(idx), 6) are the observation noise's normal draws, or drawn here; ``stepped``: after an agent
        step (the error integral advances); ``ref``: the robots' reference now, if known.
        """
        cfg = self.cfg
        s = self.state
        idx = np.asarray(idx, dtype=np.int64)
        r, rv, ra = self.reference(idx) if ref is None else ref
        d = s.d[idx]
        v = s.v[idx]
        if self._obs_noise and nz is None:
            if noise_rng is not None or rngs is None:
                nz = (noise_rng if noise_rng is not None else self._fallback_rng).standard_normal((len(idx), 6))
            else:
                nz = np.stack([rngs[i].standard_normal(6) for i in idx]) if len(idx) else np.zeros((0, 6))
        base = s.base_force[idx]
        if cfg.obs_measured:
            mz = None
            if self._measured_draws:
                mz = np.stack([cast(np.random.Generator, self._meas_rngs[i]).standard_normal(6) for i in idx]) \
                    if len(idx) else np.zeros((0, 6))
            d, v = self._measured(idx, d, v, mz)
            base = self._baseline_on(idx, d, v, r, rv, ra)
        elif self._obs_noise:
            assert nz is not None
            d = d + cfg.obs_noise_position * nz[:, :3]
            v = v + cfg.obs_noise_velocity * nz[:, 3:]
        s.err_now[idx] = r - s.d[idx]
        e = r - d
        o = self.obs
        o[idx, 0:3] = d / POS_SCALE
        o[idx, 3:6] = v / VEL_SCALE
        o[idx, 6:9] = r / POS_SCALE
        o[idx, 9:12] = rv / VEL_SCALE
        o[idx, 12:15] = ra / ACC_SCALE
        o[idx, 15:18] = e / cfg.error_scale
        o[idx, 18:21] = base / FORCE_SCALE
        o[idx, 21] = np.clip(s.t[idx] / s.duration[idx], 0.0, 1.0)
        col = OBS_DIM
        if cfg.obs_previous_action:
            o[idx, col:col + 3] = s.action[idx]
            col += 3
        if cfg.obs_error_integral:
            if stepped:
                s.err_int[idx] += e / cfg.control_freq
            o[idx, col:col + 3] = s.err_int[idx] / (cfg.error_scale * ERR_INT_TIME)
            col += 3
        for k in range(1, cfg.obs_reference_preview + 1):
            _, _, ak = quintic_reference(s.t[idx] + k / cfg.control_freq, s.knots, s.via, s.nseg[idx], rows=idx)
            o[idx, col:col + 3] = ak / ACC_SCALE
            col += 3
        if cfg.obs_history:
            h = self._hist
            if stepped:
                h[idx, 1:] = h[idx, :-1]
                h[idx, 0, :6] = self._last_ev[idx]
                h[idx, 0, 6:] = s.action[idx]
            o[idx, col:col + 9 * cfg.obs_history] = h[idx].reshape(len(idx), 9 * cfg.obs_history)
            col += 9 * cfg.obs_history
        if cfg.obs_bandwidth:
            o[idx, col:col + 3] = np.log(s.gain[idx]) / self.C[servo.C_LOGBW]
            col += 3
        if cfg.obs_startup:
            k = cfg.obs_startup
            if stepped:  # this observation's velocity error is the block's entry of agent step s.steps (1..k)
                step = s.steps[idx].astype(np.int64)
                now = (step >= 1) & (step <= k)
                self._startup[idx[now], step[now] - 1] = np.clip((v[now] - rv[now]) / VEL_SCALE, -OBS_CLIP, OBS_CLIP)
            o[idx, col:col + 3 * k] = self._startup[idx].reshape(len(idx), 3 * k)
            col += 3 * k
        if cfg.obs_measurement_age:  # the measurement's timestamp: its age is the servo's measurement delay
            o[idx, col] = s.meas_delay[idx] * cfg.dt / MEASUREMENT_AGE_SCALE
            col += 1
        if self._perturbation_cols:
            o[idx, col:] = self._perturbation[idx]
        o[idx] = np.clip(o[idx], -OBS_CLIP, OBS_CLIP)
        if cfg.obs_history:
            self._last_ev[idx, :3] = o[idx, 15:18]
            self._last_ev[idx, 3:] = o[idx, 3:6]

    def _perturbation_rows(self, idx: NDArray[np.integer]) -> Array:
        """``obs_perturbation``: robots ``idx``'s perturbations of this episode (:data:`PERTURBATION_NAMES`)."""
        s = self.state
        cfg = self.cfg
        alpha = s.filter_alpha[idx]
        with np.errstate(divide="ignore"):
            # the filter's coefficient per plant step back to its time constant (alpha = 1 - exp(-dt / tau))
            tau_f = np.where(alpha > 0, -cfg.dt / np.log1p(-np.minimum(alpha, 1.0 - 1e-12)), 0.0)
        servo_si = np.stack([s.lag[idx], s.meas_delay[idx] * cfg.dt, s.cmd_delay[idx] * cfg.dt, tau_f,
                             s.sigma_pos[idx], s.sigma_vel[idx], s.sigma_act[idx], self._push_magnitude[idx]], axis=1)
        model = cfg.controller_model
        plant = np.array([[getattr(self.plant_params[i], k) for k in ("m_c", "m_L", "m_MP", "viscous_friction",
                                                                       "coulomb_friction")] for i in idx])
        nominal = np.array([model.m_c, model.m_L, model.m_MP, model.viscous_friction])
        ratio = plant[:, :4] / np.where(nominal > 0, nominal, 1.0) - 1.0
        return np.concatenate([servo_si / np.asarray(PERTURBATION_SCALES), ratio,
                               plant[:, 4:] - model.coulomb_friction], axis=1)

    def _measured(self, idx: NDArray[np.integer], d: Array, v: Array, nz: Array | None) -> tuple[Array, Array]:
        """``obs_measured``: the servo's measurement of robots ``idx`` at their current state (m, m/s).

        What the controller's next measurement reads (:meth:`_measure_generic`, the kernel's ``_measure_blk``),
        without advancing the filter or the ring: with a measurement delay, the sample the ring hands out next;
        without, the filtered state plus the measurement noise (normal draws ``nz``, (len(idx), 6)).
        """
        s = self.state
        y = np.concatenate([d, v], axis=1)
        if nz is not None:
            y[:, :3] += s.sigma_pos[idx, None] * nz[:, :3]
            y[:, 3:] += s.sigma_vel[idx, None] * nz[:, 3:]
        alpha = s.filter_alpha[idx]
        on = alpha > 0.0
        if on.any():
            f = s.filter_state[idx[on]]
            y[on] = f + alpha[on, None] * (y[on] - f)
        md = s.meas_delay[idx]
        on = md > 0
        if on.any():
            a, ring = idx[on], s.hist_meas
            y[on] = ring[a, (s.ring_head[a] + 1 - md[on]) % ring.shape[1]]
        return y[:, :3], y[:, 3:]

    def _baseline_on(self, idx: NDArray[np.integer], y: Array, yv: Array, r: Array, rv: Array, ra: Array) -> Array:
        """The baseline's force (N) on a measured state ``y``, ``yv`` of robots ``idx`` against the reference
        (with a ``reference_delay``, the reference that long ago)."""
        if self.baseline is None:
            return np.zeros_like(y)
        r, rv = self._feedback_reference(idx, r, rv)
        return np.asarray(self.baseline(y, yv, r, rv, ra), dtype=np.float64).reshape(y.shape)

    def new_info_block(self) -> NDArray[np.float64]:
        """An uninitialised (n, :data:`pdr_gym.servo.INFO_W`) float64 array for :meth:`advance`'s ``info_out``."""
        return np.empty((self.n, servo.INFO_W))

    def info_arrays(self, idx: NDArray[np.integer] | slice = slice(None), block: NDArray[np.float64] | None = None,
                    stale: NDArray[np.integer] | None = None) -> dict[str, Any]:
        """The per-robot info entries (copies: later steps do not change them).

        ``block``: the info block :meth:`advance` wrote this step (``info_out``; then ``idx`` is every robot), whose
        entries are taken as they are (no copy of the state's columns), except the rows of ``stale`` (the robots
        that did not step, or were reset since), which are copied from the state now."""
        if block is None:
            block = self.X[idx, self._info_cols].copy()  # INFO_FIELDS: contiguous columns
        else:
            if not (isinstance(idx, slice) and idx == slice(None)):
                raise ValueError(f"info_arrays: a step's info block holds every robot, so idx must be all of them "
                                 f"(slice(None)), got {idx!r}")
            if stale is not None and len(stale):
                block[stale] = self.X[stale, self._info_cols]
        out: dict[str, Any] = {key: block[:, 3 * k:3 * k + 3] for k, key in enumerate(INFO_KEYS)}
        out["status"] = self.state.status[idx].copy()
        out["time"] = self.state.t[idx].copy()
        return out


def _state_property(name: str) -> property:
    return property(lambda self: getattr(self.state, name), doc=f"``state.{name}`` (a view; see :class:`CoreState`).")


for _name in STATE_FIELDS:  # core.d is core.state.d, for every field of the layout tables
    assert not hasattr(TrackingCore, _name), _name
    setattr(TrackingCore, _name, _state_property(_name))
del _name
