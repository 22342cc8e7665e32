"""CBF safety filter (controllers/safety.py) and the k_nearest avoidance of stabilised_high_gain."""

import math

import numpy as np
import pytest

from rise_formation_env.controllers import sample_kernel as kernels
from rise_formation_env import controllers, parallel_env
from rise_formation_env.controllers import laws, safety

AHEAD = 0.2  # disc centre ahead of the axle (d - body_offset)


def _unicycle_run(use_filter, T=1.5, dt=1e-3, mover_speed=2.0, start=6.0, offset=0.1):
    """A disc robot (radius 0.35) driving at 5 m/s at a disc (radius 0.4) coming head-on; perfect velocity
    tracking. Returns the least gap between the two discs."""
    x, y, th = 0.0, 0.0, 0.0
    ox, oy, r_o = start, offset, 0.4
    least = np.inf
    for _ in range(int(T / dt)):
        cx, cy = x + AHEAD * math.cos(th), y + AHEAD * math.sin(th)
        vc1, wc = 5.0, 0.0
        if use_filter:
            dx, dy = ox - cx, oy - cy
            dist = math.hypot(dx, dy)
            s = dist - r_o
            c, sn = math.cos(th), math.sin(th)
            bx, by = (c * dx + sn * dy) / dist * s, (-sn * dx + c * dy) / dist * s  # body axes
            u = (vc1, AHEAD * wc)
            rel = (-mover_speed * c - u[0], mover_speed * sn - u[1])  # mover's velocity minus own, body axes
            vc1, wc = safety.filter_control_velocity(
                vc1, wc, vc1, wc, AHEAD, np.array([bx]), np.array([by]), np.array([rel[0]]), np.array([rel[1]]),
                np.array([1.0]), 0.05, 6.0, 0.5, 8)
        x += dt * vc1 * math.cos(th)
        y += dt * vc1 * math.sin(th)
        th += dt * wc
        ox -= dt * mover_speed
        least = min(least, math.hypot(ox - (x + AHEAD * math.cos(th)), oy - (y + AHEAD * math.sin(th))) - r_o - 0.35)
    return least


def test_filter_keeps_a_robot_off_a_head_on_mover():
    assert _unicycle_run(False) < 0.0          # the nominal command runs into it
    assert _unicycle_run(True) > 0.0           # the filtered one never touches it
    assert _unicycle_run(True, mover_speed=0.0) > 0.1  # and a static one is kept at the barrier's margin


def test_one_static_point_equals_the_stabilised_projection():
    rng = np.random.default_rng(0)
    for _ in range(50):
        vc = rng.uniform(-3, 6, 2)
        s, ths = rng.uniform(0.3, 3.0), rng.uniform(-np.pi, np.pi)
        ref = laws.safe_velocity_projection(vc[None], np.array([s]), np.array([ths]), AHEAD, 6.0, 0.5)[0]
        v, w = vc[0] * 0.9, vc[1] * 1.1  # own measured velocity: a static point has relative velocity -u
        got = safety.filter_control_velocity(vc[0], vc[1], v, w, AHEAD, np.array([s * math.cos(ths)]),
                                             np.array([s * math.sin(ths)]), np.array([-v]), np.array([-AHEAD * w]),
                                             np.array([1.0]), 0.05, 6.0, 0.5, 8)
        np.testing.assert_allclose(got, ref, atol=1e-12)


def test_qp_solution_satisfies_every_constraint_and_compiled_equals_numpy():
    rng = np.random.default_rng(1)
    E, C = 40, 6
    vc1, wc = rng.uniform(0, 6, E), rng.uniform(-2, 2, E)
    v, w = vc1 + rng.normal(0, 0.2, E), wc + rng.normal(0, 0.2, E)
    px, py = rng.uniform(-3, 3, (E, C)), rng.uniform(-3, 3, (E, C))
    rvx, rvy = rng.uniform(-3, 3, (E, C)), rng.uniform(-3, 3, (E, C))
    ok = (rng.uniform(size=(E, C)) < 0.7).astype(float)
    args = (vc1, wc, v, w, AHEAD, px, py, rvx, rvy, ok, 0.05, 6.0, 0.5, 200)
    a = safety.filter_control_velocity_batch(*args, compiled=False)
    b = safety.filter_control_velocity_batch(*args, compiled=True)
    np.testing.assert_allclose(a, b, atol=1e-9)
    s = np.maximum(np.hypot(px, py), 0.05)
    nx, ny = px / s, py / s
    bound = safety.barrier_bound(s, nx, ny, rvx + v[:, None], rvy + AHEAD * w[:, None], 6.0, 0.5, ok)
    u = np.stack((a[0], AHEAD * a[1]), -1)
    slack = u[:, None, 0] * nx + u[:, None, 1] * ny - bound
    # where the constraints are compatible (here: almost always) the result is feasible
    assert np.mean(np.all(slack <= 1e-6, axis=1)) > 0.9
    # inactive constraints leave the nominal command alone
    free = np.all((slack < -1e-3) | (ok == 0), axis=1)
    np.testing.assert_allclose(a[0][free], vc1[free], atol=1e-9)


