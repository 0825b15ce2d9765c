"""The rules composed: :func:`evaluate_candidate` for one plane, :func:`decide` for a scan (the
candidates ranked, the verdict, its reason, and each plane's role)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numba import njit

from rbcdd.extents import Extent, ExtentsResult
from rbcdd.normals import NormalsResult
from rbcdd.params import RuleParams
from rbcdd.planes import Plane, PlanesResult
from rbcdd.rules.checks import (
    between_walls,
    fill,
    height,
    on_floor,
    parallel,
    recess,
    width,
)
from rbcdd.rules.geometry import (
    _FLOOR_BELOW_M,
    _FLOOR_ROLE_TOL_M,
    _LEDGE_TILT_DEG,
    _MAX_WALL_SAMPLES,
    _angle_from_x,
    _clamp,
    _floor_at_foot,
    _floor_under,
    _foot_z,
)
from rbcdd.rules.results import (
    Candidate,
    Check,
    Decision,
)
from rbcdd.rules.support import (
    SideSupport,
    Surroundings,
    face_below,
    ledge_at_foot,
    wall_behind,
    wall_extensions,
    wall_support,
)

_FAR_NOISE_RATIO = 3.0  # a plane's inlier distance this many recess_min_m deep: see below


def decide(
    normals: NormalsResult, planes: PlanesResult, extents: ExtentsResult, params: RuleParams
) -> Decision:
    """Apply the four rules to every candidate plane.

    Parameters
    ----------
    normals : the normals stage's result (its points, aligned frame).
    planes : the planes and their point labels.
    extents : the planes' boxes and clipped sides.
    params : the stage's parameters.
    """
    if not planes.planes:
        return Decision(False, (), (), {}, f"no closed door: {planes.reason or 'no planes found'}")
    sampled, bounds, seen, free = _scan_points_kernel(
        normals.points.reshape(-1, 3),
        planes.labels.ravel(),
        normals.valid.ravel(),
        len(planes.planes),
        _MAX_WALL_SAMPLES,
    )
    members = {p.id: sampled[bounds[p.id] : bounds[p.id + 1]] for p in planes.planes}
    ext = {e.plane_id: e for e in extents.extents}
    cos_h = math.cos(math.radians(params.parallel_tol_deg))
    horizontal = {p.id for p in planes.planes if abs(p.normal[2]) > cos_h}
    vertical = [p for p in planes.planes if abs(p.normal[2]) < math.sin(math.radians(45.0))]
    walls = [p for p in vertical if _angle_from_x(p.normal) <= params.parallel_tol_deg]
    extension = wall_extensions(free, walls)
    cands = [p for p in vertical if p.n_points >= params.min_door_points]
    jambs = [p for p in vertical if _angle_from_x(p.normal) > 45.0]
    floors = [p for p in planes.planes if p.id in horizontal and p.centroid[2] < -_FLOOR_BELOW_M]
    # the floor is the lowest of them: a table or a cabinet top below the sensor can hold more
    # points than the floor beyond it
    floors = [p for p in floors if p.n_points >= params.min_door_points] or floors
    floor = min(floors, key=lambda p: p.centroid[2]) if floors else None
    cos_ledge = math.cos(math.radians(_LEDGE_TILT_DEG))
    ledges = [p for p in planes.planes if abs(p.normal[2]) > cos_ledge]
    around = Surroundings(walls, jambs, members, extension, seen, ledges)
    results = [
        evaluate_candidate(p, ext[p.id], around, params, _floor_under(floor, ext[p.id]))
        for p in cands
    ]
    results.sort(key=lambda c: (-c.n_passed, -planes.planes[c.plane_id].n_points))
    doors = tuple(c for c in results if c.is_door)
    floor_z = None if floor is None else float(floor.centroid[2])
    roles = _roles(planes.planes, results, walls, horizontal, ext, floor_z)
    if doors:
        d = doors[0]
        reason = f"closed door: plane {d.plane_id} passes all four rules: {d.size_text()}"
    elif not vertical:
        reason = "no closed door: no vertical plane in view"
    elif not results:
        reason = (
            f"no closed door: no vertical plane has {params.min_door_points} points "
            "(rules.min_door_points)"
        )
    else:
        best = results[0]
        fail = best.first_failure()
        assert fail is not None
        reason = (
            f"no closed door: best candidate plane {best.plane_id} fails rule {fail.rule} "
            f"({fail.name}: {fail.detail or fail.value})"
        )
    return Decision(bool(doors), doors, tuple(results), roles, reason)


@njit(cache=True)
def _scan_points_kernel(
    points: np.ndarray, labels: np.ndarray, valid: np.ndarray, n_planes: int, max_samples: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A scan's returns as the rules read them, in two passes over its pixels.

    Parameters
    ----------
    points : (N, 3) points, metres, aligned frame.
    labels : (N,) each point's plane id (0 .. ``n_planes`` - 1), negative for none.
    valid : (N,) bool, the point is a return.
    n_planes : how many planes the labels name.
    max_samples : a plane with more points than this keeps every k-th of them in pixel order,
        ``k = n // max_samples + 1`` (the points of the walls stand for them, about this many).

    Returns
    -------
    sampled : (S, 3) float64, each plane's points in pixel order, sampled, plane after plane.
    bounds : (n_planes + 1,) int64, plane i's points are ``sampled[bounds[i]:bounds[i + 1]]``.
    seen : (V, 3) float64, the valid points in pixel order.
    free : (F, 3) float64, the valid points in no plane, in pixel order.
    """
    n = points.shape[0]
    counts = np.zeros(n_planes, dtype=np.int64)
    n_seen = 0
    n_free = 0
    for i in range(n):
        lab = labels[i]
        if 0 <= lab < n_planes:
            counts[lab] += 1
        if valid[i]:
            n_seen += 1
            if lab < 0:
                n_free += 1
    step = np.ones(n_planes, dtype=np.int64)
    bounds = np.zeros(n_planes + 1, dtype=np.int64)
    for k in range(n_planes):
        if counts[k] > max_samples:
            step[k] = counts[k] // max_samples + 1
        bounds[k + 1] = bounds[k] + (counts[k] + step[k] - 1) // step[k]
    sampled = np.empty((bounds[n_planes], 3))
    seen = np.empty((n_seen, 3))
    free = np.empty((n_free, 3))
    at = bounds[:n_planes].copy()
    taken = np.zeros(n_planes, dtype=np.int64)
    i_seen = 0
    i_free = 0
    for i in range(n):
        lab = labels[i]
        if 0 <= lab < n_planes:
            if taken[lab] % step[lab] == 0:
                for c in range(3):
                    sampled[at[lab], c] = points[i, c]
                at[lab] += 1
            taken[lab] += 1
        if valid[i]:
            for c in range(3):
                seen[i_seen, c] = points[i, c]
            i_seen += 1
            if lab < 0:
                for c in range(3):
                    free[i_free, c] = points[i, c]
                i_free += 1
    return sampled, bounds, seen, free


