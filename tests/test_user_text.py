"""User-facing text speaks of the project: no internal issue numbers, no commit anecdotes.

Scanned: the package (docstrings, strings and comments of every module, the report templates),
``configs/``, ``docs/*.md``, the package metadata (``pyproject.toml``, ``setup.py``) and the scripts under ``benchmarks/`` and ``baselines/`` (their help
texts and printed strings). ``CHANGELOG.md`` holds the history and is not scanned. A generated
document (its header says "do not edit by hand") may name the commit it was measured at
(provenance), so only the issue-number rule applies to it.
"""

from __future__ import annotations

import os
import re

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: "issue 11", "issues 9 and 11", "issue-7", "issue #23"
ISSUE = re.compile(r"\bissues?[ -]?#?\d+", re.IGNORECASE)
#: "commit b6d004f", "measured at fc62d13": a hexadecimal id with at least one letter and one digit
COMMIT = re.compile(r"\b(?:commits?|at)\s+`?(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")


def _files() -> list[str]:
    out = []
    for top, exts in (("rise_formation_env", (".py", ".j2", ".html")), ("configs", (".yaml", ".yml")),
                      ("benchmarks", (".py",)), ("baselines", (".py",))):
        for dirpath, dirnames, files in os.walk(os.path.join(ROOT, top)):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]  # symlinked folders are not walked
            out += [os.path.join(dirpath, f) for f in files if f.endswith(exts)]
    out += [os.path.join(ROOT, f) for f in ("pyproject.toml", "setup.py")]
    docs = os.path.join(ROOT, "docs")
    out += [os.path.join(docs, f) for f in os.listdir(docs) if f.endswith(".md")]
    return sorted(out)


def _generated(text: str) -> bool:
    return "do not edit by hand" in text[:2000]


def offences(text: str, generated: bool = False) -> list[tuple[int, str]]:
    """``(line number, line)`` of every internal issue number (and, unless ``generated``, commit id)."""
    bad = []
    for n, line in enumerate(text.splitlines(), 1):
        if ISSUE.search(line) or (not generated and COMMIT.search(line)):
            bad.append((n, line.strip()[:160]))
    return bad


@pytest.mark.parametrize("text, expected", [
    ("k_nearest sensing (issue 11)", 1),
    ("the issue-7 targets", 1),
    ("targets of issues 9 and 11", 1),
    ("suite (commit b6d004f) then stalls", 1),
    ("stress JSON measured at fc62d13", 1),
    ("an issue with the sensor", 0),
    ("seeds 1000000-1000015 at 2000000 steps", 0),
    ("rise-formation-env 0.1.0 at commit {{ meta.commit }}", 0),
])
def test_the_patterns(text, expected):
    assert len(offences(text)) == expected


def test_generated_documents_may_name_their_commit():
    assert offences("*Generated at commit d27c31ba3e86; do not edit by hand.*", generated=True) == []
    assert offences("a generated line on issue 9", generated=True) != []


def test_user_facing_text_has_no_issue_numbers_or_commit_anecdotes():
    bad = []
    for path in _files():
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        bad += [f"{os.path.relpath(path, ROOT)}:{n}: {line}" for n, line in offences(text, _generated(text))]
    assert not bad, "user-facing text names internal issues or commits (history belongs in CHANGELOG.md):\n" + \
        "\n".join(bad)
