"""Per-reset randomisation (``randomize:``): determinism, batch == single, ranges, effects, and
out-of-range configurations rejected with the dotted field named."""

from __future__ import annotations

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.sim import randomization, rng
from rise_formation_env.envs import vector
from rise_formation_env.sim.config import ConfigError, load_scenario
from rise_formation_env.sim.core import observation_layout
from rise_formation_env.sim.reference import bump_turn_rate

LAY = observation_layout()

#: everything randomised at once, short episodes
ALL = {
    "max_cycles": 40,
    "randomize.reference": {"turns": [1, 4], "first_turn": [0.1, 0.3], "gap": [0.0, 0.2], "duration": [0.2, 0.5],
                            "angle_deg": [20.0, 90.0], "speed": [3.0, 6.0]},
    "randomize.init": {"offset": [0.0, 0.5], "heading_offset_deg": [0.0, 10.0]},
    "randomize.formation": {"separation": [1.5, 3.0], "bearing_deg": [100.0, 140.0]},
    "randomize.plant": {"mass_pct": 20.0, "inertia_pct": 20.0, "friction_pct": 50.0},
    "randomize.obstacles": {"count": [1, 4], "x": [4.0, 12.0], "y": [-5.0, 5.0], "moving": 0.5,
                            "speed": [0.5, 1.0], "clear_start": 0.5},
}


def _episode(env, seed, steps=40):
    obs, _ = env.reset(seed=seed)
    out = [np.stack([obs[a] for a in env.possible_agents])]
    cruise = env.action_map.from_physical(np.array([5.0, 0.0]))  # 5 m/s straight, in the agents' action space
    act = {a: cruise for a in env.possible_agents}
    for _ in range(steps):
        obs, rew, term, trunc, info = env.step(act)
        out.append(np.stack([obs[a] for a in env.possible_agents]))
        if any(term.values()) or any(trunc.values()):
            break
    return np.stack(out)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_same_seed_same_episode_and_unseeded_resets_continue_the_sequence(backend):
    a = rfe.parallel_env("rl_followers", backend=backend, **ALL)
    b = rfe.parallel_env("rl_followers", backend=backend, **ALL)
    e1 = _episode(a, 3)
    assert np.array_equal(e1, _episode(b, 3))
    # unseeded resets after a seeded one: the same sequence of episodes in both envs
    ea, eb = _episode(a, None), _episode(b, None)
    assert np.array_equal(ea, eb)
    assert not np.array_equal(ea[0], e1[0])  # a new draw, not a repeat
    ta, tb = a.core.reference.turn_t0.copy(), b.core.reference.turn_t0.copy()
    assert np.array_equal(ta, tb)


def test_environment_k_of_a_batch_equals_a_single_env_with_that_seed():
    venv = vector.make("rl_followers", 4, **ALL)
    obs, _ = venv.reset(seed=20)
    act = np.tile(venv.action_map.from_physical(np.array([5.0, 0.0])), (4, 5, 1))  # 5 m/s, the agents' space
    batch = [obs]
    for _ in range(30):
        obs, *_ = venv.step(act)
        batch.append(obs)
    batch = np.stack(batch)  # (T, 4, 5, 24)
    for k in (0, 2, 3):
        single = rfe.parallel_env("rl_followers", **ALL)
        ep = _episode(single, 20 + k, steps=30)
        assert np.array_equal(ep, batch[:, k]), k
        c, s = venv.core, single.core
        assert np.array_equal(c.reference.turn_t0[k], s.reference.turn_t0[0])
        assert np.array_equal(c.params.m[k], s.params.m[0]) and np.array_equal(c.sep_d[k], s.sep_d[0])
        assert np.array_equal(c.obstacles.radius[k], s.obstacles.radius[0])


def test_backends_agree_on_a_randomised_scenario():
    a = rfe.parallel_env("rl_followers", backend="numba", **ALL)
    b = rfe.parallel_env("rl_followers", backend="numpy", **ALL)
    for seed in (1, 2):
        np.testing.assert_allclose(_episode(a, seed), _episode(b, seed), rtol=0, atol=1e-8)


