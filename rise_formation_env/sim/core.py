"""The batched formation simulator: one core, several faces.

:class:`FormationCore` owns the state arrays of ``num_envs`` copies of a
scenario, shaped ``(num_envs, n_robots, ...)``, and one :meth:`FormationCore.step`
that composes the pure functions of the other modules:

1. actions -> wheel torques (clipped to ``tau_max``; in ``velocity`` mode an inner
   loop turns ``(v_c, omega_c)`` into torques at every physics step: the PI loop, or
   a torque law of the paper, ``action.inner_loop``, :mod:`.tracking_laws`);
2. disturbances ``tau_d`` drawn per robot per control sample (held);
3. RK4 of the plant (2)-(3) (:mod:`.dynamics`) and of the virtual reference (4);
4. true geometry (5)-(7) (:mod:`.formation`) and obstacle sensing (:mod:`.obstacles`);
5. sensor noise, observations, named reward terms, termination and divergence.

A scenario's ``randomize:`` section is drawn at every reset, per environment,
from the environment's own key (:mod:`.randomization`); the parameters it
touches (plant, formation, reference, obstacles) then carry a leading
environment axis. Without the section they are shared and nothing changes.

The PettingZoo :class:`~rise_formation_env.envs.parallel_env.FormationParallelEnv` is this
core with ``num_envs = 1``; :mod:`rise_formation_env.envs.vector` is the same core
with many. No face holds physics.

Backends: the numpy functions composed here are the readable reference
(``backend="numpy"``). ``backend="numba"`` (the default when numba imports)
runs the same computation as one fused compiled kernel per environment
(:mod:`.step_kernel`); both agree to ~1e-12 and, within a backend, environment
``k`` of a batch is bit-identical to a single environment with the same seed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import time

import numpy as np

from . import action_map
from . import dynamics as dyn
from . import step_kernel as kernels, layouts, outcomes, randomization, rng, knn_sensing as sensing
from . import tracking_laws
from .config import ScenarioConfig
from .formation import (FormationGraph, build_graph, desired_positions, leader_separation_bearing, point_behind_pose,
                        reference_error, reference_position, wrap_angle)
from .obstacles import ObstacleArrays, circle_positions, circle_velocities, compile_obstacles, nearest_obstacle
from .reference import ReferenceProfile, compile_reference, reference_rk4

__all__ = ["OBSERVATION_FIELDS", "observation_layout", "FormationCore", "StepResult", "RawStep", "info_entries", "RAW_FLOAT_FIELDS",
           "info_dict",
           "BACKENDS", "default_backend", "MAX_ROBOT_SLOTS", "memory_estimate"]

# simulation backends of :class:`FormationCore` and their default: one definition for the core
# and the policies (:mod:`.backends`, which also picks numba's fork-safe threading layer)
from .backends import BACKENDS, VariantTuner, default_backend, resolve_backend  # noqa: E402


#: Largest batch, in (environment, robot) slots (``num_envs * n_robots``): beyond it the core
#: refuses to allocate (:func:`memory_estimate` says how much it would need). Together with
#: ``formation.MAX_FOLLOWERS`` this bounds construction; time and memory are linear below it.
MAX_ROBOT_SLOTS = 2**24
#: float64 values held per (environment, robot) slot: the core's state (13), its observation
#: and kernel work rows (OBS_DIM + 12), a step's packed outputs (OBS_DIM + 17) and a face's
#: copies of observations and infos (OBS_DIM + 20); see :func:`memory_estimate`.
_FLOATS_PER_SLOT = 13 + 12 + 17 + 20


def memory_estimate(num_envs: int, n_robots: int) -> int:
    """Approximate bytes a face over ``num_envs`` environments of ``n_robots`` robots holds while
    stepping (state, observations, one step's outputs and the face's infos; 24-float observations)."""
    return 8 * int(num_envs) * int(n_robots) * (_FLOATS_PER_SLOT + 3 * 24)


#: ``(name, size, unit, description)`` of every observation field, in order (:data:`.layouts.OBSERVATION_FIELDS`).
OBSERVATION_FIELDS = layouts.OBSERVATION_FIELDS


def observation_layout() -> dict[str, slice]:
    """Name -> slice into an agent's flat observation vector (:data:`.layouts.OBS`)."""
    return layouts.OBS.slices()


OBS_DIM = layouts.OBS.n  # the always-present fields; a scenario's width: FormationCore.obs_layout.n


@dataclass
class StepResult:
    """Arrays returned by :meth:`FormationCore.step` / :meth:`FormationCore.reset`.

    ``obs``: ``(E, N, OBS_DIM)``; ``reward``: ``(E, N)``; ``terminated``,
    ``truncated``: ``(E,)`` (an episode ends for the whole formation);
    ``info``: dict of ``(E, N, ...)`` / ``(E,)`` arrays (see :meth:`FormationCore.info_arrays`).
    """

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict


#: the float per-robot info fields packed in :attr:`RawStep.fr`, in order (the kernel's output order).
RAW_FLOAT_FIELDS = kernels.FR_FIELDS


#: rows of :attr:`RawStep.fr` / :attr:`RawStep.br` (:data:`.layouts.FR`, :data:`.layouts.BR`)
_F, _B = layouts.FR.at, layouts.BR.at
_FR_CLEARANCE = np.array([_F.CLEARANCE_OBSTACLES, _F.CLEARANCE_ROBOTS])
_FR_FINITE = np.array([k for k in range(layouts.FR.n) if k not in _FR_CLEARANCE])


def info_entries(t, separation_error, bearing_error, ref_error, pose, velocity, tau, clearance, clearance_obstacles,
                 clearance_robots, collision, saturated, diverged, divergence_cause, divergence_time,
                 reward_formation, reward_effort, reward_collision) -> dict:
    """The info keys of a step in their documented order, each the value of its argument: the one place
    the keys are listed (:func:`info_dict` over arrays; the ParallelEnv's per-agent dicts over scalars,
    :meth:`rise_formation_env.envs.infos.InfoBuilder.agent_dicts`)."""
    return {
        "t": t,
        "separation_error": separation_error,
        "bearing_error": bearing_error,
        "ref_error": ref_error,
        "pose": pose,
        "velocity": velocity,
        "tau": tau,
        "clearance": clearance,
        "clearance_obstacles": clearance_obstacles,
        "clearance_robots": clearance_robots,
        "collision": collision,
        "saturated": saturated,
        "diverged": diverged,
        "divergence_cause": divergence_cause,
        "divergence_time": divergence_time,
        "reward_formation": reward_formation,
        "reward_effort": reward_effort,
        "reward_collision": reward_collision,
    }


