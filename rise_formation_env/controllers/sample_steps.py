"""The stateful steps of one control sample, each written once for both backends.

The laws of :mod:`.laws` are single equations; the functions here compose
them into the steps of a control sample that carry state from one sample to
the next: the NN's input vector (19), the printed obstacle avoidance
(37)-(46) and the stabilised avoidance's state machine (edge point, threat
level, passing side, latched level, lateral shift, law (10) about the shifted
set point, the fraction of ``v_c1`` a safety term cut). Each is a
:func:`~rise_formation_env.sim.elementwise.jitable` function: the numpy
policies (:mod:`.policies`) call it on ``(E, K)`` arrays, the compiled policy
kernel (:mod:`.sample_kernel`) on the scalars of one (environment, robot)
pair. A branch on the data is a :func:`~rise_formation_env.sim.elementwise.select`
(both sides are computed; the compiled scalar form picks one), a negation ``np.logical_not`` (``~`` is
not the negation of a Python bool); a branch on a
configuration switch (``paper``, ``capped``, ``no_reverse``, ``projection``)
is an ``if`` on a Python/numba bool. The previous state comes in as
arguments and the next state goes out as return values: the caller owns the
storage (attributes of the numpy policy, the packed state row of the kernel).

Shapes: every argument is a scalar or a broadcastable ``(...)`` array (the
numpy policies: ``(E, K)``, per-robot constants ``(K,)``, ``fresh (E, 1)``);
the return values have the broadcast shape.
"""

from __future__ import annotations

import numpy as np

from ..sim.dynamics import point_velocity
from ..sim.elementwise import clip, jitable, maximum, minimum, select, sign, wrap_angle
from ..sim.formation import kinematic_error_terms
from . import laws

__all__ = [
    "NN_INPUTS",
    "NN_INPUTS_LEADER",
    "nn_input_terms",
    "setpoint_error_terms",
    "printed_avoidance_terms",
    "stabilised_edge_terms",
    "sensed_edge_rate_terms",
    "stabilised_shift_terms",
    "stabilised_command_terms",
    "safety_term_terms",
    "blocked_fraction_terms",
    "closest_approach_terms",
    "gap_lane_terms",
    "gap_side_terms",
    "gap_committed_side_terms",
]

# the NN input of (19) and its sizes are defined with the torque laws (the env's inner loop builds it too)
from ..sim.tracking_laws import NN_INPUTS, NN_INPUTS_LEADER, nn_input_terms  # noqa: E402,F401  (re-exported)


@jitable
def setpoint_error_terms(L, psi, L_s, psi_s, theta_ij, e3):
    """Kinematic error (7) (:func:`~rise_formation_env.sim.formation.kinematic_error_terms`) about the
    set point ``(L_s, Ψ_s)``, ``e3 = wrap(θ_jr - θ_j)`` given: ``(e1, e2, e3, c, s)`` with
    ``c, s = cos, sin(Ψ_s + θ_ij)`` (shared with (10), (8), (44), (45))."""
    c = np.cos(psi_s + theta_ij)
    s = np.sin(psi_s + theta_ij)
    e1, e2 = kinematic_error_terms(L_s, c, s, L, np.cos(psi + theta_ij), np.sin(psi + theta_ij))
    return e1, e2, e3, c, s


