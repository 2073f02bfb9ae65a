"""Robot parameters of the prismatic Delta robot (3-PSS), SI units.

Geometry (paper section 3, eqs 1-4)
-----------------------------------
Three vertical prismatic joints (carriages) stand at angles ``beta_i = (i-1) 2 pi / 3``
on a circle of radius ``R`` about the base origin; the platform's spherical joints sit
on a circle of radius ``r``. Each carriage carries a parallelogram of two links of
length ``L``. Carriage ``i`` at joint coordinate ``d_i`` places the centre of its link
sphere at (eq 4)::

    S_i = ((R - r) cos beta_i, (R - r) sin beta_i, l + d_i)

``z`` points up, the platform hangs below the carriages, and gravity acts along ``-z``.

The paper prints no dimensions. Only ``R - r``, ``L`` and ``l`` enter the kinematics,
and they are fitted by least squares to Table 1 (32 of its 33 joint entries):

=========  ===================  ==========================================
quantity   fitted value         note
=========  ===================  ==========================================
``R - r``  0.1363525753 m       equals Table 1's x of points 2 and 4 (13.64 cm)
``L``      0.2915938629 m
``l``      -0.0979832785 m      carriage sphere height at ``d = 0``
=========  ===================  ==========================================

With these, every Table 1 joint entry is reproduced to 0.0067 cm (RMS 0.0037 cm),
i.e. to the table's rounding, except **point 4, d1**, printed -18.39 cm, which
the model gives as -18.85 cm. No geometry fits that entry: including it pulls
the whole fit off by up to 0.35 cm, and the table's own symmetry demands -18.85
(point 8 minus point 6 in d1). It is excluded from the fit (see
:data:`pdr_gym.paper_data.TABLE1_INCONSISTENT_ENTRY` and ``tests/test_params.py``).

``R`` and ``r`` separately do not affect the model; ``r = 0.04 m`` is chosen for
drawing and ``R = r + 0.1363525753 m``.

Masses and drive (not in the paper; our choices, all configurable)
------------------------------------------------------------------
carriage ``m_c = 0.5 kg``, each of the six links ``m_L = 0.1 kg``, platform
``m_MP = 0.3 kg``; viscous carriage friction 20 N s/m, Coulomb friction 0 N,
actuator limit +-100 N, carriage travel ``d`` in [-0.60, 0.05] m.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pdr_gym.config import check_keys, load_yaml
from pdr_gym.errors import ConfigError

__all__ = ["RobotParams", "PAPER_RHO", "PAPER_L", "PAPER_L_OFFSET"]

#: Fitted ``R - r`` (m), see the module docstring.
PAPER_RHO = 0.1363525753
#: Fitted link length ``L`` (m).
PAPER_L = 0.2915938629
#: Fitted carriage sphere offset ``l`` (m).
PAPER_L_OFFSET = -0.0979832785
_PAPER_r = 0.04


@dataclass(frozen=True)
class RobotParams:
    """Parameters of the 3-PSS prismatic Delta robot, SI units.

    ``RobotParams()`` is the paper's robot (geometry fitted to Table 1; masses and
    drive chosen by pdr-gym, see the module docstring). Construct variants with
    keywords, :meth:`replace`, :meth:`from_dict` or :meth:`from_yaml`; every
    construction is validated.

    Attributes:
        R: base radius, axis of each carriage from the centre (m).
        r: platform radius, platform spherical joints from its centre (m).
        L: link length (m).
        l: height of a carriage's link sphere centre at ``d = 0`` (m, eq 4).
        m_c: mass of one carriage (kg).
        m_L: mass of one link (kg); there are six.
        m_MP: mass of the moving platform (kg).
        g: gravitational acceleration, acting along ``-z`` (m/s^2).
        viscous_friction: carriage viscous friction coefficient (N s/m).
        coulomb_friction: carriage Coulomb friction force (N).
        coulomb_velocity_eps: velocity scale of the smooth Coulomb model
            ``F_c tanh(v / eps)`` (m/s).
        force_limit: actuator saturation, ``|Q_i| <= force_limit`` (N).
        d_min: lower carriage travel limit (m).
        d_max: upper carriage travel limit (m).
    """

    R: float = PAPER_RHO + _PAPER_r
    r: float = _PAPER_r
    L: float = PAPER_L
    l: float = PAPER_L_OFFSET  # noqa: E741 - the paper's symbol
    m_c: float = 0.5
    m_L: float = 0.1
    m_MP: float = 0.3
    g: float = 9.81
    viscous_friction: float = 20.0
    coulomb_friction: float = 0.0
    coulomb_velocity_eps: float = 1e-3
    force_limit: float = 100.0
    d_min: float = -0.60
    d_max: float = 0.05

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.generic):  # np.float32(0.5), np.int64(1): the Python number they hold
                v = v.item()
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ConfigError(
                    f"RobotParams.{f.name} must be a real number, got {v!r} ({type(v).__name__})"
                )
            object.__setattr__(self, f.name, float(v))
            if math.isnan(float(v)):
                raise ConfigError(f"RobotParams.{f.name} must not be NaN")
        finite = [n for n in ("R", "r", "L", "l", "m_c", "m_L", "m_MP", "g", "d_min", "d_max")
                  if not math.isfinite(getattr(self, n))]
        if finite:
            raise ConfigError(f"RobotParams.{finite[0]} must be finite, got {getattr(self, finite[0])}")
        for name in ("R", "L"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"RobotParams.{name} must be > 0 m, got {getattr(self, name)}")
        if self.r < 0.0:
            raise ConfigError(f"RobotParams.r must be >= 0 m, got {self.r}")
        if self.rho <= 0.0:
            raise ConfigError(
                f"RobotParams.R - r must be > 0 m (carriage axes outside the platform joints), "
                f"got R={self.R}, r={self.r}"
            )
        if self.rho >= self.L:
            raise ConfigError(
                f"geometry has no reachable workspace: R - r = {self.rho:.6g} m must be < L = {self.L:.6g} m "
                "(the three link spheres of equal carriages meet only if the links reach the centre)"
            )
        for name in ("m_c", "m_L", "m_MP", "g", "viscous_friction", "coulomb_friction"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"RobotParams.{name} must be >= 0, got {getattr(self, name)}")
        if self.carriage_mass <= 0.0:
            raise ConfigError(
                f"RobotParams: carriage effective mass m_c + m_L must be > 0 kg, got {self.carriage_mass}"
            )
        if self.coulomb_velocity_eps <= 0.0:
            raise ConfigError(
                f"RobotParams.coulomb_velocity_eps must be > 0 m/s, got {self.coulomb_velocity_eps}"
            )
        if not self.force_limit > 0.0:
            raise ConfigError(f"RobotParams.force_limit must be > 0 N (inf allowed), got {self.force_limit}")
        if not self.d_min < 0.0 < self.d_max:
            raise ConfigError(
                "RobotParams travel limits must contain the home pose d = 0: need d_min < 0 < d_max, "
                f"got d_min={self.d_min} m, d_max={self.d_max} m"
            )

    # ------------------------------------------------------------------ derived
    @property
    def rho(self) -> float:
        """``R - r`` (m): radius of the circle of link-sphere centres (eq 4)."""
        return self.R - self.r

    @property
    def platform_mass(self) -> float:
        """Effective platform mass ``m_MP + 3 m_L`` (kg): half of each of the six links."""
        return self.m_MP + 3.0 * self.m_L

    @property
    def carriage_mass(self) -> float:
        """Effective carriage mass ``m_c + m_L`` (kg): half of each of its two links."""
        return self.m_c + self.m_L

    @property
    def total_mass(self) -> float:
        """Total moving mass ``3 m_c + 6 m_L + m_MP`` (kg)."""
        return 3.0 * self.m_c + 6.0 * self.m_L + self.m_MP

    # ------------------------------------------------------------------ construction
    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """The names accepted by :meth:`from_dict` and in YAML files."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RobotParams:
        """Build from a mapping of field names to SI values; unknown keys raise :class:`ConfigError`."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"robot parameters must be a mapping, got {type(data).__name__}")
        check_keys(data.keys(), cls.field_names(), "RobotParams")
        return cls(**dict(data))

    @classmethod
    def from_yaml(cls, path: str | os.PathLike[str]) -> RobotParams:
        """Load from a YAML file of field names to SI values (see ``configs/robot/paper.yaml``)."""
        return cls.from_dict(load_yaml(path))

    @classmethod
    def coerce(cls, value: RobotParams | Mapping[str, Any] | str | os.PathLike[str] | None) -> RobotParams:
        """Accept a :class:`RobotParams`, a mapping, a YAML path, or ``None`` (the paper's robot)."""
        if value is None:
            return cls()
        if isinstance(value, RobotParams):
            return value
        if isinstance(value, Mapping):
            return cls.from_dict(value)
        if isinstance(value, (str, os.PathLike)):
            return cls.from_yaml(value)
        raise ConfigError(
            f"robot params must be RobotParams, a dict, a YAML path or None, got {type(value).__name__}"
        )

    def to_dict(self) -> dict[str, float]:
        """The fields as a plain dict (SI units), suitable for YAML."""
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> RobotParams:
        """A copy with some fields changed (validated; unknown names raise :class:`ConfigError`)."""
        check_keys(changes.keys(), self.field_names(), "RobotParams")
        return dataclasses.replace(self, **changes)
