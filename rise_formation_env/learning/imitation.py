"""Imitation of the reference controllers: expert rollouts, their Minari export, behaviour cloning.

=======================  ==================================================================
:func:`collect_expert`   run a reference controller (``controllers.make``) on a scenario in
                         the batched env, one episode per seed; record every controlled
                         agent's raw observations and the expert's commands
                         (:class:`Demonstrations`). Optional exploration noise on the
                         *executed* command (DART): the recorded label stays the expert's.
:func:`export_minari`    write the rollouts as a Minari dataset (one Minari episode per
                         (rollout, agent)); needs the ``demos`` extra
:func:`load_minari`      read it back with ``minari.load_dataset``
:class:`MLP`             the behaviour-cloning network (plain torch)
:func:`train_bc`         regress the expert's command (scaled to ``[-1, 1]``) on the
                         normalised network observation, mean squared error
=======================  ==================================================================

A behaviour-cloned model is a model folder of :mod:`rise_formation_env.learning.model_folders`
of kind ``"bc"``: ``weights.safetensors`` with the MLP's architecture and
observation normaliser in ``meta.json`` (``baselines/train_bc.py``; older folders:
``model.pt``, the ``state_dict`` of :func:`save_bc`, and ``normalizer.npz``);
:func:`rise_formation_env.learning.model_folders.load_policy` builds it.
Datasets are written only where the caller says (``out_dir``): Minari's
``MINARI_DATASETS_PATH`` is set to it for the call and restored afterwards.

Why plain torch and not the ``imitation`` library: ``imitation`` 1.0.1 (the latest)
pins ``gymnasium~=0.29`` and ``stable-baselines3~=2.2``, so installing it would
downgrade the package's ``gymnasium>=1.0`` (``pip install --dry-run imitation``
says so); the cloning here is one supervised regression and needs none of it.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

import numpy as np

__all__ = ["Demonstrations", "collect_expert", "export_minari", "load_minari", "MLP", "train_bc",
           "save_bc", "load_bc", "DEMOS_HINT"]

DEMOS_HINT = 'Minari datasets need the \'demos\' extra: pip install "rise-formation-env[demos]"'
_TORCH_HINT = 'behaviour cloning needs torch (the \'rl\' extra): pip install "rise-formation-env[rl]"'


@dataclass
class Demonstrations:
    """Expert rollouts, one per seed, every controlled agent.

    Shapes (``N`` rollouts, ``K`` agents, ``T`` = the longest rollout, ``D`` raw
    observation size); rows past ``lengths[n]`` are zero padding.

    Attributes:
        observations: ``(N, K, T + 1, D)`` raw observations (the last one after the last step).
        actions: ``(N, K, T, 2)`` executed commands.
        expert_actions: ``(N, K, T, 2)`` the expert's commands (the labels; equal to
            ``actions`` without exploration noise).
        rewards: ``(N, K, T)``; ``terminations``, ``truncations``: ``(N, K, T)`` bool.
        lengths: ``(N,)`` steps of each rollout.
        seeds: the reset seed of each rollout.
        agents: agent names (``K``); ``controller``, ``variant``, ``scenario``: the expert and where it ran.
        action_high: ``(2,)`` action bound.
    """

    observations: np.ndarray
    actions: np.ndarray
    expert_actions: np.ndarray
    rewards: np.ndarray
    terminations: np.ndarray
    truncations: np.ndarray
    lengths: np.ndarray
    seeds: list[int]
    agents: list[str]
    controller: str
    variant: str
    scenario: str
    action_high: np.ndarray

    def pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """All (observation, expert action) pairs: ``(M, D)``, ``(M, 2)``, ``M = K * sum(lengths)``."""
        X, Y = [], []
        for n, T in enumerate(self.lengths):
            X.append(self.observations[n, :, :T].reshape(-1, self.observations.shape[-1]))
            Y.append(self.expert_actions[n, :, :T].reshape(-1, 2))
        return np.concatenate(X), np.concatenate(Y)


def collect_expert(scenario: Any, controller: str = "nn_rise", variant: str = "stabilised_high_gain",
                   seeds: Sequence[int] = (0,), action_noise: Sequence[float] = (0.0, 0.0), noise_seed: int = 0,
                   **overrides: Any) -> Demonstrations:
    """Roll the expert out once per seed (all seeds at once in the batched env).

    Args:
        scenario: scenario name, path, mapping or config (its controlled agents are recorded).
        controller, variant: the expert, as for ``controllers.make``.
        seeds: reset seeds, one rollout each.
        action_noise: ``(σ_1, σ_2)`` in the action mode's physical units (``(σ_v, σ_ω)`` m/s,
            rad/s; torque mode ``(σ_τR, σ_τL)`` N m): Gaussian noise added to the executed
            command (DART exploration; clipped to the action space); the labels are the
            expert's own commands. ``(0, 0)``: the expert's rollouts exactly.
        noise_seed: seed of the noise generator.
        **overrides: env overrides (``max_cycles`` ...).
    """
    from .. import controllers
    from ..envs import vector

    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("seeds: at least one seed")
    sigma = np.asarray(action_noise, dtype=np.float64)
    if sigma.shape != (2,) or not np.all(np.isfinite(sigma)) or np.any(sigma < 0):
        raise ValueError(f"action_noise: two finite numbers >= 0, got {action_noise!r}")
    venv = vector.make(scenario, num_envs=len(seeds), **overrides)
    expert = controllers.make(controller, venv, variant=variant, physical_actions=True)  # labels in physical units
    E, K, D = venv.num_envs, venv.n_agents, venv.single_observation_space.shape[0]
    T = venv.config.sim.max_cycles
    high = venv.action_map.high  # the physical bound (the action space is [-1, 1] under action.normalize)
    obs_buf = np.zeros((E, K, T + 1, D))
    act = np.zeros((E, K, T, 2), np.float32)
    lab = np.zeros((E, K, T, 2), np.float32)
    rew = np.zeros((E, K, T), np.float32)
    term = np.zeros((E, K, T), bool)
    trunc = np.zeros((E, K, T), bool)
    lengths = np.zeros(E, np.int64)
    live = np.ones(E, bool)
    rng = np.random.default_rng(noise_seed)
    obs, _ = venv.reset(seed=seeds)
    expert.reset_batch(np.ones(E, bool), seeds, num_envs=E)
    obs_buf[:, :, 0] = obs
    t = 0
    while live.any() and t < T:
        u = expert.act_batch(obs)
        a = u
        if np.any(sigma > 0):
            a = np.clip(u + sigma * rng.standard_normal(u.shape), -high, high).astype(np.float32)
        obs, r, te, tr, info = venv.step(venv.action_map.from_physical(a))
        idx = np.flatnonzero(live)
        lab[idx, :, t], act[idx, :, t], rew[idx, :, t] = u[idx], a[idx], r[idx]
        term[idx, :, t], trunc[idx, :, t] = te[idx], tr[idx]
        done = te.any(axis=1) | tr.any(axis=1)
        final = info["final_obs"] if done.any() else None
        for e in idx:
            obs_buf[e, :, t + 1] = final[e] if done[e] else obs[e]
        lengths[idx] = t + 1
        live &= ~done
        t += 1
    venv.close()
    Tm = int(lengths.max())
    cfg = venv.config
    return Demonstrations(obs_buf[:, :, :Tm + 1], act[:, :, :Tm], lab[:, :, :Tm], rew[:, :, :Tm], term[:, :, :Tm],
                          trunc[:, :, :Tm], lengths, seeds, list(venv.agents), controller, variant, cfg.name, high)


@contextlib.contextmanager
def _datasets_path(out_dir: str | os.PathLike) -> Iterator[str]:
    """Point Minari's ``MINARI_DATASETS_PATH`` at ``out_dir`` for the duration (then restore it)."""
    out = os.path.abspath(os.fspath(out_dir))
    os.makedirs(out, exist_ok=True)
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = out
    try:
        yield out
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def _minari():
    try:
        import minari
    except ImportError:
        raise ImportError(DEMOS_HINT) from None
    return minari