def info_dict(fr: np.ndarray, br: np.ndarray, *, t, ref_error, pose, velocity, tau, diverged, divergence_cause,
              divergence_time=None) -> dict:
    """The info keys of a step in their documented order (:func:`info_entries`), from its packed blocks.

    Args:
        fr: ``(FR.n, ...)`` float fields (:data:`.layouts.FR`); br: ``(BR.n, ...)`` bool fields
            (:data:`.layouts.BR`); ``...`` is ``(E, N)``, ``(E, A)`` or ``(A,)`` (the rows are views).
        t, ref_error, pose, velocity, tau, diverged, divergence_cause: the other values, as they are.
        divergence_time: kept after ``divergence_cause`` when given (the faces' infos), else left out.

    Returns:
        ``t``, ``separation_error``, ``bearing_error``, ``ref_error``, ``pose``, ``velocity``, ``tau``,
        ``clearance`` (the smaller of the next two), ``clearance_obstacles``, ``clearance_robots``,
        ``collision``, ``saturated``, ``diverged``, ``divergence_cause`` [, ``divergence_time``],
        ``reward_formation``, ``reward_effort``, ``reward_collision``.
    """
    co, cr = fr[_F.CLEARANCE_OBSTACLES], fr[_F.CLEARANCE_ROBOTS]
    info = info_entries(t, fr[_F.SEPARATION_ERROR], fr[_F.BEARING_ERROR], ref_error, pose, velocity, tau,
                        np.minimum(co, cr), co, cr, br[_B.COLLISION], br[_B.SATURATED], diverged, divergence_cause,
                        divergence_time, fr[_F.REWARD_FORMATION], fr[_F.REWARD_EFFORT], fr[_F.REWARD_COLLISION])
    if divergence_time is None:
        del info["divergence_time"]
    return info


class RawStep(NamedTuple):
    """Packed arrays of a step or reset (:meth:`FormationCore.step_raw`).

    ``obs`` ``(E, N, OBS_DIM)``; ``reward`` ``(E, N)``; ``fr`` ``(7, E, N)``
    float fields :data:`RAW_FLOAT_FIELDS`; ``br`` ``(2, E, N)`` bool
    ``(collision, saturated)``; ``pose`` ``(E, N, 3)``; ``velocity``, ``tau``
    ``(E, N, 2)``; ``t`` ``(E,)``; ``ref_error`` ``(E, 3)``; ``be`` ``(3, E)``
    bool ``(diverged, terminated, truncated)``; ``cause`` ``(E,)`` int8 index
    of the divergence cause (:meth:`FormationCore.cause_name`; 0 = none).
    Fresh arrays every step (unless :attr:`FormationCore.recycle_outputs`: then
    :meth:`FormationCore.step_raw` alternates between two blocks of them).
    """

    obs: np.ndarray
    reward: np.ndarray
    fr: np.ndarray
    br: np.ndarray
    pose: np.ndarray
    velocity: np.ndarray
    tau: np.ndarray
    t: np.ndarray
    ref_error: np.ndarray
    be: np.ndarray
    cause: np.ndarray


#: the serial/prange chooser (now :class:`.backends.VariantTuner`; this alias is for older imports).
_VariantTuner = VariantTuner


