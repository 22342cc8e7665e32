"""The numba backend of the reference policies (``controllers/kernels.py``)
against the numpy laws, and its batch-size exactness.

Agreement is checked open loop: a closed-loop run of the *numpy* policy
records its observations (noise and disturbances on, as configured), then a
numba policy replays them; the actions (float32) and the float64 internal
states must agree to ``rtol = 1e-9``. Replaying isolates the policy from the
plant, so rounding-level differences (libm vs numpy's SIMD ``sin``/``cos``,
the in-range ``wrap`` identity) cannot be amplified by the closed loop.
"""

from __future__ import annotations

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.controllers import sample_kernel as kernels

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")

RTOL, ATOL = 1e-9, 1e-12

#: Scenario II with obstacles moved close to the start (avoidance engages after ~1 s)
NEAR_OBSTACLES = {"obstacles.circles": [
    {"center": [6.0, 2.3], "radius": 0.6},
    {"center": [9.0, -3.9], "radius": 0.7},
    {"center": [12.0, 5.0], "radius": 0.5, "velocity": [0.0, -1.0]},
]}

#: obstacles within a second of the start, noise off (the printed (46) engages ~0.2 s before it diverges)
AT_START = {"noise": False, "obstacles.circles": [
    {"center": [2.0, 2.3], "radius": 0.6},
    {"center": [2.5, -3.9], "radius": 0.7},
    {"center": [3.0, 5.0], "radius": 0.5, "velocity": [0.0, -1.0]},
]}

STATE = ("W", "V", "rise_int", "ec0", "theta_jr", "theta_t", "vc_prev", "vc_prev2", "av_int", "av_side", "s_prev",
         "ths_prev", "av_active", "fresh")


def _record(scenario, name, variant, T, seed=0, over=None, **params):
    """Closed loop with the numpy backend: observations (T, K, D), actions (T, K, 2), avoidance active."""
    env = rfe.parallel_env(scenario, max_cycles=T, **(over or {}))
    pol = controllers.make(name, env, variant=variant, backend="numpy", **params)
    assert pol.backend == "numpy"
    obs, _ = env.reset(seed=seed)
    pol.reset(seed=seed)
    O, A, active = [], [], 0
    while env.agents:
        O.append(np.stack([obs[a] for a in pol.agents]))
        act = pol.act(obs)
        A.append(np.stack([act[a] for a in pol.agents]))
        active += int(np.any(pol.av_active))
        obs, *_ = env.step(act)
    return env, pol, np.array(O), np.array(A), active


def _replay(env, name, variant, O, seed=0, **params):
    pol = controllers.make(name, env, variant=variant, backend="numba", **params)
    assert pol.backend == "numba", pol.backend_reason
    pol.reset(seed=seed)
    A = np.array([pol.act_batch(o[None])[0] for o in O])
    return pol, A


def _assert_agree(ref, pol, A_ref, A):
    np.testing.assert_allclose(A, A_ref, rtol=RTOL, atol=ATOL)
    for n in STATE:
        a, b = getattr(ref, n), getattr(pol, n)
        assert a.shape == b.shape and a.dtype == b.dtype, n
        np.testing.assert_allclose(b, a, rtol=RTOL, atol=ATOL, err_msg=n)
    for n in ("last_alpha", "last_beta1"):  # nn_rise in torque mode only
        a, b = getattr(ref, n, None), getattr(pol, n, None)
        assert (a is None) == (b is None), n
        if a is not None:
            np.testing.assert_allclose(b, a, rtol=RTOL, atol=ATOL, err_msg=n)


CASES = [
    # scenario, controller, variant, steps, overrides, params, avoidance must engage
    ("paper_scenario1", "nn_rise", "paper", 2000, None, {}, False),
    ("paper_scenario1", "nn_rise", "stabilised", 3000, None, {}, False),
    ("paper_scenario1", "nn_rise", "stabilised_high_gain", 3000, None, {}, False),
    ("paper_scenario1", "nn", "paper", 3000, None, {}, False),
    ("paper_scenario1", "computed_torque", "paper", 3000, None, {}, False),
    # (46), diverges (~0.3 s): obstacles at the start so that (46) engages before that (with the
    # shipped layout the printed law diverged before reaching them once the noise stream changed)
    ("paper_scenario2", "nn_rise", "paper", 2000, AT_START, {}, True),
    ("paper_scenario2", "nn_rise", "stabilised", 2500, NEAR_OBSTACLES, {}, True),  # (10) about (37)
    ("paper_scenario2", "nn", "stabilised_high_gain", 2500, NEAR_OBSTACLES, {}, True),
    ("paper_scenario2", "computed_torque", "paper", 2500, NEAR_OBSTACLES, {}, True),
    ("paper_scenario2", "computed_torque", "stabilised", 2500, NEAR_OBSTACLES, {}, True),
    ("paper_scenario2", "nn_rise", "stabilised_high_gain", 2500, NEAR_OBSTACLES,
     {"avoidance": "stabilised"}, True),
    ("paper_scenario2", "nn", "stabilised", 2500, NEAR_OBSTACLES,
     {"avoidance": "stabilised", "safety": "speed_cap"}, True),
    # the trailing slot (laws.trailing_slot_terms): a column (Psi_d = 180 deg), and the wedge avoiding
    ("column_8", "nn_rise", "stabilised_chain", 1500, None, {}, False),
    ("column_8", "computed_torque", "stabilised_chain", 1000, None, {}, False),
    ("paper_scenario2", "nn", "stabilised_chain", 2500, NEAR_OBSTACLES, {}, True),
    ("paper_scenario2", "nn_rise", "paper", 2000, AT_START, {"trailing_slot": True}, True),
]


