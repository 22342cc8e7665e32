"""What a step yields besides the state: the observation row, named reward terms and the divergence
test, written once.

The numpy backend (:class:`~rise_formation_env.sim.core.FormationCore`) calls
the :func:`~rise_formation_env.sim.elementwise.jitable` functions below on
``(E, N)`` arrays, the compiled step (:mod:`.step_kernel`) on the scalars of one
robot or environment.

Observation: :func:`observation_row` puts one robot's measured and broadcast values in the order of
:data:`.layouts.OBSERVATION_FIELDS` (the root's leader fields and a follower's reference error are
the constants the table documents).

Rewards (per robot, every control sample)::

    r = -w_f |e| - w_e |tau|^2 / tau_max^2 - w_c [collision]

with ``|e|`` the formation error of :func:`formation_error` (the leader's
error (32) to the virtual reference, a follower's separation and bearing
errors (5)-(6)); the three terms are reported separately (``reward_*``
infos).

Divergence: a step diverges when the state is not finite, a speed ``|v|`` or
turn rate ``|omega|`` exceeds its limit, or a formation error exceeds
:func:`divergence_scale`; the first of these in that order is the step's
cause, an int code (:data:`CAUSE_NONE` ... :data:`CAUSE_ERROR`) inside the
simulator, turned into text only by :data:`DIVERGENCE_CAUSES` (one table:
code -> what diverged, and the default-mode text with the scenario's
threshold, :func:`cause_texts`).
"""

from __future__ import annotations

import numpy as np

from .elementwise import jitable, select

__all__ = ["CAUSE_NONE", "CAUSE_NONFINITE", "CAUSE_SPEED", "CAUSE_OMEGA", "CAUSE_ERROR", "DIVERGENCE_CAUSES",
           "cause_texts", "divergence_code", "divergence_scale", "error_runaway", "formation_error", "observation_row",
           "reward_terms"]

#: divergence cause codes (``RawStep.cause``; 0: not diverged)
CAUSE_NONE, CAUSE_NONFINITE, CAUSE_SPEED, CAUSE_OMEGA, CAUSE_ERROR = 0, 1, 2, 3, 4

#: code -> ``(what diverged, naming the threshold's config field; the default-mode info text, a template
#: filled with the scenario's ``termination`` section)``
DIVERGENCE_CAUSES: dict[int, tuple[str, str]] = {
    CAUSE_NONE: ("none", ""),
    CAUSE_NONFINITE: ("non-finite state", "non-finite state"),
    CAUSE_SPEED: ("|v| > termination.max_speed", "|v| > {max_speed} m/s"),
    CAUSE_OMEGA: ("|omega| > termination.max_omega", "|omega| > {max_omega} rad/s"),
    CAUSE_ERROR: ("formation error > termination.max_error_factor L_d", "formation error > {max_error_factor} L_d"),
}


def cause_texts(termination) -> tuple[str, ...]:
    """The default-mode ``divergence_cause`` text of every code (index = code) with the thresholds of
    ``termination`` (a :class:`~rise_formation_env.sim.config.ScenarioConfig`'s ``termination``);
    e.g. ``"|v| > 50.0 m/s"``, ``""`` for :data:`CAUSE_NONE`."""
    values = {k: getattr(termination, k) for k in ("max_speed", "max_omega", "max_error_factor")}
    return tuple(DIVERGENCE_CAUSES[c][1].format(**values) for c in range(len(DIVERGENCE_CAUSES)))


@jitable
def divergence_code(finite, speed, omega, error):
    """The divergence cause code of a step: the first failed test of ``finite`` state, ``|v|`` runaway
    (``speed``), ``|omega|`` runaway (``omega``), formation-error runaway (``error``); :data:`CAUSE_NONE`
    if none failed. Element-wise on bools; int codes."""
    return select(finite, select(speed, CAUSE_SPEED, select(omega, CAUSE_OMEGA, select(error, CAUSE_ERROR, CAUSE_NONE))),
                  CAUSE_NONFINITE)


