"""Train RLlib PPO on the formation's followers and score it on Table II.

The env is RLlib's ``ParallelPettingZooEnv`` wrapper over
``rise_formation_env.parallel_env(scenario)`` (default ``rl_followers``: the
agents are F1..F5, commanding ``(v_c, omega_c)`` at 50 Hz in the normalised box
``[-1, 1]^2`` of ``action.normalize``; the leader is driven by the scenario's
reference controller inside the env), registered with
``ray.tune.registry.register_env`` as :data:`ENV_NAME`. One shared policy
(``follower``) drives every follower (parameter sharing: all agents map to it).
RLlib's new API stack (Ray 2.60: ``PPOConfig().environment(...).multi_agent(...)
.env_runners(...)``, RLModule + Learner).

What makes it learn (the recipe of the SB3 from-scratch PPO, ported; the defaults):

* ``--observation features``: the rotation-invariant features of
  :mod:`rise_formation_env.learning.features` (``FeatureParallelEnv`` in the env creator);
* observation normalisation: :class:`SharedObsNormalizer`, an env-to-module connector with
  running mean/variance pooled over all followers (RLlib's ``MeanStdFilter`` keeps one per
  agent ID); its statistics go to the model folder's ``network.normalizer``;
* ``--log-std-init -1``: the Gaussian starts at std ``e^-1`` in the normalised action box
  (RLlib's module starts near std 1, which saturates the commands);
* ``--alive-bonus 1`` added to every training reward (the env's reward is a penalty), and
  ``--reward-scale 0.1`` (SB3 normalises the reward by the running spread of the return);
* gamma 0.98, GAE lambda 0.95, 2048 env steps (10,240 agent-steps) per iteration, minibatches
  of 1280 agent-steps, 5 epochs, lr 3e-4 (``--lr-decay``: linear to 0), no value-loss
  clipping and no KL penalty (as SB3);
* ``--env-runners 0 --envs-per-runner 8``: the driver samples 8 envs itself; on a 2-core
  machine Ray workers only add processes.

After training, the policy's actor is written as a model folder: ``OUT/meta.json``
(kind ``rllib``, :mod:`rise_formation_env.learning.model_folders`, with the network's
architecture and normaliser) and ``OUT/weights.safetensors`` (tensors only: the folder opens without
Ray or unpickling, :func:`rise_formation_env.learning.networks.from_rllib_ppo`); RLlib's
own algorithm checkpoint (pickles, for continuing training with RLlib) goes to
``--work-dir`` (default ``OUT/work``). The learning curve goes to ``OUT/train_history.json``
(and ``OUT/progress.csv`` in SB3's columns; ``baselines/rllib_curve.py`` plots it). The policy is
evaluated with the same ``rise_formation_env.evaluate`` and metrics as the reference controllers
(``rise_formation_env.learning.model_folders.load_policy(OUT)``: the RLModule's
deterministic action, mapped to the action bounds as RLlib's env runners map it)::

    python baselines/train_rllib.py --iterations 130 --lr-decay --out runs/rllib_ppo  # the shipped rllib_ppo
    python baselines/train_rllib.py --iterations 200 --env-runners 8 --address auto --out runs/rllib  # cluster

Needs the ``ray`` extra (``pip install "rise-formation-env[ray]"``, torch installed first).
Training seeds: RLlib seeds each env's first reset with ``--seed`` + env-runner index + env
index, later episodes continue each env's generator; evaluation seeds default to ``100-104``,
which must lie apart (checked).
"""

from __future__ import annotations

import argparse
import json
import math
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