def evaluate_candidate(
    door: Plane, e: Extent, around: Surroundings, params: RuleParams, floor_z: float | None
) -> Candidate:
    """Every rule's check of one candidate plane, in rule order (parallel, between_walls,
    recess, width, height, fill, on_floor), and its best estimates of size and centre."""
    walls = around.walls
    support = wall_support(door, e, around, params)
    left, right = support
    behind = wall_behind(door, e, around, params)
    depth = recess(e, support, behind, walls, params)
    across = width(e, support, params)
    first = (parallel(door, support, walls, params), between_walls(e, support, walls, params))
    # the face below matters only to a plane that rules 1-3 leave standing (and costs time)
    framed = first[0].passed and first[1].passed and depth.passed
    below = face_below(door, e, around, params) if framed else None
    if (
        below is not None
        and floor_z is not None
        and _foot_z(e) - below.run_m < floor_z - params.max_floor_gap_m
    ):
        # the wall face runs on below that horizontal plane (a niche's sill, a shelf board):
        # it is not the floor under this plane
        floor_z = None
    ledge = None
    if framed and floor_z is None and below is None and depth.value is not None:
        # no floor plane under it: a strip of what its foot stands on may still be in view
        ledge = ledge_at_foot(door, e, around, depth.value, params)
        floor_z = ledge
    up = height(e, support, around.members, floor_z, params, depth.value, below)
    if ledge is not None:
        up = up._replace(
            check=dataclasses.replace(
                up.check,
                detail=f"{up.check.detail}; the foot stands on a level strip inside the frame "
                f"(a floor, or a sill) {-ledge:.2f} m below the sensor",
            )
        )
    checks: tuple[Check, ...] = (
        *first,
        depth,
        across.check,
        up.check,
        fill(e, params),
        on_floor(e, floor_z, depth.value, params, below),
    )
    checks = _with_range_note(checks, door, e, params)
    width_m, height_m, center = _best_estimate(
        e, support, across.interval, up.interval, floor_z, params
    )
    return Candidate(
        door.id,
        checks,
        left.plane_id if left is not None and left.is_plane else None,
        right.plane_id if right is not None and right.is_plane else None,
        across.interval,
        up.interval,
        width_m,
        height_m,
        center,
        dict(e.clipped),
    )


