"""Options of ``PDR-Track-v0``, validated in one place (defaults mirrored in ``configs/env/default.yaml``)."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from pdr_gym.config import check_keys, load_yaml
from pdr_gym.controllers import CONTROLLER_NAMES, ComputedTorqueController, Controller, PDController
from pdr_gym.dynamics import INTEGRATORS
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = ["EnvConfig", "BASELINES", "RANDOMIZABLE", "SERVO_RANDOMIZABLE", "COST_SHAPES", "RANDOMIZE_MODES", "PERTURBATIONS",
           "SERVO_STARTS", "ACTION_MODES"]

#: Names accepted by ``baseline=`` (besides ``None`` and a :class:`Controller` instance): the controller registry's.
BASELINES = CONTROLLER_NAMES
#: RobotParams fields that ``randomize=`` may vary (fraction of the nominal value, uniform +-).
RANDOMIZABLE = ("m_c", "m_L", "m_MP", "viscous_friction", "coulomb_friction", "g")
#: Servo-loop perturbations that ``randomize=`` may draw per episode and per robot, uniform in ``[low, high]``
#: (SI units, as the option of the same name): lags and delays in s, noise stds in m, m/s and N, the push force
#: in N (with ``pushes``). Their values replace the fixed option for the episode.
SERVO_RANDOMIZABLE = {"actuator_lag": "s", "meas_delay": "s", "command_delay": "s", "meas_noise_position": "m",
                      "meas_noise_velocity": "m/s", "actuator_noise": "N", "push_force": "N", "meas_filter_cutoff": "Hz"}
#: Shapes of the per-step tracking cost ``f(m)``, ``m = mean(e^2) / error_scale^2``: ``m``, ``log(1 + m)``,
#: ``sqrt(1 + m) - 1`` (pseudo-Huber).
COST_SHAPES = ("quadratic", "log", "huber")
#: How ``randomize=`` draws per episode: ``"all"`` of its entries at once, or ``"one"`` of them, chosen uniformly
#: among the entries and a nominal episode (the others take their configured values), as the robustness sweeps vary
#: one factor at a time.
RANDOMIZE_MODES = ("all", "one")
#: What the command delay line and the actuator lag hold at an episode's start (``servo_start``): ``"unloaded"``
#: 0 N (v0, v1: the robot falls under gravity until the first command arrives), ``"holding"`` the force that holds
#: the plant at rest at its first pose (its gravity load; as if the servo had held that pose before t = 0)
SERVO_STARTS = ("unloaded", "holding")
#: What the agent's action sets (``action_mode``): ``"force"`` a residual force added to the baseline's (v0, v1), or
#: ``"bandwidth"`` each joint's feedback bandwidth of a PD or computed-torque baseline, scaled by
#: ``s = bandwidth_ratio ** a`` (gains ``kp s^2``, ``kd s``: the damping ratio stays; ``a = 0`` is the baseline), as in
#: variable-impedance action spaces (Martin-Martin et al., IROS 2019)
ACTION_MODES = ("force", "bandwidth")
#: The controllers ``action_mode="bandwidth"`` can scale (those with feedback gains ``kp``, ``kd``), and their names.
_BANDWIDTH_CLASSES = (PDController, ComputedTorqueController)
BANDWIDTH_BASELINES = tuple(cls.name for cls in _BANDWIDTH_CLASSES)
#: The entries ``obs_perturbation`` may append (privileged: this episode's perturbations; ``True`` appends all, a list
#: the named ones, in this order): see :data:`pdr_gym.envs.core.PERTURBATION_NAMES` for their units.
PERTURBATIONS = ("actuator_lag", "meas_delay", "command_delay", "meas_filter", "meas_noise_position",
                 "meas_noise_velocity", "actuator_noise", "push_force", "m_c", "m_L", "m_MP", "viscous_friction",
                 "coulomb_friction")


@dataclass(frozen=True)
class EnvConfig:
    """All options of :class:`~pdr_gym.envs.PDRTrackEnv` (keyword arguments of ``gym.make``).

    See the environment's docstring for their meaning; units are SI.
    """

    params: RobotParams | Mapping[str, Any] | str | None = field(default_factory=RobotParams)
    model_params: RobotParams | Mapping[str, Any] | str | None = None
    baseline: str | Controller | None = "fuzzy"
    baseline_kwargs: Mapping[str, Any] | None = None
    trajectory: str = "paper"
    n_via_points: int = 5
    trajectory_seeds: tuple[int, ...] | None = None
    segment_time: float = 1.0
    sim_freq: float = 1000.0
    control_freq: float = 100.0
    integrator: str = "rk4"
    integrator_substeps: int = 1
    residual_scale: float | None = None
    error_scale: float = 0.005
    action_cost: float = 0.01
    max_step_cost: float = 10.0
    termination_penalty: float = 500.0
    randomize: Mapping[str, float] | None = None
    obs_noise_position: float = 0.0
    obs_noise_velocity: float = 0.0
    action_delay: int = 0
    min_elevation: float = 0.1
    meas_noise_position: float = 0.0
    meas_noise_velocity: float = 0.0
    meas_filter_cutoff: float = 0.0
    meas_delay: float = 0.0
    command_delay: float = 0.0
    actuator_noise: float = 0.0
    actuator_lag: float = 0.0
    pushes: Mapping[str, float] | None = None
    action_rate_cost: float = 0.0
    cost_shape: str = "quadratic"
    obs_previous_action: bool = False
    obs_measured: bool = False
    obs_error_integral: bool = False
    obs_reference_preview: int = 0
    obs_history: int = 0
    obs_perturbation: bool | Sequence[str] = False
    obs_bandwidth: bool = False
    obs_startup: int = 0
    obs_measurement_age: bool = False
    action_mean_cost: float = 0.0
    action_mean_tau: float = 0.1
    randomize_mode: str = "all"
    residual_damping: float = 0.0
    servo_start: str = "unloaded"
    action_mode: str = "force"
    bandwidth_ratio: float = 3.0
    bandwidth_tau: float = 0.0
    bandwidth_start: float = 0.0

    def __post_init__(self) -> None:
        # a numpy scalar (np.int64(5), np.float32(1000), in pushes or randomize too) is the Python number it holds
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.generic):
                object.__setattr__(self, f.name, v.item())
        for name in ("pushes", "randomize"):
            m = getattr(self, name)
            if isinstance(m, Mapping):
                object.__setattr__(self, name, {k: v.item() if isinstance(v, np.generic) else v for k, v in m.items()})
        object.__setattr__(self, "params", RobotParams.coerce(self.params))
        if self.model_params is not None:
            object.__setattr__(self, "model_params", RobotParams.coerce(self.model_params))
        b = self.baseline
        if not (b is None or isinstance(b, Controller) or b in BASELINES):
            raise ConfigError(
                f"baseline must be one of {BASELINES}, None, or a pdr_gym.controllers.Controller, got {b!r}"
            )
        if self.baseline_kwargs is not None and not isinstance(self.baseline_kwargs, Mapping):
            raise ConfigError(f"baseline_kwargs must be a mapping, got {type(self.baseline_kwargs).__name__}")
        if self.trajectory not in ("paper", "random"):
            raise ConfigError(f"trajectory must be 'paper' or 'random', got {self.trajectory!r}")
        if self.trajectory_seeds is not None:
            try:
                seeds = tuple(int(x) for x in self.trajectory_seeds)
            except (TypeError, ValueError):
                raise ConfigError(f"trajectory_seeds must be a sequence of integers, got {self.trajectory_seeds!r}") from None
            if not seeds or any(x < 0 for x in seeds):
                raise ConfigError(f"trajectory_seeds must be a non-empty sequence of integers >= 0, got {self.trajectory_seeds!r}")
            if self.trajectory != "random":
                raise ConfigError("trajectory_seeds requires trajectory='random'")
            object.__setattr__(self, "trajectory_seeds", seeds)
        if isinstance(self.n_via_points, bool) or not isinstance(self.n_via_points, int) or not 1 <= self.n_via_points <= 100:
            raise ConfigError(f"n_via_points must be an integer in [1, 100], got {self.n_via_points!r}")
        self._positive("segment_time", "s")
        self._positive("sim_freq", "Hz")
        self._positive("control_freq", "Hz")
        ratio = self.sim_freq / self.control_freq
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ConfigError(
                f"sim_freq / control_freq must be a positive integer (plant steps per agent step), "
                f"got sim_freq={self.sim_freq}, control_freq={self.control_freq}"
            )
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"integrator must be one of {tuple(INTEGRATORS)} (RK4, semi-implicit Euler, the step's "
                              f"acceleration held), got {self.integrator!r}")
        if isinstance(self.integrator_substeps, bool) or not isinstance(self.integrator_substeps, int) or not 1 <= self.integrator_substeps <= 1000:
            raise ConfigError(f"integrator_substeps must be an integer in [1, 1000], got {self.integrator_substeps!r}")
        if self.residual_scale is not None:
            self._positive("residual_scale", "N")
        self._positive("error_scale", "m")
        self._nonneg("action_cost")
        self._nonneg("action_rate_cost")
        if self.cost_shape not in COST_SHAPES:
            raise ConfigError(f"cost_shape must be one of {COST_SHAPES}, got {self.cost_shape!r}")
        if not isinstance(self.obs_previous_action, (bool, np.bool_)):
            raise ConfigError(f"obs_previous_action must be true or false, got {self.obs_previous_action!r}")
        object.__setattr__(self, "obs_previous_action", bool(self.obs_previous_action))
        op = self.obs_perturbation
        if isinstance(op, (list, tuple)):
            check_keys(op, PERTURBATIONS, "obs_perturbation")
            if not op or len(set(op)) != len(op):
                raise ConfigError(f"obs_perturbation must be true, false or a non-empty list of distinct names from "
                                  f"{PERTURBATIONS}, got {op!r}")
            object.__setattr__(self, "obs_perturbation", tuple(op))
        elif not isinstance(op, (bool, np.bool_)):
            raise ConfigError(f"obs_perturbation must be true, false or a list of names from {PERTURBATIONS}, got {op!r}")
        for name in ("obs_measured", "obs_error_integral", "obs_bandwidth", "obs_measurement_age"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ConfigError(f"{name} must be true or false, got {getattr(self, name)!r}")
            object.__setattr__(self, name, bool(getattr(self, name)))
        ahead = self.obs_reference_preview
        if isinstance(ahead, bool) or not isinstance(ahead, int) or not 0 <= ahead <= 50:
            raise ConfigError(f"obs_reference_preview must be an integer number of agent steps in [0, 50], got {ahead!r}")
        hist = self.obs_history
        if isinstance(hist, bool) or not isinstance(hist, int) or not 0 <= hist <= 20:
            raise ConfigError(f"obs_history must be an integer number of agent steps in [0, 20], got {hist!r}")
        su = self.obs_startup
        if isinstance(su, bool) or not isinstance(su, (int, np.integer)) or not 0 <= su <= 100:
            raise ConfigError(f"obs_startup must be an integer number of agent steps in [0, 100], got {su!r}")
        object.__setattr__(self, "obs_startup", int(su))
        self._nonneg("action_mean_cost")
        self._positive("action_mean_tau", "s")
        self._nonneg("residual_damping")
        if self.servo_start not in SERVO_STARTS:
            raise ConfigError(f"servo_start must be one of {SERVO_STARTS} (what the command delay line and the actuator "
                              f"lag hold at t = 0: 0 N, or the force holding the robot at rest), got {self.servo_start!r}")
        if self.action_mode not in ACTION_MODES:
            raise ConfigError(f"action_mode must be one of {ACTION_MODES} (the action is a residual force, or scales the "
                              f"baseline's feedback bandwidth), got {self.action_mode!r}")
        self._within("bandwidth_ratio", 1.0, 100.0, "a number in (1, 100] (the bandwidth scale at action +1; 1 / it "
                     "at -1)", open_low=True)
        self._within("bandwidth_tau", 0.0, 10.0, "a time constant in [0, 10] s (0: the bandwidth follows the action at "
                     "once)")
        self._within("bandwidth_start", -1.0, 1.0, "an action in [-1, 1] (the bandwidth's log scale at each reset, / ln "
                     "bandwidth_ratio)")
        tau, a0 = self.bandwidth_tau, self.bandwidth_start
        if self.action_mode == "bandwidth":
            self._check_bandwidth_mode()
        elif tau or a0:
            raise ConfigError(f"bandwidth_tau and bandwidth_start apply to action_mode='bandwidth'; with "
                              f"action_mode={self.action_mode!r} they must be 0, got {tau!r} / {a0!r}")
        elif self.obs_bandwidth:
            raise ConfigError(f"obs_bandwidth observes the bandwidth state of action_mode='bandwidth'; with "
                              f"action_mode={self.action_mode!r} it must be false, got {self.obs_bandwidth!r}")
        if self.randomize_mode not in RANDOMIZE_MODES:
            raise ConfigError(f"randomize_mode must be one of {RANDOMIZE_MODES}, got {self.randomize_mode!r}")
        self._positive("max_step_cost", "")
        self._nonneg("termination_penalty")
        self._nonneg("obs_noise_position")
        self._nonneg("obs_noise_velocity")
        if self.obs_measured and (self.obs_noise_position > 0 or self.obs_noise_velocity > 0):
            raise ConfigError("obs_measured=True observes the servo's measurement, which carries meas_noise_position / "
                              "meas_noise_velocity; obs_noise_position / obs_noise_velocity (a separate sensor of the "
                              f"agent's) must be 0 with it, got {self.obs_noise_position!r} / {self.obs_noise_velocity!r}")
        if isinstance(self.action_delay, bool) or not isinstance(self.action_delay, int) or not 0 <= self.action_delay <= 100:
            raise ConfigError(f"action_delay must be an integer number of agent steps in [0, 100], got {self.action_delay!r}")
        if isinstance(self.min_elevation, bool) or not (isinstance(self.min_elevation, (int, float))
                                                        and 0.0 <= self.min_elevation < 1.0):
            raise ConfigError(f"min_elevation must be in [0, 1), got {self.min_elevation!r}")
        for name in ("meas_noise_position", "meas_noise_velocity", "meas_filter_cutoff", "actuator_noise", "actuator_lag"):
            self._nonneg(name)
        for name in ("meas_delay", "command_delay"):
            self._nonneg(name)
            if getattr(self, name) > 1.0:
                raise ConfigError(f"{name} must be at most 1 s, got {getattr(self, name)!r}")
        if self.pushes is not None:
            if not isinstance(self.pushes, Mapping):
                raise ConfigError(f"pushes must be a mapping like {{count: 3, force: 5.0, duration: 0.1}}, got {self.pushes!r}")
            check_keys(self.pushes.keys(), ("count", "force", "duration"), "pushes")
            c = self.pushes.get("count", 3)
            if isinstance(c, bool) or not isinstance(c, int) or not 0 <= c <= 100:
                raise ConfigError(f"pushes['count'] must be an integer in [0, 100], got {c!r}")
            for k, default in (("force", 5.0), ("duration", 0.1)):
                v = self.pushes.get(k, default)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ConfigError(f"pushes[{k!r}] must be a finite number >= 0, got {v!r}")
        if self.randomize is not None:
            if not isinstance(self.randomize, Mapping):
                raise ConfigError(f"randomize must map parameter names to fractions, got {self.randomize!r}")
            check_keys(self.randomize.keys(), (*RANDOMIZABLE, *SERVO_RANDOMIZABLE), "randomize")
            ranges = {}
            for k, v in self.randomize.items():
                if k in SERVO_RANDOMIZABLE:
                    ranges[k] = self._range(k, v)
                elif isinstance(v, bool) or not (isinstance(v, (int, float)) and 0.0 <= v < 1.0):
                    raise ConfigError(f"randomize[{k!r}] must be a fraction in [0, 1), got {v!r}")
            if "push_force" in ranges and self.pushes is None:
                raise ConfigError("randomize['push_force'] needs pushes (e.g. pushes={count: 3, duration: 0.1})")
            object.__setattr__(self, "randomize", {**self.randomize, **ranges})

    def _check_bandwidth_mode(self) -> None:
        """``action_mode="bandwidth"`` needs feedback gains to scale and no residual force options."""
        b = self.baseline
        if not (b in BANDWIDTH_BASELINES or type(b) in _BANDWIDTH_CLASSES):
            raise ConfigError(f"action_mode='bandwidth' scales the feedback gains of a baseline in {BANDWIDTH_BASELINES} "
                              f"(or a PDController / ComputedTorqueController), got baseline={b!r}")
        for name in ("residual_damping", "action_delay"):  # residual_scale (v1 sets it) has no effect here
            if getattr(self, name):
                raise ConfigError(f"{name} applies to action_mode='force' (a residual force); with "
                                  f"action_mode='bandwidth' it must be 0, got {getattr(self, name)!r}")

    def _positive(self, name: str, unit: str) -> None:
        v = getattr(self, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{name} must be a finite number > 0 {unit}, got {v!r}".rstrip())

    @staticmethod
    def _range(key: str, v: Any) -> tuple[float, float]:
        unit = SERVO_RANDOMIZABLE[key]
        ok = (isinstance(v, (list, tuple)) and len(v) == 2
              and all(not isinstance(x, bool) and isinstance(x, (int, float, np.number)) and math.isfinite(x) for x in v))
        if not ok or not 0.0 <= float(v[0]) <= float(v[1]) or (key.endswith("delay") and float(v[1]) > 1.0):
            limit = ", at most 1 s" if key.endswith("delay") else ""
            raise ConfigError(f"randomize[{key!r}] must be a range [low, high] in {unit} with 0 <= low <= high{limit}, "
                              f"got {v!r}")
        return float(v[0]), float(v[1])

    @property
    def servo_ranges(self) -> dict[str, tuple[float, float]]:
        """The servo-loop perturbations drawn per episode (:data:`SERVO_RANDOMIZABLE`), ``{name: (low, high)}``."""
        return {k: v for k, v in (self.randomize or {}).items() if k in SERVO_RANDOMIZABLE}  # type: ignore[misc]

    def _within(self, name: str, low: float, high: float, allowed: str, open_low: bool = False) -> None:
        """``name`` must be a finite number in ``[low, high]`` (``(low, high]`` with ``open_low``): else an error saying
        ``allowed``."""
        v = getattr(self, name)
        if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v > high
                or (v <= low if open_low else v < low)):
            raise ConfigError(f"{name} must be {allowed}, got {v!r}")

    def _nonneg(self, name: str) -> None:
        v = getattr(self, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ConfigError(f"{name} must be a finite number >= 0, got {v!r}")

    # ------------------------------------------------------------------
    @property
    def controller_model(self) -> RobotParams:
        """The baseline's model of the robot: ``model_params``, or the plant's ``params``."""
        return self.model_params if self.model_params is not None else self.params  # type: ignore[return-value]

    @property
    def n_sub(self) -> int:
        """Plant steps per agent step."""
        return int(round(self.sim_freq / self.control_freq))

    @property
    def bandwidth_beta(self) -> float:
        """``action_mode="bandwidth"``: the bandwidth's low-pass coefficient per agent step, ``1 - exp(-1 / (f tau))``
        (1: no filter, ``bandwidth_tau = 0``)."""
        if not self.bandwidth_tau:
            return 1.0
        return float(1.0 - math.exp(-1.0 / (self.control_freq * self.bandwidth_tau)))

    @property
    def bandwidth_initial(self) -> float:
        """The bandwidth scale ``s`` at construction and after each reset: ``bandwidth_ratio ** bandwidth_start`` in
        ``action_mode="bandwidth"``, else 1."""
        if self.action_mode != "bandwidth":
            return 1.0
        return float(math.exp(math.log(self.bandwidth_ratio) * self.bandwidth_start))

    @property
    def dt(self) -> float:
        """Plant step (s)."""
        return 1.0 / self.sim_freq

    @property
    def effective_residual_scale(self) -> float:
        """Newtons per unit of action: ``residual_scale``, or 10 N with a baseline, the force limit without; 0 with
        ``action_mode="bandwidth"`` (the action is no force)."""
        if self.action_mode == "bandwidth":
            return 0.0
        if self.residual_scale is not None:
            return float(self.residual_scale)
        if self.baseline is None:
            return float(min(cast(RobotParams, self.params).force_limit, 100.0))
        return 10.0

    @property
    def render_fps(self) -> int | float:
        """Frames per second of simulated time when one frame is drawn per agent step: ``control_freq``."""
        f = float(self.control_freq)
        return int(f) if f.is_integer() else f

    @property
    def meas_delay_steps(self) -> int:
        """Measurement delay in plant steps."""
        return int(round(self.meas_delay * self.sim_freq))

    @property
    def command_delay_steps(self) -> int:
        """Command (actuator) delay in plant steps."""
        return int(round(self.command_delay * self.sim_freq))

    def _most(self, name: str) -> float:
        """The largest value option ``name`` takes: its own, or the top of its randomised range."""
        r = self.servo_ranges.get(name)
        return max(float(getattr(self, name)), r[1] if r else 0.0)

    @property
    def meas_ring(self) -> int:
        """Length of the measurement delay ring: the longest delay in plant steps, plus one."""
        return int(round(self._most("meas_delay") * self.sim_freq)) + 1

    @property
    def command_ring(self) -> int:
        """Length of the command delay ring: the longest delay in plant steps, plus one."""
        return int(round(self._most("command_delay") * self.sim_freq)) + 1

    @property
    def loop_noise(self) -> bool:
        """Whether the servo loop draws noise (measurement or actuator)."""
        return any(self._most(k) > 0 for k in ("meas_noise_position", "meas_noise_velocity", "actuator_noise"))

    @property
    def meas_noise_possible(self) -> bool:
        """Whether the servo's measurement can carry noise (fixed or randomised)."""
        return any(self._most(k) > 0 for k in ("meas_noise_position", "meas_noise_velocity"))

    @property
    def python_obs(self) -> bool:
        """Whether the observation is (re)written in Python after the kernel's step (noise, measured, extra blocks)."""
        return bool(self.obs_noise_position > 0 or self.obs_noise_velocity > 0 or self.obs_measured
                    or self.obs_error_integral or self.obs_reference_preview or self.obs_history
                    or self.obs_bandwidth or self.obs_startup or self.obs_measurement_age
                    or bool(self.observed_perturbations))

    @property
    def observed_perturbations(self) -> tuple[str, ...]:
        """The entries of :data:`PERTURBATIONS` that ``obs_perturbation`` appends, in that order."""
        op = self.obs_perturbation
        if isinstance(op, tuple):
            return tuple(k for k in PERTURBATIONS if k in op)
        return PERTURBATIONS if op else ()

    @property
    def loop_perturbed(self) -> bool:
        """Whether any servo-loop perturbation is on (noise, filter, delays, lag), fixed or randomised."""
        return bool(self.loop_noise or self._most("meas_filter_cutoff") > 0 or self.meas_ring > 1
                    or self.command_ring > 1 or self._most("actuator_lag") > 0)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        check_keys(kwargs.keys(), cls.field_names(), "PDR-Track-v0")
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str], **overrides: Any) -> EnvConfig:
        data = load_yaml(path)
        data.update(overrides)
        return cls.from_kwargs(**data)
