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

The batched face (:func:`rise_formation_env.envs.vector.make`) gives the same keys
as arrays ``(E, n_agents, ...)`` / ``(E,)`` with the same dtypes. Both faces
build them in :class:`rise_formation_env.envs.infos.InfoBuilder`.
:func:`divergence_cause` turns a code back into the default-mode string.
"""

from __future__ import annotations

import numpy as np

from ..sim import outcomes
from ..sim.outcomes import CAUSE_NONE

__all__ = ["DIVERGENCE_CAUSES", "divergence_cause", "numeric_batch_infos", "INFO_DTYPES"]

#: Code table of ``infos[agent]["divergence_cause"]`` in numeric mode: code -> what diverged.
#: The default-mode string (with the scenario's thresholds) is ``divergence_cause(code, config)``.
#: (The simulator's one table, :data:`rise_formation_env.sim.outcomes.DIVERGENCE_CAUSES`.)
DIVERGENCE_CAUSES: dict[int, str] = {code: what for code, (what, _) in outcomes.DIVERGENCE_CAUSES.items()}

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
        config: a :class:`~rise_formation_env.sim.config.ScenarioConfig`; when given,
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
    return outcomes.cause_texts(config.termination)[c]


def numeric_batch_infos(info: dict, cause: np.ndarray) -> dict:
    """The batched info dict of :class:`~rise_formation_env.envs.vector.FormationVectorEnv` made numeric.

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
