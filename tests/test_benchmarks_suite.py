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

import numpy as np
import pytest

from pdr_gym import kernel_cache

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _bench_module(name: str) -> Any:
    """``benchmarks/<name>.py`` loaded as a module (the benchmarks are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(f"pdr_benchmark_{name}", BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def run_py() -> Any:
    return _bench_module("run")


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
    chooser = busy_default["chooser"]  # N=128 > SERIAL_MAX: the default kernel (the shared one), and what it did
    assert chooser["kernel"] == chooser["running"] == "SharedKernel" and chooser["probes"] is None
    assert chooser["calls"] >= 2 and chooser["seconds"] > 0
    assert busy_default["ratio"] == pytest.approx(busy_default["steps_per_s"] / busy_one["steps_per_s"])
    # side by side in one process: the chooser's env against the one-thread env, 2 rounds of loop-time / 4 each
    assert paired["busy_processes"] == 1 and paired["rounds"] == 2 and paired["slot_s"] == pytest.approx(0.0125)
    assert paired["reference"] == "1 thread in the same process" and len(paired["round_ratios"]) == 2
    assert all(_positive(paired[k]) for k in ("steps_per_s", "reference_steps_per_s", "ratio"))
    assert paired["ratio"] == pytest.approx(paired["steps_per_s"] / paired["reference_steps_per_s"])
    assert paired["kernel"] == "SharedKernel" and paired["chooser"]["running"] is None
    blocks = paired["chooser"]["blocks"]  # the shared kernel's blocks: written by the caller, by the worker, redone
    assert blocks["caller"] + blocks["workers"] > 0 and blocks["redone"] >= 0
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
    mod = _bench_module("bench_single")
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
    ab = _bench_module("bench_ab")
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


def test_ab_benchmark_of_the_single_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """bench_ab.py --single: the single env's steps/s of both checkouts, each with its ratio to Pendulum-v1 timed in
    the same process; no vector rows; --single-steps checked."""
    ab = _bench_module("bench_ab")
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = tmp_path / "ab.json"
    assert ab.main(["--base", "HEAD", "--single", "--single-steps", "3", "--rounds", "1", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["n"], r["threads"]) for r in rows] == [(1, "single env")]
    r = rows[0]
    assert _positive(r["this"]) and _positive(r["base"]) and r["ratio"] == pytest.approx(r["this"] / r["base"])
    assert _positive(r["this_over_pendulum"]) and _positive(r["base_over_pendulum"])
    table = capsys.readouterr().out
    assert "| single env |" in table and "| N | threads |" not in table
    with pytest.raises(SystemExit) as exc:
        ab.main(["--base", "HEAD", "--single", "--single-steps", "0"])
    assert exc.value.code == 2


def test_ab_benchmark_of_the_fast_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    """bench_ab.py --integrator const_accel: both checkouts' vector env with the fast path (its rows and its name in
    the header and the JSON, with the command); an unknown integrator is refused."""
    ab = _bench_module("bench_ab")
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = tmp_path / "ab.json"
    argv = ["--base", "HEAD", "--n", "2", "--threads", "1", "--rounds", "1", "--integrator", "const_accel",
            "--json", str(out)]
    assert ab.main(argv) == 0
    data = json.loads(out.read_text())
    assert data["integrator"] == "const_accel" and data["command"] == " ".join(["python benchmarks/bench_ab.py", *argv])
    assert [(r["n"], r["threads"]) for r in data["rows"]] == [(2, "1")] and _positive(data["rows"][0]["this"])
    assert "integrator=const_accel" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        ab.main(["--base", "HEAD", "--integrator", "leapfrog"])
    assert exc.value.code == 2


def test_ab_benchmark_paired_in_one_process(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """bench_ab.py --paired: the base's package copied under another name with every ``pdr_gym`` rewritten (it imports
    beside this checkout's, and registers no env id over this checkout's); both vector envs in one process, a row per
    N and thread setting with the per-round ratios, their IQM inside their range, and a verdict that follows the
    interval (faster / slower / within on synthetic rounds); --slot 0 and --paired with --single refused."""
    ab = _bench_module("bench_ab")
    copy = ab.base_package_copy(ab.HERE, tmp_path / "copy")
    sources = list((copy / "pdr_gym_base").rglob("*.py"))
    assert sources and not any(ab.re.search(r"\bpdr_gym\b", f.read_text()) for f in sources)
    assert not (copy / "pdr_gym_base" / "_kernel_cache").exists()
    rng = np.random.default_rng(0)
    base = list(rng.uniform(0.9e6, 1.1e6, 20))
    assert ab.paired_summary([1.2 * b for b in base], base)["verdict"] == "faster"
    assert ab.paired_summary([0.8 * b for b in base], base)["verdict"] == "slower"
    same = ab.paired_summary([b * f for b, f in zip(base, rng.uniform(0.9, 1.1, 20))], base)
    assert same["verdict"] == "within" and same["ci95"][0] <= same["iqm"] <= same["ci95"][1]
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = tmp_path / "ab.json"
    argv = ["--base", "HEAD", "--paired", "--n", "2", "--threads", "1", "--rounds", "2", "--slot", "0.02",
            "--json", str(out)]
    assert ab.main(argv) == 0
    data = json.loads(out.read_text())
    assert data["mode"] == "paired" and [(r["n"], r["threads"]) for r in data["rows"]] == [(2, "1")]
    (row,) = data["rows"]
    p = row["paired"]
    assert len(p["ratios"]) == 2 and all(_positive(r) for r in p["ratios"])
    assert p["min"] <= p["iqm"] <= p["max"] and row["ratio"] == p["iqm"] and p["verdict"] in ("faster", "slower", "within")
    assert _positive(row["this"]) and _positive(row["base"])
    assert "both in one process" in capsys.readouterr().out
    for bad in (["--slot", "0"], ["--single"]):
        with pytest.raises(SystemExit) as exc:
            ab.main(["--base", "HEAD", "--paired", *bad])
        assert exc.value.code == 2


def test_ab_benchmark_says_whether_results_are_identical(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    """bench_ab.py --identical: each configuration's digest of both checkouts at each N (the same code: identical,
    exit 0); the digest tells two integrators apart; a differing digest is reported and makes the exit status 1."""
    ab = _bench_module("bench_ab")
    monkeypatch.setenv("NUMBA_DISABLE_JIT", "1")
    out = tmp_path / "ab.json"
    argv = ["--base", "HEAD", "--n", "2", "--threads", "1", "--rounds", "1", "--identical", "--identical-steps", "3",
            "--json", str(out)]
    assert ab.main(argv) == 0
    data = json.loads(out.read_text())
    assert [(r["n"], r["config"], r["identical"]) for r in data["identical"]] == [
        (2, name, True) for name in ab.IDENTICAL_CONFIGS]
    assert "| 2 | yes | yes | yes |" in capsys.readouterr().out
    one = ab.digest(ab.HERE, 2, False, 3, {"trajectory": "random", "integrator": "rk4"})
    assert len(one) == 64 and one == ab.digest(ab.HERE, 2, False, 3, {"trajectory": "random", "integrator": "rk4"})
    assert one != ab.digest(ab.HERE, 2, False, 3, {"trajectory": "random", "integrator": "const_accel"})
    real = ab.digest
    monkeypatch.setattr(ab, "digest", lambda tree, n, host, steps, kw: real(tree, n, host, steps, kw) + (
        str(tree) if kw.get("baseline") == "computed_torque" else ""))
    assert ab.main(argv) == 1
    assert "| 2 | yes | yes | **no** |" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        ab.main(["--base", "HEAD", "--identical", "--identical-steps", "0"])
    assert exc.value.code == 2


def test_copy_benchmark_tables_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """benchmarks/bench_copy.py: memcpy at each relative offset for each size, the vector env's rate with its aligned
    and a misaligned observation copy (and their ratio), the JSON with its command; bad sizes refused."""
    bench = _bench_module("bench_copy")
    out = tmp_path / "copy.json"
    assert bench.main(["--sizes", "32768", "--n", "3", "--steps", "2", "--repeats", "1", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    (row,) = data["memcpy"]
    assert row["bytes"] == 32768 and sorted(int(k) for k in row["us"]) == sorted(bench.OFFSETS)
    assert all(_positive(v) for v in row["us"].values())
    (env,) = data["vector_env"]
    assert env["n"] == 3 and env["obs_bytes"] == 3 * 22 * 4
    assert env["aligned_over_misaligned"] == pytest.approx(env["steps_per_s"]["aligned"] / env["steps_per_s"]["misaligned"])
    assert data["command"].startswith("python benchmarks/bench_copy.py --sizes 32768")
    assert "| 32,768 |" in capsys.readouterr().out
    from pdr_gym.envs import buffers, pdr_track_vector
    assert pdr_track_vector.aligned_copy is buffers.aligned_copy  # the env's own copy put back after the loops
    with pytest.raises(SystemExit) as exc:
        bench.main(["--sizes", "0"])
    assert exc.value.code == 2


@pytest.fixture(scope="module")
def stages_py() -> Any:
    return _bench_module("bench_stages")


def test_stage_profile_rows_json_readme_and_figure(stages_py: Any, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """benchmarks/bench_stages.py: every stage timed at each block size, the plant step's three parts as shares that
    add up to 1, the whole kernel's plant step beside them, the acceleration's instruction count; the JSON, the README
    block between its markers (the rest of the file kept) and the figure; in its smallest form."""
    out, fig, readme = tmp_path / "stages.json", tmp_path / "stages.png", tmp_path / "README.md"
    readme.write_text("before\n<!-- stages:begin -->\nold\n<!-- stages:end -->\nafter\n")
    assert stages_py.main(["--lanes", "1", "5", "--calls", "3", "--repeats", "1", "--warm-steps", "2",
                           "--instructions", "--json", str(out), "--plot", str(fig), "--readme", str(readme)]) == 0
    data = json.loads(out.read_text())
    assert [(r["env_id"], r["lanes"]) for r in data["profiles"]] == [("PDR-Track-v0", 1), ("PDR-Track-v0", 5)]
    for r in data["profiles"]:
        assert set(r["ns_per_robot"]) == set(stages_py.STAGES) and all(_positive(v) for v in r["ns_per_robot"].values())
        assert math.isclose(sum(r["shares"][p] for p in stages_py.PARTS), 1.0)
        assert r["whole"]["n_sub"] == 10 and _positive(r["parts_over_whole"])
        assert all(_positive(r["whole"][k]) for k in ("agent_step", "plant_step", "call_with_ten_arrays"))
    counts = data["accel_instructions"]["per_robot"]
    # one acceleration is some fifty multiplies and fused multiply-adds a robot (eqs 8-21 and the 3x3 solve), a square
    # root and three divisions (and the Coulomb loop's division), in vector code (ymm: 4 robots an instruction, zmm: 8)
    assert counts["multiply-class"] > 20 and counts["add-class"] > 1 and 0.4 <= counts["divide/sqrt"] <= 1.5
    # from the kept pose: no sphere intersection (its square root and division), fewer multiplies
    posed = data["accel_instructions"]["per_robot_posed"]
    assert counts["multiply-class"] > posed["multiply-class"] > 10 and posed["divide/sqrt"] <= counts["divide/sqrt"] - 0.4
    assert fig.stat().st_size > 10_000
    text = readme.read_text()
    assert text.startswith("before\n<!-- stages:begin -->\n`python benchmarks/bench_stages.py --lanes 1 5")
    assert "| integrator step |" in text and "| parts / whole |" in text and "old" not in text
    assert text.endswith("after\n") and "PDR-Track-v0, 5 lanes, RK4 |" in text
    assert "| acceleration |" in capsys.readouterr().out


def test_stage_profile_of_the_fast_path(stages_py: Any, tmp_path: Path) -> None:
    """--integrators: a column for each integrator at each block size; the fast path's step is one acceleration and
    the update, so it costs less than RK4's four on the same robots and more than one acceleration alone's share."""
    out = tmp_path / "stages.json"
    assert stages_py.main(["--lanes", "4", "--integrators", "rk4", "const_accel", "--calls", "20", "--repeats", "3",
                           "--warm-steps", "2", "--json", str(out)]) == 0
    rk4, fast = json.loads(out.read_text())["profiles"]
    assert (rk4["integrator"], fast["integrator"]) == ("rk4", "const_accel") and rk4["lanes"] == fast["lanes"] == 4
    assert fast["ns_per_robot"]["integrator step"] < rk4["ns_per_robot"]["integrator step"]
    assert rk4["ns_per_robot"]["integrator step"] > 2 * rk4["ns_per_robot"]["acceleration"]
    with pytest.raises(SystemExit) as e:
        stages_py.main(["--integrators", "rk5"])
    assert e.value.code == 2


def test_stage_profile_block_is_the_kernels(stages_py: Any) -> None:
    """The block the stages are timed on is what the kernel makes: the robots' state gathered, and an acceleration on
    it equal to the single-robot entry's (``servo.accel_row``) for the same state and command."""
    from pdr_gym import servo as S

    core = stages_py.task_core("PDR-Track-v0", 6, warm_steps=3)
    W, coulomb = stages_py.block_of(core)
    assert not coulomb  # the paper's robot: viscous friction only
    for j in range(6):
        assert [W[(S.W_D + k) * S.BLOCK + j] for k in range(3)] == list(core.d[j])
        assert [W[(S.W_V + k) * S.BLOCK + j] for k in range(3)] == list(core.v[j])
    S._plant_step(W, 6, core.C, int(core.C[S.C_CTRL]), False)
    for k in range(3):  # the accelerations' state: the robots' own (what _accel_at_state copies)
        for j in range(6):
            W[(S.W_SD + k) * S.BLOCK + j] = W[(S.W_D + k) * S.BLOCK + j]
            W[(S.W_SV + k) * S.BLOCK + j] = W[(S.W_V + k) * S.BLOCK + j]
    for j in range(6):
        W[S.W_OK * S.BLOCK + j] = 1.0
    S._accel_blk(W, 6, False, False)
    for j in range(6):
        command = [W[(S.W_QC + k) * S.BLOCK + j] for k in range(3)]
        ok, acc = S.accel_row(core.R[j, :S.N_PARAMS], core.d[j], core.v[j], command, np.zeros(3))
        assert ok and np.array_equal(acc, [W[(S.W_KA + k) * S.BLOCK + j] for k in range(3)])


