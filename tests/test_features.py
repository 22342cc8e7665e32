"""Observations for learning: the feature transform against hand-worked geometry, and its wrappers on
every face (PettingZoo, batched, SB3, single-agent Gymnasium) computing the same function."""

from __future__ import annotations

import math

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.learning import features as F
from rise_formation_env.envs import vector
from rise_formation_env.sim.core import OBS_DIM, observation_layout

LAY = observation_layout()
FL = F.feature_layout()
D = 0.4  # front distance of the paper's robots


def _raw(leader, follower, *, v=5.0, w=0.0, v_i=5.0, w_i=0.0, L_d=2.0, psi_d_deg=-120.0, d=D):
    """A follower's raw observation built by hand from the two front-point poses (eqs. 5-6)."""
    xi, yi, thi = leader
    xj, yj, thj = follower
    rx, ry = xi - d * math.cos(thi), yi - d * math.sin(thi)  # leader's axle centre
    L = math.hypot(xj - rx, yj - ry)
    psi = math.atan2(yj - ry, xj - rx) - thi
    psi = math.atan2(math.sin(psi), math.cos(psi))
    o = np.zeros(OBS_DIM)
    vals = dict(separation=L, bearing=psi, separation_d=L_d, bearing_d=math.radians(psi_d_deg), v=v, omega=w,
                theta=thj, leader_v=v_i, leader_omega=w_i, leader_theta=thi, obstacle_distance=3.0,
                obstacle_angle=math.radians(30.0))
    for k, x in vals.items():
        o[LAY[k]] = x
    return o


def _unscaled(x):
    return x * F.FEATURE_SCALES


def test_formation_error_is_the_slot_offset_in_the_followers_frame():
    # leader at the origin heading +x, rear point at (-0.4, 0); slot at L_d = 2, Psi_d = -120 deg:
    # (-0.4 - 1, -sqrt(3)) = (-1.4, -1.7321). The follower's front point is at (-1.4, -1.0).
    slot = np.array([-1.4, -math.sqrt(3.0)])
    pos = np.array([-1.4, -1.0])
    for th_j_deg in (0.0, 30.0, -75.0):
        th_j = math.radians(th_j_deg)
        x = _unscaled(F.formation_features(_raw((0.0, 0.0, 0.0), (pos[0], pos[1], th_j))))
        c, s = math.cos(th_j), math.sin(th_j)
        dw = slot - pos  # world frame: (0, -0.7321)
        e_hand = np.array([c * dw[0] + s * dw[1], -s * dw[0] + c * dw[1]])
        np.testing.assert_allclose(x[FL["formation_error"]], e_hand, atol=1e-12)
        np.testing.assert_allclose(x[FL["heading_difference"]], [math.sin(-th_j), math.cos(-th_j)], atol=1e-12)
        np.testing.assert_allclose(x[FL["separation_error"]], [2.0 - math.sqrt(2.0)], atol=1e-12)
        np.testing.assert_allclose(x[FL["bearing_error"]], [math.radians(-120.0 + 135.0)], atol=1e-12)
    # th_j = 30 deg, worked by hand: (0, -0.7321) rotated by -30 deg
    x = _unscaled(F.formation_features(_raw((0.0, 0.0, 0.0), (-1.4, -1.0, math.radians(30.0)))))
    np.testing.assert_allclose(x[FL["formation_error"]], [-0.36603, -0.63397], atol=1e-5)


def test_features_are_invariant_to_rotating_and_shifting_the_scene():
    rng = np.random.default_rng(1)
    leader = (0.3, -0.2, 0.4)
    follower = (-1.1, -1.9, 0.1)
    base = F.formation_features(_raw(leader, follower, w_i=0.6, w=0.2))
    for _ in range(5):
        a, tx, ty = rng.uniform(-math.pi, math.pi), *rng.uniform(-50, 50, 2)
        c, s = math.cos(a), math.sin(a)

        def move(p):
            return (c * p[0] - s * p[1] + tx, s * p[0] + c * p[1] + ty, p[2] + a)

        moved = F.formation_features(_raw(move(leader), move(follower), w_i=0.6, w=0.2))
        np.testing.assert_allclose(moved, base, atol=1e-10)


