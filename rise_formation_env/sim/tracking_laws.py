"""The velocity-tracking torque laws: what tracks a commanded ``v_c`` with wheel torques.

The torque controllers of the paper -- the NN/RISE law (19)-(21) with the gains (30) and
Section IV's ``α(t)``, the NN controller of [15] -- and computed torque (not in the paper) all
take a commanded body velocity ``v_c = (v_c, ω_c)`` and the measured ``v̄ = (v, ω)`` and return
``τ̄`` (wheel torques ``τ = B̄⁻¹ τ̄``, :func:`rise_formation_env.sim.dynamics.wheel_torque_pair`).
Two callers compose them:

* the reference policies (:mod:`rise_formation_env.controllers`): in ``action.mode: torque`` the
  kinematic law (10)/(33) gives ``v_c`` every control sample and the torque law runs at that
  sample;
* the simulator's torque inner loop of ``action.mode: velocity`` (``action.inner_loop``:
  ``nn_rise``, ``nn``, ``computed_torque``; :func:`torque_inner_step`, and its scalar form in
  :mod:`.step_kernel`): the command an agent or a reference policy holds over a control sample is
  tracked by the same law at every physics step.

The laws live here, in the simulator layer, because the plant's inner loop needs them and the
simulator never imports the controllers (imports point down, ``docs/ARCHITECTURE.md``);
:mod:`rise_formation_env.controllers.laws` re-exports the same function objects, so each equation
is written once and both callers (and both backends: numpy on arrays, numba on scalars) run it.
With them: the NN input ``x̂`` of (19) (:func:`nn_input_terms`), the Section IV constants of the NN,
RISE and computed-torque laws (:data:`NN_GAINS`, :data:`RISE_GAINS`, :data:`CT_GAINS`) and the
torque-law part of each named variant (:data:`TORQUE_LAW_VARIANTS`; the controllers add their
kinematic switches), shared by the policies and the inner loop.

Every ``*_terms`` function is :func:`~rise_formation_env.sim.elementwise.jitable`: components as
separate arguments and return values, branches as :func:`~rise_formation_env.sim.elementwise.select`
or an ``if`` on a configuration bool; scalars or broadcastable ``(...)`` arrays.

The inner loop (``action.inner_loop`` other than ``pi``), one physics step ``dt`` of robot ``j``
(:func:`torque_inner_step`; ``docs/MODEL.md``, "Torque inner loop"):

1. ``e_c = v_c - v̄`` (11) with the held command and the true ``v̄`` (as the PI loop: the sensor
   noise of the observations is drawn per control sample; the inner loop is part of the actuator);
   ``e_c(0)`` of (21) is its value at the first physics step of the episode;
2. ``v̇_c = v̈_c = 0``: the command is a zero-order hold, constant between control samples;
3. ``nn_rise`` / ``nn``: ``x̂ = [1, v_c, v̇_c, v̈_c, θ_j, v̄_j]`` (the 10 inputs of the leader's NN
   in (19), for every robot: with ``v̇_c`` given, the function the NN approximates,
   ``M̄ v̇_c + V̄m v_c + F̄(v̄)``, depends on the robot's own state only; the follower's extra inputs
   carry its leader's state because (10)'s ``v̇_c`` does), ``V`` drawn per robot at reset from the
   environment's stream ``STREAM_INNER`` (``U(-1, 1)/√10``), ``Ŵ(0) = 0``, ``f̂ = Ŵᵀσ(Vᵀx̂)``;
   the tuning law (31), ``β1`` (30) and ``α(t)`` with the kinematic error ``‖e‖ = 0`` (the inner loop
   does not see the formation: it tracks a velocity); ``nn_rise``: ``τ̄ = f̂ + μ`` (20)-(21);
   ``nn``: ``τ̄ = f̂ + (k_s + 1) e_c``; ``computed_torque``: ``τ̄ = M̄ K e_c + V̄m v_c + F̄(v̄)`` with the
   true model;
4. ``τ = B̄⁻¹ τ̄`` clipped to ``robot.tau_max``; ``anti_windup`` holds the RISE integral and ``Ŵ``
   while a wheel torque exceeds it; forward Euler over ``dt`` of the states.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from . import dynamics
from .elementwise import clip, jitable, minimum, select, sign
from .elementwise import sigmoid as _sigmoid_s

__all__ = [
    "NN_INPUTS",
    "NN_INPUTS_LEADER",
    "nn_input_terms",
    "beta1_terms",
    "alpha_terms",
    "nn_hidden_terms",
    "nn_weight_rate_terms",
    "nn_weight_step_terms",
    "velocity_tracking_error_terms",
    "torque_saturated_terms",
    "rise_sign_terms",
    "rise_integrand_terms",
    "rise_integral_terms",
    "rise_feedback_terms",
    "rise_torque_terms",
    "nn_comparison_torque_terms",
    "computed_torque_terms",
    "NN_GAINS",
    "RISE_GAINS",
    "CT_GAINS",
    "STABLE_RISE",
    "TORQUE_LAW_VARIANTS",
    "INNER_LOOPS",
    "INNER_LOOP_CODES",
    "inner_loop_gains",
    "resolve_inner_loop",
    "InnerState",
    "torque_inner_step",
]

#: length of the NN input ``x̂`` of (19): a follower's (the leader's 10 are zero padded to it)
NN_INPUTS = 16
#: the leader's inputs ``[1, v_c, v̇_c, v̈_c, θ_i, v̄_i]`` (Section II-D); also the inner loop's, for every robot
NN_INPUTS_LEADER = 10


@jitable
def nn_input_terms(root, vc1, vc2, vcd1, vcd2, vcdd1, vcdd2, theta, v, omega, v_i, omega_i, tau_i1, tau_i2, theta_i,
                   e1, e2, e3):
    """The NN input ``x̂`` of eq. (19), :data:`NN_INPUTS` components.

    Follower: ``[1, v_c, v̇_c, v̈_c, θ_j, v̄_i, τ̄_i, θ_i, e_j]``; leader (``root``): ``[1, v_c, v̇_c, v̈_c,
    θ_i, v̄_i]`` with its own ``v̄ = (v, ω)``, zero padded. ``tau_i``: the leader's broadcast torques.
    Returns a 16-tuple (numpy: broadcast and stack it on the last axis)."""
    return (1.0, vc1, vc2, vcd1, vcd2, vcdd1, vcdd2, theta,
            select(root, v, v_i), select(root, omega, omega_i),
            select(root, 0.0, tau_i1), select(root, 0.0, tau_i2), select(root, 0.0, theta_i),
            select(root, 0.0, e1), select(root, 0.0, e2), select(root, 0.0, e3))


@jitable
def beta1_terms(W_norm, e_norm, ec_norm, K_beta, K_W, K_e, K_We, K_ec, bounded, beta1_max):
    """``β1(t)`` of eq. (30), taken with equality:
    ``K_β + K_W ‖Ŵ‖_F + K_e ‖e‖ + K_We ‖e‖ ‖Ŵ‖_F + K_ec ‖e_c‖``, then ``min(·, beta1_max)`` if
    ``bounded`` (variant ``bounded_beta``). Scalars or ``(...)``."""
    b = K_beta + K_W * W_norm + K_e * e_norm + K_We * e_norm * W_norm + K_ec * ec_norm
    if bounded:
        b = minimum(b, beta1_max)
    return b


@jitable
def alpha_terms(ec_norm, e_norm, W_term, F, sqrt_N_h, beta2, alpha0, K_W, K_e, K_We, K_ec):
    """``α(t) = α0 + α1(t)`` as printed in Section IV (``sqrt_N_h = √N_h``):
    ``α0 + (K_W √N_h F ‖e_c‖ + K_ec (10 + 2.5‖e‖) + K_e (8 + 2.5‖e‖)
    + K_We ((8 + 2.5‖e‖) W_term + F √N_h ‖e_c‖ ‖e‖)) / β2``. Scalars or ``(...)``."""
    g = 2.5 * e_norm
    a1 = (
        K_W * sqrt_N_h * F * ec_norm
        + K_ec * (10.0 + g)
        + K_e * (8.0 + g)
        + K_We * ((8.0 + g) * W_term + F * sqrt_N_h * ec_norm * e_norm)
    ) / beta2
    return alpha0 + a1


@jitable
def nn_hidden_terms(z):
    """Hidden unit ``h`` of eq. (19): ``σ̂_h = σ(z_h)`` with ``z_h = (Vᵀ x̂)_h = Σ_a V_ah x̂_a`` summed by the
    caller; ``σ`` the logistic sigmoid (:func:`rise_formation_env.sim.elementwise.sigmoid`). Scalars or ``(...)`` (e.g. ``(..., N_h)``)."""
    return _sigmoid_s(z)


@jitable
def nn_weight_rate_terms(sigma_h, ec1, ec2, W_h1, W_h2, F, sigma_mod, kappa_e, ec_norm, leaky):
    """Row ``h`` of the tuning law (31): ``Ŵ̇_h = F σ̂_h e_cᵀ`` (``F = F_j I``, a scalar gain), and with
    ``leaky`` (a Python/numba bool) the sigma-/e-modification ``- F (σ_mod + κ_e ‖e_c‖) Ŵ_h``.

    ``sigma_h``: ``σ̂_h``; ``ec1, ec2``: ``e_c``; ``W_h1, W_h2``: row ``h`` of ``Ŵ`` (``(N_h, 2)``, unused
    unless ``leaky``); ``ec_norm = ‖e_c‖``. Scalars or broadcastable ``(...)``; returns ``(Ŵ̇_h1, Ŵ̇_h2)``.
    """
    Fs = F * sigma_h
    r1 = Fs * ec1
    r2 = Fs * ec2
    if leaky:
        Fl = F * (sigma_mod + kappa_e * ec_norm)
        r1 = r1 - Fl * W_h1
        r2 = r2 - Fl * W_h2
    return r1, r2


@jitable
def nn_weight_step_terms(W, W_dot, dt):
    """One step of (31), forward Euler, per entry: ``Ŵ(t+Δt) = Ŵ(t) + Δt Ŵ̇(t)`` (``Δt``: a policy's control
    sample, or the physics step of the env's torque inner loop). Scalars or ``(...)``."""
    return W + dt * W_dot


@jitable
def velocity_tracking_error_terms(vc1, vc2, v, omega):
    """Velocity tracking error ``e_c = v_c - v̄`` of eqs. (11)/(34), component form. Scalars or ``(...)``;
    returns ``(e_c1, e_c2)``."""
    return vc1 - v, vc2 - omega


@jitable
def torque_saturated_terms(tau_R, tau_L, high_R, high_L):
    """Anti-windup test (not in the paper): a wheel torque exceeds its bound, ``|τ_R| > high_R or
    |τ_L| > high_L``. Scalars or ``(...)``; returns a bool (array)."""
    return (np.abs(tau_R) > high_R) | (np.abs(tau_L) > high_L)


@jitable
def rise_sign_terms(ec, has_phi, phi):
    """``sgn(e_c)`` of eq. (21) (``sgn(0) = 0``), or ``sat(e_c / φ) = clip(e_c / φ, -1, 1)`` with a boundary
    layer ``φ > 0`` if ``has_phi``. Scalars or ``(...)``."""
    if has_phi:
        return clip(ec / phi, -1.0, 1.0)
    return sign(ec)


@jitable
def rise_integrand_terms(ec, alpha, beta1, beta2, k_s, has_phi, phi):
    """Integrand of eq. (21), one entry: ``(k_s+1) α e_c + (β1 + β2) sgn(e_c)`` (:func:`rise_sign_terms`).
    Scalars or broadcastable ``(...)``."""
    return (k_s + 1.0) * alpha * ec + (beta1 + beta2) * rise_sign_terms(ec, has_phi, phi)


@jitable
def rise_integral_terms(integral, ec, alpha, beta1, beta2, k_s, dt, has_phi, phi):
    """One step of the RISE integral of eq. (21), forward Euler, one entry:
    ``I(t+Δt) = I(t) + Δt ((k_s+1) α e_c + (β1 + β2) sgn(e_c))``. Scalars or broadcastable ``(...)``."""
    return integral + dt * rise_integrand_terms(ec, alpha, beta1, beta2, k_s, has_phi, phi)


@jitable
def rise_feedback_terms(ec, ec0, integral, k_s):
    """RISE term ``μ`` of eq. (21), one entry: ``(k_s + 1)(e_c(t) - e_c(0)) + I(t)`` (``I`` the state of
    :func:`rise_integral_terms`). Scalars or broadcastable ``(...)``."""
    return (k_s + 1.0) * (ec - ec0) + integral


@jitable
def rise_torque_terms(f_hat, mu):
    """NN/RISE torque of eqs. (20)/(35), one entry: ``τ̄ = f̂ + μ``. Scalars or ``(...)``."""
    return f_hat + mu


@jitable
def nn_comparison_torque_terms(f_hat, ec, k_s):
    """Torque of the comparison NN controller of [15], one entry: ``τ̄ = f̂ + (k_s + 1) e_c``. Scalars or ``(...)``."""
    return f_hat + (k_s + 1.0) * ec


@jitable
def computed_torque_terms(M11, M12, M21, M22, Vm11, Vm12, Vm21, Vm22, fr1, fr2, vc1, vc2, vcd1, vcd2, ec1, ec2,
                          K1, K2):
    """Computed torque with the true model (not in the paper), component form:
    ``τ̄ = M̄ (v̇_c + K e_c) + V̄m v_c + F̄(v̄)``, ``M̄ = [[M11, M12], [M21, M22]]``, ``V̄m`` likewise,
    ``F̄ = (fr1, fr2)``, ``K = diag(K1, K2)``. Scalars or broadcastable ``(...)``; returns ``(τ̄1, τ̄2)``."""
    a1 = vcd1 + K1 * ec1
    a2 = vcd2 + K2 * ec2
    t1 = M11 * a1 + M12 * a2
    t2 = M21 * a1 + M22 * a2
    t1 = t1 + Vm11 * vc1 + Vm12 * vc2
    t2 = t2 + Vm21 * vc1 + Vm22 * vc2
    return t1 + fr1, t2 + fr2


# ---------------------------------------------------------------------------
# Section IV constants and the torque-law part of the named variants
# ---------------------------------------------------------------------------

#: NN of Section IV (MODEL.md): N_h = 5, F = 10, tuning (31) with opt-in leakage.
NN_GAINS: dict[str, Any] = {
    "k_s": 35.0,
    "leader_k_s": 35.0,
    "F": 10.0,
    "N_h": 5,
    "sigma_mod": 0.0,
    "kappa_e": 0.0,
    # conditional integration: freeze the integral states (RISE integral, W_hat)
    # of a robot while its wheel torque exceeds the action bound (not in the paper)
    "anti_windup": False,
}

#: RISE (21), beta1 (30), alpha (Section IV).
RISE_GAINS: dict[str, Any] = {
    "beta2": 20.0,
    "K_beta": 15.0,
    "K_W": 8.0,
    "K_e": 15.0,
    "K_We": 8.0,
    "K_ec": 10.0,
    "alpha0": 5.0,
    # "printed" (Section IV formula) or "constant" (alpha = alpha0)
    "alpha_mode": "printed",
    # the formula's ||W_dot||_F as printed ("W_dot") or ||W_hat||_F ("W")
    "alpha_weight_term": "W_dot",
    # upper bound of beta1 (None = unbounded, as printed)
    "beta1_max": None,
    # boundary layer phi of sgn -> sat(e/phi) (None = sgn, as printed)
    "boundary_layer": None,
}

#: Computed torque with the true model (not in the paper).
CT_GAINS: dict[str, Any] = {
    "K_ct": 20.0,  # 1/s, velocity-error gain (both channels)
}

#: the torque-law switches of the ``stabilised`` NN/RISE variants (controllers/__init__.py adds the avoidance)
STABLE_RISE: dict[str, Any] = {
    "alpha_mode": "constant",
    "beta1_max": 30.0,
    "sigma_mod": 0.1,
    "boundary_layer": 0.5,
    "anti_windup": True,
}

#: controller -> variant -> the torque-law overrides of that variant (documented in the policy classes of
#: :mod:`rise_formation_env.controllers.policies`; the controllers' ``VARIANTS`` add their kinematic
#: switches, e.g. the avoidance of ``stabilised``). The variants of ``action.inner_loop``.
TORQUE_LAW_VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "nn_rise": {
        "paper": {},
        "alpha_w_norm": {"alpha_weight_term": "W"},
        "constant_alpha": {"alpha_mode": "constant"},
        "bounded_beta": {"beta1_max": 30.0},
        "sigma_mod": {"sigma_mod": 0.1},
        "e_mod": {"kappa_e": 0.1},
        "boundary_layer": {"boundary_layer": 0.5},
        "anti_windup": {"anti_windup": True},
        "stabilised": dict(STABLE_RISE),
        "stabilised_high_gain": dict(STABLE_RISE, k_s=100.0, leader_k_s=100.0),
    },
    "nn": {
        "paper": {},
        "sigma_mod": {"sigma_mod": 0.1},
        "e_mod": {"kappa_e": 0.1},
        "stabilised": {"sigma_mod": 0.1, "anti_windup": True},
        "stabilised_high_gain": {"sigma_mod": 0.1, "anti_windup": True, "k_s": 100.0, "leader_k_s": 100.0},
    },
    "computed_torque": {"paper": {}},
}


