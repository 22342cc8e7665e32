"""Equation-level tests of the laws written once for numpy and numba (controllers.laws ``*_terms``,
controllers.jitable helpers): each law called on Python scalars, on numpy arrays and compiled by numba
gives the same values, and a few hand-worked values.

A mismatch here names the equation (``eq. (10) differs``), not "obs differ at step k".
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rise_formation_env.sim import elementwise as jitable
from rise_formation_env.controllers import laws
from rise_formation_env.sim.layouts import Layout

numba = pytest.importorskip("numba")

#: (law, argument generator names); "b" = bool switch, "p" = positive, "x" = any real
LAWS = {
    "follower_velocity_terms (10)": (laws.follower_velocity_terms, "xxpxxxxxxxpxxx"),
    "follower_velocity_rate_terms (8)-(10)": (laws.follower_velocity_rate_terms, "xxxxpxxxxxxxxpxxx"),
    "follower_error_rate_terms (8)-(9)": (laws.follower_error_rate_terms, "xxxxpxxxxxxxpp"),
    "trailing_slot_terms (5)": (laws.trailing_slot_terms, "xxxxpxp"),
    "leader_velocity_terms (33)": (laws.leader_velocity_terms, "xxxxxxxxx"),
    "leader_velocity_rate_terms (32)-(33)": (laws.leader_velocity_rate_terms, "xxxxxxxxxxxxx"),
    "leader_velocity_second_rate_terms (33)": (laws.leader_velocity_second_rate_terms, "xxxxxxxxxxxxxxx"),
    "backward_difference_terms (18)": (laws.backward_difference_terms, "xxxpb"),
    "wheel_torque_terms": (laws.wheel_torque_terms, "xxpp"),
    "beta1_terms (30)": (laws.beta1_terms, "ppppppppbp"),
    "alpha_terms (Section IV)": (laws.alpha_terms, "ppppppppppp"),
    "nn_hidden_terms (19)": (laws.nn_hidden_terms, "x"),
    "nn_weight_rate_terms (31)": (laws.nn_weight_rate_terms, "pxxxxppppb"),
    "nn_weight_step_terms (31)": (laws.nn_weight_step_terms, "xxp"),
    "velocity_tracking_error_terms (11)": (laws.velocity_tracking_error_terms, "xxxx"),
    "torque_saturated_terms": (laws.torque_saturated_terms, "xxpp"),
    "rise_sign_terms (21)": (laws.rise_sign_terms, "xbp"),
    "rise_integrand_terms (21)": (laws.rise_integrand_terms, "xppppbp"),
    "rise_integral_terms (21)": (laws.rise_integral_terms, "xxpppppbp"),
    "rise_feedback_terms (21)": (laws.rise_feedback_terms, "xxxp"),
    "rise_torque_terms (20)": (laws.rise_torque_terms, "xx"),
    "nn_comparison_torque_terms ([15])": (laws.nn_comparison_torque_terms, "xxp"),
    "computed_torque_terms": (laws.computed_torque_terms, "xxxxxxxxxxxxxxxxpp"),
    "avoidance_side_terms (37)": (laws.avoidance_side_terms, "xxxp"),
    "shifted_setpoint_terms (37)": (laws.shifted_setpoint_terms, "pxpxpppbp"),
    "setpoint_rate_terms (41)": (laws.setpoint_rate_terms, "pxxxpppbp"),
    "setpoint_motion_terms (44)": (laws.setpoint_motion_terms, "xxxxx"),
    "avoidance_drift_terms (45)": (laws.avoidance_drift_terms, "xxxxxxxxxx"),
    "avoidance_integral_terms (46)": (laws.avoidance_integral_terms, "xxpxxx"),
    "avoidance_velocity_terms (46)": (laws.avoidance_velocity_terms, "xxxxxxxxpxx"),
    "edge_point_terms": (laws.edge_point_terms, "pxx"),
    "formation_relative_velocity_terms": (laws.formation_relative_velocity_terms, "xxxxpxxxx"),
    "lowpass_terms": (laws.lowpass_terms, "xxpp"),
    "predicted_distance_terms": (laws.predicted_distance_terms, "xxxxp"),
    "threat_level_terms": (laws.threat_level_terms, "xpp"),
    "passing_side_terms": (laws.passing_side_terms, "xxp"),
    "keep_side_terms": (laws.keep_side_terms, "xxp"),
    "lateral_shift_terms": (laws.lateral_shift_terms, "xxpppp"),
    "lateral_setpoint_terms": (laws.lateral_setpoint_terms, "pxx"),
    "safe_projection_terms": (laws.safe_projection_terms, "xxpxppp"),
    "safe_speed_bound_terms": (laws.safe_speed_bound_terms, "pxpp"),
    "minimum": (jitable.minimum, "xx"),
    "maximum": (jitable.maximum, "xx"),
    "clip": (jitable.clip, "xxp"),
    "sign": (jitable.sign, "x"),
    "wrap_angle": (jitable.wrap_angle, "x"),
    "sigmoid": (jitable.sigmoid, "x"),
    "smoothstep": (jitable.smoothstep, "x"),
}


def _compiled(fn):
    """An njit wrapper calling ``fn`` (as a kernel does)."""
    n = fn.__code__.co_argcount
    names = ", ".join(f"a{i}" for i in range(n))
    ns = {"fn": fn}
    exec(f"def call({names}):\n    return fn({names})", ns)  # noqa: S102 - a fixed-arity test wrapper
    return numba.njit(error_model="numpy")(ns["call"])


def _args(kinds: str, rng: np.random.Generator, n: int) -> list:
    out = []
    for c in kinds:
        if c == "b":
            out.append(bool(rng.integers(2)))
        elif c == "p":
            out.append(rng.uniform(0.2, 3.0, n))
        else:
            out.append(rng.uniform(-4.0, 4.0, n))
    return out


def _as_tuple(r):
    return r if isinstance(r, tuple) else (r,)


@pytest.mark.parametrize("name", list(LAWS))
def test_scalar_array_and_compiled_calls_agree(name):
    fn, kinds = LAWS[name]
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    n = 64
    args = _args(kinds, rng, n)
    if name == "clip":  # lo <= hi
        args[2] = args[1] + args[2]
    arr = _as_tuple(fn(*args))
    cfn = _compiled(fn)
    for i in range(n):
        sc_args = [a if isinstance(a, bool) else float(a[i]) for a in args]
        sc = _as_tuple(fn(*sc_args))
        co = _as_tuple(cfn(*sc_args))
        assert len(sc) == len(co) == len(arr)
        for j in range(len(sc)):
            assert float(sc[j]) == float(np.asarray(arr[j])[i]), f"{name}: scalar vs array, output {j}"
            # compiled: the same expression (wrap_angle, sigmoid: cheaper scalar forms, equal to rounding)
            assert math.isclose(float(co[j]), float(sc[j]), rel_tol=1e-12, abs_tol=1e-12), \
                f"{name}: compiled vs numpy, output {j}"


#: laws with a bool switch: the generic test draws one value; these run both branches
SWITCHED = ("nn_weight_rate_terms (31)", "rise_sign_terms (21)", "rise_integrand_terms (21)",
            "rise_integral_terms (21)")


@pytest.mark.parametrize("name", SWITCHED)
def test_both_branches_of_the_switched_laws(name):
    fn, kinds = LAWS[name]
    rng = np.random.default_rng(7)
    n = 16
    cfn = _compiled(fn)
    for flag in (False, True):
        args = [flag if c == "b" else a for c, a in zip(kinds, _args(kinds, rng, n))]
        arr = _as_tuple(fn(*args))
        for i in range(n):
            sc_args = [a if isinstance(a, bool) else float(a[i]) for a in args]
            sc, co = _as_tuple(fn(*sc_args)), _as_tuple(cfn(*sc_args))
            for j in range(len(sc)):
                assert float(sc[j]) == float(np.asarray(arr[j])[i]), f"{name} [{flag}]: scalar vs array, output {j}"
                assert math.isclose(float(co[j]), float(sc[j]), rel_tol=1e-12, abs_tol=1e-12), \
                    f"{name} [{flag}]: compiled vs numpy, output {j}"


def test_nn_rise_and_torque_laws_hand_worked_values():
    # (11): e_c = v_c - v_bar; anti-windup: |tau| above its bound on either wheel
    assert laws.velocity_tracking_error_terms(1.0, 0.5, 0.25, 1.0) == (0.75, -0.5)
    assert laws.torque_saturated_terms(-3.0, 0.0, 2.0, 2.0) and not laws.torque_saturated_terms(2.0, -2.0, 2.0, 2.0)
    # (19): sigma(0) = 1/2
    assert laws.nn_hidden_terms(0.0) == 0.5
    # (31): F sigma_h e_c = 10 * 0.5 * (1, -2) = (5, -10); sigma-mod 0.1: - 10 * 0.1 * W_h = -(1, 1)
    assert laws.nn_weight_rate_terms(0.5, 1.0, -2.0, 1.0, 1.0, 10.0, 0.1, 0.0, 3.0, False) == (5.0, -10.0)
    assert laws.nn_weight_rate_terms(0.5, 1.0, -2.0, 1.0, 1.0, 10.0, 0.1, 0.0, 3.0, True) == (4.0, -11.0)
    # ... e-mod kappa_e = 0.1 with ||e_c|| = 2: - 10 * 0.2 * W_h
    assert laws.nn_weight_rate_terms(0.5, 1.0, -2.0, 1.0, 1.0, 10.0, 0.0, 0.1, 2.0, True) == (3.0, -12.0)
    assert laws.nn_weight_step_terms(1.0, 2.0, 0.25) == 1.5
    # (21): sgn(0) = 0, boundary layer sat(e_c / phi)
    assert laws.rise_sign_terms(0.0, False, 1.0) == 0.0 and laws.rise_sign_terms(-0.3, False, 1.0) == -1.0
    assert laws.rise_sign_terms(0.25, True, 0.5) == 0.5 and laws.rise_sign_terms(-2.0, True, 0.5) == -1.0
    # (21) integral: I + dt ((k_s+1) alpha e_c + (b1+b2) sgn e_c) = 0 + 0.5 (2*2*0.5 + 4*1) = 3
    assert laws.rise_integral_terms(0.0, 0.5, 2.0, 1.0, 3.0, 1.0, 0.5, False, 1.0) == 3.0
    assert laws.rise_integral_terms(1.0, 0.5, 2.0, 1.0, 3.0, 1.0, 0.5, True, 1.0) == 3.0  # 1 + 0.5 (2 + 2)
    # (21) mu = (k_s+1)(e_c - e_c(0)) + I = 2 * 0.25 + 1; (20) tau_bar = f_hat + mu
    assert laws.rise_feedback_terms(0.5, 0.25, 1.0, 1.0) == 1.5 and laws.rise_torque_terms(1.0, 1.5) == 2.5
    # [15]: f_hat + (k_s+1) e_c = 1 + 4 * 0.5
    assert laws.nn_comparison_torque_terms(1.0, 0.5, 3.0) == 3.0
    # computed torque, M = diag(2, 3), Vm = [[0, -1], [1, 0]], F = (0.1, 0.2), v_c = (1, 2), v_c_dot = 0,
    # e_c = (1, 1), K = 2: M (2, 2) + Vm v_c + F = (4 - 2 + 0.1, 6 + 1 + 0.2)
    t1, t2 = laws.computed_torque_terms(2.0, 0.0, 0.0, 3.0, 0.0, -1.0, 1.0, 0.0, 0.1, 0.2, 1.0, 2.0, 0.0, 0.0,
                                        1.0, 1.0, 2.0, 2.0)
    assert math.isclose(t1, 2.1) and math.isclose(t2, 7.2)


def test_nan_semantics_of_the_compiled_helpers():
    """numpy's semantics in the scalar forms: nan propagates through minimum/maximum/clip, sign(nan) is nan."""
    mn, mx, cl, sg = (_compiled(f) for f in (jitable.minimum, jitable.maximum, jitable.clip, jitable.sign))
    nan = float("nan")
    for f, args in ((mn, (nan, 1.0)), (mn, (1.0, nan)), (mx, (nan, 1.0)), (mx, (1.0, nan)), (cl, (nan, 0.0, 1.0)),
                    (sg, (nan,))):
        assert math.isnan(f(*args))
    assert sg(0.0) == 0.0 and sg(-2.0) == -1.0 and sg(3.0) == 1.0


