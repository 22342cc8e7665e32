"""The model folder of learned policies: meta.json round trip, interface checks, clear file errors,
and a trained folder loaded back acting exactly like the in-memory model."""

import importlib.util
import json
import os
import sys

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.envs import vector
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
    """The folder train_sb3 writes holds no pickle; its rebuilt network gives SB3's own deterministic
    actions (PPO.load(...).predict on the VecNormalize-normalised observations) bit for bit."""
    pytest.importorskip("stable_baselines3")
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from baselines import train_sb3

    train_sb3.main(["--timesteps", "400", "--num-envs", "2", "--eval-seeds", "0", "--eval-max-cycles", "20",
                    "--out", str(tmp_path)])
    meta = learned.read_meta(tmp_path)
    assert meta.kind == "sb3" and meta.agent_steps >= 400 and "train_sb3.py" in meta.command
    assert meta.network.sizes == (24, 64, 64, 2) and meta.network.squash == "clip" and meta.shared_policy
    assert learned.pickled_files(str(tmp_path), meta) == []
    assert not (tmp_path / "model.zip").exists() and not (tmp_path / "normalizer.npz").exists()
    factory = learned.load_policy(tmp_path)
    env = rfe.parallel_env("rl_followers", max_cycles=5)
    pol = factory(env)
    import stable_baselines3 as sb3
    from stable_baselines3.common.vec_env import VecNormalize

    from rise_formation_env.envs.vector import make_sb3_vec_env

    model = sb3.PPO.load(tmp_path / "work" / "model", device="cpu")  # SB3's own zip, kept for training only
    vn = VecNormalize.load(tmp_path / "work" / "vecnormalize.pkl", make_sb3_vec_env("rl_followers", num_envs=1))
    # a batch of observations: 3 formations x 5 followers along a rollout of the reference, and wild ones
    venv = vector.make("rl_followers", num_envs=3)
    from rise_formation_env import controllers

    ref = controllers.make("nn_rise", venv, variant="stabilised_high_gain")
    obs, _ = venv.reset(seed=[7, 8, 9])
    ref.reset_batch(np.ones(3, bool), [7, 8, 9], num_envs=3)
    batch = [obs]
    for _ in range(40):
        obs, *_ = venv.step(ref.act_batch(obs))
        batch.append(obs)
    flat = np.concatenate([b.reshape(-1, 24) for b in batch])
    flat = np.concatenate([flat, np.random.default_rng(0).normal(scale=20.0, size=(200, 24))])
    want, _ = model.predict(vn.normalize_obs(flat).astype(np.float32), deterministic=True)
    # train_sb3's network acts in the env's [-1, 1] (action.normalize of rl_followers): on that env the
    # loader only clips it; on the physical env it is the bound times it (meta extra.action_scale)
    assert meta.extra["action_scale"] == [10.0, 5.0] and meta.extra["action_normalized"] is True
    got = pol.act_batch(flat[None])[0]
    np.testing.assert_array_equal(got, np.clip(want, -1.0, 1.0))              # bit for bit, not scaled
    phys = factory(rfe.parallel_env("rl_followers", max_cycles=5, normalize_actions=False))
    np.testing.assert_array_equal(phys.act_batch(flat[None])[0],
                                  (np.asarray(meta.extra["action_scale"]) * np.clip(want, -1.0, 1.0)).astype(np.float32))
    obs1, _ = env.reset(seed=3)
    by_dict = pol.act(obs1)
    np.testing.assert_array_equal(np.stack([by_dict[a] for a in env.possible_agents]),
                                  pol.act_batch(np.stack([obs1[a] for a in env.possible_agents])[None])[0])
    with pytest.raises(ModelMismatchError, match="action mode"):
        factory(rfe.parallel_env("paper_scenario1"))
    (tmp_path / "weights.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ModelFileError, match="weights.safetensors: cannot be read"):
        learned.load_policy(tmp_path)(env)
    (tmp_path / "weights.safetensors").unlink()
    with pytest.raises(ModelFileError, match="weights.safetensors: missing"):
        learned.load_policy(tmp_path)(env)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_exported_sb3_network_equals_sb3_predict_bit_for_bit(tmp_path, algo):
    """from_sb3 + build_mlp reproduce model.predict(deterministic=True) exactly: PPO (mean, clipped to the
    box) and SAC (tanh-squashed mean, unscaled to the box), for [-1, 1] and a physical box."""
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym

    from rise_formation_env.learning.networks import build_mlp, from_sb3, load_weights, mlp_predict

    rng = np.random.default_rng(1)
    for low, high in (([-1.0, -1.0], [1.0, 1.0]), ([-10.0, -5.0], [10.0, 5.0])):
        class Dummy(gym.Env):
            observation_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float32)
            action_space = gym.spaces.Box(np.array(low, np.float32), np.array(high, np.float32))

            def reset(self, seed=None, options=None):
                return np.zeros(7, np.float32), {}

            def step(self, a):
                return np.zeros(7, np.float32), 0.0, False, False, {}

        kw = {"policy_kwargs": {"net_arch": [32, 16]}} if algo == "ppo" else {"policy_kwargs": {"net_arch": [16, 16]}}
        model = getattr(sb3, algo.upper())("MlpPolicy", Dummy(), seed=3, device="cpu", **kw)
        with __import__("torch").no_grad():  # move the weights off their initialisation so that clipping bites
            for p in model.policy.parameters():
                p.add_(__import__("torch").randn_like(p) * 0.5)
        spec, tensors = from_sb3(model)
        learned.write_network(tmp_path, spec, tensors)
        net = build_mlp(spec, load_weights(tmp_path / spec.weights, spec))
        x = rng.normal(scale=3.0, size=(257, 7)).astype(np.float32)
        want, _ = model.predict(x, deterministic=True)
        np.testing.assert_array_equal(mlp_predict(spec, net)(x), want)
        if algo == "ppo" and high[0] == 1.0:
            assert np.any(np.abs(want) == 1.0)                                  # the clip was exercised


