"""The held-out test set (``configs/heldout/``) and the leaderboard's generalisation table."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import yaml

import rise_formation_env as rfe
import rise_formation_env.learning.model_folders as learned
from rise_formation_env import ConfigError, load_scenario

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODELS = os.path.join(ROOT, "baselines", "models")
HELDOUT = [n for n in rfe.available_scenarios() if n.startswith("heldout/")]


def _shipped_models():
    return sorted(os.path.join(MODELS, d) for d in os.listdir(MODELS)
                  if os.path.isfile(os.path.join(MODELS, d, "meta.json")))


def test_the_heldout_scenarios_load_by_name_and_are_normalised_velocity_mode():
    on_disk = sorted(f[:-5] for f in os.listdir(os.path.join(ROOT, "configs", "heldout")) if f.endswith(".yaml"))
    assert HELDOUT == [f"heldout/{n}" for n in on_disk] and len(HELDOUT) >= 10
    base = load_scenario("rl_followers")
    for name in HELDOUT:
        cfg = load_scenario(name)
        assert cfg.name == name
        assert cfg.action.mode == "velocity" and cfg.action.normalize, name
        assert (cfg.action.v_max, cfg.action.omega_max) == (base.action.v_max, base.action.omega_max), name
        assert cfg.sim == base.sim and cfg.controller == base.controller, name
        # the agents are every follower, and the scenario really differs from rl_followers
        followers = [n for n in rfe.parallel_env(name).graph.names if n != "L"]
        assert list(cfg.controlled) == followers, name
        assert rfe.load_scenario(name) != base
    # a name in a folder that is not a shipped test set is a path, and an unknown one is named
    with pytest.raises(ConfigError, match=r"unknown scenario 'heldout/sinusiod' \(did you mean 'heldout/sinusoid'"):
        load_scenario("heldout/sinusiod")
    with pytest.raises(ConfigError, match="no such file 'elsewhere/sinusoid'"):
        load_scenario("elsewhere/sinusoid")


def test_the_heldout_variants_change_what_their_names_say():
    base = load_scenario("rl_followers")
    c = {n.split("/")[1]: load_scenario(n) for n in HELDOUT}
    assert {c[k].reference.kind for k in ("sinusoid", "circle", "figure_eight", "waypoints")} == {
        "sinusoid", "circle", "figure_eight", "waypoints"}
    train = load_scenario("rl_train_turns").randomize.reference.speed
    assert c["speed_slow"].reference.v < train[0] and c["speed_fast"].reference.v > train[1]
    for k, f in (("plant_heavy", 1.25), ("plant_light", 0.75)):
        r = c[k].robot
        assert np.isclose(r.mass, f * base.robot.mass) and np.isclose(r.inertia, f * base.robot.inertia)
        for name, mu in base.robot.friction_table.items():
            np.testing.assert_allclose(r.friction_table[name], np.multiply(mu, f))
        np.testing.assert_allclose(r.friction_default, np.multiply(base.robot.friction_default, f))
    e, b = c["noise_high"].effects, base.effects
    assert (e.noise_velocity, e.noise_separation, e.noise_bearing, e.disturbance_std) == (
        2 * b.noise_velocity, 2 * b.noise_separation, 2 * b.noise_bearing, 2 * b.disturbance_std)
    assert len(c["obstacles"].obstacles.circles) >= 3 and c["obstacles"].obstacles.sensing == base.obstacles.sensing
    assert (c["column_8"].formation.preset, len(c["column_8"].controlled)) == ("column", 7)
    assert len(c["large_wedge_24"].controlled) == 23


def test_no_training_used_a_heldout_scenario():
    for folder in _shipped_models():
        assert not learned.read_meta(folder).scenario.startswith("heldout"), folder
    train = os.path.join(ROOT, "configs", "train")
    for f in os.listdir(train):
        with open(os.path.join(train, f), encoding="utf-8") as fh:
            assert "heldout" not in fh.read(), f


@pytest.mark.parametrize("name", HELDOUT)
def test_every_shipped_model_accepts_every_heldout_scenario(name):
    """check_compatible passes for every shipped velocity-mode model (per-agent layout, action mode and
    bounds; shared policies on 7 and 23); a torque-mode model is refused, naming the action mode."""
    env = rfe.parallel_env(name)
    for folder in _shipped_models():
        meta = learned.read_meta(folder)
        if meta.action_mode == "velocity":
            learned.check_compatible(meta, env)
        else:
            with pytest.raises(learned.ModelMismatchError, match="action mode"):
                learned.check_compatible(meta, env)


def test_a_five_follower_model_drives_the_larger_formations_and_a_mismatch_is_refused():
    pytest.importorskip("torch")
    pytest.importorskip("safetensors")
    from rise_formation_env.envs import vector

    folder = os.path.join(MODELS, "ppo_turns")
    assert len(learned.read_meta(folder).agents) == 5
    for name, n in (("heldout/column_8", 7), ("heldout/large_wedge_24", 23)):
        venv = vector.make(name, num_envs=2)
        obs, _ = venv.reset(seed=[100, 101])
        act = learned.load_policy(folder)(venv).act_batch(obs)
        assert act.shape == (2, n, 2) and np.all(np.abs(act) <= 1.0)
        # one network on each follower's own observation: follower k's action is the one the
        # five-follower env gets for that observation
        small = vector.make("rl_followers", num_envs=1)
        a5 = learned.load_policy(folder)(small).act_batch(obs[:1, -1:].repeat(5, axis=1))
        np.testing.assert_array_equal(act[0, -1], a5[0, 0])
    # k-nearest sensing adds observation fields: refused, naming the first field that differs
    env = rfe.parallel_env("heldout/obstacles", **{"obstacles.sensing": "k_nearest"})
    with pytest.raises(learned.ModelMismatchError, match=r"observation field 18: the env has 'near_obstacle"):
        learned.load_policy(folder)(env)
    # a model that does not declare a shared policy drives only its own agents
    tmp = {k: v for k, v in learned.read_meta(folder).to_dict().items() if k != "format"}
    meta = learned.ModelMeta(**dict(tmp, shared_policy=False))
    with pytest.raises(learned.ModelMismatchError, match=r"agents: model \['F1'.*'F23'\] \(the model does not declare"):
        learned.check_compatible(meta, rfe.parallel_env("heldout/large_wedge_24"))


def test_a_cell_is_one_evaluation_summarised(tmp_path):
    from baselines import generalisation as gen

    task = gen.Task("ref", "heldout/column_8", (100, 101), "nn_rise", "stabilised_high_gain", max_cycles=5)
    cell = gen.evaluate_task(task)
    d = json.loads(rfe.evaluate("nn_rise", "heldout/column_8", seeds=[100, 101], variant="stabilised_high_gain",
                                max_cycles=5, keep_histories=False).to_json())
    assert cell["followers"] == 7 and cell["seeds"] == 2 and cell["completed"] == len(d["completed_seeds"]) == 2
    seps = [v["separation_error_m"] for v in d["per_follower"].values()]
    assert cell["separation_m"] == pytest.approx(sum(seps) / 7) and cell["early"] == []
    # a model the env refuses is a refused cell naming why (checked before any weights are read),
    # not an error of the whole table
    meta = json.loads(open(os.path.join(MODELS, "bc", "meta.json"), encoding="utf-8").read())
    meta["action_mode"] = "torque"
    (tmp_path / "meta.json").write_text(json.dumps(meta))
    out = gen.evaluate_task(gen.Task("bc", "heldout/circle", (100,), folder=str(tmp_path), max_cycles=2))
    assert list(out) == ["refused"] and "action mode: model 'torque', env 'velocity'" in out["refused"]


def _fake_results():
    """Two variants, seeds 100-104: the reference, a from-scratch model, a residual and a row not evaluated."""
    def cell(done, sep, brg=0.05, early=()):
        return {"seeds": 5, "completed": done, "diverged": sum(1 for e in early if e["ended"] == "diverged"),
                "collisions": sum(1 for e in early if e["ended"] == "collision"), "separation_m": sep,
                "bearing_rad": None if sep is None else brg, "followers": 5, "early": list(early), "wall_time_s": 1.0}

    coll = {"seed": 100, "ended": "collision", "time_s": 0.9, "cause": "", "robots": ["F6", "F7"]}
    div = {"seed": 101, "ended": "diverged", "time_s": 2.5, "cause": "|omega| > 50.0 rad/s", "robots": []}
    rows = [dict(label="nn_rise/stabilised_high_gain", kind="analytic", folder=None, agents=None),
            dict(label="scr", kind="sb3", folder="x", agents=5),
            dict(label="res", kind="residual", folder="y", agents=5),
            dict(label="ma", kind="benchmarl", folder="z", agents=5, not_evaluated="not evaluated (needs the "
                 "'benchmarl' extra: pip install \"rise-formation-env[benchmarl]\")")]
    cells = {"nn_rise/stabilised_high_gain": {"heldout/a": cell(5, 0.10),
                                              "heldout/column_8": cell(0, None, early=[coll] * 5)},
             "scr": {"heldout/a": cell(5, 0.05), "heldout/column_8": cell(4, 0.3, early=[coll])},
             "res": {"heldout/a": cell(3, 0.08, early=[coll, div]), "heldout/column_8": {"refused": "model 'res' ..."}},
             "ma": {}}
    return {"rows": rows, "variants": ["heldout/a", "heldout/column_8"], "seeds": "100-104", "n_seeds": 5,
            "descriptions": {"heldout/a": "Held-out: A.", "heldout/column_8": "Held-out: a column."},
            "followers": {"heldout/a": 5, "heldout/column_8": 7}, "cells": cells, "wall_time_s": 3.0,
            "workers": 2, "tasks": 6}


def test_the_table_and_its_targets_are_computed_from_the_cells():
    from baselines import generalisation as gen

    res = _fake_results()
    got = {what.split(" ")[2]: (ok, ev) for what, ok, ev in gen.targets(res)}
    # from-scratch: scr completes 9 of the 10 episodes = 90 %: met (the residual is not from scratch)
    ok, ev = got["from-scratch"]
    assert ok and ev.startswith("best `scr`: 9/10 = 90%") and "`ma`" in ev
    # below the reference: scr on heldout/a (0.05 < 0.10); on column_8 it completes 4/5 only; res completes 3/5
    assert gen.below_reference(res, "scr") == ["heldout/a"] and gen.below_reference(res, "res") == []
    ok, ev = got["one"]
    assert ok and "best `scr`: 1/2 (a)" in ev and "`res` 0/2" in ev
    # formation sizes: nobody completes 5/5 on column_8; the evidence says where each fails
    ok, ev = got["5-follower"]
    assert ok is False and "`scr`: column_8 4/5 (1 collision (first at 0.9 s: F6, F7))" in ev
    assert "`res`: column_8 model 'res' ..." in ev
    text = gen.section(res, "python baselines/leaderboard.py --out docs/leaderboard.md")
    assert "| scr | 5/5 | 4/5 (1 coll.) |" in text
    assert "| res | 3/5 (1 coll., 1 div.) | refused |" in text
    assert "| scr | 0.0500 (0.50x) | 0.3000 (—) |" in text       # the reference has no error on column_8
    assert "| ma | not evaluated (needs the 'benchmarl' extra" in text
    assert ("| res | 3/5 | 1/5 | 1 | 0.0800 | 0.80x | 0.0500 | 1 collision (first at 0.9 s: F6, F7); "
            "1 diverged (first at 2.5 s: |omega| > 50.0 rad/s) |") in text
    assert "| `heldout/column_8` | 7 | a column. |" in text
    assert "6 evaluations on 2 worker process(es) in 3 s wall" in text
    # a missed target says so
    res["cells"]["scr"]["heldout/a"] = dict(res["cells"]["scr"]["heldout/a"], completed=3)
    assert next(ok for what, ok, _ in gen.targets(res) if "from-scratch" in what) is False


def test_heldout_files_are_package_data():
    with open(os.path.join(ROOT, "pyproject.toml"), encoding="utf-8") as fh:
        text = fh.read()
    assert '"heldout/*.yaml"' in text
    for f in os.listdir(os.path.join(ROOT, "configs", "heldout")):
        with open(os.path.join(ROOT, "configs", "heldout", f), encoding="utf-8") as fh:
            assert yaml.safe_load(fh)["base"] == "rl_followers", f


def test_the_table_takes_the_velocity_mode_models_only():
    """The held-out variants are velocity-mode scenarios: the torque track's folders get no cells."""
    from baselines import generalisation as gen

    names = {os.path.basename(f) for f in gen.model_folders()}
    assert "ppo_turns" in names and "residual" in names
    folders = _shipped_models()   # folders with a meta.json (not one a training is still writing)
    torque = {os.path.basename(f) for f in folders if learned.read_meta(f).action_mode == "torque"}
    assert torque and not names & torque
    rows = {r["label"] for r in gen.rows_for(folders)}
    assert "ppo_turns" in rows and not rows & torque