@jitable
def printed_avoidance_terms(paper, follower, fresh, was_active, s_prev, ths_prev, side_prev, int1_prev, int2_prev,
                            s, ths, L, psi, L_d, psi_d, v_i, omega_i, omega, theta_ij, cos_ij, sin_ij, sin_ijr, e3,
                            vc1, vc2, dt, d, k1, k2, k3, s_d, K_L, K_psi, capped, shift_max, hysteresis,
                            jump_distance, jump_angle, G, kappa, beta_o):
    """Section III for a follower: ``paper`` (eq. (46) while ``s < s_d``) or the shifted set point
    tracked by (10) (``paper = False``: ``avoidance="shifted_setpoint"``).

    While ``s < s_d`` (and ``follower``) the avoidance is active: the side ``sgn(θ_js Ψ_d)``
    (:func:`.laws.avoidance_side_terms`, restarted at a new encounter: just engaged, ``fresh``,
    or a jump of ``s``/``θ_js`` beyond ``jump_distance``/``jump_angle``), the set point (37)
    (:func:`.laws.shifted_setpoint_terms`), the error (7) about it; ``paper``: ``ŝ̇`` by a backward
    difference (0 at a new encounter), the rates (41), ``Ĵ`` (44), ``H`` (45), the control
    velocity (46) with its integral (forward Euler; 0 when inactive); else (10) about the
    shifted set point. ``(vc1, vc2)``: the nominal (10), returned where (46) is inactive.

    Returns ``(v_c1, v_c2, L_d(t), Ψ_d(t), c, s, e1, e2, e3, active, side, I1, I2)``: the command,
    the set point and error used for ``v̇_c``, (8) and the NN (``c, s = cos, sin(Ψ_d(t) + θ_ij)``),
    and the next state (active, side, the integral of (46)); the caller stores ``s``, ``θ_js``.
    """
    active = (s < s_d) & follower
    jumped = (np.abs(s - s_prev) > jump_distance) | (np.abs(wrap_angle(ths - ths_prev)) > jump_angle)
    start = active & (np.logical_not(was_active) | fresh | jumped)
    side = laws.avoidance_side_terms(ths, psi_d, select(start, 0.0, side_prev), hysteresis)
    side = select(active, side, 0.0)
    L_s, psi_s, _xi = laws.shifted_setpoint_terms(L_d, psi_d, s, side, s_d, K_L, K_psi, capped, shift_max)
    es1, es2, es3, c, sn = setpoint_error_terms(L, psi, L_s, psi_s, theta_ij, e3)
    if paper:
        s_dot = select(start, 0.0, (s - s_prev) / dt)  # laws.distance_rate_estimate
        dL, dP = laws.setpoint_rate_terms(s, s_dot, psi_d, side, s_d, K_L, K_psi, capped, shift_max)
        J1, J2 = laws.setpoint_motion_terms(L_s, c, sn, dL, dP)
        H1, H2 = laws.avoidance_drift_terms(v_i, omega_i, omega, L_s, c, sn, cos_ij, sin_ij, es1, es2)
        I1 = select(start, 0.0, int1_prev)
        I2 = select(start, 0.0, int2_prev)
        u1, u2 = laws.avoidance_velocity_terms(H1, H2, J1, J2, es1, es2, I1, I2, d, G, kappa)
        I1 = select(active, laws.avoidance_integral_terms(I1, es1, dt, G, kappa, beta_o), 0.0)
        I2 = select(active, laws.avoidance_integral_terms(I2, es2, dt, G, kappa, beta_o), 0.0)
        vc1 = select(active, u1, vc1)
        vc2 = select(active, u2, vc2)
    else:  # (10) about the shifted set point; the integral of (46) is unused
        vc1, vc2 = laws.follower_velocity_terms(v_i, omega_i, L_s, c, sn, cos_ij, sin_ijr, es1, es2, es3, d, k1, k2,
                                                k3)
        I1 = int1_prev
        I2 = int2_prev
    return vc1, vc2, L_s, psi_s, c, sn, es1, es2, es3, active, side, I1, I2


