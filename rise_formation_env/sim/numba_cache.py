"""Where the compiled numba kernels are cached, and messages while numba compiles.

Every ``cache=True`` kernel of this package is declared with :func:`cached_njit`,
which makes numba write its cache (``.nbi`` index and ``.nbc`` object files)
into :func:`cache_dir`, never next to the package's sources: an installed
package is never written to (a cache left in ``site-packages`` outlives
``pip uninstall`` and is then imported as a namespace package ahead of a later
install).

The folder is, in this order:

1. ``$NUMBA_CACHE_DIR`` if set (numba's own setting; also honoured when set
   after numba was imported);
2. ``numba.config.CACHE_DIR`` if a program or a ``.numba_config.yaml`` set it;
3. the per-user cache folder ``rise-formation-env/numba`` under
   ``$XDG_CACHE_HOME`` (default ``~/.cache``; ``~/Library/Caches`` on macOS,
   ``%LOCALAPPDATA%`` on Windows);
4. if that folder cannot be created or written: a per-user folder under the
   system temporary directory; if none is writable, the kernels are compiled
   without a disk cache.

How it works: numba picks a function's cache folder once, when the function
is decorated with ``cache=True`` (its ``UserProvidedCacheLocator`` reads
``numba.config.CACHE_DIR`` at that moment). :func:`cached_njit` sets
``numba.config.CACHE_DIR`` for the decoration of our own kernels only and
restores it afterwards, so it works whether numba was imported before this
package or not, and it does not change where other programs' numba
functions are cached. Inside the folder numba keeps one sub-folder per
source folder (named after it plus a hash of its path), so several installs
or checkouts do not collide.

:func:`reporting_compilation` reports numba compilations as they happen
(``compiling numba kernels ...``), for the progress messages of the
``rise-formation`` command.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
from typing import Callable, Iterator

__all__ = ["cache_dir", "cached_njit", "reporting_compilation"]

_APP = "rise-formation-env"


def _user_cache_root() -> str:
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or os.path.join(os.path.expanduser("~"), "AppData", "Local")
        return os.path.join(base, _APP, "Cache")
    if sys.platform == "darwin":
        return os.path.join(os.path.expanduser("~"), "Library", "Caches", _APP)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, _APP)


def _writable(path: str) -> bool:
    try:
        os.makedirs(path, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return True
    except OSError:
        return False


def cache_dir() -> str | None:
    """The folder numba caches this package's kernels in (see the module docstring); ``None``: no disk cache."""
    env = os.environ.get("NUMBA_CACHE_DIR", "")
    if env:
        return env
    try:
        from numba.core import config

        if config.CACHE_DIR:
            return str(config.CACHE_DIR)
    except ImportError:  # pragma: no cover
        pass
    for path in (os.path.join(_user_cache_root(), "numba"),
                 os.path.join(tempfile.gettempdir(), f"{_APP}-{_user_tag()}", "numba")):
        if _writable(path):
            return path
    return None  # pragma: no cover


def _user_tag() -> str:
    try:
        return str(os.getuid())
    except AttributeError:  # pragma: no cover  (Windows)
        return os.environ.get("USERNAME", "user")


def _sources_stamp(modules) -> tuple:
    """``(file name, mtime, size)`` of each module's source (what numba's own cache stamp holds for one file)."""
    out = []
    for m in modules:
        path = getattr(m, "__file__", None) or str(m)
        try:
            st = os.stat(path)
        except OSError:  # pragma: no cover
            continue
        out.append((os.path.basename(path), st.st_mtime, st.st_size))
    return tuple(out)


def cached_njit(depends: tuple = (), **options) -> Callable:
    """``numba.njit(cache=True, **options)`` with the cache in :func:`cache_dir` (never inside the package).

    Usable as ``@cached_njit(nogil=True)`` or ``cached_njit(parallel=True)(fn)``.

    ``depends``: modules (or source paths) whose functions the kernel compiles
    in (``register_jitable`` equations, ``overload`` helpers). numba keys a
    cached kernel on its own source file only; with ``depends`` the cache
    entry is also invalidated when one of those sources changes.
    """
    from numba import njit
    from numba.core import config

    def decorate(fn):
        folder = cache_dir()
        if folder is None:  # pragma: no cover
            return njit(cache=False, **options)(fn)
        old = config.CACHE_DIR
        config.CACHE_DIR = folder
        try:
            disp = njit(cache=True, **options)(fn)
        finally:
            config.CACHE_DIR = old
        if depends:
            cache_file = getattr(getattr(disp, "_cache", None), "_cache_file", None)
            if cache_file is not None and hasattr(cache_file, "_source_stamp"):
                cache_file._source_stamp = (cache_file._source_stamp, _sources_stamp(depends))
        return disp

    return decorate


class _CompileListener:
    """Calls ``say`` when numba starts compiling (outermost compilation only) and when it is done."""

    def __init__(self, say: Callable[[str], None]):
        self.say = say
        self.depth = 0
        self.t0 = 0.0
        self.seconds = 0.0
        self.count = 0

    def on_start(self, event) -> None:
        if self.depth == 0:
            self.t0 = time.perf_counter()
            name = getattr(getattr(event.data.get("dispatcher"), "py_func", None), "__qualname__", "?") \
                if isinstance(event.data, dict) else "?"
            folder = cache_dir()
            self.say(f"compiling numba kernels ({name} ...; first run after an install or a source change; "
                     f"cached in {folder if folder else 'no disk cache'})")
        self.depth += 1

    def on_end(self, event) -> None:
        self.depth -= 1
        if self.depth == 0:
            dt = time.perf_counter() - self.t0
            self.seconds += dt
            self.count += 1
            self.say(f"compiled in {dt:.1f} s")


@contextlib.contextmanager
def reporting_compilation(say: Callable[[str], None] | None) -> Iterator[_CompileListener | None]:
    """While active, ``say("compiling numba kernels ...")`` when numba compiles and ``say("compiled in X s")``.

    Kernels loaded from the disk cache are not compilations and say nothing.
    The yielded object's ``seconds`` is the total compile time in the block.
    """
    if say is None:
        yield None
        return
    try:
        from numba.core import event as ev
    except ImportError:  # pragma: no cover
        yield None
        return
    listener = _CompileListener(say)

    class _Adapter(ev.Listener):
        def on_start(self, event):
            listener.on_start(event)

        def on_end(self, event):
            listener.on_end(event)

    with ev.install_listener("numba:compile", _Adapter()):
        yield listener
