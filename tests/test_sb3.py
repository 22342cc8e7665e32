"""The Stable-Baselines3 VecEnv adapter and the single-agent Gymnasium env."""

from __future__ import annotations

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.envs import vector

sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 not installed (pip install rise-formation-env[rl])")

from stable_baselines3.common.vec_env import VecEnv  # noqa: E402


def test_vec_env_api():
    venv = vector.make_sb3_vec_env("paper_scenario2", 2, max_cycles=4)
    assert isinstance(venv, VecEnv)
    assert venv.num_envs == 2 * 6
    assert venv.observation_space.shape == (24,) and venv.action_space.shape == (2,)
    obs = venv.reset()
    assert isinstance(obs, np.ndarray) and obs.shape == (12, 24)
    assert len(venv.reset_infos) == 12
    acts = np.zeros((12, 2), np.float32)
    for t in range(4):
        obs, rew, dones, infos = venv.step(acts)
    assert obs.shape == (12, 24) and rew.shape == (12,) and dones.shape == (12,)
    assert dones.all() and len(infos) == 12
    for i in infos:
        assert i["TimeLimit.truncated"] is True
        assert i["terminal_observation"].shape == (24,)
    # the returned observation starts the next episode; the terminal one differs
    assert not np.array_equal(infos[0]["terminal_observation"], obs[0])
    obs, rew, dones, infos = venv.step(acts)
    assert not dones.any() and infos[0]["TimeLimit.truncated"] is False and "terminal_observation" not in infos[0]


def test_vec_env_seed_attrs_methods():
    venv = vector.make_sb3_vec_env("paper_scenario1", 3)
    venv.seed(10)
    o1 = venv.reset()
    o2, _ = vector.make("paper_scenario1", 3).reset(seed=10)
    assert np.array_equal(o1, o2.reshape(18, 24))  # env e gets seed 10 + e, agents in order
    assert venv.get_attr("agent", indices=[0, 1, 7]) == ["L", "F1", "F1"]
    assert venv.get_attr("env_index", indices=[5, 6]) == [0, 1]
    assert venv.get_attr("render_mode") == [None] * 18
    assert venv.get_attr("dt_control", indices=0) == [venv.venv.dt_control]
    assert venv.env_method("state", indices=[0, 1])[0].shape == (3, 34)
    assert venv.env_is_wrapped(object) == [False] * 18
    venv.set_attr("agent", "X", indices=[2])
    assert venv.get_attr("agent", indices=[2]) == ["X"]
    venv.set_attr("my_flag", 3)
    assert venv.get_attr("my_flag", indices=[4]) == [3]
    with pytest.raises(ValueError, match="all"):
        venv.set_attr("my_flag", 4, indices=[1])
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")


def test_ppo_learns_a_few_steps_on_the_vec_env():
    from stable_baselines3 import PPO

    venv = vector.make_sb3_vec_env("paper_scenario2", 2, max_cycles=50)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, n_epochs=1, seed=0, device="cpu", verbose=0)
    model.learn(256)
    assert model.num_timesteps >= 256


def test_single_agent_env_passes_gymnasium_and_sb3_checks():
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = rfe.make_single_agent_env("paper_scenario1", agent="F1", max_cycles=200,
                                    **{"controller.variant": "stabilised"})
    gym_check(env, skip_render_check=True)
    sb3_check(env, warn=False)
    obs, info = env.reset(seed=3)
    assert obs.shape == (24,) and info["t"] == 0.0 and info["divergence_time"] is None
    obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
    assert isinstance(r, float) and isinstance(term, bool) and isinstance(info["separation_error"], float)
    assert env.venv.agents == ["F1"]
    with pytest.raises(ValueError, match="agent 'F1'"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="agent"):
        rfe.make_single_agent_env("paper_scenario1", agent="F9")


def test_single_agent_env_matches_the_parallel_env():
    """F1 learning, the rest driven by the reference policy: the same trajectory
    as a ParallelEnv with controlled=[F1] (whose built-in policy drives the rest)."""
    over = {"max_cycles": 30, "controller.variant": "stabilised"}
    env = rfe.make_single_agent_env("paper_scenario1", agent="F1", **over)
    penv = rfe.parallel_env("paper_scenario1", controlled=["F1"], **over)
    o, _ = env.reset(seed=4)
    po, _ = penv.reset(seed=4)
    assert np.array_equal(o, po["F1"])
    rng = np.random.default_rng(0)
    for _ in range(30):
        a = rng.uniform(-5, 5, 2).astype(np.float32)
        o, r, term, trunc, info = env.step(a)
        po, pr, pterm, ptrunc, pinfo = penv.step({"F1": a})
        assert np.array_equal(o, po["F1"]) and r == pr["F1"] and term == pterm["F1"] and trunc == ptrunc["F1"]
        assert info["separation_error"] == pinfo["F1"]["separation_error"]
    assert trunc


def test_missing_sb3_error_message(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name.startswith("stable_baselines3"):
            raise ImportError("No module named 'stable_baselines3'")
        return real_import(name, *args, **kwargs)

    from rise_formation_env.envs import sb3_vec_env

    monkeypatch.setattr(sb3_vec_env, "_SB3_CLASS", None)  # the class is built on first use
    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ImportError, match=r'pip install "rise-formation-env\[rl\]"'):
        vector.make_sb3_vec_env("paper_scenario1", 1)
