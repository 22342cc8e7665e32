"""SuperSuit's vector path into SB3 keeps working on rl_followers (default and numeric infos)."""

from __future__ import annotations

import numpy as np
import pytest

ss = pytest.importorskip("supersuit", reason='needs supersuit: pip install "rise-formation-env[test]"')
pytest.importorskip("stable_baselines3", reason='needs the extra: pip install "rise-formation-env[rl]"')

import rise_formation_env as rfe  # noqa: E402


@pytest.mark.parametrize("info_mode", ["default", "numeric"])
def test_supersuit_concat_vec_envs_sb3(info_mode):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv

    penv = rfe.parallel_env("rl_followers", info_mode=info_mode, max_cycles=8)
    venv = ss.pettingzoo_env_to_vec_env_v1(penv)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    assert isinstance(venv, VecEnv)
    n = 2 * len(penv.possible_agents)  # every (copy, follower) pair is one SB3 environment
    assert venv.num_envs == n
    obs = venv.reset()
    assert obs.shape == (n, 24)
    dones_seen = 0
    for _ in range(10):
        act = np.stack([venv.action_space.sample() for _ in range(n)])
        obs, rew, dones, infos = venv.step(act)
        assert obs.shape == (n, 24) and rew.shape == (n,) and len(infos) == n
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        dones_seen += int(dones.sum())
    assert dones_seen == n  # all truncated once at step 8 (max_cycles)
    # no seed=: SuperSuit's ConcatVecEnv has no seed() for SB3's VecEnv.seed (a SuperSuit limitation)
    if info_mode == "default":  # one short SB3 update through the wrapper chain
        model = PPO("MlpPolicy", venv, n_steps=8, batch_size=40, n_epochs=1, device="cpu")
        model.learn(16)
        assert model.num_timesteps >= 16
    venv.close()