def test_hand_worked_values():
    # (10): a follower on its slot (e = 0) behind a leader going straight at 1 m/s, headings equal
    assert laws.follower_velocity_terms(1.0, 0.0, 2.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 2.0, 5.0, 16.5) == (1.0, 0.0)
    # ... with e1 = 0.5, k1 = 2: v_c1 = v_i + k1 e1 = 2
    assert laws.follower_velocity_terms(1.0, 0.0, 2.0, 1.0, 0.0, 1.0, 0.0, 0.5, 0.0, 0.0, 0.5, 2.0, 5.0, 16.5)[0] == 2.0
    # (33) on the reference (e = 0): v_c = (v_r, omega_r)
    assert laws.leader_velocity_terms(5.0, 0.3, 0.0, 0.0, 1.0, 0.0, 10.0, 5.0, 4.0) == (5.0, 0.3)
    # (18): 3 - 2*2 + 0 = -1, divided by dt^2 = 0.01: -100
    assert laws.backward_difference_terms(3.0, 2.0, 0.0, 0.1, False) == -1.0
    assert math.isclose(laws.backward_difference_terms(3.0, 2.0, 0.0, 0.1, True), -100.0)
    # B^-1: tau_bar = (10, 2), R = 0.5, r = 0.1 -> (0.05 (10 + 4), 0.05 (10 - 4))
    tr, tl = laws.wheel_torque_terms(10.0, 2.0, 0.5, 0.1)
    assert math.isclose(tr, 0.7) and math.isclose(tl, 0.3)
    # (30) at zero errors and weights: beta1 = K_beta; bounded: min(., beta1_max)
    assert laws.beta1_terms(0.0, 0.0, 0.0, 15.0, 8.0, 15.0, 8.0, 10.0, False, 0.0) == 15.0
    assert laws.beta1_terms(1.0, 1.0, 1.0, 15.0, 8.0, 15.0, 8.0, 10.0, True, 20.0) == 20.0
    # Section IV alpha at zero error and W_term = 0: 5 + (10*10 + 15*8)/20 = 16
    assert laws.alpha_terms(0.0, 0.0, 0.0, 10.0, math.sqrt(5), 20.0, 5.0, 8.0, 15.0, 8.0, 10.0) == 16.0
    assert jitable.sigmoid(0.0) == 0.5 and jitable.smoothstep(0.5) == 0.5 and jitable.smoothstep(2.0) == 1.0


