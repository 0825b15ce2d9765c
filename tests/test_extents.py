"""Tests of rbcdd.extents and its rbcdd.clipping: box sizes, the heading error the method's AABB
suffers, which sides are clipped and by what."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import Rect, heading_towards, render, robot_at, wall_with_door
from scipy.spatial import ConvexHull, QhullError

from rbcdd.clipping import (
    _dot3,
    _edge_flags,
    _nanmedian,
    _neighbour_flags_kernel,
    _norm3,
)
from rbcdd.extents import (
    _band_seen_through,
    _core_kernel,
    _core_points,
    _cross,
    _edge_lines_kernel,
    _fill,
    _fill_kernel,
    _min_area_kernel,
    box_of,
    hull_candidates,
    min_area_rect,
    plane_frame,
)
from rbcdd.io import make_scan
from rbcdd.normals import NormalsResult
from rbcdd.params import Params
from rbcdd.pipeline import detect
from rbcdd.planes import Plane


def _rect_points(
    width: float, height: float, yaw_deg: float, n: int = 4000
) -> tuple[np.ndarray, Plane]:
    rng = np.random.default_rng(0)
    a = math.radians(yaw_deg)
    u = np.array([-math.sin(a), math.cos(a), 0.0])  # in-plane horizontal
    normal = np.array([-math.cos(a), -math.sin(a), 0.0])
    ab = rng.uniform([-width / 2, -height / 2], [width / 2, height / 2], size=(n, 2))
    centre = np.array([3.0, 0.2, 0.1])
    pts = centre + ab[:, :1] * u + ab[:, 1:] * np.array([0.0, 0.0, 1.0])
    plane = Plane(0, 0, normal, float(-normal @ centre), centre, n, 0.0, 0.01)
    return pts, plane


@pytest.mark.parametrize("method", ["aabb", "obb", "hull_rect"])
def test_a_well_aligned_door_measures_its_size(method: str) -> None:
    pts, plane = _rect_points(0.9, 2.0, 0.0)
    _, axes, size = box_of(pts, plane, method)
    # the principal axes of a sampled rectangle wobble by a fraction of a degree
    tol = 0.04 if method == "obb" else 0.01
    assert size[0] == pytest.approx(0.9, abs=tol)
    assert size[1] == pytest.approx(2.0, abs=tol)
    assert size[2] < 0.01
    assert axes[1, 0] > 0.99 and axes[2, 1] > 0.99  # width along +y, height along +z


def test_a_heading_error_thickens_the_aabb_but_not_the_hull_rectangle() -> None:
    # the paper's Figure 7: a wall rotated 5° off the y-z plane
    pts, plane = _rect_points(0.9, 2.0, 5.0)
    _, _, aabb = box_of(pts, plane, "aabb")
    _, _, rect = box_of(pts, plane, "hull_rect")
    assert aabb[2] == pytest.approx(0.9 * math.sin(math.radians(5.0)), abs=0.005)
    assert rect[2] < 1e-6
    assert rect[0] == pytest.approx(0.9, abs=0.01) and rect[1] == pytest.approx(2.0, abs=0.01)


def test_min_area_rect_finds_a_rotated_rectangle() -> None:
    rng = np.random.default_rng(2)
    xy = rng.uniform([-1.0, -0.25], [1.0, 0.25], size=(500, 2))
    c, s = math.cos(0.3), math.sin(0.3)
    angle, hull = min_area_rect(xy @ np.array([[c, s], [-s, c]]))
    assert abs(angle - 0.3) < 0.02 or abs(angle - 0.3 + math.pi / 2) < 0.02
    assert len(hull) >= 4


def test_plane_frame_is_right_handed_and_horizontal() -> None:
    u, v = plane_frame(np.array([-1.0, 0.0, 0.0]))
    np.testing.assert_allclose(u, [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v, [0.0, 0.0, 1.0], atol=1e-12)
    u, v = plane_frame(np.array([0.0, 0.0, 1.0]))  # a floor
    assert abs(u @ v) < 1e-12


def _door(distance: float, angle: float = 90.0) -> tuple[object, int]:
    xy = robot_at(distance, angle)
    psi = heading_towards(xy)
    res = detect(
        make_scan(
            render(wall_with_door(), xy, psi, noise_m=0.003), heading_deg=psi, heading_source="cli"
        )
    )
    assert res.decision.closed_door
    return res, res.decision.doors[0].plane_id


def test_the_image_border_clips_a_close_door_top_and_bottom() -> None:
    res, pid = _door(1.6)
    e = res.extents.extents[pid]  # type: ignore[attr-defined]
    assert e.clipped["top"] and e.clip_reason["top"] == "border"
    assert e.clipped["bottom"] and e.clip_reason["bottom"] == "border"
    # the sides are seen whole (jambs seen nearly edge-on may still flag them as occluded)
    assert e.width == pytest.approx(0.9, abs=0.04)
    assert "border" not in (e.clip_reason["left"], e.clip_reason["right"])


def test_a_door_fully_in_view_is_not_cut_by_the_border() -> None:
    res, pid = _door(3.0)
    e = res.extents.extents[pid]  # type: ignore[attr-defined]
    # seen from below, the head jamb hides a strip at the top: occluded, never the border
    assert e.clip_reason["top"] in ("", "occluded")
    assert not e.clipped["bottom"]
    assert e.height == pytest.approx(2.0, abs=0.06)
    assert e.fill > 0.9


def test_an_oblique_view_has_the_near_side_occluded_by_the_jamb() -> None:
    res, pid = _door(2.5, 50.0)
    e = res.extents.extents[pid]  # type: ignore[attr-defined]
    # the robot stands on the +y (left) side: the left jamb hides a strip of the leaf
    assert e.clipped["left"] and e.clip_reason["left"] == "occluded"
    assert e.width < 0.9


def _shadowed_leaf(shadow_m: float) -> object:
    """The extents of the leaf in the oblique view of the jamb test, with a projector's
    shadow: no return on the strip of leaf, ``shadow_m`` wide, beside the edge of the jamb that
    occludes it."""
    xy = robot_at(2.5, 50.0)
    psi = heading_towards(xy)
    pts = render(wall_with_door(), xy, psi, noise_m=0.003)
    exact = render(wall_with_door(), xy, psi).astype(np.float64)  # the same rays, no noise
    c, s = math.cos(math.radians(psi)), math.sin(math.radians(psi))
    world = exact @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T + [*xy, 1.0]
    with np.errstate(invalid="ignore"):
        leaf = (np.abs(world[..., 0] - 0.1) < 1e-4) & (np.abs(world[..., 1]) <= 0.45)
    edge = np.nanmax(np.where(leaf, world[..., 1], np.nan))  # the robot is on the +y side
    pts[leaf & (world[..., 1] > edge - shadow_m)] = np.nan
    res = detect(make_scan(pts, heading_deg=psi, heading_source="cli"))
    # the leaf: the farthest plane facing the robot (the wall face is 0.1 m nearer)
    facing = [p for p in res.planes.planes if abs(p.normal[0]) > 0.99 and p.n_points > 300]
    leaf_plane = max(facing, key=lambda p: p.offset)
    return res.extents.extents[leaf_plane.id]


def test_a_shadow_beside_the_jamb_is_still_an_occluded_edge(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from rbcdd import clipping

    e = _shadowed_leaf(0.03)
    assert e.clipped["left"] and e.clip_reason["left"] == "occluded"  # type: ignore[attr-defined]
    # the occluder is the jamb's edge on the wall face, a frame's depth (0.1 m) in front
    assert e.occluder_depth["left"] == pytest.approx(0.1, abs=0.03)  # type: ignore[attr-defined]
    # without looking across the shadow the same edge reads as missing data
    monkeypatch.setattr(clipping, "_SHADOW_PX", 0)
    e = _shadowed_leaf(0.03)
    assert e.clip_reason["left"] == "missing"  # type: ignore[attr-defined]


def _shadow_row(occluder_x: float, gap_px: int) -> float | None:
    """One image row: an occluder face at ``occluder_x`` on the first 10 pixels, then
    ``gap_px`` pixels with no return, then a leaf at x = 3 m: how far in front of the leaf
    the occluder across the gap stands, or None when its edge is not taken as occluded."""
    from rbcdd.clipping import _shadow_occluders

    angle = 3.0 / 525.0  # one decimated pixel of the Kinect
    w = 10 + gap_px + 10
    rays = np.stack([np.ones(w), (np.arange(w) - w / 2) * angle, np.zeros(w)], axis=1)
    x = np.where(np.arange(w) < 10, occluder_x, 3.0)
    pts = (rays * (x / rays[:, 0])[:, None])[None].astype(np.float32)
    valid = np.ones((1, w), bool)
    valid[0, 10 : 10 + gap_px] = False
    pts[~valid] = np.nan
    first = 10 + gap_px
    shadow, depth = _shadow_occluders(
        pts, valid, np.array([0]), np.array([first]), np.array([[-1.0, 0.0, 0.0]]),
        np.array([3.0]), np.array([0.01]), np.array([True]), angle,
    )  # fmt: skip
    return float(depth[0]) if shadow[0] else None


def test_a_near_occluders_wider_shadow_is_still_an_occluded_edge() -> None:
    # an occluder 1.5 m away before a leaf at 3 m: the projector, 7.5 cm beside the camera,
    # leaves 0.075 (1/1.5 - 1/3) rad = 4.4 decimated pixels of the leaf unlit
    assert _shadow_row(1.5, 2) == pytest.approx(1.5, abs=1e-3)
    assert _shadow_row(1.5, 5) == pytest.approx(1.5, abs=1e-3)
    assert _shadow_row(1.5, 9) is None  # wider than any shadow it casts: missing data
    # an occluder just in front of the leaf casts a shadow under a pixel: only the fixed
    # allowance for dropouts beside the edge holds
    assert _shadow_row(2.8, 3) == pytest.approx(0.2, abs=1e-3)
    assert _shadow_row(2.8, 5) is None


def test_every_method_gives_a_box_per_plane() -> None:
    pts = render(wall_with_door(), robot_at(2.5, 90.0), 0.0)
    for method in ("aabb", "obb", "hull_rect"):
        res = detect(
            make_scan(pts, heading_deg=0.0, heading_source="cli"),
            Params().replace("extents.method", method),
        )
        assert len(res.extents.extents) == len(res.planes.planes)
        assert res.extents.method == method
        assert res.decision.closed_door


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(3, 400))
def test_hull_candidates_keep_every_hull_vertex(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    xy = rng.normal(size=(n, 2)) * rng.uniform(0.1, 3.0, 2)
    if n > 20:
        xy[: n // 4] = np.round(xy[: n // 4], 1)  # ties and collinear points
    keep = hull_candidates(xy)
    try:
        vertices = ConvexHull(xy).vertices
    except QhullError:
        return
    assert keep[vertices].all()


def test_hull_candidates_drop_a_dense_grids_interior() -> None:
    gx, gy = np.meshgrid(np.arange(30.0), np.arange(20.0))
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    keep = hull_candidates(xy)
    on_edge = (xy[:, 0] % 29 == 0) | (xy[:, 1] % 19 == 0)
    np.testing.assert_array_equal(keep, on_edge)  # the octagon is the rectangle itself
    angle, hull = min_area_rect(xy)
    assert angle == 0.0 and len(hull) == 4


def test_fill_of_a_full_face_a_cut_face_and_a_sparse_one() -> None:
    g = np.stack(np.meshgrid(np.linspace(0, 0.9, 46), np.linspace(0, 2.0, 101)), -1).reshape(-1, 2)
    face = np.column_stack([np.full(len(g), 2.0), g[:, 0] - 0.45, g[:, 1] - 1.0])
    plane = Plane(0, 0, np.array([-1.0, 0.0, 0.0]), 2.0, np.array([2.0, 0.0, 0.0]), 1, 0.0, 0.01)
    box = box_of(face, plane, "hull_rect")
    assert _fill(face, *box, None) == 1.0
    cut = face[np.abs(face[:, 2]) > 0.3]  # a band 0.6 m high with no points, across the width
    cut_box = box_of(cut, plane, "hull_rect")
    assert _fill(cut, *cut_box, None) == 0.0
    # with the rays to judge by: a cut only where the sensor saw through the band
    bands = []

    def through(band: tuple[float, float], expected: float) -> bool:
        bands.append((band, expected))
        return True

    assert _fill(cut, *cut_box, None, through) == 0.0
    (lo, hi), expected = bands[0]
    # the empty band 0.7-1.3 m up, to a cell
    assert lo == pytest.approx(0.7, abs=0.1) and hi == pytest.approx(1.3, abs=0.1)
    assert expected > 0
    hidden = _fill(cut, *cut_box, None, lambda band, expected: False)
    assert hidden == pytest.approx(0.7, abs=0.03)  # 1.4 m of the 2 m are covered
    left = face[face[:, 1] < -0.2]  # a quarter of the width, spread over the whole box
    both = np.vstack([left, face[face[:, 1] > 0.44]])
    fill = _fill(both, *box_of(both, plane, "hull_rect"), 0.02 / 2.0)
    assert 0.2 < fill < 0.4


def test_fill_is_not_cut_by_the_sparse_rows_of_a_slanted_end() -> None:
    # an oblique leaf cut by the image border: the border crosses it on a slant, so the rows at
    # its end hold only a few cells, and noise makes their shares rise unevenly (here 3 of 18
    # cells, then 1, then full rows); face coordinates in cells, one point per occupied cell
    rows = [range(15, 18), range(17, 18)] + [range(18)] * 38
    ab = np.array([(c + 0.5, r + 0.5) for r, cols in enumerate(rows) for c in cols])
    assert _fill_kernel(ab, 1.0, 18, 40) == (len(ab) / (18 * 40), -1, -1)
    # an empty row between two full ones is still a gap across the surface
    cut = ab[ab[:, 1] != 20.5]
    assert _fill_kernel(cut, 1.0, 18, 40) == (len(cut) / (18 * 40), 20, 20)


def _boundary_of(labels: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels with an 8-neighbour outside the image or of another label."""
    h, w = labels.shape
    padded = np.full((h + 2, w + 2), np.iinfo(labels.dtype).min, dtype=labels.dtype)
    padded[1:-1, 1:-1] = labels
    out = np.zeros((h, w), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            out |= padded[1 + dr : h + 1 + dr, 1 + dc : w + 1 + dc] != labels
    return out


def test_boundary_marks_pixels_beside_another_label_or_the_border() -> None:
    labels = np.full((5, 6), 1, dtype=np.int32)
    labels[2, 3] = -1
    want = np.ones((5, 6), dtype=bool)
    want[1:4, 1:5] = False
    want[1:4, 2:5] = True  # the hole's 8 neighbours
    want[1:4, 1] = False
    rows, cols, boundary, *_ = _neighbour_flags_kernel(
        labels, np.ones((5, 6, 3), dtype=np.float32), np.ones((5, 6), dtype=bool),
        np.array([[-1.0, 0.0, 0.0]] * 2), np.ones(2), np.full(2, 0.02), 0.004, 4.0,
    )  # fmt: skip
    assert len(rows) == 29  # every labelled pixel, row-major
    np.testing.assert_array_equal(
        np.ravel_multi_index((rows, cols), (5, 6)), np.flatnonzero(labels >= 0)
    )
    np.testing.assert_array_equal(boundary, want[rows, cols])
    np.testing.assert_array_equal(_boundary_of(labels)[rows, cols], want[rows, cols])


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_the_kernels_sums_are_numpys_to_the_bit(seed: int) -> None:
    # the compiled edge flags and clipping must give what numpy gave, bit for bit
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(64, 3)) * rng.uniform(0.01, 10.0, size=(64, 1))
    n = rng.normal(size=(64, 3))
    norm = [_norm3(*v) for v in q]
    np.testing.assert_array_equal(norm, np.linalg.norm(q, axis=1))
    np.testing.assert_array_equal(
        [_dot3(*a, *b) for a, b in zip(q, n, strict=True)], np.einsum("ij,ij->i", q, n)
    )
    np.testing.assert_array_equal([_dot3(*a, *a) for a in q], np.einsum("ij,ij->i", q, q))
    x = np.round(q[: int(rng.integers(1, 64)), 0], 1)  # ties
    x[rng.uniform(size=len(x)) < 0.2] = np.nan
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all NaN
        want = np.nanmedian(x)
    np.testing.assert_array_equal(_nanmedian(x), want)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(3, 40))
