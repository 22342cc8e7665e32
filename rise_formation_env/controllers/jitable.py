"""One definition per law for both backends: numba-compilable functions that stay plain Python.

A control law written with :func:`jitable` is an ordinary Python function:
called with numpy arrays it computes elementwise over any batch shape (the
numpy policies, :mod:`.policies`), and numba compiles the *same* function
into the scalar control-sample kernel (:mod:`.kernels`) when a compiled
function calls it (``numba.extending.register_jitable``). The law is
therefore written once; the equation-level tests
(``tests/test_law_equations.py``) compare the scalar call, the array call
and the compiled call of each one.

A law may use arithmetic, ``np.cos``/``np.sin``/``np.sqrt``/``np.exp``/
``np.arctan2``/``np.abs`` (numba compiles these for scalars) and the helpers
below, whose scalar and array forms differ (``@overload``): the Python body
is the numpy (array) form; numba uses the scalar body registered with
``overload``. The scalar forms keep numpy's semantics: ``nan`` propagates
through :func:`minimum`/:func:`maximum`/:func:`clip`, ``sign(nan) = nan``,
``sign(0) = 0``.

=====================  ==========================  ===============================
helper                 numpy (array) form          compiled scalar form
=====================  ==========================  ===============================
:func:`wrap`           ``atan2(sin a, cos a)``     identity on ``[-pi, pi]``
:func:`sign`           ``np.sign``                 branches (nan kept)
:func:`minimum`        ``np.minimum``              nan-propagating compare
:func:`maximum`        ``np.maximum``              nan-propagating compare
:func:`clip`           ``np.clip``                 ``minimum(maximum(x, lo), hi)``
:func:`sigmoid`        ``0.5 (1 + tanh(x/2))``     ``1 / (1 + exp(-x))`` (cheaper)
:func:`smoothstep`     clipped ``x² (3 - 2x)``     same, scalar clip
:func:`select`         ``np.where``                ``a if c else b``
=====================  ==========================  ===============================

The two forms of ``wrap`` and ``sigmoid`` differ by rounding only (the
compiled kernels are checked against numpy to ~1e-9, not bit for bit).

Cache note: numba's on-disk cache of a kernel is invalidated by a change of
the kernel's own source file only. A compiled kernel that calls laws from
other modules is therefore declared with ``cached_njit(depends=...)``
(:mod:`rise_formation_env._numba_cache`), whose cache folder is keyed by the
contents of those modules.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

try:
    from numba import types as _types
    from numba.extending import overload as _overload
    from numba.extending import register_jitable as _register_jitable

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a core dependency
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "jitable", "wrap", "sign", "minimum", "maximum", "clip", "sigmoid", "smoothstep",
           "select"]


def jitable(fn: Callable) -> Callable:
    """Register ``fn`` for numba (``register_jitable``) and return it unchanged (plain Python)."""
    if HAVE_NUMBA:
        return _register_jitable(fn)
    return fn  # pragma: no cover


# ---------------------------------------------------------------------------
# Helpers whose scalar and array forms differ
# ---------------------------------------------------------------------------


def wrap(a):
    """Angle wrapped to ``[-pi, pi]``; any shape (``formation.wrap_angle``'s formula)."""
    return np.arctan2(np.sin(a), np.cos(a))


def sign(x):
    """``np.sign`` (``sign(0) = 0``, ``sign(nan) = nan``); any shape."""
    return np.sign(x)


def minimum(a, b):
    """``np.minimum`` (nan propagates); broadcastable shapes."""
    return np.minimum(a, b)


def maximum(a, b):
    """``np.maximum`` (nan propagates); broadcastable shapes."""
    return np.maximum(a, b)


def clip(x, lo, hi):
    """``np.clip(x, lo, hi)`` = ``minimum(maximum(x, lo), hi)``; broadcastable shapes."""
    return np.clip(x, lo, hi)


def sigmoid(x):
    """Logistic sigmoid ``0.5 (1 + tanh(x/2))`` (overflow-safe); any shape."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def smoothstep(x):
    """``S(x) = x² (3 - 2x)`` on ``[0, 1]``, clipped outside (C¹, ``S(0) = 0``, ``S(1) = 1``); any shape."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def select(cond, a, b):
    """``np.where(cond, a, b)``; broadcastable shapes."""
    return np.where(cond, a, b)


if HAVE_NUMBA:
    def _scalar(*tys) -> bool:
        return all(isinstance(t, (_types.Number, _types.Boolean)) for t in tys)

    @_overload(wrap, jit_options={"error_model": "numpy"})
    def _wrap_scalar(a):
        if _scalar(a):
            def impl(a):
                if -math.pi <= a <= math.pi:
                    return a
                return math.atan2(math.sin(a), math.cos(a))
            return impl

    @_overload(sign)
    def _sign_scalar(x):
        if _scalar(x):
            def impl(x):
                if x > 0.0:
                    return 1.0
                if x < 0.0:
                    return -1.0
                if x == 0.0:
                    return 0.0
                return x + 0.0  # nan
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

    @_overload(clip)
    def _clip_scalar(x, lo, hi):
        if _scalar(x, lo, hi):
            def impl(x, lo, hi):
                return minimum(maximum(x, lo), hi)
            return impl

    @_overload(sigmoid, jit_options={"error_model": "numpy"})
    def _sigmoid_scalar(x):
        if _scalar(x):
            def impl(x):  # libm's tanh costs ~3 exps; equal to the array form up to rounding
                return 1.0 / (1.0 + math.exp(-x))
            return impl

    @_overload(smoothstep)
    def _smoothstep_scalar(x):
        if _scalar(x):
            def impl(x):
                y = minimum(maximum(x, 0.0), 1.0)
                return y * y * (3.0 - 2.0 * y)
            return impl

    @_overload(select)
    def _select_scalar(cond, a, b):
        if _scalar(cond, a, b):
            def impl(cond, a, b):
                return a if cond else b
            return impl
