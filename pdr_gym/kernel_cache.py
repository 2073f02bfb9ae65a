"""Compiled kernels shipped with the package: numba cache entries built ahead of time, for portable CPU targets.

A cold start used to spend 8-10 s of its 9-11 s compiling the servo kernels (issue #17). numba's own cache
(``cache=True``) only helps from the second process on, on the machine that compiled. This module adds a second,
read-only cache in the package, ``pdr_gym/_kernel_cache/``, which the wheel build fills
(``python -m pdr_gym.envs.precompile``, run by ``setup.py``'s build hook) for CPU *targets* named by LLVM
rather than for the build machine, so that a wheel built on one machine starts fast on another:

======================  ===============================  ==========================================================
target                  LLVM CPU, features               host needs
======================  ===============================  ==========================================================
``x86-64-v4-512``       ``x86-64-v4``, ``-prefer-256-bit``  AVX-512 F/BW/CD/DQ/VL (x86-64-v4), 512-bit vectors
``x86-64-v3``           ``x86-64-v3``                     AVX2, FMA, BMI1/2, F16C, LZCNT, MOVBE (x86-64-v3)
======================  ===============================  ==========================================================

The first target the host supports (checked against llvmlite's host CPU features) is used; a host that supports
none (or another numba, another Python, another architecture) compiles on first use as before (numba's cache).
Measured on the project's 2-core AVX-512 machine, PDR-Track-v0, 1024 robots, one thread: the host target
(``rocketlake``, which prefers 256-bit vectors) 1310 ns a robot step, ``x86-64-v4-512`` 1080-1140 ns,
``x86-64-v3`` with AVX2 only 1310 ns; ``generic`` x86-64 (SSE2) 3500 ns, which is why no generic target is shipped.

How a lookup works (:func:`load`): numba's cache is tried first (the host target: entries compiled on this machine).
On a miss, the shipped index of the same function is read with the shipped target's machine description in the key
in place of the host's; the rest of the key (signature, the bytecode's hash, the servo sources' digest,
:func:`sources_digest`) is the same, so an entry never outlives the code it was compiled from. The index
carries its own stamp (the SHA-256 of the function's source file), so it survives an installation (numba < 0.62
stamps its cache with the file's modification time). The manifest carries the servo sources' digest
(:func:`sources_digest`): in a checkout edited since its ``precompile`` the shipped cache serves nothing at all, and
:func:`shipped_state` (benchmark headers, the compile notice) says it is stale. ``PDR_GYM_SHIPPED_KERNELS``: ``0`` ignores the shipped cache,
a target's name uses only that target (where the host can run it), unset or ``1`` the best one.

Writing (:func:`save`) happens only in the build (``PDR_GYM_KERNEL_CACHE_BUILD`` names the folder).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import sys
import types
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numba
from numba.core.caching import IndexDataCacheFile

__all__ = ["SHIPPED_DIR", "SOURCES", "TARGETS", "Target", "host_targets", "load", "save", "shipped_state", "shipped_targets",
           "sources_digest", "write_manifest",
           "register", "DISPATCHERS", "PREFERRED_TARGETS", "BUILD_ENV", "DISABLE_ENV"]

#: The folder of the shipped cache inside the installed package.
SHIPPED_DIR = Path(__file__).resolve().parent / "_kernel_cache"
#: Environment variable naming the folder the build writes the shipped cache to (set by the build only).
BUILD_ENV = "PDR_GYM_KERNEL_CACHE_BUILD"
#: Environment variable: ``0`` ignores the shipped cache (every kernel compiles here, or comes from numba's cache).
DISABLE_ENV = "PDR_GYM_SHIPPED_KERNELS"
MANIFEST = "manifest.json"
#: The package's files the kernels' compiled code depends on: the servo modules (their constants are frozen into the
#: machine code, their functions inlined or linked into each other) and the units. Their digest keys numba's cache
#: (:class:`pdr_gym.servo_plant._ServoCache`) and stamps the shipped cache's manifest.
SOURCES = ("servo.py", "servo_layout.py", "servo_plant.py", "servo_kernels.py", "servo_shared.py", "units.py")

# x86-64 micro-architecture levels (x86-64 psABI), in llvmlite's host-feature names
_X86_V2 = ("cx16", "popcnt", "sahf", "sse3", "sse4.1", "sse4.2", "ssse3")
_X86_V3 = _X86_V2 + ("avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe", "xsave")
_X86_V4 = _X86_V3 + ("avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl")


@dataclass(frozen=True)
class Target:
    """A CPU target of the shipped kernels: LLVM's CPU name and feature string, and what the host must have."""

    name: str
    cpu: str                      # NUMBA_CPU_NAME of the build
    features: str                 # NUMBA_CPU_FEATURES of the build ("" = the CPU's own)
    requires: tuple[str, ...]     # host CPU features (llvmlite names) the code may use
    arch: str = "x86_64"          # the triple's architecture


