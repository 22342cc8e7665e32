"""The batched env against an earlier commit in CPU time, alternating processes: steadier than wall clock.

``throughput.py --against REV`` compares wall-clock rates; on a shared machine
other processes steal wall time and its ratios drift by several per cent.
This script measures the CPU time of the stepping thread instead (the serial
kernel: one thread, so CPU time is its cost), for the working tree and for
``REV`` (``rise_formation_env/`` extracted with ``git archive``, its own
numba cache), alternating ``--repeat`` times, each in a fresh process, and
prints the best of each and the ratio ``now / REV`` (> 1: now is faster):

* ``kernel``: the fused kernel alone (``kernels._kernel_serial``), random
  torques, restarted from the same state every 64 steps;
* ``step``: ``vector`` ``step()`` with the serial kernel (auto-resets, infos:
  what a user's loop pays on one thread).

Usage::

    python benchmarks/kernel_ab.py --against HEAD~1
    python benchmarks/kernel_ab.py --against HEAD~1 --envs 1024,4096 --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from alternated import finish, parse_or_work, worker_round  # noqa: E402

SCENARIO = "paper_scenario2"


def _worker(spec: dict) -> dict:
    import numpy as np

    import importlib

    try:
        from rise_formation_env.envs import vector
        from rise_formation_env.sim import step_kernel as kernels
    except ImportError:  # REV is a revision from before the subpackages: its own flat modules
        kernels = importlib.import_module("rise_formation_env" + ".kernels")
        vector = importlib.import_module("rise_formation_env" + ".vector")

    out = {}
    clock = time.thread_time
    for E in spec["envs"]:
        venv = vector.make(SCENARIO, E)
        venv.reset(seed=0)
        rng = np.random.default_rng(0)
        hi = venv.single_action_space.high
        pool = [rng.uniform(-hi, hi, (E, venv.n_agents, 2)) for _ in range(16)]
        core = venv.core
        state, params, raw = core._state_arrays(), core._kparams, tuple(core._new_outputs())
        snap = [a.copy() for a in state]
        mask0 = np.zeros(0, dtype=bool)
        steps = max(1, 300 // E)
        best_k = float("inf")
        for i in range(3):
            kernels._kernel_serial(0, mask0, pool[i], *state, *params, *raw)
        t_end = clock() + spec["seconds"]
        n = 0
        while clock() < t_end:
            if n % 64 < steps:
                for a, s in zip(state, snap):
                    a[...] = s
            t1 = clock()
            for i in range(steps):
                kernels._kernel_serial(0, mask0, pool[(n + i) & 15], *state, *params, *raw)
            best_k = min(best_k, (clock() - t1) / (steps * E))
            n += steps
        v = vector.make(SCENARIO, E)
        v.reset(seed=0)
        if v.core._tuner is not None:
            v.core._tuner.choose = lambda: False
        pool32 = [p.astype(np.float32) for p in pool]
        for i in range(10):
            v.step(pool32[i & 15])
        best_s = float("inf")
        t_end = clock() + spec["seconds"]
        n = 0
        while clock() < t_end:
            t1 = clock()
            for i in range(steps):
                v.step(pool32[(n + i) & 15])
            best_s = min(best_s, (clock() - t1) / (steps * E))
            n += steps
        out[str(E)] = {"kernel_ns": best_k * 1e9, "step_ns": best_s * 1e9}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--against", default=None, metavar="REV", help="git revision to compare with (required)")
    p.add_argument("--envs", default="1,1024,4096")
    p.add_argument("--seconds", type=float, default=2.0, help="CPU seconds per row and process (default 2)")
    p.add_argument("--repeat", type=int, default=3)
    args = parse_or_work(p, argv, _worker)
    if args is None:
        return 0
    if not args.against:
        p.error("--against REV is required")
    from throughput import _extract_revision

    envs = [int(x) for x in args.envs.split(",")]
    tmp = tempfile.TemporaryDirectory(prefix="rfe-kernel-ab-")
    trees = {"now": (None, None), args.against: (_extract_revision(args.against, tmp.name),
                                                  os.path.join(tmp.name, "numba"))}
    spec = json.dumps({"envs": envs, "seconds": args.seconds})
    load0 = os.getloadavg()[0]
    runs: dict[str, list] = {k: [] for k in trees}
    for r in range(args.repeat):
        for which, (tree, cache) in trees.items():
            env = dict(os.environ)
            if tree:
                env["PYTHONPATH"] = tree + os.pathsep + env.get("PYTHONPATH", "")
                env["NUMBA_CACHE_DIR"] = cache
            out, err = worker_round(__file__, spec, f"round {r + 1}: {which}", env, timeout=1800)
            if out is None:
                raise SystemExit(f"{which}: {err[-1500:]}")
            runs[which].append(out)
    lines = [f"{'row':16s} {'now (CPU ns/env-step)':>22s} {'@ ' + args.against:>16s} {'now/REV speed':>14s}"]
    res = {"rows": {}, "runs": runs}
    for E in envs:
        for key in ("kernel_ns", "step_ns"):
            a = min(x[str(E)][key] for x in runs["now"])
            b = min(x[str(E)][key] for x in runs[args.against])
            res["rows"][f"{key[:-3]}_{E}"] = {"now": a, "rev": b, "speedup": b / a}
            lines.append(f"{key[:-3] + ' ' + str(E):16s} {a:>22,.0f} {b:>16,.0f} {b / a:>14.3f}")
    lines.append(f"best of {args.repeat} alternated processes each; load average before {load0:.2f}, after "
                 f"{os.getloadavg()[0]:.2f}")
    return finish(lines, res, args.json, load0)


if __name__ == "__main__":
    sys.exit(main())
