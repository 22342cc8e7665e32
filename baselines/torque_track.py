"""The torque track: what the leaderboard runs on ``rl_torque`` (the followers command wheel torques).

``rl_torque`` (``configs/rl_torque.yaml``) is Scenario I with the five followers as agents whose
actions are their wheel torques ``(τ_R, τ_L)`` (``action.mode: torque``, ``action.normalize: true``:
an action ``a`` in ``[-1, 1]^2`` means ``τ = τ_max a``, ``τ_max = 300`` N m), sampled every 5 ms
(``sim.physics_steps_per_action: 5`` at the 1 ms RK4 step, the torques held between samples), for
40 s (8000 samples), with Table I friction, disturbances (drawn per control sample) and the paper's
sensor noise; the leader runs ``nn_rise/stabilised_high_gain``. The analytic torque laws run at the
same 5 ms period (their control sample is the env's), so every row of the track drives the same
plant through the same sample-and-hold.

Rows (:data:`ROWS`): the analytic controllers by ``(controller, variant)``, the zero-correction
residual (the reference through the residual code path, :func:`zero_residual`), and the learned
model folders under ``baselines/models/`` (:data:`MODELS`), each with the command that trained it in
its ``meta.json``. Every row is evaluated by::

    rise-formation evaluate --scenario rl_torque --controller NAME --variant VARIANT --seeds 100-104
    rise-formation evaluate --scenario rl_torque --policy baselines/models/FOLDER --seeds 100-104

:data:`TARGETS` states what each learned row must reach against :data:`REFERENCE` on those seeds.
"""

from __future__ import annotations

import os
from typing import Any

HERE = os.path.dirname(os.path.abspath(__file__))

#: the track's scenario and evaluation seeds (never training seeds).
SCENARIO = "rl_torque"
SEEDS = "100-104"
#: control period of the track, s (``sim.dt * sim.physics_steps_per_action``).
CONTROL_PERIOD_S = 0.005
#: the residual's bound (N m per wheel) of the zero-correction row and of ``configs/train/residual_torque.yaml``.
RESIDUAL_BOUND_NM = (50.0, 50.0)

#: (label, controller, variant) of the analytic rows; the printed ``nn_rise`` diverges at 5 ms as at 1 ms.
ANALYTIC = (
    ("nn_rise/paper", "nn_rise", "paper"),
    ("nn_rise/stabilised", "nn_rise", "stabilised"),
    ("nn_rise/stabilised_high_gain", "nn_rise", "stabilised_high_gain"),
    ("nn/paper", "nn", "paper"),
    ("nn/stabilised_high_gain", "nn", "stabilised_high_gain"),
    ("computed_torque/paper", "computed_torque", "paper"),
)
#: the row the learned targets compare with (paper gains, the recommended variant).
REFERENCE = "nn_rise/stabilised_high_gain"

#: (label, model folder under baselines/models, training config, what it is).
MODELS = (
    ("residual_torque", "residual_torque", "configs/train/residual_torque.yaml",
     "nn_rise/stabilised_high_gain's wheel torques plus a PPO correction bounded by 50 N m per wheel"),
    ("ppo_torque", "ppo_torque", "configs/train/ppo_torque.yaml",
     "PPO from scratch on the wheel torques (no reference controller in the loop)"),
    ("bc_torque", "bc_torque", "configs/train/bc_torque.yaml",
     "behaviour cloning of nn_rise/stabilised_high_gain's wheel torques"),
)

#: label -> (seeds completed out of 5, largest mean-separation ratio to REFERENCE or None: stated only).
TARGETS = {
    "residual_torque": (5, 0.9),
    "ppo_torque": (5, None),
    "bc_torque": (5, None),
}


def zero_residual(env: Any) -> Any:
    """The reference wrapped as a residual with a zero correction (``env -> policy``): the residual
    code path on the torque track, equal to :data:`REFERENCE` bit for bit."""
    from rise_formation_env import controllers
    from rise_formation_env.learning.residual import ResidualPolicy, zero_correction

    ref = controllers.make("nn_rise", env, variant="stabilised_high_gain", physical_actions=True)
    return ResidualPolicy(ref, zero_correction, RESIDUAL_BOUND_NM, env.action_map.high, action_map=env.action_map)


def model_folder(folder: str) -> str:
    """The path of a shipped model folder of this track."""
    return os.path.join(HERE, "models", folder)


#: the machine-readable rows: name, kind (``analytic`` | ``residual_zero`` | ``learned``), controller,
#: variant, model folder (relative to the repository root) and the evaluate command.
ROWS: tuple[dict, ...] = tuple(
    [{"name": label, "kind": "analytic", "controller": c, "variant": v, "model": None,
      "command": f"rise-formation evaluate --scenario {SCENARIO} --controller {c} --variant {v} --seeds {SEEDS}"}
     for label, c, v in ANALYTIC]
    + [{"name": "residual_torque (zero correction)", "kind": "residual_zero", "controller": "nn_rise",
        "variant": "stabilised_high_gain", "model": None, "command": None}]
    + [{"name": label, "kind": "learned", "controller": None, "variant": None,
        "model": f"baselines/models/{folder}", "train_config": cfg, "description": what,
        "command": f"rise-formation evaluate --scenario {SCENARIO} --policy baselines/models/{folder} --seeds {SEEDS}"}
       for label, folder, cfg, what in MODELS]
)
