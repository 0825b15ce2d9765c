"""Region-growing plane segmentation (stage ``segment``).

Two modes over the same criterion as PCL's ``RegionGrowing`` (the method's implementation):
a neighbour joins a region when the angle between its normal and the current point's is under
``smoothness_deg``, and it keeps growing the region (becomes a seed) when its curvature is
under ``curvature``.

- **classic** is that algorithm as written: seeds in ascending curvature, breadth-first growth
  over the k nearest neighbours, one point at a time. Faithful, and seconds per scan.
- **fast** (default) computes the same regions as connected components of the neighbour
  graph whose edges pass the criterion (with every point a seed, which the method's curvature
  threshold of 1.0 makes it, growth from any seed reaches exactly its connected component),
  on the image grid for organized scans or the kNN graph otherwise. It adds one criterion the
  method lacks: neighbours more than ``edge_base_m + edge_quad * range²`` off each other's
  tangent plane are not joined, so a door leaf recessed behind its wall is not grown into it.

Then two repairs of what the method's parameters do to real depth data (``docs/method.md``):
``split_layers`` splits a region holding two parallel layers (a recess the per-pixel test
could not separate under noise), and ``merge_coplanar`` merges touching coplanar regions that
depth quantization broke apart. A third, ``facing_layers``, gathers the obliquely seen points
no region took into layers of constant depth along the aligned x axis; the coplanar merge runs
again after it, since such a layer often continues a region beside it. Regions smaller than
``min_region_size`` are dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from rbcdd.normals import NormalsResult, smallest_eigvecs
from rbcdd.params import SegmentParams

_MERGE_REACH_PX = 6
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


@dataclass(frozen=True)
class SegmentResult:
    """Region labels of the normals stage's points.

    Attributes
    ----------
    labels : (h, w) or (N,) int32; region id, or -1 for points in no region.
    n_regions : number of regions, ids 0..n_regions-1 by decreasing size.
    sizes : (n_regions,) int points per region.
    mode : "fast" or "classic".
    reason : why there are no regions, or "" when there are.
    n_split, n_merged : how many layer splits and coplanar merges were made.
    """

    labels: np.ndarray
    n_regions: int
    sizes: np.ndarray
    mode: str
    reason: str = ""
    n_split: int = 0
    n_merged: int = 0


def edge_tolerance(rng: np.ndarray, params: SegmentParams) -> np.ndarray:
    """Tangent-plane distance (m) beyond which neighbours at range ``rng`` (m) are not joined."""
    return params.edge_base_m + params.edge_quad * rng * rng


def _passing_edges(
    pts: np.ndarray,
    nrm: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    params: SegmentParams,
    tangent: bool,
) -> np.ndarray:
    cos_th = math.cos(math.radians(params.smoothness_deg))
    na, nb = nrm[a], nrm[b]
    ok = np.einsum("ij,ij->i", na, nb) > cos_th
    if tangent:
        d = pts[b] - pts[a]
        rng = np.linalg.norm(pts[a], axis=1)
        tol = edge_tolerance(rng, params)
        ok &= np.abs(np.einsum("ij,ij->i", na, d)) < tol
        ok &= np.abs(np.einsum("ij,ij->i", nb, d)) < tol
    return ok


def _components(
    n: int, a: np.ndarray, b: np.ndarray, node_ok: np.ndarray, seedable: np.ndarray
) -> np.ndarray:
    """Labels of the growth: components over seed-seed edges, non-seeds joining a seed."""
    both = seedable[a] & seedable[b]
    graph = coo_matrix((np.ones(int(both.sum()), dtype=np.int8), (a[both], b[both])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    labels = np.where(node_ok & seedable, comp, -1).astype(np.int64)
    # a point that may not grow still joins the region of a seed next to it
    for x, y in ((a, b), (b, a)):
        join = seedable[x] & ~seedable[y] & node_ok[y] & (labels[y] < 0)
        labels[y[join]] = labels[x[join]]
    return labels


@njit(cache=True)
def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


@njit(cache=True)
def _grid_growth_kernel(
    pts: np.ndarray,
    nrm: np.ndarray,
    valid: np.ndarray,
    seedable: np.ndarray,
    cos_th: float,
    edge_base_m: float,
    edge_quad: float,
) -> np.ndarray:
    """:func:`_passing_edges` and :func:`_components` over the 4-connected grid (as
    organized-cloud segmenters grow), in one pass.

    Edges are visited as the edge list of every right neighbour, then every lower one, row by
    row, would list them, so a point that may not grow joins the same seed's region as
    :func:`_components` makes it: the last one over a passing edge from the smaller index,
    else the last from the larger. Components are numbered in the order of their smallest
    point index, as scipy's are.
    """
    h, w = valid.shape
    n = h * w
    parent = np.arange(n)
    from_lower = np.full(n, -1)
    from_upper = np.full(n, -1)
    for dr, dc in ((0, 1), (1, 0)):
        for i in range(h - dr):
            for j in range(w - dc):
                i2, j2 = i + dr, j + dc
                if not (valid[i, j] and valid[i2, j2]):
                    continue
                ax, ay, az = nrm[i, j, 0], nrm[i, j, 1], nrm[i, j, 2]
                bx, by, bz = nrm[i2, j2, 0], nrm[i2, j2, 1], nrm[i2, j2, 2]
                if not ax * bx + ay * by + az * bz > cos_th:
                    continue
                px, py, pz = pts[i, j, 0], pts[i, j, 1], pts[i, j, 2]
                dx, dy, dz = pts[i2, j2, 0] - px, pts[i2, j2, 1] - py, pts[i2, j2, 2] - pz
                rng = math.sqrt(px * px + py * py + pz * pz)
                tol = edge_base_m + edge_quad * rng * rng
                if not (
                    abs(ax * dx + ay * dy + az * dz) < tol
                    and abs(bx * dx + by * dy + bz * dz) < tol
                ):
                    continue
                a, b = i * w + j, i2 * w + j2
                seed_a, seed_b = seedable[i, j], seedable[i2, j2]
                if seed_a and seed_b:
                    ra, rb = _find(parent, a), _find(parent, b)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
                elif seed_a:
                    from_lower[b] = a
                elif seed_b:
                    from_upper[a] = b
    labels = np.full(n, -1)
    comp_id = np.full(n, -1)
    count = 0
    for i in range(n):
        if valid.flat[i] and seedable.flat[i]:
            r = _find(parent, i)
            if comp_id[r] < 0:
                comp_id[r] = count
                count += 1
            labels[i] = comp_id[r]
    for y in range(n):
        if from_lower[y] >= 0:
            labels[y] = labels[from_lower[y]]
    for y in range(n):
        if labels[y] < 0 and from_upper[y] >= 0:
            labels[y] = labels[from_upper[y]]
    return labels.reshape(h, w)


def _relabel(labels: np.ndarray, min_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Drop regions below ``min_size``; renumber the rest 0.. by decreasing size."""
    flat = np.ascontiguousarray(labels).ravel()
    counts = _label_counts(flat)
    if not counts.any():
        return np.full(labels.shape, -1, dtype=np.int32), np.zeros(0, dtype=np.int64)
    kept = np.flatnonzero(counts >= min_size)
    order = kept[np.argsort(-counts[kept], kind="stable")]
    new_id = np.full(len(counts), -1, dtype=np.int64)
    new_id[order] = np.arange(len(order))
    return _map_labels(flat, new_id).reshape(labels.shape), counts[order]


