"""Tests of rise_formation_env.bench.sweep: the spec, the engines (local, Ray), resume, errors, dead workers.

The Ray tests run on one local Ray instance (``ray.init(num_cpus=2)``, module
fixture) and are skipped when the ``ray`` extra is not installed.
"""

from __future__ import annotations

import json
import os
import sys
import time

import pytest

from rise_formation_env.bench import sweep
from rise_formation_env.sim.config import ConfigError
from rise_formation_env.bench.evaluation import evaluate
from rise_formation_env.bench.sweep import Cell, load_sweep, read_results, run_cells, strip_timing

try:
    import ray
except ImportError:  # the extra is optional
    ray = None

needs_ray = pytest.mark.skipif(ray is None, reason="the 'ray' extra is not installed "
                                                   "(pip install \"rise-formation-env[ray]\")")
ENGINES = ["local", pytest.param("ray", marks=needs_ray)]


@pytest.fixture(scope="module")
def ray_local():
    """One local Ray instance with 2 CPUs for the module; this module's test
    functions are shipped to the workers by value (they are not importable there)."""
    if ray is None:
        pytest.skip("the 'ray' extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray
    ray.shutdown()


@pytest.fixture
def engine(request):
    if request.param == "ray":
        request.getfixturevalue("ray_local")
    return request.param


# ---------------------------------------------------------------------------
# cell functions of the tests (module level: the engines pickle them)
# ---------------------------------------------------------------------------


def fake_cell(cell: Cell) -> dict:
    """A deterministic stand-in result; logs each call (one line per run) to ``params['log']``."""
    log = cell.params.get("log")
    if log:
        with open(log, "a", encoding="utf-8") as fh:
            fh.write(cell.id + "\n")
    if cell.params.get("raise") == "value":
        raise ValueError(f"cell {cell.params['i']} refuses")
    if cell.params.get("raise") == "interrupt":
        marker = cell.params["marker"]
        if not os.path.exists(marker):
            open(marker, "w").close()
            raise KeyboardInterrupt
    if cell.params.get("die") in ("once", "always"):
        marker = cell.params["marker"]
        if cell.params["die"] == "always" or not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(3)  # the worker process dies mid-cell
    return {"value": sum(cell.seeds) * 10 + cell.params["i"], "pid_free": True}


def fake_cells(n: int, **params) -> list[Cell]:
    return [Cell("paper_scenario1", "nn", "paper", (0, 1), {}, {"i": i, **params}) for i in range(n)]


SPEC_2X2X2 = {
    "name": "t222",
    "seeds": "0-1",
    "scenarios": ["paper_scenario1_ideal", "paper_scenario2"],
    "controllers": ["nn_rise", "nn"],
    "variants": ["paper", "stabilised"],
    "overrides": {"max_cycles": 300},
}


# ---------------------------------------------------------------------------
# spec
# ---------------------------------------------------------------------------


def test_spec_grid_expands_in_order_with_stable_ids():
    spec = load_sweep({**SPEC_2X2X2, "grid": {"robot.tau_max": [50.0, 100.0]}, "param_grid": {"k_s": [35.0]},
                       "cells": [{"scenario": "paper_scenario1", "controller": "computed_torque", "seeds": [3]}]})
    cells = spec.expand()
    assert len(cells) == 2 * 2 * 2 * 2 + 1
    c0 = cells[0]
    assert (c0.scenario, c0.controller, c0.variant, c0.seeds) == ("paper_scenario1_ideal", "nn_rise", "paper", (0, 1))
    assert c0.overrides == {"max_cycles": 300, "robot.tau_max": 50.0} and c0.params == {"k_s": 35.0}
    assert cells[-1].seeds == (3,) and cells[-1].variant == "paper" and cells[-1].overrides == {"max_cycles": 300}
    # the id depends on the keys only, not on their order or on the object
    same = Cell(c0.scenario, c0.controller, c0.variant, [0, 1], {"robot.tau_max": 50.0, "max_cycles": 300},
                {"k_s": 35.0})
    assert same.id == c0.id and len({c.id for c in cells}) == len(cells)
    assert Cell(c0.scenario, c0.controller, c0.variant, (0, 2), c0.overrides, c0.params).id != c0.id


@pytest.mark.parametrize("bad, words", [
    ({"scenario": ["paper_scenario1"]}, ["unknown key", "scenario", "allowed"]),
    ({"variants": ["paper", "nope"]}, ["variant 'nope'", "nn_rise"]),
    ({"controllers": ["nn_rise", "pid"]}, ["controller 'pid'"]),
    ({"overrides": {"max_cycles": 300, "robot.no_such_field": 1}}, ["no_such_field"]),
    ({"cells": [{"scenario": "paper_scenario1", "controller": "nn", "seed": 1}]}, ["cells[0]", "'seed'"]),
    ({"grid": {"robot.tau_max": 5.0}}, ["grid", "robot.tau_max", "list"]),
    ({"seeds": "3-1"}, ["seeds"]),
    ({"variants": {"nn_rise": ["paper"]}}, ["no variants", "nn"]),
])
def test_spec_errors_name_the_field(bad, words):
    with pytest.raises(ConfigError) as ei:
        load_sweep({**SPEC_2X2X2, **bad})
    for w in words:
        assert w in str(ei.value)


def test_spec_duplicate_cell_rejected():
    with pytest.raises(ConfigError, match="duplicates cell 0"):
        load_sweep({**SPEC_2X2X2, "variants": ["paper", "paper"]})


def test_example_sweep_is_2_controllers_by_2_scenarios_by_4_seeds():
    path = os.path.join(os.path.dirname(__file__), "..", "configs", "sweeps", "example.yaml")
    cells = load_sweep(path).expand()
    assert len(cells) == 4 and {len(c.seeds) for c in cells} == {4}
    assert len({c.controller for c in cells}) == 2 and len({c.scenario for c in cells}) == 2


# ---------------------------------------------------------------------------
# engines
# ---------------------------------------------------------------------------


@needs_ray
def test_local_and_ray_give_bit_identical_lines(ray_local, tmp_path):
    cells = load_sweep(SPEC_2X2X2).expand()
    assert len(cells) == 8
    loc = run_cells(cells, engine="local", workers=2, out=tmp_path / "local.jsonl")
    ray_ = run_cells(cells, engine="ray", out=tmp_path / "ray.jsonl")
    assert all(r.ok for r in loc) and all(r.ok for r in ray_)
    for a, b in zip(loc, ray_):
        assert a.cell.id == b.cell.id
        assert strip_timing(a.line) == strip_timing(b.line)
    # the files hold the same lines (in completion order), and the lines are evaluate's JSON
    fa = {d["cell_id"]: strip_timing(d) for d in read_results(tmp_path / "local.jsonl")[0]}
    fb = {d["cell_id"]: strip_timing(d) for d in read_results(tmp_path / "ray.jsonl")[0]}
    assert fa == fb and len(fa) == 8
    c = cells[5]
    direct = evaluate(c.controller, c.scenario, list(c.seeds), c.variant, keep_histories=False,
                      **dict(c.overrides)).to_dict()
    assert strip_timing(loc[5].result().to_dict()) == strip_timing(direct)
    assert json.loads(json.dumps(loc[5].line))["cell"] == c.keys()


@pytest.mark.parametrize("engine", ENGINES, indirect=True)
def test_resume_after_a_cut_file_runs_only_the_missing_cells(engine, tmp_path):
    log, out = tmp_path / "calls.log", tmp_path / "r.jsonl"
    cells = fake_cells(6, log=str(log))
    first = run_cells(cells, engine=engine, workers=2, out=out, fn=fake_cell)
    full = {r.cell.id: r.line for r in first}
    assert sorted(log.read_text().split()) == sorted(c.id for c in cells)
    # the sweep was killed while writing its 4th line: 3 whole lines and half a line
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 2])
    done_ids = [json.loads(x)["cell_id"] for x in lines[:3]]
    log.write_text("")
    second = run_cells(cells, engine=engine, workers=2, out=out, fn=fake_cell)
    assert sorted(log.read_text().split()) == sorted(c.id for c in cells if c.id not in done_ids)
    file_ids = [json.loads(x)["cell_id"] for x in out.read_text().splitlines()]
    assert sorted(file_ids) == sorted(c.id for c in cells)  # every cell exactly once
    assert {r.cell.id: r.line for r in second} == full
    log.write_text("")
    run_cells(cells, engine=engine, workers=2, out=out, fn=fake_cell)  # nothing left to do
    assert log.read_text() == ""


