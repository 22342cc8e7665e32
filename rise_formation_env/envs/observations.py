"""Named observation transforms of the batched faces (``FormationTorchRLEnv(observation=NAME)``).

``"raw"`` is the env's own observation. Other names map the raw per-agent
observation ``(..., D)`` to a network input ``(..., F)``; they are registered from
above this layer (the package registers ``"features"``,
:func:`rise_formation_env.learning.features.formation_features`, when it is imported),
so that the environment layer does not import the learning layer.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ["register_observation_transform", "observation_transform", "observation_names"]

#: ``name -> factory(config) -> (transform (..., D) -> (..., F), F)``.
_TRANSFORMS: dict[str, Callable[[Any], tuple[Callable[[np.ndarray], np.ndarray], int]]] = {}


def register_observation_transform(name: str, factory: Callable[[Any], tuple[Callable[[np.ndarray], np.ndarray], int]]
                                   ) -> None:
    """Register ``factory(scenario_config) -> (transform, output_dim)`` under ``name`` (not ``"raw"``)."""
    if name == "raw":
        raise ValueError("observation 'raw' is the env's own observation; it cannot be replaced")
    _TRANSFORMS[name] = factory


def observation_names() -> list[str]:
    """``"raw"`` and the registered names."""
    return ["raw"] + sorted(_TRANSFORMS)


def observation_transform(name: str, config: Any) -> tuple[Callable[[np.ndarray], np.ndarray], int] | None:
    """``(transform, output_dim)`` of ``name`` for a scenario config, ``None`` for ``"raw"``.

    Raises:
        ValueError: an unknown name, with the available ones.
    """
    if name == "raw":
        return None
    if name not in _TRANSFORMS:
        raise ValueError(f"observation: one of {observation_names()}, got {name!r}")
    return _TRANSFORMS[name](config)
