"""Several Python threads stepping their own batches at once (the parallel kernels in every thread).

numba's ``workqueue`` threading layer (the fork-safe one this package asks
for on Linux) aborts the whole process (SIGABRT, ``Concurrent access has been
detected``) when two threads enter parallel regions at the same time.
:mod:`rise_formation_env.sim.backends` lets one thread at a time into its
``prange`` kernels under such a layer, the others running the serial variant
(:func:`~rise_formation_env.sim.backends.run_variant`); ``tbb`` (thread-safe) is
used where the user asks for it. These tests
check that two threads x two batches give exactly the serial results, bit for
bit, with the env kernel and a policy kernel both parallel; and, in fresh
subprocesses, that the two-thread case exits 0 with the layer chosen here, with
``workqueue`` or ``tbb`` asked for explicitly, and with numba's ``forksafe``
choice on a machine where TBB cannot load (then a ``fork``-ed child also runs
the parallel kernel after the threads).
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from rise_formation_env import controllers
from rise_formation_env.envs import vector
from rise_formation_env.sim import backends
from rise_formation_env.sim.step_kernel import PARALLEL_MIN_ENVS

BATCH = 2 * PARALLEL_MIN_ENVS  # parallel kernel (128 environments)
STEPS = 40
SEEDS = ((11, 12), (21, 22))  # thread -> the seeds of its two batches


def _run(seeds, barrier=None):
    """Two batches of ``BATCH`` environments (one per seed), stepped in turn by the nn_rise policy
    (its batched kernel) plus a seeded torque perturbation; returns every step's outputs."""
    envs, pols, obs = [], [], []
    for s in seeds:
        venv = vector.make("paper_scenario2", BATCH, max_cycles=30)
        o, _ = venv.reset(seed=s)
        pol = controllers.make("nn_rise", venv, variant="stabilised")
        pol.reset_batch(np.ones(BATCH, dtype=bool), list(range(BATCH)), num_envs=BATCH)
        envs.append(venv)
        pols.append(pol)
        obs.append(o)
    rngs = [np.random.default_rng(s) for s in seeds]
    if barrier is not None:
        barrier.wait()  # both threads step at the same time
    out = []
    for _ in range(STEPS):
        for b, (venv, pol) in enumerate(zip(envs, pols)):
            a = pol.act_batch(obs[b]) + rngs[b].normal(0.0, 0.2, (BATCH, venv.n_agents, 2)).astype(np.float32)
            obs[b], rew, term, trunc, _ = venv.step(a)
            out.append((obs[b].copy(), rew.copy(), term.copy(), trunc.copy()))
    assert all(e.core._tuner is not None for e in envs)  # the batches are large enough for prange
    return out, [e.core._tuner.seen[True] for e in envs]


def test_two_threads_two_batches_equal_the_serial_run_bit_for_bit():
    serial = [_run(s)[0] for s in SEEDS]
    got: dict[int, object] = {}
    errors: list[BaseException] = []
    barrier = threading.Barrier(len(SEEDS))

    def work(i):
        try:
            got[i] = _run(SEEDS[i], barrier)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(SEEDS))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=600)
    assert not errors, errors
    for i, ref in enumerate(serial):
        out, par_calls = got[i]
        assert len(out) == len(ref)
        for (o, r, te, tr), (o0, r0, te0, tr0) in zip(out, ref):
            np.testing.assert_array_equal(o, o0)
            np.testing.assert_array_equal(r, r0)
            np.testing.assert_array_equal(te, te0)
            np.testing.assert_array_equal(tr, tr0)
    # the parallel variant really ran in the threads (the tuner alternates at first)
    assert sum(sum(got[i][1]) for i in got) > 0
    if backends.threading_layer_request() == "workqueue":
        assert backends.active_threading_layer() == "workqueue"


