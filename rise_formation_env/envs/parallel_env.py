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

import math
import operator
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from ..sim.config import ScenarioConfig, load_scenario
from ..sim.core import OBS_DIM, OBSERVATION_FIELDS, observation_layout  # noqa: F401  (re-exported names)
from .face import CoreFace, TrailRendering
from ..sim.rng import check_seed

# step()'s fast path: ndarrays of these dtypes (native float32/float64, compared by identity) and shape
_FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
_SHAPE2 = (2,)
_ndarray = np.ndarray
_fsum = math.fsum
_isfinite = math.isfinite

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


class FormationParallelEnv(CoreFace, TrailRendering, ParallelEnv):
    """Leader-follower formation of differential-drive robots (Dierks & Jagannathan 2009).

    ## Description

    ``N+1`` mobile robots keep a formation while their leader follows a
    virtual reference robot: the setting of T. Dierks and S. Jagannathan,
    *Neural Network Control of Mobile Robot Formations Using RISE Feedback*,
    IEEE TSMC-B 39(2), 2009. Each robot has front-point kinematics (2) and
    torque-level dynamics (3): inertia ``Mbar``, Coriolis ``Vm``, Table I
    friction, bounded disturbances and sensor noise (``docs/MODEL.md``),
    integrated with RK4 at ``dt`` = 1 ms with zero-order-hold inputs. The
    formation leader (the root of the formation tree) tracks the virtual
    reference (4), (32); every follower keeps a separation ``L_ijd`` and a
    bearing ``Psi_ijd`` to its own leader (1), (5)-(7). The shipped scenarios
    (:func:`rise_formation_env.available_scenarios`) are the paper's wedge of
    Fig. 4 with a 90-degree turn (``paper_scenario1``), the same without noise
    and disturbances (``paper_scenario1_ideal``), static and moving obstacles
    (``paper_scenario2``), larger formations and an RL scenario.

    ## Agents

    The robots named in ``controlled`` (default: all), in the formation's
    topological order (root first): ``L, F1, F2, F3, F4, F5`` in the paper
    wedge. The other robots are driven by the built-in reference policy
    ``config.controller`` on their own observations.

    ## Action Space

    ``action_mode="torque"`` (default): wheel torques ``(tau_R, tau_L)`` in
    N m, ``Box(-tau_max, tau_max, (2,), float32)`` (``robot.tau_max``, 300 N m
    by default: see :class:`~rise_formation_env.sim.config.RobotConfig`).
    ``action_mode="velocity"``: commanded ``(v_c, omega_c)`` in m/s and rad/s,
    ``Box([-v_max, -omega_max], [v_max, omega_max])`` (10 m/s, 10 rad/s by
    default), tracked by a PI inner loop. ``action.normalize: true`` (the
    learning scenarios; ``normalize_actions=True``) makes it ``Box(-1, 1, (2,),
    float32)`` in either mode: an action ``a`` means the command ``high * a``
    (``high`` the bound above; :mod:`rise_formation_env.sim.action_map`, also
    ``env.action_map``). Finite out-of-bounds actions are clipped to the box
    (a normalised one to ``[-1, 1]`` before it is scaled, the same command);
    wrong shapes, non-floating dtypes and NaN/inf raise an error naming the
    agent.

    ## Observation Space

    ``Box(-inf, inf, (24,), float64)``; read fields by name,
    ``obs[env.observation_layout["separation"]]`` (the same table is
    :data:`rise_formation_env.OBSERVATION_FIELDS`). Measured fields carry
    Gaussian noise when ``noise=True`` (std 0.1 m on ``L``, 0.05 rad on
    ``Psi``, 0.25 on ``v``/``omega``), so they can leave the nominal range.

    ======================  ====  ==============  ===================  ==========================================
    field                   size  unit            range                content
    ======================  ====  ==============  ===================  ==========================================
    separation              1     m               [0, inf) + noise     noisy ``L_ij`` to own leader (0 for root)
    bearing                 1     rad             [-pi, pi] + noise    noisy ``Psi_ij`` to own leader (0 for root)
    separation_d            1     m               (0, inf)             desired ``L_ijd``
    bearing_d               1     rad             [-pi, pi]            desired ``Psi_ijd``
    v, omega                1+1   m/s, rad/s      +-max_speed/omega    own velocities (noisy)
    theta                   1     rad             [-pi, pi]            own heading, wrapped
    leader_v, leader_omega  1+1   m/s, rad/s      +-max_speed/omega    leader's broadcast velocities (Remark 3)
    leader_theta            1     rad             [-pi, pi]            leader's heading (own for the root)
    leader_tau              2     N m             [-tau_max, tau_max]  leader's last wheel torques (one sample late)
    obstacle_distance       1     m               [0.05, 5]            ``s_j`` to the nearest obstacle edge
                                                                       (``sensing_range`` = 5 m if none sensed)
    obstacle_angle          1     rad             [-pi, pi]            ``theta_js`` relative to own heading
    ref_error               3     m, m, rad       R^2 x [-pi, pi]      root: ``e_i`` of (32); followers: 0
    ref_velocity            2     m/s, rad/s      R^2                  virtual reference ``(v_r, omega_r)``
    ref_acceleration        2     m/s^2, rad/s^2  R^2                  ``(v_r', omega_r')``
    ref_jerk                2     m/s^3, rad/s^3  R^2                  ``(v_r'', omega_r'')``
    is_root                 1     --              {0, 1}               1 for the formation leader
    ======================  ====  ==============  ===================  ==========================================

    Optional (off by default): ``obstacles.sensing: k_nearest`` appends,
    with ``k = obstacles.k`` (default 4), the k nearest obstacle points and, in a
    separate channel, the k nearest robots (:mod:`rise_formation_env.sim.knn_sensing`);
    the observation is then ``24 + 10 k`` wide:

    ======================  ====  ==============  ===================  ==========================================
    field                   size  unit            range                content
    ======================  ====  ==============  ===================  ==========================================
    near_obstacles_position 2k    m               |.| <= 5 + noise     ``(x, y)`` body axes, disc centre to the
                                                                       nearest edge point, nearest first; empty
                                                                       slot ``(sensing_range, 0)``
    near_obstacles_velocity 2k    m/s             R^2                  obstacle's velocity minus own disc
                                                                       centre's (body axes); empty ``(0, 0)``
    near_obstacles_valid    k     --              {0, 1}               1 = sensed (edge within sensing_range)
    near_robots_position    2k    m               |.| <= 5 + noise     as above, other robots' discs (always
                                                                       here, never in the obstacle channel)
    near_robots_velocity    2k    m/s             R^2                  other disc centre's velocity minus own
    near_robots_valid       k     --              {0, 1}               as above
    ======================  ====  ==============  ===================  ==========================================

    Their noise: range 0.1 m, bearing 0.05 rad, each velocity component 0.25 m/s
    (MODEL.md's model), from the env's own stream; flags and empty slots exact.

    ``state()`` is the global state ``Box(-inf, inf, (5 (N+1) + 4,), float64)``:
    ``(x, y, theta, v, omega)`` of every robot, the reference pose and ``t``.

    ## Rewards

    ``-w_f * formation_error - w_e * ||tau||^2 / tau_max^2 - w_c * collided``
    per agent and step, with ``config.reward`` weights ``w_f = 1``,
    ``w_e = 0.01``, ``w_c = 10`` by default. A follower's formation error is
    ``|L_d - L| + |wrap(Psi_d - Psi)|`` (m + rad) from the true geometry; the
    root's is its distance plus heading error to the virtual reference. The
    three terms are in ``infos[agent]`` (``reward_formation``,
    ``reward_effort``, ``reward_collision``). The paper's own metrics (Table
    II) are computed by :func:`rise_formation_env.evaluate`.

    ## Starting State

    The desired formation (MODEL.md, Scenario I), every follower's front
    point offset uniformly within a disc of radius ``init.offset``
    (0.2 m), heading errors up to ``init.heading_offset_deg`` (0), all robots
    moving at the reference speed ``v_r`` (5 m/s in Scenario I; MODEL.md).

    ## Episode End

    *Termination* (all agents at once, ``terms[agent] = True``): a collision
    of a robot disc with an obstacle or another robot
    (``termination.on_collision``), or divergence: a non-finite state,
    ``|v| > max_speed`` (50 m/s), ``|omega| > max_omega`` (50 rad/s) or a
    formation error above ``max_error_factor * L_d`` (5). Then
    ``infos[agent]["diverged"]``, ``["divergence_cause"]`` and
    ``["divergence_time"]`` say so, and the observation is never NaN.
    *Truncation* (``truncs[agent] = True``): after ``max_cycles`` steps
    (40000 = 40 s in Scenario I). After either, ``env.agents`` is empty.

    ## Infos

    ``separation_error`` (m), ``bearing_error`` (rad) (true ``L_d - L``,
    ``wrap(Psi_d - Psi)``), ``ref_error``, ``pose``, ``velocity``, ``tau``,
    ``clearance`` (m, to obstacles and robots), ``collision``, ``saturated``,
    ``diverged``, ``divergence_cause``, ``divergence_time``, the reward terms
    and ``t`` (s).
    ``info_mode="numeric"`` (config ``info.mode``): the same keys, every value
    a fixed-shape numpy array (bools as 0/1, the cause as a code of
    :data:`rise_formation_env.DIVERGENCE_CAUSES`, ``divergence_time`` NaN until
    divergence), as TorchRL and BenchMARL read them
    (:mod:`rise_formation_env.envs.numeric_infos`).

    ## Arguments

    ``scenario`` (a name from :func:`~rise_formation_env.available_scenarios`,
    a YAML path, a mapping or a ``ScenarioConfig``; default
    ``"paper_scenario1"``), ``render_mode`` (``None``, ``"human"``,
    ``"rgb_array"``), ``backend`` (``"numba"``: the fused compiled step, the
    default when numba imports; ``"numpy"``: the readable reference; see
    :mod:`rise_formation_env.sim.core`), and overrides: ``noise``,
    ``disturbance``, ``friction`` (bools), ``dt`` (s), ``max_cycles``,
    ``action_mode`` (``"torque"``/``"velocity"``), ``info_mode``
    (``"default"``/``"numeric"``), ``controlled`` (robot
    names), or any config field by dotted name, e.g.
    ``parallel_env("paper_scenario1", **{"formation.separation": 1.5})``.
    ``reset(seed=s)`` makes the episode reproducible bit for bit.

    ## Example

    Random torques for 0.2 s of Scenario I (seeded, so the printout repeats)::

        import rise_formation_env as rfe
        env = rfe.parallel_env("paper_scenario1", max_cycles=200)
        obs, infos = env.reset(seed=0)
        for i, a in enumerate(env.possible_agents):
            env.action_space(a).seed(i)
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            obs, rewards, terms, truncs, infos = env.step(actions)
        print(f"t = {infos['F1']['t']:.3f} s, F1 separation error {infos['F1']['separation_error']:+.4f} m")

    The paper's controllers act on the same observation dicts:
    ``rise_formation_env.controllers.make("nn_rise", env, variant="stabilised")``.

    ## Version History

    * ``rise_formation_v0`` (package 0.1.0): initial release; the single-agent
      Gymnasium face is registered as ``RiseFormation-SingleFollower-v0``.
      A change that alters trajectories for the same seed and scenario (physics,
      observations, rewards, termination) bumps the version.
    """

    metadata = {
        "name": "rise_formation_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 1000.0,  # the default 1 ms control sample; each instance states its own
        "is_parallelizable": True,
    }

    def __init__(
        self,
        scenario: str | ScenarioConfig | dict = "paper_scenario1",
        render_mode: str | None = None,
        backend: str | None = None,
        **overrides: Any,
    ):
        self._check_render_mode(render_mode)
        core, _, _ = self._wire_core(load_scenario(scenario, **overrides), 1, backend)  # spaces, built-in policy, infos
        core.recycle_outputs = True  # step() copies all it hands out: the core may reuse its output blocks
        self._start_rendering(self.dt_control)
        self.agents: list[str] = []
        self._agent_index = {a: int(k) for a, k in zip(self.possible_agents, core.controlled)}
        self.state_space = spaces.Box(-np.inf, np.inf, (core.state_dim,), np.float64)
        self._reset_called = False
        self._actions = np.zeros((1, core.n_robots, 2))
        core.bind_actions(self._actions)  # step_raw(self._actions) takes the kernel call bound to this buffer
        # step() fast path: the agents' rows in robot order, the live set, the agents' actions as a tuple,
        # the flat view of the action buffer (made again by __setstate__), the terminations of a step that
        # ends nothing (copied: every step returns its own dicts)
        self._rows_in_order = bool(np.array_equal(self._ctrl, np.arange(core.n_robots)))
        self._live: set[str] = set()
        self._pick = operator.itemgetter(*self.possible_agents, *self.possible_agents[:1])  # + a dummy: a tuple always
        self._flat = self._actions.reshape(-1)
        self._normalized = self.action_map.normalized
        self._no_end = dict.fromkeys(self.possible_agents, False)
        self.info_mode: str = self.config.info.mode  # "default" | "numeric" (numeric_infos.py)

    # -- API ----------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` (an integer >= 0, or ``None`` to continue the key sequence)
        makes the whole episode reproducible bit for bit."""
        raw = self.core.reset_raw(seeds=[check_seed(seed)])
        self._reset_called = True
        self.agents = list(self.possible_agents)
        self._live = set(self.agents)
        self._reset_builtin(np.ones(1, dtype=bool), num_envs=1)
        self._clear_trails()
        obs = self._agent_obs(raw.obs)
        infos = self._infos(raw)
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions: dict[str, Any]):
        live = self._live  # the agents as a set: empty before reset() and after the episode's end
        if type(actions) is not dict or not live or actions.keys() != live:
            self._check_actions(actions)  # raises naming what is wrong
        # live: every agent is (an episode ends for all of them), so agents == possible_agents
        act = self._actions
        agents = self.agents
        xs = self._pick(actions)[:-1]
        fast = True
        vals: list = []  # fast path: float32/float64 ndarrays of shape (2,) read into one list of floats
        put = vals.extend
        for x in xs:
            if type(x) is not _ndarray or x.shape != _SHAPE2 or x.dtype not in _FAST_DTYPES:
                fast = False
                break
            put(x.tolist())
        if fast:
            # finite iff their exact sum is (math.fsum: NaN/inf propagate, no numpy arithmetic that would
            # warn ahead of the clear error below); an overflowing sum of huge finite actions takes the
            # reference check too
            try:
                fast = _isfinite(_fsum(vals))
            except (OverflowError, ValueError):  # a finite sum beyond the float range, or inf - inf
                fast = False
            if fast:
                if self._rows_in_order:  # one copy of all agents' actions into the robots' rows
                    self._flat[:] = vals
                else:
                    row, idx = act[0], self._agent_index
                    for a, x in zip(agents, xs):
                        row[idx[a]] = x
        if not fast:  # the reference check, agent by agent, names the first offending agent
            row, idx = act[0], self._agent_index
            for a in agents:
                row[idx[a]] = validate_action(a, actions[a])
        if self._normalized:  # agents' rows: [-1, 1] -> physical (sim/action_map.py)
            act[0, self._ctrl] = self.action_map.to_physical(act[0, self._ctrl])
        if self._builtin_robots:
            self._builtin_actions(act, self.core.obs)
        raw = self.core.step_raw(act)  # the call bound to this buffer (FormationCore.bind_actions)
        if self.render_mode is not None:
            self._record_trail()
        if self._ctrl_all:  # _agent_obs inlined: one copy of the rows, one row per agent
            obs = dict(zip(agents, raw.obs[0].copy()))
            rewards = dict(zip(agents, raw.reward.tolist()[0]))
        else:
            obs = self._agent_obs(raw.obs)
            rewards = dict(zip(agents, raw.reward[0, self._ctrl].tolist()))
        infos = self._info_builder.agent_dicts(raw, agents)
        be = raw.be
        if be.item(1) or be.item(2):  # be[1, 0], be[2, 0]: terminated, truncated (E = 1)
            terms = dict.fromkeys(agents, be.item(1))
            truncs = dict.fromkeys(agents, be.item(2))
            self._end_episode()
        else:  # two distinct dicts, as always
            terms = self._no_end.copy()
            truncs = self._no_end.copy()
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def _check_actions(self, actions: Any) -> None:
        """The checks of :meth:`step` off its fast path: raises naming what is wrong with ``actions``
        (before ``reset()``, after the episode's end, not a dict, unknown, finished or missing agents)."""
        if not self._reset_called:
            raise RuntimeError("step() called before reset(); call env.reset(seed=...) first")
        if not self.agents:
            named = f" (actions given for finished agents {sorted(actions)})" if isinstance(actions, dict) and actions else ""
            raise RuntimeError(f"step() called after the episode ended{named}; call env.reset()")
        if not isinstance(actions, dict):
            raise TypeError(f"actions: a dict agent -> action, got {type(actions).__name__}")
        for a in actions:
            if a not in self._agent_index:
                raise KeyError(f"actions: unknown agent {a!r}; agents are {self.possible_agents}")
            if a not in self.agents:
                raise KeyError(f"actions: agent {a!r} is done; live agents are {self.agents}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise KeyError(f"actions: missing actions for agents {missing}")

    def finish_raw(self, raw, before: tuple | None = None) -> None:
        """Adopt control samples computed outside :meth:`step` (a fused rollout of
        :mod:`rise_formation_env.bench.rollout`): the core adopts their outputs
        (:meth:`rise_formation_env.sim.core.FormationCore.finish_raw`, ``before`` as there) and the
        episode is over if the last one ended it, as after :meth:`step`."""
        self.core.finish_raw(raw, before)
        if raw.be.item(1) or raw.be.item(2):
            self._end_episode()

    def _end_episode(self) -> None:
        self.agents = []
        self._live = set()

    def __setstate__(self, state: dict) -> None:
        """A copy's or unpickled env's flat action view aliases its own action buffer again."""
        super().__setstate__(state)
        self._flat = self._actions.reshape(-1)

    def state(self) -> np.ndarray:
        """Global state ``(x, y, theta, v, omega)`` of every robot, the reference pose and time."""
        return self.core.state()[0]

    # -- helpers ------------------------------------------------------------
    def _agent_obs(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        # one copy of the agents' rows (the core's array is not handed out), one row per agent
        rows = obs[0].copy() if self._ctrl_all else obs[0, self._ctrl]
        return dict(zip(self.agents, rows))

    def _infos(self, raw) -> dict[str, dict]:
        """Per-agent info dicts from the core's packed arrays (:mod:`rise_formation_env.envs.infos`)."""
        return self._info_builder.agent_dicts(raw, self.agents)



raw_env = FormationParallelEnv


def parallel_env(scenario: str | ScenarioConfig | dict = "paper_scenario1", render_mode: str | None = None, **overrides):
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
    return OrderEnforcingWrapper(FormationAECWrapper(parallel_env(scenario, render_mode=render_mode, **overrides)))


def _class_doc() -> str:
    import inspect

    return inspect.cleandoc(FormationParallelEnv.__doc__ or "")


# PettingZoo convention: the factories carry the environment's documentation (help(parallel_env)).
parallel_env.__doc__ = ("The formation as a PettingZoo ``ParallelEnv``: ``FormationParallelEnv(scenario, "
                        "render_mode, **overrides)``\n(also ``raw_env``); ``env()`` is the AEC version.\n\n"
                        + _class_doc())
env.__doc__ = ("The formation as a PettingZoo AEC env: ``FormationAECWrapper(parallel_env(...))`` (PettingZoo's "
               "``parallel_to_aec_wrapper``\nchecking each action at its agent's own turn) inside PettingZoo's "
               "order-enforcing wrapper;\nsame arguments as ``parallel_env``.\n\n" + _class_doc())