def _with_range_note(
    checks: tuple[Check, ...], door: Plane, e: Extent, params: RuleParams
) -> tuple[Check, ...]:
    """``checks`` with a note on the first failing one when the plane is too far for a frame
    to show: its depth noise (its inlier distance, which the planes stage widens to the noise
    it measures) is ``_FAR_NOISE_RATIO`` times ``recess_min_m`` or more, so a leaf recessed
    less than that may have been taken into its wall's plane, or its wall into it. The
    verdict is the rules'; the note says what it could not see."""
    fail = next((i for i, c in enumerate(checks) if not c.passed), None)
    if fail is None or door.threshold < _FAR_NOISE_RATIO * params.recess_min_m:
        return checks
    at = float(np.linalg.norm(e.center))
    note = (
        f"; at {at:.1f} m this plane's depth noise is {door.threshold:.2f} m, as deep as a "
        "shallow frame: a door there may not be told from its wall"
    )
    c = checks[fail]
    return (*checks[:fail], dataclasses.replace(c, detail=c.detail + note), *checks[fail + 1 :])


def _best_estimate(
    e: Extent,
    support: SideSupport,
    width_interval: tuple[float, float],
    height_interval: tuple[float, float],
    floor_z: float | None,
    params: RuleParams,
) -> tuple[float, float, np.ndarray]:
    """Best estimates of a candidate's width, height (m) and (3,) centre (aligned frame): the
    nominal size clamped to the intervals of sizes consistent with what was seen (the measured
    size where both edges were seen), placed from the edges that were seen, a hidden bottom
    edge at the floor."""
    floor_z = _floor_at_foot(e, floor_z, params)[0]
    left, right = support
    w_lo, w_hi = width_interval
    h_lo, h_hi = height_interval
    half = e.size / 2
    width_m = _clamp(params.door_width_m, w_lo, w_hi)
    height_m = _clamp(params.door_height_m, h_lo, h_hi)
    a_l, a_r = half[0], -half[0]
    if e.clipped.get("left") and not e.clipped.get("right"):
        a_l = a_r + width_m
    elif e.clipped.get("right") and not e.clipped.get("left"):
        a_r = a_l - width_m
    elif (
        e.clipped.get("left") and e.clipped.get("right") and left is not None and right is not None
    ):
        a_l, a_r = half[0] + left.gap_m, -half[0] - right.gap_m
    b_t, b_b = half[1], -half[1]
    if e.clipped.get("bottom") and floor_z is not None:
        # the door stands on the floor: its hidden bottom edge is at floor height
        rise = float(e.axes[2, 1]) if abs(float(e.axes[2, 1])) > 0.5 else 1.0
        b_b = min(b_b, (floor_z - float(e.center[2])) / rise)
        height_m = _clamp(params.door_height_m, max(h_lo, b_t - b_b), h_hi)
        if e.clipped.get("top"):
            b_t = b_b + height_m
    elif e.clipped.get("top") and not e.clipped.get("bottom"):
        b_t = b_b + height_m
    elif e.clipped.get("bottom") and not e.clipped.get("top"):
        b_b = b_t - height_m
    center = e.center + e.axes[:, 0] * (a_l + a_r) / 2 + e.axes[:, 1] * (b_t + b_b) / 2
    return float(width_m), float(height_m), center


def _roles(
    planes: tuple[Plane, ...],
    cands: list[Candidate],
    walls: list[Plane],
    horizontal: set[int],
    ext: dict[int, Extent],
    floor_z: float | None,
) -> dict[int, str]:
    """Each plane's role for people; a horizontal plane is "floor" when level with the floor
    the rules stood doors on (within ``_FLOOR_ROLE_TOL_M``), not a table top above it."""
    roles: dict[int, str] = {}
    wall_ids = {w.id for w in walls}
    support = {i for c in cands for i in (c.wall_left, c.wall_right) if i is not None}
    door_ids = {c.plane_id for c in cands if c.is_door}
    near_door = [ext[i] for i in door_ids]
    for p in planes:
        if p.id in door_ids:
            roles[p.id] = "door"
        elif p.id in horizontal:
            level = floor_z is not None and abs(p.centroid[2] - floor_z) < _FLOOR_ROLE_TOL_M
            roles[p.id] = "floor" if level else "rejected"
        elif p.id in support or (
            p.id in wall_ids and not any(c.plane_id == p.id and c.n_passed >= 3 for c in cands)
        ):
            roles[p.id] = "wall"
        elif any(c.plane_id == p.id and c.checks[0].passed for c in cands):
            roles[p.id] = "door_candidate"
        elif abs(p.normal[1]) > 0.8 and any(
            float(np.linalg.norm((ext[p.id].center - d.center)[:2])) < 0.5 * d.width + 0.4
            for d in near_door
        ):
            roles[p.id] = "frame"
        else:
            roles[p.id] = "rejected"
    return roles
