"""Richer obstacle sensing (not in the paper): the ``k`` nearest points, per channel.

With ``obstacles.sensing: k_nearest`` (default ``nearest``: the paper's
``s_j``/``theta_js`` only, and the observation is unchanged) every robot also
observes the ``k = obstacles.k`` nearest **obstacle points** (circles and
walls) and, in a separate channel, the ``k`` nearest **robots**, each with its
relative position and velocity. The fields are appended after the paper's
observation (:data:`rise_formation_env.sim.core.OBSERVATION_FIELDS`), in the order of
:func:`knn_fields`:

================================  ======  =====  ==================================================
field                             size    unit   content
================================  ======  =====  ==================================================
``near_obstacles_position``       2k      m      ``(x, y)`` of slot 1..k in own body axes (``x``
                                                 ahead, ``y`` left), from own disc centre to the
                                                 point of the obstacle's edge nearest to it
``near_obstacles_velocity``       2k      m/s    the obstacle's velocity minus own disc centre's
                                                 velocity (world difference, in body axes)
``near_obstacles_valid``          k       --     1 = a point within ``sensing_range``, 0 = empty
``near_robots_position``          2k      m      as above for the other robots' discs (robots
                                                 are always in this channel, whatever
                                                 ``robots_as_obstacles`` says, never in the first)
``near_robots_velocity``          2k      m/s    the other robot's disc-centre velocity minus own
``near_robots_valid``             k       --     as above
================================  ======  =====  ==================================================

Slots are sorted by edge distance, nearest first (ties to the lower index:
circles, then walls; robots in formation order). A point is sensed when its
edge distance ``s`` (disc centre to edge, negative inside) is ``<=
sensing_range``; an empty slot holds ``valid = 0``, position
``(sensing_range, 0)`` and velocity ``(0, 0)``. The position of a sensed point
is ``max(s, min_distance)`` along the direction in which ``s`` decreases
fastest (toward the edge point outside the obstacle, toward the circle's
centre / along the wall's inward normal inside it): slot 1 of the obstacle
channel is exactly ``(s_j cos theta_js, s_j sin theta_js)`` of the paper's
fields when ``robots_as_obstacles`` is off.

Noise (MODEL.md's model, applied as to the other robot-relative measurements):
the range gets ``effects.noise_separation · N(0,1)`` (then floored at
``min_distance``), the bearing ``effects.noise_bearing · N(0,1)``, each
velocity component ``effects.noise_velocity · N(0,1)``; drawn per control
sample from the environment's counter-based stream
:data:`rise_formation_env.sim.rng.STREAM_SENSING` (counter = step), four normals
per slot; empty slots and validity flags are exact.

Every equation is written once, as a scalar function that numba compiles
(``register_jitable``) and that numpy evaluates on arrays: :func:`circle_edge`,
:func:`wall_edge`, :func:`sensed_point` (and eq. (2)'s
:func:`~rise_formation_env.sim.dynamics.point_velocity` for the discs' velocities). The compiled
pass :func:`k_nearest_pass` (one call per step, after the env's main kernel,
filling the appended columns in place) and the numpy reference
:func:`k_nearest_numpy` both call them; they agree to rounding (tested).
"""

from __future__ import annotations

import numpy as np

from . import elementwise, obstacles
from .elementwise import HAVE_NUMBA, jitable, select
from .layouts import KNN_FIELDS
from .obstacles import circle_edge as obstacle_circle_edge
from .obstacles import wall_edge as obstacle_wall_edge

if HAVE_NUMBA:
    from .numba_cache import cached_njit

__all__ = [
    "SENSING_MODES",
    "SLOT_WIDTH",
    "knn_fields",
    "knn_dim",
    "FIRST_FIELD",
    "edge_direction",
    "circle_edge",
    "wall_edge",
    "sensed_point",
    "slot_reading",
    "k_nearest_numpy",
    "k_nearest_pass",
    "sense_into",
]

from .obstacles import SENSING_MODES  # noqa: E402

#: floats per slot: position (2), velocity (2), valid (1)
SLOT_WIDTH = 5


def knn_fields(k: int) -> tuple[tuple[str, int, str, str], ...]:
    """``(name, size, unit, description)`` of the fields ``k_nearest`` appends (in order;
    the table is :data:`.layouts.KNN_FIELDS`)."""
    return tuple((name, per_slot * int(k), unit, doc) for name, per_slot, unit, doc in KNN_FIELDS)


