"""Scenes and the RGB-D sensor model: a simulated Kinect looking at walls, doors and niches.

The simulator builds a room as a triangle mesh (:func:`build_scene`), casts one ray per pixel
into it with Open3D's ``RaycastingScene`` (:class:`Renderer`), and turns the exact depth into
what a first-generation Kinect would report (:class:`NoiseModel`):

* axial noise with the standard deviation measured by Nguyen, Izadi and Lovell (2012),
  "Modeling Kinect sensor noise for improved 3D reconstruction and tracking", 3DIMPVT:
  ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` metres, plus their incidence term beyond 60°;
* disparity quantization as analysed by Khoshelham and Oude Elberink (2012), "Accuracy and
  resolution of Kinect depth data for indoor mapping applications", Sensors 12(2): depth is
  ``f b / d`` for a disparity ``d`` measured in steps of ``q`` pixels, so the reported depths
  are the levels ``z_k = f b / (k q)`` and neighbouring levels are ``z^2 q / (f b)`` apart
  (about 7 cm at 5 m with ``f = 580 px``, ``b = 0.075 m``, ``q = 1/8 px``);
* no return outside the working range, at grazing incidence, where the IR projector (beside
  the camera) cannot light the surface (the shadows along depth edges of every structured-light
  sensor), at sparse random pixels and in a few small clustered holes.

Nothing here is shaped to help a detector: doors, walls and furniture are sampled from ranges
typical of buildings, and the sensor sees them as they are.

Frames
------
The *wall frame* (world) has x along the wall normal, pointing from the robot's side into the
wall; the wall face the robot sees is the plane x = 0; y runs along the wall (left as seen by a
robot looking along +x); z is up with the floor at z = 0. The door opening is centred at y = 0.
Robot positions are placed around the door centre on the wall-face line, (0, 0): for distance
``d`` and angle ``a`` (degrees from the wall line, 90 = straight in front) the sensor is at
``d (-sin a, cos a)``.

The sensor *body* frame is x forward (the optical axis), y left, z up (CONVENTIONS.md). A body
point maps to the world as ``p_w = R_z(psi) R_y(pitch) R_x(roll) p_b + t``, so with a level
sensor the detector's alignment ``R_z(psi) p_b`` makes the walls parallel to the y-z plane.
Pixel (row, col): col increasing is body -y, row increasing is body -z.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from rbcdd.errors import ParamError

STATES = ("closed", "open", "half_open", "wall", "niche")
"""Scene states: a closed door, an open or half-open door, a plain wall, a niche."""

DOOR_STATES = ("closed", "open", "half_open")
"""States with a door opening in the wall."""

REGIONS = ("0-30", "30-60", "60-120", "120-150", "150-180")
"""Angle regions of the method's Table 1, degrees from the wall line."""

BANDS = ("1.5-2", "2-2.5", "2.5-3", "3-3.5")
"""Distance bands of the method's Table 1, metres from the door centre."""

_REGION_UPPER_DEG = (30.0, 60.0, 120.0, 150.0)
_BAND_UPPER_M = (2.0, 2.5, 3.0)

# Clearances of a hung leaf in its frame (metres): under the leaf, at the sides and at the head.
LEAF_GAP_BOTTOM_M = 0.010
LEAF_GAP_SIDE_M = 0.003
LEAF_GAP_TOP_M = 0.003

_FAR_M = 15.0  # half-size of the floor and ceiling slabs, beyond any sensor range
_SLAB_M = 0.10  # thickness of floor, ceiling and room walls
_FRONT_DEPTH_M = 8.0  # how far the end walls run back from the wall face


class Surface(IntEnum):
    """Semantic id of a mesh face (``mesh.face_attributes["semantic"]``) and of a hit pixel."""

    NONE = -1
    WALL = 1
    LEAF = 2
    JAMB = 3
    CASING = 4
    FLOOR = 5
    CEILING = 6
    ROOM = 7
    NICHE = 8
    CLUTTER = 9


_SURFACE_COLOURS = {
    Surface.WALL: (200, 200, 190),
    Surface.LEAF: (150, 90, 40),
    Surface.JAMB: (190, 140, 80),
    Surface.CASING: (230, 230, 230),
    Surface.FLOOR: (120, 120, 120),
    Surface.CEILING: (245, 245, 245),
    Surface.ROOM: (170, 190, 210),
    Surface.NICHE: (210, 170, 170),
    Surface.CLUTTER: (90, 140, 90),
}


def _check(name: str, value: float, lo: float, hi: float, unit: str = "m") -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{name} must be a number in [{lo}, {hi}] {unit}; got {value!r}")
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ParamError(f"{name} must be in [{lo}, {hi}] {unit}; got {value!r}")


# --------------------------------------------------------------------------------------------
# Scene description


@dataclass(frozen=True)
class Furniture:
    """A piece of furniture standing against the wall face (x from ``-depth_m`` to 0).

    Attributes
    ----------
    kind : "cabinet" (a solid box), "table" (a top on four legs) or "shelf" (an open-fronted
        bookcase with boards).
    y_min_m, y_max_m : extent along the wall, metres (wall frame y).
    depth_m : how far it stands out from the wall face, metres.
    height_m : top above the floor, metres.
    """

    kind: str
    y_min_m: float
    y_max_m: float
    depth_m: float
    height_m: float

    def __post_init__(self) -> None:
        if self.kind not in ("cabinet", "table", "shelf"):
            raise ParamError(f"furniture.kind must be cabinet, table or shelf; got {self.kind!r}")
        _check("furniture.y_min_m", self.y_min_m, -_FAR_M, _FAR_M)
        _check("furniture.y_max_m", self.y_max_m, self.y_min_m + 0.05, _FAR_M)
        _check("furniture.depth_m", self.depth_m, 0.05, 3.0)
        _check("furniture.height_m", self.height_m, 0.1, 3.0)


