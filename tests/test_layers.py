"""Tests of rbcdd.layers: parallel layers split out of a region, obliquely seen points gathered
into facing layers, and Otsu's threshold as numpy computes it."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from rbcdd.layers import (
    _FACING_BIN_M,
    _FACING_MAX_LAYERS,
    _FACING_PROMINENCE,
    _FACING_TOL_M,
    _band_rows_kernel,
    _bounding_boxes_kernel,
    _facing_kernel,
    _left_over_kernel,
    _otsu,
    facing_layers_grid,
    split_layers_grid,
)
from rbcdd.params import SegmentParams


def test_a_region_holding_three_layers_is_parted_into_three() -> None:
    # a wall, a leaf 9 cm behind it and a strip 0.6 m behind, side by side in one region, as
    # region growing leaves them when blended normals bridge the steps between them
    h, w = 60, 90
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    depth = np.select([cols < 30, cols < 60], [2.0, 2.09], 2.6)
    depth = depth + np.random.default_rng(4).normal(0.0, 0.002, (h, w))
    pts = np.stack([depth, cols * 0.01, rows * 0.01], axis=-1)
    nrm = np.broadcast_to(np.array([-1.0, 0.0, 0.0]), pts.shape).copy()
    labels, splits = split_layers_grid(pts, nrm, np.zeros((h, w), int), SegmentParams())
    assert splits == 2
    parts = [np.unique(labels[:, a:b]) for a, b in ((0, 30), (30, 60), (60, 90))]
    # each band of columns is one region of its own (the 5-pixel smoothing blurs the seams)
    cores = [np.unique(labels[:, a + 3 : b - 3]) for a, b in ((0, 30), (30, 60), (60, 90))]
    assert all(len(c) == 1 and c[0] >= 0 for c in cores)
    assert len({int(c[0]) for c in cores}) == 3
    assert all(len(p) <= 3 for p in parts)


def _patch(x: np.ndarray, y0: float, h: int = 60) -> np.ndarray:
    """(h, w, 3) points: column j at (x[j], y0 - 0.01 j), rows 1 cm apart in z."""
    w = len(x)
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    return np.stack([np.broadcast_to(x, (h, w)), y0 - cols * 0.01, rows * 0.01 - 0.3], axis=-1)


def test_left_over_points_facing_the_robot_obliquely_become_a_layer() -> None:
    rng = np.random.default_rng(5)
    # seen 68 degrees off the x axis: a leaf at x = 0.8 (flat in x), then a jamb whose x runs
    # from 0.8 to 0.95 (no constant x), both left out by region growing
    leaf = np.full(30, 0.8) + rng.normal(0.0, 0.002, 30)
    jamb = np.linspace(0.8, 0.95, 30)
    pts = np.concatenate([_patch(leaf, -2.0), _patch(jamb, -2.3)], axis=1)
    labels = np.full(pts.shape[:2], -1)
    out, added = facing_layers_grid(pts, labels, np.ones(pts.shape[:2], bool), SegmentParams())
    assert added == 1
    leaf_ids = np.unique(out[:, 2:28])
    assert len(leaf_ids) == 1 and leaf_ids[0] == 0
    # the jamb's x climbs 15 cm: at most the strip within tolerance of the leaf's x joins it
    assert (out[:, 30:] >= 0).mean() < 0.25


def test_a_leaf_strip_beside_its_walls_left_overs_becomes_a_layer_of_its_own() -> None:
    # nearly 5 m away, 77 degrees off the x axis: the wall's left-over returns at x = 1.07 and a
    # strip of leaf 5 cm behind, both with 1 cm of noise in x; the wall's tail reaches into
    # the leaf's shoulder, but once the wall is a layer the leaf stands out of what is left
    rng = np.random.default_rng(7)
    wall = _patch(np.full(60, 1.07), -4.2, h=80)
    leaf = _patch(np.full(7, 1.123), -4.8, h=80)
    pts = np.concatenate([wall, leaf], axis=1)
    pts[..., 0] += rng.normal(0.0, 0.01, pts.shape[:2])
    labels = np.full(pts.shape[:2], -1)
    out, added = facing_layers_grid(pts, labels, np.ones(pts.shape[:2], bool), SegmentParams())
    assert added == 2
    wall_id = np.bincount(out[:, :60][out[:, :60] >= 0]).argmax()
    leaf_ids = out[:, 60:][out[:, 60:] >= 0]
    assert (out[:, 60:] >= 0).mean() > 0.5 and wall_id not in set(leaf_ids.tolist())


def test_facing_layers_leave_frontal_left_overs_and_labelled_points_alone() -> None:
    pts = _patch(np.full(30, 2.0), 0.15)  # straight ahead: region growing had its chance
    labels = np.full(pts.shape[:2], -1)
    labels[:, :5] = 0
    out, added = facing_layers_grid(pts, labels, np.ones(pts.shape[:2], bool), SegmentParams())
    assert added == 0
    np.testing.assert_array_equal(out, labels)


def _otsu_with_numpy(values: np.ndarray) -> float:
    hist, edges = np.histogram(values, bins=64)
    mids = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * mids)
    with np.errstate(divide="ignore", invalid="ignore"):
        between = w0 * w1 * (m0 / w0 - (m0[-1] - m0) / w1) ** 2
    return float(edges[int(np.argmax(np.nan_to_num(between[:-1], nan=-1.0))) + 1])


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 400), st.sampled_from([0, 1, 3]))
def test_otsu_is_numpys_histogram_threshold(seed: int, n: int, decimals: int) -> None:
    rng = np.random.default_rng(seed)
    values = np.concatenate([rng.normal(0.0, 0.01, n), rng.normal(0.05, 0.01, n // 2)])
    if decimals:
        values = values.round(decimals)  # ties, values on bin edges, a constant array
    assert _otsu(values) == _otsu_with_numpy(values)


def test_otsu_splits_two_layers_between_them() -> None:
    values = np.concatenate([np.full(100, 0.0), np.full(50, 0.1)])
    assert 0.0 < _otsu(values) <= 0.1
    assert _otsu(np.full(5, 2.0)) == _otsu_with_numpy(np.full(5, 2.0))


def _wide_wall(recess: float, normal_error_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """A wall 4 m wide and 2 m tall, 3 m away under 1 cm noise, with a leaf 0.9 m x 1.6 m
    ``recess`` behind it near one end (the wall above it joins the two sides); every point's
    normal off by ``normal_error_deg`` about z, as quantized depth biases window normals."""
    h, w = 60, 200
    rows, cols = np.mgrid[0:h, 0:w].astype(np.float64)
    y, z = cols * 0.02, rows * 0.035
    leaf = (y > 0.5) & (y < 1.4) & (z < 1.6)
    depth = 3.0 + np.where(leaf, recess, 0.0) + np.random.default_rng(5).normal(0, 0.01, (h, w))
    pts = np.stack([depth, y, z], axis=-1)
    a = math.radians(normal_error_deg)
    nrm = np.broadcast_to(np.array([-math.cos(a), math.sin(a), 0.0]), pts.shape).copy()
    return pts, nrm


def test_robust_layers_split_a_shallow_recess_off_a_wide_wall_whose_normals_are_off() -> None:
    # along the points' median normal, 0.6 degrees off, the wall's own offsets spread evenly
    # over 4 cm, as far as the leaf lies behind it: the split must go along the wall's plane
    pts, nrm = _wide_wall(0.04, 0.6)
    params = SegmentParams(robust_layers=True)
    labels, _ = split_layers_grid(pts, nrm, np.zeros(pts.shape[:2], int), params)
    leaf = np.unique(labels[3:40, 30:65])
    wall = np.unique(np.concatenate([labels[:, :20].ravel(), labels[:, 75:].ravel()]))
    assert len(leaf) == 1 and len(wall) == 1 and leaf[0] != wall[0]
    # along the median alone (the default within robust_beyond_m) the wall is cut across
    near = SegmentParams(robust_beyond_m=20.0)
    labels, _ = split_layers_grid(pts, nrm, np.zeros(pts.shape[:2], int), near)
    assert len(np.unique(np.concatenate([labels[:, :20].ravel(), labels[:, 75:].ravel()]))) > 1
    # the wall's median range is 3.7 m: by default it is split on robust layers already
    labels, _ = split_layers_grid(pts, nrm, np.zeros(pts.shape[:2], int), SegmentParams())
    assert len(np.unique(labels[3:40, 30:65])) == 1 != len(np.unique(labels))


def test_a_wide_wall_whose_normals_are_off_is_not_cut_in_two_with_robust_layers() -> None:
    # the same wall without the leaf: an even 4 cm spread of offsets is no second layer
    pts, nrm = _wide_wall(0.0, 0.6)
    params = SegmentParams(robust_layers=True)
    labels, splits = split_layers_grid(pts, nrm, np.zeros(pts.shape[:2], int), params)
    assert splits == 0 and (labels == 0).all()
    near = SegmentParams(robust_beyond_m=20.0)
    _, splits = split_layers_grid(pts, nrm, np.zeros(pts.shape[:2], int), near)
    assert splits == 1  # along the median alone (the default within 3.5 m): cut in two


def _facing_reference(
    idx: np.ndarray, xp: np.ndarray, tp: np.ndarray, labels: np.ndarray, min_size: int
) -> tuple[np.ndarray, int]:
    """The facing layers' peak loop as numpy and scipy compute it, for :func:`_facing_kernel`."""
    unspent = np.ones(len(idx), dtype=bool)
    out = labels.copy()
    flat_out = out.ravel()
    next_id, added = int(out.max()) + 1, 0
    for _ in range(12):
        xs = xp[unspent]
        if len(xs) < min_size:
            break
        hist, edges = np.histogram(xs, bins=np.arange(xs.min(), xs.max() + 0.01, 0.005))
        hist = np.convolve(hist, np.ones(3), mode="same")
        k = int(np.argmax(hist))
        if hist[k] < min_size:
            break
        dist = np.abs(xp - float(edges[k] + 0.0025))
        near = unspent & (dist < tp)
        unspent &= ~near
        t = float(np.median(tp[near])) if near.any() else 0.005
        core = int((dist < 0.5 * t).sum())
        free = flat_out[idx] < 0  # the points no layer took
        shoulder = int(((dist >= 0.5 * t) & (dist < 1.5 * t) & free).sum())
        if core < 1.5 * shoulder or near.sum() < min_size:
            continue
        crop = np.zeros(labels.shape, dtype=bool)
        crop.ravel()[idx[near]] = True
        comp, _ = ndimage.label(crop, structure=np.ones((3, 3)))
        lab = comp.ravel()[idx[near]]
        for c in np.flatnonzero(np.bincount(lab) >= min_size):
            if c:
                flat_out[idx[near][lab == c]] = next_id
                next_id, added = next_id + 1, added + 1
    return out, added


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_facing_kernel_is_the_numpy_peak_loop(seed: int) -> None:
    # several oblique layers of constant x in patches, a slanted surface and clutter, some of
    # it labelled already
    rng = np.random.default_rng(seed)
    h, w = 40, 60
    layer = rng.integers(0, 4, size=(h, w))
    x = np.choose(layer, [0.8, 0.85, 1.1, 0.0]) + rng.normal(0.0, 0.002, (h, w))
    x[layer == 3] = rng.uniform(0.7, 1.2, int((layer == 3).sum()))
    x[:, :8] = np.linspace(0.8, 1.0, 8)
    blocks = rng.integers(0, 2, size=(4, 6)).astype(bool)
    x[np.kron(blocks, np.ones((10, 10), bool))] = 0.9 + rng.normal(0.0, 0.001)
    cols = np.arange(w)
    pts = np.stack([x, np.broadcast_to(-2.0 - 0.01 * cols, (h, w)), rng.normal(0, 1, (h, w))], -1)
    labels = np.where(rng.random((h, w)) < 0.2, rng.integers(0, 3, (h, w)), -1).astype(np.int32)
    valid = rng.random((h, w)) < 0.95
    params = SegmentParams()
    idx, xp, tp = _left_over_kernel(
        pts, labels, valid, params.edge_base_m, params.edge_quad, math.cos(math.radians(55.0))
    )
    for min_size in (5, 20, 60):
        got, n_got = _facing_kernel(
            idx,
            xp,
            tp,
            labels,
            min_size,
            _FACING_PROMINENCE,
            _FACING_BIN_M,
            _FACING_MAX_LAYERS,
            _FACING_TOL_M,
        )
        want, n_want = _facing_reference(idx, xp, tp, labels, min_size)
        assert n_got == n_want
        np.testing.assert_array_equal(got, want)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 12))
def test_bounding_boxes_are_find_objects_slices(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    labels = rng.integers(-1, n, size=(rng.integers(1, 40), rng.integers(1, 40)))
    labels[rng.random(labels.shape) < 0.7] = -1  # some labels absent, too
    boxes = _bounding_boxes_kernel(labels, n + 2)
    objects = ndimage.find_objects(labels + 1, max_label=n + 2)
    for r in range(n + 2):
        sl = objects[r]
        if sl is None:
            assert boxes[r, 0] == -1
        else:
            assert tuple(boxes[r]) == (sl[0].start, sl[0].stop, sl[1].start, sl[1].stop)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 3))
def test_band_rows_are_numpys_rows_and_mean(seed: int, step: int) -> None:
    rng = np.random.default_rng(seed)
    pts = (rng.normal(size=(int(rng.integers(3, 3000)), 3)) * rng.uniform(0.01, 5.0))[::step]
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    proj = pts @ n
    off, band = float(rng.normal()), float(rng.uniform(0.05, 3.0))
    on, c = _band_rows_kernel(pts, proj, off, band)
    want = pts[np.abs(proj + off) < band]
    np.testing.assert_array_equal(on, want)
    if len(want):
        np.testing.assert_array_equal(c, want.mean(axis=0))
