"""Compiled (numba) backend of the reference policies' control sample.

:class:`~rise_formation_env.controllers.policies.FormationPolicy` computes one
control sample from the pure numpy laws of :mod:`.laws` (the readable
reference, ``backend="numpy"``). This module computes the same sample -- steps
1-7 of the policies' module docstring, for ``nn_rise``, ``nn`` and
``computed_torque`` -- as one scalar loop per environment and robot
(:func:`step_batch`, compiled with ``cache=True`` into the per-user cache folder
of :mod:`rise_formation_env.sim.numba_cache`, never inside the package); it is the policies' default
backend when numba imports (``backend="numba"``; ``$RISE_FORMATION_BACKEND``
overrides the default as for the env core).

One definition per law: the kernel calls the laws themselves -- the
``*_terms`` functions of :mod:`.laws` (eqs. (8)-(10), (18), the NN's hidden
unit (19), the tuning law (31) and its Euler step, the RISE sign, integral and
term (20)-(21), (30), (32)-(33), (37)-(46), the stabilised avoidance, the
torque laws of ``nn`` and ``computed_torque``, the wheel torques),
``formation``'s (7) and ``dynamics``' friction, written once with
:func:`rise_formation_env.sim.elementwise.jitable` and called on arrays by the numpy policies -- and the
helpers of :mod:`rise_formation_env.sim.elementwise`
(``wrap_angle``, ``sign``, ``clip``, ``minimum``, ``maximum``, ``sigmoid``,
``smoothstep``, ``select``: numpy forms, scalar numba overloads). The stateful
steps composed from those laws -- the NN's input vector, the printed avoidance
(37)-(46), the stabilised avoidance's edge point, encounter state machine, law
(10) about the shifted set point and blocked fraction -- are the compositions of
:mod:`.sample_steps`, called here on scalars and by the numpy policies on arrays.
What is left here is the control sample's plumbing, split by concern: the
kinematic loop (:func:`_kinematic_loop`: (7)-(10), (33), (18), (8)), the
avoidance variants reading and writing their state rows (:func:`_avoid_printed`,
:func:`_avoid_stabilised`), the one hook on the final kinematic command
(:func:`_command_filter`), the NN's reductions -- the sums over the inputs and the hidden units of (19), the loop
over the hidden units of (31), the norms of (30) -- in the same order as the
numpy functions (:func:`_nn_forward`, :func:`_weight_rate`, :func:`_rise_gains`),
the RISE and anti-windup steps (:func:`_rise_torque`) and the torque-law switch
(:func:`_sample`). No ``fastmath``; ``error_model="numpy"``
(a division by zero gives ``inf``/``nan`` as in numpy; ``nan`` propagates
through min/max/clip as in numpy). ``tests/test_law_equations.py`` checks each
law scalar vs array vs compiled; ``tests/test_controller_kernels.py`` checks
that both backends agree end to end (actions and float64 states to
``rtol = 1e-9`` over thousands of samples, noise on, obstacle avoidance
engaged), not bit for bit: ``wrap_angle`` of an angle already in ``[-pi, pi]``
is the identity in the scalar form, the sigmoid's scalar form is
``1 / (1 + exp(-x))`` (libm's tanh costs ~3 exps), libm's ``sin``/``cos`` may
differ from numpy's SIMD ones in the last bit.

Packed layouts (float parameters ``P``, integer switches and offsets ``I``,
per-robot state ``S``, observation fields read) are generated from one field
table each (``_PARAMS``, ``_SWITCHES``, ``_STATE``, and for the observation
the env's own table :data:`rise_formation_env.sim.layouts.OBSERVATION_FIELDS`;
:class:`rise_formation_env.sim.layouts.Layout`): adding a gain, switch or state
block is one row here, an observation field one row there.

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
``no_reverse``, and the ``k_nearest`` avoidance of ``stabilised_high_gain``: the
threat from the obstacle channel, the leaders' deviation compensation and the CBF
filter of :mod:`.safety` at :func:`_command_filter`), ``alpha_mode``, ``alpha_weight_term``, ``beta1_max``,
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


try:
    from numba import prange
    from numba.core.errors import TypingError as _TypingError

    from ..sim.numba_cache import cached_njit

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
    "sample_env",
    "PolicyKernel",
]

from ..sim.backends import BACKENDS, VariantTuner, default_backend, resolve_backend, run_variant  # noqa: E402,F401,E501  (one selection for env and policies)

from ..sim import dynamics as _dynamics  # noqa: E402
from ..sim import formation as _formation  # noqa: E402
from ..sim import tracking_laws as _tracking  # noqa: E402

from . import laws, safety  # noqa: E402
from . import sample_steps as _steps  # noqa: E402
from ..sim.layouts import OBSERVATION_FIELDS, Layout  # noqa: E402
from ..sim.elementwise import clip, wrap_angle  # noqa: E402

#: batches with at least this many (environment, robot) pairs run under ``prange``.
PARALLEL_MIN_ROBOTS = 256

N_IN = _steps.NN_INPUTS  # the padded NN input size of (19)

# ---------------------------------------------------------------------------
# Packed layouts (private): one field table each, constants generated (:class:`rise_formation_env.sim.layouts.Layout`, the env's facility)
# ---------------------------------------------------------------------------

#: observation fields read by the kernel: every field of the observation layout but ``is_root``
#: (:data:`rise_formation_env.sim.layouts.OBSERVATION_FIELDS`, ``(name, width, unit, doc)``); their offsets in the
#: policy's observation vector are packed into ``I[I_OBS + F_<NAME>]`` (``F_SEPARATION``, ``F_BEARING``, ...).
_OBS_FIELDS = tuple(f for f in OBSERVATION_FIELDS if f[0] != "is_root")
OBS_FIELDS = tuple(f[0] for f in _OBS_FIELDS)
OBS_WIDTH = tuple(f[1] for f in _OBS_FIELDS)
_OBS = Layout("F_", ((f[0], 1, "", f[3]) for f in _OBS_FIELDS))  # index of the field's offset in I[I_OBS:]

#: per-robot state blocks along the last axis of ``S``: (policy attribute, I_ constant suffix, width, doc);
#: width ``None``: ``W`` (2 N_h) and ``V`` (N_IN N_h), sized at allocation.
_STATE = (
    ("W", "SW", None, "NN output weights W_hat (N_h, 2), tuned by (31)"),
    ("V", "SV", None, "NN input weights V (N_IN, N_h), fixed"),
    ("rise_int", "SRISE", 2, "RISE integral of (21)"),
    ("ec0", "SEC0", 2, "e_c(0) of (21)"),
    ("theta_jr", "STHJR", 1, "reference heading theta_jr of (8)"),
    ("theta_t", "STHT", 1, "trailing_slot: the slot's trailing heading theta_t (laws.trailing_slot_terms)"),
    ("vc_prev", "SVC1", 2, "v_c one sample ago, for (18)"),
    ("vc_prev2", "SVC2", 2, "v_c two samples ago, for (18)"),
    ("av_int", "SAVINT", 2, "integral of (46)"),
    ("av_side", "SAVSIDE", 1, "avoidance side"),
    ("s_prev", "SSPREV", 1, "previous s_j"),
    ("ths_prev", "STHSPREV", 1, "previous theta_js"),
    ("av_shift", "SSHIFT", 1, "stabilised: lateral shift delta"),
    ("av_level", "SLEVEL", 1, "stabilised: latched threat level"),
    ("av_extra", "SEXTRA", 1, "stabilised: extra shift while held back"),
    ("av_block", "SBLOCK", 1, "stabilised: fraction of v_c1 cut by the safety term"),
    ("av_p_prev", "SPPREV", 2, "stabilised: previous edge point"),
    ("av_pdot", "SPDOT", 2, "stabilised: filtered edge-point velocity"),
    ("av_lead", "SLEAD", 1, "k_nearest: low-passed lateral deviation of the leaders up the chain"),
    ("av_own", "SOWN", 1, "knn_gap: low-passed own lateral position from the kept lane"),
    ("last_alpha", "SALPHA", 1, "nn_rise: alpha(t) of the last sample"),
    ("last_beta1", "SBETA1", 1, "nn_rise: beta1(t) of the last sample"),
)

#: integer array ``I``: switches, then the state offsets (one per _STATE block and the total), then
#: the observation offsets (one per _OBS_FIELDS row)
_SWITCHES = (
    ("POLICY", "controller code POLICY_*"),
    ("AVOID", "avoidance code AVOID_*"),
    ("VELMODE", "action_mode velocity: return v_c"),
    ("ALPHA_PRINTED", "alpha_mode printed (else alpha0)"),
    ("WTERM_WDOT", "alpha's weight term ||W_dot|| (else ||W||)"),
    ("HAS_B1MAX", "beta1_max set"),
    ("HAS_PHI", "boundary_layer set"),
    ("ANTIWINDUP", "anti_windup"),
    ("LEAK", "sigma- or e-modification on"),
    ("DIV_DT2", "vddot_divide_by_dt2"),
    ("TRAIL", "trailing_slot"),
    ("LEADER_ANALYTIC", "leader_vddot analytic"),
    ("HAS_SHIFTMAX", "shift_max set"),
    ("SAFETY_PROJ", "safety projection (else speed_cap)"),
    ("NO_REVERSE", "no_reverse"),
    ("NH", "N_h"),
    ("K", "robots driven"),
    ("KNN", "k_nearest avoidance (knn_avoidance with obstacles.sensing k_nearest)"),
    ("KNN_K", "k_nearest: slots per channel k"),
    ("KNN_COMP", "k_nearest: knn_compensate"),
    ("CBF_ROBOTS", "k_nearest: the robots channel in the CBF filter (cbf_robots)"),
    ("CBF_SWEEPS", "k_nearest: QP sweeps of the CBF filter (cbf_sweeps)"),
    ("KNN_KEEP", "k_nearest: knn_keep_encounter (a jump of the threat point does not restart the encounter)"),
    ("KNN_GAP", "k_nearest: knn_gap (passing side and shift from the free lanes among all k points)"),
    ("GAP_COMMIT", "k_nearest: gap_commit (knn_gap side from the free lane nearer the own position)"),
    ("ONOP", "k_nearest: offset of near_obstacles_position in the observation"),
    ("ONOV", "k_nearest: offset of near_obstacles_velocity"),
    ("ONOK", "k_nearest: offset of near_obstacles_valid"),
    ("ONRP", "k_nearest: offset of near_robots_position"),
    ("ONRV", "k_nearest: offset of near_robots_velocity"),
    ("ONRK", "k_nearest: offset of near_robots_valid"),
)
_INTS = Layout("I_", [(n, 1, "", d) for n, d in _SWITCHES]
               + [(suffix, 1, "", f"offset of {n} in S") for n, suffix, _w, _d in _STATE]
               + [("NS", 1, "", "state width per robot"), ("OBS", _OBS.n, "", "observation offsets (F_*)")])

#: float parameters ``P[:P_ROBOT]``: (constant suffix, parameter key, doc); then N_R per robot
_PARAMS = (
    ("DT", "dt", "control sample (s)"), ("D", "d", "front distance d (m)"), ("R", "R", "axle half length (m)"),
    ("RW", "r", "wheel radius (m)"), ("HI0", "hi0", "action bound 0"), ("HI1", "hi1", "action bound 1"),
    ("BODY_RADIUS", "body_radius", "collision disc radius (m)"),
    ("BODY_AHEAD", "body_ahead", "disc centre ahead of the axle (m)"),
    ("K1", "k1", "(10)"), ("K2", "k2", "(10)"), ("K3", "k3", "(10)"),
    ("LK1", "leader_k1", "(33)"), ("LK2", "leader_k2", "(33)"), ("LK3", "leader_k3", "(33)"),
    ("KL", "K_L", "(37)"), ("KPSI", "K_psi", "(37)"), ("BETA_O", "beta_o", "(46)"), ("KAPPA", "kappa", "(46)"),
    ("G", "G", "(46)"), ("SD", "s_d", "safety distance (m)"), ("HYST", "side_hysteresis", "side hysteresis (rad)"),
    ("JUMP_D", "obstacle_jump_distance", "new-obstacle jump (m)"),
    ("JUMP_A", "obstacle_jump_angle", "new-obstacle jump (rad)"), ("SHIFTMAX", "shift_max", "cap of (37)"),
    ("LOOK", "look_ahead", "stabilised T_p (s)"), ("SFULL", "s_full", "stabilised"),
    ("SHLAT", "shift_lateral_max", "stabilised"), ("SHBLOCK", "shift_block_rate", "stabilised"),
    ("SHCAP", "shift_lateral_cap", "stabilised"), ("EMAXA", "error_max_along", "stabilised"),
    ("EMAXX", "error_max_across", "stabilised"), ("TAU_ATT", "shift_tau_attack", "stabilised"),
    ("TAU_REL", "shift_tau_release", "stabilised"), ("SHRATE", "shift_rate_max", "stabilised"),
    ("RATE_TAU", "rate_tau", "stabilised"), ("TIE", "side_tie", "stabilised"),
    ("FLIP", "side_flip_margin", "stabilised"), ("SPEED_K", "speed_k", "safety term k_v (1/s)"),
    ("SPEED_MARGIN", "speed_margin", "safety term (m)"), ("SHRSPD", "shift_rate_speed", "stabilised"),
    ("F", "F", "(31)"), ("SIGMA_MOD", "sigma_mod", "(31) leakage"), ("KAPPA_E", "kappa_e", "(31) leakage"),
    ("BETA2", "beta2", "(21)"), ("KBETA", "K_beta", "(30)"), ("KW", "K_W", "(30)"), ("KE", "K_e", "(30)"),
    ("KWE", "K_We", "(30)"), ("KEC", "K_ec", "(30)"), ("ALPHA0", "alpha0", "Section IV"),
    ("B1MAX", "beta1_max", "bounded_beta"), ("PHI", "boundary_layer", "boundary layer phi"),
    ("KCT", "K_ct", "computed torque gain (1/s)"),
    ("LEAD_TAU", "lead_tau", "k_nearest: low pass of the leaders' deviation (s)"),
    ("OMAX", "cbf_omega_max", "k_nearest: bound of the filtered turn rate (rad/s)"),
    ("SMIN", "s_min", "k_nearest: range floor obstacles.min_distance (m)"),
    ("SRANGE", "sensing_range", "k_nearest: obstacles.sensing_range (m)"),
    ("GAP_R", "gap_radius", "knn_gap: assumed obstacle radius behind a sensed point (m)"),
    ("GAP_M", "gap_margin", "knn_gap: lane clearance beyond the body radius (m)"),
    ("GAP_H", "gap_horizon", "knn_gap: closest-approach horizon (s)"),
    ("GAP_S", "gap_still", "knn_gap: a point slower than this is static (m/s)"),
    ("GAP_B", "gap_back", "knn_gap: relevant from this far behind (m)"),
    ("GAP_A", "gap_ahead", "knn_gap: relevant up to this far ahead (m)"),
    ("GAP_TIE", "gap_tie", "knn_gap: side preference margin (m)"),
    ("GAP_CAP", "gap_cap", "knn_gap: bound of the shift toward the free lane (m)"),
    ("GAP_TAU", "gap_tau", "knn_gap: low pass of the own lateral position (s)"),
    ("GAP_HOLD", "gap_hold", "gap_commit: a previous shift beyond this keeps its side on a tie (m)"),
)
_P_NAMES = tuple(f[1] for f in _PARAMS)
_FLOATS = Layout("P_", ((f[0], 1, "", f[2]) for f in _PARAMS))
#: per-robot float block after ``P_ROBOT``
_ROBOT = Layout("R_", (("ROOT", 1, "", "1 for the formation root"), ("KS", 1, "", "k_s"), ("M", 1, "kg", "true m"),
                       ("M22", 1, "", "true m22"), ("A", 1, "m", "true a"), ("MU", 4, "", "true friction mu1..mu4"),
                       ("PARENT", 1, "", "k_nearest: position of the parent among the driven robots (-1: none)")))

for _layout in (_OBS, _INTS, _FLOATS, _ROBOT):
    globals().update(_layout.constants(_layout.name))
P_ROBOT = _FLOATS.n
N_R = _ROBOT.n
N_I = _INTS.n

POLICY_NN_RISE, POLICY_NN, POLICY_CT = 0, 1, 2
AVOID_NONE, AVOID_PAPER, AVOID_SHIFTED, AVOID_STABILISED = 0, 1, 2, 3
_AVOID_CODE = {None: AVOID_NONE, "paper": AVOID_PAPER, "shifted_setpoint": AVOID_SHIFTED,
               "stabilised": AVOID_STABILISED}
_POLICY_CODE = {"nn_rise": POLICY_NN_RISE, "nn": POLICY_NN, "computed_torque": POLICY_CT}
#: every policy parameter the kernel implements (the others make :func:`unsupported` say so)
_KNOWN_PARAMS = frozenset(_P_NAMES) | {
    "alpha_mode", "alpha_weight_term", "anti_windup", "vddot_divide_by_dt2", "leader_vddot", "avoidance", "safety",
    "N_h", "seed", "k_s", "leader_k_s", "no_reverse", "knn_avoidance", "knn_compensate", "cbf_robots", "cbf_sweeps",
    "knn_keep_encounter", "trailing_slot", "knn_gap", "gap_commit",
}



def unsupported(policy: Any) -> str | None:
    """Why ``policy``'s configuration cannot run on this backend (``None``: it can)."""
    if not HAVE_NUMBA:
        return "numba is not installed"
    if policy.name not in _POLICY_CODE:
        return f"controller {policy.name!r} has no kernel"
    if policy.avoidance not in _AVOID_CODE:
        return f"avoidance={policy.avoidance!r} has no kernel"
    unknown = sorted(set(policy.params) - _KNOWN_PARAMS)
    if unknown:  # a switch added to the policies after this kernel: never ignore it silently
        return f"parameter(s) {unknown} have no kernel"
    return None


