"""The bad-input corpus: files that ``rbcdd detect`` (and the app's upload) must survive.

:func:`make_corpus` writes every case into a folder and returns what each must give: an
``"error"`` (one line on stderr naming the file, with ``message`` in it) or a ``"verdict"`` (a
JSON report, with ``note`` among its notes when given). The files are made here, in code, so the
corpus is reviewable and reproducible; nothing binary is checked in.

The tests (``tests/test_bad_inputs.py``, ``tests/test_app_hardening.py``) and the reliability
report (``python -m benchmarks.reliability``) use it::

    from benchmarks.bad_inputs import make_corpus

    for case in make_corpus(tmp_path):
        upload(case.path(tmp_path)) ...

or make it by hand: ``python -m benchmarks.bad_inputs OUT_DIR [--slow]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from rbcdd.io.arrays import MAX_WORKING_POINTS
from rbcdd.io.limits import MAX_POINTS

HUGE_POINTS = 20_000_000
"""Points in the slow case: as many as a file may declare (``rbcdd.io.limits.MAX_POINTS``)."""


@dataclass(frozen=True)
class Case:
    """One file of the corpus and the outcome it must have.

    Attributes
    ----------
    name : file name inside the corpus folder (the scan itself).
    expect : "error" (refused with a message) or "verdict" (a report is printed).
    message : for "error", a substring of the message that must name the problem.
    note : for "verdict", a substring that must appear in the report's ``notes`` ("" = none).
    closed_door : for "verdict", the expected decision (None = not checked).
    slow : True for the case that takes tens of seconds (20 million points).
    extra : other files written for the case (a sidecar), names inside the folder.
    what : one line saying what the file is.
    """

    name: str
    expect: str
    message: str = ""
    note: str = ""
    closed_door: bool | None = None
    slow: bool = False
    extra: tuple[str, ...] = ()
    what: str = ""

    def path(self, folder: str | Path) -> Path:
        return Path(folder) / self.name


# --------------------------------------------------------------------------------------------
# writers


def pcd_header(
    n: int,
    *,
    fields: str = "x y z",
    size: str = "4 4 4",
    type_: str = "F F F",
    count: str = "1 1 1",
    width: int | None = None,
    height: int = 1,
    points: int | None = None,
    data: str = "binary",
) -> bytes:
    """A PCD v0.7 header; ``width`` and ``points`` default to ``n`` (unorganized)."""
    width = n if width is None else width
    points = n if points is None else points
    return (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        f"FIELDS {fields}\nSIZE {size}\nTYPE {type_}\nCOUNT {count}\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {points}\nDATA {data}\n"
    ).encode("ascii")


def write_binary_pcd(path: Path, xyz: ArrayLike, **header: object) -> Path:
    """``xyz`` (N, 3) as a float32 binary PCD, written directly (no copy of the whole file)."""
    pts = np.ascontiguousarray(xyz, dtype="<f4").reshape(-1, 3)
    with path.open("wb") as fh:
        fh.write(pcd_header(len(pts), **header))  # type: ignore[arg-type]
        fh.write(pts.tobytes())
    return path


def compressed_pcd_bytes(xyz: np.ndarray) -> bytes:
    """``xyz`` (N, 3) as a binary_compressed PCD (PCL's layout: one column per field, LZF)."""
    import lzf  # python-lzf, pypcd4's dependency

    pts = np.ascontiguousarray(xyz, dtype="<f4").reshape(-1, 3)
    raw = b"".join(np.ascontiguousarray(pts[:, i]).tobytes() for i in range(3))
    packed = lzf.compress(raw)
    if packed is None:  # lzf gives up on incompressible data; the callers pass a grid
        raise ValueError("points do not compress; use a regular grid")
    sizes = np.array([len(packed), len(raw)], dtype="<u4").tobytes()
    return pcd_header(len(pts), data="binary_compressed") + sizes + packed


def grid_wall(nx: int, nz: int, distance_m: float = 2.5) -> np.ndarray:
    """(nx * nz, 3) points on a regular grid of a wall ``distance_m`` ahead (compresses well)."""
    y, z = np.meshgrid(np.linspace(-1.0, 1.0, nx), np.linspace(-0.5, 1.5, nz))
    return np.stack([np.full(y.size, distance_m), y.ravel(), z.ravel()], axis=1)


def wall_points(n: int, rng: np.random.Generator, distance_m: float = 2.5) -> np.ndarray:
    """(n, 3) body-frame points on a wall ``distance_m`` ahead, 4 m wide, 2.5 m high, 3 mm noise."""
    out = np.empty((n, 3), dtype=np.float32)
    out[:, 0] = distance_m + rng.normal(0.0, 0.003, n)
    out[:, 1] = rng.uniform(-2.0, 2.0, n)
    out[:, 2] = rng.uniform(-1.0, 1.5, n)
    return out


def write_huge_pcd(path: Path, n: int = HUGE_POINTS, chunk: int = 1_000_000) -> Path:
    """A binary PCD of ``n`` wall points, written in chunks so memory stays at one chunk."""
    rng = np.random.default_rng(20)
    with path.open("wb") as fh:
        fh.write(pcd_header(n))
        for start in range(0, n, chunk):
            fh.write(wall_points(min(chunk, n - start), rng).astype("<f4").tobytes())
    return path


BOMB_POINTS = 20_000_000
BOMB_PAD_COUNT = 16
"""The decompression bomb: 20 million points of x, y, z and a padding field of 16 floats
(76 bytes a point, 1.52 GB decoded) in a 17 MB binary_compressed PCD."""


def lzf_zeros(n: int) -> bytes:
    """An LZF stream that decompresses to ``n`` (at least 1) zero bytes: one literal zero, then
    back-references copying the byte before, 264 bytes for every three."""
    if n <= 32:  # one literal run
        return bytes([n - 1]) + bytes(n)
    k, rest = divmod(n - 1, 264)
    pieces = [rest] if rest >= 3 else []
    if rest in (1, 2):  # a copy is at least 3 bytes: split the last full one in two
        k -= 1
        pieces = [132, rest + 132]
    stream = b"\x00\x00" + b"\xe0\xff\x00" * k
    for piece in pieces:
        code = piece - 2
        stream += bytes([0xE0, code - 7, 0]) if code >= 7 else bytes([code << 5, 0])
    return stream


def write_decompression_bomb(path: Path) -> Path:
    """Write the decompression bomb (:data:`BOMB_POINTS`) as a valid binary_compressed PCD.

    The LZF stream is written directly: one literal zero, then back-references that copy the
    previous byte 264 at a time (three bytes each), so the file is 17 MB while its data inflate
    to 1.52 GB of zeros; nothing of that size is ever held to make it.
    """
    need = BOMB_POINTS * (12 + 4 * BOMB_PAD_COUNT)
    stream = lzf_zeros(need)
    header = pcd_header(
        BOMB_POINTS,
        fields="x y z pad",
        size="4 4 4 4",
        type_="F F F F",
        count=f"1 1 1 {BOMB_PAD_COUNT}",
        data="binary_compressed",
    )
    with path.open("wb") as fh:
        fh.write(header)
        fh.write(np.array([len(stream), need], dtype="<u4").tobytes())
        fh.write(stream)
    return path


def write_ply_mesh(path: Path) -> Path:
    """An ASCII PLY of a 10 x 10 vertex grid and its 162 triangles: a mesh, not a scan."""
    u, v = np.meshgrid(np.linspace(-1, 1, 10), np.linspace(0, 2, 10))
    verts = np.stack([np.full(u.size, 2.0), u.ravel(), v.ravel()], axis=1)
    faces = []
    for r in range(9):
        for c in range(9):
            i = r * 10 + c
            faces += [(i, i + 1, i + 10), (i + 1, i + 11, i + 10)]
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(verts)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
        *(f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in verts),
        *(f"3 {a} {b} {c}" for a, b, c in faces),
    ]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


