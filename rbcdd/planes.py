"""Plane equations by RANSAC on each region (stage ``planes``).

As in the method, RANSAC (distance threshold 0.01 m) fits a plane to each segmented region,
and, as its description says, the inliers are taken out and the fit repeated on what remains,
so a region that grew round a corner (a wall and the floor) yields both planes. Each plane is
refined by least squares (PCA) on its inliers.

Two additions, both switchable:

- ``adaptive``: the inlier distance widens to 3 sigma of the region's own depth noise
  (measured from residual differences between grid neighbours, up to a cap), since a fixed
  1 cm is inside the depth noise of any RGB-D sensor beyond about 2 m;
- ``grow_back``: the points the segmentation left between regions (where the normal window
  straddled an edge) are re-attached to the plane beside them when they lie on it, so that a
  plane's extent reaches its true edge instead of stopping a window's width short of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage

from rbcdd.normals import NormalsResult
from rbcdd.params import PlaneParams
from rbcdd.segment import SegmentResult

_EVAL_POINTS = 800
_BATCH = 16
_CONFIDENCE_LOG = float(np.log(1e-3))
_BIG = float(np.finfo(np.float64).max)
_MAX_ADAPTIVE_M = 0.12
# planes whose normals are within this angle are parallel layers for the grow-back: between two
# set further apart than the inlier distance, a point goes to the nearer
_PARALLEL_COS = math.cos(math.radians(10.0))
# parallel planes at least this far apart (m), and this share of the claiming plane's inlier
# distance, are two layers in grow-back, whichever is larger
_LAYER_MIN_M = 0.03
_LAYER_SHARE = 0.4


@dataclass(frozen=True)
class Plane:
    """One plane: ``normal · p + offset = 0`` with the normal towards the sensor.

    Attributes
    ----------
    id : index in :attr:`PlanesResult.planes`.
    region : the segment region it came from.
    normal : (3,) unit normal, aligned frame.
    offset : metres.
    centroid : (3,) mean of the inliers, metres.
    n_points : number of inliers.
    rms : root-mean-square inlier distance, metres.
    threshold : inlier distance used, metres.
    """

    id: int
    region: int
    normal: np.ndarray
    offset: float
    centroid: np.ndarray
    n_points: int
    rms: float
    threshold: float

    def distance(self, pts: np.ndarray) -> np.ndarray:
        """Signed distances (m) of ``pts`` (..., 3) to the plane."""
        return pts @ self.normal + self.offset


@dataclass(frozen=True)
class PlanesResult:
    """Planes and, for each point of the normals stage, the plane it belongs to.

    Attributes
    ----------
    planes : tuple of :class:`Plane`, by decreasing size.
    labels : (h, w) or (N,) int32 plane id per point, -1 for none.
    reason : why there are no planes, or "".
    """

    planes: tuple[Plane, ...]
    labels: np.ndarray
    reason: str = ""


@njit(cache=True)
def _mean_and_scatter(pts: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (3,) of the (M, 3) points where ``mask`` (M,) holds, and the scatter matrix (3, 3)
    of their deviations from it; sums in point order, as ``pts[mask].mean(axis=0)`` adds."""
    m = 0
    c = np.zeros(3)
    for i in range(pts.shape[0]):
        if mask[i]:
            m += 1
            for k in range(3):
                c[k] += pts[i, k]
    c /= m
    scatter = np.zeros((3, 3))
    for i in range(pts.shape[0]):
        if not mask[i]:
            continue
        dx, dy, dz = pts[i, 0] - c[0], pts[i, 1] - c[1], pts[i, 2] - c[2]
        scatter[0, 0] += dx * dx
        scatter[0, 1] += dx * dy
        scatter[0, 2] += dx * dz
        scatter[1, 1] += dy * dy
        scatter[1, 2] += dy * dz
        scatter[2, 2] += dz * dz
    scatter[1, 0], scatter[2, 0], scatter[2, 1] = scatter[0, 1], scatter[0, 2], scatter[1, 2]
    return c, scatter


