"""Unit tests of rbcdd.rules: each rule and the wall-support search on small hand-built inputs.

The scene: a door leaf 0.9 m x 2 m in the plane x = 2 (aligned frame), facing the sensor at the
origin, its box centred at (2, 0, 0) with width along +y (its left edge at y = 0.45) and height
along +z; the wall face 0.1 m in front of it, at x = 1.9.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbcdd.extents import Extent, ExtentsResult
from rbcdd.normals import NormalsResult
from rbcdd.params import RuleParams
from rbcdd.planes import Plane, PlanesResult
from rbcdd.rules import (
    FaceBelow,
    SideSupport,
    Support,
    Surroundings,
    WallBehind,
    WallPiece,
    between_walls,
    decide,
    evaluate_candidate,
    fill,
    geometry,
    height,
    ledge_at_foot,
    on_floor,
    parallel,
    recess,
    wall_behind,
    wall_pieces,
    wall_support,
    width,
)

P = RuleParams()
# columns: width (+y), height (+z), depth in front of the plane (towards the sensor, -x)
AXES = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
FACING = np.array([-1.0, 0.0, 0.0])  # the normal of a plane x = const, towards the sensor


def _box(
    width_m: float = 0.9,
    height_m: float = 2.0,
    center: tuple[float, float, float] = (2.0, 0.0, 0.0),
    plane_id: int = 0,
    **sides: object,
) -> Extent:
    """The leaf's box; ``sides`` as :class:`Extent`'s clipped, clip_reason, fill ... fields."""
    size = np.array([width_m, height_m, 0.02])
    return Extent(plane_id, "hull_rect", np.array(center), AXES, size, **sides)  # type: ignore[arg-type]


def _clipped(side: str, reason: str, depth: float = math.nan, length: float = 0.0) -> dict:
    """``_box`` keywords for one side clipped for ``reason`` (its occluder ``depth`` in front)."""
    return {
        "clipped": {side: True},
        "clip_reason": {side: reason},
        "occluder_depth": {side: depth},
        "occluded_length": {side: length},
    }


def _plane(pid: int, x: float, normal: np.ndarray = FACING, n_points: int = 800) -> Plane:
    """A plane ``normal . p + offset = 0`` through (x, 0, 0), its inlier distance 1 cm."""
    normal = normal / np.linalg.norm(normal)
    offset = -float(normal @ [x, 0.0, 0.0])
    return Plane(pid, pid, normal, offset, np.array([x, 0.0, 0.0]), n_points, 0.003, 0.01)


def _tilted(pid: int, deg: float) -> Plane:
    """A plane through the leaf's centre whose normal is ``deg`` off the x axis (about z)."""
    a = math.radians(deg)
    return _plane(pid, 2.0, np.array([-math.cos(a), math.sin(a), 0.0]))


def _grid(
    x: tuple[float, float], y: tuple[float, float], z: tuple[float, float], n: int = 12
) -> np.ndarray:
    """(M, 3) points on a grid over the ranges: 4 depths (x), ``n`` widths (y), ``2 n`` heights
    (z); one value along a range that is one value."""
    counts = [4, n, 2 * n]
    axes = [
        np.linspace(*r, k if r[0] != r[1] else 1) for r, k in zip((x, y, z), counts, strict=True)
    ]
    return np.column_stack([v.ravel() for v in np.meshgrid(*axes)])


LEFT_WALL = _grid((1.9, 1.9), (0.45, 1.5), (-1.0, 1.3))
RIGHT_WALL = _grid((1.9, 1.9), (-1.5, -0.45), (-1.0, 1.3))
DOOR = _plane(0, 2.0)
WALL_L, WALL_R = _plane(1, 1.9), _plane(2, 1.9)
WALL = Support(0.1, 0.0, 1.05, 1)
WALLS_PTS = {1: LEFT_WALL, 2: RIGHT_WALL}


def _around(
    walls: Sequence[Plane] = (),
    members: dict[int, np.ndarray] | None = None,
    jambs: Sequence[Plane] = (),
    extension: dict[int, np.ndarray] | None = None,
    seen: np.ndarray | None = None,
    ledges: Sequence[Plane] = (),
) -> Surroundings:
    seen = np.zeros((0, 3)) if seen is None else seen
    return Surroundings(walls, jambs, members or {}, extension or {}, seen, ledges)


# rule 1 -------------------------------------------------------------------------------------


def test_parallel_passes_a_plane_facing_the_robot_by_the_tolerance() -> None:
    k = parallel(DOOR, SideSupport(None, None), [], P)
    assert (k.rule, k.name, k.unit) == (1, "parallel", "deg")
    assert k.passed and k.value == 0.0 and k.margin == pytest.approx(10.0)
    assert k.detail == "normal 0.0° from the x axis, the door plane's the furthest (within 10°)"


