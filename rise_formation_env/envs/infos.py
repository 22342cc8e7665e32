"""Infos of every face, built once from the core's packed step.

The ParallelEnv (:mod:`rise_formation_env.envs.parallel_env`), the batched env and
the single-agent env (:mod:`rise_formation_env.envs.vector`) all read the same
:class:`~rise_formation_env.sim.core.RawStep` through one :class:`InfoBuilder`:
:meth:`InfoBuilder.select` picks the agents' columns (the one place that maps
the core's packed fields to info keys), and the faces only package them:

* :meth:`InfoBuilder.batch`: a dict of arrays ``(E, n_agents, ...)`` /
  ``(E,)`` plus ``infos["robots"]`` over all robots (the batched face);
* :meth:`InfoBuilder.agent_dicts`: ``{agent: {key: value}}`` of environment 0
  with Python scalars, ``(k,)`` arrays, the cause string and ``None`` (the
  ParallelEnv), or numpy values of a fixed shape in ``info_mode="numeric"``
  (:mod:`rise_formation_env.envs.numeric_infos`).

The keys and their meaning are documented on
:class:`~rise_formation_env.envs.parallel_env.FormationParallelEnv` (Infos) and in
:mod:`rise_formation_env.envs.vector`.
"""

from __future__ import annotations

import functools
import inspect
from typing import NamedTuple, Sequence

import numpy as np

from ..sim.core import RawStep, info_dict, info_entries
from ..sim.layouts import FR
from ..sim.outcomes import CAUSE_NONE
from .numeric_infos import numeric_batch_infos

__all__ = ["AGENT_INFO_KEYS", "ENV_INFO_KEYS", "AgentColumns", "InfoBuilder", "rows_of"]

#: info keys with one value per agent, ``(E, n_agents, ...)`` in the batched face.
AGENT_INFO_KEYS = (
    "separation_error", "bearing_error", "ref_error", "pose", "velocity", "tau", "clearance",
    "clearance_obstacles", "clearance_robots", "collision", "saturated",
    "reward_formation", "reward_effort", "reward_collision",
)
#: info keys with one value per environment, ``(E,)`` in the batched face.
ENV_INFO_KEYS = ("t", "diverged", "divergence_cause", "divergence_time")

# the per-agent dicts unpack these 7 rows of RawStep.fr in this order (a fancy index only if the packed
# layout differs)
_F = FR.at
_FR_ROWS = (_F.SEPARATION_ERROR, _F.BEARING_ERROR, _F.CLEARANCE_OBSTACLES, _F.CLEARANCE_ROBOTS, _F.REWARD_FORMATION,
            _F.REWARD_EFFORT, _F.REWARD_COLLISION)
_FR_ORDER = None if _FR_ROWS == tuple(range(FR.n)) else np.array(_FR_ROWS)
# the keys of one agent's info dict in their documented order (info_entries), every value stored by
# InfoBuilder.agent_dicts (test_infos checks every key's type)
_AGENT_INFO = info_entries(*[None] * len(inspect.signature(info_entries).parameters))


class AgentColumns(NamedTuple):
    """The agents' columns of a packed step: ``fr (7, E, A)``, ``br (2, E, A)``,
    ``pose (E, A, 3)``, ``velocity``, ``tau (E, A, 2)``, ``ref_error (E, A, 3)``
    (the root's ``e_i`` of (32) in its column, zeros elsewhere)."""

    fr: np.ndarray
    br: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    tau: np.ndarray
    ref_error: np.ndarray


# AgentColumns(...) without the namedtuple's Python-level __new__ (select() runs every ParallelEnv step)
_columns = functools.partial(tuple.__new__, AgentColumns)


def rows_of(raw: RawStep, rows: np.ndarray) -> RawStep:
    """The environments ``rows`` of a packed step, compacted (the auto-reset and partial-reset paths)."""
    return RawStep(raw.obs[rows], raw.reward[rows], raw.fr[:, rows], raw.br[:, rows], raw.pose[rows],
                   raw.velocity[rows], raw.tau[rows], raw.t[rows], raw.ref_error[rows], raw.be[:, rows],
                   raw.cause[rows])


