"""Cost of numba's threading layers for the batched kernel: ``tbb`` against ``workqueue`` + the guard.

Needs the optional ``tbb`` wheel (``pip install tbb``; numba needs ``>= 2021.6``).

Which layer runs and why: :mod:`rise_formation_env.sim.backends` (module docstring).
``tbb`` is fork-safe and thread-safe; ``workqueue`` is fork-safe but aborts the
process when two threads enter parallel regions at once, so without TBB the
package lets one thread at a time into its ``prange`` kernels and runs the
serial variant in the others (:func:`~rise_formation_env.sim.backends.run_variant`).
This script measures, side by side in one run (each configuration in its own
process, the layers alternated ``--repeat`` times; a shared machine's load
drifts, only the ratios mean anything):

* one thread stepping a batch of 1024 / 4096 environments (``paper_scenario2``,
  random torques) with the ``prange`` kernel forced on every call;
* two threads stepping a batch of 128 environments each at the same time
  (the case that aborted under an unguarded ``workqueue``), as the package runs
  it (serial/parallel tuner on): aggregate env-steps/s;
* the guard's own cost per call (:func:`run_variant` with an empty function).

Usage::

    python benchmarks/threading_layers.py              # about a minute
    python benchmarks/threading_layers.py --json out/threading_layers.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from alternated import finish, parse_or_work, worker_round  # noqa: E402

SCENARIO = "paper_scenario2"
LAYERS = ("tbb", "workqueue")


def _rate_single(num_envs: int, seconds: float) -> float:
    import numpy as np

    from rise_formation_env.envs import vector

    venv = vector.make(SCENARIO, num_envs)
    venv.reset(seed=0)
    venv.core._tuner.choose = lambda: True  # the prange kernel on every call
    rng = np.random.default_rng(0)
    hi = venv.single_action_space.high
    pool = [rng.uniform(-hi, hi, (num_envs, venv.n_agents, 2)).astype(np.float32) for _ in range(8)]
    for k in range(5):
        venv.step(pool[k % 8])
    best = 0.0
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds / 3:
            venv.step(pool[n % 8])
            n += 1
        best = max(best, n * num_envs / (time.perf_counter() - t0))
    return best


def _rate_two_threads(seconds: float) -> float:
    import numpy as np

    from rise_formation_env.envs import vector

    E = 128
    envs = []
    for s in (1, 2):
        v = vector.make(SCENARIO, E)
        v.reset(seed=s)
        envs.append(v)
    rng = np.random.default_rng(0)
    hi = envs[0].single_action_space.high
    pool = [rng.uniform(-hi, hi, (E, envs[0].n_agents, 2)).astype(np.float32) for _ in range(8)]
    for v in envs:
        for k in range(8):
            v.step(pool[k % 8])
    counts = [0, 0]
    barrier = threading.Barrier(3)
    stop = threading.Event()

    def work(i):
        barrier.wait()
        while not stop.is_set():
            envs[i].step(pool[counts[i] % 8])
            counts[i] += 1

    ts = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in ts:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    time.sleep(seconds)
    stop.set()
    for t in ts:
        t.join()
    return sum(counts) * E / (time.perf_counter() - t0)


def _guard_ns() -> float:
    from rise_formation_env.sim import backends

    def nop():
        pass

    n = 200_000
    t0 = time.perf_counter()
    for _ in range(n):
        backends.run_variant(True, nop, nop)
    dt = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(n):
        nop()
    return (dt - (time.perf_counter() - t0)) / n * 1e9


def _worker(spec: dict) -> dict:
    from rise_formation_env.sim import backends

    out = {"layer_requested": os.environ.get("NUMBA_THREADING_LAYER")}
    for E in spec["envs"]:
        out[f"single_{E}"] = _rate_single(E, spec["seconds"])
    out["two_threads_128"] = _rate_two_threads(spec["seconds"])
    out["layer"] = backends.active_threading_layer()
    out["guard_ns"] = _guard_ns()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=2.0, help="measuring time per row and process (default 2)")
    p.add_argument("--repeat", type=int, default=2, help="alternate the layers this many times (default 2)")
    p.add_argument("--envs", default="1024,4096", help="batch sizes of the one-thread rows")
    args = parse_or_work(p, argv, _worker)
    if args is None:
        return 0
    envs = [int(x) for x in args.envs.split(",")]
    spec = json.dumps({"envs": envs, "seconds": args.seconds})
    load0 = os.getloadavg()[0]
    runs: dict[str, list[dict]] = {layer: [] for layer in LAYERS}
    for r in range(args.repeat):
        for layer in LAYERS:
            env = dict(os.environ, NUMBA_THREADING_LAYER=layer)
            out, err = worker_round(__file__, spec, f"round {r + 1}: {layer}", env, timeout=900)
            if out is None:
                if layer == "tbb" and "TBB" in err:
                    raise SystemExit("tbb: numba cannot load TBB here (pip install tbb: numba needs >= 2021.6)")
                raise SystemExit(f"{layer}: {err.splitlines()[-1:]}")
            runs[layer].append(out)
    rows = [f"single_{E}" for E in envs] + ["two_threads_128"]
    labels = {f"single_{E}": f"1 thread, {E} envs, prange" for E in envs}
    labels["two_threads_128"] = "2 threads x 128 envs (aggregate)"
    lines = [f"{'configuration':34s} {'tbb':>12s} {'workqueue':>12s} {'tbb/wq':>7s}   (env-steps/s, best of "
             f"{args.repeat} alternated runs)"]
    res = {"rows": {}, "runs": runs}
    for row in rows:
        best = {layer: max(x[row] for x in runs[layer]) for layer in LAYERS}
        ratios = [a[row] / b[row] for a, b in zip(runs["tbb"], runs["workqueue"])]
        res["rows"][row] = {**best, "ratio_best": best["tbb"] / best["workqueue"], "ratios_per_round": ratios}
        lines.append(f"{labels[row]:34s} {best['tbb']:>12,.0f} {best['workqueue']:>12,.0f} "
                     f"{best['tbb'] / best['workqueue']:>7.3f}   per round: "
                     + ", ".join(f"{x:.3f}" for x in ratios))
    gns = {layer: min(x["guard_ns"] for x in runs[layer]) for layer in LAYERS}
    lines.append(f"guard (run_variant) per call: {gns['tbb']:.0f} ns under tbb (direct call), "
                 f"{gns['workqueue']:.0f} ns under workqueue (lock)")
    lines.append(f"active layers: {sorted({x['layer'] for v in runs.values() for x in v})}; load average before "
                 f"{load0:.2f}, after {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs")
    res["guard_ns"] = gns
    return finish(lines, res, args.json, load0)


if __name__ == "__main__":
    sys.exit(main())
