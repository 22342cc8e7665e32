"""Obstacle stress suite: seeded procedural obstacle layouts by family.

A *layout* is a fixed list of circular obstacles (the scenario's ordinary
``obstacles.circles`` entries: ``center``/``radius`` plus ``velocity`` or a
pingpong ``path``) and a reference at one speed, generated from
``(family, speed, index, seed)`` by :func:`generate_layout` -- the same
arguments give the same layout, bit for bit. Layouts stay fixed across the
evaluation seeds (noise, disturbances and the NN's ``V`` vary with the seed),
which is why they are not drawn by the scenario's per-reset ``randomize:``
section (:mod:`rise_formation_env.sim.randomization` draws a new layout for every
seed); the validity rule is that section's one (``clear_start``: no obstacle
edge within ``clear_start`` m of a robot's start disc centre, and a free lane
of half-width ``lane`` along the leader's path for static obstacles, Remark 6:
the leader does not avoid).

Families (positions in the start frame of the reference: ``x`` ahead, ``y``
left; ``x_enc = max(8, 4 v)`` m is where the formation meets the layout, so
that the start-up transient has settled):

=============  ==============================================================
``single``     one static circle (r 0.3-1.0 m) on a random follower's lane
``sweep``      one static circle (r 0.3-1.0 m) anywhere across the lanes
``cluster``    3-5 static circles (r 0.3-0.7 m), centre spacing 1.5-3.0 m
``gate``       two static circles either side of a follower's lane, gap 1.2-2.0 m
``head_on``    one circle moving against the formation on a follower's lane, 0.5-2 m/s
``crossing``   one circle crossing an outer arm (pingpong path, never onto the
               leader's lane), 0.3-1.0 m/s, timed to meet the formation
``overtaking`` one circle moving with the formation at 20-60 % of its speed on a
               follower's lane (the formation overtakes it)
``turn_exit``  a 90 deg left/right bump turn, one static circle on a follower's
               lane 2-6 m after the turn's exit
=============  ==============================================================

:func:`run_stress` evaluates a controller on every layout (``seeds`` each, via
:func:`rise_formation_env.evaluate`) on the engine of
:func:`rise_formation_env.bench.sweep.run_tasks` and aggregates per family and
speed: layouts that are collision-free **and** divergence-free in every seed
(a divergence is a failure, never "no collision"), stalls (a seed ended by
``formation error > 5 L_d`` without any collision: a follower held up and left behind), least
obstacle/robot clearances. :func:`plot_heatmap` draws the pass fractions.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from .formatting import fixed_text, seeds_text

__all__ = [
    "FAMILIES",
    "Layout",
    "generate_layout",
    "generate_layouts",
    "robot_start_discs",
    "start_discs",
    "follower_lanes",
    "static_lane_free",
    "layout_valid",
    "run_layout",
    "run_stress",
    "StressReport",
    "plot_heatmap",
    "SUITE_RUNS",
    "run_suite",
    "stress_markdown",
]

FAMILIES: tuple[str, ...] = ("single", "sweep", "cluster", "gate", "head_on", "crossing", "overtaking", "turn_exit")

#: base scenario of every layout (its circles are replaced)
BASE_SCENARIO = "paper_scenario2"
#: edge-to-start-disc-centre clearance and free leader lane half-width (m), as ``randomize.obstacles``
CLEAR_START = 3.0
LANE = 0.6
#: a stall: the env's formation-error runaway (``termination.max_error_factor`` L_d)
STALL_CAUSE = "formation error"
#: a layout "engaged" the avoidance when a robot came within this distance (m, = s_d) of an obstacle
ENGAGED_M = 1.5


@dataclass(frozen=True)
class Layout:
    """One generated obstacle layout.

    Attributes:
        family, speed, index, seed: what generated it (:func:`generate_layout`).
        circles: ``obstacles.circles`` entries (JSON-native dicts, start frame, m, m/s).
        turns: ``reference.turns`` entries (``[]``: a straight run).
        max_cycles: episode length in control samples (the formation passes the layout).
    """

    family: str
    speed: float
    index: int
    seed: int
    circles: tuple[dict[str, Any], ...]
    turns: tuple[dict[str, float], ...] = ()
    max_cycles: int = 10000

    def scenario(self, base: str = BASE_SCENARIO, sensing: str = "nearest", k: int = 4) -> dict[str, Any]:
        """The scenario mapping for :func:`rise_formation_env.evaluate` (``sensing``, ``k``:
        ``obstacles.sensing`` / ``obstacles.k``; ``"nearest"`` is the paper's)."""
        ref: dict[str, Any] = {"kind": "bump_turns", "v": float(self.speed), "turns": [dict(t) for t in self.turns]} \
            if self.turns else {"kind": "constant", "v": float(self.speed), "omega": 0.0}
        return {
            "base": base,
            "name": f"stress_{self.family}_{self.speed:g}_{self.index}",
            "sim": {"max_cycles": int(self.max_cycles)},
            "reference": ref,
            "obstacles": {"robots_as_obstacles": True, "sensing_range": 5.0, "sensing": str(sensing), "k": int(k),
                          "circles": [dict(c) for c in self.circles]},
        }

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def robot_start_discs(base: str = BASE_SCENARIO) -> tuple[np.ndarray, float, float]:
    """Start disc centres ``(N, 2)`` (m, start frame; init offsets off), the body radius (m)
    and the control sample (s) of ``base``."""
    from ..envs.parallel_env import parallel_env

    env = parallel_env(base, **{"init.offset": 0.0})
    env.reset(seed=0)
    c = np.asarray(env.core.body_centers()[0], float)
    r = float(env.core.body_radius)
    dt = float(env.dt_control)
    env.close()
    return c, r, dt


_DISCS: dict[str, tuple[np.ndarray, float, float]] = {}


def start_discs(base: str = BASE_SCENARIO) -> tuple[np.ndarray, float, float]:
    """:func:`robot_start_discs` of ``base``, computed once per process."""
    if base not in _DISCS:
        _DISCS[base] = robot_start_discs(base)
    return _DISCS[base]


def follower_lanes(base: str = BASE_SCENARIO) -> tuple[np.ndarray, float]:
    """The followers' lanes (lateral start offsets ``y`` of F1.. in formation order, m) and the body radius (m)."""
    c, r, _dt = start_discs(base)
    return c[1:, 1].copy(), r


def layout_valid(layout: Layout, base: str = BASE_SCENARIO, clear_start: float = CLEAR_START) -> bool:
    """No obstacle edge within ``clear_start`` m of any robot's start disc centre at ``t = 0``."""
    c = start_discs(base)[0]
    for o in layout.circles:
        p = np.asarray(o["center"], float)
        if np.min(np.hypot(*(c - p).T)) - o["radius"] < clear_start:
            return False
    return True


def _lanes(base: str) -> np.ndarray:
    """Lateral offsets ``y`` (m) of the followers' start discs (index 0 = the leader's)."""
    return start_discs(base)[0][:, 1]


def _rng(family: str, speed: float, index: int, seed: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(family.encode()), int(round(speed * 1000)), int(index)])


