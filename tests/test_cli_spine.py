"""One CLI spine (issue #16): every tool spells its shared options the same way, has one ``main`` wrapper, trains
through one experiment builder, and no module of agents/ exceeds 800 lines."""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest

import pdr_gym.agents.ablation as ablation
import pdr_gym.agents.evaluate as evaluate
import pdr_gym.agents.results as results
import pdr_gym.agents.robustness as robustness
import pdr_gym.agents.sweep as sweep
import pdr_gym.agents.train as train
import pdr_gym.agents.tune as tune
from pdr_gym.agents.cli import ALGO_CHOICES, ENV_KWARGS_HELP, ReturningParser, run_cli
from pdr_gym.agents.common import ALGOS, StoreEnvKwargs, parse_env_kwargs
from pdr_gym.envs import ENV_ID
from pdr_gym.errors import ConfigError

AGENTS = Path(__file__).resolve().parent.parent / "agents"
CLIS = {"pdr-train": train, "pdr-tune": tune, "pdr-sweep": sweep, "pdr-eval": evaluate, "pdr-robustness": robustness,
        "pdr-results": results, "pdr-ablate": ablation}
MAX_LINES = 800


def parsers() -> dict[str, argparse.ArgumentParser]:
    return {name: module.build_parser() for name, module in CLIS.items()}


def option(parser: argparse.ArgumentParser, flag: str) -> argparse.Action | None:
    return next((a for a in parser._actions if flag in a.option_strings), None)


# --------------------------------------------------------------------------- the shared options
def test_every_algo_is_spelled_the_same():
    assert ALGO_CHOICES == tuple(sorted(ALGOS)) == ("ppo", "sac", "td3")
    found = {}
    for name, p in parsers().items():
        a = option(p, "--algo")
        if a is None:
            continue
        found[name] = a
        assert a.option_strings == ["--algo"] and a.dest == "algo", name
        assert tuple(a.choices) == ALGO_CHOICES and a.default is None and a.type is None, name
        assert a.help.startswith("RL algorithm"), (name, a.help)
    assert set(found) == {"pdr-train", "pdr-tune", "pdr-sweep", "pdr-eval", "pdr-robustness"}
    assert found["pdr-tune"].required and not found["pdr-train"].required  # pdr-train: unless --resume
    assert "required unless --resume" in found["pdr-train"].help and "required unless --gather" in found["pdr-sweep"].help


def test_every_env_and_env_kwargs_is_spelled_the_same():
    ps = parsers()
    for name in ("pdr-train", "pdr-tune", "pdr-sweep"):
        a = option(ps[name], "--env")
        assert a.option_strings == ["--env"] and a.dest == "env" and a.default == ENV_ID, name
        assert a.help.startswith("environment id (default: %(default)s"), (name, a.help)
    with_kwargs = [n for n, p in ps.items() if option(p, "--env-kwargs") is not None]
    assert with_kwargs == ["pdr-train", "pdr-tune", "pdr-eval"]  # pdr-sweep passes them on to pdr-train
    for name in with_kwargs:
        a = option(ps[name], "--env-kwargs")
        assert type(a) is StoreEnvKwargs and a.dest == "env_kwargs" and a.option_strings == ["--env-kwargs"], name
        assert a.nargs == "+" and a.default == {} and a.metavar == "KEY:VALUE", name
        assert a.help.startswith(ENV_KWARGS_HELP), (name, a.help)
    # one parser: the same items give the same dict everywhere (pdr-sweep's through pdr-train's parser)
    items = ["trajectory:'random'", "baseline:None", "randomize:{m_MP: 0.3}", "residual_scale:5"]
    expected = parse_env_kwargs(items)
    assert train.build_parser().parse_args(["--algo", "ppo", "--env-kwargs", *items]).env_kwargs == expected
    assert tune.build_parser().parse_args(["--algo", "ppo", "--env-kwargs", *items]).env_kwargs == expected
    assert evaluate.build_parser().parse_args(["--env-kwargs", *items]).env_kwargs == expected
    args, rest = sweep.build_parser().parse_known_args(["--algo", "ppo", "--env-kwargs", *items])
    assert sweep._check_train_args(args, rest).env_kwargs == expected
    for module, argv in ((train, ["--algo", "ppo"]), (tune, ["--algo", "ppo"]), (evaluate, [])):
        assert module.build_parser().parse_args(argv).env_kwargs == {}  # the default


def test_a_flag_means_one_thing_in_every_tool():
    """An option string shared by tools has one dest and type; a dest shared by tools has one spelling."""
    by_flag: dict[str, set] = {}
    by_dest: dict[str, set] = {}
    for name, p in parsers().items():
        for a in p._actions:
            if isinstance(a, argparse._HelpAction) or not a.option_strings:
                continue
            for flag in a.option_strings:
                by_flag.setdefault(flag, set()).add((a.dest, a.type, type(a).__name__))
            by_dest.setdefault(a.dest, set()).add(tuple(a.option_strings))
    assert {f: s for f, s in by_flag.items() if len(s) > 1} == {}
    assert {d: s for d, s in by_dest.items() if len(s) > 1} == {}
    for shared in ("--algo", "--env", "--env-kwargs", "-o", "--seed", "--device", "--num-threads", "--verbose",
                   "-f", "-conf", "-n", "--n-envs", "--eval-episodes", "--storage", "--study-name", "--heartbeat",
                   "--n-trajectories", "--no-progress"):
        assert shared in by_flag, shared