def test_parallel_fails_a_plane_past_the_tolerance_with_a_negative_margin() -> None:
    k = parallel(_tilted(0, 12.0), SideSupport(None, None), [], P)
    assert not k.passed and k.value == pytest.approx(12.0) and k.margin == pytest.approx(-2.0)
    assert k.detail.endswith("the door plane's the furthest (over 10°)")


def test_parallel_takes_the_furthest_of_the_door_and_the_walls_bearing_it() -> None:
    door, wall = _tilted(0, 2.0), _tilted(1, 5.0)
    k = parallel(door, SideSupport(Support(0.1, 0.0, 0.5, 1), None), [wall], P)
    assert k.value == pytest.approx(5.0) and k.passed
    assert "5.0° from the x axis, a wall's beside it the furthest" in k.detail
    # a jamb (not among the walls), a reveal and an occluding edge bring no normal of theirs
    others = SideSupport(Support(0.1, 0.0, 0.5, 7), Support(0.1, 0.0, 0.5, geometry._REVEAL_ID))
    assert parallel(door, others, [wall], P).value == pytest.approx(2.0)


# rule 2 -------------------------------------------------------------------------------------


def test_between_walls_measures_the_lesser_side_and_names_what_bears_each() -> None:
    k = between_walls(
        _box(), SideSupport(WALL, Support(0.1, 0.02, 0.3, geometry._REVEAL_ID)), [], P
    )
    assert (k.rule, k.name, k.threshold) == (2, "between_walls", P.min_support_m)
    assert k.passed and k.value == 0.3 and k.margin == pytest.approx(0.3 - P.min_support_m)
    assert k.detail == "support 1.05 m left (plane 1), 0.30 m right (the jamb's reveal)"
    edge = between_walls(_box(), SideSupport(WALL, Support(0.1, 0.0, 0.5, -1)), [], P)
    assert edge.detail.endswith("0.50 m right (the occluding edge)")


def test_between_walls_fails_too_little_support_or_none_and_says_where() -> None:
    short = between_walls(_box(), SideSupport(WALL, Support(0.1, 0.0, 0.04, 2)), [], P)
    assert not short.passed and short.margin == pytest.approx(-0.02)
    k = between_walls(_box(), SideSupport(WALL, None), [], P)
    assert not k.passed and k.value == 0.0 and k.margin == pytest.approx(-P.min_support_m)
    assert k.detail == "no wall or jamb within 0.35 m on the right"
    both = between_walls(_box(), SideSupport(None, None), [], P)
    assert both.detail == "no wall or jamb within 0.35 m on the left and right"


def _screened_box(**more: object) -> Extent:
    """The leaf's left edge occluded over 1.9 m of its 2 m by something 0.6 m in front."""
    return _box(**{**_clipped("left", "occluded", 0.6, 1.9), **more})


def test_between_walls_asks_nothing_of_a_side_screened_along_its_whole_edge() -> None:
    right = Support(0.1, 0.0, 1.2, 2)
    k = between_walls(_screened_box(), SideSupport(None, right), [WALL_R], P)
    assert k.passed and k.value == 1.2
    assert (
        k.detail
        == "support 1.20 m right (plane 2); the left side hidden by something 0.60 m in front"
    )
    # the other side must be borne by a wall's plane, not weaker evidence
    reveal = right._replace(plane_id=geometry._REVEAL_ID)
    assert not between_walls(_screened_box(), SideSupport(None, reveal), [WALL_R], P).passed
    # nor is a side screened over less than 90% of the edge
    part = _box(**_clipped("left", "occluded", 0.6, 1.7))
    assert not between_walls(part, SideSupport(None, right), [WALL_R], P).passed
    # nor by something at a frame's depth (a jamb, not furniture)
    jamb = _box(**_clipped("left", "occluded", 0.3, 1.9))
    assert not between_walls(jamb, SideSupport(None, right), [WALL_R], P).passed


# rule 3 -------------------------------------------------------------------------------------


def test_recess_is_the_mean_depth_of_both_sides_within_the_band() -> None:
    k = recess(_box(), SideSupport(Support(0.05, 0, 1, 1), Support(0.15, 0, 1, 2)), None, [], P)
    assert (k.rule, k.name, k.threshold) == (3, "recess", (P.recess_min_m, P.recess_max_m))
    assert k.passed and k.value == pytest.approx(0.1)
    assert k.margin == pytest.approx(min(0.05 - P.recess_min_m, P.recess_max_m - 0.15))
    assert k.detail == "door 0.050-0.150 m behind the wall"


def test_recess_fails_a_depth_outside_the_band() -> None:
    deep = recess(_box(), SideSupport(WALL._replace(recess_m=0.5), WALL), None, [], P)
    assert not deep.passed and deep.margin == pytest.approx(P.recess_max_m - 0.5)
    shallow = recess(_box(), SideSupport(WALL, WALL._replace(recess_m=0.01)), None, [], P)
    assert not shallow.passed and shallow.margin == pytest.approx(0.01 - P.recess_min_m)


