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
the source commit and the physics fingerprint (:mod:`._provenance`).

The report's verdicts are computed here from the measured numbers (the
criteria are printed in the report); no number in it is typed in, except the
paper's own Table II (:data:`PAPER_TABLE_II`), which is labelled as the paper's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import re
import shutil
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .evaluation import EvaluationResult, evaluate, parse_seeds
from .metrics import FINAL_WINDOW_S  # the final window (s) of the convergence criteria

__all__ = ["PAPER_TABLE_II", "Run", "plan", "run_plan", "reproduce", "write_figures", "render_report",
           "CRITERIA", "Criterion", "Verdict", "run_verdicts", "verdicts_for", "format_verdicts", "write_videos"]

#: Table II of the paper, as printed ("average steady-state formation errors").
#: These are the PAPER's numbers, not measurements of this implementation.
#: The NN controller's F4 separation error is printed as 0.077, ten times the
#: other entries of its row (possibly a misprint of 0.0077); it is copied as printed.
PAPER_TABLE_II: dict[str, dict[str, dict[str, float]]] = {
    "nn_rise": {
        "separation_error_m": {"F1": 0.0048, "F2": 0.0117, "F3": 0.0029, "F4": 0.0066, "F5": 0.0442},
        "bearing_error_rad": {"F1": 0.0030, "F2": 0.0069, "F3": 0.0037, "F4": 0.0049, "F5": 0.0449},
    },
    "nn": {
        "separation_error_m": {"F1": 0.0094, "F2": 0.0179, "F3": 0.0048, "F4": 0.077, "F5": 0.0462},
        "bearing_error_rad": {"F1": 0.0036, "F2": 0.0089, "F3": 0.0041, "F4": 0.0093, "F5": 0.0467},
    },
}

#: Default seeds: chosen so that the whole plan finishes within 10 minutes on a
#: 2-core machine (see the timing section of the report).
DEFAULT_SEEDS_I = "0-7"
DEFAULT_SEEDS_II = "0-7"

#: ``--quick``: seeds of both scenarios and the episode length (control samples, 5 s) of the smoke run.
QUICK_SEEDS = "0"
QUICK_MAX_CYCLES = 5000

#: Constant-alpha sweep (ideal Scenario I, ``SWEEP_HORIZON_S``): where does the RISE loop lose stability?
ALPHA_SWEEP = (5.0, 10.0, 15.0, 16.0, 17.0, 20.0, 30.0)
SWEEP_HORIZON_S = 5.0

#: Convergence criterion of the report: final-window error below this fraction of its peak ...
CONVERGENCE_RATIO = 0.1
#: ... and still falling: final window below this factor times the window before it ("flat" otherwise) ...
CONVERGENCE_FALLING = 0.9
#: ... and never growing by more than this factor over the window before it (Claim 1 and boundedness).
CONVERGENCE_GROWTH_MAX = 1.1
#: Runs with noise (boundedness): the final window at most this factor times the window before it. Looser
#: than :data:`CONVERGENCE_GROWTH_MAX`: the noise floor's 5 s mean itself wanders from window to window.
BOUNDED_GROWTH_MAX = 1.5
#: Obstacle distance ``s_d`` (m) below which avoidance is engaged (Claim 3 is vacuous otherwise).
AVOIDANCE_S_D = 1.5


@dataclass(frozen=True)
class Run:
    """One evaluation of the plan.

    Attributes:
        key: unique id (``group/controller/variant[+tag]``).
        group: ``I_noisy``, ``I_ideal``, ``II_static``, ``II_moving``, ``II_both``, ``alpha_sweep``.
        scenario: scenario name.
        controller, variant: as for :func:`rise_formation_env.controllers.make`.
        params: controller parameter overrides.
        overrides: env overrides.
        seeds: seed list.
        label: human-readable name.
        history: keep the first seed's history (figures).
        probe: record NN/RISE internals (weight norm, ``α``, ``β1``).
    """

    key: str
    group: str
    scenario: str
    controller: str
    variant: str
    params: Mapping[str, Any] = field(default_factory=dict)
    overrides: Mapping[str, Any] = field(default_factory=dict)
    seeds: tuple[int, ...] = (0,)
    label: str = ""
    history: bool = False
    probe: bool = False

    def command(self) -> str:
        """The ``rise-formation evaluate`` command that reproduces this run alone."""
        s = self.seeds
        seeds = f"{s[0]}-{s[-1]}" if len(s) > 1 and list(s) == list(range(s[0], s[-1] + 1)) else ",".join(map(str, s))
        parts = ["rise-formation evaluate", f"--scenario {self.scenario}", f"--controller {self.controller}",
                 f"--variant {self.variant}", f"--seeds {seeds}"]
        for k, v in self.params.items():
            parts.append(f"--param {k}={json.dumps(v) if not isinstance(v, str) else v}")
        for k, v in self.overrides.items():
            if k == "obstacles.circles":
                continue
            parts.append(f"--set {k}={json.dumps(v)}")
        if "obstacles.circles" in self.overrides:
            parts.append(f"--obstacles {self.group.split('_', 1)[1]}")
        return " ".join(parts)

    def cost(self) -> float:
        """Relative cost (simulated steps), for scheduling and the progress estimate."""
        from .config import load_scenario

        cfg = load_scenario(self.scenario, **self.overrides)
        return float(cfg.sim.max_cycles) * (1.0 + 0.15 * len(self.seeds))


def _variants(controller: str) -> list[str]:
    from . import controllers

    return list(controllers.available()[controller])


def obstacle_subset(scenario: str, which: str) -> list[dict]:
    """The circles of ``scenario`` that are ``static``, ``moving`` or ``both``."""
    from .config import load_scenario, to_dict

    circles = to_dict(load_scenario(scenario).obstacles.circles)
    if which == "both":
        return circles

    def moving(c):
        return bool(c.get("path")) or any(abs(x) > 0 for x in c.get("velocity", (0, 0)))

    return [c for c in circles if moving(c) == (which == "moving")]


#: NN [15] variants run beside NN/RISE (NN/RISE: every variant with noise, the paper's conditions).
NN_VARIANTS = ("paper", "stabilised", "stabilised_high_gain")
#: ... of which these also without noise (σ-modification, ``stabilised``, only matters under noise).
IDEAL_NN_VARIANTS = ("paper", "stabilised_high_gain")
#: NN/RISE variants also run without noise and disturbances (the convergence check); the other
#: single-switch variants run only with noise, to keep the plan within 10 minutes on 2 cores.
IDEAL_NN_RISE_VARIANTS = ("paper", "alpha_w_norm", "constant_alpha", "stabilised", "stabilised_high_gain")
#: Scenario II: (variant, params, tag, obstacle sets).
#: ``stabilised`` avoids with law (10) about the capped shifted set point; ``+law46`` puts the printed
#: avoidance law (46) back; ``+no_avoidance`` switches avoidance off (are the obstacles in the way at all?).
SCENARIO_II_RUNS = (
    ("paper", {}, "", ("static", "moving", "both")),
    ("stabilised", {}, "", ("static", "moving", "both")),
    ("stabilised", {"avoidance": "paper"}, "+law46", ("both",)),
    ("stabilised_high_gain", {}, "", ("both",)),
    ("stabilised", {"avoidance": None}, "+no_avoidance", ("both",)),
)


def plan(seeds_i: str | Sequence[int] = DEFAULT_SEEDS_I, seeds_ii: str | Sequence[int] = DEFAULT_SEEDS_II,
         max_cycles: int | None = None, overrides: Mapping[str, Any] | None = None) -> list[Run]:
    """The runs of ``rise-formation reproduce``.

    Args:
        seeds_i: seeds of Scenario I; seeds_ii: seeds of Scenario II.
        max_cycles: shorten every run to this many control samples (smoke tests only).
        overrides: env overrides applied to every run (``--set`` of ``reproduce``).
    """
    s1 = tuple(parse_seeds(seeds_i))
    s2 = tuple(parse_seeds(seeds_ii))
    mc = dict(overrides or {})
    if max_cycles is not None:
        mc["max_cycles"] = int(max_cycles)
    runs: list[Run] = []
    for group, scen, noise in (("I_noisy", "paper_scenario1", "with noise and disturbances"),
                               ("I_ideal", "paper_scenario1_ideal", "without noise and disturbances")):
        nn_vars = [v for v in NN_VARIANTS if v in _variants("nn") and (group == "I_noisy" or v in IDEAL_NN_VARIANTS)]
        rise_vars = _variants("nn_rise") if group == "I_noisy" else [
            v for v in _variants("nn_rise") if v in IDEAL_NN_RISE_VARIANTS]
        for ctrl, variants in (("nn_rise", rise_vars), ("nn", nn_vars),
                               ("computed_torque", ["paper"])):
            for var in variants:
                runs.append(Run(
                    key=f"{group}/{ctrl}/{var}", group=group, scenario=scen, controller=ctrl, variant=var,
                    overrides=dict(mc), seeds=s1, label=f"{ctrl} [{var}], Scenario I {noise}",
                    history=(var in ("paper", "stabilised")), probe=ctrl in ("nn_rise", "nn"),
                ))
    for which in ("static", "moving", "both"):
        group = f"II_{which}"
        ov = dict(mc)
        ov["obstacles.circles"] = obstacle_subset("paper_scenario2", which)
        for var, params, tag, sets in SCENARIO_II_RUNS:
            if which not in sets:
                continue
            runs.append(Run(
                key=f"{group}/nn_rise/{var}{tag}", group=group, scenario="paper_scenario2", controller="nn_rise",
                variant=var, params=params, overrides=ov, seeds=s2,
                label=f"nn_rise [{var}{tag}], Scenario II, {which} obstacles",
                history=(which == "both") or (var == "paper"),
            ))
    sweep_cycles = int(round(SWEEP_HORIZON_S / 0.001)) if max_cycles is None else int(max_cycles)
    for a0 in ALPHA_SWEEP:
        runs.append(Run(
            key=f"alpha_sweep/nn_rise/constant_alpha[{a0:g}]", group="alpha_sweep",
            scenario="paper_scenario1_ideal", controller="nn_rise", variant="constant_alpha",
            params={"alpha0": a0}, overrides={**dict(overrides or {}), "max_cycles": sweep_cycles}, seeds=(s1[0],),
            label=f"nn_rise, constant alpha = {a0:g}, Scenario I without noise, {SWEEP_HORIZON_S:g} s",
        ))
    return runs


