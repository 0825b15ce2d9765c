"""Tests of :mod:`rbcdd.io.ros_messages`: every codec round-trips through CDR and ROS1
serialization, hand-built messages of the layouts other writers use decode to known answers,
and every malformed message is refused with a ScanError that names the problem."""

from __future__ import annotations

import struct
import zlib
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

import rbcdd.io.limits as limits
from rbcdd.errors import ScanError
from rbcdd.io.depth import Intrinsics, encode_depth_png
from rbcdd.io.ros_messages import (
    camera_info_intrinsics,
    compressed_depth,
    depth_compressed,
    depth_image,
    image_depth,
    intrinsics_camera_info,
    pointcloud2_points,
    points_pointcloud2,
    stamp_ns,
)
from rbcdd.io.ros_transforms import (
    StampedTransform,
    odometry_message,
    odometry_transform,
    tf_message,
    tf_transforms,
)

HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
T = HUMBLE.types
STAMP = 1_700_000_123_456_789_012
SERIALIZATIONS = ("cdr", "ros1")

PC2 = "sensor_msgs/msg/PointCloud2"
IMAGE = "sensor_msgs/msg/Image"
COMPRESSED = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF = "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"


def through(msg: Any, msgtype: str, how: str, store: Any = HUMBLE) -> Any:
    """Serialize ``msg`` and deserialize it again, as a bag writer and reader would."""
    if how == "cdr":
        return store.deserialize_cdr(store.serialize_cdr(msg, msgtype), msgtype)
    return store.deserialize_ros1(store.serialize_ros1(msg, msgtype), msgtype)


def header(frame_id: str = "camera", stamp: int = STAMP) -> Any:
    sec, nanosec = divmod(stamp, 10**9)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )


