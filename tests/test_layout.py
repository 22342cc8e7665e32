"""The package layout: subpackages by layer, the old flat import paths as warning aliases for one release.

Every old path of ``rise_formation_env._moved.MOVED`` must import (with a
``DeprecationWarning`` naming the new path) as *the same module object* as its
new path, so private names, monkeypatching and old pickles keep working; no
module of the package (nor baselines/, benchmarks/, tests/) may import an old
path, and the public API must not warn.
"""

from __future__ import annotations

import ast
import importlib
import os
import pickle
import subprocess
import sys
import textwrap
import warnings

import pytest

import rise_formation_env
from rise_formation_env._moved import MOVED

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "rise_formation_env")
OPTIONAL = {"rise_formation_env.envs.torchrl_env": "tensordict", "rise_formation_env.envs.benchmarl_task": "benchmarl"}


def _forget(monkeypatch, old: str) -> None:
    """Make ``old`` importable afresh (as if this process had never imported it)."""
    monkeypatch.delitem(sys.modules, old, raising=False)
    parent, _, child = old.rpartition(".")
    if child in vars(sys.modules[parent]):
        monkeypatch.delattr(sys.modules[parent], child)


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_path_warns_and_is_the_new_module(monkeypatch, old):
    new = MOVED[old]
    if new in OPTIONAL:
        pytest.importorskip(OPTIONAL[new])
    new_module = importlib.import_module(new)
    _forget(monkeypatch, old)
    with pytest.warns(DeprecationWarning, match=rf"^{old} moved to {new}; the old path is removed in the next release$"):
        old_module = importlib.import_module(old)
    assert old_module is new_module
    assert sys.modules[old] is new_module
    assert new_module.__name__ == new and new_module.__spec__.name == new  # the new module's identity is untouched
    assert not os.path.exists(os.path.join(ROOT, *old.split(".")) + ".py")  # no file at the old path


def test_from_import_and_attribute_of_old_paths(monkeypatch):
    from rise_formation_env.controllers import sample_kernel
    from rise_formation_env.sim import core

    for old in ("rise_formation_env.core", "rise_formation_env.controllers.kernels"):
        _forget(monkeypatch, old)
    with pytest.warns(DeprecationWarning, match="rise_formation_env.core moved to rise_formation_env.sim.core"):
        from rise_formation_env import core as old_core
    with pytest.warns(DeprecationWarning, match="controllers.kernels moved to rise_formation_env.controllers.sample"):
        from rise_formation_env.controllers import kernels as old_kernels
    assert old_core is core and old_kernels is sample_kernel
    _forget(monkeypatch, "rise_formation_env.rendering")
    with pytest.warns(DeprecationWarning, match="rendering moved to rise_formation_env.report.rendering"):
        assert rise_formation_env.rendering is importlib.import_module("rise_formation_env.report.rendering")
    with pytest.raises(AttributeError, match="no attribute 'no_such_module'"):
        rise_formation_env.no_such_module  # noqa: B018


def test_private_names_monkeypatching_and_old_pickles(monkeypatch):
    from rise_formation_env.sim import config

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        old = importlib.import_module("rise_formation_env.config")
    monkeypatch.setattr(old, "load_scenario", "patched")
    assert config.load_scenario == "patched"  # a patch through the old path reaches the new module
    monkeypatch.undo()
    assert callable(config.load_scenario)
    data = pickle.dumps(config.load_scenario, protocol=0)  # text protocol: module path in plain bytes
    assert b"rise_formation_env.sim.config\n" in data
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        assert pickle.loads(data.replace(b"rise_formation_env.sim.config\n", b"rise_formation_env.config\n")) \
            is config.load_scenario


def _py_files(*folders):
    for folder in folders:
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
            dirnames[:] = [d for d in dirnames if d not in ("__pycache__", "configs", "models")]
            for f in filenames:
                if f.endswith(".py"):
                    yield os.path.join(dirpath, f)


