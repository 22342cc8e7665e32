"""The faces' ``render()``: one matplotlib frame of a live simulator.

* :class:`RenderSnapshot` -- everything one frame needs, in SI units (m, rad, s);
  :func:`snapshot_from_core` takes it from a live
  :class:`~rise_formation_env.sim.core.FormationCore`.
* :class:`FormationRenderer` -- ``"rgb_array"`` (off-screen Agg canvas, returns a
  ``uint8`` array of shape ``(height, width, 3)``) or ``"human"`` (pyplot window
  in interactive mode, returns ``None``). The figure is created once; each frame
  only replaces the scene artists.
* :func:`render_frame` -- what a face's ``render()`` does with them.
* the drawing style shared with the report's plots and videos
  (:mod:`rise_formation_env.report.rendering`): :func:`robot_color`, the colours,
  :data:`DPI`.

matplotlib is imported only inside functions / ``__init__``, so that importing a
face never pulls it in.

View geometry of the renderer: the axes fill the whole figure, the x range is
``2 * view_radius`` wide and the y range is ``2 * view_radius * height / width``
tall, so the aspect ratio is exactly equal and a world point ``(x, y)`` lands at
pixel column ``(x - x0) / (2 R) * width`` and row ``(y1 - y) / (2 R h / w) * height``.
With ``follow=True`` the view is centred on the mean body centre of the (finite)
robots every frame; with ``follow=False`` it is fitted to the scene content
(robots, trails, obstacles, walls, reference) and only ever grows, so that it does
not jitter.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

__all__ = ["RENDER_MODES", "RenderSnapshot", "FormationRenderer", "snapshot_from_core", "render_frame",
           "robot_color", "require_matplotlib", "as_points", "finite_walls", "DPI", "ROBOT_COLORS",
           "COLLIDED_COLOR", "OBSTACLE_COLOR", "WALL_COLOR", "REFERENCE_COLOR", "BIG"]

#: the faces' ``render_mode`` values (Gymnasium's).
RENDER_MODES = ("human", "rgb_array")

#: dots per inch of every figure (the pixel size is ``width`` x ``height`` at this DPI).
DPI = 100
#: robot colours: tab10 without red (red is reserved for collided robots) and grey.
ROBOT_COLORS = (
    "#1f77b4",  # blue
    "#ff7f0e",  # orange
    "#2ca02c",  # green
    "#9467bd",  # purple
    "#8c564b",  # brown
    "#e377c2",  # pink
    "#bcbd22",  # olive
    "#17becf",  # cyan
)
#: colours of a collided robot, obstacles, walls and the virtual reference robot.
COLLIDED_COLOR = "#ff0000"
OBSTACLE_COLOR = "#808080"
WALL_COLOR = "#505050"
REFERENCE_COLOR = "#000000"
#: stand-in for infinite wall extents (m).
BIG = 1.0e6


def require_matplotlib():
    """The ``matplotlib`` module; its absence raises an ``ImportError`` saying how to install it."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "rendering requires matplotlib: pip install matplotlib"
        ) from exc
    return matplotlib


def robot_color(i: int) -> str:
    """Colour of robot ``i`` (cycles; never red)."""
    return ROBOT_COLORS[i % len(ROBOT_COLORS)]


@dataclass
class RenderSnapshot:
    """One frame of the formation, in SI units.

    Shapes: N robots, M circular obstacles, W walls, T trail samples.
    """

    t: float                       # s, simulation time
    names: tuple[str, ...]         # robot names, e.g. ("L", "F1", ..., "F5")
    front: np.ndarray              # (N, 2) front-point positions (m)
    heading: np.ndarray            # (N,) rad
    body_center: np.ndarray        # (N, 2) disc centres (m)
    body_radius: float             # m
    parent: tuple[int, ...]        # index of each robot's formation leader, -1 for the root
    circles: np.ndarray            # (M, 2) obstacle centres; may be (0, 2)
    circle_radius: np.ndarray      # (M,)
    walls: np.ndarray              # (W, 4) xmin, xmax, ymin, ymax; may be (0, 4)
    reference: np.ndarray | None   # (3,) virtual reference pose x, y, theta, or None
    trails: np.ndarray             # (N, T, 2) recent front-point positions (T may be 0)
    collided: np.ndarray           # (N,) bool
    reference_trail: np.ndarray | None = None   # (T, 2)