_SCRIPT = textwrap.dedent("""
    import os, sys, threading
    import numpy as np
    if os.environ.get("RFE_TEST_NO_TBB"):  # a machine where TBB is missing or too old
        import numba.np.ufunc.parallel as par
        def _no_tbb():
            raise ImportError("TBB hidden by the test")
        par._check_tbb_version_compatible = _no_tbb
    from rise_formation_env.envs import vector
    from rise_formation_env.sim import backends

    def run(seed, out):
        v = vector.make("paper_scenario2", 128)
        v.reset(seed=seed)
        rng = np.random.default_rng(seed)
        hi = v.single_action_space.high
        for _ in range(60):
            v.step(rng.uniform(-hi, hi, (128, v.n_agents, 2)).astype(np.float32))
        out[seed] = v.core.q.copy()

    out = {}
    ts = [threading.Thread(target=run, args=(s, out)) for s in (1, 2)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(out) == 2, out
    if os.environ.get("RFE_TEST_FORK"):  # a forked child runs the parallel kernel after the threads
        pid = os.fork()
        if pid == 0:
            kid = {}
            try:
                run(1, kid)
                ok = np.array_equal(kid[1], out[1])
            except BaseException:
                ok = False
            os._exit(0 if ok else 3)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0, status
    print("layer", backends.active_threading_layer())
""")


def _subprocess(**env_extra) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env.pop("NUMBA_THREADING_LAYER", None)
    env.update(env_extra)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    return subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=900, env=env)


def test_two_threads_exit_cleanly_with_the_default_layer():
    p = _subprocess(RFE_TEST_FORK="1")
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert "Concurrent access" not in p.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="workqueue is the no-TBB layer on Linux")
def test_two_threads_exit_cleanly_without_tbb_and_fork_after():
    """numba's ``forksafe`` choice without TBB is ``workqueue``; the guard keeps the threads apart and a
    forked child still runs the parallel kernel (and reproduces the parent's trajectory)."""
    p = _subprocess(RFE_TEST_NO_TBB="1", RFE_TEST_FORK="1", NUMBA_THREADING_LAYER="forksafe")
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert "layer workqueue" in p.stdout, p.stdout


def test_two_threads_exit_cleanly_with_workqueue_chosen_by_the_user():
    p = _subprocess(NUMBA_THREADING_LAYER="workqueue")
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert "layer workqueue" in p.stdout, p.stdout


def _tbb_loads() -> bool:
    try:
        from numba.np.ufunc.parallel import _check_tbb_version_compatible

        _check_tbb_version_compatible()
        return True
    except ImportError:
        return False


@pytest.mark.skipif(not _tbb_loads(), reason="no compatible tbb installed (pip install tbb)")
def test_two_threads_exit_cleanly_with_tbb_chosen_by_the_user():
    p = _subprocess(NUMBA_THREADING_LAYER="tbb", RFE_TEST_FORK="1")
    assert p.returncode == 0, (p.returncode, p.stderr[-2000:])
    assert "layer tbb" in p.stdout, p.stdout


def test_run_variant_runs_serial_while_another_thread_is_inside_the_parallel_kernel(monkeypatch):
    """The guard itself, under a layer that is not thread-safe: the second caller gets the serial variant."""
    monkeypatch.setattr(backends, "_layer_threadsafe", False)
    monkeypatch.setattr(backends, "active_threading_layer", lambda: "workqueue")
    inside, release = threading.Event(), threading.Event()
    calls = []

    def slow_parallel(tag):
        calls.append(("parallel", tag))
        inside.set()
        release.wait(10)

    def serial(tag):
        calls.append(("serial", tag))

    t = threading.Thread(target=backends.run_variant, args=(True, slow_parallel, serial, "a"))
    t.start()
    assert inside.wait(10)
    assert backends.run_variant(True, slow_parallel, serial, "b") is False
    release.set()
    t.join(10)
    assert backends.run_variant(True, lambda tag: calls.append(("parallel", tag)), serial, "c") is True
    assert calls == [("parallel", "a"), ("serial", "b"), ("parallel", "c")]
