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

``rise-formation evaluate ... --video OUT.mp4|OUT.gif`` / ``--json RUN.json --record``
    Watch an evaluated episode: a video or GIF of one seed (``--video-seed``,
    ``--fps``, ``--speed``, ``--camera follow|path``; needs the ``video``
    extra), or keep the sampled episodes in the JSON for the replay page.

``rise-formation replay RUN.json --out replay.html``
    One self-contained HTML page (time slider, play/pause, per-robot toggles,
    error plots) of a result written with ``evaluate --json RUN.json --record``.

``rise-formation demos``
    Expert rollouts of a controller exported as a Minari dataset (the
    ``demos`` extra)::

        rise-formation demos --controller nn_rise --variant stabilised_high_gain --episodes 10 --out demos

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


def _bad_arguments(command: str, msg: object) -> int:
    """Prints ``rise-formation COMMAND: MSG`` on stderr and returns exit status 2 (bad arguments)."""
    print(f"rise-formation {command}: {msg}", file=sys.stderr)
    return 2


def _command_line(argv: Sequence[str] | None) -> str:
    """The command as typed (``rise-formation ARGS``, shell-quoted), recorded in outputs' provenance."""
    return "rise-formation " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))


class Progress:
    """Progress on stderr: a rewritten line on a terminal, a line every 10 % otherwise (the commands'
    ``progress`` callback; ``baselines/evaluate_sb3.py`` reports with it too)."""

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


_Progress = Progress  # the name the commands below use


def _cmd_list(args) -> int:
    from . import controllers
    from .sim.config import available_scenarios

    print("scenarios:", ", ".join(available_scenarios()))
    for name, variants in controllers.available().items():
        print(f"controller {name}: variants {', '.join(variants)}")
    return 0


def _recommend_line(args, argv: Sequence[str] | None, res) -> str | None:
    """For a run of the printed laws (variant ``paper``) that diverged: what happened, and the
    same command with the recommended variant (:data:`rise_formation_env.controllers.RECOMMENDED_VARIANTS`)."""
    from .controllers import RECOMMENDED_VARIANTS

    rec = RECOMMENDED_VARIANTS.get(res.controller)
    if args.policy is not None or res.variant != "paper" or not res.diverged["count"] or rec is None:
        return None
    words = list(argv if argv is not None else sys.argv[1:])
    out, skip = [], False
    for w in words:
        if skip:
            skip = False
        elif w == "--variant":
            skip = True
        elif not w.startswith("--variant="):
            out.append(w)
    named = ""
    if args.variant is None:
        cc = res.config().controller
        named = (" (no --variant named: the scenario's controller.variant)" if cc.name == res.controller
                 else " (no --variant named: the default)")
    what = ("the paper's laws as printed. They diverge in this plant by design: the paper scenarios re-run "
            "the laws as printed, and the reproduction report (docs/reproduction.md) shows why they diverge"
            if res.controller in ("nn_rise", "nn") else "its unmodified form")
    return (f"note: {res.controller} ran variant 'paper'{named}, {what}. The recommended working variant:\n"
            f"  rise-formation {' '.join(shlex.quote(w) for w in out)} --variant {rec}")


