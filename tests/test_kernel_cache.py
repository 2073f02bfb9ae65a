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
    yield read
    kernel_cache.shipped_targets.cache_clear()  # shipped_state() below fills it from the stand-in folder


def _manifest(**over) -> dict:
    man = {"numba": numba.__version__, "python": kernel_cache._python_tag(), "sources": kernel_cache.sources_digest(),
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


def test_a_shipped_cache_built_from_other_servo_sources_serves_nothing_and_says_so(shipped) -> None:
    """A checkout edited since its precompile: numba's keys would miss anyway (they hold the sources' digest), but the
    manifest says so at once, and benchmark headers report it instead of "shipped"."""
    assert shipped(_manifest(sources="0" * 64)) == []
    assert kernel_cache.shipped_state().startswith("stale")
    assert shipped({k: v for k, v in _manifest().items() if k != "sources"}) == []  # a manifest without the digest
    assert shipped(_manifest()) == ["x86-64-v4-512", "x86-64-v3"]
    kernel_cache.shipped_targets.cache_clear()
    assert kernel_cache.shipped_state() == "shipped x86-64-v4-512 (servo._servo_small: x86-64-v3)"
    assert shipped(_manifest(), "x86-64-v4-512") == ["x86-64-v4-512"]  # one target: no other for the small kernel
    assert kernel_cache.shipped_state() == "shipped x86-64-v4-512"
    assert shipped(_manifest(), "x86-64-v3") == ["x86-64-v3"]
    assert kernel_cache.shipped_state() == "shipped x86-64-v3"
    assert shipped(_manifest(), "0") == []
    assert kernel_cache.shipped_state().startswith("off")


def test_the_sources_digest_follows_every_servo_source_and_the_manifest_carries_it(tmp_path: Path) -> None:
    here = Path(kernel_cache.__file__).parent
    for name in kernel_cache.SOURCES:
        (tmp_path / name).write_bytes((here / name).read_bytes())
    assert kernel_cache.sources_digest(tmp_path) == kernel_cache.sources_digest()
    for name in kernel_cache.SOURCES:
        copy = tmp_path / name
        text = copy.read_bytes()
        copy.write_bytes(text + b"\n")
        assert kernel_cache.sources_digest(tmp_path) != kernel_cache.sources_digest(), name
        copy.write_bytes(text)
    kernel_cache.write_manifest(tmp_path, [])
    assert json.loads((tmp_path / kernel_cache.MANIFEST).read_text())["sources"] == kernel_cache.sources_digest()


@pytest.mark.parametrize("state, said", [("stale (the servo sources changed)", True), ("shipped x86-64-v3", False),
                                         ("none (no manifest)", False)])
def test_a_compilation_beside_stale_shipped_kernels_says_why(monkeypatch, capsys, state, said) -> None:
    """The compile notice adds a line when the shipped kernels would have served but are stale (a checkout edited
    since its precompile), and only then."""
    from types import SimpleNamespace

    from pdr_gym import _compile_notice

    monkeypatch.setattr(kernel_cache, "shipped_state", lambda: state)
    notice = _compile_notice._ColdCacheNotice()
    event = SimpleNamespace(data={"dispatcher": SimpleNamespace(py_func=kernel_cache.sources_digest)})  # a pdr_gym function
    notice.on_start(event)
    notice.on_start(event)  # once per process
    err = capsys.readouterr().err
    assert err.count(_compile_notice.MESSAGE) == 1
    assert (f"the shipped kernels are {state}" in err) is said


def test_the_small_batches_kernel_loads_the_avx2_code_first_and_the_others_the_best(monkeypatch) -> None:
    """PREFERRED_TARGETS: a single env's kernel (servo._servo_small) is looked up in the x86-64-v3 build before the
    AVX-512 one (which runs a block of a few lanes slower); every other kernel in TARGETS' order."""
    from pdr_gym import servo

    tried: list[tuple[str, ...]] = []

    class Index:
        def load(self, key):
            tried.append(key[1])
            return None

    class Cache:
        def __init__(self, func):
            self._py_func = func

        def _index_key(self, sig, codegen):
            return (sig, ("host",), "bytecode", "sources")

    class Context:
        def codegen(self):
            return None

    magic = {t.name: (X86, t.cpu, t.features) for t in kernel_cache.TARGETS}
    monkeypatch.setattr(kernel_cache, "shipped_targets", lambda: tuple((t, magic[t.name]) for t in kernel_cache.TARGETS))
    monkeypatch.setattr(kernel_cache, "_index", lambda cache, folder: Index())
    assert kernel_cache.load(Cache(servo._servo_small.py_func), "sig", Context()) is None
    assert tried == [magic["x86-64-v3"], magic["x86-64-v4-512"]]
    tried.clear()
    kernel_cache.load(Cache(servo._servo_serial.py_func), "sig", Context())
    assert tried == [magic["x86-64-v4-512"], magic["x86-64-v3"]]
    monkeypatch.setattr(kernel_cache, "shipped_targets", lambda: ((kernel_cache.TARGETS[0], magic["x86-64-v4-512"]),))
    tried.clear()
    kernel_cache.load(Cache(servo._servo_small.py_func), "sig", Context())  # a host (or a switch) without the AVX2 build
    assert tried == [magic["x86-64-v4-512"]]