@njit(cache=True)
def _count_inliers(
    sample: np.ndarray, normals: np.ndarray, offsets: np.ndarray, threshold: float
) -> np.ndarray:
    """(H,) number of ``sample`` points (S, 3) within ``threshold`` of each of H planes."""
    counts = np.zeros(normals.shape[0], dtype=np.int64)
    for h in range(normals.shape[0]):
        nx, ny, nz, off = normals[h, 0], normals[h, 1], normals[h, 2], offsets[h]
        c = 0
        for i in range(sample.shape[0]):
            if abs(sample[i, 0] * nx + sample[i, 1] * ny + sample[i, 2] * nz + off) < threshold:
                c += 1
        counts[h] = c
    return counts


def group_by_label(labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of each label's points: ``order[bounds[k]:bounds[k + 1]]`` are those of label k.

    The same ``order`` and ``bounds`` as a stable ``np.argsort`` of ``labels`` (flat ints, -1
    for none) searched for 0..n, in one counting pass instead of a sort.

    Returns
    -------
    order : (m,) int64 indices into ``labels``, by label, ascending within one.
    bounds : (n + 1,) int64.
    """
    return _group_kernel(np.ascontiguousarray(labels).ravel(), n)


@njit(cache=True)
def _group_kernel(labels: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    bounds = np.zeros(n + 1, dtype=np.int64)
    for v in labels:
        if 0 <= v < n:
            bounds[v + 1] += 1
    for k in range(n):
        bounds[k + 1] += bounds[k]
    order = np.empty(bounds[n], dtype=np.int64)
    fill = bounds[:-1].copy()
    for i in range(labels.shape[0]):
        v = labels[i]
        if 0 <= v < n:
            order[fill[v]] = i
            fill[v] += 1
    return order, bounds


def fit_plane_lsq(
    pts: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, float, np.ndarray, float]:
    """Least-squares plane of (M, 3) points, or of those where ``mask`` (M,) holds:
    ``(normal, offset, centroid, rms)``."""
    if mask is None:
        mask = np.ones(len(pts), dtype=bool)
    c, scatter = _mean_and_scatter(np.ascontiguousarray(pts, dtype=np.float64), mask)
    evals, evecs = np.linalg.eigh(scatter / np.count_nonzero(mask))
    n = evecs[:, 0]
    if n @ c > 0:
        n = -n
    return n, float(-n @ c), c, float(np.sqrt(max(evals[0], 0.0)))


def ransac_plane(
    pts: np.ndarray,
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
    point_normals: np.ndarray | None = None,
    rows: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Best plane of (M, 3) points by RANSAC: ``(unit normal, offset)``.

    Hypotheses are drawn in batches and scored on a fixed subsample of the points; the search
    stops once the standard bound ``log(1 - p) / log(1 - w^k)`` (p = 0.999, w the best inlier
    share so far, k points per hypothesis) says more draws would not find a better plane, or
    after ``iterations``. With ``point_normals`` each hypothesis is one point and its normal
    (k = 1): on quantized depth, planes through three points lock onto the staircase's edges
    and tilt, while the window normals see through it.

    ``point_normals`` are (M, 3), one per point, or, with ``rows`` (M,) int64, (N, 3) of which
    point i's is ``point_normals[rows[i]]`` (so that a caller need not gather them all for the
    few hypotheses drawn); they are read as ``np.nan_to_num`` of their float64 values.
    """
    if point_normals is not None:
        return _ransac_oriented(pts, point_normals, rows, threshold, iterations, rng)
    m = len(pts)
    sample = pts if m <= _EVAL_POINTS else pts[rng.choice(m, _EVAL_POINTS, replace=False)]
    best_n, best_off, best_score = None, 0.0, -1
    drawn = 0
    needed = float(iterations)
    while drawn < min(needed, iterations):
        batch = int(min(_BATCH, iterations - drawn))
        tri = rng.integers(0, m, size=(batch, 3))
        drawn += batch
        p0, p1, p2 = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
        normals = np.cross(p1 - p0, p2 - p0)
        norms = np.linalg.norm(normals, axis=1)
        good = norms > 1e-12
        if not good.any():
            continue
        normals = normals[good] / norms[good, None]
        offsets = -np.einsum("ij,ij->i", normals, p0[good])
        score = _count_inliers(sample, normals, offsets, threshold)
        i = int(np.argmax(score))
        if score[i] > best_score:
            best_n, best_off, best_score = normals[i], float(offsets[i]), int(score[i])
            w = best_score / len(sample)
            needed = (
                _CONFIDENCE_LOG / np.log(1.0 - w**3)
                if 0 < w < 1
                else (1.0 if w >= 1 else iterations)
            )
    if best_n is None:
        n, off, _, _ = fit_plane_lsq(pts)
        return n, off
    return best_n, best_off


def _ransac_oriented(
    pts: np.ndarray,
    nrm: np.ndarray,
    rows: np.ndarray | None,
    threshold: float,
    iterations: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, float]:
    m = len(pts)
    pts = np.ascontiguousarray(pts, dtype=np.float64)
    sample = pts
    if m > _EVAL_POINTS:
        sample = _take_rows_kernel(pts, rng.choice(m, _EVAL_POINTS, replace=False))
    pick = rng.integers(0, m, size=min(iterations, 64))
    normal, offset, found = _best_oriented(
        sample,
        _take_rows_kernel(pts, pick),
        _take_normals_kernel(np.ascontiguousarray(nrm), pick if rows is None else rows[pick], _BIG),
        threshold,
    )
    if not found:
        return ransac_plane(pts, threshold, iterations, rng)
    return normal, offset


@njit(cache=True)
def _best_oriented(
    sample: np.ndarray, origins: np.ndarray, normals: np.ndarray, threshold: float
) -> tuple[np.ndarray, float, bool]:
    """The plane through one of the ``origins`` (H, 3) along its normal (H, 3) that has the
    most ``sample`` points within ``threshold``, the first of equals; normals shorter than
    1e-9 are skipped. Returns ``(unit normal, offset, whether any was usable)``."""
    best_n = np.zeros(3)
    best_off = 0.0
    best = -1
    # the coordinates one after another, so that the counting loop runs over contiguous
    # memory (vectorised); each distance is the same sum in the same order
    sx, sy, sz = sample[:, 0].copy(), sample[:, 1].copy(), sample[:, 2].copy()
    for h in range(normals.shape[0]):
        nx, ny, nz = normals[h, 0], normals[h, 1], normals[h, 2]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not norm > 1e-9:
            continue
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        off = -(nx * origins[h, 0] + ny * origins[h, 1] + nz * origins[h, 2])
        count = 0
        for i in range(sx.shape[0]):
            count += abs(sx[i] * nx + sy[i] * ny + sz[i] * nz + off) < threshold
        if count > best:
            best = count
            best_n[0], best_n[1], best_n[2] = nx, ny, nz
            best_off = off
    return best_n, best_off, best >= 0


def _neighbour_diffs(
    idx: np.ndarray, res: np.ndarray, shape: tuple[int, ...], local: np.ndarray | None = None
) -> np.ndarray:
    """(P,) ``|res[i] - res[j]|`` over the right, then the down, grid neighbours (i, j) within
    the sorted flat ``idx``, ``res`` (len(idx),) being values at those points, in that order.

    ``local``, (h * w + w,) int64 all -1, is scratch space that a caller making many calls
    can lend (it is left all -1 again).
    """
    h, w = shape[0], shape[1]
    if local is None:
        local = np.full(h * w + w, -1, dtype=np.int64)
    return _neighbour_diffs_kernel(
        np.ascontiguousarray(idx, dtype=np.int64),
        np.ascontiguousarray(res, dtype=np.float64),
        h,
        w,
        local,
    )


@njit(cache=True)
def _row_of(f: int, w: int, row: int) -> int:
    """Grid row of flat index ``f`` (row length ``w``), given ``row``, that of the index
    before: the same row again needs no division (64-bit division is slow, and flat
    indices in ascending order change row seldom)."""
    if row * w <= f < (row + 1) * w:
        return row
    return f // w


@njit(cache=True)
def _neighbour_diffs_kernel(
    idx: np.ndarray, res: np.ndarray, h: int, w: int, local: np.ndarray
) -> np.ndarray:
    """:func:`_neighbour_diffs`: ``local`` gets the local index of every grid point (-1
    outside ``idx``; one row's slack past the end for the last row), and is reset."""
    m = idx.shape[0]
    for i in range(m):
        local[idx[i]] = i
    out = np.empty(2 * m)
    k = 0
    row = 0
    for i in range(m):  # right neighbours first, then lower ones, as the pairs are listed
        row = _row_of(idx[i], w, row)
        if idx[i] - row * w < w - 1:
            j = local[idx[i] + 1]
            if j >= 0:
                out[k] = abs(res[i] - res[j])
                k += 1
    for i in range(m):
        if idx[i] < (h - 1) * w:
            j = local[idx[i] + w]
            if j >= 0:
                out[k] = abs(res[i] - res[j])
                k += 1
    for i in range(m):
        local[idx[i]] = -1
    return out[:k].copy()


def _noise_sigma(d: np.ndarray) -> float | None:
    """Depth noise (m) from the (P,) residual differences ``d`` between grid neighbours
    (:func:`_neighbour_diffs`); None for fewer than 20.

    A second parallel layer (a recess) changes neighbour differences only along its edge, so
    it does not inflate this estimate the way the residuals' own spread would; the largest 5%
    of differences (edges) are left out.
    """
    if len(d) < 20:
        return None
    keep = max(1, int(0.95 * len(d)))
    d = np.partition(d, keep - 1)[:keep]  # the smallest ``keep``, in no particular order
    return float(np.sqrt(np.mean(d * d) / 2.0))


def _extract(
    pts: np.ndarray,
    nrm: np.ndarray | None,
    idx: np.ndarray,
    params: PlaneParams,
    rng: np.random.Generator,
    grid: tuple[tuple[int, ...], np.ndarray] | None,
) -> tuple[np.ndarray, np.ndarray, float, float] | None:
    """One plane from ``pts`` (M, 3): ``(inlier mask, normal, offset, threshold)`` or None.

    ``nrm`` (N, 3) are the normals of all points, ``pts`` being those at the flat indices
    ``idx`` (M,). ``grid`` (the grid's shape and scratch for :func:`_neighbour_diffs`) lets
    the inlier distance adapt to the noise.
    """
    threshold = params.distance_m
    n, off = ransac_plane(pts, threshold, params.iterations, rng, nrm, idx)
    res = pts @ n + off
    inl = np.abs(res) < threshold
    if params.adaptive and grid is not None and np.count_nonzero(inl) >= 3:
        n, off, _, _ = fit_plane_lsq(pts, inl)
        res = pts @ n + off
        sigma = _noise_sigma(_neighbour_diffs(idx, res, *grid))
        if sigma is not None:
            threshold = min(max(params.distance_m, 3.0 * sigma), _MAX_ADAPTIVE_M)
            if threshold > params.distance_m:
                n, off = ransac_plane(pts, threshold, params.iterations, rng, nrm, idx)
                res = pts @ n + off
        inl = np.abs(res) < threshold
    if np.count_nonzero(inl) < params.min_points:
        return None
    n, off, _, _ = fit_plane_lsq(pts, inl)
    inl = np.abs(pts @ n + off) < threshold
    return inl, n, off, threshold


def _grow_back(
    points: np.ndarray,
    valid: np.ndarray,
    labels: np.ndarray,
    planes: list[Plane],
    reach: int,
) -> np.ndarray:
    """Let each plane, largest first, claim the grid points beside it that lie on it.

    A point is claimable when it is unlabelled or belongs to a smaller plane, lies within the
    plane's inlier distance, is within ``reach`` pixels of the plane's points and is connected
    to them through claimable points. This re-attaches the band the normal window blurred at
    an edge, and takes back the thin tilted planes RANSAC fitted to that band. Between two
    parallel planes (normals within 10°) further apart than the inlier distance (the wall and
    the leaf recessed behind it, whose noisy returns overlap in depth in far scans) a point is
    claimable, whichever plane is larger, only when its 3 x 3 neighbourhood lies nearer the
    claiming plane on average; so are two parallel planes nearer than the inlier distance but
    ``_LAYER_MIN_M`` and ``_LAYER_SHARE`` of it apart (in far scans a frame is no deeper than
    the noise), judged on 5 x 5 neighbourhoods.
    """
    if not planes or reach <= 0:
        return labels
    out = np.ascontiguousarray(labels, dtype=np.int32).copy()
    h, w = labels.shape
    objects = ndimage.find_objects(labels + 1, max_label=len(planes))
    boxes = np.zeros((len(planes), 4), dtype=np.int64)  # r0, r1, c0, c1; empty when unseen
    for i, p in enumerate(planes):
        sl = objects[p.id]
        if sl is not None:
            boxes[i] = (
                max(sl[0].start - reach, 0),
                min(sl[0].stop + reach, h),
                max(sl[1].start - reach, 0),
                min(sl[1].stop + reach, w),
            )
    _grow_back_kernel(
        np.ascontiguousarray(points),  # float32 or float64, read as float64
        np.ascontiguousarray(valid),
        out,
        boxes,
        np.array([p.id for p in planes], dtype=np.int64),
        np.array([p.normal for p in planes], dtype=np.float64).reshape(-1, 3),
        np.array([p.offset for p in planes], dtype=np.float64),
        np.array([p.threshold for p in planes], dtype=np.float64),
        np.array([p.n_points for p in planes], dtype=np.int64),
        reach,
    )
    return out


@njit(cache=True)
def _local_mean(
    points: np.ndarray, valid: np.ndarray, r: int, c: int, half: int = 1
) -> tuple[float, float, float]:
    """Mean of the valid points in the (2 half + 1)-square neighbourhood of grid cell (r, c)."""
    h, w = valid.shape
    sx = sy = sz = 0.0
    k = 0
    for a in range(max(r - half, 0), min(r + half + 1, h)):
        for b in range(max(c - half, 0), min(c + half + 1, w)):
            if valid[a, b]:
                sx += points[a, b, 0]
                sy += points[a, b, 1]
                sz += points[a, b, 2]
                k += 1
    return sx / k, sy / k, sz / k


@njit(cache=True)
def _grow_back_kernel(
    points: np.ndarray,
    valid: np.ndarray,
    out: np.ndarray,
    boxes: np.ndarray,
    ids: np.ndarray,
    normals: np.ndarray,
    offsets: np.ndarray,
    thresholds: np.ndarray,
    sizes: np.ndarray,
    reach: int,
) -> None:
    """:func:`_grow_back` on ``out`` in place, plane after plane in the order given.

    Within each plane's box: the claimable points (:func:`_grow_back`'s rule) within
    ``reach`` (chessboard) of its own points, reached from them by 8-connected steps, that
    is, flooded from those that touch its points through the others.
    """
    size_of = np.zeros(out.max() + 2, dtype=np.int64)  # plane id -> inliers, for "smaller"
    normal_of = np.zeros((out.max() + 2, 3))  # plane id -> normal and offset
    offset_of = np.zeros(out.max() + 2)
    for i in range(ids.shape[0]):
        size_of[ids[i]] = sizes[i]
        normal_of[ids[i]] = normals[i]
        offset_of[ids[i]] = offsets[i]
    for i in range(ids.shape[0]):
        r0, r1, c0, c1 = boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3]
        bh, bw = r1 - r0, c1 - c0
        if bh <= 0 or bw <= 0:
            continue
        pid = ids[i]
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        off, thr, size = offsets[i], thresholds[i], sizes[i]
        own = np.zeros((bh, bw), dtype=np.bool_)
        claim = np.zeros((bh, bw), dtype=np.bool_)
        # own points in the rectangle above and left of each cell (a summed-area table)
        sat = np.zeros((bh + 1, bw + 1), dtype=np.int32)
        claim_a = np.empty(bh * bw, dtype=np.int64)  # the claimable cells, listed
        claim_b = np.empty(bh * bw, dtype=np.int64)
        n_own = n_claim = 0
        for a in range(bh):
            run = 0
            for b in range(bw):
                lab = out[r0 + a, c0 + b]
                run += lab == pid
                sat[a + 1, b + 1] = sat[a, b + 1] + run
                if lab == pid:
                    own[a, b] = True
                    n_own += 1
                elif valid[r0 + a, c0 + b]:
                    x, y, z = (
                        points[r0 + a, c0 + b, 0],
                        points[r0 + a, c0 + b, 1],
                        points[r0 + a, c0 + b, 2],
                    )
                    s = x * nx + y * ny + z * nz + off
                    if abs(s) >= thr:
                        continue
                    ok = lab < 0 or size_of[lab] < size
                    if lab >= 0:
                        m = normal_of[lab]
                        if abs(m[0] * nx + m[1] * ny + m[2] * nz) > _PARALLEL_COS:
                            s_own = x * m[0] + y * m[1] + z * m[2] + offset_of[lab]
                            apart = abs(s - s_own)
                            if apart > thr or apart > max(_LAYER_MIN_M, _LAYER_SHARE * thr):
                                # two parallel layers (a wall and the leaf recessed behind
                                # it): the nearer takes it, judged on the mean of its 3 x 3
                                # neighbourhood, as one return's noise can carry it nearer the
                                # other layer; 5 x 5 for layers nearer than the inlier
                                # distance (far scans, whose noise is as deep as a frame)
                                half = 1 if apart > thr else 2
                                mx, my, mz = _local_mean(points, valid, r0 + a, c0 + b, half)
                                ok = abs(mx * nx + my * ny + mz * nz + off) < abs(
                                    mx * m[0] + my * m[1] + mz * m[2] + offset_of[lab]
                                )
                    if ok:
                        claim[a, b] = True
                        claim_a[n_claim], claim_b[n_claim] = a, b
                        n_claim += 1
        if n_own == 0 or n_claim == 0:
            continue
        # keep the claimable cells within reach (chessboard) of own points (those in the
        # square round them, by the table); the ones among them touching own points seed the
        # flood, which takes the rest connected to them (as a flood from all own points
        # would, looking at far fewer cells)
        stack_a = np.empty(n_claim, dtype=np.int64)
        stack_b = np.empty(n_claim, dtype=np.int64)
        top = 0
        for k in range(n_claim):
            a, b = claim_a[k], claim_b[k]
            lo_a, hi_a = max(a - reach, 0), min(a + reach + 1, bh)
            lo_b, hi_b = max(b - reach, 0), min(b + reach + 1, bw)
            if sat[hi_a, hi_b] - sat[lo_a, hi_b] - sat[hi_a, lo_b] + sat[lo_a, lo_b] == 0:
                claim[a, b] = False
        for k in range(n_claim):
            a, b = claim_a[k], claim_b[k]
            if not claim[a, b]:
                continue
            touches = False
            for a2 in range(max(a - 1, 0), min(a + 2, bh)):
                for b2 in range(max(b - 1, 0), min(b + 2, bw)):
                    touches = touches or own[a2, b2]
            if touches:
                claim[a, b] = False  # taken: not to be reached again
                out[r0 + a, c0 + b] = pid
                stack_a[top], stack_b[top] = a, b
                top += 1
        while top > 0:
            top -= 1
            a, b = stack_a[top], stack_b[top]
            for a2 in range(max(a - 1, 0), min(a + 2, bh)):
                for b2 in range(max(b - 1, 0), min(b + 2, bw)):
                    if claim[a2, b2]:
                        claim[a2, b2] = False
                        out[r0 + a2, c0 + b2] = pid
                        stack_a[top], stack_b[top] = a2, b2
                        top += 1


