"""Tests for rise_formation_env.bench.metrics and rise_formation_env.bench.evaluation.

Metrics are checked on synthetic histories with hand-computed values; the
evaluation loop runs short episodes with a tiny private policy (not part of
the package), so these tests do not depend on the reference controllers.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.bench import metrics as M
from rise_formation_env.bench.evaluation import EvaluationResult, evaluate, parse_seeds

# ---------------------------------------------------------------------------
# A tiny private test policy
# ---------------------------------------------------------------------------


class ConstantTorque:
    """Drives every agent with the same wheel torques; ``nan`` torques on request.

    Has the batched interface too, so it runs in the vector env when there is one.
    """

    name = "constant_torque"

    def __init__(self, env, tau=(0.0, 0.0), nan_after: int | None = None):
        self.agents = tuple(env.possible_agents)
        self.tau = np.asarray(tau, dtype=np.float64)
        self.nan_after = nan_after
        self.variant = "test"
        self.n = 0

    def reset(self, seed=None):
        self.n = 0

    def reset_batch(self, mask=None, seeds=None, num_envs=None):
        self.n = 0

    def _tau(self):
        self.n += 1
        if self.nan_after is not None and self.n > self.nan_after:
            return np.array([np.nan, np.nan])
        return self.tau

    def act(self, obs):
        t = self._tau()
        return {a: t.copy() for a in obs}

    def act_batch(self, obs):
        t = self._tau()
        return np.broadcast_to(t, obs.shape[:2] + (2,)).astype(np.float64).copy()


# ---------------------------------------------------------------------------
# Pure metric functions
# ---------------------------------------------------------------------------


def test_steady_state_mask_is_last_half():
    t = np.arange(11.0)  # 0..10 s
    mask = M.steady_state_mask(t)
    assert mask.tolist() == [False] * 5 + [True] * 6  # t >= 5
    assert M.steady_state_mask(t, 0.2).sum() == 3  # t >= 8
    with pytest.raises(ValueError, match="fraction"):
        M.steady_state_mask(t, 0.0)


def test_steady_state_errors_hand_computed():
    t = np.arange(5.0)  # 0..4 s: steady state = t in {2, 3, 4}
    sep = np.array([[9.0, 9.0], [9.0, 9.0], [0.1, -0.2], [-0.3, 0.2], [0.2, 0.2]])
    # bearing errors around the wrap: 2 pi - 0.1 counts as 0.1
    brg = np.array([[5.0, 5.0], [5.0, 5.0], [2 * np.pi - 0.1, 0.05], [0.1, -0.05], [-0.4, 0.05]])
    s, b = M.steady_state_errors(t, sep, brg)
    np.testing.assert_allclose(s, [(0.1 + 0.3 + 0.2) / 3, 0.2])
    np.testing.assert_allclose(b, [(0.1 + 0.1 + 0.4) / 3, 0.05])


def test_collisions_clearance_saturation_effort():
    c = np.array([[0, 1], [1, 1], [1, 0], [0, 0], [1, 1]], dtype=bool)
    onsets, steps = M.collision_events(c)
    assert onsets.tolist() == [2, 2] and steps.tolist() == [3, 3]
    assert M.min_clearance(np.array([[1.0, np.inf], [0.3, 2.0]])).tolist() == [0.3, 2.0]
    np.testing.assert_allclose(M.saturation_time(c, 0.01), [0.03, 0.03])
    tau = np.array([[[3.0, 4.0]], [[0.0, 0.0]]])  # ||tau||^2 = 25, 0
    rms, integ = M.control_effort(tau, 0.5)
    np.testing.assert_allclose(rms, [math.sqrt(12.5 / 2)])
    np.testing.assert_allclose(integ, [12.5])


def test_convergence_summary():
    t = np.arange(0.0, 20.01, 1.0)
    e = np.exp(-t)[:, None] * np.array([1.0, 2.0])
    out = M.convergence_summary(t, e, 0 * e, window_s=5.0)
    np.testing.assert_allclose(out["peak_separation"], [1.0, 2.0])
    np.testing.assert_allclose(out["final_separation"], np.exp(-np.arange(16.0, 21.0)).mean() * np.array([1, 2]))
    np.testing.assert_allclose(out["previous_separation"], np.exp(-np.arange(11.0, 16.0)).mean() * np.array([1, 2]))


def _fake_infos(t, sep, brg, names=("L", "F1", "F2"), collision=False, diverged=False):
    out = {}
    for k, n in enumerate(names):
        out[n] = {
            "t": t, "separation_error": 0.0 if k == 0 else sep[k - 1],
            "bearing_error": 0.0 if k == 0 else brg[k - 1], "ref_error": np.array([0.1, 0.0, 0.0]),
            "pose": np.array([t, float(k), 0.0]), "velocity": np.zeros(2), "tau": np.array([1.0, -1.0]),
            "clearance": 1.0, "clearance_obstacles": np.inf, "clearance_robots": 1.0 + t,
            "collision": collision, "saturated": k == 1, "diverged": diverged,
            "divergence_cause": "runaway" if diverged else "", "divergence_time": t if diverged else None,
        }
    return out


def test_recorder_and_episode_metrics_hand_computed():
    rec = M.HistoryRecorder(("L", "F1", "F2"), "L", ("F1", "F2"), dt_control=1.0, horizon_s=4.0, capacity=2,
                            pose_stride=2)
    seps = [(1.0, 1.0), (1.0, 1.0), (0.2, -0.4), (0.4, 0.0), (-0.3, 0.2)]
    for k, s in enumerate(seps):
        rec.append_infos(_fake_infos(float(k), s, (0.01 * (k + 1), -0.02)))
    h = rec.history()
    assert h.t.tolist() == [0, 1, 2, 3, 4] and h.pose.shape == (3, 3, 3)  # samples 0, 2, 4
    m = M.episode_metrics(h)
    assert m.completed and m.ended == "horizon"
    assert m.separation_error_m == pytest.approx({"F1": 0.3, "F2": 0.2})
    assert m.bearing_error_rad == pytest.approx({"F1": 0.04, "F2": 0.02})
    assert m.leader_position_error_m == pytest.approx(0.1)
    # the reset sample does not count for saturation/effort
    assert m.saturation_time_s == pytest.approx({"L": 0.0, "F1": 4.0, "F2": 0.0})
    assert m.effort_rms_Nm["F2"] == pytest.approx(1.0)
    assert m.min_clearance_robots_m["F1"] == pytest.approx(1.0)
    assert m.min_clearance_obstacles_m["F1"] == math.inf
    assert m.collisions == {"L": 0, "F1": 0, "F2": 0}


def test_diverged_history_has_no_steady_state():
    rec = M.HistoryRecorder(("L", "F1"), "L", ("F1",), 1.0, 10.0)
    rec.append_infos(_fake_infos(0.0, (0.1,), (0.0,), names=("L", "F1")))
    rec.append_infos(_fake_infos(1.0, (50.0,), (0.0,), names=("L", "F1"), diverged=True))
    m = M.episode_metrics(rec.history())
    assert not m.completed and m.diverged and m.ended == "diverged"
    assert m.divergence_time_s == 1.0 and m.divergence_cause == "runaway"
    assert math.isnan(m.separation_error_m["F1"])


def test_parse_seeds():
    assert parse_seeds("0-3") == [0, 1, 2, 3]
    assert parse_seeds("0,3,7") == [0, 3, 7]
    assert parse_seeds("5") == [5] and parse_seeds(5) == [5] and parse_seeds(range(2)) == [0, 1]
    for bad in ("3-1", "a", "", "-1", True):
        with pytest.raises(ValueError):
            parse_seeds(bad)


# ---------------------------------------------------------------------------
# evaluate()
# ---------------------------------------------------------------------------


def test_evaluate_short_episode_keys_and_json_roundtrip(tmp_path):
    res = evaluate(lambda env: ConstantTorque(env), "paper_scenario1_ideal", seeds=[0, 1], max_cycles=200,
                   batched=False)
    env = rfe.parallel_env("paper_scenario1_ideal")
    followers = [n for n, p in zip(env.graph.names, env.graph.parent) if p >= 0]
    assert list(res.per_follower) == followers
    for f in followers:
        pf = res.per_follower[f]
        assert set(pf) >= {"separation_error_m", "separation_error_m_std", "bearing_error_rad",
                           "bearing_error_rad_std"}
        assert pf["separation_error_m"] >= 0 and pf["n_seeds"] == 2
    assert res.controller == "constant_torque" and res.variant == "test" and res.seeds == [0, 1]
    assert res.sim_time_s == pytest.approx(2 * 0.2) and res.wall_time_s > 0
    assert res.diverged["count"] == 0 and res.completed_seeds == [0, 1]
    assert res.min_clearance_m["obstacles"] is None  # nothing to hit in Scenario I
    assert res.min_clearance_m["robots"] > 0
    text = res.to_json(tmp_path / "r.json")
    data = json.loads(text)
    for key in ("scenario", "controller", "variant", "seeds", "per_follower", "collisions", "min_clearance_m",
                "diverged", "sim_time_s", "wall_time_s", "saturation_time_s", "control_effort"):
        assert key in data
    back = EvaluationResult.from_json(tmp_path / "r.json")
    assert back == res
    assert back.to_json() == text
    assert EvaluationResult.from_json(text) == res


def test_evaluate_metrics_match_the_env_infos():
    """Per-follower averages are the mean over the last half of the infos' true errors."""
    res = evaluate(lambda env: ConstantTorque(env, (0.5, 0.4)), "paper_scenario1", seeds=[3], max_cycles=100,
                   batched=False)
    env = rfe.parallel_env("paper_scenario1", max_cycles=100)
    pol = ConstantTorque(env, (0.5, 0.4))
    obs, infos = env.reset(seed=3)
    rows = [infos]
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        rows.append(infos)
    tail = rows[50:]  # t = 0.050 .. 0.100 s: the last 50 % of 0.1 s
    for f in ("F1", "F4"):
        want = np.mean([abs(r[f]["separation_error"]) for r in tail])
        assert res.per_follower[f]["separation_error_m"] == pytest.approx(want, rel=1e-12)


