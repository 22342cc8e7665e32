"""The virtual reference robot of the formation leader (eqs. 4 and 32).

The leader tracks a virtual unicycle ``(x_r, y_r, theta_r)`` driven by
``v_r(t)``, ``omega_r(t)`` (eq. 4 with the subscript ``ir``). Its velocity
profile is a closed-form function of time, twice differentiable as Section II-D
requires, so the laws that need ``omega_r_dot`` and ``omega_r_ddot`` (the
derivative of (33)) get them exactly.

Profiles (``ReferenceConfig.kind``):

* ``constant``: ``v_r = v``, ``omega_r = omega``.
* ``bump_turns``: straight runs joined by C^2 bump turns (MODEL.md):
  ``omega_r = dtheta * 140 u^3 (1-u)^3 / T``, ``u = (t - t0)/T`` on ``[0, 1]``,
  which turns the heading by exactly ``dtheta`` over ``T``.
* ``circle``: constant ``omega_r = v / radius`` (counter-clockwise for a
  positive radius).
* ``sinusoid``: ``omega_r = omega + amplitude sin(2 pi t / period + phase)``.
* ``figure_eight``: alternating full left and right loops, each of duration
  ``period / 2`` and made of two back-to-back bump half-turns of 180 deg (two
  congruent halves rotated by 180 deg, so every loop closes exactly and the
  path is a figure-eight through the start point, not a drifting chain of loops).
* ``waypoints``: straight segments between the waypoints at speed ``v``, every
  corner replaced by a bump turn of ``turn_duration`` placed so that its entry
  and exit tangents meet at the corner (the path runs exactly along each
  segment's line away from the corners and cuts the corners smoothly). The
  run starts at the first waypoint heading for the second. A segment must be
  long enough for the turns at its ends, and a corner cannot reverse the
  direction (180 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .elementwise import jitable, select, sincos_near

__all__ = [
    "bump_turn",
    "sine_turn",
    "reference_rk4",
    "Turn",
    "ReferenceConfig",
    "ReferenceProfile",
    "compile_reference",
    "bump_turn_rate",
    "bump_corner_distance",
    "MAX_REFERENCE_TURNS",
    "check_horizon",
]

KINDS = ("constant", "bump_turns", "circle", "sinusoid", "figure_eight", "waypoints")

#: Most bump turns a profile holds. Every physics step sums the terms of all of them (the
#: compiled step loops over the array), so construction and the step stay bounded: a
#: ``figure_eight`` generates four turns per period up to the horizon (``sim.max_cycles``
#: control samples) and is refused beyond this many (raise ``reference.period`` or lower
#: ``sim.max_cycles``); ``turns`` and ``waypoints`` lists are bounded alike.
MAX_REFERENCE_TURNS = 4096


def figure_eight_turn_count(period: float, horizon: float) -> int:
    """Number of bump turns :func:`compile_reference` generates for a ``figure_eight`` of ``period``
    (s) over ``horizon`` (s): four per period, up to ``horizon + period``."""
    return int(math.ceil((horizon + period) / (0.25 * period)))


def check_horizon(cfg: "ReferenceConfig", horizon: float) -> None:
    """``ValueError`` naming ``period`` if a ``figure_eight`` needs more than :data:`MAX_REFERENCE_TURNS`
    turns over ``horizon`` s (with the memory and the per-step work it would take)."""
    if cfg.kind != "figure_eight":
        return
    n = figure_eight_turn_count(cfg.period, horizon)
    if n > MAX_REFERENCE_TURNS:
        raise ValueError(
            f"period: a figure_eight of period {cfg.period:g} s over the episode horizon {horizon:g} s "
            f"(sim.max_cycles x control sample) needs {n:.3g} bump turns, more than the {MAX_REFERENCE_TURNS} "
            f"a reference profile holds (about {24 * n / 2**20:.3g} MiB, and every physics step sums them all); "
            f"raise reference.period to >= {4 * horizon / (MAX_REFERENCE_TURNS - 4):.3g} s or lower sim.max_cycles"
        )


@dataclass(frozen=True)
class Turn:
    """One C^2 bump turn of the reference heading.

    Attributes:
        t0: start time, s, >= 0.
        duration: ``T_turn``, s, > 0.
        angle_deg: total heading change, degrees (positive: left/counter-clockwise).
    """

    t0: float
    duration: float
    angle_deg: float

    def __post_init__(self) -> None:
        if not np.isfinite(self.t0) or self.t0 < 0:
            raise ValueError(f"t0: >= 0 s, got {self.t0}")
        if not np.isfinite(self.duration) or self.duration <= 0:
            raise ValueError(f"duration: > 0 s, got {self.duration}")
        if not np.isfinite(self.angle_deg):
            raise ValueError(f"angle_deg: finite degrees, got {self.angle_deg}")


@dataclass(frozen=True)
class ReferenceConfig:
    """Velocity profile and start pose of the virtual reference robot.

    Attributes:
        kind: one of ``constant, bump_turns, circle, sinusoid, figure_eight, waypoints``.
        v: linear speed ``v_r``, m/s, in (0, 20] (the paper: 5).
        omega: constant angular velocity part, rad/s, |omega| <= 5.
        turns: bump turns for ``bump_turns`` (Scenario I: one -90 deg turn at 22 s over 4 s).
        radius: circle radius for ``circle``, m, non-zero (sign: turning direction).
        amplitude: sinusoid amplitude, rad/s, >= 0.
        period: sinusoid period or figure-eight period, s, > 0.
        phase: sinusoid phase, rad.
        waypoints: ``((x, y), ...)`` in m for ``waypoints`` (at least two).
        turn_duration: corner turn duration for ``waypoints``, s, > 0.
        x0, y0: start of the reference (its axle-centre point), m.
        theta0_deg: start heading, degrees (ignored for ``waypoints``).
    """

    kind: str = "bump_turns"
    v: float = 5.0
    omega: float = 0.0
    turns: tuple[Turn, ...] = (Turn(22.0, 4.0, -90.0),)
    radius: float = 10.0
    amplitude: float = 0.3
    period: float = 20.0
    phase: float = 0.0
    waypoints: tuple[tuple[float, float], ...] = ()
    turn_duration: float = 2.0
    x0: float = 0.0
    y0: float = 0.0
    theta0_deg: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind: one of {list(KINDS)}, got {self.kind!r}")
        if not np.isfinite(self.v) or not 0 < self.v <= 20:
            raise ValueError(f"v: in (0, 20] m/s, got {self.v}")
        if not np.isfinite(self.omega) or abs(self.omega) > 5:
            raise ValueError(f"omega: in [-5, 5] rad/s, got {self.omega}")
        if self.kind == "circle" and (not np.isfinite(self.radius) or self.radius == 0):
            raise ValueError(f"radius: non-zero m, got {self.radius}")
        if not np.isfinite(self.amplitude) or self.amplitude < 0:
            raise ValueError(f"amplitude: >= 0 rad/s, got {self.amplitude}")
        if not np.isfinite(self.period) or self.period <= 0:
            raise ValueError(f"period: > 0 s, got {self.period}")
        if not np.isfinite(self.turn_duration) or self.turn_duration <= 0:
            raise ValueError(f"turn_duration: > 0 s, got {self.turn_duration}")
        if len(self.turns) > MAX_REFERENCE_TURNS:
            raise ValueError(f"turns: at most {MAX_REFERENCE_TURNS}, got {len(self.turns)}")
        if len(self.waypoints) > MAX_REFERENCE_TURNS + 1:
            raise ValueError(f"waypoints: at most {MAX_REFERENCE_TURNS + 1}, got {len(self.waypoints)}")
        if self.kind == "waypoints":
            if len(self.waypoints) < 2:
                raise ValueError(f"waypoints: at least two (x, y) points, got {len(self.waypoints)}")
            pts = np.asarray(self.waypoints, dtype=float)
            if pts.shape[1:] != (2,) or not np.all(np.isfinite(pts)):
                raise ValueError("waypoints: a list of finite (x, y) pairs in m")
            if np.any(np.hypot(*np.diff(pts, axis=0).T) == 0):
                raise ValueError("waypoints: consecutive waypoints must differ")
            _waypoint_schedule(pts, self.v, self.turn_duration)  # segment lengths vs turns
        for name in ("x0", "y0", "theta0_deg", "phase"):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: finite, got {getattr(self, name)}")


@dataclass(frozen=True)
class ReferenceProfile:
    """Compiled profile: start pose and the arrays of its terms."""

    v: float
    omega: float
    turn_t0: np.ndarray  # (K,)
    turn_T: np.ndarray  # (K,)
    turn_angle: np.ndarray  # (K,) rad
    amplitude: float
    period: float
    phase: float
    start: np.ndarray  # (3,) x0, y0, theta0

    def velocities(self, t: np.ndarray) -> np.ndarray:
        """``(v_r, omega_r, v_r', omega_r', v_r'', omega_r'')`` at times ``t``.

        Args:
            t: ``(...)`` times in s.

        Returns:
            ``(..., 6)``; ``v_r`` is constant, so its derivatives are 0.
        """
        t = np.asarray(t, dtype=float)
        w, wd, wdd = bump_turn_rate(t, self.turn_t0, self.turn_T, self.turn_angle)
        w = w + self.omega
        if self.amplitude:
            sw, swd, swdd = sine_turn(t, self.amplitude, self.period, self.phase)
            w, wd, wdd = w + sw, wd + swd, wdd + swdd
        v = np.full_like(t, self.v)
        z = np.zeros_like(t)
        return np.stack((v, w, z, wd, z, wdd), axis=-1)


def bump_turn_rate(
    t: np.ndarray, t0: np.ndarray, T: np.ndarray, angle: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sum of C^2 bump turns (MODEL.md, Scenario I) and its two derivatives.

    ``omega = angle * 140 u^3 (1-u)^3 / T`` for ``u = (t - t0)/T`` in ``[0, 1]``,
    zero outside; ``int omega dt = angle`` exactly.

    Args:
        t: ``(...)`` times (s); t0, T, angle: ``(K,)`` turn starts (s), durations (s), angles (rad).

    Returns:
        ``omega, omega_dot, omega_ddot``, each ``(...)``.
    """
    if t0.size == 0:
        z = np.zeros_like(t)
        return z, z.copy(), z.copy()
    w, wd, wdd = bump_turn(t[..., None], t0, T, angle)
    return w.sum(-1), wd.sum(-1), wdd.sum(-1)


