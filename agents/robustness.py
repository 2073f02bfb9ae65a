"""``pdr-robustness``: robustness benchmark of tracking controllers on ``PDR-Track-v0``.

Modelled on the robustness benchmark of the dfki-ric-underactuated-lab double
pendulum: every controller -- the baselines by name, trained residual agents by
``--model`` -- runs the same sweeps, one perturbation at a time, on the paper
trajectory (Table 1) and on test random trajectories
(:func:`pdr_gym.envs.core.test_seeds`, 20 by default so that the full suite
stays fast; ``--n-trajectories`` changes it). The six categories and their grids
are in ``configs/robustness/default.yaml``:

1. ``model_mismatch``: ``m_c``, ``m_L``, ``m_MP``, ``viscous_friction`` of the
   PLANT scaled (0.5x..1.5x), Coulomb friction ADDED (0..5 N, nominal 0 N); the
   controller's model (PD, computed torque) stays the nominal ``RobotParams()``;
2. ``measurement_noise``: position / velocity noise on the controller's
   measurement, each without and with a first-order low-pass filter;
3. ``actuator_noise``: additive force noise per plant step;
4. ``actuator_lag``: first-order actuator response;
5. ``delay``: measurement delay and command delay;
6. ``pushes``: seeded random pushes on the platform (3 per episode, 0.1 s each).

Metrics and score
-----------------
Per grid point: RMSE (m, mean over joints and trajectories, over every plant
step), max |error| (m, worst over joints, steps and trajectories) and success. A
(grid point, trajectory) pair succeeds if the episode is not terminated (joint
limit, singular pose, divergence) AND its max |tracking error| stays under the
threshold (default 5 mm, ``--threshold``). A category's score is its fraction of
successful pairs over all its sweeps and the chosen trajectories (the paper
trajectory counts as one more trajectory); the overall score is the mean of the
six category scores.

Outputs (``-o``, default ``results/robustness``): ``leaderboard.md``,
``leaderboard.json`` (everything, per grid point), one PNG per category, and
``cache.jsonl``: every computed (controller, trajectory suite, grid point) is
appended there as soon as it is done, keyed by everything it depends on
(controller, env options, trajectory seeds, noise seed, the point's
perturbation), so an interrupted run (Ctrl-C) resumes without recomputing, and
changing the grid only computes the new points. ``--fresh`` starts over (do so
after changing pdr_gym's code: the key cannot see that).

Noise and pushes are seeded: trajectory ``i`` of a suite draws from
``numpy.random.default_rng(seed + i)``; the default seed 1234 is the one
``pdr-eval`` (:func:`pdr_gym.agents.evaluation.run_episodes`) uses, so every grid point
reproduces ``pdr-eval`` run with the same env options. (Seeds closer than the
number of trajectories share streams between trajectories.)

Usage::

    pdr-robustness                                     # the three baselines, default grid (about a minute)
    pdr-robustness --model logs/sac/PDR-Track-v0_1/best_model.zip   # an agent beside the baselines
    pdr-robustness --controllers --model a.zip b.zip   # only agents
    pdr-robustness --conf configs/robustness/quick.yaml --trajectory paper -o /tmp/rb
"""

from __future__ import annotations

import argparse
import difflib
import hashlib
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import pdr_gym
from pdr_gym.agents.evaluation import Policy, load_agent, run_episodes
from pdr_gym.config import check_keys, load_yaml, configs_dir
from pdr_gym.envs.config import BASELINES, EnvConfig
from pdr_gym.envs.core import test_seeds
from pdr_gym.errors import ConfigError, PDRError
from pdr_gym.params import RobotParams

__all__ = ["main", "build_parser", "load_config", "build_sweeps", "run_point", "ResultCache", "Sweep", "CATEGORIES"]

PROG = "pdr-robustness"
DEFAULT_CONF = configs_dir() / "robustness" / "default.yaml"
CACHE_NAME = "cache.jsonl"
CACHE_VERSION = 1