def export_minari(demos: Demonstrations, out_dir: str | os.PathLike, dataset_id: str | None = None,
                  command: str = "") -> str:
    """Write ``demos`` as a Minari dataset under ``out_dir``; returns the dataset id.

    One Minari episode per (rollout, agent), in that order: observations
    ``(T + 1, D)`` raw (layout ``rise_formation_env.sim.core.OBSERVATION_FIELDS``),
    actions ``(T, 2)`` the executed commands, rewards, terminations, truncations
    ``(T,)``; ``infos["expert_action"]`` ``(T + 1, 2)`` holds the expert's labels
    (last row zero). Read back with :func:`load_minari` or, in a shell with
    ``MINARI_DATASETS_PATH=out_dir``, ``minari.load_dataset(dataset_id)``.
    """
    minari = _minari()
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer

    if dataset_id is None:
        dataset_id = f"rise-formation/{demos.scenario}/{demos.controller}-{demos.variant}-v0"
    D = demos.observations.shape[-1]
    obs_space = spaces.Box(-np.inf, np.inf, (D,), np.float64)
    act_space = spaces.Box(-demos.action_high.astype(np.float32), demos.action_high.astype(np.float32), (2,),
                           np.float32)
    buffers = []
    for n, T in enumerate(demos.lengths):
        for k in range(len(demos.agents)):
            lab = np.zeros((T + 1, 2), np.float32)
            lab[:T] = demos.expert_actions[n, k, :T]
            buffers.append(EpisodeBuffer(
                id=len(buffers), seed=int(demos.seeds[n]), observations=demos.observations[n, k, :T + 1],
                actions=demos.actions[n, k, :T], rewards=demos.rewards[n, k, :T].astype(np.float64),
                terminations=demos.terminations[n, k, :T], truncations=demos.truncations[n, k, :T],
                infos={"expert_action": lab}))
    desc = (f"Expert rollouts of {demos.controller}/{demos.variant} on {demos.scenario}: one episode per "
            f"(seed, agent), agents {demos.agents} in order, seeds {demos.seeds}. Observations: the agent's raw "
            "observation (rise_formation_env.sim.core.OBSERVATION_FIELDS); actions: executed (v_c, omega_c); "
            "infos['expert_action']: the expert's command.")
    with _datasets_path(out_dir):
        path = os.path.join(os.environ["MINARI_DATASETS_PATH"], dataset_id)
        if os.path.exists(path):
            raise FileExistsError(f"{path}: a dataset {dataset_id!r} exists already; choose another --out or id")
        with warnings.catch_warnings():  # Minari's advice about absent e-mail / env spec (none exists here)
            warnings.filterwarnings("ignore", message=r".*(author_email|eval_env|env_spec)", category=UserWarning)
            minari.create_dataset_from_buffers(
                dataset_id, buffers, observation_space=obs_space, action_space=act_space,
                algorithm_name=f"{demos.controller}/{demos.variant}", code_permalink=command or None,
                author="rise-formation-env", description=desc, data_format="hdf5")
    return dataset_id