def pack_params(policy: Any) -> tuple[np.ndarray, np.ndarray]:
    """Float parameters ``P`` and integer switches/offsets ``I`` of ``policy``'s kernel."""
    p = policy.params
    K = policy.K
    P = np.zeros(P_ROBOT + N_R * K)
    knn = bool(getattr(policy, "knn", False))
    vals = {
        "dt": policy.dt, "d": policy.d, "R": policy.R, "r": policy.r,
        "hi0": policy.action_high[0], "hi1": policy.action_high[1],
        "body_radius": getattr(policy, "body_radius", 0.0), "body_ahead": getattr(policy, "body_ahead", 1.0),
        "s_min": getattr(policy, "s_min", 0.0),
        "sensing_range": float(policy.config.obstacles.sensing_range) if hasattr(policy, "config") else 0.0,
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
        P[o + R_PARENT] = float(policy.parent_pos[k]) if knn else -1.0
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
    I[I_TRAIL] = bool(p.get("trailing_slot", False))
    I[I_LEADER_ANALYTIC] = p["leader_vddot"] == "analytic"
    I[I_HAS_SHIFTMAX] = p.get("shift_max") is not None
    I[I_SAFETY_PROJ] = p.get("safety", "projection") == "projection"
    I[I_NO_REVERSE] = bool(p.get("no_reverse", False))
    I[I_NH] = policy.N_h
    I[I_K] = K
    I[I_KNN] = knn
    if knn:
        I[I_KNN_K] = policy.knn_k
        I[I_KNN_COMP] = bool(p["knn_compensate"])
        I[I_CBF_ROBOTS] = bool(p["cbf_robots"])
        I[I_CBF_SWEEPS] = int(p["cbf_sweeps"])
        I[I_KNN_KEEP] = bool(p["knn_keep_encounter"])
        I[I_KNN_GAP] = bool(p["knn_gap"])
        I[I_GAP_COMMIT] = bool(p["gap_commit"])
        for slot, name in ((I_ONOP, "near_obstacles_position"), (I_ONOV, "near_obstacles_velocity"),
                           (I_ONOK, "near_obstacles_valid"), (I_ONRP, "near_robots_position"),
                           (I_ONRV, "near_robots_velocity"), (I_ONRK, "near_robots_valid")):
            I[slot] = policy.layout[name].start
    off = 0
    for j, (name, _suffix, width, _doc) in enumerate(_STATE):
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
# The kernel: one control sample per (environment, robot), split by concern
# ---------------------------------------------------------------------------
# Laws come from :mod:`.laws` (``*_terms``, written once for numpy and numba; the torque laws defined in
# :mod:`rise_formation_env.sim.tracking_laws`) and the helpers of
# :mod:`rise_formation_env.sim.elementwise` (scalar overloads of wrap/sign/clip/minimum/maximum/sigmoid/smoothstep); the cache
# folder is keyed by those modules' sources (``depends``).

if HAVE_NUMBA:
    from ..sim import elementwise as _elementwise

    #: modules whose jitable laws the kernel compiles in (numba keys a cache on the kernel's own file only)
    _DEPENDS = (laws, _tracking, _steps, _elementwise, _formation, safety, _dynamics)
    _jit = cached_njit(depends=_DEPENDS, error_model="numpy")
else:  # pragma: no cover
    def _jit(f):
        return f


@_jit
def _avoid_printed(ob, o, st, B, P, I, e, k, fresh, root, L, psi, L_d, psi_d, v_i, w_i, w, th_ij, cij, sij,
                   sin_ijr, e3, vc0, vc1):
    """Section III for one follower (``paper``: (46) while ``s < s_d``; ``shifted_setpoint``: (10) about (37)):
    :func:`.sample_steps.printed_avoidance_terms` on this robot's state row.

    Returns ``(v_c1, v_c2, L_d(t), c, s, e1, e2, e3)`` -- the command and the set point / error
    used for ``v̇_c``, (8) and the NN; updates the avoidance state.
    """
    s = ob[o[F_OBSTACLE_DISTANCE]]
    ths = ob[o[F_OBSTACLE_ANGLE]]
    ai = I[I_SAVINT]
    vc0, vc1, Ls, _psis, cs, ss, es1, es2, es3, active, side, I0, I1 = _steps.printed_avoidance_terms(
        I[I_AVOID] == AVOID_PAPER, not root, fresh, B[e, k], st[I[I_SSPREV]], st[I[I_STHSPREV]], st[I[I_SAVSIDE]],
        st[ai], st[ai + 1], s, ths, L, psi, L_d, psi_d, v_i, w_i, w, th_ij, cij, sij, sin_ijr, e3, vc0, vc1,
        P[P_DT], P[P_D], P[P_K1], P[P_K2], P[P_K3], P[P_SD], P[P_KL], P[P_KPSI], I[I_HAS_SHIFTMAX] != 0,
        P[P_SHIFTMAX], P[P_HYST], P[P_JUMP_D], P[P_JUMP_A], P[P_G], P[P_KAPPA], P[P_BETA_O])
    st[ai] = I0
    st[ai + 1] = I1
    B[e, k] = active
    st[I[I_SAVSIDE]] = side
    st[I[I_SSPREV]] = s
    st[I[I_STHSPREV]] = ths
    return vc0, vc1, Ls, cs, ss, es1, es2, es3


@_jit
def _knn_threat(ob, P, I, v, w, v_i, th_ij, qx, qy, qdx, qdy, qok):
    """``k_nearest`` step 1 (``FormationPolicy._knn_threat``): the obstacle point of least predicted
    distance (``laws.sensed_point_terms``, ``laws.predicted_distance_terms``; the first on ties) as
    ``(p_x, p_y, ṗ_x, ṗ_y, s, θ_s)``; ``(sensing_range, 0, 0, 0, sensing_range, 0)`` when none is sensed.
    Fills ``qx, qy, qdx, qdy, qok`` ``(k,)`` with every point, its displacement to its closest approach
    over ``gap_horizon`` (:func:`.sample_steps.closest_approach_terms`) and its validity (``knn_gap``)."""
    op = I[I_ONOP]
    ov = I[I_ONOV]
    ok = I[I_ONOK]
    best = -1
    best_sp = np.inf
    px = py = pd0 = pd1 = s = ths = 0.0
    for j in range(I[I_KNN_K]):
        s_j, a_j, x_j, y_j, d0, d1 = laws.sensed_point_terms(
            ob[op + 2 * j], ob[op + 2 * j + 1], ob[ov + 2 * j], ob[ov + 2 * j + 1], v, w, v_i, th_ij,
            P[P_BODY_AHEAD], P[P_SMIN])
        cx, cy = _steps.closest_approach_terms(x_j, y_j, d0, d1, v_i, P[P_GAP_H], P[P_GAP_S])
        qx[j] = x_j
        qy[j] = y_j
        qdx[j] = cx - x_j
        qdy[j] = cy - y_j
        qok[j] = ob[ok + j]
        if not ob[ok + j] > 0.5:
            continue
        sp = laws.predicted_distance_terms(x_j, y_j, d0, d1, P[P_LOOK])
        if best < 0 or sp < best_sp:
            best = j
            best_sp = sp
            px, py, pd0, pd1, s, ths = x_j, y_j, d0, d1, s_j, a_j
    if best < 0:
        return P[P_SRANGE], 0.0, 0.0, 0.0, P[P_SRANGE], 0.0
    return px, py, pd0, pd1, s, ths


@_jit
def _stabilised_shift(ob, st, B, P, e, k, fresh, follower, s, ths, psi_d, v, w, v_i, w_i, th_ij, I, own):
    """``avoidance="stabilised"`` steps 1-4 (``FormationPolicy._avoid_stabilised``): edge point and its
    formation-relative velocity (:func:`.sample_steps.stabilised_edge_terms`; ``k_nearest``:
    :func:`_knn_threat`), then the encounter's state machine :func:`.sample_steps.stabilised_shift_terms`
    (threat level, passing side, latched level, lateral shift ``δ``).

    ``own``: the follower's lateral position from the lane its set point keeps (``knn_gap``).
    Returns ``(δ, engaged, extra)``; writes the side, level, shift, edge point and rate states.
    """
    dt = P[P_DT]
    i_pp = I[I_SPPREV]
    i_pd = I[I_SPDOT]
    gap = I[I_KNN] != 0 and I[I_KNN_GAP] != 0
    g_left = 0.0
    g_right = 0.0
    if I[I_KNN] != 0:  # k_nearest: the threatening obstacle point, its measured velocity
        kk = I[I_KNN_K]
        qx = np.empty(kk)
        qy = np.empty(kk)
        qdx = np.empty(kk)
        qdy = np.empty(kk)
        qok = np.empty(kk)
        px, py, raw0, raw1, s, ths = _knn_threat(ob, P, I, v, w, v_i, th_ij, qx, qy, qdx, qdy, qok)
        if gap:  # the free lanes left and right among all k sensed points
            g_left, g_right = _steps.gap_lane_terms(own, qx, qy, qdx, qdy, qok, P[P_GAP_R],
                                                    P[P_BODY_RADIUS] + P[P_GAP_M],
                                                    P[P_GAP_B], P[P_GAP_A])
        pd0, pd1, restart = _steps.sensed_edge_rate_terms(fresh, I[I_KNN_KEEP] != 0, st[i_pp], st[i_pp + 1], st[i_pd],
                                                          st[i_pd + 1], px, py, raw0, raw1, dt, P[P_RATE_TAU],
                                                          P[P_JUMP_D])
    else:
        px, py, pd0, pd1, restart = _steps.stabilised_edge_terms(
            fresh, st[I[I_SSPREV]], st[I[I_STHSPREV]], st[i_pp], st[i_pp + 1], st[i_pd], st[i_pd + 1], s, ths, v, w,
            v_i, w_i, th_ij, P[P_BODY_AHEAD], dt, P[P_RATE_TAU], P[P_JUMP_D], P[P_JUMP_A])
    delta, engaged, side, level, extra = _steps.stabilised_shift_terms(
        follower, restart, B[e, k], st[I[I_SAVSIDE]], st[I[I_SLEVEL]], st[I[I_SEXTRA]], st[I[I_SBLOCK]],
        st[I[I_SSHIFT]], px, py, pd0, pd1, psi_d, v_i, dt, P[P_LOOK], P[P_SD], P[P_SFULL], P[P_TIE], P[P_FLIP],
        P[P_SHLAT], P[P_SHCAP], P[P_SHBLOCK], P[P_SHRATE], P[P_SHRSPD], P[P_TAU_ATT], P[P_TAU_REL], gap, g_left,
        g_right, P[P_GAP_TIE], P[P_GAP_CAP], I[I_GAP_COMMIT] != 0, own, P[P_GAP_HOLD])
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
    return delta, engaged, extra


@_jit
def _avoid_stabilised(ob, o, st, B, P, I, e, k, fresh, root, L, psi, L_d, psi_d, v, w, v_i, w_i, th_ij, cij,
                      sin_ijr, e3, lead_raw):
    """``avoidance="stabilised"`` for one robot (not in the paper; replaces (37)-(46)):
    :func:`_stabilised_shift`, then (10) about the laterally shifted set point with the saturated
    position error and ``no_reverse`` (:func:`.sample_steps.stabilised_command_terms`), and the safety
    term :func:`.sample_steps.safety_term_terms` (``k_nearest``: the set point also moved by ``-lead``, the low-passed
    ``lead_raw`` of :func:`_leaders_deviation`; the CBF filter instead of the safety term, in
    :func:`_command_filter`).

    Returns ``(v_c1, v_c2, L_d(t), c, s, e1, e2, e3)`` as :func:`_avoid_printed`.
    """
    follower = not root
    s = ob[o[F_OBSTACLE_DISTANCE]]
    ths = ob[o[F_OBSTACLE_ANGLE]]
    knn = I[I_KNN] != 0
    comp = knn and I[I_KNN_COMP] != 0
    lead = 0.0
    own = 0.0
    if comp:  # k_nearest: the leaders' measured lateral deviation (low-passed), not passed on below
        lead = lead_raw if fresh else laws.lowpass_terms(st[I[I_SLEAD]], lead_raw, P[P_DT], P[P_LEAD_TAU])
        st[I[I_SLEAD]] = lead
    if knn and I[I_KNN_GAP] != 0:  # own lateral position from the lane the set point keeps, low-passed
        own = laws.lateral_deviation_terms(L, psi, L_d, psi_d) + lead
        own = own if fresh else laws.lowpass_terms(st[I[I_SOWN]], own, P[P_DT], P[P_GAP_TAU])
        st[I[I_SOWN]] = own
    delta, engaged, extra = _stabilised_shift(ob, st, B, P, e, k, fresh, follower, s, ths, psi_d, v, w, v_i,
                                              w_i, th_ij, I, own)
    # 5. law (10) about the laterally shifted set point, saturated position error
    if comp:
        delta = delta - lead
    vc0, vc1, Ls, _psis, cs, ss, es1, es2, es3 = _steps.stabilised_command_terms(
        L, psi, L_d, psi_d, delta, th_ij, cij, sin_ijr, e3, v_i, w_i, P[P_D], P[P_K1], P[P_K2], P[P_K3],
        P[P_EMAXA], P[P_EMAXX], I[I_NO_REVERSE] != 0)
    # 6. safety term (k_nearest: the CBF filter of _command_filter, which also sets the block fraction)
    if knn:
        vs0 = vc0
        vs1 = vc1
    else:
        vs0, vs1 = _steps.safety_term_terms(vc0, vc1, s, ths, follower, I[I_SAFETY_PROJ] != 0, P[P_BODY_AHEAD],
                                            P[P_SPEED_K], P[P_BODY_RADIUS] + P[P_SPEED_MARGIN])
    st[I[I_SBLOCK]] = _steps.blocked_fraction_terms(vc0, vs0, engaged)
    st[I[I_SEXTRA]] = extra
    return vs0, vs1, Ls, cs, ss, es1, es2, es3


@_jit
def _command_filter(vc0, vc1, ob, o, st, P, I, root, engaged):
    """Hook: the final kinematic command ``v_c`` of every robot passes here, once per sample, after
    the variant's nominal law (10)/(33)/(46)/stabilised and before ``v̇_c``, (18), the NN and the
    torque law. With the ``k_nearest`` avoidance (followers): the CBF safety filter
    ``safety.filter_control_velocity`` over the k obstacle points (and the k robots with
    ``cbf_robots``), the filtered turn rate clipped to ``±cbf_omega_max``, and the fraction of
    ``v_c1`` it cut (``engaged``: the avoidance is engaged) stored for the stabilised shift; else
    the identity (``FormationPolicy._knn_filter``). Returns ``(v_c1, v_c2)``."""
    if I[I_KNN] == 0 or root:
        return vc0, vc1
    kk = I[I_KNN_K]
    C = 2 * kk if I[I_CBF_ROBOTS] != 0 else kk
    px = np.empty(C)
    py = np.empty(C)
    rvx = np.empty(C)
    rvy = np.empty(C)
    ok = np.empty(C)
    for c in range(C):  # obstacles channel, then robots
        j = c if c < kk else c - kk
        op = I[I_ONOP] if c < kk else I[I_ONRP]
        ov = I[I_ONOV] if c < kk else I[I_ONRV]
        oo = I[I_ONOK] if c < kk else I[I_ONRK]
        px[c] = ob[op + 2 * j]
        py[c] = ob[op + 2 * j + 1]
        rvx[c] = ob[ov + 2 * j]
        rvy[c] = ob[ov + 2 * j + 1]
        ok[c] = ob[oo + j]
    s_stop = P[P_BODY_RADIUS] + P[P_SPEED_MARGIN]
    u0, u1 = safety.filter_control_velocity(vc0, vc1, ob[o[F_V]], ob[o[F_OMEGA]], P[P_BODY_AHEAD], px, py, rvx, rvy,
                                            ok, P[P_SMIN], P[P_SPEED_K], s_stop, I[I_CBF_SWEEPS])
    u1 = clip(u1, -P[P_OMAX], P[P_OMAX])
    st[I[I_SBLOCK]] = _steps.blocked_fraction_terms(vc0, u0, engaged)
    return u0, u1


@_jit
def _leaders_deviation(obe, o, P, I, k):
    """``k_nearest`` + ``knn_compensate``: the lateral deviations from their slots
    (``laws.lateral_deviation_terms``) of robot ``k``'s leaders up the chain among the driven robots,
    summed in robot order (``FormationPolicy._avoid_stabilised`` step 5); ``obe``: ``(K, D)``."""
    acc = 0.0
    pk = int(P[P_ROBOT + N_R * k + R_PARENT])
    for i in range(I[I_K]):
        a = pk
        while a >= 0 and a != i:
            a = int(P[P_ROBOT + N_R * a + R_PARENT])
        if a == i and P[P_ROBOT + N_R * i + R_ROOT] == 0.0:
            ob = obe[i]
            acc = acc + laws.lateral_deviation_terms(ob[o[F_SEPARATION]], ob[o[F_BEARING]], ob[o[F_SEPARATION_D]],
                                                     ob[o[F_BEARING_D]])
    return acc


@_jit
def _leader_command(ob, o, P, v, w):
    """Leader (root) laws (32)-(33) from the reference observations: returns
    ``(v_c1, v_c2, v̇_c1, v̇_c2, e1, e2, e3, ë-terms...)`` as used by (18)'s analytic variant."""
    oe = o[F_REF_ERROR]
    le1 = ob[oe]
    le2 = ob[oe + 1]
    le3 = ob[oe + 2]
    vr = ob[o[F_REF_VELOCITY]]
    wr = ob[o[F_REF_VELOCITY] + 1]
    ar = ob[o[F_REF_ACCELERATION]]
    awr = ob[o[F_REF_ACCELERATION] + 1]
    c3 = math.cos(le3)
    s3 = math.sin(le3)
    lk1 = P[P_LK1]
    lk2 = P[P_LK2]
    lk3 = P[P_LK3]
    vc0, vc1 = laws.leader_velocity_terms(vr, wr, le1, le2, c3, s3, lk1, lk2, lk3)
    vcd0, vcd1, lde1, lde2, lde3 = laws.leader_velocity_rate_terms(v, w, vr, wr, ar, awr, le1, le2, c3, s3,
                                                                  lk1, lk2, lk3)
    return vc0, vc1, vcd0, vcd1, le1, le2, le3, c3, s3, lde1, lde2, lde3


@_jit
def _kinematic_loop(ob, o, st, B, P, I, e, k, fresh, root, lead_raw):
    """Steps 1-3 for robot ``k``: ``v_c`` ((10), (33), or avoidance), ``v̇_c``, ``v̈_c`` (18), ``θ_jr`` by (8).

    Returns ``(v_c1, v_c2, v̇_c1, v̇_c2, v̈_c1, v̈_c2, e1, e2, e3)`` (``e``: the error fed to the NN).
    """
    L = ob[o[F_SEPARATION]]
    psi = ob[o[F_BEARING]]
    L_d = ob[o[F_SEPARATION_D]]
    psi_d = ob[o[F_BEARING_D]]
    v = ob[o[F_V]]
    w = ob[o[F_OMEGA]]
    th = ob[o[F_THETA]]
    v_i = ob[o[F_LEADER_V]]
    w_i = ob[o[F_LEADER_OMEGA]]
    th_i = ob[o[F_LEADER_THETA]]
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
    th_ij = wrap_angle(th_i - th)
    th_ijr = wrap_angle(th_i - th_jr)
    cij = math.cos(th_ij)
    sij = math.sin(th_ij)
    e3 = wrap_angle(th_jr - th)
    sin_ijr = math.sin(wrap_angle(th_ijr))
    w_s = w_i  # the slot's rotation rate in (8) and (10): the leader's turn rate, or the trailing slot's
    if I[I_TRAIL] != 0:  # (5) turned by the trailing heading theta_t (theta_t(0) = theta_i(0))
        psi_d, w_s, th_t = laws.trailing_slot_terms(th_i if fresh else st[I[I_STHT]], th_i, v_i, w_i, L_d, psi_d,
                                                    dt)
        st[I[I_STHT]] = th_t
    es1, es2, es3, cs, ss = _steps.setpoint_error_terms(L, psi, L_d, psi_d, th_ij, e3)
    vc0, vc1 = laws.follower_velocity_terms(v_i, w_s, L_d, cs, ss, cij, sin_ijr, es1, es2, es3, d, k1, k2, k3)
    Ls = L_d
    if avoid == AVOID_PAPER or avoid == AVOID_SHIFTED:
        vc0, vc1, Ls, cs, ss, es1, es2, es3 = _avoid_printed(
            ob, o, st, B, P, I, e, k, fresh, root, L, psi, L_d, psi_d, v_i, w_s, w, th_ij, cij, sij, sin_ijr, e3,
            vc0, vc1)
    elif avoid == AVOID_STABILISED:
        vc0, vc1, Ls, cs, ss, es1, es2, es3 = _avoid_stabilised(
            ob, o, st, B, P, I, e, k, fresh, root, L, psi, L_d, psi_d, v, w, v_i, w_s, th_ij, cij, sin_ijr, e3,
            lead_raw)
    # ---- v_c_dot (analytic, v_i_dot = 0) and (8)
    vcd0, vcd1, dth_jr = laws.follower_velocity_rate_terms(v, w, v_i, w_s, Ls, cs, ss, cij, sij, sin_ijr,
                                                           math.cos(th_ijr), es1, es2, d, k1, k2, k3)
    en0 = es1
    en1 = es2
    en2 = es3
    c3 = s3 = lde1 = lde2 = lde3 = 0.0
    if root:  # ---- leader (32)-(33)
        (vc0, vc1, vcd0, vcd1, en0, en1, en2, c3, s3, lde1, lde2, lde3) = _leader_command(ob, o, P, v, w)
    vc0, vc1 = _command_filter(vc0, vc1, ob, o, st, P, I, root, B[e, k])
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
    div = I[I_DIV_DT2] != 0
    vcdd0 = laws.backward_difference_terms(vc0, p10, p20, dt, div)
    vcdd1 = laws.backward_difference_terms(vc1, p11, p21, dt, div)
    if root and I[I_LEADER_ANALYTIC] != 0:
        vr = ob[o[F_REF_VELOCITY]]
        vcdd0, vcdd1 = laws.leader_velocity_second_rate_terms(
            w, vr, ob[o[F_REF_ACCELERATION]], ob[o[F_REF_ACCELERATION] + 1], ob[o[F_REF_JERK]], ob[o[F_REF_JERK] + 1],
            en1, c3, s3, lde1, lde2, lde3, P[P_LK1], P[P_LK2], P[P_LK3])
    st[i2] = p10
    st[i2 + 1] = p11
    st[i1] = vc0
    st[i1 + 1] = vc1
    st[I[I_STHJR]] = th if root else wrap_angle(th_jr + dt * dth_jr)
    return vc0, vc1, vcd0, vcd1, vcdd0, vcdd1, en0, en1, en2


@_jit
def _nn_forward(ob, o, st, I, root, x, sig, vc0, vc1, vcd0, vcd1, vcdd0, vcdd1, en0, en1, en2):
    """NN of eq. (19): input ``x = [1, v_c, v̇_c, v̈_c, θ, v̄_i, τ_i, θ_i, e]`` (leader: ``[1, v_c, v̇_c,
    v̈_c, θ, v̄]``, zero padded), ``σ = sigmoid(Vᵀx)`` into ``sig`` (the sum over the inputs in order,
    as ``laws.nn_hidden``), returns ``f̂ = Ŵᵀσ`` as ``(f1, f2)``."""
    Nh = I[I_NH]
    iv = I[I_SV]
    iw = I[I_SW]
    (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], x[13], x[14],
     x[15]) = _steps.nn_input_terms(root, vc0, vc1, vcd0, vcd1, vcdd0, vcdd1, ob[o[F_THETA]], ob[o[F_V]],
                                    ob[o[F_OMEGA]], ob[o[F_LEADER_V]], ob[o[F_LEADER_OMEGA]], ob[o[F_LEADER_TAU]],
                                    ob[o[F_LEADER_TAU] + 1], ob[o[F_LEADER_THETA]], en0, en1, en2)
    x0 = x[0]
    for h in range(Nh):
        sig[h] = st[iv + h] * x0
    for a in range(1, N_IN):
        xa = x[a]
        va = iv + a * Nh
        for h in range(Nh):
            sig[h] = sig[h] + st[va + h] * xa
    for h in range(Nh):
        sig[h] = laws.nn_hidden_terms(sig[h])  # (19)
    f0 = st[iw] * sig[0]
    f1 = st[iw + 1] * sig[0]
    for h in range(1, Nh):
        f0 = f0 + st[iw + 2 * h] * sig[h]
        f1 = f1 + st[iw + 2 * h + 1] * sig[h]
    return f0, f1


