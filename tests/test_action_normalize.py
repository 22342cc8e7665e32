"""``action.normalize``: every face acts in ``Box(-1, 1)`` with the affine map of
``sim/action_map.py`` to the physical bounds, in both action modes; the analytic policies
give the same trajectory either way; model folders are mapped once."""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.envs import vector
from rise_formation_env.sim.action_map import ActionMap, for_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "baselines", "models")

#: (scenario, overrides, physical bound) of both action modes
MODES = [
    ("paper_scenario1", {"action_mode": "torque"}, [300.0, 300.0]),
    ("rl_followers", {"action_mode": "velocity"}, [10.0, 5.0]),
]


def _norm(over, flag):
    return dict(over, normalize_actions=flag, max_cycles=12)


@pytest.mark.parametrize("scenario,over,high", MODES)
def test_action_map_round_trip_and_bounds(scenario, over, high):
    cfg = rfe.load_scenario(scenario, **_norm(over, True))
    m = for_config(cfg)
    assert m.normalized and m.high.tolist() == high
    a = np.random.default_rng(0).uniform(-1, 1, (64, 2)).astype(np.float32)
    u = m.to_physical(a)
    # the documented affine map, rounded to float32 (the physical space's precision)
    assert np.array_equal(u, (np.asarray(high) * a.astype(np.float64)).astype(np.float32))
    np.testing.assert_allclose(m.to_normalized(u), a, rtol=2**-23, atol=0)
    # a float32 physical command -> normalised (float64) -> the same command, bit for bit
    u32 = np.random.default_rng(1).uniform(-1, 1, (64, 2)).astype(np.float32) * np.float32(high)
    assert np.array_equal(m.to_physical(m.from_physical(u32)), u32)
    # ends of the box and out of range: clipped as physical actions are
    assert m.to_physical(np.array([1.0, -1.0])).tolist() == [high[0], -high[1]]
    assert m.to_physical(np.array([3.0, -1e308])).tolist() == [high[0], -high[1]]
    phys = for_config(rfe.load_scenario(scenario, **_norm(over, False)))
    assert not phys.normalized and np.array_equal(phys.to_physical(u), u)


def _faces(scenario, over, flag):
    """(name, step(a (A, 2)) -> observation array, action space) for every face of one config."""
    kw = _norm(over, flag)
    out = []
    pe = rfe.parallel_env(scenario, **kw)
    pe.reset(seed=5)
    out.append(("parallel", lambda a, e=pe: np.stack(list(e.step(dict(zip(e.agents, a)))[0].values())),
                pe.action_space(pe.possible_agents[0])))
    aec = rfe.env(scenario, **kw)
    aec.reset(seed=5)

    def aec_step(a, e=aec):
        for k in range(len(a)):
            e.step(a[k])
        return np.stack([e.observe(x) for x in e.possible_agents])

    out.append(("aec", aec_step, aec.action_space(aec.possible_agents[0])))
    ve = vector.make(scenario, 2, **kw)
    ve.reset(seed=5)
    out.append(("vector", lambda a, e=ve: e.step(np.stack([a, a]))[0][0], ve.single_action_space))
    try:
        sb = vector.make_sb3_vec_env(scenario, 1, **kw)
    except ImportError:
        sb = None
    if sb is not None:
        sb.seed(5)
        sb.reset()
        out.append(("sb3", lambda a, e=sb: e.step(a)[0], sb.action_space))
    sa = vector.make_single_agent_env(scenario, agent="F1", **kw)
    sa.reset(seed=5)
    out.append(("single", lambda a, e=sa: e.step(a[0])[0][None], sa.action_space))
    return out


