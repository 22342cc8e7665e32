"""The figures of the reproduction report (like Figs. 5-7 of the paper, plus diagnostics).

:func:`write_figures` draws them from the recorded histories of the results
(:class:`~rise_formation_env.bench.metrics.EpisodeHistory`, never by re-simulating);
:func:`plot_evaluation` is the one-run figure of ``rise-formation evaluate --plot``.
"""

from __future__ import annotations

import os
from typing import Mapping, Sequence

import numpy as np

from ..bench.evaluation import EvaluationResult
from ..bench.formatting import number_text as _num
from .verdicts import ended_early_text as _div_text, is_noisy as _noisy, verdicts_for

__all__ = ["write_figures", "plot_evaluation", "plot_errors", "running_mean", "error_legend_handles",
           "followers_inside_turn", "share_ylim", "alpha_sweep_bars", "DIAGNOSTIC_LABELS", "SMOOTH_WINDOW_S",
           "avoidance_title", "inside_caption"]

#: the controller internals of the diagnostics figure: (``EpisodeHistory.extra`` key, y label in mathtext)
DIAGNOSTIC_LABELS = (("alpha", r"$\alpha(t)$"), ("beta1", r"$\beta_1(t)$"), ("W_norm", r"$\|\hat W\|_F$"))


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
    from ..sim.config import load_scenario
    from ..sim.formation import build_graph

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
        ax_sep.text(h.divergence_time, 0.98, f"diverged at {h.divergence_time:.2f} s ", va="top",
                    ha="right", fontsize=7, transform=ax_sep.get_xaxis_transform())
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


def share_ylim(axes: Sequence) -> tuple[float, float] | None:
    """Give every axis of ``axes`` the union of their y-ranges (one scale per figure row); returns it."""
    axes = [ax for ax in axes if ax is not None]
    if not axes:
        return None
    lims = [ax.get_ylim() for ax in axes]
    lo, hi = min(min(a, b) for a, b in lims), max(max(a, b) for a, b in lims)
    for ax in axes:
        ax.set_ylim(lo, hi)
    return lo, hi


def alpha_sweep_bars(results: Sequence[EvaluationResult]) -> list[dict]:
    """The bars of the constant-alpha figure, one per run (first seed), in the given order:
    ``label`` (α), ``height`` (simulated seconds) and ``capped`` -- the run reached its horizon, so the
    bar is the horizon, not a time to divergence."""
    out = []
    for r in results:
        capped = r.diverged["per_seed"][0]["ended"] == "horizon"
        out.append({"label": f"{r.params['alpha0']:g}", "height": float(r.per_seed[0]["sim_time_s"]),
                    "capped": capped})
    return out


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


def inside_caption(direction: str, inside: Sequence[str], tm: float) -> str:
    """Caption of a turn's inset: the followers on its inside (innermost first) and when (``""`` for none)."""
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
    from ..sim.formation import build_graph

    return build_graph(res.config().formation)


def _circles_for(res: EvaluationResult, h):
    from ..sim.obstacles import circle_positions, compile_obstacles

    cfg = res.config()
    arrs = compile_obstacles(cfg.obstacles)
    if arrs.n_circles == 0:
        return None, None
    pos = circle_positions(arrs, np.asarray(h.pose_t, dtype=float))  # (P, M, 2)
    return pos, arrs.radius


def _first_turn(scenario: str = "paper_scenario1"):
    from ..sim.config import load_scenario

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
    caption = inside_caption(direction, inside, tm)
    ins.set_title(f"{_names_text(inside)}, t ≈ {tm:g} s", fontsize=7)
    ax.indicate_inset_zoom(ins, edgecolor="#808080")
    return caption


def _seed_shown(res: EvaluationResult) -> str:
    return f"seed {res.seeds[0]}"


def _n_seeds(res: EvaluationResult) -> str:
    n = len(res.seeds)
    return f"{n} seed{'s' if n != 1 else ''}"