@jitable
def stabilised_edge_terms(fresh, s_prev, ths_prev, p1_prev, p2_prev, pdot1_prev, pdot2_prev, s, ths, v, omega, v_i,
                          omega_i, theta_ij, ahead, dt, rate_tau, jump_distance, jump_angle):
    """``avoidance="stabilised"`` step 1 (paper sensing): the nearest edge point ``p`` in the
    leader-aligned axes (:func:`.laws.edge_point_terms`) and its velocity relative to the formation
    (:func:`.laws.formation_relative_velocity_terms` with the own disc-centre velocity
    :func:`rise_formation_env.sim.dynamics.point_velocity`, eq. 2, low-passed with ``rate_tau``); restarted from 0 (moving
    with the formation, as the neighbours do) when the nearest object changes (``fresh`` or a jump of
    ``s``/``θ_js``). Returns ``(p1, p2, ṗ1, ṗ2, jumped)``."""
    jumped = fresh | (np.abs(s - s_prev) > jump_distance) | (np.abs(wrap_angle(ths - ths_prev)) > jump_angle)
    p1, p2 = laws.edge_point_terms(s, ths, theta_ij)
    u1, u2 = point_velocity(np.sin(-theta_ij), np.cos(-theta_ij), v, omega, ahead)
    raw1, raw2 = laws.formation_relative_velocity_terms(p1, p2, p1_prev, p2_prev, dt, omega_i, u1, u2, v_i)
    pd1 = select(jumped, 0.0, laws.lowpass_terms(pdot1_prev, raw1, dt, rate_tau))
    pd2 = select(jumped, 0.0, laws.lowpass_terms(pdot2_prev, raw2, dt, rate_tau))
    return p1, p2, pd1, pd2, jumped


@jitable
def sensed_edge_rate_terms(fresh, keep_encounter, p1_prev, p2_prev, pdot1_prev, pdot2_prev, p1, p2, raw1, raw2, dt,
                           rate_tau, jump_distance):
    """``avoidance="stabilised"`` step 1 with ``k_nearest`` sensing: the threat point ``p`` (chosen by the
    caller among the sensed points) and its measured formation-relative velocity ``raw``, low-passed with
    ``rate_tau`` (:func:`.laws.lowpass_terms`) and restarted from the measurement when the point jumps by
    more than ``jump_distance`` (or ``fresh``). Returns ``(ṗ1, ṗ2, restart)``: the encounter restarts on
    a jump, or only when ``fresh`` with ``keep_encounter`` (``knn_keep_encounter``)."""
    jumped = fresh | (np.hypot(p1 - p1_prev, p2 - p2_prev) > jump_distance)
    pd1 = select(jumped, raw1, laws.lowpass_terms(pdot1_prev, raw1, dt, rate_tau))
    pd2 = select(jumped, raw2, laws.lowpass_terms(pdot2_prev, raw2, dt, rate_tau))
    restart = fresh if keep_encounter else jumped
    return pd1, pd2, restart


@jitable
def closest_approach_terms(px, py, vx, vy, v_i, horizon, still):
    """The point of least distance over ``[0, T]`` at constant velocity ``ṗ`` relative to the formation,
    ``p + ṗ τ*`` with ``τ* = clip(-p·ṗ / |ṗ|², 0, T)`` (the point of :func:`.laws.predicted_distance_terms`).
    A point whose ground velocity ``ṗ + (v_i, 0)`` is slower than ``still`` (m/s) is taken as static,
    ``ṗ = (-v_i, 0)``, so that the velocity noise does not move a static obstacle sideways.
    Returns ``(q_x, q_y)``; element-wise."""
    gx = vx + v_i
    static = gx * gx + vy * vy < still * still
    vx = select(static, -v_i, vx)
    vy = select(static, 0.0, vy)
    vv = vx * vx + vy * vy
    tau = clip(-(px * vx + py * vy) / select(vv > 0.0, vv, 1.0), 0.0, horizon)
    return px + vx * tau, py + vy * tau


