"""Replicate training runs: grouping into one row, the stratified bootstrap, and the leaderboard's targets
judged on the mean over training seeds (hand-made metrics, no training)."""

from __future__ import annotations

import math
import os
import re
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from baselines import generalisation as gen  # noqa: E402
from baselines import leaderboard as lb  # noqa: E402
from baselines import replicates as rep  # noqa: E402
from baselines import training_script  # noqa: E402
from rise_formation_env.learning.model_folders import ModelMeta  # noqa: E402

SEEDS = [100, 101, 102, 103, 104]


def _meta(name, kind="residual", seed=0, of=None, wall=100.0, **over):
    d = dict(name=name, kind=kind, algorithm="ppo", scenario="rl_followers", observation="raw", observation_dim=10,
             raw_layout=[["separation", 1, "m"]], action_mode="velocity", action_dim=2,
             agents=["F1", "F2", "F3", "F4", "F5"], agent_steps=1000, train_wall_time_s=wall,
             train_seeds=f"reset seeds {1_000_000 + 1000 * seed}-{1_000_015 + 1000 * seed}", command="python x.py",
             train_seed=seed, replicate_of=of)
    d.update(over)
    return ModelMeta(**d)


def _result(seps, brgs=None, diverged=(), scale=None):
    """A fake evaluation (the JSON of EvaluationResult) over seeds 100-104: follower ``k``'s error on seed
    ``s`` is ``seps[k] * scale[s]``; seeds listed in ``diverged`` did not complete (no errors)."""
    scale = scale or [1.0] * 5
    brgs = brgs or [x / 2 for x in seps]
    fol = [f"F{k + 1}" for k in range(len(seps))]
    done = [s for s in SEEDS if s not in diverged]
    per_seed = []
    for s, c in zip(SEEDS, scale):
        ok = s in done
        per_seed.append({"seed": s, "completed": ok,
                         "separation_error_m": {f: (v * c if ok else None) for f, v in zip(fol, seps)},
                         "bearing_error_rad": {f: (v * c if ok else None) for f, v in zip(fol, brgs)}})
    pf = {}
    for k, f in enumerate(fol):
        row = {}
        for key, vals in (("separation_error_m", seps), ("bearing_error_rad", brgs)):
            xs = [vals[k] * c for s, c in zip(SEEDS, scale) if s in done]
            row[key] = float(np.mean(xs)) if xs else None
            row[key + "_std"] = float(np.std(xs)) if xs else None
        row["n_seeds"] = len(done)
        pf[f] = row
    return {"seeds": list(SEEDS), "completed_seeds": done, "per_seed": per_seed, "per_follower": pf,
            "diverged": {"count": len(diverged), "seeds": list(diverged),
                         "per_seed": [{"seed": s, "diverged": s in diverged, "time_s": 2.0 if s in diverged else None}
                                      for s in SEEDS]},
            "collisions": {"total": 0, "per_seed": [0] * 5}, "min_clearance_m": {"robots": 1.2, "obstacles": None},
            "saturation_time_s": {f: 0.0 for f in fol},
            "control_effort": {"rms_wheel_torque_Nm": {f: 10.0 for f in fol}}, "wall_time_s": 1.0}


# ---------------------------------------------------------------------------
# meta.json fields and the training scripts' naming convention
# ---------------------------------------------------------------------------

def test_replicate_fields_follow_the_folder_name_and_seed():
    assert training_script.replicate_fields("ppo_scratch_decay-seed2", 2) == {
        "train_seed": 2, "replicate_of": "ppo_scratch_decay"}
    assert training_script.replicate_fields("ppo_scratch_decay", 0) == {"train_seed": 0, "replicate_of": None}
    # a suffix that is not the run's seed, or seed 0 (the shipped run), is no replicate
    assert training_script.replicate_fields("x-seed2", 3)["replicate_of"] is None
    assert training_script.replicate_fields("x-seed0", 0)["replicate_of"] is None


def test_meta_json_round_trips_train_seed_and_replicate_of_and_refuses_bad_values():
    m = _meta("res-seed1", seed=1, of="res")
    back = ModelMeta.from_dict(m.to_dict())
    assert (back.train_seed, back.replicate_of) == (1, "res")
    d = m.to_dict()
    del d["train_seed"], d["replicate_of"]   # a folder written before the fields existed
    old = ModelMeta.from_dict(d)
    assert (old.train_seed, old.replicate_of) == (None, None)
    with pytest.raises(ValueError, match="train_seed"):
        _meta("a", seed=-1)
    with pytest.raises(ValueError, match="replicate_of"):
        _meta("a", of="a")


