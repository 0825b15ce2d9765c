"""Simulated robot drives: a robot passing a wall with doors in several states, recorded as a
depth camera, odometry and transforms would record it.

A drive is a corridor wall (the map frame's plane x = 0, the robot on the x < 0 side, as in
the single-scan simulator's wall frame) made of modules 2.6-3.4 m long along y, each a door
opening (closed, open or half open), a niche or shelf recess, or plain wall, built by
:func:`rbcdd.synth.scene.build_scene` and placed side by side. The robot drives along the wall
at 1.6-2.6 m from it, at 0.4-0.8 m/s, its heading wandering a few degrees, with a depth camera
mounted at 0.7-1.1 m turned 50-65° towards the wall and pitched 0-4° down.

Frames, as a ROS robot names them: ``map`` (the wall frame: its axes are the building's),
``odom`` (where the odometry started, drifting against the map in yaw by ``odom_drift_deg``
over the drive, as wheel odometry does), ``base_link`` (the robot), ``camera_link`` (the
camera's body frame: x forward, y left, z up) and ``camera_depth_optical_frame`` (x right, y
down, z forward). :mod:`rbcdd.synth.record` writes a drive as a ROS1 or ROS2 bag; the truth
(every door in the map frame, every frame's pose and the doors in its view) goes beside it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from rbcdd.errors import ParamError
from rbcdd.synth.scene import DOOR_STATES, SceneSpec, Surface, build_scene, check_range
from rbcdd.synth.sensor import Camera, NoiseModel, Renderer, SensorPose

DRIVE_STATES = ("closed", "open", "half_open", "niche", "wall")
"""What a drive's wall modules hold."""

MODULE_STATES_WEIGHTS = {
    "closed": 0.4,
    "open": 0.15,
    "half_open": 0.15,
    "niche": 0.15,
    "wall": 0.15,
}
"""How often each state is drawn for a module."""


@dataclass(frozen=True)
class DriveModule:
    """One stretch of the wall, with what it holds.

    Attributes
    ----------
    index : position along the wall, 0 first.
    center_y_m : map y of the module's middle (of its opening or niche), metres.
    length_m : the module's length along the wall, metres.
    scene : the module as a single-scan scene, centred at y = 0 (its own frame).
    """

    index: int
    center_y_m: float
    length_m: float
    scene: SceneSpec

    @property
    def state(self) -> str:
        return self.scene.state

    @property
    def door_center_m(self) -> np.ndarray:
        """(3,) the centre of the leaf's front face (a door) or of the opening's face at the
        wall (other states), map frame, metres."""
        s = self.scene
        if s.state == "niche":
            return np.array(
                [s.niche_depth_m, self.center_y_m, s.niche_bottom_m + s.niche_height_m / 2]
            )
        depth = s.recess_m if s.state in DOOR_STATES else 0.0
        return np.array([depth, self.center_y_m, s.door_height_m / 2])


