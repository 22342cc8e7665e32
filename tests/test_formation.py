"""Formation geometry (eqs. 5-8) against hand-worked values, presets and graph validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rise_formation_env.sim.config import ConfigError, load_scenario
from rise_formation_env.sim.formation import (
    FollowerSpec,
    FormationConfig,
    axle_centre,
    build_graph,
    desired_positions,
    kinematic_error,
    reference_heading_rate,
    reference_position,
    separation_bearing,
    wrap_angle,
)

D = 0.4
S3 = math.sqrt(3.0)
C10, S10 = math.cos(math.radians(10)), math.sin(math.radians(10))


# ---------------------------------------------------------------------------
# (5)-(7)
# ---------------------------------------------------------------------------


def test_follower_at_its_reference_has_zero_error():
    """Leader front at the origin heading 0, d = 0.4: rear at (-0.4, 0).
    L_d = 2, Psi_d = 120 deg -> reference (-0.4 + 2 cos 120, 2 sin 120) = (-1.4, sqrt 3)."""
    leader = np.array([0.0, 0.0, 0.0])
    ref = reference_position(leader, D, 2.0, math.radians(120))
    np.testing.assert_allclose(ref, [-1.4, S3], atol=1e-12)
    follower = np.array([-1.4, S3, 0.0])
    L, psi = separation_bearing(leader, follower, D)
    assert L == pytest.approx(2.0, abs=1e-12)
    assert psi == pytest.approx(math.radians(120), abs=1e-12)
    e = kinematic_error(2.0, math.radians(120), L, psi, 0.0, 0.0)
    np.testing.assert_allclose(e, [0.0, 0.0, 0.0], atol=1e-12)


def test_displaced_follower_hand_worked_error():
    """Follower displaced by (+0.3, -0.1) from its reference, heading 10 deg, theta_jr = 0.

    (e1, e2) are the components of (reference - actual) = (-0.3, 0.1) in the follower frame:
    e1 = cos10 (-0.3) + sin10 (0.1) = -0.295442326 + 0.017364818 = -0.278077508
    e2 = -sin10 (-0.3) + cos10 (0.1) = 0.052094453 + 0.098480775 = 0.150575229
    e3 = theta_jr - theta_j = -10 deg = -0.174532925.
    Separation/bearing: rear (-0.4, 0) -> follower (-1.1, sqrt3 - 0.1) = (-0.7, 1.632050808):
    L = sqrt(0.49 + 2.663589838) = sqrt(3.153589838) = 1.775834969;
    Psi = pi - atan(1.632050808 / 0.7) = pi - atan(2.331501154) = pi - 1.165620048 = 1.975972606 rad.
    """
    leader = np.array([0.0, 0.0, 0.0])
    follower = np.array([-1.1, S3 - 0.1, math.radians(10)])
    L, psi = separation_bearing(leader, follower, D)
    assert L == pytest.approx(1.775834969, abs=1e-8)
    assert psi == pytest.approx(1.975972606, abs=1e-8)
    th_ij = 0.0 - math.radians(10)
    e = kinematic_error(2.0, math.radians(120), L, psi, th_ij, 0.0 - math.radians(10))
    np.testing.assert_allclose(e, [-0.278077508, 0.150575229, -0.174532925], atol=1e-8)
    assert C10 * -0.3 + S10 * 0.1 == pytest.approx(-0.278077508, abs=1e-9)


def test_geometry_is_frame_invariant():
    """Translating and rotating leader and follower together leaves L, Psi and e unchanged."""
    rng = np.random.default_rng(0)
    lq = rng.normal(size=(50, 3))
    fq = rng.normal(size=(50, 3)) * 3
    rot, shift = 1.234, np.array([5.0, -7.0])
    c, s = math.cos(rot), math.sin(rot)

    def move(q):
        xy = q[:, :2] @ np.array([[c, s], [-s, c]]) + shift
        return np.column_stack((xy, q[:, 2] + rot))

    L1, p1 = separation_bearing(lq, fq, D)
    L2, p2 = separation_bearing(move(lq), move(fq), D)
    np.testing.assert_allclose(L1, L2, atol=1e-11)
    np.testing.assert_allclose(wrap_angle(p1 - p2), 0.0, atol=1e-11)
    th_ij = lq[:, 2] - fq[:, 2]
    e1 = kinematic_error(2.0, 2.0, L1, p1, th_ij, 0.3)
    e2 = kinematic_error(2.0, 2.0, L2, p2, th_ij, 0.3)
    np.testing.assert_allclose(e1, e2, atol=1e-11)


def test_separation_bearing_inverts_eq6():
    """(6) with (L, Psi) reproduces the follower position; Psi is wrapped to [-pi, pi]."""
    rng = np.random.default_rng(1)
    lq = rng.normal(size=(100, 3)) * 4
    L = rng.uniform(0.1, 5, 100)
    psi = rng.uniform(-math.pi, math.pi, 100)
    pos = reference_position(lq, D, L, psi)  # (6) has the same form as (5)
    Lm, pm = separation_bearing(lq, np.column_stack((pos, np.zeros(100))), D)
    np.testing.assert_allclose(Lm, L, atol=1e-10)
    np.testing.assert_allclose(pm, psi, atol=1e-10)
    assert np.all(np.abs(pm) <= math.pi)


def test_kinematic_error_wraps_heading_error():
    e = kinematic_error(1.0, 0.0, 1.0, 0.0, 0.0, 2 * math.pi + 0.1)
    assert e[2] == pytest.approx(0.1, abs=1e-12)


def test_reference_heading_rate_hand_value():
    """(8): (omega_i L_d cos(Psi_d + th_ij) + v_i sin(th_ijr) + k2 e2) / d
    = (0.5 * 2 * cos 120 + 5 sin 0.1 + 5 * 0.2) / 0.4
    = (-0.5 + 0.499167083 + 1.0) / 0.4 = 2.497917708."""
    r = reference_heading_rate(5.0, 0.5, 2.0, math.radians(120), 0.0, 0.1, 0.2, 0.4, 5.0)
    assert r == pytest.approx(2.497917708, abs=1e-8)
    # theta_ijr is wrapped: +2 pi changes nothing
    r2 = reference_heading_rate(5.0, 0.5, 2.0, math.radians(120), 0.0, 0.1 + 2 * math.pi, 0.2, 0.4, 5.0)
    assert r2 == pytest.approx(r, abs=1e-12)
    # theta_ij enters through cos(Psi_d + theta_ij): theta_ij = -30 deg -> cos 90 = 0
    r3 = reference_heading_rate(5.0, 0.5, 2.0, math.radians(120), math.radians(-30), 0.0, 0.0, 0.4, 5.0)
    assert r3 == pytest.approx(0.0, abs=1e-12)


def test_axle_centre():
    np.testing.assert_allclose(axle_centre(np.array([1.0, 2.0, math.pi / 2]), 0.4), [1.0, 1.6], atol=1e-12)


# ---------------------------------------------------------------------------
# Presets
# ---------------------------------------------------------------------------


def test_paper_wedge_names_parents_bearings():
    g = build_graph(FormationConfig())
    assert g.names == ("L", "F1", "F2", "F3", "F4", "F5")
    parents = {n: (g.names[p] if p >= 0 else None) for n, p in zip(g.names, g.parent)}
    assert parents == {"L": None, "F1": "L", "F2": "L", "F3": "F1", "F4": "F2", "F5": "F2"}
    bearings = dict(zip(g.names, np.rad2deg(g.bearing)))
    for n, b in {"F1": 120, "F2": -120, "F3": 120, "F4": -120, "F5": 120}.items():
        assert bearings[n] == pytest.approx(b)
    np.testing.assert_allclose(g.separation[1:], 2.0)
    np.testing.assert_array_equal(g.depth, [0, 1, 1, 2, 2, 2])


def test_paper_wedge_desired_positions_hand_worked():
    """Root front at (0.4, 0), heading 0 (rear at the origin):
    F1 (-1, sqrt3), F2 (-1, -sqrt3), F3 (-2.4, 2 sqrt3), F4 (-2.4, -2 sqrt3), F5 (-2.4, 0), behind L."""
    g = build_graph(FormationConfig())
    q = desired_positions(g, np.array([0.4, 0.0, 0.0]), np.full(6, D))
    expect = [[0.4, 0], [-1, S3], [-1, -S3], [-2.4, 2 * S3], [-2.4, -2 * S3], [-2.4, 0]]
    np.testing.assert_allclose(q[:, :2], expect, atol=1e-12)
    np.testing.assert_array_equal(q[:, 2], 0.0)


@pytest.mark.parametrize("preset", ["wedge", "column", "line", "diamond"])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 12, 23])
def test_presets_are_valid_trees(preset, n):
    cfg = FormationConfig(preset=preset, n_followers=n, separation=1.5)
    g = build_graph(cfg)
    assert g.n_robots == n + 1
    assert len(set(g.names)) == n + 1
    assert g.parent[0] == -1 and np.all(g.parent[1:] >= 0)
    assert np.all(g.parent[1:] < np.arange(1, n + 1))  # topological: leaders come first
    np.testing.assert_array_equal(g.depth[1:], g.depth[g.parent[1:]] + 1)
    np.testing.assert_allclose(g.separation[1:], 1.5)
    # every robot has its own slot: no two desired body discs (r = 0.35, 0.2 behind) overlap
    for th in (0.0, 0.7):
        q = desired_positions(g, np.array([3.0, -2.0, th]), np.full(n + 1, D))
        centres = q[:, :2] - 0.2 * np.column_stack((np.cos(q[:, 2]), np.sin(q[:, 2])))
        dist = np.hypot(*(centres[:, None] - centres[None]).transpose(2, 0, 1))
        dist[np.diag_indices(n + 1)] = np.inf
        assert dist.min() > 0.7
        # the desired formation has zero error in (5)-(7)
        p = g.parent[1:]
        L, psi = separation_bearing(q[p], q[1:], D)
        np.testing.assert_allclose(L, g.separation[1:], atol=1e-10)
        np.testing.assert_allclose(wrap_angle(psi - g.bearing[1:]), 0.0, atol=1e-10)


def test_column_and_line_bearings():
    g = build_graph(FormationConfig(preset="column", n_followers=4))
    assert g.names == ("L", "F1", "F2", "F3", "F4")
    np.testing.assert_array_equal(g.parent, [-1, 0, 1, 2, 3])
    np.testing.assert_allclose(np.rad2deg(g.bearing[1:]), 180.0)
    g = build_graph(FormationConfig(preset="line", n_followers=4))
    np.testing.assert_allclose(sorted(np.rad2deg(g.bearing[1:])), [-90, -90, 90, 90])


def test_wedge_prefix_and_extension():
    g = build_graph(FormationConfig(n_followers=3))
    assert g.names == ("L", "F1", "F2", "F3")
    g = build_graph(FormationConfig(n_followers=23))
    assert g.n_robots == 24 and set(g.names) == {"L"} | {f"F{k}" for k in range(1, 24)}
    assert load_scenario("large_wedge_24").formation.n_followers == 23


# ---------------------------------------------------------------------------
# Graph validation
# ---------------------------------------------------------------------------


def _custom(*edges):
    return FormationConfig(preset="custom", followers=tuple(FollowerSpec(*e) for e in edges))


def test_cycle_is_rejected_naming_the_robots():
    with pytest.raises(ValueError, match=r"cycle.*'?A'? -> '?B'?|cycle.*B -> A|cycle.*A -> B"):
        _custom(("A", "B", 1.0, 120.0), ("B", "A", 1.0, -120.0), ("C", "L", 1.0, 180.0))
    with pytest.raises(ValueError, match="cycle.*Z"):
        _custom(("Z", "Z", 1.0, 180.0))


def test_unknown_leader_is_rejected_naming_the_robot():
    with pytest.raises(ValueError, match=r"'F1' follows unknown robot 'Nobody'"):
        _custom(("F1", "Nobody", 1.0, 180.0))


def test_duplicate_name_is_rejected_naming_the_robot():
    with pytest.raises(ValueError, match=r"duplicate.*'F1'"):
        _custom(("F1", "L", 1.0, 120.0), ("F1", "L", 1.0, -120.0))
    with pytest.raises(ValueError, match=r"'L' is the formation leader"):
        _custom(("L", "L", 1.0, 120.0))


def test_edge_values_validated():
    with pytest.raises(ValueError, match="separation"):
        FollowerSpec("F1", "L", 0.0, 120.0)
    with pytest.raises(ValueError, match="bearing_deg"):
        FollowerSpec("F1", "L", 1.0, -180.0)
    with pytest.raises(ValueError, match="preset"):
        FormationConfig(preset="star")


def test_graph_errors_through_the_loader_name_the_field():
    bad = {"formation": {"preset": "custom", "followers": [
        {"name": "A", "leader": "B", "separation": 1, "bearing_deg": 120},
        {"name": "B", "leader": "A", "separation": 1, "bearing_deg": -120},
    ]}}
    with pytest.raises(ConfigError, match=r"^formation\.followers: cycle"):
        load_scenario(bad)
