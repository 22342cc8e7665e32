"""Compiled (numba) backend of the reference policies' control sample.

:class:`~rise_formation_env.controllers.policies.FormationPolicy` computes one
control sample from the pure numpy laws of :mod:`.laws` (the readable
reference, ``backend="numpy"``). This module computes the same sample -- steps
1-7 of the policies' module docstring, for ``nn_rise``, ``nn`` and
``computed_torque`` -- as one scalar loop per environment and robot
(:func:`step_batch`, compiled with ``cache=True`` into the per-user cache folder
of :mod:`rise_formation_env._numba_cache`, never inside the package); it is the policies' default
backend when numba imports (``backend="numba"``; ``$RISE_FORMATION_BACKEND``
overrides the default as for the env core).

The expressions are the laws', term for term and in the same order (no
``fastmath``; ``error_model="numpy"``: a division by zero gives ``inf``/``nan``
as in numpy, ``nan`` propagates through min/max/clip as in numpy).
``tests/test_controller_kernels.py`` checks that both backends agree (actions
and float64 states to ``rtol = 1e-9`` over thousands of samples, noise on,
obstacle avoidance engaged), not bit for bit. The differences are
rounding-level and deliberate: libm's ``sin``/``cos`` may differ from numpy's
SIMD ones in the last bit; ``wrap_angle`` of an angle already in
``[-pi, pi]`` is the identity (the reference goes through
``atan2(sin, cos)``, which returns it to within an ulp); the sigmoid
``0.5 (1 + tanh(x/2))`` is evaluated as ``1 / (1 + exp(-x))`` (libm's tanh
costs ~3 exps).

Within this backend the result for one environment is **bit-identical whatever
the batch size** (and between ``act`` and ``act_batch``): every (environment,
robot) pair is computed by the same scalar code from its own state, with no
reduction across environments; large batches may run the same code under
``prange`` (chosen by measurement, as the env core does).

The state lives in two packed buffers per policy (float64 ``(E, K, n_state)``,
bool ``(E, K + 1)``) so that a control sample is one call with six array
arguments (numba's dispatch costs ~0.15 us per argument); the policy's state
attributes (``W``, ``V``, ``rise_int``, ``ec0``, ``theta_jr``, ``vc_prev``,
``av_*``, ``s_prev``, ``fresh``, ``last_alpha``/``last_beta1`` ...) are
*views* into them (:meth:`PolicyKernel.allocate`), so ``reset_batch`` and every
reader of those attributes work unchanged; a copied or unpickled policy
re-derives its views from its own buffers (:meth:`PolicyKernel.bind`, called by
``FormationPolicy.__setstate__``), so that a copy continues bit for bit. :meth:`PolicyKernel.act` (the
ParallelEnv path) hands the tuple of per-robot observation vectors straight to
the kernel, which gathers them (no stacking in Python). Gains and switches are
packed when the state is allocated (:func:`pack_params`; their layout is
private to this module): change gains through ``make(..., **params)``, not by
editing ``policy.params`` afterwards.

Coverage: every controller, variant and switch of :mod:`.policies` --
avoidance ``None``/``"paper"``/``"shifted_setpoint"``/``"stabilised"``
(with ``shift_max``, ``side_hysteresis``, both ``safety`` modes,
``no_reverse``), ``alpha_mode``, ``alpha_weight_term``, ``beta1_max``,
``boundary_layer``, ``anti_windup``, sigma-/e-modification, ``N_h``,
``vddot_divide_by_dt2``, ``leader_vddot``, the leader laws, torque and
velocity action modes. :func:`unsupported` names a configuration this backend
does not cover (a controller or avoidance mode it does not know, or any
parameter not in its list -- a switch added to the policies later is never
ignored silently); the policies then run on numpy (``policy.backend ==
"numpy"``, the reason in ``policy.backend_reason``), and ``backend="numba"``
asked for explicitly raises.
"""

from __future__ import annotations

import math
import operator
import time
from typing import Any

import numpy as np

from rise_formation_env.core import _VariantTuner  # the env core's serial/prange chooser

try:
    from numba import prange
    from numba.core.errors import TypingError as _TypingError

    from rise_formation_env._numba_cache import cached_njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    class _TypingError(Exception):
        pass

_NDARRAY = np.ndarray
_F64 = np.dtype(np.float64)

__all__ = [
    "HAVE_NUMBA",
    "BACKENDS",
    "PARALLEL_MIN_ROBOTS",
    "default_backend",
    "unsupported",
    "pack_params",
    "step_batch",
    "PolicyKernel",
]

from rise_formation_env.backends import BACKENDS, default_backend  # noqa: E402  (one selection for env and policies)

#: batches with at least this many (environment, robot) pairs run under ``prange``.
PARALLEL_MIN_ROBOTS = 256

N_IN = 16  # = policies.N_IN_FOLLOWER (the padded NN input size)

# ---------------------------------------------------------------------------
# Packed layouts (private)
# ---------------------------------------------------------------------------

# observation fields read by the kernel, in this order (offsets in I[I_OBS + j])
OBS_FIELDS = (
    "separation", "bearing", "separation_d", "bearing_d", "v", "omega", "theta", "leader_v", "leader_omega",
    "leader_theta", "leader_tau", "obstacle_distance", "obstacle_angle", "ref_error", "ref_velocity",
    "ref_acceleration", "ref_jerk",
)
F_L, F_PSI, F_LD, F_PSID, F_V, F_W, F_TH, F_VI, F_WI, F_THI, F_TAUI, F_S, F_THS, F_REFE, F_REFV, F_REFA, F_REFJ = \
    range(len(OBS_FIELDS))
OBS_WIDTH = (1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 2, 1, 1, 3, 2, 2, 2)

