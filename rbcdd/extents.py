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
surface in front of the plane (a jamb, furniture) is *clipped* (:mod:`rbcdd.clipping`), so
what was measured there is a lower bound of the true extent, not a measurement.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numba import njit
from scipy.spatial import ConvexHull, QhullError

from rbcdd.clipping import SIDES, range_to_plane, side_clipping
from rbcdd.exact import box5_mean, median_of
from rbcdd.normals import NormalsResult
from rbcdd.params import ExtentParams
from rbcdd.planes import Plane, PlanesResult, group_by_label

_Z = np.array([0.0, 0.0, 1.0])
# a plane with an inlier distance this wide (m; far away, the planes stage widens it to the
# noise) is boxed on its core points (_core_points), not on every inlier
_CORE_THRESHOLD_M = 0.05
_CORE_SHARE = 0.35
_CORE_FILL = 0.4  # of the window that must be the plane's: a stray pixel alone is no core
_EDGE_LINES = 4  # outermost rows or columns of a far plane that may be left out, per side
_EDGE_LINE_SHARE = 0.5  # a line with less than this share of the median line's points is partial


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
    best = float(
        angles[_min_area_kernel(np.ascontiguousarray(hull), np.cos(angles), np.sin(angles))]
    )
    # prefer the representative closest to the plane frame's own axes
    if best > np.pi / 4:
        best -= np.pi / 2
    return best, hull


