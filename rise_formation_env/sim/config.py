"""Scenario configuration: YAML -> validated frozen dataclasses.

A scenario file is loaded with ``yaml.safe_load`` and converted, field by
field, into the frozen dataclasses below (and those owned by the modules they
configure: :class:`~rise_formation_env.sim.formation.FormationConfig`,
:class:`~rise_formation_env.sim.reference.ReferenceConfig`,
:class:`~rise_formation_env.sim.obstacles.ObstacleField`). Validation happens once,
at construction:

* an unknown key is an error that names it (dotted path) and lists the allowed keys;
* a value of the wrong type or out of range is an error that names the field,
  the allowed range and the value;
* every number must be finite with ``|x| <= NUMBER_LIMIT`` (1e12; the fields'
  own ranges are tighter) and be 0 or ``|x| >= NUMBER_TINY`` (1e-100), so that
  no value near the float range (``1e308``, an integer such as ``10**400``,
  a subnormal such as ``5e-324``) reaches the simulator;
* the controller section is validated with the controller's own tables
  (name, variant, every gain finite and in range);
* a file that is not valid YAML is a :class:`ConfigError` with the file,
  line and column.

A scenario may start from another one with ``base: <name>``; its keys are then
merged over the base, recursively. Named scenarios are the YAML files of the
``configs/`` folder, shipped as package data (``load_scenario("paper_scenario1")``).

Overrides: :func:`load_scenario` takes keyword overrides with dotted names
(``{"formation.separation": 1.5}``) and the short aliases of :data:`ALIASES`
(``noise=False``, ``dt=0.002`` ...).
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.resources
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Mapping, Union

import numpy as np
import yaml

from .formation import FollowerSpec, FormationConfig  # noqa: F401  (re-exported types)
from .obstacles import CircleObstacle, ObstacleField, Wall  # noqa: F401
from .reference import ReferenceConfig, Turn  # noqa: F401

__all__ = [
    "ConfigError",
    "register_controller_check",
    "SimConfig",
    "RobotConfig",
    "RobotOverride",
    "EffectsConfig",
    "ActionConfig",
    "InfoConfig",
    "RewardConfig",
    "TerminationConfig",
    "InitConfig",
    "ControllerConfig",
    "RandomizeConfig",
    "RandomizeReference",
    "RandomizeInit",
    "RandomizeFormation",
    "RandomizePlant",
    "RandomizeObstacles",
    "ScenarioConfig",
    "load_scenario",
    "available_scenarios",
    "from_dict",
    "to_dict",
    "ALIASES",
    "did_you_mean",
]


class ConfigError(ValueError):
    """An invalid scenario configuration (names the field and what is allowed)."""


def did_you_mean(name: Any, valid: Any) -> str:
    """``" (did you mean 'x'?)"`` for the closest entries of ``valid`` to ``name`` (difflib), or ``""``.

    Used by every "unknown name" error (scenarios, controllers, variants, config keys).
    """
    import difflib

    options = {str(v).lower(): str(v) for v in valid}  # case-insensitive: "NN_RISE" -> "nn_rise"
    close = [options[c] for c in difflib.get_close_matches(str(name).lower(), list(options), n=2, cutoff=0.6)]
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(c) for c in close) + "?)"


#: Largest magnitude of any number in a scenario (the fields' own ranges are tighter): far
#: beyond any physical value, and small enough that no product of two of them overflows.
NUMBER_LIMIT = 1.0e12
#: Smallest magnitude of a non-zero number in a scenario: squares and reciprocals of the
#: numbers stay normal floats (``5e-324`` as a torque bound made ``tau**2 / tau_max**2`` NaN).
NUMBER_TINY = 1.0e-100
#: Upper bound of ``sim.physics_steps_per_action`` (a control sample of 1e5 physics steps).
MAX_PHYSICS_STEPS_PER_ACTION = 100_000
#: Upper bound of ``sim.max_cycles`` (float64 represents every step count up to it exactly).
MAX_CYCLES_LIMIT = 10**15


def _finite_pos(name: str, x: float, *, allow_zero: bool = False) -> None:
    ok = np.isfinite(x) and (x >= 0 if allow_zero else x > 0)
    if not ok:
        raise ValueError(f"{name}: {'>= 0' if allow_zero else '> 0'}, got {x}")


# ---------------------------------------------------------------------------
# Sections
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SimConfig:
    """Integration and episode length.

    Attributes:
        dt: physics step, s, in (0, 0.1] (MODEL.md: 0.001, RK4 with zero-order hold).
        physics_steps_per_action: physics steps per env step (control sample
            = ``dt * physics_steps_per_action``), integer in [1, 100000].
        max_cycles: env steps before truncation, integer in [1, 10**15] (Scenario I: 40 s).
    """

    dt: float = 0.001
    physics_steps_per_action: int = 1
    max_cycles: int = 40000

    def __post_init__(self) -> None:
        if not np.isfinite(self.dt) or not 0 < self.dt <= 0.1:
            raise ValueError(f"dt: in (0, 0.1] s, got {self.dt}")
        if not 1 <= self.physics_steps_per_action <= MAX_PHYSICS_STEPS_PER_ACTION:
            raise ValueError(f"physics_steps_per_action: an integer in [1, {MAX_PHYSICS_STEPS_PER_ACTION}], "
                             f"got {self.physics_steps_per_action}")
        if not 1 <= self.max_cycles <= MAX_CYCLES_LIMIT:
            raise ValueError(f"max_cycles: an integer in [1, 10**15], got {self.max_cycles}")


TABLE_I = {
    "L": (0.5, 0.75, 0.25, 0.03),
    "F1": (0.05, 0.75, 0.025, 0.30),
    "F2": (0.01, 0.65, 0.025, 0.20),
    "F3": (0.015, 0.15, 0.05, 0.25),
    "F4": (0.025, 0.50, 0.015, 0.03),
}
#: Upper bound of ``robot.tau_max`` (N m): far above any wheel torque, and small
#: enough for the float32 action space and ``tau_max**2``.
TAU_MAX_LIMIT = 1.0e6
#: Column mean of F1-F4 (MODEL.md): F5 and every robot not in Table I.
TABLE_I_MEAN = (0.025, 0.5125, 0.02875, 0.195)


@dataclass(frozen=True)
class RobotOverride:
    """Per-robot parameter overrides (``robots: {F1: {...}}``); ``null`` keeps the default.

    Attributes:
        friction: ``(mu1, mu2, mu3, mu4)``, each >= 0 (N, N s/m, N m, N m s).
        mass: kg, > 0.
        inertia: kg m^2, > 0.
    """

    friction: tuple[float, float, float, float] | None = None
    mass: float | None = None
    inertia: float | None = None

    def __post_init__(self) -> None:
        if self.friction is not None and any((not np.isfinite(m)) or m < 0 for m in self.friction):
            raise ValueError(f"friction: four coefficients >= 0, got {self.friction}")
        if self.mass is not None:
            _finite_pos("mass", self.mass)
        if self.inertia is not None:
            _finite_pos("inertia", self.inertia)


@dataclass(frozen=True)
class RobotConfig:
    """Physical parameters shared by every robot (Section IV, MODEL.md).

    Attributes:
        mass: ``m``, kg, > 0 (5).
        inertia: ``I`` (3-3 entry of ``M``), kg m^2, > 0 (3); with ``com_offset = 0``
            the reduced inertia ``I - m d^2`` must be > 0.
        axle_half_length: ``R``, m, > 0 (0.175).
        wheel_radius: ``r``, m, > 0 (0.08).
        front_distance: ``d``, m, > 0 (0.4).
        com_offset: ``a``, m, >= 0: centre of mass ahead of the axle (MODEL.md
            switch; 0 = Fierro-Lewis, ``Vm = 0``).
        com_inertia: ``I_c`` about the centre of mass, kg m^2, > 0; used when
            ``com_offset > 0`` (``Mbar = diag(m, I_c + m a^2)``).
        body_radius: collision disc radius, m, > 0 (0.35).
        body_offset: disc centre behind the front point, m, >= 0 (0.2).
        tau_max: wheel torque bound (action space), N m, in (0, 1e6] (the bound
            must fit the float32 action space and its square a float). The
            paper states none; the default, 300 N m, is chosen (MODEL.md) so
            that the stabilised NN/RISE variants do not saturate in Scenario I
            with the paper's sensor noise, whose feedback through ``k_s = 35``
            alone asks for wheel torques of tens of N m (measured: 99th
            percentile 35-115 N m, transient peaks near 250 N m; regenerate with
            ``python -m rise_formation_env.report.stability``). The time
            each robot spends saturated is reported by ``evaluate``. For
            learning, prefer ``action.mode: velocity`` or a smaller bound.
        friction_table: Table I coefficients by robot name.
        friction_default: coefficients for robots not in the table (F1-F4 mean).
    """

    mass: float = 5.0
    inertia: float = 3.0
    axle_half_length: float = 0.175
    wheel_radius: float = 0.08
    front_distance: float = 0.4
    com_offset: float = 0.0
    com_inertia: float = 1.0
    body_radius: float = 0.35
    body_offset: float = 0.2
    tau_max: float = 300.0
    friction_table: dict[str, tuple[float, float, float, float]] = field(
        default_factory=lambda: dict(TABLE_I)
    )
    friction_default: tuple[float, float, float, float] = TABLE_I_MEAN

    def __post_init__(self) -> None:
        for name in ("mass", "inertia", "axle_half_length", "wheel_radius", "front_distance",
                     "com_inertia", "body_radius", "tau_max"):
            _finite_pos(name, getattr(self, name))
        if not self.tau_max <= TAU_MAX_LIMIT:
            raise ValueError(f"tau_max: in (0, {TAU_MAX_LIMIT:g}] N m, got {self.tau_max}")
        _finite_pos("com_offset", self.com_offset, allow_zero=True)
        _finite_pos("body_offset", self.body_offset, allow_zero=True)
        if self.com_offset == 0 and self.inertia - self.mass * self.front_distance**2 <= 0:
            raise ValueError(
                f"inertia: I - m d^2 must be > 0 (Mbar positive definite), got "
                f"I={self.inertia}, m={self.mass}, d={self.front_distance}: "
                f"I - m d^2 = {self.inertia - self.mass * self.front_distance ** 2:.4g}"
            )
        for k, mu in list(self.friction_table.items()) + [("friction_default", self.friction_default)]:
            if any((not np.isfinite(m)) or m < 0 for m in mu):
                raise ValueError(f"friction_table: {k}: four coefficients >= 0, got {mu}")


@dataclass(frozen=True)
class EffectsConfig:
    """Unmodelled effects of Section IV (switches and magnitudes).

    Attributes:
        friction: apply Table I friction.
        disturbance: apply ``tau_d``: each component ``disturbance_std * N(0,1)``,
            drawn per robot per control sample, held over the sample.
        noise: add sensor noise (per control sample) to measurements.
        disturbance_std: N (force) / N m (moment), >= 0 (2).
        noise_velocity: std of ``v``, ``omega`` noise (own and broadcast), >= 0 (0.25).
        noise_separation: std of ``L`` noise, m, >= 0 (0.1).
        noise_bearing: std of ``Psi`` noise, rad, >= 0 (0.05).
    """

    friction: bool = True
    disturbance: bool = True
    noise: bool = True
    disturbance_std: float = 2.0
    noise_velocity: float = 0.25
    noise_separation: float = 0.1
    noise_bearing: float = 0.05

    def __post_init__(self) -> None:
        for name in ("disturbance_std", "noise_velocity", "noise_separation", "noise_bearing"):
            _finite_pos(name, getattr(self, name), allow_zero=True)


@dataclass(frozen=True)
class ActionConfig:
    """What an agent's action means.

    Attributes:
        mode: ``torque`` (wheel torques ``(tau_R, tau_L)`` in N m) or
            ``velocity`` (commanded ``(v_c, omega_c)``, tracked by the built-in inner loop
            ``inner_loop``: a PI loop by default).
        v_max: bound of ``v_c`` in velocity mode, m/s, > 0.
        omega_max: bound of ``omega_c`` in velocity mode, rad/s, > 0.
        inner_kp: PI proportional gain of the velocity loop, 1/s, > 0
            (``tau_bar = Mbar (kp e + ki int e)``, nominal ``Mbar``).
        inner_ki: PI integral gain, 1/s^2, >= 0.
        inner_loop: what tracks the commanded ``(v_c, omega_c)`` at every physics step in
            velocity mode: ``pi`` (default: the PI loop of ``inner_kp``, ``inner_ki``) or a
            torque law of the paper composed as the paper composes it with the kinematic law
            (10): ``nn_rise`` (NN/RISE, (19)-(21), (30), (31)), ``nn`` (the NN controller of
            [15]) or ``computed_torque`` (true model, not in the paper); held command
            (``v_c`` rates 0 between control samples), true velocities, NN input weights
            from the environment's seeded stream (:mod:`rise_formation_env.sim.tracking_laws`,
            ``docs/MODEL.md``). A torque inner loop needs ``mode: velocity``.
        inner_variant: variant of the torque inner loop's law, the torque-law switches of the
            controller variant of that name (``nn_rise``: ``paper``, ``alpha_w_norm``,
            ``constant_alpha``, ``bounded_beta``, ``sigma_mod``, ``e_mod``,
            ``boundary_layer``, ``anti_windup``, ``stabilised``, ``stabilised_high_gain``;
            ``nn``: ``paper``, ``sigma_mod``, ``e_mod``, ``stabilised``,
            ``stabilised_high_gain``; ``computed_torque``: ``paper``); ``paper`` with ``pi``.
        inner_params: the torque inner loop's parameter overrides by name (over the variant):
            ``nn_rise``: the NN and RISE gains of the ``nn_rise`` controller (``k_s``,
            ``leader_k_s``, ``F``, ``N_h``, ``sigma_mod``, ``kappa_e``, ``anti_windup``,
            ``beta2``, ``K_beta``, ``K_W``, ``K_e``, ``K_We``, ``K_ec``, ``alpha0``,
            ``alpha_mode``, ``alpha_weight_term``, ``beta1_max``, ``boundary_layer``);
            ``nn``: its NN gains; ``computed_torque``: ``K_ct``; empty with ``pi``.
        normalize: ``false`` (default: the action space is the physical box
            ``Box(-high, high)``) or ``true`` (every face's action space is
            ``Box(-1, 1)``; an action ``a`` means the command ``high * a``,
            ``high`` = ``(tau_max, tau_max)`` or ``(v_max, omega_max)``; see
            :mod:`rise_formation_env.sim.action_map`).
    """

    mode: str = "torque"
    v_max: float = 10.0
    omega_max: float = 10.0
    inner_kp: float = 40.0
    inner_ki: float = 400.0
    normalize: bool = False
    inner_loop: str = "pi"
    inner_variant: str = "paper"
    inner_params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mode not in ("torque", "velocity"):
            raise ValueError(f"mode: 'torque' or 'velocity', got {self.mode!r}")
        for name in ("v_max", "omega_max", "inner_kp"):
            _finite_pos(name, getattr(self, name))
        _finite_pos("inner_ki", self.inner_ki, allow_zero=True)
        if not isinstance(self.normalize, (bool, np.bool_)):
            raise ValueError(f"normalize: true or false, got {self.normalize!r}")
        self._check_inner_loop()

    def _check_inner_loop(self) -> None:
        """``inner_loop``, ``inner_variant``, ``inner_params`` (names here, values by the controllers' check)."""
        from . import tracking_laws as tl

        name, variant, params = self.inner_loop, self.inner_variant, self.inner_params
        if not isinstance(name, str) or name not in tl.INNER_LOOPS:
            raise ValueError(f"inner_loop: one of {list(tl.INNER_LOOPS)}{did_you_mean(name, tl.INNER_LOOPS)}, "
                             f"got {name!r}")
        variants = ["paper"] if name == "pi" else list(tl.TORQUE_LAW_VARIANTS[name])
        if not isinstance(variant, str) or variant not in variants:
            raise ValueError(f"inner_variant: unknown variant {variant!r} of inner loop {name!r}"
                             f"{did_you_mean(variant, variants)}; one of {variants}")
        allowed = tl.inner_loop_gains(name)
        unknown = sorted(str(k) for k in params if k not in allowed)
        if unknown:
            what = (f"allowed: {sorted(allowed)}" if allowed else
                    "the pi loop's gains are inner_kp and inner_ki")
            raise ValueError(f"inner_params: unknown parameter name(s) {unknown} of inner loop {name!r}"
                             f"{did_you_mean(unknown[0], allowed)}; {what}")
        if name == "pi":
            return
        if self.mode != "velocity":
            raise ValueError(f"inner_loop: a torque inner loop ({name!r}) tracks the commanded (v_c, omega_c) of "
                             f"mode: velocity; got mode {self.mode!r} (in torque mode the actions are the torques)")
        if not _controller_check:  # pragma: no cover - the package registers it on import
            raise RuntimeError("action.inner_loop: no check of controller parameters is registered")
        merged = dict(tl.TORQUE_LAW_VARIANTS[name][variant])
        merged.update(params)
        _controller_check[0](name, "paper", merged, field="inner_params")  # the values, by the controller's tables


@dataclass(frozen=True)
class InfoConfig:
    """What the info dicts hold.

    Attributes:
        mode: ``default`` (Python scalars, ``divergence_cause`` a string,
            ``divergence_time`` ``None`` until divergence) or ``numeric``
            (every value a fixed-shape numpy array, the same keys every step:
            bools as int8 0/1, the cause as an int8 code of
            :data:`rise_formation_env.DIVERGENCE_CAUSES`, ``divergence_time``
            NaN until divergence; what TorchRL/BenchMARL read). Also the
            ``info_mode=`` keyword of ``parallel_env`` / ``vector.make``.
    """

    mode: str = "default"

    def __post_init__(self) -> None:
        if self.mode not in INFO_MODES:
            raise ValueError(f"mode: one of {list(INFO_MODES)}, got {self.mode!r}")


#: Allowed values of ``info.mode``.
INFO_MODES = ("default", "numeric")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the named reward terms (each term is reported in ``infos``).

    ``reward = -formation * formation_error - effort * effort_cost - collision * collided``

    Attributes:
        formation: weight of the formation error, >= 0. Followers:
            ``|L_d - L| + |wrap(Psi_d - Psi)|`` (true geometry); the root: the
            norm of its position error to the virtual reference plus ``|e_i3|``.
        effort: weight of ``||tau||^2 / tau_max^2``, >= 0.
        collision: penalty for a step in collision, >= 0.
    """

    formation: float = 1.0
    effort: float = 0.01
    collision: float = 10.0

    def __post_init__(self) -> None:
        for name in ("formation", "effort", "collision"):
            _finite_pos(name, getattr(self, name), allow_zero=True)


@dataclass(frozen=True)
class TerminationConfig:
    """When an episode ends (besides truncation at ``sim.max_cycles``).

    Attributes:
        on_collision: terminate when any robot collides.
        max_speed: runaway threshold on ``|v|``, m/s, > 0.
        max_omega: runaway threshold on ``|omega|``, rad/s, > 0.
        max_error_factor: runaway when a follower's separation error exceeds
            this many times its ``L_d`` (or the root is this many ``L_d`` of the
            first edge away from its reference), > 0.
    """

    on_collision: bool = True
    max_speed: float = 50.0
    max_omega: float = 50.0
    max_error_factor: float = 5.0

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_omega", "max_error_factor"):
            _finite_pos(name, getattr(self, name))


@dataclass(frozen=True)
class InitConfig:
    """Initial state (MODEL.md, Scenario I).

    Attributes:
        offset: maximum initial position offset of every follower from its
            desired slot, m, >= 0 (uniform in a disc of this radius; 0.2).
        speed: initial speed of every robot, m/s; ``null`` = the reference's ``v_r``.
        heading_offset_deg: maximum initial heading error of each follower, degrees, >= 0.
    """

    offset: float = 0.2
    speed: float | None = None
    heading_offset_deg: float = 0.0

    def __post_init__(self) -> None:
        _finite_pos("offset", self.offset, allow_zero=True)
        _finite_pos("heading_offset_deg", self.heading_offset_deg, allow_zero=True)
        if self.speed is not None and not np.isfinite(self.speed):
            raise ValueError(f"speed: finite m/s or null, got {self.speed}")


#: the check of a ``controller:`` section, ``check(name, variant, params)`` (see :func:`register_controller_check`)
_controller_check: list = []


def register_controller_check(check: typing.Callable[[str, str, Mapping[str, Any]], Any]) -> None:
    """Install the check of every :class:`ControllerConfig` (a scenario's ``controller:`` section).

    The controllers live a layer above the simulator, so the simulator does not import them: the
    package (``rise_formation_env/__init__.py``) registers
    :func:`rise_formation_env.controllers.validate_controller` here when it is imported, before any
    scenario can be loaded. ``check(name, variant, params)`` raises a ``ValueError`` naming the field
    (``name``, ``variant``, ``params.<gain>``) and what is allowed. A second call replaces the check.
    The torque inner loop's parameters (``action.inner_params``) are checked by the same function, called
    ``check(name, "paper", params, field="inner_params")`` (a ``field`` keyword: the config path of the
    parameters in its messages).
    """
    if not callable(check):
        raise TypeError(f"register_controller_check: a callable check(name, variant, params), got {check!r}")
    _controller_check[:] = [check]


@dataclass(frozen=True)
class ControllerConfig:
    """Reference policy that drives the robots not handed to the user, and the
    default of ``rise-formation evaluate``.

    Attributes:
        name: registered controller name (``rise_formation_env.controllers.available()``).
        variant: controller variant (``paper`` = the printed laws).
        params: gain overrides by name (validated by the controller).
    """

    name: str = "nn_rise"
    variant: str = "paper"
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not _controller_check:  # pragma: no cover - the package registers it on import
            raise RuntimeError("controller: no check of controller sections is registered "
                               "(rise_formation_env/__init__.py registers rise_formation_env.controllers)")
        _controller_check[0](self.name, self.variant, self.params)


# ---------------------------------------------------------------------------
# Per-reset randomisation (``randomize:``; sampled by rise_formation_env.sim.randomization)
# ---------------------------------------------------------------------------

Span = tuple[float, float]


def _span(name: str, r: Span | None, lo: float, hi: float, unit: str, *, open_lo: bool = False) -> None:
    """``r = (low, high)`` finite, ``low <= high``, inside ``[lo, hi]`` (``(lo, hi]`` if ``open_lo``)."""
    if r is None:
        return
    a, b = r
    if not (np.isfinite(a) and np.isfinite(b)) or a > b:
        raise ValueError(f"{name}: [low, high] with low <= high, got {list(r)}")
    if (a <= lo if open_lo else a < lo) or b > hi:
        left = "(" if open_lo else "["
        raise ValueError(f"{name}: inside {left}{lo:g}, {hi:g}] {unit}, got {list(r)}")


@dataclass(frozen=True)
class RandomizeReference:
    """Random bump-turn reference profile, one per episode (``reference.kind`` must be
    ``bump_turns`` or ``constant``; the drawn turns replace the configured ones).

    Attributes:
        turns: ``[min, max]`` number of turns (integers, 0 <= min <= max <= 20); ``null``
            keeps the configured turns (only ``speed`` is drawn).
        first_turn: ``[low, high]`` start time of the first turn, s, >= 0.
        gap: ``[low, high]`` time from the end of a turn to the start of the next, s, >= 0.
        duration: ``[low, high]`` turn duration ``T``, s, > 0.
        angle_deg: ``[low, high]`` magnitude of each turn's heading change, degrees, in (0, 180].
        direction: ``both`` (each turn left or right with probability 1/2), ``left`` or ``right``.
        speed: ``[low, high]`` reference speed ``v_r``, m/s, in (0, 20]; ``null`` keeps ``reference.v``.
    """

    turns: tuple[int, int] | None = None
    first_turn: Span = (2.0, 10.0)
    gap: Span = (2.0, 8.0)
    duration: Span = (2.0, 6.0)
    angle_deg: Span = (30.0, 120.0)
    direction: str = "both"
    speed: Span | None = None

    def __post_init__(self) -> None:
        if self.turns is not None:
            a, b = self.turns
            if not 0 <= a <= b <= 20:
                raise ValueError(f"turns: [min, max] integers with 0 <= min <= max <= 20, got {list(self.turns)}")
        _span("first_turn", self.first_turn, 0.0, np.inf, "s")
        _span("gap", self.gap, 0.0, np.inf, "s")
        _span("duration", self.duration, 0.0, np.inf, "s", open_lo=True)
        _span("angle_deg", self.angle_deg, 0.0, 180.0, "deg", open_lo=True)
        _span("speed", self.speed, 0.0, 20.0, "m/s", open_lo=True)
        if self.direction not in ("both", "left", "right"):
            raise ValueError(f"direction: 'both', 'left' or 'right', got {self.direction!r}")


@dataclass(frozen=True)
class RandomizeInit:
    """Random initial-state spread, one bound per episode.

    Attributes:
        offset: ``[low, high]`` bound of the followers' initial position offsets, m, >= 0
            (replaces ``init.offset`` for that episode).
        heading_offset_deg: ``[low, high]`` bound of the followers' initial heading errors,
            degrees, in [0, 180] (replaces ``init.heading_offset_deg``).
    """

    offset: Span | None = None
    heading_offset_deg: Span | None = None

    def __post_init__(self) -> None:
        _span("offset", self.offset, 0.0, np.inf, "m")
        _span("heading_offset_deg", self.heading_offset_deg, 0.0, 180.0, "deg")


@dataclass(frozen=True)
class RandomizeFormation:
    """Random formation shape: every edge's desired separation and bearing, per episode.

    Attributes:
        separation: ``[low, high]`` ``L_d`` of each edge, m, > 0 (replaces the preset's).
        bearing_deg: ``[low, high]`` magnitude of each edge's ``Psi_d``, degrees, in (0, 180];
            each edge keeps the sign of its configured bearing.
    """

    separation: Span | None = None
    bearing_deg: Span | None = None

    def __post_init__(self) -> None:
        _span("separation", self.separation, 0.0, np.inf, "m", open_lo=True)
        _span("bearing_deg", self.bearing_deg, 0.0, 180.0, "deg", open_lo=True)


@dataclass(frozen=True)
class RandomizePlant:
    """Random plant parameters of every robot, per episode: each value is its
    configured one times ``1 + x/100 * U(-1, 1)`` (independently per robot).

    Attributes:
        mass_pct: ``x`` for the mass, %, in [0, 100).
        inertia_pct: ``x`` for the inertia ``I``, %, in [0, 100); the worst case
            ``I (1 - x_I) - m (1 + x_m) d^2`` must stay > 0 (checked at load).
        friction_pct: ``x`` for the four friction coefficients (one factor per robot), %, in [0, 100).
    """

    mass_pct: float = 0.0
    inertia_pct: float = 0.0
    friction_pct: float = 0.0

    def __post_init__(self) -> None:
        for name in ("mass_pct", "inertia_pct", "friction_pct"):
            x = getattr(self, name)
            if not (np.isfinite(x) and 0.0 <= x < 100.0):
                raise ValueError(f"{name}: in [0, 100) %, got {x}")

    @property
    def active(self) -> bool:
        return bool(self.mass_pct or self.inertia_pct or self.friction_pct)


@dataclass(frozen=True)
class RandomizeObstacles:
    """Random circular obstacles added to the configured ones, per episode.

    Positions are in the frame of the reference's start pose (``x`` ahead along
    the start heading, ``y`` to its left). A candidate closer than
    ``clear_start`` (edge to the centre of any robot's start disc) is redrawn,
    up to ``tries`` times; then that obstacle is left out of the episode.

    Attributes:
        count: ``[min, max]`` number of obstacles (integers, 0 <= min <= max <= 64).
        radius: ``[low, high]`` radii, m, > 0.
        x: ``[low, high]`` along-track position, m.
        y: ``[low, high]`` cross-track position, m.
        moving: probability that an obstacle moves (constant velocity), in [0, 1].
        speed: ``[low, high]`` speed of a moving obstacle, m/s, in [0, 20].
        heading_deg: ``[low, high]`` direction of motion relative to the start heading, degrees,
            in [-360, 360].
        clear_start: m, >= 0 (see above).
        lane: half-width of a lane along the start heading (``|y| < lane``) kept free of
            obstacle discs (edge included), m, >= 0 (e.g. the leader's path, Remark 6:
            the leader does not avoid); a candidate inside it is redrawn too.
        tries: draws per obstacle, integer in [1, 32].
    """

    count: tuple[int, int] = (0, 0)
    radius: Span = (0.3, 0.8)
    x: Span = (10.0, 150.0)
    y: Span = (-6.0, 6.0)
    moving: float = 0.0
    speed: Span = (0.0, 1.0)
    heading_deg: Span = (-180.0, 180.0)
    clear_start: float = 3.0
    lane: float = 0.0
    tries: int = 8

    def __post_init__(self) -> None:
        a, b = self.count
        if not 0 <= a <= b <= 64:
            raise ValueError(f"count: [min, max] integers with 0 <= min <= max <= 64, got {list(self.count)}")
        _span("radius", self.radius, 0.0, np.inf, "m", open_lo=True)
        _span("x", self.x, -np.inf, np.inf, "m")
        _span("y", self.y, -np.inf, np.inf, "m")
        if not (np.isfinite(self.moving) and 0.0 <= self.moving <= 1.0):
            raise ValueError(f"moving: a probability in [0, 1], got {self.moving}")
        _span("speed", self.speed, 0.0, 20.0, "m/s")
        _span("heading_deg", self.heading_deg, -360.0, 360.0, "deg")
        _finite_pos("clear_start", self.clear_start, allow_zero=True)
        _finite_pos("lane", self.lane, allow_zero=True)
        if not 1 <= self.tries <= 32:
            raise ValueError(f"tries: an integer in [1, 32], got {self.tries}")


@dataclass(frozen=True)
class RandomizeConfig:
    """What is drawn anew at every ``reset`` (from the env's seeded generator;
    :mod:`rise_formation_env.sim.randomization`). Every subsection is optional; an
    empty section randomises nothing and the scenario runs exactly as without it.

    Attributes:
        reference, init, formation, plant, obstacles: the subsections above (``null`` = off).
    """

    reference: RandomizeReference | None = None
    init: RandomizeInit | None = None
    formation: RandomizeFormation | None = None
    plant: RandomizePlant | None = None
    obstacles: RandomizeObstacles | None = None

    @property
    def active(self) -> bool:
        """Anything to draw at reset."""
        return any(x is not None for x in (self.reference, self.init, self.formation, self.obstacles)) or (
            self.plant is not None and self.plant.active)


def _check_randomize(cfg: "ScenarioConfig") -> None:
    """Cross-section checks of ``randomize`` against the rest of the scenario (dotted field names)."""
    rz = cfg.randomize
    if rz.reference is not None and rz.reference.turns is not None and cfg.reference.kind not in (
            "bump_turns", "constant"):
        raise ConfigError(f"randomize.reference.turns: needs reference.kind 'bump_turns' or 'constant', "
                          f"got {cfg.reference.kind!r}")
    if rz.reference is not None and rz.reference.speed is not None and cfg.reference.kind in (
            "circle", "waypoints"):
        raise ConfigError(f"randomize.reference.speed: not with reference.kind {cfg.reference.kind!r} (its "
                          "geometry depends on v)")
    pl = rz.plant
    if pl is not None and pl.active:
        rc = cfg.robot
        if rc.com_offset == 0:
            for name in ("default",) + tuple(cfg.robots):
                o = cfg.robots.get(name)
                m = o.mass if o is not None and o.mass is not None else rc.mass
                inertia = o.inertia if o is not None and o.inertia is not None else rc.inertia
                worst = inertia * (1 - pl.inertia_pct / 100) - m * (1 + pl.mass_pct / 100) * rc.front_distance**2
                if worst <= 0:
                    raise ConfigError(
                        f"randomize.plant.inertia_pct: I - m d^2 must stay > 0 over the ranges, but "
                        f"I (1 - {pl.inertia_pct:g}%) - m (1 + {pl.mass_pct:g}%) d^2 = {worst:.4g} for "
                        f"{'robot.' if name == 'default' else 'robots.' + name + ': '}I = {inertia}, m = {m}, "
                        f"d = {rc.front_distance}")


@dataclass(frozen=True)
class ScenarioConfig:
    """A complete scenario.

    Attributes:
        name: scenario name.
        description: free text.
        sim, robot, robots, effects, action, reward, termination, init,
        formation, reference, obstacles, controller, info: the sections above.
        controlled: names of the robots handed to the user as agents; ``null`` = all.
        randomize: what is drawn anew at every reset (:class:`RandomizeConfig`; default: nothing).
    """

    name: str = "custom"
    description: str = ""
    sim: SimConfig = field(default_factory=SimConfig)
    info: InfoConfig = field(default_factory=InfoConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    robots: dict[str, RobotOverride] = field(default_factory=dict)
    effects: EffectsConfig = field(default_factory=EffectsConfig)
    action: ActionConfig = field(default_factory=ActionConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    termination: TerminationConfig = field(default_factory=TerminationConfig)
    init: InitConfig = field(default_factory=InitConfig)
    formation: FormationConfig = field(default_factory=FormationConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    obstacles: ObstacleField = field(default_factory=ObstacleField)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    controlled: tuple[str, ...] | None = None
    randomize: RandomizeConfig = field(default_factory=RandomizeConfig)

    def __post_init__(self) -> None:
        from .formation import build_graph

        names = build_graph(self.formation).names
        known = set(names)
        for k in self.robots:
            if k not in known:
                raise ValueError(f"robots: unknown robot {k!r}; robots are {list(names)[:20]}")
        for k, o in self.robots.items():
            m = o.mass if o.mass is not None else self.robot.mass
            inertia = o.inertia if o.inertia is not None else self.robot.inertia
            if self.robot.com_offset == 0 and inertia - m * self.robot.front_distance**2 <= 0:
                raise ValueError(
                    f"robots: {k}: I - m d^2 must be > 0, got I={inertia}, m={m}, d={self.robot.front_distance}"
                )
        from .reference import check_horizon

        try:  # a figure_eight precomputes its turns up to the horizon: bounded
            check_horizon(self.reference, self.sim.max_cycles * self.sim.dt * self.sim.physics_steps_per_action)
        except ValueError as exc:
            raise ValueError(f"reference.{exc}") from None
        if self.controlled is not None:
            if len(self.controlled) == 0:
                raise ValueError("controlled: at least one robot (or null for all)")
            for k in self.controlled:
                if k not in known:
                    raise ValueError(f"controlled: unknown robot {k!r}; robots are {list(names)[:20]}")
            if len(set(self.controlled)) != len(self.controlled):
                raise ValueError(f"controlled: duplicate names in {list(self.controlled)}")
        _check_randomize(self)


# ---------------------------------------------------------------------------
# Generic dict -> dataclass conversion
# ---------------------------------------------------------------------------


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        errors = []
        for a in non_none:
            try:
                return _convert(a, value, path)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{path}: none of {non_none} accepts {value!r}")
    if tp is Any:
        _check_numbers(value, path)
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: a mapping of {_type_name(tp)} fields, got {value!r}")
        return from_dict(tp, value, path)
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{k}]") for k, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{k}]") for k, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: a mapping, got {value!r}")
        kt, vt = args
        return {_convert(kt, k, path): _convert(vt, v, f"{path}.{k}") for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"{path}: true or false, got {value!r}")
        return bool(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{path}: an integer, got {value!r}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ConfigError(f"{path}: a number, got {value!r}")
        return _bounded_number(value, path)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: a string, got {value!r}")
        return value
    raise ConfigError(f"{path}: unsupported type {tp}")  # pragma: no cover


def _bounded_number(value: Any, path: str) -> float:
    """``float(value)`` if finite with ``|x| <= NUMBER_LIMIT``, else a :class:`ConfigError` naming ``path``."""
    try:
        x = float(value)
    except OverflowError:  # an int beyond the float range (10**400)
        digits = len(str(abs(int(value))))
        raise ConfigError(f"{path}: a finite number with |x| <= {NUMBER_LIMIT:g}, got an integer of {digits} "
                          f"digits") from None
    if not abs(x) <= NUMBER_LIMIT:  # also NaN and +-inf
        raise ConfigError(f"{path}: a finite number with |x| <= {NUMBER_LIMIT:g}, got {value!r}")
    if x != 0 and abs(x) < NUMBER_TINY:
        raise ConfigError(f"{path}: 0 or a number with {NUMBER_TINY:g} <= |x| <= {NUMBER_LIMIT:g}, got {value!r}")
    return x


def _check_numbers(value: Any, path: str) -> None:
    """:func:`_bounded_number` on every number of a free-form value (``Any`` fields), recursively."""
    if isinstance(value, (bool, np.bool_, str)) or value is None:
        return
    if isinstance(value, (float, np.floating)):  # integers (seeds, sizes) are the owner's to check
        _bounded_number(value, path)
        return
    if isinstance(value, Mapping):
        for k, v in value.items():
            _check_numbers(v, f"{path}.{k}")
    elif isinstance(value, (list, tuple)):
        for k, v in enumerate(value):
            _check_numbers(v, f"{path}[{k}]")


def from_dict(cls: type, data: Mapping[str, Any], path: str = "") -> Any:
    """Build the frozen dataclass ``cls`` from a mapping, validating every field.

    Unknown keys raise :class:`ConfigError` naming the dotted key and the
    allowed keys; errors raised by ``__post_init__`` are prefixed with ``path``.
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in data if k not in names]
    if unknown:
        where = f"{path}." if path else ""
        raise ConfigError(
            f"unknown key {where}{unknown[0]!s}{did_you_mean(unknown[0], names)}; "
            f"allowed keys{' of ' + path if path else ''}: {names}"
        )
    kwargs = {k: _convert(hints[k], v, f"{path}.{k}" if path else k) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        prefix = f"{path}." if path else ""
        raise ConfigError(f"{prefix}{exc}") from None


def to_dict(obj: Any) -> Any:
    """Inverse of :func:`from_dict` (plain lists/dicts, suitable for YAML/JSON)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


# ---------------------------------------------------------------------------
# Loading scenarios
# ---------------------------------------------------------------------------

#: Short keyword overrides of ``parallel_env`` and their dotted config fields.
ALIASES = {
    "noise": "effects.noise",
    "disturbance": "effects.disturbance",
    "friction": "effects.friction",
    "dt": "sim.dt",
    "max_cycles": "sim.max_cycles",
    "action_mode": "action.mode",
    "normalize_actions": "action.normalize",
    "info_mode": "info.mode",
    "physics_steps_per_action": "sim.physics_steps_per_action",
}


def available_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``configs/``."""
    root = importlib.resources.files("rise_formation_env.configs")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def _read_raw(name_or_path: str | os.PathLike, _seen: tuple[str, ...] = ()) -> dict:
    s = os.fspath(name_or_path)
    if s.endswith((".yaml", ".yml")) or os.sep in s or os.path.exists(s):
        if not os.path.exists(s):
            raise ConfigError(f"scenario: no such file {s!r}")
        with open(s, encoding="utf-8") as fh:
            text = fh.read()
        base_dir = os.path.dirname(os.path.abspath(s))
    else:
        res = importlib.resources.files("rise_formation_env.configs") / f"{s}.yaml"
        if not res.is_file():
            avail = available_scenarios()
            raise ConfigError(f"scenario: unknown scenario {s!r}{did_you_mean(s, avail)}; available: {avail}")
        text = res.read_text(encoding="utf-8")
        base_dir = None
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f", line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"scenario {s!r}: not valid YAML{where}: {what}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"scenario {s!r}: the file must hold a mapping")
    base = data.pop("base", None)
    if base is not None:
        if base in _seen:
            raise ConfigError(f"base: circular scenario inheritance {' -> '.join(_seen + (base,))}")
        if base_dir is not None and not os.path.isabs(base) and base.endswith((".yaml", ".yml")):
            base = os.path.join(base_dir, base)
        data = _deep_merge(_read_raw(base, _seen + (s,)), data)
    return data


def _deep_merge(base: dict, over: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict) and k not in ("robots",):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _set_dotted(data: dict, dotted: str, value: Any) -> None:
    parts = dotted.split(".")
    cur = data
    for p in parts[:-1]:
        nxt = cur.get(p)
        if nxt is None:
            nxt = cur[p] = {}
        if not isinstance(nxt, dict):
            raise ConfigError(f"override {dotted!r}: {p!r} is not a section")
        cur = nxt
    cur[parts[-1]] = value


def load_scenario(
    scenario: str | os.PathLike | ScenarioConfig | Mapping = "paper_scenario1", **overrides: Any
) -> ScenarioConfig:
    """Load and validate a scenario.

    Args:
        scenario: a shipped scenario name (see :func:`available_scenarios`), a
            path to a YAML file, a mapping, or an existing :class:`ScenarioConfig`.
        **overrides: dotted field names (``**{"formation.separation": 1.5}``)
            or the aliases of :data:`ALIASES`; ``None`` values of aliases are ignored.

    Raises:
        ConfigError: unknown scenario, unknown key, or invalid value (the
            message names the dotted field and the allowed range).
    """
    if isinstance(scenario, ScenarioConfig):
        data = to_dict(scenario)
    elif isinstance(scenario, Mapping):
        data = copy.deepcopy(dict(scenario))
        base = data.pop("base", None)
        if base is not None:
            data = _deep_merge(_read_raw(base), data)
    else:
        data = _read_raw(scenario)
    for key, value in overrides.items():
        if key in ALIASES:
            if value is None:
                continue
            key = ALIASES[key]
        _set_dotted(data, key, value)
    return from_dict(ScenarioConfig, data)
