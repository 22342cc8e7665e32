"""Robot plant: front-point kinematics (2) and reduced torque dynamics (3).

Every robot ``j`` has the state ``q = (x, y, theta)`` of its *front point*, a
distance ``d`` ahead of the axle centre, and body velocities
``vbar = (v, omega)``. The plant is (MODEL.md, Fierro-Lewis model)::

    qdot = S(q) vbar                                   (2)
    Mbar vbar_dot + Vm(vbar) vbar + F(vbar) + tau_d = Bbar tau     (3)

with ``Mbar = diag(m, I - m d^2)`` (mass on the axle, ``Vm = 0``) or, with a
centre-of-mass offset ``a`` ahead of the axle, ``Mbar = diag(m, I_c + m a^2)``
and ``Vm = m a omega [[0, -1], [1, 0]]``; ``Bbar = (1/r) [[1, 1], [R, -R]]``;
friction ``F = [mu1 sgn v + mu2 v, mu3 sgn omega + mu4 omega]`` (Table I).

All functions are pure numpy over arrays shaped ``(..., N, k)``: the same code
steps one environment or a batch of thousands. The 2x2 algebra is written out
so that results do not depend on the batch size (bit for bit).

The equations themselves are the :func:`~rise_formation_env.elementwise.jitable`
scalar functions :func:`point_velocity` (2), :func:`coriolis_terms`,
:func:`friction_terms`, :func:`body_inputs`, :func:`wheel_torque_pair`,
:func:`body_acceleration` (3), :func:`plant_rates` (2)-(3), :func:`rk4_plant`, :func:`rk4_plant_heading`
and :func:`pi_velocity_loop`:
the array functions below call them on arrays, the compiled kernel
(:mod:`.step_kernel`) on scalars.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .elementwise import clip, jitable, select, sign, sincos_near

__all__ = [
    "PlantParams",
    "front_point_kinematics",
    "inertia_diag",
    "coriolis_matrix",
    "coriolis_force",
    "friction_force",
    "input_transform",
    "wheel_torques",
    "body_accelerations",
    "rk4_step",
    "kinetic_energy",
    "point_velocity",
    "plant_rates",
    "coriolis_coefficient",
    "coriolis_terms",
    "friction_terms",
    "body_inputs",
    "wheel_torque_pair",
    "body_acceleration",
    "rk4_plant",
    "rk4_plant_heading",
    "pi_velocity_loop",
]


# ---------------------------------------------------------------------------
# The equations (element-wise; scalars in the kernel, arrays here)
# ---------------------------------------------------------------------------


@jitable
def point_velocity(s, c, v, w, ahead):
    """Eq. (2): velocity ``(v c - ahead w s, v s + ahead w c)`` (m/s) of the robot point ``ahead`` m in front
    of the axle centre; element-wise.

    ``s``, ``c``: sin and cos of the heading (or of any angle: the velocity in axes rotated by it);
    ``v`` (m/s), ``w`` (rad/s). ``ahead = d``: the front point's ``(xdot, ydot)`` of (2) (``thdot = w``);
    ``ahead = d - body_offset``: the collision disc's centre.
    """
    return v * c - ahead * w * s, v * s + ahead * w * c


@jitable
def coriolis_coefficient(w, m, a):
    """The entry ``c = m a w`` of ``Vm(vbar) = c [[0, -1], [1, 0]]`` of eq. (3) (kg m/s); zero for ``a = 0``."""
    return m * a * w


@jitable
def coriolis_terms(v, w, m, a):
    """``Vm(vbar) vbar`` of eq. (3): ``m a w (-w, v)`` (N, N m); zero for ``a = 0``. Element-wise."""
    c = coriolis_coefficient(w, m, a)
    return -c * w, c * v


@jitable
def friction_terms(v, w, mu1, mu2, mu3, mu4):
    """Friction ``F(vbar)`` of Table I: ``(mu1 sgn v + mu2 v, mu3 sgn w + mu4 w)`` (N, N m). Element-wise."""
    return mu1 * sign(v) + mu2 * v, mu3 * sign(w) + mu4 * w


@jitable
def body_inputs(tau_r, tau_l, R, r):
    """``tau_bar = Bbar tau`` of eq. (3): ``((tau_R + tau_L)/r, R (tau_R - tau_L)/r)`` (N, N m)."""
    return (tau_r + tau_l) / r, R * (tau_r - tau_l) / r


@jitable
def wheel_torque_pair(f, n, R, r):
    """``tau = Bbar^-1 tau_bar``: ``(r/2 (f + n/R), r/2 (f - n/R))`` (N m) from force ``f``, moment ``n``."""
    return 0.5 * r * (f + n / R), 0.5 * r * (f - n / R)


@jitable
def body_acceleration(v, w, tb0, tb1, td0, td1, m, m22, a, mu1, mu2, mu3, mu4):
    """Eq. (3) solved for ``vbar_dot``: ``Mbar^-1 (tau_bar - tau_d - Vm vbar - F)`` (m/s^2, rad/s^2).

    ``Mbar^-1 = diag(1/m, 1/m22)`` as written: the compiled RK4 step computes the two reciprocals once
    for its four stages (the same expression, hoisted), not eight divisions."""
    c0, c1 = coriolis_terms(v, w, m, a)
    f0, f1 = friction_terms(v, w, mu1, mu2, mu3, mu4)
    return (tb0 - td0 - c0 - f0) * (1.0 / m), (tb1 - td1 - c1 - f1) * (1.0 / m22)


@jitable(inline=True)
def plant_rates(s, c, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2, mu3, mu4):
    """Right-hand side of (2)-(3): ``(xdot, ydot, thdot, vdot, wdot)`` with ``(s, c)`` the sin and cos of the
    heading (:func:`point_velocity` with ``ahead = d``, ``thdot = w``, :func:`body_acceleration`); element-wise."""
    xd, yd = point_velocity(s, c, v, w, d)
    vd, wd = body_acceleration(v, w, tb0, tb1, td0, td1, m, m22, a, mu1, mu2, mu3, mu4)
    return xd, yd, w, vd, wd


@jitable(inline=True)
def rk4_plant_heading(x, y, th, s1, c1, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2, mu3, mu4, dt):
    """One classical RK4 step of (2)-(3) with the inputs held, given ``(s1, c1) = (sin th, cos th)``;
    element-wise.

    Args: pose ``(x, y, th)`` (m, m, rad) and the sin and cos of ``th``, body velocities ``(v, w)``,
    input ``tau_bar = (tb0, tb1)`` and disturbance ``(td0, td1)`` (N, N m), plant parameters
    (:class:`PlantParams`), step ``dt`` (s).

    Returns:
        ``(x, y, th, v, w, sin th, cos th)`` after ``dt`` (heading not wrapped; its sin and cos by
        :func:`~.elementwise.sincos_near` from ``(s1, c1)``: the next step's, and the sensing's, without
        another ``sin``/``cos`` in the compiled kernel).
    """
    h = 0.5 * dt
    xa, ya, ta, va, wa = plant_rates(s1, c1, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2, mu3, mu4)
    s2, c2 = sincos_near(s1, c1, th, th + h * ta)
    xb, yb, tb, vb, wb = plant_rates(s2, c2, v + h * va, w + h * wa, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2, mu3,
                                     mu4)
    s3, c3 = sincos_near(s1, c1, th, th + h * tb)
    xc, yc, tc, vc, wc = plant_rates(s3, c3, v + h * vb, w + h * wb, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2, mu3,
                                     mu4)
    s4, c4 = sincos_near(s1, c1, th, th + dt * tc)
    xd, yd, td, vd, wd = plant_rates(s4, c4, v + dt * vc, w + dt * wc, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2,
                                     mu3, mu4)
    k = dt / 6.0
    th_n = th + k * (ta + 2.0 * tb + 2.0 * tc + td)
    s_n, c_n = sincos_near(s1, c1, th, th_n)
    return (x + k * (xa + 2.0 * xb + 2.0 * xc + xd), y + k * (ya + 2.0 * yb + 2.0 * yc + yd), th_n,
            v + k * (va + 2.0 * vb + 2.0 * vc + vd), w + k * (wa + 2.0 * wb + 2.0 * wc + wd), s_n, c_n)


@jitable(inline=True)
def rk4_plant(x, y, th, v, w, tb0, tb1, td0, td1, m, m22, a, d, mu1, mu2, mu3, mu4, dt):
    """One classical RK4 step of (2)-(3) with the inputs held; element-wise: :func:`rk4_plant_heading`
    with ``sin th``, ``cos th``.

    Args: pose ``(x, y, th)`` (m, m, rad), body velocities ``(v, w)``, input
    ``tau_bar = (tb0, tb1)`` and disturbance ``(td0, td1)`` (N, N m), plant
    parameters (:class:`PlantParams`), step ``dt`` (s).

    Returns:
        ``(x, y, th, v, w)`` after ``dt`` (heading not wrapped).
    """
    x, y, th, v, w, _, _ = rk4_plant_heading(x, y, th, np.sin(th), np.cos(th), v, w, tb0, tb1, td0, td1, m, m22, a,
                                             d, mu1, mu2, mu3, mu4, dt)
    return x, y, th, v, w


@jitable
def pi_velocity_loop(vc, wc, v, w, iv, iw, m, m22, R, r, kp, ki, dt, tau_max):
    """Built-in PI velocity loop of ``action.mode: velocity``, one physics step; element-wise.

    ``tau_bar = Mbar (kp e + ki (int e + e dt))`` with ``e = (v_c, w_c) - (v, w)``
    and the nominal ``Mbar = diag(m, m22)``; wheel torques clipped to
    ``tau_max``; the integrals ``(iv, iw)`` do not wind up while saturated.

    Returns:
        ``(tau_R, tau_L, iv', iw', saturated)`` (N m, N m, m, rad, bool).
    """
    e0, e1 = vc - v, wc - w
    f = m * (kp * e0 + ki * (iv + e0 * dt))
    n = m22 * (kp * e1 + ki * (iw + e1 * dt))
    u0, u1 = wheel_torque_pair(f, n, R, r)
    sat = (np.abs(u0) > tau_max) | (np.abs(u1) > tau_max)
    return (clip(u0, -tau_max, tau_max), clip(u1, -tau_max, tau_max), select(sat, iv, iv + e0 * dt),
            select(sat, iw, iw + e1 * dt), sat)


@dataclass(frozen=True)
class PlantParams:
    """Per-robot plant parameters as arrays (built once from the config).

    Attributes:
        m: ``(N,)`` mass, kg.
        m22: ``(N,)`` second diagonal entry of ``Mbar`` (``I - m d^2`` or ``I_c + m a^2``), kg m^2.
        a: ``(N,)`` centre-of-mass offset ahead of the axle, m (0: Fierro-Lewis).
        d: ``(N,)`` front-point distance, m.
        R: ``(N,)`` half axle length, m.
        r: ``(N,)`` wheel radius, m.
        mu: ``(N, 4)`` friction coefficients ``mu1..mu4`` (zeros with friction off).
    """

    m: np.ndarray
    m22: np.ndarray
    a: np.ndarray
    d: np.ndarray
    R: np.ndarray
    r: np.ndarray
    mu: np.ndarray


def front_point_kinematics(q: np.ndarray, vel: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Eq. (2): ``qdot = S(q) vbar`` for the front point.

    Args:
        q: ``(..., N, 3)`` poses ``(x, y, theta)``.
        vel: ``(..., N, 2)`` body velocities ``(v, omega)``.
        d: ``(N,)`` front-point distance (m).

    Returns:
        ``(..., N, 3)``: ``(v cos th - d omega sin th, v sin th + d omega cos th, omega)``.
    """
    th = q[..., 2]
    w = vel[..., 1]
    return np.stack((*point_velocity(np.sin(th), np.cos(th), vel[..., 0], w, d), w), axis=-1)


