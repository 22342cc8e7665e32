"""Compiled (numba) backend of :class:`~rise_formation_env.core.FormationCore`.

One fused kernel per control sample and environment: inputs -> RK4 substeps of
the plant (2)-(3) and of the virtual reference (4) -> true geometry (5)-(7),
(32) -> obstacle sensing -> sensor noise -> observation, named reward terms,
divergence and termination. It computes exactly what the numpy functions of
:mod:`.dynamics`, :mod:`.formation`, :mod:`.obstacles`, :mod:`.reference` and
:meth:`FormationCore._observe` compute; those stay the readable reference and
``tests/test_kernels.py`` checks that both backends agree (to ~1e-12, not bit
for bit). The differences are rounding-level and deliberate: numpy's SIMD
``sin``/``cos``/``log`` differ from libm in the last bit; the kernel wraps
angles already in ``[-pi, pi]`` as the identity (the reference goes through
``atan2(sin, cos)``); the Box-Muller ``cos(2 pi u)`` is evaluated with an exact
reduction in ``u`` and fdlibm's polynomials (branch-free, ~5x cheaper than
libm; within 1e-15 of ``cos(2 * pi * u)``); and the three later RK4 stages get
``sin``/``cos`` of their heading from the first stage's by angle addition
(the stage angle ``th2`` is the reference's, ``th2 - th`` is exact). The
random *bits* (SplitMix64 of :mod:`.rng`) are replicated exactly.

Within this backend the result for one environment is **bit-identical whatever
the batch size**: every environment is computed by the same scalar code from
its own state and its own counter-based random stream (:mod:`.rng`'s
SplitMix64 + Box-Muller), with no reduction across
environments; large batches run the same per-environment function under
``prange`` on all cores.

Robot-robot sensing is sub-quadratic: for more than :data:`BRUTE_FORCE_MAX`
robots a sort-and-sweep along the formation's longer axis (insertion sort of a
persistent, nearly sorted order, then a scan that stops when the axis gap alone
exceeds the best edge distance) finds the exact nearest other robot, with the
same ties-to-the-lowest-index rule as the numpy reference.

The layout of the packed parameter arrays is private to this module and
:class:`FormationCore` (see :func:`pack_params`).

Compile cache: the kernels are compiled on first use (about a minute on a
fresh install) and cached on disk, never inside the installed package: in
``$NUMBA_CACHE_DIR`` if set, else in the per-user cache folder
``~/.cache/rise-formation-env/numba`` (``$XDG_CACHE_HOME`` if set;
``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%`` on Windows); see
:mod:`rise_formation_env._numba_cache`. Deleting that folder is always safe.
"""

from __future__ import annotations

import math

import numpy as np

try:  # numba is a core dependency, but keep the numpy reference usable without it
    import numba
    from numba import prange

    from ._numba_cache import cached_njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    numba = None
    HAVE_NUMBA = False

__all__ = [
    "HAVE_NUMBA",
    "BRUTE_FORCE_MAX",
    "PARALLEL_MIN_ENVS",
    "FR_FIELDS",
    "BR_FIELDS",
    "CAUSE_NONE",
    "pack_params",
    "step_batch",
    "observe_batch",
]

#: up to this many robots per environment, robot-robot sensing is the plain O(N^2) scan.
BRUTE_FORCE_MAX = 16
#: batches of at least this many environments run under ``prange`` (all cores).
PARALLEL_MIN_ENVS = 64

#: per-robot float outputs ``fr[k]`` (shape ``(7, E, N)``).
FR_FIELDS = (
    "separation_error",
    "bearing_error",
    "clearance_obstacles",
    "clearance_robots",
    "reward_formation",
    "reward_effort",
    "reward_collision",
)
#: per-robot bool outputs ``br[k]`` (shape ``(2, E, N)``).
BR_FIELDS = ("collision", "saturated")
CAUSE_NONE, CAUSE_NONFINITE, CAUSE_SPEED, CAUSE_OMEGA, CAUSE_ERROR = 0, 1, 2, 3, 4

# -- packed scalar parameters (index into ``sc``)
(S_DT, S_SUBSTEPS, S_TAU_MAX, S_VELMODE, S_KP, S_KI, S_DIST_ON, S_DIST_STD, S_NOISE_ON, S_NV, S_NS, S_NB,
 S_BODY_R, S_BODY_OFF, S_ROBOTS_OBS, S_RANGE, S_MIN_DIST, S_WF, S_WE, S_WC, S_MAX_V, S_MAX_W, S_ON_COLL,
 S_MAX_CYCLES, S_HIGH0, S_HIGH1, S_REF_V, S_REF_W, S_AMP, S_PERIOD, S_PHASE, S_TAU_MAX_SQ, S_N_SC) = range(33)
# -- packed per-robot parameters (columns of ``P``, shape ``(E, N, P_N)``)
(P_M, P_M22, P_A, P_D, P_R, P_RW, P_MU0, P_MU1, P_MU2, P_MU3, P_SEP, P_BRG, P_ROOT, P_SCALE, P_N) = range(15)
# -- packed per-environment scalars (columns of ``ev``, shape ``(E, EV_N)``)
(EV_REF_V, EV_N) = range(2)
# -- packed circle data (columns of ``circ``, shape ``(E, M, C_N)``)
(C_X, C_Y, C_RAD, C_VX, C_VY, C_HAS_PATH, C_LOOP, C_NPTS, C_LEN, C_PERIOD, C_SPEED, C_N) = range(12)
# -- per-environment work columns (``work[e, j, :]``)
(W_CX, W_CY, W_COS, W_SIN, W_VM, W_WM, W_THW, W_KEY, W_RANK, W_TAU0, W_TAU1, W_N) = range(12)

