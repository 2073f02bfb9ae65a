"""RobotParams: the paper's defaults, the Table 1 fit, YAML round trip and validation."""

import numpy as np
import pytest
from scipy.optimize import least_squares

from pdr_gym import ConfigError, RobotParams, inverse_kinematics
from pdr_gym.config import configs_dir
from pdr_gym.paper_data import (
    TABLE1_INCONSISTENT_ENTRY,
    TABLE1_JOINT_CM,
    TABLE1_TASK_CM,
    table1_task_points,
)
from pdr_gym.units import m_to_cm


def test_defaults_are_paper_robot():
    p = RobotParams()
    assert p.m_c == 0.5 and p.m_L == 0.1 and p.m_MP == 0.3
    assert p.viscous_friction == 20.0 and p.coulomb_friction == 0.0 and p.force_limit == 100.0
    assert p.platform_mass == pytest.approx(0.6)
    assert p.carriage_mass == pytest.approx(0.6)


def test_table1_reproduced_to_rounding_except_the_inconsistent_entry():
    d_cm = m_to_cm(inverse_kinematics(table1_task_points(), RobotParams()))
    err = np.abs(d_cm - TABLE1_JOINT_CM)
    i, j = TABLE1_INCONSISTENT_ENTRY
    assert (i, j) == (4, 0), "point 4, d1 is the entry that no geometry fits"
    mask = np.ones_like(err, bool)
    mask[i, j] = False
    # every other entry agrees to the table's rounding (0.01 cm)
    assert err[mask].max() < 0.01, err
    # the inconsistent one is far off: printed -18.39 cm, the model gives -18.85 cm
    assert TABLE1_JOINT_CM[i, j] == -18.39
    assert d_cm[i, j] == pytest.approx(-18.85, abs=0.01)
    # and the table's own symmetry agrees with the model: d1(8) - d1(6) is the same x-shift
    assert d_cm[i, j] == pytest.approx(TABLE1_JOINT_CM[8, 0] - TABLE1_JOINT_CM[6, 0], abs=0.01)


def _fit(mask):
    beta = np.arange(3) * 2 * np.pi / 3
    P, D = TABLE1_TASK_CM, TABLE1_JOINT_CM

    def ik(x):
        rho, L, l = x
        s = L**2 - (P[:, :1] - rho * np.cos(beta)) ** 2 - (P[:, 1:2] - rho * np.sin(beta)) ** 2
        return P[:, 2:3] - l + np.sqrt(np.maximum(s, 0))

    r = least_squares(lambda x: (ik(x) - D)[mask], [14.0, 30.0, -10.0], xtol=1e-14, ftol=1e-14)
    return r.x, np.abs(ik(r.x) - D)


def test_default_geometry_is_the_least_squares_fit():
    mask = np.ones((11, 3), bool)
    mask[TABLE1_INCONSISTENT_ENTRY] = False
    x, _ = _fit(mask)
    p = RobotParams()
    np.testing.assert_allclose(x / 100, [p.rho, p.L, p.l], atol=1e-8)


def test_inconsistent_entry_is_the_one_that_breaks_the_fit():
    full, err_full = _fit(np.ones((11, 3), bool))
    assert err_full.max() > 0.1  # with it, no fit reaches rounding
    # excluding any other single entry leaves a bad fit; excluding point 4 d1 gives a good one
    worst_good = []
    for i in range(11):
        for j in range(3):
            m = np.ones((11, 3), bool)
            m[i, j] = False
            _, e = _fit(m)
            worst_good.append((e[m].max(), (i, j)))
    worst_good.sort()
    assert worst_good[0][1] == TABLE1_INCONSISTENT_ENTRY
    assert worst_good[0][0] < 0.01 < worst_good[1][0]


def test_yaml_matches_defaults_and_round_trips(tmp_path):
    p = RobotParams.from_yaml(configs_dir() / "robot" / "paper.yaml")
    assert p == RobotParams()
    import yaml

    f = tmp_path / "r.yaml"
    f.write_text(yaml.safe_dump(RobotParams(m_c=0.7).to_dict()))
    assert RobotParams.from_yaml(f).m_c == 0.7


@pytest.mark.parametrize(
    "kw, word",
    [
        ({"m_c": -1.0}, "m_c"),
        ({"m_L": -0.1}, "m_L"),
        ({"m_MP": float("nan")}, "m_MP"),
        ({"L": 0.1}, "reachable workspace"),
        ({"R": 0.03, "r": 0.04}, "R - r"),
        ({"L": -1.0}, "L"),
        ({"force_limit": 0.0}, "force_limit"),
        ({"d_min": 0.1}, "d_min"),
        ({"viscous_friction": -2.0}, "viscous_friction"),
        ({"g": "9.81"}, "g"),
    ],
)
def test_bad_values_raise_naming_the_parameter(kw, word):
    with pytest.raises(ConfigError, match=word.replace("(", r"\(")):
        RobotParams(**kw)


def test_unknown_yaml_key_names_the_key(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("m_c: 0.5\nmass_platform: 0.3\n")
    with pytest.raises(ConfigError, match="mass_platform"):
        RobotParams.from_yaml(f)
    with pytest.raises(ConfigError, match="did you mean 'm_MP'"):
        RobotParams.from_dict({"m_mp": 0.3})


def test_missing_and_malformed_yaml(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        RobotParams.from_yaml(tmp_path / "nope.yaml")
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        RobotParams.from_yaml(f)


def test_replace_validates():
    p = RobotParams().replace(m_MP=1.0)
    assert p.m_MP == 1.0
    with pytest.raises(ConfigError):
        RobotParams().replace(m_MP=-1.0)
    with pytest.raises(ConfigError, match="unknown"):
        RobotParams().replace(mass=1.0)
