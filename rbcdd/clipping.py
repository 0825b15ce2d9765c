"""Which sides of each plane's box are cut, and by what (part of stage ``extents``).

A side of a plane's box is *clipped* when enough of the plane's edge points along it border
the image edge, missing returns, or a surface in front of the plane along their rays (a jamb,
furniture): what was measured there is a lower bound of the extent, not a measurement. An edge
beside a gap of missing returns is occluded, not cut by missing data, when the gap is the
shadow a structured-light sensor's projector leaves beside an occluding edge: the first return
across it stands in front of the plane, and the gap is no wider than that occluder's shadow.
The kernels reproduce numpy's arithmetic bit for bit (the order of its sums, its median), so
the flags are those the numpy code gave.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rbcdd.normals import NormalsResult
from rbcdd.planes import PlanesResult

SIDES = ("left", "right", "top", "bottom")
_OCCLUSION_JUMP_PX = 4.0  # range jump, in pixel spacings, that an occluding edge makes
# a structured-light sensor leaves a shadow (no return) on the far surface beside an occluding
# edge, where its projector's pattern does not reach; this many (decimated) pixels are looked
# across a gap of missing returns for the occluder that cast it, or as many as the shadow of an
# occluder that near can be wide: baseline x (1/range of the occluder - 1/range of the surface)
# radians (the Kinect's projector sits 7.5 cm beside its camera), up to _SHADOW_MAX_PX
_SHADOW_PX = 3
_SHADOW_MAX_PX = 12
_PROJECTOR_BASELINE_M = 0.075


def _edge_flags(normals: NormalsResult, planes: PlanesResult) -> tuple[np.ndarray, ...]:
    """Per plane pixel: is it on the plane's boundary, and is that boundary cut?

    Returns ``(rows, cols, boundary, border, missing, occluded, occluder_depth)`` over every
    labelled pixel (row-major order): a neighbour (8-connected) outside the image (border),
    without a return (missing), or in front of the pixel's plane along its ray (occluded: a
    jamb, furniture), and how far in front of the plane the nearest such occluder is (m, NaN
    where there is none). Off the boundary nothing is flagged.
    """
    labels = planes.labels
    normal = np.stack([p.normal for p in planes.planes]).astype(np.float64)
    offset = np.array([p.offset for p in planes.planes], dtype=np.float64)
    tol = 2.0 * np.array([p.threshold for p in planes.planes], dtype=np.float64)
    angle = normals.pixel_angle if np.isfinite(normals.pixel_angle) else 0.004
    rows, cols, boundary, border, missing, occluded, depth = _neighbour_flags_kernel(
        labels, normals.points, normals.valid, normal, offset, tol, angle, _OCCLUSION_JUMP_PX
    )
    # a gap of missing returns beside the edge may be the shadow that an occluder casts
    gap = np.flatnonzero(missing & ~border)
    if len(gap):
        r, c = rows[gap], cols[gap]
        lab = labels[r, c]
        shadow, shadow_depth = _shadow_occluders(
            normals.points,
            normals.valid,
            r,
            c,
            normal[lab],
            offset[lab],
            tol[lab],
            np.ones(len(gap), dtype=bool),
            angle,
        )
        occluded[gap] |= shadow
        missing[gap] &= ~shadow
        depth[gap] = np.fmin(depth[gap], shadow_depth)
    return rows, cols, boundary, border, missing, occluded, depth


@njit(cache=True)
def _fmin(a: float, b: float) -> float:
    """``np.fmin`` of two floats: the smaller, ignoring a NaN."""
    if np.isnan(a):
        return b
    if np.isnan(b):
        return a
    return a if a <= b else b


@njit(cache=True)
def _norm3(x: float, y: float, z: float) -> float:
    """Length of a 3-vector, adding the squares in the order ``np.linalg.norm(.., axis=1)``
    does, so that it matches it to the bit."""
    return np.sqrt((x * x + y * y) + z * z)


@njit(cache=True)
def _dot3(x: float, y: float, z: float, a: float, b: float, c: float) -> float:
    """``(x, y, z) · (a, b, c)``, adding the products in the order ``np.einsum("ij,ij->i")``
    adds three (in two SIMD lanes: the first and the last, then the middle one), so that it
    matches it to the bit."""
    return (x * a + z * c) + y * b


@njit(cache=True, error_model="numpy")
def _neighbour_flags_kernel(
    labels: np.ndarray,
    pts: np.ndarray,
    valid: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    tol: np.ndarray,
    angle: float,
    jump_px: float,
) -> tuple[np.ndarray, ...]:
    """:func:`_edge_flags` before the look across shadows, from its 8 neighbours per pixel.

    Parameters
    ----------
    labels : (h, w) plane id per pixel, -1 for none.
    pts : (h, w, 3) points, metres.
    valid : (h, w) bool, the pixels with a return.
    normal, offset, tol : (k, 3), (k,), (k,) each plane's unit normal, offset (m) and the
        distance (m) in front of it that an occluder must stand.
    angle : angular size of one pixel (rad).
    jump_px : range jump, in pixel spacings, that an occluding edge makes.

    Returns
    -------
    rows, cols : (n,) int64 every labelled pixel, row-major.
    boundary, border, missing, occluded : (n,) bool.
    depth : (n,) float64 how far in front of the plane the nearest occluder stands (m), NaN
        where there is none.
    """
    h, w = labels.shape
    n = 0
    for r in range(h):
        for c in range(w):
            if labels[r, c] >= 0:
                n += 1
    rows = np.empty(n, dtype=np.int64)
    cols = np.empty(n, dtype=np.int64)
    boundary = np.zeros(n, dtype=np.bool_)
    border = np.zeros(n, dtype=np.bool_)
    missing = np.zeros(n, dtype=np.bool_)
    occluded = np.zeros(n, dtype=np.bool_)
    depth = np.full(n, np.nan)
    i = -1
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab < 0:
                continue
            i += 1
            rows[i], cols[i] = r, c
            # most labelled pixels are inside their plane: rule them out first
            if 0 < r < h - 1 and 0 < c < w - 1:
                if (
                    labels[r - 1, c - 1] == lab
                    and labels[r - 1, c] == lab
                    and labels[r - 1, c + 1] == lab
                    and labels[r, c - 1] == lab
                    and labels[r, c + 1] == lab
                    and labels[r + 1, c - 1] == lab
                    and labels[r + 1, c] == lab
                    and labels[r + 1, c + 1] == lab
                ):
                    continue
            boundary[i] = True
            rng_p = _norm3(float(pts[r, c, 0]), float(pts[r, c, 1]), float(pts[r, c, 2]))
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    if dr == 0 and dc == 0:
                        continue
                    r2, c2 = r + dr, c + dc
                    if r2 < 0 or r2 >= h or c2 < 0 or c2 >= w:
                        border[i] = True
                        continue
                    if not valid[r2, c2]:
                        missing[i] = True
                        continue
                    if labels[r2, c2] == lab:
                        continue
                    qx, qy, qz = float(pts[r2, c2, 0]), float(pts[r2, c2, 1]), float(pts[r2, c2, 2])
                    rng_q = _norm3(qx, qy, qz)
                    dot = _dot3(qx, qy, qz, normal[lab, 0], normal[lab, 1], normal[lab, 2])
                    t_plane = -offset[lab] / (dot / rng_q)
                    # an occluder stands in front of the plane with a jump in range: a surface
                    # that meets the plane at a corner (the floor at a door's foot, the far
                    # jamb) does not
                    jump = rng_p - rng_q > jump_px * rng_p * angle
                    if t_plane > 0 and rng_q < t_plane - tol[lab] and jump:
                        occluded[i] = True
                        depth[i] = _fmin(depth[i], dot + offset[lab])
    return rows, cols, boundary, border, missing, occluded, depth


def range_to_plane(
    q: np.ndarray, rng: np.ndarray, normal: np.ndarray, offset: np.ndarray | float
) -> np.ndarray:
    """Range (m) at which the ray through each return ``q`` (M, 3), of range ``rng`` (M,),
    meets the plane ``normal · p + offset = 0`` (normals (M, 3), offsets (M,) or one); not
    positive or not finite where the ray meets it behind the sensor or runs parallel to it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(-offset / (np.einsum("ij,ij->i", q, normal) / rng))


