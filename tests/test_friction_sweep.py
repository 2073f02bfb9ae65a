"""benchmarks/friction_sweep.py: the fuzzy baseline's stability comes from the plant's viscous friction."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "friction_sweep.py"


@pytest.fixture(scope="module")
def fs():
    spec = importlib.util.spec_from_file_location("friction_sweep", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def rows(fs):
    return {r["viscous_friction"]: r for r in fs.sweep([0.0, 2.0, 5.0, 20.0])}


def test_no_friction_no_damping(rows) -> None:
    """b = 0: the controller has no damping term; the loop oscillates up and leaves the travel."""
    r = rows[0.0]
    assert r["termination"] != "" or min(r["max_error"]) > 0.05
    assert min(r["rmse"]) > 0.02 and min(r["max_error"]) > 0.1  # tens of mm, not ~1 mm
    assert r["steps"] < r["max_steps"]


def test_little_friction_is_poorly_damped(rows) -> None:
    r = rows[2.0]
    assert r["termination"] == ""
    assert np.all(np.array(r["rmse"]) > 3e-3) and np.all(np.array(r["max_error"]) > 1e-2)


@pytest.mark.parametrize("b", [5.0, 20.0])
def test_enough_friction_tracks_to_a_millimetre(rows, b: float) -> None:
    r = rows[b]
    assert r["termination"] == "" and r["steps"] == r["max_steps"] == 1000
    rmse = np.array(r["rmse"])
    assert np.all(rmse > 0.8e-3) and np.all(rmse < 1.5e-3)
    assert np.all(np.array(r["max_error"]) < 3e-3)


def test_default_friction_row_is_the_pinned_baseline(rows, fuzzy_paper_max, fuzzy_paper_rmse) -> None:
    np.testing.assert_allclose(rows[20.0]["rmse"], fuzzy_paper_rmse, rtol=5e-3)
    np.testing.assert_allclose(rows[20.0]["max_error"], fuzzy_paper_max, rtol=5e-3)


def test_script_writes_json_png_and_table(fs, tmp_path, capsys) -> None:
    js, png = tmp_path / "s.json", tmp_path / "s.png"
    assert fs.main(["--b", "0", "20", "--json", str(js), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "| b (N s/m) | RMSE d1 (mm)" in out and "| 20 | 1.030 | 1.048 | 1.340 |" in out
    data = json.loads(js.read_text())
    assert [r["viscous_friction"] for r in data["rows"]] == [0.0, 20.0]
    assert data["output_samples"] is None and data["rows"][0]["termination"]
    assert png.stat().st_size > 10_000


def test_committed_figure_data_is_current(rows) -> None:
    """docs/figures/friction_sweep.json (README's table) agrees with a fresh run."""
    data = json.loads((SCRIPT.parent.parent / "docs" / "figures" / "friction_sweep.json").read_text())
    committed = {r["viscous_friction"]: r for r in data["rows"]}
    for b in (5.0, 20.0):
        np.testing.assert_allclose(committed[b]["rmse"], rows[b]["rmse"], rtol=1e-6)
