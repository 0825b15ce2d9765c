"""Tests of the rules in field conditions: a recess whose top and bottom the wall face hides,
with the floor out of view, seen from low and ordinary sensor heights."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import Rect, heading_towards, render, robot_at, wall_with_door

from rbcdd import synth
from rbcdd.io import make_scan
from rbcdd.pipeline import detect
from rbcdd.rules import Candidate, Decision


def _shelf(
    width: float = 0.9, height: float = 1.2, bottom: float = 0.4, depth: float = 0.3
) -> list[Rect]:
    """A shelf recess in a wall (face at x = 0), no floor in the scene: nothing below the
    wall face tells where the floor is."""
    w2, top = width / 2, bottom + height
    return [
        Rect(0, 0.0, (w2, 0.0), (3.0, 2.6)),  # wall left of the recess
        Rect(0, 0.0, (-3.0, 0.0), (-w2, 2.6)),  # wall right of it
        Rect(0, 0.0, (-w2, top), (w2, 2.6)),  # above it
        Rect(0, 0.0, (-w2, 0.0), (w2, bottom)),  # below it
        Rect(1, w2, (0.0, bottom), (depth, top)),  # its sides: x, z ranges
        Rect(1, -w2, (0.0, bottom), (depth, top)),
        Rect(2, top, (0.0, -w2), (depth, w2)),  # its head and sill: x, y ranges
        Rect(2, bottom, (0.0, -w2), (depth, w2)),
        Rect(0, depth, (-w2, bottom), (w2, top)),  # its back
    ]


def _decide(
    rects: list[Rect], angle: float, sensor_height: float, distance: float = 2.0
) -> Decision:
    xy = robot_at(distance, angle)
    psi = heading_towards(xy)
    pts = render(rects, xy, psi, sensor_height=sensor_height, noise_m=0.003)
    return detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision


def _decide_simulated(
    spec: synth.SceneSpec,
    distance: float,
    angle: float,
    seed: int,
    sensor_height: float = 0.9,
    pitch: float = 0.0,
) -> Decision:
    """The decision on a scene of the simulator's seen by its Kinect from ``distance`` m and
    ``angle`` degrees round the door, ``sensor_height`` m up, facing it, pitched ``pitch``
    degrees down."""
    x, y = synth.robot_xy(distance, angle)
    psi = float(np.degrees(np.arctan2(-y, -x)))
    pose = synth.SensorPose(x=x, y=y, z=sensor_height, heading_deg=psi, pitch_deg=pitch)
    renderer = synth.Renderer(synth.build_scene(spec))
    pts = renderer.render(synth.Camera(), pose, synth.NoiseModel(), seed)
    return detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision


def _niche(
    width: float, height: float, bottom: float, depth: float, wall: float
) -> synth.SceneSpec:
    """The simulator's niche ``width`` x ``height`` m, ``bottom`` m up, ``depth`` m deep, in a
    wall ``wall`` m thick."""
    return synth.SceneSpec(
        state="niche",
        niche_width_m=width,
        niche_height_m=height,
        niche_bottom_m=bottom,
        niche_depth_m=depth,
        wall_thickness_m=wall,
    )


def _framed(d: Decision) -> Candidate:
    """The first candidate whose recess and width checks pass: the recess's back, whose other
    rule-4 checks the tests read."""
    return next(c for c in d.candidates if c.checks[2].passed and c.checks[3].passed)


@pytest.mark.parametrize("angle", [90.0, 70.0])
def test_a_shelf_recess_with_the_wall_face_below_it_and_no_floor_in_view_is_not_a_door(
    angle: float,
) -> None:
    # from 0.3 m up the recess's top is out of the image and its bottom behind the wall face:
    # the face running on 0.4 m below the opening says it starts at least that high
    d = _decide(_shelf(), angle, 0.3)
    assert not d.closed_door, d.reason
    back = _framed(d)
    on_floor = next(k for k in back.checks if k.name == "on_floor")
    assert not on_floor.passed
    assert "the wall face runs on" in on_floor.detail and "floor (not in view)" in on_floor.detail
    assert on_floor.value == pytest.approx(0.4, abs=0.08)


def test_a_sill_bounds_the_height_without_a_floor() -> None:
    from rbcdd.extents import Extent
    from rbcdd.rules.checks import _hidden_beyond

    axes = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]).T  # width, height, normal
    e = Extent(
        0, "hull_rect", np.array([2.3, 0.0, 0.8]), axes, np.array([0.9, 1.0, 0.01]),
        clipped={"top": False, "bottom": True, "left": False, "right": False},
        clip_reason={"bottom": "occluded"},
        occluder_depth={"bottom": 0.3},
    )  # fmt: skip
    from rbcdd.params import RuleParams

    # seen from below, a sill (the wall face at the frame depth) hides only its strip (the
    # depth times the tangent of the view angle); furniture in front bounds nothing
    strip = _hidden_beyond(e, "bottom", [], 0.3, RuleParams())
    assert strip == pytest.approx(0.3 * 0.3 / 2.3, rel=0.05)
    assert _hidden_beyond(e, "bottom", [], None, RuleParams()) == float("inf")
    # seen from above, the sill's edge hides nothing of the back below it
    import dataclasses

    lower = dataclasses.replace(e, center=np.array([2.3, 0.0, -0.8]))
    assert _hidden_beyond(lower, "bottom", [], 0.3, RuleParams()) == 0.0


def test_a_door_seen_from_a_low_sensor_without_the_floor_is_still_a_door() -> None:
    rects = [r for r in wall_with_door(recess=0.12) if not (r.axis == 2 and r.value == 0.0)]
    for angle in (90.0, 65.0):
        d = _decide(rects, angle, 0.35, distance=2.5)
        assert d.closed_door, d.reason


def test_a_door_five_metres_away_is_told_from_its_wall() -> None:
    # at 4.6 m the depth noise (4 cm, the wall plane's inlier distance 10 cm) is as deep as
    # the frame (8 cm): grow-back keeps the wall from taking the leaf back
    xy = robot_at(4.6, 75.0)
    psi = heading_towards(xy)
    sigma = 0.0012 + 0.0019 * (4.6 - 0.4) ** 2  # a Kinect's axial noise there
    pts = render(wall_with_door(recess=0.08), xy, psi, noise_m=sigma, rng=3)
    scan = make_scan(pts, heading_deg=psi, heading_source="cli")
    d = detect(scan).decision
    assert d.closed_door, d.reason
    assert d.doors[0].width_m == pytest.approx(0.9, abs=0.08)


@pytest.mark.parametrize(("distance", "angle"), [(4.8, 90.0), (4.9, 120.0), (4.5, 80.0)])
def test_a_cased_door_near_five_metres_is_found_through_the_kinects_depth_steps(
    distance: float, angle: float
) -> None:
    # the simulator's Kinect: 4 cm noise and 6-7 cm depth steps against a 7 cm frame and a
    # casing 2 cm proud; the leaf is told from its wall and boxed without the casing's strips
    spec = synth.SceneSpec(casing=True, casing_width_m=0.07, recess_m=0.07, wall_thickness_m=0.2)
    d = _decide_simulated(spec, distance, angle, 5)
    assert d.closed_door, d.reason
    assert d.doors[0].width_m == pytest.approx(0.9, abs=0.1)


@pytest.mark.parametrize("distance", [2.5, 3.0])
def test_a_shelf_recess_whose_head_and_sill_both_hide_its_edges_is_bounded_by_them(
    distance: float,
) -> None:
    # from 0.35 m up the sill hides the bottom of the recess's back and the head its top: the
    # wall face seen above and below bounds it (before, its height was "1.2 m or more")
    d = _decide(_shelf(), 90.0, 0.35, distance)
    assert not d.closed_door, d.reason
    back = _framed(d)
    height = next(k for k in back.checks if k.name == "height")
    assert not height.passed and back.height_interval[1] < 1.3


def test_a_door_too_shallow_for_its_range_says_so_rather_than_guess() -> None:
    # 2 cm behind its wall at 4.8 m, under the 4 cm noise there: the candidates say that a
    # door at that range may not be told from its wall
    xy = robot_at(4.8, 90.0)
    psi = heading_towards(xy)
    sigma = 0.0012 + 0.0019 * (4.8 - 0.4) ** 2
    pts = render(wall_with_door(recess=0.02), xy, psi, noise_m=sigma, rng=4)
    d = detect(make_scan(pts, heading_deg=psi, heading_source="cli")).decision
    assert not d.closed_door
    notes = [c.first_failure() for c in d.candidates]
    assert any(k is not None and "may not be told from its wall" in k.detail for k in notes)
    assert "may not be told from its wall" in d.reason
    near = _decide(wall_with_door(recess=0.12), 90.0, 1.0, distance=2.0)
    assert all("told from its wall" not in k.detail for c in near.candidates for k in c.checks)


@pytest.mark.parametrize(("distance", "angle"), [(4.9, 120.0), (4.8, 60.0), (4.6, 90.0)])
def test_a_niche_near_five_metres_is_bounded_by_the_wall_face_below_it(
    distance: float, angle: float
) -> None:
    # a niche 0.9 m square and 14 cm deep, its bottom 1.15 m up, under the simulator's Kinect
    # noise (the wall plane's inlier distance there is 9-11 cm): the face seen running on
    # below it is 1.3-1.5 inlier distances in front of its back, and says it starts 1.1 m or
    # more above the floor, not at it ("0.9 m or more" of height would pass for a door's):
    # either as the face running on below the back's foot, or as the face's edge (a sill)
    # hiding that foot
    d = _decide_simulated(_niche(0.9, 0.9, 1.15, 0.14, 0.2), distance, angle, 1)
    assert not d.closed_door, d.reason
    back = _framed(d)
    on_floor = next(k for k in back.checks if k.name == "on_floor")
    assert not on_floor.passed and on_floor.value > 1.0, on_floor.detail
    assert "the wall face runs on" in on_floor.detail or "(a sill)" in on_floor.detail


@pytest.mark.parametrize(
    ("distance", "angle", "pitch"),
    [(1.9, 90.0, 1.0), (2.0, 90.0, 0.0), (2.0, 75.0, 0.0), (2.1, 90.0, 0.0)],
)
def test_a_niche_seen_from_above_with_its_sill_at_the_image_border_is_not_a_door(
    distance: float, angle: float, pitch: float
) -> None:
    # a niche 0.8 m wide, 0.98 m tall and 17 cm deep, its bottom 0.67 m up, seen from a mast
    # 1.5 m high about 2 m away: the floor is out of view and the image ends at the niche's
    # sill (a strip of returns a few rows deep, or a plane too narrow to fit level) or just
    # below it, where the wall face starts. Either bounds the back's foot: it is a niche
    # about 1 m tall, not "0.98 m or more" of a door's leaf
    spec = _niche(0.8, 0.98, 0.67, 0.17, 0.25)
    d = _decide_simulated(spec, distance, angle, 1, sensor_height=1.5, pitch=pitch)
    assert not d.closed_door, d.reason
    back = _framed(d)
    up = next(k for k in back.checks if k.name == "height")
    assert not up.passed and up.value == pytest.approx(0.98, abs=0.03)
    assert back.height_interval[1] < 1.1
    assert "the wall face below starts" in up.detail or "on a level strip" in up.detail


@pytest.mark.parametrize("distance", [2.0, 3.7])
def test_a_door_seen_from_a_mast_with_its_foot_out_of_view_or_its_floor_in_the_frame_is_a_door(
    distance: float,
) -> None:
    # from 1.5 m up the floor comes into view about 3.8 m out: at 2 m the leaf's foot is cut
    # by the image border, at 3.7 m only a strip of floor inside the frame is seen
    spec = synth.SceneSpec(state="closed", recess_m=0.15, wall_thickness_m=0.22)
    for angle in (90.0, 75.0):
        d = _decide_simulated(spec, distance, angle, 1, sensor_height=1.5)
        assert d.closed_door, d.reason
