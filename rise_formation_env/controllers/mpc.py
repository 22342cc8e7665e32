"""Model-predictive reference controller (not in the paper): ``controllers.make("mpc", env)``.

The field's usual comparison for formation control among obstacles. Per
follower, every ``dt`` seconds (the MPC step, 20-50 Hz; a whole number of the
env's control samples), one quadratic programme over ``horizon`` steps of the
follower's own kinematics (eq. 2, the front-point unicycle
``ẋ = v cos θ - d ω sin θ``, ``ẏ = v sin θ + d ω cos θ``, ``θ̇ = ω``):

* *frame*: the follower's body axes at the solve, origin at its front point
  (everything it uses is measured in these axes: no world positions);
* *tracking*: its formation slot, predicted over the horizon from the
  separation-bearing geometry of eqs. (5)-(7) as the follower observes it: the
  leader's axle centre is at ``-L (cos(Ψ + θ_ij), sin(Ψ + θ_ij))`` (measured
  ``L``, ``Ψ``, broadcast heading ``θ_i``), moves as a unicycle with the
  leader's broadcast ``(v_i, ω_i)`` held, and the slot is that point plus
  ``L_d (cos(Ψ_d + θ_i(t)), sin(Ψ_d + θ_i(t)))`` (eq. 5); cost
  ``w_position |p_k - slot_k|²`` (``terminal_factor`` times that at the last
  step), ``w_heading (θ_k - θ_i(t_k))²`` and input smoothness
  ``w_dv Δv² + w_domega Δω²``;
* *clearance*: every sensed obstacle point and robot (with ``obstacles.sensing:
  k_nearest`` the k nearest of each channel, moving with their measured
  velocities; with the paper's sensing the one nearest reading ``s_j, θ_js``,
  taken static) gives the half-plane through that point, normal to the line from
  the disc centre to it, and the predicted disc centre must stay
  ``body_radius + clearance`` (``robot_clearance`` for robots) behind it, minus a
  slack ``σ ≥ 0`` per point penalised by ``w_slack σ² + w_slack_linear σ``
  (the QP is always feasible). For a convex obstacle the half-plane through the
  nearest edge point holds the whole obstacle, so the constraint is
  conservative, never optimistic;
* *linearisation*: the previous plan shifted by one step (SQP-style, one QP per
  solve) -- the dynamics are linearised along it, and so is the body offset of
  the disc centre in the clearance rows;
* *solver*: OSQP (the ``mpc`` extra), warm-started from the shifted plan, a
  fixed ``max_iter`` and a fixed ρ-adaptation interval, so that the same seed
  gives the same trajectory bit for bit (a wall-clock ``time_limit`` is opt-in
  and gives that up).

The first input ``(v_c, ω_c)`` of the plan is held until the next solve and
tracked by the inner loop: in ``action_mode: velocity`` the env's (``action.inner_loop``), in
torque mode the NN/RISE torque law of :class:`.policies.NNRISEPolicy` (eqs.
(19)-(21), (30), (31), with the switches of ``nn_rise``'s
``stabilised_high_gain``): this class *is* that policy with its follower
kinematic law (10) replaced by the MPC command (``v̇_c = 0`` over the hold,
``v̈_c`` by (18)). The leader keeps (32)-(33) and does not avoid (Remark 6).

A solve that fails (primal/dual infeasible, iteration or time limit, a
non-finite solution) falls back to the previous plan's next input (a braking
command ``(0, 0)`` when there is none) and is counted. :attr:`MPCPolicy.stats`
gives the solve count, the failures by kind, and the wall time per QP and per
control sample (all followers of all environments);
:func:`rise_formation_env.bench.evaluation.evaluate` copies it into its
result's ``solver`` field.
"""

from __future__ import annotations

import math
import time
from typing import Any, Mapping

import numpy as np

from ..sim.formation import wrap_angle
from . import laws
from .policies import KINEMATIC_GAINS, AVOIDANCE_GAINS, NN_GAINS, RISE_GAINS, NNRISEPolicy

__all__ = ["MPCPolicy", "MPC_GAINS", "MPC_EXTRA", "check_mpc_params", "require_osqp", "predict_slot",
           "step_unicycle"]

#: what to install for this controller
MPC_EXTRA = 'pip install "rise-formation-env[mpc]"'

