"""Tests of rbcdd.rules: verdicts on known scenes, rule by rule, and their explanations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scenes import Rect, heading_towards, render, robot_at, wall_with_door

from rbcdd.extents import Extent
from rbcdd.io import make_scan
from rbcdd.params import Params
from rbcdd.pipeline import PipelineResult, detect
from rbcdd.rules import Candidate, Decision


def _run(
    door: str = "closed",
    distance: float = 2.5,
    angle: float = 90.0,
    params: Params | None = None,
    **scene: float,
) -> PipelineResult:
    xy = robot_at(distance, angle)
    psi = heading_towards(xy)
    pts = render(wall_with_door(door=door, **scene), xy, psi, noise_m=0.004)
    return detect(make_scan(pts, heading_deg=psi, heading_source="cli"), params)


def _true_centre_body(
    distance: float, angle: float, recess: float = 0.1, height: float = 2.0
) -> np.ndarray:
    xy = robot_at(distance, angle)
    psi = math.radians(heading_towards(xy))
    d = np.array([recess - xy[0], -xy[1]])
    c, s = math.cos(psi), math.sin(psi)
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], height / 2 - 1.0])


@pytest.mark.parametrize(
    ("distance", "angle"), [(2.0, 90.0), (3.0, 90.0), (2.5, 60.0), (3.2, 130.0)]
)
def test_a_closed_door_is_found_where_it_is(distance: float, angle: float) -> None:
    res = _run(distance=distance, angle=angle)
    d = res.decision
    assert d.closed_door and d.reason.startswith("closed door")
    door = d.doors[0]
    assert door.width_m == pytest.approx(0.9, abs=0.06)
    assert door.height_m == pytest.approx(2.0, abs=0.06)
    body = door.center_aligned @ res.align.R_aligned_sensor
    np.testing.assert_allclose(body, _true_centre_body(distance, angle), atol=0.05)
    assert d.roles[door.plane_id] == "door"
    assert {d.roles[door.wall_left], d.roles[door.wall_right]} <= {"wall", "frame"}  # type: ignore[index]


def test_an_open_door_fails_the_recess_rule() -> None:
    d = _run(door="open", distance=3.0).decision
    assert not d.closed_door
    behind = [c for c in d.candidates if c.checks[2].value is not None and c.checks[2].value > 1.0]
    assert behind and not behind[0].checks[2].passed
    assert behind[0].checks[2].name == "recess"


def test_a_plain_wall_has_no_door_and_says_why() -> None:
    d = _run(door="none").decision
    assert not d.closed_door
    assert d.reason.startswith("no closed door")
    assert all(not c.is_door for c in d.candidates)


def test_a_niche_of_another_size_fails_rule_four() -> None:
    d = _run(width=0.5, height=0.8, distance=2.5).decision
    assert not d.closed_door
    best = d.candidates[0]
    assert [c.passed for c in best.checks[:3]] == [True, True, True]
    assert not best.checks[3].passed and best.checks[3].name == "width"


def test_moving_a_threshold_past_the_measured_value_flips_the_verdict() -> None:
    res = _run()
    width = res.decision.doors[0].checks[3].value
    assert width is not None
    p = Params().replace("rules.door_width_m", 1.6).replace("rules.width_tol_m", 0.2)
    flipped = _run(params=p).decision
    assert not flipped.closed_door
    fail = flipped.candidates[0].first_failure()
    assert fail is not None and fail.name == "width" and fail.margin is not None and fail.margin < 0


def test_checks_are_consistent() -> None:
    for door in ("closed", "open", "none"):
        for c in _run(door=door).decision.candidates:
            assert [k.rule for k in c.checks] == [1, 2, 3, 4, 4, 4, 4]
            for k in c.checks:
                if k.margin is not None and math.isfinite(k.margin):
                    assert (k.margin >= 0) == k.passed
                js = k.to_json()
                assert set(js) >= {"rule", "name", "value", "threshold", "passed", "margin"}


def test_a_wrong_heading_is_refined_away_but_breaks_rule_one_without_refinement() -> None:
    xy = robot_at(2.5, 90.0)
    pts = render(wall_with_door(), xy, 0.0, noise_m=0.004)
    scan = make_scan(pts, heading_deg=15.0, heading_source="sidecar")
    assert not detect(scan, Params().replace("align.refine_heading", False)).decision.closed_door
    assert detect(scan, Params().replace("align.max_refine_deg", 20.0)).decision.closed_door


def test_wall_extensions_keep_only_free_points_on_each_wall_plane() -> None:
    from rbcdd.planes import Plane
    from rbcdd.rules import wall_extensions

    wall = Plane(0, 0, np.array([-1.0, 0.0, 0.0]), 2.0, np.array([2.0, 0.0, 0.0]), 500, 0.004, 0.01)
    rng = np.random.default_rng(3)
    on = np.column_stack([2.0 + rng.normal(0, 0.005, 60), rng.uniform(1, 3, 60), np.zeros(60)])
    off = np.column_stack([2.15 + rng.normal(0, 0.005, 40), rng.uniform(1, 3, 40), np.zeros(40)])
    got = wall_extensions(np.vstack([on, off]), [wall])[0]
    # the band is max(2.5 x 0.01 m, 2 cm) = 2.5 cm about the plane: all of `on`, none of `off`
    assert len(got) == 60
    assert np.all(np.abs(got[:, 0] - 2.0) < 0.025)


def _far_wall_unsegmented(res: PipelineResult, robot_y: float) -> PipelineResult:
    """The pipeline re-run from ``segment`` after scrambling the normals of the far jamb, the
    wall beyond it (wall-frame y < -0.44) and the wall above the door, as a grazing view with
    the head out of sight leaves them: they give no plane, and the near wall's plane ends at
    the door."""
    import dataclasses

    from rbcdd.extents import measure_extents
    from rbcdd.planes import fit_planes
    from rbcdd.rules import decide
    from rbcdd.segment import segment_planes

    nr = res.normals
    # segmentation's facing layers would give that stretch a plane of its own: here the rules'
    # own evidence is under test
    p = Params().replace("segment.facing_layers", False)
    wall_x = min(w.offset for w in res.planes.planes if abs(w.normal[0]) > 0.99)
    x = nr.points[..., 0]
    far = (x > wall_x - 0.03) & (x < wall_x + 0.16) & (nr.points[..., 1] + robot_y < -0.44)
    far |= (np.abs(x - wall_x) < 0.03) & (nr.points[..., 2] > 0.98)  # the wall above the door
    scrambled = nr.normals.copy()
    noise = np.random.default_rng(0).normal(size=(int(far.sum()), 3))
    scrambled[far] = noise / np.linalg.norm(noise, axis=1, keepdims=True)
    nr = dataclasses.replace(nr, normals=scrambled.astype(np.float32))
    seg = segment_planes(nr, p.segment)
    planes = fit_planes(nr, seg, p.planes)
    ext = measure_extents(nr, planes, p.extents)
    decision = decide(nr, planes, ext, p.rules)
    return dataclasses.replace(
        res, normals=nr, segments=seg, planes=planes, extents=ext, decision=decision
    )


def test_the_wall_beyond_the_door_supports_it_in_one_plane_when_unsegmented(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from rbcdd.rules import compose as rules_compose
    from rbcdd.rules import support as rules_support

    xy = robot_at(3.0, 20.0)
    base = _run(distance=3.0, angle=20.0, recess=0.15)
    res = _far_wall_unsegmented(base, xy[1])
    d = res.decision
    assert d.closed_door, d.reason
    door = d.doors[0]
    # both sides are borne by the near wall's plane: beyond the door only by its returns
    assert door.wall_left == door.wall_right
    # without those returns (and without the far jamb's reveal, whose returns are still there
    # and would bear that side on their own) the far side has no support: the scan is missed
    monkeypatch.setattr(rules_compose, "wall_extensions", lambda free, walls: {})
    by_reveal = _far_wall_unsegmented(base, xy[1]).decision
    assert by_reveal.closed_door
    assert "the jamb's reveal" in by_reveal.doors[0].checks[1].detail
    monkeypatch.setattr(rules_support, "reveal_in", lambda zone, e, sign, params: None)
    missed = _far_wall_unsegmented(base, xy[1]).decision
    assert not missed.closed_door
    assert "between_walls" in missed.reason


def test_a_recess_above_a_sill_seen_from_below_is_not_a_door() -> None:
    from scenes import Rect

    # an opening 0.8 m wide from 0.9 m up (its top out of view), 0.25 m deep: seen from a
    # sensor 0.6 m high the sill's edge hides the bottom of the back, so the bottom edge is
    # not seen; the wall face hiding it says the wall runs on below, unlike at a door's foot
    w2, sill, deep, top = 0.4, 0.9, 0.25, 3.0
    rects = [
        Rect(2, 0.0, (-2.0, -3.0), (8.0, 3.0)),  # floor
        Rect(0, 0.0, (w2, 0.0), (3.0, top)),  # wall left of the opening
        Rect(0, 0.0, (-3.0, 0.0), (-w2, top)),  # wall right of it
        Rect(0, 0.0, (-w2, 0.0), (w2, sill)),  # wall below the sill
        Rect(2, sill, (0.0, -w2), (deep, w2)),  # the sill
        Rect(1, w2, (0.0, sill), (deep, top)),  # jambs
        Rect(1, -w2, (0.0, sill), (deep, top)),
        Rect(0, deep, (-w2, sill), (w2, top)),  # the back
    ]
    xy = robot_at(3.0, 90.0)
    psi = heading_towards(xy)
    pts = render(rects, xy, psi, sensor_height=0.6, noise_m=0.004)
    d = detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision
    assert not d.closed_door
    back = [c for c in d.candidates if c.checks[2].passed]  # the back: 0.25 m behind the wall
    assert back
    on_floor = next(k for k in back[0].checks if k.name == "on_floor")
    assert not on_floor.passed and "wall face" in on_floor.detail
    assert on_floor.value == pytest.approx(sill, abs=0.1)


def test_the_floor_height_is_taken_under_the_door_not_under_the_sensor() -> None:
    from rbcdd.extents import Extent
    from rbcdd.planes import Plane
    from rbcdd.rules.geometry import _floor_under

    # a floor fitted 5 degrees off level, 1 m below the sensor at the origin
    a = math.radians(5.0)
    n = np.array([-math.sin(a), 0.0, math.cos(a)])
    floor = Plane(0, 0, n, 1.0 * math.cos(a), np.zeros(3), 500, 0.002, 0.01)
    door = Extent(0, "hull_rect", np.array([3.0, 0.5, 0.0]), np.eye(3), np.array([0.9, 2.0, 0.02]))
    # the plane z = -1 + x tan(5°): 26 cm higher 3 m ahead than at the sensor
    assert _floor_under(floor, door) == pytest.approx(-1.0 + 3.0 * math.tan(a), abs=1e-9)
    assert _floor_under(None, door) is None


def _grazing_door() -> PipelineResult:
    """A closed door 0.81 m wide whose leaf is 0.18 m behind the wall face, seen 20 degrees
    off the wall line 2.4 m away: the near jamb hides about two thirds of the leaf."""
    from rbcdd import synth

    spec = synth.SceneSpec(
        state="closed", door_width_m=0.81, recess_m=0.18, wall_thickness_m=0.25, casing=False
    )
    pose = synth.SensorPose(x=-0.6, y=2.3, z=0.92, heading_deg=-70.3)
    pts = synth.render(synth.build_scene(spec), synth.Camera(), pose, synth.NoiseModel(), 0)
    return detect(make_scan(pts, heading_deg=-70.3, heading_source="cli"))


def test_a_leaf_mostly_hidden_by_the_jamb_is_asked_only_for_what_can_be_seen(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from rbcdd.rules import checks as rules_checks

    d = _grazing_door().decision
    assert d.closed_door, d.reason
    width = next(k for k in d.doors[0].checks if k.name == "width")
    # less than half the narrowest door (0.35 m) is in view, the rest behind the wall's edge
    assert width.passed and width.value is not None and width.value < 0.3
    assert "clipped" in width.detail
    # an occluder that is not the wall's edge (here: none is taken to be) hides nothing that
    # must be excused, and the same strip is too little to size a door
    monkeypatch.setattr(rules_checks, "_is_wall_face", lambda occ, recess, params: False)
    missed = _grazing_door().decision
    assert not missed.closed_door
    assert "less than 0.35 m seen" in missed.reason


def _redecide(res: PipelineResult, extent: Extent) -> Candidate:
    """The candidate of ``extent``'s plane when the rules run again on ``res`` with that box in
    place of the plane's own."""
    from rbcdd.extents import ExtentsResult
    from rbcdd.rules import decide

    boxes = tuple(extent if x.plane_id == extent.plane_id else x for x in res.extents.extents)
    ext = ExtentsResult(boxes, res.extents.method)
    d = decide(res.normals, res.planes, ext, Params().rules)
    return next(c for c in d.candidates if c.plane_id == extent.plane_id)


