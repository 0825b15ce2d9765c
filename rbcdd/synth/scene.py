"""Scenes: walls, door openings (closed, open, half-open leaves), niches and furniture as a
triangle mesh in the wall frame (:func:`build_scene`), each face tagged with its
:class:`Surface`. The frames are described in :mod:`rbcdd.synth`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import trimesh

from rbcdd.errors import ParamError

STATES = ("closed", "open", "half_open", "wall", "niche")
"""Scene states: a closed door, an open or half-open door, a plain wall, a niche."""

DOOR_STATES = ("closed", "open", "half_open")
"""States with a door opening in the wall."""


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
    HARDWARE = 10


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
    Surface.HARDWARE: (60, 60, 70),
}


def check_range(name: str, value: float, lo: float, hi: float, unit: str = "m") -> None:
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
        check_range("furniture.y_min_m", self.y_min_m, -_FAR_M, _FAR_M)
        check_range("furniture.y_max_m", self.y_max_m, self.y_min_m + 0.05, _FAR_M)
        check_range("furniture.depth_m", self.depth_m, 0.05, 3.0)
        check_range("furniture.height_m", self.height_m, 0.1, 3.0)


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
    handle : True for a lever handle on both faces of the leaf (labelled HARDWARE), on the
        side away from the hinge, ``handle_backset_m`` from the leaf's edge.
    handle_height_m, handle_length_m, handle_proud_m, handle_backset_m : the lever's height
        above the floor, its length (pointing towards the hinge), how far it stands out from
        the leaf's face, and the distance of its spindle from the leaf's latch edge.
    kick_plate_m : height of a metal plate (1.5 mm thick, labelled LEAF) across the foot of the
        leaf's robot-side face; 0 for none.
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
    handle: bool = False
    handle_height_m: float = 1.0
    handle_length_m: float = 0.13
    handle_proud_m: float = 0.065
    handle_backset_m: float = 0.065
    kick_plate_m: float = 0.0

    def __post_init__(self) -> None:
        if self.state not in STATES:
            raise ParamError(f"scene.state must be one of {', '.join(STATES)}; got {self.state!r}")
        check_range("scene.door_width_m", self.door_width_m, 0.3, 3.0)
        check_range("scene.door_height_m", self.door_height_m, 0.5, 3.0)
        check_range("scene.recess_m", self.recess_m, 0.0, 1.0)
        check_range("scene.leaf_thickness_m", self.leaf_thickness_m, 0.005, 0.2)
        check_range("scene.wall_thickness_m", self.wall_thickness_m, 0.02, 1.5)
        check_range("scene.jamb_thickness_m", self.jamb_thickness_m, 0.0, 0.1)
        check_range("scene.casing_width_m", self.casing_width_m, 0.0, 0.5)
        check_range("scene.casing_proud_m", self.casing_proud_m, 0.0, 0.2)
        check_range("scene.stop_width_m", self.stop_width_m, 0.0, 0.1)
        check_range("scene.stop_depth_m", self.stop_depth_m, 0.0, 0.1)
        if self.hinge_side not in ("left", "right"):
            raise ParamError(f"scene.hinge_side must be left or right; got {self.hinge_side!r}")
        if self.open_angle_deg is not None:
            check_range("scene.open_angle_deg", self.open_angle_deg, 0.0, 120.0, "deg")
        check_range("scene.ceiling_height_m", self.ceiling_height_m, 1.5, 10.0)
        check_range("scene.wall_length_m", self.wall_length_m, 0.5, 2 * _FAR_M)
        check_range("scene.wall_center_y_m", self.wall_center_y_m, -_FAR_M, _FAR_M)
        check_range("scene.room_depth_m", self.room_depth_m, 0.5, _FAR_M)
        check_range("scene.room_width_m", self.room_width_m, 0.5, 2 * _FAR_M)
        check_range("scene.room_center_y_m", self.room_center_y_m, -_FAR_M, _FAR_M)
        check_range("scene.niche_width_m", self.niche_width_m, 0.05, 5.0)
        check_range("scene.niche_height_m", self.niche_height_m, 0.05, 5.0)
        check_range("scene.niche_bottom_m", self.niche_bottom_m, 0.0, 5.0)
        check_range("scene.niche_depth_m", self.niche_depth_m, 0.01, 1.0)
        if isinstance(self.niche_shelves, bool) or not isinstance(self.niche_shelves, int):
            raise ParamError(
                f"scene.niche_shelves must be a whole number; got {self.niche_shelves!r}"
            )
        if not 0 <= self.niche_shelves <= 10:
            raise ParamError(f"scene.niche_shelves must be in [0, 10]; got {self.niche_shelves}")
        check_range("scene.handle_height_m", self.handle_height_m, 0.3, 2.0)
        check_range("scene.handle_length_m", self.handle_length_m, 0.03, 0.3)
        check_range("scene.handle_proud_m", self.handle_proud_m, 0.02, 0.15)
        check_range("scene.handle_backset_m", self.handle_backset_m, 0.03, 0.2)
        check_range("scene.kick_plate_m", self.kick_plate_m, 0.0, 0.6)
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


def rot_z(angle_rad: float) -> np.ndarray:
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
        rot = rot_z(angle if spec.hinge_side == "left" else -angle)
        transform = np.eye(4)
        transform[:3, :3] = rot
        transform[:3, 3] = hinge - rot @ hinge
    b.box(lo, hi, Surface.LEAF, transform)
    _add_hardware(b, spec, transform)

    # The room behind: side walls, back wall (floor and ceiling are shared).
    d, yc, rw2 = spec.room_depth_m, spec.room_center_y_m, spec.room_width_m / 2
    s = _SLAB_M
    b.box((t, yc - rw2 - s, 0.0), (t + d, yc - rw2, top), Surface.ROOM)
    b.box((t, yc + rw2, 0.0), (t + d, yc + rw2 + s, top), Surface.ROOM)
    b.box((t + d, yc - rw2 - s, 0.0), (t + d + s, yc + rw2 + s, top), Surface.ROOM)


def _add_hardware(b: _MeshBuilder, spec: SceneSpec, transform: np.ndarray | None) -> None:
    """The leaf's lever handles (a rose, a spindle and a lever on each face, away from the
    hinge) and kick plate, moved with the leaf by ``transform``."""
    r, lt, w2 = spec.recess_m, spec.leaf_thickness_m, spec.door_width_m / 2
    if spec.kick_plate_m > 0:
        edge = w2 - LEAF_GAP_SIDE_M - 0.02
        top = LEAF_GAP_BOTTOM_M + spec.kick_plate_m
        b.box((r - 0.0015, -edge, LEAF_GAP_BOTTOM_M), (r, edge, top), Surface.LEAF, transform)
    if not spec.handle:
        return
    latch = -1.0 if spec.hinge_side == "left" else 1.0  # the edge away from the hinge
    yc = latch * (w2 - LEAF_GAP_SIDE_M - spec.handle_backset_m)
    zc, proud, length = spec.handle_height_m, spec.handle_proud_m, spec.handle_length_m
    y_end = yc - latch * length  # the lever points towards the hinge
    for face, out in ((r, -1.0), (r + lt, 1.0)):
        x_tip = face + out * proud
        parts = (
            ((face, face + out * 0.01), (yc - 0.025, yc + 0.025), (zc - 0.025, zc + 0.025)),
            ((face, x_tip), (yc - 0.009, yc + 0.009), (zc - 0.009, zc + 0.009)),
            ((x_tip - out * 0.02, x_tip), (min(yc, y_end), max(yc, y_end)), (zc - 0.01, zc + 0.01)),
        )
        for xs, ys, zs in parts:
            lo = (min(xs), ys[0], zs[0])
            hi = (max(xs), ys[1], zs[1])
            b.box(lo, hi, Surface.HARDWARE, transform)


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
