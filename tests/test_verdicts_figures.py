"""Verdict criteria (one source for stdout, JSON and report) and the report figures."""

from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from rise_formation_env.report import reproduce as rp  # noqa: E402
from rise_formation_env.bench.evaluation import EvaluationResult  # noqa: E402
from rise_formation_env.report.rendering import plot_trajectories  # noqa: E402

FOL = ("F1", "F2", "F3", "F4", "F5")


def _fake(scenario="paper_scenario1", growth=1.0, final=0.01, peak=0.2, n=4, diverged=0, collisions=0,
          clearance=0.5, params=None) -> EvaluationResult:
    """A hand-made result: every follower's last-5-s error ``final``, the 5 s before ``final / growth``."""
    pf = {f: {"separation_error_m": final, "separation_error_m_std": 0.001, "bearing_error_rad": final,
              "bearing_error_rad_std": 0.001, "n_seeds": n - diverged, "peak_separation_error_m": peak,
              "final_separation_error_m": final, "previous_separation_error_m": final / growth,
              "peak_bearing_error_rad": peak, "final_bearing_error_rad": final,
              "previous_bearing_error_rad": final / growth} for f in FOL}
    rows = [{"ended": "diverged" if k < diverged else "horizon", "diverged": k < diverged,
             "time_s": 0.24 if k < diverged else None, "cause": "|omega| > 50.0 rad/s" if k < diverged else ""}
            for k in range(n)]
    return EvaluationResult(
        scenario=scenario, controller="computed_torque", variant="paper", seeds=list(range(n)), per_follower=pf,
        leader={}, collisions={"total": collisions, "per_seed": [collisions] + [0] * (n - 1),
                               "per_robot": {"F1": collisions}},
        min_clearance_m={"obstacles": clearance, "robots": 1.0}, diverged={"count": diverged, "per_seed": rows},
        completed_seeds=list(range(diverged, n)), saturation_time_s={}, control_effort={},
        per_seed=[{"sim_time_s": 0.24 if k < diverged else 40.0} for k in range(n)], sim_time_s=1.0,
        wall_time_s=1.0, horizon_s=40.0, params=dict(params or {}))


# -- point 10: verdicts ------------------------------------------------------------------------------

def test_noisy_runs_are_judged_on_boundedness_not_claim_1():
    # a 20 % wander of the noise floor fails Claim 1's 10 % growth rule, but is bounded
    noisy, ideal = _fake("paper_scenario1", growth=1.2), _fake("paper_scenario1_ideal", growth=1.2)
    assert set(rp.verdicts_for(noisy)) == {"boundedness"}
    assert rp.verdicts_for(noisy)["boundedness"].verdict == "bounded"
    assert rp.verdicts_for(ideal)["convergence"].verdict == "fails"
    assert "growing > 10 %" in rp.verdicts_for(ideal)["convergence"].detail
    assert rp.verdicts_for(_fake("paper_scenario1", growth=1.6))["boundedness"].verdict == "fails"
    assert rp.verdicts_for(_fake("paper_scenario1", diverged=1))["boundedness"].verdict == "fails"
    # hand-worked Claim 1 cases: 5 % of the peak and falling by a third -> converges; flat -> residual
    assert rp.verdicts_for(_fake("paper_scenario1_ideal", growth=0.66))["convergence"].verdict == "converges"
    assert rp.verdicts_for(_fake("paper_scenario1_ideal", growth=1.0))["convergence"].verdict == "residual"
    assert rp.verdicts_for(_fake("paper_scenario1_ideal", final=0.05, growth=0.5))["convergence"].verdict == "fails"


def test_avoidance_runs_get_claim_3():
    v = rp.verdicts_for(_fake("paper_scenario2", clearance=0.3))
    assert set(v) == {"avoidance"} and v["avoidance"].verdict == "holds"
    assert rp.verdicts_for(_fake("paper_scenario2", clearance=2.0))["avoidance"].verdict == "vacuous"
    assert rp.verdicts_for(_fake("paper_scenario2", collisions=3))["avoidance"].verdict == "fails"
    assert rp.verdicts_for(_fake("paper_scenario2", params={"avoidance": None}))["avoidance"].verdict == "control"


