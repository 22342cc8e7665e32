"""Graded obstacle suite: seeded layouts spread over a difficulty measure.

The stress suite (:mod:`.stress`) asks "does each family pass?"; this one asks "up to which difficulty
does a controller pass?". :func:`generate_graded_layout` draws layout ``index`` of the suite from
``np.random.default_rng([seed, crc32("graded"), index])`` -- the same arguments give the same layout,
bit for bit -- with a number of static circles, their radii and one optional mover that grow with
``index mod 4`` (the *level*), so that a suite of consecutive indices is spread over the measure below.
Every layout keeps the stress suite's validity rules (:func:`.stress.layout_valid`: no obstacle edge
within 3 m of a start disc; a static circle keeps the leader's lane ``|y| < 0.6 m`` free, Remark 6),
and its circles do not overlap.

Difficulty (:func:`difficulty`), from the layout and the formation's start geometry only (``r_b``:
body radius; ``y_j``: the followers' lanes, the lateral start offsets of F1..F5; ``v``: reference speed):

* **density** ``ρ = (1/N_f) Σ_o Σ_j [ |y_o - y_j| < r_o + r_b ]``: obstacles whose disc, grown by
  the body radius, covers a follower's lane, per follower (a mover counts on every lane its path
  crosses);
* **narrowest gap** ``γ = min_{o≠o'} (|c_o - c_o'| - r_o - r_o') / (2 r_b)``: the least edge-to-edge
  distance of two static circles near the lanes (``|y_o| - r_o < max_j |y_j| + 2 r_b``), in body
  diameters (``None`` with fewer than two);
* **mover speed** ``μ = max_o |u_o| / v``: the fastest obstacle's ground speed over the formation's;
* **difficulty** ``D = ρ + 2 max(0, 1 - γ/4) + min(μ, 1)`` (the gap term 0 without a gap, 2 for
  touching circles, 0 beyond 4 body diameters).

A layout's outcome over its seeds (:func:`run_graded`) is one of ``pass`` (every seed collision- and
divergence-free), ``collision`` (a seed collided), ``divergence`` (a seed diverged otherwise) or
``stall`` (a seed ended by the formation-error runaway, a follower's separation error above
``termination.max_error_factor = 5`` times ``L_d``, without any collision: a follower held up and left
behind), in that order of precedence; the seeds of each kind are counted apart.

The model-predictive reference (``controllers.make("mpc", env)``, the ``mpc`` extra) runs a QP per
follower at every solve sample, in Python, so :func:`run_graded_suite` runs it on a stated subset
(:data:`MPC_RUN` on every :data:`MPC_EVERY`-th layout, seed 0) and reports, besides its outcomes, the
other runs' outcomes on exactly those layouts and its solver's cost and failures (:func:`solver_summary`).
"""

from __future__ import annotations

import math
import time
import zlib
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from . import stress
from .formatting import seeds_text

__all__ = [
    "GRADED_FAMILY",
    "DIFFICULTY_BINS",
    "GAP_BINS",
    "difficulty",
    "generate_graded_layout",
    "generate_graded_suite",
    "run_graded",
    "run_graded_suite",
    "graded_summary",
    "solver_summary",
    "graded_markdown",
    "plot_pass_rate",
    "MPC_RUN",
    "MPC_EVERY",
    "MPC_SEEDS",
]

#: the ``family`` of a graded layout (:class:`.stress.Layout`)
GRADED_FAMILY = "graded"
#: lower edges of the difficulty bins of the tables (the last is open)
DIFFICULTY_BINS: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0)
#: narrowest-gap bins (body diameters): upper edges, then "wider / none"
GAP_BINS: tuple[float, ...] = (1.0, 2.0, 4.0)
#: the reference speeds a graded layout draws from (m/s)
SPEEDS: tuple[float, ...] = (1.5, 2.0, 3.0, 4.0, 5.0)
#: least edge-to-edge distance of two generated circles (m)
MIN_EDGE_GAP = 0.2