# integer switches
(I_POLICY, I_AVOID, I_VELMODE, I_ALPHA_PRINTED, I_WTERM_WDOT, I_HAS_B1MAX, I_HAS_PHI, I_ANTIWINDUP, I_LEAK,
 I_DIV_DT2, I_LEADER_ANALYTIC, I_HAS_SHIFTMAX, I_SAFETY_PROJ, I_NO_REVERSE, I_NH, I_K) = range(16)
# state offsets (along the last axis of S)
(I_SW, I_SV, I_SRISE, I_SEC0, I_STHJR, I_SVC1, I_SVC2, I_SAVINT, I_SAVSIDE, I_SSPREV, I_STHSPREV, I_SSHIFT,
 I_SLEVEL, I_SEXTRA, I_SBLOCK, I_SPPREV, I_SPDOT, I_SALPHA, I_SBETA1, I_NS) = range(16, 36)
I_OBS = 36
N_I = I_OBS + len(OBS_FIELDS)

POLICY_NN_RISE, POLICY_NN, POLICY_CT = 0, 1, 2
AVOID_NONE, AVOID_PAPER, AVOID_SHIFTED, AVOID_STABILISED = 0, 1, 2, 3
_AVOID_CODE = {None: AVOID_NONE, "paper": AVOID_PAPER, "shifted_setpoint": AVOID_SHIFTED,
               "stabilised": AVOID_STABILISED}
_POLICY_CODE = {"nn_rise": POLICY_NN_RISE, "nn": POLICY_NN, "computed_torque": POLICY_CT}

# state blocks: (attribute, width per robot, shape per robot); W and V are reshaped
_STATE = (
    ("W", None), ("V", None), ("rise_int", 2), ("ec0", 2), ("theta_jr", 1), ("vc_prev", 2), ("vc_prev2", 2),
    ("av_int", 2), ("av_side", 1), ("s_prev", 1), ("ths_prev", 1), ("av_shift", 1), ("av_level", 1),
    ("av_extra", 1), ("av_block", 1), ("av_p_prev", 2), ("av_pdot", 2), ("last_alpha", 1),
    ("last_beta1", 1),
)

# float parameters
_P_NAMES = (
    "dt", "d", "R", "r", "hi0", "hi1", "body_radius", "body_ahead",
    "k1", "k2", "k3", "leader_k1", "leader_k2", "leader_k3",
    "K_L", "K_psi", "beta_o", "kappa", "G", "s_d", "side_hysteresis", "obstacle_jump_distance",
    "obstacle_jump_angle", "shift_max",
    "look_ahead", "s_full", "shift_lateral_max", "shift_block_rate", "shift_lateral_cap", "error_max_along",
    "error_max_across", "shift_tau_attack", "shift_tau_release", "shift_rate_max", "rate_tau", "side_tie",
    "side_flip_margin", "speed_k", "speed_margin", "shift_rate_speed",
    "F", "sigma_mod", "kappa_e", "beta2", "K_beta", "K_W", "K_e", "K_We", "K_ec", "alpha0", "beta1_max",
    "boundary_layer", "K_ct",
)
(P_DT, P_D, P_R, P_RW, P_HI0, P_HI1, P_BODY_RADIUS, P_BODY_AHEAD,
 P_K1, P_K2, P_K3, P_LK1, P_LK2, P_LK3,
 P_KL, P_KPSI, P_BETA_O, P_KAPPA, P_G, P_SD, P_HYST, P_JUMP_D, P_JUMP_A, P_SHIFTMAX,
 P_LOOK, P_SFULL, P_SHLAT, P_SHBLOCK, P_SHCAP, P_EMAXA, P_EMAXX, P_TAU_ATT, P_TAU_REL, P_SHRATE, P_RATE_TAU,
 P_TIE, P_FLIP, P_SPEED_K, P_SPEED_MARGIN, P_SHRSPD,
 P_F, P_SIGMA_MOD, P_KAPPA_E, P_BETA2, P_KBETA, P_KW, P_KE, P_KWE, P_KEC, P_ALPHA0, P_B1MAX, P_PHI,
 P_KCT) = range(len(_P_NAMES))
#: every policy parameter the kernel implements (the others make :func:`unsupported` say so)
_KNOWN_PARAMS = frozenset(_P_NAMES) | {
    "alpha_mode", "alpha_weight_term", "anti_windup", "vddot_divide_by_dt2", "leader_vddot", "avoidance", "safety",
    "N_h", "seed", "k_s", "leader_k_s", "no_reverse",
}
P_ROBOT = len(_P_NAMES)  # then per robot: root, k_s, m, m22, a, mu1..mu4
R_ROOT, R_KS, R_M, R_M22, R_A, R_MU = 0, 1, 2, 3, 4, 5
N_R = 9


def unsupported(policy: Any) -> str | None:
    """Why ``policy``'s configuration cannot run on this backend (``None``: it can)."""
    if not HAVE_NUMBA:
        return "numba is not installed"
    if policy.name not in _POLICY_CODE:
        return f"controller {policy.name!r} has no kernel"
    if policy.avoidance not in _AVOID_CODE:
        return f"avoidance={policy.avoidance!r} has no kernel"
    if getattr(policy, "knn", False):  # issue 11 (avoid): the k_nearest avoidance runs on numpy
        return "the k_nearest avoidance (knn_avoidance with obstacles.sensing k_nearest) has no kernel yet"
    unknown = sorted(set(policy.params) - _KNOWN_PARAMS - {"knn_avoidance", "cbf_sweeps", "knn_compensate", "cbf_robots",
                                                                           "lead_tau", "cbf_omega_max"})
    if unknown:  # a switch added to the policies after this kernel: never ignore it silently
        return f"parameter(s) {unknown} have no kernel"
    return None