@dataclass(frozen=True)
class SceneSpec:
    """What stands in front of the sensor; all lengths in metres, angles in degrees.

    Attributes
    ----------
    state : "closed", "open", "half_open", "wall" or "niche".
    door_width_m : clear width of the opening between the jambs; the leaf fills it less
        ``LEAF_GAP_SIDE_M`` on each side.
    door_height_m : clear height of the opening above the floor.
    recess_m : depth of the closed leaf's front face behind the wall face (the frame depth).
    leaf_thickness_m : thickness of the door leaf.
    wall_thickness_m : thickness of the wall; at least ``recess_m + leaf_thickness_m`` with a
        door, at least ``niche_depth_m + 0.01`` with a niche.
    jamb : True when the opening is lined with a frame (surfaces labelled JAMB) of
        ``jamb_thickness_m``; False for a plain plastered reveal (labelled WALL).
    jamb_thickness_m : thickness of the frame lining; the hole in the wall is wider and taller
        than the clear opening by it.
    casing : True for a trim frame around the opening on the sides and the top, standing proud
        of the wall face.
    casing_width_m, casing_proud_m : width of the trim and how far it stands out from the face.
    stop_width_m, stop_depth_m : the door stop, the strip of the frame the leaf closes against
        (on the robot's side, as the leaf swings away into the room behind): how far it stands
        into the opening at the sides and the head, and its thickness in front of the leaf.
        It hides the clearance round the leaf; the leaf shows ``door_width_m - 2 stop_width_m``
        wide between the stops. 0 for none.
    hinge_side : "left" (+y) or "right" (-y) as seen by the robot; an open leaf swings on it
        into the room behind.
    open_angle_deg : how far the leaf is swung into the room behind, degrees; None takes 90
        for "open" and 45 for "half_open". Ignored for the other states.
    ceiling_height_m : height of the ceiling.
    wall_length_m, wall_center_y_m : length of the wall and the y of its middle.
    end_walls : True when both ends of the wall meet perpendicular walls (the robot is in a
        room); False when the wall just ends.
    corner_y_m : y of the face of a perpendicular wall (a corner) that ends the wall on that
        side nearer than ``wall_length_m`` would; None for no such corner.
    room_depth_m, room_width_m, room_center_y_m : the room behind the wall (seen through an open
        door): its back wall is ``room_depth_m`` behind the wall's back face.
    niche_width_m, niche_height_m, niche_bottom_m, niche_depth_m : a recess in the wall face
        centred at y = 0 ("niche" state only).
    niche_shelves : number of boards across the niche (a shelf niche), 0 for none.
    furniture : pieces of furniture against the wall face.
    """

    state: str = "closed"
    door_width_m: float = 0.9
    door_height_m: float = 2.0
    recess_m: float = 0.08
    leaf_thickness_m: float = 0.04
    wall_thickness_m: float = 0.15
    jamb: bool = True
    jamb_thickness_m: float = 0.02
    casing: bool = False
    casing_width_m: float = 0.07
    casing_proud_m: float = 0.02
    stop_width_m: float = 0.012
    stop_depth_m: float = 0.015
    hinge_side: str = "left"
    open_angle_deg: float | None = None
    ceiling_height_m: float = 2.7
    wall_length_m: float = 7.0
    wall_center_y_m: float = 0.0
    end_walls: bool = True
    corner_y_m: float | None = None
    room_depth_m: float = 3.0
    room_width_m: float = 3.5
    room_center_y_m: float = 0.0
    niche_width_m: float = 0.5
    niche_height_m: float = 0.8
    niche_bottom_m: float = 0.8
    niche_depth_m: float = 0.25
    niche_shelves: int = 0
    furniture: tuple[Furniture, ...] = ()

    def __post_init__(self) -> None:
        if self.state not in STATES:
            raise ParamError(f"scene.state must be one of {', '.join(STATES)}; got {self.state!r}")
        _check("scene.door_width_m", self.door_width_m, 0.3, 3.0)
        _check("scene.door_height_m", self.door_height_m, 0.5, 3.0)
        _check("scene.recess_m", self.recess_m, 0.0, 1.0)
        _check("scene.leaf_thickness_m", self.leaf_thickness_m, 0.005, 0.2)
        _check("scene.wall_thickness_m", self.wall_thickness_m, 0.02, 1.5)
        _check("scene.jamb_thickness_m", self.jamb_thickness_m, 0.0, 0.1)
        _check("scene.casing_width_m", self.casing_width_m, 0.0, 0.5)
        _check("scene.casing_proud_m", self.casing_proud_m, 0.0, 0.2)
        _check("scene.stop_width_m", self.stop_width_m, 0.0, 0.1)
        _check("scene.stop_depth_m", self.stop_depth_m, 0.0, 0.1)
        if self.hinge_side not in ("left", "right"):
            raise ParamError(f"scene.hinge_side must be left or right; got {self.hinge_side!r}")
        if self.open_angle_deg is not None:
            _check("scene.open_angle_deg", self.open_angle_deg, 0.0, 120.0, "deg")
        _check("scene.ceiling_height_m", self.ceiling_height_m, 1.5, 10.0)
        _check("scene.wall_length_m", self.wall_length_m, 0.5, 2 * _FAR_M)
        _check("scene.wall_center_y_m", self.wall_center_y_m, -_FAR_M, _FAR_M)
        _check("scene.room_depth_m", self.room_depth_m, 0.5, _FAR_M)
        _check("scene.room_width_m", self.room_width_m, 0.5, 2 * _FAR_M)
        _check("scene.room_center_y_m", self.room_center_y_m, -_FAR_M, _FAR_M)
        _check("scene.niche_width_m", self.niche_width_m, 0.05, 5.0)
        _check("scene.niche_height_m", self.niche_height_m, 0.05, 5.0)
        _check("scene.niche_bottom_m", self.niche_bottom_m, 0.0, 5.0)
        _check("scene.niche_depth_m", self.niche_depth_m, 0.01, 1.0)
        if isinstance(self.niche_shelves, bool) or not isinstance(self.niche_shelves, int):
            raise ParamError(
                f"scene.niche_shelves must be a whole number; got {self.niche_shelves!r}"
            )
        if not 0 <= self.niche_shelves <= 10:
            raise ParamError(f"scene.niche_shelves must be in [0, 10]; got {self.niche_shelves}")
        self._check_consistency()

    def _check_consistency(self) -> None:
        door = self.state in DOOR_STATES
        if door and self.wall_thickness_m < self.recess_m + self.leaf_thickness_m - 1e-9:
            raise ParamError(
                f"scene.wall_thickness_m ({self.wall_thickness_m}) must be at least "
                f"recess_m + leaf_thickness_m ({self.recess_m + self.leaf_thickness_m:.3f})"
            )
        if self.state == "niche" and self.wall_thickness_m < self.niche_depth_m + 0.01 - 1e-9:
            raise ParamError(
                f"scene.wall_thickness_m ({self.wall_thickness_m}) must be at least "
                f"niche_depth_m + 0.01 ({self.niche_depth_m + 0.01:.3f})"
            )
        if self.state == "niche" and (
            self.niche_bottom_m + self.niche_height_m > self.ceiling_height_m - 0.05
        ):
            raise ParamError(
                "scene.niche_bottom_m + niche_height_m must stay 5 cm below the ceiling"
            )
        trim = self.casing_width_m if self.casing else 0.0
        if (
            door
            and self.door_height_m + self.jamb_thickness_m + trim > self.ceiling_height_m - 0.02
        ):
            raise ParamError(
                "scene.door_height_m plus frame and casing must stay below the ceiling"
            )
        half = self.target_half_width_m + 0.02
        lo, hi = self.wall_y_range_m
        if not (lo < -half and hi > half):
            raise ParamError(
                f"the wall (y from {lo:.2f} to {hi:.2f} m) must extend past the opening "
                f"(|y| < {half:.2f} m) on both sides"
            )
        if self.corner_y_m is not None and abs(self.corner_y_m) < half:
            raise ParamError(f"scene.corner_y_m must be at least {half:.2f} m from the door centre")
        if door:
            r_lo = self.room_center_y_m - self.room_width_m / 2
            r_hi = self.room_center_y_m + self.room_width_m / 2
            hole = self.door_width_m / 2 + self.jamb_thickness_m
            if not (r_lo <= -hole and r_hi >= hole):
                raise ParamError("the room behind the door must be at least as wide as the opening")
            if self.room_depth_m < self.door_width_m:
                raise ParamError(
                    "scene.room_depth_m must be at least door_width_m (the leaf swings in)"
                )

    @property
    def target_half_width_m(self) -> float:
        """Half width along the wall of the opening (plus trim), niche, or nominal door (wall)."""
        if self.state == "niche":
            return self.niche_width_m / 2
        if self.state == "wall":
            return self.door_width_m / 2
        trim = self.casing_width_m if self.casing else 0.0
        return self.door_width_m / 2 + self.jamb_thickness_m + trim

    @property
    def wall_y_range_m(self) -> tuple[float, float]:
        """(y_min, y_max) of the wall, metres, after a corner cut it."""
        lo = self.wall_center_y_m - self.wall_length_m / 2
        hi = self.wall_center_y_m + self.wall_length_m / 2
        if self.corner_y_m is not None:
            if self.corner_y_m > 0:
                hi = self.corner_y_m
            else:
                lo = self.corner_y_m
        return lo, hi

    @property
    def leaf_angle_deg(self) -> float:
        """The leaf's opening angle, degrees (0 for a closed door)."""
        if self.state == "closed":
            return 0.0
        if self.open_angle_deg is not None:
            return float(self.open_angle_deg)
        return 90.0 if self.state == "open" else 45.0

    def target_center_world(self) -> np.ndarray:
        """(3,) float, metres: the centre of the leaf's face (closed), of the opening at the leaf
        plane (open, half open), of the niche's back (niche), or of the wall at y = 0 half a door
        height up (wall)."""
        if self.state == "niche":
            return np.array(
                [self.niche_depth_m, 0.0, self.niche_bottom_m + self.niche_height_m / 2]
            )
        if self.state == "wall":
            return np.array([0.0, 0.0, self.door_height_m / 2])
        if self.state == "closed":
            z = (LEAF_GAP_BOTTOM_M + self.door_height_m - LEAF_GAP_TOP_M) / 2
            return np.array([self.recess_m, 0.0, z])
        return np.array([self.recess_m, 0.0, self.door_height_m / 2])


