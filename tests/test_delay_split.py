"""A command delay and a measurement delay of the same length hand every controller the same measurements (servo
starting at rest), so the delay category has a ceiling no controller can pass (``pdr_gym.agents.delay_split``).

Checked against the env itself (two servo loops, one per delay, driven by the same actions: the same observations
sample for sample, the true positions shifted by the delay), the closed form of a rest-to-rest quintic's peak speed,
and the count on trajectories built to pass both sweeps to a known delay.
"""
from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import pdr_gym  # noqa: F401
from pdr_gym.agents.delay_split import category_bound, main, reference_shift
from pdr_gym.errors import ConfigError
from pdr_gym.trajectory import ViaPointTrajectory

GRID = [0.0, 0.004, 0.008, 0.012, 0.016, 0.02, 0.024, 0.028, 0.032, 0.036, 0.04]


def _run(servo_start: str, baseline: str, **delay: float):
    env = gym.make("PDR-Track-v1", baseline=baseline, servo_start=servo_start, obs_measured=True,
                   trajectory="random", n_via_points=2, **delay)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    O, X = [obs], [env.unwrapped.core.d[0].copy()]
    for _ in range(600):
        obs, _, term, trunc, _ = env.step(rng.uniform(-0.3, 0.3, 3))
        O.append(obs)
        X.append(env.unwrapped.core.d[0].copy())
        assert not (term or trunc)
    return np.array(O), np.array(X)


@pytest.mark.parametrize("baseline", ["computed_torque", "fuzzy"])
def test_command_and_measurement_delay_look_the_same_from_a_servo_at_rest(baseline):
    D = 0.012  # s: 12 plant steps, 6 agent steps at v1's 500 Hz
    o_cmd, x_cmd = _run("holding", baseline, command_delay=D)
    o_meas, x_meas = _run("holding", baseline, meas_delay=D)
    np.testing.assert_allclose(o_cmd, o_meas, rtol=0, atol=1e-12)  # what the agent (and the baseline) sees
    # where the robots are: the command-delayed one D behind the measurement-delayed one
    k = 6
    np.testing.assert_allclose(x_cmd[k:], x_meas[:-k], rtol=0, atol=1e-12)
    assert np.max(np.abs(x_cmd - x_meas)) > 1e-3  # m: they are not at the same place


def test_an_unloaded_start_tells_them_apart():
    """v0/v1's servo start: under a command delay the robot falls until the first command arrives."""
    o_cmd, _ = _run("unloaded", "computed_torque", command_delay=0.012)
    o_meas, _ = _run("unloaded", "computed_torque", meas_delay=0.012)
    assert np.max(np.abs(o_cmd[:7, :3] - o_meas[:7, :3])) * 0.3 > 1e-4  # m, within the first 12 ms


def test_reference_shift_is_the_quintics_peak_speed_times_the_delay():
    dq, T = 0.1, 1.0
    traj = ViaPointTrajectory([[0.3, 0.3, 0.3], [0.3 + dq, 0.3, 0.3 - dq / 2]], T)
    vmax = 15.0 / 8.0 * dq / T  # m/s at mid-segment
    for k in (4, 8, 16, 40):
        D = k * 1e-3
        # max over t of the integral of v over [t - D, t], centred on the peak: vmax D + v'' D^3 / 24, v'' = -30 dq / T^3
        expect = vmax * D - 30.0 * dq / T ** 3 * D ** 3 / 24.0
        assert reference_shift(traj, [k], 1e-3)[0] == pytest.approx(expect, rel=1e-5)
    assert reference_shift(traj, [0], 1e-3)[0] == 0.0
    assert reference_shift(traj, [5000], 1e-3)[0] == pytest.approx(dq)  # longer than the trajectory: its whole travel
    with pytest.raises(ConfigError, match="delay_steps must be >= 0"):
        reference_shift(traj, [-1], 1e-3)


def test_the_count():
    slow = ViaPointTrajectory([[0.3, 0.3, 0.3], [0.4, 0.3, 0.3]], 1.0)  # 0.19 m/s: 10 mm at 53 ms
    fast = ViaPointTrajectory([[0.3, 0.3, 0.3], [0.6, 0.3, 0.3]], 0.5)  # 1.125 m/s: 10 mm at 8.9 ms
    out = category_bound([slow], GRID, GRID, 0.005)
    assert out["bound"] == 1.0
    out = category_bound([fast], GRID, GRID, 0.005)
    assert out["both_can_pass"][0] == [True, True, True] + [False] * 8
    assert out["bound"] == pytest.approx((3 * 2 + 8) / 22)
    out = category_bound([slow, fast], GRID, GRID, 0.005)
    assert out["bound"] == pytest.approx((22 + 14) / 44)
    assert out["bound_per_trajectory"] == pytest.approx([1.0, 14 / 22])
    # a delay in one sweep only is one grid point, whatever the shift
    out = category_bound([fast], [0.0, 0.02], [0.0], 0.005)
    assert out["bound"] == pytest.approx(3 / 3)
    with pytest.raises(ConfigError, match="threshold must be"):
        category_bound([fast], GRID, GRID, 0.0)


def test_the_cli_on_the_validation_set(tmp_path, capsys):
    out = tmp_path / "bound.json"
    assert main(["--split", "validation", "--n-trajectories", "2", "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["trajectories"][0] == "paper" and len(data["trajectories"]) == 3
    assert 0.5 < data["bound"] < 1.0
    assert "at most" in capsys.readouterr().out
