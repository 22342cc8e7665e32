"""Residual policies: a reference law's command plus a bounded learned correction.

=====================  ===============================================================
action                 ``u = clip(u_ref(o) + b ⊙ clip(c(x), -1, 1), -u_max, u_max)``
``u_ref``              a reference policy of :func:`rise_formation_env.controllers.make`
                       acting on the same observations (stateful; reset with the episode)
``c``                  the learned correction, ``(B, F') -> (B, 2)`` in ``[-1, 1]``
``b``                  the bound in the action mode's units, :attr:`ResidualPolicy.bound`:
                       ``(Δv, Δω)`` (m/s, rad/s) in velocity mode, ``(Δτ_R, Δτ_L)`` (N m)
                       in torque mode; at most the action bound ``u_max``
``x``                  :func:`correction_input`: the network's observation ``(B, F)``
                       followed by the reference command scaled by ``u_max`` ``(B, 2)``
=====================  ===============================================================

With ``c ≡ 0`` the policy is the reference policy bit for bit (``u_ref`` is
already clipped to the action space, and ``u_ref + 0`` is exact in float32).

The composition is the same in both action modes; only the units differ. In velocity
mode ``u`` is the command ``(v_c, ω_c)`` tracked by the env's inner loop; in torque mode
(the ``rl_torque`` track) ``u`` is the wheel torques ``τ = (τ_R, τ_L)`` of the reference's
torque law (NN/RISE (19)–(21), NN, computed torque) computed every control sample and held
over it, ``u_max = (τ_max, τ_max)``, and the correction adds at most ``b`` N m per wheel. The
reference keeps its own state (the RISE integral of (21), the NN weights of (31)), updated
from the observations exactly as when it runs alone; the correction changes only the torques
applied to the plant (which the reference then sees through the measured velocities).

The same composition serves training and evaluation:

* :class:`ResidualPolicy` is a benchmark policy (``reset``/``act`` and the batched
  ``reset_batch``/``act_batch``) for :func:`rise_formation_env.evaluate`;
* :func:`learner_vec_env` wraps the SB3 ``VecEnv`` of
  :func:`rise_formation_env.envs.vector.make_sb3_vec_env` so that the learner sees
  ``x`` and commands ``c`` in ``[-1, 1]`` (the reference runs inside the env step,
  reset with each auto-reset), i.e. SB3 learns only the correction. Without a
  residual it only applies the observation transform: the learner acts in the
  env's own action space (``[-1, 1]`` on the learning scenarios, whose
  ``action.normalize`` is true; nothing is rescaled here).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..sim import action_map as _action_map

__all__ = ["ResidualPolicy", "ResidualSpec", "HoldLeaderPolicy", "check_bound", "correction_input", "learner_vec_env",
           "zero_correction"]


def correction_input(x: np.ndarray, u_ref: np.ndarray, action_high: np.ndarray) -> np.ndarray:
    """The correction network's input: ``[x, u_ref / u_max]``.

    Args:
        x: ``(..., F)`` network observation (transformed raw observation).
        u_ref: ``(..., 2)`` reference command.
        action_high: ``(2,)`` action bound ``u_max``.

    Returns:
        ``(..., F + 2)`` float64.
    """
    return np.concatenate([np.asarray(x, np.float64), np.asarray(u_ref, np.float64) / action_high], axis=-1)


class ResidualSpec:
    """Which reference law a residual wraps and how far the correction may move it.

    Args:
        controller: reference controller name (``controllers.available()``).
        variant: its variant.
        bound: ``(2,)`` > 0, the largest correction in the action mode's units:
            ``(Δv, Δω)`` m/s, rad/s in velocity mode, ``(Δτ_R, Δτ_L)`` N m in torque mode.
        params: gain/switch overrides of the reference (``controllers.make(..., **params)``,
            e.g. tuned gains), checked by ``controllers.validate_controller``; ``None``: the
            variant's own. Written to ``meta.json`` only when given.
    """

    def __init__(self, controller: str, variant: str, bound: Sequence[float],
                 params: Mapping[str, Any] | None = None):
        from .. import controllers

        avail = controllers.available()
        if controller not in avail:
            raise ValueError(f"residual.controller: one of {sorted(avail)}, got {controller!r}")
        if variant not in avail[controller]:
            raise ValueError(f"residual.variant: one of {avail[controller]} for {controller}, got {variant!r}")
        b = np.asarray(bound, dtype=np.float64)
        if b.shape != (2,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
            raise ValueError(f"residual.bound: two finite numbers > 0 (action units: m/s, rad/s or N m), "
                             f"got {bound!r}")
        if params is not None and not isinstance(params, Mapping):
            raise ValueError(f"residual.params: a mapping of parameter overrides, got {params!r}")
        params = dict(params or {})
        if params:
            controllers.validate_controller(controller, variant, params, field="residual.params")
        self.controller, self.variant, self.bound, self.params = controller, variant, b, params

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ResidualSpec":
        required = {"controller", "variant", "bound"}
        allowed = required | {"params"}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise ValueError(f"residual: unknown keys {unknown}; allowed: {sorted(allowed)}")
        missing = sorted(required - set(d))
        if missing:
            raise ValueError(f"residual: missing keys {missing}")
        return cls(d["controller"], d["variant"], d["bound"], d.get("params"))

    def to_dict(self) -> dict:
        d = {"controller": self.controller, "variant": self.variant, "bound": [float(x) for x in self.bound]}
        if self.params:
            d["params"] = dict(self.params)
        return d

    def make_reference(self, env: Any) -> Any:
        """The reference policy for ``env`` (its agents), built by ``controllers.make``."""
        from .. import controllers

        return controllers.make(self.controller, env, variant=self.variant, physical_actions=True, **self.params)


class ResidualPolicy:
    """``u = clip(u_ref + bound ⊙ clip(correction(x), -1, 1))`` as a benchmark policy.

    Args:
        reference: the reference policy (``reset``/``act``/``reset_batch``/``act_batch``),
            e.g. ``controllers.make("nn_rise", env, variant="stabilised_high_gain")``.
        correction: ``(raw obs (B, D), u_ref (B, 2)) -> (B, 2)`` in ``[-1, 1]`` (values
            outside are clipped).
        bound: ``(2,)`` largest correction per action channel (physical units of the action
            mode, at most ``action_high``).
        action_high: ``(2,)`` physical action bound (the result is clipped to it).
        action_map: the env's :class:`~rise_formation_env.sim.action_map.ActionMap`
            (``None``: physical actions); on a normalised env the composed physical
            command is handed out as ``u / action_high``. ``reference`` must hand out
            physical commands (``controllers.make(..., physical_actions=True)``).

    The reference sees exactly the observations handed to the policy; resets are
    forwarded to it, so its episode state (``θ_jr``, ...) is the one it would have alone.
    """

    name = "residual"

    def __init__(self, reference: Any, correction: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 bound: Sequence[float], action_high: Sequence[float], action_map: Any = None):
        self.reference = reference
        self.action_map = action_map
        self.correction = correction
        self.bound = np.asarray(bound, dtype=np.float64)
        self.action_high = np.asarray(action_high, dtype=np.float64)
        check_bound(self.bound, self.action_high)
        self.agents = list(reference.agents)
        self.variant = f"{getattr(reference, 'name', 'reference')}/{getattr(reference, 'variant', '')}"

    def reset(self, seed: int | None = None) -> None:
        self.reference.reset(seed=seed)

    def reset_batch(self, mask: np.ndarray | None = None, seeds: Any = None, num_envs: int | None = None) -> None:
        self.reference.reset_batch(mask, seeds, num_envs=num_envs)

    def compose(self, u_ref: np.ndarray, c: np.ndarray) -> np.ndarray:
        """``(..., 2)`` reference command and raw correction -> the action (float32)."""
        corr = self.bound * np.clip(np.asarray(c, np.float64), -1.0, 1.0)
        u = np.asarray(u_ref, np.float64) + corr
        u = np.clip(u, -self.action_high, self.action_high).astype(np.float32)
        am = self.action_map
        return am.from_physical(u) if am is not None and am.normalized else u

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """``(E, K, D)`` -> ``(E, K, 2)``."""
        u_ref = self.reference.act_batch(obs)
        E, K, D = obs.shape
        c = self.correction(np.asarray(obs, np.float64).reshape(E * K, D), u_ref.reshape(E * K, -1))
        return self.compose(u_ref, np.asarray(c).reshape(E, K, -1))

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        u_ref = self.reference.act(observations)
        names = [a for a in self.agents if a in u_ref]
        raw = np.stack([np.asarray(observations[a], np.float64) for a in names])
        ref = np.stack([u_ref[a] for a in names])
        out = self.compose(ref, self.correction(raw, ref))
        return {a: out[k] for k, a in enumerate(names)}


def check_bound(bound: np.ndarray, action_high: np.ndarray) -> None:
    """Refuse a residual bound outside ``(0, u_max]`` per channel (a wider correction could only
    ever be clipped by the action bound), naming both."""
    b, h = np.asarray(bound, np.float64), np.asarray(action_high, np.float64)
    if b.shape != h.shape or np.any(b <= 0) or np.any(b > h):
        raise ValueError(f"residual.bound: each in (0, action bound {h.tolist()}], got {b.tolist()}")


def zero_correction(raw: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
    """The correction ``c ≡ 0`` (``(B, D), (B, 2) -> (B, 2)``): the hold-the-reference baseline."""
    return np.zeros((raw.shape[0], 2))


def learner_vec_env(venv: Any, transform: Callable[[np.ndarray], np.ndarray],
                    residual: ResidualSpec | None = None) -> Any:
    """Wrap a :func:`~rise_formation_env.envs.vector.make_sb3_vec_env` ``VecEnv`` for learning.

    The learner's observation is ``transform(raw)`` ``(F,)`` (followed, with a
    residual, by the reference command ``/ u_max``, :func:`correction_input`);
    without a residual its action goes to the env unchanged (the env's action
    space; ``[-1, 1]`` under ``action.normalize``), with one its action ``a`` in
    ``[-1, 1]^2`` becomes the physical ``clip(u_ref + bound ⊙ a)``, handed to the
    env in its action space (``/ u_max`` under ``action.normalize``). The reference policy is built on the batched env
    (every agent of every environment), acts on the raw observations inside
    ``step_async`` and is reset for each environment that auto-resets. Both action
    modes: the bound is in the mode's physical units (N m per wheel in torque mode).

    ``infos[i]["terminal_observation"]`` is transformed too; with a residual its
    reference part is the last command (the reference's state cannot be advanced
    for a terminal observation without corrupting it; the value is only used for
    bootstrapping on truncation).

    Args:
        venv: the SB3 ``VecEnv`` (its ``venv`` attribute is the batched
            :class:`~rise_formation_env.envs.vector.FormationVectorEnv`).
        transform: raw ``(..., D)`` -> ``(..., F)``.
        residual: the reference and bound, or ``None`` (learn the whole action).
    """
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class LearnerVecEnv(VecEnvWrapper):
        def __init__(self):
            inner = venv.venv
            self.batched = inner
            self.E, self.K = inner.num_envs, inner.n_agents
            self.action_map = inner.action_map
            self.action_high = inner.action_map.high  # physical bound
            self.residual = residual
            if residual is not None:
                check_bound(residual.bound, self.action_high)
            self.reference = residual.make_reference(inner) if residual is not None else None
            probe = transform(np.zeros((1, inner.single_observation_space.shape[0])))
            F = probe.shape[-1] + (2 if residual is not None else 0)
            obs_space = spaces.Box(-np.inf, np.inf, (F,), np.float64)
            act_space = spaces.Box(-1.0, 1.0, (2,), np.float32) if residual is not None else inner.single_action_space
            super().__init__(venv, observation_space=obs_space, action_space=act_space)
            self._raw: np.ndarray | None = None
            self._u_ref: np.ndarray | None = None

        def _ref(self, raw: np.ndarray) -> np.ndarray:
            return self.reference.act_batch(raw.reshape(self.E, self.K, -1)).reshape(self.E * self.K, -1)

        def _obs(self, raw: np.ndarray, u_ref: np.ndarray | None) -> np.ndarray:
            x = transform(raw)
            return x if u_ref is None else correction_input(x, u_ref, self.action_high)

        def reset(self) -> np.ndarray:
            raw = self.venv.reset()
            self._raw = raw
            if self.reference is not None:
                self.reference.reset_batch(np.ones(self.E, dtype=bool), None, num_envs=self.E)
                self._u_ref = self._ref(raw)
            return self._obs(raw, self._u_ref)

        def step_async(self, actions: np.ndarray) -> None:
            if self.reference is None:  # the env's own action space: nothing to map
                self.venv.step_async(actions)
                return
            a = np.clip(np.asarray(actions, np.float64).reshape(self.E * self.K, 2), -1.0, 1.0)
            u = np.clip(self._u_ref + self.residual.bound * a, -self.action_high,
                        self.action_high).astype(np.float32)
            self.venv.step_async(self.action_map.from_physical(u))

        def step_wait(self):
            raw, rew, dones, infos = self.venv.step_wait()
            last_ref = self._u_ref
            if self.reference is not None:
                done_env = dones.reshape(self.E, self.K).any(axis=1)
                if done_env.any():
                    self.reference.reset_batch(done_env, [None] * int(done_env.sum()))
                self._u_ref = self._ref(raw)
            for i in np.flatnonzero(dones):
                term = infos[i].get("terminal_observation")
                if term is not None:
                    infos[i]["terminal_observation"] = self._obs(
                        term[None], None if last_ref is None else last_ref[i:i + 1])[0]
            self._raw = raw
            return self._obs(raw, self._u_ref), rew, dones, infos

    return LearnerVecEnv()


class HoldLeaderPolicy:
    """The no-feedback baseline of velocity mode: every follower commands its leader's broadcast
    ``(v_i, ω_i)`` (observation fields ``leader_v``, ``leader_omega``), i.e. holds the leader's motion
    without correcting any formation error. Shapes as :class:`ResidualPolicy`."""

    name = "hold_leader"
    variant = "leader_velocity"

    def __init__(self, env: Any):
        if str(env.config.action.mode) != "velocity":
            raise ValueError(f"HoldLeaderPolicy: action.mode 'velocity' needed, got {env.config.action.mode!r}")
        lay = env.observation_layout
        self._v, self._w = lay["leader_v"].start, lay["leader_omega"].start
        self.agents = list(env.possible_agents)
        self.action_map = _action_map.for_env(env)

    def reset(self, seed: int | None = None) -> None:
        """Stateless."""

    def reset_batch(self, mask: np.ndarray | None = None, seeds: Any = None, num_envs: int | None = None) -> None:
        """Stateless."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        u = np.stack([obs[..., self._v], obs[..., self._w]], axis=-1).astype(np.float32)
        return self.action_map.from_physical(u) if self.action_map.normalized else u

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {a: self.act_batch(np.asarray(o)[None])[0] for a, o in observations.items()}