@pytest.mark.parametrize("scenario,over,high", MODES)
def test_every_face_acts_normalised_and_steps_the_physical_command(scenario, over, high):
    """Each face's space is Box(-1, 1) float32 under normalize; stepping it with ``a`` gives the
    trajectory of the physical face stepped with ``high * a``, bit for bit (out of range too)."""
    rng = np.random.default_rng(1)
    norm, phys = _faces(scenario, over, True), _faces(scenario, over, False)
    for (name, step_n, space_n), (_, step_p, space_p) in zip(norm, phys):
        assert space_n.dtype == np.float32 and space_n.shape == (2,), name
        assert space_n.low.tolist() == [-1.0, -1.0] and space_n.high.tolist() == [1.0, 1.0], name
        assert space_p.high.tolist() == high, name
        n_agents = 1 if name == "single" else 5 if scenario == "rl_followers" else 6
        for t in range(4):
            a = rng.uniform(-1.3, 1.3, (n_agents, 2)).astype(np.float32)  # some out of range
            u = (np.clip(a.astype(np.float64), -1, 1) * np.asarray(high)).astype(np.float32)
            on, op = step_n(a), step_p(u)
            assert np.array_equal(on, op), (name, t)


def test_non_finite_normalised_action_is_refused():
    env = rfe.parallel_env("rl_followers", max_cycles=5)
    env.reset(seed=0)
    acts = {a: np.zeros(2, np.float32) for a in env.agents}
    acts["F2"] = np.array([np.nan, 0.0], np.float32)
    with pytest.raises(ValueError, match="'F2'.*finite"):
        env.step(acts)
    ve = vector.make("rl_followers", 1, max_cycles=5)
    ve.reset(seed=0)
    bad = np.zeros((1, 5, 2))
    bad[0, 3, 1] = np.inf
    with pytest.raises(ValueError, match="F4.*finite"):
        ve.step(bad)


def test_normalize_config_error_names_the_field():
    with pytest.raises(rfe.ConfigError, match=r"action\.normalize: true or false, got 'yes'"):
        rfe.load_scenario("rl_followers", **{"action.normalize": "yes"})
    with pytest.raises(rfe.ConfigError, match=r"action\.normalize"):
        rfe.load_scenario("rl_followers", normalize_actions=1)
    assert rfe.load_scenario("paper_scenario1").action.normalize is False  # default: physical actions
    assert rfe.load_scenario("rl_followers").action.normalize is True  # the learning scenarios
    for s in ("rl_train_turns", "rl_train_obstacles"):
        assert rfe.load_scenario(s).action.normalize is True


def _trajectory(controller, variant, scenario, flag, **over):
    """Poses of every robot at every step of the ParallelEnv loop, and the done step."""
    env = rfe.parallel_env(scenario, normalize_actions=flag, **over)
    obs, _ = env.reset(seed=7)
    pol = controllers.make(controller, env, variant=variant)
    pol.reset(7)
    poses, acts = [], []
    while env.agents:
        a = pol.act(obs)
        acts.append(np.stack([a[k] for k in env.agents]))
        obs, _, _, _, _ = env.step(a)
        poses.append(env.unwrapped.core.q[0].copy())
    return np.array(poses), np.array(acts), env.unwrapped.core.action_map


@pytest.mark.parametrize("controller,variant,scenario,over", [
    ("nn_rise", "stabilised_high_gain", "rl_followers", {"max_cycles": 400}),
    ("computed_torque", "stabilised", "paper_scenario1", {"max_cycles": 600}),
])
def test_analytic_policy_same_trajectory_with_and_without_normalize(controller, variant, scenario, over):
    """The policies compute float32 physical commands ``u`` and hand a normalised env ``u / high``
    (float64); the env's map ``float32(high * a)`` gives back ``u`` exactly: the same trajectory,
    bit for bit."""
    qn, an, mn = _trajectory(controller, variant, scenario, True, **over)
    qp, ap, mp = _trajectory(controller, variant, scenario, False, **over)
    assert mn.normalized and not mp.normalized
    assert np.all(np.abs(an) <= 1.0) and np.abs(ap).max() > 1.0
    assert np.array_equal(mn.to_physical(an), ap)
    assert np.array_equal(qn, qp)