def load_minari(out_dir: str | os.PathLike, dataset_id: str) -> Any:
    """``minari.load_dataset(dataset_id)`` with the datasets under ``out_dir``."""
    minari = _minari()
    with _datasets_path(out_dir):
        return minari.load_dataset(dataset_id)


# ---------------------------------------------------------------------------
# Behaviour cloning
# ---------------------------------------------------------------------------


def _torch():
    try:
        import torch
    except ImportError:
        raise ImportError(_TORCH_HINT) from None
    return torch


def MLP(input_dim: int, output_dim: int, hidden: Sequence[int] = (64, 64), activation: str = "tanh") -> Any:
    """``torch.nn.Sequential``: ``Linear``-``activation`` layers of sizes ``hidden``, then a linear output."""
    torch = _torch()
    acts = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}
    if activation not in acts:
        raise ValueError(f"activation: one of {sorted(acts)}, got {activation!r}")
    layers, n = [], int(input_dim)
    for h in hidden:
        layers += [torch.nn.Linear(n, int(h)), acts[activation]()]
        n = int(h)
    layers.append(torch.nn.Linear(n, int(output_dim)))
    return torch.nn.Sequential(*layers)


def train_bc(X: np.ndarray, Y: np.ndarray, hidden: Sequence[int] = (64, 64), activation: str = "tanh",
             epochs: int = 20, batch_size: int = 1024, learning_rate: float = 1e-3, seed: int = 0,
             log: Callable[[int, float], None] | None = None) -> Any:
    """Fit an :class:`MLP` ``X (M, F) -> Y (M, A)`` by mean squared error (Adam, minibatches).

    ``X`` should be normalised and ``Y`` scaled to ``O(1)`` by the caller. ``log(epoch, loss)``
    is called after every epoch with the mean training loss. Returns the network (eval mode).
    """
    torch = _torch()
    gen = torch.Generator().manual_seed(int(seed))
    torch.manual_seed(int(seed))
    net = MLP(X.shape[1], Y.shape[1], hidden, activation)
    opt = torch.optim.Adam(net.parameters(), lr=learning_rate)
    Xt = torch.as_tensor(np.asarray(X, np.float32))
    Yt = torch.as_tensor(np.asarray(Y, np.float32))
    M = Xt.shape[0]
    for ep in range(int(epochs)):
        perm = torch.randperm(M, generator=gen)
        tot = 0.0
        for i in range(0, M, batch_size):
            b = perm[i:i + batch_size]
            loss = torch.mean((net(Xt[b]) - Yt[b]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += loss.item() * len(b)
        if log is not None:
            log(ep, tot / M)
    net.eval()
    return net


def save_bc(net: Any, path: str | os.PathLike, hidden: Sequence[int], activation: str) -> None:
    """``model.pt``: the MLP's ``state_dict`` and its shape (loadable with ``weights_only=True``)."""
    torch = _torch()
    first, last = net[0], net[-1]
    torch.save({"state_dict": net.state_dict(), "input_dim": int(first.in_features),
                "output_dim": int(last.out_features), "hidden": [int(h) for h in hidden],
                "activation": activation}, os.fspath(path))


def load_bc(path: str | os.PathLike) -> Any:
    """The MLP saved by :func:`save_bc` (eval mode). Raises ``OSError``/``KeyError``/``RuntimeError`` on a bad file."""
    torch = _torch()
    d = torch.load(os.fspath(path), map_location="cpu", weights_only=True)
    net = MLP(d["input_dim"], d["output_dim"], d["hidden"], d["activation"])
    net.load_state_dict(d["state_dict"])
    net.eval()
    return net


def bc_predict(net: Any) -> Callable[[np.ndarray], np.ndarray]:
    """``(B, F) float32 -> (B, A)`` network output (no gradient)."""
    torch = _torch()

    def predict(x: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.as_tensor(np.asarray(x, np.float32))).numpy()

    return predict
