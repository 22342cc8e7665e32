"""Wall time of the reference controllers on Scenario I.

Measures

1. one Scenario I episode (40 s at 1 ms = 40 000 control samples, the paper
   wedge) with NN/RISE driven through the PettingZoo ``env.step`` loop,
   split into the env's share (same loop with zero torques) and the policy's;
2. ``--seeds`` seeds one after another in that loop vs together in the batched
   env (``rise_formation_env.envs.vector``) with ``act_batch``;
3. the evaluation path of ``rise-formation evaluate --seeds 0`` (one episode,
   recorded for the metrics) through the ``env.step`` loop vs fused
   (:mod:`rise_formation_env.bench.rollout`: the policy runs inside the compiled step,
   many samples per Python call), side by side, with a check that both give the
   same metrics; and the whole ``evaluate`` call as the command runs it.

Each measured run steps exactly ``max_cycles`` control samples per seed
(an episode that ends early is reset and continued), so the work is the same
whatever the controller does. Prints a summary and writes JSON::

    python benchmarks/reference_controllers.py                 # full: 40 000 samples
    python benchmarks/reference_controllers.py --max-cycles 4000 --seeds 4 --json out/controllers.json

Nothing is written unless ``--json`` is given (missing folders are created);
``--readme`` (the README's block) is for the maintainer step of
``docs/MAINTAINING.md`` only.
"""

from __future__ import annotations

import argparse
import builtins
import os
import platform
import sys
import time

import numpy as np

import rise_formation_env as rfe
from rise_formation_env import controllers


def _sequential(scenario: str, controller: str | None, variant: str, seeds: list[int], max_cycles: int) -> dict:
    env = rfe.parallel_env(scenario, max_cycles=max_cycles)
    pol = controllers.make(controller, env, variant=variant) if controller else None
    zero = {a: np.zeros(2) for a in env.possible_agents}
    ended = 0
    t0 = time.perf_counter()
    for s in seeds:
        obs, _ = env.reset(seed=s)
        if pol is not None:
            pol.reset(seed=s)
        for _ in range(max_cycles):
            if not env.agents:
                ended += 1
                obs, _ = env.reset(seed=None)
                if pol is not None:
                    pol.reset(seed=None)
            act = pol.act(obs) if pol is not None else zero
            obs, _, _, _, _ = env.step(act)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "steps": max_cycles * len(seeds), "episodes_ended_early": ended,
            "us_per_step": 1e6 * wall / (max_cycles * len(seeds))}


def _batched(scenario: str, controller: str, variant: str, seeds: list[int], max_cycles: int) -> dict | None:
    try:
        from rise_formation_env.envs import vector
    except ImportError:
        return None
    if not hasattr(vector, "make"):
        return None
    venv = vector.make(scenario, num_envs=len(seeds), max_cycles=max_cycles)
    pol = controllers.make(controller, venv, variant=variant)
    t0 = time.perf_counter()
    obs, _ = venv.reset(seed=list(seeds))
    pol.reset_batch(np.ones(len(seeds), dtype=bool), list(seeds), num_envs=len(seeds))
    ended = 0
    for _ in range(max_cycles):
        obs, _, term, trunc, _ = venv.step(pol.act_batch(obs))
        done = (np.asarray(term) | np.asarray(trunc)).reshape(len(seeds), -1).any(axis=1)
        if np.any(done):  # the vector env auto-resets; the policy state follows
            ended += int(np.sum(done))
            pol.reset_batch(done, [None] * int(np.sum(done)))
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "steps": max_cycles * len(seeds), "episodes_ended": ended,
            "us_per_step": 1e6 * wall / (max_cycles * len(seeds))}


def _evaluation_path(scenario: str, controller: str, variant: str, max_cycles: int, fuse: bool) -> dict:
    """One recorded episode (seed 0) as ``evaluate`` runs it: the env.step loop or fused."""
    from rise_formation_env.bench import evaluation
    from rise_formation_env.bench.metrics import episode_metrics

    env = rfe.parallel_env(scenario, max_cycles=max_cycles)
    pol = controllers.make(controller, env, variant=variant)
    t0 = time.perf_counter()
    hist = evaluation.record_episodes(env, pol, [0], pose_stride=10, fuse=fuse)[0]  # evaluate()'s sequential path
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "steps": len(hist.t) - 1, "us_per_step": 1e6 * wall / max(1, len(hist.t) - 1),
            "metrics": repr(episode_metrics(hist))}


def _evaluate_call(scenario: str, controller: str, variant: str, max_cycles: int) -> dict:
    """``rise-formation evaluate --seeds 0`` as a library call (fused when it can)."""
    from rise_formation_env.bench import evaluation

    t0 = time.perf_counter()
    res = evaluation.evaluate(controller, scenario, seeds=[0], variant=variant, max_cycles=max_cycles,
                              keep_histories=False)
    return {"wall_s": time.perf_counter() - t0, "reported_wall_s": res.wall_time_s}