@jitable
def error_runaway(leader, e1, e2, sep_err, scale):
    """The formation-error test of :func:`divergence_code` for one robot: the ``leader``'s ``|(e_1, e_2)|``
    of (32), a follower's ``|L_d - L|`` (m), beyond its :func:`divergence_scale` ``scale``. Element-wise; a NaN
    error does not count (the finiteness test names it)."""
    return select(leader, np.sqrt(e1 * e1 + e2 * e2), np.abs(sep_err)) > scale


def divergence_scale(max_error_factor: float, is_root: np.ndarray, sep_d: np.ndarray) -> np.ndarray:
    """The formation-error divergence limit of every robot, ``(..., N)`` (m).

    A follower's ``|L_d - L|`` diverges beyond ``max_error_factor L_d``; the
    leader's ``|(e_1, e_2)|`` of (32) beyond ``max_error_factor max L_d`` (the
    formation's largest separation; ``max_error_factor`` m for a lone robot).
    ``is_root``: ``(N,)``; ``sep_d``: ``(..., N)`` desired separations.
    """
    N = np.shape(is_root)[-1]
    return max_error_factor * np.where(is_root, np.max(sep_d, axis=-1, keepdims=True) if N > 1 else 1.0, sep_d)


@jitable
def formation_error(leader, e1, e2, e3, sep_err, brg_err):
    """The formation error ``|e|`` a robot's reward penalises: for the ``leader``, ``|(e_1, e_2)| + |e_3|``
    of its error (32) to the virtual reference; for a follower ``|L_d - L| + |wrap(Psi_d - Psi)|``
    (eqs. 5-6). Element-wise (m + rad)."""
    return select(leader, np.sqrt(e1 * e1 + e2 * e2) + np.abs(e3), np.abs(sep_err) + np.abs(brg_err))


@jitable
def reward_terms(form, tau_r, tau_l, collided, tau_max_sq, w_f, w_e, w_c):
    """The named reward terms of a robot: ``(-w_f |e|, -w_e (tau_R^2 + tau_L^2) / tau_max^2, -w_c [collided])``
    (``form`` = :func:`formation_error`); the reward is their sum. Element-wise."""
    effort = (tau_r * tau_r + tau_l * tau_l) / tau_max_sq
    return -w_f * form, -w_e * effort, -w_c * select(collided, 1.0, 0.0)


@jitable
def observation_row(root, first, L_m, psi_m, L_d, psi_d, v_m, w_m, theta, lv_m, lw_m, ltheta, ltau_r, ltau_l, s_j,
                    theta_s, e1, e2, e3, v_r, w_r, vd_r, wd_r, vdd_r, wdd_r):
    """One robot's observation: the 24 fields of :data:`.layouts.OBSERVATION_FIELDS`, in that order.

    Args (element-wise, any broadcastable shapes): ``root`` (the formation leader) and ``first`` (robot 0,
    whose row carries the reference error) flags; the measured separation and bearing ``L_m``, ``psi_m``
    to the own leader (eqs. 5-6, noisy; replaced by 0 for the root), the desired ``L_d``, ``psi_d``; the
    own measured ``v_m``, ``w_m`` and wrapped heading ``theta``; the leader's broadcast ``lv_m``, ``lw_m``,
    ``ltheta`` and last torques ``ltau_r``, ``ltau_l`` (Remark 3; replaced by 0, and by the own heading,
    for the root); the sensed obstacle ``s_j``, ``theta_s``; the leader's error ``(e1, e2, e3)`` to the
    virtual reference (32) (0 in the other rows); the reference's ``(v_r, w_r)`` and their first and
    second derivatives.

    Returns:
        a tuple of the 24 values (float), ``separation`` ... ``is_root``.
    """
    return (select(root, 0.0, L_m), select(root, 0.0, psi_m), L_d, psi_d, v_m, w_m, theta,
            select(root, 0.0, lv_m), select(root, 0.0, lw_m), select(root, theta, ltheta),
            select(root, 0.0, ltau_r), select(root, 0.0, ltau_l), s_j, theta_s,
            select(first, e1, 0.0), select(first, e2, 0.0), select(first, e3, 0.0),
            v_r, w_r, vd_r, wd_r, vdd_r, wdd_r, select(root, 1.0, 0.0))