def _cmd_evaluate(args, argv: Sequence[str] | None = None) -> int:
    from .sim.config import ConfigError
    from .bench.evaluation import evaluate, parse_seeds
    from .report.reproduce import PAPER_TABLE_II, format_verdicts, obstacle_subset, plot_evaluation, verdicts_for

    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        return _bad_arguments("evaluate", exc)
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
        return _bad_arguments("evaluate", exc)
    watch = _check_watch_args(args, seeds)
    if watch:
        return watch
    prog = _Progress(enabled=not args.quiet)
    want_poses = args.video is not None or args.record
    target, errors = args.controller, (ConfigError, ValueError, KeyError)
    if args.policy is not None:  # a learned model folder (rise_formation_env.learning.model_folders)
        from .learning.model_folders import ModelFileError, load_policy

        if args.param or args.variant:
            return _bad_arguments("evaluate", "--param/--variant apply to --controller, not to --policy")
        errors = errors + (ModelFileError, ImportError)
        try:
            target = load_policy(args.policy, trust_model=args.trust_model)
        except errors as exc:
            return _bad_arguments("evaluate", exc)
    from .sim.numba_cache import reporting_compilation

    try:
        with reporting_compilation(None if args.quiet else prog.line):
            res = evaluate(target, args.scenario, seeds, args.variant, params=dict(args.param or []),
                           batched=False if args.sequential else "auto", progress=prog.steps,
                           keep_histories=args.plot is not None or want_poses,
                           pose_stride=1 if want_poses else 10, **overrides)
    except errors as exc:
        return _bad_arguments("evaluate", exc)
    # The results first: nothing after this point (verdicts, video, figure) can lose them.
    if args.json:
        _write_json(args, res)
    ref = PAPER_TABLE_II.get(res.controller) if args.paper else None
    print(res.table(reference=ref))
    hint = _recommend_line(args, argv, res)
    if hint:
        print(hint)
    print()
    failed = False
    try:
        print(format_verdicts({f"{res.controller} [{res.variant}] on {res.scenario}": verdicts_for(res)}), end="")
    except Exception as exc:  # noqa: BLE001 - the run's results are already printed (and written)
        failed = True
        print(f"rise-formation evaluate: the verdict step failed ({type(exc).__name__}: {exc}); the results above"
              + (f" are in {args.json}" if args.json else " are complete"), file=sys.stderr)
    if args.json:
        print(f"wrote {args.json}")
    if args.video:
        code = _write_video(args, res, prog)
        if code:
            return code
    if args.plot:
        plot_evaluation(res, args.plot)
        print(f"wrote {args.plot}")
    return 1 if failed else 0


def _write_json(args, res) -> None:
    """``--json`` (with ``--record``: the sampled episodes of the replay page too)."""
    if not args.record:
        res.to_json(args.json)
        return
    import json
    import os

    from .report.replay import RECORDING_KEY, record_episodes

    blob = res.to_dict()
    blob[RECORDING_KEY] = record_episodes(res.histories, res.seeds, res.config(), rate_hz=args.record_rate)
    os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
    with open(args.json, "w", encoding="utf-8") as fh:
        json.dump(blob, fh, allow_nan=False, separators=(",", ":"))
        fh.write("\n")


def _check_watch_args(args, seeds) -> int:
    """Exit status 2 (with a message) for bad --video/--record options, else 0."""
    err = None
    if args.record and not args.json:
        err = "--record: keeps the episodes in the JSON result; give --json PATH too"
    elif args.video is not None:
        from .report.rendering import CAMERAS, VIDEO_FORMATS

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
            from .report.rendering import require_video

            try:
                require_video("." + suffix)
            except ImportError as exc:
                err = str(exc)
    if args.record and not (args.record_rate > 0):
        err = f"--record-rate: a positive number of samples per second, got {args.record_rate}"
    if err:
        return _bad_arguments("evaluate", err)
    return 0


def _write_video(args, res, prog) -> int:
    from .report.rendering import animate

    seed = res.seeds[0] if args.video_seed is None else args.video_seed
    h = res.histories[res.seeds.index(seed)]
    title = f"{res.controller} [{res.variant}] on {res.scenario}, seed {seed}"
    out = animate(h, args.video, res.config(), fps=args.fps, speed=args.speed,
                  camera=args.camera, title=title,
                  progress=lambda done, total, label: prog.steps(done, total, label))
    print(_video_line(out, seed, args.speed))
    return 0


def _video_line(out, seed: int, speed: float) -> str:
    """``wrote PATH (...)``: the clip's length (what a viewer sees) apart from the time spent writing it."""
    clip = out.n_frames / out.fps
    return (f"wrote {out.path}: a {clip:.1f} s clip ({out.n_frames} frames at {out.fps:g} fps, {out.width}x{out.height}, "
            f"{clip * speed:.1f} simulated s of seed {seed}); rendered in {out.wall_time_s:.1f} s of wall time")


def _cmd_replay(args) -> int:
    from .report.replay import write_replay

    try:
        out = write_replay(args.run, args.out, title=args.title)
    except (OSError, ValueError) as exc:
        return _bad_arguments("replay", exc)
    print(f"wrote {out}")
    return 0


