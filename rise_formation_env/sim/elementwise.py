"""Element-wise helpers shared by the numpy and the compiled (numba) paths.

Every equation of the plant path (:mod:`.dynamics`, :mod:`.rng`,
:mod:`.reference`, :mod:`.formation`, :mod:`.obstacles`) is written once, as a
function decorated with :func:`jitable`: plain Python that the numpy backend
calls on arrays (``(...)``-shaped, broadcasting) and that numba compiles when a
kernel calls it on scalars (``numba.extending.register_jitable``). Such a
function may use arithmetic, ``np.sqrt``/``np.sin``/``np.cos``/``np.arctan2``/
``np.log``/``np.abs`` and the helpers below, but no ``if`` on its arguments and
no array construction: a branch is a :func:`select`.

The helpers below are the few whose scalar (compiled) and array (numpy) forms
differ; each is a plain numpy function with a scalar implementation registered
by ``numba.extending.overload`` (branchy, cheaper, same value):

=====================  ==========================================  ======================================
helper                 numpy (arrays, plain Python)                compiled scalar
=====================  ==========================================  ======================================
``atan2(y, x)``        :func:`atan2_terms` (no division warnings)  :func:`atan2_terms` (fdlibm's method)
``wrap_angle(a)``      ``arctan2(sin a, cos a)``                   identity on ``[-pi, pi]``, else atan2
``sign(x)``            ``np.sign``                                 ``1.0 / -1.0 / x`` (0, -0, nan kept)
``clip(x, lo, hi)``    ``np.minimum(np.maximum(x, lo), hi)``       two comparisons
``minimum(a, b)``      ``np.minimum``                              nan-propagating compare
``maximum(a, b)``      ``np.maximum``                              nan-propagating compare
``select(c, a, b)``    ``np.where(c, a, b)``                       ``a if c else b``
``sincos_near``        ``(sin th2, cos th2)``                      angle addition from ``(sin th, cos th)``
``sigmoid(x)``         ``0.5 (1 + tanh(x/2))``                     ``1 / (1 + exp(-x))`` (cheaper)
``smoothstep(x)``      clipped ``x^2 (3 - 2x)``                    same, scalar clip
=====================  ==========================================  ======================================

The scalar forms keep numpy's semantics: ``nan`` propagates through
:func:`minimum`/:func:`maximum`/:func:`clip`, ``sign(nan) = nan``,
``sign(0) = 0``. ``wrap_angle``, ``sincos_near`` and ``sigmoid`` differ from
their array forms by rounding only (the compiled kernels are checked against
numpy to ~1e-9, not bit for bit).

The same helpers serve the plant's equations (:mod:`.dynamics`,
:mod:`.formation`, ...) and the control laws
(:mod:`rise_formation_env.controllers.laws`); the equation-level tests
(``tests/test_equations.py``, ``tests/test_law_equations.py``) compare the
scalar call, the array call and the compiled call of each equation.

Cache note: numba's on-disk cache of a kernel is invalidated by a change of
the kernel's own source file only. A compiled kernel that calls equations of
other modules is therefore declared with ``cached_njit(depends=...)``
(:mod:`.numba_cache`), whose cache folder is keyed by the contents of those
modules.

Without numba (it is a core dependency, but the numpy reference must not need
it) :func:`jitable` is the identity.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["HAVE_NUMBA", "jitable", "atan2", "atan2_terms", "wrap_angle", "sign", "minimum", "maximum", "clip", "select", "sincos_near",
           "sigmoid", "smoothstep"]

try:
    from numba import types as _types
    from numba.extending import overload as _overload
    from numba.extending import register_jitable as _register_jitable

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a core dependency
    HAVE_NUMBA = False


#: compiler options of every equation and helper: numpy's error model (x / 0 is inf or nan, as in
#: numpy, not an exception; no zero-division branches in the hot loop)
_JIT_OPTIONS = {"error_model": "numpy"}


def jitable(fn=None, *, inline: bool = False):
    """Mark ``fn`` as one equation: plain Python on arrays, compiled inline when a kernel calls it.

    ``numba.extending.register_jitable`` (the identity without numba). The
    function keeps its name, docstring and behaviour in Python.

    ``@jitable(inline=True)``: inlined into the calling kernel at numba-IR level (for the large
    equations that LLVM would otherwise leave as a call in the innermost loop, e.g. :func:`.dynamics.rk4_plant`).
    """
    if fn is None:
        return lambda f: jitable(f, inline=inline)
    if not HAVE_NUMBA:
        return fn
    return _register_jitable(**_JIT_OPTIONS, **({"inline": "always"} if inline else {}))(fn)


def wrap_angle(a):
    """Wrap angles to ``[-pi, pi]`` (element-wise, any shape), rad.

    numpy: ``arctan2(sin a, cos a)``; compiled scalar: the identity inside
    ``[-pi, pi]`` (where ``atan2(sin a, cos a)`` is ``a`` up to the last bit),
    else the same ``atan2``.
    """
    return np.arctan2(np.sin(a), np.cos(a))


def sign(x):
    """``np.sign`` (0, -0 and nan map to themselves), element-wise."""
    return np.sign(x)


def clip(x, lo, hi):
    """``min(max(x, lo), hi)`` element-wise (``np.clip``'s value; nan propagates)."""
    return np.minimum(np.maximum(x, lo), hi)


def minimum(a, b):
    """``np.minimum`` (nan propagates); broadcastable shapes."""
    return np.minimum(a, b)


def maximum(a, b):
    """``np.maximum`` (nan propagates); broadcastable shapes."""
    return np.maximum(a, b)


def select(cond, a, b):
    """``a`` where ``cond`` else ``b`` (``np.where``); the branch of a :func:`jitable` equation."""
    return np.where(cond, a, b)


def sincos_near(s, c, th, th2):
    """``(sin th2, cos th2)``, given ``(s, c) = (sin th, cos th)`` for a nearby ``th``.

    numpy: ``np.sin(th2), np.cos(th2)`` (``s``, ``c``, ``th`` unused). Compiled
    scalar: for ``|th2 - th| < 0.05`` the angle-addition formulas with short
    Taylor series of ``sin d``, ``cos d`` (``d = th2 - th`` is exact for nearby
    angles; truncation < 1e-18), else libm. Saves three of the four ``sincos``
    of an RK4 step; agrees with numpy's to ~1e-16.
    """
    return np.sin(th2), np.cos(th2)


# fdlibm's s_atan.c: atan(x) = atanhi[k] + atan((x - c_k) / (1 + c_k x)) on four intervals, and the
# odd polynomial of degree 21 on |u| < 7/16
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01,
            1.57079632679489655800e+00)
