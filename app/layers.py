"""The 3D layers of the debugger: what each pipeline stage looks like, and their scene nodes.

Two halves, so that the worker computes outside ``server.atomic()`` and only assigns inside it:

- :meth:`SceneLayers.plan` turns a :class:`~rbcdd.pipeline.PipelineResult` into arrays
  (numpy only). A layer whose stage result is the very object already on screen (the
  pipeline's cache returned it) is left out, so a decision-threshold change only recolours
  the boxes.
- :meth:`SceneLayers.commit` assigns those arrays to the scene handles, creating each node
  once and updating it afterwards.

Layers (each a frame under ``/layers`` toggled as a whole): ``raw`` (the scan, body frame),
``aligned`` (the aligned cloud), ``normals`` (coloured by direction), ``segments`` (a colour
per region, unsegmented grey), ``planes`` (the planes' inliers, a colour per plane) and
``boxes`` (each plane's box edges coloured by its role, a clickable surface over its inliers,
and a label with its id and measured size). The world frame is the aligned frame.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from rbcdd.extents import Extent
from rbcdd.pipeline import PipelineResult

LAYERS = ("raw", "aligned", "normals", "segments", "planes", "boxes")
"""Layer names, as the GUI toggles and the scene tree (``/layers/<name>``) call them."""

LAYER_TITLES = {
    "raw": "raw cloud",
    "aligned": "aligned cloud",
    "normals": "normals",
    "segments": "segments",
    "planes": "planes (inliers)",
    "boxes": "boxes",
}

DEFAULT_VISIBLE = {
    "raw": False,
    "aligned": True,
    "normals": False,
    "segments": False,
    "planes": False,
    "boxes": True,
}

ROLE_COLORS: dict[str, tuple[int, int, int]] = {
    "door": (20, 220, 60),
    "door_candidate": (255, 160, 0),
    "wall": (60, 120, 230),
    "frame": (190, 80, 230),
    "floor": (150, 120, 90),
    "rejected": (150, 150, 150),
}
"""Box colour per role; the door is the one saturated green."""

LEGEND_MARKDOWN = (
    "**Box colours**: 🟩 door · 🟧 door candidate · 🟦 wall · 🟪 frame · 🟫 floor · "
    "⬜ rejected (grey). Clouds without colour are coloured by range, near blue to far red; "
    "normals by direction (x red, y green, z blue); segments and planes one colour each."
)
"""The Scene tab's key to the colours above and to the clouds' colourings."""

ROLE_OPACITY: dict[str, float] = {
    "door": 0.65,
    "door_candidate": 0.35,
    "wall": 0.25,
    "frame": 0.3,
    "floor": 0.15,
    "rejected": 0.12,
}

SURFACE_LIFT_M = 0.012
"""Role surfaces float this far in front of their plane (towards the sensor), so that their tint
covers the plane's own points instead of fighting them for depth."""

DISPLAY_STRIDE = 3
"""Full-resolution clouds (raw, aligned) are shown every this many pixels in each direction.

A browser without a GPU (software WebGL, as in CI and on remote desktops) spends most of each
frame on the points and triangles; while it draws, the page neither paints nor takes input,
so this and :data:`SURFACE_STEP` are set for it (see ``benchmarks/app_latency.py``)."""

SURFACE_STEP = 2
"""Plane surfaces are meshed over every this many cells of the normals grid (a plane too small
for that is given its box instead)."""

MAX_DISPLAY_POINTS = 200_000
"""Unorganized clouds are thinned to at most this many points for display."""

UNSEGMENTED_GREY = (110, 110, 110)
SELECTED_COLOR = (255, 0, 200)

# 12 box edges as pairs of corner indices of Extent.corners() (corners differing in one sign)
_BOX_EDGES = np.array(
    [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
)
# 12 triangles of a box over Extent.corners()
_BOX_FACES = np.array(
    [
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],  # -width / +width
        [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],  # -height / +height
        [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],  # -thickness / +thickness
    ],
    dtype=np.uint32,
)  # fmt: skip


@dataclass(frozen=True)
class Cloud:
    """Points to draw.

    Attributes
    ----------
    points : (M, 3) float32, metres, world (aligned) frame except for the raw layer.
    colors : (M, 3) uint8.
    """

    points: np.ndarray
    colors: np.ndarray