@pytest.mark.parametrize("scenario,name,variant,T,over,params,engage", CASES,
                         ids=[f"{c[0][-1]}-{c[1]}-{c[2]}-{'-'.join(map(str, c[5].values()))}" for c in CASES])
def test_numba_matches_numpy(scenario, name, variant, T, over, params, engage):
    if params.get("avoidance") not in controllers.policies._CHOICES["avoidance"]:
        pytest.skip(f"avoidance={params['avoidance']!r} not in this version of the policies")
    env, ref, O, A_ref, active = _record(scenario, name, variant, T, over=over, **params)
    if engage:
        assert active > 50, "avoidance never engaged: the case does not test it"
    pol, A = _replay(env, name, variant, O, **params)
    _assert_agree(ref, pol, A_ref, A)


SWITCHES = [
    ("nn_rise", "alpha_w_norm", {}),
    ("nn_rise", "e_mod", {}),
    ("nn_rise", "boundary_layer", {}),
    ("nn_rise", "anti_windup", {}),
    ("nn_rise", "bounded_beta", {"vddot_divide_by_dt2": True, "leader_vddot": "difference"}),
    ("nn_rise", "stabilised", {"N_h": 3, "kappa_e": 0.05, "k1": 4.0, "leader_k2": 6.0}),
    ("nn", "e_mod", {"anti_windup": True}),
    ("nn", "sigma_mod", {"N_h": 7}),
]


@pytest.mark.parametrize("name,variant,params", SWITCHES,
                         ids=[f"{n}-{v}-{'-'.join(map(str, p))}" for n, v, p in SWITCHES])
def test_numba_matches_numpy_switches(name, variant, params):
    env, ref, O, A_ref, _ = _record("paper_scenario1", name, variant, 600, **params)
    pol, A = _replay(env, name, variant, O, **params)
    _assert_agree(ref, pol, A_ref, A)


@pytest.mark.parametrize("name,variant,params", [
    ("nn_rise", "stabilised", {}),
    ("nn_rise", "stabilised", {"avoidance": "auto_shifted", "shift_max": 0.3, "side_hysteresis": 0.3}),
    ("nn_rise", "stabilised", {"avoidance": "stabilised", "no_reverse": False, "s_full": 0.3, "look_ahead": 0.8}),
    ("computed_torque", "paper", {"avoidance": "paper"}),
    ("nn_rise", "stabilised", {"avoidance": "shifted_setpoint", "shift_max": None, "side_hysteresis": 0.0}),
    ("nn", "paper", {"avoidance": "shifted_setpoint"}),
])
def test_numba_matches_numpy_avoidance_switches(name, variant, params):
    allowed = set(controllers.policies.AVOIDANCE_GAINS) | {"avoidance"}
    if not set(params) <= allowed or params.get("avoidance") not in controllers.policies._CHOICES["avoidance"]:
        pytest.skip("a switch not in this version of the policies")
    env, ref, O, A_ref, active = _record("paper_scenario2", name, variant, 1800, over=NEAR_OBSTACLES, **params)
    assert active > 50
    pol, A = _replay(env, name, variant, O, **params)
    _assert_agree(ref, pol, A_ref, A)


#: NEAR_OBSTACLES (a mover included) sensed by the k_nearest channels, noise on
KNN_OBSTACLES = {**NEAR_OBSTACLES, "obstacles.sensing": "k_nearest", "obstacles.k": 4}
KNN_STATE = STATE + ("av_shift", "av_level", "av_extra", "av_block", "av_p_prev", "av_pdot", "av_lead", "av_own")


