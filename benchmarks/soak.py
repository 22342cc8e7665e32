"""Soak test: memory and speed over a long run of every face.

Steps three configurations for ``--steps`` env-steps each (default 10^6),
resetting finished episodes as the faces do:

* ``batched``: :func:`rise_formation_env.envs.vector.make` with ``--num-envs``
  environments of Scenario I (all robots agents, varied torques, same-step
  auto-reset);
* ``parallel``: the PettingZoo ``ParallelEnv`` of Scenario I, one env-step per
  call (``reset()`` without a seed after every episode);
* ``builtin``: the batched env with one agent (``F1``) and the other five
  robots driven by the built-in stabilised NN/RISE controller
  (``controlled: [F1]``; the reference controller's kernel and its state).

Every ``--sample-every`` env-steps (default 10^5) it records the process's
resident set size (``/proc/self/statm``; ``psutil`` or the high-water mark
elsewhere) and the env-steps per second since the previous sample.

**Verdict (flat memory).** A configuration is *flat* when its RSS grows by less
than ``--flat-mib`` (default 8 MiB) from the sample at 20 % of its steps to its
last sample: the first 20 % absorb allocator and cache warm-up; a leak of a
few bytes per step (the size of an info dict, an observation) over 10^6 steps
is tens of MiB and fails it. The script exits with status 1 if a configuration
is not flat.

Usage::

    python benchmarks/soak.py                           # 10^6 env-steps per configuration
    python benchmarks/soak.py --steps 20000 --sample-every 2000 --json ""   # the short CI run
    python benchmarks/soak.py --readme README.md        # also write the README's soak block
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
from rise_formation_env.envs import vector

SCENARIO = "paper_scenario1"
EPISODE = 2000  # control samples per episode (2 s): every run resets many times
RELAXED = {"termination.max_error_factor": 1e3, "termination.on_collision": False}


def rss_bytes() -> int:
    """Resident set size of this process, bytes."""
    try:
        with open("/proc/self/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        pass
    try:
        import psutil

        return int(psutil.Process().memory_info().rss)
    except ImportError:
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # high-water mark (KiB on Linux)
        return int(peak) * (1 if sys.platform == "darwin" else 1024)


def _torques(k: int, shape: tuple[int, ...]) -> np.ndarray:
    n = int(np.prod(shape))
    return (20.0 * np.sin(0.01 * k + np.arange(n) * 0.7)).reshape(shape)


class _Batched:
    def __init__(self, num_envs: int, **overrides):
        self.env = vector.make(SCENARIO, num_envs, max_cycles=EPISODE, **RELAXED, **overrides)
        self.env.reset(seed=0)
        self.per_call = num_envs
        self.k = 0

    def step(self) -> None:
        e = self.env
        e.step(_torques(self.k, (e.num_envs, e.n_agents, 2)))
        self.k += 1


class _Parallel:
    def __init__(self):
        self.env = rfe.parallel_env(SCENARIO, max_cycles=EPISODE, **RELAXED)
        self.env.reset(seed=0)
        self.acts = [{a: _torques(k, (2,)) for a in self.env.possible_agents} for k in range(64)]
        self.per_call = 1
        self.k = 0

    def step(self) -> None:
        e = self.env
        if not e.agents:
            e.reset()
        e.step(self.acts[self.k % 64])
        self.k += 1


def soak(name: str, face, steps: int, sample_every: int, flat_mib: float, print) -> dict:  # noqa: A002
    """Step ``face`` for ``steps`` env-steps; RSS and env-steps/s every ``sample_every`` env-steps."""
    for _ in range(max(1, 200 // face.per_call)):  # warm-up (compilation, first allocations) off the record
        face.step()
    samples = [{"steps": 0, "rss_mib": rss_bytes() / 2**20, "steps_per_s": None}]
    done, next_sample = 0, sample_every
    t_last = time.perf_counter()
    while done < steps:
        face.step()
        done += face.per_call
        if done >= next_sample or done >= steps:
            now = time.perf_counter()
            samples.append({"steps": done, "rss_mib": rss_bytes() / 2**20,
                            "steps_per_s": (done - samples[-1]["steps"]) / (now - t_last)})
            t_last = now
            next_sample += sample_every
    ref = next(s for s in samples if s["steps"] >= 0.2 * steps)
    growth = samples[-1]["rss_mib"] - ref["rss_mib"]
    flat = growth < flat_mib
    rates = [s["steps_per_s"] for s in samples[1:]]
    print(f"{name:9s} {done:>10,} env-steps  RSS {samples[0]['rss_mib']:7.1f} -> {samples[-1]['rss_mib']:7.1f} MiB"
          f"  (last 80 %: {growth:+.1f} MiB)  env-steps/s {min(rates):>9,.0f} .. {max(rates):>9,.0f}  "
          f"{'flat' if flat else 'NOT FLAT'}")
    print("          RSS MiB at " + ", ".join(f"{s['steps']:,}: {s['rss_mib']:.1f}" for s in samples[1:]))
    return {"steps": done, "samples": samples, "growth_last_80pct_mib": growth, "flat": flat}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=10**6, help="env-steps per configuration (default 10^6)")
    p.add_argument("--sample-every", type=int, default=10**5, help="env-steps between RSS samples (default 10^5)")
    p.add_argument("--num-envs", type=int, default=64, help="batch size of the batched configurations")
    p.add_argument("--flat-mib", type=float, default=8.0, help="verdict: RSS growth over the last 80 %% below this")
    p.add_argument("--only", choices=["batched", "parallel", "builtin"], action="append",
                   help="run only these configurations (repeatable)")
    p.add_argument("--json", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "soak.json"),
                   help='where to write the samples ("" for nowhere)')
    p.add_argument("--readme", default=None, help="also write the summary into this README's soak block")
    args = p.parse_args(argv)
    if args.steps < 1 or args.sample_every < 1:
        p.error("--steps and --sample-every: integers >= 1")
    lines: list[str] = []

    def print(msg: str) -> None:  # noqa: A001  (echo and keep for --readme)
        lines.append(msg)
        builtins.print(msg, flush=True)

    print(f"{SCENARIO}, episodes of {EPISODE} steps, {args.steps:,} env-steps per configuration, "
          f"RSS every {args.sample_every:,}; flat = growth over the last 80 % < {args.flat_mib:g} MiB")
    faces = {
        "batched": lambda: _Batched(args.num_envs),
        "parallel": _Parallel,
        "builtin": lambda: _Batched(args.num_envs, controlled=["F1"], **{"controller.variant": "stabilised"}),
    }
    results = {}
    for name, make in faces.items():
        if args.only and name not in args.only:
            continue
        results[name] = soak(name, make(), args.steps, args.sample_every, args.flat_mib, print)
    ok = all(r["flat"] for r in results.values())
    print(f"verdict: {'flat memory' if ok else 'MEMORY GROWS'} in {len(results)} configurations")
    if hasattr(os, "getloadavg"):
        print(f"load average at the end: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
              "(other processes lower the env-steps/s, not the memory verdict)")
    out = {"scenario": SCENARIO, "episode": EPISODE, "num_envs": args.num_envs, "flat_mib": args.flat_mib,
           "results": results, "flat": ok,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                       "platform": platform.platform()}}
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from readme_block import write_block, write_json

    out["provenance"] = rfe.provenance()   # before anything is written: the tree is still the one measured
    if args.readme:
        cmd = "python benchmarks/soak.py " + " ".join(argv if argv is not None else sys.argv[1:])
        write_block(args.readme, "soak", "\n".join(lines), cmd.strip())
        builtins.print(f"updated {args.readme}")
    if args.json:
        write_json(args.json, out)
        builtins.print(f"wrote {args.json}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