def pack_params(policy: Any) -> tuple[np.ndarray, np.ndarray]:
    """Float parameters ``P`` and integer switches/offsets ``I`` of ``policy``'s kernel."""
    p = policy.params
    K = policy.K
    P = np.zeros(P_ROBOT + N_R * K)
    vals = {
        "dt": policy.dt, "d": policy.d, "R": policy.R, "r": policy.r,
        "hi0": policy.action_high[0], "hi1": policy.action_high[1],
        "body_radius": getattr(policy, "body_radius", 0.0), "body_ahead": getattr(policy, "body_ahead", 1.0),
    }
    for j, n in enumerate(_P_NAMES):
        v = vals[n] if n in vals else p.get(n, 0.0)
        P[j] = 0.0 if v is None else float(v)
    for k in range(K):
        o = P_ROBOT + N_R * k
        P[o + R_ROOT] = 1.0 if policy.is_root[k] else 0.0
        P[o + R_KS] = float(policy.k_s[k]) if policy.k_s is not None else 0.0
        plant = getattr(policy, "plant", None)
        if plant is not None:
            P[o + R_M] = plant.m[k]
            P[o + R_M22] = plant.m22[k]
            P[o + R_A] = plant.a[k]
            P[o + R_MU:o + R_MU + 4] = plant.mu[k]
    I = np.zeros(N_I, dtype=np.int64)
    I[I_POLICY] = _POLICY_CODE[policy.name]
    I[I_AVOID] = _AVOID_CODE[policy.avoidance]
    I[I_VELMODE] = bool(policy.velocity_mode)
    I[I_ALPHA_PRINTED] = p.get("alpha_mode", "printed") == "printed"
    I[I_WTERM_WDOT] = p.get("alpha_weight_term", "W_dot") == "W_dot"
    I[I_HAS_B1MAX] = p.get("beta1_max") is not None
    I[I_HAS_PHI] = p.get("boundary_layer") is not None
    I[I_ANTIWINDUP] = bool(p.get("anti_windup", False))
    I[I_LEAK] = (p.get("sigma_mod", 0.0) != 0) or (p.get("kappa_e", 0.0) != 0)
    I[I_DIV_DT2] = bool(p["vddot_divide_by_dt2"])
    I[I_LEADER_ANALYTIC] = p["leader_vddot"] == "analytic"
    I[I_HAS_SHIFTMAX] = p.get("shift_max") is not None
    I[I_SAFETY_PROJ] = p.get("safety", "projection") == "projection"
    I[I_NO_REVERSE] = bool(p.get("no_reverse", False))
    I[I_NH] = policy.N_h
    I[I_K] = K
    off = 0
    for j, (name, width) in enumerate(_STATE):
        I[I_SW + j] = off
        if name == "W":
            width = 2 * policy.N_h
        elif name == "V":
            width = N_IN * policy.N_h
        off += width
    I[I_NS] = off
    for j, (name, width) in enumerate(zip(OBS_FIELDS, OBS_WIDTH)):
        sl = policy.layout[name]
        if sl.stop - sl.start != width:
            raise ValueError(f"observation_layout[{name!r}]: {width} entries expected, got {sl.stop - sl.start}")
        I[I_OBS + j] = sl.start
    return P, I


# ---------------------------------------------------------------------------
# The kernel
# ---------------------------------------------------------------------------

if HAVE_NUMBA:
    _jit = cached_njit(error_model="numpy")
else:  # pragma: no cover
    def _jit(f):
        return f


@_jit
def _wrap(a):
    if -math.pi <= a <= math.pi:
        return a
    return math.atan2(math.sin(a), math.cos(a))


@_jit
def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    if x == 0.0:
        return 0.0
    return x  # nan


@_jit
def _minimum(a, b):  # np.minimum (nan propagates)
    if a != a or b != b:
        return a + b
    return a if a < b else b


@_jit
def _maximum(a, b):  # np.maximum (nan propagates)
    if a != a or b != b:
        return a + b
    return a if a > b else b


@_jit
def _clip(x, lo, hi):  # np.clip = minimum(maximum(x, lo), hi)
    return _minimum(_maximum(x, lo), hi)


@_jit
def _sigmoid(x):
    """laws.sigmoid ``0.5 (1 + tanh(x/2))`` as ``1 / (1 + exp(-x))`` (libm's tanh is ~3x an exp;
    the two differ by rounding only; 0 for x -> -inf, 1 for x -> inf, nan for nan)."""
    return 1.0 / (1.0 + math.exp(-x))


@_jit
def _smoothstep(x):
    x = _clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@_jit