def _evil_pickle(target) -> bytes:
    """A pickle that, when loaded, writes ``target`` (what a stranger's model file could do)."""
    import pickle

    class Payload:
        def __reduce__(self):
            return (exec, (f"open({str(target)!r}, 'w').write('ran')",))

    return pickle.dumps(Payload())


def _evil_folder(folder, kind, target):
    """A model folder of the older format whose weights file runs code when unpickled."""
    import base64
    import zipfile

    env = rfe.parallel_env("rl_followers")
    extra = {"action_scale": [10.0, 5.0]}
    if kind == "rllib":
        extra["module"] = "checkpoint/learner_group/learner/rl_module/follower"
    learned.write_meta(folder, _meta(env, kind=kind, name="evil", extra=extra))
    if kind == "sb3":  # SB3's zip: its "data" JSON holds base64 cloudpickles, deserialised by PPO.load
        blob = base64.b64encode(_evil_pickle(target)).decode()
        data = {"policy_class": {":type:": "<class 'type'>", ":serialized:": blob}}
        with zipfile.ZipFile(folder / "model.zip", "w") as z:
            z.writestr("data", json.dumps(data))
            z.writestr("pytorch_variables.pth", b"")
            z.writestr("policy.pth", b"")
    elif kind == "benchmarl":
        (folder / "policy.pt").write_bytes(_evil_pickle(target))
    else:
        mod = folder / "checkpoint" / "learner_group" / "learner" / "rl_module" / "follower"
        mod.mkdir(parents=True)
        (mod / "class_and_ctor_args.pkl").write_bytes(_evil_pickle(target))
        (mod / "module_state.pkl").write_bytes(_evil_pickle(target))
        (mod / "metadata.json").write_text("{}")


@pytest.mark.parametrize("kind, file", [("sb3", "model.zip"), ("benchmarl", "policy.pt"),
                                        ("rllib", "class_and_ctor_args.pkl")])
def test_a_pickle_bearing_folder_is_refused_and_nothing_of_it_runs(tmp_path, kind, file):
    target = tmp_path / "pwned.txt"
    folder = tmp_path / "m"
    _evil_folder(folder, kind, target)
    with pytest.raises(learned.UntrustedModelError, match=rf"{file}: loading this model folder would unpickle"
                                                          r".*--trust-model.*trust_model=True"):
        learned.load_policy(folder)
    from rise_formation_env.cli import main

    assert main(["evaluate", "--policy", str(folder), "--scenario", "rl_followers", "--seeds", "0",
                 "--max-cycles", "3", "--quiet"]) == 2
    from baselines import evaluate_sb3

    with pytest.raises(SystemExit, match="--trust-model"):
        evaluate_sb3.main([str(folder), "--max-cycles", "3"])
    assert not target.exists()                                                  # nothing ran
    if kind == "sb3" and importlib.util.find_spec("stable_baselines3") is not None:
        # the payload is live: with the opt-in SB3 unpickles it (then fails on the empty weights)
        with pytest.raises(ModelFileError):
            learned.load_policy(folder, trust_model=True)(rfe.parallel_env("rl_followers", max_cycles=3))
        assert target.read_text() == "ran"


