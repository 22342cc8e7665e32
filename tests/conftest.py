"""Shared fixtures of the environment test-suite (headless; no display needed)."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import rise_formation_env as rfe  # noqa: E402
from rise_formation_env.sim import dynamics as dyn  # noqa: E402

#: The paper's plant (Section IV): m = 5 kg, I = 3 kg m^2, R = 0.175 m, r = 0.08 m, d = 0.4 m.
PAPER = dict(m=5.0, I=3.0, R=0.175, r=0.08, d=0.4)


def plant(n: int = 1, *, a: float = 0.0, com_inertia: float = 1.0, mu=None, m: float = PAPER["m"]) -> dyn.PlantParams:
    """Plant parameters of ``n`` identical robots (paper values; ``a > 0``: CoM offset switch)."""
    d = np.full(n, PAPER["d"])
    mm = np.full(n, m)
    m22 = PAPER["I"] - mm * d**2 if a == 0 else np.full(n, com_inertia + m * a * a)
    mu = np.zeros((n, 4)) if mu is None else np.broadcast_to(np.asarray(mu, float), (n, 4)).copy()
    return dyn.PlantParams(
        m=mm, m22=np.asarray(m22, float), a=np.full(n, a), d=d,
        R=np.full(n, PAPER["R"]), r=np.full(n, PAPER["r"]), mu=mu,
    )


def stack_agents(d: dict, agents) -> np.ndarray:
    """Dict of per-agent arrays -> one array in ``agents`` order."""
    return np.stack([np.asarray(d[a], dtype=float) for a in agents])


def assert_same_evaluation(a, b) -> None:
    """Two ``rfe.evaluate`` results ran the same trajectories: per-step separation and bearing
    errors equal bit for bit, and the same per-follower metrics."""
    assert len(a.histories) == len(b.histories)
    for ha, hb in zip(a.histories, b.histories):
        np.testing.assert_array_equal(ha.separation_error, hb.separation_error)
        np.testing.assert_array_equal(ha.bearing_error, hb.bearing_error)
    assert a.per_follower == b.per_follower


def residual_learner_and_reference(scenario: str, ref: tuple, bound, num_envs: int, max_cycles: int, seed: int):
    """A residual learner's SB3 VecEnv (``learner_vec_env``, identity normaliser) beside a batched env
    stepped by the reference policy ``ref = (controller, variant)``, both reset with ``seed``.

    Returns ``(learner_env, x, ref_env, policy, obs)``: ``x`` the learner's first observations
    ``(num_envs * n_agents, dim)``, ``obs`` the reference env's ``(num_envs, n_agents, dim)``.
    """
    from rise_formation_env import controllers
    from rise_formation_env.envs import vector
    from rise_formation_env.learning.residual import ResidualSpec, learner_vec_env

    base = vector.make_sb3_vec_env(scenario, num_envs=num_envs, max_cycles=max_cycles)
    env = learner_vec_env(base, lambda x: x, ResidualSpec(*ref, bound))
    env.seed(seed)
    x = env.reset()
    venv = vector.make(scenario, num_envs=num_envs, max_cycles=max_cycles)
    policy = controllers.make(ref[0], venv, variant=ref[1])
    obs, _ = venv.reset(seed=seed)
    policy.reset_batch(np.ones(num_envs, bool), None, num_envs=num_envs)
    return env, x, venv, policy, obs


@pytest.fixture
def make_env():
    """Factory of parallel envs that closes them at the end of the test."""
    made = []

    def _make(scenario="paper_scenario1", **kw):
        e = rfe.parallel_env(scenario, **kw)
        made.append(e)
        return e

    yield _make
    for e in made:
        e.close()
