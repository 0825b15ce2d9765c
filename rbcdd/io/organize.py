"""An unorganized depth-camera cloud put back on the image grid it came from (on loading).

A depth camera's cloud with its no-returns dropped (PCL's ``removeNaNFromPointCloud``, a PLY
export, a PCD of HEIGHT 1) has lost its grid but not its geometry: every point still lies on the
ray of its pixel. For a pinhole camera in the body frame (x forward, y left, z up) the ray of
pixel (u, v) has the slopes ``-y/x = (u - cx) / fx`` and ``-z/x = (v - cy) / fy``, so the slopes
of the points fall on a lattice, and the lattice gives back each point's pixel. The organized
pipeline then applies, with its grid normals, region growing, shadow and occlusion tests: on
unorganized clouds the kNN path is a hundred times slower and, with no grid to tell missing
data from a plane's end, far less accurate.

The lattice is found, not assumed: its spacing from the slopes' nearest neighbours, its phase
from their circular mean, then a least-squares fit of slope against pixel index. The cloud is
put on a grid only when nearly every point sits on a node and no two share one; anything else
(a lidar, a cloud merged from several views, one thinned by a voxel filter, coordinates jittered
off their rays) is left unorganized, and :func:`organize` says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

MIN_POINTS = 1000
"""Fewer points than this are not looked at for a grid (no camera frame is so small)."""

MIN_AHEAD_X_M = 0.05
"""A camera's returns lie at least this far ahead of it (body x)."""

ON_NODE_PX = 0.2
"""A point sits on a lattice node when its pixel coordinates are this near integers."""

MIN_ON_NODE = 0.95
"""Share of the points that must sit on nodes (in both axes) for the cloud to be organized."""

MAX_SHARED = 0.002
"""Share of the points that may share a pixel with a nearer one (float rounding at the rim)."""

MAX_PIXELS = 4 * 640 * 480
"""Largest grid built (a 1280 x 960 camera's)."""

_SAMPLE = 20000  # points the lattice is estimated from
_WINDOWS = 8  # windows the lattice's spacing is measured in
_AXIS_RATIO = 0.3  # a neighbour is a row (column) neighbour when its other offset is this small
_MIN_PAIRS = 200  # row and column neighbour pairs needed for the spacings
_REACHES = (40.0, 160.0, math.inf, math.inf)  # spacings from the centre fitted, pass by pass


