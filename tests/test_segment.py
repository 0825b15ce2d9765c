"""Tests of rbcdd.segment: the fast path against the classic seeded algorithm, splits, merges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import heading_towards, render, robot_at, wall_with_door

from rbcdd.align import align
from rbcdd.normals import NormalsResult, estimate_normals
from rbcdd.params import AlignParams, NormalParams, SegmentParams
from rbcdd.segment import (
    _components,
    _grid_growth_kernel,
    _grid_touching_pairs,
    _passing_edges,
    _region_moments,
    _relabel,
    classic_region_growing,
    region_planes,
    segment_planes,
)


def _normals(
    angle: float = 90.0, distance: float = 2.0, noise: float = 0.0, small: bool = False
) -> NormalsResult:
    xy = robot_at(distance, angle)
    psi = heading_towards(xy)
    kw = {"shape": (240, 320), "f": 262.5} if small else {}
    pts = render(wall_with_door(), xy, psi, noise_m=noise, **kw)  # type: ignore[arg-type]
    aligned = align(pts, psi, "cli", AlignParams(refine_heading=False)).points
    return estimate_normals(aligned, NormalParams(grid_stride=2))  # the pixel indices below


def _planes(
    normals: NormalsResult, labels: np.ndarray, min_points: int = 400
) -> list[tuple[np.ndarray, float]]:
    n = int(labels.max()) + 1
    nrm, cen, _ = region_planes(normals.points.reshape(-1, 3).astype(float), labels.ravel(), n)
    sizes = np.bincount(labels[labels >= 0].ravel(), minlength=n)
    return [(nrm[i], float(-nrm[i] @ cen[i])) for i in range(n) if sizes[i] >= min_points]


def _match(a: list[tuple[np.ndarray, float]], b: list[tuple[np.ndarray, float]]) -> bool:
    return all(
        any(
            abs(float(na @ nb)) > np.cos(np.radians(2.0)) and abs(da - db * np.sign(na @ nb)) < 0.02
            for nb, db in b
        )
        for na, da in a
    )


def test_wall_door_and_floor_are_separate_regions() -> None:
    res = segment_planes(_normals(), SegmentParams())
    assert res.n_regions >= 3
    assert res.reason == ""
    assert (np.diff(res.sizes) <= 0).all(), "ids by decreasing size"
    # the leaf (centre pixel) and the wall beside it (same row, far left) are different regions
    centre, wall = res.labels[120, 160], res.labels[120, 20]
    assert centre >= 0 and wall >= 0 and centre != wall


def test_fast_path_and_classic_mode_find_the_same_planes() -> None:
    normals = _normals(angle=70.0, small=True)
    fast = segment_planes(normals, SegmentParams(split_layers=False, merge_coplanar=False))
    classic = segment_planes(normals, SegmentParams(mode="classic"))
    assert classic.mode == "classic"
    # the walls and the leaf (the jambs, a few pixels wide here, have blended normals)
    pf, pc = _planes(normals, fast.labels, 2000), _planes(normals, classic.labels, 2000)
    assert len(pf) >= 3 and len(pc) >= 2
    assert _match(pf, pc) and _match(pc, pf)


def test_classic_growth_respects_curvature_seeding() -> None:
    # a chain of points: with no seedable point beyond the first, growth stops after one ring
    pts = np.column_stack([np.zeros(6), np.arange(6.0), np.zeros(6)])
    nrm = np.tile([-1.0, 0.0, 0.0], (6, 1))
    nbrs = np.array([[i, max(i - 1, 0), min(i + 1, 5)] for i in range(6)])
    curv = np.array([0.0, 0.5, 0.5, 0.5, 0.5, 0.5])
    labels = classic_region_growing(
        pts, nrm, curv, nbrs, SegmentParams(mode="classic", curvature=0.1)
    )
    assert labels[0] == labels[1]
    assert labels[2] != labels[0]
    every = classic_region_growing(
        pts, nrm, curv, nbrs, SegmentParams(mode="classic", curvature=1.0)
    )
    assert len(set(every.tolist())) == 1


def test_smoothness_threshold_splits_a_bend() -> None:
    pts = np.zeros((2, 40, 3))
    nrm = np.zeros((2, 40, 3))
    angles = np.radians(np.arange(40) * 4.0)  # 4° between neighbours
    nrm[..., 0] = -np.cos(angles)
    nrm[..., 1] = np.sin(angles)
    pts[..., 0] = 2.0
    pts[..., 1] = np.arange(40) * 0.001
    pts[1, :, 2] = 0.001
    normals = NormalsResult(
        pts.astype(np.float32),
        nrm.astype(np.float32),
        np.zeros((2, 40), np.float32),
        np.ones((2, 40), bool),
        1,
        "grid",
    )
    tight = segment_planes(
        normals,
        SegmentParams(
            smoothness_deg=3.0, min_region_size=1, merge_coplanar=False, split_layers=False
        ),
    )
    loose = segment_planes(
        normals,
        SegmentParams(
            smoothness_deg=5.0, min_region_size=1, merge_coplanar=False, split_layers=False
        ),
    )
    assert tight.n_regions == 40
    assert loose.n_regions == 1


def test_two_parallel_layers_are_split() -> None:
    # a 5 cm recess under 1 cm noise: one grown region, split in two layers
    rng = np.random.default_rng(3)
    h, w = 60, 80
    y, z = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))
    x = np.where(np.abs(y) < 0.4, 2.05, 2.0) + rng.normal(0, 0.01, (h, w))
    pts = np.stack([x, y, z], axis=-1)
    nrm = np.tile([-1.0, 0.0, 0.0], (h, w, 1))
    normals = NormalsResult(
        pts.astype(np.float32),
        nrm.astype(np.float32),
        np.zeros((h, w), np.float32),
        np.ones((h, w), bool),
        1,
        "grid",
    )
    params = SegmentParams(edge_base_m=0.2, edge_quad=0.0, min_region_size=50, merge_coplanar=False)
    res = segment_planes(normals, params)
    assert res.n_split == 1
    inner, outer = res.labels[30, 40], res.labels[30, 5]
    assert inner != outer and inner >= 0 and outer >= 0
    unsplit = segment_planes(
        normals,
        SegmentParams(
            edge_base_m=0.2,
            edge_quad=0.0,
            min_region_size=50,
            merge_coplanar=False,
            split_layers=False,
        ),
    )
    assert unsplit.n_regions == 1


def test_min_region_size_drops_small_regions_with_a_reason() -> None:
    normals = _normals()
    res = segment_planes(normals, SegmentParams(min_region_size=100000))
    assert res.n_regions == 0
    assert "min_region_size" in res.reason
    assert (res.labels == -1).all()


@pytest.mark.parametrize("merge", [True, False])
def test_merging_never_joins_the_leaf_and_its_wall(merge: bool) -> None:
    res = segment_planes(_normals(noise=0.003), SegmentParams(merge_coplanar=merge))
    assert res.labels[120, 160] != res.labels[120, 20]


def _grid_edge_list(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Flat index pairs of 4-neighbours: every right neighbour, then every lower one."""
    h, w = shape
    idx = np.arange(h * w).reshape(h, w)
    a = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])
    b = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    return a, b


