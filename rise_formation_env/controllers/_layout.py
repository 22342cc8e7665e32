"""Packed layouts derived from one field table each (name, size, doc).

A :class:`Layout` numbers the fields of a packed buffer one after another
from a table of ``(name, size, doc)`` rows; :meth:`Layout.constants` gives
the module-level integer constants the compiled kernels index with
(``prefix + name``), so adding a field is a one-line change of the table.

(The env side may get its own facility from helper ``plant``; this one is
local to the controllers and small enough to be swapped for it: only
:class:`Layout` and :meth:`Layout.constants` are used.)
"""

from __future__ import annotations

from typing import Iterable


class Layout:
    """Offsets of named fields packed one after another.

    Args:
        prefix: prefix of the generated constant names (``"P_"`` -> ``P_DT``).
        fields: rows ``(name, size, doc)``; ``name`` an upper-case identifier suffix.
        start: offset of the first field.

    Attributes:
        offsets: ``name -> offset``; sizes: ``name -> size``; size: one past the last offset.
    """

    def __init__(self, prefix: str, fields: Iterable[tuple[str, int, str]], start: int = 0):
        self.prefix = prefix
        self.fields = tuple(fields)
        self.offsets: dict[str, int] = {}
        self.sizes: dict[str, int] = {}
        off = int(start)
        for name, size, _doc in self.fields:
            if not name.isidentifier() or name in self.offsets:
                raise ValueError(f"layout {prefix!r}: field name {name!r} is not a new identifier")
            if int(size) < 1:
                raise ValueError(f"layout {prefix!r}: field {name!r} has size {size!r} (>= 1 expected)")
            self.offsets[name] = off
            self.sizes[name] = int(size)
            off += int(size)
        self.start = int(start)
        self.size = off

    def constants(self) -> dict[str, int]:
        """``{prefix + name: offset}`` for every field."""
        return {self.prefix + name: off for name, off in self.offsets.items()}

    def names(self) -> tuple[str, ...]:
        return tuple(self.offsets)

    def __len__(self) -> int:
        return len(self.fields)

    def doc(self) -> str:
        """One line per field: ``offset  name  (size)  doc`` (for docstrings and debugging)."""
        return "\n".join(f"{self.offsets[n]:4d}  {self.prefix}{n}  ({s})  {d}" for n, s, d in self.fields)
