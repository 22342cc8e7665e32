"""The single-agent Gymnasium env: one robot learns, every other robot follows the scenario's
reference controller.

``make_single_agent_env(scenario, agent="F1")`` (also ``rise_formation_env.make_single_agent_env``
and ``rise_formation_env.vector.make_single_agent_env``); registered with Gymnasium as
``rise_formation_env.SINGLE_AGENT_ENV_ID``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..sim.config import ScenarioConfig, load_scenario
from ..sim.rng import check_seed
from .face import TrailRendering
from .infos import AGENT_INFO_KEYS, ENV_INFO_KEYS
from .parallel_env import validate_action
from .vector_env import FormationVectorEnv

__all__ = ["SingleAgentFormationEnv", "make_single_agent_env"]


def _gym_env_base():
    import gymnasium

    return gymnasium.Env


class SingleAgentFormationEnv(TrailRendering, _gym_env_base()):
    """One robot learns; every other robot follows the scenario's reference controller.

    A Gymnasium env over a one-environment :class:`FormationVectorEnv` whose
    ``controlled`` list is ``[agent]`` (auto-reset disabled: call ``reset()``
    after an episode ends). Observation, action, reward and info are those of
    ``agent`` in the ParallelEnv (info values as Python scalars / small arrays).
    The other robots are driven by ``config.controller`` (e.g.
    ``**{"controller.variant": "stabilised"}`` for the stabilised NN/RISE).

    Args:
        scenario: as for :func:`rise_formation_env.parallel_env`.
        agent: the learning robot (default ``"F1"``).
        render_mode: ``None``, ``"rgb_array"`` (frames for Gymnasium's ``RecordVideo``) or
            ``"human"``; ``metadata["render_fps"]`` is one frame per control sample,
            ``1 / (dt * physics_steps_per_action)``.
        backend, **overrides: as for :class:`FormationVectorEnv`.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1000.0}

    def __init__(self, scenario: str | ScenarioConfig | dict = "paper_scenario1", agent: str = "F1",
                 render_mode: str | None = None, backend: str | None = None, **overrides: Any):
        self._check_render_mode(render_mode)
        cfg = load_scenario(scenario, **overrides)
        from ..sim.formation import build_graph

        names = build_graph(cfg.formation).names
        if agent not in names:
            raise ValueError(f"agent: one of the robots {list(names)}, got {agent!r}")
        cfg = load_scenario(cfg, controlled=[agent])
        self.venv = FormationVectorEnv(cfg, 1, backend=backend, autoreset_mode="disabled")
        self.agent = agent
        self.config = self.venv.config
        self.observation_layout = self.venv.observation_layout
        self.observation_space = self.venv.single_observation_space
        self.action_space = self.venv.single_action_space
        self.action_map = self.venv.action_map
        self._start_rendering(self.venv.dt_control)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = check_seed(seed)
        super().reset(seed=seed)
        obs, infos = self.venv.reset(seed=None if seed is None else [seed])
        self._clear_trails()
        if self.render_mode == "human":
            self.render()
        return obs[0, 0].copy(), self._info(infos)

    def step(self, action):
        if self.venv.needs_reset[0]:
            raise RuntimeError("step() called after the episode ended (terminated or truncated); call env.reset()")
        a = validate_action(self.agent, action)[None, None]
        obs, rew, term, trunc, infos = self.venv.step(a)
        self._record_trail()
        if self.render_mode == "human":
            self.render()
        return obs[0, 0].copy(), float(rew[0, 0]), bool(term[0, 0]), bool(trunc[0, 0]), self._info(infos)

    def _rendered_core(self):
        return self.venv.core

    def _info(self, infos: dict) -> dict:
        out = {}
        for k in AGENT_INFO_KEYS:
            v = infos[k][0, 0]
            out[k] = v.copy() if isinstance(v, np.ndarray) and v.ndim else v.item()
        for k in ENV_INFO_KEYS:
            out[k] = infos[k][0].item()
        if out["divergence_time"] != out["divergence_time"]:
            out["divergence_time"] = None
        out["divergence_cause"] = str(out["divergence_cause"])
        return out

    def close(self) -> None:
        super().close()  # the renderer (face.TrailRendering)
        self.venv.close()


def make_single_agent_env(scenario: str | ScenarioConfig | dict = "paper_scenario1", agent: str = "F1",
                          **overrides: Any) -> SingleAgentFormationEnv:
    """The single-agent Gymnasium env (see :class:`SingleAgentFormationEnv`)."""
    return SingleAgentFormationEnv(scenario, agent=agent, **overrides)
