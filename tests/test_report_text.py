"""The report reads as a report: quoted variant docs, run-dependent sentences, the alpha-limit
explanation's analysis, and the figure logic that can be tested without pixels."""

from __future__ import annotations

import re
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from rise_formation_env import controllers  # noqa: E402
from rise_formation_env.report import reproduction_report as rr  # noqa: E402
from rise_formation_env.report import stability as analysis  # noqa: E402
from rise_formation_env.report.reproduction_figures import DIAGNOSTIC_LABELS, alpha_sweep_bars, share_ylim  # noqa: E402
from rise_formation_env.report.reproduction_plan import DEFAULT_SEEDS_I, DEFAULT_SEEDS_II, QUICK_MAX_CYCLES  # noqa: E402
from rise_formation_env.bench.stress import relative_luminance, text_color_on  # noqa: E402

# -- the quoted "Variants" sections ------------------------------------------------------------------

DOC = """A controller.

    Variants (intro
    on two lines):

    ``paper``
        As printed. Second
        sentence.

        A second paragraph.
    ``a`` / ``b``
        Two variants at once, see :func:`.laws.thing` and
        ``python -m tool --flag``
        (a command inside the description).

    Notes:
        Not quoted.
    """


def test_variant_entries_follow_the_indentation_not_the_backticks():
    intro, entries = rr.variant_entries(DOC)
    assert intro == "Variants (intro on two lines):"
    assert [names for names, _ in entries] == [["paper"], ["a", "b"]]
    assert entries[0][1] == ["As printed. Second sentence.", "A second paragraph."]
    # an indented line holding only a command stays in the description, and the Notes are not quoted
    assert "``python -m tool --flag`` (a command inside the description)." in entries[1][1][0]
    assert all("Not quoted" not in p for _, ps in entries for p in ps)


@pytest.mark.parametrize("ctrl", ["nn_rise", "nn", "computed_torque"])
def test_quoted_variant_docs_name_real_variants_end_sentences_and_wrap(ctrl):
    text = rr._variant_docs()[ctrl]
    heads = [p for p in text.split("\n\n") if p.startswith("**`")]
    named = {n for p in heads for n in re.findall(r"\*\*`([^`]+)`\*\*", p.split(" — ")[0])}
    assert named == set(controllers.available()[ctrl])  # every variant once, nothing else in bold
    for p in text.split("\n\n"):
        assert p.rstrip()[-1] in ".:)", p[-80:]  # no entry ends mid-sentence
    assert max(len(line) for line in text.splitlines()) <= rr.WRAP_WIDTH + 20
    assert ":func:" not in text and ":meth:" not in text and "``" not in text


# -- run-dependent sentences -------------------------------------------------------------------------

def test_budget_note_follows_the_run():
    quick = rr.budget_note({"quick": True, "max_cycles_override": QUICK_MAX_CYCLES, "seeds_i": "0", "seeds_ii": "0"})
    assert "smoke run" in quick and "10 minutes" not in quick and f"{QUICK_MAX_CYCLES} control samples" in quick
    cut = rr.budget_note({"quick": False, "max_cycles_override": 40, "seeds_i": "0", "seeds_ii": "0"})
    assert "40 control samples" in cut and "do not reproduce" in cut
    full = rr.budget_note({"quick": False, "max_cycles_override": None, "seeds_i": DEFAULT_SEEDS_I,
                           "seeds_ii": DEFAULT_SEEDS_II})
    assert "10 minutes" in full
    other = rr.budget_note({"quick": False, "max_cycles_override": None, "seeds_i": "0-31", "seeds_ii": "0"})
    assert "10 minutes" not in other and DEFAULT_SEEDS_I in other


def test_report_without_stress_names_the_commands_that_add_it():
    src = rr._template_environment().loader.get_source(rr._template_environment(), "reproduction.md.j2")[0]
    assert "Stress suite: not in this report" in src and "stress_hint.run" in src
    assert "--json stress.json" in rr.STRESS_HINT["run"] and "--stress stress.json" in rr.STRESS_HINT["add"]
    assert "chosen so the whole plan fits in 10 minutes" not in src


# -- the alpha limit: continuous vs sampled loop ------------------------------------------------------

def test_sampled_loop_tends_to_the_continuous_one_and_loses_stability_earlier():
    a_c = analysis.critical_alpha()
    a_1ms = analysis.critical_alpha(dt=1e-3)
    a_fine = analysis.critical_alpha(dt=1e-5)
    assert a_1ms < a_fine < a_c
    assert a_c - a_fine < 0.05 * (a_c - a_1ms)  # dt -> 0 recovers the continuous limit
    # the one-step map is exp(A dt) to first order in dt
    A, dt = analysis.heading_loop_matrix(8.0), 1e-6
    Ad = analysis.sampled_heading_loop_matrix(8.0, dt)
    order = [0, 1, 3, 2, 4]  # (e2, th, thr, w, z) -> (e2, th, w, thr, z)
    np.testing.assert_allclose(Ad, np.eye(5) + dt * A[np.ix_(order, order)], atol=1e-9)


