"""Processes after the parallel kernel.

A batch of >= 64 environments steps with numba's ``prange`` kernel. With GNU
OpenMP as numba's threading layer, a ``fork()``-ed child that then ran a
parallel region was killed (``Terminating: fork() called from a process
already using GNU OpenMP, this is unsafe``). :mod:`rise_formation_env.sim.backends`
asks numba for a fork-safe layer (``workqueue`` on Linux, made thread-safe by a guard:
``tests/test_threads.py``); these tests run the parallel kernel in the
parent first, then in a ``fork``-ed child (raw ``multiprocessing``), and run
SB3's ``SubprocVecEnv`` under ``fork``, ``forkserver`` and ``spawn``, checking
that the children's trajectories are the parent's, bit for bit.
"""

from __future__ import annotations

import functools
import multiprocessing as mp

import numpy as np
import pytest

from rise_formation_env.envs import vector
from rise_formation_env.sim.step_kernel import PARALLEL_MIN_ENVS

BATCH = 2 * PARALLEL_MIN_ENVS
METHODS = [m for m in ("fork", "forkserver", "spawn") if m in mp.get_all_start_methods()]


def _run_parallel_kernel(steps: int = 8) -> np.ndarray:
    """Step a batch large enough for the ``prange`` kernel; returns the last observations."""
    venv = vector.make("paper_scenario1", BATCH, max_cycles=50)
    venv.reset(seed=0)
    for k in range(steps):
        obs, *_ = venv.step(np.full((BATCH, venv.n_agents, 2), 0.5 * np.sin(k)))
    assert venv.core._tuner.seen[True] > 0  # the parallel variant has run
    return obs


def _child(queue) -> None:
    queue.put(_run_parallel_kernel()[::17].copy())


@pytest.fixture(scope="module")
def parent_obs():
    return _run_parallel_kernel()


def test_threading_layer_is_fork_safe(parent_obs):
    import sys

    import numba

    from rise_formation_env.sim import backends

    if backends.threading_layer_request() != backends.default_layer_request():
        pytest.skip("NUMBA_THREADING_LAYER set by the user")
    layer = numba.threading_layer()  # valid once a parallel region has run (parent_obs)
    assert layer in ("tbb", "workqueue") or (layer == "omp" and not sys.platform.startswith("linux")), layer


@pytest.mark.skipif("fork" not in METHODS, reason="no fork on this platform")
def test_forked_child_runs_the_parallel_kernel_after_the_parent(parent_obs):
    """The defect: the child of a fork after the parent's parallel region runs one itself."""
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    p = ctx.Process(target=_child, args=(q,))
    p.start()
    got = q.get(timeout=120)
    p.join(timeout=60)
    assert p.exitcode == 0
    np.testing.assert_array_equal(got, parent_obs[::17])


def _single_agent_env(seed: int, batch_first: bool):
    """SubprocVecEnv's env factory; ``batch_first``: run the parallel kernel in the worker first
    (a forked worker inherits the parent's threading state; forkserver/spawn workers start fresh)."""
    if batch_first:
        _run_parallel_kernel(steps=4)
    env = vector.make_single_agent_env("paper_scenario1", agent="F1", max_cycles=30,
                                       **{"controller.variant": "stabilised"})
    env.reset(seed=seed)
    return env


def test_subproc_vec_env_all_start_methods(parent_obs):
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    acts = [np.full((1, 2), 0.3 * np.cos(k), np.float32) for k in range(6)]

    def run(venv):
        venv.seed(5)
        out = [venv.reset()]
        out += [venv.step(a)[0] for a in acts]
        venv.close()
        return np.array(out)

    ref = run(DummyVecEnv([functools.partial(_single_agent_env, 0, False)]))
    for method in METHODS:
        fn = functools.partial(_single_agent_env, 0, method == "fork")
        got = run(SubprocVecEnv([fn], start_method=method))
        np.testing.assert_array_equal(got, ref, err_msg=method)
