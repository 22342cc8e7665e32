"""The batched env (rise_formation_env.envs.vector): equivalence with the ParallelEnv, auto-reset, bad input."""

from __future__ import annotations

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.envs import vector
from rise_formation_env.sim.core import BACKENDS

INFO_KEYS = ("separation_error", "bearing_error", "ref_error", "pose", "velocity", "tau", "clearance",
             "clearance_obstacles", "clearance_robots", "collision", "saturated",
             "reward_formation", "reward_effort", "reward_collision")

EQUIV_CASES = [
    # noise, disturbances and obstacles on; truncation every 40 steps -> auto-resets
    ("paper_scenario2", {"max_cycles": 40}),
    # runaway |v| -> divergence terminations at different times in different environments
    ("paper_scenario1", {"termination.max_speed": 5.15, "max_cycles": 500}),
    # two agents, the other robots driven by the batched reference policy
    ("paper_scenario1", {"max_cycles": 45, "controlled": ["F1", "F3"], "controller.variant": "stabilised"}),
]


def _snapshot(x):
    if isinstance(x, dict):
        return {k: _snapshot(v) for k, v in x.items()}
    return x.copy() if isinstance(x, np.ndarray) else x


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("scenario,overrides", EQUIV_CASES, ids=["truncation", "divergence", "builtin-policy"])
def test_env_k_of_the_batch_is_exactly_a_parallel_env(backend, scenario, overrides):
    """Property: for several seeds, env k of a batch reproduces, bit for bit, a
    ParallelEnv seeded seed + k, across auto-resets (ParallelEnv: reset() without a seed)."""
    if backend == "numba":
        pytest.importorskip("numba")
    E, T, seed = 4, 150, 21
    venv = vector.make(scenario, E, backend=backend, **overrides)
    obs, infos = venv.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-12, 12, (T, E, venv.n_agents, 2)).astype(np.float32)
    traj = []
    for t in range(T):
        traj.append(_snapshot(venv.step(acts[t])))
    resets = 0
    for k in range(E):
        env = rfe.parallel_env(scenario, backend=backend, **overrides)
        assert env.possible_agents == venv.agents
        o, inf = env.reset(seed=seed + k)
        for i, a in enumerate(env.agents):
            assert np.array_equal(o[a], obs[k, i])
            assert inf[a]["t"] == infos["t"][k]
        for t in range(T):
            o, r, te, tr, inf = env.step({a: acts[t, k, i] for i, a in enumerate(env.agents)})
            vo, vr, vte, vtr, vinf = traj[t]
            ended = not env.agents
            assert bool(vinf.get("_final_obs", np.zeros(E, bool))[k]) == ended
            fo = vinf["final_obs"] if ended else vo
            fi = vinf["final_info"] if ended else vinf
            for i, a in enumerate(env.possible_agents):
                assert np.array_equal(o[a], fo[k, i]), (k, t, a)
                assert r[a] == vr[k, i] and te[a] == vte[k, i] and tr[a] == vtr[k, i], (k, t, a)
                for key in INFO_KEYS:
                    assert np.array_equal(inf[a][key], fi[key][k, i]), (key, k, t, a)
                assert inf[a]["t"] == fi["t"][k]
                assert inf[a]["diverged"] == fi["diverged"][k]
                assert inf[a]["divergence_cause"] == fi["divergence_cause"][k]
                dt = fi["divergence_time"][k]
                assert inf[a]["divergence_time"] == (None if np.isnan(dt) else dt)
            if ended:
                resets += 1
                o, inf = env.reset()
                for i, a in enumerate(env.possible_agents):
                    assert np.array_equal(o[a], vo[k, i]), ("first obs after auto-reset", k, t)
                    assert inf[a]["t"] == vinf["t"][k] == 0.0
    assert resets >= E  # every environment went through at least one auto-reset


