"""Backend selection and numba's threading layer, in one place for the env core and the policies.

* :func:`resolve_backend`: the one function every layer uses to turn a
  ``backend`` argument (``None`` or a name) into a checked backend name.
* :class:`VariantTuner`: picks the serial or the ``prange`` variant of a
  kernel for a large batch by measuring both (env core and policies).
* :func:`default_backend`: the backend used when none is passed
  (``FormationCore(backend=None)``, ``controllers.make(..., backend=None)``):
  ``$RISE_FORMATION_BACKEND`` if set (``numba`` or ``numpy``; any other value
  is an error naming the variable), else ``numba`` when it imports, else
  ``numpy``.
* :func:`configure_threading` and :func:`run_variant`: which numba threading
  layer runs the ``prange`` kernels, and why. Two habits of users must both
  survive: ``fork()`` after a parallel call (``multiprocessing``'s ``fork``
  start method, SB3's ``SubprocVecEnv``) and several Python threads stepping
  their own batches at once (Ray actors with threaded calls, dashboards,
  data-loader threads). numba has three layers:

  ========== ============ ====================== ====================================
  layer      fork-safe    thread-safe            comes from
  ========== ============ ====================== ====================================
  workqueue  yes          no: aborts the process numba itself (always present)
  ``tbb``    yes          yes                    the optional ``tbb`` wheel
  ``omp``    no (GNU)     yes                    the system's OpenMP runtime
  ========== ============ ====================== ====================================

  GNU OpenMP kills a ``fork()``-ed child that runs a parallel region after the
  parent has (``Terminating: fork() called from a process already using GNU
  OpenMP``); ``workqueue`` aborts the whole process (SIGABRT, ``Concurrent
  access has been detected``) when two threads enter parallel regions at once.

  What runs: on Linux this module asks numba for ``workqueue``, elsewhere for
  its ``"forksafe"`` choice (``tbb`` if installed, else a fork-safe ``omp``,
  else ``workqueue``); a ``$NUMBA_THREADING_LAYER`` set by the user is
  respected as given (e.g. ``tbb`` after ``pip install tbb``, numba needs
  ``tbb >= 2021.6``). ``workqueue`` is made thread-safe for this package by
  :func:`run_variant`: while one thread runs a ``prange`` kernel of this
  package (env core or policy), another thread that asks for one runs the
  *serial* variant instead (same results bit for bit; no waiting, no abort).
  Why not ``tbb`` by default: measured side by side
  (``python benchmarks/threading_layers.py``, on 2 cores), one thread stepping
  1024 or 4096 environments is as fast under either layer, and two threads
  stepping 128 environments each are faster with the guard than under ``tbb``
  (which runs both threads' parallel regions on the same cores at once); the
  guard itself costs well under a microsecond per call and is skipped once the
  layer is known to be thread-safe (``tbb``,
  ``omp``), and the package needs no extra binary dependency.
  Caveat: the guard covers this package's kernels only; a program that runs
  its *own* numba ``parallel=True`` functions in several threads at once needs
  ``NUMBA_THREADING_LAYER=tbb`` for those.

  With any of these layers, all ``multiprocessing`` start methods work after
  the parallel kernel has run in the parent: ``fork`` (not with GNU ``omp``),
  ``forkserver`` and ``spawn`` (``tests/test_processes.py``,
  ``tests/test_threads.py``).
"""

from __future__ import annotations

import os
import threading

__all__ = ["BACKENDS", "BACKEND_ENV_VAR", "HAVE_NUMBA", "default_backend", "check_backend", "resolve_backend",
           "VariantTuner", "configure_threading", "default_layer_request", "threading_layer_request",
           "active_threading_layer",
           "THREADSAFE_LAYERS", "run_variant"]

#: simulation / policy backends.
BACKENDS = ("numba", "numpy")
#: environment variable that picks the default backend.
BACKEND_ENV_VAR = "RISE_FORMATION_BACKEND"

try:
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - numba is a core dependency
    numba = None
    HAVE_NUMBA = False


def check_backend(backend: str, what: str = "backend") -> str:
    """``backend`` if it is one of :data:`BACKENDS` and usable here, else a ``ValueError`` naming ``what``."""
    if backend not in BACKENDS:
        raise ValueError(f"{what}: one of {list(BACKENDS)}, got {backend!r}")
    if backend == "numba" and not HAVE_NUMBA:
        raise ValueError(f"{what}: 'numba' needs the numba package (pip install numba), or use 'numpy'")
    return backend


def default_backend() -> str:
    """``$RISE_FORMATION_BACKEND`` if set (checked), else ``"numba"`` when numba imports, else ``"numpy"``."""
    env = os.environ.get(BACKEND_ENV_VAR)
    if env:
        return check_backend(env, f"${BACKEND_ENV_VAR} (environment variable)")
    return "numba" if HAVE_NUMBA else "numpy"


