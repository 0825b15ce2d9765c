"""Scan files: :func:`load_scan` reads one (and its sidecar), :func:`write_scan` writes one.

The format goes by the file's ending (:data:`SCAN_SUFFIXES`); each has its module
(:mod:`rbcdd.io.pcd`, :mod:`rbcdd.io.ply`, :mod:`rbcdd.io.npz`). Frames follow
``docs/conventions.md``: a scan stored in the camera optical frame is converted to the body
frame on load, and converted back for every coordinate reported in the input's own frame.
"""

from __future__ import annotations

import errno
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ScanError
from rbcdd.io.arrays import make_scan
from rbcdd.io.npz import read_npz
from rbcdd.io.pcd import read_pcd, write_pcd
from rbcdd.io.ply import read_open3d
from rbcdd.io.sidecar import finite, read_sidecar, sidecar_path
from rbcdd.scan import Scan, body_to_frame

SCAN_SUFFIXES = (".pcd", ".ply", ".xyz", ".npz")
"""File endings :func:`load_scan` reads."""


def check_openable(p: Path) -> None:
    """Raise the reason ``p`` cannot be opened (no such file, a symbolic link loop, a link to
    nothing), or return."""
    try:
        p.stat()
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ScanError("a symbolic link loop (the link leads back to itself)") from None
        if p.is_symlink():
            raise ScanError("a symbolic link to a file that does not exist") from None
        if exc.errno in (errno.ENOENT, errno.ENOTDIR):
            raise ScanError("no such file") from None
        raise ScanError(f"cannot read: {exc.strerror or exc}") from None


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
    check_openable(p)
    if not p.is_file():
        raise ScanError("not a file")
    suffix = p.suffix.lower()
    if suffix not in SCAN_SUFFIXES:
        raise ScanError(
            f"unsupported file type {suffix or '(none)'}; use {', '.join(SCAN_SUFFIXES)}"
        )
    if heading_deg is not None and not finite(heading_deg):
        raise ScanError(f"heading {heading_deg} is not a finite number of degrees")
    sidecar = read_sidecar(p)
    if p.stat().st_size == 0:
        raise ScanError("file is empty")
    try:
        if suffix == ".pcd":
            xyz, rgb = read_pcd(p)
        elif suffix == ".npz":
            xyz, rgb = read_npz(p)
        else:
            xyz, rgb = read_open3d(p)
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
