"""Tests of the readers' bounds (rbcdd.io.limits): a file is refused, from its header alone,
before decoding allocates what it asks for; sidecars that are too large, too deep or hold
numbers too long are refused by name, never with a traceback."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

import rbcdd.io.limits as limits
from benchmarks.bad_inputs import BOMB_POINTS, pcd_header, write_decompression_bomb
from rbcdd.errors import ScanError
from rbcdd.io import load_scan, read_sidecar, write_scan

WALL = np.stack(
    [np.full(400, 2.0), np.tile(np.linspace(-1, 1, 20), 20), np.repeat(np.linspace(0, 1, 20), 20)],
    axis=1,
)


def test_a_decompression_bomb_is_refused_from_its_header(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import lzf

    def never(*args: object) -> bytes:
        raise AssertionError("the bomb was decompressed")

    monkeypatch.setattr(lzf, "decompress", never)
    bomb = write_decompression_bomb(tmp_path / "bomb.pcd")
    assert bomb.stat().st_size < 20 * 2**20
    with pytest.raises(ScanError, match=f"the PCD's {BOMB_POINTS} points of 76 bytes need 1450"):
        load_scan(bomb)


def test_the_bomb_decodes_as_it_claims() -> None:
    import lzf

    from benchmarks.bad_inputs import lzf_zeros

    for n in (1, 2, 33, 264, 265, 266, 531, 100_003):
        assert lzf.decompress(lzf_zeros(n), n) == bytes(n)


def test_a_binary_pcd_larger_than_the_limit_is_refused_before_reading(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(limits, "MAX_DECODED_BYTES", 1000)
    path = tmp_path / "big.pcd"
    path.write_bytes(pcd_header(400) + WALL.astype("<f4").tobytes())
    with pytest.raises(ScanError, match="the limit is 0 MiB"):
        load_scan(path)


def test_a_ply_mesh_with_its_faces_after_long_comments_is_refused(tmp_path: Path) -> None:
    comments = "".join(f"comment {'x' * 70}\n" for _ in range(80))  # 5.8 kB before the faces
    verts = "\n".join(f"{x:.2f} {y:.2f} {z:.2f}" for x, y, z in WALL)
    text = (
        f"ply\nformat ascii 1.0\n{comments}element vertex {len(WALL)}\nproperty float x\n"
        "property float y\nproperty float z\nelement face 1\n"
        "property list uchar int vertex_indices\nend_header\n"
        f"{verts}\n3 0 1 2\n"
    )
    path = tmp_path / "mesh.ply"
    path.write_text(text)
    with pytest.raises(ScanError, match=r"PLY is a mesh \(1 faces\)"):
        load_scan(path)


def test_a_ply_that_declares_more_vertices_than_it_holds_is_refused(tmp_path: Path) -> None:
    path = write_scan(tmp_path / "cloud.ply", WALL)
    text = path.read_bytes().replace(b"element vertex 400", b"element vertex 19999999")
    path.write_bytes(text)
    with pytest.raises(ScanError, match="PLY data is truncated: 19999999 vertices"):
        load_scan(path)
    path.write_bytes(text.replace(b"element vertex 19999999", b"element vertex 20000001"))
    with pytest.raises(ScanError, match="20000001 vertices declared; the limit is 20000000"):
        load_scan(path)


def test_a_ply_header_without_its_end_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "endless.ply"
    path.write_bytes(b"ply\nformat ascii 1.0\n" + b"comment padding\n" * 5000)
    with pytest.raises(ScanError, match="no end_header in its first 65536 bytes"):
        load_scan(path)


def test_an_npz_member_that_would_inflate_too_far_is_refused(tmp_path: Path) -> None:
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        member, {"descr": "<f8", "fortran_order": False, "shape": (60_000_000, 3)}
    )
    member.write(bytes(1024))
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("points.npy", member.getvalue())
    with pytest.raises(ScanError, match=r"the NPZ's points.npy of shape \(60000000, 3\) need"):
        load_scan(path)


def test_an_xyz_file_with_more_lines_than_points_allowed_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(limits, "MAX_POINTS", 100)
    path = tmp_path / "many.xyz"
    path.write_text("".join(f"{x} {y} {z}\n" for x, y, z in WALL))
    with pytest.raises(ScanError, match="400 lines of points declared; the limit is 100"):
        load_scan(path)


def test_a_symbolic_link_loop_is_named(tmp_path: Path) -> None:
    loop = tmp_path / "loop.pcd"
    loop.symlink_to(loop)
    with pytest.raises(ScanError, match="symbolic link loop"):
        load_scan(loop)
    dangling = tmp_path / "gone.pcd"
    dangling.symlink_to(tmp_path / "nothing.pcd")
    with pytest.raises(ScanError, match="symbolic link to a file that does not exist"):
        load_scan(dangling)
    with pytest.raises(ScanError, match="no such file"):
        load_scan(tmp_path / "absent.pcd")


def _scan_with_sidecar(tmp_path: Path, text: str) -> Path:
    path = write_scan(tmp_path / "s.pcd", WALL)
    (tmp_path / "s.json").write_text(text, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"a": ' + "[" * 100_000 + "]" * 100_000 + "}", "nested too deeply to read"),
        ('{"a": ' + "[" * 40 + "]" * 40 + "}", "nests deeper than 32 levels"),
        ('{"heading_deg": ' + "1" * 5000 + "}", "holds a number too long to read"),
        ('{"heading_deg": 1e999}', "heading_deg must be a finite number"),
    ],
)
def test_a_hostile_sidecar_is_refused_by_name(tmp_path: Path, text: str, message: str) -> None:
    path = _scan_with_sidecar(tmp_path, text)
    with pytest.raises(ScanError, match=f"sidecar s.json.*{message}"):
        load_scan(path)


def test_a_huge_sidecar_is_refused_without_reading_it(tmp_path: Path) -> None:
    path = _scan_with_sidecar(tmp_path, "{}")
    with (tmp_path / "s.json").open("r+b") as fh:
        fh.truncate(300 * 2**20)  # a sparse 300 MB file: nothing is written
    with pytest.raises(
        ScanError, match=r"sidecar s\.json is 314572800 bytes; a sidecar is at most"
    ):
        read_sidecar(path)


def test_a_legitimate_sidecar_reads_as_before(tmp_path: Path) -> None:
    side = {"heading_deg": 12.5, "frame": "body", "furniture": [{"kind": "table"}]}
    path = _scan_with_sidecar(tmp_path, json.dumps(side))
    assert load_scan(path).heading_deg == 12.5
