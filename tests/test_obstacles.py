"""Tests of rise_formation_env.sim.obstacles (Section III sensing, obstacle kinematics)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rise_formation_env.sim.obstacles import (
    CircleObstacle,
    ObstacleField,
    Wall,
    circle_positions,
    circle_velocities,
    compile_obstacles,
    nearest_obstacle,
)

PI = math.pi
R_BODY = 0.35


def sense(field, centers, headings, t=0.0, body_radius=R_BODY):
    """One environment: centers (N, 2), headings (N,) -> NearestObstacle of (N,)."""
    arrs = compile_obstacles(field)
    c = np.asarray(centers, float)[None]
    h = np.asarray(headings, float)[None]
    pos = circle_positions(arrs, np.array([t]))
    out = nearest_obstacle(c, h, body_radius, pos, arrs)
    return type(out)(*(a[0] for a in out))


# ---------------------------------------------------------------------------
# Circles
# ---------------------------------------------------------------------------


def test_circle_due_east_with_heading_north():
    f = ObstacleField(circles=(CircleObstacle(center=(3.0, 0.0), radius=1.0),), robots_as_obstacles=False)
    o = sense(f, [[0.0, 0.0]], [PI / 2])
    assert o.distance[0] == pytest.approx(2.0)
    assert o.angle[0] == pytest.approx(-PI / 2)
    assert o.index[0] == 0
    assert o.clearance_obstacles[0] == pytest.approx(2.0 - R_BODY)
    assert o.clearance_robots[0] == np.inf
    assert not o.collision[0]


@pytest.mark.parametrize(
    "center, heading, angle",
    [
        ((0.0, -4.0), 0.0, -PI / 2),  # south, heading east
        ((-2.0, 0.0), PI, 0.0),  # dead ahead
        ((0.0, 2.0), 0.0, PI / 2),  # left
        ((2.0, 2.0), 0.0, PI / 4),
        ((-2.0, -2.0), PI / 2, 3 * PI / 4),  # world -3pi/4, minus pi/2 -> -5pi/4 -> wraps to 3pi/4
    ],
)
def test_circle_bearings(center, heading, angle):
    f = ObstacleField(circles=(CircleObstacle(center=center, radius=0.5),))
    o = sense(f, [[0.0, 0.0]], [heading])
    assert o.distance[0] == pytest.approx(math.hypot(*center) - 0.5)
    assert o.angle[0] == pytest.approx(angle)


def test_obstacle_behind_wraps_to_pi():
    f = ObstacleField(circles=(CircleObstacle(center=(-2.0, 0.0), radius=0.5),))
    o = sense(f, [[0.0, 0.0]], [0.0])
    assert abs(o.angle[0]) == pytest.approx(PI)
    assert -PI <= o.angle[0] <= PI


def test_distance_floor_and_penetration():
    # Edge 0.02 m away -> floored to 0.05; disc overlaps -> collision.
    f = ObstacleField(circles=(CircleObstacle(center=(1.02, 0.0), radius=1.0),))
    o = sense(f, [[0.0, 0.0]], [0.0])
    assert o.distance[0] == pytest.approx(0.05)
    assert o.clearance_obstacles[0] == pytest.approx(0.02 - R_BODY)
    assert o.collision[0]
    # Centre inside the circle: signed edge distance -0.5, bearing still toward the centre.
    f = ObstacleField(circles=(CircleObstacle(center=(0.0, 0.5), radius=1.0),))
    o = sense(f, [[0.0, 0.0]], [0.0])
    assert o.distance[0] == pytest.approx(0.05)
    assert o.angle[0] == pytest.approx(PI / 2)
    assert o.clearance_obstacles[0] == pytest.approx(-0.5 - R_BODY)
    assert o.collision[0]


def test_nearest_of_several_circles():
    f = ObstacleField(
        circles=(
            CircleObstacle(center=(5.0, 0.0), radius=1.0),  # edge 4
            CircleObstacle(center=(0.0, 3.0), radius=0.5),  # edge 2.5
            CircleObstacle(center=(0.0, -4.0), radius=1.0),  # edge 3
        )
    )
    o = sense(f, [[0.0, 0.0]], [0.0])
    assert o.index[0] == 1
    assert o.distance[0] == pytest.approx(2.5)
    assert o.angle[0] == pytest.approx(PI / 2)


# ---------------------------------------------------------------------------
# Walls
# ---------------------------------------------------------------------------

WALL = Wall(xmin=1.0, xmax=2.0, ymin=-1.0, ymax=1.0)


@pytest.mark.parametrize(
    "point, heading, dist, angle",
    [
        ((0.0, 0.0), 0.0, 1.0, 0.0),  # facing the left side
        ((0.0, 0.0), PI / 2, 1.0, -PI / 2),  # wall due east, heading north
        ((1.5, 3.0), 0.0, 2.0, -PI / 2),  # above the top side
        ((3.0, 0.5), 0.0, 1.0, PI),  # right of the right side
        ((0.0, 3.0), 0.0, math.sqrt(5.0), math.atan2(-2.0, 1.0)),  # nearest point = corner (1, 1)
        ((4.0, -5.0), PI / 2, math.hypot(2.0, 4.0), math.atan2(4.0, -2.0) - PI / 2),  # corner (2, -1)
    ],
)
def test_point_to_rectangle(point, heading, dist, angle):
    f = ObstacleField(walls=(WALL,))
    o = sense(f, [point], [heading])
    assert o.index[0] == 0
    assert o.distance[0] == pytest.approx(dist)
    assert o.angle[0] == pytest.approx(angle)
    assert o.clearance_obstacles[0] == pytest.approx(dist - R_BODY)


def test_point_inside_rectangle():
    # Inside, 0.2 m from the left side: signed distance -0.2, bearing = inward normal (+x).
    f = ObstacleField(walls=(WALL,))
    o = sense(f, [[1.2, 0.0]], [PI / 2])
    assert o.distance[0] == pytest.approx(0.05)
    assert o.angle[0] == pytest.approx(-PI / 2)
    assert o.clearance_obstacles[0] == pytest.approx(-0.2 - R_BODY)
    assert o.collision[0]
    # Inside near the top side: inward normal -y.
    o = sense(f, [[1.5, 0.9]], [0.0])
    assert o.clearance_obstacles[0] == pytest.approx(-0.1 - R_BODY)
    assert o.angle[0] == pytest.approx(-PI / 2)


def test_indices_and_ties():
    circle = CircleObstacle(center=(3.0, 0.0), radius=1.0)  # edge 2 east
    wall = Wall(xmin=-3.0, xmax=-2.0, ymin=-1.0, ymax=1.0)  # edge 2 west
    f = ObstacleField(circles=(circle,), walls=(wall,))
    o = sense(f, [[0.0, 0.0]], [0.0])
    assert o.index[0] == 0  # tie: first index wins
    o = sense(f, [[-0.5, 0.0]], [0.0])
    assert o.index[0] == 1  # wall index = M + w
    assert o.distance[0] == pytest.approx(1.5)
    # A robot closer than both: index M + W + k.
    o = sense(f, [[0.0, 0.0], [0.0, 1.0]], [0.0, 0.0])
    assert o.index[0] == 2 + 1
    assert o.index[1] == 2 + 0
    assert o.distance[0] == pytest.approx(1.0 - R_BODY)
    assert o.angle[0] == pytest.approx(PI / 2)
    assert o.angle[1] == pytest.approx(-PI / 2)


# ---------------------------------------------------------------------------
# Robots as obstacles, range, collision
# ---------------------------------------------------------------------------


def test_robots_as_obstacles_excludes_self():
    f = ObstacleField()
    o = sense(f, [[0.0, 0.0], [3.0, 0.0]], [0.0, 0.0])
    np.testing.assert_allclose(o.distance, [3.0 - R_BODY] * 2)
    np.testing.assert_allclose(o.angle, [0.0, PI])
    np.testing.assert_array_equal(o.index, [1, 0])
    np.testing.assert_allclose(o.clearance_robots, [3.0 - 2 * R_BODY] * 2)
    assert o.clearance_obstacles[0] == np.inf
    # A single robot never senses itself.
    o = sense(f, [[0.0, 0.0]], [0.0])
    assert o.index[0] == -1 and o.distance[0] == f.sensing_range and o.angle[0] == 0.0
    assert o.clearance_robots[0] == np.inf and not o.collision[0]


def test_robots_not_obstacles_still_report_clearance():
    f = ObstacleField(robots_as_obstacles=False)
    o = sense(f, [[0.0, 0.0], [3.0, 0.0]], [0.0, 0.0])
    np.testing.assert_array_equal(o.index, [-1, -1])
    np.testing.assert_array_equal(o.distance, [5.0, 5.0])
    np.testing.assert_allclose(o.clearance_robots, [2.3, 2.3])


def test_robot_collision_flag():
    f = ObstacleField()
    # body radius 0.5: touching exactly at 1.0 m counts as a collision, 1.5 m does not.
    o = sense(f, [[0.0, 0.0], [1.0, 0.0], [0.0, 5.0], [1.5, 5.0]], [0.0] * 4, body_radius=0.5)
    np.testing.assert_array_equal(o.clearance_robots, [0.0, 0.0, 0.5, 0.5])
    np.testing.assert_array_equal(o.collision, [True, True, False, False])
    np.testing.assert_allclose(o.distance, [0.5, 0.5, 1.0, 1.0])


def test_nothing_in_range():
    f = ObstacleField(
        circles=(CircleObstacle(center=(10.0, 0.0), radius=1.0),),
        walls=(Wall(xmin=-20.0, xmax=-19.0, ymin=0.0, ymax=1.0),),
        sensing_range=5.0,
    )
    o = sense(f, [[0.0, 0.0], [0.0, 8.0]], [0.3, -1.0])
    np.testing.assert_array_equal(o.distance, [5.0, 5.0])
    np.testing.assert_array_equal(o.angle, [0.0, 0.0])
    np.testing.assert_array_equal(o.index, [-1, -1])
    assert o.clearance_obstacles[0] == pytest.approx(9.0 - R_BODY)  # not capped
    # Exactly at the range is sensed.
    o = sense(ObstacleField(circles=(CircleObstacle(center=(6.0, 0.0), radius=1.0),)), [[0.0, 0.0]], [0.0])
    assert o.index[0] == 0 and o.distance[0] == 5.0


def test_empty_field_single_robot():
    f = ObstacleField(robots_as_obstacles=False)
    o = sense(f, [[1.0, 2.0]], [0.0])
    assert o.index[0] == -1 and o.distance[0] == 5.0
    assert o.clearance_obstacles[0] == np.inf and o.clearance_robots[0] == np.inf
    assert o.index.dtype == np.int64 and o.collision.dtype == bool


def test_matches_scalar_reference():
    rng = np.random.default_rng(0)
    for _ in range(20):
        circles = tuple(
            CircleObstacle(center=tuple(rng.uniform(-5, 5, 2)), radius=float(rng.uniform(0.2, 1.5)))
            for _ in range(rng.integers(0, 4))
        )
        walls = []
        for _ in range(rng.integers(0, 3)):
            x0, y0 = rng.uniform(-5, 5, 2)
            walls.append(Wall(x0, x0 + rng.uniform(0.1, 3), y0, y0 + rng.uniform(0.1, 3)))
        f = ObstacleField(circles=circles, walls=tuple(walls), sensing_range=4.0)
        n = int(rng.integers(1, 5))
        pts = rng.uniform(-5, 5, (n, 2))
        o = sense(f, pts, rng.uniform(-PI, PI, n))
        for i, (x, y) in enumerate(pts):
            cands = [math.hypot(c.center[0] - x, c.center[1] - y) - c.radius for c in circles]
            for wl in walls:
                dx = max(wl.xmin - x, 0.0, x - wl.xmax)
                dy = max(wl.ymin - y, 0.0, y - wl.ymax)
                if dx == 0 and dy == 0:
                    cands.append(-min(x - wl.xmin, wl.xmax - x, y - wl.ymin, wl.ymax - y))
                else:
                    cands.append(math.hypot(dx, dy))
            n_obs = len(cands)
            for k in range(n):
                cands.append(math.inf if k == i else math.hypot(*(pts[k] - pts[i])) - R_BODY)
            best = int(np.argmin(cands))
            if cands[best] <= 4.0:
                assert o.index[i] == best
                assert o.distance[i] == pytest.approx(max(cands[best], 0.05))
            else:
                assert o.index[i] == -1 and o.distance[i] == 4.0
            if n_obs:
                assert o.clearance_obstacles[i] == pytest.approx(min(cands[:n_obs]) - R_BODY)


# ---------------------------------------------------------------------------
# Moving obstacles
# ---------------------------------------------------------------------------


def test_constant_velocity_and_fixed():
    f = ObstacleField(
        circles=(
            CircleObstacle(center=(1.0, 2.0), radius=0.5, velocity=(0.5, -1.0)),
            CircleObstacle(center=(-3.0, 4.0), radius=1.0),
        )
    )
    arrs = compile_obstacles(f)
    t = np.array([0.0, 2.0, 10.0])
    pos = circle_positions(arrs, t)
    assert pos.shape == (3, 2, 2)
    np.testing.assert_allclose(pos[:, 0], [[1.0, 2.0], [2.0, 0.0], [6.0, -8.0]])
    np.testing.assert_array_equal(pos[:, 1], [[-3.0, 4.0]] * 3)
    vel = circle_velocities(arrs, t)
    np.testing.assert_array_equal(vel[:, 0], [[0.5, -1.0]] * 3)
    np.testing.assert_array_equal(vel[:, 1], [[0.0, 0.0]] * 3)


def test_pingpong_path():
    # Length 4 + 3 = 7, speed 1: out and back in 14 s.
    c = CircleObstacle(center=(0.0, 0.0), radius=0.5, path=((0.0, 0.0), (4.0, 0.0), (4.0, 3.0)), speed=1.0)
    arrs = compile_obstacles(ObstacleField(circles=(c,)))
    t = np.array([0.0, 2.0, 4.0, 5.0, 7.0, 9.0, 10.0, 12.0, 14.0, 16.0])
    pos = circle_positions(arrs, t)[:, 0]
    vel = circle_velocities(arrs, t)[:, 0]
    np.testing.assert_allclose(
        pos,
        [[0, 0], [2, 0], [4, 0], [4, 1], [4, 3], [4, 1], [4, 0], [2, 0], [0, 0], [2, 0]],
        atol=1e-12,
    )
    # Right derivatives: at the vertex going out (t=4) up the 2nd leg; at the end (t=7) back down.
    np.testing.assert_allclose(
        vel,
        [[1, 0], [1, 0], [0, 1], [0, 1], [0, -1], [0, -1], [-1, 0], [-1, 0], [1, 0], [1, 0]],
        atol=1e-12,
    )


def test_loop_path():
    # Closed triangle (0,0) -> (4,0) -> (4,3) -> (0,0): 4 + 3 + 5 = 12 m at 2 m/s.
    for path in (((0.0, 0.0), (4.0, 0.0), (4.0, 3.0)), ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 0.0))):
        c = CircleObstacle(center=(0.0, 0.0), radius=0.5, path=path, speed=2.0, path_mode="loop")
        arrs = compile_obstacles(ObstacleField(circles=(c,)))
        t = np.array([1.0, 3.0, 4.5, 6.0, 7.0])
        pos = circle_positions(arrs, t)[:, 0]
        vel = circle_velocities(arrs, t)[:, 0]
        np.testing.assert_allclose(pos, [[2, 0], [4, 2], [2.4, 1.8], [0, 0], [2, 0]], atol=1e-12)
        np.testing.assert_allclose(vel, [[2, 0], [0, 2], [-1.6, -1.2], [2, 0], [2, 0]], atol=1e-12)


def test_mixed_obstacles_and_empty():
    f = ObstacleField(
        circles=(
            CircleObstacle(center=(0.0, 0.0), radius=1.0, velocity=(1.0, 0.0)),
            CircleObstacle(center=(0.0, 0.0), radius=1.0, path=((0.0, 0.0), (0.0, 10.0)), speed=2.0),
            CircleObstacle(
                center=(1.0, 1.0), radius=1.0, path=((1.0, 1.0), (3.0, 1.0), (3.0, 2.0), (1.0, 1.0)),
                speed=1.0, path_mode="loop",
            ),
        )
    )
    arrs = compile_obstacles(f)
    pos = circle_positions(arrs, np.array([1.0, 6.0]))  # loop perimeter 2 + 1 + sqrt(5)
    np.testing.assert_allclose(pos[0], [[1, 0], [0, 2], [2, 1]], atol=1e-12)
    np.testing.assert_allclose(pos[1], [[6, 0], [0, 8], [1 + (6 - 3 - math.sqrt(5.0)), 1]], atol=1e-12)
    empty = compile_obstacles(ObstacleField())
    assert circle_positions(empty, np.zeros(4)).shape == (4, 0, 2)
    assert circle_velocities(empty, np.zeros(4)).shape == (4, 0, 2)
    assert empty.walls.shape == (0, 4)


def test_moving_obstacle_is_sensed_where_it_is():
    c = CircleObstacle(center=(10.0, 0.0), radius=1.0, velocity=(-1.0, 0.0))
    f = ObstacleField(circles=(c,), robots_as_obstacles=False)
    assert sense(f, [[0.0, 0.0]], [0.0], t=0.0).index[0] == -1
    o = sense(f, [[0.0, 0.0]], [0.0], t=6.0)
    assert o.index[0] == 0 and o.distance[0] == pytest.approx(3.0)


# ---------------------------------------------------------------------------
# Batch invariance
# ---------------------------------------------------------------------------


def _random_world(rng):
    f = ObstacleField(
        circles=(
            CircleObstacle(center=(1.0, 1.0), radius=0.7, velocity=(0.3, -0.2)),
            CircleObstacle(
                center=(-2.0, 0.0), radius=0.4, path=((-2.0, 0.0), (2.0, 3.0), (0.0, -3.0)),
                speed=1.3,
            ),
            CircleObstacle(
                center=(0.0, 0.0), radius=0.9, path=((0.0, 0.0), (3.0, 0.0), (3.0, 3.0)),
                speed=0.7, path_mode="loop",
            ),
        ),
        walls=(Wall(-6.0, -5.0, -6.0, 6.0), Wall(-1.0, 1.0, 4.0, 4.5)),
        sensing_range=3.0,
    )
    return compile_obstacles(f)


def test_batch_invariance_bit_identical():
    rng = np.random.default_rng(1)
    arrs = _random_world(rng)
    e, n = 37, 6
    t = rng.uniform(0.0, 30.0, e)
    centers = rng.uniform(-6.0, 6.0, (e, n, 2))
    headings = rng.uniform(-4.0, 4.0, (e, n))
    pos = circle_positions(arrs, t)
    vel = circle_velocities(arrs, t)
    full = nearest_obstacle(centers, headings, R_BODY, pos, arrs)
    assert all(a.shape == (e, n) for a in full)
    assert np.all(np.abs(full.angle) <= PI)
    for k in (0, 5, 36):
        pk = circle_positions(arrs, t[k : k + 1])
        assert np.array_equal(pk, pos[k : k + 1])
        assert np.array_equal(circle_velocities(arrs, t[k : k + 1]), vel[k : k + 1])
        one = nearest_obstacle(centers[k : k + 1], headings[k : k + 1], R_BODY, pk, arrs)
        for a, b in zip(full, one):
            assert np.array_equal(a[k : k + 1], b)
    # Stacking two batches and extra leading dims change nothing.
    sub = nearest_obstacle(centers[:10], headings[:10], R_BODY, pos[:10], arrs)
    for a, b in zip(full, sub):
        assert np.array_equal(a[:10], b)
    two = nearest_obstacle(
        centers[:36].reshape(6, 6, n, 2), headings[:36].reshape(6, 6, n), R_BODY,
        circle_positions(arrs, t[:36].reshape(6, 6)), arrs,
    )
    for a, b in zip(full, two):
        assert np.array_equal(a[:36], b.reshape(36, n))


def test_body_radius_array_broadcasts():
    f = ObstacleField(circles=(CircleObstacle(center=(0.0, 10.0), radius=1.0),))
    arrs = compile_obstacles(f)
    c = np.array([[[0.0, 0.0], [2.0, 0.0]]])
    o = nearest_obstacle(c, np.zeros((1, 2)), np.array([0.3, 0.5]), circle_positions(arrs, np.zeros(1)), arrs)
    np.testing.assert_allclose(o.distance[0], [1.5, 1.7])  # edge of the *other* robot's disc
    np.testing.assert_allclose(o.clearance_robots[0], [1.2, 1.2])


# ---------------------------------------------------------------------------
# Config validation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(center=(0.0, 0.0), radius=0.0), "radius"),
        (dict(center=(0.0, 0.0), radius=-1.0), "radius"),
        (dict(center=(0.0, 0.0), radius=float("nan")), "radius"),
        (dict(center=(0.0, float("inf")), radius=1.0), "center"),
        (dict(center=(0.0, 0.0, 0.0), radius=1.0), "center"),
        (dict(center=(0.0, 0.0), radius=1.0, velocity=(1.0,)), "velocity"),
        (dict(center=(0.0, 0.0), radius=1.0, speed=-1.0, path=((0.0, 0.0), (1.0, 0.0))), "speed"),
        (dict(center=(0.0, 0.0), radius=1.0, speed=1.0), "speed"),
        (dict(center=(0.0, 0.0), radius=1.0, path=((0.0, 0.0),), speed=1.0), "path"),
        (dict(center=(0.0, 0.0), radius=1.0, path=((0.0, 0.0), (0.0, 0.0)), speed=1.0), "path"),
        (dict(center=(1.0, 0.0), radius=1.0, path=((0.0, 0.0), (1.0, 0.0)), speed=1.0), "center"),
        (dict(center=(0.0, 0.0), radius=1.0, path=((0.0, 0.0), (1.0, 0.0)), velocity=(1.0, 0.0)), "velocity"),
        (dict(center=(0.0, 0.0), radius=1.0, path_mode="circle"), "path_mode"),
    ],
)
def test_circle_validation(kwargs, field):
    with pytest.raises(ValueError, match=rf"^{field}:"):
        CircleObstacle(**kwargs)


def test_wall_and_field_validation():
    with pytest.raises(ValueError, match="^xmax:"):
        Wall(1.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="^ymax:"):
        Wall(0.0, 1.0, 2.0, 1.0)
    with pytest.raises(ValueError, match="^xmin:"):
        Wall(float("nan"), 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="^sensing_range:"):
        ObstacleField(sensing_range=0.0)
    with pytest.raises(ValueError, match="^min_distance:"):
        ObstacleField(min_distance=0.0)
    with pytest.raises(ValueError, match="^min_distance:"):
        ObstacleField(min_distance=6.0, sensing_range=5.0)
    with pytest.raises(ValueError, match="^robots_as_obstacles:"):
        ObstacleField(robots_as_obstacles="yes")
    with pytest.raises(ValueError, match="^circles:"):
        ObstacleField(circles=({"center": (0, 0), "radius": 1},))
    with pytest.raises(ValueError, match="^walls:"):
        ObstacleField(walls=((0, 1, 0, 1),))
    with pytest.raises(ValueError, match=r"radius: > 0 m, got -2"):
        CircleObstacle(center=(0, 0), radius=-2)


def test_yaml_style_values_are_normalised_and_frozen():
    c = CircleObstacle(center=[1, 2], radius=1, path=[[1, 2], [3, 2]], speed=1)
    assert c.center == (1.0, 2.0) and isinstance(c.center, tuple)
    assert c.path == ((1.0, 2.0), (3.0, 2.0))
    assert isinstance(c.radius, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.radius = 2.0
    arrs = compile_obstacles(ObstacleField(circles=(c,)))
    with pytest.raises(ValueError):
        arrs.radius[0] = 3.0  # compiled arrays are read-only
