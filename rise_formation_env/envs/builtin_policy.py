"""The built-in reference policy of a face: it drives the robots that are not agents.

A scenario may hand out only some robots (``controlled:``; the leader in
``rl_followers``, every robot but one in the single-agent env). The others are
driven by the scenario's reference controller (``config.controller``), in
batched form (``act_batch``) on their own observations. Its random draws (the
NN input weights) are seeded, episode by episode, by the environment's episode
key, so they continue the env's seeded stream through unseeded and partial
resets, in copies and pickles too. The ParallelEnv and the batched env share
this code through :class:`BuiltinPolicyMixin`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BuiltinPolicyMixin"]


class BuiltinPolicyMixin:
    """Built-in policy handling of a face.

    The face sets ``config``, ``core``, ``_builtin_robots`` (names of the robots
    that are not agents), ``_builtin_idx`` (their robot indices, ``(K,)``) and
    ``_builtin = None`` (the policy, made on first use).
    """

    _builtin = None

    @property
    def builtin_robots(self) -> tuple[str, ...]:
        """Names of the robots that are not agents (driven by the built-in policy), in robot order."""
        return self._builtin_robots

    def builtin_policy(self):
        """The reference controller (the scenario's ``controller:``) driving :attr:`builtin_robots`,
        made on first use; ``None`` when every robot is an agent."""
        return self._builtin_policy() if self._builtin_robots else None

    def _builtin_policy(self):
        """The reference controller driving :attr:`_builtin_robots` (made on first use)."""
        if self._builtin is None:
            try:
                from .. import controllers
            except ImportError as exc:  # pragma: no cover - controllers ship with the package
                raise RuntimeError(
                    f"robots {list(self._builtin_robots)} are not controlled (config 'controlled') and must be driven "
                    f"by the reference controller, but rise_formation_env.controllers is unavailable: {exc}"
                ) from None
            c = self.config.controller
            # physical commands: they go straight to the core, whatever the agents' action space
            self._builtin = controllers.make(c.name, self, variant=c.variant, robots=self._builtin_robots,
                                             physical_actions=True, **c.params)
        return self._builtin

    def _reset_builtin(self, mask: np.ndarray, num_envs: int | None = None) -> None:
        """Reset the built-in policy for the environments of ``mask`` (just reset) with their
        episode keys, so that its draws follow the env's seeded stream; nothing without one."""
        if self._builtin_robots:
            keys = [int(k) for k in self.core.keys[np.asarray(mask, dtype=bool)]]
            self._builtin_policy().reset_batch(mask, keys, num_envs=num_envs)

    def _builtin_actions(self, full: np.ndarray, obs_full: np.ndarray) -> None:
        """Write the built-in policy's actions into ``full`` ``(E, N, 2)`` from the last
        observation of all robots ``obs_full`` ``(E, N, obs_dim)``."""
        if self._builtin_robots:
            idx = self._builtin_idx
            full[:, idx] = self._builtin_policy().act_batch(obs_full[:, idx])
