"""BenchMARL tasks of the formation, on the batched TorchRL env.

=======================  ===================================================================
Import                   ``from rise_formation_env.envs.benchmarl_task import FormationTask, make_task``
                         (needs the extra: ``pip install "rise-formation-env[benchmarl]"``)
Tasks                    ``FormationTask.RL_FOLLOWERS`` (the five followers of
                         ``rl_followers``), ``FormationTask.RL_FOLLOWERS_OBSTACLES`` (the same
                         among the obstacles of Scenario II); YAML in
                         ``rise_formation_env/envs/benchmarl_tasks/``
Env                      :class:`~rise_formation_env.envs.torchrl_env.FormationTorchRLEnv`: BenchMARL's
                         ``num_envs`` formations in one batched env (no ``SerialEnv``)
Group                    ``"agents"``; observation ``(A, 24)`` (``observation: features``:
                         ``(A, 27)``, optionally normalised), continuous actions ``(A, 2)``,
                         ``state`` ``(5 N + 4,)`` for centralised critics (MAPPO, MASAC;
                         ``state: false`` drops it), numeric infos under ``("agents", "info")``
=======================  ===================================================================

Use it as any BenchMARL task::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from rise_formation_env.envs.benchmarl_task import FormationTask

    task = FormationTask.RL_FOLLOWERS.get_from_yaml()        # or make_task("rl_followers", max_steps=500)
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
               critic_model_config=MlpConfig.get_from_yaml(), seed=0,
               config=ExperimentConfig.get_from_yaml()).run()

``baselines/train_benchmarl.py`` trains, writes a model folder (kind
``"benchmarl"``, :mod:`rise_formation_env.learning.model_folders`) and scores it with
:func:`rise_formation_env.evaluate`.
"""

from __future__ import annotations

import copy
import math
import dataclasses
import importlib.resources
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import yaml

_EXTRA_HINT = 'pip install "rise-formation-env[benchmarl]"'

try:
    from benchmarl.environments.common import Task, TaskClass
    from torchrl.data import Composite
    from torchrl.envs import EnvBase
except ImportError as exc:  # pragma: no cover - exercised without the extra
    raise ImportError(f"rise_formation_env.envs.benchmarl_task needs benchmarl: {_EXTRA_HINT} ({exc})") from None

from ..sim.config import ConfigError, load_scenario
from .observations import observation_names
from .torchrl_env import GROUP, FormationTorchRLEnv, ObservationRunningNorm

__all__ = ["FormationTaskConfig", "FormationTaskClass", "FormationTask", "make_task", "task_names", "ENV_NAME"]

#: BenchMARL environment name of these tasks.
ENV_NAME = "rise_formation"


