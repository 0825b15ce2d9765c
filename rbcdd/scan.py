"""The :class:`Scan` type, its readers and writers (PCD, PLY, XYZ, NPZ), sidecars and frames.

Frames follow CONVENTIONS.md: the library works in the sensor *body* frame (x forward, y left,
z up); a scan stored in the camera *optical* frame (x right, y down, z forward, as OpenNI and
PCL captures are) is converted on load with ``x_b = z_o, y_b = -x_o, z_b = -y_o`` and
converted back for every coordinate reported in the input's own frame.

The PCD reader is our own (ascii, binary, binary_compressed) so that an organized scan keeps
its width x height and its NaNs, and so that every malformed file ends in one
:class:`~rbcdd.errors.ScanError` that says what is wrong. Files are written with pypcd4.

Points at exactly (0, 0, 0) are no returns (drivers that write no NaN put them there). An
unorganized cloud that one depth camera took is put back on its image grid
(:mod:`rbcdd.organize`); one that no single camera took stays unorganized, subsampled beyond
:data:`MAX_WORKING_POINTS`.
"""

from __future__ import annotations

import json
import math
import re
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.organize import MIN_POINTS as MIN_GRID_POINTS
from rbcdd.organize import organize as to_grid

SCAN_SUFFIXES = (".pcd", ".ply", ".xyz", ".npz")
"""File endings :func:`load_scan` reads."""

MAX_POINTS = 20_000_000
"""Largest number of points a file may declare; larger files are refused before decoding."""

MAX_WORKING_POINTS = 640 * 480
"""Unorganized clouds above this are subsampled (deterministically) to bound the work: one frame
of the method's camera. (The kNN path takes ~10 s and 1.5 GB here; at 2 million, 90 s and 9 GB.)"""

# a scan read as body frame looks optical when fewer returns than this share lie ahead of the
# sensor and more than this share above it
_OPTICAL_AHEAD = 0.8
_OPTICAL_ABOVE = 0.95

MIN_VALID_POINTS = 100
"""Fewer finite points than this is not a scan the pipeline can say anything about."""

MAX_ABS_COORD_M = 1.0e3
"""Coordinates beyond this many metres are refused (corrupt data or the wrong units)."""

MILLIMETRE_MEDIAN_RANGE = 100.0
"""A median range above this many 'metres' means the file is in millimetres."""

LABELS = ("closed", "open", "half_open", "wall", "niche", "none")


@dataclass(frozen=True)
class Scan:
    """One scan, in the sensor body frame.

    Attributes
    ----------
    points : (H, W, 3) or (N, 3) float32, metres, body frame; NaN where there was no return.
    source_frame : "body" or "optical", the frame the input was stored in.
    heading_deg : the heading given with the scan (CLI or sidecar), or None.
    heading_source : "cli", "sidecar" or None (the pipeline then estimates it).
    sidecar : the sidecar JSON, as read (ground truth keys for datasets).
    rgb : (H, W, 3) or (N, 3) uint8 colours, or None.
    path : where it was read from, if anywhere.
    notes : what the loader did to the data (a grid recovered, subsampling, invalid values
        set to NaN).
    """

    points: np.ndarray
    source_frame: str = "body"
    heading_deg: float | None = None
    heading_source: str | None = None
    sidecar: dict[str, Any] = field(default_factory=dict)
    rgb: np.ndarray | None = None
    path: str | None = None
    notes: tuple[str, ...] = ()

    @property
    def organized(self) -> bool:
        """True for an (H, W, 3) image-shaped scan."""
        return self.points.ndim == 3

    @property
    def name(self) -> str:
        return Path(self.path).name if self.path else "<array>"

    def body_to_source(self, xyz: np.ndarray) -> np.ndarray:
        """Convert body-frame coordinates ``(..., 3)`` to the scan's own frame."""
        return body_to_frame(xyz, self.source_frame)