@dataclass(frozen=True)
class PlaneBox:
    """What the boxes layer draws for one plane.

    Attributes
    ----------
    plane_id : the plane.
    role : its role in the decision.
    vertices, faces : the clickable surface: (V, 3) float32 metres and (F, 3) uint32.
    label : the text shown beside the box.
    label_position : (3,) where the label sits (top centre of the box).
    """

    plane_id: int
    role: str
    vertices: np.ndarray
    faces: np.ndarray
    label: str
    label_position: np.ndarray


@dataclass(frozen=True)
class Boxes:
    """The boxes layer.

    Attributes
    ----------
    planes : one :class:`PlaneBox` per plane, in plane order.
    edges : (E, 2, 3) float32 segment end points (12 per plane).
    edge_colors : (E, 2, 3) uint8, the plane's role colour.
    geometry_changed : False when only roles (colours, labels) changed since the last commit.
    extents : the planes' extents, in plane order (for outlining a selected plane).
    """

    planes: tuple[PlaneBox, ...]
    edges: np.ndarray
    edge_colors: np.ndarray
    geometry_changed: bool
    extents: tuple[Extent, ...] = ()


@dataclass(frozen=True)
class LayerPlan:
    """Everything one commit assigns; ``None`` fields are already on screen.

    Attributes
    ----------
    clouds : layer name -> :class:`Cloud` for the point layers that changed.
    boxes : the boxes layer (always present: roles may have changed).
    verdict_text : the verdict, as a label in the scene (so snapshots carry it).
    verdict_position : (3,) where that label sits.
    camera : (position, look_at) for a newly loaded scan, else None.
    stages : the stage results this plan was made from (identity is what matters).
    pending : hidden point layers that changed: layer -> (its stage results, the result); they
        are built when the layer is shown.
    """

    clouds: dict[str, Cloud]
    boxes: Boxes
    verdict_text: str
    verdict_position: np.ndarray
    camera: tuple[np.ndarray, np.ndarray] | None
    stages: dict[str, Any] = field(default_factory=dict)
    pending: dict[str, tuple[tuple[Any, ...], PipelineResult]] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# colours


def palette(ids: np.ndarray, offset: float = 0.0) -> np.ndarray:
    """Distinct colours for integer ids (golden-ratio hues); negative ids are grey.

    Parameters
    ----------
    ids : (M,) int.
    offset : hue offset in turns, so two layers colour the same ids differently.

    Returns
    -------
    (M, 3) uint8.
    """
    ids = np.asarray(ids)
    h = np.mod(ids * 0.618033988749895 + offset, 1.0) * 6.0
    s, v = 0.7, 0.95
    i = np.floor(h).astype(int) % 6
    f = h - np.floor(h)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    vv = np.full_like(f, v)
    pp = np.full_like(f, p)
    r = np.choose(i, [vv, q, pp, pp, t, vv])
    g = np.choose(i, [t, vv, vv, q, pp, pp])
    b = np.choose(i, [pp, pp, t, vv, vv, q])
    rgb = (np.stack([r, g, b], axis=-1) * 255).astype(np.uint8)
    rgb[ids < 0] = UNSEGMENTED_GREY
    return rgb


_RAMP = np.array(
    [[48, 18, 59], [40, 120, 230], [30, 200, 150], [200, 220, 40], [240, 90, 20]], float
)


def ramp(values: np.ndarray) -> np.ndarray:
    """A blue-green-yellow-red colour ramp over the values' 2nd-98th percentile, (M, 3) uint8."""
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return np.zeros((0, 3), np.uint8)
    lo, hi = np.percentile(v, [2, 98])
    t = np.clip((v - lo) / max(hi - lo, 1e-9), 0.0, 1.0) * (len(_RAMP) - 1)
    k = np.minimum(t.astype(int), len(_RAMP) - 2)
    w = (t - k)[:, None]
    return (_RAMP[k] * (1 - w) + _RAMP[k + 1] * w).astype(np.uint8)


def normal_colors(normals: np.ndarray) -> np.ndarray:
    """Colour by direction: ``(n + 1) / 2`` as RGB, so x, y, z map to red, green, blue."""
    n = np.nan_to_num(np.asarray(normals, dtype=np.float32))
    return np.clip((n + 1.0) * 127.5, 0, 255).astype(np.uint8)