_STREAM_DISTURBANCE = 2  # = rng.STREAM_DISTURBANCE
_STREAM_NOISE = 3  # = rng.STREAM_NOISE


def pack_params(core) -> dict:
    """Pack a :class:`FormationCore`'s constants into the kernel's arrays.

    Derived constants are computed here with the same numpy expressions as the
    reference implementation, so that both backends start from identical values.
    """
    from . import rng

    assert rng.STREAM_DISTURBANCE == _STREAM_DISTURBANCE and rng.STREAM_NOISE == _STREAM_NOISE
    cfg = core.config
    p = core.params
    N = core.n_robots
    tc, ef, rw, ac = cfg.termination, cfg.effects, cfg.reward, cfg.action
    E = core.num_envs
    P = np.zeros((E, N, P_N))  # per environment: randomised scenarios draw plant / formation values at reset
    P[..., P_M], P[..., P_M22], P[..., P_A], P[..., P_D], P[..., P_R], P[..., P_RW] = p.m, p.m22, p.a, p.d, p.R, p.r
    P[..., P_MU0:P_MU3 + 1] = p.mu
    P[..., P_SEP], P[..., P_BRG], P[..., P_ROOT] = core.sep_d, core.brg_d, core.is_root
    P[..., P_SCALE] = tc.max_error_factor * np.where(
        core.is_root, np.max(core.sep_d, axis=-1, keepdims=True) if N > 1 else 1.0, core.sep_d)
    sc = np.zeros(S_N_SC)
    sc[S_DT], sc[S_SUBSTEPS], sc[S_TAU_MAX] = core.dt, core.substeps, core.tau_max
    sc[S_VELMODE], sc[S_KP], sc[S_KI] = core.velocity_mode, ac.inner_kp, ac.inner_ki
    sc[S_DIST_ON] = bool(ef.disturbance and ef.disturbance_std > 0)
    sc[S_DIST_STD], sc[S_NOISE_ON] = ef.disturbance_std, bool(ef.noise)
    sc[S_NV], sc[S_NS], sc[S_NB] = ef.noise_velocity, ef.noise_separation, ef.noise_bearing
    ob = core.obstacles
    sc[S_BODY_R], sc[S_BODY_OFF] = core.body_radius, core.body_offset
    sc[S_ROBOTS_OBS], sc[S_RANGE], sc[S_MIN_DIST] = ob.robots_as_obstacles, ob.sensing_range, ob.min_distance
    sc[S_WF], sc[S_WE], sc[S_WC] = rw.formation, rw.effort, rw.collision
    sc[S_MAX_V], sc[S_MAX_W], sc[S_ON_COLL], sc[S_MAX_CYCLES] = tc.max_speed, tc.max_omega, tc.on_collision, core.max_cycles
    sc[S_HIGH0], sc[S_HIGH1] = core.action_high
    ref = core.reference
    sc[S_REF_W], sc[S_AMP], sc[S_PERIOD], sc[S_PHASE] = ref.omega, ref.amplitude, ref.period, ref.phase
    sc[S_REF_V] = np.ravel(ref.v)[0]  # per environment in ev[:, EV_REF_V]; kept for the layout
    sc[S_TAU_MAX_SQ] = core.tau_max**2
    ev = np.zeros((E, EV_N))
    ev[:, EV_REF_V] = ref.v
    K = np.shape(ref.turn_t0)[-1]
    turns = np.zeros((E, K, 3))
    turns[..., 0], turns[..., 1], turns[..., 2] = ref.turn_t0, ref.turn_T, ref.turn_angle
    M = ob.n_circles
    circ = np.zeros((E, M, C_N))
    circ[..., C_X:C_Y + 1] = ob.centre0
    circ[..., C_RAD] = ob.radius
    circ[..., C_VX:C_VY + 1] = ob.velocity
    circ[..., C_HAS_PATH], circ[..., C_LOOP], circ[..., C_NPTS] = ob.has_path, ob.loop, ob.path_n_points
    circ[..., C_LEN], circ[..., C_PERIOD], circ[..., C_SPEED] = ob.path_length, ob.path_period, ob.speed
    return dict(
        P=np.ascontiguousarray(P),
        parent=np.ascontiguousarray(core.parent_safe, dtype=np.int64),
        sc=sc,
        ev=ev,
        turns=np.ascontiguousarray(turns),
        circ=np.ascontiguousarray(circ),
        ppts=np.array(ob.path_points, dtype=np.float64, order="C"),
        pcum=np.array(ob.path_cum, dtype=np.float64, order="C"),
        pdir=np.array(ob.path_seg_dir, dtype=np.float64, order="C"),
        walls=np.array(ob.walls, dtype=np.float64, order="C").reshape(-1, 4),
    )


def _renamed(fn, name):
    """A copy of ``fn`` under another name (a separate numba cache entry)."""
    import types

    g = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    g.__qualname__ = name
    return g