def test_recess_needs_both_sides_and_says_which_is_missing() -> None:
    k = recess(_box(), SideSupport(WALL, None), None, [], P)
    assert not k.passed and k.value == pytest.approx(0.1) and k.margin == -math.inf
    assert k.detail == "door 0.100-0.100 m behind the wall; nothing on the right to measure it from"
    none = recess(_box(), SideSupport(None, None), None, [], P)
    assert not none.passed and none.value is None and none.margin == -math.inf
    assert none.detail == "no wall in front of the door plane to measure from"


def test_recess_fails_a_plane_with_a_wall_beside_it_level_or_behind() -> None:
    k = recess(_box(), SideSupport(WALL, WALL), WallBehind(-0.02, 0.0, 7), [], P)
    assert not k.passed and k.margin == pytest.approx(-0.02 - P.recess_min_m)
    assert k.detail.endswith("; plane 7 beside it stands 0.020 m behind it")


def test_recess_leaves_out_a_side_furniture_or_a_screen_hides() -> None:
    # the nearest "wall" on the left is a cabinet's front 0.6 m in front, which also hides the
    # leaf's left edge: the right side alone measures the depth
    cabinet = Support(0.6, 0.0, 0.5, 3)
    box = _box(**_clipped("left", "occluded", 0.6, 1.0))
    k = recess(box, SideSupport(cabinet, WALL), None, [], P)
    assert k.passed and k.value == pytest.approx(0.1)
    assert k.detail == (
        "door 0.100-0.100 m behind the wall on the right; its left edge hidden by something "
        "0.60 m in front"
    )
    # the same front not hiding the edge is a side too deep for a frame
    assert not recess(_box(), SideSupport(cabinet, WALL), None, [], P).passed
    # a side screened along its whole edge (rule 2) is not missing
    right = SideSupport(None, WALL._replace(plane_id=2))
    screened = recess(_screened_box(), right, None, [WALL_R], P)
    assert screened.passed and "nothing on the" not in screened.detail


# rule 4: width and height -------------------------------------------------------------------


def test_width_measured_on_both_edges_is_judged_against_the_band() -> None:
    ok = width(_box(0.9), SideSupport(WALL, WALL), P)
    assert ok.interval == (0.9, 0.9)
    k = ok.check
    assert (k.rule, k.name, k.threshold, k.unit) == (4, "width", (0.7, 1.1), "m")
    assert k.passed and k.value == 0.9 and k.margin == pytest.approx(0.2)
    assert k.detail == "measured 0.900 m"
    narrow = width(_box(0.5), SideSupport(WALL, WALL), P)
    wide = width(_box(1.3), SideSupport(WALL, WALL), P)
    assert not narrow.check.passed and narrow.check.margin == pytest.approx(-0.2)
    assert not wide.check.passed and wide.check.margin == pytest.approx(-0.2)


def test_a_clipped_edge_makes_the_width_an_interval_bounded_by_the_wall() -> None:
    box = _box(0.65, **_clipped("left", "missing"))
    k = width(box, SideSupport(WALL._replace(gap_m=0.05), WALL), P)
    # up to the wall's edge, give or take the edge slack
    assert k.interval == pytest.approx((0.65, 0.65 + 0.05 + geometry._EDGE_SLACK_M))
    assert k.check.passed and k.check.detail == "seen 0.650 m, up to 0.750 m (clipped)"
    unbounded = width(_box(0.65, **_clipped("left", "border")), SideSupport(None, WALL), P)
    assert unbounded.interval == (0.65, math.inf) and unbounded.check.passed
    assert unbounded.check.detail == "seen 0.650 m, up to unbounded (clipped)"


def test_a_sliver_cut_on_both_sides_fails_the_width_for_too_little_seen() -> None:
    cut = {"left": True, "right": True}
    box = _box(0.2, clipped=cut, clip_reason={"left": "border", "right": "border"})
    k = width(box, SideSupport(None, None), P).check
    assert not k.passed and k.margin == pytest.approx(0.2 - 0.35)
    assert k.detail == "seen 0.200 m, up to unbounded (clipped); less than 0.35 m seen"


def test_the_strip_the_walls_own_edge_hides_need_not_be_seen() -> None:
    # seen obliquely (the box 1.5 m to the right), the wall's edge 0.3 m in front of the leaf
    # hides about 0.25 m of it beyond the right edge
    right = Support(0.3, 0.4, 1.0, 2)
    at_face = _box(0.3, center=(2.0, -1.5, 0.0), **_clipped("right", "occluded", 0.3))
    k = width(at_face, SideSupport(WALL, right), P).check
    assert k.passed and "less than" not in k.detail
    # an occluder that is not the wall's edge excuses nothing
    nearer = _box(0.3, center=(2.0, -1.5, 0.0), **_clipped("right", "occluded", 0.05))
    k = width(nearer, SideSupport(WALL, right), P).check
    assert not k.passed and k.detail.endswith("; less than 0.35 m seen")