def test_a_strip_cut_on_both_sides_is_not_excused_what_a_jamb_hides() -> None:
    import dataclasses

    res = _grazing_door()
    door = res.decision.doors[0]
    e = res.extents.extents[door.plane_id]
    cut = [side for side in ("left", "right") if e.clipped[side]]
    assert len(cut) == 1  # the far edge, where the jamb stands, is in view
    # the same strip with its far edge cut as well (as the face of a leaf swung open, seen
    # along the wall, is): nothing seen bounds it, so the hidden strip is not excused
    far = "left" if cut == ["right"] else "right"
    both = dataclasses.replace(
        e,
        clipped={**e.clipped, far: True},
        clip_reason={**e.clip_reason, far: "occluded"},
    )
    width = _redecide(res, both).checks[3]
    assert width.name == "width" and not width.passed
    assert "less than 0.35 m seen" in width.detail


def test_the_seen_share_excuses_what_must_be_hidden_down_to_a_floor() -> None:
    from rbcdd.rules.checks import _interval_check
    from rbcdd.rules.geometry import _MIN_SEEN_M

    # band 0.7-1.1 m; half of 0.7 m must be seen, less what a jamb must hide
    assert not _interval_check(4, "width", 0.3, 0.9, 0.9, 0.2, 0.5).passed
    assert _interval_check(4, "width", 0.3, 0.9, 0.9, 0.2, 0.5, hidden=0.2).passed
    assert not _interval_check(4, "width", 0.24, 0.9, 0.9, 0.2, 0.5, hidden=0.2).passed
    # however much is hidden, a strip narrower than the floor is a sliver
    assert not _interval_check(4, "width", _MIN_SEEN_M - 0.01, 0.9, 0.9, 0.2, 0.5, 0.7).passed
    assert _interval_check(4, "width", _MIN_SEEN_M + 0.01, 0.9, 0.9, 0.2, 0.5, 0.7).passed