def _static(x: float, y: float, r: float) -> dict[str, Any]:
    return {"center": [float(x), float(y)], "radius": float(r)}


def _off_lane(y: float, r: float) -> bool:
    return abs(y) - r >= LANE


def _turn_pose(v: float, turn: Mapping[str, float], t: float, n: int = 4000) -> tuple[float, float, float]:
    """Reference pose ``(x, y, theta)`` at time ``t`` (start at the origin, heading 0) of one bump turn."""
    from ..sim.reference import bump_turn_rate

    ts = np.linspace(0.0, t, n + 1)
    w, _, _ = bump_turn_rate(ts, np.array([turn["t0"]]), np.array([turn["duration"]]),
                             np.array([math.radians(turn["angle_deg"])]))
    th = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(ts))))
    x = np.sum(0.5 * (np.cos(th[1:]) + np.cos(th[:-1])) * np.diff(ts)) * v
    y = np.sum(0.5 * (np.sin(th[1:]) + np.sin(th[:-1])) * np.diff(ts)) * v
    return float(x), float(y), float(th[-1])


def _draw(family: str, v: float, rng: np.random.Generator, base: str
          ) -> tuple[list[dict[str, Any]], list[dict[str, float]], float]:
    """One candidate: circles, turns, time (s) by which the formation has met the layout."""
    lanes = _lanes(base)
    side_lanes = lanes[np.abs(lanes) >= 1.0]  # followers off the leader's lane (F5 shares it)
    x_enc = max(8.0, 4.0 * v)
    t_m = x_enc / v
    lane = float(rng.choice(side_lanes))
    if family == "single":
        r = rng.uniform(0.3, 1.0)
        y = lane + rng.uniform(-0.3, 0.3)
        return [_static(x_enc, y, r)], [], t_m
    if family == "sweep":
        r = rng.uniform(0.3, 1.0)
        y = rng.uniform(lanes.min() - 1.0, lanes.max() + 1.0)
        return [_static(x_enc, y, r)], [], t_m
    if family == "cluster":
        n = int(rng.integers(3, 6))
        sp = rng.uniform(1.5, 3.0)
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        pts: list[tuple[float, float, float]] = []
        for _ in range(200):
            if len(pts) == n:
                break
            r = rng.uniform(0.3, 0.7)
            x = x_enc + rng.uniform(0.0, sp * n)
            y = side * rng.uniform(LANE + r, abs(lanes).max() + 1.0)
            if all(math.hypot(x - a, y - b) >= sp for a, b, _ in pts):
                pts.append((x, y, r))
        if len(pts) < n:
            return [], [], t_m
        return [_static(*p) for p in pts], [], (x_enc + sp * n) / v
    if family == "gate":
        gap = rng.uniform(1.2, 2.0)
        r1, r2 = rng.uniform(0.3, 0.7, 2)
        return [_static(x_enc, lane + gap / 2 + r1, r1), _static(x_enc, lane - gap / 2 - r2, r2)], [], t_m
    if family in ("head_on", "overtaking"):
        r = rng.uniform(0.3, 0.6)
        u = -rng.uniform(0.5, 2.0) if family == "head_on" else rng.uniform(0.2, 0.6) * v
        x0 = x_enc - u * t_m  # the leader would meet it at x_enc at t_m
        t_pass = t_m + (0.0 if u < 0 else 6.0 / (v - u))  # overtaking: the formation (~6 m long) passes it
        return [{"center": [float(x0), float(lane)], "radius": float(r), "velocity": [float(u), 0.0]}], [], t_pass
    if family == "crossing":
        r = rng.uniform(0.3, 0.6)
        u = rng.uniform(0.3, 1.0)
        side = 1.0 if rng.uniform() < 0.5 else -1.0
        y_in = side * (LANE + r)  # never onto the leader's lane
        y_out = side * (abs(lanes).max() + 4.0)
        # pingpong from y0 toward the leader's lane (stopping short of it), timed to be on the
        # outer arm's lane when the formation passes
        y_arm = side * abs(lanes).max()
        y0 = y_arm + side * min(u * t_m, abs(y_out - y_arm))
        path = [[float(x_enc), float(y0)], [float(x_enc), float(y_in)]]
        return [{"center": [float(x_enc), float(y0)], "radius": float(r), "path": path, "speed": float(u),
                 "path_mode": "pingpong"}], [], t_m
    if family == "turn_exit":
        t0 = 3.0
        T = max(4.0, 12.0 / v)  # turn radius >= 7.6 m (Scenario I: 12.7 m)
        angle = 90.0 if rng.uniform() < 0.5 else -90.0
        turn = {"t0": float(t0), "duration": float(T), "angle_deg": float(angle)}
        after = rng.uniform(2.0, 6.0)
        t_exit = t0 + T + after / v
        x, y, th = _turn_pose(v, turn, t_exit)
        r = rng.uniform(0.3, 0.8)
        off = lane + rng.uniform(-0.3, 0.3)  # lateral offset from the path, in the rotated frame
        cx, cy = x - math.sin(th) * off, y + math.cos(th) * off
        return [_static(cx, cy, r)], [turn], t_exit
    raise ValueError(f"family: one of {list(FAMILIES)}, got {family!r}")


