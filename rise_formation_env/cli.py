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

``rise-formation evaluate ... --video OUT.mp4|OUT.gif`` / ``--json RUN.json --record``
    Watch an evaluated episode: a video or GIF of one seed (``--video-seed``,
    ``--fps``, ``--speed``, ``--camera follow|path``; needs the ``video``
    extra), or keep the sampled episodes in the JSON for the replay page.

``rise-formation replay RUN.json --out replay.html``
    One self-contained HTML page (time slider, play/pause, per-robot toggles,
    error plots) of a result written with ``evaluate --json RUN.json --record``.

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
    from .reproduce import PAPER_TABLE_II, format_verdicts, obstacle_subset, plot_evaluation, verdicts_for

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
    watch = _check_watch_args(args, seeds)
    if watch:
        return watch
    prog = _Progress(enabled=not args.quiet)
    want_poses = args.video is not None or args.record
    try:
        res = evaluate(args.controller, args.scenario, seeds, args.variant, params=dict(args.param or []),
                       batched=False if args.sequential else "auto", progress=prog.steps,
                       keep_histories=args.plot is not None or want_poses,
                       pose_stride=1 if want_poses else 10, **overrides)
    except (ConfigError, ValueError, KeyError) as exc:
        print(f"rise-formation evaluate: {exc}", file=sys.stderr)
        return 2
    ref = PAPER_TABLE_II.get(res.controller) if args.paper else None
    print(res.table(reference=ref))
    print()
    print(format_verdicts({f"{res.controller} [{res.variant}] on {res.scenario}": verdicts_for(res)}), end="")
    if args.json:
        if args.record:
            import json

            from .config import load_scenario
            from .replay import RECORDING_KEY, record_episodes

            blob = res.to_dict()
            blob[RECORDING_KEY] = record_episodes(res.histories, res.seeds,
                                                  load_scenario(args.scenario, **overrides),
                                                  rate_hz=args.record_rate)
            with open(args.json, "w", encoding="utf-8") as fh:
                json.dump(blob, fh, allow_nan=False, separators=(",", ":"))
                fh.write("\n")
        else:
            res.to_json(args.json)
        print(f"wrote {args.json}")
    if args.video:
        code = _write_video(args, res, overrides, prog)
        if code:
            return code
    if args.plot:
        plot_evaluation(res, args.plot)
        print(f"wrote {args.plot}")
    return 0


def _check_watch_args(args, seeds) -> int:
    """Exit status 2 (with a message) for bad --video/--record options, else 0."""
    err = None
    if args.record and not args.json:
        err = "--record: keeps the episodes in the JSON result; give --json PATH too"
    elif args.video is not None:
        from .rendering import CAMERAS, VIDEO_FORMATS

        suffix = args.video.lower().rsplit(".", 1)[-1] if "." in args.video else ""
        if "." + suffix not in VIDEO_FORMATS:
            err = f"--video: a file ending in one of {list(VIDEO_FORMATS)}, got {args.video!r}"
        elif args.video_seed is not None and args.video_seed not in seeds:
            err = f"--video-seed: one of the evaluated seeds {seeds}, got {args.video_seed}"
        elif not (args.fps > 0 and args.speed > 0):
            err = f"--fps, --speed: positive numbers, got {args.fps}, {args.speed}"
        elif args.camera not in CAMERAS:
            err = f"--camera: one of {list(CAMERAS)}, got {args.camera!r}"
        else:
            from .rendering import _require_video

            try:
                _require_video("." + suffix)
            except ImportError as exc:
                err = str(exc)
    if args.record and not (args.record_rate > 0):
        err = f"--record-rate: a positive number of samples per second, got {args.record_rate}"
    if err:
        print(f"rise-formation evaluate: {err}", file=sys.stderr)
        return 2
    return 0


def _write_video(args, res, overrides, prog) -> int:
    from .config import load_scenario
    from .rendering import animate

    seed = res.seeds[0] if args.video_seed is None else args.video_seed
    h = res.histories[res.seeds.index(seed)]
    title = f"{res.controller} [{res.variant}] on {res.scenario}, seed {seed}"
    out = animate(h, args.video, load_scenario(args.scenario, **overrides), fps=args.fps, speed=args.speed,
                  camera=args.camera, title=title,
                  progress=lambda done, total, label: prog.steps(done, total, label))
    print(f"wrote {out.path} ({out.n_frames} frames, {out.width}x{out.height}, {out.fps:g} fps, "
          f"seed {seed}, {out.wall_time_s:.1f} s)")
    return 0