@pytest.mark.parametrize("curvature", [1.0, 0.002])
def test_grid_growth_is_the_components_of_the_passing_edge_list(curvature: float) -> None:
    normals = _normals(60.0, 2.5, noise=0.004)
    params = SegmentParams(curvature=curvature)
    valid = normals.valid
    pts = normals.points.reshape(-1, 3).astype(np.float64)
    nrm = np.nan_to_num(normals.normals.reshape(-1, 3).astype(np.float64))
    curv = np.nan_to_num(normals.curvature.reshape(-1), nan=1.0)
    seedable = curv <= params.curvature
    a, b = _grid_edge_list(valid.shape)
    keep = valid.ravel()[a] & valid.ravel()[b]
    a, b = a[keep], b[keep]
    ok = _passing_edges(pts, nrm, a, b, params, tangent=True)
    want = _components(len(pts), a[ok], b[ok], valid.ravel(), seedable).reshape(valid.shape)
    got = _grid_growth_kernel(
        pts.reshape(*valid.shape, 3),
        nrm.reshape(*valid.shape, 3),
        valid,
        seedable.reshape(valid.shape),
        math.cos(math.radians(params.smoothness_deg)),
        params.edge_base_m,
        params.edge_quad,
    )
    # the stage's own float32 points and normals (NaN where invalid) grow the same regions
    raw = _grid_growth_kernel(
        normals.points,
        normals.normals,
        valid,
        seedable.reshape(valid.shape),
        math.cos(math.radians(params.smoothness_deg)),
        params.edge_base_m,
        params.edge_quad,
    )
    np.testing.assert_array_equal(raw, got)
    if curvature < 1.0:
        assert 0 < (~seedable & valid.ravel()).sum() < valid.sum()  # both kinds of points
    # the same regions, numbered alike once renumbered by size
    np.testing.assert_array_equal(_relabel(got, 1)[0], _relabel(want, 1)[0])
    np.testing.assert_array_equal(got >= 0, want >= 0)


