"""What the A/B benchmarks share: a worker round in a fresh process, and the end of a run.

``kernel_ab.py`` and ``threading_layers.py`` alternate configurations, each round in a fresh
subprocess of the script itself (``--worker SPEC``, printing one JSON line), keep the best round of
each and print a table of ratios; on a shared machine only ratios measured side by side in one run
mean anything.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from typing import Callable


def parse_or_work(p: argparse.ArgumentParser, argv, worker: Callable[[dict], dict]) -> argparse.Namespace | None:
    """Parse the command line with ``--json PATH`` and the hidden ``--worker SPEC`` added to ``p``; in a
    worker process (``--worker``) run ``worker(spec)``, print its JSON line and return ``None``."""
    p.add_argument("--json", default=None, metavar="PATH", help="also write the results to PATH")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return None
    return args


def worker_round(script: str, spec: str, label: str, env: dict, timeout: float) -> tuple[dict | None, str]:
    """Run ``script --worker spec`` in a fresh process with environment ``env`` (progress on stderr as
    ``label``); returns its JSON result and ``""``, or ``None`` and the child's stderr when it failed."""
    print(f"  {label} ...", file=sys.stderr, flush=True)
    cp = subprocess.run([sys.executable, os.path.abspath(script), "--worker", spec], env=env,
                        capture_output=True, text=True, timeout=timeout)
    if cp.returncode != 0:
        return None, cp.stderr.strip()
    return json.loads(cp.stdout.strip().splitlines()[-1]), ""


def finish(lines: list[str], res: dict, json_path: str | None, load0: float) -> int:
    """Print the table ``lines``, store the load average before (``load0``) and after in ``res``, write
    ``res`` to ``json_path`` when given (missing folders are created); the exit status 0."""
    res["loadavg"] = [load0, os.getloadavg()[0]]
    print("\n".join(lines))
    if json_path:
        os.makedirs(os.path.dirname(os.path.abspath(json_path)), exist_ok=True)
        with open(json_path, "w") as fh:
            json.dump(res, fh, indent=1)
    return 0