def test_heading_mode_damping_falls_to_zero_at_the_limit():
    z5, z10 = analysis.heading_mode_damping(5.0), analysis.heading_mode_damping(10.0)
    assert 0 < z10 < z5 < 1
    assert abs(analysis.heading_mode_damping(analysis.critical_alpha())) < 1e-6


def test_expm_matches_a_hand_worked_rotation():
    th = 0.7
    E = analysis._expm(np.array([[0.0, -th], [th, 0.0]]))
    np.testing.assert_allclose(E, [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]], atol=1e-13)


# -- figure logic -------------------------------------------------------------------------------------

def test_share_ylim_gives_every_axis_of_a_row_the_union():
    fig = Figure()
    a, b = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    a.plot([0, 1], [0.0, 0.02])
    b.plot([0, 1], [-0.5, 0.1])
    lo, hi = share_ylim([a, b])
    assert a.get_ylim() == b.get_ylim() == (lo, hi)
    assert lo <= -0.5 and hi >= 0.1


def _sweep_result(alpha0, ended, t):
    return SimpleNamespace(params={"alpha0": alpha0}, diverged={"per_seed": [{"ended": ended}]},
                           per_seed=[{"sim_time_s": t}], horizon_s=5.0)


def test_alpha_sweep_bars_mark_the_runs_that_reached_the_horizon():
    bars = alpha_sweep_bars([_sweep_result(5.0, "horizon", 5.0), _sweep_result(15.0, "diverged", 0.79)])
    assert bars == [{"label": "5", "height": 5.0, "capped": True},
                    {"label": "15", "height": 0.79, "capped": False}]


def test_diagnostic_labels_are_mathtext_that_renders():
    from matplotlib.mathtext import MathTextParser

    parser = MathTextParser("path")
    for _, label in DIAGNOSTIC_LABELS:
        assert label.startswith("$") and label.endswith("$")
        parser.parse(label)  # raises on bad mathtext


@pytest.mark.parametrize("rgb, colour", [((0.0, 0.4, 0.1), "white"), ((0.1, 0.1, 0.1), "white"),
                                          ((1.0, 1.0, 0.75), "black"), ((0.6, 0.85, 0.4), "black"),
                                          ((0.0, 0.0, 0.0), "white"), ((1.0, 1.0, 1.0), "black")])
def test_heatmap_text_colour_by_luminance(rgb, colour):
    assert text_color_on(rgb) == colour


def test_relative_luminance_hand_worked():
    assert relative_luminance((1.0, 1.0, 1.0)) == pytest.approx(1.0)
    assert relative_luminance((0.0, 0.0, 0.0)) == 0.0
    # sRGB 0.5 -> ((0.5 + 0.055) / 1.055) ** 2.4 = 0.21404
    assert relative_luminance((0.5, 0.5, 0.5)) == pytest.approx(0.21404, abs=1e-5)


def test_dark_green_of_the_heatmap_gets_white_text():
    import matplotlib as mpl

    assert text_color_on(mpl.colormaps["RdYlGn"](1.0)) == "white"
    assert text_color_on(mpl.colormaps["RdYlGn"](0.5)) == "black"


def _sweep_run(alpha0, completed, sat):
    return SimpleNamespace(params={"alpha0": alpha0}, completed_seeds=[0] if completed else [],
                           saturation_time_s=sat)


def test_alpha_gap_text_names_the_sampled_limit_and_the_saturated_tiers():
    zero = {n: 0.0 for n in ("L", "F1", "F2", "F3", "F4", "F5")}
    sweep = [(10.0, _sweep_run(10.0, True, zero)),
             (12.0, _sweep_run(12.0, False, dict(zero, F5=0.2))),
             (15.0, _sweep_run(15.0, False, dict(zero, F3=0.1, F4=0.3, F5=0.4)))]
    text = rr._alpha_gap_text(sweep, [10.0], [12.0, 15.0])
    assert f"α = {analysis.critical_alpha(dt=0.001):.2f}" in text and f"{analysis.critical_alpha():.2f}" in text
    assert "α = 12: F5; α = 15: F3, F4 and F5." in text
    assert "The first tier (F1 and F2) never reached it" in text
    # a first-tier robot at the bound: no claim that the first tier held
    sweep[1] = (12.0, _sweep_run(12.0, False, dict(zero, F1=0.2)))
    assert "never reached it" not in rr._alpha_gap_text(sweep, [10.0], [12.0, 15.0])
    # a sweep that fails only above the continuous limit needs no explanation
    assert rr._alpha_gap_text(sweep, [10.0, 16.0], [17.0]) is None


def test_kept_histories_thin_long_runs_only():
    from rise_formation_env.report.reproduction_plan import HISTORY_STRIDE, history_stride

    assert history_stride(40_000) == HISTORY_STRIDE  # 40 s at 1 ms: 2,000 points
    assert history_stride(270) == 1  # diverged at 0.27 s: every sample
    assert history_stride(5_000) == 5
