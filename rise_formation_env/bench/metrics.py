"""Table II metrics of one episode, as pure functions of its recorded history.

Every quantity is computed from the **true** (noise-free) geometry the
environment reports in ``infos`` (MODEL.md: a controller sees the noisy
measurements, the metrics never do):

=========================  ==========================================================
metric                     definition
=========================  ==========================================================
steady state               the samples with ``t >= t_end - 0.5 (t_end - t_0)``: the
                           last 50 % of the run (MODEL.md, Scenario I)
separation error (m)       time average over the steady state of ``|L_d - L|``,
                           per follower (Table II, first row)
bearing error (rad)        time average over the steady state of
                           ``|wrap(Psi_d - Psi)|``, per follower (Table II, second row)
collisions                 number of collision *onsets* per robot (a robot's
                           clearance going from > 0 to <= 0), and steps in collision
min clearance (m)          smallest disc-to-obstacle-edge and disc-to-disc gap of
                           each robot over the whole run (``inf`` when there is
                           nothing to hit)
saturation time (s)        control samples in which any wheel torque of the robot
                           was at ``tau_max`` times the control sample
control effort             RMS wheel torque ``sqrt(mean_t (tau_R^2 + tau_L^2) / 2)``
                           (N m) and ``int ||tau||^2 dt`` (N^2 m^2 s), whole run
=========================  ==========================================================

The samples are the ones the environment returns: the reset observation at
``t_0`` and one per control sample after it, uniformly spaced, so a time
average is the arithmetic mean of the samples in the window.

A run that ends before its horizon (divergence, or a collision with
``termination.on_collision``) has no steady state: its errors are ``nan`` and
:attr:`EpisodeMetrics.completed` is ``False``; its clearance, collisions,
saturation and effort are still reported over the part that ran.

:class:`HistoryRecorder` turns the per-step ``infos`` of a ParallelEnv loop (or
the ``(E, N)`` info arrays of a batched env: ``E`` episodes side by side) into
:class:`EpisodeHistory` objects.
"""

from __future__ import annotations

import math
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..sim.formation import wrap_angle

__all__ = [
    "STEADY_STATE_FRACTION",
    "EpisodeHistory",
    "EpisodeMetrics",
    "HistoryRecorder",
    "steady_state_mask",
    "steady_state_errors",
    "collision_events",
    "min_clearance",
    "saturation_time",
    "control_effort",
    "convergence_summary",
    "episode_metrics",
]

#: Length of the final window of :func:`convergence_summary`, s.
FINAL_WINDOW_S = 5.0

#: Fraction of the run, counted from its end, that is the steady state (MODEL.md).
STEADY_STATE_FRACTION = 0.5


# ---------------------------------------------------------------------------
# Pure functions on arrays
# ---------------------------------------------------------------------------


def steady_state_mask(t: np.ndarray, fraction: float = STEADY_STATE_FRACTION) -> np.ndarray:
    """Samples in the last ``fraction`` of the run.

    Args:
        t: ``(T,)`` sample times, s, non-decreasing; ``t[0]`` is the start.
        fraction: in (0, 1].

    Returns:
        ``(T,)`` bool, true where ``t >= t[-1] - fraction (t[-1] - t[0])``.
    """
    t = np.asarray(t, dtype=float)
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction: in (0, 1], got {fraction}")
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t: a non-empty (T,) array, got shape {t.shape}")
    start = t[-1] - fraction * (t[-1] - t[0])
    # a tolerance of a nanosecond keeps t = 20.000000000001 vs 20 from dropping a sample
    return t >= start - 1e-9