#: MPC parameters (all > 0; ``time_limit`` 0 = none).
MPC_GAINS: dict[str, Any] = {
    "horizon": 20,            # steps of the prediction (integer, 2..200)
    "dt": 0.05,               # s, MPC step = solve period (a whole number of control samples, <= 0.5)
    "w_position": 10.0,       # 1/m^2, slot tracking
    "w_heading": 0.5,         # 1/rad^2, heading toward the leader's
    "terminal_factor": 5.0,   # weight of the last step's position error, times w_position
    "w_dv": 2.0,              # (s/m)^2 per step, change of v
    "w_domega": 0.2,          # (s/rad)^2 per step, change of omega
    "clearance": 0.3,         # m, disc edge to obstacle edge
    "robot_clearance": 0.3,   # m, disc edge to another robot's disc edge
    "hard_steps": 2,          # first steps with the half-plane through each sensed point (integer, >= 1)
    "obstacle_radius": 0.5,   # m, radius of the disc assumed behind a sensed obstacle point (later steps)
    "w_slack": 1.0e4,         # quadratic slack penalty, 1/m^2
    "w_slack_linear": 1.0e3,  # linear slack penalty, 1/m
    "mpc_v_max": 10.0,        # m/s, bound of v in the plan (and v >= mpc_v_min)
    "mpc_v_min": 0.0,         # m/s (0: no reversing)
    "mpc_omega_max": 3.0,     # rad/s, bound of |omega| in the plan
    "max_iter": 400,          # OSQP iterations (integer)
    "eps": 1.0e-4,            # OSQP absolute and relative tolerance
    "time_limit": 0.0,        # s of wall time per QP (0: none; > 0 gives up bit-for-bit reproducibility)
}

_MPC_ZERO_OK = ("mpc_v_min", "time_limit", "w_heading", "w_dv", "w_domega", "w_slack_linear", "clearance",
                "robot_clearance")
_MPC_INTS = {"horizon": (2, 200), "max_iter": (1, 100000), "hard_steps": (1, 200)}


def require_osqp():
    """The OSQP module, or an ``ImportError`` naming the ``mpc`` extra."""
    try:
        import osqp  # noqa: F401
        import scipy.sparse  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"controller 'mpc' needs OSQP and SciPy: {MPC_EXTRA} ({exc})") from exc
    return osqp


def check_mpc_params(p: Mapping[str, Any], dt_control: float | None = None, field: str | None = None) -> dict:
    """:data:`MPC_GAINS` updated by the MPC entries of ``p`` (other keys are ignored), every value checked:
    a finite number in ``[0, 1e6]``, ``> 0`` except the weights, margins, ``mpc_v_min`` and ``time_limit``;
    ``horizon``/``max_iter`` integers; ``dt`` in ``(0, 0.5]`` s and a whole number of control samples
    ``dt_control``; ``mpc_v_min < mpc_v_max``.

    Raises:
        ValueError: naming ``mpc: <name>`` (or ``<field>.<name>``) and the allowed range.
    """
    label = (lambda k: f"{field}.{k}") if field else (lambda k: f"mpc: {k}")  # noqa: E731
    out = dict(MPC_GAINS)
    out.update({k: v for k, v in p.items() if k in MPC_GAINS})
    for k, v in out.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not math.isfinite(float(v)):
            raise ValueError(f"{label(k)}: a finite number, got {v!r}")
        if k in _MPC_INTS:
            lo, hi = _MPC_INTS[k]
            if int(v) != v or not lo <= v <= hi:
                raise ValueError(f"{label(k)}: an integer in [{lo}, {hi}], got {v!r}")
            out[k] = int(v)
            continue
        if not 0.0 <= float(v) <= 1.0e6 or (k not in _MPC_ZERO_OK and float(v) == 0.0):
            rng = "[0, 1e6]" if k in _MPC_ZERO_OK else "(0, 1e6]"
            raise ValueError(f"{label(k)}: in {rng}, got {v!r}")
        out[k] = float(v)
    if not out["dt"] <= 0.5:
        raise ValueError(f"{label('dt')}: in (0, 0.5] s, got {out['dt']!r}")
    if dt_control is not None:
        n = round(out["dt"] / dt_control)
        if n < 1 or abs(n * dt_control - out["dt"]) > 1e-9 * max(1.0, out["dt"]):
            raise ValueError(f"{label('dt')}: a whole number (>= 1) of control samples of {dt_control!r} s, "
                             f"got {out['dt']!r}")
    if not out["mpc_v_min"] < out["mpc_v_max"]:
        raise ValueError(f"{label('mpc_v_min')}: < mpc_v_max ({out['mpc_v_max']!r}), got {out['mpc_v_min']!r}")
    return out