_UNIT_BOX = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
_UNIT_BOX_VERTICES = np.asarray(_UNIT_BOX.vertices, dtype=np.float64) + 0.5
_UNIT_BOX_FACES = np.asarray(_UNIT_BOX.faces, dtype=np.int64)


class _MeshBuilder:
    """Collects axis-aligned boxes (optionally moved rigidly) into one labelled triangle soup."""

    def __init__(self) -> None:
        self._vertices: list[np.ndarray] = []
        self._faces: list[np.ndarray] = []
        self._labels: list[np.ndarray] = []
        self._count = 0

    def box(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        label: Surface,
        transform: np.ndarray | None = None,
    ) -> None:
        lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        size = hi_a - lo_a
        if np.any(size <= 1e-6):
            return  # a zero-width part (no jamb lining, no casing) is no part at all
        vertices = lo_a + _UNIT_BOX_VERTICES * size
        if transform is not None:
            vertices = vertices @ transform[:3, :3].T + transform[:3, 3]
        self._vertices.append(vertices)
        self._faces.append(_UNIT_BOX_FACES + self._count)
        self._labels.append(np.full(len(_UNIT_BOX_FACES), int(label), dtype=np.int16))
        self._count += len(vertices)

    def mesh(self) -> trimesh.Trimesh:
        labels = np.concatenate(self._labels)
        colours = np.array([_SURFACE_COLOURS[Surface(int(v))] for v in labels], dtype=np.uint8)
        return trimesh.Trimesh(
            vertices=np.concatenate(self._vertices),
            faces=np.concatenate(self._faces),
            face_colors=np.concatenate([colours, np.full((len(labels), 1), 255, np.uint8)], 1),
            face_attributes={"semantic": labels},
            process=False,
        )


def _rot_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def build_scene(spec: SceneSpec) -> trimesh.Trimesh:
    """Build the room described by ``spec`` as a triangle mesh in the wall frame.

    Every part is a box (a triangle soup: parts overlap where they meet). The floor (z = 0) and
    ceiling span 30 m x 30 m, beyond any sensor range.

    Parameters
    ----------
    spec : the scene.

    Returns
    -------
    trimesh.Trimesh : vertices in metres, wall frame; ``mesh.face_attributes["semantic"]`` is an
        (F,) int16 array of :class:`Surface` ids, and the face colours follow them.
    """
    b = _MeshBuilder()
    t = spec.wall_thickness_m
    top = spec.ceiling_height_m
    b.box((-_FAR_M, -_FAR_M, -_SLAB_M), (_FAR_M, _FAR_M, 0.0), Surface.FLOOR)
    b.box((-_FAR_M, -_FAR_M, top), (_FAR_M, _FAR_M, top + _SLAB_M), Surface.CEILING)
    y_lo, y_hi = spec.wall_y_range_m

    corner = 0.0 if spec.corner_y_m is None else spec.corner_y_m
    if spec.end_walls or corner < 0:
        b.box((-_FRONT_DEPTH_M, y_lo - _SLAB_M, 0.0), (t, y_lo, top), Surface.WALL)
    if spec.end_walls or corner > 0:
        b.box((-_FRONT_DEPTH_M, y_hi, 0.0), (t, y_hi + _SLAB_M, top), Surface.WALL)

    if spec.state == "wall":
        b.box((0.0, y_lo, 0.0), (t, y_hi, top), Surface.WALL)
    elif spec.state == "niche":
        _add_niche(b, spec, y_lo, y_hi)
    else:
        _add_door(b, spec, y_lo, y_hi)
    for item in spec.furniture:
        _add_furniture(b, item)
    return b.mesh()