def test_only_an_occluder_at_the_wall_faces_depth_is_the_walls_edge() -> None:
    from rbcdd.rules.geometry import _is_wall_face

    p = Params().rules
    assert _is_wall_face(0.15, 0.15, p)
    assert _is_wall_face(0.19, 0.15, p)  # a casing proud of the face
    assert not _is_wall_face(0.03, 0.15, p)  # something just in front of the leaf
    assert not _is_wall_face(math.nan, 0.15, p)
    assert not _is_wall_face(0.5, 0.5, p)  # deeper than a frame


def _door_box() -> Extent:
    from rbcdd.extents import Extent

    # a leaf 0.9 m x 2 m at x = 2, facing the sensor at the origin: width along +y, height +z
    axes = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return Extent(0, "hull_rect", np.array([2.0, 0.0, 0.0]), axes, np.array([0.9, 2.0, 0.02]))


def _grid(x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]) -> np.ndarray:
    g = np.meshgrid(np.linspace(*x, 16), np.linspace(*y, 8), np.linspace(*z, 60))
    return np.column_stack([v.ravel() for v in g])


def test_a_jamb_reveal_is_found_in_the_returns_beside_the_edge() -> None:
    from rbcdd.rules import jamb_reveal

    p = Params().rules
    e = _door_box()
    # the reveal: a face at y = 0.47 (0.02 m beyond the left edge) running from the leaf to
    # the wall face 0.15 m in front of it, over the door's height
    reveal = _grid((1.85, 1.995), (0.465, 0.475), (-0.95, 0.95))
    found = jamb_reveal(reveal, e, 1, p)
    assert found is not None
    front, gap, span = found
    assert front == pytest.approx(0.15, abs=0.01)
    assert gap == pytest.approx(0.02, abs=0.01)
    assert span == pytest.approx(1.9 * 0.9, abs=0.1)  # the 5th to 95th percentile of heights
    assert jamb_reveal(reveal, e, -1, p) is None  # nothing beside the right edge
    # a surface parallel to the leaf in front of it (a wall face, furniture) is no reveal
    assert jamb_reveal(_grid((1.845, 1.855), (0.46, 0.8), (-0.95, 0.95)), e, 1, p) is None
    # nor are returns within the leaf's own noise of it
    assert jamb_reveal(_grid((1.985, 1.995), (0.46, 0.48), (-0.95, 0.95)), e, 1, p) is None
    # nor a face that stops short of the leaf (a gap in its depths)
    short = reveal[reveal[:, 0] < 1.9]
    assert jamb_reveal(np.vstack([short, reveal[reveal[:, 0] > 1.98]]), e, 1, p) is None


