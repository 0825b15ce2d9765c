"""Tests of robot logs from bags (rbcdd.io.bag, rbcdd.io.logs): every format and message kind
round-trips to the points the simulator rendered, frame by frame; the heading from /tf is the
simulator's; the bag's troubles (no CameraInfo, two depth topics, cut short, a frame that will
not decode) end in one clear message, the frames before them kept."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from logs import hand_bag, record

from rbcdd.io.bag import BagLog
from rbcdd.io.logs import FrameQuery, LogDamaged, LogError, is_log, open_log, wall_heading_deg
from rbcdd.scan import body_to_optical
from rbcdd.synth.drive import render_frames

KINDS = [("ros1", "points"), ("ros2", "image"), ("mcap", "compressed"), ("ros1", "image")]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], tuple[Path, object]]:
    tmp = tmp_path_factory.mktemp("bags")
    out = {}
    for fmt, depth in (
        ("ros1", "points"),
        ("ros2", "image"),
        ("mcap", "compressed"),
        ("ros1", "image"),
    ):
        out[(fmt, depth)] = record(tmp, fmt, depth)
    return out


@pytest.mark.parametrize(
    ("fmt", "depth"),
    [("ros1", "points"), ("ros2", "image"), ("mcap", "compressed"), ("ros1", "image")],
)
def test_every_format_and_kind_gives_back_the_rendered_points(
    bags: dict[tuple[str, str], tuple[Path, object]], fmt: str, depth: str
) -> None:
    path, drive = bags[(fmt, depth)]
    assert is_log(path)
    log = open_log(path)
    frames = list(log.frames(FrameQuery()))
    rendered = list(render_frames(drive, 6))  # type: ignore[arg-type]
    assert [f.index for f in frames] == list(range(6))
    assert len({f.stamp_ns for f in frames}) == 6
    tol = 1e-6 if depth == "points" else 2e-3  # 16-bit millimetres, then back-projection
    for frame, truth in zip(frames, rendered, strict=True):
        assert frame.scan is not None and frame.scan.source_frame == "optical"
        got, want = frame.scan.points, truth.points
        assert got.shape == want.shape
        np.testing.assert_array_equal(np.isnan(got).all(-1), np.isnan(want).all(-1))
        ok = np.isfinite(want).all(-1)
        np.testing.assert_allclose(got[ok], want[ok], atol=tol * 5, rtol=tol)


def test_the_heading_from_tf_is_the_simulators(
    bags: dict[tuple[str, str], tuple[Path, object]],
) -> None:
    path, _ = bags[("ros1", "points")]
    truth = json.loads(path.with_suffix(".json").read_text())["frames"]
    frames = list(open_log(path).frames(FrameQuery(heading_frame="map")))
    for frame, t in zip(frames, truth, strict=True):
        assert frame.scan is not None and frame.scan.heading_source == "tf"
        assert frame.scan.heading_deg == pytest.approx(t["heading_deg"], abs=0.05)
        assert any("from the camera's yaw" in n for n in frame.notes)
    # odometry's own yaw says nothing of the walls: its heading is the drifted, offset one
    odom = next(iter(open_log(path).frames(FrameQuery(heading_frame="odom"))))
    assert odom.scan is not None
    assert odom.scan.heading_deg != pytest.approx(truth[0]["heading_deg"], abs=1.0)


def test_a_heading_beyond_the_transforms_tolerance_is_refused_with_a_note(
    bags: dict[tuple[str, str], tuple[Path, object]],
) -> None:
    path, _ = bags[("ros1", "points")]
    frames = list(open_log(path).frames(FrameQuery(heading_frame="nowhere")))
    assert all(f.scan is not None and f.scan.heading_deg is None for f in frames)
    assert "no heading from the transforms" in frames[0].notes[0]


def test_every_start_end_select_frames(bags: dict[tuple[str, str], tuple[Path, object]]) -> None:
    path, _ = bags[("ros2", "image")]
    log = open_log(path)
    assert [f.index for f in log.frames(FrameQuery(every=2))] == [0, 2, 4]
    dt = 1 / 15
    assert [f.index for f in log.frames(FrameQuery(start_s=1.5 * dt, end_s=3.5 * dt))] == [2, 3]


def test_random_access_gives_the_streamed_frames(
    bags: dict[tuple[str, str], tuple[Path, object]],
) -> None:
    path, _ = bags[("mcap", "compressed")]
    log = open_log(path)
    topic = log.depth_topic(None)
    streamed = list(log.frames(FrameQuery()))
    assert len(log.index(topic)) == 6
    for i in (4, 0, 5):
        one = log.frame(topic, i)
        assert one.stamp_ns == streamed[i].stamp_ns
        np.testing.assert_array_equal(one.scan.points, streamed[i].scan.points)  # type: ignore[union-attr]
    with pytest.raises(IndexError):
        log.frame(topic, 6)
    log.close()


@pytest.mark.parametrize("kind", KINDS)
def test_frames_left_pending_decode_in_another_process_to_the_same_scans(
    bags: dict[tuple[str, str], tuple[Path, object]], kind: tuple[str, str]
) -> None:
    import pickle

    path, _ = bags[kind]
    log = open_log(path)
    query = FrameQuery(heading_frame="map")
    eager = list(log.frames(query))
    lazy = list(log.frames(query, decode=False))
    assert [f.index for f in lazy] == [f.index for f in eager]
    for want, pending in zip(eager, lazy, strict=True):
        assert pending.scan is None and pending.pending is not None
        assert pending.notes == want.notes  # the heading is found where the log is read
        # what a worker gets: the pickled frame, with the message's data and no rosbags class
        got = pickle.loads(pickle.dumps(pending)).decoded()
        assert got.pending is None and got.error is None and got.scan is not None
        assert want.scan is not None
        np.testing.assert_array_equal(got.scan.points, want.scan.points)
        assert got.scan.heading_deg == want.scan.heading_deg
        assert got.scan.source_frame == want.scan.source_frame
        assert got.scan.sidecar == want.scan.sidecar
        assert got.decoded() is got


def test_a_pending_frame_that_will_not_decode_has_its_error(
    bags: dict[tuple[str, str], tuple[Path, object]], monkeypatch: pytest.MonkeyPatch
) -> None:
    import rbcdd.io.ros_messages as rm

    path, _ = bags[("ros1", "points")]
    frame = next(iter(open_log(path).frames(FrameQuery(), decode=False)))

    def broken(msg: object) -> object:
        raise rm.ScanError("PointCloud2 data is shorter than height x row_step")

    monkeypatch.setattr(rm, "pointcloud2_points", broken)
    got = frame.decoded()
    assert got.scan is None and got.pending is None
    assert got.error == "PointCloud2 data is shorter than height x row_step"
    assert (got.index, got.stamp_ns, got.topic) == (frame.index, frame.stamp_ns, frame.topic)


def test_a_bag_with_two_depth_topics_asks_for_one(tmp_path: Path) -> None:
    path = hand_bag(tmp_path / "two", {"/front/points": "points", "/rear/points": "points"})
    log = open_log(path)
    with pytest.raises(LogError, match="several depth topics; choose one with --topic") as info:
        log.depth_topic(None)
    assert "/front/points (PointCloud2, 3)" in str(info.value) and "/rear/points" in str(info.value)
    assert len(list(log.frames(FrameQuery(topic="/rear/points")))) == 3
    with pytest.raises(LogError, match="no topic '/side/points'"):
        log.depth_topic("/side/points")


def test_a_depth_image_without_camera_info_is_refused_with_the_reason(tmp_path: Path) -> None:
    path = hand_bag(tmp_path / "noinfo", {"/camera/depth/image_raw": "image"})
    log = open_log(path)
    (info,) = log.topics()
    assert not info.readable and "no sensor_msgs/CameraInfo in /camera/depth" in info.why
    with pytest.raises(LogError, match=r"no depth topic rbcdd can read; refused: .*CameraInfo"):
        log.depth_topic(None)


def test_a_bag_cut_short_gives_the_frames_before_the_damage(
    bags: dict[tuple[str, str], tuple[Path, object]], tmp_path: Path
) -> None:
    path, _ = bags[("ros1", "points")]
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: int(len(data) * 0.85)])  # inside the last chunk
    log = open_log(cut)
    assert isinstance(log, BagLog) and not log.indexed and log.damage
    got = []
    with pytest.raises(LogDamaged, match=r"damaged after \d+ frames of /camera/depth/points"):
        for frame in log.frames(FrameQuery()):
            got.append(frame.index)
    assert 0 < len(got) < 6 and got == list(range(len(got)))


def test_a_frame_that_will_not_decode_has_its_error_and_the_rest_go_on(
    bags: dict[tuple[str, str], tuple[Path, object]], monkeypatch: pytest.MonkeyPatch
) -> None:
    import rbcdd.io.ros_messages as rm

    path, _ = bags[("ros1", "points")]
    real = rm.pointcloud2_points
    calls = {"n": 0}

    def flaky(msg: object) -> object:
        calls["n"] += 1
        if calls["n"] == 3:
            raise rm.ScanError("PointCloud2 data is shorter than height x row_step")
        return real(msg)  # type: ignore[arg-type]

    monkeypatch.setattr(rm, "pointcloud2_points", flaky)
    frames = list(open_log(path).frames(FrameQuery()))
    assert [f.error is not None for f in frames] == [False, False, True, False, False, False]
    assert "shorter than" in str(frames[2].error)


def test_what_is_not_a_bag_says_so(tmp_path: Path) -> None:
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"not a bag at all\n" * 10)
    with pytest.raises(LogError, match="not a readable bag"):
        open_log(junk)
    with pytest.raises(LogError, match="no such file"):
        BagLog(tmp_path / "missing.bag")


def test_wall_heading_reduces_a_yaw_to_the_wall_it_faces() -> None:
    assert [wall_heading_deg(y) for y in (0, 30, 44.9, 45, 90, 120, -100, 179)] == pytest.approx(
        [0, 30, 44.9, -45, 0, 30, -10, -1]
    )


def test_frame_overrides_the_frame_id(bags: dict[tuple[str, str], tuple[Path, object]]) -> None:
    """``--frame body`` takes the optical frame's points as they are (x right, y down)."""
    path, drive = bags[("ros1", "points")]
    frame = next(iter(open_log(path).frames(FrameQuery(frame="body"))))
    first = next(iter(render_frames(drive, 1)))  # type: ignore[arg-type]
    assert frame.scan is not None and frame.scan.source_frame == "body"
    ok = np.isfinite(first.points).all(-1)
    np.testing.assert_allclose(frame.scan.points[ok], body_to_optical(first.points)[ok], atol=1e-5)