@_jit
def _weight_rate(st, P, I, sig, Wd, ec_0, ec_1):
    """Tuning law (31) ``Ŵ̇ = F σ e_cᵀ`` into ``Wd`` (``(2 N_h,)``, row-major ``(N_h, 2)``), with the
    opt-in sigma-/e-modification ``- F (σ_mod + κ_e ‖e_c‖) Ŵ``: ``laws.nn_weight_rate_terms`` per hidden
    unit; returns ``‖e_c‖``."""
    Nh = I[I_NH]
    iw = I[I_SW]
    F = P[P_F]
    sm = P[P_SIGMA_MOD]
    ke = P[P_KAPPA_E]
    leak_on = I[I_LEAK] != 0
    ec_norm = math.sqrt(ec_0 * ec_0 + ec_1 * ec_1)
    for h in range(Nh):
        Wd[2 * h], Wd[2 * h + 1] = laws.nn_weight_rate_terms(sig[h], ec_0, ec_1, st[iw + 2 * h], st[iw + 2 * h + 1],
                                                             F, sm, ke, ec_norm, leak_on)
    return ec_norm


@_jit
def _held(tau0, tau1, P, I):
    """Anti-windup (not in the paper): hold the integral states while a wheel torque exceeds its bound."""
    return I[I_ANTIWINDUP] != 0 and laws.torque_saturated_terms(tau0, tau1, P[P_HI0], P[P_HI1])


