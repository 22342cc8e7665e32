"""Seeding: bit-for-bit reproducible episodes (noise and disturbances on), and the size of the noise."""

from __future__ import annotations

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env.sim import rng

from conftest import stack_agents

STEPS = 2000
INFO_KEYS = ("t", "separation_error", "bearing_error", "ref_error", "pose", "velocity", "tau",
             "clearance", "collision", "saturated", "diverged", "reward_formation", "reward_effort",
             "reward_collision")


def _actions(k, agents):
    """Deterministic, state-independent, varied torques (within the bounds)."""
    return {a: np.array([4.0 * np.sin(0.01 * k + j), 4.0 * np.cos(0.013 * k - j)], np.float32)
            for j, a in enumerate(agents)}


def rollout(env, steps, seed="unset"):
    """Record obs/rewards/infos of ``steps`` steps (after ``reset(seed)``) as arrays."""
    obs, infos = env.reset() if seed == "unset" else env.reset(seed=seed)
    agents = list(env.possible_agents)
    rec = {"obs0": stack_agents(obs, agents), "obs": [], "rew": [], "term": [], "trunc": []}
    rec.update({k: [] for k in INFO_KEYS})
    for k in range(steps):
        assert env.agents == agents, f"episode ended at step {k}"
        obs, rew, term, trunc, infos = env.step(_actions(k, agents))
        rec["obs"].append(stack_agents(obs, agents))
        rec["rew"].append([rew[a] for a in agents])
        rec["term"].append([term[a] for a in agents])
        rec["trunc"].append([trunc[a] for a in agents])
        for key in INFO_KEYS:
            rec[key].append([np.asarray(infos[a][key], dtype=float) for a in agents])
    return {k: np.asarray(v) for k, v in rec.items()}


def _same(r1, r2):
    return all(np.array_equal(r1[k], r2[k]) for k in r1)


def _noisy_env(**kw):
    # Scenario I with friction, disturbances and noise on (the Table II setting)
    kw.setdefault("max_cycles", 40000)
    return rfe.parallel_env("paper_scenario1", **{"termination.on_collision": False,
                                                  "termination.max_error_factor": 1e3, **kw})


@pytest.fixture(scope="module")
def seeded_runs():
    e1, e2, e3 = _noisy_env(), _noisy_env(), _noisy_env()
    assert e1.config.effects.noise and e1.config.effects.disturbance and e1.config.effects.friction
    return rollout(e1, STEPS, seed=123), rollout(e2, STEPS, seed=123), rollout(e3, STEPS, seed=124)


def test_same_seed_identical_over_2000_steps(seeded_runs):
    r1, r2, _ = seeded_runs
    for k in r1:
        assert np.array_equal(r1[k], r2[k]), k
    assert r1["obs"].shape == (STEPS, 6, 24)
    assert np.all(np.isfinite(r1["obs"]))


def test_different_seeds_differ(seeded_runs):
    r1, _, r3 = seeded_runs
    assert not np.array_equal(r1["obs0"], r3["obs0"])  # initial offsets and noise
    assert not np.array_equal(r1["pose"][-1], r3["pose"][-1])  # disturbances
    # differ at (almost) every step, not just once
    differs = np.any(r1["obs"] != r3["obs"], axis=(1, 2))
    assert differs.mean() > 0.99


def test_reset_without_seed_continues_a_reproducible_sequence():
    e1, e2 = _noisy_env(), _noisy_env()
    first1, first2 = rollout(e1, 100, seed=7), rollout(e2, 100, seed=7)
    second1, second2 = rollout(e1, 300), rollout(e2, 300)
    third1, third2 = rollout(e1, 50), rollout(e2, 50)
    assert _same(first1, first2) and _same(second1, second2) and _same(third1, third2)
    # a new episode, not a replay of the seeded one nor of the previous one
    assert not np.array_equal(second1["obs0"], first1["obs0"])
    assert not np.array_equal(third1["obs0"], second1["obs0"])
    # the env's state is fully reset: re-seeding replays the first episode exactly
    again = rollout(e1, 100, seed=7)
    assert _same(again, first1)
    # and the sequence after it is the same again
    assert _same(rollout(e1, 300), second1)


def test_unseeded_envs_draw_fresh_entropy():
    e1, e2 = _noisy_env(), _noisy_env()
    o1, _ = e1.reset()
    o2, _ = e2.reset()
    assert not np.array_equal(stack_agents(o1, e1.possible_agents), stack_agents(o2, e2.possible_agents))


def test_velocity_mode_reproducible_after_reseed():
    """The PI integrator state is part of the reset."""
    e = _noisy_env(action_mode="velocity")
    r1 = rollout(e, 300, seed=3)
    r2 = rollout(e, 300, seed=3)
    assert _same(r1, r2)