def test_the_floor_is_the_lowest_horizontal_plane_not_the_largest() -> None:
    from scenes import Rect

    # a table top 0.75 m high, between the robot and the wall right of the door, seen from
    # 1.2 m: near and wide in the image, it holds more returns than the floor beyond it
    rects = [*wall_with_door(recess=0.12), Rect(2, 0.75, (-3.0, -2.5), (-1.0, -0.3))]
    xy = robot_at(3.4, 90.0)
    psi = heading_towards(xy)
    pts = render(rects, xy, psi, sensor_height=1.2, noise_m=0.004)
    res = detect(make_scan(pts, heading_deg=psi, heading_source="cli"))
    tops = sorted(
        (p for p in res.planes.planes if abs(p.normal[2]) > 0.99), key=lambda p: p.n_points
    )
    assert len(tops) == 2 and tops[-1].centroid[2] > tops[0].centroid[2]  # the table is larger
    d = res.decision
    assert d.closed_door, d.reason
    on_floor = next(k for k in d.doors[0].checks if k.name == "on_floor")
    assert on_floor.value is not None and abs(on_floor.value) < 0.05
    assert d.roles[tops[0].id] == "floor" and d.roles[tops[-1].id] == "rejected"  # the table


def _bookcase(with_wall_beside: bool = True) -> list[Rect]:
    """An open-fronted bookcase 0.9 m x 2.0 m, 0.35 m deep, against a plain wall (face x = 0):
    its back panel (x = -0.02) is framed by its sides as a leaf by its jambs, 0.33 m deep."""
    rects = [Rect(2, 0.0, (-4.0, -3.0), (8.0, 3.0))]  # floor
    if with_wall_beside:
        rects.append(Rect(0, 0.0, (-3.0, 0.0), (3.0, 2.6)))
    rects += [
        Rect(0, -0.02, (-0.45, 0.0), (0.45, 2.0)),  # back panel
        Rect(1, 0.45, (-0.35, 0.0), (-0.02, 2.0)),  # left side: x, z ranges
        Rect(1, -0.45, (-0.35, 0.0), (-0.02, 2.0)),  # right side
        Rect(2, 2.0, (-0.35, -0.45), (-0.02, 0.45)),  # top board
    ]
    return rects


