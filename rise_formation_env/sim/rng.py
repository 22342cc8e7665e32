"""Counter-based random streams, one per environment.

Every environment of a batch owns a 64-bit key, derived from its seed with
``numpy.random.SeedSequence``. A random draw is a pure function of
``(key, stream, counter, index)`` — SplitMix64 mixing, then the ziggurat for
normals — so that:

* the same seed gives the same trajectory, bit for bit, over a whole episode;
* environment ``k`` of a batch of any size draws exactly what a single
  environment with the same seed draws (no shared generator state, no Python
  loop over environments);
* a compiled kernel can reproduce the draws exactly.

``counter`` is the environment's step index; ``stream`` separates the uses
(disturbances, sensor noise, initial state, per-reset randomisation).

One source for both backends: :func:`mix`, :func:`stream_base`, :func:`uniform_at`,
:func:`word_uniform`, :func:`draw_word` and the ziggurat's :func:`ziggurat_candidate`,
:func:`ziggurat_wedge` and :func:`ziggurat_tail` are
:func:`~rise_formation_env.sim.elementwise.jitable` equations: :func:`uniform` and
:func:`normal` call them on arrays, the compiled kernels on scalars, so the
random *bits* are identical and the normals agree to the last bits of ``exp``/``log``
(which decide only the rare wedge and tail tests).

Normals: normal ``i`` of a draw is :func:`normal_at` ``(base, i)``, the ziggurat of
Marsaglia & Tsang (256 layers; an exact method: rejection from the equal-area layers
under the density, Marsaglia's exact method in the tail beyond ``R = 3.654``) on the
words :func:`draw_word` ``(base, i, s)``. About 99 % of normals take one word, a table
look-up, a product and a comparison; the others redraw from words of their own, so a
normal depends on ``(key, stream, counter, i)`` alone (the stream change from the earlier
Box-Muller normals is in CHANGELOG.md). ``tests/test_rng.py`` checks the distribution
(Kolmogorov-Smirnov on 10^6 draws, moments, tail frequencies against the exact normal)
and the determinism per counter.
"""

from __future__ import annotations

import math

import numpy as np

from .elementwise import HAVE_NUMBA, jitable, select

if HAVE_NUMBA:
    from numba import types as _types
    from numba.extending import overload as _overload
    from numba.extending import register_jitable as _register_jitable

__all__ = ["STREAM_RESET", "STREAM_DISTURBANCE", "STREAM_NOISE", "STREAM_RANDOMIZE", "STREAM_SENSING", "STREAM_INNER", "check_seed", "seed_key", "next_key",
           "uniform", "normal", "mix", "stream_base", "uniform_at", "word_uniform", "draw_word",
           "ziggurat_candidate", "ziggurat_wedge", "ziggurat_tail", "normal_at"]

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
    return word_uniform(mix(base + i * _GOLDEN))


@jitable
def word_uniform(w):
    """Uniform on ``(0, 1)`` from a 64-bit word (uint64): its top 53 bits, centred in their interval;
    element-wise float64."""
    return (np.float64(w >> _S11) + 0.5) * _TWO_POW_M53


@jitable
def draw_word(base, i, s):
    """Word ``s`` (uint64) of normal ``i`` (uint64, ``< 2**32``) of a :func:`stream_base`: uint64, element-wise.

    ``mix(base + (i + s 2**32) golden)``: every ``(i, s)`` gives a distinct input of :func:`mix`, and
    word 0 of normal ``i`` is the word of :func:`uniform_at` ``(base, i)``. Normal ``i`` uses words
    ``2 a`` (its ``a``-th candidate) and ``2 a + 1`` (that candidate's wedge test), and in the tail
    words ``TAIL + 2 t``, ``TAIL + 2 t + 1`` (``TAIL = 2**31``).
    """
    return mix(base + (i + (s << _S32)) * _GOLDEN)