def test_json_verdicts_carry_their_criterion():
    results = {"I_noisy/nn_rise/stabilised": _fake("paper_scenario1", final=0.005),
               "I_noisy/nn/paper": _fake("paper_scenario1", final=0.01),
               "I_ideal/computed_torque/paper": _fake("paper_scenario1_ideal", growth=0.5),
               "II_both/nn_rise/stabilised": _fake("paper_scenario2", clearance=0.3)}
    V = rp.run_verdicts(results)
    assert set(V["I_noisy/nn_rise/stabilised"]) == {"boundedness", "below_nn_paper"}
    assert V["I_noisy/nn_rise/stabilised"]["below_nn_paper"].verdict == "holds"
    assert set(V["I_ideal/computed_torque/paper"]) == {"convergence"}
    for vs in V.values():
        for ck, v in vs.items():
            d = v.to_dict()
            assert d["verdict"] == v.verdict and "**" not in d["detail"]
            assert d["criterion"]["text"] == rp.CRITERIA[ck].plain_text and d["criterion"]["thresholds"]
    th = rp.CRITERIA["convergence"].thresholds
    assert th["max_final_to_peak"] == rp.CONVERGENCE_RATIO and th["final_window_s"] == 5.0
    assert rp.CRITERIA["boundedness"].thresholds["max_growth_factor"] == rp.BOUNDED_GROWTH_MAX
    assert rp.CRITERIA["avoidance"].thresholds["s_d_m"] == rp.AVOIDANCE_S_D
    text = rp.format_verdicts(V)
    for ck in ("convergence", "boundedness", "below_nn_paper", "avoidance"):
        assert text.count(rp.CRITERIA[ck].claim) == 1  # each criterion stated once
    assert "I_noisy/nn_rise/stabilised: bounded" in text and "convergence fails" not in text


# -- point 11: figures -------------------------------------------------------------------------------

WEDGE = {"L": (0.0, 0.0), "F1": (-1.0, 1.73), "F2": (-1.0, -1.73), "F3": (-2.0, 3.46), "F4": (-2.0, -3.46),
         "F5": (-2.0, 0.0)}


def _turning_history(turn_sign: float) -> SimpleNamespace:
    """The wedge driving along +x, then turning by 90 degrees (sign: +1 left, -1 right) as a rigid body."""
    t = np.linspace(0.0, 10.0, 101)
    th = np.where(t < 4, 0.0, np.where(t > 6, turn_sign * np.pi / 2, turn_sign * np.pi / 2 * (t - 4) / 2))
    names = tuple(WEDGE)
    pose = np.zeros((len(t), len(names), 3))
    ref = np.stack([5 * t, np.zeros_like(t)], axis=1)
    for k, n in enumerate(names):
        ox, oy = WEDGE[n]
        pose[:, k, 0] = ref[:, 0] + np.cos(th) * ox - np.sin(th) * oy
        pose[:, k, 1] = ref[:, 1] + np.sin(th) * ox + np.cos(th) * oy
        pose[:, k, 2] = th
    return SimpleNamespace(robots=names, followers=names[1:], pose=pose, pose_t=t)


def test_followers_inside_the_turn_come_from_the_geometry():
    direction, inside = rp.followers_inside_turn(_turning_history(-1.0), 4.0, 6.0)
    assert direction == "right" and inside == ["F4", "F2"]  # F4 innermost; F5 on the centre line is not inside
    direction, inside = rp.followers_inside_turn(_turning_history(+1.0), 4.0, 6.0)
    assert direction == "left" and inside == ["F3", "F1"]
    assert rp.inside_caption("right", ["F4", "F2"], 5.0) == "F4 (innermost) and F2 on the inside of the right turn, near t = 5 s"
    assert rp.followers_inside_turn(_turning_history(-1.0), 0.0, 3.0) == ("", [])  # no turn there


def test_trajectory_legend_explains_markers_and_moving_obstacles_off_the_data():
    fig = Figure(figsize=(8, 3))
    ax = fig.add_subplot()
    t = np.linspace(0, 10, 40)
    trajs = {n: np.c_[5 * t + x, np.full_like(t, y)] for n, (x, y) in WEDGE.items()}
    moving = np.stack([np.array([[20.0, 5.0], [30.0, -5.0]]) + [0, -k] for k in range(40)])
    plot_trajectories(ax, trajs, {n: None if n == "L" else "L" for n in WEDGE}, circles=moving, circle_radius=0.5)
    labels = [tx.get_text() for tx in ax.get_legend().get_texts()]
    assert labels[:6] == list(WEDGE) and {"start", "end", "moving obstacle path"} <= set(labels)
    assert len(ax.lines) == len(WEDGE)  # the legend uses proxies, not extra lines on the axes
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()
    assert ax.get_legend().get_window_extent(r).x0 >= ax.get_window_extent(r).x1 - 1  # right of the axes
    ax2 = Figure().add_subplot()
    plot_trajectories(ax2, trajs, circles=np.array([[20.0, 5.0]]), legend="best")
    labels2 = [tx.get_text() for tx in ax2.get_legend().get_texts()]
    assert "moving obstacle path" not in labels2 and "obstacle (final position)" in labels2
    with pytest.raises(ValueError, match="legend"):
        plot_trajectories(Figure().add_subplot(), trajs, legend="left")


