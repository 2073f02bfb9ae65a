"""YAML loading and key checking shared by every configurable part of pdr-gym."""

from __future__ import annotations

import difflib
import importlib.resources
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pdr_gym.errors import ConfigError

__all__ = ["load_yaml", "check_keys", "configs_dir", "config_file", "repo_configs_dir", "to_yaml_safe"]


def load_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a YAML mapping from ``path`` with clear errors for missing or malformed files."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist (or is not a file)")
    try:
        with p.open("r", encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {str(p)!r} is not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ConfigError(
            f"config file {str(p)!r} must hold a mapping of keys to values, got {type(data).__name__}"
        )
    return dict(data)


def check_keys(given: Iterable[str], allowed: Iterable[str], where: str) -> None:
    """Raise :class:`ConfigError` naming every key of ``given`` not in ``allowed``."""
    allowed = list(allowed)
    unknown = [k for k in given if k not in allowed]
    if not unknown:
        return
    parts = []
    for k in unknown:
        lower = {a.lower(): a for a in allowed}
        close = difflib.get_close_matches(str(k).lower(), list(lower), n=1, cutoff=0.6)
        parts.append(f"{k!r}" + (f" (did you mean {lower[close[0]]!r}?)" if close else ""))
    raise ConfigError(
        f"unknown key(s) for {where}: {', '.join(parts)}; allowed keys are: {', '.join(sorted(allowed))}"
    )


def configs_dir() -> Path:
    """The folder of the shipped configuration files (``robot/``, ``env/``, ``agents/``, ...).

    An installed wheel carries them inside the package (``pdr_gym/configs``, found
    through :mod:`importlib.resources`); a source checkout or an editable install
    reads the repository's ``configs/`` folder, their source of truth. Either way the
    result does not depend on the working directory.

    Raises:
        ConfigError: if neither exists (a broken installation).
    """
    packaged = Path(str(importlib.resources.files("pdr_gym") / "configs"))
    if (packaged / "agents").is_dir():
        return packaged
    checkout = Path(__file__).resolve().parent.parent / "configs"
    if (checkout / "agents").is_dir():
        return checkout
    raise ConfigError(f"pdr-gym's configuration files are missing (looked in {str(packaged)!r} and {str(checkout)!r}); "
                      "reinstall the package")


def config_file(*parts: str) -> Path:
    """A shipped configuration file, e.g. ``config_file("agents", "ppo.yaml")`` (see :func:`configs_dir`)."""
    return configs_dir().joinpath(*parts)


#: Old name of :func:`configs_dir` (kept for existing scripts).
repo_configs_dir = configs_dir


def to_yaml_safe(value: Any) -> Any:
    """Plain YAML types: tuples -> lists, numpy scalars -> Python, other objects -> ``repr``."""
    if isinstance(value, Mapping):
        return {str(k): to_yaml_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_yaml_safe(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    if value is None:
        return None
    for t in (bool, int, float, str):  # also subclasses (torch's version string), as the plain type
        if isinstance(value, t):
            return t(value)
    return repr(value)
