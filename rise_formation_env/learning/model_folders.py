"""Learned policies as benchmark entries: the model folder, its ``meta.json``, and loading.

A trained policy is shipped (``baselines/models/<name>/``) or written by a
training run as one folder:

=====================  ============================================================
file                   content
=====================  ============================================================
``meta.json``          :class:`ModelMeta`: what the model is, what it was trained on
                       (scenario, observation and action interface, agents), budget
                       (agent-steps, wall time), provenance (version, commit, command)
``model.zip``          the network, in the format of ``meta.kind`` (an SB3 model for
                       ``sb3`` and ``residual``; see :data:`POLICY_BUILDERS`; ``rllib``:
                       an RLlib checkpoint folder instead, at ``meta.extra["module"]``)
``model.pt``           instead, for kind ``bc``: the behaviour-cloning MLP
                       (:mod:`rise_formation_env.imitation`)
``normalizer.npz``     optional observation normaliser (``mean``, ``var``, ``clip``,
                       ``epsilon``; SB3 ``VecNormalize`` statistics without the pickle)
=====================  ============================================================

:func:`load_policy` reads a folder and returns a factory ``env -> policy`` that
:func:`rise_formation_env.evaluate` accepts, after :func:`check_compatible` has
compared the model's interface with the env's (observation layout, action mode,
agent set). A mismatch raises :class:`ModelMismatchError` naming what differs;
a missing or unreadable file raises :class:`ModelFileError` naming the file.

The policy interface is the reference controllers': ``reset(seed)``,
``act(obs_dict) -> action_dict`` and the batched ``reset_batch(...)``,
``act_batch(obs (E, K, D)) -> (E, K, A)``. One network serves every agent
(parameter sharing).

Extension points (small registries, so that each kind of model is defined once):

* :data:`OBSERVATION_TRANSFORMS`: ``name -> builder(env, meta) -> f(obs (..., D)) -> (..., F)``,
  the observation the network consumes, computed from the agent's raw observation
  only (``"raw"``: identity; ``"features"``: :func:`rise_formation_env.features.formation_features`).
* :data:`POLICY_BUILDERS`: ``kind -> builder(folder, meta, env) -> policy``: ``"sb3"``
  (an SB3 model on the whole action), ``"residual"`` (a reference law plus an SB3
  correction, :mod:`rise_formation_env.residual`), ``"bc"`` (a behaviour-cloned MLP,
  :mod:`rise_formation_env.imitation`).

Actions. When ``meta.extra["action_scale"]`` is given (``(A,)``, the action
bound), the network acts in ``[-1, 1]`` and the action is ``scale * clip(a, -1, 1)``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

__all__ = [
    "MODEL_FORMAT",
    "ModelMeta",
    "ModelFileError",
    "ModelMismatchError",
    "ObservationNormalizer",
    "LearnedPolicy",
    "SB3Policy",
    "OBSERVATION_TRANSFORMS",
    "POLICY_BUILDERS",
    "KIND_EXTRAS",
    "missing_extra",
    "write_meta",
    "read_meta",
    "check_compatible",
    "load_policy",
    "meta_for",
    "source_commit",
]

#: value of ``meta.json``'s ``format`` key; bumped when the folder layout changes.
MODEL_FORMAT = "rise-formation-model/1"


class ModelFileError(FileNotFoundError):
    """A model folder lacks a file, or a file in it cannot be read."""


class ModelMismatchError(ValueError):
    """A model is evaluated on an env whose interface differs from the one it was trained on."""


@dataclass(frozen=True)
class ModelMeta:
    """Contents of ``meta.json``.

    Attributes:
        name: model name (the folder name of a shipped model).
        kind: how ``model.zip`` is loaded: a key of :data:`POLICY_BUILDERS`
            (``"sb3"``; the residual and imitation baselines add theirs).
        algorithm: training algorithm (``"ppo"``, ``"sac"``, ``"bc"``, ...).
        scenario: scenario trained on (name or path).
        observation: observation transform, a key of :data:`OBSERVATION_TRANSFORMS`.
        observation_dim: size of the vector the network consumes.
        raw_layout: ``((field, size), ...)`` of the env's raw observation the model
            was trained with (:data:`rise_formation_env.core.OBSERVATION_FIELDS`).
        action_mode: the env's ``action.mode`` (``"torque"`` or ``"velocity"``).
        action_dim: size of one agent's action.
        agents: the agents the model drives, in order.
        agent_steps: training budget in agent-steps (one agent, one control sample).
        train_wall_time_s: wall-clock training time, s.
        train_seeds: description of the seeds training used (evaluation must avoid them).
        command: the exact command that trained the model.
        version: package version at training time.
        commit: source commit at training time (``"unknown"`` outside a checkout).
        extra: algorithm-specific settings (hyper-parameters, residual bound, ...).
    """

    name: str
    kind: str
    algorithm: str
    scenario: str
    observation: str
    observation_dim: int
    raw_layout: tuple[tuple[str, int], ...]
    action_mode: str
    action_dim: int
    agents: tuple[str, ...]
    agent_steps: int
    train_wall_time_s: float
    train_seeds: str = ""
    command: str = ""
    version: str = ""
    commit: str = "unknown"
    extra: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("name", "kind", "algorithm", "scenario", "observation", "action_mode"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"meta.json: {name}: a non-empty string, got {getattr(self, name)!r}")
        for name in ("observation_dim", "action_dim", "agent_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"meta.json: {name}: an integer >= 0, got {v!r}")
        object.__setattr__(self, "raw_layout", tuple((str(n), int(s)) for n, s in self.raw_layout))
        object.__setattr__(self, "agents", tuple(str(a) for a in self.agents))
        object.__setattr__(self, "train_wall_time_s", float(self.train_wall_time_s))
        object.__setattr__(self, "extra", dict(self.extra))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["raw_layout"] = [list(x) for x in self.raw_layout]
        d["agents"] = list(self.agents)
        return {"format": MODEL_FORMAT, **d}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ModelMeta":
        d = dict(d)
        fmt = d.pop("format", None)
        if fmt != MODEL_FORMAT:
            raise ValueError(f"meta.json: format: {MODEL_FORMAT!r}, got {fmt!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"meta.json: unknown keys {unknown}; allowed: {sorted(names)}")
        missing = sorted(f.name for f in dataclasses.fields(cls)
                         if f.name not in d and f.default is dataclasses.MISSING
                         and f.default_factory is dataclasses.MISSING)
        if missing:
            raise ValueError(f"meta.json: missing keys {missing}")
        return cls(**d)


def source_commit(path: str | os.PathLike | None = None) -> str:
    """The git commit of the source tree at ``path`` (default: this package), or ``"unknown"``."""
    where = os.fspath(path) if path is not None else os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True,
                             timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() if out.returncode == 0 and out.stdout.strip() else "unknown"


def write_meta(folder: str | os.PathLike, meta: ModelMeta) -> str:
    """Write ``folder/meta.json`` (creating the folder); returns its path."""
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, "meta.json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(meta.to_dict(), fh, indent=2, sort_keys=False)
        fh.write("\n")
    return path


def read_meta(folder: str | os.PathLike) -> ModelMeta:
    """Read and validate ``folder/meta.json``.

    Raises:
        ModelFileError: the folder or its ``meta.json`` is missing, or not valid JSON/schema.
    """
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise ModelFileError(f"model folder {folder!r} does not exist")
    path = os.path.join(folder, "meta.json")
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: missing (a model folder holds meta.json, model.zip and "
                             "optionally normalizer.npz)")
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
        if not isinstance(data, dict):
            raise ValueError("meta.json: a JSON object expected")
        return ModelMeta.from_dict(data)
    except (ValueError, TypeError) as exc:
        raise ModelFileError(f"{path}: corrupt or invalid: {exc}") from None


def _env_action_mode(env: Any) -> str:
    return str(env.config.action.mode)


def _env_raw_layout(env: Any) -> tuple[tuple[str, int], ...]:
    lay = env.observation_layout
    return tuple((name, sl.stop - sl.start) for name, sl in lay.items())


def check_compatible(meta: ModelMeta, env: Any) -> None:
    """Raise :class:`ModelMismatchError` unless ``env`` offers the interface ``meta`` was trained on.

    Compared: the raw observation layout (field names and sizes, in order), the
    action mode, and the agent set (the env's agents must be the model's).
    """
    problems = []
    layout = _env_raw_layout(env)
    if layout != meta.raw_layout:
        env_f, model_f = dict(layout), dict(meta.raw_layout)
        diff = sorted(set(env_f.items()) ^ set(model_f.items()))
        problems.append(f"observation layout differs (fields {[d[0] for d in diff] or 'in another order'}; "
                        f"model {sum(model_f.values())} values, env {sum(env_f.values())})")
    mode = _env_action_mode(env)
    if mode != meta.action_mode:
        problems.append(f"action mode: model {meta.action_mode!r}, env {mode!r}")
    agents = tuple(getattr(env, "possible_agents", None) or env.agents)
    if set(agents) != set(meta.agents):
        problems.append(f"agents: model {list(meta.agents)}, env {list(agents)}")
    if problems:
        raise ModelMismatchError(
            f"model {meta.name!r} (trained on {meta.scenario!r}) does not fit env "
            f"{getattr(env.config, 'name', '?')!r}: " + "; ".join(problems))


@dataclass(frozen=True)
class ObservationNormalizer:
    """``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)``, the statistics of SB3's ``VecNormalize``.

    Shapes: ``mean``, ``var``: ``(F,)``; applies to ``(..., F)``.
    """

    mean: np.ndarray
    var: np.ndarray
    clip: float = 10.0
    epsilon: float = 1e-8

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip, self.clip)

    @classmethod
    def from_vecnormalize(cls, vn: Any) -> "ObservationNormalizer":
        return cls(np.asarray(vn.obs_rms.mean, np.float64).copy(), np.asarray(vn.obs_rms.var, np.float64).copy(),
                   float(vn.clip_obs), float(vn.epsilon))

    def save(self, path: str | os.PathLike) -> None:
        np.savez(path, mean=self.mean, var=self.var, clip=self.clip, epsilon=self.epsilon)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "ObservationNormalizer":
        try:
            with np.load(path) as z:
                return cls(z["mean"].astype(np.float64), z["var"].astype(np.float64),
                           float(z["clip"]), float(z["epsilon"]))
        except (OSError, KeyError, ValueError) as exc:
            raise ModelFileError(f"{path}: corrupt normaliser ({exc})") from None


def _features_transform(env: Any, meta: ModelMeta) -> Callable[[np.ndarray], np.ndarray]:
    """:func:`rise_formation_env.features.formation_features` for ``env``'s robots.

    The network-input size (``FEATURE_DIM``, plus what a model kind appends, e.g. the
    residual's reference command) is checked against ``meta.observation_dim`` by the
    policy builders (:func:`_check_input_dim`), which raise :class:`ModelMismatchError`."""
    from .features import FeatureTransform

    return FeatureTransform.for_env(env)


#: ``name -> builder(env, meta) -> transform(obs (..., D)) -> (..., F)``.
OBSERVATION_TRANSFORMS: dict[str, Callable[[Any, ModelMeta], Callable[[np.ndarray], np.ndarray]]] = {
    "raw": lambda env, meta: (lambda obs: obs),
    "features": _features_transform,
}


class LearnedPolicy:
    """A network as a benchmark policy: raw obs -> transform -> normaliser -> ``predict`` -> action.

    Args:
        predict: ``(B, F) float array -> (B, A) actions`` (e.g. an SB3 model's
            deterministic ``predict``).
        env: the env the policy acts in (ParallelEnv or batched env); its
            ``possible_agents`` are the robots the policy drives.
        transform: raw observation ``(..., D)`` -> network input ``(..., F)``.
        normalizer: optional :class:`ObservationNormalizer` (or any callable) on ``(..., F)``.
    """

    variant = "learned"

    def __init__(self, predict: Callable[[np.ndarray], np.ndarray], env: Any,
                 transform: Callable[[np.ndarray], np.ndarray] | None = None,
                 normalizer: Callable[[np.ndarray], np.ndarray] | None = None):
        self._predict_fn = predict
        self.agents = list(getattr(env, "possible_agents", None) or env.agents)
        self.transform = transform if transform is not None else (lambda obs: obs)
        self.normalizer = normalizer

    def reset(self, seed: int | None = None) -> None:
        """Stateless policy: nothing to reset."""

    def reset_batch(self, mask: np.ndarray | None = None, seeds: Any = None, num_envs: int | None = None) -> None:
        """Stateless policy: nothing to reset."""

    def _predict(self, raw: np.ndarray) -> np.ndarray:
        x = self.transform(np.asarray(raw, dtype=np.float64))
        if self.normalizer is not None:
            x = self.normalizer(x)
        return np.asarray(self._predict_fn(np.asarray(x, dtype=np.float32)), dtype=np.float32)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """``(E, K, D)`` raw observations -> ``(E, K, A)`` actions."""
        E, K, D = obs.shape
        return self._predict(obs.reshape(E * K, D)).reshape(E, K, -1)

    def act(self, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``{agent: (D,)}`` -> ``{agent: (A,)}`` for the agents present."""
        names = [a for a in self.agents if a in observations]
        if not names:
            return {}
        acts = self._predict(np.stack([observations[a] for a in names]))
        return {a: acts[k] for k, a in enumerate(names)}


def _sb3_predict(model: Any, deterministic: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    def predict(x: np.ndarray) -> np.ndarray:
        act, _ = model.predict(x, deterministic=deterministic)
        return act

    return predict


class SB3Policy(LearnedPolicy):
    """A trained SB3 model (and optional ``VecNormalize``) on the raw observation.

    Args:
        model: a Stable-Baselines3 model (``PPO``, ``SAC``, ...).
        env: the env the policy acts in.
        obs_normalizer: the ``VecNormalize`` used in training, an
            :class:`ObservationNormalizer`, or ``None``.
        deterministic: use the mean action.
        transform: network-input transform of the raw observation (default: identity).
    """

    variant = "sb3"

    def __init__(self, model: Any, env: Any, obs_normalizer: Any = None, deterministic: bool = True,
                 transform: Callable[[np.ndarray], np.ndarray] | None = None):
        if obs_normalizer is not None and hasattr(obs_normalizer, "obs_rms"):
            obs_normalizer = ObservationNormalizer.from_vecnormalize(obs_normalizer)
        super().__init__(_sb3_predict(model, deterministic), env, transform, obs_normalizer)
        self.model = model


def _load_sb3(folder: str, meta: ModelMeta) -> Any:
    try:
        import stable_baselines3 as sb3
    except ImportError:
        raise ImportError("loading an SB3 model needs the 'rl' extra: pip install \"rise-formation-env[rl]\"") \
            from None
    path = os.path.join(folder, "model.zip")
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: missing")
    cls = getattr(sb3, meta.algorithm.upper(), None)
    if cls is None:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: algorithm {meta.algorithm!r} is not an SB3 "
                             "algorithm")
    try:
        return cls.load(path, device="cpu")
    except Exception as exc:  # noqa: BLE001 - SB3 raises many types for a bad zip
        raise ModelFileError(f"{path}: cannot be loaded as an SB3 {meta.algorithm.upper()} model "
                             f"({type(exc).__name__}: {exc})") from None


def load_normalizer(folder: str) -> ObservationNormalizer | None:
    """``folder/normalizer.npz`` if present, else ``None``."""
    path = os.path.join(folder, "normalizer.npz")
    return ObservationNormalizer.load(path) if os.path.exists(path) else None


def observation_transform(env: Any, meta: ModelMeta) -> Callable[[np.ndarray], np.ndarray]:
    """The network-input transform ``meta.observation`` names, built for ``env``."""
    try:
        builder = OBSERVATION_TRANSFORMS[meta.observation]
    except KeyError:
        raise ModelMismatchError(f"model {meta.name!r}: observation {meta.observation!r} unknown; available: "
                                 f"{sorted(OBSERVATION_TRANSFORMS)}") from None
    return builder(env, meta)


def _action_scale(meta: ModelMeta) -> np.ndarray | None:
    """``meta.extra["action_scale"]`` ``(A,)``: the network acts in ``[-1, 1]`` and the action is ``scale * a``."""
    s = meta.extra.get("action_scale")
    if s is None:
        return None
    s = np.asarray(s, dtype=np.float64)
    if s.shape != (meta.action_dim,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise ModelFileError(f"meta.json: extra.action_scale: {meta.action_dim} finite numbers > 0, got "
                             f"{meta.extra.get('action_scale')!r}")
    return s


def _check_input_dim(meta: ModelMeta, transform: Callable[[np.ndarray], np.ndarray], env: Any, extra: int = 0) -> None:
    raw_dim = env.observation_space(env.possible_agents[0]).shape[0]
    dim = int(transform(np.zeros((1, raw_dim))).shape[-1]) + extra
    if dim != meta.observation_dim:
        raise ModelMismatchError(f"model {meta.name!r}: observation {meta.observation!r} gives {dim} network inputs "
                                 f"on this env, meta.json says observation_dim {meta.observation_dim}")


def _build_sb3(folder: str, meta: ModelMeta, env: Any) -> LearnedPolicy:
    transform = observation_transform(env, meta)
    _check_input_dim(meta, transform, env)
    model = _load_sb3(folder, meta)
    scale = _action_scale(meta)
    pol = SB3Policy(model, env, load_normalizer(folder), transform=transform)
    if scale is not None:
        pol._predict_fn = _scaled(pol._predict_fn, scale)
    return pol


def _scaled(predict: Callable[[np.ndarray], np.ndarray], scale: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def f(x: np.ndarray) -> np.ndarray:
        return scale * np.clip(np.asarray(predict(x), np.float64), -1.0, 1.0)

    return f


def _build_residual(folder: str, meta: ModelMeta, env: Any) -> Any:
    """A :class:`~rise_formation_env.residual.ResidualPolicy`: ``meta.extra["residual"]``'s reference
    law plus the SB3 correction in ``model.zip`` (input :func:`~rise_formation_env.residual.correction_input`)."""
    from .residual import ResidualPolicy, ResidualSpec, correction_input

    try:
        spec = ResidualSpec.from_dict(meta.extra["residual"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: extra.residual: {exc}") from None
    transform = observation_transform(env, meta)
    _check_input_dim(meta, transform, env, extra=2)
    model = _load_sb3(folder, meta)
    norm = load_normalizer(folder)
    high = np.asarray(env.action_space(env.possible_agents[0]).high, dtype=np.float64)
    predict = _sb3_predict(model)

    def correction(raw: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        x = correction_input(transform(raw), u_ref, high)
        if norm is not None:
            x = norm(x)
        return np.asarray(predict(np.asarray(x, dtype=np.float32)), dtype=np.float64)

    pol = ResidualPolicy(spec.make_reference(env), correction, spec.bound, high)
    pol.model = model
    return pol


def _build_bc(folder: str, meta: ModelMeta, env: Any) -> LearnedPolicy:
    """A behaviour-cloned MLP (:mod:`rise_formation_env.imitation`): ``model.pt`` + ``normalizer.npz``."""
    from .imitation import bc_predict, load_bc

    transform = observation_transform(env, meta)
    _check_input_dim(meta, transform, env)
    path = os.path.join(folder, "model.pt")
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: missing")
    try:
        net = load_bc(path)
    except ImportError:
        raise
    except Exception as exc:  # noqa: BLE001 - torch raises many types for a bad file
        raise ModelFileError(f"{path}: cannot be loaded as a behaviour-cloning MLP "
                             f"({type(exc).__name__}: {exc})") from None
    if net[0].in_features != meta.observation_dim:
        raise ModelFileError(f"{path}: the network takes {net[0].in_features} inputs, meta.json says "
                             f"observation_dim {meta.observation_dim}")
    scale = _action_scale(meta)
    if scale is None:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: extra.action_scale missing (kind 'bc')")
    pol = LearnedPolicy(_scaled(bc_predict(net), scale), env, transform, load_normalizer(folder))
    pol.model = net
    return pol


def _rllib_predict(module: Any, low: np.ndarray, high: np.ndarray, normalize_actions: bool,
                   clip_actions: bool) -> Callable[[np.ndarray], np.ndarray]:
    """``(B, F) -> (B, A)``: the RLModule's deterministic action (the mean of its action
    distribution), mapped to the env's bounds as RLlib's env runners do
    (``normalize_actions``: ``low + (a + 1)(high - low)/2``, clipped; ``clip_actions``: clipped)."""
    import torch

    dist_cls = module.get_inference_action_dist_cls()

    def predict(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))})
            logits = out["action_dist_inputs"]
            act = dist_cls.from_logits(logits).to_deterministic().sample().numpy().astype(np.float64)
        if normalize_actions:
            act = np.clip(low + (act + 1.0) * (high - low) / 2.0, low, high)
        elif clip_actions:
            act = np.clip(act, low, high)
        return act

    return predict


def _build_rllib(folder: str, meta: ModelMeta, env: Any) -> LearnedPolicy:
    """An RLlib (new API stack) RLModule checkpoint: ``meta.extra["module"]`` is its path in the folder
    (``checkpoint/learner_group/learner/rl_module/<policy id>``, written by ``baselines/train_rllib.py``)."""
    try:
        from ray.rllib.core.rl_module.rl_module import RLModule
    except ImportError:
        raise ImportError("loading an RLlib model needs the 'ray' extra: pip install \"rise-formation-env[ray]\"") \
            from None
    try:
        import torch  # noqa: F401
    except ImportError:
        raise ImportError("loading an RLlib model needs torch (the 'rl' extra): pip install \"rise-formation-env[rl]\"") \
            from None
    rel = meta.extra.get("module")
    if not isinstance(rel, str) or not rel:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: extra.module (the RLModule checkpoint path) "
                             "missing")
    path = os.path.join(folder, rel)
    if not os.path.isdir(path):
        raise ModelFileError(f"{path}: missing (the RLModule checkpoint of meta.extra.module)")
    try:
        module = RLModule.from_checkpoint(os.path.abspath(path))
    except Exception as exc:  # noqa: BLE001 - RLlib raises many types for a bad checkpoint
        raise ModelFileError(f"{path}: cannot be loaded as an RLlib RLModule ({type(exc).__name__}: {exc})") from None
    module.eval()
    agents = list(getattr(env, "possible_agents", None) or env.agents)
    space = env.action_space(agents[0])
    predict = _rllib_predict(module, np.asarray(space.low, np.float64), np.asarray(space.high, np.float64),
                             bool(meta.extra.get("normalize_actions", True)), bool(meta.extra.get("clip_actions",
                                                                                                   False)))
    policy = LearnedPolicy(predict, env, observation_transform(env, meta), load_normalizer(folder))
    policy.variant = "rllib"
    policy.module = module
    return policy


#: ``kind -> builder(folder, meta, env) -> policy``.
POLICY_BUILDERS: dict[str, Callable[[str, ModelMeta, Any], Any]] = {
    "sb3": _build_sb3, "residual": _build_residual, "bc": _build_bc, "rllib": _build_rllib}


def load_policy(folder: str | os.PathLike) -> Callable[[Any], Any]:
    """A factory ``env -> policy`` for the model in ``folder``, for :func:`rise_formation_env.evaluate`.

    ``meta.json`` is read (and validated) now; the network is loaded once, at the
    first call, after :func:`check_compatible` accepted the env.

    >>> import rise_formation_env as rfe                                     # doctest: +SKIP
    >>> res = rfe.evaluate(load_policy("baselines/models/ppo"), "rl_followers", seeds="100-104")
    """
    folder = os.fspath(folder)
    meta = read_meta(folder)
    if meta.kind not in POLICY_BUILDERS:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: kind {meta.kind!r} unknown; available: "
                             f"{sorted(POLICY_BUILDERS)}")

    def factory(env: Any) -> Any:
        check_compatible(meta, env)
        policy = POLICY_BUILDERS[meta.kind](folder, meta, env)
        policy.meta = meta
        # what evaluate()'s result calls it: the model's name and kind/algorithm
        policy.name = meta.name
        policy.variant = f"{meta.kind}/{meta.algorithm}"
        return policy

    factory.meta = meta  # type: ignore[attr-defined]
    return factory


def meta_for(env: Any, **fields: Any) -> ModelMeta:
    """A :class:`ModelMeta` whose interface fields (layout, action mode/dim, agents) are read off ``env``."""
    from .. import __version__, _provenance

    agents = tuple(getattr(env, "possible_agents", None) or env.agents)
    base = dict(raw_layout=_env_raw_layout(env), action_mode=_env_action_mode(env),
                action_dim=int(np.prod(env.action_space(agents[0]).shape)), agents=agents,
                version=__version__, commit=_provenance.commit())  # build-time commit for installed wheels
    base.update(fields)
    return ModelMeta(**base)


def _build_benchmarl(folder: str, meta: ModelMeta, env: Any) -> Any:
    """kind ``"benchmarl"``: a BenchMARL/TorchRL actor in ``policy.pt`` (:mod:`rise_formation_env.benchmarl_policy`)."""
    from .benchmarl_policy import build_benchmarl_policy

    return build_benchmarl_policy(folder, meta, env)


POLICY_BUILDERS["benchmarl"] = _build_benchmarl


#: ``kind -> (extra, top-level modules its models import)``: what loading a model folder needs.
KIND_EXTRAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "sb3": ("rl", ("torch", "stable_baselines3")),
    "residual": ("rl", ("torch", "stable_baselines3")),
    "bc": ("rl", ("torch",)),
    "rllib": ("ray", ("ray", "torch")),
    "benchmarl": ("benchmarl", ("torch", "tensordict", "torchrl")),
}


def missing_extra(kind: str) -> tuple[str, list[str]] | None:
    """``(extra, missing modules)`` when a model of ``kind`` cannot be loaded here, else ``None``
    (checked without importing anything: ``importlib.util.find_spec``)."""
    import importlib.util

    extra, modules = KIND_EXTRAS.get(kind, ("", ()))
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    return (extra, missing) if missing else None
