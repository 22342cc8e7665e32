"""BenchMARL: the formation tasks, MAPPO end to end (train -> model folder -> evaluate), IPPO and MASAC."""

from __future__ import annotations

import json
import os
import sys

import numpy as np
import pytest

pytest.importorskip("benchmarl", reason='needs the extra: pip install "rise-formation-env[benchmarl]"')
torch = pytest.importorskip("torch")

from torchrl.envs.utils import check_env_specs  # noqa: E402

import rise_formation_env as rfe  # noqa: E402
from rise_formation_env.envs.benchmarl_task import FormationTask, FormationTaskClass, make_task, task_names  # noqa: E402
from rise_formation_env.sim.config import ConfigError  # noqa: E402
from rise_formation_env.learning.model_folders import load_policy, read_meta  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _tiny_config(tmp_path, frames=200, off_policy=False):
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = frames
    cfg.evaluation, cfg.render, cfg.loggers, cfg.create_json = False, False, [], False
    cfg.checkpoint_at_end, cfg.save_folder = False, str(tmp_path)
    if off_policy:
        cfg.off_policy_collected_frames_per_batch = 100
        cfg.off_policy_n_envs_per_worker = 2
        cfg.off_policy_train_batch_size = 32
        cfg.off_policy_n_optimizer_steps = 2
        cfg.off_policy_memory_size = 1000
    else:
        cfg.on_policy_collected_frames_per_batch = 100
        cfg.on_policy_n_envs_per_worker = 2
        cfg.on_policy_minibatch_size = 50
        cfg.on_policy_n_minibatch_iters = 1
    return cfg


def test_tasks_yaml_specs_and_validation():
    assert task_names() == ["rl_followers", "rl_followers_obstacles"]
    for member in FormationTask:
        task = member.get_from_yaml()
        assert isinstance(task, FormationTaskClass) and task.supports_continuous_actions()
        assert not task.supports_discrete_actions()
    task = make_task("rl_followers_obstacles", max_steps=20)
    env = task.get_env_fun(num_envs=3, continuous_actions=True, seed=0, device="cpu")()
    assert task.group_map(env) == {"agents": ["F1", "F2", "F3", "F4", "F5"]}
    assert len(env.venv.core.obstacles.radius) == 4  # the obstacles of Scenario II
    check_env_specs(env)
    assert task.observation_spec(env)["agents", "observation"].shape == (5, 24)
    assert "state" in task.state_spec(env).keys() and task.action_spec(env)["agents", "action"].shape == (5, 2)
    assert task.max_steps(env) == 20
    with pytest.raises(ConfigError, match=r"unknown keys \['max_step'\]"):
        make_task("rl_followers", max_step=3)
    with pytest.raises(ConfigError, match="max_steps: an integer >= 1"):
        make_task("rl_followers", max_steps=0)
    with pytest.raises(ConfigError, match="unknown task 'rl_leaders'"):
        make_task("rl_leaders")
    with pytest.raises(ConfigError, match="noisy"):
        make_task("rl_followers", overrides={"effects.noisy": False})
    with pytest.raises(ConfigError, match=r"observation: one of \['raw', 'features'\], got 'pixels'"):
        make_task("rl_followers", observation="pixels")
    with pytest.raises(ConfigError, match="reward_scale: a finite number > 0"):
        make_task("rl_followers", reward_scale=0)
    with pytest.raises(ConfigError, match="normalize_observations: true or false"):
        make_task("rl_followers", normalize_observations="yes")