def test_train_seed_falls_back_to_the_training_config():
    d = _meta("a").to_dict()
    d.update(train_seed=None, extra={"config": {"seed": 3}})
    assert rep.train_seed_of(ModelMeta.from_dict(d)) == 3
    d["extra"] = {}
    assert rep.train_seed_of(ModelMeta.from_dict(d)) is None


# ---------------------------------------------------------------------------
# grouping
# ---------------------------------------------------------------------------

def test_replicates_are_grouped_with_their_shipped_run():
    metas = {"m/res": _meta("res"), "m/res-seed2": _meta("res-seed2", seed=2, of="res"),
             "m/bc": _meta("bc", kind="bc"), "m/res-seed1": _meta("res-seed1", seed=1, of="res")}
    groups = rep.group_folders(list(metas), metas.__getitem__)
    assert [g.name for g in groups] == ["res", "bc"]
    assert [r.meta.name for r in groups[0].runs] == ["res", "res-seed1", "res-seed2"]   # shipped first, by seed
    assert [r.train_seed for r in groups[0].runs] == [0, 1, 2] and groups[0].shipped.folder == "m/res"
    assert [r.meta.name for r in groups[1].runs] == ["bc"]


def test_grouping_refuses_orphans_other_models_and_repeated_seeds():
    with pytest.raises(SystemExit, match="replicate_of 'res' names no model folder"):
        rep.group_folders(["a"], {"a": _meta("res-seed1", seed=1, of="res")}.__getitem__)
    metas = {"a": _meta("res"), "b": _meta("res-seed1", seed=1, of="res", scenario="rl_train_turns")}
    with pytest.raises(SystemExit, match="scenario 'rl_train_turns' differs from its shipped run 'res'"):
        rep.group_folders(list(metas), metas.__getitem__)
    metas = {"a": _meta("res"), "b": _meta("res-seed1", seed=1, of="res"), "c": _meta("res-again", seed=1, of="res")}
    with pytest.raises(SystemExit, match="training seed 1"):
        rep.group_folders(list(metas), metas.__getitem__)


# ---------------------------------------------------------------------------
# statistics, hand-worked
# ---------------------------------------------------------------------------

def test_stratified_bootstrap_interval_on_a_hand_worked_case():
    """Two runs scoring 0 and 4 on each of four evaluation seeds. Resampling the runs within each seed
    column makes the statistic (mean of 8 draws from {0, 4}) = B / 2 with B ~ Binomial(8, 1/2):
    P(B <= 0) = 0.4 %, P(B <= 1) = 3.5 %, so the 95 % percentile interval is [0.5, 3.5]. Resampling whole
    runs (no strata) would give only {0, 2, 4} and the interval [0, 4]."""
    scores = np.array([[0.0] * 4, [4.0] * 4])
    point, lo, hi = rep.stratified_bootstrap(scores)
    assert (point, lo, hi) == (2.0, 0.5, 3.5)
    # one run: no spread between training seeds is measurable, the interval is the point
    assert rep.stratified_bootstrap(np.array([[1.0, 2.0, 3.0]])) == (2.0, 2.0, 2.0)
    # the same interval on every call (fixed generator)
    x = np.random.default_rng(5).random((3, 5))
    assert rep.stratified_bootstrap(x) == rep.stratified_bootstrap(x)
    with pytest.raises(ValueError, match="scores"):
        rep.stratified_bootstrap(np.zeros(3))


def test_run_mean_and_iqm_by_hand():
    # each run's mean over its completed seeds (nan: not completed), then the mean over runs
    assert rep.run_mean_statistic(np.array([[1.0, np.nan], [3.0, 5.0]])) == pytest.approx((1.0 + 4.0) / 2)
    assert math.isnan(rep.run_mean_statistic(np.array([[np.nan, np.nan], [3.0, 5.0]])))
    # IQM of 1..8: the middle half 3..6, mean 4.5; an early-ended episode counts as +inf (trimmed here)
    assert rep.iqm(np.arange(1.0, 9.0).reshape(2, 4)) == 4.5
    assert rep.iqm(np.array([[1.0, 2.0, 3.0, 4.0], [5.0, 6.0, 7.0, np.nan]])) == 4.5
    assert rep.iqm(np.array([[1.0, np.nan], [np.nan, np.nan]])) == math.inf


