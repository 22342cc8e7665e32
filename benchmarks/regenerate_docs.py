"""Maintainer step: regenerate every tracked generated document (see docs/MAINTAINING.md).

Runs, in order, the commands that write the tracked results:

* ``reproduction``: ``docs/reproduction.md`` and ``docs/figures/`` (``rise-formation reproduce``);
* ``throughput``: the throughput block of ``docs/performance.md`` and ``benchmarks/results/throughput.json``;
* ``controllers``: the controllers block of ``docs/performance.md`` and
  ``benchmarks/results/reference_controllers.json``;
* ``tuning``: ``docs/tuning.md`` (``rise-formation tune --report``; needs the ``tune`` extra; not in the
  default set);
* ``gif``: the README's and the site's picture ``docs/media/formation.gif`` (``benchmarks/make_readme_gif.py``);
* ``soak``: the soak block of ``docs/performance.md`` (10^6 steps per setup, a few minutes; not in the
  default set);
* ``stress``: ``benchmarks/results/stress.json``, the obstacle stress suite and its graded suite, with the
  model-predictive reference on a subset of the graded layouts when the ``mpc`` extra is installed
  (``benchmarks/stress_suite.py``; the reproduction report's stress section reads it; not in the default set);
* ``leaderboard``: ``docs/leaderboard.md``, ``docs/figures/learning_curves.png``, the BenchMARL curves
  ``docs/figures/benchmarl_curves.png`` (``baselines/plot_benchmarl_curves.py``, from the models'
  ``progress.csv`` and the curves of unshipped runs in ``docs/figures/data/``), the RLlib curve
  ``docs/figures/rllib_ppo_curve.png`` (``baselines/rllib_curve.py``) and the README's
  ``leaderboard`` block, every track, from the shipped models in ``baselines/models/`` and the tuned gains
  in ``configs/tuned/`` (retraining a model or retuning a row is its own step, with the command in its
  ``meta.json`` or tuned file).

Usage::

    python benchmarks/regenerate_docs.py                         # reproduction, gif, throughput, controllers, leaderboard
    python benchmarks/regenerate_docs.py reproduction            # only the report
    python benchmarks/regenerate_docs.py leaderboard             # docs/leaderboard.md and its figure
    python benchmarks/regenerate_docs.py --dry-run all           # print the commands only

Run it from the repository root of a clean checkout (the report and the blocks
record the commit; a dirty tree is marked "with uncommitted changes"), with the
package installed editable (``pip install -e ".[rl,test,bench]"``). Commit
the changed files afterwards.
"""

from __future__ import annotations

import argparse
import os
import shlex
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: name -> the commands that regenerate it (run from the repository root, ``python`` = this interpreter).
STEPS: dict[str, list[str]] = {
    "reproduction": [
        "python -m rise_formation_env.cli reproduce --out reproduce_out --report docs/reproduction.md "
        "--stress benchmarks/results/stress.json",
    ],
    "throughput": [
        "python benchmarks/throughput.py --seconds 3 --profile --json benchmarks/results/throughput.json --readme docs/performance.md",
    ],
    "controllers": [
        "python benchmarks/reference_controllers.py --max-cycles 40000 --seeds 4 "
        "--json benchmarks/results/reference_controllers.json --readme docs/performance.md",
    ],
    "tuning": [
        "python -m rise_formation_env.cli tune --report docs/tuning.md",
    ],
    "gif": [
        "python benchmarks/make_readme_gif.py",
    ],
    "soak": [
        "python benchmarks/soak.py --readme docs/performance.md",
    ],
    "leaderboard": [
        "python baselines/leaderboard.py --out docs/leaderboard.md --readme README.md",
        "python baselines/plot_benchmarl_curves.py --out docs/figures/benchmarl_curves.png baselines/models/mappo "
        "baselines/models/ippo docs/figures/data/benchmarl_mappo_shared_critic.csv "
        "docs/figures/data/benchmarl_masac.csv",
        "python baselines/rllib_curve.py baselines/models/rllib_ppo --out docs/figures/rllib_ppo_curve.png",
    ],
    "stress": [
        "python benchmarks/stress_suite.py --json benchmarks/results/stress.json",
    ],
}
DEFAULT = ("reproduction", "gif", "throughput", "controllers", "leaderboard")


def commands(names: list[str]) -> list[str]:
    """The commands of the named steps, in order (``all`` = every step)."""
    if "all" in names:
        names = list(STEPS)
    unknown = [n for n in names if n not in STEPS]
    if unknown:
        raise SystemExit(f"regenerate_docs: unknown step(s) {unknown}; choose from {list(STEPS)} or 'all'")
    return [c for n in names for c in STEPS[n]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("steps", nargs="*", help=f"steps to run (default: {' '.join(DEFAULT)}; 'all' adds tuning)")
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = p.parse_args(argv)
    for cmd in commands(args.steps or list(DEFAULT)):
        print(f"$ {cmd}", flush=True)
        if args.dry_run:
            continue
        argv_ = shlex.split(cmd)
        argv_[0] = sys.executable
        r = subprocess.run(argv_, cwd=ROOT)
        if r.returncode != 0:
            print(f"regenerate_docs: failed ({r.returncode}): {cmd}", file=sys.stderr)
            return r.returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())