def test_resume_after_a_keyboard_interrupt(tmp_path):
    out, marker = tmp_path / "r.jsonl", tmp_path / "interrupted"
    cells = fake_cells(5)
    cells[2] = Cell(cells[2].scenario, "nn", "paper", (0, 1), {}, {"i": 2, "raise": "interrupt",
                                                                   "marker": str(marker)})
    with pytest.raises(KeyboardInterrupt):
        run_cells(cells, engine="local", workers=1, out=out, fn=fake_cell)
    before = read_results(out)[0]
    assert [d["cell_id"] for d in before] == [c.id for c in cells[:2]]
    recs = run_cells(cells, engine="local", workers=2, out=out, fn=fake_cell)
    assert all(r.ok for r in recs)
    ids = [json.loads(x)["cell_id"] for x in out.read_text().splitlines()]
    assert sorted(ids) == sorted(c.id for c in cells)


@pytest.mark.parametrize("engine", ENGINES, indirect=True)
def test_a_cell_that_raises_is_recorded_and_the_sweep_goes_on(engine, tmp_path):
    out = tmp_path / "r.jsonl"
    cells = fake_cells(5)
    cells[1] = Cell(cells[1].scenario, "nn", "paper", (0, 1), {}, {"i": 1, "raise": "value"})
    recs = run_cells(cells, engine=engine, workers=2, out=out, fn=fake_cell)
    assert [r.ok for r in recs] == [True, False, True, True, True]
    err = recs[1].line["error"]
    assert err["type"] == "ValueError" and err["message"] == "cell 1 refuses" and "fake_cell" in err["traceback"]
    assert [r.line["value"] for r in recs if r.ok] == [10, 12, 13, 14]
    with pytest.raises(ValueError, match="no result"):
        recs[1].result()
    table = sweep.summary_table([recs[1]])  # (the other lines are stand-ins without metrics)
    assert "errors (1 cell(s)):" in table and "ValueError: cell 1 refuses" in table and "0/1 cells ok" in table
    # resume keeps the error; --retry-errors runs it again (and it fails again)
    again = run_cells(cells, engine=engine, workers=2, out=out, fn=fake_cell, retry_errors=True)
    assert not again[1].ok and len(out.read_text().splitlines()) == 5


