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
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from rbcdd.layers import facing_layers_grid, find_root, split_layers_grid
from rbcdd.normals import NormalsResult, smallest_eigvecs
from rbcdd.params import SegmentParams

_MERGE_REACH_PX = 6
_FLOAT64_MAX = float(np.finfo(np.float64).max)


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
def _finite(v: float) -> float:
    """``np.nan_to_num`` of a value cast to float64: NaN as 0, an infinity as the largest
    float64 of its sign."""
    x = np.float64(v)
    if math.isnan(x):
        return 0.0
    if math.isinf(x):
        return _FLOAT64_MAX if x > 0 else -_FLOAT64_MAX
    return x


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

    ``pts`` (h, w, 3; m) and ``nrm`` (h, w, 3) are taken in float64, the normals with NaN as 0
    (:func:`_finite`), as the edge list's test takes them.
    Edges are visited as the edge list of every right neighbour, then every lower one, row by
    row, would list them, so a point that may not grow joins the same seed's region as
    :func:`_components` makes it: the last one over a passing edge from the smaller index,
    else the last from the larger. Components are numbered in the order of their smallest
    point index, as scipy's are.
    """
    h, w = valid.shape
    n = h * w
    # two image-sized int32 arrays, not five of int64: fresh memory costs about as much as
    # the pass itself
    parent = np.arange(n, dtype=np.int32)
    # the seed a point that may not grow joins: >= 0 from the smaller index, which wins,
    # -2 - b from the larger index b, -1 none
    join = np.full(n, -1, dtype=np.int32)
    for dr, dc in ((0, 1), (1, 0)):
        for i in range(h - dr):
            for j in range(w - dc):
                i2, j2 = i + dr, j + dc
                if not (valid[i, j] and valid[i2, j2]):
                    continue
                ax, ay, az = _finite(nrm[i, j, 0]), _finite(nrm[i, j, 1]), _finite(nrm[i, j, 2])
                bx, by, bz = (
                    _finite(nrm[i2, j2, 0]),
                    _finite(nrm[i2, j2, 1]),
                    _finite(nrm[i2, j2, 2]),
                )
                if not ax * bx + ay * by + az * bz > cos_th:
                    continue
                px, py, pz = (
                    np.float64(pts[i, j, 0]),
                    np.float64(pts[i, j, 1]),
                    np.float64(pts[i, j, 2]),
                )
                dx = np.float64(pts[i2, j2, 0]) - px
                dy = np.float64(pts[i2, j2, 1]) - py
                dz = np.float64(pts[i2, j2, 2]) - pz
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
                    ra, rb = find_root(parent, a), find_root(parent, b)
                    if ra != rb:
                        parent[max(ra, rb)] = min(ra, rb)
                elif seed_a:
                    join[b] = a
                elif seed_b and join[a] < 0:
                    join[a] = -2 - b
    # a point's parent is never after it (the larger root is linked to the smaller, and
    # halving a path only shortens it), so in index order a component is numbered at its
    # root, its first point, and every other point takes the number its parent's entry holds
    # by then: the parents become the labels in place
    count = 0
    for i in range(n):
        if not (valid.flat[i] and seedable.flat[i]):
            parent[i] = -1
        elif parent[i] == i:
            parent[i] = count
            count += 1
        else:
            parent[i] = parent[parent[i]]
    labels = parent
    for y in range(n):
        if join[y] >= 0:
            labels[y] = labels[join[y]]
        elif join[y] < -1:
            labels[y] = labels[-2 - join[y]]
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
    # int32 (as scipy's indices are): fresh image-sized memory is much of the kernel's cost
    row = np.full((h, w), -1, dtype=np.int32)
    col = np.zeros((h, w), dtype=np.int32)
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
    near = np.full((h, w), -1, dtype=np.int32)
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


def _graph_growth(
    normals: NormalsResult, curv: np.ndarray, node_ok: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, int]:
    """Labels (N,) of classic growth, or of fast growth over the kNN graph with its coplanar
    merge, and how many merges were made."""
    pts = normals.points.reshape(-1, 3).astype(np.float64)
    nrm = np.nan_to_num(normals.normals.reshape(-1, 3).astype(np.float64), copy=False)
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
        return labels.reshape(normals.valid.shape), 0
    nb = np.asarray(normals.neighbors)
    a = np.repeat(np.arange(n), nb.shape[1] - 1)
    b = nb[:, 1:].ravel()
    keep = node_ok[a] & node_ok[b]
    a, b = a[keep], b[keep]
    ok = _passing_edges(pts, nrm, a, b, params, tangent=True)
    seedable = curv <= params.curvature
    labels = _components(n, a[ok], b[ok], node_ok, seedable)
    labels, _ = _relabel(labels.reshape(normals.valid.shape), params.min_region_size)
    if not (params.merge_coplanar and len(a)):
        return labels, 0
    la, lb = labels[a], labels[b]
    diff = (la != lb) & (la >= 0) & (lb >= 0)
    pairs = np.unique(
        np.stack([np.minimum(la[diff], lb[diff]), np.maximum(la[diff], lb[diff])], 1), axis=0
    )
    return _merge(pts, labels, pairs, params)


def _grid_repairs(
    normals: NormalsResult, grown: np.ndarray, params: SegmentParams
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The layer splits, coplanar merges and facing layers of an organized scan's grown
    regions ``grown`` (h, w): the final labels (h, w; int32), the regions' sizes, and how
    many splits and merges were made."""
    pts = normals.points
    labels, sizes = _relabel(grown, params.min_region_size)
    n_split = n_merged = 0
    if params.split_layers:
        labels, n_split = split_layers_grid(pts, normals.normals, labels, params)
        labels, sizes = _relabel(labels, params.min_region_size)
    if params.merge_coplanar:
        labels, n_merged = _merge(pts, labels, _grid_touching_pairs(labels), params)
        labels, sizes = _relabel(labels, params.min_region_size)
    if params.facing_layers:
        labels, n_layers = facing_layers_grid(pts, labels, normals.valid, params)
        if n_layers:
            if params.merge_coplanar:
                # a layer gathered from the left-over points may continue a region beside it
                # (the leaf's strip above and below a band the normals blended)
                labels, more = _merge(pts, labels, _grid_touching_pairs(labels), params)
                n_merged += more
            labels, sizes = _relabel(labels, params.min_region_size)
    # labels from _relabel are already numbered by size, so renumbering again would not
    # change them
    return labels, sizes, n_split, n_merged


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
    curv = np.nan_to_num(normals.curvature.reshape(-1), nan=1.0)
    node_ok = valid.reshape(-1)
    n_split = n_merged = 0
    if params.mode == "fast" and normals.organized:
        # the kernels take the stage's float32 points and normals (NaN as 0) in float64
        # themselves: a float64 copy of a scan costs more than the arithmetic on it
        labels = _grid_growth_kernel(
            normals.points,
            normals.normals,
            valid,
            (curv <= params.curvature).reshape(valid.shape),
            math.cos(math.radians(params.smoothness_deg)),
            params.edge_base_m,
            params.edge_quad,
        )
        labels, sizes, n_split, n_merged = _grid_repairs(normals, labels, params)
    else:
        labels, n_merged = _graph_growth(normals, curv, node_ok, params)
        labels, sizes = _relabel(labels, params.min_region_size)
    count = len(sizes)
    reason = "" if count else f"no region reached min_region_size ({params.min_region_size} points)"
    return SegmentResult(
        labels.astype(np.int32), count, sizes, params.mode, reason, n_split, n_merged
    )
