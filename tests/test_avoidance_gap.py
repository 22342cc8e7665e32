"""knn_gap: passing side and shift from the free lanes among all k sensed points (the variant stabilised_gap
with obstacles.sensing k_nearest): the lane equations on hand-worked points, both backends on the same path,
and a hand-built cluster where the avoidance without it stalls and with it passes."""

import numpy as np
import pytest

from rise_formation_env import controllers
from rise_formation_env.bench import stress
from rise_formation_env.controllers import sample_steps


def _lanes(points, offset=0.0, radius=0.6, clearance=0.6, back=0.3, ahead=4.0):
    p = np.array(points, float).reshape(-1, 2)
    z = np.zeros(len(p))
    return sample_steps.gap_lane_terms(offset, p[:, 0], p[:, 1], z, z, np.ones(len(p)), radius, clearance, back,
                                       ahead)


def test_free_lane_is_zero_shift():
    assert _lanes([(2.0, 3.0)]) == (0.0, 0.0)  # a point 3 m to the left: the own lane is free


def test_one_point_dead_ahead_hand_worked():
    # edge point 1 m ahead -> assumed centre (1.6, 0); band |δ| < 1.2: lanes at +1.2 and -1.2
    left, right = _lanes([(1.0, 0.0)])
    assert left == pytest.approx(1.2) and right == pytest.approx(-1.2)
    # the own position 0.5 m left of the slot lane moves the band with it
    left, right = _lanes([(1.0, 0.0)], offset=0.5)
    assert left == pytest.approx(1.7) and right == pytest.approx(-0.7)


def test_lane_is_pushed_past_every_band_of_a_cluster():
    # assumed centres (1.6, 0) and (3, 1) (edge points 1 m ahead and 0.6 m short of (3, 1)): bands
    # |δ| < 1.2 and |δ - 1| < 1.2; left is pushed to 1.2, then past the second band to 2.2
    d = np.hypot(3.0, 1.0)
    left, right = _lanes([(1.0, 0.0), (3.0 * (d - 0.6) / d, 1.0 * (d - 0.6) / d)])
    assert left == pytest.approx(1.0 + 1.2) and right == pytest.approx(-1.2)
    # a point beyond gap_ahead or behind gap_back does not count
    assert _lanes([(6.0, 0.0)]) == (0.0, 0.0)
    assert _lanes([(-1.5, 0.0)]) == (0.0, 0.0)


def test_side_toward_the_nearer_free_lane_with_a_tie_margin():
    assert sample_steps.gap_side_terms(-1.0, 1.0, -2.0, 0.5) == 1.0
    assert sample_steps.gap_side_terms(1.0, 2.0, -1.0, 0.5) == -1.0
    assert sample_steps.gap_side_terms(-1.0, 1.2, -1.4, 0.5) == -1.0  # within the margin: kept


def test_static_point_is_not_moved_by_velocity_noise():
    # ground velocity (0.3, 0.2) m/s < still: static, approaches at -v_i along x only
    qx, qy = sample_steps.closest_approach_terms(2.0, 1.0, 0.3 - 2.0, 0.2, 2.0, 1.5, 0.75)
    assert (qx, qy) == (pytest.approx(0.0), pytest.approx(1.0))


def test_variant_switch():
    assert controllers.VARIANTS["nn_rise"]["stabilised_gap"]["knn_gap"] is True
    assert "knn_gap" not in controllers.VARIANTS["nn_rise"]["stabilised_high_gain"]
    assert controllers.policies.AVOIDANCE_GAINS["knn_gap"] is False


#: a cluster on F3's lane (y = 3.46): the obstacle of least predicted distance alone leaves F3 in front
#: of the second circle; at 2 m/s the formation meets it at t ~ 4 s
CLUSTER = stress.Layout("hand", 2.0, 0, 0, (
    {"center": [12.0, 2.63], "radius": 0.51}, {"center": [14.33, 4.34], "radius": 0.61},
    {"center": [14.86, 1.07], "radius": 0.35}, {"center": [17.93, 4.28], "radius": 0.45}), (), 14000)


def _outcome(gap, seed):
    r = stress.run_layout({"layout": CLUSTER.to_dict(), "controller": "nn_rise", "variant": "stabilised_high_gain",
                           "seeds": [seed], "params": {"knn_gap": gap}, "sensing": "k_nearest", "k": 4})
    return r


def test_hand_built_cluster_stalls_without_gap_selection_and_passes_with_it():
    old = _outcome(False, 1)
    assert old["stalled_seeds"] == 1 and old["collided_seeds"] == 0  # a follower held up and left behind
    new = _outcome(True, 1)
    assert new["ok"] and new["min_clearance_obstacles_m"] > 0.0


def test_committed_side_is_measured_from_the_own_position():
    # free lanes +2.3 / -2.4 from the slot lane: a tie from the slot lane, but a follower already 1.5 m to
    # the left is 0.8 m from the left lane and 3.9 m from the right one
    assert sample_steps.gap_side_terms(-1.0, 2.3, -2.4, 0.5) == -1.0
    assert sample_steps.gap_committed_side_terms(-1.0, -1.0, 2.3, -2.4, 1.5, 0.0, 0.5, 0.1) == 1.0
    # a tie from the own position: the kept side, else the sign of the previous shift, else the rule
    assert sample_steps.gap_committed_side_terms(-1.0, 1.0, 1.0, -1.2, 0.0, 0.5, 0.5, 0.1) == -1.0
    assert sample_steps.gap_committed_side_terms(0.0, -1.0, 1.0, -1.2, 0.0, 0.5, 0.5, 0.1) == 1.0
    assert sample_steps.gap_committed_side_terms(0.0, -1.0, 1.0, -1.2, 0.0, 0.05, 0.5, 0.1) == -1.0
    assert "gap_commit" not in controllers.VARIANTS["nn_rise"]["stabilised_gap"]  # opt-in (--param gap_commit=true)
    assert controllers.policies.AVOIDANCE_GAINS["gap_commit"] is False


#: two circles 0.82 m apart edge to edge (narrower than a body diameter plus the CBF margins) on and
#: beside F4's lane (y = -3.46), a third on F1's side, an overtaken mover on F4's lane; 5 m/s. Choosing
#: the side from the slot lane, F4 starts left into the narrow gap, passes the upper circle on its left,
#: and is sent back right across it when the encounter restarts: it is held in the gap and left behind
NARROW = stress.Layout("hand", 5.0, 1, 0, (
    {"center": [22.066, -1.674], "radius": 0.407}, {"center": [26.039, 2.285], "radius": 0.347},
    {"center": [22.009, -3.482], "radius": 0.580},
    {"center": [16.406, -3.464], "radius": 0.396, "velocity": [1.543, 0.0]}), (), 9500)


def test_narrow_gap_stall_without_commit_passes_with_it():  # stabilised_gap, then with --param gap_commit=true
    def run(commit):
        return stress.run_layout({"layout": NARROW.to_dict(), "controller": "nn_rise", "variant": "stabilised_gap",
                                  "seeds": [0], "params": {"gap_commit": commit}, "sensing": "k_nearest", "k": 4})
    old = run(False)
    assert old["stalled_seeds"] == 1 and old["collided_seeds"] == 0
    new = run(True)
    assert new["ok"] and new["min_clearance_obstacles_m"] > 0.0
