"""PettingZoo faces: PettingZoo's own checks, spaces, observation layout, infos, rewards, episode end."""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
)

import rise_formation_env as rfe
from rise_formation_env.sim.core import OBSERVATION_FIELDS

AGENTS = ["L", "F1", "F2", "F3", "F4", "F5"]

# api_test's generic advice that does not apply here: the observation Box is
# unbounded by design (positions, errors), and agents are named after the paper (Remark 11).
_EXPECTED_AEC_WARNINGS = (
    "observation space value is infinity",
    "observation space value is -infinity",
    "named in the format",
)


def _check_warnings(record, allowed=()):
    bad = [str(w.message) for w in record if not any(a in str(w.message) for a in allowed)]
    assert not bad, bad


def test_parallel_api_test():
    env = rfe.parallel_env("paper_scenario1", max_cycles=60)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=100)  # runs into truncation at 60
    _check_warnings(rec)


def test_parallel_api_test_obstacles_and_large_formation():
    for name in ("paper_scenario2", "large_wedge_24"):
        env = rfe.parallel_env(name, max_cycles=30)
        with warnings.catch_warnings(record=True) as rec:
            warnings.simplefilter("always")
            parallel_api_test(env, num_cycles=40)
        _check_warnings(rec)


def test_aec_api_test():
    env = rfe.env("paper_scenario1", max_cycles=60)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        api_test(env, num_cycles=100)
    _check_warnings(rec, _EXPECTED_AEC_WARNINGS)


def test_render_test_rgb_array_and_human():
    def env_fn(render_mode=None):
        return rfe.env("paper_scenario1", max_cycles=50, render_mode=render_mode)

    def not_blank(frame):
        return frame.std() > 1.0 and frame.shape[0] >= 100 and frame.shape[1] >= 100

    render_test(env_fn, custom_tests={"rgb_array": not_blank})


