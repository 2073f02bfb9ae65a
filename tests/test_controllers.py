"""Controllers: configs, closed-loop tracking of the paper trajectory, the pinned fuzzy baseline."""

import numpy as np
import pytest

from pdr_gym import ConfigError, RobotParams
from pdr_gym.config import configs_dir
from pdr_gym.controllers import (
    ComputedTorqueController,
    Controller,
    FuzzyController,
    PDController,
    make_controller,
)
from pdr_gym.dynamics import gravity_force
from pdr_gym.envs.core import TrackingCore
from pdr_gym.envs.config import EnvConfig

#: Fuzzy baseline on the paper trajectory (default plant, 1 kHz RK4, 1 s segments):
#: per-joint RMSE in m, measured with `pdr-eval` / `paper_metrics("fuzzy")` below.


def paper_metrics(baseline, **kw):
    """Per-joint RMSE and max |error| (m) of a baseline on the paper trajectory, at the plant rate."""
    core = TrackingCore(1, EnvConfig(baseline=baseline, **kw))
    core.reset_envs([0], [np.random.default_rng(0)], None)
    sq = np.zeros(3)
    mx = np.zeros(3)
    n = 0
    stepping = np.ones(1, bool)
    while True:
        _, term, trunc = core.step(np.zeros((1, 3)), stepping)
        sq += core.sq_err[0]
        n += core.cfg.n_sub
        mx = np.maximum(mx, core.max_err[0])
        assert not term[0]
        if trunc[0]:
            break
    return np.sqrt(sq / n), mx


def test_fuzzy_baseline_rmse_is_pinned(fuzzy_paper_max, fuzzy_paper_rmse):
    """Changes to the plant or the controller must not shift the baseline unnoticed (0.5 %)."""
    rmse, mx = paper_metrics("fuzzy")
    np.testing.assert_allclose(rmse, fuzzy_paper_rmse, rtol=5e-3)
    np.testing.assert_allclose(mx, fuzzy_paper_max, rtol=5e-3)
    assert np.all(rmse < 1.5e-3)  # "tracks the paper's trajectory to about a millimetre"


def test_classical_baselines_track_the_paper_trajectory(fuzzy_paper_rmse):
    rmse_pd, _ = paper_metrics("pd")
    rmse_ct, _ = paper_metrics("computed_torque")
    assert np.all(rmse_pd < 3e-3)
    assert np.all(rmse_ct < 5e-5)  # exact model: the error dynamics are e'' + kd e' + kp e = 0
    assert np.all(rmse_ct < 0.1 * fuzzy_paper_rmse)


def test_computed_torque_with_wrong_model_is_worse():
    good, _ = paper_metrics("computed_torque")
    bad_model = RobotParams(m_MP=0.6, viscous_friction=10.0)
    bad, _ = paper_metrics("computed_torque", model_params=bad_model)
    assert np.all(bad > 2 * good)
    # and the same mismatch seen from the plant side: heavier platform, nominal model
    bad_plant, _ = paper_metrics("computed_torque", params=RobotParams(m_MP=0.0), model_params=RobotParams())
    assert np.all(bad_plant > 2 * good)


def test_pd_holds_the_home_pose_with_gravity_compensation():
    pd = PDController()
    z = np.zeros(3)
    np.testing.assert_allclose(pd(z, z, z, z, z), gravity_force(z), rtol=1e-12)
    np.testing.assert_allclose(PDController(gravity_compensation=False)(z, z, z, z, z), 0)


@pytest.mark.parametrize("name, cls", [("fuzzy", FuzzyController), ("pd", PDController),
                                       ("computed_torque", ComputedTorqueController)])
def test_yaml_configs_equal_defaults(name, cls):
    c = cls.from_yaml(configs_dir() / "controllers" / f"{name}.yaml")
    d = cls()
    for attr in ("kp", "kd", "input_params", "output_params", "output_gain"):
        if hasattr(d, attr):
            np.testing.assert_array_equal(getattr(c, attr), getattr(d, attr))


def test_batched_interface_shapes():
    rng = np.random.default_rng(0)
    d = rng.normal(0, 0.01, (4, 5, 3)) - 0.2
    for c in (FuzzyController(), PDController(), ComputedTorqueController()):
        assert isinstance(c, Controller)
        q = c(d, 0 * d, d + 0.001, 0 * d, 0 * d)
        assert q.shape == (4, 5, 3) and np.all(np.isfinite(q))


def test_bad_controller_config():
    with pytest.raises(ConfigError, match="kp"):
        PDController(kp=-1.0)
    with pytest.raises(ConfigError, match="unknown"):
        PDController.from_dict({"kp": 1.0, "ki": 2.0})
    with pytest.raises(ConfigError, match="unknown controller"):
        make_controller("lqr")
