"""Fused reference rollouts (rise_formation_env.bench.rollout) against the env.step loop they replace.

Each case runs one short episode twice -- through ``evaluation.record_episodes``'s
``env.step`` loop (``fuse=False``) and fused (``rollout.run_episode``) -- and
asserts the same history (every recorded array to 1e-12, the same length, i.e.
the same termination step, the same end), the same metrics, and the same
policy and env state afterwards.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import rise_formation_env as rfe
from rise_formation_env import controllers
from rise_formation_env.bench import evaluation, rollout
from rise_formation_env.bench.metrics import episode_metrics

pytestmark = pytest.mark.skipif(not rollout._env_kernels.HAVE_NUMBA, reason="numba not installed")


def _pair(scenario, controller, variant, seed=0, params=None, **overrides):
    """(history through env.step, fused history, env, policy) for one episode of each, same env/policy."""
    env = rfe.parallel_env(scenario, backend="numba", **overrides)
    pol = controllers.make(controller, env, variant=variant, backend="numba", **(params or {}))
    assert rollout.supports(env, pol) is None
    h_step = evaluation.record_episodes(env, pol, [seed], pose_stride=7, fuse=False)[0]
    state_step = (env.core.q.copy(), env.core.vel.copy(), pol._kernel.S.copy())
    h_fused = evaluation.record_episodes(env, pol, [seed], pose_stride=7, fuse=True)[0]
    state_fused = (env.core.q.copy(), env.core.vel.copy(), pol._kernel.S.copy())
    return h_step, h_fused, state_step, state_fused, env


def _assert_same(h_step, h_fused):
    for f in dataclasses.fields(h_step):
        a, b = getattr(h_step, f.name), getattr(h_fused, f.name)
        if isinstance(a, np.ndarray):
            assert a.shape == b.shape, f.name
            if a.dtype == bool:
                assert np.array_equal(a, b), f.name
            else:
                np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=f.name)
        elif f.name != "extra":
            assert a == b, f.name
    ma, mb = episode_metrics(h_step), episode_metrics(h_fused)
    assert ma.keys() == mb.keys() if isinstance(ma, dict) else True
    assert repr(ma) == repr(mb)


@pytest.mark.parametrize("controller,variant", [("nn_rise", "stabilised"), ("nn", "paper")])
def test_scenario1_fused_equals_step_loop(controller, variant):
    h_step, h_fused, s_step, s_fused, _ = _pair("paper_scenario1", controller, variant, max_cycles=400)
    assert h_step.ended == "horizon" and len(h_step.t) == 401
    _assert_same(h_step, h_fused)
    for a, b in zip(s_step, s_fused):  # the same env and policy state afterwards
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("max_speed", [4.0, 5.05])
def test_obstacles_and_early_termination(max_speed):
    """Scenario II with the printed avoidance (46) and a speed limit that ends the episode early
    (4.0: already at the reset sample, the formation starts at 5 m/s; 5.05: later): the fused run stops
    at the same sample, with the same divergence time and cause."""
    h_step, h_fused, *_ = _pair("paper_scenario2", "nn_rise", "paper", max_cycles=3000,
                                **{"termination.max_speed": max_speed})
    assert h_step.diverged and len(h_step.t) < 3001
    _assert_same(h_step, h_fused)


def test_builtin_leader_in_rl_followers():
    """Robots that are not agents (the leader in rl_followers) are driven by the env's built-in policy
    inside the fused step too."""
    h_step, h_fused, *_ = _pair("rl_followers", "nn_rise", "stabilised", max_cycles=300, normalize_actions=False)
    assert "L" not in h_step.robots
    _assert_same(h_step, h_fused)


def test_normalised_actions_do_not_fuse():
    """The fused step takes the policy kernel's physical commands; with action.normalize the face's map
    (float32 u / high, then high * a) would be skipped, so that env runs the step loop."""
    env = rfe.parallel_env("rl_followers", backend="numba", max_cycles=5)
    pol = controllers.make("nn_rise", env, variant="stabilised", backend="numba")
    assert "normalised" in rollout.supports(env, pol)


def test_supports_names_what_cannot_fuse():
    env = rfe.parallel_env("paper_scenario1", max_cycles=10, backend="numba")
    pol = controllers.make("nn_rise", env, backend="numpy")
    assert "numba" in rollout.supports(env, pol)
    env_np = rfe.parallel_env("paper_scenario1", max_cycles=10, backend="numpy")
    assert "numpy" in rollout.supports(env_np, controllers.make("nn_rise", env_np, backend="numba"))
    with pytest.raises(ValueError, match="cannot fuse"):
        rollout.run_episode(env, pol, 0, list(env.possible_agents), "L", [])


@pytest.mark.parametrize("inner,variant", [("nn_rise", "stabilised_high_gain"), ("nn", "paper"),
                                           ("computed_torque", "paper")])
def test_torque_inner_loop_in_the_fused_step(inner, variant):
    """The velocity-mode torque inner loop (action.inner_loop) runs inside the fused step as in env.step,
    its state (W, V, RISE integral) included."""
    overrides = {"action.inner_loop": inner, "action.inner_variant": variant}
    h_step, h_fused, *_ , env = _pair("rl_followers_nn_rise", "nn_rise", "stabilised_high_gain", max_cycles=150,
                                      normalize_actions=False, **overrides)
    inner_fused = env.core.inner_state.copy()
    assert h_step.ended == "horizon"
    _assert_same(h_step, h_fused)
    evaluation.record_episodes(env, controllers.make("nn_rise", env, variant="stabilised_high_gain",
                                                     backend="numba"), [0], pose_stride=7, fuse=False)
    lay = env.core.inner_layout
    k = lay.sig if lay is not None else 0
    np.testing.assert_array_equal(env.core.inner_state[..., :k], inner_fused[..., :k])