def _imported_modules(path):
    """Absolute module names imported by ``path`` (relative imports resolved; module-level and lazy)."""
    rel = os.path.relpath(path, ROOT)
    parts = rel[:-3].split(os.sep)
    package = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    with open(path, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            yield node.lineno, module
            for a in node.names:
                yield node.lineno, f"{module}.{a.name}"


def test_nothing_imports_an_old_path():
    offenders = []
    for path in _py_files("rise_formation_env", "baselines", "benchmarks", "tests"):
        if os.path.samefile(path, __file__):
            continue
        for line, module in _imported_modules(path):
            if module in MOVED:
                offenders.append(f"{os.path.relpath(path, ROOT)}:{line}: {module} (now {MOVED[module]})")
    assert not offenders, "imports of old module paths:\n" + "\n".join(offenders)


def test_every_module_imports_without_touching_an_old_path():
    """In a fresh process, with DeprecationWarning as an error: every module and the public API."""
    code = textwrap.dedent("""
        import importlib, pkgutil, sys, warnings
        # our own old-path warnings are errors; third-party deprecations (TorchRL's, say) are not ours
        warnings.filterwarnings("error", message=r".* moved to rise_formation_env\\.", category=DeprecationWarning)
        import rise_formation_env as rfe
        from rise_formation_env._moved import MOVED
        for m in pkgutil.walk_packages(rfe.__path__, "rise_formation_env."):
            if m.name.startswith("rise_formation_env.configs"):
                continue
            try:
                importlib.import_module(m.name)
            except ImportError as exc:
                if "pip install" not in str(exc):  # an optional extra that is not installed names itself
                    raise
        import gymnasium
        env = rfe.parallel_env("paper_scenario1"); env.reset(seed=0)
        rfe.vector.make("paper_scenario1", num_envs=2).reset(seed=0)
        rfe.make_single_agent_env("rl_followers", agent="F1").reset(seed=0)
        gymnasium.make(rfe.SINGLE_AGENT_ENV_ID, scenario="rl_followers", agent="F1").reset(seed=0)
        rfe.controllers.make("nn_rise", env)
        assert callable(rfe.evaluate) and rfe.metrics.__name__ == "rise_formation_env.bench.metrics"
        from rise_formation_env import vector, controllers, metrics, evaluation  # the public names, no warning
        import rise_formation_env.cli
        print(sorted(k for k in sys.modules if k in MOVED))
    """)
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_layers_point_down():
    """A subpackage imports only from the layers below it (lazy imports included), without exceptions:
    the faces draw with ``envs/frame_renderer.py``, and ``sim.config`` checks controller sections
    through the check the package registers (``sim.config.register_controller_check``)."""
    order = ["sim", "controllers", "envs", "learning", "bench", "report"]
    known: set = set()
    found = set()
    for path in _py_files("rise_formation_env"):
        rel = os.path.relpath(path, PKG).split(os.sep)
        if len(rel) < 2 or rel[0] not in order:
            continue
        for _, module in _imported_modules(path):
            parts = module.split(".")
            if parts[0] != "rise_formation_env" or len(parts) < 2 or parts[1] not in order:
                continue
            if order.index(parts[1]) > order.index(rel[0]):
                target = ".".join(parts[1:3]) if parts[1] == "report" else parts[1]
                found.add((rel[0], target))
    assert found <= known, f"imports up the layers: {sorted(found - known)}"


def test_moved_table_matches_the_tree():
    for old, new in MOVED.items():
        assert new.startswith("rise_formation_env.") and old.startswith("rise_formation_env.")
        assert os.path.isfile(os.path.join(ROOT, *new.split(".")) + ".py"), new
    top = sorted(f for f in os.listdir(PKG) if f.endswith(".py"))
    assert top == ["__init__.py", "_moved.py", "_provenance.py", "_version.py", "cli.py"]