def _cmd_reproduce(args, argv: Sequence[str] | None) -> int:
    from .bench.evaluation import EvaluationResult  # noqa: F401  (import cost before the clock)
    from .report.reproduce import PAPER_TABLE_II, format_verdicts, reproduce
    from .bench.sweep import ExtraMissingError, require_extra

    if args.address is not None and args.engine != "ray":
        return _bad_arguments("reproduce", "--address: only with --engine ray")
    if args.engine == "ray":
        try:
            require_extra("ray", "ray", "rise-formation reproduce --engine ray")
        except ExtraMissingError as exc:
            return _bad_arguments("reproduce", exc)

    prog = _Progress(enabled=not args.quiet)
    cmd = _command_line(argv)
    try:
        out = reproduce(out_dir=args.out, report=args.report, seeds_i=args.seeds_i, seeds_ii=args.seeds_ii,
                        workers=args.workers, max_cycles=args.max_cycles, progress=prog.line, command=cmd,
                        overrides=dict(args.set or []), videos=args.videos, engine=args.engine,
                        address=args.address, quick=args.quick, stress=args.stress)
    except ImportError as exc:  # --videos without the 'video' extra
        return _bad_arguments("reproduce", exc)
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
    print("\n=== verdicts (the report's criteria) ===")
    print(format_verdicts(out["verdicts"]))
    print(f"\nfigures: {', '.join(sorted(out['figures'].values()))}")
    if out.get("videos"):
        print(f"videos: {', '.join(out['videos'].values())}")
    meta = out["meta"]
    print(f"json: {out['json']}\nreport: {out['report']}\nwall time: {out['wall_time_s']:.0f} s\n"
          f"rise-formation-env {meta['version']}, commit {meta['commit']}, "
          f"physics fingerprint {meta['physics_fingerprint']}")
    return 0


#: first reset seed of ``rise-formation demos`` (evaluation seeds, e.g. 100-104, stay far below).
DEMO_SEED_START = 2_000_000


def _cmd_demos(args, argv: Sequence[str] | None) -> int:
    from .sim.config import ConfigError
    from .learning.imitation import DEMOS_HINT, collect_expert, export_minari, load_minari

    try:
        import minari  # noqa: F401
    except ImportError:
        return _bad_arguments("demos", DEMOS_HINT)
    if args.episodes < 1:
        return _bad_arguments("demos", f"--episodes: >= 1, got {args.episodes}")
    over = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    cmd = _command_line(argv)
    seeds = list(range(args.seed_start, args.seed_start + args.episodes))
    try:
        demos = collect_expert(args.scenario, args.controller, args.variant, seeds, args.action_noise, **over)
        ds_id = export_minari(demos, args.out, args.dataset_id, command=cmd)
    except (ConfigError, ValueError, KeyError, FileExistsError) as exc:
        return _bad_arguments("demos", exc)
    ds = load_minari(args.out, ds_id)
    print(f"wrote Minari dataset {ds_id!r} in {args.out}: {ds.total_episodes} episodes ({args.episodes} rollouts x "
          f"{len(demos.agents)} agents), {ds.total_steps} steps")
    print(f"load it with: MINARI_DATASETS_PATH={args.out} python -c \"import minari; "
          f"print(minari.load_dataset('{ds_id}'))\"")
    return 0


def _cmd_sweep(args) -> int:
    from .sim.config import ConfigError
    from .bench.sweep import ExtraMissingError, run_sweep

    prog = _Progress(enabled=not args.quiet)
    try:
        out = run_sweep(args.spec, args.out, engine=args.engine, address=args.address, workers=args.workers,
                        retry_errors=args.retry_errors, progress=prog.line)
    except (ConfigError, ExtraMissingError, ValueError) as exc:
        return _bad_arguments("sweep", exc)
    print(out["table"])
    print(f"results: {out['results']}\nsummary: {out['summary']}\nwall time: {out['wall_time_s']:.1f} s")
    return 0


