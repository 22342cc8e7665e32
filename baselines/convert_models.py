"""Convert model folders of the older, pickle-bearing format to weights-only safetensors (run once).

A folder written before the safe format keeps its network in a file that loading
unpickles: an SB3 ``model.zip`` (kinds ``sb3``, ``residual``), a BenchMARL
``policy.pt`` saved as a whole module (``benchmarl``) or an RLlib checkpoint
(``rllib``); kind ``bc`` keeps a ``model.pt`` state dict and a ``normalizer.npz``.
This script loads such a folder **once, trusting it** (it unpickles, with the
library that wrote it: SB3, BenchMARL + TorchRL, RLlib), extracts the policy's
deterministic actor as a plain MLP (:mod:`rise_formation_env.learning.networks`), and
writes ``weights.safetensors`` and the ``network`` entry of ``meta.json`` (layer
sizes, activation, output squash and affine map, observation normaliser, the
network-input layout), plus ``shared_policy: true`` (one network on each agent's
own observation) and the units of the raw observation fields.

Before anything is replaced, the converted folder is loaded the safe way and
its actions are compared with the original's on the observations of a rollout of
the reference controller on the model's evaluation scenario (4 formations, seeds
900-903, 300 control samples). The script stops on a difference larger than
``--atol`` and prints the largest difference per folder. With ``--remove`` the
pickle-bearing files (``model.zip``, ``policy.pt``, ``model.pt``,
``normalizer.npz``, the RLlib ``checkpoint/``) are deleted afterwards.

Run only on folders you trust::

    python baselines/convert_models.py baselines/models/* --remove

Needs the library each kind was trained with (``rl`` extra for ``sb3``/``residual``/``bc``,
``benchmarl`` for ``benchmarl``, ``ray`` for ``rllib``) and ``safetensors``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from typing import Any

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

PICKLE_FILES = ("model.zip", "policy.pt", "model.pt", "normalizer.npz")


def _normalizer_dict(folder: str) -> dict | None:
    from rise_formation_env.learning.model_folders import load_normalizer

    n = load_normalizer(folder)
    if n is None:
        return None
    return {"mean": [float(x) for x in n.mean], "var": [float(x) for x in n.var], "clip": float(n.clip),
            "epsilon": float(n.epsilon)}


def export_folder(folder: str, meta: Any) -> tuple[Any, dict, dict]:
    """``(spec, tensors, extra updates)`` of the (trusted) old-format model in ``folder``."""
    from rise_formation_env.learning.networks import NetworkSpec, from_rllib_ppo, from_sb3, from_torch_sequential

    extra: dict = {}
    if meta.kind in ("sb3", "residual"):
        from rise_formation_env.learning.model_folders import load_sb3

        spec, tensors = from_sb3(load_sb3(folder, meta))
    elif meta.kind == "bc":
        from rise_formation_env.learning.imitation import load_bc

        net = load_bc(os.path.join(folder, "model.pt"))
        sizes, act, tensors = from_torch_sequential(list(net)[:-1], list(net)[-1], where="bc MLP")
        spec = NetworkSpec(tuple(sizes), act, "none", source="bc")
    elif meta.kind == "benchmarl":
        import benchmarl  # noqa: F401 - the pickled actor holds BenchMARL's classes
        import torch

        from rise_formation_env.learning.benchmarl_policy import export_actor

        actor = torch.load(os.path.join(folder, "policy.pt"), map_location="cpu", weights_only=False)
        spec, tensors = export_actor(actor)
    elif meta.kind == "rllib":
        from ray.rllib.core.rl_module.rl_module import RLModule

        module = RLModule.from_checkpoint(os.path.abspath(os.path.join(folder, meta.extra["module"])))
        spec, tensors = from_rllib_ppo(module)
        extra["__drop__"] = ["module"]
    else:
        raise SystemExit(f"convert_models: {folder}: kind {meta.kind!r} has no converter")
    norm = _normalizer_dict(folder)
    d = spec.to_dict()
    d["normalizer"] = norm
    return NetworkSpec.from_dict(d), tensors, extra


def _eval_scenario(meta: Any) -> str:
    cfg = meta.extra.get("config", {}) if isinstance(meta.extra.get("config"), dict) else {}
    return str(cfg.get("eval_scenario") or meta.extra.get("task_config", {}).get("scenario") or "rl_followers")


def _observations(scenario: str, num_envs: int = 4, steps: int = 300) -> list[np.ndarray]:
    """``(E, K, D)`` observations of a rollout of the scenario's reference controller."""
    import rise_formation_env as rfe
    from rise_formation_env import controllers
    from rise_formation_env.envs import vector

    del rfe
    venv = vector.make(scenario, num_envs=num_envs)
    ctrl = controllers.make(venv.config.controller.name, venv, variant=venv.config.controller.variant)
    obs, _ = venv.reset(seed=list(range(900, 900 + num_envs)))
    ctrl.reset_batch(np.ones(num_envs, bool), list(range(900, 900 + num_envs)), num_envs=num_envs)
    out = [obs]
    for _ in range(steps):
        obs, _, te, tr, _ = venv.step(ctrl.act_batch(obs))
        out.append(obs)
        if (te | tr).all():
            break
    venv.close()
    return out


