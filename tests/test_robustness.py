"""pdr-robustness end to end: reduced suite, physics direction, resume from the cache, bad input.

Every run uses ``configs/robustness/quick.yaml`` (each sweep: its nominal point and one
strong perturbation; random trajectories of 2 via points), so the file takes seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

import pdr_gym.agents.robustness as rb
from pdr_gym.agents.evaluation import run_episodes
from pdr_gym.config import configs_dir
from pdr_gym.envs.core import heldout_seeds

QUICK = configs_dir() / "robustness" / "quick.yaml"
N_TRAJ = 2
FAST = ["--conf", str(QUICK), "--no-progress"]


def n_points(conf_path: Path = QUICK) -> int:
    """Grid points per controller and suite, the nominal point included."""
    return 1 + sum(len(s.values) for s in rb.build_sweeps(rb.load_config(conf_path)))


@pytest.fixture(scope="module")
def suite(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    rc = rb.main(FAST + ["--controllers", "fuzzy", "computed_torque", "--n-trajectories", str(N_TRAJ), "-o", str(out)])
    assert rc == 0
    return out, json.loads((out / "leaderboard.json").read_text())


def points(report, controller, category, sweep):
    return {p["value"]: p for p in report["controllers"][controller]["categories"][category][sweep]["points"]}


# --------------------------------------------------------------------------- reduced suite end to end
def test_files_categories_and_scores(suite):
    out, report = suite
    for f in ["leaderboard.md", "leaderboard.json", "cache.jsonl", *(f"{c}.png" for c in rb.CATEGORIES)]:
        assert (out / f).stat().st_size > 500, f
    md = (out / "leaderboard.md").read_text()
    assert "< 5 mm" in md and "Run time:" in md
    for title in rb.TITLES.values():
        assert title in md
    assert set(report["controllers"]) == {"fuzzy", "computed_torque"}
    assert report["run"]["computed"] == 2 * 2 * n_points() and report["run"]["cached"] == 0
    for name, res in report["controllers"].items():
        assert set(res["categories"]) == set(rb.CATEGORIES)
        for group in ("all", "paper", "random"):
            s = res["scores"][group]
            assert set(s) == {*rb.CATEGORIES, "overall"}
            assert all(0.0 <= v <= 1.0 for v in s.values()), (name, s)
            assert s["overall"] == pytest.approx(np.mean([s[c] for c in rb.CATEGORIES]))
        # a category score is the fraction of successful (grid point, trajectory) pairs
        pts = [p["metrics"]["all"] for sw in res["categories"]["delay"].values() for p in sw["points"]]
        assert all(p["n"] == 1 + N_TRAJ for p in pts)
        assert res["scores"]["all"]["delay"] == sum(p["n_success"] for p in pts) / sum(p["n"] for p in pts)
    # the strong perturbations of the quick grid break something: the score is not trivially 1
    assert report["controllers"]["fuzzy"]["scores"]["all"]["overall"] < 1.0


def test_nominal_grid_points_reproduce_the_plain_evaluation_exactly(suite):
    _, report = suite
    env = report["config_data"]["env"]
    for name, res in report["controllers"].items():
        plain = {"paper": run_episodes({**env, "baseline": name}, record=False),
                 "random": run_episodes({**env, "baseline": name}, trajectory_seeds=heldout_seeds(N_TRAJ), record=False)}
        assert res["nominal"]["paper"]["rmse"] == float(plain["paper"].rmse.mean())
        checked = set()
        for cat, sweeps in res["categories"].items():
            for sw, data in sweeps.items():
                for p in data["points"]:
                    if not p["nominal"]:
                        continue
                    checked.add(cat)
                    for s, b in plain.items():
                        m = p["metrics"][s]
                        assert m["rmse"] == float(b.rmse.mean()), (name, cat, sw, s)
                        assert m["max_error"] == float(b.max_error.max()), (name, cat, sw, s)
        assert checked == set(rb.CATEGORIES)


def test_physics_direction(suite):
    _, report = suite
    for mass in ("m_c", "m_L", "m_MP"):  # computed torque's model stays nominal: a heavier plant tracks worse
        p = points(report, "computed_torque", "model_mismatch", mass)
        for s in ("paper", "random"):
            assert p[1.5]["metrics"][s]["rmse"] > 2 * p[1.0]["metrics"][s]["rmse"], (mass, s)
    for sw in ("measurement", "command"):
        p = points(report, "fuzzy", "delay", sw)
        assert p[0.04]["metrics"]["all"]["rmse"] > 2 * p[0.0]["metrics"]["all"]["rmse"]
        assert p[0.04]["metrics"]["all"]["success_rate"] < p[0.0]["metrics"]["all"]["success_rate"]


def test_success_is_no_termination_and_max_error_under_the_threshold(suite, tmp_path):
    out, report = suite
    recs = {(r["controller"], r["suite"], r["point"]): r
            for r in map(json.loads, (out / "cache.jsonl").read_text().splitlines())}
    failed_by_error_alone = 0
    for name, res in report["controllers"].items():
        for cat, sweeps in res["categories"].items():
            for sw, data in sweeps.items():
                for j, p in enumerate(data["points"]):
                    for s in ("paper", "random"):
                        r = recs[(name, s, f"{cat}/{sw}/{j}")]
                        ok = [max(e) < 0.005 and not t for e, t in zip(r["max_error"], r["termination"])]
                        assert p["metrics"][s]["n_success"] == sum(ok), (name, cat, sw, s)
                        failed_by_error_alone += sum(not o and not t for o, t in zip(ok, r["termination"]))
    assert failed_by_error_alone > 0
    # a looser threshold, scored from the copied cache: nothing recomputed, the scores rise
    (tmp_path / rb.CACHE_NAME).write_bytes((out / rb.CACHE_NAME).read_bytes())
    assert rb.main(FAST + ["--controllers", "fuzzy", "computed_torque", "--n-trajectories", str(N_TRAJ),
                           "--threshold", "0.05", "--no-plots", "-o", str(tmp_path)]) == 0
    loose = json.loads((tmp_path / "leaderboard.json").read_text())
    assert loose["run"]["computed"] == 0 and loose["success_threshold"] == 0.05
    assert "< 50 mm" in (tmp_path / "leaderboard.md").read_text()
    for name in ("fuzzy", "computed_torque"):
        assert loose["controllers"][name]["scores"]["all"]["overall"] > report["controllers"][name]["scores"]["all"]["overall"]


def test_cache_record_matches_run_episodes_under_noise(suite):
    """With noise, the default seed draws what pdr-eval draws: a perturbed point equals run_episodes too."""
    out, report = suite
    recs = [json.loads(line) for line in (out / "cache.jsonl").read_text().splitlines()]
    rec = next(r for r in recs if r["controller"] == "fuzzy" and r["suite"] == "random"
               and r["point"] == "actuator_noise/force/1")
    b = run_episodes({**report["config_data"]["env"], "baseline": "fuzzy", **rec["overrides"]},
                     trajectory_seeds=heldout_seeds(N_TRAJ), record=False)
    np.testing.assert_array_equal(np.array(rec["rmse"]), b.rmse)
    np.testing.assert_array_equal(np.array(rec["max_error"]), b.max_error)


# --------------------------------------------------------------------------- trained agents
def test_a_zero_residual_agent_scores_exactly_as_its_baseline(tmp_path, capsys):
    """--model: loaded with load_agent; training-only options (randomisation, noise) are dropped."""
    from stable_baselines3 import SAC

    from pdr_gym.agents.residual import zero_init_residual
    from pdr_gym.envs.sb3 import PDRTrackSB3VecEnv

    run_dir = tmp_path / "sac" / "PDR-Track-v0_1"
    run_dir.mkdir(parents=True)
    env = PDRTrackSB3VecEnv(num_envs=1, seed=0, trajectory="random", n_via_points=1)
    model = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [8, 8]}, seed=0, device="cpu")
    zero_init_residual(model)
    model.save(run_dir / "best_model.zip")
    (run_dir / "config.yml").write_text(yaml.safe_dump({"algo": "sac", "env_kwargs": {
        "baseline": "pd", "randomize": {"m_MP": 0.3}, "trajectory": "random", "n_via_points": 1, "actuator_noise": 5.0}}))
    out = tmp_path / "out"
    assert rb.main(FAST + ["--controllers", "pd", "--model", str(run_dir / "best_model.zip"), "--trajectory", "paper",
                           "--no-plots", "-o", str(out)]) == 0
    assert "randomize" in capsys.readouterr().err  # says what it dropped
    report = json.loads((out / "leaderboard.json").read_text())
    agent = report["controllers"]["PDR-Track-v0_1/best_model"]
    # the agent observes what the servo measures (a measurement delay delays its view too)
    assert agent["env"] == {"baseline": "pd", "n_via_points": 2, "obs_measured": True}
    assert agent["scores"] == report["controllers"]["pd"]["scores"]
    assert agent["categories"] == report["controllers"]["pd"]["categories"]
    assert "PDR-Track-v0_1/best_model" in (out / "leaderboard.md").read_text()
    # --agent-observes true: its training setting (here the true state)
    entry = rb.model_entry(str(run_dir / "best_model.zip"), {}, None, observes="true")
    assert "obs_measured" not in entry.env
    assert rb.model_entry(str(run_dir / "best_model.zip"), {}, None).env["obs_measured"] is True


# --------------------------------------------------------------------------- resume
@pytest.fixture()
def counted(monkeypatch):
    """Count (and optionally interrupt) the grid points really computed."""
    state = {"calls": 0, "interrupt_after": None}
    real = rb.run_point

    def wrapper(*args, **kwargs):
        if state["interrupt_after"] is not None and state["calls"] >= state["interrupt_after"]:
            raise KeyboardInterrupt
        state["calls"] += 1
        return real(*args, **kwargs)

    monkeypatch.setattr(rb, "run_point", wrapper)
    return state


RESUME = FAST + ["--controllers", "fuzzy", "--trajectory", "paper", "--no-plots"]


def scores(out: Path):
    r = json.loads((out / "leaderboard.json").read_text())
    return r["run"], r["controllers"]["fuzzy"]["scores"], r["controllers"]["fuzzy"]["categories"]


def test_rerun_recomputes_nothing_and_a_partial_cache_is_completed(tmp_path, counted):
    n = n_points()
    assert rb.main(RESUME + ["-o", str(tmp_path)]) == 0
    assert counted["calls"] == n
    run1, s1, c1 = scores(tmp_path)
    assert (run1["computed"], run1["cached"]) == (n, 0)

    assert rb.main(RESUME + ["-o", str(tmp_path)]) == 0
    assert counted["calls"] == n  # nothing recomputed
    run2, s2, c2 = scores(tmp_path)
    assert (run2["computed"], run2["cached"]) == (0, n)
    assert (s2, c2) == (s1, c1)

    # an interrupted write: 10 whole records and half of the 11th
    cache = tmp_path / rb.CACHE_NAME
    lines = cache.read_text().splitlines(keepends=True)
    cache.write_text("".join(lines[:10]) + lines[10][: len(lines[10]) // 2])
    assert rb.main(RESUME + ["-o", str(tmp_path)]) == 0
    assert counted["calls"] == n + (n - 10)
    run3, s3, c3 = scores(tmp_path)
    assert (run3["computed"], run3["cached"]) == (n - 10, 10)
    assert (s3, c3) == (s1, c1)
    assert len(cache.read_text().splitlines()) == n  # the broken line is gone, every line parses
    assert all(json.loads(line) for line in cache.read_text().splitlines())

    # a changed setting is a different result: the noise seed recomputes the points
    assert rb.main(RESUME + ["-o", str(tmp_path), "--seed", "7"]) == 0
    assert counted["calls"] == 2 * n + (n - 10)


def test_ctrl_c_then_resume(tmp_path, counted, capsys):
    n = n_points()
    counted["interrupt_after"] = 7
    assert rb.main(RESUME + ["-o", str(tmp_path)]) == 130
    assert "run again to resume" in capsys.readouterr().err
    assert len((tmp_path / rb.CACHE_NAME).read_text().splitlines()) == 7
    assert not (tmp_path / "leaderboard.json").exists()
    counted["interrupt_after"] = None
    assert rb.main(RESUME + ["-o", str(tmp_path)]) == 0
    assert counted["calls"] == n
    run, _, _ = scores(tmp_path)
    assert (run["computed"], run["cached"]) == (n - 7, 7)


# --------------------------------------------------------------------------- bad input
def conf_with(tmp_path: Path, edit) -> str:
    data = yaml.safe_load(QUICK.read_text())
    edit(data)
    p = tmp_path / "conf.yaml"
    p.write_text(yaml.safe_dump(data))
    return str(p)


@pytest.mark.parametrize("case, word", [
    ("top_key", "bogus_key"),
    ("category_key", "forse"),
    ("env_key", "meas_delay"),
    ("bad_value", "model_mismatch.scale"),
    ("bad_parameter", "m_XY"),
    ("controller", "fuzy"),
    ("model", "nope.zip"),
    ("conf_missing", "missing.yaml"),
    ("threshold", "--threshold"),
])
def test_bad_input_is_a_clear_error(case, word, tmp_path, capsys):
    args = ["--no-progress", "--no-plots", "-o", str(tmp_path / "out"), "--trajectory", "paper",
            "--controllers", "fuzzy"]
    if case == "top_key":
        args += ["--conf", conf_with(tmp_path, lambda d: d.update(bogus_key=1))]
    elif case == "category_key":
        args += ["--conf", conf_with(tmp_path, lambda d: d["pushes"].update(forse=[1.0]))]
    elif case == "env_key":
        args += ["--conf", conf_with(tmp_path, lambda d: d["env"].update(meas_delay=0.01))]
    elif case == "bad_value":
        args += ["--conf", conf_with(tmp_path, lambda d: d["model_mismatch"].update(scale=[1.0, -0.5]))]
    elif case == "bad_parameter":
        args += ["--conf", conf_with(tmp_path, lambda d: d["model_mismatch"].update(parameters=["m_c", "m_XY"]))]
    elif case == "controller":
        args += ["--conf", str(QUICK), "--controllers", "fuzzy", "fuzy"]
    elif case == "model":
        args += ["--conf", str(QUICK), "--model", str(tmp_path / "nope.zip")]
    elif case == "conf_missing":
        args += ["--conf", str(tmp_path / "missing.yaml")]
    elif case == "threshold":
        args += ["--conf", str(QUICK), "--threshold", "-1"]
    assert rb.main(args) == 2
    err = capsys.readouterr().err
    assert "pdr-robustness: error:" in err and word in err, err
    assert not (tmp_path / "out" / "leaderboard.json").exists()


def test_validation_split_runs_the_validation_trajectories_only(tmp_path):
    """--split validation: for choosing between agents; never the test set, never the paper trajectory."""
    from pdr_gym.envs.core import test_seeds, validation_seeds

    out = tmp_path / "val"
    assert rb.main(FAST + ["--controllers", "fuzzy", "--split", "validation", "--n-trajectories", "2", "--no-plots",
                           "-o", str(out)]) == 0
    report = json.loads((out / "leaderboard.json").read_text())
    assert report["suites"] == {"validation": validation_seeds(2)}
    assert not set(validation_seeds(2)) & set(test_seeds(50))


def test_prune_keeps_the_cache_records_of_this_run_only(tmp_path, counted):
    out = tmp_path / "p"
    assert rb.main(RESUME + ["--controllers", "fuzzy", "pd", "-o", str(out)]) == 0
    n_two = len((out / rb.CACHE_NAME).read_text().splitlines())
    assert rb.main(RESUME + ["--controllers", "fuzzy", "-o", str(out)]) == 0  # without --prune: kept
    assert len((out / rb.CACHE_NAME).read_text().splitlines()) == n_two
    calls = counted["calls"]
    assert rb.main(RESUME + ["--controllers", "fuzzy", "--prune", "-o", str(out)]) == 0
    assert counted["calls"] == calls  # all cached
    lines = (out / rb.CACHE_NAME).read_text().splitlines()
    assert len(lines) == n_two // 2 and all(json.loads(x)["controller"] == "fuzzy" for x in lines)


def test_holding_start_grid_is_the_default_grid_with_a_held_servo():
    """configs/robustness/holding_start.yaml: the default grid point for point, only the servo's start differs."""
    default = rb.load_config(configs_dir() / "robustness" / "default.yaml")
    held = rb.load_config(configs_dir() / "robustness" / "holding_start.yaml")
    assert held["env"] == {"servo_start": "holding"} and default["env"] == {}
    assert {k: v for k, v in held.items() if k != "env"} == {k: v for k, v in default.items() if k != "env"}
    assert [(s.name, list(s.values)) for s in rb.build_sweeps(held)] == \
        [(s.name, list(s.values)) for s in rb.build_sweeps(default)]