def test_diverged_avoidance_panel_says_it_diverged():
    res = _fake("paper_scenario2", n=8, diverged=8, clearance=19.228)
    h = SimpleNamespace(diverged=True, divergence_time=0.24, divergence_cause="|omega| > 50.0 rad/s",
                        collision=np.zeros((3, 6), bool), t=np.array([0.0, 0.1, 0.24]), ended="diverged")
    title = rp.avoidance_title("II_both/nn_rise/paper", res, h)
    assert "seed 0 diverged at 0.24 s" in title and "over 8 seeds: diverged 8/8" in title and title.endswith("fails")
    assert "0 collisions" not in title and "19.228" not in title
    ok = _fake("paper_scenario2", n=8, clearance=0.3)
    h_ok = SimpleNamespace(diverged=False, divergence_time=None, divergence_cause="",
                           collision=np.zeros((3, 6), bool), t=np.array([0.0, 10.0, 20.0]), ended="horizon")
    t_ok = rp.avoidance_title("II_both/nn_rise/stabilised", ok, h_ok)
    assert "seed 0 ran 20 s; over 8 seeds: 0 collisions" in t_ok and t_ok.endswith("holds")


def test_running_mean_hand_worked():
    np.testing.assert_allclose(rp.running_mean(np.array([1.0, 2, 3, 4, 5]), 3), [1.5, 2, 3, 4, 4.5])
    np.testing.assert_array_equal(rp.running_mean(np.array([1.0, 5.0]), 1), [1.0, 5.0])


def test_noisy_error_panel_draws_raw_faint_and_mean_on_top_largest_first():
    t = np.linspace(0, 10, 501)
    rng = np.random.default_rng(0)
    names = ("L", "F1", "F2")
    sep = np.zeros((len(t), 3))
    sep[:, 1] = 0.05 * rng.standard_normal(len(t))          # F1: large noise
    sep[:, 2] = 0.01 * rng.standard_normal(len(t))          # F2: small noise
    h = SimpleNamespace(robots=names, followers=names[1:], t=t, separation_error=sep, bearing_error=sep.copy(),
                        diverged=False, divergence_time=None)
    fig = Figure()
    a1, a2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    rp.plot_errors(a1, a2, h, "noisy", smooth=True)
    labelled = [ln for ln in a1.lines if not ln.get_label().startswith("_")]
    assert [ln.get_label() for ln in labelled] == ["F1", "F2"]  # largest RMS drawn first ...
    assert labelled[0].get_zorder() < labelled[1].get_zorder()  # ... and below the quieter one
    faint = [ln for ln in a1.lines if ln.get_label().startswith("_")]
    assert len(faint) == 2 and all(ln.get_alpha() < 0.5 for ln in faint)
    assert np.std(labelled[0].get_ydata()) < 0.5 * np.std(sep[:, 1])  # the mean is smoother than the raw trace
    legend_texts = [tx.get_text() for tx in a1.get_legend().get_texts()]
    assert "0.5 s running mean" in legend_texts


def test_short_diverged_run_is_drawn_raw_even_with_noise():
    t = np.linspace(0, 0.4, 21)
    names = ("L", "F1")
    sep = np.c_[np.zeros_like(t), -t**2]
    h = SimpleNamespace(robots=names, followers=names[1:], t=t, separation_error=sep, bearing_error=sep.copy(),
                        diverged=True, divergence_time=0.4)
    fig = Figure()
    a1, a2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    rp.plot_errors(a1, a2, h, "diverged", smooth=True)
    curves = [ln for ln in a1.lines if ln.get_label() == "F1"]
    assert len(curves) == 1 and np.array_equal(curves[0].get_ydata(), sep[:, 1])  # raw, not averaged
    assert any("diverged at 0.40 s" in tx.get_text() for tx in a1.texts)


def test_report_table_cells_escape_pipes():
    import re

    res = _fake("paper_scenario1", n=4, diverged=2)  # cause "|omega| > 50.0 rad/s" holds pipes
    table = rp.error_table_md([("x", res)], "separation_error_m", list(FOL))
    head, _, row = table.splitlines()
    n_cols = len(re.findall(r"(?<!\\)\|", head))
    assert "\\|omega\\|" in row and len(re.findall(r"(?<!\\)\|", row)) == n_cols
