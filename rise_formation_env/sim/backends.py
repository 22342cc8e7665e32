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
* :func:`configure_threading`: large batches run numba ``prange`` loops. GNU
  OpenMP (numba's ``omp`` layer, its first choice on Linux when ``tbb`` is
  absent) kills a ``fork()``-ed child that runs a parallel region after the
  parent has (``Terminating: fork() called from a process already using GNU
  OpenMP, this is unsafe``). At import this module therefore asks numba for its
  ``"forksafe"`` threading layer (``tbb`` if installed, else ``workqueue`` on
  Linux; a fork-safe ``omp`` elsewhere), unless the user chose one with
  ``$NUMBA_THREADING_LAYER`` (respected as given). With it, every
  ``multiprocessing`` start method works after the parallel kernel has run in
  the parent: ``fork``, ``forkserver`` and ``spawn`` (``SubprocVecEnv``
  included; ``tests/test_processes.py``). ``forkserver`` and ``spawn`` never
  inherit threads and work with any layer. Caveat of ``workqueue``: it is not
  thread-safe -- do not step large batches (>= 64 environments, or >= 256
  policy robots) from several Python threads of one process at once; set
  ``NUMBA_THREADING_LAYER=tbb`` (``pip install tbb``) or ``omp`` (then avoid
  ``fork``) for that.
"""

from __future__ import annotations

import os

__all__ = ["BACKENDS", "BACKEND_ENV_VAR", "HAVE_NUMBA", "default_backend", "check_backend", "resolve_backend",
           "VariantTuner", "configure_threading", "threading_layer_request"]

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
        best = self.avg[True] <= self.avg[False]
        return (not best) if c % self.probe_every == 0 else best

    def record(self, variant: bool, seconds: float) -> None:
        """Time of one call of ``variant`` (the first call of each is ignored: compilation, cold caches)."""
        self.seen[variant] += 1
        if self.seen[variant] == 1:
            return
        a = self.avg[variant]
        self.avg[variant] = seconds if a is None else 0.75 * a + 0.25 * seconds


def threading_layer_request() -> str | None:
    """The threading layer requested from numba: ``$NUMBA_THREADING_LAYER`` if the user set it, else
    ``"forksafe"`` (``None`` without numba)."""
    if not HAVE_NUMBA:
        return None
    return os.environ.get("NUMBA_THREADING_LAYER") or "forksafe"


def configure_threading() -> None:
    """Ask numba for a fork-safe threading layer (see the module docstring). Takes effect if no
    parallel region has run yet in this process; ``$NUMBA_THREADING_LAYER`` wins."""
    if HAVE_NUMBA and not os.environ.get("NUMBA_THREADING_LAYER"):
        numba.config.THREADING_LAYER = "forksafe"


configure_threading()