def test_stage_profile_counts_vector_instructions_per_lane(stages_py: Any) -> None:
    """The instruction count: ymm instructions do 4 lanes, zmm 8; xmm and scalar ones (the remainder) are left out."""
    asm = "\n".join(["\t.text", "# a comment", "\tvfmadd231pd\t%ymm1, %ymm2, %ymm3", "\tvmulpd\t%zmm1, %zmm2, %zmm3",
                     "\tvfnmsub213pd\t(%rax), %ymm2, %ymm3", "\tvsubpd\t%ymm1, %ymm2, %ymm3",
                     "\tvmaxpd\t%zmm1, %zmm2, %zmm3", "\tvdivpd\t%ymm1, %ymm2, %ymm3", "\tvsqrtpd\t%zmm1, %zmm2",
                     "\tvmulsd\t%xmm1, %xmm2, %xmm3", "\tvaddpd\t%xmm1, %xmm2, %xmm3", "\tvmovupd\t%ymm1, (%rax)"])
    assert stages_py.count_vector_fp(asm) == {"multiply-class": 0.25 + 0.125 + 0.25, "add-class": 0.25 + 0.125,
                                              "divide/sqrt": 0.25 + 0.125}


def test_stage_profile_lanes_are_checked(stages_py: Any, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as e:
        stages_py.main(["--lanes", "33"])
    assert e.value.code == 2 and "--lanes must be between 1 and servo.BLOCK = 32, got [33]" in capsys.readouterr().err


@pytest.fixture(scope="module")
def goals_py() -> Any:
    return _bench_module("bench_goals")


def test_goal_verdicts_from_the_interval(goals_py: Any) -> None:
    """bench_goals.summarise: met when the IQM's 95 % interval lies at or above the bar, not met when it lies below,
    undecided when it straddles it; the IQM, median, range and rounds at the bar of the values given."""
    above = goals_py.summarise([3.2, 3.4, 3.1, 3.6, 3.3, 3.5], 3.0)
    assert above["verdict"] == "met" and above["at_goal"] == 6 and above["ci95"][0] >= 3.0
    assert above["iqm"] == pytest.approx(np.mean([3.2, 3.3, 3.4, 3.5]))  # the middle half of six values
    assert (above["median"], above["min"], above["max"]) == (pytest.approx(3.35), 3.1, 3.6)
    below = goals_py.summarise([2.1, 2.4, 2.2, 2.6, 2.3], 3.0)
    assert below["verdict"] == "not met" and below["at_goal"] == 0 and below["ci95"][1] < 3.0
    mixed = goals_py.summarise([2.0, 4.0, 2.2, 3.9, 2.1, 4.1, 2.5, 3.5], 3.0)
    assert mixed["verdict"] == "undecided" and mixed["at_goal"] == 4
    assert mixed["ci95"][0] < 3.0 <= mixed["ci95"][1]
    for bad in ([], [1.0, float("nan")]):
        with pytest.raises(ValueError, match="values"):
            goals_py.summarise(bad, 1.0)
    # the goals read the rounds' rates: a ratio is of one round's rates
    rates = [{"pendulum": 10.0, "v0": 20.0, "rk4": 1e6, "const_accel": 2.5e6, "envpool": 5e5}] * 4
    v = goals_py.verdicts(rates, {}, [1.1, 1.2, 1.1, 1.3])
    assert v["single"]["iqm"] == pytest.approx(2.0) and v["envpool_const"]["iqm"] == pytest.approx(5.0)
    assert v["rate_const"]["verdict"] == "met" and v["rate_rk4"]["verdict"] == "not met"
    assert v["busy"]["verdict"] == "met" and "busy_null" not in v and "control" not in v["busy"]
    # the busy-core goal's control: summarised alike, marked, and its table row says so instead of a verdict
    c = goals_py.verdicts(rates, {}, [1.1, 1.2, 1.1, 1.3], [0.98, 1.01, 1.0, 1.02])
    assert c["busy_null"]["control"] is True and c["busy_null"]["iqm"] == pytest.approx(np.mean([1.0, 1.01]))
    assert c["busy"] == v["busy"]
    rows = goals_py.format_table(c, 4096).splitlines()
    assert rows[-1].startswith("| busy core, the control: one thread / one thread, side by side | 1 | 4 |")
    assert rows[-1].endswith("| control (parity) |") and rows[-2].endswith("| **met** |")
    skipped = goals_py.verdicts([{k: r for k, r in rates[0].items() if k != "envpool"}], {"envpool": "skipped (x)"},
                                None)
    assert skipped["envpool_rk4"] == {"name": goals_py.GOALS[3].name, "goal": 3.0, "skipped": "skipped (x)"}
    assert "busy" not in skipped and skipped["single"]["rounds"] == 1


def test_goals_benchmark_table_json_readme_and_figure(goals_py: Any, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """benchmarks/bench_goals.py in its smallest form: every subject's rate each round, each goal's summary (or
    EnvPool's skip reason), the table between the README's markers (the rest kept), the JSON and the figure; the
    busy-core goal refused for a batch whose kernel does not choose its threads, bad arguments refused."""
    out, fig, readme = tmp_path / "goals.json", tmp_path / "goals.png", tmp_path / "README.md"
    readme.write_text("before\n<!-- goals:begin -->\nold\n<!-- goals:end -->\nafter\n")
    assert goals_py.main(["--n", "96", "--rounds", "2", "--slot", "0.02", "--busy-rounds", "2", "--no-progress",
                          "--json", str(out), "--plot", str(fig), "--readme", str(readme)]) == 0
    data = json.loads(out.read_text())
    assert data["command"].startswith("python benchmarks/bench_goals.py --n 96") and data["n"] == 96
    assert len(data["rates"]) == 2
    ran = {"pendulum", "v0", "rk4", "const_accel"} | ({"envpool"} if "envpool" not in data["skipped"] else set())
    assert all(set(r) == ran and all(_positive(x) for x in r.values()) for r in data["rates"])
    goals = data["goals"]
    assert set(goals) == {g.key for g in goals_py.GOALS} | {"busy", "busy_null"}
    for key, s in goals.items():
        if "skipped" in s:
            assert key.startswith("envpool") and s["skipped"].startswith("skipped (pip install -e '.[bench]')")
            continue
        assert s["rounds"] == 2 and len(s["values"]) == 2 and s["verdict"] in ("met", "not met", "undecided")
        assert s["ci95"][0] <= s["iqm"] <= s["ci95"][1]
    r0 = data["rates"][0]
    assert goals["single"]["values"][0] == pytest.approx(r0["v0"] / r0["pendulum"])
    assert goals["busy"]["values"] == data["busy"]["round_ratios"]
    assert goals["busy_null"]["values"] == data["busy"]["null_round_ratios"] and goals["busy_null"]["control"]
    assert len(data["busy"]["null_round_ratios"]) == 2 and all(_positive(x) for x in data["busy"]["null_round_ratios"])
    text = readme.read_text()
    assert text.startswith("before\n<!-- goals:begin -->\n`python benchmarks/bench_goals.py --n 96")
    assert text.endswith("<!-- goals:end -->\nafter\n") and "old" not in text
    assert "| single env PDR-Track-v0 / Pendulum-v1 | 1.5 | 2 |" in text and "vector N=96, const_accel" in text
    assert "| busy core, the control: one thread / one thread, side by side | 1 | 2 |" in text
    assert fig.stat().st_size > 0
    with pytest.raises(SystemExit) as exc:
        goals_py.main(["--n", "32", "--rounds", "1"])  # the busy-core goal needs a batch above SERIAL_MAX
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        goals_py.main(["--slot", "0"])
    assert exc.value.code == 2
    assert "must be" in capsys.readouterr().err


def test_readme_goals_table_is_the_committed_run(goals_py: Any) -> None:
    """README's goals table is the one ``docs/figures/goals.json`` holds (the command's output, not typed by hand), and
    the verdicts follow from its intervals."""
    root = BENCH.parent
    data = json.loads((root / "docs" / "figures" / "goals.json").read_text())
    begin, end = goals_py.README_MARKERS
    readme = (root / "README.md").read_text()
    block = readme[readme.index(begin) + len(begin):readme.index(end)]
    assert f"`{data['command']}`" in block
    assert goals_py.format_table(data["goals"], data["n"]) in block
    for s in data["goals"].values():
        assert s == {**s, **goals_py.summarise(s["values"], s["goal"])}  # the summary is its values'