def as_points(a, k: int = 2) -> np.ndarray:
    """``a`` as a float array of shape (n, k); ``None`` or empty -> (0, k)."""
    if a is None:
        return np.zeros((0, k))
    a = np.asarray(a, dtype=float)
    if a.size == 0:
        return np.zeros((0, k))
    return a.reshape(-1, k)


def finite_walls(walls: np.ndarray) -> np.ndarray:
    """``(W, 4)`` walls with infinite extents clipped to :data:`BIG` (drawable)."""
    return np.clip(np.nan_to_num(walls, nan=0.0, posinf=BIG, neginf=-BIG), -BIG, BIG)


class FormationRenderer:
    """Draws :class:`RenderSnapshot` frames with matplotlib.

    Parameters
    ----------
    render_mode : ``"human"`` or ``"rgb_array"``.
    width, height : output size in pixels (the ``rgb_array`` frame is exactly
        ``(height, width, 3)``).
    view_radius : half-width of the view (m) when ``follow`` is true; also the
        minimum half-width of the fitted view otherwise.
    follow : centre the view on the mean of the robots every frame.
    """

    def __init__(
        self,
        render_mode: str,
        width: int = 640,
        height: int = 480,
        view_radius: float = 12.0,
        follow: bool = True,
    ) -> None:
        if render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode: one of {list(RENDER_MODES)}, got {render_mode!r}"
            )
        width, height = int(width), int(height)
        if width < 16 or height < 16:
            raise ValueError(f"width, height: at least 16 pixels, got {(width, height)}")
        if not (np.isfinite(view_radius) and view_radius > 0):
            raise ValueError(f"view_radius: a positive finite number (m), got {view_radius!r}")
        require_matplotlib()
        self.render_mode = render_mode
        self.width = width
        self.height = height
        self.view_radius = float(view_radius)
        self.follow = bool(follow)
        self._aspect = height / width  # y half-height = aspect * x half-width
        self._center = np.zeros(2)
        self._fit_box: np.ndarray | None = None  # xmin, xmax, ymin, ymax (follow=False)
        self._artists: list = []
        self._fig = None
        self._ax = None
        self._make_figure()

    # ------------------------------------------------------------------ figure
    def _make_figure(self) -> None:
        figsize = (self.width / DPI, self.height / DPI)
        if self.render_mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            fig = Figure(figsize=figsize, dpi=DPI)
            FigureCanvasAgg(fig)
        else:
            import matplotlib.pyplot as plt

            plt.ion()
            fig = plt.figure(figsize=figsize, dpi=DPI)
            try:
                fig.canvas.manager.set_window_title("rise-formation-env")
            except Exception:  # noqa: BLE001 - not every backend has a window
                pass
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # non-interactive backend
                plt.show(block=False)
        fig.patch.set_facecolor("white")
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_facecolor("white")
        ax.set_aspect("equal", adjustable="box", anchor="C")
        ax.set_autoscale_on(False)
        ax.tick_params(
            which="both", direction="in", length=0,
            labelbottom=False, labelleft=False,
        )
        for spine in ax.spines.values():
            spine.set_visible(False)
        ax.grid(True, color="#e6e6e6", linewidth=0.6, zorder=0)
        ax.set_axisbelow(True)
        self._time_text = ax.text(
            0.01, 0.99, "", transform=ax.transAxes, ha="left", va="top",
            fontsize=9, family="monospace", zorder=10,
            bbox=dict(facecolor="white", alpha=0.7, edgecolor="none", pad=1.5),
        )
        self._fig, self._ax = fig, ax
        self._artists = []

    def _window_alive(self) -> bool:
        if self.render_mode != "human" or self._fig is None:
            return self._fig is not None
        import matplotlib.pyplot as plt

        return plt.fignum_exists(self._fig.number)

    # -------------------------------------------------------------------- view
    def _view_limits(self, snap: RenderSnapshot, centers: np.ndarray) -> tuple[float, float, float, float]:
        ok = np.all(np.isfinite(centers), axis=-1)
        if self.follow:
            if np.any(ok):
                self._center = centers[ok].mean(axis=0)
            hx = self.view_radius
            hy = hx * self._aspect
            cx, cy = self._center
            return cx - hx, cx + hx, cy - hy, cy + hy
        # Fit the scene content, growing only.
        pts = [centers[ok]]
        trails = as_points(snap.trails)
        pts.append(trails[np.all(np.isfinite(trails), axis=-1)])
        circ = as_points(snap.circles)
        rad = np.broadcast_to(np.asarray(snap.circle_radius, float).reshape(-1), (len(circ),)) if len(circ) else np.zeros(0)
        if len(circ):
            pts.append(circ + rad[:, None])
            pts.append(circ - rad[:, None])
        walls = finite_walls(as_points(snap.walls, 4))
        walls = walls[np.all(np.abs(walls) < BIG, axis=-1)]  # ignore unbounded walls
        if len(walls):
            pts.append(walls[:, [0, 2]])
            pts.append(walls[:, [1, 3]])
        if snap.reference is not None:
            pts.append(np.asarray(snap.reference, float).reshape(-1)[:2][None])
        if snap.reference_trail is not None:
            pts.append(as_points(snap.reference_trail))
        allp = np.concatenate(pts, axis=0)
        allp = allp[np.all(np.isfinite(allp), axis=-1)]
        margin = 1.0 + float(snap.body_radius)
        if len(allp):
            box = np.array([allp[:, 0].min() - margin, allp[:, 0].max() + margin,
                            allp[:, 1].min() - margin, allp[:, 1].max() + margin])
            if self._fit_box is None:
                self._fit_box = box
            else:
                self._fit_box = np.array([min(self._fit_box[0], box[0]), max(self._fit_box[1], box[1]),
                                          min(self._fit_box[2], box[2]), max(self._fit_box[3], box[3])])
        if self._fit_box is None:
            self._fit_box = np.array([-self.view_radius, self.view_radius,
                                      -self.view_radius, self.view_radius])
        x0, x1, y0, y1 = self._fit_box
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        hx = max(0.5 * (x1 - x0), 0.5 * (y1 - y0) / self._aspect, 1e-3)
        hy = hx * self._aspect
        return cx - hx, cx + hx, cy - hy, cy + hy

    # ------------------------------------------------------------------ render
    def render(self, snap: RenderSnapshot) -> np.ndarray | None:
        """Draw ``snap``. ``rgb_array``: (height, width, 3) uint8; ``human``: None."""
        if self._fig is None or not self._window_alive():
            self._make_figure()  # closed before (or window closed by the user)
        from matplotlib.collections import LineCollection, PatchCollection
        from matplotlib.patches import Circle, Rectangle

        ax = self._ax
        for a in self._artists:
            a.remove()
        self._artists = []
        add = self._artists.append

        front = as_points(snap.front)
        n = len(front)
        heading = np.asarray(snap.heading, float).reshape(-1)
        centers = as_points(snap.body_center)
        collided = np.broadcast_to(np.asarray(snap.collided, bool).reshape(-1), (n,)) if n else np.zeros(0, bool)
        names = tuple(snap.names)
        parent = tuple(int(p) for p in snap.parent)
        br = float(snap.body_radius)
        colors = [(COLLIDED_COLOR if collided[i] else robot_color(i)) for i in range(n)]

        x0, x1, y0, y1 = self._view_limits(snap, centers)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)

        # Walls (filled rectangles).
        walls = finite_walls(as_points(snap.walls, 4))
        if len(walls):
            rects = [Rectangle((w[0], w[2]), w[1] - w[0], w[3] - w[2]) for w in walls]
            pc = PatchCollection(rects, facecolor=WALL_COLOR, edgecolor=WALL_COLOR,
                                 linewidth=0.5, zorder=1)
            add(ax.add_collection(pc, autolim=False))

        # Circular obstacles (filled grey).
        circ = as_points(snap.circles)
        if len(circ):
            rad = np.broadcast_to(np.asarray(snap.circle_radius, float).reshape(-1), (len(circ),))
            ok = np.all(np.isfinite(circ), axis=-1) & np.isfinite(rad)
            patches = [Circle(tuple(c), r) for c, r in zip(circ[ok], rad[ok])]
            if patches:
                pc = PatchCollection(patches, facecolor=OBSTACLE_COLOR, edgecolor="#404040",
                                     linewidth=0.6, zorder=2)
                add(ax.add_collection(pc, autolim=False))

        # Reference trail (dashed) and marker (triangle pointing along theta).
        if snap.reference_trail is not None:
            rt = as_points(snap.reference_trail)
            if len(rt) >= 2:
                (ln,) = ax.plot(rt[:, 0], rt[:, 1], linestyle="--", linewidth=0.8,
                                color=REFERENCE_COLOR, alpha=0.6, zorder=3)
                add(ln)
        if snap.reference is not None:
            ref = np.asarray(snap.reference, float).reshape(-1)
            if ref.size >= 2 and np.all(np.isfinite(ref[:2])):
                th = float(ref[2]) if ref.size >= 3 and np.isfinite(ref[2]) else 0.0
                (mk,) = ax.plot([ref[0]], [ref[1]], linestyle="none",
                                marker=(3, 0, np.degrees(th) - 90.0), markersize=8,
                                markerfacecolor="none", markeredgecolor=REFERENCE_COLOR,
                                markeredgewidth=1.2, zorder=8)
                add(mk)

        # Trails (thin lines, one per robot).
        trails = np.asarray(snap.trails, float) if snap.trails is not None else np.zeros((n, 0, 2))
        if trails.ndim == 3 and trails.shape[1] >= 2:
            lc = LineCollection(list(trails), colors=[robot_color(i) for i in range(len(trails))],
                                linewidths=0.8, alpha=0.7, zorder=3)
            add(ax.add_collection(lc, autolim=False))

        # Formation links (thin lines between front points).
        segs = [(front[i], front[p]) for i, p in enumerate(parent[:n]) if 0 <= p < n and p != i]
        if segs:
            lc = LineCollection(segs, colors="#7f7f7f", linewidths=0.7, linestyles=":", zorder=4)
            add(ax.add_collection(lc, autolim=False))

        if n:
            # Bodies.
            ok = np.all(np.isfinite(centers), axis=-1)
            discs = [Circle(tuple(centers[i]), br) for i in range(n) if ok[i]]
            dcol = [colors[i] for i in range(n) if ok[i]]
            if discs:
                pc = PatchCollection(discs, facecolors=dcol, edgecolors="black",
                                     linewidths=0.6, alpha=0.85, zorder=5)
                add(ax.add_collection(pc, autolim=False))
            # Heading arrows from the front points.
            okf = np.all(np.isfinite(front), axis=-1) & np.isfinite(heading[:n])
            if np.any(okf):
                length = 1.5 * br
                q = ax.quiver(front[okf, 0], front[okf, 1],
                              length * np.cos(heading[:n][okf]), length * np.sin(heading[:n][okf]),
                              color=[colors[i] for i in range(n) if okf[i]],
                              angles="xy", scale_units="xy", scale=1.0,
                              width=0.004, headwidth=3.5, headlength=4.0, headaxislength=3.5,
                              edgecolor="black", linewidth=0.3, zorder=6)
                add(q)
            # Names.
            for i in range(min(n, len(names))):
                if not ok[i]:
                    continue
                tx = ax.text(centers[i, 0] + 0.8 * br, centers[i, 1] + 0.8 * br, names[i],
                             fontsize=7, color="#a00000" if collided[i] else "black",
                             ha="left", va="bottom", zorder=9, clip_on=True)
                add(tx)

        ncol = int(np.count_nonzero(collided))
        self._time_text.set_text(f"t = {float(snap.t):7.2f} s" + (f"  collided: {ncol}" if ncol else ""))

        fig = self._fig
        if self.render_mode == "rgb_array":
            fig.canvas.draw()
            frame = np.asarray(fig.canvas.buffer_rgba())[..., :3]
            return self._fit_shape(frame)
        fig.canvas.draw_idle()
        fig.canvas.flush_events()
        return None

    def _fit_shape(self, frame: np.ndarray) -> np.ndarray:
        """Copy ``frame`` into an exact (height, width, 3) uint8 array (guards rounding)."""
        h, w = frame.shape[:2]
        if (h, w) == (self.height, self.width):
            return frame.astype(np.uint8, copy=True)
        out = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        hh, ww = min(h, self.height), min(w, self.width)
        out[:hh, :ww] = frame[:hh, :ww]
        return out

    def world_to_pixel(self, xy) -> np.ndarray:
        """(…, 2) world points -> (…, 2) (row, col) pixel coordinates of the last frame."""
        x0, x1 = self._ax.get_xlim()
        y0, y1 = self._ax.get_ylim()
        xy = np.asarray(xy, float)
        col = (xy[..., 0] - x0) / (x1 - x0) * self.width
        row = (y1 - xy[..., 1]) / (y1 - y0) * self.height
        return np.stack([row, col], axis=-1)

    def close(self) -> None:
        """Release the figure (closes the window in ``human`` mode). Idempotent."""
        fig, self._fig, self._ax, self._artists = self._fig, None, None, []
        if fig is not None and self.render_mode == "human":
            import matplotlib.pyplot as plt

            plt.close(fig)


