"""Modules meet at public seams: no private name is reached across modules, no import cycle.

Read from the source (AST), so that lazy imports inside functions count as much as
module-level ones:

* no ``from .x import _y`` / ``from rise_formation_env.x import _y`` and no
  ``mod._y`` on a module of the package, in ``rise_formation_env/`` and
  ``baselines/`` (private *modules* such as ``_provenance`` are the package's own
  files, not names reached inside another module);
* the import graph of the package has no cycle;
* nothing below the top level imports the top (``cli``, the package's ``__init__``);
  the layer order itself is ``tests/test_layout.py::test_layers_point_down``.
"""

from __future__ import annotations

import ast
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = "rise_formation_env"
#: modules that exist only in a built wheel (written by setup.py)
GENERATED = {f"{PKG}._build_info"}


def _files(*folders: str):
    for folder in folders:
        for dirpath, dirnames, filenames in os.walk(os.path.join(ROOT, folder)):
            dirnames[:] = sorted(d for d in dirnames if d not in ("__pycache__", "configs", "models"))
            for f in sorted(filenames):
                if f.endswith(".py"):
                    yield os.path.join(dirpath, f)


def _module_name(path: str) -> str:
    parts = os.path.relpath(path, ROOT)[:-3].split(os.sep)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in _files(PKG, "baselines")} | dict.fromkeys(GENERATED, None)


def _is_module(name: str) -> bool:
    return name in MODULES


def _resolve(path: str, node: ast.ImportFrom) -> str:
    """The absolute module of ``from ... import`` in ``path``."""
    if not node.level:
        return node.module or ""
    name = _module_name(path).split(".")
    package = name if path.endswith("__init__.py") else name[:-1]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: str):
    """``(line, imported module)`` of every import in ``path`` (module level and inside functions);
    ``from m import n`` imports ``m.n`` when that is a module, else ``m``."""
    with open(path, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            module = _resolve(path, node)
            for a in node.names:
                sub = f"{module}.{a.name}"
                yield node.lineno, sub if _is_module(sub) else module


def _ours(module: str) -> bool:
    return module == PKG or module.startswith(PKG + ".") or module.startswith("baselines")


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def _reaches(path: str) -> list[str]:
    """Private names of other modules of the package that ``path`` imports or reads as ``mod._y``."""
    with open(path, encoding="utf-8") as fh:
        tree = ast.parse(fh.read(), path)
    rel = os.path.relpath(path, ROOT)
    found, aliases = [], set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if _ours(a.name):
                    aliases.add(a.asname or a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            module = _resolve(path, node)
            if not _ours(module):
                continue
            for a in node.names:
                if _is_module(f"{module}.{a.name}"):
                    aliases.add(a.asname or a.name)
                elif _private(a.name):
                    found.append(f"{rel}:{node.lineno}: from {module} import {a.name}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and _private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):  # rise_formation_env.sim.core._x
                base = base.value
            if isinstance(base, ast.Name) and base.id in aliases and not _is_module(ast.unparse(node)):
                found.append(f"{rel}:{node.lineno}: {ast.unparse(node)}")
    return found


def test_scan_sees_a_reach(tmp_path):
    """The scan itself: a planted private import and a module-attribute reach are found."""
    bad = os.path.join(ROOT, PKG, "bench", "_seams_probe.py")
    assert not os.path.exists(bad)
    try:
        with open(bad, "w", encoding="utf-8") as fh:
            fh.write("from .sweep import _call\nfrom ..sim import core\n\n\ndef f(c):\n"
                     "    from ..report.rendering import _VIDEO_EXTRA\n    return core._FR_FINITE, c._x\n")
        got = _reaches(bad)
    finally:
        os.remove(bad)
    assert [g.split(": ", 1)[1] for g in got] == [
        "from rise_formation_env.bench.sweep import _call",
        "from rise_formation_env.report.rendering import _VIDEO_EXTRA",
        "core._FR_FINITE",
    ]


def test_no_private_names_reached_across_modules():
    offenders = [line for p in _files(PKG, "baselines") if not p.endswith("_moved.py") for line in _reaches(p)]
    assert not offenders, "private names of other modules:\n" + "\n".join(offenders)


def _graph() -> dict[str, dict[str, int]]:
    graph: dict[str, dict[str, int]] = {}
    for name, path in MODULES.items():
        if path is None or not name.startswith(PKG):
            continue
        edges = graph.setdefault(name, {})
        for line, module in _imports(path):
            if module in MODULES and module != name:
                edges.setdefault(module, line)
    return graph


def _cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(graph.get(root, ())))]
        index[root] = low[root] = counter[0]
        counter[0] += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(graph.get(w, ()))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))
    return out


