"""NumPy archives: ``points`` as (H, W, 3) or (N, 3), optional ``rgb`` of the same shape."""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import BinaryIO

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.io.limits import check_decoded, check_points


def _check_members(fh: BinaryIO) -> None:
    """Refuse, from the archive's directory and each array's header alone, members that would
    inflate beyond :data:`rbcdd.io.limits.MAX_DECODED_BYTES` (or hold too many points)."""
    with zipfile.ZipFile(fh) as archive:
        for name in ("points.npy", "rgb.npy"):
            try:
                info = archive.getinfo(name)
            except KeyError:
                continue
            check_decoded(info.file_size, f"the NPZ's {name}")
            with archive.open(info) as member:
                version = np.lib.format.read_magic(member)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(member)
                else:
                    shape, _, dtype = np.lib.format.read_array_header_2_0(member)
            n_bytes = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
            check_decoded(n_bytes, f"the NPZ's {name} of shape {shape}")
            if name == "points.npy" and len(shape) >= 2:
                check_points(int(np.prod(shape[:-1], dtype=np.float64)))


def read_npz(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read ``points`` (and ``rgb``) of an NPZ archive."""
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
            _check_members(fh)
            fh.seek(0)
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