def static_lane_free(layout_circles: Sequence[Mapping[str, Any]], turns: Sequence[Any]) -> bool:
    """Static obstacles of a straight run keep the leader's lane (half-width ``LANE``) free (Remark 6)."""
    if turns:
        return True
    return all(_off_lane(o["center"][1], o["radius"]) for o in layout_circles
               if "velocity" not in o and "path" not in o)


def generate_layout(family: str, speed: float, index: int, seed: int = 0, base: str = BASE_SCENARIO,
                    tries: int = 32) -> Layout:
    """The layout ``index`` of ``family`` at reference speed ``speed`` (m/s); deterministic.

    Candidates are drawn from ``np.random.default_rng([seed, crc32(family), speed mm/s, index])``
    until one is valid (:func:`layout_valid`, leader lane free); a family whose candidates
    all fail raises ``RuntimeError``.

    Raises:
        ValueError: unknown family, speed outside ``(0, 20]`` m/s or a negative index.
    """
    if family not in FAMILIES:
        raise ValueError(f"family: one of {list(FAMILIES)}, got {family!r}")
    if not (np.isfinite(speed) and 0.0 < speed <= 20.0):
        raise ValueError(f"speed: in (0, 20] m/s, got {speed!r}")
    if index < 0:
        raise ValueError(f"index: >= 0, got {index!r}")
    rng = _rng(family, float(speed), int(index), int(seed))
    for _ in range(tries):
        circles, turns, t_met = _draw(family, float(speed), rng, base)
        t_end = t_met + max(3.0, 6.0 / speed)  # the formation passes the layout and regroups
        lay = Layout(family, float(speed), int(index), int(seed), tuple(circles), tuple(turns),
                     int(round(t_end / start_discs(base)[2])))
        if circles and static_lane_free(circles, turns) and layout_valid(lay, base):
            return lay
    raise RuntimeError(f"generate_layout: no valid {family} layout in {tries} tries (speed {speed}, index {index})")


