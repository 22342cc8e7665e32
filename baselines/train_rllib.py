"""Train RLlib PPO on the formation's followers (env runners as Ray workers) and score it on Table II.

The env is RLlib's ``ParallelPettingZooEnv`` wrapper over
``rise_formation_env.parallel_env(scenario)`` (default ``rl_followers``: the
agents are F1..F5, commanding ``(v_c, omega_c)`` at 50 Hz; the leader is driven
by the scenario's reference controller inside the env), registered with
``ray.tune.registry.register_env`` as :data:`ENV_NAME`. One shared policy
(``follower``) drives every follower (parameter sharing: all agents map to it).
RLlib's new API stack (Ray 2.60: ``PPOConfig().environment(...).multi_agent(...)
.env_runners(...)``, RLModule + Learner).

After training, the policy's actor is written as a model folder: ``OUT/meta.json``
(kind ``rllib``, :mod:`rise_formation_env.learning.model_folders`, with the network's
architecture) and ``OUT/weights.safetensors`` (tensors only: the folder opens without
Ray or unpickling, :func:`rise_formation_env.learning.networks.from_rllib_ppo`); RLlib's
own algorithm checkpoint (pickles, for continuing training with RLlib) goes to
``--work-dir`` (default ``OUT/work``). The policy is evaluated with the same
``rise_formation_env.evaluate`` and metrics as the reference controllers
(``rise_formation_env.learning.model_folders.load_policy(OUT)``: the RLModule's
deterministic action, mapped to the action bounds as RLlib's env runners map it)::

    python baselines/train_rllib.py --iterations 20 --out runs/rllib
    python baselines/train_rllib.py --iterations 200 --env-runners 8 --address auto --out runs/rllib  # cluster

Needs the ``ray`` extra (``pip install "rise-formation-env[ray]"``, torch installed first).
Training seeds: RLlib seeds each env runner's envs from ``--seed`` (episodes on
the env's seeded generator); evaluation seeds default to ``1000-1004``, apart.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any, Mapping

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import training_script  # noqa: E402

#: the name the env is registered under.
ENV_NAME = "rise_formation_parallel"
#: the shared follower policy.
POLICY_ID = "follower"


def make_env(env_config: Mapping[str, Any] | None = None) -> Any:
    """RLlib's ``ParallelPettingZooEnv`` over ``rise_formation_env.parallel_env``.

    ``env_config``: ``scenario`` (default ``rl_followers``) and ``overrides`` (env overrides).
    """
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import rise_formation_env as rfe

    cfg = dict(env_config or {})
    unknown = sorted(set(cfg) - {"scenario", "overrides"})
    if unknown:
        raise ValueError(f"env_config: unknown key(s) {unknown}; allowed: ['overrides', 'scenario']")
    return ParallelPettingZooEnv(rfe.parallel_env(cfg.get("scenario", "rl_followers"), **dict(cfg.get("overrides")
                                                                                              or {})))


def register() -> str:
    """Register :func:`make_env` as :data:`ENV_NAME`; returns the name.

    The creator is shipped to the env runners by value when this file is
    imported as a module (the workers need not find ``baselines`` on their path).
    """
    from ray import cloudpickle
    from ray.tune.registry import register_env

    if __name__ != "__main__":
        cloudpickle.register_pickle_by_value(sys.modules[__name__])
    register_env(ENV_NAME, make_env)
    return ENV_NAME


def _agent_steps(result: Mapping[str, Any], n_agents: int) -> int:
    """Agent-steps sampled so far, from an ``algo.train()`` result (per-agent counts summed)."""
    er = result.get("env_runners", {})
    per_agent = er.get("num_agent_steps_sampled_lifetime")
    if isinstance(per_agent, Mapping) and per_agent:
        return int(sum(float(v) for v in per_agent.values()))
    return int(float(result.get("num_env_steps_sampled_lifetime", 0)) * n_agents)


def _map_to_follower(agent_id: Any, *args: Any, **kwargs: Any) -> str:
    return POLICY_ID


def ppo_config(scenario: str = "rl_followers", overrides: Mapping[str, Any] | None = None, *, env_runners: int = 1,
               envs_per_runner: int = 1, train_batch: int = 4000, minibatch: int = 500, epochs: int = 10,
               lr: float = 3e-4, gamma: float = 0.99, hidden: tuple[int, ...] = (64, 64), seed: int = 0) -> Any:
    """The PPO configuration: one shared follower policy, ``env_runners`` Ray workers (0: sample in the driver)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    register()
    fragment = max(1, train_batch // max(1, env_runners * envs_per_runner))
    if not isinstance(scenario, str) or scenario.endswith((".yaml", ".yml")) or os.sep in scenario:
        # a file of one's own travels as its loaded config: the env runners may start in another
        # folder (or on another machine) where the path does not resolve
        from rise_formation_env.sim.config import load_scenario, to_dict

        scenario = to_dict(load_scenario(scenario))
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config={"scenario": scenario, "overrides": dict(overrides or {})},
                     normalize_actions=True, clip_actions=False)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=_map_to_follower)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            POLICY_ID: RLModuleSpec(model_config={"fcnet_hiddens": list(hidden), "fcnet_activation": "tanh"})}))
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=envs_per_runner,
                     rollout_fragment_length=fragment, num_cpus_per_env_runner=1)
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=train_batch, minibatch_size=minibatch, num_epochs=epochs, lr=lr,
                  gamma=gamma)
        .debugging(seed=seed)
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="rl_followers", help="scenario name or YAML path (default: rl_followers)")
    p.add_argument("--iterations", type=int, default=20, help="PPO training iterations")
    p.add_argument("--env-runners", type=int, default=1, help="env runners (Ray workers; 0 = sample in the driver)")
    p.add_argument("--envs-per-runner", type=int, default=1)
    p.add_argument("--train-batch", type=int, default=4000, help="env steps per iteration (x 5 followers = agent-steps)")
    p.add_argument("--minibatch", type=int, default=500)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--max-cycles", type=int, default=None, help="shorter training episodes (env steps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seeds", default="1000-1004", help="evaluation seeds")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="shorter evaluation episodes (env steps)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: a local Ray instance)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--out", default="runs/rllib", help="model folder (meta.json, weights.safetensors, eval.json)")
    p.add_argument("--work-dir", default=None, help="RLlib's algorithm checkpoint (default OUT/work)")
    p.add_argument("--quiet", action="store_true")
    return p