def test_height_measured_and_clipped_at_the_top() -> None:
    k = height(_box(height_m=2.0), SideSupport(WALL, WALL), WALLS_PTS, None, P)
    assert k.interval == (2.0, 2.0) and k.check.passed and k.check.detail == "measured 2.000 m"
    assert k.check.threshold == (1.75, 2.25) and k.check.margin == pytest.approx(0.25)
    low = height(_box(height_m=1.2), SideSupport(WALL, WALL), WALLS_PTS, None, P).check
    assert not low.passed and low.margin == pytest.approx(1.2 - 1.75)
    border = _box(height_m=1.6, **_clipped("top", "border"))
    assert height(border, SideSupport(WALL, WALL), WALLS_PTS, None, P).interval == (1.6, math.inf)
    # behind a head jamb 0.1 m in front: only the strip it can hide
    head = _box(height_m=1.6, **_clipped("top", "occluded", 0.1))
    lo, hi = height(head, SideSupport(WALL, WALL), WALLS_PTS, None, P).interval
    assert lo == 1.6 and 1.6 < hi < 1.65


def test_a_top_lost_in_missing_returns_is_bounded_by_the_supporting_wall_above() -> None:
    box = _box(height_m=1.6, **_clipped("top", "missing"))  # top edge at z = 0.8
    above = _grid((1.9, 1.9), (-0.4, 0.4), (0.82, 1.3))
    lo, hi = height(box, SideSupport(WALL, WALL), {1: above}, None, P).interval
    assert lo == 1.6 and 1.6 + 0.02 + geometry._EDGE_SLACK_M < hi < 1.6 + 0.15
    # a support that is no plane has no points to run on above
    edge = SideSupport(WALL._replace(plane_id=-1), WALL._replace(plane_id=-1))
    assert height(box, edge, {1: above}, None, P).interval[1] == math.inf


def test_a_bottom_edge_not_seen_is_bounded_by_the_floor() -> None:
    box = _box(height_m=1.7, **_clipped("bottom", "missing"))  # foot at z = -0.85
    k = height(box, SideSupport(WALL, WALL), WALLS_PTS, -1.0, P)
    assert k.interval == pytest.approx((1.7, 1.7 + 0.15 + geometry._EDGE_SLACK_M))
    assert k.check.passed and k.check.detail == "seen 1.700 m, up to 1.900 m (clipped)"
    assert height(box, SideSupport(WALL, WALL), WALLS_PTS, None, P).interval == (1.7, math.inf)


# rule 4: fill and on_floor ------------------------------------------------------------------


def test_fill_asks_the_plane_to_fill_its_box() -> None:
    k = fill(_box(fill=0.8), P)
    assert (k.rule, k.name, k.value, k.threshold, k.unit) == (4, "fill", 0.8, P.min_fill, "")
    assert k.passed and k.margin == pytest.approx(0.3) and k.detail == "80% of the box holds points"
    sliver = fill(_box(fill=0.3), P)
    assert not sliver.passed and sliver.margin == pytest.approx(-0.2)
    assert sliver.detail == "30% of the box holds points"


def test_on_floor_measures_a_seen_bottom_edge_against_the_floor_either_way() -> None:
    box = _box()  # foot at z = -1
    k = on_floor(box, -1.05, 0.1, P)
    assert (k.rule, k.name, k.threshold) == (4, "on_floor", P.max_floor_gap_m)
    assert k.passed and k.value == pytest.approx(0.05) and k.margin == pytest.approx(0.1)
    assert k.detail == "bottom edge +0.05 m from the floor (±0.15 m allowed)"
    below = on_floor(box, -0.9, 0.1, P)  # the floor 0.1 m above the foot
    assert below.passed and below.value == pytest.approx(-0.1) and "-0.10 m" in below.detail
    high = on_floor(box, -1.3, 0.1, P)
    assert not high.passed and high.margin == pytest.approx(-0.15)
    assert high.detail.startswith("bottom edge +0.30 m from the floor")


def test_on_floor_asks_nothing_when_the_foot_or_the_floor_is_not_seen() -> None:
    unseen = on_floor(_box(**_clipped("bottom", "missing")), -1.0, 0.1, P)
    assert unseen.passed and unseen.value is None and unseen.margin is None
    assert unseen.detail == "bottom edge not seen"
    no_floor = on_floor(_box(), None, 0.1, P)
    assert no_floor.passed and no_floor.value is None and no_floor.detail == "no floor in view"
    # the plane reaching 0.3 m below the lowest horizontal plane: that is no floor under it
    table = on_floor(_box(), -0.7, 0.1, P)
    assert table.passed and table.value is None
    assert table.detail == (
        "no floor in view (the lowest horizontal plane, 0.30 m above the plane's foot, is not "
        "the floor under it)"
    )
    unseen_foot = _box(**_clipped("bottom", "missing"))
    assert height(unseen_foot, SideSupport(WALL, WALL), WALLS_PTS, -0.7, P).interval[1] == math.inf