def test_a_bookcase_against_a_wall_stands_in_front_of_it_and_is_no_door() -> None:
    xy = robot_at(2.5, 90.0)
    psi = heading_towards(xy)
    pts = render(_bookcase(), xy, psi, noise_m=0.004)
    d = detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision
    assert not d.closed_door
    back = next(c for c in d.candidates if c.width_m == pytest.approx(0.9, abs=0.1))
    recess = back.checks[2]
    assert recess.name == "recess" and not recess.passed
    assert "behind it" in recess.detail
    # the same box set into the wall (its sides are the wall's edges) is a door's shape
    inset = [r for r in _bookcase(with_wall_beside=False)] + [
        Rect(0, -0.35, (0.45, 0.0), (3.0, 2.6)),
        Rect(0, -0.35, (-3.0, 0.0), (-0.45, 2.6)),
        Rect(0, -0.35, (-0.45, 2.0), (0.45, 2.6)),
    ]
    pts = render(inset, xy, psi, noise_m=0.004)
    d2 = detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision
    assert d2.closed_door


def _cabinet(y0: float, y1: float, depth: float, height: float) -> list[Rect]:
    """A closed cabinet standing against the wall face (x = 0)."""
    return [
        Rect(0, -depth, (y0, 0.0), (y1, height)),  # front
        Rect(1, y0, (-depth, 0.0), (0.0, height)),  # sides: x, z ranges
        Rect(1, y1, (-depth, 0.0), (0.0, height)),
        Rect(2, height, (-depth, y0), (0.0, y1)),  # top
    ]


