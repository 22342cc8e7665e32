"""PettingZoo faces of the formation simulator.

=====================  ==========================================================
Import                 ``from rise_formation_env import parallel_env, env``
Agents                 the robots: ``L, F1 .. F5`` in the paper wedge (Fig. 4)
Parallel API           yes (``parallel_env``; ``env`` is the AEC version)
Action space           ``Box(-tau_max, tau_max, (2,), float32)``: wheel torques
                       ``(tau_R, tau_L)`` in N m; ``action_mode="velocity"``:
                       ``(v_c, omega_c)`` in ``[-v_max, v_max] x [-omega_max, omega_max]``
Observation space      ``Box(-inf, inf, (24,), float64)``, named fields in
                       ``env.observation_layout`` (see :class:`FormationParallelEnv`)
State space            ``Box(-inf, inf, (5 N + 4,), float64)``
=====================  ==========================================================
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .config import ScenarioConfig, load_scenario
from .core import OBS_DIM, OBSERVATION_FIELDS, FormationCore, observation_layout
from .rng import check_seed

__all__ = ["FormationParallelEnv", "raw_env", "parallel_env", "env", "validate_action", "real_array"]


def _has_bool(value: Any) -> bool:
    """Whether a (nested) list/tuple holds a bool anywhere (``np.asarray`` would turn it into a number)."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, (bool, np.bool_)):
            return True
        if isinstance(v, (list, tuple)):
            stack.extend(v)
        elif isinstance(v, np.ndarray) and v.dtype.kind in "bO":
            return True
    return False


def real_array(value: Any, what: str) -> np.ndarray:
    """``value`` as an array of real numbers, or a ``TypeError``/``ValueError`` naming ``what``.

    An ``ndarray`` must have a floating dtype (float32 or float64); another
    array-like (list, tuple, scalar) must hold real numbers and no bool
    anywhere (``[1.0, True]`` is refused, not read as ``[1.0, 1.0]``). A
    masked array is refused if any entry is masked (the simulator has no use
    for a masked value), else read as its data; other ``ndarray`` subclasses
    are read as plain arrays. Shape and finiteness are the caller's checks
    (:func:`validate_action`, ``vector.validate_batch_actions``).
    """
    if isinstance(value, np.ndarray):
        if type(value) is not np.ndarray:
            if isinstance(value, np.ma.MaskedArray):
                if np.ma.getmaskarray(value).any():
                    raise ValueError(f"{what}: masked entries are not allowed (fill them first), got {value!r}")
                value = value.data
            value = np.asarray(value)
        if value.dtype.kind != "f":
            raise TypeError(f"{what}: dtype must be floating (float32 or float64), got {value.dtype}")
        return value
    if _has_bool(value):
        raise TypeError(f"{what}: real numbers (not bools) are required, got {value!r}")
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged nesting, objects numpy cannot convert
        raise TypeError(f"{what}: not an array of real numbers ({exc})") from None
    if arr.dtype.kind not in "fi":
        raise TypeError(f"{what}: real numbers (not bools) are required, got {value!r}")
    return arr


def validate_action(agent: str, action: Any) -> np.ndarray:
    """Check one agent's action: shape ``(2,)``, real floating dtype, finite.

    Raises ``ValueError``/``TypeError`` naming the agent and what is allowed.
    """
    what = f"action of agent {agent!r}"
    arr = real_array(action, what)
    if arr.shape != (2,):
        raise ValueError(f"{what}: shape must be (2,), got {arr.shape}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: must be finite, got {arr.tolist()}")
    return arr