@jitable
def gap_lane_terms(offset, px, py, dx, dy, valid, radius, clearance, x_back, x_ahead):
    """The free lanes left and right of the follower's own lane among all ``k`` sensed obstacle points
    (``knn_gap``; not in the paper): the lateral set-point shifts ``(δ_left >= 0, δ_right <= 0)`` (m) of
    the nearest lanes, parallel to the leader's heading, that pass every relevant point on that side.

    Each sensed point ``p_i`` (leader-aligned axes, from the own disc centre) is taken as the
    nearest edge point of a disc of assumed radius ``ρ = radius`` behind it, centre
    ``c_i = p_i + ρ p_i / |p_i| + d_i``, moved by ``d_i`` to where it is closest to the follower
    (:func:`closest_approach_terms` minus ``p_i``): exact in direction for a circle, and for a point
    beside the follower (``p_x = 0``) the blocked band below is exact whatever the true radius, so a
    larger obstacle is followed along its edge. A lane at lateral offset ``δ`` from the follower's slot
    lane is blocked by ``i`` when ``|δ - y_i| < ρ + clearance`` with ``y_i = offset + c_{i,y}``
    (``offset``: the follower's own lateral position relative to its slot lane) and ``i`` is
    relevant: ``valid`` and its disc overlaps ``-x_back <= x <= x_ahead`` ahead of the follower.
    ``δ_left`` starts at 0 and is pushed to ``y_i + ρ + clearance`` past every blocking band,
    ``δ_right`` the same to the right; ``k`` passes over the ``k`` points reach the fixed point (each
    pass clears at least the next band). Constraint axis first: ``px, py, dx, dy, valid`` ``(k,)``
    (numba) or ``(k, ...)`` (numpy); ``offset`` scalar or ``(...)``. Returns ``(δ_left, δ_right)``.
    """
    k = px.shape[0]
    half = radius + clearance
    left = 0.0 * offset
    right = 0.0 * offset
    for _ in range(k):
        for i in range(k):
            dist = np.sqrt(px[i] * px[i] + py[i] * py[i])
            scale = 1.0 + radius / maximum(dist, 1e-6)
            cx = px[i] * scale + dx[i]
            cy = offset + py[i] * scale + dy[i]
            near = (valid[i] > 0.5) & (cx + radius >= -x_back) & (cx - radius <= x_ahead)
            left = select(near & (np.abs(left - cy) < half), cy + half, left)
            right = select(near & (np.abs(right - cy) < half), cy - half, right)
    return left, right


@jitable
def gap_side_terms(side, left, right, tie):
    """``knn_gap`` passing side at the start of an encounter: toward the free lane of the smaller
    shift (:func:`gap_lane_terms`) when it is smaller by more than ``tie`` (m), else ``side`` (the
    rule of :func:`.laws.passing_side_terms`)."""
    return select(left + tie < -right, 1.0, select(-right + tie < left, -1.0, side))


@jitable
def gap_committed_side_terms(side_prev, rule, left, right, own, delta_prev, tie, hold):
    """``gap_commit`` passing side at the start of an encounter (``knn_gap``; not in the paper): toward
    the free lane (:func:`gap_lane_terms`) nearer the follower's **own** lateral position ``own`` (m,
    from its slot lane), ``+1`` if ``|δ_left - own| + tie < |δ_right - own|``, ``-1`` the other way
    round; within ``tie`` the side it is on: ``side_prev`` when not 0, else ``sgn(δ_prev)`` while the
    previous shift ``|δ_prev| > hold`` (m; an encounter that ended a moment ago and restarts, or a
    short disengagement by a noisy threat point), else ``rule`` (:func:`stabilised_shift_terms` passes
    the outward side ``sgn(Ψ_d)``: within the tie the point is about dead ahead, where the sign of
    its noisy lateral position would flip the side from one restart to the next).

    Measured from the slot lane (:func:`gap_side_terms`) a follower already half past an obstacle can
    be sent back across it; from its own position the side it has committed to stays the cheaper one."""
    kept = select(side_prev != 0.0, side_prev, select(np.abs(delta_prev) > hold, sign(delta_prev), rule))
    to_left = np.abs(left - own)
    to_right = np.abs(right - own)
    return select(to_left + tie < to_right, 1.0, select(to_right + tie < to_left, -1.0, kept))


