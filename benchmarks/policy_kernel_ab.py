"""CPU time of the compiled policy kernel per robot and control sample, two source trees side by side.

For a refactor of the laws / the policy kernel (``controllers/sample_kernel.py``): each tree
(a checkout of this repository, e.g. ``git worktree add /tmp/base main``) is timed in a
subprocess with ``PYTHONPATH=<tree>`` and its own numba cache folder, the trees
alternating ``--pairs`` times, so that both see the same machine load; reported: CPU
time (``time.process_time``, best of 5 blocks) per (environment, robot) sample of
``act_batch`` on ``--envs`` environments replaying the observations of a short
Scenario I run, the median per tree and the ratio B/A. ``--cold`` also measures the
cold compile (CPU s, env kernel and the policy variant together, as the throughput target states it) in
a fresh cache folder per run. Writes nothing
outside a temporary folder::

    python benchmarks/policy_kernel_ab.py /tmp/base . --controllers nn_rise:paper nn:sigma_mod --cold
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time


def _measure(controller: str, variant: str, reps: int, E: int, cold: bool) -> dict:
    """Run inside the child: the tree under test is first on ``sys.path``."""
    import numpy as np

    import rise_formation_env as rfe
    from rise_formation_env import controllers

    env = rfe.parallel_env("paper_scenario1", max_cycles=400)
    pol = controllers.make(controller, env, variant=variant, backend="numba")
    if pol.backend != "numba":
        raise SystemExit(f"{controller}/{variant}: no numba kernel ({pol.backend_reason})")
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    t0 = time.process_time()
    frames = []
    while env.agents and len(frames) < 300:
        row = np.stack([obs[a] for a in pol.agents])[None]
        frames.append(np.ascontiguousarray(np.repeat(row, E, 0), dtype=np.float64))
        act = pol.act(obs)
        obs, *_ = env.step(act)
    pol.reset_batch(seeds=[0] * E, num_envs=E)
    pol.act_batch(frames[0])
    compile_s = time.process_time() - t0
    best = float("inf")
    for _ in range(5):
        pol.reset_batch(seeds=[0] * E, num_envs=E)
        t0 = time.process_time()
        for i in range(reps):
            pol.act_batch(frames[i % len(frames)])
        best = min(best, (time.process_time() - t0) / (reps * E * len(pol.agents)))
    out = {"ns_per_robot_sample": best * 1e9}
    if cold:
        out["cold_compile_cpu_s"] = compile_s
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree_a", help="baseline source tree (repository root)")
    ap.add_argument("tree_b", help="tree under test")
    ap.add_argument("--controllers", nargs="+", default=["nn_rise:paper", "nn:sigma_mod", "computed_torque:paper"],
                    help="controller:variant pairs")
    ap.add_argument("--pairs", type=int, default=3, help="alternations A, B per controller")
    ap.add_argument("--reps", type=int, default=1000, help="act_batch calls per timed block")
    ap.add_argument("--envs", type=int, default=32, help="environments per call (serial kernel below 256 robots)")
    ap.add_argument("--cold", action="store_true", help="fresh numba cache per run: also the cold compile time")
    ap.add_argument("--_child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args._child:
        c, v, reps, E, cold = args._child
        print(json.dumps(_measure(c, v, int(reps), int(E), cold == "1")))
        return 0
    trees = {"A": os.path.abspath(args.tree_a), "B": os.path.abspath(args.tree_b)}
    with tempfile.TemporaryDirectory(prefix="policy_ab_") as tmp:
        for spec in args.controllers:
            c, _, v = spec.partition(":")
            res: dict[str, list[dict]] = {"A": [], "B": []}
            for p in range(args.pairs):
                for key, tree in trees.items():
                    cache = os.path.join(tmp, f"{key}_{p}" if args.cold else key)
                    env = dict(os.environ, PYTHONPATH=tree, NUMBA_CACHE_DIR=cache)
                    cmd = [sys.executable, os.path.abspath(__file__), "a", "b", "--_child", c, v or "paper",
                           str(args.reps), str(args.envs), "1" if args.cold else "0"]
                    r = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, check=True)
                    res[key].append(json.loads(r.stdout.strip().splitlines()[-1]))
            line = [f"{c}/{v or 'paper'}:"]
            for field in ("ns_per_robot_sample", "cold_compile_cpu_s"):
                if field not in res["A"][0]:
                    continue
                a = statistics.median(r[field] for r in res["A"])
                b = statistics.median(r[field] for r in res["B"])
                line.append(f"{field} A {a:.1f} B {b:.1f} (B/A {b / a:.2f})")
            print("  ".join(line), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
