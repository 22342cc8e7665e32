"""The SB3 baselines: a tiny training run writes a model and Table II metrics that
``evaluate_sb3`` reproduces from the saved files."""

import json
import os
import sys

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines import evaluate_sb3, train_sb3  # noqa: E402
from baselines.sb3_policy import SB3Policy  # noqa: E402


def test_train_then_evaluate_roundtrip(tmp_path):
    out = train_sb3.main(["--timesteps", "600", "--num-envs", "2", "--eval-seeds", "0-1",
                          "--eval-max-cycles", "60", "--out", str(tmp_path)])
    assert (tmp_path / "model.zip").exists() and (tmp_path / "vecnormalize.pkl").exists()
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["controller"] == "sb3_ppo" and saved["seeds"] == [0, 1]
    assert set(saved["per_follower"]) == {"F1", "F2", "F3", "F4", "F5"}
    again = evaluate_sb3.main([str(tmp_path), "--seeds", "0-1", "--max-cycles", "60", "--compare", ""])
    # deterministic policy + same seeds: the saved model reproduces the numbers
    for f, row in saved["per_follower"].items():
        assert again["sb3"]["per_follower"][f]["separation_error_m"] == pytest.approx(row["separation_error_m"])
    assert out["per_follower"] == saved["per_follower"]


def test_sb3_policy_batched_equals_dict_form():
    import rise_formation_env as rfe

    class Linear:  # a stand-in model with SB3's predict signature
        def predict(self, obs, deterministic=True):
            return np.tanh(obs[:, :2] * 0.1), None

    env = rfe.parallel_env("rl_followers", max_cycles=5)
    obs, _ = env.reset(seed=0)
    pol = SB3Policy(Linear(), env)
    by_dict = pol.act(obs)
    stacked = np.stack([obs[a] for a in env.possible_agents])[None]
    batched = pol.act_batch(stacked)[0]
    for k, a in enumerate(env.possible_agents):
        np.testing.assert_array_equal(by_dict[a], batched[k])
