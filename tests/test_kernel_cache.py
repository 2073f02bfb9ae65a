"""The shipped kernel cache's choices (pdr_gym.kernel_cache): which targets a host may run, when the cache is void.

The end-to-end check (a wheel installed in a fresh venv starts without compiling, every target computing what the
host build computes) is tests/test_installed.py; these are the decisions that wheel test cannot vary.
"""

from __future__ import annotations

import json
from pathlib import Path

import numba
import pytest

from pdr_gym import kernel_cache

V3 = dict.fromkeys(kernel_cache._X86_V3, True)
V4 = dict.fromkeys(kernel_cache._X86_V4, True)
X86 = "x86_64-unknown-linux-gnu"


def test_a_host_gets_the_targets_its_cpu_can_run_best_first() -> None:
    assert [t.name for t in kernel_cache.host_targets(V4, X86)] == ["x86-64-v4-512", "x86-64-v3"]
    assert [t.name for t in kernel_cache.host_targets(V3, X86)] == ["x86-64-v3"]
    assert kernel_cache.host_targets({**V3, "avx2": False}, X86) == []              # an AVX-only CPU
    assert kernel_cache.host_targets({**V4, "avx512bw": False}, X86)[0].name == "x86-64-v3"  # AVX-512F without BW
    assert kernel_cache.host_targets(V4, "aarch64-unknown-linux-gnu") == []          # another architecture


def test_the_v4_level_includes_v3_and_v3_includes_v2() -> None:
    assert set(kernel_cache._X86_V2) < set(kernel_cache._X86_V3) < set(kernel_cache._X86_V4)


@pytest.fixture
def shipped(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    """A stand-in shipped folder: write a manifest, read what :func:`shipped_targets` makes of it on a v4 host."""
    monkeypatch.setattr(kernel_cache, "SHIPPED_DIR", tmp_path)
    monkeypatch.setattr(kernel_cache, "host_targets", lambda: kernel_cache.TARGETS)
    monkeypatch.delenv(kernel_cache.DISABLE_ENV, raising=False)

    def read(manifest: dict | None, switch: str | None = None) -> list[str]:
        if manifest is not None:
            (tmp_path / kernel_cache.MANIFEST).write_text(json.dumps(manifest))
        if switch is not None:
            monkeypatch.setenv(kernel_cache.DISABLE_ENV, switch)
        kernel_cache.shipped_targets.cache_clear()
        try:
            return [t.name for t, _ in kernel_cache.shipped_targets()]
        finally:
            kernel_cache.shipped_targets.cache_clear()
    return read


def _manifest(**over) -> dict:
    man = {"numba": numba.__version__, "python": kernel_cache._python_tag(),
           "targets": [{"name": t.name, "magic": [X86, t.cpu, t.features]} for t in kernel_cache.TARGETS]}
    return {**man, **over}


def test_the_shipped_cache_serves_only_the_numba_and_python_that_built_it(shipped) -> None:
    assert shipped(None) == []                                            # no manifest: a checkout, nothing shipped
    assert shipped(_manifest()) == ["x86-64-v4-512", "x86-64-v3"]
    assert shipped(_manifest(numba="0.0.1")) == []                        # another numba: its index would not load
    assert shipped(_manifest(python="py27")) == []
    assert shipped(_manifest(targets=[{"name": "x86-64-v3", "magic": [X86, "x86-64-v3", ""]}])) == ["x86-64-v3"]


def test_the_environment_variable_switches_the_shipped_cache_off_or_to_one_target(shipped) -> None:
    assert shipped(_manifest(), "0") == []
    assert shipped(_manifest(), "x86-64-v3") == ["x86-64-v3"]
    assert shipped(_manifest(), "1") == ["x86-64-v4-512", "x86-64-v3"]
