"""The wiring the faces over the simulator core share.

:class:`CoreFace` builds a face's :class:`~rise_formation_env.sim.core.FormationCore` from its
scenario and derives what every face exposes the same way: the robots and agents, the observation
layout, the time steps, one agent's observation and action ``Box`` (``observation_space(agent)``,
``action_space(agent)``), the built-in reference policy of the robots that are not agents
(:class:`~rise_formation_env.envs.builtin_policy.BuiltinPolicyMixin`) and the info builder
(:mod:`rise_formation_env.envs.infos`). The PettingZoo ``ParallelEnv`` and the batched vector env
are such faces.

:class:`TrailRendering` is the rendering of the faces that draw the formation (the ParallelEnv and
the single-agent Gymnasium env): the ``render_mode`` check, one frame per control sample
(``metadata["render_fps"]``), the trails of the robots and the reference, ``render()`` and ``close()``;
copies and pickles leave the renderer behind (the next ``render()`` makes a new one).
"""

from __future__ import annotations

from collections import deque

import numpy as np
from gymnasium import spaces

from ..sim.config import ScenarioConfig
from ..sim.core import FormationCore
from .builtin_policy import BuiltinPolicyMixin
from .infos import InfoBuilder

__all__ = ["CoreFace", "TrailRendering", "TRAIL_LENGTH"]

#: Control samples of the trails a rendered frame draws behind the robots and the reference.
TRAIL_LENGTH = 400


class CoreFace(BuiltinPolicyMixin):
    """A face over one :class:`~rise_formation_env.sim.core.FormationCore` (see the module docstring).

    :meth:`_wire_core` sets ``config``, ``core``, ``graph``, ``robots``, ``possible_agents``,
    ``observation_layout``, ``observation_fields``, ``dt_control``, ``dt``, ``observation_spaces``
    and ``action_spaces`` (one agent's spaces, the same objects for every agent), and the built-in
    policy's and the info builder's state.
    """

    def _wire_core(self, config: ScenarioConfig, num_envs: int,
                   backend: str | None) -> tuple[FormationCore, spaces.Box, spaces.Box]:
        """Build the core of ``config`` (``num_envs`` environments) and the face's attributes over it;
        returns the core and one agent's observation and action spaces."""
        self.config = config
        self.core = core = FormationCore(config, num_envs=num_envs, backend=backend)
        self.graph = core.graph
        self.robots: tuple[str, ...] = core.names
        self.possible_agents: list[str] = [self.robots[k] for k in core.controlled]
        self.observation_layout = core.observation_layout()  # + k_nearest channels if enabled
        self.observation_fields = core.obs_fields
        self.dt_control = core.dt_control
        self.dt = core.dt
        obs_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), np.float64)
        #: agent action <-> physical command (action.normalize: Box(-1, 1); sim/action_map.py)
        self.action_map = core.action_map
        hi = self.action_map.space_high
        act_space = spaces.Box(-hi, hi, (2,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        # robot indices of the agents and of the built-in robots; the root's position among the agents
        self._ctrl = np.asarray(core.controlled, dtype=np.int64)
        self._ctrl_all = len(self._ctrl) == core.n_robots
        self._builtin_idx = np.asarray(core.uncontrolled, dtype=np.int64)
        self._builtin_robots = tuple(self.robots[k] for k in self._builtin_idx)
        self._builtin = None
        self._root_pos = self.possible_agents.index(self.robots[0]) if self.robots[0] in self.possible_agents else -1
        self._info_builder = InfoBuilder(core, self._ctrl, self._root_pos, config.info.mode)
        return core, obs_space, act_space

    # -- spaces -----------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """Observation space of one agent (flat ``Box``, layout ``observation_layout``)."""
        self._check_agent_name(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        """Action space of one agent (wheel torques, or ``(v_c, omega_c)`` in velocity mode)."""
        self._check_agent_name(agent)
        return self.action_spaces[agent]

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self.observation_spaces:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")


class TrailRendering:
    """Rendering of a face that draws the formation (see the module docstring).

    The face calls :meth:`_check_render_mode` first (a bad mode fails before any work),
    :meth:`_start_rendering` once its core exists, :meth:`_record_trail` after every reset
    and step; :meth:`_rendered_core` is the core drawn (``self.core`` unless overridden).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1000.0}
    _renderer = None

    def _check_render_mode(self, render_mode: str | None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: one of {self.metadata['render_modes'] + [None]}, got {render_mode!r}")
        self.render_mode = render_mode

    def _start_rendering(self, dt_control: float) -> None:
        # one rendered frame per control sample: render_fps = 1 / (dt * physics_steps_per_action)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / dt_control}
        self._renderer = None
        self._trails: deque = deque(maxlen=TRAIL_LENGTH)
        self._ref_trail: deque = deque(maxlen=TRAIL_LENGTH)

    def _rendered_core(self) -> FormationCore:
        return self.core

    def _record_trail(self) -> None:
        if self.render_mode is not None:
            core = self._rendered_core()
            self._trails.append(core.q[0, :, :2].copy())
            self._ref_trail.append(core.ref_pose[0, :2].copy())

    def _clear_trails(self) -> None:
        """Forget the trails (a new episode) and record its first sample."""
        self._trails.clear()
        self._ref_trail.clear()
        self._record_trail()

    def render(self):
        """``rgb_array``: the ``(480, 640, 3)`` uint8 frame of the whole formation; ``human``: a window."""
        from .frame_renderer import render_frame

        self._renderer, frame = render_frame(self.render_mode, self._renderer, self._rendered_core(), self._trails,
                                             self._ref_trail)
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- copies and pickles ----------------------------------------------------
    def __getstate__(self) -> dict:
        """Everything but the renderer (a matplotlib figure: not copyable, recreated by the next
        :meth:`render`); the built-in policy and the core copy bit for bit."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
