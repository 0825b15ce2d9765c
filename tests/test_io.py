"""Tests of :mod:`rbcdd.scan`: readers, writers, frames, sidecars and every refusal."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from pypcd4 import Encoding, PointCloud

import rbcdd.io.arrays as arrays_mod
from benchmarks.bad_inputs import pcd_header as header
from rbcdd.errors import ScanError
from rbcdd.io import load_scan, make_scan, write_scan
from rbcdd.io.arrays import MAX_ABS_COORD_M, MIN_VALID_POINTS
from rbcdd.io.limits import MAX_POINTS
from rbcdd.scan import Scan, body_to_frame, body_to_optical, optical_to_body

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT / "assets" / "real"
REAL_SCANS = ("office1", "capture0001", "capture0005", "five_people")
ENCODINGS = ("ascii", "binary", "binary_compressed")


# --------------------------------------------------------------------------------------------
# known clouds and writers


def cloud(n: int = 300, seed: int = 0) -> np.ndarray:
    """(n, 3) float32 points 1-4 m ahead in the body frame, all distinct."""
    rng = np.random.default_rng(seed)
    return rng.uniform([1.0, -1.5, -1.0], [4.0, 1.5, 1.5], (n, 3)).astype(np.float32)


def organized(h: int = 12, w: int = 16, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """An (h, w, 3) float32 grid with NaN (no return) at known pixels, and that NaN mask."""
    pts = cloud(h * w, seed).reshape(h, w, 3)
    mask = np.zeros((h, w), dtype=bool)
    mask[0, :] = True  # a whole row without returns, as at the top of a Kinect frame
    mask[5, 3] = mask[7, 11] = True
    pts[mask] = np.nan
    return pts, mask


def colours(n: int, seed: int = 2) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, 3), dtype=np.uint8)


def save_pypcd4(
    path: Path,
    xyz: np.ndarray,
    *,
    encoding: str,
    rgb: np.ndarray | None = None,
    rgba: bool = False,
) -> Path:
    """Write with pypcd4 itself (not rbcdd's writer): xyz (H, W, 3) or (N, 3), packed colour."""
    h, w = (xyz.shape[0], xyz.shape[1]) if xyz.ndim == 3 else (1, xyz.shape[0])
    flat = xyz.reshape(-1, 3).astype(np.float32)
    cols = [flat[:, 0], flat[:, 1], flat[:, 2]]
    if rgb is None:
        pc = PointCloud.from_points(cols, ("x", "y", "z"), (np.float32,) * 3)
    elif rgba:  # PCL's rgba: a uint32 with alpha in the top byte
        c = rgb.reshape(-1, 3).astype(np.uint32)
        packed = (np.uint32(255) << 24) | (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        pc = PointCloud.from_points(
            [*cols, packed.astype(np.uint32)],
            ("x", "y", "z", "rgba"),
            (np.float32, np.float32, np.float32, np.uint32),
        )
    else:  # PCL's rgb: the same bits viewed as a float32
        packed_f = PointCloud.encode_rgb(rgb.reshape(-1, 3))
        pc = PointCloud.from_points([*cols, packed_f], ("x", "y", "z", "rgb"), (np.float32,) * 4)
    pc.metadata = pc.metadata.derive(width=w, height=h)
    pc.save(str(path), encoding=Encoding(encoding))
    return path


def write_ascii_pcd(
    path: Path,
    rows: np.ndarray,
    *,
    fields: str = "x y z",
    size: str | None = None,
    type_: str | None = None,
    width: int | None = None,
    height: int = 1,
    preamble: str = "# .PCD v0.7 - written by the test's own ascii writer\n",
    with_points_line: bool = True,
) -> Path:
    """An ascii PCD written by hand: comments, optional POINTS line, ``nan`` as PCL writes it."""
    rows = np.atleast_2d(rows)
    k = len(fields.split())
    size = size or " ".join(["4"] * k)
    type_ = type_ or " ".join(["F"] * k)
    n = len(rows)
    width = n if width is None else width
    lines = [
        preamble.rstrip("\n"),
        "VERSION .7",
        f"FIELDS {fields}",
        f"SIZE {size}",
        f"TYPE {type_}",
        f"COUNT {' '.join(['1'] * k)}",
        f"WIDTH {width}",
        f"HEIGHT {height}",
        "",  # a blank line in the header is allowed
        *([f"POINTS {n}"] if with_points_line else []),
        "DATA ascii",
    ]
    body = [" ".join("nan" if np.isnan(v) else repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines + body) + "\n", encoding="ascii")
    return path


def expected_body(xyz_optical: np.ndarray) -> np.ndarray:
    """The conversion of docs/conventions.md written out: x_b = z_o, y_b = -x_o, z_b = -y_o."""
    x, y, z = xyz_optical[..., 0], xyz_optical[..., 1], xyz_optical[..., 2]
    return np.stack([z, -x, -y], axis=-1)


# --------------------------------------------------------------------------------------------
# PCD reading


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_pcd_xyz_reads_every_encoding(tmp_path: Path, encoding: str) -> None:
    pts = cloud()
    s = load_scan(save_pypcd4(tmp_path / "a.pcd", pts, encoding=encoding))
    assert isinstance(s, Scan)
    assert s.points.shape == (300, 3) and s.points.dtype == np.float32
    # pypcd4's ascii writes 10 decimals; binary is bit-exact
    np.testing.assert_allclose(s.points, pts, atol=1e-6 if encoding == "ascii" else 0)
    assert s.rgb is None
    assert s.source_frame == "body" and not s.organized
    assert s.heading_deg is None and s.heading_source is None
    assert s.path == str(tmp_path / "a.pcd") and s.name == "a.pcd"
    assert s.notes == ()


@pytest.mark.parametrize(
    ("encoding", "rgba"),
    # pypcd4's ascii prints a float rgb with 10 decimals, which loses it: see the hand-written
    # ascii test below for PCL's own ascii form
    [("binary", False), ("binary_compressed", False)] + [(e, True) for e in ENCODINGS],
)
def test_pcd_colour_fields_are_unpacked(tmp_path: Path, encoding: str, rgba: bool) -> None:
    pts, rgb = cloud(), colours(300)
    s = load_scan(save_pypcd4(tmp_path / "c.pcd", pts, encoding=encoding, rgb=rgb, rgba=rgba))
    assert s.rgb is not None and s.rgb.dtype == np.uint8
    np.testing.assert_array_equal(s.rgb, rgb)
    np.testing.assert_allclose(s.points, pts, atol=1e-6)


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_pcd_organized_keeps_width_height_and_nans(tmp_path: Path, encoding: str) -> None:
    pts, mask = organized(12, 16)
    rgb = colours(12 * 16).reshape(12, 16, 3)
    path = save_pypcd4(
        tmp_path / "o.pcd", pts, encoding=encoding, rgb=rgb, rgba=encoding == "ascii"
    )
    s = load_scan(path)
    assert s.organized and s.points.shape == (12, 16, 3)
    np.testing.assert_array_equal(np.isnan(s.points).any(axis=-1), mask)
    np.testing.assert_array_equal(np.isnan(s.points).all(axis=-1), mask)  # whole points, no mix
    np.testing.assert_allclose(s.points[~mask], pts[~mask], atol=1e-6)
    assert s.rgb is not None and s.rgb.shape == (12, 16, 3)
    np.testing.assert_array_equal(s.rgb, rgb)


def test_pcd_ascii_by_hand_comments_blank_lines_no_points_line(tmp_path: Path) -> None:
    pts = cloud(150).astype(np.float64)
    pts[10] = np.nan
    path = write_ascii_pcd(tmp_path / "h.pcd", pts, with_points_line=False)
    s = load_scan(path)
    assert s.points.shape == (149, 3)  # unorganized: the no-return point is dropped
    np.testing.assert_allclose(s.points, np.delete(pts, 10, axis=0).astype(np.float32))


@pytest.mark.parametrize("form", ["integer", "float"])
def test_pcd_ascii_float_rgb_field(tmp_path: Path, form: str) -> None:
    # PCL writes a float rgb in ascii as the packed uint32 (4286611584 ...); older writers print
    # the float itself (a tiny number, or NaN once alpha is 255): both must give the colours
    rgb = colours(150)
    packed = (rgb[:, 0].astype(np.uint32) << 16) | (rgb[:, 1].astype(np.uint32) << 8) | rgb[:, 2]
    if form == "integer":
        packed = packed | np.uint32(0xFF000000)
        values = packed.astype(np.float64)
    else:
        values = packed.view(np.float32).astype(np.float64)
    rows = np.hstack([cloud(150).astype(np.float64), values[:, None]])
    s = load_scan(write_ascii_pcd(tmp_path / "c.pcd", rows, fields="x y z rgb"))
    np.testing.assert_array_equal(s.rgb, rgb)


def test_pcd_ascii_by_hand_organized_and_extra_fields(tmp_path: Path) -> None:
    pts, mask = organized(10, 15)
    intensity = np.arange(150, dtype=np.float64)[:, None] % 200
    rows = np.hstack([intensity, pts.reshape(-1, 3)])  # x y z need not come first
    fields = {"fields": "intensity x y z", "size": "1 4 4 4", "type_": "U F F F"}
    path = write_ascii_pcd(tmp_path / "o.pcd", rows, width=15, height=10, **fields)
    s = load_scan(path)
    assert s.points.shape == (10, 15, 3)
    np.testing.assert_array_equal(np.isnan(s.points).any(axis=-1), mask)
    np.testing.assert_allclose(s.points[~mask], pts[~mask])


def test_pcd_binary_with_padding_field_and_doubles(tmp_path: Path) -> None:
    pts = cloud(200).astype(np.float64)
    rec = np.zeros(200, dtype=[("x", "<f8"), ("_", "<f4"), ("y", "<f8"), ("z", "<f8")])
    rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
    rec["_"] = 1234.5
    hdr = header(200, fields="x _ y z", size="8 4 8 8", type_="F F F F", count="1 1 1 1")
    (tmp_path / "p.pcd").write_bytes(hdr + rec.tobytes())
    s = load_scan(tmp_path / "p.pcd")
    np.testing.assert_allclose(s.points, pts.astype(np.float32))


def test_pcd_value_beyond_float32_becomes_no_return_with_a_note(tmp_path: Path) -> None:
    rows = cloud(200).astype(np.float64)
    rows[0, 0] = 1e39  # an ascii number a float32 field cannot hold
    s = load_scan(write_ascii_pcd(tmp_path / "big.pcd", rows))
    assert s.points.shape == (199, 3)
    assert s.notes == ("1 points with infinite coordinates set to no-return",)


def test_inf_values_become_nan_with_a_note(tmp_path: Path) -> None:
    pts, _ = organized(12, 16)
    pts[3, 4, 0] = np.inf
    pts[3, 5, 2] = -np.inf
    pts[0, 0, 1] = np.inf  # already NaN elsewhere in the point: still counted
    s = load_scan(save_pypcd4(tmp_path / "i.pcd", pts, encoding="binary"))
    assert np.isnan(s.points[3, 4]).all() and np.isnan(s.points[3, 5]).all()
    assert np.isfinite(s.points).all(axis=-1).sum() == np.isfinite(pts).all(axis=-1).sum()
    assert s.notes == ("3 points with infinite coordinates set to no-return",)


# --------------------------------------------------------------------------------------------
# writing and reading back


@pytest.mark.parametrize("encoding", ENCODINGS)
def test_round_trip_pcd_organized_with_colour(tmp_path: Path, encoding: str) -> None:
    pts, mask = organized()
    rgb = colours(pts.shape[0] * pts.shape[1]).reshape(*pts.shape[:2], 3)
    path = write_scan(tmp_path / "r.pcd", pts, rgb=rgb, encoding=encoding)
    assert path == tmp_path / "r.pcd"
    assert not (tmp_path / "r.json").exists()  # no sidecar asked for, body frame
    s = load_scan(path)
    assert s.points.shape == pts.shape
    np.testing.assert_array_equal(np.isnan(s.points).any(axis=-1), mask)
    np.testing.assert_allclose(s.points[~mask], pts[~mask], atol=1e-6)
    np.testing.assert_array_equal(s.rgb, rgb)


@pytest.mark.parametrize("shape", ["organized", "unorganized"])
def test_round_trip_npz(tmp_path: Path, shape: str) -> None:
    if shape == "organized":
        pts, _ = organized()
        rgb = colours(pts.shape[0] * pts.shape[1]).reshape(*pts.shape[:2], 3)
    else:
        pts, rgb = cloud(), colours(300)
    s = load_scan(write_scan(tmp_path / "r.npz", pts, rgb=rgb))
    np.testing.assert_array_equal(s.points, pts)  # NaNs where they were
    np.testing.assert_array_equal(s.rgb, rgb)


def test_round_trip_ply_loses_organization(tmp_path: Path) -> None:
    pts, mask = organized()
    rgb = colours(pts.shape[0] * pts.shape[1]).reshape(*pts.shape[:2], 3)
    s = load_scan(write_scan(tmp_path / "r.ply", pts, rgb=rgb))
    assert s.points.shape == (int((~mask).sum()), 3)
    np.testing.assert_allclose(s.points, pts[~mask], atol=1e-6)  # the valid points, in order
    np.testing.assert_array_equal(s.rgb, rgb[~mask])


def test_round_trip_with_sidecar(tmp_path: Path) -> None:
    side = {"heading_deg": 12.5, "label": "closed", "door_width_m": 0.9}
    path = write_scan(tmp_path / "s.pcd", cloud(), sidecar=side)
    stored = json.loads((tmp_path / "s.json").read_text(encoding="utf-8"))
    assert stored == {**side, "frame": "body"}
    s = load_scan(path)
    assert s.heading_deg == 12.5 and s.heading_source == "sidecar"
    assert s.sidecar["label"] == "closed" and s.sidecar["door_width_m"] == 0.9


@pytest.mark.parametrize("suffix", [".pcd", ".npz", ".ply"])
def test_write_in_optical_frame_reads_back_as_body(tmp_path: Path, suffix: str) -> None:
    pts = cloud()
    path = write_scan(tmp_path / f"o{suffix}", pts, frame="optical")
    assert json.loads((tmp_path / "o.json").read_text(encoding="utf-8")) == {"frame": "optical"}
    s = load_scan(path)
    assert s.source_frame == "optical"
    np.testing.assert_allclose(s.points, pts, atol=1e-6)
    # the file itself holds optical coordinates; reading it as body shows them
    raw = load_scan(path, frame="body").points
    np.testing.assert_allclose(expected_body(raw), pts, atol=1e-6)


def test_write_unsupported_suffix(tmp_path: Path) -> None:
    with pytest.raises(ScanError, match=r"cannot write \.xyz; use \.pcd, \.ply or \.npz"):
        write_scan(tmp_path / "a.xyz", cloud())


def test_read_xyz_text(tmp_path: Path) -> None:
    pts = cloud(150)
    np.savetxt(tmp_path / "a.xyz", pts, fmt="%.6f")
    s = load_scan(tmp_path / "a.xyz")
    np.testing.assert_allclose(s.points, pts, atol=1e-5)


# --------------------------------------------------------------------------------------------
# frames


def test_optical_to_body_axes() -> None:
    eye = np.eye(3)  # optical x (right), y (down), z (forward)
    np.testing.assert_array_equal(optical_to_body(eye[0]), [0, -1, 0])  # right -> -y (left)
    np.testing.assert_array_equal(optical_to_body(eye[1]), [0, 0, -1])  # down -> -z (up)
    np.testing.assert_array_equal(optical_to_body(eye[2]), [1, 0, 0])  # forward -> x
    # a proper rotation: the matrix of the map is orthonormal with determinant +1
    m = optical_to_body(eye).T
    np.testing.assert_array_equal(m @ m.T, eye)
    assert np.linalg.det(m) == pytest.approx(1.0)


@given(arrays(np.float64, st.tuples(st.integers(1, 5), st.just(3)), elements=st.floats(-1e3, 1e3)))
def test_frame_conversions_are_inverse(xyz: np.ndarray) -> None:
    np.testing.assert_array_equal(optical_to_body(xyz), expected_body(xyz))
    np.testing.assert_array_equal(body_to_optical(optical_to_body(xyz)), xyz)
    np.testing.assert_array_equal(body_to_frame(optical_to_body(xyz), "optical"), xyz)


def test_body_to_frame_body_is_a_copy_and_unknown_frame_refused() -> None:
    xyz = cloud(5)
    out = body_to_frame(xyz, "body")
    np.testing.assert_array_equal(out, xyz)
    out[0, 0] = -99.0
    assert xyz[0, 0] != -99.0
    with pytest.raises(ScanError, match="unknown frame 'camera'; use 'body' or 'optical'"):
        body_to_frame(xyz, "camera")


def test_load_optical_converts_and_body_to_source_inverts(tmp_path: Path) -> None:
    pts_o, mask = organized()
    path = save_pypcd4(tmp_path / "o.pcd", pts_o, encoding="binary")
    s = load_scan(path, frame="optical")
    assert s.source_frame == "optical" and s.points.shape == pts_o.shape
    np.testing.assert_allclose(s.points[~mask], expected_body(pts_o)[~mask], atol=1e-6)
    np.testing.assert_allclose(s.body_to_source(s.points)[~mask], pts_o[~mask], atol=1e-6)
    np.testing.assert_array_equal(np.isnan(s.points).any(axis=-1), mask)
    # a body-frame scan reports its own coordinates unchanged
    b = load_scan(path)
    np.testing.assert_array_equal(b.body_to_source(b.points), b.points)


def test_unknown_frame_refused(tmp_path: Path) -> None:
    path = write_scan(tmp_path / "a.pcd", cloud())
    with pytest.raises(ScanError, match="unknown frame 'sideways'"):
        load_scan(path, frame="sideways")
    with pytest.raises(ScanError, match="unknown frame 'sideways'"):
        make_scan(cloud(), frame="sideways")


# --------------------------------------------------------------------------------------------
# sidecars


def _with_sidecar(tmp_path: Path, side: object, name: str = "s") -> Path:
    path = write_scan(tmp_path / f"{name}.pcd", cloud())
    text = side if isinstance(side, str) else json.dumps(side)
    (tmp_path / f"{name}.json").write_text(text, encoding="utf-8")
    return path


def test_sidecar_heading_and_cli_heading_wins(tmp_path: Path) -> None:
    path = _with_sidecar(tmp_path, {"heading_deg": 7})
    s = load_scan(path)
    assert s.heading_deg == 7.0 and isinstance(s.heading_deg, float)
    assert s.heading_source == "sidecar"
    c = load_scan(path, heading_deg=-3.5)
    assert c.heading_deg == -3.5 and c.heading_source == "cli"
    assert c.sidecar == {"heading_deg": 7}  # the sidecar is kept as read
    n = load_scan(_with_sidecar(tmp_path, {"label": "wall"}, "n"))
    assert n.heading_deg is None and n.heading_source is None


def test_sidecar_frame_and_cli_frame_wins(tmp_path: Path) -> None:
    pts = cloud()
    path = _with_sidecar(tmp_path, {"frame": "optical"})
    s = load_scan(path)
    assert s.source_frame == "optical"
    np.testing.assert_allclose(s.points, expected_body(pts), atol=1e-6)
    b = load_scan(path, frame="body")
    assert b.source_frame == "body"
    np.testing.assert_allclose(b.points, pts)


@pytest.mark.parametrize(
    ("side", "message"),
    [
        ({"heading_deg": "12"}, "heading_deg must be a finite number of degrees; got '12'"),
        ({"heading_deg": True}, "heading_deg must be a finite number of degrees; got True"),
        ({"heading_deg": None}, "heading_deg must be a finite number of degrees; got None"),
        ({"heading_deg": [1.0]}, "heading_deg must be a finite number of degrees; got [1.0]"),
        ('{"heading_deg": NaN}', "heading_deg must be a finite number of degrees; got nan"),
        ('{"heading_deg": -Infinity}', "heading_deg must be a finite number of degrees; got -inf"),
        ('{"heading_deg": 1e999}', "heading_deg must be a finite number of degrees; got inf"),
        ('{"heading_deg": 1' + "0" * 400 + "}", "heading_deg must be a finite number of degrees"),
        ({"frame": "camera"}, "frame must be 'body' or 'optical'; got 'camera'"),
        ({"frame": None}, "frame must be 'body' or 'optical'; got None"),
        ({"label": "door"}, "label must be one of closed, open, half_open, wall, niche, none"),
        ({"label": 1}, "label must be one of closed, open"),
        ("[1, 2]", "must hold a JSON object"),
        ("{heading_deg: 3}", "is not valid JSON"),
        ("", "is not valid JSON"),
    ],
)
def test_bad_sidecar_is_a_scan_error_naming_it(tmp_path: Path, side: object, message: str) -> None:
    path = _with_sidecar(tmp_path, side)
    with pytest.raises(ScanError) as err:
        load_scan(path)
    assert str(err.value).startswith("sidecar s.json")  # names the file at fault
    assert message in str(err.value)


def test_sidecar_not_utf8(tmp_path: Path) -> None:
    path = write_scan(tmp_path / "s.pcd", cloud())
    (tmp_path / "s.json").write_bytes(b'{"label": "\xff"}')
    with pytest.raises(ScanError, match=r"sidecar s\.json is not valid JSON"):
        load_scan(path)


@pytest.mark.parametrize("heading", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_cli_heading_refused(tmp_path: Path, heading: float) -> None:
    path = write_scan(tmp_path / "a.pcd", cloud())
    with pytest.raises(ScanError, match="is not a finite number of degrees"):
        load_scan(path, heading_deg=heading)
    with pytest.raises(ScanError, match="is not a finite number of degrees"):
        make_scan(cloud(), heading_deg=heading)


# --------------------------------------------------------------------------------------------
# the real scans


@pytest.mark.parametrize("name", REAL_SCANS)
def test_real_scans_load_organized_in_body_frame(name: str) -> None:
    assert json.loads((REAL / f"{name}.json").read_text(encoding="utf-8"))["frame"] == "optical"
    s = load_scan(REAL / f"{name}.pcd")
    assert s.points.shape == (480, 640, 3) and s.points.dtype == np.float32
    assert s.source_frame == "optical" and s.organized
    valid = np.isfinite(s.points).all(axis=-1)
    assert 0.5 < valid.mean() < 1.0  # Kinect frames have holes; most pixels return
    assert np.isnan(s.points[~valid]).all()
    # body frame: the scene is ahead of the sensor (x forward), within a room's reach
    fwd = s.points[valid][:, 0]
    assert np.median(fwd) > 1.0 and fwd.min() > 0.0 and np.abs(s.points[valid]).max() < 20.0
    assert s.heading_source is None  # their sidecars give no heading
    if name in ("office1", "five_people"):  # rgb (F4) and rgba (U4) fields
        assert s.rgb is not None and s.rgb.shape == (480, 640, 3)
        assert s.rgb.reshape(-1, 3).std(axis=0).min() > 5  # real colours, not a constant


# --------------------------------------------------------------------------------------------
# refusals: every error path of the reader and the checks


def _write(path: Path, data: bytes | str) -> Path:
    path.write_bytes(data.encode("ascii") if isinstance(data, str) else data)
    return path


XYZ = cloud(150).astype("<f4")


def _compressed(xyz: np.ndarray, uncompressed: int | None = None) -> bytes:
    import lzf

    raw = b"".join(np.ascontiguousarray(xyz[:, i]).tobytes() for i in range(3))
    packed = lzf.compress(raw)
    assert packed is not None
    sizes = np.array([len(packed), uncompressed or len(raw)], dtype="<u4").tobytes()
    return header(len(xyz), data="binary_compressed") + sizes + packed


GRID = np.stack(
    [np.full(150, 2.0), np.tile(np.linspace(-1, 1, 15), 10), np.repeat(np.linspace(0, 1, 10), 15)],
    axis=1,
).astype("<f4")  # compressible, so LZF does not give up

PCD_ERRORS: list[tuple[str, bytes, str]] = [
    ("empty", b"", "file is empty"),
    ("header only, ascii", header(150, data="ascii"), "PCD ascii data is truncated: 0 of 150 rows"),
    ("header only, binary", header(150), "PCD data is truncated: 0 of 1800 bytes"),
    (
        "header only, compressed",
        header(150, data="binary_compressed"),
        "PCD compressed data is truncated (no size header)",
    ),
    (
        "header only, no final newline",
        header(150).rstrip(b"\n"),
        "PCD data is truncated: 0 of 1800 bytes",
    ),
    ("no DATA line", header(150).split(b"DATA")[0], "PCD header is incomplete (no DATA line)"),
    ("truncated binary", header(150) + XYZ.tobytes()[:1000], "PCD data is truncated: 1000 of 1800"),
    (
        "truncated compressed",
        _compressed(GRID)[:-40],
        "PCD compressed data is truncated",
    ),
    (
        "compressed size disagrees",
        _compressed(GRID, uncompressed=1000),
        "PCD compressed data holds 1000 bytes; 150 points need 1800",
    ),
    (
        "compressed payload corrupt",
        _compressed(GRID)[:-60] + b"\xff" * 60,
        "PCD compressed data is corrupt",
    ),
    (
        "POINTS vs WIDTH*HEIGHT",
        header(150, points=140) + XYZ.tobytes(),
        "WIDTH x HEIGHT (150 x 1) does not match POINTS (140)",
    ),
    (
        "organized POINTS vs WIDTH*HEIGHT",
        header(150, width=15, height=11) + XYZ.tobytes(),
        "WIDTH x HEIGHT (15 x 11) does not match POINTS (150)",
    ),
    (
        "unknown type",
        header(150, type_="F X F") + XYZ.tobytes(),
        "field 'y' has an unsupported type X4",
    ),
    ("odd size", header(150, size="4 4 3") + XYZ.tobytes(), "field 'z' has an unsupported type F3"),
    (
        "missing x",
        header(150, fields="a y z") + XYZ.tobytes(),
        "PCD has no x field (fields: a y z)",
    ),
    ("missing y", header(150, fields="x b z") + XYZ.tobytes(), "PCD has no y field"),
    ("missing z", header(150, fields="x y c") + XYZ.tobytes(), "PCD has no z field"),
    (
        "x has COUNT 2",
        header(150, fields="x y z", size="4 4 4", count="2 1 1") + XYZ.tobytes() * 2,
        "PCD field 'x' has COUNT 2; expected 1",
    ),
    ("COUNT 0", header(150, count="1 0 1") + XYZ.tobytes(), "PCD field 'y' has COUNT 0"),
    (
        "lengths disagree",
        header(150, size="4 4") + XYZ.tobytes(),
        "FIELDS (3), SIZE (2), TYPE (3) and COUNT (3) must have the same length",
    ),
    ("malformed number", header(150).replace(b"WIDTH 150", b"WIDTH 15o"), "malformed number"),
    (
        "negative size",
        header(150, width=-150, height=-1, points=150),
        "negative WIDTH, HEIGHT or POINTS",
    ),
    ("zero points", header(0), "PCD declares 0 points"),
    (
        "more than MAX_POINTS",
        header(MAX_POINTS + 1),
        f"{MAX_POINTS + 1} points declared; the limit is {MAX_POINTS}",
    ),
    ("unknown DATA", header(150, data="binary_lzma"), "PCD DATA 'binary_lzma' is not ascii"),
    ("no FIELDS", header(150).replace(b"FIELDS x y z\n", b""), "PCD header lacks FIELDS"),
    (
        "unknown header line",
        header(150).replace(b"VIEWPOINT", b"COLOUR red\nVIEWPOINT"),
        "PCD header has an unknown line 'COLOUR red'",
    ),
    (
        "ascii row too short",
        header(3, data="ascii") + b"1 2 3\n4 5 6\n7 8\n",
        "PCD ascii row 3 has 2 values; expected 3",
    ),
    (
        "ascii not a number",
        header(3, data="ascii") + b"1 2 3\n4 five 6\n7 8 9\n",
        "PCD ascii row 2 has a value that is not a number",
    ),
    (
        "ascii int out of range",
        header(2, fields="x y z i", size="4 4 4 1", type_="F F F U", count="1 1 1 1", data="ascii")
        + b"1 2 3 4\n1 2 3 300\n",
        "PCD ascii field 'i' has a value out of its type's range",
    ),
    ("random bytes", np.random.default_rng(5).bytes(3000), "not a PCD file"),
    ("a text file", b"Dear diary,\ntoday the robot met a door.\n", "not a PCD file"),
    ("a PLY named .pcd", b"ply\nformat ascii 1.0\n", "not a PCD file"),
]


@pytest.mark.parametrize(
    ("data", "message"), [c[1:] for c in PCD_ERRORS], ids=[c[0] for c in PCD_ERRORS]
)
def test_pcd_error_paths(tmp_path: Path, data: bytes, message: str) -> None:
    with pytest.raises(ScanError) as err:
        load_scan(_write(tmp_path / "bad.pcd", data))
    assert message in str(err.value)
    assert "\n" not in str(err.value)  # one line


CONTENT_ERRORS: list[tuple[str, np.ndarray, str]] = [
    ("all NaN", np.full((300, 3), np.nan), "scan has no valid points (all NaN or empty)"),
    (
        "all zeros",
        np.zeros((30, 40, 3)),
        "scan has no valid points (1200 at (0, 0, 0), no return)",
    ),
    (
        "zeros and NaN",
        np.vstack([np.zeros((200, 3)), np.full((100, 3), np.nan)]),
        "scan has no valid points (200 at (0, 0, 0), no return; 100 NaN)",
    ),
    (
        "fewer than 100 valid",
        np.vstack([cloud(MIN_VALID_POINTS - 1), np.full((200, 3), np.nan)]),
        f"scan has only {MIN_VALID_POINTS - 1} valid points; "
        f"at least {MIN_VALID_POINTS} are needed",
    ),
    ("one point", cloud(1), "scan has only 1 valid points"),
    (
        "every point identical",
        np.tile([[2.0, 0.1, 0.3]], (300, 1)),
        "every valid point is the same",
    ),
    ("millimetres", cloud() * 1000.0, "values look like millimetres (median range"),
    (
        "1e30 coordinates",
        np.vstack([cloud(), [[1e30, 0.0, 0.0]]]),
        f"coordinates reach 1e+30 m; the limit is {MAX_ABS_COORD_M:.0f} m",
    ),
    (
        "beyond the coordinate limit",
        np.vstack([cloud(), [[0.0, MAX_ABS_COORD_M * 1.5, 0.0]]]),
        "coordinates reach 1.5e+03 m",
    ),
]


@pytest.mark.parametrize(
    ("xyz", "message"), [c[1:] for c in CONTENT_ERRORS], ids=[c[0] for c in CONTENT_ERRORS]
)
def test_content_error_paths(tmp_path: Path, xyz: np.ndarray, message: str) -> None:
    with pytest.raises(ScanError) as err:
        load_scan(save_pypcd4(tmp_path / "bad.pcd", xyz, encoding="binary"))
    assert message in str(err.value)
    with pytest.raises(ScanError) as err:  # arrays are checked the same way
        make_scan(xyz)
    assert message in str(err.value)


def test_content_limits_are_inclusive_where_documented() -> None:
    assert make_scan(cloud(MIN_VALID_POINTS)).points.shape == (MIN_VALID_POINTS, 3)
    far = np.vstack([cloud(), [[MAX_ABS_COORD_M * 0.9, 0.0, 0.0]]])
    assert make_scan(far).points.shape == (301, 3)  # far, but within the limit


def test_double_precision_extremes_are_refused_without_warnings(tmp_path: Path) -> None:
    pts = cloud(200).astype("<f8")
    pts[0] = 1e300  # its range overflows a float64
    hdr = header(200, size="8 8 8")
    with pytest.raises(ScanError, match="coordinates reach 1e\\+300 m"):
        load_scan(_write(tmp_path / "d.pcd", hdr + pts.tobytes()))


def test_non_scan_files(tmp_path: Path) -> None:
    cases = {
        "a.txt": (b"hello", "unsupported file type .txt; use .pcd, .ply, .xyz, .npz"),
        "noext": (b"hello", "unsupported file type (none)"),
        "noise.ply": (np.random.default_rng(1).bytes(2000), "not a PLY file"),
        "empty.ply": (b"", "file is empty"),
        "noise.xyz": (np.random.default_rng(2).bytes(2000), "no points could be read"),
        "noise.npz": (
            np.random.default_rng(3).bytes(2000),
            "not an NPZ archive (no zip signature)",
        ),
        "broken.npz": (b"PK\x03\x04" + bytes(100), "not a readable NPZ file"),
    }
    for name, (data, message) in cases.items():
        with pytest.raises(ScanError) as err:
            load_scan(_write(tmp_path / name, data))
        assert message in str(err.value), name
    with pytest.raises(ScanError, match=r"^no such file$"):
        load_scan(tmp_path / "missing.pcd")
    (tmp_path / "folder.pcd").mkdir()
    with pytest.raises(ScanError, match=r"^not a file$"):
        load_scan(tmp_path / "folder.pcd")


def test_ply_mesh_refused(tmp_path: Path) -> None:
    verts = "\n".join(f"{2.0} {y:.2f} {z:.2f}" for y in range(15) for z in range(10))
    text = (
        "ply\nformat ascii 1.0\nelement vertex 150\nproperty float x\nproperty float y\n"
        "property float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n"
        f"{verts}\n3 0 1 2\n3 1 2 3\n"
    )
    with pytest.raises(ScanError, match=r"PLY is a mesh \(2 faces\), not a scan"):
        load_scan(_write(tmp_path / "m.ply", text))


def test_npz_error_paths(tmp_path: Path) -> None:
    np.savez(tmp_path / "k.npz", xyz=cloud())
    with pytest.raises(ScanError, match=r"NPZ has no 'points' array \(arrays: xyz\)"):
        load_scan(tmp_path / "k.npz")
    np.savez(tmp_path / "e.npz")
    with pytest.raises(ScanError, match=r"NPZ has no 'points' array \(arrays: none\)"):
        load_scan(tmp_path / "e.npz")
    for bad in (cloud()[:, :2], cloud().reshape(-1), np.zeros((4, 5, 6))):
        np.savez(tmp_path / "s.npz", points=bad)
        with pytest.raises(ScanError, match=re.escape(f"NPZ 'points' has shape {bad.shape}")):
            load_scan(tmp_path / "s.npz")
    np.savez(tmp_path / "t.npz", points=np.array([["a", "b", "c"]] * 200))
    with pytest.raises(ScanError, match="NPZ 'points' has dtype <U1; expected numbers"):
        load_scan(tmp_path / "t.npz")
    buf = io.BytesIO()
    np.save(buf, cloud())
    with pytest.raises(ScanError, match=r"a single \.npy array, not an NPZ archive"):
        load_scan(_write(tmp_path / "n.npz", buf.getvalue()))


def test_make_scan_array_checks() -> None:
    with pytest.raises(ScanError, match=r"points have shape \(300, 2\)"):
        make_scan(cloud()[:, :2])
    with pytest.raises(ScanError, match="points have dtype <U3; expected numbers"):
        make_scan(np.full((300, 3), "abc"))
    with pytest.raises(ScanError, match="scan is empty"):
        make_scan(np.zeros((0, 3)))


# --------------------------------------------------------------------------------------------
# unorganized clouds: no-return points dropped, large clouds subsampled


def test_unorganized_drops_no_returns_keeping_colours_aligned() -> None:
    pts = cloud(400).astype(np.float64)
    rgb = np.stack([np.arange(400) % 256, np.arange(400) // 256, np.zeros(400)], 1).astype(np.uint8)
    pts[::4] = np.nan
    s = make_scan(pts, rgb=rgb)
    keep = np.ones(400, dtype=bool)
    keep[::4] = False
    np.testing.assert_allclose(s.points, pts[keep].astype(np.float32))
    np.testing.assert_array_equal(s.rgb, rgb[keep])


def test_large_unorganized_cloud_is_subsampled_deterministically(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(arrays_mod, "MAX_WORKING_POINTS", 1000)
    pts = cloud(5000)
    index = np.arange(5000)
    rgb = np.stack([index % 256, index // 256, np.zeros(5000)], axis=1).astype(np.uint8)
    a, b = make_scan(pts, rgb=rgb), make_scan(pts, rgb=rgb)
    assert a.points.shape == (1000, 3)
    # scattered points are no camera's: they stay unorganized, and are subsampled
    assert a.notes[0].startswith("kept unorganized (slower, less accurate): only ")
    assert a.notes[1:] == ("subsampled 5000 points to 1000 (the working limit)",)
    np.testing.assert_array_equal(a.points, b.points)  # the same subset every time
    assert a.rgb is not None
    kept = a.rgb[:, 0].astype(int) + 256 * a.rgb[:, 1].astype(int)
    assert (np.diff(kept) > 0).all()  # in the file's order, no repeats
    np.testing.assert_array_equal(a.points, pts[kept])  # colours still belong to their points
    # an organized scan is never subsampled: its pixels are its structure
    big, _ = organized(50, 40)
    assert make_scan(big).points.shape == (50, 40, 3)


def test_working_limit_bounds_an_unorganized_cloud() -> None:
    # one frame of the method's camera: the kNN path must not see more than an organized scan
    assert arrays_mod.MAX_WORKING_POINTS <= 640 * 480 < MAX_POINTS


# --------------------------------------------------------------------------------------------
# fuzzing the PCD reader


def _seed_bytes(encoding: str) -> bytes:
    pts, _ = organized(10, 15, seed=3)
    rgb = colours(150).reshape(10, 15, 3)
    buf = io.BytesIO()
    flat = pts.reshape(-1, 3)
    pc = PointCloud.from_points(
        [flat[:, 0], flat[:, 1], flat[:, 2], PointCloud.encode_rgb(rgb.reshape(-1, 3))],
        ("x", "y", "z", "rgb"),
        (np.float32,) * 4,
    )
    pc.metadata = pc.metadata.derive(width=15, height=10)
    pc.save(buf, encoding=Encoding(encoding))
    return buf.getvalue()


SEEDS = {enc: _seed_bytes(enc) for enc in ENCODINGS}
NUMBER = re.compile(rb"-?\d+")
WORDS = [b"F", b"U", b"I", b"Q", b"ascii", b"binary", b"binary_compressed", b"x", b"_", b"nan", b""]
INTERESTING = [0, 1, -1, 2, 3, 4, 8, 15, 150, 151, 2**31, 2**32 + 1, MAX_POINTS, MAX_POINTS + 1]
INTERESTING += [10**30, 10**400, "1e39", "-1e300", "inf", "-inf", "nan", "1_0", "0x10", "1e"]

MUTATION = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 1 << 20), st.integers(0, 7)),
    st.tuples(st.just("insert"), st.integers(0, 1 << 20), st.binary(min_size=1, max_size=8)),
    st.tuples(st.just("delete"), st.integers(0, 1 << 20), st.integers(1, 64)),
    st.tuples(st.just("truncate"), st.integers(0, 1 << 20), st.just(0)),
    st.tuples(
        st.just("number"),  # a number of the header, or of an ascii body
        st.integers(0, 2000),
        st.one_of(st.sampled_from(INTERESTING), st.integers(-(2**40), 2**40)),
    ),
    st.tuples(st.just("word"), st.integers(0, 60), st.sampled_from(WORDS)),
)


def _mutate(data: bytes, mutation: tuple[str, int, object]) -> bytes:
    kind, where, what = mutation
    head_end = data.find(b"DATA")
    head_end = data.find(b"\n", head_end) + 1 if head_end >= 0 else len(data)
    if kind in ("number", "word"):
        pattern = NUMBER if kind == "number" else re.compile(rb"[A-Za-z_]+")
        end = len(data) if kind == "number" and b"DATA ascii" in data else head_end
        spans = [m.span() for m in pattern.finditer(data, 0, end)]
        if not spans:
            return data
        a, b = spans[where % len(spans)]
        new = str(what).encode() if kind == "number" else what
        return data[:a] + new + data[b:]  # type: ignore[operator]
    if not data:
        return data
    i = where % len(data)
    if kind == "flip":
        return data[:i] + bytes([data[i] ^ (1 << int(what))]) + data[i + 1 :]  # type: ignore[call-overload]
    if kind == "insert":
        return data[:i] + what + data[i:]  # type: ignore[operator]
    if kind == "delete":
        return data[:i] + data[i + int(what) :]  # type: ignore[call-overload]
    return data[:i]  # truncate


@pytest.fixture(scope="module")
def fuzz_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "fuzz.pcd"


@pytest.mark.parametrize("encoding", ENCODINGS)
@settings(max_examples=500, deadline=None)  # ~2 s per encoding
@given(mutations=st.lists(MUTATION, min_size=1, max_size=4))
def test_fuzz_pcd_reader_gives_a_scan_or_a_scan_error(
    fuzz_file: Path, encoding: str, mutations: list[tuple[str, int, object]]
) -> None:
    data = SEEDS[encoding]
    for m in mutations:
        data = _mutate(data, m)
    fuzz_file.write_bytes(data)
    try:
        s = load_scan(fuzz_file)
    except ScanError as exc:
        msg = str(exc)
        # our own reader names the problem; "unreadable: <exception>" means it did not expect it
        assert not msg.startswith("unreadable"), msg
        assert msg and "\n" not in msg
        return
    assert s.points.dtype == np.float32 and s.points.shape[-1] == 3
    valid = np.isfinite(s.points).all(axis=-1)
    assert valid.sum() >= MIN_VALID_POINTS
    assert np.abs(s.points[valid]).max() <= MAX_ABS_COORD_M
    if not s.organized:
        assert valid.all()


def test_fuzz_seeds_are_valid_scans(fuzz_file: Path) -> None:
    for encoding, data in SEEDS.items():
        fuzz_file.write_bytes(data)
        assert load_scan(fuzz_file).points.shape == (10, 15, 3), encoding


@pytest.mark.parametrize(("given", "wrapped"), [(700.0, -20.0), (-200.0, 160.0), (180.0, -180.0)])
def test_a_heading_past_a_turn_is_brought_into_range(given: float, wrapped: float) -> None:
    pts = np.random.default_rng(0).uniform([1.0, -1.0, -1.0], [3.0, 1.0, 1.0], (2000, 3))
    s = make_scan(pts, heading_deg=given, heading_source="cli")
    assert s.heading_deg == pytest.approx(wrapped)


def test_points_at_the_origin_are_no_returns() -> None:
    # drivers that write no NaN put (0, 0, 0) where a pixel got no return
    pts, mask = organized(12, 16)
    zeros = np.nan_to_num(pts, nan=0.0)
    s = make_scan(zeros)
    np.testing.assert_array_equal(~np.isfinite(s.points).all(axis=2), mask)
    assert s.notes == (
        f"{int(mask.sum())} points at the sensor's origin (0, 0, 0) taken as no return",
    )
    # a point with one coordinate 0 is a return like any other
    one = cloud()
    one[:5, 1:] = 0.0
    assert make_scan(one).points.shape == (300, 3) and make_scan(one).notes == ()


@pytest.mark.parametrize("frame", ["body", "optical"])
def test_make_scan_without_a_copy_validates_a_decoders_array_in_place(frame: str) -> None:
    rng = np.random.default_rng(1)
    pts = rng.uniform(-3.0, 3.0, size=(48, 64, 3)).astype(np.float32)
    pts[..., 2 if frame == "optical" else 0] += 4.0  # in front of the camera
    pts[3, 5] = [np.inf, 0.0, 1.0]
    pts[7, 9] = 0.0
    want = make_scan(pts.copy(), frame=frame)
    got = make_scan(pts, frame=frame, copy=False)
    assert np.shares_memory(got.points, pts)  # no second copy of the cloud
    np.testing.assert_array_equal(got.points, want.points)
    assert got.notes == want.notes
