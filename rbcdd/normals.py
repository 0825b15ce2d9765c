"""Surface normals and curvature (stage ``normals``).

Two paths:

- **grid** (organized scans): the scan is decimated by ``grid_stride``; each pixel's covariance
  comes from a box window over the image grid, summed in O(1) per pixel from integral images
  (as PCL's ``IntegralImageNormalEstimation`` does). The window's half-width grows with range
  so that it spans at least ``radius_m`` on the surface: depth noise and quantization grow with
  the square of the range, and a fixed pixel window would give normals that are mostly noise
  beyond 3 m.
- **knn** (unorganized clouds): PCA over the ``k_neighbors`` nearest neighbours (scipy's
  cKDTree), the classic estimator.

Curvature is PCL's surface variation ``λ0 / (λ0 + λ1 + λ2)`` (0 for a plane, at most 1/3).
Normals point towards the sensor (the origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from rbcdd.params import NormalParams


@dataclass(frozen=True)
class NormalsResult:
    """Normals of the (decimated) aligned cloud.

    Attributes
    ----------
    points : (h, w, 3) or (N, 3) float32, metres, aligned frame; NaN where invalid.
    normals : same shape, unit vectors towards the sensor; NaN where invalid.
    curvature : (h, w) or (N,) float32 surface variation in [0, 1/3]; NaN where invalid.
    valid : (h, w) or (N,) bool.
    stride : grid decimation applied (1 for unorganized clouds).
    method : "grid" or "knn".
    neighbors : (N, k) int indices of each point's neighbours (knn path), else None.
    pixel_angle : angular size of one (decimated) pixel in radians (grid path), else NaN.
    """

    points: np.ndarray
    normals: np.ndarray
    curvature: np.ndarray
    valid: np.ndarray
    stride: int
    method: str
    neighbors: np.ndarray | None = None
    pixel_angle: float = float("nan")

    @property
    def organized(self) -> bool:
        return self.points.ndim == 3


def smallest_eigvecs(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and the eigenvector of the smallest one, for (M, 3, 3) symmetric.

    Closed form (the trigonometric solution of the characteristic cubic, then a cross product
    of two rows of ``A - λ I``): several times faster than ``np.linalg.eigh`` on many small
    matrices, and exact enough for covariances whose smallest eigenvalue is well separated
    (surfaces); where it is not, the normal is as ill-defined as the surface.

    Returns
    -------
    evals : (M, 3) ascending eigenvalues.
    normal : (M, 3) unit eigenvector of the smallest eigenvalue.
    """
    a00, a11, a22 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a01, a02, a12 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    safe = np.where(p > 0, p, 1.0)
    det = (
        b00 * (b11 * b22 - a12 * a12)
        - a01 * (a01 * b22 - a12 * a02)
        + a02 * (a01 * a12 - b11 * a02)
    ) / (safe**3)
    r = np.clip(det / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    e_max = q + 2.0 * p * np.cos(phi)
    e_min = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    e_mid = 3.0 * q - e_max - e_min
    evals = np.stack([e_min, e_mid, e_max], axis=1)
    # rows of A - e_min I, and their pairwise cross products, component by component
    r0x, r0y, r0z = a00 - e_min, a01, a02
    r1x, r1y, r1z = a01, a11 - e_min, a12
    r2x, r2y, r2z = a02, a12, a22 - e_min
    bx = by = bz = best_n = None
    for ux, uy, uz, vx, vy, vz in (
        (r0x, r0y, r0z, r1x, r1y, r1z),
        (r0x, r0y, r0z, r2x, r2y, r2z),
        (r1x, r1y, r1z, r2x, r2y, r2z),
    ):
        cx = uy * vz - uz * vy
        cy = uz * vx - ux * vz
        cz = ux * vy - uy * vx
        nn = cx * cx + cy * cy + cz * cz
        if best_n is None:
            bx, by, bz, best_n = cx, cy, cz, nn
            continue
        better = nn > best_n
        bx, by, bz = np.where(better, cx, bx), np.where(better, cy, by), np.where(better, cz, bz)
        best_n = np.where(better, nn, best_n)
    assert bx is not None and by is not None and bz is not None and best_n is not None
    norm = np.sqrt(best_n)
    degenerate = norm <= 1e-150
    inv = 1.0 / np.where(degenerate, 1.0, norm)
    normal = np.stack([np.where(degenerate, 1.0, bx * inv), by * inv, bz * inv], axis=1)
    return evals, normal


def pixel_angle_of(points: np.ndarray) -> float:
    """Angular spacing of neighbouring pixels of an organized (H, W, 3) scan, in radians."""
    step = max(1, points.shape[0] // 24)  # a couple of dozen rows are plenty
    cosang = _pixel_cosines_kernel(np.ascontiguousarray(points), step)
    if len(cosang) < 10:
        return 1.0 / 525.0
    ang = np.arccos(cosang)
    ang = ang[ang > 0]
    return float(np.median(ang)) if len(ang) else 1.0 / 525.0


@njit(cache=True)
def _pixel_cosines_kernel(points: np.ndarray, step: int) -> np.ndarray:
    """Cosines of the angles between the rays of horizontal pixel neighbours.

    Parameters
    ----------
    points : (H, W, 3) float organized scan, NaN where invalid.
    step : rows taken, every ``step``-th from the first.

    Returns
    -------
    (P,) cosines, in the points' precision, clipped to [-1, 1], of the pairs of neighbours
    both finite, row by row: what ``np.linalg.norm``, ``np.einsum`` and ``np.clip`` give
    on those pairs, to the last bit (norms add ``(x² + y²) + z²``, the products of
    single-precision points ``(x + y) + z``).
    """
    h, w = points.shape[0], points.shape[1]
    out = np.empty(max(0, (h + step - 1) // step * (w - 1)), dtype=points.dtype)
    k = 0
    for i in range(0, h, step):
        for j in range(w - 1):
            ax, ay, az = points[i, j, 0], points[i, j, 1], points[i, j, 2]
            bx, by, bz = points[i, j + 1, 0], points[i, j + 1, 1], points[i, j + 1, 2]
            if not (
                np.isfinite(ax)
                and np.isfinite(ay)
                and np.isfinite(az)
                and np.isfinite(bx)
                and np.isfinite(by)
                and np.isfinite(bz)
            ):
                continue
            na = np.sqrt((ax * ax + ay * ay) + az * az)
            nb = np.sqrt((bx * bx + by * by) + bz * bz)
            dot = (ax * bx + ay * by) + az * bz
            den = na * nb
            if den != 0:
                c = dot / den
            elif dot != 0:  # numpy's x / 0
                c = np.inf if dot > 0 else -np.inf
            else:
                c = np.nan
            if c > 1:  # a NaN stays NaN, as in np.clip
                c = 1
            elif c < -1:
                c = -1
            out[k] = c
            k += 1
    return out[:k]


@njit(cache=True)
def _grid_moments_kernel(
    points: np.ndarray, half_window: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each pixel's window covariance from integral images, and the first steps of
    :func:`smallest_eigvecs` on it.

    Returns ``(ok (h, w) bool, cov (n, 6) a00 a01 a02 a11 a12 a22, det_num (n,), p (n,))``:
    ``ok`` marks valid points with at least 3 valid window points, and the others are of
    those n points, in pixel order (as ``array[ok]`` lists them); ``det_num`` is the
    determinant of ``A - q I`` (q the mean eigenvalue) and ``p`` the spread of the
    eigenvalues that scales it.
    """
    h, w = points.shape[0], points.shape[1]
    # centring on the mean keeps the sums of squares from cancelling; summed in the points'
    # precision and in pixel order, it is bit for bit ``np.nanmean(points[valid], axis=0)``
    valid = np.zeros((h, w), dtype=np.bool_)
    coord_sum = np.zeros(3, dtype=points.dtype)
    count = 0
    for i in range(h):
        for j in range(w):
            px, py, pz = points[i, j, 0], points[i, j, 1], points[i, j, 2]
            if np.isfinite(px) and np.isfinite(py) and np.isfinite(pz):
                valid[i, j] = True
                coord_sum[0] += px
                coord_sum[1] += py
                coord_sum[2] += pz
                count += 1
    centre = np.zeros(3, dtype=points.dtype)
    if count:
        for k in range(3):
            centre[k] = np.float64(coord_sum[k]) / count
    # integral images of 1, x, y, z, xx, xy, xz, yy, yz, zz of the centred valid points;
    # columns of running sums first, then rows, the order np.cumsum(axis=0 then 1) sums in
    integral = np.zeros((h + 1, w + 1, 10))
    col = np.zeros((w, 10))
    acc = np.empty(10)
    for i in range(h):
        for j in range(w):
            if valid[i, j]:
                px, py, pz = points[i, j, 0], points[i, j, 1], points[i, j, 2]
                x = np.float64(px - centre[0])
                y = np.float64(py - centre[1])
                z = np.float64(pz - centre[2])
                col[j, 0] += 1.0
                col[j, 1] += x
                col[j, 2] += y
                col[j, 3] += z
                col[j, 4] += x * x
                col[j, 5] += x * y
                col[j, 6] += x * z
                col[j, 7] += y * y
                col[j, 8] += y * z
                col[j, 9] += z * z
        acc[:] = 0.0
        for j in range(w):
            for k in range(10):
                acc[k] += col[j, k]
                integral[i + 1, j + 1, k] = acc[k]
    ok = np.zeros((h, w), dtype=np.bool_)
    cov = np.empty((h * w, 6))
    det_num = np.empty(h * w)
    spread = np.empty(h * w)
    n_ok = 0
    s = np.empty(10)
    for i in range(h):
        for j in range(w):
            if not valid[i, j]:
                continue
            r = half_window[i, j]
            r0 = min(max(i - r, 0), h)
            r1 = min(max(i + r + 1, 0), h)
            c0 = min(max(j - r, 0), w)
            c1 = min(max(j + r + 1, 0), w)
            for k in range(10):
                s[k] = (
                    integral[r1, c1, k]
                    - integral[r0, c1, k]
                    - integral[r1, c0, k]
                    + integral[r0, c0, k]
                )
            n = s[0]
            if n < 3:
                continue
            ok[i, j] = True
            mx, my, mz = s[1] / n, s[2] / n, s[3] / n
            a00 = s[4] / n - mx**2
            a01 = s[5] / n - mx * my
            a02 = s[6] / n - mx * mz
            a11 = s[7] / n - my**2
            a12 = s[8] / n - my * mz
            a22 = s[9] / n - mz**2
            cov[n_ok, 0], cov[n_ok, 1], cov[n_ok, 2] = a00, a01, a02
            cov[n_ok, 3], cov[n_ok, 4], cov[n_ok, 5] = a11, a12, a22
            # smallest_eigvecs, step for step, up to its power and arc cosine
            q = (a00 + a11 + a22) / 3.0
            p1 = a01 * a01 + a02 * a02 + a12 * a12
            b00, b11, b22 = a00 - q, a11 - q, a22 - q
            p2 = b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1
            p = math.sqrt(p2 / 6.0)
            det_num[n_ok] = (
                b00 * (b11 * b22 - a12 * a12)
                - a01 * (a01 * b22 - a12 * a02)
                + a02 * (a01 * a12 - b11 * a02)
            )
            spread[n_ok] = p
            n_ok += 1
    return ok, cov[:n_ok], det_num[:n_ok], spread[:n_ok]


@njit(cache=True)
def _grid_eigen_kernel(
    points: np.ndarray, ok: np.ndarray, cov: np.ndarray, spread: np.ndarray, phi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The rest of :func:`smallest_eigvecs` from ``phi`` (arc cosine over 3), then curvature
    and orientation towards the origin: ``(normals (h, w, 3) float32, curvature (h, w))``.

    ``cov``, ``spread`` and ``phi`` are of the ``ok`` pixels, in pixel order, as
    :func:`_grid_moments_kernel` lists them."""
    h, w = ok.shape
    normals = np.full((h, w, 3), np.nan, dtype=np.float32)
    curvature = np.full((h, w), np.nan, dtype=np.float32)
    k = -1
    for i in range(h):
        for j in range(w):
            if not ok[i, j]:
                continue
            k += 1
            a00, a01, a02 = cov[k, 0], cov[k, 1], cov[k, 2]
            a11, a12, a22 = cov[k, 3], cov[k, 4], cov[k, 5]
            q = (a00 + a11 + a22) / 3.0
            p = spread[k]
            e_max = q + 2.0 * p * math.cos(phi[k])
            e_min = q + 2.0 * p * math.cos(phi[k] + 2.0 * math.pi / 3.0)
            e_mid = 3.0 * q - e_max - e_min
            r0x, r0y, r0z = a00 - e_min, a01, a02
            r1x, r1y, r1z = a01, a11 - e_min, a12
            r2x, r2y, r2z = a02, a12, a22 - e_min
            # rows 0 x 1, then 0 x 2 and 1 x 2 where strictly longer, as smallest_eigvecs does
            bx = r0y * r1z - r0z * r1y
            by = r0z * r1x - r0x * r1z
            bz = r0x * r1y - r0y * r1x
            best = bx * bx + by * by + bz * bz
            cx = r0y * r2z - r0z * r2y
            cy = r0z * r2x - r0x * r2z
            cz = r0x * r2y - r0y * r2x
            nn = cx * cx + cy * cy + cz * cz
            if nn > best:
                bx, by, bz, best = cx, cy, cz, nn
            cx = r1y * r2z - r1z * r2y
            cy = r1z * r2x - r1x * r2z
            cz = r1x * r2y - r1y * r2x
            nn = cx * cx + cy * cy + cz * cz
            if nn > best:
                bx, by, bz, best = cx, cy, cz, nn
            norm = math.sqrt(best)
            if norm <= 1e-150:
                nx, ny, nz = 1.0, by, bz
            else:
                inv = 1.0 / norm
                nx, ny, nz = bx * inv, by * inv, bz * inv
            e0, e1, e2 = max(e_min, 0.0), max(e_mid, 0.0), max(e_max, 0.0)
            total = e0 + e1 + e2
            if nx * points[i, j, 0] + ny * points[i, j, 1] + nz * points[i, j, 2] > 0:
                nx, ny, nz = -nx, -ny, -nz
            normals[i, j, 0], normals[i, j, 1], normals[i, j, 2] = nx, ny, nz
            curvature[i, j] = e0 / total if total > 0 else 0.0
    return normals, curvature


def grid_normals(
    points: np.ndarray, half_window: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normals of an organized cloud from integral-image box covariances.

    Each pixel's window sums are four look-ups in integral images of the centred coordinates
    and their products; its covariance's smallest eigenvector (closed form, as
    :func:`smallest_eigvecs`) is the normal. Compiled loops do the gathering and the
    per-pixel algebra, numpy the power and the arc cosine, so that the result is the
    vectorised computation's to the last bit.

    Parameters
    ----------
    points : (h, w, 3) float, NaN where invalid.
    half_window : (h, w) int half-width of each pixel's box window, in pixels.

    Returns
    -------
    normals : (h, w, 3) float32 unit normals towards the origin (NaN where invalid).
    curvature : (h, w) float32 surface variation.
    valid : (h, w) bool, a valid point with at least 3 valid window neighbours.
    """
    points = np.ascontiguousarray(points)
    ok, cov, det_num, spread = _grid_moments_kernel(
        points, np.ascontiguousarray(half_window, dtype=np.int64)
    )
    safe = np.where(spread > 0, spread, 1.0)
    phi = np.arccos(np.clip(det_num / (safe**3) / 2.0, -1.0, 1.0)) / 3.0
    normals, curvature = _grid_eigen_kernel(points, ok, cov, spread, phi)
    return normals, curvature, ok


def knn_normals(points: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA normals over the k nearest neighbours of each point of an (N, 3) cloud.

    Returns
    -------
    normals : (N, 3) float32 towards the origin.
    curvature : (N,) float32.
    neighbors : (N, k) int indices (each point's own index first).
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    k = int(min(k, len(pts)))
    tree = cKDTree(pts)
    _, idx = tree.query(pts, k=k, workers=-1)
    idx = np.asarray(idx).reshape(len(pts), k)
    nb = pts[idx]
    mean = nb.mean(axis=1, keepdims=True)
    d = nb - mean
    cov = np.einsum("nki,nkj->nij", d, d) / k
    evals, normal = smallest_eigvecs(cov)
    evals = np.clip(evals, 0.0, None)
    total = evals.sum(axis=1)
    curv = np.where(total > 0, evals[:, 0] / np.where(total > 0, total, 1.0), 0.0)
    flip = np.einsum("ij,ij->i", normal, pts) > 0
    normal[flip] *= -1.0
    return normal.astype(np.float32), curv.astype(np.float32), idx


@njit(cache=True)
def median3x3(image: np.ndarray) -> np.ndarray:
    """3 x 3 median of a (h, w) float image, edges repeated.

    The same as ``ndimage.median_filter(image, size=3, mode="nearest")`` (infinities are
    ordinary values; NaN is not allowed), by the 19-exchange median network of nine values,
    several times faster.
    """
    h, w = image.shape
    out = np.empty_like(image)
    for i in range(h):
        i0, i2 = max(i - 1, 0), min(i + 1, h - 1)
        for j in range(w):
            j0, j2 = max(j - 1, 0), min(j + 1, w - 1)
            p0, p1, p2 = image[i0, j0], image[i0, j], image[i0, j2]
            p3, p4, p5 = image[i, j0], image[i, j], image[i, j2]
            p6, p7, p8 = image[i2, j0], image[i2, j], image[i2, j2]
            p1, p2 = min(p1, p2), max(p1, p2)
            p4, p5 = min(p4, p5), max(p4, p5)
            p7, p8 = min(p7, p8), max(p7, p8)
            p0, p1 = min(p0, p1), max(p0, p1)
            p3, p4 = min(p3, p4), max(p3, p4)
            p6, p7 = min(p6, p7), max(p6, p7)
            p1, p2 = min(p1, p2), max(p1, p2)
            p4, p5 = min(p4, p5), max(p4, p5)
            p7, p8 = min(p7, p8), max(p7, p8)
            p3 = max(p0, p3)
            p5 = min(p5, p8)
            p4, p7 = min(p4, p7), max(p4, p7)
            p6 = max(p3, p6)
            p4 = max(p1, p4)
            p2 = min(p2, p5)
            p4 = min(p4, p7)
            p4, p2 = min(p4, p2), max(p4, p2)
            p4 = max(p6, p4)
            out[i, j] = min(p4, p2)
    return out


def depth_edges(points: np.ndarray, factor: float) -> np.ndarray:
    """(h, w) bool: pixels beside a range jump larger than ``factor`` x range.

    The range image is median-filtered (3 x 3) first, so that depth noise hopping between
    quantization levels is not taken for an edge while a recess's step is kept. Missing
    returns are not edges: the window sums simply leave them out.

    Parameters
    ----------
    points : (h, w, 3) float32 or float64, metres, NaN where invalid.
    factor : range step, as a share of the range, that is an edge.
    """
    pts = np.ascontiguousarray(points)
    raw, _ = _ranges_kernel(pts, pts.dtype.type(np.finfo(pts.dtype).max))
    return _depth_edges_kernel(raw, pts.dtype.type(factor))


@njit(cache=True)
def _ranges_kernel(points: np.ndarray, big: float) -> tuple[np.ndarray, np.ndarray]:
    """Range image of an (h, w, 3) organized cloud, twice: ``(raw, filled)`` (h, w).

    ``raw`` is ``np.linalg.norm(points, axis=2)`` (NaN where a coordinate is), ``filled`` the
    same of ``np.nan_to_num(points, nan=0.0)`` (NaN coordinates 0, infinities ``± big``, the
    largest finite value); both in the points' precision, adding ``(x² + y²) + z²`` as
    numpy does.
    """
    h, w = points.shape[0], points.shape[1]
    raw = np.empty((h, w), dtype=points.dtype)
    filled = np.empty((h, w), dtype=points.dtype)
    for i in range(h):
        for j in range(w):
            x, y, z = points[i, j, 0], points[i, j, 1], points[i, j, 2]
            raw[i, j] = np.sqrt((x * x + y * y) + z * z)
            if np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
                filled[i, j] = raw[i, j]
                continue
            x = big - big if np.isnan(x) else (big if x > 0 else -big) if np.isinf(x) else x
            y = big - big if np.isnan(y) else (big if y > 0 else -big) if np.isinf(y) else y
            z = big - big if np.isnan(z) else (big if z > 0 else -big) if np.isinf(z) else z
            filled[i, j] = np.sqrt((x * x + y * y) + z * z)
    return raw, filled


@njit(cache=True)
def _depth_edges_kernel(raw: np.ndarray, factor: float) -> np.ndarray:
    """:func:`depth_edges` of the range image ``raw`` (h, w), NaN where invalid.

    ``factor`` is of ``raw``'s precision, so that the comparisons are numpy's: in single
    precision for single-precision ranges.
    """
    h, w = raw.shape
    edge = np.zeros((h, w), dtype=np.bool_)
    if not factor > 0:
        return edge
    filled = np.empty_like(raw)
    for i in range(h):
        for j in range(w):
            filled[i, j] = raw[i, j] if np.isfinite(raw[i, j]) else np.inf
    rng = median3x3(filled)
    for i in range(h):
        for j in range(w):
            if not (np.isfinite(raw[i, j]) and np.isfinite(rng[i, j])):
                rng[i, j] = np.nan
    # a comparison with NaN is false, so a missing range is never beside a jump
    for i in range(h):
        for j in range(w - 1):
            a, b = rng[i, j], rng[i, j + 1]
            if abs(a - b) > factor * min(a, b):
                edge[i, j] = edge[i, j + 1] = True
    for i in range(h - 1):
        for j in range(w):
            a, b = rng[i, j], rng[i + 1, j]
            if abs(a - b) > factor * min(a, b):
                edge[i, j] = edge[i + 1, j] = True
    return edge


def window_half_widths(
    points: np.ndarray, pixel_angle: float, params: NormalParams, stride: int = 1
) -> np.ndarray:
    """Per-pixel half-width of the normal window.

    The k-neighbour window, widened to span ``radius_m`` at the pixel's range, and narrowed so
    that it does not reach across a depth edge (PCL's depth-change-factor idea): normals next
    to a recessed door stay those of the door and of the wall, not a blend of both.

    Parameters
    ----------
    points : (h, w, 3) float32 or float64, metres, NaN where invalid.
    pixel_angle : angular size of one pixel, radians.
    params : the stage's parameters.
    stride : grid decimation of ``points`` (the depth-change factor is per full pixel).

    Returns
    -------
    (h, w) int64 half-widths, in pixels.
    """
    base = max(1, round((math.sqrt(params.k_neighbors) - 1) / 2))
    pts = np.ascontiguousarray(points)
    real = pts.dtype.type
    raw, filled = _ranges_kernel(pts, real(np.finfo(pts.dtype).max))
    edges = _depth_edges_kernel(raw, real(params.depth_change_factor * stride))
    return _half_widths_kernel(
        filled,
        edges,
        real(params.radius_m),
        real(pixel_angle),
        real(1e-6),
        base,
        params.max_window_px,
    )


@njit(cache=True)
def _half_widths_kernel(
    rng: np.ndarray,
    edges: np.ndarray,
    radius: float,
    pixel_angle: float,
    eps: float,
    base: int,
    max_px: int,
) -> np.ndarray:
    """:func:`window_half_widths` from the range image and the depth edges.

    The metric half-width ``ceil(radius / (max(rng, 1e-6) * pixel_angle))`` is computed in
    ``rng``'s precision (``radius`` and ``pixel_angle`` are of it, as numpy casts Python
    floats), NaN taken for ``base`` and +inf for ``max_px``, then raised to ``base`` and
    clipped to [1, max(max_px, base)]. Where there are edges, it is cut to one less than the
    chessboard distance to the nearest edge pixel (at least 1): the distance comes from the
    two-pass chamfer transform with unit steps to all eight neighbours, which is exact for
    the chessboard metric (``ndimage.distance_transform_cdt``'s).

    Parameters
    ----------
    rng : (h, w) float range image, no NaN.
    edges : (h, w) bool depth edges.
    """
    h, w = rng.shape
    cap = max(max_px, base)
    half = np.empty((h, w), dtype=np.int64)
    for i in range(h):
        for j in range(w):
            den = max(rng[i, j], eps) * pixel_angle
            if den != 0:
                q = radius / den
            elif radius != 0 and not np.isnan(radius):  # numpy's x / 0, by the signs
                q = np.inf if (radius > 0) == (math.copysign(1.0, den) > 0) else -np.inf
            else:
                q = np.nan
            if np.isnan(q):
                v = base
            elif q >= cap:  # ceil(q) >= cap, +inf too (max_px, then clipped, is cap as well)
                v = cap
            elif q <= 0:  # ceil(q) <= 0 < base, -inf too
                v = base
            else:
                v = max(math.ceil(q), base)
            half[i, j] = min(max(v, 1), cap)
    if not edges.any():
        return half
    # chessboard distance to the nearest edge pixel: forward, then backward chamfer pass
    far = h + w
    dist = np.empty((h, w), dtype=np.int64)
    for i in range(h):
        for j in range(w):
            d = 0 if edges[i, j] else far
            if d:
                if j > 0:
                    d = min(d, dist[i, j - 1] + 1)
                if i > 0:
                    for b in range(max(j - 1, 0), min(j + 2, w)):
                        d = min(d, dist[i - 1, b] + 1)
            dist[i, j] = d
    for i in range(h - 1, -1, -1):
        for j in range(w - 1, -1, -1):
            d = dist[i, j]
            if d:
                if j < w - 1:
                    d = min(d, dist[i, j + 1] + 1)
                if i < h - 1:
                    for b in range(max(j - 1, 0), min(j + 2, w)):
                        d = min(d, dist[i + 1, b] + 1)
                dist[i, j] = d
            half[i, j] = min(half[i, j], max(d - 1, 1))
    return half


@njit(cache=True)
def _decimate_kernel(points: np.ndarray, stride: int) -> np.ndarray:
    """``np.ascontiguousarray(points[::stride, ::stride])`` of an (H, W, 3) scan, copied in one
    loop (numpy's strided copy of the three coordinates is several times slower)."""
    h = (points.shape[0] + stride - 1) // stride
    w = (points.shape[1] + stride - 1) // stride
    out = np.empty((h, w, 3), dtype=points.dtype)
    for i in range(h):
        for j in range(w):
            for k in range(3):
                out[i, j, k] = points[i * stride, j * stride, k]
    return out


def estimate_normals(points: np.ndarray, params: NormalParams) -> NormalsResult:
    """Normals and curvature of an aligned cloud, by the grid or the kNN path.

    Parameters
    ----------
    points : (H, W, 3) organized or (N, 3) float32 aligned cloud, metres.
    params : the stage's parameters.
    """
    organized = points.ndim == 3
    method = params.method if params.method != "auto" else ("grid" if organized else "knn")
    if method == "grid" and not organized:
        method = "knn"
    if method == "grid":
        s = params.grid_stride
        sub = _decimate_kernel(points, s)
        angle = pixel_angle_of(sub)
        half = window_half_widths(sub, angle, params, s)
        normals, curvature, valid = grid_normals(sub, half)
        return NormalsResult(sub, normals, curvature, valid, s, "grid", None, angle)
    flat = points.reshape(-1, 3)
    keep = np.isfinite(flat).all(axis=1)
    pts = flat[keep]
    if organized:
        # the kNN path on an organized scan works on its valid points, decimated like the grid
        s = params.grid_stride
        sub = points[::s, ::s].reshape(-1, 3)
        pts = sub[np.isfinite(sub).all(axis=1)]
    normals, curvature, nbrs = knn_normals(pts, params.k_neighbors)
    return NormalsResult(
        pts.astype(np.float32), normals, curvature, np.ones(len(pts), dtype=bool), 1, "knn", nbrs
    )