def optical_to_body(xyz: np.ndarray) -> np.ndarray:
    """Camera optical frame (x right, y down, z forward) to body frame (x fwd, y left, z up)."""
    out = np.empty_like(xyz)
    out[..., 0] = xyz[..., 2]
    out[..., 1] = -xyz[..., 0]
    out[..., 2] = -xyz[..., 1]
    return out


def body_to_optical(xyz: np.ndarray) -> np.ndarray:
    """Inverse of :func:`optical_to_body`."""
    out = np.empty_like(xyz)
    out[..., 0] = -xyz[..., 1]
    out[..., 1] = -xyz[..., 2]
    out[..., 2] = xyz[..., 0]
    return out


def body_to_frame(xyz: np.ndarray, frame: str) -> np.ndarray:
    """Body-frame coordinates into ``frame`` ("body" or "optical")."""
    if frame == "optical":
        return body_to_optical(xyz)
    if frame == "body":
        return np.array(xyz, copy=True)
    raise ScanError(f"unknown frame {frame!r}; use 'body' or 'optical'")


# --------------------------------------------------------------------------------------------
# PCD


_PCD_TYPES = {
    ("F", 4): np.float32,
    ("F", 8): np.float64,
    ("U", 1): np.uint8,
    ("U", 2): np.uint16,
    ("U", 4): np.uint32,
    ("U", 8): np.uint64,
    ("I", 1): np.int8,
    ("I", 2): np.int16,
    ("I", 4): np.int32,
    ("I", 8): np.int64,
}
_HEADER_KEYS = (
    "VERSION",
    "FIELDS",
    "SIZE",
    "TYPE",
    "COUNT",
    "WIDTH",
    "HEIGHT",
    "VIEWPOINT",
    "POINTS",
    "DATA",
)


@dataclass(frozen=True)
class PcdHeader:
    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    points: int
    data: str

    def dtype(self) -> np.dtype[Any]:
        parts = []
        for i, (name, size, typ, count) in enumerate(
            zip(self.fields, self.sizes, self.types, self.counts, strict=True)
        ):
            base = np.dtype(_PCD_TYPES[(typ, size)]).newbyteorder("<")
            unique = f"{name}__{i}" if self.fields.count(name) > 1 or name == "_" else name
            parts.append((unique, base, (count,)) if count > 1 else (unique, base))
        return np.dtype(parts)


