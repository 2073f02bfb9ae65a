"""benchmarks/run.py's optional rows (#17): EnvPool anchor, busy core, cold start, in their smallest form.

Only the plumbing: the rows are there, with finite positive numbers or a skip reason. No speed goal is
asserted (the machine running the tests may be loaded). The cold start runs with ``NUMBA_DISABLE_JIT=1``
in its subprocesses so that nothing compiles (a real cold start compiles for 10-30 s).
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from pdr_gym import kernel_cache

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(scope="module")
def run_py() -> Any:
    spec = importlib.util.spec_from_file_location("pdr_bench_run", BENCH / "run.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _positive(x: Any) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_envpool_and_contention_rows(run_py: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bench.json"
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- speed:begin -->\nSTALE-SPEED-BLOCK\n<!-- speed:end -->\ntail\n")
    assert run_py.main(["--quick", "--no-core", "--envpool-n", "128", "--contention", "--contention-n", "128",
                        "--loop-time", "0.05", "--no-contention-idle", "--contention-rounds", "2", "--json", str(out),
                        "--readme", str(readme)]) == 0
    text = readme.read_text()  # --readme: the tables between the markers, the command that made them, the rest kept
    assert "STALE-SPEED-BLOCK" not in text and text.startswith("# x\n") and text.endswith("<!-- speed:end -->\ntail\n")
    assert "`python benchmarks/run.py --quick --no-core" in text and "contention N=128" in text
    data = json.loads(out.read_text())
    assert "single" not in data and "vector" not in data  # --no-core
    (pool,) = data["envpool"]
    assert pool["n"] == 128
    if "skipped" in pool:
        assert pool["skipped"].startswith("skipped (pip install -e '.[bench]')")
    else:
        assert all(_positive(pool[k]) for k in ("steps_per_s", "reference_steps_per_s", "ratio"))
        assert "EnvPool" in pool["reference"] and "Pendulum-v1" in pool["reference"]
    busy_default, busy_one, paired = data["contention"]
    assert busy_default["busy_processes"] == busy_one["busy_processes"] == 1
    assert busy_one["numba_threads"] == 1 and busy_one["numba_num_threads_env"] == 1
    assert busy_default["numba_num_threads_env"] is None
    for r in (busy_default, busy_one):
        assert _positive(r["steps_per_s"]) and _positive(r["ns_per_env_step"])
    assert _positive(busy_default["ratio"])
    chooser = busy_default["chooser"]  # N=128 > SERIAL_MAX: the kernel chooser, and what it did
    assert chooser["running"] in ("serial", "parallel") and chooser["calls"] >= 2 and chooser["seconds"] > 0
    assert 0 <= chooser["switches"] <= chooser["probes"]
    assert busy_default["ratio"] == pytest.approx(busy_default["steps_per_s"] / busy_one["steps_per_s"])
    # side by side in one process: the chooser's env against the one-thread env, 2 rounds of loop-time / 4 each
    assert paired["busy_processes"] == 1 and paired["rounds"] == 2 and paired["slot_s"] == pytest.approx(0.0125)
    assert paired["reference"] == "1 thread in the same process" and len(paired["round_ratios"]) == 2
    assert all(_positive(paired[k]) for k in ("steps_per_s", "reference_steps_per_s", "ratio"))
    assert paired["ratio"] == pytest.approx(paired["steps_per_s"] / paired["reference_steps_per_s"])
    assert 0 <= paired["chooser"]["reverts"] <= paired["chooser"]["switches"] <= paired["chooser"]["probes"]
    assert busy_default["chooser"]["reverts"] <= busy_default["chooser"]["switches"]
    assert data["threads"]["numba_get_num_threads"] >= 1
    table = capsys.readouterr().out
    assert "EnvPool anchor N=128" in table and "contention N=128" in table and "contention N=128, side by side" in table


def test_side_by_side_contention_needs_a_chosen_kernel(run_py: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(BENCH))
    import bench_system

    with pytest.raises(ValueError, match=r"n must exceed servo.SERIAL_MAX = 64 .*got 64"):
        bench_system.bench_contention_paired(64)


def test_envpool_skip_reason(run_py: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(BENCH))
    import bench_system

    monkeypatch.setitem(sys.modules, "envpool", None)  # import envpool raises ImportError
    (row,) = bench_system.bench_envpool([16], 100)
    assert row["skipped"].startswith("skipped (pip install -e '.[bench]'): ") and "envpool" in row["skipped"]


def test_cold_start_rows(run_py: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                         capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")  # the subprocesses' numba: nothing compiles
    out = tmp_path / "cold.json"
    assert run_py.main(["--quick", "--no-core", "--no-envpool", "--cold-start", "--cold-start-n", "8",
                        "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["cold_start"]
    off = [("empty, shipped kernels off",)] if kernel_cache.shipped_targets() else []  # a checkout after precompile
    assert [(r["mode"], r["cache"]) for r in rows] == [
        (m, c) for m in ("single", "vector") for c in ("empty", "warm", *(o[0] for o in off))]
    assert {r["shipped"] for r in rows if "off" in r["cache"]} <= {"none"}
    for r in rows:
        assert _positive(r["wall_s"]) and r["goal_s"] == 3.0
        assert set(r["phases_s"]) >= {"import", "make", "reset", "first step"}
        assert all(math.isfinite(v) and v >= 0 for v in r["phases_s"].values())
        assert r["n_compiled"] >= 0 and math.isfinite(r["compile_s"])
    prof = rows[0]["import_profile"]
    assert _positive(prof["total_s"]) and prof["top_level"] and prof["slowest_self"]
    assert "cold start" in capsys.readouterr().out


def test_vector_row_with_env_options(run_py: Any) -> None:
    """The fast path's row (integrator="const_accel"): named by its options, with the EnvPool reference in the table."""
    (row,) = run_py.bench_vector([8], 80, False, integrator="const_accel")
    assert row["name"] == "vector N=8, integrator=const_accel" and row["env_kwargs"] == {"integrator": "const_accel"}
    assert _positive(row["steps_per_s"]) and _positive(row["steady_steps_per_s"])
    row.update({"reference": "EnvPool Pendulum-v1", "reference_steps_per_s": 1000.0, "ratio": row["steps_per_s"] / 1000})
    table = run_py.format_table(None, [row], [], [])
    assert "| vector N=8, integrator=const_accel |" in table and "EnvPool Pendulum-v1 1,000/s" in table