@dataclass(frozen=True)
class Drive:
    """A robot's drive past a wall of modules, and how its sensors record it.

    Attributes
    ----------
    seed : what the drive and its noise were drawn from.
    modules : the wall's modules, along +y.
    wall_distance_m : the path's distance from the wall face, metres.
    speed_m_s : the robot's speed along the wall.
    y_start_m, y_end_m : where the path starts and ends along the wall.
    weave_m, weave_period_s : the path's sideways wander (amplitude, period).
    yaw_wander_deg, yaw_period_s : the heading's wander about the path's direction.
    camera_rate_hz, odom_rate_hz, tf_rate_hz : how often each is recorded.
    mount_xyz_m, mount_yaw_deg, mount_pitch_deg : the camera on the robot (base_link).
    odom_drift_deg : the odometry's yaw error at the end of the drive, growing linearly.
    odom_origin : (x, y, yaw_deg) of the odom frame in the map at the start.
    camera : the depth camera.
    noise : its depth noise.
    stamp_offset_ns : how far the camera's first stamp lies after the odometry's (the
        sensors' clocks do not tick together).
    """

    seed: int
    modules: tuple[DriveModule, ...]
    wall_distance_m: float = 2.0
    speed_m_s: float = 0.6
    y_start_m: float = -3.0
    y_end_m: float = 10.0
    weave_m: float = 0.15
    weave_period_s: float = 9.0
    yaw_wander_deg: float = 3.0
    yaw_period_s: float = 6.0
    camera_rate_hz: float = 15.0
    odom_rate_hz: float = 50.0
    tf_rate_hz: float = 20.0
    mount_xyz_m: tuple[float, float, float] = (0.1, 0.0, 0.9)
    mount_yaw_deg: float = -60.0
    mount_pitch_deg: float = 2.0
    odom_drift_deg: float = 0.0
    odom_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    camera: Camera = dataclasses.field(default_factory=Camera)
    noise: NoiseModel = dataclasses.field(default_factory=NoiseModel)
    stamp_offset_ns: int = 3_000_000

    def __post_init__(self) -> None:
        check_range("drive.wall_distance_m", self.wall_distance_m, 0.5, 5.0)
        check_range("drive.speed_m_s", self.speed_m_s, 0.05, 3.0, "m/s")
        check_range("drive.camera_rate_hz", self.camera_rate_hz, 1.0, 60.0, "Hz")
        check_range("drive.odom_rate_hz", self.odom_rate_hz, 1.0, 500.0, "Hz")
        check_range("drive.tf_rate_hz", self.tf_rate_hz, 1.0, 500.0, "Hz")
        check_range("drive.odom_drift_deg", self.odom_drift_deg, -45.0, 45.0, "deg")
        if self.y_end_m <= self.y_start_m:
            raise ParamError("drive.y_end_m must lie beyond drive.y_start_m")
        if not self.modules:
            raise ParamError("a drive needs at least one wall module")

    @property
    def duration_s(self) -> float:
        """How long the drive takes, seconds."""
        return (self.y_end_m - self.y_start_m) / self.speed_m_s

    def base_pose(self, t_s: float | np.ndarray) -> np.ndarray:
        """The robot's true pose in the map at time(s) ``t_s`` (seconds from the start):
        ``(..., 3)`` of x, y (metres) and yaw (degrees)."""
        t = np.asarray(t_s, dtype=np.float64)
        y = self.y_start_m + self.speed_m_s * t
        x = -self.wall_distance_m + self.weave_m * np.sin(2 * math.pi * t / self.weave_period_s)
        yaw = 90.0 + self.yaw_wander_deg * np.sin(2 * math.pi * t / self.yaw_period_s + 1.0)
        return np.stack([x, y, yaw], axis=-1)

    def odom_error_deg(self, t_s: float | np.ndarray) -> np.ndarray:
        """The odometry's yaw error (odometry minus truth) at ``t_s``, degrees."""
        t = np.asarray(t_s, dtype=np.float64)
        return self.odom_drift_deg * np.clip(t / self.duration_s, 0.0, 1.0)

    def camera_pose(self, t_s: float) -> SensorPose:
        """The camera's body frame in the map at ``t_s``."""
        x, y, yaw = (float(v) for v in self.base_pose(t_s))
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        mx, my, mz = self.mount_xyz_m
        return SensorPose(
            x + c * mx - s * my,
            y + s * mx + c * my,
            mz,
            _wrap(yaw + self.mount_yaw_deg),
            self.mount_pitch_deg,
            0.0,
        )

    def camera_times_s(self) -> np.ndarray:
        """The camera's frame times, seconds from the start (its first stamp is
        ``stamp_offset_ns`` after the odometry's)."""
        dt = 1.0 / self.camera_rate_hz
        start = self.stamp_offset_ns * 1e-9
        return start + dt * np.arange(int((self.duration_s - start) / dt) + 1)


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


