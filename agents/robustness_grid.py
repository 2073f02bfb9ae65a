"""The grid of ``pdr-robustness``: its config file and the sweeps of the six categories.

A robustness config (``configs/robustness/default.yaml``) gives the success threshold,
the number of test trajectories, the noise seed, the nominal env options and, per
category, its grid: ``model_mismatch`` (plant parameters scaled, Coulomb friction
added; the controller's model stays nominal), ``measurement_noise`` (with and without
a low-pass filter), ``actuator_noise``, ``actuator_lag``, ``delay`` (measurement,
command), ``pushes``. :func:`load_config` checks it, :func:`build_sweeps` turns it into
:class:`Sweep` s, each a grid of values with the env options of every grid point.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pdr_gym.config import check_keys, configs_dir, load_yaml
from pdr_gym.envs.config import EnvConfig
from pdr_gym.errors import ConfigError
from pdr_gym.params import RobotParams

__all__ = ["CATEGORIES", "TITLES", "CATEGORY_KEYS", "SUITE_KEYS", "PERTURBATION_KEYS", "DEFAULT_CONF", "Sweep",
           "load_config", "build_sweeps"]

DEFAULT_CONF = configs_dir() / "robustness" / "default.yaml"

CATEGORIES = ("model_mismatch", "measurement_noise", "actuator_noise", "actuator_lag", "delay", "pushes")
TITLES = {
    "model_mismatch": "model mismatch",
    "measurement_noise": "measurement noise",
    "actuator_noise": "actuator noise",
    "actuator_lag": "actuator lag",
    "delay": "delay",
    "pushes": "pushes",
}
#: The keys of each category in the config file (all required).
CATEGORY_KEYS = {
    "model_mismatch": ("parameters", "scale", "coulomb_friction"),
    "measurement_noise": ("position", "velocity", "filter_cutoff"),
    "actuator_noise": ("force",),
    "actuator_lag": ("time_constant",),
    "delay": ("measurement", "command"),
    "pushes": ("force", "count", "duration"),
}
TOP_KEYS = ("success_threshold", "n_trajectories", "seed", "env", *CATEGORIES)
#: Plant parameters that ``model_mismatch.parameters`` may scale.
SCALABLE = ("m_c", "m_L", "m_MP", "viscous_friction", "g")
#: Options that define the trajectories or the nominal conditions: set by the benchmark (the same for
#: every controller) or by the sweeps, so they are dropped from a trained agent's env options.
SUITE_KEYS = ("trajectory", "trajectory_seeds", "n_via_points", "segment_time")
PERTURBATION_KEYS = ("params", "model_params", "randomize", "obs_noise_position", "obs_noise_velocity",
                     "meas_noise_position", "meas_noise_velocity", "meas_filter_cutoff", "meas_delay",
                     "command_delay", "actuator_noise", "actuator_lag", "pushes", "randomize_mode")
#: Not allowed in the config's ``env``: per-controller, per-suite or swept options.
ENV_FORBIDDEN = ("baseline", "baseline_kwargs", "trajectory", "trajectory_seeds", *PERTURBATION_KEYS)

NOMINAL = RobotParams()

@dataclass(frozen=True)
class Sweep:
    """One swept parameter of a category: a grid of values and the env options of each."""

    category: str
    name: str  #: e.g. "m_MP", "position_filtered"
    xlabel: str  #: axis label, in the plot's unit
    xscale: float  #: plot unit per SI unit (1e3 for mm or ms)
    values: tuple[float, ...]  #: as written in the config (SI; a scale factor for model mismatch)
    overrides: tuple[dict[str, Any], ...]  #: PDR-Track-v0 options of each grid point
    nominal: tuple[bool, ...]  #: whether the point is physically the unperturbed robot


def _real(value: Any, where: str, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    if value < lo or value > hi or (lo_open and value == lo):
        bracket = "(" if lo_open else "["
        raise ConfigError(f"{where} must be in {bracket}{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def _grid(section: Mapping[str, Any], key: str, where: str, lo: float, hi: float, lo_open: bool = False) -> tuple[float, ...]:
    values = section[key]
    if not isinstance(values, list) or not values:
        raise ConfigError(f"{where}.{key} must be a non-empty list of numbers, got {values!r}")
    return tuple(_real(v, f"{where}.{key}[{i}]", lo, hi, lo_open) for i, v in enumerate(values))


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and validate a robustness config (see ``configs/robustness/default.yaml``)."""
    name = str(path)
    conf = load_yaml(path)
    check_keys(conf.keys(), TOP_KEYS, name)
    for key in TOP_KEYS:
        if key not in conf:
            raise ConfigError(f"{name}: missing key {key!r}")
    _real(conf["success_threshold"], f"{name}: success_threshold", 0.0, 1.0, lo_open=True)
    for key in ("n_trajectories", "seed"):
        v = conf[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "n_trajectories" else 0):
            raise ConfigError(f"{name}: {key} must be an integer >= {1 if key == 'n_trajectories' else 0}, got {v!r}")
    env = conf["env"] if conf["env"] is not None else {}
    if not isinstance(env, Mapping):
        raise ConfigError(f"{name}: env must be a mapping of PDR-Track-v0 options, got {env!r}")
    fixed = [k for k in env if k in ENV_FORBIDDEN]
    if fixed:
        raise ConfigError(f"{name}: env: {', '.join(map(repr, fixed))} cannot be set here (the benchmark sets it per "
                          "controller, trajectory suite or grid point)")
    check_keys(env.keys(), EnvConfig.field_names(), f"{name}: env")
    EnvConfig.from_kwargs(**env)
    conf["env"] = dict(env)
    for cat in CATEGORIES:
        section = conf[cat]
        if not isinstance(section, Mapping):
            raise ConfigError(f"{name}: {cat} must be a mapping with keys {list(CATEGORY_KEYS[cat])}, got {section!r}")
        check_keys(section.keys(), CATEGORY_KEYS[cat], f"{name}: {cat}")
        for key in CATEGORY_KEYS[cat]:
            if key not in section:
                raise ConfigError(f"{name}: {cat}: missing key {key!r}")
    build_sweeps(conf, name)  # validates the values
    return conf