def _add_niche(b: _MeshBuilder, spec: SceneSpec, y_lo: float, y_hi: float) -> None:
    t, top = spec.wall_thickness_m, spec.ceiling_height_m
    hw = spec.niche_width_m / 2
    z0, z1 = spec.niche_bottom_m, spec.niche_bottom_m + spec.niche_height_m
    depth = spec.niche_depth_m
    b.box((0.0, y_lo, 0.0), (t, -hw, top), Surface.WALL)
    b.box((0.0, hw, 0.0), (t, y_hi, top), Surface.WALL)
    b.box((0.0, -hw, 0.0), (t, hw, z0), Surface.WALL)
    b.box((0.0, -hw, z1), (t, hw, top), Surface.WALL)
    b.box((depth, -hw, z0), (t, hw, z1), Surface.NICHE)
    board = 0.02
    for k in range(spec.niche_shelves):
        zc = z0 + (k + 1) * spec.niche_height_m / (spec.niche_shelves + 1)
        b.box((0.01, -hw, zc - board / 2), (depth, hw, zc + board / 2), Surface.NICHE)


def _add_door(b: _MeshBuilder, spec: SceneSpec, y_lo: float, y_hi: float) -> None:
    t, top = spec.wall_thickness_m, spec.ceiling_height_m
    w2, h = spec.door_width_m / 2, spec.door_height_m
    jt = spec.jamb_thickness_m
    hw, hh = w2 + jt, h + jt  # the hole in the masonry
    b.box((0.0, y_lo, 0.0), (t, -hw, top), Surface.WALL)
    b.box((0.0, hw, 0.0), (t, y_hi, top), Surface.WALL)
    b.box((0.0, -hw, hh), (t, hw, top), Surface.WALL)
    lining = Surface.JAMB if spec.jamb else Surface.WALL
    b.box((0.0, -hw, 0.0), (t, -w2, hh), lining)
    b.box((0.0, w2, 0.0), (t, hw, hh), lining)
    b.box((0.0, -w2, h), (t, w2, hh), lining)
    if spec.casing:
        cw, cp = spec.casing_width_m, spec.casing_proud_m
        b.box((-cp, -w2 - cw, 0.0), (0.0, -w2, h + cw), Surface.CASING)
        b.box((-cp, w2, 0.0), (0.0, w2 + cw, h + cw), Surface.CASING)
        b.box((-cp, -w2, h), (0.0, w2, h + cw), Surface.CASING)

    sw, sd = spec.stop_width_m, spec.stop_depth_m
    r, lt = spec.recess_m, spec.leaf_thickness_m
    if sw > 0 and sd > 0:
        x0 = max(0.0, r - sd)
        b.box((x0, -w2, 0.0), (r, -w2 + sw, h), Surface.JAMB)
        b.box((x0, w2 - sw, 0.0), (r, w2, h), Surface.JAMB)
        b.box((x0, -w2 + sw, h - sw), (r, w2 - sw, h), Surface.JAMB)

    # The leaf, closed, then swung about its hinge (the back edge on the hinge side) into the
    # room behind.
    lo = (r, -w2 + LEAF_GAP_SIDE_M, LEAF_GAP_BOTTOM_M)
    hi = (r + lt, w2 - LEAF_GAP_SIDE_M, h - LEAF_GAP_TOP_M)
    angle = math.radians(spec.leaf_angle_deg)
    transform = None
    if angle > 0.0:
        hinge = np.array([r + lt, w2 if spec.hinge_side == "left" else -w2, 0.0])
        rot = _rot_z(angle if spec.hinge_side == "left" else -angle)
        transform = np.eye(4)
        transform[:3, :3] = rot
        transform[:3, 3] = hinge - rot @ hinge
    b.box(lo, hi, Surface.LEAF, transform)

    # The room behind: side walls, back wall (floor and ceiling are shared).
    d, yc, rw2 = spec.room_depth_m, spec.room_center_y_m, spec.room_width_m / 2
    s = _SLAB_M
    b.box((t, yc - rw2 - s, 0.0), (t + d, yc - rw2, top), Surface.ROOM)
    b.box((t, yc + rw2, 0.0), (t + d, yc + rw2 + s, top), Surface.ROOM)
    b.box((t + d, yc - rw2 - s, 0.0), (t + d + s, yc + rw2 + s, top), Surface.ROOM)


def _add_furniture(b: _MeshBuilder, f: Furniture) -> None:
    x0, y0, y1, hgt = -f.depth_m, f.y_min_m, f.y_max_m, f.height_m
    if f.kind == "cabinet":
        b.box((x0, y0, 0.0), (0.0, y1, hgt), Surface.CLUTTER)
    elif f.kind == "table":
        top, leg, inset = 0.03, 0.05, 0.03
        b.box((x0, y0, hgt - top), (0.0, y1, hgt), Surface.CLUTTER)
        for lx in (x0 + inset, -inset - leg):
            for ly in (y0 + inset, y1 - inset - leg):
                b.box((lx, ly, 0.0), (lx + leg, ly + leg, hgt - top), Surface.CLUTTER)
    else:  # an open-fronted bookcase
        p = 0.02
        b.box((-p, y0, 0.0), (0.0, y1, hgt), Surface.CLUTTER)
        b.box((x0, y0, 0.0), (0.0, y0 + p, hgt), Surface.CLUTTER)
        b.box((x0, y1 - p, 0.0), (0.0, y1, hgt), Surface.CLUTTER)
        n_boards = max(1, round(hgt / 0.35))
        for k in range(n_boards + 1):
            z = min(k * hgt / n_boards, hgt - p)
            b.box((x0, y0 + p, z), (-p, y1 - p, z + p), Surface.CLUTTER)


# --------------------------------------------------------------------------------------------
# Sensor