def test_trailing_slot_hand_worked_values():
    # a column (Psi_d = 180 deg, L_d = 1.5 m): a trailer of l = 1.5 m; at |v_i| = 3 m/s it turns at 2 1/s;
    # the trailing heading 0.1 rad left of the leader's: the slot's bearing Psi_d + 0.1, its rotation
    # rate -2 * 0.1, and over dt = 0.02 s the lag decays by exp(-0.04) (exact discretisation)
    psi_t, w_t, th_next = laws.trailing_slot_terms(0.1, 0.0, -3.0, 0.7, 1.5, math.pi, 0.02)
    assert psi_t == math.pi + 0.1 and math.isclose(w_t, -0.2) and math.isclose(th_next, 0.1 * math.exp(-0.04))
    # Psi_d = 120 deg, L_d = 2: l = 2 cos 60 deg = 1 m (rate 5 1/s at 5 m/s), wrapped lag across +-pi
    psi_t, w_t, th_next = laws.trailing_slot_terms(math.pi - 0.05, -math.pi + 0.05, 5.0, 0.0, 2.0, 2 * math.pi / 3,
                                                   0.01)
    assert math.isclose(psi_t, 2 * math.pi / 3 - 0.1) and math.isclose(w_t, 0.5)
    assert math.isclose(th_next, math.pi - 0.05 + 0.1 * (1 - math.exp(-0.05)))
    # a slot level with or ahead of the axle (line abreast, Psi_d = +-90 deg; ahead): the printed slot, exactly
    for psi_d in (math.pi / 2, -math.pi / 2, 0.3):
        assert laws.trailing_slot_terms(0.4, 0.1, 3.0, 0.7, 1.5, psi_d, 0.02) == (psi_d, 0.7, 0.1)


