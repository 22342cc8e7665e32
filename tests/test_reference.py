"""Virtual reference robot (eq. 4): velocity profiles, their derivatives and the paths they draw."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rise_formation_env.sim.config import ConfigError, load_scenario
from rise_formation_env.sim.reference import (
    ReferenceConfig,
    Turn,
    bump_corner_distance,
    bump_turn_rate,
    compile_reference,
)


def _simpson(y, h):
    return h / 3.0 * (y[0] + y[-1] + 4 * y[1:-1:2].sum() + 2 * y[2:-1:2].sum())


def integrate_path(prof, T, dt=1e-2):
    """RK4 of the unicycle (4) driven by the profile; returns times and poses (n, 3)."""
    n = int(round(T / dt))
    ts = np.arange(n + 1) * dt
    vw = prof.velocities(np.concatenate((ts, ts[:-1] + 0.5 * dt)))
    full, half = vw[: n + 1], vw[n + 1:]
    x = np.empty((n + 1, 3))
    x[0] = prof.start

    def f(p, v):
        return np.array([v[0] * math.cos(p[2]), v[0] * math.sin(p[2]), v[1]])

    for k in range(n):
        k1 = f(x[k], full[k])
        k2 = f(x[k] + 0.5 * dt * k1, half[k])
        k3 = f(x[k] + 0.5 * dt * k2, half[k])
        k4 = f(x[k] + dt * k3, full[k + 1])
        x[k + 1] = x[k] + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ts, x


@pytest.mark.parametrize("angle_deg,T", [(-90.0, 4.0), (45.0, 1.5), (360.0, 10.0)])
def test_bump_turn_integrates_to_exactly_the_angle(angle_deg, T):
    t0 = 3.0
    ang = math.radians(angle_deg)
    t = np.linspace(t0 - 1, t0 + T + 1, 40001)
    w, _, _ = bump_turn_rate(t, np.array([t0]), np.array([T]), np.array([ang]))
    assert _simpson(w, t[1] - t[0]) == pytest.approx(ang, abs=1e-10)
    assert np.all(w[t <= t0] == 0) and np.all(w[t >= t0 + T] == 0)
    assert np.all(np.sign(w[(t > t0) & (t < t0 + T)]) == np.sign(ang))
    # peak 140/64 * angle / T at the middle
    assert np.max(np.abs(w)) == pytest.approx(140 / 64 * abs(ang) / T, rel=1e-6)


def test_bump_turn_derivatives_match_finite_differences():
    t0, T, ang = np.array([1.0, 6.0]), np.array([2.0, 3.0]), np.array([0.7, -1.2])
    t = np.linspace(0.5, 9.5, 9001)
    h = 1e-5
    w, wd, wdd = bump_turn_rate(t, t0, T, ang)
    wp, wdp, _ = bump_turn_rate(t + h, t0, T, ang)
    wm, wdm, _ = bump_turn_rate(t - h, t0, T, ang)
    np.testing.assert_allclose(wd, (wp - wm) / (2 * h), atol=1e-7)
    # omega is C^2 only: at the ends of a turn the difference quotients are O(h)-accurate
    scale = np.max(np.abs(wdd))
    assert scale > 0.5  # non-trivial
    np.testing.assert_allclose(wdd, (wdp - wdm) / (2 * h), atol=1e-4 * scale)
    np.testing.assert_allclose(wdd, (wp - 2 * w + wm) / h**2, atol=1e-3 * scale)
    # C^2: omega, omega' and omega'' vanish at the ends of each turn
    for a, b in zip(t0, t0 + T):
        ends = np.array([a, b])
        for arr in bump_turn_rate(ends, t0, T, ang):
            np.testing.assert_allclose(arr, 0.0, atol=1e-12)


def test_profile_derivatives_match_finite_differences_for_every_kind():
    cfgs = [
        ReferenceConfig(kind="bump_turns", turns=(Turn(1.0, 2.0, 60.0), Turn(4.0, 1.0, -30.0))),
        ReferenceConfig(kind="sinusoid", amplitude=0.4, period=3.0, phase=0.3, omega=0.1),
        ReferenceConfig(kind="figure_eight", v=2.0, period=8.0),
        ReferenceConfig(kind="circle", v=3.0, radius=-4.0),
        ReferenceConfig(kind="waypoints", v=2.0, waypoints=((0, 0), (10, 0), (10, 10)), turn_duration=1.0),
    ]
    t = np.linspace(0.01, 9.99, 2001)
    h = 1e-5
    for cfg in cfgs:
        p = compile_reference(cfg, 10.0)
        y, yp, ym = p.velocities(t), p.velocities(t + h), p.velocities(t - h)
        assert y.shape == (t.size, 6)
        np.testing.assert_allclose(y[:, 3], (yp[:, 1] - ym[:, 1]) / (2 * h), atol=1e-6, err_msg=cfg.kind)
        scale = max(np.max(np.abs(y[:, 5])), 1.0)
        np.testing.assert_allclose(y[:, 5], (yp[:, 3] - ym[:, 3]) / (2 * h), atol=1e-4 * scale, err_msg=cfg.kind)
        np.testing.assert_allclose(y[:, 0], cfg.v)
        np.testing.assert_array_equal(y[:, [2, 4]], 0.0)


def test_scenario_one_turn():
    """-90 deg at 22 s over 4 s, v_r = 5 m/s, 40 s run."""
    cfg = load_scenario("paper_scenario1")
    assert cfg.reference.kind == "bump_turns"
    assert cfg.reference.v == 5.0
    assert cfg.reference.turns == (Turn(22.0, 4.0, -90.0),)
    assert cfg.sim.max_cycles * cfg.sim.dt * cfg.sim.physics_steps_per_action == pytest.approx(40.0)
    p = compile_reference(cfg.reference, 40.0)
    t = np.linspace(0, 40, 400001)
    w = p.velocities(t)[:, 1]
    assert np.all(w[(t <= 22.0) | (t >= 26.0)] == 0.0)
    assert np.all(w[(t > 22.0) & (t < 26.0)] < 0.0)
    assert _simpson(w, t[1] - t[0]) == pytest.approx(-math.pi / 2, abs=1e-10)
    _, x = integrate_path(p, 40.0)
    assert x[-1, 2] == pytest.approx(-math.pi / 2, abs=1e-9)
    assert x[2200, 1] == pytest.approx(0.0, abs=1e-9) and x[2200, 0] == pytest.approx(110.0, abs=1e-6)


@pytest.mark.parametrize("radius", [5.0, -8.0])
def test_circle_radius(radius):
    cfg = ReferenceConfig(kind="circle", v=2.0, radius=radius, x0=1.0, y0=-1.0, theta0_deg=30.0)
    p = compile_reference(cfg, 30.0)
    _, x = integrate_path(p, 30.0)
    th0 = math.radians(30.0)
    centre = np.array([1.0, -1.0]) + radius * np.array([-math.sin(th0), math.cos(th0)])
    dist = np.hypot(x[:, 0] - centre[0], x[:, 1] - centre[1])
    np.testing.assert_allclose(dist, abs(radius), atol=1e-9)
    assert np.sign(x[-1, 2] - x[0, 2]) == np.sign(radius)  # positive radius: counter-clockwise


def test_figure_eight_closes_through_the_start():
    cfg = ReferenceConfig(kind="figure_eight", v=2.0, period=20.0)
    p = compile_reference(cfg, 40.0)
    ts, x = integrate_path(p, 40.0)
    for k in (1000, 2000, 3000, 4000):  # every half period: back at the start, heading 0
        np.testing.assert_allclose(x[k, :2], [0.0, 0.0], atol=1e-6)
        assert math.remainder(x[k, 2], 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    left, right = x[:1000], x[1000:2000]
    assert left[:, 1].min() > -1e-9 and left[:, 1].max() > 2.0  # first loop on the left
    assert right[:, 1].max() < 1e-9 and right[:, 1].min() < -2.0  # second on the right


def test_sinusoid_profile():
    cfg = ReferenceConfig(kind="sinusoid", amplitude=0.3, period=20.0, omega=0.05)
    p = compile_reference(cfg, 40.0)
    t = np.array([0.0, 5.0, 15.0])
    np.testing.assert_allclose(p.velocities(t)[:, 1], [0.05, 0.35, -0.25], atol=1e-12)


WAYPOINTS = ((0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (-5.0, 5.0))


def _dist_to_line(x, a, b):
    a, b = np.asarray(a), np.asarray(b)
    u = (b - a) / np.linalg.norm(b - a)
    r = x[:, :2] - a
    return np.abs(r[:, 0] * u[1] - r[:, 1] * u[0])


@pytest.mark.parametrize("v,T", [(1.0, 1.0), (5.0, 2.0)])
def test_waypoints_path_runs_along_the_segments_and_near_the_corners(v, T):
    cfg = ReferenceConfig(kind="waypoints", v=v, waypoints=WAYPOINTS, turn_duration=T)
    p = compile_reference(cfg, 200.0)
    np.testing.assert_allclose(p.start, [0.0, 0.0, 0.0])
    pts = np.array(WAYPOINTS)
    length = np.sum(np.hypot(*np.diff(pts, axis=0).T))
    ts, x = integrate_path(p, length / v, dt=5e-3)
    # away from the turns, the path lies on the segment lines
    t0, dur = p.turn_t0, p.turn_T
    in_turn = np.zeros(ts.size, bool)
    for a, b in zip(t0, t0 + dur):
        in_turn |= (ts > a - 1e-9) & (ts < b + 1e-9)
    bounds = np.concatenate(([0.0], t0, [np.inf]))
    for k in range(len(pts) - 1):
        sel = ~in_turn & (ts >= bounds[k]) & (ts <= bounds[k + 1])
        assert sel.sum() > 10
        assert np.max(_dist_to_line(x[sel], pts[k], pts[k + 1])) < 1e-6, k
    # corners are cut smoothly, by an amount that scales with v T
    for k in range(1, len(pts) - 1):
        d = np.min(np.hypot(x[:, 0] - pts[k, 0], x[:, 1] - pts[k, 1]))
        assert 0.0 < d < 0.35 * v * T, (k, d)
    # final heading is the last segment's
    last = np.arctan2(*(pts[-1] - pts[-2])[::-1])
    assert math.remainder(x[-1, 2] - last, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_bump_corner_distance():
    # vanishing angle: half the turn's path length; symmetric in the angle's sign
    assert bump_corner_distance(1e-12, 2.0, 3.0)[0] == pytest.approx(3.0)
    d = bump_corner_distance(np.array([math.pi / 2, -math.pi / 2]), 1.0, 1.0)
    assert d[0] == pytest.approx(d[1]) and 0.5 < d[0] < 2 / math.pi  # between the chord and the arc
    assert np.isinf(bump_corner_distance(math.pi, 1.0, 1.0)[0])


def test_waypoints_rejects_segments_too_short_for_the_turns():
    with pytest.raises(ValueError, match=r"waypoints: segment 1 .* too short|waypoints: segment 1 .*need"):
        ReferenceConfig(kind="waypoints", v=5.0, waypoints=((0, 0), (20, 0), (20, 3), (0, 3)), turn_duration=2.0)
    with pytest.raises(ConfigError, match=r"^reference\.waypoints: segment 0"):
        load_scenario(reference={"kind": "waypoints", "v": 5.0, "turn_duration": 2.0,
                                 "waypoints": [[0, 0], [2, 0], [2, 20]]})
    with pytest.raises(ValueError, match="waypoints"):  # a reversal cannot be centred on the corner
        ReferenceConfig(kind="waypoints", v=1.0, waypoints=((0, 0), (20, 0), (0, 0)), turn_duration=1.0)


def test_reference_config_validation():
    with pytest.raises(ValueError, match="kind"):
        ReferenceConfig(kind="spiral")
    with pytest.raises(ValueError, match="radius"):
        ReferenceConfig(kind="circle", radius=0.0)
    with pytest.raises(ValueError, match="waypoints"):
        ReferenceConfig(kind="waypoints", waypoints=((0, 0),))
    with pytest.raises(ValueError, match="duration"):
        Turn(0.0, 0.0, 90.0)
    with pytest.raises(ValueError, match="v:"):
        ReferenceConfig(v=0.0)
