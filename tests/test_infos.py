"""The faces' shared info building (rise_formation_env.envs.infos): value types and freshness."""

from __future__ import annotations

import copy

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.envs.infos import AGENT_INFO_KEYS, ENV_INFO_KEYS

SCALAR_TYPES = {
    "t": float, "separation_error": float, "bearing_error": float, "clearance": float,
    "clearance_obstacles": float, "clearance_robots": float, "collision": bool, "saturated": bool,
    "diverged": bool, "divergence_cause": str, "reward_formation": float, "reward_effort": float,
    "reward_collision": float,
}
VECTOR_SHAPES = {"ref_error": (3,), "pose": (3,), "velocity": (2,), "tau": (2,)}


def test_default_infos_are_python_scalars_and_fresh_arrays():
    """Every key, with the documented type; arrays are fresh (writing one changes nothing else)."""
    env = rfe.parallel_env("paper_scenario2", max_cycles=5, backend="numpy", controlled=["L", "F2", "F3"])
    _, infos = env.reset(seed=3)
    for _ in range(2):
        _, _, _, _, infos = env.step({a: np.full(2, 3.0, np.float32) for a in env.agents})
    assert list(infos) == ["L", "F2", "F3"]
    for a, info in infos.items():
        assert set(info) == set(AGENT_INFO_KEYS) | set(ENV_INFO_KEYS)
        for k, typ in SCALAR_TYPES.items():
            assert type(info[k]) is typ, (a, k, type(info[k]))
        assert info["divergence_time"] is None
        assert info["clearance"] == min(info["clearance_obstacles"], info["clearance_robots"])
        for k, shape in VECTOR_SHAPES.items():
            assert isinstance(info[k], np.ndarray) and info[k].shape == shape, (a, k)
    # the root's ref_error is e_i of (32); followers get zeros
    assert np.any(infos["L"]["ref_error"] != 0) and not np.any(infos["F2"]["ref_error"])
    q = env.core.q.copy()
    pose_before = infos["F2"]["pose"].copy()
    for a in infos:
        for k in VECTOR_SHAPES:
            infos[a][k][...] = 1e9
    np.testing.assert_array_equal(env.core.q, q)
    assert not np.shares_memory(infos["F2"]["pose"], infos["F3"]["pose"])
    assert np.all(pose_before != 1e9)


@pytest.mark.parametrize("mode", ["default", "numeric"])
def test_parallel_env_results_are_not_changed_by_later_steps(mode):
    """Under the ParallelEnv the core reuses two output blocks in turn (``core.recycle_outputs``): every
    observation, reward and info handed out stays as it was returned, however many steps follow."""
    env = rfe.parallel_env("paper_scenario2", max_cycles=50, **{"info.mode": mode})
    assert env.core.recycle_outputs
    held = [env.reset(seed=1)]
    snaps = [copy.deepcopy(held[0])]
    for k in range(5):
        held.append(env.step({a: np.full(2, 20.0 * (k + 1) * (-1) ** k, np.float32) for a in env.agents}))
        snaps.append(copy.deepcopy(held[-1]))
    np.testing.assert_equal(held, snaps)
    assert not np.array_equal(held[-1][0]["F1"], held[-3][0]["F1"])  # the steps did differ


def test_numeric_single_env_infos_are_rows_of_the_batched_infos():
    """info_mode="numeric": the ParallelEnv's 0-d/(k,) values equal the batched env's row, dtype for dtype."""
    over = dict(max_cycles=20, backend="numpy", controlled=["F1", "F4"], **{"info.mode": "numeric"})
    env = rfe.parallel_env("paper_scenario1", **over)
    venv = rfe.vector.make("paper_scenario1", 1, **over)
    _, inf = env.reset(seed=5)
    _, vinf = venv.reset(seed=5)
    for t in range(3):
        act = np.full((1, 2, 2), 2.0 * t, np.float32)
        _, _, _, _, inf = env.step({a: act[0, i] for i, a in enumerate(env.agents)})
        _, _, _, _, vinf = venv.step(act)
        for i, a in enumerate(env.agents):
            for k in AGENT_INFO_KEYS:
                assert inf[a][k].dtype == vinf[k].dtype and inf[a][k].shape == vinf[k][0, i].shape, (a, k)
                np.testing.assert_array_equal(inf[a][k], vinf[k][0, i])
            for k in ENV_INFO_KEYS:
                assert inf[a][k].dtype == vinf[k].dtype and inf[a][k].shape == (), (a, k)
                np.testing.assert_array_equal(inf[a][k], vinf[k][0])