def _beside_cabinet(
    distance: float,
    angle: float,
    recess: float,
    cabinet: tuple[float, float, float, float],
    door: str = "closed",
) -> Decision:
    """The decision on a door (``recess`` deep) with ``_cabinet(*cabinet)`` beside it, seen
    from ``distance`` and ``angle``."""
    xy = robot_at(distance, angle)
    psi = heading_towards(xy)
    rects = wall_with_door(recess=recess, door=door) + _cabinet(*cabinet)
    pts = render(rects, xy, psi, noise_m=0.004)
    return detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision


def test_a_cabinet_beside_the_door_hides_that_sides_frame_and_the_other_side_measures_it() -> None:
    # seen from the cabinet's side, its inner face hides the leaf's left edge, the jamb and the
    # wall there: the nearest "wall" on the left is the cabinet's front, 0.6 m in front
    d = _beside_cabinet(2.1, 55.0, 0.1, (0.6, 1.1, 0.5, 2.3))
    assert d.closed_door, d.reason
    recess = d.doors[0].checks[2]
    assert recess.value == pytest.approx(0.1, abs=0.02)
    assert "left edge hidden by something" in recess.detail
    # the other side still has to show a frame's depth: through an open door it shows none
    assert not _beside_cabinet(2.1, 55.0, 0.1, (0.6, 1.1, 0.5, 2.3), door="open").closed_door


