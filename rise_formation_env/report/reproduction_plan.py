"""The runs of ``rise-formation reproduce``: the paper's Section IV as a plan of evaluations.

:func:`plan` lists the :class:`Run` objects (Scenario I with and without noise
for every controller variant, Scenario II with static, moving and both kinds of
obstacles, a constant-``α`` sweep); :func:`run_plan` executes them on local
worker processes or Ray (:func:`execute` is one run). The paper's own Table II
(:data:`PAPER_TABLE_II`) lives here too, labelled as the paper's.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..bench.evaluation import EvaluationResult, evaluate, parse_seeds

__all__ = ["PAPER_TABLE_II", "Run", "plan", "run_plan", "execute", "warm_up", "eta_text", "TimeLeft", "obstacle_subset",
           "DEFAULT_SEEDS_I", "DEFAULT_SEEDS_II", "QUICK_SEEDS", "QUICK_MAX_CYCLES", "ALPHA_SWEEP",
           "SWEEP_HORIZON_S", "MPC_COMPARE", "MPC_PEER", "MPC_SEEDS", "mpc_available"]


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
#: Finer between 10 and 16, where the sampled loop loses stability (the report's Claim 1 says why).
ALPHA_SWEEP = (5.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 20.0, 30.0)
SWEEP_HORIZON_S = 5.0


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
        from ..sim.config import load_scenario

        cfg = load_scenario(self.scenario, **self.overrides)
        per_seed = MPC_COST_FACTOR if self.controller == "mpc" else 0.15  # the MPC does not batch its solves
        return float(cfg.sim.max_cycles) * (1.0 + per_seed * len(self.seeds))


def _variants(controller: str) -> list[str]:
    from .. import controllers

    return list(controllers.available()[controller])


def obstacle_subset(scenario: str, which: str) -> list[dict]:
    """The circles of ``scenario`` that are ``static``, ``moving`` or ``both``."""
    from ..sim.config import load_scenario, to_dict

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


#: The model-predictive reference beside NN/RISE (group ``mpc_compare``, the ``mpc`` extra):
#: ``(tag, scenario, env overrides, label)``; each runs ``mpc`` and :data:`MPC_PEER` on the first
#: :data:`MPC_SEEDS` seeds of its scenario.
MPC_COMPARE: tuple[tuple[str, str, Mapping[str, Any], str], ...] = (
    ("I", "paper_scenario1", {}, "Scenario I with noise and disturbances"),
    ("II", "paper_scenario2", {}, "Scenario II, the paper's sensing"),
    ("II_knn", "paper_scenario2", {"obstacles.sensing": "k_nearest"}, "Scenario II, `obstacles.sensing: k_nearest`"),
)
#: the NN/RISE run the MPC is compared with (the recommended variant)
MPC_PEER = ("nn_rise", "stabilised_high_gain")
#: seeds of the MPC comparison (the first ones of each scenario's): the MPC solves its QPs in Python, about
#: 1-2 CPU seconds per simulated second, so that the plan still fits in 10 minutes on 2 cores
MPC_SEEDS = 2
#: relative cost of an MPC run per simulated step (scheduling, the time-left estimate)
MPC_COST_FACTOR = 40.0


def mpc_available() -> bool:
    """Whether the ``mpc`` extra (OSQP, SciPy) is importable here."""
    from ..controllers.mpc import require_osqp

    try:
        require_osqp()
    except ImportError:
        return False
    return True


def plan(seeds_i: str | Sequence[int] = DEFAULT_SEEDS_I, seeds_ii: str | Sequence[int] = DEFAULT_SEEDS_II,
         max_cycles: int | None = None, overrides: Mapping[str, Any] | None = None,
         mpc: bool | None = None) -> list[Run]:
    """The runs of ``rise-formation reproduce``.

    Args:
        seeds_i: seeds of Scenario I; seeds_ii: seeds of Scenario II.
        max_cycles: shorten every run to this many control samples (smoke tests only).
        overrides: env overrides applied to every run (``--set`` of ``reproduce``).
        mpc: add the model-predictive comparison (:data:`MPC_COMPARE`); default: when the ``mpc`` extra
            is installed (the report says so when it is not).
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
    if mpc is None:
        mpc = mpc_available()
    if mpc:
        for tag, scen, extra_ov, label in MPC_COMPARE:
            seeds = (s1 if scen == "paper_scenario1" else s2)[:MPC_SEEDS]
            for ctrl, var in (("mpc", "paper"), MPC_PEER):
                runs.append(Run(
                    key=f"mpc_compare/{tag}/{ctrl}", group="mpc_compare", scenario=scen, controller=ctrl,
                    variant=var, overrides={**mc, **dict(extra_ov)}, seeds=seeds,
                    label=f"{ctrl} [{var}], {label}",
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


#: controller internals (``α``, ``β1``, ``‖Ŵ‖_F``): sampled every ``PROBE_STRIDE`` control samples, and at
#: every one of the first ``PROBE_DENSE`` (the printed laws diverge within the first second)
PROBE_STRIDE = 10
PROBE_DENSE = 1000


def _probe(policy) -> dict[str, np.ndarray]:
    from ..controllers import laws

    out = {"W_norm": laws.frobenius_norm(policy.W)}
    for name in ("last_alpha", "last_beta1"):
        v = getattr(policy, name, None)
        if v is not None:
            out[name[5:]] = np.asarray(v)
    return out


#: the kept first-seed history: every ``HISTORY_STRIDE``-th sample, but at least ``HISTORY_MIN_POINTS``
#: samples when the episode has them (a run that diverges within a second is kept whole)
HISTORY_STRIDE = 20
HISTORY_MIN_POINTS = 1000


def history_stride(n_samples: int) -> int:
    """The thinning stride of a kept history of ``n_samples`` samples (figures only)."""
    return max(1, min(HISTORY_STRIDE, int(n_samples) // HISTORY_MIN_POINTS))


def execute(run: Run) -> EvaluationResult:
    """Evaluate one run (in a worker process); keep a thinned first-seed history if asked."""
    res = evaluate(run.controller, run.scenario, list(run.seeds), run.variant, params=dict(run.params),
                   probe=_probe if run.probe else None, probe_stride=PROBE_STRIDE, probe_dense=PROBE_DENSE,
                   pose_stride=20,
                   **dict(run.overrides))
    if run.history and res.histories:
        h = res.histories[0]
        res.histories = [h.downsample(history_stride(len(h.t)))]
    else:
        res.histories = []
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


class TimeLeft:
    """The time-left estimate of a plan run on ``workers`` parallel workers (the progress lines).

    A per-task cost model: every run costs :meth:`Run.cost` (simulated steps) and a
    worker gets through ``rate`` cost units per second, measured on the runs that
    finished after simulating a substantial part (:data:`SUBSTANTIAL`) of their cost
    (a run ended early by a divergence is mostly fixed overhead and would make the
    rate, and the estimate, jump). The estimate is::

        left = (unfinished cost / rate - worker time already spent on the runs in flight)
               / min(workers, unfinished runs)

    A worker starts the next run when one finishes (a process pool), which dates the
    runs in flight. Between two finished runs the estimate falls with the clock; a
    finished run changes it only through the rate it measures or the work a divergence
    saved. Unfinished runs count as running to the end, so the estimate errs long.
    """

    #: a finished run counts for the rate when it simulated at least this fraction of its cost
    SUBSTANTIAL = 0.25

    def __init__(self, costs: Sequence[float], workers: int = 1):
        self.workers = max(1, int(workers or 1))
        self.unfinished_cost = float(sum(costs))
        self.unfinished = len(costs)
        self.starts = [0.0] * min(self.workers, self.unfinished)  # start times of the runs in flight
        self.rate_work = 0.0   # work and worker-seconds of the substantial finished runs
        self.rate_wall = 0.0

    def finished(self, cost: float, work: float, wall_s: float, at_s: float) -> None:
        """A run of planned ``cost`` finished at ``at_s`` (s after the start) after simulating
        ``work`` (<= cost) in ``wall_s`` seconds of its worker."""
        self.unfinished_cost = max(self.unfinished_cost - float(cost), 0.0)
        self.unfinished = max(self.unfinished - 1, 0)
        if self.starts:  # the run in flight that started closest to at_s - wall_s
            began = float(at_s) - max(float(wall_s), 0.0)
            self.starts.pop(min(range(len(self.starts)), key=lambda i: abs(self.starts[i] - began)))
        if self.unfinished > len(self.starts):  # the freed worker takes the next run
            self.starts.append(float(at_s))
        if cost > 0 and work >= self.SUBSTANTIAL * cost and wall_s > 0:
            self.rate_work += float(work)
            self.rate_wall += float(wall_s)

    def seconds_left(self, elapsed_s: float) -> float | None:
        """Estimated wall seconds left at ``elapsed_s`` after the start; ``None`` before a rate is measured."""
        if self.unfinished == 0:
            return 0.0
        if self.rate_wall <= 0 or self.rate_work <= 0:
            return None
        rate = self.rate_work / self.rate_wall
        spent = sum(max(float(elapsed_s) - t, 0.0) for t in self.starts)
        return max(self.unfinished_cost / rate - spent, 0.0) / min(self.workers, self.unfinished)

    def text(self, elapsed_s: float) -> str:
        """``about N s left`` (``estimating the time left`` before the first substantial run finished)."""
        left = self.seconds_left(elapsed_s)
        return "estimating the time left" if left is None else f"about {left:.0f} s left"


def warm_up(runs: Sequence[Run], progress: Callable[[str], None] | None = None) -> float:
    """Compile (or load from the disk cache) every kernel the runs use, in this process; returns the wall seconds.

    One eight-sample evaluation per distinct (controller, scenario, batch or single
    seed), on the run's seeds (large batches also compile the ``prange`` kernels,
    which the serial/parallel tuner tries in its first samples); with the ``fork`` start method the worker processes inherit the
    compiled kernels, otherwise they load them from the cache written here.
    While numba compiles, ``progress`` gets ``compiling numba kernels ...``.
    """
    from ..sim.numba_cache import reporting_compilation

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
    """Run every :class:`Run`, ``workers`` at a time, longest first, on the sweep's engine
    (:func:`rise_formation_env.bench.sweep.run_tasks`: local processes, or Ray tasks with
    ``engine="ray"``; ``address``: a running cluster, default a local Ray instance with
    ``workers`` CPUs). One local worker runs them in this process.

    Results do not depend on ``workers`` or ``engine`` (each run is deterministic
    given its seeds).
    """
    order = sorted(runs, key=lambda r: -r.cost())
    costs = {r.key: r.cost() for r in runs}
    eta = TimeLeft(list(costs.values()), workers=workers)
    results: dict[str, EvaluationResult] = {}
    warm_up(runs, progress)  # compile before the clock: the estimate below sees finished work only
    t0 = time.perf_counter()

    def report(r: Run, res: EvaluationResult) -> None:
        c = costs[r.key]
        ran = max((ps.get("sim_time_s") or 0.0 for ps in res.per_seed), default=0.0)
        work = c * min(1.0, ran / res.horizon_s) if res.horizon_s > 0 else c  # a diverged batch stops early
        el = time.perf_counter() - t0
        eta.finished(c, work, res.wall_time_s, el)
        if progress is not None:
            progress(f"[{len(results):2d}/{len(runs)}] {el:6.1f} s  {r.key:<55s} "
                     f"{res.wall_time_s:6.1f} s"
                     f"{'  diverged ' + str(res.diverged['count']) + '/' + str(len(r.seeds)) if res.diverged['count'] else ''}"
                     f"   ({eta.text(el)})")

    def beat() -> None:  # a line every 15 s in which no run finished
        el = time.perf_counter() - t0
        progress(f"      {el:6.1f} s  ... {len(runs) - len(results)} runs left ({eta.text(el)})")

    if engine == "local" and workers <= 1:
        for r in order:
            results[r.key] = execute(r)
            report(r, results[r.key])
        return results
    from ..bench.sweep import run_tasks

    for i, res in run_tasks(execute, order, engine=engine, address=address, workers=workers,
                            idle=None if progress is None else beat, idle_s=15.0):
        if isinstance(res, BaseException):  # a worker that died on every attempt
            raise res
        results[order[i].key] = res
        report(order[i], res)
    return {r.key: results[r.key] for r in runs}