class RewardShaping:
    """A PettingZoo ``ParallelEnv`` wrapper: every agent's reward becomes ``scale * (reward + bonus)``.

    The training-time shaping of the SB3 recipe: ``bonus`` is its ``alive_bonus`` (the env's
    reward is a penalty, formation error and collisions, so without it ending an episode early
    pays); ``scale`` stands in for SB3's reward normalisation (``VecNormalize(norm_reward=True)``)
    and keeps the critic's targets O(1). Everything else is the wrapped env's (attribute access
    is forwarded)."""

    def __init__(self, env: Any, bonus: float = 0.0, scale: float = 1.0):
        self.env = env
        self.bonus = float(bonus)
        self.scale = float(scale)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, seed: int | None = None, options: dict | None = None):
        return self.env.reset(seed=seed, options=options)

    def step(self, actions: dict):
        obs, rew, term, trunc, infos = self.env.step(actions)
        return obs, {a: self.scale * (float(r) + self.bonus) for a, r in rew.items()}, term, trunc, infos

    def observation_space(self, agent: str):
        return self.env.observation_space(agent)

    def action_space(self, agent: str):
        return self.env.action_space(agent)

    def close(self) -> None:
        self.env.close()


ENV_CONFIG_KEYS = ("alive_bonus", "observation", "overrides", "reward_scale", "scenario")


def make_env(env_config: Mapping[str, Any] | None = None) -> Any:
    """RLlib's ``ParallelPettingZooEnv`` over ``rise_formation_env.parallel_env``.

    ``env_config``: ``scenario`` (default ``rl_followers``), ``overrides`` (env overrides),
    ``observation`` (``"raw"``, default, or ``"features"``: the rotation-invariant features of
    :mod:`rise_formation_env.learning.features`, :class:`~rise_formation_env.learning.features.FeatureParallelEnv`)
    ``alive_bonus`` (default 0) and ``reward_scale`` (default 1): the training reward
    ``reward_scale * (reward + alive_bonus)`` (:class:`RewardShaping`; the defaults: the env's own).
    """
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import rise_formation_env as rfe

    cfg = dict(env_config or {})
    unknown = sorted(set(cfg) - set(ENV_CONFIG_KEYS))
    if unknown:
        raise ValueError(f"env_config: unknown key(s) {unknown}; allowed: {list(ENV_CONFIG_KEYS)}")
    observation = cfg.get("observation", "raw")
    if observation not in ("raw", "features"):
        raise ValueError(f"env_config: observation: 'raw' or 'features', got {observation!r}")
    env = rfe.parallel_env(cfg.get("scenario", "rl_followers"), **dict(cfg.get("overrides") or {}))
    if observation == "features":
        from rise_formation_env.learning.features import FeatureParallelEnv

        env = FeatureParallelEnv(env)
    bonus, scale = cfg.get("alive_bonus", 0.0), cfg.get("reward_scale", 1.0)
    for key, v in (("alive_bonus", bonus), ("reward_scale", scale)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"env_config: {key}: a finite number, got {v!r}")
    if not scale > 0:
        raise ValueError(f"env_config: reward_scale: > 0, got {scale!r}")
    if bonus or scale != 1.0:
        env = RewardShaping(env, bonus, scale)
    return ParallelPettingZooEnv(env)