CATEGORIES = ("model_mismatch", "measurement_noise", "actuator_noise", "actuator_lag", "delay", "pushes")
TITLES = {
    "model_mismatch": "model mismatch",
    "measurement_noise": "measurement noise",
    "actuator_noise": "actuator noise",
    "actuator_lag": "actuator lag",
    "delay": "delay",
    "pushes": "pushes",
}
#: The keys of each category in the config file (all required).
CATEGORY_KEYS = {
    "model_mismatch": ("parameters", "scale", "coulomb_friction"),
    "measurement_noise": ("position", "velocity", "filter_cutoff"),
    "actuator_noise": ("force",),
    "actuator_lag": ("time_constant",),
    "delay": ("measurement", "command"),
    "pushes": ("force", "count", "duration"),
}
TOP_KEYS = ("success_threshold", "n_trajectories", "seed", "env", *CATEGORIES)
#: Plant parameters that ``model_mismatch.parameters`` may scale.
SCALABLE = ("m_c", "m_L", "m_MP", "viscous_friction", "g")
#: Options that define the trajectories or the nominal conditions: set by the benchmark (the same for
#: every controller) or by the sweeps, so they are dropped from a trained agent's env options.
SUITE_KEYS = ("trajectory", "trajectory_seeds", "n_via_points", "segment_time")
PERTURBATION_KEYS = ("params", "model_params", "randomize", "obs_noise_position", "obs_noise_velocity",
                     "meas_noise_position", "meas_noise_velocity", "meas_filter_cutoff", "meas_delay",
                     "command_delay", "actuator_noise", "actuator_lag", "pushes")
#: Not allowed in the config's ``env``: per-controller, per-suite or swept options.
ENV_FORBIDDEN = ("baseline", "baseline_kwargs", "trajectory", "trajectory_seeds", *PERTURBATION_KEYS)

NOMINAL = RobotParams()


# --------------------------------------------------------------------------- the sweeps
@dataclass(frozen=True)
class Sweep:
    """One swept parameter of a category: a grid of values and the env options of each."""

    category: str
    name: str  #: e.g. "m_MP", "position_filtered"
    xlabel: str  #: axis label, in the plot's unit
    xscale: float  #: plot unit per SI unit (1e3 for mm or ms)
    values: tuple[float, ...]  #: as written in the config (SI; a scale factor for model mismatch)
    overrides: tuple[dict[str, Any], ...]  #: PDR-Track-v0 options of each grid point
    nominal: tuple[bool, ...]  #: whether the point is physically the unperturbed robot


def _real(value: Any, where: str, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} must be a finite number, got {value!r}")
    if value < lo or value > hi or (lo_open and value == lo):
        bracket = "(" if lo_open else "["
        raise ConfigError(f"{where} must be in {bracket}{lo:g}, {hi:g}], got {value!r}")
    return float(value)


