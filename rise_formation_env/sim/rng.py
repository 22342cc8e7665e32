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

One source for both backends: :func:`mix`, :func:`stream_base`,
:func:`uniform_at`, :func:`sincos_2pi` and :func:`normal_pair` are
:func:`~rise_formation_env.sim.elementwise.jitable` equations: :func:`uniform` and
:func:`normal` call them on arrays, the compiled kernels on scalars, so the
random *bits* are identical and the normals agree to the last bits of ``log``.

Normals: normal ``2k`` and ``2k + 1`` of a draw are the
two outputs of one Box-Muller transform of uniforms ``2k`` and ``2k + 1``,
``r cos(2 pi u)`` and ``r sin(2 pi u)`` with ``r = sqrt(-2 log u')``
(:func:`normal_pair`): both outputs are used (half the work of one pair of
uniforms per normal; the stream change is in CHANGELOG.md). ``cos``/``sin(2 pi u)`` are evaluated by :func:`sincos_2pi`
(exact argument reduction in ``u`` and fdlibm's polynomials, within 1e-15 of
``np.cos(2 * np.pi * u)``), in both backends.
"""

from __future__ import annotations

import math

import numpy as np

from .elementwise import jitable, select

__all__ = ["STREAM_RESET", "STREAM_DISTURBANCE", "STREAM_NOISE", "STREAM_RANDOMIZE", "STREAM_SENSING", "STREAM_INNER", "check_seed", "seed_key", "next_key",
           "uniform", "normal", "mix", "stream_base", "uniform_at", "sincos_2pi", "normal_pair"]

STREAM_RESET = 1
STREAM_DISTURBANCE = 2
STREAM_NOISE = 3
STREAM_RANDOMIZE = 4  # per-reset randomisation (rise_formation_env.sim.randomization), counter = section
STREAM_SENSING = 5  # k_nearest sensor noise (rise_formation_env.sim.knn_sensing), counter = step
STREAM_INNER = 6  # NN input weights V of the torque inner loop (rise_formation_env.sim.tracking_laws), counter = 0

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_STREAM_MUL = np.uint64(0xD1B54A32D192ED03)
_COUNTER_MUL = np.uint64(0xAEF17502108EF2D9)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO_POW_M53 = 2.0**-53


@jitable
def mix(z):
    """SplitMix64 finaliser: uint64 -> uint64, element-wise (wraps modulo 2**64)."""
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
        return mix(np.asarray(keys, dtype=np.uint64) ^ np.uint64(0x5851F42D4C957F2D))


@jitable
def stream_base(key, counter, stream):
    """Base word of the draws of one ``(key, stream, counter)``: uint64, element-wise.

    Args:
        key: uint64 environment key(s); counter: uint64 step index(es); stream: ``STREAM_*`` (uint64).
    """
    b = mix(key ^ (stream * _STREAM_MUL))
    return mix(b + counter * _COUNTER_MUL)


@jitable
def uniform_at(base, i):
    """Uniform draw ``i`` (uint64) on ``(0, 1)`` from a :func:`stream_base`: float64, element-wise.

    The top 53 bits of ``mix(base + i * golden)``, centred in their interval.
    """
    return (np.float64(mix(base + i * _GOLDEN) >> _S11) + 0.5) * _TWO_POW_M53


# fdlibm's __kernel_sin / __kernel_cos polynomials on [-pi/4, pi/4]
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_TWO_PI = 2.0 * math.pi


@jitable
def sincos_2pi(u):
    """``(sin 2 pi u, cos 2 pi u)`` for ``u`` in ``[0, 1]``, branch-free, element-wise.

    Exact reduction in ``u`` (``x = 2 pi (u - k/4)``, ``|x| <= pi/4``), then
    fdlibm's kernels: within 1e-15 of ``np.sin``/``np.cos(2 * np.pi * u)``
    (which round ``2 pi u`` first), ~5x cheaper than libm on random arguments.
    """
    kf = np.floor(4.0 * u + 0.5)
    x = _TWO_PI * (u - 0.25 * kf)
    z = x * x
    sn = x + z * x * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cr = z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    cs = w + (((1.0 - w) - hz) + cr)
    odd = (kf == 1.0) | (kf == 3.0)  # k = 0..4: sin(x + k pi/2), cos(x + k pi/2)
    s_ = select(odd, cs, sn)
    c_ = select(odd, sn, cs)
    s_neg = (kf == 2.0) | (kf == 3.0)
    c_neg = (kf == 1.0) | (kf == 2.0)
    return select(s_neg, -s_, s_), select(c_neg, -c_, c_)


@jitable
def normal_pair(u_r, u_a):
    """Box-Muller: two independent standard normals from uniforms ``u_r``, ``u_a`` on ``(0, 1)``.

    ``r = sqrt(-2 log u_r)``; returns ``(r cos 2 pi u_a, r sin 2 pi u_a)``, element-wise.
    """
    r = np.sqrt(-2.0 * np.log(u_r))
    s, c = sincos_2pi(u_a)
    return r * c, r * s


def _bits(keys: np.ndarray, counter: np.ndarray, stream: int, n: int) -> np.ndarray:
    keys = np.asarray(keys, dtype=np.uint64)
    counter = np.asarray(counter, dtype=np.uint64)
    with np.errstate(over="ignore"):
        base = stream_base(keys, counter, np.uint64(stream))
        return mix(base[..., None] + np.arange(n, dtype=np.uint64) * _GOLDEN)


def uniform(keys: np.ndarray, counter: np.ndarray, stream: int, n: int) -> np.ndarray:
    """Uniform draws on ``(0, 1)``: draw ``i`` is :func:`uniform_at` ``(base, i)``.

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
    """Standard normal draws, ``(E, n)`` float64: normals ``2k, 2k+1`` are :func:`normal_pair` of
    uniforms ``2k, 2k+1`` (for odd ``n`` the last pair's sine output is dropped)."""
    m = (n + 1) // 2
    u = uniform(keys, counter, stream, 2 * m)
    z0, z1 = normal_pair(u[..., 0::2], u[..., 1::2])
    return np.stack((z0, z1), axis=-1).reshape(u.shape[:-1] + (2 * m,))[..., :n]
