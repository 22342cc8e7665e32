"""Claim 2 of the paper, follower by follower: is controller A's error below controller B's?

The paper's Table II compares NN/RISE with the NN controller of [15] on the two steady-state
errors of every follower (separation ``|L_d - L|`` in m, bearing ``|Psi_d - Psi|`` in rad) and
claims NN/RISE is below NN for each of them. :func:`per_follower_below` decides that claim on two
evaluation results, one cell (follower, error) at a time:

* **below** when A's mean over the seeds is strictly below B's (the paper's own test, made on its
  single run);
* **significant** when, in addition, ``mean_B - mean_A > 2 SE`` with
  ``SE = sqrt(std_A^2 / n_A + std_B^2 / n_B)`` over the completed seeds;
* **undefined** when either error is missing (a controller with no completed seed).

The claim holds for a follower when both of its errors are below, and holds overall when it holds
for every follower. The reproduction report's Claim 2 verdict and ``docs/tuning.md`` use this one
function.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

__all__ = ["ERRORS", "SIGNIFICANCE_SE", "per_follower_below", "claim_holds"]

#: the two errors of Table II: (key in ``per_follower``, name, unit).
ERRORS = (("separation_error_m", "separation", "m"), ("bearing_error_rad", "bearing", "rad"))
#: a difference is significant when it exceeds this many standard errors.
SIGNIFICANCE_SE = 2.0


def _n(res: Mapping[str, Any]) -> int:
    return max(len(res.get("completed_seeds") or ()), 1)


def per_follower_below(a: Mapping[str, Any], b: Mapping[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """Cell by cell, is ``a``'s error below ``b``'s?

    Args:
        a, b: evaluation results as dicts (``EvaluationResult.to_dict()`` or its JSON): ``per_follower``
            (``{follower: {"separation_error_m", "separation_error_m_std", "bearing_error_rad", ...}}``)
            and ``completed_seeds``.

    Returns:
        ``{follower: {"separation" | "bearing": {"a", "b", "ratio", "below", "significant"}}}`` where
        ``a``/``b`` are the means over seeds, ``ratio = a / b``, ``below`` is ``True``/``False`` or
        ``None`` (undefined: a mean is missing), ``significant`` a bool.
    """
    out: dict[str, dict[str, dict[str, Any]]] = {}
    na, nb = _n(a), _n(b)
    for f in a["per_follower"]:
        cells = {}
        for key, name, _ in ERRORS:
            pa, pb = a["per_follower"][f], b["per_follower"].get(f, {})
            ma, mb = pa.get(key), pb.get(key)
            if ma is None or mb is None or not a.get("completed_seeds") or not b.get("completed_seeds"):
                cells[name] = {"a": ma, "b": mb, "ratio": None, "below": None, "significant": False}
                continue
            sa, sb = pa.get(key + "_std") or 0.0, pb.get(key + "_std") or 0.0
            se = math.sqrt(sa ** 2 / na + sb ** 2 / nb)
            cells[name] = {"a": ma, "b": mb, "ratio": ma / mb if mb else None, "below": bool(ma < mb),
                           "significant": bool((mb - ma) > SIGNIFICANCE_SE * se)}
        out[f] = cells
    return out


def claim_holds(cells: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> tuple[str, list[str], list[str], int, int]:
    """Summary of :func:`per_follower_below`'s cells.

    Returns:
        ``(verdict, fails, significant, held, total)``: ``verdict`` is ``holds`` (every cell below),
        ``fails`` or ``undefined`` (a cell undefined); ``fails`` the followers with a cell not below;
        ``significant`` the followers whose cells are all below and significant; ``held`` the number of
        cells below out of ``total``.
    """
    fails, sig, held, total, undefined = [], [], 0, 0, False
    for f, cells in cells.items():
        ok = all(c["below"] for c in cells.values())
        undefined = undefined or any(c["below"] is None for c in cells.values())
        held += sum(1 for c in cells.values() if c["below"])
        total += len(cells)
        if not ok:
            fails.append(f)
        elif all(c["significant"] for c in cells.values()):
            sig.append(f)
    verdict = "undefined" if undefined else ("holds" if not fails else "fails")
    return verdict, fails, sig, held, total
