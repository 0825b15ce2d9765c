"""Tests of :mod:`rbcdd.io.depth`: intrinsics, back-projection to known points, depth PNGs in
millimetres and TUM's fifths of a millimetre, colour images, TUM RGB-D and plain PNG folders,
the ROS calibration YAML, and every refusal (a PNG bomb before it is decoded)."""

from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import rbcdd.io.depth as depth_mod
from rbcdd.errors import ParamError, ScanError
from rbcdd.io.depth import (
    TUM_DEPTH_SCALE,
    TUM_INTRINSICS,
    DepthFrame,
    Intrinsics,
    PngHeader,
    backproject,
    parse_intrinsics,
    png_frames,
    png_header,
    read_camera_info_yaml,
    read_colour,
    read_depth_png,
    tum_frames,
    write_depth_png,
)
from rbcdd.scan import optical_to_body

INTR = Intrinsics(500.0, 400.0, 3.5, 2.0, 8, 5)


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
# intrinsics


def test_tum_constants() -> None:
    assert TUM_INTRINSICS == Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
    assert TUM_DEPTH_SCALE == 5000.0


def test_intrinsics_matrix() -> None:
    np.testing.assert_array_equal(INTR.matrix(), [[500, 0, 3.5], [0, 400, 2.0], [0, 0, 1]])


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((0.0, 1.0, 0.0, 0.0, 10, 10), "focal length fx must be positive"),
        ((1.0, -1.0, 0.0, 0.0, 10, 10), "focal length fy must be positive"),
        ((1.0, 1.0, float("nan"), 0.0, 10, 10), "cx must be finite"),
        ((1.0, 1.0, 0.0, 0.0, 0, 10), "width must be in 1..10000"),
        ((1.0, 1.0, 0.0, 0.0, 10, 10001), "height must be in 1..10000"),
        ((1.0, 1.0, 0.0, 0.0, 10.5, 10), "width must be a whole number"),
        ((True, 1.0, 0.0, 0.0, 10, 10), "fx must be a number"),
    ],
)
def test_intrinsics_out_of_range_are_refused(args: tuple, match: str) -> None:
    with pytest.raises(ScanError, match=match):
        Intrinsics(*args)


def test_parse_intrinsics() -> None:
    assert parse_intrinsics("525, 525,319.5,239.5", 640, 480) == TUM_INTRINSICS
    with pytest.raises(ScanError, match=r"'525,525,319.5' must be four numbers .* got 3 values"):
        parse_intrinsics("525,525,319.5", 640, 480)
    with pytest.raises(ScanError, match=r"'a,b,c,d' must be four numbers fx,fy,cx,cy"):
        parse_intrinsics("a,b,c,d", 640, 480)
    with pytest.raises(ScanError, match=r"fx must be positive"):
        parse_intrinsics("-1,525,319.5,239.5", 640, 480)


# --------------------------------------------------------------------------------------------
# back-projection


def test_a_plane_at_two_metres_back_projects_to_z_two() -> None:
    depth = np.full((5, 8), 2.0)
    pts = backproject(depth, INTR)
    assert pts.shape == (5, 8, 3) and pts.dtype == np.float32
    np.testing.assert_array_equal(pts[..., 2], 2.0)
    # corners: x = (u - cx) z / fx, y = (v - cy) z / fy
    np.testing.assert_allclose(pts[0, 0], [-3.5 * 2 / 500, -2.0 * 2 / 400, 2.0], rtol=1e-6)
    np.testing.assert_allclose(pts[4, 7], [3.5 * 2 / 500, 2.0 * 2 / 400, 2.0], rtol=1e-6)
    np.testing.assert_allclose(pts[2, 0], [-0.014, 0.0, 2.0], rtol=1e-6)
    # in the body frame it is a wall 2 m ahead, the first column on the left (+y)
    body = optical_to_body(pts)
    np.testing.assert_array_equal(body[..., 0], 2.0)
    assert body[2, 0, 1] > 0 > body[2, 7, 1]


