"""Tests of rise_formation_env.bench.tune: the search space, the objective, 3-trial studies on the local
engine and on a local Ray instance (same trials), outputs, and the messages naming missing extras."""

from __future__ import annotations

import csv
import json
import sys

import pytest

from rise_formation_env.sim.config import ConfigError

optuna = pytest.importorskip("optuna", reason="the 'tune' extra is not installed (pip install \"rise-formation-env[tune]\")")

from rise_formation_env.bench import tune as tn  # noqa: E402

try:
    import ray
except ImportError:
    ray = None


@pytest.fixture(scope="module")
def ray_local():
    if ray is None:
        pytest.skip("the 'ray' extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


def test_parse_space_checks_names_against_the_gain_tables():
    sp = tn.parse_space("k_s=10:200:log,beta2=1:60,N_h=2:8:int", "nn_rise")
    assert sp["k_s"] == tn.ParamRange("k_s", 10.0, 200.0, log=True)
    assert sp["beta2"].log is False and sp["N_h"].integer
    with pytest.raises(ConfigError, match=r"'beta2' is not a numeric gain of 'nn'.*allowed: \[.*'k_s'"):
        tn.parse_space("beta2=1:60", "nn")  # beta2 is a RISE gain
    with pytest.raises(ConfigError, match="low < high"):
        tn.parse_space("k_s=200:10", "nn_rise")
    with pytest.raises(ConfigError, match="log range needs low > 0"):
        tn.parse_space("sigma_mod=0:1:log", "nn_rise")
    with pytest.raises(ConfigError, match="low:high"):
        tn.parse_space("k_s=10", "nn_rise")
    assert "avoidance" not in tn.tunable_params("nn_rise") and "K_ct" in tn.tunable_params("computed_torque")


def _line(sep, brg, diverged=(), coll=(0, 0)):
    seeds = [0, 1]
    return {"status": "ok", "seeds": seeds,
            "per_follower": {f"F{i + 1}": {"separation_error_m": s, "bearing_error_rad": b}
                             for i, (s, b) in enumerate(zip(sep, brg))},
            "diverged": {"count": len(diverged), "per_seed": [{"seed": s, "diverged": s in diverged} for s in seeds]},
            "collisions": {"per_seed": list(coll)}}


def test_objective_is_mean_separation_plus_mean_bearing_with_hard_failures():
    v, status = tn.objective(_line([0.01, 0.03], [0.002, 0.004]))
    assert status == "ok" and v == pytest.approx(0.02 + 0.003, abs=1e-15)
    v, status = tn.objective(_line([0.01, 0.03], [0.002, 0.004], diverged=(1,)))
    assert v == tn.FAILURE_PENALTY + 1 and status == "failed: diverged 1/2"
    v, status = tn.objective(_line([0.01, 0.03], [0.002, 0.004], diverged=(1,), coll=(2, 1)))
    assert v == tn.FAILURE_PENALTY + 2 and "collisions in 2/2 seeds" in status
    v, status = tn.objective({"status": "error", "cell": {"seeds": [0, 1, 2]},
                              "error": {"type": "ValueError", "message": "bad"}})
    assert v == tn.FAILURE_PENALTY + 3 and status.startswith("failed: ValueError")


STUDY = dict(controller="nn_rise", variant="stabilised", scenario="paper_scenario1_ideal",
             space="k_s=10:200:log,beta2=1:60:log", trials=3, seeds="0-1", overrides={"max_cycles": 200},
             batch=2, sampler_seed=3)


def test_three_trials_write_best_json_csv_and_png(tmp_path):
    res = tn.tune(**STUDY, engine="local", workers=2, out_dir=tmp_path, command="pytest")
    assert [r["number"] for r in res.trials] == [0, 1, 2]
    ok = [r for r in res.trials if r["status"] == "ok"]
    assert ok, "3 trials of 0.2 s on the ideal scenario should not all fail"
    best = min(ok, key=lambda r: r["value"])
    assert res.best_trial == best["number"] and res.best_params == best["params"]
    for r in res.trials:
        assert 10 <= r["params"]["k_s"] <= 200 and 1 <= r["params"]["beta2"] <= 60
    data = json.loads((tmp_path / "best.json").read_text())
    assert data["best_params"] == res.best_params and data["trials"] == 3 and data["command"] == "pytest"
    rows = list(csv.DictReader((tmp_path / "trials.csv").open()))
    assert [int(r["trial"]) for r in rows] == [0, 1, 2]
    assert float(rows[best["number"]]["value"]) == best["value"]
    assert (tmp_path / "tune.png").stat().st_size > 5_000
    # the value of the best trial is its evaluate's Table II errors (re-run directly)
    from rise_formation_env import evaluate

    direct = evaluate("nn_rise", "paper_scenario1_ideal", [0, 1], "stabilised", params=res.best_params,
                      max_cycles=200, keep_histories=False)
    assert tn.objective({"status": "ok", **direct.to_dict()})[0] == res.best_value


def test_three_trials_on_ray_are_the_local_trials(ray_local):
    a = tn.tune(**STUDY, engine="local", workers=2)
    b = tn.tune(**STUDY, engine="ray")
    strip = [[(r["number"], r["params"], r["value"], r["status"]) for r in x.trials] for x in (a, b)]
    assert strip[0] == strip[1]


def test_missing_optuna_names_the_tune_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "optuna", None)
    with pytest.raises(ImportError, match=r"rise-formation-env\[tune\]"):
        tn.tune(**STUDY)
    from rise_formation_env.cli import main

    assert main(["tune", "--controller", "nn", "--variant", "paper", "--scenario", "paper_scenario1",
                 "--params", "k_s=10:100", "--trials", "3", "--quiet"]) == 2
    assert "'tune'" in capsys.readouterr().err


