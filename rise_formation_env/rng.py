"""Counter-based random streams, one per environment.

Every environment of a batch owns a 64-bit key, derived from its seed with
``numpy.random.SeedSequence``. A random draw is a pure function of
``(key, stream, counter, index)`` — SplitMix64 mixing, then Box-Muller for
normals — so that:

* the same seed gives the same trajectory, bit for bit, over a whole episode;
* environment ``k`` of a batch of any size draws exactly what a single
  environment with the same seed draws (no shared generator state, no Python
  loop over environments);
* a compiled kernel can reproduce the draws exactly.

``counter`` is the environment's step index; ``stream`` separates the uses
(disturbances, sensor noise, initial state, per-reset randomisation).
"""

from __future__ import annotations

import numpy as np

__all__ = ["STREAM_RESET", "STREAM_DISTURBANCE", "STREAM_NOISE", "STREAM_RANDOMIZE", "STREAM_SENSING", "check_seed", "seed_key", "next_key",
           "uniform", "normal"]

STREAM_RESET = 1
STREAM_DISTURBANCE = 2
STREAM_NOISE = 3
STREAM_RANDOMIZE = 4  # per-reset randomisation (rise_formation_env.randomization), counter = section
STREAM_SENSING = 5  # k_nearest sensor noise (rise_formation_env.sensing), counter = step

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_STREAM_MUL = np.uint64(0xD1B54A32D192ED03)
_COUNTER_MUL = np.uint64(0xAEF17502108EF2D9)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO_POW_M53 = 2.0**-53


def _mix(z: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser (element-wise on uint64; wraps modulo 2**64)."""
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def check_seed(seed: object, what: str = "seed") -> int | None:
    """``seed`` as a Python ``int`` (or ``None``), else an error naming ``what``.

    Allowed: ``None`` or an integer >= 0 (``int`` or a numpy integer), as
    Gymnasium's and PettingZoo's ``reset(seed: int | None)``. A float -- even
    an integral one such as ``3.0`` --, a bool, a string or a list is refused
    with a ``TypeError``; a negative integer with a ``ValueError``.
    """
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"{what}: an integer >= 0 or None, got {seed!r} ({type(seed).__name__})")
    if seed < 0:
        raise ValueError(f"{what}: an integer >= 0 or None, got {seed!r}")
    return int(seed)


def seed_key(seed: int | None) -> np.uint64:
    """64-bit key of an environment from an integer seed (``None``: OS entropy); see :func:`check_seed`."""
    seed = check_seed(seed)
    return np.uint64(np.random.SeedSequence(seed).generate_state(1, np.uint64)[0])


def next_key(keys: np.ndarray) -> np.ndarray:
    """Key of the next episode when ``reset`` is called without a seed."""
    with np.errstate(over="ignore"):
        return _mix(np.asarray(keys, dtype=np.uint64) ^ np.uint64(0x5851F42D4C957F2D))


def _bits(keys: np.ndarray, counter: np.ndarray, stream: int, n: int) -> np.ndarray:
    keys = np.asarray(keys, dtype=np.uint64)
    counter = np.asarray(counter, dtype=np.uint64)
    with np.errstate(over="ignore"):
        base = _mix(keys ^ (np.uint64(stream) * _STREAM_MUL))
        base = _mix(base + counter * _COUNTER_MUL)
        idx = np.arange(n, dtype=np.uint64) * _GOLDEN
        return _mix(base[..., None] + idx)


def uniform(keys: np.ndarray, counter: np.ndarray, stream: int, n: int) -> np.ndarray:
    """Uniform draws on ``(0, 1)``.

    Args:
        keys: ``(E,)`` uint64 environment keys.
        counter: ``(E,)`` step indices.
        stream: stream id (``STREAM_*``).
        n: number of draws per environment.

    Returns:
        ``(E, n)`` float64.
    """
    return ((_bits(keys, counter, stream, n) >> _S11).astype(np.float64) + 0.5) * _TWO_POW_M53


def normal(keys: np.ndarray, counter: np.ndarray, stream: int, n: int) -> np.ndarray:
    """Standard normal draws (Box-Muller on pairs of uniforms), ``(E, n)`` float64."""
    u = uniform(keys, counter, stream, 2 * n)
    return np.sqrt(-2.0 * np.log(u[..., :n])) * np.cos(2.0 * np.pi * u[..., n:])