@pytest.mark.parametrize("params", [{}, {"knn_compensate": False, "cbf_robots": False, "cbf_sweeps": 3,
                                         "knn_keep_encounter": True, "speed_k": 1.0, "speed_margin": 0.6},
                                    {"knn_gap": True, "gap_radius": 1.0, "gap_tie": 0.0, "gap_cap": 2.0,
                                     "gap_horizon": 0.5, "gap_still": 2.0, "gap_tau": 0.05},
                                    {"knn_gap": True, "gap_commit": True, "gap_tie": 0.8, "gap_hold": 0.05}],
                         ids=["default", "switches-filter-binding", "gap-switches", "gap-commit"])
def test_numba_matches_numpy_k_nearest_avoidance(params):
    """stabilised_high_gain's k_nearest path (threat from the obstacle channel, leaders' deviation
    compensation, CBF filter at the _command_filter hook) on both backends."""
    T = 900
    env, ref, O, A_ref, active = _record("paper_scenario2", "nn_rise", "stabilised_high_gain", T,
                                         over=KNN_OBSTACLES, **params)
    assert ref.knn and active > 50, "k_nearest avoidance never engaged: the case does not test it"
    assert len(O) == T  # no divergence ended the run early
    pol = controllers.make("nn_rise", env, variant="stabilised_high_gain", backend="numba", **params)
    assert pol.knn and pol.backend == "numba" and pol.backend_reason is None
    pol.reset(seed=0)
    A, block, lead = [], 0.0, 0.0
    for o in O:
        A.append(pol.act_batch(o[None])[0])
        block, lead = max(block, float(np.max(pol.av_block))), max(lead, float(np.max(np.abs(pol.av_lead))))
    _assert_agree(ref, pol, A_ref, np.array(A))
    for n in KNN_STATE:
        np.testing.assert_allclose(getattr(pol, n), getattr(ref, n), rtol=RTOL, atol=ATOL, err_msg=n)
    if params.get("knn_compensate", True):  # the compensation ran (a leader deviated from its slot)
        assert lead > 0.05
    if params.get("knn_gap", False):  # the free-lane path (knn_gap, variant stabilised_gap) ran: its own position moved
        assert float(np.max(np.abs(ref.av_own))) > 0.05
    elif not params.get("knn_compensate", True):  # the CBF filter cut the forward speed (a tight barrier)
        assert block > 0.3


def test_numba_matches_numpy_velocity_mode():
    env, ref, O, A_ref, _ = _record("paper_scenario1", "nn_rise", "stabilised", 800, over={"action_mode": "velocity"})
    assert ref.velocity_mode
    pol, A = _replay(env, "nn_rise", "stabilised", O)
    _assert_agree(ref, pol, A_ref, A)


def test_numba_handles_non_finite_observations_like_numpy():
    env, ref, O, A_ref, _ = _record("paper_scenario1", "nn_rise", "paper", 50)
    O = O.copy()
    O[20:, 2, 4] = np.nan   # a robot's v
    O[30:, 3, 0] = np.inf   # a separation
    O[35:, 0, 17] = -np.inf  # the reference velocity
    ref = controllers.make("nn_rise", env, variant="paper", backend="numpy")
    ref.reset(seed=0)
    A_ref = np.array([ref.act_batch(o[None])[0] for o in O])
    pol, A = _replay(env, "nn_rise", "paper", O)
    assert np.all(np.isfinite(A))
    _assert_agree(ref, pol, A_ref, A)


# ---------------------------------------------------------------------------
# Batch-size exactness (within the numba backend)
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("parallel", [False, True])
def test_env_of_a_batch_equals_the_single_env(parallel, monkeypatch):
    if parallel:  # force the prange path on a small batch
        monkeypatch.setattr(kernels, "PARALLEL_MIN_ROBOTS", 1)
    seeds = [0, 1, 2]
    recs = [_record("paper_scenario2", "nn_rise", "stabilised", 1500, seed=s, over=NEAR_OBSTACLES) for s in seeds]
    env = recs[0][0]
    T = min(len(r[2]) for r in recs)
    batch = controllers.make("nn_rise", env, variant="stabilised", backend="numba")
    batch.reset_batch(np.ones(3, bool), seeds, num_envs=3)
    singles = []
    for s in seeds:
        p = controllers.make("nn_rise", env, variant="stabilised", backend="numba")
        p.reset(seed=s)
        singles.append(p)
    for t in range(T):
        ab = batch.act_batch(np.stack([r[2][t] for r in recs]))
        for e, (p, r) in enumerate(zip(singles, recs)):
            if e == 1:  # the dict path of act
                a = p.act(dict(zip(p.agents, r[2][t])))
                a1 = np.stack([a[x] for x in p.agents])
            else:
                a1 = p.act_batch(r[2][t][None])[0]
            assert np.array_equal(ab[e], a1)
    assert batch._kernel._tuner is not None if parallel else batch._kernel._tuner is None
    for e, p in enumerate(singles):
        for n in STATE + ("last_alpha", "last_beta1"):
            assert np.array_equal(getattr(batch, n)[e], getattr(p, n)[0]), n


