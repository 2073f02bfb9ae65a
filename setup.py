"""Build hook of pdr-gym (the metadata is in pyproject.toml): the wheel ships the servo kernels compiled ahead of time.

After ``build_py`` has copied the package, ``python -m pdr_gym.envs.precompile`` compiles the numba kernels
for the portable CPU targets of :mod:`pdr_gym.kernel_cache` into the wheel's ``pdr_gym/_kernel_cache/``, so
that an installation's first ``gym.make`` + step loads compiled code instead of compiling (about 10 s). The
build needs numba and the env's dependencies (``[build-system] requires``); about a minute.

``PDR_GYM_PRECOMPILE``: ``auto`` (default: warn and build the wheel without compiled kernels if compiling
fails; they then compile on first use), ``require`` (fail the build instead), ``0`` (skip). Editable
installs skip it (numba's own cache serves a checkout).
"""

import os
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithKernels(build_py):
    """``build_py``, then the kernels compiled into the build folder (not in editable mode)."""

    def run(self) -> None:
        super().run()
        mode = os.environ.get("PDR_GYM_PRECOMPILE", "auto").strip().lower()
        if getattr(self, "editable_mode", False) or mode in ("0", "no", "off", "false"):
            return
        lib = Path(self.build_lib).resolve()
        env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1",
               "PYTHONPATH": os.pathsep.join([str(lib), *filter(None, [os.environ.get("PYTHONPATH")])])}
        cmd = [sys.executable, "-m", "pdr_gym.envs.precompile", "--out", str(lib / "pdr_gym" / "_kernel_cache")]
        proc = subprocess.run(cmd, cwd=lib, env=env)
        if proc.returncode != 0:
            if mode == "require":
                raise SystemExit(f"pdr-gym: precompiling the kernels failed (exit {proc.returncode}); "
                                 "PDR_GYM_PRECOMPILE=require")
            print("pdr-gym: WARNING: precompiling the kernels failed; the wheel ships none "
                  "(they compile on first use, about 10 s)", file=sys.stderr)


setup(cmdclass={"build_py": BuildPyWithKernels})