def test_tune_engine_ray_without_ray_names_the_ray_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ImportError, match=r"rise-formation-env\[ray\]"):
        tn.tune(**STUDY, engine="ray")


def test_cli_tune_reports_missing_arguments(capsys):
    from rise_formation_env.cli import main

    assert main(["tune", "--controller", "nn", "--quiet"]) == 2
    assert "missing --variant, --scenario, --params, --trials" in capsys.readouterr().err


def test_kinematic_gains_tune_in_velocity_mode_and_record_the_budget(tmp_path):
    """Law (10)'s gains k1, k2, k3 tune on a velocity-mode scenario (2 trials of 20 control samples);
    best.json states the budget (trials x seeds x samples x agents) and the wall time."""
    res = tn.tune("nn_rise", "stabilised_high_gain", "rl_followers", "k1=1:10:log,k2=1:10:log,k3=1:30:log", 2,
                  seeds="0-1", overrides={"max_cycles": 20}, batch=2, workers=1, out_dir=tmp_path, command="pytest")
    assert len(res.trials) == 2 and res.best_params and set(res.best_params) == {"k1", "k2", "k3"}
    assert res.budget == {"trials": 2, "seeds": 2, "episode_samples": 20, "agents": 5, "agent_steps": 2 * 2 * 20 * 5,
                          "cpus": __import__("os").cpu_count()}
    data = json.loads((tmp_path / "best.json").read_text())
    assert data["budget"] == res.budget and data["wall_time_s"] > 0
    # the gains act: the two trials' errors differ (law (10) with other gains is another command)
    a, b = res.trials
    assert a["params"] != b["params"] and a["separation_m"] != b["separation_m"]


def test_torque_gains_are_refused_in_velocity_mode():
    with pytest.raises(ConfigError, match=r"\['k_s'\] are torque-law gains of 'nn_rise', unused in velocity mode"):
        tn.tune("nn_rise", "stabilised", "rl_followers", "k_s=10:100,k3=1:20", 2, overrides={"max_cycles": 5})


def _eval_line(cells, n=5):
    pf = {f: {"separation_error_m": s, "separation_error_m_std": 0.0, "bearing_error_rad": b,
              "bearing_error_rad_std": 0.0} for f, (s, b) in cells.items()}
    return {"status": "ok", "per_follower": pf, "completed_seeds": list(range(n))}


def test_claim2_section_states_the_verdict_per_follower_and_names_the_variant():
    nn = _eval_line({"F1": (0.02, 0.01), "F2": (0.02, 0.01)})
    good = _eval_line({"F1": (0.01, 0.005), "F2": (0.015, 0.009)})
    bad = _eval_line({"F1": (0.01, 0.005), "F2": (0.03, 0.009)})   # F2 separation 1.5x NN's
    lines = tn.claim2_section([("[good]", good, nn), ("[bad]", bad, nn), ("[paper]", None, None)])
    text = "\n".join(lines)
    assert "| [good] | 4/4 | **holds** | — | F1, F2 |" in lines
    assert "| [bad] | 3/4 | **fails** | F2 separation | F1 |" in lines
    assert "| [paper] | — | undefined | no tuned gains or a failed run | — |" in lines
    # the per-follower rows: both errors, the ratio and the cell's verdict
    assert ("| F2 | 0.03000 ± 0.00000 | 0.02000 ± 0.00000 | 1.500 | not below | 0.00900 ± 0.00000 | "
            "0.01000 ± 0.00000 | 0.900 | **below** (significant) |") in lines
    assert lines[-1] == "The claim holds on every follower, separation and bearing, for: [good]."
    only_bad = tn.claim2_section([("[bad]", bad, nn)])
    assert only_bad[-1].startswith("The claim holds on every follower for none of the tuned variants; the closest "
                                   "is [bad] (3/4 cells)")
    assert "F2 separation" in text
