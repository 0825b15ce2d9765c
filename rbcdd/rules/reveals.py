"""Jamb reveals (part of stage ``rules``): the surface across a door frame's depth, from the
leaf's edge to the wall face, found in the returns just beyond a candidate's vertical edge
(:func:`jamb_reveal`; :mod:`rbcdd.rules.support` takes it as the support of that side)."""

from __future__ import annotations

import numpy as np
from numba import njit

from rbcdd.exact import histogram_bin, median_kernel, percentile_kernel
from rbcdd.extents import Extent
from rbcdd.params import RuleParams
from rbcdd.rules.geometry import (
    _CASING_PROUD_M,
    _EDGE_SLACK_M,
    _EXTENSION_MIN_POINTS,
    _REVEAL_BIN_M,
    _REVEAL_COVER,
    _REVEAL_HALF_M,
    _REVEAL_MIN_DEPTH_M,
    _REVEAL_NOISE_FACTOR,
)

_ZONE_MARGIN_M = 1e-3  # a reveal zone's limits widened by this for the cheap first pass


def jamb_reveal(
    points: np.ndarray, e: Extent, sign: int, params: RuleParams, noise_m: float = 0.01
) -> tuple[float, float, float] | None:
    """The reveal of the jamb beside one vertical edge of a door plane, from the returns alone.

    The reveal is the surface across the frame's depth, from the leaf's edge to the wall
    face, perpendicular to both. It is taken to be there when the returns in front of the plane,
    just beyond the edge and at the door's height, hold a strip at one width coordinate whose
    depths run without a hole from the leaf up to a frame's depth.

    Parameters
    ----------
    points : (N, 3) valid returns, metres, aligned frame.
    e : the door plane's box.
    sign : +1 for the left (+width) edge, -1 for the right one.
    params : the rules' parameters.
    noise_m : the door plane's inlier distance: returns nearer the plane than
        ``_REVEAL_NOISE_FACTOR`` times it may be the plane's own, and the reveal must run at least
        ``_REVEAL_MIN_DEPTH_M`` beyond that.

    Returns
    -------
    ``(depth, gap, span)``: the reveal's front (the wall face) in front of the plane, its
    distance beyond the edge and its height span, metres; None when there is no such strip.
    """
    return reveal_in(reveal_zone(points, e, params, noise_m), e, sign, params)


def reveal_zone(
    points: np.ndarray, e: Extent, params: RuleParams, noise_m: float
) -> tuple[np.ndarray, float, float]:
    """The returns where either edge's reveal can be, in the box's coordinates (width, height,
    depth in front): beside the plane at its height, at a frame's depth in front of it; with the
    depth band's limits."""
    half = e.size / 2
    d_lo = max(0.5 * params.recess_min_m, _REVEAL_NOISE_FACTOR * noise_m, _REVEAL_BIN_M)
    d_hi = params.recess_max_m + _CASING_PROUD_M
    # a cheap pass drops the returns far from the zone; the products below, on those left,
    # are the ones that decide (each point's own, whatever others are with it)
    points = points[
        _near_zone_kernel(
            points, e.center, e.axes, half, d_lo, d_hi, params.max_gap_m + _ZONE_MARGIN_M
        )
    ]
    depth = points @ e.axes[:, 2]
    base = float(e.center @ e.axes[:, 2])
    near = points[(depth >= base + d_lo) & (depth <= base + d_hi)]
    rel = (near - e.center) @ e.axes
    keep = (
        (np.abs(rel[:, 1]) <= half[1])
        & (np.abs(rel[:, 0]) >= half[0] - 2 * _EDGE_SLACK_M)
        & (np.abs(rel[:, 0]) <= half[0] + params.max_gap_m)
    )
    return rel[keep], d_lo, d_hi