def step_unicycle(x, y, th, v, w, h, d):
    """One step ``h`` of the front-point kinematics (2) with the inputs held, midpoint heading
    ``θ_m = θ + h ω / 2``: returns ``(x', y', θ')`` (any broadcastable shapes)."""
    tm = th + 0.5 * h * w
    c, s = np.cos(tm), np.sin(tm)
    return x + h * (v * c - d * w * s), y + h * (v * s + d * w * c), th + h * w


def predict_slot(L, psi, L_d, psi_d, th_ij, v_i, w_i, t):
    """The follower's slot (eq. 5) and the leader's heading at times ``t`` ``(N,)``, in the follower's
    body axes at ``t = 0`` with origin at its front point, from its measurements (eq. 6 inverted: the
    leader's axle centre is at ``-L (cos(Ψ+θ_ij), sin(Ψ+θ_ij))``, heading ``θ_ij``), the leader moving as a
    unicycle with ``(v_i, ω_i)`` held (its axle centre moves at ``v_i`` along its heading).

    Returns:
        ``(x (N,), y (N,), heading (N,))``.
    """
    rx, ry = -L * math.cos(psi + th_ij), -L * math.sin(psi + th_ij)
    phi = th_ij + w_i * t
    if abs(w_i) > 1e-9:  # exact arc
        ax = rx + v_i / w_i * (np.sin(phi) - math.sin(th_ij))
        ay = ry - v_i / w_i * (np.cos(phi) - math.cos(th_ij))
    else:
        ax = rx + v_i * t * math.cos(th_ij)
        ay = ry + v_i * t * math.sin(th_ij)
    return ax + L_d * np.cos(psi_d + phi), ay + L_d * np.sin(psi_d + phi), phi


