"""Copies and pickles continue bit for bit.

Every face (ParallelEnv, AEC env, batched env, SB3 adapter, single-agent env)
and every reference policy is copied mid-episode with ``copy.deepcopy`` and
with ``pickle``; original and copy then take the same actions, including an
unseeded ``reset()`` part-way, and must produce identical arrays. The policies'
numba state attributes are views into packed kernel buffers: a copy must alias
its *own* buffers (a copy whose views were detached from its buffers matched
until the first ``reset()`` and then drifted).
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.envs import vector

#: torque-mode Scenario I with one agent: the built-in controller (its NN, RISE
#: state and random input weights) drives the five other robots.
BUILTIN = {"controlled": ["F1"], "controller.variant": "stabilised", "max_cycles": 12,
           "termination.max_error_factor": 1e3, "termination.on_collision": False}
COPIERS = {"deepcopy": copy.deepcopy, "pickle": lambda o: pickle.loads(pickle.dumps(o))}


def _act(k: int, shape) -> np.ndarray:
    n = int(np.prod(shape))
    return (3.0 * np.sin(0.7 * k + np.arange(n))).reshape(shape).astype(np.float32)


def _views_alias(policy) -> None:
    kern = policy._kernel
    if kern is None:
        return
    for name in ("W", "V", "rise_int", "ec0", "theta_jr", "vc_prev", "av_shift"):
        assert np.shares_memory(getattr(policy, name), kern.S), name
    assert np.shares_memory(policy.fresh, kern.B) and np.shares_memory(policy.av_active, kern.B)


def _parallel_run(env, steps: int) -> list:
    out = []
    for k in range(steps):
        if not env.agents:
            obs, _ = env.reset()
            out.append(np.stack([obs[a] for a in env.agents]))
            continue
        acts = {a: _act(k + j, (2,)) for j, a in enumerate(env.agents)}
        obs, rew, term, trunc, infos = env.step(acts)
        out.append(np.stack([obs[a] for a in obs]) if obs else np.zeros(0))
        out.append(np.array([rew[a] for a in rew]))
    return out


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("overrides", [BUILTIN, {"max_cycles": 12}], ids=["builtin", "all_agents"])
def test_parallel_env_copy_continues_through_reset(how, overrides):
    env = rfe.parallel_env("paper_scenario1", **overrides)
    env.reset(seed=4)
    _parallel_run(env, 5)  # mid-episode
    twin = COPIERS[how](env)
    if twin._builtin is not None:
        _views_alias(twin._builtin)
    # the copy's core steps from the copy's own action buffer (bound kernel call, flat view of it)
    assert twin.core._bound_actions is twin._actions and np.shares_memory(twin._flat, twin._actions)
    assert not np.shares_memory(twin._actions, env._actions)
    # 30 steps: the episodes truncate at 12 and are reset (unseeded) twice
    a, b = _parallel_run(env, 30), _parallel_run(twin, 30)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    np.testing.assert_array_equal(env.state(), twin.state())


@pytest.mark.parametrize("how", sorted(COPIERS))
def test_aec_env_copy(how):
    env = rfe.env("paper_scenario1", **BUILTIN)
    env.reset(seed=2)
    for k in range(3):
        env.step(_act(k, (2,)))
    twin = COPIERS[how](env)
    for e in (env, twin):
        for k in range(20):
            if not e.agents:
                e.reset()
            e.step(None if (e.terminations[e.agent_selection] or e.truncations[e.agent_selection]) else _act(k, (2,)))
    np.testing.assert_array_equal(env.state(), twin.state())
    np.testing.assert_array_equal(env.observe("F1"), twin.observe("F1"))


def _vector_run(venv, steps: int, partial_at: int | None = None) -> list:
    out = []
    for k in range(steps):
        if k == partial_at:  # an unseeded partial reset of environment 0
            obs, _ = venv.reset(options={"reset_mask": np.arange(venv.num_envs) == 0})
            out.append(obs)
        obs, rew, term, trunc, infos = venv.step(_act(k, (venv.num_envs, venv.n_agents, 2)))
        out += [obs, rew, infos["pose"], venv.state()]
    return out


@pytest.mark.parametrize("how", sorted(COPIERS))
def test_vector_env_copy_continues_through_resets(how):
    venv = vector.make("paper_scenario1", 3, **BUILTIN)
    venv.reset(seed=1)
    _vector_run(venv, 4)
    twin = COPIERS[how](venv)
    _views_alias(twin._builtin)
    a, b = _vector_run(venv, 25, partial_at=3), _vector_run(twin, 25, partial_at=3)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("how", sorted(COPIERS))
def test_single_agent_env_copy(how):
    env = vector.make_single_agent_env("paper_scenario1", agent="F2", **{k: v for k, v in BUILTIN.items()
                                                                         if k != "controlled"})
    env.reset(seed=7)
    for k in range(4):
        env.step(_act(k, (2,)))
    twin = COPIERS[how](env)
    _views_alias(twin.venv._builtin)

    def run(e):
        out = []
        for k in range(30):
            obs, r, term, trunc, info = e.step(_act(k, (2,)))
            out += [obs, np.array([r]), info["pose"]]
            if term or trunc:
                obs, info = e.reset()
                out.append(obs)
        return out

    a, b = run(env), run(twin)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("how", sorted(COPIERS))
def test_sb3_adapter_copy(how):
    pytest.importorskip("stable_baselines3")
    venv = vector.make_sb3_vec_env("rl_followers", 2, max_cycles=6)
    venv.seed(3)
    venv.reset()
    acts = lambda k: _act(k, (venv.num_envs, 2))  # noqa: E731
    for k in range(2):
        venv.step(acts(k))
    twin = COPIERS[how](venv)
    assert type(twin).__name__ == "FormationSB3VecEnv"
    for k in range(14):
        o1, r1, d1, _ = venv.step(acts(k))
        o2, r2, d2, _ = twin.step(acts(k))
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)


POLICIES = [(n, v) for n in ("nn_rise", "nn", "computed_torque") for v in ("paper", "stabilised")]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("name,variant", POLICIES)
@pytest.mark.parametrize("how", sorted(COPIERS))
def test_policy_copy_continues_through_reset(name, variant, backend, how):
    env = rfe.parallel_env("paper_scenario2", max_cycles=60, **{"termination.on_collision": False,
                                                                "termination.max_error_factor": 1e3})
    pol = controllers.make(name, env, variant=variant, backend=backend)
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    record = []
    for _ in range(40):  # observations of a closed-loop run (the same for both policies)
        record.append(obs)
        obs, *_ = env.step(pol.act(obs))
        if not env.agents:
            break
    pol2 = controllers.make(name, env, variant=variant, backend=backend)
    pol2.reset(seed=1)
    for o in record[:5]:
        pol2.act(o)
    twin = COPIERS[how](pol2)
    _views_alias(twin)
    for k, o in enumerate(record):
        if k in (10, 25):  # a seeded and an unseeded reset part-way
            for p in (pol2, twin):
                p.reset(seed=5 if k == 10 else None)
        a1, a2 = pol2.act(o), twin.act(o)
        assert all(np.array_equal(a1[a], a2[a]) for a in a1), (k, a1, a2)
    # and the batched path
    batch = np.stack([np.stack([o[a] for a in pol2.agents]) for o in record[:2]])
    pol2.reset_batch(num_envs=2)
    twin.reset_batch(num_envs=2)
    np.testing.assert_array_equal(pol2.act_batch(batch), twin.act_batch(batch))


@pytest.mark.parametrize("how", sorted(COPIERS))
def test_rendered_env_copies(how):
    env = rfe.parallel_env("paper_scenario2", render_mode="rgb_array", max_cycles=20)
    env.reset(seed=0)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
    frame = env.render()
    assert frame.ndim == 3
    twin = COPIERS[how](env)
    assert twin._renderer is None  # recreated lazily
    a, b = _parallel_run(env, 6), _parallel_run(twin, 6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    f1, f2 = env.render(), twin.render()
    assert f1.shape == f2.shape
    env.close()
    twin.close()


def test_sb3_adapter_class_is_module_level():
    pytest.importorskip("stable_baselines3")
    venv = vector.make_sb3_vec_env("paper_scenario1", 1, max_cycles=3)
    cls = type(venv)
    assert cls.__module__ == "rise_formation_env.envs.vector" and cls.__qualname__ == "FormationSB3VecEnv"
    assert vector.FormationSB3VecEnv is cls
    pickle.loads(pickle.dumps(venv)).reset()


# -- defect 2: everything random continues the env's seeded stream ---------------------------


def test_unseeded_reset_after_seeded_is_reproducible_single_agent():
    kw = {k: v for k, v in BUILTIN.items() if k != "controlled"}
    runs = []
    for _ in range(2):
        env = vector.make_single_agent_env("paper_scenario1", agent="F1", **kw)
        env.reset(seed=11)
        for k in range(3):
            env.step(_act(k, (2,)))
        out = [env.reset()[0]]
        out += [env.step(_act(k, (2,)))[0] for k in range(8)]
        runs.append(np.array(out))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_builtin_controller_draws_from_the_env_stream():
    """The built-in controller's random NN input weights of an episode are a function of the
    env's key for that episode: the same for the batched env's environment ``k`` and a
    ParallelEnv given the same keys, whatever ``controller.params.seed`` the policy was built
    with and whether the episode was seeded or continued the key sequence."""
    kw = dict(BUILTIN)
    venv = vector.make("paper_scenario1", 2, **kw)
    venv.reset(seed=20)
    venv.reset(options={"reset_mask": np.array([False, True])})  # environment 1: continues seed 21
    penv = rfe.parallel_env("paper_scenario1", **kw, **{"controller.params": {"seed": 99}})
    penv.reset(seed=21)
    penv.reset()
    np.testing.assert_array_equal(venv._builtin.V[1], penv._builtin.V[0])
    np.testing.assert_array_equal(venv.core.keys[1], penv.core.keys[0])
    # drawn from the episode key itself: a policy seeded with it draws the same weights
    c = penv.config.controller
    ref = controllers.make(c.name, penv, variant=c.variant, robots=penv._builtin_robots)
    ref.reset(seed=int(penv.core.keys[0]))
    np.testing.assert_array_equal(ref.V[0], penv._builtin.V[0])
    # and the episode that follows is the same
    for k in range(6):
        a = _act(k, (2, 1, 2))
        vo = venv.step(a)[0]
        po = penv.step({"F1": a[1, 0]})[0]
        np.testing.assert_array_equal(vo[1, 0], po["F1"])
