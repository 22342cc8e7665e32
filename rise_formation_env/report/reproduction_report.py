"""The reproduction report: the markdown of ``docs/reproduction.md`` from the measured results.

:func:`render_report` computes every number, table and verdict of the report
in Python (:func:`report_context`) and renders the text with the Jinja2
template ``templates/reproduction.md.j2`` shipped in the package (found via
:mod:`importlib.resources`). The template holds the prose; no number is typed
into it. An optional obstacle stress-suite table (Claim 3) is rendered from
``stress`` (the JSON of ``rise-formation stress --json``) when given.
"""

from __future__ import annotations

import os
import re
from typing import Any, Mapping, Sequence

import numpy as np

from ..bench.evaluation import EvaluationResult
from .reproduction_plan import PAPER_TABLE_II, SWEEP_HORIZON_S, Run
from ..bench.formatting import number_text as _num, seeds_text as _seed_text
from .verdicts import CRITERIA, comparison_verdict_obj, run_verdicts
from .verdicts import ended_early_text as _div_text, md_cell as _md_cell

__all__ = ["render_report", "report_context", "error_table_md"]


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


#: a variant entry's heading line in a controller docstring: ````name```` or ````a```` / ````b````
_VARIANT_HEAD = re.compile(r"``[^`]+``(?: / ``[^`]+``)*")
#: Sphinx cross-reference roles, shown as plain code in the report
_ROLE = re.compile(r":(?:func|meth|mod|class|data|attr|obj):`~?\.?([^`]+)`")
#: the width the quoted descriptions are wrapped to (characters, before the ``> `` of the quote)
WRAP_WIDTH = 100


def variant_entries(doc: str) -> tuple[str, list[tuple[list[str], list[str]]]]:
    """The "Variants" section of a controller docstring (numpy style): its intro sentence and one
    ``(names, paragraphs)`` per entry.

    An entry starts at an unindented line holding only the variant name(s) (````paper```` or
    ````sigma_mod```` / ````e_mod````); its indented lines are the description, paragraphs split at
    blank lines. The section ends at the next unindented line that is not an entry heading (e.g.
    ``Notes:``), so nothing after it is quoted.
    """
    import inspect

    lines = inspect.cleandoc(doc or "").splitlines()
    k = next((i for i, ln in enumerate(lines) if ln.startswith("Variants")), None)
    if k is None:
        return "", []
    intro, i = [], k
    while i < len(lines) and lines[i].strip():
        intro.append(lines[i].strip())
        i += 1
    entries: list[tuple[list[str], list[str]]] = []
    for ln in lines[i:]:
        st = ln.strip()
        if not st:
            if entries and entries[-1][1] and entries[-1][1][-1]:
                entries[-1][1].append("")
            continue
        if not ln[0].isspace():
            if not _VARIANT_HEAD.fullmatch(st):
                break
            entries.append((re.findall(r"``([^`]+)``", st), [""]))
            continue
        if entries:
            entries[-1][1][-1] = (entries[-1][1][-1] + " " + st).strip()
    return " ".join(intro), [(names, [p for p in paras if p]) for names, paras in entries]


def _markdown_text(text: str) -> str:
    """reST inline markup of a docstring as markdown: ````x```` -> ```x```, roles -> code."""
    return _ROLE.sub(r"`\1`", text.replace("``", "`"))


def _variant_docs() -> dict[str, str]:
    """The "Variants" part of each controller's docstring (the controllers engineer's
    own account of what each variant changes and why), as markdown wrapped to
    :data:`WRAP_WIDTH` columns: one paragraph per variant, ``**`name`** — description``."""
    import textwrap

    from .. import controllers

    def wrap(text: str) -> str:
        return textwrap.fill(text, WRAP_WIDTH, break_long_words=False, break_on_hyphens=False)

    out: dict[str, str] = {}
    for name, cls in (("nn_rise", controllers.NNRISEPolicy), ("nn", controllers.NNPolicy),
                      ("computed_torque", controllers.ComputedTorquePolicy)):
        intro, entries = variant_entries(cls.__doc__ or "")
        paras = [wrap(_markdown_text(intro))] if intro not in ("", "Variants:") else []
        for names, body in entries:
            head = " / ".join(f"**`{n}`**" for n in names)
            first, rest = (body[0], body[1:]) if body else ("", [])
            paras.append(wrap(f"{head} — {_markdown_text(first)}"))
            paras += [wrap(_markdown_text(p)) for p in rest]
        out[name] = "\n\n".join(paras)
    return out