def _sample(obs, S, B, P, I, e, k, fresh, x, sig, Wd):
    """One control sample of robot ``k`` in environment ``e``; returns the un-clipped ``(u0, u1)``."""
    o = I[I_OBS:]
    ob = obs[e, k]
    L = ob[o[F_L]]
    psi = ob[o[F_PSI]]
    L_d = ob[o[F_LD]]
    psi_d = ob[o[F_PSID]]
    v = ob[o[F_V]]
    w = ob[o[F_W]]
    th = ob[o[F_TH]]
    v_i = ob[o[F_VI]]
    w_i = ob[o[F_WI]]
    th_i = ob[o[F_THI]]
    s = ob[o[F_S]]
    ths = ob[o[F_THS]]
    st = S[e, k]
    pr = P_ROBOT + N_R * k
    root = P[pr + R_ROOT] != 0.0
    dt = P[P_DT]
    d = P[P_D]
    k1 = P[P_K1]
    k2 = P[P_K2]
    k3 = P[P_K3]
    avoid = I[I_AVOID]

    # ---- follower kinematics (7)-(10); theta_jr(0) = theta_i(0)
    if fresh:
        st[I[I_STHJR]] = th_i
    th_jr = st[I[I_STHJR]]
    th_ij = _wrap(th_i - th)
    th_ijr = _wrap(th_i - th_jr)
    cij = math.cos(th_ij)
    sij = math.sin(th_ij)
    c = math.cos(psi_d + th_ij)
    sn = math.sin(psi_d + th_ij)
    cl = math.cos(psi + th_ij)
    sl = math.sin(psi + th_ij)
    e1 = L_d * c - L * cl
    e2 = L_d * sn - L * sl
    e3 = _wrap(th_jr - th)
    sin_ijr = math.sin(_wrap(th_ijr))
    vc0 = v_i * cij + k1 * e1 - w_i * L_d * sn
    vc1 = (w_i * L_d * c + v_i * sin_ijr + k2 * e2 + k3 * e3) / d
    # set point / error used for v_c_dot, (8) and the NN (shifted while avoiding)
    Ls = L_d
    psis = psi_d
    es1 = e1
    es2 = e2
    es3 = e3
    cs = c
    ss = sn
    if avoid == AVOID_PAPER or avoid == AVOID_SHIFTED:
        s_d = P[P_SD]
        active = (s < s_d) and not root
        jumped = (abs(s - st[I[I_SSPREV]]) > P[P_JUMP_D]) or (abs(_wrap(ths - st[I[I_STHSPREV]])) > P[P_JUMP_A])
        start = active and ((not B[e, k]) or fresh or jumped)
        prev_side = 0.0 if start else st[I[I_SAVSIDE]]
        # avoidance_side
        raw = _sign(ths * psi_d)
        hyst = P[P_HYST]
        if hyst <= 0.0:
            side = raw
        else:
            if raw != 0.0:
                fside = raw
            else:
                sp = _sign(psi_d)
                fside = sp if sp != 0.0 else 1.0
            if abs(ths) <= hyst and prev_side != 0.0:
                side = prev_side
            else:
                side = fside
        if not active:
            side = 0.0
        # shifted_setpoint (37)
        if s < s_d:
            g = 1.0 / s - 1.0 / s_d
        else:
            g = 0.0
        g2 = 0.5 * g * g
        if I[I_HAS_SHIFTMAX] != 0:
            g2 = _minimum(g2, P[P_SHIFTMAX])
        xi = _sign(psi_d) * side
        Ls = L_d - P[P_KL] * g2 * side
        psis = psi_d + P[P_KPSI] * g2 * xi
        cs = math.cos(psis + th_ij)
        ss = math.sin(psis + th_ij)
        es1 = Ls * cs - L * cl
        es2 = Ls * ss - L * sl
        es3 = e3
        if avoid == AVOID_PAPER:
            s_dot = 0.0 if start else (s - st[I[I_SSPREV]]) / dt
            # setpoint_rate (41)
            h = 1.0 / s - 1.0 / s_d
            live = s < s_d
            if I[I_HAS_SHIFTMAX] != 0:
                live = live and (0.5 * h * h < P[P_SHIFTMAX])
            gr = h * s_dot / (s * s) if live else 0.0
            dL = side * P[P_KL] * gr
            dP = -xi * P[P_KPSI] * gr
            # setpoint_motion (44), avoidance_drift (45)
            J0 = dL * cs - dP * Ls * ss
            J1 = dL * ss + dP * Ls * cs
            H0 = v_i * cij - w_i * Ls * ss + es2 * w
            H1 = v_i * sij + w_i * Ls * cs - es1 * w
            ai = I[I_SAVINT]
            I0 = 0.0 if start else st[ai]
            I1 = 0.0 if start else st[ai + 1]
            Gk = P[P_G] + P[P_KAPPA]
            u0 = H0 + J0 + Gk * es1 + I0
            u1 = H1 + J1 + Gk * es2 + I1
            GK = P[P_G] * P[P_KAPPA]
            I0 = I0 + dt * (GK * es1 + P[P_BETA_O] * _sign(es1))
            I1 = I1 + dt * (GK * es2 + P[P_BETA_O] * _sign(es2))
            if active:
                st[ai] = I0
                st[ai + 1] = I1
                vc0 = u0
                vc1 = u1 / d
            else:
                st[ai] = 0.0
                st[ai + 1] = 0.0
        else:  # (10) about the shifted set point
            vc0 = v_i * cij + k1 * es1 - w_i * Ls * ss
            vc1 = (w_i * Ls * cs + v_i * sin_ijr + k2 * es2 + k3 * es3) / d
        B[e, k] = active
        st[I[I_SAVSIDE]] = side
        st[I[I_SSPREV]] = s
        st[I[I_STHSPREV]] = ths
    elif avoid == AVOID_STABILISED:  # FormationPolicy._avoid_stabilised
        follower = not root
        i_pp = I[I_SPPREV]
        i_pd = I[I_SPDOT]
        av_side = st[I[I_SAVSIDE]]
        jumped = fresh or (abs(s - st[I[I_SSPREV]]) > P[P_JUMP_D]) or (
            abs(_wrap(ths - st[I[I_STHSPREV]])) > P[P_JUMP_A])
        # 1. edge point (leader-aligned axes) and its formation-relative velocity
        phi = _wrap(ths - th_ij)
        px = s * math.cos(phi)
        py = s * math.sin(phi)
        ahead = P[P_BODY_AHEAD]
        ch = math.cos(-th_ij)
        sh = math.sin(-th_ij)
        u0 = v * ch - ahead * w * sh
        u1 = v * sh + ahead * w * ch
        if jumped:  # a new nearest object: first taken to move with the formation
            pd0 = 0.0
            pd1 = 0.0
        else:
            raw0 = (px - st[i_pp]) / dt + (-w_i * py) + u0 - v_i
            raw1 = (py - st[i_pp + 1]) / dt + w_i * px + u1 - 0.0 * v_i
            a_lp = 1.0 - math.exp(-dt / P[P_RATE_TAU])
            pd0 = st[i_pd] + a_lp * (raw0 - st[i_pd])
            pd1 = st[i_pd + 1] + a_lp * (raw1 - st[i_pd + 1])
        # 2. threat level from the look-ahead distance
        vv = pd0 * pd0 + pd1 * pd1
        tau_s = _clip(-(px * pd0 + py * pd1) / (vv if vv > 0.0 else 1.0), 0.0, P[P_LOOK])
        qx = px + pd0 * tau_s
        qy = py + pd1 * tau_s
        s_p = math.sqrt(qx * qx + qy * qy)
        s_d = P[P_SD]
        lam = _smoothstep((s_d - s_p) / (s_d - P[P_SFULL])) if follower else 0.0
        engaged = lam > 0.0
        start = engaged and ((not B[e, k]) or jumped)
        # 3. side
        if start or av_side == 0.0:
            if abs(py) < P[P_TIE]:
                sp = _sign(psi_d)
                side = sp if sp != 0.0 else 1.0
            else:
                side = -_sign(py)
        else:
            side = -av_side if av_side * py > P[P_FLIP] else av_side
        if not engaged:
            side = 0.0
        # 4. latched level, lateral shift
        coming = (px > 0.0) and (pd0 < 0.0)
        if start or not coming:
            level = lam
        else:
            level = _maximum(st[I[I_SLEVEL]], lam)
        if not engaged:
            level = 0.0
        same = engaged and (not start) and (side == av_side)
        extra = st[I[I_SEXTRA]] + dt * P[P_SHBLOCK] * st[I[I_SBLOCK]] if same else 0.0
        extra = _minimum(extra, P[P_SHCAP] - P[P_SHLAT])
        target = side * (P[P_SHLAT] * level + extra)
        dl = st[I[I_SSHIFT]]
        grow = ((_sign(target) == _sign(dl)) and (abs(target) > abs(dl))) or (dl == 0.0)
        tau_l = P[P_TAU_ATT] if grow else P[P_TAU_REL]
        stp = (1.0 - math.exp(-dt / tau_l)) * (target - dl)
        rdt = _minimum(P[P_SHRATE], P[P_SHRSPD] * abs(v_i)) * dt  # |delta_dot| <= min(max, ratio |v_i|)
        stp = _clip(stp, -rdt, rdt)
        delta = dl + stp if follower else 0.0
        # 5. law (10) about the laterally shifted set point, saturated position error
        Px = L_d * math.cos(psi_d)
        Py = L_d * math.sin(psi_d) + delta
        Ls = math.sqrt(Px * Px + Py * Py)
        psis = math.atan2(Py, Px)
        cs = math.cos(psis + th_ij)
        ss = math.sin(psis + th_ij)
        es1 = _clip(Ls * cs - L * cl, -P[P_EMAXA], P[P_EMAXA])
        es2 = _clip(Ls * ss - L * sl, -P[P_EMAXX], P[P_EMAXX])
        es3 = e3
        vc0 = v_i * cij + k1 * es1 - w_i * Ls * ss
        vc1 = (w_i * Ls * cs + v_i * sin_ijr + k2 * es2 + k3 * es3) / d
        if I[I_NO_REVERSE] != 0:
            vc0 = _maximum(vc0, 0.0)
        # 6. safety term
        if follower:
            s_stop = P[P_BODY_RADIUS] + P[P_SPEED_MARGIN]
            kv = P[P_SPEED_K]
            if I[I_SAFETY_PROJ] != 0:
                nx = math.cos(ths)
                ny = math.sin(ths)
                lp = _maximum(vc0 * nx + ahead * vc1 * ny - kv * (s - s_stop), 0.0)
                vs0 = vc0 - lp * nx
                vs1 = vc1 - lp * ny / ahead
            else:
                cth = math.cos(ths)
                gap = kv * _maximum(s - s_stop, 0.0)
                bound = gap / cth if cth > 1e-9 else np.inf
                vs0 = _minimum(vc0, bound)
                vs1 = vc1
        else:
            vs0 = vc0
            vs1 = vc1
        cut = vc0 - vs0
        block = cut / _maximum(abs(vc0), 1e-6) if cut > 0.0 else 0.0
        vc0 = vs0
        vc1 = vs1
        st[I[I_SBLOCK]] = _clip(block, 0.0, 1.0) if engaged else 0.0
        st[I[I_SEXTRA]] = extra
        B[e, k] = engaged
        st[I[I_SAVSIDE]] = side
        st[I[I_SLEVEL]] = level
        st[I[I_SSHIFT]] = delta
        st[i_pp] = px
        st[i_pp + 1] = py
        st[i_pd] = pd0
        st[i_pd + 1] = pd1
        st[I[I_SSPREV]] = s
        st[I[I_STHSPREV]] = ths

    # ---- v_c_dot (analytic, v_i_dot = 0), (8)
    dth_jr = (w_i * Ls * cs + v_i * sin_ijr + k2 * es2) / d
    de1 = -v + v_i * cij + w * es2 - w_i * Ls * ss
    de2 = -w * es1 + v_i * sij - d * w + w_i * Ls * cs
    de3 = dth_jr - w
    dth_ij = w_i - w
    dth_ijr = w_i - (de3 + w)
    vcd0 = -(v_i * sij + w_i * Ls * cs) * dth_ij + k1 * de1
    vcd1 = (-w_i * Ls * ss * dth_ij + v_i * math.cos(th_ijr) * dth_ijr + k2 * de2 + k3 * de3) / d
    en0 = es1
    en1 = es2
    en2 = es3
    # ---- leader (32)-(33)
    if root:
        lk1 = P[P_LK1]
        lk2 = P[P_LK2]
        lk3 = P[P_LK3]
        oe = o[F_REFE]
        le1 = ob[oe]
        le2 = ob[oe + 1]
        le3 = ob[oe + 2]
        vr = ob[o[F_REFV]]
        wr = ob[o[F_REFV] + 1]
        ar = ob[o[F_REFA]]
        awr = ob[o[F_REFA] + 1]
        c3 = math.cos(le3)
        s3 = math.sin(le3)
        vc0 = vr * c3 + lk1 * le1
        vc1 = wr + lk2 * vr * le2 + lk3 * lk2 * s3
        lde1 = -v + vr * c3 + w * le2
        lde2 = -w * le1 + vr * s3
        lde3 = wr - w
        vcd0 = ar * c3 - vr * s3 * lde3 + lk1 * lde1
        vcd1 = awr + lk2 * (ar * le2 + vr * lde2) + lk3 * lk2 * c3 * lde3
        en0 = le1
        en1 = le2
        en2 = le3
    # ---- (18)
    i1 = I[I_SVC1]
    i2 = I[I_SVC2]
    if fresh:
        p10 = vc0
        p11 = vc1
        p20 = vc0
        p21 = vc1
    else:
        p10 = st[i1]
        p11 = st[i1 + 1]
        p20 = st[i2]
        p21 = st[i2 + 1]
    vcdd0 = vc0 - 2.0 * p10 + p20
    vcdd1 = vc1 - 2.0 * p11 + p21
    if I[I_DIV_DT2] != 0:
        vcdd0 = vcdd0 / (dt * dt)
        vcdd1 = vcdd1 / (dt * dt)
    if root and I[I_LEADER_ANALYTIC] != 0:
        jr = ob[o[F_REFJ]]
        jwr = ob[o[F_REFJ] + 1]
        dde1 = ar * c3 - vr * s3 * lde3 + w * lde2
        dde2 = -w * lde1 + ar * s3 + vr * c3 * lde3
        dde3 = awr
        vcdd0 = jr * c3 - 2.0 * ar * s3 * lde3 - vr * (c3 * lde3 * lde3 + s3 * dde3) + lk1 * dde1
        vcdd1 = jwr + lk2 * (jr * le2 + 2.0 * ar * lde2 + vr * dde2) + lk3 * lk2 * (c3 * dde3 - s3 * lde3 * lde3)
    st[i2] = p10
    st[i2 + 1] = p11
    st[i1] = vc0
    st[i1 + 1] = vc1
    if root:
        st[I[I_STHJR]] = th
    else:
        st[I[I_STHJR]] = _wrap(th_jr + dt * dth_jr)

    # ---- velocity tracking error (11)/(34)
    ec_0 = vc0 - v
    ec_1 = vc1 - w
    i0 = I[I_SEC0]
    if fresh:
        st[i0] = ec_0
        st[i0 + 1] = ec_1
    if I[I_VELMODE] != 0:
        return vc0, vc1

    policy = I[I_POLICY]
    R = P[P_R]
    hr = 0.5 * P[P_RW]
    if policy == POLICY_CT:
        m = P[pr + R_M]
        m22 = P[pr + R_M22]
        cc = m * P[pr + R_A] * w
        mu = pr + R_MU
        fr0 = P[mu] * _sign(v) + P[mu + 1] * v
        fr1 = P[mu + 2] * _sign(w) + P[mu + 3] * w
        Kct = P[P_KCT]
        a0 = vcd0 + Kct * ec_0
        a1 = vcd1 + Kct * ec_1
        t1 = m * a0 + 0.0 * a1
        t2 = 0.0 * a0 + m22 * a1
        t1 = t1 + 0.0 * vc0 + (-cc) * vc1
        t2 = t2 + cc * vc0 + 0.0 * vc1
        tb0 = t1 + fr0
        tb1 = t2 + fr1
        nb = tb1 / R
        return hr * (tb0 + nb), hr * (tb0 - nb)

    # ---- NN (19): x = [1, v_c, v_c_dot, v_c_ddot, th, v_bar_i, tau_i, th_i, e]
    Nh = I[I_NH]
    iv = I[I_SV]
    iw = I[I_SW]
    x[0] = 1.0
    x[1] = vc0
    x[2] = vc1
    x[3] = vcd0
    x[4] = vcd1
    x[5] = vcdd0
    x[6] = vcdd1
    x[7] = th
    if root:
        x[8] = v
        x[9] = w
        for a in range(10, N_IN):
            x[a] = 0.0
    else:
        x[8] = v_i
        x[9] = w_i
        x[10] = ob[o[F_TAUI]]
        x[11] = ob[o[F_TAUI] + 1]
        x[12] = th_i
        x[13] = en0
        x[14] = en1
        x[15] = en2
    f0 = 0.0
    f1 = 0.0
    # sigma = sigmoid(V^T x), the sum over the inputs in order (as laws.nn_hidden), Nh chains at once
    x0 = x[0]
    for h in range(Nh):
        sig[h] = st[iv + h] * x0
    for a in range(1, N_IN):
        xa = x[a]
        va = iv + a * Nh
        for h in range(Nh):
            sig[h] = sig[h] + st[va + h] * xa
    for h in range(Nh):
        sig[h] = _sigmoid(sig[h])
    f0 = st[iw] * sig[0]
    f1 = st[iw + 1] * sig[0]
    for h in range(1, Nh):
        f0 = f0 + st[iw + 2 * h] * sig[h]
        f1 = f1 + st[iw + 2 * h + 1] * sig[h]
    # ---- tuning law (31), leakage opt-in
    F = P[P_F]
    leak_on = I[I_LEAK] != 0
    ec_norm = math.sqrt(ec_0 * ec_0 + ec_1 * ec_1)
    if leak_on:
        leak = P[P_SIGMA_MOD] + P[P_KAPPA_E] * ec_norm
        Fl = F * leak
    for h in range(Nh):
        Fs = F * sig[h]
        r0 = Fs * ec_0
        r1 = Fs * ec_1
        if leak_on:
            r0 = r0 - Fl * st[iw + 2 * h]
            r1 = r1 - Fl * st[iw + 2 * h + 1]
        Wd[2 * h] = r0
        Wd[2 * h + 1] = r1
    ks1 = P[pr + R_KS] + 1.0
    hi0 = P[P_HI0]
    hi1 = P[P_HI1]
    if policy == POLICY_NN:
        tb0 = f0 + ks1 * ec_0
        tb1 = f1 + ks1 * ec_1
        nb = tb1 / R
        tau0 = hr * (tb0 + nb)
        tau1 = hr * (tb0 - nb)
        hold = I[I_ANTIWINDUP] != 0 and (abs(tau0) > hi0 or abs(tau1) > hi1)
        if not hold:
            for j in range(2 * Nh):
                st[iw + j] = st[iw + j] + dt * Wd[j]
        return tau0, tau1

    # ---- NN/RISE (20)-(21), (30), Section IV alpha
    accw = st[iw] * st[iw]
    for j in range(1, 2 * Nh):
        accw = accw + st[iw + j] * st[iw + j]
    W_norm = math.sqrt(accw)
    e_norm = math.sqrt(en0 * en0 + en1 * en1 + en2 * en2)
    if I[I_WTERM_WDOT] != 0:
        accd = Wd[0] * Wd[0]
        for j in range(1, 2 * Nh):
            accd = accd + Wd[j] * Wd[j]
        W_term = math.sqrt(accd)
    else:
        W_term = W_norm
    KW = P[P_KW]
    Ke = P[P_KE]
    KWe = P[P_KWE]
    Kec = P[P_KEC]
    beta2 = P[P_BETA2]
    if I[I_ALPHA_PRINTED] != 0:
        sq = math.sqrt(Nh)
        g = 2.5 * e_norm
        a1 = (
            KW * sq * F * ec_norm
            + Kec * (10.0 + g)
            + Ke * (8.0 + g)
            + KWe * ((8.0 + g) * W_term + F * sq * ec_norm * e_norm)
        ) / beta2
        alpha = P[P_ALPHA0] + a1
    else:
        alpha = P[P_ALPHA0]
    beta1 = P[P_KBETA] + KW * W_norm + Ke * e_norm + KWe * e_norm * W_norm + Kec * ec_norm
    if I[I_HAS_B1MAX] != 0:
        beta1 = _minimum(beta1, P[P_B1MAX])
    ir = I[I_SRISE]
    mu0 = ks1 * (ec_0 - st[i0]) + st[ir]
    mu1 = ks1 * (ec_1 - st[i0 + 1]) + st[ir + 1]
    tb0 = f0 + mu0
    tb1 = f1 + mu1
    nb = tb1 / R
    tau0 = hr * (tb0 + nb)
    tau1 = hr * (tb0 - nb)
    hold = I[I_ANTIWINDUP] != 0 and (abs(tau0) > hi0 or abs(tau1) > hi1)
    if not hold:
        if I[I_HAS_PHI] != 0:
            phi = P[P_PHI]
            sg0 = _clip(ec_0 / phi, -1.0, 1.0)
            sg1 = _clip(ec_1 / phi, -1.0, 1.0)
        else:
            sg0 = _sign(ec_0)
            sg1 = _sign(ec_1)
        ka = ks1 * alpha
        bb = beta1 + beta2
        st[ir] = st[ir] + dt * (ka * ec_0 + bb * sg0)
        st[ir + 1] = st[ir + 1] + dt * (ka * ec_1 + bb * sg1)
        for j in range(2 * Nh):
            st[iw + j] = st[iw + j] + dt * Wd[j]
    st[I[I_SALPHA]] = alpha
    st[I[I_SBETA1]] = beta1
    return tau0, tau1