@njit(cache=True)
def _label_counts(flat: np.ndarray) -> np.ndarray:
    """``np.bincount`` of the labels >= 0 (empty when there are none)."""
    top = -1
    for v in flat:
        top = max(top, v)
    counts = np.zeros(top + 1, dtype=np.int64)
    for v in flat:
        if v >= 0:
            counts[v] += 1
    return counts


@njit(cache=True)
def _map_labels(flat: np.ndarray, new_id: np.ndarray) -> np.ndarray:
    """int32 ``new_id[label]`` for labels >= 0, -1 elsewhere."""
    out = np.empty(flat.shape[0], dtype=np.int32)
    for i in range(flat.shape[0]):
        out[i] = new_id[flat[i]] if flat[i] >= 0 else -1
    return out


@njit(cache=True)
def _region_moments(pts: np.ndarray, labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean (n, 3) and covariance (n, 3, 3) of the points of each of n regions.

    Sums run in point order, as ``np.bincount`` adds its weights; a region without points
    gets zeros. Points labelled -1 (or n and above) are ignored.
    """
    cnt = np.zeros(n)
    mean = np.zeros((n, 3))
    for i in range(labels.shape[0]):
        r = labels[i]
        if 0 <= r < n:
            cnt[r] += 1.0
            for k in range(3):
                mean[r, k] += np.float64(pts[i, k])
    for r in range(n):
        c = max(cnt[r], 1.0)
        cnt[r] = c
        for k in range(3):
            mean[r, k] /= c
    cov = np.zeros((n, 3, 3))
    for i in range(labels.shape[0]):
        r = labels[i]
        if 0 <= r < n:
            dx = np.float64(pts[i, 0]) - mean[r, 0]
            dy = np.float64(pts[i, 1]) - mean[r, 1]
            dz = np.float64(pts[i, 2]) - mean[r, 2]
            cov[r, 0, 0] += dx * dx
            cov[r, 0, 1] += dx * dy
            cov[r, 0, 2] += dx * dz
            cov[r, 1, 1] += dy * dy
            cov[r, 1, 2] += dy * dz
            cov[r, 2, 2] += dz * dz
    for r in range(n):
        for a in range(3):
            for b in range(a, 3):
                cov[r, a, b] /= cnt[r]
                cov[r, b, a] = cov[r, a, b]
    return mean, cov


def region_planes(
    pts: np.ndarray, labels: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA plane of each region: ``(normals (n, 3), centroids (n, 3), rms (n,))``."""
    mean, cov = _region_moments(
        np.ascontiguousarray(pts.reshape(-1, 3)), np.ascontiguousarray(labels.ravel()), n
    )
    evals, normals = smallest_eigvecs(cov)
    flip = np.einsum("ij,ij->i", normals, mean) > 0
    normals[flip] *= -1
    return normals, mean, np.sqrt(np.clip(evals[:, 0], 0.0, None))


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
        # np.histogram's bin of x: scaled, then corrected within an ulp of an edge
        k = int((x - first) / (last - first) * nb)
        if k == nb:
            k -= 1
        if x < edges[k]:
            k -= 1
        if x >= edges[k + 1] and k != nb - 1:
            k += 1
        hist[k] += 1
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


def _facing_layers_grid(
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
    w = labels.shape[1]
    # every left-over point, spent or not, is what a peak's prominence is judged against
    unspent = np.ones(len(idx), dtype=bool)
    out = labels.copy()
    flat_out = out.ravel()
    next_id = int(out.max()) + 1
    added = 0
    for _ in range(_FACING_MAX_LAYERS):
        xs = xp[unspent]
        if len(xs) < params.min_region_size:
            break
        bins = np.arange(xs.min(), xs.max() + 2 * _FACING_BIN_M, _FACING_BIN_M)
        hist, edges = np.histogram(xs, bins=bins)
        hist = np.convolve(hist, np.ones(3), mode="same")
        k = int(np.argmax(hist))
        if hist[k] < params.min_region_size:
            break
        peak = float(edges[k] + _FACING_BIN_M / 2)
        dist = np.abs(xp - peak)
        near = unspent & (dist < tp)
        unspent &= ~near  # whatever happens, this peak is spent
        # a layer stands out of its surroundings in x; a surface whose x runs through a range
        # fills the shoulders beside the peak as densely as the peak itself
        t = float(np.median(tp[near])) if near.any() else _FACING_TOL_M
        core = int((dist < 0.5 * t).sum())
        shoulder = int(((dist >= 0.5 * t) & (dist < 1.5 * t)).sum())
        if core < _FACING_PROMINENCE * shoulder or near.sum() < params.min_region_size:
            continue
        rr, cc = np.divmod(idx[near], w)
        r0, c0 = int(rr.min()), int(cc.min())
        crop = np.zeros((int(rr.max()) - r0 + 1, int(cc.max()) - c0 + 1), dtype=bool)
        crop[rr - r0, cc - c0] = True
        comp, _ = ndimage.label(crop, structure=np.ones((3, 3)))
        lab = comp[rr - r0, cc - c0]
        counts = np.bincount(lab)
        for c in np.flatnonzero(counts >= params.min_region_size):
            if c == 0:
                continue
            flat_out[idx[near][lab == c]] = next_id
            next_id += 1
            added += 1
    return out, added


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


def _split_layers_grid(
    pts: np.ndarray, nrm: np.ndarray, labels: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, int]:
    """Split grid regions that hold parallel layers at least ``layer_gap_m`` apart.

    Offsets are taken along the median of the region's point normals: both layers share it,
    while a plane fitted to the points tilts to pass between the layers. A region can hold
    more than two layers (a wall, the leaf recessed in it, and a strip of something else that
    leaked in, the ceiling beyond a corner the normals rounded), and one threshold parts only
    two: each part that still shows a step (and with ``robust_layers`` each large part) is
    examined again, up to ``_MAX_SPLIT_DEPTH`` times.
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
        objects = ndimage.find_objects(out + 1)
        created: list[int] = []
        for r in todo:
            sl = objects[r] if r < len(objects) else None
            if sl is None:
                continue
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
def _region_medians_kernel(
    block_pts: np.ndarray, block_nrm: np.ndarray, mask: np.ndarray, step: int
) -> tuple[np.ndarray, float]:
    """Median normal (3,) and median range (m) of every ``step``-th point of a region.

    ``block_pts`` (h, w, 3) and ``block_nrm`` (h, w, 3) are an image block, ``mask`` (h, w)
    the region in it; its points are taken in raster order. The medians are ``np.median``'s:
    per axis, the normal's in the normals' dtype; the range as ``np.linalg.norm`` sums the
    squares.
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
                    comps[c, q] = block_nrm[i, j, c]
                x, y, z = block_pts[i, j, 0], block_pts[i, j, 1], block_pts[i, j, 2]
                rng[q] = math.sqrt(x * x + y * y + z * z)
            seen += 1
    n_r = np.empty(3, dtype=block_nrm.dtype)
    for c in range(3):
        n_r[c] = _median(comps[c])
    return n_r, _median(rng)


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
    smooth = _smoothed_offsets_kernel(off, mask, den)
    if robust:
        denoised = centred + (smooth[mask] - off)[:, None] * n_r
        n_d = _dominant_normal(denoised, n_r, 0.5 * params.layer_gap_m)
        if n_d is not None:
            smooth = _smoothed_offsets_kernel(centred @ n_d, mask, den)
    t = _region_parts_kernel(smooth, mask, params.min_region_size, params.layer_gap_m, robust)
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
                out[q] = block_pts[i, j]
                q += 1
    mean = np.zeros(3)
    for q in range(m):
        for c in range(3):
            mean[c] += out[q, c]
    for c in range(3):
        mean[c] /= m
    for q in range(m):
        for c in range(3):
            out[q, c] -= mean[c]
    return out


@njit(cache=True)
def _region_parts_kernel(
    smooth: np.ndarray, mask: np.ndarray, min_size: int, gap_m: float, robust: bool
) -> float:
    """:func:`_parts_kernel` of the smoothed offsets ``smooth`` (h, w; m) of the region ``mask``
    (h, w), taken in raster order."""
    h, w = mask.shape
    vals = np.empty(h * w)
    m = 0
    for i in range(h):
        for j in range(w):
            if mask[i, j]:
                vals[m] = smooth[i, j]
                m += 1
    return _parts_kernel(vals[:m], min_size, gap_m, robust)


@njit(cache=True)
def _box5_kernel(grid: np.ndarray) -> np.ndarray:
    """``ndimage.uniform_filter(grid, size=5, mode="constant")`` of a float64 grid (h, w), bit
    for bit: scipy's running sum along each line, zero-padded, divided by 5 at every step,
    columns first, then rows."""
    h, w = grid.shape
    tmp = np.empty((h, w))
    buf = np.zeros(max(h, w) + 4)  # two zeros either side of a line
    for j in range(w):
        for i in range(h):
            buf[i + 2] = grid[i, j]
        s = 0.0
        for k in range(5):
            s += buf[k]
        tmp[0, j] = s / 5
        for i in range(1, h):
            s += buf[i + 4] - buf[i - 1]
            tmp[i, j] = s / 5
    buf[:] = 0.0
    out = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            buf[j + 2] = tmp[i, j]
        s = 0.0
        for k in range(5):
            s += buf[k]
        out[i, 0] = s / 5
        for j in range(1, w):
            s += buf[j + 4] - buf[j - 1]
            out[i, j] = s / 5
    return out


@njit(cache=True)
def _window_counts_kernel(mask: np.ndarray) -> np.ndarray:
    """Share (h, w) of each 5 x 5 window of the grid ``mask`` (h, w) in it, at least 1e-9."""
    return np.maximum(_box5_kernel(mask.astype(np.float64)), 1e-9)


@njit(cache=True)
def _smoothed_offsets_kernel(off: np.ndarray, mask: np.ndarray, den: np.ndarray) -> np.ndarray:
    """The offsets ``off`` (M,; m) of a region's points, in raster order, averaged over 5 x 5
    windows of its grid ``mask`` (h, w), ``den`` (h, w) the share of each window in it
    (:func:`_window_counts_kernel`), as a grid (h, w), 0 off the region: a step stays, noise
    goes."""
    h, w = mask.shape
    grid = np.zeros((h, w))
    q = 0
    for i in range(h):
        for j in range(w):
            if mask[i, j]:
                grid[i, j] = off[q]
                q += 1
    mean = _box5_kernel(grid)
    for i in range(h):
        for j in range(w):
            mean[i, j] = mean[i, j] / den[i, j] if mask[i, j] else 0.0
    return mean


@njit(cache=True)
def _pairwise_sum(a: np.ndarray) -> float:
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
def _mean_var(a: np.ndarray) -> tuple[float, float]:
    """``a.mean()`` and ``a.var()`` of float64 ``a`` (M,), M >= 1, bit for bit."""
    n = a.shape[0]
    mean = _pairwise_sum(a) / n
    sq = np.empty(n)
    for i in range(n):
        d = a[i] - mean
        sq[i] = d * d
    return mean, _pairwise_sum(sq) / n


@njit(cache=True)
def _median(a: np.ndarray) -> float:
    """``np.median`` of ``a`` (M,), M >= 1: the middle value, or the mean of the middle two
    added in ``a``'s dtype."""
    # selection, not a sort: numba's sort is many times slower than numpy's
    k = a.shape[0]
    part = np.partition(a, k // 2)
    upper = part[k // 2]
    return upper if k % 2 else (part[: k // 2].max() + upper) / 2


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
        m_lo, m_hi = _median(lo), _median(hi)
        s_lo = _MAD_TO_SIGMA * _median(np.abs(lo - m_lo))
        s_hi = _MAD_TO_SIGMA * _median(np.abs(hi - m_hi))
        gap = m_hi - m_lo
        spread = math.sqrt((s_lo * s_lo + s_hi * s_hi) / 2) + 1e-12
    else:
        mean_lo, var_lo = _mean_var(lo)
        mean_hi, var_hi = _mean_var(hi)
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
                    ra, rb = _find(parent, a), _find(parent, i2 * w + j2)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
    size = np.zeros(n, dtype=np.int64)
    for a in range(n):
        if layer[a] >= 0:
            size[_find(parent, a)] += 1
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
                p = part_of_root[_find(parent, a)]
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
    normals *= np.sign(normals @ guess)[:, None]
    keep = normals @ guess > _LAYER_COS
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
        on = some[np.abs(some @ n + off) < band]
        if len(on) < 3:
            return None
        c = on.mean(axis=0)
        _, vecs = np.linalg.eigh((on - c).T @ (on - c))
        n = vecs[:, 0] if vecs[:, 0] @ guess >= 0 else -vecs[:, 0]
        off = -float(n @ c)
    return n


class _UnionFind:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, i: int, j: int) -> bool:
        ri, rj = self.find(i), self.find(j)
        if ri == rj:
            return False
        self.parent[max(ri, rj)] = min(ri, rj)
        return True


def _merge(
    pts: np.ndarray, labels: np.ndarray, pairs: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, int]:
    """Merge touching regions whose planes agree in angle and offset."""
    n = int(labels.max()) + 1
    if n <= 1 or len(pairs) == 0:
        return labels, 0
    normals, centroids, _ = region_planes(pts.reshape(-1, 3), labels.ravel(), n)
    cos_th = math.cos(math.radians(params.merge_angle_deg))
    uf = _UnionFind(n)
    merged = 0
    for i, j in pairs:
        if abs(float(normals[i] @ normals[j])) < cos_th:
            continue
        d_ij = abs(float((centroids[j] - centroids[i]) @ normals[i]))
        d_ji = abs(float((centroids[i] - centroids[j]) @ normals[j]))
        if max(d_ij, d_ji) < max(params.layer_gap_m, 1e-3) and uf.union(int(i), int(j)):
            merged += 1
    if not merged:
        return labels, 0
    root = np.array([uf.find(i) for i in range(n)])
    return np.where(labels >= 0, root[np.maximum(labels, 0)], -1), merged


def _grid_touching_pairs(labels: np.ndarray) -> np.ndarray:
    """Pairs of region ids that touch, across a band of unsegmented pixels up to a few wide."""
    pairs = _touching_kernel(np.ascontiguousarray(labels), _MERGE_REACH_PX)
    return pairs.astype(labels.dtype)


@njit(cache=True)
def _nearest_labelled_kernel(labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column (h, w) of each pixel's nearest labelled (>= 0) pixel of ``labels`` (h, w),
    as ``ndimage.distance_transform_edt(labels < 0, return_indices=True)`` picks it among equally
    near ones; row -1 everywhere when no pixel is labelled.

    Maurer, Qi and Raghavan's linear-time transform, as scipy runs it: the nearest labelled
    pixel of each column (the upper of two as near), then along each row the lower envelope of
    those columns' distance parabolas. The distances compared are small integers, exact.
    """
    h, w = labels.shape
    row = np.full((h, w), -1, dtype=np.int64)
    col = np.zeros((h, w), dtype=np.int64)
    g = np.empty(max(h, w), dtype=np.int64)
    for j in range(w):
        m = 0
        for i in range(h):
            if labels[i, j] >= 0:
                g[m] = i
                m += 1
        if m == 0:
            continue
        k = 0
        for i in range(h):
            d1 = (g[k] - i) * (g[k] - i)
            while k < m - 1 and not d1 <= (g[k + 1] - i) * (g[k + 1] - i):
                k += 1
                d1 = (g[k] - i) * (g[k] - i)
            row[i, j], col[i, j] = g[k], j
    fr = np.empty(w, dtype=np.int64)
    fc = np.empty(w, dtype=np.int64)
    for i in range(h):
        for j in range(w):
            fr[j], fc[j] = row[i, j], col[i, j]
        top = -1
        for j in range(w):
            if fr[j] < 0:
                continue
            wr = (fr[j] - i) * (fr[j] - i)
            while top >= 1:
                v, u = g[top], g[top - 1]
                a = fc[v] - fc[u]
                b = fc[j] - fc[v]
                c = a + b
                ur = (fr[u] - i) * (fr[u] - i)
                vr = (fr[v] - i) * (fr[v] - i)
                if c * vr - b * ur - a * wr - a * b * c <= 0:
                    break
                top -= 1
            top += 1
            g[top] = j
        if top < 0:
            continue
        k = 0
        for j in range(w):
            d1 = (fr[g[k]] - i) ** 2 + (fc[g[k]] - j) ** 2
            while k < top:
                d2 = (fr[g[k + 1]] - i) ** 2 + (fc[g[k + 1]] - j) ** 2
                if d1 <= d2:
                    break
                d1 = d2
                k += 1
            row[i, j], col[i, j] = fr[g[k]], fc[g[k]]
    return row, col


@njit(cache=True)
def _touching_kernel(labels: np.ndarray, reach: int) -> np.ndarray:
    """Sorted unique (P, 2) pairs ``a < b`` of labels that meet between 4-neighbours once each
    unlabelled pixel within ``reach`` pixels (Euclidean) takes its nearest labelled pixel's
    label (:func:`_nearest_labelled_kernel`)."""
    ii, jj = _nearest_labelled_kernel(labels)
    h, w = labels.shape
    near = np.full((h, w), -1, dtype=np.int64)
    top = -1
    for i in range(h):
        for j in range(w):
            di, dj = ii[i, j] - i, jj[i, j] - j
            if ii[i, j] >= 0 and di * di + dj * dj <= reach * reach:
                near[i, j] = labels[ii[i, j], jj[i, j]]
                top = max(top, near[i, j])
    touch = np.zeros((top + 1, top + 1), dtype=np.bool_)
    count = 0
    for i in range(h):
        for j in range(w):
            x = near[i, j]
            if x < 0:
                continue
            for y in (near[i, j + 1] if j + 1 < w else -1, near[i + 1, j] if i + 1 < h else -1):
                if y >= 0 and y != x:
                    a, b = min(x, y), max(x, y)
                    if not touch[a, b]:
                        touch[a, b] = True
                        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    k = 0
    for a in range(top + 1):
        for b in range(a + 1, top + 1):
            if touch[a, b]:
                out[k, 0], out[k, 1] = a, b
                k += 1
    return out


def classic_region_growing(
    pts: np.ndarray,
    nrm: np.ndarray,
    curvature: np.ndarray,
    neighbors: np.ndarray,
    params: SegmentParams,
) -> np.ndarray:
    """PCL's seeded region growing, point by point (labels, -1 for none)."""
    n = len(pts)
    cos_th = math.cos(math.radians(params.smoothness_deg))
    labels = np.full(n, -1, dtype=np.int64)
    order = np.argsort(curvature, kind="stable")
    nbr = neighbors.tolist()
    nrm_l = nrm.astype(np.float64)
    seedable = (curvature < params.curvature).tolist() if params.curvature < 1.0 else [True] * n
    current = 0
    for seed in order.tolist():
        if labels[seed] >= 0:
            continue
        labels[seed] = current
        stack = [seed]
        while stack:
            p = stack.pop()
            cand = [q for q in nbr[p] if labels[q] < 0]
            if not cand:
                continue
            dots = nrm_l[cand] @ nrm_l[p]
            for q, dot in zip(cand, dots.tolist(), strict=True):
                if dot > cos_th and labels[q] < 0:
                    labels[q] = current
                    if seedable[q]:
                        stack.append(q)
        current += 1
    return labels


def segment_planes(normals: NormalsResult, params: SegmentParams) -> SegmentResult:
    """Segment the normals stage's points into planar regions.

    Parameters
    ----------
    normals : output of :func:`rbcdd.normals.estimate_normals`.
    params : the stage's parameters.
    """
    valid = normals.valid
    if not valid.any():
        return SegmentResult(
            np.full(valid.shape, -1, np.int32), 0, np.zeros(0, int), params.mode, "no valid points"
        )
    pts = normals.points.reshape(-1, 3).astype(np.float64)
    nrm = np.nan_to_num(normals.normals.reshape(-1, 3).astype(np.float64), copy=False)
    curv = np.nan_to_num(normals.curvature.reshape(-1), nan=1.0)
    node_ok = valid.reshape(-1)
    n = len(pts)
    if params.mode == "classic":
        idx = np.flatnonzero(node_ok)
        sub_nbrs = normals.neighbors
        if sub_nbrs is None or sub_nbrs.shape[1] != min(params.neighbors, len(idx)):
            from scipy.spatial import cKDTree

            k = min(params.neighbors, len(idx))
            _, sub_nbrs = cKDTree(pts[idx]).query(pts[idx], k=k, workers=-1)
        lab = classic_region_growing(pts[idx], nrm[idx], curv[idx], np.asarray(sub_nbrs), params)
        labels = np.full(n, -1, dtype=np.int64)
        labels[idx] = lab
        a = b = np.zeros(0, dtype=np.int64)
    elif normals.organized:
        a = b = np.zeros(0, dtype=np.int64)
        labels = _grid_growth_kernel(
            pts.reshape(*valid.shape, 3),
            nrm.reshape(*valid.shape, 3),
            valid,
            (curv <= params.curvature).reshape(valid.shape),
            math.cos(math.radians(params.smoothness_deg)),
            params.edge_base_m,
            params.edge_quad,
        )
    else:
        nb = np.asarray(normals.neighbors)
        a = np.repeat(np.arange(n), nb.shape[1] - 1)
        b = nb[:, 1:].ravel()
        keep = node_ok[a] & node_ok[b]
        a, b = a[keep], b[keep]
        ok = _passing_edges(pts, nrm, a, b, params, tangent=True)
        seedable = curv <= params.curvature
        labels = _components(n, a[ok], b[ok], node_ok, seedable)
    labels, _ = _relabel(labels.reshape(valid.shape), params.min_region_size)
    n_split = n_merged = 0
    if params.mode == "fast" and normals.organized:
        if params.split_layers:
            labels, n_split = _split_layers_grid(
                pts.reshape(normals.points.shape),
                nrm.reshape(normals.normals.shape).astype(normals.normals.dtype),  # NaN as 0
                labels,
                params,
            )
            labels, _ = _relabel(labels, params.min_region_size)
        if params.merge_coplanar:
            labels, n_merged = _merge(pts, labels, _grid_touching_pairs(labels), params)
            labels, _ = _relabel(labels, params.min_region_size)
        if params.facing_layers:
            labels, n_layers = _facing_layers_grid(normals.points, labels, valid, params)
            if params.merge_coplanar and n_layers:
                # a layer gathered from the left-over points may continue a region beside it
                # (the leaf's strip above and below a band the normals blended)
                labels, more = _merge(pts, labels, _grid_touching_pairs(labels), params)
                n_merged += more
    elif params.mode == "fast" and params.merge_coplanar and len(a):
        la, lb = labels[a], labels[b]
        diff = (la != lb) & (la >= 0) & (lb >= 0)
        pairs = np.unique(
            np.stack([np.minimum(la[diff], lb[diff]), np.maximum(la[diff], lb[diff])], 1), axis=0
        )
        labels, n_merged = _merge(pts, labels, pairs, params)
        labels, _ = _relabel(labels, params.min_region_size)
    labels, sizes = _relabel(labels, params.min_region_size)
    count = len(sizes)
    reason = "" if count else f"no region reached min_region_size ({params.min_region_size} points)"
    return SegmentResult(
        labels.astype(np.int32), count, sizes, params.mode, reason, n_split, n_merged
    )
