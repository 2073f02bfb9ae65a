"""Build the compiled kernels shipped with the package (:mod:`pdr_gym.kernel_cache`): ``python -m pdr_gym.envs.precompile``.

The wheel build runs this (``setup.py``'s build hook) so that a fresh installation's first ``gym.make`` or
``gym.make_vec`` and first step load compiled code instead of compiling it (about 9-11 s, issue #17). For each
target of :data:`pdr_gym.kernel_cache.TARGETS` it starts a fresh Python with numba told to compile for that CPU
(``NUMBA_CPU_NAME``, ``NUMBA_CPU_FEATURES``), an empty numba cache and the shipped cache ignored, and runs
:func:`warm_up`, the workload that compiles every specialisation the environments use; each compiled function
is also written to the output folder. Then it writes the folder's manifest (numba version, Python, targets).

Usage::

    python -m pdr_gym.envs.precompile                 # into the package's own _kernel_cache/ (a checkout, a venv)
    python -m pdr_gym.envs.precompile --out DIR       # elsewhere (the build hook: the wheel's build folder)
    python -m pdr_gym.envs.precompile --targets x86-64-v3

A checkout (``pip install -e``) does not need it: numba's cache keeps what the first run compiled. It is for
read-only or many-machine installations and for measuring (``benchmarks/run.py --cold-start``).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pdr_gym import kernel_cache

__all__ = ["build", "warm_up", "main"]


def warm_up() -> None:
    """Compile every kernel specialisation the environments use: single and vector envs of each version.

    Both action dtypes (float32 from Gymnasium's spaces and SB3, float64 from numpy users), random and paper
    trajectories, every built-in baseline, the servo-loop perturbations, and the vector env's kernels (the small
    batches', the serial one, :class:`pdr_gym.servo.SharedKernel`, both policies of :class:`pdr_gym.servo.ChosenKernel`), plus the single-robot entry
    points.
    """
    import gymnasium as gym
    import numpy as np

    import pdr_gym  # noqa: F401  (registers the envs)
    from pdr_gym import servo
    from pdr_gym.envs import ENV_VERSIONS
    from pdr_gym.envs.config import BASELINES
    from pdr_gym.params import RobotParams

    perturbed: dict[str, Any] = {"meas_noise_position": 1e-4, "meas_filter_cutoff": 50.0, "meas_delay": 0.002, "command_delay": 0.002,
                                 "actuator_lag": 0.005, "actuator_noise": 1.0, "pushes": {"count": 1, "duration": 0.1, "force": 5.0}}
    for env_id in ENV_VERSIONS:
        variants: list[dict[str, Any]] = [{}, {"trajectory": "random"}, perturbed, *({"baseline": b} for b in BASELINES)]
        for kwargs in variants:
            env = gym.make(env_id, disable_env_checker=True, **kwargs)
            env.reset(seed=0)
            for dtype in (np.float32, np.float64):
                env.step(np.zeros(3, dtype))
            env.close()
        for policy in ("shared", *servo.KERNEL_POLICIES[1:]):  # the shared kernel; the chooser's serial, parallel
            os.environ["PDR_GYM_KERNEL"] = policy
            n = servo.SERIAL_MAX + 1
            venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
            venv.reset(seed=0)
            for dtype in (np.float32, np.float64):
                venv.step(np.zeros((n, 3), dtype))
            venv.close()
        os.environ.pop("PDR_GYM_KERNEL", None)
        for n in (4, servo.WIDE + 1):  # the small batches' kernel and the serial one
            small = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
            small.reset(seed=0)
            for dtype in (np.float32, np.float64):
                small.step(np.zeros((n, 3), dtype))
            small.close()
    from pdr_gym.trajectory import random_trajectory, seeded_random_chains

    # a random trajectory robot by robot (a seed whose first candidates are not all accepted, in the batch's second
    # pass, or a seed beyond int64) and the batch's passes (a vector env's resets)
    random_trajectory(np.random.default_rng(0))
    seeded_random_chains(np.arange(64, dtype=np.int64))
    p = servo.pack_params(RobotParams())
    z = np.zeros(3)
    servo.accel_row(p, z + 0.1, z, z, z)
    servo.inverse_dynamics_row(p, z + 0.1, z, z)


def _codegen_magic() -> list[str]:
    from numba.core.registry import cpu_target

    return list(cpu_target.target_context.codegen().magic_tuple())


def _record(path: Path) -> None:
    """Run :func:`warm_up` (host target) and pickle every registered function's signatures to ``path``."""
    warm_up()
    sigs = {key: list(d.signatures) for key, d in kernel_cache.DISPATCHERS.items() if d.signatures}
    path.write_bytes(pickle.dumps(sigs))


def _compile(path: Path) -> None:
    """Compile the recorded signatures (for the target numba is set to) without running them."""
    import importlib

    sigs = pickle.loads(path.read_bytes())
    for module, _ in sigs:
        importlib.import_module(module)
    for key, signatures in sigs.items():
        for sig in signatures:
            kernel_cache.DISPATCHERS[key].compile(sig)


def _child(args: list[str], env: dict[str, str], cwd: str, what: str) -> str:
    proc = subprocess.run([sys.executable, "-m", "pdr_gym.envs.precompile", *args], env=env, cwd=cwd,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"precompiling ({what}) failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    return proc.stdout


def build(out: Path, targets: tuple[kernel_cache.Target, ...] = kernel_cache.TARGETS, quiet: bool = False) -> dict:
    """Compile what :func:`warm_up` uses for each target into ``out`` (emptied first) and write the manifest; returns it.

    A first process runs the workload for this machine and records the signatures it compiled; then one process a
    target compiles them, without running them (the build machine need not be able to run every target's code).
    """
    out = Path(out)
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    built = []
    pkg_root = str(Path(kernel_cache.__file__).resolve().parent.parent)
    base = {**os.environ, kernel_cache.DISABLE_ENV: "0", "PYTHONDONTWRITEBYTECODE": "1",
            "PYTHONPATH": os.pathsep.join([pkg_root, *filter(None, [os.environ.get("PYTHONPATH")])])}
    for k in ("PDR_GYM_KERNEL", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", kernel_cache.BUILD_ENV, "NUMBA_DISABLE_JIT"):
        base.pop(k, None)
    with tempfile.TemporaryDirectory(prefix="pdr-numba-build-") as scratch:
        sigs = Path(scratch) / "signatures.pkl"
        t0 = time.perf_counter()
        _child(["--_record", str(sigs)], {**base, "NUMBA_CACHE_DIR": str(Path(scratch) / "host")}, pkg_root,
               "the workload")
        if not quiet:
            print(f"pdr_gym: ran the workload in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        for target in targets:
            t0 = time.perf_counter()
            env = {**base, "NUMBA_CPU_NAME": target.cpu, "NUMBA_CPU_FEATURES": target.features,
                   "NUMBA_CACHE_DIR": str(Path(scratch) / target.name), kernel_cache.BUILD_ENV: str(out)}
            magic = json.loads(_child(["--_compile", str(sigs)], env, pkg_root, target.name).strip().splitlines()[-1])
            built.append((target, tuple(magic)))
            if not quiet:
                print(f"pdr_gym: compiled the kernels for {target.name} ({target.cpu} {target.features}) "
                      f"in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    kernel_cache.write_manifest(out, built)
    return json.loads((out / kernel_cache.MANIFEST).read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pdr_gym.envs.precompile", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=kernel_cache.SHIPPED_DIR,
                    help=f"folder of the shipped cache (default: the package's, {kernel_cache.SHIPPED_DIR})")
    names = [t.name for t in kernel_cache.TARGETS]
    ap.add_argument("--targets", default=",".join(names), help=f"comma-separated, of {names} (default: all)")
    ap.add_argument("--_record", dest="record", type=Path, help=argparse.SUPPRESS)
    ap.add_argument("--_compile", dest="compile", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.record:  # the child processes of build()
        _record(args.record)
        return 0
    if args.compile:
        _compile(args.compile)
        print(json.dumps(_codegen_magic()))
        return 0
    chosen = [s.strip() for s in args.targets.split(",") if s.strip()]
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        ap.error(f"--targets: unknown {unknown}; allowed: {names}")
    man = build(args.out, tuple(t for t in kernel_cache.TARGETS if t.name in chosen))
    n = sum(1 for _ in args.out.glob("*.nbc"))
    print(f"pdr_gym: {n} compiled functions for {[t['name'] for t in man['targets']]} in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