def controllers_available() -> dict[str, list[str]]:
    from .. import controllers

    return controllers.available()


def _alpha_at_zero() -> float:
    from ..controllers import laws

    return float(laws.alpha_gain(0.0, 0.0, 0.0))


def _fig_markdown(figures: Mapping[str, str], report_dir: str):
    """``fig(name, caption)`` of the template: the figure's markdown and a blank line, or ``""``."""
    def fig(name: str, caption: str) -> str:
        if name not in figures:
            return ""
        rel = os.path.relpath(figures[name], report_dir).replace(os.sep, "/")
        return f"![{caption}]({rel})\n\n*{caption}* (`{os.path.basename(figures[name])}`)\n\n"
    return fig


def _glance_context(R, V, nn_rise_vars, nn_vars) -> dict[str, list]:
    """The verdict lists of "At a glance": ``(controller, variant, Verdict)`` per claim."""
    claim1 = [(ctrl, v, vd) for ctrl, variants in (("nn_rise", nn_rise_vars), ("nn", nn_vars),
                                                   ("computed_torque", ["paper"]))
              for v in variants if (vd := V.get(f"I_ideal/{ctrl}/{v}", {}).get("convergence")) is not None]
    claim2 = [(v, vd) for v in nn_rise_vars if (vd := V.get(f"I_noisy/nn_rise/{v}", {}).get("below_nn_paper"))
              is not None]
    claim3 = [(k.split("/", 1)[1], which, V[k]["avoidance"]) for which in ("static", "moving", "both")
              for k in sorted(k for k in R if k.startswith(f"II_{which}/"))]
    return {"claim1": claim1, "claim2": claim2, "claim3": claim3}


def _table2_context(R, fol, nn_rise_vars, nn_vars, cmd) -> dict[str, list]:
    """Table II (with noise, beside the paper's rows; without noise) and one command per row."""
    rows = [(f"NN/RISE [{v}]", R.get(f"I_noisy/nn_rise/{v}")) for v in nn_rise_vars]
    rows += [(f"NN [15] [{v}]", R.get(f"I_noisy/nn/{v}")) for v in nn_vars]
    rows += [("computed torque (true model)", R.get("I_noisy/computed_torque/paper"))]
    paper_rows = [("NN/RISE", PAPER_TABLE_II["nn_rise"]), ("NN", PAPER_TABLE_II["nn"])]
    rows_i = [(f"NN/RISE [{v}]", R.get(f"I_ideal/nn_rise/{v}")) for v in nn_rise_vars]
    rows_i += [(f"NN [15] [{v}]", R.get(f"I_ideal/nn/{v}")) for v in nn_vars]
    rows_i += [("computed torque (true model)", R.get("I_ideal/computed_torque/paper"))]
    keys = ("separation_error_m", "bearing_error_rad")
    commands = [(f"NN/RISE [{v}]", cmd(f"I_noisy/nn_rise/{v}")) for v in nn_rise_vars]
    commands += [(f"NN [15] [{v}]", cmd(f"I_noisy/nn/{v}")) for v in nn_vars]
    commands += [("computed torque", cmd("I_noisy/computed_torque/paper"))]
    return {"noisy": [error_table_md(rows, key, fol, [(lab, v[key]) for lab, v in paper_rows]) for key in keys],
            "ideal": [error_table_md(rows_i, key, fol) for key in keys], "commands": commands}


def _actuator_context(R, nn_rise_vars, nn_vars) -> dict[str, list]:
    """Time at the torque bound and RMS wheel torque per controller, noise on / off."""
    rows, saturated = [], []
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
                    saturated.append(f"{group}/{ctrl}/{v}")
                cells_s.append(_num(smax, 2))
                cells_e.append(_num(max(r.control_effort["rms_wheel_torque_Nm"].values()), 1))
            rows.append({"label": f"{ctrl} [{v}]", "saturation": cells_s, "effort": cells_e})
    return {"rows": rows, "saturated": saturated}


