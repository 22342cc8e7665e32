"""The graded obstacle suite: the difficulty measure on hand-worked layouts, seeded generation, the tables."""

import json

import pytest

from rise_formation_env.bench import graded, stress

LANES = (1.732, -1.732, 3.464, -3.464, 0.0)  # F1..F5 of the wedge, L_d = 2 m
RB = 0.35


def _lay(circles, speed):
    return stress.Layout("graded", speed, 0, 0, tuple(circles), (), 1000)


def test_difficulty_one_circle_on_a_lane():
    d = graded.difficulty(_lay([{"center": [10.0, 1.8], "radius": 0.5}], 5.0), LANES, RB)
    # covers F1's lane only (|1.8 - 1.732| < 0.85): rho = 1/5; no gap; no mover
    assert d == {"density": pytest.approx(0.2), "gap": None, "mover": 0.0, "difficulty": pytest.approx(0.2)}


def test_difficulty_hand_worked_gap_and_mover():
    lay = _lay([{"center": [10.0, 2.0], "radius": 0.5}, {"center": [12.0, 3.5], "radius": 0.5},
                {"center": [30.0, -1.732], "radius": 0.4, "velocity": [-2.0, 0.0]}], 4.0)
    d = graded.difficulty(lay, LANES, RB)
    assert d["density"] == pytest.approx(3 / 5)  # F1's, F3's and F2's lanes, one each
    assert d["gap"] == pytest.approx((2.5 - 1.0) / 0.7)  # centres 2.5 m apart, radii 0.5 + 0.5
    assert d["mover"] == pytest.approx(0.5)  # 2 m/s against a 4 m/s formation
    assert d["difficulty"] == pytest.approx(0.6 + 2 * (1 - (1.5 / 0.7) / 4) + 0.5)


def test_difficulty_crossing_mover_counts_every_lane_of_its_path():
    lay = _lay([{"center": [10.0, 6.0], "radius": 0.5, "path": [[10.0, 6.0], [10.0, 1.1]], "speed": 1.0,
                 "path_mode": "pingpong"}], 2.0)
    d = graded.difficulty(lay, LANES, RB)
    assert d["density"] == pytest.approx(2 / 5) and d["mover"] == pytest.approx(0.5)


def test_generation_is_seeded_and_reproducible():
    a = [lay.to_dict() for lay in graded.generate_graded_suite(12, seed=3)]
    b = [lay.to_dict() for lay in graded.generate_graded_suite(12, seed=3)]
    assert json.dumps(a) == json.dumps(b)
    c = [lay.to_dict() for lay in graded.generate_graded_suite(12, seed=4)]
    assert a != c
    assert graded.generate_graded_layout(7, seed=3).to_dict() == a[7]  # a layout does not depend on the others


def test_suite_is_valid_and_spread_over_the_difficulty():
    lays = graded.generate_graded_suite(40)
    for lay in lays:
        assert stress.layout_valid(lay) and stress.static_lane_free(lay.circles, ())
    bins = {max(i for i, lo in enumerate(graded.DIFFICULTY_BINS) if graded.difficulty(lay)["difficulty"] >= lo)
            for lay in lays}
    assert len(bins) >= 5


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="index"):
        graded.generate_graded_layout(-1)
    with pytest.raises(ValueError, match="layouts"):
        graded.generate_graded_suite(0)


def test_markdown_counts_outcomes_apart_and_states_the_targets():
    rows = [{"index": i, "speed": 2.0, "density": 0.2, "gap": g, "mover": 0.0, "difficulty": D,
             "collided_seeds": c, "diverged_seeds": dv, "stalled_seeds": s, "outcome": o,
             "min_clearance_obstacles_m": 0.2, "min_clearance_robots_m": 0.5, "causes": []}
            for i, (g, D, c, dv, s, o) in enumerate([(None, 0.2, 0, 0, 0, "pass"), (3.0, 1.2, 0, 0, 1, "stall"),
                                                     (1.0, 2.4, 1, 0, 0, "collision")])]
    doc = {"suite": {"layouts": 3, "seeds": [0], "layout_seed": 0, "k": 4},
           "runs": [{"controller": "nn_rise", "variant": "stabilised_high_gain", "sensing": "k_nearest", "k": 4,
                     "seeds": [0], "layout_seed": 0, "layouts": rows, "wall_time_s": 1.0}]}
    s = graded.graded_summary(doc["runs"][0])
    assert s["counts"] == {"pass": 1, "collision": 1, "divergence": 0, "stall": 1}
    assert s["wide_gap_stalls"] == [1]
    md = graded.graded_markdown(doc)
    assert "**1/3** (33.3 %)" in md and "missed (layouts 1)" in md