def _shadow_occluders(
    pts: np.ndarray,
    valid: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    tol: np.ndarray,
    gap: np.ndarray,
    angle: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Edge pixels next to missing returns whose gap is a shadow cast by an occluder.

    From each pixel flagged in ``gap``, look along the four image axes across the missing
    pixels; if the first return beyond them stands in front of the pixel's plane with a jump in
    range, and the gap is no wider than ``_SHADOW_PX`` or than the projector's shadow of that
    return could be, the edge is occluded (by that return's surface), not cut by missing data.

    Parameters
    ----------
    pts : (h, w, 3) points, metres; ``valid`` (h, w) bool, the pixels with a return.
    rows, cols : (n,) the edge pixels.
    normal, offset, tol : (n, 3), (n,), (n,) each pixel's plane (unit normal, offset in m) and
        the distance (m) in front of it that an occluder must stand.
    gap : (n,) bool, the pixels to look from.
    angle : angular size of one pixel (rad).

    Returns
    -------
    shadow : (n,) bool over ``rows``/``cols``.
    depth : (n,) how far in front of the plane the occluder stands (m), NaN where none.
    """
    # the constants are passed, not read by the kernel, which would freeze them when compiled
    return _shadow_occluders_kernel(
        pts,
        valid,
        np.asarray(rows, dtype=np.int64),
        np.asarray(cols, dtype=np.int64),
        np.asarray(normal, dtype=np.float64),
        np.asarray(offset, dtype=np.float64),
        np.asarray(tol, dtype=np.float64),
        np.asarray(gap, dtype=np.bool_),
        float(angle),
        _SHADOW_PX,
        _SHADOW_MAX_PX,
        _PROJECTOR_BASELINE_M,
        _OCCLUSION_JUMP_PX,
    )


@njit(cache=True, error_model="numpy")
def _shadow_occluders_kernel(
    pts: np.ndarray,
    valid: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    normal: np.ndarray,
    offset: np.ndarray,
    tol: np.ndarray,
    gap: np.ndarray,
    angle: float,
    shadow_px: int,
    max_px: int,
    baseline: float,
    jump_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_shadow_occluders`, one pixel and one image axis at a time.

    ``shadow_px``, ``max_px``, ``baseline`` (m) and ``jump_px`` are ``_SHADOW_PX``,
    ``_SHADOW_MAX_PX``, ``_PROJECTOR_BASELINE_M`` and ``_OCCLUSION_JUMP_PX``; the other
    parameters and the returns are those of :func:`_shadow_occluders`.
    """
    h, w = valid.shape
    n = len(rows)
    shadow = np.zeros(n, dtype=np.bool_)
    depth = np.full(n, np.nan)
    for i in range(n):
        if not gap[i]:
            continue
        r, c = rows[i], cols[i]
        p_rng = _norm3(float(pts[r, c, 0]), float(pts[r, c, 1]), float(pts[r, c, 2]))
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            for k in range(1, max_px + 2):
                r2, c2 = r + dr * k, c + dc * k
                if r2 < 0 or r2 >= h or c2 < 0 or c2 >= w:
                    break
                if not valid[r2, c2]:
                    continue  # still inside the gap
                if k == 1:
                    break  # the first step must be into the gap
                qx, qy, qz = float(pts[r2, c2, 0]), float(pts[r2, c2, 1]), float(pts[r2, c2, 2])
                rng_q = _norm3(qx, qy, qz)
                dot = _dot3(qx, qy, qz, normal[i, 0], normal[i, 1], normal[i, 2])
                t_plane = -offset[i] / (dot / rng_q)
                jump = p_rng - rng_q > jump_px * p_rng * angle
                cast = baseline * (1.0 / rng_q - 1.0 / p_rng) / angle
                narrow = k - 1 <= shadow_px or k - 2 <= cast
                if t_plane > 0 and rng_q < t_plane - tol[i] and jump and narrow:
                    shadow[i] = True
                    depth[i] = _fmin(depth[i], dot + offset[i])
                break  # landed on the first return beyond the gap
    return shadow, depth


def side_clipping(
    normals: NormalsResult,
    planes: PlanesResult,
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    clip_fraction: float,
) -> list[tuple[dict[str, bool], dict[str, str], dict[str, float], dict[str, float]]]:
    """Which sides of each plane's box are cut by the image border, missing data or an occluder.

    Also, per side, how far in front of the plane its occluder stands (median, m) and how long
    the occluded stretch of the edge is (m), NaN and 0 where nothing occludes it.
    """
    rows, cols, boundary, border, missing, occluded, occ_depth = _edge_flags(normals, planes)
    angle = normals.pixel_angle if np.isfinite(normals.pixel_angle) else 0.004
    clipped, reason, depth, length = _clipping_kernel(
        normals.points,
        rows,
        cols,
        planes.labels[rows, cols],
        boundary,
        border,
        missing,
        occluded,
        occ_depth,
        np.stack([b[0] for b in boxes]).astype(np.float64),
        np.stack([b[1] for b in boxes]).astype(np.float64),
        np.stack([b[2] for b in boxes]).astype(np.float64) / 2,
        angle,
        clip_fraction,
    )
    names = ("border", "missing", "occluded")
    return [
        (
            {side: bool(clipped[s, i]) for s, side in enumerate(SIDES)},
            {side: names[reason[s, i]] if clipped[s, i] else "" for s, side in enumerate(SIDES)},
            {side: float(depth[s, i]) for s, side in enumerate(SIDES)},
            {side: float(length[s, i]) for s, side in enumerate(SIDES)},
        )
        for i in range(len(boxes))
    ]


@njit(cache=True)
def _clipping_kernel(
    pts: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    lab: np.ndarray,
    boundary: np.ndarray,
    border: np.ndarray,
    missing: np.ndarray,
    occluded: np.ndarray,
    occ_depth: np.ndarray,
    centers: np.ndarray,
    axes: np.ndarray,
    halves: np.ndarray,
    angle: float,
    clip_fraction: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_clipping` from the edge flags of every labelled pixel.

    Parameters
    ----------
    pts : (h, w, 3) points, metres.
    rows, cols, lab : (n,) every labelled pixel and its plane.
    boundary, border, missing, occluded, occ_depth : (n,) :func:`_edge_flags` of them.
    centers, axes, halves : (k, 3), (k, 3, 3), (k, 3) each plane's box: centre (m), axes
        (columns) and half its size (m).
    angle : angular size of one pixel (rad).
    clip_fraction : share of a side's edge pixels that must be cut for the side to be.

    Returns
    -------
    clipped : (4, k) bool per side (in ``SIDES`` order) and plane.
    reason : (4, k) the most common kind of cut (0 border, 1 missing, 2 occluded, the first
        of the most common), valid where clipped.
    depth : (4, k) median distance (m) of the side's occluders in front of the plane, NaN
        with fewer than 3 occluded edge pixels.
    length : (4, k) extent (m) of the side's occluded edge pixels along it, 0 with fewer
        than 3.
    """
    k = centers.shape[0]
    n = rows.shape[0]
    # the band of a box's side that holds its edge: a few pixel spacings at the plane's mean
    # range over all its pixels (summed in pixel order, as np.bincount does)
    n_all = np.zeros(k, dtype=np.int64)
    sum_rng = np.zeros(k)
    for i in range(n):
        x, y, z = (
            float(pts[rows[i], cols[i], 0]),
            float(pts[rows[i], cols[i], 1]),
            float(pts[rows[i], cols[i], 2]),
        )
        sum_rng[lab[i]] += np.sqrt(_dot3(x, y, z, x, y, z))
        n_all[lab[i]] += 1
    band = np.empty(k)
    for j in range(k):
        b = 3.0 * (sum_rng[j] / max(n_all[j], 1)) * angle
        band[j] = 0.03 if b < 0.03 else b
    on = np.flatnonzero(boundary)
    m = on.shape[0]
    coords = np.empty((m, 2))
    side = np.zeros((m, 4), dtype=np.bool_)
    kind = np.full(m, -1, dtype=np.int64)  # 0 border, 1 missing, 2 occluded, -1 none
    total = np.zeros((4, k), dtype=np.int64)
    counts = np.zeros((4, 3, k), dtype=np.int64)
    for e in range(m):
        i = on[e]
        j = lab[i]
        d0 = float(pts[rows[i], cols[i], 0]) - centers[j, 0]
        d1 = float(pts[rows[i], cols[i], 1]) - centers[j, 1]
        d2 = float(pts[rows[i], cols[i], 2]) - centers[j, 2]
        for a in range(2):  # the products added in np.einsum("ni,nij->nj")'s order
            coords[e, a] = (d0 * axes[j, 0, a] + d1 * axes[j, 1, a]) + d2 * axes[j, 2, a]
        side[e, 0] = coords[e, 0] >= halves[j, 0] - band[j]
        side[e, 1] = coords[e, 0] <= -halves[j, 0] + band[j]
        side[e, 2] = coords[e, 1] >= halves[j, 1] - band[j]
        side[e, 3] = coords[e, 1] <= -halves[j, 1] + band[j]
        if border[i]:
            kind[e] = 0
        elif missing[i]:
            kind[e] = 1
        elif occluded[i]:
            kind[e] = 2
        for s in range(4):
            if side[e, s]:
                total[s, j] += 1
                if kind[e] >= 0:
                    counts[s, kind[e], j] += 1
    clipped = np.zeros((4, k), dtype=np.bool_)
    reason = np.zeros((4, k), dtype=np.int64)
    depth = np.full((4, k), np.nan)
    length = np.zeros((4, k))
    for s in range(4):
        along = 1 if s < 2 else 0  # left and right run along the height, top and bottom not
        for j in range(k):
            cut = counts[s, 0, j] + counts[s, 1, j] + counts[s, 2, j]
            clipped[s, j] = total[s, j] > 0 and cut / total[s, j] >= clip_fraction
            best = 0
            for c in range(1, 3):
                if counts[s, c, j] > counts[s, best, j]:
                    best = c
            reason[s, j] = best
            n_occ = counts[s, 2, j]
            if n_occ < 3:
                continue
            vals = np.empty(n_occ)
            lo, hi = np.inf, -np.inf
            q = 0
            for e in range(m):
                if side[e, s] and kind[e] == 2 and lab[on[e]] == j:
                    vals[q] = occ_depth[on[e]]
                    lo = min(lo, coords[e, along])
                    hi = max(hi, coords[e, along])
                    q += 1
            length[s, j] = hi - lo
            depth[s, j] = _nanmedian(vals)
    return clipped, reason, depth, length


@njit(cache=True)
def _nanmedian(x: np.ndarray) -> float:
    """``np.nanmedian`` of the (M,) ``x``: the middle value, or the mean of the two middle
    ones computed as numpy does; NaN when every value is NaN."""
    v = np.sort(x[~np.isnan(x)])
    m = v.shape[0]
    if m == 0:
        return np.nan
    if m % 2:
        return v[m // 2]
    return (v[m // 2 - 1] + v[m // 2]) / 2.0