def generate_layouts(families: Iterable[str] = FAMILIES, speeds: Iterable[float] = (1.0, 2.0, 3.0, 5.0),
                     layouts: int = 2, seed: int = 0, base: str = BASE_SCENARIO) -> list[Layout]:
    """Every ``(family, speed, index < layouts)`` layout, in that order."""
    return [generate_layout(f, float(v), i, seed, base) for f in families for v in speeds for i in range(layouts)]


def run_layout(task: Mapping[str, Any]) -> dict[str, Any]:
    """One layout on all its seeds (a :func:`rise_formation_env.bench.sweep.run_tasks` task).

    ``task``: ``layout`` (:meth:`Layout.to_dict`), ``controller``, ``variant``, ``seeds``,
    ``params``. Returns the per-layout outcome (JSON-native), with the evaluation's ``wall_time_s`` and,
    for a controller with an online solver (``mpc``), its ``solver`` statistics.
    """
    from .evaluation import evaluate

    d = dict(task["layout"])
    lay = Layout(**{**d, "circles": tuple(d["circles"]), "turns": tuple(d["turns"])})
    scen = lay.scenario(task.get("base", BASE_SCENARIO), task.get("sensing", "nearest"), int(task.get("k", 4)))
    cpu0 = time.process_time()
    r = evaluate(task["controller"], scen, seeds=list(task["seeds"]),
                 variant=task["variant"], params=dict(task.get("params") or {}), keep_histories=False)
    per = r.diverged["per_seed"]
    hits = list(r.collisions["per_seed"])
    causes = [p["cause"] for p in per if p["diverged"]]
    # a stall: the run ended by the formation-error runaway (STALL_CAUSE) in a seed without any collision
    stalls = sum(1 for p, c in zip(per, hits) if p["diverged"] and STALL_CAUSE in p["cause"] and c == 0)
    other = sum(1 for p, c in zip(per, hits) if p["diverged"] and not (STALL_CAUSE in p["cause"] and c == 0))
    collided_seeds = sum(1 for c in hits if c > 0)
    return {
        "family": lay.family, "speed": lay.speed, "index": lay.index,
        "seeds": len(per), "collided_seeds": collided_seeds, "diverged_seeds": other,
        "stalled_seeds": stalls, "ok": collided_seeds == 0 and not causes,
        "min_clearance_obstacles_m": r.min_clearance_m["obstacles"],
        "min_clearance_robots_m": r.min_clearance_m["robots"],
        "causes": sorted(set(causes)),
        "divergence_times_s": [p["time_s"] for p in per if p["diverged"]],
        # some robot came within s_d of an obstacle (otherwise "no collision" is vacuous)
        "engaged": bool(r.min_clearance_m["obstacles"] is not None and r.min_clearance_m["obstacles"] < ENGAGED_M),
        "wall_time_s": float(r.wall_time_s), "sim_time_s": float(r.sim_time_s),
        "cpu_time_s": time.process_time() - cpu0,  # this process's (the evaluation runs in it)
        # a controller with an online solver (mpc): its solver_stats() over the layout's seeds
        **({"solver": dict(r.solver)} if getattr(r, "solver", None) else {}),
    }


