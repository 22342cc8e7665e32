"""The package's docstrings on the site: the few reStructuredText constructs they use, as Markdown.

Also :func:`split_grouped_entries`: ``a, b: text`` entries of Google sections become one entry per name.

The docstrings are written for ``help()`` and Sphinx-like readers: Google sections (``Args:``,
``Returns:``, ``Attributes:``) that mkdocstrings parses itself, plus simple tables (``====  ====``),
``::`` literal blocks and roles such as ``:func:`~rise_formation_env.evaluate```. This griffe
extension (listed under ``mkdocstrings`` in ``mkdocs.yml``) rewrites those three constructs to
Markdown before mkdocstrings renders a docstring; :func:`rst_to_markdown` is also what
``docs/hooks.py`` applies to the docstring text it puts into generated tables.
"""

from __future__ import annotations

import re

try:  # the extension class only exists when griffe is installed (the docs extra)
    import griffe
except ImportError:  # pragma: no cover - hooks.py imports the converter without griffe
    griffe = None

_BORDER = re.compile(r"^(\s*)(=+)((?:\s+=+)+)\s*$")
_ROLE = re.compile(r":(?:func|class|meth|mod|data|attr|obj|exc|const|py:\w+):`~?([^`]+)`")


def _role(m: re.Match) -> str:
    target = m.group(1)
    if m.group(0).split("`", 1)[1].startswith("~"):  # ~a.b.c shows c
        target = target.rsplit(".", 1)[-1]
    return f"`{target}`"


def roles_to_code(text: str) -> str:
    """``:func:`~a.b.c``` -> ```c```, ``:class:`a.B``` -> ```a.B``` (inline code, no link)."""
    return _ROLE.sub(_role, text)


def _columns(border: str) -> list[tuple[int, int]]:
    return [(m.start(), m.end()) for m in re.finditer(r"=+", border)]


def _cells(line: str, cols: list[tuple[int, int]]) -> list[str]:
    out = []
    for k, (a, _) in enumerate(cols):
        b = cols[k + 1][0] if k + 1 < len(cols) else None
        out.append(line[a:b].strip() if b is not None else line[a:].strip())
    return out


def escape_cell(text: str) -> str:
    """Escape ``|`` outside code spans so that a table cell stays one cell."""
    parts = re.split(r"(`+[^`]*`+)", text)
    return "".join(p if p.startswith("`") else p.replace("|", "\\|") for p in parts)


def _table(lines: list[str], start: int) -> tuple[list[str], int] | None:
    """The Markdown of the simple table whose top border is ``lines[start]``, and the index after it."""
    m = _BORDER.match(lines[start])
    if not m:
        return None
    indent = m.group(1)
    cols = _columns(lines[start])
    borders = [start]
    i = start + 1
    while i < len(lines) and len(borders) < 3:
        if _BORDER.match(lines[i]):
            borders.append(i)
        elif not lines[i].strip():
            break
        i += 1
    if len(borders) == 2:  # a table without a header row: top and bottom borders only
        borders = [borders[0], borders[0], borders[1]]
    if len(borders) < 3:
        return None
    header = [_cells(ln, cols) for ln in lines[borders[0] + 1:borders[1]]] or [[""] * len(cols)]
    rows: list[list[str]] = []
    for ln in lines[borders[1] + 1:borders[2]]:
        cells = _cells(ln, cols)
        if rows and not cells[0]:  # continuation line of the previous row
            rows[-1] = [f"{a} {b}".strip() for a, b in zip(rows[-1], cells)]
        else:
            rows.append(cells)
    head = [" ".join(c[k] for c in header).strip() for k in range(len(cols))]
    md = [indent + "| " + " | ".join(escape_cell(roles_to_code(h)) for h in head) + " |",
          indent + "|" + "---|" * len(cols)]
    md += [indent + "| " + " | ".join(escape_cell(roles_to_code(c)) for c in r) + " |" for r in rows]
    return md, borders[2] + 1


def _literal_blocks(lines: list[str]) -> list[str]:
    """``para::`` + blank + indented block -> ``para:`` + a fenced block (``pycon`` for ``>>>`` lines)."""
    out: list[str] = []
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.rstrip().endswith("::") and i + 1 < len(lines) and not lines[i + 1].strip():
            base = len(ln) - len(ln.lstrip())
            j = i + 1
            while j < len(lines) and not lines[j].strip():
                j += 1
            if j < len(lines) and len(lines[j]) - len(lines[j].lstrip()) > base:
                k = j
                block: list[str] = []
                while k < len(lines) and (not lines[k].strip() or len(lines[k]) - len(lines[k].lstrip()) > base):
                    block.append(lines[k])
                    k += 1
                while block and not block[-1].strip():
                    block.pop()
                    k -= 1
                strip = min(len(b) - len(b.lstrip()) for b in block if b.strip())
                head = ln.rstrip()[:-2].rstrip()
                if head.strip():
                    out.append(head + ":")
                pad = " " * base
                lang = "pycon" if block[0].lstrip().startswith(">>>") else ""
                out += ["", f"{pad}```{lang}"] + [pad + b[strip:] if b.strip() else "" for b in block] + [f"{pad}```"]
                i = k
                continue
        out.append(ln)
        i += 1
    return out


