"""The Stable-Baselines3 ``VecEnv`` over the batched env: every (environment, agent) pair is one SB3
environment (parameter sharing).

``make_sb3_vec_env(scenario, num_envs)`` (also ``rise_formation_env.vector.make_sb3_vec_env``). The
class, ``FormationSB3VecEnv``, is built on first use so that SB3 stays optional; instances pickle.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..sim.config import ScenarioConfig
from ..sim.rng import check_seed
from .parallel_env import real_array
from .vector_env import FormationVectorEnv

__all__ = ["make_sb3_vec_env", "RL_HINT"]  # and FormationSB3VecEnv, built on first use (module __getattr__)

#: How to install what the SB3 adapter needs.
RL_HINT = 'pip install "rise-formation-env[rl]"'


def _sb3_vec_env_base():
    try:
        from stable_baselines3.common.vec_env import VecEnv
    except ImportError as exc:
        raise ImportError(f"the SB3 adapter needs stable-baselines3 and torch: {RL_HINT} ({exc})") from None
    return VecEnv


class _SubEnv:
    """What ``get_attr``/``env_method`` see of one (environment, agent) pair."""

    def __init__(self, venv: FormationVectorEnv, env_index: int, agent_index: int):
        self.env_index = env_index
        self.agent_index = agent_index
        self.agent = venv.agents[agent_index]
        self.observation_space = venv.single_observation_space
        self.action_space = venv.single_action_space
        self.render_mode = None


_SB3_CLASS = None


def _sb3_class():
    global _SB3_CLASS
    if _SB3_CLASS is not None:
        return _SB3_CLASS
    VecEnv = _sb3_vec_env_base()

    class FormationSB3VecEnv(VecEnv):
        """Stable-Baselines3 ``VecEnv`` over a :class:`FormationVectorEnv` (parameter sharing).

        Every (environment ``e``, agent ``a``) pair is SB3 environment
        ``i = e * n_agents + a``; ``num_envs = E * n_agents``. Observations are
        ``(num_envs, obs_dim)`` float64, actions ``(num_envs, 2)``. Auto-reset as
        SB3 expects: when an episode ends (all agents of that environment at
        once), ``infos[i]["terminal_observation"]`` is the final observation and
        the returned one starts the next episode; ``infos[i]["TimeLimit.truncated"]``
        is True for a time-limit end (not for a termination).

        ``seed(s)`` makes the next ``reset()`` give environment ``e`` the seed
        ``s + e`` (as ``FormationVectorEnv.reset(seed=s)``). ``get_attr``,
        ``set_attr`` and ``env_method`` resolve a name first on the pair
        (``env_index``, ``agent_index``, ``agent``, spaces, ``render_mode``) and
        otherwise on the shared batched env (``venv``), whose attributes and
        methods are common to all pairs: a method of the batched env is called
        once and its result repeated for each index.
        """

        def __init__(self, venv: FormationVectorEnv):
            self.venv = venv
            E, A = venv.num_envs, venv.n_agents
            self._subs = [_SubEnv(venv, e, a) for e in range(E) for a in range(A)]
            super().__init__(E * A, venv.single_observation_space, venv.single_action_space)
            self._actions: np.ndarray | None = None
            self._batch_seed: int | None = None

        # -- core API
        def seed(self, seed: int | None = None) -> list[int | None]:
            seed = check_seed(seed)
            self._batch_seed = seed
            A = self.venv.n_agents
            return [None if seed is None else seed + i // A for i in range(self.num_envs)]

        def reset(self) -> np.ndarray:
            seed = self._batch_seed
            if seed is None and any(s is not None for s in self._seeds):  # base-class seed() or set directly
                seed = [self._seeds[e * self.venv.n_agents] for e in range(self.venv.num_envs)]
            obs, _ = self.venv.reset(seed=seed)
            self._batch_seed = None
            self._reset_seeds()
            self._reset_options()
            self.reset_infos = [{} for _ in range(self.num_envs)]
            return obs.reshape(self.num_envs, -1)

        def step_async(self, actions: np.ndarray) -> None:
            arr = real_array(actions, "actions")
            n = self.num_envs
            if arr.shape not in ((n, 2), (n * 2,)):
                raise ValueError(
                    f"actions: shape (num_envs, 2) = ({n}, 2) for {self.venv.num_envs} environments x "
                    f"{self.venv.n_agents} agents, got {arr.shape}"
                )
            self._actions = arr.reshape(self.venv.num_envs, self.venv.n_agents, 2)

        def step_wait(self):
            v = self.venv
            obs, rew, term, trunc, infos = v.step(self._actions)
            n = self.num_envs
            dones = (term | trunc).reshape(n)
            tl = (trunc & ~term).reshape(n)
            out_infos = [{"TimeLimit.truncated": False} for _ in range(n)]
            if dones.any():
                fobs = infos["final_obs"].reshape(n, -1)
                for i in np.flatnonzero(dones):
                    out_infos[i]["terminal_observation"] = fobs[i].copy()
                    out_infos[i]["TimeLimit.truncated"] = bool(tl[i])
            return obs.reshape(n, -1), rew.reshape(n).astype(np.float32), dones, out_infos

        def close(self) -> None:
            self.venv.close()

        # -- attributes and methods
        def _indices(self, indices) -> list[int]:
            if indices is None:
                return list(range(self.num_envs))
            if isinstance(indices, (int, np.integer)):
                return [int(indices)]
            return [int(i) for i in indices]

        def get_attr(self, attr_name: str, indices=None) -> list[Any]:
            idx = self._indices(indices)
            if hasattr(self._subs[0], attr_name):
                return [getattr(self._subs[i], attr_name) for i in idx]
            value = getattr(self.venv, attr_name)  # AttributeError if neither has it
            return [value for _ in idx]

        def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
            idx = self._indices(indices)
            if hasattr(self._subs[0], attr_name):
                for i in idx:
                    setattr(self._subs[i], attr_name, value)
                return
            if len(idx) != self.num_envs:
                raise ValueError(
                    f"set_attr({attr_name!r}): an attribute of the shared batched env can only be set for all "
                    f"{self.num_envs} sub-environments at once (indices=None)"
                )
            setattr(self.venv, attr_name, value)

        def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
            idx = self._indices(indices)
            if hasattr(self._subs[0], method_name):
                return [getattr(self._subs[i], method_name)(*method_args, **method_kwargs) for i in idx]
            result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
            return [result for _ in idx]

        def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
            return [False for _ in self._indices(indices)]

        def get_images(self):
            raise NotImplementedError("FormationSB3VecEnv does not render; use parallel_env(render_mode=...)")

    # a module-level name, the public one (rise_formation_env.vector.FormationSB3VecEnv, resolved by
    # that module's __getattr__ as by this one's), so that instances pickle; the class is built on first use
    # so that SB3 stays optional
    FormationSB3VecEnv.__module__ = "rise_formation_env.envs.vector"
    FormationSB3VecEnv.__qualname__ = "FormationSB3VecEnv"
    _SB3_CLASS = FormationSB3VecEnv
    return FormationSB3VecEnv


def __getattr__(name: str):
    if name == "FormationSB3VecEnv":  # built lazily: importing vector does not import SB3
        return _sb3_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_sb3_vec_env(scenario: str | ScenarioConfig | dict = "paper_scenario1", num_envs: int = 1,
                     **overrides: Any):
    """A Stable-Baselines3 ``VecEnv`` of ``num_envs * n_agents`` (environment, agent) pairs.

    Built on :class:`FormationVectorEnv` (not SuperSuit); every agent's
    transitions feed one shared policy. Needs ``stable-baselines3``
    (``pip install "rise-formation-env[rl]"``).
    """
    cls = _sb3_class()
    return cls(FormationVectorEnv(scenario, num_envs, **overrides))