@_jit
def _euler_weights(st, I, Wd, dt):
    """Forward-Euler step of (31): ``Ŵ += Δt Ŵ̇`` (``laws.nn_weight_step_terms`` per entry)."""
    iw = I[I_SW]
    for j in range(2 * I[I_NH]):
        st[iw + j] = laws.nn_weight_step_terms(st[iw + j], Wd[j], dt)


@_jit
def _rise_gains(st, P, I, Wd, ec_norm, en0, en1, en2):
    """``α(t)`` of Section IV (or ``α0``) and ``β1(t)`` of (30); returns ``(α, β1)``."""
    Nh = I[I_NH]
    iw = I[I_SW]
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
    if I[I_ALPHA_PRINTED] != 0:
        alpha = laws.alpha_terms(ec_norm, e_norm, W_term, P[P_F], math.sqrt(Nh), P[P_BETA2], P[P_ALPHA0],
                                 P[P_KW], P[P_KE], P[P_KWE], P[P_KEC])
    else:
        alpha = P[P_ALPHA0]
    beta1 = laws.beta1_terms(W_norm, e_norm, ec_norm, P[P_KBETA], P[P_KW], P[P_KE], P[P_KWE], P[P_KEC],
                             I[I_HAS_B1MAX] != 0, P[P_B1MAX])
    return alpha, beta1


