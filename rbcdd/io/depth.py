"""Depth images and the pinhole cameras that took them: from pixels to points.

A depth camera gives an image of ranges along its optical axis; with the camera's intrinsics
(focal lengths and principal point, in pixels) each pixel ``(u, v)`` of depth ``z`` becomes the
point ``((u - cx) z / fx, (v - cy) z / fy, z)`` in the camera's *optical* frame (x right, y down,
z forward; :func:`rbcdd.scan.optical_to_body` takes it to the body frame).

Here are the pieces around that step:

- :class:`Intrinsics`, read from ``fx,fy,cx,cy`` text (:func:`parse_intrinsics`) or a ROS camera
  calibration YAML (:func:`read_camera_info_yaml`);
- :func:`backproject`, the step itself;
- :func:`read_depth_png` and :func:`write_depth_png`: 16-bit single-channel PNGs in millimetres
  (``scale`` 1000) or TUM RGB-D's fifths of a millimetre (``scale`` 5000); :func:`read_colour`
  for the colour images beside them;
- :func:`tum_frames` and :func:`png_frames`: the frames of a TUM RGB-D sequence folder or of a
  plain folder of depth PNGs.

Every image's size is read from its header and checked against :mod:`rbcdd.io.limits` before
any pixel is decoded: a PNG of a few kilobytes can declare a picture of ten billion pixels.
"""

from __future__ import annotations

import io
import math
import struct
import warnings
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np

from rbcdd.errors import ParamError, ScanError
from rbcdd.io.limits import check_decoded, check_points

MAX_IMAGE_SIDE = 10_000
"""Largest width or height, in pixels, a camera's intrinsics may declare."""

MAX_CALIBRATION_BYTES = 1 << 20
"""Largest camera calibration YAML read (1 MiB; ROS writes about 600 bytes)."""

MAX_LIST_BYTES = 64 << 20
"""Largest ``depth.txt`` or ``rgb.txt`` read (64 MiB: about a million frames)."""