def test_region_moments_are_each_regions_mean_and_covariance() -> None:
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(500, 3)).astype(np.float32)
    labels = rng.integers(-1, 3, size=500)  # region 3 is empty
    mean, cov = _region_moments(pts, labels, 4)
    for r in range(3):
        sel = pts[labels == r].astype(np.float64)
        np.testing.assert_allclose(mean[r], sel.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(cov[r], np.cov(sel.T, bias=True), rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(mean[3], 0.0)
    np.testing.assert_array_equal(cov[3], 0.0)


def test_relabel_drops_small_regions_and_numbers_by_size() -> None:
    labels = np.array([[0, 0, 1], [2, 2, 2], [-1, 1, 5]])
    out, sizes = _relabel(labels, 2)
    # region 2 (3 points) first; 0 and 1 (2 each) keep their order; 5 (1 point) is dropped
    np.testing.assert_array_equal(out, [[1, 1, 2], [0, 0, 0], [-1, 2, -1]])
    np.testing.assert_array_equal(sizes, [3, 2, 2])
    assert out.dtype == np.int32
    empty, none = _relabel(np.full((2, 2), -1), 1)
    assert (empty == -1).all() and len(none) == 0


def test_touching_pairs_reach_across_a_narrow_gap_only() -> None:
    labels = np.full((20, 40), -1, dtype=np.int32)
    labels[:, :10] = 0
    labels[:, 14:20] = 1  # 4 px from region 0: they touch across the gap
    labels[:, 35:] = 2  # 15 px from region 1: too far
    labels[0, 37] = 3  # inside region 2's area, next to it
    np.testing.assert_array_equal(_grid_touching_pairs(labels), [[0, 1], [2, 3]])
    assert _grid_touching_pairs(np.full((5, 5), -1, dtype=np.int32)).shape == (0, 2)


def test_a_facing_layer_that_continues_a_region_is_merged_with_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from rbcdd import segment

    normals = _normals()
    split: dict[str, np.ndarray] = {}

    def facing(
        pts: np.ndarray, labels: np.ndarray, valid: np.ndarray, params: SegmentParams
    ) -> tuple[np.ndarray, int]:
        # as if the upper half of the largest region had been left out by region growing and
        # gathered as a facing layer of its own
        big = int(np.argmax(np.bincount(labels[labels >= 0].ravel())))
        rows = np.nonzero((labels == big).any(axis=1))[0]
        out = labels.copy()
        upper = np.zeros(labels.shape, dtype=bool)
        upper[rows[: len(rows) // 2]] = True
        split["upper"], split["lower"] = upper & (labels == big), ~upper & (labels == big)
        out[split["upper"]] = int(labels.max()) + 1
        return out, 1

    monkeypatch.setattr(segment, "facing_layers_grid", facing)
    res = segment_planes(normals, SegmentParams())
    # the layer joined the region it continues: one label over both halves
    assert len(np.unique(res.labels[split["upper"] | split["lower"]])) == 1
    # and without the second merge it would have stayed apart
    monkeypatch.setattr(segment, "_merge", lambda pts, labels, pairs, params: (labels, 0))
    res = segment_planes(normals, SegmentParams())
    assert len(np.unique(res.labels[split["upper"] | split["lower"]])) > 1


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from([0.002, 0.02, 0.2, 0.7]))
def test_nearest_labelled_pixel_is_scipys_feature_transform(seed: int, share: float) -> None:
    from scipy import ndimage

    from rbcdd.segment import _nearest_labelled_kernel

    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(1, 50, 2))
    labels = np.where(rng.random((h, w)) < share, rng.integers(0, 4, (h, w)), -1)
    labels[0, 0] = max(labels[0, 0], 0)  # at least one labelled pixel
    _, (ii, jj) = ndimage.distance_transform_edt(labels < 0, return_indices=True)
    rows, cols = _nearest_labelled_kernel(labels)
    # the same pixel among equally near ones (ties are common on a grid)
    np.testing.assert_array_equal(rows, ii)
    np.testing.assert_array_equal(cols, jj)
