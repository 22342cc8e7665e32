"""Behaviour cloning of a reference controller: expert rollouts -> torch MLP -> a model folder.

The expert (``nn_rise/stabilised_high_gain`` by default) is rolled out on the
training scenario, one episode per training seed, in the batched env
(:func:`rise_formation_env.learning.imitation.collect_expert`; optionally with
exploration noise on the executed command, DART, the labels staying the
expert's). An MLP regresses the expert's command, scaled to ``[-1, 1]`` by the
action bound, on the normalised network observation. The folder
(``meta.json`` of kind ``bc`` with the MLP's architecture and observation
normaliser, ``weights.safetensors``, ``progress.csv``) is then scored through ``learned.load_policy`` on the
evaluation seeds (``metrics.json``). Training seeds are
``TRAIN_SEED_BASE + 1000 * seed + n`` (as for ``train_sb3.py``), never the
evaluation seeds.

Example (about a minute on 2 cores)::

    python baselines/train_bc.py --config configs/train/bc.yaml --out baselines/models/bc
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import os
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import training_script  # noqa: E402
from baselines.training_script import DEFAULT_EVAL_SEEDS, TRAIN_SEED_BASE  # noqa: E402


@dataclass(frozen=True)
class BCConfig:
    """One behaviour-cloning run (the keys of ``configs/train/bc.yaml``).

    Attributes:
        scenario: scenario the expert is rolled out on; ``eval_scenario``: the one scored.
        observation: network observation (``learned.OBSERVATION_TRANSFORMS``).
        expert: ``{controller, variant}`` of the reference controller imitated.
        episodes: expert rollouts (each gives ``n_agents * max_cycles`` samples), >= 1.
        action_noise: ``[σ_1, σ_2]`` >= 0, exploration noise on the executed command, in the action
            mode's physical units (``[σ_v, σ_ω]`` m/s, rad/s; torque mode ``[σ_τR, σ_τL]`` N m).
        seed: run seed in ``[0, 999]`` (rollout seeds, noise, network initialisation).
        hidden, activation: the MLP.
        epochs, batch_size, learning_rate: Adam on the mean squared error.
        torch_threads: ``torch.set_num_threads`` (default 1, see train_sb3.py).
        eval_seeds: evaluation seeds (never training seeds).
    """

    scenario: str = "rl_followers"
    eval_scenario: str = "rl_followers"
    observation: str = "raw"
    expert: Mapping[str, str] = field(default_factory=lambda: {"controller": "nn_rise",
                                                               "variant": "stabilised_high_gain"})
    episodes: int = 16
    action_noise: Sequence[float] = (0.0, 0.0)
    seed: int = 0
    hidden: Sequence[int] = (64, 64)
    activation: str = "tanh"
    epochs: int = 20
    batch_size: int = 1024
    learning_rate: float = 1e-3
    torch_threads: int = 1
    eval_seeds: str = DEFAULT_EVAL_SEEDS

    def __post_init__(self) -> None:
        from rise_formation_env import controllers
        from rise_formation_env.bench.evaluation import parse_seeds
        from rise_formation_env.learning.model_folders import OBSERVATION_TRANSFORMS

        training_script.check_run_counts(self, {"episodes": 1, "epochs": 1, "batch_size": 1, "torch_threads": 1},
                                         runs="episodes")
        if self.observation not in OBSERVATION_TRANSFORMS:
            raise ValueError(f"observation: one of {sorted(OBSERVATION_TRANSFORMS)}, got {self.observation!r}")
        if not isinstance(self.expert, Mapping) or set(self.expert) != {"controller", "variant"}:
            raise ValueError(f"expert: {{controller, variant}}, got {self.expert!r}")
        avail = controllers.available()
        if self.expert["controller"] not in avail or self.expert["variant"] not in avail[self.expert["controller"]]:
            raise ValueError(f"expert: a controller/variant of {avail}, got {dict(self.expert)}")
        if len(self.action_noise) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0
                                              for x in self.action_noise):
            raise ValueError(f"action_noise: two numbers >= 0 (the action mode's units), got {self.action_noise!r}")
        if not self.hidden or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(f"hidden: a list of layer sizes >= 1, got {self.hidden!r}")
        if self.activation not in ("tanh", "relu"):
            raise ValueError(f"activation: tanh or relu, got {self.activation!r}")
        if not isinstance(self.learning_rate, (int, float)) or not self.learning_rate > 0:
            raise ValueError(f"learning_rate: > 0, got {self.learning_rate!r}")
        clash = sorted(set(parse_seeds(self.eval_seeds)) & set(self.train_seeds()))
        if clash:
            raise ValueError(f"eval_seeds: {clash} are training seeds")

    def train_seeds(self) -> list[int]:
        return list(training_script.train_seed_range(self.seed, self.episodes))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["expert"], d["action_noise"], d["hidden"] = dict(self.expert), list(self.action_noise), list(self.hidden)
        return d


def load_config(path: str | None, overrides: Mapping[str, Any]) -> BCConfig:
    """``BCConfig`` from the YAML file ``path`` (or the defaults) with ``overrides`` on top
    (:func:`baselines.training_script.load_config`)."""
    return training_script.load_config(BCConfig, path, overrides, script="train_bc")


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=None, help="YAML of BCConfig keys (configs/train/bc.yaml)")
    p.add_argument("--episodes", type=int, default=None, help="expert rollouts")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--observation", default=None, help="network observation: raw or features")
    p.add_argument("--eval-seeds", default=None, help=f"evaluation seeds (default {DEFAULT_EVAL_SEEDS})")
    p.add_argument("--max-cycles", type=int, default=None, help="shorter rollouts and evaluation (smoke tests)")
    p.add_argument("--out", default="runs/bc", help="model folder")
    args = p.parse_args(argv)
    cfg = load_config(args.config, {"episodes": args.episodes, "epochs": args.epochs, "seed": args.seed,
                                    "observation": args.observation, "eval_seeds": args.eval_seeds})
    from rise_formation_env.envs import vector
    from rise_formation_env.learning.imitation import collect_expert, train_bc
    from rise_formation_env.learning.model_folders import ObservationNormalizer, meta_for, \
        network_input_layout, observation_transform, write_meta, write_network
    from rise_formation_env.learning.networks import NetworkSpec, from_torch_sequential

    try:
        import torch
    except ImportError:
        raise SystemExit('train_bc: needs torch: pip install "rise-formation-env[rl]"') from None
    torch.set_num_threads(cfg.torch_threads)
    out = args.out
    os.makedirs(out, exist_ok=True)
    command = training_script.command_line("train_bc.py", argv)
    over = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    name = os.path.basename(os.path.normpath(out))

    t0, c0 = time.perf_counter(), time.process_time()
    demos = collect_expert(cfg.scenario, cfg.expert["controller"], cfg.expert["variant"], cfg.train_seeds(),
                           cfg.action_noise, noise_seed=TRAIN_SEED_BASE + cfg.seed, **over)
    t_collect = time.perf_counter() - t0
    probe = vector.make(cfg.scenario, num_envs=1, **over)
    probe_meta = meta_for(probe, name=name, kind="bc", algorithm="bc", scenario=cfg.scenario,
                          observation=cfg.observation, observation_dim=0, agent_steps=0, train_wall_time_s=0.0)
    transform = observation_transform(probe, probe_meta)
    raw, Y = demos.pairs()
    X = transform(raw)
    norm = ObservationNormalizer(X.mean(axis=0), X.var(axis=0))
    high = demos.action_high
    rows: list[tuple[int, int, float, float]] = []

    def log(ep: int, loss: float) -> None:
        rows.append((ep + 1, int(len(X)), loss, time.perf_counter() - t0))

    net = train_bc(norm(X), Y / high, cfg.hidden, cfg.activation, cfg.epochs, cfg.batch_size, cfg.learning_rate,
                   seed=cfg.seed, log=log)
    train_s, train_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    sizes, act, tensors = from_torch_sequential(list(net)[:-1], list(net)[-1], where="bc MLP")
    net_spec = write_network(out, NetworkSpec(
        tuple(sizes), act, "none", source="bc", input_layout=tuple(network_input_layout(cfg.observation, probe)),
        normalizer={"mean": norm.mean.tolist(), "var": norm.var.tolist(), "clip": norm.clip,
                    "epsilon": norm.epsilon}), tensors)
    for old in ("model.pt", "normalizer.npz"):  # an older run's files in the same folder
        if os.path.exists(os.path.join(out, old)):
            os.remove(os.path.join(out, old))
    with open(os.path.join(out, "progress.csv"), "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["epoch", "samples", "train/loss", "time/time_elapsed"])
        w.writerows(rows)
    s = cfg.train_seeds()
    agent_steps = int(demos.lengths.sum()) * len(demos.agents)
    write_meta(out, meta_for(
        probe, name=name, kind="bc", algorithm="bc", scenario=cfg.scenario, observation=cfg.observation,
        observation_dim=int(X.shape[1]), agent_steps=agent_steps, train_wall_time_s=train_s,
        train_seeds=(f"expert rollouts with reset seeds {s[0]}-{s[-1]}; evaluation seeds {cfg.eval_seeds} never "
                     "used"),
        command=command, network=net_spec, shared_policy=True,
        **training_script.replicate_fields(name, cfg.seed),
        # the network is trained on the expert's commands / high: it acts in [-1, 1] whatever the env's space
        extra={"config": cfg.to_dict(), "action_scale": [float(x) for x in high], "action_normalized": True,
               "eval_seeds": cfg.eval_seeds, "collect_wall_time_s": t_collect, "final_loss": rows[-1][2],
               "train_cpu_time_s": train_cpu_s,
               "machine": training_script.machine_text()}))
    probe.close()
    _, metrics = training_script.evaluate_folder(out, cfg.eval_scenario, cfg.eval_seeds, max_cycles=args.max_cycles)
    print(f"{agent_steps} expert agent-steps, {cfg.epochs} epochs in {train_s:.1f} s; wrote {out}")
    return metrics


if __name__ == "__main__":
    main()