def resolve_backend(backend: str | None, what: str = "backend") -> str:
    """The backend to use: :func:`default_backend` for ``None``, else ``backend`` checked
    (:func:`check_backend`; a ``ValueError`` naming ``what``)."""
    return default_backend() if backend is None else check_backend(backend, what)


class VariantTuner:
    """Picks the serial or the ``prange`` variant of a kernel for a large batch by measuring both.

    Both give bit-identical results; which is faster depends on the batch and
    on how busy the machine's cores are (on a shared machine a parallel step
    waits for its slowest thread). Each variant's time per call is tracked as
    a moving average; the other one is re-measured every ``probe_every`` calls.
    """

    def __init__(self, probe_every: int = 64):
        self.probe_every = probe_every
        self.avg: dict[bool, float | None] = {False: None, True: None}
        self.seen = {False: 0, True: 0}
        self.calls = 0

    def choose(self) -> bool:
        """``True``: run the parallel variant this call."""
        self.calls += 1
        c = self.calls
        if c <= 6:  # alternate serial / parallel to start with
            return c % 2 == 0
        for variant in (True, False):  # not measured yet (e.g. the parallel one was busy in another thread)
            if self.avg[variant] is None:
                return variant
        best = self.avg[True] <= self.avg[False]
        return (not best) if c % self.probe_every == 0 else best

    def record(self, variant: bool, seconds: float) -> None:
        """Time of one call of ``variant`` (the first call of each is ignored: compilation, cold caches)."""
        self.seen[variant] += 1
        if self.seen[variant] == 1:
            return
        a = self.avg[variant]
        self.avg[variant] = seconds if a is None else 0.75 * a + 0.25 * seconds


def default_layer_request() -> str:
    """The threading layer this package asks numba for when the user set none: ``"workqueue"`` on
    Linux (made thread-safe by :func:`run_variant`), else ``"forksafe"`` (module docstring)."""
    import sys

    return "workqueue" if sys.platform.startswith("linux") else "forksafe"


def threading_layer_request() -> str | None:
    """The threading layer requested from numba: ``$NUMBA_THREADING_LAYER`` if the user set it, else
    :func:`default_layer_request`; ``None`` without numba."""
    if not HAVE_NUMBA:
        return None
    return os.environ.get("NUMBA_THREADING_LAYER") or default_layer_request()


def configure_threading() -> None:
    """Ask numba for :func:`default_layer_request` (see the module docstring). Takes effect if no
    parallel region has run yet in this process; ``$NUMBA_THREADING_LAYER`` wins."""
    if HAVE_NUMBA and not os.environ.get("NUMBA_THREADING_LAYER"):
        numba.config.THREADING_LAYER = default_layer_request()


#: numba threading layers that several Python threads may enter at once.
THREADSAFE_LAYERS = ("tbb", "omp")
_parallel_lock = threading.Lock()
_layer_threadsafe: bool | None = None  # known once a parallel region has run (True: tbb / omp)


def active_threading_layer() -> str | None:
    """The numba threading layer of this process (``"tbb"``, ``"omp"``, ``"workqueue"``), or ``None``
    before the first parallel region has run (numba picks it then) or without numba."""
    if not HAVE_NUMBA:
        return None
    try:
        return numba.threading_layer()
    except ValueError:  # no parallel region yet
        return None


def run_variant(parallel: bool, parallel_fn, serial_fn, *args) -> bool:
    """``parallel_fn(*args)`` if ``parallel`` and no other thread is inside a parallel kernel of this
    package under a layer that is not thread-safe, else ``serial_fn(*args)``. Both variants give the
    same results bit for bit. Returns whether the parallel variant ran.

    Under ``tbb`` / ``omp`` (known once the first parallel region has run) this is a direct call;
    under ``workqueue`` (or before the layer is known) a non-blocking lock admits one thread at a
    time to the parallel kernels and the others run the serial variant instead of aborting the
    process (module docstring).
    """
    global _layer_threadsafe
    if not parallel:
        serial_fn(*args)
        return False
    if _layer_threadsafe:
        parallel_fn(*args)
        return True
    if not _parallel_lock.acquire(blocking=False):
        serial_fn(*args)
        return False
    try:
        parallel_fn(*args)
    finally:
        _parallel_lock.release()
    if _layer_threadsafe is None:
        layer = active_threading_layer()
        if layer is not None:
            _layer_threadsafe = layer in THREADSAFE_LAYERS
    return True


def _reset_after_fork() -> None:
    """A child forked while another thread held the guard starts with it free (that thread is gone)."""
    global _parallel_lock
    _parallel_lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_reset_after_fork)

configure_threading()