def test_vector_env_closed_loop_batch_equals_single():
    from rise_formation_env.envs import vector

    seeds, T = [3, 4], 300
    venv = vector.make("paper_scenario1", num_envs=2, max_cycles=T)
    pol = controllers.make("nn_rise", venv, variant="stabilised_high_gain")
    assert pol.backend == "numba"
    obs, _ = venv.reset(seed=seeds)
    pol.reset_batch(np.ones(2, bool), seeds, num_envs=2)
    acts = []
    for _ in range(T - 1):
        a = pol.act_batch(obs)
        acts.append(a)
        obs, *_ = venv.step(a)
    for e, s in enumerate(seeds):
        env = rfe.parallel_env("paper_scenario1", max_cycles=T)
        p = controllers.make("nn_rise", env, variant="stabilised_high_gain")
        o, _ = env.reset(seed=s)
        p.reset(seed=s)
        for t in range(T - 1):
            a = p.act(o)
            assert np.array_equal(np.stack([a[x] for x in p.agents]), acts[t][e]), (e, t)
            o, *_ = env.step(a)


# ---------------------------------------------------------------------------
# Backend selection and API
# ---------------------------------------------------------------------------


def test_backend_default_choice_and_errors(monkeypatch):
    env = rfe.parallel_env("paper_scenario1_ideal", max_cycles=10)
    monkeypatch.delenv("RISE_FORMATION_BACKEND", raising=False)
    assert controllers.make("nn_rise", env).backend == "numba"
    assert controllers.make("nn", env, backend="numpy").backend == "numpy"
    monkeypatch.setenv("RISE_FORMATION_BACKEND", "numpy")
    assert controllers.make("computed_torque", env).backend == "numpy"
    assert controllers.make("computed_torque", env, backend="numba").backend == "numba"
    with pytest.raises(ValueError, match="backend"):
        controllers.make("nn_rise", env, backend="cuda")


#: controllers with no compiled control sample by design: the MPC solves a QP with OSQP every sample
NO_KERNEL = {"mpc"}


def test_every_variant_has_a_kernel():
    assert NO_KERNEL <= set(controllers.available())
    for scen in ("paper_scenario1", "paper_scenario2"):
        env = rfe.parallel_env(scen, max_cycles=10)
        for name, variants in controllers.available().items():
            if name in NO_KERNEL:
                continue
            for v in variants:
                pol = controllers.make(name, env, variant=v)
                assert pol.backend == "numba", (scen, name, v, pol.backend_reason)
                assert kernels.unsupported(pol) is None


def test_state_attributes_are_views_and_reset_batch_works():
    env = rfe.parallel_env("paper_scenario1", max_cycles=50)
    pol = controllers.make("nn_rise", env, variant="stabilised")
    pol.reset_batch(np.ones(2, bool), [0, 1], num_envs=2)
    obs, _ = env.reset(seed=0)
    stacked = np.stack([obs[x] for x in pol.agents])
    for _ in range(5):
        pol.act_batch(np.stack([stacked, stacked]))
    assert np.any(pol.W[0] != 0) and not np.any(pol.fresh)
    W1, I1 = pol.W[1].copy(), pol.rise_int[1].copy()
    pol.reset_batch(np.array([True, False]), [5])
    assert np.all(pol.W[0] == 0) and np.all(pol.rise_int[0] == 0) and pol.fresh[0] and not pol.fresh[1]
    np.testing.assert_array_equal(pol.W[1], W1)
    np.testing.assert_array_equal(pol.rise_int[1], I1)
    # a different batch size reallocates
    out = pol.act_batch(np.stack([stacked] * 3))
    assert out.shape == (3, pol.K, 2) and out.dtype == np.float32 and pol.W.shape[0] == 3


def test_act_errors_name_the_problem():
    env = rfe.parallel_env("paper_scenario1", max_cycles=50)
    pol = controllers.make("nn_rise", env, variant="stabilised")
    obs, _ = env.reset(seed=0)
    with pytest.raises(KeyError, match="F3"):
        pol.act({a: o for a, o in obs.items() if a != "F3"})
    with pytest.raises(ValueError, match="obs"):
        pol.act({a: o[:10] for a, o in obs.items()})
    with pytest.raises(ValueError, match="obs"):
        pol.act_batch(np.zeros((1, pol.K, 10)))
    with pytest.raises(ValueError, match="obs"):
        pol.act_batch(np.zeros((1, pol.K + 1, 24)))
    a = pol.act({x: list(map(float, o)) for x, o in obs.items()})  # any array-like rows
    assert all(v.dtype == np.float32 and v.shape == (2,) for v in a.values())
