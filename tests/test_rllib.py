"""RLlib on the formation: the registered ParallelPettingZooEnv, one PPO iteration with an env
runner as a Ray worker, and the checkpoint evaluated with rise_formation_env.evaluate.

Needs the ``ray`` extra (and torch); skipped without it. One local Ray instance
(``ray.init(num_cpus=2)``) for the module.
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the 'ray' extra is not installed (pip install \"rise-formation-env[ray]\")")
pytest.importorskip("ray.rllib", reason="the 'ray' extra (ray[rllib]) is not installed")
pytest.importorskip("torch", reason="RLlib's PPO needs torch (pip install torch==2.13.0)")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import train_rllib  # noqa: E402

import rise_formation_env as rfe  # noqa: E402
from rise_formation_env.learning import model_folders as learned  # noqa: E402


@pytest.fixture(scope="module")
def ray_local():
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


def test_registered_env_is_the_parallel_env_of_the_followers():
    from ray.rllib.env.multi_agent_env import MultiAgentEnv
    from ray.tune.registry import ENV_CREATOR, _global_registry

    name = train_rllib.register()
    creator = _global_registry.get(ENV_CREATOR, name)
    env = creator({"overrides": {"max_cycles": 5}})
    assert isinstance(env, MultiAgentEnv)
    ref = rfe.parallel_env("rl_followers", max_cycles=5)
    assert sorted(env.possible_agents) == ref.possible_agents == ["F1", "F2", "F3", "F4", "F5"]
    obs, _ = env.reset(seed=3)
    ref_obs, _ = ref.reset(seed=3)
    for a in ref.possible_agents:  # the wrapper adds nothing: same observation bit for bit
        np.testing.assert_array_equal(obs[a], ref_obs[a])
    acts = {a: env.action_space[a].sample() * 0 for a in env.agents}
    obs, rew, term, trunc, _ = env.step(acts)
    ref_obs, ref_rew, *_ = ref.step(acts)
    assert rew == ref_rew and "__all__" in term and "__all__" in trunc
    with pytest.raises(ValueError, match="unknown key"):
        train_rllib.make_env({"scenaro": "rl_followers"})
    env.close()
    ref.close()


def _run(tmp_path, *extra):
    args = train_rllib.build_parser().parse_args([
        "--iterations", "1", "--train-batch", "200", "--minibatch", "100", "--epochs", "1",
        "--max-cycles", "40", "--eval-seeds", "1000-1001", "--eval-max-cycles", "30", "--out", str(tmp_path / "m"),
        "--quiet", *extra])
    return train_rllib.train(args, command="pytest")


def _module_of(tmp_path):
    from ray.rllib.core.rl_module.rl_module import RLModule

    return RLModule.from_checkpoint(str(tmp_path / "m" / "work" / "checkpoint" / "learner_group" / "learner"
                                        / "rl_module" / train_rllib.POLICY_ID))


def test_one_ppo_iteration_then_evaluate_the_checkpoint(ray_local, tmp_path):
    """Raw observations, no normaliser, RLlib's own log-std start, one env runner as a Ray worker."""
    out = _run(tmp_path, "--env-runners", "1", "--envs-per-runner", "1", "--observation", "raw",
               "--no-normalize-obs", "--alive-bonus", "0")
    assert len(out["history"]) == 1 and out["history"][0]["agent_steps"] >= 200 * 5
    meta = learned.read_meta(tmp_path / "m")
    assert meta.kind == "rllib" and meta.algorithm == "ppo" and meta.agents == ("F1", "F2", "F3", "F4", "F5")
    assert meta.action_mode == "velocity" and meta.observation_dim == 24 and meta.network.normalizer is None
    assert meta.extra["train_cpu_time_s"] > 0 and meta.train_seed == 0
    # weights only in the folder; RLlib's checkpoint (pickles) in the work directory
    assert meta.network is not None and meta.shared_policy and not (tmp_path / "m" / "checkpoint").exists()
    assert learned.pickled_files(str(tmp_path / "m"), meta) == []
    res = out["result"]
    assert res.seeds == [1000, 1001] and set(res.per_follower) == {"F1", "F2", "F3", "F4", "F5"}
    assert json.loads((tmp_path / "m" / "eval.json").read_text())["seeds"] == [1000, 1001]
    # the policy of the folder: deterministic, inside the action bounds, batched == single
    env = rfe.parallel_env("rl_followers", max_cycles=30)
    pol = learned.load_policy(tmp_path / "m")(env)
    obs, _ = env.reset(seed=1000)
    a1 = pol.act(obs)
    a2 = pol.act(obs)
    batch = pol.act_batch(np.stack([obs[a] for a in env.possible_agents])[None])
    for k, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(a1[a], a2[a])
        np.testing.assert_allclose(batch[0, k], a1[a], rtol=1e-6, atol=1e-6)
        sp = env.action_space(a)
        assert np.all(a1[a] >= sp.low) and np.all(a1[a] <= sp.high)
    # the rebuilt network acts exactly as RLlib's own RLModule from the checkpoint
    module = _module_of(tmp_path)
    sp = env.action_space("F1")
    theirs = learned._rllib_predict(learned._rllib_module_mean(module), sp.low.astype(np.float64),
                                    sp.high.astype(np.float64), True, False)
    x = np.random.default_rng(0).normal(scale=3.0, size=(64, 24))
    # on rl_followers (normalised actions) the folder hands out float32(u) / high, the env's exact
    # preimage of the float32 physical command u; RLlib squashes into [-1, 1] itself: equal to float32 rounding
    np.testing.assert_allclose(pol._predict(x), theirs(x.astype(np.float32)).astype(np.float32), rtol=1e-6, atol=1e-7)
    # the same evaluate call as for the reference controllers reproduces eval.json
    again = rfe.evaluate(learned.load_policy(tmp_path / "m"), "rl_followers", "1000-1001", max_cycles=30,
                         keep_histories=False)
    assert again.per_follower == res.per_follower
    env.close()