#: The targets the build compiles, best first (the first one a host supports is used).
TARGETS: tuple[Target, ...] = (
    Target("x86-64-v4-512", "x86-64-v4", "-prefer-256-bit", _X86_V4),
    Target("x86-64-v3", "x86-64-v3", "", _X86_V3),
)


#: Functions whose shipped code comes from other targets first, by ``(module, qualname)``: the kernel of batches of
#: a few robots (:func:`pdr_gym.servo._servo_small`, a single env), whose blocks of one to a few lanes the AVX2 build
#: runs faster than the AVX-512 one (the AVX-512 build stays the larger batches').
PREFERRED_TARGETS: dict[tuple[str, str], tuple[str, ...]] = {("pdr_gym.servo", "_servo_small"): ("x86-64-v3",)}

#: Every dispatcher made by :func:`pdr_gym.servo_plant.cached_njit` (what the build compiles), by
#: ``(module, qualname)``.
DISPATCHERS: dict[tuple[str, str], Any] = {}


def register(dispatcher: Any) -> None:
    """Note a compiled function whose code the build ships (called by ``cached_njit``)."""
    f = dispatcher.py_func
    DISPATCHERS[(f.__module__, f.__qualname__)] = dispatcher


@lru_cache(maxsize=None)
def _source_stamp(path: str) -> str:
    """SHA-256 of a source file (the shipped index's freshness stamp)."""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""


def sources_digest(folder: Path | None = None) -> str:
    """SHA-256 of :data:`SOURCES` in ``folder`` (default: this package's folder); a file that cannot be read counts
    by its name."""
    h = hashlib.sha256()
    here = Path(__file__).resolve().parent if folder is None else folder
    for name in SOURCES:
        h.update(name.encode())
        try:
            h.update((here / name).read_bytes())
        except OSError:
            pass
    return h.hexdigest()


def _manifest(folder: Path) -> dict[str, Any] | None:
    try:
        return json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        return None


def _python_tag() -> str:
    return f"py{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}"


def host_targets(features: dict[str, bool] | None = None, triple: str | None = None) -> list[Target]:
    """The :data:`TARGETS` this host can run, best first (``features``/``triple`` default to the host's)."""
    if features is None or triple is None:
        import llvmlite.binding as ll

        features = dict(ll.get_host_cpu_features()) if features is None else features
        triple = ll.get_process_triple() if triple is None else triple
    arch = triple.split("-", 1)[0]
    return [t for t in TARGETS if t.arch == arch and all(features.get(f, False) for f in t.requires)]


@lru_cache(maxsize=1)
def shipped_targets() -> tuple[tuple[Target, tuple[str, str, str]], ...]:
    """The shipped targets usable in this process, best first, each with its codegen magic tuple (possibly empty).

    Usable: the folder's manifest was written by this numba version for this Python from these servo sources
    (:func:`sources_digest`: a checkout edited since its ``precompile`` has none), and the host supports the target
    (:func:`host_targets`). :func:`shipped_state` says which of these holds.
    """
    if _unusable() is not None:
        return ()
    switch = os.environ.get(DISABLE_ENV, "").strip()
    man = _manifest(SHIPPED_DIR) or {}
    built = {t["name"]: tuple(t["magic"]) for t in man.get("targets", [])}
    return tuple((t, built[t.name]) for t in host_targets()  # type: ignore[misc]
                 if t.name in built and switch in ("", "1", t.name))


def _unusable() -> str | None:
    """Why the shipped cache serves nothing in this process (before looking at the host's targets), or None."""
    switch = os.environ.get(DISABLE_ENV, "").strip()  # "" or "1": the best target; "0": off; a name: that target
    if switch.lower() in ("0", "false", "no", "off"):
        return f"off ({DISABLE_ENV}={switch})"
    man = _manifest(SHIPPED_DIR)
    if man is None:
        return "none (no manifest: a checkout without python -m pdr_gym.envs.precompile, or a wheel built without them)"
    if man.get("numba") != numba.__version__ or man.get("python") != _python_tag():
        return (f"unusable (built for numba {man.get('numba')} {man.get('python')}, this is numba {numba.__version__} "
                f"{_python_tag()})")
    if man.get("sources") != sources_digest():
        return ("stale (the servo sources changed since they were built; python -m pdr_gym.envs.precompile rebuilds "
                "them in a checkout)")
    return None


