"""Bad input through the env: clear errors naming the agent, clipping, divergence handling."""

from __future__ import annotations

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.sim.config import ConfigError


def _zeros(env, **extra):
    acts = {a: np.zeros(2, np.float32) for a in env.agents}
    acts.update(extra)
    return acts


@pytest.fixture
def env(make_env):
    e = make_env(max_cycles=50)
    e.reset(seed=0)
    return e


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((1, 2)), np.zeros((2, 1)), np.float64(1.0), [1.0], [],
                                 np.zeros((2, 2))])
def test_wrong_shape_names_the_agent(env, bad):
    t = env.core.t.copy()
    with pytest.raises(ValueError, match=r"agent 'F3'.*shape must be \(2,\)"):
        env.step(_zeros(env, F3=bad))
    np.testing.assert_array_equal(env.core.t, t)  # nothing was stepped


@pytest.mark.parametrize("bad", [
    np.array([1, 2]),
    np.array([1, 2], dtype=np.int8),
    np.array([True, False]),
    np.array([1 + 1j, 2.0]),
    np.array(["1.0", "2.0"]),
    np.array([1.0, 2.0], dtype=object),
    [True, False],
    [1 + 2j, 0.5],
    ["a", "b"],
    None,
])
def test_wrong_dtype_names_the_agent(env, bad):
    with pytest.raises(TypeError, match=r"agent 'F2'"):
        env.step(_zeros(env, F2=bad))


def test_python_floats_and_both_float_widths_are_accepted(env):
    obs, *_ = env.step(_zeros(env, L=[1.0, -1.0], F1=(0.5, 0.5), F2=np.array([1, 2], np.float64)))
    assert set(obs) == set(env.possible_agents)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_name_the_agent(env, value):
    t = env.core.t.copy()
    with pytest.raises(ValueError, match=r"agent 'F4'.*finite"):
        env.step(_zeros(env, F4=np.array([0.0, value], np.float32)))
    np.testing.assert_array_equal(env.core.t, t)
    # the env is still usable after the rejected step
    env.step(_zeros(env))


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("bad", [[np.inf, 0.0], [-np.inf, np.inf], [0.0, np.nan]])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_non_finite_actions_raise_the_error_not_a_numpy_warning(env, bad, dtype):
    """Under ``-W error`` the user still sees the clear ValueError (finiteness is checked before
    any arithmetic on the values), on the fast path (every action a float (2,) array) too."""
    acts = {a: np.zeros(2, dtype) for a in env.agents}
    acts["F4"] = np.array(bad, dtype)
    with pytest.raises(ValueError, match=r"agent 'F4'.*finite"):
        env.step(acts)


def test_unknown_agent_is_named(env):
    with pytest.raises(KeyError, match=r"unknown agent 'F9'"):
        env.step(_zeros(env, F9=np.zeros(2, np.float32)))
    with pytest.raises(KeyError, match=r"'F9'"):
        env.action_space("F9")
    with pytest.raises(KeyError, match=r"'F9'"):
        env.observation_space("F9")


def test_missing_agents_are_named(env):
    acts = _zeros(env)
    del acts["F5"], acts["L"]
    with pytest.raises(KeyError, match=r"missing.*'L'.*'F5'"):
        env.step(acts)


def test_actions_not_a_dict(env):
    with pytest.raises(TypeError, match="dict"):
        env.step([np.zeros(2)] * 6)


def test_step_before_reset(make_env):
    e = make_env()
    with pytest.raises(RuntimeError, match="before reset"):
        e.step({a: np.zeros(2, np.float32) for a in e.possible_agents})


def _finish(e):
    while e.agents:
        e.step({a: np.zeros(2, np.float32) for a in e.agents})


def test_step_after_the_episode_ended_is_an_error(make_env):
    e = make_env(max_cycles=3)
    e.reset(seed=0)
    _finish(e)
    with pytest.raises(RuntimeError, match="reset"):
        e.step({"L": np.zeros(2, np.float32)})
    with pytest.raises(RuntimeError):
        e.step({})
    e.reset(seed=0)
    e.step({a: np.zeros(2, np.float32) for a in e.agents})


def test_action_for_a_finished_agent_names_the_agent(make_env):
    e = make_env(max_cycles=3)
    e.reset(seed=0)
    _finish(e)
    with pytest.raises(Exception, match=r"'F2'"):
        e.step({"F2": np.zeros(2, np.float32)})


def test_bad_seed_and_render_mode(make_env):
    e = make_env()
    for seed in (-1, 1.5, True, "0"):
        with pytest.raises((ValueError, TypeError), match="seed"):
            e.reset(seed=seed)
    with pytest.raises(ValueError, match="render_mode"):
        rfe.parallel_env(render_mode="video")


def test_bad_config_through_the_env():
    with pytest.raises(ConfigError, match=r"unknown key sim\.dtt"):
        rfe.parallel_env(**{"sim.dtt": 0.1})
    with pytest.raises(ConfigError, match=r"^sim\.dt"):
        rfe.parallel_env(dt=0.0)
    with pytest.raises(ConfigError, match=r"^controlled: unknown robot 'Q'"):
        rfe.parallel_env(controlled=["Q"])