def test_no_return_back_projects_to_nan() -> None:
    depth = np.full((5, 8), 1.0)
    depth[0, 0], depth[1, 1], depth[2, 2], depth[3, 3] = np.nan, 0.0, -1.0, np.inf
    pts = backproject(depth, INTR)
    bad = np.isnan(pts).all(axis=-1)
    assert bad.sum() == 4 and bad[0, 0] and bad[1, 1] and bad[2, 2] and bad[3, 3]
    assert not np.isnan(pts[~bad]).any()


@settings(max_examples=25, deadline=None)
@given(
    st.floats(100, 1000),
    st.floats(100, 1000),
    st.floats(0, 8),
    st.floats(0, 5),
    st.floats(0.3, 10),
)
def test_back_projected_points_project_to_their_pixels(
    fx: float, fy: float, cx: float, cy: float, z: float
) -> None:
    intr = Intrinsics(fx, fy, cx, cy, 8, 5)
    pts = backproject(np.full((5, 8), z), intr).astype(np.float64)
    u = fx * pts[..., 0] / pts[..., 2] + cx
    v = fy * pts[..., 1] / pts[..., 2] + cy
    np.testing.assert_allclose(u, np.broadcast_to(np.arange(8), (5, 8)), atol=1e-3)
    np.testing.assert_allclose(v, np.broadcast_to(np.arange(5)[:, None], (5, 8)), atol=1e-3)


def test_backproject_refuses_an_image_of_another_size() -> None:
    with pytest.raises(
        ScanError, match=r"depth image is 7 x 5 pixels; the intrinsics are for 8 x 5"
    ):
        backproject(np.ones((5, 7)), INTR)
    with pytest.raises(ScanError, match=r"must be \(H, W\)"):
        backproject(np.ones((5, 8, 1)), INTR)


# --------------------------------------------------------------------------------------------
# depth PNGs and colour images


@pytest.mark.parametrize("scale", [1000.0, 5000.0])
def test_depth_png_round_trips(tmp_path: Path, scale: float) -> None:
    depth = np.linspace(0.4, 6.0, 40, dtype=np.float32).reshape(5, 8)
    depth[1, 1] = np.nan
    depth[2, 2] = 0.0
    path = tmp_path / "d.png"
    write_depth_png(path, depth, scale=scale)
    raw = np.asarray(Image.open(path))
    assert raw.dtype == np.uint16 and raw[0, 0] == round(0.4 * scale)
    assert raw[1, 1] == 0 and raw[2, 2] == 0
    got = read_depth_png(path, scale=scale)
    assert got.dtype == np.float32 and got.shape == (5, 8)
    assert np.isnan(got[1, 1]) and np.isnan(got[2, 2])
    ok = ~np.isnan(got)
    np.testing.assert_allclose(got[ok], depth[ok], atol=0.5 / scale + 1e-6)


def test_depths_beyond_16_bits_are_written_as_no_return(tmp_path: Path) -> None:
    path = tmp_path / "far.png"
    write_depth_png(path, np.array([[13.2, 13.0]]), scale=5000.0)  # 65535 / 5000 = 13.107 m
    got = read_depth_png(path, scale=5000.0)
    assert np.isnan(got[0, 0]) and got[0, 1] == pytest.approx(13.0)


@pytest.mark.parametrize(
    ("mode", "shape", "found"),
    [
        ("RGB", (4, 4, 3), "8-bit RGB"),
        ("L", (4, 4), "8-bit greyscale"),
        ("RGBA", (4, 4, 4), "8-bit RGBA"),
    ],
)
def test_a_depth_png_that_is_not_16_bit_greyscale_is_refused(
    tmp_path: Path, mode: str, shape: tuple[int, ...], found: str
) -> None:
    path = tmp_path / "colour.png"
    Image.fromarray(np.zeros(shape, np.uint8), mode=mode).save(path)
    with pytest.raises(ScanError, match=f"colour.png is {found}; a depth image is a 16-bit"):
        read_depth_png(path)


def test_a_depth_file_that_is_not_a_png_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "d.png"
    path.write_bytes(b"GIF89a" + bytes(40))
    with pytest.raises(ScanError, match=r"depth image d.png is not a PNG"):
        read_depth_png(path)
    with pytest.raises(ScanError, match=r"cannot read missing.png"):
        read_depth_png(tmp_path / "missing.png")


