"""Layers within the segment stage's regions (:mod:`rbcdd.segment` calls them).

A region grown by the per-pixel criterion can hold two parallel layers: a door leaf recessed
behind its wall, which depth noise joined to it. :func:`split_layers_grid` splits such a region
where the offsets of its points along their median normal fall into two groups far enough
apart (Otsu's threshold and Ashman's D on the smoothed offsets), a few times over.
:func:`facing_layers_grid` gathers the obliquely seen points no region took into layers of
constant depth along the aligned x axis (a wall seen nearly edge-on, whose normals are too noisy
to grow). The kernels reproduce numpy's and scipy's arithmetic bit for bit (pairwise sums,
exact medians, the 5 x 5 box filter's running sums), so the regions are those the numpy code
gave.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rbcdd.exact import (
    box5_mean,
    column_means,
    histogram_bin,
    mean_var,
    median_kernel,
    median_of,
)
from rbcdd.params import SegmentParams

_FACING_TOL_M = 0.005  # added to the projected edge tolerance of a facing layer
_FACING_PROMINENCE = 1.5  # a layer's points within t/2 of its x, per shoulder point t/2-1.5t off
_FACING_BIN_M = 0.005  # histogram bin of the left-over points' x
_FACING_MAX_LAYERS = 12  # peaks examined
_FACING_MIN_OBLIQUE_DEG = 55.0  # least angle of a ray from the x axis for a facing layer
_SPLIT_SEPARATION = 3.0  # Ashman's D between the two layers' smoothed offsets
_MAD_TO_SIGMA = 1.4826  # a normal distribution's standard deviation per MAD
_MEDIAN_SAMPLES = 2000
_MAX_SPLIT_DEPTH = 3  # a region is parted at most this many times over (up to 8 layers)
_NORMAL_REFITS = 2  # least-squares refits of a region's dominant layer
_LAYER_COS = math.cos(math.radians(20.0))  # a dominant layer lies this near the median normal
_LAYER_HYPOTHESES = 32  # planes through three points tried for a region's dominant layer
_LAYER_SAMPLES = 500  # points each of them is scored on
_REEXAMINE_POINTS = 5000  # a part this large is examined for layers again in any case
_REFIT_POINTS = 4000  # points a dominant layer's plane is refitted to


@njit(cache=True)
def find_root(parent: np.ndarray, i: int) -> int:
    """The root of ``i`` in the union-find forest ``parent`` (halving the path on the way)."""
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _otsu(values: np.ndarray) -> float:
    """Otsu's threshold of finite ``values`` (M,) on a 64-bin histogram (a bin's upper edge).

    The histogram is ``np.histogram(values, bins=64)``'s, bin for bin (see :func:`_otsu_kernel`).
    """
    return float(_otsu_kernel(np.ascontiguousarray(values, dtype=np.float64)))


@njit(cache=True)
def _otsu_kernel(values: np.ndarray) -> float:
    """:func:`_otsu` of float64 ``values`` (M,), M >= 1.

    The 65 bin edges are ``np.linspace``'s (start plus k steps, the last edge the maximum) over
    the values' range, widened by 0.5 either way when it is empty as ``np.histogram`` widens it;
    a value's bin is ``np.histogram``'s, corrected within an ulp of an edge.
    """
    lo, hi = values[0], values[0]
    for x in values:
        lo, hi = min(lo, x), max(hi, x)
    if lo == hi:
        lo, hi = lo - 0.5, hi + 0.5
    nb = 64
    edges = np.empty(nb + 1)
    step = (hi - lo) / nb
    for k in range(nb):
        # as np.linspace scales when the step underflows to zero
        edges[k] = (k * step if step != 0.0 else k / nb * (hi - lo)) + lo
    edges[nb] = hi
    first, last = edges[0], edges[nb]
    hist = np.zeros(nb, dtype=np.int64)
    for x in values:
        if not (first <= x <= last):
            continue
        hist[histogram_bin(x, edges)] += 1
    w_total = hist.sum()
    m_total = 0.0
    for k in range(nb):
        m_total += hist[k] * ((edges[k] + edges[k + 1]) / 2)
    best, best_k = -np.inf, 0
    w0, m0 = 0, 0.0
    for k in range(nb - 1):
        w0 += hist[k]
        m0 += hist[k] * ((edges[k] + edges[k + 1]) / 2)
        w1 = w_total - w0
        between = w0 * w1 * (m0 / w0 - (m_total - m0) / w1) ** 2 if w0 > 0 and w1 > 0 else -1.0
        if between > best:
            best, best_k = between, k
    return edges[best_k + 1]


def facing_layers_grid(
    pts: np.ndarray, labels: np.ndarray, valid: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, int]:
    """Gather the points no region took into layers of constant x (aligned frame).

    Seen along a wall, 60-80 degrees off its normal, the normal window spans the leaf, the jamb
    and the wall and blends them, so region growing on normals leaves a narrow strip of leaf
    (or the far stretch of wall) out. In the aligned frame both face the robot: their points
    share an x however noisy their normals, since the depth noise along such oblique rays moves
    x by only the ray's x component of it. So the x of the left-over points whose rays are at
    least ``_FACING_MIN_OBLIQUE_DEG`` off the x axis is histogrammed;
    from the highest peak down, the points within their own tolerance of it (the edge
    tolerance t projected on x, plus ``_FACING_TOL_M``) that form an image-connected patch of
    ``min_region_size`` points become a region, when the peak stands out: within t/2 of it
    there are at least ``_FACING_PROMINENCE`` times as many points as from t/2 to 1.5 t off
    it (three times the density). A surface whose x runs through a range (a jamb, a slanted
    board) fills the shoulders as densely as the peak and makes no layer.

    Returns the labels with the new regions numbered after the existing ones, and how many.
    """
    idx, xp, tp = _left_over_kernel(
        pts,
        labels,
        valid,
        params.edge_base_m,
        params.edge_quad,
        math.cos(math.radians(_FACING_MIN_OBLIQUE_DEG)),
    )
    if len(idx) < params.min_region_size:
        return labels, 0
    out, added = _facing_kernel(
        idx,
        xp,
        tp,
        labels,
        params.min_region_size,
        _FACING_PROMINENCE,
        _FACING_BIN_M,
        _FACING_MAX_LAYERS,
        _FACING_TOL_M,
    )
    return out, int(added)


@njit(cache=True)
def _facing_kernel(
    idx: np.ndarray,
    xp: np.ndarray,
    tp: np.ndarray,
    labels: np.ndarray,
    min_size: int,
    prominence: float,
    bin_m: float,
    max_layers: int,
    tol_m: float,
) -> tuple[np.ndarray, int]:
    """:func:`facing_layers_grid`'s layers of the left-over points (:func:`_left_over_kernel`:
    flat pixel indices ``idx`` (M,, ascending), x ``xp`` (M,; m) and tolerance ``tp`` (M,; m))
    added to a copy of ``labels`` (h, w), and how many: up to ``max_layers`` peaks of a
    histogram of ``bin_m`` bins, each a layer when it stands ``prominence`` times out of its
    shoulders (``tol_m``: the tolerance of a peak with no point near it). The constants come
    as arguments: a compiled kernel would freeze a module constant it read.

    Each peak is found as numpy found it: bins ``np.arange(min, max + 2 bins, bin)`` of the
    unspent points' x (start plus i times the first step), ``np.histogram``'s counts over
    those edges (a value's bin by comparison with them), summed over three bins as
    ``np.convolve(..., mode="same")`` sums them (its odd result for one or two bins
    included), the first highest taken. A peak's patches are its points' 8-connected
    components in the order ``ndimage.label`` numbers them (of their first pixel in raster
    order).
    """
    w = labels.shape[1]
    m = idx.shape[0]
    out = labels.copy()
    flat_out = out.ravel()
    next_id = -1
    for v in flat_out:
        next_id = max(next_id, v)
    next_id += 1
    added = 0
    # every left-over point, spent or not, is what a peak's prominence is judged against,
    # but for those a layer took: a leaf's strip beside its wall's stands out of the rest
    unspent = np.ones(m, dtype=np.bool_)
    n_unspent = m
    near_idx = np.empty(m, dtype=np.int64)
    near_tp = np.empty(m)
    for _ in range(max_layers):
        if n_unspent < min_size:
            break
        lo, hi = np.inf, -np.inf
        for q in range(m):
            if unspent[q]:
                lo, hi = min(lo, xp[q]), max(hi, xp[q])
        # np.arange's edges: ceil((stop - start) / bin) of them (at least 2, as they run two
        # bins past the values), start plus i times the first step taken
        n_edges = math.ceil((hi + 2 * bin_m - lo) / bin_m)
        edges = np.empty(n_edges)
        edges[0], edges[1] = lo, lo + bin_m
        step = edges[1] - edges[0]
        for k in range(2, n_edges):
            edges[k] = lo + k * step
        nb = n_edges - 1
        hist = np.zeros(nb, dtype=np.int64)
        first, last = edges[0], edges[nb]
        for q in range(m):
            x = xp[q]
            if not unspent[q] or not (first <= x <= last):
                continue
            k = min(max(int((x - first) / (last - first) * nb), 0), nb - 1)
            while k > 0 and x < edges[k]:
                k -= 1
            while k < nb - 1 and x >= edges[k + 1]:
                k += 1
            hist[k] += 1
        best, k_best = -1.0, 0
        if nb == 1:
            best = float(hist[0])
        elif nb == 2:
            best, k_best = float(hist[0]), 0
            if hist[0] + hist[1] > best:
                best, k_best = float(hist[0] + hist[1]), 1
        else:
            for k in range(nb):
                s = float(hist[k])
                if k > 0:
                    s += hist[k - 1]
                if k < nb - 1:
                    s += hist[k + 1]
                if s > best:
                    best, k_best = s, k
        if best < min_size:
            break
        peak = edges[k_best] + bin_m / 2
        n_near = 0
        for q in range(m):
            # whatever happens, this peak is spent
            if unspent[q] and abs(xp[q] - peak) < tp[q]:
                unspent[q] = False
                near_idx[n_near], near_tp[n_near] = idx[q], tp[q]
                n_near += 1
        n_unspent -= n_near
        # a layer stands out of its surroundings in x; a surface whose x runs through a range
        # fills the shoulders beside the peak as densely as the peak itself
        t = median_kernel(near_tp[:n_near].copy()) if n_near else tol_m
        core = shoulder = 0
        for q in range(m):
            d = abs(xp[q] - peak)
            if d < 0.5 * t:
                core += 1
            elif d < 1.5 * t and flat_out[idx[q]] < 0:
                shoulder += 1
        if core < prominence * shoulder or n_near < min_size:
            continue
        found = _patches_kernel(near_idx[:n_near], w, min_size, flat_out, next_id)
        next_id += found
        added += found
    return out, added


@njit(cache=True)
def _patches_kernel(
    near: np.ndarray, w: int, min_size: int, flat_out: np.ndarray, next_id: int
) -> int:
    """Label the 8-connected patches of ``min_size`` or more of the pixels ``near`` (K,,
    ascending flat indices into an image ``w`` wide) in ``flat_out`` (h * w,) from ``next_id``
    on, in the order ``ndimage.label`` numbers them; returns how many."""
    k = near.shape[0]
    r0, r1 = near[0] // w, near[k - 1] // w
    c0, c1 = w, -1
    for q in range(k):
        c0, c1 = min(c0, near[q] % w), max(c1, near[q] % w)
    cw = c1 - c0 + 1
    at = np.full((r1 - r0 + 1) * cw, -1, dtype=np.int64)  # the crop's pixel -> its point
    for q in range(k):
        at[(near[q] // w - r0) * cw + near[q] % w - c0] = q
    parent = np.arange(k)
    for q in range(k):
        r, c = near[q] // w - r0, near[q] % w - c0
        # the neighbours before it in raster order: left, and the three above
        for dr, dc in ((0, -1), (-1, -1), (-1, 0), (-1, 1)):
            r2, c2 = r + dr, c + dc
            if r2 < 0 or c2 < 0 or c2 >= cw:
                continue
            p = at[r2 * cw + c2]
            if p >= 0:
                ra, rb = find_root(parent, q), find_root(parent, p)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
    size = np.zeros(k, dtype=np.int64)
    for q in range(k):
        size[find_root(parent, q)] += 1
    # a root is its patch's first pixel: the patches come in raster order
    new_id = np.full(k, -1, dtype=np.int64)
    found = 0
    for q in range(k):
        if parent[q] == q and size[q] >= min_size:
            new_id[q] = next_id + found
            found += 1
    for q in range(k):
        lab = new_id[find_root(parent, q)]
        if lab >= 0:
            flat_out[near[q]] = lab
    return found


@njit(cache=True)
def _left_over_kernel(
    pts: np.ndarray,
    labels: np.ndarray,
    valid: np.ndarray,
    edge_base_m: float,
    edge_quad: float,
    max_along: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The valid points (h, w, 3; m) no region of ``labels`` (h, w) took whose ray's cosine from
    the x axis is under ``max_along``: their flat pixel indices (M,, ascending), x (M,; m) and
    tolerance in x (M,; m), the edge tolerance (:func:`edge_tolerance`) projected on x plus
    ``_FACING_TOL_M``, in float64 as numpy computes them."""
    h, w = labels.shape
    idx = np.empty(h * w, dtype=np.int64)
    xp = np.empty(h * w)
    tp = np.empty(h * w)
    m = 0
    for i in range(h):
        for j in range(w):
            if not (valid[i, j] and labels[i, j] < 0):
                continue
            x, y, z = np.float64(pts[i, j, 0]), np.float64(pts[i, j, 1]), np.float64(pts[i, j, 2])
            rng = math.sqrt(x * x + y * y + z * z)
            along = abs(x) / rng if rng != 0.0 else np.nan  # cosine of the ray's angle from x
            # only where the view is oblique enough to blend normals; elsewhere what region
            # growing left out (clutter, edges, steps) it left out for a reason
            if along < max_along:
                idx[m], xp[m] = i * w + j, x
                tp[m] = (edge_base_m + edge_quad * rng * rng) * along + _FACING_TOL_M
                m += 1
    return idx[:m], xp[:m], tp[:m]


def split_layers_grid(
    pts: np.ndarray, nrm: np.ndarray, labels: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, int]:
    """Split grid regions that hold parallel layers at least ``layer_gap_m`` apart.

    Offsets are taken along the median of the region's point normals: both layers share it,
    while a plane fitted to the points tilts to pass between the layers. A region can hold
    more than two layers (a wall, the leaf recessed in it, and a strip of something else that
    leaked in, the ceiling beyond a corner the normals rounded), and one threshold parts only
    two: each part that still shows a step (and with ``robust_layers`` each large part) is
    examined again, up to ``_MAX_SPLIT_DEPTH`` times.

    Parameters
    ----------
    pts : (h, w, 3) float points (m), taken in float64.
    nrm : (h, w, 3) float normals, NaN taken as 0.
    labels : (h, w) int regions, -1 for none.
    params : the segment stage's parameters.

    Returns the labels with the new parts numbered after the existing ones, and how many
    regions were split.
    """
    n = int(labels.max()) + 1
    if n <= 0:
        return labels, 0
    out = labels.copy()
    next_id = n
    splits = 0
    todo = list(range(n))
    for _ in range(_MAX_SPLIT_DEPTH):
        if not todo:
            break
        boxes = _bounding_boxes_kernel(out, next_id)
        created: list[int] = []
        for r in todo:
            r0, r1, c0, c1 = boxes[r]
            if r0 < 0:
                continue
            sl = (slice(r0, r1), slice(c0, c1))
            block = out[sl]
            mask = block == r
            count = int(np.count_nonzero(mask))
            if count < 2 * params.min_region_size:
                continue
            # the median normal and range of a few thousand of the region's points are its own
            n_r, rng = _region_medians_kernel(
                pts[sl], nrm[sl], mask, max(1, count // _MEDIAN_SAMPLES)
            )
            robust = params.robust_layers or rng > params.robust_beyond_m
            found = _two_layers(pts[sl], n_r, mask, params, robust)
            if found is None:
                continue
            t, smooth = found
            # examined again (offsets of its own) when the offsets at hand already show a
            # further step in it, or (robust_layers) when it is large: a wall and the leaf in
            # it can hide behind the step to a ceiling beyond them
            part, again = _layer_parts_kernel(
                mask,
                smooth,
                t,
                params.min_region_size,
                params.layer_gap_m,
                robust,
                _REEXAMINE_POINTS if params.robust_layers else count + 1,
            )
            block[mask] = np.where(part[mask] >= 0, part[mask] + next_id, -1)
            created.extend((next_id + np.flatnonzero(again)).tolist())
            next_id += len(again)
            splits += 1
        todo = created
    return out, splits


@njit(cache=True)
def _bounding_boxes_kernel(labels: np.ndarray, n: int) -> np.ndarray:
    """Bounding box (n, 4: first row, last row + 1, first column, last column + 1) of each of
    the labels 0..n-1 in ``labels`` (h, w), ``ndimage.find_objects``'s slices; rows -1 for a
    label that does not occur."""
    h, w = labels.shape
    box = np.full((n, 4), -1, dtype=np.int64)
    for i in range(h):
        for j in range(w):
            r = labels[i, j]
            if r < 0 or r >= n:
                continue
            if box[r, 0] < 0:
                box[r, 0], box[r, 2], box[r, 3] = i, j, j + 1
            box[r, 1] = i + 1
            box[r, 2] = min(box[r, 2], j)
            box[r, 3] = max(box[r, 3], j + 1)
    return box


@njit(cache=True)
def _region_medians_kernel(
    block_pts: np.ndarray, block_nrm: np.ndarray, mask: np.ndarray, step: int
) -> tuple[np.ndarray, float]:
    """Median normal (3,) and median range (m) of every ``step``-th point of a region.

    ``block_pts`` (h, w, 3) and ``block_nrm`` (h, w, 3) are an image block, ``mask`` (h, w)
    the region in it; its points are taken in raster order. The medians are ``np.median``'s:
    per axis, the normal's in the normals' dtype (NaN as 0); the range in float64, as
    ``np.linalg.norm`` sums the squares.
    """
    h, w = mask.shape
    m = 0
    for i in range(h):
        for j in range(w):
            m += mask[i, j]
    k = (m + step - 1) // step
    comps = np.empty((3, k), dtype=block_nrm.dtype)
    rng = np.empty(k)
    seen = 0
    for i in range(h):
        for j in range(w):
            if not mask[i, j]:
                continue
            if seen % step == 0:
                q = seen // step
                for c in range(3):
                    v = block_nrm[i, j, c]
                    comps[c, q] = 0.0 if math.isnan(v) else v
                x = np.float64(block_pts[i, j, 0])
                y = np.float64(block_pts[i, j, 1])
                z = np.float64(block_pts[i, j, 2])
                rng[q] = math.sqrt(x * x + y * y + z * z)
            seen += 1
    n_r = np.empty(3, dtype=block_nrm.dtype)
    for c in range(3):
        n_r[c] = median_of(comps[c])
    return n_r, median_of(rng)


def _two_layers(
    block_pts: np.ndarray,
    n_r: np.ndarray,
    mask: np.ndarray,
    params: SegmentParams,
    robust: bool = False,
) -> tuple[float, np.ndarray] | None:
    """The threshold between the near and the far layer of the region ``mask`` (h, w) in an
    image block of points ``block_pts`` (h, w, 3), on the smoothed offsets (h, w; m) that part
    them, returned with it; None when its offsets do not part into two well separated groups.
    The near layer is the region's points whose smoothed offset is at most the threshold.

    Offsets are taken along the median ``n_r`` (3,) of the points' normals, which both layers
    share (a plane fitted to all the points tilts to pass between the layers). On quantized
    depth that median can be off by half a degree, and over a wall 4 m wide it spreads the
    wall's own offsets evenly over 4 cm, past a leaf recessed 4 cm behind it (and Otsu's
    threshold then cuts the wall itself). With ``robust`` (``robust_layers``, or a region
    further than ``robust_beyond_m``) the offsets along the median are smoothed
    (:func:`_smoothed_offsets_kernel`), the points moved to them, and the plane that best holds
    those within half ``layer_gap_m`` (:func:`_dominant_normal`) gives the normal instead.
    """
    n_r /= max(float(np.linalg.norm(n_r)), 1e-12)
    centred = _centred_kernel(block_pts, mask)
    # the offsets are numpy's (BLAS's) products, as the region's plane is everywhere else
    off = centred @ n_r
    den = _window_counts_kernel(mask)
    smooth, vals = _smoothed_offsets_kernel(off, mask, den)
    if robust:
        denoised = centred + (vals - off)[:, None] * n_r
        n_d = _dominant_normal(denoised, n_r, 0.5 * params.layer_gap_m)
        if n_d is not None:
            smooth, vals = _smoothed_offsets_kernel(centred @ n_d, mask, den)
    t = _parts_kernel(vals, params.min_region_size, params.layer_gap_m, robust)
    if math.isnan(t):
        return None
    return t, smooth


@njit(cache=True)
def _centred_kernel(block_pts: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The points (M, 3; m) of the region ``mask`` (h, w) in the block ``block_pts`` (h, w, 3),
    in raster order, less their mean (summed in order, as numpy sums along the first axis)."""
    h, w = mask.shape
    m = 0
    for i in range(h):
        for j in range(w):
            m += mask[i, j]
    out = np.empty((m, 3))
    q = 0
    for i in range(h):
        for j in range(w):
            if mask[i, j]:
                # element by element: numba's row assignment from a strided block is slow
                for c in range(3):
                    out[q, c] = block_pts[i, j, c]
                q += 1
    mean = column_means(out)
    for q in range(m):
        for c in range(3):
            out[q, c] -= mean[c]
    return out


@njit(cache=True)
def _window_counts_kernel(mask: np.ndarray) -> np.ndarray:
    """Share (h, w) of each 5 x 5 window of the grid ``mask`` (h, w) in it, at least 1e-9."""
    return np.maximum(box5_mean(mask.astype(np.float64)), 1e-9)


@njit(cache=True)
def _smoothed_offsets_kernel(
    off: np.ndarray, mask: np.ndarray, den: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The offsets ``off`` (M,; m) of a region's points, in raster order, averaged over 5 x 5
    windows of its grid ``mask`` (h, w), ``den`` (h, w) the share of each window in it
    (:func:`_window_counts_kernel`): a step stays, noise goes. Returns them as a grid (h, w; 0
    off the region) and at the region's points in raster order (M,)."""
    h, w = mask.shape
    grid = np.zeros((h, w))
    q = 0
    for i in range(h):
        for j in range(w):
            if mask[i, j]:
                grid[i, j] = off[q]
                q += 1
    mean = box5_mean(grid)
    vals = np.empty(q)
    q = 0
    for i in range(h):
        for j in range(w):
            if mask[i, j]:
                mean[i, j] = mean[i, j] / den[i, j]
                vals[q] = mean[i, j]
                q += 1
            else:
                mean[i, j] = 0.0
    return mean, vals


@njit(cache=True)
def _parts_kernel(vals: np.ndarray, min_size: int, gap_m: float, robust: bool) -> float:
    """Otsu's threshold of smoothed offsets ``vals`` (M,; m) when it parts them into two groups
    of ``min_size`` at least ``gap_m`` and ``_SPLIT_SEPARATION`` apart (Ashman's D; with
    ``robust`` on medians, and spreads from median absolute deviations), else NaN."""
    if vals.shape[0] < 2 * min_size:
        return np.nan
    t = _otsu_kernel(vals)
    lo, hi = vals[vals <= t], vals[vals > t]
    if lo.shape[0] < min_size or hi.shape[0] < min_size:
        return np.nan
    if robust:
        # medians and median absolute deviations: a region also holds the jamb's and the
        # floor's points round its edges, whose offsets spread between and beyond the layers
        m_lo, m_hi = median_of(lo), median_of(hi)
        s_lo = _MAD_TO_SIGMA * median_of(np.abs(lo - m_lo))
        s_hi = _MAD_TO_SIGMA * median_of(np.abs(hi - m_hi))
        gap = m_hi - m_lo
        spread = math.sqrt((s_lo * s_lo + s_hi * s_hi) / 2) + 1e-12
    else:
        mean_lo, var_lo = mean_var(lo)
        mean_hi, var_hi = mean_var(hi)
        gap = mean_hi - mean_lo
        spread = math.sqrt((var_lo + var_hi) / 2) + 1e-12
    if gap < gap_m or gap / spread < _SPLIT_SEPARATION:
        return np.nan
    return t


@njit(cache=True)
def _layer_parts_kernel(
    mask: np.ndarray,
    smooth: np.ndarray,
    t: float,
    min_size: int,
    gap_m: float,
    robust: bool,
    big: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The parts of the region ``mask`` (h, w) parted at the threshold ``t`` of its smoothed
    offsets ``smooth`` (h, w; m): the image-connected (8-neighbour) patches of ``min_size``
    points or more of its near layer (offset at most ``t``), then of its far layer, each layer's
    in the order ``ndimage.label`` numbers them (of their first point in raster order).

    Returns each point's part (h, w; -1 for none) and, per part, whether it is examined again:
    it holds ``big`` points or more, or its own offsets part again (:func:`_parts_kernel` with
    ``gap_m`` and ``robust``).
    """
    h, w = mask.shape
    n = h * w
    layer = np.full(n, -1, dtype=np.int64)
    for i in range(h):
        for j in range(w):
            if mask[i, j]:
                layer[i * w + j] = 0 if smooth[i, j] <= t else 1
    parent = np.arange(n)
    for i in range(h):
        for j in range(w):
            a = i * w + j
            if layer[a] < 0:
                continue
            # the neighbours before it in raster order: left, and the three above
            for di, dj in ((0, -1), (-1, -1), (-1, 0), (-1, 1)):
                i2, j2 = i + di, j + dj
                if 0 <= i2 and 0 <= j2 < w and layer[i2 * w + j2] == layer[a]:
                    ra, rb = find_root(parent, a), find_root(parent, i2 * w + j2)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
    size = np.zeros(n, dtype=np.int64)
    for a in range(n):
        if layer[a] >= 0:
            size[find_root(parent, a)] += 1
    part_of_root = np.full(n, -1, dtype=np.int64)
    start = [0]  # part p's offsets are vals[start[p]:start[p + 1]]
    for which in range(2):
        for a in range(n):
            # a root is its component's first point: the components come in raster order
            if layer[a] == which and parent[a] == a and size[a] >= min_size:
                part_of_root[a] = len(start) - 1
                start.append(start[-1] + size[a])
    n_parts = len(start) - 1
    part = np.full((h, w), -1, dtype=np.int64)
    vals = np.empty(start[-1])
    fill = np.array(start[:-1])
    for i in range(h):
        for j in range(w):
            a = i * w + j
            if layer[a] >= 0:
                p = part_of_root[find_root(parent, a)]
                part[i, j] = p
                if p >= 0:
                    vals[fill[p]] = smooth[i, j]
                    fill[p] += 1
    again = np.zeros(n_parts, dtype=np.bool_)
    for p in range(n_parts):
        again[p] = start[p + 1] - start[p] >= big or not math.isnan(
            _parts_kernel(vals[start[p] : start[p + 1]], min_size, gap_m, robust)
        )
    return part, again


def _dominant_normal(pts: np.ndarray, guess: np.ndarray, band: float) -> np.ndarray | None:
    """Normal (3,) of the plane that best holds points of ``pts`` (M, 3) within ``band`` (least
    sum of squared distances truncated at ``band``: MSAC, Torr and Zisserman 2000), of
    ``_LAYER_HYPOTHESES`` planes through three points within 20 degrees of ``guess``, refitted
    by least squares to the points in its band (of ``_REFIT_POINTS`` or so spread over the
    region); None when no hypothesis qualifies."""
    if len(pts) < 3:
        return None
    rng = np.random.default_rng(len(pts))
    sample = pts[rng.choice(len(pts), min(len(pts), _LAYER_SAMPLES), replace=False)]
    tri = rng.integers(0, len(pts), size=(_LAYER_HYPOTHESES, 3))
    normals = np.cross(pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals = normals[ok] / norms[ok, None]
    # flipping a normal's sign flips its product with guess exactly
    along = normals @ guess
    normals *= np.sign(along)[:, None]
    keep = np.abs(along) > _LAYER_COS
    if not keep.any():
        return None
    normals, origins = normals[keep], pts[tri[ok][keep, 0]]
    offsets = -np.einsum("ij,ij->i", normals, origins)
    # MSAC's truncated square, not a count: a plane tilted across two layers can hold as many
    # points within the band as either layer's own plane, spread over it rather than on it
    cost = np.minimum((sample @ normals.T + offsets) ** 2, band * band).sum(axis=0)
    best = int(np.argmin(cost))
    n, off = normals[best], float(offsets[best])
    some = pts[:: max(1, len(pts) // _REFIT_POINTS)]
    for _ in range(_NORMAL_REFITS):
        on, c = _band_rows_kernel(some, some @ n, off, band)
        if len(on) < 3:
            return None
        _, vecs = np.linalg.eigh((on - c).T @ (on - c))
        n = vecs[:, 0] if vecs[:, 0] @ guess >= 0 else -vecs[:, 0]
        off = -float(n @ c)
    return n


@njit(cache=True)
def _band_rows_kernel(
    pts: np.ndarray, proj: np.ndarray, off: float, band: float
) -> tuple[np.ndarray, np.ndarray]:
    """The rows (K, 3) of ``pts`` (M, 3) within ``band`` of the plane ``proj + off = 0``
    (``proj`` (M,) their products with its normal), in order, and their mean (3,), summed in
    order as numpy sums along the first axis (NaN when there are none)."""
    m = 0
    for i in range(proj.shape[0]):
        if abs(proj[i] + off) < band:
            m += 1
    on = np.empty((m, 3))
    q = 0
    for i in range(proj.shape[0]):
        if abs(proj[i] + off) < band:
            for c in range(3):
                on[q, c] = pts[i, c]
            q += 1
    return on, column_means(on)
