"""An SB3 model as a rise-formation-env policy, so that ``evaluate`` scores it like
the paper's controllers (Table II metrics).

The policy has the reference policies' interface: ``reset(seed)``,
``act(obs_dict) -> actions_dict`` and the batched ``reset_batch`` /
``act_batch(obs (E, K, D)) -> (E, K, 2)``, with one shared network for all
agents (parameter sharing, as trained by ``make_sb3_vec_env``).
"""

from __future__ import annotations

from typing import Any

import numpy as np


class SB3Policy:
    """Wrap a trained SB3 model (and optional ``VecNormalize`` statistics).

    Args:
        model: a Stable-Baselines3 model (``PPO``, ``SAC``, ...).
        env: the env the policy acts in (ParallelEnv or batched env); its
            ``possible_agents``/``agents`` are the robots it drives.
        obs_normalizer: the ``VecNormalize`` used in training, or ``None``.
        deterministic: use the mean action.
    """

    variant = "sb3"

    def __init__(self, model: Any, env: Any, obs_normalizer: Any = None, deterministic: bool = True):
        self.model = model
        self.agents = list(getattr(env, "possible_agents", None) or env.agents)
        self.normalizer = obs_normalizer
        self.deterministic = deterministic

    def reset(self, seed: int | None = None) -> None:
        """Stateless policy: nothing to reset."""

    def reset_batch(self, mask: np.ndarray | None = None, seeds: Any = None, num_envs: int | None = None) -> None:
        """Stateless policy: nothing to reset."""

    def _predict(self, flat: np.ndarray) -> np.ndarray:
        if self.normalizer is not None:
            flat = self.normalizer.normalize_obs(flat)
        act, _ = self.model.predict(flat, deterministic=self.deterministic)
        return np.asarray(act, dtype=np.float32)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """``(E, K, D)`` observations -> ``(E, K, 2)`` actions."""
        E, K, D = obs.shape
        return self._predict(obs.reshape(E * K, D)).reshape(E, K, -1)

    def act(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        names = [a for a in self.agents if a in observations]
        if not names:
            return {}
        acts = self._predict(np.stack([observations[a] for a in names]))
        return {a: acts[k] for k, a in enumerate(names)}
