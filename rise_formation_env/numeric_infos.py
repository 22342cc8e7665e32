"""Numeric infos (``info_mode="numeric"``): every info value a fixed-shape numpy array.

PettingZoo allows any info values, and the default infos hold Python scalars,
a cause string and ``None``. Array consumers (TorchRL's ``PettingZooWrapper``,
BenchMARL, anything that stacks infos into tensors) need numbers of a fixed
shape with the same keys every step, reset included. In numeric mode:

=========================  =========  ========  ================================================
key                        shape      dtype     value (default-mode value it encodes)
=========================  =========  ========  ================================================
t                          ()         float64   time, s
separation_error           ()         float64   ``L_d - L``, m
bearing_error              ()         float64   ``wrap(Psi_d - Psi)``, rad
ref_error                  (3,)       float64   root's ``e_i`` of (32), zeros for followers
pose, velocity, tau        (3,) (2,)  float64   ``(x, y, theta)``, ``(v, omega)``, ``(tau_R, tau_L)``
clearance[_obstacles|_ro]  ()         float64   m
collision, saturated       ()         int8      0/1 (the bools)
diverged                   ()         int8      0/1
divergence_cause           ()         int8      code of :data:`DIVERGENCE_CAUSES` (0: none = ``""``)
divergence_time            ()         float64   s; NaN while not diverged (``None``)
reward_*                   ()         float64   the reward terms
=========================  =========  ========  ================================================

The batched face (:func:`rise_formation_env.vector.make`) gives the same keys
as arrays ``(E, n_agents, ...)`` / ``(E,)`` with the same dtypes.
:func:`divergence_cause` turns a code back into the default-mode string.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .kernels import CAUSE_ERROR, CAUSE_NONE, CAUSE_NONFINITE, CAUSE_OMEGA, CAUSE_SPEED

__all__ = ["DIVERGENCE_CAUSES", "divergence_cause", "numeric_agent_infos", "numeric_batch_infos", "INFO_DTYPES"]

#: Code table of ``infos[agent]["divergence_cause"]`` in numeric mode: code -> what diverged.
#: The default-mode string (with the scenario's thresholds) is ``divergence_cause(code, config)``.
DIVERGENCE_CAUSES: dict[int, str] = {
    CAUSE_NONE: "none",
    CAUSE_NONFINITE: "non-finite state",
    CAUSE_SPEED: "|v| > termination.max_speed",
    CAUSE_OMEGA: "|omega| > termination.max_omega",
    CAUSE_ERROR: "formation error > termination.max_error_factor L_d",
}

#: dtype of every numeric info key (the shapes are in the module docstring).
INFO_DTYPES: dict[str, np.dtype] = {
    k: np.dtype(np.int8) if k in ("collision", "saturated", "diverged", "divergence_cause") else np.dtype(np.float64)
    for k in ("t", "separation_error", "bearing_error", "ref_error", "pose", "velocity", "tau", "clearance",
              "clearance_obstacles", "clearance_robots", "collision", "saturated", "diverged", "divergence_cause",
              "divergence_time", "reward_formation", "reward_effort", "reward_collision")
}


def divergence_cause(code: int, config=None) -> str:
    """The divergence cause of a numeric ``divergence_cause`` code.

    Args:
        code: an int of :data:`DIVERGENCE_CAUSES`.
        config: a :class:`~rise_formation_env.config.ScenarioConfig`; when given,
            the exact default-mode string with that scenario's thresholds
            (``""`` for code 0, e.g. ``"|v| > 50.0 m/s"``), else the table's entry.

    Raises:
        ValueError: naming the allowed codes.
    """
    c = int(code)
    if c not in DIVERGENCE_CAUSES:
        raise ValueError(f"divergence_cause: code in {sorted(DIVERGENCE_CAUSES)}, got {code!r}")
    if config is None:
        return DIVERGENCE_CAUSES[c]
    tc = config.termination
    return ("", "non-finite state", f"|v| > {tc.max_speed} m/s", f"|omega| > {tc.max_omega} rad/s",
            f"formation error > {tc.max_error_factor} L_d")[c]


def numeric_agent_infos(raw, agents: Sequence[str], ctrl: np.ndarray, root_pos: int,
                        diverged_at: float) -> dict[str, dict[str, np.ndarray]]:
    """Per-agent numeric info dicts of environment 0 of a packed step.

    Args:
        raw: the core's :class:`~rise_formation_env.core.RawStep` (``fr (7, E, N)``,
            ``br (2, E, N)``, ``pose (E, N, 3)``, ``be (3, E)``, ``cause (E,)``, ...).
        agents: names of the agents, in the order of ``ctrl``.
        ctrl: robot index of each agent, ``(A,)`` int.
        root_pos: position of the formation root among ``agents`` (-1: not an agent).
        diverged_at: time of divergence of environment 0, s (NaN: not diverged).

    Returns:
        ``{agent: {key: ndarray}}`` with the keys, shapes and dtypes of the module
        table; fresh arrays (nothing aliases the core's buffers).
    """
    A = len(agents)
    fr = raw.fr[:, 0][:, ctrl]  # (7, A), a copy
    br = raw.br[:, 0][:, ctrl].astype(np.int8)  # (2, A)
    ref_err = np.zeros((A, 3))
    if root_pos >= 0:
        ref_err[root_pos] = raw.ref_error[0]
    diverged = bool(raw.be[0, 0])
    cols = {
        "t": np.full(A, float(raw.t[0])),
        "separation_error": fr[0],
        "bearing_error": fr[1],
        "ref_error": ref_err,
        "pose": raw.pose[0, ctrl],
        "velocity": raw.velocity[0, ctrl],
        "tau": raw.tau[0, ctrl],
        "clearance": np.minimum(fr[2], fr[3]),
        "clearance_obstacles": fr[2],
        "clearance_robots": fr[3],
        "collision": br[0],
        "saturated": br[1],
        "diverged": np.full(A, diverged, np.int8),
        "divergence_cause": np.full(A, int(raw.cause[0]) if diverged else CAUSE_NONE, np.int8),
        "divergence_time": np.full(A, float(diverged_at)),
        "reward_formation": fr[4],
        "reward_effort": fr[5],
        "reward_collision": fr[6],
    }
    # row i of each column: 0-d (scalars) or (k,) (vectors) views of fresh arrays
    return {a: {k: v[i, ...] for k, v in cols.items()} for i, a in enumerate(agents)}


def numeric_batch_infos(info: dict, cause: np.ndarray) -> dict:
    """The batched info dict of :class:`~rise_formation_env.vector.FormationVectorEnv` made numeric.

    Args:
        info: the default batched infos (arrays ``(E, A, ...)`` / ``(E,)``, and
            ``info["robots"]`` over all robots); converted in place.
        cause: ``(E,)`` int cause codes of the step (0 where not diverged).

    Returns:
        ``info`` with ``divergence_cause`` as int8 codes and the bools as int8 0/1
        (also in ``info["robots"]``).
    """
    codes = np.where(np.asarray(info["diverged"], bool), cause, CAUSE_NONE).astype(np.int8)
    for d in (info, info["robots"]):
        d["divergence_cause"] = codes
        for k in ("collision", "saturated", "diverged"):
            d[k] = np.asarray(d[k]).astype(np.int8)
    return info
