"""The product as a user gets it: a wheel built from this checkout, installed in a fresh venv, run from an empty folder.

The wheel is built without build isolation (no download; or the one ``PDR_GYM_TEST_WHEEL`` names, which
``.ci/run`` built from the same checkout just before), installed with
``--no-deps`` into a new virtual environment whose only view of the third-party
dependencies is a ``.pth`` line to this environment's site-packages. The
checkout itself is not importable there: ``pdr_gym`` must come from the wheel
(asserted), so a missing package, module, config file or asset shows up here.
Every console script then runs on its defaults with short budgets, in an empty
temporary folder, and must exit 0 and write what it says; with numba's cache empty,
none of them compiles a kernel (the wheel ships them compiled, pdr_gym.kernel_cache).
"""

from __future__ import annotations

import ast
import json
import os
import site
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from pdr_gym import kernel_cache
from pdr_gym._compile_notice import MESSAGE as COMPILING

REPO = Path(__file__).resolve().parent.parent
SCRIPTS = ("pdr-eval", "pdr-train", "pdr-results", "pdr-robustness", "pdr-tune", "pdr-sweep")
#: whether this machine can run one of the shipped kernel targets (else everything compiles here, as before)
SHIPS = bool(kernel_cache.host_targets())


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 600) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)} exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\nstderr:\n{proc.stderr[-3000:]}"
    return proc


#: A wheel already built from this checkout (``.ci/run`` builds one before the tests and names it here): tested
#: as it is instead of building another (the build compiles the shipped kernels, minutes).
WHEEL_ENV = "PDR_GYM_TEST_WHEEL"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    given = os.environ.get(WHEEL_ENV)
    if given:
        whl = Path(given).resolve()  # the tests run pip from other folders
        assert whl.is_file() and whl.name.startswith("pdr_gym-") and whl.suffix == ".whl", f"{WHEEL_ENV}={given!r}"
        return whl
    out = tmp_path_factory.mktemp("wheel")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(REPO)],
         cwd=out, env=dict(os.environ))
    (whl,) = out.glob("pdr_gym-*.whl")
    return whl


@pytest.fixture(scope="module")
def numba_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """numba's cache of the installed runs, empty at first: what compiles there is what the wheel did not ship."""
    return tmp_path_factory.mktemp("numba_cache")


@pytest.fixture(scope="module")
def installed(wheel: Path, numba_cache: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """A fresh venv with the wheel installed; returns the environment to run its scripts with."""
    venv = tmp_path_factory.mktemp("venv") / "v"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=venv.parent, env=dict(os.environ))
    py = venv / "bin" / "python"
    purelib = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                        cwd=venv.parent, env=dict(os.environ)).stdout.strip())
    deps = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"], *site.getsitepackages()}
    (purelib / "_pdr_test_deps.pth").write_text("\n".join(sorted(deps)) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "-q", str(wheel)],
         cwd=venv.parent, env=dict(os.environ))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}", MPLBACKEND="Agg", PYTHONUNBUFFERED="1",
               NUMBA_CACHE_DIR=str(numba_cache))
    env.pop(kernel_cache.DISABLE_ENV, None)
    where = _run([str(py), "-c", "import pdr_gym, pdr_gym.agents; print(pdr_gym.__file__); print(pdr_gym.agents.__file__)"],
                 cwd=venv.parent, env=env).stdout.split()
    assert all(Path(w).is_relative_to(purelib) for w in where), where  # from the wheel, not the checkout
    env["PDR_TEST_PY"] = str(py)
    return env


def test_wheel_carries_the_package_the_clis_and_their_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ("pdr_gym/py.typed", "pdr_gym/agents/train.py", "pdr_gym/configs/agents/ppo.yaml",
                     "pdr_gym/configs/robustness/default.yaml", "pdr_gym/configs/tune/sac.yaml",
                     "pdr_gym/configs/env/default.yaml", "pdr_gym/assets/pretrained/ppo_residual/model.zip"):
        assert required in names, required
    manifest = json.loads(zipfile.ZipFile(wheel).read("pdr_gym/_kernel_cache/manifest.json"))  # the build hook ran
    assert [t["name"] for t in manifest["targets"]] == [t.name for t in kernel_cache.TARGETS]
    assert sum(n.startswith("pdr_gym/_kernel_cache/") and n.endswith(".nbc") for n in names) >= 20 * len(kernel_cache.TARGETS)
    assert not any("__pycache__" in n for n in names)
    assert not any(n.startswith(("agents/", "configs/", "tests/")) for n in names)  # no generic top-level names
    top = {n.split("/", 1)[0] for n in names}
    assert top == {"pdr_gym", next(t for t in top if t.endswith(".dist-info"))}
    meta = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    entry_points = zipfile.ZipFile(wheel).read(meta).decode()
    for script in SCRIPTS:
        assert f"{script} = pdr_gym.agents." in entry_points
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)