def _cmd_stress(args) -> int:
    from .bench.evaluation import parse_seeds
    from .bench.stress import FAMILIES, plot_heatmap, run_stress
    from .bench.sweep import ExtraMissingError

    fams = [f.strip() for f in args.families.split(",") if f.strip()] if args.families else list(FAMILIES)
    bad = [f for f in fams if f not in FAMILIES]
    try:
        if bad:
            raise ValueError(f"--families: unknown {bad}; one of {list(FAMILIES)}")
        try:
            speeds = [float(v) for v in args.speeds.split(",")]
        except ValueError:
            raise ValueError(f"--speeds: comma-separated m/s in (0, 20], got {args.speeds!r}") from None
        if args.layouts < 1:
            raise ValueError(f"--layouts: >= 1, got {args.layouts}")
        prog = _Progress(enabled=not args.quiet)
        if args.graded:
            return _graded(args, prog)
        rep = run_stress(args.controller, args.variant, fams, speeds, args.layouts, parse_seeds(args.seeds),
                         layout_seed=args.layout_seed, params=dict(args.param or []), engine=args.engine,
                         address=args.address, workers=args.workers,
                         progress=lambda d, n: prog.steps(d, n, "layouts"), sensing=args.sensing, k=args.k,
                         base=args.base)
    except (ValueError, ExtraMissingError) as exc:  # ConfigError is a ValueError
        return _bad_arguments("stress", exc)
    print(rep.table())
    if args.json:
        rep.to_json(args.json)
        print(f"json: {args.json}")
    if args.plot:
        plot_heatmap(rep, args.plot)
        print(f"heatmap: {args.plot}")
    return 0


def _graded(args, prog) -> int:
    """``rise-formation stress --graded N``: the graded suite (rise_formation_env.bench.graded) for one run."""
    import json

    from .bench.evaluation import parse_seeds
    from .bench.graded import graded_markdown, plot_pass_rate, run_graded

    if args.graded < 1:
        raise ValueError(f"--graded: >= 1 layouts, got {args.graded}")
    if args.graded_every < 1:
        raise ValueError(f"--graded-every: >= 1, got {args.graded_every}")
    run = run_graded(args.controller, args.variant, args.graded, parse_seeds(args.seeds), args.layout_seed,
                     params=dict(args.param or []), sensing=args.sensing, k=args.k, engine=args.engine,
                     address=args.address, workers=args.workers, progress=lambda d, n: prog.steps(d, n, "layouts"),
                     every=args.graded_every)
    doc = {"suite": {"layouts": args.graded, "seeds": run["seeds"], "layout_seed": args.layout_seed, "k": args.k},
           "runs": [run], "wall_time_s": run["wall_time_s"]}
    print(graded_markdown(doc))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            fh.write(json.dumps({"graded": doc}, indent=1, allow_nan=False, default=lambda x: None) + "\n")
        print(f"json: {args.json}")
    if args.plot:
        plot_pass_rate(doc, args.plot)
        print(f"pass rate plot: {args.plot}")
    return 0


def _cmd_tune(args, argv: Sequence[str] | None) -> int:
    from .sim.config import ConfigError
    from .bench.sweep import ExtraMissingError

    prog = _Progress(enabled=not args.quiet)
    cmd = _command_line(argv)
    try:
        from .bench import tune as tn

        if args.report:
            path = tn.tuning_report(args.report, trials=args.trials or tn.REPORT_TRIALS, engine=args.engine,
                                    address=args.address, workers=args.workers,
                                    out_dir=args.out or "tune_out/report", progress=prog.line)
            print(f"wrote {path}")
            return 0
        missing = [n for n in ("controller", "variant", "scenario", "params", "trials") if getattr(args, n) is None]
        if missing:
            return _bad_arguments("tune", f"missing {', '.join('--' + m for m in missing)} (or --report PATH)")
        overrides = dict(args.set or [])
        if args.max_cycles is not None:
            overrides["max_cycles"] = args.max_cycles
        res = tn.tune(args.controller, args.variant, args.scenario, args.params, args.trials, seeds=args.seeds,
                      overrides=overrides, params=dict(args.param or []), engine=args.engine, address=args.address,
                      workers=args.workers, batch=args.batch, sampler_seed=args.sampler_seed,
                      out_dir=args.out or "tune_out", command=cmd, progress=prog.line)
    except (ConfigError, ExtraMissingError, ValueError) as exc:
        return _bad_arguments("tune", exc)
    if res.best_params:
        print(f"best J = {res.best_value:.6f} (trial {res.best_trial}): "
              + ", ".join(f"{k}={v:.6g}" for k, v in res.best_params.items()))
    else:
        n = len(res.trials)
        print("the one trial diverged or collided" if n == 1 else f"every one of the {n} trials diverged or collided")
    for k, p in res.paths.items():
        print(f"{k}: {p}")
    return 0


