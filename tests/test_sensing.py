"""k_nearest sensing: channels against hand-placed obstacles, config errors, numpy vs numba."""

import math

import numpy as np
import pytest

from rise_formation_env import parallel_env
from rise_formation_env.sim import dynamics, knn_sensing as sensing
from rise_formation_env.sim.config import ConfigError, load_scenario
from rise_formation_env.sim.core import OBS_DIM, FormationCore


def _scene(circles, walls=(), k=3, noise=False, **extra):
    return {
        "base": "paper_scenario2",
        "effects": {"noise": noise, "disturbance": False},
        "init": {"offset": 0.0},
        "obstacles": {"circles": circles, "walls": list(walls), "sensing": "k_nearest", "k": k,
                      "sensing_range": 5.0, **extra},
    }


def _channel(obs, lay, ch):
    pos = obs[lay[f"near_{ch}_position"]].reshape(-1, 2)
    vel = obs[lay[f"near_{ch}_velocity"]].reshape(-1, 2)
    return pos, vel, obs[lay[f"near_{ch}_valid"]]


def test_default_observation_unchanged_and_layout_grows_only_when_enabled():
    env = parallel_env("paper_scenario2")
    assert env.observation_spaces["L"].shape == (OBS_DIM,)
    assert "near_obstacles_position" not in env.observation_layout
    env2 = parallel_env("paper_scenario2", **{"obstacles.sensing": "k_nearest", "obstacles.k": 2})
    assert env2.observation_spaces["L"].shape == (OBS_DIM + sensing.knn_dim(2),)
    lay = env2.observation_layout
    assert [n for n, *_ in env2.observation_fields][-6:] == [n for n, *_ in sensing.knn_fields(2)]
    assert lay["near_robots_valid"].stop == OBS_DIM + sensing.knn_dim(2)
    # the paper's 24 columns are the same with and without the extra channels
    o1, _ = env.reset(seed=3)
    o2, _ = env2.reset(seed=3)
    for a in env.agents:
        np.testing.assert_array_equal(o1[a], o2[a][:OBS_DIM])