@dataclass(frozen=True)
class FormationTaskConfig:
    """A task's YAML config.

    Attributes:
        scenario: scenario name or mapping (as for ``parallel_env``; a mapping may
            have ``base:``).
        max_steps: env steps per episode (the scenario's ``sim.max_cycles`` is set
            to it) and the length of BenchMARL's evaluation rollouts, >= 1.
        overrides: further config overrides by dotted name (``{"noise": False}``).
        alive_bonus: added to every agent's reward each step during training and
            BenchMARL's evaluation (a TorchRL ``RewardScaling(loc=alive_bonus)``
            transform), finite. The env's reward is ``-formation error - ...``, so
            without it ending an episode early by divergence pays; 0 disables it.
        reward_scale: every agent's training reward is ``(reward + alive_bonus) * reward_scale``
            (> 0; BenchMARL's PPO normalises no returns, so a scale that keeps returns O(10)
            eases the critic's regression); 1 leaves it.
        observation: ``"raw"`` (the env's 24 values per agent) or ``"features"``
            (:func:`rise_formation_env.learning.features.formation_features`: 27
            rotation-invariant values per agent, each O(1)).
        normalize_observations: normalise each agent's observation with running
            statistics shared by all agents (:class:`~rise_formation_env.envs.torchrl_env.ObservationRunningNorm`,
            SB3's ``VecNormalize`` formula; the trainer stores the final statistics in
            the model folder's ``network.normalizer``).
        state: give centralised critics (MAPPO, MASAC) the global ``state``
            ``(5 N + 4,)`` (raw poses and velocities); ``False``: no ``state``, so their
            critics read every agent's (normalised) observation instead.
    """

    scenario: Any = "rl_followers"
    max_steps: int = 2000
    overrides: Mapping[str, Any] = field(default_factory=dict)
    alive_bonus: float = 1.0
    reward_scale: float = 1.0
    observation: str = "raw"
    normalize_observations: bool = False
    state: bool = True

    def __post_init__(self) -> None:
        if self.observation not in observation_names():
            raise ConfigError(f"observation: one of {observation_names()}, got {self.observation!r}")
        if isinstance(self.reward_scale, bool) or not isinstance(self.reward_scale, (int, float)) \
                or not math.isfinite(self.reward_scale) or self.reward_scale <= 0:
            raise ConfigError(f"reward_scale: a finite number > 0, got {self.reward_scale!r}")
        for name in ("normalize_observations", "state"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name}: true or false, got {getattr(self, name)!r}")
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ConfigError(f"max_steps: an integer >= 1, got {self.max_steps!r}")
        if isinstance(self.alive_bonus, bool) or not isinstance(self.alive_bonus, (int, float)) \
                or not math.isfinite(self.alive_bonus):
            raise ConfigError(f"alive_bonus: a finite number, got {self.alive_bonus!r}")
        if not isinstance(self.overrides, Mapping):
            raise ConfigError(f"overrides: a mapping of dotted config fields, got {self.overrides!r}")
        self.scenario_config()  # validated once: unknown fields / bad values raise ConfigError

    def scenario_config(self):
        """The validated :class:`~rise_formation_env.sim.config.ScenarioConfig` of the task."""
        return load_scenario(copy.deepcopy(self.scenario), max_cycles=self.max_steps, **dict(self.overrides))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "FormationTaskConfig":
        """From a mapping (a task YAML); unknown keys raise :class:`ConfigError` naming them."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ConfigError(f"benchmarl task: unknown keys {unknown}; allowed: {names}")
        return cls(**d)


def task_names() -> list[str]:
    """Names of the shipped task YAMLs (``rise_formation_env/envs/benchmarl_tasks/*.yaml``)."""
    root = importlib.resources.files("rise_formation_env.envs") / "benchmarl_tasks"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def _read_task_yaml(name_or_path: str) -> dict:
    import os

    if os.path.isfile(name_or_path):
        text = open(name_or_path, encoding="utf-8").read()
    else:
        if name_or_path not in task_names():
            raise ConfigError(f"benchmarl task: unknown task {name_or_path!r}; available: {task_names()}")
        text = (importlib.resources.files("rise_formation_env.envs") / "benchmarl_tasks" / f"{name_or_path}.yaml"
                ).read_text(encoding="utf-8")
    data = yaml.safe_load(text) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"benchmarl task {name_or_path!r}: the file must hold a mapping")
    return data


class FormationTaskClass(TaskClass):
    """BenchMARL's task class of the formation (``config``: the fields of :class:`FormationTaskConfig`)."""

    def formation_config(self) -> FormationTaskConfig:
        """The validated :class:`FormationTaskConfig` of this task (its ``config`` mapping)."""
        return FormationTaskConfig.from_dict(self.config)

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("the formation task has continuous actions only ((v_c, omega_c) per follower)")
        cfg = self.formation_config()
        scenario = cfg.scenario_config()

        def make() -> EnvBase:
            env = FormationTorchRLEnv(scenario, num_envs, device=device, observation=cfg.observation)
            if seed is not None:
                env.set_seed(seed)
            return env

        return make

    def get_env_transforms(self, env: EnvBase) -> list:
        cfg = self.formation_config()
        out = []
        if cfg.normalize_observations:
            dim = env.full_observation_spec_unbatched[GROUP, "observation"].shape[-1]
            out.append(ObservationRunningNorm(dim))
        if cfg.alive_bonus != 0 or cfg.reward_scale != 1:
            from torchrl.envs import RewardScaling

            s = float(cfg.reward_scale)
            out.append(RewardScaling(loc=float(cfg.alive_bonus) * s, scale=s, in_keys=[(GROUP, "reward")]))
        return out

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return self.formation_config().max_steps

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {GROUP: list(env.group_map[GROUP])}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec[(GROUP, "info")]
        del spec["state"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = env.full_observation_spec_unbatched.clone()
        del spec[(GROUP, "observation")]
        del spec["state"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        if not self.formation_config().state:
            return None
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    @staticmethod
    def log_info(batch) -> dict[str, float]:
        """Per-batch means of the follower errors and the collision rate (BenchMARL logs them)."""
        info = batch.get(("next", GROUP, "info"))
        return {
            "formation/abs_separation_error": float(info["separation_error"].abs().float().mean()),
            "formation/abs_bearing_error": float(info["bearing_error"].abs().float().mean()),
            "formation/collision_rate": float(info["collision"].float().mean()),
        }


class FormationTask(Task):
    """BenchMARL's enum of the formation tasks (YAML in ``rise_formation_env/envs/benchmarl_tasks/``)."""

    RL_FOLLOWERS = None
    RL_FOLLOWERS_OBSTACLES = None

    @staticmethod
    def associated_class():
        return FormationTaskClass

    @staticmethod
    def env_name() -> str:
        return ENV_NAME

    def get_from_yaml(self, path: str | None = None) -> FormationTaskClass:
        """The task with its shipped YAML config (or the YAML at ``path``), validated."""
        data = _read_task_yaml(path if path is not None else self.name.lower())
        FormationTaskConfig.from_dict(data)
        return self.get_task(config=data)


def make_task(name: str = "rl_followers", **fields: Any) -> FormationTaskClass:
    """The task ``name`` (a shipped task or a YAML path) with fields of :class:`FormationTaskConfig` replaced.

    >>> task = make_task("rl_followers", max_steps=200, overrides={"noise": False})   # doctest: +SKIP
    """
    import os

    data = _read_task_yaml(name)
    data.update(fields)
    FormationTaskConfig.from_dict(data)
    task_name = os.path.splitext(os.path.basename(name))[0].upper()
    return FormationTaskClass(name=task_name, config=data)
