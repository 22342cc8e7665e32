"""Equation-level tests of the plant path: one definition, three ways to call it.

Every :func:`~rise_formation_env.sim.elementwise.jitable` equation of
:mod:`.dynamics`, :mod:`.rng`, :mod:`.reference`, :mod:`.formation` and
:mod:`.obstacles` (and the helpers of :mod:`.elementwise`) is called

* on arrays (what the numpy backend does),
* element by element on Python scalars (plain Python, no numba), and
* compiled by numba on scalars (what the kernel does),

and the three must agree (bit for bit on the integer random streams; to
rounding on the floats: numpy's SIMD ``sin``/``cos``/``log`` and the scalar
shortcuts of :mod:`.elementwise` differ in the last bits). Hand-worked values
pin the equations themselves, so a mismatch names the equation, not "obs
differ at step k".
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rise_formation_env.sim import dynamics, elementwise, formation, knn_sensing, obstacles, outcomes, reference, rng

numba = pytest.importorskip("numba")

N = 48
R = np.random.default_rng(1234)


def _u(lo, hi, n=N):
    return R.uniform(lo, hi, n)


def _with_zeros(a):
    a = a.copy()
    a[:3] = (0.0, -0.0, 0.0)
    return a


# (function, argument arrays): floats drawn where the equation is used
CASES = {
    "point_velocity": (dynamics.point_velocity, lambda: (*np.split(np.stack([np.sin(t := _u(-4, 4)), np.cos(t)]), 2),
                                                         _u(-3, 3), _u(-2, 2), _u(0, .5))),
    "plant_rates": (dynamics.plant_rates, lambda: (np.sin(t := _u(-4, 4)), np.cos(t), _u(-3, 3), _u(-2, 2), _u(-50, 50),
                                                   _u(-5, 5), _u(-1, 1), _u(-1, 1), _u(5, 12), _u(1, 3), _u(0, .2),
                                                   _u(.1, .5), _u(0, 1), _u(0, 1), _u(0, 1), _u(0, 1))),
    "coriolis_terms": (dynamics.coriolis_terms, lambda: (_u(-3, 3), _u(-2, 2), _u(5, 12), _u(0, .2))),
    "friction_terms": (dynamics.friction_terms, lambda: (_with_zeros(_u(-3, 3)), _with_zeros(_u(-2, 2)), _u(0, 2),
                                                         _u(0, 2), _u(0, 2), _u(0, 2))),
    "body_inputs": (dynamics.body_inputs, lambda: (_u(-5, 5), _u(-5, 5), _u(.1, .3), _u(.03, .08))),
    "wheel_torque_pair": (dynamics.wheel_torque_pair, lambda: (_u(-50, 50), _u(-5, 5), _u(.1, .3), _u(.03, .08))),
    "body_acceleration": (dynamics.body_acceleration, lambda: (_u(-3, 3), _u(-2, 2), _u(-50, 50), _u(-5, 5),
                                                               _u(-1, 1), _u(-1, 1), _u(5, 12), _u(1, 3), _u(0, .2),
                                                               _u(0, 1), _u(0, 1), _u(0, 1), _u(0, 1))),
    "rk4_plant": (dynamics.rk4_plant, lambda: (_u(-9, 9), _u(-9, 9), _u(-4, 4), _u(-3, 3), _u(-2, 2), _u(-50, 50),
                                               _u(-5, 5), _u(-1, 1), _u(-1, 1), _u(5, 12), _u(1, 3), _u(0, .2),
                                               _u(.1, .5), _u(0, 1), _u(0, 1), _u(0, 1), _u(0, 1), _u(1e-3, 1e-2))),
    "pi_velocity_loop": (dynamics.pi_velocity_loop, lambda: (_u(-5, 5), _u(-2, 2), _u(-5, 5), _u(-2, 2), _u(-1, 1),
                                                             _u(-1, 1), _u(5, 12), _u(1, 3), _u(.1, .3), _u(.03, .08),
                                                             _u(1, 20), _u(0, 10), _u(1e-3, 1e-2), _u(.5, 20))),
    "ziggurat_tail": (rng.ziggurat_tail, lambda: (_u(1e-12, 1), _u(1e-12, 1))),
    "bump_turn": (reference.bump_turn, lambda: (_u(-1, 12), _u(0, 5), _u(.5, 4), _u(-2, 2))),
    "sine_turn": (reference.sine_turn, lambda: (_u(0, 40), _u(-1, 1), _u(1, 20), _u(-3, 3))),
    "reference_rk4": (reference.reference_rk4, lambda: (_u(-9, 9), _u(-9, 9), _u(-4, 4), *(_u(0, 6) for _ in range(3)),
                                                        *(_u(-2, 2) for _ in range(3)), _u(1e-3, 1e-2))),
    "point_behind": (formation.point_behind, lambda: (_u(-9, 9), _u(-9, 9), np.cos(t := _u(-4, 4)), np.sin(t),
                                                      _u(0, .5))),
    "leader_separation_bearing": (formation.leader_separation_bearing,
                                  lambda: (_u(-9, 9), _u(-9, 9), _u(-9, 9), _u(-9, 9), (t := _u(-4, 4)), np.cos(t),
                                           np.sin(t), _u(0, .5))),
    "reference_error": (formation.reference_error, lambda: (_u(-9, 9), _u(-9, 9), _u(-4, 4), _u(-9, 9), _u(-9, 9),
                                                            (t := _u(-4, 4)), np.cos(t), np.sin(t), _u(0, .5))),
    "circle_edge": (obstacles.circle_edge, lambda: (_u(-9, 9), _u(-9, 9), _u(-9, 9), _u(-9, 9), _u(0, 2))),
    "wall_edge": (obstacles.wall_edge, lambda: (_u(-3, 3), _u(-3, 3), _u(-2, -.5), _u(.5, 2), _u(-2, -.5),
                                                _u(.5, 2))),
    "sensed_reading": (obstacles.sensed_reading, lambda: (_u(-1, 8), _u(-3, 3), _u(-3, 3), _u(-4, 4), _u(4, 6),
                                                          _u(0, .2))),
    "path_arc": (obstacles.path_arc, lambda: (_u(0, 20), np.full(N, 10.0), R.uniform(size=N) < .5)),
    "path_point": (obstacles.path_point, lambda: (_u(0, 10), _u(0, 5), _u(-3, 3), _u(-3, 3), np.cos(t := _u(-4, 4)),
                                                  np.sin(t))),
    "formation_error": (outcomes.formation_error, lambda: (R.uniform(size=N) < .5, _u(-3, 3), _u(-3, 3), _u(-3, 3),
                                                           _u(-1, 1), _u(-1, 1))),
    "reward_terms": (outcomes.reward_terms, lambda: (_u(0, 5), _u(-5, 5), _u(-5, 5), R.uniform(size=N) < .3, _u(1, 30),
                                                     _u(0, 2), _u(0, 1), _u(0, 10))),
    "error_runaway": (outcomes.error_runaway, lambda: (R.uniform(size=N) < .3, _u(-9, 9), _u(-9, 9), _u(-9, 9),
                                                       _u(0, 8))),
    "observation_row": (outcomes.observation_row, lambda: (R.uniform(size=N) < .3, R.uniform(size=N) < .3,
                                                           *(_u(-5, 5) for _ in range(23)))),
    "divergence_code": (outcomes.divergence_code, lambda: tuple(R.uniform(size=N) < p for p in (.8, .3, .3, .3))),
    "slot_reading": (knn_sensing.slot_reading, lambda: (R.uniform(size=N) < .7, _u(-1, 5), np.cos(t := _u(-4, 4)),
                                                        np.sin(t), *(_u(-1, 1) for _ in range(4)), _u(-4, 4),
                                                        *(_u(-2, 2) for _ in range(4)), _u(0, .1), _u(0, .1),
                                                        _u(0, .1), _u(0, .2), _u(4, 6))),
    "wrap_angle": (elementwise.wrap_angle, lambda: (np.concatenate((_u(-20, 20, N - 4), [np.pi, -np.pi, 3 * np.pi,
                                                                                        0.0])),)),
    "atan2_terms": (elementwise.atan2_terms, lambda: (np.concatenate((_u(-3, 3, N - 4), [0.0, 1.0, 0.0, -2.0])),
                                                      np.concatenate((_u(-3, 3, N - 4), [0.0, 0.0, -1.0, -2.0])))),
    "sign": (elementwise.sign, lambda: (np.concatenate((_u(-2, 2, N - 3), [0.0, -0.0, np.nan])),)),
    "clip": (elementwise.clip, lambda: (_u(-3, 3), _u(-2, 0), _u(0, 2))),
    "sincos_near": (elementwise.sincos_near, lambda: (np.sin(t := _u(-4, 4)), np.cos(t), t, t + _u(-.2, .2))),
}

_COMPILED: dict = {}


def _compiled(fn):
    if fn not in _COMPILED:
        _COMPILED[fn] = numba.njit(error_model="numpy")(fn)
    return _COMPILED[fn]


def _tuple(r):
    return tuple(r) if isinstance(r, tuple) else (r,)


@pytest.mark.parametrize("name", sorted(CASES))
def test_array_scalar_and_compiled_calls_agree(name):
    fn, make = CASES[name]
    args = [np.asarray(a) for a in make()]
    args = [a.reshape(-1) for a in args]
    with np.errstate(all="ignore"):
        arr = [np.asarray(x) for x in _tuple(fn(*args))]
    comp = _compiled(fn)
    for i in range(N):
        s = [a[i].item() for a in args]
        with np.errstate(all="ignore"):
            py = _tuple(fn(*s))
        cc = _tuple(comp(*s))
        for k, (a_, p_, c_) in enumerate(zip(arr, py, cc)):
            what = f"{name} output {k} at {s}"
            np.testing.assert_allclose(float(p_), float(a_[i]), rtol=1e-14, atol=1e-14, err_msg="python " + what)
            np.testing.assert_allclose(float(c_), float(a_[i]), rtol=1e-12, atol=1e-13, err_msg="compiled " + what)


def test_integer_random_streams_identical_in_all_three_forms():
    keys = R.integers(0, 2**63, 16, dtype=np.uint64)
    ctr = R.integers(0, 10**6, 16, dtype=np.uint64)
    st = np.uint64(rng.STREAM_NOISE)
    with np.errstate(over="ignore"):
        base = rng.stream_base(keys, ctr, st)
        uni = rng.uniform_at(base, np.uint64(7))
    cb, cu = _compiled(rng.stream_base), _compiled(rng.uniform_at)
    for k, c, b, u in zip(keys, ctr, base, uni):
        with np.errstate(over="ignore"):
            assert rng.stream_base(k, c, st) == b == cb(k, c, st)
            assert rng.uniform_at(b, np.uint64(7)) == u == cu(b, np.uint64(7))
    # rng.uniform is uniform_at of 0..n-1
    with np.errstate(over="ignore"):
        np.testing.assert_array_equal(rng.uniform(keys, ctr, rng.STREAM_NOISE, 9)[:, 7], uni)


def test_mix_is_splitmix64():
    # SplitMix64 from state 0: the first output is the finaliser of 0 + golden gamma
    with np.errstate(over="ignore"):
        assert int(rng.mix(np.uint64(0))) == 0xE220A8397B1DCDAF
        assert int(_compiled(rng.mix)(np.uint64(0))) == 0xE220A8397B1DCDAF


def test_atan2_is_within_one_ulp_of_libm_and_identical_compiled():
    r = np.random.default_rng(7)
    n = 200_000
    y = r.normal(size=n) * np.exp(r.uniform(-30, 30, n))
    x = r.normal(size=n) * np.exp(r.uniform(-30, 30, n))
    y[:4], x[:4] = (0.0, 1.0, -1.0, 0.0), (2.0, 0.0, 0.0, -3.0)
    a = elementwise.atan2(y, x)
    want = np.arctan2(y, x)
    assert (np.abs(a - want) <= np.spacing(np.abs(want))).all()
    assert (np.abs(a) <= np.pi).all() and a[3] == np.pi and a[0] == 0.0
    assert np.isnan(elementwise.atan2(np.array([np.nan, 1.0]), np.array([1.0, np.nan]))).all()

    @numba.njit(error_model="numpy")
    def compiled(y, x, out):
        for i in range(y.size):
            out[i] = elementwise.atan2(y[i], x[i])

    out = np.empty(n)
    compiled(y, x, out)
    np.testing.assert_array_equal(out, a)


def test_normal_stream_is_normal_at_of_the_stream_base():
    keys = np.array([rng.seed_key(s) for s in range(4)])
    ctr = np.arange(4, dtype=np.uint64)
    z = rng.normal(keys, ctr, rng.STREAM_DISTURBANCE, 7)
    with np.errstate(over="ignore"):
        base = rng.stream_base(keys, ctr, np.uint64(rng.STREAM_DISTURBANCE))
    np.testing.assert_array_equal(z, rng.normal_at(base[:, None], np.arange(7, dtype=np.uint64)))
    np.testing.assert_array_equal(z[:, 3], rng.normal_at(base, np.uint64(3)))


def test_hand_worked_values():
    assert dynamics.point_velocity(0.0, 1.0, 2.0, 3.0, 0.5) == (2.0, 1.5)
    # rewards: the leader's |(e1, e2)| + |e3|, a follower's |L_d - L| + |Psi error|; effort |tau|^2 / tau_max^2
    assert outcomes.formation_error(True, 3.0, 4.0, -1.0, 9.0, 9.0) == 6.0
    assert outcomes.formation_error(False, 3.0, 4.0, -1.0, -0.5, 0.25) == 0.75
    assert outcomes.reward_terms(2.0, 3.0, 4.0, True, 25.0, 1.0, 2.0, 10.0) == (-2.0, -2.0, -10.0)
    assert outcomes.reward_terms(2.0, 3.0, 4.0, False, 25.0, 1.0, 2.0, 10.0)[2] == 0.0
    # the first failed test names the cause: non-finite, |v|, |omega|, formation error
    C = outcomes
    assert C.divergence_code(True, False, False, False) == C.CAUSE_NONE
    assert C.divergence_code(False, True, True, True) == C.CAUSE_NONFINITE
    assert C.divergence_code(True, True, True, True) == C.CAUSE_SPEED
    assert C.divergence_code(True, False, True, True) == C.CAUSE_OMEGA
    assert C.divergence_code(True, False, False, True) == C.CAUSE_ERROR
    np.testing.assert_array_equal(outcomes.divergence_scale(2.0, np.array([True, False, False]),
                                                            np.array([[0.0, 1.5, 3.0]])), [[6.0, 3.0, 6.0]])
    # an empty k-nearest slot: (range, 0, 0, 0), not valid; a sensed one: its point, valid
    assert knn_sensing.slot_reading(False, 1.0, 1.0, 0.0, 0, 0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0.1, 5.0) == (
        5.0, 0.0, 0.0, 0.0, 0.0)
    assert knn_sensing.slot_reading(True, 1.0, 0.0, 1.0, 0, 0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0.1, 5.0) == (
        pytest.approx(0.0, abs=1e-15), 1.0, 0.0, 0.0, 1.0)
    assert dynamics.coriolis_terms(2.0, 3.0, 10.0, 0.1) == pytest.approx((-9.0, 6.0))
    assert dynamics.friction_terms(-2.0, 0.0, 1.0, 2.0, 3.0, 4.0) == (-5.0, 0.0)
    f, n = dynamics.body_inputs(1.0, 0.5, 0.2, 0.05)
    assert (f, n) == pytest.approx((30.0, 2.0))
    assert dynamics.wheel_torque_pair(f, n, 0.2, 0.05) == pytest.approx((1.0, 0.5))
    # no input, no friction, a = 0: straight line at constant speed, and a constant turn
    x, y, th, v, w = dynamics.rk4_plant(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0, 2.0, 0.0, 0.3,
                                        0.0, 0.0, 0.0, 0.0, 0.1)
    assert (x, y, th, v, w) == pytest.approx((0.1, 0.0, 0.0, 1.0, 0.0))
    th1 = dynamics.rk4_plant(0.0, 0.0, 0.3, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 10.0, 2.0, 0.0, 0.3,
                             0.0, 0.0, 0.0, 0.0, 0.01)[2]
    assert th1 == pytest.approx(0.32)
    # PI loop: a saturated command holds the integrators
    t0, t1, iv, iw, sat = dynamics.pi_velocity_loop(100.0, 0.0, 0.0, 0.0, 0.3, 0.0, 10.0, 2.0, 0.2, 0.05,
                                                    10.0, 1.0, 0.01, 5.0)
    assert sat and (t0, t1, iv, iw) == (5.0, 5.0, 0.3, 0.0)
    # ziggurat tail: u1 = 1 gives R itself; accepted iff -2 log u2 > x^2
    assert rng.ziggurat_tail(1.0, 0.5) == (rng._ZIG_R, True)
    x = math.log(2.0) / rng._ZIG_R
    assert rng.ziggurat_tail(0.5, math.exp(-0.5 * x * x) * 0.999)[1] and not rng.ziggurat_tail(0.5, math.exp(-0.5 * x * x) * 1.001)[1]
    # a bump turn turns by its angle
    tt = np.linspace(1.0, 3.0, 20001)
    w = reference.bump_turn(tt, 1.0, 2.0, 0.7)[0]
    assert np.sum((w[1:] + w[:-1]) * 0.5 * np.diff(tt)) == pytest.approx(0.7, rel=1e-8)
    assert reference.sine_turn(0.0, 0.5, 4.0, 0.0) == pytest.approx((0.0, 0.5 * 2 * np.pi / 4.0, 0.0))
    assert reference.reference_rk4(0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.1) == pytest.approx((0.2, 0.0, 0.0))
    assert formation.point_behind(1.0, 2.0, 1.0, 0.0, 0.5) == (0.5, 2.0)
    L, psi = formation.leader_separation_bearing(0.0, 2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    assert (L, psi) == pytest.approx((2.0, np.pi / 2))
    assert formation.reference_error(0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 1.0, 0.0, 0.3) == (0.0, 0.0, 0.0)
    assert obstacles.circle_edge(0.0, 0.0, 3.0, 4.0, 1.0) == (4.0, 3.0, 4.0)
    assert obstacles.wall_edge(0.0, 0.0, 1.0, 2.0, -1.0, 1.0) == (1.0, 1.0, 0.0)
    e, nx, ny = obstacles.wall_edge(1.2, 0.0, 1.0, 2.0, -1.0, 1.0)  # inside, nearest side: the left one
    assert (e, nx, ny) == pytest.approx((-0.2, 1.0, 0.0))
    assert obstacles.sensed_reading(6.0, 1.0, 0.0, 0.0, 5.0, 0.1) == (5.0, 0.0)
    assert obstacles.sensed_reading(0.01, 0.0, 1.0, 0.0, 5.0, 0.1) == pytest.approx((0.1, np.pi / 2))
    # ping-pong path of length 10: at s_raw = 12 it is 2 m back from the end, on the last segment
    assert obstacles.path_arc(12.0, 10.0, False) == (True, 8.0)
    assert obstacles.path_arc(12.0, 10.0, True) == (False, 10.0)  # loop: clipped
    assert obstacles.path_point(8.0, 5.0, 5.0, 0.0, 1.0, 0.0) == (8.0, 0.0)


def test_layouts_are_generated_from_their_tables():
    import pickle

    from rise_formation_env.sim import layouts

    lay = layouts.Layout("demo", [("a", 1, "m", ""), ("b", 3, "", ""), ("c", 2, "s", "")])
    assert (lay.at.A, lay.at.B, lay.at.C, lay.n) == (0, 1, 4, 6)
    assert lay.slice("b") == slice(1, 4) and lay.names() == ("a", "b", "c")
    ext = lay.extended("demo", [("d", 2, "", "")])
    assert ext.offset("d") == 6 and ext.n == 8 and ext.at.C == lay.at.C
    assert pickle.loads(pickle.dumps(ext)) == ext
    with pytest.raises(KeyError, match="fields"):
        lay.offset("z")
    with pytest.raises(ValueError, match="duplicate"):
        layouts.Layout("bad", [("a", 1, "", ""), ("a", 1, "", "")])
    # the observation table: 24 base columns in the documented order, optional fields appended after them
    assert layouts.OBS.n == 24 and layouts.OBS.slice("ref_error") == slice(14, 17)
    assert layouts.observation_layout(None) is layouts.OBS
    saved = list(layouts.OPTIONAL_OBSERVATION_FIELDS)
    layouts.OPTIONAL_OBSERVATION_FIELDS[:] = [("demo_points", lambda cfg: 2 * cfg, lambda cfg: cfg > 0, "m", "")]
    try:
        assert layouts.observation_layout(3).slice("demo_points") == slice(24, 30)
        assert layouts.observation_layout(0) == layouts.OBS
    finally:
        layouts.OPTIONAL_OBSERVATION_FIELDS[:] = saved
    # the shipped optional rows: obstacles.sensing k_nearest appends 10 k columns after the base ones
    from rise_formation_env.sim.config import load_scenario
    knn = load_scenario({"base": "paper_scenario2", "obstacles": {"sensing": "k_nearest", "k": 3}})
    lay = layouts.observation_layout(knn)
    assert lay.n == 24 + 30 and lay.slice("near_obstacles_position") == slice(24, 30)
    assert lay.slice("near_robots_valid") == slice(51, 54)
    assert layouts.observation_layout(load_scenario("paper_scenario2")) == layouts.OBS
    # every kernel output row is named once, in the order the core reads them
    from rise_formation_env.sim import core, step_kernel as kernels

    assert core.RAW_FLOAT_FIELDS == kernels.FR_FIELDS == layouts.FR.names()
    assert kernels.BR_FIELDS == ("collision", "saturated")


def test_observation_row_fills_the_documented_columns():
    """Each value lands in its field of layouts.OBSERVATION_FIELDS; the root gets no leader values (0, its own
    heading), only robot 0 the reference error, is_root 1/0."""
    from rise_formation_env.sim.layouts import OBS

    args = dict(L_m=1.5, psi_m=-0.3, L_d=2.0, psi_d=0.7, v_m=4.9, w_m=0.2, theta=0.1, lv_m=5.1, lw_m=-0.1, ltheta=0.05,
                ltau_r=12.0, ltau_l=-8.0, s_j=3.5, theta_s=-1.2, e1=0.01, e2=-0.02, e3=0.03, v_r=5.0, w_r=0.4,
                vd_r=0.0, wd_r=0.05, vdd_r=0.0, wdd_r=-0.01)
    lay = OBS.slices()

    def row(root, first):
        r = np.array(outcomes.observation_row(root, first, *args.values()), dtype=float)
        assert r.shape == (OBS.n,)
        return {name: r[sl].tolist() for name, sl in lay.items()}

    f = row(False, False)
    assert f["separation"] == [1.5] and f["bearing"] == [-0.3] and f["separation_d"] == [2.0]
    assert f["bearing_d"] == [0.7] and f["v"] == [4.9] and f["omega"] == [0.2] and f["theta"] == [0.1]
    assert f["leader_v"] == [5.1] and f["leader_omega"] == [-0.1] and f["leader_theta"] == [0.05]
    assert f["leader_tau"] == [12.0, -8.0] and f["obstacle_distance"] == [3.5] and f["obstacle_angle"] == [-1.2]
    assert f["ref_error"] == [0.0, 0.0, 0.0] and f["ref_velocity"] == [5.0, 0.4]
    assert f["ref_acceleration"] == [0.0, 0.05] and f["ref_jerk"] == [0.0, -0.01] and f["is_root"] == [0.0]
    r = row(True, True)
    assert r["separation"] == [0.0] and r["bearing"] == [0.0] and r["leader_v"] == [0.0] and r["leader_omega"] == [0.0]
    assert r["leader_theta"] == [0.1] and r["leader_tau"] == [0.0, 0.0] and r["is_root"] == [1.0]
    assert r["ref_error"] == [0.01, -0.02, 0.03] and r["v"] == [4.9]


def test_error_runaway_hand_worked():
    """The leader's |(e1, e2)| and a follower's |L_d - L| against the limit; NaN does not count."""
    assert bool(outcomes.error_runaway(True, 3.0, 4.0, 99.0, 4.9)) and not outcomes.error_runaway(True, 3.0, 4.0, 99.0, 5.0)
    assert bool(outcomes.error_runaway(False, 99.0, 99.0, -2.5, 2.0)) and not outcomes.error_runaway(False, 99.0, 99.0, 1.0, 2.0)
    assert not outcomes.error_runaway(False, 0.0, 0.0, float("nan"), 2.0)
