"""Policy networks stored as tensors only: a model folder that opens without running its code.

A learned policy of this package is, at evaluation, a multilayer perceptron
applied to each agent's own (transformed, normalised) observation. Its
*architecture* is JSON in ``meta.json`` (:class:`NetworkSpec`, the ``network``
key of :class:`~rise_formation_env.learning.model_folders.ModelMeta`) and its *weights* are a
`safetensors <https://huggingface.co/docs/safetensors>`_ file
(:data:`WEIGHTS_FILE`): a header of tensor names, dtypes and shapes followed by
raw little-endian numbers. Reading either never unpickles anything, so opening a
model folder from a stranger cannot run code. (SB3's ``model.zip`` holds
cloudpickled objects, ``torch.load(weights_only=False)`` and RLlib checkpoints
are pickles: :func:`rise_formation_env.learning.model_folders.load_policy` refuses them unless
asked with ``trust_model=True``.)

The network, for an input ``x`` ``(B, n_0)`` float32::

    h_0 = x;  h_k = act(W_k h_{k-1} + b_k)  (k < L);  y = W_L h_{L-1} + b_L;  a = squash(y)

=====================  ==============================================================
``sizes``              ``(n_0, n_1, ..., n_L)``: input, hidden and output widths
``activation``         ``act`` of the hidden layers: ``tanh``, ``relu`` or ``elu``
``squash``             on the output: ``none``, ``clip`` (to the action box, default
                       ``[-1, 1]``: SB3's PPO/A2C ``predict``), ``tanh`` (SAC's squashed
                       Gaussian, followed by SB3's ``unscale_action`` to the box), ``safe_tanh`` (TorchRL's
                       ``TanhNormal`` mode: ``tanh`` clamped to ``±(1 - 1e-6)``)
``box``                optional ``{low, high}`` ``(n_L,)``: the SB3 action box of ``clip``
                       and ``tanh`` (default ``[-1, 1]``), float32
``outputs``            optional: keep the first ``outputs`` of the ``n_L`` outputs (the
                       mean half of a Gaussian's parameters); computed with the whole
                       last layer, as the libraries do, so that the numbers are theirs
``affine``             optional ``{loc, scale}`` ``(outputs,)``: ``a = loc + scale * squash(y)``
                       in float32 (TorchRL's map of ``[-1, 1]`` to the action bounds)
``normalizer``         optional observation statistics applied before the network:
                       ``clip((x - mean) / sqrt(var + epsilon), -clip, clip)`` (SB3's
                       ``VecNormalize``), float64, then cast to float32
tensors                ``layers.{k}.weight`` ``(n_{k+1}, n_k)``, ``layers.{k}.bias``
                       ``(n_{k+1},)``, float32, ``k = 0..L-1``
=====================  ==============================================================

The forward pass is the torch ``Sequential`` of ``Linear`` and activation
modules that SB3, BenchMARL and RLlib build for their default MLP policies, so a
converted network gives the same deterministic actions as the library's own
``predict`` (SB3: bit for bit; see ``tests/test_learned.py``).

Exporters from the libraries' in-memory objects (:func:`from_sb3`,
:func:`from_torch_sequential`) are used by the training scripts; a shipped
folder written in an older format is converted once by
``baselines/convert_models.py``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

__all__ = ["WEIGHTS_FILE", "NetworkSpec", "save_weights", "load_weights", "build_mlp", "mlp_predict",
           "from_sb3", "from_rllib_ppo", "from_torch_sequential", "SAFE_HINT"]

#: the weights file of a model folder (safetensors).
WEIGHTS_FILE = "weights.safetensors"
ACTIVATIONS = ("tanh", "relu", "elu")
SQUASHES = ("none", "clip", "tanh", "safe_tanh")
SAFE_HINT = ('reading a model folder\'s weights needs torch and safetensors (the "rl" extra): '
             'pip install "rise-formation-env[rl]"')


@dataclass(frozen=True)
class NetworkSpec:
    """The ``network`` entry of ``meta.json``: the MLP's architecture and input normaliser.

    Attributes:
        sizes: ``(n_0, ..., n_L)``, ``L >= 1`` layer widths (input first, output last).
        activation: hidden-layer activation, one of :data:`ACTIVATIONS`.
        squash: output map, one of :data:`SQUASHES`.
        weights: the safetensors file in the folder (:data:`WEIGHTS_FILE`).
        normalizer: ``None`` or ``{mean: [n_0], var: [n_0], clip, epsilon}``.
        input_layout: ``((field, size), ...)`` of the network input (what the
            observation transform produces), checked on loading; empty: not recorded.
        box: ``None`` (``[-1, 1]``) or ``{low: [A], high: [A]}``, the box of ``clip``/``tanh``.
        outputs: ``None`` (all ``n_L``) or the number of leading outputs that are the action.
        affine: ``None`` or ``{loc: [A], scale: [A]}`` applied after ``squash`` (``A``: the action size).
        source: what the network was exported from (``"sb3/ppo"``, ``"benchmarl/mappo"`` ...).
    """

    sizes: tuple[int, ...]
    activation: str = "tanh"
    squash: str = "none"
    weights: str = WEIGHTS_FILE
    normalizer: Mapping[str, Any] | None = None
    input_layout: tuple[tuple[str, int], ...] = ()
    outputs: int | None = None
    affine: Mapping[str, Any] | None = None
    box: Mapping[str, Any] | None = None
    source: str = ""

    def __post_init__(self) -> None:
        sizes = tuple(self.sizes) if isinstance(self.sizes, (list, tuple)) else ()
        if len(sizes) < 2 or any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in sizes):
            raise ValueError(f"meta.json: network.sizes: at least two integers >= 1, got {self.sizes!r}")
        object.__setattr__(self, "sizes", sizes)
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"meta.json: network.activation: one of {list(ACTIVATIONS)}, got {self.activation!r}")
        if self.squash not in SQUASHES:
            raise ValueError(f"meta.json: network.squash: one of {list(SQUASHES)}, got {self.squash!r}")
        if not isinstance(self.weights, str) or not self.weights or os.path.basename(self.weights) != self.weights \
                or not self.weights.endswith(".safetensors"):
            raise ValueError(f"meta.json: network.weights: a file name ending in .safetensors in the model folder, "
                             f"got {self.weights!r}")
        object.__setattr__(self, "input_layout", tuple((str(n), int(s)) for n, s in self.input_layout))
        if self.input_layout and sum(s for _, s in self.input_layout) != sizes[0]:
            raise ValueError(f"meta.json: network.input_layout: {sum(s for _, s in self.input_layout)} values, "
                             f"network.sizes[0] is {sizes[0]}")
        if self.normalizer is not None:
            n = dict(self.normalizer)
            if sorted(n) != ["clip", "epsilon", "mean", "var"]:
                raise ValueError(f"meta.json: network.normalizer: keys clip, epsilon, mean, var; got {sorted(n)}")
            mean, var = np.asarray(n["mean"], np.float64), np.asarray(n["var"], np.float64)
            if mean.shape != (sizes[0],) or var.shape != (sizes[0],) or not np.all(np.isfinite(mean)) \
                    or not np.all(np.isfinite(var)) or np.any(var < 0):
                raise ValueError(f"meta.json: network.normalizer: mean and var of {sizes[0]} finite numbers "
                                 "(var >= 0)")
            if not float(n["clip"]) > 0 or not float(n["epsilon"]) >= 0:
                raise ValueError("meta.json: network.normalizer: clip > 0 and epsilon >= 0")
            object.__setattr__(self, "normalizer", {"mean": [float(x) for x in mean], "var": [float(x) for x in var],
                                                    "clip": float(n["clip"]), "epsilon": float(n["epsilon"])})

        if self.outputs is not None and (isinstance(self.outputs, bool) or not isinstance(self.outputs, int)
                                         or not 1 <= self.outputs <= sizes[-1]):
            raise ValueError(f"meta.json: network.outputs: null or an integer in [1, {sizes[-1]}], got "
                             f"{self.outputs!r}")
        A = self.outputs or sizes[-1]
        if self.affine is not None:
            a = dict(self.affine)
            loc, scale = (np.asarray(a.get(k, ()), np.float64) for k in ("loc", "scale"))
            if sorted(a) != ["loc", "scale"] or loc.shape != (A,) or scale.shape != (A,) \
                    or not np.all(np.isfinite(loc)) or not np.all(np.isfinite(scale)):
                raise ValueError(f"meta.json: network.affine: {{loc, scale}} of {A} finite numbers each, "
                                 f"got {self.affine!r}")
            object.__setattr__(self, "affine", {"loc": [float(x) for x in loc], "scale": [float(x) for x in scale]})
        if self.box is not None:
            b = dict(self.box)
            lo, hi = (np.asarray(b.get(k, ()), np.float64) for k in ("low", "high"))
            if sorted(b) != ["high", "low"] or lo.shape != (A,) or hi.shape != (A,) or not np.all(np.isfinite(lo)) \
                    or not np.all(np.isfinite(hi)) or np.any(hi <= lo):
                raise ValueError(f"meta.json: network.box: {{low, high}} of {A} finite numbers each, high > low; "
                                 f"got {self.box!r}")
            object.__setattr__(self, "box", {"low": [float(x) for x in lo], "high": [float(x) for x in hi]})

    @property
    def input_dim(self) -> int:
        return self.sizes[0]

    @property
    def output_dim(self) -> int:
        """The action size: ``outputs`` or the last layer's width."""
        return self.outputs or self.sizes[-1]

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]:
        """Name -> shape of every tensor the weights file must hold (and nothing else)."""
        out = {}
        for k, (n_in, n_out) in enumerate(zip(self.sizes[:-1], self.sizes[1:])):
            out[f"layers.{k}.weight"] = (n_out, n_in)
            out[f"layers.{k}.bias"] = (n_out,)
        return out

    def to_dict(self) -> dict:
        return {"sizes": list(self.sizes), "activation": self.activation, "squash": self.squash,
                "weights": self.weights, "normalizer": None if self.normalizer is None else dict(self.normalizer),
                "input_layout": [list(x) for x in self.input_layout],
                "outputs": self.outputs, "affine": None if self.affine is None else dict(self.affine),
                "box": None if self.box is None else dict(self.box), "source": self.source}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "NetworkSpec":
        if not isinstance(d, Mapping):
            raise ValueError(f"meta.json: network: an object, got {d!r}")
        names = {"sizes", "activation", "squash", "weights", "normalizer", "input_layout", "outputs", "affine",
                 "box", "source"}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"meta.json: network: unknown keys {unknown}; allowed: {sorted(names)}")
        if "sizes" not in d:
            raise ValueError("meta.json: network: missing key 'sizes'")
        return cls(**dict(d))

    def normalize(self, x: np.ndarray) -> np.ndarray:
        """``(..., n_0)`` float64 -> normalised (identity without a normaliser)."""
        if self.normalizer is None:
            return x
        n = self.normalizer
        return np.clip((x - np.asarray(n["mean"])) / np.sqrt(np.asarray(n["var"]) + n["epsilon"]),
                       -n["clip"], n["clip"])


