"""The stabilised obstacle avoidance (``avoidance="stabilised"``, the ``stabilised*``
variants): hand-worked checks of its laws and Scenario II closed-loop runs.

The printed law (37)-(46) is ``avoidance="paper"`` and stays untouched
(``tests/test_controllers.py::test_printed_avoidance_runs_and_reports``).
Scenario II numbers for the report: ``python -m
rise_formation_env.report.stability --scenario2``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.report import stability as analysis
from rise_formation_env.controllers import laws

# ---------------------------------------------------------------------------
# Laws
# ---------------------------------------------------------------------------


def test_edge_point_in_leader_axes():
    # s = 2, theta_js = 0.3 from the follower's heading, theta_ij = theta_i - theta_j = 0.1:
    # bearing from the leader's heading phi = 0.3 - 0.1 = 0.2 -> p = 2 (cos 0.2, sin 0.2)
    p = laws.edge_point_leader_frame(2.0, 0.3, 0.1)
    np.testing.assert_allclose(p, [2 * math.cos(0.2), 2 * math.sin(0.2)], rtol=1e-15)


def test_body_point_velocity_hand_values():
    # v = 1, omega = 2, heading pi/2, point 0.2 m ahead: (cos, sin) = (0, 1)
    # -> v (0, 1) + 0.2 * 2 * (-1, 0) = (-0.4, 1)
    np.testing.assert_allclose(laws.body_point_velocity(1.0, 2.0, np.pi / 2, 0.2), [-0.4, 1.0], atol=1e-15)


def test_formation_relative_velocity_static_obstacle_and_neighbour():
    dt = 0.001
    # the follower drives at 5 m/s along the leader's heading toward a static point 2 m ahead
    p_prev, p = np.array([2.0, 0.3]), np.array([2.0 - 5 * dt, 0.3])
    u_j = np.array([5.0, 0.0])
    np.testing.assert_allclose(laws.formation_relative_velocity(p, p_prev, dt, 0.0, u_j, 5.0), [-5.0, 0.0],
                               atol=1e-9)
    # a neighbour moving with the formation: p constant -> 0, whatever the follower's own speed
    np.testing.assert_allclose(laws.formation_relative_velocity(p, p, dt, 0.0, u_j, 5.0), [0.0, 0.0], atol=1e-12)
    # the leader turns at 1 rad/s: a point fixed in the ground frame, seen in the turning axes,
    # rotates by -omega_i dt; the correction omega_i x p restores the ground velocity
    w, q = 1.0, np.array([1.0, 0.0])
    q_rot = np.array([math.cos(-w * dt), math.sin(-w * dt)])
    got = laws.formation_relative_velocity(q_rot, q, dt, w, np.zeros(2), 0.0)
    np.testing.assert_allclose(got, [0.0, 0.0], atol=1e-3)


def test_lowpass_step_exact_discretisation():
    # tau = dt / ln 2 -> a = 1 - exp(-ln 2) = 1/2
    assert laws.lowpass_step(np.array(0.0), 1.0, 0.001, 0.001 / math.log(2.0)) == pytest.approx(0.5)


def test_predicted_distance_hand_values():
    # p = (3, 0.2) closing at (-5, 0): tau* = 3*5/25 = 0.6 s
    p, v = np.array([3.0, 0.2]), np.array([-5.0, 0.0])
    assert laws.predicted_distance(p, v, 1.0) == pytest.approx(0.2)           # closest approach
    assert laws.predicted_distance(p, v, 0.5) == pytest.approx(math.hypot(0.5, 0.2))  # horizon end
    assert laws.predicted_distance(p, -v, 1.0) == pytest.approx(math.hypot(3.0, 0.2))  # receding: s itself
    assert laws.predicted_distance(p, np.zeros(2), 1.0) == pytest.approx(math.hypot(3.0, 0.2))  # at rest
    # never above the present distance, batched
    rng = np.random.default_rng(0)
    P, V = rng.normal(size=(50, 2)), rng.normal(size=(50, 2)) * 5
    assert np.all(laws.predicted_distance(P, V, 0.5) <= np.hypot(P[:, 0], P[:, 1]) + 1e-12)


def test_threat_level_bounded_smooth_and_zero_outside_the_zone():
    s_d, s_full = 1.5, 0.5
    assert laws.threat_level(1.5, s_d, s_full) == 0.0 and laws.threat_level(3.0, s_d, s_full) == 0.0
    assert laws.threat_level(0.5, s_d, s_full) == 1.0 and laws.threat_level(0.05, s_d, s_full) == 1.0
    assert laws.threat_level(1.0, s_d, s_full) == pytest.approx(0.5)  # S(1/2) = 1/4 (3 - 1) = 1/2
    # C1: zero slope at both ends (the printed (37) factor is unbounded as s -> 0)
    h = 1e-6
    for s0 in (s_d, s_full):
        assert abs(laws.threat_level(s0 - h, s_d, s_full) - laws.threat_level(s0 + h, s_d, s_full)) < 1e-9


def test_passing_side_and_its_hysteresis():
    psi = np.array([2.0, 2.0, 2.0, -2.0])
    p = np.array([[1.0, 0.5], [1.0, -0.5], [1.0, 0.05], [1.0, -0.05]])
    # away from the obstacle; dead ahead (|p_y| < 0.1): outward, sgn(Psi_d)
    np.testing.assert_array_equal(laws.passing_side(p, psi, 0.1), [-1, 1, 1, -1])
    # kept while the obstacle stays on its side, flipped once it has crossed by > 0.4 m
    side = np.array([1.0, 1.0, 1.0, -1.0])
    q = np.array([[1.0, -0.3], [1.0, 0.3], [1.0, 0.5], [1.0, -0.5]])
    np.testing.assert_array_equal(laws.keep_side(side, q, 0.4), [1, 1, -1, 1])


def test_lateral_shift_step_attack_release_and_rate_bound():
    dt = 0.001
    a = 1 - math.exp(-dt / 0.05)
    r = 1 - math.exp(-dt / 0.6)
    # growing toward the target: fast; releasing or reversing: slow
    assert laws.lateral_shift_step(np.array(0.0), 1.0, dt, 0.05, 0.6) == pytest.approx(a)
    assert laws.lateral_shift_step(np.array(1.0), 0.0, dt, 0.05, 0.6) == pytest.approx(1 - r)
    assert laws.lateral_shift_step(np.array(0.5), -1.0, dt, 0.05, 0.6) == pytest.approx(0.5 - 1.5 * r)
    # rate bound 5 m/s: at most 5 mm per sample
    assert laws.lateral_shift_step(np.array(0.0), 10.0, dt, 0.05, 0.6, 5.0) == pytest.approx(0.005)


def test_laterally_shifted_setpoint_moves_the_slot_sideways_only():
    L_d, psi_d, delta = 2.0, 2 * np.pi / 3, 0.5
    L_t, p_t = laws.laterally_shifted_setpoint(L_d, psi_d, delta)
    # slot (-1, sqrt 3) -> (-1, sqrt 3 + 0.5): L = sqrt(1 + (sqrt 3 + .5)^2)
    assert L_t == pytest.approx(math.sqrt(1 + (math.sqrt(3) + 0.5) ** 2))
    np.testing.assert_allclose([L_t * math.cos(p_t) - L_d * math.cos(psi_d),
                                L_t * math.sin(p_t) - L_d * math.sin(psi_d)], [0.0, delta], atol=1e-14)
    assert laws.laterally_shifted_setpoint(L_d, psi_d, 0.0) == pytest.approx((L_d, psi_d))


def test_safe_velocity_projection():
    a, k_v, s_stop = 0.2, 6.0, 0.5
    # dead ahead, s = 1: the disc centre may close at 6 (1 - 0.5) = 3 m/s: v 5 -> 3, omega unchanged
    np.testing.assert_allclose(laws.safe_velocity_projection(np.array([5.0, 0.7]), 1.0, 0.0, a, k_v, s_stop),
                               [3.0, 0.7], atol=1e-12)
    # behind, or far: unchanged
    vc = np.array([5.0, 0.7])
    np.testing.assert_array_equal(laws.safe_velocity_projection(vc, 1.0, np.pi, a, k_v, s_stop), vc)
    np.testing.assert_array_equal(laws.safe_velocity_projection(vc, 4.0, 0.3, a, k_v, s_stop), vc)
    # obstacle 45 deg to the right, s = 0.6 (limit 0.6 m/s): afterwards the disc centre closes at
    # exactly the limit, its tangential velocity is unchanged and the robot turns away (left)
    th = -np.pi / 4
    out = laws.safe_velocity_projection(vc, 0.6, th, a, k_v, s_stop)
    n, t = np.array([math.cos(th), math.sin(th)]), np.array([-math.sin(th), math.cos(th)])
    u0, u1 = np.array([vc[0], a * vc[1]]), np.array([out[0], a * out[1]])
    assert u1 @ n == pytest.approx(k_v * (0.6 - s_stop))
    assert u1 @ t == pytest.approx(u0 @ t)
    assert out[1] > vc[1]
    # inside the margin the robot backs off
    assert laws.safe_velocity_projection(np.array([0.0, 0.0]), 0.4, 0.0, a, k_v, s_stop)[0] < 0
    # the speed-cap alternative: v <= k_v (s - s_stop) / cos(theta_js) ahead, none behind
    assert laws.safe_speed_limit(1.0, 0.0, k_v, s_stop) == pytest.approx(3.0)
    assert laws.safe_speed_limit(1.0, np.pi / 3, k_v, s_stop) == pytest.approx(6.0)
    assert laws.safe_speed_limit(1.0, 2.0, k_v, s_stop) == np.inf


def test_saturate_position_error():
    e = np.array([[3.0, -2.0, 0.4], [0.2, 0.1, -0.3]])
    np.testing.assert_array_equal(laws.saturate_position_error(e, 1.0, 1.5), [[1.0, -1.5, 0.4], [0.2, 0.1, -0.3]])


# ---------------------------------------------------------------------------
# Policy
# ---------------------------------------------------------------------------


def test_stabilised_variants_use_the_stabilised_avoidance_and_paper_stays_printed():
    env = rfe.parallel_env("paper_scenario2", max_cycles=10)
    for name in ("nn_rise", "nn", "computed_torque"):
        assert controllers.make(name, env, variant="stabilised").avoidance == "stabilised"
        assert controllers.make(name, env, variant="paper").avoidance == "paper"
    assert controllers.make("nn_rise", env, variant="stabilised_high_gain").avoidance == "stabilised"
    assert controllers.make("nn_rise", rfe.parallel_env("paper_scenario1_ideal"), variant="stabilised").avoidance is None
    with pytest.raises(ValueError, match="shift_lateral_cap"):
        controllers.make("nn_rise", env, variant="stabilised", shift_lateral_cap=0.5)
    with pytest.raises(ValueError, match="safety"):
        controllers.make("nn_rise", env, variant="stabilised", safety="brake")


def test_away_from_obstacles_the_stabilised_avoidance_is_law_10():
    # No obstacle within s_d and errors inside the clip box: the same actions as without avoidance.
    env = rfe.parallel_env("paper_scenario2", max_cycles=200, noise=False, disturbance=False)
    p1 = controllers.make("nn_rise", env, variant="stabilised_high_gain")
    p2 = controllers.make("nn_rise", env, variant="stabilised_high_gain", avoidance=None)
    obs, _ = env.reset(seed=0)
    p1.reset(seed=0)
    p2.reset(seed=0)
    for _ in range(200):
        a1, a2 = p1.act(obs), p2.act(obs)
        for x in a1:
            np.testing.assert_array_equal(a1[x], a2[x])
        obs, *_ = env.step(a1)
    assert not p1.av_active.any()


def test_act_matches_act_batch_during_an_encounter():
    # An obstacle in F1's path 3 m ahead: the avoidance engages within the first second.
    over = {"obstacles.circles": [{"center": [4.0, 1.9], "radius": 0.5}], "robot.tau_max": 1000.0}
    env = rfe.parallel_env("paper_scenario2", max_cycles=700, **over)
    pol = controllers.make("nn_rise", env, variant="stabilised_high_gain")
    pol_b = controllers.make("nn_rise", env, variant="stabilised_high_gain")
    obs, _ = env.reset(seed=1)
    pol.reset(seed=1)
    pol_b.reset_batch(np.ones(3, bool), [1, 1, 1], num_envs=3)
    k1 = pol.agents.index("F1")
    engaged = False
    for _ in range(700):
        a = pol.act(obs)
        ab = pol_b.act_batch(np.stack([np.stack([obs[x] for x in pol.agents])] * 3))
        for k, x in enumerate(pol.agents):
            for e in range(3):
                np.testing.assert_array_equal(ab[e, k], a[x])
        engaged |= bool(pol.av_active[0, k1])
        obs, *_ = env.step(a)
    assert engaged


# ---------------------------------------------------------------------------
# Scenario II, closed loop (batched env: one environment per seed)
# ---------------------------------------------------------------------------

SEEDS = (0, 1, 2, 3, 4)


@pytest.mark.parametrize("noise", [True, False], ids=["noise_on", "noise_off"])
def test_scenario2_no_collision_and_back_in_formation(noise):
    # Scenario II as configured (noise and disturbances on), and with both off.
    r = analysis.scenario2_summary("nn_rise", "stabilised_high_gain", SEEDS, noise=noise)
    assert not any(r["diverged"]), r["divergence"]
    assert r["t_end"] == [20.0] * len(SEEDS)
    assert not any(r["collision"])
    assert min(r["clear_obstacles"]) > 0.05, r     # measured >= 0.14 m
    assert min(r["clear_robots"]) > 0.3, r         # measured >= 0.7 m
    # Remark 10: the followers are back in their slots (errors over the last second)
    assert max(r["err_end"]) < (0.1 if noise else 0.02), r["err_end"]
