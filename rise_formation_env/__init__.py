"""rise-formation-env: leader-follower formation control with NN/RISE feedback.

A PettingZoo environment of the formation of Dierks & Jagannathan, *Neural
Network Control of Mobile Robot Formations Using RISE Feedback*, IEEE TSMC-B
39(2), 2009, with the paper's controllers as reference policies.

>>> import rise_formation_env as rfe
>>> env = rfe.parallel_env("paper_scenario1")
"""

from . import _moved

_moved.install()  # the old flat import paths (rise_formation_env.core, ...) warn and alias the new modules

from .sim.config import ConfigError, ScenarioConfig, available_scenarios, load_scenario
from .sim.config import register_controller_check as _register_controller_check


def _check_controller(name, variant, params, field="params"):
    """A scenario's ``controller:`` section (and ``action.inner_params``, ``field="inner_params"``) checked
    by the controllers' own tables (imported on first use: ``import rise_formation_env`` stays light); the
    simulator layer does not import the controllers."""
    from .controllers import validate_controller

    return validate_controller(name, variant, params, field=field)


_register_controller_check(_check_controller)
from .envs.observations import register_observation_transform as _register_observation_transform


def _features_transform(config):
    """``observation="features"`` of the batched faces: :func:`rise_formation_env.learning.features.formation_features`
    (imported on first use; the environment layer does not import the learning layer)."""
    from .learning.features import FEATURE_DIM, FeatureTransform

    return FeatureTransform(config.robot.front_distance), FEATURE_DIM


_register_observation_transform("features", _features_transform)

from .sim.core import OBSERVATION_FIELDS, FormationCore, observation_layout
from .envs.parallel_env import FormationParallelEnv, env, parallel_env, raw_env
from .envs.numeric_infos import DIVERGENCE_CAUSES, divergence_cause

from ._provenance import provenance
from ._version import __version__

#: Gymnasium id of the single-agent face (:class:`rise_formation_env.envs.single_agent.SingleAgentFormationEnv`):
#: ``gymnasium.make(SINGLE_AGENT_ENV_ID, scenario="rl_followers", agent="F1")``.
SINGLE_AGENT_ENV_ID = "RiseFormation-SingleFollower-v0"


def _register_gymnasium() -> None:
    """Register the single-agent env with Gymnasium (an entry-point string: nothing heavy is imported)."""
    import gymnasium

    if SINGLE_AGENT_ENV_ID not in gymnasium.registry:
        gymnasium.register(id=SINGLE_AGENT_ENV_ID,
                           entry_point="rise_formation_env.envs.single_agent:SingleAgentFormationEnv",
                           disable_env_checker=False)


_register_gymnasium()

__all__ = [
    "ConfigError",
    "ScenarioConfig",
    "available_scenarios",
    "load_scenario",
    "OBSERVATION_FIELDS",
    "FormationCore",
    "observation_layout",
    "FormationParallelEnv",
    "env",
    "parallel_env",
    "raw_env",
    "provenance",
    "SINGLE_AGENT_ENV_ID",
    "DIVERGENCE_CAUSES",
    "divergence_cause",
]


_PUBLIC_MODULES = {"vector": f"{__name__}.envs.vector", "controllers": f"{__name__}.controllers",
                   "metrics": f"{__name__}.bench.metrics", "evaluation": f"{__name__}.bench.evaluation"}


def __getattr__(name):  # lazy faces that pull heavier modules
    if name == "evaluate":
        from .bench.evaluation import evaluate

        return evaluate
    if name == "make_single_agent_env":
        from .envs.vector import make_single_agent_env

        return make_single_agent_env
    if name in _PUBLIC_MODULES:  # rise_formation_env.vector.make(...) etc.: the public API, no warning
        import importlib

        return importlib.import_module(_PUBLIC_MODULES[name])
    if f"{__name__}.{name}" in _moved.MOVED:  # an old module path as an attribute: warns, then the new module
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'rise_formation_env' has no attribute {name!r}")
