"""PCD files (the Point Cloud Library's format): ascii, binary and binary_compressed.

The reader is rbcdd's own so that an organized scan keeps its width x height and its NaNs, and
so that every malformed file ends in one :class:`~rbcdd.errors.ScanError` that says what is
wrong. Files are written with pypcd4.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.io.limits import check_decoded, check_points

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
    check_points(points)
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
        itemsize = header.dtype().itemsize
    except (ValueError, OverflowError):  # numpy refuses a record this large
        raise ScanError(f"PCD header: a point of COUNT {max(counts)} values is too large") from None
    # ascii values are parsed into float64 first
    per_point = 8 * sum(counts) if data == "ascii" else itemsize
    check_decoded(points * per_point, f"the PCD's {points} points of {per_point} bytes")
    return header, offset


def _decode_pcd_body(header: PcdHeader, body: bytes | memoryview) -> np.ndarray:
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
            packed = bytes(body[8 : 8 + int(compressed)])
            raw = lzf.decompress(packed, int(uncompressed)) if need else b""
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
    text = bytes(body).decode("ascii", errors="replace")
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


def rgb_from_packed(values: np.ndarray) -> np.ndarray:
    if values.dtype.itemsize == 4:
        packed = np.ascontiguousarray(values).view(np.uint32)
    else:  # not PCL's packing; take the value as a number, NaN and out-of-range as 0
        v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        packed = np.where((v >= 0) & (v < 2.0**32), v, 0).astype(np.uint32)
    r = (packed >> 16) & 0xFF
    g = (packed >> 8) & 0xFF
    b = packed & 0xFF
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


_HEADER_READ = 64 * 1024  # a PCD header is a few hundred bytes; comments may add some


def read_pcd(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a PCD file: ``(points, rgb)``, organized (H, W, 3) when HEIGHT > 1.

    The header is read and checked first (:mod:`rbcdd.io.limits`), the data only once its size
    is known to be within bounds.
    """
    try:
        with path.open("rb") as fh:
            head = fh.read(_HEADER_READ)
            if not head:
                raise ScanError("file is empty")
            header, offset = _parse_pcd_header(head)
            check_decoded(path.stat().st_size - offset, "the PCD's data")
            fh.seek(0)
            raw = fh.read()
    except OSError as exc:
        raise ScanError(f"cannot read: {exc.strerror or exc}") from None
    if header.points == 0:
        raise ScanError("PCD declares 0 points")
    rec = _decode_pcd_body(header, memoryview(raw)[offset:])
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
            rgb = rgb_from_packed(np.asarray(rec[key]))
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
