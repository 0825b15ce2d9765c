"""Extents of each plane (stage ``extents``).

Three boxes, selectable with ``method``:

- ``aabb``: the method's axis-aligned box in the aligned frame (width along y, height along
  z, thickness along x). It is exact only when the heading aligned the plane perfectly; the
  paper's Figure 7 errors come from it.
- ``obb``: a box on the principal axes of the plane's inliers.
- ``hull_rect``: the minimum-area rectangle of the convex hull of the inliers in the plane's
  own 2D frame (rotating calipers), which no heading error can thicken.

Every box side (left = +y, right = -y, top = +z, bottom = -z as seen by the robot) is also
checked against the image: a side whose edge points border the image edge, missing data, or a
surface in front of the plane (a jamb, furniture) is *clipped*, so what was measured there is
a lower bound of the true extent, not a measurement.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numba import njit
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError

from rbcdd.normals import NormalsResult
from rbcdd.params import ExtentParams
from rbcdd.planes import Plane, PlanesResult, group_by_label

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
_Z = np.array([0.0, 0.0, 1.0])
# a plane with an inlier distance this wide (m; far away, the planes stage widens it to the
# noise) is boxed on its core points (_core_points), not on every inlier
_CORE_THRESHOLD_M = 0.05
_CORE_SHARE = 0.35


@dataclass(frozen=True)
class Extent:
    """The box of one plane.

    Attributes
    ----------
    plane_id : the plane's id.
    method : "aabb", "obb" or "hull_rect".
    center : (3,) box centre, aligned frame, metres.
    axes : (3, 3) columns are the width, height and thickness directions (unit).
    size : (3,) width, height, thickness in metres.
    clipped : side -> whether the side is cut (a lower bound).
    clip_reason : side -> "border", "missing", "occluded" or "".
    fill : share of the box's face (in cells of a few point spacings) that holds points: near
        1 for a surface, small for a sliver of points that only spans the box (a blended edge);
        0 when an empty band that the sensor saw through crosses the whole width (the pieces
        of a surface above and below an opening).
    occluder_depth : side -> how far in front of the plane the occluder of that side stands
        (median, m; NaN when nothing occludes it).
    occluded_length : side -> length of the occluded stretch of that edge (m).
    """

    plane_id: int
    method: str
    center: np.ndarray
    axes: np.ndarray
    size: np.ndarray
    clipped: dict[str, bool] = field(default_factory=dict)
    clip_reason: dict[str, str] = field(default_factory=dict)
    fill: float = 1.0
    occluder_depth: dict[str, float] = field(default_factory=dict)
    occluded_length: dict[str, float] = field(default_factory=dict)

    @property
    def width(self) -> float:
        return float(self.size[0])

    @property
    def height(self) -> float:
        return float(self.size[1])

    def corners(self) -> np.ndarray:
        """(8, 3) box corners, aligned frame."""
        signs = np.array(
            [[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float
        )
        return self.center + (signs * (self.size / 2)) @ self.axes.T

    def side_coordinate(self, side: str) -> float:
        """Coordinate of a side along its axis, relative to the centre (metres)."""
        half = self.size / 2
        return {"left": half[0], "right": -half[0], "top": half[1], "bottom": -half[1]}[side]


@dataclass(frozen=True)
class ExtentsResult:
    """One :class:`Extent` per plane, in plane order."""

    extents: tuple[Extent, ...]
    method: str
    reason: str = ""


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same products and differences without its overhead."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def plane_frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane (width, height) unit directions: width horizontal (+y for a wall facing us)."""
    u = _cross(normal, _Z)
    if np.linalg.norm(u) < 1e-6:  # a horizontal plane: width along y, "height" along x
        u = np.array([0.0, 1.0, 0.0]) - normal * normal[1]
    u /= np.linalg.norm(u)
    v = _cross(u, normal)
    if v[2] < 0 or (abs(v[2]) < 1e-9 and v[0] < 0):
        v = -v
    return u, v / np.linalg.norm(v)


