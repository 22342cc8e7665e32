"""The compiled backend (rise_formation_env.sim.step_kernel) against the numpy reference.

* numba and numpy agree to 1e-12 over 200 steps (not bit for bit: different
  sin/cos/log implementations), on observations, rewards, every info array,
  and exactly on flags, causes, terminations and truncations;
* within the numba backend, environment k of a batch is bit-identical to a
  single environment with the same seed (serial and ``prange`` kernels);
* the sub-quadratic robot-robot search finds exactly what the O(N^2)
  reference finds, ties included.
"""

from __future__ import annotations

import numpy as np
import pytest

from rise_formation_env.sim import step_kernel as kernels
from rise_formation_env.sim.config import load_scenario
from rise_formation_env.sim.core import FormationCore

pytestmark = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba not installed")

RTOL = ATOL = 1e-12

WALLS = {
    "base": "paper_scenario2",
    "obstacles": {
        "walls": [{"xmin": 15.0, "xmax": 16.0, "ymin": 1.0, "ymax": 6.0},
                  {"xmin": 8.0, "xmax": 30.0, "ymin": -9.0, "ymax": -7.5}],
        "circles": [{"center": [12.0, 0.5], "radius": 0.5,
                     "path": [[12.0, 0.5], [14.0, 3.0], [16.0, -2.0]], "speed": 3.0, "path_mode": "loop"},
                    {"center": [6.0, -1.0], "radius": 0.4, "velocity": [0.5, 0.2]}],
    },
}

CASES = [
    ("paper_scenario2", {}),  # static + moving circles (path and velocity), robots as obstacles
    (WALLS, {}),  # walls, loop path
    ("paper_scenario1", {"action_mode": "velocity", "physics_steps_per_action": 3}),  # PI inner loop, substeps
    ("paper_scenario1", {"robot.com_offset": 0.05, "robot.com_inertia": 1.2}),  # Coriolis term
    ("column_8", {}),  # sinusoidal reference
    ("large_wedge_24", {}),  # > BRUTE_FORCE_MAX robots: sort-and-sweep search
    ("paper_scenario2", {"formation.n_followers": 40, "obstacles.robots_as_obstacles": False}),
    ("paper_scenario1", {"termination.max_speed": 5.3}),  # runaway -> divergence, termination
    ("paper_scenario1", {"formation.separation": 0.3, "termination.on_collision": False}),  # collisions
    ("paper_scenario1", {"noise": False, "disturbance": False, "friction": False}),
    # the torque inner loops of velocity mode (action.inner_loop), each variant kind once
    ("rl_followers_nn_rise", {"physics_steps_per_action": 3}),  # NN/RISE, constant alpha, bounded beta, sat, leakage
    ("paper_scenario1", {"action_mode": "velocity", "physics_steps_per_action": 2, "action.inner_loop": "nn_rise",
                         "action.inner_params": {"N_h": 3, "kappa_e": 0.1}}),  # printed alpha (||W_dot||), sgn
    ("paper_scenario1", {"action_mode": "velocity", "physics_steps_per_action": 2, "action.inner_loop": "nn_rise",
                         "action.inner_variant": "alpha_w_norm"}),  # alpha with ||W||
    ("paper_scenario1", {"action_mode": "velocity", "physics_steps_per_action": 2, "action.inner_loop": "nn",
                         "action.inner_variant": "stabilised_high_gain"}),  # [15], anti-windup
    ("paper_scenario1", {"action_mode": "velocity", "physics_steps_per_action": 2, "action.inner_loop": "nn"}),
    ("paper_scenario1", {"action_mode": "velocity", "physics_steps_per_action": 2,
                         "action.inner_loop": "computed_torque", "robot.com_offset": 0.05, "robot.com_inertia": 1.2}),
]


def _run(core: FormationCore, actions: np.ndarray, seeds) -> list:
    """Reset with ``seeds``, then step with ``actions`` (T, E, N, 2); auto-reset
    finished environments (seedless). Returns per-step (obs, reward, info, term, trunc)."""
    res = core.reset(seeds=list(seeds))
    out = [(res.obs.copy(), res.reward.copy(), {k: v.copy() for k, v in res.info.items()}, None, None)]
    for a in actions:
        r = core.step(a)
        out.append((r.obs, r.reward, r.info, r.terminated.copy(), r.truncated.copy()))
        ended = r.terminated | r.truncated
        if ended.any():
            core.reset(mask=ended, seeds=[None] * int(ended.sum()))
    return out


