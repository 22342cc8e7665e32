"""Provenance of results: package version, source commit and a fingerprint of the physics.

Every report and JSON the package and its scripts write carries
:func:`provenance` (``version``, ``commit``); the reproduction report also
carries :func:`physics_fingerprint`.

``commit``
    Recorded at build time: ``pip install .`` from a git checkout runs the
    ``build_py`` hook of ``setup.py``, which writes the checkout's ``HEAD``
    (and whether it had uncommitted changes to tracked files) into
    ``rise_formation_env/_build_info.py`` of the built wheel only, never into
    the source tree. An editable install or a source checkout has no
    ``_build_info``: the commit is then read from git at run time, so it follows
    the working tree. ``"unknown"`` when neither is available (e.g. a build
    from an sdist without git).

``physics_fingerprint``
    sha256 (first 16 hex digits) over what decides the simulated
    trajectories and the reported numbers for given seeds:

    * the plant, sensing, RNG and the env core (``sim/``): ``dynamics.py``
      (eqs. 2-3), ``formation.py`` (eqs. 1, 5-8), ``reference.py`` (eq. 4),
      ``obstacles.py``, ``rng.py`` (random streams), ``outcomes.py`` (rewards,
      divergence codes), ``core.py`` (composition,
      noise, observation, divergence), ``step_kernel.py`` (the fused numba step),
      ``config.py`` (defaults, aliases and validation of every field),
      ``elementwise.py`` (the scalar/array helpers of every equation and
      law), ``layouts.py`` (packed layouts),
      ``knn_sensing.py`` (``k_nearest``);
    * the laws: ``controllers/laws.py``, ``controllers/policies.py``,
      ``controllers/sample_kernel.py``, ``controllers/safety.py`` (the CBF
      filter), and ``bench/rollout.py`` (fused rollouts);
    * the metrics of Table II: ``bench/metrics.py``;
    * the resolved scenarios the report runs (:data:`FINGERPRINT_SCENARIOS`,
      after ``base:`` merging and defaults, as canonical JSON).

    Left out on purpose: the faces and loops (``envs/``,
    ``bench/evaluation.py``; that they give the same trajectories is
    checked by the determinism tests), and the report and figures
    (``report/``), which change no number. Docstrings,
    comments, blank lines and trailing spaces are dropped before hashing, so
    documentation edits do not change the fingerprint; a code change does.
    ``tests/test_provenance.py`` compares the fingerprint recorded in the
    committed ``docs/reproduction.md`` with the current one.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import io
import json
import os
import subprocess
import tokenize
from typing import Any

from ._version import __version__

__all__ = ["FINGERPRINT_MODULES", "FINGERPRINT_SCENARIOS", "commit", "physics_fingerprint", "provenance",
           "__version__"]

#: Package modules hashed by :func:`physics_fingerprint` (paths relative to the package).
FINGERPRINT_MODULES = (
    "sim/dynamics.py", "sim/formation.py", "sim/reference.py", "sim/obstacles.py", "sim/rng.py", "sim/core.py",
    "sim/step_kernel.py", "sim/config.py", "sim/elementwise.py", "sim/layouts.py", "sim/outcomes.py",
    "sim/knn_sensing.py", "controllers/laws.py", "controllers/policies.py", "controllers/sample_kernel.py",
    "controllers/safety.py", "bench/rollout.py", "bench/metrics.py",
)
#: Scenarios (resolved) hashed by :func:`physics_fingerprint`: the ones ``rise-formation reproduce`` runs.
FINGERPRINT_SCENARIOS = ("paper_scenario1", "paper_scenario1_ideal", "paper_scenario2")

_HERE = os.path.dirname(os.path.abspath(__file__))


def _git(*args: str) -> str | None:
    try:
        r = subprocess.run(["git", *args], cwd=_HERE, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def _runtime_commit() -> str | None:
    """``HEAD`` of the git work tree the package sources live in (editable install / checkout), else ``None``."""
    top = _git("rev-parse", "--show-toplevel")
    if not top or not os.path.isfile(os.path.join(top, "rise_formation_env", "__init__.py")) or \
            os.path.realpath(os.path.join(top, "rise_formation_env")) != os.path.realpath(_HERE):
        return None  # not this package's checkout (e.g. a site-packages inside some other repository)
    head = _git("rev-parse", "HEAD")
    if not head:
        return None
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return head[:12] + (" (with uncommitted changes)" if dirty else "")


@functools.lru_cache(maxsize=1)
def commit() -> str:
    """Source commit: recorded at build time, or read from git for a checkout (see the module docstring).

    Read once per process.
    """
    try:
        from . import _build_info  # written into built wheels by setup.py

        return _build_info.COMMIT[:12] + (" (with uncommitted changes)" if _build_info.DIRTY else "")
    except ImportError:
        pass
    return _runtime_commit() or "unknown"


def provenance() -> dict[str, str]:
    """``{"version": ..., "commit": ...}`` of the running package (put into every report and JSON)."""
    return {"version": __version__, "commit": commit()}


def _code_only(text: str) -> str:
    """Python source without docstrings, comments, blank lines and trailing spaces."""
    tree = ast.parse(text)
    drop: set[int] = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body:
            first = body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and \
                    isinstance(first.value.value, str):
                drop.update(range(first.lineno, first.end_lineno + 1))
    cut: dict[int, int] = {}
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            cut[tok.start[0]] = tok.start[1]
    out = []
    for i, line in enumerate(text.splitlines(), start=1):
        if i in drop:
            continue
        line = line[:cut[i]] if i in cut else line
        line = line.rstrip()
        if line:
            out.append(line)
    return "\n".join(out)


def physics_fingerprint(package_dir: str | None = None) -> str:
    """sha256 (16 hex digits) of the physics, laws, RNG, metrics and scenarios (see the module docstring).

    Args:
        package_dir: read the modules from this copy of the package folder
            (default: the running package); the scenarios are always the running package's.
    """
    root = _HERE if package_dir is None else os.fspath(package_dir)
    h = hashlib.sha256()
    for rel in FINGERPRINT_MODULES:
        with open(os.path.join(root, *rel.split("/")), encoding="utf-8") as fh:
            code = _code_only(fh.read())
        h.update(f"{rel}\0{code}\0".encode())
    h.update(_scenarios_text().encode())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _scenarios_text() -> str:
    """The resolved :data:`FINGERPRINT_SCENARIOS` as canonical JSON (read once per process)."""
    from .sim.config import load_scenario, to_dict

    parts = []
    for name in FINGERPRINT_SCENARIOS:
        cfg: Any = to_dict(load_scenario(name))
        parts.append(f"{name}\0{json.dumps(cfg, sort_keys=True, default=str)}\0")
    return "".join(parts)