def test_aggregate_is_the_mean_over_training_seeds_with_every_episode_counted():
    runs = [_result([0.10] * 5), _result([0.20] * 5), _result([0.30] * 5, diverged=(104,))]
    agg = rep.aggregate(runs, [0, 1, 2], ["res", "res-seed1", "res-seed2"])
    assert len(agg["seeds"]) == 15 and len(agg["completed_seeds"]) == 14 and agg["diverged"]["count"] == 1
    assert "t2/104" in agg["diverged"]["seeds"] and "t2/104" not in agg["completed_seeds"]
    f1 = agg["per_follower"]["F1"]
    assert f1["separation_error_m"] == pytest.approx(0.2) and f1["bearing_error_rad"] == pytest.approx(0.1)
    assert f1["separation_error_m_std"] == pytest.approx(np.std([0.1, 0.2, 0.3])) and f1["n_seeds"] == 14
    r = agg["replicates"]
    assert r["n"] == 3 and r["shipped"] == "res" and r["train_seeds"] == [0, 1, 2]
    assert [x["completed"] for x in r["runs"]] == [5, 5, 4]
    s = r["separation"]
    assert s["mean"] == pytest.approx(0.2) and 0.1 <= s["low"] < 0.2 < s["high"] <= 0.3
    # the IQM of 15 episodes (0.1 x5, 0.2 x5, 0.3 x4, inf): trim 3 at each end -> 0.1 x2, 0.2 x5, 0.3 x2
    assert s["iqm"] == pytest.approx((2 * 0.1 + 5 * 0.2 + 2 * 0.3) / 9)
    with pytest.raises(ValueError, match="seeds"):
        rep.aggregate([runs[0], dict(runs[1], seeds=[1, 2, 3, 4, 5])], [0, 1], ["a", "b"])


# ---------------------------------------------------------------------------
# the leaderboard: one row, targets on the mean
# ---------------------------------------------------------------------------

def _model_rows(spec):
    """``folder -> leaderboard row`` for ``[(meta, result)]``."""
    return {f"models/{m.name}": dict(res, label=m.name, kind=m.kind, meta=m.to_dict(), folder=f"models/{m.name}")
            for m, res in spec}


def _track():
    return lb.Track(
        key="fake", title="Fake track", scenario="rl_followers", action_mode="velocity",
        rows=(lb.RowSpec("law (10), paper gains", "analytic", "nn_rise", "stabilised_high_gain"),),
        reference="law (10), paper gains", tuned_reference=None,
        targets=(lb.TargetSpec("residual_mean", 0.9), lb.TargetSpec("bc_complete")), note="A fake track.")


def test_leaderboard_targets_are_judged_on_the_mean_over_training_seeds():
    # the shipped residual alone is 0.85x the reference (met); its replicates are 0.95x and 1.05x, so the
    # mean over training seeds is 0.95x: missed. The shipped bc run completes 5/5, a replicate 4/5: missed.
    rows = _model_rows([
        (_meta("res"), _result([0.085] * 5)),
        (_meta("res-seed1", seed=1, of="res"), _result([0.095] * 5)),
        (_meta("res-seed2", seed=2, of="res"), _result([0.105] * 5)),
        (_meta("bc", kind="bc"), _result([0.05] * 5)),
        (_meta("bc-seed1", kind="bc", seed=1, of="bc"), _result([0.05] * 5, diverged=(102,))),
        (_meta("solo", kind="residual"), _result([0.08] * 5)),
    ])
    grouped = lb.group_model_rows(rows)
    assert [r["label"] for r in grouped] == ["res", "bc", "solo"]
    assert [len(r["runs"]) for r in grouped] == [3, 2, 1] and "replicates" not in grouped[2]
    paper = dict(_result([0.1] * 5), label="law (10), paper gains", kind="analytic", meta=None)
    all_rows = [paper] + grouped
    got = {what: (ok, ev) for what, ok, ev in lb.targets(_track(), all_rows)}
    res = got["residual `res` (mean over 3 training seeds): 5/5 complete, mean separation over F1..F5 <= 0.9x "
              "`law (10), paper gains` (no tuned row evaluated)"]
    assert res[0] is False and "= 0.950x" in res[1] and "15/15 complete (3 training seeds × 5 evaluation seeds)" in res[1]
    assert "0.0950 [" in res[1]   # the mean with its bootstrap interval
    solo = next(v for k, v in got.items() if k.startswith("residual `solo`:"))
    assert solo[0] is True and "5/5 complete;" in solo[1]          # a row of one run: as before
    bc = got["behaviour-cloned `bc` (mean over 2 training seeds): 5/5 complete"]
    assert bc[0] is False and bc[1].startswith("9/10 complete (2 training seeds × 5 evaluation seeds)")
    # the wall-time target holds for every run
    walls = {k: (ok, ev) for k, ok, ev in lb.budget_targets(all_rows)}
    w = walls["`res` trains in <= 30 min wall, every training seed (meta.json)"]
    assert w[0] is True and "`res-seed2` 100 s" in w[1]