def hull_candidates(xy: np.ndarray) -> np.ndarray:
    """(M,) bool: the 2D points that may be vertices of the convex hull of ``xy`` (M, 2).

    Akl and Toussaint's filter: the points extreme along x, y, x + y and x - y span a convex
    polygon, and no point strictly inside it is a hull vertex. On a plane's many inliers it
    leaves a few percent of them, so qhull does a fraction of the work for the same hull.
    """
    if len(xy) < 16:
        return np.ones(len(xy), dtype=bool)
    return _hull_candidates_kernel(np.ascontiguousarray(xy, dtype=np.float64))


@njit(cache=True)
def _hull_candidates_kernel(xy: np.ndarray) -> np.ndarray:
    m = xy.shape[0]
    # extremes in counter-clockwise order of their outward directions, from -x round to -x+y:
    # min x, min x+y, min y, max x-y, max x, max x+y, max y, min x-y (first index on ties)
    ext = np.zeros(8, dtype=np.int64)
    best = np.full(8, np.inf)
    for i in range(m):
        x, y = xy[i, 0], xy[i, 1]
        if x < best[0]:
            best[0], ext[0] = x, i
        if x + y < best[1]:
            best[1], ext[1] = x + y, i
        if y < best[2]:
            best[2], ext[2] = y, i
        if y - x < best[3]:
            best[3], ext[3] = y - x, i
        if -x < best[4]:
            best[4], ext[4] = -x, i
        if -x - y < best[5]:
            best[5], ext[5] = -x - y, i
        if -y < best[6]:
            best[6], ext[6] = -y, i
        if x - y < best[7]:
            best[7], ext[7] = x - y, i
    px = np.empty(8)
    py = np.empty(8)
    n = 0
    for k in range(8):
        qx, qy = xy[ext[k], 0], xy[ext[k], 1]
        if n == 0 or qx != px[n - 1] or qy != py[n - 1]:
            px[n], py[n] = qx, qy
            n += 1
    if n > 1 and px[n - 1] == px[0] and py[n - 1] == py[0]:
        n -= 1
    keep = np.ones(m, dtype=np.bool_)
    if n < 3:
        return keep
    ex = np.empty(n)
    ey = np.empty(n)
    for k in range(n):
        ex[k] = px[(k + 1) % n] - px[k]
        ey[k] = py[(k + 1) % n] - py[k]
    for i in range(m):
        x, y = xy[i, 0], xy[i, 1]
        inside = True
        for k in range(n):
            if not ex[k] * (y - py[k]) - ey[k] * (x - px[k]) > 0:
                inside = False
                break
        keep[i] = not inside
    return keep


def min_area_rect(xy: np.ndarray) -> tuple[float, np.ndarray]:
    """Angle (rad) of the minimum-area enclosing rectangle of 2D points, and its hull (k, 2)."""
    try:
        cand = xy[hull_candidates(xy)]
        hull = cand[ConvexHull(cand).vertices]
    except (QhullError, ValueError):
        return 0.0, xy
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    c, s = np.cos(angles), np.sin(angles)
    # rotate the hull by -angle for every candidate at once
    xr = hull[:, 0][None] * c[:, None] + hull[:, 1][None] * s[:, None]
    yr = -hull[:, 0][None] * s[:, None] + hull[:, 1][None] * c[:, None]
    area = np.ptp(xr, axis=1) * np.ptp(yr, axis=1)
    best = float(angles[int(np.argmin(area))])
    # prefer the representative closest to the plane frame's own axes
    if best > np.pi / 4:
        best -= np.pi / 2
    return best, hull


