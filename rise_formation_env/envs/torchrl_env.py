"""TorchRL faces of the formation: a batched ``EnvBase`` over ``vector.make``, and the ParallelEnv wrapped.

=======================  ===================================================================
Import                   ``from rise_formation_env.envs.torchrl_env import FormationTorchRLEnv``
                         (needs the extra: ``pip install "rise-formation-env[torchrl]"``)
Batched env              ``FormationTorchRLEnv(scenario, num_envs)``: ``batch_size=[num_envs]``,
                         ``num_envs`` formations stepped in one kernel call
                         (:class:`~rise_formation_env.envs.vector.FormationVectorEnv`), like VMAS's
                         TorchRL env
Group                    one group ``"agents"`` (the controlled robots, root first) with a
                         leading agent dim: ``("agents", "observation")`` ``(E, A, 24)``,
                         ``("agents", "action")`` ``(E, A, 2)``, ``("agents", "reward")``
                         ``(E, A, 1)``, ``("agents", "info", key)`` ``(E, A, ...)``
Root keys                ``done``/``terminated``/``truncated`` ``(E, 1)`` (all agents end
                         together), ``state`` ``(E, 5 N + 4)``
Single env               ``pettingzoo_wrapper(scenario)``: TorchRL's ``PettingZooWrapper`` over
                         ``parallel_env(scenario, info_mode="numeric")``
=======================  ===================================================================

Infos are the numeric infos (:mod:`rise_formation_env.envs.numeric_infos`); the
per-environment ones (``t``, ``diverged``, ``divergence_cause``,
``divergence_time``) are repeated for each agent, as the ParallelEnv does.

**Seeding.** ``set_seed(s)`` resets every formation at once, formation ``k``
with seed ``s + k``; later resets (``env.reset()``, the partial resets of
``rollout``/collectors through ``"_reset"``) continue each formation's own
key sequence. Formation ``k`` thus runs the trajectory of
``PettingZooWrapper(env=parallel_env(scenario, info_mode="numeric"))``
seeded with ``s + k``, bit for bit in ``float64``
(``tests/test_torchrl.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

_EXTRA_HINT = 'pip install "rise-formation-env[torchrl]"'

try:
    import torch
    from tensordict import TensorDict, TensorDictBase
    from torchrl.data import Bounded, Categorical, Composite, Unbounded
    from torchrl.envs import EnvBase
    from torchrl.envs.transforms import Transform
except ImportError as exc:  # pragma: no cover - exercised without the extra
    raise ImportError(f"rise_formation_env.envs.torchrl_env needs torchrl and tensordict: {_EXTRA_HINT} ({exc})") from None

from .numeric_infos import INFO_DTYPES
from .observations import observation_transform
from .vector import AGENT_INFO_KEYS, ENV_INFO_KEYS, FormationVectorEnv

__all__ = ["FormationTorchRLEnv", "ObservationRunningNorm", "make", "pettingzoo_wrapper", "GROUP"]

#: Name of the one agent group.
GROUP = "agents"
_INFO_SHAPES = {"ref_error": (3,), "pose": (3,), "velocity": (2,), "tau": (2,)}


class FormationTorchRLEnv(EnvBase):
    """``num_envs`` formations as one TorchRL env, ``batch_size=[num_envs]`` (see the module docstring).

    Args:
        scenario: name, path, mapping or ``ScenarioConfig`` (as for ``parallel_env``).
        num_envs: batch size ``E`` >= 1.
        dtype: dtype of observations, ``state`` and float infos (``torch.float32``
            default, what torch models take; ``torch.float64`` for exact comparisons).
        backend: ``"numba"``/``"numpy"``/``None``, as for ``vector.make``.
        device: torch device of the returned tensors (the simulation runs on the CPU).
        observation: ``"raw"`` (default: the env's ``(E, A, 24)`` observation) or a name of
            :mod:`rise_formation_env.envs.observations`: ``"features"``
            (:func:`rise_formation_env.learning.features.formation_features` of it, ``(E, A, 27)``:
            rotation-invariant, O(1)-scaled; what a model folder with ``"observation": "features"`` reads).
        **overrides: config overrides (``max_cycles``, ``noise``, dotted names...);
            ``info_mode`` is always ``"numeric"``.
    """

    batch_locked = True

    def __init__(self, scenario: Any = "rl_followers", num_envs: int = 1, *, dtype: torch.dtype = torch.float32,
                 backend: str | None = None, device: Any = "cpu", observation: str = "raw",
                 **overrides: Any):
        if overrides.get("info_mode", "numeric") != "numeric":
            raise ValueError(f"info_mode: the TorchRL env reads numeric infos only, got {overrides['info_mode']!r}")
        overrides["info_mode"] = "numeric"
        self.venv = FormationVectorEnv(scenario, num_envs=num_envs, backend=backend, autoreset_mode="disabled",
                                       **overrides)
        E, A = self.venv.num_envs, self.venv.n_agents
        super().__init__(device=device, batch_size=torch.Size([E]))
        self.num_envs, self.n_agents = E, A
        self.agents: list[str] = list(self.venv.possible_agents)
        self.group_map: dict[str, list[str]] = {GROUP: list(self.agents)}
        self.config = self.venv.config
        self._dtype = dtype
        self._ever_reset = False
        self.observation = observation
        made = observation_transform(observation, self.venv.config)
        self._features, obs_dim = made if made is not None else (None, self.venv.single_observation_space.shape[0])
        dev = self.device
        info = {}
        for k in AGENT_INFO_KEYS + ENV_INFO_KEYS:
            dt = dtype if INFO_DTYPES[k].kind == "f" else torch.int8
            info[k] = Unbounded(shape=(E, A, *_INFO_SHAPES.get(k, ())), dtype=dt, device=dev)
        self.full_observation_spec = Composite(
            {
                GROUP: Composite(
                    {"observation": Unbounded(shape=(E, A, obs_dim), dtype=dtype,
                                              device=dev),
                     "info": Composite(info, shape=(E, A), device=dev)},
                    shape=(E, A), device=dev),
                "state": Unbounded(shape=(E, self.venv.core.state_dim), dtype=dtype, device=dev),
            },
            shape=(E,), device=dev)
        hi = torch.as_tensor(self.venv.single_action_space.high, dtype=torch.float32)
        self.full_action_spec = Composite(
            {GROUP: Composite({"action": Bounded(low=(-hi).expand(E, A, 2), high=hi.expand(E, A, 2), shape=(E, A, 2),
                                                 dtype=torch.float32, device=dev)},
                              shape=(E, A), device=dev)},
            shape=(E,), device=dev)
        self.full_reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(E, A, 1), dtype=torch.float32, device=dev)},
                              shape=(E, A), device=dev)},
            shape=(E,), device=dev)
        self.full_done_spec = Composite(
            {k: Categorical(n=2, shape=(E, 1), dtype=torch.bool, device=dev) for k in ("done", "terminated",
                                                                                         "truncated")},
            shape=(E,), device=dev)

    # -- conversion -------------------------------------------------------------
    def _tensor(self, x: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        return torch.tensor(x, dtype=dtype, device=self.device)  # always a copy (never the core's buffer)

    def _group_td(self, obs: np.ndarray, infos: dict) -> TensorDict:
        E, A = self.num_envs, self.n_agents
        info = {}
        for k in AGENT_INFO_KEYS + ENV_INFO_KEYS:
            v = infos[k]
            if k in ENV_INFO_KEYS:
                v = np.broadcast_to(v[:, None], (E, A))
            info[k] = self._tensor(v, self._dtype if INFO_DTYPES[k].kind == "f" else torch.int8)
        if self._features is not None:
            obs = self._features(obs)
        return TensorDict({"observation": self._tensor(obs, self._dtype),
                           "info": TensorDict(info, batch_size=(E, A), device=self.device)},
                          batch_size=(E, A), device=self.device)

    def _out(self, obs: np.ndarray, infos: dict, term: np.ndarray, trunc: np.ndarray) -> TensorDict:
        term_t = self._tensor(term.reshape(-1, 1), torch.bool)
        trunc_t = self._tensor(trunc.reshape(-1, 1), torch.bool)
        return TensorDict({GROUP: self._group_td(obs, infos), "state": self._tensor(self.venv.state(), self._dtype),
                           "terminated": term_t, "truncated": trunc_t, "done": term_t | trunc_t},
                          batch_size=self.batch_size, device=self.device)

    # -- EnvBase ----------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.num_envs).cpu().numpy().astype(bool)
        if mask is None or mask.all() or not self._ever_reset:
            obs, infos = self.venv.reset(seed=kwargs.get("seed"))
        else:
            obs, infos = self.venv.reset(options={"reset_mask": mask})
        self._ever_reset = True
        z = np.zeros(self.num_envs, bool)
        return self._out(obs, infos, z, z)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        act = tensordict.get((GROUP, "action")).detach().cpu().numpy()
        obs, rew, term, trunc, infos = self.venv.step(act)
        out = self._out(obs, infos, term[:, 0], trunc[:, 0])
        out.set((GROUP, "reward"), self._tensor(rew[..., None], torch.float32))
        return out

    def _set_seed(self, seed: int | None) -> None:
        # as TorchRL's PettingZooWrapper: a seeded reset now, formation k gets seed + k
        self.venv.reset(seed=seed)
        self._ever_reset = True


class ObservationRunningNorm(Transform):
    """Observation normalisation with running statistics, as SB3's ``VecNormalize`` does it.

    ``x -> clip((x - mean) / sqrt(var + epsilon), -clip, clip)`` on ``in_key``
    ``(..., F)``, one ``(F,)`` mean and variance shared by every leading index
    (formations, agents: a parameter-shared policy sees one input scale). While
    not :meth:`freeze`-d, each observation the env returns (reset and step)
    first updates the statistics (Chan et al.'s parallel mean/variance update,
    in ``float64``; a partial reset counts only the formations it resets).
    :meth:`stats` gives them in the form of a model folder's
    ``network.normalizer`` (:class:`rise_formation_env.learning.networks.NetworkSpec`),
    which :class:`rise_formation_env.learning.model_folders.ObservationNormalizer`
    applies with the same formula at evaluation.

    Args:
        dim: ``F``, the last axis of the observation.
        in_key: the normalised key (default ``("agents", "observation")``).
        clip: bound of the normalised value, > 0 (SB3's default 10).
        epsilon: added to the variance, >= 0 (SB3's default 1e-8).
    """

    def __init__(self, dim: int, in_key: Any = (GROUP, "observation"), clip: float = 10.0, epsilon: float = 1e-8):
        if not (clip > 0) or not (epsilon >= 0):
            raise ValueError(f"ObservationRunningNorm: clip > 0 and epsilon >= 0, got clip={clip!r}, "
                             f"epsilon={epsilon!r}")
        super().__init__(in_keys=[in_key], out_keys=[in_key])
        self.clip, self.epsilon, self.frozen = float(clip), float(epsilon), False
        self.register_buffer("mean", torch.zeros(int(dim), dtype=torch.float64))
        self.register_buffer("var", torch.ones(int(dim), dtype=torch.float64))
        self.register_buffer("count", torch.tensor(1e-4, dtype=torch.float64))  # SB3's RunningMeanStd start

    def freeze(self) -> "ObservationRunningNorm":
        """Stop updating the statistics (normalisation continues)."""
        self.frozen = True
        return self

    def unfreeze(self) -> "ObservationRunningNorm":
        self.frozen = False
        return self

    def update(self, x: torch.Tensor) -> None:
        """Fold ``x`` ``(..., F)`` into the running mean and variance."""
        x = x.detach().reshape(-1, self.mean.shape[0]).to(torch.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(0), x.var(0, unbiased=False)
        tot = self.count + n
        delta = b_mean - self.mean
        m2 = self.var * self.count + b_var * n + delta.square() * self.count * n / tot
        self.mean.copy_(self.mean + delta * n / tot)
        self.var.copy_(m2 / tot)
        self.count.copy_(tot)

    def _normalise(self, x: torch.Tensor) -> torch.Tensor:
        y = (x.to(torch.float64) - self.mean) / torch.sqrt(self.var + self.epsilon)
        return y.clamp(-self.clip, self.clip).to(x.dtype)

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return self._normalise(obs)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        key = self.in_keys[0]
        x = next_tensordict.get(key)
        if not self.frozen:
            self.update(x)
        next_tensordict.set(key, self._normalise(x))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        key = self.in_keys[0]
        x = tensordict_reset.get(key)
        if not self.frozen:
            mask = None if tensordict is None else tensordict.get("_reset", None)
            self.update(x if mask is None else x[mask.reshape(-1).to(torch.bool)])
        tensordict_reset.set(key, self._normalise(x))
        return tensordict_reset

    def stats(self) -> dict:
        """``{"mean": [F], "var": [F], "clip", "epsilon"}``: a model folder's ``network.normalizer``."""
        return {"mean": [float(v) for v in self.mean], "var": [float(v) for v in self.var],
                "clip": self.clip, "epsilon": self.epsilon}


def make(scenario: Any = "rl_followers", num_envs: int = 1, **kwargs: Any) -> FormationTorchRLEnv:
    """``FormationTorchRLEnv(scenario, num_envs, **kwargs)``."""
    return FormationTorchRLEnv(scenario, num_envs, **kwargs)


def pettingzoo_wrapper(scenario: Any = "rl_followers", *, group_map: Any = None, **overrides: Any):
    """TorchRL's ``PettingZooWrapper`` over ``parallel_env(scenario, info_mode="numeric", **overrides)``.

    Args:
        group_map: TorchRL's ``group_map`` (default: TorchRL's, one group per
            robot since the names share no prefix; ``MarlGroupMapType.ALL_IN_ONE_GROUP``
            gives one group ``"agents"``).
    """
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    from .parallel_env import parallel_env

    overrides["info_mode"] = "numeric"
    return PettingZooWrapper(env=parallel_env(scenario, **overrides), use_mask=False, group_map=group_map)
