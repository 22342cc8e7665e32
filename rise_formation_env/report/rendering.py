"""Matplotlib plots and videos of the leader-follower formation for the report.

This module imports matplotlib only inside functions / ``__init__``, so that
``import rise_formation_env`` never pulls in matplotlib.

* :class:`RenderSnapshot`, :class:`FormationRenderer`, :func:`snapshot_from_core` --
  the faces' live frames, defined in :mod:`rise_formation_env.envs.frame_renderer`
  (the envs' ``render()`` draws with them) and re-exported here with its drawing style.
* :func:`plot_trajectories` -- a static plot in the style of Figs. 5 and 7 of the
  paper (paths, start/end markers, obstacles, legend by robot name).
* :func:`animate` -- a video (``.mp4``) or GIF of a *recorded* episode
  (:class:`~rise_formation_env.bench.metrics.EpisodeHistory`), sampled at the frame
  rate (:func:`frame_times`, :func:`sample_episode`) and drawn by one
  :class:`FormationAnimator` whose artists are updated in place; needs the
  ``video`` extra (``pip install "rise-formation-env[video]"``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RenderSnapshot", "FormationRenderer", "plot_trajectories", "trajectory_legend_handles", "RENDER_MODES",
           "snapshot_from_core", "AnimationScene", "EpisodeFrames", "AnimationResult", "FormationAnimator",
           "scene_of", "frame_times", "nearest_samples", "sample_episode", "animate", "CAMERAS", "VIDEO_FORMATS",
           "require_video"]

from ..envs.frame_renderer import (  # the faces' live frames; the drawing style shared with them
    BIG as _BIG,
    COLLIDED_COLOR as _COLLIDED_COLOR,
    DPI as _DPI,
    OBSTACLE_COLOR as _OBSTACLE_COLOR,
    REFERENCE_COLOR as _REFERENCE_COLOR,
    RENDER_MODES,
    WALL_COLOR as _WALL_COLOR,
    FormationRenderer,
    RenderSnapshot,
    as_points as _as_points,
    finite_walls as _finite_walls,
    require_matplotlib as _require_matplotlib,
    robot_color,
    snapshot_from_core,
)


def plot_trajectories(
    ax,
    trajectories: dict[str, np.ndarray],
    parent_names: dict[str, str | None] | None = None,
    circles=None,
    circle_radius=None,
    walls=None,
    title: str = "",
    legend: str | None = "outside",
) -> None:
    """Static Fig. 5 / Fig. 7-style plot of the formation paths on ``ax``.

    Parameters
    ----------
    trajectories : name -> (T, 2) front-point path (m); one ``Line2D`` per robot is
        added (the only entries of ``ax.lines`` this function creates), labelled by name.
    parent_names : name -> leader name (``None`` for the root); if given, the formation
        links are drawn as thin dotted lines at the first and last samples.
    circles : (M, 2) static obstacle centres, or (T, M, 2) for moving obstacles (path
        drawn faintly, final position solid).
    circle_radius : (M,) or scalar radii (m); default 0.5 m.
    walls : (W, 4) rectangles xmin, xmax, ymin, ymax.
    title : axes title.
    legend : ``"outside"`` (right of the axes, off the data; default), ``"best"``
        (inside, matplotlib's placement) or ``None`` (no legend; build a figure-level one
        with :func:`trajectory_legend_handles`).

    Start points are marked with open circles, end points with filled squares, in the
    robot's colour; the legend explains both markers and, when drawn, the obstacles and
    the moving obstacles' paths.
    """
    _require_matplotlib()
    from matplotlib.collections import LineCollection, PatchCollection
    from matplotlib.patches import Circle, Rectangle

    if legend not in ("outside", "best", None):
        raise ValueError(f"legend: 'outside', 'best' or None, got {legend!r}")
    names = list(trajectories)
    paths = {k: np.asarray(v, float).reshape(-1, 2) for k, v in trajectories.items()}
    drawn = {"obstacle": False, "moving": False, "links": False}

    if walls is not None:
        w = _finite_walls(_as_points(walls, 4))
        if len(w):
            ax.add_collection(PatchCollection(
                [Rectangle((r[0], r[2]), r[1] - r[0], r[3] - r[2]) for r in w],
                facecolor=_WALL_COLOR, edgecolor=_WALL_COLOR, zorder=1))

    if circles is not None:
        c = np.asarray(circles, float)
        if c.size:
            if c.ndim == 3:  # (T, M, 2) moving obstacles
                final = c[-1]
                if c.shape[0] >= 2:
                    drawn["moving"] = bool(np.any(np.ptp(c, axis=0) > 0))
                    ax.add_collection(LineCollection(
                        [c[:, j] for j in range(c.shape[1])], colors=_OBSTACLE_COLOR,
                        linewidths=0.8, alpha=0.35, zorder=1))
                    start = [Circle(tuple(p), 1.0) for p in c[0]]
                else:
                    start = []
            else:
                final = c.reshape(-1, 2)
                start = []
            m = len(final)
            r = 0.5 if circle_radius is None else circle_radius
            rad = np.broadcast_to(np.asarray(r, float).reshape(-1), (m,))
            if start:
                for p, r in zip(start, rad):
                    p.set_radius(r)
                ax.add_collection(PatchCollection(start, facecolor=_OBSTACLE_COLOR, alpha=0.2,
                                                  edgecolor="none", zorder=1))
            drawn["obstacle"] = m > 0
            ax.add_collection(PatchCollection(
                [Circle(tuple(p), r) for p, r in zip(final, rad)],
                facecolor=_OBSTACLE_COLOR, edgecolor="#404040", linewidth=0.6, zorder=2))

    if parent_names:
        for idx in (0, -1):
            segs = []
            for k, p in parent_names.items():
                if p is None or k not in paths or p not in paths:
                    continue
                a, b = paths[k], paths[p]
                if len(a) and len(b):
                    segs.append((a[idx], b[idx]))
            if segs:
                drawn["links"] = True
                ax.add_collection(LineCollection(segs, colors="#9a9a9a", linewidths=0.6,
                                                 linestyles=":", zorder=2))

    for i, k in enumerate(names):
        p = paths[k]
        color = robot_color(i)
        ax.plot(p[:, 0], p[:, 1], color=color, linewidth=1.2, label=k, zorder=3)
        if len(p):
            ax.scatter([p[0, 0]], [p[0, 1]], marker="o", s=18, facecolors="none",
                       edgecolors=color, zorder=4)
            ax.scatter([p[-1, 0]], [p[-1, 1]], marker="s", s=18, color=color, zorder=4)

    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    handles = trajectory_legend_handles(names, obstacles=drawn["obstacle"], moving=drawn["moving"],
                                        links=drawn["links"]) if names else []
    if handles and legend == "outside":
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9,
                  borderaxespad=0.0)
    elif handles and legend == "best":
        ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.8)
    ax.grid(True, color="#e6e6e6", linewidth=0.6)


def trajectory_legend_handles(names, obstacles: bool = False, moving: bool = False, links: bool = False) -> list:
    """Legend handles of :func:`plot_trajectories`: one line per robot, the start (open circle)
    and end (filled square) markers, and, if drawn, the formation links, the obstacles and the
    moving obstacles' paths. Proxy artists: they are not added to any axes."""
    _require_matplotlib()
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    h = [Line2D([], [], color=robot_color(i), lw=1.2, label=n) for i, n in enumerate(names)]
    h.append(Line2D([], [], ls="none", marker="o", mfc="none", mec="#404040", ms=5, label="start"))
    h.append(Line2D([], [], ls="none", marker="s", color="#404040", ms=5, label="end"))
    if links:
        h.append(Line2D([], [], color="#9a9a9a", lw=0.6, ls=":", label="formation links (start, end)"))
    if obstacles:
        h.append(Patch(facecolor=_OBSTACLE_COLOR, edgecolor="#404040", label="obstacle (final position)"))
    if moving:
        h.append(Line2D([], [], color=_OBSTACLE_COLOR, lw=0.8, alpha=0.6, label="moving obstacle path"))
        h.append(Patch(facecolor=_OBSTACLE_COLOR, alpha=0.2, edgecolor="none", label="moving obstacle start"))
    return h