def field(name: str, offset: int, datatype: int, count: int = 1) -> Any:
    return T["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype, count=count)


def cloud_msg(
    fields: list[Any], height: int, width: int, point_step: int, row_step: int, data: bytes
) -> Any:
    return T[PC2](
        header=header(),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=point_step,
        row_step=row_step,
        data=np.frombuffer(data, dtype=np.uint8),
        is_dense=False,
    )


def png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def forged_png(width: int, height: int, bit_depth: int = 16, colour_type: int = 0) -> bytes:
    """A PNG whose IHDR declares ``width`` x ``height`` and whose data is a few bytes."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + png_chunk(b"IHDR", ihdr)
        + png_chunk(b"IDAT", zlib.compress(bytes(1000)))
        + png_chunk(b"IEND", b"")
    )


# --------------------------------------------------------------------------------------------
# headers


def test_stamp_ns_is_exact_integer_nanoseconds() -> None:
    assert stamp_ns(header(stamp=STAMP)) == STAMP
    assert stamp_ns(header(stamp=5 * 10**9 + 7)) == 5_000_000_007


def test_a_ros1_header_with_seq_reads_the_same() -> None:
    noetic = get_typestore(Stores.ROS1_NOETIC)
    intr = Intrinsics(500.0, 500.0, 320.0, 240.0, 640, 480)
    msg = through(intrinsics_camera_info(intr, "cam", STAMP, noetic), CAMERA_INFO, "ros1", noetic)
    assert msg.header.seq == 0
    assert stamp_ns(msg.header) == STAMP


# --------------------------------------------------------------------------------------------
# PointCloud2


def organized_cloud(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-3, 3, (4, 5, 3)).astype(np.float32)
    pts[0, 0] = np.nan
    pts[2, 3] = np.nan
    rgb = rng.integers(0, 256, (4, 5, 3), dtype=np.uint8)
    return pts, rgb


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_an_organized_cloud_with_colours_round_trips(how: str) -> None:
    pts, rgb = organized_cloud()
    msg = through(points_pointcloud2(pts, rgb, "camera_optical", STAMP, HUMBLE), PC2, how)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (4, 5, 16, 80)
    assert [(f.name, f.offset, f.datatype) for f in msg.fields] == [
        ("x", 0, 7),
        ("y", 4, 7),
        ("z", 8, 7),
        ("rgb", 12, 7),
    ]
    assert not msg.is_bigendian and not msg.is_dense
    assert msg.header.frame_id == "camera_optical" and stamp_ns(msg.header) == STAMP
    got, colours = pointcloud2_points(msg)
    assert got.shape == (4, 5, 3) and got.dtype == np.float32
    np.testing.assert_array_equal(got, pts)  # NaN where NaN
    assert colours is not None
    np.testing.assert_array_equal(colours, rgb)


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_an_unorganized_cloud_without_colours_round_trips(how: str) -> None:
    pts = organized_cloud()[0].reshape(-1, 3)
    msg = through(points_pointcloud2(pts, None, "base_link", STAMP, HUMBLE), PC2, how)
    assert (msg.height, msg.width, msg.point_step) == (1, 20, 16)
    assert [f.name for f in msg.fields] == ["x", "y", "z"]
    got, colours = pointcloud2_points(msg)
    assert colours is None
    assert got.shape == (20, 3)
    np.testing.assert_array_equal(got, pts)


@settings(max_examples=25, deadline=None)
@given(
    arrays(
        np.float32,
        st.tuples(st.integers(1, 4), st.integers(1, 5), st.just(3)),
        elements=st.floats(-50, 50, width=32) | st.just(float("nan")),
    )
)
def test_any_cloud_round_trips_exactly(pts: np.ndarray) -> None:
    got, _ = pointcloud2_points(points_pointcloud2(pts, None, "c", 0, HUMBLE))
    np.testing.assert_array_equal(got.reshape(pts.shape), pts)


def test_big_endian_float64_with_padding_between_fields_and_rows() -> None:
    # x, y, z FLOAT64 with 4 padding bytes after x, an intensity and a UINT32 rgba in the
    # middle; each row padded with 24 bytes of garbage beyond width * point_step
    height, width, point_step, pad = 2, 3, 48, 24
    row_step = width * point_step + pad
    layout = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "rgba"],
            "formats": [">f8", ">f8", ">f8", ">u2", ">u4"],
            "offsets": [0, 12, 20, 28, 32],
            "itemsize": point_step,
        }
    )
    xyz = np.arange(height * width * 3, dtype=np.float64).reshape(height, width, 3) / 4 + 0.1
    xyz[1, 2] = [np.nan, np.nan, np.nan]
    colours = np.array([[0x80FF0000, 0xFF00FF00, 0x000000FF], [0x00123456, 0, 0xFFFFFFFF]])
    rows = []
    for r in range(height):
        rec = np.zeros(width, dtype=layout)
        rec["x"], rec["y"], rec["z"] = xyz[r, :, 0], xyz[r, :, 1], xyz[r, :, 2]
        rec["intensity"] = 999
        rec["rgba"] = colours[r]
        rows.append(rec.tobytes() + b"\xab" * pad)
    msg = cloud_msg(
        [
            field("x", 0, 8),
            field("y", 12, 8),
            field("z", 20, 8),
            field("intensity", 28, 4),
            field("rgba", 32, 6),
        ],
        height,
        width,
        point_step,
        row_step,
        b"".join(rows),
    )
    msg.is_bigendian = True
    for how in SERIALIZATIONS:
        got, rgb = pointcloud2_points(through(msg, PC2, how))
        np.testing.assert_array_equal(got, xyz.astype(np.float32))
        assert rgb is not None
        assert rgb[0].tolist() == [[255, 0, 0], [0, 255, 0], [0, 0, 255]]
        assert rgb[1].tolist() == [[0x12, 0x34, 0x56], [0, 0, 0], [255, 255, 255]]


def test_a_float32_rgb_field_holds_packed_bits() -> None:
    rec = np.zeros(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["z"] = 1.0
    rec["rgb"] = [0x00FF8000, 0x00010203]
    fields = [field("x", 0, 7), field("y", 4, 7), field("z", 8, 7), field("rgb", 12, 7)]
    _, rgb = pointcloud2_points(cloud_msg(fields, 1, 2, 16, 32, rec.tobytes()))
    assert rgb is not None and rgb.tolist() == [[255, 128, 0], [1, 2, 3]]


def test_float64_beyond_float32_and_infinities_are_no_return() -> None:
    rec = np.zeros(3, dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8")])
    rec["x"] = [1e300, np.inf, 1.0]
    fields = [field("x", 0, 8), field("y", 8, 8), field("z", 16, 8)]
    got, _ = pointcloud2_points(cloud_msg(fields, 1, 3, 24, 72, rec.tobytes()))
    assert np.isnan(got[:2, 0]).all() and got[2, 0] == 1.0


def test_float32_clouds_on_word_boundaries_read_as_their_fields_say(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import rbcdd.io.ros_messages as rm

    # x, y, z float32 at 8, 4, 16 (not in order), a 24-byte point, rows padded by 8 bytes,
    # infinities and NaNs among them, and the data starting off an 8-byte boundary
    height, width, point_step, row_step = 3, 5, 24, 5 * 24 + 8
    rng = np.random.default_rng(2)
    want = rng.normal(size=(height, width, 3)).astype(np.float32)
    want[0, 1, 2], want[2, 4, 0], want[1, 1] = np.inf, -np.inf, np.nan
    raw = np.frombuffer(rng.bytes(height * row_step), dtype=np.uint8).copy()
    for r in range(height):
        for c in range(width):
            at = r * row_step + c * point_step
            for value, offset in zip(want[r, c], (8, 4, 16), strict=True):  # x, y, z
                raw[at + offset : at + offset + 4] = np.frombuffer(
                    np.float32(value).tobytes(), np.uint8
                )
    fields = [field("y", 4, 7), field("x", 8, 7), field("z", 16, 7)]
    shifted = np.empty(len(raw) + 3, dtype=np.uint8)[3:]
    shifted[:] = raw
    expected = want.copy()
    expected[np.isinf(expected)] = np.nan
    for data in (raw, shifted):
        got, _ = pointcloud2_points(cloud_msg(fields, height, width, point_step, row_step, data))
        np.testing.assert_array_equal(got, expected)
    # the same through numpy's structured view, which other layouts take
    monkeypatch.setattr(rm, "_NATIVE", "?")
    got, _ = pointcloud2_points(cloud_msg(fields, height, width, point_step, row_step, shifted))
    np.testing.assert_array_equal(got, expected)


def test_an_empty_cloud_decodes_to_no_points() -> None:
    fields = [field("x", 0, 7), field("y", 4, 7), field("z", 8, 7)]
    got, rgb = pointcloud2_points(cloud_msg(fields, 1, 0, 16, 0, b""))
    assert got.shape == (0, 3) and rgb is None


def xyz_fields() -> list[Any]:
    return [field("x", 0, 7), field("y", 4, 7), field("z", 8, 7)]


@pytest.mark.parametrize(
    ("fields", "height", "width", "point_step", "row_step", "size", "match"),
    [
        ([field("x", 0, 7), field("y", 4, 7)], 1, 2, 16, 32, 32, "no z field .fields: x y"),
        (xyz_fields(), 2, 3, 16, 40, 96, "row_step 40 is shorter than width x point_step"),
        (xyz_fields(), 2, 3, 16, 48, 95, r"data is truncated: 95 of 96 bytes"),
        ([*xyz_fields(), field("rgb", 12, 8)], 1, 1, 16, 16, 16, "'rgb' .bytes 12-20. reaches"),
        ([*xyz_fields(), field("n", 8, 7, 3)], 1, 1, 16, 16, 16, "'n' .bytes 8-20. reaches"),
        ([*xyz_fields(), field("i", 12, 9)], 1, 1, 16, 16, 16, "unknown datatype 9"),
        ([field("x", 0, 7), field("y", 4, 7), field("z", 8, 3)], 1, 1, 16, 16, 16, "INT16"),
    ],
)
def test_malformed_clouds_are_refused(
    fields: list[Any],
    height: int,
    width: int,
    point_step: int,
    row_step: int,
    size: int,
    match: str,
) -> None:
    msg = cloud_msg(fields, height, width, point_step, row_step, bytes(size))
    with pytest.raises(ScanError, match=match):
        pointcloud2_points(msg)


def test_a_cloud_of_too_many_points_is_refused_before_reading(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(limits, "MAX_POINTS", 10)
    msg = cloud_msg(xyz_fields(), 4, 5, 16, 80, bytes(16 * 20))
    with pytest.raises(ScanError, match=r"20 points declared; the limit is 10"):
        pointcloud2_points(msg)


def test_encoding_refuses_points_of_the_wrong_shape() -> None:
    with pytest.raises(ScanError, match=r"\(H, W, 3\) or \(N, 3\)"):
        points_pointcloud2(np.zeros((4, 2)), None, "c", 0, HUMBLE)
    with pytest.raises(ScanError, match=r"rgb must have the points' shape"):
        points_pointcloud2(np.zeros((4, 3)), np.zeros((3, 3), np.uint8), "c", 0, HUMBLE)


# --------------------------------------------------------------------------------------------
# Image


def depth_scene() -> np.ndarray:
    """(5, 6) depths 0.5-4.5 m with a hole of no return."""
    depth = np.linspace(0.5, 4.5, 30, dtype=np.float32).reshape(5, 6)
    depth[1, 2] = np.nan
    return depth


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_16uc1_round_trips_to_the_millimetre(how: str) -> None:
    depth = depth_scene()
    msg = through(depth_image(depth, "16UC1", "cam", STAMP, HUMBLE), IMAGE, how)
    assert (msg.encoding, msg.step, msg.is_bigendian) == ("16UC1", 12, 0)
    got = image_depth(msg)
    assert got.dtype == np.float32 and got.shape == (5, 6)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(depth))
    np.testing.assert_allclose(got, depth, atol=0.0005 + 1e-6)


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_32fc1_round_trips_exactly(how: str) -> None:
    depth = depth_scene()
    msg = through(depth_image(depth, "32FC1", "cam", STAMP, HUMBLE), IMAGE, how)
    assert (msg.encoding, msg.step) == ("32FC1", 24)
    np.testing.assert_array_equal(image_depth(msg), depth)


def image_msg(encoding: str, height: int, width: int, step: int, data: bytes, big: bool) -> Any:
    return T[IMAGE](
        header=header(),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(big),
        step=step,
        data=np.frombuffer(data, dtype=np.uint8),
    )


@pytest.mark.parametrize("encoding", ["16UC1", "mono16"])
def test_big_endian_16uc1_with_padded_rows(encoding: str) -> None:
    mm = np.array([[1000, 0, 2500], [65535, 1, 1234]], dtype=">u2")
    data = b"".join(row.tobytes() + b"\xff" * 4 for row in mm)  # step 10 for 6 bytes a row
    got = image_depth(image_msg(encoding, 2, 3, 10, data, big=True))
    expected = np.array([[1.0, np.nan, 2.5], [65.535, 0.001, 1.234]], dtype=np.float32)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert np.isnan(got[0, 1])


def test_big_endian_32fc1_with_padded_rows_and_no_returns() -> None:
    metres = np.array([[1.5, 0.0, np.nan], [np.inf, -1.0, 3.25]], dtype=">f4")
    data = b"".join(row.tobytes() + b"\x00" * 8 for row in metres)
    for how in SERIALIZATIONS:
        got = image_depth(through(image_msg("32FC1", 2, 3, 20, data, big=True), IMAGE, how))
        assert got[0, 0] == 1.5 and got[1, 2] == 3.25
        assert np.isnan(got[[0, 0, 1, 1], [1, 2, 0, 1]]).all()


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        (image_msg("rgb8", 1, 1, 3, bytes(3), False), "encoding 'rgb8' is not a depth image"),
        (image_msg("16UC1", 2, 3, 5, bytes(10), False), "step 5 is shorter than a row of 3"),
        (image_msg("32FC1", 2, 3, 12, bytes(23), False), "truncated: 23 of 24 bytes"),
    ],
)
def test_malformed_images_are_refused(msg: Any, match: str) -> None:
    with pytest.raises(ScanError, match=match):
        image_depth(msg)


def test_an_image_of_too_many_pixels_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(limits, "MAX_POINTS", 5)
    with pytest.raises(ScanError, match=r"6 pixels declared"):
        image_depth(image_msg("16UC1", 2, 3, 6, bytes(12), False))


def test_a_stamp_beyond_a_ros_time_is_refused() -> None:
    with pytest.raises(ValueError, match="beyond what a ROS time holds"):
        depth_image(depth_scene(), "16UC1", "cam", 2**31 * 10**9, HUMBLE)


def test_encoding_an_image_refuses_what_is_not_depth() -> None:
    with pytest.raises(ScanError, match=r"'bgr8' is not a depth image"):
        depth_image(depth_scene(), "bgr8", "cam", 0, HUMBLE)
    with pytest.raises(ScanError, match=r"must be \(H, W\)"):
        depth_image(np.zeros(4), "16UC1", "cam", 0, HUMBLE)
    with pytest.raises(ScanError, match=r"non-empty \(H, W\) array"):
        depth_compressed(np.zeros((0, 3)), "16UC1", "cam", 0, HUMBLE)
    with pytest.raises(ScanError, match=r"'8UC1' is not a depth image"):
        depth_compressed(depth_scene(), "8UC1", "cam", 0, HUMBLE)


# --------------------------------------------------------------------------------------------
# compressedDepth

A_DEFAULT, B_DEFAULT = 10100.0, -1009.0


def compressed_msg(fmt: str, data: bytes) -> Any:
    return T[COMPRESSED](header=header(), format=fmt, data=np.frombuffer(data, dtype=np.uint8))


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_compressed_16uc1_round_trips_to_the_millimetre(how: str) -> None:
    depth = depth_scene()
    msg = through(depth_compressed(depth, "16UC1", "cam", STAMP, HUMBLE), COMPRESSED, how)
    assert msg.format == "16UC1; compressedDepth png"
    assert struct.unpack("<iff", bytes(msg.data[:12])) == (0, 0.0, 0.0)
    got = compressed_depth(msg)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(depth))
    np.testing.assert_allclose(got, depth, atol=0.0005 + 1e-6)


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_compressed_32fc1_round_trips_within_its_quantization(how: str) -> None:
    depth = np.linspace(0.2, 9.9, 48, dtype=np.float32).reshape(6, 8)
    depth[0, 0] = np.nan
    depth[0, 1] = 12.0  # beyond depth_max: no return
    depth[0, 2] = 0.1  # nearer than the 16-bit code holds: no return
    msg = through(depth_compressed(depth, "32FC1", "cam", STAMP, HUMBLE), COMPRESSED, how)
    assert msg.format == "32FC1; compressedDepth png"
    assert struct.unpack("<iff", bytes(msg.data[:12])) == (0, A_DEFAULT, B_DEFAULT)
    got = compressed_depth(msg)
    assert np.isnan(got[0, :3]).all()
    ok = ~np.isnan(got)
    assert ok.sum() == 45
    half_step = depth[ok].astype(np.float64) ** 2 / A_DEFAULT / 2
    assert (np.abs(got[ok] - depth[ok]) <= half_step * 1.01 + 1e-6).all()
    two_metres = depth_compressed(np.full((1, 1), 2.0), "32FC1", "c", 0, HUMBLE)
    assert abs(float(compressed_depth(two_metres)[0, 0]) - 2.0) < 0.001


def test_compressed_32fc1_known_answer() -> None:
    # q = a / d + b: 4041 is 2 m, 1 is depth_max (10 m), 0 no return
    q = np.array([[4041, 1, 0]], dtype=np.uint16)
    data = struct.pack("<iff", 0, A_DEFAULT, B_DEFAULT) + encode_depth_png(q)
    got = compressed_depth(compressed_msg("32FC1; compressedDepth png", data))
    assert got[0, 0] == pytest.approx(2.0) and got[0, 1] == pytest.approx(10.0)
    assert np.isnan(got[0, 2])


def test_the_older_format_without_png_decodes() -> None:
    mm = np.array([[1500, 0]], dtype=np.uint16)
    data = struct.pack("<iff", 0, 0, 0) + encode_depth_png(mm)
    got = compressed_depth(compressed_msg("16UC1; compressedDepth", data))
    assert got[0, 0] == pytest.approx(1.5) and np.isnan(got[0, 1])


def test_the_earliest_format_of_the_encoding_alone_decodes() -> None:
    q = np.array([[4041, 0]], dtype=np.uint16)
    data = struct.pack("<iff", 0, A_DEFAULT, B_DEFAULT) + encode_depth_png(q)
    got = compressed_depth(compressed_msg("32FC1", data))
    assert got[0, 0] == pytest.approx(2.0) and np.isnan(got[0, 1])


def test_a_16bit_png_through_the_plain_compressed_transport_is_depth() -> None:
    mm = np.array([[1500, 0, 3000]], dtype=np.uint16)
    got = compressed_depth(compressed_msg("16UC1; png compressed mono16", encode_depth_png(mm)))
    assert got[0, 0] == pytest.approx(1.5) and got[0, 2] == pytest.approx(3.0)
    assert np.isnan(got[0, 1])


@pytest.mark.parametrize(
    ("fmt", "data"),
    [
        ("jpeg", b"\xff\xd8\xff\xe0" + bytes(100)),
        ("bgr8; jpeg compressed bgr8", b"\xff\xd8\xff\xe0" + bytes(100)),
        ("rgb8; png compressed rgb8", forged_png(4, 4, 8, 2)),
        ("16UC1; png compressed mono8", forged_png(4, 4, 8, 0)),
    ],
)
def test_a_lossy_colour_compression_is_refused_with_the_reason(fmt: str, data: bytes) -> None:
    with pytest.raises(ScanError) as info:
        compressed_depth(compressed_msg(fmt, data))
    message = str(info.value)
    assert "lossy" in message and "does not carry depth" in message
    assert "compressedDepth" in message and fmt in message


def good_compressed() -> bytes:
    return bytes(depth_compressed(depth_scene(), "16UC1", "c", 0, HUMBLE).data)


@pytest.mark.parametrize(
    ("fmt", "data", "match"),
    [
        ("16UC1; compressedDepth png", good_compressed()[:60], "corrupt or truncated"),
        ("16UC1; compressedDepth png", good_compressed()[:12], "truncated: 12 bytes"),
        ("16UC1; compressedDepth png", bytes(12) + b"GIF89a" + bytes(30), "holds no PNG"),
        ("16UC1; compressedDepth rvl", good_compressed(), "codec 'rvl' is not supported"),
        ("8UC1; compressedDepth png", good_compressed(), "'8UC1' is not a depth image"),
        ("compressedDepth png", good_compressed(), "'compressedDepth png' is not a depth"),
        ("32FC1; compressedDepth png", bytes(12) + good_compressed()[12:], "a = 0.0"),
        (
            "16UC1; compressedDepth png",
            bytes(12) + forged_png(4, 4, 8, 2),
            "is 8-bit RGB; a depth image is a 16-bit single-channel PNG",
        ),
    ],
)
def test_malformed_compressed_depth_is_refused(fmt: str, data: bytes, match: str) -> None:
    with pytest.raises(ScanError, match=match):
        compressed_depth(compressed_msg(fmt, data))


def test_a_png_bomb_is_refused_from_its_header(monkeypatch: pytest.MonkeyPatch) -> None:
    import PIL.Image

    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("the bomb was decoded")

    monkeypatch.setattr(PIL.Image, "open", never)
    bomb = bytes(12) + forged_png(100_000, 100_000)
    assert len(bomb) < 200
    with pytest.raises(ScanError, match=r"100000 x 100000 pixels need \d+ MiB to decode"):
        compressed_depth(compressed_msg("16UC1; compressedDepth png", bomb))


# --------------------------------------------------------------------------------------------
# CameraInfo

INTR = Intrinsics(525.0, 520.0, 319.5, 239.5, 640, 480)


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_camera_info_round_trips_with_ros2_k(how: str) -> None:
    msg = through(intrinsics_camera_info(INTR, "cam", STAMP, HUMBLE), CAMERA_INFO, how)
    assert list(msg.k) == [525.0, 0, 319.5, 0, 520.0, 239.5, 0, 0, 1]
    assert list(msg.p) == [525.0, 0, 319.5, 0, 0, 520.0, 239.5, 0, 0, 0, 1, 0]
    assert camera_info_intrinsics(msg) == INTR


def test_camera_info_of_a_ros1_store_reads_its_capital_k() -> None:
    noetic = get_typestore(Stores.ROS1_NOETIC)
    msg = through(intrinsics_camera_info(INTR, "cam", STAMP, noetic), CAMERA_INFO, "ros1", noetic)
    assert hasattr(msg, "K") and not hasattr(msg, "k")
    assert camera_info_intrinsics(msg) == INTR


def test_an_uncalibrated_camera_info_is_refused() -> None:
    msg = intrinsics_camera_info(INTR, "cam", STAMP, HUMBLE)
    msg.k = np.zeros(9)
    with pytest.raises(ScanError, match=r"all zeros: the camera is uncalibrated"):
        camera_info_intrinsics(msg)
    msg.k = np.array([525.0, 0, 319.5, 0, 520.0, 239.5, 0, 0, 1])
    msg.width = 0
    with pytest.raises(ScanError, match=r"CameraInfo: intrinsics: width must be in 1..10000"):
        camera_info_intrinsics(msg)


# --------------------------------------------------------------------------------------------
# TF and odometry

CAMERA = StampedTransform(
    "base_link", "camera_optical", STAMP, (0.2, 0.0, 1.1), (-0.5, 0.5, -0.5, 0.5)
)
ODOM = StampedTransform("odom", "base_link", STAMP + 10, (1.0, -2.0, 0.0), (0, 0, 0.6, 0.8))


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_tf_messages_round_trip(how: str) -> None:
    msg = through(tf_message([CAMERA, ODOM], HUMBLE), TF, how)
    assert tf_transforms(msg) == [CAMERA, ODOM]


def test_tf_through_a_ros1_store_with_tf2_msgs_registered() -> None:
    noetic = get_typestore(Stores.ROS1_NOETIC)
    noetic.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    msg = through(tf_message([CAMERA, ODOM], noetic), TF, "ros1", noetic)
    assert tf_transforms(msg) == [CAMERA, ODOM]


def test_tf_frame_ids_lose_a_leading_slash() -> None:
    msg = tf_message([StampedTransform("/odom", "/base_link", 5, (0, 0, 0), (0, 0, 0, 1))], HUMBLE)
    (t,) = tf_transforms(msg)
    assert (t.parent, t.child, t.stamp_ns) == ("odom", "base_link", 5)


def test_tf_with_an_empty_frame_or_a_zero_quaternion_is_refused() -> None:
    msg = tf_message([ODOM], HUMBLE)
    msg.transforms[0].child_frame_id = ""
    with pytest.raises(ScanError, match=r"empty frame id"):
        tf_transforms(msg)
    msg = tf_message([ODOM], HUMBLE)
    rotation = msg.transforms[0].transform.rotation
    rotation.x = rotation.y = rotation.z = rotation.w = 0.0
    with pytest.raises(ScanError, match=r"'odom' -> 'base_link': rotation is a zero quaternion"):
        tf_transforms(msg)
    with pytest.raises(ScanError, match=r"translation must be three finite numbers"):
        StampedTransform("a", "b", 0, (0, np.nan, 0), (0, 0, 0, 1))


@pytest.mark.parametrize("how", SERIALIZATIONS)
def test_odometry_round_trips(how: str) -> None:
    msg = through(odometry_message(ODOM, HUMBLE), ODOMETRY, how)
    assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
    assert not np.any(msg.pose.covariance) and msg.twist.twist.linear.x == 0.0
    assert odometry_transform(msg) == ODOM
    msg.child_frame_id = ""
    with pytest.raises(ScanError, match=r"Odometry has an empty frame id"):
        odometry_transform(msg)


def test_a_transform_matrix_is_t_parent_child() -> None:
    # a quarter turn about z, 1 m along x: the child's x axis is the parent's y
    s = np.sqrt(0.5)
    m = StampedTransform("p", "c", 0, (1.0, 0.0, 0.0), (0.0, 0.0, s, s)).matrix()
    np.testing.assert_allclose(m @ [1.0, 0.0, 0.0, 1.0], [1.0, 1.0, 0.0, 1.0], atol=1e-12)
    # a quaternion that is not unit is normalized
    m2 = StampedTransform("p", "c", 0, (1.0, 0.0, 0.0), (0.0, 0.0, 2.0, 2.0)).matrix()
    np.testing.assert_allclose(m2, m, atol=1e-12)


def test_encoding_for_a_store_without_the_type_says_what_to_register() -> None:
    with pytest.raises(ValueError, match=r"no tf2_msgs/msg/TFMessage; register"):
        tf_message([ODOM], get_typestore(Stores.ROS1_NOETIC))


def test_every_encoder_builds_ros1_noetic_messages() -> None:
    # what a ROS1 bag writer uses: Noetic's own definitions (a Header with seq, CameraInfo.K),
    # with tf2_msgs registered as the writer does
    noetic = get_typestore(Stores.ROS1_NOETIC)
    noetic.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    pts, rgb = organized_cloud()
    depth = depth_scene()
    cloud = through(points_pointcloud2(pts, rgb, "cam", STAMP, noetic), PC2, "ros1", noetic)
    np.testing.assert_array_equal(pointcloud2_points(cloud)[0], pts)
    image = through(depth_image(depth, "32FC1", "cam", STAMP, noetic), IMAGE, "ros1", noetic)
    np.testing.assert_array_equal(image_depth(image), depth)
    packed = depth_compressed(depth, "16UC1", "cam", STAMP, noetic)
    got = compressed_depth(through(packed, COMPRESSED, "ros1", noetic))
    np.testing.assert_allclose(got, depth, atol=0.0005 + 1e-6)
    odometry = through(odometry_message(ODOM, noetic), ODOMETRY, "ros1", noetic)
    assert odometry_transform(odometry) == ODOM
    assert all(m.header.seq == 0 for m in (cloud, image, odometry))
