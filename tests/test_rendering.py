"""Tests of pdr_gym.envs.rendering: off-screen frames and the headless-safe human window."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

from pdr_gym import RobotParams, forward_kinematics
from pdr_gym.envs.rendering import HumanWindow, RobotRenderer, display_available

PARAMS = RobotParams()
D_A = np.array([-0.30, -0.25, -0.35])
D_B = np.array([-0.10, -0.45, -0.30])


def _hex(c: str) -> np.ndarray:
    return np.array([int(c[i : i + 2], 16) for i in (1, 3, 5)])


def _count_near(frame: np.ndarray, colour: str, tol: int = 40) -> int:
    """Pixels whose L1 distance to ``colour`` is below ``tol``."""
    return int(np.sum(np.abs(frame.astype(int) - _hex(colour)).sum(-1) < tol))


def _circle(P: np.ndarray, radius: float = 0.08, n: int = 200) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * np.pi, n)
    return np.stack([P[0] + radius * np.cos(t), P[1] + radius * np.sin(t), np.full(n, P[2])], -1)


@pytest.fixture(scope="module")
def renderer():
    r = RobotRenderer(PARAMS, legend=False)
    yield r
    r.close()


def test_frame_dtype_and_default_size(renderer):
    P = forward_kinematics(D_A, PARAMS)
    f = renderer.render(D_A, P)
    assert isinstance(f, np.ndarray)
    assert f.dtype == np.uint8
    assert f.shape == (480, 480, 3)


@pytest.mark.parametrize("width,height", [(321, 257), (200, 360), (640, 480)])
def test_requested_size(width, height):
    with RobotRenderer(PARAMS, width=width, height=height) as r:
        f = r.render(D_A, forward_kinematics(D_A, PARAMS))
        assert r.figure.canvas.get_width_height() == (width, height), "frame was cropped or padded"
    assert f.shape == (height, width, 3)
    assert f.dtype == np.uint8


def test_different_poses_give_different_frames(renderer):
    fa = renderer.render(D_A, forward_kinematics(D_A, PARAMS))
    fb = renderer.render(D_B, forward_kinematics(D_B, PARAMS))
    changed = np.any(fa != fb, axis=-1).mean()
    assert changed > 0.005, f"only {changed:.4%} of pixels changed between two poses"


def test_same_pose_is_deterministic(renderer):
    P = forward_kinematics(D_A, PARAMS)
    f1 = renderer.render(D_A, P)
    renderer.render(D_B, forward_kinematics(D_B, PARAMS))
    f2 = renderer.render(D_A, P)
    np.testing.assert_array_equal(f1, f2)


def test_frame_is_not_blank(renderer):
    f = renderer.render(D_A, forward_kinematics(D_A, PARAMS))
    distinct = len(np.unique(f.reshape(-1, 3), axis=0))
    assert distinct > 100, f"only {distinct} distinct colours"
    nonwhite = np.mean(f.min(axis=-1) < 200)
    assert 0.01 < nonwhite < 0.5, f"non-white fraction {nonwhite:.3f} implausible"
    # the robot's parts are drawn in their colours
    assert _count_near(f, "#e07b00") > 30, "carriages (orange) missing"
    assert _count_near(f, "#1f4e9c") > 200, "links (blue) missing"
    assert _count_near(f, "#2ca02c") > 10, "platform (green) missing"
    assert _count_near(f, "#3c3c3c") > 500, "rails (dark grey) missing"


def test_reference_target_trail_and_text_change_pixels(renderer):
    P = forward_kinematics(D_A, PARAMS)
    ref = _circle(P)
    plain = renderer.render(D_A, P)
    assert _count_near(plain, "#8e44ad") == 0
    with_ref = renderer.render(D_A, P, reference_path=ref)
    assert np.any(with_ref != plain, axis=-1).sum() > 100
    assert _count_near(with_ref, "#8e44ad") > 20, "reference path (purple) missing"

    with_target = renderer.render(D_A, P, target=P + np.array([0.05, 0.0, 0.0]))
    assert _count_near(with_target, "#d62728") > 20, "target (red) missing"

    with_trail = renderer.render(D_A, P, trail=ref[:80] + 0.01)
    assert _count_near(with_trail, "#17becf") > 20, "trail (cyan) missing"

    with_text = renderer.render(D_A, P, text="t = 1.00 s\n|e| = 3.2 mm")
    corner = (slice(0, 60), slice(0, 160))
    assert np.any(with_text[corner] != plain[corner])

    # the overlays are removed again when no longer given
    np.testing.assert_array_equal(renderer.render(D_A, P), plain)


def test_home_pose(renderer):
    d = np.zeros(3)
    P = forward_kinematics(d, PARAMS)
    f = renderer.render(d, P)
    assert f.shape == (480, 480, 3) and f.dtype == np.uint8
    assert _count_near(f, "#e07b00") > 30
    # P omitted: computed by forward kinematics
    np.testing.assert_array_equal(renderer.render(d), f)


def test_travel_limits_and_lowest_pose_render():
    p = PARAMS
    with RobotRenderer(p) as r:
        (x0, x1), (y0, y1), (z0, z1) = r.limits
        for d in (np.full(3, p.d_min), np.full(3, p.d_max)):
            P = forward_kinematics(d, p)
            assert z0 < P[2] < z1
            assert r.render(d, P).shape == (480, 480, 3)
        assert z0 <= p.l + p.d_min - p.L and z1 >= p.l + p.d_max
        assert x0 == pytest.approx(-1.2 * p.R) and y1 == pytest.approx(1.2 * p.R)
        lims = (r._ax.get_xlim(), r._ax.get_ylim(), r._ax.get_zlim())
        r.render(D_B, forward_kinematics(D_B, p), trail=np.array([[5.0, 5.0, 5.0], [-5.0, -5.0, -5.0]]))
        assert (r._ax.get_xlim(), r._ax.get_ylim(), r._ax.get_zlim()) == lims, "axes limits moved"


def test_geometry_parallelogram_links_have_length_L(renderer):
    P = forward_kinematics(D_B, PARAMS)
    g = renderer.geometry(D_B, P)
    lengths = np.linalg.norm(g["links"][:, 1] - g["links"][:, 0], axis=-1)
    np.testing.assert_allclose(lengths, PARAMS.L, rtol=1e-9)
    # the two links of each leg are parallel and renderer.link_width apart
    for i in range(3):
        a, b = g["links"][2 * i], g["links"][2 * i + 1]
        np.testing.assert_allclose(a[1] - a[0], b[1] - b[0], atol=1e-12)
        assert np.linalg.norm(a[0] - b[0]) == pytest.approx(renderer.link_width)
    np.testing.assert_allclose(g["carriages"][:, 2], PARAMS.l + D_B)
    np.testing.assert_allclose(np.linalg.norm(g["platform"] - P, axis=-1), PARAMS.r)


def test_non_finite_state_does_not_crash(renderer):
    f = renderer.render(np.full(3, np.nan), np.full(3, np.nan), trail=np.full((4, 3), np.nan), target=np.full(3, np.inf))
    assert f.shape == (480, 480, 3)


def test_bad_shapes_raise(renderer):
    with pytest.raises(ValueError, match="d must have shape"):
        renderer.render(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="reference_path"):
        renderer.render(np.zeros(3), reference_path=np.zeros((4, 2)))
    with pytest.raises(ValueError):
        RobotRenderer(PARAMS, width=0, height=480)


def test_render_after_close_raises():
    r = RobotRenderer(PARAMS, width=64, height=64)
    r.close()
    r.close()  # idempotent
    with pytest.raises(RuntimeError):
        r.render(np.zeros(3))


def test_headless_with_mplbackend_unset():
    """In a fresh interpreter with no MPLBACKEND and no display, rendering works and pyplot is never imported."""
    code = textwrap.dedent(
        """
        import sys, numpy as np
        from pdr_gym.envs.rendering import RobotRenderer
        r = RobotRenderer(width=160, height=120)
        f = r.render(np.zeros(3))
        r.close()
        assert f.shape == (120, 160, 3) and f.dtype == np.uint8, f.shape
        assert "matplotlib.pyplot" not in sys.modules, "pyplot was imported"
        print("OK")
        """
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "DISPLAY", "WAYLAND_DISPLAY")}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120, cwd=root)
    assert res.returncode == 0, res.stderr
    assert "OK" in res.stdout


def test_display_available():
    assert not display_available("linux", {})
    assert not display_available("linux", {"DISPLAY": ""})
    assert display_available("linux", {"DISPLAY": ":0"})
    assert display_available("linux", {"WAYLAND_DISPLAY": "wayland-0"})
    assert display_available("darwin", {})
    assert display_available("win32", {})


def test_human_window_without_display_warns_once(monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    frame = np.zeros((48, 64, 3), dtype=np.uint8)
    win = HumanWindow()
    assert win.backend is None
    with pytest.warns(RuntimeWarning, match="no display"):
        win.show(frame)
    assert win.backend == "none" and not win.enabled
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        win.show(frame)  # no second warning, no error
        win.close()
        win.close()
