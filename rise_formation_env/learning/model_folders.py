"""Learned policies as benchmark entries: the model folder, its ``meta.json``, and loading.

A trained policy is shipped (``baselines/models/<name>/``) or written by a
training run as one folder:

========================  ============================================================
file                      content
========================  ============================================================
``meta.json``             :class:`ModelMeta`: what the model is, what it was trained on
                          (scenario, observation and action interface, agents), budget
                          (agent-steps, wall time), provenance (version, commit, command),
                          and under ``network`` the policy network's architecture, input
                          normaliser and output map (:class:`~rise_formation_env.learning.networks.NetworkSpec`)
``weights.safetensors``   the network's weights, tensors only (:mod:`rise_formation_env.learning.networks`)
========================  ============================================================

Opening a folder never runs code from it: ``meta.json`` is JSON and the weights
are safetensors. Folders of the older formats whose weights are pickles (an SB3
``model.zip``, whose ``data`` entry holds cloudpickled objects; a BenchMARL
``policy.pt`` saved as a whole module; an RLlib checkpoint) are refused by
:func:`load_policy` with :class:`UntrustedModelError` naming the file, unless the
caller opts in with ``trust_model=True`` (CLI: ``--trust-model``);
``baselines/convert_models.py`` converts such a folder once. (A ``model.pt`` of
kind ``bc`` written by :func:`~rise_formation_env.learning.imitation.save_bc` is read with
``torch.load(weights_only=True)``, which unpickles tensors and containers only,
and an optional ``normalizer.npz`` with ``numpy.load(allow_pickle=False)``.)

:func:`load_policy` reads a folder and returns a factory ``env -> policy`` that
:func:`rise_formation_env.evaluate` accepts, after :func:`check_compatible` has
compared the model's interface with the env's (observation layout, action mode
and bounds, agent set). A mismatch raises :class:`ModelMismatchError` naming what
differs; a missing or unreadable file raises :class:`ModelFileError` naming the file.

One follower policy for any formation size. A model with ``shared_policy: true``
applies one network to each agent's own observation (parameter sharing), so it
runs on any agent set whose per-agent interface is the one it was trained with:
the same observation fields in the same order with the same sizes and units, the
same action mode and action bounds (e.g. a model trained on the five followers of
``rl_followers`` on the seven of ``column_8`` in velocity mode). Without it the
env's agents must be the model's.

The policy interface is the reference controllers': ``reset(seed)``,
``act(obs_dict) -> action_dict`` and the batched ``reset_batch(...)``,
``act_batch(obs (E, K, D)) -> (E, K, A)``. One network serves every agent
(parameter sharing).

Extension points (small registries, so that each kind of model is defined once):

* :data:`OBSERVATION_TRANSFORMS`: ``name -> builder(env, meta) -> f(obs (..., D)) -> (..., F)``,
  the observation the network consumes, computed from the agent's raw observation
  only (``"raw"``: identity; ``"features"``: :func:`rise_formation_env.learning.features.formation_features`).
* :data:`POLICY_BUILDERS`: ``kind -> builder(folder, meta, env) -> policy``: ``"sb3"``
  (an SB3 model on the whole action), ``"residual"`` (a reference law plus an SB3
  correction, :mod:`rise_formation_env.learning.residual`), ``"bc"`` (a behaviour-cloned MLP,
  :mod:`rise_formation_env.learning.imitation`), ``"rllib"`` (RLlib PPO), ``"benchmarl"``
  (a BenchMARL actor).

Actions. A network acts either in ``[-1, 1]`` (normalised: ``meta.extra["action_normalized"]``
true, or ``meta.extra["action_scale"]`` given (``(A,)``, the physical bound it was trained
with), or an RLlib model with ``normalize_actions``) or in physical units (otherwise, e.g. a
BenchMARL actor whose ``network.affine`` maps to the physical box). The loader maps its output
once, to the env's action space (:mod:`rise_formation_env.sim.action_map`, ``action.normalize``):
normalised network on a normalised env: ``clip(a, -1, 1)`` (not scaled); normalised network on a
physical env: ``scale * clip(a, -1, 1)``; physical network on a normalised env: ``u / high``;
physical on physical: as is. :func:`network_acts_normalized` reads the convention from ``meta.json``.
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
    "to_env_actions",
    "ModelMeta",
    "ModelFileError",
    "ModelMismatchError",
    "UntrustedModelError",
    "ObservationNormalizer",
    "LearnedPolicy",
    "SB3Policy",
    "OBSERVATION_TRANSFORMS",
    "POLICY_BUILDERS",
    "KIND_EXTRAS",
    "SAFE_FORMAT_EXTRA",
    "model_requirements",
    "missing_extra",
    "write_meta",
    "read_meta",
    "check_compatible",
    "load_policy",
    "load_network",
    "network_input_layout",
    "pickled_files",
    "write_network",
    "meta_for",
    "source_commit",
]

#: value of ``meta.json``'s ``format`` key; bumped when the folder layout changes.
MODEL_FORMAT = "rise-formation-model/1"


class ModelFileError(FileNotFoundError):
    """A model folder lacks a file, or a file in it cannot be read."""


class ModelMismatchError(ValueError):
    """A model is evaluated on an env whose interface differs from the one it was trained on."""


class UntrustedModelError(ModelFileError):
    """Loading a model folder would unpickle a file (which can run arbitrary code) and the caller did not
    opt in with ``trust_model=True`` (``--trust-model``)."""


@dataclass(frozen=True)
class ModelMeta:
    """Contents of ``meta.json``.

    Attributes:
        name: model name (the folder name of a shipped model).
        kind: which policy the network is part of: a key of :data:`POLICY_BUILDERS`
            (``"sb3"``, ``"residual"``, ``"bc"``, ``"rllib"``, ``"benchmarl"``).
        algorithm: training algorithm (``"ppo"``, ``"sac"``, ``"bc"``, ...).
        scenario: scenario trained on (name or path).
        observation: observation transform, a key of :data:`OBSERVATION_TRANSFORMS`.
        observation_dim: size of the vector the network consumes.
        raw_layout: ``((field, size, unit), ...)`` of the env's raw observation (one
            agent's) the model was trained with (:data:`rise_formation_env.sim.core.OBSERVATION_FIELDS`);
            older folders record ``(field, size)`` (units then not compared).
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
        network: the policy network (:class:`~rise_formation_env.learning.networks.NetworkSpec`), its
            weights in the folder as safetensors; ``None`` in older folders whose weights are
            pickles (loaded only with ``trust_model=True``).
        shared_policy: one network acts on each agent's own observation, so the model may
            drive another agent set with the same per-agent interface (:func:`check_compatible`).
        train_seed: the training run's seed (network initialisation and training reset seeds);
            ``None`` in folders that do not record it.
        replicate_of: the name of the shipped model this folder is another training seed of
            (``baselines/models/<name>-seed<k>``, ``train_seed`` ``k``); ``None`` for a shipped run.
            The leaderboard shows a model and its replicates as one row, the mean over training seeds.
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
    network: Any = None
    shared_policy: bool = False
    train_seed: int | None = None
    replicate_of: str | None = None

    def __post_init__(self) -> None:
        for name in ("name", "kind", "algorithm", "scenario", "observation", "action_mode"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise ValueError(f"meta.json: {name}: a non-empty string, got {getattr(self, name)!r}")
        for name in ("observation_dim", "action_dim", "agent_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"meta.json: {name}: an integer >= 0, got {v!r}")
        lay = []
        for entry in self.raw_layout:
            if not isinstance(entry, (list, tuple)) or len(entry) not in (2, 3):
                raise ValueError(f"meta.json: raw_layout: [field, size] or [field, size, unit] entries, got {entry!r}")
            lay.append((str(entry[0]), int(entry[1])) + ((str(entry[2]),) if len(entry) == 3 else ()))
        object.__setattr__(self, "raw_layout", tuple(lay))
        if self.network is not None:
            from .networks import NetworkSpec

            if not isinstance(self.network, NetworkSpec):
                object.__setattr__(self, "network", NetworkSpec.from_dict(self.network))
        if not isinstance(self.shared_policy, bool):
            raise ValueError(f"meta.json: shared_policy: true or false, got {self.shared_policy!r}")
        ts = self.train_seed
        if ts is not None and (isinstance(ts, bool) or not isinstance(ts, int) or ts < 0):
            raise ValueError(f"meta.json: train_seed: an integer >= 0 or null, got {ts!r}")
        rep = self.replicate_of
        if rep is not None and (not isinstance(rep, str) or not rep or rep == self.name):
            raise ValueError(f"meta.json: replicate_of: null or the name of another model, got {rep!r}")
        object.__setattr__(self, "agents", tuple(str(a) for a in self.agents))
        object.__setattr__(self, "train_wall_time_s", float(self.train_wall_time_s))
        object.__setattr__(self, "extra", dict(self.extra))

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["raw_layout"] = [list(x) for x in self.raw_layout]
        d["agents"] = list(self.agents)
        d["extra"] = json.loads(json.dumps(dict(self.extra)))
        d["network"] = None if self.network is None else self.network.to_dict()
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
        raise ModelFileError(f"{path}: missing (a model folder holds meta.json and weights.safetensors)")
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


def env_raw_layout(env: Any) -> tuple[tuple[str, int, str], ...]:
    """``((field, size, unit), ...)`` of one agent's raw observation in ``env``."""
    fields = getattr(env, "observation_fields", None)
    if fields is not None:
        return tuple((str(f[0]), int(f[1]), str(f[2])) for f in fields)
    lay = env.observation_layout
    units = {f[0]: f[2] for f in _observation_fields()}
    return tuple((name, sl.stop - sl.start, units.get(name, "?")) for name, sl in lay.items())


def _observation_fields() -> tuple:
    from ..sim.core import OBSERVATION_FIELDS

    return OBSERVATION_FIELDS


def _layout_problem(model: tuple, env: tuple) -> str | None:
    """The first per-agent observation field where ``model``'s layout and ``env``'s differ, in words;
    ``None`` when they agree (names, sizes and order; units when the model recorded them)."""
    def show(e):
        return f"{e[0]!r} ({e[1]} value{'s' if e[1] != 1 else ''}" + (f", {e[2] or 'no unit'})" if len(e) > 2 else ")")

    for k in range(max(len(model), len(env))):
        m = model[k] if k < len(model) else None
        e = env[k] if k < len(env) else None
        if m is None:
            return f"observation field {k}: the env has {show(e)}, the model has no field there"
        if e is None:
            return f"observation field {k}: the model has {show(m)}, the env has no field there"
        if m[0] != e[0]:
            where = ("the env has it elsewhere" if any(x[0] == m[0] for x in env) else "the env has no such field")
            return f"observation field {k}: model {show(m)}, env {show(e)} ({where})"
        if m[1] != e[1]:
            return f"observation field {m[0]!r}: model {m[1]} values, env {e[1]}"
        if len(m) > 2 and m[2] != e[2]:
            return f"observation field {m[0]!r}: model unit {m[2]!r}, env unit {e[2]!r}"
    return None


def _model_action_high(meta: ModelMeta) -> list[float] | None:
    """The action bound the model was trained with, when ``meta.json`` records one."""
    if meta.extra.get("action_scale") is not None:
        return [float(x) for x in meta.extra["action_scale"]]
    if meta.extra.get("action_high") is not None:
        return [float(x) for x in meta.extra["action_high"]]
    net = meta.network
    if net is not None and net.affine is not None:
        return [float(l + abs(s)) for l, s in zip(net.affine["loc"], net.affine["scale"])]
    return None


def network_acts_normalized(meta: ModelMeta) -> bool:
    """Whether the model's network outputs normalised actions in ``[-1, 1]`` (see the module docstring)."""
    x = meta.extra.get("action_normalized")
    if x is not None:
        return bool(x)
    if meta.extra.get("action_scale") is not None:
        return True
    return meta.kind == "rllib" and bool(meta.extra.get("normalize_actions", True))


def _env_physical_high(env: Any) -> np.ndarray:
    """``(A,)`` the env's physical action bound (its action space's bound unless ``action.normalize``)."""
    from ..sim.action_map import for_env

    return for_env(env).high


def to_env_actions(predict: Callable[[np.ndarray], np.ndarray], meta: ModelMeta, env: Any,
                    scale: np.ndarray | None = None) -> Callable[[np.ndarray], np.ndarray]:
    """``predict`` with its output mapped once to ``env``'s action space (see the module docstring);
    ``scale``: the physical bound of a normalised network (default the env's)."""
    from ..sim.action_map import for_env

    amap = for_env(env)
    if network_acts_normalized(meta):
        if amap.normalized:
            return lambda x: np.clip(np.asarray(predict(x), np.float64), -1.0, 1.0)
        return _scaled(predict, amap.high if scale is None else scale)
    if amap.normalized:
        return _physical_to_normalized(predict, amap)
    return predict


def _physical_to_normalized(predict: Callable[[np.ndarray], np.ndarray], amap: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``predict``'s physical command, rounded to float32 as before, handed out as ``u / high`` (float64)."""
    def f(x: np.ndarray) -> np.ndarray:
        return amap.to_normalized(np.asarray(predict(x), np.float64).astype(np.float32))

    f.float64_out = True
    return f


def check_compatible(meta: ModelMeta, env: Any) -> None:
    """Raise :class:`ModelMismatchError` unless ``env`` offers the interface ``meta`` was trained on.

    Compared: one agent's raw observation layout (field names, sizes and order, and the units
    when ``meta.json`` records them), the action mode, the action size and bound (when recorded),
    and the agent set: the env's agents must be the model's, unless ``meta.shared_policy``
    (one network on each agent's own observation), which drives any agent set with that interface.
    """
    problems = []
    layout = env_raw_layout(env)
    diff = _layout_problem(meta.raw_layout, layout)
    if diff is not None:
        problems.append(f"observation layout differs: {diff} (model {sum(e[1] for e in meta.raw_layout)} values, "
                        f"env {sum(e[1] for e in layout)})")
    mode = _env_action_mode(env)
    if mode != meta.action_mode:
        problems.append(f"action mode: model {meta.action_mode!r}, env {mode!r}")
    agents = tuple(getattr(env, "possible_agents", None) or env.agents)
    space = env.action_space(agents[0])
    dim = int(np.prod(space.shape))
    if dim != meta.action_dim:
        problems.append(f"action size: model {meta.action_dim}, env {dim}")
    high = _model_action_high(meta)
    env_high = _env_physical_high(env).reshape(-1) if dim == 2 else np.asarray(space.high, np.float64).reshape(-1)
    if high is not None and dim == meta.action_dim and mode == meta.action_mode and not np.allclose(
            env_high, high, rtol=1e-6, atol=0):
        problems.append(f"action bounds: model {high}, env {env_high.tolist()} (physical)")
    if not meta.shared_policy and set(agents) != set(meta.agents):
        problems.append(f"agents: model {list(meta.agents)}, env {list(agents)} (the model does not declare "
                        "shared_policy, so it drives only the agents it was trained on)")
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
    """:func:`rise_formation_env.learning.features.formation_features` for ``env``'s robots.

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

    Attributes:
        predict_fn: ``predict`` (a model folder's action scale wraps it: :func:`load_policy`).
    """

    variant = "learned"

    def __init__(self, predict: Callable[[np.ndarray], np.ndarray], env: Any,
                 transform: Callable[[np.ndarray], np.ndarray] | None = None,
                 normalizer: Callable[[np.ndarray], np.ndarray] | None = None):
        self.predict_fn = predict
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
        out = self.predict_fn(np.asarray(x, dtype=np.float32))
        # float32 actions; a physical float32 command handed to a normalised env as u / high stays
        # float64 (the env's float32(high * a) then gives back u exactly)
        return np.asarray(out, dtype=np.float64 if getattr(self.predict_fn, "float64_out", False) else np.float32)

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


def load_sb3(folder: str, meta: ModelMeta) -> Any:
    """The SB3 model of an older folder's ``model.zip`` (``meta.algorithm``'s class; unpickles: trusted
    folders only, see :func:`load_policy`); needs the ``rl`` extra."""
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


def load_network(folder: str, meta: ModelMeta) -> tuple[Callable[[np.ndarray], np.ndarray],
                                                          ObservationNormalizer | None, Any]:
    """``(predict, normalizer, module)`` of ``meta.network``: the torch MLP rebuilt from ``meta.json``
    with the weights of its safetensors file (nothing unpickled). ``predict``: ``(B, F)`` float32 ->
    ``(B, A)``, the network and its output squash (:func:`rise_formation_env.learning.networks.mlp_predict`)."""
    from .networks import build_mlp, load_weights, mlp_predict

    spec = meta.network
    path = os.path.join(folder, spec.weights)
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: missing (the weights of meta.json's network)")
    if spec.input_dim != meta.observation_dim:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: network.sizes[0] {spec.input_dim} differs from "
                             f"observation_dim {meta.observation_dim}")
    try:
        tensors = load_weights(path, spec)
    except ImportError:
        raise
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types for a bad file
        raise ModelFileError(f"{path}: cannot be read as the network of meta.json ({type(exc).__name__}: {exc})") \
            from None
    net = build_mlp(spec, tensors)
    norm = None
    if spec.normalizer is not None:
        n = spec.normalizer
        norm = ObservationNormalizer(np.asarray(n["mean"], np.float64), np.asarray(n["var"], np.float64),
                                     float(n["clip"]), float(n["epsilon"]))
    return mlp_predict(spec, net), norm, net


def check_input_layout(meta: ModelMeta, env: Any, transform: Callable[[np.ndarray], np.ndarray],
                       extra: tuple[tuple[str, int], ...] = ()) -> None:
    """``meta.network.input_layout`` (when recorded) against what ``transform`` gives on ``env``
    (``extra``: ``(field, size)`` rows appended to the network input, e.g. a residual's reference command).

    Raises:
        ModelMismatchError: naming the first input field that differs.
    """
    spec = meta.network
    if spec is None or not spec.input_layout:
        return
    have = tuple(network_input_layout(meta.observation, env, transform)) + tuple(extra)
    if have != spec.input_layout:
        diff = _layout_problem(spec.input_layout, have)
        raise ModelMismatchError(f"model {meta.name!r}: network input ({meta.observation!r}) differs: "
                                 f"{(diff or 'in order').replace('observation field', 'input field')}")


def network_input_layout(observation: str, env: Any, transform: Any = None) -> list[tuple[str, int]]:
    """``[(field, size), ...]`` of the network input of observation transform ``observation`` on ``env``."""
    if observation == "raw":
        return [(e[0], e[1]) for e in env_raw_layout(env)]
    if observation == "features":
        from .features import FEATURE_FIELDS

        return [(f[0], int(f[1])) for f in FEATURE_FIELDS]
    layout = getattr(transform, "layout", None)
    return [(str(n), int(k)) for n, k in layout] if layout is not None else []


def _build_sb3(folder: str, meta: ModelMeta, env: Any) -> LearnedPolicy:
    transform = observation_transform(env, meta)
    _check_input_dim(meta, transform, env)
    scale = _action_scale(meta)
    if meta.network is not None:
        check_input_layout(meta, env, transform)
        predict, norm, net = load_network(folder, meta)
        pol = LearnedPolicy(predict, env, transform, norm)
        pol.variant = "sb3"
        pol.model = net
    else:  # the older format: an SB3 zip (unpickled; load_policy asked for trust_model=True)
        model = load_sb3(folder, meta)
        pol = SB3Policy(model, env, load_normalizer(folder), transform=transform)
    pol.predict_fn = to_env_actions(pol.predict_fn, meta, env, scale)
    return pol


def _scaled(predict: Callable[[np.ndarray], np.ndarray], scale: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def f(x: np.ndarray) -> np.ndarray:
        return scale * np.clip(np.asarray(predict(x), np.float64), -1.0, 1.0)

    return f


def _build_residual(folder: str, meta: ModelMeta, env: Any) -> Any:
    """A :class:`~rise_formation_env.learning.residual.ResidualPolicy`: ``meta.extra["residual"]``'s reference
    law plus the SB3 correction network (``meta.network``; older folders: ``model.zip``), whose input is
    :func:`~rise_formation_env.learning.residual.correction_input`."""
    from .residual import ResidualPolicy, ResidualSpec, correction_input

    try:
        spec = ResidualSpec.from_dict(meta.extra["residual"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: extra.residual: {exc}") from None
    transform = observation_transform(env, meta)
    _check_input_dim(meta, transform, env, extra=2)
    if meta.network is not None:
        check_input_layout(meta, env, transform, extra=(("reference_command", 2),))
        predict, norm, model = load_network(folder, meta)
    else:  # the older format: an SB3 zip (unpickled; load_policy asked for trust_model=True)
        model = load_sb3(folder, meta)
        norm = load_normalizer(folder)
        predict = _sb3_predict(model)
    high = _env_physical_high(env)

    def correction(raw: np.ndarray, u_ref: np.ndarray) -> np.ndarray:
        x = correction_input(transform(raw), u_ref, high)
        if norm is not None:
            x = norm(x)
        return np.asarray(predict(np.asarray(x, dtype=np.float32)), dtype=np.float64)

    from ..sim.action_map import for_env

    pol = ResidualPolicy(spec.make_reference(env), correction, spec.bound, high, action_map=for_env(env))
    pol.model = model
    return pol


def _build_bc(folder: str, meta: ModelMeta, env: Any) -> LearnedPolicy:
    """A behaviour-cloned MLP (:mod:`rise_formation_env.learning.imitation`): ``meta.network`` (older folders:
    ``model.pt`` + ``normalizer.npz``, read with ``weights_only=True`` / ``allow_pickle=False``)."""
    from .imitation import bc_predict, load_bc

    transform = observation_transform(env, meta)
    _check_input_dim(meta, transform, env)
    scale = _action_scale(meta)
    if scale is None:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: extra.action_scale missing (kind 'bc')")
    if meta.network is not None:
        check_input_layout(meta, env, transform)
        predict, norm, net = load_network(folder, meta)
        pol = LearnedPolicy(to_env_actions(predict, meta, env, scale), env, transform, norm)
        pol.model = net
        return pol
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
    pol = LearnedPolicy(to_env_actions(bc_predict(net), meta, env, scale), env, transform, load_normalizer(folder))
    pol.model = net
    return pol


def _rllib_module_mean(module: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``(B, F) -> (B, A)``: an RLModule's deterministic action (the mean of its action distribution)."""
    import torch

    dist_cls = module.get_inference_action_dist_cls()

    def mean(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))})
            logits = out["action_dist_inputs"]
            return dist_cls.from_logits(logits).to_deterministic().sample().numpy()

    return mean


def _rllib_predict(mean: Callable[[np.ndarray], np.ndarray], low: np.ndarray, high: np.ndarray,
                   normalize_actions: bool, clip_actions: bool) -> Callable[[np.ndarray], np.ndarray]:
    """``(B, F) -> (B, A)``: the deterministic action ``mean(x)`` mapped to the env's bounds as RLlib's
    env runners do (``normalize_actions``: ``low + (a + 1)(high - low)/2``, clipped; ``clip_actions``:
    clipped)."""

    def predict(x: np.ndarray) -> np.ndarray:
        act = np.asarray(mean(x)).astype(np.float64)
        if normalize_actions:
            act = np.clip(low + (act + 1.0) * (high - low) / 2.0, low, high)
        elif clip_actions:
            act = np.clip(act, low, high)
        return act

    return predict


def _build_rllib(folder: str, meta: ModelMeta, env: Any) -> LearnedPolicy:
    """RLlib PPO: ``meta.network`` (the actor exported by :func:`rise_formation_env.learning.networks.from_rllib_ppo`;
    needs neither Ray nor RLlib) or, in the older format, an RLModule checkpoint at ``meta.extra["module"]``
    (``checkpoint/learner_group/learner/rl_module/<policy id>``; pickles, needs ``trust_model=True``)."""
    from ..sim.action_map import for_env

    amap = for_env(env)
    high = amap.high
    low = -high
    norm_act = bool(meta.extra.get("normalize_actions", True))
    clip_act = bool(meta.extra.get("clip_actions", False))

    def env_predict(mean: Callable[[np.ndarray], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
        phys = _rllib_predict(mean, low, high, norm_act, clip_act)
        # on a normalised env: RLlib's own command (low + (a + 1)(high - low)/2, float32) as u / high,
        # which the env maps back to exactly that command
        return _physical_to_normalized(phys, amap) if amap.normalized else phys

    if meta.network is not None:
        transform = observation_transform(env, meta)
        check_input_layout(meta, env, transform)
        mean, norm, net = load_network(folder, meta)
        policy = LearnedPolicy(env_predict(mean), env, transform, norm)
        policy.model = net
        return policy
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
    predict = env_predict(_rllib_module_mean(module))
    policy = LearnedPolicy(predict, env, observation_transform(env, meta), load_normalizer(folder))
    policy.variant = "rllib"
    policy.module = module
    return policy


#: ``kind -> builder(folder, meta, env) -> policy``. ``"benchmarl"`` (a BenchMARL/TorchRL actor in
#: ``policy.pt``) is added by :mod:`rise_formation_env.learning.benchmarl_policy`, which the
#: ``rise_formation_env.learning`` package imports (a builder of its own module registers itself here).
POLICY_BUILDERS: dict[str, Callable[[str, ModelMeta, Any], Any]] = {
    "sb3": _build_sb3, "residual": _build_residual, "bc": _build_bc, "rllib": _build_rllib}


def pickled_files(folder: str, meta: ModelMeta) -> list[str]:
    """The files of ``folder`` that loading ``meta``'s model would unpickle (empty: nothing is unpickled).

    A folder with ``meta.network`` reads only JSON and safetensors. Older formats: kinds ``sb3`` and
    ``residual`` read ``model.zip`` (SB3 deserialises cloudpickled entries of its ``data``), ``benchmarl``
    ``policy.pt`` (``torch.load(weights_only=False)``), ``rllib`` the RLModule checkpoint's pickles;
    ``bc``'s ``model.pt`` is read with ``torch.load(weights_only=True)`` (tensors and containers only)."""
    if meta.network is not None:
        return []
    if meta.kind in ("sb3", "residual"):
        return [os.path.join(folder, "model.zip")]
    if meta.kind == "benchmarl":
        return [os.path.join(folder, "policy.pt")]
    if meta.kind == "rllib":
        rel = meta.extra.get("module")
        base = os.path.join(folder, rel) if isinstance(rel, str) and rel else folder
        return [os.path.join(base, "class_and_ctor_args.pkl"), os.path.join(base, "module_state.pkl")]
    return []


def load_policy(folder: str | os.PathLike, trust_model: bool = False) -> Callable[[Any], Any]:
    """A factory ``env -> policy`` for the model in ``folder``, for :func:`rise_formation_env.evaluate`.

    ``meta.json`` is read (and validated) now; the network is loaded once, at the
    first call, after :func:`check_compatible` accepted the env.

    Args:
        folder: the model folder.
        trust_model: allow a folder of an older format whose weights are pickles (see
            :func:`pickled_files`). Unpickling runs whatever code the file names: pass it only
            for a folder from a source you trust. Without it such a folder raises
            :class:`UntrustedModelError` naming the file, and nothing of it is read.

    >>> import rise_formation_env as rfe                                     # doctest: +SKIP
    >>> res = rfe.evaluate(load_policy("baselines/models/ppo_scratch"), "rl_followers", seeds="100-104")
    """
    folder = os.fspath(folder)
    meta = read_meta(folder)
    if meta.kind not in POLICY_BUILDERS:
        raise ModelFileError(f"{os.path.join(folder, 'meta.json')}: kind {meta.kind!r} unknown; available: "
                             f"{sorted(POLICY_BUILDERS)}")
    pickles = pickled_files(folder, meta)
    if pickles and not trust_model:
        raise UntrustedModelError(
            f"{pickles[0]}: loading this model folder would unpickle "
            f"{', '.join(os.path.relpath(p, folder) for p in pickles)} (kind {meta.kind!r} in the older format, "
            "without meta.json's 'network'), and unpickling can run arbitrary code. Open it only if you trust "
            "its source: --trust-model on the command line, trust_model=True in the API; or convert it once "
            "to weights-only safetensors with: python baselines/convert_models.py " + folder)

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


def write_network(folder: str | os.PathLike, spec: Any, tensors: Mapping[str, Any]) -> Any:
    """Write ``spec``'s weights file into ``folder`` (safetensors); returns ``spec`` (for ``meta_for(network=)``)."""
    from .networks import save_weights

    os.makedirs(folder, exist_ok=True)
    save_weights(os.path.join(os.fspath(folder), spec.weights), spec, tensors)
    return spec


def meta_for(env: Any, **fields: Any) -> ModelMeta:
    """A :class:`ModelMeta` whose interface fields (layout, action mode/dim, agents) are read off ``env``.

    ``extra`` gets, unless given, ``action_normalized`` (the network acts in ``env``'s action space:
    ``[-1, 1]`` under ``action.normalize``) and ``action_high`` (``env``'s physical bound), so that
    the loader maps the network's output once (see the module docstring)."""
    from .. import _provenance
    from .._version import __version__
    from ..sim.action_map import for_env

    agents = tuple(getattr(env, "possible_agents", None) or env.agents)
    base = dict(raw_layout=env_raw_layout(env), action_mode=_env_action_mode(env),
                action_dim=int(np.prod(env.action_space(agents[0]).shape)), agents=agents,
                version=__version__, commit=_provenance.commit())  # build-time commit for installed wheels
    base.update(fields)
    if getattr(env, "config", None) is not None and base["action_dim"] == 2:
        amap = for_env(env)
        extra = dict(base.get("extra") or {})
        extra.setdefault("action_normalized", bool(amap.normalized))
        if "action_scale" not in extra:
            extra.setdefault("action_high", [float(x) for x in amap.high])
        base["extra"] = extra
    return ModelMeta(**base)


#: What a folder with ``meta.network`` (``weights.safetensors``) needs, whatever its kind.
SAFE_FORMAT_EXTRA: tuple[str, tuple[str, ...]] = ("rl", ("torch", "safetensors"))
#: ``kind -> (extra, top-level modules)`` of the older formats (pickled weights: the library's own classes).
KIND_EXTRAS: dict[str, tuple[str, tuple[str, ...]]] = {
    "sb3": ("rl", ("torch", "stable_baselines3")),
    "residual": ("rl", ("torch", "stable_baselines3")),
    "bc": ("rl", ("torch",)),
    "rllib": ("ray", ("ray", "torch")),
    "benchmarl": ("benchmarl", ("torch", "tensordict", "torchrl", "benchmarl")),
}


def model_requirements(meta: ModelMeta) -> tuple[str, tuple[str, ...]]:
    """``(extra, top-level modules)`` that loading the folder of ``meta`` needs: :data:`SAFE_FORMAT_EXTRA`
    for the weights-only format, else the kind's entry of :data:`KIND_EXTRAS`."""
    if getattr(meta, "network", None) is not None:
        return SAFE_FORMAT_EXTRA
    return KIND_EXTRAS.get(meta.kind, ("", ()))


def missing_extra(meta: ModelMeta) -> tuple[str, list[str]] | None:
    """``(extra, missing modules)`` when the folder of ``meta`` cannot be loaded here, else ``None``
    (checked without importing anything: ``importlib.util.find_spec``)."""
    import importlib.util

    extra, modules = model_requirements(meta)
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    return (extra, missing) if missing else None