def test_a_bottom_edge_hidden_by_the_wall_face_is_a_sill_and_must_meet_the_floor() -> None:
    sill = _box(**_clipped("bottom", "occluded", 0.1))  # foot at z = -1
    # seen from above its bottom edge (the sensor at z = 0), the sill's edge hides nothing
    assert on_floor(sill, -1.5, 0.1, P).value == pytest.approx(0.5)
    sill = _box(center=(2.0, 0.0, 1.5), **_clipped("bottom", "occluded", 0.1))  # foot at 0.5
    k = on_floor(sill, 0.0, 0.1, P)
    hidden = geometry._hidden_strip(sill, 1, -1, 0.1)
    assert 0 < hidden < 0.1
    assert not k.passed and k.value == pytest.approx(0.5 - hidden)
    assert k.margin == pytest.approx(P.max_floor_gap_m - (0.5 - hidden))
    assert k.detail == (
        f"bottom edge hidden by the wall face (a sill): +{0.5 - hidden:.2f} m above the floor "
        f"once the {hidden:.2f} m such an edge can hide is allowed for"
    )
    assert on_floor(sill, 0.5 - hidden, 0.1, P).passed
    # hidden by something else than the wall face, or with no depth to compare: not a sill
    assert on_floor(sill, 0.0, 0.3, P).detail == "bottom edge not seen"
    assert on_floor(sill, 0.0, None, P).detail == "bottom edge not seen"


def test_a_cut_bottom_edge_with_the_wall_face_below_it_is_measured_against_the_floor() -> None:
    # a niche seen with its foot cut (the image border here) and the wall face running on
    # below it: the opening ends where the face starts, whatever cut the edge
    niche = _box(center=(2.0, 0.0, 1.5), **_clipped("bottom", "border"))  # foot at z = 0.5
    face = FaceBelow(run_m=0.5, recess_m=0.25, gap_m=0.05)
    assert on_floor(niche, 0.0, 0.25, P).detail == "bottom edge not seen"  # without the face
    k = on_floor(niche, 0.0, 0.25, P, face)
    hidden = geometry._hidden_strip(niche, 1, -1, 0.25)  # seen from below: the face's strip
    assert 0 < hidden < 0.25
    assert not k.passed and k.value == pytest.approx(0.5 - hidden)
    assert k.detail.startswith("bottom edge not seen, but the wall face runs on 0.50 m below it")
    # a door's foot on the floor, the edge cut but the face below it (a threshold) allowed for
    door = _box(center=(2.0, 0.0, 1.05), **_clipped("bottom", "border"))  # foot at z = 0.05
    assert on_floor(door, 0.0, 0.25, P, face).passed
    # seen from above its foot (the sensor at z = 0), the face's edge hides nothing below it
    low = _box(**_clipped("bottom", "border"))  # foot at z = -1
    assert on_floor(low, -1.5, 0.25, P, face).value == pytest.approx(0.5)
    # a face at another depth than the wall beside the plane (a cabinet front before a door's
    # foot) bounds nothing: the edge may run on behind it
    cabinet = FaceBelow(run_m=0.8, recess_m=0.45, gap_m=0.05)
    assert on_floor(niche, 0.0, 0.25, P, cabinet).detail == "bottom edge not seen"

    # the face seen below ends the opening: a foot cut by a shallower occluder (a sill's
    # returns) runs on at most to where the face starts
    sill_cut = _box(height_m=1.0, center=(2.0, 0.0, 1.0), **_clipped("bottom", "occluded", 0.05))
    support = SideSupport(WALL, WALL)
    assert height(sill_cut, support, WALLS_PTS, None, P, 0.25).interval[1] == math.inf
    close = FaceBelow(run_m=0.1, recess_m=0.25, gap_m=0.03)
    k = height(sill_cut, support, WALLS_PTS, None, P, 0.25, close)
    assert k.interval == pytest.approx((1.0, 1.0 + 0.03 + geometry._EDGE_SLACK_M))
    assert not k.check.passed


def _ledge(pid: int, pts: np.ndarray, tilt_deg: float = 0.0) -> Plane:
    """A plane within ``tilt_deg`` of level (its normal up, tipped towards the sensor) through
    the centroid of ``pts``."""
    t = math.radians(tilt_deg)
    normal = np.array([-math.sin(t), 0.0, math.cos(t)])
    c = pts.mean(axis=0)
    return Plane(pid, pid, normal, -float(normal @ c), c, len(pts), 0.003, 0.01)


def test_the_level_strip_a_foot_stands_on_inside_its_frame_is_found() -> None:
    # the leaf's foot at z = -1 (box centred 1 m up from it), the wall face 0.1 m in front
    box = _box(center=(2.0, 0.0, 0.0))
    sill = _grid((1.9, 2.0), (-0.4, 0.4), (-1.0, -1.0), n=8)  # the strip inside the frame
    around = _around(members={3: sill}, ledges=[_ledge(3, sill, tilt_deg=15.0)])
    assert ledge_at_foot(DOOR, box, around, 0.1, P) == pytest.approx(-1.0)
    # a floor in front of the wall face, a strip the foot stands clear of by more than
    # max_floor_gap_m, or too few returns: none of them
    for pts in (
        _grid((1.0, 1.8), (-0.4, 0.4), (-1.0, -1.0), n=8),
        _grid((1.9, 2.0), (-0.4, 0.4), (-1.0 - P.max_floor_gap_m - 0.02,) * 2, n=8),
        _grid((1.9, 2.0), (-0.4, 0.4), (-1.0, -1.0), n=4),
    ):
        other = _around(members={3: pts}, ledges=[_ledge(3, pts)])
        assert ledge_at_foot(DOOR, box, other, 0.1, P) is None


