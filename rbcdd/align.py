"""Levelling and heading alignment (stage ``align``).

The method rotates the cloud about +z by the robot's heading so that the walls facing the
robot become parallel to the y-z plane (``docs/conventions.md``: ``p_aligned = R_z(psi) p_body``).
Two things the paper assumes away are handled here:

- a tilted sensor (the floor's normal is not +z): the cloud is levelled first, from the
  dominant horizontal surface, when that surface is clearly visible;
- a heading that is missing or a few degrees off: it is estimated, or refined within
  ``max_refine_deg``, from the dominant vertical planes of the scan itself. The reported
  heading is the one finally applied, and ``heading_source`` says where its base came from.

A given heading is a prior, not the truth (odometry's yaw drifts): :func:`choose_heading`
weighs it against the wall orientations the scan itself supports and says which heading it
used (``heading_choice``: "given", "refined" or "estimated") and why.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from rbcdd.normals import grid_normals, knn_normals
from rbcdd.params import AlignParams

_COARSE_STRIDE = 8
_COARSE_POINTS = 12000
_COARSE_RANGE_M = 3.0  # range (m) beyond which the coarse normals' 5 x 5 window widens ...
_COARSE_MAX_HALF = 6  # ... up to this half-width (coarse pixels)
_MIN_FLOOR_SHARE = 0.03
_MIN_WALL_SHARE = 0.03
_MIN_PEAK_RATIO = 0.25
_UP_PRIOR = 0.01
_CORNER_RATIO = 0.1
_VERTICAL_SIN = math.sin(math.radians(12.0))
# a wall orientation beyond the refinement's window wins over the strongest one within it when
# its histogram peak is this many times higher: the scan supports it clearly better
_CLEARLY_STRONGER = 2.0

HEADING_CHOICES = ("given", "refined", "estimated")
"""What :func:`choose_heading` can decide: the heading as given, the given heading refined on a
wall within ``max_refine_deg``, or a heading estimated from the scan's walls."""


@dataclass(frozen=True)
class AlignResult:
    """The aligned cloud and how it was aligned.

    Attributes
    ----------
    points : same shape as the input, float32, aligned frame (metres).
    R_aligned_sensor : (3, 3) rotation, ``p_aligned = R_aligned_sensor @ p_body``.
    heading_deg : yaw finally applied (degrees, CCW about +z).
    heading_source : "cli", "sidecar" or "estimated".
    heading_given_deg : the heading given with the scan or by parameter, or None.
    heading_refinement_deg : correction added to the given heading (the heading finally
        applied less the given one; 0 without a given heading).
    tilt_deg : angle of the levelling rotation (0 when not levelled).
    notes : what was done and why, for people.
    heading_choice : one of :data:`HEADING_CHOICES` (:func:`choose_heading`).
    heading_reason : one sentence saying why that heading was used.
    """

    points: np.ndarray
    R_aligned_sensor: np.ndarray
    heading_deg: float
    heading_source: str
    heading_given_deg: float | None
    heading_refinement_deg: float
    tilt_deg: float
    notes: tuple[str, ...]
    heading_choice: str = "given"
    heading_reason: str = ""


@dataclass(frozen=True)
class HeadingChoice:
    """The heading :func:`choose_heading` decided on.

    Attributes
    ----------
    heading_deg : the yaw to apply, degrees (not yet brought into [-180, 180)).
    choice : one of :data:`HEADING_CHOICES`.
    reason : one sentence saying why.
    """

    heading_deg: float
    choice: str
    reason: str