def _module(
    rng: np.random.Generator, state: str, index: int, center: float, length: float
) -> DriveModule:
    u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731 - a short local draw
    recess = u(0.05, 0.20)
    leaf = u(0.035, 0.045)
    kw: dict[str, Any] = {
        "state": state,
        "door_width_m": u(0.8, 1.0),
        "door_height_m": u(1.95, 2.10),
        "recess_m": recess,
        "leaf_thickness_m": leaf,
        "jamb": bool(rng.random() < 0.8),
        "casing": bool(rng.random() < 0.5) and state in DOOR_STATES,
        "hinge_side": "left" if rng.random() < 0.5 else "right",
        "ceiling_height_m": 2.7,
        "wall_length_m": length,
        "wall_center_y_m": 0.0,
        "end_walls": False,
        "room_depth_m": u(2.0, 4.0),
        "room_width_m": length - 0.2,
    }
    if state == "half_open":
        kw["open_angle_deg"] = u(20.0, 70.0)
    elif state == "open":
        kw["open_angle_deg"] = u(80.0, 95.0)
    if state in DOOR_STATES:
        kw["wall_thickness_m"] = recess + leaf + u(0.01, 0.12)
    elif state == "wall":
        kw["wall_thickness_m"] = u(0.10, 0.30)
    else:
        depth = u(0.1, 0.4)
        kw.update(
            niche_width_m=u(0.3, 0.6) if rng.random() < 0.5 else u(1.4, 2.0),
            niche_height_m=u(0.4, 1.2),
            niche_bottom_m=u(0.3, 1.2),
            niche_depth_m=depth,
            niche_shelves=int(rng.integers(1, 3)) if rng.random() < 0.5 else 0,
            wall_thickness_m=depth + u(0.03, 0.15),
        )
    return DriveModule(index, center, length, SceneSpec(**kw))


def random_drive(
    seed: int,
    n_modules: int = 6,
    *,
    camera_rate_hz: float = 15.0,
    odom_drift_deg: float = 0.0,
    states: tuple[str, ...] | None = None,
) -> Drive:
    """Draw a drive: ``n_modules`` wall modules (``states`` in order, else drawn, with at
    least one closed door), the path, speed, mount and clock offsets.

    Raises
    ------
    ParamError : an unknown state or a bad count.
    """
    if isinstance(n_modules, bool) or not isinstance(n_modules, int) or not 1 <= n_modules <= 40:
        raise ParamError(f"n_modules must be a whole number in [1, 40]; got {n_modules!r}")
    rng = np.random.default_rng(seed)
    if states is None:
        names = list(MODULE_STATES_WEIGHTS)
        p = np.array(list(MODULE_STATES_WEIGHTS.values()))
        drawn = [str(s) for s in rng.choice(names, size=n_modules, p=p / p.sum())]
        if "closed" not in drawn:
            drawn[int(rng.integers(n_modules))] = "closed"
        states = tuple(drawn)
    unknown = [s for s in states if s not in DRIVE_STATES]
    if unknown or len(states) != n_modules:
        raise ParamError(f"states must be {n_modules} of {', '.join(DRIVE_STATES)}; got {states}")
    modules, y = [], 0.0
    for i, state in enumerate(states):
        length = float(rng.uniform(2.6, 3.4))
        center = y + length / 2
        modules.append(_module(rng, state, i, center, length))
        y += length
    camera_yaw = float(rng.uniform(50.0, 65.0))
    drive = Drive(
        seed=int(seed),
        modules=tuple(modules),
        wall_distance_m=float(rng.uniform(1.6, 2.6)),
        speed_m_s=float(rng.uniform(0.4, 0.8)),
        y_start_m=-2.5,
        y_end_m=y - 1.0,
        weave_m=float(rng.uniform(0.0, 0.25)),
        yaw_wander_deg=float(rng.uniform(1.0, 5.0)),
        camera_rate_hz=camera_rate_hz,
        mount_xyz_m=(0.1, 0.0, float(rng.uniform(0.7, 1.1))),
        mount_yaw_deg=-camera_yaw,
        mount_pitch_deg=float(rng.uniform(0.0, 4.0)),
        odom_drift_deg=odom_drift_deg,
        odom_origin=(-2.0, -2.5, float(rng.uniform(-180.0, 180.0))),
        stamp_offset_ns=int(rng.integers(1, 40)) * 1_000_000,
    )
    return drive


