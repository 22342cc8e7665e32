"""The control sample's stateful steps (controllers.sample_steps) are written once for both backends.

Each composition called on numpy arrays, element by element on Python scalars and compiled by numba
gives the same values; a few hand-worked properties; and both backends call the compositions instead
of re-composing their laws (the numpy policy by a spy on a closed loop, the compiled kernel by an AST
scan of its module: numba inlines the calls, so they cannot be spied on at run time).
"""

from __future__ import annotations

import ast
import inspect
import math

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.controllers import policies, sample_kernel, sample_steps
from rise_formation_env.sim.layouts import OBSERVATION_FIELDS

numba = pytest.importorskip("numba")

STEPS = ("nn_input_terms", "setpoint_error_terms", "printed_avoidance_terms", "stabilised_edge_terms",
         "sensed_edge_rate_terms", "stabilised_shift_terms", "stabilised_command_terms", "safety_term_terms",
         "blocked_fraction_terms")
#: argument kinds by name: per-element state flags, configuration switches (one bool), angles, distances
#: around s_d, values the generator fixes (s_d = 1.5 > s_full, cap >= lateral max); other gains positive
FLAGS = {"root", "follower", "fresh", "was_active", "restart", "was_engaged", "engaged"}
SWITCHES = {"paper", "capped", "no_reverse", "keep_encounter", "projection", "gap", "gap_commit"}
ANGLES = {"ths", "ths_prev", "psi", "psi_d", "theta_ij", "theta", "theta_i", "e3"}
DISTANCES = {"s", "s_prev"}
FIXED = {"s_d": 1.5, "s_full": 0.5, "shift_lateral_max": 1.2, "shift_lateral_cap": 3.0, "dt": 0.01}
POSITIVE = {"L", "L_d", "d", "k1", "k2", "k3", "K_L", "K_psi", "shift_max", "hysteresis", "jump_distance",
            "jump_angle", "G", "kappa", "beta_o", "ahead", "rate_tau", "look_ahead", "tie", "flip_margin",
            "shift_block_rate", "shift_rate_max", "shift_rate_speed", "tau_attack", "tau_release",
            "error_max_along", "error_max_across", "L_s", "k_v", "s_stop", "gap_tie", "gap_cap", "gap_left",
            "gap_hold"}


def _args(name: str, rng: np.random.Generator, n: int, switch: bool) -> list:
    out = []
    for arg in inspect.signature(getattr(sample_steps, name)).parameters:
        if arg in FIXED:
            out.append(np.full(n, FIXED[arg]))
        elif arg == "side_prev":
            out.append(rng.integers(-1, 2, n).astype(float))
        elif arg in FLAGS:
            out.append(rng.integers(0, 2, n).astype(bool))
        elif arg in SWITCHES:
            out.append(switch)
        elif arg in ANGLES:
            out.append(rng.uniform(-3.0, 3.0, n))
        elif arg in DISTANCES:
            out.append(rng.uniform(0.3, 2.5, n))
        elif arg in POSITIVE:
            out.append(rng.uniform(0.2, 3.0, n))
        else:
            out.append(rng.uniform(-4.0, 4.0, n))
    return out


def _compiled(fn):
    n = fn.__code__.co_argcount
    names = ", ".join(f"a{i}" for i in range(n))
    ns = {"fn": fn}
    exec(f"def call({names}):\n    return fn({names})", ns)  # noqa: S102 - a fixed-arity test wrapper
    return numba.njit(error_model="numpy")(ns["call"])


def _scalar(a, i):
    if isinstance(a, bool):
        return a
    v = a[i]
    return bool(v) if isinstance(v, np.bool_) else float(v)


@pytest.mark.parametrize("switch", [False, True])
@pytest.mark.parametrize("name", STEPS)
def test_array_scalar_and_compiled_calls_agree(name, switch):
    fn = getattr(sample_steps, name)
    rng = np.random.default_rng(abs(hash((name, switch))) % 2**32)
    n = 200
    args = _args(name, rng, n, switch)
    arr = fn(*args)
    arr = arr if isinstance(arr, tuple) else (arr,)
    cfn = _compiled(fn)
    for i in range(n):
        sc_args = [_scalar(a, i) for a in args]
        sc = fn(*sc_args)
        sc = sc if isinstance(sc, tuple) else (sc,)
        co = cfn(*sc_args)
        co = co if isinstance(co, tuple) else (co,)
        assert len(sc) == len(co) == len(arr)
        for j in range(len(sc)):
            a_ij = np.broadcast_to(np.asarray(arr[j]), (n,))[i]
            assert float(sc[j]) == float(a_ij) or (math.isnan(float(sc[j])) and math.isnan(float(a_ij))), \
                f"{name}: scalar vs array, output {j}"
            # compiled: wrap_angle / sigmoid have cheaper scalar forms, equal up to rounding
            assert math.isclose(float(co[j]), float(sc[j]), rel_tol=1e-9, abs_tol=1e-9) or (
                math.isnan(float(co[j])) and math.isnan(float(sc[j]))), f"{name}: compiled vs numpy, output {j}"