def knn_dim(k: int) -> int:
    """Number of observation columns ``k_nearest`` appends (``2 * 5k``)."""
    return 2 * SLOT_WIDTH * int(k)


#: the first appended field (its offset in a scenario's :class:`.layouts.Layout` is the pass's ``col0``)
FIRST_FIELD = KNN_FIELDS[0][0]


# ---------------------------------------------------------------------------
# The equations, once (scalars under numba, arrays under numpy); the edges are
# :mod:`.obstacles`' (Fig. 3), only their direction is normalised here
# ---------------------------------------------------------------------------


@jitable
def edge_direction(vx, vy):
    """Unit vector along ``(v_x, v_y)`` (the direction in which an edge distance of
    :func:`.obstacles.circle_edge` / :func:`.obstacles.wall_edge` decreases fastest);
    ``(1, 0)`` for the zero vector. Element-wise; returns ``(n_x, n_y)``."""
    dist = np.sqrt(vx * vx + vy * vy)
    pos = dist > 0.0
    safe = select(pos, dist, 1.0)
    return select(pos, vx / safe, 1.0), select(pos, vy / safe, 0.0)


@jitable
def circle_edge(px, py, cx, cy, r):
    """Edge distance of a circle seen from a disc centre and its unit descent direction (Fig. 3):
    :func:`.obstacles.circle_edge` with :func:`edge_direction`. Returns ``(s, n_x, n_y)``."""
    s, vx, vy = obstacle_circle_edge(px, py, cx, cy, r)
    nx, ny = edge_direction(vx, vy)
    return s, nx, ny


@jitable
def wall_edge(px, py, xmin, xmax, ymin, ymax):
    """Signed distance to an axis-aligned rectangle and its unit descent direction:
    :func:`.obstacles.wall_edge` with :func:`edge_direction`. Returns ``(s, n_x, n_y)``."""
    s, vx, vy = obstacle_wall_edge(px, py, xmin, xmax, ymin, ymax)
    nx, ny = edge_direction(vx, vy)
    return s, nx, ny


@jitable
def sensed_point(s, nx, ny, vpx, vpy, ux, uy, th, zr, zb, zvx, zvy, sig_r, sig_b, sig_v, s_min):
    """What a robot measures of one sensed point: body-axes position and relative velocity.

    Range ``max(s + sig_r zr, s_min)`` along the bearing ``atan2(n_y, n_x) - th
    + sig_b zb``; velocity ``R(-th) (v_p - u) + sig_v (zvx, zvy)`` (``v_p`` the
    point's, ``u`` own disc centre's world velocity). MODEL.md's noise model
    (range as ``L``, bearing as ``Psi``, velocities as ``v``). Returns ``(x, y, v_x, v_y)``.
    """
    rng = np.maximum(s + sig_r * zr, s_min)
    b = np.arctan2(ny, nx) - th + sig_b * zb
    rx = vpx - ux
    ry = vpy - uy
    c = np.cos(th)
    sn = np.sin(th)
    return rng * np.cos(b), rng * np.sin(b), c * rx + sn * ry + sig_v * zvx, -sn * rx + c * ry + sig_v * zvy


@jitable
def slot_reading(ok, s, nx, ny, vpx, vpy, ux, uy, th, zr, zb, zvx, zvy, sig_r, sig_b, sig_v, s_min, s_range):
    """The five columns of one slot: :func:`sensed_point` where a point is sensed (``ok``; non-finite
    values read 0), else the empty slot ``(s_range, 0, 0, 0)``; then ``valid``. Returns
    ``(x, y, v_x, v_y, valid)``; element-wise."""
    x, y, vx, vy = sensed_point(s, nx, ny, vpx, vpy, ux, uy, th, zr, zb, zvx, zvy, sig_r, sig_b, sig_v, s_min)
    return (select(ok, select(np.isfinite(x), x, 0.0), s_range), select(ok, select(np.isfinite(y), y, 0.0), 0.0),
            select(ok, select(np.isfinite(vx), vx, 0.0), 0.0), select(ok, select(np.isfinite(vy), vy, 0.0), 0.0),
            select(ok, 1.0, 0.0))