# ---------------------------------------------------------------------------
# The torque inner loop of action.mode: velocity (action.inner_loop)
# ---------------------------------------------------------------------------

#: ``action.inner_loop`` values: ``pi`` (the PI velocity loop, :func:`.dynamics.pi_velocity_loop`) or a torque law
INNER_LOOPS = ("pi", "nn_rise", "nn", "computed_torque")
#: their codes in the compiled step's scalar table (``layouts.SC`` field ``inner``)
INNER_LOOP_CODES = {name: k for k, name in enumerate(INNER_LOOPS)}


def inner_loop_gains(name: str) -> dict[str, Any]:
    """The Section IV parameters of the torque inner loop ``name`` (``nn_rise``: :data:`NN_GAINS` and
    :data:`RISE_GAINS`; ``nn``: :data:`NN_GAINS`; ``computed_torque``: :data:`CT_GAINS`; ``pi``: none --
    its gains are ``action.inner_kp``, ``action.inner_ki``)."""
    return {"pi": {}, "nn_rise": {**NN_GAINS, **RISE_GAINS}, "nn": dict(NN_GAINS),
            "computed_torque": dict(CT_GAINS)}[name]


def resolve_inner_loop(name: str, variant: str, params: Mapping[str, Any]) -> dict[str, Any]:
    """The effective parameters of an inner loop: Section IV, then the variant's overrides
    (:data:`TORQUE_LAW_VARIANTS`), then ``params``. Names are checked by the config
    (:class:`~rise_formation_env.sim.config.ActionConfig`), values by the controllers' check."""
    out = inner_loop_gains(name)
    if name != "pi":
        out.update(TORQUE_LAW_VARIANTS[name][variant])
    out.update(params)
    return out