@_jit
def _finish(u, hi):
    """``nan_to_num`` (non-finite -> 0) then ``clip(-hi, hi)``, as ``act_batch``."""
    if u != u or u == np.inf or u == -np.inf:
        return 0.0
    if u < -hi:
        return -hi
    if u > hi:
        return hi
    return u


@_jit
def _env_step(obs, S, B, P, I, out, e):
    K = I[I_K]
    fresh = B[e, K]
    hi0 = P[P_HI0]
    hi1 = P[P_HI1]
    Nh = I[I_NH]
    x = np.empty(N_IN)
    sig = np.empty(Nh)
    Wd = np.empty(2 * Nh)
    for k in range(K):
        u0, u1 = _sample(obs, S, B, P, I, e, k, fresh, x, sig, Wd)
        out[e, k, 0] = _finish(u0, hi0)
        out[e, k, 1] = _finish(u1, hi1)
    B[e, K] = False


@_jit
def _step_serial(obs, S, B, P, I, out):
    for e in range(obs.shape[0]):
        _env_step(obs, S, B, P, I, out, e)


if HAVE_NUMBA:
    @cached_njit(error_model="numpy", parallel=True)
    def _step_parallel(obs, S, B, P, I, out):
        for e in prange(obs.shape[0]):
            _env_step(obs, S, B, P, I, out, e)
