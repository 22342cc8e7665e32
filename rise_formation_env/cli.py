"""The ``rise-formation`` console command.

``rise-formation evaluate``
    One controller on one scenario over some seeds; prints a table like
    Table II and optionally writes the JSON result (``--json``) and a figure
    of the first seed (``--plot``)::

        rise-formation evaluate --scenario paper_scenario1 --controller nn_rise \\
            --variant stabilised --seeds 0-9 --json result.json --plot run.png

``rise-formation reproduce``
    The project's main job: Section IV of the paper re-run (Scenario I and II,
    printed and stabilised laws, NN [15]), tables beside Table II, figures
    like Figs. 5-7, ``reproduce.json`` and the report::

        rise-formation reproduce --out reproduce_out
        rise-formation reproduce --quick --out check_out   # a one-minute check of an install

``rise-formation list``
    Scenarios, controllers and their variants.

Exit status: 0 on success (a diverged run is a result, not an error), 2 on
bad arguments (unknown scenario, controller, variant or parameter).
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from typing import Any, Sequence

__all__ = ["main", "build_parser"]


def _kv(text: str) -> tuple[str, Any]:
    import yaml

    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    k, v = text.split("=", 1)
    try:
        val = yaml.safe_load(v)
    except yaml.YAMLError:
        val = v
    return k.strip(), val


class _Progress:
    """Progress on stderr: a rewritten line on a terminal, a line every 10 % otherwise."""

    def __init__(self, enabled: bool = True, stream=None):
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.t0 = time.perf_counter()
        self._last_decile = -1

    def steps(self, done: int, total: int, label: str) -> None:
        if not self.enabled or total <= 0:
            return
        frac = done / total
        el = time.perf_counter() - self.t0
        msg = f"  {label}: {100 * frac:5.1f} %  {el:6.1f} s"
        if self.tty:
            self.stream.write("\r" + msg)
            if done >= total:
                self.stream.write("\n")
            self.stream.flush()
        else:
            dec = int(frac * 10)
            if dec != self._last_decile:
                self._last_decile = dec
                self.stream.write(msg + "\n")
                self.stream.flush()

    def line(self, msg: str) -> None:
        if self.enabled:
            self.stream.write(msg + "\n")
            self.stream.flush()


def _cmd_list(args) -> int:
    from . import controllers
    from .config import available_scenarios

    print("scenarios:", ", ".join(available_scenarios()))
    for name, variants in controllers.available().items():
        print(f"controller {name}: variants {', '.join(variants)}")
    return 0


def _cmd_evaluate(args) -> int:
    from .config import ConfigError
    from .evaluation import evaluate, parse_seeds
    from .reproduce import PAPER_TABLE_II, obstacle_subset, plot_evaluation

    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        print(f"rise-formation evaluate: {exc}", file=sys.stderr)
        return 2
    overrides = dict(args.set or [])
    if args.max_cycles is not None:
        overrides["max_cycles"] = args.max_cycles
    if args.no_noise:
        overrides["noise"] = False
    if args.no_disturbance:
        overrides["disturbance"] = False
    try:
        if args.obstacles is not None:
            overrides["obstacles.circles"] = obstacle_subset(args.scenario, args.obstacles)
    except ConfigError as exc:
        print(f"rise-formation evaluate: {exc}", file=sys.stderr)
        return 2
    prog = _Progress(enabled=not args.quiet)
    from ._numba_cache import reporting_compilation

    try:
        with reporting_compilation(None if args.quiet else prog.line):
            res = evaluate(args.controller, args.scenario, seeds, args.variant, params=dict(args.param or []),
                           batched=False if args.sequential else "auto", progress=prog.steps,
                           keep_histories=args.plot is not None, **overrides)
    except (ConfigError, ValueError, KeyError) as exc:
        print(f"rise-formation evaluate: {exc}", file=sys.stderr)
        return 2
    ref = PAPER_TABLE_II.get(res.controller) if args.paper else None
    print(res.table(reference=ref))
    if args.json:
        res.to_json(args.json)
        print(f"wrote {args.json}")
    if args.plot:
        plot_evaluation(res, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _cmd_reproduce(args, argv: Sequence[str] | None) -> int:
    from .evaluation import EvaluationResult  # noqa: F401  (import cost before the clock)
    from .reproduce import PAPER_TABLE_II, reproduce

    prog = _Progress(enabled=not args.quiet)
    cmd = "rise-formation " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    out = reproduce(out_dir=args.out, report=args.report, seeds_i=args.seeds_i, seeds_ii=args.seeds_ii,
                    workers=args.workers, max_cycles=args.max_cycles, progress=prog.line, command=cmd,
                    overrides=dict(args.set or []), quick=args.quick)
    R = out["results"]
    print("\n=== Scenario I, with noise and disturbances (paper's conditions) ===")
    for key in [r.key for r in out["runs"] if r.group == "I_noisy"]:
        ctrl = R[key].controller
        print(R[key].table(reference=PAPER_TABLE_II.get(ctrl)))
        print()
    print("=== Scenario I, without noise and disturbances ===")
    for key in [r.key for r in out["runs"] if r.group == "I_ideal"]:
        print(R[key].table())
        print()
    print("=== Scenario II, obstacle avoidance ===")
    for key in [r.key for r in out["runs"] if r.group.startswith("II_")]:
        print(R[key].table(title=f"{key}: seeds {R[key].seeds}"))
        print()
    print("=== constant-alpha sweep ===")
    for key in [r.key for r in out["runs"] if r.group == "alpha_sweep"]:
        d = R[key].diverged
        t = d["per_seed"][0]["time_s"] if d["count"] else None
        print(f"  {key}: " + (f"diverged at {'?' if t is None else f'{t:.3f}'} s ({d['per_seed'][0]['cause']})"
                                if d["count"] else f"ran {R[key].horizon_s:g} s"))
    print("\n=== verdicts ===")
    for k, v in out["verdicts"].items():
        print(f"  {k}: " + ", ".join(f"{a} {b}" for a, b in v.items()))
    print(f"\nfigures: {', '.join(sorted(out['figures'].values()))}")
    meta = out["meta"]
    print(f"json: {out['json']}\nreport: {out['report']}\nwall time: {out['wall_time_s']:.0f} s\n"
          f"rise-formation-env {meta['version']}, commit {meta['commit']}, "
          f"physics fingerprint {meta['physics_fingerprint']}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rise-formation", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("evaluate", help="evaluate one controller on one scenario (Table II metrics)")
    e.add_argument("--scenario", default="paper_scenario1", help="scenario name or YAML path")
    e.add_argument("--controller", default="nn_rise", help="nn_rise, nn or computed_torque")
    e.add_argument("--variant", default=None, help="controller variant (default: paper = as printed)")
    e.add_argument("--seeds", default="0", help="'0-9', '0,3,7' or '5' (default 0)")
    e.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    e.add_argument("--plot", default=None, metavar="PATH", help="write a PNG of the first seed")
    e.add_argument("--param", action="append", type=_kv, metavar="KEY=VALUE", help="controller parameter")
    e.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE",
                   help="env override by dotted config field or alias (max_cycles, noise, dt ...)")
    e.add_argument("--max-cycles", type=int, default=None, help="episode length in control samples")
    e.add_argument("--no-noise", action="store_true", help="sensor noise off")
    e.add_argument("--no-disturbance", action="store_true", help="disturbances off")
    e.add_argument("--obstacles", choices=("static", "moving", "both"), default=None,
                   help="keep only the scenario's static or moving circles")
    e.add_argument("--paper", action="store_true", help="print the paper's Table II values beside the result")
    e.add_argument("--sequential", action="store_true", help="run seeds one after another in the ParallelEnv")
    e.add_argument("--quiet", action="store_true", help="no progress on stderr")

    r = sub.add_parser("reproduce", help="re-run Section IV: tables vs Table II, Figs. 5-7, JSON, report")
    r.add_argument("--out", default="reproduce_out", help="output folder (default reproduce_out)")
    r.add_argument("--report", default=None, metavar="PATH",
                   help="report path (default OUT/reproduction.md; figures are copied beside it)")
    from .reproduce import DEFAULT_SEEDS_I, DEFAULT_SEEDS_II

    r.add_argument("--seeds-i", default=DEFAULT_SEEDS_I, help=f"Scenario I seeds (default {DEFAULT_SEEDS_I})")
    r.add_argument("--seeds-ii", default=DEFAULT_SEEDS_II, help=f"Scenario II seeds (default {DEFAULT_SEEDS_II})")
    r.add_argument("--workers", type=int, default=None, help="parallel processes (default: CPUs)")
    r.add_argument("--max-cycles", type=int, default=None, help="cut every episode (smoke test only)")
    r.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE",
                   help="env override for every run, e.g. robot.tau_max=100")
    r.add_argument("--quick", action="store_true",
                   help="smoke run to check an install (about a minute): seed 0 of both scenarios, episodes cut "
                        "to 5 s; replaces --seeds-i/--seeds-ii; not a reproduction")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")

    sub.add_parser("list", help="scenarios, controllers and variants")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rise-formation``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "evaluate":
        return _cmd_evaluate(args)
    if args.command == "reproduce":
        return _cmd_reproduce(args, argv)
    return _cmd_list(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