def _shared_normalizer_class() -> type:
    """:class:`SharedObsNormalizer`, built on first use (RLlib is imported only then)."""
    global _SHARED_NORMALIZER
    if _SHARED_NORMALIZER is not None:
        return _SHARED_NORMALIZER
    import numpy as np
    from ray.rllib.connectors.connector_v2 import ConnectorV2

    def combine(a: tuple, b: tuple) -> tuple:
        """Chan et al.'s parallel update of ``(count, mean, m2)`` running moments."""
        na, ma, sa = a
        nb, mb, sb = b
        n = na + nb
        if n == 0:
            return a
        d = mb - ma
        return n, ma + d * (nb / n), sa + sb + d * d * (na * nb / n)

    class SharedObsNormalizer(ConnectorV2):
        """Observation normalisation shared by every agent of a parameter-shared policy.

        ``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)`` with running statistics over
        all agents' observations, the formula of SB3's ``VecNormalize`` and of the model
        folder's ``network.normalizer`` (so that evaluation reproduces it from ``meta.json``).
        RLlib's own ``MeanStdFilter`` keeps one statistic per agent ID, which would hide each
        follower's slot (the desired ``L_d, Psi_d`` are constant per agent) and could not be
        stored as one normaliser. Like it, this connector rewrites the episodes' last
        observations, so the learner trains on what the module acted on.

        State: ``count, mean, m2`` (the totals) and ``delta`` (what this env runner saw since
        the last synchronisation): ``merge_states`` adds the remote runners' deltas.
        """

        def __init__(self, *args: Any, clip: float = 10.0, epsilon: float = 1e-8, update_stats: bool = True,
                     **kwargs: Any):
            super().__init__(*args, **kwargs)
            self.clip = float(clip)
            self.epsilon = float(epsilon)
            self.update_stats = bool(update_stats)
            self._total: tuple | None = None
            self._delta: tuple | None = None

        def _zero(self, dim: int) -> tuple:
            return 0.0, np.zeros(dim), np.zeros(dim)

        def _ensure(self, dim: int) -> None:
            if self._total is None:
                self._total, self._delta = self._zero(dim), self._zero(dim)

        def recompute_output_observation_space(self, input_observation_space: Any, input_action_space: Any) -> Any:
            import gymnasium as gym

            def box(s: Any) -> Any:
                return gym.spaces.Box(-self.clip, self.clip, s.shape, s.dtype)

            if isinstance(input_observation_space, gym.spaces.Dict):  # multi-agent: one Box per agent
                return gym.spaces.Dict({k: box(s) for k, s in input_observation_space.spaces.items()})
            return box(input_observation_space)

        def statistics(self) -> dict:
            """``{mean, var, clip, epsilon, count}`` (``var``: the population variance)."""
            n, mean, m2 = self._total
            return {"mean": mean.copy(), "var": m2 / max(n, 1.0), "clip": self.clip, "epsilon": self.epsilon,
                    "count": n}

        def update(self, x: Any) -> None:
            """Add the rows of ``x`` ``(N, F)`` to the statistics (and to this runner's delta)."""
            x = np.asarray(x, np.float64)
            self._ensure(x.shape[-1])
            m = x.mean(axis=0)
            part = (float(len(x)), m, ((x - m) ** 2).sum(axis=0))
            self._total = combine(self._total, part)
            self._delta = combine(self._delta, part)

        def normalize(self, x: Any) -> Any:
            n, mean, m2 = self._total
            return np.clip((x - mean) / np.sqrt(m2 / max(n, 1.0) + self.epsilon), -self.clip, self.clip)

        def __call__(self, *, rl_module: Any, batch: Any, episodes: Any, explore: Any = None,
                     shared_data: Any = None, **kwargs: Any) -> Any:
            eps = list(self.single_agent_episode_iterator(episodes))
            if not eps:
                return batch
            obs = [np.asarray(e.get_observations(indices=-1), np.float64) for e in eps]
            x = np.stack(obs)
            if self.update_stats:
                self.update(x)
            self._ensure(x.shape[-1])
            y = self.normalize(x)
            for e, row, o in zip(eps, y, obs):
                e.set_observations(at_indices=-1, new_data=row.astype(o.dtype))
                e.observation_space = self.observation_space[e.agent_id] \
                    if hasattr(self.observation_space, "spaces") else self.observation_space
            return batch

        def get_state(self, components: Any = None, *, not_components: Any = None, **kwargs: Any) -> dict:
            if self._total is None:
                return {}
            pack = lambda t: {"count": t[0], "mean": t[1].tolist(), "m2": t[2].tolist()}  # noqa: E731
            return {"total": pack(self._total), "delta": pack(self._delta)}

        @staticmethod
        def _unpack(d: Mapping[str, Any]) -> tuple:
            return float(d["count"]), np.asarray(d["mean"], np.float64), np.asarray(d["m2"], np.float64)

        def set_state(self, state: Mapping[str, Any]) -> None:
            if not state:
                return
            self._total = self._unpack(state["total"])
            self._delta = self._zero(len(self._total[1]))

        def merge_states(self, states: list) -> dict:
            states = [s for s in states if s]
            if not states:
                return self.get_state()
            if self._total is None:
                self._total = self._unpack(states[0]["total"])
                self._delta = self._zero(len(self._total[1]))
                states = states[1:]
            for s in states:
                self._total = combine(self._total, self._unpack(s["delta"]))
            self._delta = self._zero(len(self._total[1]))
            return self.get_state()

        def reset_state(self) -> None:
            self._total = self._delta = None

    _SHARED_NORMALIZER = SharedObsNormalizer
    return SharedObsNormalizer


