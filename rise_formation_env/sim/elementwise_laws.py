"""One definition per law for both backends: numba-compilable functions that stay plain Python.

A control law written with :func:`jitable` is an ordinary Python function:
called with numpy arrays it computes elementwise over any batch shape (the
numpy policies, :mod:`rise_formation_env.controllers.policies`), and numba compiles the *same* function
into the scalar control-sample kernel (:mod:`rise_formation_env.controllers.sample_kernel`) when a compiled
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
:func:`wrap_angle` *    ``atan2(sin a, cos a)``     identity on ``[-pi, pi]``
:func:`sign` *         ``np.sign``                 branches (nan kept)
:func:`minimum`        ``np.minimum``              nan-propagating compare
:func:`maximum`        ``np.maximum``              nan-propagating compare
:func:`clip` *         ``min(max(x, lo), hi)``     branches (nan kept)
:func:`sigmoid`        ``0.5 (1 + tanh(x/2))``     ``1 / (1 + exp(-x))`` (cheaper)
:func:`smoothstep`     clipped ``x² (3 - 2x)``     same, scalar clip
:func:`select` *       ``np.where``                ``a if c else b``
=====================  ==========================  ===============================

``*``: defined once in :mod:`rise_formation_env.sim.elementwise` (shared with the env's
equations) and re-exported here.

The two forms of ``wrap_angle`` and ``sigmoid`` differ by rounding only (the
compiled kernels are checked against numpy to ~1e-9, not bit for bit).

Cache note: numba's on-disk cache of a kernel is invalidated by a change of
the kernel's own source file only. A compiled kernel that calls laws from
other modules is therefore declared with ``cached_njit(depends=...)``
(:mod:`rise_formation_env.sim.numba_cache`), whose cache folder is keyed by the
contents of those modules.
"""

from __future__ import annotations

import math

import numpy as np

# the helpers shared with the env's equations are defined once, in rise_formation_env.sim.elementwise
from .elementwise import HAVE_NUMBA, clip, jitable, select, sign, wrap_angle

if HAVE_NUMBA:
    from numba import types as _types
    from numba.extending import overload as _overload

__all__ = ["HAVE_NUMBA", "jitable", "wrap_angle", "sign", "minimum", "maximum", "clip", "sigmoid", "smoothstep",
           "select"]


def minimum(a, b):
    """``np.minimum`` (nan propagates); broadcastable shapes."""
    return np.minimum(a, b)


def maximum(a, b):
    """``np.maximum`` (nan propagates); broadcastable shapes."""
    return np.maximum(a, b)


def sigmoid(x):
    """Logistic sigmoid ``0.5 (1 + tanh(x/2))`` (overflow-safe); any shape."""
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def smoothstep(x):
    """``S(x) = x² (3 - 2x)`` on ``[0, 1]``, clipped outside (C¹, ``S(0) = 0``, ``S(1) = 1``); any shape."""
    x = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


if HAVE_NUMBA:
    def _scalar(*tys) -> bool:
        return all(isinstance(t, (_types.Number, _types.Boolean)) for t in tys)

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
                y = minimum(maximum(x, 0.0), 1.0)  # nan stays nan
                return y * y * (3.0 - 2.0 * y)
            return impl