def _torch():
    try:
        import torch
    except ImportError:
        raise ImportError(SAFE_HINT) from None
    return torch


def save_weights(path: str | os.PathLike, spec: NetworkSpec, tensors: Mapping[str, Any],
                 metadata: Mapping[str, str] | None = None) -> str:
    """Write ``tensors`` (the names of :meth:`NetworkSpec.tensor_shapes`, float32) as safetensors."""
    try:
        from safetensors.numpy import save_file
    except ImportError:
        raise ImportError(SAFE_HINT) from None
    want = spec.tensor_shapes()
    arrays = {}
    for name, t in tensors.items():
        a = t.detach().cpu().numpy() if hasattr(t, "detach") else np.asarray(t)
        arrays[name] = np.ascontiguousarray(a, dtype=np.float32)
    _check_tensors(os.fspath(path), want, {k: v.shape for k, v in arrays.items()})
    save_file(arrays, os.fspath(path), metadata=dict(metadata or {"format": "rise-formation-mlp/1"}))
    return os.fspath(path)


def _check_tensors(path: str, want: Mapping[str, tuple], got: Mapping[str, tuple]) -> None:
    missing, extra = sorted(set(want) - set(got)), sorted(set(got) - set(want))
    if missing or extra:
        raise ValueError(f"{path}: tensors {sorted(got)} do not match network.sizes (missing {missing}, "
                         f"unexpected {extra})")
    for k in want:
        if tuple(got[k]) != tuple(want[k]):
            raise ValueError(f"{path}: tensor {k!r} has shape {tuple(got[k])}, network.sizes say {want[k]}")