def drive_mesh(drive: Drive) -> trimesh.Trimesh:
    """The drive's wall, its modules side by side, as one mesh in the map frame."""
    parts = []
    for m in drive.modules:
        mesh = build_scene(m.scene)
        mesh.apply_translation((0.0, m.center_y_m, 0.0))
        parts.append(mesh)
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return trimesh.Trimesh(
        vertices=np.concatenate([p.vertices for p in parts]),
        faces=np.concatenate([p.faces + off for p, off in zip(parts, offsets, strict=True)]),
        face_attributes={
            "semantic": np.concatenate([p.face_attributes["semantic"] for p in parts])
        },
        process=False,
    )


@dataclass(frozen=True)
class DriveFrame:
    """One rendered camera frame of a drive.

    Attributes
    ----------
    index : 0-based, in camera order.
    t_s : seconds from the start of the drive.
    pose : the camera's body frame in the map.
    points : (H, W, 3) float32 organized points, camera body frame, metres; NaN: no return.
    leaf_seen_m : module index -> the width of that module's leaf (or niche back) that
        returned, metres, for the modules in view.
    """

    index: int
    t_s: float
    pose: SensorPose
    points: np.ndarray
    leaf_seen_m: dict[int, float]


def render_frames(drive: Drive, limit: int | None = None) -> Iterator[DriveFrame]:
    """Render the drive's camera frames in order (a generator, so a long drive is never held
    whole), at most ``limit`` of them."""
    renderer = Renderer(drive_mesh(drive))
    times = drive.camera_times_s()
    if limit is not None:
        times = times[:limit]
    rng = np.random.default_rng(drive.seed + 1)
    for i, t in enumerate(times):
        pose = drive.camera_pose(float(t))
        points, labels, hits = renderer.render_labelled(drive.camera, pose, drive.noise, rng)
        yield DriveFrame(i, float(t), pose, points, _seen(drive, labels, hits))


def _seen(drive: Drive, labels: np.ndarray, hits: np.ndarray) -> dict[int, float]:
    """Module index -> the width of its leaf (door states) or niche back that returned."""
    out: dict[int, float] = {}
    for surface in (Surface.LEAF, Surface.NICHE):
        y = hits[..., 1][labels == surface]
        for m in drive.modules:
            half = m.length_m / 2
            mine = y[(y > m.center_y_m - half) & (y < m.center_y_m + half)]
            if mine.size >= 2:
                out[m.index] = max(out.get(m.index, 0.0), float(mine.max() - mine.min()))
    return out


def drive_truth(drive: Drive) -> dict[str, Any]:
    """The drive's ground truth as JSON-able data: the modules (state, the door's centre in the
    map frame, its size and normal) and the drive's settings; the frames' part is added by the
    recorder."""
    doors = []
    for m in drive.modules:
        s = m.scene
        entry: dict[str, Any] = {
            "index": m.index,
            "state": s.state,
            "center_map_m": [round(float(v), 4) for v in m.door_center_m],
            "normal_map": [-1.0, 0.0, 0.0],
            "module_y_range_m": [
                round(m.center_y_m - m.length_m / 2, 4),
                round(m.center_y_m + m.length_m / 2, 4),
            ],
        }
        if s.state in DOOR_STATES:
            entry.update(width_m=round(s.door_width_m, 4), height_m=round(s.door_height_m, 4))
            entry.update(recess_m=round(s.recess_m, 4))
        elif s.state == "niche":
            entry.update(width_m=round(s.niche_width_m, 4), height_m=round(s.niche_height_m, 4))
        doors.append(entry)
    length = drive.y_end_m - drive.y_start_m
    return {
        "kind": "drive",
        "seed": drive.seed,
        "fixed_frame": "map",
        "doors": doors,
        "path_length_m": round(length, 4),
        "duration_s": round(drive.duration_s, 4),
        "odom_drift_deg": drive.odom_drift_deg,
        "camera_rate_hz": drive.camera_rate_hz,
    }