@_jit
def _rise_torque(st, P, I, Wd, k_s, f0, f1, ec_0, ec_1, ec_norm, en0, en1, en2):
    """NN/RISE torque (20)-(21): ``τ̄ = f̂ + μ``, ``μ = (k_s+1)(e_c - e_c(0)) + ∫`` (``laws.rise_feedback_terms``,
    ``laws.rise_torque_terms`` per entry); the integral (``laws.rise_integral_terms``) and ``Ŵ`` stepped
    (forward Euler) unless held (anti-windup). Returns the wheel torques ``(τ_R, τ_L)``."""
    dt = P[P_DT]
    alpha, beta1 = _rise_gains(st, P, I, Wd, ec_norm, en0, en1, en2)
    i0 = I[I_SEC0]
    ir = I[I_SRISE]
    mu0 = laws.rise_feedback_terms(ec_0, st[i0], st[ir], k_s)
    mu1 = laws.rise_feedback_terms(ec_1, st[i0 + 1], st[ir + 1], k_s)
    tau0, tau1 = laws.wheel_torque_terms(laws.rise_torque_terms(f0, mu0), laws.rise_torque_terms(f1, mu1), P[P_R],
                                         P[P_RW])
    if not _held(tau0, tau1, P, I):
        has_phi = I[I_HAS_PHI] != 0  # boundary layer sat(e_c / phi) instead of sgn
        b2 = P[P_BETA2]
        phi = P[P_PHI]
        st[ir] = laws.rise_integral_terms(st[ir], ec_0, alpha, beta1, b2, k_s, dt, has_phi, phi)  # (21)
        st[ir + 1] = laws.rise_integral_terms(st[ir + 1], ec_1, alpha, beta1, b2, k_s, dt, has_phi, phi)
        _euler_weights(st, I, Wd, dt)
    st[I[I_SALPHA]] = alpha
    st[I[I_SBETA1]] = beta1
    return tau0, tau1