def _alpha_sweep_context(R, a16: float) -> dict[str, Any] | None:
    """The constant-alpha sweep line of Claim 1 (and its threshold sentence), or ``None`` without one."""
    sweep = sorted(((r.params["alpha0"], r) for k, r in R.items() if k.startswith("alpha_sweep/")),
                   key=lambda ar: ar[0])
    if not sweep:
        return None
    cells = []
    for a0, r in sweep:
        row, ps = r.diverged["per_seed"][0], r.per_seed[0]
        if row["ended"] == "horizon":
            cells.append(f"α = {a0:g}: ran the {r.horizon_s:g} s")
        else:
            t = row["time_s"] if row["time_s"] is not None else ps["sim_time_s"]
            cells.append(f"α = {a0:g}: {'diverged' if row['diverged'] else row['ended']} at {_num(t, 2)} s")
    stable = [a0 for a0, r in sweep if r.completed_seeds]
    unstable = [a0 for a0, r in sweep if not r.completed_seeds]
    threshold = None
    if stable and unstable:
        if max(stable) < min(unstable):
            threshold = (f"The loop ran with α ≤ {max(stable):g} and failed from α = {min(unstable):g}"
                         + (f", so the printed α ≥ {a16:g} sits in the failing range." if min(unstable) <= a16
                            else "."))
        else:
            threshold = (f"No clean threshold: ran with α = {', '.join(f'{a:g}' for a in stable)}; failed with α = "
                         f"{', '.join(f'{a:g}' for a in unstable)}.")
    return {"horizon_s": SWEEP_HORIZON_S, "seed": sweep[0][1].seeds[0], "cells": cells, "threshold": threshold,
            "why": _alpha_gap_text(sweep, stable, unstable)}


def control_dt(scenario: str = "paper_scenario1_ideal") -> float:
    """The control period ``dt * physics_steps_per_action`` (s) of ``scenario`` (the sampled-loop analysis's ``dt``)."""
    from ..sim.config import load_scenario

    sim = load_scenario(scenario).sim
    return float(sim.dt * sim.physics_steps_per_action)


def _tiers(scenario: str = "paper_scenario1_ideal") -> dict[str, int]:
    """Robot -> its depth in the formation tree (the root 0, the robots following it 1, ...)."""
    from ..sim.config import load_scenario
    from ..sim.formation import build_graph

    g = build_graph(load_scenario(scenario).formation)
    depth: dict[str, int] = {}
    for k, n in enumerate(g.names):  # topological order: a leader before its followers
        depth[n] = 0 if g.parent[k] < 0 else depth[g.names[g.parent[k]]] + 1
    return depth


def probe_sampling_text(dt: float | None = None) -> str:
    """How the controller internals are sampled (:data:`.reproduction_plan.PROBE_STRIDE`, ``PROBE_DENSE``)."""
    from .reproduction_plan import PROBE_DENSE, PROBE_STRIDE

    dt = control_dt() if dt is None else dt
    return (f"sampled at every control step ({dt * 1e3:g} ms) for the first {PROBE_DENSE * dt:g} s and every "
            f"{PROBE_STRIDE * dt * 1e3:g} ms after")


def _names(xs: Sequence[str]) -> str:
    xs = list(xs)
    return xs[0] if len(xs) == 1 else ", ".join(xs[:-1]) + " and " + xs[-1]


def _alpha_gap_text(sweep, stable: Sequence[float], unstable: Sequence[float]) -> str | None:
    """Why the constant-alpha sweep fails below the continuous-time limit of the linear analysis:
    the sampled-loop limit and the heading-mode damping (:mod:`.stability`) and, measured
    in the failing sweep runs, which robots (by tier of the formation tree) reached the torque bound."""
    if not stable or not unstable:
        return None
    try:
        from . import stability as analysis
    except ImportError:  # pragma: no cover
        return None
    dt = control_dt()
    crit, crit_dt = analysis.critical_alpha(), analysis.critical_alpha(dt=dt)
    a_ok, a_bad = max(stable), min(unstable)
    if a_bad >= crit:  # the sweep agrees with the continuous-time limit: nothing to explain
        return None
    zeta = "; ".join(f"{analysis.heading_mode_damping(a):.3f} at α = {a:g}" for a in dict.fromkeys((5.0, a_ok, a_bad)))
    tiers = _tiers()
    at_bound = []
    hit_tiers: set[int] = set()
    for a0, r in sweep:
        if r.completed_seeds:
            continue
        hit = [n for n, t in r.saturation_time_s.items() if t > 0.0]
        hit_tiers.update(tiers.get(n, -1) for n in hit)
        at_bound.append(f"α = {a0:g}: {_names(hit) if hit else 'none'}")
    text = (f"Why the sweep fails below α = {crit:.2f}: that limit holds for one follower behind a leader that "
            f"drives straight, in continuous time. Run as the simulation runs it, with the torque held over each "
            f"{dt * 1e3:g} ms control step and `θ_jr` and the RISE integral integrated by forward Euler "
            f"(`stability.critical_alpha(dt={dt:g})`), the same loop loses stability at α = {crit_dt:.2f}. Below "
            f"that the heading mode is barely damped (damping ratio {zeta}; `stability.heading_mode_damping`), and "
            f"in the formation only the first tier follows a leader that drives straight: each further tier "
            f"follows a robot that oscillates. Robots at the wheel-torque bound in the runs that failed: "
            + "; ".join(at_bound) + ".")
    if hit_tiers and min(hit_tiers) >= 2:
        first = sorted(n for n, t in tiers.items() if t == 1)
        text += (f" The first tier ({_names(first)}) never reached it: the loop is lost down the chain, where "
                 f"the robots follow oscillating leaders and saturate, outside the linear model.")
    return text