class FormationCore:
    """``num_envs`` copies of a scenario stepped in single array operations.

    Args:
        config: the validated scenario.
        num_envs: batch size, >= 1, with ``num_envs * n_robots <= MAX_ROBOT_SLOTS``.
        backend: ``"numba"`` (fused compiled kernel) or ``"numpy"`` (the
            readable reference); ``None``: :func:`default_backend`.
    """

    def __init__(self, config: ScenarioConfig, num_envs: int = 1, backend: str | None = None):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: an integer >= 1, got {num_envs!r}")
        backend = resolve_backend(backend)
        self.backend = backend
        self.config = config
        self.num_envs = E = int(num_envs)
        self.graph: FormationGraph = build_graph(config.formation)
        N = self.n_robots = self.graph.n_robots
        if E * N > MAX_ROBOT_SLOTS:
            raise ValueError(
                f"num_envs: num_envs x robots = {E} x {N} = {E * N} exceeds the limit of {MAX_ROBOT_SLOTS} "
                f"(environment, robot) slots; this batch would need about "
                f"{memory_estimate(E, N) / 2**30:.1f} GiB. Use fewer environments (or robots) per batch"
            )
        self.names = self.graph.names
        rc = config.robot
        self.dt = config.sim.dt
        self.substeps = config.sim.physics_steps_per_action
        self.dt_control = self.dt * self.substeps
        self.max_cycles = config.sim.max_cycles
        # -- per-robot plant parameters (eq. 3)
        m = np.full(N, rc.mass)
        inertia = np.full(N, rc.inertia)
        mu = np.zeros((N, 4))
        for k, name in enumerate(self.names):
            o = config.robots.get(name)
            if o is not None and o.mass is not None:
                m[k] = o.mass
            if o is not None and o.inertia is not None:
                inertia[k] = o.inertia
            fr = (o.friction if o is not None and o.friction is not None else None) or rc.friction_table.get(
                name, rc.friction_default
            )
            mu[k] = fr
        d = np.full(N, rc.front_distance)
        a = np.full(N, rc.com_offset)
        m22 = inertia - m * d**2 if rc.com_offset == 0 else rc.com_inertia + m * a**2
        if np.any(m22 <= 0):
            raise ValueError(f"robot.inertia: the reduced inertia must be > 0, got {m22}")
        self.true_friction = mu.copy()
        self.params = dyn.PlantParams(
            m=m, m22=m22, a=a, d=d, R=np.full(N, rc.axle_half_length), r=np.full(N, rc.wheel_radius),
            mu=mu if config.effects.friction else np.zeros_like(mu),
        )
        self.tau_max = rc.tau_max
        self.body_radius = rc.body_radius
        self.body_offset = rc.body_offset
        # -- formation graph arrays
        self.parent = self.graph.parent
        self.parent_safe = np.where(self.parent < 0, 0, self.parent)
        self.is_root = self.parent < 0
        self.sep_d = self.graph.separation
        self.brg_d = self.graph.bearing
        # -- reference and obstacles
        horizon = self.max_cycles * self.dt_control
        self.reference: ReferenceProfile = compile_reference(config.reference, horizon)
        self.obstacles: ObstacleArrays = compile_obstacles(config.obstacles)
        #: this scenario's observation layout: :data:`.layouts.OBS` + enabled optional fields
        #: (``obstacles.sensing: k_nearest`` appends :mod:`.knn_sensing`'s channels; see :meth:`_sense_extra`)
        self.obs_layout = layouts.observation_layout(config)
        self.obs_fields = self.obs_layout.fields
        self.obs_dim = self.obs_layout.n
        ob = config.obstacles
        self.knn_k = int(ob.k) if ob.sensing == "k_nearest" else 0
        self._init_randomize()
        # -- controlled robots
        ctl = config.controlled if config.controlled is not None else self.names
        ctl = set(ctl)  # (sets: construction stays linear in robots)
        self.controlled = np.array([k for k, n in enumerate(self.names) if n in ctl], dtype=np.int64)
        self.uncontrolled = np.array([k for k, n in enumerate(self.names) if n not in ctl], dtype=np.int64)
        self.velocity_mode = config.action.mode == "velocity"
        self.action_high = (
            np.array([config.action.v_max, config.action.omega_max])
            if self.velocity_mode
            else np.array([self.tau_max, self.tau_max])
        )
        #: agent action <-> physical command (``action.normalize``); the faces apply
        #: :meth:`ActionMap.to_physical` to the agents' actions before :meth:`step`
        self.action_map = action_map.for_config(config)
        # -- the velocity-mode inner loop (action.inner_loop): "pi" or a torque law (sim/tracking_laws.py)
        ac = config.action
        self.inner_loop = ac.inner_loop if self.velocity_mode else "pi"
        #: the torque inner loop's effective parameters (Section IV, its variant, ``action.inner_params``)
        self.inner_gains = tracking_laws.resolve_inner_loop(self.inner_loop, ac.inner_variant, ac.inner_params)
        #: its code (:data:`.tracking_laws.INNER_LOOP_CODES`; 0: the PI loop, or torque mode)
        self.inner_code = tracking_laws.INNER_LOOP_CODES[self.inner_loop]
        uses_nn = self.inner_loop in ("nn_rise", "nn")
        self.inner_layout = tracking_laws.InnerState(self.inner_gains["N_h"]) if uses_nn else None
        # -- state
        self.q = np.zeros((E, N, 3))
        self.vel = np.zeros((E, N, 2))
        self.ref_pose = np.zeros((E, 3))
        self.t = np.zeros(E)
        self.steps = np.zeros(E, dtype=np.int64)
        self.last_tau = np.zeros((E, N, 2))
        self.pi_int = np.zeros((E, N, 2))
        #: ``(E, N, InnerState(N_h).n)`` the NN inner loop's packed state per robot (:class:`.tracking_laws.InnerState`:
        #: ``Ŵ``, ``V``, RISE integral, ``e_c(0)``); ``(E, N, 0)`` for the PI and computed-torque loops
        self.inner_state = np.zeros((E, N, self.inner_layout.n if uses_nn else 0))
        self.keys = np.zeros(E, dtype=np.uint64)
        self.done = np.ones(E, dtype=bool)
        self.diverged_at = np.full(E, np.nan)
        self.saturated_steps = np.zeros((E, N), dtype=np.int64)
        self.obs = np.zeros((E, N, self.obs_dim))
        self._last_raw: RawStep | None = None
        self.last_info = {}
        # the last finite (pose, velocity, fr) of every environment (see _hold_last_finite)
        self._finite_ref: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._finite_overlay: list = []
        self._seeded = np.zeros(E, dtype=bool)
        #: ``(5,)`` str array: the ``divergence_cause`` text of every :attr:`RawStep.cause` code
        #: (:func:`.outcomes.cause_texts` with this scenario's thresholds; index 0, not diverged: ``""``)
        self.cause_names = np.array(outcomes.cause_texts(config.termination))
        #: numba backend: :meth:`step_raw` writes into two output blocks in turn (each one overwritten
        #: two steps later) instead of fresh arrays. Only for a face that copies everything it hands out
        #: (the ParallelEnv sets it); off by default, so the :class:`RawStep` contract ("fresh arrays") holds.
        self.recycle_outputs = False
        self._ring: list | None = None
        self._ring_k = 0
        # the serial kernel's calls bound to a face's own action buffer (bind_actions; not pickled)
        self._bound_actions: np.ndarray | None = None
        self._bound: tuple | None = None
        self._single = E == 1
        if backend == "numba":
            self._init_numba()

    # ------------------------------------------------------------------
    # Reset
    # ------------------------------------------------------------------
    def reset(self, mask: np.ndarray | None = None, seeds: list[int | None] | None = None) -> StepResult:
        """Reset the environments selected by ``mask`` (all by default).

        Args:
            mask: ``(E,)`` bool; environments to reset.
            seeds: one seed per selected environment (or ``None`` to continue
                that environment's key sequence; a never-seeded environment
                then draws OS entropy).

        With a ``randomize`` section, each reset environment first draws its
        episode's parameters from its key (:meth:`_randomize_reset`).
        """
        E, N = self.num_envs, self.n_robots
        mask = np.ones(E, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(mask)
        seeds = [None] * len(idx) if seeds is None else list(seeds)
        if len(seeds) != len(idx):
            raise ValueError(f"seeds: one per reset environment ({len(idx)}), got {len(seeds)}")
        cont = np.array([s is None for s in seeds], dtype=bool) & self._seeded[idx]
        for k, s, c in zip(idx, seeds, cont):  # reset-time only, not the step hot path
            if not c:
                self.keys[k] = rng.seed_key(s)
                self._seeded[k] = True
        if cont.any():  # continue those environments' key sequences (element-wise, batched)
            self.keys[idx[cont]] = rng.next_key(self.keys[idx[cont]])
        keys = self.keys[idx]
        ref0 = np.broadcast_to(self.reference.start, (len(idx), 3)).copy()
        root_front = ref0.copy()
        d = self.params.d
        root_front[:, 0] += d[0] * np.cos(ref0[:, 2])
        root_front[:, 1] += d[0] * np.sin(ref0[:, 2])
        if self.randomized:
            init_offset, init_heading = self._randomize_reset(idx, keys)
            q = self._desired_positions_env(idx, root_front)
        else:
            init_offset, init_heading = self.config.init.offset, self.config.init.heading_offset_deg
            q = desired_positions(self.graph, root_front, d)
        if self._rand_obstacles:
            self._randomize_obstacles(idx, keys, ref0, q)
        u = rng.uniform(keys, np.zeros(len(idx), dtype=np.uint64), rng.STREAM_RESET, 3 * N).reshape(-1, N, 3)
        radius = np.reshape(init_offset, (-1, 1)) * np.sqrt(u[..., 0])
        ang = 2.0 * np.pi * u[..., 1]
        off = np.stack((radius * np.cos(ang), radius * np.sin(ang)), axis=-1)
        off[:, self.is_root] = 0.0
        q[..., :2] += off
        hdg = np.deg2rad(np.reshape(init_heading, (-1, 1))) * (2.0 * u[..., 2] - 1.0)
        hdg[:, self.is_root] = 0.0
        q[..., 2] += hdg
        if self.config.init.speed is not None:
            speed = self.config.init.speed
        else:
            speed = self.reference.v[idx][:, None] if np.ndim(self.reference.v) else self.reference.v
        self.q[idx] = q
        self.vel[idx] = 0.0
        self.vel[idx, :, 0] = speed
        if self.randomized and self.backend == "numba":
            self._pack_kernel_params()
        self.ref_pose[idx] = ref0
        self.t[idx] = 0.0
        self.steps[idx] = 0
        self.last_tau[idx] = 0.0
        self.pi_int[idx] = 0.0
        self._reset_inner(idx, keys)
        self.done[idx] = False
        self.diverged_at[idx] = np.nan
        self.saturated_steps[idx] = 0
        if self.backend == "numba":
            res = self._reset_observe_numba(mask)
        else:
            res = self._observe(mask, np.zeros((E, N, 2)))
            res.reward[:] = 0.0
        # A reset never ends an episode: a start in collision or beyond the
        # divergence limits is reported by the first step.
        self.done[idx] = False
        self.diverged_at[idx] = np.nan
        if self._last_raw is not None:
            self._last_raw.be[1:, idx] = False
        if res is not None:
            res.terminated[idx] = False
            res.truncated[idx] = False
        raw = self._last_raw
        self._remember_reset(mask, raw.pose, raw.velocity, raw.fr)
        return res

    # ------------------------------------------------------------------
    # Step
    # ------------------------------------------------------------------
    def clip_actions(self, actions: np.ndarray) -> np.ndarray:
        """Clip finite actions to the action space (documented behaviour)."""
        return np.clip(actions, -self.action_high, self.action_high)

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every environment by one control sample.

        Args:
            actions: ``(E, N, 2)`` actions of all robots (finite; clipped here).
                Environments whose episode is over are stepped anyway (their
                result is meaningless and a face must reset them).
        """
        if self.backend == "numba":
            out = self._step_numba(actions)
            return StepResult(out.obs, out.reward, out.be[1], out.be[2], self.last_info)
        p, dt = self.params, self.dt
        a = self.clip_actions(np.asarray(actions, dtype=np.float64))
        E, N = self.num_envs, self.n_robots
        if self.config.effects.disturbance and self.config.effects.disturbance_std > 0:
            tau_d = self.config.effects.disturbance_std * rng.normal(
                self.keys, self.steps, rng.STREAM_DISTURBANCE, 2 * N
            ).reshape(E, N, 2)
        else:
            tau_d = np.zeros((E, N, 2))
        q, vel, ref, t = self.q, self.vel, self.ref_pose, self.t
        tau = a
        saturated = np.zeros((E, N), dtype=bool)
        first = (self.steps == 0)[:, None]  # the first physics step of an episode (e_c(0) of a torque inner loop)
        for k in range(self.substeps):
            if self.velocity_mode:
                if self.inner_code:
                    tau, sat = self._torque_inner_loop(a, q, vel, first & (k == 0))
                else:
                    tau, sat = self._inner_loop(a, vel)
                saturated |= sat
            else:
                saturated |= np.any(np.abs(tau) >= self.tau_max, axis=-1)
            tau_bar = dyn.input_transform(tau, p.R, p.r)
            q, vel = dyn.rk4_step(q, vel, tau_bar, tau_d, p, dt)
            ref = self._reference_rk4(ref, t, dt)
            t = t + dt
        self.q, self.vel, self.ref_pose, self.t = q, vel, ref, t
        self.last_tau = tau
        self.steps = self.steps + 1
        self.saturated_steps += saturated
        return self._observe(~self.done, tau, saturated)

    def _inner_loop(self, vc: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Built-in PI velocity loop of ``action.mode: velocity``.

        ``tau_bar = Mbar (kp e + ki int e)`` with ``e = v_c - vbar`` and the
        nominal ``Mbar``; wheel torques are clipped to ``tau_max`` and the
        integrator does not wind up while saturated.
        """
        p, ac = self.params, self.config.action
        t0, t1, iv, iw, sat = dyn.pi_velocity_loop(vc[..., 0], vc[..., 1], vel[..., 0], vel[..., 1], self.pi_int[..., 0],
                                                   self.pi_int[..., 1], p.m, p.m22, p.R, p.r, ac.inner_kp, ac.inner_ki,
                                                   self.dt, self.tau_max)
        self.pi_int = np.stack((iv, iw), axis=-1)
        return np.stack((t0, t1), axis=-1), sat

    def _torque_inner_loop(self, vc: np.ndarray, q: np.ndarray, vel: np.ndarray, first: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """The torque inner loop of ``action.inner_loop`` (:func:`.tracking_laws.torque_inner_step`), one physics
        step: the held command ``vc`` ``(E, N, 2)`` tracked with the true ``q``, ``vel``; ``first`` ``(E, 1)``."""
        p = self.params
        t0, t1, sat = tracking_laws.torque_inner_step(
            self.inner_code, self.inner_gains, self.inner_state, first, vc[..., 0], vc[..., 1], wrap_angle(q[..., 2]),
            vel[..., 0], vel[..., 1], p.m, p.m22, p.a, p.R, p.r, p.mu, self.is_root, self.tau_max, self.dt)
        return np.stack((t0, t1), axis=-1), sat

    def _reset_inner(self, idx: np.ndarray, keys: np.ndarray) -> None:
        """Reset the torque inner loop's state of the environments ``idx``: ``Ŵ = 0``, the RISE integral 0, and
        the NN input weights ``V = U(-1, 1)/√10`` per robot from the environment's stream ``STREAM_INNER``."""
        lay = self.inner_layout
        if lay is None:
            return
        self.inner_state[idx] = 0.0
        n_in = tracking_laws.NN_INPUTS_LEADER
        nv = n_in * lay.N_h
        u = rng.uniform(keys, np.zeros(len(idx), dtype=np.uint64), rng.STREAM_INNER, self.n_robots * nv)
        self.inner_state[idx, :, lay.v:lay.v + nv] = (2.0 * u.reshape(len(idx), self.n_robots, nv) - 1.0) / np.sqrt(n_in)

    def _reference_rk4(self, ref: np.ndarray, t: np.ndarray, dt: float) -> np.ndarray:
        """RK4 of the virtual unicycle (4): ``(v_r cos th, v_r sin th, omega_r)``."""
        v0 = self.reference.velocities(t)
        vh = self.reference.velocities(t + 0.5 * dt)
        v1 = self.reference.velocities(t + dt)
        return np.stack(reference_rk4(ref[:, 0], ref[:, 1], ref[:, 2], v0[:, 0], vh[:, 0], v1[:, 0], v0[:, 1], vh[:, 1],
                                      v1[:, 1], dt), axis=-1)

    # ------------------------------------------------------------------
    # Measurement, observation, reward, termination
    # ------------------------------------------------------------------
    def _observe(self, active: np.ndarray, tau: np.ndarray, saturated: np.ndarray | None = None) -> StepResult:
        E, N = self.num_envs, self.n_robots
        cfg = self.config
        p = self.params
        q, vel = self.q, self.vel
        th = q[..., 2]
        # true separation / bearing to own leader, eqs. (5)-(6)
        lq = q[:, self.parent_safe]
        dl = p.d[self.parent_safe]
        lth = lq[..., 2]
        L, psi = leader_separation_bearing(q[..., 0], q[..., 1], lq[..., 0], lq[..., 1], lth, np.cos(lth), np.sin(lth),
                                           dl)
        L = np.where(self.is_root, 0.0, L)
        psi = np.where(self.is_root, 0.0, psi)
        sep_err = np.where(self.is_root, 0.0, self.sep_d - L)
        brg_err = np.where(self.is_root, 0.0, wrap_angle(self.brg_d - psi))
        # leader error to the virtual reference (eq. 32), at the axle centre
        rth = th[:, 0]
        ref_err = np.stack(reference_error(self.ref_pose[:, 0], self.ref_pose[:, 1], self.ref_pose[:, 2], q[:, 0, 0],
                                           q[:, 0, 1], rth, np.cos(rth), np.sin(rth), p.d[0]), axis=-1)
        # obstacle sensing
        centers = self.body_centers()
        cpos = circle_positions(self.obstacles, self.t)
        near = nearest_obstacle(centers, th, self.body_radius, cpos, self.obstacles)
        # noise, per control sample
        if cfg.effects.noise:
            z = rng.normal(self.keys, self.steps, rng.STREAM_NOISE, 4 * N).reshape(E, N, 4)
            ef = cfg.effects
            v_m = vel[..., 0] + ef.noise_velocity * z[..., 0]
            w_m = vel[..., 1] + ef.noise_velocity * z[..., 1]
            L_m = np.where(self.is_root, 0.0, L + ef.noise_separation * z[..., 2])
            psi_m = np.where(self.is_root, 0.0, psi + ef.noise_bearing * z[..., 3])
        else:
            v_m, w_m, L_m, psi_m = vel[..., 0], vel[..., 1], L, psi
        refv = self.reference.velocities(self.t)  # (E, 6)
        thw = wrap_angle(th)
        ps, first = self.parent_safe, np.arange(N) == 0
        row = outcomes.observation_row(self.is_root, first, L_m, psi_m, self.sep_d, self.brg_d, v_m, w_m, thw,
                                       v_m[:, ps], w_m[:, ps], thw[:, ps], tau[:, ps, 0], tau[:, ps, 1], near.distance,
                                       near.angle, ref_err[:, None, 0], ref_err[:, None, 1], ref_err[:, None, 2],
                                       *(refv[:, None, k] for k in range(6)))
        obs = np.empty((E, N, self.obs_dim))
        for k, value in enumerate(row):  # the columns of layouts.OBS
            obs[..., k] = value
        self._sense_extra(obs)
        # reward terms
        tau = np.asarray(tau, dtype=np.float64)
        collided = near.collision
        rw = cfg.reward
        form = outcomes.formation_error(first, ref_err[:, None, 0], ref_err[:, None, 1], ref_err[:, None, 2],
                                        sep_err, brg_err)
        r_form, r_effort, r_coll = outcomes.reward_terms(form, tau[..., 0], tau[..., 1], collided, self.tau_max**2,
                                                         rw.formation, rw.effort, rw.collision)
        reward = r_form + r_effort + r_coll
        # divergence
        tc = cfg.termination
        finite = np.all(np.isfinite(q), axis=(-1, -2)) & np.all(np.isfinite(vel), axis=(-1, -2))
        runaway_v = np.any(np.abs(vel[..., 0]) > tc.max_speed, axis=-1)
        runaway_w = np.any(np.abs(vel[..., 1]) > tc.max_omega, axis=-1)
        scale = outcomes.divergence_scale(tc.max_error_factor, self.is_root, self.sep_d)
        runaway_e = np.any(outcomes.error_runaway(first, ref_err[:, None, 0], ref_err[:, None, 1], sep_err, scale), axis=-1)
        cause = outcomes.divergence_code(finite, runaway_v, runaway_w, runaway_e)
        diverged = (cause != outcomes.CAUSE_NONE) & active
        newly = diverged & np.isnan(self.diverged_at)
        self.diverged_at = np.where(newly, self.t, self.diverged_at)
        if np.any(~np.isfinite(obs)):
            obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
            reward = np.nan_to_num(reward, nan=-1e6, posinf=-1e6, neginf=-1e6)
        any_collision = np.any(collided, axis=-1)
        terminated = active & (diverged | (tc.on_collision & any_collision))
        truncated = active & ~terminated & (self.steps >= self.max_cycles)
        self.done = self.done | terminated | truncated
        self.obs = obs
        sat = np.zeros((E, N), dtype=bool) if saturated is None else saturated
        fr = np.empty((layouts.FR.n, E, N))
        fr[_F.SEPARATION_ERROR], fr[_F.BEARING_ERROR] = sep_err, brg_err
        fr[_F.CLEARANCE_OBSTACLES], fr[_F.CLEARANCE_ROBOTS] = near.clearance_obstacles, near.clearance_robots
        fr[_F.REWARD_FORMATION], fr[_F.REWARD_EFFORT], fr[_F.REWARD_COLLISION] = r_form, r_effort, r_coll
        br = np.empty((layouts.BR.n, E, N), dtype=bool)
        br[_B.COLLISION], br[_B.SATURATED] = collided, sat
        raw = RawStep(obs, reward, fr, br, q.copy(), vel.copy(), tau.copy(), self.t.copy(), ref_err,
                      np.stack((diverged, terminated, truncated)), np.where(diverged, cause, outcomes.CAUSE_NONE
                                                                            ).astype(np.int8))
        self._last_raw = raw
        self._last_info = None
        be = raw.be
        return StepResult(obs, reward, be[1], be[2], self.last_info)

    # ------------------------------------------------------------------
    # Raw outputs (what the faces consume; cheap to produce)
    # ------------------------------------------------------------------
    def step_raw(self, actions: np.ndarray) -> RawStep:
        """:meth:`step` returning the packed :class:`RawStep` arrays (no info dict is built).

        ``core.last_info`` is still available (built on first access).
        """
        if self.backend == "numba":
            out = self._step_numba(actions)
        else:  # a diverging state is reported by the step (cause, infos), not by numpy warnings
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                self.step(actions)
                out = self._last_raw
        self._end_step(out)
        return out

    def _end_step(self, out: RawStep) -> None:
        """The end of every step (:meth:`step_raw`, :meth:`finish_raw`): diverged environments keep their
        last finite state (:meth:`_hold_last_finite`); this step's outputs are the next one's last finite state."""
        be = out.be
        if be.item(0) if self._single else be[0].any():  # some environment diverged: rare, never the hot path
            self._hold_last_finite(out)
        self._finite_ref = (out.pose, out.velocity, out.fr)  # fresh arrays: a reference, no copy
        self._finite_overlay = []

    def _remember_reset(self, mask: np.ndarray, pose: np.ndarray, vel: np.ndarray, fr: np.ndarray) -> None:
        """After a reset: the reset rows' state is the last finite one of those environments."""
        if mask.all():
            self._finite_ref = (pose, vel, fr)
            self._finite_overlay = []
        elif self._finite_ref is not None:  # copies of the reset rows only
            idx = np.flatnonzero(mask)
            self._finite_overlay.append((idx, pose[idx].copy(), vel[idx].copy(), fr[:, idx].copy()))

    def _last_finite(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(pose, velocity, fr)`` of ``rows`` before the step just taken (``None`` if unknown)."""
        if self._finite_ref is None:
            return None
        p0, v0, f0 = self._finite_ref
        pose, vel, fr = p0[rows], v0[rows], f0[:, rows]  # (fancy indexing: copies)
        for idx, p, v, f in self._finite_overlay:
            where = np.searchsorted(idx, rows)
            hit = (where < len(idx)) & (idx[np.minimum(where, len(idx) - 1)] == rows)
            pose[hit], vel[hit], fr[:, hit] = p[where[hit]], v[where[hit]], f[:, where[hit]]
        return pose, vel, fr

    def _hold_last_finite(self, out: RawStep) -> None:
        """Diverged environments with a non-finite state or output keep their last finite state.

        Their episode has ended (``diverged``, terminated). Where the state or
        one of this step's pose/velocity/error outputs is not finite (a
        ``"non-finite state"``, or a runaway so large that its errors overflow),
        the state (:meth:`state`), ``pose``/``velocity`` and the float
        per-robot outputs ``fr`` are those before the step (the last finite
        state); any remaining non-finite output of a diverged environment is 0,
        as the observations already are. The divergence stays flagged in
        ``be`` and ``cause``.
        """
        div = np.flatnonzero(out.be[0])
        fin = lambda a, axes: np.isfinite(a).all(axis=axes)  # noqa: E731

        def fin_fr(fr):  # the clearances are +inf when there is nothing to be near: finite enough
            return fin(fr[_FR_FINITE], (0, -1)) & ((fr[_FR_CLEARANCE] == np.inf) | np.isfinite(fr[_FR_CLEARANCE])
                                                   ).all(axis=(0, -1))

        sick = ~(fin(self.q[div], (-1, -2)) & fin(self.vel[div], (-1, -2)) & fin(out.pose[div], (-1, -2))
                 & fin(out.velocity[div], (-1, -2)) & fin_fr(out.fr[:, div]))
        bad = div[sick]
        if bad.size == 0:
            return
        last = self._last_finite(bad)
        if last is not None:
            pose, vel, fr = last
            ok = fin(pose, (-1, -2)) & fin(vel, (-1, -2)) & fin_fr(fr)
            keep = bad[ok]
            out.pose[keep] = pose[ok]
            out.velocity[keep] = vel[ok]
            out.fr[:, keep] = fr[:, ok]
            self.q[keep] = pose[ok]
            self.vel[keep] = vel[ok]
        bad = div
        clear = out.fr[_FR_CLEARANCE][:, bad]
        if not fin_fr(out.fr[:, bad]).all():  # unknown clearance: nothing known to be near
            out.fr[_FR_CLEARANCE[0]:_FR_CLEARANCE[-1] + 1, bad] = np.nan_to_num(clear, nan=np.inf, neginf=np.inf,
                                                                                   posinf=np.inf)
        for a in (out.fr, out.pose, out.velocity, out.tau, out.ref_error, out.reward):
            sub = a[_FR_FINITE][:, bad] if a is out.fr else a[bad]
            if not np.isfinite(sub).all():
                fixed = np.nan_to_num(sub, nan=0.0, posinf=0.0, neginf=0.0)
                if a is out.fr:
                    a[_FR_FINITE[:, None], bad] = fixed
                else:
                    a[bad] = fixed
        for a in (self.q, self.vel):
            if not np.isfinite(a[bad]).all():
                a[bad] = np.nan_to_num(a[bad], nan=0.0, posinf=0.0, neginf=0.0)
        if self._last_raw is out:  # the info dict, if built, follows the fixed outputs
            self._last_info = None

    def reset_raw(self, mask: np.ndarray | None = None, seeds: list[int | None] | None = None) -> RawStep:
        """:meth:`reset` returning the packed :class:`RawStep` arrays (rows of the
        environments not in ``mask`` are meaningless; with the numba backend they
        are not even computed, and a partial reset leaves ``core.obs`` alone)."""
        if self.backend == "numba":
            self._raw_reset = True
            try:
                self.reset(mask, seeds)
            finally:
                self._raw_reset = False
            return self._last_raw
        self.reset(mask, seeds)
        return self._last_raw

    @property
    def last_info(self) -> dict:
        """Info dict of the last step or reset (see :meth:`_observe`)."""
        if self._last_info is None:
            self._last_info = self._info_from_raw(self._last_raw)
        return self._last_info

    @last_info.setter
    def last_info(self, value: dict) -> None:
        self._last_info = value
        self._last_raw = None

    def _info_from_raw(self, raw: RawStep) -> dict:
        return self.info_arrays(raw)

    def info_arrays(self, raw: RawStep, divergence_time: np.ndarray | None = None) -> dict:
        """The info dict of a packed step over all robots: :func:`info_dict` of ``raw`` with this
        scenario's cause texts (and ``divergence_time`` when given)."""
        return info_dict(raw.fr, raw.br, t=raw.t, ref_error=raw.ref_error, pose=raw.pose, velocity=raw.velocity,
                         tau=raw.tau, diverged=raw.be[0], divergence_cause=self.cause_names[raw.cause],
                         divergence_time=divergence_time)

    def cause_name(self, code: int) -> str:
        """Divergence cause string of a :attr:`RawStep.cause` code."""
        return str(self.cause_names[code])

    # ------------------------------------------------------------------
    # Compiled backend (same computation as step/_observe above, fused)
    # ------------------------------------------------------------------
    def _init_numba(self) -> None:
        E, N = self.num_envs, self.n_robots
        self._pack_kernel_params()
        self._order = np.tile(np.arange(N, dtype=np.int64), (E, 1))
        self._axis = np.zeros(E, dtype=np.int64)
        self._work = np.zeros((E, N, layouts.WORK.n))
        self._cwork = np.zeros((E, self.obstacles.n_circles, 2))
        self._parallel = E >= kernels.PARALLEL_MIN_ENVS
        self._tuner = _VariantTuner() if self._parallel else None
        self._raw_reset = False

    def _pack_kernel_params(self) -> None:
        self._bound = None  # the bound calls hold the parameter arrays: bound again at the next step
        self._kp = kernels.pack_params(self)
        self._kparams = tuple(self._kp[k] for k in ("P", "parent", "sc", "ev", "turns", "circ", "ppts", "pcum", "pdir",
                                                     "walls"))

    # ------------------------------------------------------------------
    # Per-reset randomisation (config ``randomize``; the draws: :mod:`.randomization`)
    # ------------------------------------------------------------------
    def _init_randomize(self) -> None:
        """Per-environment parameter arrays for what ``config.randomize`` draws at reset.

        Without a ``randomize`` section nothing changes: the plant, formation,
        reference and obstacle parameters stay the per-robot / global arrays
        above, shared by every environment. With it, the randomised ones get a
        leading environment axis (``params.m``, ``params.m22``, ``params.mu``:
        ``(E, N)``, ``(E, N)``, ``(E, N, 4)``; ``sep_d``, ``brg_d``: ``(E, N)``;
        ``reference``: a :class:`ReferenceProfile` whose ``v`` is ``(E,)`` and turns
        ``(E, K)``; ``obstacles``: circles ``(E, M, ...)``, the random ones after
        the configured ones), filled row by row at every reset.
        """
        rz = self.config.randomize
        self.randomized = rz.active
        self._rand_obstacles = rz.obstacles is not None and rz.obstacles.count[1] > 0
        if not self.randomized:
            return
        E, N = self.num_envs, self.n_robots
        rc = self.config.robot
        p = self.params
        self._base_mass = p.m.copy()
        self._base_inertia = (p.m22 + p.m * p.d**2) if rc.com_offset == 0 else np.full(N, rc.com_inertia)
        self._base_mu = p.mu.copy()
        self.params = dataclasses.replace(p, m=np.broadcast_to(p.m, (E, N)).copy(),
                                          m22=np.broadcast_to(p.m22, (E, N)).copy(),
                                          mu=np.broadcast_to(p.mu, (E, N, 4)).copy())
        self.sep_d = np.broadcast_to(self.graph.separation, (E, N)).copy()
        self.brg_d = np.broadcast_to(self.graph.bearing, (E, N)).copy()
        ref = self.reference
        self._base_reference = ref
        K = randomization.max_turns(self.config, len(ref.turn_t0))
        t0 = np.full((E, K), np.inf)
        T = np.ones((E, K))
        ang = np.zeros((E, K))
        k0 = min(K, len(ref.turn_t0))
        t0[:, :k0], T[:, :k0], ang[:, :k0] = ref.turn_t0[:k0], ref.turn_T[:k0], ref.turn_angle[:k0]
        self.reference = dataclasses.replace(ref, v=np.full(E, ref.v), turn_t0=t0, turn_T=T, turn_angle=ang)
        if self._rand_obstacles:
            ob = self.obstacles
            self._n_fixed_circles = M0 = ob.n_circles
            M = M0 + randomization.max_random_obstacles(self.config)
            pad = M - M0

            def grow(a: np.ndarray, fill: float) -> np.ndarray:
                return np.concatenate((a, np.full((pad,) + a.shape[1:], fill, dtype=a.dtype)), axis=0)

            path_points = np.concatenate((ob.path_points, np.zeros((pad,) + ob.path_points.shape[1:])), axis=0)
            path_cum = np.concatenate((ob.path_cum, np.full((pad, ob.path_cum.shape[1]), np.inf)), axis=0)
            path_cum[M0:, 0] = 0.0
            self.obstacles = dataclasses.replace(
                ob,
                centre0=np.broadcast_to(grow(ob.centre0, 0.0), (E, M, 2)).copy(),
                velocity=np.broadcast_to(grow(ob.velocity, 0.0), (E, M, 2)).copy(),
                radius=np.broadcast_to(grow(ob.radius, -np.inf), (E, M)).copy(),
                has_path=grow(ob.has_path, False), loop=grow(ob.loop, False), path_points=path_points,
                path_cum=path_cum, path_seg_len=grow(ob.path_seg_len, 0.0), path_seg_dir=grow(ob.path_seg_dir, 0.0),
                path_n_points=grow(ob.path_n_points, 2), path_length=grow(ob.path_length, 0.0),
                path_period=grow(ob.path_period, 1.0), speed=grow(ob.speed, 0.0))

    def _randomize_reset(self, idx: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Draw the randomised parameters of the environments ``idx``; returns their init bounds."""
        rz, cfg = self.config.randomize, self.config
        p = self.params
        if rz.reference is not None:
            b = self._base_reference
            dr = randomization.draw_reference(rz.reference, keys, b.v, b.turn_t0, b.turn_T, b.turn_angle)
            self.reference.v[idx] = dr.v
            self.reference.turn_t0[idx] = dr.turn_t0
            self.reference.turn_T[idx] = dr.turn_T
            self.reference.turn_angle[idx] = dr.turn_angle
        if rz.formation is not None:
            sep, brg = randomization.draw_formation(cfg, keys, self.graph.separation, self.graph.bearing, self.is_root)
            self.sep_d[idx], self.brg_d[idx] = sep, brg
        if rz.plant is not None and rz.plant.active:
            dp = randomization.draw_plant(cfg, keys, self._base_mass, self._base_inertia, self._base_mu)
            p.m[idx] = dp.mass
            p.m22[idx] = dp.inertia - dp.mass * p.d**2 if cfg.robot.com_offset == 0 else \
                cfg.robot.com_inertia + dp.mass * p.a**2
            p.mu[idx] = dp.friction  # the base is zeros with friction off
        return randomization.draw_init(cfg, keys)

    def _desired_positions_env(self, idx: np.ndarray, root_front: np.ndarray) -> np.ndarray:
        """:func:`~rise_formation_env.sim.formation.desired_positions` with the environments' own ``L_d``, ``Psi_d``."""
        N = self.n_robots
        sep, brg, d = self.sep_d[idx], self.brg_d[idx], self.params.d
        q = np.zeros((len(idx), N, 3))
        q[:, 0] = root_front
        for k in range(1, N):  # reset-time only, topological order
            pk = self.graph.parent[k]
            q[:, k, :2] = reference_position(q[:, pk], d[pk], sep[:, k], brg[:, k])
            q[:, k, 2] = q[:, pk, 2]
        return q

    def _randomize_obstacles(self, idx: np.ndarray, keys: np.ndarray, ref0: np.ndarray, q: np.ndarray) -> None:
        centres = point_behind_pose(q, self.body_offset)
        dr = randomization.draw_obstacles(self.config.randomize.obstacles, keys, ref0, centres, self.body_radius)
        M0 = self._n_fixed_circles
        ob = self.obstacles
        ob.centre0[idx, M0:] = dr.center
        ob.velocity[idx, M0:] = dr.velocity
        ob.radius[idx, M0:] = dr.radius

    def _new_outputs(self) -> RawStep:
        E, N = self.num_envs, self.n_robots
        empty = np.empty
        return RawStep(
            empty((E, N, self.obs_dim)), empty((E, N)), empty((layouts.FR.n, E, N)),
            empty((layouts.BR.n, E, N), dtype=bool), empty((E, N, 3)), empty((E, N, 2)),
            empty((E, N, 2)), empty(E), empty((E, 3)), empty((3, E), dtype=bool), empty(E, dtype=np.int8),
        )

    def _state_arrays(self) -> tuple:
        return (self.q, self.vel, self.ref_pose, self.t, self.steps, self.last_tau, self.pi_int, self.inner_state,
                self.keys, self.done, self.diverged_at, self.saturated_steps, self._order, self._axis, self._work,
                self._cwork)

    def kernel_state(self) -> tuple:
        """The 16 state arrays of the compiled kernel, in :func:`.step_kernel.step_envs`' order (updated in place by it).

        ``(q, vel, ref_pose, t, steps, last_tau, pi_int, inner_state, keys, done, diverged_at, saturated_steps,
        order, axis, work, cwork)``; numba backend only.
        """
        if self.backend != "numba":
            raise ValueError("kernel_state: only with backend='numba'")
        return self._state_arrays()

    def kernel_params(self) -> tuple:
        """The 10 packed parameter arrays (:data:`.step_kernel.PARAM_NAMES`) for :func:`.step_kernel.step_envs`.

        Repacked at every reset of a scenario with a ``randomize`` section: fetch them again after a reset.
        """
        if self.backend != "numba":
            raise ValueError("kernel_params: only with backend='numba'")
        return self._kparams

    def new_raw(self) -> RawStep:
        """Fresh, uninitialised output arrays of one step (``tuple(...)`` of it is :func:`.step_kernel.step_envs`' ``out``)."""
        return self._new_outputs()

    def finish_raw(self, out: RawStep, before: tuple | None = None) -> None:
        """Adopt the outputs of control samples computed outside :meth:`step` (a fused rollout,
        :mod:`rise_formation_env.bench.rollout`): ``core.obs``, :attr:`last_raw`, ``last_info`` and the
        last-finite state follow them, exactly as at the end of :meth:`step_raw`.

        Args:
            out: the outputs of the last sample (``tuple(out)`` was :func:`.step_kernel.step_envs`' ``out``).
            before: ``(pose (E, N, 3), velocity (E, N, 2), fr (FR.n, E, N))`` before that last sample,
                when several samples were taken outside (a diverging last sample keeps that state);
                ``None``: the outputs of the last :meth:`step_raw` or reset.
        """
        if before is not None:
            self._finite_ref, self._finite_overlay = before, []
        self._finish_numba(out)
        self._end_step(out)

    @property
    def last_raw(self) -> RawStep | None:
        """The :class:`RawStep` of the last reset or step on the numba backend (``None`` on numpy, or after
        ``last_info`` was assigned); the arrays are the core's: copy what you keep."""
        return self._last_raw

    def _finish_numba(self, out: RawStep) -> None:
        self._sense_extra(out.obs)
        self.obs = out.obs
        self._last_info = None
        self._last_raw = out

    def bind_actions(self, actions: np.ndarray) -> None:
        """Let :meth:`step_raw` take ``actions`` (the face's own ``(E, N, 2)`` C-contiguous float64 buffer,
        written in place before every step) by a call bound once: the serial kernel's compiled entry
        point with its argument tuple per output block, without the dispatcher's type resolution of the
        kernel's 40 arguments on every call (what a one-environment face pays per step). Only with
        :attr:`recycle_outputs` on the numba backend and the serial kernel (no variant tuner); otherwise,
        or for another ``actions`` array, :meth:`step_raw` takes the general path. Same results bit for
        bit: the same compiled function on the same arrays."""
        E, N = self.num_envs, self.n_robots
        if type(actions) is not np.ndarray or actions.dtype != np.float64 or actions.shape != (E, N, 2) \
                or not actions.flags.c_contiguous:
            raise ValueError(f"bind_actions: a C-contiguous float64 array of shape ({E}, {N}, 2), got {actions!r}")
        self._bound_actions = actions
        self._bound = None

    def _bind_serial(self) -> tuple | bool:
        """``(entry, args, out)`` of both output blocks for the bound action buffer (:meth:`bind_actions`),
        or ``False`` where the bound path does not apply (it then stays off until rebound)."""
        if not (self.recycle_outputs and self.backend == "numba" and self._tuner is None):
            return False
        if self._ring is None:
            self._ring = [self._new_outputs(), self._new_outputs()]
        fn, pre = kernels.step_serial.func, kernels.step_serial.args
        calls = []
        for out in self._ring:
            args = (*pre, self._bound_actions, *self._state_arrays(), *self._kparams, *out)
            try:  # the overload a dispatched call would run for exactly these argument types
                entry = fn.compile(tuple(fn.typeof_pyval(x) for x in args))
            except AttributeError:  # not a numba dispatcher (NUMBA_DISABLE_JIT): no bound path
                return False
            calls.append((entry, args, out))
        return tuple(calls)

    def __getstate__(self) -> dict:
        """Copies and pickles leave the bound kernel calls behind (compiled entry points); the next
        step binds them again on the copy's own arrays."""
        state = self.__dict__.copy()
        state["_bound"] = None
        return state

    def _step_numba(self, actions: np.ndarray) -> RawStep:
        if actions is self._bound_actions:  # the face's own buffer (bind_actions): one bound call
            bound = self._bound
            if bound is None:
                bound = self._bound = self._bind_serial()
            if bound:
                k = self._ring_k = self._ring_k ^ 1
                entry, args, out = bound[k]
                entry(*args)
                self._finish_numba(out)
                return out
        E, N = self.num_envs, self.n_robots
        a = np.ascontiguousarray(actions, dtype=np.float64)
        if a.shape != (E, N, 2):
            raise ValueError(f"actions: shape ({E}, {N}, 2), got {a.shape}")
        if self.recycle_outputs:  # the block of two steps ago: nothing of the core refers to it any more
            ring = self._ring
            if ring is None:
                ring = self._ring = [self._new_outputs(), self._new_outputs()]
            k = self._ring_k = self._ring_k ^ 1
            out = ring[k]
        else:
            out = self._new_outputs()
        if self._tuner is None:  # E = 1: the serial kernel without step_batch's branch
            kernels.step_serial(a, *self._state_arrays(), *self._kparams, *out)
        else:
            par = self._tuner.choose()
            t0 = time.perf_counter()
            ran = kernels.step_batch(par, a, *self._state_arrays(), *self._kparams, *out)
            self._tuner.record(ran, time.perf_counter() - t0)
        self._finish_numba(out)
        return out

    def _reset_observe_numba(self, mask: np.ndarray) -> StepResult | None:
        """Observation after a reset of the ``mask`` environments.

        :meth:`reset`: rows of the other environments keep their last
        observation; their reward and info rows are zeros (the numpy reference
        recomputes them with zero leader torques; a face uses only the reset
        rows). :meth:`reset_raw` (the faces' auto-reset path) skips that
        copying: the other rows of its outputs are undefined, and after a
        partial reset ``core.obs`` is left as it was (the face merges the reset
        rows it needs and may assign ``core.obs``).
        """
        mask = np.ascontiguousarray(mask, dtype=bool)
        out = self._new_outputs()
        full = mask.all()
        if not self._raw_reset and not full:
            for o in out[1:]:
                o[...] = 0
            out.obs[...] = self.obs
        kernels.observe_batch(mask, *self._state_arrays(), *self._kparams, *out)
        out.reward[mask] = 0.0
        if self._raw_reset:
            prev = self.obs
            self._finish_numba(out)
            if not full:
                self.obs = prev  # not updated: the face merges the reset rows it needs
            return None
        self._finish_numba(out)
        return StepResult(out.obs, out.reward, out.be[1], out.be[2], self.last_info)

    # ------------------------------------------------------------------
    # Optional observation channels (``obstacles.sensing: k_nearest``, :mod:`.knn_sensing`)
    # ------------------------------------------------------------------
    def observation_layout(self) -> dict[str, slice]:
        """Name -> slice of this core's observation (:data:`OBSERVATION_FIELDS` + the optional channels)."""
        return self.obs_layout.slices()

    def _sense_extra(self, obs: np.ndarray) -> None:
        """Fill the ``k_nearest`` columns (from ``obs_layout.offset(sensing.FIRST_FIELD)``) in place from the current state
        (after the main step or observation, both backends; nothing without ``k_nearest``)."""
        k = self.knn_k
        if not k:
            return
        E, N = self.num_envs, self.n_robots
        th = self.q[..., 2]
        ahead = self.params.d - self.body_offset  # disc centre ahead of the axle
        with np.errstate(over="ignore", invalid="ignore"):
            u = np.stack(dyn.point_velocity(np.sin(th), np.cos(th), self.vel[..., 0], self.vel[..., 1], ahead), axis=-1)
        ob = self.obstacles
        M = ob.n_circles
        cpos = circle_positions(ob, self.t).reshape(E, M, 2)
        cvel = circle_velocities(ob, self.t).reshape(E, M, 2)
        crad = np.broadcast_to(ob.radius, (E, M))
        ef = self.config.effects
        if ef.noise:
            z = rng.normal(self.keys, self.steps, rng.STREAM_SENSING, N * 2 * k * 4).reshape(E, N, 2, k, 4)
        else:
            z = np.zeros((E, N, 2, k, 4))
        sig = np.array((ef.noise_separation, ef.noise_bearing, ef.noise_velocity))
        with np.errstate(over="ignore", invalid="ignore"):
            sensing.sense_into(obs, self.obs_layout.offset(sensing.FIRST_FIELD), k, self.body_centers(), th, u, cpos, cvel, crad, ob.walls,
                               self.body_radius, ob.sensing_range, ob.min_distance, z, sig,
                               compiled=self.backend == "numba")

    # ------------------------------------------------------------------
    def state(self) -> np.ndarray:
        """Global state for centralised training, ``(E, N*5 + 3 + 1)``:
        every robot's ``(x, y, theta, v, omega)``, the virtual reference pose and time."""
        E = self.num_envs
        return np.concatenate(
            (np.concatenate((self.q, self.vel), axis=-1).reshape(E, -1), self.ref_pose, self.t[:, None]), axis=-1
        )

    @property
    def state_dim(self) -> int:
        return self.n_robots * 5 + 4

    def body_centers(self) -> np.ndarray:
        """``(E, N, 2)`` disc centres (``body_offset`` behind the front point)."""
        return point_behind_pose(self.q, self.body_offset)