class FormationParallelEnv(ParallelEnv):
    """Leader-follower formation of differential-drive robots (Dierks & Jagannathan 2009).

    **Plant.** ``N+1`` robots with front-point kinematics (2) and torque-level
    dynamics (3): inertia ``Mbar``, Coriolis ``Vm``, Table I friction, bounded
    disturbances and sensor noise (MODEL.md), integrated with RK4 at ``dt``
    (1 ms) with zero-order-hold inputs. The formation leader (the root of the
    formation tree) tracks a virtual reference robot (4), (32); every follower
    keeps a separation ``L_ijd`` and bearing ``Psi_ijd`` to its leader (1), (5)-(7).

    **Agents.** The robots named in ``controlled`` (default: all), in the
    formation's topological order (root first). Other robots are driven by the
    built-in reference policy ``config.controller`` on their own observations.

    **Action space.** ``action_mode="torque"``: wheel torques ``(tau_R, tau_L)``,
    N m, ``Box(-tau_max, tau_max, (2,), float32)`` (``robot.tau_max``, 300 N m by
    default: see :class:`~rise_formation_env.config.RobotConfig`). ``action_mode="velocity"``: commanded ``(v_c, omega_c)`` tracked
    by a PI inner loop. Finite out-of-bounds actions are clipped to the box;
    wrong shapes, non-floating dtypes and NaN/inf raise an error naming the agent.

    **Observation space.** ``Box(-inf, inf, (24,), float64)``; read fields by
    name: ``obs[env.observation_layout["separation"]]``.

    ======================  ====  =============  ==============================================
    field                   size  unit           content
    ======================  ====  =============  ==============================================
    separation              1     m              noisy ``L_ij`` to own leader (0 for the root)
    bearing                 1     rad            noisy ``Psi_ij`` to own leader
    separation_d            1     m              desired ``L_ijd``
    bearing_d               1     rad            desired ``Psi_ijd``
    v, omega                1+1   m/s, rad/s     own velocities (noisy)
    theta                   1     rad            own heading, wrapped
    leader_v, leader_omega  1+1   m/s, rad/s     leader's broadcast velocities (Remark 3)
    leader_theta            1     rad            leader's heading
    leader_tau              2     N m            leader's last wheel torques (one sample late)
    obstacle_distance       1     m              ``s_j`` to the nearest obstacle edge
    obstacle_angle          1     rad            ``theta_js`` relative to own heading
    ref_error               3     m, m, rad      root: ``e_i`` of (32); followers: 0
    ref_velocity            2     m/s, rad/s     virtual reference ``(v_r, omega_r)``
    ref_acceleration        2                    ``(v_r', omega_r')``
    ref_jerk                2                    ``(v_r'', omega_r'')``
    is_root                 1                    1 for the formation leader
    ======================  ====  =============  ==============================================

    **Rewards.** ``-w_f * formation_error - w_e * ||tau||^2/tau_max^2 - w_c * collided``
    with weights from ``config.reward``; the terms are in ``infos[agent]``
    (``reward_formation``, ``reward_effort``, ``reward_collision``).
    Followers' formation error is ``|L_d - L| + |wrap(Psi_d - Psi)|`` from the
    true geometry; the root's is its distance and heading error to the reference.

    **Starting state.** The desired formation with every follower's front point
    offset uniformly within ``init.offset`` (0.2 m), zero heading error, all
    robots moving at ``v_r`` (MODEL.md, Scenario I).

    **Episode end.** Termination (all agents at once) on a collision
    (``termination.on_collision``) or on divergence: a non-finite state,
    ``|v| > max_speed``, ``|omega| > max_omega`` or a formation error above
    ``max_error_factor * L_d``; ``infos[agent]["diverged"]`` and
    ``["divergence_cause"]``, ``["divergence_time"]`` say so and the
    observation is never NaN. Truncation after ``max_cycles`` steps.

    **Infos.** ``separation_error`` (m), ``bearing_error`` (rad) (true
    ``L_d - L``, ``wrap(Psi_d - Psi)``), ``ref_error``, ``pose``, ``velocity``,
    ``tau``, ``clearance`` (m, to obstacles and robots), ``collision``,
    ``saturated``, ``diverged``, the reward terms and ``t`` (s).

    **Arguments.** ``scenario`` (name, path, mapping or ``ScenarioConfig``),
    ``render_mode`` (``None``, ``"human"``, ``"rgb_array"``), ``backend``
    (``"numba"``: the fused compiled step, the default when numba imports;
    ``"numpy"``: the readable reference; see :mod:`rise_formation_env.core`), and overrides:
    ``noise``, ``disturbance``, ``friction`` (bools), ``dt``, ``max_cycles``,
    ``action_mode`` or any field by dotted name, e.g.
    ``parallel_env("paper_scenario1", **{"formation.separation": 1.5})``.

    Example::

        import rise_formation_env as rfe
        env = rfe.parallel_env("paper_scenario1", max_cycles=1000)
        obs, infos = env.reset(seed=0)
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            obs, rewards, terms, truncs, infos = env.step(actions)
    """

    metadata = {
        "name": "rise_formation_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 30,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | ScenarioConfig | dict = "paper_scenario1",
        render_mode: str | None = None,
        backend: str | None = None,
        **overrides: Any,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: one of {self.metadata['render_modes'] + [None]}, got {render_mode!r}")
        self.config: ScenarioConfig = load_scenario(scenario, **overrides)
        self.render_mode = render_mode
        self.core = FormationCore(self.config, num_envs=1, backend=backend)
        self.graph = self.core.graph
        self.robots: tuple[str, ...] = self.core.names
        self.possible_agents = [self.robots[k] for k in self.core.controlled]
        self.agents: list[str] = []
        self._agent_index = {a: int(k) for a, k in zip(self.possible_agents, self.core.controlled)}
        self.observation_layout = observation_layout()
        self.observation_fields = OBSERVATION_FIELDS
        self.dt_control = self.core.dt_control
        self.dt = self.core.dt
        obs_space = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)
        hi = self.core.action_high.astype(np.float32)
        act_space = spaces.Box(-hi, hi, (2,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {a: act_space for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (self.core.state_dim,), np.float64)
        self._builtin = None
        self._builtin_robots = tuple(self.robots[k] for k in self.core.uncontrolled)
        self._reset_called = False
        self._renderer = None
        self._trails: deque = deque(maxlen=400)
        self._ref_trail: deque = deque(maxlen=400)
        self._actions = np.zeros((1, self.core.n_robots, 2))
        # step() fast path: robot indices of the agents / built-in robots, the live set
        self._ctrl = np.asarray(self.core.controlled, dtype=np.int64)
        self._ctrl_all = len(self._ctrl) == self.core.n_robots
        self._root_pos = self.possible_agents.index(self.robots[0]) if self.robots[0] in self._agent_index else -1
        self._builtin_idx = np.asarray(self.core.uncontrolled, dtype=np.int64)
        self._live: set[str] = set()

    # -- spaces -------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        self._check_agent_name(agent)
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        self._check_agent_name(agent)
        return self.action_spaces[agent]

    def _check_agent_name(self, agent: str) -> None:
        if agent not in self._agent_index:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    # -- API ----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` (an integer >= 0, or ``None`` to continue the key sequence)
        makes the whole episode reproducible bit for bit."""
        raw = self.core.reset_raw(seeds=[check_seed(seed)])
        self._reset_called = True
        self.agents = list(self.possible_agents)
        self._live = set(self.agents)
        if self._builtin_robots:  # its random draws continue the env's seeded stream (the episode key)
            self._builtin_policy().reset(seed=int(self.core.keys[0]))
        self._trails.clear()
        self._ref_trail.clear()
        self._record_trail()
        obs = self._agent_obs(raw.obs)
        infos = self._infos(raw)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict[str, Any]):
        if not self._reset_called:
            raise RuntimeError("step() called before reset(); call env.reset(seed=...) first")
        if not self.agents:
            named = f" (actions given for finished agents {sorted(actions)})" if isinstance(actions, dict) and actions else ""
            raise RuntimeError(f"step() called after the episode ended{named}; call env.reset()")
        if not isinstance(actions, dict):
            raise TypeError(f"actions: a dict agent -> action, got {type(actions).__name__}")
        if actions.keys() != self._live:  # slow path only to name what is wrong
            for a in actions:
                if a not in self._agent_index:
                    raise KeyError(f"actions: unknown agent {a!r}; agents are {self.possible_agents}")
                if a not in self.agents:
                    raise KeyError(f"actions: agent {a!r} is done; live agents are {self.agents}")
            missing = [a for a in self.agents if a not in actions]
            if missing:
                raise KeyError(f"actions: missing actions for agents {missing}")
        act = self._actions
        row = act[0]
        idx = self._agent_index
        ndarray = np.ndarray
        fast = True
        for a in self.agents:  # fast path: float ndarrays of shape (2,), finiteness checked at once
            x = actions[a]
            if type(x) is ndarray and x.shape == (2,) and x.dtype.kind == "f":
                row[idx[a]] = x
            else:
                fast = False
                break
        if fast:  # (not a sum: huge finite actions would overflow it with a RuntimeWarning)
            fast = bool(np.isfinite(row).all())
        if not fast:  # the reference check, agent by agent, names the first offending agent
            for a in self.agents:
                row[idx[a]] = validate_action(a, actions[a])
        if self._builtin_robots:
            pol = self._builtin_policy()
            bi = pol.act_batch(self.core.obs[:, self._builtin_idx])
            act[0, self._builtin_idx] = bi[0]
        raw = self.core.step_raw(act)
        self._record_trail()
        obs = self._agent_obs(raw.obs)
        infos = self._infos(raw)
        r = raw.reward[0]
        rewards = dict(zip(self.agents, (r if self._ctrl_all else r[self._ctrl]).tolist()))
        be = raw.be
        term, trunc = bool(be[1, 0]), bool(be[2, 0])
        terms = dict.fromkeys(self.agents, term)
        truncs = dict.fromkeys(self.agents, trunc)
        if term or trunc:
            self.agents = []
            self._live = set()
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        """Global state ``(x, y, theta, v, omega)`` of every robot, the reference pose and time."""
        return self.core.state()[0]

    # -- helpers ------------------------------------------------------------
    def _builtin_policy(self):
        if self._builtin is None:
            from . import controllers

            c = self.config.controller
            self._builtin = controllers.make(c.name, self, variant=c.variant, robots=self._builtin_robots, **c.params)
        return self._builtin

    def _agent_obs(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        # one copy of the agents' rows (the core's array is not handed out), one row per agent
        rows = obs[0].copy() if self._ctrl_all else obs[0, self._ctrl]
        return dict(zip(self.agents, rows))

    def _infos(self, raw) -> dict[str, dict]:
        """Per-agent info dicts from the core's packed arrays (:class:`~rise_formation_env.core.RawStep`)."""
        if not self.agents:
            return {}
        ci = self._ctrl
        fr = raw.fr[:, 0] if self._ctrl_all else raw.fr[:, 0][:, ci]
        sep, brg, c_obs, c_rob, r_form, r_eff, r_col = fr.tolist()
        coll, sat = (raw.br[:, 0] if self._ctrl_all else raw.br[:, 0][:, ci]).tolist()
        poses = raw.pose[0, ci]
        vels = raw.velocity[0, ci]
        taus = raw.tau[0, ci]
        ref_errs = np.zeros((len(ci), 3))
        if self._root_pos >= 0:
            ref_errs[self._root_pos] = raw.ref_error[0]
        t = float(raw.t[0])
        diverged = bool(raw.be[0, 0])
        cause = self.core.cause_name(raw.cause[0]) if diverged else ""
        d_at = float(self.core.diverged_at[0])
        d_at = None if d_at != d_at else d_at
        out = {}
        for i, (a, pose, vel, tau, ref_err) in enumerate(zip(self.agents, poses, vels, taus, ref_errs)):
            co, cr = c_obs[i], c_rob[i]
            out[a] = {
                "t": t,
                "separation_error": sep[i],
                "bearing_error": brg[i],
                "ref_error": ref_err,
                "pose": pose,
                "velocity": vel,
                "tau": tau,
                "clearance": min(co, cr),
                "clearance_obstacles": co,
                "clearance_robots": cr,
                "collision": coll[i],
                "saturated": sat[i],
                "diverged": diverged,
                "divergence_cause": cause,
                "divergence_time": d_at,
                "reward_formation": r_form[i],
                "reward_effort": r_eff[i],
                "reward_collision": r_col[i],
            }
        return out

    def _record_trail(self) -> None:
        if self.render_mode is not None:
            self._trails.append(self.core.q[0, :, :2].copy())
            self._ref_trail.append(self.core.ref_pose[0, :2].copy())

    # -- copies and pickles ----------------------------------------------------
    def __getstate__(self) -> dict:
        """Everything but the renderer (a matplotlib figure: not copyable, recreated by the next
        :meth:`render`); the built-in policy and the core copy bit for bit."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    # -- rendering ------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from .obstacles import circle_positions
        from .rendering import FormationRenderer, RenderSnapshot

        if self._renderer is None:
            self._renderer = FormationRenderer(self.render_mode)
        core = self.core
        trails = np.stack(list(self._trails), axis=1) if self._trails else np.zeros((core.n_robots, 0, 2))
        snap = RenderSnapshot(
            t=float(core.t[0]),
            names=self.robots,
            front=core.q[0, :, :2],
            heading=core.q[0, :, 2],
            body_center=core.body_centers()[0],
            body_radius=core.body_radius,
            parent=tuple(int(p) for p in core.parent),
            circles=circle_positions(core.obstacles, core.t[:1])[0],
            circle_radius=core.obstacles.radius,
            walls=core.obstacles.walls,
            reference=core.ref_pose[0].copy(),
            trails=trails,
            collided=core.last_info["collision"][0] if core.last_info else np.zeros(core.n_robots, bool),
            reference_trail=np.array(list(self._ref_trail)) if self._ref_trail else None,
        )
        return self._renderer.render(snap)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


raw_env = FormationParallelEnv


def parallel_env(scenario: str | ScenarioConfig | dict = "paper_scenario1", render_mode: str | None = None, **overrides):
    """The formation as a PettingZoo ``ParallelEnv`` (see :class:`FormationParallelEnv`)."""
    return FormationParallelEnv(scenario, render_mode=render_mode, **overrides)


class FormationAECWrapper(parallel_to_aec_wrapper):
    """PettingZoo's ``parallel_to_aec_wrapper`` that checks each action at its agent's own turn.

    The plain wrapper stores every action until the last agent of the cycle
    has acted and only then calls the ParallelEnv, so a bad action of ``L``
    was reported on ``F5``'s turn and every retry failed until ``reset()``.
    Here :meth:`step` validates the action of ``agent_selection`` first
    (:func:`validate_action`); a bad one raises naming that agent and changes
    nothing: the same agent can step again with a valid action.
    """

    def step(self, action):
        agent = self.agent_selection
        if action is not None or not (self.terminations.get(agent) or self.truncations.get(agent)):
            action = validate_action(agent, action)
        super().step(action)


def env(scenario: str | ScenarioConfig | dict = "paper_scenario1", render_mode: str | None = None, **overrides):
    """The AEC version (:class:`FormationAECWrapper` inside PettingZoo's order-enforcing wrapper)."""
    return OrderEnforcingWrapper(FormationAECWrapper(parallel_env(scenario, render_mode=render_mode, **overrides)))
