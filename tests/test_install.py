"""Nothing is written inside the installed package: numba's compile cache goes to a per-user folder.

Each case runs in a fresh interpreter (numba decides a function's cache folder
when it is decorated, i.e. when the package is imported) and compiles one small
cached kernel for real. ``.ci/run`` replays the README's set-up commands in a
fresh venv and checks ``site-packages`` itself.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import rise_formation_env

PKG = os.path.dirname(os.path.abspath(rise_formation_env.__file__))

PROBE = r"""
import json, os, sys
mode = sys.argv[1]
if mode != "plain":
    import numba                                   # numba imported before the package
if mode == "env-after-numba":
    os.environ["NUMBA_CACHE_DIR"] = sys.argv[2]    # set after numba read its config
import numpy as np
import numba.core.config as config
from rise_formation_env.sim import step_kernel as kernels
from rise_formation_env.controllers import sample_kernel as ckernels
from numba.core.registry import CPUDispatcher
folders = sorted({os.path.dirname(d._cache._cache_path)
                  for m in (kernels, ckernels) for d in vars(m).values()
                  if isinstance(d, CPUDispatcher) and getattr(d, "_cache", None) is not None
                  and hasattr(d._cache, "_cache_path")})
kernels._mix(np.uint64(12345))                     # compile one cached kernel for real
print(json.dumps({"folders": folders, "config_cache_dir": config.CACHE_DIR,
                  "hits_or_misses": sum(kernels._mix.stats.cache_misses.values())
                                    + sum(kernels._mix.stats.cache_hits.values())}))
"""


def _cache_files(root: str) -> set[str]:
    out = set()
    for d, _, files in os.walk(root):
        out.update(os.path.join(d, f) for f in files if f.endswith((".nbi", ".nbc")))
    return out


def _probe(tmp_path, mode: str, *extra: str, env_extra: dict | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    env.update(env_extra or {})
    r = subprocess.run([sys.executable, "-c", PROBE, mode, *extra], capture_output=True, text=True, timeout=300,
                       env=env, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("mode", ["plain", "numba-first"])
def test_cache_goes_to_the_per_user_folder_not_the_package(tmp_path, mode):
    before = _cache_files(PKG)
    out = _probe(tmp_path, mode)
    want = str(tmp_path / "xdg" / "rise-formation-env" / "numba")
    assert out["folders"] == [want]            # every cached kernel of both modules
    assert out["hits_or_misses"] == 1
    assert _cache_files(want), "the compiled kernel was not cached in the per-user folder"
    assert _cache_files(PKG) == before, "a cache file was written inside the package"
    # the package set numba's folder only while decorating its own kernels
    assert out["config_cache_dir"] == ""


def test_numba_cache_dir_overrides(tmp_path):
    target = tmp_path / "numba_env"
    out = _probe(tmp_path, "numba-first", env_extra={"NUMBA_CACHE_DIR": str(target)})
    assert out["folders"] == [str(target)] and _cache_files(str(target))
    late = tmp_path / "numba_late"
    out = _probe(tmp_path, "env-after-numba", str(late))
    assert out["folders"] == [str(late)] and _cache_files(str(late))
    assert not (tmp_path / "xdg" / "rise-formation-env").exists()


def test_unwritable_user_folder_falls_back_outside_the_package(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the cache folder would be")
    before = _cache_files(PKG)
    out = _probe(tmp_path, "plain", env_extra={"XDG_CACHE_HOME": str(blocker)})
    (folder,) = out["folders"]
    assert not folder.startswith(PKG) and not folder.startswith(str(blocker))
    assert _cache_files(PKG) == before