def test_features_task_normalises_with_running_statistics_and_drops_the_state():
    """observation: features gives (A, 27) features; the running statistics are the mean and (biased)
    variance of every observation the env returned, over formations and agents (SB3's VecNormalize formula),
    and the normalised observation is clip((x - mean) / sqrt(var + eps))."""
    from torchrl.envs import TransformedEnv

    from rise_formation_env.envs.torchrl_env import ObservationRunningNorm
    from rise_formation_env.learning.features import FEATURE_DIM, formation_features

    task = make_task("rl_followers", max_steps=10, observation="features", normalize_observations=True, state=False,
                     alive_bonus=1.0, reward_scale=0.5)
    raw_env = task.get_env_fun(num_envs=2, continuous_actions=True, seed=3, device="cpu")()
    assert task.state_spec(raw_env) is None
    assert task.observation_spec(raw_env)["agents", "observation"].shape == (5, FEATURE_DIM)
    check_env_specs(task.get_env_fun(num_envs=2, continuous_actions=True, seed=0, device="cpu")())
    env = TransformedEnv(raw_env, task.get_env_transforms(raw_env)[0])
    norm = env.transform
    assert isinstance(norm, ObservationRunningNorm)
    # the same formations unnormalised, to collect what the statistics must be
    twin = make_task("rl_followers", max_steps=10, observation="raw").get_env_fun(
        num_envs=2, continuous_actions=True, seed=3, device="cpu")()
    td = env.reset()
    tw = twin.reset()
    seen = [formation_features(tw["agents", "observation"].double().numpy()).astype(np.float32)]
    g = torch.Generator().manual_seed(0)
    for _ in range(4):
        a = torch.rand((2, 5, 2), generator=g) * 2 - 1
        td = env.step(td.set(("agents", "action"), a))["next"]
        tw = twin.step(tw.set(("agents", "action"), a))["next"]
        seen.append(formation_features(tw["agents", "observation"].double().numpy()).astype(np.float32))
    x = np.concatenate([s.reshape(-1, FEATURE_DIM) for s in seen]).astype(np.float64)
    n = len(x)
    mean = x.sum(0) / (n + 1e-4)  # SB3's RunningMeanStd starts at count 1e-4, mean 0, var 1
    np.testing.assert_allclose(norm.mean.numpy(), mean, atol=1e-6)
    var = (1e-4 * (1 + mean ** 2) + ((x - mean) ** 2).sum(0)) / (n + 1e-4)
    np.testing.assert_allclose(norm.var.numpy(), var, rtol=1e-4, atol=1e-7)
    want = np.clip((seen[-1].astype(np.float64) - norm.mean.numpy()) / np.sqrt(norm.var.numpy() + 1e-8), -10, 10)
    np.testing.assert_allclose(td["agents", "observation"].numpy(), want, rtol=1e-4, atol=1e-4)  # float32 output
    st = norm.stats()
    assert set(st) == {"mean", "var", "clip", "epsilon"} and len(st["mean"]) == FEATURE_DIM
    frozen = norm.freeze().mean.clone()
    env.rand_step(td)
    assert torch.equal(norm.mean, frozen)
    # the reward transform: (reward + alive_bonus) * reward_scale
    rs = task.get_env_transforms(raw_env)[1]
    assert (rs.loc, rs.scale) == (0.5, 0.5)


@pytest.mark.parametrize("algorithm", ["ippo", "masac"])
def test_ippo_and_masac_train_on_the_task(tmp_path, algorithm):
    from benchmarl.algorithms import IppoConfig, MasacConfig
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    algo = {"ippo": IppoConfig, "masac": MasacConfig}[algorithm].get_from_yaml()
    exp = Experiment(task=make_task("rl_followers", max_steps=30), algorithm_config=algo,
                     model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(), seed=0,
                     config=_tiny_config(tmp_path, off_policy=algorithm == "masac"))
    before = [p.detach().clone() for p in exp.policy.parameters()]
    exp.run()
    assert exp.total_frames == 200
    assert any(not torch.equal(a, b) for a, b in zip(before, exp.policy.parameters()))  # the actor was trained
    # the exported weights-only network computes the actor's deterministic action (what evaluation uses)
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from rise_formation_env.learning.benchmarl_policy import export_actor
    from rise_formation_env.learning.networks import build_mlp, mlp_predict

    spec, tensors = export_actor(exp.policy)
    obs = torch.randn(7, 5, 24, generator=torch.Generator().manual_seed(1))
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        want = exp.policy(TensorDict({("agents", "observation"): obs}, batch_size=[7])).get(("agents", "action"))
    got = mlp_predict(spec, build_mlp(spec, tensors))(obs.reshape(-1, 24).numpy())
    np.testing.assert_allclose(got, want.reshape(-1, 2).numpy(), atol=1e-6)


