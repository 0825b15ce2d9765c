"""Tests of rbcdd.planes: RANSAC on known planes with outliers, sequential extraction, grow-back."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import render, robot_at, wall_with_door

from rbcdd.align import align
from rbcdd.normals import NormalsResult, estimate_normals
from rbcdd.params import AlignParams, NormalParams, PlaneParams, SegmentParams
from rbcdd.planes import (
    Plane,
    _best_oriented,
    _count_inliers,
    _grow_back,
    _label_sums,
    _largest_parts,
    _neighbour_diffs,
    fit_plane_lsq,
    fit_planes,
    group_by_label,
    ransac_plane,
)
from rbcdd.segment import SegmentResult, segment_planes


def test_ransac_ignores_outliers_at_known_indices() -> None:
    rng = np.random.default_rng(0)
    n_true = np.array([0.3, -0.2, 0.93])
    n_true /= np.linalg.norm(n_true)
    u = np.cross(n_true, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n_true, u)
    ab = rng.uniform(-1, 1, size=(2000, 2))
    pts = ab[:, :1] * u + ab[:, 1:] * v - 1.5 * n_true + rng.normal(0, 0.002, (2000, 1)) * n_true
    outliers = rng.choice(2000, 400, replace=False)
    pts[outliers] += rng.uniform(0.05, 0.5, (400, 1)) * n_true
    n, off = ransac_plane(pts, 0.01, 200, np.random.default_rng(1))
    n_ls, off_ls, _, rms = fit_plane_lsq(pts[np.abs(pts @ n + off) < 0.01])
    assert abs(float(n_ls @ n_true)) > np.cos(np.radians(0.5))
    assert abs(abs(off_ls) - 1.5) < 0.005
    inliers = np.abs(pts @ n_ls + off_ls) < 0.01
    assert not inliers[outliers].any()
    assert inliers.sum() == 1600
    assert rms < 0.003


def _one_region(points: np.ndarray) -> tuple[NormalsResult, SegmentResult]:
    normals = estimate_normals(points, NormalParams())
    labels = np.where(normals.valid, 0, -1).astype(np.int32)
    return normals, SegmentResult(labels, 1, np.array([int(normals.valid.sum())]), "fast")


def test_sequential_ransac_takes_two_planes_out_of_one_region() -> None:
    pts = render(wall_with_door(door="none"), robot_at(3.2, 90.0), 0.0)  # floor in view from 2.2 m
    normals, seg = _one_region(pts)
    res = fit_planes(normals, seg, PlaneParams(grow_back=False))
    normals_found = np.array([p.normal for p in res.planes[:2]])
    assert len(res.planes) >= 2
    assert {int(np.argmax(np.abs(n))) for n in normals_found} == {0, 2}  # the wall and the floor
    assert all(p.region == 0 for p in res.planes)


def test_planes_of_the_door_scene_have_the_right_offsets() -> None:
    pts = render(wall_with_door(recess=0.1), robot_at(2.0, 90.0), 0.0, noise_m=0.003)
    aligned = align(pts, 0.0, "cli", AlignParams(refine_heading=False)).points
    normals = estimate_normals(aligned, NormalParams())
    res = fit_planes(normals, segment_planes(normals, SegmentParams()), PlaneParams())
    xs = sorted(-p.offset / p.normal[0] for p in res.planes if abs(p.normal[0]) > 0.99)
    assert any(abs(x - 2.0) < 0.01 for x in xs), "the wall face"
    assert any(abs(x - 2.1) < 0.01 for x in xs), "the leaf, 10 cm behind"
    assert res.labels.shape == normals.valid.shape


def test_grow_back_reaches_the_edges() -> None:
    pts = render(wall_with_door(recess=0.1), robot_at(2.0, 90.0), 0.0, noise_m=0.003)
    aligned = align(pts, 0.0, "cli", AlignParams(refine_heading=False)).points
    normals = estimate_normals(aligned, NormalParams())
    seg = segment_planes(normals, SegmentParams())
    with_gb = fit_planes(normals, seg, PlaneParams(grow_back=True))
    without = fit_planes(normals, seg, PlaneParams(grow_back=False))
    assert (with_gb.labels >= 0).sum() >= (without.labels >= 0).sum()
    assert sum(p.n_points for p in with_gb.planes) == (with_gb.labels >= 0).sum()


def test_no_regions_gives_no_planes_with_the_reason() -> None:
    normals = estimate_normals(render(wall_with_door(), robot_at(2.0, 90.0), 0.0), NormalParams())
    empty = SegmentResult(
        np.full(normals.valid.shape, -1, np.int32), 0, np.zeros(0, int), "fast", "nothing here"
    )
    res = fit_planes(normals, empty, PlaneParams())
    assert res.planes == ()
    assert res.reason == "nothing here"


def test_ransac_is_deterministic_for_a_seed() -> None:
    pts = render(wall_with_door(), robot_at(2.5, 60.0), -20.0, noise_m=0.005)
    normals = estimate_normals(pts, NormalParams())
    seg = segment_planes(normals, SegmentParams())
    a = fit_planes(normals, seg, PlaneParams(seed=3))
    b = fit_planes(normals, seg, PlaneParams(seed=3))
    assert [p.offset for p in a.planes] == [p.offset for p in b.planes]
    assert (a.labels == b.labels).all()


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(0, 6), st.integers(0, 300))
def test_group_by_label_is_a_stable_argsort(seed: int, n: int, size: int) -> None:
    labels = np.random.default_rng(seed).integers(-1, n + 2, size=size).astype(np.int32)
    order, bounds = group_by_label(labels, n)  # labels >= n belong to no group
    sort = np.argsort(labels, kind="stable")
    want = np.searchsorted(labels[sort], np.arange(n + 1))
    for k in range(n):
        np.testing.assert_array_equal(order[bounds[k] : bounds[k + 1]], sort[want[k] : want[k + 1]])
    assert bounds[0] == 0 and bounds[-1] == len(order) == ((labels >= 0) & (labels < n)).sum()


def test_best_oriented_takes_the_hypothesis_with_most_inliers() -> None:
    rng = np.random.default_rng(2)
    sample = np.column_stack([rng.uniform(-1, 1, (300, 2)), np.zeros(300)])  # the plane z = 0
    sample[:40, 2] = rng.uniform(0.2, 1.0, 40)  # 40 points off it
    origins = np.array([[0.0, 0.0, 0.5], [0.3, 0.2, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    normals = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [0.0, 0.0, -3.0], [0.0, 0.0, 1.0]])
    normal, offset, found = _best_oriented(sample, origins, normals, 0.01)
    # z = 0.5 has no inliers, the zero normal is skipped, and of the two equal planes z = 0
    # the first wins
    assert found
    np.testing.assert_allclose(normal, [0.0, 0.0, -1.0])
    assert offset == 0.0
    _, _, found = _best_oriented(sample, origins[:2], np.zeros((2, 3)), 0.01)
    assert not found


def test_lsq_on_a_mask_is_lsq_on_the_masked_points() -> None:
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(400, 3)) * [1.0, 1.0, 0.01] + [0.0, 0.0, 2.0]
    mask = rng.random(400) < 0.6
    for got, want in zip(fit_plane_lsq(pts, mask), fit_plane_lsq(pts[mask]), strict=True):
        np.testing.assert_array_equal(got, want)
    n, off, c, rms = fit_plane_lsq(pts)
    assert abs(abs(n[2]) - 1.0) < 1e-3 and abs(off - (-2.0 if n[2] > 0 else 2.0)) < 5e-3
    np.testing.assert_allclose(c, pts.mean(axis=0), rtol=1e-12)
    assert 0.008 < rms < 0.012


def test_neighbour_diffs_of_a_grid_patch_with_lent_scratch() -> None:
    shape = (4, 5)
    idx = np.array([0, 1, 2, 5, 6, 9, 19])  # a 3-2 staircase, a right-edge point, the last
    res = np.array([0.5, -0.25, 2.0, 1.0, 0.125, 7.0, 3.0])
    scratch = np.full(4 * 5 + 5, -1, dtype=np.int64)
    got = _neighbour_diffs(idx, res, shape, scratch)
    # right: 0-1, 1-2, 5-6; down: 0-5, 1-6 (local indices); 9 and 19 have no neighbour in idx
    pairs = np.array([[0, 1], [1, 2], [3, 4], [0, 3], [1, 4]])
    np.testing.assert_array_equal(got, np.abs(res[pairs[:, 0]] - res[pairs[:, 1]]))
    assert (scratch == -1).all()
    np.testing.assert_array_equal(_neighbour_diffs(idx, res, shape), got)


def _grow_back_with_ndimage(
    points: np.ndarray, valid: np.ndarray, labels: np.ndarray, planes: list, reach: int
) -> np.ndarray:
    """Grow-back written with distance transforms and connected components."""
    from scipy import ndimage

    out = labels.copy()
    h, w = labels.shape
    sizes = np.array([p.n_points for p in planes])
    objects = ndimage.find_objects(labels + 1, max_label=len(planes))
    # mean of the valid points of each 3 x 3 neighbourhood
    box = np.ones((3, 3))
    filled = np.where(valid[..., None], np.nan_to_num(points), 0.0)
    count = ndimage.correlate(valid.astype(float), box, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        local = (
            np.stack(
                [ndimage.correlate(filled[..., k], box, mode="constant") for k in range(3)], axis=-1
            )
            / count[..., None]
        )
    for p in planes:
        sl = objects[p.id]
        if sl is None:
            continue
        r0, r1 = max(sl[0].start - reach, 0), min(sl[0].stop + reach, h)
        c0, c1 = max(sl[1].start - reach, 0), min(sl[1].stop + reach, w)
        block = out[r0:r1, c0:c1]
        own = block == p.id
        with np.errstate(invalid="ignore"):
            on_plane = np.abs(points[r0:r1, c0:c1] @ p.normal + p.offset) < p.threshold
        smaller = np.where(block >= 0, sizes[np.maximum(block, 0)] < p.n_points, True)
        # between parallel planes set further apart than the inlier distance, the nearer takes it
        other_n = np.array([q.normal for q in planes])[np.maximum(block, 0)]
        other_off = np.array([q.offset for q in planes])[np.maximum(block, 0)]
        with np.errstate(invalid="ignore"):
            s_this = points[r0:r1, c0:c1] @ p.normal + p.offset
            s_own = np.einsum("ijk,ijk->ij", points[r0:r1, c0:c1], other_n) + other_off
            m = local[r0:r1, c0:c1]
            nearer = np.abs(m @ p.normal + p.offset) < np.abs(
                np.einsum("ijk,ijk->ij", m, other_n) + other_off
            )
        layers = (
            (block >= 0)
            & (np.abs(other_n @ p.normal) > math.cos(math.radians(10.0)))
            & (np.abs(s_this - s_own) > p.threshold)
        )
        allowed = np.where(layers, nearer, smaller)
        claim = valid[r0:r1, c0:c1] & on_plane & allowed & ~own
        if not own.any() or not claim.any():
            continue
        near = ndimage.distance_transform_cdt(~own, metric="chessboard") <= reach
        comp, _ = ndimage.label((claim & near) | own, structure=np.ones((3, 3)))
        touching = np.unique(comp[own])
        block[np.isin(comp, touching[touching > 0]) & ~own] = p.id
    return out


def test_grow_back_is_the_connected_claimable_band() -> None:
    pts = render(wall_with_door(recess=0.1), robot_at(2.5, 70.0), 0.0, noise_m=0.004)
    aligned = align(pts, 0.0, "cli", AlignParams(refine_heading=False)).points
    normals = estimate_normals(aligned, NormalParams())
    seg = segment_planes(normals, SegmentParams())
    bare = fit_planes(normals, seg, PlaneParams(grow_back=False))
    pts64 = normals.points.astype(np.float64)
    for reach in (3, 12):
        got = _grow_back(pts64, normals.valid, bare.labels, list(bare.planes), reach)
        want = _grow_back_with_ndimage(pts64, normals.valid, bare.labels, list(bare.planes), reach)
        np.testing.assert_array_equal(got, want)
        assert (got >= 0).sum() > (bare.labels >= 0).sum()


def test_largest_parts_keep_the_big_connected_pieces() -> None:
    shape = (30, 40)
    grid = np.zeros(shape, dtype=bool)
    grid[2:12, 2:22] = True  # 200 points
    grid[20:22, 30:33] = True  # 6 points, apart
    grid[12, 22] = True  # touches the big piece at a corner only: 8-connected to it
    members = np.flatnonzero(grid)
    kept = _largest_parts(members, shape, 100)
    want = grid.copy()
    want[20:22, 30:33] = False
    np.testing.assert_array_equal(kept, np.flatnonzero(want))
    small = np.flatnonzero(grid[:, 25:]) // 15 * 40 + 25 + np.flatnonzero(grid[:, 25:]) % 15
    np.testing.assert_array_equal(_largest_parts(small, shape, 100), small)  # one part: whole
    assert len(_largest_parts(members, shape, 500)) == 0


def test_count_inliers_counts_points_strictly_within_the_distance() -> None:
    sample = np.array([[0.0, 0.0, z] for z in (0.0, 0.004, -0.009, 0.01, 0.5)])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    offsets = np.array([0.0, 0.5, 0.0])  # z = 0, z = 0.5, x = 0
    np.testing.assert_array_equal(_count_inliers(sample, normals, offsets, 0.01), [3, 1, 5])


def test_label_sums_count_and_add_each_labels_points() -> None:
    rng = np.random.default_rng(6)
    pts = rng.normal(size=(300, 3))
    flat = rng.integers(-1, 5, size=300)  # label 4 is beyond n: ignored, like -1
    counts, sums = _label_sums(flat, pts, 4)
    for k in range(4):
        assert counts[k] == (flat == k).sum()
        np.testing.assert_array_equal(sums[k] / counts[k], pts[flat == k].mean(axis=0))


def test_grow_back_leaves_a_parallel_layer_its_own_points() -> None:
    # a recessed leaf (x = 3.06, the larger plane) beside the wall face (x = 3.00): in a far,
    # noisy scan the inlier distance (5 cm) spans both layers, and single returns of the wall
    # come nearer the leaf (x = 3.04). They stay on the wall, or go back to it when the leaf
    # had them, as their neighbourhoods lie on the wall.
    h, w = 20, 40
    x = np.where(np.arange(w) < 16, 3.00, 3.06)[None, :].repeat(h, 0)
    strays = [(5, 12), (12, 10)]  # in the wall, taken by the leaf
    beside = (8, 15)  # on the wall's edge next to the leaf
    for rc in [*strays, beside]:
        x[rc] = 3.04
    rows, cols = np.mgrid[0:h, 0:w]
    pts = np.stack([x, cols * 0.02, rows * 0.02], axis=-1).astype(np.float64)
    labels = np.where(cols < 16, 1, 0).astype(np.int32)
    for rc in strays:
        labels[rc] = 0
    n = np.array([-1.0, 0.0, 0.0])
    leaf = Plane(0, 0, n, 3.06, np.zeros(3), int((labels == 0).sum()), 0.01, 0.05)
    wall = Plane(1, 1, n, 3.00, np.zeros(3), int((labels == 1).sum()), 0.01, 0.05)
    out = _grow_back(pts, np.ones((h, w), bool), labels, [leaf, wall], reach=6)
    want = np.where(cols < 16, 1, 0)
    np.testing.assert_array_equal(out, want)
