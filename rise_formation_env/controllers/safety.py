"""Control-barrier-function safety filter over every sensed point (not in the paper).

Used by ``nn_rise``'s ``stabilised_high_gain`` when the scenario enables
``obstacles.sensing: k_nearest`` (:mod:`rise_formation_env.sim.knn_sensing`): the
follower's control velocity ``v_c = (v_c1, ω_c)`` is changed as little as
possible so that no sensed obstacle point or robot is approached faster than a
first-order barrier allows, with the movers' own velocities.

The collision disc centre, ``ahead = d - body_offset`` m in front of the axle,
moves at ``u = (v, ahead ω)`` in body axes. A sensed point ``i`` at edge
distance ``s_i`` in direction ``n_i`` (unit, body axes), moving at ``w_i``
(its ground velocity, body axes), gets closer at ``(u - w_i)·n_i``. The barrier
``h_i = s_i - s_stop`` with ``ḣ_i >= -k_v h_i`` is the half-plane

    ``u·n_i <= b_i = w_i·n_i + k_v (s_i - s_stop)``    (:func:`barrier_bound`)

and the filter is the QP ``min |u - u_nom|²`` over all half-planes
(:func:`cbf_project`, Hildreth's dual coordinate ascent, a fixed number of
sweeps: exact for one active constraint, converging for several; with
conflicting constraints the last sweep's compromise). The result is mapped back
to ``v_c = (u_x, u_y / ahead)``. With one static obstacle this is
:func:`rise_formation_env.controllers.laws.safe_velocity_projection`.

Every function is one scalar equation that numba compiles
(``register_jitable``) and numpy evaluates on arrays (for
:func:`cbf_project` the constraint axis comes first: ``(C,)`` under numba,
``(C, ...)`` under numpy).
"""

from __future__ import annotations

import numpy as np

try:
    from numba.extending import register_jitable
except ImportError:  # pragma: no cover
    def register_jitable(fn):  # type: ignore[no-redef]
        return fn

__all__ = ["barrier_bound", "cbf_project", "filter_control_velocity", "filter_control_velocity_batch", "filter_batch"]


@register_jitable
def barrier_bound(s, nx, ny, wx, wy, k_v, s_stop, valid):
    """Right-hand side ``b = w·n + k_v (s - s_stop)`` of the half-plane ``u·n <= b``; ``+1e9`` (no
    constraint) where ``valid`` is 0. ``s`` edge distance (m), ``n`` unit direction, ``w`` the point's
    ground velocity (m/s), any broadcastable shapes."""
    b = wx * nx + wy * ny + k_v * (s - s_stop)
    return b * valid + 1.0e9 * (1.0 - valid)


@register_jitable
def cbf_project(ux, uy, nx, ny, b, sweeps):
    """``argmin |u' - u|²`` s.t. ``u'·n_i <= b_i`` (Hildreth; unit ``n_i``): returns ``(u'_x, u'_y)``.

    ``ux, uy``: nominal velocity (scalars, or arrays ``(...)``); ``nx, ny, b``:
    ``(C,)`` / ``(C, ...)`` constraints, constraint axis first; ``sweeps``: passes
    over the constraints.
    """
    lam = np.zeros_like(b)
    C = b.shape[0]
    for _ in range(sweeps):
        for i in range(C):
            new = np.maximum(lam[i] + ux * nx[i] + uy * ny[i] - b[i], 0.0)
            dl = new - lam[i]
            ux = ux - dl * nx[i]
            uy = uy - dl * ny[i]
            lam[i] = new
    return ux, uy


@register_jitable
def filter_control_velocity(vc1, wc, v, w, ahead, px, py, rvx, rvy, valid, s_min, k_v, s_stop, sweeps):
    """Safety filter on ``v_c`` from the ``k_nearest`` observation channels.

    Args:
        vc1, wc: nominal control velocity (m/s, rad/s).
        v, w: own measured velocity (the points' relative velocities are converted to ground
            velocities with it).
        ahead: disc centre ahead of the axle (m).
        px, py, rvx, rvy, valid: ``(C,)``/``(C, ...)`` sensed points: body-axes position and
            relative velocity, validity (0/1) -- both channels concatenated.
        s_min: range floor (m); k_v: barrier gain (1/s); s_stop: stop distance from the disc centre (m).
        sweeps: QP passes.

    Returns:
        ``(v_c1, ω_c)`` filtered.
    """
    s = np.maximum(np.sqrt(px * px + py * py), s_min)
    nx = px / s
    ny = py / s
    # the point's ground velocity in body axes: relative + own disc-centre velocity
    wx = rvx + v
    wy = rvy + ahead * w
    b = barrier_bound(s, nx, ny, wx, wy, k_v, s_stop, valid)
    ux, uy = cbf_project(vc1, ahead * wc, nx, ny, b, sweeps)
    return ux, uy / ahead


def _filter_batch(vc1, wc, v, w, ahead, px, py, rvx, rvy, valid, s_min, k_v, s_stop, sweeps, out):  # pragma: no cover
    """Compiled loop of :func:`filter_control_velocity` over robots: inputs ``(R,)`` and ``(R, C)``;
    writes ``out (R, 2)``."""
    for i in range(vc1.shape[0]):
        a, b = filter_control_velocity(vc1[i], wc[i], v[i], w[i], ahead, px[i], py[i], rvx[i], rvy[i], valid[i],
                                       s_min, k_v, s_stop, sweeps)
        out[i, 0] = a
        out[i, 1] = b


try:
    from ..sim.numba_cache import cached_njit

    filter_batch = cached_njit(nogil=True)(_filter_batch)
except ImportError:  # pragma: no cover
    filter_batch = None


def filter_control_velocity_batch(vc1, wc, v, w, ahead, px, py, rvx, rvy, valid, s_min, k_v, s_stop, sweeps,
                                  compiled=True):
    """:func:`filter_control_velocity` for arrays: ``vc1, wc, v, w`` ``(...)``, points ``(..., C)``.

    ``compiled``: the numba loop over robots (:func:`filter_batch`); otherwise numpy evaluates the same
    function on arrays (constraint axis moved first). Returns ``(v_c1, ω_c)`` of shape ``(...)``."""
    shape = np.shape(vc1)
    if compiled and filter_batch is not None:
        C = px.shape[-1]
        flat = lambda a: np.ascontiguousarray(np.broadcast_to(a, shape), dtype=np.float64).reshape(-1)  # noqa: E731
        pts = lambda a: np.ascontiguousarray(a, dtype=np.float64).reshape(-1, C)  # noqa: E731
        out = np.empty((flat(vc1).shape[0], 2))
        filter_batch(flat(vc1), flat(wc), flat(v), flat(w), float(ahead), pts(px), pts(py), pts(rvx), pts(rvy),
                     pts(valid), float(s_min), float(k_v), float(s_stop), int(sweeps), out)
        return out[:, 0].reshape(shape), out[:, 1].reshape(shape)
    first = lambda a: np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)  # noqa: E731
    return filter_control_velocity(vc1, wc, v, w, ahead, first(px), first(py), first(rvx), first(rvy), first(valid),
                                   s_min, k_v, s_stop, sweeps)
