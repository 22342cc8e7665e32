"""Reference policies: the paper's analytic controllers, runnable in the env.

==================  =============================================================
name                controller
==================  =============================================================
``nn_rise``         this paper: leader (32)-(33)+(35), followers (7)-(10) with
                    (13), (19)-(21), (30), (31) (:class:`NNRISEPolicy`)
``nn``              the comparison NN controller of [15]:
                    ``τ̄ = Ŵᵀσ(Vᵀx̂) + (k_s+1) e_c`` (:class:`NNPolicy`)
``computed_torque`` computed torque with the TRUE model (reads ``env.config``):
                    an upper bound, not in the paper (:class:`ComputedTorquePolicy`)
``mpc``             model-predictive reference (not in the paper; the ``mpc``
                    extra): a receding-horizon QP per follower tracking its
                    slot with clearance constraints, NN/RISE inner loop
                    (:class:`.mpc.MPCPolicy`)
==================  =============================================================

Obstacle avoidance (Section III) is an option of the follower laws of every
controller: ``avoidance="paper"`` ((37)-(46) as printed), ``"shifted_setpoint"``
((10) about the shifted set point (37), optionally capped / with side
hysteresis), ``"stabilised"`` (a bounded lateral set-point shift with a kept
side, (10) about it and a safety term on ``v_c``;
``FormationPolicy._avoid_stabilised``) or ``None``; the default ``"auto"`` is
``"paper"`` when the scenario has circles or walls and ``None`` otherwise
(``"auto_shifted"`` / ``"auto_stabilised"`` likewise). The ``stabilised*``
variants use ``"auto_stabilised"``; the earlier capped/hysteretic
``shifted_setpoint`` avoidance is still available as
``make(..., avoidance="auto_shifted", shift_max=0.3, side_hysteresis=0.3)``.

Usage::

    import rise_formation_env as rfe
    from rise_formation_env import controllers

    env = rfe.parallel_env("paper_scenario1_ideal")
    pol = controllers.make("nn_rise", env, variant="stabilised")
    obs, infos = env.reset(seed=0)
    pol.reset(seed=0)
    while env.agents:
        obs, rew, term, trunc, infos = env.step(pol.act(obs))

Gains default to Section IV; they are overridden, in this order, by the
variant, by ``env.config.controller.params`` (when ``env.config.controller``
names the same controller) and by ``make(..., **params)``. Unknown names raise
``ValueError`` naming them. The pure laws are in :mod:`.laws`.
"""

from __future__ import annotations

from typing import Any, Mapping

from . import sample_kernel as _kernels
from ..sim.backends import resolve_backend
from ..sim.config import did_you_mean
from ..sim import tracking_laws as _tracking
from . import laws
from .policies import (
    AVOIDANCE_GAINS,
    CT_GAINS,
    KINEMATIC_GAINS,
    NN_GAINS,
    RISE_GAINS,
    ComputedTorquePolicy,
    FormationPolicy,
    NNPolicy,
    NNRISEPolicy,
    check_params,
)
from .mpc import MPCPolicy  # OSQP is imported when one is built (the mpc extra)

__all__ = [
    "make",
    "available",
    "default_variant",
    "RECOMMENDED_VARIANTS",
    "validate_controller",
    "VARIANTS",
    "FormationPolicy",
    "NNRISEPolicy",
    "NNPolicy",
    "ComputedTorquePolicy",
    "MPCPolicy",
    "laws",
    "KINEMATIC_GAINS",
    "AVOIDANCE_GAINS",
    "NN_GAINS",
    "RISE_GAINS",
    "CT_GAINS",
]

_REGISTRY = {"nn_rise": NNRISEPolicy, "nn": NNPolicy, "computed_torque": ComputedTorquePolicy, "mpc": MPCPolicy}

#: obstacle avoidance of the stabilised variants (FormationPolicy._avoid_stabilised;
#: identical to law (10) away from obstacles and robots)
_STABLE_AVOID = {"avoidance": "auto_stabilised"}