def difficulty(layout: stress.Layout | Mapping[str, Any], lanes: Sequence[float] | None = None,
               body_radius: float | None = None, base: str = stress.BASE_SCENARIO) -> dict[str, Any]:
    """Density ``ρ``, narrowest gap ``γ`` (body diameters, ``None`` without two circles), mover speed
    ``μ`` and difficulty ``D`` of a layout (module docstring).

    Args:
        layout: a :class:`.stress.Layout` or its :meth:`~.stress.Layout.to_dict`.
        lanes: the followers' lateral lanes ``y_j`` (m); default: ``base``'s start discs (F1..F5).
        body_radius: ``r_b`` (m); default: ``base``'s.
    """
    d = layout.to_dict() if isinstance(layout, stress.Layout) else dict(layout)
    if lanes is None or body_radius is None:
        ln, rb = stress.follower_lanes(base)
        lanes = ln if lanes is None else lanes
        body_radius = rb if body_radius is None else body_radius
    y = np.asarray(lanes, float)
    rb = float(body_radius)
    v = float(d["speed"])
    rho = 0.0
    mu = 0.0
    static = []
    for o in d["circles"]:
        cx, cy = (float(a) for a in o["center"])
        r = float(o["radius"])
        if "path" in o:  # a pingpong mover: every lane its path crosses
            ys = [float(p[1]) for p in o["path"]]
            lo, hi = min(ys) - r - rb, max(ys) + r + rb
            rho += float(np.sum((y > lo) & (y < hi)))
            mu = max(mu, float(o.get("speed", 0.0)) / v)
        else:
            rho += float(np.sum(np.abs(cy - y) < r + rb))
            if "velocity" in o:
                mu = max(mu, math.hypot(*(float(a) for a in o["velocity"])) / v)
            else:
                static.append((cx, cy, r))
    rho /= max(len(y), 1)
    band = float(np.max(np.abs(y))) + 2.0 * rb
    near = [o for o in static if abs(o[1]) - o[2] < band]
    gaps = [math.hypot(a[0] - b[0], a[1] - b[1]) - a[2] - b[2] for i, a in enumerate(near) for b in near[i + 1:]]
    gamma = min(gaps) / (2.0 * rb) if gaps else None
    gap_term = 0.0 if gamma is None else 2.0 * max(0.0, 1.0 - gamma / 4.0)
    return {"density": rho, "gap": gamma, "mover": mu, "difficulty": rho + gap_term + min(mu, 1.0)}


def _rng(index: int, seed: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(GRADED_FAMILY.encode()), int(index)])


def _no_overlap(circles: Sequence[Mapping[str, Any]]) -> bool:
    st = [(o["center"][0], o["center"][1], o["radius"]) for o in circles if "velocity" not in o and "path" not in o]
    return all(math.hypot(a[0] - b[0], a[1] - b[1]) - a[2] - b[2] >= MIN_EDGE_GAP
               for i, a in enumerate(st) for b in st[i + 1:])