def _command(args) -> str:
    """The command that measures this, with its whole budget (defaults spelled out)."""
    return (f"python benchmarks/reference_controllers.py --scenario {args.scenario} --controller {args.controller} "
            f"--variant {args.variant} --max-cycles {args.max_cycles} --seeds {args.seeds}")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper_scenario1")
    p.add_argument("--controller", default="nn_rise")
    p.add_argument("--variant", default="stabilised")
    p.add_argument("--max-cycles", type=int, default=40000, help="control samples per episode (40 000 = 40 s)")
    p.add_argument("--seeds", type=int, default=4, help="number of seeds for the batched comparison")
    p.add_argument("--json", default=None, metavar="PATH", help="write the results as JSON to PATH")
    p.add_argument("--readme", default=None, metavar="PATH",
                   help="maintainers: also write the summary into this README's controllers block")
    args = p.parse_args(argv)
    lines: list[str] = []

    def print(msg: str) -> None:  # noqa: A001  (echo and keep for --readme)
        lines.append(msg)
        builtins.print(msg, flush=True)

    T = args.max_cycles
    horizon = T * rfe.load_scenario(args.scenario).sim.dt
    seeds = list(range(args.seeds))
    print(f"{args.controller} [{args.variant}] on {args.scenario}: {T} control samples ({horizon:g} s simulated)")

    # warm-up (numba compilation, imports) outside the clock
    _sequential(args.scenario, args.controller, args.variant, [0], 50)
    _batched(args.scenario, args.controller, args.variant, [0, 1], 50)
    _evaluation_path(args.scenario, args.controller, args.variant, 50, True)

    env_only = _sequential(args.scenario, None, args.variant, [0], T)
    one = _sequential(args.scenario, args.controller, args.variant, [0], T)
    print(f"  one episode through env.step: {one['wall_s']:.2f} s wall "
          f"(env alone {env_only['wall_s']:.2f} s, policy {one['wall_s'] - env_only['wall_s']:.2f} s; "
          f"{one['us_per_step']:.0f} us per step; target < 2 s)")
    seq = _sequential(args.scenario, args.controller, args.variant, seeds, T)
    print(f"  {len(seeds)} seeds one after another: {seq['wall_s']:.2f} s wall")
    bat = _batched(args.scenario, args.controller, args.variant, seeds, T)
    if bat is None:
        print("  batched: rise_formation_env.envs.vector not available")
    else:
        print(f"  {len(seeds)} seeds batched (vector env + act_batch): {bat['wall_s']:.2f} s wall, "
              f"{seq['wall_s'] / bat['wall_s']:.1f}x faster than one after another")
    ev_step = _evaluation_path(args.scenario, args.controller, args.variant, T, False)
    ev_fused = _evaluation_path(args.scenario, args.controller, args.variant, T, True)
    same = ev_step["metrics"] == ev_fused["metrics"] and ev_step["steps"] == ev_fused["steps"]
    fused_ratio = ev_step["wall_s"] / ev_fused["wall_s"]
    print(f"  evaluate path, one episode: env.step loop {ev_step['wall_s']:.2f} s, fused {ev_fused['wall_s']:.2f} s "
          f"({fused_ratio:.1f}x faster; target >= 8x; same metrics and length: {same})")
    ev_call = _evaluate_call(args.scenario, args.controller, args.variant, T)
    print(f"  rise-formation evaluate --seeds 0 (library call, fused): {ev_call['wall_s']:.2f} s wall")
    out = {
        "scenario": args.scenario, "controller": args.controller, "variant": args.variant,
        "max_cycles": T, "simulated_s": horizon, "seeds": seeds,
        "one_episode": one, "env_only_episode": env_only, "sequential": seq, "batched": bat,
        "speedup_batched": None if bat is None else seq["wall_s"] / bat["wall_s"],
        "evaluate_step_loop": {k: v for k, v in ev_step.items() if k != "metrics"},
        "evaluate_fused": {k: v for k, v in ev_fused.items() if k != "metrics"},
        "speedup_fused": fused_ratio, "fused_same_metrics": same, "evaluate_call": ev_call,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                    "platform": platform.platform()},
        "provenance": rfe.provenance(),
        "command": _command(args),
    }
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from readme_block import write_block, write_json

    if args.json:
        write_json(args.json, out)
        builtins.print(f"wrote {args.json}")
    if args.readme:

        write_block(args.readme, "controllers", "\n".join(lines), _command(args))
        builtins.print(f"updated {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
