"""Hand-worked checks of the pure control laws in ``controllers/laws.py``.

Each test states the hand computation in comments; the trajectory tests check
analytic derivatives against finite differences of the laws themselves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rise_formation_env.controllers import laws
from rise_formation_env.sim.formation import kinematic_error, reference_heading_rate, separation_bearing, wrap_angle

D = 0.4
K1, K2, K3 = 5.0, 5.0, 16.5


# ---------------------------------------------------------------------------
# (10) follower control velocity
# ---------------------------------------------------------------------------


def test_follower_velocity_zero_error_hand_values():
    # v_i = 1, w_i = 0.5, L_d = 2, Psi_d = pi/2, th_ij = 0, th_ijr = pi/6, e = 0:
    # v_c1 = 1*cos0 + 0 - 0.5*2*sin(pi/2) = 1 - 1 = 0
    # v_c2 = (0.5*2*cos(pi/2) + 1*sin(pi/6) + 0) / 0.4 = 0.5 / 0.4 = 1.25
    vc = laws.follower_control_velocity(1.0, 0.5, 2.0, np.pi / 2, 0.0, np.pi / 6, np.zeros(3), D, K1, K2, K3)
    np.testing.assert_allclose(vc, [0.0, 1.25], atol=1e-15)


def test_follower_velocity_with_error_hand_values():
    # same as above with e = (0.1, -0.2, 0.05):
    # v_c1 = 0 + 5*0.1 = 0.5
    # v_c2 = 1.25 + (5*(-0.2) + 16.5*0.05)/0.4 = 1.25 + (-1 + 0.825)/0.4 = 1.25 - 0.4375 = 0.8125
    e = np.array([0.1, -0.2, 0.05])
    vc = laws.follower_control_velocity(1.0, 0.5, 2.0, np.pi / 2, 0.0, np.pi / 6, e, D, K1, K2, K3)
    np.testing.assert_allclose(vc, [0.5, 0.8125], atol=1e-15)


def test_follower_velocity_zero_error_general_formula_batched():
    # brief: at zero error (10) = (v_i cos th_ij - w_i L_d sin(Psi_d + th_ij),
    #                            (w_i L_d cos(Psi_d + th_ij) + v_i sin th_ijr)/d)
    rng = np.random.default_rng(0)
    shape = (3, 4)
    vi, wi, th, thr = (rng.uniform(-1, 1, shape) for _ in range(4))
    Ld = rng.uniform(1, 3, shape)
    psd = rng.uniform(-np.pi, np.pi, shape)
    vc = laws.follower_control_velocity(vi, wi, Ld, psd, th, thr, np.zeros(shape + (3,)), D, K1, K2, K3)
    assert vc.shape == shape + (2,)
    for idx in np.ndindex(shape):
        a, b, c, t, tr, ld = vi[idx], wi[idx], psd[idx], th[idx], thr[idx], Ld[idx]
        exp1 = a * math.cos(t) - b * ld * math.sin(c + t)
        exp2 = (b * ld * math.cos(c + t) + a * math.sin(tr)) / D
        np.testing.assert_allclose(vc[idx], [exp1, exp2], rtol=1e-13, atol=1e-13)


def test_follower_error_rate_perfect_tracking_is_eq12():
    # (9) evaluated with v_j, w_j = v_c of (10) must equal (12) with e4 = e5 = 0:
    # de1 = -k1 e1 + w_j e2
    # de2 = 2 v_i sin(e3/2) cos(th_i - (th_jr + th_j)/2) - k2 e2 - k3 e3 - w_j e1
    # de3 = -k3 e3 / d
    rng = np.random.default_rng(1)
    n = 50
    vi = rng.uniform(0, 5, n)
    wi = rng.uniform(-1, 1, n)
    Ld = rng.uniform(1, 3, n)
    psd = rng.uniform(-np.pi, np.pi, n)
    th_i = rng.uniform(-np.pi, np.pi, n)
    th_j = th_i + rng.uniform(-0.5, 0.5, n)
    th_jr = th_i + rng.uniform(-0.5, 0.5, n)
    e = np.stack([rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), wrap_angle(th_jr - th_j)], -1)
    th_ij, th_ijr = th_i - th_j, th_i - th_jr
    vc = laws.follower_control_velocity(vi, wi, Ld, psd, th_ij, th_ijr, e, D, K1, K2, K3)
    de = laws.follower_error_rate(vc[:, 0], vc[:, 1], vi, wi, Ld, psd, th_ij, th_ijr, e, D, K2)
    wj = vc[:, 1]
    exp1 = -K1 * e[:, 0] + wj * e[:, 1]
    exp2 = (
        2 * vi * np.sin(e[:, 2] / 2) * np.cos(th_i - (th_jr + th_j) / 2)
        - K2 * e[:, 1]
        - K3 * e[:, 2]
        - wj * e[:, 0]
    )
    exp3 = -K3 / D * e[:, 2]
    np.testing.assert_allclose(de, np.stack([exp1, exp2, exp3], -1), atol=1e-12)


# ---------------------------------------------------------------------------
# A small exact kinematic simulator for the trajectory tests
# ---------------------------------------------------------------------------


def _S(q, v, w, d):
    return np.array([v * math.cos(q[2]) - d * w * math.sin(q[2]), v * math.sin(q[2]) + d * w * math.cos(q[2]), w])


def _follower_signals(qi, qj, th_jr, vi, wi, Ld, psd):
    L, psi = separation_bearing(qi, qj, D)
    th_ij = qi[2] - qj[2]
    e = kinematic_error(Ld, psd, L, psi, th_ij, th_jr - qj[2])
    return L, psi, th_ij, qi[2] - th_jr, e


def _simulate_pair(T, h, vi, wi, vj_fun, wj_fun, Ld, psd, qi0, qj0, th_jr0, vc_fun=None):
    """RK4 of leader (constant v_i, w_i), follower and theta_jr (8).

    The follower's velocity is vj_fun(t), wj_fun(t) or, if vc_fun is given,
    the control velocity (10) of the current state (perfect velocity tracking).
    """
    def rhs(t, x):
        qi, qj, thr = x[:3], x[3:6], x[6]
        L, psi, th_ij, th_ijr, e = _follower_signals(qi, qj, thr, vi, wi, Ld, psd)
        if vc_fun is None:
            vj, wj = vj_fun(t), wj_fun(t)
        else:
            vj, wj = vc_fun(th_ij, th_ijr, e)
        dthr = reference_heading_rate(vi, wi, Ld, psd, th_ij, th_ijr, e[1], D, K2)
        return np.concatenate([_S(qi, vi, wi, D), _S(qj, vj, wj, D), [dthr]])

    x = np.concatenate([qi0, qj0, [th_jr0]])
    ts, xs = [0.0], [x.copy()]
    t = 0.0
    for _ in range(int(round(T / h))):
        k1 = rhs(t, x)
        k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2)
        k4 = rhs(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
        ts.append(t)
        xs.append(x.copy())
    return np.array(ts), np.array(xs)


def test_vc_dot_analytic_matches_finite_differences_with_constant_leader_velocity():
    # Leader at constant (v_i, w_i) => v_i_dot = 0 exactly; the follower moves with an
    # arbitrary smooth (v_j(t), w_j(t)). Then d/dt of (10) along the trajectory must
    # equal the analytic v_c_dot, and d/dt of (7) must equal (9).
    vi, wi = 2.0, 0.3
    Ld, psd = 2.0, 2 * np.pi / 3
    vj_fun = lambda t: 2.0 + 0.5 * math.sin(1.3 * t)
    wj_fun = lambda t: 0.2 + 0.4 * math.cos(0.7 * t)
    qi0 = np.array([0.0, 0.0, 0.3])
    qj0 = np.array([-1.5, 1.2, 0.1])
    h = 1e-3
    ts, xs = _simulate_pair(2.0, h, vi, wi, vj_fun, wj_fun, Ld, psd, qi0, qj0, th_jr0=0.25)
    vcs, vcds, es, eds = [], [], [], []
    for t, x in zip(ts, xs):
        qi, qj, thr = x[:3], x[3:6], x[6]
        L, psi, th_ij, th_ijr, e = _follower_signals(qi, qj, thr, vi, wi, Ld, psd)
        vcs.append(laws.follower_control_velocity(vi, wi, Ld, psd, th_ij, th_ijr, e, D, K1, K2, K3))
        vcds.append(
            laws.follower_control_velocity_rate(vj_fun(t), wj_fun(t), vi, wi, Ld, psd, th_ij, th_ijr, e, D, K1, K2, K3)
        )
        es.append(e)
        eds.append(laws.follower_error_rate(vj_fun(t), wj_fun(t), vi, wi, Ld, psd, th_ij, th_ijr, e, D, K2))
    vcs, vcds, es, eds = map(np.array, (vcs, vcds, es, eds))
    fd = (vcs[2:] - vcs[:-2]) / (2 * h)
    np.testing.assert_allclose(fd, vcds[1:-1], rtol=1e-5, atol=1e-5)
    fde = (es[2:] - es[:-2]) / (2 * h)
    np.testing.assert_allclose(fde, eds[1:-1], rtol=1e-5, atol=1e-6)
    assert np.max(np.abs(vcds)) > 1.0  # the test is not vacuous


def test_kinematic_law_with_perfect_velocity_tracking_converges():
    # (12) with e_c = 0 is exponentially stable: integrate the true geometry with
    # the follower driven exactly at v_c of (10) and check ||e|| drops by >= 100x.
    vi, wi = 1.5, 0.2
    Ld, psd = 2.0, -2 * np.pi / 3
    vc_fun = lambda th_ij, th_ijr, e: laws.follower_control_velocity(vi, wi, Ld, psd, th_ij, th_ijr, e, D, K1, K2, K3)
    qi0 = np.array([0.0, 0.0, 0.0])
    qj0 = np.array([-1.0 - D - 0.3, -1.732 + 0.25, 0.2])
    ts, xs = _simulate_pair(4.0, 1e-3, vi, wi, None, None, Ld, psd, qi0, qj0, th_jr0=0.0, vc_fun=vc_fun)
    errs = []
    for x in xs:
        *_, e = _follower_signals(x[:3], x[3:6], x[6], vi, wi, Ld, psd)
        errs.append(np.linalg.norm(e))
    assert errs[0] > 0.2
    assert errs[-1] < errs[0] / 100


# ---------------------------------------------------------------------------
# (18) backward difference
# ---------------------------------------------------------------------------


def test_second_backward_difference_on_quadratic():
    # x(t) = 3 t^2 + 2 t + 1, h = 0.1, t = 1:
    # x(1) = 6, x(0.9) = 2.43 + 1.8 + 1 = 5.23, x(0.8) = 1.92 + 1.6 + 1 = 4.52
    # printed (18): 6 - 2*5.23 + 4.52 = 0.06 (= 2 a h^2); divided by h^2: 6 (= x'')
    x = lambda t: 3 * t * t + 2 * t + 1
    args = (np.array(x(1.0)), np.array(x(0.9)), np.array(x(0.8)))
    assert laws.second_backward_difference(*args, dt=0.1) == pytest.approx(0.06, abs=1e-12)
    assert laws.second_backward_difference(*args, dt=0.1, divide_by_dt2=True) == pytest.approx(6.0, rel=1e-9)


# ---------------------------------------------------------------------------
# (32)-(33) leader
# ---------------------------------------------------------------------------


def test_leader_control_velocity_hand_values():
    # v_r = 5, w_r = 0.2, e = (0.1, -0.05, 0.02), k = (10, 5, 4):
    # v_c1 = 5 cos(0.02) + 10*0.1 = 4.99900003 + 1 = 5.99900003
    # v_c2 = 0.2 + 5*5*(-0.05) + 4*5*sin(0.02) = 0.2 - 1.25 + 0.39997333 = -0.65002667
    vc = laws.leader_control_velocity(5.0, 0.2, np.array([0.1, -0.05, 0.02]), 10.0, 5.0, 4.0)
    np.testing.assert_allclose(vc, [5.99900003, -0.65002667], atol=1e-8)


def test_leader_error_rate_hand_values():
    # v = 4, w = 0.1, v_r = 5, w_r = 0.3, e = (0.2, 0.1, 0):
    # de1 = -4 + 5 + 0.1*0.1 = 1.01; de2 = -0.1*0.2 + 0 = -0.02; de3 = 0.2
    de = laws.leader_error_rate(4.0, 0.1, 5.0, 0.3, np.array([0.2, 0.1, 0.0]))
    np.testing.assert_allclose(de, [1.01, -0.02, 0.2], atol=1e-15)


def _leader_trajectory(h, T, v, w):
    """Leader axle centre driven at constant (v, w); reference with time-varying
    (v_r, w_r). Returns times, the error e_i and the reference signals."""
    vr = lambda t: 5.0 + 0.5 * math.sin(t)
    wr = lambda t: 0.3 * math.sin(2 * t)
    dvr = lambda t: 0.5 * math.cos(t)
    dwr = lambda t: 0.6 * math.cos(2 * t)
    ddvr = lambda t: -0.5 * math.sin(t)
    ddwr = lambda t: -1.2 * math.sin(2 * t)

    def rhs(t, x):  # x = (x_r, y_r, th_r, x_a, y_a, th)
        return np.array([vr(t) * math.cos(x[2]), vr(t) * math.sin(x[2]), wr(t),
                         v * math.cos(x[5]), v * math.sin(x[5]), w])

    x = np.array([0.3, -0.2, 0.05, 0.0, 0.0, 0.0])
    t, out = 0.0, []
    for _ in range(int(round(T / h)) + 1):
        c, s = math.cos(x[5]), math.sin(x[5])
        dx, dy = x[0] - x[3], x[1] - x[4]
        e = np.array([c * dx + s * dy, -s * dx + c * dy, x[2] - x[5]])
        out.append((t, e, vr(t), wr(t), dvr(t), dwr(t), ddvr(t), ddwr(t)))
        k1 = rhs(t, x)
        k2 = rhs(t + h / 2, x + h / 2 * k1)
        k3 = rhs(t + h / 2, x + h / 2 * k2)
        k4 = rhs(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    return out


def test_leader_velocity_rates_match_finite_differences():
    # Leader at constant (v, w) so the v_i_dot = 0 assumption of the second
    # derivative holds exactly; the reference is time varying.
    h, v, w = 1e-3, 4.5, 0.1
    ki = (10.0, 5.0, 4.0)
    traj = _leader_trajectory(h, 1.5, v, w)
    vc, dvc, ddvc, de, e_all = [], [], [], [], []
    for t, e, vr, wr, dvr, dwr, ddvr, ddwr in traj:
        vc.append(laws.leader_control_velocity(vr, wr, e, *ki))
        dvc.append(laws.leader_control_velocity_rate(v, w, vr, wr, dvr, dwr, e, *ki))
        ddvc.append(laws.leader_control_velocity_second_rate(v, w, vr, wr, dvr, dwr, ddvr, ddwr, e, *ki))
        de.append(laws.leader_error_rate(v, w, vr, wr, e))
        e_all.append(e)
    vc, dvc, ddvc, de, e_all = map(np.array, (vc, dvc, ddvc, de, e_all))
    np.testing.assert_allclose((e_all[2:] - e_all[:-2]) / (2 * h), de[1:-1], atol=1e-6)
    np.testing.assert_allclose((vc[2:] - vc[:-2]) / (2 * h), dvc[1:-1], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose((dvc[2:] - dvc[:-2]) / (2 * h), ddvc[1:-1], rtol=1e-5, atol=1e-4)


# ---------------------------------------------------------------------------
# (19), (31) neural network
# ---------------------------------------------------------------------------


def test_nn_layer_matches_loop_implementation():
    rng = np.random.default_rng(2)
    E, K, n_in, N_h = 3, 4, 16, 5
    V = rng.uniform(-1, 1, (E, K, n_in, N_h)) / np.sqrt(n_in)
    W = rng.normal(size=(E, K, N_h, 2))
    x = rng.normal(size=(E, K, n_in))
    sig = laws.nn_hidden(V, x)
    out = laws.nn_output(W, sig)
    for e_ in range(E):
        for k in range(K):
            hid = np.zeros(N_h)
            for hh in range(N_h):
                z = sum(V[e_, k, a, hh] * x[e_, k, a] for a in range(n_in))
                hid[hh] = 1.0 / (1.0 + math.exp(-z))
            np.testing.assert_allclose(sig[e_, k], hid, rtol=1e-13)
            for o in range(2):
                assert out[e_, k, o] == pytest.approx(sum(W[e_, k, hh, o] * hid[hh] for hh in range(N_h)), rel=1e-12)
    # bit-identical whatever the batch size
    np.testing.assert_array_equal(laws.nn_output(W[:1, :1], laws.nn_hidden(V[:1, :1], x[:1, :1])), out[:1, :1])


def test_sigmoid_hand_values_and_overflow():
    # sigma(0) = 0.5, sigma(ln 3) = 3/4; large arguments saturate without warnings
    assert laws.sigmoid(np.array(0.0)) == 0.5
    assert laws.sigmoid(np.array(math.log(3))) == pytest.approx(0.75, rel=1e-14)
    with np.errstate(all="raise"):
        np.testing.assert_array_equal(laws.sigmoid(np.array([-1e4, 1e4])), [0.0, 1.0])


def test_weight_tuning_euler_step_hand_values():
    # sigma = (0.5, 0.25), e_c = (1, -2), F = 10:
    # W_dot = F sigma e_c^T = 10 [[0.5, -1], [0.25, -0.5]] = [[5, -10], [2.5, -5]]
    # Euler, dt = 0.01: W(dt) = [[0.05, -0.1], [0.025, -0.05]] from W(0) = 0
    sig = np.array([0.5, 0.25])
    ec = np.array([1.0, -2.0])
    rate = laws.nn_weight_rate(sig, ec, 10.0)
    np.testing.assert_allclose(rate, [[5, -10], [2.5, -5]])
    np.testing.assert_allclose(np.zeros((2, 2)) + 0.01 * rate, [[0.05, -0.1], [0.025, -0.05]])
    # sigma-modification 0.1 with W = 1: extra -0.1*10*1 = -1 on every entry
    W = np.ones((2, 2))
    np.testing.assert_allclose(laws.nn_weight_rate(sig, ec, 10.0, W, sigma_mod=0.1), [[4, -11], [1.5, -6]])
    # e-modification 0.1: extra -0.1*10*||e_c||*1 = -sqrt(5) = -2.2360680
    np.testing.assert_allclose(
        laws.nn_weight_rate(sig, ec, 10.0, W, kappa_e=0.1), np.array([[5, -10], [2.5, -5]]) - math.sqrt(5)
    )
    with pytest.raises(ValueError):
        laws.nn_weight_rate(sig, ec, 10.0, None, sigma_mod=0.1)


# ---------------------------------------------------------------------------
# (21), (30), Section IV alpha
# ---------------------------------------------------------------------------


def test_rise_integrator_rate_matches_paper_derivative():
    # mu_dot = (k_s+1) r + (b1+b2) sgn(e_c), r = e_c_dot + alpha e_c (eq. 13).
    ks, alpha, b1, b2, dt = 35.0, 5.0, 15.0, 20.0, 1e-4
    t = np.arange(0, 1.0, dt)
    ec = np.stack([np.sin(t) + 0.5, np.cos(2 * t) + 0.3], -1)
    dec = np.stack([np.cos(t), -2 * np.sin(2 * t)], -1)
    I = np.zeros(2)
    mus = []
    for k in range(len(t)):
        mus.append(laws.rise_feedback(ec[k], ec[0], I, ks))
        I = laws.rise_integral_step(I, ec[k], alpha, b1, b2, ks, dt)
    mus = np.array(mus)
    assert np.all(mus[0] == 0.0)  # mu(0) = 0
    rate = (mus[1:] - mus[:-1]) / dt
    expected = (ks + 1) * (dec + alpha * ec) + (b1 + b2) * np.sign(ec)
    np.testing.assert_allclose(rate, expected[:-1], atol=36 * 2 * dt * 10)  # O(dt) discretisation


def test_rise_integrand_hand_values_and_boundary_layer():
    # e_c = (0.01, -2), alpha = 5, b1 = 15, b2 = 20, k_s = 35:
    # sgn: 36*5*0.01 + 35 = 36.8; 36*5*(-2) - 35 = -395
    # boundary layer phi = 0.1: sat(0.1) = 0.1 -> 1.8 + 3.5 = 5.3; second unchanged
    ec = np.array([0.01, -2.0])
    np.testing.assert_allclose(laws.rise_integrand(ec, 5.0, 15.0, 20.0, 35.0), [36.8, -395.0])
    np.testing.assert_allclose(laws.rise_integrand(ec, 5.0, 15.0, 20.0, 35.0, boundary_layer=0.1), [5.3, -395.0])


def test_beta1_hand_values():
    # ||W|| = 1, ||e|| = 0.5, ||e_c|| = 0.2:
    # 15 + 8*1 + 15*0.5 + 8*0.5*1 + 10*0.2 = 15 + 8 + 7.5 + 4 + 2 = 36.5; bounded at 30 -> 30
    assert laws.beta1_gain(1.0, 0.5, 0.2) == pytest.approx(36.5)
    assert laws.beta1_gain(1.0, 0.5, 0.2, beta1_max=30.0) == 30.0
    assert laws.beta1_gain(0.0, 0.0, 0.0) == 15.0


def test_alpha_printed_formula_hand_values():
    # zero error: 5 + (K_ec*10 + K_e*8)/beta2 = 5 + (100 + 120)/20 = 16 (MODEL.md: "alpha ~ 16")
    assert laws.alpha_gain(0.0, 0.0, 0.0) == pytest.approx(16.0)
    # ||e_c|| = 0.1, ||e|| = 1, W_term = 0.5:
    #   K_W sqrt5 F ||e_c||          = 8*2.2360680*10*0.1 = 17.888544
    #   K_ec (10 + 2.5)              = 125
    #   K_e (8 + 2.5)                = 157.5
    #   K_We((10.5)(0.5) + F sqrt5 ||e_c|| ||e||) = 8 (5.25 + 2.2360680) = 59.888544
    #   alpha = 5 + 360.277088/20 = 23.0138544
    assert laws.alpha_gain(0.1, 1.0, 0.5) == pytest.approx(23.0138544, rel=1e-8)
    # constant-alpha variant
    np.testing.assert_array_equal(laws.alpha_gain(np.ones(3), np.ones(3), np.ones(3), time_varying=False), 5.0)


def test_comparison_and_rise_torque():
    # f_hat = (1, 2), e_c = (0.1, -0.1), k_s = 35 -> (1 + 3.6, 2 - 3.6) = (4.6, -1.6)
    np.testing.assert_allclose(laws.nn_comparison_torque(np.array([1.0, 2.0]), np.array([0.1, -0.1]), 35.0), [4.6, -1.6])
    np.testing.assert_allclose(laws.rise_torque(np.array([1.0, 2.0]), np.array([0.5, 0.5])), [1.5, 2.5])


def test_computed_torque_hand_values():
    # M = diag(5, 2.2), Vm = m a w [[0,-1],[1,0]] with m a w = 0.5, F = (0.1, 0.2),
    # v_c = (2, 1), v_c_dot = (0.5, -1), e_c = (0.1, 0.2), K = 10:
    # a = v_c_dot + K e_c = (1.5, 1.0); M a = (7.5, 2.2); Vm v_c = 0.5 (-1, 2) = (-0.5, 1.0)
    # tau_bar = (7.5 - 0.5 + 0.1, 2.2 + 1.0 + 0.2) = (7.1, 3.4)
    M = np.diag([5.0, 2.2])
    Vm = 0.5 * np.array([[0.0, -1.0], [1.0, 0.0]])
    tb = laws.computed_torque(M, Vm, np.array([0.1, 0.2]), np.array([2.0, 1.0]), np.array([0.5, -1.0]),
                              np.array([0.1, 0.2]), 10.0)
    np.testing.assert_allclose(tb, [7.1, 3.4])


def test_wheel_torques_inverts_B():
    # tau_bar = (10, 1), R = 0.175, r = 0.08: tau_R = 0.04 (10 + 1/0.175) = 0.62857143,
    # tau_L = 0.04 (10 - 5.7142857) = 0.17142857; B tau = ((tR+tL)/r, R (tR-tL)/r) = (10, 1)
    tau = laws.wheel_torques(np.array([10.0, 1.0]), 0.175, 0.08)
    np.testing.assert_allclose(tau, [0.62857143, 0.17142857], atol=1e-8)
    np.testing.assert_allclose([(tau[0] + tau[1]) / 0.08, 0.175 * (tau[0] - tau[1]) / 0.08], [10, 1])


# ---------------------------------------------------------------------------
# Section III obstacle avoidance
# ---------------------------------------------------------------------------


def test_shifted_setpoint_at_safety_distance_is_unshifted():
    Ld, psd = 2.0, 2 * np.pi / 3
    for s in (1.5, 2.0, 10.0):
        L_t, p_t = laws.shifted_setpoint(Ld, psd, s, side=-1.0)
        assert L_t == Ld and p_t == psd


def test_shifted_setpoint_hand_values():
    # s = 1, s_d = 1.5: g = 1 - 1/1.5 = 1/3, g^2/2 = 1/18; Psi_d = 2pi/3, theta_js = -0.3
    # side = sgn(-0.3 * 2.094) = -1, xi = sgn(Psi_d) * side = -1
    # L_d(t) = 2 - 0.9/18*(-1) = 2.05; Psi_d(t) = 2.0943951 + 1.5/18*(-1) = 2.0110618
    side = laws.avoidance_side(-0.3, 2 * np.pi / 3)
    assert side == -1.0
    L_t, p_t = laws.shifted_setpoint(2.0, 2 * np.pi / 3, 1.0, side)
    assert L_t == pytest.approx(2.05)
    assert p_t == pytest.approx(2 * np.pi / 3 - 1.5 / 18)


def test_shift_cap():
    # s = 0.5: (1/2)(2 - 2/3)^2 = 0.8889 > cap 0.3 -> L_d(t) = 2 - 0.9*0.3*side, no set-point motion
    L_t, p_t = laws.shifted_setpoint(2.0, 2.0, 0.5, 1.0, shift_max=0.3)
    assert L_t == pytest.approx(2.0 - 0.27) and p_t == pytest.approx(2.0 + 1.5 * 0.3)
    assert laws.setpoint_rate(0.5, -3.0, 2.0, 1.0, shift_max=0.3) == (0.0, -0.0)
    # below the cap: unchanged
    np.testing.assert_allclose(laws.shifted_setpoint(2.0, 2.0, 1.2, 1.0, shift_max=0.3),
                               laws.shifted_setpoint(2.0, 2.0, 1.2, 1.0))


def test_setpoint_rate_matches_finite_difference_of_eq37():
    # s goes 1.005 -> 1.000 in 0.01 s: s_dot_hat = -0.5 m/s.
    # L_d_dot = side K_L (1/s - 1/s_d) s_dot / s^2 = (-1)(0.9)(1/3)(-0.5)/1 = 0.15
    Ld, psd, side, dt = 2.0, 2 * np.pi / 3, -1.0, 0.01
    sdot = laws.distance_rate_estimate(1.0, 1.005, dt)
    assert sdot == pytest.approx(-0.5)
    dL, dP = laws.setpoint_rate(1.0, sdot, psd, side)
    assert dL == pytest.approx(0.15)
    assert dP == pytest.approx(-(-1.0) * 1.5 * (1 / 3) * (-0.5))  # -xi K_psi g s_dot / s^2 = -0.25
    # consistency with the derivative of (37): central difference in s
    eps = 1e-6
    Lp, Pp = laws.shifted_setpoint(Ld, psd, 1.0 + eps, side)
    Lm, Pm = laws.shifted_setpoint(Ld, psd, 1.0 - eps, side)
    assert (Lp - Lm) / (2 * eps) * sdot == pytest.approx(dL, rel=1e-6)
    assert (Pp - Pm) / (2 * eps) * sdot == pytest.approx(dP, rel=1e-6)


def test_setpoint_motion_is_set_point_part_of_error_rate():
    # With the robots frozen (L, Psi, theta_ij fixed), d e_jo / dt comes only from the
    # set point: it must equal J_hat of (44) built from the true s_dot.
    Ld, psd, side = 2.0, -2 * np.pi / 3, 1.0
    L, psi, th = 2.1, -2.0, 0.15
    s_of_t = lambda t: 1.2 - 0.3 * t
    h = 1e-6
    eo = lambda t: laws.avoidance_error(*laws.shifted_setpoint(Ld, psd, s_of_t(t), side), L, psi, th)
    fd = (eo(h) - eo(-h)) / (2 * h)
    L_t, p_t = laws.shifted_setpoint(Ld, psd, s_of_t(0.0), side)
    dL, dP = laws.setpoint_rate(s_of_t(0.0), -0.3, psd, side)
    J = laws.setpoint_motion(L_t, p_t, th, dL, dP)
    np.testing.assert_allclose(fd, J, rtol=1e-6, atol=1e-9)
    # printed (44) written out
    g = (1 / 1.2 - 1 / 1.5) / 1.2**2 * (-0.3)
    xi = np.sign(psd) * side
    c, s = math.cos(p_t + th), math.sin(p_t + th)
    J44 = g * np.array([side * 0.9 * c + xi * 1.5 * L_t * s, side * 0.9 * s - xi * 1.5 * L_t * c])
    np.testing.assert_allclose(J, J44, rtol=1e-12)


def test_avoidance_control_velocity_closes_filtered_error():
    # (43): theta = J + H - E v + kappa e_o; with v = v_co of (46) and J = J_hat,
    # theta = -G e_o - integral (no velocity error).
    rng = np.random.default_rng(3)
    vi, wi, wj, L_t, p_t, th = 1.0, 0.2, 0.1, 2.05, 2.0, 0.1
    eo = np.array([0.3, -0.2])
    I = np.array([0.05, 0.02])
    H = laws.avoidance_drift(vi, wi, wj, L_t, p_t, th, eo)
    # hand: H1 = cos0.1 - 0.2*2.05 sin(2.1) + (-0.2)(0.1); H2 = sin0.1 + 0.2*2.05 cos(2.1) - 0.3*0.1
    np.testing.assert_allclose(
        H, [math.cos(0.1) - 0.41 * math.sin(2.1) - 0.02, math.sin(0.1) + 0.41 * math.cos(2.1) - 0.03]
    )
    J = rng.normal(size=2)
    v = laws.avoidance_control_velocity(H, J, eo, I, D, G=3.0, kappa=2.0)
    theta = J + H - np.array([v[0], D * v[1]]) + 2.0 * eo
    np.testing.assert_allclose(theta, -3.0 * eo - I, atol=1e-14)
    # integral step: I += dt (G kappa e_o + beta_o sgn e_o) = 0.01 (6 e_o + 0.5 sgn)
    np.testing.assert_allclose(laws.avoidance_integral_step(I, eo, 0.01), I + 0.01 * (6 * eo + 0.5 * np.sign(eo)))


def test_avoidance_side_hysteresis():
    psd = np.array([2.0, 2.0, 2.0, -2.0])
    theta_js = np.array([0.01, -0.5, 0.0, 0.0])
    prev = np.array([-1.0, 1.0, 0.0, 0.0])
    # printed: sgn(theta_js psi_d) -> (1, -1, 0, 0)
    np.testing.assert_array_equal(laws.avoidance_side(theta_js, psd), [1, -1, 0, 0])
    # hysteresis 0.1: 1st keeps prev (-1, |theta| small); 2nd flips (|theta| large);
    # 3rd, 4th are fresh encounters dead ahead -> sgn(psi_d) = (+1, -1)
    np.testing.assert_array_equal(laws.avoidance_side(theta_js, psd, prev, 0.1), [-1, -1, 1, -1])


def test_heading_loop_analysis_backs_the_variants():
    # MODEL.md hazard: printed alpha = 16 at zero error, "close to where the
    # linearised heading loop with k_s = 35 loses stability".
    from rise_formation_env.report import stability as analysis

    a_crit = analysis.critical_alpha()
    assert 16.0 < a_crit < 17.0                       # found: 16.5
    assert np.max(analysis.heading_loop_poles(16.0).real) > -0.5   # marginal at the printed value
    p5 = analysis.heading_loop_poles(5.0)
    osc = p5[np.abs(p5.imag) > 1]
    zeta = -osc.real / np.abs(osc)
    assert np.all((zeta > 0.1) & (zeta < 0.15))       # constant alpha: stable, lightly damped (0.13)
    p100 = analysis.heading_loop_poles(5.0, k_s=100.0)
    osc = p100[np.abs(p100.imag) > 1]
    assert np.all(-osc.real / np.abs(osc) > 0.35)     # k_s = 100: zeta 0.41


def test_tier_heading_gain_backs_the_chain_variants():
    # report.stability.tier_heading_response: hand-worked values (column_8: v = 3 m/s, l = L_d = 1.5 m, d = 0.4 m)
    from rise_formation_env.report import stability as analysis

    col = {"v": 3.0, "L_d": 1.5, "psi_d_deg": 180.0}
    # printed slot: |H|^2 = (v^2 + l^2 w^2) / (v^2 + d^2 w^2) = (9 + 2.25 * 56.25) / (9 + 0.16 * 56.25) at w = 7.5
    assert math.isclose(abs(analysis.tier_heading_response(7.5, **col)), math.sqrt(135.5625 / 18.0), rel_tol=1e-12)
    # trailing slot: |H| = v / (|1 + j w l / v| |v + j w d|) = 3 / (sqrt(2) sqrt(9.64)) at w = 2
    assert math.isclose(abs(analysis.tier_heading_response(2.0, trailing=True, **col)),
                        3.0 / math.sqrt(2.0 * 9.64), rel_tol=1e-12)
    # peaks: l / d with the printed slot (3.75 for the column, 2 cos 60 deg / 0.4 = 2.5 for the paper's wedge),
    # 1 with the trailing one
    assert 3.74 < analysis.tier_heading_gain_peak(**col) <= 3.75
    assert 2.49 < analysis.tier_heading_gain_peak() <= 2.5
    assert analysis.tier_heading_gain_peak(trailing=True, **col) <= 1.0
    assert analysis.tier_heading_gain_peak(trailing=True) <= 1.0
    # ... and the laws do this: eq. (8) integrated for a follower holding theta_jr, its leader driving straight at
    # v while its heading swings by 0.01 sin(w t): the amplitude ratio of theta_jr is |H(j w)|
    w = np.array([1.0, 5.0, 20.0])
    dt, T, d, L_d, psi_d, v = 4e-4, 10.0, 0.4, 1.5, math.pi, 3.0
    for trailing in (False, True):
        th_jr, th_t = np.zeros(3), np.zeros(3)
        peak = np.zeros(3)
        for n in range(int(T / dt)):
            t = n * dt
            th_i, w_i = 0.01 * np.sin(w * t), 0.01 * w * np.cos(w * t)
            psi_s, w_s = np.full(3, psi_d), w_i
            if trailing:
                psi_s, w_s, th_t = laws.trailing_slot_terms(th_t, th_i, v, w_i, L_d, psi_d, dt)
            dth = reference_heading_rate(v, w_s, L_d, psi_s, th_i - th_jr, th_i - th_jr, 0.0, d, 5.0)
            th_jr = th_jr + dt * dth
            if t > T - 2.0 * math.pi / w[0]:   # the last period of the slowest swing (the transients gone)
                peak = np.maximum(peak, np.abs(th_jr))
        expect = np.abs(analysis.tier_heading_response(w, trailing=trailing, **col))
        np.testing.assert_allclose(peak / 0.01, expect, rtol=0.03, err_msg=f"trailing={trailing}")