def _cmd_replay(args) -> int:
    from .replay import write_replay

    try:
        out = write_replay(args.run, args.out, title=args.title)
    except (OSError, ValueError) as exc:
        print(f"rise-formation replay: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


def _cmd_reproduce(args, argv: Sequence[str] | None) -> int:
    from .evaluation import EvaluationResult  # noqa: F401  (import cost before the clock)
    from .reproduce import PAPER_TABLE_II, format_verdicts, reproduce

    prog = _Progress(enabled=not args.quiet)
    cmd = "rise-formation " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    try:
        out = reproduce(out_dir=args.out, report=args.report, seeds_i=args.seeds_i, seeds_ii=args.seeds_ii,
                        workers=args.workers, max_cycles=args.max_cycles, progress=prog.line, command=cmd,
                        overrides=dict(args.set or []), videos=args.videos)
    except ImportError as exc:  # --videos without the 'video' extra
        print(f"rise-formation reproduce: {exc}", file=sys.stderr)
        return 2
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
    print("\n=== verdicts (the report's criteria) ===")
    print(format_verdicts(out["verdicts"]))
    print(f"\nfigures: {', '.join(sorted(out['figures'].values()))}")
    if out.get("videos"):
        print(f"videos: {', '.join(out['videos'].values())}")
    print(f"json: {out['json']}\nreport: {out['report']}\nwall time: {out['wall_time_s']:.0f} s")
    return 0


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples' line breaks and appends ``(default: X)`` to options that have a default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if ("%(default)" not in text and "default:" not in text and action.option_strings
                and d is not argparse.SUPPRESS and d is not None and d is not False):
            text += " (default: %(default)s)"
        return text


def _version() -> str:
    """The installed distribution's version (``importlib.metadata``), else ``rise_formation_env.__version__``."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("rise-formation-env")
    except PackageNotFoundError:  # pragma: no cover  (running from a source tree without metadata)
        from . import __version__

        return __version__


_EVALUATE_EXAMPLES = """examples:
  rise-formation evaluate --scenario paper_scenario1 --controller nn_rise --variant stabilised --seeds 0-7 --paper
  rise-formation evaluate --scenario paper_scenario2 --controller nn_rise --variant stabilised \\
      --obstacles moving --seeds 0-3 --json out/moving.json --plot out/moving.png
  rise-formation evaluate --scenario paper_scenario1_ideal --controller nn_rise --variant constant_alpha \\
      --param alpha0=10 --max-cycles 5000
"""

_REPRODUCE_EXAMPLES = """examples:
  rise-formation reproduce --out reproduce_out                 # the full plan (minutes; see docs/reproduction.md)
  rise-formation reproduce --seeds-i 0-3 --seeds-ii 0-1 --out quick_out
  rise-formation reproduce --max-cycles 300 --out smoke_out   # smoke test: every episode cut to 0.3 s
"""

_LIST_EXAMPLES = """examples:
  rise-formation list
  python -c "import rise_formation_env as rfe; print(rfe.available_scenarios())"