def test_features_normaliser_and_log_std_reach_the_model_folder(ray_local, tmp_path):
    """The defaults (features, shared observation normaliser, log-std -1, alive bonus, envs in the driver):
    the folder's network with meta.json's normaliser is RLlib's module on RLlib's normalised input."""
    from rise_formation_env.learning.features import FEATURE_DIM, FeatureTransform

    out = _run(tmp_path, "--log-std-init", "-1.5")
    meta = learned.read_meta(tmp_path / "m")
    assert meta.observation == "features" and meta.observation_dim == FEATURE_DIM
    assert [f for f, _ in meta.network.input_layout][:2] == ["formation_error", "separation_error"]
    norm = meta.network.normalizer
    assert norm is not None and norm["clip"] == 10.0
    # the statistics are those of every follower's features pooled: the desired slot's sin Psi_d
    # differs between the followers, so its pooled variance is > 0 (a per-agent filter would make it 0)
    columns = [f for f, n in meta.network.input_layout for _ in range(n)]
    sin_psi_d = columns.index("desired") + 1
    assert norm["var"][sin_psi_d] > 0.1
    assert meta.extra["obs_normalizer_count"] >= 200 * 5
    assert meta.extra["alive_bonus"] == 1.0 and meta.extra["reward_scale"] == 0.1
    assert meta.extra["log_std_init"] == -1.5
    module = _module_of(tmp_path)
    env = rfe.parallel_env("rl_followers", max_cycles=30)
    raw = np.random.default_rng(1).normal(scale=2.0, size=(32, 24))
    feats = FeatureTransform.for_env(env)(raw)
    z = np.clip((feats - np.asarray(norm["mean"])) / np.sqrt(np.asarray(norm["var"]) + norm["epsilon"]), -10, 10)
    sp = env.action_space("F1")
    theirs = learned._rllib_predict(learned._rllib_module_mean(module), sp.low.astype(np.float64),
                                    sp.high.astype(np.float64), True, False)
    pol = learned.load_policy(tmp_path / "m")(env)
    np.testing.assert_allclose(pol._predict(raw), theirs(z.astype(np.float32)).astype(np.float32), rtol=1e-5,
                               atol=1e-6)
    # one iteration of SGD moves the log-std head little from its start (state-independent at -1.5)
    import torch

    with torch.no_grad():
        logits = module.forward_inference({"obs": torch.from_numpy(z.astype(np.float32))})["action_dist_inputs"]
    assert np.allclose(logits[:, 2:].numpy(), -1.5, atol=0.05)
    # the training reward: the env creator's wrapper gives scale * (the env's reward + bonus)
    plain = train_rllib.make_env({"overrides": {"max_cycles": 5}})
    bonus = train_rllib.make_env({"overrides": {"max_cycles": 5}, "alive_bonus": 1.0, "reward_scale": 0.5,
                                  "observation": "features"})
    plain.reset(seed=3)
    o, _ = bonus.reset(seed=3)
    assert o["F1"].shape == (FEATURE_DIM,)
    acts = {a: np.zeros(2, np.float32) for a in plain.possible_agents}
    r0, r1 = plain.step(acts)[1], bonus.step(acts)[1]
    assert all(r1[a] == pytest.approx(0.5 * (r0[a] + 1.0)) for a in r0)
    with pytest.raises(ValueError, match="reward_scale"):
        train_rllib.make_env({"reward_scale": 0.0})
    env.close()