def test_divergence_is_reported_not_raised():
    # full forward torque on every robot: runaway within ~2 s
    res = evaluate(lambda env: ConstantTorque(env, (10.0, 10.0)), "paper_scenario1_ideal", seeds=[0],
                   max_cycles=3000, batched=False, **{"robot.tau_max": 10.0})
    d = res.diverged
    assert d["count"] == 1 and d["seeds"] == [0]
    row = d["per_seed"][0]
    assert row["diverged"] and row["time_s"] is not None and 0 < row["time_s"] < 3.0 and row["cause"]
    assert res.completed_seeds == [] and res.per_follower["F1"]["separation_error_m"] is None
    assert res.saturation_time_s["F1"] > 0
    json.loads(res.to_json())  # still valid, strict JSON
    assert "diverged: 1/1" in res.table()


def test_non_finite_policy_action_is_a_divergence():
    res = evaluate(lambda env: ConstantTorque(env, nan_after=20), "paper_scenario1_ideal", seeds=[0],
                   max_cycles=100, batched=False)
    row = res.diverged["per_seed"][0]
    assert row["diverged"] and row["ended"] == "policy" and "non-finite" in row["cause"]


def test_non_finite_policy_action_is_the_same_divergence_in_both_paths():
    """One evaluation path: the batched and the one-by-one runs report the same cause, time and end."""
    kw = dict(seeds=[0, 1], max_cycles=100)
    a = evaluate(lambda env: ConstantTorque(env, nan_after=20), "paper_scenario1_ideal", batched=False, **kw)
    b = evaluate(lambda env: ConstantTorque(env, nan_after=20), "paper_scenario1_ideal", batched=True, **kw)
    assert b.batched and not a.batched
    assert a.diverged == b.diverged and a.per_seed == b.per_seed
    row = b.diverged["per_seed"][1]
    assert row["ended"] == "policy" and row["cause"].endswith("['L', 'F1', 'F2', 'F3', 'F4', 'F5']")
    assert row["time_s"] == pytest.approx(20 * 0.001)