def load_weights(path: str | os.PathLike, spec: NetworkSpec) -> dict[str, Any]:
    """The float32 torch tensors of a safetensors file, checked against ``spec`` (names and shapes).

    Raises ``ValueError`` (wrong tensors), ``OSError``/``safetensors`` errors (unreadable file)."""
    torch = _torch()
    try:
        from safetensors.torch import load_file
    except ImportError:
        raise ImportError(SAFE_HINT) from None
    tensors = load_file(os.fspath(path), device="cpu")
    _check_tensors(os.fspath(path), spec.tensor_shapes(), {k: tuple(v.shape) for k, v in tensors.items()})
    for k, v in tensors.items():
        if v.dtype != torch.float32:
            raise ValueError(f"{path}: tensor {k!r} is {v.dtype}, float32 expected")
    return tensors


def build_mlp(spec: NetworkSpec, tensors: Mapping[str, Any] | None = None) -> Any:
    """``torch.nn.Sequential``: ``Linear``, activation, ..., ``Linear`` of ``spec.sizes`` (eval mode),
    with ``tensors`` (``layers.{k}.weight/bias``) loaded when given."""
    torch = _torch()
    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[spec.activation]
    mods: list = []
    L = len(spec.sizes) - 1
    for k, (n_in, n_out) in enumerate(zip(spec.sizes[:-1], spec.sizes[1:])):
        mods.append(torch.nn.Linear(n_in, n_out))
        if k < L - 1:
            mods.append(act())
    net = torch.nn.Sequential(*mods)
    if tensors is not None:
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        with torch.no_grad():
            for k, lin in enumerate(linears):
                lin.weight.copy_(tensors[f"layers.{k}.weight"])
                lin.bias.copy_(tensors[f"layers.{k}.bias"])
    net.eval()
    return net