def test_leaderboard_tables_show_the_interval_the_seed_count_and_the_shipped_run():
    rows = _model_rows([(_meta("res"), _result([0.08] * 5)),
                        (_meta("res-seed1", seed=1, of="res"), _result([0.10] * 5)),
                        (_meta("res-seed2", seed=2, of="res"), _result([0.12] * 5)),
                        (_meta("solo"), _result([0.08] * 5))])
    paper = dict(_result([0.1] * 5), label="law (10), paper gains", kind="analytic", meta=None)
    all_rows = [paper] + lb.group_model_rows(rows)
    t = lb.tables(_track(), all_rows)
    line = next(x for x in t["summary"].splitlines() if x.startswith("| res |"))
    assert "| 15/15 | 0/15 (" not in line and "| 15/15 | 0/15 | 0 |" in line
    lo, hi = map(float, re.search(r"\| 0\.1000 \[(0\.\d+), (0\.\d+)\] \|", line).groups())
    assert 0.08 <= lo < 0.1 < hi <= 0.12   # the mean of 15 draws from {0.08, 0.10, 0.12}: a narrower interval
    assert line.endswith("| 3 (shipped `res`, seed 0; `res-seed1`, `res-seed2`) |")
    assert next(x for x in t["summary"].splitlines() if x.startswith("| solo |")).endswith("| 1 (seed 0) |")
    assert next(x for x in t["summary"].splitlines() if x.startswith("| law (10), paper")).endswith("| — |")
    # per follower: the mean over training seeds ± the standard deviation over them
    assert f"| res | 0.1000 ± {np.std([0.08, 0.10, 0.12]):.4f} |" in t["separation"]
    table = lb.replicate_table(all_rows)
    assert "| res | `res` (shipped) | 0 | 5/5 | 0.0800 | 0.0400 |" in table
    assert "| res | `res-seed2` | 2 | 5/5 | 0.1200 | 0.0600 |" in table
    assert "| res | **mean over 3 training seeds** | | 15/15 | 0.1000 [" in table
    assert "| res | IQM over 15 episodes | | | 0.1000 [" in table and "solo" not in table
    assert lb.replicate_table([paper] + lb.group_model_rows({"models/solo": rows["models/solo"]})) == ""


# ---------------------------------------------------------------------------
# the generalisation table
# ---------------------------------------------------------------------------

def test_generalisation_folds_replicates_into_one_row():
    def cell(done, sep, early=()):
        return {"seeds": 5, "completed": done, "diverged": 0, "collisions": len(early), "separation_m": sep,
                "bearing_rad": sep, "followers": 5, "early": list(early), "wall_time_s": 1.0}

    coll = {"seed": 103, "ended": "collision", "time_s": 0.9, "cause": "", "robots": ["F1"]}
    rows = [dict(label="ref", kind="analytic", folder=None, agents=None),
            dict(label="scr", kind="sb3", folder="a", agents=5, replicate_of=None, train_seed=0),
            dict(label="scr-seed1", kind="sb3", folder="b", agents=5, replicate_of="scr", train_seed=1)]
    cells = {"ref": {"v": cell(5, 0.2)}, "scr": {"v": cell(5, 0.1)}, "scr-seed1": {"v": cell(4, 0.3, [coll])}}
    out_rows, out_cells = gen.merge_replicates(rows, cells, ["v"])
    assert [r["label"] for r in out_rows] == ["ref", "scr"] and out_rows[1]["runs"] == ["scr", "scr-seed1"]
    c = out_cells["scr"]["v"]
    assert (c["seeds"], c["completed"], c["collisions"]) == (10, 9, 1)
    assert c["separation_m"] == pytest.approx(0.2) and c["early"][0]["seed"] == "t1/103"
    assert gen._row_name(out_rows[1]) == "scr (mean over 2 training seeds)"
    with pytest.raises(SystemExit, match="replicates of"):
        gen.merge_replicates(rows[2:], {"scr-seed1": cells["scr-seed1"]}, ["v"])
