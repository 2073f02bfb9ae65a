"""The leaderboard of ``pdr-robustness``: ``leaderboard.md``, its tables, ranked by the overall score."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pdr_gym.agents.robustness_grid import CATEGORIES, TITLES

__all__ = ["leaderboard_table", "graded_table", "ceiling_note", "suite_description", "write_markdown"]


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


def graded_table(results: Mapping[str, Mapping[str, Any]], group: str) -> str:
    """Graded scores: per category the geometric-mean RMSE / max |error| over the swept range (mm), lower is better."""
    head = ["controller", *(TITLES[c] for c in CATEGORIES), "overall"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    have = [n for n in results if "graded" in results[n]]
    order = sorted(have, key=lambda n: (results[n]["graded"][group]["overall"]["rmse"], n))
    for name in order:
        g = results[name]["graded"][group]
        cells = [name, *(f"{g[c]['rmse'] * 1e3:.3g} / {g[c]['max_error'] * 1e3:.3g}" for c in CATEGORIES),
                 f"**{g['overall']['rmse'] * 1e3:.3g}** / {g['overall']['max_error'] * 1e3:.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def suite_description(suites: Mapping[str, Sequence[int] | None]) -> str:
    parts = []
    for s, seeds in suites.items():
        if seeds is None:
            parts.append("the paper trajectory (Table 1)")
        else:
            parts.append(f"{len(seeds)} {s if s == 'validation' else 'test'} random trajectories (seeds {seeds[0]}..{seeds[-1]})")
    return " and ".join(parts)


def ceiling_note(ceiling: float | None) -> str:
    """The line under the table on the delay category's ceiling (:mod:`pdr_gym.agents.delay_split`)."""
    if ceiling is None:
        return ""
    return (f"Delay: a controller not told whether a delay is in its commands or in its measurements scores at most "
            f"{ceiling:.3f} on these trajectories (from a servo at rest the two look the same to it; "
            "`python -m pdr_gym.agents.delay_split`).")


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
        *([ceiling_note(report["delay_ceiling"]), ""] if report.get("delay_ceiling") is not None else []),
        "### Graded scores", "",
        "Per category: the area under log RMSE (and log max |error|) against the perturbation magnitude, normalised "
        "to [0, 1], as the geometric-mean RMSE / max |error| over the swept range in mm (geometric mean over the "
        "category's sweeps; overall: over the six categories). A terminated episode counts as 100 mm. Lower is "
        "better; unlike the success rate it moves between grid points.", "",
        graded_table(results, main_group), "",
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
