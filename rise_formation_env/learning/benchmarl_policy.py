"""A trained BenchMARL/TorchRL actor as a benchmark policy (model-folder kind ``"benchmarl"``).

The model folder (:mod:`rise_formation_env.learning.model_folders`) holds ``meta.json`` and
``weights.safetensors``: :func:`export_actor` stores the actor BenchMARL trained
(``experiment.policy``: a shared-parameter ``MultiAgentMLP`` on each agent's
``("agents", "observation")``, a ``NormalParamExtractor`` and a ``TanhNormal``
over the action bounds) as its deterministic action, the mode BenchMARL evaluates
with: ``a = (high + low)/2 + (high - low)/2 * safe_tanh(loc)``, ``loc`` the first
half of the MLP's output (:class:`rise_formation_env.learning.networks.NetworkSpec`,
``squash: safe_tanh`` with ``affine``). Evaluating such a folder needs torch and
safetensors only, not BenchMARL or TorchRL, and unpickles nothing.

Older folders hold ``policy.pt``, the whole module saved with ``torch.save``;
loading it unpickles (``torch.load(weights_only=False)``), so
:func:`rise_formation_env.learning.model_folders.load_policy` opens it only with
``trust_model=True``, and it needs the extra ``pip install "rise-formation-env[benchmarl]"``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .model_folders import (POLICY_BUILDERS, LearnedPolicy, ModelFileError, ModelMeta, to_env_actions,
                            check_input_layout, load_network, observation_transform)

__all__ = ["TorchRLActorPolicy", "build_benchmarl_policy", "export_actor", "POLICY_FILE"]

#: file name of the pickled actor in a model folder of the older format.
POLICY_FILE = "policy.pt"
_EXTRA_HINT = 'pip install "rise-formation-env[benchmarl]"'


def _imports():
    try:
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type
    except ImportError as exc:
        raise ImportError(f"a 'benchmarl' model needs torch, tensordict and torchrl: {_EXTRA_HINT} ({exc})") from None
    return torch, TensorDict, ExplorationType, set_exploration_type


class TorchRLActorPolicy(LearnedPolicy):
    """A TorchRL actor over a group of ``n_agents`` agents as a policy with ``act``/``act_batch``.

    The actor maps ``(M, n_agents, D)`` observations to ``(M, n_agents, 2)``
    actions; rows of ``B`` observations (any number of agents) are padded to a
    multiple of ``n_agents``, which is exact for BenchMARL's decentralised
    actors with shared parameters (each agent's action depends on its own
    observation only; ``meta.extra["share_policy_params"]``).

    Args:
        actor: the TensorDict module.
        env: the env it acts in.
        n_agents: the actor's group size.
        group: the group name (``"agents"``).
        transform: raw observation -> network input.
    """

    variant = "benchmarl"

    def __init__(self, actor: Any, env: Any, n_agents: int, group: str = "agents", transform: Any = None):
        torch, TensorDict, ExplorationType, set_exploration_type = _imports()
        self.actor = actor
        self.n_agents = n_agents

        def predict(x: np.ndarray) -> np.ndarray:
            B, D = x.shape
            M = -(-B // n_agents)
            pad = np.zeros((M * n_agents, D), np.float32)
            pad[:B] = x
            td = TensorDict({(group, "observation"): torch.from_numpy(pad.reshape(M, n_agents, D))},
                            batch_size=[M])
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                out = actor(td)
            return out.get((group, "action")).reshape(M * n_agents, -1)[:B].numpy()

        super().__init__(predict, env, transform)


def export_actor(actor: Any) -> tuple[Any, dict[str, Any]]:
    """``(NetworkSpec, tensors)`` of a BenchMARL continuous actor (``experiment.policy``) for
    :func:`rise_formation_env.learning.model_folders.write_network`.

    Accepted: one ``benchmarl.models.mlp.Mlp`` whose ``MultiAgentMLP`` shares its parameters
    and is decentralised (each agent's action from its own observation), followed by a
    ``NormalParamExtractor`` and a ``TanhNormal`` (``tanh_loc`` off) with per-agent-identical
    bounds. Anything else raises ``ValueError`` naming what is not stored.
    """
    torch = _imports()[0]
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules.distributions import TanhNormal
    from torchrl.modules.models.multiagent import MultiAgentMLP

    from .networks import NetworkSpec, from_torch_sequential

    mlps = [m for m in actor.modules() if isinstance(m, MultiAgentMLP)]
    if len(mlps) != 1:
        raise ValueError(f"benchmarl actor: {len(mlps)} MultiAgentMLP modules, one expected")
    mlp = mlps[0]
    if not mlp.share_params or mlp.centralized:
        raise ValueError("benchmarl actor: only a shared-parameter, decentralised MLP is stored "
                         f"(share_params={mlp.share_params}, centralized={mlp.centralized})")
    if not any(isinstance(m, NormalParamExtractor) for m in actor.modules()):
        raise ValueError("benchmarl actor: no NormalParamExtractor (a continuous Gaussian actor expected)")
    probs = [m for m in actor.modules() if hasattr(m, "distribution_class")]
    if len(probs) != 1 or probs[0].distribution_class is not TanhNormal:
        raise ValueError("benchmarl actor: only a TanhNormal action distribution is stored")
    kw = dict(probs[0].distribution_kwargs)
    if kw.get("tanh_loc", False) or set(kw) - {"low", "high", "tanh_loc"}:
        raise ValueError(f"benchmarl actor: TanhNormal options {sorted(kw)} are not stored (low, high only)")
    low = torch.as_tensor(kw["low"], dtype=torch.float32).reshape(-1, kw["low"].shape[-1])
    high = torch.as_tensor(kw["high"], dtype=torch.float32).reshape(-1, kw["high"].shape[-1])
    if not (torch.equal(low, low[:1].expand_as(low)) and torch.equal(high, high[:1].expand_as(high))):
        raise ValueError("benchmarl actor: the agents' action bounds differ (one shared policy needs one box)")
    net = mlp._empty_net
    params = mlp.params
    layers = []
    for k, m in enumerate(net):
        if isinstance(m, torch.nn.Linear):
            lin = torch.nn.Linear(m.in_features, m.out_features)
            with torch.no_grad():
                lin.weight.copy_(params[str(k)]["weight"])
                lin.bias.copy_(params[str(k)]["bias"])
            layers.append(lin)
        else:
            layers.append(m)
    n_out = layers[-1].out_features
    sizes, act, tensors = from_torch_sequential(layers[:-1], layers[-1], where="benchmarl actor")
    loc = ((high[0] + low[0]) / 2).tolist()
    scale = ((high[0] - low[0]) / 2).tolist()
    spec = NetworkSpec(tuple(sizes), act, "safe_tanh", outputs=n_out // 2, affine={"loc": loc, "scale": scale},
                       source="benchmarl")
    return spec, tensors


def _normalised_actor(meta: ModelMeta, env: Any) -> ModelMeta:
    """On a normalised env, an actor whose ``affine`` is the symmetric physical box (``loc = 0``,
    ``scale = high``) acts in ``[-1, 1]`` without it: drop the affine rather than map twice."""
    import dataclasses

    from ..sim.action_map import for_env

    amap, aff = for_env(env), meta.network.affine
    if (not amap.normalized or aff is None or meta.extra.get("action_normalized") is not None
            or any(x != 0.0 for x in aff["loc"]) or list(aff["scale"]) != [float(x) for x in amap.high]):
        return meta
    return dataclasses.replace(meta, network=dataclasses.replace(meta.network, affine=None),
                               extra={**meta.extra, "action_normalized": True})


def build_benchmarl_policy(folder: str, meta: ModelMeta, env: Any) -> TorchRLActorPolicy:
    """The policy of a ``"benchmarl"`` model folder (``POLICY_BUILDERS["benchmarl"]``): ``meta.network``
    (weights only) or, in the older format, the pickled actor in ``policy.pt``."""
    if meta.network is not None:
        transform = observation_transform(env, meta)
        check_input_layout(meta, env, transform)
        meta = _normalised_actor(meta, env)
        predict, norm, net = load_network(folder, meta)
        pol = LearnedPolicy(to_env_actions(predict, meta, env), env, transform, norm)
        pol.variant = "benchmarl"
        pol.model = net
        return pol
    torch = _imports()[0]
    path = os.path.join(folder, POLICY_FILE)
    if not os.path.isfile(path):
        raise ModelFileError(f"{path}: missing")
    try:
        import benchmarl  # noqa: F401 - the pickled actor holds BenchMARL's model classes
    except ImportError as exc:
        raise ImportError(f"a 'benchmarl' model needs benchmarl: {_EXTRA_HINT} ({exc})") from None
    try:
        actor = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - unpickling raises many types for a bad file
        raise ModelFileError(f"{path}: cannot be loaded as a TorchRL actor ({type(exc).__name__}: {exc})") from None
    n_agents = int(meta.extra.get("n_agents", len(meta.agents)))
    group = str(meta.extra.get("group", "agents"))
    pol = TorchRLActorPolicy(actor, env, n_agents, group, observation_transform(env, meta))
    pol.model = actor
    return pol


POLICY_BUILDERS["benchmarl"] = build_benchmarl_policy  # kind "benchmarl" of load_policy