@jitable
def bump_turn(t, t0, T, angle):
    """One C^2 bump turn (MODEL.md, Scenario I) and its two derivatives at ``t``; element-wise.

    ``omega = angle 140 u^3 (1-u)^3 / T`` for ``u = (t - t0)/T`` in ``(0, 1)``, else 0
    (rad/s, rad/s^2, rad/s^3); ``t``, ``t0``, ``T`` in s, ``angle`` in rad.
    """
    u = (t - t0) / T
    inside = (u > 0.0) & (u < 1.0)
    u = select(inside, u, 0.0)
    w1 = 1.0 - u
    c = 140.0 * angle
    u2, u3 = u * u, u * u * u
    w12, w13 = w1 * w1, w1 * w1 * w1
    return (select(inside, c * u3 * w13 / T, 0.0), select(inside, c * (3 * u2 * w13 - 3 * u3 * w12) / (T * T), 0.0),
            select(inside, c * (6 * u * w13 - 18 * u2 * w12 + 6 * u3 * w1) / (T * T * T), 0.0))


@jitable
def sine_turn(t, amplitude, period, phase):
    """Sinusoidal turn rate ``A sin(2 pi t / P + phase)`` and its two derivatives at ``t``; element-wise."""
    k = 2.0 * np.pi / period
    arg = k * t + phase
    sa = np.sin(arg)
    return amplitude * sa, amplitude * k * np.cos(arg), -(amplitude * k * k * sa)


