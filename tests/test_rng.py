"""The normal generator of the counter-based streams (:mod:`rise_formation_env.sim.rng`): the ziggurat.

Equation level: the layer tables are the equal-area construction of Marsaglia & Tsang; the
draws follow the exact standard normal (Kolmogorov-Smirnov on 10^6 draws, moments, tail
frequencies beyond the ziggurat's ``R`` and far out, both rejection paths taken); a normal is a
pure function of ``(key, stream, counter, index)``; the compiled scalar path gives the numpy
path's values, rejected candidates included.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rise_formation_env.sim import rng

stats = pytest.importorskip("scipy.stats")
numba = pytest.importorskip("numba")

_DRAWS = 1_000_000


def _keys(n, first=0):
    return np.array([rng.seed_key(s) for s in range(first, first + n)])


def _bases(n, first=0, stream=rng.STREAM_NOISE):
    with np.errstate(over="ignore"):
        return rng.stream_base(_keys(n, first), np.arange(n, dtype=np.uint64), np.uint64(stream))


@pytest.fixture(scope="module")
def draws():
    return rng.normal(_keys(10), np.zeros(10, dtype=np.uint64), rng.STREAM_NOISE, _DRAWS // 10).ravel()


def test_layers_have_equal_area_and_cover_the_density():
    k, w, f = rng._ZIG_K, rng._ZIG_W, rng._ZIG_F
    x = w * 2.0**52  # right edges x_i of the layers (x_0: the base strip's R-equivalent width v / f(R))
    R, v = rng._ZIG_R, rng._ZIG_V
    assert x[255] == R and f[255] == pytest.approx(math.exp(-0.5 * R * R), rel=1e-15)
    assert x[0] * math.exp(-0.5 * R * R) == pytest.approx(v, rel=1e-14)  # base strip + tail: area v
    # strip i (1..255) spans heights f[i]..f[i-1] at width x_i: area v each, f = exp(-x^2/2) at its edge
    areas = x[1:] * (f[:-1] - f[1:])
    np.testing.assert_allclose(areas, v, rtol=1e-9)
    np.testing.assert_allclose(f[1:], np.exp(-0.5 * x[1:] ** 2), rtol=1e-14)
    # the 256 layers cover the unnormalised density (area sqrt(pi / 2)) with under 1 % to spare
    assert 1.0 < 256 * v / math.sqrt(math.pi / 2) < 1.01
    # direct acceptance: x < x_{i+1} (the next strip up is narrower), for the base strip x < R
    assert k[0] == int(R / x[0] * 2**52) and k[1] == 0
    np.testing.assert_array_equal(k[2:], (x[1:255] / x[2:] * 2**52).astype(np.uint64))


def test_kolmogorov_smirnov_and_moments_on_a_million_draws(draws):
    assert draws.size == _DRAWS and np.isfinite(draws).all()
    ks = stats.kstest(draws, "norm")
    assert ks.pvalue > 1e-3, ks
    n = draws.size
    assert abs(draws.mean()) < 5 / math.sqrt(n)
    assert abs(draws.var() - 1.0) < 5 * math.sqrt(2 / n)
    assert abs(stats.skew(draws)) < 5 * math.sqrt(6 / n)
    assert abs(np.mean(draws**4) - 3.0) < 5 * math.sqrt(96 / n)
    # symmetric: the sign bit is independent of the magnitude
    assert abs(np.mean(draws > 0) - 0.5) < 5 * 0.5 / math.sqrt(n)


@pytest.mark.parametrize("t", [1.0, 2.0, 3.0, rng._ZIG_R, 4.0, 4.5])
def test_tail_frequencies_match_the_exact_normal(draws, t):
    """P(|z| > t) within 5 binomial standard deviations, below, at and beyond the ziggurat's R."""
    n = draws.size
    p = 2 * stats.norm.sf(t)
    count = np.count_nonzero(np.abs(draws) > t)
    assert abs(count - n * p) < 5 * math.sqrt(n * p * (1 - p)) + 1, (t, count, n * p)