def _parse_pcd_header(raw: bytes) -> tuple[PcdHeader, int]:
    """Parse the text header; return it and the byte offset where the data starts."""
    values: dict[str, list[str]] = {}
    offset = 0
    while True:
        end = raw.find(b"\n", offset)
        if end < 0:
            if offset >= len(raw):
                what = "PCD header is incomplete (no DATA line)" if values else "not a PCD file"
                raise ScanError(what)
            end = len(raw)  # the last line ends the file without a newline
        line_bytes = raw[offset:end]
        offset = end + 1
        try:
            line = line_bytes.decode("ascii").strip()
        except UnicodeDecodeError:
            raise ScanError("not a PCD file (binary bytes in the header)") from None
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        key = key.upper()
        if key not in _HEADER_KEYS:
            raise ScanError(
                f"PCD header has an unknown line {line[:40]!r}" if values else "not a PCD file"
            )
        values[key] = rest
        if key == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "HEIGHT", "DATA"):
        if key not in values:
            raise ScanError(f"PCD header lacks {key}")
    fields = tuple(values["FIELDS"])
    n = len(fields)
    try:
        sizes = tuple(int(s) for s in values["SIZE"])
        counts = tuple(int(c) for c in values.get("COUNT", ["1"] * n))
        width = int(values["WIDTH"][0])
        height = int(values["HEIGHT"][0])
        points = int(values["POINTS"][0]) if "POINTS" in values else width * height
    except (ValueError, IndexError):
        raise ScanError(
            "PCD header has a malformed number in SIZE, COUNT, WIDTH, HEIGHT or POINTS"
        ) from None
    types = tuple(t.upper() for t in values["TYPE"])
    if not (len(sizes) == len(types) == len(counts) == n) or n == 0:
        raise ScanError(
            f"PCD header: FIELDS ({n}), SIZE ({len(sizes)}), TYPE ({len(types)}) and COUNT "
            f"({len(counts)}) must have the same length"
        )
    for name, size, typ, count in zip(fields, sizes, types, counts, strict=True):
        if (typ, size) not in _PCD_TYPES:
            raise ScanError(f"PCD field {name!r} has an unsupported type {typ}{size}")
        if count < 1:
            raise ScanError(f"PCD field {name!r} has COUNT {count}")
    if width < 0 or height < 0 or points < 0:
        raise ScanError("PCD header has a negative WIDTH, HEIGHT or POINTS")
    if width * height != points:
        raise ScanError(
            f"PCD header: WIDTH x HEIGHT ({width} x {height}) does not match POINTS ({points})"
        )
    if points > MAX_POINTS:
        raise ScanError(f"{points} points declared; the limit is {MAX_POINTS}")
    data = values["DATA"][0].lower() if values["DATA"] else ""
    if data not in ("ascii", "binary", "binary_compressed"):
        raise ScanError(f"PCD DATA {data!r} is not ascii, binary or binary_compressed")
    for axis in "xyz":
        if axis not in fields:
            raise ScanError(f"PCD has no {axis} field (fields: {' '.join(fields)})")
        if (c := counts[fields.index(axis)]) != 1:
            raise ScanError(f"PCD field {axis!r} has COUNT {c}; expected 1")
    header = PcdHeader(fields, sizes, types, counts, width, height, points, data)
    try:
        header.dtype()
    except (ValueError, OverflowError):  # numpy refuses a record this large
        raise ScanError(f"PCD header: a point of COUNT {max(counts)} values is too large") from None
    return header, offset


def _decode_pcd_body(header: PcdHeader, body: bytes) -> np.ndarray:
    dtype = header.dtype()
    n = header.points
    if header.data == "binary":
        need = n * dtype.itemsize
        if len(body) < need:
            raise ScanError(f"PCD data is truncated: {len(body)} of {need} bytes")
        return np.frombuffer(body, dtype=dtype, count=n)
    if header.data == "binary_compressed":
        if len(body) < 8:
            raise ScanError("PCD compressed data is truncated (no size header)")
        compressed, uncompressed = np.frombuffer(body[:8], dtype="<u4")
        need = n * dtype.itemsize
        if int(uncompressed) != need:
            raise ScanError(
                f"PCD compressed data holds {uncompressed} bytes; {n} points need {need}"
            )
        if len(body) - 8 < int(compressed):
            raise ScanError(
                f"PCD compressed data is truncated: {len(body) - 8} of {compressed} bytes"
            )
        import lzf  # python-neo-lzf, a dependency of pypcd4

        try:
            raw = lzf.decompress(body[8 : 8 + int(compressed)], int(uncompressed)) if need else b""
        except (ValueError, OSError) as exc:
            raise ScanError(f"PCD compressed data is corrupt: {exc}") from None
        if raw is None or len(raw) != need:
            raise ScanError("PCD compressed data is corrupt (wrong decompressed size)")
        # binary_compressed stores each field's column contiguously
        out = np.empty(n, dtype=dtype)
        pos = 0
        for name in dtype.names or ():
            sub = dtype.fields[name][0]  # type: ignore[index]
            size = n * sub.itemsize
            out[name] = np.frombuffer(
                raw, dtype=sub.base, count=n * max(1, int(np.prod(sub.shape))), offset=pos
            ).reshape((n, *sub.shape))
            pos += size
        return out
    # ascii
    text = body.decode("ascii", errors="replace")
    rows = [r for r in text.splitlines() if r.strip()]
    width = sum(header.counts)
    if len(rows) < n:
        raise ScanError(f"PCD ascii data is truncated: {len(rows)} of {n} rows")
    if n * width > len(body):  # each value takes at least one byte: a COUNT larger than the data
        raise ScanError(
            f"PCD ascii data is truncated: {n} rows of {width} values need more than "
            f"{len(body)} bytes"
        )
    flat = np.empty((n, width), dtype=np.float64)
    for i, row in enumerate(rows[:n]):
        parts = row.split()
        if len(parts) != width:
            raise ScanError(f"PCD ascii row {i + 1} has {len(parts)} values; expected {width}")
        try:
            flat[i] = [float(p) for p in parts]
        except ValueError:
            raise ScanError(f"PCD ascii row {i + 1} has a value that is not a number") from None
    out = np.empty(n, dtype=dtype)
    col = 0
    for name, count in zip(dtype.names or (), header.counts, strict=True):
        sub = dtype.fields[name][0]  # type: ignore[index]
        vals = flat[:, col : col + count]
        if name in ("rgb", "rgba") and sub.base == np.float32 and count == 1:
            # PCL writes a float rgb field in ascii as its packed uint32 (the float text would
            # lose the colour); whole numbers are those bits, anything else a float as written
            v = vals[:, 0]
            whole = (v >= 1) & (v < 2.0**32) & (np.floor(v) == v)
            bits = np.where(whole, v, 0).astype(np.uint32).view(np.float32)
            with np.errstate(over="ignore", invalid="ignore"):
                out[name] = np.where(whole, bits, v.astype(np.float32))
            col += count
            continue
        if sub.base.kind in "ui":
            info = np.iinfo(sub.base)
            with np.errstate(invalid="ignore"):
                vals = np.nan_to_num(vals, nan=0.0)
            if (vals < info.min).any() or (vals > info.max).any():
                raise ScanError(f"PCD ascii field {name!r} has a value out of its type's range")
        with np.errstate(over="ignore"):  # beyond float32: inf, then no-return with a note
            out[name] = vals.reshape((n, *sub.shape)) if count > 1 else vals[:, 0]
        col += count
    return out