def test_layout_tables():
    lay = Layout("X_", (("A", 1, "", "a"), ("B", 3, "", "b"), ("C", 2, "", "c")))
    assert lay.constants("X_") == {"X_A": 0, "X_B": 1, "X_C": 4} and lay.n == 6
    with pytest.raises(ValueError, match="duplicate"):
        Layout("X_", (("A", 1, "", ""), ("A", 1, "", "")))
    with pytest.raises(ValueError, match="size"):
        Layout("X_", (("A", 0, "", ""),))


def test_kernel_layouts_are_generated_from_their_tables():
    """Every packed index of the policy kernel comes from its table: consecutive, no gaps, no overlaps."""
    from rise_formation_env.controllers import sample_kernel as k

    assert [getattr(k, "P_" + row[0]) for row in k._PARAMS] == list(range(len(k._PARAMS)))
    assert k.P_ROBOT == len(k._PARAMS)
    offs = [getattr(k, "I_" + row[1]) for row in k._STATE]
    assert offs == list(range(k.I_SW, k.I_SW + len(k._STATE))) and k.I_NS == offs[-1] + 1
    assert k.I_OBS == k.I_NS + 1 and k.N_I == k.I_OBS + len(k.OBS_FIELDS)
    assert [getattr(k, "F_" + row[0].upper()) for row in k._OBS_FIELDS] == list(range(len(k._OBS_FIELDS)))