def _head_on_scene(sensing):
    return {"base": "paper_scenario2", "name": "head_on_test", "sim": {"max_cycles": 2000},
            "reference": {"kind": "constant", "v": 5.0, "omega": 0.0},
            "obstacles": {"circles": [{"center": [11.5, 1.73], "radius": 0.5, "velocity": [-2.0, 0.0]}],
                          "sensing": sensing, "k": 4}}


def test_k_nearest_avoidance_keeps_a_follower_off_a_head_on_mover():
    from rise_formation_env import evaluate

    r = evaluate("nn_rise", _head_on_scene("k_nearest"), seeds=[0], variant="stabilised_high_gain",
                 keep_histories=False)
    assert not any(p["diverged"] for p in r.diverged["per_seed"])
    assert all(c == 0 for c in r.collisions["per_seed"])
    assert 0.0 < r.min_clearance_m["obstacles"] < 1.5  # engaged: it came near, and did not touch
    # without any avoidance the same mover hits F1
    r0 = evaluate("nn_rise", _head_on_scene("k_nearest"), seeds=[0], variant="stabilised_high_gain",
                  params={"avoidance": None}, keep_histories=False)
    assert r0.collisions["per_seed"][0] > 0 or r0.min_clearance_m["obstacles"] <= 0.0


def test_variant_uses_k_nearest_only_when_enabled():
    env = parallel_env(_head_on_scene("nearest"))
    pol = controllers.make("nn_rise", env, variant="stabilised_high_gain")
    assert not pol.knn and pol.backend_reason is None or "k_nearest" not in str(pol.backend_reason)
    env2 = parallel_env(_head_on_scene("k_nearest"))
    pol2 = controllers.make("nn_rise", env2, variant="stabilised_high_gain")
    # the numba policy kernel covers the k_nearest path (no numpy fallback)
    assert pol2.knn and pol2.backend_reason is None and pol2.backend == ("numba" if kernels.HAVE_NUMBA else "numpy")
    # stabilised ignores the extra channels: the same actions as with the paper's sensing
    acts = []
    for e in (env, env2):
        p = controllers.make("nn_rise", e, variant="stabilised")
        obs, _ = e.reset(seed=3)
        p.reset(seed=3)
        out = []
        for _ in range(30):
            a = p.act({k: v[:24] if k else v for k, v in obs.items()} if e is env else obs)
            out.append(np.stack([a[k] for k in e.agents]))
            obs, *_ = e.step(a)
        acts.append(np.array(out))
    np.testing.assert_array_equal(acts[0], acts[1])


@pytest.mark.parametrize("bad", [0, -1])
def test_cbf_sweeps_checked(bad):
    env = parallel_env(_head_on_scene("k_nearest"))
    with pytest.raises(ValueError, match="cbf_sweeps"):
        controllers.make("nn_rise", env, variant="stabilised_high_gain", cbf_sweeps=bad)


def test_k_nearest_follower_held_in_a_cluster_gets_round():
    """Regression (knn_keep_encounter): stress suite cluster 1 m/s layout 1, seed 1 (seed 0 with the
    earlier noise stream) -- F3 is held against an obstacle; with the noisy threat point restarting the encounter (side re-chosen, extra
    shift reset) it never gets round it (left behind, the suite's stall); with the encounter kept it does
    and is back near its slot by 17 s."""
    from rise_formation_env import evaluate
    from rise_formation_env.bench import stress

    scen = stress.generate_layout("cluster", 1.0, 1).scenario(sensing="k_nearest")
    scen["sim"]["max_cycles"] = 17000
    ends = {}
    for keep in (True, False):
        r = evaluate("nn_rise", scen, seeds=[1], variant="stabilised_high_gain",
                     params={"knn_keep_encounter": keep}, keep_histories=True)
        h = r.histories[0]
        assert not h.diverged and not h.collision.any()
        ends[keep] = h.pose[-1, list(h.robots).index("F3")]
    assert ends[True][0] > 12.0 and ends[False][0] < 10.5  # obstacle centre at x = 10.7
