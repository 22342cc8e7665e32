"""Formation geometry: the separation-bearing graph and eqs. (1), (5)-(8).

The formation is a tree: every follower ``j`` names its leader ``i``, a desired
separation ``L_ijd`` (m) and a desired bearing ``Psi_ijd`` (rad). Separation and
bearing are measured from the leader's *rear* (axle centre) to the follower's
*front point*, the bearing counter-clockwise from the leader's heading
(eqs. 5-6, Fig. 1).

All geometry functions are pure numpy, vectorised over arbitrary leading batch
dimensions, so the same code serves one environment or thousands, and the
reference controllers import exactly the functions the environment uses to
measure errors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .elementwise import atan2, jitable, wrap_angle

__all__ = [
    "point_behind",
    "leader_separation_bearing",
    "reference_error",
    "FollowerSpec",
    "FormationConfig",
    "FormationGraph",
    "build_graph",
    "wrap_angle",
    "axle_centre",
    "point_behind_pose",
    "separation_bearing",
    "reference_position",
    "kinematic_error",
    "reference_heading_rate",
    "desired_positions",
    "PRESETS",
]


# wrap_angle (element-wise, to [-pi, pi]) is :func:`rise_formation_env.sim.elementwise.wrap_angle`, re-exported here.


@jitable
def point_behind(x, y, c, s, dist):
    """The point ``dist`` behind ``(x, y)`` along the heading ``(c, s) = (cos th, sin th)``; element-wise.

    ``(x - dist c, y - dist s)`` (m): the axle centre of eq. (5) (``dist = d``), the disc centre (``body_offset``).
    """
    return x - dist * c, y - dist * s


@jitable
def leader_separation_bearing(fx, fy, lx, ly, lth, lc, ls, dl):
    """Separation ``L_ij`` (m) and bearing ``Psi_ij`` (rad, wrapped) of eq. (6); element-wise.

    From the follower's front point ``(fx, fy)`` to the leader's axle centre
    (front point ``(lx, ly)``, heading ``lth`` with ``(lc, ls) = (cos lth, sin lth)``,
    front-point distance ``dl``): ``L = |f - a|``, ``Psi = wrap(atan2(f - a) - lth)`` (:func:`.elementwise.atan2`).
    """
    ax, ay = point_behind(lx, ly, lc, ls, dl)
    dx, dy = fx - ax, fy - ay
    return np.sqrt(dx * dx + dy * dy), wrap_angle(atan2(dy, dx) - lth)


@jitable
def reference_error(rx, ry, rth, x, y, th, c, s, d):
    """Leader error ``e_i`` of eq. (32) to the virtual reference pose ``(rx, ry, rth)``; element-wise.

    The axle centre of the leader (front point ``(x, y)``, heading ``th``,
    ``(c, s) = (cos th, sin th)``, front distance ``d``) in the leader's frame:
    ``(c ex + s ey, -s ex + c ey, wrap(rth - th))`` with ``(ex, ey)`` = reference - axle (m, m, rad).
    """
    ax, ay = point_behind(x, y, c, s, d)
    ex, ey = rx - ax, ry - ay
    return c * ex + s * ey, -s * ex + c * ey, wrap_angle(rth - th)


# ---------------------------------------------------------------------------
# Configuration of the graph
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FollowerSpec:
    """One edge of the formation tree.

    Attributes:
        name: follower's agent name (non-empty, unique).
        leader: name of the robot it follows (must exist; no cycles).
        separation: desired separation ``L_ijd`` in m, > 0.
        bearing_deg: desired bearing ``Psi_ijd`` in degrees, in (-180, 180].
    """

    name: str
    leader: str
    separation: float
    bearing_deg: float

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name: a non-empty string, got {self.name!r}")
        if not isinstance(self.leader, str) or not self.leader:
            raise ValueError(f"leader: a non-empty robot name, got {self.leader!r}")
        if not np.isfinite(self.separation) or self.separation <= 0:
            raise ValueError(f"separation: > 0 m, got {self.separation}")
        if not np.isfinite(self.bearing_deg) or not -180.0 < self.bearing_deg <= 180.0:
            raise ValueError(f"bearing_deg: in (-180, 180] degrees, got {self.bearing_deg}")


@dataclass(frozen=True)
class FormationConfig:
    """The formation graph (a tree rooted at the leader).

    Attributes:
        preset: ``"wedge"`` (the paper's Fig. 4 with ``L, F1 .. F5``),
            ``"column"``, ``"line"``, ``"diamond"`` or ``"custom"`` (then
            ``followers`` lists every edge).
        n_followers: number of followers for the ``column``, ``line`` and
            ``diamond`` presets (1 to ``MAX_FOLLOWERS`` = 10000; the wedge preset accepts 1-5 to take a
            prefix of ``F1 .. F5``, or more to extend the wedge's two arms).
        separation: desired separation of every preset edge, m, > 0.
        bearing_deg: magnitude of the wedge/diamond bearing, degrees, in (90, 180).
        leader_name: the root's agent name.
        followers: explicit edges for ``preset: custom`` (at most ``MAX_FOLLOWERS``).
    """

    preset: str = "wedge"
    n_followers: int = 5
    separation: float = 2.0
    bearing_deg: float = 120.0
    leader_name: str = "L"
    followers: tuple[FollowerSpec, ...] = ()

    def __post_init__(self) -> None:
        if self.preset not in PRESETS and self.preset != "custom":
            raise ValueError(
                f"preset: one of {sorted(PRESETS) + ['custom']}, got {self.preset!r}"
            )
        if isinstance(self.n_followers, bool) or not isinstance(self.n_followers, int) or self.n_followers < 1:
            raise ValueError(f"n_followers: an integer >= 1, got {self.n_followers!r}")
        if self.n_followers > MAX_FOLLOWERS and self.preset != "custom":
            raise ValueError(f"n_followers: at most {MAX_FOLLOWERS} (formation size limit), got {self.n_followers} "
                             f"({_memory_note(self.n_followers + 1)})")
        if len(self.followers) > MAX_FOLLOWERS:
            raise ValueError(f"followers: at most {MAX_FOLLOWERS} edges (formation size limit), got "
                             f"{len(self.followers)} ({_memory_note(len(self.followers) + 1)})")
        if not np.isfinite(self.separation) or self.separation <= 0:
            raise ValueError(f"separation: > 0 m, got {self.separation}")
        if not 90.0 < self.bearing_deg < 180.0:
            raise ValueError(f"bearing_deg: in (90, 180) degrees, got {self.bearing_deg}")
        if not self.leader_name:
            raise ValueError("leader_name: a non-empty string")
        if self.preset == "custom" and not self.followers:
            raise ValueError("followers: at least one edge is required with preset 'custom'")
        if self.preset != "custom" and self.followers:
            raise ValueError("followers: only allowed with preset 'custom'")
        build_graph(self)  # validates the tree (root, cycles, names)

    def edges(self) -> tuple[FollowerSpec, ...]:
        """The follower edges of this formation (preset expanded)."""
        if self.preset == "custom":
            return self.followers
        return PRESETS[self.preset](self)


def _wedge(cfg: FormationConfig) -> tuple[FollowerSpec, ...]:
    """Fig. 4 of the paper: F1/F2 follow L at +/-b, F3 follows F1 at +b, F4
    follows F2 at -b, F5 follows F2 at +b (the slot behind L). With more than
    five followers the two outer arms are extended (F6 follows F3 at +b, F7
    follows F4 at -b, ...)."""
    b, s, L = cfg.bearing_deg, cfg.separation, cfg.leader_name
    base = [
        ("F1", L, +b),
        ("F2", L, -b),
        ("F3", "F1", +b),
        ("F4", "F2", -b),
        ("F5", "F2", +b),
    ]
    n = cfg.n_followers
    edges = base[: min(n, 5)]
    left, right = "F3", "F4"
    k = 6
    while len(edges) < n:
        edges.append((f"F{k}", left, +b))
        left = f"F{k}"
        k += 1
        if len(edges) < n:
            edges.append((f"F{k}", right, -b))
            right = f"F{k}"
            k += 1
    return tuple(FollowerSpec(nm, ld, s, br) for nm, ld, br in edges)


def _column(cfg: FormationConfig) -> tuple[FollowerSpec, ...]:
    """A single file: F1 follows L, F2 follows F1, ... all at bearing 180 deg."""
    names = [cfg.leader_name] + [f"F{k}" for k in range(1, cfg.n_followers + 1)]
    return tuple(
        FollowerSpec(names[k + 1], names[k], cfg.separation, 180.0) for k in range(cfg.n_followers)
    )


def _line(cfg: FormationConfig) -> tuple[FollowerSpec, ...]:
    """A line abreast: odd followers extend to the left (+90 deg), even ones to
    the right (-90 deg); each follows its inner neighbour.

    The bearing is measured from the leader's *axle centre*, so a follower at
    +/-90 deg sits level with its leader's rear, ``d`` behind its front point.
    """
    edges = []
    left = right = cfg.leader_name
    for k in range(1, cfg.n_followers + 1):
        name = f"F{k}"
        if k % 2:
            edges.append(FollowerSpec(name, left, cfg.separation, 90.0))
            left = name
        else:
            edges.append(FollowerSpec(name, right, cfg.separation, -90.0))
            right = name
    return tuple(edges)


def _diamond(cfg: FormationConfig) -> tuple[FollowerSpec, ...]:
    """Diamond lattice: F1/F2 follow L at +/-b, then every further follower
    closes a diamond behind the previous pair (the tail robot follows the left
    one at -b, the next pair follows the tail at +/-b, ...)."""
    b, s = cfg.bearing_deg, cfg.separation
    edges: list[FollowerSpec] = []
    apex = cfg.leader_name
    k = 1
    while len(edges) < cfg.n_followers:
        left, right = f"F{k}", f"F{k + 1}"
        edges.append(FollowerSpec(left, apex, s, +b))
        if len(edges) < cfg.n_followers:
            edges.append(FollowerSpec(right, apex, s, -b))
        if len(edges) < cfg.n_followers:
            tail = f"F{k + 2}"
            edges.append(FollowerSpec(tail, left, s, -b))
            apex = tail
        k += 3
    return tuple(edges)


PRESETS = {"wedge": _wedge, "column": _column, "line": _line, "diamond": _diamond}

#: Largest formation (followers, i.e. robots - 1) a scenario may hold. The simulator's
#: memory and time per step grow linearly in robots (robot-robot sensing uses a sorted
#: sweep beyond 16 robots); the batch size is bounded separately by
#: ``core.MAX_ROBOT_SLOTS`` (environments x robots).
MAX_FOLLOWERS = 10_000


#: bytes a face holds per robot and environment while stepping (= core.memory_estimate(1, 1)).
_BYTES_PER_ROBOT = 8 * (62 + 3 * 24)


def _memory_note(n_robots: int) -> str:
    """The memory an environment of ``n_robots`` robots would take, for a refusal message."""
    if n_robots > 10**15:  # beyond any machine (and beyond a float's exact range)
        return f"a formation of {len(str(n_robots))} digits of robots would take more memory than any machine has"
    return f"{n_robots} robots would take about {n_robots * _BYTES_PER_ROBOT / 2**20:.3g} MiB per environment"


def _name_list(names: list[str], limit: int = 20) -> str:
    """``names`` for an error message, shortened beyond ``limit`` entries."""
    if len(names) <= limit:
        return str(names)
    return f"{names[:limit]} ... ({len(names)} robots)"


@dataclass(frozen=True)
class FormationGraph:
    """The validated tree, as index arrays (robots in topological order).

    Attributes:
        names: robot names; ``names[0]`` is the root (formation leader).
        parent: ``(N,)`` int index of each robot's leader, ``-1`` for the root.
        separation: ``(N,)`` desired separations ``L_ijd`` (m); 0 for the root.
        bearing: ``(N,)`` desired bearings ``Psi_ijd`` (rad); 0 for the root.
        depth: ``(N,)`` number of edges between each robot and the root.
    """

    names: tuple[str, ...]
    parent: np.ndarray
    separation: np.ndarray
    bearing: np.ndarray
    depth: np.ndarray = field(repr=False)

    @property
    def n_robots(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown robot {name!r}; robots are {list(self.names)}") from None


def build_graph(cfg: FormationConfig) -> FormationGraph:
    """Validate the edges of ``cfg`` as a tree and order it topologically.

    Raises ``ValueError`` naming the offending robot for: duplicate names, a
    follower named like the root, an unknown leader, a cycle, or robots not
    connected to the root.
    """
    edges = cfg.edges()
    root = cfg.leader_name
    by_name: dict[str, FollowerSpec] = {}
    for e in edges:
        if e.name == root:
            raise ValueError(f"followers: {e.name!r} is the formation leader and cannot follow {e.leader!r}")
        if e.name in by_name:
            raise ValueError(f"followers: duplicate follower name {e.name!r}")
        by_name[e.name] = e
    children: dict[str, list[str]] = {root: []}
    for e in edges:
        if e.leader != root and e.leader not in by_name:
            raise ValueError(
                f"followers: {e.name!r} follows unknown robot {e.leader!r}; known robots: "
                f"{_name_list([root] + list(by_name))}"
            )
        children.setdefault(e.leader, []).append(e.name)
    # Topological (breadth-first) order from the root, children in the order of the edges:
    # O(N) with the children lists (every robot is visited once).
    names = [root]
    depth = [0]
    pos = {root: 0}
    head = 0
    while head < len(names):
        ld = names[head]
        for c in children.get(ld, ()):
            pos[c] = len(names)
            names.append(c)
            depth.append(depth[head] + 1)
        head += 1
    if len(names) != len(edges) + 1:
        # every leader exists, so a robot the root does not reach hangs off a cycle: name it
        # (walking up from the first such follower, as an explicit search would)
        for e in edges:
            if e.name in pos:
                continue
            seen, on = [e.name], {e.name}
            cur = e.leader
            while cur not in on:
                seen.append(cur)
                on.add(cur)
                cur = by_name[cur].leader
            raise ValueError(f"followers: cycle in the formation graph: {' -> '.join(seen + [cur])}")
    parent = np.array([-1] + [pos[by_name[n].leader] for n in names[1:]], dtype=np.int64)
    sep = np.array([0.0] + [by_name[n].separation for n in names[1:]])
    brg = np.array([0.0] + [np.deg2rad(by_name[n].bearing_deg) for n in names[1:]])
    return FormationGraph(tuple(names), parent, sep, brg, np.array(depth, dtype=np.int64))


# ---------------------------------------------------------------------------
# Geometry, eqs. (5)-(8)
# ---------------------------------------------------------------------------


def point_behind_pose(q: np.ndarray, dist: np.ndarray | float) -> np.ndarray:
    """The point ``dist`` behind the front point of robots with pose ``q`` (:func:`point_behind` on poses).

    Args:
        q: ``(..., N, 3)`` front-point poses ``(x, y, theta)``.
        dist: m, scalar or broadcastable to ``(..., N)``: ``d`` for the axle centre
            (:func:`axle_centre`), ``robot.body_offset`` for the collision disc's centre.

    Returns:
        ``(..., N, 2)``: ``(x - dist cos theta, y - dist sin theta)``.
    """
    th = q[..., 2]
    return np.stack(point_behind(q[..., 0], q[..., 1], np.cos(th), np.sin(th), dist), axis=-1)


def axle_centre(q: np.ndarray, d: np.ndarray | float) -> np.ndarray:
    """Axle-centre position of robots with front-point pose ``q``.

    Args:
        q: ``(..., N, 3)`` front-point poses ``(x, y, theta)``.
        d: front-point distance ``d`` (m), scalar or ``(N,)``.

    Returns:
        ``(..., N, 2)``: ``(x - d cos theta, y - d sin theta)`` (the rear point
        of eq. 5).
    """
    return point_behind_pose(q, d)


def separation_bearing(
    leader_q: np.ndarray, follower_q: np.ndarray, d_leader: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Actual separation ``L_ij`` and bearing ``Psi_ij`` by inverting eq. (6).

    Args:
        leader_q: ``(..., 3)`` leader front-point pose.
        follower_q: ``(..., 3)`` follower front-point pose.
        d_leader: leader's front-point distance ``d_i`` (m), broadcastable.

    Returns:
        ``L`` (m) and ``Psi`` (rad, wrapped to [-pi, pi]), both ``(...)``: the
        distance from the leader's rear to the follower's front and its angle
        counter-clockwise from the leader's heading.
    """
    th = leader_q[..., 2]
    return leader_separation_bearing(follower_q[..., 0], follower_q[..., 1], leader_q[..., 0], leader_q[..., 1], th,
                                     np.cos(th), np.sin(th), d_leader)


def reference_position(
    leader_q: np.ndarray, d_leader: np.ndarray | float, L_d: np.ndarray, psi_d: np.ndarray
) -> np.ndarray:
    """Follower reference position of eq. (5).

    Args:
        leader_q: ``(..., 3)`` leader front-point pose.
        d_leader: leader's ``d_i`` (m).
        L_d, psi_d: ``(...)`` desired separation (m) and bearing (rad).

    Returns:
        ``(..., 2)``: ``x_i - d_i cos th_i + L_d cos(psi_d + th_i)``, likewise ``y``.
    """
    th = leader_q[..., 2]
    x = leader_q[..., 0] - d_leader * np.cos(th) + L_d * np.cos(psi_d + th)
    y = leader_q[..., 1] - d_leader * np.sin(th) + L_d * np.sin(psi_d + th)
    return np.stack((x, y), axis=-1)


def kinematic_error(
    L_d: np.ndarray,
    psi_d: np.ndarray,
    L: np.ndarray,
    psi: np.ndarray,
    theta_ij: np.ndarray,
    theta_jr_minus_theta_j: np.ndarray,
) -> np.ndarray:
    """Leader-follower kinematic error ``e_j`` of eq. (7).

    Args (all broadcastable ``(...)``):
        L_d, psi_d: desired separation (m) and bearing (rad).
        L, psi: measured separation (m) and bearing (rad).
        theta_ij: ``theta_i - theta_j`` (rad).
        theta_jr_minus_theta_j: ``theta_jr - theta_j`` (rad); wrapped here.

    Returns:
        ``(..., 3)``: ``[L_d cos(psi_d + th_ij) - L cos(psi + th_ij),
        L_d sin(psi_d + th_ij) - L sin(psi + th_ij), wrap(theta_jr - theta_j)]``.
    """
    e1, e2 = kinematic_error_terms(L_d, np.cos(psi_d + theta_ij), np.sin(psi_d + theta_ij), L, np.cos(psi + theta_ij),
                                   np.sin(psi + theta_ij))
    e1, e2, e3 = np.broadcast_arrays(e1, e2, wrap_angle(theta_jr_minus_theta_j))
    return np.stack((e1, e2, e3), axis=-1)


@jitable
def kinematic_error_terms(L_d, c_d, s_d, L, c, s):
    """Position part of eq. (7), component form (one definition for numpy and the controllers' compiled
    kernel, which shares the trigonometric terms): ``(L_d c_d - L c, L_d s_d - L s)`` with
    ``c_d, s_d = cos, sin(psi_d + th_ij)`` and ``c, s = cos, sin(psi + th_ij)``; scalars or ``(...)``."""
    return L_d * c_d - L * c, L_d * s_d - L * s


def reference_heading_rate(
    v_i: np.ndarray,
    omega_i: np.ndarray,
    L_d: np.ndarray,
    psi_d: np.ndarray,
    theta_ij: np.ndarray,
    theta_ijr: np.ndarray,
    e2: np.ndarray,
    d_j: np.ndarray | float,
    k2: np.ndarray | float,
) -> np.ndarray:
    """Reference-heading rate ``dtheta_jr/dt`` of eq. (8).

    ``(1/d_j) (omega_i L_d cos(psi_d + theta_ij) + v_i sin(theta_ijr) + k_j2 e_j2)``
    with ``theta_ijr = theta_i - theta_jr`` wrapped to [-pi, pi] (done here).
    All arguments broadcastable ``(...)``; returns ``(...)`` in rad/s.
    """
    return reference_heading_rate_terms(v_i, omega_i, L_d, np.cos(psi_d + theta_ij), np.sin(wrap_angle(theta_ijr)), e2,
                                        d_j, k2)


@jitable
def reference_heading_rate_terms(v_i, omega_i, L_d, c, sin_ijr, e2, d_j, k2):
    """Eq. (8), component form: ``(omega_i L_d c + v_i sin_ijr + k2 e2) / d_j`` with ``c = cos(psi_d + th_ij)``,
    ``sin_ijr = sin(wrap(theta_ijr))``; scalars or broadcastable ``(...)`` (one definition for numpy and the
    controllers' compiled kernel)."""
    return (omega_i * L_d * c + v_i * sin_ijr + k2 * e2) / d_j


def desired_positions(
    graph: FormationGraph, root_q: np.ndarray, d: np.ndarray
) -> np.ndarray:
    """Front-point poses of the whole formation in its desired shape.

    Every robot takes its leader's heading and sits at the reference position
    (5) of its leader (robots are processed in the graph's topological order).

    Args:
        graph: the formation tree.
        root_q: ``(..., 3)`` pose of the root's front point.
        d: ``(N,)`` front-point distances.

    Returns:
        ``(..., N, 3)`` poses.
    """
    n = graph.n_robots
    q = np.zeros(root_q.shape[:-1] + (n, 3))
    q[..., 0, :] = root_q
    for k in range(1, n):  # set-up only (reset), not the step hot path
        p = graph.parent[k]
        q[..., k, :2] = reference_position(q[..., p, :], d[p], graph.separation[k], graph.bearing[k])
        q[..., k, 2] = q[..., p, 2]
    return q
