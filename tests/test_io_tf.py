"""Tests of :mod:`rbcdd.io.tf`: lookups through a map -> odom -> base_link -> camera tree of
static and moving edges, interpolation between samples, both directions, the tolerance at the
ends of an edge's samples, the errors that name frames and edges, and yaw known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rbcdd.errors import ScanError
from rbcdd.io.ros_transforms import StampedTransform, quaternion_matrix
from rbcdd.io.tf import OPTICAL_TO_BODY, TransformBuffer, body_pose, slerp, yaw_deg
from rbcdd.scan import optical_to_body, wrap_deg

S = 1_000_000_000  # one second in ns
OPTICAL_XYZW = (-0.5, 0.5, -0.5, 0.5)  # ROS's optical frame in its body frame


def yaw_xyzw(deg: float) -> tuple[float, float, float, float]:
    half = math.radians(deg) / 2
    return (0.0, 0.0, math.sin(half), math.cos(half))


def rz(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ry(deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rigid(R: np.ndarray, t: tuple[float, float, float]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, t
    return out


def robot_tree() -> TransformBuffer:
    """map -> odom (moving: a slow drift), odom -> base_link (moving: a drive and a turn),
    base_link -> camera_link -> camera_optical (static)."""
    buf = TransformBuffer()
    buf.add(StampedTransform("map", "odom", 0, (0.0, 0.0, 0.0), yaw_xyzw(0)))
    buf.add(StampedTransform("map", "odom", 2 * S, (0.2, 0.0, 0.0), yaw_xyzw(0)))
    # added out of order: the buffer sorts
    buf.add(StampedTransform("odom", "base_link", 1 * S, (1.0, 0.0, 0.0), yaw_xyzw(90)))
    buf.add(StampedTransform("odom", "base_link", 0, (0.0, 0.0, 0.0), yaw_xyzw(0)))
    buf.add(StampedTransform("odom", "base_link", 2 * S, (1.0, 1.0, 0.0), yaw_xyzw(90)))
    buf.add(
        StampedTransform("base_link", "camera_link", 0, (0.2, 0.0, 1.0), yaw_xyzw(0)), static=True
    )
    buf.add(
        StampedTransform("camera_link", "camera_optical", 0, (0.0, 0.0, 0.0), OPTICAL_XYZW),
        static=True,
    )
    return buf


def test_the_frames_and_edges_of_the_tree() -> None:
    buf = robot_tree()
    assert buf.frames() == {"map", "odom", "base_link", "camera_link", "camera_optical"}
    assert buf.edges() == [
        ("base_link", "camera_link"),
        ("camera_link", "camera_optical"),
        ("map", "odom"),
        ("odom", "base_link"),
    ]
    assert buf.is_static("base_link", "camera_link") and not buf.is_static("odom", "base_link")
    assert buf.stamp_range("odom", "base_link") == (0, 2 * S)
    assert buf.stamp_range("base_link", "camera_link") is None


def test_a_lookup_at_a_sample_composes_the_chain() -> None:
    buf = robot_tree()
    got = buf.lookup("map", "camera_optical", 1 * S)
    expected = (
        rigid(np.eye(3), (0.1, 0.0, 0.0))  # map -> odom halfway through its drift
        @ rigid(rz(90), (1.0, 0.0, 0.0))
        @ rigid(np.eye(3), (0.2, 0.0, 1.0))
        @ rigid(OPTICAL_TO_BODY, (0.0, 0.0, 0.0))
    )
    np.testing.assert_allclose(got, expected, atol=1e-12)
    # the camera is 0.2 m ahead of the base, which faces +y of the map: at (1.1, 0.2, 1.0)
    np.testing.assert_allclose(got[:3, 3], [1.1, 0.2, 1.0], atol=1e-12)
    # and it looks along the base's x axis: its optical z is the map's +y
    np.testing.assert_allclose(got[:3, 2], [0.0, 1.0, 0.0], atol=1e-12)


def test_a_lookup_between_samples_interpolates_translation_and_rotation() -> None:
    buf = robot_tree()
    half = buf.lookup("odom", "base_link", S // 2)
    np.testing.assert_allclose(half[:3, 3], [0.5, 0.0, 0.0], atol=1e-12)
    assert yaw_deg(half[:3, :3]) == pytest.approx(45.0)
    quarter = buf.lookup("odom", "base_link", S // 4)
    assert yaw_deg(quarter[:3, :3]) == pytest.approx(22.5)  # slerp: uniform in angle
    np.testing.assert_allclose(quarter[:3, :3] @ quarter[:3, :3].T, np.eye(3), atol=1e-12)
    later = buf.lookup("odom", "base_link", S + S // 4)
    np.testing.assert_allclose(later[:3, 3], [1.0, 0.25, 0.0], atol=1e-12)
    assert yaw_deg(later[:3, :3]) == pytest.approx(90.0)


def test_the_inverse_direction_is_the_inverse_transform() -> None:
    buf = robot_tree()
    forward = buf.lookup("map", "camera_optical", 700_000_000)
    backward = buf.lookup("camera_optical", "map", 700_000_000)
    np.testing.assert_allclose(backward @ forward, np.eye(4), atol=1e-12)
    # a sibling lookup walks up and down the tree
    np.testing.assert_allclose(
        buf.lookup("camera_optical", "odom", S),
        np.linalg.inv(buf.lookup("odom", "camera_optical", S)),
        atol=1e-12,
    )


def test_the_same_frame_is_the_identity() -> None:
    np.testing.assert_array_equal(robot_tree().lookup("odom", "/odom", 10**18), np.eye(4))


def test_the_tolerance_at_the_ends_of_an_edge() -> None:
    buf = robot_tree()
    # within 50 ms of the ends: the nearest sample
    end = buf.lookup("odom", "base_link", 2 * S + 30_000_000)
    np.testing.assert_allclose(end[:3, 3], [1.0, 1.0, 0.0], atol=1e-12)
    start = buf.lookup("odom", "base_link", -40_000_000)
    np.testing.assert_allclose(start, np.eye(4), atol=1e-12)
    with pytest.raises(LookupError) as info:
        buf.lookup("odom", "base_link", 2 * S + 80_000_000)
    assert str(info.value) == (
        "transform 'odom' -> 'base_link': stamp 2080000000 is 80.0 ms after its last sample "
        "(2000000000); the tolerance is 50.0 ms"
    )
    with pytest.raises(LookupError, match=r"'map' -> 'odom': .* 60\.0 ms before its first"):
        buf.lookup("odom", "map", -60_000_000)
    # a wider tolerance allows it
    buf.lookup("odom", "base_link", 2 * S + 80_000_000, tolerance_ns=100_000_000)
    with pytest.raises(ValueError, match="tolerance_ns must be"):
        buf.lookup("odom", "base_link", S, tolerance_ns=-1)


def test_a_static_edge_is_valid_at_any_time() -> None:
    buf = robot_tree()
    for stamp in (-(10**18), 0, 10**18):
        np.testing.assert_allclose(
            buf.lookup("base_link", "camera_optical", stamp)[:3, 3], [0.2, 0.0, 1.0]
        )


def test_unknown_frames_and_separate_trees_are_named() -> None:
    buf = robot_tree()
    with pytest.raises(LookupError, match=r"unknown frame 'nowhere' \(known: base_link, camera"):
        buf.lookup("map", "nowhere", S)
    with pytest.raises(LookupError, match=r"unknown frames 'a', 'b'"):
        buf.lookup("a", "b", S)
    buf.add(StampedTransform("world", "tag", 0, (0, 0, 0), (0, 0, 0, 1)), static=True)
    with pytest.raises(LookupError, match=r"no transform between 'map' and 'tag': .* separate"):
        buf.lookup("map", "tag", S)


def test_frames_lose_a_leading_slash_and_self_transforms_are_refused() -> None:
    buf = TransformBuffer()
    buf.add(StampedTransform("/odom", "/base_link", 0, (1, 2, 3), (0, 0, 0, 1)))
    np.testing.assert_allclose(buf.lookup("odom", "base_link", 0)[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(buf.lookup("/odom", "base_link", 0)[:3, 3], [1, 2, 3])
    with pytest.raises(ScanError, match="transform from 'odom' to itself"):
        buf.add(StampedTransform("odom", "/odom", 0, (0, 0, 0), (0, 0, 0, 1)))


def test_samples_at_one_stamp_keep_the_last_added_and_adds_after_lookups_count() -> None:
    buf = TransformBuffer()
    buf.add(StampedTransform("odom", "base", 0, (1, 0, 0), (0, 0, 0, 1)))
    buf.add(StampedTransform("odom", "base", 0, (2, 0, 0), (0, 0, 0, 1)))
    assert buf.lookup("odom", "base", 0)[0, 3] == 2.0
    buf.add(StampedTransform("odom", "base", S, (4, 0, 0), (0, 0, 0, 1)))
    assert buf.lookup("odom", "base", S // 2)[0, 3] == pytest.approx(3.0)
    assert buf.stamp_range("odom", "base") == (0, S)


def test_a_long_log_in_random_order_interpolates_as_sorted() -> None:
    rng = np.random.default_rng(1)
    n = 20_000
    stamps = np.arange(n) * 10_000_000  # 100 Hz for 200 s
    buf = TransformBuffer()
    for i in rng.permutation(n):
        t = float(stamps[i]) / S
        buf.add(StampedTransform("odom", "base", int(stamps[i]), (t, 2 * t, 0.0), yaw_xyzw(t)))
    stamp = int(stamps[12_345]) + 2_500_000  # a quarter of the way to the next sample
    got = buf.lookup("odom", "base", stamp)
    t = stamp / S
    np.testing.assert_allclose(got[:3, 3], [t, 2 * t, 0.0], atol=1e-9)
    assert yaw_deg(got[:3, :3]) == pytest.approx(wrap_deg(t), abs=1e-9)


def test_slerp_takes_the_short_way_round() -> None:
    q0 = np.array(yaw_xyzw(170))
    q1 = -np.array(yaw_xyzw(-170))  # the same rotation as yaw -170, the other sign
    mid = slerp(q0, q1, 0.5)
    assert abs(yaw_deg(quaternion_matrix(mid))) == pytest.approx(180.0)
    np.testing.assert_allclose(slerp(q0, q1, 0.0), q0, atol=1e-12)


# --------------------------------------------------------------------------------------------
# yaw and the optical frame


@pytest.mark.parametrize(
    ("R", "yaw"),
    [
        (np.eye(3), 0.0),
        (rz(90), 90.0),
        (rz(-90), -90.0),
        (rz(180), -180.0),
        (rz(270), -90.0),
        (rz(30) @ ry(20), 30.0),  # pitch does not change the heading
        (rz(-135) @ ry(-60), -135.0),
    ],
)
def test_yaw_known_answers(R: np.ndarray, yaw: float) -> None:
    assert yaw_deg(R) == pytest.approx(yaw)


@settings(max_examples=50, deadline=None)
@given(st.floats(-1000, 1000))
def test_yaw_of_a_turn_about_z_is_the_turn_wrapped(deg: float) -> None:
    got = yaw_deg(rz(deg))
    assert -180.0 <= got < 180.0
    off = (got - deg) % 360.0
    assert min(off, 360.0 - off) < 1e-7


def test_yaw_of_a_vertical_x_axis_is_refused() -> None:
    with pytest.raises(ScanError, match="yaw is undefined: the rotated x axis is vertical"):
        yaw_deg(ry(-90))
    with pytest.raises(ScanError, match=r"must be \(3, 3\)"):
        yaw_deg(np.eye(4))


def test_optical_to_body_matches_the_scan_conversion() -> None:
    pts = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(pts @ OPTICAL_TO_BODY.T, optical_to_body(pts), atol=1e-15)
    np.testing.assert_allclose(quaternion_matrix(OPTICAL_XYZW), OPTICAL_TO_BODY, atol=1e-15)
    assert not OPTICAL_TO_BODY.flags.writeable


def test_body_pose_of_an_optical_camera_is_its_body_frame() -> None:
    buf = robot_tree()
    T_map_optical = buf.lookup("map", "camera_optical", S)
    T_map_body = body_pose(T_map_optical)
    np.testing.assert_allclose(T_map_body, buf.lookup("map", "camera_link", S), atol=1e-12)
    assert yaw_deg(T_map_body[:3, :3]) == pytest.approx(90.0)  # facing +y of the map
    # the optical pose's own x axis points right: its yaw is the heading minus 90°
    assert yaw_deg(T_map_optical[:3, :3]) == pytest.approx(0.0)
    with pytest.raises(ScanError, match=r"must be \(4, 4\)"):
        body_pose(np.eye(3))