class MPCPolicy(NNRISEPolicy):
    """Receding-horizon follower control with clearance constraints (module docstring), inner loop NN/RISE.

    Construct with ``controllers.make("mpc", env, **params)``; parameters: :data:`MPC_GAINS`, plus
    those of ``nn_rise`` for the torque law (defaults: ``stabilised_high_gain``'s). ``avoidance`` is
    always ``None`` (the MPC keeps the clearance itself).

    Attributes:
        stats: solver statistics since construction (:meth:`solver_stats`).
        n_hold: control samples per solve (``dt / env.dt_control``).

    Raises:
        ImportError: OSQP/SciPy missing (the message names the ``mpc`` extra).
        ValueError: a bad parameter, named.
    """

    name = "mpc"
    #: the torque law's tables (``nn_rise``); the MPC's own parameters are :data:`MPC_GAINS`
    gain_tables = (KINEMATIC_GAINS, AVOIDANCE_GAINS, NN_GAINS, RISE_GAINS)
    extra_gains = MPC_GAINS

    @classmethod
    def split_params(cls, params: Mapping[str, Any], field: str | None = None,
                     dt_control: float | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(MPC parameters, checked and with defaults; the others)``; ``avoidance`` must be ``None``."""
        av = params.get("avoidance")
        if av is not None:
            where = f"{field}.avoidance" if field else "mpc: avoidance"
            raise ValueError(f"{where}: None (the MPC keeps its clearance itself), got {av!r}")
        rest = {k: v for k, v in params.items() if k not in MPC_GAINS}
        rest["avoidance"] = None
        return check_mpc_params(params, dt_control, field), rest

    def __init__(self, env: Any, robots=None, variant: str = "paper", physical_actions: bool = False, **params: Any):
        self._osqp = require_osqp()
        import scipy.sparse as sp

        self._sp = sp
        mpc, rest = self.split_params(params, dt_control=float(env.dt_control))
        super().__init__(env, robots, variant, physical_actions=physical_actions, **rest)
        self.params.update(mpc)
        p = self.params
        self.n_hold = int(round(p["dt"] / self.dt))
        self.N = int(p["horizon"])
        self.h = float(p["dt"])
        self.body_offset = float(self.config.robot.body_offset)
        self.srange = float(self.config.obstacles.sensing_range)
        self.s_floor = float(self.config.obstacles.min_distance)
        self.knn = "near_obstacles_position" in self.layout
        self.reset_stats()
        self._pattern_cache: dict[int, Any] = {}

    # ------------------------------------------------------------------
    def reset_stats(self) -> None:
        """Zero :attr:`stats`."""
        self._qp_times: list[float] = []
        self._sample_times: list[float] = []
        self._sample_cpu: list[float] = []
        self._fail = {"primal_infeasible": 0, "dual_infeasible": 0, "max_iter": 0, "time_limit": 0,
                      "non_finite": 0, "other": 0}
        self._inaccurate = 0
        self._slack_active = 0

    @property
    def stats(self) -> dict[str, Any]:
        """:meth:`solver_stats` (since construction or :meth:`reset_stats`)."""
        return self.solver_stats()

    def solver_stats(self) -> dict[str, Any]:
        """``solves`` (QPs), ``failures`` (total, each fell back), ``failures_by_kind``, ``inaccurate``
        (OSQP's "solved inaccurate", used), ``slack_active`` (solves whose clearance needed slack > 1 mm),
        ``qp_time_mean_s``/``qp_time_p95_s``/``qp_time_max_s`` (one follower's QP: build + solve, wall),
        ``sample_time_mean_s``/``sample_time_p95_s``/``sample_time_max_s`` (all followers of one environment at
        one solve sample, wall), ``sample_cpu_time_mean_s`` (the same, CPU time of the solving thread: the
        better guide on a shared machine), ``samples`` (solve samples), ``solves_per_s`` (1/dt),
        ``horizon``, ``dt_s``, ``solver``."""
        q, s, c = self._qp_times, self._sample_times, self._sample_cpu
        return {
            "solver": f"osqp {getattr(self._osqp, '__version__', '?')}",
            "horizon": self.N if hasattr(self, "N") else None,
            "dt_s": self.h if hasattr(self, "h") else None,
            "solves_per_s": 1.0 / self.h if hasattr(self, "h") else None,
            "solves": len(q),
            "failures": int(sum(self._fail.values())),
            "failures_by_kind": dict(self._fail),
            "inaccurate": self._inaccurate,
            "slack_active": self._slack_active,
            "samples": len(s),
            "qp_time_mean_s": float(np.mean(q)) if q else None,
            "qp_time_p95_s": float(np.percentile(q, 95)) if q else None,
            "qp_time_max_s": float(np.max(q)) if q else None,
            "sample_time_mean_s": float(np.mean(s)) if s else None,
            "sample_time_p95_s": float(np.percentile(s, 95)) if s else None,
            "sample_time_max_s": float(np.max(s)) if s else None,
            "sample_cpu_time_mean_s": float(np.mean(c)) if c else None,
        }

    def _allocate(self, E: int) -> None:
        super()._allocate(E)
        N = self.N
        self.mpc_u = np.zeros((E, self.K, N, 2))       # the last plan's inputs
        self.mpc_have = np.zeros((E, self.K), dtype=bool)
        self.mpc_cmd = np.zeros((E, self.K, 2))        # the held command
        self.mpc_count = np.zeros(E, dtype=np.int64)   # control samples since the last solve
        self.mpc_z = [[None] * self.K for _ in range(E)]  # warm starts

    def reset_batch(self, mask=None, seeds=None, num_envs=None) -> None:
        super().reset_batch(mask, seeds, num_envs)
        m = np.ones(self.E, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(m)
        self.mpc_u[idx] = 0.0
        self.mpc_have[idx] = False
        self.mpc_cmd[idx] = 0.0
        self.mpc_count[idx] = 0
        for e in idx:
            self.mpc_z[e] = [None] * self.K

    # ------------------------------------------------------------------
    def _kinematics(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """The leader's (32)-(33) from :class:`.FormationPolicy`; the followers' ``v_c`` is the held MPC
        command (``v̇_c = 0`` over the hold, ``v̈_c`` by (18) on the commands)."""
        fresh = self.fresh.copy()
        prev1 = np.where(fresh[:, None, None], 0.0, self.vc_prev)
        prev2 = np.where(fresh[:, None, None], 0.0, self.vc_prev2)
        k = super()._kinematics(obs)
        cmd = self._commands(obs, fresh)
        fol = ~self.is_root[:, None]
        v_c = np.where(fol, cmd, k["v_c"])
        prev1 = np.where(fresh[:, None, None], v_c, prev1)
        prev2 = np.where(fresh[:, None, None], v_c, prev2)
        vcdd = laws.second_backward_difference(v_c, prev1, prev2, self.dt, bool(self.params["vddot_divide_by_dt2"]))
        k["vcdd"] = np.where(fol, vcdd, k["vcdd"])
        k["vcd"] = np.where(fol, 0.0, k["vcd"])
        k["v_c"] = v_c
        self.vc_prev2, self.vc_prev = prev1, v_c
        return k

    def _commands(self, obs: np.ndarray, fresh: np.ndarray) -> np.ndarray:
        """``(E, K, 2)``: the held commands, re-planned where a solve is due."""
        due = fresh | (self.mpc_count >= self.n_hold)
        for e in np.flatnonzero(due):
            t0, c0 = time.perf_counter(), time.thread_time()
            for j in range(self.K):
                if not self.is_root[j]:
                    self.mpc_cmd[e, j] = self._solve(e, j, obs[e, j])
            self._sample_times.append(time.perf_counter() - t0)
            self._sample_cpu.append(time.thread_time() - c0)
            self.mpc_count[e] = 0
        self.mpc_count += 1
        return self.mpc_cmd

    # ------------------------------------------------------------------
    def _points(self, o: np.ndarray) -> list[tuple[float, float, float, float, float]]:
        """Sensed points ``(x, y, w_x, w_y, margin, rho)``: position from the front point (body axes), ground
        velocity (body axes), required clearance from the disc edge, radius of the disc behind the point
        (``obstacle_radius``; a robot: ``body_radius``)."""
        f = lambda n: o[self.layout[n]]  # noqa: E731
        p = self.params
        bo = self.body_offset
        pts = []
        if self.knn:
            v, w = float(f("v")[0]), float(f("omega")[0])
            for ch, margin, rho in (("obstacles", p["clearance"], p["obstacle_radius"]),
                                    ("robots", p["robot_clearance"], self.body_radius)):
                pos = f(f"near_{ch}_position").reshape(-1, 2)
                vel = f(f"near_{ch}_velocity").reshape(-1, 2)
                ok = f(f"near_{ch}_valid")
                for i in range(len(ok)):
                    if ok[i] > 0.5:
                        # ground velocity: relative + own disc centre's (v, ahead * omega)
                        pts.append((pos[i, 0] - bo, pos[i, 1], vel[i, 0] + v, vel[i, 1] + self.body_ahead * w,
                                    margin, rho))
        else:
            s, ang = float(f("obstacle_distance")[0]), float(f("obstacle_angle")[0])
            if s < self.srange - 1e-9:  # the nearest reading (robots may count): static
                s = max(s, self.s_floor)
                pts.append((s * math.cos(ang) - bo, s * math.sin(ang), 0.0, 0.0, p["clearance"], p["obstacle_radius"]))
        return pts

    def _solve(self, e: int, j: int, o: np.ndarray) -> np.ndarray:
        """One QP for follower ``j`` of environment ``e``: returns the command ``(v_c, ω_c)``."""
        t_start = time.perf_counter()
        p, N, h, d, bo = self.params, self.N, self.h, self.d, self.body_offset
        sp = self._sp
        f = lambda n: float(o[self.layout[n]][0])  # noqa: E731
        L, psi, L_d, psi_d = f("separation"), f("bearing"), f("separation_d"), f("bearing_d")
        th, th_i, v_i, w_i = f("theta"), f("leader_theta"), f("leader_v"), f("leader_omega")
        v_now, w_now = f("v"), f("omega")
        th_ij = float(wrap_angle(th_i - th))
        t = h * np.arange(1, N + 1)
        sx, sy, sth = predict_slot(L, psi, L_d, psi_d, th_ij, v_i, w_i, t)
        pts = self._points(o)
        C = len(pts)
        vmin, vmax, wmax = p["mpc_v_min"], p["mpc_v_max"], p["mpc_omega_max"]
        # the linearisation: the previous plan shifted by one step (first solve: the leader's velocity)
        if self.mpc_have[e, j]:
            ub = np.concatenate((self.mpc_u[e, j, 1:], self.mpc_u[e, j, -1:]), 0)
        else:
            ub = np.tile([min(max(v_i, vmin), vmax), max(-wmax, min(w_i, wmax))], (N, 1))
        xb = np.zeros((N + 1, 3))
        for k in range(N):
            xb[k + 1] = step_unicycle(*xb[k], ub[k, 0], ub[k, 1], h, d)
        # variables z = [x_1..x_N (3N), u_0..u_{N-1} (2N), sigma (C)]
        nx, nu = 3 * N, 2 * N
        n = nx + nu + C
        X = lambda k: 3 * (k - 1)  # noqa: E731  (k = 1..N)
        U = lambda k: nx + 2 * k  # noqa: E731   (k = 0..N-1)
        # --- cost 1/2 z'Pz + q'z
        Pd = np.zeros(n)
        q = np.zeros(n)
        wp, wh = p["w_position"], p["w_heading"]
        for k in range(1, N + 1):
            a = wp * (p["terminal_factor"] if k == N else 1.0)
            i = X(k)
            Pd[i] += 2 * a
            Pd[i + 1] += 2 * a
            Pd[i + 2] += 2 * wh
            q[i] += -2 * a * sx[k - 1]
            q[i + 1] += -2 * a * sy[k - 1]
            q[i + 2] += -2 * wh * sth[k - 1]
        Pd[nx + nu:] = 2 * p["w_slack"]
        q[nx + nu:] = p["w_slack_linear"]
        # input changes: w (u_k - u_{k-1})^2, u_{-1} = the measured velocity
        rows, cols, vals = [list(range(n)), list(range(n)), list(Pd)]
        for c, wgt in ((0, p["w_dv"]), (1, p["w_domega"])):
            if wgt == 0.0:
                continue
            for k in range(N):
                i = U(k) + c
                if k == 0:
                    rows.append(i); cols.append(i); vals.append(2 * wgt)  # noqa: E702
                    q[i] += -2 * wgt * (v_now if c == 0 else w_now)
                else:
                    i0 = U(k - 1) + c
                    rows += [i, i0, i, i0]
                    cols += [i, i0, i0, i]
                    vals += [2 * wgt, 2 * wgt, -2 * wgt, -2 * wgt]
        P = sp.csc_matrix((vals, (rows, cols)), shape=(n, n))
        P = sp.triu(P, format="csc")
        # --- constraints l <= A z <= u
        Ar, Ac, Av, lo, up = [], [], [], [], []
        r = 0
        for k in range(N):  # dynamics, linearised along (xb, ub): x_{k+1} = f + A (x_k - xb_k) + B (u_k - ub_k)
            x0, y0, t0 = xb[k]
            v0, w0 = ub[k]
            tm = t0 + 0.5 * h * w0
            c, s = math.cos(tm), math.sin(tm)
            fx = h * (v0 * c - d * w0 * s)
            fy = h * (v0 * s + d * w0 * c)
            dfx_dth, dfy_dth = -fy, fx  # d/dtheta of the rotated velocity
            A = np.array([[1.0, 0.0, dfx_dth], [0.0, 1.0, dfy_dth], [0.0, 0.0, 1.0]])
            B = np.array([[h * c, -h * d * s + 0.5 * h * dfx_dth], [h * s, h * d * c + 0.5 * h * dfy_dth], [0.0, h]])
            fk = xb[k] + np.array([fx, fy, h * w0])
            rhs = fk - A @ xb[k] - B @ ub[k]
            for a in range(3):
                Ar.append(r + a); Ac.append(X(k + 1) + a); Av.append(1.0)  # noqa: E702
                if k > 0:
                    for b in range(3):
                        if A[a, b] != 0.0:
                            Ar.append(r + a); Ac.append(X(k) + b); Av.append(-A[a, b])  # noqa: E702
                else:
                    rhs[a] += A[a] @ np.zeros(3)  # x_0 = 0 in these axes
                for b in range(2):
                    if B[a, b] != 0.0:
                        Ar.append(r + a); Ac.append(U(k) + b); Av.append(-B[a, b])  # noqa: E702
                lo.append(rhs[a]); up.append(rhs[a])  # noqa: E702
            r += 3
        for k in range(N):  # input bounds
            for b, (lb, hb) in enumerate(((vmin, vmax), (-wmax, wmax))):
                Ar.append(r); Ac.append(U(k) + b); Av.append(1.0); lo.append(lb); up.append(hb)  # noqa: E702
                r += 1
        rb = self.body_radius
        side0 = 1.0 if psi_d >= 0.0 else -1.0  # outward of the formation: the tie-break side
        for ci, (px, py, wx, wy, margin, rho) in enumerate(pts):  # clearance rows
            nrm = math.hypot(px + bo, py)
            if nrm < 1e-9:
                continue
            hx, hy = (px + bo) / nrm, py / nrm  # from the disc centre (-bo, 0) toward the point
            for k in range(1, N + 1):
                tb = xb[k, 2]
                cb, sb = math.cos(tb), math.sin(tb)
                qx, qy = px + t[k - 1] * wx, py + t[k - 1] * wy  # the point, moved with its velocity
                if k <= p["hard_steps"]:  # the half-plane through the sensed point: holds a convex obstacle
                    ux, uy, ax, ay, dist = hx, hy, qx, qy, rb + margin
                else:  # a disc of radius rho behind the point, linearised along the last plan
                    ox, oy = qx + rho * hx, qy + rho * hy
                    dist = rho + rb + margin
                    cx, cy = xb[k, 0] - bo * cb, xb[k, 1] - bo * sb
                    if ox > 0.0 and abs(cy - oy) < 0.5 * dist:  # the plan runs into it: pass on one side
                        sd = math.copysign(1.0, cy - oy) if abs(cy - oy) > 1e-3 else side0
                        cy = oy + sd * 0.5 * dist
                    m = math.hypot(ox - cx, oy - cy)
                    if m < 1e-9:
                        continue
                    ux, uy, ax, ay = (ox - cx) / m, (oy - cy) / m, ox, oy
                gth = -ux * sb + uy * cb  # d/dtheta of n.(cos, sin)
                # n.c_k = n.p_k - bo (n.(cos, sin)(tb) + gth (th_k - tb)) <= n.a_k - dist + sigma
                Ar += [r, r, r, r]
                Ac += [X(k), X(k) + 1, X(k) + 2, nx + nu + ci]
                Av += [ux, uy, -bo * gth, -1.0]
                lo.append(-np.inf)
                up.append(ux * ax + uy * ay - dist + bo * ((ux * cb + uy * sb) - gth * tb))
                r += 1
            Ar.append(r); Ac.append(nx + nu + ci); Av.append(1.0); lo.append(0.0); up.append(np.inf)  # noqa: E702
            r += 1
        Am = sp.csc_matrix((Av, (Ar, Ac)), shape=(r, n))
        solver = self._osqp.OSQP()
        opts = dict(verbose=False, eps_abs=p["eps"], eps_rel=p["eps"], max_iter=int(p["max_iter"]),
                    adaptive_rho_interval=25, polishing=False, warm_starting=True)  # fixed interval: deterministic
        if p["time_limit"] > 0.0:
            opts["time_limit"] = float(p["time_limit"])
        solver.setup(P, q, Am, np.array(lo), np.array(up), **opts)
        z0 = np.zeros(n)
        for k in range(N):
            z0[X(k + 1):X(k + 1) + 3] = xb[k + 1]
            z0[U(k):U(k) + 2] = ub[k]
        solver.warm_start(x=z0)
        res = solver.solve(raise_error=False)
        status = str(res.info.status).lower()
        z = res.x
        ok = status in ("solved", "solved inaccurate") and z is not None and np.all(np.isfinite(z))
        if ok:
            u = np.asarray(z[nx:nx + nu]).reshape(N, 2)
            if status == "solved inaccurate":
                self._inaccurate += 1
            if C and np.max(z[nx + nu:]) > 1e-3:
                self._slack_active += 1
            self.mpc_u[e, j] = u
            self.mpc_have[e, j] = True
            cmd = u[0]
        else:
            kind = ("primal_infeasible" if "primal infeasible" in status else
                    "dual_infeasible" if "dual infeasible" in status else
                    "max_iter" if "maximum iterations" in status else
                    "time_limit" if "time limit" in status else
                    "non_finite" if status.startswith("solved") else "other")
            self._fail[kind] += 1
            if self.mpc_have[e, j]:  # fall back on the previous plan, shifted
                self.mpc_u[e, j] = ub
                cmd = ub[0]
            else:
                cmd = np.zeros(2)  # brake
        self._qp_times.append(time.perf_counter() - t_start)
        return np.asarray(cmd, dtype=float)