def test_shared_help_style():
    ps = parsers()
    for name, p in ps.items():
        for flag in ("-o", "--seed", "--device", "--num-threads", "--verbose", "-f", "-conf", "--n-envs",
                     "--eval-episodes", "--storage", "--study-name", "--heartbeat"):
            a = option(p, flag)
            if a is not None:
                assert "(default: " in a.help, (name, flag, a.help)
    for name in ("pdr-tune", "pdr-sweep"):
        p = ps[name]
        assert option(p, "--storage").help.startswith("SQLAlchemy database URL of the study (default: sqlite:///")
        assert option(p, "--heartbeat").default == 60
    ev = ps["pdr-eval"]  # its shared pieces keep its own defaults
    assert option(ev, "-o").default == "results/eval" and option(ev, "--device").default == "cpu"
    assert option(ev, "--no-progress").default is False and option(ev, "--no-progress").help == "no progress bars"


# --------------------------------------------------------------------------- one main wrapper
def test_run_cli_turns_errors_into_exit_status_2(capsys):
    def bad(argv):
        raise ConfigError(f"bad value {argv}")

    assert run_cli(bad, ["x"], "pdr-x") == 2
    assert capsys.readouterr().err == "pdr-x: error: bad value ['x']\n"
    assert run_cli(bad, ["y"], None) == 2  # pdr-train's form
    assert capsys.readouterr().err == "error: bad value ['y']\n"
    assert run_cli(lambda argv: 7, None, "pdr-x") == 7

    p = ReturningParser(prog="pdr-y")
    p.add_argument("--n", type=int)
    assert run_cli(lambda argv: p.parse_args(argv) and 0, ["--n", "x"], "pdr-y") == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: pdr-y") and "pdr-y: error: argument --n: invalid int value: 'x'" in err
    with pytest.raises(KeyError):  # not a PDRError: not hidden
        run_cli(lambda argv: {}["k"], None, "pdr-x")


@pytest.mark.parametrize("name", list(CLIS))
def test_every_tool_runs_through_run_cli(name, monkeypatch):
    """Each tool's main is ``run_cli(<its run>, argv, <prog>)``: one wrapper, one error format (pdr-train: none)."""
    module = CLIS[name]
    seen = []

    def spy(fn, argv, prog):
        seen.append((argv, prog))
        return 0

    monkeypatch.setattr(module, "run_cli", spy)
    assert module.main(["--help"]) == 0  # the spy runs nothing: no help printed, no exit
    assert seen == [(["--help"], None if name == "pdr-train" else name)]


@pytest.mark.parametrize("name, argv, prefix", [
    ("pdr-train", ["--algo", "ppo", "-n", "0"], "error: -n/--n-timesteps"),
    ("pdr-tune", ["--algo", "ppo", "--n-trials", "-1"], "pdr-tune: error: --n-trials"),
    ("pdr-sweep", ["--algo", "ppo", "--workers", "0"], "pdr-sweep: error: --workers"),
    ("pdr-eval", ["--n-trajectories", "0", "--trajectory", "random"], "pdr-eval: error: --n-trajectories"),
    ("pdr-robustness", ["--controllers", "fuzy", "--no-progress", "--no-plots"], "pdr-robustness: error: unknown controller"),
    ("pdr-results", ["--from", "/nonexistent/results.json"], "pdr-results: error: --from"),
])
def test_each_tool_keeps_its_error_prefix(name, argv, prefix, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert CLIS[name].main(argv) == 2
    assert capsys.readouterr().err.startswith(prefix)
    assert not any(tmp_path.iterdir())  # refused before anything is written


def test_usage_errors_exit_2(capsys):
    for module, argv in ((train, ["--algo", "dqn"]), (tune, ["--algo", "ppo", "--env-kwargs", "x"]),
                         (sweep, ["--algo", "a2c"]), (evaluate, ["--env-kwargs", "residual_scale"])):
        with pytest.raises(SystemExit) as exc:
            module.main(argv)
        assert exc.value.code == 2
    assert robustness.main(["--trajectory", "spiral"]) == 2  # returned, not raised
    err = capsys.readouterr().err
    assert "pdr-robustness: error: argument --trajectory" in err and "pdr-eval: error: argument --env-kwargs" in err


# --------------------------------------------------------------------------- one experiment builder, module sizes
def _calls(path: Path, attr: str) -> list[int]:
    tree = ast.parse(path.read_text())
    return [n.lineno for n in ast.walk(tree)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == attr]


def test_training_happens_in_the_experiment_builder_only():
    """learn(), SB3's seeding and VecNormalize live in agents/experiment.py; train and tune use its Experiment."""
    for path in sorted(AGENTS.glob("*.py")):
        if path.name == "experiment.py":
            continue
        text = path.read_text()
        assert not _calls(path, "learn") or path.name in ("train.py", "tune.py"), path.name
        assert "set_random_seed" not in text and "VecNormalize(" not in text and "VecMonitor(" not in text, path.name
    for path in (AGENTS / "train.py", AGENTS / "tune.py"):
        tree = ast.parse(path.read_text())
        learn_on = {ast.unparse(n.func.value) for n in ast.walk(tree)
                    if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "learn"}
        assert learn_on == {"exp"}, (path.name, learn_on)  # Experiment.learn, never model.learn
        assert "Experiment(" in path.read_text()
    # pdr-sweep's jobs are pdr-train processes (process isolation, see sweep_jobs), so they train through it too
    from pdr_gym.agents.sweep_jobs import TRAIN_MODULE

    assert TRAIN_MODULE == train.__name__


def test_no_module_of_agents_exceeds_800_lines():
    sizes = {p.name: len(p.read_text().splitlines()) for p in AGENTS.glob("*.py")}
    assert {"cli.py", "experiment.py", "train.py", "tune.py", "sweep.py", "robustness.py"} <= set(sizes)
    assert {n: s for n, s in sizes.items() if s > MAX_LINES} == {}
