"""numba functions that compute what numpy computes, bit for bit, for the stages' compiled
kernels: the k-th smallest value, ``np.percentile`` (linear interpolation), ``np.median``,
``np.histogram``'s bin of a value, a contiguous array's pairwise ``sum``, ``mean`` and
``var``, and scipy's 5 x 5 ``uniform_filter``. A kernel that stood in for numpy code with
other arithmetic would move the stages' results by an ulp here and there, and with them, now
and then, a verdict; the tests hold these to numpy's and scipy's own results."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def column_means(a: np.ndarray) -> np.ndarray:
    """``np.mean(a, axis=0)`` of an (m, k) float64 array, bit for bit: the rows added in
    order, as numpy adds along the first axis of a C-ordered array, then divided by m (NaN
    where there are no rows)."""
    m, k = a.shape
    mean = np.zeros(k)
    for q in range(m):
        for c in range(k):
            mean[c] += a[q, c]
    for c in range(k):
        mean[c] = mean[c] / m if m else np.nan
    return mean


@njit(cache=True)
def histogram_bin(x: float, edges: np.ndarray) -> int:
    """``np.histogram``'s bin of ``x`` over the equal-width bins of ``edges`` (nb + 1,
    ascending; ``edges[0] <= x <= edges[nb]``): the index from the scaled value, corrected by
    the edges either side as numpy corrects it within an ulp of an edge; the last bin holds
    the last edge."""
    nb = edges.shape[0] - 1
    first, last = edges[0], edges[nb]
    k = int((x - first) / (last - first) * nb)
    if k == nb:
        k -= 1
    if x < edges[k]:
        k -= 1
    if x >= edges[k + 1] and k != nb - 1:
        k += 1
    return k


@njit(cache=True)
def select_kernel(x: np.ndarray, k: int) -> float:
    """The ``k``-th smallest of ``x`` (from 0), found in place (Hoare's selection).

    Parameters
    ----------
    x : (n,) float64, reordered: afterwards none before index ``k`` is greater and none after
        it is smaller.
    k : 0 <= k < n.
    """
    lo, hi = 0, x.shape[0] - 1
    while lo < hi:
        pivot = x[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while x[i] < pivot:
                i += 1
            while x[j] > pivot:
                j -= 1
            if i <= j:
                x[i], x[j] = x[j], x[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return x[k]


@njit(cache=True)
def percentile_kernel(x: np.ndarray, q: float) -> float:
    """``np.percentile(x, q)`` (linear interpolation), bit for bit, for finite ``x``.

    Parameters
    ----------
    x : (n,) float64, n >= 1, reordered (:func:`select_kernel`).
    q : the percentile, 0 to 100.
    """
    n = x.shape[0]
    # numpy's own arithmetic: the virtual index, its floor and the lerp from either end
    v = (n - 1) * (q / 100.0)
    if v >= n - 1:
        return x.max()
    k = math.floor(v)
    gamma = v - k
    a = select_kernel(x, k)
    b = x[k + 1 :].min()
    diff = b - a
    if gamma >= 0.5:
        return b - diff * (1 - gamma)
    return a + diff * gamma


@njit(cache=True)
def median_kernel(x: np.ndarray) -> float:
    """``np.median(x)``, bit for bit, for finite ``x``.

    Parameters
    ----------
    x : (n,) float64, n >= 1, reordered (:func:`select_kernel`).
    """
    n = x.shape[0]
    mid = select_kernel(x, n // 2)
    if n % 2 == 1:
        return mid
    return (x[: n // 2].max() + mid) / 2.0


@njit(cache=True)
def pairwise_sum(a: np.ndarray) -> float:
    """numpy's pairwise sum of float64 ``a`` (M,), as ``a.sum()`` adds a contiguous array: halves
    (of whole multiples of 8) added recursively down to blocks of up to 128 values, each summed
    in eight interleaved partial sums."""
    # numpy recurses; a recursive function does not load from numba's cache, so the halves
    # wait on a stack (post-order: left, right, then their sum)
    node_lo = np.empty(192, dtype=np.int64)
    node_n = np.empty(192, dtype=np.int64)
    split = np.zeros(192, dtype=np.bool_)
    sums = np.empty(96)
    top, n_sums = 1, 0
    node_lo[0], node_n[0] = 0, a.shape[0]
    while top:
        top -= 1
        lo, n = node_lo[top], node_n[top]
        if n <= 128:
            sums[n_sums] = _block_sum(a, lo, n)
            n_sums += 1
        elif split[top]:
            sums[n_sums - 2] += sums[n_sums - 1]
            n_sums -= 1
        else:
            n2 = n // 2
            n2 -= n2 % 8
            split[top] = True
            node_lo[top + 1], node_n[top + 1], split[top + 1] = lo + n2, n - n2, False
            node_lo[top + 2], node_n[top + 2], split[top + 2] = lo, n2, False
            top += 3
    return sums[0]


@njit(cache=True)
def _block_sum(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's sum of ``a[lo:lo + n]``, n <= 128: in order below 8 values, else in eight
    interleaved partial sums added pairwise, then the remainder in order."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r = a[lo : lo + 8].copy()
    i = 8
    while i < n - n % 8:
        for k in range(8):
            r[k] += a[lo + i + k]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def mean_var(a: np.ndarray) -> tuple[float, float]:
    """``a.mean()`` and ``a.var()`` of float64 ``a`` (M,), M >= 1, bit for bit."""
    n = a.shape[0]
    mean = pairwise_sum(a) / n
    sq = np.empty(n)
    for i in range(n):
        d = a[i] - mean
        sq[i] = d * d
    return mean, pairwise_sum(sq) / n


@njit(cache=True)
def median_of(a: np.ndarray) -> float:
    """``np.median`` of ``a`` (M,), M >= 1: the middle value, or the mean of the middle two
    added in ``a``'s dtype."""
    # Hoare's selection on a copy: numba's sort, and its np.partition, are many times slower
    k = a.shape[0]
    part = a.copy()
    upper = select_kernel(part, k // 2)
    return upper if k % 2 else (part[: k // 2].max() + upper) / 2


@njit(cache=True)
def _box5_line(line: np.ndarray, out: np.ndarray, buf: np.ndarray) -> None:
    """One line of :func:`box5_mean`: ``out`` gets the running sum of 5 over ``line``,
    zero-padded by two either side in ``buf`` (at least ``len(line) + 4`` long, its first two
    zero), divided by 5 at every step."""
    n = line.shape[0]
    for i in range(n):
        buf[i + 2] = line[i]
    buf[n + 2] = 0.0
    buf[n + 3] = 0.0
    s = 0.0
    for k in range(5):
        s += buf[k]
    out[0] = s / 5
    for i in range(1, n):
        s += buf[i + 4] - buf[i - 1]
        out[i] = s / 5


@njit(cache=True)
def box5_mean(grid: np.ndarray) -> np.ndarray:
    """``ndimage.uniform_filter(grid, size=5, mode="constant")`` of a float64 grid (h, w), bit
    for bit: scipy's running sum along each line, zero-padded, divided by 5 at every step,
    columns first, then rows."""
    h, w = grid.shape
    buf = np.zeros(max(h, w) + 4)
    tmp = np.empty((h, w))
    for j in range(w):
        _box5_line(grid[:, j], tmp[:, j], buf)
    out = np.empty((h, w))
    for i in range(h):
        _box5_line(tmp[i], out[i], buf)
    return out