# the wall-support search --------------------------------------------------------------------


def test_wall_support_finds_the_wall_on_each_side_of_the_door() -> None:
    around = _around([DOOR, WALL_L, WALL_R], {0: np.zeros((0, 3)), 1: LEFT_WALL, 2: RIGHT_WALL})
    left, right = wall_support(DOOR, _box(), around, P)
    assert left is not None and right is not None
    assert (left.plane_id, right.plane_id) == (1, 2)
    assert left.recess_m == pytest.approx(0.1) and left.gap_m == 0.0
    assert left.support_m == pytest.approx(1.05) and right.support_m == pytest.approx(1.05)
    # one wall only: nothing on the right
    one = wall_support(DOOR, _box(), _around([WALL_L], {1: LEFT_WALL}), P)
    assert one.left is not None and one.right is None


def test_wall_pieces_chain_outwards_across_holes_no_wider_than_max_gap() -> None:
    near = _grid((1.9, 1.9), (0.45, 0.6), (-1.0, 1.3))  # a casing: 0.15 m beyond the edge
    far = _grid((1.9, 1.9), (0.9, 1.5), (-1.0, 1.3), n=16)  # the wall, beyond a 0.3 m hole
    walls = [WALL_L, _plane(3, 1.9)]
    pieces = wall_pieces(DOOR, _box(), _around(walls, {1: near, 3: far}), P)
    assert [p.plane_id for p in pieces[1]] == [1, 3] and pieces[-1] == []
    assert isinstance(pieces[1][0], WallPiece) and pieces[1][0].start_m == pytest.approx(0.0)
    found = wall_support(DOOR, _box(), _around(walls, {1: near, 3: far}), P).left
    assert found is not None and found.support_m == pytest.approx(1.05)
    assert found.plane_id == 3  # the largest piece names the chain
    # a hole wider than max_gap_m ends the chain at the casing
    tight = dataclasses.replace(P, max_gap_m=0.2)
    found = wall_support(DOOR, _box(), _around(walls, {1: near, 3: far}), tight).left
    assert found is not None and found.plane_id == 1 and found.support_m == pytest.approx(0.15)


def test_returns_on_a_walls_plane_beyond_an_edge_extend_it_when_it_reaches_the_other() -> None:
    around = _around([WALL_R], {2: RIGHT_WALL}, extension={2: LEFT_WALL})
    pieces = wall_pieces(DOOR, _box(), around, P)
    assert [p.plane_id for p in pieces[1]] == [2]
    left = wall_support(DOOR, _box(), around, P).left
    assert left is not None and left.plane_id == 2 and left.support_m > 0.9
    # too few returns there are not support
    few = _around([WALL_R], {2: RIGHT_WALL}, extension={2: LEFT_WALL[:19]})
    assert wall_pieces(DOOR, _box(), few, P)[1] == []


def test_no_depth_is_taken_from_a_wall_across_the_plane_nor_from_the_door_itself() -> None:
    across = _plane(5, 1.9, np.array([0.0, -1.0, 0.0]))
    pieces = wall_pieces(DOOR, _box(), _around([DOOR, across], {0: LEFT_WALL, 5: LEFT_WALL}), P)
    assert pieces == {1: [], -1: []}


def test_a_jamb_in_front_along_the_edge_bears_that_side() -> None:
    jamb = _plane(4, 0.0, np.array([0.0, -1.0, 0.0]))
    pts = _grid((1.85, 1.99), (0.47, 0.47), (-1.0, 1.0))
    left, right = wall_support(DOOR, _box(), _around(jambs=[jamb], members={4: pts}), P)
    assert right is None and left is not None and left.plane_id == 4
    assert left.recess_m == pytest.approx(0.15)  # its front: the 95th percentile of depths
    assert left.gap_m == pytest.approx(0.02)
    assert left.support_m == pytest.approx(1.8, abs=0.05)  # 5th to 95th percentile of heights
    # it ranks before a wall too deep for a frame, not before one at a frame's depth
    deep = _plane(1, 1.5)
    around = _around([deep], {1: LEFT_WALL - np.array([0.4, 0.0, 0.0]), 4: pts}, [jamb])
    assert wall_support(DOOR, _box(), around, P).left.plane_id == 4  # type: ignore[union-attr]
    around = _around([WALL_L], {1: LEFT_WALL, 4: pts}, [jamb])
    assert wall_support(DOOR, _box(), around, P).left.plane_id == 1  # type: ignore[union-attr]