def test_a_held_start_removes_the_drop_under_command_delay():
    """At 24 ms of command delay computed torque's max error is mostly the start's fall (2.3 mm of free fall before
    the first command arrives): held, the same controller's max error is less than half."""
    kw = {"baseline": "computed_torque", "command_delay": 0.024}
    unloaded = run_episodes(kw, None, None, record=False, seed=0)
    held = run_episodes(dict(kw, servo_start="holding"), None, None, record=False, seed=0)
    assert np.max(held.max_error) < 0.5 * np.max(unloaded.max_error)
    assert np.max(unloaded.max_error) > 2.3e-3


def test_the_report_carries_the_delay_ceiling_and_the_baselines_stay_under_it(suite):
    """The delay category's ceiling (``pdr_gym.agents.delay_split``) over the suites' trajectories is in the JSON
    and under the markdown table, and the controllers' delay scores stay at or below it."""
    from pdr_gym.agents.delay_split import category_bound, trajectories

    out, report = suite
    conf = rb.load_config(QUICK)
    _, trajs = trajectories("test", N_TRAJ)
    expect = category_bound(trajs, conf["delay"]["measurement"], conf["delay"]["command"],
                            conf["success_threshold"])["bound"]
    assert report["delay_ceiling"] == pytest.approx(expect, rel=1e-12)
    assert 0.0 < report["delay_ceiling"] <= 1.0
    assert f"scores at most {expect:.3f}" in (out / "leaderboard.md").read_text()
    for res in report["controllers"].values():
        assert res["scores"]["all"]["delay"] <= report["delay_ceiling"] + 1e-12
