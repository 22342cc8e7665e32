"""The obstacle stress suite (maintainer step ``python benchmarks/regenerate_docs.py stress``).

Runs :data:`rise_formation_env.bench.stress.SUITE_RUNS` (the printed law, ``stabilised``,
``stabilised_high_gain`` and ``computed_torque/stabilised`` with the paper's sensing,
``stabilised_high_gain`` and ``stabilised_gap`` with ``obstacles.sensing: k_nearest``) on the same generated layouts,
writes the stress JSON (``--json``) and prints the markdown tables
(:func:`rise_formation_env.bench.stress.stress_markdown`; the reproduction report's
stress section renders the same JSON).

Usage::

    python benchmarks/stress_suite.py --json benchmarks/results/stress.json
    python benchmarks/stress_suite.py --layouts 1 --families head_on,cluster --speeds 2,5 --json /tmp/s.json
    python benchmarks/stress_suite.py --layouts 0 --graded 40 --json /tmp/g.json   # the graded suite only

With ``--graded N`` (default 200) it also runs the graded suite (:mod:`rise_formation_env.bench.graded`:
N layouts spread over a difficulty measure, ``--graded-seeds`` seeds each) for the same runs and
stores it under ``"graded"`` in the JSON (the reproduction report's Claim 3 section renders it),
followed by the model-predictive reference (``mpc`` with ``k_nearest``, the ``mpc`` extra) on every
``--graded-mpc-every``-th layout (default 11: 19 of 200 layouts), seed 0, with its solve times and
failures; without the extra that run is skipped and the JSON says so.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import rise_formation_env as rfe
from rise_formation_env.bench import graded, stress


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--families", default=",".join(stress.FAMILIES))
    p.add_argument("--speeds", default="1,2,3,5")
    p.add_argument("--layouts", type=int, default=2)
    p.add_argument("--seeds", type=int, default=8, help="seeds 0..N-1 per layout")
    p.add_argument("--k", type=int, default=4)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--runs", default=None, help="controller/variant/sensing,... (default: the suite's runs)")
    p.add_argument("--graded", type=int, default=200, help="graded-suite layouts (0: none)")
    p.add_argument("--graded-seeds", type=int, default=1, help="seeds 0..N-1 per graded layout")
    p.add_argument("--graded-mpc-every", type=int, default=graded.MPC_EVERY,
                   help="the model-predictive run (mpc extra) on every N-th graded layout, seed 0 (0: none)")
    p.add_argument("--json", default=None, metavar="OUT")
    a = p.parse_args(argv)
    runs = stress.SUITE_RUNS if not a.runs else [tuple(r.split("/")) for r in a.runs.split(",")]
    prov = rfe.provenance()  # before anything is written: the tree is still the one measured
    say = lambda m: print(m, flush=True)  # noqa: E731
    if a.layouts > 0:
        doc = stress.run_suite(runs, a.families.split(","), [float(v) for v in a.speeds.split(",")], a.layouts,
                               range(a.seeds), k=a.k, workers=a.workers, progress=say)
        print(stress.stress_markdown(doc))
    else:
        doc = {"runs": []}
    if a.graded > 0:
        doc["graded"] = graded.run_graded_suite(runs, a.graded, range(a.graded_seeds), k=a.k, workers=a.workers,
                                                progress=say, mpc=graded.MPC_RUN if a.graded_mpc_every > 0 else None,
                                                mpc_every=max(a.graded_mpc_every, 1))
        print(graded.graded_markdown(doc["graded"]))
    doc["provenance"] = prov
    if a.json:
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        with open(a.json, "w", encoding="utf-8") as fh:
            fh.write(json.dumps(doc, indent=1, allow_nan=False, default=lambda x: None) + "\n")
        print(f"json: {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