_NO_MASK = np.zeros(0, dtype=bool)
_NO_ACTIONS = np.zeros((0, 0, 2))

if HAVE_NUMBA:
    _GOLDEN = np.uint64(0x9E3779B97F4A7C15)
    _M1 = np.uint64(0xBF58476D1CE4E5B9)
    _M2 = np.uint64(0x94D049BB133111EB)
    _STREAM_MUL = np.uint64(0xD1B54A32D192ED03)
    _COUNTER_MUL = np.uint64(0xAEF17502108EF2D9)
    _S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
    _TWO_POW_M53 = 2.0**-53
    _TWO_PI = 2.0 * np.pi
    _PI = np.pi
    _INF = np.inf

    _jit = cached_njit(nogil=True, error_model="numpy", boundscheck=False)
    # No helper takes an array: a call with array arguments (even inlined) costs
    # an atomic incref/decref per array, and under prange every thread hits the
    # same reference count (a shared cache line). The kernel indexes its arrays
    # itself; helpers get scalars.

    # ------------------------------------------------------------------
    # Random streams (rng.py, replicated)
    # ------------------------------------------------------------------
    @_jit
    def _mix(z):
        z = z + _GOLDEN
        z = (z ^ (z >> _S30)) * _M1
        z = (z ^ (z >> _S27)) * _M2
        return z ^ (z >> _S31)

    @_jit
    def _stream_base(key, counter, stream):
        """``base`` of :func:`rng._bits` for one environment."""
        b = _mix(key ^ (np.uint64(stream) * _STREAM_MUL))
        return _mix(b + np.uint64(counter) * _COUNTER_MUL)

    @_jit
    def _uniform(base, i):
        return (np.float64(_mix(base + np.uint64(i) * _GOLDEN) >> _S11) + 0.5) * _TWO_POW_M53

    # fdlibm's __kernel_sin / __kernel_cos polynomials on [-pi/4, pi/4]
    _S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
    _S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
    _C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
    _C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

    @_jit
    def _cos_2pi(u):
        """``cos(2 pi u)`` for ``u`` in ``[0, 1]``, branch-free.

        The argument is reduced exactly in ``u`` (``r = u - k/4``), then fdlibm's
        kernels: within 1e-15 of numpy's ``cos(2 * pi * u)`` (which rounds
        ``2 pi u`` first) and ~5x cheaper than libm on random arguments.
        """
        kf = math.floor(4.0 * u + 0.5)
        x = _TWO_PI * (u - 0.25 * kf)
        k = int(kf)
        z = x * x
        sn = x + z * x * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
        cr = z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
        hz = 0.5 * z
        w = 1.0 - hz
        cs = w + (((1.0 - w) - hz) + cr)
        v = sn if (k & 1) else cs
        return -v if ((k + 1) & 2) else v

    @_jit
    def _normal(base, n, i):
        """Normal ``i`` of ``rng.normal(..., n)`` (Box-Muller of uniforms ``i`` and ``n + i``)."""
        return math.sqrt(-2.0 * math.log(_uniform(base, i))) * _cos_2pi(_uniform(base, n + i))

    # ------------------------------------------------------------------
    # Small helpers
    # ------------------------------------------------------------------
    @_jit
    def _wrap(a):
        """``wrap_angle``: identity inside ``[-pi, pi]``, else ``atan2(sin a, cos a)``."""
        if a >= -_PI and a <= _PI:
            return a
        return math.atan2(math.sin(a), math.cos(a))

    @_jit
    def _clip(x, lo, hi):
        if x < lo:
            x = lo
        if x > hi:
            x = hi
        return x

    @_jit
    def _sign(x):
        if x > 0.0:
            return 1.0
        if x < 0.0:
            return -1.0
        return x  # 0.0, -0.0 or nan, as np.sign

    @_jit
    def _bump_terms(t, t0, T, ang):
        """One C^2 bump turn of ``reference.bump_turn_rate``: ``(omega, omega', omega'')`` at ``t``."""
        u = (t - t0) / T
        if u > 0.0 and u < 1.0:
            w1 = 1.0 - u
            c = 140.0 * ang
            u2, u3 = u * u, u * u * u
            w12, w13 = w1 * w1, w1 * w1 * w1
            return (c * u3 * w13 / T, c * (3 * u2 * w13 - 3 * u3 * w12) / (T * T),
                    c * (6 * u * w13 - 18 * u2 * w12 + 6 * u3 * w1) / (T * T * T))
        return 0.0, 0.0, 0.0

    @_jit
    def _sine_terms(t, w, wd, wdd, omega, amp, period, phase):
        """Constant and sinusoidal parts of ``ReferenceProfile.velocities`` added to the bump sums."""
        w = w + omega
        if amp != 0.0:
            kk = _TWO_PI / period
            arg = kk * t + phase
            sa = math.sin(arg)
            w = w + amp * sa
            wd = wd + amp * kk * math.cos(arg)
            wdd = wdd - amp * kk * kk * sa
        return w, wd, wdd

    @_jit
    def _path_position(s_raw, length, loop, seg, cum0, p0x, p0y, dx, dy):
        """Position on a path polyline (``obstacles._path_state``) given the segment data."""
        back = (not loop) and s_raw >= length
        s = 2.0 * length - s_raw if back else s_raw
        s = _clip(s, 0.0, length)
        ds = s - cum0
        return p0x + ds * dx, p0y + ds * dy

    # ------------------------------------------------------------------
    # Plant: one robot, one RK4 step (dynamics.rk4_step)
    # ------------------------------------------------------------------
    @_jit
    def _rotate(s, c, th, th2):
        """``(sin th2, cos th2)`` from ``(sin th, cos th)`` when ``th2`` is close to ``th``.

        ``d = th2 - th`` is exact for nearby angles, so this is ``sin``/``cos`` of the
        same ``th2`` the numpy reference uses, by the angle-addition formulas with
        short Taylor series of ``sin d``, ``cos d`` (|d| < 0.05: truncation < 1e-18);
        libm otherwise. Saves three of the four ``sincos`` of an RK4 step.
        """
        d = th2 - th
        if abs(d) < 0.05:
            d2 = d * d
            sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
            cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
            return s * cd + c * sd, c * cd - s * sd
        return math.sin(th2), math.cos(th2)

    @_jit
    def _rhs(s, c, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu0, mu1, mu2, mu3):
        dx = v * c - d * w * s
        dy = v * s + d * w * c
        cc = m * a * w
        r0 = tb0 - td0 - (-cc * w) - (mu0 * _sign(v) + mu1 * v)
        r1 = tb1 - td1 - (cc * v) - (mu2 * _sign(w) + mu3 * w)
        return dx, dy, w, r0 / m, r1 / m22

    @_jit
    def _rk4_robot(x, y, th, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu0, mu1, mu2, mu3, dt):
        h = 0.5 * dt
        s1, k1 = math.sin(th), math.cos(th)
        a1, b1, c1, e1, f1 = _rhs(s1, k1, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu0, mu1, mu2, mu3)
        t2 = th + h * c1
        s2, k2 = _rotate(s1, k1, th, t2)
        a2, b2, c2, e2, f2 = _rhs(s2, k2, v + h * e1, w + h * f1, tb0, tb1, td0, td1, m, m22, a, d, mu0, mu1, mu2, mu3)
        t3 = th + h * c2
        s3, k3 = _rotate(s1, k1, th, t3)
        a3, b3, c3, e3, f3 = _rhs(s3, k3, v + h * e2, w + h * f2, tb0, tb1, td0, td1, m, m22, a, d, mu0, mu1, mu2, mu3)
        t4 = th + dt * c3
        s4, k4 = _rotate(s1, k1, th, t4)
        a4, b4, c4, e4, f4 = _rhs(s4, k4, v + dt * e3, w + dt * f3, tb0, tb1, td0, td1, m, m22, a, d, mu0, mu1, mu2, mu3)
        s = dt / 6.0
        return (
            x + s * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
            y + s * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
            th + s * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
            v + s * (e1 + 2.0 * e2 + 2.0 * e3 + e4),
            w + s * (f1 + 2.0 * f2 + 2.0 * f3 + f4),
        )

    # ------------------------------------------------------------------
    # The fused step / observe kernel
    # ------------------------------------------------------------------
    def _kernel_impl(mode, mask, actions, q, vel, ref, t, steps, last_tau, pi_int, keys, done, div_at, sat_steps,
                     order, axis, work, cwork, P, parent, sc, ev, turns, circ, ppts, pcum, pdir, walls,
                     obs, reward, fr, br, pose, velo, tauo, tarr, referr, be, cause):
        """The fused kernel. ``mode == 0``: one control sample of every environment
        (``FormationCore.step``); ``mode == 1``: observation of the ``mask`` environments
        just reset (leader torques 0). One function body, no calls with array
        arguments in the loop (each would cost atomic reference counting).
        """
        N = q.shape[1]
        for e in prange(q.shape[0]):
            if mode == 0 or mask[e]:
                if mode == 1:
                    active = True
                    for j in range(N):
                        work[e, j, W_TAU0] = 0.0
                        work[e, j, W_TAU1] = 0.0
                        br[1, e, j] = False
                else:
                    active = not done[e]
                    dt = sc[S_DT]
                    n_sub = int(sc[S_SUBSTEPS])
                    tau_max = sc[S_TAU_MAX]
                    velmode = sc[S_VELMODE] != 0.0
                    kp, ki = sc[S_KP], sc[S_KI]
                    hi0, hi1 = sc[S_HIGH0], sc[S_HIGH1]
                    dist = sc[S_DIST_ON] != 0.0
                    dstd = sc[S_DIST_STD]
                    dbase = _stream_base(keys[e], steps[e], _STREAM_DISTURBANCE)
                    n2 = 2 * N
                    te0 = t[e]
                    for j in range(N):
                        a0 = _clip(actions[e, j, 0], -hi0, hi0)
                        a1 = _clip(actions[e, j, 1], -hi1, hi1)
                        if dist:
                            td0 = dstd * _normal(dbase, n2, 2 * j)
                            td1 = dstd * _normal(dbase, n2, 2 * j + 1)
                        else:
                            td0 = 0.0
                            td1 = 0.0
                        x, y, th = q[e, j, 0], q[e, j, 1], q[e, j, 2]
                        v, w = vel[e, j, 0], vel[e, j, 1]
                        R, r = P[e, j, P_R], P[e, j, P_RW]
                        m_j, m22_j, a_j, d_j = P[e, j, P_M], P[e, j, P_M22], P[e, j, P_A], P[e, j, P_D]
                        mu0_j, mu1_j, mu2_j, mu3_j = P[e, j, P_MU0], P[e, j, P_MU1], P[e, j, P_MU2], P[e, j, P_MU3]
                        sat = False
                        tau0, tau1 = a0, a1
                        pi0, pi1 = pi_int[e, j, 0], pi_int[e, j, 1]
                        for _ in range(n_sub):
                            if velmode:  # FormationCore._inner_loop
                                e0 = a0 - v
                                e1 = a1 - w
                                cmd0 = kp * e0 + ki * (pi0 + e0 * dt)
                                cmd1 = kp * e1 + ki * (pi1 + e1 * dt)
                                f = P[e, j, P_M] * cmd0
                                n = P[e, j, P_M22] * cmd1
                                u0 = 0.5 * r * (f + n / R)
                                u1 = 0.5 * r * (f - n / R)
                                s_ = abs(u0) > tau_max or abs(u1) > tau_max
                                if not s_:
                                    pi0 = pi0 + e0 * dt
                                    pi1 = pi1 + e1 * dt
                                sat = sat or s_
                                tau0 = _clip(u0, -tau_max, tau_max)
                                tau1 = _clip(u1, -tau_max, tau_max)
                            else:
                                sat = sat or abs(tau0) >= tau_max or abs(tau1) >= tau_max
                            tb0 = (tau0 + tau1) / r
                            tb1 = R * (tau0 - tau1) / r
                            x, y, th, v, w = _rk4_robot(x, y, th, v, w, tb0, tb1, td0, td1, m_j, m22_j, a_j, d_j,
                                                        mu0_j, mu1_j, mu2_j, mu3_j, dt)
                        q[e, j, 0], q[e, j, 1], q[e, j, 2] = x, y, th
                        vel[e, j, 0], vel[e, j, 1] = v, w
                        pi_int[e, j, 0], pi_int[e, j, 1] = pi0, pi1
                        last_tau[e, j, 0], last_tau[e, j, 1] = tau0, tau1
                        work[e, j, W_TAU0], work[e, j, W_TAU1] = tau0, tau1
                        br[1, e, j] = sat
                        if sat:
                            sat_steps[e, j] += 1
                    # virtual reference (FormationCore._reference_rk4)
                    rx, ry, rth = ref[e, 0], ref[e, 1], ref[e, 2]
                    tt = te0
                    h = 0.5 * dt
                    s6 = dt / 6.0
                    ref_v = ev[e, EV_REF_V]
                    for _ in range(n_sub):
                        # ReferenceProfile.velocities at t, t + dt/2, t + dt
                        w0 = 0.0
                        wh = 0.0
                        w1 = 0.0
                        for k in range(turns.shape[1]):
                            t0k, Tk, ak = turns[e, k, 0], turns[e, k, 1], turns[e, k, 2]
                            w0 += _bump_terms(tt, t0k, Tk, ak)[0]
                            wh += _bump_terms(tt + 0.5 * dt, t0k, Tk, ak)[0]
                            w1 += _bump_terms(tt + dt, t0k, Tk, ak)[0]
                        w0 = _sine_terms(tt, w0, 0.0, 0.0, sc[S_REF_W], sc[S_AMP], sc[S_PERIOD], sc[S_PHASE])[0]
                        wh = _sine_terms(tt + 0.5 * dt, wh, 0.0, 0.0, sc[S_REF_W], sc[S_AMP], sc[S_PERIOD],
                                         sc[S_PHASE])[0]
                        w1 = _sine_terms(tt + dt, w1, 0.0, 0.0, sc[S_REF_W], sc[S_AMP], sc[S_PERIOD], sc[S_PHASE])[0]
                        v0 = vh = v1 = ref_v
                        sr1, cr1 = math.sin(rth), math.cos(rth)
                        k1x, k1y, k1t = v0 * cr1, v0 * sr1, w0
                        t2 = rth + h * k1t
                        sr, cr = _rotate(sr1, cr1, rth, t2)
                        k2x, k2y, k2t = vh * cr, vh * sr, wh
                        t3 = rth + h * k2t
                        sr, cr = _rotate(sr1, cr1, rth, t3)
                        k3x, k3y, k3t = vh * cr, vh * sr, wh
                        t4 = rth + dt * k3t
                        sr, cr = _rotate(sr1, cr1, rth, t4)
                        k4x, k4y, k4t = v1 * cr, v1 * sr, w1
                        rx = rx + s6 * (k1x + 2 * k2x + 2 * k3x + k4x)
                        ry = ry + s6 * (k1y + 2 * k2y + 2 * k3y + k4y)
                        rth = rth + s6 * (k1t + 2 * k2t + 2 * k3t + k4t)
                        tt = tt + dt
                    ref[e, 0], ref[e, 1], ref[e, 2] = rx, ry, rth
                    t[e] = tt
                    steps[e] += 1
                bo = sc[S_BODY_OFF]
                rb = sc[S_BODY_R]
                te = t[e]
                # pass 1: headings, disc centres, noisy velocities
                noise = sc[S_NOISE_ON] != 0.0
                nbase = _stream_base(keys[e], steps[e], _STREAM_NOISE)
                n4 = 4 * N
                nv = sc[S_NV]
                for j in range(N):
                    th = q[e, j, 2]
                    c, s = math.cos(th), math.sin(th)
                    work[e, j, W_COS], work[e, j, W_SIN] = c, s
                    work[e, j, W_CX] = q[e, j, 0] - bo * c
                    work[e, j, W_CY] = q[e, j, 1] - bo * s
                    work[e, j, W_THW] = _wrap(th)
                    if noise:
                        work[e, j, W_VM] = vel[e, j, 0] + nv * _normal(nbase, n4, 4 * j)
                        work[e, j, W_WM] = vel[e, j, 1] + nv * _normal(nbase, n4, 4 * j + 1)
                    else:
                        work[e, j, W_VM] = vel[e, j, 0]
                        work[e, j, W_WM] = vel[e, j, 1]
                # leader error to the virtual reference (eq. 32)
                d0 = P[e, 0, P_D]
                c0, s0 = work[e, 0, W_COS], work[e, 0, W_SIN]
                ex = ref[e, 0] - (q[e, 0, 0] - d0 * c0)
                ey = ref[e, 1] - (q[e, 0, 1] - d0 * s0)
                re0 = c0 * ex + s0 * ey
                re1 = -s0 * ex + c0 * ey
                re2 = _wrap(ref[e, 2] - q[e, 0, 2])
                ref_dist = math.sqrt(re0 * re0 + re1 * re1)
                rv = ev[e, EV_REF_V]
                rw_ = 0.0
                rwd = 0.0
                rwdd = 0.0
                for k in range(turns.shape[1]):
                    bw, bwd, bwdd = _bump_terms(te, turns[e, k, 0], turns[e, k, 1], turns[e, k, 2])
                    rw_ += bw
                    rwd += bwd
                    rwdd += bwdd
                rw_, rwd, rwdd = _sine_terms(te, rw_, rwd, rwdd, sc[S_REF_W], sc[S_AMP], sc[S_PERIOD], sc[S_PHASE])
                # obstacles: circle centres at t (obstacles.circle_positions)
                M = circ.shape[1]
                Wn = walls.shape[0]
                for m in range(M):
                    if circ[e, m, C_HAS_PATH] == 0.0:
                        cwork[e, m, 0] = circ[e, m, C_X] + circ[e, m, C_VX] * te
                        cwork[e, m, 1] = circ[e, m, C_Y] + circ[e, m, C_VY] * te
                    else:
                        length = circ[e, m, C_LEN]
                        s_raw = (circ[e, m, C_SPEED] * te) % circ[e, m, C_PERIOD]
                        back = circ[e, m, C_LOOP] == 0.0 and s_raw >= length
                        s_p = _clip(2.0 * length - s_raw if back else s_raw, 0.0, length)
                        cnt = 0
                        for i in range(1, pcum.shape[1]):
                            if (pcum[m, i] < s_p) if back else (pcum[m, i] <= s_p):
                                cnt += 1
                        seg = int(_clip(cnt, 0, int(circ[e, m, C_NPTS]) - 2))
                        cwork[e, m, 0], cwork[e, m, 1] = _path_position(
                            s_raw, length, circ[e, m, C_LOOP] != 0.0, seg, pcum[m, seg], ppts[m, seg, 0], ppts[m, seg, 1],
                            pdir[m, seg, 0], pdir[m, seg, 1])
                robots_obs = sc[S_ROBOTS_OBS] != 0.0
                sweep = N > BRUTE_FORCE_MAX
                if sweep:
                    # sort-and-sweep: choose the longer axis (with hysteresis) and insertion-sort
                    # the persistent, nearly sorted order along it (O(N) per step)
                    xmin, xmax, ymin, ymax = _INF, -_INF, _INF, -_INF
                    for j in range(N):
                        cx, cy = work[e, j, W_CX], work[e, j, W_CY]
                        xmin, xmax = min(xmin, cx), max(xmax, cx)
                        ymin, ymax = min(ymin, cy), max(ymax, cy)
                    ex_, ey_ = xmax - xmin, ymax - ymin
                    ax = axis[e]
                    if ax == 0 and ey_ > 1.5 * ex_:
                        ax = 1
                    elif ax == 1 and ex_ > 1.5 * ey_:
                        ax = 0
                    axis[e] = ax
                    col = W_CX if ax == 0 else W_CY
                    for j in range(N):
                        work[e, j, W_KEY] = work[e, j, col]
                    for p_ in range(1, N):
                        k = order[e, p_]
                        key = work[e, k, W_KEY]
                        q_ = p_ - 1
                        while q_ >= 0 and work[e, order[e, q_], W_KEY] > key:
                            order[e, q_ + 1] = order[e, q_]
                            q_ -= 1
                        order[e, q_ + 1] = k
                    for p_ in range(N):
                        work[e, order[e, p_], W_RANK] = p_
                rng_ = sc[S_RANGE]
                wf, we, wc = sc[S_WF], sc[S_WE], sc[S_WC]
                finite = True
                run_v = False
                run_w = False
                run_e = ref_dist > P[e, 0, P_SCALE]
                any_coll = False
                nonfinite_obs = False
                for j in range(N):
                    th = q[e, j, 2]
                    root = P[e, j, P_ROOT] != 0.0
                    pj = parent[j]
                    # true separation / bearing, eqs. (5)-(6)
                    dl = P[e, pj, P_D]
                    dx = q[e, j, 0] - (q[e, pj, 0] - dl * work[e, pj, W_COS])
                    dy = q[e, j, 1] - (q[e, pj, 1] - dl * work[e, pj, W_SIN])
                    if root:
                        L = 0.0
                        psi = 0.0
                        sep_err = 0.0
                        brg_err = 0.0
                    else:
                        L = math.sqrt(dx * dx + dy * dy)
                        psi = _wrap(math.atan2(dy, dx) - q[e, pj, 2])
                        sep_err = P[e, j, P_SEP] - L
                        brg_err = _wrap(P[e, j, P_BRG] - psi)
                    # nearest obstacle edge: circles, walls, then robots (first minimum wins)
                    px, py = work[e, j, W_CX], work[e, j, W_CY]
                    best = _INF
                    bvx = 0.0
                    bvy = 0.0
                    for m in range(M):
                        vx = cwork[e, m, 0] - px
                        vy = cwork[e, m, 1] - py
                        edge = math.sqrt(vx * vx + vy * vy) - circ[e, m, C_RAD]
                        if edge < best:
                            best, bvx, bvy = edge, vx, vy
                    for w_ in range(Wn):
                        xmn, xmx, ymn, ymx = walls[w_, 0], walls[w_, 1], walls[w_, 2], walls[w_, 3]
                        ox = _clip(px, xmn, xmx) - px
                        oy = _clip(py, ymn, ymx) - py
                        if ox == 0.0 and oy == 0.0:
                            s0_, s1_, s2_, s3_ = px - xmn, xmx - px, py - ymn, ymx - py
                            depth, nx, ny = s0_, 1.0, 0.0
                            if s1_ < depth:
                                depth, nx, ny = s1_, -1.0, 0.0
                            if s2_ < depth:
                                depth, nx, ny = s2_, 0.0, 1.0
                            if s3_ < depth:
                                depth, nx, ny = s3_, 0.0, -1.0
                            edge, vx, vy = -depth, nx, ny
                        else:
                            edge, vx, vy = math.sqrt(ox * ox + oy * oy), ox, oy
                        if edge < best:
                            best, bvx, bvy = edge, vx, vy
                    clr_obs = best - rb if M + Wn > 0 else _INF
                    if N > 1:
                        # nearest other robot's edge, exact, ties to the lowest index
                        redge = _INF
                        rk = -1
                        if sweep:
                            # scan outward in sort order; stop once the axis gap alone exceeds the best edge
                            # (|d_axis| <= centre distance, and the rounding is monotone)
                            ki = work[e, j, W_KEY]
                            r0 = int(work[e, j, W_RANK])
                            for p_ in range(r0 + 1, N):
                                k = order[e, p_]
                                if work[e, k, W_KEY] - ki - rb > redge:
                                    break
                                vx = work[e, k, W_CX] - px
                                vy = work[e, k, W_CY] - py
                                edge = math.sqrt(vx * vx + vy * vy) - rb
                                if edge < redge or (edge == redge and k < rk):
                                    redge = edge
                                    rk = k
                            for p_ in range(r0 - 1, -1, -1):
                                k = order[e, p_]
                                if ki - work[e, k, W_KEY] - rb > redge:
                                    break
                                vx = work[e, k, W_CX] - px
                                vy = work[e, k, W_CY] - py
                                edge = math.sqrt(vx * vx + vy * vy) - rb
                                if edge < redge or (edge == redge and k < rk):
                                    redge = edge
                                    rk = k
                        else:
                            for k in range(N):
                                if k != j:
                                    vx = work[e, k, W_CX] - px
                                    vy = work[e, k, W_CY] - py
                                    edge = math.sqrt(vx * vx + vy * vy) - rb
                                    if edge < redge:
                                        redge = edge
                                        rk = k
                        clr_rob = redge - rb
                        if robots_obs and redge < best:
                            best = redge
                            bvx = work[e, rk, W_CX] - px
                            bvy = work[e, rk, W_CY] - py
                    else:
                        clr_rob = _INF
                    coll = min(clr_obs, clr_rob) <= 0.0
                    any_coll = any_coll or coll
                    if best <= rng_:
                        s_j = max(best, sc[S_MIN_DIST])
                        ang = _wrap(math.atan2(bvy, bvx) - th)
                    else:
                        s_j = rng_
                        ang = 0.0
                    # sensor noise on L and Psi
                    if noise and not root:
                        L_m = L + sc[S_NS] * _normal(nbase, n4, 4 * j + 2)
                        psi_m = psi + sc[S_NB] * _normal(nbase, n4, 4 * j + 3)
                    else:
                        L_m = L
                        psi_m = psi
                    # observation row
                    obs[e, j, 0] = L_m
                    obs[e, j, 1] = psi_m
                    obs[e, j, 2] = P[e, j, P_SEP]
                    obs[e, j, 3] = P[e, j, P_BRG]
                    obs[e, j, 4] = work[e, j, W_VM]
                    obs[e, j, 5] = work[e, j, W_WM]
                    obs[e, j, 6] = work[e, j, W_THW]
                    if root:
                        obs[e, j, 7] = 0.0
                        obs[e, j, 8] = 0.0
                        obs[e, j, 9] = work[e, j, W_THW]
                        obs[e, j, 10] = 0.0
                        obs[e, j, 11] = 0.0
                    else:
                        obs[e, j, 7] = work[e, pj, W_VM]
                        obs[e, j, 8] = work[e, pj, W_WM]
                        obs[e, j, 9] = work[e, pj, W_THW]
                        obs[e, j, 10] = work[e, pj, W_TAU0]
                        obs[e, j, 11] = work[e, pj, W_TAU1]
                    obs[e, j, 12] = s_j
                    obs[e, j, 13] = ang
                    if j == 0:
                        obs[e, j, 14], obs[e, j, 15], obs[e, j, 16] = re0, re1, re2
                    else:
                        obs[e, j, 14], obs[e, j, 15], obs[e, j, 16] = 0.0, 0.0, 0.0
                    obs[e, j, 17], obs[e, j, 18], obs[e, j, 19], obs[e, j, 20], obs[e, j, 21], obs[e, j, 22] = rv, rw_, 0.0, rwd, 0.0, rwdd
                    obs[e, j, 23] = P[e, j, P_ROOT]
                    # reward terms
                    if j == 0:
                        form = ref_dist + abs(re2)
                    else:
                        form = abs(sep_err) + abs(brg_err)
                    t0_, t1_ = work[e, j, W_TAU0], work[e, j, W_TAU1]
                    effort = (t0_ * t0_ + t1_ * t1_) / sc[S_TAU_MAX_SQ]
                    cf = 1.0 if coll else 0.0
                    rew = -wf * form - we * effort - wc * cf
                    for k in range(24):
                        if not math.isfinite(obs[e, j, k]):
                            nonfinite_obs = True
                    reward[e, j] = rew
                    fr[0, e, j] = sep_err
                    fr[1, e, j] = brg_err
                    fr[2, e, j] = clr_obs
                    fr[3, e, j] = clr_rob
                    fr[4, e, j] = -wf * form
                    fr[5, e, j] = -we * effort
                    fr[6, e, j] = -wc * cf
                    br[0, e, j] = coll
                    pose[e, j, 0], pose[e, j, 1], pose[e, j, 2] = q[e, j, 0], q[e, j, 1], th
                    velo[e, j, 0], velo[e, j, 1] = vel[e, j, 0], vel[e, j, 1]
                    tauo[e, j, 0], tauo[e, j, 1] = t0_, t1_
                    # divergence tests
                    for k in range(3):
                        if not math.isfinite(q[e, j, k]):
                            finite = False
                    if not (math.isfinite(vel[e, j, 0]) and math.isfinite(vel[e, j, 1])):
                        finite = False
                    if abs(vel[e, j, 0]) > sc[S_MAX_V]:
                        run_v = True
                    if abs(vel[e, j, 1]) > sc[S_MAX_W]:
                        run_w = True
                    if abs(sep_err) > P[e, j, P_SCALE]:
                        run_e = True
                if nonfinite_obs:  # never a NaN observation (np.nan_to_num of the reference)
                    for j in range(N):
                        for k in range(24):
                            if not math.isfinite(obs[e, j, k]):
                                obs[e, j, k] = 0.0
                        if not math.isfinite(reward[e, j]):
                            reward[e, j] = -1e6
                code = CAUSE_NONE
                if not finite:
                    code = CAUSE_NONFINITE
                elif run_v:
                    code = CAUSE_SPEED
                elif run_w:
                    code = CAUSE_OMEGA
                elif run_e:
                    code = CAUSE_ERROR
                diverged = code != CAUSE_NONE and active
                if diverged and math.isnan(div_at[e]):
                    div_at[e] = te
                term = active and (diverged or (sc[S_ON_COLL] != 0.0 and any_coll))
                trunc = active and (not term) and steps[e] >= sc[S_MAX_CYCLES]
                if term or trunc:
                    done[e] = True
                tarr[e] = te
                referr[e, 0], referr[e, 1], referr[e, 2] = re0, re1, re2
                be[0, e], be[1, e], be[2, e] = diverged, term, trunc
                cause[e] = code if diverged else CAUSE_NONE


    _kernel_serial = cached_njit(nogil=True, error_model="numpy", boundscheck=False)(_kernel_impl)
    _kernel_parallel = cached_njit(nogil=True, parallel=True, error_model="numpy", boundscheck=False)(
        _renamed(_kernel_impl, "_kernel_impl_parallel")
    )



def step_batch(parallel: bool, *args) -> None:
    """One control sample of every environment (``prange`` over environments if ``parallel``).

    The parallel loop is scheduled in chunks of about 1/8 of a thread's share,
    handed out dynamically, so that a core slowed by another process does not
    hold the whole step back.
    """
    if parallel:
        E = args[0].shape[0]
        chunk = max(16, E // (8 * numba.get_num_threads()))
        with numba.parallel_chunksize(chunk):
            _kernel_parallel(0, _NO_MASK, *args)
    else:
        _kernel_serial(0, _NO_MASK, *args)


def observe_batch(mask, *args) -> None:
    """Observe the environments selected by ``mask`` after a reset (leader torques 0)."""
    _kernel_serial(1, mask, _NO_ACTIONS, *args)