def test_hand_worked_properties():
    # (19): the leader's input is zero padded to NN_INPUTS, with its own velocities in place of the leader's
    vals = tuple(float(v) for v in range(1, 18))
    assert sample_steps.nn_input_terms(True, *vals) == (1.0, *vals[:9], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert sample_steps.nn_input_terms(False, *vals) == (1.0, *vals[:7], *vals[9:])
    assert len(vals[:7] + vals[9:]) + 1 == sample_steps.NN_INPUTS == 16
    # printed avoidance: beyond s_d nothing is active, the nominal (10) comes back, the integral is 0
    common = dict(follower=True, fresh=False, ths_prev=0.1, int1_prev=0.3, int2_prev=-0.2, ths=0.1, L=1.0, psi=0.5,
                  L_d=1.0, psi_d=0.5, v_i=1.0, omega_i=0.0, omega=0.0, theta_ij=0.0, cos_ij=1.0, sin_ij=0.0,
                  sin_ijr=0.0, e3=0.0, vc1=0.7, vc2=-0.4, dt=0.01, d=0.4, k1=5.0, k2=5.0, k3=16.5, s_d=1.5, K_L=0.9,
                  K_psi=1.5, capped=False, shift_max=0.0, hysteresis=0.0, jump_distance=0.2, jump_angle=0.5, G=3.0,
                  kappa=2.0, beta_o=0.5)
    out = sample_steps.printed_avoidance_terms(paper=True, was_active=True, s_prev=2.0, side_prev=1.0, s=2.0, **common)
    vc1, vc2, L_s, psi_s, _c, _s, e1, e2, e3, active, side, I1, I2 = out
    assert (vc1, vc2, L_s, psi_s) == (0.7, -0.4, 1.0, 0.5) and not active and side == 0.0 and I1 == I2 == 0.0
    # ... inside s_d (s = 1, side sgn(theta_js psi_d) = +1): L_d(t) = L_d - (K_L/2) (1/s - 1/s_d)^2 by (37),
    # a new encounter restarts the integral of (46) from 0 before its Euler step
    out = sample_steps.printed_avoidance_terms(paper=True, was_active=False, s_prev=1.0, side_prev=0.0, s=1.0,
                                               **common)
    assert out[9] and out[10] == 1.0 and math.isclose(out[2], 1.0 - 0.45 * (1.0 / 3.0) ** 2)
    assert math.isclose(out[11], 0.01 * (6.0 * out[6] + 0.5 * np.sign(out[6])))
    # the fraction of v_c1 cut by a safety term: (2 - 0.5)/2, only while engaged; never negative
    assert sample_steps.blocked_fraction_terms(2.0, 0.5, True) == 0.75
    assert sample_steps.blocked_fraction_terms(2.0, 0.5, False) == 0.0
    assert sample_steps.blocked_fraction_terms(0.5, 2.0, True) == 0.0
    # stabilised shift: an edge point far away (s_p >= s_d) is no threat; the shift releases toward 0
    gains = dict(psi_d=-0.5, v_i=5.0, dt=0.01, look_ahead=0.5, s_d=1.5, s_full=0.5, tie=0.1, flip_margin=0.4,
                 shift_lateral_max=1.2, shift_lateral_cap=3.0, shift_block_rate=2.0, shift_rate_max=5.0,
                 shift_rate_speed=1.0, tau_attack=0.05, tau_release=0.6,
                 gap=False, gap_left=0.0, gap_right=0.0, gap_tie=0.5, gap_cap=3.5, gap_commit=False, gap_own=0.0,
                 gap_hold=0.1)
    delta, engaged, side, level, extra = sample_steps.stabilised_shift_terms(
        True, False, True, 1.0, 1.0, 0.5, 1.0, 0.8, 5.0, 0.0, 0.0, 0.0, **gains)
    assert not engaged and side == level == extra == 0.0 and 0.0 < delta < 0.8
    # ... a point dead ahead at 0.4 m: full threat, outward side sgn(psi_d) on a new encounter, shift grows
    delta, engaged, side, level, extra = sample_steps.stabilised_shift_terms(
        True, False, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0, **gains)
    assert engaged and side == -1.0 and level == 1.0 and delta < 0.0
    # the leader (root) never avoids
    assert sample_steps.stabilised_shift_terms(
        False, False, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.4, 0.0, 0.0, 0.0, **gains)[:2] == (0.0, False)


# ---------------------------------------------------------------------------
# No twins: both backends call the compositions
# ---------------------------------------------------------------------------

#: composition -> the laws it composes, (array form the numpy policies would call, ``*_terms`` form the
#: kernel would call): a backend calling these itself would be composing the step again
COMPOSED = {
    "printed_avoidance_terms": (("avoidance_side", "avoidance_side_terms"),
                                ("shifted_setpoint", "shifted_setpoint_terms"),
                                ("setpoint_rate", "setpoint_rate_terms"), ("setpoint_motion", "setpoint_motion_terms"),
                                ("avoidance_drift", "avoidance_drift_terms"),
                                ("avoidance_control_velocity", "avoidance_velocity_terms"),
                                ("avoidance_integral_step", "avoidance_integral_terms"),
                                ("distance_rate_estimate", "distance_rate_estimate")),
    "stabilised_edge_terms": (("edge_point_leader_frame", "edge_point_terms"),
                              ("body_point_velocity", "point_velocity"),
                              ("formation_relative_velocity", "formation_relative_velocity_terms")),
    # (predicted_distance also picks the k_nearest threat point, outside the composition)
    "stabilised_shift_terms": (("threat_level", "threat_level_terms"), ("passing_side", "passing_side_terms"),
                               ("keep_side", "keep_side_terms"), ("lateral_shift_step", "lateral_shift_terms")),
    "stabilised_command_terms": (("laterally_shifted_setpoint", "lateral_setpoint_terms"),
                                 ("saturate_position_error", "saturate_position_error")),
    "safety_term_terms": (("safe_velocity_projection", "safe_projection_terms"),
                          ("safe_speed_limit", "safe_speed_bound_terms")),
}


def _calls(module) -> set[str]:
    """``(module alias, attribute)`` names called in ``module``'s source, as ``alias.attr``."""
    out = set()
    for node in ast.walk(ast.parse(inspect.getsource(module))):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and isinstance(node.func.value,
                                                                                             ast.Name):
            out.add(f"{node.func.value.id}.{node.func.attr}")
    return out


def test_both_backends_call_each_composition_and_neither_recomposes_it():
    numpy_calls, kernel_calls = _calls(policies), _calls(sample_kernel)
    for step in list(COMPOSED) + ["nn_input_terms", "blocked_fraction_terms", "sensed_edge_rate_terms"]:
        assert f"sample_steps.{step}" in numpy_calls, f"the numpy policies do not call sample_steps.{step}"
        assert f"_steps.{step}" in kernel_calls, f"the policy kernel does not call sample_steps.{step}"
    for step, parts in COMPOSED.items():
        for array_law, scalar_law in parts:
            for law in (array_law, scalar_law):
                assert f"laws.{law}" not in numpy_calls, f"policies.py composes {law} itself (use sample_steps.{step})"
                assert f"laws.{law}" not in kernel_calls, \
                    f"sample_kernel.py composes {law} itself (use sample_steps.{step})"
    # the kernel's Coriolis entry is the plant's (sim.dynamics), not written inline
    assert "_dynamics.coriolis_coefficient" in kernel_calls


def test_kernel_observation_fields_and_nn_size_come_from_one_table():
    src = ast.parse(inspect.getsource(sample_kernel))
    for node in ast.walk(src):  # no literal table of observation names in the kernel module
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "_OBS_FIELDS" for t in node.targets):
            assert not isinstance(node.value, ast.Tuple), "_OBS_FIELDS re-lists the observation fields"
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") in ("N_IN", "N_IN_FOLLOWER") for t in
                                                node.targets):
            assert not isinstance(node.value, ast.Constant), "N_IN written as a number"
    assert sample_kernel.OBS_FIELDS == tuple(f[0] for f in OBSERVATION_FIELDS if f[0] != "is_root")
    assert sample_kernel.OBS_WIDTH == tuple(f[1] for f in OBSERVATION_FIELDS if f[0] != "is_root")
    assert sample_kernel.N_IN == policies.N_IN_FOLLOWER == sample_steps.NN_INPUTS