def _info_dict(fr: np.ndarray, br: np.ndarray, c: AgentColumns, **env: np.ndarray) -> dict[str, np.ndarray]:
    """The info keys in their documented order (:func:`~rise_formation_env.sim.core.info_dict`) from the
    packed blocks ``fr`` / ``br`` (of ``c`` or converted copies) and the per-environment values ``env``
    (``t``, ``diverged``, ``divergence_cause``, ``divergence_time``); the arrays keep the blocks' leading
    shape (``(E, A)`` or ``(A,)``)."""
    return info_dict(fr, br, ref_error=c.ref_error, pose=c.pose, velocity=c.velocity, tau=c.tau, **env)


class InfoBuilder:
    """Info building of one face over a :class:`~rise_formation_env.sim.core.FormationCore`.

    Args:
        core: the face's core (its ``diverged_at`` and cause names are read).
        controlled: robot index of each agent, ``(A,)``, in the order of the face's agents.
        root_pos: position of the formation root among the agents (-1: not an agent).
        mode: ``"default"`` or ``"numeric"`` (config ``info.mode``).
    """

    def __init__(self, core, controlled: Sequence[int], root_pos: int, mode: str = "default"):
        self.core = core
        self.ctrl = np.asarray(controlled, dtype=np.int64)
        self.all = len(self.ctrl) == core.n_robots and bool(np.array_equal(self.ctrl, np.arange(core.n_robots)))
        self.root_pos = int(root_pos)
        self.mode = mode

    # -- the one mapping from packed fields to per-agent columns -----------------
    def select(self, raw: RawStep, env: int | None = None) -> AgentColumns:
        """The agents' columns of ``raw``: ``(.., E, A, ..)`` arrays (views of ``raw``'s when every
        robot is an agent), or with ``env`` those of that environment alone, ``(.., A, ..)``, as fresh
        copies (the single-environment dicts hand them out)."""
        ci, a = self.ctrl, self.all
        if env is None:
            if a:
                fr, br, pose, vel, tau = raw.fr, raw.br, raw.pose, raw.velocity, raw.tau
            else:
                fr, br = raw.fr[:, :, ci], raw.br[:, :, ci]
                pose, vel, tau = raw.pose[:, ci], raw.velocity[:, ci], raw.tau[:, ci]
            ref_err = np.zeros(pose.shape[:2] + (3,))
            if self.root_pos >= 0:
                ref_err[:, self.root_pos] = raw.ref_error
        else:
            if a:  # packed blocks as views (they are read once, by tolist); the handed-out rows copied
                fr, br = raw.fr[:, env], raw.br[:, env]
                pose, vel, tau = raw.pose[env].copy(), raw.velocity[env].copy(), raw.tau[env].copy()
            else:
                fr, br = raw.fr[:, env, ci], raw.br[:, env, ci]
                pose, vel, tau = raw.pose[env, ci], raw.velocity[env, ci], raw.tau[env, ci]
            ref_err = np.zeros((len(ci), 3))
            if self.root_pos >= 0:
                ref_err[self.root_pos] = raw.ref_error[env]
        return _columns((fr, br, pose, vel, tau, ref_err))

    # -- batched face ---------------------------------------------------------------
    def batch(self, raw: RawStep, rows: np.ndarray | None = None) -> dict:
        """The batched info dict (only environments ``rows``, compacted, when given).

        Returns:
            the :data:`AGENT_INFO_KEYS` as ``(E, A, ...)`` arrays, the
            :data:`ENV_INFO_KEYS` as ``(E,)`` arrays and ``"robots"``: the same
            keys over all robots ``(E, N, ...)``; numeric mode as
            :func:`~rise_formation_env.envs.numeric_infos.numeric_batch_infos`.
        """
        core = self.core
        if rows is not None:
            raw = rows_of(raw, rows)
        c = self.select(raw)
        d_at = core.diverged_at.copy() if rows is None else core.diverged_at[rows]
        cause = core.cause_names[raw.cause]
        info = _info_dict(c.fr, c.br, c, t=raw.t, diverged=raw.be[0], divergence_cause=cause, divergence_time=d_at)
        info["robots"] = info_dict(raw.fr, raw.br, t=raw.t, ref_error=raw.ref_error, pose=raw.pose,
                                   velocity=raw.velocity, tau=raw.tau, diverged=raw.be[0], divergence_cause=cause,
                                   divergence_time=d_at)  # (core.info_arrays, with this step's cause texts)
        if self.mode == "numeric":
            numeric_batch_infos(info, raw.cause)
        return info

    # -- single-environment face -------------------------------------------------------
    def agent_dicts(self, raw: RawStep, agents: Sequence[str]) -> dict[str, dict]:
        """``{agent: info}`` of environment 0 of ``raw`` for the live ``agents`` (in the order of
        ``controlled``); every value is fresh (nothing aliases the core's buffers)."""
        if not agents:
            return {}
        if self.mode == "numeric":
            return self._numeric_dicts(raw, self.select(raw, 0), agents)
        fr, br, pose, vel, tau, ref_err = self.select(raw, 0)
        # one tolist per packed block: a list per field, zipped over the agents with their array rows
        frl = (fr if _FR_ORDER is None else fr[_FR_ORDER]).tolist()
        brl = br.tolist()
        t = raw.t.item(0)  # Python scalars of environment 0 (item: no numpy scalar on the way)
        diverged = raw.be.item(0)  # be[0, 0]
        cause = self.core.cause_name(raw.cause[0]) if diverged else ""
        d_at = self.core.diverged_at.item(0)
        d_at = None if d_at != d_at else d_at
        # Each agent's dict is a copy of this step's template (_AGENT_INFO, the keys in info_entries'
        # order, with the environment's values) with its own values stored: about a third cheaper than a
        # dict display of the 18 keys (this runs every step)
        step_info = _AGENT_INFO.copy()
        step_info["t"] = t
        step_info["diverged"] = diverged
        step_info["divergence_cause"] = cause
        step_info["divergence_time"] = d_at
        new = step_info.copy
        infos = {}
        for a, sep, brg, co, cr, rf, re_, rc, coll, sat, p, v, ta, r in zip(agents, *frl, *brl, pose, vel, tau,
                                                                            ref_err):
            d = new()
            d["separation_error"] = sep
            d["bearing_error"] = brg
            d["ref_error"] = r
            d["pose"] = p
            d["velocity"] = v
            d["tau"] = ta
            d["clearance"] = cr if cr < co else co  # = min(co, cr), also with a NaN
            d["clearance_obstacles"] = co
            d["clearance_robots"] = cr
            d["collision"] = coll
            d["saturated"] = sat
            d["reward_formation"] = rf
            d["reward_effort"] = re_
            d["reward_collision"] = rc
            infos[a] = d
        return infos

    def _numeric_dicts(self, raw: RawStep, c: AgentColumns, agents: Sequence[str]) -> dict[str, dict]:
        """Numeric mode of :meth:`agent_dicts`: 0-d / ``(k,)`` numpy values (numeric_infos.py)."""
        A = len(agents)
        fr = np.array(c.fr)  # fresh: the scalars are views of it
        br = c.br.astype(np.int8)
        diverged = bool(raw.be[0, 0])
        cols = _info_dict(fr, br, c, t=np.full(A, float(raw.t[0])), diverged=np.full(A, diverged, np.int8),
                          divergence_cause=np.full(A, int(raw.cause[0]) if diverged else CAUSE_NONE, np.int8),
                          divergence_time=np.full(A, float(self.core.diverged_at[0])))
        # row i of each column: 0-d (scalars) or (k,) (vectors) views of fresh arrays
        return {a: {k: v[i, ...] for k, v in cols.items()} for i, a in enumerate(agents)}