def _add_engine_options(p: argparse.ArgumentParser,
                        workers_help: str = "local processes / CPUs of a new local Ray (default: all CPUs)") -> None:
    """``--engine``, ``--address`` and ``--workers`` of the commands that run on a process pool or Ray."""
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: this machine's cores (process pool); ray: Ray tasks (extra 'ray')")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (e.g. auto or HEAD_IP:6379; default: start a local Ray instance)")
    p.add_argument("--workers", type=int, default=None, help=workers_help)


def _add_controller_options(p: argparse.ArgumentParser, *, required: bool = False, variant: str | None = None,
                            param_help: str) -> None:
    """``--controller``, ``--variant`` and ``--param`` of the commands that run a reference controller."""
    p.add_argument("--controller", required=required, default=None, help="nn_rise, nn or computed_torque")
    p.add_argument("--variant", default=variant, help="controller variant")
    p.add_argument("--param", action="append", type=_kv, metavar="KEY=VALUE", help=param_help)


def _add_quiet_option(p: argparse.ArgumentParser) -> None:
    """``--quiet`` of the commands that show progress on stderr."""
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the examples' line breaks and appends ``(default: X)`` to options that have a default
    (unless their help already names it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if ("default" not in text.lower() and action.option_strings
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


_EVALUATE_EXAMPLES = """\
  rise-formation evaluate --scenario paper_scenario1 --controller nn_rise --variant stabilised --seeds 0-7 --paper
  rise-formation evaluate --scenario paper_scenario2 --controller nn_rise --variant stabilised \\
      --obstacles moving --seeds 0-3 --json out/moving.json --plot out/moving.png
  rise-formation evaluate --scenario paper_scenario1_ideal --controller nn_rise --variant constant_alpha \\
      --param alpha0=10 --max-cycles 5000
"""

_REPRODUCE_EXAMPLES = """\
  rise-formation reproduce --out reproduce_out                 # the full plan (minutes; see docs/reproduction.md)
  rise-formation reproduce --quick --out check_out             # one-minute check that an install works
  rise-formation reproduce --seeds-i 0-3 --seeds-ii 0-1 --out quick_out
  rise-formation reproduce --max-cycles 300 --out smoke_out   # smoke test: every episode cut to 0.3 s
"""

_LIST_EXAMPLES = """\
  rise-formation list
  python -c "import rise_formation_env as rfe; print(rfe.available_scenarios())"
"""

#: each subcommand's one-line summary (the command list), the description of its help page and its examples
#: (shown after its options under ``examples:``), for :func:`_subcommand`
_SUBCOMMANDS = {
    "evaluate": (
        "evaluate one controller on one scenario (Table II metrics)",
        "Evaluate one controller on one scenario over some seeds and print a table\n"
        "like Table II (errors from the true geometry), with the verdict the\n"
        "reproduction report applies to such a run.",
        _EVALUATE_EXAMPLES,
    ),
    "reproduce": (
        "re-run Section IV: tables vs Table II, Figs. 5-7, JSON, report",
        "Re-run the paper's Section IV (Scenario I and II, printed and stabilised\n"
        "laws, NN [15], computed torque): tables beside Table II, figures like\n"
        "Figs. 5-7, reproduce.json and the reproduction report.",
        _REPRODUCE_EXAMPLES,
    ),
    "sweep": (
        "a grid of evaluations (SWEEP.yaml) on local cores or Ray; resumable",
        "Run a sweep file's cells (one evaluate call each) on this machine's cores or\n"
        "as Ray tasks; lines stream into OUT/results.jsonl and a stopped sweep resumes\n"
        "from it (rise_formation_env.bench.sweep).",
        "  rise-formation sweep configs/sweeps/example.yaml --out sweep_out/local\n"
        "  rise-formation sweep configs/sweeps/example.yaml --engine ray --out sweep_out/ray\n"
        "  rise-formation sweep configs/sweeps/example.yaml --engine ray --address HEAD_IP:6379",
    ),
    "tune": (
        "tune controller gains with Optuna (TPE) on local cores or Ray (extra 'tune')",
        "Optuna TPE over a controller's gains; objective = mean separation + mean\n"
        "bearing error over the followers, diverged/colliding trials penalised\n"
        "(rise_formation_env.bench.tune). Writes best.json, trials.csv and tune.png.",
        "  rise-formation tune --controller nn_rise --variant stabilised "
        "--scenario paper_scenario1 \\\n      --params k_s=10:500:log,beta2=1:60:log "
        "--trials 30 --max-cycles 20000 --out tune_out\n"
        "  rise-formation tune --report docs/tuning.md",
    ),
    "stress": (
        "obstacle stress suite: generated layouts by family and speed",
        "Evaluate a controller on seeded procedural obstacle layouts (rise_formation_env.bench.stress):\n"
        "per family and speed, layouts collision- AND divergence-free over all seeds,\n"
        "stalls (formation error > 5 L_d) and least clearances; optional JSON and heatmap.",
        "  rise-formation stress --controller nn_rise --variant stabilised_high_gain "
        "--layouts 2 --plot stress.png\n"
        "  rise-formation stress --controller computed_torque --variant stabilised "
        "--families head_on,cluster --speeds 2,5 --seeds 0-3 --json ct.json",
    ),
    "replay": (
        "a self-contained HTML replay page of an evaluate --json ... --record result",
    ),
    "demos": (
        "expert rollouts of a controller as a Minari dataset (the 'demos' extra)",
        "Roll out a reference controller and export the episodes as a Minari dataset\n"
        "(one episode per rollout and agent; rise_formation_env.learning.imitation).",
        "  rise-formation demos --episodes 10 --out demos\n"
        "  rise-formation demos --controller nn_rise --variant stabilised_high_gain "
        "--episodes 20 \\\n      --action-noise 0.2 0.2 --out demos\n"
        "  MINARI_DATASETS_PATH=demos python -c \"import minari; print(minari.list_local_datasets())\"",
    ),
    "list": (
        "scenarios, controllers and variants",
        "List the shipped scenarios and the controllers with their variants.", _LIST_EXAMPLES,
    ),
}


def _subcommand(sub, name: str):
    """The parser of subcommand ``name`` with its texts from :data:`_SUBCOMMANDS`."""
    summary, description, examples = (_SUBCOMMANDS[name] + (None, None))[:3]
    return sub.add_parser(name, help=summary, description=description, formatter_class=_HelpFormatter,
                          epilog="examples:\n" + examples if examples else None)


def _add_evaluate_parser(sub) -> None:
    """The ``evaluate`` subcommand (one controller on one scenario)."""
    e = _subcommand(sub, "evaluate")
    e.add_argument("--scenario", default="paper_scenario1", help="scenario name (see 'list') or YAML path")
    e.add_argument("--controller", default="nn_rise", help="controller: nn_rise, nn or computed_torque")
    e.add_argument("--policy", default=None, metavar="MODEL_DIR",
                   help="evaluate a learned model folder (meta.json, weights.safetensors) instead of --controller")
    e.add_argument("--trust-model", action="store_true",
                   help="with --policy: also open a folder of the older format whose weights are pickles\n"
                        "(unpickling can run arbitrary code: only for folders from a source you trust)")
    e.add_argument("--variant", default=None,
                   help="controller variant, see 'list' (default: the scenario's controller.variant if it names "
                        "this controller, else paper; paper = the laws as printed, which diverge on the paper "
                        "scenarios by design: stabilised_high_gain runs, and a diverged paper run prints that "
                        "command)")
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
    _add_quiet_option(e)
    # watching an episode (video / replay page)
    e.add_argument("--video", default=None, metavar="OUT.mp4|OUT.gif",
                   help='write a video of one seed (needs pip install "rise-formation-env[video]")')
    e.add_argument("--video-seed", type=int, default=None, metavar="K", help="seed of the video (default: the first)")
    e.add_argument("--fps", type=float, default=30.0, help="video frames per second")
    e.add_argument("--speed", type=float, default=1.0, help="simulated seconds per video second")
    e.add_argument("--camera", default="follow", choices=("follow", "path"),
                   help="follow the formation or show the whole path")
    e.add_argument("--record", action="store_true",
                   help="keep the sampled episodes in the --json result (for rise-formation replay)")
    from .report.replay import DEFAULT_RECORD_RATE_HZ

    e.add_argument("--record-rate", type=float, default=DEFAULT_RECORD_RATE_HZ, metavar="HZ",
                   help="samples per simulated second kept by --record")


def _add_reproduce_parser(sub) -> None:
    """The ``reproduce`` subcommand (Section IV re-run)."""
    r = _subcommand(sub, "reproduce")
    r.add_argument("--out", default="reproduce_out", help="output folder")
    r.add_argument("--report", default=None, metavar="PATH", help="report path (default: OUT/reproduction.md)")
    from .report.reproduce import DEFAULT_SEEDS_I, DEFAULT_SEEDS_II

    r.add_argument("--seeds-i", default=DEFAULT_SEEDS_I, help="Scenario I seeds")
    r.add_argument("--seeds-ii", default=DEFAULT_SEEDS_II, help="Scenario II seeds")
    r.add_argument("--max-cycles", type=int, default=None,
                   help="cut every episode (smoke test only; default: the scenarios' lengths)")
    r.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE",
                   help="env override for every run, e.g. robot.tau_max=100, repeatable")
    r.add_argument("--quick", action="store_true",
                   help="smoke run to check an install (about a minute): seed 0 of both scenarios, episodes cut "
                        "to 5 s; replaces --seeds-i/--seeds-ii; not a reproduction")
    _add_quiet_option(r)
    r.add_argument("--stress", default=None, metavar="STRESS.json",
                   help="also show an obstacle stress-suite result (rise-formation stress --json) under Claim 3")
    r.add_argument("--videos", action="store_true",
                   help='also write MP4s of the main runs into OUT/videos and link them from the report '
                        '(needs pip install "rise-formation-env[video]")')
    _add_engine_options(r, workers_help="parallel processes (default: CPUs, at most 4)")


def _add_sweep_parser(sub) -> None:
    """The ``sweep`` subcommand (a sweep file's grid)."""
    w = _subcommand(sub, "sweep")
    w.add_argument("spec", metavar="SWEEP.yaml", help="sweep file (rise_formation_env.bench.sweep.SweepSpec)")
    w.add_argument("--out", default=None, help="output folder (default: sweep_out/NAME); the same folder resumes")
    _add_engine_options(w)
    w.add_argument("--retry-errors", action="store_true", help="on resume, run again the cells recorded as errors")
    _add_quiet_option(w)


def _add_tune_parser(sub) -> None:
    """The ``tune`` subcommand (gain tuning)."""
    t = _subcommand(sub, "tune")
    _add_controller_options(t, param_help="fixed controller parameter")
    t.add_argument("--scenario", default=None, help="scenario name or YAML path")
    t.add_argument("--params", default=None, metavar="NAME=LOW:HIGH[:log][:int],...", help="the tuned gains")
    t.add_argument("--trials", type=int, default=None, help="number of trials")
    t.add_argument("--seeds", default="0-1", help="seeds of every trial")
    t.add_argument("--max-cycles", type=int, default=None, help="episode length of a trial in control samples")
    t.add_argument("--set", action="append", type=_kv, metavar="KEY=VALUE", help="env override of every trial")
    t.add_argument("--batch", type=int, default=None, help="trials per round (default: workers or CPUs)")
    t.add_argument("--sampler-seed", type=int, default=0, help="seed of the TPE sampler")
    t.add_argument("--out", default=None, help="output folder (default: tune_out; tune_out/report with --report)")
    t.add_argument("--report", default=None, metavar="PATH",
                   help="run the fixed comparison of docs/tuning.md and write it to PATH")
    _add_engine_options(t)
    _add_quiet_option(t)


def _add_stress_parser(sub) -> None:
    """The ``stress`` subcommand (the obstacle stress suite)."""
    st = _subcommand(sub, "stress")
    _add_controller_options(st, required=True, variant="paper", param_help="controller parameter")
    st.add_argument("--families", default=None, help="comma-separated families (default: all)")
    st.add_argument("--speeds", default="1,2,3,5", help="reference speeds, m/s")
    st.add_argument("--layouts", type=int, default=2, help="layouts per family and speed")
    st.add_argument("--layout-seed", type=int, default=0, help="seed of the layout generator")
    st.add_argument("--seeds", default="0-7", help="evaluation seeds of every layout")
    st.add_argument("--sensing", default="nearest", choices=("nearest", "k_nearest"),
                    help="obstacles.sensing of every layout: the paper's nearest edge, or the k nearest points")
    st.add_argument("--k", type=int, default=4, help="obstacles.k with --sensing k_nearest")
    from .bench.stress import BASE_SCENARIO

    st.add_argument("--base", default=BASE_SCENARIO, metavar="SCENARIO",
                    help="scenario name or YAML path every layout is built on (its circles replaced)")
    st.add_argument("--graded", type=int, default=0, metavar="N",
                    help="instead of the families: the graded suite's first N layouts (difficulty per layout, "
                         "pass rate against it; rise_formation_env.bench.graded)")
    st.add_argument("--graded-every", type=int, default=1, metavar="K",
                    help="with --graded: only every K-th of the N layouts (a subset for a slow controller, e.g. "
                         "--controller mpc --graded 200 --graded-every 11)")
    st.add_argument("--json", default=None, metavar="OUT", help="write the per-layout results and the table")
    st.add_argument("--plot", default=None, metavar="OUT.png", help="write the heatmap (--graded: the pass rate)")
    _add_engine_options(st)
    _add_quiet_option(st)


def _add_replay_parser(sub) -> None:
    """The ``replay`` subcommand (the HTML replay page)."""
    rp = _subcommand(sub, "replay")
    rp.add_argument("run", metavar="RUN.json", help="result of rise-formation evaluate --json RUN.json --record")
    rp.add_argument("--out", default="replay.html", help="output HTML file (default replay.html)")
    rp.add_argument("--title", default=None, help="page title (default: controller, variant, scenario)")


def _add_demos_parser(sub) -> None:
    """The ``demos`` subcommand (expert demonstrations)."""
    dm = _subcommand(sub, "demos")
    dm.add_argument("--controller", default="nn_rise", help="the expert: nn_rise, nn or computed_torque")
    dm.add_argument("--variant", default="stabilised_high_gain", help="its variant (default stabilised_high_gain)")
    dm.add_argument("--scenario", default="rl_followers", help="scenario (default rl_followers)")
    dm.add_argument("--episodes", type=int, default=10, help="rollouts (one Minari episode per rollout and agent)")
    dm.add_argument("--seed-start", type=int, default=DEMO_SEED_START,
                    help=f"rollout n uses reset seed SEED_START + n (default {DEMO_SEED_START}, far from the "
                         "evaluation seeds)")
    dm.add_argument("--action-noise", type=float, nargs=2, default=(0.0, 0.0), metavar=("SIGMA_V", "SIGMA_OMEGA"),
                    help="Gaussian noise on the executed command (labels stay the expert's)")
    dm.add_argument("--max-cycles", type=int, default=None, help="episode length in control samples")
    dm.add_argument("--out", required=True, metavar="DIR", help="datasets folder (MINARI_DATASETS_PATH for loading)")
    dm.add_argument("--dataset-id", default=None,
                    help="Minari dataset id (default rise-formation/SCENARIO/CONTROLLER-VARIANT-v0)")


def _add_list_parser(sub) -> None:
    """The ``list`` subcommand (the listing)."""
    _subcommand(sub, "list")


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

    _add_evaluate_parser(sub)
    _add_reproduce_parser(sub)
    _add_sweep_parser(sub)
    _add_tune_parser(sub)
    _add_stress_parser(sub)
    _add_replay_parser(sub)
    _add_demos_parser(sub)
    _add_list_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rise-formation``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "evaluate":
        return _cmd_evaluate(args, argv)
    if args.command == "reproduce":
        return _cmd_reproduce(args, argv)
    if args.command == "sweep":
        return _cmd_sweep(args)
    if args.command == "tune":
        return _cmd_tune(args, argv)
    if args.command == "stress":
        return _cmd_stress(args)
    if args.command == "replay":
        return _cmd_replay(args)
    if args.command == "demos":
        return _cmd_demos(args, argv)
    return _cmd_list(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