def test_batched_evaluation_agrees_with_and_without_normalize():
    kw = dict(seeds="100-101", max_cycles=300, keep_histories=False)
    rn = rfe.evaluate("nn_rise", "rl_followers", variant="stabilised_high_gain", **kw)
    rp = rfe.evaluate("nn_rise", "rl_followers", variant="stabilised_high_gain", normalize_actions=False, **kw)
    assert rn.batched and rp.batched
    assert rn.completed == rp.completed if hasattr(rn, "completed") else True
    a, b = rn.to_json(), rp.to_json()
    import json

    ja, jb = json.loads(a), json.loads(b)
    for k in ("per_follower",):
        for fa, fb in zip(ja[k], jb[k]) if isinstance(ja[k], list) else zip(ja[k].values(), jb[k].values()):
            for key, va in fa.items():
                if isinstance(va, float):
                    assert va == fb[key], (key, va, fb[key])  # bit for bit


def test_single_agent_check_env_has_no_normalisation_warning():
    from gymnasium.utils.env_checker import check_env

    env = vector.make_single_agent_env("rl_followers", agent="F1", max_cycles=30)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    msgs = [str(w.message) for w in caught]
    assert not [m for m in msgs if "normaliz" in m.lower() or "symmetric" in m.lower()], msgs
    # the physical one gets it (what the option fixes)
    raw = vector.make_single_agent_env("rl_followers", agent="F1", max_cycles=30, normalize_actions=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(raw, skip_render_check=True)
    assert any("normaliz" in str(w.message).lower() or "symmetric" in str(w.message).lower() for w in caught)


def test_parallel_api_test_on_normalised_env():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(rfe.parallel_env("rl_followers", max_cycles=40), num_cycles=40)


def test_network_convention_read_from_meta():
    from rise_formation_env.learning.model_folders import network_acts_normalized, read_meta

    kinds = {}
    for d in sorted(os.listdir(MODELS)):
        if os.path.isfile(os.path.join(MODELS, d, "meta.json")):
            m = read_meta(os.path.join(MODELS, d))
            kinds[m.kind] = network_acts_normalized(m)
    # SB3/BC/residual: action_scale (the network acts in [-1, 1]); RLlib: normalize_actions;
    # BenchMARL: trained on the normalised action space (extra.action_normalized, affine loc 0, scale 1)
    assert kinds.get("sb3") is True and kinds.get("bc") is True and kinds.get("rllib") is True
    assert kinds.get("benchmarl") is True


@pytest.mark.parametrize("model", ["ppo_scratch", "mappo", "rllib_ppo", "bc", "residual"])
def test_model_folder_is_mapped_once(model):
    """The same folder on the normalised and the physical rl_followers: the normalised env's
    actions are the physical ones / high (to float32 rounding), never scaled twice."""
    pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    from rise_formation_env.learning.model_folders import load_policy

    folder = os.path.join(MODELS, model)
    if not os.path.isfile(os.path.join(folder, "meta.json")):
        pytest.skip(f"{model} not shipped")
    vn = vector.make("rl_followers", 2, max_cycles=50)
    vp = vector.make("rl_followers", 2, max_cycles=50, normalize_actions=False)
    on, _ = vn.reset(seed=[100, 101])
    op, _ = vp.reset(seed=[100, 101])
    assert np.array_equal(on, op)
    pn, pp = load_policy(folder)(vn), load_policy(folder)(vp)
    pn.reset_batch(np.ones(2, bool), [100, 101], num_envs=2)
    pp.reset_batch(np.ones(2, bool), [100, 101], num_envs=2)
    an, ap = pn.act_batch(on), pp.act_batch(op)
    assert np.all(np.abs(an) <= 1.0) and np.abs(ap).max() > 1.0
    # float32(high * a) (RLlib: u / high of its own low + (a + 1)(high - low)/2), the command the
    # folder computes on the physical env: exact
    assert np.array_equal(vn.action_map.to_physical(an), ap)