@_jit
def _computed_torque(P, pr, v, w, vc0, vc1, vcd0, vcd1, ec_0, ec_1):
    """Computed torque with the true model (not in the paper): ``τ̄ = M̄ (v̇_c + K e_c) + V̄m v_c + F̄(v̄)``
    (``laws.computed_torque_terms``) with ``M̄ = diag(m, m22)``, ``V̄m = m a ω [[0, -1], [1, 0]]`` (as
    ``dynamics.coriolis_coefficient``) and the friction ``dynamics.friction_terms``."""
    m = P[pr + R_M]
    cc = _dynamics.coriolis_coefficient(w, m, P[pr + R_A])
    mu = pr + R_MU
    fr0, fr1 = _dynamics.friction_terms(v, w, P[mu], P[mu + 1], P[mu + 2], P[mu + 3])
    Kct = P[P_KCT]
    t1, t2 = laws.computed_torque_terms(m, 0.0, 0.0, P[pr + R_M22], 0.0, -cc, cc, 0.0, fr0, fr1, vc0, vc1, vcd0, vcd1,
                                        ec_0, ec_1, Kct, Kct)
    return laws.wheel_torque_terms(t1, t2, P[P_R], P[P_RW])


@_jit
def _sample(obs, S, B, P, I, e, k, fresh, x, sig, Wd):
    """One control sample of robot ``k`` in environment ``e``; returns the un-clipped ``(u0, u1)``:
    :func:`_kinematic_loop` (steps 1-3), then the variant's torque law (steps 4-6)."""
    o = I[I_OBS:]
    ob = obs[e, k]
    st = S[e, k]
    pr = P_ROBOT + N_R * k
    root = P[pr + R_ROOT] != 0.0
    lead_raw = 0.0
    if I[I_KNN] != 0 and I[I_KNN_COMP] != 0 and not root:
        lead_raw = _leaders_deviation(obs[e], o, P, I, k)
    vc0, vc1, vcd0, vcd1, vcdd0, vcdd1, en0, en1, en2 = _kinematic_loop(ob, o, st, B, P, I, e, k, fresh, root,
                                                                        lead_raw)
    v = ob[o[F_V]]
    w = ob[o[F_OMEGA]]
    # ---- velocity tracking error (11)/(34)
    ec_0, ec_1 = laws.velocity_tracking_error_terms(vc0, vc1, v, w)
    i0 = I[I_SEC0]
    if fresh:
        st[i0] = ec_0
        st[i0 + 1] = ec_1
    if I[I_VELMODE] != 0:
        return vc0, vc1
    policy = I[I_POLICY]
    if policy == POLICY_CT:
        return _computed_torque(P, pr, v, w, vc0, vc1, vcd0, vcd1, ec_0, ec_1)
    f0, f1 = _nn_forward(ob, o, st, I, root, x, sig, vc0, vc1, vcd0, vcd1, vcdd0, vcdd1, en0, en1, en2)
    ec_norm = _weight_rate(st, P, I, sig, Wd, ec_0, ec_1)
    k_s = P[pr + R_KS]
    if policy == POLICY_NN:  # the comparison controller of [15]: tau_bar = f_hat + (k_s + 1) e_c
        tau0, tau1 = laws.wheel_torque_terms(laws.nn_comparison_torque_terms(f0, ec_0, k_s),
                                             laws.nn_comparison_torque_terms(f1, ec_1, k_s), P[P_R], P[P_RW])
        if not _held(tau0, tau1, P, I):
            _euler_weights(st, I, Wd, P[P_DT])
        return tau0, tau1
    return _rise_torque(st, P, I, Wd, k_s, f0, f1, ec_0, ec_1, ec_norm, en0, en1, en2)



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
def sample_env(obs, S, B, P, I, out, e):
    """One control sample of environment ``e``: the float32 actions ``out[e] (K, 2)`` of the policy's ``K``
    robots from their observations ``obs[e] (K, D)``, the packed state ``S``, ``B`` updated in place
    (``P``, ``I``: :func:`pack_params`); what :func:`step_batch` runs per environment, and what a fused
    rollout (:mod:`rise_formation_env.bench.rollout`) calls inside its compiled loop."""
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
        sample_env(obs, S, B, P, I, out, e)


