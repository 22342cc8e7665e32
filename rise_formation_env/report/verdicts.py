"""The verdicts of the reproduction report: criteria, thresholds and the rules that apply them.

Each claim of the paper has one :class:`Criterion` (:data:`CRITERIA`: the text
printed in the report, on stdout and in ``reproduce.json``, with its
thresholds); :func:`run_verdicts` applies them to the measured results, the
single source of every verdict of the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from ..bench.comparison import per_follower_below
from ..bench.evaluation import EvaluationResult
from ..bench.formatting import number_text, small_number_text
from ..bench.metrics import FINAL_WINDOW_S  # the final window (s) of the convergence criteria

__all__ = ["CRITERIA", "Criterion", "Verdict", "verdicts_for", "run_verdicts", "format_verdicts",
           "convergence_verdict", "boundedness_verdict", "comparison_verdict", "comparison_verdict_obj",
           "avoidance_verdict", "CONVERGENCE_RATIO", "CONVERGENCE_FALLING", "CONVERGENCE_GROWTH_MAX",
           "BOUNDED_GROWTH_MAX", "AVOIDANCE_S_D", "ended_early_text",
           "md_cell", "is_noisy"]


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


def ended_early_text(res: EvaluationResult) -> str:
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


def _window_scan(res: EvaluationResult, growth_max: float = CONVERGENCE_GROWTH_MAX) -> dict[str, Any]:
    """Per follower and error: last-window / peak ratio, growth and flatness of the last window
    (:func:`rise_formation_env.bench.metrics.convergence_summary`, means over seeds)."""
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
    levels = f"last-{FINAL_WINDOW_S:g}-s mean up to {small_number_text(floor_sep)} m / {small_number_text(floor_brg)} rad"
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
        return "fails", f"only {len(res.completed_seeds)}/{n} seeds ran to the end: {ended_early_text(res)}"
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
        return "fails", f"only {len(res.completed_seeds)}/{n} seeds ran to the end: {ended_early_text(res)}"
    w = _window_scan(res, BOUNDED_GROWTH_MAX)
    if w["grew"]:
        return "fails", (f"growing > {_pct(BOUNDED_GROWTH_MAX - 1)} in the last 5 s: {', '.join(w['grew'])}; "
                         f"{w['levels']}")
    return "bounded", f"ran to the end, not growing: {w['levels']}"


def _errors(res: EvaluationResult) -> dict[str, Any]:
    return {"per_follower": res.per_follower, "completed_seeds": res.completed_seeds}


def comparison_verdict(a: EvaluationResult, b: EvaluationResult) -> tuple[str, list[str], list[str]]:
    """Is ``a`` (NN/RISE) below ``b`` (NN) for every follower, both errors?

    Returns (``holds``/``fails``/``undefined``, the followers where it fails,
    the ones where the difference exceeds two standard errors in ``a``'s favour).
    """
    if not a.completed_seeds or not b.completed_seeds:
        return "undefined", [], []
    fails, sig = [], []
    for f, c in per_follower_below(_errors(a), _errors(b)).items():  # a missing mean is a failure here
        if not all(x["below"] for x in c.values()):
            fails.append(f)
        elif all(x["significant"] for x in c.values()):
            sig.append(f)
    return ("holds" if not fails else "fails"), fails, sig


def avoidance_verdict(res: EvaluationResult, s_d: float = AVOIDANCE_S_D) -> tuple[str, str]:
    """``holds`` / ``fails`` / ``vacuous`` (nothing came near) / ``control`` (avoidance off), with the numbers."""
    mc = res.min_clearance_m
    n, n_col = len(res.seeds), res.collisions["total"]
    hit = sum(1 for c in res.collisions["per_seed"] if c)
    clear = f"closest {number_text(mc['obstacles'], 2)} m to an obstacle, {number_text(mc['robots'], 2)} m to a robot"
    who = [f"{r} {c}" for r, c in res.collisions["per_robot"].items() if c]
    if who:
        clear += "; contacts by robot: " + ", ".join(who)
    if "avoidance" in res.params and res.params["avoidance"] is None:
        return "control", f"avoidance off: {hit}/{n} seeds collide ({n_col} contacts; {clear})"
    if res.diverged["count"]:
        return "fails", ended_early_text(res) + (f"; {hit}/{n} seeds collide" if n_col else "")
    if n_col:
        return "fails", f"{hit}/{n} seeds collide ({n_col} contacts; {clear})"
    if mc["obstacles"] is None or mc["obstacles"] >= s_d:
        return "vacuous", f"no robot came within s_d = {s_d:g} m of an obstacle ({clear})"
    return "holds", f"no collision in {'the one seed' if n == 1 else f'any of the {n} seeds'} ({clear})"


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


def md_cell(text: str) -> str:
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
    cfg = res.config()
    return len(cfg.obstacles.circles) + len(cfg.obstacles.walls) > 0


def is_noisy(res: EvaluationResult) -> bool:
    """Whether ``res``'s scenario (with its overrides) has sensor noise or disturbances."""
    ef = res.config().effects
    return bool(ef.noise or ef.disturbance)


def verdicts_for(res: EvaluationResult) -> dict[str, Verdict]:
    """The verdicts the report applies to a run like ``res`` (decided from its scenario):
    obstacles -> ``avoidance``; else noise or disturbances on -> ``boundedness``; else ``convergence``."""
    if _has_obstacles(res):
        key, fn = "avoidance", avoidance_verdict
    elif is_noisy(res):
        key, fn = "boundedness", boundedness_verdict
    else:
        key, fn = "convergence", convergence_verdict
    v, why = fn(res)
    return {key: Verdict(CRITERIA[key], v, why)}


def comparison_verdict_obj(a: EvaluationResult, b: EvaluationResult) -> Verdict:
    """Claim 2 (:func:`comparison_verdict`) as a :class:`Verdict` with its detail text."""
    verdict, fails, sig = comparison_verdict(a, b)
    if verdict == "undefined":
        why = "NN/RISE " + ended_early_text(a) if not a.completed_seeds else "NN [15] " + ended_early_text(b)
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
