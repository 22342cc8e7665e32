"""The paper's control laws, one pure function per equation.

Every function is vectorised numpy over arbitrary leading batch dimensions:
scalar quantities are ``(...)`` arrays, vectors carry their components in the
last axis (``(..., 2)`` for velocities/torques, ``(..., 3)`` for the kinematic
error ``e``). There is no loop over robots or environments and no matmul /
einsum: the 2x2 algebra is written out and the one reduction over the NN
input axis is accumulated term by term (so results are bit-identical whatever
the batch size, docs/CONVENTIONS.md).

Equation numbers refer to Dierks & Jagannathan, "Neural Network Control of
Mobile Robot Formations Using RISE Feedback", IEEE TSMC-B 39(2), 2009. The
geometry shared with the environment -- the kinematic error (7), the
reference-heading rate (8) and ``wrap_angle`` -- is imported from
:mod:`rise_formation_env.sim.formation`, never re-implemented here.

The velocity-tracking torque laws ((11), (19)-(21), (30), (31), [15], computed torque: the
``*_terms`` cores of the "Torque (inner) loop" below) are defined in
:mod:`rise_formation_env.sim.tracking_laws`, because the simulator's torque inner loop of
``action.mode: velocity`` runs them too, and are re-exported here (the same objects).

One definition for both backends: the arithmetic of each law lives in a
``*_terms`` function written with :func:`~rise_formation_env.sim.elementwise.jitable` (components as
separate arguments and return values, branches as :func:`~rise_formation_env.sim.elementwise.select`):
plain Python that the array functions below call on numpy arrays and that
numba compiles into the scalar control-sample kernel (:mod:`.sample_kernel`). The
array functions only stack components into ``(..., 2)``/``(..., 3)``.
``tests/test_law_equations.py`` compares each law's scalar, array and compiled
calls.

Contents
--------
Cores (``*_terms``)
    :func:`follower_velocity_terms` (10), :func:`follower_velocity_rate_terms`
    ((8)-(10)), :func:`leader_velocity_terms` (33),
    :func:`leader_velocity_rate_terms` ((32)-(33)),
    :func:`leader_velocity_second_rate_terms`, :func:`backward_difference_terms`
    (18), :func:`wheel_torque_terms`, :func:`beta1_terms` (30),
    :func:`alpha_terms` (Section IV); NN and torque laws (element-wise per hidden
    unit / per entry of ``e_c``; the sums over inputs and hidden units stay with
    the callers, term by term in the same order): :func:`nn_hidden_terms` (19),
    :func:`nn_weight_rate_terms` (31), :func:`nn_weight_step_terms`,
    :func:`velocity_tracking_error_terms` (11)/(34), :func:`torque_saturated_terms`
    (anti-windup), :func:`rise_sign_terms`, :func:`rise_integrand_terms`,
    :func:`rise_integral_terms`, :func:`rise_feedback_terms` (21),
    :func:`rise_torque_terms` (20), :func:`nn_comparison_torque_terms`,
    :func:`computed_torque_terms`; avoidance: :func:`avoidance_side_terms`,
    :func:`shifted_setpoint_terms` (37), :func:`setpoint_rate_terms` (41),
    :func:`setpoint_motion_terms` (44), :func:`avoidance_drift_terms` (45),
    :func:`avoidance_integral_terms`, :func:`avoidance_velocity_terms` (46),
    and the stabilised variant's :func:`edge_point_terms` ...
    :func:`safe_speed_bound_terms`.
Kinematic (outer) loop
    :func:`follower_error_rate` (9), :func:`follower_control_velocity` (10),
    :func:`follower_control_velocity_rate` (``v̇_c`` from (9)-(10), ``v̇_i = 0``),
    :func:`second_backward_difference` (18), :func:`velocity_tracking_error`
    (11)/(34), :func:`leader_error_rate` (32), :func:`leader_control_velocity`
    (33), :func:`leader_control_velocity_rate`,
    :func:`leader_control_velocity_second_rate`.
Torque (inner) loop
    :func:`sigmoid`, :func:`nn_hidden` / :func:`nn_output` (19),
    :func:`nn_weight_rate` (31, opt-in sigma-/e-modification),
    :func:`rise_sign`, :func:`rise_integrand`, :func:`rise_integral_step`,
    :func:`rise_feedback` (21), :func:`rise_torque` (20)/(35),
    :func:`beta1_gain` (30), :func:`alpha_gain` (Section IV),
    :func:`nn_comparison_torque` (the controller of [15]),
    :func:`computed_torque` (true-model reference, not in the paper).
Obstacle avoidance (Section III)
    :func:`avoidance_side`, :func:`shifted_setpoint` (37),
    :func:`avoidance_error` (38), :func:`distance_rate_estimate` (``ŝ̇``),
    :func:`setpoint_rate` (41), :func:`setpoint_motion` (44, ``Ĵ``),
    :func:`avoidance_drift` (45, ``H``; ``E = diag(1, d)``),
    :func:`avoidance_integral_step`, :func:`avoidance_control_velocity` (46).
Stabilised obstacle avoidance (not in the paper; replaces (37), (41), (44)
and (46) in ``avoidance="stabilised"``, see each docstring)
    :func:`edge_point_leader_frame`, :func:`body_point_velocity`,
    :func:`formation_relative_velocity`, :func:`lowpass_step`,
    :func:`predicted_distance`, :func:`smoothstep`, :func:`threat_level`,
    :func:`passing_side`, :func:`keep_side`, :func:`lateral_shift_step`,
    :func:`laterally_shifted_setpoint`, :func:`saturate_position_error`,
    :func:`safe_velocity_projection`, :func:`safe_speed_limit`.
Actuation
    :func:`wheel_torques` (``τ = B̄⁻¹ τ̄``).
"""

from __future__ import annotations

import numpy as np

from ..sim.formation import kinematic_error, reference_heading_rate_terms, wrap_angle

from ..sim.elementwise import clip, jitable, maximum, minimum, select, sign, smoothstep as _smoothstep_s, wrap_angle as _wrap
# the velocity-tracking torque laws live in the simulator layer (the env's torque inner loop runs them too);
# re-exported here, the same objects (one definition)
from ..sim.tracking_laws import (  # noqa: F401  (re-exported)
    alpha_terms,
    beta1_terms,
    computed_torque_terms,
    nn_comparison_torque_terms,
    nn_hidden_terms,
    nn_weight_rate_terms,
    nn_weight_step_terms,
    rise_feedback_terms,
    rise_integral_terms,
    rise_integrand_terms,
    rise_sign_terms,
    rise_torque_terms,
    torque_saturated_terms,
    velocity_tracking_error_terms,
)

__all__ = [
    "stack2",
    "follower_velocity_terms",
    "follower_error_rate_terms",
    "follower_velocity_rate_terms",
    "leader_velocity_terms",
    "leader_velocity_rate_terms",
    "leader_velocity_second_rate_terms",
    "backward_difference_terms",
    "wheel_torque_terms",
    "beta1_terms",
    "alpha_terms",
    "follower_error_rate",
    "follower_control_velocity",
    "follower_control_velocity_rate",
    "second_backward_difference",
    "velocity_tracking_error",
    "leader_error_rate",
    "leader_control_velocity",
    "leader_control_velocity_rate",
    "leader_control_velocity_second_rate",
    "nn_hidden_terms",
    "nn_weight_rate_terms",
    "nn_weight_step_terms",
    "velocity_tracking_error_terms",
    "torque_saturated_terms",
    "rise_sign_terms",
    "rise_integrand_terms",
    "rise_integral_terms",
    "rise_feedback_terms",
    "rise_torque_terms",
    "nn_comparison_torque_terms",
    "computed_torque_terms",
    "sigmoid",
    "nn_hidden",
    "nn_output",
    "nn_weight_rate",
    "rise_sign",
    "rise_integrand",
    "rise_integral_step",
    "rise_feedback",
    "rise_torque",
    "beta1_gain",
    "alpha_gain",
    "nn_comparison_torque",
    "computed_torque",
    "avoidance_side",
    "shifted_setpoint",
    "avoidance_error",
    "distance_rate_estimate",
    "setpoint_rate",
    "setpoint_motion",
    "avoidance_drift",
    "avoidance_integral_step",
    "avoidance_control_velocity",
    "edge_point_leader_frame",
    "body_point_velocity",
    "formation_relative_velocity",
    "lowpass_step",
    "predicted_distance",
    "smoothstep",
    "threat_level",
    "passing_side",
    "keep_side",
    "lateral_shift_step",
    "laterally_shifted_setpoint",
    "safe_velocity_projection",
    "sensed_point_terms",
    "lateral_deviation_terms",
    "saturate_position_error",
    "safe_speed_limit",
    "wheel_torques",
    "vector_norm",
    "frobenius_norm",
]

ArrayLike = np.ndarray | float