def _assert_close(a, b, what):
    if a.dtype.kind == "f":
        np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL, err_msg=what)
    else:
        assert np.array_equal(a, b), what


@pytest.mark.parametrize("scenario,overrides", CASES, ids=[f"case{k}" for k in range(len(CASES))])
def test_numba_matches_numpy_reference(scenario, overrides):
    cfg = load_scenario(scenario, **overrides)
    E, T = 2, 200
    cn = FormationCore(cfg, E, backend="numba")
    cp = FormationCore(cfg, E, backend="numpy")
    rng = np.random.default_rng(7)
    acts = rng.uniform(-1.1, 1.1, (T, E, cn.n_robots, 2)) * cn.action_high  # some clipped
    rn, rp = _run(cn, acts, [11, 12]), _run(cp, acts, [11, 12])
    for step, ((on, wn, inn, tn, un), (op, wp, inp, tp, up)) in enumerate(zip(rn, rp)):
        _assert_close(on, op, f"obs, step {step}")
        if step:
            _assert_close(wn, wp, f"reward, step {step}")
            assert np.array_equal(tn, tp) and np.array_equal(un, up), f"termination, step {step}"
        for k in inp:
            _assert_close(inn[k], inp[k], f"info[{k!r}], step {step}")
    for name in ("q", "vel", "ref_pose", "t", "pi_int", "last_tau", "diverged_at"):
        np.testing.assert_allclose(getattr(cn, name), getattr(cp, name), rtol=RTOL, atol=ATOL, err_msg=name)
    if cn.inner_layout is not None:  # the torque inner loop's state (W, V, RISE integral, e_c(0); not the scratch)
        k = cn.inner_layout.sig
        np.testing.assert_allclose(cn.inner_state[..., :k], cp.inner_state[..., :k], rtol=RTOL, atol=ATOL)
    for name in ("steps", "done", "saturated_steps", "keys"):
        assert np.array_equal(getattr(cn, name), getattr(cp, name)), name


def test_divergence_and_collision_are_exercised():
    """The cases above really reach the termination branches (both backends agree there)."""
    cfg = load_scenario("paper_scenario1", **{"termination.max_speed": 5.3})
    c = FormationCore(cfg, 1, backend="numba")
    c.reset(seeds=[1])
    for _ in range(200):
        r = c.step(np.full((1, c.n_robots, 2), 10.0))
        if r.terminated[0]:
            break
    assert r.terminated[0] and r.info["diverged"][0] and r.info["divergence_cause"][0] == "|v| > 5.3 m/s"
    assert np.isfinite(c.diverged_at[0])
    cfg = load_scenario("paper_scenario1", **{"formation.separation": 0.3})
    c = FormationCore(cfg, 1, backend="numba")
    r = c.reset(seeds=[0])
    assert r.info["collision"][0].any()