def _rgb_from_packed(values: np.ndarray) -> np.ndarray:
    if values.dtype.itemsize == 4:
        packed = np.ascontiguousarray(values).view(np.uint32)
    else:  # not PCL's packing; take the value as a number, NaN and out-of-range as 0
        v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        packed = np.where((v >= 0) & (v < 2.0**32), v, 0).astype(np.uint32)
    r = (packed >> 16) & 0xFF
    g = (packed >> 8) & 0xFF
    b = packed & 0xFF
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def read_pcd(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a PCD file: ``(points, rgb)``, organized (H, W, 3) when HEIGHT > 1."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScanError(f"cannot read: {exc.strerror or exc}") from None
    if not raw:
        raise ScanError("file is empty")
    header, offset = _parse_pcd_header(raw)
    if header.points == 0:
        raise ScanError("PCD declares 0 points")
    rec = _decode_pcd_body(header, raw[offset:])
    names = header.dtype().names or ()

    def col(name: str) -> np.ndarray:
        key = name if name in names else f"{name}__{header.fields.index(name)}"
        return np.asarray(rec[key], dtype=np.float64).reshape(-1)

    with np.errstate(over="ignore", invalid="ignore"):
        xyz = np.stack([col("x"), col("y"), col("z")], axis=1)
    rgb = None
    for cname in ("rgb", "rgba"):
        if cname in header.fields and header.counts[header.fields.index(cname)] == 1:
            key = cname if cname in names else f"{cname}__{header.fields.index(cname)}"
            rgb = _rgb_from_packed(np.asarray(rec[key]))
            break
    if header.height > 1:
        xyz = xyz.reshape(header.height, header.width, 3)
        if rgb is not None:
            rgb = rgb.reshape(header.height, header.width, 3)
    return xyz, rgb


def write_pcd(
    path: Path,
    points: np.ndarray,
    rgb: np.ndarray | None = None,
    encoding: str = "binary_compressed",
) -> None:
    """Write ``points`` ((H, W, 3) organized or (N, 3)) as PCD with pypcd4, keeping NaNs."""
    from pypcd4 import Encoding, PointCloud

    pts = np.asarray(points, dtype=np.float32)
    h, w = (pts.shape[0], pts.shape[1]) if pts.ndim == 3 else (1, pts.shape[0])
    flat = pts.reshape(-1, 3)
    if rgb is not None:
        c = np.asarray(rgb, dtype=np.uint32).reshape(-1, 3)
        packed = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32)
        # ascii: pypcd4 prints floats with 10 decimals, which loses a packed float rgb; as U4 it
        # prints the integer (PCL's own ascii form, read by PCL and Open3D alike)
        rgb_type = np.uint32 if encoding == "ascii" else np.float32
        pc = PointCloud.from_points(
            [flat[:, 0], flat[:, 1], flat[:, 2], packed.view(rgb_type)],
            ("x", "y", "z", "rgb"),
            (np.float32, np.float32, np.float32, rgb_type),
        )
    else:
        pc = PointCloud.from_xyz_points(flat)
    pc.metadata = pc.metadata.derive(width=w, height=h)
    pc.save(str(path), encoding=Encoding(encoding))