def _tiny_suite(layouts, seed=0, base=stress.BASE_SCENARIO):
    """Three hand-built 0.3 s layouts (one circle 3-4 m ahead of a follower's lane; two circles; none near)."""
    lays = [[{"center": [3.0, 1.8], "radius": 0.4}],
            [{"center": [3.5, -1.8], "radius": 0.4}, {"center": [4.5, -3.4], "radius": 0.4}],
            [{"center": [30.0, 6.0], "radius": 0.5}]]
    return [stress.Layout("graded", 5.0, i, seed, tuple(c), (), 300) for i, c in enumerate(lays)][:layouts]


def test_graded_suite_mpc_row_on_tiny_layouts(monkeypatch):
    """The graded suite's MPC run: on its subset (every 2nd layout here: 0 and 2), seed 0, its solver's
    QPs, solve times and failures per layout and summed; the markdown compares every run on the MPC's
    layouts and states the solver's cost and failures by kind."""
    pytest.importorskip("osqp")
    monkeypatch.setattr(graded, "generate_graded_suite", _tiny_suite)
    doc = graded.run_graded_suite([("nn_rise", "stabilised_high_gain", "k_nearest")], layouts=3, seeds=[0],
                                  workers=1, mpc_every=2)
    full, mpc = doc["runs"]
    assert [r["index"] for r in full["layouts"]] == [0, 1, 2]
    assert (mpc["controller"], mpc["sensing"], mpc["every"], mpc["seeds"]) == ("mpc", "k_nearest", 2, [0])
    assert [r["index"] for r in mpc["layouts"]] == [0, 2] and "mpc_skipped" not in doc
    for row in mpc["layouts"]:
        sv = row["solver"]
        assert sv["samples"] == 6 and sv["solves"] == 5 * 6  # 0.3 s at 20 Hz, five followers
        assert 0 < sv["sample_time_mean_s"] <= sv["sample_time_p95_s"] <= sv["sample_time_max_s"]
        assert row["wall_time_s"] > 0 and row["sim_time_s"] == pytest.approx(0.3)
    assert "solver" not in full["layouts"][0]
    s = graded.solver_summary(mpc)
    assert s["layouts"] == 2 and s["qps"] == 60 and s["samples"] == 12
    assert s["failures"] == sum(s["failures_by_kind"].values())
    assert s["sample_max_s"] == max(r["solver"]["sample_time_max_s"] for r in mpc["layouts"])
    md = graded.graded_markdown(doc)
    assert "every 2nd layout, seed 0" in md and "runs on 2 of the 3 layouts (indices 0, 2)" in md
    assert "| `nn_rise` `stabilised_high_gain`, k_nearest | " in md.split("runs on 2 of the 3")[1]
    assert f"{s['qps']} QPs in 12 solve samples" in md and "iteration cap" in md and "time limit" in md
    json.dumps(doc, allow_nan=False)


def test_graded_suite_without_the_mpc_extra_says_so(monkeypatch):
    import rise_formation_env.controllers.mpc as mpc_mod

    def missing():
        raise ImportError(f"controller 'mpc' needs OSQP and SciPy: {mpc_mod.MPC_EXTRA} (no module named osqp)")

    monkeypatch.setattr(graded, "generate_graded_suite", _tiny_suite)
    monkeypatch.setattr(mpc_mod, "require_osqp", missing)
    doc = graded.run_graded_suite([("nn_rise", "stabilised_high_gain", "k_nearest")], layouts=1, seeds=[0],
                                  workers=1)
    assert len(doc["runs"]) == 1 and 'pip install "rise-formation-env[mpc]"' in doc["mpc_skipped"]
    assert "Model-predictive reference: not run (controller 'mpc' needs OSQP" in graded.graded_markdown(doc)
