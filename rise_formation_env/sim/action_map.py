"""The affine map between an agent's normalised action and its physical command.

With ``action.normalize: true`` every face's action space is ``Box(-1, 1, (2,), float32)``
and an agent's action ``a`` means the physical command

    ``u = low + (a + 1) (high - low) / 2 = high * a``      (``low = -high``)

componentwise, with ``high`` the physical bound of the action mode:

* ``torque``: wheel torques ``(tau_R, tau_L)``, ``high = (tau_max, tau_max)`` N m (``robot.tau_max``);
* ``velocity``: commands ``(v_c, omega_c)``, ``high = (v_max, omega_max)`` m/s, rad/s
  (``action.v_max``, ``action.omega_max``).

The command is rounded to float32, the precision of the physical action space, so a policy that
computes a float32 physical command ``u`` and hands a normalised env ``u / high`` (float64, as
:meth:`ActionMap.from_physical` does) drives it exactly as the physical env with ``u``, bit for bit.
The inverse is ``a = u / high``. Out-of-range actions are clipped as physical ones are: a
normalised action is clipped to ``[-1, 1]`` before it is scaled, which gives the same
command as scaling first and clipping to ``[-high, high]`` (the core's clip of a physical
action), because ``high * 1 = high`` exactly. NaN and inf are refused by the faces before
the map is applied. A float32 network output ``a`` gives ``float32(high * a)``, the command an
older model folder computed itself (``scale * a`` cast to float32).

With ``action.normalize: false`` (the default) the action space is the physical box
``Box(-high, high)`` and both maps are the identity.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["ActionMap", "physical_high", "for_config", "for_env"]


def physical_high(config: Any) -> np.ndarray:
    """``(2,)`` float64: the physical action bound of a scenario config (see the module docstring)."""
    if config.action.mode == "velocity":
        return np.array([config.action.v_max, config.action.omega_max], dtype=np.float64)
    return np.array([config.robot.tau_max, config.robot.tau_max], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class ActionMap:
    """Agent action <-> physical command of one scenario.

    Attributes:
        high: ``(2,)`` float64 physical bound (``u`` in ``[-high, high]``).
        normalized: whether the agents act in ``[-1, 1]`` (``action.normalize``).
    """

    high: np.ndarray
    normalized: bool = False

    @property
    def space_high(self) -> np.ndarray:
        """``(2,)`` float32: the upper bound of the agents' action space (``1`` or ``high``)."""
        return np.ones(2, np.float32) if self.normalized else self.high.astype(np.float32)

    def to_physical(self, a: np.ndarray) -> np.ndarray:
        """``(..., 2)`` actions in the agents' space -> physical commands ``(..., 2)`` float64
        (normalised: ``high * clip(a, -1, 1)``; physical: ``a`` as float64, clipped later by the core)."""
        a = np.asarray(a, dtype=np.float64)
        if not self.normalized:
            return a
        # rounded to float32, the precision of the physical action space: a float32 physical action u
        # and its normalised u / high (float64) then give the same command, bit for bit
        return (self.high * np.clip(a, -1.0, 1.0)).astype(np.float32).astype(np.float64)

    def to_normalized(self, u: np.ndarray) -> np.ndarray:
        """``(..., 2)`` physical commands -> normalised actions ``clip(u / high, -1, 1)`` float64
        (whether or not the agents act normalised: the inverse of the normalised map)."""
        return np.clip(np.asarray(u, dtype=np.float64) / self.high, -1.0, 1.0)

    def from_physical(self, u: np.ndarray) -> np.ndarray:
        """``(..., 2)`` physical commands -> actions in the agents' space: what a policy computing
        physical commands hands a face. Normalised: ``u / high`` in float64 (not rounded to float32,
        so that :meth:`to_physical` gives back the float32 command ``u`` exactly); physical: ``u``."""
        return self.to_normalized(u) if self.normalized else np.asarray(u)


def for_config(config: Any) -> ActionMap:
    """The :class:`ActionMap` of a scenario config (``action.normalize``, the mode's bounds)."""
    return ActionMap(physical_high(config), bool(config.action.normalize))


def for_env(env: Any) -> ActionMap:
    """The :class:`ActionMap` of a face (any object with the scenario ``config``)."""
    m = getattr(env, "action_map", None)
    return m if isinstance(m, ActionMap) else for_config(env.config)