def stack2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two components ``a``, ``b`` (broadcastable shapes ``(...)``) as one array ``(..., 2)``: how the
    array form of a law returns the pair its ``*_terms`` core computes (e.g. ``(v_c, omega_c)``)."""
    a, b = np.broadcast_arrays(a, b)
    return np.stack((a, b), axis=-1)


# ---------------------------------------------------------------------------
# Scalar-or-array cores (one definition for numpy and the compiled kernel)
# ---------------------------------------------------------------------------
#
# Each ``*_terms`` function below is a law written once with :func:`~rise_formation_env.sim.elementwise.jitable`:
# called with numpy arrays (any broadcastable shapes ``(...)``) it is the
# numpy reference used by the array functions further down (which stack its
# components into ``(..., 2)``/``(..., 3)``); numba compiles the same function
# for scalars inside :mod:`.sample_kernel`. Components are separate arguments and
# separate return values; the trigonometric terms are passed in when the caller
# shares them between laws.


@jitable
def follower_velocity_terms(v_i, omega_i, L_d, c, s, cos_ij, sin_ijr, e1, e2, e3, d, k1, k2, k3):
    """Follower control velocity of eq. (10), component form.

    ``v_c1 = v_i cos θ_ij + k1 e1 - ω_i L_d s``,
    ``v_c2 = (ω_i L_d c + v_i sin θ_ijr + k2 e2 + k3 e3) / d`` with
    ``c, s = cos, sin(Ψ_d + θ_ij)``, ``cos_ij = cos θ_ij``, ``sin_ijr = sin(wrap θ_ijr)``.
    All arguments scalars or broadcastable ``(...)`` arrays; returns ``(v_c1, v_c2)``.
    """
    vc1 = v_i * cos_ij + k1 * e1 - omega_i * L_d * s
    vc2 = (omega_i * L_d * c + v_i * sin_ijr + k2 * e2 + k3 * e3) / d
    return vc1, vc2


@jitable
def follower_error_rate_terms(v_j, omega_j, v_i, omega_i, L_d, c, s, cos_ij, sin_ij, sin_ijr, e1, e2, d, k2):
    """Formation error dynamics ``ė`` of eq. (9) with ``θ̇_jr`` of eq. (8), component form.

    ``ė1 = -v_j + v_i cos θ_ij + ω_j e2 - ω_i L_d s``, ``ė2 = -ω_j e1 + v_i sin θ_ij - d ω_j + ω_i L_d c``,
    ``ė3 = θ̇_jr - ω_j``, ``θ̇_jr = (ω_i L_d c + v_i sin θ_ijr + k2 e2) / d``
    with ``c, s = cos, sin(Ψ_d + θ_ij)``.
    Scalars or broadcastable ``(...)``; returns ``(ė1, ė2, ė3, θ̇_jr)``.
    """
    dth_jr = reference_heading_rate_terms(v_i, omega_i, L_d, c, sin_ijr, e2, d, k2)  # (8), formation.py
    de1 = -v_j + v_i * cos_ij + omega_j * e2 - omega_i * L_d * s
    de2 = -omega_j * e1 + v_i * sin_ij - d * omega_j + omega_i * L_d * c
    return de1, de2, dth_jr - omega_j, dth_jr


@jitable
def follower_velocity_rate_terms(v_j, omega_j, v_i, omega_i, L_d, c, s, cos_ij, sin_ij, sin_ijr, cos_ijr,
                                 e1, e2, d, k1, k2, k3):
    """``θ̇_jr`` of eq. (8), ``ė`` of eq. (9) and ``v̇_c`` of (10) under ``v̇_i = ω̇_i = 0``, component form.

    ``θ̇_jr = (ω_i L_d c + v_i sin θ_ijr + k2 e2) / d`` (8);
    ``ė1 = -v_j + v_i cos θ_ij + ω_j e2 - ω_i L_d s``,
    ``ė2 = -ω_j e1 + v_i sin θ_ij - d ω_j + ω_i L_d c``, ``ė3 = θ̇_jr - ω_j`` (9);
    ``v̇_c1 = -(v_i sin θ_ij + ω_i L_d c) θ̇_ij + k1 ė1``,
    ``v̇_c2 = (-ω_i L_d s θ̇_ij + v_i cos θ_ijr θ̇_ijr + k2 ė2 + k3 ė3) / d``
    with ``θ̇_ij = ω_i - ω_j``, ``θ̇_ijr = ω_i - θ̇_jr``; ``c, s = cos, sin(Ψ_d + θ_ij)``.
    Scalars or broadcastable ``(...)``; returns ``(v̇_c1, v̇_c2, θ̇_jr)``.
    """
    de1, de2, de3, dth_jr = follower_error_rate_terms(v_j, omega_j, v_i, omega_i, L_d, c, s, cos_ij, sin_ij, sin_ijr,
                                                      e1, e2, d, k2)
    dth_ij = omega_i - omega_j
    dth_ijr = omega_i - (de3 + omega_j)
    dvc1 = -(v_i * sin_ij + omega_i * L_d * c) * dth_ij + k1 * de1
    dvc2 = (-omega_i * L_d * s * dth_ij + v_i * cos_ijr * dth_ijr + k2 * de2 + k3 * de3) / d
    return dvc1, dvc2, dth_jr


@jitable
def leader_velocity_terms(v_r, omega_r, e1, e2, c3, s3, k1, k2, k3):
    """Leader control velocity of eq. (33), component form (``c3, s3 = cos, sin e3``).

    ``v_c1 = v_r cos e3 + k1 e1``, ``v_c2 = ω_r + k2 v_r e2 + k3 k2 sin e3``.
    Scalars or broadcastable ``(...)``; returns ``(v_c1, v_c2)``.
    """
    return v_r * c3 + k1 * e1, omega_r + k2 * v_r * e2 + k3 * k2 * s3


@jitable
def leader_velocity_rate_terms(v, omega, v_r, omega_r, dv_r, domega_r, e1, e2, c3, s3, k1, k2, k3):
    """``ė_i`` of eq. (32) and the derivative of (33) along it, component form.

    ``ė1 = -v + v_r cos e3 + ω e2``, ``ė2 = -ω e1 + v_r sin e3``, ``ė3 = ω_r - ω``;
    ``v̇_c1 = v̇_r cos e3 - v_r sin e3 ė3 + k1 ė1``,
    ``v̇_c2 = ω̇_r + k2 (v̇_r e2 + v_r ė2) + k3 k2 cos e3 ė3``.
    Returns ``(v̇_c1, v̇_c2, ė1, ė2, ė3)``.
    """
    de1 = -v + v_r * c3 + omega * e2
    de2 = -omega * e1 + v_r * s3
    de3 = omega_r - omega
    dvc1 = dv_r * c3 - v_r * s3 * de3 + k1 * de1
    dvc2 = domega_r + k2 * (dv_r * e2 + v_r * de2) + k3 * k2 * c3 * de3
    return dvc1, dvc2, de1, de2, de3


@jitable
def leader_velocity_second_rate_terms(omega, v_r, dv_r, domega_r, ddv_r, ddomega_r, e2, c3, s3, de1, de2, de3,
                                      k1, k2, k3):
    """``v̈_ic`` of eq. (33) under ``v̇ = ω̇ = 0`` (Section II-D), component form.

    ``ë1 = v̇_r cos e3 - v_r sin e3 ė3 + ω ė2``, ``ë2 = -ω ė1 + v̇_r sin e3 + v_r cos e3 ė3``,
    ``ë3 = ω̇_r``;
    ``v̈_c1 = v̈_r cos e3 - 2 v̇_r sin e3 ė3 - v_r (cos e3 ė3² + sin e3 ë3) + k1 ë1``,
    ``v̈_c2 = ω̈_r + k2 (v̈_r e2 + 2 v̇_r ė2 + v_r ë2) + k3 k2 (cos e3 ë3 - sin e3 ė3²)``
    (``ė`` from :func:`leader_velocity_rate_terms`). Returns ``(v̈_c1, v̈_c2)``.
    """
    dde1 = dv_r * c3 - v_r * s3 * de3 + omega * de2
    dde2 = -omega * de1 + dv_r * s3 + v_r * c3 * de3
    dde3 = domega_r
    ddvc1 = ddv_r * c3 - 2.0 * dv_r * s3 * de3 - v_r * (c3 * de3 * de3 + s3 * dde3) + k1 * dde1
    ddvc2 = ddomega_r + k2 * (ddv_r * e2 + 2.0 * dv_r * de2 + v_r * dde2) + k3 * k2 * (c3 * dde3 - s3 * de3 * de3)
    return ddvc1, ddvc2


@jitable
def backward_difference_terms(x, x_prev, x_prev2, dt, divide_by_dt2):
    """Second-order backward difference of eq. (18), one component: ``x - 2 x_prev + x_prev2``,
    divided by ``dt²`` if ``divide_by_dt2`` (a Python/numba bool). Scalars or ``(...)``."""
    out = x - 2.0 * x_prev + x_prev2
    if divide_by_dt2:
        out = out / (dt * dt)
    return out


from ..sim.dynamics import point_velocity as _point_velocity  # noqa: E402  (eq. 2, defined once)
from ..sim.dynamics import wheel_torque_pair as _wheel_torque_pair  # noqa: E402  (B^-1, defined once)


@jitable
def wheel_torque_terms(tb1, tb2, R, r):
    """Wheel torques ``τ = B̄⁻¹ τ̄`` for ``B̄ = (1/r) [[1, 1], [R, -R]]``, component form:
    ``τ_R = (r/2)(τ̄1 + τ̄2/R)``, ``τ_L = (r/2)(τ̄1 - τ̄2/R)`` -- :func:`rise_formation_env.sim.dynamics.wheel_torque_pair`
    (the plant's inverse of (3)'s ``B̄``, one definition). Scalars or ``(...)``; returns ``(τ_R, τ_L)``."""
    return _wheel_torque_pair(tb1, tb2, R, r)


# beta1_terms (30), alpha_terms (Section IV): sim/tracking_laws.py (imported above)


# ---------------------------------------------------------------------------
# Scalar-or-array cores of the obstacle avoidance (Section III and the stabilised variant)
# ---------------------------------------------------------------------------
# As the cores above: written once (jitable), called on arrays by the functions below and on
# scalars by the compiled kernel. Branches are :func:`~rise_formation_env.sim.elementwise.select`; ``capped``/``has_*`` are
# Python/numba bools.


@jitable
def avoidance_side_terms(theta_js, psi_d, prev_side, hysteresis):
    """Side choice ``sgn(θ_js Ψ_d)`` of eq. (37); with ``hysteresis > 0`` (rad) the previous side is kept
    while ``|θ_js| <= hysteresis``, and a new encounter with ``θ_js Ψ_d == 0`` picks ``sgn(Ψ_d)`` (or +1).
    Scalars or ``(...)``."""
    raw = sign(theta_js * psi_d)
    sp = sign(psi_d)
    fresh = select(raw != 0.0, raw, select(sp != 0.0, sp, 1.0))
    keep = (abs(theta_js) <= hysteresis) & (prev_side != 0.0)
    return select(hysteresis <= 0.0, raw, select(keep, prev_side, fresh))


@jitable
def shifted_setpoint_terms(L_d, psi_d, s, side, s_d, K_L, K_psi, capped, shift_max):
    """Eq. (37): ``L_d(t) = L_d - K_L g side``, ``Ψ_d(t) = Ψ_d + K_Ψ g ξ``, ``ξ = sgn(Ψ_d) side``,
    ``g = ½ (1/s - 1/s_d)²`` while ``s < s_d`` (else 0), ``min(g, shift_max)`` if ``capped``.
    Returns ``(L_d(t), Ψ_d(t), ξ)``."""
    g = select(s < s_d, 1.0 / s - 1.0 / s_d, 0.0)
    g2 = 0.5 * g * g
    if capped:
        g2 = minimum(g2, shift_max)
    xi = sign(psi_d) * side
    return L_d - K_L * g2 * side, psi_d + K_psi * g2 * xi, xi


@jitable
def setpoint_rate_terms(s, s_dot, psi_d, side, s_d, K_L, K_psi, capped, shift_max):
    """Eq. (41): ``(L̇_d, Ψ̇_d) = (side K_L, -ξ K_Ψ) h ŝ̇ / s²``, ``h = 1/s - 1/s_d``, while the shift
    of (37) is live (``s < s_d`` and, if ``capped``, below the cap); else 0."""
    h = 1.0 / s - 1.0 / s_d
    live = s < s_d
    if capped:
        live = live & (0.5 * h * h < shift_max)
    g = select(live, h * s_dot / (s * s), 0.0)
    xi = sign(psi_d) * side
    return side * K_L * g, -xi * K_psi * g


@jitable
def setpoint_motion_terms(L_dt, c, s, dL_d, dpsi_d):
    """``Ĵ`` of eq. (44) (``c, s = cos, sin(Ψ_d(t) + θ_ij)``): ``(L̇ c - Ψ̇ L s, L̇ s + Ψ̇ L c)``."""
    return dL_d * c - dpsi_d * L_dt * s, dL_d * s + dpsi_d * L_dt * c


@jitable
def avoidance_drift_terms(v_i, omega_i, omega_j, L_dt, c, s, cos_ij, sin_ij, e_o1, e_o2):
    """``H`` of eq. (45): ``(v_i cos θ_ij - ω_i L_d(t) s + e_o2 ω_j, v_i sin θ_ij + ω_i L_d(t) c - e_o1 ω_j)``."""
    return (v_i * cos_ij - omega_i * L_dt * s + e_o2 * omega_j,
            v_i * sin_ij + omega_i * L_dt * c - e_o1 * omega_j)


@jitable
def avoidance_integral_terms(integral, e_o, dt, G, kappa, beta_o):
    """Forward-Euler step of the integral of eq. (46), one component: ``I + Δt (G κ e_o + β_o sgn e_o)``."""
    return integral + dt * (G * kappa * e_o + beta_o * sign(e_o))


@jitable
def avoidance_velocity_terms(H1, H2, J1, J2, e_o1, e_o2, I1, I2, d, G, kappa):
    """Eq. (46): ``v_co = E⁻¹ (H + Ĵ + (G + κ) e_o + I)``, ``E = diag(1, d)``; returns ``(v_co1, v_co2)``."""
    u1 = H1 + J1 + (G + kappa) * e_o1 + I1
    u2 = H2 + J2 + (G + kappa) * e_o2 + I2
    return u1, u2 / d


@jitable
def edge_point_terms(s, theta_js, theta_ij):
    """Nearest edge point in leader-aligned axes: ``s (cos φ, sin φ)``, ``φ = wrap(θ_js - θ_ij)``."""
    phi = _wrap(theta_js - theta_ij)
    return s * np.cos(phi), s * np.sin(phi)


@jitable
def formation_relative_velocity_terms(px, py, px_prev, py_prev, dt, omega_i, u1, u2, v_i):
    """Edge-point velocity relative to the formation: ``(p - p_prev)/Δt + ω_i × p + u_j - (v_i, 0)``."""
    return ((px - px_prev) / dt + (-omega_i * py) + u1 - v_i,
            (py - py_prev) / dt + omega_i * px + u2 - 0.0 * v_i)


@jitable
def lowpass_terms(x_f, x, dt, tau):
    """First-order low pass, exact discretisation: ``x_f + (1 - exp(-Δt/τ)) (x - x_f)``."""
    a = 1.0 - np.exp(-dt / tau)
    return x_f + a * (x - x_f)


@jitable
def predicted_distance_terms(px, py, vx, vy, horizon):
    """Least distance over ``[0, T_p]`` at constant relative velocity: ``|p + ṗ τ*|``,
    ``τ* = clip(-p·ṗ / |ṗ|², 0, T_p)``."""
    vv = vx * vx + vy * vy
    tau = clip(-(px * vx + py * vy) / select(vv > 0.0, vv, 1.0), 0.0, horizon)
    qx = px + vx * tau
    qy = py + vy * tau
    return np.sqrt(qx * qx + qy * qy)


@jitable
def threat_level_terms(s_p, s_on, s_full):
    """``λ = S((s_on - s_p)/(s_on - s_full))`` (:func:`rise_formation_env.sim.elementwise.smoothstep`; :func:`smoothstep` below is it)."""
    return _smoothstep_s((s_on - s_p) / (s_on - s_full))


@jitable
def passing_side_terms(py, psi_d, tie):
    """``-sgn(p_y)``, or ``sgn(Ψ_d)`` (+1 if 0) within ``|p_y| < tie`` of dead ahead."""
    sp = sign(psi_d)
    out = select(sp != 0.0, sp, 1.0)
    return select(abs(py) < tie, out, -sign(py))


@jitable
def keep_side_terms(side, py, flip_margin):
    """Keep ``side`` unless ``side p_y > flip_margin`` (then flip)."""
    return select(side * py > flip_margin, -side, side)


@jitable
def lateral_shift_terms(delta, target, dt, tau_attack, tau_release, rate_max):
    """One sample of ``δ`` toward ``target``: lag ``τ_a`` while growing (or from 0), ``τ_r`` otherwise;
    the step clipped to ``±rate_max Δt`` (``inf``: unbounded)."""
    grow = ((sign(target) == sign(delta)) & (abs(target) > abs(delta))) | (delta == 0.0)
    tau = select(grow, tau_attack, tau_release)
    step = (1.0 - np.exp(-dt / tau)) * (target - delta)
    step = clip(step, -rate_max * dt, rate_max * dt)
    return delta + step


@jitable
def lateral_setpoint_terms(L_d, psi_d, delta):
    """The slot moved by ``δ`` sideways: ``(|P|, atan2(P_y, P_x))``, ``P = (L_d cos Ψ_d, L_d sin Ψ_d + δ)``."""
    Px = L_d * np.cos(psi_d)
    Py = L_d * np.sin(psi_d) + delta
    return np.sqrt(Px * Px + Py * Py), np.arctan2(Py, Px)


@jitable
def sensed_point_terms(x, y, rvx, rvy, v, omega, v_i, theta_ij, ahead, s_min):
    """A ``k_nearest`` sensed point in the stabilised avoidance's leader-aligned axes.

    ``(x, y)``: the point from the own disc centre in body axes, ``(rvx, rvy)``: its velocity
    relative to the disc centre (body axes), as observed (:mod:`rise_formation_env.sim.knn_sensing`);
    ``v, ω``: own velocity; ``v_i``: the leader's; ``θ_ij = θ_i - θ_j``; ``ahead``: disc centre
    ahead of the axle (m); ``s_min``: range floor (m). Returns ``(s, θ_s, p_x, p_y, ṗ_x, ṗ_y)``:
    range ``max(|(x, y)|, s_min)`` and bearing, the point ``p`` (:func:`edge_point_terms`) and its
    velocity relative to the formation ``R(-θ_ij) (rv + (v, ahead ω)) - (v_i, 0)`` (the point's
    ground velocity minus the leader's). Any broadcastable shapes ``(...)``.
    """
    s = maximum(np.sqrt(x * x + y * y), s_min)
    ang = np.arctan2(y, x)
    px, py = edge_point_terms(s, ang, theta_ij)
    gx = rvx + v
    gy = rvy + ahead * omega
    c = np.cos(-theta_ij)
    sn = np.sin(-theta_ij)
    return s, ang, px, py, c * gx - sn * gy - v_i, sn * gx + c * gy


@jitable
def lateral_deviation_terms(L, psi, L_d, psi_d):
    """Lateral deviation of a follower from its slot, leader-aligned axes (m):
    ``L sin Ψ - L_d sin Ψ_d`` (``knn_compensate``). Shapes ``(...)``."""
    return L * np.sin(psi) - L_d * np.sin(psi_d)


@jitable
def safe_projection_terms(vc1, vc2, s, theta_js, ahead, k_v, s_stop):
    """``u' = u - λ n``, ``λ = max(0, u·n - k_v (s - s_stop))``, ``u = (v_c1, ahead ω_c)``,
    ``n = (cos θ_js, sin θ_js)``; returns ``(v_c1', ω_c')``."""
    nx = np.cos(theta_js)
    ny = np.sin(theta_js)
    lam = maximum(vc1 * nx + ahead * vc2 * ny - k_v * (s - s_stop), 0.0)
    return vc1 - lam * nx, vc2 - lam * ny / ahead


@jitable
def safe_speed_bound_terms(s, theta_js, k_v, s_stop):
    """``k_v (s - s_stop)⁺ / cos θ_js`` while ``cos θ_js > 1e-9``, else ``+inf``."""
    c = np.cos(theta_js)
    gap = k_v * maximum(s - s_stop, 0.0)
    ahead = c > 1e-9
    return select(ahead, gap / select(ahead, c, 1.0), np.inf)


def vector_norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, accumulated term by term.

    ``x``: ``(..., k)`` -> ``(...)``.
    """
    acc = x[..., 0] * x[..., 0]
    for a in range(1, x.shape[-1]):
        acc = acc + x[..., a] * x[..., a]
    return np.sqrt(acc)


def frobenius_norm(W: np.ndarray) -> np.ndarray:
    """Frobenius norm of ``(..., n, m)`` matrices -> ``(...)`` (term by term)."""
    return vector_norm(W.reshape(W.shape[:-2] + (W.shape[-2] * W.shape[-1],)))


# ---------------------------------------------------------------------------
# Follower kinematic loop, eqs. (9)-(11), (18)
# ---------------------------------------------------------------------------


def follower_error_rate(
    v_j: ArrayLike,
    omega_j: ArrayLike,
    v_i: ArrayLike,
    omega_i: ArrayLike,
    L_d: ArrayLike,
    psi_d: ArrayLike,
    theta_ij: ArrayLike,
    theta_ijr: ArrayLike,
    e: np.ndarray,
    d: ArrayLike,
    k2: ArrayLike,
) -> np.ndarray:
    """Formation error dynamics ``ė_j`` of eq. (9) (constant ``L_d``, ``Ψ_d``).

    ``ė1 = -v_j + v_i cos θ_ij + ω_j e2 - ω_i L_d sin(Ψ_d + θ_ij)``
    ``ė2 = -ω_j e1 + v_i sin θ_ij - d ω_j + ω_i L_d cos(Ψ_d + θ_ij)``
    ``ė3 = θ̇_jr - ω_j`` with ``θ̇_jr`` of eq. (8).

    Args:
        v_j, omega_j: follower's (measured) linear/angular velocity, ``(...)``.
        v_i, omega_i: leader's (broadcast) velocities, ``(...)``.
        L_d, psi_d: desired separation (m) / bearing (rad), ``(...)``.
        theta_ij: ``θ_i - θ_j``; theta_ijr: ``θ_i - θ_jr`` (rad), ``(...)``.
        e: ``(..., 3)`` kinematic error of eq. (7).
        d: follower's front distance ``d_j`` (m); k2: gain ``k_j2``.

    Returns:
        ``(..., 3)`` error rate.
    """
    c = np.cos(psi_d + theta_ij)
    s = np.sin(psi_d + theta_ij)
    de1, de2, de3, _ = follower_error_rate_terms(v_j, omega_j, v_i, omega_i, L_d, c, s, np.cos(theta_ij),
                                                 np.sin(theta_ij), np.sin(wrap_angle(theta_ijr)), e[..., 0], e[..., 1],
                                                 d, k2)
    de1, de2, de3 = np.broadcast_arrays(de1, de2, de3)
    return np.stack((de1, de2, de3), axis=-1)


def follower_control_velocity(
    v_i: ArrayLike,
    omega_i: ArrayLike,
    L_d: ArrayLike,
    psi_d: ArrayLike,
    theta_ij: ArrayLike,
    theta_ijr: ArrayLike,
    e: np.ndarray,
    d: ArrayLike,
    k1: ArrayLike,
    k2: ArrayLike,
    k3: ArrayLike,
) -> np.ndarray:
    """Follower kinematic control velocity ``v_jc`` of eq. (10).

    ``v_c1 = v_i cos θ_ij + k1 e1 - ω_i L_d sin(Ψ_d + θ_ij)``
    ``v_c2 = (ω_i L_d cos(Ψ_d + θ_ij) + v_i sin θ_ijr + k2 e2 + k3 e3) / d``

    Args: as :func:`follower_error_rate` (``theta_ijr`` is wrapped here);
    ``k1, k2, k3`` the gains ``K_j``.

    Returns:
        ``(..., 2)`` ``(v_c, ω_c)`` in (m/s, rad/s).
    """
    e1, e2, e3 = e[..., 0], e[..., 1], e[..., 2]
    c = np.cos(psi_d + theta_ij)
    s = np.sin(psi_d + theta_ij)
    return stack2(*follower_velocity_terms(v_i, omega_i, L_d, c, s, np.cos(theta_ij), np.sin(wrap_angle(theta_ijr)),
                                            e1, e2, e3, d, k1, k2, k3))


def follower_control_velocity_rate(
    v_j: ArrayLike,
    omega_j: ArrayLike,
    v_i: ArrayLike,
    omega_i: ArrayLike,
    L_d: ArrayLike,
    psi_d: ArrayLike,
    theta_ij: ArrayLike,
    theta_ijr: ArrayLike,
    e: np.ndarray,
    d: ArrayLike,
    k1: ArrayLike,
    k2: ArrayLike,
    k3: ArrayLike,
) -> np.ndarray:
    """Analytic ``v̇_jc`` of eq. (10) under ``v̇_i = ω̇_i = 0`` (Section II-C).

    Differentiates (10) along the error dynamics (9) evaluated with the given
    (measured) velocities, with ``θ̇_ij = ω_i - ω_j`` and
    ``θ̇_ijr = ω_i - θ̇_jr`` (``θ̇_jr`` of eq. (8)):

    ``v̇_c1 = -(v_i sin θ_ij + ω_i L_d cos(Ψ_d+θ_ij)) θ̇_ij + k1 ė1``
    ``v̇_c2 = (-ω_i L_d sin(Ψ_d+θ_ij) θ̇_ij + v_i cos θ_ijr θ̇_ijr + k2 ė2 + k3 ė3) / d``

    The leader-acceleration terms omitted here are what the NN inputs
    ``v̄_i, τ_i, θ_i`` are meant to compensate (eq. 17).

    Args: as :func:`follower_control_velocity` plus the follower's velocities.

    Returns:
        ``(..., 2)`` in (m/s², rad/s²).
    """
    c = np.cos(psi_d + theta_ij)
    s = np.sin(psi_d + theta_ij)
    dvc1, dvc2, _ = follower_velocity_rate_terms(
        v_j, omega_j, v_i, omega_i, L_d, c, s, np.cos(theta_ij), np.sin(theta_ij), np.sin(wrap_angle(theta_ijr)),
        np.cos(theta_ijr), e[..., 0], e[..., 1], d, k1, k2, k3)
    return stack2(dvc1, dvc2)


def second_backward_difference(
    x: np.ndarray,
    x_prev: np.ndarray,
    x_prev2: np.ndarray,
    dt: float = 1.0,
    divide_by_dt2: bool = False,
) -> np.ndarray:
    """Second-order backward difference of eq. (18) (any shape).

    As printed (default): ``x(t) - 2 x(t-Δt) + x(t-2Δt)`` -- *not* divided by
    ``Δt²``, so it is ``Δt² ẍ`` rather than ``ẍ``. With
    ``divide_by_dt2=True`` the result is divided by ``dt**2`` (a true
    second-derivative estimate). MODEL.md: the printed form is the default.
    """
    return backward_difference_terms(x, x_prev, x_prev2, dt, bool(divide_by_dt2))


def velocity_tracking_error(v_c: np.ndarray, v: ArrayLike, omega: ArrayLike) -> np.ndarray:
    """Velocity tracking error ``e_c = v_c - v̄`` of eqs. (11)/(34).

    ``v_c``: ``(..., 2)``; ``v, omega``: ``(...)``. Returns ``(..., 2)``.
    """
    return stack2(*velocity_tracking_error_terms(v_c[..., 0], v_c[..., 1], np.asarray(v), np.asarray(omega)))


# ---------------------------------------------------------------------------
# Leader kinematic loop, eqs. (32)-(33)
# ---------------------------------------------------------------------------


def leader_error_rate(
    v: ArrayLike, omega: ArrayLike, v_r: ArrayLike, omega_r: ArrayLike, e: np.ndarray
) -> np.ndarray:
    """Leader tracking-error dynamics ``ė_i`` of eq. (32).

    ``ė1 = -v + v_r cos e3 + ω e2``, ``ė2 = -ω e1 + v_r sin e3``,
    ``ė3 = ω_r - ω``.

    Args:
        v, omega: leader's (measured) velocities, ``(...)``.
        v_r, omega_r: virtual reference velocities, ``(...)``.
        e: ``(..., 3)`` tracking error ``e_i`` (reference w.r.t. the axle
            centre, in the leader's frame).

    Returns:
        ``(..., 3)``.
    """
    e1, e2, e3 = e[..., 0], e[..., 1], e[..., 2]
    de1 = -v + v_r * np.cos(e3) + omega * e2
    de2 = -omega * e1 + v_r * np.sin(e3)
    de3 = omega_r - omega
    de1, de2, de3 = np.broadcast_arrays(de1, de2, de3)
    return np.stack((de1, de2, de3), axis=-1)


def leader_control_velocity(
    v_r: ArrayLike, omega_r: ArrayLike, e: np.ndarray, k1: ArrayLike, k2: ArrayLike, k3: ArrayLike
) -> np.ndarray:
    """Leader control velocity ``v_ic`` of eq. (33).

    ``v_c1 = v_r cos e3 + k1 e1``, ``v_c2 = ω_r + k2 v_r e2 + k3 k2 sin e3``
    (the printed ``k3 k2`` product, consistent with (A30)).

    Returns ``(..., 2)``.
    """
    e1, e2, e3 = e[..., 0], e[..., 1], e[..., 2]
    return stack2(*leader_velocity_terms(v_r, omega_r, e1, e2, np.cos(e3), np.sin(e3), k1, k2, k3))


def leader_control_velocity_rate(
    v: ArrayLike,
    omega: ArrayLike,
    v_r: ArrayLike,
    omega_r: ArrayLike,
    dv_r: ArrayLike,
    domega_r: ArrayLike,
    e: np.ndarray,
    k1: ArrayLike,
    k2: ArrayLike,
    k3: ArrayLike,
) -> np.ndarray:
    """``v̇_ic``: derivative of eq. (33) along eq. (32) (exact; needs no ``v̇_i``).

    ``v̇_c1 = v̇_r cos e3 - v_r sin e3 ė3 + k1 ė1``
    ``v̇_c2 = ω̇_r + k2 (v̇_r e2 + v_r ė2) + k3 k2 cos e3 ė3``

    Returns ``(..., 2)``.
    """
    e3 = e[..., 2]
    dvc1, dvc2, _, _, _ = leader_velocity_rate_terms(v, omega, v_r, omega_r, dv_r, domega_r, e[..., 0], e[..., 1],
                                                     np.cos(e3), np.sin(e3), k1, k2, k3)
    return stack2(dvc1, dvc2)


def leader_control_velocity_second_rate(
    v: ArrayLike,
    omega: ArrayLike,
    v_r: ArrayLike,
    omega_r: ArrayLike,
    dv_r: ArrayLike,
    domega_r: ArrayLike,
    ddv_r: ArrayLike,
    ddomega_r: ArrayLike,
    e: np.ndarray,
    k1: ArrayLike,
    k2: ArrayLike,
    k3: ArrayLike,
) -> np.ndarray:
    """``v̈_ic`` of eq. (33) under ``v̇_i = ω̇_i = 0`` (Section II-D).

    With ``ė`` of (32) and, for ``v̇ = ω̇ = 0``,
    ``ë1 = v̇_r cos e3 - v_r sin e3 ė3 + ω ė2``,
    ``ë2 = -ω ė1 + v̇_r sin e3 + v_r cos e3 ė3``, ``ë3 = ω̇_r``:

    ``v̈_c1 = v̈_r cos e3 - 2 v̇_r sin e3 ė3 - v_r (cos e3 ė3² + sin e3 ë3) + k1 ë1``
    ``v̈_c2 = ω̈_r + k2 (v̈_r e2 + 2 v̇_r ė2 + v_r ë2) + k3 k2 (cos e3 ë3 - sin e3 ė3²)``

    Returns ``(..., 2)``.
    """
    e2, e3 = e[..., 1], e[..., 2]
    c3, s3 = np.cos(e3), np.sin(e3)
    _, _, de1, de2, de3 = leader_velocity_rate_terms(v, omega, v_r, omega_r, dv_r, domega_r, e[..., 0], e2, c3, s3,
                                                     k1, k2, k3)
    return stack2(*leader_velocity_second_rate_terms(omega, v_r, dv_r, domega_r, ddv_r, ddomega_r, e2, c3, s3,
                                                      de1, de2, de3, k1, k2, k3))


# ---------------------------------------------------------------------------
# Neural network, eqs. (19), (31)
# ---------------------------------------------------------------------------
# Cores (jitable, element-wise per hidden unit ``h``): the sums over the NN inputs and over the hidden
# units (the matrix products of (19)) are the callers' plumbing -- accumulated term by term in the same
# order by :func:`nn_hidden` / :func:`nn_output` (numpy) and by the kernel's loops (:mod:`.sample_kernel`).

from ..sim.elementwise import sigmoid as _sigmoid_s  # noqa: E402  (the scalar/array sigmoid, defined once)


# nn_hidden_terms (19), nn_weight_rate_terms (31), nn_weight_step_terms: sim/tracking_laws.py


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic sigmoid ``1 / (1 + exp(-x))`` (overflow-safe ``0.5 (1 + tanh(x/2))``, any shape;
    :func:`rise_formation_env.sim.elementwise.sigmoid`)."""
    return _sigmoid_s(x)


def nn_hidden(V: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Hidden-layer output ``σ̂ = σ(Vᵀ x̂)`` of eq. (19).

    Args:
        V: ``(..., n_in, N_h)`` fixed input weights.
        x: ``(..., n_in)`` NN input ``x̂``.

    Returns:
        ``(..., N_h)``; the sum over ``n_in`` is accumulated term by term.
    """
    n_in = V.shape[-2]
    if x.shape[-1] != n_in:
        raise ValueError(f"x: last axis must have {n_in} inputs, got {x.shape[-1]}")
    acc = V[..., 0, :] * x[..., 0, None]
    for a in range(1, n_in):
        acc = acc + V[..., a, :] * x[..., a, None]
    return nn_hidden_terms(acc)


def nn_output(W: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """NN estimate ``f̂ = Ŵᵀ σ̂`` of eq. (19).

    Args:
        W: ``(..., N_h, 2)`` tunable output weights ``Ŵ``.
        sigma: ``(..., N_h)`` hidden output of :func:`nn_hidden`.

    Returns:
        ``(..., 2)``.
    """
    acc = W[..., 0, :] * sigma[..., 0, None]
    for h in range(1, W.shape[-2]):
        acc = acc + W[..., h, :] * sigma[..., h, None]
    return acc


def nn_weight_rate(
    sigma: np.ndarray,
    e_c: np.ndarray,
    F: ArrayLike,
    W: np.ndarray | None = None,
    sigma_mod: ArrayLike = 0.0,
    kappa_e: ArrayLike = 0.0,
) -> np.ndarray:
    """Weight tuning law (31) ``Ŵ̇ = F σ̂ e_cᵀ``, with opt-in leakage.

    Printed law: ``F σ̂ e_cᵀ`` (``F = F_j I``, a scalar gain here).
    sigma-modification adds ``-σ_mod F Ŵ``; e-modification adds
    ``-κ_e F ‖e_c‖ Ŵ`` (both need ``W``; both zero by default = printed law).

    Args:
        sigma: ``(..., N_h)``; e_c: ``(..., 2)``; F: scalar or ``(...)``;
        W: ``(..., N_h, 2)`` current weights (needed only with leakage).

    Returns:
        ``(..., N_h, 2)``.
    """
    sm = np.asarray(sigma_mod)
    ke = np.asarray(kappa_e)
    leaky = bool(np.any(sm != 0) or np.any(ke != 0))
    if leaky and W is None:
        raise ValueError("W: required when sigma_mod or kappa_e is non-zero")
    ec_norm = vector_norm(e_c)[..., None] if leaky else 0.0
    W1, W2 = (W[..., 0], W[..., 1]) if leaky else (0.0, 0.0)
    return stack2(*nn_weight_rate_terms(sigma, e_c[..., 0, None], e_c[..., 1, None], W1, W2,
                                         np.asarray(F)[..., None], sm[..., None], ke[..., None], ec_norm, leaky))


# ---------------------------------------------------------------------------
# RISE feedback, eqs. (20)-(21), gains (30) and Section IV
# ---------------------------------------------------------------------------
# Cores (jitable, element-wise per entry of ``e_c``; ``has_phi`` a Python/numba bool): called on
# ``(..., 2)`` arrays by the functions below and on each component by the kernel.


# velocity_tracking_error_terms ... computed_torque_terms: sim/tracking_laws.py (imported above)


def rise_sign(e_c: np.ndarray, boundary_layer: ArrayLike | None = None) -> np.ndarray:
    """``sgn(e_c)`` of eq. (21), or ``sat(e_c / φ)`` with a boundary layer ``φ > 0``.

    ``sgn(0) = 0`` (numpy convention). Any shape.
    """
    has_phi = boundary_layer is not None
    return rise_sign_terms(e_c, has_phi, boundary_layer if has_phi else 1.0)


def rise_integrand(
    e_c: np.ndarray,
    alpha: ArrayLike,
    beta1: ArrayLike,
    beta2: ArrayLike,
    k_s: ArrayLike,
    boundary_layer: ArrayLike | None = None,
) -> np.ndarray:
    """Integrand of eq. (21): ``(k_s+1) α e_c + (β1 + β2) sgn(e_c)``.

    ``e_c``: ``(..., 2)``; ``alpha, beta1``: ``(...)`` (time-varying, per
    robot); ``beta2, k_s``: scalars or ``(...)``. Returns ``(..., 2)``.
    """
    has_phi = boundary_layer is not None
    return rise_integrand_terms(e_c, np.asarray(alpha)[..., None], np.asarray(beta1)[..., None],
                                np.asarray(beta2)[..., None], np.asarray(k_s)[..., None], has_phi,
                                boundary_layer if has_phi else 1.0)


def rise_integral_step(
    integral: np.ndarray,
    e_c: np.ndarray,
    alpha: ArrayLike,
    beta1: ArrayLike,
    beta2: ArrayLike,
    k_s: ArrayLike,
    dt: float,
    boundary_layer: ArrayLike | None = None,
) -> np.ndarray:
    """One control sample of the RISE integral state of eq. (21).

    Forward Euler: ``I(t+Δt) = I(t) + Δt · integrand(t)`` (:func:`rise_integrand`),
    so ``μ(t)`` computed with ``I(t)`` is causal and ``μ(0) = 0``.
    Returns the new ``(..., 2)`` state.
    """
    has_phi = boundary_layer is not None
    return rise_integral_terms(integral, e_c, np.asarray(alpha)[..., None], np.asarray(beta1)[..., None],
                               np.asarray(beta2)[..., None], np.asarray(k_s)[..., None], dt, has_phi,
                               boundary_layer if has_phi else 1.0)


def rise_feedback(
    e_c: np.ndarray, e_c0: np.ndarray, integral: np.ndarray, k_s: ArrayLike
) -> np.ndarray:
    """RISE term ``μ`` of eq. (21).

    ``μ = (k_s + 1)(e_c(t) - e_c(0)) + ∫_0^t [(k_s+1) α e_c + (β1+β2) sgn(e_c)]``,
    with the integral supplied as the state of :func:`rise_integral_step`.
    Its rate is ``μ̇ = (k_s+1) r + (β1+β2) sgn(e_c)`` with ``r = ė_c + α e_c``
    (eq. 13). All ``(..., 2)``; returns ``(..., 2)``.
    """
    return rise_feedback_terms(e_c, e_c0, integral, np.asarray(k_s)[..., None])


def rise_torque(f_hat: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """NN/RISE torque ``τ̄ = f̂ + μ`` of eqs. (20)/(35). ``(..., 2)``."""
    return rise_torque_terms(f_hat, mu)


def beta1_gain(
    W_norm: ArrayLike,
    e_norm: ArrayLike,
    ec_norm: ArrayLike,
    K_beta: float = 15.0,
    K_W: float = 8.0,
    K_e: float = 15.0,
    K_We: float = 8.0,
    K_ec: float = 10.0,
    beta1_max: float | None = None,
) -> np.ndarray:
    """Time-varying RISE gain ``β1(t)`` of eq. (30), taken with equality.

    ``β1 = K_β + K_W ‖Ŵ‖_F + K_e ‖e‖ + K_We ‖e‖ ‖Ŵ‖_F + K_ec ‖e_c‖``;
    defaults are the Section IV constants. ``beta1_max`` (variant
    ``bounded_beta``) clips the result from above. Shapes ``(...)``.
    """
    W_norm, e_norm, ec_norm = np.asarray(W_norm), np.asarray(e_norm), np.asarray(ec_norm)
    bounded = beta1_max is not None
    return beta1_terms(W_norm, e_norm, ec_norm, K_beta, K_W, K_e, K_We, K_ec, bounded, beta1_max if bounded else 0.0)


def alpha_gain(
    ec_norm: ArrayLike,
    e_norm: ArrayLike,
    W_term: ArrayLike,
    F: float = 10.0,
    N_h: int = 5,
    beta2: float = 20.0,
    alpha0: float = 5.0,
    K_W: float = 8.0,
    K_e: float = 15.0,
    K_We: float = 8.0,
    K_ec: float = 10.0,
    time_varying: bool = True,
) -> np.ndarray:
    """Filtered-error gain ``α(t) = α0 + α1(t)`` as printed in Section IV.

    ``α = α0 + (1/β2) ( K_W √N_h F ‖e_c‖ + K_ec (10 + 2.5‖e‖) + K_e (8 + 2.5‖e‖)
    + K_We ((8 + 2.5‖e‖) W_term + F √N_h ‖e_c‖ ‖e‖) )``

    where ``W_term`` is ``‖Ŵ̇‖_F`` as printed (MODEL.md default) or ``‖Ŵ‖_F``
    (the switch). At zero error and ``W_term = 0`` this is
    ``5 + (10·10 + 15·8)/20 = 16``. ``time_varying=False`` gives the
    ``constant_alpha`` variant ``α ≡ α0``. Shapes ``(...)``.
    """
    ec_norm, e_norm, W_term = np.asarray(ec_norm), np.asarray(e_norm), np.asarray(W_term)
    if not time_varying:
        return np.broadcast_to(np.asarray(alpha0, dtype=float), np.broadcast_shapes(
            ec_norm.shape, e_norm.shape, W_term.shape)).copy()
    return alpha_terms(ec_norm, e_norm, W_term, F, np.sqrt(N_h), beta2, alpha0, K_W, K_e, K_We, K_ec)


def nn_comparison_torque(f_hat: np.ndarray, e_c: np.ndarray, k_s: ArrayLike) -> np.ndarray:
    """Torque of the comparison NN controller of [15] (Section IV).

    ``τ̄ = Ŵᵀ σ(Vᵀ x̂) + (k_s + 1) e_c`` (``f_hat`` from :func:`nn_output`).
    All ``(..., 2)``.
    """
    return nn_comparison_torque_terms(f_hat, e_c, np.asarray(k_s)[..., None])


def computed_torque(
    M: np.ndarray,
    Vm: np.ndarray,
    friction: np.ndarray,
    v_c: np.ndarray,
    v_c_dot: np.ndarray,
    e_c: np.ndarray,
    K: ArrayLike,
) -> np.ndarray:
    """Computed-torque velocity tracking with the TRUE model (not in the paper).

    ``τ̄ = M̄ (v̇_c + K e_c) + V̄m v_c + F̄(v̄)``. With the true ``M̄, V̄m, F̄``
    and no disturbance this gives ``M̄ ė_c = -M̄ K e_c - V̄m e_c`` (and
    ``e_cᵀ V̄m e_c = 0``), i.e. exponential velocity tracking: an *upper bound*
    on what exact model knowledge buys, not a controller the paper proposes.

    Args:
        M, Vm: ``(..., 2, 2)`` inertia and Coriolis matrices.
        friction: ``(..., 2)`` ``F̄(v̄)`` at the measured velocity.
        v_c, v_c_dot, e_c: ``(..., 2)``.
        K: scalar or ``(..., 2)`` diagonal velocity-error gain (1/s).

    Returns:
        ``(..., 2)`` ``τ̄``.
    """
    K = np.asarray(K)
    K1, K2 = (K, K) if K.ndim == 0 else (K[..., 0], K[..., 1])
    return stack2(*computed_torque_terms(M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1], Vm[..., 0, 0],
                                          Vm[..., 0, 1], Vm[..., 1, 0], Vm[..., 1, 1], friction[..., 0],
                                          friction[..., 1], v_c[..., 0], v_c[..., 1], v_c_dot[..., 0],
                                          v_c_dot[..., 1], e_c[..., 0], e_c[..., 1], K1, K2))


# ---------------------------------------------------------------------------
# Obstacle avoidance, Section III, eqs. (37)-(46)
# ---------------------------------------------------------------------------


def avoidance_side(
    theta_js: ArrayLike,
    psi_d: ArrayLike,
    prev_side: ArrayLike | None = None,
    hysteresis: float = 0.0,
) -> np.ndarray:
    """Side choice ``sgn(θ_js Ψ_d)`` of eq. (37), optionally with hysteresis.

    Printed (``prev_side=None`` or ``hysteresis=0``): ``sgn(θ_js Ψ_d)``
    (0 when the obstacle is dead ahead, which cancels the shift).
    With hysteresis ``h > 0`` rad: the previous side is kept while
    ``|θ_js| <= h`` (the obstacle is near dead ahead) and ``prev_side != 0``;
    a new encounter (``prev_side == 0``) with ``θ_js == 0`` picks
    ``sgn(Ψ_d)`` so the side is never 0. Shapes ``(...)``; returns ``±1/0``.
    """
    theta_js = np.asarray(theta_js, dtype=float)
    psi_d = np.asarray(psi_d, dtype=float)
    if prev_side is None:
        return np.sign(theta_js * psi_d)
    return avoidance_side_terms(theta_js, psi_d, np.asarray(prev_side, dtype=float), float(hysteresis))


def shifted_setpoint(
    L_d: ArrayLike,
    psi_d: ArrayLike,
    s: ArrayLike,
    side: ArrayLike,
    s_d: float = 1.5,
    K_L: float = 0.9,
    K_psi: float = 1.5,
    shift_max: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle-shifted desired separation and bearing of eq. (37).

    ``L_d(t) = L_d - ½ K_L (1/s - 1/s_d)² sgn(θ_js Ψ_d)``
    ``Ψ_d(t) = Ψ_d + ½ K_Ψ (1/s - 1/s_d)² ξ``, ``ξ = sgn(Ψ_d) sgn(θ_js Ψ_d)``

    applied only while ``s < s_d`` (unshifted otherwise; at ``s = s_d`` the
    shift vanishes continuously). ``shift_max`` (not in the paper) caps the
    factor ``½ (1/s - 1/s_d)²``, which is unbounded as ``s -> 0``.

    Args:
        L_d, psi_d: constant desired separation (m) / bearing (rad), ``(...)``.
        s: distance to the nearest obstacle edge (m, > 0), ``(...)``.
        side: ``sgn(θ_js Ψ_d)`` from :func:`avoidance_side`, ``(...)``.

    Returns:
        ``(L_d(t), Ψ_d(t))``, each ``(...)``.
    """
    L_d, psi_d, s, side = (np.asarray(a, dtype=float) for a in (L_d, psi_d, s, side))
    capped = shift_max is not None
    L_dt, psi_dt, _ = shifted_setpoint_terms(L_d, psi_d, s, side, s_d, K_L, K_psi, capped,
                                             shift_max if capped else 0.0)
    return L_dt, psi_dt


def avoidance_error(
    L_dt: ArrayLike, psi_dt: ArrayLike, L: ArrayLike, psi: ArrayLike, theta_ij: ArrayLike
) -> np.ndarray:
    """Avoidance position error ``e_jo`` of eq. (38): the first two rows of
    the kinematic error (7) about the shifted set point. Returns ``(..., 2)``."""
    return kinematic_error(L_dt, psi_dt, L, psi, theta_ij, 0.0)[..., :2]


def distance_rate_estimate(s: ArrayLike, s_prev: ArrayLike, dt: float) -> np.ndarray:
    """Backward-difference estimate ``ŝ̇ = (s(t) - s(t-Δt)) / Δt``.

    The paper prints ``s(t) - s(t-Δt)`` without the division; MODEL.md
    settles on dividing by ``Δt``. Shapes ``(...)``.
    """
    return (np.asarray(s) - np.asarray(s_prev)) / dt


def setpoint_rate(
    s: ArrayLike,
    s_dot: ArrayLike,
    psi_d: ArrayLike,
    side: ArrayLike,
    s_d: float = 1.5,
    K_L: float = 0.9,
    K_psi: float = 1.5,
    shift_max: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Estimated set-point rates of eq. (41) (zero while ``s >= s_d``).

    ``L̇_d = sgn(θ_js Ψ_d) K_L (1/s - 1/s_d) ŝ̇ / s²``,
    ``Ψ̇_d = -ξ K_Ψ (1/s - 1/s_d) ŝ̇ / s²``; zero where the ``shift_max`` cap
    of :func:`shifted_setpoint` is active. Shapes ``(...)``.
    """
    s, s_dot, psi_d, side = (np.asarray(a, dtype=float) for a in (s, s_dot, psi_d, side))
    capped = shift_max is not None
    return setpoint_rate_terms(s, s_dot, psi_d, side, s_d, K_L, K_psi, capped, shift_max if capped else 0.0)


def setpoint_motion(
    L_dt: ArrayLike, psi_dt: ArrayLike, theta_ij: ArrayLike, dL_d: ArrayLike, dpsi_d: ArrayLike
) -> np.ndarray:
    """``Ĵ_j`` of eq. (44): the set-point-motion part of ``ė_jo`` (eq. 40).

    ``Ĵ = [L̇_d cos(Ψ_d(t)+θ_ij) - Ψ̇_d L_d(t) sin(..), L̇_d sin(..) + Ψ̇_d L_d(t) cos(..)]``
    with the rates of :func:`setpoint_rate` (built from ``ŝ̇``). Expanding the
    rates reproduces the printed (44). Returns ``(..., 2)``.
    """
    c = np.cos(psi_dt + theta_ij)
    s = np.sin(psi_dt + theta_ij)
    return stack2(*setpoint_motion_terms(L_dt, c, s, dL_d, dpsi_d))


def avoidance_drift(
    v_i: ArrayLike,
    omega_i: ArrayLike,
    omega_j: ArrayLike,
    L_dt: ArrayLike,
    psi_dt: ArrayLike,
    theta_ij: ArrayLike,
    e_o: np.ndarray,
) -> np.ndarray:
    """``H_j`` of eq. (45) (``E_j = diag(1, d_j)``).

    ``H = [v_i cos θ_ij - ω_i L_d(t) sin(Ψ_d(t)+θ_ij) + e_o2 ω_j,
           v_i sin θ_ij + ω_i L_d(t) cos(Ψ_d(t)+θ_ij) - e_o1 ω_j]``.
    Note the follower's own ``ω_j``: in (46) it enters ``ω_c`` as
    ``-e_o1 ω_j / d`` (MODEL.md hazard). Returns ``(..., 2)``.
    """
    c = np.cos(psi_dt + theta_ij)
    s = np.sin(psi_dt + theta_ij)
    return stack2(*avoidance_drift_terms(v_i, omega_i, omega_j, L_dt, c, s, np.cos(theta_ij), np.sin(theta_ij),
                                          e_o[..., 0], e_o[..., 1]))


def avoidance_integral_step(
    integral: np.ndarray,
    e_o: np.ndarray,
    dt: float,
    G: float = 3.0,
    kappa: float = 2.0,
    beta_o: float = 0.5,
) -> np.ndarray:
    """Forward-Euler step of the integral in eq. (46):
    ``I += Δt (G κ e_o + β_o sgn(e_o))``. ``(..., 2)``."""
    return avoidance_integral_terms(integral, e_o, dt, G, kappa, beta_o)


def avoidance_control_velocity(
    H: np.ndarray,
    J_hat: np.ndarray,
    e_o: np.ndarray,
    integral: np.ndarray,
    d: ArrayLike,
    G: float = 3.0,
    kappa: float = 2.0,
) -> np.ndarray:
    """Obstacle-avoidance control velocity ``v_jco`` of eq. (46).

    ``v_co = E⁻¹ (H + Ĵ + (G + κ) e_o + ∫ (G κ e_o + β_o sgn e_o))``,
    ``E = diag(1, d)``; ``integral`` is the state of
    :func:`avoidance_integral_step`. All ``(..., 2)``; returns ``(..., 2)``.
    """
    return stack2(*avoidance_velocity_terms(H[..., 0], H[..., 1], J_hat[..., 0], J_hat[..., 1], e_o[..., 0],
                                             e_o[..., 1], integral[..., 0], integral[..., 1], d, G, kappa))


# ---------------------------------------------------------------------------
# Stabilised obstacle avoidance (not in the paper)
# ---------------------------------------------------------------------------
#
# The printed scheme (37)-(46) diverges in Scenario II (see the policies'
# docstring): the shift of (37) moves the set point in the leader's *polar*
# frame (L, Psi), so for a follower on a wedge arm it can point toward the
# obstacle; sgn(theta_js Psi_d) flips with the bearing; the shift is
# unbounded as s -> 0; and the feed-forward J_hat of (44) scales with the
# closing speed s_dot, which the follower's own motion changes (positive
# feedback). The functions below replace those pieces one by one. All are
# pure, elementwise numpy over arbitrary leading dimensions.


def edge_point_leader_frame(s: ArrayLike, theta_js: ArrayLike, theta_ij: ArrayLike) -> np.ndarray:
    """Nearest obstacle edge point relative to the follower's disc centre, in
    axes aligned with the leader's heading (the formation's direction of travel).

    The bearing of the edge point from the leader's heading is
    ``phi = wrap(theta_js - theta_ij)`` (``theta_js`` is measured from the
    follower's heading, ``theta_ij = theta_i - theta_j``), so
    ``p = s (cos phi, sin phi)``: ``p_x > 0`` ahead, ``p_y > 0`` on the left.
    Built from the observations ``obstacle_distance``, ``obstacle_angle``,
    ``theta`` and ``leader_theta`` only. Returns ``(..., 2)``.
    """
    return stack2(*edge_point_terms(np.asarray(s), np.asarray(theta_js), np.asarray(theta_ij)))


def body_point_velocity(v: ArrayLike, omega: ArrayLike, heading: ArrayLike, ahead: float) -> np.ndarray:
    """Velocity (eq. 2, :func:`~rise_formation_env.sim.dynamics.point_velocity`) of the robot point ``ahead`` m
    in front of the axle (the
    collision disc centre: ``d - body_offset``), in axes rotated by
    ``heading`` from the robot's (``heading = θ_j - θ_i`` gives the
    leader-aligned axes): ``v (cos h, sin h) + ahead ω (-sin h, cos h)``.
    Shapes ``(...)`` -> ``(..., 2)``."""
    h = np.asarray(heading)
    return stack2(*_point_velocity(np.sin(h), np.cos(h), v, omega, ahead))


def formation_relative_velocity(
    p: np.ndarray, p_prev: np.ndarray, dt: float, omega_i: ArrayLike, u_j: np.ndarray, v_i: ArrayLike
) -> np.ndarray:
    """Velocity of the sensed edge point relative to the formation, in the
    leader-aligned axes (one backward difference; the caller low-passes it).

    ``p`` is relative to the follower in axes that turn with the leader
    (:func:`edge_point_leader_frame`), so its inertial rate is
    ``(p - p_prev)/Δt + ω_i × p``; adding the follower's own velocity ``u_j``
    (:func:`body_point_velocity`) gives the point's ground velocity, and
    subtracting the leader's ``(v_i, 0)`` its velocity relative to a frame
    travelling with the formation: ``(-v_i, 0)`` for a static obstacle,
    ``≈ 0`` for a neighbour holding its slot. Removing ``u_j`` makes the
    estimate independent of the follower's own avoidance manoeuvre (no
    feedback of the manoeuvre into its own side choice / threat, the loop
    that the raw ``ŝ̇`` of (41) closes). The leader's rotation is not
    propagated to the slot (a swerving leader would otherwise make every
    obstacle look fast). Shapes ``(..., 2)``, scalars ``(...)``.
    """
    return stack2(*formation_relative_velocity_terms(p[..., 0], p[..., 1], p_prev[..., 0], p_prev[..., 1], dt,
                                                      np.asarray(omega_i), u_j[..., 0], u_j[..., 1], np.asarray(v_i)))


def lowpass_step(x_f: np.ndarray, x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """One sample of the first-order low pass ``ẋ_f = (x - x_f)/τ`` (exact
    discretisation, ``a = 1 - exp(-Δt/τ)``): ``x_f + a (x - x_f)``. Any shape."""
    return lowpass_terms(x_f, np.asarray(x), dt, tau)


def predicted_distance(p: np.ndarray, p_dot: np.ndarray, horizon: float) -> np.ndarray:
    """Least distance over the look-ahead ``[0, T_p]``: ``s_p = |p + ṗ τ*|``,
    ``τ* = clip(-p·ṗ / |ṗ|², 0, T_p)`` (replaces ``s`` in (37)).

    ``p`` is the nearest edge point relative to the follower
    (:func:`edge_point_leader_frame`) and ``ṗ`` its estimated relative
    velocity; the relative motion is extrapolated at constant velocity. The
    printed shift (37) is zero until ``s < s_d``; at the formation's 5 m/s a
    static obstacle then leaves ~0.2 s to react. ``s_p <= s`` engages an
    obstacle on a collision course up to ``|ṗ| T_p`` earlier, but not one that
    will pass wide (its closest approach stays above ``s_d``), nor the
    neighbours of an undisturbed formation (``ṗ ≈ 0``: ``s_p = s ≈ 1.65 m >
    s_d``). For a circle the edge point slides round it as the bearing
    changes, so this slightly overestimates the closest approach far away and
    becomes exact as the obstacle comes near. Shapes ``(..., 2)`` -> ``(...)``.
    """
    return predicted_distance_terms(p[..., 0], p[..., 1], p_dot[..., 0], p_dot[..., 1], horizon)


def smoothstep(x: ArrayLike) -> np.ndarray:
    """``S(x) = x² (3 - 2x)`` on ``[0, 1]``, clipped outside: C¹, ``S(0) = 0``, ``S(1) = 1``."""
    return _smoothstep_s(x)


def threat_level(s_p: ArrayLike, s_on: float, s_full: float) -> np.ndarray:
    """Bounded, smooth replacement of the factor ``½ (1/s - 1/s_d)²`` of (37).

    ``λ = S((s_on - s_p)/(s_on - s_full))`` with :func:`smoothstep` ``S``: 0
    for ``s_p >= s_on`` (outside the safety zone), rising smoothly (C¹) as
    the look-ahead distance ``s_p`` falls, 1 for ``s_p <= s_full``. The
    printed factor is unbounded as ``s -> 0`` (a singular set point). Shapes ``(...)``.
    """
    return threat_level_terms(np.asarray(s_p), s_on, s_full)


def passing_side(p: np.ndarray, psi_d: ArrayLike, tie: float = 0.1) -> np.ndarray:
    """Side to push the set point when an encounter starts, ``σ = ±1``
    (+1 = left of the direction of travel); replaces ``sgn(θ_js Ψ_d)`` of (37).

    The follower passes the obstacle on the side away from it:
    ``σ = -sgn(p_y)``, ``p`` the nearest edge point relative to the follower
    in the leader-aligned axes (:func:`edge_point_leader_frame`). For a circle
    ``p_y`` has the sign of the centre's lateral offset whatever the distance
    (the edge point lies on the line of centres), so the choice does not
    drift as the follower approaches. Within ``|p_y| < tie`` (m, dead ahead)
    the follower moves outward, ``σ = sgn(Ψ_d)``, away from its neighbours
    (where the printed ``sgn(θ_js Ψ_d)`` is 0 or flips with noise). Never 0.
    The caller keeps the side for the encounter (:func:`keep_side`). Shapes:
    ``p (..., 2)``; returns ``(...)``.
    """
    return passing_side_terms(p[..., 1], np.asarray(psi_d), tie)


def keep_side(side: np.ndarray, p: np.ndarray, flip_margin: float = 0.4) -> np.ndarray:
    """Side hysteresis for the rest of an encounter: keep ``σ`` unless the
    obstacle's edge point has moved across the follower's path to the side
    it is heading for, ``σ p_y > flip_margin`` (m); then flip. For a circle
    ``p_y`` keeps the sign of the centre's lateral offset at any distance (the
    edge point lies on the line of centres), so a static obstacle never
    flips the side: it is kept until the obstacle leaves the safety zone.
    Shapes ``(...)``, ``p (..., 2)``.
    """
    return keep_side_terms(side, p[..., 1], flip_margin)


def lateral_shift_step(
    delta: np.ndarray, target: np.ndarray, dt: float, tau_attack: float, tau_release: float,
    rate_max: float | np.ndarray | None = None,
) -> np.ndarray:
    """One sample of the lateral set-point shift ``δ`` following its target.

    First-order lag with a fast time constant ``τ_a`` while ``|target|``
    exceeds ``|δ|`` in the same direction (or ``δ = 0``) and a slow one
    ``τ_r`` otherwise (release, or reversal). The set point therefore moves
    smoothly and its rate is bounded by ``|target - δ|/τ`` and by ``rate_max``
    (m/s, if given) -- the printed (37) moves as fast as ``s`` changes, and
    every swerve of a robot is amplified along the chain of followers behind
    it (their set points hang on its heading) -- and after the encounter it
    returns to the constant ``L_d``, ``Ψ_d`` with time constant ``τ_r``
    (Remark 10). Shapes ``(...)``.
    """
    return lateral_shift_terms(delta, target, dt, tau_attack, tau_release, np.inf if rate_max is None else rate_max)


def laterally_shifted_setpoint(L_d: ArrayLike, psi_d: ArrayLike, delta: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Set point shifted by ``δ`` perpendicular to the direction of travel;
    replaces (37).

    The slot of (5), ``L_d (cos Ψ_d, sin Ψ_d)`` in the leader's frame, moves
    by ``(0, δ)`` (``δ > 0``: left of the leader's heading), expressed again as
    a separation and bearing: ``L_d(t) = |P|``, ``Ψ_d(t) = atan2(P_y, P_x)``,
    ``P = (L_d cos Ψ_d, L_d sin Ψ_d + δ)``. Unlike (37), whose shift acts
    along ``L`` and ``Ψ`` and so points in a direction that depends on the
    slot (for a wedge arm it has a component along the direction of travel
    and can point toward the obstacle), this moves the follower straight
    sideways, away from the obstacle. Shapes ``(...)``.
    """
    L_d, psi_d, delta = (np.asarray(a, dtype=float) for a in (L_d, psi_d, delta))
    return lateral_setpoint_terms(L_d, psi_d, delta)


def safe_velocity_projection(
    v_c: np.ndarray, s: ArrayLike, theta_js: ArrayLike, ahead: float, k_v: float, s_stop: float
) -> np.ndarray:
    """Safety term on the control velocity (not in the paper): remove the part
    of ``v_c = (v_c1, ω_c)`` that would close on the nearest obstacle faster
    than a first-order barrier allows.

    The disc centre (``ahead`` m in front of the axle) moves at
    ``u = (v, ahead·ω)`` in body axes, so a static obstacle in direction
    ``n = (cos θ_js, sin θ_js)`` gets closer at ``u·n``. Requiring
    ``u·n <= k_v (s - s_stop)`` (``s`` can approach ``s_stop`` only
    exponentially; above it only a fast approach is cut, below it the robot
    backs off) and changing ``u`` as little as possible gives the projection
    ``u' = u - λ n``, ``λ = max(0, u·n - k_v (s - s_stop))``: the approaching
    component is removed and the tangential one kept (part of the correction
    is a turn away from the obstacle), so a follower whose set point lies
    beyond the obstacle slides round it instead of stopping in front of it (a
    speed cap alone, :func:`safe_speed_limit`, leaves it stuck there).
    ``v_c (..., 2)``, ``s, theta_js (...)``; returns ``(..., 2)``.
    """
    return stack2(*safe_projection_terms(v_c[..., 0], v_c[..., 1], np.asarray(s), np.asarray(theta_js), ahead, k_v,
                                          s_stop))


def saturate_position_error(e: np.ndarray, max_along: float, max_across: float) -> np.ndarray:
    """Kinematic error (7) with its position part clipped, ``e1 ∈ [-a, a]``,
    ``e2 ∈ [-b, b]`` (``e3`` unchanged), for law (10) (not in the paper).

    (10) feeds ``k1 e1`` and ``k2 e2 / d`` straight into ``v_c``, ``ω_c``: a
    follower held back by an obstacle (or the safety term of
    :func:`safe_speed_limit`) for a second is metres behind its slot and
    would then race back at ``v_i + k1 e1`` (runaway speeds) along a line
    that cuts through the obstacle. With the errors clipped the catch-up is
    at most ``k1 a`` above the leader's speed and a set point far ahead no
    longer drowns the lateral (avoiding) part of the error. Inside the box the
    law is exactly (10). Shapes ``(..., 3)``.
    """
    return np.stack(
        (np.clip(e[..., 0], -max_along, max_along), np.clip(e[..., 1], -max_across, max_across), e[..., 2]),
        axis=-1,
    )


def safe_speed_limit(s: ArrayLike, theta_js: ArrayLike, k_v: float, s_stop: float) -> np.ndarray:
    """Forward-speed bound of the safety term (not in the paper).

    For a static obstacle the distance falls at ``-ṡ ≈ v cos θ_js`` (disc
    centre, rotation term neglected). Requiring ``-ṡ <= k_v (s - s_stop)``
    (a first-order barrier: ``s`` can approach ``s_stop`` only exponentially)
    bounds ``v <= k_v (s - s_stop)⁺ / cos θ_js`` while the obstacle is ahead
    (``cos θ_js > 0``); behind or abeam there is no bound (``+inf``). The
    caller takes ``v_c1 = min(v_c1, bound)``. Shapes ``(...)``.
    """
    return safe_speed_bound_terms(np.asarray(s), np.asarray(theta_js), k_v, s_stop)


# ---------------------------------------------------------------------------
# Actuation
# ---------------------------------------------------------------------------


def wheel_torques(tau_bar: np.ndarray, R: ArrayLike, r: ArrayLike) -> np.ndarray:
    """Wheel torques ``τ = B̄⁻¹ τ̄`` for ``B̄ = (1/r) [[1, 1], [R, -R]]``.

    ``τ_R = (r/2)(τ̄1 + τ̄2/R)``, ``τ_L = (r/2)(τ̄1 - τ̄2/R)``.
    ``tau_bar``: ``(..., 2)``; returns ``(..., 2)`` ``(τ_R, τ_L)``.

    The same equation as :func:`rise_formation_env.sim.dynamics.wheel_torques`
    (both call :func:`rise_formation_env.sim.dynamics.wheel_torque_pair`).
    """
    return stack2(*wheel_torque_terms(tau_bar[..., 0], tau_bar[..., 1], R, np.asarray(r)))