# ---------------------------------------------------------------------------
# Numpy reference (arrays through the same equations)
# ---------------------------------------------------------------------------


def _channel_numpy(s, nx, ny, vpx, vpy, centers, th, u, k, srange, smin, z, sig):
    """Sort the candidates ``(E, N, C)`` and fill ``(E, N, 5k)`` (position, velocity, valid)."""
    E, N = th.shape
    C = s.shape[-1]
    out = np.zeros((E, N, SLOT_WIDTH * k))
    pos = out[..., :2 * k].reshape(E, N, k, 2)
    vel = out[..., 2 * k:4 * k].reshape(E, N, k, 2)
    valid = out[..., 4 * k:]
    pos[..., 0] = srange
    if C == 0:
        return out
    key = np.where(s <= srange, s, np.inf)  # NaN and out-of-range: never sensed
    order = np.argsort(key, axis=-1, kind="stable")[..., :k]
    kk = order.shape[-1]
    take = lambda a: np.take_along_axis(np.broadcast_to(a, s.shape), order, axis=-1)  # noqa: E731
    ss, sx, sy, px_, py_ = take(s), take(nx), take(ny), take(vpx), take(vpy)
    ok = np.take_along_axis(key, order, axis=-1) <= srange
    pos[..., :kk, 0], pos[..., :kk, 1], vel[..., :kk, 0], vel[..., :kk, 1], valid[..., :kk] = slot_reading(
        ok, ss, sx, sy, px_, py_, u[..., 0:1], u[..., 1:2], th[..., None], z[..., :kk, 0], z[..., :kk, 1],
        z[..., :kk, 2], z[..., :kk, 3], sig[0], sig[1], sig[2], smin, srange)
    return out


def k_nearest_numpy(k, centers, th, u, cpos, cvel, crad, walls, rb, srange, smin, z, sig):
    """The ``k_nearest`` columns, numpy reference.

    Args:
        k: slots per channel.
        centers: ``(E, N, 2)`` disc centres (m); ``th``: ``(E, N)`` headings (rad);
        u: ``(E, N, 2)`` disc-centre world velocities (:func:`.dynamics.point_velocity`).
        cpos, cvel: ``(E, M, 2)`` circle centres and velocities; crad: ``(E, M)`` radii
            (``-inf`` = unused slot); walls: ``(W, 4)`` ``(xmin, xmax, ymin, ymax)``.
        rb: robot disc radius (m); srange: sensing range (m); smin: range floor (m).
        z: ``(E, N, 2, k, 4)`` standard normals (channel, slot, (range, bearing, v_x, v_y)).
        sig: ``(3,)`` noise std of range (m), bearing (rad), velocity (m/s).

    Returns:
        ``(E, N, knn_dim(k))`` in the order of :func:`knn_fields`.
    """
    E, N = th.shape
    px, py = centers[..., 0][..., None], centers[..., 1][..., None]   # (E, N, 1)
    cs, cnx, cny = circle_edge(px, py, cpos[:, None, :, 0], cpos[:, None, :, 1], crad[:, None, :])
    W = walls.shape[0]
    ws, wnx, wny = wall_edge(px, py, walls[:, 0], walls[:, 1], walls[:, 2], walls[:, 3])
    ws, wnx, wny = (np.broadcast_to(a, (E, N, W)) for a in (ws, wnx, wny))
    so = np.concatenate((cs, ws), -1)
    no_x = np.concatenate((cnx, wnx), -1)
    no_y = np.concatenate((cny, wny), -1)
    vo_x = np.concatenate((np.broadcast_to(cvel[:, None, :, 0], cs.shape), np.zeros((E, N, W))), -1)
    vo_y = np.concatenate((np.broadcast_to(cvel[:, None, :, 1], cs.shape), np.zeros((E, N, W))), -1)
    obst = _channel_numpy(so, no_x, no_y, vo_x, vo_y, centers, th, u, k, srange, smin, z[:, :, 0], sig)
    rs, rnx, rny = circle_edge(px, py, centers[:, None, :, 0], centers[:, None, :, 1], rb)
    rs = np.where(np.eye(N, dtype=bool), np.inf, rs)  # never oneself
    rob = _channel_numpy(rs, rnx, rny, np.broadcast_to(u[:, None, :, 0], rs.shape),
                         np.broadcast_to(u[:, None, :, 1], rs.shape), centers, th, u, k, srange, smin, z[:, :, 1], sig)
    return np.concatenate((obst, rob), -1)