@njit(cache=True)
def _min_area_kernel(hull: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> int:
    """Index of the candidate angle whose rotation of the hull has the smallest bounding box.

    Parameters
    ----------
    hull : (k, 2) hull vertices.
    cos, sin : (a,) cosine and sine of each candidate angle.

    Returns
    -------
    The first candidate of the smallest area (width x height of the hull rotated by -angle),
    or the first with a NaN area, as ``np.argmin`` picks.
    """
    best, best_area = 0, np.inf
    for a in range(cos.shape[0]):
        c, s = cos[a], sin[a]
        x_lo, x_hi, y_lo, y_hi = np.inf, -np.inf, np.inf, -np.inf
        nan = False
        for i in range(hull.shape[0]):
            x = hull[i, 0] * c + hull[i, 1] * s
            y = -hull[i, 0] * s + hull[i, 1] * c
            if np.isnan(x) or np.isnan(y):
                nan = True
            x_lo, x_hi = min(x_lo, x), max(x_hi, x)
            y_lo, y_hi = min(y_lo, y), max(y_hi, y)
        area = (x_hi - x_lo) * (y_hi - y_lo)
        if nan or np.isnan(area):
            return a
        if area < best_area:
            best, best_area = a, area
    return best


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
    t = range_to_plane(q, rng, np.broadcast_to(plane.normal, q.shape), plane.offset)
    ok = np.isfinite(t) & (t > 0)
    hit = q[ok] * (t[ok] / rng[ok])[:, None]
    ab = (hit - center) @ axes[:, :2] + size[:2] / 2
    inside = (ab[:, 0] >= 0) & (ab[:, 0] <= size[0]) & (ab[:, 1] >= band[0]) & (ab[:, 1] <= band[1])
    behind = int(np.count_nonzero(inside & (rng[ok] > t[ok] + 2.0 * plane.threshold)))
    return behind >= max(_THROUGH_SHARE * expected, 3.0)


def _core_points(pts: np.ndarray, labels: np.ndarray, p: Plane, idx: np.ndarray) -> np.ndarray:
    """(M,) bool over plane ``p``'s points (flat indices ``idx`` into the grid ``labels``):
    those whose 5 x 5 neighbourhood of the plane's points lies within ``_CORE_SHARE`` of its
    inlier distance of it on average.

    A far plane's inlier distance is as wide as its noise, as deep as a frame: the strips of
    a casing or a jamb beside a leaf fall within it and would widen its box. A strip's returns
    stand off the plane together, a surface's noise averages out over a neighbourhood (a
    3 x 3 mean still keeps a strip pixel in twenty at 5 m). A neighbourhood less than
    ``_CORE_FILL`` the plane's (a stray pixel) is no core, nor is a point fewer than half of
    whose neighbours are. A strip one or two image lines wide still passes that test, its
    window being mostly the leaf's; so the outermost lines (rows, columns) of the plane are
    also left out, up to ``_EDGE_LINES`` a side, while each stands off the plane as a whole
    or holds a part only of a full line's points (:func:`_edge_lines_kernel`).
    """
    w = labels.shape[1]
    rows, cols = idx // w, idx % w
    r0, c0 = int(rows.min()), int(cols.min())
    shape = (int(rows.max()) - r0 + 1, int(cols.max()) - c0 + 1)
    grid = np.zeros(shape)
    mask = np.zeros(shape)
    grid[rows - r0, cols - c0] = pts[idx] @ p.normal + p.offset
    mask[rows - r0, cols - c0] = 1.0
    at = (rows - r0, cols - c0)
    cut = _CORE_SHARE * p.threshold
    # the constants are passed, not read by the kernels, which would freeze them when compiled
    core2d = _core_kernel(grid, mask, cut, _CORE_FILL)
    core = (core2d & _edge_lines_kernel(grid, mask, cut, _EDGE_LINES, _EDGE_LINE_SHARE))[at]
    return core if core.sum() >= 3 else np.ones(len(idx), dtype=bool)


@njit(cache=True)
def _edge_lines_kernel(
    grid: np.ndarray, mask: np.ndarray, cut: float, max_lines: int, share: float
) -> np.ndarray:
    """(h, w) bool, False on the outermost rows and columns of a plane's crop that are not
    the plane's own: distances ``grid`` (h, w; m) and ``mask`` (h, w; 1 on the plane).

    From each end of either axis, among the lines holding any of the plane's points, up to
    ``max_lines`` are left out while the line's median distance is ``cut`` (m) or more, or
    it holds less than ``share`` of the median line's points: a strip of jamb or casing the
    plane's inlier distance took stands off it as a whole, and the lines where a surface
    ends in mixed returns are only partly filled. A crop with fewer than
    ``2 * max_lines + 3`` such lines keeps them all.
    """
    h, w = grid.shape
    keep = np.ones((h, w), dtype=np.bool_)
    for axis in range(2):
        n_lines, length = (w, h) if axis == 0 else (h, w)
        med = np.full(n_lines, np.nan)
        count = np.zeros(n_lines)
        buf = np.empty(length)
        for k in range(n_lines):
            m = 0
            for i in range(length):
                r, c = (i, k) if axis == 0 else (k, i)
                if mask[r, c] > 0:
                    buf[m] = grid[r, c]
                    m += 1
            if m:
                med[k] = median_of(buf[:m])
                count[k] = m
        lines = np.flatnonzero(count > 0)
        if lines.shape[0] < 2 * max_lines + 3:
            continue
        least = share * median_of(count[lines])
        for end in range(2):
            for j in range(max_lines):
                k = lines[j] if end == 0 else lines[lines.shape[0] - 1 - j]
                if abs(med[k]) < cut and count[k] >= least:
                    break
                if axis == 0:
                    keep[:, k] = False
                else:
                    keep[k, :] = False
    return keep


@njit(cache=True)
def _core_kernel(grid: np.ndarray, mask: np.ndarray, cut: float, fill: float) -> np.ndarray:
    """:func:`_core_points` on the plane's crop: distances ``grid`` (h, w; m, 0 off the plane)
    and ``mask`` (h, w; 1 on the plane); a point is core when its window's mean distance is
    under ``cut`` with ``fill`` of the window the plane's, and half or more of the
    window's plane points are core so (the windows are ``ndimage.uniform_filter``'s, bit for
    bit, :func:`rbcdd.exact.box5_mean`)."""
    total = box5_mean(grid)
    count = box5_mean(mask)
    h, w = grid.shape
    flags = np.zeros((h, w))
    for i in range(h):
        for j in range(w):
            if mask[i, j] > 0:
                mean = total[i, j] / max(count[i, j], 1e-9)
                if abs(mean) < cut and count[i, j] >= fill:
                    flags[i, j] = 1.0
    share = box5_mean(flags)
    core = np.zeros((h, w), dtype=np.bool_)
    for i in range(h):
        for j in range(w):
            core[i, j] = flags[i, j] > 0 and share[i, j] >= 0.5 * count[i, j]
    return core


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
        clips = side_clipping(normals, planes, boxes, params.clip_fraction)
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