def _draw(index: int, rng: np.random.Generator, base: str) -> tuple[float, list[dict[str, Any]], float]:
    """One candidate: speed, circles, time (s) by which the formation has met the layout."""
    lanes, rb = stress.follower_lanes(base)
    ymax = float(np.max(np.abs(lanes)))
    level = index % 4
    v = float(rng.choice(SPEEDS))
    x_enc = max(8.0, 4.0 * v)
    n = int(rng.integers(1 + level, 3 + 2 * level))  # 1-2, 2-4, 3-6, 4-8 static circles
    span = min(12.0, 3.0 * n)
    circles: list[dict[str, Any]] = []
    for _ in range(n):
        r = float(rng.uniform(0.3, 0.6 + 0.2 * level))
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        circles.append({"center": [float(x_enc + rng.uniform(0.0, span)),
                                   float(side * rng.uniform(stress.LANE + r, ymax + 1.0))], "radius": r})
    t_met = (x_enc + span) / v
    if rng.uniform() < 0.15 + 0.1 * level:  # one mover: head-on, overtaken or crossing an arm
        kind = int(rng.integers(0, 3))
        r = float(rng.uniform(0.3, 0.6))
        lane = float(rng.choice(lanes[np.abs(lanes) >= 1.0]))
        if kind < 2:
            u = -float(rng.uniform(0.5, 2.0)) if kind == 0 else float(rng.uniform(0.2, 0.6)) * v
            x_meet = x_enc + float(rng.uniform(0.0, span))
            x0 = x_meet - u * x_meet / v
            circles.append({"center": [float(x0), lane], "radius": r, "velocity": [u, 0.0]})
            if u > 0:
                t_met = max(t_met, x_meet / v + 6.0 / (v - u))
        else:
            u = float(rng.uniform(0.3, 1.0))
            side = 1.0 if rng.uniform() < 0.5 else -1.0
            x_c = x_enc + float(rng.uniform(0.0, span))
            y_arm = side * ymax
            y0 = y_arm + side * min(u * x_c / v, 4.0)
            path = [[float(x_c), float(y0)], [float(x_c), float(side * (stress.LANE + r))]]
            circles.append({"center": [float(x_c), float(y0)], "radius": r, "path": path, "speed": u,
                            "path_mode": "pingpong"})
    return v, circles, t_met


def generate_graded_layout(index: int, seed: int = 0, base: str = stress.BASE_SCENARIO,
                           tries: int = 64) -> stress.Layout:
    """Layout ``index`` of the graded suite (family ``"graded"``); deterministic in ``(index, seed)``.

    Candidates are drawn until one is valid (:func:`.stress.layout_valid`, leader lane free, circles
    at least ``MIN_EDGE_GAP`` apart). Raises ``ValueError`` for a negative index, ``RuntimeError``
    when no candidate is valid."""
    if isinstance(index, bool) or int(index) != index or index < 0:
        raise ValueError(f"index: an integer >= 0, got {index!r}")
    rng = _rng(int(index), int(seed))
    _c, _r, dt = stress.start_discs(base)
    for _ in range(tries):
        v, circles, t_met = _draw(int(index), rng, base)
        t_end = t_met + max(3.0, 6.0 / v)
        lay = stress.Layout(GRADED_FAMILY, v, int(index), int(seed), tuple(circles), (), int(round(t_end / dt)))
        if stress.static_lane_free(circles, ()) and _no_overlap(circles) and stress.layout_valid(lay, base):
            return lay
    raise RuntimeError(f"generate_graded_layout: no valid layout in {tries} tries (index {index})")


def generate_graded_suite(layouts: int = 200, seed: int = 0, base: str = stress.BASE_SCENARIO
                          ) -> list[stress.Layout]:
    """Layouts ``0 .. layouts-1`` of the graded suite (:func:`generate_graded_layout`)."""
    if isinstance(layouts, bool) or int(layouts) != layouts or layouts < 1:
        raise ValueError(f"layouts: an integer >= 1, got {layouts!r}")
    return [generate_graded_layout(i, seed, base) for i in range(int(layouts))]


def _outcome(row: Mapping[str, Any]) -> str:
    if row["collided_seeds"]:
        return "collision"
    if row["diverged_seeds"]:
        return "divergence"
    if row["stalled_seeds"]:
        return "stall"
    return "pass"


