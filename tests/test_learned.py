"""The model folder of learned policies: meta.json round trip, interface checks, clear file errors,
and a trained folder loaded back acting exactly like the in-memory model."""

import json
import os
import sys

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.learning import model_folders as learned
from rise_formation_env.learning.model_folders import ModelFileError, ModelMismatchError


def _meta(env, **kw):
    base = dict(name="m", kind="sb3", algorithm="ppo", scenario="rl_followers", observation="raw",
                observation_dim=env.observation_space(env.possible_agents[0]).shape[0], agent_steps=10,
                train_wall_time_s=1.5)
    base.update(kw)
    return learned.meta_for(env, **base)


def test_meta_round_trip_and_schema_errors(tmp_path):
    env = rfe.parallel_env("rl_followers")
    meta = _meta(env)
    learned.write_meta(tmp_path, meta)
    assert learned.read_meta(tmp_path) == meta
    assert meta.action_mode == "velocity" and meta.agents == ("F1", "F2", "F3", "F4", "F5")
    data = json.loads((tmp_path / "meta.json").read_text())
    data["bogus"] = 1
    (tmp_path / "meta.json").write_text(json.dumps(data))
    with pytest.raises(ModelFileError, match="unknown keys \\['bogus'\\]"):
        learned.read_meta(tmp_path)
    (tmp_path / "meta.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="corrupt"):
        learned.read_meta(tmp_path)
    with pytest.raises(ModelFileError, match="does not exist"):
        learned.read_meta(tmp_path / "nowhere")
    (tmp_path / "meta.json").unlink()
    with pytest.raises(ModelFileError, match="meta.json: missing"):
        learned.read_meta(tmp_path)


def test_check_compatible_names_each_mismatch():
    train = rfe.parallel_env("rl_followers")
    meta = _meta(train)
    learned.check_compatible(meta, train)                  # same interface: accepted
    with pytest.raises(ModelMismatchError, match="action mode: model 'velocity', env 'torque'"):
        learned.check_compatible(meta, rfe.parallel_env("paper_scenario1"))
    other = _meta(train, agents=("F1", "F2"))
    with pytest.raises(ModelMismatchError, match="agents"):
        learned.check_compatible(other, train)
    moved = _meta(train, raw_layout=tuple(reversed(meta.raw_layout)))
    with pytest.raises(ModelMismatchError, match="observation layout"):
        learned.check_compatible(moved, train)


def test_normalizer_matches_vecnormalize_formula(tmp_path):
    rng = np.random.default_rng(0)
    norm = learned.ObservationNormalizer(rng.normal(size=4), rng.uniform(0.5, 2, size=4), clip=3.0)
    x = rng.normal(scale=5, size=(7, 4))
    want = np.clip((x - norm.mean) / np.sqrt(norm.var + norm.epsilon), -3.0, 3.0)
    np.testing.assert_array_equal(norm(x), want)
    norm.save(tmp_path / "normalizer.npz")
    np.testing.assert_array_equal(learned.ObservationNormalizer.load(tmp_path / "normalizer.npz")(x), want)
    (tmp_path / "normalizer.npz").write_bytes(b"garbage")
    with pytest.raises(ModelFileError, match="normaliser"):
        learned.ObservationNormalizer.load(tmp_path / "normalizer.npz")


def test_trained_folder_loads_and_acts_like_the_model(tmp_path):
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from baselines import train_sb3

    train_sb3.main(["--timesteps", "400", "--num-envs", "2", "--eval-seeds", "0", "--eval-max-cycles", "20",
                    "--out", str(tmp_path)])
    meta = learned.read_meta(tmp_path)
    assert meta.kind == "sb3" and meta.agent_steps >= 400 and "train_sb3.py" in meta.command
    factory = learned.load_policy(tmp_path)
    env = rfe.parallel_env("rl_followers", max_cycles=5)
    obs, _ = env.reset(seed=3)
    pol = factory(env)
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    from rise_formation_env.envs.vector import make_sb3_vec_env

    model = sb3.PPO.load(tmp_path / "model", device="cpu")
    vn = VecNormalize.load(tmp_path / "work" / "vecnormalize.pkl", make_sb3_vec_env("rl_followers", num_envs=1))
    flat = np.stack([obs[a] for a in env.possible_agents])
    want, _ = model.predict(vn.normalize_obs(flat), deterministic=True)
    # train_sb3 lets the network act in [-1, 1]; the action is the bound times it (meta extra.action_scale)
    assert meta.extra["action_scale"] == [10.0, 5.0]
    want = np.asarray(meta.extra["action_scale"]) * np.clip(want, -1.0, 1.0)
    got = pol.act(obs)
    for k, a in enumerate(env.possible_agents):
        np.testing.assert_allclose(got[a], want[k], rtol=0, atol=1e-6)
    with pytest.raises(ModelMismatchError, match="action mode"):
        factory(rfe.parallel_env("paper_scenario1"))
    (tmp_path / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(ModelFileError, match="cannot be loaded"):
        learned.load_policy(tmp_path)(env)
