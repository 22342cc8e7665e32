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
from rise_formation_env.evaluation import EvaluationResult  # noqa: E402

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
    # provenance (issue 8.4) and rounded times in messages (8.9)
    import rise_formation_env as rfe
    from rise_formation_env._provenance import physics_fingerprint

    assert {k: blob["meta"][k] for k in ("version", "commit")} == rfe.provenance()
    assert blob["meta"]["physics_fingerprint"] == physics_fingerprint()
    assert f"physics-fingerprint: {physics_fingerprint()}" in report and rfe.provenance()["commit"] in report
    assert not re.search(r"\d\.\d{5,} s\b", text), "unrounded time in a message"
    for name in ("fig5_trajectories.png", "fig6_errors.png", "fig7_avoidance.png"):
        assert (out / name).exists() and (rep.parent / "figures" / name).exists()
        assert f"figures/{name}" in report
