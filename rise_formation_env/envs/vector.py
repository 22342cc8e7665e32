"""Batched faces of the formation simulator: a vector env, an SB3 ``VecEnv``, a single-agent env.

=======================  ===================================================================
Import                   ``from rise_formation_env import vector``
Batched env              ``vector.make(scenario, num_envs, **overrides)`` ->
                         :class:`FormationVectorEnv`: ``num_envs`` copies of the scenario
                         in one :class:`~rise_formation_env.core.FormationCore` (one fused
                         kernel call per step, no Python loop over environments or robots)
Arrays                   ``(num_envs, n_agents, ...)`` in the order of ``env.agents``
Auto-reset               same step (Gymnasium ``AutoresetMode.SAME_STEP``), see below
SB3                      ``vector.make_sb3_vec_env(scenario, num_envs)``: every (environment,
                         agent) pair is one SB3 environment (parameter sharing)
Single agent             ``rise_formation_env.make_single_agent_env(scenario, agent="F1")``:
                         a Gymnasium env, one follower learns, the others follow the
                         reference policy
=======================  ===================================================================

**Equivalence.** Environment ``k`` of the batch produces exactly (bit for bit,
within a backend) the trajectory of a :func:`~rise_formation_env.parallel_env`
seeded the same way: ``reset(seed=s)`` gives environment ``k`` the seed
``s + k`` (or pass a list of per-environment seeds), and an environment that
auto-resets continues its own key sequence exactly as
``ParallelEnv.reset()`` without a seed does. Observations, rewards and infos
are the ParallelEnv's, as arrays.

**Auto-reset (Gymnasium's same-step convention).** When environment ``k``
terminates or truncates in :meth:`FormationVectorEnv.step`, it is reset in the
same call: the returned ``observations[k]`` is the first observation of its
new episode, ``rewards[k]``, ``terminations[k]``, ``truncations[k]`` are those
of the step that ended the old one, and

* ``infos["final_obs"][k]`` is the terminal observation (``(E, n_agents,
  obs_dim)``, valid where ``infos["_final_obs"]`` is True; also under the
  Gymnasium 0.29 names ``"final_observation"`` / ``"_final_observation"``);
* ``infos["final_info"]`` is the info dict of the ending step (same keys and
  shapes as ``infos``, valid where ``infos["_final_info"]`` is True), while the
  rows of ``infos`` hold the reset infos of the new episode.

These keys are present only on steps where some environment ended.
``metadata["autoreset_mode"]`` says so. ``autoreset_mode="disabled"`` instead
leaves finished environments alone (stepping them is an error) until
``reset(options={"reset_mask": mask})``.

**Infos** are a dict of arrays: per agent ``(E, n_agents)`` (``(E, n_agents,
k)`` for vectors): ``separation_error``, ``bearing_error``, ``ref_error``
(zeros but for the root), ``pose``, ``velocity``, ``tau``, ``clearance``,
``clearance_obstacles``, ``clearance_robots``, ``collision``, ``saturated``,
``reward_formation``, ``reward_effort``, ``reward_collision``; per environment
``(E,)``: ``t``, ``diverged``, ``divergence_cause`` (str), ``divergence_time``
(NaN when not diverged; the ParallelEnv says ``None``). ``infos["robots"]``
holds the core's arrays over *all* robots, ``(E, N, ...)`` (see
:func:`batch_infos`).

Robots that the scenario does not hand out (``controlled:``) are driven by
its reference controller (``config.controller``) in batched form
(``act_batch``) on their own observations; its random draws (the NN input
weights) are seeded, episode by episode, by the environment's episode key, so
they continue the env's seeded stream through unseeded and partial resets.

**Copies and processes.** ``copy.deepcopy`` and ``pickle`` of every face
(this batched env, the SB3 adapter, the single-agent env, the ParallelEnv --
also after it rendered -- and the reference policies) give objects that
continue bit for bit, ``reset()`` included. The SB3 adapter class is
``rise_formation_env.vector.FormationSB3VecEnv`` (built on first use, so that
SB3 stays optional). SB3's ``SubprocVecEnv`` works under the ``fork``,
``forkserver`` and ``spawn`` start methods (numba's fork-safe threading layer:
:mod:`rise_formation_env.backends`).
"""

from __future__ import annotations

from collections import deque

from typing import Any, Sequence

import numpy as np
from gymnasium import spaces