#: the kinematic switch of the *_chain variants: (7)-(10), (8) about the trailing slot
#: (laws.trailing_slot_terms), string-stable down a deep formation tree (columns, long wedge arms)
_CHAIN = {"trailing_slot": True}

#: the torque-law switches of the stabilised NN/RISE variants with the kinematic side's avoidance
_STABLE_RISE = {**_tracking.STABLE_RISE, **_STABLE_AVOID}
_TL = _tracking.TORQUE_LAW_VARIANTS  # the torque-law part of every variant (shared with action.inner_loop)

#: variant name -> parameter overrides, per controller (documented in the class docstrings): the torque-law
#: part (:data:`rise_formation_env.sim.tracking_laws.TORQUE_LAW_VARIANTS`, also the variants of the env's
#: torque inner loop) plus the kinematic switches (avoidance) of the stabilised variants.
VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "nn_rise": {
        **{k: dict(v) for k, v in _TL["nn_rise"].items()},
        "stabilised": {**_TL["nn_rise"]["stabilised"], **_STABLE_AVOID},
        # knn_avoidance: only acts with obstacles.sensing k_nearest (NNRISEPolicy docstring)
        "stabilised_high_gain": {**_TL["nn_rise"]["stabilised_high_gain"], **_STABLE_AVOID, "knn_avoidance": True},
        "stabilised_chain": {**_TL["nn_rise"]["stabilised_high_gain"], **_STABLE_AVOID, "knn_avoidance": True,
                             **_CHAIN},
        # knn_gap: passing side and shift from the free lanes among all k sensed points (k_nearest only)
        "stabilised_gap": {**_TL["nn_rise"]["stabilised_high_gain"], **_STABLE_AVOID, "knn_avoidance": True,
                           "knn_gap": True},
    },
    "nn": {
        **{k: dict(v) for k, v in _TL["nn"].items()},
        "stabilised": {**_TL["nn"]["stabilised"], **_STABLE_AVOID},
        "stabilised_high_gain": {**_TL["nn"]["stabilised_high_gain"], **_STABLE_AVOID},
        "stabilised_chain": {**_TL["nn"]["stabilised_high_gain"], **_STABLE_AVOID, **_CHAIN},
    },
    "computed_torque": {**{k: dict(v) for k, v in _TL["computed_torque"].items()}, "stabilised": dict(_STABLE_AVOID),
                        "stabilised_chain": {**_STABLE_AVOID, **_CHAIN}},
    # one variant: "paper" is the package's default-variant name; the MPC is not in the paper. Its inner
    # torque law is nn_rise with stabilised_high_gain's switches (the printed one diverges), no avoidance
    # law (the MPC keeps the clearance itself)
    "mpc": {"paper": dict(_TL["nn_rise"]["stabilised_high_gain"])},
}


#: The variant to run when the printed laws diverge: per controller, the one the reproduction
#: report recommends (see :func:`default_variant`; ``rise-formation evaluate`` prints the command).
RECOMMENDED_VARIANTS: dict[str, str] = {
    "nn_rise": "stabilised_high_gain",
    "nn": "stabilised_high_gain",
    "computed_torque": "stabilised",
}


def default_variant(name: str, config: Any = None) -> str:
    """The variant a controller runs with when none is named.

    The scenario's own choice when it names this controller (``controller:`` block,
    :class:`~rise_formation_env.sim.config.ControllerConfig`: the paper scenarios ask for
    ``paper``, the printed laws, on purpose; ``rl_followers`` for
    ``stabilised_high_gain``), else ``paper``. The printed laws diverge in this plant
    (the reproduction report says why); the working variant is
    :data:`RECOMMENDED_VARIANTS`, always opt-in.
    """
    cc = getattr(config, "controller", None)
    if cc is not None and cc.name == name:
        return cc.variant
    return "paper"


def available() -> dict[str, list[str]]:
    """Registered controller names and their variants."""
    return {name: list(v) for name, v in VARIANTS.items()}


