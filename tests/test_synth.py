"""Tests of the scan simulator: geometry, frames, the Kinect model, the protocol."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from rbcdd import synth
from rbcdd.errors import ParamError
from rbcdd.synth import (
    BANDS,
    REGIONS,
    Camera,
    NoiseModel,
    Renderer,
    SceneSpec,
    SensorPose,
    Surface,
)
from rbcdd.synth import protocol as synth_protocol

EXACT = NoiseModel(kind="none")
CAM = Camera()


def _rz(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


def _front(d: float, heading: float = 0.0, height: float = 1.0) -> SensorPose:
    """The sensor straight in front of the door centre (angle 90) at distance d."""
    return SensorPose(x=-d, y=0.0, z=height, heading_deg=heading)


@pytest.fixture(scope="module")
def all_samples() -> list[synth.Sample]:
    return synth.protocol_samples(seed=0)


# --------------------------------------------------------------------------------------------
# geometry


def test_scene_has_labelled_floor_ceiling_and_door_parts() -> None:
    mesh = synth.build_scene(
        SceneSpec(casing=True, furniture=(synth.Furniture("table", 1, 2, 0.7, 0.75),))
    )
    labels = set(mesh.face_attributes["semantic"].tolist())
    assert {Surface.FLOOR, Surface.CEILING, Surface.WALL, Surface.LEAF, Surface.JAMB} <= labels
    assert {Surface.CASING, Surface.ROOM, Surface.CLUTTER} <= labels
    assert len(mesh.face_attributes["semantic"]) == len(mesh.faces)
    assert mesh.bounds[0][2] < 0.0 <= mesh.bounds[1][2]


def test_wall_pixel_hits_wall_at_known_depth() -> None:
    spec = SceneSpec(state="closed", recess_m=0.1)
    renderer = Renderer(synth.build_scene(spec))
    points = renderer.render(CAM, _front(2.0), EXACT)
    hits = renderer.cast(CAM, _front(2.0))
    # column 100 looks 0.84 m to the left at 2 m: plain wall beside the door
    assert hits.labels[239, 100] == Surface.WALL
    assert points[239, 100, 0] == pytest.approx(2.0, abs=1e-3)
    assert points[239, 100, 1] == pytest.approx((CAM.cx - 100) / CAM.fx * 2.0, abs=1e-3)


def test_closed_leaf_sits_at_distance_plus_recess() -> None:
    for recess in (0.05, 0.2):
        spec = SceneSpec(state="closed", recess_m=recess, wall_thickness_m=0.3)
        renderer = Renderer(synth.build_scene(spec))
        points = renderer.render(CAM, _front(2.0), EXACT)
        assert renderer.cast(CAM, _front(2.0)).labels[239, 319] == Surface.LEAF
        assert points[239, 319, 0] == pytest.approx(2.0 + recess, abs=1e-3)


def test_leaf_shows_between_the_stops() -> None:
    spec = SceneSpec(state="closed", door_width_m=0.9, stop_width_m=0.015)
    pose = _front(1.8)
    renderer = Renderer(synth.build_scene(spec))
    points = renderer.render(CAM, pose, EXACT)
    row = 240
    leaf = renderer.cast(CAM, pose).labels[row] == Surface.LEAF
    world = pose.body_to_world(points[row, leaf])
    assert np.ptp(world[:, 1]) == pytest.approx(0.9 - 2 * 0.015, abs=0.01)
    side = synth.sample_sidecar(
        synth.Sample(0, spec, pose, CAM, EXACT, 0.0, 0, distance_m=1.8, angle_deg=90.0)
    )
    assert side["leaf_visible_width_m"] == pytest.approx(0.87)


def test_labelled_render_says_what_each_return_is() -> None:
    spec = SceneSpec(state="closed", door_width_m=0.9, stop_width_m=0.015, recess_m=0.1)
    renderer = Renderer(synth.build_scene(spec))
    pose = _front(1.8)
    points, labels, hits = renderer.render_labelled(CAM, pose, NoiseModel(), 4)
    # the same points as render(), with and without noise
    np.testing.assert_array_equal(points, renderer.render(CAM, pose, NoiseModel(), 4))
    returned = np.isfinite(points[..., 0])
    assert np.all((labels == Surface.NONE) == ~returned)
    assert np.all(np.isnan(hits[~returned]))
    # the exact hits: the leaf's face 0.1 m behind the wall face (x = 0, wall frame)
    leaf = labels == Surface.LEAF
    assert leaf.sum() > 1000
    np.testing.assert_allclose(hits[leaf][:, 0], 0.1, atol=1e-4)
    # seen from the front, the whole leaf between the stops came back
    assert synth.leaf_seen_width(labels, hits) == pytest.approx(0.9 - 2 * 0.015, abs=0.01)


def test_leaf_seen_width_shrinks_seen_along_the_wall() -> None:
    spec = SceneSpec(state="closed", door_width_m=0.9, recess_m=0.15, wall_thickness_m=0.22)
    renderer = Renderer(synth.build_scene(spec))
    no_projector = dataclasses.replace(CAM, projector_y_m=0.0)
    for angle in (90.0, 30.0, 15.0):
        a = math.radians(angle)
        x, y = -2.5 * math.sin(a), -2.5 * math.cos(a)  # from the -y side of the door
        pose = SensorPose(x=x, y=y, z=1.0, heading_deg=math.degrees(math.atan2(-y, -x)))
        _, labels, hits = renderer.render_labelled(no_projector, pose, EXACT)
        seen = synth.leaf_seen_width(labels, hits)
        # the leaf shows between the stops; the ray past the near jamb's front edge (0, -0.45)
        # meets it 0.15 m deeper, hiding the strip before that (0.21 m at 30 degrees, 0.46 m
        # at 15); pixel columns fall about 2 cm apart on a leaf seen at 75 degrees
        near = max(-0.45 + spec.stop_width_m, -0.45 + 0.15 * (-0.45 - y) / -x)
        assert seen == pytest.approx(0.45 - spec.stop_width_m - near, abs=0.03)
        # the same as the returned points put back in the wall frame
        points = renderer.render(no_projector, pose, EXACT)
        world = pose.body_to_world(points[labels == Surface.LEAF])
        assert seen == pytest.approx(np.ptp(world[:, 1]), abs=1e-3)
        # the projector beside the camera shadows a strip beside the same edge too
        _, labels, hits = renderer.render_labelled(CAM, pose, EXACT)
        assert synth.leaf_seen_width(labels, hits) <= seen + 1e-6


def test_simulated_door_sidecars_say_how_much_leaf_came_back(
    all_samples: list[synth.Sample],
) -> None:
    closed = next(s for s in all_samples if s.label == "closed")
    wall = next(s for s in all_samples if s.label == "wall")
    _, side = synth.simulate(closed)
    assert 0.0 < side["leaf_seen_width_m"] <= closed.scene.door_width_m
    assert "leaf_seen_width_m" not in synth.simulate(wall)[1]


def test_door_center_sensor_is_where_the_leaf_is(all_samples: list[synth.Sample]) -> None:
    closed = [s for s in all_samples if s.label == "closed"]
    picked = [s for s in closed if synth.region_of(s.angle_deg) == "60-120"][::97][:6]
    picked += [s for s in closed if synth.region_of(s.angle_deg) == "30-60"][::131][:3]
    for sample in picked:
        sample = dataclasses.replace(sample, noise=EXACT)
        points, side = synth.simulate(sample)
        centre = np.array(side["door_center_sensor"])
        row, col = np.rint(CAM.project(centre)).astype(int)
        assert 0 <= row < CAM.height and 0 <= col < CAM.width
        hits = Renderer(synth.build_scene(sample.scene)).cast(sample.camera, sample.pose)
        assert hits.labels[row, col] == Surface.LEAF
        assert np.linalg.norm(points[row, col] - centre) < 0.015


def test_heading_alignment_makes_the_wall_constant_in_x() -> None:
    spec = SceneSpec(state="closed", wall_length_m=14.0)
    xy = synth.robot_xy(2.5, 60.0)
    pose = SensorPose(x=float(xy[0]), y=float(xy[1]), z=1.1, heading_deg=-25.0)
    renderer = Renderer(synth.build_scene(spec))
    points = renderer.render(CAM, pose, EXACT)
    wall = (renderer.cast(CAM, pose).labels == Surface.WALL) & np.isfinite(points[..., 0])
    assert wall.sum() > 10_000
    body = points[wall].astype(np.float64)
    aligned = body @ _rz(pose.heading_deg).T
    assert np.ptp(aligned[:, 0]) < 2e-3
    assert aligned[:, 0].mean() == pytest.approx(-pose.x, abs=2e-3)  # the wall face is x = 0
    assert np.ptp((body @ _rz(-pose.heading_deg).T)[:, 0]) > 0.5  # the other sign does not
    np.testing.assert_allclose(pose.body_to_world(body)[:, 0], 0.0, atol=2e-3)


def test_pitch_and_roll_map_body_to_world() -> None:
    pose = SensorPose(x=-2.0, y=0.3, z=0.9, heading_deg=10.0, pitch_deg=4.0, roll_deg=-2.0)
    renderer = Renderer(synth.build_scene(SceneSpec(state="wall")))
    points = renderer.render(CAM, pose, EXACT)
    labels = renderer.cast(CAM, pose).labels
    floor = (labels == Surface.FLOOR) & np.isfinite(points[..., 0])
    wall = (labels == Surface.WALL) & np.isfinite(points[..., 0])
    np.testing.assert_allclose(pose.body_to_world(points[floor])[:, 2], 0.0, atol=2e-3)
    np.testing.assert_allclose(pose.body_to_world(points[wall])[:, 0], 0.0, atol=2e-3)
    # positive pitch looks down: the floor fills more of the image than the ceiling
    assert floor.sum() > (labels == Surface.CEILING).sum()


def test_half_open_leaf_is_rotated_by_its_angle() -> None:
    for angle, hinge in ((40.0, "left"), (25.0, "right")):
        spec = SceneSpec(state="half_open", open_angle_deg=angle, hinge_side=hinge)
        pose = _front(2.5)
        renderer = Renderer(synth.build_scene(spec))
        points = renderer.render(CAM, pose, EXACT)
        leaf = (renderer.cast(CAM, pose).labels == Surface.LEAF) & np.isfinite(points[..., 0])
        world = pose.body_to_world(points[leaf])
        for _ in range(2):  # refit on the front face alone (drop the leaf's edge)
            centred = world - world.mean(axis=0)
            normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
            world = world[np.abs(centred @ normal) < 0.005]
        assert len(world) > 500
        assert math.degrees(math.acos(abs(normal[0]))) == pytest.approx(angle, abs=1.0)
        assert abs(normal[2]) < 0.01


def test_open_door_shows_the_room_behind() -> None:
    pose = _front(2.0)
    counts = {}
    for state in ("open", "closed"):
        spec = SceneSpec(state=state, wall_thickness_m=0.2, room_depth_m=3.0)
        points = synth.render(synth.build_scene(spec), CAM, pose, EXACT)
        world = pose.body_to_world(points[np.isfinite(points[..., 0])])
        counts[state] = int((world[:, 0] > 0.2 + 3.0 - 0.02).sum())  # the back wall's face
    assert counts["open"] > 1000
    assert counts["closed"] < 50  # only through the few-millimetre gaps round the leaf


def test_niche_is_a_recess_of_its_depth() -> None:
    spec = SceneSpec(
        state="niche",
        niche_width_m=1.6,
        niche_bottom_m=0.6,
        niche_depth_m=0.3,
        wall_thickness_m=0.4,
    )
    pose = _front(2.5)
    renderer = Renderer(synth.build_scene(spec))
    points = renderer.render(CAM, pose, EXACT)
    back = (renderer.cast(CAM, pose).labels == Surface.NICHE) & np.isfinite(points[..., 0])
    world = pose.body_to_world(points[back])
    assert np.median(world[:, 0]) == pytest.approx(0.3, abs=1e-3)


# --------------------------------------------------------------------------------------------
# the sensor model


def test_kinect_formulas() -> None:
    assert float(synth.kinect_axial_sigma(3.0)) == pytest.approx(0.0012 + 0.0019 * 2.6**2)
    assert float(synth.kinect_axial_sigma(3.0, math.radians(70))) > float(
        synth.kinect_axial_sigma(3.0)
    )
    noise = NoiseModel()
    assert float(noise.depth_step_m(5.0)) == pytest.approx(0.0718, abs=5e-4)  # "about 7 cm at 5 m"
    z = np.linspace(1.0, 5.0, 1000)
    q = synth.quantize_depth(z, noise)
    assert np.all(np.abs(q - z) <= noise.depth_step_m(z) * 0.51 + 1e-9)


def _frontal_wall(
    noise: NoiseModel, d: float = 3.0, rng: int = 0, camera: Camera = CAM
) -> np.ndarray:
    scene = synth.build_scene(SceneSpec(state="wall", wall_length_m=14.0))
    return synth.render(scene, camera, _front(d), noise, rng)


def test_kinect_noise_matches_sigma_and_disparity_levels() -> None:
    noise = NoiseModel(kind="kinect", dropout_fraction=0.0, holes_mean=0.0)
    patch = _frontal_wall(noise)[190:290, 270:370, 0].astype(np.float64).ravel()
    assert np.isfinite(patch).all()
    sigma = float(synth.kinect_axial_sigma(3.0))
    step = float(noise.depth_step_m(3.0))
    expected = math.sqrt(sigma**2 + step**2 / 12)  # noise plus the quantizer's own spread
    assert patch.std() == pytest.approx(expected, rel=0.1)
    assert abs(patch.mean() - 3.0) < 0.005
    # every depth is a level f b / (k q) of the disparity grid
    k = noise.focal_px * noise.baseline_m / noise.subpixel_px / patch
    np.testing.assert_allclose(k, np.rint(k), atol=1e-3)
    levels = np.unique(np.round(patch, 5))
    near = levels[(levels > 2.95) & (levels < 3.05)]
    np.testing.assert_allclose(np.diff(near), noise.depth_step_m(near[:-1]), rtol=0.03)


def test_gaussian_noise_has_its_sigma() -> None:
    patch = _frontal_wall(
        NoiseModel(kind="gaussian", sigma_m=0.01, dropout_fraction=0.0, holes_mean=0.0)
    )
    assert np.nanstd(patch[190:290, 270:370, 0]) == pytest.approx(0.01, rel=0.05)


def test_dropouts_and_holes_become_nan() -> None:
    clean = _frontal_wall(NoiseModel(dropout_fraction=0.0, holes_mean=0.0), rng=5)
    sparse = _frontal_wall(NoiseModel(dropout_fraction=0.005, holes_mean=0.0), rng=5)
    holes = _frontal_wall(NoiseModel(dropout_fraction=0.0, holes_mean=8.0), rng=5)
    valid = np.isfinite(clean[..., 0])
    assert not (np.isfinite(sparse[..., 0]) & ~valid).any()  # dropouts only add NaN
    lost = ~np.isfinite(sparse[..., 0]) & valid
    assert lost.sum() / valid.sum() == pytest.approx(0.005, rel=0.25)
    lost_holes = ~np.isfinite(holes[..., 0]) & valid
    assert lost_holes.sum() > 8
    both = lost_holes[1:-1, 1:-1] & lost_holes[:-2, 1:-1] & lost_holes[2:, 1:-1]
    assert both.any()  # clustered, not isolated pixels
    np.testing.assert_array_equal(sparse[valid & ~lost], clean[valid & ~lost])


def test_no_returns_outside_the_working_range() -> None:
    near = Camera(max_range_m=2.5)
    points = _frontal_wall(NoiseModel(), d=3.0, camera=near)
    x = points[..., 0]
    assert np.nanmax(x) <= 2.5
    assert np.isfinite(x).sum() > 1000  # the floor near the sensor
    assert not np.isfinite(x[200:280, 280:360]).any()  # the wall at 3 m
    far = _frontal_wall(NoiseModel(), d=5.5)
    assert np.nanmax(far[..., 0]) <= CAM.max_range_m
    assert np.nanmin(far[..., 0]) >= CAM.min_range_m


def test_grazing_incidence_returns_nothing() -> None:
    pose = SensorPose(x=-0.3, y=3.0, z=1.0, heading_deg=-90.0)  # looking along the wall
    renderer = Renderer(synth.build_scene(SceneSpec(state="wall")))
    points = renderer.render(CAM, pose, EXACT)
    hits = renderer.cast(CAM, pose)
    grazing = hits.cos_incidence < math.cos(math.radians(CAM.max_incidence_deg))
    grazing &= hits.labels != Surface.NONE
    assert grazing.sum() > 100
    assert not np.isfinite(points[grazing][:, 0]).any()


def test_projector_shadow_beside_a_depth_edge() -> None:
    spec = SceneSpec(state="closed", recess_m=0.2, wall_thickness_m=0.3)
    # to the right of the door, looking at it: the right jamb hides a strip of the leaf from
    # the projector (7.5 cm further right) that the camera still sees
    pose = SensorPose(x=-1.5, y=-1.0, z=1.0, heading_deg=math.degrees(math.atan2(1.0, 1.5)))
    renderer = Renderer(synth.build_scene(spec))
    lit = renderer.render(Camera(projector_y_m=0.0), pose, EXACT)
    shaded = renderer.render(CAM, pose, EXACT)
    lost = np.isfinite(lit[..., 0]) & ~np.isfinite(shaded[..., 0])
    labels = renderer.cast(CAM, pose).labels
    assert (lost & (labels == Surface.LEAF)).sum() > 200
    assert not (~np.isfinite(lit[..., 0]) & np.isfinite(shaded[..., 0])).any()
    leaf_cols = np.flatnonzero((lost & (labels == Surface.LEAF)).any(axis=0))
    assert np.all(leaf_cols > CAM.cx)  # beside the right jamb


# --------------------------------------------------------------------------------------------
# the protocol


def test_grid_positions_and_table1(all_samples: list[synth.Sample]) -> None:
    # the protocol leaves out positions from which no ray meets the wall within the camera's
    # largest angle of incidence (80°): closer than 10° to the wall line
    positions = synth.protocol_positions(min_angle_deg=90.0 - synth.Camera().max_incidence_deg)
    assert len(positions) >= 1353
    assert all(p.x_m < 0 and 1.5 - 1e-9 <= p.distance_m <= 3.5 + 1e-9 for p in positions)
    assert all(10.0 - 1e-9 <= p.angle_deg <= 170.0 + 1e-9 for p in positions)
    assert len(synth.protocol_positions()) > len(positions)
    counts = synth.table1(all_samples)
    assert set(counts) == {(r, b) for r in REGIONS for b in BANDS}
    assert all(v > 0 for v in counts.values())
    for b in BANDS:
        assert counts[("0-30", b)] == counts[("150-180", b)]
        assert counts[("30-60", b)] == counts[("120-150", b)]
    closed = sum(counts.values())
    assert closed == len(positions) >= 1353
    assert len(all_samples) - closed >= closed
    text = synth.format_table1(counts)
    assert text.splitlines()[0].split() == [
        "Angle",
        "1.5-2m",
        "2-2.5m",
        "2.5-3m",
        "3-3.5m",
        "Total",
    ]
    assert text.splitlines()[-1].split()[-1] == str(closed)


def test_protocol_is_deterministic_and_samples_regenerate_alone(
    all_samples: list[synth.Sample],
) -> None:
    again = synth.protocol_samples(states=("closed", "niche"), per_state=15, seed=0)
    assert again == synth.protocol_samples(states=("closed", "niche"), per_state=15, seed=0)
    by_key = {(s.label, s.index): s for s in all_samples}
    assert all(by_key[(s.label, s.index)] == s for s in again)
    other = synth.protocol_samples(states=("closed",), per_state=15, seed=1)
    assert [s.scene for s in other] != [by_key[("closed", s.index)].scene for s in other]
    sample = again[3]
    a, side_a = synth.simulate(sample)
    b, side_b = synth.simulate(sample)
    assert a.shape == (480, 640, 3) and a.dtype == np.float32
    assert np.array_equal(a, b, equal_nan=True)
    assert side_a == side_b
    json.dumps(side_a)


def test_sidecar_follows_the_conventions(all_samples: list[synth.Sample]) -> None:
    for state in synth.STATES:
        sample = next(s for s in all_samples if s.label == state)
        side = synth.sample_sidecar(sample)
        assert side["label"] == state
        assert side["closed_door"] == (state == "closed")
        assert side["frame"] == "body"
        assert side["region"] in REGIONS and side["band"] in BANDS
        assert side["noise"] == "kinect"
        for key in ("heading_deg", "true_heading_deg", "distance_m", "angle_deg", "seed"):
            assert key in side
        assert ("door_center_sensor" in side) == (state in synth.DOOR_STATES)
    half = next(s for s in all_samples if s.label == "half_open")
    assert 20.0 <= synth.sample_sidecar(half)["open_angle_deg"] <= 70.0


def test_heading_keeps_the_door_in_view(all_samples: list[synth.Sample]) -> None:
    whole = 0
    for sample in all_samples:
        spec, pose = sample.scene, sample.pose
        centre = spec.target_center_world()
        fits = synth.heading_range_deg(np.array([pose.x, pose.y]), spec, CAM)[2]
        edges = synth_protocol._target_edges(spec) if fits else np.zeros((0, 2))
        pts = np.vstack([np.column_stack([edges, np.full(len(edges), centre[2])]), centre])
        body = pose.world_to_body(pts)
        assert (body[:, 0] > 0).all(), sample.name
        cols = CAM.project(body)[:, 1]
        assert ((cols >= 0) & (cols <= CAM.width - 1)).all(), sample.name
        whole += fits
    doors = [s for s in all_samples if s.label in synth.DOOR_STATES]
    assert all(
        synth.heading_range_deg(np.array([s.pose.x, s.pose.y]), s.scene, CAM)[2] for s in doors
    )
    assert whole > 0.95 * len(all_samples)


def test_protocol_variation_stays_in_its_ranges(all_samples: list[synth.Sample]) -> None:
    closed = [s for s in all_samples if s.label == "closed"]
    width = np.array([s.scene.door_width_m for s in closed])
    recess = np.array([s.scene.recess_m for s in closed])
    height = np.array([s.pose.z for s in closed])
    assert 0.8 <= width.min() and width.max() <= 1.0
    assert 0.05 <= recess.min() and recess.max() <= 0.20
    assert 0.6 <= height.min() and height.max() <= 1.3
    assert max(abs(s.pose.pitch_deg) for s in closed) <= 5.0
    assert max(abs(s.pose.roll_deg) for s in closed) <= 2.0
    for flag in (
        lambda s: s.scene.casing,
        lambda s: bool(s.scene.furniture),
        lambda s: s.scene.corner_y_m is not None,
    ):
        share = np.mean([flag(s) for s in closed])
        assert 0.3 < share < 0.7
    for s in all_samples[::7]:
        for f in s.scene.furniture:  # never in front of the target, never on the robot
            assert (
                f.y_max_m < -s.scene.target_half_width_m or f.y_min_m > s.scene.target_half_width_m
            )
            assert not (-f.depth_m <= s.pose.x <= 0 and f.y_min_m <= s.pose.y <= f.y_max_m)
            box = ((-f.depth_m, f.y_min_m, 0.0), (0.0, f.y_max_m, f.height_m))
            sight = (s.pose.position, s.scene.target_center_world())
            assert not synth_protocol._segment_meets_box(
                *sight, *box
            )  # the target's centre stays in sight
        lo, hi = s.scene.wall_y_range_m  # the sensor stands in the room, between its end walls
        assert lo + 0.3 < s.pose.y < hi - 0.3


def test_heading_error_only_changes_the_reported_heading() -> None:
    plain = synth.protocol_samples(states=("closed",), per_state=40)
    wrong = synth.protocol_samples(states=("closed",), per_state=40, heading_error_deg=3.0)
    errors = np.array([w.reported_heading_deg - w.pose.heading_deg for w in wrong])
    assert np.abs(errors).max() <= 3.0 + 1e-9 and np.abs(errors).max() > 1.0
    assert [p.pose for p in plain] == [w.pose for w in wrong]
    assert all(p.reported_heading_deg == p.pose.heading_deg for p in plain)


def test_write_protocol_round_trips(tmp_path: pytest.TempPathFactory) -> None:
    from rbcdd.io import load_scan

    samples = synth.protocol_samples(states=("closed", "wall"), per_state=1)
    calls: list[tuple[int, int]] = []
    paths = synth.write_protocol(
        tmp_path, samples, fmt="npz", progress=lambda i, n: calls.append((i, n))
    )
    assert calls == [(1, 2), (2, 2)]
    assert [p.name for p in paths] == [f"{s.name}.npz" for s in samples]
    scan = load_scan(paths[0])
    assert scan.points.shape == (480, 640, 3)
    assert scan.sidecar["label"] == "closed" and scan.heading_deg == samples[0].reported_heading_deg
    points, _ = synth.simulate(samples[0])
    np.testing.assert_array_equal(scan.points, points)
    pcd = synth.write_protocol(tmp_path / "pcd", samples[:1])
    assert pcd[0].suffix == ".pcd" and load_scan(pcd[0]).points.shape == (480, 640, 3)


# --------------------------------------------------------------------------------------------
# refusals


@pytest.mark.parametrize(
    "make",
    [
        lambda: SceneSpec(state="door"),
        lambda: SceneSpec(recess_m=0.2, wall_thickness_m=0.1),
        lambda: SceneSpec(state="niche", niche_depth_m=0.3, wall_thickness_m=0.2),
        lambda: SceneSpec(state="niche", niche_bottom_m=2.0, niche_height_m=1.0),
        lambda: SceneSpec(door_height_m=2.9),
        lambda: SceneSpec(wall_center_y_m=5.0),
        lambda: SceneSpec(corner_y_m=0.3),
        lambda: SceneSpec(room_width_m=0.6),
        lambda: SceneSpec(room_depth_m=0.6),
        lambda: SceneSpec(hinge_side="up"),
        lambda: SceneSpec(niche_shelves=-1),
        lambda: SceneSpec(niche_shelves=1.5),
        lambda: SceneSpec(door_width_m=float("nan")),
        lambda: SceneSpec(door_width_m="0.9"),
        lambda: synth.Furniture("sofa", 0, 1, 0.5, 0.5),
        lambda: synth.Furniture("cabinet", 1, 1, 0.5, 0.5),
        lambda: Camera(width=0),
        lambda: Camera(max_range_m=0.1),
        lambda: NoiseModel(kind="laser"),
        lambda: NoiseModel(hole_radius_px=(5.0, 2.0)),
        lambda: SensorPose(0, 0, 1, 0, pitch_deg=95),
        lambda: synth.protocol_samples(states=("closed", "ajar")),
        lambda: synth.protocol_samples(per_state=0),
        lambda: synth.make_sample("ajar", synth.protocol_positions()[0]),
        lambda: synth.make_sample("closed", synth.protocol_positions()[0], heading_error_deg=-1),
        lambda: synth.random_scene("ajar", 0, np.zeros(3)),
        lambda: synth.protocol_positions(spacing_m=0.0),
        lambda: synth.write_protocol("/nonexistent", [], fmt="obj"),
    ],
)
def test_bad_parameters_are_refused(make: object) -> None:
    with pytest.raises(ParamError):
        make()  # type: ignore[operator]


# --------------------------------------------------------------------------------------------
# the extended protocol (field options)


def test_field_options_at_their_defaults_are_the_protocol() -> None:
    plain = synth.protocol_samples(states=("closed", "niche"), per_state=20, seed=2)
    same = synth.protocol_samples(
        states=("closed", "niche"), per_state=20, seed=2, field=synth.FieldOptions()
    )
    assert plain == same
    assert synth.FieldOptions().is_protocol
    assert synth.field_positions((1.5, 3.5), 10.0) == synth.protocol_positions(min_angle_deg=10.0)


def test_far_positions_keep_the_rings_indices_and_samples() -> None:
    ring = synth.protocol_positions(min_angle_deg=10.0)
    wide = synth.field_positions((1.5, 5.0), 10.0)
    assert wide[: len(ring)] == ring
    far = wide[len(ring) :]
    assert far and all(3.5 < p.distance_m <= 5.0 + 1e-9 for p in far)
    assert [p.index for p in far] == list(range(len(ring), len(wide)))
    field = synth.FieldOptions(distance_m=(1.5, 5.0))
    for p in ring[::200]:  # the distance option changes nothing at the ring's positions
        assert synth.make_sample("closed", p, 0, field=field) == synth.make_sample("closed", p, 0)
    near = synth.field_positions((2.0, 3.0), 10.0)
    assert all(2.0 - 1e-9 <= p.distance_m <= 3.0 + 1e-9 for p in near)
    assert {p.index for p in near} <= {p.index for p in ring}


def test_each_field_option_changes_only_what_it_says() -> None:
    pos = synth.protocol_positions(min_angle_deg=10.0)[::97]
    base = [synth.make_sample("closed", p, 4) for p in pos]
    high = [
        synth.make_sample("closed", p, 4, field=synth.FieldOptions(sensor_height_m=(0.3, 1.6)))
        for p in pos
    ]
    assert all(0.3 <= s.pose.z <= 1.6 for s in high)
    assert [s.pose.z for s in high] != [s.pose.z for s in base]
    assert [s.scene.door_width_m for s in high] == [s.scene.door_width_m for s in base]
    pitched = [
        synth.make_sample("closed", p, 4, field=synth.FieldOptions(pitch_sd_deg=3.0)) for p in pos
    ]
    assert [dataclasses.replace(s.pose, pitch_deg=0.0) for s in pitched] == [
        dataclasses.replace(s.pose, pitch_deg=0.0) for s in base
    ]
    assert all(abs(s.pose.pitch_deg) <= synth.PITCH_LIMIT_DEG for s in pitched)
    wrong = [
        synth.make_sample("closed", p, 4, field=synth.FieldOptions(heading_error_sd_deg=8.0))
        for p in pos
    ]
    errors = np.array([s.reported_heading_deg - s.pose.heading_deg for s in wrong])
    assert [s.pose for s in wrong] == [s.pose for s in base]
    assert 3.0 < float(np.std(errors)) < 14.0
    with pytest.raises(ParamError, match="not both"):
        synth.make_sample(
            "closed", pos[0], 4, 3.0, field=synth.FieldOptions(heading_error_sd_deg=2.0)
        )
    blind = synth.make_sample("closed", pos[0], 4, field=synth.FieldOptions(report_heading=False))
    side = synth.sample_sidecar(blind)
    assert side["heading_deg"] is None and side["heading_error_deg"] is None


def test_handles_and_kick_plates_stand_on_the_leaf() -> None:
    spec = SceneSpec(handle=True, kick_plate_m=0.25, hinge_side="left", recess_m=0.1)
    mesh = synth.build_scene(spec)
    hardware = mesh.vertices[
        np.unique(mesh.faces[mesh.face_attributes["semantic"] == Surface.HARDWARE])
    ]
    # in front of the leaf by the lever's proudness and behind it, near the latch edge (-y)
    assert hardware[:, 0].min() == pytest.approx(0.1 - spec.handle_proud_m)
    assert hardware[:, 0].max() == pytest.approx(0.1 + spec.leaf_thickness_m + spec.handle_proud_m)
    assert hardware[:, 1].min() < -0.3 and hardware[:, 1].max() < 0.0
    assert abs(hardware[:, 2].mean() - spec.handle_height_m) < 0.03
    pose = _front(2.0, height=1.0)
    labels = Renderer(mesh).cast(CAM, pose).labels
    assert (labels == Surface.HARDWARE).sum() > 20
    samples = synth.protocol_samples(
        states=("closed",), per_state=80, seed=1, field=synth.FieldOptions(handles=True)
    )
    share = np.mean([s.scene.handle for s in samples])
    kick = np.mean([s.scene.kick_plate_m > 0 for s in samples])
    assert 0.3 < share < 0.7 and 0.1 < kick < 0.4


def test_niches_of_every_size_include_door_widths() -> None:
    field = synth.FieldOptions(niche_sizes="every")
    samples = synth.protocol_samples(states=("niche",), per_state=120, seed=1, field=field)
    widths = np.array([s.scene.niche_width_m for s in samples])
    heights = np.array([s.scene.niche_height_m for s in samples])
    assert ((widths > 0.7) & (widths < 1.1)).sum() > 10
    assert widths.min() >= 0.3 and widths.max() <= 2.0 and heights.max() <= 1.5
    for s in samples:
        assert s.scene.niche_bottom_m + s.scene.niche_height_m <= s.scene.ceiling_height_m - 0.05


def test_sidecar_says_how_much_of_the_leafs_height_came_back() -> None:
    pos = min(
        synth.protocol_positions(), key=lambda p: abs(p.distance_m - 2.0) + abs(p.angle_deg - 90)
    )
    _, side = synth.simulate(synth.make_sample("closed", pos, 0))
    assert 1.5 < side["leaf_seen_height_m"] <= side["door_height_m"]
    assert side["handle"] is False and side["kick_plate_m"] == 0.0
