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


def test_mappo_end_to_end_train_model_folder_evaluate(tmp_path):
    sys.path.insert(0, ROOT)
    from baselines import train_benchmarl

    out = tmp_path / "mappo"
    argv = ["--algorithm", "mappo", "--frames", "300", "--num-envs", "3", "--frames-per-batch", "150",
            "--max-steps", "40", "--eval-seeds", "100-101", "--eval-max-cycles", "40", "--out", str(out)]
    metrics = train_benchmarl.main(argv)
    assert sorted(os.listdir(out)) == ["meta.json", "metrics.json", "weights.safetensors"]  # nothing pickled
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
