"""Training-only wrappers: normalised actions reach the env scaled, and a model trained on them,
folded back, acts in the env's units exactly as the normalised model times the scale."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402

from rise_formation_env.learning import features, sb3_wrappers as training  # noqa: E402
from rise_formation_env.envs import vector


def test_normalized_actions_are_scaled_into_the_env():
    venv = training.normalized_actions(vector.make_sb3_vec_env("rl_followers", 1, max_cycles=5))
    raw = vector.make_sb3_vec_env("rl_followers", 1, max_cycles=5)
    assert venv.action_space.low.tolist() == [-1.0, -1.0] and venv.action_space.high.tolist() == [1.0, 1.0]
    assert training.action_scale(venv).tolist() == [10.0, 5.0]
    venv.seed(1)
    raw.seed(1)
    venv.reset()
    raw.reset()
    a = np.tile(np.array([0.5, -0.1], np.float32), (5, 1))
    o, r, _, _ = venv.step(a)
    ro, rr, _, _ = raw.step(a.astype(np.float64) * np.array([10.0, 5.0]))
    assert np.array_equal(o, ro) and np.array_equal(r, rr)
    bonus = training.alive_bonus(venv, 1.5)
    bonus.reset()
    _, rb, _, _ = bonus.step(a)
    assert np.all(rb > r.min() - 1.0)  # shifted by the bonus
    with pytest.raises(ValueError, match="no normalized_actions"):
        training.action_scale(raw)


def test_folded_model_acts_in_env_units(tmp_path):
    venv = training.normalized_actions(features.make_features_sb3_vec_env("rl_followers", 1, max_cycles=20))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=40, n_epochs=2, seed=0, device="cpu", verbose=0,
                policy_kwargs=dict(log_std_init=-1.0))
    model.learn(160)
    obs = venv.reset()
    a_norm, _ = model.predict(obs, deterministic=True)
    std_norm = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).distribution.stddev
    scale = training.action_scale(venv)
    training.fold_action_scale(model, scale)
    assert model.action_space.high.tolist() == [10.0, 5.0]
    a, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(a, np.clip(a_norm, -1, 1) * scale, rtol=1e-5, atol=1e-5)
    std = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).distribution.stddev
    np.testing.assert_allclose(std.detach().numpy(), std_norm.detach().numpy() * scale, rtol=1e-5)
    model.save(tmp_path / "m")
    again = PPO.load(tmp_path / "m", device="cpu")
    assert np.array_equal(again.predict(obs, deterministic=True)[0], a)
    with pytest.raises(ValueError, match="diagonal Gaussian"):
        sde = PPO("MlpPolicy", venv, use_sde=True, n_steps=16, batch_size=16, device="cpu")
        training.fold_action_scale(sde, scale)