def test_every_console_script_runs_on_its_defaults_from_an_empty_folder(installed: dict[str, str], tmp_path: Path) -> None:
    env = installed
    work = tmp_path / "empty"
    work.mkdir()
    run = work / "logs" / "ppo" / "PDR-Track-v0_1"
    # independent chains run side by side (each script in its own process, in the same empty folder)
    chains = [
        [["pdr-eval", "--no-progress"]],
        [["pdr-train", "--algo", "ppo", "-n", "2000", "--verbose", "0"],
         ["pdr-eval", "--model", str(run / "best_model.zip"), "--no-plots", "--no-progress", "-o", "eval_agent"],
         ["pdr-results", "logs", "--n-trajectories", "2", "--bootstrap-reps", "50", "-o", "res"]],
        [["pdr-robustness", "--controllers", "fuzzy", "--trajectory", "paper", "--no-plots", "--no-progress", "-o", "rob"]],
        [["pdr-tune", "--algo", "ppo", "-n", "2000", "--n-trials", "1", "--eval-episodes", "2", "-f", "tune"]],
        [["pdr-sweep", "--algo", "ppo", "--seeds", "0", "-n", "2000", "-f", "sweep", "--n-trajectories", "2"]],
    ]

    def chain(cmds: list[list[str]]) -> list[str]:
        return [_run(cmd, work, env).stderr for cmd in cmds]

    with ThreadPoolExecutor(len(chains)) as pool:
        said = [err for errs in pool.map(chain, chains) for err in errs]
    assert (work / "results" / "eval" / "metrics.json").is_file()
    assert (run / "best_model.zip").is_file() and (run / "PDR-Track-v0.zip").is_file()
    assert (work / "eval_agent" / "metrics.json").is_file()
    assert (work / "res" / "results.json").is_file()
    assert (work / "rob" / "leaderboard.json").is_file()
    assert sorted(p.name for p in work.iterdir()) == ["eval_agent", "logs", "res", "results", "rob", "sweep", "tune"]
    if SHIPS:  # the wheel's compiled kernels served every script: numba's empty cache compiled nothing
        assert not any(COMPILING in err for err in said), [err[-500:] for err in said if COMPILING in err]


_HELP = """
import contextlib, io, sys
from importlib.metadata import distribution
out = {}
for ep in distribution("pdr-gym").entry_points.select(group="console_scripts"):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        try:
            code = ep.load()(["--help"])  # what the script's wrapper does: sys.exit(main())
        except SystemExit as stop:
            code = stop.code
    out[ep.name] = (code, buf.getvalue())
print(repr(out))
"""


def test_every_console_script_has_its_help(installed: dict[str, str], tmp_path: Path) -> None:
    """Each entry point of the wheel's metadata loads and its argparse answers ``--help`` (one process for all; the
    scripts' own wrappers in the venv's bin/ ran in the test above)."""
    helps = ast.literal_eval(_run([installed["PDR_TEST_PY"], "-c", _HELP], tmp_path, installed).stdout.splitlines()[-1])
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(helps) == set(declared) >= set(SCRIPTS), sorted(helps)
    for name, (code, text) in helps.items():
        assert code == 0 and text.startswith("usage: ") and name in text.split("\n")[0], (name, code, text[:200])


_COLD_START = """
import json, sys, time
t0 = time.perf_counter()
import numpy as np, gymnasium as gym, pdr_gym
from numba.core import event
compiled = []
class Count(event.Listener):
    def on_start(self, ev):
        compiled.append(getattr(ev.data.get("dispatcher"), "py_func", None).__qualname__)
    def on_end(self, ev):
        pass
event.register("numba:compile", Count())
env = gym.make("PDR-Track-v1", trajectory="random")
obs, _ = env.reset(seed=3)
first_step = time.perf_counter() - t0
rng = np.random.default_rng(0)
out = []
for _ in range(40):
    obs, reward, *_ = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
out += obs.tolist() + [reward]
for n in (8, 100):
    # random trajectories: the vector env's reset makes them in one batch (seeding.random_batch, the chains' test)
    venv = gym.make_vec("PDR-Track-v0", num_envs=n, vectorization_mode="vector_entry_point", trajectory="random")
    obs, _ = venv.reset(seed=5)
    for _ in range(30):
        obs, reward, *_ = venv.step(rng.uniform(-1, 1, (n, 3)))
    out += obs[:3].ravel().tolist() + reward[:3].tolist()
print(json.dumps({"compiled": compiled, "out": out, "first_step_s": first_step}))
"""


@pytest.mark.skipif(not SHIPS, reason="this CPU runs none of the shipped kernel targets (they compile here)")
def test_a_fresh_installation_runs_the_shipped_kernels_without_compiling(installed: dict[str, str], tmp_path: Path) -> None:
    runs = {}
    for mode in ("1", *(t.name for t in kernel_cache.host_targets()), "0"):  # best target, each target, none
        env = {**installed, "NUMBA_CACHE_DIR": str(tmp_path / f"cache_{mode}"), kernel_cache.DISABLE_ENV: mode}
        runs[mode] = json.loads(_run([installed["PDR_TEST_PY"], "-c", _COLD_START], tmp_path, env).stdout.splitlines()[-1])
    for mode, run in runs.items():
        if mode == "0":  # nothing shipped: numba compiles the kernels on first use (what the wheel saves)
            assert len(run["compiled"]) >= 10, run["compiled"]
        else:
            assert run["compiled"] == [], (mode, run["compiled"])
        # every target computes what the host build computes, to the bit (no reassociation in the kernels' fastmath)
        assert run["out"] == runs["0"]["out"], mode
