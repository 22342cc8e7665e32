"""Stateful, batched reference policies built from :mod:`.laws`.

A policy drives ``K`` robots (``policy.agents``) of ``E`` environments. It
reads observation fields *by name* through ``env.observation_layout`` and the
static configuration the interface allows (the formation graph, ``d``, ``R``,
``r``, the control sample ``env.dt_control``, the action bounds, gains from
``env.config.controller.params``); it never reads the simulator state. Only
:class:`ComputedTorquePolicy` reads the *true* plant parameters from
``env.config`` (it is a model-knowledge upper bound, not one of the paper's
controllers).

Per robot the policy keeps (arrays shaped ``(E, K, ...)``, reset with the
episode): the NN output weights ``Ŵ`` (``Ŵ(0) = 0``) and the fixed input
weights ``V`` (drawn per robot from the policy's own seeded
``np.random.Generator``, ``U(-1, 1)/√n_in``), the RISE integral and
``e_c(0)``, the reference heading ``θ_jr`` (``θ_jr(0) = θ_i(0)``, integrated
with eq. (8) every control sample, wrapped), the two previous ``v_c`` for the
backward difference (18), and the obstacle-avoidance state (integral of (46),
previous ``s_j``/``θ_js``, the side, whether avoidance was active; for
``avoidance="stabilised"`` also the lateral shift ``av_shift``, the latched
threat level, the extra shift grown while held back, the edge point and its
filtered velocity).

One control sample (followers; the root uses (32)-(33) instead of (7)-(10)):

1. ``θ_ij``, ``e_j`` (7) from the measured ``L``, ``Ψ`` and ``θ_jr``;
2. ``v_c`` of (10) -- or, with avoidance on, while ``s_j < s_d`` (46) or (10)
   about the shifted set point (37), or (``"stabilised"``) (10) about a
   laterally shifted set point plus a safety term (``_avoid_stabilised``);
3. ``v̇_c`` analytically with ``v̇_i = 0``, ``v̈_c`` by (18);
4. NN ``f̂ = Ŵᵀσ(Vᵀx̂)`` (19) with ``x̂ = [1, v_c, v̇_c, v̈_c, θ_j, v̄_i, τ_i, θ_i, e_j]``
   (followers, 16) or ``[1, v_c, v̇_c, v̈_c, θ_i, v̄_i]`` (leader, 10; zero padded);
5. torque law: ``τ̄ = f̂ + μ`` (20)-(21) [``nn_rise``], ``τ̄ = f̂ + (k_s+1) e_c``
   [``nn``] or computed torque [``computed_torque``];
6. state updates (forward Euler over ``Δt``): ``Ŵ`` by (31), the RISE
   integral, ``θ_jr`` by (8), the avoidance integral;
7. ``τ = B̄⁻¹ τ̄``, clipped to the action space (non-finite values become 0
   so that a diverging law never hands the env an invalid action; the env
   then reports the divergence in its infos).

In ``action_mode: velocity`` the policy returns the kinematic control
velocity ``v_c`` instead (clipped), and the env's inner loop tracks it
(``action.inner_loop``: the PI loop, or one of these torque laws run by the
env at every physics step on the held command, :mod:`rise_formation_env.sim.tracking_laws`).
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..sim.formation import kinematic_error, reference_heading_rate, wrap_angle
from ..sim.backends import resolve_backend
from ..sim.rng import check_seed

from . import sample_kernel as _kernels
from . import laws
from . import safety
from . import sample_steps

from ..sim import action_map as _action_map
from ..sim import dynamics as _dyn

_wheel_torques = _dyn.wheel_torques  # B^-1 (laws.wheel_torques calls the same dynamics.wheel_torque_pair)


def _stack(*parts: np.ndarray) -> np.ndarray:
    """The components a :mod:`.sample_steps` composition returns, broadcast and stacked on the last axis."""
    return np.stack(np.broadcast_arrays(*parts), axis=-1)

__all__ = [
    "check_params",
    "FormationPolicy",
    "NNRISEPolicy",
    "NNPolicy",
    "ComputedTorquePolicy",
    "KINEMATIC_GAINS",
    "AVOIDANCE_GAINS",
    "NN_GAINS",
    "RISE_GAINS",
    "CT_GAINS",
]

N_IN_FOLLOWER = sample_steps.NN_INPUTS  # the NN input sizes of (19), defined once
N_IN_LEADER = sample_steps.NN_INPUTS_LEADER

#: Section IV kinematic gains; ``seed`` seeds the policy's generator.
KINEMATIC_GAINS: dict[str, Any] = {
    "leader_k1": 10.0,
    "leader_k2": 5.0,
    "leader_k3": 4.0,
    "k1": 5.0,
    "k2": 5.0,
    "k3": 16.5,
    # v_ddot of (18): as printed (no division by dt^2) by default (MODEL.md)
    "vddot_divide_by_dt2": False,
    # the leader's v_ddot: "analytic" (Section II-D: from (33) with v_i_dot = 0,
    # using the reference jerk) or "difference" ((18) as for the followers)
    "leader_vddot": "analytic",
    # followers: (7)-(10) and (8) about the slot on a virtual trailer behind the leader's axle
    # (laws.trailing_slot_terms; not in the paper): the string-stable chain of the *_chain variants
    "trailing_slot": False,
    "seed": 0,
}

#: Section III / IV-B obstacle avoidance.
AVOIDANCE_GAINS: dict[str, Any] = {
    # None (obstacle-free), "paper" (eq. 46), "shifted_setpoint" ((10) about (37))
    # or "stabilised" ((10) about a bounded lateral set-point shift + a safety term
    # on v_c, FormationPolicy._avoid_stabilised); "auto" = "paper" when the scenario has
    # circles or walls, else None; "auto_shifted" / "auto_stabilised" likewise
    # with "shifted_setpoint" / "stabilised"
    "avoidance": "auto",
    "K_L": 0.9,
    "K_psi": 1.5,
    "beta_o": 0.5,
    "kappa": 2.0,
    "G": 3.0,
    "s_d": 1.5,
    # hysteresis (rad) on the side choice sgn(theta_js Psi_d); 0 = printed
    "side_hysteresis": 0.0,
    # a jump of s_j (m) or theta_js (rad) in one sample = a new nearest obstacle
    # (s_hat_dot and the avoidance state restart)
    "obstacle_jump_distance": 0.2,
    "obstacle_jump_angle": 0.5,
    # cap of the shift factor (1/2)(1/s - 1/s_d)^2 of (37) (None = as printed,
    # unbounded as s -> 0); where the cap is active the set point does not move
    # with s, so the rates (41) are zero
    "shift_max": None,
    # --- avoidance="stabilised" only (FormationPolicy._avoid_stabilised; s_d above
    # is its safety distance too) ---
    # look-ahead T_p (s) of the predicted least distance s_p (laws.predicted_distance)
    "look_ahead": 0.5,
    # threat level (laws.threat_level): 0 at s_p >= s_d, 1 at s_p <= s_full (m)
    "s_full": 0.5,
    # lateral set-point shift (m, perpendicular to the direction of travel) at
    # threat level 1; while the safety term holds the follower back it grows
    # further at shift_block_rate (m/s) up to shift_lateral_cap (m)
    "shift_lateral_max": 1.2,
    "shift_block_rate": 2.0,
    "shift_lateral_cap": 3.0,
    # the shift's time constants (s), growing / releasing (the return to the
    # slot, Remark 10), and its rate bound (m/s) (laws.lateral_shift_step)
    "shift_tau_attack": 0.05,
    "shift_tau_release": 0.6,
    "shift_rate_max": 5.0,
    # ... and at most shift_rate_speed times the leader's speed |v_i| (a follower
    # can follow a sideways-moving set point only at a bounded angle to its
    # path: at low speed an unbounded shift rate turns the follower across its path)
    "shift_rate_speed": 1.0,
    # low-pass time constant (s) of the edge point's velocity estimate
    "rate_tau": 0.02,
    # passing side (laws.passing_side / keep_side): away from the obstacle,
    # outward within side_tie (m) of dead ahead; kept for the encounter unless
    # the obstacle has crossed the path by more than side_flip_margin (m)
    "side_tie": 0.1,
    "side_flip_margin": 0.4,
    # law (10) with the position error clipped to |e1| <= error_max_along,
    # |e2| <= error_max_across (m) (laws.saturate_position_error) and, with
    # no_reverse, its forward speed floored at 0
    "error_max_along": 1.0,
    "error_max_across": 1.5,
    "no_reverse": True,
    # safety term on v_c: "projection" (laws.safe_velocity_projection, default)
    # or "speed_cap" (laws.safe_speed_limit); barrier gain speed_k (1/s), stop
    # distance s_stop = body_radius + speed_margin (m, from the disc centre)
    "safety": "projection",
    "speed_k": 6.0,
    "speed_margin": 0.15,
    # --- with obstacles.sensing: k_nearest only (FormationPolicy._avoid_stabilised):
    # use the k nearest obstacle points and robots (threat = the obstacle point of least predicted
    # distance with its measured velocity; CBF filter over every sensed point, controllers/safety.py;
    # set point shifted by the own shift minus the leader's, so a follower ignores its leader's swerve)
    "knn_avoidance": False,
    # QP sweeps of the CBF filter (safety.cbf_project)
    "cbf_sweeps": 8,
    # k_nearest: subtract the leader's broadcast shift from the own set-point shift; the robots
    # channel in the CBF filter
    "knn_compensate": True,
    "cbf_robots": True,
    # low-pass time constant (s) of the leaders' measured lateral deviation (knn_compensate)
    "lead_tau": 0.2,
    # bound (rad/s) of the filtered turn rate |omega_c| (the filter turns at u_y / ahead, ahead = 0.2 m)
    "cbf_omega_max": 6.0,
    # k_nearest: a jump of the threat point restarts its velocity estimate only, not the encounter
    # (side, latched level, extra shift); an encounter starts when the threat level engages.
    # Opt-in: helps some slow stress-suite layouts, hurts some fast ones (NNRISEPolicy, Notes)
    "knn_keep_encounter": False,
    # k_nearest: passing side and shift from the free lanes among all k sensed points
    # (sample_steps.gap_lane_terms): each point the edge of a disc of radius gap_radius (m) behind it, at
    # its closest approach over gap_horizon (s) (static below gap_still m/s), relevant from gap_back (m) behind to gap_ahead (m) ahead;
    # a lane is free gap_margin (m) beyond the body radius; the own lateral position from the lane is
    # low-passed with gap_tau (s); a side wins by more than gap_tie (m); the
    # shift toward the free lane is at most gap_cap (m)
    "knn_gap": False,
    "gap_radius": 0.6,
    "gap_margin": 0.25,
    "gap_horizon": 1.5,
    "gap_still": 0.75,
    "gap_back": 0.3,
    "gap_ahead": 4.0,
    "gap_tie": 0.5,
    "gap_tau": 0.2,
    "gap_cap": 3.5,
    # knn_gap: the side of the free lane nearer the follower's own lateral position (not its slot lane);
    # on a tie the side it is on (its previous shift beyond gap_hold m keeps it through a restart)
    "gap_commit": False,
    "gap_hold": 0.1,
}

# NN_GAINS, RISE_GAINS, CT_GAINS: the torque laws' Section IV constants, defined with the laws
# (rise_formation_env.sim.tracking_laws; the env's torque inner loop reads them too)
from ..sim.tracking_laws import CT_GAINS, NN_GAINS, RISE_GAINS  # noqa: E402

_CHOICES = {
    "leader_vddot": ("analytic", "difference"),
    "avoidance": ("auto", "auto_shifted", "auto_stabilised", None, "paper", "shifted_setpoint", "stabilised"),
    "safety": ("projection", "speed_cap"),
    "alpha_mode": ("printed", "constant"),
    "alpha_weight_term": ("W_dot", "W"),
}


_BOOLS = ("vddot_divide_by_dt2", "trailing_slot", "anti_windup", "no_reverse", "knn_avoidance", "knn_compensate",
          "cbf_robots", "knn_keep_encounter", "knn_gap", "gap_commit")

#: parameters that may be 0 (all others must be > 0)
_ZERO_OK = ("side_hysteresis", "sigma_mod", "kappa_e", "look_ahead", "shift_block_rate", "side_tie",
            "side_flip_margin", "speed_margin", "gap_margin", "gap_back", "gap_tie")


#: upper bound of every numeric gain/parameter (far above any useful value; keeps products finite)
GAIN_LIMIT = 1.0e6
#: upper bound of the NN's hidden-layer size ``N_h``
N_H_MAX = 1000


def check_params(controller: str, allowed: Mapping[str, Any], params: Mapping[str, Any],
                 field: str | None = None) -> dict[str, Any]:
    """``allowed`` updated by ``params``, every value checked; a ``ValueError`` names the parameter
    (as ``"<controller>: <name>"``, or ``"<field>.<name>"`` when ``field`` is given: the config path)."""
    label = (lambda k: f"{field}.{k}") if field else (lambda k: f"{controller}: {k}")
    short = lambda v: f"an integer of {len(str(abs(v)))} digits" if isinstance(v, int) and abs(v) > 10**15 \
        else repr(v)  # noqa: E731
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        from ..sim.config import did_you_mean

        hint = did_you_mean(unknown[0], allowed)
        where = f"{field}: " if field else f"{controller}: "
        raise ValueError(
            f"{where}unknown gain/parameter name(s) {unknown} of {controller!r}{hint}; allowed: {sorted(allowed)}"
        )
    out = dict(allowed)
    out.update(params)
    for k, choices in _CHOICES.items():
        if k in out and out[k] not in choices:
            raise ValueError(f"{label(k)}: one of {list(choices)}, got {out[k]!r}")
    for k, v in out.items():
        if k in _CHOICES or k in _BOOLS:
            continue
        if v is None and k in ("beta1_max", "boundary_layer", "shift_max"):
            continue
        if k == "seed":
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0):
                raise ValueError(f"{label(k)}: an integer >= 0 or None, got {v!r}")
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"{label(k)}: a finite number, got {v!r}")
        try:
            fv = float(v)
        except OverflowError:
            fv = float("inf")
        if not np.isfinite(fv):
            raise ValueError(f"{label(k)}: a finite number in [0, {GAIN_LIMIT:g}], got {short(v)}")
        if k not in _ZERO_OK and fv <= 0:
            raise ValueError(f"{label(k)}: in (0, {GAIN_LIMIT:g}], got {v!r}")
        if not 0 <= fv <= GAIN_LIMIT:
            raise ValueError(f"{label(k)}: in [0, {GAIN_LIMIT:g}], got {short(v)}")
    if "N_h" in out and (int(out["N_h"]) != out["N_h"] or not 1 <= out["N_h"] <= N_H_MAX):
        raise ValueError(f"{label('N_h')}: an integer in [1, {N_H_MAX}], got {out['N_h']!r}")
    for k in _BOOLS:
        if not isinstance(out.get(k, False), (bool, np.bool_)):
            raise ValueError(f"{label(k)}: true or false, got {out[k]!r}")
    if out.get("avoidance") in ("stabilised", "auto_stabilised"):
        if "shift_lateral_cap" in out and out["shift_lateral_cap"] < out["shift_lateral_max"]:
            raise ValueError(f"{label('shift_lateral_cap')}: >= shift_lateral_max ({out['shift_lateral_max']!r}), "
                             f"got {out['shift_lateral_cap']!r}")
        if "s_full" in out and not out["s_full"] < out["s_d"]:
            raise ValueError(f"{label('s_full')}: < s_d ({out['s_d']!r}), got {out['s_full']!r}")
    return out


class FormationPolicy:
    """Shared kinematic loop (7)-(10), (32)-(33), (37)-(46) and NN bookkeeping.

    Subclasses choose the torque law (:meth:`_torque`). Construct through
    :func:`rise_formation_env.controllers.make`.

    Args:
        env: a face with ``observation_layout``, ``graph``, ``config``,
            ``dt_control`` (the PettingZoo env or a vector env).
        robots: names of the robots to drive (default ``env.possible_agents``).
        variant: the variant name (recorded; its parameter overrides are
            applied by ``make``).
        backend: ``"numba"`` (the compiled control sample of :mod:`.sample_kernel`;
            the default when numba imports) or ``"numpy"`` (these laws); see
            ``backend``/``backend_reason`` after construction.
        **params: gains/switches (validated against the class's tables).

    Attributes:
        agents: the driven robot names, in order (``K = len(agents)``).
        params: the effective gains.
    """

    name = "base"
    uses_nn = True
    gain_tables: tuple[Mapping[str, Any], ...] = (KINEMATIC_GAINS, AVOIDANCE_GAINS)

    def __init__(self, env: Any, robots: Sequence[str] | None = None, variant: str = "paper",
                 backend: str | None = None, physical_actions: bool = False, **params: Any):
        allowed: dict[str, Any] = {}
        for t in self.gain_tables:
            allowed.update(t)
        self.params = p = check_params(self.name, allowed, params)
        self.variant = variant
        self.layout: dict[str, slice] = dict(env.observation_layout)
        self.graph = env.graph
        cfg = env.config
        self.config = cfg
        self.dt = float(env.dt_control)
        names = tuple(self.graph.names)
        self.agents: tuple[str, ...] = tuple(robots) if robots is not None else tuple(env.possible_agents)
        pos = {n: k for k, n in enumerate(names)}
        for a in self.agents:
            if a not in pos:
                raise ValueError(f"robots: unknown robot {a!r}; robots are {list(names)}")
        self.index = np.array([pos[a] for a in self.agents], dtype=np.int64)
        self.K = K = len(self.agents)
        self.is_root = self.graph.parent[self.index] < 0  # (K,)
        rc = cfg.robot
        self.d = float(rc.front_distance)
        self.body_radius = float(rc.body_radius)
        self.body_ahead = float(rc.front_distance - rc.body_offset)  # disc centre ahead of the axle
        self.R = float(rc.axle_half_length)
        self.r = float(rc.wheel_radius)
        self.velocity_mode = cfg.action.mode == "velocity"
        if self.velocity_mode:
            self.action_high = np.array([cfg.action.v_max, cfg.action.omega_max])
        else:
            self.action_high = np.array([rc.tau_max, rc.tau_max])
        # the laws compute physical commands (clipped to action_high); on a scenario with
        # action.normalize they are handed out in [-1, 1] (sim/action_map.py), unless the
        # caller asks for physical commands (the faces' built-in policy, a residual's reference)
        self.physical_actions = bool(physical_actions)
        self._action_map = _action_map.for_config(cfg)
        self._normalize_out = self._action_map.normalized and not self.physical_actions
        av = p["avoidance"]
        if av in ("auto", "auto_shifted", "auto_stabilised"):
            ro = getattr(getattr(cfg, "randomize", None), "obstacles", None)  # random layouts count too
            has = (len(cfg.obstacles.circles) + len(cfg.obstacles.walls)) > 0 or (ro is not None and ro.count[1] > 0)
            av = {"auto": "paper", "auto_shifted": "shifted_setpoint", "auto_stabilised": "stabilised"}[av] \
                if has else None
        self.avoidance = av
        if av == "stabilised" and p["shift_lateral_cap"] < p["shift_lateral_max"]:
            raise ValueError(f"{self.name}: shift_lateral_cap ({p['shift_lateral_cap']!r}) must be >= "
                             f"shift_lateral_max ({p['shift_lateral_max']!r})")
        if av == "stabilised" and not p["s_full"] < p["s_d"]:
            raise ValueError(f"{self.name}: s_full ({p['s_full']!r}) must be < s_d ({p['s_d']!r})")
        # k_nearest avoidance: only with the k_nearest observation channels
        self.knn = bool(p["knn_avoidance"]) and av == "stabilised" and "near_obstacles_position" in self.layout
        if self.knn:
            self.knn_k = (self.layout["near_obstacles_valid"].stop - self.layout["near_obstacles_valid"].start)
            self.s_min = float(cfg.obstacles.min_distance)
            self._knn_compiled = (backend or _kernels.default_backend()) == "numba"
            par = {int(k): j for j, k in enumerate(self.index)}
            self.parent_pos = np.array([par.get(int(self.graph.parent[k]), -1) if self.graph.parent[k] >= 0 else -1
                                        for k in self.index], dtype=np.int64)
            # strict ancestors among the driven robots: A[j, i] = 1 if i leads j (directly or up the chain)
            self.ancestors = np.zeros((self.K, self.K))
            for j in range(self.K):
                i = self.parent_pos[j]
                while i >= 0:
                    self.ancestors[j, i] = 1.0
                    i = self.parent_pos[i]
        # per-robot gains (K,)
        root = self.is_root
        self.k_s = np.where(root, p.get("leader_k_s", 35.0), p.get("k_s", 35.0)) if self.uses_nn else None
        self.N_h = int(p.get("N_h", 5))
        self.n_in = np.where(root, N_IN_LEADER, N_IN_FOLLOWER)
        self._set_backend(backend)
        self.E = 0
        self._seed = p["seed"]
        self._gens: list[np.random.Generator] = []

    def _set_backend(self, backend: str | None) -> None:
        """``backend``: ``"numba"`` (:mod:`.sample_kernel`, default when numba imports) or ``"numpy"`` (these laws).
        A configuration the kernel does not cover runs on numpy (``backend_reason`` says why)."""
        chosen = resolve_backend(backend, f"{self.name}: backend")  # the one selection (backends.py)
        why = _kernels.unsupported(self) if chosen == "numba" else None
        if backend == "numba" and why is not None:
            raise ValueError(f"{self.name}: backend 'numba': {why}; use backend='numpy'")
        self.backend = "numpy" if why is not None else chosen
        self.backend_reason = why
        self._kernel = None

    # ------------------------------------------------------------------
    # State
    # ------------------------------------------------------------------
    def _allocate(self, E: int) -> None:
        K, Nh = self.K, self.N_h
        self.E = E
        z2 = lambda: np.zeros((E, K, 2))
        self.W = np.zeros((E, K, Nh, 2))
        self.V = np.zeros((E, K, N_IN_FOLLOWER, Nh))
        self.rise_int = z2()
        self.ec0 = z2()
        self.theta_jr = np.zeros((E, K))
        self.theta_t = np.zeros((E, K))
        self.vc_prev = z2()
        self.vc_prev2 = z2()
        self.av_int = z2()
        self.av_active = np.zeros((E, K), dtype=bool)
        self.av_side = np.zeros((E, K))
        self.s_prev = np.zeros((E, K))
        self.ths_prev = np.zeros((E, K))
        self.av_shift = np.zeros((E, K))
        self.av_level = np.zeros((E, K))
        self.av_extra = np.zeros((E, K))
        self.av_block = np.zeros((E, K))
        self.av_p_prev = z2()
        self.av_pdot = z2()
        self.av_lead = np.zeros((E, K))
        self.av_own = np.zeros((E, K))
        self.fresh = np.ones(E, dtype=bool)
        self._gens = [np.random.default_rng(None if self._seed is None else [int(self._seed), e]) for e in range(E)]
        if self.backend == "numba":  # the state attributes become views into the kernel's packed buffers
            if self._kernel is None:
                self._kernel = _kernels.PolicyKernel(self)
            self._kernel.allocate(self, E)

    @property
    def kernel(self) -> _kernels.PolicyKernel | None:
        """The compiled sample's packed parameters and state (``P``, ``I``, ``S``, ``B`` of
        :func:`.sample_kernel.sample_env`) on the numba backend, once allocated by a reset; else ``None``."""
        return self._kernel

    # -- copies and pickles: the numba state attributes are views into the kernel's buffers --
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        if self._kernel is not None and self._kernel.S is not None:
            for name in self._kernel.state_names(self):  # re-derived from the buffers on load
                state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._kernel is not None and self._kernel.S is not None:
            self._kernel.bind(self)

    def reset_batch(self, mask: np.ndarray | None = None, seeds: Sequence[int | None] | None = None,
                    num_envs: int | None = None) -> None:
        """Reset the state of the environments selected by ``mask``.

        Args:
            mask: ``(E,)`` bool (all by default).
            seeds: one per selected environment; a seed re-seeds that
                environment's generator (so ``V`` is reproducible), ``None``
                continues it (new ``V`` each episode).
            num_envs: (re)allocate for this many environments first.
        """
        if num_envs is not None and num_envs != self.E:
            self._allocate(int(num_envs))
        if self.E == 0:
            self._allocate(1 if mask is None else len(mask))
        mask = np.ones(self.E, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (self.E,):
            raise ValueError(f"mask: shape ({self.E},), got {mask.shape}")
        idx = np.flatnonzero(mask)
        seeds = [None] * len(idx) if seeds is None else list(seeds)
        if len(seeds) != len(idx):
            raise ValueError(f"seeds: one per reset environment ({len(idx)}), got {len(seeds)}")
        for e, s in zip(idx, seeds):  # reset-time only
            if s is not None:
                self._gens[e] = np.random.default_rng(check_seed(s, "seeds"))
            V = np.zeros((self.K, N_IN_FOLLOWER, self.N_h))
            for k in range(self.K):
                n = int(self.n_in[k])
                V[k, :n] = self._gens[e].uniform(-1.0, 1.0, (n, self.N_h)) / np.sqrt(n)
            self.V[e] = V
        for arr in (self.W, self.rise_int, self.ec0, self.theta_jr, self.theta_t, self.vc_prev, self.vc_prev2,
                    self.av_int, self.av_side, self.s_prev, self.ths_prev, self.av_shift, self.av_level, self.av_extra,
                    self.av_block, self.av_p_prev, self.av_pdot, self.av_lead, self.av_own):
            arr[idx] = 0.0
        self.av_active[idx] = False
        self.fresh[idx] = True

    def reset(self, seed: int | None = None) -> None:
        """Reset for one environment (``E = 1``)."""
        self.reset_batch(np.ones(1, dtype=bool), [seed], num_envs=1)

    # ------------------------------------------------------------------
    # Acting
    # ------------------------------------------------------------------
    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """One control sample for one environment: ``{robot: obs}`` -> ``{robot: action}``."""
        if self._kernel is not None:
            out = self._kernel.act(self, observations)
            if self._normalize_out:
                out = {a: self._action_map.from_physical(u) for a, u in out.items()}
            return out
        missing = [a for a in self.agents if a not in observations]
        if missing:
            raise KeyError(f"observations: missing robots {missing}; this policy drives {list(self.agents)}")
        obs = np.stack([np.asarray(observations[a], dtype=np.float64) for a in self.agents])[None]
        out = self.act_batch(obs)
        return {a: out[0, k] for k, a in enumerate(self.agents)}

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """One control sample for ``E`` environments: ``(E, K, obs_dim)`` -> ``(E, K, 2)`` float32."""
        if self._kernel is not None:
            u = self._kernel.act_batch(self, obs)
            return self._action_map.from_physical(u) if self._normalize_out else u
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 3 or obs.shape[1] != self.K:
            raise ValueError(f"obs: shape (E, {self.K}, obs_dim), got {obs.shape}")
        if obs.shape[0] != self.E:
            self.reset_batch(num_envs=obs.shape[0])
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            u = self._step(obs)
        hi = self.action_high
        u = np.nan_to_num(u, nan=0.0, posinf=0.0, neginf=0.0)
        u = np.clip(u, -hi, hi).astype(np.float32)
        return self._action_map.from_physical(u) if self._normalize_out else u

    def _field(self, obs: np.ndarray, name: str) -> np.ndarray:
        sl = self.layout[name]
        x = obs[..., sl]
        return x[..., 0] if sl.stop - sl.start == 1 else x

    def _kinematics(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Steps 1-3: errors, ``v_c``, ``v̇_c``, ``v̈_c`` for every driven robot."""
        p, dt, d = self.params, self.dt, self.d
        f = lambda n: self._field(obs, n)
        fresh = self.fresh[:, None]
        root = self.is_root
        L, psi, L_d, psi_d = f("separation"), f("bearing"), f("separation_d"), f("bearing_d")
        v, w, th = f("v"), f("omega"), f("theta")
        v_i, w_i, th_i = f("leader_v"), f("leader_omega"), f("leader_theta")
        k1, k2, k3 = p["k1"], p["k2"], p["k3"]
        # --- follower, (7)-(10): theta_jr(0) = theta_i(0)
        self.theta_jr = np.where(fresh, th_i, self.theta_jr)
        th_jr = self.theta_jr
        th_ij = wrap_angle(th_i - th)
        th_ijr = wrap_angle(th_i - th_jr)
        w_s = w_i  # the slot's rotation rate in (8) and (10): the leader's turn rate, or the trailing slot's
        if p["trailing_slot"]:  # (5) turned by the trailing heading theta_t (theta_t(0) = theta_i(0))
            psi_d, w_s, self.theta_t = laws.trailing_slot_terms(np.where(fresh, th_i, self.theta_t), th_i, v_i, w_i,
                                                                L_d, psi_d, dt)
        e_f = kinematic_error(L_d, psi_d, L, psi, th_ij, th_jr - th)
        vc_f = laws.follower_control_velocity(v_i, w_s, L_d, psi_d, th_ij, th_ijr, e_f, d, k1, k2, k3)
        L_ds, psi_ds, e_s = L_d, psi_d, e_f
        if self.avoidance is not None:
            vc_f, e_f, L_ds, psi_ds, e_s = self._avoid(obs, vc_f, e_f, th_ij, th_ijr, th_jr, fresh, psi_d, w_s)
        vcd_f = laws.follower_control_velocity_rate(v, w, v_i, w_s, L_ds, psi_ds, th_ij, th_ijr, e_s, d, k1, k2, k3)
        # theta_jr update by (8) (about the shifted set point while avoiding)
        dth_jr = reference_heading_rate(v_i, w_s, L_ds, psi_ds, th_ij, th_ijr, e_s[..., 1], d, k2)
        # --- leader, (32)-(33)
        e_l = f("ref_error")
        vr, ar, jr = f("ref_velocity"), f("ref_acceleration"), f("ref_jerk")
        lk = (p["leader_k1"], p["leader_k2"], p["leader_k3"])
        vc_l = laws.leader_control_velocity(vr[..., 0], vr[..., 1], e_l, *lk)
        vcd_l = laws.leader_control_velocity_rate(v, w, vr[..., 0], vr[..., 1], ar[..., 0], ar[..., 1], e_l, *lk)
        r2 = root[:, None]
        v_c = np.where(r2, vc_l, vc_f)
        vcd = np.where(r2, vcd_l, vcd_f)
        e = np.where(r2, e_l, e_f)
        # --- (18)
        prev1 = np.where(fresh[..., None], v_c, self.vc_prev)
        prev2 = np.where(fresh[..., None], v_c, self.vc_prev2)
        vcdd = laws.second_backward_difference(v_c, prev1, prev2, dt, bool(p["vddot_divide_by_dt2"]))
        if p["leader_vddot"] == "analytic" and np.any(root):
            vcdd_l = laws.leader_control_velocity_second_rate(
                v, w, vr[..., 0], vr[..., 1], ar[..., 0], ar[..., 1], jr[..., 0], jr[..., 1], e_l, *lk
            )
            vcdd = np.where(r2, vcdd_l, vcdd)
        self.vc_prev2 = prev1
        self.vc_prev = v_c
        self.theta_jr = np.where(root, th, wrap_angle(th_jr + dt * dth_jr))
        return dict(v=v, w=w, th=th, v_i=v_i, w_i=w_i, th_i=th_i, tau_i=f("leader_tau"),
                    e=e, v_c=v_c, vcd=vcd, vcdd=vcdd)

    def _avoid(self, obs, vc_f, e_f, th_ij, th_ijr, th_jr, fresh, psi_d, w_i):
        """Section III for the followers: returns the follower ``v_c`` and the
        error/set point used for ``v̇_c``, (8) and the NN input. ``psi_d``, ``w_i``: the slot's
        bearing and rotation rate (the observed ``bearing_d``, ``leader_omega``, or the trailing slot's)."""
        if self.avoidance == "stabilised":
            return self._avoid_stabilised(obs, th_ij, th_ijr, th_jr, fresh, psi_d, w_i)
        p, d = self.params, self.d
        f = lambda n: self._field(obs, n)
        L, psi, L_d = f("separation"), f("bearing"), f("separation_d")
        w, th, v_i = f("omega"), f("theta"), f("leader_v")
        s, ths = f("obstacle_distance"), f("obstacle_angle")
        capped = p["shift_max"] is not None
        vc1, vc2, L_dt, psi_dt, _c, _s, e1, e2, e3, active, side, I1, I2 = sample_steps.printed_avoidance_terms(
            self.avoidance == "paper", ~self.is_root, fresh, self.av_active, self.s_prev, self.ths_prev, self.av_side,
            self.av_int[..., 0], self.av_int[..., 1], s, ths, L, psi, L_d, psi_d, v_i, w_i, w, th_ij, np.cos(th_ij),
            np.sin(th_ij), np.sin(wrap_angle(th_ijr)), wrap_angle(th_jr - th), vc_f[..., 0], vc_f[..., 1], self.dt, d,
            p["k1"], p["k2"], p["k3"], p["s_d"], p["K_L"], p["K_psi"], capped, p["shift_max"] if capped else 0.0,
            float(p["side_hysteresis"]), p["obstacle_jump_distance"], p["obstacle_jump_angle"], p["G"], p["kappa"],
            p["beta_o"])
        vc = _stack(vc1, vc2)
        e_s = _stack(e1, e2, e3)
        self.av_int = _stack(I1, I2)
        self.av_active = active
        self.av_side = side
        self.s_prev = s
        self.ths_prev = ths
        return vc, e_s, L_dt, psi_dt, e_s

    def _avoid_stabilised(self, obs, th_ij, th_ijr, th_jr, fresh, psi_d, w_i):
        """``avoidance="stabilised"``: the follower obstacle avoidance of the
        ``stabilised*`` variants (not in the paper; replaces (37)-(46), keeps
        their structure: a shifted set point tracked by the kinematic law).
        Observations only (``obstacle_distance``, ``obstacle_angle``, own and
        leader's velocities and headings, ``separation``/``bearing``). Per
        control sample, for every follower:

        1. the nearest edge point ``p`` in the leader-aligned axes
           (:func:`.laws.edge_point_leader_frame`) and its velocity ``ṗ``
           relative to the formation (:func:`.laws.formation_relative_velocity`,
           low pass ``rate_tau``; restarted from 0 -- moving with the formation,
           as the neighbours do -- when the nearest obstacle changes). Replaces the raw
           backward difference ``ŝ̇`` of (41): the follower's own motion is
           removed, so its manoeuvre does not feed back into the estimate.
        2. threat level ``λ = S((s_d - s_p)/(s_d - s_full))``
           (:func:`.laws.threat_level`) of the least distance ``s_p`` predicted
           over ``look_ahead`` (:func:`.laws.predicted_distance`): the bounded,
           C¹ replacement of the factor ``½ (1/s - 1/s_d)²`` of (37), which is
           unbounded as ``s -> 0``. Neighbours holding their slots
           (``s ≈ 1.65-1.9 m > s_d``, ``ṗ ≈ 0``) do not engage it.
        3. side ``σ`` (:func:`.laws.passing_side`): away from the obstacle's
           edge point, outward when it is dead ahead; chosen when the encounter
           starts and kept until it ends (the obstacle leaves the safety zone
           or another becomes the nearest), unless the obstacle crosses the
           path toward that side (:func:`.laws.keep_side`). Replaces
           ``sgn(θ_js Ψ_d)`` of (37), which is 0 or flips with noise when the
           obstacle is dead ahead and, with (37)'s polar shift, can point the
           set point toward it.
        4. shift ``δ``: follows ``σ (shift_lateral_max · λ_latched + extra)``
           with the attack/release lag and rate bound of
           :func:`.laws.lateral_shift_step` (the printed set point moves as
           fast as ``s`` changes); ``λ`` is latched (not decreasing) while the
           obstacle is ahead and coming back along the formation, so the
           follower does not drift back toward it before it has passed;
           the shift's rate is also bounded by ``shift_rate_speed |v_i|`` (a
           sideways set-point motion the follower can follow at its speed, at
           most ``atan(shift_rate_speed)`` off its path: at low speed an
           unbounded rate would ask the nonholonomic follower to drive almost
           across its path, and the chain behind it spins up;
           ``tests/test_avoidance_low_speed.py``);
           ``extra`` grows at ``shift_block_rate`` while the safety term holds
           the follower back (to ``shift_lateral_cap``), so a follower stuck in
           front of an obstacle is pushed round it. After the encounter ``δ``
           decays to 0 with ``shift_tau_release``: the follower returns to its
           slot (Remark 10).
        5. set point ``L_d(t), Ψ_d(t)`` = the slot moved by ``δ`` perpendicular
           to the leader's heading (:func:`.laws.laterally_shifted_setpoint`,
           replaces (37)), tracked with law (10) about it, with the position
           error clipped (:func:`.laws.saturate_position_error`) and, with
           ``no_reverse``, ``v_c1 >= 0``. Replaces (46): no ``Ĵ`` feed-forward
           (44), whose gain grows with the closing speed (with the raw ``ŝ̇``
           a positive feedback), no ``-e_o1 ω_j / d`` of (45) and no integral.
           ``θ_jr`` of (8) is integrated about the same set point and error.
        6. safety term (not in the paper): the part of ``v_c`` that closes on
           the nearest obstacle or robot faster than ``k_v (s - s_stop)`` is
           removed (:func:`.laws.safe_velocity_projection`; ``safety =
           "speed_cap"``: only the forward speed is capped,
           :func:`.laws.safe_speed_limit`). A barrier on ``s`` for static
           obstacles, whatever the shift does.

        In an undisturbed formation (nothing within ``s_d``, errors inside the
        clip box) this is exactly law (10). The leader never avoids (Remark 6).
        """
        p, dt, d = self.params, self.dt, self.d
        f = lambda n: self._field(obs, n)
        L, psi, L_d = f("separation"), f("bearing"), f("separation_d")
        v, w, th, v_i = f("v"), f("omega"), f("theta"), f("leader_v")
        s, ths = f("obstacle_distance"), f("obstacle_angle")
        follower = ~self.is_root
        # 1. edge point and its velocity relative to the formation
        gap = self.knn and bool(p["knn_gap"])
        if self.knn and p["knn_compensate"]:  # each robot's measured lateral deviation from its slot
            dev = np.where(follower, laws.lateral_deviation_terms(L, psi, L_d, f("bearing_d")), 0.0)
            # ... summed up the chain of its leaders (leader-aligned axes), low-passed
            lead = np.sum(dev[:, None, :] * self.ancestors[None], axis=-1)
            lead = np.where(fresh, lead, laws.lowpass_step(self.av_lead, lead, dt, p["lead_tau"]))
        if self.knn:  # k_nearest: the obstacle point of least predicted distance, its measured velocity
            pe, raw, s, ths, near = self._knn_threat(obs, v, w, v_i, th_ij)
            p1, p2 = pe[..., 0], pe[..., 1]
            # knn_keep_encounter: the (noisy) threat point's jumps do not restart the encounter
            pd1, pd2, restart = sample_steps.sensed_edge_rate_terms(
                fresh, bool(p["knn_keep_encounter"]), self.av_p_prev[..., 0], self.av_p_prev[..., 1],
                self.av_pdot[..., 0], self.av_pdot[..., 1], p1, p2, raw[..., 0], raw[..., 1], dt, p["rate_tau"],
                p["obstacle_jump_distance"])
        else:
            p1, p2, pd1, pd2, restart = sample_steps.stabilised_edge_terms(
                fresh, self.s_prev, self.ths_prev, self.av_p_prev[..., 0], self.av_p_prev[..., 1],
                self.av_pdot[..., 0], self.av_pdot[..., 1], s, ths, v, w, v_i, w_i, th_ij, self.body_ahead, dt,
                p["rate_tau"], p["obstacle_jump_distance"], p["obstacle_jump_angle"])
        if gap:  # the free lanes left and right among all k sensed points (sample_steps.gap_lane_terms)
            own = laws.lateral_deviation_terms(L, psi, L_d, f("bearing_d"))  # own position from the slot lane ...
            if p["knn_compensate"]:
                own = own + lead  # ... from the lane the set point keeps (the leaders' swerve compensated)
            own = np.where(fresh, own, laws.lowpass_step(self.av_own, own, dt, p["gap_tau"]))  # (L, Ψ noise)
            self.av_own = own
            px_, py_, dx_, dy_, ok = (np.moveaxis(a, -1, 0) for a in near)
            g_left, g_right = sample_steps.gap_lane_terms(own, px_, py_, dx_, dy_, ok, p["gap_radius"],
                                                          self.body_radius + p["gap_margin"], p["gap_back"],
                                                          p["gap_ahead"])
        else:
            g_left = g_right = own = 0.0
        # 2.-4. threat level, passing side, latched level, lateral shift
        delta, engaged, side, level, extra = sample_steps.stabilised_shift_terms(
            follower, restart, self.av_active, self.av_side, self.av_level, self.av_extra, self.av_block,
            self.av_shift, p1, p2, pd1, pd2, psi_d, v_i, dt, p["look_ahead"], p["s_d"], p["s_full"], p["side_tie"],
            p["side_flip_margin"], p["shift_lateral_max"], p["shift_lateral_cap"], p["shift_block_rate"],
            p["shift_rate_max"], p["shift_rate_speed"], p["shift_tau_attack"], p["shift_tau_release"], gap, g_left,
            g_right, p["gap_tie"], p["gap_cap"], gap and bool(p["gap_commit"]), own, p["gap_hold"])
        # 5. law (10) about the laterally shifted set point
        shift = delta
        if self.knn and p["knn_compensate"]:  # the leader's swerve is not passed on
            self.av_lead = lead
            shift = delta - lead
        vc1, vc2, L_dt, psi_dt, _c, _s, e1, e2, e3 = sample_steps.stabilised_command_terms(
            L, psi, L_d, psi_d, shift, th_ij, np.cos(th_ij), np.sin(wrap_angle(th_ijr)), wrap_angle(th_jr - th), v_i,
            w_i, d, p["k1"], p["k2"], p["k3"], p["error_max_along"], p["error_max_across"], bool(p["no_reverse"]))
        vc = _stack(vc1, vc2)
        e_s = _stack(e1, e2, e3)
        # 6. safety term
        s_stop = self.body_radius + p["speed_margin"]
        if self.knn:  # CBF over every sensed obstacle point and robot (controllers/safety.py)
            vc_safe = np.where(follower[..., None], self._knn_filter(obs, vc, v, w, s_stop), vc)
        else:
            vc_safe = _stack(*sample_steps.safety_term_terms(vc1, vc2, s, ths, follower, p["safety"] == "projection",
                                                             self.body_ahead, p["speed_k"], s_stop))
        self.av_block = sample_steps.blocked_fraction_terms(vc[..., 0], vc_safe[..., 0], engaged)
        vc = vc_safe
        self.av_extra = extra
        self.av_active = engaged
        self.av_side = side
        self.av_level = level
        self.av_shift = delta
        self.av_p_prev = _stack(p1, p2)
        self.av_pdot = _stack(pd1, pd2)
        self.s_prev = s
        self.ths_prev = ths
        return vc, e_s, L_dt, psi_dt, e_s

    def _knn_points(self, obs: np.ndarray, ch: str) -> tuple[np.ndarray, ...]:
        """``k_nearest`` channel ``ch`` as ``(x, y, v_x, v_y, valid)``, each ``(E, K, k)``."""
        pos = self._field(obs, f"near_{ch}_position").reshape(obs.shape[0], self.K, -1, 2)
        vel = self._field(obs, f"near_{ch}_velocity").reshape(obs.shape[0], self.K, -1, 2)
        return pos[..., 0], pos[..., 1], vel[..., 0], vel[..., 1], self._field(obs, f"near_{ch}_valid")

    def _knn_threat(self, obs, v, w, v_i, th_ij):
        """The obstacle point (``k_nearest`` obstacle channel; robots are left to the filter) of least
        predicted distance: ``(p, ṗ, s, θ_s, near)``, ``p``/``ṗ`` in the leader-aligned axes (ṗ relative to the
        formation: the point's measured ground velocity minus ``(v_i, 0)``), ``s``/``θ_s`` its range
        and bearing (sensing range / 0 when nothing is sensed); ``near = (p_x, p_y, d_x, d_y, valid)``, each
        ``(E, K, k)``: every sensed point and its displacement to its closest approach over ``gap_horizon``
        (:func:`.sample_steps.closest_approach_terms`, for ``knn_gap``)."""
        p = self.params
        x, y, rvx, rvy, ok = self._knn_points(obs, "obstacles")
        s_k, ang, pe0, pe1, pd0, pd1 = laws.sensed_point_terms(x, y, rvx, rvy, v[..., None], w[..., None],
                                                               v_i[..., None], th_ij[..., None], self.body_ahead,
                                                               self.s_min)  # (E, K, k) each
        pe, pdot = laws.stack2(pe0, pe1), laws.stack2(pd0, pd1)
        s_p = np.where(ok > 0.5, laws.predicted_distance(pe, pdot, p["look_ahead"]), np.inf)
        best = np.argmin(s_p, axis=-1)[..., None]
        pick = lambda a: np.take_along_axis(a, best, axis=-1)[..., 0]  # noqa: E731
        seen = pick(ok) > 0.5
        srange = float(self.config.obstacles.sensing_range)
        pe_b = np.stack((pick(pe[..., 0]), pick(pe[..., 1])), -1)
        pd_b = np.stack((pick(pdot[..., 0]), pick(pdot[..., 1])), -1)
        far = laws.stack2(srange + 0.0 * v, 0.0 * v)
        pe_b = np.where(seen[..., None], pe_b, far)
        pd_b = np.where(seen[..., None], pd_b, 0.0)
        qx, qy = sample_steps.closest_approach_terms(pe0, pe1, pd0, pd1, v_i[..., None], p["gap_horizon"],
                                                     p["gap_still"])
        return (pe_b, pd_b, np.where(seen, pick(s_k), srange), np.where(seen, pick(ang), 0.0),
                (pe0, pe1, qx - pe0, qy - pe1, ok))

    def _knn_filter(self, obs, vc, v, w, s_stop):
        """CBF safety filter (:func:`.safety.filter_control_velocity`) over both ``k_nearest`` channels."""
        p = self.params
        ch = [self._knn_points(obs, c) for c in (("obstacles", "robots") if p["cbf_robots"] else ("obstacles",))]
        x, y, rvx, rvy, ok = (np.concatenate(parts, -1) for parts in zip(*ch))
        # the same equations compiled (a loop over robots) unless the numpy backend was asked for
        v1, w1 = safety.filter_control_velocity_batch(vc[..., 0], vc[..., 1], v, w, self.body_ahead, x, y, rvx, rvy,
                                                      ok, self.s_min, p["speed_k"], s_stop, int(p["cbf_sweeps"]),
                                                      compiled=self._knn_compiled)
        return laws.stack2(v1, np.clip(w1, -p["cbf_omega_max"], p["cbf_omega_max"]))

    def _nn(self, k: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Step 4: NN input ``x̂``, ``σ̂`` and ``f̂`` (19)."""
        vc, vcd, vcdd, tau_i, e = k["v_c"], k["vcd"], k["vcdd"], k["tau_i"], k["e"]
        terms = sample_steps.nn_input_terms(self.is_root, vc[..., 0], vc[..., 1], vcd[..., 0], vcd[..., 1],
                                            vcdd[..., 0], vcdd[..., 1], k["th"], k["v"], k["w"], k["v_i"], k["w_i"],
                                            tau_i[..., 0], tau_i[..., 1], k["th_i"], e[..., 0], e[..., 1], e[..., 2])
        rest = np.stack(terms[1:], axis=-1)  # (E, K, 15): one copy (cheaper than broadcasting the constant 1)
        x = np.empty(rest.shape[:-1] + (len(terms),))
        x[..., 0] = terms[0]
        x[..., 1:] = rest
        sigma = laws.nn_hidden(self.V, x)
        return sigma, laws.nn_output(self.W, sigma)

    def _step(self, obs: np.ndarray) -> np.ndarray:
        k = self._kinematics(obs)
        e_c = laws.velocity_tracking_error(k["v_c"], k["v"], k["w"])
        self.ec0 = np.where(self.fresh[:, None, None], e_c, self.ec0)
        if self.velocity_mode:
            self.fresh[:] = False
            return k["v_c"]
        tau_bar = self._torque(k, e_c)
        self.fresh[:] = False
        return _wheel_torques(tau_bar, self.R, self.r)

    def _torque(self, k: dict[str, np.ndarray], e_c: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _hold(self, tau_bar: np.ndarray) -> np.ndarray:
        """``(E, K, 1)`` bool: integral states to hold this sample (anti-windup)."""
        if self.velocity_mode or not self.params.get("anti_windup", False):
            return np.zeros(tau_bar.shape[:-1] + (1,), dtype=bool)
        tau = _wheel_torques(tau_bar, self.R, self.r)
        hi = self.action_high
        return laws.torque_saturated_terms(tau[..., 0], tau[..., 1], hi[0], hi[1])[..., None]

    def _tune(self, sigma: np.ndarray, e_c: np.ndarray) -> np.ndarray:
        p = self.params
        Wdot = laws.nn_weight_rate(sigma, e_c, p["F"], self.W, p["sigma_mod"], p["kappa_e"])
        return Wdot


class NNRISEPolicy(FormationPolicy):
    """The paper's NN/RISE controller (this paper).

    Leader: (32)-(33) + (35); followers: (7)-(10) + (13), (19)-(21), (30),
    (31); ``τ̄ = Ŵᵀσ(Vᵀx̂) + μ`` with the RISE term (21),
    ``β1(t)`` of (30) taken with equality and ``α(t)`` of Section IV.

    Variants (``make("nn_rise", env, variant=...)``; each is a set of the
    switches below, which can also be set one by one; what each does in
    Scenarios I and II is measured in the reproduction report,
    ``docs/reproduction.md``):

    ``paper``
        Every law as printed with the MODEL.md defaults: ``α(t)`` of Section
        IV with ``‖Ŵ̇‖`` (16 at zero error), unbounded ``β1`` (30), (31)
        without leakage, ``sgn`` in (21), (18) without ``/Δt²``, Section IV
        gains (``k_s = 35``). Diverges early in Scenario I (the measured
        times: the report's Table II and Claim 1).
    ``alpha_w_norm``
        MODEL.md switch: the ``α(t)`` formula with ``‖Ŵ‖_F`` instead of
        ``‖Ŵ̇‖_F``.
    ``constant_alpha``
        ``α ≡ α0 = 5`` (drops ``α1(t)`` of Section IV). The linearised
        follower heading loop ((8), (10), (21)) loses stability above a
        critical ``α``
        (:func:`rise_formation_env.report.stability.critical_alpha`, in
        continuous and in sampled time) that the printed ``α`` reaches at
        zero error and exceeds as soon as an error grows; the report's
        Claim 1 gives the values and a constant-``α`` sweep.
    ``bounded_beta``
        ``β1(t)`` of (30) clipped at ``beta1_max = 30`` (``≥ K_β``): (30)
        grows with ``‖Ŵ‖`` and ``‖e‖``, and (31) lets ``‖Ŵ‖`` drift.
    ``sigma_mod`` / ``e_mod``
        (31) with leakage ``-σ F Ŵ`` (``sigma_mod = 0.1``) or
        ``-κ_e F ‖e_c‖ Ŵ`` (``kappa_e = 0.1``): (31) has no leakage.
    ``boundary_layer``
        ``sgn(e_c)`` of (21) replaced by ``sat(e_c/φ)``, ``φ = 0.5``. The
        integrated ``(β1+β2) sgn`` is an infinite-gain integral action that
        drives the lightly damped heading mode
        (:func:`rise_formation_env.report.stability.heading_mode_damping`)
        into a limit cycle, amplified by each tier of the chain; with
        ``φ = 0.5`` the small-signal integral
        gain ``(β1+β2)/φ`` stays below the loop's margin
        ``(k_s+1)(α_crit - α0)``.
    ``anti_windup``
        Conditional integration (not in the paper): the RISE integral and
        ``Ŵ`` are held while the wheel torque exceeds the action bound.
    ``stabilised``
        ``constant_alpha`` + ``bounded_beta`` + ``sigma_mod`` +
        ``boundary_layer`` + ``anti_windup`` with the Section IV gains, and
        where the scenario has obstacles ``avoidance = "stabilised"``
        (:meth:`FormationPolicy._avoid_stabilised`: a bounded lateral
        set-point shift with a kept side instead of (37), law (10) about it
        instead of (46), a safety term on ``v_c``). The heading mode stays
        lightly damped, so a sharp leader manoeuvre rings through the chain
        and can make the second tier diverge. Scenario II clearances: the
        report's Claim 3.
    ``stabilised_high_gain``
        ``stabilised`` with ``k_s = 100`` (leader and followers; Section IV:
        35): a better damped heading mode, robust to leader manoeuvres, lower
        second-tier errors with noise, more noise-driven torque. The
        recommended variant, for Scenario II too. With
        ``obstacles.sensing: k_nearest`` it also uses the k nearest points
        (``knn_avoidance``; how: the Notes of the ``NNRISEPolicy``
        docstring).
    ``stabilised_chain``
        ``stabilised_high_gain`` with ``trailing_slot``: (7)-(10) and (8)
        about the slot (5) turned with the heading of a virtual trailer
        behind the leader's axle (:func:`.laws.trailing_slot_terms`) instead
        of the leader's own. With the printed slot every tier behind its
        leader's axle amplifies the leader's heading motion by up to
        ``L_d |cos Ψ_d| / d`` (3.75 in a column at ``L_d = 1.5 m``;
        :func:`rise_formation_env.report.stability.tier_heading_gain_peak`),
        and a column or long wedge arms diverge within half a second; the
        trailing slot's gain is at most 1. Costs a bearing lag of about
        ``ω ℓ / v`` in turns, so on the two-tier wedge of the paper
        ``stabilised_high_gain`` stays the recommended variant. The variant
        for formation trees more than two tiers deep (``column_8``,
        ``large_wedge_24``).
    ``stabilised_gap``
        ``stabilised_high_gain`` with ``knn_gap``: with ``obstacles.sensing:
        k_nearest`` the passing side and the lateral shift come from the free
        lanes among all k sensed points (``sample_steps.gap_lane_terms``), so
        a cluster or a large obstacle is passed on a lane clear of all of
        them. With the further opt-in switch ``gap_commit`` (``--param
        gap_commit=true``) the side is that of the free lane nearer the
        follower's own lateral position, kept on a tie
        (``sample_steps.gap_committed_side_terms``), so a restarted encounter
        does not send it back across a circle into a narrow gap; not on by
        default (on the graded suite's first layouts it removes one stall
        and adds another, docs/controllers.md). Inert with the paper's
        sensing. Opt-in.

    Notes:
        *Avoidance with ``obstacles.sensing: k_nearest``* (switch
        ``knn_avoidance = True``, inert with the paper's sensing, so there
        everything above is unchanged, bit for bit). Three changes to
        ``avoidance = "stabilised"``, all from the observation channels of
        :mod:`rise_formation_env.sim.knn_sensing`, followers only (Remark 6):

        1. *Threat from the obstacle channel, with measured velocities*
           (:meth:`FormationPolicy._knn_threat`): the edge point of step 1 of
           :meth:`FormationPolicy._avoid_stabilised` is the obstacle point
           (robots excluded) of least predicted distance ``s_p`` among the k
           sensed, and its velocity relative to the formation is the measured
           one (relative velocity + own, minus the leader's ``(v_i, 0)``,
           low-passed with ``rate_tau``, restarted from the measurement when
           the point jumps) rather than a backward difference that starts at
           0. A follower in the wedge sees a real obstacle before it is
           nearer than its neighbours, and a head-on mover is engaged from
           the sensing range on.
        2. *CBF safety filter over every sensed point*
           (:mod:`rise_formation_env.controllers.safety`, in place of the
           single-point projection of step 6): ``v_c`` is the least change of
           the nominal one with ``u·n_i <= w_i·n_i + k_v (s_i - s_stop)`` for
           all k obstacle points and k robots (``w_i`` the point's ground
           velocity: movers are handled with their speed), solved by
           :func:`~rise_formation_env.controllers.safety.cbf_project`
           (``cbf_sweeps`` passes; ``k_v = speed_k``,
           ``s_stop = body_radius + speed_margin``); the filtered turn rate is
           bounded by ``cbf_omega_max`` (the filter turns at ``u_y / 0.2 m``;
           without a bound a follower pressed against an obstacle spins up).
        3. *A follower ignores its leaders' swerves* (``knn_compensate``): its
           set point is shifted by its own lateral shift minus its leaders'
           measured lateral deviation from their slots (each robot's
           ``L sin Ψ - L_d sin Ψ_d``, broadcast like its velocity and summed
           up the chain of robots this policy drives, low-passed with
           ``lead_tau``), so it holds its own lane while a leader avoids and
           avoids with its own sensing only what lies on that lane. The
           leaders' *measured* deviation is used, not their intended shift: a
           leader that the filter pushes round the other side would otherwise
           send its follower into the obstacle.
        4. *Opt-in, off by default:* ``knn_keep_encounter = True`` keeps the
           encounter (passing side, latched level, the extra shift while held
           back) when the threat point jumps by more than
           ``obstacle_jump_distance``; the jump restarts only the point's
           velocity estimate, and an encounter starts only when the threat
           level engages (the side still flips by :func:`.laws.keep_side`).
           Range noise on a follower pressed against an obstacle otherwise
           makes the point jump in most samples, each jump re-choosing the
           side and resetting the extra shift. It helps some slow layouts of
           the stress suite and hurts some fast ones
           (``python benchmarks/stress_suite.py`` measures both), so it is
           not the default.

        5. *Free lanes among all k points* (``knn_gap``, on in
           ``stabilised_gap``): when an encounter starts, the passing side
           is the one of the nearer free lane among all k sensed obstacle points
           (:func:`.sample_steps.gap_lane_terms`, :func:`.sample_steps.gap_side_terms`;
           with ``gap_commit`` nearer the follower's own lateral position,
           :func:`.sample_steps.gap_committed_side_terms`:
           each point the edge of a disc of radius ``gap_radius``, at its closest
           approach over ``gap_horizon``), and the shift is at least that lane
           (at most ``gap_cap``): a cluster or a large obstacle is passed on a lane
           clear of all its points, not by a fixed shift that can end in front of
           the next one (docs/controllers.md).

        Both backends run these: the numba policy kernel calls the same
        equations (``laws.sensed_point_terms``, ``laws.lateral_deviation_terms``,
        ``safety.filter_control_velocity``; the filter at the kernel's
        ``_command_filter`` hook, the extra gains/state as rows of its layout
        tables), and ``tests/test_controller_kernels.py`` checks that they agree.
        """

    name = "nn_rise"
    gain_tables = (KINEMATIC_GAINS, AVOIDANCE_GAINS, NN_GAINS, RISE_GAINS)

    def _torque(self, k, e_c):
        p, dt = self.params, self.dt
        sigma, f_hat = self._nn(k)
        Wdot = self._tune(sigma, e_c)
        W_norm = laws.frobenius_norm(self.W)
        e_norm = laws.vector_norm(k["e"])
        ec_norm = laws.vector_norm(e_c)
        W_term = laws.frobenius_norm(Wdot) if p["alpha_weight_term"] == "W_dot" else W_norm
        alpha = laws.alpha_gain(
            ec_norm, e_norm, W_term, p["F"], self.N_h, p["beta2"], p["alpha0"], p["K_W"], p["K_e"], p["K_We"],
            p["K_ec"], time_varying=p["alpha_mode"] == "printed",
        )
        beta1 = laws.beta1_gain(W_norm, e_norm, ec_norm, p["K_beta"], p["K_W"], p["K_e"], p["K_We"], p["K_ec"],
                                p["beta1_max"])
        mu = laws.rise_feedback(e_c, self.ec0, self.rise_int, self.k_s)
        tau_bar = laws.rise_torque(f_hat, mu)
        hold = self._hold(tau_bar)
        I_next = laws.rise_integral_step(self.rise_int, e_c, alpha, beta1, p["beta2"], self.k_s, dt,
                                         p["boundary_layer"])
        self.rise_int = np.where(hold, self.rise_int, I_next)
        self.W = np.where(hold[..., None], self.W, laws.nn_weight_step_terms(self.W, Wdot, dt))  # (31)
        self.last_alpha, self.last_beta1 = alpha, beta1
        return tau_bar


class NNPolicy(FormationPolicy):
    """The comparison NN controller of [15] (Section IV).

    Same kinematic laws and NN as ``nn_rise``; torque
    ``τ̄ = Ŵᵀσ(Vᵀx̂) + (k_s+1) e_c`` with tuning law (31).

    Variants:

    ``paper``
        As printed, Section IV gains (``k_s = 35``, ``F = 10``).
    ``sigma_mod`` / ``e_mod``
        (31) with ``-0.1 F Ŵ`` or ``-0.1 F ‖e_c‖ Ŵ`` leakage.
    ``stabilised``
        ``sigma_mod`` + anti-windup (``Ŵ`` held while the torque saturates),
        and where the scenario has obstacles ``avoidance = "stabilised"`` as in
        ``nn_rise``'s ``stabilised``.
    ``stabilised_high_gain``
        ``stabilised`` with ``k_s = 100``.
    ``stabilised_chain``
        ``stabilised_high_gain`` with the trailing slot (``trailing_slot``),
        as ``nn_rise``'s ``stabilised_chain``: for deep formation trees.
    """

    name = "nn"
    gain_tables = (KINEMATIC_GAINS, AVOIDANCE_GAINS, NN_GAINS)

    def _torque(self, k, e_c):
        sigma, f_hat = self._nn(k)
        Wdot = self._tune(sigma, e_c)
        tau_bar = laws.nn_comparison_torque(f_hat, e_c, self.k_s)
        hold = self._hold(tau_bar)
        self.W = np.where(hold[..., None], self.W, laws.nn_weight_step_terms(self.W, Wdot, self.dt))  # (31)
        return tau_bar


class ComputedTorquePolicy(FormationPolicy):
    """Computed-torque velocity tracking with the TRUE plant model.

    ``τ̄ = M̄ (v̇_c + K e_c) + V̄m v_c + F̄(v̄)`` (:func:`.laws.computed_torque`)
    around the same kinematic laws, with ``M̄``, ``V̄m`` and the Table I
    friction (if ``effects.friction``) read from ``env.config`` -- the only
    policy allowed to. It ignores the disturbance and uses the analytic
    ``v̇_c`` (``v̇_i = 0``) and the measured ``v̄``: an upper bound on what
    exact model knowledge buys, not a controller of the paper.

    Variants:

    ``paper``
        ``K_ct = 20`` 1/s, the printed avoidance law near obstacles.
    ``stabilised``
        ``avoidance = "stabilised"`` where the scenario has obstacles, as in
        ``nn_rise``'s ``stabilised``.
    ``stabilised_chain``
        ``stabilised`` with the trailing slot (``trailing_slot``), as
        ``nn_rise``'s ``stabilised_chain``: for deep formation trees.
    """

    name = "computed_torque"
    uses_nn = False
    gain_tables = (KINEMATIC_GAINS, AVOIDANCE_GAINS, CT_GAINS)

    def __init__(self, env, robots=None, variant="paper", **params):
        super().__init__(env, robots, variant, **params)
        cfg = self.config
        rc = cfg.robot
        names = tuple(self.graph.names)
        m = np.full(self.K, rc.mass)
        inertia = np.full(self.K, rc.inertia)
        mu = np.zeros((self.K, 4))
        for j, k in enumerate(self.index):
            nm = names[k]
            o = cfg.robots.get(nm)
            if o is not None and o.mass is not None:
                m[j] = o.mass
            if o is not None and o.inertia is not None:
                inertia[j] = o.inertia
            fr = o.friction if (o is not None and o.friction is not None) else rc.friction_table.get(
                nm, rc.friction_default)
            mu[j] = fr if cfg.effects.friction else (0.0, 0.0, 0.0, 0.0)
        a = rc.com_offset
        m22 = inertia - m * rc.front_distance**2 if a == 0 else rc.com_inertia + m * a * a
        K = self.K
        self.plant = _dyn.PlantParams(
            m=m, m22=m22, a=np.full(K, a), d=np.full(K, rc.front_distance), R=np.full(K, rc.axle_half_length),
            r=np.full(K, rc.wheel_radius), mu=mu,
        )
        self.M = np.zeros((K, 2, 2))
        self.M[:, 0, 0] = m
        self.M[:, 1, 1] = m22

    def _torque(self, k, e_c):
        vel = np.stack((k["v"], k["w"]), -1)
        Vm = _dyn.coriolis_matrix(vel, self.plant)
        fr = _dyn.friction_force(vel, self.plant.mu)
        return laws.computed_torque(self.M, Vm, fr, k["v_c"], k["vcd"], e_c, self.params["K_ct"])
