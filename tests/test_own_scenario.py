"""A scenario file of one's own (a YAML in a temporary folder whose ``name:`` is no shipped
scenario) works everywhere a shipped scenario's name does: ``evaluate`` with and without
``--json``/``--record``/``--video``/``--plot``, ``evaluate --policy``, the result's verdicts
and config after a JSON round trip in another folder, sweeps and tuning (whose tasks may run in
another folder), and every env face. A failure after the run never loses the written results."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.cli import main
from rise_formation_env.bench.evaluation import EvaluationResult

NAME = "my_own_case_7f3"   # no shipped scenario has this name
CYCLES = 40


def _write(folder, base: str, name: str = NAME, fname: str = "my_case.yaml"):
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / fname
    path.write_text(f"base: {base}\nname: {name}\nsim:\n  max_cycles: {CYCLES}\n", encoding="utf-8")
    assert name not in rfe.available_scenarios()
    return path


@pytest.fixture
def own_obstacles(tmp_path, monkeypatch):
    """``cases/my_case.yaml`` (Scenario II's obstacles: the verdict step looks at them), cwd = tmp_path."""
    monkeypatch.chdir(tmp_path)
    _write(tmp_path / "cases", "paper_scenario2")
    return os.path.join("cases", "my_case.yaml")   # relative, as a user types it


@pytest.mark.parametrize("extra", [[], ["--json", "out/r.json"], ["--json", "out/r.json", "--record"],
                                   ["--plot", "out/r.png"]])
def test_evaluate_cli_on_an_own_file(own_obstacles, extra, capsys):
    rc = main(["evaluate", "--scenario", own_obstacles, "--controller", "computed_torque", "--seeds", "0",
               "--quiet", *extra])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert f"on {NAME}" in out.out and "Claim 3" in out.out   # table and the obstacle verdict
    if "--json" in extra:
        d = json.loads(open("out/r.json", encoding="utf-8").read())
        assert d["scenario"] == NAME and ("recording" in d) == ("--record" in extra)
        res = EvaluationResult.from_dict(d)
        assert res.config() == rfe.load_scenario(own_obstacles)
    if "--plot" in extra:
        assert os.path.getsize("out/r.png") > 0


def test_evaluate_video_of_an_own_file(own_obstacles, capsys):
    pytest.importorskip("PIL", reason="the 'video' extra (pillow) is not installed")
    rc = main(["evaluate", "--scenario", own_obstacles, "--controller", "computed_torque", "--seeds", "0",
               "--quiet", "--video", "out/run.gif", "--fps", "10", "--speed", "0.02"])
    out = capsys.readouterr().out
    assert rc == 0 and os.path.getsize("out/run.gif") > 0
    line = [x for x in out.splitlines() if x.startswith("wrote out/run.gif")][0]
    assert " s clip (" in line and "s of wall time" in line


def test_a_result_of_an_own_file_is_self_contained(own_obstacles, tmp_path, monkeypatch):
    """Verdicts and figures of a JSON result need no scenario file: moved away, another folder."""
    from rise_formation_env.report.reproduce import verdicts_for

    res = rfe.evaluate("computed_torque", own_obstacles, [0], max_cycles=20)
    text = res.to_json()
    os.remove(own_obstacles)
    monkeypatch.chdir(tmp_path / "cases")
    back = EvaluationResult.from_json(text)
    assert back == res and back.scenario == NAME
    assert back.config().sim.max_cycles == 20 and len(back.config().obstacles.circles) > 0
    assert set(verdicts_for(back)) == {"avoidance"}


def test_results_are_written_before_a_failing_verdict_step(own_obstacles, monkeypatch, capsys):
    import rise_formation_env.report.reproduce as rp

    def broken(res):
        raise RuntimeError("verdicts broke")

    monkeypatch.setattr(rp, "verdicts_for", broken)
    rc = main(["evaluate", "--scenario", own_obstacles, "--controller", "computed_torque", "--seeds", "0",
               "--quiet", "--json", "r.json"])
    err = capsys.readouterr().err
    assert rc == 1 and "verdict step failed" in err and "r.json" in err
    assert EvaluationResult.from_json("r.json").scenario == NAME


def test_every_face_takes_an_own_file(tmp_path):
    path = str(_write(tmp_path, "rl_followers"))
    cfg = rfe.load_scenario(path)
    pe = rfe.parallel_env(path)
    obs, _ = pe.reset(seed=0)
    assert pe.config == cfg and set(obs) == set(pe.possible_agents)
    aec = rfe.env(path)
    aec.reset(seed=0)
    assert aec.unwrapped.config == cfg and aec.agent_selection == pe.possible_agents[0]
    from rise_formation_env.envs import vector

    venv = vector.make(path, num_envs=2)
    o, _ = venv.reset(seed=0)
    assert venv.config == cfg and np.isfinite(o).all()
    single = vector.make_single_agent_env(path)
    o1, _ = single.reset(seed=0)
    assert single.config.name == NAME and np.isfinite(o1).all()


def test_torchrl_face_takes_an_own_file(tmp_path):
    pytest.importorskip("torchrl", reason="the 'torchrl' extra is not installed")
    from rise_formation_env.envs import torchrl_env

    path = str(_write(tmp_path, "rl_followers"))
    env = torchrl_env.make(path, num_envs=2)
    td = env.reset()
    assert env.venv.config.name == NAME and td.batch_size[0] == 2


def test_benchmarl_task_takes_an_own_file(tmp_path):
    pytest.importorskip("benchmarl", reason="the 'benchmarl' extra is not installed")
    from rise_formation_env.envs.benchmarl_task import FormationTaskConfig

    path = str(_write(tmp_path, "rl_followers"))
    assert FormationTaskConfig(scenario=path, max_steps=10).scenario_config().name == NAME


def test_evaluate_policy_on_an_own_file(tmp_path, monkeypatch, capsys):
    pytest.importorskip("torch", reason="the behaviour-cloning model needs torch")
    model = os.path.join(os.path.dirname(__file__), "..", "baselines", "models", "bc")
    _write(tmp_path, "rl_followers")
    monkeypatch.chdir(tmp_path)
    rc = main(["evaluate", "--policy", os.path.abspath(model), "--scenario", "my_case.yaml", "--seeds", "0",
               "--quiet", "--json", "p.json"])
    assert rc == 0, capsys.readouterr().err
    assert json.loads(open("p.json", encoding="utf-8").read())["scenario"] == NAME


def test_sweep_cells_carry_an_absolute_path(tmp_path, monkeypatch, capsys):
    """A sweep file naming ``my_case.yaml`` beside it, run from another folder on worker processes."""
    from rise_formation_env.bench.sweep import Cell, load_sweep, read_results

    _write(tmp_path / "spec", "paper_scenario1_ideal")
    spec = tmp_path / "spec" / "s.yaml"
    spec.write_text(json.dumps({"name": "own", "seeds": "0", "scenarios": ["my_case.yaml"],
                                "controllers": ["computed_torque"], "overrides": {"max_cycles": 20}}))
    (tmp_path / "run").mkdir()
    monkeypatch.chdir(tmp_path / "run")
    cells = load_sweep(str(spec)).expand()
    assert [c.scenario for c in cells] == [str(tmp_path / "spec" / "my_case.yaml")]
    monkeypatch.chdir(tmp_path / "spec")
    assert Cell("my_case.yaml", "nn").scenario == str(tmp_path / "spec" / "my_case.yaml")
    assert Cell("paper_scenario1", "nn").scenario == "paper_scenario1"
    import pickle

    moved = pickle.loads(pickle.dumps(cells[0]))   # what a worker gets: the config rides along
    os.rename(tmp_path / "spec" / "my_case.yaml", tmp_path / "spec" / "away.yaml")
    from rise_formation_env.bench.sweep import evaluate_cell

    assert moved == cells[0] and evaluate_cell(moved)["scenario"] == NAME
    os.rename(tmp_path / "spec" / "away.yaml", tmp_path / "spec" / "my_case.yaml")
    monkeypatch.chdir(tmp_path / "run")
    assert main(["sweep", str(spec), "--out", "o", "--workers", "1", "--quiet"]) == 0
    lines = read_results(os.path.join("o", "results.jsonl"))[0]
    assert [d["status"] for d in lines] == ["ok"] and lines[0]["scenario"] == NAME


def test_tune_on_an_own_file(tmp_path, monkeypatch):
    pytest.importorskip("optuna", reason="the 'tune' extra is not installed")
    from rise_formation_env.bench import tune

    _write(tmp_path, "paper_scenario1_ideal")
    monkeypatch.chdir(tmp_path)
    res = tune.tune("computed_torque", "paper", "my_case.yaml", "K_ct=5:40", 2, seeds="0",
                    overrides={"max_cycles": 20}, workers=1, out_dir=str(tmp_path / "t"))
    assert len(res.trials) == 2


def test_stress_layouts_on_an_own_base(own_obstacles, capsys):
    """``rise-formation stress --base my_case.yaml``: the layouts are built on one's own file, in worker
    processes too (the path travels absolute)."""
    rc = main(["stress", "--controller", "nn_rise", "--variant", "paper", "--families", "single", "--speeds", "5",
               "--layouts", "1", "--seeds", "0", "--workers", "2", "--quiet", "--json", "s.json",
               "--base", own_obstacles])
    out = capsys.readouterr()
    assert rc == 0, out.err
    d = json.loads(open("s.json", encoding="utf-8").read())
    assert d["base"] == os.path.abspath(own_obstacles) and f"layouts on {d['base']}" in out.out
    assert [c["layouts"] for c in d["cells"]] == [1]
    assert main(["stress", "--controller", "nn_rise", "--families", "single", "--quiet",
                 "--base", "cases/nope.yaml"]) == 2
    assert "no such file" in capsys.readouterr().err
