"""Sweep engines: the same 16-cell sweep on the local process pool and on a local Ray instance.

Measures, in one run, the wall time of ``rise_formation_env.bench.sweep.run_cells``
on ``engine="local"`` (a ProcessPoolExecutor with ``--workers`` processes,
started per sweep) and on ``engine="ray"`` (Ray tasks on a local instance with
``--workers`` CPUs), checks that both give bit-identical lines (all fields but
``wall_time_s``), and prints the ratio ray / local. The Ray instance is started
before the timed sweeps (as a cluster would be running, ``--address``); the
start-up time is reported on its own line. The engines alternate over
``--repeats`` rounds; the minimum per engine is compared.

The sweep: ``configs/sweeps/example.yaml`` (2 controllers x 2 scenarios x
4 seeds) x variants (stabilised, stabilised_high_gain) x 2 episode lengths =
16 cells.

    python benchmarks/sweep_engines.py                # ~2-3 min on 2 cores
    python benchmarks/sweep_engines.py --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def sweep_spec() -> dict:
    import yaml

    with open(os.path.join(ROOT, "configs", "sweeps", "example.yaml"), encoding="utf-8") as fh:
        spec = yaml.safe_load(fh)
    mc = int(spec["overrides"]["max_cycles"])
    spec.update(name="bench16", variants=["stabilised", "stabilised_high_gain"],
                grid={"max_cycles": [mc, int(mc * 1.2)]}, overrides={})
    return spec


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--workers", type=int, default=2, help="local processes = Ray CPUs (default 2)")
    p.add_argument("--repeats", type=int, default=2, help="rounds of (local, ray) (default 2)")
    p.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    args = p.parse_args(argv)

    import ray

    from rise_formation_env.bench.sweep import load_sweep, run_cells, strip_timing

    cells = load_sweep(sweep_spec()).expand()
    assert len(cells) == 16, len(cells)
    # warm the numba cache once in this process (both engines then load it from disk)
    run_cells(cells[:1], engine="local", workers=1)
    t = time.perf_counter()
    ray.init(num_cpus=args.workers, include_dashboard=False, logging_level="WARNING")
    t_init = time.perf_counter() - t
    times: dict[str, list[float]] = {"local": [], "ray": []}
    lines: dict[str, dict] = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for rep in range(args.repeats):
                for engine in ("local", "ray"):
                    out = os.path.join(tmp, f"{engine}{rep}.jsonl")
                    t = time.perf_counter()
                    recs = run_cells(cells, engine=engine, workers=args.workers, out=out)
                    times[engine].append(time.perf_counter() - t)
                    got = {r.cell.id: strip_timing(r.line) for r in recs}
                    if not all(r.ok for r in recs):
                        print(f"{engine}: {sum(not r.ok for r in recs)} cells failed", file=sys.stderr)
                        return 1
                    if engine in lines and lines[engine] != got:
                        print(f"{engine}: two runs differ", file=sys.stderr)
                        return 1
                    lines[engine] = got
                    print(f"round {rep + 1}: {engine:5s} {times[engine][-1]:7.2f} s", flush=True)
    finally:
        ray.shutdown()
    identical = lines["local"] == lines["ray"]
    loc, ry = min(times["local"]), min(times["ray"])
    ratio = ry / loc
    print(f"16 cells x 4 seeds, {args.workers} workers/CPUs, best of {args.repeats}:")
    print(f"  local (ProcessPoolExecutor): {loc:7.2f} s")
    print(f"  ray (local instance)       : {ry:7.2f} s   ratio ray/local = {ratio:.3f} "
          f"(overhead {100 * (ratio - 1):+.1f} %)")
    print(f"  ray.init (once, not in the ratio): {t_init:.2f} s; ratio including it: {(ry + t_init) / loc:.3f}")
    print(f"  bit-identical lines (all fields but wall_time_s): {identical}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"cells": 16, "workers": args.workers, "repeats": args.repeats, "local_s": times["local"],
                       "ray_s": times["ray"], "ray_init_s": t_init, "ratio": ratio, "identical": identical,
                       "cpus": os.cpu_count()}, fh, indent=1)
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