@dataclass(frozen=True)
class Camera:
    """A pinhole depth camera (Kinect-like defaults).

    Attributes
    ----------
    width, height : image size, pixels.
    fx, fy, cx, cy : intrinsics, pixels (pixel centres at integer coordinates).
    min_range_m, max_range_m : depths (along the optical axis) with a return, metres.
    max_incidence_deg : no return where the ray meets the surface further from its normal.
    projector_y_m : body-frame y of the IR projector relative to the camera, metres (the
        Kinect's emitter sits 7.5 cm to the camera's right); points it cannot light return
        nothing. 0 disables these shadows.
    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    min_range_m: float = 0.5
    max_range_m: float = 6.0
    max_incidence_deg: float = 80.0
    projector_y_m: float = -0.075

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 10000:
                raise ParamError(f"camera.{name} must be a whole number in [1, 10000]; got {v!r}")
        _check("camera.fx", self.fx, 1.0, 1e5, "px")
        _check("camera.fy", self.fy, 1.0, 1e5, "px")
        _check("camera.cx", self.cx, -1e4, 1e4, "px")
        _check("camera.cy", self.cy, -1e4, 1e4, "px")
        _check("camera.min_range_m", self.min_range_m, 0.0, 100.0)
        _check("camera.max_range_m", self.max_range_m, self.min_range_m, 100.0)
        _check("camera.max_incidence_deg", self.max_incidence_deg, 0.0, 90.0, "deg")
        _check("camera.projector_y_m", self.projector_y_m, -1.0, 1.0)

    def half_fov_deg(self) -> tuple[float, float]:
        """(left, right) horizontal half field of view, degrees, to the image's outer edges."""
        left = math.degrees(math.atan((self.cx + 0.5) / self.fx))
        right = math.degrees(math.atan((self.width - 0.5 - self.cx) / self.fx))
        return left, right

    def project(self, points_body: np.ndarray) -> np.ndarray:
        """Pixel coordinates ``(..., 2)`` as (row, col) floats of body-frame points ``(..., 3)``."""
        p = np.asarray(points_body, dtype=np.float64)
        col = self.cx - self.fx * p[..., 1] / p[..., 0]
        row = self.cy - self.fy * p[..., 2] / p[..., 0]
        return np.stack([row, col], axis=-1)


NOISE_KINDS = ("kinect", "gaussian", "none")


@dataclass(frozen=True)
class NoiseModel:
    """What the sensor does to the exact depth.

    Attributes
    ----------
    kind : "kinect" (axial noise of Nguyen et al. 2012, then disparity quantization of
        Khoshelham and Oude Elberink 2012), "gaussian" (constant ``sigma_m``) or "none" (exact
        depth, no dropouts). The camera's range and incidence limits and its projector shadows
        apply to every kind.
    sigma_m : standard deviation of the "gaussian" kind, metres.
    incidence_term : "kinect" only: add Nguyen et al.'s growth of the axial noise for incidence
        angles beyond 60°.
    baseline_m, focal_px, subpixel_px : the disparity geometry of the quantization: projector to
        camera baseline (m), IR focal length (px), disparity step (px).
    dropout_fraction : share of pixels that return nothing at random ("kinect", "gaussian").
    holes_mean : mean number (Poisson) of small clustered holes per frame.
    hole_radius_px : (min, max) radius of a hole, pixels.
    """

    kind: str = "kinect"
    sigma_m: float = 0.005
    incidence_term: bool = True
    baseline_m: float = 0.075
    focal_px: float = 580.0
    subpixel_px: float = 0.125
    dropout_fraction: float = 0.005
    holes_mean: float = 3.0
    hole_radius_px: tuple[float, float] = (2.0, 6.0)

    def __post_init__(self) -> None:
        if self.kind not in NOISE_KINDS:
            raise ParamError(
                f"noise.kind must be one of {', '.join(NOISE_KINDS)}; got {self.kind!r}"
            )
        _check("noise.sigma_m", self.sigma_m, 0.0, 1.0)
        _check("noise.baseline_m", self.baseline_m, 0.001, 1.0)
        _check("noise.focal_px", self.focal_px, 1.0, 1e5, "px")
        _check("noise.subpixel_px", self.subpixel_px, 1e-4, 10.0, "px")
        _check("noise.dropout_fraction", self.dropout_fraction, 0.0, 1.0, "")
        _check("noise.holes_mean", self.holes_mean, 0.0, 1000.0, "")
        lo, hi = self.hole_radius_px
        _check("noise.hole_radius_px[0]", lo, 0.0, 1000.0, "px")
        _check("noise.hole_radius_px[1]", hi, lo, 1000.0, "px")

    def depth_step_m(self, z: np.ndarray | float) -> np.ndarray:
        """Spacing of the quantized depth levels at depth ``z`` (metres): z² q / (f b)."""
        z_a = np.asarray(z, dtype=np.float64)
        return z_a**2 * self.subpixel_px / (self.focal_px * self.baseline_m)


def kinect_axial_sigma(
    z: np.ndarray | float, incidence_rad: np.ndarray | float = 0.0
) -> np.ndarray:
    """Axial (depth) noise standard deviation of a Kinect, metres.

    Nguyen, Izadi and Lovell (2012), "Modeling Kinect sensor noise for improved 3D
    reconstruction and tracking", 3DIMPVT: ``sigma_z = 0.0012 + 0.0019 (z - 0.4)^2`` for
    incidence angles up to 60°, plus ``0.0001 / sqrt(z) * theta^2 / (pi/2 - theta)^2`` beyond.

    Parameters
    ----------
    z : depth along the optical axis, metres (any shape).
    incidence_rad : angle between the ray and the surface normal, radians (broadcasts with z).

    Returns
    -------
    np.ndarray : sigma, metres, shape of the broadcast inputs.
    """
    z_a = np.asarray(z, dtype=np.float64)
    theta = np.clip(np.asarray(incidence_rad, dtype=np.float64), 0.0, math.pi / 2 - 1e-3)
    base = 0.0012 + 0.0019 * (z_a - 0.4) ** 2
    grazing = 0.0001 / np.sqrt(np.maximum(z_a, 1e-6)) * theta**2 / (math.pi / 2 - theta) ** 2
    return np.where(theta > math.radians(60.0), base + grazing, base)


