"""TorchRL: PettingZooWrapper over the numeric-info ParallelEnv, and the batched FormationTorchRLEnv."""

from __future__ import annotations

import importlib
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason='needs the extra: pip install "rise-formation-env[torchrl]"')
pytest.importorskip("torchrl", reason='needs the extra: pip install "rise-formation-env[torchrl]"')

from torchrl.envs.utils import MarlGroupMapType, check_env_specs  # noqa: E402

import rise_formation_env as rfe  # noqa: E402
from rise_formation_env.envs.torchrl_env import FormationTorchRLEnv, pettingzoo_wrapper  # noqa: E402
from rise_formation_env.envs.vector import AGENT_INFO_KEYS, ENV_INFO_KEYS  # noqa: E402


@pytest.mark.parametrize("scenario", ["paper_scenario1", "paper_scenario2", "rl_followers"])
def test_pettingzoo_wrapper_builds_checks_and_rolls_out(scenario):
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    env = PettingZooWrapper(env=rfe.parallel_env(scenario, info_mode="numeric", max_cycles=12), use_mask=False)
    agents = rfe.parallel_env(scenario).possible_agents
    assert sorted(env.group_map) == sorted(agents)  # names share no prefix: one group per robot
    check_env_specs(env, seed=0)
    td = env.rollout(30, break_when_any_done=False)  # crosses two truncations (max_cycles=12)
    assert td.batch_size == (30,)
    a = agents[-1]
    assert set(td["next", a, "info"].keys()) == set(AGENT_INFO_KEYS + ENV_INFO_KEYS)
    assert td["next", a, "observation"].shape == (30, 1, 24)
    assert int(td["next", "done"].sum()) == 2  # steps 12 and 24
    t = td["next", a, "info", "t"][:, 0]
    dt = rfe.parallel_env(scenario).dt_control
    np.testing.assert_allclose(t[:12].numpy(), dt * np.arange(1, 13), rtol=1e-6)


def _rollout_actions(env, actions):
    """``env.rollout`` with a policy replaying ``actions[t]`` (no break at done: resets are exercised)."""
    it = iter(actions)

    def policy(td):
        td.set(("agents", "action"), next(it).to(td.device))
        return td

    return env.rollout(len(actions), policy=policy, break_when_any_done=False)


def test_batched_env_checks_and_gives_the_wrapped_parallelenv_trajectories():
    E, T, seed = 3, 40, 11
    kw = dict(max_cycles=15, noise=True)
    batched = FormationTorchRLEnv("rl_followers", E, dtype=torch.float64, **kw)
    check_env_specs(batched, seed=0)
    A = batched.n_agents
    gen = torch.Generator().manual_seed(0)
    hi = torch.as_tensor(batched.venv.single_action_space.high)
    acts = [(torch.rand(E, A, 2, generator=gen) * 2 - 1) * hi for _ in range(T)]
    batched.set_seed(seed)
    tb = _rollout_actions(batched, acts)
    assert tb.batch_size == (E, T)
    assert int(tb["next", "done"].sum()) == E * 2  # every formation truncated at steps 15 and 30
    for k in range(E):
        single = pettingzoo_wrapper("rl_followers", group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, **kw)
        single.set_seed(seed + k)
        ts = _rollout_actions(single, [a[k] for a in acts])
        for key in (("agents", "observation"), ("next", "agents", "observation"), ("next", "agents", "reward"),
                    ("next", "done"), ("next", "terminated"), ("next", "truncated")):
            assert torch.equal(tb[k][key], ts[key]), (k, key)
        for name in AGENT_INFO_KEYS + ENV_INFO_KEYS:  # the wrapper stores infos as float32
            got = tb[k]["next", "agents", "info", name].to(torch.float32)
            np.testing.assert_array_equal(got.numpy(), ts["next", "agents", "info", name].numpy(), err_msg=name)


def test_batched_env_reports_divergence_as_codes():
    env = FormationTorchRLEnv("paper_scenario1", 2, max_cycles=100, **{"termination.max_speed": 20.0})
    env.set_seed(0)
    full = env.full_action_spec["agents", "action"].high

    def policy(td):
        td.set(("agents", "action"), full.clone())
        return td

    td = env.rollout(40, policy=policy, break_when_any_done=False)["next"]
    for k in range(2):  # full torque: |v| > 20 m/s within ~11 steps, then partial resets
        end = int(td["done"][k, :, 0].nonzero()[0])
        assert 5 < end < 30 and td["terminated"][k, end] and not td["truncated"][k, end]
        codes = td["agents", "info", "divergence_cause"][k]
        assert codes.dtype == torch.int8 and (codes[end] == 2).all() and (codes[:end] == 0).all()
        assert (td["agents", "info", "diverged"][k, end] == 1).all()
    assert rfe.divergence_cause(2, env.config) == "|v| > 20.0 m/s"


def test_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "torchrl", None)
    monkeypatch.setitem(sys.modules, "torchrl.envs", None)
    monkeypatch.delitem(sys.modules, "rise_formation_env.envs.torchrl_env", raising=False)
    with pytest.raises(ImportError, match=r'pip install "rise-formation-env\[torchrl\]"'):
        importlib.import_module("rise_formation_env.envs.torchrl_env")
    monkeypatch.delitem(sys.modules, "rise_formation_env.envs.torchrl_env", raising=False)


def test_missing_benchmarl_names_its_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "benchmarl", None)
    monkeypatch.setitem(sys.modules, "benchmarl.environments.common", None)
    monkeypatch.delitem(sys.modules, "rise_formation_env.envs.benchmarl_task", raising=False)
    with pytest.raises(ImportError, match=r'pip install "rise-formation-env\[benchmarl\]"'):
        importlib.import_module("rise_formation_env.envs.benchmarl_task")
    monkeypatch.delitem(sys.modules, "rise_formation_env.envs.benchmarl_task", raising=False)