# --------------------------------------------------------------------------------------------
# PLY, XYZ, NPZ


_PLY_FACES = re.compile(rb"element\s+face\s+(\d+)")


def _read_open3d(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    import open3d as o3d

    with path.open("rb") as fh:
        head = fh.read(4096)
    if path.suffix.lower() == ".ply":
        if not head.startswith(b"ply"):
            raise ScanError("not a PLY file")
        m = _PLY_FACES.search(head)
        if m and int(m.group(1)) > 0:
            raise ScanError(
                f"PLY is a mesh ({int(m.group(1))} faces), not a scan; export its points as a cloud"
            )
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    fmt = "ply" if path.suffix.lower() == ".ply" else "xyz"
    cloud = o3d.io.read_point_cloud(path, format=fmt)  # open3d takes a PathLike
    xyz = np.asarray(cloud.points, dtype=np.float64)
    if xyz.size == 0:
        raise ScanError("no points could be read (empty or malformed file)")
    rgb = (np.asarray(cloud.colors) * 255).round().astype(np.uint8) if cloud.has_colors() else None
    return xyz, rgb


def _read_npz(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        # our own handle: np.load leaves its own open when the zip is corrupt (ResourceWarning)
        with path.open("rb") as fh:
            magic = fh.read(6)
            fh.seek(0)
            if magic.startswith(b"\x93NUMPY"):
                raise ScanError(
                    "a single .npy array, not an NPZ archive; save with numpy.savez(points=...)"
                )
            if not magic.startswith((b"PK\x03\x04", b"PK\x05\x06")):
                raise ScanError("not an NPZ archive (no zip signature)")
            with np.load(fh, allow_pickle=False) as data:
                if "points" not in data.files:
                    names = ", ".join(data.files) or "none"
                    raise ScanError(f"NPZ has no 'points' array (arrays: {names})")
                pts = data["points"]
                rgb = data["rgb"] if "rgb" in data.files else None
    except ScanError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ScanError(f"not a readable NPZ file: {exc}") from None
    if pts.dtype.kind not in "fiu":
        raise ScanError(f"NPZ 'points' has dtype {pts.dtype}; expected numbers")
    if not ((pts.ndim == 3 and pts.shape[2] == 3) or (pts.ndim == 2 and pts.shape[1] == 3)):
        raise ScanError(f"NPZ 'points' has shape {pts.shape}; expected (H, W, 3) or (N, 3)")
    if rgb is not None and (rgb.shape != pts.shape or rgb.dtype.kind not in "iu"):
        rgb = None
    return pts.astype(np.float64), (None if rgb is None else rgb.astype(np.uint8))


# --------------------------------------------------------------------------------------------
# Sidecars and loading


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the float range
        return False


def sidecar_path(path: Path) -> Path:
    return path.with_suffix(".json")


def read_sidecar(path: Path) -> dict[str, Any]:
    """Read ``NAME.json`` beside ``NAME.pcd``; ``{}`` when there is none. Types are checked."""
    side = sidecar_path(path)
    if not side.is_file():
        return {}
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScanError(f"sidecar {side.name} is not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise ScanError(f"sidecar {side.name} must hold a JSON object")
    if "heading_deg" in data:
        h = data["heading_deg"]
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not _finite(h):
            raise ScanError(
                f"sidecar {side.name}: heading_deg must be a finite number of degrees; "
                f"got {h!r:.40}"
            )
    if "frame" in data and data["frame"] not in ("body", "optical"):
        raise ScanError(
            f"sidecar {side.name}: frame must be 'body' or 'optical'; got {data['frame']!r}"
        )
    if "label" in data and data["label"] not in LABELS:
        raise ScanError(
            f"sidecar {side.name}: label must be one of {', '.join(LABELS)}; got {data['label']!r}"
        )
    return data


def validate_points(xyz: np.ndarray) -> tuple[np.ndarray, tuple[str, ...]]:
    """Check units and content; return float32 points (non-finite set to NaN) and notes."""
    notes: list[str] = []
    pts = np.array(xyz, dtype=np.float64, copy=True)
    finite = np.isfinite(pts).all(axis=-1)
    bad = np.isinf(pts).any(axis=-1)
    if bad.any():
        notes.append(f"{int(bad.sum())} points with infinite coordinates set to no-return")
    # (0, 0, 0) is where drivers that write no NaN put a pixel without a return (the Azure
    # Kinect SDK, many depth-image converters); no sensor returns its own centre
    origin = finite & (pts == 0.0).all(axis=-1)
    if origin.any():
        notes.append(
            f"{int(origin.sum())} points at the sensor's origin (0, 0, 0) taken as no return"
        )
        finite &= ~origin
    pts[~finite] = np.nan
    n_valid = int(finite.sum())
    if n_valid == 0:
        if origin.any():
            nan = int((~finite).sum()) - int(origin.sum())
            raise ScanError(
                f"scan has no valid points ({int(origin.sum())} at (0, 0, 0), no return"
                + (f"; {nan} NaN)" if nan else ")")
            )
        raise ScanError("scan has no valid points (all NaN or empty)")
    if n_valid < MIN_VALID_POINTS:
        raise ScanError(
            f"scan has only {n_valid} valid points; at least {MIN_VALID_POINTS} are needed"
        )
    valid = pts[finite]
    biggest = float(np.abs(valid).max())
    # the median range of a regular sample is as telling as that of every point, and cheaper
    sample = valid[:: max(1, len(valid) // 20000)]
    with np.errstate(over="ignore"):  # ranges beyond 1e154 m overflow; refused below anyway
        rng = np.linalg.norm(sample, axis=1)
    median = float(np.median(rng))
    if MILLIMETRE_MEDIAN_RANGE < median < 1.0e5:
        raise ScanError(
            f"values look like millimetres (median range {median:.0f}); convert to metres"
        )
    if biggest > MAX_ABS_COORD_M:
        raise ScanError(
            f"coordinates reach {biggest:.3g} m; the limit is {MAX_ABS_COORD_M:.0f} m "
            "(corrupt or wrong units)"
        )
    if float(np.ptp(valid, axis=0).max()) < 1e-6:
        raise ScanError("every valid point is the same point: the scan has no extent")
    return pts.astype(np.float32), tuple(notes)


def load_scan(
    path: str | Path,
    *,
    frame: str | None = None,
    heading_deg: float | None = None,
) -> Scan:
    """Read a scan file and its sidecar into a body-frame :class:`Scan`.

    Parameters
    ----------
    path : a ``.pcd``, ``.ply``, ``.xyz`` or ``.npz`` file.
    frame : "body" or "optical"; None takes the sidecar's ``frame``, else "body".
    heading_deg : heading given on the command line; it wins over the sidecar's.

    Raises
    ------
    ScanError : with a message naming the problem (the caller adds the file name).
    """
    p = Path(path)
    if not p.exists():
        raise ScanError("no such file")
    if not p.is_file():
        raise ScanError("not a file")
    suffix = p.suffix.lower()
    if suffix not in SCAN_SUFFIXES:
        raise ScanError(
            f"unsupported file type {suffix or '(none)'}; use {', '.join(SCAN_SUFFIXES)}"
        )
    if heading_deg is not None and not _finite(heading_deg):
        raise ScanError(f"heading {heading_deg} is not a finite number of degrees")
    sidecar = read_sidecar(p)
    if p.stat().st_size == 0:
        raise ScanError("file is empty")
    try:
        if suffix == ".pcd":
            xyz, rgb = read_pcd(p)
        elif suffix == ".npz":
            xyz, rgb = _read_npz(p)
        else:
            xyz, rgb = _read_open3d(p)
    except ScanError:
        raise
    except MemoryError:
        raise ScanError("file is too large to read into memory") from None
    except Exception as exc:  # a third-party reader failing on malformed bytes
        raise ScanError(f"unreadable: {type(exc).__name__}: {exc}") from None
    chosen = frame or sidecar.get("frame") or "body"
    if chosen not in ("body", "optical"):
        raise ScanError(f"unknown frame {chosen!r}; use 'body' or 'optical'")
    return make_scan(
        xyz,
        frame=chosen,
        rgb=rgb,
        heading_deg=heading_deg if heading_deg is not None else sidecar.get("heading_deg"),
        heading_source="cli"
        if heading_deg is not None
        else ("sidecar" if "heading_deg" in sidecar else None),
        sidecar=sidecar,
        path=str(p),
    )


def wrap_deg(angle: float) -> float:
    """An angle in degrees brought into [-180, 180) (a robot's yaw may run on past a turn)."""
    return (angle + 180.0) % 360.0 - 180.0


def _looks_optical(pts: np.ndarray) -> bool:
    """Whether body-frame points look like an optical frame's: a camera's returns lie in front
    of it (x > 0), with the floor below; an optical frame read as body puts x to the right
    (half behind) and z forward (nearly all above)."""
    flat = pts.reshape(-1, 3)
    flat = flat[:: max(1, len(flat) // 20000)]
    flat = flat[np.isfinite(flat).all(axis=1)]
    if len(flat) < 100:
        return False
    ahead = float(np.mean(flat[:, 0] > 0.0))
    above = float(np.mean(flat[:, 2] > 0.0))
    return ahead < _OPTICAL_AHEAD and above > _OPTICAL_ABOVE


def _organized(
    pts: np.ndarray, rgb: np.ndarray | None, notes: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]:
    """``pts`` (N, 3) on their camera's grid when :func:`rbcdd.organize.organize` finds it."""
    found = to_grid(pts, rgb)
    if isinstance(found, str):
        return pts, rgb, (*notes, f"kept unorganized (slower, less accurate): {found}")
    lat = found.lattice
    note = (
        f"unorganized cloud of {len(pts)} points put back on its camera's {lat.width}x"
        f"{lat.height} grid (fx {lat.fx:.1f}, fy {lat.fy:.1f} px)"
    )
    if found.dropped:
        note += f"; {found.dropped} points off it dropped"
    return found.points, found.rgb, (*notes, note)


def make_scan(
    xyz: np.ndarray,
    *,
    frame: str = "body",
    rgb: np.ndarray | None = None,
    heading_deg: float | None = None,
    heading_source: str | None = None,
    sidecar: dict[str, Any] | None = None,
    path: str | None = None,
    organize: bool = True,
) -> Scan:
    """Validate an array in ``frame`` and wrap it as a body-frame :class:`Scan`.

    With ``organize`` an unorganized (N, 3) cloud that one depth camera took is put back on its
    image grid (:mod:`rbcdd.organize`); a note says so, or why it stays unorganized.
    """
    arr = np.asarray(xyz)
    if arr.dtype.kind not in "fiu":
        raise ScanError(f"points have dtype {arr.dtype}; expected numbers")
    if not ((arr.ndim == 3 and arr.shape[2] == 3) or (arr.ndim == 2 and arr.shape[1] == 3)):
        raise ScanError(f"points have shape {arr.shape}; expected (H, W, 3) or (N, 3)")
    if arr.size == 0:
        raise ScanError("scan is empty")
    pts, notes = validate_points(arr)
    if frame == "optical":
        pts = optical_to_body(pts)
    elif frame != "body":
        raise ScanError(f"unknown frame {frame!r}; use 'body' or 'optical'")
    if pts.ndim == 2:
        keep = np.isfinite(pts).all(axis=1)
        if not keep.all():
            pts = pts[keep]
            rgb = rgb[keep] if rgb is not None else None
        if organize and len(pts) >= MIN_GRID_POINTS:
            pts, rgb, notes = _organized(pts, rgb, notes)
    if pts.ndim == 2:
        if len(pts) > MAX_WORKING_POINTS:
            idx = np.sort(
                np.random.default_rng(0).choice(len(pts), MAX_WORKING_POINTS, replace=False)
            )
            notes = (
                *notes,
                f"subsampled {len(pts)} points to {MAX_WORKING_POINTS} (the working limit)",
            )
            pts = pts[idx]
            rgb = rgb[idx] if rgb is not None else None
    if heading_deg is not None and not _finite(heading_deg):
        raise ScanError(f"heading {heading_deg} is not a finite number of degrees")
    if frame == "body" and _looks_optical(pts):
        notes = (
            *notes,
            "this looks like a camera optical frame (z forward, as OpenNI and PCL store "
            "captures: most points lie above the sensor, half of them behind it), read as the "
            'body frame; if so, give --frame optical or "frame": "optical" in the sidecar',
        )
    return Scan(
        points=np.ascontiguousarray(pts, dtype=np.float32),
        source_frame=frame,
        heading_deg=None if heading_deg is None else wrap_deg(float(heading_deg)),
        heading_source=heading_source if heading_deg is not None else None,
        sidecar=dict(sidecar or {}),
        rgb=rgb,
        path=path,
        notes=notes,
    )


def write_scan(
    path: str | Path,
    points: np.ndarray,
    *,
    sidecar: dict[str, Any] | None = None,
    frame: str = "body",
    rgb: np.ndarray | None = None,
    encoding: str = "binary_compressed",
) -> Path:
    """Write body-frame ``points`` to ``path`` (.pcd, .ply or .npz) in ``frame``, plus its sidecar.

    The sidecar gets ``"frame": frame`` so that :func:`load_scan` reads the file back as written.
    """
    p = Path(path)
    pts = body_to_frame(np.asarray(points, dtype=np.float32), frame)
    suffix = p.suffix.lower()
    p.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".pcd":
        write_pcd(p, pts, rgb, encoding)
    elif suffix == ".npz":
        arrays: dict[str, np.ndarray] = {"points": pts}
        if rgb is not None:
            arrays["rgb"] = np.asarray(rgb, dtype=np.uint8)
        np.savez_compressed(p, **arrays)  # type: ignore[arg-type]
    elif suffix == ".ply":
        import open3d as o3d

        flat = pts.reshape(-1, 3)
        keep = np.isfinite(flat).all(axis=1)
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(flat[keep].astype(np.float64)))
        if rgb is not None:
            cloud.colors = o3d.utility.Vector3dVector(np.asarray(rgb).reshape(-1, 3)[keep] / 255.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            o3d.io.write_point_cloud(p, cloud, write_ascii=False)
    else:
        raise ScanError(f"cannot write {suffix or '(none)'}; use .pcd, .ply or .npz")
    if sidecar is not None or frame != "body":
        data = dict(sidecar or {})
        data["frame"] = frame
        sidecar_path(p).write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return p