def test_draws_stay_in_their_ranges_and_change_what_the_robots_see():
    cfg = load_scenario("rl_followers", **ALL)
    keys = np.array([rng.seed_key(s) for s in range(400)], dtype=np.uint64)
    rr = cfg.randomize.reference
    dr = randomization.draw_reference(rr, keys, 5.0, np.zeros(0), np.zeros(0), np.zeros(0))
    assert dr.turn_t0.shape == (400, 4)
    n = np.isfinite(dr.turn_t0).sum(axis=1)
    assert set(n.tolist()) == {1, 2, 3, 4}  # every count of [1, 4] occurs
    used = np.isfinite(dr.turn_t0)
    mag = np.rad2deg(np.abs(dr.turn_angle[used]))
    assert mag.min() >= 20.0 and mag.max() <= 90.0
    assert (dr.turn_angle[used] > 0).any() and (dr.turn_angle[used] < 0).any()
    assert np.all(dr.turn_angle[~used] == 0.0) and np.all((dr.v >= 3.0) & (dr.v <= 6.0))
    assert dr.turn_t0[:, 0].min() >= 0.1 and dr.turn_t0[:, 0].max() <= 0.3
    ends = dr.turn_t0[:, :-1] + dr.turn_T[:, :-1]
    gaps = dr.turn_t0[:, 1:][used[:, 1:]] - ends[used[:, 1:]]
    assert gaps.min() >= -1e-12 and gaps.max() <= 0.2 + 1e-12  # turns never overlap
    sep, brg = randomization.draw_formation(cfg, keys, np.array([0.0, 2.0, 2.0]), np.deg2rad([0.0, 120.0, -120.0]),
                                            np.array([True, False, False]))
    assert np.all(sep[:, 0] == 0) and sep[:, 1:].min() >= 1.5 and sep[:, 1:].max() <= 3.0
    assert np.all(brg[:, 1] > 0) and np.all(brg[:, 2] < 0)
    assert np.rad2deg(np.abs(brg[:, 1:])).min() >= 100.0 - 1e-9
    pl = randomization.draw_plant(cfg, keys, np.full(3, 5.0), np.full(3, 3.0), np.full((3, 4), 0.1))
    assert pl.mass.min() >= 4.0 and pl.mass.max() <= 6.0 and pl.friction.max() <= 0.15 + 1e-12
    assert np.all(pl.inertia - pl.mass * 0.4**2 > 0)
    # the env uses the drawn values: omega_r of the observation is the drawn profile's,
    # L_d and Psi_d are the drawn ones
    env = rfe.parallel_env("rl_followers", **ALL)
    obs, _ = env.reset(seed=9)
    c = env.core
    for _ in range(12):
        obs, *_ = env.step({a: np.array([5.0, 0.0], np.float32) for a in env.possible_agents})
    w, _, _ = bump_turn_rate(c.t, c.reference.turn_t0[0], c.reference.turn_T[0], c.reference.turn_angle[0])
    assert obs["F1"][LAY["ref_velocity"]][1] == pytest.approx(w[0], abs=1e-12)
    assert obs["F1"][LAY["ref_velocity"]][0] == c.reference.v[0]
    assert obs["F3"][LAY["separation_d"]][0] == c.sep_d[0, c.graph.index("F3")]