def test_sensor_noise_magnitudes(seeded_runs):
    """MODEL.md: v, omega (own and broadcast) 0.25 N(0,1); L 0.1 N(0,1); Psi 0.05 N(0,1); headings noise-free."""
    r1, _, _ = seeded_runs
    env = rfe.parallel_env()
    lay, g = env.observation_layout, env.graph
    obs, vel, pose = r1["obs"], r1["velocity"], r1["pose"]
    n_v = obs[:, :, lay["v"]][..., 0] - vel[..., 0]
    n_w = obs[:, :, lay["omega"]][..., 0] - vel[..., 1]
    L_true = g.separation[None, 1:] - r1["separation_error"][:, 1:]
    n_L = obs[:, 1:, lay["separation"]][..., 0] - L_true
    psi_true = g.bearing[None, 1:] - r1["bearing_error"][:, 1:]
    n_psi = np.angle(np.exp(1j * (obs[:, 1:, lay["bearing"]][..., 0] - psi_true)))
    for noise, std in ((n_v, 0.25), (n_w, 0.25), (n_L, 0.1), (n_psi, 0.05)):
        assert np.std(noise) == pytest.approx(std, rel=0.05)
        assert abs(np.mean(noise)) < 0.1 * std
    # independent per robot and per sample
    assert abs(np.corrcoef(n_v[:, 1], n_v[:, 2])[0, 1]) < 0.1
    assert abs(np.corrcoef(n_v[1:, 1], n_v[:-1, 1])[0, 1]) < 0.1
    # headings are noise-free
    th = obs[:, :, lay["theta"]][..., 0]
    np.testing.assert_allclose(np.angle(np.exp(1j * (th - pose[..., 2]))), 0.0, atol=1e-12)
    # a follower sees its leader's broadcast: the leader's own noisy measurement
    np.testing.assert_array_equal(obs[:, 1, lay["leader_v"]], obs[:, 0, lay["v"]])
    np.testing.assert_array_equal(obs[:, 3, lay["leader_omega"]], obs[:, 1, lay["omega"]])


def test_disturbance_magnitude():
    """Friction and input off, a = 0: m dv/dt = -tau_d1, m22 domega/dt = -tau_d2, tau_d ~ 2 N(0,1) per sample."""
    e = _noisy_env(friction=False, noise=False, physics_steps_per_action=2)
    _, infos = e.reset(seed=11)
    agents = e.possible_agents
    vels = [np.stack([infos[a]["velocity"] for a in agents])]
    for _ in range(1500):
        _, _, _, _, infos = e.step({a: np.zeros(2, np.float32) for a in agents})
        vels.append(np.stack([infos[a]["velocity"] for a in agents]))
    vels = np.array(vels)
    dtc = e.dt_control
    p = e.core.params
    # the disturbance is held over the control sample (2 physics steps), so each
    # sample's velocity change gives back exactly one draw
    td1 = -p.m * np.diff(vels[..., 0], axis=0) / dtc
    td2 = -p.m22 * np.diff(vels[..., 1], axis=0) / dtc
    for td in (td1, td2):
        assert np.std(td) == pytest.approx(2.0, rel=0.05)
        assert abs(np.mean(td)) < 0.1
        assert abs(np.corrcoef(td[1:, 0], td[:-1, 0])[0, 1]) < 0.1  # a new draw every sample
        assert abs(np.corrcoef(td[:, 1], td[:, 2])[0, 1]) < 0.1  # independent per robot
    assert abs(np.corrcoef(td1[:, 0], td2[:, 0])[0, 1]) < 0.1  # and per component


def test_rng_counter_streams_are_pure_functions():
    k = np.array([rng.seed_key(5), rng.seed_key(6)])
    c = np.array([3, 3], dtype=np.uint64)
    a = rng.normal(k, c, rng.STREAM_NOISE, 8)
    np.testing.assert_array_equal(a, rng.normal(k, c, rng.STREAM_NOISE, 8))
    np.testing.assert_array_equal(a[1:], rng.normal(k[1:], c[1:], rng.STREAM_NOISE, 8))  # batch-independent
    assert not np.array_equal(a, rng.normal(k, c, rng.STREAM_DISTURBANCE, 8))
    assert not np.array_equal(a, rng.normal(k, c + 1, rng.STREAM_NOISE, 8))
    big = rng.normal(np.array([rng.seed_key(1)]), np.arange(1, dtype=np.uint64), rng.STREAM_RESET, 200000)
    assert abs(big.mean()) < 0.01 and big.std() == pytest.approx(1.0, abs=0.01)
    u = rng.uniform(np.array([rng.seed_key(2)]), np.zeros(1, np.uint64), rng.STREAM_RESET, 100000)
    assert u.min() > 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.01
    assert rng.seed_key(5) == rng.seed_key(5) and rng.seed_key(5) != rng.seed_key(6)
    with pytest.raises(ValueError, match="seed"):
        rng.seed_key(-3)