@jitable
def stabilised_shift_terms(follower, restart, was_engaged, side_prev, level_prev, extra_prev, block_prev, delta_prev,
                           p1, p2, pd1, pd2, psi_d, v_i, dt, look_ahead, s_d, s_full, tie, flip_margin,
                           shift_lateral_max, shift_lateral_cap, shift_block_rate, shift_rate_max, shift_rate_speed,
                           tau_attack, tau_release, gap, gap_left, gap_right, gap_tie, gap_cap, gap_commit, gap_own,
                           gap_hold):
    """``avoidance="stabilised"`` steps 2-4, the encounter's state machine, from the edge point ``p``
    and its formation-relative velocity ``ṗ`` (step 1).

    2. threat level ``λ`` (:func:`.laws.threat_level_terms`) of the distance predicted over
       ``look_ahead`` (:func:`.laws.predicted_distance_terms`); engaged while ``λ > 0`` (followers);
       an encounter starts when it engages or on ``restart`` (a new nearest object);
    3. passing side: chosen when the encounter starts (:func:`.laws.passing_side_terms`), then
       kept (:func:`.laws.keep_side_terms`); 0 when not engaged;
    4. the level latched (not decreasing) while the point is ahead and coming back along the
       formation; the extra shift grown at ``shift_block_rate`` times the fraction of ``v_c1`` the
       safety term cut (``block_prev``) while the side is kept, capped at ``shift_lateral_cap -
       shift_lateral_max``; the lateral shift ``δ`` toward ``side (shift_lateral_max λ + extra)``
       (:func:`.laws.lateral_shift_terms`, rate ``<= min(shift_rate_max, shift_rate_speed |v_i|)``).

    With ``gap`` (``knn_gap``: the free lanes ``gap_left``/``gap_right`` of :func:`gap_lane_terms`
    over all k sensed points), the side at the start of an encounter is the one of the smaller
    free-lane shift (:func:`gap_side_terms`, ties within ``gap_tie`` to the rule above), and the
    shift's target is at least the free lane on the kept side: ``side max(shift_lateral_max λ +
    extra, |δ_side|)``, at most ``gap_cap`` m -- a cluster or a large obstacle is passed on a lane
    clear of all its points instead of by a fixed shift that can end in front of one of them. With
    ``gap_commit`` as well, the side is the one of the free lane nearer the follower's own lateral
    position ``gap_own`` (:func:`gap_committed_side_terms`; ties: the side it is on, while its previous
    shift exceeds ``gap_hold`` m, else outward ``sgn(Ψ_d)``), so a restart of the encounter does not
    send it back across.

    Returns ``(δ, engaged, side, level, extra)``.
    """
    s_p = laws.predicted_distance_terms(p1, p2, pd1, pd2, look_ahead)
    lam = select(follower, laws.threat_level_terms(s_p, s_d, s_full), 0.0)
    engaged = lam > 0.0
    start = engaged & (np.logical_not(was_engaged) | restart)
    first = laws.passing_side_terms(p2, psi_d, tie)
    if gap and gap_commit:  # the free lane nearer the own position; ties: the side it is on, else outward
        outward = select(sign(psi_d) != 0.0, sign(psi_d), 1.0)  # not -sgn(p_y): a tie is a point dead ahead
        first = gap_committed_side_terms(side_prev, outward, gap_left, gap_right, gap_own, delta_prev, gap_tie,
                                         gap_hold)
    elif gap:  # the side of the nearer free lane; within gap_tie the kept side (a restart), else the rule
        first = gap_side_terms(select(side_prev != 0.0, side_prev, first), gap_left, gap_right, gap_tie)
    side = select(start | (side_prev == 0.0), first, laws.keep_side_terms(side_prev, p2, flip_margin))
    side = select(engaged, side, 0.0)
    coming = (p1 > 0.0) & (pd1 < 0.0)  # ahead and coming back along the formation
    level = select(start | np.logical_not(coming), lam, maximum(level_prev, lam))
    level = select(engaged, level, 0.0)
    same = engaged & np.logical_not(start) & (side == side_prev)
    extra = select(same, extra_prev + dt * shift_block_rate * block_prev, 0.0)
    extra = minimum(extra, shift_lateral_cap - shift_lateral_max)
    target = side * (shift_lateral_max * level + extra)
    if gap:  # at least the free lane on the kept side
        lane = select(side > 0.0, gap_left, -gap_right)
        target = side * minimum(maximum(side * target, lane), gap_cap)
    rate = minimum(shift_rate_max, shift_rate_speed * np.abs(v_i))  # |delta_dot| bound
    delta = select(follower, laws.lateral_shift_terms(delta_prev, target, dt, tau_attack, tau_release, rate), 0.0)
    return delta, engaged, side, level, extra