# Ziggurat of Marsaglia & Tsang (2000) for the standard normal, 256 layers of equal area _ZIG_V:
# layer 0 is the base strip with the tail beyond _ZIG_R, layer 255 the strip above it, layer 1 the top.
_ZIG_R = 3.6541528853610088
_ZIG_V = 4.92867323399e-3
_ZIG_TAIL = np.uint64(2**31)


def _ziggurat_tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(k, w, f)`` of the 256 layers (Marsaglia & Tsang's recursion, 52-bit candidates): a candidate
    ``x = rabs w[i]`` of layer ``i`` (``rabs < 2**52``) lies under the density for sure when
    ``rabs < k[i]``; ``f[i] = exp(-x_i^2 / 2)`` at the layer's right edge ``x_i`` (``f[0] = 1``)."""
    m1 = 2.0**52
    k = np.zeros(256, dtype=np.uint64)
    w = np.zeros(256)
    f = np.zeros(256)
    dn = tn = _ZIG_R
    q = _ZIG_V / math.exp(-0.5 * dn * dn)
    k[0] = int(dn / q * m1)
    w[0], w[255] = q / m1, dn / m1
    f[0], f[255] = 1.0, math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(_ZIG_V / dn + math.exp(-0.5 * dn * dn)))
        k[i + 1] = int(dn / tn * m1)
        tn = dn
        f[i] = math.exp(-0.5 * dn * dn)
        w[i] = dn / m1
    return k, w, f


_ZIG_K, _ZIG_W, _ZIG_F = _ziggurat_tables()
_ZIG_K.flags.writeable = _ZIG_W.flags.writeable = _ZIG_F.flags.writeable = False
_MASK8 = np.uint64(0xFF)
_ONE = np.uint64(1)
_S8, _S12, _S32 = np.uint64(8), np.uint64(12), np.uint64(32)


@jitable
def ziggurat_candidate(r):
    """A ziggurat candidate from the word ``r`` (uint64): ``(z, layer, accepted)``, element-wise.

    Disjoint bits: the layer from bits 0-7, the sign from bit 8, ``rabs`` from bits 12-63
    (52 bits); ``z = +-rabs w[layer]``; ``accepted``: ``rabs < k[layer]``, the candidate lies inside
    the part of its layer that is under the density (about 99 % of candidates).
    """
    layer = r & _MASK8
    rabs = r >> _S12
    x = np.float64(np.int64(rabs)) * _ZIG_W[layer]  # rabs < 2**52: exact, and a cheaper conversion
    return select(((r >> _S8) & _ONE) != _ONE, x, -x), layer, rabs < _ZIG_K[layer]


@jitable
def ziggurat_wedge(ax, layer, u):
    """Wedge test of a candidate ``|z| = ax`` of a ``layer`` >= 1 with the uniform ``u``: its height
    ``f[layer] + u (f[layer - 1] - f[layer])`` is under the density ``exp(-ax^2 / 2)``; element-wise."""
    f0 = _ZIG_F[layer]
    return f0 + u * (_ZIG_F[layer - _ONE] - f0) < np.exp(-0.5 * ax * ax)


@jitable
def ziggurat_tail(u1, u2):
    """Marsaglia's tail method beyond ``R``: ``(R + x, accepted)`` with ``x = -log(u1) / R``,
    accepted when ``-2 log(u2) > x^2`` (then ``R + x`` is a normal conditioned on ``> R``);
    element-wise."""
    x = -np.log(u1) / _ZIG_R
    y = -np.log(u2)
    return _ZIG_R + x, y + y > x * x