@njit(cache=True)
def _near_zone_kernel(
    points: np.ndarray,
    center: np.ndarray,
    axes: np.ndarray,
    half: np.ndarray,
    d_lo: float,
    d_hi: float,
    beyond: float,
) -> np.ndarray:
    """Indices of the points that may lie in :func:`reveal_zone`'s zone: each limit of the
    zone widened by ``_ZONE_MARGIN_M``, far more than rounding can move a coordinate.

    Parameters
    ----------
    points : (N, 3) returns, metres, aligned frame.
    center : (3,) the box's centre; axes : (3, 3) its width, height and normal axes as columns.
    half : (2+,) the box's half width and half height, m.
    d_lo, d_hi : the zone's depths in front of the plane, m.
    beyond : how far beyond an edge the zone reaches, m, with the margin.

    Returns
    -------
    (K,) int64, in order.
    """
    n = points.shape[0]
    out = np.empty(n, dtype=np.int64)
    k = 0
    tol = _ZONE_MARGIN_M
    for i in range(n):
        x = points[i, 0] - center[0]
        y = points[i, 1] - center[1]
        z = points[i, 2] - center[2]
        d = x * axes[0, 2] + y * axes[1, 2] + z * axes[2, 2]
        if d < d_lo - tol or d > d_hi + tol:
            continue
        b = x * axes[0, 1] + y * axes[1, 1] + z * axes[2, 1]
        if abs(b) > half[1] + tol:
            continue
        a = abs(x * axes[0, 0] + y * axes[1, 0] + z * axes[2, 0])
        if a < half[0] - 2 * _EDGE_SLACK_M - tol or a > half[0] + beyond:
            continue
        out[k] = i
        k += 1
    return out[:k]


def reveal_in(
    zone: tuple[np.ndarray, float, float], e: Extent, sign: int, params: RuleParams
) -> tuple[float, float, float] | None:
    """:func:`jamb_reveal` from the returns of :func:`reveal_zone`."""
    rel, d_lo, d_hi = zone
    found, front, gap, span = _reveal_in_kernel(
        rel,
        float(e.size[0] / 2),
        sign,
        params.max_gap_m,
        max(params.recess_min_m, d_lo + _REVEAL_MIN_DEPTH_M),
        d_lo,
        d_hi,
    )
    return (front, gap, span) if found else None


@njit(cache=True)
def _reveal_in_kernel(
    rel: np.ndarray,
    half_w: float,
    sign: int,
    max_gap: float,
    least_front: float,
    d_lo: float,
    d_hi: float,
) -> tuple[bool, float, float, float]:
    """:func:`reveal_in` on the zone's returns, its depth histogram binned as ``np.histogram``
    bins it (equal bins from ``d_lo`` to the front, the last one closed).

    Parameters
    ----------
    rel : (K, 3) the zone's returns: width, height and depth in front of the plane, m.
    half_w : the box's half width, m.
    sign : +1 for the left (+width) edge, -1 for the right one.
    max_gap : ``max_gap_m``.
    least_front : the shallowest front a reveal may have, m.
    d_lo, d_hi : the zone's depth band, m.

    Returns
    -------
    ``(found, depth, gap, span)`` as :func:`jamb_reveal` gives them; ``found`` False when there
    is no reveal.
    """
    k = rel.shape[0]
    a_sel = np.empty(k)
    b_sel = np.empty(k)
    d_sel = np.empty(k)
    n = 0
    for i in range(k):
        a = rel[i, 0] * sign - half_w
        if a >= -2 * _EDGE_SLACK_M and a <= max_gap:
            a_sel[n], b_sel[n], d_sel[n] = a, rel[i, 1], rel[i, 2]
            n += 1
    if n < _EXTENSION_MIN_POINTS:
        return False, 0.0, 0.0, 0.0
    a0 = median_kernel(a_sel[:n].copy())
    m = 0
    for i in range(n):
        if abs(a_sel[i] - a0) <= _REVEAL_HALF_M:
            d_sel[m], b_sel[m] = d_sel[i], b_sel[i]
            m += 1
    if m < _EXTENSION_MIN_POINTS:
        return False, 0.0, 0.0, 0.0
    depth, height = d_sel[:m], b_sel[:m]
    front = percentile_kernel(depth, 95.0)
    if not least_front <= front <= d_hi:
        return False, 0.0, 0.0, 0.0
    n_bins = max(1, int((front - d_lo) / _REVEAL_BIN_M))
    # np.histogram's bins: edges i * step + d_lo and the front itself, an index from the
    # scaled depth corrected by the edges either side
    delta = front - d_lo
    step = delta / n_bins
    edges = np.empty(n_bins + 1)
    for j in range(n_bins):
        edges[j] = j * step + d_lo
    edges[n_bins] = front
    filled = np.zeros(n_bins, dtype=np.bool_)
    for i in range(m):
        x = depth[i]
        if not (x >= d_lo and x <= front):
            continue
        filled[histogram_bin(x, edges)] = True
    if filled.sum() / n_bins < _REVEAL_COVER:
        return False, 0.0, 0.0, 0.0
    b_lo = percentile_kernel(height, 5.0)
    b_hi = percentile_kernel(height, 95.0)
    return True, front, max(0.0, a0), b_hi - b_lo