# --------------------------------------------------------------------------------------------
# arrays of each layer


def display_cloud(
    points: np.ndarray, rgb: np.ndarray | None, stride: int = DISPLAY_STRIDE
) -> Cloud:
    """Thin a full-resolution cloud for display: every ``stride``-th pixel, finite points only.

    Parameters
    ----------
    points : (H, W, 3) or (N, 3) float, metres.
    rgb : matching (H, W, 3) or (N, 3) uint8 colours, or None to colour by range.
    stride : grid step for organized clouds.
    """
    pts = np.asarray(points)
    cols = None if rgb is None else np.asarray(rgb)
    if pts.ndim == 3:
        pts = pts[::stride, ::stride]
        cols = None if cols is None else cols[::stride, ::stride]
    pts = pts.reshape(-1, 3)
    cols = None if cols is None or cols.size != pts.size else cols.reshape(-1, 3)
    keep = np.isfinite(pts).all(axis=1)
    if keep.sum() > MAX_DISPLAY_POINTS:
        idx = np.flatnonzero(keep)
        keep = np.zeros_like(keep)
        keep[idx[:: math.ceil(len(idx) / MAX_DISPLAY_POINTS)]] = True
    pts = pts[keep].astype(np.float32)
    if cols is not None:
        colors = np.ascontiguousarray(cols[keep], dtype=np.uint8)
    else:
        colors = ramp(np.linalg.norm(pts, axis=1))
    return Cloud(pts, colors)


def labelled_cloud(
    points: np.ndarray, labels: np.ndarray, valid: np.ndarray, offset: float
) -> Cloud:
    """The valid points of a grid, coloured by their label (``-1`` grey)."""
    pts = np.asarray(points).reshape(-1, 3)
    lab = np.asarray(labels).ravel()
    ok = np.asarray(valid).ravel() & np.isfinite(pts).all(axis=1)
    return Cloud(pts[ok].astype(np.float32), palette(lab[ok], offset))