def inertia_diag(p: PlantParams) -> np.ndarray:
    """Diagonal of ``Mbar`` (eq. 3), ``(N, 2)``: ``(m, m22)``."""
    return np.stack((p.m, p.m22), axis=-1)


def coriolis_matrix(vel: np.ndarray, p: PlantParams) -> np.ndarray:
    """``Vm(vbar)`` of eq. (3), ``(..., N, 2, 2)``: ``m a omega [[0, -1], [1, 0]]``.

    Zero for the Fierro-Lewis model (``a = 0``). Skew-symmetric, so with the
    constant ``Mbar``, ``d/dt Mbar - 2 Vm`` is skew-symmetric.
    """
    c = coriolis_coefficient(vel[..., 1], p.m, p.a)
    z = np.zeros_like(c)
    return np.stack((np.stack((z, -c), -1), np.stack((c, z), -1)), -2)


def coriolis_force(vel: np.ndarray, p: PlantParams) -> np.ndarray:
    """``Vm(vbar) vbar`` (eq. 3), ``(..., N, 2)``: ``m a omega (-omega, v)``."""
    return np.stack(coriolis_terms(vel[..., 0], vel[..., 1], p.m, p.a), axis=-1)


def friction_force(vel: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Friction ``Fbar(vbar)`` of Section IV / Table I, ``(..., N, 2)``.

    ``[mu1 sgn v + mu2 v, mu3 sgn omega + mu4 omega]`` with ``mu`` of shape ``(N, 4)``.
    """
    return np.stack(friction_terms(vel[..., 0], vel[..., 1], mu[..., 0], mu[..., 1], mu[..., 2], mu[..., 3]), axis=-1)


def input_transform(tau: np.ndarray, R: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``tau_bar = Bbar tau`` with ``Bbar = (1/r)[[1, 1], [R, -R]]`` (eq. 3).

    Args:
        tau: ``(..., N, 2)`` wheel torques ``(tau_R, tau_L)`` in N m.
        R, r: ``(N,)`` half axle length and wheel radius (m).

    Returns:
        ``(..., N, 2)``: force (N) and moment (N m) on the body.
    """
    return np.stack(body_inputs(tau[..., 0], tau[..., 1], R, r), axis=-1)


def wheel_torques(tau_bar: np.ndarray, R: np.ndarray | float, r: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`input_transform`: ``tau = Bbar^-1 tau_bar``, ``(..., 2)``.

    The paper's controllers compute ``tau_bar``; a policy's action is ``tau``.
    """
    return np.stack(wheel_torque_pair(tau_bar[..., 0], tau_bar[..., 1], R, r), axis=-1)


def body_accelerations(
    vel: np.ndarray, tau_bar: np.ndarray, tau_d: np.ndarray, p: PlantParams
) -> np.ndarray:
    """Solve eq. (3) for ``vbar_dot``, ``(..., N, 2)``.

    ``vbar_dot = Mbar^-1 (tau_bar - Vm vbar - F(vbar) - tau_d)``; ``tau_bar`` and
    the disturbance ``tau_d`` (added on the left of (3), as printed) are
    ``(..., N, 2)``.
    """
    mu = p.mu
    return np.stack(body_acceleration(vel[..., 0], vel[..., 1], tau_bar[..., 0], tau_bar[..., 1], tau_d[..., 0],
                                      tau_d[..., 1], p.m, p.m22, p.a, mu[..., 0], mu[..., 1], mu[..., 2], mu[..., 3]),
                    axis=-1)


def rk4_step(
    q: np.ndarray, vel: np.ndarray, tau_bar: np.ndarray, tau_d: np.ndarray, p: PlantParams, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """One classical Runge-Kutta step of (2)-(3) with inputs held (zero-order hold).

    Args:
        q: ``(..., N, 3)`` poses; vel: ``(..., N, 2)`` body velocities.
        tau_bar, tau_d: ``(..., N, 2)`` input and disturbance, constant over the step.
        p: plant parameters; dt: step in s.

    Returns:
        ``(q_next, vel_next)``; headings are not wrapped (the state is continuous).
    """
    mu = p.mu
    x, y, th, v, w = rk4_plant(q[..., 0], q[..., 1], q[..., 2], vel[..., 0], vel[..., 1], tau_bar[..., 0],
                               tau_bar[..., 1], tau_d[..., 0], tau_d[..., 1], p.m, p.m22, p.a, p.d, mu[..., 0],
                               mu[..., 1], mu[..., 2], mu[..., 3], dt)
    return np.stack((x, y, th), axis=-1), np.stack((v, w), axis=-1)


def kinetic_energy(vel: np.ndarray, p: PlantParams) -> np.ndarray:
    """``1/2 vbar^T Mbar vbar``, ``(..., N)`` in J."""
    return 0.5 * (p.m * vel[..., 0] ** 2 + p.m22 * vel[..., 1] ** 2)