def test_shapes_spaces_and_infos():
    E = 3
    venv = vector.make("paper_scenario2", E, max_cycles=5)
    A = venv.n_agents
    assert venv.agents == ["L", "F1", "F2", "F3", "F4", "F5"] and venv.num_envs == E
    assert venv.observation_space("F1").shape == (24,) and venv.action_space("F1").shape == (2,)
    assert venv.observation_layout["separation"] == slice(0, 1)
    assert venv.graph.names == venv.robots and venv.dt_control == venv.config.sim.dt
    obs, infos = venv.reset(seed=0)
    assert obs.shape == (E, A, 24) and obs.dtype == np.float64
    for t in range(5):
        obs, rew, term, trunc, infos = venv.step(np.zeros((E, A, 2), np.float32))
    assert rew.shape == term.shape == trunc.shape == (E, A)
    assert trunc.all() and not term.any()
    for k in INFO_KEYS:
        assert infos[k].shape[:2] == (E, A), k
    for k in ("t", "diverged", "divergence_cause", "divergence_time"):
        assert infos[k].shape == (E,), k
    # last step truncated every env: same-step auto-reset
    assert infos["_final_obs"].all() and infos["_final_info"].all()
    assert infos["final_observation"] is infos["final_obs"]
    assert np.all(infos["t"] == 0.0) and np.allclose(infos["final_info"]["t"], 5 * venv.dt_control)
    assert venv.metadata["autoreset_mode"].name == "SAME_STEP"
    # batch_infos: per-robot arrays of the step just taken (terminal rows for ended envs)
    bi = vector.batch_infos(infos)
    assert bi["separation_error"].shape == (E, 6) and bi["ref_error"].shape == (E, 3)
    assert np.allclose(bi["t"], 5 * venv.dt_control)
    assert venv.state().shape == (E, 6 * 5 + 4)


def test_seeds_list_and_disabled_autoreset():
    venv = vector.make("paper_scenario1", 3, autoreset_mode="disabled", max_cycles=3)
    o1, _ = venv.reset(seed=[5, None, 7])
    o2, _ = vector.make("paper_scenario1", 3).reset(seed=5)
    assert np.array_equal(o1[0], o2[0])
    a = np.zeros((3, 6, 2))
    for _ in range(3):
        obs, rew, term, trunc, infos = venv.step(a)
    assert trunc.all() and "final_obs" not in infos
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(a)
    obs, infos = venv.reset(options={"reset_mask": np.array([True, False, True])})
    assert infos["t"].tolist() == [0.0, 3 * venv.dt_control, 0.0]
    with pytest.raises(RuntimeError, match="environment 1"):
        venv.step(a)


def test_bad_actions_name_environment_and_agent():
    venv = vector.make("paper_scenario1", 2)
    with pytest.raises(RuntimeError, match="before reset"):
        venv.step(np.zeros((2, 6, 2)))
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape must be .*\(2, 6, 2\)"):
        venv.step(np.zeros((2, 5, 2)))
    with pytest.raises(TypeError, match="floating"):
        venv.step(np.zeros((2, 6, 2), dtype=np.int64))
    bad = np.zeros((2, 6, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match=r"agent 'F3' in environment 1: must be finite"):
        venv.step(bad)
    with pytest.raises(TypeError, match="real numbers"):
        venv.step([[["a", "b"]] * 6] * 2)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(KeyError, match="unknown agent"):
        venv.observation_space("F9")
    # out-of-bounds but finite actions are clipped, as in the ParallelEnv
    venv.reset(seed=0)
    _, _, _, _, i1 = venv.step(np.full((2, 6, 2), 1e6))
    assert np.all(i1["tau"] == venv.config.robot.tau_max)


def test_reference_policy_drives_uncontrolled_robots():
    venv = vector.make("paper_scenario1", 2, controlled=["F2"], **{"controller.variant": "stabilised"})
    assert venv.agents == ["F2"]
    obs, _ = venv.reset(seed=1)
    assert obs.shape == (2, 1, 24)
    for _ in range(20):
        obs, rew, term, trunc, infos = venv.step(np.zeros((2, 1, 2), np.float32))
    tau_all = vector.batch_infos(infos)["tau"]
    assert np.any(tau_all[:, 0] != 0.0)  # the leader is driven by the reference controller
    assert np.all(infos["tau"][:, 0] == 0.0)  # the agent's own zero torques