def test_reference_controller_by_name_if_available():
    ctl = pytest.importorskip("rise_formation_env.controllers")
    if not hasattr(ctl, "make"):
        pytest.skip("controllers.make not there yet")
    res = evaluate("computed_torque", "paper_scenario1_ideal", seeds=[0], max_cycles=300, batched=False)
    assert res.controller == "computed_torque" and res.variant == "paper"
    assert res.diverged["count"] == 0


def test_batched_and_sequential_give_identical_numbers():
    vec = pytest.importorskip("rise_formation_env.envs.vector")
    if not hasattr(vec, "make"):
        pytest.skip("vector env not there yet")
    kw = dict(seeds=[0, 1, 2], max_cycles=150)
    a = evaluate(lambda env: ConstantTorque(env, (0.3, 0.1)), "paper_scenario1", batched=False, **kw)
    b = evaluate(lambda env: ConstantTorque(env, (0.3, 0.1)), "paper_scenario1", batched=True, **kw)
    assert b.batched and not a.batched
    assert a.per_follower == b.per_follower
    assert a.per_seed == b.per_seed


def test_batched_equals_sequential_with_a_diverging_reference_controller():
    """Histories (errors, poses, diagnostics) and metrics agree bit for bit, divergence included."""
    vec = pytest.importorskip("rise_formation_env.envs.vector")
    ctl = pytest.importorskip("rise_formation_env.controllers")
    if not hasattr(vec, "make") or not hasattr(ctl, "make"):
        pytest.skip("vector env or controllers not there yet")
    probe = lambda pol: {"W_norm": ctl.laws.frobenius_norm(pol.W)}  # noqa: E731
    kw = dict(seeds=[0, 1, 2], max_cycles=1500, probe=probe, probe_stride=50, probe_dense=20, pose_stride=7)
    a = evaluate("nn_rise", "paper_scenario1", variant="paper", batched=False, **kw)
    b = evaluate("nn_rise", "paper_scenario1", variant="paper", batched=True, **kw)
    assert b.batched and not a.batched
    assert a.per_seed == b.per_seed and a.diverged == b.diverged
    for ha, hb in zip(a.histories, b.histories):
        for name in ("t", "separation_error", "bearing_error", "tau", "pose", "pose_t", "clearance_robots"):
            np.testing.assert_array_equal(getattr(ha, name), getattr(hb, name), err_msg=name)
        assert ha.extra.keys() == hb.extra.keys()
        # probe_dense: every one of the first 20 samples, then every 50th
        np.testing.assert_allclose(np.diff(ha.extra["t"][:20]), 0.001, atol=1e-9)
        assert ha.extra["t"][20] == pytest.approx(0.05)
        for k in ha.extra:
            np.testing.assert_array_equal(ha.extra[k], hb.extra[k])
        assert (ha.ended, ha.diverged, ha.divergence_time) == (hb.ended, hb.diverged, hb.divergence_time)
