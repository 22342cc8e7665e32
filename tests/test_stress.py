"""Obstacle stress suite: generator determinism and validity, a tiny run end to end."""

import json

import numpy as np
import pytest

from rise_formation_env.bench import stress as S
from rise_formation_env.cli import main


@pytest.mark.parametrize("family", S.FAMILIES)
def test_same_seed_same_layout_and_seeds_differ(family):
    a = S.generate_layout(family, 3.0, 1, seed=7)
    b = S.generate_layout(family, 3.0, 1, seed=7)
    assert a == b
    others = [S.generate_layout(family, 3.0, i, seed=7) for i in (0, 2, 3)]
    assert any(o.circles != a.circles for o in others)


@pytest.mark.parametrize("family", S.FAMILIES)
@pytest.mark.parametrize("speed", [1.0, 5.0])
def test_layouts_valid(family, speed):
    centres, body_r, _ = S.robot_start_discs()
    for i in range(4):
        lay = S.generate_layout(family, speed, i)
        assert lay.circles and S.layout_valid(lay)
        for o in lay.circles:
            gap = np.min(np.hypot(*(centres - np.asarray(o["center"])).T)) - o["radius"]
            assert gap >= S.CLEAR_START > body_r  # nothing on (or near) a robot's start disc
            if not lay.turns and "velocity" not in o and "path" not in o:
                assert abs(o["center"][1]) - o["radius"] >= S.LANE  # the leader's lane is free
        n = len(lay.circles)
        assert {"cluster": 3 <= n <= 5, "gate": n == 2}.get(family, n == 1)
        assert (len(lay.turns) == 1) == (family == "turn_exit")


def test_bad_arguments_named():
    with pytest.raises(ValueError, match="family"):
        S.generate_layout("spiral", 2.0, 0)
    with pytest.raises(ValueError, match="speed"):
        S.generate_layout("single", 0.0, 0)


def test_tiny_stress_run_end_to_end(tmp_path, capsys):
    out, png = tmp_path / "s.json", tmp_path / "s.png"
    rc = main(["stress", "--controller", "nn_rise", "--variant", "stabilised_high_gain", "--families",
               "single,head_on", "--speeds", "5", "--layouts", "1", "--seeds", "0", "--workers", "1",
               "--quiet", "--json", str(out), "--plot", str(png)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "single" in text and "head_on" in text
    d = json.loads(out.read_text())
    assert [(c["family"], c["speed"], c["layouts"]) for c in d["cells"]] == [("single", 5.0, 1), ("head_on", 5.0, 1)]
    for row in d["layouts"]:
        assert row["engaged"]  # the layouts do reach the formation
        assert row["ok"] == (row["collided_seeds"] == 0 and row["diverged_seeds"] + row["stalled_seeds"] == 0)
    assert png.stat().st_size > 1000


def test_divergence_is_a_failure_not_no_collision():
    rows = [{"family": "single", "speed": 1.0, "index": 0, "seeds": 2, "collided_seeds": 0, "diverged_seeds": 1,
             "stalled_seeds": 0, "ok": False, "min_clearance_obstacles_m": 3.0, "min_clearance_robots_m": 1.0,
             "causes": ["|omega| > 50.0 rad/s"], "engaged": False},
            {"family": "single", "speed": 1.0, "index": 1, "seeds": 2, "collided_seeds": 0, "diverged_seeds": 0,
             "stalled_seeds": 1, "ok": False, "min_clearance_obstacles_m": 0.2, "min_clearance_robots_m": 0.9,
             "causes": ["formation error > 5.0 L_d"], "engaged": True}]
    rep = S.StressReport("nn_rise", "stabilised", [0, 1], rows, 0.0)
    (c,) = rep.cells
    assert (c["ok"], c["diverged"], c["stalled"], c["collided"], c["not_engaged"]) == (0, 1, 1, 0, 1)
    assert c["min_clearance_obstacles_m"] == 0.2


def test_cli_rejects_unknown_family(capsys):
    assert main(["stress", "--controller", "nn_rise", "--families", "spiral"]) == 2
    assert "--families" in capsys.readouterr().err


def test_suite_json_and_markdown_report():
    # the printed law diverges within ~0.1 s: a fast, real suite of two runs
    runs = [("nn_rise", "paper", "nearest"), ("nn_rise", "paper", "k_nearest")]
    doc = S.run_suite(runs, ["single", "gate"], [5.0], layouts=1, seeds=[0], workers=1)
    assert [(r["controller"], r["variant"], r["sensing"]) for r in doc["runs"]] == runs
    json.dumps(doc, allow_nan=False, default=lambda x: None)  # JSON-native
    md = S.stress_markdown(doc)
    for r in doc["runs"]:
        for c in r["cells"]:
            assert not c["ok"] and (c["diverged"] or c["collided"])  # a divergence is a failure
    lines = md.splitlines()
    rows = [ln for ln in lines if ln.startswith("| `nn_rise` printed law (46)")]
    assert len(rows) == 4  # two runs x (pass table, clearance table)
    assert "| 0/1 | 0/1 | **0/2** |" in rows[0] and "paper sensing" in rows[0] and "k_nearest" in rows[1]
    assert "single @ 5: 0/1" in md and "holds in no family; not in single, gate." in md


def test_run_stress_rejects_bad_sensing():
    with pytest.raises(ValueError, match="sensing: one of"):
        S.run_stress("nn_rise", "paper", ["single"], [5.0], 1, [0], sensing="all")
    with pytest.raises(ValueError, match=r"k: an integer in \[1, 64\]"):
        S.run_stress("nn_rise", "paper", ["single"], [5.0], 1, [0], sensing="k_nearest", k=0)
