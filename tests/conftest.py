"""Shared test fixtures.

``fuzzy_paper_rmse`` / ``fuzzy_paper_max``: the fuzzy baseline's pinned per-joint RMSE and
max |error| on the paper trajectory (m; exact centroid, the default plant).
``random_states``: ``random_states(n, seed=0) -> (d, d_dot, d_ddot)``, reachable joint states.

``postgres_url``: a throw-away PostgreSQL server for the multi-machine tests of
``pdr-tune`` (test_tune.py) and ``pdr-sweep`` (test_sweep.py); skipped where the
PostgreSQL server binaries (``/usr/lib/postgresql/*/bin``, or ``initdb`` and
``pg_ctl`` on the PATH) or a driver (psycopg) are missing.
"""

from __future__ import annotations

import glob
import importlib.util
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from pdr_gym.controllers import Controller
from pdr_gym.kinematics import inverse_kinematics, is_reachable
from pdr_gym.params import RobotParams

#: The fuzzy baseline on the paper trajectory (exact centroid, viscous friction 20 N s/m), m.
FUZZY_PAPER_RMSE = np.array([1.0302e-3, 1.0483e-3, 1.3400e-3])
FUZZY_PAPER_MAX = np.array([1.923e-3, 1.980e-3, 2.836e-3])


#: The modules that take longest (CI's ``--durations``), run first: pytest-xdist's ``--dist loadscope`` hands whole
#: modules to the workers in collection order, so a long module collected last would leave the other worker idle
#: at the end (longest first keeps the workers' finishing times close).
LONGEST_FIRST = ("test_installed.py", "test_sweep.py", "test_robustness.py", "test_tune.py", "test_servo.py",
                 "test_pretrained.py", "test_train_cli.py", "test_ablation.py", "test_fuzzy.py", "test_perturbations.py",
                 "test_output_samples.py", "test_env_inputs.py", "test_structure.py")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the order inside a module stays


@pytest.fixture
def fuzzy_paper_rmse() -> np.ndarray:
    return FUZZY_PAPER_RMSE.copy()


@pytest.fixture
def fuzzy_paper_max() -> np.ndarray:
    return FUZZY_PAPER_MAX.copy()


def _random_states(n, seed=0):
    rng = np.random.default_rng(seed)
    r = 0.13 * np.sqrt(rng.uniform(size=4 * n))
    th = rng.uniform(0, 2 * np.pi, 4 * n)
    P = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(-0.66, -0.37, 4 * n)], -1)
    P = P[is_reachable(P, RobotParams(), 0.2)][:n]
    return inverse_kinematics(P), rng.normal(0, 0.5, (len(P), 3)), rng.normal(0, 5, (len(P), 3))


@pytest.fixture
def random_states():
    return _random_states


def _postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[-3]))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb and shutil.which("pg_ctl") else None


@pytest.fixture
def postgres_url():
    """A throw-away PostgreSQL server on 127.0.0.1 (a free port), with a password; stopped afterwards."""
    bindir = _postgres_bin()
    if bindir is None:
        pytest.skip("PostgreSQL server binaries not installed (initdb/pg_ctl; Debian: apt-get install postgresql)")
    if importlib.util.find_spec("psycopg") is None and importlib.util.find_spec("psycopg2") is None:
        pytest.skip("no PostgreSQL driver for SQLAlchemy (pip install 'psycopg[binary]')")
    as_user: list[str] = []
    folder = Path(tempfile.mkdtemp(prefix="pdr-pg-"))
    if os.geteuid() == 0:  # initdb refuses to run as root: run the server as the postgres user
        try:
            pg = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root and there is no 'postgres' user to run the server as")
        if shutil.which("runuser") is None:
            pytest.skip("running as root and runuser is missing")
        os.chown(folder, pg.pw_uid, pg.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    (folder / "pw").write_text("s3cret\n")
    if as_user:
        os.chown(folder / "pw", pg.pw_uid, pg.pw_gid)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    data = folder / "data"

    def run(*cmd: str) -> None:
        subprocess.run([*as_user, *cmd], check=True, capture_output=True, text=True, timeout=120, cwd=folder)

    started = False
    try:
        run(str(bindir / "initdb"), "-D", str(data), "-U", "pdr", f"--pwfile={folder / 'pw'}",
            "--auth=scram-sha-256", "--no-sync", "-E", "UTF8")
        run(str(bindir / "pg_ctl"), "-D", str(data), "-l", str(folder / "server.log"), "-w", "-t", "60", "-o",
            f"-c listen_addresses=127.0.0.1 -p {port} -k {folder} -c fsync=off -c synchronous_commit=off", "start")
        started = True
        subprocess.run([str(bindir / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "pdr", "optuna"],
                       check=True, capture_output=True, text=True, timeout=60, env={**os.environ, "PGPASSWORD": "s3cret"})
        yield f"postgresql://pdr:s3cret@127.0.0.1:{port}/optuna"
    except subprocess.CalledProcessError as exc:
        log = (folder / "server.log").read_text() if (folder / "server.log").is_file() else ""
        pytest.fail(f"could not start PostgreSQL: {exc.cmd}: {exc.stderr}\n{log}")
    finally:
        if started:
            subprocess.run([*as_user, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"],
                           capture_output=True, timeout=60)
        shutil.rmtree(folder, ignore_errors=True)


class _UserController(Controller):
    """A user's controller delegating to a built-in law: it has no compiled form, so it runs on the generic numpy path."""

    name = "wrapped"

    def __init__(self, inner: Controller) -> None:
        self.inner = inner

    def compute(self, d, d_dot, d_ref, d_ref_dot, d_ref_ddot):
        return self.inner.compute(d, d_dot, d_ref, d_ref_dot, d_ref_ddot)


@pytest.fixture
def user_controller():
    """``user_controller(inner)``: a user's :class:`Controller` running ``inner``'s law on the generic path."""
    return _UserController


def _vector_equals_singles(env_id: str, kw: dict, n: int, seed: int, steps: int) -> int:
    """Step ``gym.make_vec(env_id, n)`` and n single envs (seeds ``seed + i``) with the same random actions for
    ``steps`` steps and assert equal observations, rewards and flags throughout (next-step autoreset: a robot resets
    on the step after its episode ended). Returns how many episode ends the singles went through."""
    import gymnasium as gym

    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(env_id, **kw) for _ in range(n)]
    ov, _ = vec.reset(seed=seed)
    np.testing.assert_array_equal(ov, np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]))
    acts = np.random.default_rng(0).uniform(-1, 1, (steps, n, 3)).astype(np.float32)
    pending = [False] * n
    ends = 0
    for a in acts:
        ov, rv, tv, uv, _ = vec.step(a)
        for i, e in enumerate(singles):
            if pending[i]:
                o, _ = e.reset()
                r, t, u, pending[i] = 0.0, False, False, False
            else:
                o, r, t, u, _ = e.step(a[i])
                pending[i] = t or u
                ends += int(t or u)
            np.testing.assert_array_equal(ov[i], o)
            assert (rv[i], tv[i], uv[i]) == (r, t, u)
    return ends


@pytest.fixture
def vector_equals_singles():
    """``vector_equals_singles(env_id, kw, n, seed, steps) -> episode ends``: a vector env against n single envs."""
    return _vector_equals_singles
