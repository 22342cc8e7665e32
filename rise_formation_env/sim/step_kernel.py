"""Compiled (numba) backend of :class:`~rise_formation_env.sim.core.FormationCore`.

One fused kernel per control sample and environment: inputs -> RK4 substeps of
the plant (2)-(3) and of the virtual reference (4) -> true geometry (5)-(7),
(32) -> obstacle sensing -> sensor noise -> observation, named reward terms,
divergence and termination.

**One source per equation.** The kernel holds no equation of its own: it
calls the :func:`~rise_formation_env.sim.elementwise.jitable` scalar functions of
:mod:`.dynamics` (``rk4_plant_heading``, ``pi_velocity_loop``, ``body_inputs``), :mod:`.tracking_laws` (the torque
inner loop's laws: ``velocity_tracking_error_terms``, ``nn_hidden_terms``, ``rise_feedback_terms`` ...),
:mod:`.rng` (``stream_base``, ``normal_at``: the ziggurat's equations),
:mod:`.reference` (``bump_turn``, ``sine_turn``, ``reference_rk4``),
:mod:`.formation` (``point_behind``, ``leader_separation_bearing``,
``reference_error``) and :mod:`.obstacles` (``circle_edge``, ``wall_edge``,
``sensed_reading``, ``path_arc``, ``path_point``) and :mod:`.outcomes` (``formation_error``,
``reward_terms``, ``divergence_code``), which the numpy backend calls on arrays.
What is left here is structure: loops, the order of the steps, packing.
``tests/test_equations.py`` checks every equation (scalar vs array vs
compiled call), ``tests/test_kernels.py`` the whole step against the numpy
backend (to ~1e-12, not bit for bit: numpy's SIMD ``sin``/``cos``/``log``
differ from libm in the last bit, and the helpers of :mod:`.elementwise` take
scalar shortcuts: ``wrap_angle`` is the identity inside ``[-pi, pi]``, the
later RK4 stages get ``sin``/``cos`` by angle addition).

Within this backend the result for one environment is **bit-identical whatever
the batch size**: every environment is computed by the same scalar code from
its own state and its own counter-based random stream (:mod:`.rng`), with no
reduction across environments; large batches run the same per-environment
function under ``prange`` on all cores.

Robot-robot sensing is sub-quadratic: for more than :data:`BRUTE_FORCE_MAX`
robots a sort-and-sweep along the formation's longer axis (insertion sort of a
persistent, nearly sorted order, then a scan that stops when the axis gap alone
exceeds the best edge distance) finds the exact nearest other robot, with the
same ties-to-the-lowest-index rule as the numpy reference.

Packed arrays: their columns come from the field tables of :mod:`.layouts`
(``SC``, ``P``, ``EV``, ``CIRC``, ``WORK``, ``OBS``, ``FR``, ``BR``);
:func:`pack_params` fills them from a core. The per-environment parameter
arrays (``P``, ``ev``, ``turns``, ``circ``) hold one row per environment when
a ``randomize:`` section makes them differ, else a single shared row (shape
``(1, ...)``) that every environment reads: the same values, so the same
results bit for bit, without streaming ``E`` copies through the caches.

Entry points callable from other ``@njit`` code (fused rollouts):
:func:`step_envs` and :func:`observe_envs`, with the argument tuples of
:meth:`FormationCore.kernel_state`, :meth:`FormationCore.kernel_params` and
``tuple(FormationCore.new_raw())``.

Compile cache: the kernels are compiled on first use and cached on disk, never
inside the installed package: in ``$NUMBA_CACHE_DIR`` if set, else in the
per-user cache folder ``~/.cache/rise-formation-env/numba``
(``$XDG_CACHE_HOME`` if set; ``~/Library/Caches`` on macOS, ``%LOCALAPPDATA%``
on Windows); see :mod:`rise_formation_env.sim.numba_cache`. A change to any module
of the equations invalidates the cache (``depends``). Deleting that folder is
always safe.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import dynamics, elementwise, formation, layouts, obstacles, outcomes, reference, rng, tracking_laws
from .backends import run_variant
from .dynamics import body_inputs, coriolis_coefficient, friction_terms, pi_velocity_loop, rk4_plant_heading, wheel_torque_pair
from .elementwise import clip, wrap_angle
from .formation import leader_separation_bearing, point_behind, reference_error
from .obstacles import circle_edge, path_arc, path_point, sensed_reading, wall_edge
from .outcomes import CAUSE_ERROR, CAUSE_NONE, CAUSE_NONFINITE, CAUSE_OMEGA, CAUSE_SPEED  # noqa: F401  (re-exported)
from .outcomes import divergence_code, error_runaway, formation_error, observation_row, reward_terms
from .reference import bump_turn, reference_rk4, sine_turn
from .rng import mix, normal_at, stream_base
from .tracking_laws import (INNER_LOOP_CODES, alpha_terms, beta1_terms, computed_torque_terms, nn_comparison_torque_terms,
                            nn_hidden_terms, nn_input_terms, nn_weight_rate_terms, nn_weight_step_terms,
                            rise_feedback_terms, rise_integral_terms, rise_torque_terms, torque_saturated_terms,
                            velocity_tracking_error_terms)

try:  # numba is a core dependency, but keep the numpy reference usable without it
    import numba
    from numba import prange

    from .numba_cache import cached_njit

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
    "step_serial",
    "observe_batch",
    "step_envs",
    "observe_envs",
]

#: up to this many robots per environment, robot-robot sensing is the plain O(N^2) scan.
BRUTE_FORCE_MAX = 16
#: batches of at least this many environments run under ``prange`` (all cores).
PARALLEL_MIN_ENVS = 64

#: per-robot float outputs ``fr[k]`` (shape ``(FR.n, E, N)``; :data:`layouts.FR`).
FR_FIELDS = layouts.FR.names()
#: per-robot bool outputs ``br[k]`` (shape ``(BR.n, E, N)``; :data:`layouts.BR`).
BR_FIELDS = layouts.BR.names()

# column offsets (namedtuples of ints: numba compile-time constants)
S, PP, EVC, CC, W, F, B = (layouts.SC.at, layouts.P.at, layouts.EV.at, layouts.CIRC.at, layouts.WORK.at,
                           layouts.FR.at, layouts.BR.at)
#: the observation columns the kernel writes (and keeps finite); optional fields after them are written by
#: their own pass after the kernel (``layouts.OPTIONAL_OBSERVATION_FIELDS``)
OBS_BASE = layouts.OBS.n

#: Stage-ablation flags (bits) of the profiling builds (:func:`ablated_serial_kernel`,
#: ``benchmarks/throughput.py --profile``). ``_ABLATE`` is 0 in the real kernels: numba freezes a
#: global as a compile-time constant, so every ``if _ABLATE & ...`` branch is pruned at compile time.
ABLATE_NORMALS = 1  # every standard normal (disturbances, sensor noise) replaced by 0
ABLATE_REFERENCE = 2  # virtual reference: RK4 substeps and turn rates (4)
ABLATE_DYNAMICS = 4  # PI velocity loop and RK4 substeps of the plant (2)-(3)
ABLATE_SENSING = 8  # headings, disc centres, moving circles, obstacle and robot-robot edges
ABLATE_OBSERVATION = 16  # geometry (5)-(6), sensed reading, observation rows and their finite check
ABLATE_REWARDS = 32  # reward terms, divergence tests, termination / truncation, (32) outputs
ABLATE_INFOS = 64  # packed per-robot info outputs (errors, clearances, reward terms, pose, velocity, torque)
#: profile stage -> flag, in the kernel's order
ABLATION_STAGES = {"random normals": ABLATE_NORMALS, "reference": ABLATE_REFERENCE, "dynamics (RK4)": ABLATE_DYNAMICS,
                   "sensing": ABLATE_SENSING, "observation": ABLATE_OBSERVATION,
                   "rewards / termination": ABLATE_REWARDS, "info outputs": ABLATE_INFOS}
_ABLATE = 0

_STREAM_DISTURBANCE = np.uint64(rng.STREAM_DISTURBANCE)
_STREAM_NOISE = np.uint64(rng.STREAM_NOISE)
#: the modules whose equations the kernels compile in (their sources key the disk cache)
_DEPENDS = (dynamics, elementwise, formation, layouts, obstacles, outcomes, reference, rng, tracking_laws)
#: inner-loop codes (compile-time constants)
_INNER_NN = INNER_LOOP_CODES["nn"]
_INNER_CT = INNER_LOOP_CODES["computed_torque"]
_N_IN_INNER = tracking_laws.NN_INPUTS_LEADER


def pack_params(core) -> dict:
    """Pack a :class:`FormationCore`'s constants into the kernel's arrays (columns: :mod:`.layouts`).

    Derived constants are computed here with the same numpy expressions as the
    reference implementation, so that both backends start from identical values.
    """
    cfg = core.config
    p = core.params
    N = core.n_robots
    tc, ef, rw, ac = cfg.termination, cfg.effects, cfg.reward, cfg.action
    E = core.num_envs
    P = np.zeros((E, N, layouts.P.n))  # per environment: randomised scenarios draw plant / formation values at reset
    P[..., PP.M], P[..., PP.M22], P[..., PP.A], P[..., PP.D], P[..., PP.R], P[..., PP.RW] = p.m, p.m22, p.a, p.d, p.R, p.r
    P[..., layouts.P.slice("mu")] = p.mu
    P[..., PP.SEP], P[..., PP.BRG], P[..., PP.ROOT] = core.sep_d, core.brg_d, core.is_root
    P[..., PP.SCALE] = outcomes.divergence_scale(tc.max_error_factor, core.is_root, core.sep_d)
    sc = np.zeros(layouts.SC.n)
    sc[S.DT], sc[S.SUBSTEPS], sc[S.TAU_MAX] = core.dt, core.substeps, core.tau_max
    sc[S.VELMODE], sc[S.KP], sc[S.KI] = core.velocity_mode, ac.inner_kp, ac.inner_ki
    sc[S.DIST_ON] = bool(ef.disturbance and ef.disturbance_std > 0)
    sc[S.DIST_STD], sc[S.NOISE_ON] = ef.disturbance_std, bool(ef.noise)
    sc[S.NV], sc[S.NS], sc[S.NB] = ef.noise_velocity, ef.noise_separation, ef.noise_bearing
    ob = core.obstacles
    sc[S.BODY_R], sc[S.BODY_OFF] = core.body_radius, core.body_offset
    sc[S.ROBOTS_OBS], sc[S.RANGE], sc[S.MIN_DIST] = ob.robots_as_obstacles, ob.sensing_range, ob.min_distance
    sc[S.WF], sc[S.WE], sc[S.WC] = rw.formation, rw.effort, rw.collision
    sc[S.MAX_V], sc[S.MAX_W], sc[S.ON_COLL], sc[S.MAX_CYCLES] = tc.max_speed, tc.max_omega, tc.on_collision, core.max_cycles
    sc[layouts.SC.slice("high")] = core.action_high
    ref = core.reference
    sc[S.REF_W], sc[S.AMP], sc[S.PERIOD], sc[S.PHASE] = ref.omega, ref.amplitude, ref.period, ref.phase
    sc[S.TAU_MAX_SQ] = core.tau_max**2
    _pack_inner(sc, core)
    ev = np.zeros((E, layouts.EV.n))
    ev[:, EVC.REF_V] = ref.v
    K = np.shape(ref.turn_t0)[-1]
    turns = np.zeros((E, K, 3))
    turns[..., 0], turns[..., 1], turns[..., 2] = ref.turn_t0, ref.turn_T, ref.turn_angle
    M = ob.n_circles
    circ = np.zeros((E, M, layouts.CIRC.n))
    circ[..., layouts.CIRC.slice("centre")] = ob.centre0
    circ[..., CC.RAD] = ob.radius
    circ[..., layouts.CIRC.slice("vel")] = ob.velocity
    circ[..., CC.HAS_PATH], circ[..., CC.LOOP], circ[..., CC.NPTS] = ob.has_path, ob.loop, ob.path_n_points
    circ[..., CC.LEN], circ[..., CC.PERIOD], circ[..., CC.SPEED] = ob.path_length, ob.path_period, ob.speed
    return dict(
        P=_shared_rows(P),
        parent=np.ascontiguousarray(core.parent_safe, dtype=np.int64),
        sc=sc,
        ev=_shared_rows(ev),
        turns=_shared_rows(turns),
        circ=_shared_rows(circ),
        ppts=np.array(ob.path_points, dtype=np.float64, order="C"),
        pcum=np.array(ob.path_cum, dtype=np.float64, order="C"),
        pdir=np.array(ob.path_seg_dir, dtype=np.float64, order="C"),
        walls=np.array(ob.walls, dtype=np.float64, order="C").reshape(-1, 4),
    )


def _pack_inner(sc: np.ndarray, core) -> None:
    """The torque inner loop's code, offsets and resolved parameters (``core.inner_gains``) into ``sc``."""
    g = core.inner_gains
    sc[S.INNER] = core.inner_code if core.velocity_mode else 0
    lay = core.inner_layout
    if lay is not None:
        sc[S.IN_NH], sc[S.IN_V], sc[S.IN_RISE], sc[S.IN_EC0] = lay.N_h, lay.v, lay.rise, lay.ec0
        sc[S.IN_SIG], sc[S.IN_WDOT], sc[S.IN_X] = lay.sig, lay.wdot, lay.x
        sc[S.IN_KS], sc[S.IN_LEADER_KS], sc[S.IN_F] = g["k_s"], g["leader_k_s"], g["F"]
        sc[S.IN_SIGMA_MOD], sc[S.IN_KAPPA_E], sc[S.IN_ANTIWINDUP] = g["sigma_mod"], g["kappa_e"], bool(g["anti_windup"])
    if core.inner_loop == "nn_rise":
        sc[S.IN_BETA2], sc[S.IN_KBETA], sc[S.IN_KW], sc[S.IN_KE] = g["beta2"], g["K_beta"], g["K_W"], g["K_e"]
        sc[S.IN_KWE], sc[S.IN_KEC], sc[S.IN_ALPHA0] = g["K_We"], g["K_ec"], g["alpha0"]
        sc[S.IN_ALPHA_PRINTED], sc[S.IN_WTERM_WDOT] = g["alpha_mode"] == "printed", g["alpha_weight_term"] == "W_dot"
        sc[S.IN_HAS_B1MAX], sc[S.IN_B1MAX] = g["beta1_max"] is not None, g["beta1_max"] or 0.0
        sc[S.IN_HAS_PHI], sc[S.IN_PHI] = g["boundary_layer"] is not None, g["boundary_layer"] or 1.0
    if core.inner_loop == "computed_torque":
        sc[S.IN_KCT] = g["K_ct"]