def test_a_truncated_depth_png_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "d.png"
    write_depth_png(path, np.linspace(0.5, 3, 400).reshape(20, 20))
    path.write_bytes(path.read_bytes()[:60])
    with pytest.raises(ScanError, match=r"d.png is corrupt or truncated"):
        read_depth_png(path)


def test_a_depth_png_bomb_is_refused_before_decoding(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def never(*args: object, **kwargs: object) -> None:
        raise AssertionError("the bomb was decoded")

    monkeypatch.setattr(Image, "open", never)
    path = tmp_path / "bomb.png"
    path.write_bytes(forged_png(100_000, 100_000))
    with pytest.raises(ScanError, match=r"100000 x 100000 pixels need \d+ MiB to decode"):
        read_depth_png(path)
    path.write_bytes(forged_png(100_000, 100_000, 8, 6))
    with pytest.raises(ScanError, match=r"100000 x 100000 pixels need \d+ MiB to decode"):
        read_colour(path)


def test_png_headers_that_are_cut_or_empty_are_refused() -> None:
    with pytest.raises(ScanError, match="no PNG signature"):
        png_header(b"GIF89a")
    with pytest.raises(ScanError, match=r"no IHDR chunk"):
        png_header(forged_png(4, 4)[:20])
    with pytest.raises(ScanError, match=r"declares an empty picture \(0 x 4\)"):
        png_header(forged_png(0, 4))
    assert png_header(forged_png(3, 2, 8, 6)) == PngHeader(3, 2, 8, 6)


def test_writing_a_depth_png_refuses_what_is_not_an_image(tmp_path: Path) -> None:
    with pytest.raises(ScanError, match=r"non-empty \(H, W\) array; got shape \(3,\)"):
        write_depth_png(tmp_path / "d.png", np.ones(3))


def test_a_depth_scale_that_is_not_positive_is_refused(tmp_path: Path) -> None:
    for scale in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(ParamError, match=r"depth scale must be"):
            read_depth_png(tmp_path / "d.png", scale=scale)


def test_read_colour(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (6, 7, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "rgb.png")
    np.testing.assert_array_equal(read_colour(tmp_path / "rgb.png"), rgb)
    rgba = np.concatenate([rgb, np.full((6, 7, 1), 7, np.uint8)], axis=2)
    Image.fromarray(rgba).save(tmp_path / "rgba.png")
    np.testing.assert_array_equal(read_colour(tmp_path / "rgba.png"), rgb)
    grey = rgb[..., 0]
    Image.fromarray(grey).save(tmp_path / "grey.png")
    np.testing.assert_array_equal(read_colour(tmp_path / "grey.png"), np.stack([grey] * 3, -1))
    flat = np.full((16, 16, 3), [200, 100, 50], np.uint8)
    Image.fromarray(flat).save(tmp_path / "c.jpg", quality=95)
    got = read_colour(tmp_path / "c.jpg")
    assert got.shape == (16, 16, 3) and got.dtype == np.uint8
    assert np.abs(got.astype(int) - flat).max() <= 3  # jpeg is lossy


def test_read_colour_refuses_depth_and_what_is_no_image(tmp_path: Path) -> None:
    write_depth_png(tmp_path / "d.png", np.ones((3, 3)))
    with pytest.raises(ScanError, match=r"16-bit greyscale PNG; colour images are 8-bit"):
        read_colour(tmp_path / "d.png")
    (tmp_path / "x.png").write_bytes(b"not an image at all")
    with pytest.raises(ScanError, match=r"neither a PNG nor a JPEG"):
        read_colour(tmp_path / "x.png")
    (tmp_path / "t.jpg").write_bytes(b"\xff\xd8\xff" + bytes(10))
    with pytest.raises(ScanError, match=r"t.jpg is corrupt or truncated"):
        read_colour(tmp_path / "t.jpg")


# --------------------------------------------------------------------------------------------
# TUM RGB-D and plain folders


def tum_folder(root: Path, depth: list[str], rgb: list[str] | None) -> Path:
    """A TUM sequence folder listing ``depth`` and ``rgb`` stamps (seconds, as text)."""
    (root / "depth").mkdir(parents=True)
    (root / "rgb").mkdir()
    lines = ["# depth maps", "# file: 'rgbd_dataset_test.bag'", "# timestamp filename"]
    for stamp in depth:
        write_depth_png(root / "depth" / f"{stamp}.png", np.ones((2, 2)), scale=TUM_DEPTH_SCALE)
        lines.append(f"{stamp} depth/{stamp}.png")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    if rgb is not None:
        lines = ["# color images", "# timestamp filename"]
        for stamp in rgb:
            Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(root / "rgb" / f"{stamp}.png")
            lines.append(f"{stamp} rgb/{stamp}.png")
        (root / "rgb.txt").write_text("\n".join(lines) + "\n")
    return root


def test_tum_frames_pair_each_depth_with_the_nearest_colour_within_20_ms(
    tmp_path: Path,
) -> None:
    root = tum_folder(
        tmp_path / "seq",
        ["1305031102.160407", "1305031102.194330", "1305031102.300000", "1305031102.100000"],
        ["1305031102.175290", "1305031102.211214", "1305031102.150000"],
    )
    frames = tum_frames(root)
    assert [f.stamp_ns for f in frames] == [
        1305031102_100000000,
        1305031102_160407000,
        1305031102_194330000,
        1305031102_300000000,
    ]
    assert frames[1] == DepthFrame(
        1305031102_160407000,
        root / "depth" / "1305031102.160407.png",
        root / "rgb" / "1305031102.150000.png",  # 10.4 ms before; 14.9 ms after is further
    )
    assert frames[2].rgb == root / "rgb" / "1305031102.211214.png"  # 16.9 ms
    assert frames[0].rgb is None  # 50 ms to the nearest
    assert frames[3].rgb is None
    assert read_depth_png(frames[0].depth, TUM_DEPTH_SCALE)[0, 0] == 1.0


def test_a_tum_folder_without_rgb_txt_gives_frames_without_colour(tmp_path: Path) -> None:
    frames = tum_frames(tum_folder(tmp_path / "seq", ["1.0", "2.5"], None))
    assert [(f.stamp_ns, f.rgb) for f in frames] == [(1_000_000_000, None), (2_500_000_000, None)]


def test_malformed_tum_folders_are_refused(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(ScanError, match=r"empty is not a TUM RGB-D folder: it has no depth.txt"):
        tum_frames(tmp_path / "empty")
    root = tum_folder(tmp_path / "a", ["1.0"], ["1.0"])
    (root / "depth.txt").write_text("# only comments\n")
    with pytest.raises(ScanError, match=r"depth.txt lists no depth images"):
        tum_frames(root)
    (root / "depth.txt").write_text("1.0 depth/1.0.png\nnonsense\n")
    with pytest.raises(ScanError, match=r"depth.txt line 2 is not 'timestamp filename'"):
        tum_frames(root)
    (root / "depth.txt").write_text("1.0 depth/1.0.png\nabc depth/1.0.png\n")
    with pytest.raises(ScanError, match=r"depth.txt line 2 is not 'timestamp filename'"):
        tum_frames(root)
    (root / "depth.txt").write_text("1.0 depth/1.0.png\n2.0 depth/2.0.png\n")
    with pytest.raises(
        ScanError, match=r"depth.txt line 2 lists 'depth/2.0.png', which is missing"
    ):
        tum_frames(root)
    (root / "depth.txt").write_text("1.0 depth/1.0.png\n")
    (root / "rgb.txt").write_text("1.0 rgb/gone.png\n")
    with pytest.raises(ScanError, match=r"rgb.txt line 1 lists 'rgb/gone.png', which is missing"):
        tum_frames(root)
    write_depth_png(tmp_path / "outside.png", np.ones((2, 2)))
    (root / "rgb.txt").write_text("1.0 ../outside.png\n")
    with pytest.raises(ScanError, match=r"lists '../outside.png', outside the folder"):
        tum_frames(root)


def test_a_frame_list_too_large_or_not_text_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    root = tum_folder(tmp_path / "seq", ["1.0"], None)
    (root / "depth.txt").write_bytes(b"1.0 depth/\xff.png\n")
    with pytest.raises(ScanError, match=r"depth.txt is not UTF-8 text"):
        tum_frames(root)
    monkeypatch.setattr(depth_mod, "MAX_LIST_BYTES", 4)
    (root / "depth.txt").write_text("1.0 depth/1.0.png\n")
    with pytest.raises(ScanError, match=r"depth.txt is 18 bytes; at most 0 MiB is read"):
        tum_frames(root)


def test_png_frames_are_sorted_by_name_with_their_index_as_stamp(tmp_path: Path) -> None:
    for name in ("b.png", "a.PNG", "c.png"):
        write_depth_png(tmp_path / name, np.ones((2, 2)))
    (tmp_path / "notes.txt").write_text("not a frame")
    frames = png_frames(tmp_path)
    assert frames == [
        DepthFrame(0, tmp_path / "a.PNG", None),
        DepthFrame(1, tmp_path / "b.png", None),
        DepthFrame(2, tmp_path / "c.png", None),
    ]
    (tmp_path / "none").mkdir()
    with pytest.raises(ScanError, match=r"none holds no PNG files"):
        png_frames(tmp_path / "none")
    with pytest.raises(ScanError, match=r"notes.txt is not a folder"):
        png_frames(tmp_path / "notes.txt")


# --------------------------------------------------------------------------------------------
# camera calibration YAML

CALIBRATION = """\
image_width: 640
image_height: 480
camera_name: depth_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [570.3422, 0, 319.5, 0, 570.3422, 239.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.05, -0.1, 0.001, 0, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [570.3422, 0, 319.5, 0, 0, 570.3422, 239.5, 0, 0, 0, 1, 0]
"""
K_TEXT = "[570.3422, 0, 319.5, 0, 570.3422, 239.5, 0, 0, 1]"


def test_read_camera_info_yaml(tmp_path: Path) -> None:
    path = tmp_path / "depth.yaml"
    path.write_text(CALIBRATION)
    # the distortion is not zero: the pinhole K is what is used
    assert read_camera_info_yaml(path) == Intrinsics(570.3422, 570.3422, 319.5, 239.5, 640, 480)


def test_read_camera_info_yaml_without_pyyaml(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # PyYAML comes with the dask extra only; ruamel.yaml (rosbags') reads the file then
    monkeypatch.setitem(sys.modules, "yaml", None)
    path = tmp_path / "depth.yaml"
    path.write_text(CALIBRATION)
    assert read_camera_info_yaml(path) == Intrinsics(570.3422, 570.3422, 319.5, 239.5, 640, 480)
    path.write_text("camera_matrix: [1, 2\n")
    with pytest.raises(ScanError, match=r"depth.yaml is not valid YAML: "):
        read_camera_info_yaml(path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (CALIBRATION.replace("image_height: 480\n", ""), "has no image_height"),
        (
            CALIBRATION.replace(f"rows: 3\n  cols: 3\n  data: {K_TEXT}", "rows: 2"),
            "have rows, cols",
        ),
        (
            CALIBRATION.replace(
                f"rows: 3\n  cols: 3\n  data: {K_TEXT}", f"rows: 2\n  data: {K_TEXT}"
            ),
            "must be 3 x 3",
        ),
        (CALIBRATION.replace(K_TEXT, "[0, 0, 0, 0, 0, 0, 0, 0, 0]"), "all zeros .uncalibrated."),
        (CALIBRATION.replace(K_TEXT, "[570.3422, 0, 319.5]"), "must be nine numbers"),
        (CALIBRATION.replace("image_width: 640", "image_width: -640"), "width must be in 1..10000"),
        ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 3\n", "is not valid YAML"),
        ("- just\n- a list\n", "must hold a YAML mapping"),
    ],
)
def test_malformed_camera_calibrations_are_refused(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "cam.yaml"
    path.write_text(text)
    with pytest.raises(ScanError, match=f"camera calibration cam.yaml.*{match}"):
        read_camera_info_yaml(path)


def test_a_camera_calibration_too_large_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(depth_mod, "MAX_CALIBRATION_BYTES", 100)
    path = tmp_path / "cam.yaml"
    path.write_text(CALIBRATION)
    with pytest.raises(ScanError, match=r"cam.yaml is \d+ bytes; at most 0 kB is read"):
        read_camera_info_yaml(path)
    with pytest.raises(ScanError, match=r"cannot read camera calibration gone.yaml"):
        read_camera_info_yaml(tmp_path / "gone.yaml")