def test_random_obstacles_are_sensed_and_clear_of_the_start():
    over = dict(ALL)
    over["randomize.obstacles"] = {"count": [3, 3], "x": [3.0, 4.0], "y": [-1.0, 1.0], "radius": [0.5, 0.5],
                                   "clear_start": 0.2}
    env = rfe.parallel_env("rl_followers", **over)
    env.reset(seed=4)
    c = env.core
    r = c.obstacles.radius[0]
    assert np.sum(np.isfinite(r)) >= 1 and np.all(r[np.isfinite(r)] == 0.5)
    info = c.last_info
    centres = c.body_centers()[0]
    live = np.isfinite(r)
    gap = np.linalg.norm(centres[:, None, :] - c.obstacles.centre0[0][None, live], axis=-1) - 0.5 - c.body_radius
    np.testing.assert_allclose(info["clearance_obstacles"][0], gap.min(axis=1), atol=1e-12)
    assert gap.min() >= 0.2 - 1e-12
    # moving ones: constant velocity of the drawn speed, heading relative to the start heading
    from rise_formation_env.sim.obstacles import circle_positions, circle_velocities

    mv = dict(over)
    mv["randomize.obstacles"] = {"count": [2, 2], "x": [20.0, 30.0], "moving": 1.0, "speed": [1.0, 1.0],
                                 "heading_deg": [90.0, 90.0]}
    env = rfe.parallel_env("rl_followers", **mv)
    env.reset(seed=2)
    ob = env.core.obstacles
    live = np.isfinite(ob.radius[0])
    vel = circle_velocities(ob, env.core.t)[0, live]
    np.testing.assert_allclose(vel, np.tile([0.0, 1.0], (live.sum(), 1)), atol=1e-12)  # start heading 0: +y
    np.testing.assert_allclose(circle_positions(ob, np.array([2.0]))[0, live], ob.centre0[0, live] + 2.0 * vel)
    frame = rfe.parallel_env("rl_followers", render_mode="rgb_array", **over)
    frame.reset(seed=4)
    img = frame.render()
    assert img.ndim == 3 and img.shape[2] == 3
    frame.close()
    # the lane keeps the obstacles off the leader's path
    over["randomize.obstacles"] = {"count": [4, 4], "x": [5.0, 30.0], "y": [-3.0, 3.0], "lane": 1.5}
    env = rfe.parallel_env("rl_followers", **over)
    for s in range(5):
        env.reset(seed=s)
        ob = env.core.obstacles
        live = np.isfinite(ob.radius[0])
        assert np.all(np.abs(ob.centre0[0, live, 1]) - ob.radius[0, live] >= 1.5)


def test_training_scenarios_load_and_run():
    for name in ("rl_train_turns", "rl_train_obstacles"):
        venv = vector.make(name, 2, max_cycles=5)
        assert venv.config.randomize.active
        venv.reset(seed=0)
        for _ in range(5):
            venv.step(np.tile(np.array([5.0, 0.0], np.float32), (2, 5, 1)))
    # an empty section randomises nothing: bit-identical to the scenario without it
    a = rfe.parallel_env("rl_followers", max_cycles=20)
    b = rfe.parallel_env("rl_followers", max_cycles=20, randomize={})
    assert not b.core.randomized
    assert np.array_equal(_episode(a, 1, 20), _episode(b, 1, 20))


@pytest.mark.parametrize("override, field", [
    ({"randomize.reference.angle_deg": [10.0, 200.0]}, "randomize.reference.angle_deg"),
    ({"randomize.reference.speed": [6.0, 3.0]}, "randomize.reference.speed"),
    ({"randomize.reference.duration": [0.0, 2.0]}, "randomize.reference.duration"),
    ({"randomize.reference.turns": [3, 1]}, "randomize.reference.turns"),
    ({"randomize.reference.direction": "up"}, "randomize.reference.direction"),
    ({"randomize.formation.separation": [-1.0, 2.0]}, "randomize.formation.separation"),
    ({"randomize.formation.bearing_deg": [90.0, 190.0]}, "randomize.formation.bearing_deg"),
    ({"randomize.plant.mass_pct": 120.0}, "randomize.plant.mass_pct"),
    ({"randomize.plant": {"inertia_pct": 70.0, "mass_pct": 20.0}}, "randomize.plant.inertia_pct"),
    ({"randomize.init.offset": [0.5, 0.1]}, "randomize.init.offset"),
    ({"randomize.obstacles.count": [0, 100]}, "randomize.obstacles.count"),
    ({"randomize.obstacles.moving": 1.5}, "randomize.obstacles.moving"),
    ({"randomize.obstacles.radius": [0.0, 1.0]}, "randomize.obstacles.radius"),
    ({"randomize.obstacles.bogus": 1}, "randomize.obstacles.bogus"),
    ({"randomize.reference": {"turns": [1, 2]}, "reference.kind": "circle"}, "randomize.reference.turns"),
])
def test_out_of_range_or_inconsistent_ranges_are_rejected_naming_the_field(override, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_scenario("rl_followers", **override)
