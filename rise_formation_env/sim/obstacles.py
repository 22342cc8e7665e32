"""Obstacles and obstacle sensing (Section III, Fig. 3, eqs. 37-46).

The obstacle-avoidance law of Section III needs, for every follower ``j``, the
distance ``s_j`` from the centre of the robot to the *nearest edge* of the
closest obstacle and the relative angle ``theta_js`` of that edge (Fig. 3);
both enter eq. (37) and, through the estimate of ``s_j``'s rate, eqs. (41) and
(44). This module supplies those measurements from a static description of the
world:

* circular obstacles, either fixed, moving with a constant velocity, or moving
  at constant speed along a polyline (back and forth, or around a closed loop);
  the paper's kinematic obstacle model ``x_o' = v_o cos theta_o``,
  ``y_o' = v_o sin theta_o`` (Section III) with piecewise-constant ``v_o``,
  ``theta_o``;
* axis-aligned rectangular walls;
* the other robots, which count as obstacles (Section III, "by considering
  neighboring robots as obstacles"), as discs of radius ``body_radius``
  (MODEL.md: 0.35 m, centred 0.2 m behind the front point; the caller computes
  the disc centres).

Obstacle positions are closed-form functions of time: there is no obstacle
state, so any environment can be reset or evaluated at any time.

Everything that runs per step is a pure, vectorised numpy function over
arbitrary leading batch dimensions (``(..., n_robots, k)``, ``num_envs``
first); there is no Python loop over environments or robots and no
``@``/``einsum``/BLAS, so the result for one environment is bit-identical
whatever the batch size. Units are SI (m, s, rad).

Typical use::

    arrs = compile_obstacles(field)                 # once, from the config
    pos = circle_positions(arrs, t)                 # (E, M, 2)
    obs = nearest_obstacle(centres, theta, 0.35, pos, arrs)
    s_j, theta_js = obs.distance, obs.angle         # inputs of eq. (37)

The robot-robot part of :func:`nearest_obstacle` is an O(N^2) pairwise
reference implementation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from typing import NamedTuple

import numpy as np

from .elementwise import atan2, clip, jitable, select, wrap_angle

__all__ = [
    "circle_edge",
    "wall_edge",
    "sensed_reading",
    "path_arc",
    "path_point",
    "CircleObstacle",
    "Wall",
    "ObstacleField",
    "ObstacleArrays",
    "NearestObstacle",
    "compile_obstacles",
    "circle_positions",
    "circle_velocities",
    "nearest_obstacle",
]

PATH_MODES = ("pingpong", "loop")
#: ``obstacles.sensing`` modes and the largest ``obstacles.k``
SENSING_MODES = ("nearest", "k_nearest")
K_MAX = 64


# ---------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------


def _is_real(x: object) -> bool:
    return isinstance(x, (Real, np.floating, np.integer)) and not isinstance(x, (bool, np.bool_))


def _finite(name: str, value: object, allowed: str) -> float:
    if not _is_real(value) or not math.isfinite(float(value)):
        raise ValueError(f"{name}: {allowed}, got {value!r}")
    return float(value)


def _point(name: str, value: object, allowed: str = "2 finite numbers (m)") -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ValueError(f"{name}: {allowed}, got {value!r}")
    return (_finite(name, value[0], allowed), _finite(name, value[1], allowed))


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class CircleObstacle:
    """A circular obstacle, fixed or moving (Section III, Fig. 3).

    Motion is one of
      * constant velocity (``path`` empty): ``c(t) = center + velocity * t``;
        ``velocity = (0, 0)`` is a fixed obstacle;
      * along a polyline (``path`` non-empty) at constant ``speed``, starting at
        ``path[0]`` at ``t = 0``; ``"pingpong"`` runs ``path[0] -> path[-1]`` and
        back, ``"loop"`` runs the closed polyline ``path[0] -> ... -> path[-1]
        -> path[0]`` (the closing segment is implied; repeating ``path[0]`` at
        the end is allowed).

    Attributes:
        center: initial centre ``(x, y)``, m, finite. With a path it must equal
            ``path[0]``.
        radius: m, > 0.
        velocity: constant velocity ``(v_x, v_y)``, m/s, finite; only with an
            empty ``path`` (must be ``(0, 0)`` otherwise).
        path: polyline waypoints ``((x0, y0), (x1, y1), ...)``, m, finite;
            empty, or >= 2 points with a total length > 0.
        speed: speed along ``path``, m/s, >= 0; must be 0 without a path.
        path_mode: ``"pingpong"`` (back and forth) or ``"loop"`` (closed).
    """

    center: tuple[float, float]
    radius: float
    velocity: tuple[float, float] = (0.0, 0.0)
    path: tuple[tuple[float, float], ...] = ()
    speed: float = 0.0
    path_mode: str = "pingpong"

    def __post_init__(self) -> None:
        center = _point("center", self.center)
        radius = _finite("radius", self.radius, "> 0 m")
        if radius <= 0:
            raise ValueError(f"radius: > 0 m, got {self.radius!r}")
        velocity = _point("velocity", self.velocity, "2 finite numbers (m/s)")
        if not isinstance(self.path, (tuple, list)):
            raise ValueError(f"path: a list of (x, y) waypoints in m, got {self.path!r}")
        path = tuple(_point("path", p, "(x, y) waypoints of 2 finite numbers (m)") for p in self.path)
        speed = _finite("speed", self.speed, ">= 0 m/s")
        if speed < 0:
            raise ValueError(f"speed: >= 0 m/s, got {self.speed!r}")
        if self.path_mode not in PATH_MODES:
            raise ValueError(f"path_mode: 'pingpong' or 'loop', got {self.path_mode!r}")
        if path:
            if len(path) < 2:
                raise ValueError(f"path: empty or at least 2 waypoints, got {self.path!r}")
            if _polyline_length(path, self.path_mode == "loop") <= 0:
                raise ValueError(f"path: total length > 0 m, got {self.path!r}")
            if center != path[0]:
                raise ValueError(
                    f"center: must equal path[0] = {path[0]} when a path is given, got {self.center!r}"
                )
            if velocity != (0.0, 0.0):
                raise ValueError(
                    "velocity: (0, 0) when a path is given (the obstacle moves along the "
                    f"path at `speed`), got {self.velocity!r}"
                )
        elif speed != 0:
            raise ValueError(f"speed: 0 without a path (use velocity), got {self.speed!r}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", radius)
        object.__setattr__(self, "velocity", velocity)
        object.__setattr__(self, "path", path)
        object.__setattr__(self, "speed", speed)


@dataclass(frozen=True)
class Wall:
    """An axis-aligned rectangular wall (solid box).

    Attributes:
        xmin: left edge, m, finite.
        xmax: right edge, m, finite, > xmin.
        ymin: bottom edge, m, finite.
        ymax: top edge, m, finite, > ymin.
    """

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    def __post_init__(self) -> None:
        vals = {}
        for name in ("xmin", "xmax", "ymin", "ymax"):
            vals[name] = _finite(name, getattr(self, name), "a finite number (m)")
            object.__setattr__(self, name, vals[name])
        if not vals["xmax"] > vals["xmin"]:
            raise ValueError(f"xmax: > xmin = {vals['xmin']} m, got {self.xmax!r}")
        if not vals["ymax"] > vals["ymin"]:
            raise ValueError(f"ymax: > ymin = {vals['ymin']} m, got {self.ymax!r}")


@dataclass(frozen=True)
class ObstacleField:
    """All obstacles of a scenario and the sensing parameters (Section III).

    Attributes:
        circles: circular obstacles (:class:`CircleObstacle`).
        walls: axis-aligned rectangles (:class:`Wall`).
        robots_as_obstacles: whether the other robots' discs count as obstacles
            for ``s_j``/``theta_js`` (Section III; the paper's default, True).
        sensing_range: m, > 0: obstacles whose edge is farther than this are not
            sensed; if nothing is sensed, ``s_j = sensing_range``.
        min_distance: floor of ``s_j``, m, in (0, sensing_range) (MODEL.md: 0.05);
            keeps ``1/s_j`` of eq. (37) finite.
        sensing: ``"nearest"`` (the paper's ``s_j``/``theta_js`` only, the
            default) or ``"k_nearest"`` (also the ``k`` nearest obstacle points
            and the ``k`` nearest robots, in separate observation channels:
            :mod:`rise_formation_env.sim.knn_sensing`; not in the paper).
        k: points per ``k_nearest`` channel, an integer in [1, 64] (default 4);
            unused with ``"nearest"``.
    """

    circles: tuple[CircleObstacle, ...] = ()
    walls: tuple[Wall, ...] = ()
    robots_as_obstacles: bool = True
    sensing_range: float = 5.0
    min_distance: float = 0.05
    sensing: str = "nearest"
    k: int = 4

    def __post_init__(self) -> None:
        if not isinstance(self.circles, (tuple, list)) or not all(
            isinstance(c, CircleObstacle) for c in self.circles
        ):
            raise ValueError(f"circles: a list of CircleObstacle, got {self.circles!r}")
        if not isinstance(self.walls, (tuple, list)) or not all(isinstance(w, Wall) for w in self.walls):
            raise ValueError(f"walls: a list of Wall, got {self.walls!r}")
        if not isinstance(self.robots_as_obstacles, (bool, np.bool_)):
            raise ValueError(f"robots_as_obstacles: true or false, got {self.robots_as_obstacles!r}")
        rng = _finite("sensing_range", self.sensing_range, "> 0 m")
        if rng <= 0:
            raise ValueError(f"sensing_range: > 0 m, got {self.sensing_range!r}")
        md = _finite("min_distance", self.min_distance, f"in (0, sensing_range = {rng}) m")
        if not 0 < md < rng:
            raise ValueError(f"min_distance: in (0, sensing_range = {rng}) m, got {self.min_distance!r}")
        if self.sensing not in SENSING_MODES:
            raise ValueError(f"sensing: one of {list(SENSING_MODES)}, got {self.sensing!r}")
        if isinstance(self.k, (bool, np.bool_)) or not isinstance(self.k, (int, np.integer)) \
                or not 1 <= self.k <= K_MAX:
            raise ValueError(f"k: an integer in [1, {K_MAX}], got {self.k!r}")
        object.__setattr__(self, "k", int(self.k))
        object.__setattr__(self, "circles", tuple(self.circles))
        object.__setattr__(self, "walls", tuple(self.walls))
        object.__setattr__(self, "robots_as_obstacles", bool(self.robots_as_obstacles))
        object.__setattr__(self, "sensing_range", rng)
        object.__setattr__(self, "min_distance", md)


def _polyline_length(points: tuple[tuple[float, float], ...], closed: bool) -> float:
    pts = list(points) + ([points[0]] if closed else [])
    return float(sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts[:-1], pts[1:])))


# ---------------------------------------------------------------------------
# Compiled arrays
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ObstacleArrays:
    """Read-only numpy arrays compiled once from an :class:`ObstacleField`.

    ``M`` circles, ``W`` walls, ``P >= 2`` padded path points. Obstacles
    without a path have ``has_path = False`` and dummy path data.

    Attributes:
        centre0: (M, 2) initial centres, m.
        radius: (M,) radii, m.
        velocity: (M, 2) constant velocities, m/s (zero for path obstacles).
        (A core with randomised obstacle layouts holds per-environment
        ``centre0`` (E, M, 2), ``velocity`` (E, M, 2) and ``radius`` (E, M), an
        unused slot having radius ``-inf``; the path arrays stay per circle.)
        has_path: (M,) bool, the obstacle follows ``path_points``.
        loop: (M,) bool, closed path (``"loop"``) rather than ``"pingpong"``.
        path_points: (M, P, 2) waypoints, m; for loops the closing point
            ``path[0]`` is appended; padded by repeating the last point.
        path_cum: (M, P) cumulative arc length at each waypoint, m; ``+inf`` in
            the padding.
        path_seg_len: (M, P-1) segment lengths, m (0 in the padding).
        path_seg_dir: (M, P-1, 2) unit direction of each segment (0 for
            zero-length segments and the padding).
        path_n_points: (M,) int64 number of real (compiled) waypoints, >= 2.
        path_length: (M,) total length of the compiled polyline, m.
        path_period: (M,) arc length of one cycle, m (``path_length`` for a
            loop, ``2 path_length`` for pingpong, 1 for obstacles without path).
        speed: (M,) speed along the path, m/s.
        walls: (W, 4) rectangles as ``(xmin, xmax, ymin, ymax)``, m.
        robots_as_obstacles: other robots count as obstacles.
        sensing_range: m.
        min_distance: floor of ``s_j``, m.
    """

    centre0: np.ndarray
    radius: np.ndarray
    velocity: np.ndarray
    has_path: np.ndarray
    loop: np.ndarray
    path_points: np.ndarray
    path_cum: np.ndarray
    path_seg_len: np.ndarray
    path_seg_dir: np.ndarray
    path_n_points: np.ndarray
    path_length: np.ndarray
    path_period: np.ndarray
    speed: np.ndarray
    walls: np.ndarray
    robots_as_obstacles: bool
    sensing_range: float
    min_distance: float

    @property
    def n_circles(self) -> int:
        """Number of circular obstacles ``M`` (per-environment arrays: ``radius`` ``(E, M)``)."""
        return int(self.radius.shape[-1])

    @property
    def n_walls(self) -> int:
        """Number of walls ``W``."""
        return int(self.walls.shape[0])


def compile_obstacles(field: ObstacleField) -> ObstacleArrays:
    """Build the :class:`ObstacleArrays` of ``field`` (once per scenario).

    Args:
        field: the validated obstacle configuration.

    Returns:
        Read-only arrays; ``M = len(field.circles)`` and ``W = len(field.walls)``
        may be 0.
    """
    circles = field.circles
    m = len(circles)
    polylines = []
    for c in circles:
        if c.path:
            pts = list(c.path)
            if c.path_mode == "loop" and pts[-1] != pts[0]:
                pts.append(pts[0])
        else:
            pts = [c.center, c.center]
        polylines.append(pts)
    p = max([2] + [len(pl) for pl in polylines])

    points = np.zeros((m, p, 2))
    cum = np.full((m, p), np.inf)
    seg_len = np.zeros((m, p - 1))
    seg_dir = np.zeros((m, p - 1, 2))
    n_points = np.zeros(m, dtype=np.int64)
    length = np.zeros(m)
    period = np.ones(m)
    for k, (c, pts) in enumerate(zip(circles, polylines)):
        n = len(pts)
        n_points[k] = n
        points[k, :n] = pts
        points[k, n:] = pts[-1]
        s = 0.0
        cum[k, 0] = 0.0
        for i in range(n - 1):
            dx, dy = pts[i + 1][0] - pts[i][0], pts[i + 1][1] - pts[i][1]
            ln = math.hypot(dx, dy)
            seg_len[k, i] = ln
            if ln > 0:
                seg_dir[k, i] = (dx / ln, dy / ln)
            s += ln
            cum[k, i + 1] = s
        length[k] = s
        if c.path:
            period[k] = s if c.path_mode == "loop" else 2.0 * s

    def ro(a: np.ndarray) -> np.ndarray:
        a = np.ascontiguousarray(a)
        a.setflags(write=False)
        return a

    return ObstacleArrays(
        centre0=ro(np.array([c.center for c in circles], dtype=float).reshape(m, 2)),
        radius=ro(np.array([c.radius for c in circles], dtype=float).reshape(m)),
        velocity=ro(np.array([c.velocity for c in circles], dtype=float).reshape(m, 2)),
        has_path=ro(np.array([bool(c.path) for c in circles], dtype=bool).reshape(m)),
        loop=ro(np.array([c.path_mode == "loop" for c in circles], dtype=bool).reshape(m)),
        path_points=ro(points),
        path_cum=ro(cum),
        path_seg_len=ro(seg_len),
        path_seg_dir=ro(seg_dir),
        path_n_points=ro(n_points),
        path_length=ro(length),
        path_period=ro(period),
        speed=ro(np.array([c.speed for c in circles], dtype=float).reshape(m)),
        walls=ro(np.array([(w.xmin, w.xmax, w.ymin, w.ymax) for w in field.walls], dtype=float).reshape(-1, 4)),
        robots_as_obstacles=field.robots_as_obstacles,
        sensing_range=field.sensing_range,
        min_distance=field.min_distance,
    )


# ---------------------------------------------------------------------------
# Kinematics of the obstacles (closed form in t)
# ---------------------------------------------------------------------------


def _path_state(arrs: ObstacleArrays, t: np.ndarray):
    """Position and velocity on the path of every circle at times ``t``.

    ``t`` (...,) -> positions (..., M, 2), velocities (..., M, 2). Circles
    without a path yield ``path_points[:, 0]`` and zero velocity.
    """
    m = arrs.n_circles
    tt = np.asarray(t, dtype=float)[..., None]                      # (..., 1)
    length = arrs.path_length                                       # (M,)
    s_raw = np.mod(arrs.speed * tt, arrs.path_period)               # (..., M) in [0, period)
    back, s = path_arc(s_raw, length, arrs.loop)                    # (..., M): pingpong return leg, arc length
    cum_next = arrs.path_cum[:, 1:]                                 # (M, P-1), +inf padded
    # Segment containing s; right derivative in the direction of travel, so at
    # a waypoint the forward leg takes the next segment, the return leg the previous.
    seg_fwd = np.count_nonzero(cum_next <= s[..., None], axis=-1)
    seg_bwd = np.count_nonzero(cum_next < s[..., None], axis=-1)
    seg = np.clip(np.where(back, seg_bwd, seg_fwd), 0, arrs.path_n_points - 2)  # (..., M)
    rows = np.arange(m)
    p0 = arrs.path_points[rows, seg]                                # (..., M, 2)
    cum0 = arrs.path_cum[rows, seg]                                 # (..., M)
    d = arrs.path_seg_dir[rows, seg]                                # (..., M, 2)
    pos = np.stack(path_point(s, cum0, p0[..., 0], p0[..., 1], d[..., 0], d[..., 1]), axis=-1)
    sign = np.where(back, -1.0, 1.0) * arrs.speed                   # (..., M)
    vel = sign[..., None] * d
    return pos, vel


def circle_positions(arrs: ObstacleArrays, t: np.ndarray) -> np.ndarray:
    """Centres of all circular obstacles at times ``t`` (Section III model).

    Constant-velocity circles: ``c(t) = centre0 + velocity t``. Path circles
    move at ``speed`` along their polyline from ``path[0]`` at ``t = 0``
    (pingpong: reflect at the ends; loop: wrap around), arc length
    ``s(t) = speed t`` modulo the cycle.

    Args:
        arrs: compiled obstacles (``M`` circles; ``M`` may be 0).
        t: (...,) simulation times in s, typically (E,) one per environment.

    Returns:
        (..., M, 2) centres in m.
    """
    tt = np.asarray(t, dtype=float)
    if arrs.n_circles == 0:
        return np.zeros(tt.shape + (0, 2))
    lin = arrs.centre0 + arrs.velocity * tt[..., None, None]
    pos, _ = _path_state(arrs, tt)
    return np.where(arrs.has_path[:, None], pos, lin)


def circle_velocities(arrs: ObstacleArrays, t: np.ndarray) -> np.ndarray:
    """Velocities ``(x_o', y_o')`` of all circular obstacles at times ``t``.

    Section III's obstacle model ``x_o' = v_o cos theta_o``, ``y_o' = v_o sin
    theta_o``. For path obstacles the velocity is piecewise constant; at a
    waypoint or a pingpong turning point the right derivative (the velocity of
    the segment about to be travelled) is returned. The controllers of the
    paper do not see this (``v_o``, ``theta_o`` are unavailable); it is for
    rendering, metrics and tests.

    Args:
        arrs: compiled obstacles.
        t: (...,) times in s.

    Returns:
        (..., M, 2) velocities in m/s.
    """
    tt = np.asarray(t, dtype=float)
    if arrs.n_circles == 0:
        return np.zeros(tt.shape + (0, 2))
    lin = np.broadcast_to(arrs.velocity, tt.shape + arrs.velocity.shape[-2:])
    _, vel = _path_state(arrs, tt)
    return np.where(arrs.has_path[:, None], vel, lin)


# ---------------------------------------------------------------------------
# Sensing
# ---------------------------------------------------------------------------


class NearestObstacle(NamedTuple):
    """What each robot senses of its nearest obstacle (Section III, Fig. 3).

    All arrays have the shape (..., N) of the robots.

    Attributes:
        distance: ``s_j``, m: disc centre to the nearest obstacle edge, floored
            at ``min_distance``; ``sensing_range`` if nothing is in range.
        angle: ``theta_js``, rad, in [-pi, pi]: bearing of the nearest edge
            from the robot heading, counter-clockwise positive; 0 if nothing
            is sensed.
        index: int64: ``0..M-1`` circle, ``M..M+W-1`` wall, ``M+W+k`` robot
            ``k``; -1 if nothing is sensed.
        clearance_obstacles: m, gap between the robot's disc and the nearest
            circle/wall (negative = penetration), unfloored, uncapped; +inf
            without circles and walls.
        clearance_robots: m, gap between the robot's disc and the nearest other
            robot's disc; +inf with a single robot.
        collision: bool, ``min(clearance_obstacles, clearance_robots) <= 0``.
    """

    distance: np.ndarray
    angle: np.ndarray
    index: np.ndarray
    clearance_obstacles: np.ndarray
    clearance_robots: np.ndarray
    collision: np.ndarray


# Inward normals of the sides (left, right, bottom, top) of a wall.
@jitable
def circle_edge(px, py, cx, cy, radius):
    """Edge distance ``|c - p| - radius`` (m) from ``p`` to a circle and the vector ``c - p``; element-wise."""
    vx, vy = cx - px, cy - py
    return np.sqrt(vx * vx + vy * vy) - radius, vx, vy


@jitable
def wall_edge(px, py, xmin, xmax, ymin, ymax):
    """Signed distance (m) from ``p`` to an axis-aligned rectangle and the direction it decreases in.

    Outside: ``|o|`` and ``o = clip(p, box) - p``. Inside (``o = 0``): minus the
    depth to the nearest side (first of left, right, bottom, top on ties) and
    that side's inward normal. Element-wise.
    """
    ox = clip(px, xmin, xmax) - px
    oy = clip(py, ymin, ymax) - py
    inside = (ox == 0.0) & (oy == 0.0)
    s0, s1, s2, s3 = px - xmin, xmax - px, py - ymin, ymax - py
    depth, nx, ny = s0, 1.0, 0.0
    b = s1 < depth
    depth, nx, ny = select(b, s1, depth), select(b, -1.0, nx), select(b, 0.0, ny)
    b = s2 < depth
    depth, nx, ny = select(b, s2, depth), select(b, 0.0, nx), select(b, 1.0, ny)
    b = s3 < depth
    depth, nx, ny = select(b, s3, depth), select(b, 0.0, nx), select(b, -1.0, ny)
    return (select(inside, -depth, np.sqrt(ox * ox + oy * oy)), select(inside, nx, ox), select(inside, ny, oy))


@jitable
def sensed_reading(edge, vx, vy, heading, sensing_range, min_distance):
    """``(s_j, theta_js)`` of the nearest edge (Fig. 3): within range ``(max(edge, min_distance),
    wrap(atan2(v) - heading))``, else ``(sensing_range, 0)``; element-wise (m, rad); ``atan2``:
    :func:`.elementwise.atan2`."""
    sensed = edge <= sensing_range
    return (select(sensed, np.maximum(edge, min_distance), sensing_range),
            select(sensed, wrap_angle(atan2(vy, vx) - heading), 0.0))


@jitable
def path_arc(s_raw, length, loop):
    """Arc length along a path polyline of ``length`` m at the raw path parameter ``s_raw`` in
    ``[0, period)`` (``speed t`` modulo the period): a ping-pong path (``loop`` false) comes back
    after ``length``. Returns ``(back, s)``: on the return leg, and ``s`` in ``[0, length]`` (m).
    Element-wise."""
    back = np.logical_not(loop) & (s_raw >= length)
    return back, clip(select(back, 2.0 * length - s_raw, s_raw), 0.0, length)


@jitable
def path_point(s, cum0, p0x, p0y, dx, dy):
    """Position (m) at arc length ``s`` (:func:`path_arc`) on the path segment that starts at ``p0`` at
    cumulative length ``cum0``, with unit direction ``d``. Element-wise."""
    ds = s - cum0
    return p0x + ds * dx, p0y + ds * dy


def nearest_obstacle(
    body_centers: np.ndarray,
    headings: np.ndarray,
    body_radius: float | np.ndarray,
    circle_pos: np.ndarray,
    arrs: ObstacleArrays,
) -> NearestObstacle:
    """Sense the nearest obstacle edge of every robot: ``s_j``, ``theta_js`` (Fig. 3).

    Candidates are, in index order, the circles (edge distance ``|p - c| - r``),
    the walls (signed distance from the point to the rectangle, negative
    inside) and, if ``arrs.robots_as_obstacles``, the other robots' discs
    (``|p - p_k| - body_radius_k``; a robot never senses itself). The smallest
    edge distance wins, ties to the lowest index. It is sensed if it is
    ``<= sensing_range``; then ``s_j = max(edge distance, min_distance)``
    (MODEL.md), otherwise ``s_j = sensing_range``, ``theta_js = 0``,
    ``index = -1``. ``s_j`` and ``theta_js`` feed eq. (37); the rate estimate
    of eq. (41) is the caller's (backward difference of ``s_j``).

    ``theta_js`` is the bearing, relative to the heading and wrapped to
    ``[-pi, pi]``, of the direction in which the edge distance decreases
    fastest: toward the nearest edge point when outside the obstacle; when
    the disc centre is inside it (penetration), toward the circle's centre or
    along the inward normal of the wall's nearest side, so the bearing does not
    flip when the edge is crossed. (A centre exactly on a circle's centre gives
    the world direction 0.)

    Args:
        body_centers: (..., N, 2) robot disc centres, m (MODEL.md: 0.2 m behind
            the front point).
        headings: (..., N) robot headings ``theta_j``, rad.
        body_radius: robot disc radius, m (MODEL.md: 0.35), scalar or
            broadcastable to (..., N).
        circle_pos: (..., M, 2) obstacle centres from :func:`circle_positions`.
        arrs: compiled obstacles.

    Returns:
        :class:`NearestObstacle` of (..., N) arrays.
    """
    p = np.asarray(body_centers, dtype=float)
    heading = np.asarray(headings, dtype=float)
    cpos = np.asarray(circle_pos, dtype=float)
    n = p.shape[-2]
    m, w = arrs.n_circles, arrs.n_walls
    if cpos.shape[-2:] != (m, 2):
        raise ValueError(f"circle_pos: shape (..., {m}, 2), got {cpos.shape}")
    lead = np.broadcast_shapes(p.shape[:-2], heading.shape[:-1], cpos.shape[:-2])
    shape = lead + (n,)
    rb = np.broadcast_to(np.asarray(body_radius, dtype=float), shape)
    px, py = p[..., 0], p[..., 1]                                    # (..., N)

    def full(a: np.ndarray, k: int) -> np.ndarray:
        return np.broadcast_to(a, shape + (k,))

    # Circles: (..., N, M)
    c_edge, cvx, cvy = circle_edge(px[..., :, None], py[..., :, None], cpos[..., None, :, 0], cpos[..., None, :, 1],
                                   arrs.radius if arrs.radius.ndim == 1 else arrs.radius[..., None, :])

    # Walls: (..., N, W)
    xmin, xmax, ymin, ymax = (arrs.walls[:, i] for i in range(4))
    w_edge, wvx, wvy = wall_edge(px[..., :, None], py[..., :, None], xmin, xmax, ymin, ymax)

    # Robots: (..., N, N), [i, k] = robot k seen from robot i
    rvx = px[..., None, :] - px[..., :, None]
    rvy = py[..., None, :] - py[..., :, None]
    centre_dist = np.sqrt(rvx * rvx + rvy * rvy)
    self_mask = np.eye(n, dtype=bool)
    r_edge = np.where(self_mask, np.inf, centre_dist - rb[..., None, :])
    r_gap = np.where(self_mask, np.inf, centre_dist - rb[..., None, :] - rb[..., :, None])

    parts_d = [full(c_edge, m), full(w_edge, w)]
    parts_x = [full(cvx, m), full(wvx, w)]
    parts_y = [full(cvy, m), full(wvy, w)]
    if arrs.robots_as_obstacles:
        parts_d.append(full(r_edge, n))
        parts_x.append(full(rvx, n))
        parts_y.append(full(rvy, n))
    dist_all = np.concatenate(parts_d, axis=-1)                      # (..., N, K)
    k_total = dist_all.shape[-1]

    if m + w > 0:
        clearance_obstacles = np.min(dist_all[..., : m + w], axis=-1) - rb
    else:
        clearance_obstacles = np.full(shape, np.inf)
    clearance_robots = np.min(full(r_gap, n), axis=-1) if n > 1 else np.full(shape, np.inf)
    collision = np.minimum(clearance_obstacles, clearance_robots) <= 0.0

    if k_total == 0:
        return NearestObstacle(
            distance=np.full(shape, float(arrs.sensing_range)),
            angle=np.zeros(shape),
            index=np.full(shape, -1, dtype=np.int64),
            clearance_obstacles=clearance_obstacles,
            clearance_robots=clearance_robots,
            collision=collision,
        )

    idx = np.argmin(dist_all, axis=-1)                               # (..., N)
    pick = idx[..., None]
    dmin = np.take_along_axis(dist_all, pick, axis=-1)[..., 0]
    vx = np.take_along_axis(np.concatenate(parts_x, axis=-1), pick, axis=-1)[..., 0]
    vy = np.take_along_axis(np.concatenate(parts_y, axis=-1), pick, axis=-1)[..., 0]
    sensed = dmin <= arrs.sensing_range
    heading = np.broadcast_to(heading, shape)
    distance, angle = sensed_reading(dmin, vx, vy, heading, float(arrs.sensing_range), arrs.min_distance)
    return NearestObstacle(
        distance=distance,
        angle=angle,
        index=np.where(sensed, idx, -1).astype(np.int64),
        clearance_obstacles=clearance_obstacles,
        clearance_robots=clearance_robots,
        collision=collision,
    )