def test_mappo_preset_features_normalised_end_to_end(tmp_path):
    """The shipped recipe (configs/train/benchmarl_mappo.yaml) at a tiny budget: the folder stores the
    observation statistics and the curve, and its policy acts exactly as the trained actor does on the
    normalised features (what the collector fed it)."""
    sys.path.insert(0, ROOT)
    from baselines import train_benchmarl

    from rise_formation_env.learning.features import formation_features

    out = tmp_path / "mappo-seed1"
    argv = ["--config", os.path.join(ROOT, "configs", "train", "benchmarl_mappo.yaml"), "--frames", "300",
            "--num-envs", "3", "--frames-per-batch", "150", "--minibatch-size", "50", "--max-steps", "40",
            "--seed", "1", "--eval-seeds", "100", "--eval-max-cycles", "40", "--out", str(out)]
    train_benchmarl.main(argv)
    assert sorted(os.listdir(out)) == ["meta.json", "metrics.json", "progress.csv", "weights.safetensors"]
    meta = read_meta(out)
    assert (meta.observation, meta.observation_dim, meta.network.sizes) == ("features", 27, (27, 64, 64, 4))
    assert meta.train_seed == 1 and meta.replicate_of == "mappo"
    assert meta.train_seeds.startswith("training reset seeds 1001000-1001002")
    assert meta.extra["config"]["lr_schedule"] == "linear" and meta.extra["task_config"]["state"] is False
    with open(out / "progress.csv", encoding="utf-8") as fh:
        rows = list(__import__("csv").DictReader(fh))
    assert [int(r["time/total_timesteps"]) for r in rows] == [750, 1500]
    assert [float(r["train/learning_rate"]) for r in rows] == pytest.approx([3e-4, 1.5e-4])
    norm = meta.network.normalizer
    env = rfe.parallel_env("rl_followers", max_cycles=40)
    pol = load_policy(out)(env)
    obs, _ = env.reset(seed=100)
    raw = np.stack([obs[k] for k in env.possible_agents])
    x = np.clip((formation_features(raw) - np.array(norm["mean"])) / np.sqrt(np.array(norm["var"]) + 1e-8),
                -10, 10)
    # the network alone, rebuilt from meta.json: loc of the TanhNormal, tanh of it is the action in [-1, 1]
    from rise_formation_env.learning.networks import build_mlp, load_weights

    net = build_mlp(meta.network, load_weights(str(out / meta.network.weights), meta.network))
    with torch.no_grad():
        loc = net(torch.as_tensor(x, dtype=torch.float32))[:, :2].numpy()
    a = pol.act(obs)
    np.testing.assert_allclose(np.stack([a[k] for k in env.possible_agents]), np.tanh(loc), atol=1e-5)


def test_mappo_end_to_end_train_model_folder_evaluate(tmp_path):
    sys.path.insert(0, ROOT)
    from baselines import train_benchmarl

    out = tmp_path / "mappo"
    argv = ["--algorithm", "mappo", "--frames", "300", "--num-envs", "3", "--frames-per-batch", "150",
            "--max-steps", "40", "--eval-seeds", "100-101", "--eval-max-cycles", "40", "--out", str(out)]
    metrics = train_benchmarl.main(argv)
    assert sorted(os.listdir(out)) == ["meta.json", "metrics.json", "progress.csv",
                                       "weights.safetensors"]  # nothing pickled
    meta = read_meta(out)
    assert (meta.kind, meta.algorithm, meta.scenario, meta.agents) == ("benchmarl", "mappo", "rl_followers",
                                                                         ("F1", "F2", "F3", "F4", "F5"))
    assert meta.agent_steps == 300 * 5 and meta.command.endswith(" ".join(argv))
    # the same JSON schema as an analytic controller's evaluation
    ref = json.loads(rfe.evaluate("nn_rise", "rl_followers", seeds=[100], variant="stabilised_high_gain",
                                  max_cycles=40).to_json())
    assert set(ref) <= set(metrics) and metrics["controller"] == "benchmarl_mappo"
    assert len(metrics["seeds"]) == 2
    # the folder's policy acts like the trained actor, sequentially and batched
    env = rfe.parallel_env("rl_followers", max_cycles=40)
    pol = load_policy(out)(env)
    obs, _ = env.reset(seed=100)
    a = pol.act(obs)
    assert set(a) == set(env.possible_agents) and all(env.action_space(k).contains(v) for k, v in a.items())
    batch = np.stack([obs[k] for k in env.possible_agents])[None]
    np.testing.assert_allclose(pol.act_batch(batch)[0], np.stack([a[k] for k in env.possible_agents]), atol=1e-6)
