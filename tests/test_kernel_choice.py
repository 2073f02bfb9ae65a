"""The threads of the parallel servo loop (issue #17): numba's OpenMP threads start with a short spin-wait."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pdr_gym import kernel_choice

# a fresh process: a parallel vector env, then the CPU time its other threads (numba's) take while it idles
# 5 ms between steps: a thread that has finished its share of a step spins for libgomp's spin count, then sleeps
_IDLE_CPU = r"""
import json, os, time
import numpy as np, gymnasium as gym, numba, pdr_gym
os.environ["PDR_GYM_KERNEL"] = "parallel"
v = gym.make_vec("PDR-Track-v0", num_envs=128)
v.reset(seed=0)
a = np.zeros((128, 3))
v.step(a)
v.step(a)
out = {"layer": numba.threading_layer(), "spin_env_after": os.environ.get("GOMP_SPINCOUNT")}
p0, t0 = time.process_time(), time.thread_time()
for _ in range(40):
    v.step(a)
    time.sleep(0.005)
out["other_threads_cpu_s"] = (time.process_time() - p0) - (time.thread_time() - t0)
print(json.dumps(out))
"""


def _idle_cpu(**env_vars: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY", "NUMBA_NUM_THREADS",
                                                            "PDR_GYM_KERNEL", "NUMBA_THREADING_LAYER")}
    env.update(env_vars)
    out = subprocess.run([sys.executable, "-W", "ignore", "-c", _IDLE_CPU], capture_output=True, text=True, env=env,
                         check=True, cwd=os.path.dirname(__file__))
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def test_numbas_threads_spin_briefly_unless_the_user_says_otherwise():
    """Started by the kernel chooser, numba's OpenMP threads spin for SPIN_COUNT, not libgomp's default 300,000
    (milliseconds: the idle thread takes a core another process needs); the environment is as it was after; a
    user's own GOMP_SPINCOUNT is kept."""
    ours = _idle_cpu()
    if ours["layer"] != "omp":
        pytest.skip(f"numba's threading layer here is {ours['layer']!r}, not OpenMP")
    assert ours["spin_env_after"] is None  # set for the launch only
    default = _idle_cpu(GOMP_SPINCOUNT="300000")  # the user's setting (libgomp's default) is left alone
    assert default["spin_env_after"] == "300000"
    assert ours["other_threads_cpu_s"] < 0.5 * default["other_threads_cpu_s"], (ours, default)


def test_launch_threads_leaves_a_users_setting_and_runs_once(monkeypatch: pytest.MonkeyPatch):
    seen = []
    monkeypatch.setattr(kernel_choice, "_launched", False)
    monkeypatch.setattr(kernel_choice.numba, "get_num_threads", lambda: seen.append(os.environ.get("GOMP_SPINCOUNT")))
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")
    kernel_choice.launch_threads()
    kernel_choice.launch_threads()  # once per process
    assert seen == [None] and "GOMP_SPINCOUNT" not in os.environ
    monkeypatch.setattr(kernel_choice, "_launched", False)
    monkeypatch.delenv("OMP_WAIT_POLICY")
    kernel_choice.launch_threads()
    assert seen == [None, str(kernel_choice.SPIN_COUNT)] and "GOMP_SPINCOUNT" not in os.environ