if HAVE_NUMBA:
    @cached_njit(depends=_DEPENDS, error_model="numpy", parallel=True)
    def _step_parallel(obs, S, B, P, I, out):
        for e in prange(obs.shape[0]):
            sample_env(obs, S, B, P, I, out, e)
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
    sample_env(obs, S, B, P, I, out.reshape((1, K, 2)), 0)
    return True


def step_batch(obs: np.ndarray, S: np.ndarray, B: np.ndarray, P: np.ndarray, I: np.ndarray,
               out: np.ndarray, parallel: bool = False) -> np.ndarray:
    """One control sample for every environment: writes ``out (E, K, 2)`` float32, updates ``S``, ``B``.

    ``obs``: ``(E, K, obs_dim)`` float64 (C-contiguous); ``S``, ``B``: the packed state of
    :meth:`PolicyKernel.allocate`; ``P``, ``I``: :func:`pack_params`. ``parallel``: the
    ``prange`` variant (bit-identical results).
    """
    run_variant(parallel, _step_parallel, _step_serial, obs, S, B, P, I, out)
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
        self._tuner = VariantTuner() if E * K >= PARALLEL_MIN_ROBOTS else None

    @staticmethod
    def state_names(policy: Any) -> tuple[str, ...]:
        """Names of ``policy``'s attributes that are views into :attr:`S` / :attr:`B`."""
        skip = policy.name != "nn_rise" or policy.velocity_mode  # only nn_rise's torque law sets them
        names = tuple(n for n, _s, _w, _d in _STATE if not (skip and n in ("last_alpha", "last_beta1")))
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
        for j, (name, _suffix, width, _doc) in enumerate(_STATE):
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
            ran = run_variant(par, _step_parallel, _step_serial, obs, self.S, self.B, self.P, self.I, out)
            tuner.record(ran, time.perf_counter() - t0)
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
