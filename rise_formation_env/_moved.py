"""The old import paths of the modules that moved into the subpackages, kept for one release.

The modules of the package used to sit in one flat folder; they now live in
subpackages by layer (``docs/ARCHITECTURE.md``). Every old path in
:data:`MOVED` still imports, through one import hook (:class:`MovedFinder`,
installed by the package's ``__init__``) rather than a file per old path:
importing ``rise_formation_env.core`` warns (``DeprecationWarning``) and gives
*the same module object* as ``rise_formation_env.sim.core`` (one entry in
``sys.modules`` under both names), so private names, monkeypatching and
pickles that name an old path keep working, and ``python -m`` an old path
runs the new module. No module of the package imports an old path
(``tests/test_layout.py``).
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from types import ModuleType

__all__ = ["MOVED", "MovedFinder", "install"]

#: old module path -> new module path (the old paths are removed in the next release)
MOVED: dict[str, str] = {
    "rise_formation_env.rng": "rise_formation_env.sim.rng",
    "rise_formation_env.elementwise": "rise_formation_env.sim.elementwise",
    "rise_formation_env.controllers.jitable": "rise_formation_env.sim.elementwise",
    "rise_formation_env.layouts": "rise_formation_env.sim.layouts",
    "rise_formation_env.dynamics": "rise_formation_env.sim.dynamics",
    "rise_formation_env.formation": "rise_formation_env.sim.formation",
    "rise_formation_env.reference": "rise_formation_env.sim.reference",
    "rise_formation_env.obstacles": "rise_formation_env.sim.obstacles",
    "rise_formation_env.sensing": "rise_formation_env.sim.knn_sensing",
    "rise_formation_env.randomization": "rise_formation_env.sim.randomization",
    "rise_formation_env.config": "rise_formation_env.sim.config",
    "rise_formation_env.backends": "rise_formation_env.sim.backends",
    "rise_formation_env.core": "rise_formation_env.sim.core",
    "rise_formation_env.kernels": "rise_formation_env.sim.step_kernel",
    "rise_formation_env._numba_cache": "rise_formation_env.sim.numba_cache",
    "rise_formation_env.environment": "rise_formation_env.envs.parallel_env",
    "rise_formation_env.vector": "rise_formation_env.envs.vector",
    "rise_formation_env.torchrl_env": "rise_formation_env.envs.torchrl_env",
    "rise_formation_env.benchmarl_task": "rise_formation_env.envs.benchmarl_task",
    "rise_formation_env.infos": "rise_formation_env.envs.infos",
    "rise_formation_env.numeric_infos": "rise_formation_env.envs.numeric_infos",
    "rise_formation_env.builtin_policy": "rise_formation_env.envs.builtin_policy",
    "rise_formation_env.controllers.kernels": "rise_formation_env.controllers.sample_kernel",
    "rise_formation_env.controllers.analysis": "rise_formation_env.report.stability",
    "rise_formation_env.features": "rise_formation_env.learning.features",
    "rise_formation_env.learned": "rise_formation_env.learning.model_folders",
    "rise_formation_env.residual": "rise_formation_env.learning.residual",
    "rise_formation_env.imitation": "rise_formation_env.learning.imitation",
    "rise_formation_env.training": "rise_formation_env.learning.sb3_wrappers",
    "rise_formation_env.benchmarl_policy": "rise_formation_env.learning.benchmarl_policy",
    "rise_formation_env.metrics": "rise_formation_env.bench.metrics",
    "rise_formation_env.evaluation": "rise_formation_env.bench.evaluation",
    "rise_formation_env.rollout": "rise_formation_env.bench.rollout",
    "rise_formation_env.sweep": "rise_formation_env.bench.sweep",
    "rise_formation_env.stress": "rise_formation_env.bench.stress",
    "rise_formation_env.tune": "rise_formation_env.bench.tune",
    "rise_formation_env.reproduction_plan": "rise_formation_env.report.reproduction_plan",
    "rise_formation_env.reproduction_figures": "rise_formation_env.report.reproduction_figures",
    "rise_formation_env.reproduction_report": "rise_formation_env.report.reproduction_report",
    "rise_formation_env.reproduce": "rise_formation_env.report.reproduce",
    "rise_formation_env.verdicts": "rise_formation_env.report.verdicts",
    "rise_formation_env.rendering": "rise_formation_env.report.rendering",
    "rise_formation_env.replay": "rise_formation_env.report.replay",
}


def _warn(old: str) -> None:
    # attribute the warning to the importing code: ``warnings`` itself skips the import machinery's
    # frozen frames; this module, importlib.import_module and the package's __getattr__ are counted here
    level, frame = 1, sys._getframe(0)
    while frame is not None:
        name = frame.f_code.co_filename
        if not ("importlib" in name and "_bootstrap" in name):
            if frame.f_globals.get("__name__") not in (__name__, __package__, "importlib"):
                break
            level += 1
        frame = frame.f_back
    warnings.warn(f"{old} moved to {MOVED[old]}; the old path is removed in the next release",
                  DeprecationWarning, stacklevel=level)


class MovedFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds the old paths of :data:`MOVED` and loads each as its new module (after a warning)."""

    def __init__(self) -> None:
        self._specs: dict[str, object] = {}  # new module's own __spec__ while the machinery overwrites it

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in MOVED:
            return None
        new = importlib.util.find_spec(MOVED[fullname])  # its file, for ``python -m OLD`` (sys.argv[0])
        return importlib.machinery.ModuleSpec(fullname, self, origin=new.origin if new is not None else None)

    def create_module(self, spec) -> ModuleType:
        _warn(spec.name)
        module = importlib.import_module(MOVED[spec.name])
        self._specs[spec.name] = module.__spec__  # the import machinery overwrites __spec__; exec_module restores it
        return module

    def exec_module(self, module: ModuleType) -> None:
        spec = self._specs.pop(getattr(module.__spec__, "name", ""), None)
        if spec is not None:
            module.__spec__ = spec

    def get_code(self, fullname):
        """For ``python -m OLD`` (runpy): the new module's code."""
        _warn(fullname)
        new = importlib.util.find_spec(MOVED[fullname])
        return new.loader.get_code(new.name)

    def is_package(self, fullname) -> bool:
        return False


def install() -> None:
    """Put the finder first on ``sys.meta_path``, once (it claims only the old paths of :data:`MOVED`, so a
    stale file left at an old path by an earlier install, or another copy of the package, never shadows the alias)."""
    if not any(isinstance(f, MovedFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, MovedFinder())
