"""Options of ``PDR-Track-v0``, validated in one place (defaults mirrored in ``configs/env/default.yaml``)."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pdr_gym.config import check_keys, load_yaml
from pdr_gym.controllers import CONTROLLER_NAMES, Controller
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = ["EnvConfig", "BASELINES", "RANDOMIZABLE"]

#: Names accepted by ``baseline=`` (besides ``None`` and a :class:`Controller` instance): the controller registry's.
BASELINES = CONTROLLER_NAMES
#: RobotParams fields that ``randomize=`` may vary (fraction of the nominal value, uniform +-).
RANDOMIZABLE = ("m_c", "m_L", "m_MP", "viscous_friction", "coulomb_friction", "g")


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
        if self.integrator not in ("rk4", "euler"):
            raise ConfigError(f"integrator must be 'rk4' or 'euler' (semi-implicit), got {self.integrator!r}")
        if isinstance(self.integrator_substeps, bool) or not isinstance(self.integrator_substeps, int) or not 1 <= self.integrator_substeps <= 1000:
            raise ConfigError(f"integrator_substeps must be an integer in [1, 1000], got {self.integrator_substeps!r}")
        if self.residual_scale is not None:
            self._positive("residual_scale", "N")
        self._positive("error_scale", "m")
        self._nonneg("action_cost")
        self._positive("max_step_cost", "")
        self._nonneg("termination_penalty")
        self._nonneg("obs_noise_position")
        self._nonneg("obs_noise_velocity")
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
            check_keys(self.randomize.keys(), RANDOMIZABLE, "randomize")
            for k, v in self.randomize.items():
                if isinstance(v, bool) or not (isinstance(v, (int, float)) and 0.0 <= v < 1.0):
                    raise ConfigError(f"randomize[{k!r}] must be a fraction in [0, 1), got {v!r}")

    def _positive(self, name: str, unit: str) -> None:
        v = getattr(self, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{name} must be a finite number > 0 {unit}, got {v!r}".rstrip())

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
    def dt(self) -> float:
        """Plant step (s)."""
        return 1.0 / self.sim_freq

    @property
    def effective_residual_scale(self) -> float:
        """Newtons per unit of action: ``residual_scale``, or 10 N with a baseline, the force limit without."""
        if self.integrator not in ("rk4", "euler"):
            raise ConfigError(f"integrator must be 'rk4' or 'euler' (semi-implicit), got {self.integrator!r}")
        if isinstance(self.integrator_substeps, bool) or not isinstance(self.integrator_substeps, int) or not 1 <= self.integrator_substeps <= 1000:
            raise ConfigError(f"integrator_substeps must be an integer in [1, 1000], got {self.integrator_substeps!r}")
        if self.residual_scale is not None:
            return float(self.residual_scale)
        if self.baseline is None:
            return float(min(self.params.force_limit, 100.0))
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

    @property
    def loop_noise(self) -> bool:
        """Whether the servo loop draws noise (measurement or actuator)."""
        return self.meas_noise_position > 0 or self.meas_noise_velocity > 0 or self.actuator_noise > 0

    @property
    def loop_perturbed(self) -> bool:
        """Whether any servo-loop perturbation is on (noise, filter, delays, lag)."""
        return bool(self.loop_noise or self.meas_filter_cutoff > 0 or self.meas_delay_steps > 0
                    or self.command_delay_steps > 0 or self.actuator_lag > 0)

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