def test_feed_forward_is_the_slot_velocity_by_rigid_body_kinematics():
    # the leader turns left at omega_i = 0.5 rad/s, v_i = 5 m/s; the follower sits on its slot with the
    # leader's heading. Slot velocity = rear-point velocity (5, 0) + omega x r, r = 2 (cos, sin)(-120 deg):
    # (5 + 0.5 * 1.7321, 0.5 * -1) = (5.8660, -0.5); the front point moves at (v, d omega) in its frame.
    slot = (-0.4 - 1.0, -math.sqrt(3.0), 0.0)
    x = _unscaled(F.formation_features(_raw((0.0, 0.0, 0.0), slot, w_i=0.5)))
    np.testing.assert_allclose(x[FL["formation_error"]], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(x[FL["feed_forward"]], [5.0 + 0.5 * math.sqrt(3.0), -0.5 / D], atol=1e-12)
    np.testing.assert_allclose(x[FL["leader_velocity"]], [5.0, 0.5])
    np.testing.assert_allclose(x[FL["obstacle"]], [3.0, 0.5, math.sqrt(3.0) / 2], atol=1e-12)
    np.testing.assert_allclose(x[FL["desired"]], [2.0, -math.sqrt(3.0) / 2, -0.5], atol=1e-12)


def test_scaling_leading_shapes_and_the_root():
    env = rfe.parallel_env("rl_followers")
    obs, _ = env.reset(seed=0)
    raw = np.stack([obs[a] for a in env.possible_agents])  # (5, 24)
    x = F.formation_features(raw)
    assert x.shape == (5, F.FEATURE_DIM)
    assert np.all(np.abs(x) < 5.0)  # O(1) at the start of Scenario I
    np.testing.assert_allclose(x[:, FL["velocity"]][:, 0], raw[:, LAY["v"]][:, 0] / 5.0)
    big = np.broadcast_to(raw, (3, 2, 5, OBS_DIM))
    xb = F.formation_features(big)
    assert xb.shape == (3, 2, 5, F.FEATURE_DIM) and np.array_equal(xb[2, 1], x)
    with pytest.raises(ValueError, match="24 values"):
        F.formation_features(np.zeros((3, 7)))
    # the root: no leader terms, its reference error passed through
    full = rfe.parallel_env("paper_scenario1")
    o, _ = full.reset(seed=0)
    xr = F.formation_features(o["L"])
    assert xr[FL["is_root"]][0] == 1.0
    assert np.all(xr[FL["formation_error"]] == 0.0) and np.all(xr[FL["feed_forward"]] == 0.0)
    np.testing.assert_array_equal(xr[FL["ref_error"]], o["L"][LAY["ref_error"]])
    assert F.feature_table().count("\n") == len(F.FEATURE_FIELDS) + 1


def test_parallel_wrapper_passes_the_pettingzoo_api_test():
    from pettingzoo.test import parallel_api_test

    env = F.features_parallel_env("rl_followers", max_cycles=40)
    assert env.observation_space("F1").shape == (F.FEATURE_DIM,)
    parallel_api_test(env, num_cycles=60)
    raw = rfe.parallel_env("rl_followers", max_cycles=40)
    o, _ = env.reset(seed=3)
    r, _ = raw.reset(seed=3)
    act = {a: np.array([5.0, 0.0], np.float32) for a in env.agents}
    for _ in range(3):
        o, *_ = env.step(act)
        r, *_ = raw.step(act)
    for a in env.agents:
        assert np.array_equal(o[a], F.formation_features(r[a]))
    with pytest.raises(KeyError):
        env.observation_space("F9")


def test_vector_wrapper_transforms_observations_and_final_obs():
    venv = F.features_vector_env("rl_followers", 3, max_cycles=5)
    raw = vector.make("rl_followers", 3, max_cycles=5)
    o, _ = venv.reset(seed=7)
    r, _ = raw.reset(seed=7)
    assert o.shape == (3, 5, F.FEATURE_DIM) and np.array_equal(o, F.formation_features(r))
    act = np.tile(np.array([5.0, 0.0], np.float32), (3, 5, 1))
    for _ in range(5):
        o, rew, term, trunc, info = venv.step(act)
        r, rrew, _, _, rinfo = raw.step(act)
    assert trunc.all() and np.array_equal(rew, rrew)
    assert np.array_equal(info["final_obs"], F.formation_features(rinfo["final_obs"]))
    assert np.array_equal(o, F.formation_features(r))
    assert venv.num_envs == 3 and venv.single_observation_space.shape == (F.FEATURE_DIM,)


def test_single_agent_wrapper_passes_gymnasium_and_sb3_checks():
    pytest.importorskip("stable_baselines3")
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = F.make_features_single_agent_env("rl_followers", agent="F3", max_cycles=100)
    gym_check(env, skip_render_check=True)
    sb3_check(env, warn=False)
    raw = rfe.make_single_agent_env("rl_followers", agent="F3", max_cycles=100)
    o, _ = env.reset(seed=2)
    r, _ = raw.reset(seed=2)
    assert np.array_equal(o, F.formation_features(r))


def test_sb3_wrapper_is_a_checked_vec_env_that_trains():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecCheckNan, VecEnv

    venv = F.make_features_sb3_vec_env("rl_followers", 2, max_cycles=6)
    raw = vector.make_sb3_vec_env("rl_followers", 2, max_cycles=6)
    assert isinstance(venv, VecEnv) and venv.num_envs == 10
    assert venv.observation_space.shape == (F.FEATURE_DIM,)
    venv.seed(5)
    raw.seed(5)
    o, r = venv.reset(), raw.reset()
    assert np.array_equal(o, F.formation_features(r))
    assert all(venv.observation_space.contains(x) for x in o)
    acts = np.tile(np.array([5.0, 0.0], np.float32), (10, 1))
    for _ in range(6):
        o, rew, done, infos = venv.step(acts)
        r, rrew, rdone, rinfos = raw.step(acts)
    assert done.all() and np.array_equal(rew, rrew)
    for i, ri in zip(infos, rinfos):
        assert np.array_equal(i["terminal_observation"], F.formation_features(ri["terminal_observation"]))
    checked = VecCheckNan(F.make_features_sb3_vec_env("rl_followers", 1, max_cycles=20), raise_exception=True)
    model = PPO("MlpPolicy", checked, n_steps=16, batch_size=40, n_epochs=1, seed=0, device="cpu", verbose=0)
    model.learn(160)
    assert model.num_timesteps >= 160


def test_features_model_folder_loads_with_the_same_transform(tmp_path):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from rise_formation_env.learning import model_folders as learned

    from rise_formation_env.learning.networks import from_sb3

    venv = F.make_features_sb3_vec_env("rl_followers", 1, max_cycles=20)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=40, n_epochs=1, seed=0, device="cpu", verbose=0)
    spec, tensors = from_sb3(model)
    learned.write_network(tmp_path, spec, tensors)
    env = rfe.parallel_env("rl_followers")
    learned.write_meta(tmp_path, learned.meta_for(
        env, name="f", kind="sb3", algorithm="ppo", scenario="rl_followers", observation="features",
        observation_dim=F.FEATURE_DIM, agent_steps=0, train_wall_time_s=0.0, network=spec))
    policy = learned.load_policy(tmp_path)(env)
    obs, _ = env.reset(seed=1)
    act = policy.act(obs)
    x = F.formation_features(np.stack([obs[a] for a in env.possible_agents]))
    expect, _ = model.predict(x.astype(np.float32), deterministic=True)
    for k, a in enumerate(env.possible_agents):
        assert np.array_equal(act[a], expect[k])
    bad = tmp_path / "bad"
    bad.mkdir()
    learned.write_network(bad, spec, tensors)
    learned.write_meta(bad, learned.meta_for(
        env, name="b", kind="sb3", algorithm="ppo", scenario="rl_followers", observation="features",
        observation_dim=24, agent_steps=0, train_wall_time_s=0.0, network=spec))
    with pytest.raises(learned.ModelMismatchError, match="observation_dim 24"):
        learned.load_policy(bad)(env)
