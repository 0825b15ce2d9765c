"""ROS messages and numpy arrays, both ways, for messages as ``rosbags`` deserializes them.

A robot log holds the scan in one of three forms: a ``sensor_msgs/PointCloud2`` (the driver's
or ``depth_image_proc``'s cloud), a ``sensor_msgs/Image`` depth image with its
``sensor_msgs/CameraInfo``, or a ``sensor_msgs/CompressedImage`` from
``compressed_depth_image_transport``; where the camera was comes from ``tf2_msgs/TFMessage``
and ``nav_msgs/Odometry``. The decoders here take the message objects ``rosbags`` gives
(``reader.deserialize(rawdata, connection.msgtype)``); ROS1 and ROS2 messages come out as the
same classes, except where field names differ (``CameraInfo.K`` in ROS1, ``k`` in ROS2): both
spellings are read. Transforms (``tf2_msgs/TFMessage``, ``nav_msgs/Odometry``) are in
:mod:`rbcdd.io.ros_transforms`. Every malformed message ends in one
:class:`~rbcdd.errors.ScanError` that says what is wrong, and sizes are checked against
:mod:`rbcdd.io.limits` before anything is allocated.

The encoders (``points_pointcloud2``, ``depth_image`` ...) build messages of a given
``rosbags`` typestore (``get_typestore(Stores.ROS2_HUMBLE)``, or a ROS1 store, whose
``Header`` has a ``seq`` and whose ``CameraInfo`` spells ``K``); such a message serializes as
CDR (``typestore.serialize_cdr``) and as ROS1 (``typestore.serialize_ros1``).

The compressedDepth layout
--------------------------
``compressed_depth_image_transport`` writes ``format`` as ``"<encoding>; compressedDepth png"``
(older writers: ``"<encoding>; compressedDepth"``) and ``data`` as a 12-byte header, the C
struct ``ConfigHeader { int32 compressionFormat; float32 depthParam[2]; }`` copied in the
writer's byte order (little-endian on every platform ROS runs on), followed by a PNG. The
header's ``compressionFormat`` is always 0 (``INV_DEPTH``) in what the transport writes, and
its readers ignore it; the codec is named by ``format``. For ``16UC1`` the PNG holds the
millimetres as they were (``depthParam`` unused, written as zeros). For ``32FC1`` it holds the
quantized inverse depth ``q = a / depth + b``, rounded, with ``a, b = depthParam``; a reader
computes ``depth = a / (q - b)``, and ``q == 0`` is no return. The transport's defaults
(``depth_max`` 10 m, ``depth_quantization`` 100) give ``a = 100 * 101 = 10100`` and
``b = 1 - a / depth_max = -1009``: the quantization step is ``depth**2 / a``, 0.40 mm at 2 m
and 9.9 mm at 10 m, and depths from 0.152 m to 10 m are represented.
"""

from __future__ import annotations

import math
import struct
import sys
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from rbcdd.errors import ScanError
from rbcdd.io.depth import (
    PNG_SIGNATURE,
    Intrinsics,
    decode_depth_png,
    depth_to_units,
    encode_depth_png,
    png_header,
)
from rbcdd.io.limits import check_points

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

# --------------------------------------------------------------------------------------------
# building messages of any typestore


def _make(typestore: Typestore, msgtype: str, **values: Any) -> Any:
    """A message of ``typestore``'s class for ``msgtype``, its fields from ``values``.

    A field is found under its own name or in lower case (ROS1's ``CameraInfo.K`` is given as
    ``k``); a ROS1 ``Header``'s ``seq`` is 0 (rosbag writers number messages themselves).
    """
    try:
        cls = typestore.types[msgtype]
        fields = typestore.fielddefs[msgtype][1]
    except KeyError:
        raise ValueError(
            f"the typestore has no {msgtype}; register its definition "
            "(rosbags.typesys.get_types_from_msg) before encoding"
        ) from None
    kwargs: dict[str, Any] = {}
    for name, _ in fields:
        key = name if name in values else name.lower()
        if key in values:
            kwargs[name] = values[key]
        elif name == "seq":
            kwargs[name] = 0
        else:
            raise ValueError(f"{msgtype} in this typestore has a field {name!r} not filled here")
    return cls(**kwargs)