def avoidance_title(key: str, res: EvaluationResult, h) -> str:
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
        handles = trajectory_legend_handles(g.names, links=True)
        fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=8, frameon=False)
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
        rows: tuple[list, list] = ([], [])
        for i, (k, lab) in enumerate(panels):
            ax_s, ax_b = fig.add_subplot(gs[0, i]), fig.add_subplot(gs[1, i])
            plot_errors(ax_s, ax_b, hist(k), f"{lab}, {_seed_shown(results[k])}", legend=False,
                        smooth=_noisy(results[k]))
            rows[0].append(ax_s)
            rows[1].append(ax_b)
        for row in rows:  # one y-range per row: the controllers compare by eye
            share_ylim(row)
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
                              title=avoidance_title(k, res, h))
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

        from .reproduction_report import probe_sampling_text

        fig = Figure(figsize=(4.6 * len(diag), 7), layout="constrained")
        gs = fig.add_gridspec(3, len(diag))
        for i, (k, lab) in enumerate(diag):
            h = hist(k)
            ex = h.extra
            for row, (name, ylabel) in enumerate(DIAGNOSTIC_LABELS):
                ax = fig.add_subplot(gs[row, i])
                if name in ex:
                    for j, rn in enumerate(h.robots):
                        ax.plot(ex["t"], ex[name][:, j], color=robot_color(j), lw=0.8, label=rn)
                    ax.set_ylabel(ylabel)
                    ax.grid(True, color="#e6e6e6", lw=0.6)
                else:  # a quantity this controller does not have: no empty axes
                    ax.set_axis_off()
                    ax.text(0.5, 0.5, f"{ylabel}: not part of this controller", ha="center", va="center",
                            transform=ax.transAxes, fontsize=9, color="#606060")
                if row == 0:
                    ax.set_title(lab, fontsize=9)
                if ax.lines and not any(a.get_legend() for a in fig.axes):
                    ax.legend(fontsize=6, ncol=3)
                if row == 2:
                    ax.set_xlabel("t (s)")
        fig.suptitle(f"Controller internals ({probe_sampling_text()}), {_seed_shown(results[diag[0][0]])}")
        out["fig_diagnostics"] = _save(fig, os.path.join(out_dir, "fig_diagnostics.png"))

    # alpha sweep
    sweep = sorted(((k, r) for k, r in results.items() if k.startswith("alpha_sweep/")),
                   key=lambda kr: kr[1].params.get("alpha0", 0))
    if sweep:
        from matplotlib.patches import Patch

        fig = Figure(figsize=(6.4, 3.8), layout="constrained")
        ax = fig.add_subplot(1, 1, 1)
        bars = alpha_sweep_bars([r for _, r in sweep])
        style = {True: dict(facecolor="#aed6f1", edgecolor="#2e86c1", hatch="//"), False: dict(facecolor="#c0392b")}
        for b in bars:
            ax.bar(b["label"], b["height"], **style[b["capped"]])
        horizon = max(r.horizon_s for _, r in sweep)
        lines = []
        try:  # the linear analysis's limits, placed between the swept values (categorical axis)
            from . import stability as analysis
            from .reproduction_report import control_dt

            alphas = [r.params["alpha0"] for _, r in sweep]
            for crit, lab, ls in ((analysis.critical_alpha(), "linear limit, continuous time", "--"),
                                  (analysis.critical_alpha(dt=control_dt()), "linear limit, sampled", ":")):
                if alphas[0] <= crit <= alphas[-1]:
                    x = float(np.interp(crit, alphas, np.arange(len(alphas))))
                    lines.append(ax.axvline(x, color="#404040", ls=ls, lw=1.0, label=f"{lab}: α = {crit:.2f}"))
        except ImportError:  # pragma: no cover
            pass
        ax.set_xlabel("constant α")
        ax.set_ylabel("simulated time (s)")
        handles = [Patch(**style[False], label="diverged: time to divergence"),
                   Patch(**style[True], label=f"no divergence within {horizon:g} s (the run's horizon)")]
        ax.legend(handles=handles + lines, loc="upper right", fontsize=7)
        ax.set_ylim(0, horizon * 1.5)
        ax.set_title(f"NN/RISE with constant α, Scenario I without noise, {_seed_shown(sweep[0][1])}", fontsize=9)
        out["fig_alpha_sweep"] = _save(fig, os.path.join(out_dir, "fig_alpha_sweep.png"))
    return out