@dataclass(frozen=True)
class Lattice:
    """The pinhole grid an unorganized cloud's slopes fall on.

    Attributes
    ----------
    fx, fy : focal lengths (px).
    cx, cy : principal point (px) in the grid built (where the slopes are 0).
    width, height : grid size (px): the extent of the points on the lattice.
    on_node : share of the points on a node.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    on_node: float


@dataclass(frozen=True)
class Organized:
    """:func:`organize`'s result: ``points`` (H, W, 3) with NaN where no point fell, ``rgb``
    arranged alike (or None), the lattice, the pixel of each input point (rows, cols; -1 for
    a point dropped: beside or behind the sensor, or off the lattice outside the grid) and
    ``dropped``, how many were."""

    points: np.ndarray
    rgb: np.ndarray | None
    lattice: Lattice
    rows: np.ndarray
    cols: np.ndarray
    dropped: int = 0


def _slopes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = points[:, 0].astype(np.float64)
    return -points[:, 1] / x, -points[:, 2] / x


def _spacings(s: np.ndarray, t: np.ndarray) -> tuple[float, float] | None:
    """Row and column spacing of the slopes' lattice: the median offset to the nearest
    neighbour along a row (a column), over windows of some ``_SAMPLE / _WINDOWS`` points each
    round points of the cloud (where the density is the cloud's own, wherever its holes are)."""
    area = max(float(np.ptp(s) * np.ptp(t)), 1e-12)
    half = 0.5 * math.sqrt(area * min(1.0, _SAMPLE / _WINDOWS / len(s)))
    seeds = np.random.default_rng(0).choice(len(s), min(_WINDOWS, len(s)), replace=False)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    for k in seeds:
        win = (np.abs(s - s[k]) <= half) & (np.abs(t - t[k]) <= half)
        ws, wt = s[win], t[win]
        if len(ws) < 5:
            continue
        # four neighbours each: with unequal focal lengths the nearest is always along one axis
        _, idx = cKDTree(np.column_stack([ws, wt])).query(np.column_stack([ws, wt]), k=5)
        ds = np.abs(ws[idx[:, 1:]] - ws[:, None])
        dt = np.abs(wt[idx[:, 1:]] - wt[:, None])
        rows.append(np.where((ds > 0) & (dt <= _AXIS_RATIO * ds), ds, np.inf).min(axis=1))
        cols.append(np.where((dt > 0) & (ds <= _AXIS_RATIO * dt), dt, np.inf).min(axis=1))
    if not rows:
        return None
    row, col = np.concatenate(rows), np.concatenate(cols)
    row, col = row[np.isfinite(row)], col[np.isfinite(col)]
    if len(row) < _MIN_PAIRS or len(col) < _MIN_PAIRS:
        return None
    return float(np.median(row)), float(np.median(col))


def _line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept of ``y`` on ``x``."""
    mx, my = float(x.mean()), float(y.mean())
    dx = x - mx
    slope = float(dx @ (y - my)) / max(float(dx @ dx), 1e-300)
    return slope, my - slope * mx


def _axis(values: np.ndarray, spacing: float) -> tuple[float, float, np.ndarray] | None:
    """Focal length f and offset c with ``values * f + c`` near integers, and those integers;
    None when the values do not fall on such a lattice."""
    f = 1.0 / spacing
    # the phase from the points near the centre, where an error in f has moved them least
    near = np.abs(values) <= 40.0 * spacing
    base = values[near] if near.sum() >= 50 else values
    base = base[:: max(1, len(base) // _SAMPLE)]
    c = -math.atan2(
        float(np.sin(2 * np.pi * base * f).mean()), float(np.cos(2 * np.pi * base * f).mean())
    ) / (2 * np.pi)
    # widen the fitted span step by step, so that f is right before the far points are rounded
    some = values[:: max(1, len(values) // _SAMPLE)]
    for reach in _REACHES:
        use = some[np.abs(some) <= reach * spacing]
        if len(use) < 50:
            continue
        u = use * f + c
        k = np.round(u)
        on = np.abs(u - k) < ON_NODE_PX
        if on.sum() < 50:
            return None
        f, c = _line(use[on], k[on])
    return f, c, np.round(values * f + c).astype(np.int64)


def find_lattice(points: np.ndarray) -> tuple[Lattice, np.ndarray, np.ndarray] | str:
    """The pinhole lattice of body-frame ``points`` (N, 3), finite, and each point's pixel
    (rows, cols); or why there is none."""
    n = len(points)
    if n < MIN_POINTS:
        return f"{n} points are too few to find a camera grid in"
    ahead = points[:, 0] > MIN_AHEAD_X_M
    if ahead.mean() < 1.0 - MAX_SHARED:
        return (
            f"{int((~ahead).sum())} points lie beside or behind the sensor (not one camera's "
            "view, or one read in the wrong frame)"
        )
    s, t = _slopes(points[ahead])
    sp = _spacings(s, t)
    if sp is None:
        return "its points are not spaced along rows and columns"
    us, vs = _axis(s, sp[0]), _axis(t, sp[1])
    if us is None or vs is None:
        return "its points' directions do not fall on a pinhole camera's grid"
    fx, cu, u = us
    fy, cv, v = vs
    on = (np.abs(s * fx + cu - u) < ON_NODE_PX) & (np.abs(t * fy + cv - v) < ON_NODE_PX)
    share = float(on.mean())
    if share < MIN_ON_NODE:
        return (
            f"only {100 * share:.0f}% of its points' directions fall on a pinhole camera's grid "
            f"({100 * MIN_ON_NODE:.0f}% needed)"
        )
    # the grid spans the pixels of the points on nodes (a stray point off the lattice does
    # not stretch it; such points outside it are dropped); the camera's own border is where
    # its returns end, as far as can be told (no-return margins of the image are lost)
    u_lo, u_hi = int(u[on].min()), int(u[on].max())
    v_lo, v_hi = int(v[on].min()), int(v[on].max())
    width, height = u_hi - u_lo + 1, v_hi - v_lo + 1
    if width * height > MAX_PIXELS:
        return f"its grid would be {width} x {height}, over the {MAX_PIXELS} pixels allowed"
    inside = (u >= u_lo) & (u <= u_hi) & (v >= v_lo) & (v <= v_hi)
    rows = np.full(n, -1, np.int64)
    cols = np.full(n, -1, np.int64)
    placed = np.flatnonzero(ahead)[inside]
    rows[placed] = v[inside] - v_lo
    cols[placed] = u[inside] - u_lo
    lattice = Lattice(fx, fy, cu - u_lo, cv - v_lo, width, height, share)
    return lattice, rows, cols


def organize(points: np.ndarray, rgb: np.ndarray | None = None) -> Organized | str:
    """Body-frame ``points`` (N, 3), finite, on the grid of the camera that took them (the
    nearest point where two share a pixel), or why they cannot be.

    Points off the lattice (the few a camera's edge or float rounding moved) keep the pixel
    nearest their ray; points beside or behind the sensor, and off-lattice points outside the
    grid, are dropped (``Organized.dropped``).
    """
    found = find_lattice(points)
    if isinstance(found, str):
        return found
    lattice, rows, cols = found
    keep = rows >= 0
    flat = rows * lattice.width + cols
    counts = np.bincount(flat[keep], minlength=lattice.width * lattice.height)
    shared = int((counts[counts > 1] - 1).sum())
    if shared > MAX_SHARED * len(points):
        return f"{shared} of its points share a pixel with another (not one camera's view)"
    per_point = np.where(keep, counts[np.where(keep, flat, 0)], 0)  # points in its pixel
    take = np.flatnonzero(per_point == 1)
    if shared:
        # of the points sharing a pixel, the nearest: as the camera would have seen it
        dup = np.flatnonzero(per_point > 1)
        order = dup[np.lexsort((np.linalg.norm(points[dup], axis=1), flat[dup]))]
        first = np.ones(len(order), bool)
        first[1:] = flat[order][1:] != flat[order][:-1]
        take = np.concatenate([take, order[first]])
    grid = np.full((lattice.height * lattice.width, 3), np.nan, np.float32)
    grid[flat[take]] = points[take]
    out_rgb = None
    if rgb is not None:
        src = np.asarray(rgb).reshape(-1, 3)
        colours = np.zeros((lattice.height * lattice.width, 3), src.dtype)
        colours[flat[take]] = src[take]
        out_rgb = colours.reshape(lattice.height, lattice.width, 3)
    return Organized(
        grid.reshape(lattice.height, lattice.width, 3),
        out_rgb,
        lattice,
        rows,
        cols,
        int((~keep).sum()),
    )