NEAR = {"noise": False, "obstacles.circles": [{"center": [2.0, 2.3], "radius": 0.6},
                                              {"center": [2.5, -3.9], "radius": 0.7}]}


@pytest.mark.parametrize("variant,params,steps", [
    ("paper", {"avoidance": "paper"}, ("printed_avoidance_terms", "nn_input_terms")),
    ("paper", {"avoidance": "shifted_setpoint"}, ("printed_avoidance_terms",)),
    ("stabilised", {}, ("stabilised_edge_terms", "stabilised_shift_terms", "stabilised_command_terms",
                        "safety_term_terms", "blocked_fraction_terms", "nn_input_terms")),
])
def test_numpy_policy_runs_the_compositions(monkeypatch, variant, params, steps):
    """A spy on each composition: the numpy policy's sample goes through it, every sample."""
    counts = dict.fromkeys(steps, 0)
    for step in steps:
        real = getattr(sample_steps, step)

        def spy(*a, _real=real, _step=step):
            counts[_step] += 1
            return _real(*a)

        monkeypatch.setattr(sample_steps, step, spy)
    env = rfe.parallel_env("paper_scenario2", max_cycles=20, **NEAR)
    pol = controllers.make("nn_rise", env, variant=variant, backend="numpy", **params)
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    T = 0
    while env.agents:
        obs, *_ = env.step(pol.act(obs))
        T += 1
    assert T == 20 and counts == dict.fromkeys(steps, T)