def rot_z(psi_deg: float) -> np.ndarray:
    """``R_z(psi)`` of ``docs/conventions.md``, psi in degrees."""
    c, s = math.cos(math.radians(psi_deg)), math.sin(math.radians(psi_deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``a`` onto unit vector ``b`` (Rodrigues)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = v / s
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * kx + (1.0 - c) * (kx @ kx)


def _fma32_typing(typingctx: Any, a: Any, b: Any, c: Any) -> Any:
    """``a * b + c`` in single precision with one rounding (LLVM's ``fma``), for kernels.

    It is the operation a single-precision BLAS product accumulates with, so a kernel that
    uses it computes that product's values exactly.
    """
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        f32 = ir.FloatType()
        fn = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(f32, [f32, f32, f32]), "llvm.fma.f32"
        )
        return builder.call(fn, args)

    return sig, codegen


_fma32: Callable[..., Any] = intrinsic(_fma32_typing)


@njit(cache=True)
def _rotate_kernel(flat: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``R @ p`` (N, 3; float32) of the float32 points ``flat`` (N, 3) by the float32 rotation
    ``R`` (3, 3), each coordinate accumulated x, y, z with fused multiply-adds as a
    single-precision BLAS product accumulates it."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    out = np.empty((flat.shape[0], 3), dtype=np.float32)
    for i in range(flat.shape[0]):
        x, y, z = flat[i, 0], flat[i, 1], flat[i, 2]
        out[i, 0] = _fma32(z, r02, _fma32(y, r01, x * r00))
        out[i, 1] = _fma32(z, r12, _fma32(y, r11, x * r10))
        out[i, 2] = _fma32(z, r22, _fma32(y, r21, x * r20))
    return out


def rotate_points(points: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``R @ p`` for every point of an (..., 3) float32 cloud, as float32 of the same shape.

    The single-precision product ``points @ R.T.astype(np.float32)`` computes, value for
    value, in one pass: handing a 640 x 480 scan to a multithreaded BLAS costs more in thread
    start-up and contention than the arithmetic. NaN points stay NaN.
    """
    flat = np.ascontiguousarray(points, dtype=np.float32).reshape(-1, 3)
    return _rotate_kernel(flat, np.ascontiguousarray(R, dtype=np.float32)).reshape(points.shape)


def coarse_normals(
    points: np.ndarray, widen: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A few thousand normals of the scan for orientation estimates.

    ``widen`` (organized scans): the window grows beyond ``_COARSE_RANGE_M`` with the range
    squared, as depth noise and quantization steps do, so that a far wall's normals are its
    own rather than its quantization staircase's, and smooth enough to count. Checking a given
    heading uses them; levelling and estimating a heading from scratch keep the fixed window,
    under which a far wall perpendicular to the door's (a room's end wall) weighs less.

    Returns ``(points (M, 3), normals (M, 3), weights (M,))``; weights approximate the
    surface area each point stands for (range squared on a grid).
    """
    if points.ndim == 3:
        sub = points[::_COARSE_STRIDE, ::_COARSE_STRIDE]
        half = np.full(sub.shape[:2], 2, dtype=np.int64)
        if widen:
            rng = np.sqrt(np.einsum("ijk,ijk->ij", sub, sub))
            grow = np.nan_to_num(2.0 * (rng / _COARSE_RANGE_M) ** 2, nan=2.0)
            half = np.clip(np.rint(grow), 2, _COARSE_MAX_HALF).astype(np.int64)
        n, curv, ok = grid_normals(sub, half)
        ok &= curv < 0.02
        p = sub[ok].astype(np.float64)
        return p, n[ok].astype(np.float64), np.einsum("ij,ij->i", p, p)
    flat = points.reshape(-1, 3)
    flat = flat[np.isfinite(flat).all(axis=1)]
    if len(flat) > _COARSE_POINTS:
        flat = flat[np.random.default_rng(0).choice(len(flat), _COARSE_POINTS, replace=False)]
    n, curv, _ = knn_normals(flat, 16)
    ok = curv < 0.02
    return flat[ok].astype(np.float64), n[ok].astype(np.float64), np.ones(int(ok.sum()))


def _robust_axis(
    normals: np.ndarray, weights: np.ndarray, start: np.ndarray, window_deg: float
) -> np.ndarray:
    """Weighted mean direction of the normals within ``window_deg`` of ``start`` (sign-folded)."""
    axis = start / np.linalg.norm(start)
    for width in (window_deg, window_deg / 2, window_deg / 4):
        dots = normals @ axis
        near = np.abs(dots) > math.cos(math.radians(width))
        if not near.any():
            break
        folded = normals[near] * np.sign(dots[near])[:, None]
        mean = (folded * weights[near, None]).sum(axis=0)
        axis = mean / np.linalg.norm(mean)
    return axis


def _floor_plane_normal(points: np.ndarray, guess: np.ndarray) -> np.ndarray:
    """Normal of the largest plane among the horizontal-looking points (RANSAC, 3 cm).

    Window normals next to the foot of a wall blend the two surfaces; a plane fitted to the
    points themselves does not.
    """
    from rbcdd.planes import fit_plane_lsq, ransac_plane

    if len(points) < 10:
        return guess
    rng = np.random.default_rng(0)
    n, off = ransac_plane(points, 0.03, 200, rng)
    inliers = np.abs(points @ n + off) < 0.03
    if inliers.sum() < 10:
        return guess
    n, _, _, _ = fit_plane_lsq(points[inliers])
    n = n if n @ guess > 0 else -n
    return n if n @ guess > math.cos(math.radians(5.0)) else guess


def _walls_up(
    normals: np.ndarray, weights: np.ndarray, max_tilt_deg: float
) -> tuple[np.ndarray, bool] | None:
    """ "Up" as the direction the wall normals are all perpendicular to.

    Returns ``(up, determined)``: ``determined`` is True when the walls face at least two
    clearly different ways (a corner), so that they fix both tilt angles; with one wall
    orientation only its own tilt is known, and the rest is taken from +z. None when too few
    walls are seen.
    """
    walls = np.abs(normals[:, 2]) < math.sin(math.radians(max_tilt_deg + 3.0))
    if weights[walls].sum() < _MIN_WALL_SHARE * weights.sum():
        return None
    n_w, w_w = normals[walls], weights[walls]
    scatter = (n_w * w_w[:, None]).T @ n_w / w_w.sum()
    evals = np.linalg.eigvalsh(scatter)
    determined = bool(evals[1] > _CORNER_RATIO * evals[2])
    up = np.linalg.eigh(scatter + _UP_PRIOR * np.diag([1.0, 1.0, 0.0]))[1][:, 0]
    return (up if up[2] > 0 else -up), determined


def level_rotation(
    normals: np.ndarray, weights: np.ndarray, max_tilt_deg: float, points: np.ndarray | None = None
) -> tuple[np.ndarray, float, str]:
    """Rotation that makes "up" +z: from walls that face two ways, else from the floor.

    Walls are preferred where they fix the vertical on their own: they are large and close,
    while the floor is seen at a grazing angle at the image's edge, where a real depth
    camera's errors are largest (on PCL's office scan the two disagree by 5°, and the walls
    are right). Otherwise the floor, else a single wall orientation.
    """
    if len(normals) == 0:
        return np.eye(3), 0.0, "not levelled: no smooth surfaces"
    near = np.abs(normals[:, 2]) > math.cos(math.radians(max_tilt_deg + 3.0))
    share = float(weights[near].sum() / max(weights.sum(), 1e-12))
    walls = _walls_up(normals, weights, max_tilt_deg)
    if walls is not None and walls[1]:
        up, source = walls[0], "the walls"
    elif share >= _MIN_FLOOR_SHARE:
        up = _robust_axis(
            normals[near], weights[near], np.array([0.0, 0.0, 1.0]), max_tilt_deg + 3.0
        )
        if points is not None:
            up = _floor_plane_normal(points[near], up)
        source = "the floor"
    elif walls is not None:
        up, source = walls[0], "the walls"
    else:
        return np.eye(3), 0.0, "not levelled: no floor and no walls in view"
    if up[2] < 0:
        up = -up
    tilt = math.degrees(math.acos(min(1.0, float(up[2]))))
    if tilt > max_tilt_deg:
        return (
            np.eye(3),
            0.0,
            f"not levelled: horizontal surfaces tilted {tilt:.1f}° > max_tilt_deg",
        )
    return (
        rotation_between(up, np.array([0.0, 0.0, 1.0])),
        tilt,
        f"levelled by {tilt:.2f}° from {source}",
    )


def _wall_directions(normals: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inward yaw (deg, folded to [-90, 90): walls facing the sensor) of the near-vertical
    normals, and their weights."""
    vertical = np.abs(normals[:, 2]) < _VERTICAL_SIN
    n = normals[vertical]
    # inward direction (normals point at the sensor), folded to [-90, 90): walls facing us
    theta = np.degrees(np.arctan2(-n[:, 1], -n[:, 0]))
    return (theta + 90.0) % 180.0 - 90.0, weights[vertical]


def _orientation_peaks(diff: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The well-supported wall orientations among directions ``diff`` (deg, in [-90, 90)) of
    weights ``w``: the local maxima of their smoothed 1-degree histogram holding at least
    ``_MIN_PEAK_RATIO`` of the largest. Returns ``(centres, heights)`` (deg, weights)."""
    hist, edges = np.histogram(diff, bins=180, range=(-90, 90), weights=w)
    smooth = np.convolve(np.concatenate([hist[-3:], hist, hist[:3]]), np.ones(5) / 5, mode="same")[
        3:-3
    ]
    peaks = np.flatnonzero(
        (smooth >= np.roll(smooth, 1))
        & (smooth >= np.roll(smooth, -1))
        & (smooth >= _MIN_PEAK_RATIO * smooth.max())
        & (smooth > 0)
    )
    return edges[peaks] + 0.5, smooth[peaks]


def _recentred(diff: np.ndarray, w: np.ndarray, centre: float) -> float:
    """``centre`` (deg) re-centred on the directions near it, on narrowing windows."""
    for width in (4.0, 2.0, 1.0):
        d = (diff - centre + 90.0) % 180.0 - 90.0
        keep = np.abs(d) <= width
        if not keep.any():
            break
        centre += float(np.average(d[keep], weights=w[keep]))
    return centre


def wall_yaw(
    normals: np.ndarray, weights: np.ndarray, around_deg: float | None, window_deg: float
) -> float | None:
    """Yaw (deg) of the dominant vertical plane's inward normal, in the normals' frame.

    ``around_deg`` restricts the search to ``window_deg`` around it (refinement); None
    searches every direction (estimation) and, of the well-supported orientations, takes the
    most frontal one (the largest is often a side wall seen along its length). Returns None
    when too few wall points are seen.
    """
    theta, w = _wall_directions(normals, weights)
    if not len(theta):
        return None
    ref = 0.0 if around_deg is None else around_deg
    diff = (theta - ref + 90.0) % 180.0 - 90.0
    if around_deg is not None:
        keep = np.abs(diff) <= window_deg
        diff, w = diff[keep], w[keep]
    if w.sum() < _MIN_WALL_SHARE * weights.sum():
        return None
    centres, heights = _orientation_peaks(diff, w)
    centre = (
        float(centres[np.argmin(np.abs(centres))])
        if around_deg is None
        else float(centres[np.argmax(heights)])
    )
    return ref + _recentred(diff, w, centre)


def choose_heading(
    given_deg: float | None, normals: np.ndarray, weights: np.ndarray, params: AlignParams
) -> HeadingChoice:
    """The heading to align by: the given one as a prior, weighed against the scan's walls.

    A heading given with the scan (whatever its source: the command line, a sidecar,
    odometry) is taken as a prior. The scan's well-supported wall orientations
    (:func:`_orientation_peaks` over every direction, relative to the prior) decide:

    - one lies within ``max_refine_deg`` of the prior: the prior is refined on the strongest
      wall in that window ("refined"; "given" when refinement is off or finds nothing);
    - none does (or one beyond the window but within ``prior_search_deg`` holds
      ``_CLEARLY_STRONGER`` times as much of the scan), but one lies within
      ``prior_search_deg``: the walls disagree with the prior by more than the refinement may
      correct, and the nearest of them wins ("estimated"): a drifting odometry yaw should not
      turn every wall past rule 1's tolerance;
    - none does: nothing in view says otherwise, and the prior is kept ("given").

    Without a given heading it is estimated from the most frontal well-supported wall
    orientation (:func:`wall_yaw`), or 0 with no wall in view.

    Parameters
    ----------
    given_deg : the given heading, degrees, or None.
    normals : (M, 3) levelled coarse normals (unit, towards the sensor).
    weights : (M,) the area each stands for.
    params : the stage's parameters (``refine_heading``, ``max_refine_deg``).
    """
    if given_deg is None:
        yaw = wall_yaw(normals, weights, None, 90.0)
        if yaw is None:
            return HeadingChoice(
                0.0, "estimated", "no heading given and no vertical planes in view: 0°"
            )
        return HeadingChoice(
            -yaw, "estimated", "no heading given: estimated from the most frontal wall in view"
        )
    if not params.refine_heading or params.max_refine_deg <= 0:
        return HeadingChoice(given_deg, "given", "the given heading, as refinement is off")
    n_rot = normals @ rot_z(given_deg).T
    theta, w = _wall_directions(n_rot, weights)
    if not len(theta) or w.sum() < _MIN_WALL_SHARE * weights.sum():
        return HeadingChoice(given_deg, "given", "the given heading: no wall in view to check it")
    centres, heights = _orientation_peaks(theta, w)
    centres = np.array([_recentred(theta, w, float(c)) for c in centres])
    near = np.abs(centres) <= params.max_refine_deg
    reach = ~near & (np.abs(centres) <= params.prior_search_deg)
    if (
        near.any()
        and reach.any()
        and heights[reach].max() > _CLEARLY_STRONGER * heights[near].max()
    ):
        near[:] = False  # a wall just past the window holds clearly more of the scan
    if near.any():
        yaw = wall_yaw(n_rot, weights, 0.0, params.max_refine_deg)
        if yaw is not None and abs(yaw) <= params.max_refine_deg:
            return HeadingChoice(
                given_deg - yaw,
                "refined",
                f"the given heading refined by {-yaw:+.2f}° on the wall within "
                f"{params.max_refine_deg:g}° of it",
            )
        return HeadingChoice(given_deg, "given", "the given heading: no wall within max_refine_deg")
    nearest = (
        float(centres[np.argmin(np.where(reach, np.abs(centres), np.inf))]) if reach.any() else 90.0
    )
    if abs(nearest) <= params.prior_search_deg:
        return HeadingChoice(
            given_deg - nearest,
            "estimated",
            f"the scan's walls disagree with the given heading by {-nearest:+.1f}°, more than "
            f"max_refine_deg ({params.max_refine_deg:g}°): aligned on the nearest wall in view",
        )
    return HeadingChoice(
        given_deg, "given", f"the given heading: no wall within {params.prior_search_deg:g}° of it"
    )


def align(
    points: np.ndarray,
    heading_deg: float | None,
    heading_source: str | None,
    params: AlignParams,
) -> AlignResult:
    """Level the cloud and rotate it by the heading so the walls facing the robot face +x.

    Parameters
    ----------
    points : (H, W, 3) or (N, 3) float32 body-frame cloud (metres).
    heading_deg, heading_source : the heading given with the scan (CLI or sidecar), or None.
    params : ``params.heading_deg``, when set, overrides the scan's heading (source "cli").
    """
    notes: list[str] = []
    if params.heading_deg is not None:
        heading_deg, heading_source = params.heading_deg, "cli"
    p_c, n_c, w_c = coarse_normals(points)
    R_level = np.eye(3)
    tilt = 0.0
    if params.level:
        R_level, tilt, note = level_rotation(n_c, w_c, params.max_tilt_deg, p_c)
        notes.append(note)
    given = None if heading_deg is None else float(heading_deg)
    if given is not None and points.ndim == 3:
        _, n_c, w_c = coarse_normals(points, widen=True)
    n_level = n_c @ R_level.T
    chosen = choose_heading(given, n_level, w_c, params)
    psi = (chosen.heading_deg + 180.0) % 360.0 - 180.0
    refinement = 0.0 if given is None else (psi - given + 180.0) % 360.0 - 180.0
    source = "estimated" if given is None else (heading_source or "cli")
    if given is None:
        notes.append(f"heading {psi:.2f}°: {chosen.reason}")
    elif chosen.choice == "given":
        notes.append(f"heading not refined: {chosen.reason}")
    else:
        notes.append(f"heading {chosen.choice} ({refinement:+.2f}°): {chosen.reason}")
    R = rot_z(psi) @ R_level
    aligned = rotate_points(points, R)
    return AlignResult(
        aligned,
        R,
        float(psi),
        source,
        given,
        float(refinement),
        float(tilt),
        tuple(notes),
        chosen.choice,
        chosen.reason,
    )
