"""Every ```python block of README.md runs, prints what it computed, and prints the same twice.

Each block runs in a fresh namespace from a temporary working folder (so a snippet cannot rely
on the repository root or on another snippet), twice: the README promises seeded, reproducible
printouts.
"""

from __future__ import annotations

import contextlib
import io
import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"
_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)


def python_blocks(text: str) -> list[str]:
    """The bodies of the fenced ```python blocks of a markdown text, in order."""
    return [m.group(1) for m in _BLOCK.finditer(text)]


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def test_extractor_finds_every_python_fence():
    text = README.read_text(encoding="utf-8")
    assert len(BLOCKS) == len(re.findall(r"^```python", text, re.M)) >= 2
    assert python_blocks("x\n```python\nprint(1)\n```\n```bash\nls\n```\n```python\nprint(2)\n```\n") == [
        "print(1)\n", "print(2)\n"]


def _run(code: str, name: str) -> str:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, name, "exec"), {"__name__": "__main__"})
    return buf.getvalue()


@pytest.mark.parametrize("k", range(len(BLOCKS)), ids=[f"block{k}" for k in range(len(BLOCKS))])
def test_readme_python_block_runs_and_is_reproducible(k, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = BLOCKS[k]
    first = _run(code, f"README.md python block {k}")
    assert first.strip(), f"README python block {k} prints nothing"
    assert "nan" not in first.lower(), first
    assert "diverged: True" not in first, f"README python block {k} uses a run that diverges:\n{first}"
    assert _run(code, f"README.md python block {k}") == first, "README printout is not reproducible"
    assert not any(tmp_path.iterdir()), "README snippet wrote files into the working folder"