from .builtin_policy import BuiltinPolicyMixin
from ..sim.config import ScenarioConfig, load_scenario
from ..sim.core import OBS_DIM, OBSERVATION_FIELDS, FormationCore, RawStep, observation_layout
from .parallel_env import real_array, validate_action
from .infos import AGENT_INFO_KEYS, ENV_INFO_KEYS, InfoBuilder
from ..sim.rng import check_seed

__all__ = [
    "FormationVectorEnv",
    "make",
    "batch_infos",
    "make_sb3_vec_env",
    "make_single_agent_env",
    "SingleAgentFormationEnv",
    "AGENT_INFO_KEYS",
    "ENV_INFO_KEYS",
]

_FINAL_KEYS = ("final_obs", "_final_obs", "final_observation", "_final_observation", "final_info", "_final_info")

_RL_HINT = 'pip install "rise-formation-env[rl]"'


def _autoreset_enum(mode: str):
    try:
        from gymnasium.vector import AutoresetMode
    except ImportError:  # pragma: no cover - gymnasium < 1.1
        return mode
    return AutoresetMode.SAME_STEP if mode == "same_step" else AutoresetMode.DISABLED


def validate_batch_actions(actions: Any, num_envs: int, agents: Sequence[str]) -> np.ndarray:
    """Check a batch of actions: shape ``(num_envs, n_agents, 2)``, real floating dtype, finite.

    The batched form of :func:`rise_formation_env.environment.validate_action`: an
    ``ndarray`` must have a floating dtype; other array-likes must hold real
    numbers (not bools). Raises ``TypeError``/``ValueError`` naming the
    environment index and the agent. Finite out-of-bounds actions are clipped
    by the core, as documented.
    """
    A = len(agents)
    arr = real_array(actions, "actions")
    if arr.shape != (num_envs, A, 2):
        raise ValueError(
            f"actions: shape must be (num_envs, n_agents, 2) = ({num_envs}, {A}, 2) for agents {list(agents)}, "
            f"got {arr.shape}"
        )
    arr = np.asarray(arr, dtype=np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        e, k = (int(i) for i in np.argwhere(~finite)[0][:2])
        raise ValueError(f"action of agent {agents[k]!r} in environment {e}: must be finite, got {arr[e, k].tolist()}")
    return arr


class FormationVectorEnv(BuiltinPolicyMixin):
    """``num_envs`` copies of a formation scenario, stepped together (see the module docstring).

    Args:
        scenario: name, path, mapping or :class:`~rise_formation_env.config.ScenarioConfig`.
        num_envs: batch size ``E`` >= 1, with ``E x robots <= core.MAX_ROBOT_SLOTS`` (2**24; beyond it
            construction refuses with a memory estimate).
        backend: ``"numba"`` / ``"numpy"`` / ``None`` (default of
            :class:`~rise_formation_env.core.FormationCore`).
        autoreset_mode: ``"same_step"`` (default) or ``"disabled"``.
        **overrides: as for :func:`rise_formation_env.parallel_env` (``noise``,
            ``max_cycles``, dotted names ...).

    Attributes:
        agents, possible_agents: controlled robot names (root first); ``n_agents = len(agents)``.
        robots: all robot names; ``graph``, ``config``, ``dt_control``, ``dt``,
            ``observation_layout``, ``observation_fields``: as on the ParallelEnv.
        single_observation_space, single_action_space: the spaces of one agent
            (also ``observation_space(agent)`` / ``action_space(agent)``).

    Example::

        from rise_formation_env import vector
        venv = vector.make("paper_scenario2", num_envs=1024, max_cycles=2000)
        obs, infos = venv.reset(seed=0)                 # (1024, 6, 24)
        act = np.zeros((venv.num_envs, venv.n_agents, 2), np.float32)
        obs, rew, term, trunc, infos = venv.step(act)   # rew: (1024, 6)
    """

    def __init__(
        self,
        scenario: str | ScenarioConfig | dict = "paper_scenario1",
        num_envs: int = 1,
        backend: str | None = None,
        autoreset_mode: str = "same_step",
        **overrides: Any,
    ):
        if autoreset_mode not in ("same_step", "disabled"):
            raise ValueError(f"autoreset_mode: 'same_step' or 'disabled', got {autoreset_mode!r}")
        self.config: ScenarioConfig = load_scenario(scenario, **overrides)
        self.core = core = FormationCore(self.config, num_envs=num_envs, backend=backend)
        self.num_envs = E = core.num_envs
        self.backend = core.backend
        self.graph = core.graph
        self.robots: tuple[str, ...] = core.names
        self.possible_agents: list[str] = [self.robots[k] for k in core.controlled]
        self.agents: list[str] = list(self.possible_agents)
        self.n_agents = A = len(self.agents)
        self.observation_layout = core.observation_layout()  # + k_nearest channels if enabled
        self.observation_fields = core.obs_fields
        self.dt_control = core.dt_control
        self.dt = core.dt
        self.render_mode = None
        self.autoreset_mode = autoreset_mode
        self.metadata = {"name": "rise_formation_vector_v0", "autoreset_mode": _autoreset_enum(autoreset_mode),
                         "render_modes": []}
        self.single_observation_space = spaces.Box(-np.inf, np.inf, (core.obs_dim,), np.float64)
        self.action_map = core.action_map
        hi = self.action_map.space_high
        self.single_action_space = spaces.Box(-hi, hi, (2,), np.float32)
        self.observation_spaces = {a: self.single_observation_space for a in self.possible_agents}
        self.action_spaces = {a: self.single_action_space for a in self.possible_agents}
        self._ctrl = np.asarray(core.controlled, dtype=np.int64)
        self._ctrl_all = len(self._ctrl) == core.n_robots
        self._builtin_idx = np.asarray(core.uncontrolled, dtype=np.int64)
        self._builtin_robots = tuple(self.robots[k] for k in self._builtin_idx)
        self._builtin = None
        self._root_pos = self.possible_agents.index(self.robots[0]) if self.robots[0] in self.possible_agents else -1
        self._info_builder = InfoBuilder(core, self._ctrl, self._root_pos, self.config.info.mode)
        self._act_full = np.zeros((E, core.n_robots, 2))
        self._obs_full: np.ndarray | None = None
        self._reset_called = False
        self._needs_reset = np.zeros(E, dtype=bool)

    # -- spaces ---------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Box:
        """Observation space of one agent (flat ``Box``, layout ``observation_layout``)."""
        self._check_agent(agent)
        return self.single_observation_space

    def action_space(self, agent: str) -> spaces.Box:
        """Action space of one agent (wheel torques, or ``(v_c, omega_c)`` in velocity mode)."""
        self._check_agent(agent)
        return self.single_action_space

    def _check_agent(self, agent: str) -> None:
        if agent not in self.observation_spaces:
            raise KeyError(f"unknown agent {agent!r}; agents are {self.possible_agents}")

    # -- API -----------------------------------------------------------------
    def _seeds(self, seed: Any, n: int) -> list[int | None]:
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            base = check_seed(seed)
            return [base + k for k in range(n)]
        if isinstance(seed, (str, bytes, dict)) or not hasattr(seed, "__len__"):
            raise TypeError(f"seed: an integer >= 0, None, or a sequence of {n} of them (one per reset "
                            f"environment), got {seed!r} ({type(seed).__name__})")
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed: an int, None, or one seed per reset environment ({n}), got {len(seeds)}")
        return [check_seed(s, f"seed[{k}]") for k, s in enumerate(seeds)]

    def reset(self, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        """Reset every environment (or those of ``options["reset_mask"]``).

        Args:
            seed: ``int``: environment ``k`` gets ``seed + k``; a sequence: one
                seed (or ``None``) per reset environment; ``None``: every
                environment continues its own key sequence (fresh OS entropy the
                first time).
            options: ``{"reset_mask": (E,) bool}`` to reset only those environments.

        Returns:
            ``(observations (E, n_agents, obs_dim), infos)``; with a mask, the
            rows of the other environments hold their last observation and info.
        """
        E = self.num_envs
        mask = None
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool)
            if mask.shape != (E,):
                raise ValueError(f"options['reset_mask']: shape ({E},), got {mask.shape}")
            if not self._reset_called and not mask.all():
                raise RuntimeError("reset(options={'reset_mask': ...}) before a full reset(); call reset() first")
        n = E if mask is None else int(mask.sum())
        seeds = self._seeds(seed, n)
        if mask is None or mask.all():
            raw = self.core.reset_raw(seeds=seeds)
            mask = np.ones(E, dtype=bool)
            self._obs_full = raw.obs
            obs = self._agent_obs(raw.obs)
            infos = self._infos(raw)
        else:
            raw = self.core.reset_raw(mask=mask, seeds=seeds)
            idx = np.flatnonzero(mask)
            full = self._obs_full.copy()
            full[idx] = raw.obs[idx]
            self._obs_full = self.core.obs = full
            obs = self._agent_obs(full.copy())
            last = self._last_infos
            infos = {k: v.copy() for k, v in last.items() if k not in _FINAL_KEYS and k != "robots"}
            infos["robots"] = {k: v.copy() for k, v in last["robots"].items()}
            _overwrite_rows(infos, self._infos(raw, idx), idx)
        self._reset_called = True
        self._needs_reset[mask] = False
        self._reset_builtin(mask, num_envs=E)
        self._last_infos = infos
        return obs, infos

    def step(self, actions: np.ndarray):
        """Step every environment with ``actions`` ``(E, n_agents, 2)`` (see the module docstring).

        Returns:
            ``observations (E, n_agents, obs_dim)``, ``rewards (E, n_agents)``,
            ``terminations (E, n_agents)``, ``truncations (E, n_agents)``, ``infos``.
        """
        if not self._reset_called:
            raise RuntimeError("step() called before reset(); call venv.reset(seed=...) first")
        if self._needs_reset.any():
            e = int(np.flatnonzero(self._needs_reset)[0])
            raise RuntimeError(
                f"step(): environment {e} has ended and autoreset_mode='disabled'; "
                "call reset(options={'reset_mask': mask}) first"
            )
        a = validate_batch_actions(actions, self.num_envs, self.agents)
        if self.action_map.normalized:  # [-1, 1] -> physical (sim/action_map.py)
            a = self.action_map.to_physical(a)
        if self._ctrl_all and not self._builtin_robots:
            full = a
        else:
            full = self._act_full
            full[:, self._ctrl] = a
            self._builtin_actions(full, self._obs_full)
        raw = self.core.step_raw(full)
        term = raw.be[1].copy()
        trunc = raw.be[2].copy()
        done = term | trunc
        obs = self._agent_obs(raw.obs)
        rewards = raw.reward if self._ctrl_all else raw.reward[:, self._ctrl]
        infos = self._infos(raw)
        self._obs_full = raw.obs
        if done.any():
            if self.autoreset_mode == "same_step":
                self._autoreset(done, obs, infos, raw)
            else:
                self._needs_reset |= done
        A = self.n_agents
        self._last_infos = infos
        return (obs, rewards, np.repeat(term[:, None], A, axis=1), np.repeat(trunc[:, None], A, axis=1), infos)

    def _autoreset(self, done: np.ndarray, obs: np.ndarray, infos: dict, raw: RawStep) -> None:
        """Same-step reset of the ``done`` environments; ``obs`` and ``infos`` are updated in place."""
        idx = np.flatnonzero(done)
        final_obs = np.zeros(obs.shape, obs.dtype)  # calloc (np.zeros_like would write every byte)
        final_obs[idx] = obs[idx]
        final_info = _rows_copy(infos, idx)
        rr = self.core.reset_raw(mask=done, seeds=[None] * len(idx))
        raw.obs[idx] = rr.obs[idx]  # = self._obs_full (and obs itself when every robot is an agent)
        self.core.obs = raw.obs
        if not self._ctrl_all:
            obs[idx] = rr.obs[idx][:, self._ctrl]
        _overwrite_rows(infos, self._infos(rr, idx), idx)
        self._reset_builtin(done)
        infos["final_obs"] = infos["final_observation"] = final_obs
        infos["_final_obs"] = infos["_final_observation"] = done
        infos["final_info"] = final_info
        infos["_final_info"] = done

    def _agent_obs(self, obs: np.ndarray) -> np.ndarray:
        # every robot an agent: the core's fresh array itself
        return obs if self._ctrl_all else obs[:, self._ctrl]

    def _infos(self, raw: RawStep, rows: np.ndarray | None = None) -> dict:
        """The info dict of :meth:`step` from the core's arrays (only environments
        ``rows``, compacted, when given: the auto-reset path; :mod:`rise_formation_env.infos`)."""
        return self._info_builder.batch(raw, rows)

    # -- misc ------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """Global state of every environment, ``(E, 5 N + 4)`` (see the ParallelEnv's ``state()``)."""
        return self.core.state()

    def close(self) -> None:
        """Nothing to release (no renderer, no subprocesses)."""

    def __repr__(self) -> str:
        return (f"FormationVectorEnv({self.config.name!r}, num_envs={self.num_envs}, agents={self.agents}, "
                f"backend={self.backend!r})")


def _rows_copy(infos: dict, idx: np.ndarray) -> dict:
    """Copies of the info arrays that keep only rows ``idx`` (zeros elsewhere; calloc'd, cheap)."""
    out = {}
    for k, v in infos.items():
        if k == "robots":
            out[k] = _rows_copy(v, idx)
        elif k not in _FINAL_KEYS:
            c = np.zeros(v.shape, v.dtype)  # calloc: only the rows written are touched (not np.zeros_like)
            c[idx] = v[idx]
            out[k] = c
    return out


def _overwrite_rows(dst: dict, src: dict, idx: np.ndarray) -> None:
    """``dst[k][idx] = src[k]`` (``src`` compacted to the rows ``idx``)."""
    for k, v in src.items():
        if k == "robots":
            _overwrite_rows(dst[k], v, idx)
        elif k in dst:
            dst[k][idx] = v


def make(scenario: str | ScenarioConfig | dict = "paper_scenario1", num_envs: int = 1, **overrides: Any
         ) -> FormationVectorEnv:
    """The batched env (see :class:`FormationVectorEnv`)."""
    return FormationVectorEnv(scenario, num_envs, **overrides)


def batch_infos(infos: dict) -> dict:
    """Per-robot info arrays ``(E, N, ...)`` / ``(E,)`` of the step just taken.

    For environments that ended in this step (and were auto-reset), the rows
    come from ``infos["final_info"]``, i.e. they describe the ending step, not
    the new episode. Keys: the core's info keys (``t``, ``separation_error``,
    ``bearing_error``, ``ref_error`` ``(E, 3)``, ``pose``, ``velocity``,
    ``tau``, ``clearance_obstacles``, ``clearance_robots``, ``collision``,
    ``saturated``, ``diverged``, ``divergence_cause``, the reward terms) and
    ``divergence_time`` (NaN when not diverged).
    """
    robots = infos["robots"]
    if "final_info" not in infos:
        return robots
    mask = infos["_final_info"]
    fin = infos["final_info"]["robots"]
    out = {}
    for k, v in robots.items():
        m = mask.reshape(mask.shape + (1,) * (v.ndim - 1))
        out[k] = np.where(m, fin[k], v)
    return out


# ---------------------------------------------------------------------------
# Stable-Baselines3 adapter
# ---------------------------------------------------------------------------


def _sb3_vec_env_base():
    try:
        from stable_baselines3.common.vec_env import VecEnv
    except ImportError as exc:
        raise ImportError(f"the SB3 adapter needs stable-baselines3 and torch: {_RL_HINT} ({exc})") from None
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

    # a module-level name (rise_formation_env.vector.FormationSB3VecEnv, resolved by the module's
    # __getattr__), so that instances pickle; the class is built on first use so that SB3 stays optional
    FormationSB3VecEnv.__module__ = __name__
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


# ---------------------------------------------------------------------------
# Single-agent Gymnasium env
# ---------------------------------------------------------------------------


def _gym_env_base():
    import gymnasium

    return gymnasium.Env


class SingleAgentFormationEnv(_gym_env_base()):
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
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: one of {self.metadata['render_modes'] + [None]}, got {render_mode!r}")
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
        self.render_mode = render_mode
        # one rendered frame per control sample: render_fps = 1 / (dt * physics_steps_per_action)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.venv.dt_control}
        self._renderer = None
        self._trails: deque = deque(maxlen=400)
        self._ref_trail: deque = deque(maxlen=400)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        seed = check_seed(seed)
        super().reset(seed=seed)
        obs, infos = self.venv.reset(seed=None if seed is None else [seed])
        self._trails.clear()
        self._ref_trail.clear()
        self._record_trail()
        if self.render_mode == "human":
            self.render()
        return obs[0, 0].copy(), self._info(infos)

    def step(self, action):
        if self.venv._needs_reset[0]:
            raise RuntimeError("step() called after the episode ended (terminated or truncated); call env.reset()")
        a = validate_action(self.agent, action)[None, None]
        obs, rew, term, trunc, infos = self.venv.step(a)
        self._record_trail()
        if self.render_mode == "human":
            self.render()
        return obs[0, 0].copy(), float(rew[0, 0]), bool(term[0, 0]), bool(trunc[0, 0]), self._info(infos)

    def _record_trail(self) -> None:
        if self.render_mode is not None:
            core = self.venv.core
            self._trails.append(core.q[0, :, :2].copy())
            self._ref_trail.append(core.ref_pose[0, :2].copy())

    def render(self):
        """``rgb_array``: the ``(480, 640, 3)`` uint8 frame of the whole formation; ``human``: a window."""
        from ..report.rendering import render_face

        return render_face(self, self.venv.core, self._trails, self._ref_trail)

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
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.venv.close()


def make_single_agent_env(scenario: str | ScenarioConfig | dict = "paper_scenario1", agent: str = "F1",
                          **overrides: Any) -> SingleAgentFormationEnv:
    """The single-agent Gymnasium env (see :class:`SingleAgentFormationEnv`)."""
    return SingleAgentFormationEnv(scenario, agent=agent, **overrides)