def _header(typestore: Typestore, frame_id: str, stamp: int) -> Any:
    sec, nanosec = divmod(int(stamp), 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise ValueError(f"stamp {stamp} ns is beyond what a ROS time holds (int32 seconds)")
    time = _make(typestore, "builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    return _make(typestore, "std_msgs/msg/Header", stamp=time, frame_id=str(frame_id))


def _field(msg: Any, *names: str) -> Any:
    """The first of ``names`` that ``msg`` has (ROS1 and ROS2 spell some fields differently)."""
    for name in names:
        if hasattr(msg, name):
            return getattr(msg, name)
    kind = getattr(msg, "__msgtype__", type(msg).__name__)
    raise ScanError(f"{kind} message has no {' or '.join(names)} field")


def _buffer(data: Any) -> np.ndarray:
    """A message's ``uint8[] data`` as a contiguous 1-D uint8 array, without a copy if it is one."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return np.frombuffer(data, dtype=np.uint8)
    return np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)


def stamp_ns(header: Any) -> int:
    """``header.stamp`` as integer nanoseconds.

    Reads ``sec``/``nanosec`` (ROS2, and ROS1 as rosbags presents it) or ``secs``/``nsecs``.
    """
    stamp = header.stamp
    sec = _field(stamp, "sec", "secs")
    nanosec = _field(stamp, "nanosec", "nsec", "nsecs")
    return int(sec) * 1_000_000_000 + int(nanosec)


# --------------------------------------------------------------------------------------------
# sensor_msgs/PointCloud2

POINTFIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
"""``sensor_msgs/PointField`` datatypes (INT8 .. FLOAT64) as numpy type codes."""
_POINTFIELD_NAMES = dict(
    enumerate(("INT8", "UINT8", "INT16", "UINT16", "INT32", "UINT32", "FLOAT32", "FLOAT64"), 1)
)
_FLOAT32, _FLOAT64, _INT32, _UINT32 = 7, 8, 5, 6

POINT_STEP = 16
"""Bytes per point in the clouds :func:`points_pointcloud2` writes."""


_NATIVE = "<" if sys.byteorder == "little" else ">"


@njit(cache=True)
def _float32_xyz_kernel(
    words: np.ndarray, height: int, width: int, row: int, step: int, ox: int, oy: int, oz: int
) -> np.ndarray:
    """(height, width, 3) float32 x, y, z read from a cloud's data as float32 words (rows
    ``row`` words apart, points ``step``, the fields at ``ox``, ``oy``, ``oz``), an infinite
    coordinate set to NaN."""
    out = np.empty((height, width, 3), dtype=np.float32)
    for r in range(height):
        for c in range(width):
            at = r * row + c * step
            for k, o in enumerate((ox, oy, oz)):
                v = words[at + o]
                out[r, c, k] = np.nan if np.isinf(v) else v
    return out


def pointcloud2_points(msg: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """Decode a ``sensor_msgs/PointCloud2``'s points and colours.

    The fields are read where ``fields`` puts them (any offsets and padding, ``point_step``,
    rows padded to ``row_step``, ``is_bigendian``) through one strided view of ``data``. ``x``,
    ``y``, ``z`` may be FLOAT32 or FLOAT64; a packed ``rgb`` (or ``rgba``) field of FLOAT32,
    UINT32 or INT32 holding ``0x00RRGGBB`` (``0xAARRGGBB``) gives the colours; a colour field of
    another layout is not read. Of a field name given twice, the first counts.

    Returns
    -------
    points : (height, width, 3) float32, or (width, 3) when height is 1
        Metres, in the cloud's ``header.frame_id``; NaN where there was no return (and for
        infinite values).
    rgb : same shape, uint8, or None
        Colours, when the cloud has a packed colour field.

    Raises
    ------
    ScanError
        For a cloud of more points than :data:`rbcdd.io.limits.MAX_POINTS`, missing or integer
        ``x``/``y``/``z``, an unknown datatype, a field reaching beyond ``point_step``,
        ``row_step`` shorter than ``width * point_step``, or ``data`` shorter than
        ``height * row_step``.
    """
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    check_points(height * width)
    order = ">" if msg.is_bigendian else "<"
    fields: dict[str, tuple[int, int]] = {}
    for f in msg.fields:
        name, offset, datatype = str(f.name), int(f.offset), int(f.datatype)
        if datatype not in POINTFIELD_TYPES:
            raise ScanError(
                f"PointCloud2 field {name!r} has an unknown datatype {datatype} "
                "(1-8 are INT8 .. FLOAT64)"
            )
        # some writers leave count at 0 for a single value
        end = offset + int(POINTFIELD_TYPES[datatype][1]) * max(1, int(f.count))
        if offset < 0 or end > point_step:
            raise ScanError(
                f"PointCloud2 field {name!r} (bytes {offset}-{end}) reaches beyond the "
                f"point_step of {point_step} bytes"
            )
        fields.setdefault(name, (offset, datatype))
    for axis in "xyz":
        if axis not in fields:
            listed = " ".join(str(f.name) for f in msg.fields) or "none"
            raise ScanError(f"PointCloud2 has no {axis} field (fields: {listed})")
        if (dt := fields[axis][1]) not in (_FLOAT32, _FLOAT64):
            raise ScanError(
                f"PointCloud2 field {axis!r} is {_POINTFIELD_NAMES[dt]}; x, y and z must be "
                "FLOAT32 or FLOAT64 metres"
            )
    if row_step < width * point_step:
        raise ScanError(
            f"PointCloud2 row_step {row_step} is shorter than width x point_step "
            f"({width} x {point_step} = {width * point_step} bytes)"
        )
    data = _buffer(msg.data)
    if len(data) < height * row_step:
        raise ScanError(
            f"PointCloud2 data is truncated: {len(data)} of {height * row_step} bytes "
            f"({height} rows of {row_step})"
        )
    packed = (_FLOAT32, _UINT32, _INT32)
    colour = next((c for c in ("rgb", "rgba") if c in fields and fields[c][1] in packed), None)
    shape = (height, width) if height != 1 else (width,)
    if height * width == 0:
        empty = np.empty((*shape, 3), dtype=np.float32)
        return empty, (np.empty((*shape, 3), dtype=np.uint8) if colour else None)
    fast = order == _NATIVE and all(fields[a][1] == _FLOAT32 for a in "xyz")
    steps = [fields[a][0] for a in "xyz"] + [point_step, row_step]
    fast = fast and all(v % 4 == 0 for v in steps)
    if data.ctypes.data % 8 and (colour or not fast):
        # a message's data sits where its bytes fell in the bag: reading fields from unaligned
        # memory takes numpy about twice as long as copying them to aligned memory first
        aligned = np.empty(len(data) // 8 + 1, dtype=np.float64).view(np.uint8)[: len(data)]
        aligned[:] = data
        data = aligned
    names = ["x", "y", "z"]
    formats = [order + POINTFIELD_TYPES[fields[a][1]] for a in names]
    offsets = [fields[a][0] for a in names]
    if colour:
        names.append("colour")
        formats.append(order + "u4")  # the packed bits, whatever type the field claims
        offsets.append(fields[colour][0])
    points = None
    if colour or not fast:  # one strided view of the fields the word pass does not read
        record = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
        )
        points = np.ndarray(
            (height, width), dtype=record, buffer=data, strides=(row_step, point_step)
        ).reshape(shape)
    if fast:
        # the usual layout (float32 x, y, z on 4-byte boundaries): one pass over the words
        words = data[: len(data) // 4 * 4].view(np.float32)
        ox, oy, oz, ps, rs = (v // 4 for v in steps)
        xyz = _float32_xyz_kernel(words, height, width, rs, ps, ox, oy, oz).reshape(*shape, 3)
    else:
        assert points is not None
        xyz = np.empty((*shape, 3), dtype=np.float32)
        with np.errstate(over="ignore", invalid="ignore"):  # float64 beyond float32: no return
            for i, axis in enumerate("xyz"):
                xyz[..., i] = points[axis]
        np.copyto(xyz, np.nan, where=np.isinf(xyz))  # NaN stays NaN
    rgb = None
    if colour:
        assert points is not None
        bits = points["colour"].astype(np.uint32)
        rgb = np.stack([(bits >> s) & 0xFF for s in (16, 8, 0)], axis=-1).astype(np.uint8)
    return xyz, rgb


def points_pointcloud2(
    points: np.ndarray,
    rgb: np.ndarray | None,
    frame_id: str,
    stamp_ns: int,
    typestore: Typestore,
) -> Any:
    """Encode points (and colours) as a ``sensor_msgs/msg/PointCloud2`` of ``typestore``.

    The layout is PCL's ``PointXYZRGB``: ``x``, ``y``, ``z`` FLOAT32 at bytes 0, 4, 8 and, with
    colours, a packed FLOAT32 ``rgb`` (``0x00RRGGBB``) at byte 12; ``point_step`` is 16 either
    way (without colours bytes 12-15 are zero padding, PCL's ``PointXYZ``), ``row_step`` is
    ``16 * width`` (no row padding), little-endian, ``is_dense`` False (NaN stays NaN).

    Parameters
    ----------
    points : (H, W, 3) or (N, 3) float
        Metres; an (N, 3) cloud is written with height 1.
    rgb : same shape, uint8, or None
        Colours.
    frame_id, stamp_ns : str, int
        The header: the frame the points are in, and integer nanoseconds.
    typestore : rosbags Typestore
        Whose message classes to build.
    """
    pts = np.asarray(points)
    if pts.ndim == 3 and pts.shape[2] == 3:
        height, width = pts.shape[:2]
    elif pts.ndim == 2 and pts.shape[1] == 3:
        height, width = 1, pts.shape[0]
    else:
        raise ScanError(f"points must be (H, W, 3) or (N, 3); got shape {pts.shape}")
    check_points(height * width)
    record = np.dtype(
        {
            "names": ["x", "y", "z", "rgb"],
            "formats": ["<f4", "<f4", "<f4", "<u4"],
            "offsets": [0, 4, 8, 12],
            "itemsize": POINT_STEP,
        }
    )
    cloud = np.zeros(height * width, dtype=record)
    flat = pts.reshape(-1, 3)
    for i, axis in enumerate("xyz"):
        cloud[axis] = flat[:, i]
    field_names = ["x", "y", "z"]
    if rgb is not None:
        colours = np.asarray(rgb)
        if colours.shape != pts.shape:
            raise ScanError(f"rgb must have the points' shape {pts.shape}; got {colours.shape}")
        c = colours.reshape(-1, 3).astype(np.uint32)
        cloud["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        field_names.append("rgb")
    pointfield = "sensor_msgs/msg/PointField"
    fields = [
        _make(typestore, pointfield, name=n, offset=4 * i, datatype=_FLOAT32, count=1)
        for i, n in enumerate(field_names)
    ]
    return _make(
        typestore,
        "sensor_msgs/msg/PointCloud2",
        header=_header(typestore, frame_id, stamp_ns),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=POINT_STEP,
        row_step=POINT_STEP * width,
        data=cloud.view(np.uint8).reshape(-1),
        is_dense=False,
    )


# --------------------------------------------------------------------------------------------
# sensor_msgs/Image

_MILLIMETRE_ENCODINGS = ("16UC1", "mono16")
_METRE_ENCODINGS = ("32FC1",)


def _depth_encoding(encoding: str, what: str) -> str:
    """The canonical spelling of a depth encoding, or a ScanError naming the one given."""
    for known in _MILLIMETRE_ENCODINGS + _METRE_ENCODINGS:
        if encoding.strip().lower() == known.lower():
            return known
    raise ScanError(
        f"{what} encoding {encoding!r:.40} is not a depth image; depth is 16UC1 or mono16 "
        "(millimetres) or 32FC1 (metres)"
    )


def _millimetres_to_metres(values: np.ndarray) -> np.ndarray:
    depth = values.astype(np.float32) / np.float32(1000.0)
    depth[values == 0] = np.nan
    return depth


def image_depth(msg: Any) -> np.ndarray:
    """Decode a depth ``sensor_msgs/Image`` to metres.

    ``16UC1`` and ``mono16`` hold millimetres, ``32FC1`` metres; rows may be padded
    (``step`` > ``width`` x bytes per pixel) and the data big-endian (``is_bigendian``).

    Returns
    -------
    (height, width) float32
        Depth in metres; NaN where there was no return (0, NaN, or a 32FC1 value that is
        infinite or negative, as REP 118 writes too near and too far).

    Raises
    ------
    ScanError
        For another encoding (named), too many pixels, ``step`` too short, or truncated data.
    """
    encoding = _depth_encoding(str(msg.encoding), "Image")
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    check_points(height * width, "pixels")
    size = 2 if encoding in _MILLIMETRE_ENCODINGS else 4
    if step < width * size:
        raise ScanError(
            f"Image step {step} is shorter than a row of {width} {encoding} pixels "
            f"({width * size} bytes)"
        )
    data = _buffer(msg.data)
    if len(data) < height * step:
        raise ScanError(
            f"Image data is truncated: {len(data)} of {height * step} bytes ({height} rows of "
            f"{step})"
        )
    order = ">" if msg.is_bigendian else "<"
    kind = "u2" if size == 2 else "f4"
    if height * width == 0:
        return np.empty((height, width), dtype=np.float32)
    values = np.ndarray(
        (height, width), dtype=np.dtype(order + kind), buffer=data, strides=(step, size)
    )
    if size == 2:
        return _millimetres_to_metres(values)
    depth = values.astype(np.float32)
    with np.errstate(invalid="ignore"):
        depth[~(np.isfinite(depth) & (depth > 0))] = np.nan
    return depth


def depth_image(
    depth_m: np.ndarray, encoding: str, frame_id: str, stamp_ns: int, typestore: Typestore
) -> Any:
    """Encode (H, W) depth in metres as a ``sensor_msgs/msg/Image`` of ``typestore``.

    ``16UC1`` (or ``mono16``) writes rounded millimetres, with 0 for no return (NaN, ≤ 0, or
    beyond the 65.535 m that 16 bits hold); ``32FC1`` writes metres, with NaN for no return (the
    no-return value REP 118 gives floating-point depth; 0 is also read as no return here).
    Little-endian, rows unpadded.
    """
    encoding = _depth_encoding(encoding, "depth_image")
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ScanError(f"a depth image must be (H, W); got shape {depth.shape}")
    height, width = depth.shape
    check_points(height * width, "pixels")
    if encoding in _MILLIMETRE_ENCODINGS:
        values = depth_to_units(depth, 1000.0).astype("<u2")
    else:
        values = depth.astype("<f4")
        with np.errstate(invalid="ignore"):
            values[~(np.isfinite(values) & (values > 0))] = np.nan
    return _make(
        typestore,
        "sensor_msgs/msg/Image",
        header=_header(typestore, frame_id, stamp_ns),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * values.itemsize,
        data=np.ascontiguousarray(values).view(np.uint8).reshape(-1),
    )


# --------------------------------------------------------------------------------------------
# sensor_msgs/CompressedImage from compressed_depth_image_transport

COMPRESSED_DEPTH_MAX_M = 10.0
"""compressed_depth_image_transport's default ``depth_max``, metres: 32FC1 depths at or beyond
it are written as no return."""

COMPRESSED_DEPTH_QUANTIZATION = 100.0
"""compressed_depth_image_transport's default ``depth_quantization``: with it, a 32FC1 depth
``d`` is quantized in steps of ``d**2 / 10100`` m (0.40 mm at 2 m)."""

_CONFIG_HEADER = struct.Struct("<iff")  # compressionFormat, depthParam[0] (a), depthParam[1] (b)
_INV_DEPTH = 0


def _quantization() -> tuple[float, float]:
    """The transport's (a, b) for its default parameters, as it computes them in float32."""
    z0 = np.float32(COMPRESSED_DEPTH_QUANTIZATION)
    a = np.float32(z0 * (z0 + np.float32(1.0)))
    b = np.float32(np.float32(1.0) - a / np.float32(COMPRESSED_DEPTH_MAX_M))
    return float(a), float(b)


def compressed_depth(msg: Any) -> np.ndarray:
    """Decode a ``sensor_msgs/CompressedImage`` of compressed_depth_image_transport to metres.

    ``format`` is ``"16UC1; compressedDepth png"``, ``"32FC1; compressedDepth png"`` or, from
    older writers, without the ``png`` (the first ones wrote the encoding alone); ``data`` is
    the 12-byte header and a PNG (the layout is in this module's docstring). The PNG's header
    is read and its size checked against :mod:`rbcdd.io.limits` before it is decoded. A
    16-bit single-channel PNG of a ``16UC1`` image sent through image_transport's plain
    ``compressed`` transport (``"16UC1; png compressed mono16"``, no 12-byte header) is
    millimetres too, and is read.

    Returns
    -------
    (H, W) float32
        Depth in metres; NaN where there was no return.

    Raises
    ------
    ScanError
        For a ``compressed`` (jpeg, or 8-bit/colour png) image, which carries no depth; the
        ``rvl`` codec; an encoding that is not depth; a truncated or corrupt PNG; a PNG that
        declares too many pixels.
    """
    fmt = str(msg.format)
    encoding_text, sep, _ = fmt.partition(";")
    data = _buffer(msg.data)
    # the first writers put the encoding alone in format ("32FC1"), and png was the only codec
    earliest = not sep and encoding_text.strip().lower() in ("16uc1", "32fc1")
    if "compressedDepth" not in fmt and not earliest:
        return _compressed_transport_depth(fmt, encoding_text, bytes(data))
    encoding = _depth_encoding(encoding_text, "compressedDepth")
    codec = fmt.split("compressedDepth", 1)[1].strip().lower() if not earliest else ""
    codec = codec or "png"
    if codec != "png":
        raise ScanError(
            f"CompressedImage format {fmt!r:.60}: the compressedDepth codec {codec!r:.20} is "
            "not supported; record with the png codec, or the raw depth image"
        )
    if len(data) <= _CONFIG_HEADER.size:
        raise ScanError(
            f"compressedDepth data is truncated: {len(data)} bytes, not even the "
            f"{_CONFIG_HEADER.size}-byte header and a PNG"
        )
    _, a, b = _CONFIG_HEADER.unpack(bytes(data[: _CONFIG_HEADER.size]))
    png = bytes(data[_CONFIG_HEADER.size :])
    if not png.startswith(PNG_SIGNATURE):
        raise ScanError(
            f"compressedDepth data holds no PNG after its {_CONFIG_HEADER.size}-byte header"
        )
    values = decode_depth_png(png, "the compressedDepth PNG")
    if encoding in _MILLIMETRE_ENCODINGS:
        return _millimetres_to_metres(values)
    if not (math.isfinite(a) and math.isfinite(b)) or a == 0:
        raise ScanError(
            f"compressedDepth header has unusable quantization parameters a = {a}, b = {b}"
        )
    q = values.astype(np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.float32(a) / (q - np.float32(b))
        depth[(values == 0) | ~(np.isfinite(depth) & (depth > 0))] = np.nan
    return depth.astype(np.float32)


def _compressed_transport_depth(fmt: str, encoding_text: str, data: bytes) -> np.ndarray:
    """image_transport's ``compressed``: depth only as a 16-bit single-channel PNG."""
    lossy = ScanError(
        f"CompressedImage format {fmt!r:.60} is image_transport's 'compressed' transport, a "
        "lossy (jpeg) or 8-bit colour compression that does not carry depth; record the depth "
        "topic with compressed_depth_image_transport (its 'compressedDepth' topic) or raw "
        "(sensor_msgs/Image)"
    )
    if encoding_text.strip().lower() not in ("16uc1", "mono16") or not data.startswith(
        PNG_SIGNATURE
    ):
        raise lossy
    header = png_header(data)
    if header.bit_depth != 16 or header.colour_type != 0:
        raise lossy
    return _millimetres_to_metres(decode_depth_png(data, "the compressed depth PNG"))


def depth_compressed(
    depth_m: np.ndarray, encoding: str, frame_id: str, stamp_ns: int, typestore: Typestore
) -> Any:
    """Encode (H, W) depth in metres as compressed_depth_image_transport does.

    ``16UC1`` writes rounded millimetres in the PNG (0 for no return, or beyond 65.535 m) after
    a header of zeros. ``32FC1`` writes the inverse depth quantized with the transport's
    defaults (``a = 10100``, ``b = -1009``; :data:`COMPRESSED_DEPTH_MAX_M`,
    :data:`COMPRESSED_DEPTH_QUANTIZATION`), rounded to the nearest step where the transport
    truncates: a depth comes back within half a step, ``depth**2 / 20200`` m (0.2 mm at 2 m).
    Depths outside 0.152-10 m, which the 16-bit code cannot hold, are written as no return.
    ``format`` is ``"<encoding>; compressedDepth png"``.
    """
    encoding = _depth_encoding(encoding, "depth_compressed")
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or depth.size == 0:
        raise ScanError(f"a depth image must be a non-empty (H, W) array; got shape {depth.shape}")
    check_points(depth.size, "pixels")
    if encoding in _MILLIMETRE_ENCODINGS:
        header = _CONFIG_HEADER.pack(_INV_DEPTH, 0.0, 0.0)
        values = depth_to_units(depth, 1000.0)
    else:
        a, b = _quantization()
        header = _CONFIG_HEADER.pack(_INV_DEPTH, a, b)
        d = depth.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            q = np.rint(a / d + b)
            ok = np.isfinite(d) & (d > 0) & (d < COMPRESSED_DEPTH_MAX_M) & (q >= 1) & (q <= 65535)
        values = np.where(ok, q, 0).astype(np.uint16)
    return _make(
        typestore,
        "sensor_msgs/msg/CompressedImage",
        header=_header(typestore, frame_id, stamp_ns),
        format=f"{encoding}; compressedDepth png",
        data=np.frombuffer(header + encode_depth_png(values), dtype=np.uint8),
    )


# --------------------------------------------------------------------------------------------
# sensor_msgs/CameraInfo


def camera_info_intrinsics(msg: Any) -> Intrinsics:
    """The pinhole intrinsics of a ``sensor_msgs/CameraInfo``.

    ``fx = K[0]``, ``fy = K[4]``, ``cx = K[2]``, ``cy = K[5]`` (``K`` in ROS1, ``k`` in ROS2),
    ``width`` and ``height`` as the message gives them. Binning and region of interest are not
    applied (drivers of depth cameras leave them at 0).

    Raises
    ------
    ScanError
        For an all-zero ``K`` (an uncalibrated camera), or values out of range.
    """
    k = np.asarray(_field(msg, "k", "K"), dtype=np.float64).reshape(-1)
    if k.size != 9:
        raise ScanError(f"CameraInfo K has {k.size} values; it is a 3 x 3 matrix")
    if not k.any():
        raise ScanError(
            "CameraInfo K is all zeros: the camera is uncalibrated; give the intrinsics "
            "(fx,fy,cx,cy) or a calibration file instead"
        )
    try:
        return Intrinsics(k[0], k[4], k[2], k[5], int(msg.width), int(msg.height))
    except ScanError as exc:
        raise ScanError(f"CameraInfo: {exc}") from None


def intrinsics_camera_info(
    intr: Intrinsics, frame_id: str, stamp_ns: int, typestore: Typestore
) -> Any:
    """Encode intrinsics as a ``sensor_msgs/msg/CameraInfo`` of ``typestore``.

    ``plumb_bob`` with zero distortion, ``R`` the identity, ``P = [K | 0]``, no binning, no ROI.
    """
    k = intr.matrix().reshape(-1)
    p = np.zeros((3, 4))
    p[:, :3] = intr.matrix()
    roi = _make(
        typestore,
        "sensor_msgs/msg/RegionOfInterest",
        x_offset=0,
        y_offset=0,
        height=0,
        width=0,
        do_rectify=False,
    )
    return _make(
        typestore,
        "sensor_msgs/msg/CameraInfo",
        header=_header(typestore, frame_id, stamp_ns),
        height=intr.height,
        width=intr.width,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k,
        r=np.eye(3).reshape(-1),
        p=p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