def _shared_rows(a: np.ndarray) -> np.ndarray:
    """``a`` (C-contiguous), or its first row alone (shape ``(1, ...)``) when every environment's row is
    the same bit for bit (a scenario without ``randomize:``): the kernel then reads the one row for every
    environment (:func:`_row`), which keeps the per-environment parameter reads in the L1 cache."""
    a = np.ascontiguousarray(a)
    if a.shape[0] > 1 and a.size:
        flat = a.reshape(a.shape[0], -1).view(np.uint64)
        if (flat == flat[:1]).all():
            return np.ascontiguousarray(a[:1])
    return a


#: the order of :func:`pack_params`'s arrays in a kernel call (``FormationCore.kernel_params``).
PARAM_NAMES = ("P", "parent", "sc", "ev", "turns", "circ", "ppts", "pcum", "pdir", "walls")


def _renamed(fn, name):
    """A copy of ``fn`` under another name (a separate numba cache entry)."""
    import types

    g = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    g.__qualname__ = name
    return g


_NO_MASK = np.zeros(0, dtype=bool)
_NO_ACTIONS = np.zeros((0, 0, 2))

if HAVE_NUMBA:
    _INF = np.inf

    _jit = cached_njit(depends=_DEPENDS, nogil=True, error_model="numpy", boundscheck=False)
    # The stages (per environment, taking arrays) and the kernels are compiled without numba's
    # reference counting (``_nrt=False``; they allocate nothing): with it, every call with array
    # arguments costs an atomic increment and decrement per array (measured: 3x the whole step
    # when called per robot). Without it a stage call costs what any call costs; each stage is
    # compiled once and shared by the serial and the parallel kernel.
    _stage = cached_njit(depends=_DEPENDS, nogil=True, error_model="numpy", boundscheck=False, _nrt=False)

    @_jit
    def _mix(z):
        """:func:`rng.mix` compiled (kept as a small cached kernel: the install tests probe the cache with it)."""
        return mix(z)

    @_jit
    def _normal(base, i):
        """Normal ``i`` of ``rng.normal`` (:func:`.rng.normal_at`, the ziggurat) of a stream base."""
        if _ABLATE & ABLATE_NORMALS:
            return 0.0
        return normal_at(base, np.uint64(i))

    @_stage
    def _row(a, e):
        """Row of environment ``e`` in a per-environment parameter array, or its only row when shared
        (:func:`_shared_rows`)."""
        return e if a.shape[0] > 1 else e - e  # (e - e: the type of e, also for a uint64 prange index)

    @_stage
    def _turn_rate(e, t, turns, sc):
        """``(omega_r, omega_r', omega_r'')`` of the reference at ``t`` (``ReferenceProfile.velocities``)."""
        w = 0.0
        wd = 0.0
        wdd = 0.0
        te = _row(turns, e)
        for k in range(turns.shape[1]):
            bw, bwd, bwdd = bump_turn(t, turns[te, k, 0], turns[te, k, 1], turns[te, k, 2])
            w += bw
            wd += bwd
            wdd += bwdd
        w = w + sc[S.REF_W]
        if sc[S.AMP] != 0.0:
            sw, swd, swdd = sine_turn(t, sc[S.AMP], sc[S.PERIOD], sc[S.PHASE])
            w, wd, wdd = w + sw, wd + swd, wdd + swdd
        return w, wd, wdd

    # ------------------------------------------------------------------
    # Stage 0: the sample's standard normals, all drawn up front
    # ------------------------------------------------------------------
    @_stage
    def _draw_env(e, stepping, keys, steps, P, work, sc):
        """Every standard normal of environment ``e``'s sample into the work columns ``z``: the
        disturbance pair of each robot (stream ``STREAM_DISTURBANCE`` at the step index before the
        step), its velocity-noise pair and, for followers, its (L, Psi)-noise pair (``STREAM_NOISE`` at
        the step index after it): normals ``2j, 2j + 1`` of the disturbance stream and ``4j .. 4j + 3``
        of the noise stream, as ``rng.normal`` numbers them."""
        N = work.shape[1]
        if stepping and sc[S.DIST_ON] != 0.0:
            dbase = stream_base(keys[e], np.uint64(steps[e]), _STREAM_DISTURBANCE)
            for j in range(N):
                work[e, j, W.Z] = _normal(dbase, 2 * j)
                work[e, j, W.Z + 1] = _normal(dbase, 2 * j + 1)
        if sc[S.NOISE_ON] != 0.0:
            nbase = stream_base(keys[e], np.uint64(steps[e] + 1 if stepping else steps[e]), _STREAM_NOISE)
            for j in range(N):
                work[e, j, W.Z + 2] = _normal(nbase, 4 * j)
                work[e, j, W.Z + 3] = _normal(nbase, 4 * j + 1)
            pe = _row(P, e)
            for j in range(N):
                if P[pe, j, PP.ROOT] == 0.0:
                    work[e, j, W.Z + 4] = _normal(nbase, 4 * j + 2)
                    work[e, j, W.Z + 5] = _normal(nbase, 4 * j + 3)

    # ------------------------------------------------------------------
    # Stage 1: plant and reference over the substeps of one control sample
    # ------------------------------------------------------------------
    @_stage
    def _torque_inner(e, j, first, vc0, vc1, th, v, w, m, m22, a, R, r, mu1, mu2, mu3, mu4, root, inner, sc):
        """The torque inner loop (``action.inner_loop``), one physics step of robot ``j`` of ``e``: the scalar form
        of :func:`.tracking_laws.torque_inner_step` (the same laws, the sums in the same order); its state
        and scratch in ``inner[e, j]`` (:class:`.tracking_laws.InnerState`). Returns ``(tau_R, tau_L, saturated)``."""
        code = sc[S.INNER]
        tau_max = sc[S.TAU_MAX]
        ec0, ec1 = velocity_tracking_error_terms(vc0, vc1, v, w)
        if code == _INNER_CT:
            cc = coriolis_coefficient(w, m, a)
            fr0, fr1 = friction_terms(v, w, mu1, mu2, mu3, mu4)
            K = sc[S.IN_KCT]
            t1, t2 = computed_torque_terms(m, 0.0, 0.0, m22, 0.0, -cc, cc, 0.0, fr0, fr1, vc0, vc1, 0.0, 0.0, ec0, ec1,
                                           K, K)
            u0, u1 = wheel_torque_pair(t1, t2, R, r)
            return clip(u0, -tau_max, tau_max), clip(u1, -tau_max, tau_max), torque_saturated_terms(u0, u1, tau_max,
                                                                                                    tau_max)
        dt = sc[S.DT]
        Nh = int(sc[S.IN_NH])
        iv, ir, i0 = int(sc[S.IN_V]), int(sc[S.IN_RISE]), int(sc[S.IN_EC0])
        isg, iwd, ix = int(sc[S.IN_SIG]), int(sc[S.IN_WDOT]), int(sc[S.IN_X])
        if first:
            inner[e, j, i0], inner[e, j, i0 + 1] = ec0, ec1
        # (19): the leader's input form with zero v_c rates, sigma, f_hat
        xs = nn_input_terms(True, vc0, vc1, 0.0, 0.0, 0.0, 0.0, th, v, w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        for k in range(_N_IN_INNER):
            inner[e, j, ix + k] = xs[k]
        x0 = inner[e, j, ix]
        for h in range(Nh):
            inner[e, j, isg + h] = inner[e, j, iv + h] * x0
        for k in range(1, _N_IN_INNER):
            xk = inner[e, j, ix + k]
            vk = iv + k * Nh
            for h in range(Nh):
                inner[e, j, isg + h] = inner[e, j, isg + h] + inner[e, j, vk + h] * xk
        for h in range(Nh):
            inner[e, j, isg + h] = nn_hidden_terms(inner[e, j, isg + h])
        s0 = inner[e, j, isg]
        f0 = inner[e, j, 0] * s0
        f1 = inner[e, j, 1] * s0
        for h in range(1, Nh):
            sh = inner[e, j, isg + h]
            f0 = f0 + inner[e, j, 2 * h] * sh
            f1 = f1 + inner[e, j, 2 * h + 1] * sh
        # (31)
        ec_norm = math.sqrt(ec0 * ec0 + ec1 * ec1)
        leak = sc[S.IN_SIGMA_MOD] != 0.0 or sc[S.IN_KAPPA_E] != 0.0
        for h in range(Nh):
            inner[e, j, iwd + 2 * h], inner[e, j, iwd + 2 * h + 1] = nn_weight_rate_terms(
                inner[e, j, isg + h], ec0, ec1, inner[e, j, 2 * h], inner[e, j, 2 * h + 1], sc[S.IN_F],
                sc[S.IN_SIGMA_MOD], sc[S.IN_KAPPA_E], ec_norm, leak)
        k_s = sc[S.IN_LEADER_KS] if root else sc[S.IN_KS]
        alpha, beta1 = 0.0, 0.0
        if code == _INNER_NN:  # the controller of [15]
            tb0 = nn_comparison_torque_terms(f0, ec0, k_s)
            tb1 = nn_comparison_torque_terms(f1, ec1, k_s)
        else:  # NN/RISE (20)-(21), beta1 (30), alpha (Section IV), ||e|| = 0
            acc = inner[e, j, 0] * inner[e, j, 0]
            for k in range(1, 2 * Nh):
                acc = acc + inner[e, j, k] * inner[e, j, k]
            W_norm = math.sqrt(acc)
            W_term = W_norm
            if sc[S.IN_WTERM_WDOT] != 0.0:
                accd = inner[e, j, iwd] * inner[e, j, iwd]
                for k in range(1, 2 * Nh):
                    accd = accd + inner[e, j, iwd + k] * inner[e, j, iwd + k]
                W_term = math.sqrt(accd)
            if sc[S.IN_ALPHA_PRINTED] != 0.0:
                alpha = alpha_terms(ec_norm, 0.0, W_term, sc[S.IN_F], math.sqrt(Nh), sc[S.IN_BETA2], sc[S.IN_ALPHA0],
                                    sc[S.IN_KW], sc[S.IN_KE], sc[S.IN_KWE], sc[S.IN_KEC])
            else:
                alpha = sc[S.IN_ALPHA0]
            beta1 = beta1_terms(W_norm, 0.0, ec_norm, sc[S.IN_KBETA], sc[S.IN_KW], sc[S.IN_KE], sc[S.IN_KWE],
                                sc[S.IN_KEC], sc[S.IN_HAS_B1MAX] != 0.0, sc[S.IN_B1MAX])
            tb0 = rise_torque_terms(f0, rise_feedback_terms(ec0, inner[e, j, i0], inner[e, j, ir], k_s))
            tb1 = rise_torque_terms(f1, rise_feedback_terms(ec1, inner[e, j, i0 + 1], inner[e, j, ir + 1], k_s))
        u0, u1 = wheel_torque_pair(tb0, tb1, R, r)
        sat = torque_saturated_terms(u0, u1, tau_max, tau_max)
        if not (sat and sc[S.IN_ANTIWINDUP] != 0.0):
            if code != _INNER_NN:
                has_phi = sc[S.IN_HAS_PHI] != 0.0
                b2, phi = sc[S.IN_BETA2], sc[S.IN_PHI]
                inner[e, j, ir] = rise_integral_terms(inner[e, j, ir], ec0, alpha, beta1, b2, k_s, dt, has_phi, phi)
                inner[e, j, ir + 1] = rise_integral_terms(inner[e, j, ir + 1], ec1, alpha, beta1, b2, k_s, dt, has_phi,
                                                          phi)
            for k in range(2 * Nh):
                inner[e, j, k] = nn_weight_step_terms(inner[e, j, k], inner[e, j, iwd + k], dt)
        return clip(u0, -tau_max, tau_max), clip(u1, -tau_max, tau_max), sat

    @_stage
    def _plant_env(e, actions, q, vel, steps, last_tau, pi_int, inner, keys, sat_steps, work, br, P, sc):
        """Robots of environment ``e``: held inputs, disturbances, inner loop (PI or torque law), RK4
        (``FormationCore.step``)."""
        N = q.shape[1]
        dt = sc[S.DT]
        n_sub = int(sc[S.SUBSTEPS])
        tau_max = sc[S.TAU_MAX]
        velmode = sc[S.VELMODE] != 0.0
        torque_inner = sc[S.INNER] != 0.0
        fresh = steps[e] == 0
        dist = sc[S.DIST_ON] != 0.0
        dstd = sc[S.DIST_STD]
        pe = _row(P, e)
        for j in range(N):
            a0 = clip(actions[e, j, 0], -sc[S.HIGH], sc[S.HIGH])
            a1 = clip(actions[e, j, 1], -sc[S.HIGH + 1], sc[S.HIGH + 1])
            td0 = 0.0
            td1 = 0.0
            if dist:  # drawn by _draw_env
                td0, td1 = dstd * work[e, j, W.Z], dstd * work[e, j, W.Z + 1]
            x, y, th = q[e, j, 0], q[e, j, 1], q[e, j, 2]
            v, w = vel[e, j, 0], vel[e, j, 1]
            R, r = P[pe, j, PP.R], P[pe, j, PP.RW]
            m, m22, a, d = P[pe, j, PP.M], P[pe, j, PP.M22], P[pe, j, PP.A], P[pe, j, PP.D]
            mu1, mu2, mu3, mu4 = P[pe, j, PP.MU], P[pe, j, PP.MU + 1], P[pe, j, PP.MU + 2], P[pe, j, PP.MU + 3]
            sat = False
            tau0, tau1 = a0, a1
            iv, iw = pi_int[e, j, 0], pi_int[e, j, 1]
            root = P[pe, j, PP.ROOT] != 0.0
            sn, cs = math.sin(th), math.cos(th)
            for k in range(0 if _ABLATE & ABLATE_DYNAMICS else n_sub):
                if velmode:
                    if torque_inner:
                        tau0, tau1, s_ = _torque_inner(e, j, fresh and k == 0, a0, a1, wrap_angle(th), v, w, m, m22, a,
                                                       R, r, mu1, mu2, mu3, mu4, root, inner, sc)
                    else:
                        tau0, tau1, iv, iw, s_ = pi_velocity_loop(a0, a1, v, w, iv, iw, m, m22, R, r, sc[S.KP],
                                                                  sc[S.KI], dt, tau_max)
                    sat = sat or s_
                else:
                    sat = sat or abs(tau0) >= tau_max or abs(tau1) >= tau_max
                tb0, tb1 = body_inputs(tau0, tau1, R, r)
                x, y, th, v, w, sn, cs = rk4_plant_heading(x, y, th, sn, cs, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu1,
                                                           mu2, mu3, mu4, dt)
            q[e, j, 0], q[e, j, 1], q[e, j, 2] = x, y, th
            work[e, j, W.COS], work[e, j, W.SIN] = cs, sn  # the sensing's (_measure_env)
            vel[e, j, 0], vel[e, j, 1] = v, w
            pi_int[e, j, 0], pi_int[e, j, 1] = iv, iw
            last_tau[e, j, 0], last_tau[e, j, 1] = tau0, tau1
            work[e, j, W.TAU], work[e, j, W.TAU + 1] = tau0, tau1
            br[B.SATURATED, e, j] = sat
            if sat:
                sat_steps[e, j] += 1

    @_stage
    def _reference_env(e, ref, t, ev, turns, sc):
        """Virtual reference of environment ``e`` over the substeps (``FormationCore._reference_rk4``)."""
        if _ABLATE & ABLATE_REFERENCE:
            t[e] = t[e] + sc[S.DT] * sc[S.SUBSTEPS]
            return
        dt = sc[S.DT]
        rx, ry, rth = ref[e, 0], ref[e, 1], ref[e, 2]
        tt = t[e]
        v = ev[_row(ev, e), EVC.REF_V]
        for _ in range(int(sc[S.SUBSTEPS])):
            w0 = _turn_rate(e, tt, turns, sc)[0]
            wh = _turn_rate(e, tt + 0.5 * dt, turns, sc)[0]
            w1 = _turn_rate(e, tt + dt, turns, sc)[0]
            rx, ry, rth = reference_rk4(rx, ry, rth, v, v, v, w0, wh, w1, dt)
            tt = tt + dt
        ref[e, 0], ref[e, 1], ref[e, 2] = rx, ry, rth
        t[e] = tt

    # ------------------------------------------------------------------
    # Stage 2: sensing
    # ------------------------------------------------------------------
    @_stage
    def _circles_env(e, te, circ, ppts, pcum, pdir, cwork):
        """Circle centres of environment ``e`` at ``te`` (``obstacles.circle_positions``)."""
        ce = _row(circ, e)
        for m in range(circ.shape[1]):
            if circ[ce, m, CC.HAS_PATH] == 0.0:
                cwork[e, m, 0] = circ[ce, m, CC.CENTRE] + circ[ce, m, CC.VEL] * te
                cwork[e, m, 1] = circ[ce, m, CC.CENTRE + 1] + circ[ce, m, CC.VEL + 1] * te
            else:
                length = circ[ce, m, CC.LEN]
                loop = circ[ce, m, CC.LOOP] != 0.0
                s_raw = (circ[ce, m, CC.SPEED] * te) % circ[ce, m, CC.PERIOD]
                back, s_p = path_arc(s_raw, length, loop)
                cnt = 0
                for i in range(1, pcum.shape[1]):
                    if (pcum[m, i] < s_p) if back else (pcum[m, i] <= s_p):
                        cnt += 1
                seg = int(clip(cnt, 0, int(circ[ce, m, CC.NPTS]) - 2))
                cwork[e, m, 0], cwork[e, m, 1] = path_point(s_p, pcum[m, seg], ppts[m, seg, 0], ppts[m, seg, 1],
                                                            pdir[m, seg, 0], pdir[m, seg, 1])

    @_stage
    def _sweep_order_env(e, work, order, axis):
        """Sort-and-sweep: pick the longer axis (with hysteresis), insertion-sort the persistent order."""
        N = work.shape[1]
        xmin, xmax, ymin, ymax = _INF, -_INF, _INF, -_INF
        for j in range(N):
            cx, cy = work[e, j, W.CX], work[e, j, W.CY]
            xmin, xmax = min(xmin, cx), max(xmax, cx)
            ymin, ymax = min(ymin, cy), max(ymax, cy)
        ex_, ey_ = xmax - xmin, ymax - ymin
        ax = axis[e]
        if ax == 0 and ey_ > 1.5 * ex_:
            ax = 1
        elif ax == 1 and ex_ > 1.5 * ey_:
            ax = 0
        axis[e] = ax
        col = W.CX if ax == 0 else W.CY
        for j in range(N):
            work[e, j, W.KEY] = work[e, j, col]
        for p_ in range(1, N):
            k = order[e, p_]
            key = work[e, k, W.KEY]
            q_ = p_ - 1
            while q_ >= 0 and work[e, order[e, q_], W.KEY] > key:
                order[e, q_ + 1] = order[e, q_]
                q_ -= 1
            order[e, q_ + 1] = k
        for p_ in range(N):
            work[e, order[e, p_], W.RANK] = p_

    @_stage
    def _obstacle_edges_env(e, work, cwork, circ, walls, sc):
        """Nearest circle / wall edge of every robot of ``e`` (``obstacles.nearest_obstacle``, first minimum
        wins) into the work columns ``edge``, ``edge_v``, ``clr_obs``."""
        M = circ.shape[1]
        Wn = walls.shape[0]
        rb = sc[S.BODY_R]
        ce = _row(circ, e)
        for j in range(work.shape[1]):
            px, py = work[e, j, W.CX], work[e, j, W.CY]
            best = _INF
            bvx = 0.0
            bvy = 0.0
            for m in range(M):
                edge, vx, vy = circle_edge(px, py, cwork[e, m, 0], cwork[e, m, 1], circ[ce, m, CC.RAD])
                if edge < best:
                    best, bvx, bvy = edge, vx, vy
            for k in range(Wn):
                edge, vx, vy = wall_edge(px, py, walls[k, 0], walls[k, 1], walls[k, 2], walls[k, 3])
                if edge < best:
                    best, bvx, bvy = edge, vx, vy
            work[e, j, W.EDGE], work[e, j, W.EDGE_V], work[e, j, W.EDGE_V + 1] = best, bvx, bvy
            work[e, j, W.CLR_OBS] = best - rb if M + Wn > 0 else _INF

    @_stage
    def _robot_edges_env(e, sweep, work, order, sc):
        """Nearest other robot of every robot of ``e`` (exact, ties to the lowest index) into ``clr_rob``;
        it replaces ``edge`` when robots count as obstacles and it is nearer."""
        N = work.shape[1]
        rb = sc[S.BODY_R]
        robots_obs = sc[S.ROBOTS_OBS] != 0.0
        for j in range(N):
            px, py = work[e, j, W.CX], work[e, j, W.CY]
            redge = _INF
            rk = -1
            if sweep:
                # scan outward in sort order; stop once the axis gap alone exceeds the best edge
                # (|d_axis| <= centre distance, and the rounding is monotone)
                ki = work[e, j, W.KEY]
                r0 = int(work[e, j, W.RANK])
                for p_ in range(r0 + 1, N):
                    k = order[e, p_]
                    if work[e, k, W.KEY] - ki - rb > redge:
                        break
                    edge = circle_edge(px, py, work[e, k, W.CX], work[e, k, W.CY], rb)[0]
                    if edge < redge or (edge == redge and k < rk):
                        redge, rk = edge, k
                for p_ in range(r0 - 1, -1, -1):
                    k = order[e, p_]
                    if ki - work[e, k, W.KEY] - rb > redge:
                        break
                    edge = circle_edge(px, py, work[e, k, W.CX], work[e, k, W.CY], rb)[0]
                    if edge < redge or (edge == redge and k < rk):
                        redge, rk = edge, k
            else:
                for k in range(N):
                    if k != j:
                        edge = circle_edge(px, py, work[e, k, W.CX], work[e, k, W.CY], rb)[0]
                        if edge < redge:
                            redge, rk = edge, k
            work[e, j, W.CLR_ROB] = redge - rb if N > 1 else _INF
            if N > 1 and robots_obs and redge < work[e, j, W.EDGE]:
                work[e, j, W.EDGE] = redge
                work[e, j, W.EDGE_V] = work[e, rk, W.CX] - px
                work[e, j, W.EDGE_V + 1] = work[e, rk, W.CY] - py

    @_stage
    def _measure_env(e, stepped, q, vel, keys, steps, work, sc):
        """Pass 1 over the robots of ``e``: headings, disc centres, noisy velocities. After a step
        (``stepped``) the heading's cos and sin are the plant's (:func:`.dynamics.rk4_plant_heading`),
        already in ``work``; after a reset they are computed here."""
        N = q.shape[1]
        bo = sc[S.BODY_OFF]
        noise = sc[S.NOISE_ON] != 0.0
        nbase = stream_base(keys[e], np.uint64(steps[e]), _STREAM_NOISE)
        nv = sc[S.NV]
        for j in range(N):
            th = q[e, j, 2]
            if stepped:
                c, s = work[e, j, W.COS], work[e, j, W.SIN]
            else:
                c, s = math.cos(th), math.sin(th)
                work[e, j, W.COS], work[e, j, W.SIN] = c, s
            work[e, j, W.CX], work[e, j, W.CY] = point_behind(q[e, j, 0], q[e, j, 1], c, s, bo)
            work[e, j, W.THETA] = th
            work[e, j, W.THW] = wrap_angle(th)
            work[e, j, W.VM], work[e, j, W.WM] = vel[e, j, 0], vel[e, j, 1]
            if noise:  # drawn by _draw_env
                work[e, j, W.VM] += nv * work[e, j, W.Z + 2]
                work[e, j, W.WM] += nv * work[e, j, W.Z + 3]
        return nbase

    # ------------------------------------------------------------------
    # Stage 3: observation rows, rewards, divergence
    # ------------------------------------------------------------------
    @_stage
    def _outputs_env(e, nbase, re0, re1, re2, q, vel, t, ev, turns, work, P, parent, sc, obs, reward, fr, br, pose,
                     velo, tauo):
        """Geometry (5)-(6), sensed obstacle, sensor noise, observation rows (:data:`layouts.OBS`), reward
        terms and packed outputs of the robots of ``e``. Returns the divergence tests
        ``(collision, finite state, |v| runaway, |omega| runaway, error runaway, finite rows)``."""
        N = q.shape[1]
        w_r, wd_r, wdd_r = (0.0, 0.0, 0.0) if _ABLATE & ABLATE_REFERENCE else _turn_rate(e, t[e], turns, sc)
        v_r = ev[_row(ev, e), EVC.REF_V]
        pe = _row(P, e)
        noise = sc[S.NOISE_ON] != 0.0
        any_coll = False
        finite = True
        run_v = False
        run_w = False
        run_e = False
        rows_ok = True
        if not (_ABLATE & ABLATE_OBSERVATION):
            # the geometry first, in short loops of independent iterations: the latencies of the
            # square roots, divisions and atan2 polynomials of several robots overlap
            for j in range(N):
                pj = parent[j]
                L, psi = leader_separation_bearing(q[e, j, 0], q[e, j, 1], q[e, pj, 0], q[e, pj, 1], q[e, pj, 2],
                                                   work[e, pj, W.COS], work[e, pj, W.SIN], P[pe, pj, PP.D])
                work[e, j, W.SEP], work[e, j, W.BRG] = L, psi
            for j in range(N):
                work[e, j, W.SENSED], work[e, j, W.SENSED + 1] = sensed_reading(
                    work[e, j, W.EDGE], work[e, j, W.EDGE_V], work[e, j, W.EDGE_V + 1], work[e, j, W.THETA],
                    sc[S.RANGE], sc[S.MIN_DIST])
        for j in range(N):
            root = P[pe, j, PP.ROOT] != 0.0
            pj = parent[j]
            L, psi, sep_err, brg_err = 0.0, 0.0, 0.0, 0.0
            s_j, ang = 0.0, 0.0
            if not (_ABLATE & ABLATE_OBSERVATION):
                if not root:  # true separation / bearing, eqs. (5)-(6)
                    L, psi = work[e, j, W.SEP], work[e, j, W.BRG]
                    sep_err = P[pe, j, PP.SEP] - L
                    brg_err = wrap_angle(P[pe, j, PP.BRG] - psi)
                s_j, ang = work[e, j, W.SENSED], work[e, j, W.SENSED + 1]
            clr_obs, clr_rob = work[e, j, W.CLR_OBS], work[e, j, W.CLR_ROB]
            coll = min(clr_obs, clr_rob) <= 0.0
            L_m, psi_m = L, psi
            if noise and not root:  # sensor noise on L and Psi (drawn by _draw_env)
                L_m, psi_m = L + sc[S.NS] * work[e, j, W.Z + 4], psi + sc[S.NB] * work[e, j, W.Z + 5]
            if not (_ABLATE & ABLATE_OBSERVATION):
                # the 24 columns of layouts.OBS, unpacked at constant indices (straight stores)
                (obs[e, j, 0], obs[e, j, 1], obs[e, j, 2], obs[e, j, 3], obs[e, j, 4], obs[e, j, 5], obs[e, j, 6],
                 obs[e, j, 7], obs[e, j, 8], obs[e, j, 9], obs[e, j, 10], obs[e, j, 11], obs[e, j, 12], obs[e, j, 13],
                 obs[e, j, 14], obs[e, j, 15], obs[e, j, 16], obs[e, j, 17], obs[e, j, 18], obs[e, j, 19], obs[e, j, 20],
                 obs[e, j, 21], obs[e, j, 22], obs[e, j, 23]) = observation_row(
                    root, j == 0, L_m, psi_m, P[pe, j, PP.SEP], P[pe, j, PP.BRG], work[e, j, W.VM], work[e, j, W.WM],
                    work[e, j, W.THW], work[e, pj, W.VM], work[e, pj, W.WM], work[e, pj, W.THW], work[e, pj, W.TAU],
                    work[e, pj, W.TAU + 1], s_j, ang, re0, re1, re2, v_r, w_r, 0.0, wd_r, 0.0, wdd_r)
                for k in range(OBS_BASE):
                    if not math.isfinite(obs[e, j, k]):
                        rows_ok = False
            rf, re_, rc = 0.0, 0.0, 0.0
            t0_, t1_ = work[e, j, W.TAU], work[e, j, W.TAU + 1]
            if not (_ABLATE & ABLATE_REWARDS):
                # reward terms
                form = formation_error(j == 0, re0, re1, re2, sep_err, brg_err)
                rf, re_, rc = reward_terms(form, t0_, t1_, coll, sc[S.TAU_MAX_SQ], sc[S.WF], sc[S.WE], sc[S.WC])
                reward[e, j] = rf + re_ + rc
            if not (_ABLATE & ABLATE_INFOS):
                fr[F.SEPARATION_ERROR, e, j], fr[F.BEARING_ERROR, e, j] = sep_err, brg_err
                fr[F.CLEARANCE_OBSTACLES, e, j], fr[F.CLEARANCE_ROBOTS, e, j] = clr_obs, clr_rob
                fr[F.REWARD_FORMATION, e, j], fr[F.REWARD_EFFORT, e, j], fr[F.REWARD_COLLISION, e, j] = rf, re_, rc
                br[B.COLLISION, e, j] = coll
                pose[e, j, 0], pose[e, j, 1], pose[e, j, 2] = q[e, j, 0], q[e, j, 1], q[e, j, 2]
                velo[e, j, 0], velo[e, j, 1] = vel[e, j, 0], vel[e, j, 1]
                tauo[e, j, 0], tauo[e, j, 1] = t0_, t1_
            if not (_ABLATE & ABLATE_REWARDS):
                # divergence tests
                any_coll = any_coll or coll
                finite = finite and (math.isfinite(q[e, j, 0]) and math.isfinite(q[e, j, 1]) and math.isfinite(q[e, j, 2])
                                     and math.isfinite(vel[e, j, 0]) and math.isfinite(vel[e, j, 1]))
                run_v = run_v or abs(vel[e, j, 0]) > sc[S.MAX_V]
                run_w = run_w or abs(vel[e, j, 1]) > sc[S.MAX_W]
                run_e = run_e or error_runaway(j == 0, re0, re1, sep_err, P[pe, j, PP.SCALE])
        return any_coll, finite, run_v, run_w, run_e, rows_ok

    @_stage
    def _sense_env(e, stepped, q, vel, ref, t, steps, keys, order, axis, work, cwork, P, sc, circ, ppts, pcum, pdir,
                   walls):
        """Measurements of environment ``e`` after its state update: headings, disc centres, noisy velocities,
        the leader's error (32), obstacle and robot edges. Returns ``(noise stream base, e_i)``."""
        if _ABLATE & ABLATE_SENSING:
            return stream_base(keys[e], np.uint64(steps[e]), _STREAM_NOISE), 0.0, 0.0, 0.0
        nbase = _measure_env(e, stepped, q, vel, keys, steps, work, sc)
        re0, re1, re2 = reference_error(ref[e, 0], ref[e, 1], ref[e, 2], q[e, 0, 0], q[e, 0, 1], q[e, 0, 2],
                                        work[e, 0, W.COS], work[e, 0, W.SIN], P[_row(P, e), 0, PP.D])
        _circles_env(e, t[e], circ, ppts, pcum, pdir, cwork)
        sweep = q.shape[1] > BRUTE_FORCE_MAX
        if sweep:
            _sweep_order_env(e, work, order, axis)
        _obstacle_edges_env(e, work, cwork, circ, walls, sc)
        _robot_edges_env(e, sweep, work, order, sc)
        return nbase, re0, re1, re2

    @_stage
    def _finish_env(e, active, tests, re0, re1, re2, t, steps, done, div_at, sc, obs, reward, tarr, referr, be, cause):
        """Divergence cause, termination, truncation of environment ``e`` from :func:`_outputs_env`'s ``tests``;
        non-finite observations become 0 (rewards -1e6), as ``np.nan_to_num`` in the reference."""
        if _ABLATE & ABLATE_REWARDS:
            return
        any_coll, finite, run_v, run_w, run_e, rows_ok = tests
        te = t[e]
        if not rows_ok:
            for j in range(obs.shape[1]):
                for k in range(OBS_BASE):
                    if not math.isfinite(obs[e, j, k]):
                        obs[e, j, k] = 0.0
                if not math.isfinite(reward[e, j]):
                    reward[e, j] = -1e6
        code = divergence_code(finite, run_v, run_w, run_e)
        diverged = code != CAUSE_NONE and active
        if diverged and math.isnan(div_at[e]):
            div_at[e] = te
        term = active and (diverged or (sc[S.ON_COLL] != 0.0 and any_coll))
        trunc = active and (not term) and steps[e] >= sc[S.MAX_CYCLES]
        if term or trunc:
            done[e] = True
        tarr[e] = te
        referr[e, 0], referr[e, 1], referr[e, 2] = re0, re1, re2
        be[0, e], be[1, e], be[2, e] = diverged, term, trunc
        cause[e] = code if diverged else CAUSE_NONE

    # ------------------------------------------------------------------
    # One environment, and the batch
    # ------------------------------------------------------------------
    def _kernel_impl(mode, mask, actions, q, vel, ref, t, steps, last_tau, pi_int, inner, keys, done, div_at, sat_steps,
                     order, axis, work, cwork, P, parent, sc, ev, turns, circ, ppts, pcum, pdir, walls,
                     obs, reward, fr, br, pose, velo, tauo, tarr, referr, be, cause):
        """The fused kernel. ``mode == 0``: one control sample of every environment
        (``FormationCore.step``); ``mode == 1``: observation of the ``mask`` environments
        just reset (leader torques 0). Compiled without reference counting (see ``_stage``)."""
        for e in prange(q.shape[0]):
            if mode == 0 or mask[e]:
                _draw_env(e, mode == 0, keys, steps, P, work, sc)
                if mode == 1:
                    active = True
                    for j in range(q.shape[1]):
                        work[e, j, W.TAU] = 0.0
                        work[e, j, W.TAU + 1] = 0.0
                        br[B.SATURATED, e, j] = False
                else:
                    active = not done[e]
                    _plant_env(e, actions, q, vel, steps, last_tau, pi_int, inner, keys, sat_steps, work, br, P, sc)
                    _reference_env(e, ref, t, ev, turns, sc)
                    steps[e] += 1
                nbase, re0, re1, re2 = _sense_env(e, mode == 0, q, vel, ref, t, steps, keys, order, axis, work, cwork,
                                                  P, sc, circ, ppts, pcum, pdir, walls)
                tests = _outputs_env(e, nbase, re0, re1, re2, q, vel, t, ev, turns, work, P, parent, sc, obs, reward,
                                     fr, br, pose, velo, tauo)
                _finish_env(e, active, tests, re0, re1, re2, t, steps, done, div_at, sc, obs, reward, tarr, referr, be,
                            cause)

    _kernel_serial = cached_njit(depends=_DEPENDS, nogil=True, error_model="numpy", boundscheck=False, _nrt=False)(_kernel_impl)
    #: ``step_serial(*args)``: one control sample of every environment, serially, in one compiled call
    #: (a C-level ``partial``, no Python frame: the per-call cost matters at ``E = 1``); ``args`` as
    #: :func:`step_batch`'s.
    step_serial = functools.partial(_kernel_serial, 0, _NO_MASK)
    _kernel_parallel = cached_njit(depends=_DEPENDS, nogil=True, parallel=True, error_model="numpy", _nrt=False,
                                   boundscheck=False)(_renamed(_kernel_impl, "_kernel_impl_parallel"))

    @_jit
    def step_envs(actions, state, params, out):
        """One control sample of every environment, serially; callable from other ``@njit`` code.

        Args:
            actions: ``(E, N, 2)`` float64 actions (clipped to the action space here).
            state: :meth:`FormationCore.kernel_state` (16 arrays, updated in place).
            params: :meth:`FormationCore.kernel_params` (10 arrays).
            out: ``tuple(FormationCore.new_raw())`` (11 arrays, overwritten).
        """
        _kernel_serial(0, _NO_MASK, actions, *state, *params, *out)

    @_jit
    def observe_envs(mask, state, params, out):
        """Observation of the ``mask`` environments after a reset; arguments as :func:`step_envs`."""
        _kernel_serial(1, mask, _NO_ACTIONS, *state, *params, *out)


#: the compiled functions of this module that the kernel calls (rebuilt by :func:`ablated_serial_kernel`)
_KERNEL_FUNCTIONS = ("_normal", "_row", "_draw_env", "_turn_rate", "_torque_inner", "_plant_env", "_reference_env", "_circles_env", "_sweep_order_env",
                     "_obstacle_edges_env", "_robot_edges_env", "_measure_env", "_outputs_env", "_sense_env",
                     "_finish_env", "_kernel_serial")


def ablated_serial_kernel(mask: int):
    """The serial kernel compiled afresh with the stages of ``mask`` (``ABLATE_*`` bits) switched off.

    For profiling only (``benchmarks/throughput.py --profile``): the same source as the real kernel,
    with ``_ABLATE = mask`` frozen into every function it calls, so that the switched-off stages are
    removed at compile time and cost nothing. Its results are *not* the simulation's. Cached on disk
    beside the real kernels, under names of their own (``..._ablated_<mask>``). Called as :data:`step_serial`'s underlying
    kernel: ``kernel(0, mask_array, actions, *state, *params, *out)``.
    """
    import types

    g = dict(globals())
    g["_ABLATE"] = int(mask)
    for name in _KERNEL_FUNCTIONS:
        disp = globals()[name]
        opts = {k: v for k, v in disp.targetoptions.items() if k not in ("cache", "nopython")}
        fn = disp.py_func
        new = types.FunctionType(fn.__code__, g, f"{fn.__name__}_ablated_{mask}", fn.__defaults__, fn.__closure__)
        new.__qualname__ = new.__name__
        g[name] = cached_njit(depends=_DEPENDS, **opts)(new)
    return g["_kernel_serial"]


def step_batch(parallel: bool, *args) -> bool:
    """One control sample of every environment (``prange`` over environments if ``parallel``).
    Returns whether the parallel variant ran: under a threading layer that is not thread-safe,
    a thread that finds another one inside a parallel kernel runs the serial variant
    (:func:`.backends.run_variant`; same results bit for bit).

    The parallel loop is scheduled in chunks of about 1/8 of a thread's share,
    handed out dynamically, so that a core slowed by another process does not
    hold the whole step back.
    """
    if parallel:
        E = args[0].shape[0]
        chunk = max(16, E // (8 * numba.get_num_threads()))
        with numba.parallel_chunksize(chunk):
            return run_variant(True, _kernel_parallel, _kernel_serial, 0, _NO_MASK, *args)
    _kernel_serial(0, _NO_MASK, *args)
    return False


def observe_batch(mask, *args) -> None:
    """Observe the environments selected by ``mask`` after a reset (leader torques 0)."""
    _kernel_serial(1, mask, _NO_ACTIONS, *args)