def run_graded(controller: str, variant: str = "paper", layouts: int = 200, seeds: Iterable[int] = (0, 1),
               layout_seed: int = 0, params: Mapping[str, Any] | None = None, sensing: str = "nearest", k: int = 4,
               engine: str = "local", address: str | None = None, workers: int | None = None,
               progress: Callable[[int, int], None] | None = None, every: int = 1) -> dict[str, Any]:
    """Evaluate ``controller``/``variant`` on the graded suite (one :func:`.stress.run_layout` task per layout).

    ``every``: run only the layouts ``0, every, 2 every, ...`` of the ``layouts`` (a subset for a slow
    controller, e.g. ``mpc``; with ``every`` coprime to 4 the subset covers every level of the generator).

    Returns a JSON-native run: ``controller, variant, sensing, k, seeds, layout_seed, every, wall_time_s`` and
    ``layouts``: per layout its index, speed, circles, ``density/gap/mover/difficulty``
    (:func:`difficulty`), ``outcome`` and the seeds that collided / diverged / stalled, least clearances,
    the evaluation's ``wall_time_s`` and ``sim_time_s`` and, for a controller with an online solver
    (``mpc``), its ``solver`` statistics (:meth:`.MPCPolicy.solver_stats`).
    """
    from .sweep import run_tasks

    if isinstance(every, bool) or int(every) != every or every < 1:
        raise ValueError(f"every: an integer >= 1, got {every!r}")
    t0 = time.perf_counter()
    seeds = [int(s) for s in seeds]
    lays = generate_graded_suite(layouts, layout_seed)[::int(every)]
    items = [{"layout": lay.to_dict(), "controller": controller, "variant": variant, "seeds": seeds,
              "params": dict(params or {}), "sensing": sensing, "k": int(k)} for lay in lays]
    rows: list[dict[str, Any] | None] = [None] * len(items)
    done = 0
    for i, res in run_tasks(stress.run_layout, items, engine=engine, address=address, workers=workers):
        if isinstance(res, BaseException):
            raise RuntimeError(f"graded: layout {i}: {res}")
        row = {"index": lays[i].index, "speed": lays[i].speed, "circles": [dict(c) for c in lays[i].circles],
               **difficulty(lays[i])}
        row.update({key: res[key] for key in ("collided_seeds", "diverged_seeds", "stalled_seeds",
                                              "min_clearance_obstacles_m", "min_clearance_robots_m", "causes",
                                              "wall_time_s", "sim_time_s", "cpu_time_s", "solver")
                                              if key in res})
        row["outcome"] = _outcome(row)
        rows[i] = row
        done += 1
        if progress is not None:
            progress(done, len(items))
    return {"controller": controller, "variant": variant, "sensing": sensing, "k": int(k), "seeds": seeds,
            "layout_seed": int(layout_seed), "every": int(every), "layouts": [r for r in rows if r is not None],
            "wall_time_s": time.perf_counter() - t0}


def _bin_label(i: int) -> str:
    lo = DIFFICULTY_BINS[i]
    return f"{lo:g}–{DIFFICULTY_BINS[i + 1]:g}" if i + 1 < len(DIFFICULTY_BINS) else f"≥ {lo:g}"


def _bin_of(D: float) -> int:
    return max(i for i, lo in enumerate(DIFFICULTY_BINS) if D >= lo)


def _gap_label(i: int) -> str:
    if i == 0:
        return f"≤ {GAP_BINS[0]:g}"
    if i < len(GAP_BINS):
        return f"{GAP_BINS[i - 1]:g}–{GAP_BINS[i]:g}"
    return f"> {GAP_BINS[-1]:g} or none"


def _gap_of(g: float | None) -> int:
    if g is None:
        return len(GAP_BINS)
    for i, hi in enumerate(GAP_BINS):
        if g <= hi:
            return i
    return len(GAP_BINS)


