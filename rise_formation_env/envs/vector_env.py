"""The batched vector env: ``num_envs`` copies of a scenario in one core, stepped together.

:class:`FormationVectorEnv` and :func:`make` (the public names are ``rise_formation_env.vector.make``
and ``rise_formation_env.vector.FormationVectorEnv``; :mod:`rise_formation_env.envs.vector`
documents the batch: equivalence with the ParallelEnv, same-step auto-reset, the infos). The SB3
``VecEnv`` (:mod:`rise_formation_env.envs.sb3_vec_env`) and the single-agent Gymnasium env
(:mod:`rise_formation_env.envs.single_agent`) are built on it.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..sim.config import ScenarioConfig, load_scenario
from ..sim.core import RawStep
from ..sim.rng import check_seed
from .face import CoreFace
from .infos import AGENT_INFO_KEYS, ENV_INFO_KEYS
from .parallel_env import real_array

__all__ = ["FormationVectorEnv", "make", "batch_infos", "validate_batch_actions", "AGENT_INFO_KEYS", "ENV_INFO_KEYS"]

_FINAL_KEYS = ("final_obs", "_final_obs", "final_observation", "_final_observation", "final_info", "_final_info")


def _autoreset_enum(mode: str):
    try:
        from gymnasium.vector import AutoresetMode
    except ImportError:  # pragma: no cover - gymnasium < 1.1
        return mode
    return AutoresetMode.SAME_STEP if mode == "same_step" else AutoresetMode.DISABLED


def validate_batch_actions(actions: Any, num_envs: int, agents: Sequence[str]) -> np.ndarray:
    """Check a batch of actions: shape ``(num_envs, n_agents, 2)``, real floating dtype, finite.

    The batched form of :func:`rise_formation_env.envs.parallel_env.validate_action`: an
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


class FormationVectorEnv(CoreFace):
    """``num_envs`` copies of a formation scenario, stepped together (see the module docstring).

    Args:
        scenario: name, path, mapping or :class:`~rise_formation_env.sim.config.ScenarioConfig`.
        num_envs: batch size ``E`` >= 1, with ``E x robots <= core.MAX_ROBOT_SLOTS`` (2**24; beyond it
            construction refuses with a memory estimate).
        backend: ``"numba"`` / ``"numpy"`` / ``None`` (default of
            :class:`~rise_formation_env.sim.core.FormationCore`).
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
        # config, core, robots, agents, layout, spaces, built-in policy, infos (face.CoreFace)
        core, self.single_observation_space, self.single_action_space = self._wire_core(
            load_scenario(scenario, **overrides), num_envs, backend)
        self.num_envs = E = core.num_envs
        self.backend = core.backend
        self.agents: list[str] = list(self.possible_agents)
        self.n_agents = len(self.agents)
        self.render_mode = None
        self.autoreset_mode = autoreset_mode
        self.metadata = {"name": "rise_formation_vector_v0", "autoreset_mode": _autoreset_enum(autoreset_mode),
                         "render_modes": []}
        self._act_full = np.zeros((E, core.n_robots, 2))
        self._obs_full: np.ndarray | None = None
        self._reset_called = False
        self._needs_reset = np.zeros(E, dtype=bool)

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

    @property
    def needs_reset(self) -> np.ndarray:
        """``(E,)`` bool: environments whose episode ended under ``autoreset_mode="disabled"`` and that
        :meth:`step` refuses until they are reset (a read-only view)."""
        view = self._needs_reset.view()
        view.flags.writeable = False
        return view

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
        ``rows``, compacted, when given: the auto-reset path; :mod:`rise_formation_env.envs.infos`)."""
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
    ``tau``, ``clearance``, ``clearance_obstacles``, ``clearance_robots``, ``collision``,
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
