"""Numbers and seed lists as the package prints them: the tables of ``evaluate``, the sweep, stress and
tuning summaries, the reproduction report and the baselines' leaderboard.

One place for the conventions every printed table shares: a missing value is ``"—"``, floats get a fixed
number of decimals, a mean with its spread reads ``m ± s``, and consecutive seeds read ``0-9``.

>>> number_text(0.12345), number_text(3), number_text(None), number_text(float("inf"))
('0.1235', '3', '—', '∞')
>>> mean_std_text(0.5, 0.25, 2), mean_std_text(0.5), seeds_text([0, 1, 2, 3]), seeds_text([0, 3, 7])
('0.50 ± 0.25', '0.5000', '0-3', '0,3,7')
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

__all__ = ["MISSING", "number_text", "small_number_text", "fixed_text", "mean_std_text", "column_text",
           "seeds_text"]

#: How a missing value (``None``, or a non-finite one where the table says so) is printed.
MISSING = "—"


def number_text(x: Any, digits: int = 4) -> str:
    """A number as the report prints it: integers as they are, floats with ``digits`` decimals,
    ``"—"`` for ``None``/NaN/-inf, ``"∞"`` for +inf."""
    if x is None:
        return MISSING
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(x)
    x = float(x)
    if not math.isfinite(x):
        return "∞" if x > 0 else MISSING
    return f"{x:.{digits}f}"


def small_number_text(x: Any) -> str:
    """Small numbers (``0 < |x| < 1e-3``, e.g. error floors) in scientific notation, others as
    :func:`number_text`."""
    if x is None or not math.isfinite(float(x)):
        return number_text(x)
    x = float(x)
    return f"{x:.1e}" if 0 < abs(x) < 1e-3 else number_text(x)


def fixed_text(x: Any, digits: int = 4, *, finite: bool = False) -> str:
    """``x`` with ``digits`` decimals; ``"—"`` for ``None`` (and, with ``finite=True``, for NaN/inf)."""
    if x is None or (finite and not np.isfinite(x)):
        return MISSING
    return f"{x:.{digits}f}"


def mean_std_text(mean: Any, std: Any = None, digits: int = 4) -> str:
    """``"m ± s"`` with ``digits`` decimals each, ``"m"`` without a spread, ``"—"`` without a mean."""
    if mean is None:
        return MISSING
    return fixed_text(mean, digits) if std is None else f"{mean:.{digits}f} ± {std:.{digits}f}"


def column_text(x: Any, width: int = 8, digits: int = 4) -> str:
    """A cell of a fixed-width text table: floats with ``digits`` decimals, ``"—"`` for ``None``, other
    values as ``str``; right-aligned in ``width`` characters."""
    text = fixed_text(x, digits) if x is None or isinstance(x, float) else str(x)
    return text.rjust(width)


def seeds_text(seeds: Sequence[int]) -> str:
    """Seeds as the tables print them: ``"0-9"`` for a consecutive run of two or more, else ``"0,3,7"``."""
    s = list(seeds)
    if len(s) > 1 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}-{s[-1]}"
    return ",".join(map(str, s))
