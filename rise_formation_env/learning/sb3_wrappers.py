"""Training-only pieces for learned followers (Stable-Baselines3; imported lazily, the ``rl`` extra).

None of these changes what a policy is evaluated on: they shape what the
learner sees while it trains, and :func:`fold_action_scale` turns the result
back into a model that acts in the env's own units, so that
:class:`~rise_formation_env.learning.model_folders.SB3Policy` (and a model folder's
``load_policy``) evaluates it unchanged.

=============================  ==================================================================
piece                          what it does (and why)
=============================  ==================================================================
:func:`normalized_actions`     the agent acts in ``[-1, 1]^2``, scaled to the env's
                               ``[-v_max, v_max] x [-omega_max, omega_max]`` (or ``tau_max``).
                               SB3's Gaussian policies start at mean 0 with a fixed std per
                               dimension; in the env's units the cruise command (5 m/s) is
                               then several stds away and PPO's clipped updates move the
                               mean there slowly: measured on rl_followers, a PPO that
                               completes 5/5 episodes at 1M agent-steps with scaled actions
                               completes 0/5 at 1M and 2M with the raw ones and SB3's
                               default initial std (it diverges at the turn or collides),
                               the other hyper-parameters equal
:func:`fold_action_scale`      after training: multiply the policy's last layer (and shift
                               its log-std) by the scale, set the model's action space to the
                               env's; the model then acts in the env's units: the scaled
                               actions of the normalised one, equal to float rounding
:func:`alive_bonus`            a constant added to every training reward (the env's reward is
                               a negative error: without it, ending an episode early pays)
=============================  ==================================================================

Example::

    from rise_formation_env.learning import features, sb3_wrappers
    venv = features.make_features_sb3_vec_env("rl_train_turns", 16)
    venv = sb3_wrappers.alive_bonus(sb3_wrappers.normalized_actions(venv), 1.0)
    model = PPO("MlpPolicy", VecNormalize(venv), ...)
    model.learn(...)
    sb3_wrappers.fold_action_scale(model, sb3_wrappers.action_scale(venv))
    model.save("model")           # acts in (m/s, rad/s): SB3Policy evaluates it as is
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["action_scale", "normalized_actions", "fold_action_scale", "alive_bonus", "TRAINING_WRAPPERS"]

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
    from gymnasium import spaces

    class NormalizedActions(VecEnvWrapper):
        """Actions in ``[-1, 1]^A`` -> ``scale * a`` in the wrapped env (a symmetric ``Box``).

        ``original_action_space`` is the wrapped env's; ``scale`` its ``high``.
        """

        def __init__(self, venv: Any):
            box = venv.action_space
            if not np.allclose(box.low, -box.high):
                raise ValueError(f"normalized_actions: a symmetric Box action space, got {box}")
            self.scale = np.asarray(box.high, dtype=np.float64)
            self.original_action_space = box
            super().__init__(venv, action_space=spaces.Box(-1.0, 1.0, box.shape, np.float32))

        def reset(self) -> np.ndarray:
            return self.venv.reset()

        def step_async(self, actions: np.ndarray) -> None:
            self.venv.step_async(np.asarray(actions, dtype=np.float64) * self.scale)

        def step_wait(self):
            return self.venv.step_wait()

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

    _CLASSES.update(NormalizedActions=NormalizedActions, AliveBonus=AliveBonus)
    return _CLASSES


def normalized_actions(venv: Any) -> Any:
    """Wrap an SB3 ``VecEnv`` so that the agent acts in ``[-1, 1]`` (see the module docstring)."""
    return _classes()["NormalizedActions"](venv)


def alive_bonus(venv: Any, bonus: float) -> Any:
    """Wrap an SB3 ``VecEnv``: ``reward + bonus`` at every step (training only)."""
    return _classes()["AliveBonus"](venv, bonus)


def action_scale(venv: Any) -> np.ndarray:
    """The ``scale`` of the :func:`normalized_actions` wrapper inside ``venv`` (searched through wrappers)."""
    v = venv
    while v is not None:
        if isinstance(v, _classes()["NormalizedActions"]):
            return v.scale
        v = getattr(v, "venv", None)
    raise ValueError("action_scale: no normalized_actions wrapper in this VecEnv")


def _original_space(venv_or_scale: Any):
    from gymnasium import spaces

    scale = np.asarray(venv_or_scale, dtype=np.float64)
    return scale, spaces.Box(-scale.astype(np.float32), scale.astype(np.float32), scale.shape, np.float32)


def fold_action_scale(model: Any, scale: np.ndarray) -> Any:
    """Make a model trained on :func:`normalized_actions` act in the env's units, in place.

    For an SB3 on-policy model with a diagonal Gaussian (PPO/A2C ``MlpPolicy``):
    the rows of ``action_net`` are multiplied by ``scale``, ``log_std`` is shifted
    by ``log(scale)``, and the model's and policy's action spaces become
    ``Box(-scale, scale)``. The deterministic action (mean clipped to the box)
    and the action distribution are then those of the normalised model times
    ``scale``.

    Args:
        model: the trained model.
        scale: ``(A,)`` the wrapper's scale (:func:`action_scale`).

    Returns:
        ``model``.
    """
    import torch

    scale, box = _original_space(scale)
    pol = model.policy
    gaussian = hasattr(pol, "action_net") and hasattr(pol, "log_std")
    if getattr(pol, "squash_output", False) or getattr(pol, "use_sde", False) or not gaussian:
        raise ValueError("fold_action_scale: an on-policy MlpPolicy with a diagonal Gaussian (PPO/A2C, no gSDE); "
                         "SAC/TD3 and gSDE already act in the env's Box")
    s = torch.as_tensor(scale, dtype=pol.action_net.weight.dtype)
    with torch.no_grad():
        pol.action_net.weight.mul_(s[:, None])
        pol.action_net.bias.mul_(s)
        pol.log_std.add_(torch.log(s))
    pol.action_space = box
    model.action_space = box
    return model


#: named training-time wrappers (for a recipe's ``reward:`` / ``wrappers:`` keys).
TRAINING_WRAPPERS = {"normalized_actions": normalized_actions, "alive_bonus": alive_bonus}