@pytest.mark.parametrize("bad, match", [
    ({"obstacles.sensing": "all"}, r"obstacles\.sensing: one of \['nearest', 'k_nearest'\]"),
    ({"obstacles.k": 0}, r"obstacles\.k: an integer in \[1, 64\]"),
    ({"obstacles.k": 65}, r"obstacles\.k: an integer in \[1, 64\]"),
    ({"obstacles.k": 2.5}, r"obstacles\.k: an integer"),
    ({"obstacles.k": True}, r"obstacles\.k"),
])
def test_config_errors_name_the_field(bad, match):
    with pytest.raises(ConfigError, match=match):
        load_scenario("paper_scenario2", **bad)


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_channels_against_hand_placed_obstacles(backend):
    # leader at the origin heading +x (front point at d = 0.4, disc centre 0.2 m behind it)
    circles = [
        {"center": [3.0, 0.0], "radius": 0.5},                       # edge 2.3 m ahead of L's disc centre
        {"center": [0.2, 2.5], "radius": 0.3, "velocity": [1.0, -0.5]},  # moving, to the left
        {"center": [40.0, 0.0], "radius": 0.5},                      # out of range
    ]
    walls = [{"xmin": -2.0, "xmax": -1.0, "ymin": -0.5, "ymax": 0.5}]  # behind L
    env = parallel_env(_scene(circles, walls, k=4), backend=backend)
    obs, _ = env.reset(seed=0)
    lay = env.observation_layout
    core = env.core
    cL = core.body_centers()[0, 0]
    assert np.allclose(cL, [0.2, 0.0])
    pos, vel, ok = _channel(obs["L"], lay, "obstacles")
    # order by edge distance: wall (1.2), moving circle (2.5-0.3=2.2... from (0.2,0): 2.5-0.3 = 2.2), static (2.3)
    np.testing.assert_allclose(ok, [1, 1, 1, 0])
    np.testing.assert_allclose(pos[0], [-1.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(pos[1], [0.0, 2.2], atol=1e-12)
    np.testing.assert_allclose(pos[2], [2.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(pos[3], [5.0, 0.0])       # empty slot: range-capped fill
    np.testing.assert_allclose(vel[3], [0.0, 0.0])
    # relative velocity = obstacle's minus own disc centre's (L moves at v_r = 5 m/s along +x, omega 0)
    v0 = core.vel[0, 0, 0]
    np.testing.assert_allclose(vel[1], [1.0 - v0, -0.5], atol=1e-12)
    np.testing.assert_allclose(vel[2], [-v0, 0.0], atol=1e-12)
    np.testing.assert_allclose(vel[0], [-v0, 0.0], atol=1e-12)
    # robots channel: the other robots' discs, nearest first, never oneself, never in the obstacle channel
    rpos, rvel, rok = _channel(obs["L"], lay, "robots")
    centres = core.body_centers()[0]
    edge = np.hypot(*(centres[1:] - cL).T) - core.body_radius
    order = np.argsort(edge, kind="stable")
    assert rok.tolist() == [1, 1, 1, 1]
    np.testing.assert_allclose(np.hypot(*rpos.T), edge[order][:4], atol=1e-12)
    np.testing.assert_allclose(rvel, 0.0, atol=1e-9)  # the formation starts moving as one


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_robots_channel_ignores_robots_as_obstacles_and_range_cap(backend):
    env = parallel_env(_scene([], k=6, robots_as_obstacles=False, sensing_range=2.0), backend=backend)
    obs, _ = env.reset(seed=0)
    lay = env.observation_layout
    c = env.core.body_centers()[0]
    for j, a in enumerate(env.core.names):
        rpos, _, rok = _channel(obs[a], lay, "robots")
        edge = np.delete(np.hypot(*(c - c[j]).T) - env.core.body_radius, j)
        assert rok.sum() == np.sum(edge <= 2.0)                      # capped at the sensing range
        assert np.all(np.hypot(*rpos[rok > 0].T) <= 2.0 + 1e-12)
        np.testing.assert_allclose(rpos[rok == 0], [[2.0, 0.0]] * int((rok == 0).sum()))
        _, _, ook = _channel(obs[a], lay, "obstacles")
        assert ook.sum() == 0


def test_numpy_and_numba_agree_over_a_noisy_run_with_movers():
    sc = _scene([{"center": [4.0, 1.7], "radius": 0.5, "velocity": [-1.5, 0.0]},
                 {"center": [3.0, -3.0], "radius": 0.4}], walls=[{"xmin": 2, "xmax": 3, "ymin": 3, "ymax": 4}],
                k=3, noise=True)
    envs = [parallel_env(sc, backend=b) for b in ("numpy", "numba")]
    outs = [e.reset(seed=5)[0] for e in envs]
    act = {a: np.array([1.0, -1.0]) for a in envs[0].agents}
    for _ in range(60):
        for a in envs[0].agents:
            np.testing.assert_allclose(outs[0][a], outs[1][a], rtol=0, atol=1e-9)
        outs = [e.step(act)[0] for e in envs]
    lay = envs[0].observation_layout
    assert outs[0]["L"][lay["near_obstacles_valid"]].sum() == 3  # circles, mover and wall all sensed


def test_noise_from_the_seeded_stream():
    sc = _scene([{"center": [6.0, 1.7], "radius": 0.5}], k=2, noise=True)
    a, b = parallel_env(sc), parallel_env(sc)
    oa, ob = a.reset(seed=11)[0], b.reset(seed=11)[0]
    quiet = parallel_env(_scene([{"center": [6.0, 1.7], "radius": 0.5}], k=2, noise=False)).reset(seed=11)[0]
    lay = a.observation_layout
    sl = lay["near_robots_position"]
    np.testing.assert_array_equal(oa["F1"], ob["F1"])            # same seed, same draws
    assert not np.allclose(oa["F1"][sl], quiet["F1"][sl])        # noise is on ...
    assert np.allclose(oa["F1"][sl], quiet["F1"][sl], atol=1.0)  # ... and of the MODEL.md size
    # validity flags and empty slots stay exact
    np.testing.assert_array_equal(oa["F1"][lay["near_robots_valid"]], quiet["F1"][lay["near_robots_valid"]])


def test_scalar_equations_match_hand_values():
    s, nx, ny = sensing.circle_edge(0.0, 0.0, 3.0, 4.0, 1.0)
    assert (float(s), float(nx), float(ny)) == pytest.approx((4.0, 0.6, 0.8))
    s, nx, ny = sensing.wall_edge(0.5, 0.0, 0.0, 2.0, -1.0, 1.0)  # inside, nearest side: left (0.5 deep)
    assert (float(s), float(nx), float(ny)) == pytest.approx((-0.5, 1.0, 0.0))
    s, nx, ny = sensing.wall_edge(3.0, 2.0, 0.0, 2.0, -1.0, 1.0)  # outside, nearest corner (2, 1)
    assert (float(s), float(nx), float(ny)) == pytest.approx((math.sqrt(2.0), -1 / math.sqrt(2), -1 / math.sqrt(2)))
    vx, vy = dynamics.point_velocity(math.sin(math.pi / 2), math.cos(math.pi / 2), 2.0, 1.0, 0.2)  # eq. (2)
    assert (float(vx), float(vy)) == pytest.approx((-0.2, 2.0))
    x, y, rvx, rvy = sensing.sensed_point(2.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, math.pi / 2, 0, 0, 0, 0, 0.1, 0.05,
                                          0.25, 0.05)
    assert (float(x), float(y), float(rvx), float(rvy)) == pytest.approx((2.0, 0.0, 0.0, -1.0), abs=1e-12)


def test_determinism_copy_and_pickle_with_k_nearest():
    import copy
    import pickle

    sc = _scene([{"center": [8.0, 1.7], "radius": 0.5, "velocity": [-1.0, 0.0]}], k=2, noise=True)
    env = parallel_env(sc)
    env.reset(seed=2)
    act = {a: np.array([0.5, 0.2]) for a in env.agents}
    for _ in range(5):
        env.step(act)
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    ref = [env.step(act)[0] for _ in range(5)]
    for t in twins:
        got = [t.step(act)[0] for _ in range(5)]
        for r, g in zip(ref, got):
            for a in env.agents:
                np.testing.assert_array_equal(r[a], g[a])


def test_batched_core_env_k_equals_single():
    cfg = load_scenario(_scene([{"center": [8.0, 1.7], "radius": 0.5, "velocity": [-1.0, 0.0]}], k=2, noise=True))
    big = FormationCore(cfg, num_envs=3)
    big.reset(seeds=[4, 5, 6])
    one = FormationCore(cfg, num_envs=1)
    one.reset(seeds=[5])
    a = np.zeros((3, big.n_robots, 2))
    for _ in range(4):
        rb = big.step(a)
        r1 = one.step(a[:1])
    np.testing.assert_array_equal(rb.obs[1], r1.obs[0])