@pytest.mark.parametrize("engine", ENGINES, indirect=True)
def test_a_worker_killed_mid_cell_is_retried(engine, tmp_path):
    out = tmp_path / "r.jsonl"
    cells = fake_cells(4)
    marker = tmp_path / "died"
    cells[2] = Cell(cells[2].scenario, "nn", "paper", (0, 1), {}, {"i": 2, "die": "once", "marker": str(marker)})
    recs = run_cells(cells, engine=engine, workers=2, out=out, fn=fake_cell)
    assert marker.exists()  # the first attempt did die
    assert all(r.ok for r in recs) and [r.line["value"] for r in recs] == [10, 11, 12, 13]
    assert sorted(json.loads(x)["cell_id"] for x in out.read_text().splitlines()) == sorted(c.id for c in cells)


def test_a_cell_that_always_kills_its_worker_is_an_error_line(tmp_path):
    cells = fake_cells(3)
    cells[0] = Cell(cells[0].scenario, "nn", "paper", (0, 1), {}, {"i": 0, "die": "always",
                                                                   "marker": str(tmp_path / "m")})
    recs = run_cells(cells, engine="local", workers=2, fn=fake_cell)
    assert not recs[0].ok and recs[0].line["error"]["type"] == "WorkerDiedError"
    assert "2 attempts" in recs[0].line["error"]["message"]
    assert [r.ok for r in recs[1:]] == [True, True]


def test_run_tasks_raises_the_task_exception_and_rejects_bad_engine():
    with pytest.raises(ValueError, match="engine: one of"):
        list(sweep.run_tasks(abs, [1], engine="dask"))
    with pytest.raises(TypeError):
        list(sweep.run_tasks(abs, ["x"], engine="local", workers=1))
    assert sorted(sweep.run_tasks(abs, [-1, -2, 3], workers=2)) == [(0, 1), (1, 2), (2, 3)]


