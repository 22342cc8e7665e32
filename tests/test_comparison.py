"""Claim 2 follower by follower (rise_formation_env.bench.comparison) on hand-worked values."""

from __future__ import annotations

import math

import pytest

from rise_formation_env.bench.comparison import claim_holds, per_follower_below


def _res(cells, n=5):
    """``cells``: follower -> (sep, sep_std, brg, brg_std)."""
    pf = {f: {"separation_error_m": s, "separation_error_m_std": ss, "bearing_error_rad": b,
              "bearing_error_rad_std": bs} for f, (s, ss, b, bs) in cells.items()}
    return {"per_follower": pf, "completed_seeds": list(range(n))}


NN = _res({"F1": (0.020, 0.001, 0.010, 0.001), "F2": (0.020, 0.001, 0.010, 0.001)})


def test_each_cell_is_below_and_significant_by_two_standard_errors():
    # F1 separation: 0.010 vs 0.020, SE = sqrt(2 * 0.001^2 / 5) = 6.32e-4, 0.010 > 2 SE: significant.
    # F1 bearing: 0.0095 vs 0.010, 0.0005 < 2 SE = 1.26e-3: below, not significant.
    # F2 separation: 0.025 vs 0.020: not below.  F2 bearing: 0.005 vs 0.010: below, significant.
    rise = _res({"F1": (0.010, 0.001, 0.0095, 0.001), "F2": (0.025, 0.001, 0.005, 0.001)})
    c = per_follower_below(rise, NN)
    assert c["F1"]["separation"] == {"a": 0.010, "b": 0.020, "ratio": 0.5, "below": True, "significant": True}
    assert c["F1"]["bearing"]["below"] is True and c["F1"]["bearing"]["significant"] is False
    assert c["F1"]["bearing"]["ratio"] == pytest.approx(0.95)
    assert c["F2"]["separation"]["below"] is False and c["F2"]["separation"]["significant"] is False
    assert c["F2"]["bearing"]["below"] is True and c["F2"]["bearing"]["significant"] is True
    assert claim_holds(c) == ("fails", ["F2"], [], 3, 4)   # F1 holds but not significantly on both


def test_significance_threshold_is_two_standard_errors():
    se = math.sqrt(0.001 ** 2 / 5 + 0.001 ** 2 / 5)
    just_not = _res({"F1": (0.020 - 1.99 * se, 0.001, 0.0, 0.0), "F2": (0.0, 0.0, 0.0, 0.0)})
    just = _res({"F1": (0.020 - 2.01 * se, 0.001, 0.0, 0.0), "F2": (0.0, 0.0, 0.0, 0.0)})
    assert per_follower_below(just_not, NN)["F1"]["separation"]["significant"] is False
    assert per_follower_below(just, NN)["F1"]["separation"]["significant"] is True


def test_holds_on_all_cells_and_undefined_without_a_mean():
    rise = _res({"F1": (0.010, 0.0, 0.005, 0.0), "F2": (0.010, 0.0, 0.005, 0.0)})
    assert claim_holds(per_follower_below(rise, NN)) == ("holds", [], ["F1", "F2"], 4, 4)
    diverged = {"per_follower": {f: {"separation_error_m": None, "bearing_error_rad": None} for f in ("F1", "F2")},
                "completed_seeds": []}
    c = per_follower_below(diverged, NN)
    assert c["F1"]["separation"]["below"] is None
    assert claim_holds(c)[0] == "undefined" and claim_holds(c)[3] == 0
