"""Rendering of the prismatic Delta (3-PSS, linear delta) robot, SI units, ``z`` up.

:class:`RobotRenderer` draws a 3D view with matplotlib on an off-screen Agg canvas
(``matplotlib.figure.Figure`` + ``FigureCanvasAgg``; ``matplotlib.pyplot`` is never
imported), so it works headless whatever ``MPLBACKEND`` says. It returns RGB
``uint8`` frames for ``render_mode="rgb_array"``. :func:`render_robot` draws
robot ``i`` of a :class:`~pdr_gym.envs.core.TrackingCore` (what every env's
``render`` shows).

:class:`HumanWindow` shows such frames in a window for ``render_mode="human"``:
with pygame when it is installed, else with an interactive matplotlib backend.
Without a display (Linux with neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``) or when
no window can be opened, it warns once and then does nothing.

Drawn geometry (see :mod:`pdr_gym.kinematics`): column ``i`` stands at angle
``beta_i`` and radius ``R``; carriage ``i``'s joint point is
``C_i = (R cos beta_i, R sin beta_i, l + d_i)``; the platform joint is
``B_i = P + r (cos beta_i, sin beta_i, 0)``. Leg ``i`` is a parallelogram of two
links from ``C_i +- (w/2) t_i`` to ``B_i +- (w/2) t_i`` with
``t_i = (-sin beta_i, cos beta_i, 0)``; since ``B_i - C_i = P - S_i`` every link
has length ``L``.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from mpl_toolkits.mplot3d import Axes3D  # registers the "3d" projection (and is its axes' type)
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

from pdr_gym.kinematics import BETA, forward_kinematics
from pdr_gym.params import RobotParams

if TYPE_CHECKING:
    from pdr_gym.envs.core import TrackingCore

__all__ = ["RobotRenderer", "render_robot", "HumanWindow", "display_available"]

_COS = np.cos(BETA)
_SIN = np.sin(BETA)
#: Unit radial directions ``(cos beta_i, sin beta_i, 0)``, shape (3, 3).
_RADIAL = np.stack([_COS, _SIN, np.zeros(3)], axis=-1)
#: Unit tangents ``t_i = (-sin beta_i, cos beta_i, 0)``, shape (3, 3).
_TANGENT = np.stack([-_SIN, _COS, np.zeros(3)], axis=-1)

# Colours (light background, distinct hues).
_C_BG = "#f7f7f4"
_C_PANE = (0.93, 0.93, 0.91, 1.0)
_C_FRAME = "#4a5a6a"
_C_BASE = "#9fb3c8"
_C_RAIL = "#3c3c3c"
_C_CARRIAGE = "#e07b00"
_C_LINK = "#1f4e9c"
_C_PLATFORM = "#2ca02c"
_C_REF = "#8e44ad"
_C_TARGET = "#d62728"
_C_TRAIL = "#17becf"


def _vec3(x: ArrayLike | None, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got shape {a.shape}")
    return a


def _path(x: ArrayLike | None, name: str) -> NDArray[np.float64] | None:
    """``None`` or an (N, 3) float array; an empty path is returned as ``None``."""
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1 and a.shape == (3,):
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (N, 3), got shape {a.shape}")
    return a if len(a) else None


class RobotRenderer:
    """Off-screen 3D renderer of the linear delta robot; :meth:`render` returns RGB frames.

    The artists are built once here and only their data change in :meth:`render`.
    The axes limits are fixed from ``params`` (the whole reachable column height
    plus the lowest platform position) so consecutive frames do not jump, and the
    data aspect ratio is equal.

    Args:
        params: robot parameters (default: the paper's robot).
        width: frame width in pixels.
        height: frame height in pixels.
        link_width: parallelogram width ``w`` (m): the two links of a leg are drawn
            ``w/2`` either side of the leg's centre line.
        elev: camera elevation (deg).
        azim: camera azimuth (deg).
        dpi: figure resolution; only changes font and line sizes relative to the frame.
        legend: draw a small legend (reference, trail, target) in the lower-left corner.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        width: int = 480,
        height: int = 480,
        *,
        link_width: float = 0.03,
        elev: float = 20.0,
        azim: float = 45.0,
        dpi: int = 100,
        legend: bool = True,
    ) -> None:
        self.params = params if params is not None else RobotParams()
        width, height = int(width), int(height)
        if width < 16 or height < 16:
            raise ValueError(f"width and height must be >= 16 pixels, got {width}x{height}")
        self.width, self.height = width, height
        self.link_width = float(link_width)
        p = self.params

        self._fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, facecolor=_C_BG)
        self._canvas = FigureCanvasAgg(self._fig)
        ax: Axes3D = self._fig.add_axes((0.0, 0.0, 1.0, 1.0), projection="3d")  # matplotlib's stubs say Axes
        self._ax = ax

        # ---- fixed workspace box
        z_top = p.l + p.d_max  # highest carriage joint
        z_bot_rail = p.l + p.d_min
        z_low = p.l + p.d_min - p.L  # lowest platform position
        zmargin = 0.05 * (z_top - z_low) + 0.02
        self._base_z = z_top + 0.5 * zmargin
        xy = 1.2 * p.R
        self._limits = ((-xy, xy), (-xy, xy), (z_low - zmargin, z_top + zmargin))
        ax.set_xlim(*self._limits[0])
        ax.set_ylim(*self._limits[1])
        ax.set_zlim(*self._limits[2])
        spans = [hi - lo for lo, hi in self._limits]
        ax.set_box_aspect(spans, zoom=1.0 if height >= width else 0.95)
        ax.view_init(elev=elev, azim=azim)
        ax.set_proj_type("persp", focal_length=0.6)
        ax.set_facecolor(_C_BG)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_pane_color(_C_PANE)
            axis.set_ticklabels([])
            axis._axinfo["grid"].update(color=(0.82, 0.82, 0.8, 1.0), linewidth=0.5)
            axis._axinfo["tick"].update(inward_factor=0.0, outward_factor=0.0)
            axis.line.set_color((0.7, 0.7, 0.68, 1.0))
        ax.xaxis.set_major_locator(_fixed_ticks(*self._limits[0], 0.1))
        ax.yaxis.set_major_locator(_fixed_ticks(*self._limits[1], 0.1))
        ax.zaxis.set_major_locator(_fixed_ticks(*self._limits[2], 0.1))
        ax.set_navigate(False)

        # ---- static: columns, base triangle at the top, frame at the rail bottoms
        col = p.R * _RADIAL  # (3, 3), z = 0
        top = col + np.array([0.0, 0.0, self._base_z])
        bot = col + np.array([0.0, 0.0, z_bot_rail])
        self._base = Poly3DCollection(
            [top], facecolors=[_C_BASE], edgecolors=[_C_FRAME], linewidths=2.0, alpha=0.55
        )
        ax.add_collection3d(self._base)
        ring = np.vstack([bot, bot[:1]])
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=_C_FRAME, lw=1.2, alpha=0.7)
        self._rails = Line3DCollection(
            [np.stack([bot[i], top[i]]) for i in range(3)], colors=_C_RAIL, linewidths=3.0
        )
        ax.add_collection3d(self._rails)
        # travel limits on each rail
        ax.plot(
            np.repeat(col[:, 0], 2),
            np.repeat(col[:, 1], 2),
            np.tile([z_bot_rail, z_top], 3),
            ls="none", marker="_", ms=9, mew=1.5, color=_C_RAIL,
        )

        # ---- dynamic artists
        (self._ref_line,) = ax.plot([], [], [], ls="--", lw=1.4, color=_C_REF, label="reference")
        (self._trail_line,) = ax.plot([], [], [], ls="-", lw=1.8, color=_C_TRAIL, alpha=0.9, label="trail")
        self._links = Line3DCollection(np.zeros((6, 2, 3)), colors=_C_LINK, linewidths=1.8)
        ax.add_collection3d(self._links)
        self._platform = Poly3DCollection(
            [np.zeros((3, 3))], facecolors=[_C_PLATFORM], edgecolors=["#145214"], linewidths=1.8, alpha=0.9
        )
        ax.add_collection3d(self._platform)
        (self._carriages,) = ax.plot(
            [], [], [], ls="none", marker="s", ms=9, mfc=_C_CARRIAGE, mec="#7a4300", mew=1.2
        )
        (self._center,) = ax.plot([], [], [], ls="none", marker="o", ms=3.5, color="#145214")
        (self._target,) = ax.plot(
            [], [], [], ls="none", marker="*", ms=13, mfc=_C_TARGET, mec="#7a1010", mew=0.8, label="target"
        )
        if legend:
            from matplotlib.lines import Line2D

            handles = [
                Line2D([], [], ls="--", lw=1.4, color=_C_REF, label="reference"),
                Line2D([], [], ls="-", lw=1.8, color=_C_TRAIL, label="trail"),
                Line2D([], [], ls="none", marker="*", ms=9, mfc=_C_TARGET, mec="#7a1010", label="target"),
                Line2D([], [], ls="none", marker="s", ms=6, mfc=_C_CARRIAGE, mec="#7a4300", label="carriage"),
            ]
            self._fig.legend(
                handles=handles, loc="lower left", fontsize=7, frameon=True, framealpha=0.85,
                bbox_to_anchor=(0.005, 0.005), handlelength=1.8, borderpad=0.4, labelspacing=0.3,
            )
        self._text = self._fig.text(
            0.02, 0.98, "", ha="left", va="top", family="monospace", fontsize=9,
            bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#bbbbbb", alpha=0.85),
        )
        self._text.set_visible(False)
        self._closed = False

    # ------------------------------------------------------------------ public API
    @property
    def figure(self) -> Figure:
        """The underlying matplotlib figure (for customisation)."""
        return self._fig

    @property
    def limits(self) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """The fixed axes limits ``((xmin, xmax), (ymin, ymax), (zmin, zmax))``, m."""
        return self._limits

    def geometry(self, d: ArrayLike, P: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """The drawn points for carriage coordinates ``d`` and platform centre ``P`` (m).

        Returns a dict with ``carriages`` ``C_i`` (3, 3), ``platform`` ``B_i`` (3, 3)
        and ``links`` (6, 2, 3): the start and end points of the six links, leg ``i``
        owning links ``2i`` and ``2i + 1``.
        """
        p = self.params
        d = _vec3(d, "d")
        P = _vec3(P, "P")
        C = p.R * _RADIAL
        C[:, 2] = p.l + d
        B = P + p.r * _RADIAL
        off = 0.5 * self.link_width * _TANGENT  # (3, 3)
        links = np.empty((6, 2, 3))
        links[0::2, 0] = C + off
        links[0::2, 1] = B + off
        links[1::2, 0] = C - off
        links[1::2, 1] = B - off
        return {"carriages": C, "platform": B, "links": links}

    def render(
        self,
        d: ArrayLike,
        P: ArrayLike | None = None,
        reference_path: ArrayLike | None = None,
        target: ArrayLike | None = None,
        trail: ArrayLike | None = None,
        text: str | None = None,
    ) -> NDArray[np.uint8]:
        """Draw one frame and return it as an RGB ``uint8`` array of shape (height, width, 3).

        Args:
            d: carriage coordinates, shape (3,), m.
            P: platform centre, shape (3,), m; ``None`` computes it by forward kinematics.
            reference_path: task-space reference path, shape (K, 3), m, drawn dashed.
            target: the current target point, shape (3,), m.
            trail: the recent actual platform path, shape (M, 3), m.
            text: text drawn in the top-left corner (e.g. time and error); may contain newlines.
        """
        if self._closed:
            raise RuntimeError("RobotRenderer.render called after close()")
        d = _vec3(d, "d")
        P = forward_kinematics(d, self.params) if P is None else _vec3(P, "P")
        ref = _path(reference_path, "reference_path")
        tr = _path(trail, "trail")
        g = self.geometry(d, P)
        C, B = g["carriages"], g["platform"]

        self._carriages.set_data_3d(C[:, 0], C[:, 1], C[:, 2])
        self._links.set_segments(g["links"])
        self._platform.set_verts([B])
        self._center.set_data_3d(P[0:1], P[1:2], P[2:3])
        _set_line(self._ref_line, ref)
        _set_line(self._trail_line, tr)
        _set_line(self._target, None if target is None else _vec3(target, "target")[None, :])
        if text:
            self._text.set_text(text)
            self._text.set_visible(True)
        else:
            self._text.set_visible(False)

        self._canvas.draw()
        buf = np.asarray(self._canvas.buffer_rgba())
        frame = np.ascontiguousarray(buf[..., :3])
        if frame.shape[:2] != (self.height, self.width):  # guard against float rounding of the size
            frame = _fit(frame, self.height, self.width)
        return frame

    def close(self) -> None:
        """Release the figure; :meth:`render` may not be called afterwards."""
        if not self._closed:
            self._fig.clear()
            self._closed = True

    def __enter__(self) -> RobotRenderer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


#: Platform positions kept in a trail (:func:`render_robot`).
TRAIL_LENGTH = 150


def render_robot(renderer: RobotRenderer, core: TrackingCore, i: int = 0,
                 trail: list[NDArray[np.float64]] | None = None) -> NDArray[np.uint8]:
    """A frame of robot ``i`` of ``core``: its pose, its reference path, the reference point now, the trail, time and error.

    Args:
        renderer: draws the frame (its ``params`` map joints to the task space).
        core: the batch; robot ``i`` is drawn from its public state and :meth:`~TrackingCore.reference`.
        trail: the platform positions drawn so far; the current one is appended and the last
            :data:`TRAIL_LENGTH` kept (in place). None: only the current one.
    """
    params = renderer.params
    d = core.d[i]
    P = forward_kinematics(d, params)
    trail = [] if trail is None else trail
    trail.append(P)
    del trail[:-TRAIL_LENGTH]
    k = int(core.nseg[i]) + 1
    ts = np.linspace(0.0, core.duration[i], 40 * k)
    ref_path = forward_kinematics(core.trajectory(i).evaluate(ts)[0], params)
    r = core.reference([i])[0][0]
    err_mm = float(np.linalg.norm(r - d)) * 1e3
    return renderer.render(d, P, reference_path=ref_path, target=forward_kinematics(r, params), trail=np.array(trail),
                           text=f"t = {core.t[i]:.2f} s\n|e| = {err_mm:.2f} mm")


def _fixed_ticks(lo: float, hi: float, step: float):
    from matplotlib.ticker import FixedLocator

    # matplotlib's stubs want Sequence[float]; FixedLocator takes any array-like (it stores np.asarray(locs))
    return FixedLocator(np.arange(np.ceil(lo / step), np.floor(hi / step) + 1) * step)  # type: ignore[arg-type]


_EMPTY = np.zeros(0)


def _set_line(line: Any, pts: NDArray[np.float64] | None) -> None:
    if pts is None:
        line.set_data_3d(_EMPTY, _EMPTY, _EMPTY)
        line.set_visible(False)
    else:
        line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
        line.set_visible(True)


def _fit(frame: NDArray[np.uint8], height: int, width: int) -> NDArray[np.uint8]:
    """Crop or edge-pad ``frame`` to exactly (height, width, 3)."""
    frame = frame[:height, :width]
    ph, pw = height - frame.shape[0], width - frame.shape[1]
    if ph or pw:
        frame = np.pad(frame, ((0, ph), (0, pw), (0, 0)), mode="edge")
    return np.ascontiguousarray(frame)


# ====================================================================== human mode
def display_available(platform: str | None = None, environ: Mapping[str, str] | None = None) -> bool:
    """Whether a window can plausibly be opened: on Linux/BSD, ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set.

    macOS and Windows are assumed to have a display.
    """
    platform = sys.platform if platform is None else platform
    environ = os.environ if environ is None else environ
    if platform.startswith(("win", "cygwin", "darwin")):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


class HumanWindow:
    """A window showing RGB frames, for ``render_mode="human"``.

    Tries pygame first (if installed), then an interactive matplotlib backend
    (TkAgg, QtAgg, ...). If there is no display or no window can be opened, it
    emits one :class:`RuntimeWarning` and :meth:`show` does nothing from then on;
    it never raises for lack of a display.

    Args:
        title: window title.
        fps: if given, :meth:`show` waits so that frames are shown at most this often.
    """

    def __init__(self, title: str = "pdr-gym", fps: float | None = None) -> None:
        self.title = title
        self.fps = fps
        self._backend: str | None = None  # "pygame", "matplotlib", "none"
        self._warned = False
        self._pg: Any = None
        self._screen: Any = None
        self._clock: Any = None
        self._plt: Any = None
        self._mpl_fig: Any = None
        self._mpl_img: Any = None
        self._last_show = 0.0

    @property
    def backend(self) -> str | None:
        """``"pygame"``, ``"matplotlib"``, ``"none"`` (disabled), or ``None`` before the first :meth:`show`."""
        return self._backend

    @property
    def enabled(self) -> bool:
        """False once the window has been disabled (no display, window closed or failed)."""
        return self._backend != "none"

    def _disable(self, reason: str, stacklevel: int = 4) -> None:
        # stacklevel 4: _disable <- _open <- show <- the caller of show
        self._backend = "none"
        if not self._warned:
            self._warned = True
            warnings.warn(f"pdr_gym HumanWindow: {reason}; render_mode='human' shows nothing.",
                          RuntimeWarning, stacklevel=stacklevel)

    def _open(self, frame: NDArray[np.uint8]) -> None:
        if not display_available():
            self._disable("no display available (DISPLAY and WAYLAND_DISPLAY are unset)")
            return
        h, w = frame.shape[:2]
        try:
            import pygame  # type: ignore[import-not-found]
        except Exception:
            pygame = None
        if pygame is not None:
            try:
                pygame.display.init()
                self._screen = pygame.display.set_mode((w, h))
                pygame.display.set_caption(self.title)
                self._pg = pygame
                self._backend = "pygame"
                return
            except Exception:
                self._pg = None
        try:
            self._open_matplotlib(frame)
            self._backend = "matplotlib"
        except Exception as exc:  # noqa: BLE001 - any failure to open a window just disables it
            self._disable(f"could not open a window ({type(exc).__name__}: {exc})")

    def _open_matplotlib(self, frame: NDArray[np.uint8]) -> None:
        import matplotlib
        import matplotlib.pyplot as plt

        backend = matplotlib.get_backend().lower()
        non_interactive = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template", "module://matplotlib_inline.backend_inline"}
        if backend in non_interactive:
            for cand in ("TkAgg", "QtAgg", "GTK4Agg", "GTK3Agg", "WXAgg", "MacOSX"):
                try:
                    plt.switch_backend(cand)
                    break
                except Exception:
                    continue
            else:
                raise RuntimeError("no interactive matplotlib backend is available")
        h, w = frame.shape[:2]
        dpi = 100
        fig = plt.figure(figsize=(w / dpi, h / dpi), dpi=dpi)
        try:
            manager = fig.canvas.manager
            if manager is not None:
                manager.set_window_title(self.title)
        except Exception:
            pass
        ax = fig.add_axes((0, 0, 1, 1))
        ax.set_axis_off()
        self._mpl_img = ax.imshow(frame, interpolation="nearest")
        self._mpl_fig = fig
        self._plt = plt
        plt.show(block=False)

    def show(self, frame: ArrayLike) -> None:
        """Display one RGB ``uint8`` frame of shape (H, W, 3); a no-op once disabled."""
        if self._backend == "none":
            return
        img: NDArray[np.uint8] = np.asarray(frame)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"frame must have shape (H, W, 3), got {img.shape}")
        if img.dtype != np.uint8:
            img = np.clip(img, 0, 255).astype(np.uint8)
        if self._backend is None:
            self._open(img)
            if self._backend == "none":
                return
        try:
            if self._backend == "pygame":
                self._show_pygame(img)
            else:
                self._show_matplotlib(img)
        except Exception as exc:  # noqa: BLE001 - a closed or broken window disables display
            self.close()
            self._disable(f"the window failed ({type(exc).__name__}: {exc})", stacklevel=3)

    def _wait(self) -> None:
        if self.fps:
            import time

            dt = 1.0 / float(self.fps) - (time.perf_counter() - self._last_show)
            if dt > 0:
                time.sleep(dt)
            self._last_show = time.perf_counter()

    def _show_pygame(self, frame: NDArray[np.uint8]) -> None:
        pg = self._pg
        for event in pg.event.get():
            if event.type == pg.QUIT:
                self.close()
                self._backend = "none"
                return
        surf = pg.surfarray.make_surface(np.swapaxes(frame, 0, 1))
        if self._screen.get_size() != surf.get_size():
            self._screen = pg.display.set_mode(surf.get_size())
        self._screen.blit(surf, (0, 0))
        pg.display.flip()
        self._wait()

    def _show_matplotlib(self, frame: NDArray[np.uint8]) -> None:
        plt = self._plt
        if not plt.fignum_exists(self._mpl_fig.number):  # the user closed the window
            self._mpl_fig = None
            self._backend = "none"
            return
        self._mpl_img.set_data(frame)
        self._mpl_fig.canvas.draw_idle()
        self._mpl_fig.canvas.flush_events()
        plt.pause(1.0 / self.fps if self.fps else 0.001)

    def close(self) -> None:
        """Close the window (safe to call repeatedly or when nothing was opened)."""
        try:
            if self._pg is not None:
                self._pg.display.quit()
            if self._plt is not None and self._mpl_fig is not None:
                self._plt.close(self._mpl_fig)
        except Exception:
            pass
        self._pg = self._screen = None
        self._mpl_fig = self._mpl_img = None
        if self._backend in ("pygame", "matplotlib"):
            self._backend = "none"