def plane_surfaces(
    points: np.ndarray, labels: np.ndarray, n_planes: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """A triangle mesh over each plane's inliers on the grid (for picking and shading).

    Each grid cell contributes its two triangles wherever their three corners belong to the
    same plane, so the surface follows what the sensor saw (holes, the door's outline) and a
    door behind a wall opening can be clicked through it.

    Parameters
    ----------
    points : (h, w, 3) float, metres, aligned frame.
    labels : (h, w) int plane id, -1 for none.
    n_planes : number of planes (ids 0..n_planes-1).

    Returns
    -------
    list of ``(vertices (V, 3) float32, faces (F, 3) uint32)``, one per plane (maybe empty).
    """
    h, w = labels.shape
    lab = np.where(np.isfinite(points).all(axis=-1), labels, -1)
    idx = np.arange(h * w).reshape(h, w)
    a, b, c, d = lab[:-1, :-1], lab[:-1, 1:], lab[1:, :-1], lab[1:, 1:]
    ia, ib, ic, id_ = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    t1 = (a >= 0) & (a == b) & (a == c)
    t2 = (d >= 0) & (d == b) & (d == c)
    tris = np.concatenate(
        [np.stack([ia[t1], ic[t1], ib[t1]], axis=1), np.stack([ib[t2], ic[t2], id_[t2]], axis=1)]
    )
    owner = np.concatenate([a[t1], d[t2]])
    order = np.argsort(owner, kind="stable")
    tris, owner = tris[order], owner[order]
    bounds = np.searchsorted(owner, np.arange(n_planes + 1))
    flat = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    out = []
    for pid in range(n_planes):
        f = tris[bounds[pid] : bounds[pid + 1]]
        used, inverse = np.unique(f, return_inverse=True)
        out.append((flat[used], inverse.reshape(-1, 3).astype(np.uint32)))
    return out


def box_surface(extent: Extent, min_thickness: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """A closed box mesh of an extent (thickened to ``min_thickness`` metres) for picking."""
    size = np.maximum(np.asarray(extent.size, float), [0.0, 0.0, min_thickness])
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    corners = extent.center + (signs * size / 2) @ np.asarray(extent.axes).T
    return corners.astype(np.float32), _BOX_FACES.copy()


def box_edges(extents: tuple[Extent, ...]) -> np.ndarray:
    """(12 N, 2, 3) float32 edge segments of the boxes."""
    if not extents:
        return np.zeros((0, 2, 3), np.float32)
    corners = np.stack([e.corners() for e in extents])  # (N, 8, 3)
    return corners[:, _BOX_EDGES].reshape(-1, 2, 3).astype(np.float32)


def front_outline(extents: tuple[Extent, ...], lift: float = 2 * SURFACE_LIFT_M) -> np.ndarray:
    """(4 N, 2, 3) float32 outline of each box's sensor-facing side, ``lift`` metres in front."""
    out = []
    for e in extents:
        axes = np.asarray(e.axes, dtype=np.float64)
        center = np.asarray(e.center, dtype=np.float64)
        half = np.asarray(e.size, dtype=np.float64) / 2
        towards = axes[:, 2] if axes[:, 2] @ center < 0 else -axes[:, 2]  # the sensor is the origin
        c = center + towards * (half[2] + lift)
        u, v = axes[:, 0] * half[0], axes[:, 1] * half[1]
        corners = [c - u - v, c + u - v, c + u + v, c - u + v]
        out += [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    return np.asarray(out, dtype=np.float32).reshape(-1, 2, 3)


def box_label(plane_id: int, role: str, extent: Extent) -> str:
    """``P5 door 0.95×1.94``: id, role and measured width × height (metres)."""
    return f"P{plane_id} {role} {extent.width:.2f}×{extent.height:.2f}"


def rotation_wxyz(axes: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a box's axes (columns), made right-handed if needed."""
    r = np.array(axes, dtype=np.float64)
    if np.linalg.det(r) < 0:
        r[:, 2] = -r[:, 2]
    return vtf.SO3.from_matrix(r).wxyz


def verdict_text(result: PipelineResult, scan_label: str) -> str:
    """One line for the scene: scan, verdict and the door's measured size."""
    d = result.decision
    if d.closed_door:
        door = d.doors[0]
        size = door.size_text(brief=True, times="×")
        return f"{scan_label}: CLOSED DOOR (plane {door.plane_id}, {size})"
    return f"{scan_label}: no closed door"


CLOUD_DEPS: dict[str, tuple[str, ...]] = {
    "raw": ("scan",),
    "aligned": ("scan", "align"),
    "normals": ("normals",),
    "segments": ("normals", "segment"),
    "planes": ("normals", "planes"),
}
"""Point layer -> the stage results it is drawn from."""


def cloud_of(name: str, result: PipelineResult) -> Cloud:
    """The points and colours of point layer ``name`` (a key of :data:`CLOUD_DEPS`)."""
    nr = result.normals
    if name == "raw":
        return display_cloud(result.scan.points, result.scan.rgb)
    if name == "aligned":
        return display_cloud(result.align.points, result.scan.rgb)
    if name == "normals":
        pts = nr.points.reshape(-1, 3)
        ok = nr.valid.ravel() & np.isfinite(pts).all(axis=1)
        return Cloud(pts[ok].astype(np.float32), normal_colors(nr.normals.reshape(-1, 3)[ok]))
    if name == "segments":
        return labelled_cloud(nr.points, result.segments.labels, nr.valid, 0.0)
    if name == "planes":
        lab = result.planes.labels
        return labelled_cloud(nr.points, lab, nr.valid & (lab >= 0), 0.37)
    raise KeyError(name)


def _same_objects(a: tuple[Any, ...] | None, b: tuple[Any, ...]) -> bool:
    return a is not None and len(a) == len(b) and all(x is y for x, y in zip(a, b, strict=True))


# --------------------------------------------------------------------------------------------
# scene nodes


class SceneLayers:
    """Owns the scene nodes of every layer and updates them in place.

    Parameters
    ----------
    scene : ``server.scene`` (server-level, so every browser sees the same scene).
    on_pick : called with a plane id when someone clicks that plane's surface.
    """

    def __init__(self, scene: viser.SceneApi, on_pick: Callable[[int], None]) -> None:
        self._scene = scene
        self._on_pick = on_pick
        self._lock = threading.RLock()
        self.visible = dict(DEFAULT_VISIBLE)
        self.show_labels = True
        self.frames = {
            name: scene.add_frame(f"/layers/{name}", show_axes=False, visible=self.visible[name])
            for name in LAYERS
        }
        self._labels_frame = scene.add_frame("/layers/boxes/labels", show_axes=False)
        self._clouds: dict[str, viser.PointCloudHandle] = {}
        self._edges: viser.LineSegmentsHandle | None = None
        self._door_edges: viser.LineSegmentsHandle | None = None
        self._selected: viser.LineSegmentsHandle | None = None
        self._surfaces: list[viser.MeshHandle] = []
        self._labels: list[viser.LabelHandle] = []
        self._surface_plane: list[int] = []
        self._verdict: viser.LabelHandle | None = None
        self._shown: dict[str, Any] = {}
        self._built: dict[str, tuple[Any, ...]] = {}
        self._pending: dict[str, tuple[tuple[Any, ...], PipelineResult]] = {}
        self._extents: tuple[Extent, ...] = ()

    # ---------------------------------------------------------------- planning (no viser)

    def _same(self, name: str, obj: Any) -> bool:
        return self._shown.get(name) is obj

    def plan(self, result: PipelineResult, scan_label: str) -> LayerPlan:
        """Arrays for every layer whose stage result is not the one on screen.

        Pure computation (reads only what was last committed), so it runs on the worker
        thread outside ``server.atomic()``.
        """
        stages = {
            "scan": result.scan,
            "align": result.align,
            "normals": result.normals,
            "segment": result.segments,
            "planes": result.planes,
            "extents": result.extents,
        }
        clouds: dict[str, Cloud] = {}
        pending: dict[str, tuple[tuple[Any, ...], PipelineResult]] = {}
        with self._lock:
            built, visible = dict(self._built), dict(self.visible)
        for name, deps in CLOUD_DEPS.items():
            sources = tuple(stages[d] for d in deps)
            if _same_objects(built.get(name), sources):
                continue
            if visible[name]:
                clouds[name] = cloud_of(name, result)
            else:  # built when someone shows the layer: hidden layers cost nothing per run
                pending[name] = (sources, result)
        nr = result.normals
        geometry_changed = not (
            self._same("normals", nr)
            and self._same("planes", result.planes)
            and self._same("extents", result.extents)
        )
        boxes = self._plan_boxes(result, geometry_changed)
        camera = None
        verdict_at = self._shown.get("verdict_at", np.array([3.0, 0.0, 1.5]))
        if not self._same("scan", result.scan) or not self._same("align", result.align):
            aligned = clouds.get("aligned") or display_cloud(result.align.points, None)
            camera = _camera_for(aligned)
            top = float(np.percentile(aligned.points[:, 2], 98)) if len(aligned.points) else 1.0
            verdict_at = np.array([camera[1][0], 0.0, top + 0.25])
        return LayerPlan(
            clouds=clouds,
            boxes=boxes,
            verdict_text=verdict_text(result, scan_label),
            verdict_position=verdict_at,
            camera=camera,
            stages={**stages, "verdict_at": verdict_at},
            pending=pending,
        )

    def _plan_boxes(self, result: PipelineResult, geometry_changed: bool) -> Boxes:
        planes = result.planes.planes
        ext = {e.plane_id: e for e in result.extents.extents}
        roles = result.decision.roles
        if geometry_changed:
            nr = result.normals
            if nr.organized and result.planes.labels.ndim == 2:
                k = SURFACE_STEP
                meshed = plane_surfaces(
                    nr.points[::k, ::k], result.planes.labels[::k, ::k], len(planes)
                )
                surfaces = [
                    mesh if len(mesh[1]) else box_surface(ext[p.id])
                    for p, mesh in zip(planes, meshed, strict=True)
                ]
            else:
                surfaces = [box_surface(ext[p.id]) for p in planes]
        else:  # reuse what is on screen: only colours and label texts change
            surfaces = [(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32))] * len(planes)
        items = []
        for p, (verts, faces) in zip(planes, surfaces, strict=True):
            if geometry_changed and len(verts):
                verts = (verts + SURFACE_LIFT_M * np.asarray(p.normal, np.float32)).astype(
                    np.float32
                )
            e = ext[p.id]
            role = roles.get(p.id, "rejected")
            top = e.center + e.axes[:, 1] * e.size[1] / 2
            items.append(PlaneBox(p.id, role, verts, faces, box_label(p.id, role, e), top))
        extents = tuple(ext[p.id] for p in planes)
        edges = box_edges(extents)
        colors = np.array([ROLE_COLORS[i.role] for i in items], np.uint8).reshape(-1, 3)
        edge_colors = np.repeat(colors, 24, axis=0).reshape(-1, 2, 3)
        return Boxes(tuple(items), edges, edge_colors, geometry_changed, extents)

    # ---------------------------------------------------------------- committing (viser)

    def commit(self, plan: LayerPlan) -> None:
        """Assign a plan to the scene nodes; call inside ``server.atomic()``."""
        with self._lock:
            for name, cloud in plan.clouds.items():
                self._set_cloud(name, cloud)
                self._built[name] = tuple(plan.stages[d] for d in CLOUD_DEPS[name])
                self._pending.pop(name, None)
            for name, (sources, result) in plan.pending.items():
                self._pending[name] = (sources, result)
                if self.visible[name]:  # shown between planning and now
                    self._build_pending(name)
            self._set_boxes(plan.boxes)
            if self._verdict is None:
                self._verdict = self._scene.add_label(
                    "/verdict",
                    plan.verdict_text,
                    position=plan.verdict_position,
                    font_screen_scale=1.1,
                    anchor="bottom-center",
                )
            else:
                self._verdict.text = plan.verdict_text
                self._verdict.position = plan.verdict_position
            self._shown = dict(plan.stages)
            self._extents = plan.boxes.extents

    def _set_cloud(self, name: str, cloud: Cloud) -> None:
        pts = cloud.points if len(cloud.points) else np.zeros((1, 3), np.float32)
        cols = cloud.colors if len(cloud.points) else np.zeros((1, 3), np.uint8)
        handle = self._clouds.get(name)
        if handle is not None:
            # both arrays in one atomic block (the caller's), so sizes never disagree on screen
            handle.points = pts
            handle.colors = cols
            return
        self._clouds[name] = self._scene.add_point_cloud(
            f"/layers/{name}/points",
            points=pts,
            colors=cols,
            point_size=0.016,
            point_shape="square",
            precision="float16",
            point_shading="flat",
        )

    def _set_boxes(self, boxes: Boxes) -> None:
        edges = boxes.edges if len(boxes.edges) else np.zeros((1, 2, 3), np.float32)
        ecol = boxes.edge_colors if len(boxes.edges) else np.zeros((1, 2, 3), np.uint8)
        if self._edges is None:
            self._edges = self._scene.add_line_segments(
                "/layers/boxes/edges", points=edges, colors=ecol, thickness=0.012
            )
        else:
            if boxes.geometry_changed:
                self._edges.points = edges
            self._edges.colors = ecol
        doors = tuple(
            e for e, item in zip(boxes.extents, boxes.planes, strict=True) if item.role == "door"
        )
        door_edges = front_outline(doors) if doors else np.zeros((1, 2, 3), np.float32)
        if self._door_edges is None:
            self._door_edges = self._scene.add_line_segments(
                "/layers/boxes/door_edges",
                points=door_edges,
                colors=ROLE_COLORS["door"],
                thickness=0.035,
            )
        else:
            self._door_edges.points = door_edges
        self._door_edges.visible = bool(doors)
        n = len(boxes.planes)
        while len(self._surfaces) < n:
            self._add_surface(len(self._surfaces))
        for i, item in enumerate(boxes.planes):
            surf, label = self._surfaces[i], self._labels[i]
            if boxes.geometry_changed:
                verts = item.vertices if len(item.faces) else np.zeros((3, 3), np.float32)
                faces = item.faces if len(item.faces) else np.array([[0, 1, 2]], np.uint32)
                surf.vertices = verts
                surf.faces = faces
                label.position = item.label_position
            surf.color = ROLE_COLORS[item.role]
            surf.opacity = ROLE_OPACITY[item.role]
            surf.visible = True
            label.text = item.label
            label.visible = True
            self._surface_plane[i] = item.plane_id
        for i in range(n, len(self._surfaces)):
            self._surfaces[i].visible = False
            self._labels[i].visible = False
            self._surface_plane[i] = -1
        if boxes.geometry_changed and self._selected is not None:
            self._selected.visible = False

    def _add_surface(self, i: int) -> None:
        surf = self._scene.add_mesh_simple(
            f"/layers/boxes/surfaces/s{i:03d}",
            vertices=np.zeros((3, 3), np.float32),
            faces=np.array([[0, 1, 2]], np.uint32),
            color=ROLE_COLORS["rejected"],
            opacity=ROLE_OPACITY["rejected"],
            side="double",
            material="toon3",
            cast_shadow=False,
            receive_shadow=False,
        )
        surf.on_click(functools.partial(self._clicked, i))
        self._surfaces.append(surf)
        self._labels.append(
            self._scene.add_label(
                f"/layers/boxes/labels/l{i:03d}", "", font_screen_scale=0.7, anchor="bottom-center"
            )
        )
        self._surface_plane.append(-1)

    def _clicked(self, index: int, event: Any = None) -> None:
        with self._lock:
            pid = self._surface_plane[index] if index < len(self._surface_plane) else -1
        if pid >= 0:
            self._on_pick(pid)

    # ---------------------------------------------------------------- GUI-driven changes

    def set_visible(self, name: str, visible: bool) -> None:
        """Show or hide one layer (``name`` in :data:`LAYERS`, or ``"labels"``)."""
        with self._lock:
            if name == "labels":
                self.show_labels = visible
                self._labels_frame.visible = visible
                return
            self.visible[name] = visible
            if visible and name in self._pending:
                self._build_pending(name)
            self.frames[name].visible = visible

    def _build_pending(self, name: str) -> None:
        sources, result = self._pending.pop(name)
        self._set_cloud(name, cloud_of(name, result))
        self._built[name] = sources

    def select(self, plane_id: int | None) -> None:
        """Outline one plane's box in yellow (None clears)."""
        with self._lock:
            seg = None
            if plane_id is not None:
                ext = next((e for e in self._extents if e.plane_id == plane_id), None)
                seg = None if ext is None else box_edges((ext,))
            if seg is None:
                if self._selected is not None:
                    self._selected.visible = False
                return
            if self._selected is None:
                self._selected = self._scene.add_line_segments(
                    "/layers/boxes/selected", points=seg, colors=SELECTED_COLOR, thickness=0.03
                )
            else:
                self._selected.points = seg
                self._selected.visible = True

    def surface_vertices(self, plane_id: int) -> np.ndarray:
        """(V, 3) float32 vertices of the clickable surface now shown for ``plane_id``."""
        with self._lock:
            for i, pid in enumerate(self._surface_plane):
                if pid == plane_id:
                    return np.array(self._surfaces[i].vertices, dtype=np.float32)
        return np.zeros((0, 3), np.float32)

    def node_names(self) -> list[str]:
        """Names of the layer nodes that exist (for tests and the status panel)."""
        return [f"/layers/{n}" for n in LAYERS] + [f"/layers/{n}/points" for n in self._clouds]

    def point_counts(self) -> dict[str, int]:
        """Points drawn per point layer."""
        with self._lock:
            return {n: len(h.points) for n, h in self._clouds.items()}


_FRAME_MARGIN = 1.1  # camera distance per metre of the scan's extent (a view about 50° tall)


def _camera_for(cloud: Cloud) -> tuple[np.ndarray, np.ndarray]:
    """A viewpoint behind and above the sensor looking at the middle of the scan."""
    if len(cloud.points) == 0:
        return np.array([-2.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    pts = cloud.points.astype(np.float64)
    look = np.median(pts, axis=0)
    # aim a little right of the middle: the control panel covers the right of the view
    look[1] -= 0.12 * max(look[0], 1.0)
    position = np.array([-0.4, 0.0, 0.3 + 0.3 * look[2]])
    # back away along the line of view until the scan's height (and most of its width: the
    # panel covers the right of the view) fits: a near wall 3 m tall filled the view
    lo, hi = np.percentile(pts, [2, 98], axis=0)
    need = _FRAME_MARGIN * max(float(hi[2] - lo[2]), 0.6 * float(hi[1] - lo[1]))
    view = look - position
    dist = float(np.linalg.norm(view))
    if dist > 1e-6 and dist < need:
        position = look - view * (need / dist)
    return position, look