def validate_controller(name: Any, variant: Any = "paper", params: Mapping[str, Any] | None = None,
                        field: str = "params") -> dict[str, Any]:
    """Check a controller choice without an env (``ScenarioConfig.controller`` does, at construction).

    ``name`` and ``variant`` against :data:`VARIANTS` (an unknown one gets a
    close-match suggestion), every parameter against the controller's gain
    tables (known name, finite, in range; ``backend`` one of ``numba``,
    ``numpy``). Returns the merged parameters (variant, then ``params``).

    Raises:
        ValueError: naming ``name``, ``variant`` or ``<field>.<parameter>`` and what is allowed.
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"name: unknown controller {name!r}{did_you_mean(name, _REGISTRY)}; one of {sorted(_REGISTRY)}")
    if not isinstance(variant, str) or variant not in VARIANTS[name]:
        raise ValueError(f"variant: unknown variant {variant!r} of controller {name!r}"
                         f"{did_you_mean(variant, VARIANTS[name])}; one of {list(VARIANTS[name])}")
    params = dict(params or {})
    backend = params.pop("backend", None)
    if backend is not None:
        resolve_backend(backend, f"{field}.backend")  # checked by the one selection (backends.py)
    merged = dict(VARIANTS[name][variant])
    merged.update(params)
    allowed: dict[str, Any] = {}
    for t in _REGISTRY[name].gain_tables:
        allowed.update(t)
    split = getattr(_REGISTRY[name], "split_params", None)
    if split is not None:  # a controller's own parameters (mpc) are checked by it
        own, merged = split(merged, field=field)
        return {**check_params(name, allowed, merged, field=field), **own}
    return check_params(name, allowed, merged, field=field)


def make(name: str, env: Any, variant: str | None = None, robots: Any = None, *, physical_actions: bool = False,
         **params: Any) -> FormationPolicy:
    """Build a reference policy for ``env``.

    Args:
        name: one of :func:`available`.
        env: the env face (PettingZoo ``parallel_env`` or a vector env) whose
            ``observation_layout``, ``graph``, ``config`` and ``dt_control`` it uses.
        variant: a variant of that controller (``paper`` = as printed); ``None``:
            :func:`default_variant` (the scenario's ``controller.variant`` when it
            names this controller, else ``paper``). The printed laws diverge in this
            plant by design of the reproduction; :data:`RECOMMENDED_VARIANTS` run.
        robots: names of the robots to drive (default: ``env.possible_agents``).
        physical_actions: hand out physical commands even when the scenario has
            ``action.normalize: true``. By default the policy acts in the env's
            action space: the laws' float32 physical command ``u`` (clipped to its
            bound ``high``) becomes ``u / high`` (float64) on a normalised scenario,
            which the env maps back to ``float32(high * a) = u`` (the same
            trajectory bit for bit; :mod:`rise_formation_env.sim.action_map`).
        **params: gain/switch overrides by name; ``backend="numba"|"numpy"``
            picks the implementation of the control sample (default numba,
            :mod:`.sample_kernel`; both agree to rounding).

    Returns:
        A policy with ``reset(seed)``, ``act(obs_dict)``, ``reset_batch(mask, seeds)``
        and ``act_batch(obs (E, K, obs_dim))``. Call ``reset`` after ``env.reset``.

    Raises:
        ValueError: unknown controller, variant or parameter (named in the message,
            with the closest valid name when there is one).
    """
    if name not in _REGISTRY:
        raise ValueError(f"controller: unknown controller {name!r}{did_you_mean(name, _REGISTRY)}; "
                         f"one of {sorted(_REGISTRY)}")
    if variant is None:
        variant = default_variant(name, getattr(env, "config", None))
    if variant not in VARIANTS[name]:
        raise ValueError(f"variant: unknown variant {variant!r} of controller {name!r}"
                         f"{did_you_mean(variant, VARIANTS[name])}; one of {list(VARIANTS[name])}")
    merged: dict[str, Any] = dict(VARIANTS[name][variant])
    cc = getattr(getattr(env, "config", None), "controller", None)
    if cc is not None and cc.name == name and cc.params:
        merged.update(cc.params)
    merged.update(params)
    pol = _REGISTRY[name](env, robots=robots, variant=variant, physical_actions=physical_actions, **merged)
    pol.reset()
    return pol