@dataclass
class StressReport:
    """Per-layout outcomes and the per ``(family, speed)`` table."""

    controller: str
    variant: str
    seeds: list[int]
    layouts: list[dict[str, Any]]
    wall_time_s: float
    cells: list[dict[str, Any]] = field(default_factory=list)
    #: ``obstacles.sensing`` / ``obstacles.k`` of every layout (``"nearest"``: the paper's)
    sensing: str = "nearest"
    k: int = 4
    #: the scenario the layouts were built on (a name, or the absolute path of a file)
    base: str = BASE_SCENARIO

    def __post_init__(self) -> None:
        if not self.cells:
            self.cells = _aggregate(self.layouts)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, path: str | None = None) -> str:
        text = json.dumps(self.to_dict(), indent=2, allow_nan=False, default=_nan_none)
        if path is not None:
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(text + "\n")
        return text

    def table(self) -> str:
        """The text table: one line per family and speed."""
        head = (f"{self.controller} [{self.variant}] stress suite, sensing {_sensing_text(self.sensing, self.k)}, "
                f"seeds {seeds_text(self.seeds)} per layout, noise on"
                + ("" if self.base == BASE_SCENARIO else f", layouts on {self.base}"))
        lines = [head, f"{'family':<11} {'v m/s':>5} {'ok/layouts':>10} {'collided':>8} {'diverged':>8} "
                       f"{'stalled':>7} {'min obst m':>10} {'min robot m':>11} {'not engaged':>11}"]
        for c in self.cells:
            lines.append(f"{c['family']:<11} {c['speed']:>5g} {c['ok']:>5d}/{c['layouts']:<4d} "
                         f"{c['collided']:>8d} {c['diverged']:>8d} {c['stalled']:>7d} "
                         f"{_fmt(c['min_clearance_obstacles_m']):>10} {_fmt(c['min_clearance_robots_m']):>11} "
                         f"{c['not_engaged']:>11d}")
        n_ok = sum(c["ok"] for c in self.cells)
        n = sum(c["layouts"] for c in self.cells)
        lines.append(f"total: {n_ok}/{n} layouts collision- and divergence-free "
                     f"(collided/diverged/stalled = layouts with >= 1 such seed; not engaged = no robot came "
                     f"within {ENGAGED_M:g} m of an obstacle); wall {self.wall_time_s:.1f} s")
        return "\n".join(lines)


def _sensing_text(sensing: str, k: int) -> str:
    return f"k_nearest (k = {k})" if sensing == "k_nearest" else "nearest (paper)"


def _nan_none(x: Any) -> Any:  # pragma: no cover - json default
    return None


def _fmt(x: float | None) -> str:
    """A clearance of the stress tables (m, three decimals; ``"—"`` for none)."""
    return fixed_text(x, 3, finite=True)