"""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="rise-formation", formatter_class=_HelpFormatter,
        description="Leader-follower formation control with NN/RISE feedback (Dierks & Jagannathan 2009):\n"
                    "evaluate the paper's controllers on its metrics, or re-run its Section IV.",
        epilog="examples:\n  rise-formation list\n"
               "  rise-formation evaluate --controller nn_rise --variant stabilised --seeds 0-3 --paper\n"
               "  rise-formation reproduce --out reproduce_out\n\n"
               "run 'rise-formation COMMAND --help' for a command's options, defaults and examples")
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    e = sub.add_parser("evaluate", help="evaluate one controller on one scenario (Table II metrics)",
                       description="Evaluate one controller on one scenario over some seeds and print a table\n"
                                   "like Table II (errors from the true geometry), with the verdict the\n"
                                   "reproduction report applies to such a run.",
                       formatter_class=_HelpFormatter, epilog=_EVALUATE_EXAMPLES)
    e.add_argument("--scenario", default="paper_scenario1", help="scenario name (see 'list') or YAML path")
    e.add_argument("--controller", default="nn_rise", help="controller: nn_rise, nn or computed_torque")
    e.add_argument("--variant", default=None, help="controller variant, see 'list' (default: paper = as printed)")
    e.add_argument("--seeds", default="0", help="'0-9', '0,3,7' or '5'")
    e.add_argument("--json", default=None, metavar="PATH", help="write the result as JSON")
    e.add_argument("--plot", default=None, metavar="PATH", help="write a PNG of the first seed")
    e.add_argument("--param", action="append", type=_kv, metavar="KEY=VALUE",
                   help="controller parameter, repeatable (e.g. k_s=100)")
    e.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE",
                   help="env override by dotted config field or alias (max_cycles, noise, dt ...), repeatable")
    e.add_argument("--max-cycles", type=int, default=None,
                   help="episode length in control samples (default: the scenario's)")
    e.add_argument("--no-noise", action="store_true", help="sensor noise off")
    e.add_argument("--no-disturbance", action="store_true", help="disturbances off")
    e.add_argument("--obstacles", choices=("static", "moving", "both"), default=None,
                   help="keep only the scenario's static or moving circles (default: all)")
    e.add_argument("--paper", action="store_true", help="print the paper's Table II values beside the result")
    e.add_argument("--sequential", action="store_true",
                   help="run seeds one after another in the ParallelEnv (default: batched)")
    e.add_argument("--quiet", action="store_true", help="no progress on stderr")
    # watching an episode (video / replay page)
    e.add_argument("--video", default=None, metavar="OUT.mp4|OUT.gif",
                   help='write a video of one seed (needs pip install "rise-formation-env[video]")')
    e.add_argument("--video-seed", type=int, default=None, metavar="K", help="seed of the video (default: the first)")
    e.add_argument("--fps", type=float, default=30.0, help="video frames per second (default 30)")
    e.add_argument("--speed", type=float, default=1.0, help="simulated seconds per video second (default 1)")
    e.add_argument("--camera", default="follow", choices=("follow", "path"),
                   help="follow the formation or show the whole path (default follow)")
    e.add_argument("--record", action="store_true",
                   help="keep the sampled episodes in the --json result (for rise-formation replay)")
    from .replay import DEFAULT_RECORD_RATE_HZ

    e.add_argument("--record-rate", type=float, default=DEFAULT_RECORD_RATE_HZ, metavar="HZ",
                   help=f"samples per simulated second kept by --record (default {DEFAULT_RECORD_RATE_HZ:g})")

    r = sub.add_parser("reproduce", help="re-run Section IV: tables vs Table II, Figs. 5-7, JSON, report",
                       description="Re-run the paper's Section IV (Scenario I and II, printed and stabilised\n"
                                   "laws, NN [15], computed torque): tables beside Table II, figures like\n"
                                   "Figs. 5-7, reproduce.json and the reproduction report.",
                       formatter_class=_HelpFormatter, epilog=_REPRODUCE_EXAMPLES)
    r.add_argument("--out", default="reproduce_out", help="output folder")
    r.add_argument("--report", default=None, metavar="PATH", help="report path (default: OUT/reproduction.md)")
    from .reproduce import DEFAULT_SEEDS_I, DEFAULT_SEEDS_II

    r.add_argument("--seeds-i", default=DEFAULT_SEEDS_I, help="Scenario I seeds")
    r.add_argument("--seeds-ii", default=DEFAULT_SEEDS_II, help="Scenario II seeds")
    r.add_argument("--workers", type=int, default=None, help="parallel processes (default: CPUs, at most 4)")
    r.add_argument("--max-cycles", type=int, default=None,
                   help="cut every episode (smoke test only; default: the scenarios' lengths)")
    r.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE",
                   help="env override for every run, e.g. robot.tau_max=100, repeatable")
    r.add_argument("--quiet", action="store_true", help="no progress on stderr")
    r.add_argument("--videos", action="store_true",
                   help='also write MP4s of the main runs into OUT/videos and link them from the report '
                        '(needs pip install "rise-formation-env[video]")')

    rp = sub.add_parser("replay", help="a self-contained HTML replay page of an evaluate --json ... --record result")
    rp.add_argument("run", metavar="RUN.json", help="result of rise-formation evaluate --json RUN.json --record")
    rp.add_argument("--out", default="replay.html", help="output HTML file (default replay.html)")
    rp.add_argument("--title", default=None, help="page title (default: controller, variant, scenario)")

    sub.add_parser("list", help="scenarios, controllers and variants",
                   description="List the shipped scenarios and the controllers with their variants.",
                   formatter_class=_HelpFormatter, epilog=_LIST_EXAMPLES)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rise-formation``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "evaluate":
        return _cmd_evaluate(args)
    if args.command == "reproduce":
        return _cmd_reproduce(args, argv)
    if args.command == "replay":
        return _cmd_replay(args)
    return _cmd_list(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