def _internals_lines(R) -> tuple[list[str], list[str]]:
    """Claim 1's NN/RISE internals (alpha, beta1, weight norm of the first seed) and the weight drift."""
    lines = []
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
            lines.append(f"{k.split('/', 1)[1]} with noise, seed {r.seeds[0]}, largest over robots, "
                         f"{probe_sampling_text()} until t = {ex['t'][-1]:.2f} s{' (diverged)' if h.diverged else ''}: "
                         + "; ".join(parts) + ".")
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
    return lines, drift


def _claim1_context(R, V, nn_rise_vars, nn_vars) -> dict[str, Any]:
    """Claim 1: the verdict table, why the printed law fails, the alpha sweep, internals and drift."""
    rows = []
    for ctrl, variants in (("nn_rise", nn_rise_vars), ("nn", nn_vars), ("computed_torque", ["paper"])):
        for v in variants:
            cells = []
            for group, ck in (("I_ideal", "convergence"), ("I_noisy", "boundedness")):
                vd = V.get(f"{group}/{ctrl}/{v}", {}).get(ck)
                cells.append("—" if vd is None else f"**{vd.verdict}**: {_md_cell(vd.detail)}")
            rows.append((f"{ctrl} [{v}]", cells))
    a16 = _alpha_at_zero()
    p_ideal, p_noisy = R.get("I_ideal/nn_rise/paper"), R.get("I_noisy/nn_rise/paper")
    both = p_ideal is not None and p_noisy is not None
    try:
        from . import stability as analysis

        poles = {"critical": analysis.critical_alpha(), "at5": np.max(analysis.heading_loop_poles(5.0).real),
                 "critical_sampled": analysis.critical_alpha(dt=control_dt()), "dt_ms": control_dt() * 1e3,
                 "printed": np.max(analysis.heading_loop_poles(a16).real)}
    except ImportError:  # pragma: no cover
        poles = None
    diagnostics, drift = _internals_lines(R)
    return {"rows": rows, "alpha0": a16, "paper_ideal": _div_text(p_ideal) if both else None,
            "paper_noisy": _div_text(p_noisy) if both else None, "poles": poles,
            "sweep": _alpha_sweep_context(R, a16), "diagnostics": diagnostics, "drift": drift}


def _claim2_context(R, V, fol, nn_rise_vars, nn_vars) -> dict[str, Any]:
    """Claim 2: the paper's own check, the verdict table and the effort comparison with noise."""
    paper = [f"{f} ({'yes' if all(PAPER_TABLE_II['nn_rise'][k][f] < PAPER_TABLE_II['nn'][k][f] for k in ('separation_error_m', 'bearing_error_rad')) else 'no'})"  # noqa: E501
             for f in fol]
    rows = []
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
            rows.append((v, nv, cells))
    effort, more_torque = [], []
    b = R.get("I_noisy/nn/paper")
    if b is not None:
        def fol_rms(r):
            e = r.control_effort["rms_wheel_torque_Nm"]
            return np.mean([e[f] for f in fol if f in e])

        for v in nn_rise_vars:
            a = R.get(f"I_noisy/nn_rise/{v}")
            if a is not None and a.completed_seeds:
                ratios = [a.per_follower[f]["separation_error_m"] / b.per_follower[f]["separation_error_m"]
                          for f in fol if a.per_follower[f]["separation_error_m"] is not None
                          and b.per_follower[f]["separation_error_m"]]
                effort.append(f"[{v}] separation error {min(ratios):.2f}–{max(ratios):.2f} × NN's, "
                              f"RMS follower wheel torque {fol_rms(a):.1f} N m vs {fol_rms(b):.1f} N m")
                more_torque.append(fol_rms(a) > fol_rms(b))
    return {"paper": paper, "rows": rows, "effort": effort, "more_torque": bool(effort) and all(more_torque)}


