"""Train a Stable-Baselines3 agent (PPO or SAC, from scratch or as a residual) and write a model folder.

Every (environment, follower) pair is one SB3 environment of
``rise_formation_env.envs.vector.make_sb3_vec_env`` (parameter sharing across the
followers); the leader is driven by the scenario's reference policy. The
learner acts in ``[-1, 1]^2``: the action is ``u_max * a`` (from scratch) or,
with ``residual:``, the reference law's command plus ``bound * a``
(:mod:`rise_formation_env.learning.residual`). After training the model folder
(``meta.json``, ``model.zip``, ``normalizer.npz``, ``progress.csv``) is scored
through :func:`rise_formation_env.learning.model_folders.load_policy` on ``eval_scenario`` and
the evaluation seeds (``metrics.json``, the schema of ``rise-formation evaluate --json``).
SB3's own files (``model.zip``, ``vecnormalize.pkl``, checkpoints) go to the work
directory (``--work-dir``, default ``OUT/work``), for continuing training with SB3.

Hyper-parameters come from a YAML file (``--config configs/train/<name>.yaml``,
keys of :class:`TrainConfig`; unknown keys are errors); command-line flags
override it. Example (about a minute on 2 cores)::

    python baselines/train_sb3.py --config configs/train/residual.yaml --timesteps 100000 --out runs/residual

Seeds. Training resets environment ``e`` of the batch with seed
``TRAIN_SEED_BASE + 1000 * seed + e`` (auto-resets continue each environment's
key sequence); evaluation seeds (default ``100-104``, those of the leaderboard)
must lie outside that range, which is checked.

Threads. ``torch.set_num_threads(torch_threads)``, default 1: with torch's
default (one thread per core) SB3's small MLPs run about 10x slower on a 2-core
machine, the threads fighting the simulator for the cores.

Needs the ``rl`` extra (``pip install "rise-formation-env[rl]"``); the progress
bar needs ``tqdm`` and ``rich`` (in the ``rl`` extra), TensorBoard logs are
written when ``tensorboard`` is installed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Mapping

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import training_script  # noqa: E402
# the seeds of every training script (training_script.train_seed_range), here as before
from baselines.training_script import DEFAULT_EVAL_SEEDS, SEED_STRIDE, TRAIN_SEED_BASE  # noqa: E402,F401

ALGOS = ("ppo", "sac")


@dataclass(frozen=True)
class TrainConfig:
    """One training run (the keys of ``configs/train/*.yaml``).

    Attributes:
        algorithm: ``"ppo"`` or ``"sac"``.
        scenario: training scenario (name or YAML path).
        eval_scenario: scenario the finished model is scored on.
        observation: network observation, a key of ``learned.OBSERVATION_TRANSFORMS``.
        residual: ``None`` (learn the whole action) or ``{controller, variant, bound: [dv, domega]}``.
        timesteps: training budget in agent-steps, >= 1.
        num_envs: formations simulated in one batch (SB3 sees ``num_envs * n_agents`` envs).
        seed: run seed (model initialisation and the training reset seeds), in ``[0, 999]``.
        alive_bonus: constant added to every training reward (the env's reward is a
            negative error, so without it ending an episode early pays).
        normalize: ``VecNormalize`` of observations and rewards.
        torch_threads: ``torch.set_num_threads``, >= 1.
        algo_kwargs: keyword arguments of the SB3 algorithm (``learning_rate``, ``n_steps`` ...);
            ``{linear: x}`` for ``learning_rate``/``clip_range`` is a linear decay from ``x`` to 0.
        policy_kwargs: SB3 ``policy_kwargs`` (``net_arch``, ``log_std_init``,
            ``activation_fn: tanh|relu``).
        reward: training-only reward weights (``formation``, ``effort``, ``collision``
            of the scenario's ``reward:``).
        eval_seeds: evaluation seeds (never training seeds).
        checkpoint_every: agent-steps between checkpoints (0: a tenth of the budget).
    """

    algorithm: str = "ppo"
    scenario: str = "rl_followers"
    eval_scenario: str = "rl_followers"
    observation: str = "raw"
    residual: Mapping[str, Any] | None = None
    timesteps: int = 200_000
    num_envs: int = 8
    seed: int = 0
    alive_bonus: float = 1.0
    normalize: bool = True
    torch_threads: int = 1
    algo_kwargs: Mapping[str, Any] = field(default_factory=dict)
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    reward: Mapping[str, Any] = field(default_factory=dict)
    eval_seeds: str = DEFAULT_EVAL_SEEDS
    checkpoint_every: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGOS:
            raise ValueError(f"algorithm: one of {list(ALGOS)}, got {self.algorithm!r}")
        training_script.check_run_counts(self, {"timesteps": 1, "num_envs": 1, "torch_threads": 1,
                                                "checkpoint_every": 0}, runs="num_envs")
        if isinstance(self.alive_bonus, bool) or not isinstance(self.alive_bonus, (int, float)):
            raise ValueError(f"alive_bonus: a number, got {self.alive_bonus!r}")
        if not isinstance(self.normalize, bool):
            raise ValueError(f"normalize: true or false, got {self.normalize!r}")
        for name in ("algo_kwargs", "policy_kwargs", "reward"):
            if not isinstance(getattr(self, name), Mapping):
                raise ValueError(f"{name}: a mapping, got {getattr(self, name)!r}")
        if self.residual is not None and not isinstance(self.residual, Mapping):
            raise ValueError(f"residual: null or a mapping {{controller, variant, bound}}, got {self.residual!r}")
        from rise_formation_env.bench.evaluation import parse_seeds
        from rise_formation_env.learning.model_folders import OBSERVATION_TRANSFORMS
        from rise_formation_env.learning.residual import ResidualSpec

        if self.observation not in OBSERVATION_TRANSFORMS:
            raise ValueError(f"observation: one of {sorted(OBSERVATION_TRANSFORMS)}, got {self.observation!r}")
        if self.residual is not None:
            ResidualSpec.from_dict(self.residual)
        clash = sorted(set(parse_seeds(self.eval_seeds)) & set(self.train_seeds()))
        if clash:
            raise ValueError(f"eval_seeds: {clash} are training seeds ({self.train_seed_text()})")

    def train_seeds(self) -> range:
        """The reset seeds of the training batch (environment ``e``: ``start + e``)."""
        return training_script.train_seed_range(self.seed, self.num_envs)

    def train_seed_text(self) -> str:
        s = self.train_seeds()
        return (f"reset seeds {s.start}-{s.stop - 1} (environment e of the batch: {s.start} + e; auto-resets "
                f"continue each environment's key sequence); evaluation seeds {self.eval_seeds} never used")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "config") -> "TrainConfig":
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"{where}: unknown keys {unknown}; allowed: {names}")
        return cls(**dict(d))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("algo_kwargs", "policy_kwargs", "reward"):
            d[k] = dict(d[k])
        if d["residual"] is not None:
            d["residual"] = dict(d["residual"])
        return d


def load_config(path: str | None, overrides: Mapping[str, Any]) -> TrainConfig:
    """``TrainConfig`` from the YAML file ``path`` (or the defaults) with ``overrides`` on top
    (:func:`baselines.training_script.load_config`)."""
    return training_script.load_config(TrainConfig, path, overrides, script="train_sb3")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=None, help="YAML of TrainConfig keys (configs/train/*.yaml)")
    p.add_argument("--algo", dest="algorithm", default=None, choices=ALGOS)
    p.add_argument("--scenario", default=None, help="training scenario (default rl_followers)")
    p.add_argument("--eval-scenario", default=None, help="scenario the model is scored on (default rl_followers)")
    p.add_argument("--observation", default=None, help="network observation: raw or features")
    p.add_argument("--timesteps", type=int, default=None, help="training budget in agent-steps")
    p.add_argument("--num-envs", type=int, default=None, help="formations simulated in one batch")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--alive-bonus", type=float, default=None, help="reward added per training step")
    p.add_argument("--no-normalize", dest="normalize", action="store_const", const=False, default=None,
                   help="do not normalise observations/rewards")
    p.add_argument("--torch-threads", type=int, default=None, help="torch threads (default 1)")
    p.add_argument("--eval-seeds", default=None, help=f"evaluation seeds (default {DEFAULT_EVAL_SEEDS})")
    p.add_argument("--checkpoint-every", type=int, default=None, help="agent-steps between checkpoints")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="shorter evaluation episodes (smoke tests)")
    p.add_argument("--out", default="runs/sb3", help="model folder (meta.json, weights.safetensors, metrics)")
    p.add_argument("--work-dir", default=None,
                   help="SB3's model.zip and vecnormalize.pkl, checkpoints, TensorBoard events (default OUT/work)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _policy_kwargs(d: Mapping[str, Any]) -> dict:
    out = dict(d)
    if "activation_fn" in out:
        import torch

        acts = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}
        if out["activation_fn"] not in acts:
            raise SystemExit(f"train_sb3: policy_kwargs.activation_fn: one of {sorted(acts)}, "
                             f"got {out['activation_fn']!r}")
        out["activation_fn"] = acts[out["activation_fn"]]
    return out


def _schedule(key: str, value: Any) -> Any:
    """``{linear: x}`` -> SB3 schedule ``progress_remaining -> x * progress_remaining`` (decays to 0);
    anything else unchanged."""
    if not isinstance(value, Mapping):
        return value
    if set(value) != {"linear"} or isinstance(value["linear"], bool) or not isinstance(value["linear"], (int, float)):
        raise SystemExit(f"train_sb3: algo_kwargs.{key}: a number or {{linear: <initial value>}}, got {value!r}")
    x0 = float(value["linear"])
    return lambda progress_remaining: x0 * progress_remaining


def _have(*modules: str) -> bool:
    import importlib.util

    return all(importlib.util.find_spec(m) is not None for m in modules)


def _alive_bonus_class():
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class AliveBonus(VecEnvWrapper):
        """Adds a constant to every training reward (a training choice; evaluation uses Table II metrics)."""

        def __init__(self, venv, bonus: float):
            super().__init__(venv)
            self.bonus = bonus

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            return obs, rew + self.bonus, done, infos

    return AliveBonus


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    overrides = {k: getattr(args, k) for k in ("algorithm", "scenario", "eval_scenario", "observation", "timesteps",
                                                "num_envs", "seed", "alive_bonus", "normalize", "torch_threads",
                                                "eval_seeds", "checkpoint_every")}
    cfg = load_config(args.config, overrides)
    try:
        import stable_baselines3 as sb3
        import torch
        from stable_baselines3.common.callbacks import CheckpointCallback
        from stable_baselines3.common.logger import configure
        from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
    except ImportError as exc:  # pragma: no cover
        raise SystemExit(f"{exc}: pip install 'rise-formation-env[rl]'") from None

    from rise_formation_env.envs.vector import make_sb3_vec_env
    from rise_formation_env.learning.model_folders import (ObservationNormalizer, meta_for,
                                                           network_input_layout, observation_transform, write_meta,
                                                           write_network)
    from rise_formation_env.learning.networks import NetworkSpec, from_sb3
    from rise_formation_env.learning.residual import ResidualSpec, learner_vec_env

    torch.set_num_threads(cfg.torch_threads)
    out = args.out
    work = args.work_dir or os.path.join(out, "work")
    os.makedirs(out, exist_ok=True)
    os.makedirs(work, exist_ok=True)
    command = training_script.command_line("train_sb3.py", argv)

    env_over = {f"reward.{k}": v for k, v in cfg.reward.items()}
    base = make_sb3_vec_env(cfg.scenario, num_envs=cfg.num_envs, **env_over)
    inner = base.venv
    name = os.path.basename(os.path.normpath(out))
    spec = ResidualSpec.from_dict(cfg.residual) if cfg.residual is not None else None
    probe_meta = meta_for(inner, name=name, kind="residual" if spec else "sb3", algorithm=cfg.algorithm,
                          scenario=cfg.scenario, observation=cfg.observation, observation_dim=0, agent_steps=0,
                          train_wall_time_s=0.0)
    transform = observation_transform(inner, probe_meta)
    venv = learner_vec_env(base, transform, spec)
    venv.seed(cfg.train_seeds().start)
    if cfg.alive_bonus:
        venv = _alive_bonus_class()(venv, cfg.alive_bonus)
    venv = VecMonitor(venv)
    norm = None
    if cfg.normalize:
        venv = norm = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=float(
            cfg.algo_kwargs.get("gamma", 0.99)))

    algo_kwargs = {k: _schedule(k, v) for k, v in cfg.algo_kwargs.items()}
    if cfg.algorithm == "ppo":
        algo_kwargs.setdefault("n_steps", max(16, 2048 // venv.num_envs))
        algo_kwargs.setdefault("batch_size", max(16, algo_kwargs["n_steps"] * venv.num_envs // 8))
    cls = getattr(sb3, cfg.algorithm.upper())
    model = cls("MlpPolicy", venv, seed=cfg.seed, verbose=0, device="cpu",
                policy_kwargs=_policy_kwargs(cfg.policy_kwargs), **algo_kwargs)
    formats = ["csv"] + (["tensorboard"] if _have("tensorboard") else [])
    logger = configure(work, formats)
    model.set_logger(logger)
    every = cfg.checkpoint_every or max(1, cfg.timesteps // 10)
    callbacks = [CheckpointCallback(save_freq=max(1, every // venv.num_envs), save_path=os.path.join(work, "checkpoints"),
                                    name_prefix=name, save_vecnormalize=cfg.normalize)]
    progress = not args.no_progress and _have("tqdm", "rich")
    t0, c0 = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=cfg.timesteps, callback=callbacks, progress_bar=progress)
    train_s, train_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    logger.close()

    model.save(os.path.join(work, "model"))  # SB3's zip (pickles), for continuing training; not read by evaluation
    net_spec, tensors = from_sb3(model)
    net = net_spec.to_dict()
    if norm is not None:
        norm.save(os.path.join(work, "vecnormalize.pkl"))
        n = ObservationNormalizer.from_vecnormalize(norm)
        net["normalizer"] = {"mean": n.mean.tolist(), "var": n.var.tolist(), "clip": n.clip, "epsilon": n.epsilon}
    net["input_layout"] = network_input_layout(cfg.observation, inner, transform) + (
        [("reference_command", 2)] if spec is not None else [])
    net_spec = write_network(out, NetworkSpec.from_dict(net), tensors)
    for old in ("model.zip", "normalizer.npz"):  # an older run's files in the same folder
        if os.path.exists(os.path.join(out, old)):
            os.remove(os.path.join(out, old))
    if os.path.exists(os.path.join(work, "progress.csv")):
        shutil.copyfile(os.path.join(work, "progress.csv"), os.path.join(out, "progress.csv"))
    # the network acts in the env's action space: [-1, 1] under action.normalize (the loader maps it once)
    extra = {"config": cfg.to_dict(), "action_scale": [float(x) for x in inner.action_map.high],
             "action_normalized": bool(inner.action_map.normalized),
             "eval_seeds": cfg.eval_seeds, "train_cpu_time_s": train_cpu_s,
             "machine": training_script.machine_text()}
    if spec is not None:
        extra["residual"] = spec.to_dict()
    write_meta(out, meta_for(
        inner, name=name, kind="residual" if spec else "sb3", algorithm=cfg.algorithm, scenario=cfg.scenario,
        observation=cfg.observation, observation_dim=int(venv.observation_space.shape[0]),
        agent_steps=int(model.num_timesteps), train_wall_time_s=train_s, train_seeds=cfg.train_seed_text(),
        command=command, extra=extra, network=net_spec, shared_policy=True,
        **training_script.replicate_fields(name, cfg.seed)))
    venv.close()

    _, metrics = training_script.evaluate_folder(out, cfg.eval_scenario, cfg.eval_seeds,
                                                 max_cycles=args.eval_max_cycles)
    print(f"trained {model.num_timesteps} agent-steps in {train_s:.1f} s; wrote {out}/meta.json, "
          f"{net_spec.weights}, metrics.json")
    return metrics


if __name__ == "__main__":
    main()