def _box_from_axes(pts: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    coords = axes.T @ pts.T  # (3, M): reducing (M, 3) along its first axis is far slower
    lo, hi = coords.min(axis=1), coords.max(axis=1)
    return axes @ ((lo + hi) / 2), hi - lo


def box_of(pts: np.ndarray, plane: Plane, method: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(center, axes, size)`` of the inliers ``pts`` (M, 3) by ``method``."""
    if method == "aabb":
        axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # y, z, x columns
        center, size = _box_from_axes(pts, axes)
        return center, axes, size
    u, v = plane_frame(plane.normal)
    if method == "obb":
        d = pts - pts.mean(axis=0)
        d2 = np.stack([d @ u, d @ v], axis=1)
        _, vecs = np.linalg.eigh(d2.T @ d2)
        e = vecs[:, 1]  # principal in-plane direction
        a = float(np.arctan2(e[1], e[0]))
    else:
        a, _ = min_area_rect(np.stack([pts @ u, pts @ v], axis=1))
    ca, sa = np.cos(a), np.sin(a)
    w_dir, h_dir = ca * u + sa * v, -sa * u + ca * v
    # width is the more horizontal of the two in-plane axes; keep +y / +z senses
    if abs(h_dir[2]) < abs(w_dir[2]):
        w_dir, h_dir = h_dir, w_dir
    if w_dir @ u < 0:
        w_dir = -w_dir
    if h_dir @ v < 0:
        h_dir = -h_dir
    axes = np.stack([w_dir, h_dir, plane.normal], axis=1)
    center, size = _box_from_axes(pts, axes)
    return center, axes, size


def _edge_flags(normals: NormalsResult, planes: PlanesResult) -> tuple[np.ndarray, ...]:
    """Per plane pixel: is it on the plane's boundary, and is that boundary cut?

    Returns ``(rows, cols, boundary, border, missing, occluded, occluder_depth)`` over every
    labelled pixel: a neighbour (8-connected) outside the image (border), without a return
    (missing), or in front of the pixel's plane along its ray (occluded: a jamb, furniture),
    and how far in front of the plane the nearest such occluder is (NaN where there is none).
    """
    labels = planes.labels
    h, w = labels.shape
    all_rows, all_cols = np.nonzero(labels >= 0)
    # every flag below needs a neighbour off the pixel's plane: classify the boundary only
    on_edge = _boundary(labels)[all_rows, all_cols]
    rows, cols = all_rows[on_edge], all_cols[on_edge]
    lab = labels[rows, cols]
    normal = np.stack([p.normal for p in planes.planes])[lab]
    offset = np.array([p.offset for p in planes.planes])[lab]
    tol = 2.0 * np.array([p.threshold for p in planes.planes])[lab]
    pts = normals.points
    valid = normals.valid
    angle = normals.pixel_angle if np.isfinite(normals.pixel_angle) else 0.004
    n = len(rows)
    boundary = np.zeros(n, bool)
    border = np.zeros(n, bool)
    missing = np.zeros(n, bool)
    occluded = np.zeros(n, bool)
    depth = np.full(n, np.nan)
    for dr, dc in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
        r2, c2 = rows + dr, cols + dc
        out = (r2 < 0) | (r2 >= h) | (c2 < 0) | (c2 >= w)
        r2c, c2c = np.clip(r2, 0, h - 1), np.clip(c2, 0, w - 1)
        other = out | (labels[r2c, c2c] != lab)
        boundary |= other
        border |= out
        inv = ~out & ~valid[r2c, c2c]
        missing |= inv
        check = np.flatnonzero(~out & ~inv & other)
        if len(check):
            q = pts[r2c[check], c2c[check]].astype(np.float64)
            rng_q = np.linalg.norm(q, axis=1)
            t_plane = _range_to_plane(q, rng_q, normal[check], offset[check])
            # an occluder stands in front of the plane with a jump in range: a surface that
            # meets the plane at a corner (the floor at a door's foot, the far jamb) does not
            rng_p = np.linalg.norm(pts[rows[check], cols[check]].astype(np.float64), axis=1)
            jump = rng_p - rng_q > _OCCLUSION_JUMP_PX * rng_p * angle
            front = (t_plane > 0) & (rng_q < t_plane - tol[check]) & jump
            occluded[check] |= front
            d = np.einsum("ij,ij->i", q, normal[check]) + offset[check]
            hit = check[front]
            depth[hit] = np.fmin(depth[hit], d[front])
    shadow, shadow_depth = _shadow_occluders(
        pts, valid, rows, cols, normal, offset, tol, missing & ~border, angle
    )
    occluded |= shadow
    missing &= ~shadow
    depth = np.fmin(depth, shadow_depth)
    flags = []  # back to every labelled pixel; off the boundary nothing is flagged
    for f in (boundary, border, missing, occluded):
        full = np.zeros(len(all_rows), dtype=bool)
        full[on_edge] = f
        flags.append(full)
    full_depth = np.full(len(all_rows), np.nan)
    full_depth[on_edge] = depth
    return all_rows, all_cols, *flags, full_depth


def _range_to_plane(
    q: np.ndarray, rng: np.ndarray, normal: np.ndarray, offset: np.ndarray | float
) -> np.ndarray:
    """Range (m) at which the ray through each return ``q`` (M, 3), of range ``rng`` (M,),
    meets the plane ``normal · p + offset = 0`` (normals (M, 3), offsets (M,) or one); not
    positive or not finite where the ray meets it behind the sensor or runs parallel to it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(-offset / (np.einsum("ij,ij->i", q, normal) / rng))


def _boundary(labels: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels with an 8-neighbour outside the image or of another label."""
    h, w = labels.shape
    padded = np.full((h + 2, w + 2), np.iinfo(labels.dtype).min, dtype=labels.dtype)
    padded[1:-1, 1:-1] = labels
    out = np.zeros((h, w), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                out |= padded[1 + dr : h + 1 + dr, 1 + dc : w + 1 + dc] != labels
    return out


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

    Returns
    -------
    shadow : (n,) bool over ``rows``/``cols``.
    depth : (n,) how far in front of the plane the occluder stands (m), NaN where none.
    """
    h, w = valid.shape
    n = len(rows)
    shadow = np.zeros(n, bool)
    depth = np.full(n, np.nan)
    todo = np.flatnonzero(gap)
    if not len(todo):
        return shadow, depth
    r, c = rows[todo], cols[todo]
    p_rng = np.linalg.norm(pts[r, c].astype(np.float64), axis=1)
    for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        open_ = np.ones(len(todo), bool)  # still inside the gap
        for k in range(1, _SHADOW_MAX_PX + 2):
            r2, c2 = r + dr * k, c + dc * k
            inside = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
            open_ &= inside
            r2c, c2c = np.clip(r2, 0, h - 1), np.clip(c2, 0, w - 1)
            ok = valid[r2c, c2c]
            if k == 1:
                open_ &= ~ok  # the first step must be into the gap
                continue
            land = np.flatnonzero(open_ & ok)
            open_ &= ~ok
            if not len(land):
                if not open_.any():
                    break  # every look has landed or left the image
                continue
            more = bool(open_.any())
            i = todo[land]
            q = pts[r2c[land], c2c[land]].astype(np.float64)
            rng_q = np.linalg.norm(q, axis=1)
            t_plane = _range_to_plane(q, rng_q, normal[i], offset[i])
            jump = p_rng[land] - rng_q > _OCCLUSION_JUMP_PX * p_rng[land] * angle
            with np.errstate(divide="ignore"):
                cast = _PROJECTOR_BASELINE_M * (1.0 / rng_q - 1.0 / p_rng[land]) / angle
            narrow = (k - 1 <= _SHADOW_PX) | (k - 2 <= cast)
            front = (t_plane > 0) & (rng_q < t_plane - tol[i]) & jump & narrow
            shadow[i[front]] = True
            d = np.einsum("ij,ij->i", q[front], normal[i[front]]) + offset[i[front]]
            depth[i[front]] = np.fmin(depth[i[front]], d)
            if not more:
                break
    return shadow, depth


def _clipping(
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
    lab = planes.labels[rows, cols]
    k = len(planes.planes)
    centers = np.stack([b[0] for b in boxes])
    axes = np.stack([b[1] for b in boxes])
    halves = np.stack([b[2] for b in boxes]) / 2
    p = normals.points[rows, cols].astype(np.float64)
    rng = np.sqrt(np.einsum("ij,ij->i", p, p))
    angle = normals.pixel_angle if np.isfinite(normals.pixel_angle) else 0.004
    counts_all = np.bincount(lab, minlength=k)
    mean_rng = np.bincount(lab, rng, minlength=k) / np.maximum(counts_all, 1)
    # only boundary pixels count below: keep just those
    on = np.flatnonzero(boundary)
    lab, p, border, missing, occluded, occ_depth = (
        lab[on],
        p[on],
        border[on],
        missing[on],
        occluded[on],
        occ_depth[on],
    )
    boundary = np.ones(len(on), dtype=bool)
    coords = np.einsum("ni,nij->nj", p - centers[lab], axes[lab])
    band = np.maximum(3.0 * mean_rng * angle, 0.03)[lab]
    hl = halves[lab]
    side_masks = {
        "left": coords[:, 0] >= hl[:, 0] - band,
        "right": coords[:, 0] <= -hl[:, 0] + band,
        "top": coords[:, 1] >= hl[:, 1] - band,
        "bottom": coords[:, 1] <= -hl[:, 1] + band,
    }
    kinds = {
        "border": border,
        "missing": missing & ~border,
        "occluded": occluded & ~border & ~missing,
    }
    names = list(kinds)
    along = {"left": 1, "right": 1, "top": 0, "bottom": 0}
    out: list[tuple[dict[str, bool], dict[str, str], dict[str, float], dict[str, float]]] = [
        ({}, {}, {}, {}) for _ in range(k)
    ]
    for side, mask in side_masks.items():
        edge = mask & boundary
        total = np.bincount(lab[edge], minlength=k)
        counts = np.stack([np.bincount(lab[edge & kinds[name]], minlength=k) for name in names])
        cut = counts.sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            is_clipped = (total > 0) & (cut / total >= clip_fraction)
        reason = np.argmax(counts, axis=0)  # the first of the most common kinds
        occ = np.flatnonzero(edge & kinds["occluded"])
        occ_lab = lab[occ]
        n_occ = np.bincount(occ_lab, minlength=k)
        for i, (clipped, reasons, depth, length) in enumerate(out):
            clipped[side] = bool(is_clipped[i])
            reasons[side] = names[reason[i]] if is_clipped[i] else ""
            if n_occ[i] >= 3:
                sel = occ[occ_lab == i]
                depth[side] = float(np.nanmedian(occ_depth[sel]))
                length[side] = float(np.ptp(coords[sel, along[side]]))
            else:
                depth[side], length[side] = float("nan"), 0.0
    return out


def _fill(
    pts: np.ndarray,
    center: np.ndarray,
    axes: np.ndarray,
    size: np.ndarray,
    pixel_angle: float | None,
    seen_through: Callable[[tuple[float, float], float], bool] | None = None,
) -> float:
    """Share of the box face covered by points, on cells of 2.5 point spacings.

    0 for a sliver that only spans its box, and for a surface cut across its whole width by
    an empty band between well-filled rows (:func:`_fill_kernel`) that the sensor saw through:
    ``seen_through((b_lo, b_hi), expected)`` for the band between heights ``b_lo`` and
    ``b_hi`` (m above the box's bottom edge), from which ``expected`` returns would have come
    (None: every such band is a cut). A band hidden by something in front (a table top before
    a leaf) or with no returns (glass, grazing incidence) does not cut the surface.
    """
    if len(pts) == 0 or size[0] <= 0 or size[1] <= 0:
        return 0.0
    if pixel_angle is not None:
        spacing = float(np.median(np.sqrt(np.einsum("ij,ij->i", pts, pts)))) * pixel_angle
    else:
        spacing = float(np.sqrt(size[0] * size[1] / len(pts)))
    cell = max(2.5 * spacing, 1e-3)
    ab = (pts - center) @ axes[:, :2] + size[:2] / 2
    nx = max(1, int(np.ceil(size[0] / cell)))
    ny = max(1, int(np.ceil(size[1] / cell)))
    fill, gap_lo, gap_hi = _fill_kernel(ab, cell, nx, ny)
    if gap_lo < 0:
        return fill
    per_cell = len(pts) / max(fill * nx * ny, 1.0)
    expected = per_cell * nx * (gap_hi - gap_lo + 1)
    if seen_through is None or seen_through((gap_lo * cell, (gap_hi + 1) * cell), expected):
        return 0.0
    return fill


_GAP_ROW = 0.1  # a row with less of its cells occupied is a gap across the surface
_FULL_ROW = 0.5  # ... when it lies between two rows with at least this share occupied
_THROUGH_SHARE = 0.5  # of a gap's expected returns that must come from behind it for a cut


@njit(cache=True)
def _fill_kernel(ab: np.ndarray, cell: float, nx: int, ny: int) -> tuple[float, int, int]:
    """:func:`_fill` from the points' face coordinates ``ab`` (M, 2), metres from a corner.

    Returns ``(fill, gap_lo, gap_hi)``: the occupied share of the ``ny`` x ``nx`` cells (0 when
    no row holds even ``_GAP_ROW`` of its cells: a sliver), and the first and last rows of the
    gaps across the surface (-1, -1 for none).
    """
    occupied = np.zeros((ny, nx), dtype=np.bool_)
    for i in range(ab.shape[0]):
        ix = min(max(int(ab[i, 0] / cell), 0), nx - 1)
        iy = min(max(int(ab[i, 1] / cell), 0), ny - 1)
        occupied[iy, ix] = True
    # a surface cut across its whole width (seen through a gap, or pieces of two surfaces in
    # one plane) is not one surface: a row that holds (almost) no points between two
    # well-filled rows is a gap (the sparse rows where a slanted border or a tilted box cuts
    # the plane's ends do not count)
    total = 0
    any_row = False
    first, last = -1, -1
    for r in range(ny):
        count = 0
        for c in range(nx):
            count += occupied[r, c]
        total += count
        if count / nx >= _GAP_ROW:
            any_row = True
        if count / nx >= _FULL_ROW:
            if first < 0:
                first = r
            last = r
    if ny >= 4 and not any_row:
        return 0.0, -1, -1
    gap_lo, gap_hi = -1, -1
    if ny >= 4 and first >= 0:
        for r in range(first, last + 1):
            count = 0
            for c in range(nx):
                count += occupied[r, c]
            if not count / nx >= _GAP_ROW:
                if gap_lo < 0:
                    gap_lo = r
                gap_hi = r
    return total / (nx * ny), gap_lo, gap_hi


def _band_seen_through(
    normals: NormalsResult,
    plane: Plane,
    center: np.ndarray,
    axes: np.ndarray,
    size: np.ndarray,
    band: tuple[float, float],
    expected: float,
) -> bool:
    """Whether the sensor saw through a band across a plane's box: the plane has an opening.

    The band spans the box's width between heights ``band`` (m above its bottom edge). The
    returns whose rays cross the plane inside the band and come from behind it must be at
    least ``_THROUGH_SHARE`` of the ``expected`` returns from the band (pieces of a wall above
    and below an opening, surfaces seen past shelf boards' gaps).
    """
    q = normals.points[normals.valid].astype(np.float64)
    rng = np.sqrt(np.einsum("ij,ij->i", q, q))
    t = _range_to_plane(q, rng, np.broadcast_to(plane.normal, q.shape), plane.offset)
    ok = np.isfinite(t) & (t > 0)
    hit = q[ok] * (t[ok] / rng[ok])[:, None]
    ab = (hit - center) @ axes[:, :2] + size[:2] / 2
    inside = (ab[:, 0] >= 0) & (ab[:, 0] <= size[0]) & (ab[:, 1] >= band[0]) & (ab[:, 1] <= band[1])
    behind = int(np.count_nonzero(inside & (rng[ok] > t[ok] + 2.0 * plane.threshold)))
    return behind >= max(_THROUGH_SHARE * expected, 3.0)


def _core_points(pts: np.ndarray, labels: np.ndarray, p: Plane, idx: np.ndarray) -> np.ndarray:
    """(M,) bool over plane ``p``'s points (flat indices ``idx`` into the grid ``labels``):
    those whose 3 x 3 neighbourhood of the plane's points lies within ``_CORE_SHARE`` of its
    inlier distance of it on average.

    A far plane's inlier distance is as wide as its noise, as deep as a frame: the strips of
    a casing or a jamb beside a leaf fall within it and would widen its box. A strip's returns
    stand off the plane together, a surface's noise averages out over a neighbourhood.
    """
    w = labels.shape[1]
    rows, cols = idx // w, idx % w
    r0, c0 = int(rows.min()), int(cols.min())
    shape = (int(rows.max()) - r0 + 1, int(cols.max()) - c0 + 1)
    grid = np.zeros(shape)
    mask = np.zeros(shape)
    grid[rows - r0, cols - c0] = pts[idx] @ p.normal + p.offset
    mask[rows - r0, cols - c0] = 1.0
    total = ndimage.uniform_filter(grid, size=3, mode="constant")
    count = ndimage.uniform_filter(mask, size=3, mode="constant")
    mean = total[rows - r0, cols - c0] / np.maximum(count[rows - r0, cols - c0], 1e-9)
    core = np.abs(mean) < _CORE_SHARE * p.threshold
    return core if core.sum() >= 3 else np.ones(len(idx), dtype=bool)


def measure_extents(
    normals: NormalsResult, planes: PlanesResult, params: ExtentParams
) -> ExtentsResult:
    """Box and side clipping of every plane.

    Parameters
    ----------
    normals : the normals stage's result (points and validity of the grid).
    planes : the planes stage's result.
    params : the stage's parameters.
    """
    if not planes.planes:
        return ExtentsResult((), params.method, planes.reason or "no planes")
    pts = normals.points.reshape(-1, 3).astype(np.float64)
    order, bounds = group_by_label(planes.labels, len(planes.planes))
    boxes = []
    fills = []
    angle = normals.pixel_angle if np.isfinite(normals.pixel_angle) else None
    for p in planes.planes:
        idx = order[bounds[p.id] : bounds[p.id + 1]]
        on = pts[idx]
        if normals.organized and p.threshold >= _CORE_THRESHOLD_M:
            on = on[_core_points(pts, planes.labels, p, idx)]
        boxes.append(box_of(on, p, params.method))
        through = partial(_band_seen_through, normals, p, *boxes[-1])
        fills.append(_fill(on, *boxes[-1], angle, through))
    if normals.organized:
        clips = _clipping(normals, planes, boxes, params.clip_fraction)
    else:
        clips = [
            (
                dict.fromkeys(SIDES, False),
                dict.fromkeys(SIDES, ""),
                dict.fromkeys(SIDES, float("nan")),
                dict.fromkeys(SIDES, 0.0),
            )
            for _ in boxes
        ]
    out = [
        Extent(p.id, params.method, c, a, s, cl, why, f, od, ol)
        for p, (c, a, s), (cl, why, od, ol), f in zip(
            planes.planes, boxes, clips, fills, strict=True
        )
    ]
    return ExtentsResult(tuple(out), params.method)