# --------------------------------------------------------------------------------------------
# the corpus


def _pcd_structure_cases(out: Path, wall: np.ndarray, add: Callable[[Case], None]) -> None:
    """PCD files whose structure is broken: empty, truncated, inconsistent headers."""
    (out / "empty.pcd").write_bytes(b"")
    add(Case("empty.pcd", "error", "file is empty", what="a zero-byte file"))

    (out / "header_only.pcd").write_bytes(pcd_header(2000))
    add(Case("header_only.pcd", "error", "PCD data is truncated: 0 of 24000 bytes", what="no data"))

    body = wall.astype("<f4").tobytes()
    (out / "truncated.pcd").write_bytes(pcd_header(2000) + body[: len(body) // 2])
    add(
        Case(
            "truncated.pcd", "error", "PCD data is truncated: 12000 of 24000", what="half the data"
        )
    )

    full = compressed_pcd_bytes(grid_wall(50, 40))
    (out / "truncated_compressed.pcd").write_bytes(full[: len(full) // 2])
    add(
        Case(
            "truncated_compressed.pcd",
            "error",
            "PCD compressed data is truncated",
            what="binary_compressed cut short",
        )
    )

    (out / "wrong_points.pcd").write_bytes(pcd_header(2000, points=1999) + body)
    add(
        Case(
            "wrong_points.pcd",
            "error",
            "WIDTH x HEIGHT (2000 x 1) does not match POINTS (1999)",
            what="POINTS disagrees with WIDTH x HEIGHT",
        )
    )

    (out / "unknown_type.pcd").write_bytes(pcd_header(2000, type_="F F Q") + body)
    add(Case("unknown_type.pcd", "error", "unsupported type Q4", what="TYPE Q"))

    (out / "no_z.pcd").write_bytes(pcd_header(2000, fields="x y intensity") + body)
    add(Case("no_z.pcd", "error", "PCD has no z field", what="FIELDS x y intensity"))


def _point_value_cases(out: Path, wall: np.ndarray, add: Callable[[Case], None]) -> None:
    """Readable files whose points no sensor gives: NaN, one point, millimetres, huge values."""
    write_binary_pcd(out / "all_nan.pcd", np.full((2000, 3), np.nan))
    add(Case("all_nan.pcd", "error", "no valid points", what="every point NaN"))

    write_binary_pcd(out / "single_point.pcd", [[2.0, 0.0, 0.5]])
    add(Case("single_point.pcd", "error", "only 1 valid points; at least 100", what="one point"))

    write_binary_pcd(out / "identical.pcd", np.tile([[2.0, 0.1, 0.5]], (2000, 1)))
    add(Case("identical.pcd", "error", "every valid point is the same point", what="no extent"))

    t = np.linspace(0.0, 1.0, 2000)[:, None]
    write_binary_pcd(out / "collinear.pcd", np.hstack([1.5 + t, 0.5 * t, 0.2 * t]))
    add(
        Case(
            "collinear.pcd",
            "verdict",
            closed_door=False,
            what="2000 points on one line: valid, but no plane, so no door",
        )
    )

    write_binary_pcd(out / "millimetres.pcd", wall * 1000.0)
    add(Case("millimetres.pcd", "error", "values look like millimetres", what="units of mm"))

    huge = wall.copy()
    huge[:5] = 1.0e30
    write_binary_pcd(out / "coords_1e30.pcd", huge)
    add(Case("coords_1e30.pcd", "error", "coordinates reach 1e+30 m", what="corrupt values"))

    with_inf = wall.copy()
    with_inf[:25, 0] = np.inf
    with_inf[25:30, 2] = -np.inf
    write_binary_pcd(out / "some_inf.pcd", with_inf)
    add(
        Case(
            "some_inf.pcd",
            "verdict",
            note="30 points with infinite coordinates set to no-return",
            closed_door=False,
            what="a wall with 30 infinite points: those become no-return",
        )
    )

    (out / "too_many_points.pcd").write_bytes(pcd_header(MAX_POINTS + 1))
    add(
        Case(
            "too_many_points.pcd",
            "error",
            f"{MAX_POINTS + 1} points declared; the limit is {MAX_POINTS}",
            what="a header declaring more points than the limit (refused before reading)",
        )
    )


def _other_file_cases(out: Path, wall: np.ndarray, add: Callable[[Case], None]) -> None:
    """Meshes, noise, text, NPZ of the wrong layout, a bad sidecar."""
    write_ply_mesh(out / "mesh.ply")
    add(Case("mesh.ply", "error", "PLY is a mesh (162 faces)", what="triangles, not a cloud"))

    (out / "random_bytes.pcd").write_bytes(np.random.default_rng(3).bytes(4096))
    add(Case("random_bytes.pcd", "error", "not a PCD file", what="4 KiB of noise named .pcd"))

    (out / "shopping_list.pcd").write_text("eggs\nmilk\nbread\n", encoding="utf-8")
    add(Case("shopping_list.pcd", "error", "not a PCD file", what="a text file named .pcd"))

    (out / "notes.txt").write_text("not a scan\n", encoding="utf-8")
    add(Case("notes.txt", "error", "unsupported file type .txt", what="a text file"))

    np.savez(out / "no_points.npz", xyz=wall)
    add(Case("no_points.npz", "error", "NPZ has no 'points' array (arrays: xyz)", what="wrong key"))

    np.savez(out / "wrong_shape.npz", points=wall[:, :2])
    add(Case("wrong_shape.npz", "error", "'points' has shape (2000, 2)", what="(N, 2) points"))

    write_binary_pcd(out / "bad_heading.pcd", wall)
    (out / "bad_heading.json").write_text(json.dumps({"heading_deg": "north"}), encoding="utf-8")
    add(
        Case(
            "bad_heading.pcd",
            "error",
            "sidecar bad_heading.json: heading_deg must be a finite number of degrees; got 'north'",
            extra=("bad_heading.json",),
            what="a sidecar whose heading is a string",
        )
    )


def make_corpus(folder: str | Path, *, include_slow: bool = False) -> list[Case]:
    """Write the bad-input corpus into ``folder`` (created if needed); return its cases.

    Parameters
    ----------
    folder : where to write; existing files of the same names are overwritten.
    include_slow : also write the 20-million-point cloud (240 MB, tens of seconds to detect).
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    wall = wall_points(2000, rng)
    cases: list[Case] = []

    for group in (_pcd_structure_cases, _point_value_cases, _other_file_cases):
        group(out, wall, cases.append)
    if include_slow:
        write_huge_pcd(out / "twenty_million.pcd")
        cases.append(
            Case(
                "twenty_million.pcd",
                "verdict",
                note=f"subsampled {HUGE_POINTS} points to {MAX_WORKING_POINTS} (the working limit)",
                closed_door=False,
                slow=True,
                what="20 million unorganized points (240 MB): accepted and subsampled",
            )
        )
    return cases


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="where to write the corpus")
    parser.add_argument("--slow", action="store_true", help="include the 20-million-point cloud")
    args = parser.parse_args(argv)
    for case in make_corpus(args.folder, include_slow=args.slow):
        outcome = f"error: {case.message}" if case.expect == "error" else "verdict"
        print(f"{case.name:28s} {outcome}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
