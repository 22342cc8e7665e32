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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
]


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
    c, s = np.cos(th), np.sin(th)
    v, w = vel[..., 0], vel[..., 1]
    return np.stack((v * c - d * w * s, v * s + d * w * c, w), axis=-1)


def inertia_diag(p: PlantParams) -> np.ndarray:
    """Diagonal of ``Mbar`` (eq. 3), ``(N, 2)``: ``(m, m22)``."""
    return np.stack((p.m, p.m22), axis=-1)


def coriolis_matrix(vel: np.ndarray, p: PlantParams) -> np.ndarray:
    """``Vm(vbar)`` of eq. (3), ``(..., N, 2, 2)``: ``m a omega [[0, -1], [1, 0]]``.

    Zero for the Fierro-Lewis model (``a = 0``). Skew-symmetric, so with the
    constant ``Mbar``, ``d/dt Mbar - 2 Vm`` is skew-symmetric.
    """
    c = p.m * p.a * vel[..., 1]
    z = np.zeros_like(c)
    return np.stack((np.stack((z, -c), -1), np.stack((c, z), -1)), -2)


def coriolis_force(vel: np.ndarray, p: PlantParams) -> np.ndarray:
    """``Vm(vbar) vbar`` (eq. 3), ``(..., N, 2)``: ``m a omega (-omega, v)``."""
    c = p.m * p.a * vel[..., 1]
    return np.stack((-c * vel[..., 1], c * vel[..., 0]), axis=-1)


def friction_force(vel: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Friction ``Fbar(vbar)`` of Section IV / Table I, ``(..., N, 2)``.

    ``[mu1 sgn v + mu2 v, mu3 sgn omega + mu4 omega]`` with ``mu`` of shape ``(N, 4)``.
    """
    v, w = vel[..., 0], vel[..., 1]
    return np.stack(
        (mu[..., 0] * np.sign(v) + mu[..., 1] * v, mu[..., 2] * np.sign(w) + mu[..., 3] * w), axis=-1
    )


def input_transform(tau: np.ndarray, R: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``tau_bar = Bbar tau`` with ``Bbar = (1/r)[[1, 1], [R, -R]]`` (eq. 3).

    Args:
        tau: ``(..., N, 2)`` wheel torques ``(tau_R, tau_L)`` in N m.
        R, r: ``(N,)`` half axle length and wheel radius (m).

    Returns:
        ``(..., N, 2)``: force (N) and moment (N m) on the body.
    """
    tr, tl = tau[..., 0], tau[..., 1]
    return np.stack(((tr + tl) / r, R * (tr - tl) / r), axis=-1)


def wheel_torques(tau_bar: np.ndarray, R: np.ndarray | float, r: np.ndarray | float) -> np.ndarray:
    """Inverse of :func:`input_transform`: ``tau = Bbar^-1 tau_bar``, ``(..., 2)``.

    The paper's controllers compute ``tau_bar``; a policy's action is ``tau``.
    """
    f, n = tau_bar[..., 0], tau_bar[..., 1]
    return np.stack((0.5 * r * (f + n / R), 0.5 * r * (f - n / R)), axis=-1)


def body_accelerations(
    vel: np.ndarray, tau_bar: np.ndarray, tau_d: np.ndarray, p: PlantParams
) -> np.ndarray:
    """Solve eq. (3) for ``vbar_dot``, ``(..., N, 2)``.

    ``vbar_dot = Mbar^-1 (tau_bar - Vm vbar - F(vbar) - tau_d)``; ``tau_bar`` and
    the disturbance ``tau_d`` (added on the left of (3), as printed) are
    ``(..., N, 2)``.
    """
    rhs = tau_bar - tau_d - coriolis_force(vel, p) - friction_force(vel, p.mu)
    return np.stack((rhs[..., 0] / p.m, rhs[..., 1] / p.m22), axis=-1)


def _plant_rhs(q, vel, tau_bar, tau_d, p):
    return front_point_kinematics(q, vel, p.d), body_accelerations(vel, tau_bar, tau_d, p)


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
    k1q, k1v = _plant_rhs(q, vel, tau_bar, tau_d, p)
    h = 0.5 * dt
    k2q, k2v = _plant_rhs(q + h * k1q, vel + h * k1v, tau_bar, tau_d, p)
    k3q, k3v = _plant_rhs(q + h * k2q, vel + h * k2v, tau_bar, tau_d, p)
    k4q, k4v = _plant_rhs(q + dt * k3q, vel + dt * k3v, tau_bar, tau_d, p)
    s = dt / 6.0
    return (
        q + s * (k1q + 2.0 * k2q + 2.0 * k3q + k4q),
        vel + s * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
    )


def kinetic_energy(vel: np.ndarray, p: PlantParams) -> np.ndarray:
    """``1/2 vbar^T Mbar vbar``, ``(..., N)`` in J."""
    return 0.5 * (p.m * vel[..., 0] ** 2 + p.m22 * vel[..., 1] ** 2)