_ATAN_LO = (2.26987774529616870924e-17, 3.06161699786838301793e-17, 1.39033110312309984516e-17,
            6.12323399573676603587e-17)
_AT0, _AT1, _AT2, _AT3 = 3.33333333333329318027e-01, -1.99999999998764832476e-01, 1.42857142725034663711e-01, \
    -1.11111104054623557880e-01
_AT4, _AT5, _AT6, _AT7 = 9.09088713343650656196e-02, -7.69187620504482999495e-02, 6.66107313738753120669e-02, \
    -5.83357013379057348645e-02
_AT8, _AT9, _AT10 = 4.97687799461593236017e-02, -3.65315727442169155270e-02, 1.62858201153657823623e-02
_PI_HI, _PI_LO = 3.1415926535897931160e+00, 1.2246467991473531772e-16


def atan2_terms(y, x):
    """``atan2(y, x)`` in ``[-pi, pi]`` (rad), element-wise: fdlibm's method, branch-free (the equation of
    :func:`atan2`, which numpy calls with its division warnings off).

    ``t = |y| / |x|`` (0 when ``y = 0``), fdlibm's ``atan(t)`` (reduction to ``|u| < 7/16`` by one
    of ``(2t - 1)/(2 + t)``, ``(t - 1)/(t + 1)``, ``(t - 1.5)/(1 + 1.5 t)``, ``-1/t``, then its
    polynomial and the table ``atanhi + atanlo``), then the quadrant. Within 2 ulp of libm's
    ``atan2``; the same arithmetic in both backends, so numpy and the compiled kernels agree bit for
    bit, at a fraction of libm's cost in the kernels (no call, no slow path). ``nan`` propagates;
    ``atan2(+-0, x)`` is 0 for ``x >= 0`` and ``pi`` for ``x < 0``; two infinite arguments give ``nan``.
    """
    ax, ay = np.abs(x), np.abs(y)
    t = ay / select(ay == 0.0, 1.0 + ax, ax)
    r0, r1, r2, r3 = t < 0.4375, t < 0.6875, t < 1.1875, t < 2.4375
    num = select(r0, t, select(r1, 2.0 * t - 1.0, select(r2, t - 1.0, select(r3, t - 1.5, -1.0))))
    den = select(r0, 1.0, select(r1, 2.0 + t, select(r2, t + 1.0, select(r3, 1.0 + 1.5 * t, t))))
    hi = select(r0, 0.0, select(r1, _ATAN_HI[0], select(r2, _ATAN_HI[1], select(r3, _ATAN_HI[2], _ATAN_HI[3]))))
    lo = select(r0, 0.0, select(r1, _ATAN_LO[0], select(r2, _ATAN_LO[1], select(r3, _ATAN_LO[2], _ATAN_LO[3]))))
    u = num / den
    z = u * u
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    a = hi - ((u * (s1 + s2) - lo) - u)  # fdlibm: atanhi - ((u (s1 + s2) - atanlo) - u); u - u (s1 + s2) on the first
    a = select(x < 0.0, _PI_HI - (a - _PI_LO), a)
    return select(y < 0.0, -a, a)