def test_rgb_frames_change_as_the_robots_move():
    env = rfe.parallel_env("paper_scenario1", max_cycles=400, render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(300):
        env.step({a: np.array([5.0, -5.0], np.float32) for a in env.agents})
    f1 = env.render()
    assert f0.dtype == np.uint8 and f0.shape == f1.shape and f0.shape[2] == 3
    assert np.mean(f0 != f1) > 0.001
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        rfe.parallel_env(render_mode="ascii")


def test_max_cycles_test():
    max_cycles_test(types.SimpleNamespace(parallel_env=rfe.parallel_env, env=rfe.env))


def test_pettingzoo_seed_tests():
    parallel_seed_test(lambda: rfe.parallel_env("paper_scenario1", max_cycles=200), num_cycles=200)
    seed_test(lambda: rfe.env("paper_scenario1", max_cycles=50), num_cycles=50)


# ---------------------------------------------------------------------------
# Metadata, agents, spaces
# ---------------------------------------------------------------------------


def test_metadata_agents_and_spaces(make_env):
    env = make_env()
    md = env.metadata
    assert md["name"] and md["is_parallelizable"] is True and md["render_fps"] > 0
    assert set(md["render_modes"]) == {"human", "rgb_array"}
    assert env.possible_agents == AGENTS
    assert env.robots == tuple(AGENTS) and env.graph.names == tuple(AGENTS)
    assert env.agents == []
    for a in AGENTS:
        o, act = env.observation_space(a), env.action_space(a)
        assert isinstance(o, spaces.Box) and o.shape == (24,) and o.dtype == np.float64
        assert isinstance(act, spaces.Box) and act.shape == (2,) and act.dtype == np.float32
        np.testing.assert_array_equal(act.high, [env.config.robot.tau_max] * 2)
        np.testing.assert_array_equal(act.low, [-env.config.robot.tau_max] * 2)
        assert env.observation_space(a) is o and env.action_space(a) is act
    assert env.dt_control == pytest.approx(0.001)
    assert env.config.robot.front_distance == 0.4
    # a raised tau_max widens the action space
    env2 = make_env(**{"robot.tau_max": 25.0})
    np.testing.assert_array_equal(env2.action_space("F1").high, [25.0, 25.0])


def test_observation_layout_matches_interface():
    env = rfe.parallel_env()
    lay = env.observation_layout
    names = [f[0] for f in OBSERVATION_FIELDS]
    assert names == [
        "separation", "bearing", "separation_d", "bearing_d", "v", "omega", "theta",
        "leader_v", "leader_omega", "leader_theta", "leader_tau", "obstacle_distance",
        "obstacle_angle", "ref_error", "ref_velocity", "ref_acceleration", "ref_jerk", "is_root",
    ]
    assert list(lay) == names
    k = 0
    for name, size, _, _ in OBSERVATION_FIELDS:
        assert lay[name] == slice(k, k + size)
        k += size
    assert k == env.observation_space("L").shape[0]
    assert rfe.observation_layout() == lay


def test_observation_contents_noise_free(make_env):
    env = make_env(noise=False, disturbance=False, max_cycles=20)
    obs, infos = env.reset(seed=4)
    lay = env.observation_layout
    g = env.graph
    for k, a in enumerate(AGENTS):
        o, inf = obs[a], infos[a]
        assert np.all(np.isfinite(o))
        p = g.parent[k]
        assert o[lay["is_root"]][0] == (1.0 if k == 0 else 0.0)
        assert o[lay["separation_d"]][0] == pytest.approx(g.separation[k])
        assert o[lay["bearing_d"]][0] == pytest.approx(g.bearing[k])
        np.testing.assert_allclose(o[lay["ref_velocity"]], [5.0, 0.0])  # Scenario I, before the turn
        np.testing.assert_allclose(o[lay["theta"]], inf["pose"][2])
        assert o[lay["v"]][0] == pytest.approx(5.0)  # every robot starts at v_r
        if k == 0:
            assert o[lay["separation"]][0] == 0.0
            np.testing.assert_allclose(o[lay["ref_error"]], 0.0, atol=1e-12)  # starts on its reference
            assert o[lay["leader_theta"]][0] == o[lay["theta"]][0]
        else:
            np.testing.assert_array_equal(o[lay["ref_error"]], 0.0)
            # measured = true geometry with the noise off; initial offsets are at most 0.2 m
            L = o[lay["separation"]][0]
            assert L == pytest.approx(g.separation[k] - inf["separation_error"], abs=1e-12)
            assert abs(L - 2.0) <= 0.2 + 1e-12
            leader = AGENTS[p]
            assert o[lay["leader_v"]][0] == obs[leader][lay["v"]][0]
            assert o[lay["leader_theta"]][0] == obs[leader][lay["theta"]][0]
    # initial offsets are real (not all zero) and headings start equal (zero heading error)
    assert max(abs(infos[a]["separation_error"]) for a in AGENTS[1:]) > 1e-3
    assert len({float(infos[a]["pose"][2]) for a in AGENTS}) == 1
    # leader_tau is the leader's last wheel torque
    acts = {a: np.array([0.5 * k, -0.25 * k], np.float32) for k, a in enumerate(AGENTS)}
    obs, *_ = env.step(acts)
    for k, a in enumerate(AGENTS[1:], start=1):
        np.testing.assert_allclose(obs[a][lay["leader_tau"]], acts[AGENTS[g.parent[k]]])
    np.testing.assert_array_equal(obs["L"][lay["leader_tau"]], 0.0)


def test_infos_rewards_and_state(make_env):
    env = make_env(max_cycles=20)
    obs, infos = env.reset(seed=5)
    assert set(infos) == set(AGENTS)
    keys = {"t", "separation_error", "bearing_error", "ref_error", "pose", "velocity", "tau", "clearance",
            "collision", "saturated", "diverged", "divergence_cause", "divergence_time",
            "reward_formation", "reward_effort", "reward_collision"}
    assert keys <= set(infos["F1"])
    obs, rew, term, trunc, infos = env.step({a: np.array([1.0, 2.0], np.float32) for a in env.agents})
    w = env.config.reward
    for a in AGENTS:
        inf = infos[a]
        assert inf["t"] == pytest.approx(0.001)
        parts = inf["reward_formation"] + inf["reward_effort"] + inf["reward_collision"]
        assert rew[a] == pytest.approx(parts, abs=1e-12)
        assert inf["reward_effort"] == pytest.approx(-w.effort * 5.0 / env.config.robot.tau_max**2)  # ||(1, 2)||^2 / tau_max^2
        if a != "L":
            expect = -w.formation * (abs(inf["separation_error"]) + abs(inf["bearing_error"]))
            assert inf["reward_formation"] == pytest.approx(expect, abs=1e-12)
        assert inf["diverged"] is False and inf["divergence_cause"] == "" and inf["divergence_time"] is None
        assert inf["collision"] is False and inf["clearance"] > 0
    st = env.state()
    assert env.state_space.contains(st) and st.shape == (6 * 5 + 4,)
    for k, a in enumerate(AGENTS):
        np.testing.assert_allclose(st[5 * k: 5 * k + 3], infos[a]["pose"])
        np.testing.assert_allclose(st[5 * k + 3: 5 * k + 5], infos[a]["velocity"])
    assert st[-1] == pytest.approx(0.001)


def test_truncation_at_max_cycles(make_env):
    env = make_env(max_cycles=5)
    env.reset(seed=0)
    for k in range(5):
        obs, rew, term, trunc, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert all(trunc.values()) == (k == 4)
        assert not any(term.values())
    assert env.agents == []
    assert set(obs) == set(rew) == set(trunc) == set(infos) == set(AGENTS)
    env.reset()
    assert env.agents == AGENTS


def _column(on_collision, separation, max_cycles=50):
    return rfe.parallel_env(
        "paper_scenario1", max_cycles=max_cycles, noise=False, disturbance=False,
        **{"formation.preset": "column", "formation.n_followers": 1, "formation.separation": separation,
           "init.offset": 0.0, "termination.on_collision": on_collision},
    )


def _ram(env, n=400):
    """Drive F1 (behind L) into L: L brakes, F1 accelerates."""
    for k in range(n):
        out = env.step({"L": np.array([-10.0, -10.0], np.float32), "F1": np.array([10.0, 10.0], np.float32)})
        if not env.agents:
            return k, out
    return n, out


def test_collision_terminates_when_configured():
    env = _column(True, 1.0, max_cycles=1000)  # body discs 1.4 m apart at the start
    _, infos = env.reset(seed=0)
    assert not infos["F1"]["collision"]
    k, (obs, rew, term, trunc, infos) = _ram(env)
    assert k < 400 and env.agents == []
    assert all(term.values()) and not any(trunc.values())
    assert infos["F1"]["collision"] and infos["L"]["collision"] and infos["F1"]["clearance"] <= 0
    assert infos["F1"]["reward_collision"] == -env.config.reward.collision
    assert not infos["F1"]["diverged"]


def test_collision_counted_but_not_terminal_when_switched_off():
    env = _column(False, 1.0, max_cycles=1000)
    env.reset(seed=0)
    for _ in range(400):
        obs, rew, term, trunc, infos = env.step(
            {"L": np.array([-10.0, -10.0], np.float32), "F1": np.array([10.0, 10.0], np.float32)})
        if infos["F1"]["collision"]:
            break
    assert infos["F1"]["collision"] and not any(term.values()) and env.agents == ["L", "F1"]
    assert infos["F1"]["reward_collision"] == -env.config.reward.collision
    assert rew["F1"] <= -env.config.reward.collision


def test_start_in_collision_terminates_on_the_first_step():
    env = _column(True, 0.2)  # separation 0.2 m: body discs 0.6 m apart < 0.7 m, overlapping from the start
    _, infos = env.reset(seed=0)
    assert infos["F1"]["collision"]
    obs, rew, term, trunc, infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert all(term.values()) and env.agents == []


def test_every_episode_ends_by_max_cycles():
    env = _column(True, 0.2, max_cycles=5)
    env.reset(seed=0)
    for _ in range(10):
        if not env.agents:
            break
        env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert env.agents == []


def test_velocity_mode_tracks_the_command(make_env):
    env = make_env(action_mode="velocity", noise=False, disturbance=False, max_cycles=1500,
                   **{"termination.on_collision": False, "termination.max_error_factor": 1e3})
    env.reset(seed=0)
    cmd = np.array([3.0, 0.5], np.float32)
    for _ in range(1500):
        obs, rew, term, trunc, infos = env.step({a: cmd for a in env.agents})
    for a in AGENTS:
        np.testing.assert_allclose(infos[a]["velocity"], cmd, atol=0.02)
        assert np.all(np.abs(infos[a]["tau"]) <= env.config.robot.tau_max)


def test_controlled_subset_makes_the_others_builtin(make_env):
    from rise_formation_env import controllers

    if not hasattr(controllers, "make"):
        pytest.skip("built-in reference controller not available")
    env = make_env(controlled=["L", "F2"], max_cycles=30)
    assert env.possible_agents == ["L", "F2"] and env.robots == tuple(AGENTS)
    obs, infos = env.reset(seed=0)
    assert set(obs) == {"L", "F2"}
    with pytest.raises(KeyError, match="'F1'"):
        env.step({"L": np.zeros(2, np.float32), "F2": np.zeros(2, np.float32), "F1": np.zeros(2, np.float32)})
    obs, rew, *_ = env.step({"L": np.zeros(2, np.float32), "F2": np.zeros(2, np.float32)})
    assert set(obs) == set(rew) == {"L", "F2"}