@pytest.mark.parametrize("E", [5, kernels.PARALLEL_MIN_ENVS + 3])
def test_env_k_of_a_batch_is_bit_identical_to_a_single_env(E):
    cfg = load_scenario("paper_scenario2", max_cycles=60)
    T = 150
    rng = np.random.default_rng(3)
    acts = rng.uniform(-10, 10, (T, E, 6, 2))
    batch = _run(FormationCore(cfg, E, backend="numba"), acts, range(100, 100 + E))
    for k in (0, E // 2, E - 1):
        single = _run(FormationCore(cfg, 1, backend="numba"), acts[:, k:k + 1], [100 + k])
        for step, (b, s) in enumerate(zip(batch, single)):
            assert np.array_equal(b[0][k], s[0][0]), f"obs, env {k}, step {step}"
            assert np.array_equal(b[1][k], s[1][0]), f"reward, env {k}, step {step}"
            for key in s[2]:
                assert np.array_equal(b[2][key][k], s[2][key][0]), f"info[{key!r}], env {k}, step {step}"


@pytest.mark.parametrize("n_robots", [8, 40])
def test_nearest_robot_search_matches_reference_with_ties(n_robots):
    """Random clustered positions on a grid (many exact ties): the observation
    (nearest edge distance and angle), clearances and collisions match."""
    cfg = load_scenario("paper_scenario2", **{"formation.n_followers": n_robots - 1})
    E = 4
    cn = FormationCore(cfg, E, backend="numba")
    cp = FormationCore(cfg, E, backend="numpy")
    cn.reset(seeds=list(range(E)))
    cp.reset(seeds=list(range(E)))
    rng = np.random.default_rng(0)
    for trial in range(5):
        q = np.zeros((E, n_robots, 3))
        q[..., :2] = rng.integers(0, 8, (E, n_robots, 2)) * 0.5 + 20.0  # lattice: exact equal distances
        q[..., 2] = rng.choice([0.0, np.pi / 2, -np.pi / 2, np.pi], (E, n_robots))
        if trial % 2:
            q[..., :2] += rng.normal(0, 0.3, (E, n_robots, 2))
        for c in (cn, cp):
            c.q[...] = q
        mask = np.ones(E, bool)
        out = cn._new_outputs()
        for o in out[1:]:
            o[...] = 0
        kernels.observe_batch(mask, *cn._state_arrays(), *cn._kparams, *out)
        ref = cp._observe(mask, np.zeros((E, n_robots, 2)))
        lay = slice(12, 14)
        np.testing.assert_allclose(out.obs[..., lay], ref.obs[..., lay], rtol=RTOL, atol=ATOL)
        np.testing.assert_array_equal(out.fr[2], ref.info["clearance_obstacles"])
        np.testing.assert_array_equal(out.fr[3], ref.info["clearance_robots"])
        np.testing.assert_array_equal(out.br[0], ref.info["collision"])


def test_step_envs_callable_from_other_njit_code_matches_core_steps():
    """The documented entry point for fused rollouts: an ``@njit`` loop calling
    ``kernels.step_envs`` k times gives, bit for bit, what k ``core.step_raw`` calls give."""
    import numba

    @numba.njit
    def fused(actions, state, params, out):
        for k in range(actions.shape[0]):
            kernels.step_envs(actions[k], state, params, out)

    cfg = load_scenario("paper_scenario2")
    acts = np.random.default_rng(5).uniform(-10, 10, (7, 3, 6, 2))
    a, b = FormationCore(cfg, 3, backend="numba"), FormationCore(cfg, 3, backend="numba")
    a.reset(seeds=[1, 2, 3])
    b.reset(seeds=[1, 2, 3])
    for k in range(7):
        ra = a.step_raw(acts[k])
    out = b.new_raw()
    fused(acts, b.kernel_state(), b.kernel_params(), tuple(out))
    b.finish_raw(out)
    for x, y in zip(ra, out):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.obs, b.obs)
    assert a.last_info["t"].tolist() == b.last_info["t"].tolist()


@pytest.mark.parametrize("scenario", ["paper_scenario2", "rl_train_turns"])  # rl_train_turns: randomize repacks
def test_bound_serial_call_equals_the_dispatched_one(scenario):
    """``FormationCore.bind_actions``: stepping from the bound buffer (the compiled entry point called with
    the cached argument tuple) gives bit for bit what the dispatched call on another array gives, through
    episode ends and resets that repack the parameters; another array still takes the dispatched path."""
    cfg = load_scenario(scenario, max_cycles=40)
    bound, plain = FormationCore(cfg, 1, backend="numba"), FormationCore(cfg, 1, backend="numba")
    for c in (bound, plain):
        c.recycle_outputs = True
    buf = np.zeros((1, bound.n_robots, 2))
    bound.bind_actions(buf)
    rng = np.random.default_rng(5)
    for c in (bound, plain):
        c.reset_raw(seeds=[11])
    for step in range(100):
        buf[...] = rng.uniform(-30, 30, buf.shape)
        rb, rp = bound.step_raw(buf), plain.step_raw(buf.copy())
        assert bound._bound and plain._bound is None  # the bound path ran (and only for the bound buffer)
        for name, x, y in zip(rb._fields, rb, rp):
            assert np.array_equal(x, y, equal_nan=True), f"{name}, step {step}"
        if rb.be[1:, 0].any():
            for c in (bound, plain):
                c.reset_raw()
    other = bound.step_raw(buf.copy())  # not the bound buffer: the dispatched call
    assert other is bound.last_raw
    with pytest.raises(ValueError, match="bind_actions"):
        bound.bind_actions(np.zeros((1, bound.n_robots, 2), np.float32))