def test_network_spec_and_weights_are_validated(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    from rise_formation_env.learning.networks import NetworkSpec

    env = rfe.parallel_env("rl_followers")
    spec = NetworkSpec((24, 8, 2), "tanh", "clip")
    tensors = {"layers.0.weight": np.ones((8, 24)), "layers.0.bias": np.zeros(8),
               "layers.1.weight": np.ones((2, 8)), "layers.1.bias": np.zeros(2)}
    learned.write_network(tmp_path, spec, tensors)
    learned.write_meta(tmp_path, _meta(env, network=spec, extra={"action_scale": [10.0, 5.0]}))
    assert learned.read_meta(tmp_path).network == spec                      # JSON round trip
    pol = learned.load_policy(tmp_path)(env)
    obs, _ = env.reset(seed=0)
    assert set(pol.act(obs)) == set(env.possible_agents)
    data = json.loads((tmp_path / "meta.json").read_text())
    for key, value, msg in (("sizes", [24], "network.sizes"), ("activation", "gelu", "network.activation"),
                            ("squash", "sigmoid", "network.squash"), ("weights", "../x.safetensors", "network.weights"),
                            ("bogus", 1, "unknown keys")):
        bad = json.loads(json.dumps(data))
        bad["network"][key] = value
        (tmp_path / "meta.json").write_text(json.dumps(bad))
        with pytest.raises(ModelFileError, match=msg):
            learned.read_meta(tmp_path)
    from safetensors.numpy import save_file

    save_file({**{k: np.asarray(v, np.float32) for k, v in tensors.items()},
               "layers.1.weight": np.ones((3, 8), np.float32)}, str(tmp_path / "weights.safetensors"))
    (tmp_path / "meta.json").write_text(json.dumps(data))
    with pytest.raises(ModelFileError, match=r"layers.1.weight.*\(3, 8\).*\(2, 8\)"):
        learned.load_policy(tmp_path)(env)


# ---------------------------------------------------------------------------
# one follower policy for any formation size
# ---------------------------------------------------------------------------

#: ``column_8`` in velocity mode: its seven followers command (v_c, omega_c) like rl_followers'.
COLUMN_8_VELOCITY = {"action.mode": "velocity", "action.v_max": 10.0, "action.omega_max": 5.0,
                     "sim.physics_steps_per_action": 20, "controlled": [f"F{k}" for k in range(1, 8)]}


def _shared_folder(folder, **meta_kw):
    from rise_formation_env.learning.networks import NetworkSpec

    env = rfe.parallel_env("rl_followers")
    spec = NetworkSpec((24, 8, 2), "tanh", "clip", input_layout=tuple(learned.network_input_layout("raw", env)))
    rng = np.random.default_rng(0)
    tensors = {"layers.0.weight": rng.normal(size=(8, 24)) * 0.1, "layers.0.bias": np.zeros(8),
               "layers.1.weight": rng.normal(size=(2, 8)), "layers.1.bias": np.zeros(2)}
    learned.write_network(folder, spec, tensors)
    kw = dict(network=spec, shared_policy=True, extra={"action_scale": [10.0, 5.0]})
    kw.update(meta_kw)
    learned.write_meta(folder, _meta(env, **kw))
    return env


def test_a_shared_policy_loads_on_a_larger_formation(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    small = _shared_folder(tmp_path)
    meta = learned.read_meta(tmp_path)
    assert meta.agents == ("F1", "F2", "F3", "F4", "F5") and all(len(e) == 3 for e in meta.raw_layout)  # units
    big = rfe.parallel_env("column_8", **COLUMN_8_VELOCITY)
    pol = learned.load_policy(tmp_path)(big)
    obs, _ = big.reset(seed=0)
    act = pol.act(obs)
    assert set(act) == {f"F{k}" for k in range(1, 8)}
    # one network on each follower's own observation: F6's action depends on F6's observation only,
    # and equals what the five-follower policy computes for that observation
    pol5 = learned.load_policy(tmp_path)(small)
    # (the same command: rl_followers acts in [-1, 1], this column_8 in physical units)
    a5 = pol5.act_batch(obs["F6"][None, None].repeat(5, axis=1))[0, 0]
    np.testing.assert_array_equal(act["F6"], small.action_map.to_physical(a5).astype(np.float32))
    batched = vector.make("column_8", num_envs=2, **COLUMN_8_VELOCITY)
    o, _ = batched.reset(seed=[0, 1])
    assert learned.load_policy(tmp_path)(batched).act_batch(o).shape == (2, 7, 2)
    res = rfe.evaluate(learned.load_policy(tmp_path), "column_8", seeds=[0], max_cycles=5, **COLUMN_8_VELOCITY)
    assert set(res.per_follower) == {f"F{k}" for k in range(1, 8)}
    # a wedge with another spacing and bearing: same per-agent layout, loads too
    learned.load_policy(tmp_path)(rfe.parallel_env("rl_followers", **{"formation.separation": 2.5}))


def test_an_incompatible_layout_is_refused_naming_the_field(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    env = _shared_folder(tmp_path)
    big = rfe.parallel_env("column_8", **COLUMN_8_VELOCITY)
    data = json.loads((tmp_path / "meta.json").read_text())
    cases = [
        (lambda d: d["raw_layout"][1].__setitem__(2, "deg"),
         r"observation field 'bearing': model unit 'deg', env unit 'rad'"),
        (lambda d: d["raw_layout"][10].__setitem__(1, 3), r"observation field 'leader_tau': model 3 values, env 2"),
        (lambda d: d["raw_layout"].__setitem__(4, ["speed", 1, "m/s"]),
         r"observation field 4: model 'speed' \(1 value, m/s\), env 'v' \(1 value, m/s\) "
         r"\(the env has no such field\)"),
        (lambda d: d["raw_layout"].append(["near_obstacles_position", 2, "m"]),
         r"observation field 18: the model has 'near_obstacles_position'"),
        (lambda d: d.__setitem__("action_mode", "torque"), r"action mode: model 'torque', env 'velocity'"),
        (lambda d: d["extra"].__setitem__("action_scale", [5.0, 5.0]),
         r"action bounds: model \[5.0, 5.0\], env \[10.0, 5.0\]"),
        (lambda d: d.__setitem__("shared_policy", False), r"agents: model \['F1'.*does not declare shared_policy"),
    ]
    for edit, msg in cases:
        d = json.loads(json.dumps(data))
        edit(d)
        (tmp_path / "meta.json").write_text(json.dumps(d))
        with pytest.raises(ModelMismatchError, match=msg):
            learned.load_policy(tmp_path)(big)
    # the torque-mode column (its own action interface) is refused as such
    (tmp_path / "meta.json").write_text(json.dumps(data))
    with pytest.raises(ModelMismatchError, match="action mode: model 'velocity', env 'torque'"):
        learned.load_policy(tmp_path)(rfe.parallel_env("column_8"))
    # the network input recorded in meta.json is checked too (a feature pipeline that changed)
    d = json.loads(json.dumps(data))
    d["network"]["input_layout"][0] = ["separation_scaled", 1]
    (tmp_path / "meta.json").write_text(json.dumps(d))
    with pytest.raises(ModelMismatchError, match="input field 0: model 'separation_scaled'"):
        learned.load_policy(tmp_path)(env)


def test_shipped_models_open_without_unpickling():
    """Every shipped folder is weights-only (nothing in it would be unpickled) and declares a shared policy."""
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "baselines", "models")
    folders = sorted(d for d in os.listdir(root) if os.path.isfile(os.path.join(root, d, "meta.json")))
    assert folders
    for d in folders:
        f = os.path.join(root, d)
        meta = learned.read_meta(f)
        assert meta.network is not None and meta.shared_policy, d
        assert learned.pickled_files(f, meta) == [], d
        assert not [n for n in os.listdir(f) if n.endswith((".zip", ".pt", ".pkl", ".pth", ".npz"))], d
        assert not os.path.exists(os.path.join(f, "checkpoint")), d