def fit_planes(
    normals: NormalsResult, segments: SegmentResult, params: PlaneParams
) -> PlanesResult:
    """Fit planes to every region by sequential RANSAC, refined by least squares.

    Parameters
    ----------
    normals : the normals stage's result (its points are the ones segmented).
    segments : region labels of those points.
    params : the stage's parameters.
    """
    shape = segments.labels.shape
    if segments.n_regions == 0:
        return PlanesResult((), np.full(shape, -1, np.int32), segments.reason or "no regions")
    # as stored (float32): the kernels read them as float64, and gather only what they use
    pts = np.ascontiguousarray(normals.points).reshape(-1, 3)
    nrm_all = np.ascontiguousarray(normals.normals).reshape(-1, 3)
    order, bounds = group_by_label(segments.labels, segments.n_regions)
    labels = np.full(len(pts), -1, dtype=np.int32)
    found: list[tuple[int, np.ndarray, float, float, np.ndarray]] = []
    scratch = np.full(len(pts) + shape[-1], -1, dtype=np.int64)
    for r in range(segments.n_regions):
        idx = order[bounds[r] : bounds[r + 1]]
        rng = np.random.default_rng([params.seed, r])
        for _ in range(params.max_planes_per_region):
            if len(idx) < params.min_points:
                break
            got = _extract(
                _take_rows_kernel(pts, idx),
                nrm_all if params.use_normals else None,
                idx,
                params,
                rng,
                (shape, scratch) if normals.organized else None,
            )
            if got is None:
                break
            inl, n, off, thr = got
            members = idx[inl]
            if normals.organized:
                members = _largest_parts(members, shape, params.min_points, scratch)
            if len(members) >= params.min_points:
                found.append((r, n, off, thr, members))
            idx = idx[~inl]
    found.sort(key=lambda f: -len(f[4]))
    planes: list[Plane] = []
    for pid, (r, n, off, thr, members) in enumerate(found):
        labels[members] = pid
        on = _take_rows_kernel(pts, members)
        c, _ = _mean_and_scatter(on, np.ones(len(on), dtype=bool))
        rms = float(np.sqrt(np.mean((on @ n + off) ** 2)))
        planes.append(Plane(pid, r, n, off, c, len(members), rms, thr))
    grid = labels.reshape(shape)
    if params.grow_back and normals.organized and planes:
        grid = _grow_back(
            pts.reshape(normals.points.shape), normals.valid, grid, planes, params.grow_back_px
        )
        grid, planes = _recount(grid, planes, pts, params.min_points)
    reason = "" if planes else "RANSAC found no plane with enough inliers in any region"
    return PlanesResult(tuple(planes), grid.astype(np.int32), reason)