def _aggregate(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    keys: list[tuple[str, float]] = []
    for r in rows:
        k = (r["family"], r["speed"])
        if k not in keys:
            keys.append(k)
    cells = []
    for fam, v in keys:
        rs = [r for r in rows if r["family"] == fam and r["speed"] == v]

        def least(name: str) -> float | None:
            vals = [r[name] for r in rs if r[name] is not None and np.isfinite(r[name])]
            return float(min(vals)) if vals else None

        cells.append({
            "family": fam, "speed": v, "layouts": len(rs), "ok": sum(bool(r["ok"]) for r in rs),
            "collided": sum(r["collided_seeds"] > 0 for r in rs), "diverged": sum(r["diverged_seeds"] > 0 for r in rs),
            "stalled": sum(r["stalled_seeds"] > 0 for r in rs),
            "not_engaged": sum(not r.get("engaged", True) for r in rs),
            "min_clearance_obstacles_m": least("min_clearance_obstacles_m"),
            "min_clearance_robots_m": least("min_clearance_robots_m"),
        })
    return cells


def run_stress(controller: str, variant: str = "paper", families: Iterable[str] = FAMILIES,
               speeds: Iterable[float] = (1.0, 2.0, 3.0, 5.0), layouts: int = 2, seeds: Iterable[int] = range(8),
               layout_seed: int = 0, params: Mapping[str, Any] | None = None, engine: str = "local",
               address: str | None = None, workers: int | None = None,
               progress: Callable[[int, int], None] | None = None, sensing: str = "nearest",
               k: int = 4, base: str = BASE_SCENARIO) -> StressReport:
    """Evaluate ``controller``/``variant`` on every generated layout.

    Args:
        base: the scenario every layout is built on (its circles replaced, its reference set
            by the layout): a shipped name or a YAML path of one's own (made absolute, so that
            worker processes and Ray tasks in another folder find it).
        families, speeds, layouts, layout_seed: which layouts (:func:`generate_layouts`).
        seeds: evaluation seeds of every layout (noise on, as the base scenario).
        params: controller parameter overrides.
        engine, address, workers: :func:`rise_formation_env.bench.sweep.run_tasks` (one task per layout).
        progress: ``progress(done, total)``.
        sensing, k: ``obstacles.sensing`` (``"nearest"``, the paper's, or ``"k_nearest"``) and ``obstacles.k``
            of every layout.
    """
    from ..sim.obstacles import K_MAX, SENSING_MODES
    from .sweep import run_tasks

    if sensing not in SENSING_MODES:
        raise ValueError(f"sensing: one of {list(SENSING_MODES)}, got {sensing!r}")
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= K_MAX:
        raise ValueError(f"k: an integer in [1, {K_MAX}], got {k!r}")
    from ..sim.config import load_scenario

    if isinstance(base, str) and base.endswith((".yaml", ".yml")) and os.path.isfile(base):
        base = os.path.abspath(base)
    load_scenario(base)  # a bad base fails here (ConfigError naming it), not in every task
    t0 = time.perf_counter()
    seeds = [int(s) for s in seeds]
    lays = generate_layouts(list(families), [float(v) for v in speeds], int(layouts), int(layout_seed), base=base)
    items = [{"layout": lay.to_dict(), "controller": controller, "variant": variant, "seeds": seeds,
              "params": dict(params or {}), "sensing": sensing, "k": int(k), "base": base} for lay in lays]
    out: list[dict[str, Any] | None] = [None] * len(items)
    done = 0
    for i, res in run_tasks(run_layout, items, engine=engine, address=address, workers=workers):
        if isinstance(res, BaseException):
            raise RuntimeError(f"stress: layout {lays[i].family}/{lays[i].speed:g}/{lays[i].index}: {res}")
        out[i] = res
        done += 1
        if progress is not None:
            progress(done, len(items))
    return StressReport(controller, variant, seeds, [r for r in out if r is not None], time.perf_counter() - t0,
                        sensing=sensing, k=int(k), base=base)


def relative_luminance(rgb: Sequence[float]) -> float:
    """WCAG relative luminance of an sRGB colour with channels in [0, 1] (alpha ignored)."""
    def lin(c: float) -> float:
        return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (lin(float(c)) for c in rgb[:3])
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def text_color_on(rgb: Sequence[float]) -> str:
    """``"black"`` or ``"white"``, whichever contrasts more with the background ``rgb`` (WCAG contrast
    ratio: black wins above a relative luminance of about 0.179)."""
    lum = relative_luminance(rgb)
    return "black" if (lum + 0.05) / 0.05 >= 1.05 / (lum + 0.05) else "white"


def plot_heatmap(report: StressReport, path: str) -> None:
    """Heatmap PNG: families x speeds, colour = fraction of layouts collision- and divergence-free."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(dict.fromkeys(c["family"] for c in report.cells))
    speeds = sorted(set(c["speed"] for c in report.cells))
    M = np.full((len(fams), len(speeds)), np.nan)
    txt = {}
    for c in report.cells:
        i, j = fams.index(c["family"]), speeds.index(c["speed"])
        M[i, j] = c["ok"] / c["layouts"]
        txt[i, j] = f"{c['ok']}/{c['layouts']}" + (f"\n{c['stalled']} stall" if c["stalled"] else "")
    fig, ax = plt.subplots(figsize=(max(5.0, 1.3 * len(speeds) + 2.5), 0.55 * len(fams) + 1.8))
    im = ax.imshow(M, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), s in txt.items():  # black or white by the cell's luminance
        ax.text(j, i, s, ha="center", va="center", fontsize=8, color=text_color_on(im.cmap(im.norm(M[i, j]))))
    ax.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
    ax.set_yticks(range(len(fams)), fams)
    ax.set_xlabel("reference speed (m/s)")
    ax.set_title(f"{report.controller} [{report.variant}], {_sensing_text(report.sensing, report.k)}\nlayouts collision- and divergence-free "
                 f"({len(report.seeds)} seed{'' if len(report.seeds) == 1 else 's'} each)", fontsize=9)
    fig.colorbar(im, ax=ax, fraction=0.05)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: the runs of the maintainer's stress suite (``python benchmarks/regenerate_docs.py stress``):
#: ``(controller, variant, sensing)``; the printed law first. Only the ``knn_avoidance`` variants
#: (``stabilised_high_gain``, ``stabilised_gap``) read the ``k_nearest`` channels; the others' trajectories
#: with ``k_nearest`` are exactly those with the paper's sensing (the first 24 columns and their noise do
#: not change; tested), so they run once, and ``stabilised_gap`` (inert with the paper's sensing) runs with
#: ``k_nearest`` only.
SUITE_RUNS: tuple[tuple[str, str, str], ...] = (
    ("nn_rise", "paper", "nearest"), ("nn_rise", "stabilised", "nearest"),
    ("nn_rise", "stabilised_high_gain", "nearest"), ("computed_torque", "stabilised", "nearest"),
    ("nn_rise", "stabilised_high_gain", "k_nearest"), ("nn_rise", "stabilised_gap", "k_nearest"))


def run_suite(runs: Iterable[tuple[str, str, str]] = SUITE_RUNS, families: Iterable[str] = FAMILIES,
              speeds: Iterable[float] = (1.0, 2.0, 3.0, 5.0), layouts: int = 2, seeds: Iterable[int] = range(8),
              layout_seed: int = 0, k: int = 4, engine: str = "local", workers: int | None = None,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every ``(controller, variant, sensing)`` of ``runs`` on the same generated layouts (:func:`run_stress`).

    Returns the stress JSON document: ``{"suite": {families, speeds, layouts, seeds, layout_seed, k},
    "runs": [StressReport.to_dict(), ...], "wall_time_s"}`` (:func:`stress_markdown` renders it).
    """
    t0 = time.perf_counter()
    fams, sp, sd = list(families), [float(v) for v in speeds], [int(x) for x in seeds]
    out = []
    for c, v, sens in runs:
        rep = run_stress(c, v, fams, sp, layouts, sd, layout_seed, engine=engine, workers=workers, sensing=sens, k=k)
        out.append(rep.to_dict())
        if progress is not None:
            progress(f"{c}/{v} [{sens}]: {sum(x['ok'] for x in rep.cells)}/{len(rep.layouts)} layouts ok, "
                     f"{rep.wall_time_s:.0f} s")
    return {"suite": {"families": fams, "speeds": sp, "layouts": int(layouts), "seeds": sd,
                      "layout_seed": int(layout_seed), "k": int(k), "base": BASE_SCENARIO},
            "runs": out, "wall_time_s": time.perf_counter() - t0}


def _run_label(r: Mapping[str, Any]) -> str:
    law = "printed law (46)" if r["variant"] == "paper" else f"`{r['variant']}`"
    return f"`{r['controller']}` {law}, {'k_nearest' if r.get('sensing') == 'k_nearest' else 'paper sensing'}"


def stress_markdown(doc: Mapping[str, Any]) -> str:
    """The stress tables (markdown) from the stress JSON of :func:`run_suite`.

    ``doc`` may also be one :meth:`StressReport.to_dict` or a list of them (``rise-formation stress --json``
    outputs). Three parts: layouts passed (collision- and divergence-free in every seed) per family, summed over
    the speeds, for every run; per run the family/speed cells that failed (with what happened: collided,
    diverged, stalled) and the least clearances; and a verdict line per run saying where Claim 3
    (collision-free avoidance) holds on these layouts and where not. Numbers only from ``doc``.
    """
    if isinstance(doc, Mapping) and "suite" not in doc:  # one StressReport.to_dict()
        doc = [doc]
    if not isinstance(doc, Mapping):  # a list of StressReport.to_dict(): the suite from its runs
        runs_ = list(doc)
        cells0 = runs_[0]["cells"]
        doc = {"suite": {"families": list(dict.fromkeys(c["family"] for c in cells0)),
                         "speeds": sorted({c["speed"] for c in cells0}),
                         "layouts": max(c["layouts"] for c in cells0), "seeds": runs_[0]["seeds"],
                         "layout_seed": "?", "k": next((r["k"] for r in runs_ if r.get("sensing") == "k_nearest"),
                                                       4)}, "runs": runs_}
    su = doc["suite"]
    fams = list(su["families"])
    speeds = [float(v) for v in su["speeds"]]
    order = {r: i for i, r in enumerate(SUITE_RUNS)}
    runs = sorted(doc["runs"], key=lambda r: order.get((r["controller"], r["variant"], r.get("sensing", "nearest")),
                                                          len(order)))
    lines = [
        f"Stress suite: {su['layouts']} generated layouts per family and speed "
        f"({', '.join(f'{v:g}' for v in speeds)} m/s; generator seed {su['layout_seed']}), "
        f"seeds {seeds_text(su['seeds'])} each, noise on; a layout passes when every seed is collision- "
        f"**and** divergence-free (a divergence or a stall is a failure). `k_nearest`: k = {su['k']}.",
        "",
        "| run | " + " | ".join(fams) + " | total |",
        "|---|" + "---:|" * (len(fams) + 1),
    ]
    for r in runs:
        cells = r["cells"]
        row = []
        for f in fams:
            cs = [c for c in cells if c["family"] == f]
            row.append(f"{sum(c['ok'] for c in cs)}/{sum(c['layouts'] for c in cs)}")
        tot_ok, tot = sum(c["ok"] for c in cells), sum(c["layouts"] for c in cells)
        lines.append(f"| {_run_label(r)} | " + " | ".join(row) + f" | **{tot_ok}/{tot}** |")
    lines += ["", "| run | least obstacle clearance (m) | least robot clearance (m) | stalled layouts | "
                  "failed cells (family @ m/s: passed/layouts; c = collided, d = diverged, s = stalled) |",
              "|---|---:|---:|---:|---|"]
    for r in runs:
        cells = r["cells"]

        def least(key: str) -> str:
            vals = [c[key] for c in cells if c[key] is not None]
            return _fmt(min(vals)) if vals else "—"

        bad = []
        for c in cells:
            if c["ok"] < c["layouts"]:
                how = "".join(t for t, n in (("c", c["collided"]), ("d", c["diverged"]), ("s", c["stalled"])) if n)
                bad.append(f"{c['family']} @ {c['speed']:g}: {c['ok']}/{c['layouts']} {how}")
        lines.append(f"| {_run_label(r)} | {least('min_clearance_obstacles_m')} | {least('min_clearance_robots_m')} | "
                     f"{sum(c['stalled'] for c in cells)} | {'; '.join(bad) if bad else 'none'} |")
    if any(r.get("sensing") == "k_nearest" for r in runs):
        lines += ["", "Only `stabilised_high_gain` and `stabilised_gap` read the `k_nearest` channels; the other "
                      "controllers' trajectories with `k_nearest` are exactly those with the paper's sensing (the "
                      "paper's 24 observation columns and their noise are unchanged), so they are run once."]
    lines += ["", "Where Claim 3 holds on these layouts (every layout of the family passed at every speed):", ""]
    for r in runs:
        ok_f = [f for f in fams if all(c["ok"] == c["layouts"] for c in r["cells"] if c["family"] == f)]
        no_f = [f for f in fams if f not in ok_f]
        tot_ok = sum(c["ok"] for c in r["cells"])
        tot = sum(c["layouts"] for c in r["cells"])
        holds = ", ".join(ok_f) if ok_f else "no family"
        fails = (f"; not in {', '.join(no_f)}" if no_f else "; in every family")
        lines.append(f"- {_run_label(r)}: {tot_ok}/{tot} layouts ({100.0 * tot_ok / max(tot, 1):.0f} %); "
                     f"holds in {holds}{fails}.")
    return "\n".join(lines) + "\n"