def test_min_area_kernel_is_numpys_argmin(seed: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    hull = rng.normal(size=(k, 2)) * rng.uniform(0.1, 3.0, 2)
    angles = np.sort(rng.uniform(0.0, np.pi / 2, int(rng.integers(1, k + 1))))
    c, s = np.cos(angles), np.sin(angles)
    xr = hull[:, 0][None] * c[:, None] + hull[:, 1][None] * s[:, None]
    yr = -hull[:, 0][None] * s[:, None] + hull[:, 1][None] * c[:, None]
    assert _min_area_kernel(hull, c, s) == int(np.argmin(np.ptp(xr, axis=1) * np.ptp(yr, axis=1)))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_cross_is_numpys_cross(seed: int) -> None:
    a, b = np.random.default_rng(seed).normal(size=(2, 3))
    np.testing.assert_array_equal(_cross(a, b), np.cross(a, b))


def test_edge_flags_are_only_on_the_planes_boundaries() -> None:
    res, _ = _door(1.6, 60.0)
    rows, cols, boundary, border, missing, occluded, depth = _edge_flags(
        res.normals,  # type: ignore[attr-defined]
        res.planes,  # type: ignore[attr-defined]
    )
    on = _boundary_of(res.planes.labels)[rows, cols]  # type: ignore[attr-defined]
    np.testing.assert_array_equal(boundary, on)
    assert not (border | missing | occluded)[~on].any() and np.isnan(depth[~on]).all()
    assert border.any() and occluded.any() and np.isfinite(depth[occluded]).all()


def _slot_view(behind: bool, board: bool) -> NormalsResult:
    """A wall (x = 0, 2 m ahead of a sensor 1 m up) with a slot 0.9-1.1 m up across it,
    optionally a back wall 2 m behind the slot and a board 0.3 m in front of it."""
    rects = [
        Rect(0, 0.0, (-3.0, 0.0), (3.0, 0.9)),
        Rect(0, 0.0, (-3.0, 1.1), (3.0, 2.6)),
    ]
    if behind:
        rects.append(Rect(0, 2.0, (-3.0, 0.0), (3.0, 2.6)))
    if board:
        rects.append(Rect(0, -0.3, (-0.8, 0.85), (0.8, 1.15)))
    pts = render(rects, (-2.0, 0.0), 0.0)[::3, ::3]
    valid = np.isfinite(pts).all(axis=-1)
    return NormalsResult(pts, pts, np.zeros(valid.shape, np.float32), valid, 3, "grid")


@pytest.mark.parametrize(
    ("behind", "board", "want"),
    [(True, False, True), (True, True, False), (False, False, False)],
)
def test_a_band_is_seen_through_only_when_returns_come_from_behind_it(
    behind: bool, board: bool, want: bool
) -> None:
    normals = _slot_view(behind, board)
    plane = Plane(0, 0, np.array([-1.0, 0.0, 0.0]), 2.0, np.zeros(3), 1, 0.002, 0.01)
    axes = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    center, size = np.array([2.0, 0.0, 0.0]), np.array([0.9, 2.0, 0.0])
    expected = 0.9 * 0.2 / (2.0 * 3 / 525.0) ** 2  # the slot's returns at this spacing
    got = _band_seen_through(normals, plane, center, axes, size, (0.9, 1.1), expected)
    assert got is want


def _far_grid(d: np.ndarray) -> np.ndarray:
    """Points (h, w, 3) of a surface facing the sensor 5 m away on a 2.8 cm grid, each ``d``
    (h, w; m) in front of it."""
    h, w = d.shape
    cols = np.broadcast_to(np.arange(w), (h, w))
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    return np.stack([5.0 - d, 1.5 - 0.028 * cols, 0.028 * rows], -1)


def test_a_far_leafs_core_leaves_out_the_wall_strips_its_inlier_distance_took() -> None:
    # a leaf 32 columns wide 5 m away under 4 cm of noise, with 7 columns of the wall 6.5 cm in
    # front of it on either side inside its 11 cm inlier distance, as a far plane takes them;
    # one stray pixel of the wall further out is the plane's too
    h, w = 70, 60
    rng = np.random.default_rng(11)
    offsets = np.where((np.arange(w) >= 14) & (np.arange(w) < 46), 0.0, 0.065)
    d = offsets[None, :] + rng.normal(0.0, 0.04, (h, w))
    pts = _far_grid(d)
    labels = np.full((h, w), -1)
    labels[:, 7:53] = 0
    labels[30, 3] = 0
    plane = Plane(0, 0, np.array([-1.0, 0.0, 0.0]), 5.0, np.array([5.0, 0.8, 1.0]), 0, 0.04, 0.11)
    idx = np.flatnonzero(labels.ravel() == 0)
    core = _core_points(pts.reshape(-1, 3), labels, plane, idx)
    core_cols = idx[core] % w
    # the core spans the leaf, give or take two columns, and no wall pixel beyond widens it
    assert core_cols.min() >= 12 and core_cols.max() <= 47
    assert np.isin(np.arange(15, 45), core_cols).all()


def test_a_far_leafs_core_leaves_out_a_one_column_strip_and_the_partial_columns() -> None:
    # a leaf 5 m away, columns 10-39, as a far plane (11 cm inlier distance) takes it: with a
    # one-column strip of casing 5 cm in front of it on the left, beyond it a column the
    # depth blending left a tenth of, and a column a third filled with mixed returns on the right;
    # the 5 x 5 windows, mostly the leaf's, keep all three
    h, w = 70, 50
    d = np.random.default_rng(3).normal(0.0, 0.03, (h, w))
    d[:, 9] += 0.05
    pts = _far_grid(d)
    labels = np.full((h, w), -1)
    labels[:, 9:41] = 0
    labels[::10, 8] = 0
    labels[::3, 41] = 0
    plane = Plane(0, 0, np.array([-1.0, 0.0, 0.0]), 5.0, np.array([5.0, 0.8, 1.0]), 0, 0.03, 0.11)
    idx = np.flatnonzero(labels.ravel() == 0)
    grid = np.where(labels == 0, d, 0.0)
    windowed = _core_kernel(grid, (labels == 0).astype(float), 0.35 * 0.11, 0.4)
    assert windowed[:, 8].any() and windowed[:, 9].any() and windowed[:, 41].any()
    core_cols = idx[_core_points(pts.reshape(-1, 3), labels, plane, idx)] % w
    assert core_cols.min() == 10 and core_cols.max() == 40
    assert np.isin(np.arange(10, 41), core_cols).all()


def test_edge_lines_stop_at_the_first_line_of_the_plane_and_at_the_limit() -> None:
    h, w = 30, 20
    grid = np.zeros((h, w))
    mask = np.ones((h, w))
    # columns 0-1 stand 5 cm off, 2 is the plane's, 3 stands off again (inside: kept)
    grid[:, [0, 1, 3]] = 0.05
    # six rows at the top stand off: only four are left out
    grid[:6, :] = 0.05
    keep = _edge_lines_kernel(grid, mask, 0.03, 4, 0.5)
    assert not keep[:, :2].any()
    assert keep[10, 2:].all()
    assert not keep[:4].any() and keep[4:, 2:].all()
    # the right and bottom ends are the plane's
    assert keep[4:, -1].all() and keep[-1, 2:].all()


def test_a_crop_of_few_lines_keeps_them_all() -> None:
    # ten columns, fewer than 2 x 4 + 3: none is left out, even one standing off
    grid = np.zeros((40, 10))
    grid[:, 0] = 0.05
    keep = _edge_lines_kernel(grid, np.ones((40, 10)), 0.03, 4, 0.5)
    assert keep[:, 0].all()
