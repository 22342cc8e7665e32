"""Observations for learning: rotation-invariant features of a follower, from its raw observation.

:func:`formation_features` maps one agent's raw observation vector
(:data:`rise_formation_env.sim.core.OBSERVATION_FIELDS`) to features expressed in
the agent's own frame, each divided by the documented scale of
:data:`FEATURE_FIELDS` so that it is O(1) in the paper's scenarios. Nothing
but the raw observation goes in (plus the robots' front distance ``d``, a
constant of the plant): a learned policy that consumes these features sees
exactly what an analytic controller sees. The geometry is the package's:
the formation error is eq. (7) (:func:`~rise_formation_env.sim.formation.kinematic_error`),
the leader's feed-forward is eq. (10) with zero gains
(:func:`~rise_formation_env.controllers.laws.follower_control_velocity`).

The raw observation stays the environments' default; the wrappers below put
the same function on every face:

=========================================  ==========================================================
face                                       wrapper
=========================================  ==========================================================
``parallel_env`` (PettingZoo)              :class:`FeatureParallelEnv` (a ``BaseParallelWrapper``)
``vector.make`` (batched)                  :class:`FeatureVectorEnv`
``vector.make_sb3_vec_env`` (SB3)          :func:`feature_sb3_vec_env` (an SB3 ``VecEnvWrapper``;
                                           SB3 is imported only when it is called)
``make_single_agent_env`` (Gymnasium)      :class:`FeatureObservation` (a ``gymnasium.ObservationWrapper``)
=========================================  ==========================================================

A model folder whose ``meta.json`` says ``"observation": "features"`` is loaded
with this transform (:data:`rise_formation_env.learning.model_folders.OBSERVATION_TRANSFORMS`).

Feature fields (``name, size, unit, scale, description``; the value stored is
``quantity / scale``; the frame is the agent's own, angles counter-clockwise):

{feature_table}

For the formation root (``is_root = 1``) the leader-relative terms (formation,
separation and bearing errors, feed-forward, leader velocity and torques) are
zero; its own task (eq. 32) is ``ref_error``, already in its frame.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..controllers.laws import follower_control_velocity
from ..sim.core import OBS_DIM, observation_layout
from ..sim.formation import kinematic_error, wrap_angle

__all__ = [
    "FEATURE_FIELDS",
    "FEATURE_DIM",
    "feature_layout",
    "feature_table",
    "formation_features",
    "FeatureTransform",
    "FeatureParallelEnv",
    "FeatureVectorEnv",
    "FeatureObservation",
    "feature_sb3_vec_env",
    "features_parallel_env",
    "features_vector_env",
    "make_features_sb3_vec_env",
    "make_features_single_agent_env",
]

#: ``(name, size, unit, scale, description)`` of every feature, in order.
FEATURE_FIELDS: tuple[tuple[str, int, str, float, str], ...] = (
    ("formation_error", 2, "m", 1.0,
     "(e1, e2) of eq. (7) in the follower's frame: desired minus actual position of its front point"),
    ("separation_error", 1, "m", 1.0, "L_d - L (the reward's separation term)"),
    ("bearing_error", 1, "rad", 1.0, "wrap(Psi_d - Psi) (the reward's bearing term)"),
    ("heading_difference", 2, "", 1.0, "(sin, cos) of theta_ij = wrap(theta_leader - theta)"),
    ("velocity", 2, "m/s, rad/s", (5.0, 1.0), "own (v, omega), measured"),
    ("leader_velocity", 2, "m/s, rad/s", (5.0, 1.0), "leader's broadcast (v_i, omega_i)"),
    ("feed_forward", 2, "m/s, rad/s", (5.0, 1.0),
     "eq. (10) with zero gains and theta_jr = theta_j: the (v_c, omega_c) that moves the front point "
     "with its slot (de1/dt = de2/dt = 0 of eq. 9)"),
    ("leader_torque", 2, "N m", 20.0, "leader's last wheel torques (tau_R + tau_L, tau_R - tau_L) / 2"),
    ("desired", 3, "m, -, -", (2.0, 1.0, 1.0), "L_d, sin Psi_d, cos Psi_d"),
    ("reference_rate", 3, "m/s, rad/s, rad/s^2", (5.0, 1.0, 1.0),
     "virtual reference (v_r, omega_r, domega_r/dt): the formation's planned motion"),
    ("obstacle", 3, "m, -, -", (5.0, 1.0, 1.0),
     "nearest obstacle edge: distance s_j, sin and cos of its bearing theta_js"),
    ("ref_error", 3, "m, m, rad", 1.0, "root only (eq. 32): e_i w.r.t. the virtual reference; 0 for followers"),
    ("is_root", 1, "", 1.0, "1 for the formation leader, else 0"),
)


def feature_layout() -> dict[str, slice]:
    """Name -> slice into the feature vector."""
    out, k = {}, 0
    for name, size, _, _, _ in FEATURE_FIELDS:
        out[name] = slice(k, k + size)
        k += size
    return out


FEATURE_DIM = sum(f[1] for f in FEATURE_FIELDS)
_FLAY = feature_layout()
_RLAY = observation_layout()


def _scales() -> np.ndarray:
    s = np.empty(FEATURE_DIM)
    for name, size, _, scale, _ in FEATURE_FIELDS:
        s[_FLAY[name]] = np.broadcast_to(np.asarray(scale, dtype=float), (size,))
    return s


#: ``(FEATURE_DIM,)`` the scale each feature is divided by.
FEATURE_SCALES = _scales()


def feature_table() -> str:
    """The fields of :data:`FEATURE_FIELDS` as a Markdown table (for the README)."""
    rows = ["| feature | size | unit | scale | description |", "|---|---|---|---|---|"]
    for name, size, unit, scale, doc in FEATURE_FIELDS:
        sc = ", ".join(f"{x:g}" for x in np.atleast_1d(scale))
        rows.append(f"| `{name}` | {size} | {unit} | {sc} | {doc} |")
    return "\n".join(rows)


if __doc__:  # the field table, generated from FEATURE_FIELDS
    __doc__ = __doc__.replace("{feature_table}", feature_table())


def formation_features(obs: np.ndarray, front_distance: float = 0.4) -> np.ndarray:
    """Rotation-invariant features of each agent from its raw observation.

    Args:
        obs: ``(..., D)`` raw observations (layout :func:`rise_formation_env.sim.core.observation_layout`,
            ``D = 24``), any leading shape (agents, environments, time ...).
        front_distance: the robots' ``d`` (m), for the feed-forward of eq. (10).

    Returns:
        ``(..., F)`` float64 features, layout :func:`feature_layout` (``F = FEATURE_DIM``),
        each quantity divided by its scale in :data:`FEATURE_FIELDS`.
    """
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape[-1] != OBS_DIM:
        raise ValueError(f"obs: last axis must be the raw observation ({OBS_DIM} values), got shape {obs.shape}")
    r = _RLAY

    def f(name: str) -> np.ndarray:
        sl = r[name]
        return obs[..., sl] if sl.stop - sl.start > 1 else obs[..., sl.start]

    L, psi, L_d, psi_d = f("separation"), f("bearing"), f("separation_d"), f("bearing_d")
    v, w, th = f("v"), f("omega"), f("theta")
    v_i, w_i, th_i = f("leader_v"), f("leader_omega"), f("leader_theta")
    root = f("is_root") > 0.5
    follower = ~root
    th_ij = wrap_angle(th_i - th)
    e = kinematic_error(L_d, psi_d, L, psi, th_ij, np.zeros_like(th_ij))
    ff = follower_control_velocity(v_i, w_i, L_d, psi_d, th_ij, th_ij, np.zeros_like(e), front_distance,
                                   0.0, 0.0, 0.0)
    tau = f("leader_tau")
    refv, refa = f("ref_velocity"), f("ref_acceleration")
    out = np.empty(obs.shape[:-1] + (FEATURE_DIM,))
    fl = _FLAY
    zero = 0.0
    out[..., fl["formation_error"]] = np.where(follower[..., None], e[..., :2], zero)
    out[..., fl["separation_error"]] = np.where(follower, L_d - L, zero)[..., None]
    out[..., fl["bearing_error"]] = np.where(follower, wrap_angle(psi_d - psi), zero)[..., None]
    out[..., fl["heading_difference"]] = np.stack((np.sin(th_ij), np.cos(th_ij)), axis=-1)
    out[..., fl["velocity"]] = np.stack((v, w), axis=-1)
    out[..., fl["leader_velocity"]] = np.stack((v_i, w_i), axis=-1)
    out[..., fl["feed_forward"]] = np.where(follower[..., None], ff, zero)
    out[..., fl["leader_torque"]] = np.stack((0.5 * (tau[..., 0] + tau[..., 1]), 0.5 * (tau[..., 0] - tau[..., 1])), -1)
    out[..., fl["desired"]] = np.stack((L_d, np.sin(psi_d), np.cos(psi_d)), axis=-1)
    out[..., fl["reference_rate"]] = np.stack((refv[..., 0], refv[..., 1], refa[..., 1]), axis=-1)
    ang = f("obstacle_angle")
    out[..., fl["obstacle"]] = np.stack((f("obstacle_distance"), np.sin(ang), np.cos(ang)), axis=-1)
    out[..., fl["ref_error"]] = f("ref_error")
    out[..., fl["is_root"]] = root[..., None]
    return out / FEATURE_SCALES


class FeatureTransform:
    """:func:`formation_features` bound to a front distance: ``(..., D) -> (..., F)`` (picklable).

    ``FeatureTransform.for_env(env)`` reads ``d`` off any face's ``config``.
    """

    dim = FEATURE_DIM

    def __init__(self, front_distance: float = 0.4):
        self.front_distance = float(front_distance)

    @classmethod
    def for_env(cls, env: Any) -> "FeatureTransform":
        cfg = getattr(env, "config", None)
        if cfg is None:
            cfg = getattr(getattr(env, "unwrapped", None), "config", None)
        return cls(cfg.robot.front_distance if cfg is not None else 0.4)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return formation_features(obs, self.front_distance)

    def __repr__(self) -> str:
        return f"FeatureTransform(front_distance={self.front_distance})"


def _feature_box():
    from gymnasium import spaces

    return spaces.Box(-np.inf, np.inf, (FEATURE_DIM,), np.float64)


# ---------------------------------------------------------------------------
# PettingZoo ParallelEnv
# ---------------------------------------------------------------------------

def _parallel_base():
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    return BaseParallelWrapper


class FeatureParallelEnv(_parallel_base()):
    """A PettingZoo ``ParallelEnv`` whose observations are :func:`formation_features` of the raw ones.

    Everything else (actions, rewards, infos, state, render) is the wrapped env's.
    ``env.transform`` is the :class:`FeatureTransform` applied.
    """

    def __init__(self, env: Any, transform: FeatureTransform | None = None):
        super().__init__(env)
        self.transform = transform if transform is not None else FeatureTransform.for_env(env)
        self._space = _feature_box()
        self.observation_spaces = {a: self._space for a in env.possible_agents}
        self.feature_layout = feature_layout()

    def observation_space(self, agent: str):
        self.env.observation_space(agent)  # KeyError naming an unknown agent
        return self._space

    def _map(self, obs: dict) -> dict:
        if not obs:
            return {}
        names = list(obs)
        x = self.transform(np.stack([obs[a] for a in names]))
        return {a: x[k] for k, a in enumerate(names)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._map(obs), infos

    def step(self, actions: dict):
        obs, rew, term, trunc, infos = self.env.step(actions)
        return self._map(obs), rew, term, trunc, infos


def features_parallel_env(scenario: Any = "paper_scenario1", render_mode: str | None = None,
                          **overrides: Any) -> FeatureParallelEnv:
    """``parallel_env(...)`` with feature observations."""
    from ..envs.parallel_env import parallel_env

    return FeatureParallelEnv(parallel_env(scenario, render_mode=render_mode, **overrides))


# ---------------------------------------------------------------------------
# Batched env (vector.make)
# ---------------------------------------------------------------------------

class FeatureVectorEnv:
    """A :class:`~rise_formation_env.envs.vector.FormationVectorEnv` with feature observations.

    ``reset``/``step`` return ``(E, n_agents, F)``; ``infos["final_obs"]`` (the
    last observation of an auto-reset episode) is transformed too. Every other
    attribute is the wrapped env's.
    """

    def __init__(self, venv: Any, transform: FeatureTransform | None = None):
        self.venv = venv
        self.transform = transform if transform is not None else FeatureTransform.for_env(venv)
        self.single_observation_space = _feature_box()
        self.observation_spaces = {a: self.single_observation_space for a in venv.possible_agents}
        self.feature_layout = feature_layout()

    def __getattr__(self, name: str) -> Any:
        if name == "venv":
            raise AttributeError(name)
        return getattr(self.venv, name)

    def observation_space(self, agent: str):
        self.venv.observation_space(agent)
        return self.single_observation_space

    def _infos(self, infos: dict) -> dict:
        if "final_obs" in infos:
            infos = dict(infos)
            infos["final_obs"] = self.transform(infos["final_obs"])
        return infos

    def reset(self, seed: Any = None, options: dict | None = None):
        obs, infos = self.venv.reset(seed=seed, options=options)
        return self.transform(obs), self._infos(infos)

    def step(self, actions: np.ndarray):
        obs, rew, term, trunc, infos = self.venv.step(actions)
        return self.transform(obs), rew, term, trunc, self._infos(infos)

    def close(self) -> None:
        self.venv.close()

    def __repr__(self) -> str:
        return f"FeatureVectorEnv({self.venv!r})"


def features_vector_env(scenario: Any = "paper_scenario1", num_envs: int = 1, **overrides: Any
                        ) -> FeatureVectorEnv:
    """``vector.make(...)`` with feature observations."""
    from ..envs.vector import make

    return FeatureVectorEnv(make(scenario, num_envs, **overrides))


# ---------------------------------------------------------------------------
# Stable-Baselines3 VecEnv
# ---------------------------------------------------------------------------

_SB3_WRAPPER = None


def _sb3_wrapper_class():
    global _SB3_WRAPPER
    if _SB3_WRAPPER is not None:
        return _SB3_WRAPPER
    try:
        from stable_baselines3.common.vec_env import VecEnvWrapper
    except ImportError:
        raise ImportError("the SB3 feature wrapper needs the 'rl' extra: pip install \"rise-formation-env[rl]\"") \
            from None

    class FeatureSB3VecEnv(VecEnvWrapper):
        """SB3 ``VecEnvWrapper``: observations ``(num_envs, D) -> (num_envs, F)``, also
        ``infos[i]["terminal_observation"]``."""

        def __init__(self, venv: Any, transform: Callable[[np.ndarray], np.ndarray]):
            super().__init__(venv, observation_space=_feature_box())
            self.transform = transform

        def reset(self) -> np.ndarray:
            return self.transform(self.venv.reset())

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            for info in infos:
                if "terminal_observation" in info:
                    info["terminal_observation"] = self.transform(info["terminal_observation"])
            return self.transform(obs), rew, done, infos

    _SB3_WRAPPER = FeatureSB3VecEnv
    return FeatureSB3VecEnv


def feature_sb3_vec_env(venv: Any, transform: FeatureTransform | None = None) -> Any:
    """Wrap an SB3 ``VecEnv`` of raw observations (e.g. :func:`~rise_formation_env.envs.vector.make_sb3_vec_env`)."""
    if transform is None:
        base = getattr(venv, "venv", None)
        transform = FeatureTransform.for_env(base) if base is not None else FeatureTransform()
    return _sb3_wrapper_class()(venv, transform)


def make_features_sb3_vec_env(scenario: Any = "paper_scenario1", num_envs: int = 1, **overrides: Any) -> Any:
    """``make_sb3_vec_env(...)`` with feature observations."""
    from ..envs.vector import make_sb3_vec_env

    return feature_sb3_vec_env(make_sb3_vec_env(scenario, num_envs, **overrides))


# ---------------------------------------------------------------------------
# Single-agent Gymnasium env
# ---------------------------------------------------------------------------

def _observation_wrapper_base():
    import gymnasium

    return gymnasium.ObservationWrapper


class FeatureObservation(_observation_wrapper_base()):
    """``gymnasium.ObservationWrapper`` putting :func:`formation_features` on a single-agent env."""

    def __init__(self, env: Any, transform: FeatureTransform | None = None):
        super().__init__(env)
        self.transform = transform if transform is not None else FeatureTransform.for_env(env)
        self.observation_space = _feature_box()

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.transform(observation)


def make_features_single_agent_env(scenario: Any = "paper_scenario1", agent: str = "F1",
                                   **overrides: Any) -> FeatureObservation:
    """``make_single_agent_env(...)`` with feature observations."""
    from ..envs.vector import make_single_agent_env

    return FeatureObservation(make_single_agent_env(scenario, agent=agent, **overrides))
