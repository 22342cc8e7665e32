"""Provenance: version and commit in every JSON and report; the committed report matches the physics."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile

import pytest

import rise_formation_env as rfe
from rise_formation_env import _provenance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.dirname(os.path.abspath(rfe.__file__))
REGENERATE = "python benchmarks/regenerate_docs.py reproduction"


def test_committed_report_was_generated_from_the_current_physics():
    path = os.path.join(ROOT, "docs", "reproduction.md")
    with open(path, encoding="utf-8") as fh:
        head = fh.read(4000)
    m = re.search(r"physics-fingerprint: ([0-9a-f]{16})", head)
    assert m, f"docs/reproduction.md records no physics fingerprint; regenerate it: {REGENERATE} (docs/MAINTAINING.md)"
    now = _provenance.physics_fingerprint()
    assert m.group(1) == now, (
        f"docs/reproduction.md was generated from other plant/law/RNG/metric code or scenarios "
        f"(fingerprint {m.group(1)}, the sources now give {now}); regenerate it: {REGENERATE} "
        "(docs/MAINTAINING.md)")


def test_fingerprint_ignores_docstrings_and_comments_but_not_code():
    code = 'def f(x):\n    """Doc."""\n    return 2 * x  # twice\n'
    same = '"""Module doc."""\n\n\ndef f(x):\n    """Other doc,\n    two lines."""\n    # a comment\n    return 2 * x\n'
    other = 'def f(x):\n    """Doc."""\n    return 3 * x  # twice\n'
    assert _provenance._code_only(code) == _provenance._code_only(same)
    assert _provenance._code_only(code) != _provenance._code_only(other)
    s = 'x = "# not a comment"  # a comment\n'
    assert _provenance._code_only(s) == 'x = "# not a comment"'


def test_fingerprint_changes_when_a_law_or_the_plant_changes(tmp_path):
    copy = tmp_path / "pkg"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__"))
    base = _provenance.physics_fingerprint(copy)
    assert base == _provenance.physics_fingerprint() and re.fullmatch(r"[0-9a-f]{16}", base)
    for rel in ("sim/dynamics.py", "sim/rng.py", "controllers/laws.py"):
        f = copy / rel
        text = f.read_text(encoding="utf-8")
        f.write_text(text + "\n# only a comment\n", encoding="utf-8")
        assert _provenance.physics_fingerprint(copy) == base          # documentation only
        f.write_text(text + "\n_CHANGED = 1.0\n", encoding="utf-8")
        assert _provenance.physics_fingerprint(copy) != base, rel      # code
        f.write_text(text, encoding="utf-8")


def test_provenance_of_a_checkout_names_its_commit():
    p = rfe.provenance()
    assert p["version"] == rfe.__version__
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    if os.path.exists(os.path.join(PKG, "_build_info.py")):
        pytest.skip("running from a built install")
    assert p["commit"].split()[0] == head.stdout.strip()[:12]


def test_evaluate_json_has_version_and_commit_and_creates_folders(tmp_path, capsys):
    from rise_formation_env.cli import main

    js, png = tmp_path / "out" / "a" / "r.json", tmp_path / "figs" / "b" / "r.png"
    assert main(["evaluate", "--scenario", "paper_scenario1_ideal", "--controller", "computed_torque",
                 "--max-cycles", "20", "--json", str(js), "--plot", str(png), "--quiet"]) == 0
    data = json.loads(js.read_text())
    assert data["provenance"] == rfe.provenance()
    assert png.stat().st_size > 1000


def test_wheel_built_from_a_clone_records_its_commit(tmp_path):
    """``pip install .`` from a git checkout: the build hook writes the commit into the wheel only."""
    pytest.importorskip("setuptools")
    if shutil.which("git") is None:
        pytest.skip("git not available")
    src = tmp_path / "src"
    src.mkdir()
    for name in ("setup.py", "pyproject.toml", "README.md"):
        shutil.copy(os.path.join(ROOT, name), src / name)
    for d in ("rise_formation_env", "configs"):
        shutil.copytree(os.path.join(ROOT, d), src / d, ignore=shutil.ignore_patterns("__pycache__", "_build_info.py"))
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"]
    subprocess.run(git + ["init", "-q"], cwd=src, check=True)
    subprocess.run(git + ["add", "-A"], cwd=src, check=True)
    subprocess.run(git + ["commit", "-q", "-m", "x"], cwd=src, check=True)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=src, capture_output=True, text=True).stdout.strip()
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "bdist_wheel" in r.stderr:
        pytest.skip("this setuptools cannot build wheels without the wheel package")
    assert r.returncode == 0, r.stderr
    (whl,) = (tmp_path / "dist").glob("rise_formation_env-*.whl")
    with zipfile.ZipFile(whl) as z:
        info = z.read("rise_formation_env/_build_info.py").decode()
        assert "rise_formation_env/_version.py" in z.namelist()
        assert any(n.startswith("rise_formation_env/configs/") and n.endswith(".yaml") for n in z.namelist())
    assert f"COMMIT = {head!r}" in info and "DIRTY = False" in info
    assert not (src / "rise_formation_env" / "_build_info.py").exists()   # never in the source tree