# ===========================================================================
# Snapshots of a live core (the envs' render())
# ===========================================================================


def render_frame(render_mode: str | None, renderer: "FormationRenderer | None", core, trails=(),
                 reference_trail=()) -> tuple["FormationRenderer | None", np.ndarray | None]:
    """``render()`` of an env face (ParallelEnv, single-agent env) over ``core``'s environment 0.

    Warns (Gymnasium's convention) and draws nothing without a ``render_mode``; the face's
    ``renderer`` (a :class:`FormationRenderer`, ``None`` before the first frame) is created on first use.

    Returns:
        ``(renderer, frame)``: the renderer for the face to keep, and the ``(H, W, 3)`` uint8 frame
        (``"rgb_array"``) or ``None`` (``"human"``, or no ``render_mode``).
    """
    if render_mode is None:
        import gymnasium

        gymnasium.logger.warn("render() called without render_mode; pass render_mode='rgb_array' or 'human'")
        return renderer, None
    if renderer is None:
        renderer = FormationRenderer(render_mode)
    return renderer, renderer.render(snapshot_from_core(core, trails, reference_trail))


def snapshot_from_core(core, trails=(), reference_trail=(), env_index: int = 0) -> RenderSnapshot:
    """The :class:`RenderSnapshot` of environment ``env_index`` of a live
    :class:`~rise_formation_env.sim.core.FormationCore`.

    Args:
        core: the simulator (any ``num_envs``).
        trails: sequence of ``(N, 2)`` (or ``(E, N, 2)``) past front points, oldest first.
        reference_trail: sequence of ``(2,)`` (or ``(E, 2)``) past virtual-reference positions.
        env_index: which environment of the batch.
    """
    from ..sim.obstacles import circle_positions

    e = int(env_index)

    def pick(a, nd):
        a = np.asarray(a, float)
        return a[e] if a.ndim > nd else a

    tr = [pick(x, 2) for x in trails]
    rt = [pick(x, 1) for x in reference_trail]
    info = core.last_info
    circles = circle_positions(core.obstacles, core.t)[e]      # per-env layouts (config ``randomize.obstacles``)
    radius = core.obstacles.radius
    radius = radius[e] if radius.ndim > 1 else radius
    live = np.isfinite(radius)                                 # unused random slots have radius -inf
    return RenderSnapshot(
        t=float(core.t[e]),
        names=tuple(core.names),
        front=core.q[e, :, :2].copy(),
        heading=core.q[e, :, 2].copy(),
        body_center=core.body_centers()[e],
        body_radius=core.body_radius,
        parent=tuple(int(p) for p in core.parent),
        circles=circles[live],
        circle_radius=radius[live],
        walls=core.obstacles.walls,
        reference=core.ref_pose[e].copy(),
        trails=np.stack(tr, axis=1) if tr else np.zeros((core.n_robots, 0, 2)),
        collided=np.asarray(info["collision"][e], bool) if info else np.zeros(core.n_robots, bool),
        reference_trail=np.array(rt) if rt else None,
    )
