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

__all__ = ["HAVE_NUMBA", "jitable", "wrap_angle", "sign", "minimum", "maximum", "clip", "select", "sincos_near",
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


def sigmoid(x):
    """Logistic sigmoid ``0.5 (1 + tanh(x/2))`` (overflow-safe); any shape."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def smoothstep(x):
    """``S(x) = x^2 (3 - 2x)`` on ``[0, 1]``, clipped outside (C^1, ``S(0) = 0``, ``S(1) = 1``); any shape."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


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