def quantize_depth(z: np.ndarray, noise: NoiseModel) -> np.ndarray:
    """Snap depths to the nearest level of the disparity grid, metres.

    Khoshelham and Oude Elberink (2012), "Accuracy and resolution of Kinect depth data for
    indoor mapping applications", Sensors 12(2): the sensor measures disparity in steps of
    ``q`` pixels, so depth takes the values ``f b / (k q)`` for whole ``k``; neighbouring
    levels are about ``z² q / (f b)`` apart.

    Parameters
    ----------
    z : depths, metres (any shape; NaN passes through).
    noise : supplies ``focal_px`` (f), ``baseline_m`` (b) and ``subpixel_px`` (q).

    Returns
    -------
    np.ndarray : quantized depths, metres, same shape, float64.
    """
    fbq = noise.focal_px * noise.baseline_m / noise.subpixel_px
    with np.errstate(divide="ignore", invalid="ignore"):
        k = np.maximum(np.rint(fbq / np.asarray(z, dtype=np.float64)), 1.0)
        return fbq / k


@dataclass(frozen=True)
class SensorPose:
    """Where the sensor is and how it is turned, in the wall frame.

    Attributes
    ----------
    x, y, z : position, metres (z is the sensor height above the floor).
    heading_deg : yaw, degrees counter-clockwise about +z; body x is (cos, sin, 0) of it when
        level.
    pitch_deg : rotation about body y, degrees; positive looks down (REP-103).
    roll_deg : rotation about body x, degrees; positive lifts the left side.
    """

    x: float
    y: float
    z: float
    heading_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "z"):
            _check(f"pose.{name}", getattr(self, name), -1e3, 1e3)
        _check("pose.heading_deg", self.heading_deg, -360.0, 360.0, "deg")
        _check("pose.pitch_deg", self.pitch_deg, -90.0, 90.0, "deg")
        _check("pose.roll_deg", self.roll_deg, -90.0, 90.0, "deg")

    @property
    def position(self) -> np.ndarray:
        """(3,) float, metres, wall frame."""
        return np.array([self.x, self.y, self.z], dtype=np.float64)

    def rotation(self) -> np.ndarray:
        """(3, 3) float: ``R_z(heading) R_y(pitch) R_x(roll)``, body to wall frame."""
        p, r = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        cp, sp, cr, sr = math.cos(p), math.sin(p), math.cos(r), math.sin(r)
        r_y = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        r_x = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        return _rot_z(math.radians(self.heading_deg)) @ r_y @ r_x

    def body_to_world(self, points_body: np.ndarray) -> np.ndarray:
        """Body-frame points ``(..., 3)`` to the wall frame, metres."""
        return np.asarray(points_body, dtype=np.float64) @ self.rotation().T + self.position

    def world_to_body(self, points_world: np.ndarray) -> np.ndarray:
        """Wall-frame points ``(..., 3)`` to the body frame, metres."""
        return (np.asarray(points_world, dtype=np.float64) - self.position) @ self.rotation()


@lru_cache(maxsize=8)
def ray_directions_body(camera: Camera) -> np.ndarray:
    """Per-pixel ray directions in the body frame, scaled to unit optical depth.

    Returns
    -------
    np.ndarray : (H, W, 3) float32, read-only: ``(1, -(col - cx) / fx, -(row - cy) / fy)``, so
        a hit at optical depth z is the point ``z * d``.
    """
    cols = np.arange(camera.width, dtype=np.float64)
    rows = np.arange(camera.height, dtype=np.float64)
    d = np.empty((camera.height, camera.width, 3), dtype=np.float32)
    d[..., 0] = 1.0
    d[..., 1] = (-(cols - camera.cx) / camera.fx)[None, :]
    d[..., 2] = (-(rows - camera.cy) / camera.fy)[:, None]
    d.setflags(write=False)
    return d


@dataclass(frozen=True)
class RayHits:
    """The exact geometry seen by each pixel (before any sensor effect).

    Attributes
    ----------
    depth_m : (H, W) float32, optical depth (body x) of the first hit, metres; NaN for none.
    labels : (H, W) int16, :class:`Surface` id of the surface hit, ``Surface.NONE`` for none.
    cos_incidence : (H, W) float32, cosine of the angle between ray and surface normal.
    normals_world : (H, W, 3) float32, unit normal of the surface hit in the wall frame, turned
        to face the sensor; zero for none.
    """

    depth_m: np.ndarray
    labels: np.ndarray
    cos_incidence: np.ndarray
    normals_world: np.ndarray

    def points_body(self, camera: Camera) -> np.ndarray:
        """(H, W, 3) float32 body-frame points of the exact hits, NaN for none."""
        return (ray_directions_body(camera) * self.depth_m[..., None]).astype(np.float32)