def mlp_predict(spec: NetworkSpec, net: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``(B, n_0)`` float32 (already normalised) -> ``(B, n_L)`` float32: the network and ``spec.squash``.

    ``clip``: ``np.clip(y, low, high)`` as SB3's ``predict`` clips a Gaussian policy's mean to its
    ``Box`` action space (``spec.box``, default ``[-1, 1]``); ``tanh``: ``tanh(y)`` then SB3's
    ``unscale_action`` ``low + 0.5 (a + 1)(high - low)`` in float32 (SAC)."""
    torch = _torch()
    lo, hi = np.full(spec.output_dim, -1.0, np.float32), np.full(spec.output_dim, 1.0, np.float32)
    if spec.box is not None:
        lo, hi = np.asarray(spec.box["low"], np.float32), np.asarray(spec.box["high"], np.float32)
    lim = 1.0 - torch.finfo(torch.float32).resolution
    aff = None if spec.affine is None else (torch.tensor(spec.affine["loc"], dtype=torch.float32),
                                           torch.tensor(spec.affine["scale"], dtype=torch.float32))

    def predict(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            y = net(torch.as_tensor(np.ascontiguousarray(x, dtype=np.float32)))
            if spec.outputs is not None:
                y = y[..., :spec.outputs]
            if spec.squash == "tanh":
                y = torch.tanh(y)
            elif spec.squash == "safe_tanh":
                y = y.tanh().clamp(-lim, lim)
            if aff is not None:
                y = aff[0] + aff[1] * y
        y = y.numpy()
        if spec.squash == "clip":
            y = np.clip(y, lo, hi)
        elif spec.squash == "tanh":
            y = lo + (0.5 * (y + 1.0) * (hi - lo))
        return y

    return predict


def _sequential_layers(seq: Any, where: str) -> tuple[list[Any], str | None]:
    """The ``Linear`` layers of an alternating ``Linear, activation, ..., Linear[, activation]`` torch
    ``Sequential`` and the (single) activation name; anything else is a ``ValueError`` naming ``where``."""
    torch = _torch()
    names = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu", torch.nn.ELU: "elu"}
    linears, acts = [], []
    for m in seq:
        if isinstance(m, torch.nn.Linear):
            if len(linears) > len(acts):
                raise ValueError(f"{where}: two Linear layers without an activation between them")
            linears.append(m)
        elif type(m) in names:
            if len(acts) >= len(linears):
                raise ValueError(f"{where}: an activation without a Linear layer before it")
            if type(m) is torch.nn.ELU and getattr(m, "alpha", 1.0) != 1.0:
                raise ValueError(f"{where}: ELU(alpha={m.alpha}) (only alpha 1 is stored)")
            acts.append(names[type(m)])
        elif isinstance(m, (torch.nn.Identity, torch.nn.Flatten)):
            continue
        else:
            raise ValueError(f"{where}: layer {type(m).__name__} is not a Linear layer or a tanh/relu/elu "
                             "activation (only plain MLPs are stored)")
    if len(set(acts)) > 1:
        raise ValueError(f"{where}: mixed activations {sorted(set(acts))}")
    return linears, (acts[0] if acts else None)


def from_torch_sequential(hidden: Any, head: Any | None = None, where: str = "network"
                          ) -> tuple[list[int], str, dict[str, Any]]:
    """``(sizes, activation, tensors)`` of ``head(hidden(x))`` for torch modules made of ``Linear`` layers and
    one kind of activation (``hidden`` ending in an activation when ``head`` is given). """
    lin, act = _sequential_layers(list(hidden), where)
    if head is not None:
        lin2, act2 = _sequential_layers([head] if not hasattr(head, "__iter__") else list(head), where)
        if act2 is not None or len(lin2) != 1:
            raise ValueError(f"{where}: the output head is not a single Linear layer")
        lin = lin + lin2
    if not lin:
        raise ValueError(f"{where}: no Linear layer")
    tensors = {}
    sizes = [int(lin[0].in_features)]
    for k, m in enumerate(lin):
        if int(m.in_features) != sizes[-1]:
            raise ValueError(f"{where}: layer {k} takes {m.in_features} inputs after a layer of {sizes[-1]} outputs")
        w, b = m.weight.detach().clone(), (m.bias.detach().clone() if m.bias is not None else None)
        if b is None:
            raise ValueError(f"{where}: layer {k} has no bias")
        tensors[f"layers.{k}.weight"], tensors[f"layers.{k}.bias"] = w, b
        sizes.append(int(w.shape[0]))
    return sizes, act or "tanh", tensors


def from_sb3(model: Any) -> tuple[NetworkSpec, dict[str, Any]]:
    """The deterministic actor of an SB3 ``PPO``/``A2C`` (``MlpPolicy``, Gaussian) or ``SAC`` model.

    PPO/A2C: ``action_net(mlp_extractor.policy_net(x))``, clipped to the ``Box`` action
    space; SAC: ``tanh(actor.mu(actor.latent_pi(x)))`` mapped to the box. Refused
    (``ValueError``): gSDE, non-flatten feature extractors, image inputs, non-``Box`` actions.
    """
    from gymnasium import spaces

    pol = model.policy
    name = type(model).__name__.lower()
    space = model.action_space
    if not isinstance(space, spaces.Box) or len(space.shape) != 1 or not np.all(np.isfinite(space.low)) \
            or not np.all(np.isfinite(space.high)):
        raise ValueError(f"{name}: only a bounded, flat Box action space is stored, got {space}")
    unit = bool(np.all(space.low == -1) and np.all(space.high == 1))
    box = None if unit else {"low": space.low.tolist(), "high": space.high.tolist()}
    if getattr(model, "use_sde", False):
        raise ValueError(f"{name}: gSDE policies are not stored")
    obs_space = model.observation_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ValueError(f"{name}: only flat Box observations are stored, got {obs_space}")
    if name == "sac":
        actor = pol.actor
        _check_flatten(actor.features_extractor, name)
        sizes, act, tensors = from_torch_sequential(actor.latent_pi, actor.mu, where=f"{name} actor")
        squash = "tanh"
    elif hasattr(pol, "mlp_extractor") and hasattr(pol, "action_net"):
        from stable_baselines3.common.distributions import DiagGaussianDistribution

        if not isinstance(pol.action_dist, DiagGaussianDistribution):
            raise ValueError(f"{name}: action distribution {type(pol.action_dist).__name__} is not stored")
        _check_flatten(pol.pi_features_extractor, name)
        sizes, act, tensors = from_torch_sequential(pol.mlp_extractor.policy_net, pol.action_net,
                                                    where=f"{name} policy")
        squash = "clip"
    else:
        raise ValueError(f"{name}: not an SB3 actor-critic or SAC policy")
    if sizes[0] != obs_space.shape[0] or sizes[-1] != space.shape[0]:
        raise ValueError(f"{name}: network {sizes} does not map {obs_space.shape[0]} observations to "
                         f"{space.shape[0]} actions")
    return NetworkSpec(tuple(sizes), act, squash, box=box, source=f"sb3/{name}"), tensors


def _check_flatten(extractor: Any, name: str) -> None:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    if type(extractor) is not FlattenExtractor:
        raise ValueError(f"{name}: feature extractor {type(extractor).__name__} is not stored (FlattenExtractor only)")


def from_rllib_ppo(module: Any) -> tuple[NetworkSpec, dict[str, Any]]:
    """The deterministic actor of RLlib's default PPO torch RLModule (new API stack): the mean half of
    ``pi(actor_encoder(x))`` (``TorchDiagGaussian``'s ``to_deterministic``), no squash."""
    enc = getattr(module, "encoder", None)
    actor = getattr(enc, "actor_encoder", None)
    if actor is None or not hasattr(module, "pi"):
        raise ValueError(f"{type(module).__name__}: not RLlib's default PPO module with separate actor and critic "
                         "encoders (vf_share_layers: False)")
    dist = module.get_inference_action_dist_cls().__name__
    if dist != "TorchDiagGaussian":
        raise ValueError(f"{type(module).__name__}: inference distribution {dist} is not stored (TorchDiagGaussian)")
    head = list(module.pi.net.mlp)
    n_out = int([m for m in head if hasattr(m, "out_features")][-1].out_features)
    sizes, act, tensors = from_torch_sequential(list(actor.net.mlp), head[0] if len(head) == 1 else head,
                                                where="rllib module")
    return NetworkSpec(tuple(sizes), act, "none", outputs=n_out // 2, source="rllib/ppo"), tensors


def spec_json(spec: NetworkSpec) -> str:
    """``spec`` as the JSON ``meta.json`` holds (for messages and tests)."""
    return json.dumps(spec.to_dict(), indent=2)