def shipped_state() -> str:
    """What the shipped cache gives this process, in words: ``"shipped <target>"`` (with the functions that take another
    target first, :data:`PREFERRED_TARGETS`: ``"shipped x86-64-v4-512 (servo._servo_small: x86-64-v3)"``) or why nothing (off, none, unusable,
    stale, or no target this CPU runs): for benchmark headers and reports."""
    why = _unusable()
    if why is not None:
        return why
    targets = shipped_targets()
    if targets:
        names = [t.name for t, _ in targets]
        other = []
        for (module, func), preferred in PREFERRED_TARGETS.items():
            first = next((n for n in names if n in preferred), names[0])
            if first != names[0]:
                other.append(f"{module.rsplit('.', 1)[-1]}.{func}: {first}")
        return f"shipped {names[0]}" + (f" ({', '.join(other)})" if other else "")
    switch = os.environ.get(DISABLE_ENV, "").strip()
    return f"none for this CPU (targets {[t.name for t in TARGETS]}{'' if switch in ('', '1') else ', asked ' + switch})"


def _index(cache: Any, folder: Path) -> IndexDataCacheFile:
    source = inspect.getfile(cache._py_func)
    return IndexDataCacheFile(cache_path=str(folder), filename_base=cache._impl.filename_base,
                              source_stamp=_source_stamp(source))


def load(cache: Any, sig: Any, target_context: Any) -> Any:
    """The shipped compile result of ``cache``'s function for ``sig`` (a numba ``FunctionCache``), or None."""
    targets = shipped_targets()
    if not targets:
        return None
    host_key = cache._index_key(sig, target_context.codegen())
    index = _index(cache, SHIPPED_DIR)
    f = cache._py_func
    first = PREFERRED_TARGETS.get((f.__module__, f.__qualname__), ())
    if first:  # a stable sort: the preferred targets (the host runs them all) first, the others in their order
        targets = tuple(sorted(targets, key=lambda tm: tm[0].name not in first))
    for _, magic in targets:
        data = index.load((host_key[0], magic, *host_key[2:]))
        if data is not None:
            return cache._impl.rebuild(target_context, data)
    return None


def save(cache: Any, sig: Any, cres: Any) -> None:
    """In the build (``PDR_GYM_KERNEL_CACHE_BUILD`` set): also write ``cres`` to the shipped cache being built."""
    folder = os.environ.get(BUILD_ENV)
    if not folder or not cache._impl.check_cachable(cres):
        return
    Path(folder).mkdir(parents=True, exist_ok=True)
    _index(cache, Path(folder)).save(cache._index_key(sig, cres.codegen), cache._impl.reduce(cres))


def write_manifest(folder: Path, built: list[tuple[Target, tuple[str, str, str]]]) -> None:
    """The shipped cache's manifest: numba version, Python tag, the servo sources' digest (:func:`sources_digest`) and
    each target's codegen magic tuple."""
    man = {"numba": numba.__version__, "python": _python_tag(), "sources": sources_digest(),
           "targets": [{"name": t.name, "cpu": t.cpu, "features": t.features, "magic": list(m)} for t, m in built]}
    (folder / MANIFEST).write_text(json.dumps(man, indent=1) + "\n")


def fresh_asm(kernel: Any, argtypes: tuple[Any, ...], **options: Any) -> str:
    """The machine code (AT&T assembly) numba makes now of ``kernel`` (a compiled function of the servo modules) for
    the numba types ``argtypes``, with the kernel's own compile options, ``options`` overriding them.

    numba shows no code it loaded from a cache (the shipped kernels, or its own), so this compiles a copy of the
    kernel's Python function afresh, for this host's CPU (or ``NUMBA_CPU_NAME``'s), under a module name that is not
    pdr_gym's (the kernels' compile notice is for their own compilation). For the benchmarks and tests that read the
    code: ``benchmarks/bench_stages.py --instructions``, ``tests/test_servo.py``'s reference-counting check.
    """
    func = kernel.py_func
    copy = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_fresh", func.__defaults__,
                              func.__closure__)
    copy.__module__ = "fresh_asm"
    fresh = numba.njit(**{**kernel.targetoptions, **options})(copy)
    fresh.compile(argtypes)
    return str(fresh.inspect_asm(fresh.signatures[0]))