def steady_state_errors(
    t: np.ndarray,
    separation_error: np.ndarray,
    bearing_error: np.ndarray,
    fraction: float = STEADY_STATE_FRACTION,
) -> tuple[np.ndarray, np.ndarray]:
    """Average steady-state formation errors of Table II.

    Args:
        t: ``(T,)`` sample times, s.
        separation_error: ``(T, F)`` true ``L_d - L`` per follower, m.
        bearing_error: ``(T, F)`` true ``Psi_d - Psi`` per follower, rad (wrapped here again).
        fraction: steady-state fraction of the run.

    Returns:
        ``(F,)`` mean ``|L_d - L|`` (m) and ``(F,)`` mean ``|wrap(Psi_d - Psi)|`` (rad)
        over the samples of :func:`steady_state_mask`.
    """
    mask = steady_state_mask(t, fraction)
    sep = np.abs(np.asarray(separation_error, dtype=float)[mask])
    brg = np.abs(wrap_angle(np.asarray(bearing_error, dtype=float)[mask]))
    return sep.mean(axis=0), brg.mean(axis=0)


def collision_events(collision: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Collision onsets and steps in collision.

    Args:
        collision: ``(T, N)`` bool, robot in contact at each sample.

    Returns:
        ``(N,)`` int number of onsets (a sample in contact whose predecessor was
        not; a contact at the first sample counts as one) and ``(N,)`` int
        number of samples in contact.
    """
    c = np.asarray(collision, dtype=bool)
    if c.shape[0] == 0:
        z = np.zeros(c.shape[1:], dtype=np.int64)
        return z, z
    prev = np.concatenate((np.zeros((1,) + c.shape[1:], dtype=bool), c[:-1]), axis=0)
    return np.sum(c & ~prev, axis=0).astype(np.int64), np.sum(c, axis=0).astype(np.int64)


def min_clearance(clearance: np.ndarray) -> np.ndarray:
    """``(N,)`` smallest clearance of each robot over ``(T, N)`` samples (``inf`` if none)."""
    c = np.asarray(clearance, dtype=float)
    if c.shape[0] == 0:
        return np.full(c.shape[1:], np.inf)
    return np.min(c, axis=0)


def saturation_time(saturated: np.ndarray, dt_control: float) -> np.ndarray:
    """``(N,)`` seconds each robot spent with a wheel torque at its bound.

    Args:
        saturated: ``(T, N)`` bool per control sample.
        dt_control: control sample, s.
    """
    return np.sum(np.asarray(saturated, dtype=bool), axis=0) * float(dt_control)


def control_effort(tau: np.ndarray, dt_control: float) -> tuple[np.ndarray, np.ndarray]:
    """Control effort of each robot.

    Args:
        tau: ``(T, N, 2)`` applied wheel torques ``(tau_R, tau_L)``, N m, one
            row per control sample.
        dt_control: control sample, s.

    Returns:
        ``(N,)`` RMS wheel torque ``sqrt(mean_t (tau_R^2 + tau_L^2) / 2)`` (N m) and
        ``(N,)`` ``sum_t ||tau||^2 dt`` (N^2 m^2 s).
    """
    tau = np.asarray(tau, dtype=float)
    if tau.shape[0] == 0:
        z = np.zeros(tau.shape[1:-1])
        return z, z
    sq = tau[..., 0] ** 2 + tau[..., 1] ** 2
    return np.sqrt(np.mean(sq, axis=0) / 2.0), np.sum(sq, axis=0) * float(dt_control)


def convergence_summary(
    t: np.ndarray,
    separation_error: np.ndarray,
    bearing_error: np.ndarray,
    window_s: float = FINAL_WINDOW_S,
) -> dict[str, np.ndarray]:
    """How the errors evolve: peak, last window and the window before it.

    Used to check the asymptotic-convergence claim (Theorems 1-3): the error
    should fall well below its peak and not grow at the end of the run.

    Args:
        t: ``(T,)`` sample times, s.
        separation_error, bearing_error: ``(T, F)`` true errors (m, rad).
        window_s: window length, s.

    Returns:
        ``(F,)`` arrays ``peak_separation``, ``final_separation`` (mean ``|L_d - L|``
        over ``t > t_end - window_s``), ``previous_separation`` (mean over the
        window before it), and the same three for the bearing (``|wrap(.)|``).
    """
    t = np.asarray(t, dtype=float)
    sep = np.abs(np.asarray(separation_error, dtype=float))
    brg = np.abs(wrap_angle(np.asarray(bearing_error, dtype=float)))
    end = t[-1]
    final = t > end - window_s + 1e-9
    prev = (t > end - 2 * window_s + 1e-9) & ~final
    out = {}
    for key, a in (("separation", sep), ("bearing", brg)):
        out[f"peak_{key}"] = np.max(a, axis=0)
        out[f"final_{key}"] = np.mean(a[final], axis=0)
        out[f"previous_{key}"] = np.mean(a[prev], axis=0) if np.any(prev) else np.full(a.shape[1], np.nan)
    return out


# ---------------------------------------------------------------------------
# One episode
# ---------------------------------------------------------------------------


@dataclass
class EpisodeHistory:
    """The recorded infos of one episode (true geometry), as arrays.

    Attributes:
        robots: names of the recorded robots (columns), root first if recorded.
        followers: the recorded robots that follow a leader (Table II columns).
        dt_control: control sample, s.
        horizon_s: the scenario's nominal run length, s (``max_cycles * dt_control``).
        t: ``(T,)`` sample times, s (reset sample first).
        separation_error, bearing_error: ``(T, N)`` true ``L_d - L`` (m),
            ``wrap(Psi_d - Psi)`` (rad); 0 for the root.
        ref_error: ``(T, 3)`` the root's ``e_i`` of (32) (zeros if the root is not recorded).
        clearance_obstacles, clearance_robots: ``(T, N)`` m.
        collision, saturated: ``(T, N)`` bool.
        tau: ``(T, N, 2)`` applied wheel torques, N m (the reset sample's are 0).
        pose: ``(P, N, 3)`` front-point poses every ``pose_stride`` samples (and the last).
        pose_t: ``(P,)`` their times.
        diverged: whether the env flagged divergence; ``divergence_time`` (s)
            and ``divergence_cause`` say when and why.
        ended: ``"horizon"`` (truncated at ``max_cycles``), ``"diverged"``,
            ``"collision"`` (terminated on collision) or ``"policy"`` (the policy
            returned a non-finite action, which ends the run as a divergence).
    """

    robots: tuple[str, ...]
    followers: tuple[str, ...]
    dt_control: float
    horizon_s: float
    t: np.ndarray
    separation_error: np.ndarray
    bearing_error: np.ndarray
    ref_error: np.ndarray
    clearance_obstacles: np.ndarray
    clearance_robots: np.ndarray
    collision: np.ndarray
    saturated: np.ndarray
    tau: np.ndarray
    pose: np.ndarray
    pose_t: np.ndarray
    diverged: bool = False
    divergence_time: float | None = None
    divergence_cause: str = ""
    ended: str = "horizon"
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def follower_columns(self) -> list[int]:
        return [self.robots.index(f) for f in self.followers]

    def downsample(self, stride: int) -> "EpisodeHistory":
        """A copy keeping every ``stride``-th sample (and the last), for figures.

        Per-sample arrays are thinned; ``pose`` and ``extra`` are kept as they are.
        """
        stride = max(1, int(stride))
        n = len(self.t)
        idx = np.unique(np.r_[np.arange(0, n, stride), n - 1]) if n else np.arange(0)
        kw = {f: getattr(self, f)[idx] for f in (
            "t", "separation_error", "bearing_error", "ref_error", "clearance_obstacles",
            "clearance_robots", "collision", "saturated", "tau")}
        return dataclasses.replace(self, **kw)


@dataclass
class EpisodeMetrics:
    """Metrics of one episode (see the module docstring for the definitions).

    Per-robot values are dicts keyed by robot name; errors only for followers.
    """

    separation_error_m: dict[str, float]
    bearing_error_rad: dict[str, float]
    collisions: dict[str, int]
    collision_steps: dict[str, int]
    min_clearance_obstacles_m: dict[str, float]
    min_clearance_robots_m: dict[str, float]
    saturation_time_s: dict[str, float]
    effort_rms_Nm: dict[str, float]
    effort_integral: dict[str, float]
    leader_position_error_m: float
    leader_heading_error_rad: float
    sim_time_s: float
    completed: bool
    ended: str
    diverged: bool
    divergence_time_s: float | None
    divergence_cause: str
    convergence: dict[str, dict[str, float]] = field(default_factory=dict)


def episode_metrics(h: EpisodeHistory, fraction: float = STEADY_STATE_FRACTION) -> EpisodeMetrics:
    """All metrics of one recorded episode."""
    completed = h.ended == "horizon" and not h.diverged
    cols = h.follower_columns()
    if completed and len(h.t) > 0:
        sep, brg = steady_state_errors(h.t, h.separation_error[:, cols], h.bearing_error[:, cols], fraction)
        mask = steady_state_mask(h.t, fraction)
        lead_pos = float(np.mean(np.hypot(h.ref_error[mask, 0], h.ref_error[mask, 1])))
        lead_hdg = float(np.mean(np.abs(wrap_angle(h.ref_error[mask, 2]))))
        conv = convergence_summary(h.t, h.separation_error[:, cols], h.bearing_error[:, cols])
    else:
        sep = brg = np.full(len(cols), np.nan)
        lead_pos = lead_hdg = math.nan
        conv = {}
    onsets, steps = collision_events(h.collision)
    # the first row of tau/saturated belongs to the reset sample (nothing applied yet)
    sat = saturation_time(h.saturated[1:], h.dt_control)
    rms, integ = control_effort(h.tau[1:], h.dt_control)
    cl_o = min_clearance(h.clearance_obstacles)
    cl_r = min_clearance(h.clearance_robots)

    def per(values, names=h.robots, cast=float):
        return {n: cast(v) for n, v in zip(names, values)}

    return EpisodeMetrics(
        separation_error_m=per(sep, h.followers),
        bearing_error_rad=per(brg, h.followers),
        collisions=per(onsets, cast=int),
        collision_steps=per(steps, cast=int),
        min_clearance_obstacles_m=per(cl_o),
        min_clearance_robots_m=per(cl_r),
        saturation_time_s=per(sat),
        effort_rms_Nm=per(rms),
        effort_integral=per(integ),
        leader_position_error_m=lead_pos,
        leader_heading_error_rad=lead_hdg,
        sim_time_s=float(h.t[-1] - h.t[0]) if len(h.t) else 0.0,
        completed=completed,
        ended=h.ended,
        diverged=bool(h.diverged),
        divergence_time_s=h.divergence_time,
        divergence_cause=h.divergence_cause,
        convergence={k: {f: float(x) for f, x in zip(h.followers, v)} for k, v in conv.items()},
    )


# ---------------------------------------------------------------------------
# Recording
# ---------------------------------------------------------------------------


_PER_ROBOT = ("separation_error", "bearing_error", "clearance_obstacles", "clearance_robots", "collision",
              "saturated", "tau")


def info_arrays(infos: Mapping[str, Mapping[str, Any]], robots: Sequence[str], root: str | None) -> dict:
    """A ParallelEnv ``infos`` dict (agent -> info) as the batched info arrays of one
    environment over ``robots``: ``(1, N, ...)`` / ``(1,)`` (what :meth:`HistoryRecorder.append` reads)."""
    rows = [infos[a] for a in robots]
    i0 = rows[0]
    ref = infos[root]["ref_error"] if root is not None and root in infos else np.zeros(3)
    d_at = i0.get("divergence_time")
    out = {k: np.array([[i[k] for i in rows]]) for k in _PER_ROBOT + ("pose",)}
    out.update(t=np.array([i0["t"]], dtype=float), ref_error=np.array([ref], dtype=float),
               diverged=np.array([bool(i0.get("diverged"))]),
               divergence_time=np.array([math.nan if d_at is None else d_at], dtype=float),
               divergence_cause=np.array([str(i0.get("divergence_cause", ""))]))
    return out


class HistoryRecorder:
    """Records ``E`` episodes that run side by side, one array write per field and step.

    ``E = 1`` records a ParallelEnv loop (:meth:`append_infos` with its
    ``infos`` dicts); ``E > 1`` a batched env (:meth:`append` with the
    ``(E, N, ...)`` arrays of ``vector.batch_infos``). Every environment is
    recorded at every step; environment ``e`` keeps the samples up to the end of
    its first episode (:meth:`end`), so :meth:`history` of ``e`` is what a
    recorder fed with that environment's infos alone gives.

    Args:
        robots: names of the robots to record (columns), e.g. ``env.possible_agents``.
        root: name of the formation leader (its ``ref_error`` is recorded), or ``None``.
        followers: the recorded robots that follow a leader.
        dt_control: control sample, s.
        horizon_s: nominal run length, s.
        capacity: expected number of samples (``max_cycles + 1``); grows if exceeded.
        pose_stride: keep every ``pose_stride``-th pose (for figures); errors,
            clearances and torques are kept at every sample.
        num_envs: ``E``.
        columns: indices of :attr:`robots` in the arrays given to :meth:`append`
            (default: the arrays hold exactly :attr:`robots`, in order).
    """

    def __init__(self, robots: Sequence[str], root: str | None, followers: Sequence[str], dt_control: float,
                 horizon_s: float, capacity: int = 1024, pose_stride: int = 10, num_envs: int = 1,
                 columns: Sequence[int] | None = None):
        E, n = int(num_envs), len(robots)
        self.E = E
        self.robots = tuple(robots)
        self.root = root
        self.followers = tuple(followers)
        self.dt_control = float(dt_control)
        self.horizon_s = float(horizon_s)
        self.cols = np.arange(n) if columns is None else np.asarray(columns, dtype=np.int64)
        self._all_cols = bool(np.array_equal(self.cols, np.arange(len(self.cols))))
        self.pose_stride = max(1, int(pose_stride))
        cap = max(1, int(capacity))
        self._t = np.zeros((cap, E))
        self._ref = np.zeros((cap, E, 3))
        self._a = {k: np.zeros((cap, E, n) + ((2,) if k == "tau" else ()),
                               dtype=bool if k in ("collision", "saturated") else float) for k in _PER_ROBOT}
        self._pose: list[np.ndarray] = []
        self._pose_k: list[int] = []
        self._last_pose = np.zeros((E, n, 3))
        self._n = 0
        self.length = np.zeros(E, dtype=np.int64)  # valid samples per env
        self.live = np.ones(E, dtype=bool)
        self.diverged = np.zeros(E, dtype=bool)
        self.divergence_time: list[float | None] = [None] * E
        self.divergence_cause = [""] * E
        self.ended = ["horizon"] * E
        self._extra: list[dict[str, list]] = [{} for _ in range(E)]
        self._extra_t: list[list[float]] = [[] for _ in range(E)]

    def _grow(self) -> None:
        cap = 2 * self._t.shape[0]

        def grow(a):
            new = np.zeros((cap,) + a.shape[1:], dtype=a.dtype)
            new[: a.shape[0]] = a
            return new

        self._t, self._ref = grow(self._t), grow(self._ref)
        self._a = {k: grow(v) for k, v in self._a.items()}

    # -- one sample ------------------------------------------------------
    def append(self, ia: Mapping[str, np.ndarray]) -> None:
        """Append one step of batched info arrays (``(E, N, ...)`` over :attr:`cols`, ``(E,)``)."""
        k = self._n
        if k >= self._t.shape[0]:
            self._grow()
        c = None if self._all_cols else self.cols
        self._t[k] = ia["t"]
        self._ref[k] = ia["ref_error"]
        for name in _PER_ROBOT:
            v = ia[name]
            self._a[name][k] = v if c is None else v[:, c]
        pose = ia["pose"] if c is None else ia["pose"][:, c]
        if k % self.pose_stride == 0:
            self._pose.append(np.array(pose, dtype=float))
            self._pose_k.append(k)
        live = self.live
        self._last_pose[live] = pose[live]
        self.length[live] = k + 1
        new_div = live & np.asarray(ia["diverged"], dtype=bool) & ~self.diverged
        for e in np.flatnonzero(new_div):
            t_div = float(ia["divergence_time"][e])
            self.mark_diverged(t_div if np.isfinite(t_div) else None, str(ia["divergence_cause"][e]), e=e)
        self._n = k + 1

    def append_infos(self, infos: Mapping[str, Mapping[str, Any]]) -> None:
        """Append one sample from a ParallelEnv ``infos`` dict (agent -> info); ``E = 1``."""
        self.append(info_arrays(infos, self.robots, self.root))

    def append_extra(self, t: Sequence[float], values: Mapping[str, Any]) -> None:
        """Diagnostics (e.g. a policy's NN weight norm) of every live environment at times ``t``
        ``(E,)``: ``values[name]`` is ``(E, ...)``; they end up in :attr:`EpisodeHistory.extra`
        as ``name -> (P, ...)`` arrays plus ``"t"``."""
        for e in np.flatnonzero(self.live):
            self._extra_t[e].append(float(t[e]))
            for name, v in values.items():
                self._extra[e].setdefault(name, []).append(np.array(np.asarray(v)[e], dtype=float))

    def mark_diverged(self, time: float | None, cause: str, ended: str = "diverged", e: int = 0) -> None:
        """Flag environment ``e``'s episode as diverged at ``time`` (s) for ``cause``."""
        self.diverged[e] = True
        self.divergence_time[e] = None if time is None else float(time)
        self.divergence_cause[e] = str(cause)
        self.ended[e] = ended

    def end(self, ended: str, e: int = 0) -> None:
        """Environment ``e``'s first episode is over (``horizon``/``collision``, unless it diverged)."""
        self.live[e] = False
        if not self.diverged[e]:
            self.ended[e] = ended

    def __len__(self) -> int:
        return self._n

    # -- result ------------------------------------------------------------
    def history(self, e: int = 0) -> EpisodeHistory:
        """The recorded episode of environment ``e``."""
        n = int(self.length[e])
        poses = [p[e] for p, k in zip(self._pose, self._pose_k) if k < n]
        pose_t = [float(self._t[k, e]) for k in self._pose_k if k < n]
        if n and (not self._pose_k or (n - 1) not in self._pose_k):
            poses.append(self._last_pose[e].copy())
            pose_t.append(float(self._t[n - 1, e]))
        ex = self._extra[e]
        return EpisodeHistory(
            robots=self.robots,
            followers=self.followers,
            dt_control=self.dt_control,
            horizon_s=self.horizon_s,
            t=self._t[:n, e].copy(),
            ref_error=self._ref[:n, e].copy(),
            pose=np.array(poses, dtype=float).reshape((len(poses), len(self.robots), 3)),
            pose_t=np.array(pose_t, dtype=float),
            diverged=bool(self.diverged[e]),
            divergence_time=self.divergence_time[e],
            divergence_cause=self.divergence_cause[e],
            ended=self.ended[e],
            extra=({"t": np.array(self._extra_t[e])} | {k: np.array(v) for k, v in ex.items()})
            if self._extra_t[e] else {},
            **{k: v[:n, e].copy() for k, v in self._a.items()},
        )