def _claim3_context(R, V, fol, cmd) -> dict[str, list]:
    """Claim 3: one table row per Scenario II run."""
    rows = []
    for which in ("static", "moving", "both"):
        for k in sorted(k for k in R if k.startswith(f"II_{which}/")):
            r, vd = R[k], V[k]["avoidance"]
            errs = ", ".join(_num(r.per_follower[f]["separation_error_m"], 3) for f in fol)
            rows.append([k.split("/", 1)[1], which, f"**{vd.verdict}**: {_md_cell(vd.detail)}",
                         str(r.collisions["total"]), _num(r.min_clearance_m["obstacles"], 3),
                         _num(r.min_clearance_m["robots"], 3), errs, cmd(k)])
    return {"rows": rows}


def _mean_follower(r: EvaluationResult, key: str) -> float | None:
    vals = [pf.get(key) for pf in r.per_follower.values()]
    vals = [float(v) for v in vals if v is not None and np.isfinite(v)]
    return float(np.mean(vals)) if vals else None


def _ratio_word(a: float, b: float) -> str:
    """``"2.3x smaller"``-style comparison of ``a`` against ``b`` (both > 0)."""
    return f"{b / a:.1f}x smaller" if a < b else f"{a / b:.1f}x larger"


def _mpc_sentence(label: str, m: EvaluationResult, n: EvaluationResult) -> str:
    """Where the MPC (``m``) and NN/RISE (``n``) are each better on one setting, from their numbers only."""
    parts = []
    cm, cn = m.collisions["total"], n.collisions["total"]
    sm = sum(1 for c in m.collisions["per_seed"] if c)
    sn = sum(1 for c in n.collisions["per_seed"] if c)
    if cm or cn:
        if cm != cn:
            worse, ws, wc, better = ("the MPC", sm, cm, "NN/RISE") if cm > cn else ("NN/RISE", sn, cn, "the MPC")
            parts.append(f"{worse} collides ({wc} contacts in {ws} of {len(m.seeds)} seeds), {better} "
                         f"{'does not' if min(cm, cn) == 0 else f'less ({min(cm, cn)} contacts)'}")
        else:
            parts.append(f"both collide ({cm} contacts each)")
    else:
        parts.append("neither collides")
    dm, dn = m.diverged["count"], n.diverged["count"]
    if dm or dn:
        parts.append(f"episodes ended early: MPC {dm}, NN/RISE {dn}")
    for key, what, unit in (("separation_error_m", "separation error", "m"), ("bearing_error_rad", "bearing error",
                                                                              "rad")):
        a, b = _mean_follower(m, key), _mean_follower(n, key)
        if a is None or b is None or a <= 0 or b <= 0:
            continue
        who = "the MPC" if a < b else "NN/RISE"
        lo, hi = min(a, b), max(a, b)
        parts.append(f"{who} has the smaller mean {what} ({_num(lo, 4)} vs {_num(hi, 4)} {unit}, "
                     f"{hi / lo:.1f}x)")
    for key, what in (("obstacles", "obstacles"), ("robots", "other robots")):
        a, b = m.min_clearance_m.get(key), n.min_clearance_m.get(key)
        if a is None or b is None or not (np.isfinite(a) and np.isfinite(b)) or key == "obstacles" and min(a, b) > 5:
            continue
        who = "the MPC" if a > b else "NN/RISE"
        parts.append(f"{who} keeps more clearance to {what} ({_num(max(a, b), 3)} vs {_num(min(a, b), 3)} m)")
    wm, wn = m.wall_time_s / max(len(m.seeds), 1), n.wall_time_s / max(len(n.seeds), 1)
    parts.append(f"NN/RISE costs less ({_num(wn, 1)} vs {_num(wm, 1)} s wall per episode)" if wn < wm else
                 f"the MPC costs less ({_num(wm, 1)} vs {_num(wn, 1)} s wall per episode)")
    return f"{label}: " + "; ".join(parts) + "."


