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
        rise-formation reproduce --report docs/reproduction.md   # the repo's report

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
    try:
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
    from .sweep import ExtraMissingError, require_extra

    if args.address is not None and args.engine != "ray":
        print("rise-formation reproduce: --address: only with --engine ray", file=sys.stderr)
        return 2
    if args.engine == "ray":
        try:
            require_extra("ray", "ray", "rise-formation reproduce --engine ray")
        except ExtraMissingError as exc:
            print(f"rise-formation reproduce: {exc}", file=sys.stderr)
            return 2

    prog = _Progress(enabled=not args.quiet)
    cmd = "rise-formation " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    out = reproduce(out_dir=args.out, report=args.report, seeds_i=args.seeds_i, seeds_ii=args.seeds_ii,
                    workers=args.workers, max_cycles=args.max_cycles, progress=prog.line, command=cmd,
                    overrides=dict(args.set or []), engine=args.engine, address=args.address)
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
        print(f"  {key}: " + (f"diverged at {d['per_seed'][0]['time_s']} s ({d['per_seed'][0]['cause']})"
                                if d["count"] else f"ran {R[key].horizon_s:g} s"))
    print("\n=== verdicts ===")
    for k, v in out["verdicts"].items():
        print(f"  {k}: " + ", ".join(f"{a} {b}" for a, b in v.items()))
    print(f"\nfigures: {', '.join(sorted(out['figures'].values()))}")
    print(f"json: {out['json']}\nreport: {out['report']}\nwall time: {out['wall_time_s']:.0f} s")
    return 0


def _cmd_sweep(args) -> int:
    from .config import ConfigError
    from .sweep import ExtraMissingError, run_sweep

    prog = _Progress(enabled=not args.quiet)
    try:
        out = run_sweep(args.spec, args.out, engine=args.engine, address=args.address, workers=args.workers,
                        retry_errors=args.retry_errors, progress=prog.line)
    except (ConfigError, ExtraMissingError, ValueError) as exc:
        print(f"rise-formation sweep: {exc}", file=sys.stderr)
        return 2
    print(out["table"])
    print(f"results: {out['results']}\nsummary: {out['summary']}\nwall time: {out['wall_time_s']:.1f} s")
    return 0


def _cmd_tune(args, argv: Sequence[str] | None) -> int:
    from .config import ConfigError
    from .sweep import ExtraMissingError

    prog = _Progress(enabled=not args.quiet)
    cmd = "rise-formation " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    try:
        from . import tune as tn

        if args.report:
            path = tn.tuning_report(args.report, trials=args.trials or tn.REPORT_TRIALS, engine=args.engine,
                                    address=args.address, workers=args.workers,
                                    out_dir=args.out or "tune_out/report", progress=prog.line)
            print(f"wrote {path}")
            return 0
        missing = [n for n in ("controller", "variant", "scenario", "params", "trials") if getattr(args, n) is None]
        if missing:
            print(f"rise-formation tune: missing {', '.join('--' + m for m in missing)} (or --report PATH)",
                  file=sys.stderr)
            return 2
        overrides = dict(args.set or [])
        if args.max_cycles is not None:
            overrides["max_cycles"] = args.max_cycles
        res = tn.tune(args.controller, args.variant, args.scenario, args.params, args.trials, seeds=args.seeds,
                      overrides=overrides, params=dict(args.param or []), engine=args.engine, address=args.address,
                      workers=args.workers, batch=args.batch, sampler_seed=args.sampler_seed,
                      out_dir=args.out or "tune_out", command=cmd, progress=prog.line)
    except (ConfigError, ExtraMissingError, ValueError) as exc:
        print(f"rise-formation tune: {exc}", file=sys.stderr)
        return 2
    if res.best_params:
        print(f"best J = {res.best_value:.6f} (trial {res.best_trial}): "
              + ", ".join(f"{k}={v:.6g}" for k, v in res.best_params.items()))
    else:
        print(f"every one of the {len(res.trials)} trials diverged or collided")
    for k, p in res.paths.items():
        print(f"{k}: {p}")
    return 0


def _add_engine_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: this machine's cores (process pool); ray: Ray tasks (extra 'ray')")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (e.g. auto or HEAD_IP:6379; default: start a local Ray instance)")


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
                   help="report path (default OUT/reproduction.md; the repo's is docs/reproduction.md)")
    from .reproduce import DEFAULT_SEEDS_I, DEFAULT_SEEDS_II

    r.add_argument("--seeds-i", default=DEFAULT_SEEDS_I, help=f"Scenario I seeds (default {DEFAULT_SEEDS_I})")
    r.add_argument("--seeds-ii", default=DEFAULT_SEEDS_II, help=f"Scenario II seeds (default {DEFAULT_SEEDS_II})")
    r.add_argument("--workers", type=int, default=None, help="parallel processes (default: CPUs)")
    r.add_argument("--max-cycles", type=int, default=None, help="cut every episode (smoke test only)")
    r.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE",
                   help="env override for every run, e.g. robot.tau_max=100")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    _add_engine_options(r)

    w = sub.add_parser("sweep", help="a grid of evaluations (SWEEP.yaml) on local cores or Ray; resumable")
    w.add_argument("spec", metavar="SWEEP.yaml", help="sweep file (rise_formation_env.sweep.SweepSpec)")
    w.add_argument("--out", default=None, help="output folder (default sweep_out/NAME); the same folder resumes")
    _add_engine_options(w)
    w.add_argument("--workers", type=int, default=None, help="local processes / CPUs of a new local Ray (default: CPUs)")
    w.add_argument("--retry-errors", action="store_true", help="on resume, run again the cells recorded as errors")
    w.add_argument("--quiet", action="store_true", help="no progress on stderr")

    t = sub.add_parser("tune", help="tune controller gains with Optuna (TPE) on local cores or Ray (extra 'tune')")
    t.add_argument("--controller", default=None, help="nn_rise, nn or computed_torque")
    t.add_argument("--variant", default=None, help="controller variant")
    t.add_argument("--scenario", default=None, help="scenario name or YAML path")
    t.add_argument("--params", default=None, metavar="NAME=LOW:HIGH[:log][:int],...", help="the tuned gains")
    t.add_argument("--trials", type=int, default=None, help="number of trials")
    t.add_argument("--seeds", default="0-1", help="seeds of every trial (default 0-1)")
    t.add_argument("--max-cycles", type=int, default=None, help="episode length of a trial in control samples")
    t.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE", help="env override of every trial")
    t.add_argument("--param", action="append", type=_kv, metavar="KEY=VALUE", help="fixed controller parameter")
    t.add_argument("--batch", type=int, default=None, help="trials per round (default: workers or CPUs)")
    t.add_argument("--sampler-seed", type=int, default=0, help="seed of the TPE sampler (default 0)")
    t.add_argument("--out", default=None, help="output folder (default tune_out)")
    t.add_argument("--report", default=None, metavar="PATH",
                   help="run the fixed comparison of docs/tuning.md and write it to PATH")
    _add_engine_options(t)
    t.add_argument("--workers", type=int, default=None, help="local processes / CPUs of a new local Ray")
    t.add_argument("--quiet", action="store_true", help="no progress on stderr")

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
    if args.command == "sweep":
        return _cmd_sweep(args)
    if args.command == "tune":
        return _cmd_tune(args, argv)
    return _cmd_list(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