def test_cycle_finder_finds_a_lazy_cycle():
    g = {"a": {"b": 1}, "b": {"c": 3}, "c": {"a": 9}, "d": {"a": 2}}
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles({"a": {"b": 1}, "b": {}}) == []


def test_no_import_cycles_lazy_ones_included():
    graph = _graph()
    assert f"{PKG}.sim.core" in graph and f"{PKG}.sim.config" in graph[f"{PKG}.sim.core"]
    cycles = _cycles(graph)
    described = ["; ".join(f"{a}:{graph[a][b]} -> {b}" for a in c for b in graph[a] if b in c) for c in cycles]
    assert not cycles, "import cycles:\n" + "\n".join(described)


@pytest.mark.parametrize("layer", ["sim", "controllers", "envs", "learning", "bench", "report"])
def test_no_layer_imports_the_top(layer):
    top = {PKG, f"{PKG}.cli"}
    offenders = [f"{os.path.relpath(p, ROOT)}:{line}: {m}" for p in _files(os.path.join(PKG, layer))
                 for line, m in _imports(p) if m in top]
    assert not offenders, "imports of the top level (cli, the package's __init__):\n" + "\n".join(offenders)


def test_controller_sections_go_through_the_registered_check(monkeypatch):
    """``sim.config`` does not import the controllers: the check the package registers validates them."""
    from rise_formation_env.sim import config

    seen = []
    monkeypatch.setattr(config, "_controller_check", [])
    config.register_controller_check(lambda name, variant, params: seen.append((name, variant, dict(params))))
    config.ControllerConfig("nn", "paper", {"k_s": 3.0})
    assert seen == [("nn", "paper", {"k_s": 3.0})]
    with pytest.raises(TypeError, match="register_controller_check: a callable"):
        config.register_controller_check("validate")


def test_a_fresh_process_checks_controller_sections_at_load():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from rise_formation_env.sim.config import ConfigError, load_scenario\n"
        "assert 'rise_formation_env.controllers' not in sys.modules\n"
        "try:\n"
        "    load_scenario('paper_scenario1', controller={'name': 'nn_risee'})\n"
        "except ConfigError as exc:\n"
        "    print(exc)\n"
    )
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("controller.name: unknown controller 'nn_risee' (did you mean 'nn_rise'?)")


def test_one_table_of_divergence_causes():
    """The compiled step's codes, the core's strings and the numeric infos' table all come from
    ``sim.outcomes.DIVERGENCE_CAUSES``; the strings carry the scenario's thresholds."""
    import rise_formation_env as rfe
    from rise_formation_env.sim import outcomes, step_kernel

    assert sorted(outcomes.DIVERGENCE_CAUSES) == [step_kernel.CAUSE_NONE, step_kernel.CAUSE_NONFINITE,
                                                 step_kernel.CAUSE_SPEED, step_kernel.CAUSE_OMEGA,
                                                 step_kernel.CAUSE_ERROR] == [0, 1, 2, 3, 4]
    env = rfe.parallel_env("paper_scenario1", termination={"max_speed": 7.5})
    names = list(env.core.cause_names)
    assert names == list(outcomes.cause_texts(env.config.termination))
    assert names[0] == "" and names[2] == "|v| > 7.5 m/s"
    assert [env.core.cause_name(c) for c in range(5)] == names
    assert [rfe.divergence_cause(c, env.config) for c in range(5)] == names
    assert rfe.DIVERGENCE_CAUSES == {c: what for c, (what, _) in outcomes.DIVERGENCE_CAUSES.items()}
