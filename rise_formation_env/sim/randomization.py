"""Per-reset randomisation of a scenario (the ``randomize:`` section, :class:`~rise_formation_env.sim.config.RandomizeConfig`).

Every function here is pure: ``(config, keys, base values) -> per-episode
parameters`` with a leading axis of one row per environment being reset.
The draws come from the environment's own counter-based stream
(:mod:`.rng`, stream :data:`~rise_formation_env.sim.rng.STREAM_RANDOMIZE`, one
counter per section) and their number is fixed by the configuration (the
maxima of the ranges), never by the values drawn, so that

* the same seed gives the same episode, bit for bit (and an unseeded reset
  after a seeded one continues the key sequence as the rest of the episode does);
* environment ``k`` of a batch draws exactly what a single environment with
  that seed draws.

:class:`~rise_formation_env.sim.core.FormationCore` composes these at ``reset``;
a scenario without a ``randomize`` section draws nothing here and runs exactly
as before.

Sections and what they draw (ranges ``[low, high]`` are uniform):

=============  ====================================================================
``reference``  number of turns, first start time, gaps, durations, angles and
               directions of C^2 bump turns (``reference.bump_turn_rate``); speed
``init``       per-episode bounds of the followers' initial position / heading offsets
``formation``  every edge's ``L_d`` and ``|Psi_d|`` (sign of the preset kept)
``plant``      mass, inertia and friction of every robot within ``+/- x %``
``obstacles``  count, radii, positions (start frame), moving or not, speed and heading
=============  ====================================================================
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from . import rng
from .config import RandomizeObstacles, RandomizeReference, ScenarioConfig

__all__ = [
    "ReferenceDraw",
    "PlantDraw",
    "ObstacleDraw",
    "max_turns",
    "max_random_obstacles",
    "draw_reference",
    "draw_init",
    "draw_formation",
    "draw_plant",
    "draw_obstacles",
]

#: counters (one per section) of the randomisation stream.
_C_REFERENCE, _C_INIT, _C_FORMATION, _C_PLANT, _C_OBSTACLES = range(5)


class ReferenceDraw(NamedTuple):
    """Reference profile of ``n`` episodes: ``v`` ``(n,)`` m/s; ``turn_t0``, ``turn_T``,
    ``turn_angle`` ``(n, K)`` s, s, rad (unused slots: ``t0 = inf``, ``T = 1``, angle 0,
    which contribute exactly 0 to ``omega_r``)."""

    v: np.ndarray
    turn_t0: np.ndarray
    turn_T: np.ndarray
    turn_angle: np.ndarray


class PlantDraw(NamedTuple):
    """Plant parameters of ``n`` episodes: ``mass``, ``inertia`` ``(n, N)``; ``friction`` ``(n, N, 4)``."""

    mass: np.ndarray
    inertia: np.ndarray
    friction: np.ndarray


class ObstacleDraw(NamedTuple):
    """Random circles of ``n`` episodes, ``M`` slots: ``center`` ``(n, M, 2)`` m (at ``t = 0``),
    ``velocity`` ``(n, M, 2)`` m/s, ``radius`` ``(n, M)`` m; an unused slot has radius ``-inf``
    (its edge is infinitely far: never sensed, never hit)."""

    center: np.ndarray
    velocity: np.ndarray
    radius: np.ndarray


def _u(keys: np.ndarray, counter: int, n: int) -> np.ndarray:
    keys = np.asarray(keys, dtype=np.uint64)
    return rng.uniform(keys, np.full(keys.shape, counter, dtype=np.uint64), rng.STREAM_RANDOMIZE, n)


def _lerp(r: tuple[float, float], u: np.ndarray) -> np.ndarray:
    return r[0] + (r[1] - r[0]) * u


def _int_in(r: tuple[int, int], u: np.ndarray) -> np.ndarray:
    return np.minimum(r[0] + np.floor(u * (r[1] - r[0] + 1)).astype(np.int64), r[1])


def max_turns(cfg: ScenarioConfig, base_turns: int) -> int:
    """Turn slots ``K`` of the per-episode profile (the range's maximum, or the configured count)."""
    rr = cfg.randomize.reference
    return base_turns if rr is None or rr.turns is None else int(rr.turns[1])


def max_random_obstacles(cfg: ScenarioConfig) -> int:
    """Random-obstacle slots ``M`` (the count range's maximum; 0 without the section)."""
    ro = cfg.randomize.obstacles
    return 0 if ro is None else int(ro.count[1])


def draw_reference(rr: RandomizeReference, keys: np.ndarray, v: float, turn_t0: np.ndarray,
                   turn_T: np.ndarray, turn_angle: np.ndarray) -> ReferenceDraw:
    """Bump-turn profiles of ``n = len(keys)`` episodes.

    Args:
        rr: the ``randomize.reference`` section.
        keys: ``(n,)`` uint64 environment keys.
        v: configured ``v_r`` (kept when ``rr.speed`` is null).
        turn_t0, turn_T, turn_angle: ``(K0,)`` configured turns (kept when ``rr.turns`` is null).

    Returns:
        :class:`ReferenceDraw`; ``K = rr.turns[1]`` slots, or ``K0`` with the configured turns.
        Turn ``k`` starts ``first`` (k = 0) or ``gap_k`` after turn ``k-1`` ended.
    """
    n = len(keys)
    K = int(rr.turns[1]) if rr.turns is not None else len(turn_t0)
    u = _u(keys, _C_REFERENCE, 3 + 4 * K)
    speed = np.full(n, float(v)) if rr.speed is None else _lerp(rr.speed, u[:, 1])
    if rr.turns is None:
        return ReferenceDraw(speed, np.broadcast_to(turn_t0, (n, K)).copy(), np.broadcast_to(turn_T, (n, K)).copy(),
                             np.broadcast_to(turn_angle, (n, K)).copy())
    count = _int_in(rr.turns, u[:, 0])
    gap = _lerp(rr.gap, u[:, 3:3 + K])
    dur = _lerp(rr.duration, u[:, 3 + K:3 + 2 * K])
    ang = np.deg2rad(_lerp(rr.angle_deg, u[:, 3 + 2 * K:3 + 3 * K]))
    if rr.direction == "both":
        ang = np.where(u[:, 3 + 3 * K:3 + 4 * K] < 0.5, -ang, ang)
    elif rr.direction == "right":
        ang = -ang
    start = _lerp(rr.first_turn, u[:, 2])
    t0 = np.empty((n, K))
    t = start
    for k in range(K):  # K <= 20 turn slots (not environments)
        t0[:, k] = t
        t = t + dur[:, k] + gap[:, k]
    used = np.arange(K) < count[:, None]
    return ReferenceDraw(speed, np.where(used, t0, np.inf), np.where(used, dur, 1.0), np.where(used, ang, 0.0))


def draw_init(cfg: ScenarioConfig, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode initial-offset bounds ``(offset (n,) m, heading_offset (n,) deg)``."""
    ri = cfg.randomize.init
    n = len(keys)
    off = np.full(n, cfg.init.offset)
    hdg = np.full(n, cfg.init.heading_offset_deg)
    if ri is None:
        return off, hdg
    u = _u(keys, _C_INIT, 2)
    if ri.offset is not None:
        off = _lerp(ri.offset, u[:, 0])
    if ri.heading_offset_deg is not None:
        hdg = _lerp(ri.heading_offset_deg, u[:, 1])
    return off, hdg


def draw_formation(cfg: ScenarioConfig, keys: np.ndarray, separation: np.ndarray, bearing: np.ndarray,
                   is_root: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-episode desired separations and bearings ``(n, N)`` (m, rad); the root's stay 0.

    Args:
        separation, bearing: ``(N,)`` configured ``L_d`` (m) and ``Psi_d`` (rad) of every robot.
        is_root: ``(N,)`` bool.
    """
    rf = cfg.randomize.formation
    n, N = len(keys), len(separation)
    sep = np.broadcast_to(separation, (n, N)).copy()
    brg = np.broadcast_to(bearing, (n, N)).copy()
    if rf is None:
        return sep, brg
    u = _u(keys, _C_FORMATION, 2 * N)
    if rf.separation is not None:
        sep = np.where(is_root, sep, _lerp(rf.separation, u[:, :N]))
    if rf.bearing_deg is not None:
        mag = np.deg2rad(_lerp(rf.bearing_deg, u[:, N:]))
        brg = np.where(is_root, brg, np.where(bearing < 0, -mag, mag))
    return sep, brg


def draw_plant(cfg: ScenarioConfig, keys: np.ndarray, mass: np.ndarray, inertia: np.ndarray,
               friction: np.ndarray) -> PlantDraw:
    """Per-episode plant parameters: each configured value times ``1 + pct/100 U(-1, 1)``.

    Args:
        mass, inertia: ``(N,)`` configured values (kg, kg m^2); friction: ``(N, 4)``.
    """
    rp = cfg.randomize.plant
    n, N = len(keys), len(mass)
    m = np.broadcast_to(mass, (n, N)).copy()
    inert = np.broadcast_to(inertia, (n, N)).copy()
    mu = np.broadcast_to(friction, (n, N, 4)).copy()
    if rp is None or not rp.active:
        return PlantDraw(m, inert, mu)
    u = 2.0 * _u(keys, _C_PLANT, 3 * N) - 1.0
    m = m * (1.0 + rp.mass_pct / 100.0 * u[:, :N])
    inert = inert * (1.0 + rp.inertia_pct / 100.0 * u[:, N:2 * N])
    mu = mu * (1.0 + rp.friction_pct / 100.0 * u[:, 2 * N:, None])
    return PlantDraw(m, inert, mu)


def draw_obstacles(ro: RandomizeObstacles, keys: np.ndarray, start: np.ndarray, robot_centres: np.ndarray,
                   body_radius: float) -> ObstacleDraw:
    """Random circles of ``n`` episodes.

    Args:
        ro: the ``randomize.obstacles`` section.
        keys: ``(n,)`` uint64 environment keys.
        start: ``(n, 3)`` reference start poses (the frame of ``x``, ``y``, ``heading_deg``).
        robot_centres: ``(n, N, 2)`` the robots' start disc centres (m), for ``clear_start``.
        body_radius: robot disc radius, m.

    Returns:
        :class:`ObstacleDraw` with ``M = ro.count[1]`` slots. Obstacle ``j`` takes its first
        candidate (of ``ro.tries``) whose edge is ``>= clear_start`` from every robot's disc
        edge and outside the lane ``|y| < ro.lane``; without one, or for ``j >= count``, the
        slot is unused.
    """
    n = len(keys)
    M, T = int(ro.count[1]), int(ro.tries)
    u = _u(keys, _C_OBSTACLES, 1 + M * T * 6)
    count = _int_in(ro.count, u[:, 0])
    c = u[:, 1:].reshape(n, M, T, 6)
    x = _lerp(ro.x, c[..., 0])
    y = _lerp(ro.y, c[..., 1])
    r = _lerp(ro.radius, c[..., 2])
    moving = c[..., 3] < ro.moving
    speed = np.where(moving, _lerp(ro.speed, c[..., 4]), 0.0)
    hdg = np.deg2rad(_lerp(ro.heading_deg, c[..., 5]))
    th0 = start[:, 2][:, None, None]
    cs, sn = np.cos(th0), np.sin(th0)
    wx = start[:, 0][:, None, None] + cs * x - sn * y
    wy = start[:, 1][:, None, None] + sn * x + cs * y
    # edge-to-edge distance of each candidate to the nearest robot disc: (n, M, T)
    dx = wx[..., None] - robot_centres[:, None, None, :, 0]
    dy = wy[..., None] - robot_centres[:, None, None, :, 1]
    gap = np.min(np.sqrt(dx * dx + dy * dy), axis=-1) - r - body_radius
    ok = (gap >= ro.clear_start) & (np.abs(y) - r >= ro.lane)
    first = np.argmax(ok, axis=-1)  # (n, M): first acceptable try
    found = np.take_along_axis(ok, first[..., None], axis=-1)[..., 0]
    used = found & (np.arange(M) < count[:, None])

    def pick(a: np.ndarray) -> np.ndarray:
        return np.take_along_axis(a, first[..., None], axis=-1)[..., 0]

    px, py, pr, ps, ph = pick(wx), pick(wy), pick(r), pick(speed), pick(hdg) + start[:, 2][:, None]
    center = np.where(used[..., None], np.stack((px, py), axis=-1), 0.0)
    velocity = np.where(used[..., None], np.stack((ps * np.cos(ph), ps * np.sin(ph)), axis=-1), 0.0)
    radius = np.where(used, pr, -np.inf)
    return ObstacleDraw(center, velocity, radius)