class Renderer:
    """A scene ready for ray casting (build once, render many poses).

    Parameters
    ----------
    mesh : the scene, wall frame, metres (as from :func:`build_scene`); its
        ``face_attributes["semantic"]`` labels the hits when present.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        import open3d as o3d

        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        # kept on self: the tensors share these arrays' memory
        self._vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        self._faces = np.ascontiguousarray(mesh.faces, dtype=np.uint32)
        self._scene.add_triangles(
            o3d.core.Tensor.from_numpy(self._vertices), o3d.core.Tensor.from_numpy(self._faces)
        )
        semantic = mesh.face_attributes.get("semantic") if mesh.face_attributes else None
        labels = np.zeros(len(mesh.faces), dtype=np.int16) if semantic is None else semantic
        # one extra entry for "no hit", indexed by the invalid primitive id mapped to -1
        self._labels = np.append(np.asarray(labels, dtype=np.int16), np.int16(Surface.NONE))

    def _cast_flat(
        self, camera: Camera, pose: SensorPose
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Flat (N = H W) hits: optical depth (inf for none), primitive id (-1 for none), cosine
        of incidence, the world-frame ray directions (N, 3) and surface normals (N, 3)."""
        d_body = ray_directions_body(camera).reshape(-1, 3)
        d_world = d_body @ pose.rotation().T.astype(np.float32)
        rays = np.empty((len(d_world), 6), dtype=np.float32)
        rays[:, :3] = pose.position
        rays[:, 3:] = d_world
        ans = self._scene.cast_rays(self._o3d.core.Tensor.from_numpy(rays))
        t_hit = ans["t_hit"].numpy()
        hit = np.isfinite(t_hit)
        prim = ans["primitive_ids"].numpy().astype(np.int64)
        prim[~hit] = -1
        normals = ans["primitive_normals"].numpy()
        cos_inc = np.einsum("ij,ij->i", normals, d_world) * _inverse_ray_norms(camera)
        cos_inc[~hit] = 0.0
        return t_hit, prim, np.abs(cos_inc), d_world, normals * -np.sign(cos_inc)[:, None]

    def cast(self, camera: Camera, pose: SensorPose) -> RayHits:
        """Cast one ray per pixel and return the exact hits (no sensor effects).

        Parameters
        ----------
        camera : intrinsics (ranges, incidence limit and projector are not applied here).
        pose : the sensor's pose in the wall frame.

        Returns
        -------
        RayHits : per-pixel depth, surface label and incidence, (H, W) each.
        """
        t_hit, prim, cos_inc, _, normals = self._cast_flat(camera, pose)
        shape = (camera.height, camera.width)
        return RayHits(
            depth_m=np.where(np.isfinite(t_hit), t_hit, np.nan).astype(np.float32).reshape(shape),
            labels=self._labels[prim].reshape(shape),
            cos_incidence=cos_inc.astype(np.float32).reshape(shape),
            normals_world=normals.astype(np.float32).reshape((*shape, 3)),
        )

    def _lit(
        self,
        camera: Camera,
        pose: SensorPose,
        idx: np.ndarray,
        t_hit: np.ndarray,
        d_world: np.ndarray,
    ) -> np.ndarray:
        """The pixels of ``idx`` whose surface point the IR projector lights (no pattern, no
        depth: the shadows beside every depth edge of a structured-light sensor)."""
        if camera.projector_y_m == 0.0 or idx.size == 0:
            return idx
        hits = pose.position.astype(np.float32) + d_world[idx] * t_hit[idx, None]
        projector = pose.body_to_world(np.array([0.0, camera.projector_y_m, 0.0]))
        rays = np.empty((len(idx), 6), dtype=np.float32)
        rays[:, :3] = projector
        rays[:, 3:] = hits - projector.astype(np.float32)
        # t = 1 is the hit itself; stop 2 mm per metre short of it
        occluded = self._scene.test_occlusions(
            self._o3d.core.Tensor.from_numpy(rays), tnear=1e-4, tfar=1.0 - 2e-3
        ).numpy()
        return idx[~occluded.astype(bool)]

    def render(
        self,
        camera: Camera,
        pose: SensorPose,
        noise: NoiseModel,
        rng: np.random.Generator | int | None = None,
    ) -> np.ndarray:
        """Render what the sensor reports: an organized cloud in the body frame.

        The same as :meth:`render_labelled`'s points; see there.
        """
        return self.render_labelled(camera, pose, noise, rng)[0]

    def render_labelled(
        self,
        camera: Camera,
        pose: SensorPose,
        noise: NoiseModel,
        rng: np.random.Generator | int | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Render what the sensor reports, with what each return truly is.

        Pixels return nothing where the ray misses, meets the surface beyond
        ``camera.max_incidence_deg``, or hits a point the projector cannot light; the noise
        then perturbs (and for "kinect" quantizes) the optical depth, depths outside the
        camera's range are dropped, and (unless ``noise.kind`` is "none") the random dropouts
        and holes are punched.

        Parameters
        ----------
        camera : intrinsics, range and incidence limits, projector position.
        pose : the sensor's pose in the wall frame.
        noise : the depth noise, quantization and dropout model.
        rng : seed or generator for the noise.

        Returns
        -------
        points : (H, W, 3) float32, metres, body frame; NaN where there is no return.
        labels : (H, W) int16, the :class:`Surface` each return came from; ``Surface.NONE``
            where there is no return.
        hits : (H, W, 3) float32, the exact (noise-free) surface point of each return, metres,
            wall frame; NaN where there is no return.
        """
        gen = np.random.default_rng(rng)
        t_hit, prim, cos_inc, d_world, _ = self._cast_flat(camera, pose)
        cos_limit = math.cos(math.radians(camera.max_incidence_deg))
        idx = np.flatnonzero(np.isfinite(t_hit) & (cos_inc >= cos_limit))
        idx = self._lit(camera, pose, idx, t_hit, d_world)
        z = t_hit[idx].astype(np.float64)
        if noise.kind == "kinect":
            theta = np.arccos(np.clip(cos_inc[idx], 0.0, 1.0)) if noise.incidence_term else 0.0
            sigma = kinect_axial_sigma(z, theta)
            z = quantize_depth(z + sigma * gen.standard_normal(z.shape), noise)
        elif noise.kind == "gaussian":
            z = z + noise.sigma_m * gen.standard_normal(z.shape)
        keep = (z >= camera.min_range_m) & (z <= camera.max_range_m)
        flat = np.full(camera.height * camera.width, np.nan, dtype=np.float32)
        flat[idx[keep]] = z[keep]
        depth = flat.reshape(camera.height, camera.width)
        if noise.kind != "none":
            depth[_dropout_mask(depth.shape, noise, gen)] = np.nan
        returned = np.isfinite(depth.ravel())
        labels = np.where(returned, self._labels[prim], np.int16(Surface.NONE))
        hits = pose.position.astype(np.float32) + d_world * t_hit[:, None]
        hits[~returned] = np.nan
        shape = (camera.height, camera.width)
        return (
            ray_directions_body(camera) * depth[..., None],
            labels.astype(np.int16).reshape(shape),
            hits.astype(np.float32).reshape((*shape, 3)),
        )


@lru_cache(maxsize=8)
def _inverse_ray_norms(camera: Camera) -> np.ndarray:
    d = ray_directions_body(camera).reshape(-1, 3)
    out = (1.0 / np.linalg.norm(d, axis=1)).astype(np.float32)
    out.setflags(write=False)
    return out


def _dropout_mask(
    shape: tuple[int, ...], noise: NoiseModel, rng: np.random.Generator
) -> np.ndarray:
    """(H, W) bool: sparse random dropouts plus a few round holes."""
    mask = rng.random(shape) < noise.dropout_fraction
    n_holes = int(rng.poisson(noise.holes_mean)) if noise.holes_mean > 0 else 0
    if n_holes:
        h, w = shape
        centres = rng.random((n_holes, 2)) * (h, w)
        radii = rng.uniform(noise.hole_radius_px[0], noise.hole_radius_px[1], n_holes)
        for (r0, c0), rad in zip(centres, radii, strict=True):
            lo_r, hi_r = max(0, int(r0 - rad)), min(h, int(r0 + rad) + 1)
            lo_c, hi_c = max(0, int(c0 - rad)), min(w, int(c0 + rad) + 1)
            rr, cc = np.ogrid[lo_r:hi_r, lo_c:hi_c]
            mask[lo_r:hi_r, lo_c:hi_c] |= (rr - r0) ** 2 + (cc - c0) ** 2 <= rad**2
    return mask


def render(
    scene: trimesh.Trimesh | Renderer,
    camera: Camera,
    pose: SensorPose,
    noise: NoiseModel,
    rng: np.random.Generator | int | None = None,
) -> np.ndarray:
    """Render one scan of ``scene`` (a mesh, or a prebuilt :class:`Renderer` to reuse).

    Parameters
    ----------
    scene : the scene mesh in the wall frame, or a :class:`Renderer` holding it.
    camera, pose, noise : the sensor, where it is, and what it does to depth.
    rng : seed or generator for the noise.

    Returns
    -------
    np.ndarray : (H, W, 3) float32 organized points, metres, body frame; NaN for no return.
    """
    renderer = scene if isinstance(scene, Renderer) else Renderer(scene)
    return renderer.render(camera, pose, noise, rng)


# --------------------------------------------------------------------------------------------
# Samples and the paper's protocol


def robot_xy(distance_m: float, angle_deg: float) -> np.ndarray:
    """(2,) float, metres: the robot's wall-frame (x, y) at ``distance_m`` from the door centre
    on the wall face, ``angle_deg`` from the wall line (90 = straight in front)."""
    a = math.radians(angle_deg)
    return np.array([-distance_m * math.sin(a), distance_m * math.cos(a)])


def region_of(angle_deg: float) -> str:
    """Table 1 angle region ("0-30" ... "150-180") of an angle in degrees."""
    for name, upper in zip(REGIONS, _REGION_UPPER_DEG, strict=False):
        if angle_deg < upper:
            return name
    return REGIONS[-1]


def band_of(distance_m: float) -> str:
    """Table 1 distance band ("1.5-2" ... "3-3.5") of a distance in metres."""
    for name, upper in zip(BANDS, _BAND_UPPER_M, strict=False):
        if distance_m < upper - 1e-9:
            return name
    return BANDS[-1]


@dataclass(frozen=True)
class GridPosition:
    """One robot position of the protocol grid.

    Attributes
    ----------
    index : position in :func:`protocol_positions`' list.
    x_m, y_m : wall-frame position, metres.
    distance_m, angle_deg : polar position around the door centre (0, 0).
    region, band : Table 1 labels.
    """

    index: int
    x_m: float
    y_m: float
    distance_m: float
    angle_deg: float
    region: str
    band: str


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
    _check("spacing_m", spacing_m, 0.01, 1.0)
    _check("r_max_m", r_max_m, r_min_m, 50.0)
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
    """The sidecar (ground truth) of a sample, as CONVENTIONS.md lays it out, without rendering.

    ``door_center_sensor`` (door states only) is the centre of the closed leaf's front face, or
    of the opening at the leaf's plane for an open or half-open door, in the body frame.
    ``target_center_sensor`` (every state) is the same for doors, the centre of the niche's back
    for a niche, and the point on the wall face at y = 0 half a door height up for a wall.
    """
    s, pose = sample.scene, sample.pose
    centre = pose.world_to_body(s.target_center_world())
    side: dict[str, Any] = {
        "heading_deg": _r(sample.reported_heading_deg),
        "true_heading_deg": _r(pose.heading_deg),
        "heading_error_deg": _r(sample.reported_heading_deg - pose.heading_deg),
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
        ``leaf_seen_width_m``, how much of the leaf's width came back (:func:`leaf_seen_width`).
    """
    renderer = Renderer(build_scene(sample.scene))
    points, labels, hits = renderer.render_labelled(
        sample.camera, sample.pose, sample.noise, sample.seed
    )
    side = sample_sidecar(sample)
    if sample.scene.state in DOOR_STATES:
        side["leaf_seen_width_m"] = _r(leaf_seen_width(labels, hits))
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
    state: str, rng: np.random.Generator | int | None, sensor_xyz: np.ndarray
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

    Parameters
    ----------
    state : one of :data:`STATES`.
    rng : seed or generator.
    sensor_xyz : (3,) the sensor's wall-frame position, metres (the room is built around it).

    Returns
    -------
    SceneSpec
    """
    if state not in STATES:
        raise ParamError(f"state must be one of {', '.join(STATES)}; got {state!r}")
    rng = np.random.default_rng(rng)
    sx, sy = float(sensor_xyz[0]), float(sensor_xyz[1])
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
    half_length = kw["wall_length_m"] / 2
    kw["wall_center_y_m"] = min(
        max(kw["wall_center_y_m"], sy + 0.35 - half_length), sy - 0.35 + half_length
    )
    spec = SceneSpec(**kw)
    target = spec.target_half_width_m
    sight = (np.asarray(sensor_xyz, dtype=np.float64), spec.target_center_world())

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
    return dataclasses.replace(spec, furniture=tuple(furniture))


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

    Returns
    -------
    Sample
    """
    if state not in STATES:
        raise ParamError(f"state must be one of {', '.join(STATES)}; got {state!r}")
    _check("heading_error_deg", heading_error_deg, 0.0, 90.0, "deg")
    noise_model = noise if isinstance(noise, NoiseModel) else NoiseModel(kind=noise)
    cam = camera or Camera()
    root = np.random.SeedSequence([int(seed), STATES.index(state), int(position.index)])
    scene_seq, noise_seq = root.spawn(2)
    rng = np.random.default_rng(scene_seq)
    xy = np.array([position.x_m, position.y_m])
    height = _u(rng, 0.6, 1.3)
    spec = random_scene(state, rng, np.array([position.x_m, position.y_m, height]))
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
    )


def protocol_samples(
    states: Sequence[str] = STATES,
    seed: int = 0,
    heading_error_deg: float = 0.0,
    noise: NoiseModel | str = "kinect",
    per_state: int | None = None,
    camera: Camera | None = None,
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
    positions = protocol_positions(min_angle_deg=max(0.0, 90.0 - cam.max_incidence_deg))
    out: list[Sample] = []
    for state in states:
        chosen = positions
        if per_state is not None and per_state < len(positions):
            pick = np.random.default_rng([int(seed), STATES.index(state), 1 << 30])
            keep = np.sort(pick.choice(len(positions), size=per_state, replace=False))
            chosen = [positions[i] for i in keep]
        out.extend(make_sample(state, p, seed, heading_error_deg, noise, camera) for p in chosen)
    return out


def table1(samples: Sequence[Sample]) -> dict[tuple[str, str], int]:
    """Count the closed-door samples by (region, band), every cell present (Table 1)."""
    counts = {(r, b): 0 for r in REGIONS for b in BANDS}
    for s in samples:
        if s.scene.state == "closed":
            counts[(region_of(s.angle_deg), band_of(s.distance_m))] += 1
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
    from rbcdd.scan import write_scan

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
