"""A trained BenchMARL/TorchRL actor as a benchmark policy (model-folder kind ``"benchmarl"``).

The model folder (:mod:`rise_formation_env.learned`) holds ``meta.json`` and
``policy.pt``: the actor module BenchMARL trained (``experiment.policy``,
saved with ``torch.save``), reading ``("agents", "observation")`` ``(..., A, 24)``
and writing ``("agents", "action")`` ``(..., A, 2)``. It acts with TorchRL's
deterministic exploration type (the mode BenchMARL evaluates with). Loading
unpickles the module (``torch.load(weights_only=False)``): open only model
folders you trust. Needs the extra: ``pip install "rise-formation-env[benchmarl]"``.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from .model_folders import LearnedPolicy, ModelFileError, ModelMeta, observation_transform

__all__ = ["TorchRLActorPolicy", "build_benchmarl_policy", "save_actor", "POLICY_FILE"]

#: file name of the pickled actor in a model folder.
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


def save_actor(actor: Any, folder: str) -> str:
    """``torch.save`` the actor module into ``folder/policy.pt``; returns the path."""
    torch = _imports()[0]
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, POLICY_FILE)
    torch.save(actor, path)
    return path


def build_benchmarl_policy(folder: str, meta: ModelMeta, env: Any) -> TorchRLActorPolicy:
    """The policy of a ``"benchmarl"`` model folder (``POLICY_BUILDERS["benchmarl"]``)."""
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