# ---------------------------------------------------------------------------
# Compiled pass
# ---------------------------------------------------------------------------


def _k_nearest_pass(obs, col0, k, centers, th, u, cpos, cvel, crad, walls, rb, srange, smin, z, sig):  # pragma: no cover
    E, N = th.shape
    M = crad.shape[1]
    W = walls.shape[0]
    C = max(M + W, N)
    cs = np.empty(C)
    cx = np.empty(C)
    cy = np.empty(C)
    cvx = np.empty(C)
    cvy = np.empty(C)
    taken = np.zeros(C, dtype=np.bool_)
    for e in range(E):
        for j in range(N):
            px, py = centers[e, j, 0], centers[e, j, 1]
            for ch in range(2):
                if ch == 0:
                    nc = M + W
                    for m in range(M):
                        s, nx, ny = circle_edge(px, py, cpos[e, m, 0], cpos[e, m, 1], crad[e, m])
                        cs[m], cx[m], cy[m], cvx[m], cvy[m] = s, nx, ny, cvel[e, m, 0], cvel[e, m, 1]
                    for w in range(W):
                        s, nx, ny = wall_edge(px, py, walls[w, 0], walls[w, 1], walls[w, 2], walls[w, 3])
                        cs[M + w], cx[M + w], cy[M + w], cvx[M + w], cvy[M + w] = s, nx, ny, 0.0, 0.0
                else:
                    nc = N
                    for i in range(N):
                        s, nx, ny = circle_edge(px, py, centers[e, i, 0], centers[e, i, 1], rb)
                        if i == j:
                            s = np.inf
                        cs[i], cx[i], cy[i], cvx[i], cvy[i] = s, nx, ny, u[e, i, 0], u[e, i, 1]
                for i in range(nc):
                    taken[i] = False
                base = col0 + ch * SLOT_WIDTH * k
                for slot in range(k):
                    best = -1
                    for i in range(nc):  # the smallest not yet taken, ties to the lower index
                        if not taken[i] and cs[i] <= srange and (best < 0 or cs[i] < cs[best]):
                            best = i
                    ip = base + 2 * slot
                    iv = base + 2 * k + 2 * slot
                    ia = base + 4 * k + slot
                    ok = best >= 0
                    b = best if ok else 0  # (an empty slot: the candidate's values are not used)
                    if ok:
                        taken[best] = True
                    (obs[e, j, ip], obs[e, j, ip + 1], obs[e, j, iv], obs[e, j, iv + 1],
                     obs[e, j, ia]) = slot_reading(ok, cs[b], cx[b], cy[b], cvx[b], cvy[b], u[e, j, 0], u[e, j, 1],
                                                   th[e, j], z[e, j, ch, slot, 0], z[e, j, ch, slot, 1],
                                                   z[e, j, ch, slot, 2], z[e, j, ch, slot, 3], sig[0], sig[1],
                                                   sig[2], smin, srange)


if HAVE_NUMBA:
    k_nearest_pass = cached_njit(depends=(elementwise, obstacles), nogil=True)(_k_nearest_pass)
else:  # pragma: no cover
    k_nearest_pass = None


def sense_into(obs, col0, k, centers, th, u, cpos, cvel, crad, walls, rb, srange, smin, z, sig, compiled):
    """Fill ``obs[..., col0:col0 + knn_dim(k)]`` in place: the compiled pass or the numpy reference."""
    args = (np.ascontiguousarray(centers, dtype=np.float64), np.ascontiguousarray(th, dtype=np.float64),
            np.ascontiguousarray(u, dtype=np.float64), np.ascontiguousarray(cpos, dtype=np.float64),
            np.ascontiguousarray(cvel, dtype=np.float64), np.ascontiguousarray(crad, dtype=np.float64),
            np.ascontiguousarray(walls, dtype=np.float64).reshape(-1, 4), float(rb), float(srange), float(smin),
            np.ascontiguousarray(z, dtype=np.float64), np.ascontiguousarray(sig, dtype=np.float64))
    if compiled and k_nearest_pass is not None:
        k_nearest_pass(obs, int(col0), int(k), *args)
    else:
        obs[..., col0:col0 + knn_dim(k)] = k_nearest_numpy(int(k), *args)