else:  # pragma: no cover
    _step_parallel = _step_serial


@_jit
def _act_rows(rows, S, B, P, I, out):
    """``act`` for one environment from a tuple of ``K`` observation rows; ``out (K, 2)``.
    Returns ``False`` (and does nothing) if the rows differ in length."""
    K = len(rows)
    D = rows[0].shape[0]
    obs = np.empty((1, K, D))
    for k in range(K):
        r = rows[k]
        if r.shape[0] != D:
            return False
        for j in range(D):
            obs[0, k, j] = r[j]
    _env_step(obs, S, B, P, I, out.reshape((1, K, 2)), 0)
    return True


def step_batch(obs: np.ndarray, S: np.ndarray, B: np.ndarray, P: np.ndarray, I: np.ndarray,
               out: np.ndarray, parallel: bool = False) -> np.ndarray:
    """One control sample for every environment: writes ``out (E, K, 2)`` float32, updates ``S``, ``B``.

    ``obs``: ``(E, K, obs_dim)`` float64 (C-contiguous); ``S``, ``B``: the packed state of
    :meth:`PolicyKernel.allocate`; ``P``, ``I``: :func:`pack_params`. ``parallel``: the
    ``prange`` variant (bit-identical results).
    """
    (_step_parallel if parallel else _step_serial)(obs, S, B, P, I, out)
    return out