def test_tail_beyond_r_is_the_conditioned_normal():
    """The values beyond R (Marsaglia's tail method) follow the normal conditioned on |z| > R (KS)."""
    z = rng.normal(_keys(40, 100), np.zeros(40, dtype=np.uint64), rng.STREAM_DISTURBANCE, 100_000).ravel()
    R = rng._ZIG_R
    tail = np.abs(z[np.abs(z) > R])
    assert tail.size > 500
    cdf = lambda x: 1.0 - stats.norm.sf(x) / stats.norm.sf(R)  # noqa: E731
    assert stats.kstest(tail, cdf).pvalue > 1e-3
    # a histogram of the layers' fine structure: 256 equal-probability bins of |z|, chi-square
    edges = stats.norm.ppf(0.5 + 0.5 * np.linspace(0, 1, 257))
    counts = np.histogram(np.abs(z), edges)[0]
    assert stats.chisquare(counts).pvalue > 1e-3


def test_a_normal_is_a_pure_function_of_key_stream_counter_and_index():
    keys = _keys(6)
    ctr = np.array([0, 1, 2, 3, 2**40, 7], dtype=np.uint64)
    a = rng.normal(keys, ctr, rng.STREAM_NOISE, 50)
    np.testing.assert_array_equal(a, rng.normal(keys, ctr, rng.STREAM_NOISE, 50))
    np.testing.assert_array_equal(a[2:4], rng.normal(keys[2:4], ctr[2:4], rng.STREAM_NOISE, 50))  # batch-free
    np.testing.assert_array_equal(a[:, :20], rng.normal(keys, ctr, rng.STREAM_NOISE, 20))  # prefix-free
    assert not np.any(a == rng.normal(keys, ctr + np.uint64(1), rng.STREAM_NOISE, 50))
    assert not np.any(a == rng.normal(keys, ctr, rng.STREAM_DISTURBANCE, 50))
    # consecutive counters and indices are uncorrelated
    z = rng.normal(np.repeat(keys[:1], 20000), np.arange(20000, dtype=np.uint64), rng.STREAM_NOISE, 4)
    assert abs(np.corrcoef(z[1:, 0], z[:-1, 0])[0, 1]) < 0.03
    assert abs(np.corrcoef(z[:, 0], z[:, 1])[0, 1]) < 0.03


def _rejected_cases():
    """(base, i) pairs whose first candidate is rejected: in the base layer beyond R (the tail) and in
    an upper layer (the wedge test), found in the stream."""
    base = _bases(64, 7)[:, None]
    i = np.arange(4000, dtype=np.uint64)[None, :]
    with np.errstate(over="ignore"):
        z, layer, ok = rng.ziggurat_candidate(rng.draw_word(base, i, np.uint64(0)))
    bb, ii = np.broadcast_arrays(base, i)
    tail = ~ok & (layer == 0)
    wedge = ~ok & (layer != 0)
    return bb[tail], ii[tail], bb[wedge], ii[wedge]


def test_compiled_normals_equal_numpy_ones_on_every_path():
    @numba.njit(error_model="numpy")
    def compiled(base, i, out):
        for k in range(base.shape[0]):
            out[k] = rng.normal_at(base[k], i[k])

    tb, ti, wb, wi = _rejected_cases()
    assert tb.size >= 10 and wb.size >= 100
    fb, fi = _bases(200, 3).repeat(5), np.tile(np.arange(5, dtype=np.uint64), 200)
    for b, i in ((fb, fi), (tb, ti), (wb, wi)):
        want = rng.normal_at(b, i)
        got = np.empty(b.size)
        compiled(b, i, got)
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=0)
        assert np.isfinite(want).all()
    # the tail values lie beyond R with the candidate's sign; a wedge-rejected candidate is redrawn
    with np.errstate(over="ignore"):
        z0 = rng.ziggurat_candidate(rng.draw_word(tb, ti, np.uint64(0)))[0]
    zt = rng.normal_at(tb, ti)
    assert (np.abs(zt) > rng._ZIG_R).all() and (np.sign(zt) == np.sign(z0)).all()
