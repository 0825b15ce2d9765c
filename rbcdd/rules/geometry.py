"""Geometry the rules share: angles, the strip an edge hides, the wall face, the floor under a
plane, and the constants behind them."""

from __future__ import annotations

import math

import numpy as np

from rbcdd.extents import Extent
from rbcdd.params import RuleParams
from rbcdd.planes import Plane

_EDGE_SLACK_M = 0.05


_MAX_WALL_SAMPLES = 4000


_JAMB_COS = math.cos(math.radians(30.0))


_RECESS_COS = math.cos(math.radians(45.0))  # walls this near parallel to a plane bound its depth


_FLOOR_BELOW_M = 0.3  # a horizontal plane this far below the sensor is floor, not a table top
_LEDGE_TILT_DEG = 30.0  # a strip of floor or sill a few returns deep fits this far off level


_SCREENED_SHARE = 0.9  # of a door edge's length occluded by what screens that side


_FLOOR_ROLE_TOL_M = 0.1  # pieces of floor within this of the floor's height share its role


# returns in no plane that extend a wall's plane: within max(factor x its inlier distance, min)
_EXTENSION_TOL_FACTOR = 2.5


_EXTENSION_TOL_MIN_M = 0.02


_EXTENSION_MIN_POINTS = 20  # fewer returns on a wall's plane beyond an edge are not support


_EXTENSION_BAND = 0.1  # of the door's height kept clear at top and bottom (floor, head lines)


# an occluder under a bottom edge this close to the wall face's depth is the wall itself (a sill)
_SILL_TOL_M = 0.03


_SILL_TOL_FRACTION = 0.25


# the narrowest strip of leaf that counts as seen when a jamb must hide the rest (about 6 point
# columns on a leaf 3.5 m away seen at 75 degrees: enough for its plane and its far edge)
_MIN_SEEN_M = 0.15


_CASING_PROUD_M = 0.05  # how far a door casing (architrave) may stand proud of the wall face


# a jamb's reveal: returns within this of one width coordinate, whose depths fill this share of
# bins of this size from the leaf to the wall face
_REVEAL_HALF_M = 0.025


_REVEAL_BIN_M = 0.01


_REVEAL_COVER = 0.8


_REVEAL_NOISE_FACTOR = 2.0


_REVEAL_MIN_DEPTH_M = 0.03


_REVEAL_ID = -2  # the support's "plane id" when the reveal's returns bear it


_OCCLUDING_EDGE_ID = -1  # the support's "plane id" when the edge occluding the leaf bears it


def _angle_from_x(n: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(n[0])))))


def _floor_under(floor: Plane | None, e: Extent) -> float | None:
    """Height (m) of the floor plane under the centre of box ``e``: a floor fitted a few
    degrees off level (a tilt the levelling missed) is not at one height everywhere."""
    if floor is None:
        return None
    n = floor.normal
    return float(-(floor.offset + n[0] * e.center[0] + n[1] * e.center[1]) / n[2])


def _face_tol(recess: float) -> float:
    """How far (m) an occluder's depth may be from ``recess`` for it to be the wall face."""
    return max(_SILL_TOL_M, _SILL_TOL_FRACTION * recess)


def _is_wall_face(occluder_depth: float, recess: float, params: RuleParams) -> bool:
    """Is an occluder ``occluder_depth`` (m) in front of the plane the edge of a wall that
    stands ``recess`` (m) in front of it, at a frame's depth (or of a casing proud of it)?"""
    tol = _face_tol(recess)
    return (
        math.isfinite(occluder_depth)
        and params.recess_min_m <= recess <= params.recess_max_m
        and recess - tol <= occluder_depth <= recess + tol + _CASING_PROUD_M
    )


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _foot_z(e: Extent) -> float:
    """Height (m) of the middle of box ``e``'s bottom edge."""
    half = e.size / 2
    return float((e.center - e.axes[:, 1] * half[1])[2])


def _floor_at_foot(
    e: Extent, floor_z: float | None, params: RuleParams
) -> tuple[float | None, float | None]:
    """``(floor, above)``: the floor height ``floor_z`` when it is the floor under the plane,
    else None, and then as ``above`` the height of the plane that is not.

    A plane that reaches further below "the floor" than a door's foot may stand off it shows
    that the horizontal plane is not the floor under it: with the floor out of view (a narrow
    field, a sensor looking up) the lowest horizontal plane can be a table top.
    """
    if floor_z is not None and _foot_z(e) < floor_z - params.max_floor_gap_m:
        return None, floor_z
    return floor_z, None


def _deep_occluder(e: Extent, name: str, params: RuleParams) -> float | None:
    """Depth in front of the plane of what occludes its ``name`` edge, when that stands
    further in front than any frame is deep (``recess_max_m``: furniture, not a jamb)."""
    depth = e.occluder_depth.get(name, math.nan)
    if (
        e.clip_reason.get(name) == "occluded"
        and math.isfinite(depth)
        and depth > params.recess_max_m
    ):
        return depth
    return None


def _hidden_strip(
    e: Extent, axis: int, sign: int, depth: float, outward_only: bool = False
) -> float:
    """Width (m) of the strip of plane an edge at ``depth`` in front of it hides from the sensor.

    The edge of the box along ``axis`` (0 width, 1 height) on side ``sign``; the strip is the
    depth times the tangent of the angle between the ray to that edge and the plane's normal,
    in the plane of the normal and that axis. ``outward_only``: an edge in front of the plane
    hides what lies beyond the plane's edge only from a sensor beyond that edge's line (a
    lintel hides a niche's top from above, its sill its bottom from below); 0 otherwise.
    """
    half = e.size[axis] / 2
    if outward_only and sign * float(-e.center @ e.axes[:, axis]) <= half:
        return 0.0
    edge = e.center + e.axes[:, axis] * sign * half
    ray = edge / max(float(np.linalg.norm(edge)), 1e-9)
    along = abs(float(ray @ e.axes[:, axis]))
    across = max(abs(float(ray @ e.axes[:, 2])), 1e-3)
    return max(0.0, depth) * min(along / across, 5.0)


def _occluded_strip(e: Extent, sign: int, recess: float) -> float:
    """Width (m) of leaf hidden on a side the jamb occludes (:func:`_hidden_strip` of that
    vertical edge at the recess); 0 on a side that is not occluded."""
    side = "left" if sign > 0 else "right"
    if not e.clipped.get(side) or e.clip_reason.get(side) != "occluded":
        return 0.0
    return _hidden_strip(e, 0, sign, recess)


def _allowed_gap(e: Extent, sign: int, recess: float, params: RuleParams) -> float:
    """Largest gap between a door edge and its wall: ``max_gap_m``, plus the strip of leaf
    the jamb hides on that side (:func:`_occluded_strip`)."""
    return params.max_gap_m + _occluded_strip(e, sign, recess)
