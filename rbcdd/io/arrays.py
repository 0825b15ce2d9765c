"""From an array of points to a :class:`~rbcdd.scan.Scan`: checks, frames and the image grid.

:func:`make_scan` is what every reader ends in. It refuses what no depth sensor gives (no valid
point, millimetres, absurd coordinates, one point repeated), sets non-finite values and points
at exactly (0, 0, 0) to no return (drivers that write no NaN put them there), converts the
optical frame to the body frame, and puts an unorganized cloud that one depth camera took back
on its image grid (:mod:`rbcdd.io.organize`); one that no single camera took stays
unorganized, subsampled beyond :data:`MAX_WORKING_POINTS`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from rbcdd.errors import ScanError
from rbcdd.io.organize import MIN_POINTS as MIN_GRID_POINTS
from rbcdd.io.organize import organize as to_grid
from rbcdd.io.sidecar import finite
from rbcdd.scan import Scan, wrap_deg

MAX_WORKING_POINTS = 640 * 480
"""Unorganized clouds above this are subsampled (deterministically) to bound the work: one frame
of the method's camera. (The kNN path takes ~10 s and 1.5 GB here; at 2 million, 90 s and 9 GB.)"""

# a scan read as body frame looks optical when fewer returns than this share lie ahead of the
# sensor and more than this share above it
_OPTICAL_AHEAD = 0.8
_OPTICAL_ABOVE = 0.95

MIN_VALID_POINTS = 100
"""Fewer finite points than this is not a scan the pipeline can say anything about."""

MAX_ABS_COORD_M = 1.0e3
"""Coordinates beyond this many metres are refused (corrupt data or the wrong units)."""

MILLIMETRE_MEDIAN_RANGE = 100.0
"""A median range above this many 'metres' means the file is in millimetres."""