_SHARED_NORMALIZER: type | None = None


def _obs_normalizer_connector(env: Any = None, spaces: Any = None, device: Any = None) -> Any:
    return _shared_normalizer_class()()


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
               lr: float = 3e-4, lr_decay_steps: int | None = None, gamma: float = 0.99, lam: float = 0.95,
               hidden: tuple[int, ...] = (64, 64), observation: str = "raw", normalize_obs: bool = False,
               alive_bonus: float = 0.0, reward_scale: float = 1.0, seed: int = 0) -> Any:
    """The PPO configuration: one shared follower policy, ``env_runners`` Ray workers (0: sample in the driver).

    ``train_batch``: env steps per iteration (each gives one agent-step per follower);
    ``minibatch``: agent-steps per SGD minibatch; ``lr_decay_steps``: the learning rate falls
    linearly from ``lr`` to 0 over that many env steps (RLlib's ``[[t, lr], ...]`` schedule;
    ``None``: constant); ``observation``/``alive_bonus``/``reward_scale``: of :func:`make_env`;
    ``normalize_obs``: :class:`SharedObsNormalizer` as the env-to-module connector.
    The value loss is not clipped (RLlib's default ``vf_clip_param=10`` would stop the critic
    learning returns of O(1 / (1 - gamma)) = 50 with the alive bonus) and there is no KL
    penalty, as in SB3's PPO.
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    register()
    fragment = max(1, train_batch // (max(1, env_runners) * max(1, envs_per_runner)))
    if not isinstance(scenario, str) or scenario.endswith((".yaml", ".yml")) or os.sep in scenario:
        # a file of one's own travels as its loaded config: the env runners may start in another
        # folder (or on another machine) where the path does not resolve
        from rise_formation_env.sim.config import load_scenario, to_dict

        scenario = to_dict(load_scenario(scenario))
    env_config = {"scenario": scenario, "overrides": dict(overrides or {}), "observation": observation,
                  "alive_bonus": float(alive_bonus), "reward_scale": float(reward_scale)}
    lr_value: Any = lr if not lr_decay_steps else [[0, lr], [int(lr_decay_steps), 0.0]]
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config, normalize_actions=True, clip_actions=False)
        .multi_agent(policies={POLICY_ID}, policy_mapping_fn=_map_to_follower)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            POLICY_ID: RLModuleSpec(model_config={"fcnet_hiddens": list(hidden), "fcnet_activation": "tanh",
                                                  "vf_share_layers": False})}))
        .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=envs_per_runner,
                     rollout_fragment_length=fragment, num_cpus_per_env_runner=1,
                     env_to_module_connector=_obs_normalizer_connector if normalize_obs else None)
        .learners(num_learners=0)
        .training(train_batch_size_per_learner=train_batch, minibatch_size=minibatch, num_epochs=epochs,
                  lr=lr_value, gamma=gamma, lambda_=lam, vf_clip_param=float("inf"), use_kl_loss=False,
                  entropy_coeff=0.0, clip_param=0.2)
        .debugging(seed=seed)
    )


def set_initial_log_std(algo: Any, log_std: float) -> None:
    """Start the policy's Gaussian at ``std = exp(log_std)`` whatever the observation (SB3's ``log_std_init``).

    RLlib's default PPO head outputs ``(mean, log_std)``; its log-std rows get zero weights
    and bias ``log_std`` in the learner's module, then the env runners get the weights.
    """
    import torch

    def edit(learner: Any) -> None:
        module = learner.module[POLICY_ID]
        last = [m for m in module.pi.net.mlp if hasattr(m, "out_features")][-1]
        a = last.out_features // 2
        with torch.no_grad():
            last.weight[a:].zero_()
            last.bias[a:].fill_(float(log_std))

    algo.learner_group.foreach_learner(edit)
    algo.env_runner_group.sync_weights(from_worker_or_learner_group=algo.learner_group, inference_only=True)


def obs_normalizer_statistics(algo: Any) -> dict | None:
    """The :class:`SharedObsNormalizer` statistics of the local env runner (after the last sync), or ``None``."""
    runner = algo.env_runner_group.local_env_runner
    if runner is None:
        return None
    for piece in getattr(runner._env_to_module, "connectors", []):
        if type(piece).__name__ == "SharedObsNormalizer" and piece._total is not None:
            return piece.statistics()
    return None


def _parse_hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(x) for x in text.split(","))
    except ValueError:
        sizes = ()
    if not sizes or any(n < 1 for n in sizes):
        raise argparse.ArgumentTypeError(f"--hidden: comma-separated layer widths >= 1, e.g. 64,64; got {text!r}")
    return sizes


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="rl_followers", help="scenario name or YAML path (default: rl_followers)")
    p.add_argument("--iterations", type=int, default=20, help="PPO training iterations")
    p.add_argument("--env-runners", type=int, default=0,
                   help="env runners (Ray workers; default 0 = sample in the driver, best on few cores)")
    p.add_argument("--envs-per-runner", type=int, default=8)
    p.add_argument("--train-batch", type=int, default=2048, help="env steps per iteration (x 5 followers = agent-steps)")
    p.add_argument("--minibatch", type=int, default=1280, help="agent-steps per SGD minibatch")
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--lr-decay", action="store_true", help="decay the learning rate linearly to 0 over the run")
    p.add_argument("--gamma", type=float, default=0.98)
    p.add_argument("--lam", type=float, default=0.95, help="GAE lambda")
    p.add_argument("--hidden", type=_parse_hidden, default=(64, 64), help="hidden widths (default 64,64; tanh)")
    p.add_argument("--log-std-init", type=float, default=-1.0,
                   help="initial log-std of the Gaussian in the normalised action space (RLlib's own start: 0)")
    p.add_argument("--observation", choices=("raw", "features"), default="features",
                   help="network input: the raw observation or rise_formation_env.learning.features (default)")
    p.add_argument("--no-normalize-obs", dest="normalize_obs", action="store_false",
                   help="no running observation normalisation (default: on, stored in meta.json)")
    p.add_argument("--alive-bonus", type=float, default=1.0, help="added to every training reward (default 1)")
    p.add_argument("--reward-scale", type=float, default=0.1,
                   help="training reward = scale * (reward + alive bonus) (default 0.1; SB3 normalises instead)")
    p.add_argument("--max-cycles", type=int, default=None, help="shorter training episodes (env steps)")
    p.add_argument("--seed", type=int, default=0,
                   help="RLlib's seed: torch, and the envs' first reset (seed + env-runner index + env index)")
    p.add_argument("--eval-seeds", default="100-104", help="evaluation seeds (default 100-104)")
    p.add_argument("--eval-max-cycles", type=int, default=None, help="shorter evaluation episodes (env steps)")
    p.add_argument("--address", default=None, help="Ray cluster address (default: a local Ray instance)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: all)")
    p.add_argument("--out", default="runs/rllib", help="model folder (meta.json, weights.safetensors, eval.json)")
    p.add_argument("--work-dir", default=None, help="RLlib's algorithm checkpoint (default OUT/work)")
    p.add_argument("--quiet", action="store_true")
    return p


def write_progress_csv(path: str, history: list[dict], n_agents: int) -> None:
    """The learning curve in SB3's ``progress.csv`` columns (what the leaderboard's figure reads):
    ``rollout/ep_rew_mean`` is the training episode return per follower (RLlib's sum over the
    followers / ``n_agents``, alive bonus included), ``time/total_timesteps`` the agent-steps."""
    import csv

    cols = ["time/total_timesteps", "rollout/ep_rew_mean", "rollout/ep_len_mean", "time/time_elapsed",
            "time/iterations"]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in history:
            ret = r.get("episode_return_mean")
            w.writerow([r["agent_steps"], "" if ret is None else ret / n_agents,
                        "" if r.get("episode_len_mean") is None else r["episode_len_mean"],
                        round(r["wall_s"], 3), r["iteration"]])


def _finite_or_none(x: Any) -> float | None:
    """``x`` as a float, or ``None`` when RLlib reports nothing (no episode finished yet: NaN)."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _cpu_seconds() -> float:
    """CPU seconds (user + system) of this process and its waited-for children."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def train(args: argparse.Namespace, command: str = "") -> dict[str, Any]:
    """Train, save the checkpoint and meta.json into ``args.out``, evaluate; returns a summary dict."""
    from rise_formation_env.bench.sweep import require_extra

    ray = require_extra("ray", "ray", "baselines/train_rllib.py")
    require_extra("ray.rllib", "ray", "baselines/train_rllib.py")
    torch = require_extra("torch", "rl", "baselines/train_rllib.py (RLlib's PPO learner is torch)")

    import rise_formation_env as rfe
    from rise_formation_env.learning import model_folders as learned
    from rise_formation_env.learning import networks

    from rise_formation_env.bench.evaluation import parse_seeds

    first_resets = range(args.seed, args.seed + max(1, args.env_runners) + args.envs_per_runner)
    clash = sorted(set(parse_seeds(args.eval_seeds)) & set(first_resets))
    if clash:
        raise ValueError(f"--eval-seeds: {clash} seed the envs' first training resets (--seed {args.seed}: "
                         f"{first_resets.start}-{first_resets.stop - 1}); choose seeds apart")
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
    hidden = tuple(args.hidden)
    try:
        config = ppo_config(args.scenario, overrides, env_runners=args.env_runners,
                            envs_per_runner=args.envs_per_runner, train_batch=args.train_batch,
                            minibatch=args.minibatch, epochs=args.epochs, lr=args.lr,
                            lr_decay_steps=args.iterations * args.train_batch if args.lr_decay else None,
                            gamma=args.gamma, lam=args.lam, hidden=hidden, observation=args.observation,
                            normalize_obs=args.normalize_obs, alive_bonus=args.alive_bonus,
                            reward_scale=args.reward_scale, seed=args.seed)
        algo = config.build_algo()
        if args.log_std_init is not None:
            set_initial_log_std(algo, args.log_std_init)
        t0, c0 = time.perf_counter(), _cpu_seconds()
        history = []
        for it in range(1, args.iterations + 1):
            r = algo.train()
            er = r.get("env_runners", {})
            row = {"iteration": it, "episode_return_mean": _finite_or_none(er.get("episode_return_mean")),
                   "episode_len_mean": _finite_or_none(er.get("episode_len_mean")),
                   "agent_steps": _agent_steps(r, n_agents), "wall_s": time.perf_counter() - t0,
                   "cpu_s": _cpu_seconds() - c0}
            history.append(row)
            if not args.quiet:
                ret, ln = row["episode_return_mean"], row["episode_len_mean"]
                print(f"iteration {it:4d}  return {ret if ret is None else round(ret, 2)}  "
                      f"length {ln if ln is None else round(ln)}  agent-steps {row['agent_steps']}  "
                      f"{row['wall_s']:.0f} s wall  {row['cpu_s']:.0f} s CPU", flush=True)
        wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
        ckpt = os.path.join(os.path.abspath(args.work_dir) if args.work_dir else os.path.join(out, "work"),
                            "checkpoint")
        algo.save_to_path(ckpt)  # RLlib's pickles, for continuing training; not read by evaluation
        net_spec, tensors = networks.from_rllib_ppo(algo.get_module(POLICY_ID))
        stats = obs_normalizer_statistics(algo) if args.normalize_obs else None
        if args.normalize_obs and stats is None:
            raise RuntimeError("the observation normaliser's statistics were not found on the local env runner")
        algo.stop()
    finally:
        if started:
            ray.shutdown()
    env = rfe.parallel_env(args.scenario, **overrides)
    raw_dim = int(env.observation_space(env.possible_agents[0]).shape[0])
    from rise_formation_env.learning.features import FEATURE_DIM

    obs_dim = FEATURE_DIM if args.observation == "features" else raw_dim
    net = net_spec.to_dict()
    net["input_layout"] = learned.network_input_layout(args.observation, env)
    if stats is not None:
        net["normalizer"] = {k: stats[k] for k in ("mean", "var", "clip", "epsilon")}
    net_spec = learned.write_network(out, networks.NetworkSpec.from_dict(net), tensors)
    meta = learned.meta_for(
        env, name=os.path.basename(out.rstrip(os.sep)) or "rllib", kind="rllib", algorithm="ppo",
        scenario=str(args.scenario), observation=args.observation, observation_dim=obs_dim,
        agent_steps=int(history[-1]["agent_steps"]) if history else 0, train_wall_time_s=wall,
        train_seeds=(f"RLlib seed {args.seed}: reset seeds {first_resets.start}-{first_resets.stop - 1} (each env's "
                     f"first reset seeded {args.seed} + env-runner index + env index, {args.envs_per_runner} envs "
                     f"per runner; later episodes continue each env's generator); evaluation seeds "
                     f"{args.eval_seeds} never used"),
        command=command, network=net_spec, shared_policy=True,
        **training_script.replicate_fields(os.path.basename(out.rstrip(os.sep)), args.seed),
        extra={"policy_id": POLICY_ID, "normalize_actions": True, "clip_actions": False,
               "action_normalized": True,  # RLlib's normalize_actions, or the env's action.normalize
               "action_high": [float(x) for x in env.action_map.high],
               "iterations": args.iterations, "env_runners": args.env_runners,
               "envs_per_runner": args.envs_per_runner, "train_batch": args.train_batch,
               "minibatch": args.minibatch, "epochs": args.epochs, "lr": args.lr, "lr_decay": bool(args.lr_decay),
               "gamma": args.gamma, "lambda": args.lam, "hidden": list(hidden), "log_std_init": args.log_std_init,
               "normalize_obs": bool(args.normalize_obs), "alive_bonus": args.alive_bonus,
               "reward_scale": args.reward_scale,
               "obs_normalizer_count": None if stats is None else stats["count"],
               "max_cycles": args.max_cycles, "train_cpu_time_s": cpu,
               "cpu_time_note": "CPU seconds of the driver process (it samples and learns with --env-runners 0) "
                                "and its waited-for children; Ray's own service processes are not counted",
               "machine": training_script.machine_text(), "ray_version": ray.__version__,
               "torch_version": torch.__version__})
    env.close()
    learned.write_meta(out, meta)
    res, _ = training_script.evaluate_folder(
        out, args.scenario, args.eval_seeds, max_cycles=args.eval_max_cycles, metrics_file="eval.json",
        keep_histories=False, show=not args.quiet,
        title=f"RLlib PPO ({args.iterations} iterations) on {args.scenario}, seeds {args.eval_seeds}")
    with open(os.path.join(out, "train_history.json"), "w", encoding="utf-8") as fh:
        json.dump(history, fh, indent=1)
    write_progress_csv(os.path.join(out, "progress.csv"), history, n_agents)
    if not args.quiet:
        print(f"wrote {out}/meta.json, {out}/{net_spec.weights}, {out}/eval.json; RLlib checkpoint {ckpt}")
    return {"out": out, "history": history, "result": res, "meta": meta}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    train(args, command=training_script.command_line("train_rllib.py", argv))
    return 0


if __name__ == "__main__":
    sys.exit(main())