def _nth(n: int) -> str:
    """``2nd``, ``7th``, ``21st`` ..."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def run_label(r: Mapping[str, Any]) -> str:
    """``controller`` [variant], sensing [, the subset] -- the row label of the graded tables."""
    if r["controller"] == "mpc":
        law = "(receding-horizon QP, OSQP)" if r["variant"] == "paper" else f"`{r['variant']}`"
    else:
        law = "printed law (46)" if r["variant"] == "paper" else f"`{r['variant']}`"
    every = int(r.get("every", 1))
    sub = f", every {_nth(every)} layout, seed{'' if len(r['seeds']) == 1 else 's'} {seeds_text(r['seeds'])}" \
        if every > 1 else ""
    return f"`{r['controller']}` {law}, {'k_nearest' if r.get('sensing') == 'k_nearest' else 'paper sensing'}{sub}"


#: the graded suite's model-predictive run (``run_graded_suite``): controller, variant, sensing -- the MPC
#: plans around the k nearest obstacle points and robots (with the paper's single reading it sees a
#: neighbour's obstacle too late, docs/controllers.md)
MPC_RUN: tuple[str, str, str] = ("mpc", "paper", "k_nearest")
#: ... on every ``MPC_EVERY``-th layout (coprime to the generator's 4 levels: every level, difficulty bin and
#: gap bin is covered; 19 of the 200 layouts, about 210 simulated seconds), seed 0
MPC_EVERY = 11
MPC_SEEDS: tuple[int, ...] = (0,)


def solver_summary(run: Mapping[str, Any]) -> dict[str, Any] | None:
    """A run's online-solver statistics over its layouts (``None`` for a controller without a solver):
    ``layouts``, ``qps``, ``samples``, ``failures`` by kind (summed), ``slack_active``, ``inaccurate``;
    per solve sample (all followers at one solve) the wall time's ``sample_mean_s`` (weighted by samples),
    ``sample_p95_worst_s`` (the largest per-layout 95th percentile) and ``sample_max_s``, the thread's
    CPU time ``sample_cpu_mean_s``; per QP ``qp_mean_s``, ``qp_max_s``; per layout ``wall_mean_s``,
    ``wall_max_s``, and ``wall_per_sim_s`` (wall over simulated seconds, all layouts); ``sim_s``, ``cpu_s``
    (the evaluating processes' CPU time, summed) and ``cpu_per_sim_s``."""
    rows = [r for r in run["layouts"] if r.get("solver")]
    if not rows:
        return None
    sv = [r["solver"] for r in rows]

    def wmean(key: str, weight: str) -> float | None:
        pairs = [(s[key], s[weight]) for s in sv if s.get(key) is not None and s.get(weight)]
        n = sum(w for _, w in pairs)
        return sum(v * w for v, w in pairs) / n if n else None

    def most(key: str) -> float | None:
        vals = [s[key] for s in sv if s.get(key) is not None]
        return max(vals) if vals else None

    kinds: dict[str, int] = {}
    for s in sv:
        for kind, n in (s.get("failures_by_kind") or {}).items():
            kinds[kind] = kinds.get(kind, 0) + int(n)
    walls = [float(r["wall_time_s"]) for r in rows if r.get("wall_time_s") is not None]
    cpus = [float(r["cpu_time_s"]) for r in rows if r.get("cpu_time_s") is not None]
    sim = sum(float(r.get("sim_time_s") or 0.0) for r in rows)
    return {"solver": sv[0].get("solver"), "layouts": len(rows), "qps": sum(int(s.get("solves", 0)) for s in sv),
            "samples": sum(int(s.get("samples", 0)) for s in sv), "failures": sum(kinds.values()),
            "failures_by_kind": kinds, "slack_active": sum(int(s.get("slack_active", 0)) for s in sv),
            "inaccurate": sum(int(s.get("inaccurate", 0)) for s in sv),
            "sample_mean_s": wmean("sample_time_mean_s", "samples"), "sample_p95_worst_s": most("sample_time_p95_s"),
            "sample_max_s": most("sample_time_max_s"), "sample_cpu_mean_s": wmean("sample_cpu_time_mean_s", "samples"),
            "qp_mean_s": wmean("qp_time_mean_s", "solves"), "qp_max_s": most("qp_time_max_s"),
            "wall_mean_s": sum(walls) / len(walls) if walls else None, "wall_max_s": max(walls) if walls else None,
            "wall_per_sim_s": sum(walls) / sim if walls and sim > 0 else None,
            "sim_s": sim, "cpu_s": sum(cpus) if cpus else None,
            "cpu_per_sim_s": sum(cpus) / sim if cpus and sim > 0 else None}


def _ms(x: float | None) -> str:
    return "—" if x is None else f"{1e3 * x:.1f}"


def graded_summary(run: Mapping[str, Any]) -> dict[str, Any]:
    """Pass rate per difficulty bin and per gap bin, the outcome counts and the two targets of a run."""
    rows = run["layouts"]
    by_d = [[r for r in rows if _bin_of(r["difficulty"]) == i] for i in range(len(DIFFICULTY_BINS))]
    by_g = [[r for r in rows if _gap_of(r["gap"]) == i] for i in range(len(GAP_BINS) + 1)]
    count = {o: sum(r["outcome"] == o for r in rows) for o in ("pass", "collision", "divergence", "stall")}
    wide_stalls = [r["index"] for r in rows if r["stalled_seeds"] and (r["gap"] is None or r["gap"] > 2.0)]
    n = len(rows)
    return {"n": n, "counts": count, "pass_rate": count["pass"] / max(n, 1),
            "by_difficulty": [(sum(r["outcome"] == "pass" for r in b), len(b)) for b in by_d],
            "by_gap": [(sum(r["outcome"] == "pass" for r in b), len(b)) for b in by_g],
            "stall_seeds": sum(r["stalled_seeds"] for r in rows),
            "collision_seeds": sum(r["collided_seeds"] for r in rows),
            "divergence_seeds": sum(r["diverged_seeds"] for r in rows),
            "wide_gap_stalls": wide_stalls, "solver": solver_summary(run)}


def graded_markdown(doc: Mapping[str, Any]) -> str:
    """The graded suite's tables (markdown) from its JSON (``{"suite": ..., "runs": [...]}``, the
    ``graded`` part of the stress JSON): pass rate per difficulty bin and per narrowest-gap bin for
    every run, outcomes counted apart, and the targets (>= 98 % pass; no stall where the narrowest gap
    is wider than 2 body diameters) met or missed. Numbers only from ``doc``."""
    su = doc["suite"]
    runs = list(doc["runs"])
    sums = [graded_summary(r) for r in runs]
    n_bins = [sum(1 for r in runs[0]["layouts"] if _bin_of(r["difficulty"]) == i)
              for i in range(len(DIFFICULTY_BINS))] if runs else []
    lines = [
        f"Graded suite: {su['layouts']} generated layouts (generator seed {su['layout_seed']}), seeds "
        f"{seeds_text(su['seeds'])} each, noise on; difficulty `D = ρ + 2 max(0, 1 - γ/4) + min(μ, 1)` "
        f"(`ρ` obstacles on a follower's lane per follower, `γ` narrowest gap in body diameters, `μ` mover "
        f"speed over the formation's). Pass rate (layouts passed / layouts) per difficulty bin:",
        "",
        "| run | " + " | ".join(f"D {_bin_label(i)} ({n_bins[i]})" for i in range(len(DIFFICULTY_BINS)))
        + " | all | collision / divergence / stall (layouts; seeds) |",
        "|---|" + "---:|" * (len(DIFFICULTY_BINS) + 1) + "---|",
    ]
    for r, s in zip(runs, sums):
        cells = [f"{p}/{n}" if n else "—" for p, n in s["by_difficulty"]]
        c = s["counts"]
        lines.append(f"| {run_label(r)} | " + " | ".join(cells)
                     + f" | **{c['pass']}/{s['n']}** ({100.0 * s['pass_rate']:.1f} %) | {c['collision']} / "
                       f"{c['divergence']} / {c['stall']}; {s['collision_seeds']} / {s['divergence_seeds']} / "
                       f"{s['stall_seeds']} |")
    lines += ["", "Pass rate per narrowest gap `γ` (body diameters):", "",
              "| run | " + " | ".join(f"γ {_gap_label(i)}" for i in range(len(GAP_BINS) + 1)) + " |",
              "|---|" + "---:|" * (len(GAP_BINS) + 1)]
    for r, s in zip(runs, sums):
        lines.append(f"| {run_label(r)} | " + " | ".join(f"{p}/{n}" if n else "—" for p, n in s["by_gap"]) + " |")
    lines += ["", "Targets (≥ 98 % of layouts pass; no stall in a layout whose narrowest gap is wider than 2 body "
                  "diameters):", ""]
    for r, s in zip(runs, sums):
        t1 = "met" if s["pass_rate"] >= 0.98 else "missed"
        ws = s["wide_gap_stalls"]
        t2 = "met" if not ws else f"missed (layouts {', '.join(map(str, ws[:12]))}{' …' if len(ws) > 12 else ''})"
        lines.append(f"- {run_label(r)}: {100.0 * s['pass_rate']:.1f} % pass ({t1}); stalls beyond 2 body "
                     f"diameters: {t2}; {r['wall_time_s']:.0f} s wall.")
    lines += _solver_markdown(doc, runs, sums)
    return "\n".join(lines) + "\n"


def _solver_markdown(doc: Mapping[str, Any], runs: Sequence[Mapping[str, Any]],
                     sums: Sequence[Mapping[str, Any]]) -> list[str]:
    """The online-solver runs (``mpc``): the analytic runs on the same layouts, the solver's cost and failures;
    or why the MPC run is missing (``doc["mpc_skipped"]``)."""
    lines: list[str] = []
    if doc.get("mpc_skipped"):
        lines += ["", f"Model-predictive reference: not run ({doc['mpc_skipped']})."]
    solved = [(r, s) for r, s in zip(runs, sums) if s.get("solver")]
    if not solved:
        return lines
    full = [(r, s) for r, s in zip(runs, sums) if not s.get("solver")]
    for r, s in solved:
        idx = {row["index"] for row in r["layouts"]}
        lines += ["", f"{run_label(r)} runs on {len(idx)} of the {doc['suite']['layouts']} layouts (indices "
                      f"{', '.join(map(str, sorted(idx)[:6]))}{', …' if len(idx) > 6 else ''}). Every run on exactly "
                      f"these layouts and seeds:", "",
                  "| run | passed | collision / divergence / stall (layouts) | least clearance to obstacles (m) | "
                  "to robots (m) |", "|---|---:|---|---:|---:|"]
        for rr, _ in [(r, s)] + full:
            if list(rr["seeds"]) != list(r["seeds"]):
                continue
            sub = [row for row in rr["layouts"] if row["index"] in idx]
            if len(sub) != len(idx):
                continue
            cnt = {o: sum(row["outcome"] == o for row in sub) for o in ("pass", "collision", "divergence", "stall")}

            def least(key: str) -> str:
                vals = [row[key] for row in sub if row.get(key) is not None]
                return f"{min(vals):.3f}" if vals else "—"

            lines.append(f"| {run_label(rr)} | {cnt['pass']}/{len(sub)} | {cnt['collision']} / {cnt['divergence']} / "
                         f"{cnt['stall']} | {least('min_clearance_obstacles_m')} | {least('min_clearance_robots_m')} |")
        v = s["solver"]
        fk = v["failures_by_kind"]
        infeasible = fk.get("primal_infeasible", 0) + fk.get("dual_infeasible", 0)
        other = v["failures"] - infeasible - fk.get("max_iter", 0) - fk.get("time_limit", 0)
        lines += ["", f"Its solver ({v['solver']}), over those {v['layouts']} layouts: {v['qps']} QPs in "
                      f"{v['samples']} solve samples (one QP per follower per sample); wall time per solve sample "
                      f"{_ms(v['sample_mean_s'])} ms mean, {_ms(v['sample_p95_worst_s'])} ms p95 (the worst "
                      f"layout's), {_ms(v['sample_max_s'])} ms max ({_ms(v['sample_cpu_mean_s'])} ms CPU mean); per "
                      f"QP {_ms(v['qp_mean_s'])} ms mean, {_ms(v['qp_max_s'])} ms max; failures (each fell back on "
                      f"the previous plan): {v['failures']} — {infeasible} infeasible, {fk.get('max_iter', 0)} "
                      f"iteration cap, {fk.get('time_limit', 0)} time limit, {other} other; {v['slack_active']} "
                      f"solves needed clearance slack. Wall time per layout {v['wall_mean_s']:.1f} s mean, "
                      f"{v['wall_max_s']:.1f} s max ({v['wall_per_sim_s']:.1f} s per simulated second); "
                      + (f"CPU time {v['cpu_s']:.0f} s for {v['sim_s']:.0f} simulated seconds "
                         f"({v['cpu_per_sim_s']:.2f} s per simulated second); " if v.get("cpu_s") else "")
                      + f"{r['wall_time_s']:.0f} s wall for the run."]
    return lines


def plot_pass_rate(doc: Mapping[str, Any], path: str) -> None:
    """PNG: pass rate against difficulty (bins of :data:`DIFFICULTY_BINS`), one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    x = np.arange(len(DIFFICULTY_BINS))
    for r in doc["runs"]:
        s = graded_summary(r)
        y = [p / n if n else np.nan for p, n in s["by_difficulty"]]
        ax.plot(x, y, marker="o", label=run_label(r).replace("`", ""))
    ax.set_xticks(x, [_bin_label(i) for i in range(len(DIFFICULTY_BINS))])
    ax.set_xlabel("difficulty D (bin)")
    ax.set_ylabel("layouts passed (fraction)")
    ax.set_ylim(-0.03, 1.03)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    su = doc["suite"]
    ax.set_title(f"graded suite: {su['layouts']} layouts, {len(su['seeds'])} seeds each", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_graded_suite(runs: Iterable[tuple[str, str, str]] = stress.SUITE_RUNS, layouts: int = 200,
                     seeds: Iterable[int] = (0, 1), layout_seed: int = 0, k: int = 4, engine: str = "local",
                     workers: int | None = None, progress: Callable[[str], None] | None = None,
                     mpc: tuple[str, str, str] | None = MPC_RUN, mpc_every: int = MPC_EVERY,
                     mpc_seeds: Iterable[int] = MPC_SEEDS) -> dict[str, Any]:
    """Every ``(controller, variant, sensing)`` of ``runs`` on the same graded layouts (:func:`run_graded`),
    then the model-predictive run ``mpc`` (``None``: none) on every ``mpc_every``-th layout, ``mpc_seeds``.
    Without the ``mpc`` extra the MPC run is skipped and ``mpc_skipped`` says why.

    Returns ``{"suite": {layouts, seeds, layout_seed, k, bins}, "runs": [...], "wall_time_s"}`` (and
    ``mpc_skipped``)."""
    t0 = time.perf_counter()
    sd = [int(s) for s in seeds]
    todo = [(c, v, sens, 1, sd) for c, v, sens in runs]
    skipped = None
    if mpc is not None:
        from ..controllers.mpc import require_osqp

        try:
            require_osqp()
            todo.append((*mpc, int(mpc_every), [int(s) for s in mpc_seeds]))
        except ImportError as exc:
            skipped = str(exc)
            if progress is not None:
                progress(f"graded {mpc[0]}: skipped ({skipped})")
    out = []
    for c, v, sens, every, sds in todo:
        r = run_graded(c, v, layouts, sds, layout_seed, sensing=sens, k=k, engine=engine, workers=workers,
                       every=every)
        out.append(r)
        if progress is not None:
            s = graded_summary(r)
            progress(f"graded {c}/{v} [{sens}{f', every {_nth(every)} layout' if every > 1 else ''}]: "
                     f"{s['counts']['pass']}/{s['n']} pass, {r['wall_time_s']:.0f} s")
    doc = {"suite": {"layouts": int(layouts), "seeds": sd, "layout_seed": int(layout_seed), "k": int(k),
                     "difficulty_bins": list(DIFFICULTY_BINS), "gap_bins": list(GAP_BINS)},
           "runs": out, "wall_time_s": time.perf_counter() - t0}
    if skipped:
        doc["mpc_skipped"] = skipped
    return doc