# ---------------------------------------------------------------------------
# Running
# ---------------------------------------------------------------------------


def _probe(policy) -> dict[str, np.ndarray]:
    from .controllers import laws

    out = {"W_norm": laws.frobenius_norm(policy.W)}
    for name in ("last_alpha", "last_beta1"):
        v = getattr(policy, name, None)
        if v is not None:
            out[name[5:]] = np.asarray(v)
    return out


def execute(run: Run) -> EvaluationResult:
    """Evaluate one run (in a worker process); keep a thinned first-seed history if asked."""
    res = evaluate(run.controller, run.scenario, list(run.seeds), run.variant, params=dict(run.params),
                   probe=_probe if run.probe else None, probe_stride=10, pose_stride=20,
                   **dict(run.overrides))
    res.histories = [res.histories[0].downsample(20)] if run.history and res.histories else []
    return res


def eta_text(elapsed_s: float, done_cost: float, total_cost: float) -> str:
    """``about N s left``, extrapolated from the finished work only (``estimating`` before any finished).

    ``done_cost``: the work the finished runs did (compilation excluded: the
    kernels are compiled before the clock starts); ``total_cost``: that plus the
    unfinished runs' work if they all run to the end, so the estimate errs long.
    """
    if done_cost <= 0:
        return "estimating the time left"
    left = elapsed_s * max(total_cost - done_cost, 0.0) / done_cost
    return f"about {left:.0f} s left"


def warm_up(runs: Sequence[Run], progress: Callable[[str], None] | None = None) -> float:
    """Compile (or load from the disk cache) every kernel the runs use, in this process; returns the wall seconds.

    One eight-sample evaluation per distinct (controller, scenario, batch or single
    seed), on the run's seeds (large batches also compile the ``prange`` kernels,
    which the serial/parallel tuner tries in its first samples); with the ``fork`` start method the worker processes inherit the
    compiled kernels, otherwise they load them from the cache written here.
    While numba compiles, ``progress`` gets ``compiling numba kernels ...``.
    """
    from ._numba_cache import reporting_compilation

    t0 = time.perf_counter()
    seen: set[tuple[str, str, bool]] = set()
    with reporting_compilation(progress):
        for r in runs:
            key = (r.controller, r.scenario, len(r.seeds) > 1)
            if key in seen:
                continue
            seen.add(key)
            evaluate(r.controller, r.scenario, list(r.seeds), r.variant, params=dict(r.params),
                     **{**dict(r.overrides), "max_cycles": 8})
    return time.perf_counter() - t0


def run_plan(runs: Sequence[Run], workers: int = 2,
             progress: Callable[[str], None] | None = None, engine: str = "local",
             address: str | None = None) -> dict[str, EvaluationResult]:
    """Run every :class:`Run`, ``workers`` at a time (processes), longest first.

    Results do not depend on ``workers`` or ``engine`` (each run is deterministic
    given its seeds). ``engine="ray"`` submits the runs as Ray tasks through
    :func:`rise_formation_env.sweep.run_tasks` (``address``: a running cluster;
    default a local Ray instance with ``workers`` CPUs).
    """
    order = sorted(runs, key=lambda r: -r.cost())
    left_cost = sum(r.cost() for r in runs)  # of the unfinished runs, as if they all ran to the end
    done_work = 0.0  # cost of what the finished runs actually simulated (a diverged batch stops early)
    results: dict[str, EvaluationResult] = {}
    warm_up(runs, progress)  # compile before the clock: the estimate below sees finished work only
    t0 = time.perf_counter()

    def report(r: Run, res: EvaluationResult) -> None:
        nonlocal done_work, left_cost
        left_cost -= r.cost()
        ran = max((ps.get("sim_time_s") or 0.0 for ps in res.per_seed), default=0.0)
        done_work += r.cost() * min(1.0, ran / res.horizon_s) if res.horizon_s > 0 else r.cost()
        if progress is not None:
            el = time.perf_counter() - t0
            progress(f"[{len(results):2d}/{len(runs)}] {el:6.1f} s  {r.key:<55s} "
                     f"{res.wall_time_s:6.1f} s"
                     f"{'  diverged ' + str(res.diverged['count']) + '/' + str(len(r.seeds)) if res.diverged['count'] else ''}"
                     f"   ({eta_text(el, done_work, done_work + left_cost)})")

    if engine != "local":
        from .sweep import run_tasks

        for i, res in run_tasks(execute, order, engine=engine, address=address, workers=workers):
            if isinstance(res, BaseException):
                raise res
            results[order[i].key] = res
            report(order[i], res)
        return {r.key: results[r.key] for r in runs}
    if workers <= 1:
        for r in order:
            results[r.key] = execute(r)
            report(r, results[r.key])
        return results
    import multiprocessing as mp

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else mp.get_context()
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending = {pool.submit(execute, r): r for r in order}
        last_beat = time.perf_counter()
        while pending:
            done, _ = wait(pending, timeout=15.0, return_when=FIRST_COMPLETED)
            for fut in done:
                r = pending.pop(fut)
                results[r.key] = fut.result()
                report(r, results[r.key])
            if not done and progress is not None and time.perf_counter() - last_beat > 14.0:
                el = time.perf_counter() - t0
                progress(f"      {el:6.1f} s  ... {len(pending)} runs left "
                         f"({eta_text(el, done_work, done_work + left_cost)})")
            last_beat = time.perf_counter() if done else last_beat
    return {r.key: results[r.key] for r in runs}


# ---------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure


def _trajectories(h) -> dict[str, np.ndarray]:
    return {n: h.pose[:, k, :2] for k, n in enumerate(h.robots)}


def _parents(graph_names, parent) -> dict[str, str | None]:
    return {n: (graph_names[p] if p >= 0 else None) for n, p in zip(graph_names, parent)}


def _graph(scenario: str):
    from .config import load_scenario
    from .formation import build_graph

    return build_graph(load_scenario(scenario).formation)