@jitable
def reference_rk4(x, y, th, v0, vh, v1, w0, wh, w1, dt):
    """One RK4 step of the virtual unicycle (4), ``(v_r cos th, v_r sin th, omega_r)``; element-wise.

    ``(v0, w0)``, ``(vh, wh)``, ``(v1, w1)``: reference velocities at ``t``,
    ``t + dt/2`` and ``t + dt`` (m/s, rad/s). Returns the pose ``(x, y, th)`` after ``dt``.
    """
    h = 0.5 * dt
    s1, c1 = np.sin(th), np.cos(th)
    s2, c2 = sincos_near(s1, c1, th, th + h * w0)
    s3, c3 = sincos_near(s1, c1, th, th + h * wh)
    s4, c4 = sincos_near(s1, c1, th, th + dt * wh)
    k = dt / 6.0
    return (x + k * (v0 * c1 + 2 * (vh * c2) + 2 * (vh * c3) + v1 * c4),
            y + k * (v0 * s1 + 2 * (vh * s2) + 2 * (vh * s3) + v1 * s4),
            th + k * (w0 + 2 * wh + 2 * wh + w1))


# Gauss-Legendre nodes on [0, 1] and the normalised heading of a bump turn,
# B(u) = int_0^u 140 s^3 (1-s)^3 ds = 35u^4 - 84u^5 + 70u^6 - 20u^7.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(64)
_GL_U = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
_GL_B = 35 * _GL_U**4 - 84 * _GL_U**5 + 70 * _GL_U**6 - 20 * _GL_U**7


