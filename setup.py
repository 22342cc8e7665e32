"""Build hook: record the source commit in built wheels (see rise_formation_env/_provenance.py).

Everything else about the package is in pyproject.toml. ``build_py`` writes
``rise_formation_env/_build_info.py`` into the build folder only (never into
the source tree) with the checkout's ``HEAD`` and whether tracked files had
uncommitted changes. Editable installs skip it: the package then reads the
commit from git at run time.
"""

import os
import subprocess

from setuptools import setup
from setuptools.command.build_py import build_py

ROOT = os.path.dirname(os.path.abspath(__file__))


def _git(*args):
    try:
        r = subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


class BuildPyWithProvenance(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        head = _git("rev-parse", "HEAD")
        dirty = bool(_git("status", "--porcelain", "--untracked-files=no")) if head else False
        path = os.path.join(self.build_lib, "rise_formation_env", "_build_info.py")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write('"""Written by setup.py at build time; not in the source tree."""\n\n'
                     f"COMMIT = {head or 'unknown'!r}\nDIRTY = {dirty!r}\n")

    def get_outputs(self, include_bytecode=True):
        out = super().get_outputs(include_bytecode)
        if not getattr(self, "editable_mode", False):
            out.append(os.path.join(self.build_lib, "rise_formation_env", "_build_info.py"))
        return out


setup(cmdclass={"build_py": BuildPyWithProvenance})