# ===========================================================================
# Animation of a recorded episode (video / GIF)
# ===========================================================================
#
# An episode is drawn from its recorded EpisodeHistory (metrics.HistoryRecorder),
# never by re-simulating: frame k shows the recorded
# sample nearest to t_0 + k * speed / fps. The static parts of the world the
# history does not hold (formation tree, desired geometry, obstacle motion, robot
# size) come from the scenario (AnimationScene.from_config).

#: animation camera modes: follow the formation, or show the whole path.
CAMERAS = ("follow", "path")
#: file formats of :func:`animate`, by suffix.
VIDEO_FORMATS = (".gif", ".mp4")

_VIDEO_EXTRA = 'pip install "rise-formation-env[video]"'


def require_video(fmt: str):
    """Import what writing a ``fmt`` video (``".gif"`` or ``".mp4"``) needs, before any work is done.

    Returns:
        the ``imageio_ffmpeg`` module for ``".mp4"``, ``None`` for ``".gif"``.

    Raises:
        ImportError: naming the missing package and the ``video`` extra.
    """
    try:
        import PIL  # noqa: F401
        if fmt == ".mp4":
            import imageio_ffmpeg
        else:
            imageio_ffmpeg = None
    except ImportError as exc:
        raise ImportError(
            f"writing {fmt} videos needs the optional 'video' extra ({exc.name} is missing): {_VIDEO_EXTRA}"
        ) from exc
    return imageio_ffmpeg


