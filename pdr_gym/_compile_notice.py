"""One line on stderr when pdr-gym's numba kernels are compiled (a cold cache), so the first step's pause is explained.

The kernels are compiled with ``cache=True``: the first use on a machine (or after
the sources change) compiles them, about 10-30 s; later processes load them from
numba's cache in well under a second. numba emits a ``numba:compile`` event only
when it really compiles (after a cache miss), so the line appears exactly then,
once per process, as the compilation starts. Importing this module registers the
listener (idempotent).
"""

from __future__ import annotations

import sys
from typing import Any

from numba.core import event

__all__ = ["MESSAGE"]

MESSAGE = ("pdr_gym: compiling the numba kernels (servo loop, trajectories) for this machine "
           "(once, about 10-30 s; cached afterwards)")


class _ColdCacheNotice(event.Listener):
    """Prints :data:`MESSAGE` to stderr at the start of the first compilation of a pdr_gym function."""

    def __init__(self) -> None:
        self.said = False

    def on_start(self, ev: Any) -> None:
        if self.said:
            return
        data = ev.data if isinstance(ev.data, dict) else {}
        func = getattr(data.get("dispatcher"), "py_func", None)
        if str(getattr(func, "__module__", "")).startswith("pdr_gym"):
            self.said = True
            print(MESSAGE, file=sys.stderr, flush=True)
            from pdr_gym import kernel_cache  # the shipped kernels, had they served, would have spared this

            state = kernel_cache.shipped_state()
            if state.startswith("stale"):
                print(f"pdr_gym: the shipped kernels are {state}", file=sys.stderr, flush=True)

    def on_end(self, ev: Any) -> None:
        pass


_NOTICE = _ColdCacheNotice()
event.register("numba:compile", _NOTICE)