def test_run_tasks_calls_idle_while_no_task_finishes():
    beats = []
    out = list(sweep.run_tasks(time.sleep, [0.6], workers=1, idle=lambda: beats.append(1), idle_s=0.1))
    assert out == [(0, None)] and 2 <= len(beats) <= 6


def test_reproduce_plan_on_the_local_pool_gives_the_in_process_numbers():
    """The reproduction's runs on the sweep engine (two processes) equal those run in this process."""
    from rise_formation_env.report.reproduce import plan, run_plan

    runs = [r for r in plan("0-1", "0", max_cycles=60) if r.group in ("I_noisy", "II_both")][:3]
    lines = []
    inline = run_plan(runs, workers=1)
    pooled = run_plan(runs, workers=2, progress=lines.append)
    assert list(pooled) == [r.key for r in runs] and sorted(inline) == sorted(pooled)
    for k in inline:
        assert strip_timing(inline[k].to_dict()) == strip_timing(pooled[k].to_dict())
        assert len(inline[k].histories) == len(pooled[k].histories)
    assert sum(line.startswith("[") for line in lines) == len(runs)


def test_ray_engine_without_the_extra_names_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(sweep.ExtraMissingError, match=r"rise-formation-env\[ray\]"):
        sweep.run_tasks(abs, [1], engine="ray")
    with pytest.raises(sweep.ExtraMissingError, match="--engine ray"):
        with sweep.ray_session():
            pass


def test_cli_sweep_ray_without_extra_exits_2(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)
    from rise_formation_env.cli import main

    spec = tmp_path / "s.yaml"
    spec.write_text(json.dumps({**SPEC_2X2X2, "variants": ["paper"], "controllers": ["nn"],
                                "scenarios": ["paper_scenario1"]}))
    assert main(["sweep", str(spec), "--engine", "ray", "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "'ray'" in err and "pip install" in err


def test_cli_sweep_local_writes_results_and_summary(tmp_path, capsys):
    from rise_formation_env.cli import main

    spec = tmp_path / "s.yaml"
    spec.write_text(json.dumps({"name": "cli", "seeds": "0-1", "scenarios": ["paper_scenario1_ideal"],
                                "controllers": ["computed_torque", "nn"], "overrides": {"max_cycles": 150}}))
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "computed_torque[paper] paper_scenario1_ideal" in text and "2/2 cells ok" in text and "±" in text
    lines = read_results(out / "results.jsonl")[0]
    assert len(lines) == 2 and all(d["status"] == "ok" for d in lines)
    assert (out / "summary.txt").read_text().count("cells ok") == 1


@needs_ray
def test_reproduce_plan_on_ray_gives_the_local_numbers(ray_local):
    import numpy as np

    from rise_formation_env.report.reproduce import plan, run_plan

    runs = plan("0-1", "0", max_cycles=80)
    runs = [r for r in runs if r.group in ("I_noisy", "II_both")][:6]
    local = run_plan(runs, workers=2)
    remote = run_plan(runs, workers=2, engine="ray")
    assert list(local) == list(remote) == [r.key for r in runs]
    for k in local:
        assert strip_timing(local[k].to_dict()) == strip_timing(remote[k].to_dict())
        assert len(local[k].histories) == len(remote[k].histories)
        for ha, hb in zip(local[k].histories, remote[k].histories):
            for name in ("t", "separation_error", "bearing_error", "tau", "pose"):
                np.testing.assert_array_equal(getattr(ha, name), getattr(hb, name))


def test_cli_reproduce_engine_ray_without_extra_exits_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)
    from rise_formation_env.cli import main

    assert main(["reproduce", "--engine", "ray", "--quiet", "--max-cycles", "10"]) == 2
    assert "rise-formation-env[ray]" in capsys.readouterr().err


def test_unknown_keys_suggest_the_close_field():
    from rise_formation_env.sim.config import ConfigError

    with pytest.raises(ConfigError, match=r"cell: unknown key\(s\) \['seedz'\] \(did you mean 'seeds'\?\)"):
        sweep.Cell.from_mapping({"scenario": "paper_scenario1", "controller": "nn_rise", "seedz": "0"})
    with pytest.raises(ConfigError, match=r"sweep: a mapping"):
        sweep.SweepSpec.from_mapping(["not", "a", "mapping"])