# a jamb's reveal at y = 0.47, from the leaf to the wall face 0.15 m in front, its depths
# sampled finer than the 1 cm bins they must fill
REVEAL = np.column_stack(
    [
        v.ravel()
        for v in np.meshgrid(
            np.linspace(1.85, 1.995, 16), np.linspace(0.465, 0.475, 8), np.linspace(-0.95, 0.95, 60)
        )
    ]
)


def test_a_reveals_returns_bear_a_side_nothing_else_does() -> None:
    left, right = wall_support(DOOR, _box(), _around(seen=REVEAL), P)
    assert right is None and left is not None and left.plane_id == geometry._REVEAL_ID
    assert not left.is_plane
    assert left.recess_m == pytest.approx(0.15, abs=0.01)
    assert left.gap_m == pytest.approx(0.02, abs=0.01)
    # not beyond an edge the image border cuts, nor beside a plane that fails rule 1 or is
    # wider than any door
    cut = _box(**_clipped("left", "border"))
    assert wall_support(DOOR, cut, _around(seen=REVEAL), P).left is None
    assert wall_support(_tilted(0, 12.0), _box(), _around(seen=REVEAL), P).left is None
    assert (
        wall_support(DOOR, _box(1.2), _around(seen=REVEAL + np.array([0.0, 0.15, 0.0])), P).left
        is None
    )


def test_an_edge_occluded_at_a_frames_depth_bears_a_side_nothing_else_does() -> None:
    box = _box(**_clipped("left", "occluded", 0.12, 1.5))
    left, right = wall_support(DOOR, box, _around(), P)
    assert right is None and left is not None
    assert left == Support(0.12, geometry._occluded_strip(box, 1, 0.12), 1.5, -1)
    assert between_walls(box, SideSupport(left, WALL), [], P).detail.startswith(
        "support 1.50 m left (the occluding edge)"
    )
    # furniture far in front is no frame's edge
    far = _box(**_clipped("left", "occluded", 0.6, 1.5))
    assert wall_support(DOOR, far, _around(), P).left is None


def test_wall_behind_finds_a_wall_level_with_the_plane_or_behind_it_beside_an_edge() -> None:
    back = LEFT_WALL + np.array([0.12, 0.0, 0.0])  # x = 2.02: 2 cm behind the leaf
    around = _around([WALL_L, _plane(6, 2.02)], {1: LEFT_WALL, 6: back})
    found = wall_behind(DOOR, _box(), around, P)
    assert found is not None and found.plane_id == 6
    assert found.depth_m == pytest.approx(-0.02) and found.gap_m == 0.0
    assert wall_behind(DOOR, _box(), _around([WALL_L], {1: LEFT_WALL}), P) is None


# composition --------------------------------------------------------------------------------


def _scene(with_right_wall: bool = True) -> tuple[NormalsResult, PlanesResult, ExtentsResult]:
    """The door, the wall either side of it (or the left one only) and the floor at z = -1."""
    door_pts = _grid((2.0, 2.0), (-0.45, 0.45), (-1.0, 1.0), n=15)
    floor_pts = _grid((0.5, 2.0), (-1.5, 1.5), (-1.0, -1.0))
    parts = [door_pts, LEFT_WALL, *([RIGHT_WALL] if with_right_wall else []), floor_pts]
    planes = [_plane(0, 2.0, n_points=len(door_pts)), _plane(1, 1.9, n_points=len(LEFT_WALL))]
    boxes = [_box(), _box(1.05, 2.3, (1.9, 0.975, 0.15), 1)]
    if with_right_wall:
        planes.append(_plane(2, 1.9, n_points=len(RIGHT_WALL)))
        boxes.append(_box(1.05, 2.3, (1.9, -0.975, 0.15), 2))
    fid = len(planes)
    up, centroid = np.array([0.0, 0.0, 1.0]), np.array([1.25, 0.0, -1.0])
    planes.append(Plane(fid, fid, up, 1.0, centroid, len(floor_pts), 0.003, 0.01))
    boxes.append(_box(3.0, 1.5, (1.25, 0.0, -1.0), fid))
    pts = np.vstack(parts)
    labels = np.concatenate([np.full(len(p), i, dtype=np.int32) for i, p in enumerate(parts)])
    zeros = np.zeros(len(pts))
    normals = NormalsResult(pts, np.zeros_like(pts), zeros, np.ones(len(pts), bool), 1, "knn")
    return normals, PlanesResult(tuple(planes), labels), ExtentsResult(tuple(boxes), "hull_rect")


