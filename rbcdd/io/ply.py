"""PLY and XYZ point clouds, read and written through Open3D.

A PLY's header is read here first: a file that holds a mesh (faces) is refused, it is not a
scan, and so is one whose header declares more vertices than the file can hold or than the
limits allow (:mod:`rbcdd.io.limits`). An XYZ file's lines are counted before Open3D reads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.io.limits import MAX_DECODED_BYTES, check_decoded, check_points

MAX_PLY_HEADER = 64 * 1024
"""Largest PLY header read (a header is a few hundred bytes; comments may add some)."""

_PLY_SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2,
    "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip
_MIN_ASCII_VERTEX_BYTES = 6  # "0 0 0\n": three values, two spaces and a line break


def ply_header(path: Path) -> tuple[str, int, int, int, set[str]]:
    """``(format, vertices, bytes per vertex, data offset, vertex property names)`` of a PLY
    file, from its header.

    Raises
    ------
    ScanError : not a PLY file, a header without ``end_header`` in its first
        :data:`MAX_PLY_HEADER` bytes, a mesh (an ``element face`` with faces), or a vertex
        element that is malformed.
    """
    with path.open("rb") as fh:
        head = fh.read(MAX_PLY_HEADER)
    if not head.startswith(b"ply"):
        raise ScanError("not a PLY file")
    end = head.find(b"end_header")
    if end < 0:
        raise ScanError(f"PLY header has no end_header in its first {MAX_PLY_HEADER} bytes")
    offset = head.find(b"\n", end) + 1 or len(head)
    fmt, n_vertices, vertex_bytes, element = "", 0, 0, ""
    names: set[str] = set()
    for raw in head[:end].split(b"\n"):
        words = raw.decode("ascii", errors="replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) >= 3:
            element = words[1]
            try:
                count = int(words[2])
            except ValueError:
                raise ScanError(f"PLY element {element!r} has a malformed count") from None
            if element == "face" and count > 0:
                raise ScanError(
                    f"PLY is a mesh ({count} faces), not a scan; export its points as a cloud"
                )
            if element == "vertex":
                n_vertices = count
        elif words[0] == "property" and element == "vertex":
            if words[1] == "list":
                raise ScanError("PLY vertex element has a list property; not a point cloud")
            vertex_bytes += _PLY_SIZES.get(words[1], 8)
            names.add(words[-1])
    return fmt, n_vertices, vertex_bytes, offset, names


def read_open3d(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a PLY or XYZ point cloud: ``(points (N, 3), rgb (N, 3) or None)``."""
    import open3d as o3d

    size = path.stat().st_size
    if path.suffix.lower() == ".ply":
        fmt, n, vertex_bytes, offset, names = ply_header(path)
        check_points(n, "vertices")
        # Open3D holds each vertex as three doubles, and as many for a colour and a normal
        held = 24 * (1 + bool({"red", "r"} & names) + bool({"nx", "normal_x"} & names))
        check_decoded(n * held, f"the PLY's {n} vertices")
        data = size - offset
        if fmt.startswith("binary") and n * vertex_bytes > data:
            raise ScanError(
                f"PLY data is truncated: {n} vertices of {vertex_bytes} bytes need "
                f"{n * vertex_bytes}; the file holds {data}"
            )
        if fmt == "ascii" and n * _MIN_ASCII_VERTEX_BYTES > data:
            raise ScanError(f"PLY declares {n} vertices; its {data} bytes of text hold fewer")
    else:
        check_decoded(size, "the XYZ file's text")
        with path.open("rb") as fh:
            lines = sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 22), b""))
        check_points(lines, "lines of points")
        check_decoded(lines * 72, f"the XYZ file's {lines} points")
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    fmt_name = "ply" if path.suffix.lower() == ".ply" else "xyz"
    cloud = o3d.io.read_point_cloud(path, format=fmt_name)  # open3d takes a PathLike
    xyz = np.asarray(cloud.points, dtype=np.float64)
    if xyz.size == 0:
        raise ScanError("no points could be read (empty or malformed file)")
    rgb = (np.asarray(cloud.colors) * 255).round().astype(np.uint8) if cloud.has_colors() else None
    return xyz, rgb


__all__ = ["MAX_DECODED_BYTES", "MAX_PLY_HEADER", "ply_header", "read_open3d"]