def plot_errors(ax_sep, ax_brg, h, title: str = "", legend: bool = True, smooth: bool = False) -> None:
    """Fig. 6-style error histories of one episode: ``L_d - L`` and ``Psi_d - Psi`` per follower.

    Traces are drawn largest first (the follower with the largest RMS error at the bottom). With
    ``smooth`` (runs with sensor noise) and a run of at least 20 windows, the raw samples are faint and
    a running mean over :data:`SMOOTH_WINDOW_S` is drawn on top, so that each follower stays readable. ``legend``: one legend
    above the separation panel, off the data (``False``: build a figure-level one with
    :func:`error_legend_handles`).
    """
    from .rendering import robot_color

    # a run shorter than 20 windows (a divergence within seconds) is drawn raw: a mean would hide it
    noisy = smooth and len(h.t) > 1 and float(h.t[-1] - h.t[0]) >= 20 * SMOOTH_WINDOW_S
    order = sorted(h.followers, key=lambda f: -float(np.sqrt(np.nanmean(h.separation_error[:, h.robots.index(f)] ** 2))))
    n_win = max(1, int(round(SMOOTH_WINDOW_S / float(np.median(np.diff(h.t))))) if len(h.t) > 1 else 1)
    for z, f in enumerate(order):
        k = h.robots.index(f)
        c = robot_color(k)
        for ax, e in ((ax_sep, h.separation_error[:, k]), (ax_brg, h.bearing_error[:, k])):
            if noisy:
                ax.plot(h.t, e, color=c, lw=0.4, alpha=0.3, zorder=2)
                ax.plot(h.t, running_mean(e, n_win), color=c, lw=1.1, label=f, zorder=10 + z)
            else:
                ax.plot(h.t, e, color=c, lw=0.9, label=f, zorder=2 + z)
    ax_sep.set_ylabel("separation error (m)")
    ax_brg.set_ylabel("bearing error (rad)")
    ax_brg.set_xlabel("t (s)")
    if h.diverged and h.divergence_time is not None:
        for ax in (ax_sep, ax_brg):
            ax.axvline(h.divergence_time, color="k", ls="--", lw=0.8)
        ax_sep.text(h.divergence_time, ax_sep.get_ylim()[1], f"diverged at {h.divergence_time:.2f} s ", va="top",
                    ha="right", fontsize=7)
    ax_sep.set_title(title, fontsize=9)
    for ax in (ax_sep, ax_brg):
        ax.grid(True, color="#e6e6e6", lw=0.6)
    if legend:
        handles = error_legend_handles(h, noisy)
        cols = min(len(handles), len(h.followers))
        rows = -(-len(handles) // cols)
        handles = [handles[r * cols + c] for c in range(cols) for r in range(rows) if r * cols + c < len(handles)]
        ax_sep.legend(handles=handles, fontsize=7, ncol=cols, loc="lower center",
                      bbox_to_anchor=(0.5, 1.0 if not title else 1.12), frameon=False)


#: Running-mean window (s) drawn over noisy error traces (figures only; metrics use the raw samples).
SMOOTH_WINDOW_S = 0.5


def running_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centred running mean of ``x`` (T,) over ``n`` samples (shorter windows at the ends)."""
    x = np.asarray(x, float)
    if n <= 1 or len(x) < 2:
        return x.copy()
    c = np.concatenate(([0.0], np.cumsum(x)))
    i = np.arange(len(x))
    lo = np.clip(i - n // 2, 0, len(x))
    hi = np.clip(i - n // 2 + n, 0, len(x))
    return (c[hi] - c[lo]) / (hi - lo)


def error_legend_handles(h, smoothed: bool = False) -> list:
    """One legend entry per follower of ``h`` (proxy lines in the robots' colours), and the raw /
    running-mean styles of :func:`plot_errors` when ``smoothed``."""
    from matplotlib.lines import Line2D

    from .rendering import robot_color

    out = [Line2D([], [], color=robot_color(h.robots.index(f)), lw=1.2, label=f) for f in h.followers]
    if smoothed:
        out.append(Line2D([], [], color="#606060", lw=0.4, alpha=0.4, label="raw samples"))
        out.append(Line2D([], [], color="#606060", lw=1.1, label=f"{SMOOTH_WINDOW_S:g} s running mean"))
    return out


def followers_inside_turn(h, t0: float, t1: float, tol: float = 0.25) -> tuple[str, list[str]]:
    """Which followers fly on the inside of the turn between ``t0`` and ``t1`` (s), from the trajectory.

    The turn direction is the sign of the root's heading change over ``[t0, t1]``; a follower is
    inside when, at ``t0``, its lateral offset from the root (left of the root's heading positive, m)
    points towards the turn by more than ``tol``. Returns (``"left"``/``"right"``, the inside followers,
    innermost first). Needs the root in ``h.robots`` (it is recorded first).
    """
    if not len(h.pose_t) or h.robots[0] in h.followers:
        return "", []
    i0 = int(min(np.searchsorted(h.pose_t, t0), len(h.pose_t) - 1))
    i1 = int(min(np.searchsorted(h.pose_t, t1), len(h.pose_t) - 1))
    th = np.unwrap(h.pose[i0:i1 + 1, 0, 2])
    turn = float(th[-1] - th[0]) if len(th) > 1 else 0.0
    if abs(turn) < 1e-3:
        return "", []
    sign = 1.0 if turn > 0 else -1.0
    c, s_ = np.cos(h.pose[i0, 0, 2]), np.sin(h.pose[i0, 0, 2])
    inward = {}
    for f in h.followers:
        k = h.robots.index(f)
        dx, dy = h.pose[i0, k, 0] - h.pose[i0, 0, 0], h.pose[i0, k, 1] - h.pose[i0, 0, 1]
        inward[f] = sign * (-s_ * dx + c * dy)
    inside = sorted((f for f, d in inward.items() if d > tol), key=lambda f: -inward[f])
    return ("left" if sign > 0 else "right"), inside


def _names_text(names: Sequence[str]) -> str:
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _inside_caption(direction: str, inside: Sequence[str], tm: float) -> str:
    if not inside:
        return ""
    who = f"{inside[0]} (innermost)" + (f" and {_names_text(inside[1:])}" if len(inside) > 1 else "")
    return f"{who} on the inside of the {direction} turn, near t = {tm:g} s"


def _save(fig, path: str) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def plot_evaluation(res: EvaluationResult, path: str) -> str:
    """Trajectories and error histories of the first recorded seed of ``res`` (``evaluate --plot``)."""
    from .rendering import plot_trajectories

    Figure = _mpl()
    h = res.histories[0]
    fig = Figure(figsize=(12, 5), layout="constrained")
    gs = fig.add_gridspec(2, 2, width_ratios=(1.1, 1))
    ax = fig.add_subplot(gs[:, 0])
    g = _graph_from_result(res)
    circles, radius = _circles_for(res, h)
    plot_trajectories(ax, _trajectories(h), _parents(g.names, g.parent), circles=circles, circle_radius=radius,
                      title=f"{res.controller} [{res.variant}] on {res.scenario}, seed {res.seeds[0]}")
    plot_errors(fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, 1]), h, smooth=_noisy(res))
    return _save(fig, path)


def _graph_from_result(res: EvaluationResult):
    from .config import load_scenario
    from .formation import build_graph

    return build_graph(load_scenario(res.scenario, **_json_overrides(res.overrides)).formation)


def _json_overrides(ov: Mapping[str, Any]) -> dict[str, Any]:
    return dict(ov)


def _circles_for(res: EvaluationResult, h):
    from .config import load_scenario
    from .obstacles import circle_positions, compile_obstacles

    cfg = load_scenario(res.scenario, **_json_overrides(res.overrides))
    arrs = compile_obstacles(cfg.obstacles)
    if arrs.n_circles == 0:
        return None, None
    pos = circle_positions(arrs, np.asarray(h.pose_t, dtype=float))  # (P, M, 2)
    return pos, arrs.radius


def _first_turn(scenario: str = "paper_scenario1"):
    from .config import load_scenario

    turns = load_scenario(scenario).reference.turns
    return turns[0] if turns else None


def _turn_inset(ax, h, half_width: float = 4.0, scenario: str = "paper_scenario1") -> str:
    """Enlarge the paths of the followers inside the scenario's first turn around its middle (as Fig. 5
    does); returns the inset's caption (computed from the trajectory, ``""`` if there is no inset)."""
    from .rendering import robot_color

    turn = _first_turn(scenario)
    if turn is None or len(h.pose_t) < 2:
        return ""
    tm = turn.t0 + 0.5 * turn.duration
    if h.pose_t[-1] < turn.t0 + turn.duration:
        return ""
    direction, inside = followers_inside_turn(h, turn.t0, turn.t0 + turn.duration)
    cols = [h.robots.index(n) for n in inside]
    if not cols:
        return ""
    i = int(np.searchsorted(h.pose_t, tm))
    cx, cy = h.pose[i, cols, 0].mean(), h.pose[i, cols, 1].mean()
    ins = ax.inset_axes([0.36, 0.1, 0.4, 0.45])
    for c in cols:
        ins.plot(h.pose[:, c, 0], h.pose[:, c, 1], color=robot_color(c), lw=1.0)
    ins.set_xlim(cx - half_width, cx + half_width)
    ins.set_ylim(cy - half_width, cy + half_width)
    ins.set_aspect("equal", adjustable="box")
    ins.tick_params(labelsize=6)
    caption = _inside_caption(direction, inside, tm)
    ins.set_title(f"{_names_text(inside)}, t ≈ {tm:g} s", fontsize=7)
    ax.indicate_inset_zoom(ins, edgecolor="#808080")
    return caption


def _seed_shown(res: EvaluationResult) -> str:
    return f"seed {res.seeds[0]}"


def _n_seeds(res: EvaluationResult) -> str:
    n = len(res.seeds)
    return f"{n} seed{'s' if n != 1 else ''}"


def _avoidance_title(key: str, res: EvaluationResult, h) -> str:
    """Fig. 7 panel title: what the shown seed did (diverged, collided or ran) and the verdict over all seeds."""
    name = key.split("/", 1)[1]
    if h.diverged:
        t = f" at {h.divergence_time:.2f} s" if h.divergence_time is not None else ""
        shown = f"diverged{t}" + (f" ({h.divergence_cause})" if h.divergence_cause else "")
    elif getattr(h, "ended", "horizon") == "collision" or bool(np.any(h.collision)):
        shown = f"collided (first at {h.t[int(np.argmax(np.any(h.collision, axis=1)))]:.2f} s)"
    else:
        shown = f"ran {h.t[-1]:.0f} s"
    vd = verdicts_for(res).get("avoidance")
    mc = res.min_clearance_m
    stats = (f"{res.collisions['total']} collisions, min clearance {_num(mc['obstacles'], 3)} m to obstacles, "
             f"{_num(mc['robots'], 3)} m to robots") if not res.diverged["count"] else \
        _div_text(res).replace("**", "")
    verdict = f" — {vd.verdict}" if vd is not None else ""
    return f"{name}: {_seed_shown(res)} {shown}; over {_n_seeds(res)}: {stats}{verdict}"


def write_figures(results: Mapping[str, EvaluationResult], out_dir: str) -> dict[str, str]:
    """Write the PNG figures; returns ``name -> path``."""
    from .rendering import plot_trajectories

    Figure = _mpl()
    os.makedirs(out_dir, exist_ok=True)
    out: dict[str, str] = {}
    g = _graph("paper_scenario1")
    parents = _parents(g.names, g.parent)

    def hist(key):
        r = results.get(key)
        return r.histories[0] if r is not None and r.histories else None

    # Fig. 5: trajectories, Scenario I with noise
    from .rendering import trajectory_legend_handles

    panels = [(k, lab) for k, lab in (("I_noisy/nn_rise/stabilised", "NN/RISE [stabilised]"),
                                      ("I_noisy/nn/paper", "NN [15] [paper]"),
                                      ("I_noisy/nn_rise/paper", "NN/RISE [paper, as printed]")) if hist(k) is not None]
    if panels:
        fig = Figure(figsize=(5.2 * len(panels) + 1.4, 5.4), layout="constrained")
        captions = []
        for i, (k, lab) in enumerate(panels):
            h = hist(k)
            ax = fig.add_subplot(1, len(panels), i + 1)
            extra = f", diverged at {h.divergence_time:.2f} s" if h.diverged and h.divergence_time is not None else ""
            plot_trajectories(ax, _trajectories(h), parents, legend=None,
                              title=f"{lab}, {_seed_shown(results[k])}{extra}")
            cap = _turn_inset(ax, h)
            if cap:
                captions.append(cap)
        fig.legend(handles=trajectory_legend_handles(g.names, links=True), loc="outside right upper", fontsize=8)
        fig.suptitle("Trajectories, Scenario I with noise and disturbances (cf. Fig. 5)"
                     + (f"; inset: {captions[0]}" if captions else ""))
        out["fig5_trajectories"] = _save(fig, os.path.join(out_dir, "fig5_trajectories.png"))

    # Fig. 6: error histories
    def error_panels(choices, title, name):
        panels = [(k, lab) for k, lab in choices if hist(k) is not None]
        if not panels:
            return
        fig = Figure(figsize=(4.6 * len(panels), 5.8), layout="constrained")
        gs = fig.add_gridspec(2, len(panels))
        for i, (k, lab) in enumerate(panels):
            plot_errors(fig.add_subplot(gs[0, i]), fig.add_subplot(gs[1, i]), hist(k),
                        f"{lab}, {_seed_shown(results[k])}", legend=False, smooth=_noisy(results[k]))
        h0 = hist(panels[0][0])
        handles = error_legend_handles(h0, smoothed=any(_noisy(results[k]) for k, _ in panels))
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
        fig.suptitle(title)
        out[name] = _save(fig, os.path.join(out_dir, f"{name}.png"))

    error_panels((("I_noisy/nn_rise/stabilised", "NN/RISE [stabilised], noise on"),
                  ("I_noisy/nn/paper", "NN [15] [paper], noise on"),
                  ("I_ideal/nn_rise/stabilised", "NN/RISE [stabilised], noise off"),
                  ("I_ideal/nn/paper", "NN [15] [paper], noise off")),
                 "Formation errors, Scenario I (cf. Fig. 6); true geometry", "fig6_errors")
    # Fig. 6b: the printed laws
    error_panels((("I_noisy/nn_rise/paper", "NN/RISE [paper], noise on"),
                  ("I_ideal/nn_rise/paper", "NN/RISE [paper], noise off"),
                  ("I_noisy/nn_rise/stabilised", "NN/RISE [stabilised], noise on")),
                 "The printed NN/RISE laws vs the stabilised variant, Scenario I", "fig6b_errors_paper_laws")

    # Fig. 7: obstacle avoidance
    keys = [k for k in ("II_both/nn_rise/stabilised", "II_both/nn_rise/stabilised_high_gain",
                        "II_both/nn_rise/stabilised+law46", "II_both/nn_rise/stabilised+no_avoidance",
                        "II_both/nn_rise/paper")
            if hist(k) is not None]
    if keys:
        fig = Figure(figsize=(13, 3.5 * len(keys)), layout="constrained")
        for i, k in enumerate(keys):
            h, res = hist(k), results[k]
            ax = fig.add_subplot(len(keys), 1, i + 1)
            circles, radius = _circles_for(res, h)
            plot_trajectories(ax, _trajectories(h), parents, circles=circles, circle_radius=radius,
                              title=_avoidance_title(k, res, h))
            ax.title.set_fontsize(9)
        fig.suptitle("Scenario II: static and moving obstacles (cf. Fig. 7); paths of the seed shown, "
                     "statistics over all seeds")
        out["fig7_avoidance"] = _save(fig, os.path.join(out_dir, "fig7_avoidance.png"))

    # Diagnostics: alpha, beta1, ||W|| of the printed law and of the stabilised variant
    diag = [(k, lab) for k, lab in (("I_noisy/nn_rise/paper", "NN/RISE [paper], noise on"),
                                    ("I_ideal/nn_rise/paper", "NN/RISE [paper], noise off"),
                                    ("I_noisy/nn_rise/stabilised", "NN/RISE [stabilised], noise on"),
                                    ("I_noisy/nn/paper", "NN [15] [paper], noise on"))
            if hist(k) is not None and hist(k).extra]
    if diag:
        from .rendering import robot_color

        fig = Figure(figsize=(4.6 * len(diag), 7), layout="constrained")
        gs = fig.add_gridspec(3, len(diag))
        for i, (k, lab) in enumerate(diag):
            h = hist(k)
            ex = h.extra
            for row, (name, ylabel) in enumerate((("alpha", "α(t)"), ("beta1", "β1(t)"), ("W_norm", "‖Ŵ‖_F"))):
                ax = fig.add_subplot(gs[row, i])
                if name in ex:
                    for j, rn in enumerate(h.robots):
                        ax.plot(ex["t"], ex[name][:, j], color=robot_color(j), lw=0.8, label=rn)
                else:
                    ax.text(0.5, 0.5, "not used by this controller", ha="center", va="center",
                            transform=ax.transAxes, fontsize=8)
                ax.set_ylabel(ylabel)
                ax.grid(True, color="#e6e6e6", lw=0.6)
                if row == 0:
                    ax.set_title(lab, fontsize=9)
                    if ax.lines:
                        ax.legend(fontsize=6, ncol=3)
                if row == 2:
                    ax.set_xlabel("t (s)")
        fig.suptitle(f"Controller internals (sampled every 10 ms), {_seed_shown(results[diag[0][0]])}")
        out["fig_diagnostics"] = _save(fig, os.path.join(out_dir, "fig_diagnostics.png"))

    # alpha sweep
    sweep = sorted(((k, r) for k, r in results.items() if k.startswith("alpha_sweep/")),
                   key=lambda kr: kr[1].params.get("alpha0", 0))
    if sweep:
        fig = Figure(figsize=(6, 3.5), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        a = [r.params["alpha0"] for _, r in sweep]
        tdiv = [r.per_seed[0]["sim_time_s"] for _, r in sweep]
        colors = ["#2e86c1" if r.completed_seeds else "#c0392b" for _, r in sweep]
        ax.bar([f"{x:g}" for x in a], tdiv, color=colors)
        ax.set_xlabel("constant α")
        ax.set_ylabel("time until the run ended (s)")
        ax.set_title(f"NN/RISE with constant α, Scenario I without noise, {_seed_shown(sweep[0][1])} "
                     "(red: ended early)", fontsize=9)
        out["fig_alpha_sweep"] = _save(fig, os.path.join(out_dir, "fig_alpha_sweep.png"))
    return out


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------


def _num(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(x)
    x = float(x)
    if not math.isfinite(x):
        return "∞" if x > 0 else "—"
    return f"{x:.{digits}f}"


def _sci(x: Any) -> str:
    """Small numbers in scientific notation (error floors), others as :func:`_num`."""
    if x is None or not math.isfinite(float(x)):
        return _num(x)
    x = float(x)
    return f"{x:.1e}" if 0 < abs(x) < 1e-3 else _num(x)


def _seed_text(seeds: Sequence[int]) -> str:
    s = list(seeds)
    if len(s) > 1 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))


def _div_text(res: EvaluationResult) -> str:
    """How many seeds ended early and why: ``0/4`` or ``**diverged 1/4** at 2.8 s (cause); **collision ...**``."""
    n = len(res.seeds)
    rows = res.diverged["per_seed"]
    parts = []
    for kind in ("diverged", "policy", "collision"):
        sel = [(r, ps) for r, ps in zip(rows, res.per_seed) if r["ended"] == kind]
        if not sel:
            continue
        times = [(r["time_s"] if r["time_s"] is not None else ps["sim_time_s"]) for r, ps in sel]
        times = [t for t in times if t is not None]
        t = (f" at {min(times):.2f} s" if min(times) == max(times) else f" at {min(times):.2f}–{max(times):.2f} s") \
            if times else ""
        causes = sorted({r["cause"] for r, _ in sel if r["cause"]})
        label = {"diverged": "diverged", "policy": "non-finite action", "collision": "collision"}[kind]
        parts.append(f"**{label} {len(sel)}/{n}**{t}" + (f" ({'; '.join(causes)})" if causes else ""))
    return "; ".join(parts) if parts else f"0/{n}"


def _cell(pf: Mapping[str, Any], key: str, n_total: int) -> str:
    m, s, k = pf.get(key), pf.get(key + "_std"), pf.get("n_seeds", 0)
    if m is None:
        return "—"
    if k == 1:
        return f"{_num(m)} (1 seed)" if n_total > 1 else _num(m)
    return f"{_num(m)} ± {_num(s)}"


def error_table_md(rows: Sequence[tuple[str, EvaluationResult | None]], key: str, followers: Sequence[str],
                   paper_rows: Sequence[tuple[str, Mapping[str, float]]] = ()) -> str:
    """A markdown table: one row per (label, result), columns = followers, mean ± std."""
    unit = "m" if key.startswith("separation") else "rad"
    head = f"| {key.split('_')[0]} error ({unit}) | " + " | ".join(followers) + " | ended early |"
    lines = [head, "|" + "---|" * (len(followers) + 2)]
    for label, vals in paper_rows:
        lines.append(f"| *paper, Table II: {label}* | " + " | ".join(f"*{_num(vals.get(f))}*" for f in followers)
                     + " | |")
    for label, res in rows:
        if res is None:
            continue
        cells = [_cell(res.per_follower.get(f, {}), key, len(res.seeds)) for f in followers]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {_md_cell(_div_text(res))} |")
    return "\n".join(lines)


def _window_scan(res: EvaluationResult, growth_max: float = CONVERGENCE_GROWTH_MAX) -> dict[str, Any]:
    """Per follower and error: last-window / peak ratio, growth and flatness of the last window
    (:func:`rise_formation_env.metrics.convergence_summary`, means over seeds)."""
    high: dict[str, float] = {}
    grew: list[str] = []
    flat: list[str] = []
    worst, floor_sep, floor_brg = 0.0, 0.0, 0.0
    for f, pf in res.per_follower.items():
        for q in ("separation", "bearing"):
            u = "_m" if q == "separation" else "_rad"
            peak, fin, prev = (pf.get(f"{p}_{q}_error{u}") for p in ("peak", "final", "previous"))
            if peak is None or fin is None:
                continue
            ratio = fin / peak if peak > 0 else 0.0
            worst = max(worst, ratio)
            if q == "separation":
                floor_sep = max(floor_sep, fin)
            else:
                floor_brg = max(floor_brg, fin)
            if ratio > CONVERGENCE_RATIO:
                high[f] = max(high.get(f, 0.0), ratio)
            if prev is not None and fin > growth_max * prev:
                grew.append(f"{f} {q[:3]}.")
            elif prev is not None and fin > CONVERGENCE_FALLING * prev:
                flat.append(f)
    levels = f"last-{FINAL_WINDOW_S:g}-s mean up to {_sci(floor_sep)} m / {_sci(floor_brg)} rad"
    return {"high": high, "grew": grew, "flat": flat, "worst": worst, "levels": levels}


def convergence_verdict(res: EvaluationResult) -> tuple[str, str]:
    """Claim 1 on one run: ``converges`` / ``residual`` / ``fails``, with the numbers behind it.

    ``converges``: every follower's error over the last 5 s is below
    :data:`CONVERGENCE_RATIO` of its peak and still falling (below 0.9 x the
    5 s before); ``residual``: below that fraction of the peak but flat (a
    floor; the largest one is quoted); ``fails``: an episode ended early, an
    error stays above the fraction, or grows by more than 10 % at the end.
    The report applies it to noise-free runs (:data:`CRITERIA` ``"convergence"``).
    """
    n = len(res.seeds)
    if len(res.completed_seeds) < n:
        return "fails", f"only {len(res.completed_seeds)}/{n} seeds ran to the end: {_div_text(res)}"
    w = _window_scan(res)
    high, grew, flat, levels = w["high"], w["grew"], w["flat"], w["levels"]
    if high or grew:
        parts = []
        if high:
            parts.append(f"{', '.join(high)} stay above {CONVERGENCE_RATIO * 100:.0f} % of the peak "
                         f"(last 5 s / peak up to {max(high.values()) * 100:.0f} %)")
        if grew:
            parts.append(f"growing > 10 % in the last 5 s: {', '.join(grew)}")
        return "fails", "; ".join(parts) + f"; {levels}"
    if flat:
        return "residual", (f"falls to ≤ {w['worst'] * 100:.2g} % of the peak, then flat (±10 %) in the last 10 s "
                            f"for {', '.join(dict.fromkeys(flat))}: {levels}")
    return "converges", f"falls to ≤ {w['worst'] * 100:.2g} % of the peak and still falling: {levels}"


def boundedness_verdict(res: EvaluationResult) -> tuple[str, str]:
    """Runs with measurement noise: ``bounded`` (every seed ran to the end and no error's last-5-s
    mean exceeds :data:`BOUNDED_GROWTH_MAX` times the 5 s before; the floor is quoted) or ``fails``.

    Noise puts a floor under any controller's error, so the asymptotic criterion of Claim 1
    (:func:`convergence_verdict`) is not applied to these runs (:data:`CRITERIA` ``"boundedness"``).
    """
    n = len(res.seeds)
    if len(res.completed_seeds) < n:
        return "fails", f"only {len(res.completed_seeds)}/{n} seeds ran to the end: {_div_text(res)}"
    w = _window_scan(res, BOUNDED_GROWTH_MAX)
    if w["grew"]:
        return "fails", (f"growing > {_pct(BOUNDED_GROWTH_MAX - 1)} in the last 5 s: {', '.join(w['grew'])}; "
                         f"{w['levels']}")
    return "bounded", f"ran to the end, not growing: {w['levels']}"


def comparison_verdict(a: EvaluationResult, b: EvaluationResult) -> tuple[str, list[str], list[str]]:
    """Is ``a`` (NN/RISE) below ``b`` (NN) for every follower, both errors?

    Returns (``holds``/``fails``/``undefined``, the followers where it fails,
    the ones where the difference exceeds two standard errors in ``a``'s favour).
    """
    if not a.completed_seeds or not b.completed_seeds:
        return "undefined", [], []
    fails, sig = [], []
    for f in a.per_follower:
        ok_all = True
        sig_all = True
        for key in ("separation_error_m", "bearing_error_rad"):
            ma, mb = a.per_follower[f][key], b.per_follower[f][key]
            sa, sb = a.per_follower[f][key + "_std"] or 0.0, b.per_follower[f][key + "_std"] or 0.0
            if ma is None or mb is None:
                ok_all = sig_all = False
                continue
            if not ma < mb:
                ok_all = False
            se = math.sqrt(sa**2 / max(len(a.completed_seeds), 1) + sb**2 / max(len(b.completed_seeds), 1))
            if not (mb - ma) > 2 * se:
                sig_all = False
        if not ok_all:
            fails.append(f)
        if ok_all and sig_all:
            sig.append(f)
    return ("holds" if not fails else "fails"), fails, sig


def avoidance_verdict(res: EvaluationResult, s_d: float = AVOIDANCE_S_D) -> tuple[str, str]:
    """``holds`` / ``fails`` / ``vacuous`` (nothing came near) / ``control`` (avoidance off), with the numbers."""
    mc = res.min_clearance_m
    n, n_col = len(res.seeds), res.collisions["total"]
    hit = sum(1 for c in res.collisions["per_seed"] if c)
    clear = f"closest {_num(mc['obstacles'], 2)} m to an obstacle, {_num(mc['robots'], 2)} m to a robot"
    who = [f"{r} {c}" for r, c in res.collisions["per_robot"].items() if c]
    if who:
        clear += "; contacts by robot: " + ", ".join(who)
    if "avoidance" in res.params and res.params["avoidance"] is None:
        return "control", f"avoidance off: {hit}/{n} seeds collide ({n_col} contacts; {clear})"
    if res.diverged["count"]:
        return "fails", _div_text(res) + (f"; {hit}/{n} seeds collide" if n_col else "")
    if n_col:
        return "fails", f"{hit}/{n} seeds collide ({n_col} contacts; {clear})"
    if mc["obstacles"] is None or mc["obstacles"] >= s_d:
        return "vacuous", f"no robot came within s_d = {s_d:g} m of an obstacle ({clear})"
    return "holds", f"no collision in {n} seeds ({clear})"


@dataclass(frozen=True)
class Criterion:
    """How one verdict is decided: the claim, the runs it applies to, the rule and its thresholds."""

    key: str
    claim: str
    applies_to: str
    text: str
    thresholds: Mapping[str, float]

    @property
    def plain_text(self) -> str:
        """:attr:`text` without the markdown emphasis (stdout, JSON)."""
        return self.text.replace("**", "").replace("*", "").replace("`", "")

    def to_dict(self) -> dict[str, Any]:
        return {"claim": self.claim, "applies_to": self.applies_to, "text": self.plain_text,
                "thresholds": dict(self.thresholds)}


@dataclass(frozen=True)
class Verdict:
    """One verdict on one run: ``verdict`` (a word), ``detail`` (the numbers behind it) and its criterion."""

    criterion: Criterion
    verdict: str
    detail: str

    def to_dict(self) -> dict[str, Any]:
        """JSON form: the verdict, its detail and the criterion (text and thresholds)."""
        return {"verdict": self.verdict, "detail": self.detail.replace("**", ""), "criterion": self.criterion.to_dict()}

    def line(self) -> str:
        return f"{self.verdict} — {self.detail}" if self.detail else self.verdict


def _md_cell(text: str) -> str:
    """``text`` safe inside a markdown table cell (``|omega|`` would split the cell)."""
    return text.replace("|", "\\|")


def _pct(x: float) -> str:
    return f"{x * 100:.0f} %"


#: The criteria of the report, by key (one text for the report, stdout and ``reproduce.json``).
CRITERIA: dict[str, Criterion] = {
    "convergence": Criterion(
        "convergence", "Claim 1, asymptotic convergence of the formation errors (Theorems 1–3)",
        "runs without sensor noise and disturbances: Scenario I ideal",
        f"per follower, separation and bearing, means over seeds: **converges** = every seed runs to the end, "
        f"the mean error over the last {FINAL_WINDOW_S:g} s is below {_pct(CONVERGENCE_RATIO)} of its peak over "
        f"the run and still falling (below {CONVERGENCE_FALLING:g} × the {FINAL_WINDOW_S:g} s before); "
        f"**residual** = below {_pct(CONVERGENCE_RATIO)} of the peak but flat — a floor, the size of which is "
        f"quoted (a 40 s run at 1 ms cannot tell a tiny floor from slow asymptotic decay; a floor well above the "
        f"integration accuracy is bounded, not asymptotic, convergence); **fails** = a seed ends early, an error "
        f"stays above {_pct(CONVERGENCE_RATIO)} of its peak, or grows by more than "
        f"{_pct(CONVERGENCE_GROWTH_MAX - 1)} in the last {FINAL_WINDOW_S:g} s",
        {"final_window_s": FINAL_WINDOW_S, "max_final_to_peak": CONVERGENCE_RATIO,
         "falling_factor": CONVERGENCE_FALLING, "max_growth_factor": CONVERGENCE_GROWTH_MAX}),
    "boundedness": Criterion(
        "boundedness", "Claim 1 under measurement noise: bounded errors (not a claim of asymptotic convergence)",
        "runs with sensor noise or disturbances, which the theorems exclude",
        f"**bounded** = every seed runs to the end and no follower's mean error grows by more than "
        f"{_pct(BOUNDED_GROWTH_MAX - 1)} over the last {FINAL_WINDOW_S:g} s against the {FINAL_WINDOW_S:g} s "
        f"before (a drift, not the window-to-window wander of the noise floor; the floor is quoted); "
        f"**fails** otherwise",
        {"final_window_s": FINAL_WINDOW_S, "max_growth_factor": BOUNDED_GROWTH_MAX}),
    "below_nn_paper": Criterion(
        "below_nn_paper", "Claim 2, NN/RISE below NN [15] for every follower (Table II)",
        "NN/RISE runs of Scenario I, against NN [15] [paper] on the same scenario and seeds",
        "both the mean separation and the mean bearing error of NN/RISE are below those of NN [15] for every "
        "follower (the paper's claim, stated for its single run); **undefined** when either has no completed "
        "seed. *Significant* = the difference exceeds two standard errors over the seeds",
        {"significance_standard_errors": 2.0}),
    "avoidance": Criterion(
        "avoidance", "Claim 3, collision-free avoidance of static and moving obstacles (Theorem 4, Fig. 7)",
        "runs with obstacles (Scenario II)",
        f"**holds** = no collision (robot disc touching an obstacle or another robot) in any seed, no "
        f"divergence, and the avoidance actually engaged (some robot came within `s_d = {AVOIDANCE_S_D:g} m` of "
        f"an obstacle; otherwise the check is **vacuous**); **control** = avoidance switched off (the "
        f"comparison run); **fails** otherwise",
        {"s_d_m": AVOIDANCE_S_D, "max_collisions": 0}),
}


def _has_obstacles(res: EvaluationResult) -> bool:
    from .config import load_scenario

    cfg = load_scenario(res.scenario, **_json_overrides(res.overrides))
    return len(cfg.obstacles.circles) + len(cfg.obstacles.walls) > 0


def _noisy(res: EvaluationResult) -> bool:
    from .config import load_scenario

    ef = load_scenario(res.scenario, **_json_overrides(res.overrides)).effects
    return bool(ef.noise or ef.disturbance)


def verdicts_for(res: EvaluationResult) -> dict[str, Verdict]:
    """The verdicts the report applies to a run like ``res`` (decided from its scenario):
    obstacles -> ``avoidance``; else noise or disturbances on -> ``boundedness``; else ``convergence``."""
    if _has_obstacles(res):
        key, fn = "avoidance", avoidance_verdict
    elif _noisy(res):
        key, fn = "boundedness", boundedness_verdict
    else:
        key, fn = "convergence", convergence_verdict
    v, why = fn(res)
    return {key: Verdict(CRITERIA[key], v, why)}


def comparison_verdict_obj(a: EvaluationResult, b: EvaluationResult) -> Verdict:
    """Claim 2 (:func:`comparison_verdict`) as a :class:`Verdict` with its detail text."""
    verdict, fails, sig = comparison_verdict(a, b)
    if verdict == "undefined":
        why = "NN/RISE " + _div_text(a) if not a.completed_seeds else "NN [15] " + _div_text(b)
    elif verdict == "holds":
        why = f"significant for {', '.join(sig)}" if sig else "none significant"
    else:
        why = f"for {', '.join(fails)}" + (f"; NN/RISE significantly lower for {', '.join(sig)}" if sig else "")
    return Verdict(CRITERIA["below_nn_paper"], verdict, why.replace("**", ""))


def run_verdicts(results: Mapping[str, EvaluationResult]) -> dict[str, dict[str, Verdict]]:
    """Every verdict of the reproduction, by run key then criterion key: the single source of the
    report, the ``verdicts`` of ``reproduce.json`` and the verdicts ``rise-formation reproduce`` prints."""
    out: dict[str, dict[str, Verdict]] = {}
    for k, r in results.items():
        if k.startswith(("I_", "II_")):
            out[k] = verdicts_for(r)
    for group in ("I_noisy", "I_ideal"):
        b = results.get(f"{group}/nn/paper")
        if b is None:
            continue
        for k in results:
            if k.startswith(f"{group}/nn_rise/"):
                out.setdefault(k, {})["below_nn_paper"] = comparison_verdict_obj(results[k], b)
    return out


def format_verdicts(verdicts: Mapping[str, Mapping[str, Verdict]]) -> str:
    """Plain-text verdicts grouped by criterion, each criterion stated once (stdout of the CLI)."""
    lines: list[str] = []
    for ck, crit in CRITERIA.items():
        rows = [(k, v[ck]) for k, v in verdicts.items() if ck in v]
        if not rows:
            continue
        lines.append(f"{crit.claim}; applies to {crit.applies_to}.")
        lines.append("  criterion: " + crit.plain_text)
        for k, v in rows:
            lines.append(f"  {k}: {v.line().replace('**', '')}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def _variant_docs() -> dict[str, str]:
    """The "Variants" part of each controller's docstring (the controllers engineer's
    own account of what each variant changes and why), as markdown."""
    import inspect

    from . import controllers

    out: dict[str, str] = {}
    for name, cls in (("nn_rise", controllers.NNRISEPolicy), ("nn", controllers.NNPolicy),
                      ("computed_torque", controllers.ComputedTorquePolicy)):
        doc = inspect.cleandoc(cls.__doc__ or "")
        k = doc.find("Variants")
        text = (doc[k:] if k >= 0 else doc).replace("``", "`")
        paras: list[str] = []
        cur = ""
        for ln in text.splitlines():
            st = ln.strip()
            if not st:
                if cur:
                    paras.append(cur)
                cur = ""
            elif re.fullmatch(r"`[^`]+`( / `[^`]+`)*", st):
                if cur:
                    paras.append(cur)
                cur = f"**{st}** — "
            else:
                cur = (cur + " " + st) if cur and not cur.endswith("— ") else cur + st
        if cur:
            paras.append(cur)
        out[name] = "\n\n".join(paras)
    return out


def controllers_available() -> dict[str, list[str]]:
    from . import controllers

    return controllers.available()


def _alpha_at_zero() -> float:
    from .controllers import laws

    return float(laws.alpha_gain(0.0, 0.0, 0.0))


def render_report(results: Mapping[str, EvaluationResult], runs: Sequence[Run], figures: Mapping[str, str],
                  report_dir: str, meta: Mapping[str, Any]) -> str:
    """The markdown reproduction report (numbers and verdicts from ``results``)."""
    R = results
    fol = list(next(iter(R.values())).per_follower) if R else []
    runs_by_key = {r.key: r for r in runs}
    nn_rise_vars = [r.variant for r in runs if r.group == "I_noisy" and r.controller == "nn_rise"]
    nn_vars = [r.variant for r in runs if r.group == "I_noisy" and r.controller == "nn"]
    docs = _variant_docs()
    V = run_verdicts(R)
    out: list[str] = []
    w = out.append

    def cmd(key):
        return f"`{runs_by_key[key].command()}`" if key in runs_by_key else ""

    def fig(name, caption):
        if name in figures:
            rel = os.path.relpath(figures[name], report_dir)
            w(f"![{caption}]({rel.replace(os.sep, '/')})\n\n*{caption}* (`{os.path.basename(figures[name])}`)\n")

    s1 = R.get("I_noisy/nn_rise/paper")
    seeds_i = _seed_text(s1.seeds) if s1 else "?"
    s2 = R.get("II_both/nn_rise/paper")
    seeds_ii = _seed_text(s2.seeds) if s2 else "?"
    w("# Reproduction of Dierks & Jagannathan (2009), Section IV\n")
    w(f"<!-- Generated by `{meta['command']}`; do not edit by hand. "
      f"physics-fingerprint: {meta.get('physics_fingerprint', '?')} -->\n")
    budget = (f"Scenario I seeds {meta.get('seeds_i', seeds_i)}, Scenario II seeds {meta.get('seeds_ii', seeds_ii)}, "
              + (f"episodes cut to {meta['max_cycles_override']} control samples"
                 if meta.get("max_cycles_override") is not None else "full-length episodes"))
    w(f"This report is **generated**: every measured number below comes from the run that wrote it, "
      f"`{meta['command']}` (budget: {budget}), with rise-formation-env {meta.get('version', '?')} at commit "
      f"{meta['commit']}, physics fingerprint `{meta.get('physics_fingerprint', '?')}` "
      f"({meta['wall_time_s']:.0f} s wall on {meta['cpus']} CPU(s), {len(runs)} evaluations, "
      f"{meta['workers']} worker process(es)). The only typed-in numbers are the paper's own Table II, always "
      "labelled *paper*. Each table row can be regenerated alone with the `rise-formation evaluate` command "
      "given next to it. All numbers are also in `reproduce.json`. The fingerprint is a sha256 over the code "
      "of the plant, the laws, the RNG and the metrics and over the scenarios "
      "(`rise_formation_env._provenance`); `tests/test_provenance.py` fails when it no longer matches the "
      "current sources.\n")
    w("## What is measured\n")
    w(f"* **Scenario I** (`paper_scenario1`, MODEL.md): the wedge of Fig. 4 (L, F1–F5, `L_d = 2 m`, "
      f"`Ψ_d = ±120°`) behind a virtual robot at 5 m/s with a 90° right turn at 22–26 s, 40 s at 1 ms, "
      f"friction of Table I, disturbances `2·N(0,1)` and sensor noise on (as for Table II); "
      f"`paper_scenario1_ideal` is the same without disturbances and noise. Seeds {seeds_i}.")
    w(f"* **Scenario II** (`paper_scenario2`): 20 s straight run at 5 m/s with two static obstacles in the "
      f"followers' paths and two moving obstacles crossing them, evaluated with the static ones only, the moving "
      f"ones only, and both. Seeds {seeds_ii}.")
    w("* **Metrics** (`rise_formation_env.metrics`), from the true geometry in the env's `infos`, never from the "
      "noisy measurements: average steady-state separation error `|L_d − L|` (m) and bearing error "
      "`|wrap(Ψ_d − Ψ)|` (rad) per follower = time average over the last 50 % of the run (Table II); "
      "mean ± sample standard deviation over the seeds that ran to the end. A diverged run (non-finite or "
      "runaway state, flagged by the env) has no steady state: it is counted under *diverged* and left out of "
      "the means.")
    w("* **Controllers**: `nn_rise` is this paper's NN/RISE controller; `[paper]` is every law as printed "
      "(MODEL.md defaults), the other variants each change one documented equation (see the last section); "
      "`nn` is the NN controller of [15] the paper compares with; `computed_torque` is given the true model "
      "(an upper bound on what model knowledge buys, not a controller of the paper).\n")

    # ---------------- Summary
    w("## At a glance\n")
    w("Verdicts computed from the tables below (criteria stated with each claim).\n")
    w("**Claim 1, asymptotic convergence (Theorems 1–3), Scenario I without noise:**\n")
    for ctrl, variants in (("nn_rise", nn_rise_vars), ("nn", nn_vars), ("computed_torque", ["paper"])):
        for v in variants:
            vd = V.get(f"I_ideal/{ctrl}/{v}", {}).get("convergence")
            if vd is not None:
                w(f"* `{ctrl}` [{v}]: **{vd.verdict}** — {vd.detail}")
    w("")
    w("**Claim 2, NN/RISE below NN [15] for every follower (Table II), Scenario I with noise, against NN [15] "
      "[paper]:**\n")
    for v in nn_rise_vars:
        vd = V.get(f"I_noisy/nn_rise/{v}", {}).get("below_nn_paper")
        if vd is not None:
            w(f"* [{v}]: **{vd.verdict}** — {vd.detail}")
    w("")
    w("**Claim 3, collision-free avoidance of static and moving obstacles (Theorem 4), Scenario II:**\n")
    for which in ("static", "moving", "both"):
        for k in sorted(k for k in R if k.startswith(f"II_{which}/")):
            vd = V[k]["avoidance"]
            w(f"* `{k.split('/', 1)[1]}`, {which} obstacles: **{vd.verdict}** — {vd.detail}")
    w("")

    # ---------------- Table II
    w("## Table II: average steady-state formation errors\n")
    w("Scenario I **with** noise and disturbances (the paper's conditions). Paper rows in italics.\n")
    rows = [(f"NN/RISE [{v}]", R.get(f"I_noisy/nn_rise/{v}")) for v in nn_rise_vars]
    rows += [(f"NN [15] [{v}]", R.get(f"I_noisy/nn/{v}")) for v in nn_vars]
    rows += [("computed torque (true model)", R.get("I_noisy/computed_torque/paper"))]
    paper_rows = [("NN/RISE", PAPER_TABLE_II["nn_rise"]), ("NN", PAPER_TABLE_II["nn"])]
    for key in ("separation_error_m", "bearing_error_rad"):
        w(error_table_md(rows, key, fol, [(lab, v[key]) for lab, v in paper_rows]) + "\n")
    w("The paper's NN row prints F4's separation error as 0.077, ten times its neighbours (possibly 0.0077); "
      "it is copied as printed.\n")
    w("Scenario I **without** noise and disturbances:\n")
    rows_i = [(f"NN/RISE [{v}]", R.get(f"I_ideal/nn_rise/{v}")) for v in nn_rise_vars]
    rows_i += [(f"NN [15] [{v}]", R.get(f"I_ideal/nn/{v}")) for v in nn_vars]
    rows_i += [("computed torque (true model)", R.get("I_ideal/computed_torque/paper"))]
    for key in ("separation_error_m", "bearing_error_rad"):
        w(error_table_md(rows_i, key, fol) + "\n")
    w("Commands, one per row (Scenario I with noise; replace `paper_scenario1` by `paper_scenario1_ideal` for the "
      "second pair of tables):\n")
    for v in nn_rise_vars:
        w(f"* NN/RISE [{v}]: {cmd(f'I_noisy/nn_rise/{v}')}")
    for v in nn_vars:
        w(f"* NN [15] [{v}]: {cmd(f'I_noisy/nn/{v}')}")
    w(f"* computed torque: {cmd('I_noisy/computed_torque/paper')}\n")

    # saturation and effort
    w("### Actuator use\n")
    w(f"Wheel-torque bound `robot.tau_max` = {meta.get('tau_max', '?')} N m (the paper states no actuator "
      "limit; MODEL.md asks for a default large enough that the stabilised controllers do not saturate in "
      "Scenario I). Per episode, mean over seeds, largest over the robots; a diverged episode counts up to its "
      "end:\n")
    w("| controller | time at the bound (s), noise on | noise off | RMS wheel torque (N m), noise on | noise off |")
    w("|---|---|---|---|---|")
    sat_runs = []
    for ctrl, variants in (("nn_rise", nn_rise_vars), ("nn", nn_vars), ("computed_torque", ["paper"])):
        for v in variants:
            cells_s, cells_e = [], []
            for group in ("I_noisy", "I_ideal"):
                r = R.get(f"{group}/{ctrl}/{v}")
                if r is None:
                    cells_s.append("—")
                    cells_e.append("—")
                    continue
                smax = max(r.saturation_time_s.values())
                if smax > 0.05 * r.horizon_s:
                    sat_runs.append(f"{group}/{ctrl}/{v}")
                cells_s.append(_num(smax, 2))
                cells_e.append(_num(max(r.control_effort["rms_wheel_torque_Nm"].values()), 1))
            w(f"| {ctrl} [{v}] | " + " | ".join(cells_s) + " | " + " | ".join(cells_e) + " |")
    w("")
    if sat_runs:
        w(f"**{len(sat_runs)} of these runs spent more than 5 % of the episode at the torque bound** "
          f"({', '.join(sat_runs)}): there the controllers do not act as designed and the numbers measure the "
          "bound as much as the laws.\n")
    else:
        w("No run spent more than 5 % of the episode at the torque bound.\n")

    # ---------------- Claim 1
    w("## Claim 1: asymptotic convergence of the formation errors (Theorems 1–3)\n")
    w(f"*Criterion* ({CRITERIA['convergence'].applies_to}): {CRITERIA['convergence'].text}. The paper's "
      f"theorems assume bounded disturbances and exact measurements, so the noise-off column is the test. "
      f"Measurement noise puts a floor under any controller's error, so the noise-on column applies a weaker "
      f"check, *{CRITERIA['boundedness'].claim}*: {CRITERIA['boundedness'].text}.\n")
    w("| controller | noise off: Claim 1 | noise on: bounded errors |")
    w("|---|---|---|")
    for ctrl, variants in (("nn_rise", nn_rise_vars), ("nn", nn_vars), ("computed_torque", ["paper"])):
        for v in variants:
            cells = []
            for group, ck in (("I_ideal", "convergence"), ("I_noisy", "boundedness")):
                vd = V.get(f"{group}/{ctrl}/{v}", {}).get(ck)
                cells.append("—" if vd is None else f"**{vd.verdict}**: {_md_cell(vd.detail)}")
            w(f"| {ctrl} [{v}] | " + " | ".join(cells) + " |")
    w("")
    a16 = _alpha_at_zero()
    w("### Why the printed law fails (where it does)\n")
    p_ideal, p_noisy = R.get("I_ideal/nn_rise/paper"), R.get("I_noisy/nn_rise/paper")
    if p_ideal is not None and p_noisy is not None:
        w(f"* The printed NN/RISE law (`paper`), Scenario I without noise: {_div_text(p_ideal)}; with noise: "
          f"{_div_text(p_noisy)}.")
    w(f"* The printed `α(t)` of Section IV is {a16:g} at zero error and zero weight rate "
      "(`5 + (K_ec·10 + K_e·8)/β2`, `rise_formation_env.controllers.laws.alpha_gain(0, 0, 0)`), and it grows "
      "with `‖e_c‖`, `‖e‖` and `‖Ŵ̇‖`; the RISE integral gain is `(k_s+1)·α`.")
    try:
        from .controllers import analysis

        a_crit = analysis.critical_alpha()
        p5 = analysis.heading_loop_poles(5.0)
        p_pr = analysis.heading_loop_poles(a16)
        w(f"* Linearised follower heading loop (eqs. (8)-(10) with the RISE term as a PI law on "
          f"`M̄22 ω̇ = τ̄2`; `rise_formation_env.controllers.analysis`, the controllers' evidence): it loses "
          f"stability at α = {a_crit:.2f} with k_s = 35. Largest pole real part: {np.max(p5.real):.2f} 1/s at "
          f"α = 5, {np.max(p_pr.real):+.2f} 1/s at the printed α = {a16:g} (zero error); the printed α only "
          f"grows from there.")
    except ImportError:  # pragma: no cover
        pass
    sweep = sorted(((r.params["alpha0"], r) for k, r in R.items() if k.startswith("alpha_sweep/")),
                   key=lambda ar: ar[0])
    if sweep:
        cells = []
        for a0, r in sweep:
            row, ps = r.diverged["per_seed"][0], r.per_seed[0]
            if row["ended"] == "horizon":
                cells.append(f"α = {a0:g}: ran the {r.horizon_s:g} s")
            else:
                t = row["time_s"] if row["time_s"] is not None else ps["sim_time_s"]
                cells.append(f"α = {a0:g}: {'diverged' if row['diverged'] else row['ended']} at {_num(t, 2)} s")
        w("* Constant-`α` sweep (variant `constant_alpha` with `--param alpha0=A`, Scenario I without noise, "
          f"{SWEEP_HORIZON_S:g} s, seed {sweep[0][1].seeds[0]}): " + "; ".join(cells) + ".")
        stable = [a0 for a0, r in sweep if r.completed_seeds]
        unstable = [a0 for a0, r in sweep if not r.completed_seeds]
        if stable and unstable:
            if max(stable) < min(unstable):
                w(f"  The loop ran with α ≤ {max(stable):g} and failed from α = {min(unstable):g}"
                  + (f", so the printed α ≥ {a16:g} sits in the failing range." if min(unstable) <= a16 else "."))
            else:
                w(f"  No clean threshold: ran with α = {', '.join(f'{a:g}' for a in stable)}; failed with α = "
                  f"{', '.join(f'{a:g}' for a in unstable)}.")
    for k in ("I_noisy/nn_rise/paper", "I_noisy/nn_rise/stabilised", "I_noisy/nn/paper", "I_noisy/nn/stabilised"):
        r = R.get(k)
        if r is not None and r.histories and r.histories[0].extra:
            ex = r.histories[0].extra
            parts = []
            for name, lab in (("alpha", "α"), ("beta1", "β1"), ("W_norm", "‖Ŵ‖_F")):
                if name in ex and len(ex[name]):
                    arr = ex[name]
                    parts.append(f"{lab} from {_num(float(np.nanmax(arr[0])), 2)} (first sample) to "
                                 f"{_num(float(np.nanmax(arr[-1])), 2)} (last), max {_num(float(np.nanmax(arr)), 2)}")
            h = r.histories[0]
            w(f"* {k.split('/', 1)[1]} with noise, seed {r.seeds[0]}, largest over robots, sampled every 10 ms "
              f"until t = {ex['t'][-1]:.2f} s{' (diverged)' if h.diverged else ''}: " + "; ".join(parts) + ".")
    drift = []
    for k in ("I_noisy/nn/paper", "I_noisy/nn/stabilised", "I_noisy/nn_rise/stabilised", "I_ideal/nn/paper"):
        r = R.get(k)
        if r is None or not r.histories or "W_norm" not in r.histories[0].extra:
            continue
        ex = r.histories[0].extra
        t, Wn = ex["t"], np.max(ex["W_norm"], axis=1)
        if len(t) < 2 or t[-1] < 10.0:
            continue
        i5 = int(np.searchsorted(t, 5.0))
        drift.append(f"{k.split('/', 1)[1]} ({'noise on' if k.startswith('I_noisy') else 'noise off'}) "
                     f"{Wn[i5]:.1f} at t = 5 s → {Wn[-1]:.1f} at t = {t[-1]:.0f} s")
    if drift:
        w("* Weight drift (MODEL.md hazard: (31) has no leakage). Largest `‖Ŵ‖_F` over the robots, first seed: "
          + "; ".join(drift) + ". Steady growth under noise is the drift; σ-modification bounds it.")
    w("")
    fig("fig6b_errors_paper_laws", "Errors of the printed NN/RISE laws and of the stabilised variant")
    fig("fig_diagnostics", "α(t), β1(t) and ‖Ŵ‖ per robot")
    fig("fig_alpha_sweep", "Time to divergence with a constant α")

    # ---------------- Claim 2
    w("## Claim 2: NN/RISE below NN [15] for every follower (Table II)\n")
    w(f"*Criterion*: {CRITERIA['below_nn_paper'].text}.\n")
    w("In the paper's Table II itself the claim holds for every follower: " + ", ".join(
        f"{f} ({'yes' if all(PAPER_TABLE_II['nn_rise'][k][f] < PAPER_TABLE_II['nn'][k][f] for k in ('separation_error_m', 'bearing_error_rad')) else 'no'})"
        for f in fol) + ".\n")
    w("| NN/RISE variant | vs NN [15] | noise on | noise off |")
    w("|---|---|---|---|")
    for v in nn_rise_vars:
        for nv in dict.fromkeys(["paper"] + ([v] if v in nn_vars else [])):
            if nv not in nn_vars:
                continue
            cells = []
            for group in ("I_noisy", "I_ideal"):
                a, b = R.get(f"{group}/nn_rise/{v}"), R.get(f"{group}/nn/{nv}")
                if a is None or b is None:
                    cells.append("—")
                    continue
                vd = V[f"{group}/nn_rise/{v}"]["below_nn_paper"] if nv == "paper" else comparison_verdict_obj(a, b)
                cells.append(f"**{vd.verdict}**: {_md_cell(vd.detail)}")
            w(f"| [{v}] | [{nv}] | " + " | ".join(cells) + " |")
    w("")
    b = R.get("I_noisy/nn/paper")
    if b is not None:
        def fol_rms(r):
            e = r.control_effort["rms_wheel_torque_Nm"]
            return np.mean([e[f] for f in fol if f in e])

        lines, more_torque = [], []
        for v in nn_rise_vars:
            a = R.get(f"I_noisy/nn_rise/{v}")
            if a is not None and a.completed_seeds:
                ratios = [a.per_follower[f]["separation_error_m"] / b.per_follower[f]["separation_error_m"]
                          for f in fol if a.per_follower[f]["separation_error_m"] is not None
                          and b.per_follower[f]["separation_error_m"]]
                lines.append(f"[{v}] separation error {min(ratios):.2f}–{max(ratios):.2f} × NN's, "
                             f"RMS follower wheel torque {fol_rms(a):.1f} N m vs {fol_rms(b):.1f} N m")
                more_torque.append(fol_rms(a) > fol_rms(b))
        if lines:
            w("With noise (completed NN/RISE variants vs NN [15] [paper], per-follower ratio range): "
              + "; ".join(lines) + "."
              + (" Every one of them spends more torque than NN [15]: the RISE terms act on the measured `e_c`, "
                 "which carries the velocity noise." if all(more_torque) else "") + "\n")
    w("Gains: this comparison uses the paper's gains and the variants' own. The best gains that "
      "`rise-formation tune` finds for the NN/RISE variants, with NN [15] at the same gains, are in "
      "`docs/tuning.md` ([tuning.md](tuning.md) beside this report in the repository), a separate "
      "maintainer step (`rise-formation tune --report docs/tuning.md`).\n")
    fig("fig5_trajectories", "Formation trajectories, Scenario I with noise (cf. Fig. 5)")
    fig("fig6_errors", "Formation errors, Scenario I (cf. Fig. 6)")

    # ---------------- Claim 3
    w("## Claim 3: collision-free avoidance of static and moving obstacles (Theorem 4, Fig. 7)\n")
    w(f"*Criterion*: {CRITERIA['avoidance'].text}. The leader does not avoid (Remark 6); the obstacles are off "
      "its path.\n")
    w("| controller | obstacles | verdict | collisions | min clearance to obstacles (m) | to robots (m) | "
      "sep. error F1…F5 (m) | command |")
    w("|---|---|---|---|---|---|---|---|")
    for which in ("static", "moving", "both"):
        for k in sorted(k for k in R if k.startswith(f"II_{which}/")):
            r = R[k]
            vd = V[k]["avoidance"]
            verdict, why = vd.verdict, vd.detail
            errs = ", ".join(_num(r.per_follower[f]["separation_error_m"], 3) for f in fol)
            w(f"| {k.split('/', 1)[1]} | {which} | **{verdict}**: {_md_cell(why)} | {r.collisions['total']} | "
              f"{_num(r.min_clearance_m['obstacles'], 3)} | {_num(r.min_clearance_m['robots'], 3)} | {errs} | "
              f"{cmd(k)} |")
    w("")
    fig("fig7_avoidance", "Scenario II, static and moving obstacles (cf. Fig. 7)")

    # ---------------- Variants
    w("## The variants (from the controllers' docstrings)\n")
    w("Each variant is opt-in by name and changes the equation its docstring names; `paper` is the printed "
      "law. `stabilised` combines the single changes. Text quoted from "
      "`rise_formation_env.controllers.NNRISEPolicy` / `NNPolicy`:\n")
    for ctrl, text in docs.items():
        w(f"**`{ctrl}`**, variants " + ", ".join(f"`{v}`" for v in controllers_available().get(ctrl, [])) + ":\n")
        w("\n".join("> " + ln if ln.strip() else ">" for ln in text.splitlines()))
        w("")
    w("")
    w("Scenario II adds two avoidance switches to `stabilised`: `--param avoidance=shifted_setpoint` "
      "(law (10) about the shifted set point (37) instead of (46)) and `--param side_hysteresis=0.2` "
      "(hysteresis, rad, on the side choice `sgn(θ_js Ψ_d)`).\n")

    # ---------------- Timing
    w("## Running it\n")
    w(f"`{meta['command']}` took {meta['wall_time_s']:.0f} s wall on this machine ({meta['cpus']} CPU(s), "
      f"{meta['workers']} worker processes; {meta['platform']}). Seeds: Scenario I {seeds_i}, Scenario II "
      f"{seeds_ii} — chosen so the whole plan fits in 10 minutes on a 2-core machine; more seeds with "
      "`--seeds-i/--seeds-ii`. Per evaluation (wall seconds, batched = all seeds in one vector env):\n")
    w("| evaluation | seeds | simulated (s) | wall (s) | batched |")
    w("|---|---|---|---|---|")
    for r in runs:
        res = R.get(r.key)
        if res is not None:
            w(f"| {r.key} | {_seed_text(res.seeds)} | {res.sim_time_s:.1f} | {res.wall_time_s:.1f} | "
              f"{'yes' if res.batched else 'no'} |")
    w("")
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------


#: runs whose first seed ``reproduce --videos`` writes as a video (``<out>/videos/``).
VIDEO_RUNS = ("I_noisy/nn_rise/stabilised_high_gain", "I_noisy/nn_rise/paper", "I_noisy/nn/paper",
              "II_both/nn_rise/stabilised_high_gain")


def write_videos(results: Mapping[str, EvaluationResult], runs: Sequence[Run], out_dir: str,
                 progress: Callable[[str], None] | None = None) -> dict[str, str]:
    """MP4 of the first seed of each :data:`VIDEO_RUNS` run (25 fps at 2x speed) into ``out_dir/videos``."""
    from .config import load_scenario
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


def _videos_section(videos: Mapping[str, str], runs: Sequence[Run], report_dir: str) -> str:
    labels = {r.key: r.label for r in runs}
    lines = ["\n## Videos\n", "The first seed of the main runs, drawn from the recorded episode at twice real time "
             "(`rise-formation reproduce --videos`; written beside the report's output, not into the repository):\n"]
    for key, p in videos.items():
        rel = os.path.relpath(p, report_dir).replace(os.sep, "/")
        lines.append(f"* [{labels.get(key, key)}]({rel}) (`{key}`)")
    return "\n".join(lines) + "\n"


def reproduce(out_dir: str = "reproduce_out", report: str | None = None, seeds_i: str = DEFAULT_SEEDS_I,
              seeds_ii: str = DEFAULT_SEEDS_II, workers: int | None = None, max_cycles: int | None = None,
              progress: Callable[[str], None] | None = None, command: str | None = None,
              overrides: Mapping[str, Any] | None = None, quick: bool = False, videos: bool = False,
              engine: str = "local", address: str | None = None) -> dict[str, Any]:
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

    Returns:
        ``{"results": {key: EvaluationResult}, "figures": {...}, "report": path, "json": path, "wall_time_s": ...}``
    """
    t0 = time.perf_counter()
    if quick:
        seeds_i = seeds_ii = QUICK_SEEDS
        max_cycles = QUICK_MAX_CYCLES if max_cycles is None else max_cycles
    os.makedirs(out_dir, exist_ok=True)
    cpus = os.cpu_count() or 1
    workers = max(1, min(cpus, 4)) if workers is None else max(1, int(workers))
    runs = plan(seeds_i, seeds_ii, max_cycles=max_cycles, overrides=overrides)
    if videos:
        from .rendering import _require_video

        _require_video(".mp4")  # fail before the runs, naming the 'video' extra
        runs = [dataclasses.replace(r, history=True) if r.key in VIDEO_RUNS else r for r in runs]
    if progress:
        progress(f"rise-formation reproduce: {len(runs)} evaluations on {workers} worker(s), "
                 f"Scenario I seeds {seeds_i}, Scenario II seeds {seeds_ii}")
    results = run_plan(runs, workers=workers, progress=progress, engine=engine, address=address)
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
    from ._provenance import physics_fingerprint, provenance
    from .config import load_scenario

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
    text = render_report(results, runs, figures_for_report, report_dir, meta)
    video_paths = write_videos(results, runs, out_dir, progress) if videos else {}
    if video_paths:
        text = text.rstrip("\n") + "\n" + _videos_section(video_paths, runs, report_dir)
    if max_cycles is not None:
        text = text.replace("\n## What is measured", f"\n> **Smoke run**{' (`--quick`)' if quick else ''}: every "
                            f"episode was cut to {max_cycles} control samples; these numbers do not reproduce the "
                            "paper.\n\n## What is measured", 1)
    with open(report_path, "w", encoding="utf-8") as fh:
        fh.write(text)
    verdicts = run_verdicts(results)
    blob = {
        "paper_table_ii": PAPER_TABLE_II,
        "meta": meta,
        "runs": {r.key: {"group": r.group, "label": r.label, "command": r.command(), **results[r.key].to_dict()}
                 for r in runs},
        "verdicts": {k: {ck: v.to_dict() for ck, v in vs.items()} for k, vs in verdicts.items()},
        "criteria": {ck: c.to_dict() for ck, c in CRITERIA.items()},
        "figures": {k: os.path.basename(p) for k, p in figures.items()},
    }
    json_path = os.path.join(out_dir, "reproduce.json")
    with open(json_path, "w", encoding="utf-8") as fh:
        json.dump(blob, fh, indent=1, allow_nan=False)
    if progress:
        progress(f"done in {wall:.0f} s: {json_path}, {report_path}, {len(figures)} figures")
    return {"results": results, "figures": figures, "report": report_path, "json": json_path, "wall_time_s": wall,
            "runs": runs, "verdicts": verdicts, "videos": video_paths, "meta": meta}
