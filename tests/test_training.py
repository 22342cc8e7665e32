"""Training-only wrappers, and the learning scenarios' normalised actions that replaced the
private action-scaling wrapper: the SB3 VecEnv of rl_followers acts in [-1, 1] and an action
``a`` steps exactly the physical env with ``float32(high * a)``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from rise_formation_env.learning import sb3_wrappers as training  # noqa: E402
from rise_formation_env.envs import vector  # noqa: E402


def test_learning_scenario_acts_normalised_and_maps_to_physical():
    venv = vector.make_sb3_vec_env("rl_followers", 1, max_cycles=5)
    raw = vector.make_sb3_vec_env("rl_followers", 1, max_cycles=5, normalize_actions=False)
    assert venv.action_space.low.tolist() == [-1.0, -1.0] and venv.action_space.high.tolist() == [1.0, 1.0]
    assert raw.action_space.high.tolist() == [10.0, 5.0]
    assert venv.venv.action_map.high.tolist() == [10.0, 5.0]
    venv.seed(1)
    raw.seed(1)
    venv.reset()
    raw.reset()
    a = np.tile(np.array([0.5, -0.1], np.float32), (5, 1))
    o, r, _, _ = venv.step(a)
    ro, rr, _, _ = raw.step((a.astype(np.float64) * np.array([10.0, 5.0])).astype(np.float32))  # float32(high * a)
    assert np.array_equal(o, ro) and np.array_equal(r, rr)
    bonus = training.alive_bonus(venv, 1.5)
    bonus.reset()
    _, rb, _, _ = bonus.step(a)
    assert np.all(rb > r.min() - 1.0)  # shifted by the bonus


def test_private_action_scaling_is_gone():
    assert not hasattr(training, "normalized_actions") and not hasattr(training, "fold_action_scale")
    assert sorted(training.TRAINING_WRAPPERS) == ["alive_bonus"]