def build_sweeps(conf: Mapping[str, Any], name: str = "config") -> list[Sweep]:
    """The sweeps of a validated config, category by category."""
    sweeps: list[Sweep] = []

    def add(cat: str, sweep: str, xlabel: str, xscale: float, values: Sequence[float],
            make: Any, nominal_value: float | None) -> None:
        sweeps.append(Sweep(cat, sweep, xlabel, xscale, tuple(values), tuple(make(v) for v in values),
                            tuple(nominal_value is not None and v == nominal_value for v in values)))

    mm = conf["model_mismatch"]
    params = mm["parameters"]
    if not isinstance(params, list) or not params:
        raise ConfigError(f"{name}: model_mismatch.parameters must be a non-empty list of {list(SCALABLE)}, got {params!r}")
    check_keys(params, SCALABLE, f"{name}: model_mismatch.parameters")
    scale = _grid(mm, "scale", f"{name}: model_mismatch", 0.0, 10.0, lo_open=True)
    for p in params:
        nominal_p = getattr(NOMINAL, p)
        add("model_mismatch", p, f"plant {p} / nominal", 1.0, scale,
            lambda s, p=p, n=nominal_p: {"params": {p: s * n}, "model_params": {}}, 1.0)
    add("model_mismatch", "coulomb_friction", "Coulomb friction added (N; nominal 0)", 1.0,
        _grid(mm, "coulomb_friction", f"{name}: model_mismatch", 0.0, 100.0),
        lambda v: {"params": {"coulomb_friction": v}, "model_params": {}}, 0.0)

    mn = conf["measurement_noise"]
    fc = _real(mn["filter_cutoff"], f"{name}: measurement_noise.filter_cutoff", 0.0, 1e6, lo_open=True)
    for key, opt, unit, xscale in (("position", "meas_noise_position", "mm", 1e3),
                                   ("velocity", "meas_noise_velocity", "m/s", 1.0)):
        grid = _grid(mn, key, f"{name}: measurement_noise", 0.0, 1.0)
        add("measurement_noise", key, f"{key} noise std ({unit})", xscale, grid,
            lambda v, opt=opt: {opt: v, "meas_filter_cutoff": 0.0}, 0.0)
        add("measurement_noise", f"{key}_filtered", f"{key} noise std ({unit}), {fc:g} Hz filter", xscale, grid,
            lambda v, opt=opt: {opt: v, "meas_filter_cutoff": fc}, None)

    add("actuator_noise", "force", "actuator force noise std (N)", 1.0,
        _grid(conf["actuator_noise"], "force", f"{name}: actuator_noise", 0.0, 1e4),
        lambda v: {"actuator_noise": v}, 0.0)
    add("actuator_lag", "time_constant", "actuator time constant (ms)", 1e3,
        _grid(conf["actuator_lag"], "time_constant", f"{name}: actuator_lag", 0.0, 1.0),
        lambda v: {"actuator_lag": v}, 0.0)
    for key, opt in (("measurement", "meas_delay"), ("command", "command_delay")):
        add("delay", key, f"{key} delay (ms)", 1e3, _grid(conf["delay"], key, f"{name}: delay", 0.0, 1.0),
            lambda v, opt=opt: {opt: v}, 0.0)

    pu = conf["pushes"]
    count = pu["count"]
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 100:
        raise ConfigError(f"{name}: pushes.count must be an integer in [1, 100], got {count!r}")
    duration = _real(pu["duration"], f"{name}: pushes.duration", 0.0, 10.0, lo_open=True)
    add("pushes", "force", f"push force (N), {count} x {duration:g} s", 1.0,
        _grid(pu, "force", f"{name}: pushes", 0.0, 1e4),
        lambda v: {"pushes": {"count": count, "force": v, "duration": duration}}, 0.0)
    return sweeps