def train(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Train, save the checkpoint and meta.json into ``args.out``, evaluate; returns a summary dict."""
    from rise_formation_env.bench.sweep import require_extra

    ray = require_extra("ray", "ray", "baselines/train_rllib.py")
    require_extra("ray.rllib", "ray", "baselines/train_rllib.py")
    torch = require_extra("torch", "rl", "baselines/train_rllib.py (RLlib's PPO learner is torch)")

    import rise_formation_env as rfe
    from rise_formation_env.learning import model_folders as learned
    from rise_formation_env.learning import networks

    torch.set_num_threads(1)
    overrides = {} if args.max_cycles is None else {"max_cycles": int(args.max_cycles)}
    started = not ray.is_initialized()
    if started:
        ray.init(address=args.address, num_cpus=None if args.address else args.num_cpus, include_dashboard=False,
                 logging_level="WARNING")
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    probe = rfe.parallel_env(args.scenario, **overrides)
    n_agents = len(probe.possible_agents)
    probe.close()
    try:
        config = ppo_config(args.scenario, overrides, env_runners=args.env_runners,
                            envs_per_runner=args.envs_per_runner, train_batch=args.train_batch,
                            minibatch=args.minibatch, epochs=args.epochs, lr=args.lr, seed=args.seed)
        algo = config.build_algo()
        t0 = time.perf_counter()
        history = []
        for it in range(1, args.iterations + 1):
            r = algo.train()
            er = r.get("env_runners", {})
            row = {"iteration": it, "episode_return_mean": er.get("episode_return_mean"),
                   "agent_steps": _agent_steps(r, n_agents), "wall_s": time.perf_counter() - t0}
            history.append(row)
            if not args.quiet:
                ret = row["episode_return_mean"]
                print(f"iteration {it:4d}  return {ret if ret is None else round(ret, 2)}  "
                      f"agent-steps {row['agent_steps']}  {row['wall_s']:.0f} s", flush=True)
        wall = time.perf_counter() - t0
        ckpt = os.path.join(os.path.abspath(args.work_dir) if args.work_dir else os.path.join(out, "work"),
                            "checkpoint")
        algo.save_to_path(ckpt)  # RLlib's pickles, for continuing training; not read by evaluation
        net_spec, tensors = networks.from_rllib_ppo(algo.get_module(POLICY_ID))
        algo.stop()
    finally:
        if started:
            ray.shutdown()
    env = rfe.parallel_env(args.scenario, **overrides)
    obs_dim = int(env.observation_space(env.possible_agents[0]).shape[0])
    net = net_spec.to_dict()
    net["input_layout"] = learned.network_input_layout("raw", env)
    net_spec = learned.write_network(out, networks.NetworkSpec.from_dict(net), tensors)
    meta = learned.meta_for(
        env, name=os.path.basename(out.rstrip(os.sep)) or "rllib", kind="rllib", algorithm="ppo",
        scenario=str(args.scenario), observation="raw", observation_dim=obs_dim,
        agent_steps=int(history[-1]["agent_steps"]) if history else 0, train_wall_time_s=wall,
        train_seeds=f"RLlib env-runner seeds from --seed {args.seed}", command=command, network=net_spec,
        shared_policy=True,
        extra={"policy_id": POLICY_ID, "normalize_actions": True, "clip_actions": False,
               "action_normalized": True,  # RLlib's normalize_actions, or the env's action.normalize
               "action_high": [float(x) for x in env.action_map.high],
               "iterations": args.iterations, "env_runners": args.env_runners, "train_batch": args.train_batch,
               "minibatch": args.minibatch, "epochs": args.epochs, "lr": args.lr, "max_cycles": args.max_cycles,
               "ray_version": ray.__version__})
    env.close()
    learned.write_meta(out, meta)
    res, _ = training_script.evaluate_folder(
        out, args.scenario, args.eval_seeds, max_cycles=args.eval_max_cycles, metrics_file="eval.json",
        keep_histories=False, show=not args.quiet,
        title=f"RLlib PPO ({args.iterations} iterations) on {args.scenario}, seeds {args.eval_seeds}")
    with open(os.path.join(out, "train_history.json"), "w", encoding="utf-8") as fh:
        json.dump(history, fh, indent=1)
    if not args.quiet:
        print(f"wrote {out}/meta.json, {out}/{net_spec.weights}, {out}/eval.json; RLlib checkpoint {ckpt}")
    return {"out": out, "history": history, "result": res, "meta": meta}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    train(args, command=training_script.command_line("train_rllib.py", argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