@dataclass(frozen=True)
class AnimationScene:
    """The static description of a scenario that a recorded history does not hold.

    Shapes: N robots of the formation (graph order, root first), M circles, W walls.

    Attributes:
        names: robot names.
        parent: ``(N,)`` index of each robot's leader, -1 for the root.
        separation_d, bearing_d: ``(N,)`` desired ``L_d`` (m) and ``Psi_d`` (rad); 0 for the root.
        front_distance: ``d`` (m), front point ahead of the axle (eq. 2).
        body_radius: disc radius (m); body_offset: disc centre behind the front point (m).
        obstacles: compiled :class:`~rise_formation_env.sim.obstacles.ObstacleArrays`
            (circle motion is a closed-form function of time).
    """

    names: tuple[str, ...]
    parent: tuple[int, ...]
    separation_d: np.ndarray
    bearing_d: np.ndarray
    front_distance: float
    body_radius: float
    body_offset: float
    obstacles: Any

    @classmethod
    def from_config(cls, config) -> "AnimationScene":
        """From a :class:`~rise_formation_env.sim.config.ScenarioConfig`."""
        from ..sim.formation import build_graph
        from ..sim.obstacles import compile_obstacles

        g = build_graph(config.formation)
        rc = config.robot
        return cls(names=tuple(g.names), parent=tuple(int(p) for p in g.parent),
                   separation_d=np.asarray(g.separation, float), bearing_d=np.asarray(g.bearing, float),
                   front_distance=float(rc.front_distance), body_radius=float(rc.body_radius),
                   body_offset=float(rc.body_offset), obstacles=compile_obstacles(config.obstacles))


def scene_of(scenario: Any, **overrides: Any) -> AnimationScene:
    """An :class:`AnimationScene` from a scene, a ``ScenarioConfig``, an env (its ``config``),
    or anything :func:`~rise_formation_env.sim.config.load_scenario` takes (name, path, mapping)."""
    if isinstance(scenario, AnimationScene):
        return scenario
    from ..sim.config import ScenarioConfig, load_scenario

    cfg = getattr(scenario, "config", scenario)
    if not isinstance(cfg, ScenarioConfig) or overrides:
        cfg = load_scenario(cfg, **overrides)
    return AnimationScene.from_config(cfg)