def _mpc_context(R: Mapping[str, EvaluationResult], fol: Sequence[str], cmd) -> dict[str, Any]:
    """The model-predictive reference beside NN/RISE (plan group ``mpc_compare``): one table row per run,
    one generated sentence per setting; ``rows`` empty when the plan had no MPC runs."""
    from .reproduction_plan import MPC_COMPARE, MPC_PEER, MPC_SEEDS

    rows, sentences = [], []
    for tag, _scen, _ov, label in MPC_COMPARE:
        m, n = R.get(f"mpc_compare/{tag}/mpc"), R.get(f"mpc_compare/{tag}/{MPC_PEER[0]}")
        for name, r, key in (("MPC", m, f"mpc_compare/{tag}/mpc"),
                             (f"NN/RISE [{MPC_PEER[1]}]", n, f"mpc_compare/{tag}/{MPC_PEER[0]}")):
            if r is None:
                continue
            sv = r.solver or {}
            solve = (f"{1e3 * sv['sample_time_mean_s']:.1f} / {1e3 * sv['sample_time_p95_s']:.1f} / "
                     f"{1e3 * sv['sample_time_max_s']:.1f}" if sv.get("sample_time_mean_s") is not None else "—")
            fails = (f"{sv['failures']} of {sv['solves']} ("
                     + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sv["failures_by_kind"].items() if v)
                     + ")" if sv.get("failures") else f"0 of {sv['solves']}") if sv.get("solves") else "—"
            rows.append([label, name, _seed_text(r.seeds),
                         ", ".join(_num(r.per_follower[f].get("separation_error_m"), 3) for f in fol),
                         _num(_mean_follower(r, "separation_error_m"), 4),
                         ", ".join(_num(r.per_follower[f].get("bearing_error_rad"), 3) for f in fol),
                         _num(_mean_follower(r, "bearing_error_rad"), 4),
                         f"{r.collisions['total']} ({sum(1 for c in r.collisions['per_seed'] if c)} seeds)",
                         _num(r.min_clearance_m["obstacles"], 3), _num(r.min_clearance_m["robots"], 3), solve, fails,
                         _num(r.wall_time_s / max(len(r.seeds), 1), 1), cmd(key)])
        if m is not None and n is not None:
            sentences.append(_mpc_sentence(label, m, n))
    ep = [(label, R[f"mpc_compare/{tag}/mpc"]) for tag, scen, _ov, label in MPC_COMPARE
          if scen == "paper_scenario2" and f"mpc_compare/{tag}/mpc" in R]
    target = None
    if ep:
        worst = max(r.wall_time_s / max(len(r.seeds), 1) for _, r in ep)
        full = all("max_cycles" not in (r.overrides or {}) and not r.diverged["count"] for _, r in ep)
        target = (f"one Scenario II episode of the MPC in <= {MPC_EPISODE_TARGET_S:.0f} s wall: "
                  + ("**met**" if worst <= MPC_EPISODE_TARGET_S else "**missed**")
                  + " (" + ", ".join(f"{lab}: {_num(r.wall_time_s / max(len(r.seeds), 1), 1)} s" for lab, r in ep)
                  + " per episode" + ("" if full else "; episodes cut or ended early, not the full 20 s") + ")")
    from ..controllers.mpc import MPC_GAINS

    return {"rows": rows, "sentences": sentences, "seeds": MPC_SEEDS, "target": target,
            "dt_ms": f"{1e3 * MPC_GAINS['dt']:g}", "horizon": MPC_GAINS["horizon"]}


#: the MPC's cost target: one full Scenario II episode (20 s simulated), wall seconds
MPC_EPISODE_TARGET_S = 120.0


def _variant_docs_context() -> list[tuple[str, str, str]]:
    """``(controller, its variants as markdown, the docstring's Variants part as a quote)``."""
    out = []
    for ctrl, text in _variant_docs().items():
        variants = ", ".join(f"`{v}`" for v in controllers_available().get(ctrl, []))
        out.append((ctrl, variants, "\n".join("> " + ln if ln.strip() else ">" for ln in text.splitlines())))
    return out


def _stress_context(stress: Any) -> list[dict[str, Any]]:
    """The optional stress-suite reports (``StressReport.to_dict()`` each, or a list of them, or the suite
    JSON of ``benchmarks/stress_suite.py`` with its ``runs``)."""
    if not stress:
        return []
    if isinstance(stress, Mapping) and "runs" in stress:
        stress = stress["runs"]
    return [dict(s) for s in (stress if isinstance(stress, (list, tuple)) else [stress])]