def test_single_env_benchmark_parts_and_small_kernels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """benchmarks/bench_single.py: every part of the step timed, the ratio to Pendulum-v1, both small-batch kernels
    at each N with which one kernel_for picks, the JSON; in its smallest form."""
    spec = importlib.util.spec_from_file_location("pdr_bench_single", BENCH / "bench_single.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "single.json"
    assert mod.main(["--env-ids", "PDR-Track-v1", "--steps", "30", "--repeats", "1", "--n", "1", "12", "16",
                     "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    (parts,) = data["step_parts"]
    assert parts["env_id"] == "PDR-Track-v1" and parts["kernel"] == "_servo_small" and _positive(parts["ratio"])
    assert set(parts["us"]) == {"gym.make step", "unwrapped step", "core.advance_all", "kernel, compiled entry",
                                "kernel, numba dispatch", "info dict", "Pendulum-v1 gym.make step"}
    assert all(_positive(v) for v in parts["us"].values())
    assert [(r["n"], r["kernel_for"]) for r in data["small_kernels"]] == [(1, "_servo_small"), (12, "_servo_small"),
                                                                          (16, "_servo_serial")]
    assert all(_positive(r["serial_over_small"]) for r in data["small_kernels"])
    table = capsys.readouterr().out
    assert "| info dict |" in table and "| 12 |" in table and kernel_cache.shipped_state() in table


def test_ab_benchmark_measures_this_checkout_against_a_base_commit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """benchmarks/bench_ab.py: both checkouts measured (a worktree of the base), rows with their ratio, the
    worktree removed after; a bad revision is a clear error. No JIT in its subprocesses (nothing compiles)."""
    spec = importlib.util.spec_from_file_location("pdr_bench_ab", BENCH / "bench_ab.py")
    assert spec is not None and spec.loader is not None
    ab = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ab)
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = tmp_path / "ab.json"
    assert ab.main(["--base", "HEAD", "--n", "1", "--threads", "1", "--rounds", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["n"], r["threads"]) for r in rows] == [(1, "1")]
    assert _positive(rows[0]["this"]) and _positive(rows[0]["base"])
    assert rows[0]["ratio"] == pytest.approx(rows[0]["this"] / rows[0]["base"])
    assert not any("pdr_ab_" in line for line in ab.subprocess.run(
        ["git", "worktree", "list"], cwd=ab.HERE, capture_output=True, text=True).stdout.splitlines())
    with pytest.raises(SystemExit) as exc:
        ab.main(["--base", "no-such-revision-xyz"])
    assert exc.value.code == 2
