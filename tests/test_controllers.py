"""Reference policies on the real environment (closed loop) and their API.

Closed-loop tests switch noise and disturbances off (``paper_scenario1_ideal``)
and raise the wheel-torque bound (``robot.tau_max``): with the config default
every reference controller saturates the second-tier followers F3-F5 in the
initial transient (they need 60-95 N m with these Section IV gains), see the
controllers' report.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.controllers import laws

BIG_TAU = {"robot.tau_max": 1000.0}


def _env(scenario="paper_scenario1_ideal", T=1.0, **over):
    return rfe.parallel_env(scenario, max_cycles=int(round(T / 0.001)), **over)


def _follower_error(infos, agents):
    return np.array([abs(infos[a]["separation_error"]) + abs(infos[a]["bearing_error"]) for a in agents])


def _rollout(env, pol, seed=0, on_step=None):
    obs, infos = env.reset(seed=seed)
    pol.reset(seed=seed)
    followers = [a for a in env.possible_agents if a != "L"]
    ts, errs, lead = [0.0], [_follower_error(infos, followers)], [0.0]
    last = infos
    while env.agents:
        act = pol.act(obs)
        obs, rew, term, trunc, infos = env.step(act)
        if not infos:
            break
        last = infos
        ts.append(infos["L"]["t"])
        errs.append(_follower_error(infos, followers))
        lead.append(float(np.hypot(*infos["L"]["ref_error"][:2]) + abs(infos["L"]["ref_error"][2])))
        if on_step is not None:
            on_step(pol, infos)
    return np.array(ts), np.array(errs), np.array(lead), last


# ---------------------------------------------------------------------------
# Registry and parameters
# ---------------------------------------------------------------------------


def test_available_lists_names_and_variants():
    av = controllers.available()
    assert set(av) == {"nn_rise", "nn", "computed_torque", "mpc"}
    assert av["nn_rise"][0] == "paper"
    for v in ("constant_alpha", "bounded_beta", "sigma_mod", "e_mod", "boundary_layer", "alpha_w_norm",
              "anti_windup", "stabilised", "stabilised_high_gain"):
        assert v in av["nn_rise"]
    assert "paper" in av["nn"] and "paper" in av["computed_torque"]


def test_unknown_name_variant_and_gain_raise():
    env = _env()
    with pytest.raises(ValueError, match="controller: unknown controller 'pid'"):
        controllers.make("pid", env)
    with pytest.raises(ValueError, match="variant"):
        controllers.make("nn_rise", env, variant="nope")
    with pytest.raises(ValueError, match="kk1"):
        controllers.make("nn_rise", env, kk1=3.0)
    with pytest.raises(ValueError, match="beta2"):  # a RISE gain is unknown to the comparison controller
        controllers.make("nn", env, beta2=3.0)
    with pytest.raises(ValueError, match="k_s"):
        controllers.make("nn_rise", env, k_s=-1.0)
    with pytest.raises(ValueError, match="alpha_mode"):
        controllers.make("nn_rise", env, alpha_mode="fast")


def test_gain_precedence_variant_config_make():
    env = _env(**{"controller.name": "nn_rise", "controller.params": {"k1": 7.0, "beta1_max": 40.0}})
    pol = controllers.make("nn_rise", env, variant="stabilised", k1=8.0)
    assert pol.params["k1"] == 8.0            # make() beats the config
    assert pol.params["beta1_max"] == 40.0    # the config beats the variant (30)
    assert pol.params["alpha_mode"] == "constant"  # the variant beats Section IV
    assert pol.params["k2"] == 5.0 and pol.params["k3"] == 16.5 and pol.params["leader_k1"] == 10.0
    # config params of another controller are not applied
    assert controllers.make("nn", env).params["k1"] == 5.0
    with pytest.raises(ValueError, match="kk"):
        controllers.make("nn_rise", _env(**{"controller.params": {"kk": 1.0}}))


def test_avoidance_default_follows_the_scenario():
    assert controllers.make("nn_rise", _env()).avoidance is None
    assert controllers.make("nn_rise", _env("paper_scenario2")).avoidance == "paper"
    assert controllers.make("nn_rise", _env("paper_scenario2"), avoidance=None).avoidance is None
    assert controllers.make("nn_rise", _env(), variant="stabilised").avoidance is None
    assert controllers.make("nn_rise", _env("paper_scenario2"), variant="stabilised").avoidance == "stabilised"
    assert controllers.make("nn_rise", _env("paper_scenario2"), avoidance="auto_shifted").avoidance == "shifted_setpoint"


# ---------------------------------------------------------------------------
# State, seeding, batching, reading by name
# ---------------------------------------------------------------------------


def test_input_weights_seeded_scaled_and_padded():
    env = _env()
    pol = controllers.make("nn_rise", env)
    pol.reset(seed=3)
    V = pol.V.copy()
    pol.reset(seed=3)
    np.testing.assert_array_equal(pol.V, V)
    pol.reset(seed=4)
    assert not np.array_equal(pol.V, V)
    # U(-1, 1)/sqrt(n_in): leader 10 inputs (rest zero), followers 16
    assert np.all(np.abs(V[0, 0, :10]) <= 1 / np.sqrt(10)) and np.all(V[0, 0, 10:] == 0)
    assert np.all(np.abs(V[0, 1:]) <= 1 / np.sqrt(16)) and np.all(np.abs(V[0, 1:, 10:]) > 0)
    assert np.all(pol.W == 0)


def test_reference_heading_starts_at_leader_heading():
    env = _env(T=0.01, **{"init.heading_offset_deg": 10.0})
    pol = controllers.make("nn_rise", env, variant="stabilised")
    obs, _ = env.reset(seed=1)
    pol.reset(seed=1)
    lay = env.observation_layout
    pol.act(obs)
    # after one sample theta_jr = theta_i(0) + dt * (8)
    for k, a in enumerate(pol.agents):
        if a == "L":
            continue
        th_i = obs[a][lay["leader_theta"]][0]
        assert abs(pol.theta_jr[0, k] - th_i) < 0.05


def test_act_matches_act_batch_and_is_batch_size_independent():
    env = _env(T=0.05, **BIG_TAU)
    pol = controllers.make("nn_rise", env, variant="stabilised")
    pol_b = controllers.make("nn_rise", env, variant="stabilised")
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    pol_b.reset_batch(np.ones(3, bool), [0, 0, 0], num_envs=3)
    for _ in range(20):
        a = pol.act(obs)
        stacked = np.stack([obs[x] for x in pol.agents])
        ab = pol_b.act_batch(np.stack([stacked] * 3))
        for k, x in enumerate(pol.agents):
            assert a[x].dtype == np.float32 and a[x].shape == (2,)
            for e in range(3):
                np.testing.assert_array_equal(ab[e, k], a[x])
            assert env.action_space(x).contains(a[x])
        obs, *_ = env.step(a)


def test_fields_are_read_by_name():
    # A face whose observation vector is permuted: a policy reading by name acts identically.
    env = _env(T=0.05, **BIG_TAU)
    lay = env.observation_layout
    names = list(lay)[::-1]
    perm, new_lay, k = [], {}, 0
    for n in names:
        sl = lay[n]
        perm.extend(range(sl.start, sl.stop))
        new_lay[n] = slice(k, k + sl.stop - sl.start)
        k += sl.stop - sl.start
    fake = types.SimpleNamespace(observation_layout=new_lay, graph=env.graph, config=env.config,
                                 dt_control=env.dt_control, possible_agents=env.possible_agents)
    p1 = controllers.make("nn_rise", env, variant="stabilised")
    p2 = controllers.make("nn_rise", fake, variant="stabilised")
    obs, _ = env.reset(seed=0)
    p1.reset(seed=0)
    p2.reset(seed=0)
    for _ in range(10):
        a1 = p1.act(obs)
        a2 = p2.act({x: o[perm] for x, o in obs.items()})
        for x in a1:
            np.testing.assert_array_equal(a1[x], a2[x])
        obs, *_ = env.step(a1)


def test_reset_batch_resets_only_selected_envs():
    env = _env(T=0.05, **BIG_TAU)
    pol = controllers.make("nn_rise", env, variant="stabilised")
    pol.reset_batch(np.ones(2, bool), [0, 1], num_envs=2)
    obs, _ = env.reset(seed=0)
    stacked = np.stack([obs[x] for x in pol.agents])
    for _ in range(5):
        pol.act_batch(np.stack([stacked, stacked]))
    W1 = pol.W[1].copy()
    assert np.any(pol.W[0] != 0)
    pol.reset_batch(np.array([True, False]), [5])
    assert np.all(pol.W[0] == 0) and pol.fresh[0] and not pol.fresh[1]
    np.testing.assert_array_equal(pol.W[1], W1)


# ---------------------------------------------------------------------------
# Closed loop
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name,variant", [("nn_rise", "stabilised"), ("computed_torque", "paper")])
def test_stabilised_controllers_reduce_every_follower_error_tenfold(name, variant):
    env = _env(T=6.0, **BIG_TAU)
    pol = controllers.make(name, env, variant=variant)
    ts, errs, lead, last = _rollout(env, pol, seed=0)
    assert not last["L"]["diverged"] and ts[-1] == pytest.approx(6.0)
    e0 = errs[0]
    assert np.all(e0 > 0.05), e0  # the initial offsets make the test meaningful
    late = errs[ts >= 3.0].max(axis=0)  # ... and it keeps it
    assert np.all(late < e0 / 10), (e0, late)
    assert np.max(lead) < 0.02


def test_rise_beats_the_uub_comparison_controller():
    # Theorem 1 vs [15], both with the same stabilisers: without noise the
    # NN/RISE errors go to ~0 (the RISE integral removes the residual), the
    # comparison controller's stay at a residual (friction, and the bias of the
    # sigma-modification leakage; nn/paper without leakage gets ~3x closer).
    res = {}
    for name in ("nn_rise", "nn"):
        env = _env(T=5.0, **BIG_TAU)
        ts, errs, lead, last = _rollout(env, controllers.make(name, env, variant="stabilised"))
        assert not last["L"]["diverged"]
        res[name] = errs[ts >= 3.0].mean(axis=0)
        assert np.all(errs[ts >= 3.0].max(axis=0) < errs[0] / 5)  # bounded and much reduced
    assert np.all(res["nn_rise"] < res["nn"] / 5), res
    assert res["nn_rise"].mean() < res["nn"].mean() / 20, res


def test_leader_tracks_the_virtual_robot_after_a_perturbation():
    # Drive the leader with zero torque for 0.5 s (friction makes it lag its
    # reference), then hand it to the policy: e_i of (32) must converge. The
    # leader's correction (|omega| ~ 1.3 rad/s) rings through the chain: with
    # k_s = 35 (variant stabilised) the second-tier followers diverge, hence the
    # better damped high-gain variant.
    env = _env(T=4.0, **BIG_TAU, **{"reference.kind": "sinusoid", "reference.amplitude": 0.3,
                                    "reference.period": 3.0, "reference.omega": 0.0})
    pol = controllers.make("nn_rise", env, variant="stabilised_high_gain")
    obs, infos = env.reset(seed=0)
    pol.reset(seed=0)
    for _ in range(500):
        a = pol.act(obs)
        a["L"] = np.zeros(2, np.float32)
        obs, _, _, _, infos = env.step(a)
    e_start = np.hypot(*infos["L"]["ref_error"][:2]) + abs(infos["L"]["ref_error"][2])
    assert e_start > 0.05
    pol.reset(seed=0)
    errs = []
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
        if infos:
            errs.append(np.hypot(*infos["L"]["ref_error"][:2]) + abs(infos["L"]["ref_error"][2]))
    errs = np.array(errs)
    assert len(errs) == 3500 and not infos["L"]["diverged"]
    assert np.max(errs[-1000:]) < e_start / 20


def test_printed_law_divergence_is_reported_not_raised():
    # The printed alpha(t) (= 16 at zero error, the linearised heading loop with
    # k_s = 35 loses stability at alpha = 16.5) diverges within a fraction of a second.
    env = _env(T=2.0, **BIG_TAU)
    pol = controllers.make("nn_rise", env, variant="paper")
    ts, errs, lead, last = _rollout(env, pol)
    info = last["F1"]
    assert info["diverged"], "the printed law did not diverge any more: update the report"
    assert info["divergence_cause"] and info["divergence_time"] < 1.0
    assert np.all(np.isfinite(errs))


def test_actions_stay_finite_and_bounded_under_divergence():
    env = _env(T=1.0)
    pol = controllers.make("nn_rise", env, variant="paper")
    seen = []

    def check(p, infos):
        seen.append(np.array([infos[a]["tau"] for a in infos]))

    _rollout(env, pol, on_step=check)
    tau = np.array(seen)
    assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= env.config.robot.tau_max)


def test_velocity_action_mode_returns_control_velocity():
    env = _env(T=4.0, action_mode="velocity", **BIG_TAU)
    pol = controllers.make("nn_rise", env, variant="stabilised")
    obs, infos = env.reset(seed=0)
    pol.reset(seed=0)
    a = pol.act(obs)
    lay = env.observation_layout
    o = obs["L"]
    vc = laws.leader_control_velocity(o[lay["ref_velocity"]][0], o[lay["ref_velocity"]][1], o[lay["ref_error"]],
                                      10.0, 5.0, 4.0)
    np.testing.assert_allclose(a["L"], vc, rtol=1e-6)
    ts, errs, lead, last = _rollout(env, pol, seed=0)
    assert np.all(errs[ts >= 3.0].max(axis=0) < errs[0] / 5)


def test_builtin_policy_drives_uncontrolled_robots():
    # The env drives the robots it does not hand out with config.controller.
    env = _env(T=0.5, controlled=["L"], **BIG_TAU, **{"controller.variant": "stabilised"})
    pol = controllers.make("nn_rise", env, variant="stabilised")
    assert pol.agents == ("L",)
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    while env.agents:
        obs, _, _, _, infos = env.step(pol.act(obs))
    assert not infos or not infos["L"]["diverged"]


# ---------------------------------------------------------------------------
# Obstacle avoidance (Scenario II, noise off)
# ---------------------------------------------------------------------------


def _scenario2_run(name, variant, T, **params):
    env = _env("paper_scenario2", T=T, noise=False, disturbance=False, **BIG_TAU)
    pol = controllers.make(name, env, variant=variant, **params)
    clearance, active = [], []

    def rec(p, infos):
        clearance.append([infos[a]["clearance"] for a in env.possible_agents])
        active.append(p.av_active[0].copy())

    ts, errs, lead, last = _rollout(env, pol, on_step=rec)
    return env, ts, np.array(clearance), np.array(active), last


def test_printed_avoidance_runs_and_reports():
    # The printed (37)-(46) law: whatever happens (MODEL.md hazard: F3 diverges
    # here, with every torque law), the run ends cleanly and the infos say why.
    env, ts, clr, act, last = _scenario2_run("computed_torque", "paper", T=6.0)
    assert act[:, env.possible_agents.index("F1")].any()  # the avoidance law was engaged
    if ts[-1] < 6.0 - 1e-9:
        assert last["L"]["diverged"] or any(last[a]["collision"] for a in last)
        if last["L"]["diverged"]:
            assert last["L"]["divergence_cause"] and last["L"]["divergence_time"] is not None


def test_stabilised_avoidance_clears_the_first_obstacle():
    # F1 meets the static obstacle at (22, 2.3) at ~4.4 s; F3 follows it through.
    env, ts, clr, act, last = _scenario2_run("nn_rise", "stabilised_high_gain", T=7.0)
    assert ts[-1] == pytest.approx(7.0) and not last["L"]["diverged"]
    k1 = env.possible_agents.index("F1")
    assert act[:, k1].any() and clr[:, k1].min() > 0.05


def test_a_column_of_six_holds_together_with_the_trailing_slot():
    # A column (Psi_d = 180 deg, L_d = 1.5 m, d = 0.4 m; column_8 with its noise and disturbances): with the printed
    # slot (5) a follower turns up to L_d / d = 3.75 times as fast as its leader (report.stability.
    # tier_heading_gain_peak), and six tiers of stabilised_high_gain diverge within a fraction of a second;
    # stabilised_chain (the trailing slot, laws.trailing_slot_terms) holds the column.
    out = {}
    for variant in ("stabilised_high_gain", "stabilised_chain"):
        env = rfe.parallel_env("column_8", max_cycles=1500, **{"formation.n_followers": 6})
        pol = controllers.make("nn_rise", env, variant=variant)
        obs, infos = env.reset(seed=100)
        pol.reset(seed=100)
        followers = [a for a in env.possible_agents if a != "L"]
        w_max, collided, last = np.zeros(len(followers)), False, infos
        while env.agents:
            obs, _, _, _, infos = env.step(pol.act(obs))
            if not infos:
                break
            last = infos
            w_max = np.maximum(w_max, [abs(infos[a]["velocity"][1]) for a in followers])
            collided |= any(bool(infos[a]["collision"]) for a in env.possible_agents)
        err = np.array([abs(last[a]["separation_error"]) + abs(last[a]["bearing_error"]) for a in followers])
        out[variant] = (last["L"]["t"], bool(last["L"]["diverged"]), collided, w_max, err)
    t, diverged, collided, w_max, _ = out["stabilised_high_gain"]
    assert (diverged or collided) and t < 1.0, out  # the instability this variant is for
    assert w_max[-1] > 10 * w_max[0], out            # ... grown tier by tier
    t, diverged, collided, w_max, err = out["stabilised_chain"]
    assert t == pytest.approx(1.5) and not diverged and not collided, out
    assert np.all(w_max < 3.0) and w_max[-1] < 2 * w_max[0], out  # turn rates do not grow down the chain
    assert np.all(err < 0.15), out                    # every follower near its slot (started within 0.2 m)