def _grid(section: Mapping[str, Any], key: str, where: str, lo: float, hi: float, lo_open: bool = False) -> tuple[float, ...]:
    values = section[key]
    if not isinstance(values, list) or not values:
        raise ConfigError(f"{where}.{key} must be a non-empty list of numbers, got {values!r}")
    return tuple(_real(v, f"{where}.{key}[{i}]", lo, hi, lo_open) for i, v in enumerate(values))


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and validate a robustness config (see ``configs/robustness/default.yaml``)."""
    name = str(path)
    conf = load_yaml(path)
    check_keys(conf.keys(), TOP_KEYS, name)
    for key in TOP_KEYS:
        if key not in conf:
            raise ConfigError(f"{name}: missing key {key!r}")
    _real(conf["success_threshold"], f"{name}: success_threshold", 0.0, 1.0, lo_open=True)
    for key in ("n_trajectories", "seed"):
        v = conf[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < (1 if key == "n_trajectories" else 0):
            raise ConfigError(f"{name}: {key} must be an integer >= {1 if key == 'n_trajectories' else 0}, got {v!r}")
    env = conf["env"] if conf["env"] is not None else {}
    if not isinstance(env, Mapping):
        raise ConfigError(f"{name}: env must be a mapping of PDR-Track-v0 options, got {env!r}")
    fixed = [k for k in env if k in ENV_FORBIDDEN]
    if fixed:
        raise ConfigError(f"{name}: env: {', '.join(map(repr, fixed))} cannot be set here (the benchmark sets it per "
                          "controller, trajectory suite or grid point)")
    check_keys(env.keys(), EnvConfig.field_names(), f"{name}: env")
    EnvConfig.from_kwargs(**env)
    conf["env"] = dict(env)
    for cat in CATEGORIES:
        section = conf[cat]
        if not isinstance(section, Mapping):
            raise ConfigError(f"{name}: {cat} must be a mapping with keys {list(CATEGORY_KEYS[cat])}, got {section!r}")
        check_keys(section.keys(), CATEGORY_KEYS[cat], f"{name}: {cat}")
        for key in CATEGORY_KEYS[cat]:
            if key not in section:
                raise ConfigError(f"{name}: {cat}: missing key {key!r}")
    build_sweeps(conf, name)  # validates the values
    return conf


def build_sweeps(conf: Mapping[str, Any], name: str = "config") -> list[Sweep]:
    """The sweeps of a validated config, category by category."""
    sweeps: list[Sweep] = []

    def add(cat: str, sweep: str, xlabel: str, xscale: float, values: Sequence[float],
            make: Any, nominal_value: float | None) -> None:
        sweeps.append(Sweep(cat, sweep, xlabel, xscale, tuple(values), tuple(make(v) for v in values),
                            tuple(nominal_value is not None and v == nominal_value for v in values)))

    mm = conf["model_mismatch"]
    params = mm["parameters"]
    if not isinstance(params, list) or not params:
        raise ConfigError(f"{name}: model_mismatch.parameters must be a non-empty list of {list(SCALABLE)}, got {params!r}")
    check_keys(params, SCALABLE, f"{name}: model_mismatch.parameters")
    scale = _grid(mm, "scale", f"{name}: model_mismatch", 0.0, 10.0, lo_open=True)
    for p in params:
        nominal_p = getattr(NOMINAL, p)
        add("model_mismatch", p, f"plant {p} / nominal", 1.0, scale,
            lambda s, p=p, n=nominal_p: {"params": {p: s * n}, "model_params": {}}, 1.0)
    add("model_mismatch", "coulomb_friction", "Coulomb friction added (N; nominal 0)", 1.0,
        _grid(mm, "coulomb_friction", f"{name}: model_mismatch", 0.0, 100.0),
        lambda v: {"params": {"coulomb_friction": v}, "model_params": {}}, 0.0)

    mn = conf["measurement_noise"]
    fc = _real(mn["filter_cutoff"], f"{name}: measurement_noise.filter_cutoff", 0.0, 1e6, lo_open=True)
    for key, opt, unit, xscale in (("position", "meas_noise_position", "mm", 1e3),
                                   ("velocity", "meas_noise_velocity", "m/s", 1.0)):
        grid = _grid(mn, key, f"{name}: measurement_noise", 0.0, 1.0)
        add("measurement_noise", key, f"{key} noise std ({unit})", xscale, grid,
            lambda v, opt=opt: {opt: v, "meas_filter_cutoff": 0.0}, 0.0)
        add("measurement_noise", f"{key}_filtered", f"{key} noise std ({unit}), {fc:g} Hz filter", xscale, grid,
            lambda v, opt=opt: {opt: v, "meas_filter_cutoff": fc}, None)

    add("actuator_noise", "force", "actuator force noise std (N)", 1.0,
        _grid(conf["actuator_noise"], "force", f"{name}: actuator_noise", 0.0, 1e4),
        lambda v: {"actuator_noise": v}, 0.0)
    add("actuator_lag", "time_constant", "actuator time constant (ms)", 1e3,
        _grid(conf["actuator_lag"], "time_constant", f"{name}: actuator_lag", 0.0, 1.0),
        lambda v: {"actuator_lag": v}, 0.0)
    for key, opt in (("measurement", "meas_delay"), ("command", "command_delay")):
        add("delay", key, f"{key} delay (ms)", 1e3, _grid(conf["delay"], key, f"{name}: delay", 0.0, 1.0),
            lambda v, opt=opt: {opt: v}, 0.0)

    pu = conf["pushes"]
    count = pu["count"]
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= 100:
        raise ConfigError(f"{name}: pushes.count must be an integer in [1, 100], got {count!r}")
    duration = _real(pu["duration"], f"{name}: pushes.duration", 0.0, 10.0, lo_open=True)
    add("pushes", "force", f"push force (N), {count} x {duration:g} s", 1.0,
        _grid(pu, "force", f"{name}: pushes", 0.0, 1e4),
        lambda v: {"pushes": {"count": count, "force": v, "duration": duration}}, 0.0)
    return sweeps


# --------------------------------------------------------------------------- controllers
@dataclass
class Entry:
    """A controller under test: its env options (baseline included), residual policy and cache identity."""

    name: str
    env: dict[str, Any]
    policy: Policy | None
    ident: str


def _file_digest(*paths: Path) -> str:
    h = hashlib.sha256()
    for p in paths:
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def baseline_entries(names: Sequence[str], env: Mapping[str, Any]) -> list[Entry]:
    entries = []
    for n in names:
        if n not in BASELINES:
            close = difflib.get_close_matches(n, BASELINES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise PDRError(f"unknown controller {n!r}{hint}; choose from {', '.join(BASELINES)} (trained agents: --model)")
        entries.append(Entry(n, {**env, "baseline": n}, None, f"baseline:{n}"))
    return entries


def model_entry(path: str, env: Mapping[str, Any], algo: str | None) -> Entry:
    """A trained agent: its training env options without the suite and perturbation keys."""
    if not Path(path).is_file():
        raise ConfigError(f"--model {path!r}: file not found")
    policy, agent_env = load_agent(path, algo)
    dropped = {k: agent_env.pop(k) for k in list(agent_env) if k in SUITE_KEYS or k in PERTURBATION_KEYS}
    dropped = {k: v for k, v in dropped.items() if v is not None and v != EnvConfig.__dataclass_fields__[k].default}
    p = Path(path)
    if dropped:
        print(f"{PROG}: note: {p}: evaluating at the benchmark's nominal conditions, not the training "
              f"env options {dropped}", file=sys.stderr)
    return Entry(f"{p.parent.name}/{p.stem}", {**agent_env, **env}, policy,
                 f"model:{p.resolve()}:{_file_digest(p, p.parent / 'vecnormalize.pkl')}")


# --------------------------------------------------------------------------- one grid point
def run_point(env_kwargs: Mapping[str, Any], policy: Policy | None, trajectory_seeds: Sequence[int] | None,
              seed: int) -> dict[str, Any]:
    """One episode per trajectory, all in one batched core (:func:`pdr_gym.agents.evaluation.run_episodes`);
    trajectory ``i`` draws its noise and pushes from ``default_rng(seed + i)``. Per-trajectory metrics (SI)."""
    b = run_episodes(env_kwargs, policy, trajectory_seeds, record=False, seed=seed)
    return {"rmse": b.rmse.tolist(), "max_error": b.max_error.tolist(), "steps": b.steps.tolist(),
            "termination": list(b.termination)}


def _display_path(path: str) -> str:
    """``path`` relative to the repository (or the working directory) when it lies inside it."""
    p = Path(path).resolve()
    for root in (configs_dir().parent, Path.cwd()):
        try:
            return str(p.relative_to(root.resolve()))
        except ValueError:
            continue
    return str(path)


# --------------------------------------------------------------------------- the cache
class ResultCache:
    """Append-only JSON-lines file: one record per computed (controller, suite, grid point).

    Unreadable lines (a write cut short by an interrupt) are dropped on load and
    the file is rewritten without them.
    """

    FIELDS = ("key", "rmse", "max_error", "steps", "termination")

    def __init__(self, path: Path, fresh: bool = False) -> None:
        self.path = path
        self.records: dict[str, dict[str, Any]] = {}
        if fresh and path.exists():
            path.unlink()
        if not path.exists():
            return
        text = path.read_text()
        bad = 0
        for line in text.splitlines():
            try:
                rec = json.loads(line)
                if not isinstance(rec, dict) or any(f not in rec for f in self.FIELDS):
                    raise ValueError
            except ValueError:
                bad += 1
                continue
            self.records[rec["key"]] = rec
        if bad or (text and not text.endswith("\n")):
            path.write_text("".join(json.dumps(r) + "\n" for r in self.records.values()))

    def __contains__(self, key: str) -> bool:
        return key in self.records

    def __getitem__(self, key: str) -> dict[str, Any]:
        return self.records[key]

    def put(self, record: dict[str, Any]) -> None:
        self.records[record["key"]] = record
        with self.path.open("a") as fh:
            fh.write(json.dumps(record) + "\n")


def point_key(entry: Entry, suite: str, seeds: Sequence[int] | None, seed: int, overrides: Mapping[str, Any]) -> str:
    """Hash of everything a grid point's result depends on (that the benchmark can see)."""
    blob = json.dumps({"cache": CACHE_VERSION, "pdr_gym": pdr_gym.__version__, "controller": entry.ident,
                       "env": entry.env, "suite": suite, "trajectory_seeds": seeds, "seed": seed,
                       "overrides": overrides}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


# --------------------------------------------------------------------------- metrics and scores
def point_metrics(records: Sequence[Mapping[str, Any]], threshold: float) -> dict[str, Any]:
    """Metrics of a grid point over the trajectories of the given records (SI)."""
    rmse = np.concatenate([np.asarray(r["rmse"], float) for r in records])
    mx = np.concatenate([np.asarray(r["max_error"], float) for r in records])
    term = [t for r in records for t in r["termination"]]
    worst = mx.max(axis=1)
    ok = (worst < threshold) & np.array([not t for t in term])
    return {
        "rmse": float(rmse.mean()),
        "rmse_per_joint": rmse.mean(axis=0).tolist(),
        "max_error": float(worst.max()),
        "max_error_mean": float(worst.mean()),
        "n": int(len(ok)),
        "n_success": int(ok.sum()),
        "success_rate": float(ok.mean()),
        "terminated": dict(Counter(t for t in term if t)),
    }


def score_entry(records: Mapping[tuple[str, str], Mapping[str, Any]], sweeps: Sequence[Sweep],
                suites: Sequence[str], threshold: float) -> dict[str, Any]:
    """Per-grid-point metrics, category scores and the overall score of one controller.

    ``records`` maps ``(suite, point id)`` to a cache record; point ids are
    ``"nominal"`` and ``"<category>/<sweep>/<index>"``.
    """
    groups = {"all": list(suites), **{s: [s] for s in suites}} if len(suites) > 1 else {suites[0]: list(suites)}
    out: dict[str, Any] = {"nominal": {g: point_metrics([records[(s, "nominal")] for s in ss], threshold)
                                       for g, ss in groups.items()},
                           "categories": {}, "scores": {g: {} for g in groups}}
    for cat in CATEGORIES:
        tally = {g: [0, 0] for g in groups}
        cat_out: dict[str, Any] = {}
        for sw in (s for s in sweeps if s.category == cat):
            points = []
            for j, (value, ov, nominal) in enumerate(zip(sw.values, sw.overrides, sw.nominal)):
                pid = f"{cat}/{sw.name}/{j}"
                metrics = {g: point_metrics([records[(s, pid)] for s in ss], threshold) for g, ss in groups.items()}
                for g, m in metrics.items():
                    tally[g][0] += m["n_success"]
                    tally[g][1] += m["n"]
                points.append({"value": value, "nominal": nominal, "overrides": ov, "metrics": metrics})
            cat_out[sw.name] = {"xlabel": sw.xlabel, "points": points}
        out["categories"][cat] = cat_out
        for g, (ok, n) in tally.items():
            out["scores"][g][cat] = ok / n
    for g in groups:
        out["scores"][g]["overall"] = float(np.mean([out["scores"][g][c] for c in CATEGORIES]))
    return out


# --------------------------------------------------------------------------- reports
def leaderboard_table(results: Mapping[str, Mapping[str, Any]], group: str) -> str:
    head = ["controller", *(TITLES[c] for c in CATEGORIES), "overall", "nominal RMSE (mm)", "nominal max (mm)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    order = sorted(results, key=lambda n: (-results[n]["scores"][group]["overall"], n))
    for name in order:
        s = results[name]["scores"][group]
        nom = results[name]["nominal"][group]
        cells = [name, *(f"{s[c]:.3f}" for c in CATEGORIES), f"**{s['overall']:.3f}**",
                 f"{nom['rmse'] * 1e3:.3f}", f"{nom['max_error'] * 1e3:.3f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def suite_description(suites: Mapping[str, Sequence[int] | None]) -> str:
    parts = []
    for s, seeds in suites.items():
        if seeds is None:
            parts.append("the paper trajectory (Table 1)")
        else:
            parts.append(f"{len(seeds)} test random trajectories (seeds {seeds[0]}..{seeds[-1]})")
    return " and ".join(parts)


def write_markdown(path: Path, report: Mapping[str, Any]) -> str:
    results = report["controllers"]
    groups = list(next(iter(results.values()))["scores"])
    main_group = groups[0]
    table = leaderboard_table(results, main_group)
    run = report["run"]
    thr = report["success_threshold"]
    lines = [
        "# pdr-robustness leaderboard", "",
        f"Trajectories: {suite_description(report['suites'])}; noise and pushes seeded (seed {report['seed']}).",
        f"Success of a (grid point, trajectory) pair: no termination AND max |tracking error| < "
        f"{thr * 1e3:g} mm over all joints and plant steps. Category score: fraction of successful pairs "
        "(all sweeps of the category, all trajectories); overall: mean of the six category scores.",
        "Model mismatch varies the plant only (the controller's model stays nominal); Coulomb friction is added "
        "to the nominal 0 N. Nominal: the unperturbed robot.", "",
        table, "",
        f"Run time: {run['wall_time_s']:.1f} s wall ({run['computed']} grid points computed, {run['cached']} "
        f"from the cache); compute time of all {run['computed'] + run['cached']} grid points: "
        f"{run['compute_time_s']:.1f} s. Config: `{report['config']}`.",
    ]
    if len(groups) > 1:
        for g in groups[1:]:
            what = "the paper trajectory" if g == "paper" else "the random trajectories"
            lines += ["", f"## {what} only", "", leaderboard_table(results, g)]
    path.write_text("\n".join(lines) + "\n")
    return table


def plot_category(report: Mapping[str, Any], category: str, path: Path) -> Path:
    """RMSE, max error (with the success threshold) and success rate vs each swept parameter."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = report["controllers"]
    names = list(results)
    sweeps = list(results[names[0]]["categories"][category])
    groups = [g for g in next(iter(results.values()))["scores"] if g != "all"] or ["all"]
    styles = {"random": "-", "paper": "--"}
    thr_mm = report["success_threshold"] * 1e3
    width = max(7.0, 3.6 * len(sweeps) + 1)
    fig, axes = plt.subplots(3, len(sweeps), figsize=(width, 8.5), squeeze=False, sharex="col")
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, sw in enumerate(sweeps):
        xscale = report["xscale"][category][sw]
        for k, name in enumerate(names):
            data = results[name]["categories"][category][sw]
            x = np.array([p["value"] for p in data["points"]]) * xscale
            for g in groups:
                m = [p["metrics"][g] for p in data["points"]]
                style = dict(color=colors[k % len(colors)], ls=styles.get(g, "-"), marker="o", ms=3, lw=1.2,
                             label=f"{name} ({g})")
                axes[0, col].plot(x, [v["rmse"] * 1e3 for v in m], **style)
                axes[1, col].plot(x, [v["max_error"] * 1e3 for v in m], **style)
                axes[2, col].plot(x, [v["success_rate"] for v in m], **style)
        axes[1, col].axhline(thr_mm, color="k", lw=0.8, ls=":", label=f"threshold {thr_mm:g} mm")
        axes[0, col].set_title(sw, fontsize=10)
        axes[2, col].set_xlabel(results[names[0]]["categories"][category][sw]["xlabel"], fontsize=9)
        axes[2, col].set_ylim(-0.05, 1.05)
        for row in range(2):
            axes[row, col].set_yscale("log")
        for row in range(3):
            axes[row, col].grid(alpha=0.3)
    axes[0, 0].set_ylabel("RMSE (mm)")
    axes[1, 0].set_ylabel("max |error| (mm), worst trajectory")
    axes[2, 0].set_ylabel("success rate")
    handles, labels = axes[1, 0].get_legend_handles_labels()
    ncol = max(1, min(len(labels), int(width / 2.4)))
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    fig.suptitle(f"robustness: {TITLES[category]}")
    fig.tight_layout(rect=(0, 0.02 + 0.03 * math.ceil(len(labels) / ncol), 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- command line
class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description=__doc__.split("\n")[0].replace("``", ""), formatter_class=argparse.RawDescriptionHelpFormatter,
                epilog="Metrics, scores and caching: see the module docstring of agents/robustness.py.")
    p.add_argument("--controllers", nargs="*", default=None, metavar="NAME",
                   help=f"baselines to test (default: all of {', '.join(BASELINES)}; none: only --model)")
    p.add_argument("--model", nargs="*", default=[], metavar="ZIP", help="trained agent(s) (.zip) to test too")
    p.add_argument("--algo", default=None, choices=["ppo", "sac", "td3"], help="algorithm of --model if its config.yml is missing")
    p.add_argument("--conf", default=str(DEFAULT_CONF), help="sweep definitions (default: configs/robustness/default.yaml)")
    p.add_argument("--n-trajectories", type=int, default=None, help="test random trajectories (default: the config's, 20)")
    p.add_argument("--trajectory", default="both", choices=["paper", "random", "both"], help="trajectory suite(s)")
    p.add_argument("--threshold", type=float, default=None, help="success threshold on max |error| (m; default: the config's, 0.005)")
    p.add_argument("--seed", type=int, default=None, help="noise / push seed (default: the config's, 1234 as pdr-eval)")
    p.add_argument("-o", "--output-dir", default="results/robustness", help="leaderboard, figures and cache")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--fresh", action="store_true", help="ignore and overwrite the cache of the output dir")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _UsageError as exc:
        parser.print_usage(sys.stderr)
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    try:
        return _run(args)
    except PDRError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; finished grid points are cached in "
              f"{Path(args.output_dir) / CACHE_NAME}: run again to resume", file=sys.stderr)
        return 130


def _run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    conf = load_config(args.conf)
    sweeps = build_sweeps(conf, args.conf)
    threshold = conf["success_threshold"] if args.threshold is None else args.threshold
    _real(threshold, "--threshold", 0.0, 1.0, lo_open=True)
    n_traj = conf["n_trajectories"] if args.n_trajectories is None else args.n_trajectories
    if n_traj < 1:
        raise PDRError(f"--n-trajectories must be >= 1, got {n_traj}")
    seed = conf["seed"] if args.seed is None else args.seed
    if seed < 0:
        raise PDRError(f"--seed must be >= 0, got {seed}")
    names = list(BASELINES) if args.controllers is None else args.controllers
    entries = baseline_entries(names, conf["env"])
    entries += [model_entry(m, conf["env"], args.algo) for m in args.model]
    if not entries:
        raise PDRError("nothing to test: name --controllers and/or --model")
    seen = Counter(e.name for e in entries)
    if any(v > 1 for v in seen.values()):
        raise PDRError(f"controller names must be unique, got {[n for n, v in seen.items() if v > 1]}")
    suites: dict[str, list[int] | None] = {}
    if args.trajectory in ("paper", "both"):
        suites["paper"] = None
    if args.trajectory in ("random", "both"):
        suites["random"] = test_seeds(n_traj)

    # every grid point of every controller, validated before anything runs
    points = [("nominal", None, {})] + [(f"{sw.category}/{sw.name}/{j}", sw, ov)
                                        for sw in sweeps for j, ov in enumerate(sw.overrides)]
    for e in entries:
        for _, _, ov in points:
            EnvConfig.from_kwargs(**{**e.env, **ov})

    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = ResultCache(out / CACHE_NAME, fresh=args.fresh)
    from tqdm.auto import tqdm

    computed = cached = 0
    compute_time = 0.0
    records: dict[str, dict[tuple[str, str], dict[str, Any]]] = {e.name: {} for e in entries}
    with tqdm(total=len(entries) * len(suites) * len(points), unit="point", desc=PROG,
              disable=args.no_progress, file=sys.stderr) as bar:
        for e in entries:
            for suite, seeds in suites.items():
                for pid, sw, ov in points:
                    key = point_key(e, suite, seeds, seed, ov)
                    if key in cache:
                        cached += 1
                    else:
                        bar.set_postfix_str(f"{e.name} {suite} {pid}", refresh=False)
                        t0 = time.perf_counter()
                        res = run_point({**e.env, **ov}, e.policy, seeds, seed)
                        cache.put({"key": key, "controller": e.name, "suite": suite, "point": pid, "overrides": ov,
                                   "seed": seed, "seconds": time.perf_counter() - t0, **res})
                        computed += 1
                    records[e.name][(suite, pid)] = cache[key]
                    compute_time += float(cache[key].get("seconds", 0.0))
                    bar.update(1)
    wall = time.perf_counter() - t_start

    report: dict[str, Any] = {
        "benchmark": PROG,
        "config": _display_path(args.conf),
        "config_data": conf,
        "success_threshold": threshold,
        "seed": seed,
        "suites": suites,
        "xscale": {c: {sw.name: sw.xscale for sw in sweeps if sw.category == c} for c in CATEGORIES},
        "run": {"wall_time_s": wall, "computed": computed, "cached": cached, "compute_time_s": compute_time},
        "controllers": {e.name: {"env": e.env, **score_entry(records[e.name], sweeps, list(suites), threshold)}
                        for e in entries},
    }
    table = write_markdown(out / "leaderboard.md", report)
    with (out / "leaderboard.json").open("w") as fh:
        json.dump(report, fh, indent=1, default=str)
    if not args.no_plots:
        for cat in CATEGORIES:
            plot_category(report, cat, out / f"{cat}.png")
    print(f"robustness on {suite_description(suites)}; success: no termination and max |error| < {threshold * 1e3:g} mm")
    print(table)
    print(f"run time {wall:.1f} s ({computed} grid points computed, {cached} cached); "
          f"wrote {out / 'leaderboard.md'}, {out / 'leaderboard.json'}" + ("" if args.no_plots else " and figures"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