def frame_times(history, fps: float = 30.0, speed: float = 1.0,
                t_start: float | None = None, t_end: float | None = None) -> np.ndarray:
    """``(K,)`` simulation times of the video frames: ``t_start + k * speed / fps`` up to ``t_end``.

    Args:
        history: an :class:`~rise_formation_env.bench.metrics.EpisodeHistory`.
        fps: video frames per second of playback, > 0.
        speed: simulated seconds per second of playback, > 0.
        t_start, t_end: simulated interval (default: the whole recording), clipped to it.
    """
    for name, v in (("fps", fps), ("speed", speed)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: a positive finite number, got {v!r}")
    t = np.asarray(history.t, float)
    if t.size == 0:
        raise ValueError("history: no recorded samples (t is empty)")
    a = t[0] if t_start is None else max(float(t_start), t[0])
    b = t[-1] if t_end is None else min(float(t_end), t[-1])
    if not b >= a:
        raise ValueError(f"t_start, t_end: an interval inside [{t[0]:g}, {t[-1]:g}] s, got {t_start!r}, {t_end!r}")
    step = float(speed) / float(fps)
    k = int(np.floor((b - a) / step + 1e-9)) + 1
    return a + step * np.arange(k)


def nearest_samples(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """``(K,)`` index of the sample of the non-decreasing ``(T,)`` ``t`` nearest to each of ``times``
    (ties to the earlier sample)."""
    t = np.asarray(t, float)
    times = np.asarray(times, float)
    hi = np.clip(np.searchsorted(t, times, side="left"), 0, len(t) - 1)
    lo = np.clip(hi - 1, 0, len(t) - 1)
    return np.where(np.abs(times - t[lo]) <= np.abs(t[hi] - times), lo, hi)


@dataclass
class EpisodeFrames:
    """A recorded episode sampled at given times: what one frame of a video or the replay page shows.

    Shapes: K frames, n recorded robots (``robots``), F followers, M circles, W walls.

    Attributes:
        t: ``(K,)`` frame times (s).
        sample: ``(K,)`` index of the drawn sample in ``history.t`` (errors, collisions).
        pose_sample: ``(K,)`` index of the drawn pose in ``history.pose_t``.
        robots, followers: names (as in the history).
        links: ``(child, leader)`` index pairs into ``robots`` (both recorded).
        pose: ``(K, n, 3)`` front-point poses; body_center: ``(K, n, 2)`` disc centres.
        desired: ``(K, n, 2)`` desired front point of eq. (5) from the leader's recorded pose
            (``nan`` for the root and for robots whose leader is not recorded).
        reference: ``(K, 3)`` virtual reference pose rebuilt from the root's ``ref_error``
            (eq. 32), or ``None`` when the root is not recorded.
        separation_error, bearing_error: ``(K, F)`` ``L_d - L`` (m) and ``wrap(Psi_d - Psi)`` (rad).
        collision: ``(K, n)`` bool.
        circles: ``(K, M, 2)`` obstacle centres; circle_radius ``(M,)``; walls ``(W, 4)``.
        body_radius: m.
    """

    t: np.ndarray
    sample: np.ndarray
    pose_sample: np.ndarray
    robots: tuple[str, ...]
    followers: tuple[str, ...]
    links: tuple[tuple[int, int], ...]
    pose: np.ndarray
    body_center: np.ndarray
    desired: np.ndarray
    reference: np.ndarray | None
    separation_error: np.ndarray
    bearing_error: np.ndarray
    collision: np.ndarray
    circles: np.ndarray
    circle_radius: np.ndarray
    walls: np.ndarray
    body_radius: float

    def __len__(self) -> int:
        return len(self.t)


def sample_episode(history, scene: AnimationScene, times: np.ndarray) -> EpisodeFrames:
    """Sample ``history`` at ``times`` (nearest recorded sample; nothing is re-simulated).

    Args:
        history: :class:`~rise_formation_env.bench.metrics.EpisodeHistory`.
        scene: the scenario's :class:`AnimationScene`.
        times: ``(K,)`` simulation times, s (e.g. :func:`frame_times`).
    """
    from ..sim.formation import reference_position
    from ..sim.obstacles import circle_positions

    times = np.asarray(times, float).reshape(-1)
    if len(history.pose_t) == 0:
        raise ValueError("history: no recorded poses (pose_t is empty)")
    robots = tuple(history.robots)
    unknown = [r for r in robots if r not in scene.names]
    if unknown:
        raise ValueError(f"scene: robots {unknown} of the history are not in the scenario's formation "
                         f"{list(scene.names)}")
    si = nearest_samples(history.t, times)
    pi = nearest_samples(history.pose_t, times)
    pose = np.asarray(history.pose, float)[pi]                      # (K, n, 3)
    th = pose[..., 2]
    off = scene.body_offset
    body = np.stack((pose[..., 0] - off * np.cos(th), pose[..., 1] - off * np.sin(th)), axis=-1)
    gidx = [scene.names.index(r) for r in robots]
    links = []
    desired = np.full(pose.shape[:2] + (2,), np.nan)
    for i, g in enumerate(gidx):
        p = scene.parent[g]
        if p < 0 or scene.names[p] not in robots:
            continue
        j = robots.index(scene.names[p])
        links.append((i, j))
        desired[:, i] = reference_position(pose[:, j], scene.front_distance, scene.separation_d[g],
                                           scene.bearing_d[g])
    reference = None
    root = scene.names[0]
    if root in robots:
        r = robots.index(root)
        e = np.asarray(history.ref_error, float)[si]                # (K, 3) in the root's frame
        q = pose[:, r]
        c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
        ax_ = q[:, 0] - scene.front_distance * c
        ay_ = q[:, 1] - scene.front_distance * s
        reference = np.stack((ax_ + c * e[:, 0] - s * e[:, 1], ay_ + s * e[:, 0] + c * e[:, 1],
                              q[:, 2] + e[:, 2]), axis=-1)
    cols = history.follower_columns()
    obs = scene.obstacles
    return EpisodeFrames(
        t=times, sample=si, pose_sample=pi, robots=robots, followers=tuple(history.followers),
        links=tuple(links), pose=pose, body_center=body, desired=desired, reference=reference,
        separation_error=np.asarray(history.separation_error, float)[si][:, cols],
        bearing_error=np.asarray(history.bearing_error, float)[si][:, cols],
        collision=np.asarray(history.collision, bool)[si],
        circles=circle_positions(obs, times), circle_radius=np.asarray(obs.radius, float),
        walls=np.asarray(obs.walls, float), body_radius=scene.body_radius,
    )


@dataclass
class AnimationResult:
    """What :func:`animate` wrote and drew.

    Attributes:
        path: the written file.
        n_frames: K; width, height: pixels; fps: playback frames per second.
        frame_times: ``(K,)`` simulation times of the frames, s.
        sample_index: ``(K,)`` drawn sample of ``history.t`` per frame.
        followers: column names of the panel arrays.
        panel_separation, panel_bearing: ``(K, F)`` the error values the live panel
            showed at each frame, read back from its drawn lines (m, rad).
        wall_time_s: seconds spent rendering and encoding.
    """

    path: str
    n_frames: int
    width: int
    height: int
    fps: float
    frame_times: np.ndarray
    sample_index: np.ndarray
    followers: tuple[str, ...]
    panel_separation: np.ndarray
    panel_bearing: np.ndarray
    wall_time_s: float


def _finite_rows(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, float).reshape(-1, a.shape[-1])
    return a[np.all(np.isfinite(a), axis=-1)]


class FormationAnimator:
    """One matplotlib figure (Agg, no pyplot) whose artists are updated in place for each frame.

    Left: the world (robots as discs with a heading stroke to their front point, formation
    links, desired slots as hollow ghost markers, trails, obstacles, the virtual
    reference, the clock). Right: the live panel, ``L_d - L`` and ``Psi_d - Psi`` of every
    follower up to the current frame.

    Args:
        frames: the sampled episode (:func:`sample_episode`).
        width, height: pixels (even numbers, >= 64).
        camera: ``"follow"`` (centred on the formation, fixed scale) or ``"path"`` (the whole path).
        trail_s: trail length (s of simulated time); ``None``: the whole past; ``"auto"``: 3 s
            with ``camera="follow"``, the whole past with ``"path"``.
        view_radius: half-width of the ``follow`` view (m); default from the formation's size.
        title: text under the clock (e.g. controller and scenario).
    """

    def __init__(self, frames: EpisodeFrames, width: int = 800, height: int = 450, camera: str = "follow",
                 trail_s: float | None | str = "auto", view_radius: float | None = None, title: str = "") -> None:
        _require_matplotlib()
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 64 or v % 2:
                raise ValueError(f"{name}: an even number of pixels >= 64, got {v!r}")
        if camera not in CAMERAS:
            raise ValueError(f"camera: one of {list(CAMERAS)}, got {camera!r}")
        if trail_s == "auto":
            trail_s = 3.0 if camera == "follow" else None
        if trail_s is not None and not (isinstance(trail_s, (int, float)) and np.isfinite(trail_s) and trail_s >= 0):
            raise ValueError(f"trail_s: a number of seconds >= 0 or None, got {trail_s!r}")
        if len(frames) == 0:
            raise ValueError("frames: at least one frame")
        self.frames = frames
        self.width, self.height = int(width), int(height)
        self.camera = camera
        self.trail_s = trail_s
        self.title = title
        self._build(view_radius)

    # ---------------------------------------------------------------- figure
    def _build(self, view_radius: float | None) -> None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection, PatchCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle, Rectangle

        fr = self.frames
        n = len(fr.robots)
        fig = Figure(figsize=(self.width / _DPI, self.height / _DPI), dpi=_DPI)
        FigureCanvasAgg(fig)
        fig.patch.set_facecolor("white")
        wfrac = 0.70
        ax = fig.add_axes((0.0, 0.0, wfrac, 1.0))
        ax.set_facecolor("white")
        ax.set_autoscale_on(False)
        ax.set_xticks([])
        ax.set_yticks([])
        for sp in ax.spines.values():
            sp.set_visible(False)
        self._aspect = self.height / (wfrac * self.width)
        self.fig, self.ax = fig, ax
        br = fr.body_radius
        colors = [robot_color(i) for i in range(n)]
        self._colors = colors
        self._grid = LineCollection([], colors="#e9e9e9", linewidths=0.6, zorder=0)
        ax.add_collection(self._grid, autolim=False)

        walls = _finite_walls(_as_points(fr.walls, 4))
        static_walls = []
        if len(walls):
            static_walls.append(ax.add_collection(PatchCollection(
                [Rectangle((w[0], w[2]), w[1] - w[0], w[3] - w[2]) for w in walls],
                facecolor=_WALL_COLOR, edgecolor=_WALL_COLOR, linewidth=0.5, zorder=1), autolim=False))
        self._obstacles = []
        for r in fr.circle_radius:
            c = Circle((0.0, 0.0), float(r), facecolor=_OBSTACLE_COLOR, edgecolor="#404040", linewidth=0.6,
                       zorder=2)
            ax.add_patch(c)
            self._obstacles.append(c)
        self._trails = LineCollection([np.zeros((0, 2))] * n, colors=colors, linewidths=1.0, alpha=0.6,
                                      zorder=3)
        ax.add_collection(self._trails, autolim=False)
        self._ref_line, = ax.plot([], [], linestyle="--", linewidth=0.8, color=_REFERENCE_COLOR, alpha=0.5,
                                  zorder=3)
        self._links = LineCollection([], colors="#8a8a8a", linewidths=0.8, linestyles=":", zorder=4)
        ax.add_collection(self._links, autolim=False)
        self._ghosts = ax.scatter(np.zeros(n), np.zeros(n), s=40, facecolors="none", edgecolors=colors,
                                  linewidths=1.1, alpha=0.9, zorder=6.5)
        self._discs = []
        for i in range(n):
            c = Circle((0.0, 0.0), br, facecolor=colors[i], edgecolor="black", linewidth=0.6, alpha=0.85,
                       zorder=5)
            ax.add_patch(c)
            self._discs.append(c)
        self._heading = LineCollection([], colors="black", linewidths=1.2, zorder=6)
        ax.add_collection(self._heading, autolim=False)
        self._fronts, = ax.plot([], [], linestyle="none", marker="o", markersize=2.6, color="black", zorder=7)
        self._ref_marker, = ax.plot([], [], linestyle="none", marker=(3, 0, 0), markersize=8,
                                    markerfacecolor="none", markeredgecolor=_REFERENCE_COLOR,
                                    markeredgewidth=1.1, zorder=8)
        self._labels = [ax.text(0.0, 0.0, name, fontsize=7, ha="left", va="bottom", zorder=9, clip_on=True)
                        for name in fr.robots]
        self._clock = ax.text(0.015, 0.985, "", transform=ax.transAxes, ha="left", va="top", fontsize=9,
                              family="monospace", zorder=10,
                              bbox=dict(facecolor="white", alpha=0.8, edgecolor="none", pad=1.5))
        # -- live error panel
        fol_cols = [fr.robots.index(f) for f in fr.followers]
        self._panel_axes = []
        self._panel_lines: list[list] = []
        x0, x1 = float(fr.t[0]), float(fr.t[-1])
        for row, (data, label) in enumerate(((fr.separation_error, "L_d - L (m)"),
                                             (fr.bearing_error, "Psi_d - Psi (rad)"))):
            pa = fig.add_axes((wfrac + 0.075, 0.57 - 0.47 * row, 1.0 - wfrac - 0.095, 0.36))
            pa.set_xlim(x0, x1 if x1 > x0 else x0 + 1e-3)
            fin = np.abs(data[np.isfinite(data)])
            lim = max(float(fin.max()) * 1.15, 1e-3) if fin.size else 1.0
            pa.set_ylim(-lim, lim)
            pa.axhline(0.0, color="#bbbbbb", linewidth=0.6, zorder=0)
            pa.set_title(label, fontsize=7, pad=2)
            pa.tick_params(labelsize=6, length=2, pad=1)
            pa.grid(True, color="#eeeeee", linewidth=0.5)
            lines = [pa.plot([], [], color=colors[c], linewidth=0.9, label=f)[0]
                     for f, c in zip(fr.followers, fol_cols)]
            self._panel_axes.append(pa)
            self._panel_lines.append(lines)
        self._panel_axes[1].set_xlabel("t (s)", fontsize=6, labelpad=1)
        if fr.followers:
            self._panel_axes[0].legend(fontsize=5.5, ncol=min(3, len(fr.followers)), loc="upper right",
                                       handlelength=1.0, columnspacing=0.6, borderpad=0.2, framealpha=0.7)
        # -- view
        centers = fr.body_center
        if self.camera == "follow":
            if view_radius is None:
                spread = [np.max(np.hypot(*(c - c.mean(axis=0)).T)) for c in (_finite_rows(x) for x in centers)
                          if len(c)]
                view_radius = 1.6 * float(np.median(spread)) + 2.0 * br + 1.0 if spread else 8.0
            if not (np.isfinite(view_radius) and view_radius > 0):
                raise ValueError(f"view_radius: a positive number (m), got {view_radius!r}")
            self.view_radius = float(view_radius)
        else:  # the robots' and the reference's whole path (obstacles far from it stay out of view)
            pts = [_finite_rows(centers.reshape(-1, 2))]
            if fr.reference is not None:
                pts.append(_finite_rows(fr.reference[:, :2]))
            allp = np.concatenate(pts)
            allp = allp[np.all(np.abs(allp) < _BIG, axis=-1)]
            m = 2.0 + br
            if len(allp):
                x0, x1 = allp[:, 0].min() - m, allp[:, 0].max() + m
                y0, y1 = allp[:, 1].min() - m, allp[:, 1].max() + m
            else:
                x0, x1, y0, y1 = -10.0, 10.0, -10.0, 10.0
            hx = max(0.5 * (x1 - x0), 0.5 * (y1 - y0) / self._aspect)
            cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
            ax.set_xlim(cx - hx, cx + hx)
            ax.set_ylim(cy - hx * self._aspect, cy + hx * self._aspect)
            self.view_radius = hx
        self._center = None
        # -- blitting: everything that moves is 'animated' and drawn over a cached background
        self._world_artists = sorted(
            [self._grid, *static_walls, *self._obstacles, self._trails, self._ref_line, self._links, self._ghosts,
             *self._discs, self._heading, self._fronts, self._ref_marker, *self._labels, self._clock],
            key=lambda a: a.get_zorder())
        for a in self._world_artists:
            a.set_animated(True)
        for lines in self._panel_lines:
            for line in lines:
                line.set_animated(True)
        fig.canvas.draw()
        self._background = fig.canvas.copy_from_bbox(fig.bbox)

    # ---------------------------------------------------------------- frames
    def draw(self, k: int) -> None:
        """Update every artist to frame ``k`` (no figure or artist is created)."""
        self.update(k)
        canvas = self.fig.canvas
        canvas.restore_region(self._background)
        for a in self._world_artists:
            self.ax.draw_artist(a)
        for pa, lines in zip(self._panel_axes, self._panel_lines):
            for line in lines:
                pa.draw_artist(line)

    def _grid_segments(self) -> list:
        x0, x1 = self.ax.get_xlim()
        y0, y1 = self.ax.get_ylim()
        raw = (x1 - x0) / 10.0
        step = next((s for s in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0) if s >= raw), raw)
        xs = np.arange(np.ceil(x0 / step), np.floor(x1 / step) + 1) * step
        ys = np.arange(np.ceil(y0 / step), np.floor(y1 / step) + 1) * step
        return [((x, y0), (x, y1)) for x in xs] + [((x0, y), (x1, y)) for y in ys]

    @property
    def animated_artists(self) -> list:
        """The artists that change from frame to frame (the world's, then the panels' lines): what
        :meth:`draw` blits over the static background."""
        return self._world_artists + [line for lines in self._panel_lines for line in lines]

    def update(self, k: int) -> None:
        """Set every artist to frame ``k`` without drawing anything (:meth:`draw` = this + a blit)."""
        fr = self.frames
        n = len(fr.robots)
        t = float(fr.t[k])
        pose = fr.pose[k]
        cen = fr.body_center[k]
        ok = np.all(np.isfinite(cen), axis=-1) & np.all(np.abs(cen) < _BIG, axis=-1)
        if self.camera == "follow":
            if np.any(ok):
                self._center = cen[ok].mean(axis=0)
            cx, cy = self._center if self._center is not None else (0.0, 0.0)
            hx = self.view_radius
            self.ax.set_xlim(cx - hx, cx + hx)
            self.ax.set_ylim(cy - hx * self._aspect, cy + hx * self._aspect)
        if self._center is None or self.camera == "follow" or k == 0:
            self._grid.set_segments(self._grid_segments())
        for c, xy in zip(self._obstacles, fr.circles[k]):
            c.set_center((float(xy[0]), float(xy[1])))
        lo = 0 if self.trail_s is None else int(np.searchsorted(fr.t, t - self.trail_s - 1e-9))
        self._trails.set_segments([fr.pose[lo:k + 1, i, :2] for i in range(n)])
        if fr.reference is not None:
            self._ref_line.set_data(fr.reference[lo:k + 1, 0], fr.reference[lo:k + 1, 1])
            r = fr.reference[k]
            self._ref_marker.set_data([r[0]], [r[1]])
            self._ref_marker.set_marker((3, 0, float(np.degrees(r[2])) - 90.0))
        self._links.set_segments([(pose[i, :2], pose[j, :2]) for i, j in fr.links])
        des = fr.desired[k]
        self._ghosts.set_offsets(np.where(np.isfinite(des), des, 1e9))
        coll = fr.collision[k]
        br = fr.body_radius
        heads = []
        for i, d in enumerate(self._discs):
            visible = bool(ok[i])
            d.set_visible(visible)
            self._labels[i].set_visible(visible)
            if not visible:
                continue
            d.set_center((float(cen[i, 0]), float(cen[i, 1])))
            d.set_edgecolor(_COLLIDED_COLOR if coll[i] else "black")
            d.set_linewidth(2.0 if coll[i] else 0.6)
            th = pose[i, 2]
            heads.append((cen[i], cen[i] + 1.25 * br * np.array([np.cos(th), np.sin(th)])))
            self._labels[i].set_position((float(cen[i, 0] + 0.8 * br), float(cen[i, 1] + 0.8 * br)))
        self._heading.set_segments(heads)
        self._fronts.set_data(pose[ok, 0], pose[ok, 1])
        ncol = int(np.count_nonzero(coll))
        self._clock.set_text(f"t = {t:6.2f} s" + (f"   collisions: {ncol}" if ncol else "")
                             + (f"\n{self.title}" if self.title else ""))
        tt = fr.t[:k + 1]
        for lines, data in zip(self._panel_lines, (fr.separation_error, fr.bearing_error)):
            for f, line in enumerate(lines):
                line.set_data(tt, data[:k + 1, f])

    def panel_values(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F,)`` separation and bearing errors at the current frame, read back from the panel's lines."""
        out = []
        for lines in self._panel_lines:
            out.append(np.array([float(np.asarray(line.get_ydata())[-1]) for line in lines]))
        return out[0], out[1]

    def rgba(self) -> np.ndarray:
        """The frame last drawn by :meth:`draw`, ``(height, width, 4)`` uint8 (a view of the canvas)."""
        return np.asarray(self.fig.canvas.buffer_rgba())

    def rgb(self) -> np.ndarray:
        """The frame last drawn by :meth:`draw` as a ``(height, width, 3)`` uint8 copy."""
        return self.rgba()[..., :3].copy()


def _writer(fmt: str, fps: float):
    """A matplotlib animation writer for ``fmt`` whose :meth:`grab_rgba` takes the blitted canvas
    buffer (``savefig`` would re-render the whole figure for every frame)."""
    from matplotlib import animation

    if fmt == ".gif":
        from PIL import Image

        class _BlitPillowWriter(animation.PillowWriter):
            """Pillow GIF writer; frames are kept as 256-colour palette images (a third of the memory)."""

            def grab_rgba(self, rgba: np.ndarray) -> None:
                h, w = rgba.shape[:2]
                im = Image.frombuffer("RGBA", (w, h), np.ascontiguousarray(rgba).tobytes(), "raw", "RGBA", 0, 1)
                self._frames.append(im.convert("RGB").quantize(colors=255, method=Image.Quantize.FASTOCTREE))

        return _BlitPillowWriter(fps=fps)

    class _BlitFFMpegWriter(animation.FFMpegWriter):
        """ffmpeg (H.264, yuv420p) fed with raw RGBA frames through its pipe."""

        def grab_rgba(self, rgba: np.ndarray) -> None:
            self._proc.stdin.write(np.ascontiguousarray(rgba).tobytes())

    w = _BlitFFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-crf", "23"])
    w.frame_format = "rgba"
    return w


def animate(
    history,
    path: str,
    scenario: Any,
    *,
    fps: float = 30.0,
    speed: float = 1.0,
    camera: str = "follow",
    t_start: float | None = None,
    t_end: float | None = None,
    width: int = 800,
    height: int = 450,
    trail_s: float | None | str = "auto",
    view_radius: float | None = None,
    title: str = "",
    progress: Any = None,
) -> AnimationResult:
    """Write a video (``.mp4``) or GIF (``.gif``) of a recorded episode.

    Frame ``k`` shows the sample of ``history`` nearest to ``t_start + k * speed / fps``
    (:func:`frame_times`, :func:`sample_episode`); nothing is re-simulated, so the
    episode should be recorded with poses at least as often as the frames
    (``evaluate(..., pose_stride=1)`` or a stride of at most ``speed / (fps * dt_control)``).

    Args:
        history: an :class:`~rise_formation_env.bench.metrics.EpisodeHistory` (e.g.
            ``evaluate(...).histories[i]``).
        path: output file; the suffix picks the writer: ``.gif`` (Pillow) or ``.mp4``
            (ffmpeg from ``imageio-ffmpeg``; both in the ``video`` extra).
        scenario: the scenario the history was recorded on (name, ``ScenarioConfig``, env or
            :class:`AnimationScene`; pass the same overrides via a config).
        fps: playback frames per second; speed: simulated seconds per playback second.
        camera: ``"follow"`` or ``"path"``.
        t_start, t_end: simulated interval to show (s), default the whole run.
        width, height: pixels (even); trail_s, view_radius, title: see :class:`FormationAnimator`.
        progress: optional ``progress(done_frames, total_frames, label)``.

    Returns:
        :class:`AnimationResult` (frame times, the panel's drawn values per frame).

    Raises:
        ImportError: the ``video`` extra is missing (the message says ``pip install "rise-formation-env[video]"``).
        ValueError: bad arguments (named).
    """
    import os
    import time as _time

    fmt = os.path.splitext(str(path))[1].lower()
    if fmt not in VIDEO_FORMATS:
        raise ValueError(f"path: a file ending in one of {list(VIDEO_FORMATS)}, got {str(path)!r}")
    ffmpeg = require_video(fmt)
    _require_matplotlib()
    import matplotlib

    t0 = _time.perf_counter()
    scene = scene_of(scenario)
    times = frame_times(history, fps=fps, speed=speed, t_start=t_start, t_end=t_end)
    frames = sample_episode(history, scene, times)
    anim = FormationAnimator(frames, width=width, height=height, camera=camera, trail_s=trail_s,
                             view_radius=view_radius, title=title)
    K, F = len(frames), len(frames.followers)
    sep, brg = np.zeros((K, F)), np.zeros((K, F))
    rc = {"animation.ffmpeg_path": ffmpeg.get_ffmpeg_exe()} if ffmpeg is not None else {}
    parent = os.path.dirname(os.path.abspath(str(path)))
    os.makedirs(parent, exist_ok=True)
    with matplotlib.rc_context(rc):
        writer = _writer(fmt, fps)
        with writer.saving(anim.fig, str(path), dpi=_DPI):
            for k in range(K):
                anim.draw(k)
                sep[k], brg[k] = anim.panel_values()
                writer.grab_rgba(anim.rgba())
                if progress is not None and (k % 25 == 0 or k == K - 1):
                    progress(k + 1, K, f"video {os.path.basename(str(path))}")
    return AnimationResult(path=str(path), n_frames=K, width=anim.width, height=anim.height, fps=float(fps),
                           frame_times=times, sample_index=frames.sample, followers=frames.followers,
                           panel_separation=sep, panel_bearing=brg, wall_time_s=_time.perf_counter() - t0)
