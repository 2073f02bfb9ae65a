"""The batched tracking task behind both ``PDRTrackEnv`` and ``PDRTrackVectorEnv``.

One :class:`TrackingCore` holds ``N`` robots as arrays and advances all of them
with one call of the compiled servo loop (:func:`pdr_gym.servo.servo_steps`).
The single environment is a core with ``N = 1``, so the single and the vector
environment share every line of the task's logic.

A baseline that is not one of the built-in controllers (a user's
:class:`~pdr_gym.controllers.Controller`) runs on the generic path: the same
servo loop in Python with the numpy reference model, batched over the robots.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pdr_gym.config import check_keys
from pdr_gym.controllers.base import Controller
from pdr_gym.controllers import make_controller
from pdr_gym.dynamics import rk4_step, semi_implicit_euler_step
from pdr_gym.envs.config import EnvConfig
from pdr_gym.errors import ConfigError, UnreachablePoseError
from pdr_gym.kinematics import _fk_core, inverse_kinematics, min_leg_elevation
from pdr_gym.params import RobotParams
from pdr_gym import servo
from pdr_gym.trajectory import paper_trajectory, random_trajectory, ViaPointTrajectory

__all__ = [
    "TrackingCore", "make_baseline", "OBS_DIM", "OBS_NAMES",
    "TRAINING_SEED_LIMIT", "TEST_SEED_BASE", "VALIDATION_SEED_BASE", "SET_SIZE_LIMIT",
    "training_seed", "validation_seeds", "test_seeds", "heldout_seeds", "trajectory_set",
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
#: Observations are clipped to +-OBS_CLIP (only reached far outside normal operation,
#: e.g. a tracking error beyond 10 cm), so the observation space is bounded.
OBS_CLIP = 20.0

# ---- the three trajectory sets (seeds of ``random_trajectory``), disjoint by construction:
#: training resets draw their trajectory seed uniformly from ``[0, TRAINING_SEED_LIMIT)``;
TRAINING_SEED_LIMIT = 1_000_000
#: the test set, ``test_seeds(n)``: ``TEST_SEED_BASE + k`` (the former "held-out" set, kept so
#: that published numbers stay comparable); only for reporting;
TEST_SEED_BASE = 1_000_000
#: the validation set, ``validation_seeds(n)``: ``VALIDATION_SEED_BASE + k``; for every choice
#: (best-model selection, early stopping, tuning);
VALIDATION_SEED_BASE = 2_000_000
#: at most this many seeds in each of the validation and test sets (so they never overlap).
SET_SIZE_LIMIT = 1_000_000
#: Old name of :data:`TEST_SEED_BASE`.
HELDOUT_SEED_BASE = TEST_SEED_BASE

_RESET_OPTIONS = ("trajectory_seed", "via_points")


@functools.lru_cache(maxsize=4096)
def _seeded_trajectory(seed: int, n_via_points: int, params: RobotParams, segment_time: float) -> ViaPointTrajectory:
    """The random trajectory of ``seed`` (cached: evaluation sets reuse their seeds)."""
    return random_trajectory(np.random.default_rng(seed), n_via_points, params, segment_time)


def _set_size(n: Any, name: str) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= SET_SIZE_LIMIT:
        raise ConfigError(f"{name}: n must be an integer in [0, {SET_SIZE_LIMIT}], got {n!r}")
    return int(n)


def training_seed(rng: np.random.Generator) -> int:
    """The trajectory seed of a training reset: uniform on ``[0, TRAINING_SEED_LIMIT)``, never a validation or test seed."""
    return int(rng.integers(0, TRAINING_SEED_LIMIT))


def validation_seeds(n: int = 50) -> list[int]:
    """The first ``n`` trajectory seeds of the validation set: for model selection, early stopping and tuning."""
    return list(range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + _set_size(n, "validation_seeds")))


def test_seeds(n: int = 50) -> list[int]:
    """The first ``n`` trajectory seeds of the test set: for reported results only."""
    return list(range(TEST_SEED_BASE, TEST_SEED_BASE + _set_size(n, "test_seeds")))


test_seeds.__test__ = False  # type: ignore[attr-defined]  # not a pytest test when imported into a test module

#: Old name of :func:`test_seeds` (the held-out set is the test set).
heldout_seeds = test_seeds


def trajectory_set(seed: int) -> str:
    """Which set a trajectory seed belongs to: ``"training"``, ``"test"``, ``"validation"`` or ``"none"``."""
    if 0 <= seed < TRAINING_SEED_LIMIT:
        return "training"
    if TEST_SEED_BASE <= seed < TEST_SEED_BASE + SET_SIZE_LIMIT:
        return "test"
    if VALIDATION_SEED_BASE <= seed < VALIDATION_SEED_BASE + SET_SIZE_LIMIT:
        return "validation"
    return "none"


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


class TrackingCore:
    """``N`` robots tracking quintic references, stepped together.

    Args:
        num_envs: number of robots.
        config: the task's options.
    """

    def __init__(self, num_envs: int, config: EnvConfig) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.n = int(num_envs)
        self.cfg = config
        p = config.params
        self.baseline = make_baseline(config.baseline, config.baseline_kwargs, config.controller_model)
        self.residual_scale = config.effective_residual_scale
        S = servo
        perturbed = config.loop_perturbed
        hm, hc = config.meas_delay_steps + 1, config.command_delay_steps + 1
        task = S.pack_task(config.error_scale, config.action_cost, config.max_step_cost, config.termination_penalty,
                           OBS_CLIP, POS_SCALE, VEL_SCALE, ACC_SCALE, FORCE_SCALE, config.integrator,
                           config.integrator_substeps)
        try:
            S.pack_controller(self.baseline)
            self.compiled = True
        except TypeError:  # a user's Controller: the generic Python path
            self.compiled = False
        self.C, model_row = S.pack_constants(self.baseline if self.compiled else None, task, config.dt, config.n_sub,
                                             config.min_elevation, self.residual_scale, hm, hc, perturbed)
        if config.action_delay:
            self.C[S.C_OWNRES] = 0.0  # the residual is the delayed action, written here
        self.nominal_row = S.pack_params(p)
        n = self.n
        # the batch lives in packed arrays handed to the kernel: R (per-robot constants: plant and controller-model
        # parameters, via points, knot times), X (float state), Z (int counters); the names below are views
        self.k_max = max(11, config.n_via_points + 1)
        self.R = np.zeros((n, S.r_layout(self.k_max)[-1]))
        self.X = np.zeros((n, S.NX + 6 * hm + 3 * hc))
        self.Z = np.zeros((n, S.NZ), dtype=np.int64)
        self._bind_views()
        self.plant[:] = self.nominal_row
        self.model[:] = model_row if model_row is not None else self.nominal_row
        self.plant_params: list[RobotParams] = [p] * n
        X, Z = self.X, self.Z
        self.duration[:] = 1.0
        self.max_steps[:] = 1
        self.nseg[:] = 1
        self.delay_buf = np.zeros((config.action_delay, n, 3))
        # servo-loop perturbations (see pdr_gym.servo.servo_steps)
        X[:, S.X_SIGP] = config.meas_noise_position
        X[:, S.X_SIGV] = config.meas_noise_velocity
        X[:, S.X_SIGA] = config.actuator_noise
        X[:, S.X_LAG] = config.actuator_lag
        fc = config.meas_filter_cutoff
        X[:, S.X_FALPHA] = 1.0 - np.exp(-2.0 * np.pi * fc * config.dt) if fc > 0 else 0.0
        Z[:, S.Z_MDELAY] = config.meas_delay_steps
        Z[:, S.Z_ADELAY] = config.command_delay_steps
        self._no_noise = np.zeros((n, 0, 9))
        pu = dict(config.pushes or {})
        self.n_pushes = int(pu.get("count", 3)) if config.pushes is not None else 0
        self.push_force = float(pu.get("force", 5.0))
        self.push_duration = float(pu.get("duration", 0.1))
        self.push_sched = np.zeros((n, max(self.n_pushes, 1), 5))  # start (s), end (s), Fx, Fy, Fz (N)
        self.obs = np.zeros((n, OBS_DIM), dtype=np.float32)
        # per-step decisions made once (the single env's step costs a few microseconds)
        self._kernel = servo.kernel_for(n)
        self._work = np.empty(servo.NW * servo.BLOCK)  # the serial kernel's scratch
        self._loop_noise = config.loop_noise
        self._obs_noise = config.obs_noise_position > 0 or config.obs_noise_velocity > 0
        self._delay = config.action_delay > 0
        # per-robot noise draws of one agent step: the servo loop's (n_sub x 9), then the observation's (6)
        self._noise_width = (9 * config.n_sub if self._loop_noise else 0, 6 if self._obs_noise else 0)
        self._noise_buf = np.zeros((n, sum(self._noise_width)))
        # nothing to do in Python around the kernel: no action delay, pushes, noise or custom controller
        self._kernel_only = (self.compiled and not self._delay and not self._loop_noise and not self._obs_noise
                             and not self.n_pushes)
        self._paper: ViaPointTrajectory | None = None
        self._seed_cursor = 0
        self._fallback_rng = np.random.default_rng(0)
        if perturbed and not self.compiled:
            raise ConfigError(
                "servo-loop perturbations (meas_noise_*, meas_filter_cutoff, meas_delay, command_delay, actuator_noise, "
                "actuator_lag) need a built-in baseline (fuzzy, pd, computed_torque or None); a custom Controller "
                "runs on the generic Python path, which does not model them"
            )

    # ------------------------------------------------------------------ packed arrays, copies
    #: attributes that are views into the packed arrays R, X, Z (rebuilt by :meth:`_bind_views`, never pickled:
    #: a pickled view would come back as an independent copy that the kernel no longer writes)
    _VIEWS = ("plant", "model", "via", "knots", "d", "v", "t", "residual", "push", "action", "sq_err", "max_err",
              "sq_force", "base_force", "applied", "reward", "duration", "err_now", "status", "steps", "max_steps",
              "nseg", "term", "trunc", "hist_meas", "hist_cmd")

    def _bind_views(self) -> None:
        """(Re)create the named views into the packed arrays ``R``, ``X``, ``Z``."""
        S = servo
        n, R, X, Z = self.n, self.R, self.X, self.Z
        o_plant, o_model, o_via, o_knots, width = S.r_layout(self.k_max)
        assert R.shape == (n, width)
        self.plant = R[:, o_plant:o_plant + S.N_PARAMS]
        self.model = R[:, o_model:o_model + S.N_PARAMS]
        self.via = R[:, o_via:o_knots].reshape(n, self.k_max, 3)
        self.knots = R[:, o_knots:width]
        self.d = X[:, S.X_D:S.X_D + 3]
        self.v = X[:, S.X_V:S.X_V + 3]
        self.t = X[:, S.X_T]
        self.residual = X[:, S.X_RES:S.X_RES + 3]
        self.push = X[:, S.X_PUSH:S.X_PUSH + 3]
        self.action = X[:, S.X_ACT:S.X_ACT + 3]
        self.sq_err = X[:, S.X_SQE:S.X_SQE + 3]
        self.max_err = X[:, S.X_MAXE:S.X_MAXE + 3]
        self.sq_force = X[:, S.X_SQF:S.X_SQF + 3]
        self.base_force = X[:, S.X_BASE:S.X_BASE + 3]
        self.applied = X[:, S.X_APPL:S.X_APPL + 3]
        self.reward = X[:, S.X_REW]
        self.duration = X[:, S.X_DUR]
        self.err_now = X[:, S.X_ERR:S.X_ERR + 3]
        self.status = Z[:, S.Z_STATUS]
        self.steps = Z[:, S.Z_STEPS]
        self.max_steps = Z[:, S.Z_MAXSTEPS]
        self.nseg = Z[:, S.Z_NSEG]
        self.term = Z[:, S.Z_TERM]
        self.trunc = Z[:, S.Z_TRUNC]
        hm = self.cfg.meas_delay_steps + 1
        self.hist_meas = X[:, S.NX:S.NX + 6 * hm].reshape(n, hm, 6)
        self.hist_cmd = X[:, S.NX + 6 * hm:].reshape(n, self.cfg.command_delay_steps + 1, 3)
        assert np.shares_memory(self.via, R) and np.shares_memory(self.hist_cmd, X)

    def __getstate__(self) -> dict[str, Any]:
        # the packed arrays travel, their views and the kernel handle are rebuilt (see __setstate__)
        state = self.__dict__.copy()
        for name in (*self._VIEWS, "_kernel", "_work"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()
        self._kernel = servo.kernel_for(self.n)
        self._work = np.empty(servo.NW * servo.BLOCK)

    def ensure_via_capacity(self, k: int) -> None:
        """Make room in ``R`` for trajectories of ``k`` via points (the kernel reads the width from ``R``)."""
        if k <= self.k_max:
            return
        old_k, plant, model, via, knots = self.k_max, self.plant, self.model, self.via, self.knots
        self.k_max = int(k)
        self.R = np.zeros((self.n, servo.r_layout(self.k_max)[-1]))
        self._bind_views()
        self.plant[:] = plant
        self.model[:] = model
        self.via[:, :old_k] = via
        self.via[:, old_k:] = via[:, -1:]  # every robot rests at its last point, as before
        self.knots[:, :old_k] = knots
        self.knots[:, old_k:] = knots[:, -1:]

    def show_robot(self, src: TrackingCore, i: int) -> None:
        """Copy what a drawing needs of robot ``i`` of ``src`` (pose, time, trajectory) into robot 0 of this core."""
        self.ensure_via_capacity(src.k_max)
        k = src.k_max
        for name in ("d", "v", "t", "nseg", "duration"):
            getattr(self, name)[0] = getattr(src, name)[i]
        self.via[0, :k] = src.via[i]
        self.knots[0, :k] = src.knots[i]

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
        params = cfg.params  # planned on the configured robot, as every trajectory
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
        seed = options.get("trajectory_seed")
        if seed is None and cfg.trajectory_seeds is not None:
            seed = cfg.trajectory_seeds[self._seed_cursor % len(cfg.trajectory_seeds)]
            self._seed_cursor += 1
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ConfigError(f"options['trajectory_seed'] must be a non-negative integer, got {seed!r}")
        else:
            seed = training_seed(rng)
        return _seeded_trajectory(int(seed), cfg.n_via_points, params, cfg.segment_time)

    def _sample_params(self, rng: np.random.Generator) -> RobotParams:
        cfg = self.cfg
        if not cfg.randomize:
            return cfg.params
        changes = {k: getattr(cfg.params, k) * (1.0 + rng.uniform(-f, f)) for k, f in cfg.randomize.items()}
        return cfg.params.replace(**changes)

    def reset_envs(self, idx: Sequence[int] | NDArray[np.integer], rngs: Sequence[np.random.Generator], options: Mapping[str, Any] | None) -> None:
        """Reset robots ``idx`` (each with its own generator) and write their observations."""
        options = dict(options or {})
        check_keys(options.keys(), _RESET_OPTIONS, "reset options")
        cfg = self.cfg
        given = self._options_trajectory(options)
        if given is not None:
            self.ensure_via_capacity(given.via_points.shape[0])
        for i in idx:
            rng = rngs[i]
            params = self._sample_params(rng)
            # planned on the configured robot, before randomisation (only geometry and travel matter)
            traj = given if given is not None else self._trajectory(rng, cfg.params, options)
            vp, kt = traj.via_points, traj.knot_times
            k = vp.shape[0]
            self.via[i, k:] = vp[-1]
            self.via[i, :k] = vp
            self.knots[i, k:] = kt[-1]
            self.knots[i, :k] = kt
            self.nseg[i] = k - 1
            self.duration[i] = kt[-1]
            self.max_steps[i] = int(round(float(kt[-1]) * cfg.control_freq))
            self.plant[i] = self.nominal_row if params is cfg.params else servo.pack_params(params)
            self.plant_params[i] = params
            self.d[i] = vp[0]
            if self.n_pushes:
                starts = np.sort(rng.uniform(0.0, max(traj.duration - self.push_duration, 0.0), self.n_pushes))
                direction = rng.standard_normal((self.n_pushes, 3))
                direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                self.push_sched[i, :, 0] = starts
                self.push_sched[i, :, 1] = starts + self.push_duration
                self.push_sched[i, :, 2:] = self.push_force * direction
        # what every reset robot starts from, for all of them at once
        S = servo
        idx = np.asarray(idx, dtype=np.int64)
        X, Z = self.X, self.Z
        X[idx, S.X_V:S.X_V + 3] = 0.0
        X[idx, S.X_T] = 0.0
        X[idx, S.X_ERR:S.X_PUSH + 3] = 0.0  # error, forces, sums, residual, push
        X[idx, S.X_QACT:S.X_QACT + 3] = 0.0
        X[idx, S.X_FILT:S.X_FILT + 3] = self.d[idx]
        X[idx, S.X_FILT + 3:S.X_FILT + 6] = 0.0
        self.hist_meas[idx, :, :3] = self.d[idx][:, None, :]
        self.hist_meas[idx, :, 3:] = 0.0
        self.hist_cmd[idx] = 0.0
        Z[idx, S.Z_STATUS] = S.STATUS_OK
        Z[idx, S.Z_STEPS] = 0
        Z[idx, S.Z_HEAD] = 0
        Z[idx, S.Z_SEG] = 0
        if self.delay_buf.shape[0]:
            self.delay_buf[:, idx] = 0.0
        self.base_force[idx] = self._baseline_now(idx)
        self._write_obs(idx, rngs)

    # ------------------------------------------------------------------ step
    def _ref_arrays(self, idx: NDArray[np.integer]) -> tuple[Array, Array, Array]:
        """Vectorised quintic reference at the current time of robots ``idx``."""
        t = self.t[idx]
        kn = self.knots[idx]
        ns = self.nseg[idx]
        seg = np.clip(np.sum(kn[:, 1:] <= t[:, None], axis=1), 0, ns - 1)
        rows = np.arange(len(idx))
        t0 = kn[rows, seg]
        T = kn[rows, seg + 1] - t0
        s = np.clip((t - t0) / T, 0.0, 1.0)
        q0 = self.via[idx, seg]
        dq = self.via[idx, seg + 1] - q0
        s2, s3 = s * s, s * s * s
        pos = q0 + dq * (10 * s3 - 15 * s3 * s + 6 * s3 * s2)[:, None]
        vel = dq * ((30 * s2 - 60 * s3 + 30 * s3 * s) / T)[:, None]
        acc = dq * ((60 * s - 180 * s2 + 120 * s3) / (T * T))[:, None]
        return pos, vel, acc

    def _baseline_now(self, idx: NDArray[np.integer]) -> Array:
        if self.baseline is None:
            return np.zeros((len(idx), 3))
        r, rv, ra = self._ref_arrays(idx)
        return np.asarray(self.baseline(self.d[idx], self.v[idx], r, rv, ra), dtype=np.float64).reshape(len(idx), 3)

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
    ) -> None:
        """Advance robots where ``stepping`` by one agent step and write their observations.

        ``action`` is the agents' normalised action (N, 3); it must be finite
        (``ValueError`` otherwise, before anything changes) and is clipped to
        [-1, 1]. Noise (the servo loop's, then the observation's), if configured,
        is drawn from ``rngs[i]`` for each stepping robot ``i``, exactly as a
        single env draws it from its own generator (or, without ``rngs``, from
        ``noise_rng`` for the batch). Reward and episode flags land in
        ``reward``, ``term``, ``trunc`` (valid where ``stepping``).
        """
        a = self.coerce_actions(action)
        if self._kernel_only:  # the common task: the step is the kernel call (it checks and clips the actions)
            bad = self._kernel(self.X, self.Z, self.R, self.C, self.obs, a, stepping, self._no_noise, self._work)
            if bad >= 0:
                self._raise_non_finite(a, bad)
            return
        cfg = self.cfg
        if self._delay:
            self._check_finite(a, stepping)
            res = np.clip(a, -1.0, 1.0) * self.residual_scale
            applied_res = self.delay_buf[0].copy()
            self.delay_buf[:-1] = self.delay_buf[1:]
            self.delay_buf[-1] = np.where(stepping[:, None], res, self.delay_buf[-1])
            self.residual[stepping] = applied_res[stepping]
        if self.n_pushes:
            ps = self.push_sched
            on = (self.t[:, None] >= ps[:, :, 0]) & (self.t[:, None] < ps[:, :, 1])
            self.push[:] = np.einsum("np,npk->nk", on.astype(np.float64), ps[:, :, 2:])
        noise, obs_nz = self._no_noise, None
        if self._loop_noise or self._obs_noise:
            if not np.isfinite(a).all():  # before any draw: a refused action changes nothing
                self._check_finite(a, stepping)
            noise, obs_nz = self._draw_noise(np.flatnonzero(stepping), rngs, noise_rng)
        if self.compiled:
            bad = self._kernel(self.X, self.Z, self.R, self.C, self.obs, a, stepping, noise, self._work)
            if bad >= 0:
                self._raise_non_finite(a, bad)
        else:
            self._check_finite(a, stepping)
            idx = np.flatnonzero(stepping)
            ac = np.clip(a[idx], -1.0, 1.0)
            self.action[idx] = ac
            if not self._delay:
                self.residual[idx] = ac * self.residual_scale
            self._step_generic(idx)
            self.steps[idx] += 1
            cost = np.minimum(np.mean(self.sq_err[idx], axis=1) / cfg.n_sub / cfg.error_scale**2, cfg.max_step_cost)
            rew = -cost - cfg.action_cost * np.mean(ac**2, axis=1)
            te = self.status[idx] != servo.STATUS_OK
            self.reward[idx] = np.where(te, rew - cfg.termination_penalty, rew)
            self.term[idx] = te
            self.trunc[idx] = (self.steps[idx] >= self.max_steps[idx]) & ~te
            if not self._obs_noise:
                self._write_obs(idx)
        if self._obs_noise:
            self._write_obs(np.flatnonzero(stepping), nz=obs_nz)

    def step(
        self,
        action: Any,
        stepping: NDArray[np.bool_],
        rngs: Sequence[np.random.Generator] | None = None,
        noise_rng: np.random.Generator | None = None,
    ) -> tuple[Array, NDArray[np.bool_], NDArray[np.bool_]]:
        """:meth:`advance`, returning ``(reward, terminated, truncated)``, each (N,), False/0 where not stepping."""
        self.advance(action, stepping, rngs, noise_rng)
        term = self.term.astype(bool)
        trunc = self.trunc.astype(bool)
        if stepping.all():
            return self.reward.copy(), term, trunc
        return np.where(stepping, self.reward, 0.0), term & stepping, trunc & stepping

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

    def _step_generic(self, idx: NDArray[np.integer]) -> None:
        """Python servo loop with the numpy model, for user controllers."""
        cfg = self.cfg
        ctrl = self.baseline
        step_fn = rk4_step if cfg.integrator == "rk4" else semi_implicit_euler_step
        h = cfg.dt / cfg.integrator_substeps
        self.sq_err[idx] = 0.0
        self.max_err[idx] = 0.0
        self.sq_force[idx] = 0.0
        self.status[idx] = servo.STATUS_OK
        alive = idx.copy()
        for _ in range(cfg.n_sub):
            if len(alive) == 0:
                break
            r, rv, ra = self._ref_arrays(alive)
            d, v = self.d[alive], self.v[alive]
            self.sq_err[alive] += (r - d) ** 2
            self.max_err[alive] = np.maximum(self.max_err[alive], np.abs(r - d))
            base = np.zeros_like(d) if ctrl is None else np.asarray(ctrl(d, v, r, rv, ra), dtype=np.float64).reshape(d.shape)
            fmax = self.plant[alive, servo.IDX_FMAX][:, None]
            Q = np.clip(base + self.residual[alive], -fmax, fmax)
            self.sq_force[alive] += Q * Q
            self.applied[alive] = Q
            nd = np.empty_like(d)
            nv = np.empty_like(v)
            ok_num = np.zeros(len(alive), dtype=bool)
            elev_ok = np.zeros(len(alive), dtype=bool)
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                for g_params in {id(self.plant_params[i]): self.plant_params[i] for i in alive}.values():
                    sel = np.array([self.plant_params[i] is g_params for i in alive])
                    try:
                        x, y = d[sel], v[sel]
                        for _ in range(cfg.integrator_substeps):
                            x, y = step_fn(x, y, Q[sel], h, g_params, self.push[alive][sel])
                        nd[sel], nv[sel] = x, y
                    except UnreachablePoseError:
                        nd[sel], nv[sel] = np.nan, np.nan
                    P, disc = _fk_core(nd[sel], g_params)
                    ok_num[sel] = np.all(np.isfinite(nd[sel]) & np.isfinite(nv[sel]), axis=1) & (disc > 0)
                    elev_ok[sel] = min_leg_elevation(P, nd[sel], g_params) >= cfg.min_elevation
            lo = self.plant[alive, servo.IDX_DMIN][:, None]
            hi = self.plant[alive, servo.IDX_DMAX][:, None]
            in_lim = np.all((nd >= lo) & (nd <= hi), axis=1)
            st = np.where(~ok_num, servo.STATUS_DIVERGED, np.where(~in_lim, servo.STATUS_JOINT_LIMIT,
                          np.where(~elev_ok, servo.STATUS_SINGULAR, servo.STATUS_OK)))
            upd = ok_num
            self.d[alive[upd]] = nd[upd]
            self.v[alive[upd]] = nv[upd]
            self.t[alive[upd]] += cfg.dt
            self.status[alive] = st
            alive = alive[st == servo.STATUS_OK]
        self.base_force[idx] = self._baseline_now(idx)

    # ------------------------------------------------------------------ observation
    def _write_obs(self, idx: NDArray[np.integer], rngs: Sequence[np.random.Generator] | None = None,
                   noise_rng: np.random.Generator | None = None, nz: Array | None = None) -> None:
        """Observations of robots ``idx``; observation noise ``nz`` (len(idx), 6), or drawn here."""
        cfg = self.cfg
        idx = np.asarray(idx, dtype=np.int64)
        r, rv, ra = self._ref_arrays(idx)
        d = self.d[idx]
        v = self.v[idx]
        if cfg.obs_noise_position > 0 or cfg.obs_noise_velocity > 0:
            if nz is None and (noise_rng is not None or rngs is None):
                nz = (noise_rng if noise_rng is not None else self._fallback_rng).standard_normal((len(idx), 6))
            elif nz is None:
                nz = np.stack([rngs[i].standard_normal(6) for i in idx]) if len(idx) else np.zeros((0, 6))
            d = d + cfg.obs_noise_position * nz[:, :3]
            v = v + cfg.obs_noise_velocity * nz[:, 3:]
        self.err_now[idx] = r - self.d[idx]
        o = self.obs
        o[idx, 0:3] = d / POS_SCALE
        o[idx, 3:6] = v / VEL_SCALE
        o[idx, 6:9] = r / POS_SCALE
        o[idx, 9:12] = rv / VEL_SCALE
        o[idx, 12:15] = ra / ACC_SCALE
        o[idx, 15:18] = (r - d) / cfg.error_scale
        o[idx, 18:21] = self.base_force[idx] / FORCE_SCALE
        o[idx, 21] = np.clip(self.t[idx] / self.duration[idx], 0.0, 1.0)
        o[idx] = np.clip(o[idx], -OBS_CLIP, OBS_CLIP)

    def info_arrays(self, idx: NDArray[np.integer] | slice = slice(None)) -> dict[str, Any]:
        """The per-robot info entries (copies: later steps do not change them)."""
        S = servo
        block = self.X[idx, S.X_ERR:S.X_SQF + 3].copy()  # the seven 3-vectors are contiguous columns
        return {
            "tracking_error": block[:, 0:3],
            "baseline_force": block[:, 3:6],
            "applied_force": block[:, 6:9],
            "residual_force": block[:, 9:12],
            "sq_error_sum": block[:, 12:15],
            "max_error": block[:, 15:18],
            "sq_force_sum": block[:, 18:21],
            "status": self.status[idx].copy(),
            "time": self.t[idx].copy(),
        }