def _no_rows(observations: Any) -> tuple:
    return ()


class PolicyKernel:
    """The numba backend of one policy: packed parameters, packed state, ``act``/``act_batch``."""

    def __init__(self, policy: Any):
        self.P, self.I = pack_params(policy)
        self.K = policy.K
        self.agents = policy.agents
        self.obs_min = max(policy.layout[n].stop for n in OBS_FIELDS)
        self._rows = operator.itemgetter(*policy.agents) if self.K else _no_rows
        self.S: np.ndarray | None = None
        self.B: np.ndarray | None = None
        self._tuner = None
        self._fast = True

    def allocate(self, policy: Any, E: int) -> None:
        """Pack ``policy``'s state (already allocated by numpy, all zeros) into two buffers and
        replace the state attributes by views into them."""
        K, I = self.K, self.I
        self.S = np.zeros((E, K, int(I[I_NS])))
        self.B = np.zeros((E, K + 1), dtype=bool)
        old = {name: getattr(policy, name, None) for name in self.state_names(policy)}
        self.bind(policy)
        for name, value in old.items():
            view = getattr(policy, name)
            if isinstance(value, np.ndarray) and value.shape == view.shape:
                view[...] = value
        # large batches: serial or prange, whichever is measured faster (as the env core)
        self._tuner = _VariantTuner() if E * K >= PARALLEL_MIN_ROBOTS else None

    @staticmethod
    def state_names(policy: Any) -> tuple[str, ...]:
        """Names of ``policy``'s attributes that are views into :attr:`S` / :attr:`B`."""
        skip = policy.name != "nn_rise" or policy.velocity_mode  # only nn_rise's torque law sets them
        names = tuple(n for n, _ in _STATE if not (skip and n in ("last_alpha", "last_beta1")))
        return names + ("av_active", "fresh")

    def bind(self, policy: Any) -> None:
        """Point ``policy``'s state attributes at views into this kernel's buffers.

        Called by :meth:`allocate` and after a copy or an unpickling
        (``FormationPolicy.__setstate__``): a copied policy's attributes must
        alias the copy's own buffers, or a ``reset_batch`` of the copy would
        reset arrays the kernel no longer reads.
        """
        S, B, I, K, Nh = self.S, self.B, self.I, self.K, policy.N_h
        E = S.shape[0]
        names = self.state_names(policy)
        for j, (name, width) in enumerate(_STATE):
            if name not in names:
                continue
            o = int(I[I_SW + j])
            if name == "W":
                view = S[:, :, o:o + 2 * Nh].reshape(E, K, Nh, 2)
            elif name == "V":
                view = S[:, :, o:o + N_IN * Nh].reshape(E, K, N_IN, Nh)
            elif width == 1:
                view = S[:, :, o]
            else:
                view = S[:, :, o:o + width]
            if not np.shares_memory(view, S):  # pragma: no cover
                raise RuntimeError(f"state {name}: not a view")
            setattr(policy, name, view)
        policy.av_active = B[:, :K]
        policy.fresh = B[:, K]

    def act_batch(self, policy: Any, obs: np.ndarray) -> np.ndarray:
        obs = np.ascontiguousarray(obs, dtype=np.float64)
        if obs.ndim != 3 or obs.shape[1] != self.K:
            raise ValueError(f"obs: shape (E, {self.K}, obs_dim), got {obs.shape}")
        if obs.shape[2] < self.obs_min:
            raise ValueError(f"obs: obs_dim >= {self.obs_min} (observation_layout), got {obs.shape[2]}")
        if obs.shape[0] != policy.E:
            policy.reset_batch(num_envs=obs.shape[0])
        out = np.empty((obs.shape[0], self.K, 2), dtype=np.float32)
        tuner = self._tuner
        if tuner is None:
            _step_serial(obs, self.S, self.B, self.P, self.I, out)
        else:
            par = tuner.choose()
            t0 = time.perf_counter()
            step_batch(obs, self.S, self.B, self.P, self.I, out, par)
            tuner.record(par, time.perf_counter() - t0)
        return out

    def act(self, policy: Any, observations: Any) -> dict[str, np.ndarray]:
        """``act`` of the ParallelEnv path: ``{robot: obs}`` -> ``{robot: action}`` (one environment)."""
        try:
            rows = self._rows(observations)
        except (KeyError, TypeError):
            missing = [a for a in self.agents if a not in observations]
            if missing:
                raise KeyError(
                    f"observations: missing robots {missing}; this policy drives {list(self.agents)}"
                ) from None
            raise
        if self.K == 1:
            rows = (rows,)
        if policy.E != 1:
            policy.reset_batch(num_envs=1)
        out = np.empty((self.K, 2), dtype=np.float32)
        # fast path: float64 vectors, gathered inside the kernel (no stacking in Python); rows of
        # another kind (lists, other ranks) take the checked path below
        r0 = rows[0] if self.K else None
        if (self._fast and type(r0) is _NDARRAY and r0.dtype is _F64 and r0.ndim == 1
                and r0.shape[0] >= self.obs_min):
            try:  # False (state untouched) if the rows differ in length
                if _act_rows(rows, self.S, self.B, self.P, self.I, out):
                    return dict(zip(self.agents, out))
            except _TypingError:  # e.g. a mix of arrays and lists: not again
                self._fast = False
        obs = np.array([rows], dtype=np.float64)
        if obs.ndim != 3 or obs.shape[2] < self.obs_min:
            raise ValueError(f"observations: one vector of obs_dim >= {self.obs_min} per robot, "
                             f"got shape {obs.shape[1:]}")
        _step_serial(obs, self.S, self.B, self.P, self.I, out[None])
        return dict(zip(self.agents, out))