def normal_at(base, i):
    """Standard normal ``i`` (uint64) of a :func:`stream_base`, by the ziggurat; element-wise float64.

    The candidates of :func:`ziggurat_candidate` from the :func:`draw_word` words ``0, 2, 4 ...``
    until one is accepted (directly, by :func:`ziggurat_wedge` with word ``2 a + 1``, or, in the base
    layer beyond ``R``, by the tail loop of :func:`ziggurat_tail` with the words ``TAIL + 2 t``,
    ``TAIL + 2 t + 1``, which keeps the sign of the candidate). One word per normal in about 99 % of
    cases. numpy: arrays, the rejected entries redrawn together; compiled scalar: the same equations
    in a loop, so both give the same values (to the last bit of ``exp``/``log``, which only decide
    the rare wedge and tail tests).
    """
    base, i = np.broadcast_arrays(np.asarray(base, dtype=np.uint64), np.asarray(i, dtype=np.uint64))
    shape = base.shape
    base, i = base.ravel(), i.ravel()
    with np.errstate(over="ignore"):
        z, layer, ok = ziggurat_candidate(draw_word(base, i, np.uint64(0)))
        z, layer = np.array(z, dtype=np.float64), np.array(layer)
        todo = np.flatnonzero(~ok)
        a = 0
        while todo.size:
            b, ii, zt, lt = base[todo], i[todo], z[todo], layer[todo]
            done = np.zeros(todo.size, dtype=bool)
            tail = lt == 0
            if tail.any():
                z[todo[tail]] = _tail(b[tail], ii[tail], zt[tail] < 0.0)
                done[tail] = True
            w = ~tail
            u = word_uniform(draw_word(b[w], ii[w], np.uint64(2 * a + 1)))
            done[w] = ziggurat_wedge(np.abs(zt[w]), lt[w], u)
            rest = todo[~done]
            a += 1
            zn, ln, okn = ziggurat_candidate(draw_word(base[rest], i[rest], np.uint64(2 * a)))
            z[rest], layer[rest] = zn, ln
            todo = rest[~okn]
    return z.reshape(shape)


def _tail(base, i, negative):
    """The tail values (numpy) of the normals ``i`` whose candidate fell beyond ``R`` in the base layer."""
    out = np.empty(base.shape)
    todo = np.arange(base.size)
    t = 0
    while todo.size:
        s = _ZIG_TAIL + np.uint64(2 * t)
        u1 = word_uniform(draw_word(base[todo], i[todo], s))
        u2 = word_uniform(draw_word(base[todo], i[todo], s + _ONE))
        v, ok = ziggurat_tail(u1, u2)
        out[todo[ok]] = np.where(negative[todo[ok]], -v[ok], v[ok])
        todo = todo[~ok]
        t += 1
    return out


if HAVE_NUMBA:
    @_overload(normal_at, jit_options={"error_model": "numpy"})
    def _normal_at_scalar(base, i):
        if isinstance(base, _types.Integer) and isinstance(i, _types.Integer):
            def impl(base, i):
                z, layer, ok = ziggurat_candidate(draw_word(base, i, np.uint64(0)))
                if ok:
                    return z
                return _normal_rejected(base, i, z, layer)
            return impl

    @_register_jitable(error_model="numpy")
    def _normal_rejected(base, i, z, layer):
        """The slow path of :func:`normal_at` (about 1 % of normals), out of the caller's line."""
        a = np.uint64(0)
        while True:
            if layer == 0:
                t = _ZIG_TAIL
                while True:
                    v, ok = ziggurat_tail(word_uniform(draw_word(base, i, t)), word_uniform(draw_word(base, i, t + _ONE)))
                    if ok:
                        return -v if z < 0.0 else v
                    t = t + _ONE + _ONE
            if ziggurat_wedge(abs(z), layer, word_uniform(draw_word(base, i, a + a + _ONE))):
                return z
            a = a + _ONE
            z, layer, ok = ziggurat_candidate(draw_word(base, i, a + a))
            if ok:
                return z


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
    """Standard normal draws, ``(E, n)`` float64: normal ``i`` is :func:`normal_at` ``(base, i)``
    (the ziggurat on the words of the environment's ``(key, stream, counter)``).

    Args: as :func:`uniform`'s.
    """
    keys = np.asarray(keys, dtype=np.uint64)
    counter = np.asarray(counter, dtype=np.uint64)
    with np.errstate(over="ignore"):
        base = stream_base(keys, counter, np.uint64(stream))
    return normal_at(base[..., None], np.arange(n, dtype=np.uint64))