def test_decide_composes_the_rules_into_a_verdict_roles_and_a_reason() -> None:
    d = decide(*_scene(), P)
    assert d.closed_door
    door = d.candidates[0]
    assert d.doors == (door,) and door.plane_id == 0
    names = ["parallel", "between_walls", "recess", "width", "height", "fill", "on_floor"]
    assert [k.name for k in door.checks] == names
    assert all(k.passed for k in door.checks)
    assert (door.wall_left, door.wall_right) == (1, 2)
    assert (door.width_m, door.height_m) == (0.9, 2.0)
    np.testing.assert_allclose(door.center_aligned, [2.0, 0.0, 0.0])
    assert d.roles == {0: "door", 1: "wall", 2: "wall", 3: "floor"}
    assert d.reason == "closed door: plane 0 passes all four rules: 0.90 m x 2.00 m"
    missed = decide(*_scene(with_right_wall=False), P)
    assert not missed.closed_door
    assert missed.reason == (
        "no closed door: best candidate plane 0 fails rule 2 "
        "(between_walls: no wall or jamb within 0.35 m on the right)"
    )


def test_evaluate_candidate_gives_the_rules_checks_in_order() -> None:
    around = _around([DOOR, WALL_L, WALL_R], {0: np.zeros((0, 3)), 1: LEFT_WALL, 2: RIGHT_WALL})
    c = evaluate_candidate(DOOR, _box(), around, P, -1.0)
    support = wall_support(DOOR, _box(), around, P)
    assert c.checks == (
        parallel(DOOR, support, around.walls, P),
        between_walls(_box(), support, around.walls, P),
        recess(_box(), support, None, around.walls, P),
        width(_box(), support, P).check,
        height(_box(), support, around.members, -1.0, P).check,
        fill(_box(), P),
        on_floor(_box(), -1.0, 0.1, P),
    )
    assert c.is_door and (c.width_interval, c.height_interval) == ((0.9, 0.9), (2.0, 2.0))


def test_no_decision_without_planes_says_why() -> None:
    planes = PlanesResult((), np.full(4, -1, dtype=np.int32), "too few points")
    d = decide(None, planes, ExtentsResult((), "hull_rect"), P)  # type: ignore[arg-type]
    assert not d.closed_door and d.candidates == () and d.roles == {}
    assert d.reason == "no closed door: too few points"


# invariants ---------------------------------------------------------------------------------

_support = st.one_of(
    st.none(),
    st.builds(
        Support,
        st.floats(0.0, 0.8),
        st.floats(0.0, 0.4),
        st.floats(0.0, 1.5),
        st.sampled_from([1, 2, -1, geometry._REVEAL_ID]),
    ),
)
_side = st.tuples(
    st.sampled_from(["", "border", "missing", "occluded"]),
    st.floats(0.0, 0.9) | st.just(math.nan),
    st.floats(0.0, 2.0),
)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.1, 1.6),
    st.floats(0.3, 2.6),
    st.floats(-1.5, 1.5),
    st.fixed_dictionaries({s: _side for s in ("left", "right", "top", "bottom")}),
    _support,
    _support,
    st.none() | st.floats(-1.8, -0.2),
    st.floats(0.0, 1.0),
)
def test_every_checks_margin_is_non_negative_exactly_when_it_passes(
    w: float,
    h: float,
    y: float,
    sides: dict[str, tuple[str, float, float]],
    left: Support | None,
    right: Support | None,
    floor_z: float | None,
    filled: float,
) -> None:
    box = _box(
        w,
        h,
        (2.0, y, 0.0),
        clipped={s: bool(r) for s, (r, _, _) in sides.items()},
        clip_reason={s: r for s, (r, _, _) in sides.items()},
        occluder_depth={s: d for s, (_, d, _) in sides.items()},
        occluded_length={s: n for s, (_, _, n) in sides.items()},
        fill=filled,
    )
    support = SideSupport(left, right)
    walls = [WALL_L, WALL_R]
    depth = recess(box, support, None, walls, P)
    checks = [
        parallel(DOOR, support, walls, P),
        between_walls(box, support, walls, P),
        depth,
        width(box, support, P).check,
        height(box, support, {1: LEFT_WALL, 2: RIGHT_WALL}, floor_z, P).check,
        fill(box, P),
        on_floor(box, floor_z, depth.value, P),
    ]
    for k in checks:
        if k.margin is not None and math.isfinite(k.margin):
            assert (k.margin >= 0) == k.passed, k
        elif k.margin == -math.inf:
            assert not k.passed, k


def test_the_scan_points_kernel_splits_the_returns_as_numpy_does() -> None:
    from rbcdd.rules.compose import _scan_points_kernel

    rng = np.random.default_rng(4)
    pts = rng.normal(size=(5000, 3)).astype(np.float32)
    labels = rng.integers(-1, 3, size=5000).astype(np.int32)
    valid = (labels >= 0) | (rng.random(5000) < 0.5)
    sampled, bounds, seen, free = _scan_points_kernel(pts, labels, valid, 3, 1000)
    wide = pts.astype(np.float64)
    for k in range(3):
        own = wide[labels == k]
        np.testing.assert_array_equal(
            sampled[bounds[k] : bounds[k + 1]], own[:: len(own) // 1000 + 1]
        )
    np.testing.assert_array_equal(seen, wide[valid])
    np.testing.assert_array_equal(free, wide[valid & (labels < 0)])