def test_shared_normaliser_merges_env_runners_without_double_counting():
    """Two env runners' statistics merged by the driver equal the pooled moments of all their rows;
    after the broadcast a second merge adds only what is new."""
    cls = train_rllib._shared_normalizer_class()
    rng = np.random.default_rng(0)
    xa, xb, xc = rng.normal(1.0, 2.0, (50, 3)), rng.normal(-1.0, 0.5, (30, 3)), rng.normal(0.0, 1.0, (20, 3))
    driver, a, b = cls(), cls(), cls()
    a.update(xa)
    b.update(xb)
    state = driver.merge_states([a.get_state(), b.get_state()])
    for r in (a, b):
        r.set_state(state)  # the broadcast: totals replaced, deltas cleared
    st = driver.statistics()
    both = np.concatenate([xa, xb])
    assert st["count"] == 80
    np.testing.assert_allclose(st["mean"], both.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(st["var"], both.var(axis=0), rtol=1e-12)
    b.update(xc)
    driver.merge_states([a.get_state(), b.get_state()])
    every = np.concatenate([xa, xb, xc])
    assert driver.statistics()["count"] == 100
    np.testing.assert_allclose(driver.statistics()["var"], every.var(axis=0), rtol=1e-12)
    # the formula of the model folder's normaliser (SB3's VecNormalize)
    z = driver.normalize(every)
    np.testing.assert_allclose(z, np.clip((every - every.mean(0)) / np.sqrt(every.var(0) + 1e-8), -10, 10),
                               rtol=1e-10)


def test_loading_an_rllib_folder_without_its_checkpoint_names_the_file(tmp_path):
    env = rfe.parallel_env("rl_followers", max_cycles=5)
    meta = learned.meta_for(env, name="x", kind="rllib", algorithm="ppo", scenario="rl_followers",
                            observation="raw", observation_dim=24, agent_steps=0, train_wall_time_s=0.0,
                            extra={"module": "checkpoint/learner_group/learner/rl_module/follower"})
    learned.write_meta(tmp_path, meta)
    # an RLlib checkpoint is pickles: refused without the opt-in, naming the file
    with pytest.raises(learned.UntrustedModelError, match="follower/class_and_ctor_args.pkl.*--trust-model"):
        learned.load_policy(tmp_path)
    with pytest.raises(learned.ModelFileError, match="rl_module/follower: missing"):
        learned.load_policy(tmp_path, trust_model=True)(env)
    env.close()




def test_an_own_scenario_file_travels_as_its_config(tmp_path, monkeypatch):
    """The env runners may start in another folder: a YAML path goes to them as its loaded config."""
    import rise_formation_env as rfe

    (tmp_path / "my_case.yaml").write_text("base: rl_followers\nname: my_rllib_case\n", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    cfg = train_rllib.ppo_config("my_case.yaml", {"max_cycles": 10}, env_runners=0)
    scen = cfg.env_config["scenario"]
    assert isinstance(scen, dict) and scen["name"] == "my_rllib_case"
    monkeypatch.chdir(os.path.dirname(__file__))
    env = train_rllib.make_env(dict(cfg.env_config))
    assert env.par_env.config == rfe.load_scenario(str(tmp_path / "my_case.yaml"), max_cycles=10)
    assert train_rllib.ppo_config("rl_followers").env_config["scenario"] == "rl_followers"