@njit(cache=True)
def _clean_kernel(
    flat: np.ndarray, out: np.ndarray, optical: bool
) -> tuple[int, int, int, float, np.ndarray]:
    """One pass over (N, 3) points: write them to ``out`` (float32) with every point that has
    a non-finite coordinate, or lies at exactly (0, 0, 0), set to NaN, and with ``optical``
    turned from the optical frame into the body frame as
    :func:`~rbcdd.scan.optical_to_body` does; return the number of valid points, of points with
    an infinite coordinate, of points at the origin, the largest absolute coordinate of the
    valid ones, and their (min x, min y, min z, max x, max y, max z) as given.
    """
    n_valid, n_inf, n_origin = 0, 0, 0
    biggest = 0.0
    box = np.empty(6)
    box[:3] = np.inf
    box[3:] = -np.inf
    for i in range(flat.shape[0]):
        x, y, z = flat[i, 0], flat[i, 1], flat[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            if np.isinf(x) or np.isinf(y) or np.isinf(z):
                n_inf += 1
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan
            continue
        if x == 0.0 and y == 0.0 and z == 0.0:
            n_origin += 1
            out[i, 0] = out[i, 1] = out[i, 2] = np.nan
            continue
        n_valid += 1
        if optical:
            out[i, 0], out[i, 1], out[i, 2] = z, -x, -y
        else:
            out[i, 0], out[i, 1], out[i, 2] = x, y, z
        for k, v in enumerate((x, y, z)):
            biggest = max(biggest, abs(v))
            box[k] = min(box[k], v)
            box[k + 3] = max(box[k + 3], v)
    return n_valid, n_inf, n_origin, biggest, box


def validate_points(
    xyz: np.ndarray, optical: bool = False, in_place: bool = False
) -> tuple[np.ndarray, tuple[str, ...]]:
    """Check units and content; return float32 points (non-finite set to NaN) and notes.

    With ``optical`` the points are given in the camera's optical frame and returned in the
    body frame (:func:`~rbcdd.scan.optical_to_body`), in the same pass. With ``in_place`` a
    contiguous float32 ``xyz`` is overwritten with the result (no new array).
    """
    notes: list[str] = []
    arr = np.asarray(xyz)
    if arr.dtype not in (np.float32, np.float64):
        arr = arr.astype(np.float64)
    flat = np.ascontiguousarray(arr.reshape(-1, 3))
    if in_place and flat.dtype == np.float32 and np.shares_memory(flat, arr):
        out = flat  # the kernel reads each point before it writes it
    else:
        out = np.empty(flat.shape, dtype=np.float32)
    n_valid, n_inf, n_origin, biggest, box = _clean_kernel(flat, out, optical)
    if n_inf:
        notes.append(f"{n_inf} points with infinite coordinates set to no-return")
    # (0, 0, 0) is where drivers that write no NaN put a pixel without a return (the Azure
    # Kinect SDK, many depth-image converters); no sensor returns its own centre
    if n_origin:
        notes.append(f"{n_origin} points at the sensor's origin (0, 0, 0) taken as no return")
    if n_valid == 0:
        if n_origin:
            nan = len(flat) - n_origin
            raise ScanError(
                f"scan has no valid points ({n_origin} at (0, 0, 0), no return"
                + (f"; {nan} NaN)" if nan else ")")
            )
        raise ScanError("scan has no valid points (all NaN or empty)")
    if n_valid < MIN_VALID_POINTS:
        raise ScanError(
            f"scan has only {n_valid} valid points; at least {MIN_VALID_POINTS} are needed"
        )
    # the median range of a regular sample is as telling as that of every point, and cheaper:
    # a stride over every point (no copy of the valid ones), or the valid ones when few
    sample = out[:: max(1, len(out) // 20000)]
    sample = sample[~np.isnan(sample[:, 0])]
    if len(sample) < min(n_valid, 1000):
        sample = out[~np.isnan(out[:, 0])]
    sample = sample.astype(np.float64)
    with np.errstate(over="ignore"):  # ranges beyond 1e154 m overflow; refused below anyway
        median = float(np.median(np.linalg.norm(sample, axis=1)))
    if MILLIMETRE_MEDIAN_RANGE < median < 1.0e5:
        raise ScanError(
            f"values look like millimetres (median range {median:.0f}); convert to metres"
        )
    if biggest > MAX_ABS_COORD_M:
        raise ScanError(
            f"coordinates reach {biggest:.3g} m; the limit is {MAX_ABS_COORD_M:.0f} m "
            "(corrupt or wrong units)"
        )
    if float((box[3:] - box[:3]).max()) < 1e-6:
        raise ScanError("every valid point is the same point: the scan has no extent")
    return out.reshape(arr.shape), tuple(notes)


def _looks_optical(pts: np.ndarray) -> bool:
    """Whether body-frame points look like an optical frame's: a camera's returns lie in front
    of it (x > 0), with the floor below; an optical frame read as body puts x to the right
    (half behind) and z forward (nearly all above)."""
    flat = pts.reshape(-1, 3)
    flat = flat[:: max(1, len(flat) // 20000)]
    flat = flat[np.isfinite(flat).all(axis=1)]
    if len(flat) < 100:
        return False
    ahead = float(np.mean(flat[:, 0] > 0.0))
    above = float(np.mean(flat[:, 2] > 0.0))
    return ahead < _OPTICAL_AHEAD and above > _OPTICAL_ABOVE


def _organized(
    pts: np.ndarray, rgb: np.ndarray | None, notes: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]:
    """``pts`` (N, 3) on their camera's grid when :func:`rbcdd.io.organize.organize` finds it."""
    found = to_grid(pts, rgb)
    if isinstance(found, str):
        return pts, rgb, (*notes, f"kept unorganized (slower, less accurate): {found}")
    lat = found.lattice
    note = (
        f"unorganized cloud of {len(pts)} points put back on its camera's {lat.width}x"
        f"{lat.height} grid (fx {lat.fx:.1f}, fy {lat.fy:.1f} px)"
    )
    if found.dropped:
        note += f"; {found.dropped} points off it dropped"
    return found.points, found.rgb, (*notes, note)


def make_scan(
    xyz: np.ndarray,
    *,
    frame: str = "body",
    rgb: np.ndarray | None = None,
    heading_deg: float | None = None,
    heading_source: str | None = None,
    sidecar: dict[str, Any] | None = None,
    path: str | None = None,
    organize: bool = True,
    copy: bool = True,
) -> Scan:
    """Validate an array in ``frame`` and wrap it as a body-frame :class:`Scan`.

    With ``organize`` an unorganized (N, 3) cloud that one depth camera took is put back on its
    image grid (:mod:`rbcdd.io.organize`); a note says so, or why it stays unorganized. With
    ``copy=False`` a float32 ``xyz`` nobody else holds (a decoder's fresh output) becomes the
    scan's own points, overwritten in place.
    """
    arr = np.asarray(xyz)
    if arr.dtype.kind not in "fiu":
        raise ScanError(f"points have dtype {arr.dtype}; expected numbers")
    if not ((arr.ndim == 3 and arr.shape[2] == 3) or (arr.ndim == 2 and arr.shape[1] == 3)):
        raise ScanError(f"points have shape {arr.shape}; expected (H, W, 3) or (N, 3)")
    if arr.size == 0:
        raise ScanError("scan is empty")
    if frame not in ("body", "optical"):
        raise ScanError(f"unknown frame {frame!r}; use 'body' or 'optical'")
    pts, notes = validate_points(arr, optical=frame == "optical", in_place=not copy)
    if pts.ndim == 2:
        keep = np.isfinite(pts).all(axis=1)
        if not keep.all():
            pts = pts[keep]
            rgb = rgb[keep] if rgb is not None else None
        if organize and len(pts) >= MIN_GRID_POINTS:
            pts, rgb, notes = _organized(pts, rgb, notes)
    if pts.ndim == 2:
        if len(pts) > MAX_WORKING_POINTS:
            idx = np.sort(
                np.random.default_rng(0).choice(len(pts), MAX_WORKING_POINTS, replace=False)
            )
            notes = (
                *notes,
                f"subsampled {len(pts)} points to {MAX_WORKING_POINTS} (the working limit)",
            )
            pts = pts[idx]
            rgb = rgb[idx] if rgb is not None else None
    if heading_deg is not None and not finite(heading_deg):
        raise ScanError(f"heading {heading_deg} is not a finite number of degrees")
    if frame == "body" and _looks_optical(pts):
        notes = (
            *notes,
            "this looks like a camera optical frame (z forward, as OpenNI and PCL store "
            "captures: most points lie above the sensor, half of them behind it), read as the "
            'body frame; if so, give --frame optical or "frame": "optical" in the sidecar',
        )
    return Scan(
        points=np.ascontiguousarray(pts, dtype=np.float32),
        source_frame=frame,
        heading_deg=None if heading_deg is None else wrap_deg(float(heading_deg)),
        heading_source=heading_source if heading_deg is not None else None,
        sidecar=dict(sidecar or {}),
        rgb=rgb,
        path=path,
        notes=notes,
    )