# ---------------------------------------------------------------------------
# Clipping
# ---------------------------------------------------------------------------


def test_out_of_bounds_torques_are_clipped(env):
    T = env.config.robot.tau_max
    acts = _zeros(env, L=np.array([T + 15.0, -1e30], np.float32), F1=np.array([3.0, -4.0], np.float32),
                  F2=np.array([-T * 1.00001, T], np.float64), F3=np.array([1e6, 1e6]))
    obs, rew, term, trunc, infos = env.step(acts)
    np.testing.assert_array_equal(infos["L"]["tau"], [T, -T])
    np.testing.assert_array_equal(infos["F1"]["tau"], [3.0, -4.0])
    np.testing.assert_allclose(infos["F2"]["tau"], [-T, T])
    np.testing.assert_array_equal(infos["F3"]["tau"], [T, T])
    assert infos["L"]["saturated"] and infos["F3"]["saturated"] and not infos["F1"]["saturated"]
    assert all(np.isfinite(list(rew.values())))
    # the clipped torque is what acted: same state as sending the bound itself
    e2 = rfe.parallel_env(max_cycles=50)
    e2.reset(seed=0)
    _, _, _, _, inf2 = e2.step(_zeros(e2, L=np.array([T, -T], np.float32), F1=np.array([3.0, -4.0], np.float32),
                                      F2=np.array([-T, T]), F3=np.array([T, T])))
    for a in env.possible_agents:
        np.testing.assert_array_equal(infos[a]["pose"], inf2[a]["pose"])
        np.testing.assert_array_equal(infos[a]["velocity"], inf2[a]["velocity"])


def test_out_of_bounds_velocity_commands_are_clipped(make_env):
    e = make_env(action_mode="velocity", max_cycles=10, noise=False, disturbance=False)
    e.reset(seed=0)
    hi = e.action_space("L").high
    e2 = make_env(action_mode="velocity", max_cycles=10, noise=False, disturbance=False)
    e2.reset(seed=0)
    _, _, _, _, i1 = e.step({a: np.array([1e9, -1e9]) for a in e.agents})
    _, _, _, _, i2 = e2.step({a: np.array([hi[0], -hi[1]]) for a in e2.agents})
    for a in e.agents:
        np.testing.assert_array_equal(i1[a]["tau"], i2[a]["tau"])
        assert np.all(np.abs(i1[a]["tau"]) <= e.config.robot.tau_max)


# ---------------------------------------------------------------------------
# Divergence
# ---------------------------------------------------------------------------


def test_divergence_ends_the_episode_with_a_flag_and_finite_observations(make_env):
    e = make_env(max_cycles=1000, **{"robot.tau_max": 1e4, "termination.max_omega": 5.0,
                                     "termination.max_speed": 20.0, "termination.on_collision": False})
    e.reset(seed=1)
    for k in range(200):
        obs, rew, term, trunc, infos = e.step({a: np.array([1e4, -1e4], np.float32) for a in e.agents})
        if not e.agents:
            break
    assert e.agents == [] and k < 199
    assert all(term.values()) and not any(trunc.values())
    for a in e.possible_agents:
        inf = infos[a]
        assert inf["diverged"] is True
        assert "omega" in inf["divergence_cause"]
        assert inf["divergence_time"] == pytest.approx(inf["t"]) and inf["divergence_time"] > 0
        assert np.all(np.isfinite(obs[a])) and np.isfinite(rew[a])
    with pytest.raises(RuntimeError):
        e.step({a: np.zeros(2, np.float32) for a in e.possible_agents})
    # a new episode starts clean
    obs, infos = e.reset(seed=1)
    assert all(not i["diverged"] and i["divergence_cause"] == "" and i["divergence_time"] is None
               for i in infos.values())


def test_runaway_formation_error_is_divergence(make_env):
    e = make_env(max_cycles=3000, **{"termination.max_error_factor": 0.5, "termination.on_collision": False})
    e.reset(seed=0)
    k = 0
    while e.agents and k < 3000:
        obs, rew, term, trunc, infos = e.step(
            {a: (np.array([10.0, 10.0]) if a == "F1" else np.array([-10.0, -10.0])).astype(np.float32)
             for a in e.agents})
        k += 1
    assert e.agents == [] and all(term.values())
    assert infos["F1"]["diverged"] and "formation error" in infos["F1"]["divergence_cause"]
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_huge_speed_is_divergence(make_env):
    e = make_env(max_cycles=3000, **{"robot.tau_max": 1e3, "termination.max_speed": 8.0,
                                     "termination.on_collision": False, "termination.max_error_factor": 1e3})
    e.reset(seed=0)
    while e.agents:
        obs, rew, term, trunc, infos = e.step({a: np.array([1e3, 1e3], np.float32) for a in e.agents})
    assert infos["L"]["diverged"] and "|v| > 8.0" in infos["L"]["divergence_cause"]
    assert infos["L"]["t"] < 0.1
