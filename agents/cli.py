"""The command-line spine of the agent tools: shared argument groups and one ``main`` wrapper.

Every tool (``pdr-train``, ``pdr-tune``, ``pdr-sweep``, ``pdr-eval``, ``pdr-robustness``,
``pdr-results``) declares the options it shares with another through these functions, so
that ``--algo``, ``--env``, ``--env-kwargs``, ``-o``, ``--seed``, ``--device``, ... have one
spelling, one ``dest``, one parser and one help style everywhere (``tests/test_cli_spine.py``).
Each function takes a parser (or an argument group) and returns the argparse action.

:func:`run_cli` is the one ``main`` wrapper: a :class:`pdr_gym.errors.PDRError` (a bad
value, configuration, file or storage) becomes ``<prog>: error: <message>`` on stderr
and exit status 2, as argparse's own usage errors; anything else propagates.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from pdr_gym.agents.common import ALGOS, StoreEnvKwargs
from pdr_gym.envs import ENV_ID
from pdr_gym.errors import PDRError

__all__ = [
    "ALGO_CHOICES",
    "add_readme",
    "ENV_KWARGS_HELP",
    "add_algo",
    "require_algo",
    "add_env",
    "add_env_kwargs",
    "add_output",
    "add_seed",
    "add_device",
    "add_num_threads",
    "add_verbose",
    "add_progress",
    "add_no_progress",
    "add_log_folder",
    "add_conf_file",
    "add_n_timesteps",
    "add_n_envs",
    "add_eval_episodes",
    "add_storage",
    "UsageError",
    "ReturningParser",
    "run_cli",
]

#: The algorithms of every ``--algo`` (the keys of :data:`pdr_gym.agents.common.ALGOS`).
ALGO_CHOICES = tuple(sorted(ALGOS))
#: The first part of every ``--env-kwargs`` help (one syntax: :func:`pdr_gym.agents.common.parse_env_kwargs`).
ENV_KWARGS_HELP = ("environment keyword arguments, key:value pairs (values are YAML; None = null) "
                   "or one YAML/JSON mapping")

_Parser = Any  # argparse.ArgumentParser or an argument group: anything with add_argument


def _default(text: str | None) -> str:
    """The help's default note: ``(default: <text>)``, argparse's own value when ``text`` is None."""
    return f"(default: {'%(default)s' if text is None else text})"


# --------------------------------------------------------------------------- what is trained or evaluated
def add_algo(p: _Parser, required: bool = False, *, of: str | None = None, unless: str | None = None) -> argparse.Action:
    """``--algo {ppo,sac,td3}`` (dest ``algo``, default None).

    ``required``: argparse requires it; ``unless``: required unless that option is given
    (checked by :func:`require_algo`, said in the help); ``of``: what the algorithm is of.
    """
    help = "RL algorithm" + (f" {of}" if of else "")
    if required:
        help += " (required)"
    elif unless:
        help += f" (required unless {unless})"
    return p.add_argument("--algo", required=required, default=None, choices=ALGO_CHOICES, help=help)


def require_algo(parser: argparse.ArgumentParser, args: argparse.Namespace, unless: str) -> None:
    """The usage error (exit 2) of a missing ``--algo`` that is required unless ``unless``."""
    if not args.algo:
        parser.error(f"the following arguments are required: --algo (unless {unless})")


def add_env(p: _Parser, note: str | None = None) -> argparse.Action:
    """``--env`` (dest ``env``): the Gymnasium id, default ``PDR-Track-v0``."""
    return p.add_argument("--env", default=ENV_ID,
                          help=f"environment id (default: %(default)s{', ' + note if note else ''})")


def add_env_kwargs(p: _Parser, note: str | None = None) -> argparse.Action:
    """``--env-kwargs KEY:VALUE ...`` (dest ``env_kwargs``, default ``{}``), parsed by
    :class:`~pdr_gym.agents.common.StoreEnvKwargs`: zoo ``key:value`` pairs or one YAML/JSON mapping;
    a malformed item is a usage error (exit 2)."""
    return p.add_argument("--env-kwargs", nargs="+", action=StoreEnvKwargs, default={}, metavar="KEY:VALUE",
                          help=ENV_KWARGS_HELP + (f"; {note}" if note else ""))


def add_output(p: _Parser, default: str | None, what: str, default_text: str | None = None) -> argparse.Action:
    """``-o/--output-dir`` (dest ``output_dir``): where a tool writes its results."""
    return p.add_argument("-o", "--output-dir", default=default, help=f"{what} {_default(default_text)}")


# --------------------------------------------------------------------------- how it runs
def add_seed(p: _Parser, what: str, default: int | None = 0, default_text: str | None = None) -> argparse.Action:
    """``--seed N`` (dest ``seed``)."""
    return p.add_argument("--seed", type=int, default=default, help=f"{what} {_default(default_text)}")


def add_device(p: _Parser, default: str = "auto") -> argparse.Action:
    """``--device`` (dest ``device``): the PyTorch device."""
    return p.add_argument("--device", default=default, help="PyTorch device: auto, cpu, cuda (default: %(default)s)")


def add_num_threads(p: _Parser, note: str | None = None) -> argparse.Action:
    """``--num-threads N`` (dest ``num_threads``, default 1; -1 leaves PyTorch's default)."""
    return p.add_argument("--num-threads", type=int, default=1,
                          help=f"PyTorch CPU threads, -1 = PyTorch's default (default: %(default)s{': ' + note if note else ''})")


def add_verbose(p: _Parser, levels: str, default: int | None = 1, default_text: str | None = None) -> argparse.Action:
    """``--verbose {0,1,2}`` (dest ``verbose``); ``levels`` says what each level shows."""
    return p.add_argument("--verbose", type=int, default=default, choices=(0, 1, 2), help=f"{levels} {_default(default_text)}")


def add_readme(p: _Parser, block: str) -> argparse.Action:
    """``--readme/--update-readme FILE`` (dest ``readme``): rewrite the ``<!-- <block>:begin/end -->`` block of FILE."""
    return p.add_argument("--readme", "--update-readme", dest="readme", default=None, metavar="FILE",
                          help=f"rewrite the block between <!-- {block}:begin --> and <!-- {block}:end --> in FILE")


def add_progress(p: _Parser) -> argparse.Action:
    """``-P/--progress`` (dest ``progress``): a progress bar (off by default)."""
    return p.add_argument("-P", "--progress", action="store_true", help="show a progress bar (tqdm + rich)")


def add_no_progress(p: _Parser, what: str = "no progress bar") -> argparse.Action:
    """``--no-progress`` (dest ``no_progress``): no progress bars (on by default)."""
    return p.add_argument("--no-progress", action="store_true", help=what)


# --------------------------------------------------------------------------- experiments (pdr-train, pdr-tune, pdr-sweep)
def add_log_folder(p: _Parser, what: str) -> argparse.Action:
    """``-f/--log-folder`` (dest ``log_folder``, default ``logs``)."""
    return p.add_argument("-f", "--log-folder", default="logs", help=f"{what} (default: %(default)s)")


def add_conf_file(p: _Parser, what: str, default_text: str) -> argparse.Action:
    """``-conf/--conf-file`` (dest ``conf_file``): a zoo-format hyperparameter file."""
    return p.add_argument("-conf", "--conf-file", default=None, help=f"{what} {_default(default_text)}")


def add_n_timesteps(p: _Parser, help: str, default: int | None = None) -> argparse.Action:
    """``-n/--n-timesteps N`` (dest ``n_timesteps``)."""
    return p.add_argument("-n", "--n-timesteps", type=int, default=default, help=help)


def add_n_envs(p: _Parser, what: str) -> argparse.Action:
    """``--n-envs N`` (dest ``n_envs``, default None: the hyperparameter file's ``n_envs``)."""
    return p.add_argument("--n-envs", type=int, default=None, help=f"{what} (default: the hyperparameter file's n_envs)")


def add_eval_episodes(p: _Parser, default: int, what: str) -> argparse.Action:
    """``--eval-episodes N`` (dest ``eval_episodes``): validation trajectories per evaluation."""
    return p.add_argument("--eval-episodes", type=int, default=default, help=f"{what} (default: %(default)s)")


def add_storage(p: _Parser, *, default_text: str, study_default: str, unit: str, when_silent: str) -> None:
    """``--storage URL``, ``--study-name``, ``--heartbeat S`` (dests ``storage``, ``study_name``, ``heartbeat``):
    an Optuna study in an SQLAlchemy database, shared by the workers on every machine."""
    p.add_argument("--storage", default=None,
                   help=f"SQLAlchemy database URL of the study (default: {default_text}); "
                        "e.g. postgresql://user:password@host:5432/dbname for workers on several machines")
    p.add_argument("--study-name", default=None, help=f"study name {_default(study_default)}")
    p.add_argument("--heartbeat", type=int, default=60,
                   help=f"seconds between heartbeats of a running {unit}; a {unit} silent for twice this "
                        f"{when_silent} (default: %(default)s)")


# --------------------------------------------------------------------------- main
class UsageError(Exception):
    """A usage mistake found by a :class:`ReturningParser` (reported by :func:`run_cli`, exit status 2)."""

    def __init__(self, message: str, parser: argparse.ArgumentParser) -> None:
        super().__init__(message)
        self.parser = parser


class ReturningParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors raise :class:`UsageError` instead of exiting, so that ``main`` returns 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(message, self)


def run_cli(fn: Callable[[list[str] | None], int], argv: list[str] | None, prog: str | None) -> int:
    """``fn(argv)``, a tool's whole run; returns its exit status.

    A :class:`~pdr_gym.errors.PDRError` prints ``<prog>: error: <message>`` (``prog`` None:
    ``error: <message>``, pdr-train's form, which pdr-sweep finds in its jobs' logs) and
    returns 2; a :class:`UsageError` prints the usage and ``<parser prog>: error: <message>``
    and returns 2. argparse's own usage errors exit with status 2 as usual.
    """
    try:
        return fn(argv)
    except UsageError as exc:
        exc.parser.print_usage(sys.stderr)
        print(f"{exc.parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except PDRError as exc:
        print(f"{prog + ': ' if prog else ''}error: {exc}", file=sys.stderr)
        return 2
