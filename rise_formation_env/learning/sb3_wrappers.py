"""Training-only pieces for learned followers (Stable-Baselines3; imported lazily, the ``rl`` extra).

None of these changes what a policy is evaluated on: they shape what the
learner sees while it trains.

=============================  ==================================================================
piece                          what it does (and why)
=============================  ==================================================================
:func:`alive_bonus`            a constant added to every training reward (the env's reward is
                               a negative error: without it, ending an episode early pays)
=============================  ==================================================================

Normalised actions are the env's own: the learning scenarios set ``action.normalize: true``,
so every face (and so every trainer: SB3, BenchMARL, RLlib, TorchRL) acts in ``[-1, 1]``
(:mod:`rise_formation_env.sim.action_map`). SB3's Gaussian policies start at mean 0 with a
fixed std per dimension; in the env's physical units the cruise command (5 m/s) is then several
stds away and PPO's clipped updates move the mean there slowly: measured on ``rl_followers``, a
PPO that completes 5/5 episodes at 1M agent-steps with normalised actions completes 0/5 at 1M and
2M with the raw ones and SB3's default initial std, the other hyper-parameters equal
(``configs/train/ppo_scratch.yaml``).

Example::

    from rise_formation_env.learning import features, sb3_wrappers
    venv = features.make_features_sb3_vec_env("rl_train_turns", 16)   # actions in [-1, 1]
    venv = sb3_wrappers.alive_bonus(venv, 1.0)
    model = PPO("MlpPolicy", VecNormalize(venv), ...)
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["alive_bonus", "TRAINING_WRAPPERS"]

_RL = "the training wrappers need the 'rl' extra: pip install \"rise-formation-env[rl]\""


def _vec_env_wrapper():
    try:
        from stable_baselines3.common.vec_env import VecEnvWrapper
    except ImportError:
        raise ImportError(_RL) from None
    return VecEnvWrapper


_CLASSES: dict[str, type] = {}


def _classes() -> dict[str, type]:
    if _CLASSES:
        return _CLASSES
    VecEnvWrapper = _vec_env_wrapper()

    class AliveBonus(VecEnvWrapper):
        """Adds ``bonus`` to every reward (training only; evaluation uses the Table II metrics)."""

        def __init__(self, venv: Any, bonus: float):
            super().__init__(venv)
            self.bonus = float(bonus)

        def reset(self) -> np.ndarray:
            return self.venv.reset()

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            return obs, rew + np.float32(self.bonus), done, infos

    _CLASSES.update(AliveBonus=AliveBonus)
    return _CLASSES


def alive_bonus(venv: Any, bonus: float) -> Any:
    """Wrap an SB3 ``VecEnv``: ``reward + bonus`` at every step (training only)."""
    return _classes()["AliveBonus"](venv, bonus)


#: named training-time wrappers (for a recipe's ``reward:`` / ``wrappers:`` keys).
TRAINING_WRAPPERS = {"alive_bonus": alive_bonus}
