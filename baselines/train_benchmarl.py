"""Train a BenchMARL algorithm (MAPPO, IPPO, MASAC) on a formation task, then score it like the controllers.

The task (``rise_formation_env.envs.benchmarl_task``: ``rl_followers`` or
``rl_followers_obstacles``) runs ``num_envs`` formations in one batched
TorchRL env, on the env's normalised actions (``action.normalize``: the
actor's ``TanhNormal`` acts in ``[-1, 1]``). The training keys are those of
:class:`BenchMARLTrainConfig`, read from a YAML file (``--config``,
``configs/train/benchmarl_*.yaml``) with command-line flags on top. The
shipped recipe (``configs/train/benchmarl_mappo.yaml``) ports what made SB3's
PPO learn: the features observation, running observation normalisation,
``gamma`` 0.98, GAE 0.95, a ``[64, 64]`` tanh network, an initial action
standard deviation of 0.37 and a linearly decaying learning rate.

After training, the actor is written as a model folder (``meta.json`` with kind
``"benchmarl"``, the actor's architecture and the observation statistics;
``weights.safetensors``: tensors only, opened without BenchMARL or unpickling,
:func:`rise_formation_env.learning.benchmarl_policy.export_actor`), with the
training curve in ``progress.csv`` (one row per collected batch: agent-steps,
wall time, the mean return and length of the training episodes that ended in
the batch, the fraction that diverged, the mean absolute separation error), and
evaluated with ``rise_formation_env.evaluate`` on ``eval_seeds`` (default
100-104, never used in training): the same metrics and JSON schema as the
analytic controllers, in ``<out>/metrics.json``.

Training seeds: formation ``k`` of run seed ``s`` is reset with
``1_000_000 + 1000 s + k`` first (``baselines.training_script.train_seed_range``),
then continues its own key sequence, so runs of different seeds never share a
reset seed and none meets the evaluation seeds.

Usage (``pip install "rise-formation-env[benchmarl]"``)::

    python baselines/train_benchmarl.py --config configs/train/benchmarl_mappo.yaml --out runs/benchmarl/mappo
    python baselines/train_benchmarl.py --config configs/train/benchmarl_mappo.yaml --seed 1 --out runs/mappo-seed1
    python baselines/train_benchmarl.py --algorithm masac --task rl_followers_obstacles --frames 50000
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import training_script  # noqa: E402

ALGORITHMS = ("mappo", "ippo", "masac")
SCRIPT = "train_benchmarl.py"
PROGRESS_FILE = "progress.csv"


@dataclass(frozen=True)
class BenchMARLTrainConfig:
    """The training keys of ``train_benchmarl.py`` (YAML ``--config`` and flags of the same names).

    Attributes:
        algorithm: ``mappo``, ``ippo`` or ``masac``.
        task: task name or task YAML path.
        frames: training frames (formation steps; agent-steps = frames x agents).
        num_envs: formations per batched env, in [1, 1000].
        frames_per_batch: frames collected per iteration (``None``: min(frames, 100 x num_envs)).
        minibatch_size: frames per minibatch (on-policy) or per optimiser step (off-policy)
            (``None``: frames_per_batch / 8).
        minibatch_iters: on-policy: passes over each batch; off-policy: optimiser steps per batch
            (``None``: 10; off-policy frames_per_batch / 100).
        lr: Adam learning rate; ``lr_schedule``: ``constant`` or ``linear`` (to 0 at ``frames``, as SB3's).
        gamma: discount; ``lmbda``: GAE lambda (on-policy).
        hidden: hidden layer widths of actor and critic; ``activation``: ``tanh`` or ``relu``.
        std_init: the actor's initial action standard deviation (before tanh, in the normalised
            action space; ``biased_softplus_<std_init>`` scale mapping).
        entropy_coef, clip_epsilon: PPO's (on-policy); normalize_advantage: PPO's advantages
            standardised per minibatch (as SB3's PPO does; BenchMARL's default off).
        max_grad_norm: gradient-norm clip of every optimiser step (BenchMARL's default 5; SB3's 0.5).
        actor_head_gain: scale the actor's initial output layer by this (weights times it, bias 0), so that
            every observation starts at the mean action 0 and the standard deviation ``std_init``, as SB3's
            orthogonal initialisation with gain 0.01 does (``None``: PyTorch's default initialisation).
        share_critic: one critic network for all agents (BenchMARL's ``share_param_critic``). MAPPO's
            centralised critic then gives every agent the same value although each follower's reward is its
            own; ``False``: one centralised critic per agent.
        reward_scale: the task's (training reward ``(reward + alive_bonus) * reward_scale``; ``None``: the
            task's, 1); the returns in ``progress.csv`` are unscaled.
        observation: ``raw`` or ``features``; ``normalize_observations``: running statistics;
            ``state``: centralised critics read the global state (else every agent's observation).
        max_steps: episode length in steps (``None``: the task's); ``alive_bonus``: per agent and
            step (``None``: the task's).
        seed: run seed in [0, 999]; eval_seeds, eval_max_cycles: the final evaluation.
        threads: torch threads.
    """

    algorithm: str = "mappo"
    task: str = "rl_followers"
    frames: int = 200_000
    num_envs: int = 32
    frames_per_batch: int | None = None
    minibatch_size: int | None = None
    minibatch_iters: int | None = None
    lr: float = 3e-4
    lr_schedule: str = "constant"
    gamma: float = 0.99
    lmbda: float = 0.9
    hidden: tuple = (256, 256)
    activation: str = "tanh"
    std_init: float = 1.0
    entropy_coef: float = 0.0
    clip_epsilon: float = 0.2
    normalize_advantage: bool = False
    max_grad_norm: float = 5.0
    actor_head_gain: float | None = None
    share_critic: bool = True
    reward_scale: float | None = None
    observation: str | None = None
    normalize_observations: bool | None = None
    state: bool | None = None
    max_steps: int | None = None
    alive_bonus: float | None = None
    seed: int = 0
    eval_seeds: str = training_script.DEFAULT_EVAL_SEEDS
    eval_max_cycles: int | None = None
    threads: int = 1

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm: one of {list(ALGORITHMS)}, got {self.algorithm!r}")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden: widths >= 1, got {list(self.hidden)}")
        training_script.check_run_counts(self, {"frames": 1, "num_envs": 1, "threads": 1}, runs="num_envs")
        for name in ("frames_per_batch", "minibatch_size", "minibatch_iters", "max_steps", "eval_max_cycles"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"{name}: an integer >= 1 or null, got {v!r}")
        if self.lr_schedule not in ("constant", "linear"):
            raise ValueError(f"lr_schedule: 'constant' or 'linear', got {self.lr_schedule!r}")
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"activation: 'tanh' or 'relu', got {self.activation!r}")
        if self.actor_head_gain is not None and (isinstance(self.actor_head_gain, bool) or not isinstance(
                self.actor_head_gain, (int, float)) or not self.actor_head_gain > 0):
            raise ValueError(f"actor_head_gain: a number > 0 or null, got {self.actor_head_gain!r}")
        for name in ("normalize_advantage", "share_critic"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: true or false, got {getattr(self, name)!r}")
        for name, lo, hi in (("max_grad_norm", 0.0, None), ("lr", 0.0, None), ("gamma", 0.0, 1.0), ("lmbda", 0.0, 1.0), ("std_init", 0.01, None),
                             ("clip_epsilon", 0.0, None)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > lo or (hi is not None and v > hi):
                raise ValueError(f"{name}: a number in ({lo}, {hi if hi is not None else 'inf'}]"
                                 f"{' (> 0.01)' if name == 'std_init' else ''}, got {v!r}")
        if isinstance(self.entropy_coef, bool) or not isinstance(self.entropy_coef, (int, float)) \
                or self.entropy_coef < 0:
            raise ValueError(f"entropy_coef: a number >= 0, got {self.entropy_coef!r}")

    @property
    def on_policy(self) -> bool:
        return self.algorithm in ("mappo", "ippo")

    def task_fields(self) -> dict:
        """The task fields this config replaces (those not ``None``)."""
        names = ("max_steps", "alive_bonus", "reward_scale", "observation", "normalize_observations", "state")
        return {k: getattr(self, k) for k in names if getattr(self, k) is not None}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=None, help="YAML of training keys (configs/train/benchmarl_*.yaml)")
    p.add_argument("--algorithm", default=None, choices=ALGORITHMS)
    p.add_argument("--task", default=None, help="task name or task YAML path (default: rl_followers)")
    p.add_argument("--frames", type=int, default=None, help="training frames (formation steps, all agents)")
    p.add_argument("--num-envs", type=int, default=None, help="formations per batched env (default 32)")
    p.add_argument("--frames-per-batch", type=int, default=None,
                   help="frames collected per iteration (default: min(frames, 100 x num-envs))")
    p.add_argument("--minibatch-size", type=int, default=None, help="default: frames-per-batch / 8")
    p.add_argument("--minibatch-iters", type=int, default=None, help="on-policy: passes per batch (default 10)")
    p.add_argument("--lr", type=float, default=None, help="default 3e-4")
    p.add_argument("--lr-schedule", default=None, choices=("constant", "linear"))
    p.add_argument("--gamma", type=float, default=None, help="default 0.99")
    p.add_argument("--lmbda", type=float, default=None, help="GAE lambda (default 0.9)")
    p.add_argument("--hidden", default=None, help="hidden widths, comma-separated (default 256,256)")
    p.add_argument("--activation", default=None, choices=("tanh", "relu"))
    p.add_argument("--std-init", type=float, default=None, help="initial action std (default 1.0)")
    p.add_argument("--entropy-coef", type=float, default=None)
    p.add_argument("--clip-epsilon", type=float, default=None)
    p.add_argument("--normalize-advantage", default=None, action=argparse.BooleanOptionalAction,
                   help="standardise PPO's advantages per minibatch (default off)")
    p.add_argument("--max-grad-norm", type=float, default=None, help="gradient-norm clip (default 5)")
    p.add_argument("--actor-head-gain", type=float, default=None, help="initial output-layer scale (default: none)")
    p.add_argument("--share-critic", default=None, action=argparse.BooleanOptionalAction,
                   help="one critic for all agents (default on)")
    p.add_argument("--reward-scale", type=float, default=None, help="training reward scale (default: the task's, 1)")
    p.add_argument("--observation", default=None, choices=("raw", "features"), help="default: the task's (raw)")
    p.add_argument("--normalize-observations", default=None, action=argparse.BooleanOptionalAction,
                   help="running observation statistics (default: the task's, off)")
    p.add_argument("--state", default=None, action=argparse.BooleanOptionalAction,
                   help="centralised critics read the global state (default: the task's, on)")
    p.add_argument("--max-steps", type=int, default=None, help="episode length in steps (default: the task's)")
    p.add_argument("--alive-bonus", type=float, default=None,
                   help="reward per agent and step while the episode runs (default: the task's, 1.0)")
    p.add_argument("--seed", type=int, default=None, help="run seed in [0, 999] (default 0)")
    p.add_argument("--eval-seeds", default=None, help="evaluation seeds (default 100-104)")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="shorter evaluation episodes (env steps)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default 1)")
    p.add_argument("--out", default=None, help="model folder (default runs/benchmarl/<algorithm>)")
    p.add_argument("--logs", default=None, help="keep BenchMARL's csv logs in this folder (default: discarded)")
    return p


def parse(argv: list[str] | None = None) -> tuple[BenchMARLTrainConfig, argparse.Namespace]:
    """``(config, args)`` of the command line: the ``--config`` file's keys, flags on top."""
    args = build_parser().parse_args(argv)
    over = {f.name: getattr(args, f.name, None) for f in dataclasses.fields(BenchMARLTrainConfig)}
    if over["hidden"] is not None:
        over["hidden"] = [int(h) for h in str(over["hidden"]).split(",") if h.strip()]
    return training_script.load_config(BenchMARLTrainConfig, args.config, over, script=SCRIPT), args


def _experiment_config(c: BenchMARLTrainConfig):
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    fpb = c.frames_per_batch or min(c.frames, 100 * c.num_envs)
    mb = c.minibatch_size or max(1, fpb // 8)
    cfg.max_n_frames = c.frames
    cfg.lr = c.lr
    cfg.gamma = c.gamma
    cfg.clip_grad_norm, cfg.clip_grad_val = True, c.max_grad_norm
    cfg.evaluation = False  # scored afterwards by rise_formation_env.evaluate
    cfg.render = False
    cfg.loggers = []
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.checkpoint_interval = 0
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    if c.on_policy:
        cfg.on_policy_collected_frames_per_batch = fpb
        cfg.on_policy_n_envs_per_worker = c.num_envs
        cfg.on_policy_minibatch_size = mb
        cfg.on_policy_n_minibatch_iters = c.minibatch_iters or 10
    else:
        cfg.off_policy_collected_frames_per_batch = fpb
        cfg.off_policy_n_envs_per_worker = c.num_envs
        cfg.off_policy_train_batch_size = mb
        cfg.off_policy_n_optimizer_steps = c.minibatch_iters or max(1, fpb // 100)
        cfg.off_policy_memory_size = max(10 * fpb, 100_000)
    return cfg


def _algorithm_config(c: BenchMARLTrainConfig):
    from benchmarl.algorithms import IppoConfig, MappoConfig, MasacConfig

    algo = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig}[c.algorithm].get_from_yaml()
    algo.scale_mapping = f"biased_softplus_{float(c.std_init)}"
    algo.share_param_critic = c.share_critic
    if c.on_policy:
        algo.lmbda = c.lmbda
        algo.entropy_coef = c.entropy_coef
        algo.clip_epsilon = c.clip_epsilon
    return algo


def _model_config(c: BenchMARLTrainConfig):
    import torch
    from benchmarl.models.mlp import MlpConfig

    m = MlpConfig.get_from_yaml()
    m.num_cells = list(c.hidden)
    m.activation_class = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[c.activation]
    return m


try:
    from benchmarl.experiment.callback import Callback as _Callback
except ImportError:  # pragma: no cover - main() names the extra
    _Callback = object


class TrainingLog(_Callback):
    """Per collected batch: a row of the training curve; with ``lr_schedule: linear`` the decayed rate."""

    def __init__(self, c: BenchMARLTrainConfig, n_agents: int, reward_scale: float = 1.0, path: str | None = None):
        super().__init__()
        self.path = path  # progress.csv rewritten after every batch (a run can be watched)
        self.c, self.n_agents, self.rows, self.reward_scale = c, n_agents, [], float(reward_scale)
        self.t0 = self.cpu0 = None
        self.steps = None  # per formation: steps of the running episode
        self.norm = None  # the training env's ObservationRunningNorm, if any

    def on_setup(self) -> None:
        self.t0, self.cpu0 = time.perf_counter(), time.process_time()

    def on_batch_collected(self, batch) -> None:
        import numpy as np

        exp = self.experiment
        frames = int(exp.total_frames)
        if self.norm is None:
            self.norm = _find_normaliser(exp)
        if self.c.lr_schedule == "linear":
            lr = self.c.lr * max(0.0, 1.0 - (frames - batch.numel()) / self.c.frames)
            for opts in exp.optimizers.values():
                for opt in opts.values():
                    for g in opt.param_groups:
                        g["lr"] = lr
        else:
            lr = self.c.lr
        done = batch.get(("next", "done")).reshape(batch.shape[0], -1).numpy()  # (E, T)
        ret = batch.get(("next", "agents", "episode_reward")).mean(-2).reshape(batch.shape[0], -1).numpy() \
            / self.reward_scale
        info = batch.get(("next", "agents", "info"))
        div = info["diverged"][..., 0].reshape(batch.shape[0], -1).numpy() > 0
        sep = float(info["separation_error"].abs().float().mean())
        E, T = done.shape
        if self.steps is None or self.steps.shape[0] != E:
            self.steps = np.zeros(E, np.int64)
        lengths, returns, diverged = [], [], []
        for t in range(T):
            self.steps += 1
            for e in np.flatnonzero(done[:, t]):
                lengths.append(int(self.steps[e]))
                returns.append(float(ret[e, t]))
                diverged.append(bool(div[e, t]))
                self.steps[e] = 0
        self.rows.append({
            "time/total_timesteps": frames * self.n_agents,
            "time/frames": frames,
            "time/wall_s": round(time.perf_counter() - self.t0, 2),
            "time/cpu_s": round(time.process_time() - self.cpu0, 2),
            "rollout/ep_rew_mean": float(np.mean(returns)) if returns else "",
            "rollout/ep_len_mean": float(np.mean(lengths)) if lengths else "",
            "rollout/episodes": len(returns),
            "rollout/diverged_fraction": float(np.mean(diverged)) if diverged else "",
            "formation/abs_separation_error": sep,
            "train/learning_rate": lr,
        })
        if self.path is not None:
            write_progress(os.path.dirname(self.path), self.rows)



def scale_actor_head(actor, gain: float) -> None:
    """Multiply the initial weights of the actor's output layer by ``gain`` and zero its bias (in place:
    the collector's policy is the same module)."""
    import torch
    from torchrl.modules.models.multiagent import MultiAgentMLP

    mlp = next(m for m in actor.modules() if isinstance(m, MultiAgentMLP))
    last = max(k for k, m in enumerate(mlp._empty_net) if isinstance(m, torch.nn.Linear))
    with torch.no_grad():
        mlp.params[str(last)]["weight"].mul_(gain)
        mlp.params[str(last)]["bias"].zero_()


def _find_normaliser(exp):
    """The running observation statistics of the training env (the collector's), or ``None``."""
    from rise_formation_env.envs.torchrl_env import ObservationRunningNorm

    for env in (getattr(getattr(exp, "collector", None), "env", None), getattr(exp, "rollout_env", None)):
        for m in env.modules() if env is not None else ():
            if isinstance(m, ObservationRunningNorm):
                return m
    return None


def write_progress(folder: str, rows: list[dict]) -> str:
    """``folder/progress.csv`` of the training rows (the columns of the first row)."""
    path = os.path.join(folder, PROGRESS_FILE)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        if rows:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return path


def main(argv: list[str] | None = None) -> dict:
    c, args = parse(argv)
    try:
        import torch
        from benchmarl.experiment import Experiment
    except ImportError as exc:  # pragma: no cover
        raise SystemExit(f"{exc}: pip install \"rise-formation-env[benchmarl]\"") from None

    import rise_formation_env as rfe
    from rise_formation_env.envs.benchmarl_task import make_task
    from rise_formation_env.learning.benchmarl_policy import export_actor
    from rise_formation_env.learning.model_folders import meta_for, network_input_layout, write_meta, \
        write_network
    from rise_formation_env.learning.networks import NetworkSpec

    torch.set_num_threads(c.threads)
    out = args.out or os.path.join("runs", "benchmarl", c.algorithm)
    task = make_task(c.task, **c.task_fields())
    task_cfg = task.formation_config()
    scenario = task_cfg.scenario_config()
    cfg = _experiment_config(c)
    logs = args.logs or tempfile.mkdtemp(prefix="benchmarl-")
    os.makedirs(logs, exist_ok=True)
    cfg.save_folder = logs
    if args.logs:
        cfg.loggers = ["csv"]
    seeds = training_script.train_seed_range(c.seed, c.num_envs)
    probe = rfe.parallel_env(scenario)
    n_agents = len(probe.possible_agents)
    os.makedirs(out, exist_ok=True)
    log = TrainingLog(c, n_agents, task_cfg.reward_scale, os.path.join(out, PROGRESS_FILE))
    load0 = os.getloadavg()
    exp = Experiment(task=task, algorithm_config=_algorithm_config(c), model_config=_model_config(c),
                     critic_model_config=_model_config(c), seed=seeds.start, config=cfg, callbacks=[log])
    if c.actor_head_gain is not None:
        scale_actor_head(exp.policy, c.actor_head_gain)
    if c.on_policy and c.normalize_advantage:
        for loss in exp.losses.values():
            loss.normalize_advantage = True  # torchrl's ClipPPOLoss option (BenchMARL builds it with False)
    t0, cpu0 = time.perf_counter(), time.process_time()
    exp.run()
    train_s, train_cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
    frames = int(exp.total_frames)
    norm = log.norm if task_cfg.normalize_observations else None
    if task_cfg.normalize_observations and norm is None:  # pragma: no cover - BenchMARL internals changed
        raise RuntimeError("train_benchmarl: the training env's observation statistics were not found")
    if not args.logs:
        shutil.rmtree(logs, ignore_errors=True)

    os.makedirs(out, exist_ok=True)
    net_spec, tensors = export_actor(exp.policy)  # weights only: the folder opens without BenchMARL or unpickling
    net = net_spec.to_dict()
    net["input_layout"] = network_input_layout(task_cfg.observation, probe)
    if norm is not None:
        net["normalizer"] = norm.stats()
    net_spec = write_network(out, NetworkSpec.from_dict(net), tensors)
    write_progress(out, log.rows)
    cmd = training_script.command_line(SCRIPT, argv)
    obs_dim = int(net_spec.input_dim)
    resolved = dataclasses.asdict(c)
    resolved["hidden"] = list(c.hidden)
    write_meta(out, meta_for(
        probe, name=os.path.basename(os.path.normpath(out)), kind="benchmarl", algorithm=c.algorithm,
        scenario=scenario.name, observation=task_cfg.observation, observation_dim=obs_dim,
        agent_steps=frames * n_agents, train_wall_time_s=train_s,
        train_seeds=f"training reset seeds {seeds.start}-{seeds.stop - 1} (formation k: {seeds.start} + k, then "
                    "its continuing key sequence)",
        command=cmd, network=net_spec, shared_policy=True,
        **training_script.replicate_fields(os.path.basename(os.path.normpath(out)), c.seed),
        extra={"task": c.task, "task_config": json.loads(json.dumps(task.config)), "frames": frames,
               "config": resolved,
               "train_cpu_time_s": train_cpu_s,
               "machine": training_script.machine_text() + f"; load average at the start {load0[0]:.2f} "
                          f"{load0[1]:.2f} {load0[2]:.2f}",
               # the actor acts in the env's action space: [-1, 1] under action.normalize (the loader maps it once)
               "action_normalized": bool(probe.action_map.normalized),
               "action_high": [float(x) for x in probe.action_map.high],
               "num_envs": c.num_envs, "n_agents": n_agents, "group": "agents", "share_policy_params": True,
               "lr": c.lr, "frames_per_batch": cfg.on_policy_collected_frames_per_batch if c.on_policy
               else cfg.off_policy_collected_frames_per_batch}))
    probe.close()

    _, metrics = training_script.evaluate_folder(
        out, scenario, c.eval_seeds, max_cycles=c.eval_max_cycles,
        extra={"controller": f"benchmarl_{c.algorithm}", "variant": f"{frames}_frames",
               "train_wall_time_s": train_s})
    print(f"trained {frames} frames ({frames * n_agents} agent-steps) in {train_s:.1f} s wall, {train_cpu_s:.1f} s "
          f"CPU; wrote {out}/{net_spec.weights}, meta.json, {PROGRESS_FILE}, metrics.json")
    return metrics


if __name__ == "__main__":
    main()
