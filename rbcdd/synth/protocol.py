"""The paper's protocol: robot positions on a grid between half circles around the door,
random scenes and sensor poses for each state (:func:`make_sample`), the samples of a whole
protocol run (:func:`protocol_samples`), their Table 1 and writing them to disk.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rbcdd.errors import ParamError
from rbcdd.regions import BANDS, REGIONS, band_of, region_of
from rbcdd.synth.scene import (
    DOOR_STATES,
    LEAF_GAP_BOTTOM_M,
    STATES,
    Furniture,
    SceneSpec,
    Surface,
    build_scene,
    check_range,
)
from rbcdd.synth.sensor import Camera, NoiseModel, Renderer, SensorPose

# --------------------------------------------------------------------------------------------
# Samples and the paper's protocol


def robot_xy(distance_m: float, angle_deg: float) -> np.ndarray:
    """(2,) float, metres: the robot's wall-frame (x, y) at ``distance_m`` from the door centre
    on the wall face, ``angle_deg`` from the wall line (90 = straight in front)."""
    a = math.radians(angle_deg)
    return np.array([-distance_m * math.sin(a), distance_m * math.cos(a)])


@dataclass(frozen=True)
class GridPosition:
    """One robot position of the protocol grid.

    Attributes
    ----------
    index : position in :func:`protocol_positions`' list.
    x_m, y_m : wall-frame position, metres.
    distance_m, angle_deg : polar position around the door centre (0, 0).
    region, band : Table 1 labels (:mod:`rbcdd.regions`), None outside the table.
    """

    index: int
    x_m: float
    y_m: float
    distance_m: float
    angle_deg: float
    region: str | None
    band: str | None


def protocol_positions(
    spacing_m: float = 0.1, r_min_m: float = 1.5, r_max_m: float = 3.5, min_angle_deg: float = 0.0
) -> list[GridPosition]:
    """Robot positions on a square grid between two half circles in front of the door.

    The grid has a node at the door centre (0, 0); a node is kept when it is strictly in front
    of the wall (x < 0), ``r_min_m <= distance <= r_max_m`` and its angle from the wall line is
    within [min_angle_deg, 180 - min_angle_deg]. The row x = 0 (on the wall line itself) is
    left out. Ordered by x, then y.

    Returns
    -------
    list[GridPosition]
    """
    check_range("spacing_m", spacing_m, 0.01, 1.0)
    check_range("r_max_m", r_max_m, r_min_m, 50.0)
    n = math.floor(r_max_m / spacing_m + 1e-9)
    out: list[GridPosition] = []
    for i in range(-n, 0):
        for j in range(-n, n + 1):
            x, y = i * spacing_m, j * spacing_m
            d = math.hypot(x, y)
            if not r_min_m - 1e-9 <= d <= r_max_m + 1e-9:
                continue
            a = math.degrees(math.atan2(-x, y))
            if not min_angle_deg - 1e-9 <= a <= 180.0 - min_angle_deg + 1e-9:
                continue
            out.append(GridPosition(len(out), x, y, d, a, region_of(a), band_of(d)))
    return out


NICHE_SIZES = ("protocol", "every")
"""Niche sizes: the protocol's (0.3-0.6 m or 1.4-2.0 m wide, 0.4-1.2 m tall) or every size
(0.3-2.0 m wide, door widths included, 0.4-1.5 m tall)."""


@dataclass(frozen=True)
class FieldOptions:
    """Where the field differs from the paper's protocol: the options of the extended protocol.

    The defaults are the protocol's own, and with them every sample is drawn as the protocol
    draws it. Each option changes only what it names: its draws come from a stream of their
    own (seeded by (seed, state, position) as the protocol's are), and the positions within
    the protocol's ring keep their index, so the same seed gives the same scene there.

    Attributes
    ----------
    distance_m : (near, far) distances from the door centre of the robot positions, metres
        (the protocol's 1.5-3.5 m ring; positions beyond it are numbered after the ring's).
    sensor_height_m : (low, high) of the uniform draw of the sensor's height, metres.
    pitch_sd_deg : None for the protocol's uniform ±5° pitch; else the standard deviation of a
        normal draw, degrees, clipped to ±``PITCH_LIMIT_DEG``.
    heading_error_sd_deg : standard deviation of a normal error of the reported heading,
        degrees (0: none; the uniform ``heading_error_deg`` of :func:`make_sample` is the other).
    handles : lever handles on half the leaves and a kick plate on a quarter (drawn apart).
    niche_sizes : one of :data:`NICHE_SIZES`.
    report_heading : False to give the scans no reported heading (the detector estimates it).
    """

    distance_m: tuple[float, float] = (1.5, 3.5)
    sensor_height_m: tuple[float, float] = (0.6, 1.3)
    pitch_sd_deg: float | None = None
    heading_error_sd_deg: float = 0.0
    handles: bool = False
    niche_sizes: str = "protocol"
    report_heading: bool = True

    def __post_init__(self) -> None:
        near, far = self.distance_m
        check_range("distance_m[0]", near, 0.8, 6.0)
        check_range("distance_m[1]", far, near, 6.0)
        low, high = self.sensor_height_m
        check_range("sensor_height_m[0]", low, 0.2, 2.0)
        check_range("sensor_height_m[1]", high, low, 2.0)
        if self.pitch_sd_deg is not None:
            check_range("pitch_sd_deg", self.pitch_sd_deg, 0.0, PITCH_LIMIT_DEG, "deg")
        check_range("heading_error_sd_deg", self.heading_error_sd_deg, 0.0, 45.0, "deg")
        if self.niche_sizes not in NICHE_SIZES:
            raise ParamError(
                f"niche_sizes must be one of {', '.join(NICHE_SIZES)}; got {self.niche_sizes!r}"
            )

    @property
    def is_protocol(self) -> bool:
        """True when every option is the protocol's own."""
        return self == FieldOptions()


PITCH_LIMIT_DEG = 10.0
"""The largest pitch (either way) a normal pitch draw of :class:`FieldOptions` keeps, degrees."""

_FIELD_STREAM = 0x6669656C  # the key of the field options' own random stream


def field_positions(
    distance_m: tuple[float, float], min_angle_deg: float = 0.0
) -> list[GridPosition]:
    """The grid positions between ``distance_m`` (near, far) from the door centre.

    Those inside the protocol's ring (:func:`protocol_positions` with ``min_angle_deg``) keep
    their index there; the others, on the same 10 cm grid, are numbered after the ring's last,
    in grid order. With the protocol's 1.5-3.5 m it is :func:`protocol_positions`' list.
    """
    ring = protocol_positions(min_angle_deg=min_angle_deg)
    near, far = distance_m
    if (near, far) == (1.5, 3.5):
        return ring
    inside = [p for p in ring if near - 1e-9 <= p.distance_m <= far + 1e-9]
    known = {(round(p.x_m, 6), round(p.y_m, 6)) for p in ring}
    extra = [
        p
        for p in protocol_positions(0.1, near, far, min_angle_deg)
        if (round(p.x_m, 6), round(p.y_m, 6)) not in known
    ]
    n = len(ring)
    return inside + [dataclasses.replace(p, index=n + k) for k, p in enumerate(extra)]


@dataclass(frozen=True)
class Sample:
    """Everything needed to regenerate one scan deterministically.

    Attributes
    ----------
    index : position index in :func:`protocol_positions` (or any id); names the file.
    scene : the scene.
    pose : the sensor's true pose in the wall frame.
    camera : the sensor.
    noise : the noise model.
    reported_heading_deg : the heading the robot reports (true heading plus its error).
    seed : seed of the noise of this scan.
    distance_m, angle_deg : the robot position around the door centre.
    heading_reported : False when the robot reports no heading (the sidecar then has none).
    """

    index: int
    scene: SceneSpec
    pose: SensorPose
    camera: Camera
    noise: NoiseModel
    reported_heading_deg: float
    seed: int
    distance_m: float
    angle_deg: float
    heading_reported: bool = True

    @property
    def label(self) -> str:
        return self.scene.state

    @property
    def name(self) -> str:
        """File stem, e.g. ``closed_00012``."""
        return f"{self.scene.state}_{self.index:05d}"


def _r(v: float) -> float:
    return float(v)


def sample_sidecar(sample: Sample) -> dict[str, Any]:
    """The sidecar (ground truth) of a sample, as ``docs/conventions.md`` lays it out, without
    rendering.

    ``door_center_sensor`` (door states only) is the centre of the closed leaf's front face, or
    of the opening at the leaf's plane for an open or half-open door, in the body frame.
    ``target_center_sensor`` (every state) is the same for doors, the centre of the niche's back
    for a niche, and the point on the wall face at y = 0 half a door height up for a wall.
    """
    s, pose = sample.scene, sample.pose
    centre = pose.world_to_body(s.target_center_world())
    reported = _r(sample.reported_heading_deg) if sample.heading_reported else None
    side: dict[str, Any] = {
        "heading_deg": reported,
        "true_heading_deg": _r(pose.heading_deg),
        "heading_error_deg": _r(float(_wrap_deg(sample.reported_heading_deg - pose.heading_deg)))
        if sample.heading_reported
        else None,
        "frame": "body",
        "label": s.state,
        "closed_door": s.state == "closed",
        "distance_m": _r(sample.distance_m),
        "angle_deg": _r(sample.angle_deg),
        "region": region_of(sample.angle_deg),
        "band": band_of(sample.distance_m),
        "noise": sample.noise.kind,
        "seed": int(sample.seed),
        "index": int(sample.index),
        "name": sample.name,
        "target_center_sensor": [_r(v) for v in centre],
        "sensor_xyz_wall": [_r(pose.x), _r(pose.y), _r(pose.z)],
        "sensor_height_m": _r(pose.z),
        "pitch_deg": _r(pose.pitch_deg),
        "roll_deg": _r(pose.roll_deg),
        "wall_thickness_m": _r(s.wall_thickness_m),
        "corner_y_m": None if s.corner_y_m is None else _r(s.corner_y_m),
        "wall_y_range_m": [_r(v) for v in s.wall_y_range_m],
        "furniture": [dataclasses.asdict(f) for f in s.furniture],
    }
    if s.state in DOOR_STATES:
        side.update(
            door_center_sensor=[_r(v) for v in centre],
            door_width_m=_r(s.door_width_m),
            door_height_m=_r(s.door_height_m),
            recess_m=_r(s.recess_m),
            leaf_thickness_m=_r(s.leaf_thickness_m),
            leaf_visible_width_m=_r(s.door_width_m - 2 * s.stop_width_m),
            leaf_visible_height_m=_r(s.door_height_m - s.stop_width_m - LEAF_GAP_BOTTOM_M),
            open_angle_deg=_r(s.leaf_angle_deg),
            hinge_side=s.hinge_side,
            jamb=s.jamb,
            casing=s.casing,
            handle=s.handle,
            kick_plate_m=_r(s.kick_plate_m),
        )
    if s.state == "niche":
        side.update(
            niche_width_m=_r(s.niche_width_m),
            niche_height_m=_r(s.niche_height_m),
            niche_bottom_m=_r(s.niche_bottom_m),
            niche_depth_m=_r(s.niche_depth_m),
            niche_shelves=s.niche_shelves,
        )
    return side


def simulate(sample: Sample) -> tuple[np.ndarray, dict[str, Any]]:
    """Render one sample.

    Returns
    -------
    points : (H, W, 3) float32, metres, body frame, NaN where no return.
    sidecar : the sample's ground truth (:func:`sample_sidecar`), and for a door state
        ``leaf_seen_width_m`` and ``leaf_seen_height_m``, how much of the leaf's width and
        height came back (:func:`leaf_seen_width`, :func:`leaf_seen_height`).
    """
    renderer = Renderer(build_scene(sample.scene))
    points, labels, hits = renderer.render_labelled(
        sample.camera, sample.pose, sample.noise, sample.seed
    )
    side = sample_sidecar(sample)
    if sample.scene.state in DOOR_STATES:
        side["leaf_seen_width_m"] = _r(leaf_seen_width(labels, hits))
        side["leaf_seen_height_m"] = _r(leaf_seen_height(labels, hits))
    return points, side


def leaf_seen_width(labels: np.ndarray, hits: np.ndarray) -> float:
    """How much of the leaf's width the sensor saw: the extent along the wall (wall-frame y) of
    the returns from the leaf, metres; 0 when none came back.

    A jamb seen along the wall hides the rest, and the grazing-incidence limit takes more: this
    is the most any detector that looks at the leaf can use (the evaluation reports detection
    by it).

    Parameters
    ----------
    labels, hits : as from :meth:`Renderer.render_labelled`.
    """
    y = hits[..., 1][labels == Surface.LEAF]
    return float(y.max() - y.min()) if y.size >= 2 else 0.0


def leaf_seen_height(labels: np.ndarray, hits: np.ndarray) -> float:
    """How much of the leaf's height the sensor saw: the extent in height (wall-frame z) of the
    returns from the leaf, metres; 0 when none came back (see :func:`leaf_seen_width`)."""
    z = hits[..., 2][labels == Surface.LEAF]
    return float(z.max() - z.min()) if z.size >= 2 else 0.0


def _target_edges(spec: SceneSpec) -> np.ndarray:
    """(4, 2) wall-frame (x, y) of the left and right edges of the opening (or niche, or nominal
    door) on the wall face and at the leaf (or niche back) plane."""
    if spec.state == "niche":
        hw, back = spec.niche_width_m / 2, spec.niche_depth_m
    else:
        hw, back = spec.door_width_m / 2, (0.0 if spec.state == "wall" else spec.recess_m)
    return np.array([[0.0, -hw], [0.0, hw], [back, -hw], [back, hw]])


def _wrap_deg(a: np.ndarray | float) -> np.ndarray:
    return (np.asarray(a, dtype=np.float64) + 180.0) % 360.0 - 180.0


def heading_range_deg(
    sensor_xy: np.ndarray, spec: SceneSpec, camera: Camera, margin_deg: float = 5.0
) -> tuple[float, float, bool]:
    """Headings that keep the target (door opening, niche) in the horizontal field of view.

    Parameters
    ----------
    sensor_xy : (2,) wall-frame position, metres.
    spec : the scene (its target's width and depth).
    camera : the field of view.
    margin_deg : angle kept free between the target and the image edges.

    Returns
    -------
    (lo, hi, whole) : heading interval, degrees; ``whole`` is False when the whole target
        cannot fit and the interval only keeps the centre (0, 0) in view.
    """
    rel = _target_edges(spec) - sensor_xy
    centre = -np.asarray(sensor_xy, dtype=np.float64)
    beta_c = math.degrees(math.atan2(centre[1], centre[0]))
    delta = _wrap_deg(np.degrees(np.arctan2(rel[:, 1], rel[:, 0])) - beta_c)
    left, right = camera.half_fov_deg()
    lo = float(delta.max()) - (left - margin_deg)
    hi = float(delta.min()) + (right - margin_deg)
    if lo <= hi:
        return beta_c + lo, beta_c + hi, True
    return beta_c - (left - margin_deg), beta_c + (right - margin_deg), False


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def random_scene(
    state: str,
    rng: np.random.Generator | int | None,
    sensor_xyz: np.ndarray,
    field: FieldOptions | None = None,
    field_rng: np.random.Generator | int | None = None,
) -> SceneSpec:
    """Draw a scene of ``state`` with the protocol's variation, keeping clear of the sensor.

    Door 0.8-1.0 m x 1.95-2.10 m, recess 0.05-0.20 m, leaf 35-45 mm, wall 1-12 cm thicker than
    recess plus leaf (niche: 3-15 cm thicker than the niche is deep; plain wall 10-30 cm); a jamb
    lining in 80% of scenes; a door stop 10-15 mm wide and 10-20 mm thick; casing (5-10 cm wide,
    1.5-2.5 cm proud) in half the door scenes; half open 20-70°, open 80-95°; ceiling
    2.5-3.0 m; wall 6-8 m long between end walls, its middle within 1 m of the door (slid along
    its length where needed so that both ends are 0.35 m beyond the sensor); room behind 2-4 m
    deep, 2.5-5 m wide; niches 0.3-0.6 m or 1.4-2.0 m wide, 0.4-1.2 m tall, bottom 0.3-1.2 m
    up, 0.1-0.4 m deep, half with one or two shelf boards; a corner 1.5-3 m from the door in
    half the scenes, on a side that leaves the sensor in the room; furniture (1-3 cabinets,
    tables or bookcases) in half the scenes, never in front of the opening or niche, at least
    0.3 m from the sensor, and never on the line of sight from the sensor to the target's
    centre (it may hide the rest of the target).

    ``field`` (:class:`FieldOptions`) adds, from ``field_rng``'s draws alone: lever handles
    (height 0.95-1.10 m, 10-15 cm long, 5.5-7.5 cm proud, 6-7 cm from the latch edge) on half
    the leaves and a kick plate (0.15-0.30 m) on a quarter; niches of every size (0.3-2.0 m
    wide, 0.4-1.5 m tall, as the ceiling allows).

    Parameters
    ----------
    state : one of :data:`STATES`.
    rng : seed or generator.
    sensor_xyz : (3,) the sensor's wall-frame position, metres (the room is built around it).
    field : the field options (None: the protocol's).
    field_rng : seed or generator of the field options' draws.

    Returns
    -------
    SceneSpec
    """
    if state not in STATES:
        raise ParamError(f"state must be one of {', '.join(STATES)}; got {state!r}")
    rng = np.random.default_rng(rng)
    sy = float(sensor_xyz[1])
    kw: dict[str, Any] = {"state": state}
    w = _u(rng, 0.8, 1.0)
    h = _u(rng, 1.95, 2.10)
    recess = _u(rng, 0.05, 0.20)
    leaf = _u(rng, 0.035, 0.045)
    jamb = bool(rng.random() < 0.8)
    casing = bool(rng.random() < 0.5) and state in DOOR_STATES
    kw.update(
        door_width_m=w,
        door_height_m=h,
        recess_m=recess,
        leaf_thickness_m=leaf,
        jamb=jamb,
        jamb_thickness_m=_u(rng, 0.018, 0.03),
        casing=casing,
        casing_width_m=_u(rng, 0.05, 0.10),
        casing_proud_m=_u(rng, 0.015, 0.025),
        stop_width_m=_u(rng, 0.010, 0.015),
        stop_depth_m=_u(rng, 0.010, 0.020),
        hinge_side="left" if rng.random() < 0.5 else "right",
        ceiling_height_m=_u(rng, 2.5, 3.0),
        wall_length_m=_u(rng, 6.0, 8.0),
        wall_center_y_m=_u(rng, -1.0, 1.0),
        room_depth_m=_u(rng, 2.0, 4.0),
        room_width_m=_u(rng, 2.5, 5.0),
    )
    kw["room_center_y_m"] = _u(rng, -1.0, 1.0) * (kw["room_width_m"] / 2 - w / 2 - 0.1)
    if state == "half_open":
        kw["open_angle_deg"] = _u(rng, 20.0, 70.0)
    elif state == "open":
        kw["open_angle_deg"] = _u(rng, 80.0, 95.0)
    if state in DOOR_STATES:
        kw["wall_thickness_m"] = recess + leaf + _u(rng, 0.01, 0.12)
    elif state == "wall":
        kw["wall_thickness_m"] = _u(rng, 0.10, 0.30)
    else:
        narrow = rng.random() < 0.5
        depth = _u(rng, 0.1, 0.4)
        kw.update(
            niche_width_m=_u(rng, 0.3, 0.6) if narrow else _u(rng, 1.4, 2.0),
            niche_height_m=_u(rng, 0.4, 1.2),
            niche_bottom_m=_u(rng, 0.3, 1.2),
            niche_depth_m=depth,
            niche_shelves=int(rng.integers(1, 3)) if rng.random() < 0.5 else 0,
            wall_thickness_m=depth + _u(rng, 0.03, 0.15),
        )
    if field is not None:
        kw.update(_field_scene(state, kw, field, np.random.default_rng(field_rng)))
    half_length = kw["wall_length_m"] / 2
    kw["wall_center_y_m"] = min(
        max(kw["wall_center_y_m"], sy + 0.35 - half_length), sy - 0.35 + half_length
    )
    spec = SceneSpec(**kw)

    # A corner on a side that keeps the sensor (and its 0.3 m footprint) inside the room.
    corner: float | None = None
    if rng.random() < 0.5:
        side = 1.0 if rng.random() < 0.5 else -1.0
        dist = _u(rng, 1.5, 3.0)
        if side * sy > dist - 0.35:
            side = -side
        if side * sy <= dist - 0.35:
            corner = side * dist
    spec = dataclasses.replace(spec, corner_y_m=corner)

    furniture = _random_furniture(rng, spec, sensor_xyz)
    return dataclasses.replace(spec, furniture=furniture)


def _field_scene(
    state: str, kw: dict[str, Any], field: FieldOptions, rng: np.random.Generator
) -> dict[str, Any]:
    """The scene's keys the field options change (:func:`random_scene`), from their own draws.

    Every draw is made whatever the options, so that one option does not move another's.
    """
    out: dict[str, Any] = {}
    handle, kick = rng.random() < 0.5, rng.random() < 0.25
    hardware = {
        "handle_height_m": _u(rng, 0.95, 1.10),
        "handle_length_m": _u(rng, 0.10, 0.15),
        "handle_proud_m": _u(rng, 0.055, 0.075),
        "handle_backset_m": _u(rng, 0.06, 0.07),
    }
    kick_m = _u(rng, 0.15, 0.30)
    width, height = _u(rng, 0.3, 2.0), _u(rng, 0.4, 1.5)
    if field.handles and state in DOOR_STATES:
        out.update(handle=bool(handle), kick_plate_m=kick_m if kick else 0.0)
        if handle:
            out.update(hardware)
    if field.niche_sizes == "every" and state == "niche":
        room = kw["ceiling_height_m"] - 0.05 - kw["niche_bottom_m"]
        out.update(niche_width_m=width, niche_height_m=min(height, room))
    return out


def _random_furniture(
    rng: np.random.Generator, spec: SceneSpec, sensor_xyz: np.ndarray
) -> tuple[Furniture, ...]:
    """Furniture for half the scenes (1-3 cabinets, tables or bookcases against the wall):
    clear of the opening or niche and of each other, 0.3 m from the sensor, and off the line
    of sight from the sensor to the target's centre."""
    sx, sy = float(sensor_xyz[0]), float(sensor_xyz[1])
    target = spec.target_half_width_m
    sight = (np.asarray(sensor_xyz, dtype=np.float64), spec.target_center_world())
    wall_lo, wall_hi = spec.wall_y_range_m
    furniture: list[Furniture] = []
    if rng.random() < 0.5:
        for _ in range(int(rng.integers(1, 4))):
            for _attempt in range(20):
                kind = str(rng.choice(["cabinet", "cabinet", "table", "shelf"]))
                if kind == "cabinet":
                    fw, fd, fh = _u(rng, 0.4, 1.2), _u(rng, 0.4, 0.6), _u(rng, 0.5, 2.0)
                elif kind == "table":
                    fw, fd, fh = _u(rng, 0.8, 1.6), _u(rng, 0.6, 0.8), _u(rng, 0.72, 0.78)
                else:
                    fw, fd, fh = _u(rng, 0.6, 1.2), _u(rng, 0.25, 0.4), _u(rng, 1.0, 2.0)
                fh = min(fh, spec.ceiling_height_m - 0.05)
                y0 = _u(rng, wall_lo, wall_hi - fw)
                y1 = y0 + fw
                clear_of_target = y1 < -target - 0.05 or y0 > target + 0.05
                clear_of_rest = all(y1 < f.y_min_m or y0 > f.y_max_m for f in furniture)
                # distance from the sensor to the footprint rectangle
                gap = math.hypot(max(-fd - sx, 0.0, sx), max(y0 - sy, 0.0, sy - y1))
                hides = _segment_meets_box(*sight, (-fd, y0, 0.0), (0.0, y1, fh))
                if clear_of_target and clear_of_rest and gap > 0.3 and not hides:
                    furniture.append(Furniture(kind, y0, y1, fd, fh))
                    break
    return tuple(furniture)


def _segment_meets_box(
    p0: np.ndarray, p1: np.ndarray, lo: Sequence[float], hi: Sequence[float]
) -> bool:
    """True when the segment p0-p1 (3,) passes through the axis-aligned box [lo, hi]."""
    t0, t1 = 0.0, 1.0
    for k in range(3):
        d = float(p1[k] - p0[k])
        if abs(d) < 1e-12:
            if not lo[k] <= p0[k] <= hi[k]:
                return False
            continue
        a, b = (lo[k] - p0[k]) / d, (hi[k] - p0[k]) / d
        t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 > t1:
            return False
    return True


def make_sample(
    state: str,
    position: GridPosition,
    seed: int = 0,
    heading_error_deg: float = 0.0,
    noise: NoiseModel | str = "kinect",
    camera: Camera | None = None,
    heading_margin_deg: float = 5.0,
    field: FieldOptions | None = None,
) -> Sample:
    """Draw the sample of ``state`` at one grid position, from a seed of (seed, state, index).

    The same arguments always give the same sample, whatever else is drawn, so a worker can
    regenerate any single sample on its own.

    Parameters
    ----------
    state : one of :data:`STATES`.
    position : where the robot stands.
    seed : the protocol seed.
    heading_error_deg : the reported heading is off by a uniform draw in ±this, degrees.
    noise : a noise model, or its kind with the default settings.
    camera : the sensor (default :class:`Camera`).
    heading_margin_deg : angle kept between the target and the image's side edges.
    field : the extended protocol's options (:class:`FieldOptions`; None: the protocol's).

    Returns
    -------
    Sample
    """
    if state not in STATES:
        raise ParamError(f"state must be one of {', '.join(STATES)}; got {state!r}")
    check_range("heading_error_deg", heading_error_deg, 0.0, 90.0, "deg")
    field = field or FieldOptions()
    if heading_error_deg > 0 and field.heading_error_sd_deg > 0:
        raise ParamError("give a uniform heading error or a normal one, not both")
    noise_model = noise if isinstance(noise, NoiseModel) else NoiseModel(kind=noise)
    cam = camera or Camera()
    root = np.random.SeedSequence([int(seed), STATES.index(state), int(position.index)])
    scene_seq, noise_seq = root.spawn(2)
    rng = np.random.default_rng(scene_seq)
    frng = np.random.default_rng(
        [int(seed), STATES.index(state), int(position.index), _FIELD_STREAM]
    )
    xy = np.array([position.x_m, position.y_m])
    height = _u(rng, *field.sensor_height_m)
    spec = random_scene(state, rng, np.array([position.x_m, position.y_m, height]), field, frng)
    lo, hi, _whole = heading_range_deg(xy, spec, cam, heading_margin_deg)
    heading = float(_wrap_deg(_u(rng, lo, hi)))
    pose = SensorPose(
        x=position.x_m,
        y=position.y_m,
        z=height,
        heading_deg=heading,
        pitch_deg=_u(rng, -5.0, 5.0),
        roll_deg=_u(rng, -2.0, 2.0),
    )
    error = _u(rng, -heading_error_deg, heading_error_deg) if heading_error_deg > 0 else 0.0
    pitch, normal_error = frng.standard_normal(2)
    if field.pitch_sd_deg is not None:
        limit = PITCH_LIMIT_DEG
        pose = dataclasses.replace(
            pose, pitch_deg=float(np.clip(pitch * field.pitch_sd_deg, -limit, limit))
        )
    if field.heading_error_sd_deg > 0:
        error = float(normal_error) * field.heading_error_sd_deg
    return Sample(
        index=position.index,
        scene=spec,
        pose=pose,
        camera=cam,
        noise=noise_model,
        reported_heading_deg=float(_wrap_deg(heading + error)),
        seed=int(noise_seq.generate_state(1, dtype=np.uint32)[0]),
        distance_m=position.distance_m,
        angle_deg=position.angle_deg,
        heading_reported=field.report_heading,
    )


def protocol_samples(
    states: Sequence[str] = STATES,
    seed: int = 0,
    heading_error_deg: float = 0.0,
    noise: NoiseModel | str = "kinect",
    per_state: int | None = None,
    camera: Camera | None = None,
    field: FieldOptions | None = None,
) -> list[Sample]:
    """The paper's protocol: every grid position (:func:`protocol_positions`) for every state.

    Positions closer to the wall line than ``90 - camera.max_incidence_deg`` degrees are left
    out: from there the sensor sees nothing of the door's wall (every ray meets it beyond the
    largest angle of incidence that returns).

    Each state uses the same positions, so there are as many scans of each negative state as
    of closed doors. Per sample the scene, sensor height (0.6-1.3 m), pitch (±5°), roll (±2°)
    and heading are drawn from a seed of (seed, state, position); the heading is uniform over
    those keeping the whole opening in view with a 5° margin (or, where it cannot fit, its
    centre).

    Parameters
    ----------
    states : which states, in order.
    seed : the protocol seed.
    heading_error_deg : the reported heading is off by a uniform draw in ±this, degrees.
    noise : a noise model, or its kind.
    per_state : at most this many positions per state (a seeded random subset, in grid order);
        None for all.
    camera : the sensor (default :class:`Camera`).
    field : the extended protocol's options (:class:`FieldOptions`; None: the protocol's); its
        ``distance_m`` chooses the positions (:func:`field_positions`).

    Returns
    -------
    list[Sample] : grouped by state, in grid order within a state.
    """
    for state in states:
        if state not in STATES:
            raise ParamError(f"state must be one of {', '.join(STATES)}; got {state!r}")
    if per_state is not None and (isinstance(per_state, bool) or per_state < 1):
        raise ParamError(f"per_state must be a positive whole number or None; got {per_state!r}")
    # From closer to the wall line than 90° minus the camera's largest angle of incidence, the
    # sensor returns nothing from the door leaf or the wall around it: such a position does not
    # observe the door at all, so it is not a sample of it.
    cam = camera or Camera()
    field = field or FieldOptions()
    positions = field_positions(field.distance_m, max(0.0, 90.0 - cam.max_incidence_deg))
    out: list[Sample] = []
    for state in states:
        chosen = positions
        if per_state is not None and per_state < len(positions):
            pick = np.random.default_rng([int(seed), STATES.index(state), 1 << 30])
            keep = np.sort(pick.choice(len(positions), size=per_state, replace=False))
            chosen = [positions[i] for i in keep]
        out.extend(
            make_sample(state, p, seed, heading_error_deg, noise, camera, field=field)
            for p in chosen
        )
    return out


def table1(samples: Sequence[Sample]) -> dict[tuple[str, str], int]:
    """Count the closed-door samples by (region, band), every cell present (Table 1); samples
    outside the table's bands are not counted."""
    counts = {(r, b): 0 for r in REGIONS for b in BANDS}
    for s in samples:
        cell = (region_of(s.angle_deg), band_of(s.distance_m))
        if s.scene.state == "closed" and cell[0] is not None and cell[1] is not None:
            counts[(cell[0], cell[1])] += 1
    return counts


def format_table1(counts: dict[tuple[str, str], int]) -> str:
    """Table 1 as text: a row per angle region, a column per distance band, with totals."""
    head = ["Angle"] + [f"{b}m" for b in BANDS] + ["Total"]
    rows = [head]
    for r in REGIONS:
        cells = [counts.get((r, b), 0) for b in BANDS]
        rows.append([r] + [str(c) for c in cells] + [str(sum(cells))])
    col_totals = [sum(counts.get((r, b), 0) for r in REGIONS) for b in BANDS]
    rows.append(["Total"] + [str(c) for c in col_totals] + [str(sum(col_totals))])
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = [
        "  ".join(
            cell.ljust(widths[0]) if i == 0 else cell.rjust(widths[i]) for i, cell in enumerate(row)
        )
        for row in rows
    ]
    return "\n".join(lines)


def write_protocol(
    out_dir: str | Path,
    samples: Sequence[Sample],
    fmt: str = "pcd",
    progress: Callable[[int, int], None] | None = None,
) -> list[Path]:
    """Simulate and write each sample as ``NAME.FMT`` plus its ``NAME.json`` sidecar.

    Parameters
    ----------
    out_dir : directory (created if missing).
    samples : what to write; names are :attr:`Sample.name` (``closed_00012``).
    fmt : "pcd", "npz" (both keep the 640x480 organization) or "ply" (finite points only).
    progress : called as ``progress(i, n)`` after the i-th of n scans (1-based).

    Returns
    -------
    list[Path] : the scan files written, in order.
    """
    from rbcdd.io import write_scan

    if fmt not in ("pcd", "npz", "ply"):
        raise ParamError(f"fmt must be pcd, npz or ply; got {fmt!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    n = len(samples)
    for i, sample in enumerate(samples, start=1):
        points, sidecar = simulate(sample)
        paths.append(
            write_scan(out / f"{sample.name}.{fmt}", points, sidecar=sidecar, frame="body")
        )
        if progress is not None:
            progress(i, n)
    return paths