def _graded_summary(stress: Any) -> dict[str, Any] | None:
    """The graded suite's tables (:func:`rise_formation_env.bench.graded.graded_markdown`) from the ``graded``
    part of the stress JSON, or ``None`` without it."""
    if not isinstance(stress, Mapping) or not stress.get("graded"):
        return None
    from ..bench.graded import graded_markdown

    g = stress["graded"]
    return {"markdown": graded_markdown(g), "wall_time_s": g.get("wall_time_s")}


def _stress_summary(stress: Any) -> dict[str, Any] | None:
    """Summary tables and verdict lines of the stress suite (:func:`rise_formation_env.bench.stress.stress_markdown`) and where
    the numbers come from (the suite JSON's provenance), or ``None`` without stress results."""
    if not stress:
        return None
    from ..bench.stress import stress_markdown

    if isinstance(stress, Mapping) and "runs" in stress and not stress["runs"]:  # the graded suite only
        return None
    prov = stress.get("provenance", {}) if isinstance(stress, Mapping) else {}
    source = f"commit `{prov['commit']}`" if prov.get("commit") else ""
    wall = stress.get("wall_time_s") if isinstance(stress, Mapping) else None
    return {"markdown": stress_markdown(stress), "source": str(source), "wall_time_s": wall}


def budget_note(meta: Mapping[str, Any]) -> str:
    """The "Running it" sentence on the seed budget, for the run that was made: a smoke run (``--quick``
    or cut episodes) says it is one and names the full command; a full run with the default seeds says
    why they are the default; other seeds say what the default is."""
    from .reproduction_plan import DEFAULT_SEEDS_I, DEFAULT_SEEDS_II, QUICK_MAX_CYCLES

    defaults = f"Scenario I {DEFAULT_SEEDS_I}, Scenario II {DEFAULT_SEEDS_II}"
    full = "full-length episodes with the default seeds: `rise-formation reproduce` without `--quick`/`--max-cycles`"
    if meta.get("quick"):
        cut = meta.get("max_cycles_override") or QUICK_MAX_CYCLES
        return (f"a smoke run (`--quick`: one seed, episodes cut to {cut} control samples) that checks the pipeline, "
                f"not the paper; the report proper uses {full} ({defaults}).")
    if meta.get("max_cycles_override") is not None:
        return (f"episodes cut to {meta['max_cycles_override']} control samples (`--max-cycles`), so the numbers "
                f"do not reproduce the paper; the report proper uses {full} ({defaults}).")
    if (str(meta.get("seeds_i")), str(meta.get("seeds_ii"))) == (DEFAULT_SEEDS_I, DEFAULT_SEEDS_II):
        return ("the defaults, chosen so that the whole plan fits in 10 minutes on a 2-core machine; more seeds "
                "with `--seeds-i/--seeds-ii`.")
    return f"chosen with `--seeds-i/--seeds-ii` (defaults: {defaults})."


#: the commands a report without the stress suite names (``rise-formation stress``, then ``reproduce --stress``)
STRESS_HINT = {
    "run": "rise-formation stress --controller nn_rise --variant stabilised_high_gain --layouts 2 --json stress.json",
    "add": "rise-formation reproduce --stress stress.json",
}


