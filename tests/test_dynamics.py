"""Plant (eqs. 2-3, MODEL.md): invariants of the pure dynamics and of the env's integration."""

from __future__ import annotations

import numpy as np
import pytest

from rise_formation_env.sim import dynamics as dyn
from rise_formation_env.sim.config import TABLE_I, TABLE_I_MEAN, load_scenario
from rise_formation_env.sim.core import FormationCore
from rise_formation_env.sim.formation import axle_centre

from conftest import PAPER, plant

ZERO2 = np.zeros(2)


def _run(q, vel, p, dt, n, tau_bar=None, tau_d=None):
    tau_bar = np.zeros_like(vel) if tau_bar is None else tau_bar
    tau_d = np.zeros_like(vel) if tau_d is None else tau_d
    qs, vs = [q], [vel]
    for _ in range(n):
        q, vel = dyn.rk4_step(q, vel, tau_bar, tau_d, p, dt)
        qs.append(q)
        vs.append(vel)
    return np.array(qs), np.array(vs)


# ---------------------------------------------------------------------------
# Hand-worked matrices
# ---------------------------------------------------------------------------


def test_inertia_matrix_paper_parameters_is_diag_5_2_2():
    """Mbar = diag(m, I - m d^2) = diag(5, 3 - 5 * 0.16) = diag(5, 2.2)."""
    core = FormationCore(load_scenario("paper_scenario1"))
    np.testing.assert_allclose(dyn.inertia_diag(core.params), np.tile([5.0, 2.2], (6, 1)), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(core.params.a, 0.0)


def test_inertia_matrix_com_offset_switch():
    """Mbar = diag(m, I_c + m a^2): a = 0.1, I_c = 1 -> diag(5, 1.05)."""
    core = FormationCore(load_scenario("paper_scenario1", **{"robot.com_offset": 0.1, "robot.com_inertia": 1.0}))
    np.testing.assert_allclose(dyn.inertia_diag(core.params), np.tile([5.0, 1.05], (6, 1)), atol=1e-12)


def test_friction_table_i_per_robot_and_f5_column_mean():
    core = FormationCore(load_scenario("paper_scenario1"))
    expect = [TABLE_I[n] for n in ("L", "F1", "F2", "F3", "F4")]
    # F5 is not in Table I: column mean of F1..F4, hand-worked in MODEL.md
    mean = np.mean([TABLE_I[n] for n in ("F1", "F2", "F3", "F4")], axis=0)
    np.testing.assert_allclose(mean, (0.025, 0.5125, 0.02875, 0.195), atol=1e-15)
    np.testing.assert_allclose(TABLE_I_MEAN, mean, atol=1e-15)
    np.testing.assert_allclose(core.params.mu, np.vstack(expect + [mean]), atol=1e-15)
    # paper Table I, leader column
    assert TABLE_I["L"] == (0.5, 0.75, 0.25, 0.03)
    # friction switched off -> zero coefficients in the integrated plant
    off = FormationCore(load_scenario("paper_scenario1", friction=False))
    np.testing.assert_array_equal(off.params.mu, 0.0)


def test_input_transform_hand_values_and_inverse():
    R, r = PAPER["R"], PAPER["r"]
    # Bbar = (1/r) [[1, 1], [R, -R]]: tau = (1, 0) -> (12.5 N, 2.1875 N m)
    np.testing.assert_allclose(dyn.input_transform(np.array([1.0, 0.0]), R, r), [12.5, 2.1875])
    np.testing.assert_allclose(dyn.input_transform(np.array([2.0, -1.0]), R, r), [12.5, 6.5625])
    rng = np.random.default_rng(0)
    tau = rng.normal(size=(7, 3, 2)) * 5
    Rv, rv = np.full(3, R), np.full(3, r)
    np.testing.assert_allclose(dyn.wheel_torques(dyn.input_transform(tau, Rv, rv), Rv, rv), tau, atol=1e-12)
    np.testing.assert_allclose(dyn.input_transform(dyn.wheel_torques(tau, Rv, rv), Rv, rv), tau, atol=1e-12)
    # the matrix form: Bbar^-1 Bbar = I
    B = np.array([[1, 1], [R, -R]]) / r
    Binv = np.stack([dyn.wheel_torques(np.eye(2)[k], R, r) for k in range(2)], axis=1)
    np.testing.assert_allclose(Binv @ B, np.eye(2), atol=1e-12)


def test_env_step_matches_hand_worked_accelerations(make_env):
    """No friction/disturbance, a = 0: vdot = (tau_R + tau_L)/(r m), omegadot = R (tau_R - tau_L)/(r m22)."""
    env = make_env(friction=False, disturbance=False, noise=False, max_cycles=10)
    obs, infos = env.reset(seed=0)
    v0 = {a: infos[a]["velocity"].copy() for a in env.agents}
    acts = {a: np.array([1.0, 1.0], np.float32) for a in env.agents}
    acts["F1"] = np.array([1.0, -1.0], np.float32)
    _, _, _, _, infos = env.step(acts)
    dt = env.dt
    dv = infos["L"]["velocity"] - v0["L"]
    np.testing.assert_allclose(dv, [2.0 / (0.08 * 5.0) * dt, 0.0], atol=1e-12)  # 5 m/s^2
    dv = infos["F1"]["velocity"] - v0["F1"]
    np.testing.assert_allclose(dv, [0.0, 0.35 / (0.08 * 2.2) * dt], atol=1e-12)  # 1.98864 rad/s^2


# ---------------------------------------------------------------------------
# Structural properties
# ---------------------------------------------------------------------------


def test_coriolis_skew_and_consistent_with_force():
    """Mbar is constant, so Mbar_dot - 2 Vm = -2 Vm must be skew-symmetric; Vm vbar = coriolis_force."""
    rng = np.random.default_rng(1)
    p = plant(4, a=0.12)
    vel = rng.normal(size=(5, 4, 2)) * 3
    Vm = dyn.coriolis_matrix(vel, p)
    assert Vm.shape == (5, 4, 2, 2)
    Mdot = np.zeros_like(Vm)  # Mbar is constant (no state dependence)
    N = Mdot - 2.0 * Vm
    np.testing.assert_allclose(N + np.swapaxes(N, -1, -2), 0.0, atol=1e-12)
    x = rng.normal(size=(5, 4, 2))
    np.testing.assert_allclose(np.einsum("...i,...ij,...j->...", x, N, x), 0.0, atol=1e-12)
    assert np.max(np.abs(Vm)) > 0.1  # non-trivial with the CoM offset
    np.testing.assert_allclose(np.einsum("...ij,...j->...i", Vm, vel), dyn.coriolis_force(vel, p), atol=1e-12)
    # Fierro-Lewis (a = 0): Vm = 0
    np.testing.assert_array_equal(dyn.coriolis_matrix(vel, plant(4)), 0.0)


def test_friction_opposes_motion():
    mu = np.array(TABLE_I["F1"])
    rng = np.random.default_rng(2)
    vel = rng.normal(size=(200, 1, 2)) * 4
    F = dyn.friction_force(vel, mu[None, :])
    assert np.all(F * vel > 0)  # each component opposes its velocity
    np.testing.assert_allclose(F[..., 0], mu[0] * np.sign(vel[..., 0]) + mu[1] * vel[..., 0])
    np.testing.assert_allclose(F[..., 1], mu[2] * np.sign(vel[..., 1]) + mu[3] * vel[..., 1])
    np.testing.assert_array_equal(dyn.friction_force(np.zeros((1, 2)), mu[None, :]), 0.0)
    # integrated: with friction only, kinetic energy decreases strictly
    p = plant(1, mu=mu)
    _, vs = _run(np.zeros((1, 3)), np.array([[2.0, 1.5]]), p, 1e-3, 300)
    E = dyn.kinetic_energy(vs, p)[:, 0]
    assert np.all(np.diff(E) < 0)
    assert np.all(vs[..., 0] > 0) and np.all(vs[..., 1] > 0)  # decelerates, does not reverse here


def test_disturbance_enters_on_the_left_of_eq3():
    """Mbar vdot + ... + tau_d = tau_bar: a positive tau_d decelerates."""
    p = plant(1)
    acc = dyn.body_accelerations(np.zeros((1, 2)), np.zeros((1, 2)), np.array([[1.0, 2.2]]), p)
    np.testing.assert_allclose(acc, [[-0.2, -1.0]])


# ---------------------------------------------------------------------------
# Energy conservation (friction, disturbance and input off)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("a", [0.0, 0.1])
def test_energy_conserved_pure_dynamics(a):
    rng = np.random.default_rng(3)
    p = plant(6, a=a, com_inertia=0.8)
    vel0 = np.column_stack((rng.uniform(1, 5, 6), rng.uniform(-2, 2, 6)))
    q0 = rng.normal(size=(6, 3))
    _, vs = _run(q0, vel0, p, 1e-3, 8000)
    E = dyn.kinetic_energy(vs, p)
    np.testing.assert_allclose(E, np.broadcast_to(E[0], E.shape), rtol=1e-10, atol=0)
    if a > 0:  # the exchange between v and omega is real, not a frozen state
        assert np.max(np.abs(vs[-1] - vs[0])) > 0.5


def test_energy_with_com_offset_not_conserved_by_euler():
    """Sanity of the tolerance above: a first-order step drifts by far more than 1e-10."""
    p = plant(1, a=0.1, com_inertia=0.8)
    vel = np.array([[4.0, 2.0]])
    E0 = dyn.kinetic_energy(vel, p)
    for _ in range(2000):
        vel = vel + 1e-3 * dyn.body_accelerations(vel, np.zeros((1, 2)), np.zeros((1, 2)), p)
    assert abs(dyn.kinetic_energy(vel, p)[0] / E0[0] - 1) > 1e-6


@pytest.mark.parametrize("com_offset", [0.0, 0.1])
def test_energy_conserved_through_env(make_env, com_offset):
    """Through the env: spin the robots up with differential torques, then coast with tau = 0."""
    env = make_env(friction=False, disturbance=False, noise=False, max_cycles=4000,
                   **{"robot.com_offset": com_offset, "robot.com_inertia": 0.8,
                      "termination.on_collision": False, "termination.max_error_factor": 1e3})
    env.reset(seed=1)
    spin = {a: np.array([3.0, -3.0], np.float32) for a in env.agents}
    for _ in range(200):
        _, _, _, _, infos = env.step(spin)
    core = env.core
    vel = np.stack([infos[a]["velocity"] for a in env.agents])
    assert np.all(np.abs(vel[:, 1]) > 1.0)
    E0 = dyn.kinetic_energy(vel, core.params)
    zero = {a: np.zeros(2, np.float32) for a in env.agents}
    vels = []
    for _ in range(2000):
        _, _, _, _, infos = env.step(zero)
        assert env.agents, f"episode ended early: {infos['L']['divergence_cause']}"
        vels.append(np.stack([infos[a]["velocity"] for a in env.agents]))
    E = dyn.kinetic_energy(np.array(vels), core.params)
    np.testing.assert_allclose(E, np.broadcast_to(E0, E.shape), rtol=1e-10, atol=0)
    if com_offset > 0:
        assert np.max(np.abs(vels[-1] - vel)) > 0.1


# ---------------------------------------------------------------------------
# Nonholonomic constraint
# ---------------------------------------------------------------------------


def _lateral_residual(q, d, dt):
    """xdot_c sin th - ydot_c cos th of the axle centre (central differences), and of the front point."""
    c = axle_centre(q, d)
    vc = (c[2:] - c[:-2]) / (2 * dt)
    vf = (q[2:, ..., :2] - q[:-2, ..., :2]) / (2 * dt)
    th = q[1:-1, ..., 2]
    lat_c = vc[..., 0] * np.sin(th) - vc[..., 1] * np.cos(th)
    lat_f = vf[..., 0] * np.sin(th) - vf[..., 1] * np.cos(th)
    return lat_c, lat_f


def test_nonholonomic_constraint_pure_dynamics():
    p = plant(3, a=0.05, mu=TABLE_I["F2"])
    dt = 1e-3
    vel0 = np.array([[1.0, 0.5], [3.0, -1.0], [2.0, 2.0]])
    tau_bar = np.array([[2.0, 1.0], [-1.0, 0.5], [0.5, -2.0]])
    qs, vs = _run(np.array([[0, 0, 0.3], [1, 2, -1.0], [5, -1, 2.0]]), vel0, p, dt, 3000, tau_bar=tau_bar)
    lat_c, lat_f = _lateral_residual(qs, p.d, dt)
    w = vs[1:-1, :, 1]
    assert np.median(np.abs(w)) > 0.3
    assert np.max(np.abs(lat_c)) < 1e-5
    # the front point does slip sideways, by d * omega: the residual above can detect a violation
    np.testing.assert_allclose(lat_f, -p.d * w, atol=1e-5)


def test_nonholonomic_constraint_through_env(make_env):
    env = make_env(disturbance=False, noise=False, max_cycles=3000,
                   **{"termination.on_collision": False, "termination.max_error_factor": 1e3})
    env.reset(seed=2)
    rng = np.random.default_rng(0)
    bias = {a: rng.uniform(-4, 4, 2) for a in env.agents}
    poses, vels = [], []
    for k in range(1000):
        assert env.agents, "episode ended early"
        acts = {a: (bias[a] + 2 * np.array([np.sin(k * 3e-3), np.cos(k * 5e-3)])).astype(np.float32)
                for a in env.agents}
        _, _, _, _, infos = env.step(acts)
        poses.append(np.stack([infos[a]["pose"] for a in env.agents]))
        vels.append(np.stack([infos[a]["velocity"] for a in env.agents]))
    q, v = np.array(poses), np.array(vels)
    lat_c, lat_f = _lateral_residual(q, env.core.params.d, env.dt)
    w = v[1:-1, :, 1]
    assert np.median(np.abs(w)) > 0.5
    assert np.max(np.abs(lat_c)) < 1e-4
    np.testing.assert_allclose(lat_f, -0.4 * w, atol=1e-4)


# ---------------------------------------------------------------------------
# Integrator order
# ---------------------------------------------------------------------------


def test_rk4_fourth_order():
    """Halving dt reduces the error against a fine reference by ~16."""
    p = plant(2, a=0.1, com_inertia=0.8, mu=TABLE_I["F3"])
    q0 = np.array([[0.0, 0.0, 0.2], [1.0, -1.0, -0.5]])
    v0 = np.array([[2.0, 1.0], [1.5, 2.0]])
    tau_bar = np.array([[3.0, 1.0], [2.0, 0.8]])  # v, omega stay positive: friction is smooth here
    T = 1.0

    def final(dt):
        qs, vs = _run(q0, v0, p, dt, int(round(T / dt)), tau_bar=tau_bar)
        assert np.all(vs[..., 0] > 0) and np.all(vs[..., 1] > 0)
        return np.concatenate((qs[-1].ravel(), vs[-1].ravel()))

    ref = final(T / 1600)
    errs = [np.max(np.abs(final(dt) - ref)) for dt in (0.04, 0.02, 0.01)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert errs[2] > 1e-12  # well above round-off
    for r in ratios:
        assert 12.0 < r < 20.0, (errs, ratios)


def test_zero_order_hold_inputs_over_substeps(make_env):
    """physics_steps_per_action = 5 at dt: identical to 5 manual RK4 steps with the input held."""
    env = make_env(disturbance=False, noise=False, physics_steps_per_action=5, max_cycles=10)
    env.reset(seed=3)
    core = env.core
    q, vel = core.q.copy(), core.vel.copy()
    act = np.array([[2.0, -1.0]] * 6)
    _, _, _, _, infos = env.step({a: act[k].astype(np.float32) for k, a in enumerate(env.agents)})
    tau_bar = dyn.input_transform(act[None], core.params.R, core.params.r)
    for _ in range(5):
        q, vel = dyn.rk4_step(q, vel, tau_bar, np.zeros_like(vel), core.params, env.dt)
    np.testing.assert_allclose(np.stack([infos[a]["pose"] for a in env.agents]), q[0], atol=1e-13)
    np.testing.assert_allclose(env.dt_control, 5 * env.dt)