def compare(old: str, new: str, scenario: str) -> float:
    """Largest ``|a_old - a_new|`` over a rollout's observations (both policies see the same stream)."""
    from rise_formation_env.envs import vector
    from rise_formation_env.learning.model_folders import load_policy

    stream = _observations(scenario)
    venv = vector.make(scenario, num_envs=stream[0].shape[0])
    p_old = load_policy(old, trust_model=True)(venv)
    p_new = load_policy(new)(venv)
    E = stream[0].shape[0]
    for p in (p_old, p_new):
        p.reset_batch(np.ones(E, bool), list(range(900, 900 + E)), num_envs=E)
    worst = 0.0
    for obs in stream:
        a, b = p_old.act_batch(obs), p_new.act_batch(obs)
        worst = max(worst, float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)))))
    venv.close()
    return worst


def convert(folder: str, atol: float, remove: bool) -> float:
    from rise_formation_env import parallel_env
    from rise_formation_env.learning.model_folders import (ModelMeta, env_raw_layout, network_input_layout, read_meta,
                                                           write_meta)
    from rise_formation_env.learning.networks import NetworkSpec, save_weights

    meta = read_meta(folder)
    if meta.network is not None:
        print(f"{folder}: already weights-only ({meta.network.weights}); skipped")
        return 0.0
    spec, tensors, extra_up = export_folder(folder, meta)
    scenario = _eval_scenario(meta)
    env = parallel_env(scenario)
    units = env_raw_layout(env)
    layout = meta.raw_layout
    if [(n, s) for n, s, *_ in layout] == [(n, s) for n, s, _ in units]:
        layout = units  # same fields: record their units too
    input_layout = network_input_layout(meta.observation, env)
    if meta.kind == "residual":
        input_layout = input_layout + [("reference_command", 2)]
    d = spec.to_dict()
    d["input_layout"] = input_layout
    spec = NetworkSpec.from_dict(d)
    md = meta.to_dict()
    md.pop("format")
    md.update(raw_layout=[list(x) for x in layout], network=spec.to_dict(), shared_policy=True)
    extra = dict(md["extra"])
    for k in extra_up.pop("__drop__", []):
        extra.pop(k, None)
    if meta.kind == "rllib":
        extra["action_high"] = [float(x) for x in env.action_map.high]  # physical bound
    extra["converted_from"] = [os.path.relpath(p, folder) for p in _pickle_paths(folder)]
    md["extra"] = extra
    new_meta = ModelMeta.from_dict({"format": "rise-formation-model/1", **md})
    env.close()
    with tempfile.TemporaryDirectory(prefix="convert-") as tmp:
        staged = os.path.join(tmp, os.path.basename(os.path.normpath(folder)))
        os.makedirs(staged)
        save_weights(os.path.join(staged, spec.weights), spec, tensors)
        write_meta(staged, new_meta)
        worst = compare(folder, staged, scenario)
        print(f"{folder}: {meta.kind}/{meta.algorithm} -> {spec.sizes} {spec.activation} squash={spec.squash}; "
              f"largest action difference vs the original on {scenario}: {worst:.3g}")
        if not worst <= atol:
            raise SystemExit(f"convert_models: {folder}: actions differ by {worst:.3g} > --atol {atol}; nothing "
                             "replaced")
        shutil.copyfile(os.path.join(staged, spec.weights), os.path.join(folder, spec.weights))
        shutil.copyfile(os.path.join(staged, "meta.json"), os.path.join(folder, "meta.json"))
    if remove:
        for p in _pickle_paths(folder):
            (shutil.rmtree if os.path.isdir(p) else os.remove)(p)
    return worst


def _pickle_paths(folder: str) -> list[str]:
    out = [os.path.join(folder, f) for f in PICKLE_FILES if os.path.exists(os.path.join(folder, f))]
    if os.path.isdir(os.path.join(folder, "checkpoint")):
        out.append(os.path.join(folder, "checkpoint"))
    return out


def main(argv: list[str] | None = None) -> dict[str, float]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folders", nargs="+", help="model folders (trusted: they are unpickled once)")
    p.add_argument("--atol", type=float, default=1e-5, help="largest action difference accepted (default 1e-5)")
    p.add_argument("--remove", action="store_true", help="delete the pickle-bearing files after converting")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    out = {}
    for f in args.folders:
        if os.path.isfile(os.path.join(f, "meta.json")):
            out[f] = convert(f, args.atol, args.remove)
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