_SECTION = re.compile(r"^\s*(Args|Arguments|Parameters|Attributes|Keyword Args|Keyword Arguments|Other Parameters):\s*$")
_GROUP = re.compile(r"^(\s*)(\*{0,2}[A-Za-z_]\w*(?:,\s*\*{0,2}[A-Za-z_]\w*)+):\s*(.*)$")
_NAMES_LINE = re.compile(r"^\s*(?:\*{0,2}[A-Za-z_]\w*,\s*)+$")


def split_grouped_entries(text: str) -> str:
    """``a, b: text`` in an ``Args:``/``Attributes:`` section -> one ``a: text`` and one ``b: text`` entry.

    The docstrings document related parameters together (``v_j, omega_j: own velocities``, a list
    of names may wrap onto the next line); Google-style parsers take one name per entry.
    """
    lines = text.splitlines()
    out: list[str] = []
    i, in_section, entry_indent = 0, False, None
    while i < len(lines):
        ln = lines[i]
        if _SECTION.match(ln):
            in_section, entry_indent = True, None
            out.append(ln)
            i += 1
            continue
        if in_section and ln.strip():
            ind = len(ln) - len(ln.lstrip())
            if entry_indent is None:
                entry_indent = ind
            if ind < entry_indent:
                in_section = False
        if in_section and ln.strip() and len(ln) - len(ln.lstrip()) == entry_indent:
            j, names_prefix = i, []
            while j < len(lines) and _NAMES_LINE.match(lines[j]) and len(lines[j]) - len(lines[j].lstrip()) == \
                    entry_indent:
                names_prefix += [n.strip() for n in lines[j].split(",") if n.strip()]
                j += 1
            m = _GROUP.match(lines[j]) if j < len(lines) else None
            if m is None and names_prefix and j < len(lines):
                m1 = re.match(r"^(\s*)(\*{0,2}[A-Za-z_]\w*):\s*(.*)$", lines[j])
                m = m1
            if m is not None and (names_prefix or "," in m.group(2)):
                names = names_prefix + [n.strip() for n in m.group(2).split(",")]
                k = j + 1
                cont = []
                while k < len(lines) and (not lines[k].strip() or len(lines[k]) - len(lines[k].lstrip()) >
                                          entry_indent):
                    if not lines[k].strip() and (k + 1 >= len(lines) or len(lines[k + 1]) -
                                                 len(lines[k + 1].lstrip()) <= entry_indent):
                        break
                    cont.append(lines[k])
                    k += 1
                for n in names:
                    out.append(f"{m.group(1)}{n}: {m.group(3)}".rstrip())
                    out += cont
                i = k
                continue
        out.append(ln)
        i += 1
    return "\n".join(out)


def _doctest_blocks(lines: list[str]) -> list[str]:
    """Runs of ``>>>`` lines (a doctest block, as in RST) outside fences -> a fenced ``pycon`` block."""
    out: list[str] = []
    fence = False
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.lstrip().startswith("```"):
            fence = not fence
        if not fence and ln.lstrip().startswith(">>>"):
            pad = ln[:len(ln) - len(ln.lstrip())]
            j = i
            while j < len(lines) and lines[j].strip() and lines[j].startswith(pad):
                j += 1
            if out and out[-1].strip():
                out.append("")
            out += [f"{pad}```pycon"] + lines[i:j] + [f"{pad}```"]
            i = j
            continue
        out.append(ln)
        i += 1
    return out


def rst_to_markdown(text: str) -> str:
    """Simple tables, ``::`` literal blocks, doctest blocks and roles of a docstring as Markdown."""
    if not text:
        return text
    lines = _doctest_blocks(_literal_blocks(text.splitlines()))
    out: list[str] = []
    i = 0
    in_fence = False
    while i < len(lines):
        ln = lines[i]
        if ln.lstrip().startswith("```"):
            in_fence = not in_fence
        if not in_fence:
            t = _table(lines, i)
            if t is not None:
                md, i = t
                if out and out[-1].strip():
                    out.append("")
                out += md
                if i < len(lines) and lines[i].strip():
                    out.append("")
                continue
            ln = roles_to_code(ln)
        out.append(ln)
        i += 1
    return "\n".join(out)


if griffe is not None:

    class RstToMarkdown(griffe.Extension):
        """Rewrite every docstring with :func:`rst_to_markdown` as griffe loads it."""

        def on_instance(self, *, obj, **kwargs) -> None:  # noqa: D102
            if obj.docstring is not None:
                obj.docstring.value = rst_to_markdown(split_grouped_entries(obj.docstring.value))