@jitable
def stabilised_command_terms(L, psi, L_d, psi_d, shift, theta_ij, cos_ij, sin_ijr, e3, v_i, omega_i, d, k1, k2, k3,
                             error_max_along, error_max_across, no_reverse):
    """``avoidance="stabilised"`` step 5: law (10) (:func:`.laws.follower_velocity_terms`) about the
    slot moved ``shift`` m sideways (:func:`.laws.lateral_setpoint_terms`), with the position error
    clipped to ``|e1| <= error_max_along``, ``|e2| <= error_max_across`` and, with ``no_reverse``,
    ``v_c1 >= 0``. Returns ``(v_c1, v_c2, L_d(t), Ψ_d(t), c, s, e1, e2, e3)`` (``c, s = cos, sin(Ψ_d(t) +
    θ_ij)``)."""
    L_s, psi_s = laws.lateral_setpoint_terms(L_d, psi_d, shift)
    es1, es2, es3, c, sn = setpoint_error_terms(L, psi, L_s, psi_s, theta_ij, e3)
    es1 = clip(es1, -error_max_along, error_max_along)
    es2 = clip(es2, -error_max_across, error_max_across)
    vc1, vc2 = laws.follower_velocity_terms(v_i, omega_i, L_s, c, sn, cos_ij, sin_ijr, es1, es2, es3, d, k1, k2, k3)
    if no_reverse:  # a follower ahead of its slot waits for it rather than backing into it
        vc1 = maximum(vc1, 0.0)
    return vc1, vc2, L_s, psi_s, c, sn, es1, es2, es3


@jitable
def safety_term_terms(vc1, vc2, s, ths, follower, projection, ahead, k_v, s_stop):
    """``avoidance="stabilised"`` step 6 (paper sensing): the safety term on a follower's ``v_c``,
    :func:`.laws.safe_projection_terms` (``projection``) or the forward-speed cap
    :func:`.laws.safe_speed_bound_terms`; the leader's ``v_c`` unchanged. Returns ``(v_c1', v_c2')``."""
    if projection:
        u1, u2 = laws.safe_projection_terms(vc1, vc2, s, ths, ahead, k_v, s_stop)
    else:
        u1 = minimum(vc1, laws.safe_speed_bound_terms(s, ths, k_v, s_stop))
        u2 = vc2
    return select(follower, u1, vc1), select(follower, u2, vc2)


@jitable
def blocked_fraction_terms(vc1, vc1_safe, engaged):
    """The fraction of the nominal ``v_c1`` a safety term cut, ``clip((v_c1 - v_c1') / max(|v_c1|, 1e-6), 0, 1)``
    while ``engaged`` (else 0): what grows the stabilised shift's extra (step 4)."""
    cut = vc1 - vc1_safe
    block = select(cut > 0.0, cut / maximum(np.abs(vc1), 1e-6), 0.0)
    return select(engaged, clip(block, 0.0, 1.0), 0.0)