def report_context(results: Mapping[str, EvaluationResult], runs: Sequence[Run], figures: Mapping[str, str],
                   report_dir: str, meta: Mapping[str, Any], stress: Any = None,
                   videos: Mapping[str, str] | None = None, smoke: bool = False) -> dict[str, Any]:
    """Everything the report template shows, computed from the run (see :func:`render_report`)."""
    R = results
    fol = list(next(iter(R.values())).per_follower) if R else []
    runs_by_key = {r.key: r for r in runs}
    nn_rise_vars = [r.variant for r in runs if r.group == "I_noisy" and r.controller == "nn_rise"]
    nn_vars = [r.variant for r in runs if r.group == "I_noisy" and r.controller == "nn"]
    V = run_verdicts(R)

    def cmd(key):
        return f"`{runs_by_key[key].command()}`" if key in runs_by_key else ""

    s1, s2 = R.get("I_noisy/nn_rise/paper"), R.get("II_both/nn_rise/paper")
    seeds_i = _seed_text(s1.seeds) if s1 else "?"
    seeds_ii = _seed_text(s2.seeds) if s2 else "?"
    budget = (f"Scenario I seeds {meta.get('seeds_i', seeds_i)}, Scenario II seeds {meta.get('seeds_ii', seeds_ii)}, "
              + (f"episodes cut to {meta['max_cycles_override']} control samples"
                 if meta.get("max_cycles_override") is not None else "full-length episodes"))
    return {
        "meta": meta, "fingerprint": meta.get("physics_fingerprint", "?"), "version": meta.get("version", "?"),
        "budget": budget, "n_runs": len(runs), "seeds_i": seeds_i, "seeds_ii": seeds_ii, "criteria": CRITERIA,
        "fig": _fig_markdown(figures, report_dir),
        "glance": _glance_context(R, V, nn_rise_vars, nn_vars),
        "table2": _table2_context(R, fol, nn_rise_vars, nn_vars, cmd),
        "actuator": _actuator_context(R, nn_rise_vars, nn_vars),
        "claim1": _claim1_context(R, V, nn_rise_vars, nn_vars),
        "claim2": _claim2_context(R, V, fol, nn_rise_vars, nn_vars),
        "claim3": _claim3_context(R, V, fol, cmd),
        "mpc": _mpc_context(R, fol, cmd),
        "mpc_extra": 'pip install "rise-formation-env[mpc]"',
        "stress": _stress_context(stress),
        "stress_summary": _stress_summary(stress),
        "graded_summary": _graded_summary(stress),
        "stress_hint": STRESS_HINT,
        "budget_note": budget_note(meta),
        "smoke": {"quick": bool(meta.get("quick")), "max_cycles": meta["max_cycles_override"]} if smoke else None,
        "videos": [({r.key: r.label for r in runs}.get(key, key), os.path.relpath(p, report_dir).replace(os.sep, "/"),
                    key) for key, p in (videos or {}).items()],
        "variant_docs": _variant_docs_context(),
        "timing": [[r.key, _seed_text(res.seeds), f"{res.sim_time_s:.1f}", f"{res.wall_time_s:.1f}",
                    "yes" if res.batched else "no"] for r in runs if (res := R.get(r.key)) is not None],
    }


def _template_environment():
    """The Jinja2 environment over the package's ``templates/`` folder (importlib.resources)."""
    import importlib.resources

    import jinja2

    root = importlib.resources.files("rise_formation_env.report") / "templates"

    def load(name: str):
        src = root / name
        if not src.is_file():
            return None
        return src.read_text(encoding="utf-8"), None, lambda: True

    env = jinja2.Environment(loader=jinja2.FunctionLoader(load), trim_blocks=True, lstrip_blocks=True,
                             keep_trailing_newline=True, autoescape=False, undefined=jinja2.StrictUndefined)
    env.filters["fmt"] = format
    env.filters["num"] = _num
    return env


def render_report(results: Mapping[str, EvaluationResult], runs: Sequence[Run], figures: Mapping[str, str],
                  report_dir: str, meta: Mapping[str, Any], stress: Any = None,
                  videos: Mapping[str, str] | None = None, smoke: bool = False) -> str:
    """The markdown reproduction report (numbers and verdicts from ``results``).

    Args:
        results: the evaluations by run key (:func:`~rise_formation_env.report.reproduction_plan.run_plan`).
        runs: the plan (:func:`~rise_formation_env.report.reproduction_plan.plan`).
        figures: figure name -> path (:func:`~rise_formation_env.report.reproduction_figures.write_figures`);
            linked relative to ``report_dir``.
        report_dir: the folder the report is written to.
        meta: ``command``, ``commit``, ``version``, ``physics_fingerprint``, ``wall_time_s``, ``cpus``,
            ``workers``, ``platform``, ``tau_max``, ``seeds_i``/``seeds_ii``, ``max_cycles_override``.
        stress: optional obstacle stress-suite results (``StressReport.to_dict()``, or a list of them,
            e.g. ``json.load`` of ``rise-formation stress --json``): a section after Claim 3
            (template ``templates/stress_section.md.j2``); none by default.
        videos: run key -> video path (``reproduce --videos``): a "Videos" section at the end.
        smoke: the episodes were cut (``meta["max_cycles_override"]``, ``meta["quick"]``): a note
            before "What is measured" says these numbers do not reproduce the paper.

    Returns:
        the report text, rendered from ``templates/reproduction.md.j2``.
    """
    ctx = report_context(results, runs, figures, report_dir, meta, stress, videos, smoke)
    return _template_environment().get_template("reproduction.md.j2").render(**ctx)