@njit(cache=True)
def _take_rows_kernel(a: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``a[rows]`` as float64 for (N, 3) ``a`` and (M,) int64 ``rows``: (M, 3), C-contiguous."""
    out = np.empty((rows.shape[0], 3))
    for i in range(rows.shape[0]):
        j = rows[i]
        out[i, 0], out[i, 1], out[i, 2] = a[j, 0], a[j, 1], a[j, 2]
    return out


@njit(cache=True)
def _take_normals_kernel(a: np.ndarray, rows: np.ndarray, big: float) -> np.ndarray:
    """``np.nan_to_num(a[rows].astype(np.float64))`` for (N, 3) ``a`` and (M,) int64 ``rows``:
    (M, 3), NaN made 0 and infinities ``± big`` (the largest double)."""
    out = np.empty((rows.shape[0], 3))
    for i in range(rows.shape[0]):
        for k in range(3):
            v = float(a[rows[i], k])
            v = 0.0 if v != v else v
            out[i, k] = min(max(v, -big), big)
    return out


def _recount(
    grid: np.ndarray, planes: list[Plane], pts: np.ndarray, min_points: int
) -> tuple[np.ndarray, list[Plane]]:
    """Update counts and centroids after grow-back; drop planes left too small; renumber."""
    flat = np.ascontiguousarray(grid).ravel()
    counts, sums = _label_sums(flat, pts, len(planes))
    kept = [p for p in planes if counts[p.id] >= min_points]
    kept.sort(key=lambda p: -int(counts[p.id]))
    new_id = np.full(len(planes) + 1, -1, dtype=np.int64)
    out: list[Plane] = []
    for i, p in enumerate(kept):
        new_id[p.id] = i
        out.append(
            Plane(
                i,
                p.region,
                p.normal,
                p.offset,
                sums[p.id] / counts[p.id],
                int(counts[p.id]),
                p.rms,
                p.threshold,
            )
        )
    remapped = new_id[np.where(flat >= 0, flat, len(planes))].reshape(grid.shape)
    return remapped.astype(np.int32), out


@njit(cache=True)
def _label_sums(flat: np.ndarray, pts: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points (n,) and coordinate sums (n, 3) of each of n labels, summed in point order (as
    ``np.bincount`` and the mean of each label's points add them)."""
    counts = np.zeros(n, dtype=np.int64)
    sums = np.zeros((n, 3))
    for i in range(flat.shape[0]):
        v = flat[i]
        if 0 <= v < n:
            counts[v] += 1
            for k in range(3):
                sums[v, k] += pts[i, k]
    return counts, sums


def _largest_parts(
    members: np.ndarray, shape: tuple[int, ...], min_points: int, local: np.ndarray | None = None
) -> np.ndarray:
    """Keep the grid-connected parts of an inlier set that are at least ``min_points`` big.

    ``local``, (h * w,) or longer int64 all -1, is scratch space a caller can lend (it is
    left all -1 again).
    """
    if local is None:
        local = np.full(shape[0] * shape[1], -1, dtype=np.int64)
    sizes = _part_sizes(np.ascontiguousarray(members, dtype=np.int64), shape[0], shape[1], local)
    if len(sizes) == 0 or sizes[0] == len(members):  # one part: kept whole, whatever its size
        return members
    return members[sizes >= min_points]


@njit(cache=True)
def _part_sizes(members: np.ndarray, h: int, w: int, local: np.ndarray) -> np.ndarray:
    """Size of the 8-connected part of the grid points ``members`` (distinct flat indices
    into an (h, w) grid) that each of them belongs to; ``local`` (h * w,) or longer, all -1,
    holds each member's index at its grid point meanwhile and is reset."""
    m = members.shape[0]
    rows = np.empty(m, dtype=np.int64)
    row = 0
    for i in range(m):
        local[members[i]] = i
        row = _row_of(members[i], w, row)
        rows[i] = row
    part = np.full(m, -1, dtype=np.int64)
    sizes = np.zeros(m, dtype=np.int64)
    stack = np.empty(m, dtype=np.int64)
    n_parts = 0
    for seed in range(m):
        if part[seed] >= 0:
            continue
        part[seed] = n_parts
        stack[0] = seed
        top = 1
        size = 0
        while top > 0:
            top -= 1
            i = stack[top]
            size += 1
            a = rows[i]
            b = members[i] - a * w
            for da in range(-1, 2):
                for db in range(-1, 2):
                    a2, b2 = a + da, b + db
                    if 0 <= a2 < h and 0 <= b2 < w:
                        j = local[a2 * w + b2]
                        if j >= 0 and part[j] < 0:
                            part[j] = n_parts
                            stack[top] = j
                            top += 1
        sizes[n_parts] = size
        n_parts += 1
    for i in range(m):
        local[members[i]] = -1
    return sizes[part]