def bump_corner_distance(angle: np.ndarray | float, v: float, T: float) -> np.ndarray:
    """Distance from a bump turn's entry point to the intersection of its entry
    and exit tangents (equal to the distance from there to the exit point, by
    symmetry), in m.

    A turn of ``angle`` rad over ``T`` s at speed ``v`` displaces the unicycle
    by ``v T int_0^1 (cos, sin)(angle B(u)) du``; its tangents meet at
    ``D = dx - dy cot(angle)`` ahead of the entry point (``v T / 2`` for a
    vanishing angle, infinite for a reversal).
    """
    angle = np.atleast_1d(np.asarray(angle, dtype=float))
    ph = angle[:, None] * _GL_B
    dx = np.sum(_GL_W * np.cos(ph), axis=-1)
    dy = np.sum(_GL_W * np.sin(ph), axis=-1)
    s = np.sin(angle)
    small = np.abs(angle) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        D = np.where(small, 0.5, np.where(np.abs(s) < 1e-12, np.inf, dx - dy * np.cos(angle) / s))
    return v * T * D


def _waypoint_schedule(pts: np.ndarray, v: float, T: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment headings, turn start times and turn angles of a waypoint path.

    The turn at corner ``k`` starts when the unicycle is ``D_k`` (see
    :func:`bump_corner_distance`) before the corner, so that it leaves the turn
    ``D_k`` after the corner on the next segment's line.

    Raises ``ValueError`` naming the segment if it is shorter than the turns at
    its ends need (or a corner reverses the direction).
    """
    seg = np.diff(pts, axis=0)
    heading = np.arctan2(seg[:, 1], seg[:, 0])
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    dth = np.arctan2(np.sin(np.diff(heading)), np.cos(np.diff(heading)))
    D = bump_corner_distance(dth, v, T) if dth.size else np.zeros(0)
    need = np.zeros_like(lengths)
    need[:-1] += D
    need[1:] += D
    for k in range(len(lengths)):
        if not lengths[k] >= need[k]:
            raise ValueError(
                f"waypoints: segment {k} from {tuple(pts[k])} to {tuple(pts[k + 1])} is "
                f"{lengths[k]:.4g} m long but its corner turns need {need[k]:.4g} m at v = {v} m/s "
                f"and turn_duration = {T} s (a 180 deg reversal is never possible); "
                f"lower turn_duration or v, or move the waypoints apart"
            )
    t0 = np.zeros(len(dth))
    t = 0.0  # time at the start of the straight part of segment k
    entry = 0.0  # distance already covered on segment k when its straight part starts
    for k in range(len(dth)):
        t0[k] = t + (lengths[k] - entry - D[k]) / v
        t = t0[k] + T
        entry = D[k]
    return heading, t0, dth


def compile_reference(cfg: ReferenceConfig, horizon: float) -> ReferenceProfile:
    """Turn a :class:`ReferenceConfig` into a :class:`ReferenceProfile`.

    Args:
        cfg: the validated configuration.
        horizon: the longest run that will be simulated, s (figure-eight turns
            are generated up to it).
    """
    start = np.array([cfg.x0, cfg.y0, np.deg2rad(cfg.theta0_deg)])
    omega, amplitude = cfg.omega, 0.0
    t0: list[float] = []
    T: list[float] = []
    ang: list[float] = []
    if cfg.kind == "bump_turns":
        for tr in cfg.turns:
            t0.append(tr.t0)
            T.append(tr.duration)
            ang.append(np.deg2rad(tr.angle_deg))
    elif cfg.kind == "circle":
        omega = cfg.omega + cfg.v / cfg.radius
    elif cfg.kind == "sinusoid":
        amplitude = cfg.amplitude
    elif cfg.kind == "figure_eight":
        # Each loop (period / 2) is two bump half-turns of +/-pi: the second half
        # is the first rotated by pi, so the loop closes exactly.
        check_horizon(cfg, horizon)  # bounded: at most MAX_REFERENCE_TURNS
        quarter = 0.25 * cfg.period
        k = 0
        while k * quarter < horizon + cfg.period:
            t0.append(k * quarter)
            T.append(quarter)
            ang.append(np.pi if (k // 2) % 2 == 0 else -np.pi)
            k += 1
    elif cfg.kind == "waypoints":
        pts = np.asarray(cfg.waypoints, dtype=float)
        heading, t_start, dth = _waypoint_schedule(pts, cfg.v, cfg.turn_duration)
        start = np.array([pts[0, 0], pts[0, 1], heading[0]])
        t0.extend(t_start.tolist())
        T.extend([cfg.turn_duration] * len(t_start))
        ang.extend(dth.tolist())
    return ReferenceProfile(
        v=cfg.v,
        omega=omega,
        turn_t0=np.asarray(t0, dtype=float),
        turn_T=np.asarray(T, dtype=float),
        turn_angle=np.asarray(ang, dtype=float),
        amplitude=amplitude,
        period=cfg.period,
        phase=cfg.phase,
        start=start,
    )
