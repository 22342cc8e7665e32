"""Tests for the ``rise-formation`` command (rise_formation_env.cli)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")

import pytest  # noqa: E402

from rise_formation_env.cli import main  # noqa: E402
from rise_formation_env.bench.evaluation import EvaluationResult  # noqa: E402

controllers = pytest.importorskip("rise_formation_env.controllers")
needs_controllers = pytest.mark.skipif(not hasattr(controllers, "make"), reason="controllers.make not there yet")


@needs_controllers
def test_evaluate_prints_table_and_writes_json_and_plot(tmp_path, capsys):
    js, png = tmp_path / "r.json", tmp_path / "r.png"
    rc = main(["evaluate", "--scenario", "paper_scenario1_ideal", "--controller", "computed_torque",
               "--seeds", "0-1", "--max-cycles", "120", "--json", str(js), "--plot", str(png), "--paper",
               "--quiet", "--sequential"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "computed_torque [paper] on paper_scenario1_ideal, seeds 0-1" in out
    assert "separation (m)" in out and "bearing (rad)" in out and "F5" in out
    data = json.loads(js.read_text())
    assert data["controller"] == "computed_torque" and data["seeds"] == [0, 1]
    assert set(data["per_follower"]) == {"F1", "F2", "F3", "F4", "F5"}
    assert EvaluationResult.from_json(js).to_dict() == data
    assert png.stat().st_size > 10_000


@needs_controllers
def test_evaluate_paper_reference_rows(capsys):
    rc = main(["evaluate", "--scenario", "paper_scenario1", "--controller", "nn", "--max-cycles", "50",
               "--paper", "--quiet", "--sequential"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "paper, Table II" in out and "0.0094" in out  # NN's F1 separation error in Table II
    # a noisy run is judged like the report judges it (bounded), never on Claim 1
    assert "Claim 1 under measurement noise" in out and "nn [paper] on paper_scenario1: " in out
    assert "Claim 1, asymptotic convergence" not in out


def test_bad_arguments_exit_2(capsys):
    assert main(["evaluate", "--scenario", "no_such_scenario", "--quiet"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["evaluate", "--seeds", "3-1", "--quiet"]) == 2
    with pytest.raises(SystemExit):
        main(["frobnicate"])


@needs_controllers
def test_unknown_variant_exit_2(capsys):
    assert main(["evaluate", "--controller", "nn_rise", "--variant", "nope", "--max-cycles", "5", "--quiet"]) == 2
    assert "variant" in capsys.readouterr().err


@needs_controllers
def test_console_script_list():
    exe = [sys.executable, "-m", "rise_formation_env.cli", "list"]
    r = subprocess.run(exe, capture_output=True, text=True, timeout=60,
                       cwd=os.path.dirname(os.path.dirname(__file__)))
    assert r.returncode == 0, r.stderr
    assert "paper_scenario1" in r.stdout and "nn_rise" in r.stdout


@needs_controllers
def test_reproduce_smoke(tmp_path, capsys):
    """The whole pipeline on 30-sample episodes: tables, JSON, figures, report."""
    out, rep = tmp_path / "new" / "out", tmp_path / "docs" / "reproduction.md"
    rc = main(["reproduce", "--out", str(out), "--report", str(rep), "--max-cycles", "30", "--seeds-i", "0",
               "--seeds-ii", "0", "--workers", "1", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "paper, Table II" in text and "verdicts" in text
    blob = json.loads((out / "reproduce.json").read_text())
    assert blob["paper_table_ii"]["nn_rise"]["separation_error_m"]["F1"] == 0.0048
    assert "I_noisy/nn_rise/paper" in blob["runs"] and "II_both/nn_rise/paper" in blob["runs"]
    report = rep.read_text()
    assert "Smoke run" in report and "Claim 1" in report and "Claim 2" in report and "Claim 3" in report
    # provenance and rounded times in messages
    import rise_formation_env as rfe
    from rise_formation_env._provenance import physics_fingerprint

    assert {k: blob["meta"][k] for k in ("version", "commit")} == rfe.provenance() and blob["meta"]["complete"]
    assert blob["meta"]["physics_fingerprint"] == physics_fingerprint()
    assert f"physics-fingerprint: {physics_fingerprint()}" in report and rfe.provenance()["commit"] in report
    assert not re.search(r"\d\.\d{5,} s\b", text), "unrounded time in a message"
    # one source for the verdicts: each JSON verdict carries its criterion, and stdout and the report agree
    from rise_formation_env.report.reproduce import CRITERIA

    assert set(blob["criteria"]) == set(CRITERIA)
    for key, vs in blob["verdicts"].items():
        assert key.startswith(("I_", "II_"))
        if key.startswith("I_noisy/"):
            assert "convergence" not in vs and "boundedness" in vs  # Claim 1 is for noise-free runs only
        for ck, v in vs.items():
            assert v["criterion"]["text"] == CRITERIA[ck].plain_text and v["criterion"]["thresholds"]
            assert f"{key}: {v['verdict']}" in text
    ideal = blob["verdicts"]["I_ideal/computed_torque/paper"]["convergence"]
    assert f"`computed_torque` [paper]: **{ideal['verdict']}**" in report
    for name in ("fig5_trajectories.png", "fig6_errors.png", "fig7_avoidance.png"):
        assert (out / name).exists() and (rep.parent / "figures" / name).exists()
        assert f"figures/{name}" in report


@needs_controllers
def test_reproduce_keeps_the_runs_when_a_later_step_fails(tmp_path, monkeypatch, capsys):
    """A failure after the runs (figures, report, videos) never loses them: reproduce.json holds the
    runs, marked incomplete, before any later step starts."""
    import rise_formation_env.report.reproduce as rp

    def broken(results, out_dir):
        raise RuntimeError("figures broke")

    monkeypatch.setattr(rp, "write_figures", broken)
    with pytest.raises(RuntimeError, match="figures broke"):
        rp.reproduce(out_dir=str(tmp_path / "o"), seeds_i="0", seeds_ii="0", workers=1, max_cycles=20)
    blob = json.loads((tmp_path / "o" / "reproduce.json").read_text())
    assert blob["meta"]["complete"] is False and "I_noisy/nn_rise/paper" in blob["runs"]
    assert EvaluationResult.from_dict({k: v for k, v in blob["runs"]["I_noisy/nn_rise/paper"].items()
                                       if k not in ("group", "label", "command")}).seeds == [0]


# -- --version, help with defaults and examples, "did you mean" -------------------------------------

def test_version(capsys):
    from importlib.metadata import version

    import rise_formation_env

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == f"rise-formation {version('rise-formation-env')}"
    assert out.split()[1].startswith(rise_formation_env.__version__.split("+")[0])


def _subparsers():
    import argparse

    from rise_formation_env.cli import build_parser

    p = build_parser()
    act = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return p, act.choices


@pytest.mark.parametrize("command", ["evaluate", "reproduce", "list"])
def test_help_shows_defaults_and_runnable_examples(command, capsys):
    import shlex

    from rise_formation_env import available_scenarios

    parser, subs = _subparsers()
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = capsys.readouterr().out
    assert "examples:" in text
    sub = subs[command]
    for a in sub._actions:  # every option with a real default states it
        if a.option_strings and a.default not in (None, False, "==SUPPRESS=="):
            assert f"(default: {a.default})" in " ".join(text.split()), (command, a.dest)
    examples = sub.epilog.split("examples:", 1)[1].replace("\\\n", " ").strip().splitlines()
    cli_examples = [ln.split("#")[0].strip() for ln in examples if ln.strip().startswith("rise-formation")]
    assert len(examples) >= 2 and cli_examples
    for ln in cli_examples:  # each example parses, and names only real scenarios / controllers / variants
        args = parser.parse_args(shlex.split(ln)[1:])
        assert args.command == command
        if command == "evaluate":
            assert args.scenario in available_scenarios()
            assert args.variant in controllers.available()[args.controller]


def test_top_level_help_lists_examples(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert "--version" in text and "examples:" in text and "rise-formation reproduce" in text


@pytest.mark.parametrize("argv, expect", [
    (["--scenario", "paper_scenaro1"], "did you mean 'paper_scenario1'"),
    (["--controller", "nn_rse"], "controller: unknown controller 'nn_rse' (did you mean 'nn_rise'?)"),
    (["--controller", "nn_rise", "--variant", "stabilized"], "did you mean 'stabilised'"),
    (["--controller", "computed_torq"], "did you mean 'computed_torque'"),
])
def test_unknown_names_suggest_the_closest(argv, expect, capsys):
    assert main(["evaluate", *argv, "--max-cycles", "5", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert expect in err and "name:" not in err


def test_library_errors_suggest_the_closest_too():
    import rise_formation_env as rfe
    from rise_formation_env.sim.config import ConfigError, did_you_mean

    with pytest.raises(ConfigError, match=r"did you mean 'paper_scenario2'"):
        rfe.load_scenario("paper_scenario_2")
    with pytest.raises(ConfigError, match=r"unknown key formation\.seperation \(did you mean 'separation'\?\)"):
        rfe.load_scenario("paper_scenario1", **{"formation.seperation": 1.0})
    env = rfe.parallel_env("paper_scenario1", max_cycles=5)
    with pytest.raises(ValueError, match=r"did you mean 'nn_rise'"):
        controllers.make("NN_RISE", env)
    with pytest.raises(ValueError, match=r"variant: unknown variant 'sigmamod' of controller 'nn'.*'sigma_mod'"):
        controllers.make("nn", env, variant="sigmamod")
    assert did_you_mean("zzzz", ["paper", "stabilised"]) == ""  # no suggestion when nothing is close


def test_no_help_line_states_its_default_twice():
    """``--fps FPS ... (default 30) (default: 30.0)`` never again: every option of every command
    names its default at most once."""
    parser, subs = _subparsers()
    for name, sub in [("rise-formation", parser), *subs.items()]:
        fmt = sub._get_formatter()
        for a in sub._actions:
            if not a.option_strings or not a.help:
                continue
            text = fmt._expand_help(a)
            assert len(re.findall(r"default", text, re.I)) <= 1, (name, a.option_strings, text)


@needs_controllers
def test_a_diverged_printed_law_run_prints_the_working_command(capsys):
    """The first evaluate a user runs (no variant: the paper scenario's printed laws) says it diverged
    by design and prints the command of the recommended variant, which runs."""
    import shlex

    assert main(["evaluate", "--seeds", "0", "--max-cycles", "600", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "nn_rise [paper] on paper_scenario1" in out and "diverged: 1/1 seeds" in out
    note = out.split("note: ", 1)[1]
    assert "diverge in this plant by design" in note and "no --variant named" in note
    cmd = next(ln.strip() for ln in note.splitlines() if ln.strip().startswith("rise-formation "))
    assert cmd == "rise-formation evaluate --seeds 0 --max-cycles 600 --quiet --variant stabilised_high_gain"
    assert main(shlex.split(cmd)[1:]) == 0
    out = capsys.readouterr().out
    assert "nn_rise [stabilised_high_gain]" in out and "diverged: 0/1 seeds" in out and "note:" not in out


@needs_controllers
def test_no_variant_named_runs_the_scenarios_choice():
    import rise_formation_env as rfe

    assert controllers.make("nn_rise", rfe.parallel_env("paper_scenario1", max_cycles=5)).variant == "paper"
    rl = rfe.parallel_env("rl_followers", max_cycles=5)
    assert rl.config.controller.variant == "stabilised_high_gain"
    assert controllers.make("nn_rise", rl).variant == "stabilised_high_gain"
    assert controllers.make("computed_torque", rl).variant == "paper"   # the scenario names another controller
    assert controllers.make("nn_rise", rl, variant="paper").variant == "paper"
    res = rfe.evaluate("nn_rise", "rl_followers", [0], max_cycles=5)
    assert res.variant == "stabilised_high_gain"
    # every controller with a choice of variants recommends one (the MPC has a single variant)
    assert set(controllers.RECOMMENDED_VARIANTS) == {n for n, v in controllers.available().items() if len(v) > 1}
    assert all(v in controllers.available()[c] for c, v in controllers.RECOMMENDED_VARIANTS.items())


def test_the_video_line_gives_clip_length_and_wall_time_apart():
    from types import SimpleNamespace

    from rise_formation_env.cli import _video_line

    out = SimpleNamespace(path="run.gif", n_frames=150, fps=30.0, width=800, height=450, wall_time_s=8.54)
    line = _video_line(out, 0, speed=2.0)
    assert line.startswith("wrote run.gif: a 5.0 s clip (150 frames at 30 fps")
    assert "10.0 simulated s of seed 0" in line and line.endswith("rendered in 8.5 s of wall time")
