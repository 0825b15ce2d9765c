"""numba functions that compute what numpy computes, bit for bit, for the stages' compiled
kernels: the k-th smallest value, ``np.percentile`` (linear interpolation), ``np.median``, and
``np.histogram``'s bin of a value. A kernel that stood in for numpy code with other arithmetic
would move the stages' results by an ulp here and there, and with them, now and then, a
verdict; the tests hold these to numpy's own results."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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