def test_no_reveal_is_looked_for_beyond_an_edge_the_image_border_cuts(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import dataclasses

    from rbcdd.rules import compose as rules_compose

    xy = robot_at(3.0, 20.0)
    base = _run(distance=3.0, angle=20.0, recess=0.15)
    monkeypatch.setattr(rules_compose, "wall_extensions", lambda free, walls: {})
    res = _far_wall_unsegmented(base, xy[1])
    door = res.decision.doors[0]
    detail = door.checks[1].detail
    side = "left" if "left (the jamb's reveal)" in detail else "right"
    assert f"{side} (the jamb's reveal)" in detail
    # the same plane with the image ending at that edge: nothing beyond it is in view
    e = res.extents.extents[door.plane_id]
    cut = dataclasses.replace(
        e, clipped={**e.clipped, side: True}, clip_reason={**e.clip_reason, side: "border"}
    )
    assert "reveal" not in _redecide(res, cut).checks[1].detail


def test_a_top_edge_lost_in_missing_returns_is_bounded_by_the_wall_above_it() -> None:
    import dataclasses

    # a recess 0.9 m wide and 1.0 m tall, 0.9 m up, 0.25 m deep, in a wall (face x = 0)
    rects = [
        Rect(2, 0.0, (-4.0, -3.0), (8.0, 3.0)),  # floor
        Rect(0, 0.0, (0.45, 0.0), (3.0, 2.6)),  # wall left of it
        Rect(0, 0.0, (-3.0, 0.0), (-0.45, 2.6)),  # right of it
        Rect(0, 0.0, (-0.45, 0.0), (0.45, 0.9)),  # below it
        Rect(0, 0.0, (-0.45, 1.9), (0.45, 2.6)),  # above it
        Rect(0, 0.25, (-0.45, 0.9), (0.45, 1.9)),  # its back
        Rect(1, 0.45, (0.0, 0.9), (0.25, 1.9)),  # its sides: x, z ranges
        Rect(1, -0.45, (0.0, 0.9), (0.25, 1.9)),
        Rect(2, 0.9, (0.0, -0.45), (0.25, 0.45)),  # sill
        Rect(2, 1.9, (0.0, -0.45), (0.25, 0.45)),  # head
    ]
    xy = robot_at(2.5, 90.0)
    psi = heading_towards(xy)
    res = detect(
        make_scan(render(rects, xy, psi, noise_m=0.004), heading_deg=psi, heading_source="cli")
    )
    back = next(
        c for c in res.decision.candidates if c.checks[2].value == pytest.approx(0.25, abs=0.03)
    )
    e = res.extents.extents[back.plane_id]

    def height_with_top(reason: str) -> tuple[float, float]:
        # its top edge cut by missing returns (the head's face seen at grazing incidence gives
        # none), or by the image border
        cut = dataclasses.replace(
            e, clipped={**e.clipped, "top": True}, clip_reason={**e.clip_reason, "top": reason}
        )
        return _redecide(res, cut).height_interval

    # seen, the top bounds the height (the sill's edge hides the bottom: the floor bounds that)
    seen_hi = back.height_interval[1]
    assert back.height_interval[0] == pytest.approx(1.0, abs=0.05) and seen_hi < 2.0
    # lost in missing returns, the wall running on just above it still bounds it, give or take
    # the strip the wall's edge can hide
    lo, hi = height_with_top("missing")
    assert lo == back.height_interval[0] and seen_hi < hi < seen_hi + 0.15
    assert height_with_top("border")[1] == math.inf  # beyond the image: nothing to bound it


def test_a_door_with_no_wall_on_one_side_fails_rule_three_too_and_says_which() -> None:
    # the wall left of the opening, the header above it and the left jamb taken away: the
    # right wall alone measures a depth, which says nothing of the left side
    rects = [r for i, r in enumerate(wall_with_door()) if i not in (1, 3, 4)]
    xy = robot_at(2.5, 90.0)
    psi = heading_towards(xy)
    pts = render(rects, xy, psi, noise_m=0.004)
    d = detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision
    assert not d.closed_door
    leaf = next(c for c in d.candidates if c.checks[2].value is not None)
    rule2, rule3 = leaf.checks[1], leaf.checks[2]
    assert not rule2.passed and "left" in rule2.detail
    assert rule3.value == pytest.approx(0.1, abs=0.02)
    assert not rule3.passed and rule3.margin is not None and rule3.margin < 0
    assert "nothing on the left" in rule3.detail


def test_rule_one_says_how_far_the_normal_is_from_the_x_axis() -> None:
    d = _run(distance=2.0, angle=60.0).decision
    door = d.doors[0]
    ang = door.checks[0].value
    assert ang is not None and f"{ang:.1f}°" in door.checks[0].detail
    assert "within 10°" in door.checks[0].detail
    tilted = next(c for c in d.candidates if not c.checks[0].passed)  # a jamb seen face-on
    assert "over 10°" in tilted.checks[0].detail


def test_no_depth_is_measured_from_a_wall_across_the_plane() -> None:
    # seen from 30°, the far jamb gives a plane across the wall: a depth along its normal to
    # a wall that runs along it would be a division by the cosine between them (9.4 m)
    d = _run(distance=1.6, angle=30.0).decision
    across = [c for c in d.candidates if not c.checks[0].passed and c.checks[0].value > 45.0]
    assert across
    for c in across:
        assert c.checks[2].value is None or abs(c.checks[2].value) < 1.0


def test_a_size_says_when_it_is_estimated_and_within_what() -> None:
    c = _run().decision.doors[0]
    measured = dataclasses.replace(c, width_interval=(0.92, 0.92), height_interval=(2.0, 2.0))
    assert measured.size_text() == f"{c.width_m:.2f} m x {c.height_m:.2f} m"
    clipped = dataclasses.replace(c, width_interval=(0.86, 1.22), height_interval=(1.56, math.inf))
    assert clipped.size_text().endswith("(estimated: width in 0.86-1.22 m, height 1.56 m or more)")
    assert clipped.size_text(brief=True).endswith(" m (estimated)")
    assert measured.size_text(brief=True) == measured.size_text()


def test_a_table_top_is_not_the_floor_when_the_floor_is_out_of_view() -> None:
    # the floor all but out of view (a narrow field, a sensor looking up): a strip 3 cm deep
    # at the wall's foot, too little for a plane, so the one horizontal plane below the sensor
    # is a table top 0.6 m high beside the door, with the wall and the leaf seen below it
    rects = [
        *wall_with_door()[1:],
        Rect(2, 0.0, (-0.03, -3.0), (0.3, 3.0)),
        Rect(2, 0.6, (-1.6, 0.6), (-0.9, 1.6)),
    ]
    xy = robot_at(2.5, 90.0)
    psi = heading_towards(xy)
    pts = render(rects, xy, psi, noise_m=0.004)
    res = detect(make_scan(pts, heading_deg=psi, heading_source="cli"))
    tops = [p for p in res.planes.planes if abs(p.normal[2]) > 0.99]
    assert len(tops) == 1 and tops[0].centroid[2] == pytest.approx(-0.4, abs=0.02)
    d = res.decision
    assert d.closed_door, d.reason  # the leaf's foot was measured 0.6 m below the table
    on_floor = next(k for k in d.doors[0].checks if k.name == "on_floor")
    assert on_floor.value is None
    assert on_floor.detail == (
        "no floor in view (the lowest horizontal plane, 0.60 m above the plane's foot, is not "
        "the floor under it)"
    )


def test_a_hatch_above_the_floor_is_no_door_with_a_pit_in_front() -> None:
    # a door-sized panel recessed 0.1 m in its wall, its foot 0.45 m above the floor, and a
    # stairwell 0.6 m deep in the floor to its right: returns seen well below the floor there
    # say nothing about the floor under the panel, which still fails on_floor as a sill
    w2, foot, top, rec = 0.45, 0.45, 2.45, 0.1
    rects = [
        Rect(0, 0.0, (w2, 0.0), (3.0, 2.8)),
        Rect(0, 0.0, (-3.0, 0.0), (-w2, 2.8)),
        Rect(0, 0.0, (-w2, top), (w2, 2.8)),
        Rect(0, 0.0, (-w2, 0.0), (w2, foot)),
        Rect(1, w2, (0.0, foot), (rec, top)),
        Rect(1, -w2, (0.0, foot), (rec, top)),
        Rect(2, top, (0.0, -w2), (rec, w2)),
        Rect(2, foot, (0.0, -w2), (rec, w2)),
        Rect(0, rec, (-w2, foot), (w2, top)),  # the panel
        Rect(2, 0.0, (-6.0, -0.3), (0.0, 3.0)),  # the floor
        Rect(2, -0.6, (-6.0, -3.0), (0.0, -0.3)),  # the stairwell's floor
        Rect(1, -0.3, (-6.0, -0.6), (0.0, 0.0)),  # its side
        Rect(0, 0.0, (-3.0, -0.6), (-0.3, 0.0)),  # the wall going down into it
    ]
    for angle in (70.0, 90.0, 110.0):
        xy = robot_at(3.0, angle)
        psi = heading_towards(xy)
        pts = render(rects, xy, psi, noise_m=0.003)
        d = detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision
        assert not d.closed_door
        assert "on_floor" in d.reason and "+0.4" in d.reason, d.reason


def test_a_side_a_cabinet_screens_along_the_whole_edge_asks_no_support_of_it() -> None:
    # a cabinet 0.45 m deep, 5 cm beyond the door's left edge, seen from its side: it hides
    # the wall and the jamb on the left along the leaf's whole height, so only a sliver of
    # wall shows there; the right side bears the door
    d = _beside_cabinet(3.0, 55.0, 0.08, (0.5, 1.3, 0.45, 2.0))
    assert d.closed_door, d.reason
    support, recess = d.doors[0].checks[1], d.doors[0].checks[2]
    assert support.passed and support.value is not None and support.value > 1.0
    assert "the left side hidden by something 0.5" in support.detail
    assert recess.passed and recess.value == pytest.approx(0.08, abs=0.02)
    # the right side must still be a door's: through an open door it is not
    assert not _beside_cabinet(3.0, 55.0, 0.08, (0.5, 1.3, 0.45, 2.0), door="open").closed_door
    # a cabinet less deep than a frame can be is a frame's own edge, and screens nothing
    d = _beside_cabinet(3.0, 55.0, 0.08, (0.5, 1.3, 0.2, 2.0))
    assert all("hidden by something" not in c.checks[1].detail for c in d.candidates)
