"""Tests of rbcdd.exact: its numba functions give numpy's results bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from rbcdd.exact import (
    box5_mean,
    column_means,
    histogram_bin,
    mean_var,
    median_kernel,
    median_of,
    pairwise_sum,
    percentile_kernel,
)


def test_the_order_statistic_kernels_match_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    for n in (*range(1, 40), 257, 4000):
        for x in (rng.normal(size=n), np.round(rng.normal(size=n), 1)):  # with ties, too
            assert median_kernel(x.copy()) == np.median(x)
            for q in (0, 2, 5, 50, 95, 98, 100):
                assert percentile_kernel(x.copy(), float(q)) == np.percentile(x, q), (n, q)


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 70), st.sampled_from([None, 1, 2]))
def test_histogram_bin_is_numpys_bin(seed: int, bins: int, decimals: int | None) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=300) * rng.uniform(0.001, 10.0)
    if decimals is not None:
        x = np.round(x, decimals)  # values on the edges themselves
    lo, hi = float(x.min()), float(x.max())
    if lo == hi:
        return
    hist, edges = np.histogram(x, bins=bins, range=(lo, hi))
    ours = np.zeros(bins, dtype=np.int64)
    for v in x:
        ours[histogram_bin(float(v), edges)] += 1
    np.testing.assert_array_equal(ours, hist)


def test_pairwise_sums_means_variances_and_medians_match_numpy_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    for n in (*range(1, 40), 127, 128, 129, 1000, 4097, 30001):
        x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3)
        assert pairwise_sum(x) == x.sum()
        assert mean_var(x) == (x.mean(), x.var())
        for a in (x, np.round(x, 1), x.astype(np.float32)):
            before = a.copy()
            assert median_of(a) == np.median(a)
            np.testing.assert_array_equal(a, before)  # left as it was


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 3000))
def test_column_means_are_numpys_mean_along_the_first_axis(seed: int, m: int) -> None:
    a = np.random.default_rng(seed).normal(size=(m, 3)) * 10.0 ** np.arange(-2, 1)
    np.testing.assert_array_equal(column_means(a), np.mean(a, axis=0))
    assert np.isnan(column_means(np.empty((0, 3)))).all()


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.integers(1, 40))
def test_box5_mean_is_scipys_uniform_filter_bit_for_bit(seed: int, h: int, w: int) -> None:
    rng = np.random.default_rng(seed)
    grid = rng.normal(0.0, 0.05, (h, w)) * (rng.random((h, w)) < 0.7)  # zeros off a plane
    want = ndimage.uniform_filter(grid, size=5, mode="constant")
    np.testing.assert_array_equal(box5_mean(grid), want)
