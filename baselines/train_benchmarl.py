"""Train a BenchMARL algorithm (MAPPO, IPPO, MASAC) on a formation task, then score it like the controllers.

The task (``rise_formation_env.envs.benchmarl_task``: ``rl_followers`` or
``rl_followers_obstacles``) runs ``--num-envs`` formations in one batched
TorchRL env. After training, the actor is written as a model folder
(``meta.json`` with kind ``"benchmarl"`` and the actor's architecture,
``weights.safetensors``: tensors only, opened without BenchMARL or unpickling;
:func:`rise_formation_env.learning.benchmarl_policy.export_actor`) and evaluated with
``rise_formation_env.evaluate`` on ``--eval-seeds`` (default 100-104, never
used in training): the same metrics and JSON schema as the analytic
controllers, in ``<out>/metrics.json``. ``baselines/leaderboard.py`` lists
model folders under ``baselines/models/``.

Usage (``pip install "rise-formation-env[benchmarl]"``)::

    python baselines/train_benchmarl.py --algorithm mappo --frames 200000 --out runs/benchmarl/mappo
    python baselines/train_benchmarl.py --algorithm masac --task rl_followers_obstacles --frames 50000
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import training_script  # noqa: E402

ALGORITHMS = ("mappo", "ippo", "masac")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algorithm", default="mappo", choices=ALGORITHMS)
    p.add_argument("--task", default="rl_followers", help="task name or task YAML path (default: rl_followers)")
    p.add_argument("--frames", type=int, default=200_000, help="training frames (formation steps, all agents)")
    p.add_argument("--num-envs", type=int, default=32, help="formations per batched env (default 32)")
    p.add_argument("--frames-per-batch", type=int, default=None,
                   help="frames collected per iteration (default: min(frames, 100 x num-envs))")
    p.add_argument("--minibatch-size", type=int, default=None, help="default: frames-per-batch / 8")
    p.add_argument("--minibatch-iters", type=int, default=None, help="on-policy: optimiser passes (default 10)")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--max-steps", type=int, default=None, help="episode length in steps (default: the task's)")
    p.add_argument("--alive-bonus", type=float, default=None,
                   help="reward per agent and step while the episode runs (default: the task's, 1.0)")
    p.add_argument("--seed", type=int, default=0, help="training seed (formation k gets seed + k)")
    p.add_argument("--eval-seeds", default="100-104", help="evaluation seeds (default 100-104)")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="shorter evaluation episodes (env steps)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--out", default=None, help="model folder (default runs/benchmarl/<algorithm>)")
    p.add_argument("--logs", default=None, help="keep BenchMARL's csv logs in this folder (default: discarded)")
    return p


def _experiment_config(args, on_policy: bool):
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    fpb = args.frames_per_batch or min(args.frames, 100 * args.num_envs)
    mb = args.minibatch_size or max(1, fpb // 8)
    cfg.max_n_frames = args.frames
    cfg.lr = args.lr
    cfg.evaluation = False  # scored afterwards by rise_formation_env.evaluate
    cfg.render = False
    cfg.loggers = ["csv"] if args.logs else []
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.checkpoint_interval = 0
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    if on_policy:
        cfg.on_policy_collected_frames_per_batch = fpb
        cfg.on_policy_n_envs_per_worker = args.num_envs
        cfg.on_policy_minibatch_size = mb
        cfg.on_policy_n_minibatch_iters = args.minibatch_iters or 10
    else:
        cfg.off_policy_collected_frames_per_batch = fpb
        cfg.off_policy_n_envs_per_worker = args.num_envs
        cfg.off_policy_train_batch_size = mb
        cfg.off_policy_n_optimizer_steps = args.minibatch_iters or max(1, fpb // 100)
        cfg.off_policy_memory_size = max(10 * fpb, 100_000)
    return cfg


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    try:
        import torch
        from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig
        from benchmarl.experiment import Experiment
        from benchmarl.models.mlp import MlpConfig
    except ImportError as exc:  # pragma: no cover
        raise SystemExit(f"{exc}: pip install \"rise-formation-env[benchmarl]\"") from None

    import rise_formation_env as rfe
    from rise_formation_env.envs.benchmarl_task import make_task
    from rise_formation_env.learning.benchmarl_policy import export_actor
    from rise_formation_env.learning.model_folders import meta_for, network_input_layout, write_meta, \
        write_network
    from rise_formation_env.learning.networks import NetworkSpec

    torch.set_num_threads(args.threads)
    out = args.out or os.path.join("runs", "benchmarl", args.algorithm)
    fields = {} if args.max_steps is None else {"max_steps": args.max_steps}
    if args.alive_bonus is not None:
        fields["alive_bonus"] = args.alive_bonus
    task = make_task(args.task, **fields)
    task_cfg = task.formation_config()
    scenario = task_cfg.scenario_config()
    algo = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[args.algorithm].get_from_yaml()
    on_policy = args.algorithm in ("mappo", "ippo")
    cfg = _experiment_config(args, on_policy)
    logs = args.logs or tempfile.mkdtemp(prefix="benchmarl-")
    os.makedirs(logs, exist_ok=True)
    cfg.save_folder = logs
    exp = Experiment(task=task, algorithm_config=algo, model_config=MlpConfig.get_from_yaml(),
                     critic_model_config=MlpConfig.get_from_yaml(), seed=args.seed, config=cfg)
    t0 = time.perf_counter()
    exp.run()
    train_s = time.perf_counter() - t0
    frames = int(exp.total_frames)
    if not args.logs:
        shutil.rmtree(logs, ignore_errors=True)

    probe = rfe.parallel_env(scenario)
    os.makedirs(out, exist_ok=True)
    net_spec, tensors = export_actor(exp.policy)  # weights only: the folder opens without BenchMARL or unpickling
    net = net_spec.to_dict()
    net["input_layout"] = network_input_layout("raw", probe)
    net_spec = write_network(out, NetworkSpec.from_dict(net), tensors)
    n_agents = len(probe.possible_agents)
    cmd = training_script.command_line("train_benchmarl.py", argv)
    write_meta(out, meta_for(
        probe, name=os.path.basename(os.path.normpath(out)), kind="benchmarl", algorithm=args.algorithm,
        scenario=scenario.name, observation="raw", observation_dim=int(probe.observation_space(
            probe.possible_agents[0]).shape[0]),
        agent_steps=frames * n_agents, train_wall_time_s=train_s,
        train_seeds=f"training seeds {args.seed}-{args.seed + args.num_envs - 1} (formation k: seed + k, then "
                    "its continuing key sequence)",
        command=cmd, network=net_spec, shared_policy=True,
        extra={"task": args.task, "task_config": json.loads(json.dumps(task.config)), "frames": frames,
               # the actor acts in the env's action space: [-1, 1] under action.normalize (the loader maps it once)
               "action_normalized": bool(probe.action_map.normalized),
               "action_high": [float(x) for x in probe.action_map.high],
               "num_envs": args.num_envs, "n_agents": n_agents, "group": "agents", "share_policy_params": True,
               "lr": args.lr, "frames_per_batch": cfg.on_policy_collected_frames_per_batch if on_policy
               else cfg.off_policy_collected_frames_per_batch}))
    probe.close()

    _, metrics = training_script.evaluate_folder(
        out, scenario, args.eval_seeds, max_cycles=args.eval_max_cycles,
        extra={"controller": f"benchmarl_{args.algorithm}", "variant": f"{frames}_frames",
               "train_wall_time_s": train_s})
    print(f"trained {frames} frames ({frames * n_agents} agent-steps) in {train_s:.1f} s; "
          f"wrote {out}/{net_spec.weights}, meta.json, metrics.json")
    return metrics


if __name__ == "__main__":
    main()