class InnerState:
    """Offsets into one robot's packed inner-loop state row (``FormationCore.inner_state[e, j]``).

    ``W`` ``(N_h, 2)`` row-major at ``w``; ``V`` ``(10, N_h)`` row-major (input ``a``, unit ``h`` at
    ``v + a N_h + h``); the RISE integral (2) at ``rise``; ``e_c(0)`` (2) at ``ec0``; then the compiled
    step's scratch (``σ`` (N_h) at ``sig``, ``Ŵ̇`` (2 N_h) at ``wdot``, ``x̂`` (10) at ``x``; the compiled
    stages allocate nothing). ``n``: the row's length.
    """

    def __init__(self, N_h: int):
        self.N_h = Nh = int(N_h)
        self.w = 0
        self.v = 2 * Nh
        self.rise = self.v + NN_INPUTS_LEADER * Nh
        self.ec0 = self.rise + 2
        self.sig = self.ec0 + 2
        self.wdot = self.sig + Nh
        self.x = self.wdot + 2 * Nh
        self.n = self.x + NN_INPUTS_LEADER


def torque_inner_step(code: int, g: Mapping[str, Any], st: np.ndarray, first: np.ndarray, vc1, vc2, th, v, w, m, m22,
                      a, R, r, mu: np.ndarray, root: np.ndarray, tau_max: float, dt: float):
    """One physics step of the torque inner loop (module docstring), numpy, in place on the state rows.

    Args:
        code: :data:`INNER_LOOP_CODES` of ``nn_rise``, ``nn`` or ``computed_torque``.
        g: the resolved parameters (:func:`resolve_inner_loop`).
        st: ``(E, N, InnerState(N_h).n)`` packed state, updated in place.
        first: ``(E, 1)`` bool, the first physics step of the episode (``e_c(0)`` is taken).
        vc1, vc2: ``(E, N)`` held command; th, v, w: ``(E, N)`` true heading (wrapped) and velocities.
        m, m22, a, R, r: per-robot plant parameters (broadcastable to ``(E, N)``); mu: ``(..., 4)``.
        root: ``(N,)`` bool, the formation root (its ``k_s`` is ``leader_k_s``).

    Returns:
        ``(tau_R, tau_L, saturated)``, ``(E, N)``: the wheel torques clipped to ``tau_max`` and whether
        the law asked for more.
    """
    ec1, ec2 = velocity_tracking_error_terms(vc1, vc2, v, w)
    if code == INNER_LOOP_CODES["computed_torque"]:
        cc = dynamics.coriolis_coefficient(w, m, a)
        fr1, fr2 = dynamics.friction_terms(v, w, mu[..., 0], mu[..., 1], mu[..., 2], mu[..., 3])
        K = g["K_ct"]
        t1, t2 = computed_torque_terms(m, 0.0, 0.0, m22, 0.0, -cc, cc, 0.0, fr1, fr2, vc1, vc2, 0.0, 0.0, ec1, ec2, K, K)
        u0, u1 = dynamics.wheel_torque_pair(t1, t2, R, r)
        sat = torque_saturated_terms(u0, u1, tau_max, tau_max)
        return clip(u0, -tau_max, tau_max), clip(u1, -tau_max, tau_max), sat
    lay = InnerState(g["N_h"])
    Nh = lay.N_h
    E, N = st.shape[:2]
    st[..., lay.ec0] = select(first, ec1, st[..., lay.ec0])
    st[..., lay.ec0 + 1] = select(first, ec2, st[..., lay.ec0 + 1])
    W = st[..., lay.w:lay.v].reshape(E, N, Nh, 2)
    V = st[..., lay.v:lay.rise].reshape(E, N, NN_INPUTS_LEADER, Nh)
    # (19): x = [1, v_c, 0, 0, theta, v, w] (the leader's input form, zero v_c rates), sigma, f_hat
    x = nn_input_terms(True, vc1, vc2, 0.0, 0.0, 0.0, 0.0, th, v, w, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    z = V[..., 0, :] * x[0]
    for k in range(1, NN_INPUTS_LEADER):
        z = z + V[..., k, :] * np.asarray(x[k])[..., None]
    sig = nn_hidden_terms(z)  # (E, N, Nh)
    f1 = W[..., 0, 0] * sig[..., 0]
    f2 = W[..., 0, 1] * sig[..., 0]
    for h in range(1, Nh):
        f1 = f1 + W[..., h, 0] * sig[..., h]
        f2 = f2 + W[..., h, 1] * sig[..., h]
    # (31)
    ec_norm = np.sqrt(ec1 * ec1 + ec2 * ec2)
    leaky = bool(g["sigma_mod"] != 0 or g["kappa_e"] != 0)
    Wd1, Wd2 = nn_weight_rate_terms(sig, ec1[..., None], ec2[..., None], W[..., 0], W[..., 1], g["F"], g["sigma_mod"],
                                    g["kappa_e"], ec_norm[..., None], leaky)
    k_s = np.where(root, g["leader_k_s"], g["k_s"])
    if code == INNER_LOOP_CODES["nn"]:  # the controller of [15]
        tb1 = nn_comparison_torque_terms(f1, ec1, k_s)
        tb2 = nn_comparison_torque_terms(f2, ec2, k_s)
    else:  # NN/RISE (20)-(21), beta1 (30), alpha (Section IV), ||e|| = 0
        Wf = W.reshape(E, N, 2 * Nh)
        acc = Wf[..., 0] * Wf[..., 0]
        for k in range(1, 2 * Nh):
            acc = acc + Wf[..., k] * Wf[..., k]
        W_norm = np.sqrt(acc)
        if g["alpha_weight_term"] == "W_dot":
            Wdf = np.stack((Wd1, Wd2), axis=-1).reshape(E, N, 2 * Nh)
            accd = Wdf[..., 0] * Wdf[..., 0]
            for k in range(1, 2 * Nh):
                accd = accd + Wdf[..., k] * Wdf[..., k]
            W_term = np.sqrt(accd)
        else:
            W_term = W_norm
        if g["alpha_mode"] == "printed":
            alpha = alpha_terms(ec_norm, 0.0, W_term, g["F"], np.sqrt(Nh), g["beta2"], g["alpha0"], g["K_W"], g["K_e"],
                                g["K_We"], g["K_ec"])
        else:
            alpha = np.full((E, N), float(g["alpha0"]))
        bounded = g["beta1_max"] is not None
        beta1 = beta1_terms(W_norm, 0.0, ec_norm, g["K_beta"], g["K_W"], g["K_e"], g["K_We"], g["K_ec"], bounded,
                            g["beta1_max"] if bounded else 0.0)
        I1, I2 = st[..., lay.rise], st[..., lay.rise + 1]
        tb1 = rise_torque_terms(f1, rise_feedback_terms(ec1, st[..., lay.ec0], I1, k_s))
        tb2 = rise_torque_terms(f2, rise_feedback_terms(ec2, st[..., lay.ec0 + 1], I2, k_s))
    u0, u1 = dynamics.wheel_torque_pair(tb1, tb2, R, r)
    sat = torque_saturated_terms(u0, u1, tau_max, tau_max)
    hold = sat if g["anti_windup"] else np.zeros_like(sat)
    if code != INNER_LOOP_CODES["nn"]:
        has_phi = g["boundary_layer"] is not None
        phi = g["boundary_layer"] if has_phi else 1.0
        b2 = g["beta2"]
        st[..., lay.rise] = select(hold, I1, rise_integral_terms(I1, ec1, alpha, beta1, b2, k_s, dt, has_phi, phi))
        st[..., lay.rise + 1] = select(hold, I2, rise_integral_terms(I2, ec2, alpha, beta1, b2, k_s, dt, has_phi, phi))
    Wn = np.stack((nn_weight_step_terms(W[..., 0], Wd1, dt), nn_weight_step_terms(W[..., 1], Wd2, dt)), axis=-1)
    st[..., lay.w:lay.v] = np.where(hold[..., None, None], W, Wn).reshape(E, N, 2 * Nh)
    return clip(u0, -tau_max, tau_max), clip(u1, -tau_max, tau_max), sat
