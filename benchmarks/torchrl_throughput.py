"""Frames per second of TorchRL's faces of the formation, in one invocation (same machine, same run).

* ``pettingzoo_wrapper``: TorchRL's ``PettingZooWrapper`` over
  ``parallel_env(scenario, info_mode="numeric")``, the one formation a
  PettingZoo env holds;
* ``batched E``: :class:`rise_formation_env.envs.torchrl_env.FormationTorchRLEnv`
  with ``E`` formations per call (``vector.make``: one kernel call per step).

A frame is one step of one formation (all its agents), as TorchRL counts
frames (``batch_size`` elements). Both are driven by ``env.rollout(T,
break_when_any_done=False)`` with TorchRL's random policy (actions drawn from
the action spec), so resets are included; ``torch.set_num_threads(1)``. Each
configuration is warmed up (numba compilation, first reset) before timing,
and the best of ``--repeats`` timings is kept.

Usage::

    python benchmarks/torchrl_throughput.py                      # rl_followers, E = 16, 64, 256
    python benchmarks/torchrl_throughput.py --quick
    python benchmarks/torchrl_throughput.py --json results/torchrl_throughput.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time


def _time_rollout(env, steps: int, repeats: int) -> float:
    """Best wall time of ``env.rollout(steps)`` over ``repeats`` runs, s."""
    env.rollout(min(steps, 5), break_when_any_done=False)  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="rl_followers")
    p.add_argument("--num-envs", type=int, nargs="+", default=[16, 64, 256], help="batch sizes of the batched env")
    p.add_argument("--steps", type=int, default=200, help="rollout length per timing (steps)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="short run (steps 50, repeats 1)")
    p.add_argument("--json", default=None, help="write the results to this JSON file")
    a = p.parse_args(argv)
    if a.quick:
        a.steps, a.repeats = 50, 1

    import torch

    torch.set_num_threads(1)
    from rise_formation_env.envs.torchrl_env import FormationTorchRLEnv, pettingzoo_wrapper

    rows = []
    single = pettingzoo_wrapper(a.scenario)
    single.set_seed(0)
    t = _time_rollout(single, a.steps, a.repeats)
    base = a.steps / t
    rows.append({"env": "pettingzoo_wrapper", "num_envs": 1, "frames_per_s": base, "ratio": 1.0})
    for E in a.num_envs:
        env = FormationTorchRLEnv(a.scenario, E)
        env.set_seed(0)
        t = _time_rollout(env, a.steps, a.repeats)
        fps = E * a.steps / t
        rows.append({"env": "batched", "num_envs": E, "frames_per_s": fps, "ratio": fps / base})
    import torchrl

    result = {"scenario": a.scenario, "steps": a.steps, "repeats": a.repeats, "torch_threads": 1,
              "torchrl": torchrl.__version__, "python": platform.python_version(), "machine": platform.machine(),
              "rows": rows}
    print(f"TorchRL frames/s, scenario {a.scenario}, rollout {a.steps} steps, best of {a.repeats}")
    print(f"{'env':<20} {'num_envs':>8} {'frames/s':>12} {'x wrapper':>10}")
    for r in rows:
        print(f"{r['env']:<20} {r['num_envs']:>8} {r['frames_per_s']:>12.0f} {r['ratio']:>10.1f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(result, f, indent=2)
    return result


if __name__ == "__main__":
    main()
