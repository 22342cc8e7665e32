"""The single PettingZoo ParallelEnv beside MPE2 ``simple_spread`` (6 agents), side by side in one run.

The ParallelEnv row of ``benchmarks/throughput.py`` (same workload: ``paper_scenario2``, 6 robots,
random torques from a pre-drawn pool, finished episodes reset; MPE2 ``simple_spread``, 6 agents,
continuous actions), but the configurations run in *interleaved* rounds, each round in a fresh
subprocess, and the best round of each is kept: on a shared machine the ratio ours / mpe2 then
compares rounds taken at the same time. ``--baseline SRC`` adds the same ParallelEnv from another
source tree (e.g. a worktree of the previous commit), so a change can be measured against the code
before it in the same run.

Usage::

    python benchmarks/parallel_env.py                           # ours vs mpe2, 5 rounds of 2 s
    python benchmarks/parallel_env.py --baseline /path/to/old/checkout --rounds 7

Needs the ``bench`` extra for MPE2 (``pip install "rise-formation-env[bench]"``). Writes nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def _round(kind: str, seconds: float, src: str) -> dict:
    """One round of ``kind`` (``ours_parallel`` / ``mpe2``) in a subprocess importing the package from ``src``."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([src, HERE] + [p for p in [os.environ.get("PYTHONPATH")] if p]))
    code = ("import json, sys, throughput as T; import rise_formation_env as r; "
            f"out = T._worker({{'kind': {kind!r}, 'seconds': {seconds!r}}}); "
            "out['package'] = r.__file__; print(json.dumps(out))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600, cwd=src)
    if p.returncode != 0:
        lines = (p.stderr or p.stdout).strip().splitlines()
        return {"error": lines[-1] if lines else f"exit code {p.returncode}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds per configuration (default 5)")
    ap.add_argument("--seconds", type=float, default=2.0, help="timed seconds per round (default 2)")
    ap.add_argument("--baseline", default=None, metavar="SRC",
                    help="also time the ParallelEnv of the source tree SRC (a checkout of another commit)")
    args = ap.parse_args(argv)
    configs = [("ours", "ours_parallel", ROOT), ("mpe2", "mpe2", ROOT)]
    if args.baseline:
        configs.insert(1, ("baseline", "ours_parallel", os.path.abspath(args.baseline)))
    best: dict[str, dict] = {}
    for k in range(args.rounds):
        for label, kind, src in configs:
            r = _round(kind, args.seconds, src)
            if "error" in r:
                print(f"{label}: {r['error']}", file=sys.stderr)
                return 1
            print(f"round {k + 1}/{args.rounds}  {label:<9s} {r['env_steps_per_s']:10.0f} env-steps/s "
                  f"({r['env_steps_per_cpu_s']:10.0f} per CPU s)  {r['package']}", flush=True)
            for key in ("env_steps_per_s", "env_steps_per_cpu_s"):
                best.setdefault(label, {})
                best[label][key] = max(best[label].get(key, 0.0), r[key])
    for key, what in (("env_steps_per_s", "wall"), ("env_steps_per_cpu_s", "CPU time of the process")):
        print(f"\nbest round of each, {what} (env-steps/s, us/step):")
        for label, _, _ in configs:
            rate = best[label][key]
            print(f"  {label:<9s} {rate:10.0f}  {1e6 / rate:6.1f} us")
        m = best["mpe2"][key]
        print(f"  ours / mpe2 = {best['ours'][key] / m:.1f}x"
              + (f"; baseline / mpe2 = {best['baseline'][key] / m:.1f}x; ours / baseline = "
                 f"{best['ours'][key] / best['baseline'][key]:.2f}x" if args.baseline else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