TUM_PAIRING_NS = 20_000_000
"""A TUM depth image and the colour image nearest in time are paired within this (20 ms)."""


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: focal lengths and principal point in pixels, image size.

    Attributes
    ----------
    fx, fy : float
        Focal lengths, pixels; positive.
    cx, cy : float
        Principal point, pixels (column, row of the optical axis; 0 is the centre of the first
        pixel, as in ROS's ``K``).
    width, height : int
        Image size, pixels, each in 1..:data:`MAX_IMAGE_SIDE`.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ScanError(f"intrinsics: {name} must be a number of pixels; got {value!r}")
            if not math.isfinite(float(value)):
                raise ScanError(f"intrinsics: {name} must be finite; got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("fx", "fy"):
            if getattr(self, name) <= 0:
                raise ScanError(
                    f"intrinsics: focal length {name} must be positive; got {getattr(self, name)}"
                )
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ScanError(f"intrinsics: {name} must be a whole number of pixels")
            if not 1 <= int(value) <= MAX_IMAGE_SIDE:
                raise ScanError(
                    f"intrinsics: {name} must be in 1..{MAX_IMAGE_SIDE} pixels; got {value}"
                )
            object.__setattr__(self, name, int(value))

    def matrix(self) -> np.ndarray:
        """The (3, 3) camera matrix ``K`` (pixels)."""
        return np.array(
            [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64
        )


TUM_INTRINSICS = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
"""The intrinsics the TUM RGB-D benchmark documents for its depth images (ROS's default for a
Kinect-class camera; each sequence's own calibration differs from it by a few pixels)."""

TUM_DEPTH_SCALE = 5000.0
"""TUM RGB-D depth PNGs hold depth in units of 1/5000 m (a value of 5000 is 1 m)."""


def parse_intrinsics(text: str, width: int, height: int) -> Intrinsics:
    """Intrinsics from ``"fx,fy,cx,cy"`` (pixels) and the image size.

    Raises
    ------
    ScanError
        When the text is not four comma-separated numbers, or the values are out of range.
    """
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 4:
        raise ScanError(
            f"intrinsics {text!r:.60} must be four numbers fx,fy,cx,cy (pixels); "
            f"got {len(parts)} values"
        )
    try:
        fx, fy, cx, cy = (float(p) for p in parts)
    except ValueError:
        raise ScanError(
            f"intrinsics {text!r:.60} must be four numbers fx,fy,cx,cy (pixels)"
        ) from None
    return Intrinsics(fx, fy, cx, cy, width, height)


def _load_yaml(text: str) -> object:
    """Safe-load YAML with PyYAML or, without it, ruamel.yaml; ValueError with the first line.

    PyYAML comes with the ``dask`` extra only; ruamel.yaml is a dependency of rosbags, so one of
    the two is always there.
    """
    try:
        import yaml
    except ImportError:
        from ruamel.yaml import YAML, YAMLError

        try:
            return YAML(typ="safe", pure=True).load(text)
        except YAMLError as exc:
            raise ValueError(_first_line(exc)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(_first_line(exc)) from None


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def read_camera_info_yaml(path: Path) -> Intrinsics:
    """Intrinsics from a ROS camera calibration YAML (what ``camera_calibration`` writes).

    The keys read are ``image_width``, ``image_height`` and ``camera_matrix`` (``rows: 3``,
    ``cols: 3``, ``data``: the nine entries of ``K`` row by row). ``distortion_model``,
    ``distortion_coefficients``, ``rectification_matrix`` and ``projection_matrix`` may be
    present and are not used: depth is back-projected with the pinhole ``K`` alone, so a lens
    with strong distortion should be given a rectified depth image.

    Raises
    ------
    ScanError
        When the file is larger than :data:`MAX_CALIBRATION_BYTES`, is not YAML, or lacks a key.
    """
    name = Path(path).name
    try:
        size = Path(path).stat().st_size
        if size > MAX_CALIBRATION_BYTES:
            raise ScanError(
                f"camera calibration {name} is {size} bytes; at most "
                f"{MAX_CALIBRATION_BYTES // 1024} kB is read"
            )
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ScanError(f"cannot read camera calibration {name}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScanError(f"camera calibration {name} is not UTF-8 text") from None
    try:
        data = _load_yaml(text)
    except ValueError as exc:
        raise ScanError(f"camera calibration {name} is not valid YAML: {exc}") from None
    except RecursionError:
        raise ScanError(f"camera calibration {name} is nested too deeply to read") from None
    if not isinstance(data, dict):
        raise ScanError(f"camera calibration {name} must hold a YAML mapping")
    for key in ("image_width", "image_height", "camera_matrix"):
        if key not in data:
            raise ScanError(f"camera calibration {name} has no {key}")
    matrix = data["camera_matrix"]
    if not isinstance(matrix, dict) or "data" not in matrix:
        raise ScanError(f"camera calibration {name}: camera_matrix must have rows, cols and data")
    if matrix.get("rows", 3) != 3 or matrix.get("cols", 3) != 3:
        raise ScanError(
            f"camera calibration {name}: camera_matrix must be 3 x 3; got "
            f"{matrix.get('rows')!r} x {matrix.get('cols')!r}"
        )
    k = matrix["data"]
    if (
        not isinstance(k, list)
        or len(k) != 9
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in k)
    ):
        raise ScanError(f"camera calibration {name}: camera_matrix data must be nine numbers")
    if all(v == 0 for v in k):
        raise ScanError(f"camera calibration {name}: camera_matrix is all zeros (uncalibrated)")
    try:
        return Intrinsics(k[0], k[4], k[2], k[5], data["image_width"], data["image_height"])
    except ScanError as exc:
        raise ScanError(f"camera calibration {name}: {exc}") from None


def backproject(depth_m: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """Back-project a depth image to points in the camera optical frame.

    Parameters
    ----------
    depth_m : (H, W) float
        Depth along the optical axis, metres; NaN, infinite or ≤ 0 where there was no return.
    intr : Intrinsics
        The camera, of size W x H.

    Returns
    -------
    (H, W, 3) float32
        ``x = (u - cx) z / fx``, ``y = (v - cy) z / fy``, ``z`` in metres, optical frame (x
        right, y down, z forward), ``u`` the column and ``v`` the row; NaN where there was no
        return.

    Raises
    ------
    ScanError
        When the image is not 2-D or its size is not the camera's.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ScanError(f"a depth image must be (H, W); got shape {depth.shape}")
    if depth.shape != (intr.height, intr.width):
        raise ScanError(
            f"depth image is {depth.shape[1]} x {depth.shape[0]} pixels; the intrinsics are for "
            f"{intr.width} x {intr.height}"
        )
    z = depth.astype(np.float64)
    with np.errstate(invalid="ignore"):
        z[~(np.isfinite(z) & (z > 0))] = np.nan
    u = np.arange(intr.width, dtype=np.float64)
    v = np.arange(intr.height, dtype=np.float64)
    out = np.empty((intr.height, intr.width, 3), dtype=np.float32)
    out[..., 0] = (u[None, :] - intr.cx) * z / intr.fx
    out[..., 1] = (v[:, None] - intr.cy) * z / intr.fy
    out[..., 2] = z
    return out


# --------------------------------------------------------------------------------------------
# PNG and JPEG images

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_COLOUR_TYPES = {
    0: ("greyscale", 1),
    2: ("RGB", 3),
    3: ("palette", 1),
    4: ("greyscale+alpha", 2),
    6: ("RGBA", 4),
}


@dataclass(frozen=True)
class PngHeader:
    """What a PNG's IHDR chunk declares.

    Attributes
    ----------
    width, height : int
        Pixels.
    bit_depth : int
        Bits per sample (1, 2, 4, 8 or 16).
    colour_type : int
        0 greyscale, 2 RGB, 3 palette, 4 greyscale with alpha, 6 RGBA.
    """

    width: int
    height: int
    bit_depth: int
    colour_type: int

    @property
    def channels(self) -> int:
        return _PNG_COLOUR_TYPES.get(self.colour_type, ("", 4))[1]

    def describe(self) -> str:
        """In words, e.g. ``"8-bit RGB"``."""
        kind = _PNG_COLOUR_TYPES.get(self.colour_type, (f"colour type {self.colour_type}", 4))[0]
        return f"{self.bit_depth}-bit {kind}"

    def check_size(self, what: str) -> None:
        """Refuse, before decoding, a picture larger than :mod:`rbcdd.io.limits` allows."""
        n = self.width * self.height
        # what the decoder holds (samples of at least a byte) and the float32 image made of it
        per_pixel = self.channels * max(1, self.bit_depth // 8) + 4
        check_decoded(n * per_pixel, f"{what}'s {self.width} x {self.height} pixels")
        check_points(n, f"pixels in {what}")


def png_header(data: bytes) -> PngHeader:
    """Read a PNG's IHDR from its first 26 bytes, without decoding anything.

    Raises
    ------
    ScanError
        When ``data`` does not start with a PNG signature and an IHDR chunk.
    """
    head = bytes(data[:26])
    if not head.startswith(PNG_SIGNATURE):
        raise ScanError("not a PNG (no PNG signature)")
    if len(head) < 26 or head[12:16] != b"IHDR":
        raise ScanError("PNG is truncated or malformed (no IHDR chunk)")
    width, height, bit_depth, colour_type = struct.unpack(">IIBB", head[16:26])
    if width == 0 or height == 0:
        raise ScanError(f"PNG declares an empty picture ({width} x {height})")
    return PngHeader(width, height, bit_depth, colour_type)


def _pillow_decode(data: bytes, what: str) -> np.ndarray:
    """Decode an image whose size was already checked; any decoder failure is a ScanError."""
    from PIL import Image

    try:
        with warnings.catch_warnings():
            # our bounds are tighter than Pillow's; its warning would only repeat them
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as img:
                img.load()
                if img.mode.startswith("I"):  # 16-bit greyscale: I;16, I;16B, or I (int32)
                    return np.asarray(img).astype(np.uint16)
                if img.mode in ("L", "RGB", "RGBA"):
                    return np.asarray(img)
                # palette, greyscale with alpha, CMYK JPEGs ...: as RGB(A)
                keep_alpha = img.mode == "P" or "A" in img.mode
                return np.asarray(img.convert("RGBA" if keep_alpha else "RGB"))
    except Image.DecompressionBombError as exc:
        raise ScanError(f"{what} is too large to decode: {exc}") from None
    except Image.UnidentifiedImageError:  # its message names a BytesIO object, not the file
        raise ScanError(f"{what} is corrupt or truncated: Pillow cannot identify it") from None
    except (OSError, SyntaxError, ValueError, EOFError, struct.error) as exc:
        raise ScanError(f"{what} is corrupt or truncated: {exc}") from None


def decode_depth_png(data: bytes, what: str = "the depth PNG") -> np.ndarray:
    """Decode a 16-bit single-channel PNG to its (H, W) uint16 values.

    The header is checked first: a PNG that is not 16-bit greyscale, or that declares more
    pixels than :mod:`rbcdd.io.limits` allows, is refused before decoding.

    Raises
    ------
    ScanError
        Naming what was found instead (``"8-bit RGB"``), a picture too large, or a corrupt PNG.
    """
    header = png_header(data)
    if header.colour_type != 0 or header.bit_depth != 16:
        raise ScanError(
            f"{what} is {header.describe()}; a depth image is a 16-bit single-channel PNG"
        )
    header.check_size(what)
    values = _pillow_decode(data, what)
    if values.shape != (header.height, header.width) or values.dtype != np.uint16:
        raise ScanError(
            f"{what} decoded to {values.dtype} {values.shape}, not the 16-bit "
            f"{header.width} x {header.height} picture its header declares"
        )
    return values


def encode_depth_png(values: np.ndarray) -> bytes:
    """Encode (H, W) uint16 values as a 16-bit greyscale PNG."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(values, dtype=np.uint16)).save(buf, format="PNG")
    return buf.getvalue()


def _read_image_file(path: Path) -> bytes:
    try:
        size = Path(path).stat().st_size
        check_decoded(size, f"image {Path(path).name}")
        return Path(path).read_bytes()
    except OSError as exc:
        raise ScanError(f"cannot read {Path(path).name}: {exc.strerror or exc}") from None


def _check_scale(scale: float) -> float:
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
        raise ParamError(f"depth scale must be a positive number of units per metre; got {scale}")
    if not math.isfinite(scale):
        raise ParamError(f"depth scale must be finite; got {scale}")
    return float(scale)


def read_depth_png(path: Path, scale: float = 1000.0) -> np.ndarray:
    """Read a 16-bit single-channel depth PNG.

    Parameters
    ----------
    path : Path
        The PNG.
    scale : float
        Units per metre: 1000 for millimetres (most drivers), 5000 for TUM RGB-D
        (:data:`TUM_DEPTH_SCALE`).

    Returns
    -------
    (H, W) float32
        Depth in metres; NaN where the PNG holds 0 (no return).

    Raises
    ------
    ScanError
        For an 8-bit or colour PNG (naming what it is), a PNG too large or corrupt, or not a PNG.
    ParamError
        For a scale that is not a positive number.
    """
    scale = _check_scale(scale)
    name = Path(path).name
    data = _read_image_file(path)
    if not data.startswith(PNG_SIGNATURE):
        raise ScanError(f"depth image {name} is not a PNG")
    values = decode_depth_png(data, f"depth image {name}")
    depth = values.astype(np.float32) / np.float32(scale)
    depth[values == 0] = np.nan
    return depth


def depth_to_units(depth_m: np.ndarray, scale: float) -> np.ndarray:
    """Depth in metres to uint16 units (``scale`` per metre): rounded, 0 for no return.

    NaN, ≤ 0 and depths beyond what 16 bits hold (65535 / ``scale`` metres) are written as 0,
    no return: a clipped value would put a false surface at the far limit.
    """
    d = np.asarray(depth_m, dtype=np.float64) * scale
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(d) & (d >= 0.5) & (d < 65535.5)
    return np.where(ok, np.rint(np.where(ok, d, 0.0)), 0.0).astype(np.uint16)


def write_depth_png(path: Path, depth_m: np.ndarray, scale: float = 1000.0) -> None:
    """Write (H, W) depth in metres as a 16-bit PNG of ``scale`` units per metre.

    No return (NaN or ≤ 0) and depths beyond 65535 / ``scale`` m are written as 0.
    """
    scale = _check_scale(scale)
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or depth.size == 0:
        raise ScanError(f"a depth image must be a non-empty (H, W) array; got shape {depth.shape}")
    Path(path).write_bytes(encode_depth_png(depth_to_units(depth, scale)))


def read_colour(path: Path) -> np.ndarray:
    """Read a colour image (PNG of 8-bit RGB, RGBA, greyscale or palette, or a JPEG).

    Returns
    -------
    (H, W, 3) uint8
        RGB; alpha is dropped and greyscale repeated in the three channels.

    Raises
    ------
    ScanError
        For a 16-bit PNG (a depth image, not colour), a picture too large, or a corrupt file.
    """
    name = Path(path).name
    data = _read_image_file(path)
    what = f"colour image {name}"
    if data.startswith(PNG_SIGNATURE):
        header = png_header(data)
        if header.bit_depth == 16:
            raise ScanError(
                f"{what} is a {header.describe()} PNG; colour images are 8-bit "
                "(a 16-bit single-channel PNG is a depth image)"
            )
        header.check_size(what)
    elif data.startswith(b"\xff\xd8"):
        _check_jpeg_size(data, what)
    else:
        raise ScanError(f"{what} is neither a PNG nor a JPEG")
    pixels = _pillow_decode(data, what)
    if pixels.ndim == 2:
        pixels = np.repeat(pixels[..., None], 3, axis=2)
    return np.ascontiguousarray(pixels[..., :3], dtype=np.uint8)


def _check_jpeg_size(data: bytes, what: str) -> None:
    """Read a JPEG's size from its header (Pillow parses only the markers here)."""
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as img:
                width, height = img.size
                bands = len(img.getbands())
    except Image.DecompressionBombError as exc:
        raise ScanError(f"{what} is too large to decode: {exc}") from None
    except Image.UnidentifiedImageError:
        raise ScanError(f"{what} is corrupt or truncated: Pillow cannot identify it") from None
    except (OSError, SyntaxError, ValueError, EOFError, struct.error) as exc:
        raise ScanError(f"{what} is corrupt or truncated: {exc}") from None
    check_decoded(width * height * (bands + 3), f"{what}'s {width} x {height} pixels")
    check_points(width * height, f"pixels in {what}")


# --------------------------------------------------------------------------------------------
# folders of frames


@dataclass(frozen=True)
class DepthFrame:
    """One depth image of a sequence, and the colour image taken with it.

    Attributes
    ----------
    stamp_ns : int
        When it was taken, integer nanoseconds (for :func:`png_frames`, the frame's index).
    depth : Path
        The depth PNG.
    rgb : Path or None
        The colour image nearest in time, or None when there is none close enough.
    """

    stamp_ns: int
    depth: Path
    rgb: Path | None


def _stamp_ns(text: str) -> int:
    """Seconds as decimal text ("1305031102.160407") to integer nanoseconds, exactly."""
    value = Decimal(text) * 1_000_000_000
    if not value.is_finite():
        raise InvalidOperation
    return int(value.to_integral_value())


def _read_list(folder: Path, name: str) -> list[tuple[int, Path]]:
    """Read a TUM ``timestamp filename`` list; each file must exist inside ``folder``."""
    path = folder / name
    try:
        size = path.stat().st_size
        if size > MAX_LIST_BYTES:
            raise ScanError(f"{name} is {size} bytes; at most {MAX_LIST_BYTES >> 20} MiB is read")
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScanError(f"cannot read {name}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScanError(f"{name} is not UTF-8 text") from None
    root = folder.resolve()
    entries: list[tuple[int, Path]] = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            if len(parts) != 2:
                raise InvalidOperation
            stamp = _stamp_ns(parts[0])
        except (InvalidOperation, ValueError):
            raise ScanError(
                f"{name} line {number} is not 'timestamp filename': {line!r:.60}"
            ) from None
        file = (folder / parts[1]).resolve()
        if not file.is_relative_to(root):
            raise ScanError(f"{name} line {number} lists {parts[1]!r:.60}, outside the folder")
        if not file.is_file():
            raise ScanError(f"{name} line {number} lists {parts[1]!r:.60}, which is missing")
        entries.append((stamp, folder / parts[1]))
    return entries


def tum_frames(folder: Path) -> list[DepthFrame]:
    """The frames of a TUM RGB-D sequence folder, in time order.

    The folder holds ``depth.txt`` and ``rgb.txt`` (lines ``timestamp filename``, seconds, ``#``
    for comments) and the ``depth/`` and ``rgb/`` images they list. Each depth image is paired
    with the colour image nearest to it in time, when that is within :data:`TUM_PAIRING_NS`
    (20 ms, the bound the benchmark's own association tool uses); a folder without
    ``rgb.txt`` gives frames without colour.

    Raises
    ------
    ScanError
        For a folder without ``depth.txt``, a line that does not parse, or a listed file that
        is missing (or lies outside the folder).
    """
    folder = Path(folder)
    if not (folder / "depth.txt").is_file():
        raise ScanError(f"{folder.name} is not a TUM RGB-D folder: it has no depth.txt")
    depth = sorted(_read_list(folder, "depth.txt"), key=lambda e: e[0])
    if not depth:
        raise ScanError(f"{folder.name}/depth.txt lists no depth images")
    rgb: list[tuple[int, Path]] = []
    if (folder / "rgb.txt").is_file():
        rgb = sorted(_read_list(folder, "rgb.txt"), key=lambda e: e[0])
    if not rgb:
        return [DepthFrame(stamp, path, None) for stamp, path in depth]
    rgb_stamps = np.array([s for s, _ in rgb], dtype=np.int64)
    depth_stamps = np.array([s for s, _ in depth], dtype=np.int64)
    after = np.clip(np.searchsorted(rgb_stamps, depth_stamps), 0, len(rgb) - 1)
    before = np.clip(after - 1, 0, len(rgb) - 1)
    nearest = np.where(
        np.abs(rgb_stamps[before] - depth_stamps) <= np.abs(rgb_stamps[after] - depth_stamps),
        before,
        after,
    )
    close = np.abs(rgb_stamps[nearest] - depth_stamps) <= TUM_PAIRING_NS
    return [
        DepthFrame(stamp, path, rgb[int(j)][1] if ok else None)
        for (stamp, path), j, ok in zip(depth, nearest, close, strict=True)
    ]


def png_frames(folder: Path) -> list[DepthFrame]:
    """The 16-bit depth PNGs of a plain folder, sorted by name.

    Such a folder has no clock: ``stamp_ns`` is each frame's index (0, 1, 2 ...), which orders
    the frames but is not a time, and no colour is paired. Whether each PNG is a 16-bit depth
    image is checked when it is read (:func:`read_depth_png`).

    Raises
    ------
    ScanError
        For a path that is not a folder or a folder without PNGs.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ScanError(f"{folder.name} is not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".png" and p.is_file())
    if not files:
        raise ScanError(f"{folder.name} holds no PNG files")
    return [DepthFrame(i, p, None) for i, p in enumerate(files)]