def sigmoid(x):
    """Logistic sigmoid ``0.5 (1 + tanh(x/2))`` (overflow-safe); any shape."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def smoothstep(x):
    """``S(x) = x^2 (3 - 2x)`` on ``[0, 1]``, clipped outside (C^1, ``S(0) = 0``, ``S(1) = 1``); any shape."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


atan2_terms = jitable(atan2_terms)


def atan2(y, x):
    """``atan2(y, x)`` (rad) by :func:`atan2_terms` (fdlibm's method): numpy without the division warnings
    of ``y / 0``; the compiled scalar form calls the same equation. Bit-identical in both backends,
    within 1 ulp of libm's in tests."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return atan2_terms(y, x)


if HAVE_NUMBA:
    _PI = math.pi

    def _scalar(*tys) -> bool:
        return all(isinstance(t, (_types.Number, _types.Boolean)) for t in tys)

    @_overload(wrap_angle, jit_options=_JIT_OPTIONS)
    def _wrap_angle_scalar(a):
        if isinstance(a, _types.Float):
            def impl(a):
                if a >= -_PI and a <= _PI:
                    return a
                return math.atan2(math.sin(a), math.cos(a))
            return impl

    @_overload(atan2, jit_options=_JIT_OPTIONS)
    def _atan2_scalar(y, x):
        if _scalar(y, x):
            def impl(y, x):
                return atan2_terms(y, x)
            return impl

    @_overload(sign, jit_options=_JIT_OPTIONS)
    def _sign_scalar(x):
        if isinstance(x, _types.Float):
            def impl(x):
                if x > 0.0:
                    return 1.0
                if x < 0.0:
                    return -1.0
                return x
            return impl

    @_overload(clip, jit_options=_JIT_OPTIONS)
    def _clip_scalar(x, lo, hi):
        if isinstance(x, (_types.Float, _types.Integer)):
            def impl(x, lo, hi):
                if x < lo:
                    x = lo
                if x > hi:
                    x = hi
                return x
            return impl

    @_overload(select, jit_options=_JIT_OPTIONS)
    def _select_scalar(cond, a, b):
        if isinstance(cond, _types.Boolean):
            def impl(cond, a, b):
                return a if cond else b
            return impl

    @_overload(sincos_near, jit_options=_JIT_OPTIONS)
    def _sincos_near_scalar(s, c, th, th2):
        if isinstance(th2, _types.Float):
            def impl(s, c, th, th2):
                d = th2 - th
                if abs(d) < 0.05:
                    d2 = d * d
                    sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
                    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0 - d2 * (1.0 / 40320.0))))
                    return s * cd + c * sd, c * cd - s * sd
                return math.sin(th2), math.cos(th2)
            return impl

    @_overload(minimum)
    def _minimum_scalar(a, b):
        if _scalar(a, b):
            def impl(a, b):
                if a != a or b != b:
                    return a + b
                return a if a < b else b
            return impl

    @_overload(maximum)
    def _maximum_scalar(a, b):
        if _scalar(a, b):
            def impl(a, b):
                if a != a or b != b:
                    return a + b
                return a if a > b else b
            return impl

    @_overload(sigmoid, jit_options=_JIT_OPTIONS)
    def _sigmoid_scalar(x):
        if _scalar(x):
            def impl(x):  # libm's tanh costs ~3 exps; equal to the array form up to rounding
                return 1.0 / (1.0 + math.exp(-x))
            return impl

    @_overload(smoothstep)
    def _smoothstep_scalar(x):
        if _scalar(x):
            def impl(x):
                y = minimum(maximum(x, 0.0), 1.0)  # nan stays nan
                return y * y * (3.0 - 2.0 * y)
            return impl
