"""``rise-formation reproduce``: the paper's Section IV, re-run and checked.

:func:`reproduce` runs the plan of :func:`plan` (Scenario I with and without
noise and disturbances for NN/RISE as printed and every stabilised variant,
the NN controller of [15] and the computed-torque bound; Scenario II with
static, moving and both kinds of obstacles; a sweep of a constant ``α``),
writes the figures (like Figs. 5-7, plus diagnostics), one JSON with every
number, and the reproduction report (``docs/reproduction.md`` is this report;
regenerating it is a maintainer step, ``docs/MAINTAINING.md``).
``reproduce(quick=True)`` (``rise-formation reproduce --quick``) runs the same
plan on seed 0 with every episode cut to :data:`QUICK_MAX_CYCLES` control
samples: a check that an install works end to end, not a reproduction.

Progress: the kernels are compiled (or loaded from the disk cache) once in
this process before the plan starts, with a ``compiling numba kernels``
message while numba compiles; the time estimate is then computed from the
finished evaluations only. Every report and JSON carries the package version,
the source commit and the physics fingerprint (:mod:`rise_formation_env._provenance`).

The report's verdicts are computed from the measured numbers (the criteria
are printed in the report); no number in it is typed in, except the paper's own
Table II (:data:`PAPER_TABLE_II`), which is labelled as the paper's.

By concern: :mod:`.reproduction_plan` (the runs and running them),
:mod:`.verdicts` (criteria and verdicts), :mod:`.reproduction_figures` (the
figures), :mod:`.reproduction_report` (the report, rendered from the Jinja2
template ``templates/reproduction.md.j2``); this module is the entry point
(:func:`reproduce`) and the videos.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import time
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..bench.evaluation import EvaluationResult
# the split modules' public names (and the helpers the tests reach as reproduce.X) stay importable from here
from .reproduction_figures import (  # noqa: F401
    avoidance_title, inside_caption, error_legend_handles, followers_inside_turn, plot_errors, plot_evaluation,
    running_mean, write_figures,
)
from .reproduction_plan import (  # noqa: F401
    ALPHA_SWEEP, DEFAULT_SEEDS_I, DEFAULT_SEEDS_II, PAPER_TABLE_II, QUICK_MAX_CYCLES, QUICK_SEEDS, SWEEP_HORIZON_S,
    Run, eta_text, execute, obstacle_subset, plan, run_plan, warm_up,
)
from .reproduction_report import error_table_md, render_report  # noqa: F401
from .verdicts import (  # noqa: F401
    AVOIDANCE_S_D, BOUNDED_GROWTH_MAX, CONVERGENCE_FALLING, CONVERGENCE_GROWTH_MAX, CONVERGENCE_RATIO, CRITERIA,
    Criterion, Verdict, format_verdicts, run_verdicts, verdicts_for,
)

__all__ = ["PAPER_TABLE_II", "Run", "plan", "run_plan", "reproduce", "write_figures", "render_report",
           "CRITERIA", "Criterion", "Verdict", "run_verdicts", "verdicts_for", "format_verdicts", "write_videos"]


# ---------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------


#: runs whose first seed ``reproduce --videos`` writes as a video (``<out>/videos/``).
VIDEO_RUNS = ("I_noisy/nn_rise/stabilised_high_gain", "I_noisy/nn_rise/paper", "I_noisy/nn/paper",
              "II_both/nn_rise/stabilised_high_gain")


def write_videos(results: Mapping[str, EvaluationResult], runs: Sequence[Run], out_dir: str,
                 progress: Callable[[str], None] | None = None) -> dict[str, str]:
    """MP4 of the first seed of each :data:`VIDEO_RUNS` run (25 fps at 2x speed) into ``out_dir/videos``."""
    from ..sim.config import load_scenario
    from .rendering import animate

    by_key = {r.key: r for r in runs}
    out = {}
    for key in VIDEO_RUNS:
        r, res = by_key.get(key), results.get(key)
        if r is None or res is None or not res.histories:
            continue
        path = os.path.join(out_dir, "videos", key.replace("/", "_") + ".mp4")
        v = animate(res.histories[0], path, load_scenario(r.scenario, **dict(r.overrides)), fps=25.0, speed=2.0,
                    title=f"{r.label}, seed {res.seeds[0]} (2x)")
        out[key] = v.path
        if progress:
            progress(f"video {v.path}: {v.n_frames} frames in {v.wall_time_s:.0f} s")
    return out


def _write_blob(path: str, blob: Mapping[str, Any]) -> None:
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(blob, fh, indent=1, allow_nan=False)


def reproduce(out_dir: str = "reproduce_out", report: str | None = None, seeds_i: str = DEFAULT_SEEDS_I,
              seeds_ii: str = DEFAULT_SEEDS_II, workers: int | None = None, max_cycles: int | None = None,
              progress: Callable[[str], None] | None = None, command: str | None = None,
              overrides: Mapping[str, Any] | None = None, quick: bool = False, videos: bool = False,
              engine: str = "local", address: str | None = None,
              stress: str | os.PathLike | Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None
              ) -> dict[str, Any]:
    """Run the plan, write figures, ``reproduce.json`` and the report.

    Args:
        out_dir: output folder (figures, JSON, the report unless ``report`` is given).
        report: report path (default ``<out_dir>/reproduction.md``). Figures are
            linked relative to it; if it lies outside ``out_dir`` they are copied
            to ``<report dir>/figures/``.
        seeds_i, seeds_ii: seeds of Scenario I and II.
        workers: parallel processes (default: the number of CPUs, at most 4).
        max_cycles: shorten every run (smoke tests only; the report then says so).
        overrides: env overrides for every run (e.g. ``{"robot.tau_max": 100.0}``).
        progress: line printer.
        command: the command line to quote in the report.
        quick: smoke run: both scenarios on seed :data:`QUICK_SEEDS` only, every
            episode cut to :data:`QUICK_MAX_CYCLES` samples unless ``max_cycles``
            is given (``seeds_i``/``seeds_ii`` are then ignored).
        videos: also write MP4s of the :data:`VIDEO_RUNS` into ``<out_dir>/videos/`` and link them
            from the report (needs the ``video`` extra).
        engine, address: where the runs execute (:func:`run_plan`); the numbers do not depend on it.
        stress: optional obstacle stress-suite results shown under Claim 3: the path of a
            ``rise-formation stress --json`` file, or its data (one ``StressReport.to_dict()`` or a list);
            read before the runs start.

    Returns:
        ``{"results": {key: EvaluationResult}, "figures": {...}, "report": path, "json": path, "wall_time_s": ...}``
    """
    t0 = time.perf_counter()
    if isinstance(stress, (str, os.PathLike)):
        with open(stress, encoding="utf-8") as fh:
            stress = json.load(fh)
    if quick:
        seeds_i = seeds_ii = QUICK_SEEDS
        max_cycles = QUICK_MAX_CYCLES if max_cycles is None else max_cycles
    os.makedirs(out_dir, exist_ok=True)
    cpus = os.cpu_count() or 1
    workers = max(1, min(cpus, 4)) if workers is None else max(1, int(workers))
    runs = plan(seeds_i, seeds_ii, max_cycles=max_cycles, overrides=overrides)
    if videos:
        from .rendering import require_video

        require_video(".mp4")  # fail before the runs, naming the 'video' extra
        runs = [dataclasses.replace(r, history=True) if r.key in VIDEO_RUNS else r for r in runs]
    if progress:
        progress(f"rise-formation reproduce: {len(runs)} evaluations on {workers} worker(s), "
                 f"Scenario I seeds {seeds_i}, Scenario II seeds {seeds_ii}")
    results = run_plan(runs, workers=workers, progress=progress, engine=engine, address=address)
    json_path = os.path.join(out_dir, "reproduce.json")
    # the runs' results first (rewritten whole at the end): a failing figure, video or report step
    # after minutes of runs never loses them (meta.complete says which file this is)
    _write_blob(json_path, {"meta": {"command": command or "rise-formation reproduce", "complete": False},
                            "runs": {r.key: {"group": r.group, "label": r.label, "command": r.command(),
                                             **results[r.key].to_dict()} for r in runs}})
    if progress:
        progress(f"writing figures to {out_dir}")
    figures = write_figures(results, out_dir)
    report_path = report or os.path.join(out_dir, "reproduction.md")
    report_dir = os.path.dirname(os.path.abspath(report_path))
    os.makedirs(report_dir, exist_ok=True)
    if os.path.abspath(report_dir) != os.path.abspath(out_dir):
        fig_dir = os.path.join(report_dir, "figures")
        os.makedirs(fig_dir, exist_ok=True)
        figures_for_report = {}
        for k, p in figures.items():
            dst = os.path.join(fig_dir, os.path.basename(p))
            shutil.copyfile(p, dst)
            figures_for_report[k] = dst
    else:
        figures_for_report = dict(figures)
    if isinstance(stress, Mapping) and stress.get("graded"):  # the graded suite's pass rate against difficulty
        from ..bench.graded import plot_pass_rate

        fig_dir = os.path.join(report_dir, "figures") if os.path.abspath(report_dir) != os.path.abspath(out_dir) \
            else out_dir
        os.makedirs(fig_dir, exist_ok=True)
        path = os.path.join(fig_dir, "fig_graded_pass_rate.png")
        plot_pass_rate(stress["graded"], path)
        figures_for_report["fig_graded_pass_rate"] = path
    from .._provenance import physics_fingerprint, provenance
    from ..sim.config import load_scenario

    wall = time.perf_counter() - t0
    meta = {
        "command": command or "rise-formation reproduce",
        **provenance(),
        "physics_fingerprint": physics_fingerprint(),
        "seeds_i": seeds_i,
        "seeds_ii": seeds_ii,
        "quick": bool(quick),
        "wall_time_s": wall,
        "cpus": cpus,
        "workers": workers,
        "platform": f"Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}",
        "tau_max": load_scenario("paper_scenario1", **dict(overrides or {})).robot.tau_max,
        "overrides": dict(overrides or {}),
        "max_cycles_override": max_cycles,
    }
    video_paths = write_videos(results, runs, out_dir, progress) if videos else {}
    text = render_report(results, runs, figures_for_report, report_dir, meta, stress=stress, videos=video_paths,
                         smoke=max_cycles is not None)
    with open(report_path, "w", encoding="utf-8") as fh:
        fh.write(text)
    verdicts = run_verdicts(results)
    blob = {
        "paper_table_ii": PAPER_TABLE_II,
        "meta": {**meta, "complete": True},
        "runs": {r.key: {"group": r.group, "label": r.label, "command": r.command(), **results[r.key].to_dict()}
                 for r in runs},
        "verdicts": {k: {ck: v.to_dict() for ck, v in vs.items()} for k, vs in verdicts.items()},
        "criteria": {ck: c.to_dict() for ck, c in CRITERIA.items()},
        "figures": {k: os.path.basename(p) for k, p in figures.items()},
    }
    _write_blob(json_path, blob)
    if progress:
        progress(f"done in {wall:.0f} s: {json_path}, {report_path}, {len(figures)} figures")
    return {"results": results, "figures": figures, "report": report_path, "json": json_path, "wall_time_s": wall,
            "runs": runs, "verdicts": verdicts, "videos": video_paths, "meta": meta}
